"""The iterative means' shared solver parts (private): the chart the optimistix solves work
in, 3×3 solves and the stopping test.

Every iterative mean (`geodesic_mean`, `manton_mean`, `robust_mean`) is an optimistix
solve (``optimistix.root_find``, ``fixed_point`` or ``least_squares``), one set at a time
under ``jax.vmap`` (so a batch of sets is one solve, each set stopping on its own), over
the mean's quaternion (Newton, Manton, IRLS) or, for optimistix's least-squares solvers,
the tangent coordinate δ of the estimate R₀·exp(δ) around a fixed start R₀. The problems are
square, so the means are differentiated by optimistix's ``ImplicitAdjoint`` through the
condition that defines them (forward and reverse mode); the start is held fixed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jaxtyping import Array

from lie import quaternion as quat

__all__ = ["chart_point", "finite_rows", "per_set", "solve_sym3", "step_is_small"]


def chart_point(q0: Array, delta: Array) -> Array:
    """R₀·exp(δ): the unit quaternion (*, 4) of the chart coordinates δ (*, 3) at q0."""
    return quat.multiply(q0, quat.exp(delta))


def per_set(solve: Callable, *sets: Any) -> Any:
    """`solve` of each set: ``jax.vmap`` over the leading axis of every argument (B, ...);
    a batch of one set is solved unbatched (its loop then has no per-iteration selects of
    the batched carry) and given the axis back."""
    if jax.tree.leaves(sets)[0].shape[0] != 1:
        return jax.vmap(solve)(*sets)
    out = solve(*jax.tree.map(lambda a: a[0], sets))
    return jax.tree.map(lambda a: jnp.asarray(a)[None], out)


def finite_rows(x: Array) -> Array:
    """(*b,) True where the row x[..., :] of x (*b, d) is finite in every component."""
    return jnp.all(jnp.isfinite(x), axis=-1)


def solve_sym3(a, b, c, d, e, f, gx, gy, gz) -> tuple[Array, Array, Array]:
    """The components of H⁻¹g for the symmetric 3×3 H = [[a, b, c], [b, d, e], [c, e, f]]
    and g, all given by their entries (arrays of shape (*,)), by the adjugate, written out.

    A few fused scalar operations per set, where a batched `jnp.linalg.solve` of 3×3
    systems is a pivoted LU (a larger program, for one small system). Returned as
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


def step_is_small(step: tuple, offset: tuple, rtol: float, atol: float) -> Array:
    """(*b,) True where every component of the step (three arrays (*b,)) is below
    atol + rtol·|y|, y (three arrays) the offset of the estimate from the start (optimistix's
    Cauchy test in the step, in the max norm). A NaN step is not small."""
    small = [jnp.abs(s) < atol + rtol * jnp.abs(y) for s, y in zip(step, offset, strict=True)]
    return small[0] & small[1] & small[2]
