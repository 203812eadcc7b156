"""SO(3) on arrays: the skew matrix [ω]×, the Jacobians of the exponential, and the
host-side refusals of `SO3`'s constructors.

The free functions take rotation vectors ω (shape (*batch, 3)) and are re-exported by
`lie.so3` and `lie`; conventions as there (right perturbations, docs/design.md §2.5). They
validate shapes and dtypes only (values are not checked: any finite ω gives finite
matrices, except the inverse Jacobians at θ = 2πk). The refusals read concrete input on
the host and raise `ValueError` naming the argument (`SO3.from_matrix`, `from_wxyz`,
`from_xyzw`).
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import arrays
from . import kinematics as kin

__all__ = [
    "hat",
    "so3_left_jacobian",
    "so3_left_jacobian_inverse",
    "so3_right_jacobian",
    "so3_right_jacobian_inverse",
    "vee",
]


def hat(omega: Any) -> Float[Array, "*batch 3 3"]:
    """The skew-symmetric matrix [ω]× with [ω]× p = ω × p.

    Arguments:
        omega: shape (*batch, 3).

    Returns:
        shape (*batch, 3, 3).
    """
    return kin.hat(arrays.as_float_array(omega, "omega", (3,)))


def vee(matrix: Any) -> Float[Array, "*batch 3"]:
    """Inverse of `hat`: the vector of a skew-symmetric matrix.

    Only the skew part is read: vee(M) = vee((M − Mᵀ)/2).

    Arguments:
        matrix: shape (*batch, 3, 3).

    Returns:
        shape (*batch, 3).
    """
    m = arrays.as_float_array(matrix, "matrix", (3, 3))
    return 0.5 * jnp.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]],
        axis=-1,
    )


def so3_left_jacobian(omega: Any) -> Float[Array, "*batch 3 3"]:
    """Left Jacobian of SO(3): exp(ω + δ) ≈ exp(J_l(ω) δ) exp(ω).

    J_l(ω) = I + (1 − cos θ)/θ² [ω]× + (θ − sin θ)/θ³ [ω]×².

    Finite for every finite ω: for θ ≥ 1 it is evaluated with the unit axis n̂ = ω/θ,
    I + ((1 − cos θ)/θ)[n̂]× + (1 − sin θ/θ)[n̂]×², so neither θ³ nor ωωᵀ overflows; it
    tends to n̂n̂ᵀ as θ → ∞ (docs/design.md §2.5).

    Arguments:
        omega: shape (*batch, 3).

    Returns:
        shape (*batch, 3, 3).
    """
    return kin.left_jacobian(arrays.as_float_array(omega, "omega", (3,)))


def so3_right_jacobian(omega: Any) -> Float[Array, "*batch 3 3"]:
    """Right Jacobian of SO(3): exp(ω + δ) ≈ exp(ω) exp(J_r(ω) δ); J_r(ω) = J_l(−ω).

    Arguments:
        omega: shape (*batch, 3).

    Returns:
        shape (*batch, 3, 3).
    """
    return kin.left_jacobian(-arrays.as_float_array(omega, "omega", (3,)))


def so3_left_jacobian_inverse(omega: Any) -> Float[Array, "*batch 3 3"]:
    """Inverse of the left Jacobian: I − ½[ω]× + (1 − (θ/2)cot(θ/2))/θ² [ω]×².

    Singular at θ = 2π k (k ≥ 1), where J_l is not invertible; finite for every other
    finite ω (its entries grow like θ; evaluated with the unit axis for θ ≥ 1).

    Arguments:
        omega: shape (*batch, 3).

    Returns:
        shape (*batch, 3, 3).
    """
    return kin.left_jacobian_inverse(arrays.as_float_array(omega, "omega", (3,)))


def so3_right_jacobian_inverse(omega: Any) -> Float[Array, "*batch 3 3"]:
    """Inverse of the right Jacobian, J_r⁻¹(ω) = J_l⁻¹(−ω).

    Arguments:
        omega: shape (*batch, 3).

    Returns:
        shape (*batch, 3, 3).
    """
    return kin.left_jacobian_inverse(-arrays.as_float_array(omega, "omega", (3,)))


# ---------------------------------------------------------------------------------------
# Refusing non-rotations (concrete input, on the host).


def _refuse_non_rotations(m: np.ndarray, tol: float, project: bool) -> None:
    flat = m.reshape(-1, 3, 3).astype(np.float64)
    shape = m.shape[:-2]
    finite = np.all(np.isfinite(flat), axis=(-2, -1))
    safe = np.where(finite[:, None, None], flat, 0.0)
    # The determinant relative to the scale s³ (s² = mean squared column norm), as
    # `checks.non_rotation_mask`, of the matrix scaled by a power of two to entries of
    # size 1: det and s² of s·R would overflow (or underflow) for valid finite s.
    big = np.max(np.abs(safe), axis=(-2, -1))
    _, e = np.frexp(np.where(big > 0, big, 1.0))
    unit = np.ldexp(safe, -e[:, None, None])
    det_unit = np.linalg.det(unit)
    s2 = np.sum(unit * unit, axis=(-2, -1)) / 3.0
    degenerate = ~(det_unit > tol * s2 * np.sqrt(s2))
    with np.errstate(over="ignore", invalid="ignore"):
        det = det_unit * np.exp2(3.0 * e)  # for the message only (may be inf)
        gram = np.swapaxes(safe, -1, -2) @ safe
        err = np.max(np.abs(gram - np.eye(3)), axis=(-2, -1))
    first = arrays.first_true(~finite | degenerate | (~np.asarray(project) & ~(err <= tol)), shape)
    if first is None:
        return
    i, where = first
    if not finite[i]:
        problem = "has a non-finite entry"
    elif degenerate[i]:
        problem = (
            f"has determinant {det[i]:.3g}, not positive relative to its scale "
            "(a reflection or a singular matrix)"
        )
        if det_unit[i] <= 0:
            problem = f"has determinant {det[i]:.3g} ≤ 0 (a reflection or a singular matrix)"
    else:
        problem = (
            f"is not orthonormal: max|MᵀM − I| = {err[i]:.2e} > {tol:.0e} "
            "(pass project=True for the nearest rotation)"
        )
    raise ValueError(
        f"`matrix` at index {where} is not a rotation matrix: it {problem}: {flat[i].tolist()}"
    )


def _rescale_subnormal(q: Any, axes: tuple[int, ...] = (-1,)) -> Any:
    """Concrete quaternions (or matrices, with ``axes=(-2, -1)``) with a subnormal
    component, scaled on the host by an exact power of two into the normal range (the CPU
    backend flushes subnormal inputs to zero, which would turn them into NaN or a wrong
    rotation); other input is returned unchanged."""
    a = np.asarray(q)
    m = np.abs(a).max(axis=axes, keepdims=True)
    if not np.any((a != 0) & (np.abs(a) < np.finfo(a.dtype).tiny)):
        return q
    _, e = np.frexp(np.where(m > 0, m, 1.0))
    return jnp.asarray(np.ldexp(a, -e).astype(a.dtype))


def _refuse_zero_quaternions(q: np.ndarray, name: str) -> None:
    flat = q.reshape(-1, 4)
    bad = ~np.all(np.isfinite(flat), axis=-1) | np.all(flat == 0, axis=-1)
    first = arrays.first_true(bad, q.shape[:-1])
    if first is not None:
        i, where = first
        raise ValueError(
            f"`{name}` at index {where} cannot be normalised (zero or non-finite): "
            f"{flat[i].tolist()}"
        )
