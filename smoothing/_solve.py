"""The iterative means' shared solver parts (private): 3×3 solves, the stopping test and
implicit differentiation of a mean through its stationarity condition.

The iterative means (`geodesic_mean`, `robust_mean`) run their own ``lax.while_loop`` on
a whole batch of sets at once: per iteration one fused pass over the data, the step in
the tangent space at the current estimate x (right perturbation x·exp(δ)), and a
per-set stopping test. A loop written once compiles in a fraction of the time of a
general-purpose solver, which traces its step several times.

``jax.grad`` cannot differentiate a ``while_loop``; the means are differentiated instead
through the condition that defines them (the implicit function theorem): a mean m of the
data (q, w) and parameters p satisfies Φ(m; q, w, p) = 0, a 3-vector in the tangent space
at m. Perturbing the data moves m to m·exp(η) with

    (∂Φ/∂δ) η = −(∂Φ/∂q · q̇ + ∂Φ/∂w · ẇ + ∂Φ/∂p · ṗ),

∂Φ/∂δ the derivative of δ ↦ Φ(m·exp(δ)) at 0 (3×3). `implicit` attaches exactly this
tangent to a mean computed by any loop (``jax.custom_jvp``: forward and reverse mode).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import jax
import jax.numpy as jnp
from jaxtyping import Array

from lie import quaternion as quat

__all__ = ["finite_rows", "implicit", "solve3", "solve_sym3", "step_is_small"]


def finite_rows(x: Array) -> Array:
    """(*b,) True where the row x[..., :] of x (*b, d) is finite in every component."""
    return jnp.all(jnp.isfinite(x), axis=-1)


def solve_sym3(a, b, c, d, e, f, gx, gy, gz) -> tuple[Array, Array, Array]:
    """The components of H⁻¹g for the symmetric 3×3 H = [[a, b, c], [b, d, e], [c, e, f]]
    and g, all given by their entries (arrays of shape (*,)), by the adjugate, written out.

    A few fused scalar operations per set, where a batched `jnp.linalg.solve` of 3×3
    systems is a pivoted LU (a larger program, slower for one small system). Returned as
    three arrays, not stacked: XLA's CPU backend emits a stack of computed operands as a
    concatenation that evaluates each operand's whole expression per element (a large
    program). The callers' H are positive definite, close to (Σ w_k) I near a mean.
    """
    A, B, C = d * f - e * e, c * e - b * f, b * e - c * d
    D, E, F = a * f - c * c, b * c - a * e, a * d - b * b
    inv_det = 1.0 / (a * A + b * B + c * C)
    return (
        (A * gx + B * gy + C * gz) * inv_det,
        (B * gx + D * gy + E * gz) * inv_det,
        (C * gx + E * gy + F * gz) * inv_det,
    )


def solve3(m: Array, g: Array) -> Array:
    """m⁻¹g for 3×3 matrices m (*, 3, 3) and vectors g (*, 3), by Cramer's rule (the
    columns of m⁻¹ are cross products of m's rows, divided by the determinant)."""
    r0, r1, r2 = m[..., 0, :], m[..., 1, :], m[..., 2, :]
    c0, c1, c2 = jnp.cross(r1, r2), jnp.cross(r2, r0), jnp.cross(r0, r1)
    det = jnp.sum(r0 * c0, axis=-1, keepdims=True)
    return (c0 * g[..., :1] + c1 * g[..., 1:2] + c2 * g[..., 2:]) / det


def step_is_small(step: tuple, offset: tuple, rtol: float, atol: float) -> Array:
    """(*b,) True where every component of the step (three arrays (*b,)) is below
    atol + rtol·|y|, y (three arrays) the sum of the steps taken from the start
    (optimistix's Cauchy test in the step, in the max norm). A NaN step is not small."""
    small = [jnp.abs(s) < atol + rtol * jnp.abs(y) for s, y in zip(step, offset, strict=True)]
    return small[0] & small[1] & small[2]


# Φ(m (B, 4), q (B, N, 4), w (B, N), params) -> (B, 3): the stationarity condition.
Stationarity = Callable[..., Array]


@partial(jax.custom_jvp, nondiff_argnums=(0,))
def implicit(stationarity: Stationarity, m: Array, q: Array, w: Array, params: tuple) -> Array:
    """The mean m (B, 4) itself, differentiated as the root of Φ = `stationarity`.

    Arguments:
        stationarity: Φ(m, q, w, params) -> (B, 3), zero at the mean; a module-level
            function (it is a static argument).
        m: the mean of each set (B, 4), as computed by a loop (held constant: its own
            tangent is ignored, the tangent comes from the data).
        q: the sets' quaternions (B, N, 4); w: their weights (B, N).
        params: a tuple of further floating-point arrays Φ depends on (e.g. a threshold).

    Returns:
        m, with the tangent of the implicit function theorem.
    """
    return m


@implicit.defjvp
def _implicit_jvp(stationarity, primals, tangents):
    m, q, w, params = primals
    _, dq, dw, dparams = tangents
    m = jax.lax.stop_gradient(m)

    def in_chart(delta):  # Φ at m·exp(δ), for the 3×3 chart Jacobian at δ = 0
        return stationarity(quat.multiply(m, quat.exp(delta)), q, w, params)

    zero = jnp.zeros((*m.shape[:-1], 3), m.dtype)
    basis = jnp.eye(3, dtype=m.dtype)
    # Column i of ∂Φ/∂δ for every set at once: the tangent along e_i in every set.
    cols = jax.vmap(lambda e: jax.jvp(in_chart, (zero,), (jnp.broadcast_to(e, zero.shape),))[1])(
        basis
    )
    jac = jnp.moveaxis(cols, 0, -1)  # (B, 3, 3), [b, :, i] = column i
    _, rhs = jax.jvp(lambda a, b, c: stationarity(m, a, b, c), (q, w, params), (dq, dw, dparams))
    eta = -solve3(jac, rhs)
    # d/dt m·exp(tη) at t = 0 = m ⊗ (0, η/2).
    dm = quat.multiply(m, jnp.concatenate([jnp.zeros_like(eta[..., :1]), 0.5 * eta], axis=-1))
    return m, dm
