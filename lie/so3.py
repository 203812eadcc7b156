"""SO(3): 3D rotations as unit quaternions.

Conventions (the same everywhere in lietraj):

- Quaternions are Hamilton, unit, stored **scalar first**: ``wxyz``,
  q = (cos θ/2, sin θ/2 · n̂). Every quaternion the library returns has w ≥ 0
  (q and −q are the same rotation; w ≥ 0 is the canonical choice).
- The tangent is the rotation vector ω ∈ R³ with ‖ω‖ = θ, the angle.
- Perturbations are on the right: R exp(δ). Jacobians follow that convention.
- Batch axes lead and broadcast like numpy: an `SO3` of batch shape (B, N) holds a
  (B, N, 4) array.
"""

from __future__ import annotations

import functools
import math
from typing import Any, ClassVar, final

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import _numerics as nm
from . import _optional, arrays, checks, euler
from . import kinematics as kin
from . import quaternion as quat
from ._base import Group, _checked
from ._polar import nearest_rotation_matrix
from .compilation import kernel

__all__ = [
    "SO3",
    "geodesic_distance",
    "hat",
    "so3_left_jacobian",
    "so3_left_jacobian_inverse",
    "so3_right_jacobian",
    "so3_right_jacobian_inverse",
    "vee",
]


@final
class SO3(Group):
    """A batch of 3D rotations, held as unit quaternions ``wxyz`` of shape (*batch, 4).

    An immutable JAX pytree with one leaf, so it passes through `jax.jit`, `jax.vmap`
    and `jax.grad`. Batch axes lead and broadcast like numpy. ``len(R)`` and iteration run
    over the first batch axis; ``R[i]`` indexes the batch.

    Construct it with `SO3.exp` (alias `from_rotvec`), `SO3.from_matrix`,
    `SO3.from_wxyz`, `SO3.from_xyzw`, `SO3.from_euler`, `SO3.identity`,
    `SO3.sample_uniform`, or from scipy and jaxlie (`SO3.from_scipy`, `SO3.from_jaxlie`;
    these and `as_scipy`/`as_jaxlie` raise `ImportError` when the package is missing).
    ``SO3(wxyz=q)`` wraps the array as it is, without normalising or checking it; with
    validation on (`lie.checks`), the first method that uses it reports a non-unit
    quaternion.

    Gradients: ``jax.grad`` of a function of an `SO3` returns an `SO3` whose ``wxyz`` is
    the cotangent ∂f/∂q, which is not a rotation (do not use its methods). For the
    gradient in the tangent space, ∂f(R exp(δ))/∂δ at δ = 0, use `lie.manifold.grad`, and
    take optimiser steps with `lie.manifold.rplus`.

    Arguments:
        wxyz: unit quaternions, scalar first, shape (*batch, 4).
    """

    tangent_dim: ClassVar[int] = 3
    parameter_dim: ClassVar[int] = 4
    matrix_dim: ClassVar[int] = 3
    _tangent_name: ClassVar[str] = "omega"

    wxyz: Float[Array, "*batch 4"]

    def __init__(self, *args: Any, wxyz: Any = None):
        if args or wxyz is None:
            raise TypeError(
                "SO3 takes its quaternion by keyword, scalar first: SO3(wxyz=q); "
                "SO3.from_wxyz(q) also normalises, SO3.from_xyzw(q) reads scipy's order"
            )
        self.wxyz = arrays.as_float_array(wxyz, "wxyz", (4,))

    # ---- kernels ---------------------------------------------------------------------------
    @classmethod
    def _from_parameters(cls, params: Array) -> SO3:
        # Internal results skip `__init__` (which converts and checks user input) and come
        # through the pytree path, as every SO3 that `jax.jit` returns does.
        return _tree().unflatten((params,))

    @classmethod
    def _exp(cls, tangent: Array) -> SO3:
        return cls._from_parameters(quat.exp(tangent))

    def _log(self) -> Array:
        return quat.log(self.wxyz)

    def _inverse(self) -> SO3:
        return self._from_parameters(quat.conjugate(self.wxyz))

    def _compose(self, other: SO3) -> SO3:
        return self._from_parameters(quat.compose(self.wxyz, other.wxyz))

    def _apply(self, points: Array) -> Array:
        return quat.rotate(self.wxyz, points)

    def _as_matrix(self) -> Array:
        return quat.as_matrix(self.wxyz)

    def _adjoint(self) -> Array:
        return quat.as_matrix(self.wxyz)

    def _invalid(self, atol: float) -> Array:
        q = self.wxyz
        norm = jnp.sqrt(jnp.sum(q * q, axis=-1))
        return ~(jnp.abs(norm - 1.0) <= atol)  # NaN compares False, so NaN is invalid

    def parameters(self) -> Float[Array, "*batch 4"]:
        """The quaternions ``wxyz``, shape (*batch, 4)."""
        return self.wxyz

    def parts(self) -> tuple[SO3, None]:
        """(self, None): a rotation has no translation."""
        return self, None

    @classmethod
    def from_parts(cls, rotation: SO3, translation: Array | None = None) -> SO3:
        """`rotation` itself (`translation` must be None); the inverse of `parts`."""
        if translation is not None:
            raise ValueError("an SO3 has no translation: use SE3.from_parts")
        if not isinstance(rotation, SO3):
            raise ValueError(f"`rotation` must be an SO3, got {type(rotation).__name__}")
        return rotation

    def normalize(self) -> SO3:
        """Re-normalises the quaternions to unit length, with w ≥ 0 (robust at any scale)."""
        return self._from_parameters(quat.normalize(self.wxyz))

    # ---- constructors ----------------------------------------------------------------------
    @classmethod
    def identity(cls, batch_shape: tuple[int, ...] = (), dtype: Any = None) -> SO3:
        """The identity rotation, broadcast to `batch_shape`.

        Arguments:
            batch_shape: the batch shape of the result.
            dtype: a float dtype (default: float64 with x64 enabled, else float32).
        """
        q = jnp.zeros((*batch_shape, 4), arrays.default_float(dtype)).at[..., 0].set(1.0)
        return cls._from_parameters(q)

    @classmethod
    def exp(cls, omega: Any) -> SO3:
        """The exponential map: rotation vector → rotation.

        Arguments:
            omega: rotation vectors, shape (*batch, 3); ‖ω‖ is the angle in radians, any
                size (angles beyond 2π wrap around; the result is a unit quaternion for
                every finite ω).

        Returns:
            An `SO3` of batch shape (*batch,), with w ≥ 0.
        """
        omega = checks.check_finite(arrays.as_float_array(omega, "omega", (3,)), "omega")
        return cls._exp(omega)

    @classmethod
    def from_rotvec(cls, rotvec: Any) -> SO3:
        """Rotation from rotation vectors (scipy's name for `SO3.exp`); shape (*batch, 3)."""
        rotvec = checks.check_finite(arrays.as_float_array(rotvec, "rotvec", (3,)), "rotvec")
        return cls._exp(rotvec)

    @classmethod
    def from_matrix(cls, matrix: Any, project: bool = False) -> SO3:
        """Rotation from 3×3 rotation matrices (Shepperd's method, stable at all angles).

        Matrices that are not rotations are refused: a non-positive determinant (a
        reflection, or a singular matrix such as 0), a non-finite entry, or, without
        `project`, an orthogonality error max|MᵀM − I| above
        ``lie.tolerance(dtype, "rotation_matrix")`` (1e-3 in float32, 1e-4 in float64).
        Concrete input raises `ValueError` naming the first such matrix; under `jit` those
        elements are NaN.

        Arguments:
            matrix: shape (*batch, 3, 3).
            project: if False (default) the input must be orthonormal within the tolerance
                above; the result is then a rotation close to it (to first order in the
                deviation). If True, the input is first replaced by the nearest rotation
                matrix in the Frobenius norm (`lie.nearest_rotation_matrix`: SVD with the
                determinant sign corrected, and a derivative that stays finite at exact
                rotations), at the price of an SVD per matrix; any matrix with a positive
                determinant (relative to its scale) is accepted, at any finite scale
                (s·R for s from the smallest to the largest normal float: the matrix is
                scaled by a power of two before its determinant and SVD are formed).

        Returns:
            An `SO3` of batch shape (*batch,), with w ≥ 0.

        Raises:
            ValueError: for a wrong shape or dtype, or concrete matrices that are not
                rotations (see above).
        """
        m = arrays.as_float_array(matrix, "matrix", (3, 3))
        tol = nm.tolerance(m.dtype, "rotation_matrix")
        if arrays.is_concrete(m):
            _refuse_non_rotations(np.asarray(m), tol, project)
            if project:  # (without `project` the input has entries of size 1)
                m = _rescale_subnormal(m, axes=(-2, -1))
        checks.check_rotation_matrix(m, "matrix", orthogonal=not project)
        return cls._from_parameters(_from_matrix(m, tol, project))

    @classmethod
    def from_wxyz(cls, wxyz: Any) -> SO3:
        """Rotation from quaternions in scalar-first order, normalised to unit length.

        Arguments:
            wxyz: quaternions (w, x, y, z), shape (*batch, 4), any non-zero finite length
                (normalised robustly: 1e-200 and 1e200 work); the sign is made canonical
                (w ≥ 0). A zero or non-finite quaternion raises `ValueError` when concrete
                and gives NaN under `jit`.

        Returns:
            An `SO3` of batch shape (*batch,).
        """
        q = arrays.as_float_array(wxyz, "wxyz", (4,))
        if arrays.is_concrete(q):
            _refuse_zero_quaternions(np.asarray(q), "wxyz")
            q = _rescale_subnormal(q)
        checks.check_nonzero_quaternion(q, "wxyz")
        return cls._from_parameters(quat.normalize(q))

    @classmethod
    def from_xyzw(cls, xyzw: Any) -> SO3:
        """Rotation from quaternions in scalar-last order (scipy's), normalised.

        Arguments:
            xyzw: quaternions (x, y, z, w), shape (*batch, 4), any non-zero finite length.

        Returns:
            An `SO3` of batch shape (*batch,), with w ≥ 0.
        """
        q = arrays.as_float_array(xyzw, "xyzw", (4,))
        if arrays.is_concrete(q):
            _refuse_zero_quaternions(np.asarray(q), "xyzw")
            q = _rescale_subnormal(q)
        checks.check_nonzero_quaternion(q, "xyzw")
        return cls._from_parameters(quat.normalize(jnp.roll(q, 1, axis=-1)))

    @classmethod
    def sample_uniform(
        cls, key: Array, batch_shape: tuple[int, ...] = (), dtype: Any = None
    ) -> SO3:
        """Rotations drawn uniformly (Haar measure) from SO(3).

        Arguments:
            key: a `jax.random` key.
            batch_shape: the batch shape of the result.
            dtype: a float dtype (default: the default float dtype).
        """
        q = jax.random.normal(key, (*batch_shape, 4), arrays.default_float(dtype))
        return cls._from_parameters(quat.normalize(q))

    @classmethod
    def from_euler(cls, seq: str, angles: Any, degrees: bool = False) -> SO3:
        """Rotation from Euler angles, in scipy's conventions (`Rotation.from_euler`).

        Arguments:
            seq: one to three axes from ``"xyz"``: lower case for extrinsic rotations
                (about the fixed axes, ``"xyz"`` with angles (a, b, c) is
                R_z(c) R_y(b) R_x(a)), upper case for intrinsic ones (about the moving
                axes, ``"XYZ"`` is R_x(a) R_y(b) R_z(c)); consecutive axes differ.
            angles: shape (*batch, len(seq)).
            degrees: whether the angles are in degrees (default radians).

        Returns:
            An `SO3` of batch shape (*batch,), with w ≥ 0.
        """
        axes, _ = euler.parse_sequence(seq)
        a = checks.check_finite(arrays.as_float_array(angles, "angles", (len(axes),)), "angles")
        if degrees:
            a = a * (math.pi / 180.0)
        return cls._from_parameters(euler.from_euler(seq, a))

    @classmethod
    def from_scipy(cls, rotation: Any) -> SO3:
        """From a ``scipy.spatial.transform.Rotation`` (one rotation or a stack).

        Arguments:
            rotation: a scipy `Rotation` of shape (*batch,) (() for a single rotation).

        Returns:
            An `SO3` of batch shape (*batch,) in the default float dtype.
        """
        rotation_class = _optional.scipy_rotation("SO3.from_scipy")
        _optional.expect(rotation, rotation_class, "rotation", "scipy.spatial.transform.Rotation")
        return cls.from_xyzw(np.asarray(rotation.as_quat()))

    @classmethod
    def from_jaxlie(cls, rotation: Any) -> SO3:
        """From a ``jaxlie.SO3`` (works under `jit`); the sign is made canonical (w ≥ 0).

        Arguments:
            rotation: a `jaxlie.SO3` whose ``wxyz`` has shape (*batch, 4).

        Returns:
            An `SO3` of batch shape (*batch,).
        """
        return cls.from_wxyz(_optional.jaxlie_instance(rotation, "SO3", "rotation").wxyz)

    # ---- conversions -----------------------------------------------------------------------
    @_checked
    def as_euler(self, seq: str, degrees: bool = False) -> Float[Array, "*batch 3"]:
        """Euler angles in scipy's conventions (`Rotation.as_euler`); see `from_euler`.

        The first and third angles are in [−π, π], the second in [0, π] for proper Euler
        sequences (first axis = third, e.g. ``"zxz"``) and in [−π/2, π/2] for Tait–Bryan
        ones (e.g. ``"xyz"``). At gimbal lock (second angle 0 or π, resp. ±π/2) only the
        sum or difference of the other two is determined: the third angle is then 0 (as
        in scipy, without a warning). Differentiable away from gimbal lock.

        Arguments:
            seq: three axes, ``"xyz"``-style (extrinsic) or ``"XYZ"``-style (intrinsic).
            degrees: return degrees instead of radians.

        Returns:
            Angles, shape (*batch, 3).
        """
        euler.parse_sequence(seq, (3,))
        angles = euler.as_euler(seq, self.wxyz)
        return angles * (180.0 / math.pi) if degrees else angles

    @_checked
    def as_scipy(self) -> Any:
        """This rotation as a ``scipy.spatial.transform.Rotation`` (float64).

        A batch of shape () gives a single rotation, (N,) a stack; more batch axes need a
        scipy whose `Rotation` accepts them (1.17 does).
        """
        rotation = _optional.scipy_rotation("SO3.as_scipy")
        return rotation.from_quat(np.asarray(self.as_xyzw(), np.float64))

    @_checked
    def as_jaxlie(self) -> Any:
        """This rotation as a ``jaxlie.SO3`` (the same ``wxyz``; works under `jit`)."""
        return _optional.jaxlie("SO3.as_jaxlie").SO3(wxyz=self.wxyz)

    def as_xyzw(self) -> Float[Array, "*batch 4"]:
        """The quaternions in scalar-last order (scipy's), shape (*batch, 4)."""
        return jnp.roll(self.wxyz, -1, axis=-1)

    def as_rotvec(self) -> Float[Array, "*batch 3"]:
        """Rotation vectors (scipy's name for `log`), shape (*batch, 3), angle in [0, π]."""
        return self.log()


@functools.cache
def _tree() -> Any:
    """SO3's pytree structure (one leaf), taken once from an element built by `__init__`."""
    return jax.tree_util.tree_structure(SO3(wxyz=np.array([1.0, 0.0, 0.0, 0.0])))


# ---------------------------------------------------------------------------------------
# Refusing non-rotations.


@functools.partial(kernel, static_argnames=("tol", "project"))
def _from_matrix(m: Array, tol: float, project: bool) -> Array:
    """Quaternions of rotation matrices; refused elements (see `SO3.from_matrix`) are NaN."""
    bad = checks.non_rotation_mask(m, tol, project)
    # Refused elements become NaN matrices, so every later value of theirs is NaN.
    m = jnp.where(bad[..., None, None], jnp.nan, m)
    if project:  # (the SVD is accurate at any scale; only the mask's det needed scaling)
        m = nearest_rotation_matrix(m)
    return quat.from_matrix(m)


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


# ---------------------------------------------------------------------------------------
# Free functions.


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


def geodesic_distance(a: SO3, b: SO3) -> Float[Array, "*batch"]:
    """The geodesic distance d(a, b) = ‖log(a⁻¹b)‖: the relative angle, in [0, π].

    Computed as 2 atan2(‖v‖, |w|) of the relative quaternion (accurate at all angles). Its
    gradient at a = b is finite (0 for bit-identical rotations). The distance is not
    differentiable there: use the squared distance ‖log(a⁻¹b)‖² for smooth objectives.
    A non-finite element gives NaN in that element.

    Arguments:
        a, b: `SO3` with broadcastable batch shapes.

    Returns:
        Angles in radians, shape broadcast(a.batch_shape, b.batch_shape).
    """
    if not isinstance(a, SO3) or not isinstance(b, SO3):
        raise ValueError(f"`a` and `b` must be SO3, got {type(a).__name__} and {type(b).__name__}")
    checks.check_group(a, "a")
    checks.check_group(b, "b")
    a, b = a._broadcast_pair(b, ("a", "b"))
    return quat.angle(quat.relative(a.wxyz, b.wxyz))
