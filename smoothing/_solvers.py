"""The iterative means' optimistix solvers of this package (private): Riemannian Newton as
an optimistix root finder, `NewtonMean`, on the problem of `newton_root` (the geodesic
mean's default, docs/design.md §5.2), `FixedPointIteration` (Manton's iteration) and
`TangentFixedPoint` (IRLS).

Imported when a solve is traced (optimistix is imported here, not at ``import smoothing``).

Newton's unknown is the mean's quaternion itself, and the root function is the gradient
Σ w_k log(xᵀR_k) with the unit-norm condition (`newton_root`): four equations in four
unknowns, so that optimistix's ``ImplicitAdjoint`` differentiates the mean through it. The
function also returns, as its auxiliary output, the rest of the same pass over the data
(the cost and the Hessian), from which `NewtonMean` takes its step and decides to stop:
one pass per step, and no pass for the termination test.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array

from lie import quaternion as quat

from ._reduce import fused_sums
from ._solve import solve_sym3, step_is_small

# The Newton pass normalises each relative quaternion by two Newton steps for 1/‖a‖ from 1
# (cheap operations that XLA fuses): exact to rounding for |‖q‖² − 1| ≤ UNIT_TOL (the
# error after them is about (3/8)·ε⁴ relative, 1e-13 at ε = 1e-3). Validation accepts 1e-6
# (float64) and 3.5e-4 (float32); a set with a quaternion further off is not converged.
UNIT_TOL = 1e-3
# The predicted-convergence test (`predicted_step`) is used only when no sample lies within
# this angle of π (the log's cut locus, where a small move changes a log by 2π) and the
# step is below _STEP_LIMIT rad (so that the neglected third-order terms are tiny).
_CUT_MARGIN = 0.05
_COS_CUT = math.sin(0.5 * _CUT_MARGIN)  # cos((π − margin)/2)
_STEP_LIMIT = 1e-2
#: Relative accuracy of κ in `lie.quaternion.unit_log_terms` (per dtype size): the
#: Hessian's relative error η.
HESSIAN_ACCURACY = {4: 1.5e-6, 8: 5e-11}


class NewtonPass(NamedTuple):
    """What one pass over the data gives at an estimate x, each (*b,) (or tuples)."""

    gradient: tuple  # Σ w_k ω_k (three components)
    cost: Array  # Σ w_k θ_k²
    hessian: tuple  # H's distinct entries (xx, xy, xz, yy, yz, zz)
    floor: Array  # Σ w_k (θ_k/2)cot(θ_k/2) ≤ H's smallest eigenvalue
    near_cut: Array  # Σ w_k over the samples with θ_k > π − _CUT_MARGIN

    @property
    def step(self) -> tuple[Array, Array, Array]:
        """The Newton step δ = H⁻¹ Σ w_k ω_k (three components)."""
        return solve_sym3(*self.hessian, *self.gradient)


def newton_pass(x: Array, q: Array, w: Array) -> NewtonPass:
    """The cost, gradient and Hessian at the estimates x (*b, 4) for sets of unit
    quaternions q (*b, N, 4) with weights w (*b, N): one fused pass over the data.

    With ω_k = log(xᵀR_k), the gradient of f = ½ Σ w_k θ_k² along x·exp(δ) is −Σ w_k ω_k
    and its Riemannian Hessian is H = Σ w_k (I + c_k K_k²) = Σ w_k [(1 − c_k θ_k²) I +
    c_k ω_k ω_kᵀ], K_k = [ω_k]×, c = (1 − (θ/2)cot(θ/2))/θ² (the symmetric part of J_l⁻¹,
    docs/design.md §5.2). H's eigenvalues per sample are 1 along ω_k and (θ_k/2)cot(θ_k/2)
    ∈ (0, 1] across it, so H is positive definite and δ = H⁻¹ Σ w_k ω_k a descent
    direction. On the relative quaternions (w_k, v_k) = x⁻¹q_k (w_k ≥ 0): ω_k = s(w_k) v_k,
    1 − c_k θ_k² = s(w_k) w_k / 2 and c_k ω_k ω_kᵀ = κ(w_k) v_k v_kᵀ, with the polynomials
    s and κ of `lie.quaternion.unit_log_terms`: no division, square root or branch per
    sample.
    """
    a = quat.relative(x[..., None, :], q)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    # 1/‖a‖ by two Newton steps from 1 (see `UNIT_TOL`), and the sign that makes w ≥ 0
    # (log(a) = log(−a)).
    m2 = aw * aw + ax * ax + ay * ay + az * az
    y = 1.5 - 0.5 * m2
    scale = jnp.where(aw < 0, -1.0, 1.0) * y * (1.5 - 0.5 * m2 * y * y)
    aw, ax, ay, az = scale * aw, scale * ax, scale * ay, scale * az
    s, kappa = quat.unit_log_terms(aw)
    wk, ws = w * kappa, w * s
    near = jnp.where(aw < _COS_CUT, w, jnp.zeros_like(w))
    hxx, hxy, hxz, hyy, hyz, hzz, gx, gy, gz, cost, floor, near_cut = fused_sums(
        wk * ax * ax,
        wk * ax * ay,
        wk * ax * az,
        wk * ay * ay,
        wk * ay * az,
        wk * az * az,
        ws * ax,
        ws * ay,
        ws * az,
        ws * s * (ax * ax + ay * ay + az * az),
        ws * aw,
        near,
    )
    floor = 0.5 * floor
    h = (floor + hxx, hxy, hxz, floor + hyy, hyz, floor + hzz)
    return NewtonPass((gx, gy, gz), cost, h, floor, near_cut)


def predicted_step(p: NewtonPass, step: tuple, w_sum: Array, dtype) -> Array:
    """A bound (*b,) on the next Newton step after taking the step of `p`, from `p` alone
    (so a solve can stop without another pass over the data), or +∞ where it is not valid.

    After x₁ = x·exp(δ), with Hδ = Σ w_k ω_k, the gradient is Σ w_k log(exp(−δ)exp(ω_k)) =
    ½ (Hδ) × δ + r: the first-order terms cancel (Σ_k w_k J_l⁻¹(ω_k) = H − ½[Hδ]×) and r
    collects the second-order terms of each log in δ, ‖r_k‖ ≤ θ_k‖δ‖²/8 for θ_k < π − 0.05
    (measured; ≤ θ/12 near 0). With Σ w_k θ_k ≤ (Σ w_k · Σ w_k θ_k²)^½ and ‖H⁻¹‖ ≤
    1/floor, the next step is at most (½‖(Hδ) × δ‖ + ‖δ‖² (Σ w_k · cost)^½ / 6) / floor,
    plus η·(Σ w_k / floor)‖δ‖ for the Hessian's relative accuracy η. The bound is doubled
    (for H's change from x to x₁ and the third-order terms of ‖δ‖ ≤ 1e-2), and is +∞ when
    a sample lies within 0.05 rad of the cut locus θ = π or ‖δ‖ > 1e-2.
    """
    dx, dy, dz = step
    hxx, hxy, hxz, hyy, hyz, hzz = p.hessian
    hx = hxx * dx + hxy * dy + hxz * dz
    hy = hxy * dx + hyy * dy + hyz * dz
    hz = hxz * dx + hyz * dy + hzz * dz
    cx, cy, cz = hy * dz - hz * dy, hz * dx - hx * dz, hx * dy - hy * dx
    d2 = dx * dx + dy * dy + dz * dz
    eta = HESSIAN_ACCURACY[jnp.dtype(dtype).itemsize]
    bound = (
        0.5 * jnp.sqrt(cx * cx + cy * cy + cz * cz)
        + d2 * jnp.sqrt(w_sum * p.cost) / 6.0
        + eta * w_sum * jnp.sqrt(d2)
    ) / p.floor
    valid = (p.near_cut == 0) & (d2 <= _STEP_LIMIT**2)
    return jnp.where(valid, 2.0 * bound, jnp.inf)


def newton_root(x: Array, args: tuple) -> Any:
    """The root function of the geodesic mean, with its pass.

    F(x) = (Σ w_k log(xᵀR_k), (‖x‖² − 1)/2) for a quaternion x (4,): four equations in
    four unknowns, zero at the mean (unit). The logs do not see x's scale (the pass's
    normalisation is exact to first order), which the last equation fixes, so that F's
    Jacobian is invertible where the Hessian H is and implicit differentiation gives the
    mean a tangent of the sphere.

    Arguments:
        x: the estimate (4,).
        args: (unit quaternions q (N, 4), weights w (N,)).

    Returns:
        (F(x) (4,), the `NewtonPass` at x).
    """
    q, w = args
    p = newton_pass(x, q, w)
    scale = 0.5 * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3] - 1.0)
    return jnp.stack([*p.gradient, scale], axis=-1), p


class _NewtonState(eqx.Module):
    # Vectors in the tangent space are kept as three scalars (as in `newton_pass`): under
    # vmap, elementwise code on them fuses, where stacked (3,) rows are concatenations.
    x: Array  # the accepted estimate (4,)
    cost: Array  # its cost
    step: tuple  # its Newton step (three components)
    alpha: Array  # the fraction of that step the next trial takes
    offset: tuple  # the sum of the steps taken from the start to the trial (three)
    active: Array  # still iterating
    done: Array  # stopped, converged: the last trial moved by its step is the result


def _where(c: Array, a: tuple, b: tuple) -> tuple:
    return tuple(jnp.where(c, ai, bi) for ai, bi in zip(a, b, strict=True))


def _axpy(alpha, x: tuple, y: tuple) -> tuple:
    return tuple(alpha * xi + yi for xi, yi in zip(x, y, strict=True))


class NewtonMean(optx.AbstractRootFinder):
    """Riemannian Newton with a descent safeguard, for the root function `newton_root`.

    Each step evaluates the root function once, at the trial y (the first is y₀): its
    auxiliary `NewtonPass` gives the cost and the Newton step δ = H⁻¹ Σ w_k ω_k. A trial
    is accepted when its cost does not exceed the accepted estimate's (up to rounding): it
    becomes the estimate x, and the next trial is x·exp(δ). A refused trial halves the
    step from x. The solve stops, converged, once an accepted trial's step, or the bound
    `predicted_step` on the step after it, is below atol + rtol·|y| in every component
    (`step_is_small`; y the sum of the steps taken from the start); the solution is that
    trial moved by its step. A non-finite cost or step stops it, not converged (the
    solution is the last accepted estimate). So the termination test needs no pass of its
    own.

    ``options``: ``skip`` (a bool: do not iterate; not converged) and ``w_sum`` (Σ w_k,
    for the bound).
    """

    rtol: float
    atol: float
    norm: Callable = optx.max_norm

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        del fn, args, f_struct, aux_struct, tags
        zero = (jnp.zeros((), y.dtype),) * 3
        return _NewtonState(
            x=y,
            cost=jnp.full((), jnp.inf, y.dtype),
            step=zero,
            alpha=jnp.ones((), y.dtype),
            offset=zero,
            active=~jnp.asarray(options["skip"]),
            done=jnp.asarray(False),
        )

    def step(self, fn, y, args, options, state, tags):
        del tags
        _, p = fn(y, args)
        dt = p.step
        # The two costs are sums of N terms: a trial may exceed the current cost by a few
        # hundred ulps of rounding and still count as no increase.
        slack = 1.0 + 256 * jnp.finfo(y.dtype).eps
        ok = jnp.isfinite(p.cost + dt[0] + dt[1] + dt[2])  # NaN or ±inf anywhere
        accept = state.active & ok & (p.cost <= slack * state.cost)
        offset = _where(accept, _axpy(state.alpha, state.step, state.offset), state.offset)
        x = jnp.where(accept, y, state.x)
        cost = jnp.where(accept, p.cost, state.cost)
        d = _where(accept, dt, state.step)
        alpha = jnp.where(accept, jnp.ones_like(state.alpha), 0.5 * state.alpha)
        bound = predicted_step(p, dt, options["w_sum"], y.dtype)
        now = accept & (
            step_is_small(dt, offset, self.rtol, self.atol)
            | step_is_small((bound,) * 3, _axpy(1.0, dt, offset), self.rtol, self.atol)
        )
        active = state.active & ok & ~now
        # The next trial; for a solve that has just converged, its solution. Products of
        # unit quaternions: unit to rounding, no renormalisation needed.
        moved = quat.multiply(x, quat.exp(jnp.stack([alpha * di for di in d], axis=-1)))
        y_next = jnp.where(active | now, moved, y)
        new = _NewtonState(x, cost, d, alpha, offset, active, state.done | now)
        return y_next, new, p

    def terminate(self, fn, y, args, options, state, tags):
        del fn, y, args, options, tags
        result = optx.RESULTS.where(
            state.active | state.done, optx.RESULTS.successful, optx.RESULTS.nonlinear_divergence
        )
        return ~state.active, result

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        del fn, args, options, tags, result
        return jnp.where(state.done, y, state.x), aux, {}


def newton_solve(x0: Array, q: Array, w: Array, skip: Array, cfg: tuple) -> Any:
    """`NewtonMean` on one set from x0 (4,): q (N, 4), w (N,), skip () -> the optimistix
    solution (its value: the mean (4,), unit)."""
    max_steps, rtol, atol = cfg
    sol: optx.Solution[Array, Any] = optx.root_find(
        newton_root,
        NewtonMean(rtol=rtol, atol=atol),
        x0,
        args=(q, w),
        options={"skip": skip, "w_sum": jnp.sum(w)},
        has_aux=True,
        max_steps=max_steps,
        adjoint=optx.ImplicitAdjoint(),
        throw=False,
    )
    return sol


class FixedPointIteration(optx.FixedPointIteration):
    """``optimistix.FixedPointIteration`` whose state has the dtype of y: the stock one
    starts its error estimate as a default-precision ∞, which does not match a float32 y
    when float64 is enabled (the loop's carry must keep its types)."""

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        state = super().init(fn, y, args, options, f_struct, aux_struct, tags)
        return jax.tree.map(lambda a: a.astype(y.dtype), state)


class _StepState(eqx.Module):
    offset: tuple  # the sum of the steps taken from the start (three components)
    small: Array  # the last step was below the tolerance


class TangentFixedPoint(optx.AbstractFixedPointSolver):
    """Fixed-point iteration y ← fn(y) for a map that moves a quaternion y by a tangent
    step, returned as ``fn``'s auxiliary output (three components): the stop test is
    `step_is_small` on that step (every component below atol + rtol·|s|, s the sum of the
    steps taken from the start, the step applied), as for `NewtonMean`, where
    ``FixedPointIteration`` would compare quaternion components."""

    rtol: float
    atol: float
    norm: Callable = optx.max_norm

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        del fn, args, options, f_struct, aux_struct, tags
        return _StepState((jnp.zeros((), y.dtype),) * 3, jnp.asarray(False))

    def step(self, fn, y, args, options, state, tags):
        del options, tags
        new_y, step = fn(y, args)
        offset = tuple(o + d for o, d in zip(state.offset, step, strict=True))
        return new_y, _StepState(offset, step_is_small(step, offset, self.rtol, self.atol)), step

    def terminate(self, fn, y, args, options, state, tags):
        del fn, y, args, options, tags
        return state.small, optx.RESULTS.successful

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        del fn, args, options, state, tags, result
        return y, aux, {}


def fixed_point_solve(fn: Callable, y0: Array, args: tuple, solver: Any) -> Any:
    """``optimistix.fixed_point`` of y ↦ fn(y, args) from y0 with `solver` (a
    `TangentFixedPoint`, whose ``fn`` returns its step as auxiliary output, or a
    `FixedPointIteration`) and its ``max_steps`` (a pair). Returns the solution."""
    solver, max_steps = solver
    return optx.fixed_point(
        fn,
        solver,
        y0,
        args=args,
        has_aux=isinstance(solver, TangentFixedPoint),
        max_steps=max_steps,
        adjoint=optx.ImplicitAdjoint(),
        throw=False,
    )
