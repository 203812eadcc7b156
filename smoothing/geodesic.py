"""The geodesic (Karcher / maximum-likelihood) mean: Newton's method (or any optimistix
solver), and Manton's iteration.

Conventions: Hamilton quaternions, scalar first (``wxyz``), w ≥ 0 on output; rotation
vectors ω with ‖ω‖ = angle; right perturbation R·exp(δ). Every average reduces over the
**last batch axis**; an `SE3` input gets its translations averaged by the weighted mean.

The geodesic mean minimises Σ w_k θ(R, R_k)², θ(R, R_k) = ‖log(RᵀR_k)‖. It is unique
when the data lie inside a geodesic ball of radius π/2 (Manton 2004; Hartley et al. 2013,
Thm. 4); see docs/design.md §5.

Per-sample work is written on the four quaternion components as separate (N,) arrays
(`relative_logs`, `newton_pass`): elementwise code over them and plain sums fuse into one
pass over the data on the CPU. The Newton pass evaluates the log and the Hessian's
coefficient as polynomials in the relative quaternion's scalar part (no division or square
root per sample, `_unit_log`), so that a Newton step costs about one chordal pass plus a
log.

Bad input: see docs/smoothing.md ("bad input → what you get").
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NamedTuple, TypeVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

import lie
from lie import kinematics as kin
from lie import quaternion as quat
from lie.compilation import jit

from ._input import (
    finish,
    mask_bad_weights,
    nan_where,
    prepare_iterative,
    translation_mean,
    unit,
)
from ._reduce import fused_sums
from ._solve import finite_rows, implicit, solve_sym3, step_is_small
from ._unit_log import HESSIAN_ACCURACY, unit_log_terms
from .closed_form import (
    QUATERNION_SQUARINGS,
    aligned_sum,
    chordal_from_moments,
    dominant_quaternion,
    second_moments,
)

if TYPE_CHECKING:  # imported where used: optimistix adds ~0.13 s to `import`
    import optimistix as optx

__all__ = ["geodesic_mean", "manton_mean"]

G = TypeVar("G", bound=lie.Group)


class RelativeLogs(NamedTuple):
    """ω_k = log(c⁻¹ q_k) component-wise, each (N,), with what the steps reuse."""

    x: Array
    y: Array
    z: Array
    theta2: Array  # θ_k² = ‖ω_k‖²
    w: Array  # scalar part of c⁻¹ q_k, made ≥ 0
    factor: Array  # s_k = θ_k / ‖v_k‖, so that ω_k = s_k v_k


def _jl_inv_coefficient(r, dtype):
    """c(θ) = (1 − (θ/2)cot(θ/2))/θ² of J_l⁻¹ = I − ½K + cK² per sample, from the
    relative logs' quaternion parts (θ/2)cot(θ/2) = factor·w; its limit 1/12 below the
    small-angle threshold (double where: the unused branch stays finite)."""
    small = r.theta2 < lie.tolerance(dtype, "small_angle")
    t2_safe = jnp.where(small, jnp.ones_like(r.theta2), r.theta2)
    return jnp.where(small, 1.0 / 12.0, (1.0 - 0.5 * r.factor * r.w) / t2_safe)


def relative_logs(centre: Array, q: Array) -> RelativeLogs:
    """log(centre⁻¹ q_k) for centres (*b, 4) and quaternions q (*b, N, 4) of any non-zero
    norm (the log is scale invariant), as component arrays (*b, N)."""
    # (1, 4) against (N, 4): the conjugate is taken once, not per sample.
    a = quat.relative(centre[..., None, :], q)
    sign = jnp.where(a[..., 0] < 0, -1.0, 1.0)  # log(a) = log(−a): work with w ≥ 0
    aw, ax, ay, az = sign * a[..., 0], sign * a[..., 1], sign * a[..., 2], sign * a[..., 3]
    n2 = ax * ax + ay * ay + az * az
    s = quat.log_factor(aw, n2)
    return RelativeLogs(s * ax, s * ay, s * az, s * s * n2, aw, s)


def start_wxyz(
    init_mode: str, q_init: Array | None, q: Array, w: Array, unit_tol: float | None = None
) -> Any:
    """The start R₀ (*b, 4), unit but not made canonical: the quaternion or chordal mean,
    or the given rotations.

    With `unit_tol`, also (*b,) whether a set has a quaternion with |‖q‖² − 1| > unit_tol
    (counted in the start's pass over the data; in a pass of its own for a given start),
    and returns (R₀, those flags).
    """
    if init_mode == "array":
        assert q_init is not None
        x0 = quat.normalize(q_init)
        if unit_tol is None:
            return x0
        m2 = q[..., 0] ** 2 + q[..., 1] ** 2 + q[..., 2] ** 2 + q[..., 3] ** 2
        far = jnp.where(jnp.abs(m2 - 1.0) > unit_tol, 1.0, 0.0).astype(q.dtype)
        (count,) = fused_sums(far)
        return x0, count > 0
    if unit_tol is None:
        m = second_moments(q, w)
    else:
        m, count = second_moments(q, w, unit_tol=unit_tol)
    if init_mode == "quaternion":
        # `quaternion_mean_wxyz` without its final `quat.normalize` (robust at any scale, a
        # larger program). The aligned sum has norm ≤ Σw ≤ N (weights ≤ 1 after
        # `mask_bad_weights`), and its component along the reference e (S's dominant
        # eigenvector, S = Σ w q qᵀ) is Σ w|q·e| ≥ Σ w(q·e)² = eᵀSe ≥ tr(S)/4 = Σw/4:
        # `unit` suffices.
        ref = dominant_quaternion(m, 0, QUATERNION_SQUARINGS)
        x0 = unit(aligned_sum(q, w, ref))
    else:
        x0 = chordal_from_moments(m)
    return x0 if unit_tol is None else (x0, count > 0)


# ---------------------------------------------------------------------------------------
# The default solver: Riemannian Newton with a descent safeguard, in one while_loop.

# The Newton pass normalises each relative quaternion by two Newton steps for 1/‖a‖ from 1
# (cheap operations that XLA fuses): exact to rounding for |‖q‖² − 1| ≤ _UNIT_TOL (the
# error after them is about (3/8)·ε⁴ relative, 1e-13 at ε = 1e-3). Validation accepts 1e-6
# (float64) and 3.5e-4 (float32); a set with a quaternion further off is not converged.
_UNIT_TOL = 1e-3
# The predicted-convergence test (`predicted_step`) is used only when no sample lies within
# this angle of π (the log's cut locus, where a small move changes a log by 2π) and the
# step is below _STEP_LIMIT rad (so that the neglected third-order terms are tiny).
_CUT_MARGIN = 0.05
_COS_CUT = math.sin(0.5 * _CUT_MARGIN)  # cos((π − margin)/2)
_STEP_LIMIT = 1e-2


class NewtonPass(NamedTuple):
    """What one pass over the data gives at an estimate x, each (B,) (or tuples of them)."""

    cost: Array  # Σ w_k θ_k²
    step: tuple  # δ = H⁻¹ Σ w_k ω_k (three components)
    hessian: tuple  # H's distinct entries (xx, xy, xz, yy, yz, zz)
    floor: Array  # Σ w_k (θ_k/2)cot(θ_k/2) ≤ H's smallest eigenvalue
    near_cut: Array  # Σ w_k over the samples with θ_k > π − _CUT_MARGIN


def newton_pass(x: Array, q: Array, w: Array) -> NewtonPass:
    """The cost, Newton step and Hessian at the estimates x (B, 4) for sets of unit
    quaternions q (B, N, 4) with weights w (B, N): one fused pass over the data.

    With ω_k = log(xᵀR_k), the gradient of f = ½ Σ w_k θ_k² along x·exp(δ) is −Σ w_k ω_k
    and its Riemannian Hessian is H = Σ w_k (I + c_k K_k²) = Σ w_k [(1 − c_k θ_k²) I +
    c_k ω_k ω_kᵀ], K_k = [ω_k]×, c = (1 − (θ/2)cot(θ/2))/θ² (the symmetric part of J_l⁻¹,
    docs/design.md §5.2). H's eigenvalues per sample are 1 along ω_k and (θ_k/2)cot(θ_k/2)
    ∈ (0, 1] across it, so H is positive definite and δ = H⁻¹ Σ w_k ω_k a descent
    direction. On the relative quaternions (w_k, v_k) = x⁻¹q_k (w_k ≥ 0): ω_k = s(w_k) v_k,
    1 − c_k θ_k² = s(w_k) w_k / 2 and c_k ω_k ω_kᵀ = κ(w_k) v_k v_kᵀ, with the polynomials
    s and κ of `unit_log_terms`: no division, square root or branch per sample.
    """
    a = quat.relative(x[..., None, :], q)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    # 1/‖a‖ by two Newton steps from 1 (see `_UNIT_TOL`), and the sign that makes w ≥ 0
    # (log(a) = log(−a)).
    m2 = aw * aw + ax * ax + ay * ay + az * az
    y = 1.5 - 0.5 * m2
    scale = jnp.where(aw < 0, -1.0, 1.0) * y * (1.5 - 0.5 * m2 * y * y)
    aw, ax, ay, az = scale * aw, scale * ax, scale * ay, scale * az
    s, kappa = unit_log_terms(aw)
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
    return NewtonPass(cost, solve_sym3(*h, gx, gy, gz), h, floor, near_cut)


def predicted_step(p: NewtonPass, w_sum: Array, dtype) -> Array:
    """A bound (B,) on the next Newton step after taking the step of `p`, from `p` alone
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
    dx, dy, dz = p.step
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


def newton_steps(q, w, x0, skip, max_steps: int, rtol: float, atol: float):
    """Newton's method for the geodesic means of sets of unit quaternions q (B, N, 4),
    w (B, N) from x0 (B, 4).

    Each iteration evaluates `newton_pass` once, at a trial point (the first is x0). A
    trial is accepted when its cost does not exceed the current estimate's (up to
    rounding): it becomes the estimate x, with its Newton step δ, and the next trial is
    x·exp(δ). A refused trial halves the step from x. A set stops, converged, once an
    accepted point's step, or the bound `predicted_step` on the step after it, is below the
    tolerance (`step_is_small`); its result is that point moved by its step. A set whose
    cost or step is not finite stops, not converged; sets flagged in `skip` (B,) are not
    iterated.

    Returns:
        (means (B, 4), passes over the data per set (B,), converged (B,)).
    """
    # The two costs are sums of N terms: a trial may exceed the current cost by a few
    # hundred ulps of rounding and still count as no increase.
    slack = 1.0 + 256 * jnp.finfo(q.dtype).eps
    batch = x0.shape[:-1]
    w_sum = jnp.sum(w, axis=-1)

    def cond(state):
        i, *_, active, _ = state
        return (i < max_steps) & jnp.any(active)

    def body(state):
        i, trial, x, f, d, y, alpha, steps, active, done = state
        p = newton_pass(trial, q, w)
        ft, dt = p.cost, p.step
        # NaN or ±inf anywhere in the cost or the step makes this sum non-finite.
        ok = jnp.isfinite(ft + dt[0] + dt[1] + dt[2])
        accept = active & ok & (ft <= slack * f)
        y = tuple(jnp.where(accept, yi + alpha * di, yi) for yi, di in zip(y, d, strict=True))
        x = jnp.where(accept[..., None], trial, x)
        f = jnp.where(accept, ft, f)
        d = tuple(jnp.where(accept, a, b) for a, b in zip(dt, d, strict=True))
        alpha = jnp.where(accept, jnp.ones_like(alpha), 0.5 * alpha)
        bound = predicted_step(p, w_sum, q.dtype)
        after = tuple(yi + di for yi, di in zip(y, dt, strict=True))
        now = accept & (
            step_is_small(dt, y, rtol, atol) | step_is_small((bound,) * 3, after, rtol, atol)
        )
        steps = steps + active.astype(steps.dtype)
        active = active & ok & ~now
        # The next trial; for a set that has just converged, its result.
        moved = quat.multiply(x, quat.exp(jnp.stack([alpha * di for di in d], axis=-1)))
        trial = jnp.where((active | now)[..., None], moved, trial)
        return i + 1, trial, x, f, d, y, alpha, steps, active, done | now

    # f = ∞ and δ = 0: the first trial is x0, accepted if its cost and step are finite.
    zero = (jnp.zeros(batch, q.dtype),) * 3
    inf = jnp.full(batch, jnp.inf, q.dtype)
    steps0 = jnp.zeros(batch, jnp.int32)
    state = (
        jnp.asarray(0),
        x0,
        x0,
        inf,
        zero,
        zero,
        jnp.ones_like(inf),
        steps0,
        ~skip,
        skip & False,
    )
    _, trial, x, *_, steps, _, done = jax.lax.while_loop(cond, body, state)
    # Products of unit quaternions: unit to rounding, no renormalisation needed.
    return quat.canonical(jnp.where(done[..., None], trial, x)), steps, done


def geodesic_stationarity(m: Array, q: Array, w: Array, params: tuple) -> Array:
    """Σ w_k log(mᵀR_k) (B, 3): zero at the geodesic mean (`implicit`'s Φ)."""
    r = relative_logs(m, q)
    return jnp.stack(fused_sums(w * r.x, w * r.y, w * r.z), axis=-1)


def _reduced_step_impl(delta, q0, q, w):
    """The negated Gauss–Newton step, in chart coordinates, of the N-residual problem.

    Residuals r_k(δ) = √w_k ω_k(δ), ω_k = log(exp(−δ) A_k), A_k = R₀ᵀR_k. Their Jacobian is
    −√w_k J_l⁻¹(ω_k) J_r(δ) (left perturbation of log: log(exp(ε)exp(ω)) ≈ ω + J_l⁻¹(ω)ε,
    Barfoot 2017 §7.1.5; exp(δ + dδ) ≈ exp(δ) exp(J_r(δ)dδ)). With J_l⁻ᵀ = J_r⁻¹ and
    J_r⁻¹(ω)ω = ω the normal equations collapse to 3×3:
        JᵀJ = J_r(δ)ᵀ H J_r(δ),  H = Σ w_k J_r⁻¹(ω_k) J_l⁻¹(ω_k),  Jᵀr = −J_r(δ)ᵀ Σ w_k ω_k,
    and J_r⁻¹J_l⁻¹ = (I + cK²)² − K²/4 = I + β(ωωᵀ − θ²I) with K = [ω]×, K⁴ = −θ²K²,
    c = (1 − (θ/2)cot(θ/2))/θ² (the coefficient of J_l⁻¹, docs/design.md §2) and
    β = 2c − c²θ² − 1/4. The Gauss–Newton step is J_r(δ)⁻¹ H⁻¹ Σ w_k ω_k; this returns its
    negative, ρ(δ), a 3-vector. One pass over the data: ten sums of elementwise products
    (H has six distinct entries).
    """
    r = relative_logs(quat.multiply(q0, quat.exp(delta)), q)
    # (θ/2)cot(θ/2) = s·w/2, because tan(θ/2) = ‖v‖/w and s = θ/‖v‖. c enters H only
    # through βθ² and βωωᵀ, so its cancellation error ε/θ² near 0 costs O(ε) in H and the
    # limit 1/12 serves below the small-angle threshold.
    # Double-where: keep the unused branch finite so that its gradient is not NaN.
    c = _jl_inv_coefficient(r, q.dtype)
    wb = w * (2.0 * c - c * c * r.theta2 - 0.25)
    diag, hxx, hxy, hxz, hyy, hyz, hzz, gx, gy, gz = fused_sums(
        w - wb * r.theta2,
        wb * r.x * r.x,
        wb * r.x * r.y,
        wb * r.x * r.z,
        wb * r.y * r.y,
        wb * r.y * r.z,
        wb * r.z * r.z,
        w * r.x,
        w * r.y,
        w * r.z,
    )
    x = jnp.stack(solve_sym3(diag + hxx, hxy, hxz, diag + hyy, hyz, diag + hzz, gx, gy, gz))
    return -kin.jr_inv_apply(delta, x)


@jax.custom_jvp
def _reduced_residual(delta, q0, q, w):
    return _reduced_step_impl(delta, q0, q, w)


@_reduced_residual.defjvp
def _reduced_residual_jvp(primals, tangents):
    # Declared Jacobian dρ/dδ := I, so that optimistix's Gauss–Newton step −J⁻¹ρ is exactly
    # the Gauss–Newton step of the N-residual problem. Only the derivative in δ is
    # declared: optimistix differentiates this function only at first order in δ (the
    # solver's linearisation and the implicit adjoint's rewrite ∇_δ ½‖ρ‖² = ρ); the implicit
    # adjoint then differentiates ρ itself (this rule's primal), whose zero set is the
    # stationarity condition Σ w_k ω_k = 0, exactly.
    out = _reduced_step_impl(*primals)
    return out, tangents[0]


def _reduced_fn(delta, args):
    return _reduced_residual(delta, *args)


def _full_residual(delta, args):
    q0, q, w = args
    # Double-where: √w has an infinite derivative at w = 0.
    pos = w > 0
    sw = jnp.where(pos, jnp.sqrt(jnp.where(pos, w, jnp.ones_like(w))), jnp.zeros_like(w))
    r = relative_logs(quat.multiply(q0, quat.exp(delta)), q)
    return sw[:, None] * jnp.stack([r.x, r.y, r.z], axis=-1)


def _geodesic_solve(q0, q, w, solver, max_steps, adjoint, throw, reduced):
    """One set with an optimistix solver: q0 (4,), q (N, 4), w (N,) -> (mean (4,), info)."""
    import optimistix as optx

    sol: optx.Solution[Array, Any] = optx.least_squares(
        _reduced_fn if reduced else _full_residual,
        solver,
        jnp.zeros((3,), q.dtype),
        args=(q0, q, w),
        max_steps=max_steps,
        adjoint=adjoint,
        throw=throw,
    )
    mean = quat.canonical(quat.multiply(q0, quat.exp(sol.value)))
    info = {
        "num_steps": sol.stats["num_steps"],
        "converged": (sol.result == optx.RESULTS.successful) & finite_rows(mean),
    }
    return mean, info


# The one compiled entry point of this module. `lie.solver_jit` (`equinox.filter_jit` with
# the solver compile options, docs/design.md §6.4) traces array
# arguments and treats everything else (solver objects, adjoints, flags) as static, so any
# optimistix solver can be passed without a hand-written "hashable or not" fallback.
@jit(solver=True)
def _geodesic_kernel(q, w, t, q_init, cfg):
    init_mode, solver, max_steps, rtol, atol, adjoint, throw, structured, return_info = cfg
    w, scale, bad = mask_bad_weights(w)
    # R₀ is held fixed under differentiation: the mean does not depend on it, and the
    # gradients differentiate the stationarity condition at the solution.
    batch = q.shape[:-2]
    n = q.shape[-2]
    qf, wf, bf = q.reshape(-1, n, 4), w.reshape(-1, n), bad.reshape(-1)
    if solver is None:
        qi = None if q_init is None else q_init.reshape(-1, 4)
        x0, non_unit = jax.lax.stop_gradient(start_wxyz(init_mode, qi, qf, wf, _UNIT_TOL))
        m, steps, ok = newton_steps(qf, wf, x0, bf, max_steps, rtol, atol)
        ok = ok & ~non_unit
        if throw:
            m = eqx.error_if(
                m,
                ~(ok | bf),
                "geodesic_mean: Newton's method did not converge (or a rotation is not a unit "
                f"quaternion to {_UNIT_TOL:g})",
            )
        mean = implicit(geodesic_stationarity, jax.lax.stop_gradient(m), qf, wf, ())
        info = {"num_steps": steps, "converged": ok & finite_rows(mean)}
    else:
        import optimistix as optx

        q0 = jax.lax.stop_gradient(start_wxyz(init_mode, q_init, q, w))
        reduced = structured and isinstance(solver, optx.GaussNewton)
        mean, info = jax.vmap(
            lambda a, b, c: _geodesic_solve(a, b, c, solver, max_steps, adjoint, throw, reduced)
        )(q0.reshape(-1, 4), qf, wf)
    info = {k: v.reshape(batch) for k, v in info.items()}
    mean = mean.reshape((*batch, 4))
    info["converged"] = info["converged"] & ~bad
    if return_info:
        # One more pass over the data, only when asked for; reported for the weights as
        # given (the solve used them divided by `scale`).
        (cost,) = fused_sums(w * relative_logs(mean, q).theta2)
        info["cost"] = jnp.where(bad, jnp.nan, scale * cost)
        info["converged"] = info["converged"] & jnp.isfinite(info["cost"])
    return nan_where(bad, mean), translation_mean(t, w, bad), info


def geodesic_mean(
    R: G,
    weights: Float[ArrayLike, "*b N"] | None = None,
    *,
    solver: Any = None,
    init: Any = None,
    max_steps: int = 16,
    rtol: float | None = None,
    atol: float | None = None,
    adjoint: Any = None,
    throw: bool = False,
    return_info: bool = False,
    structured: bool = True,
) -> G | tuple[G, dict[str, Array]]:
    """Geodesic (Karcher / maximum-likelihood) mean: argmin_R Σ w_k θ(R, R_k)².

    The mean is unique (and the solve converges from the default start) when the data lie
    inside a geodesic ball of radius π/2; for wider sets it is a local minimiser near
    `init`.

    **Default solver** (``solver=None``): Newton's method on SO(3) from R₀ = `init`, in
    one ``lax.while_loop``. Each iteration is one fused pass over the data at the current
    estimate R: the logs ω_k = log(RᵀR_k), the cost Σ w_k θ_k², the gradient Σ w_k ω_k
    and the exact Riemannian Hessian H = Σ w_k [(1 − c_k θ_k²) I + c_k ω_k ω_kᵀ],
    c = (1 − (θ/2)cot(θ/2))/θ², which is positive definite for θ_k < π; the step is
    R ← R exp(H⁻¹ Σ w_k ω_k). A step that would increase the cost is halved until it
    does not. Newton converges quadratically: from the quaternion mean at an RMS spread of
    0.3 rad one update reaches about 1e-13 rad. The solve stops when a step is below the
    tolerance, or when a bound on the next step computed from the same pass is (valid
    when no sample is within 0.05 rad of π from the estimate; docs/design.md §5.2), and
    applies that last step: one or two passes over the data from a start near the mean.
    The pass assumes unit quaternions to 1e-3 (validation checks 1e-6 in float64): a set
    with a rotation further off is reported as not converged.

    **optimistix solvers** (``solver=`` an optimistix least-squares solver or minimiser):
    ``optimistix.least_squares`` over a tangent step δ around R₀ with residuals r_k(δ) =
    √w_k · log((R₀ exp δ)ᵀ R_k). A Gauss–Newton solver (``optimistix.GaussNewton``) is
    given an equivalent 3-residual problem: ρ(δ) = −J_r(δ)⁻¹ H_GN⁻¹ Σ w_k ω_k with
    declared Jacobian I, whose Gauss–Newton iterates are exactly those of the N residuals
    (the residual Jacobian has analytic −√w_k J_l⁻¹(ω_k) J_r(δ) blocks, so the normal
    equations are 3×3). Any other solver (e.g. ``LevenbergMarquardt``, ``BFGS``) gets
    the N residuals r_k. Gauss–Newton converges linearly here, at a rate of about E[θ²]/10
    per step: at an RMS spread of 0.3 rad, four steps from the quaternion mean reach
    1e-10 rad.

    Gradients (w.r.t. the rotations and the weights) use implicit differentiation of the
    stationarity condition Σ w_k ω_k = 0 at the solution (with the default solver a
    ``jax.custom_jvp``, forward and reverse mode; with optimistix its `adjoint`).

    Arguments:
        R: an `SO3` of batch shape (*b, N), or an `SE3`.
        weights: non-negative weights of shape (*b, N), default uniform.
        solver: None (default: Newton's method, above), or an optimistix least-squares
            solver or minimiser, e.g. ``optimistix.GaussNewton(rtol, atol)``.
        init: the start R₀: ``"quaternion"`` (default), ``"chordal"``, or an `SO3` of batch
            shape (*b,). It is held fixed under differentiation (the mean does not depend
            on it).
        max_steps: the step limit, counting the evaluation at the start (as optimistix
            does): ``max_steps=k`` applies at most k − 1 updates, plus the last pass's
            step when that pass finds convergence.
        rtol, atol: tolerances of the default solver (default
            ``lie.tolerance(dtype, "solve")``: 1e-9 in float64, 1e-6 in float32); the
            solve stops once every component of the step is below atol + rtol·|y|, y the
            sum of the steps taken from R₀. An optimistix solver has its own tolerances.
        adjoint: optimistix adjoint of an optimistix solver, default
            ``optimistix.ImplicitAdjoint()``. The default solver differentiates implicitly
            and accepts only None or ``optimistix.ImplicitAdjoint()``.
        throw: raise if the solve fails (does not converge within `max_steps`, or is not
            finite); under ``jit`` a runtime error (``equinox.error_if``, or optimistix's).
            Default False: check ``info["converged"]`` instead.
        return_info: also return a dict of arrays of shape (*b,): ``num_steps`` (the
            evaluations, i.e. passes over the data, including the one at the start and
            the final one that detects convergence; for an optimistix solver its step
            count), ``converged`` (bool; False whenever the mean or the cost is not
            finite, e.g. for bad weights under ``jit``) and ``cost`` (Σ w_k θ_k² at the
            result).
        structured: with an optimistix Gauss–Newton solver, use the equivalent
            3-residual problem (default True); False hands optimistix the N residuals r_k
            (same iterates, autodiff Jacobian and a QR solve: slower, kept for
            comparison). Ignored by the default solver.

    Returns:
        An `SO3` (or `SE3`) of batch shape (*b,); with ``return_info`` a pair (mean, info).
    """
    p = prepare_iterative(R, weights, init, max_steps, rtol, atol, default_init="quaternion")
    if solver is not None or adjoint is not None:
        import optimistix as optx  # only then: it adds ~0.13 s to the import of smoothing
    if solver is None:
        if adjoint is not None and not isinstance(adjoint, optx.ImplicitAdjoint):
            raise ValueError(
                "`adjoint` applies to optimistix solvers: the default Newton solver always "
                "differentiates implicitly; pass e.g. solver=optimistix.GaussNewton(rtol, atol)"
            )
        adjoint = None
    elif adjoint is None:
        adjoint = optx.ImplicitAdjoint()
    flags = (bool(throw), bool(structured), bool(return_info))
    cfg = (p.init_mode, solver, p.max_steps, p.rtol, p.atol, adjoint, *flags)
    mean, t_mean, info = _geodesic_kernel(p.q, p.w, p.t, p.q_init, cfg)
    return finish(p.cls, mean, t_mean, info, return_info)


def manton_steps(q: Array, wn: Array, q0: Array, max_steps: int, tol: float, bad: Array):
    """Manton's iteration on sets q (*b, N, 4) with normalised weights wn (*b, N) from q0.

    Returns (mean (*b, 4), iterations run (), converged (*b,)); sets flagged in `bad`
    (*b,) do not hold the loop back.
    """

    def step(qm):
        r = relative_logs(qm, q)
        delta = jnp.stack(fused_sums(wn * r.x, wn * r.y, wn * r.z), axis=-1)
        return quat.normalize(quat.multiply(qm, quat.exp(delta))), jnp.linalg.norm(delta, axis=-1)

    def cond(state):
        i, _, size = state
        return (i < max_steps) & jnp.any(size >= tol)

    def body(state):
        i, qm, _ = state
        qm, size = step(qm)
        # A non-finite step (NaN input) ends the loop for that set: it is not converged.
        size = jnp.where(bad | ~jnp.isfinite(size), jnp.zeros_like(size), size)
        return i + 1, qm, size

    size0 = jnp.full(q.shape[:-2], jnp.inf, q.dtype)
    n, qm, size = jax.lax.while_loop(cond, body, (jnp.asarray(0), q0, size0))
    return quat.canonical(qm), n, (size < tol) & finite_rows(qm)


@jit(solver=True)
def _manton_kernel(q, w, t, q_init, cfg):
    init_mode, max_steps, tol = cfg
    w, _, bad = mask_bad_weights(w)
    q0 = start_wxyz(init_mode, q_init, q, w)
    wn = w / jnp.sum(w, axis=-1, keepdims=True)
    qm, n, converged = manton_steps(q, wn, q0, max_steps, tol, bad)
    info = {"num_steps": n, "converged": converged & ~bad}
    return nan_where(bad, qm), translation_mean(t, w, bad), info


def manton_mean(
    R: G,
    weights: Float[ArrayLike, "*b N"] | None = None,
    *,
    init: Any = None,
    max_steps: int = 100,
    tol: float | None = None,
    return_info: bool = False,
) -> G | tuple[G, dict[str, Array]]:
    """Geodesic mean by Manton's fixed point R ← R exp(Σ w_k log(RᵀR_k) / Σ w_k).

    The classic baseline for `geodesic_mean` (Manton 2004): it converges to the unique mean
    when the data lie inside a geodesic ball of radius π/2, linearly, at a rate that
    grows with the spread. A ``lax.while_loop``: it supports ``jit``, ``vmap`` and
    forward-mode differentiation, but not ``jax.grad`` (use `geodesic_mean` for that).

    Arguments:
        R: an `SO3` of batch shape (*b, N), or an `SE3`.
        weights: non-negative weights of shape (*b, N), default uniform.
        init: ``"quaternion"`` (default), ``"chordal"`` or an `SO3` of batch shape (*b,).
        max_steps: the iteration limit.
        tol: stop when every set's step angle is below this (default
            ``lie.tolerance(dtype, "solve")``: 1e-9 in float64, 1e-6 in float32).
        return_info: also return a dict with ``num_steps`` of shape () (iterations run,
            shared by the batch) and ``converged`` of shape (*b,) (False for a set whose
            mean is not finite).

    Returns:
        An `SO3` (or `SE3`) of batch shape (*b,); with ``return_info`` a pair (mean, info).
    """
    if tol is not None and not (isinstance(tol, (int, float, np.floating)) and tol > 0):
        raise ValueError(f"`tol` must be a positive number, got {tol!r}")
    p = prepare_iterative(R, weights, init, max_steps, tol, tol, min_steps=0)
    mean, t_mean, info = _manton_kernel(p.q, p.w, p.t, p.q_init, (p.init_mode, p.max_steps, p.atol))
    return finish(p.cls, mean, t_mean, info, return_info)
