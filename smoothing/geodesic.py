"""The geodesic (Karcher / maximum-likelihood) mean: Newton's method (the optimistix root
finder `_solvers.NewtonMean`, or any optimistix solver), and Manton's iteration
(``optimistix.FixedPointIteration``).

Conventions: Hamilton quaternions, scalar first (``wxyz``), w ≥ 0 on output; rotation
vectors ω with ‖ω‖ = angle; right perturbation R·exp(δ). Every average reduces over the
**last batch axis**; an `SE3` input gets its translations averaged by the weighted mean.

The geodesic mean minimises Σ w_k θ(R, R_k)², θ(R, R_k) = ‖log(RᵀR_k)‖. It is unique
when the data lie inside a geodesic ball of radius π/2 (Manton 2004; Hartley et al. 2013,
Thm. 4); see docs/design.md §5.

Per-sample work is written on the four quaternion components as separate (N,) arrays
(`relative_logs`, `_solvers.newton_pass`): elementwise code over them and plain sums fuse
into one pass over the data on the CPU. The Newton pass evaluates the log and the
Hessian's coefficient as polynomials in the relative quaternion's scalar part (no division
or square root per sample, `lie.quaternion.unit_log_terms`), so that a Newton step costs
about one chordal pass plus a log. Every solve runs per set under ``jax.vmap``
(`_solve`).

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
    check_flag,
    finish,
    is_number,
    mask_bad_weights,
    nan_where,
    prepare_iterative,
    translation_mean,
    unit,
)
from ._reduce import fused_sums
from ._solve import chart_point, finite_rows, per_set, solve_sym3
from .closed_form import (
    QUATERNION_SQUARINGS,
    aligned_sum,
    chordal_from_moments,
    dominant_quaternion,
    second_moments,
)

if TYPE_CHECKING:  # imported where a solve is traced, not at `import smoothing`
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
    r = relative_logs(chart_point(q0, delta), q)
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
    r = relative_logs(chart_point(q0, delta), q)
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
    mean = quat.canonical(chart_point(q0, sol.value))
    info = {
        "num_steps": sol.stats["num_steps"],
        "converged": (sol.result == optx.RESULTS.successful) & finite_rows(mean),
    }
    return mean, info


# The one compiled entry point of this module: `jit(solver=True)` (`equinox.filter_jit`
# with the solver compile options, docs/design.md §6.4) traces array arguments and treats
# everything else (solver objects, adjoints, flags) as static, so any optimistix solver can
# be passed without a hand-written "hashable or not" fallback.
@jit(solver=True)
def _geodesic_kernel(q, w, t, q_init, cfg):
    import optimistix as optx

    init_mode, solver, max_steps, rtol, atol, adjoint, throw, structured, return_info = cfg
    w, scale, bad = mask_bad_weights(w)
    # R₀ is held fixed under differentiation: the mean does not depend on it, and the
    # gradients differentiate the stationarity condition at the solution.
    batch = q.shape[:-2]
    n = q.shape[-2]
    qf, wf, bf = q.reshape(-1, n, 4), w.reshape(-1, n), bad.reshape(-1)
    qi = None if q_init is None else q_init.reshape(-1, 4)
    if solver is None:
        from . import _solvers

        x0, non_unit = jax.lax.stop_gradient(start_wxyz(init_mode, qi, qf, wf, _solvers.UNIT_TOL))
        sol = per_set(
            lambda a, b, c, d: _solvers.newton_solve(a, b, c, d, (max_steps, rtol, atol)),
            x0,
            qf,
            wf,
            bf,
        )
        mean = quat.canonical(sol.value)
        ok = (sol.result == optx.RESULTS.successful) & ~non_unit
        if throw:
            mean = eqx.error_if(
                mean,
                ~(ok | bf),
                "geodesic_mean: Newton's method did not converge (or a rotation is not a unit "
                f"quaternion to {_solvers.UNIT_TOL:g})",
            )
        info = {"num_steps": sol.stats["num_steps"], "converged": ok & finite_rows(mean)}
    else:
        q0 = jax.lax.stop_gradient(start_wxyz(init_mode, qi, qf, wf))
        reduced = structured and isinstance(solver, optx.GaussNewton)
        mean, info = jax.vmap(
            lambda a, b, c: _geodesic_solve(a, b, c, solver, max_steps, adjoint, throw, reduced)
        )(q0, qf, wf)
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

    **Default solver** (``solver=None``): Newton's method on SO(3) from R₀ = `init`, an
    optimistix root finder of this package (``optimistix.root_find`` of Σ w_k ω_k = 0 over
    the mean's quaternion; `smoothing._solvers.NewtonMean`). Each step is one fused pass
    over the data at the current estimate R: the logs ω_k = log(RᵀR_k), the cost Σ w_k θ_k²,
    the gradient Σ w_k ω_k and the exact Riemannian Hessian H = Σ w_k [(1 − c_k θ_k²) I +
    c_k ω_k ω_kᵀ], c = (1 − (θ/2)cot(θ/2))/θ², which is positive definite for θ_k < π; the
    step is R ← R exp(H⁻¹ Σ w_k ω_k). A step that would increase the cost is halved until
    it does not. Newton converges quadratically: from the quaternion mean at an RMS spread of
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
    stationarity condition Σ w_k ω_k = 0 at the solution (optimistix's
    ``ImplicitAdjoint``, forward and reverse mode; with an optimistix solver its
    `adjoint`).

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
            (same iterates, an autodiff Jacobian and a QR solve over the N residuals; kept
            for comparison). Ignored by the default solver.

    Returns:
        An `SO3` (or `SE3`) of batch shape (*b,); with ``return_info`` a pair (mean, info).
    """
    throw, structured = check_flag(throw, "throw"), check_flag(structured, "structured")
    return_info = check_flag(return_info, "return_info")
    p = prepare_iterative(R, weights, init, max_steps, rtol, atol, default_init="quaternion")
    if solver is not None or adjoint is not None:
        import optimistix as optx  # here, not at `import smoothing` (see the top)
    if solver is None:
        if adjoint is not None and not isinstance(adjoint, optx.ImplicitAdjoint):
            raise ValueError(
                "`adjoint` applies to optimistix solvers: the default Newton solver always "
                "differentiates implicitly; pass e.g. solver=optimistix.GaussNewton(rtol, atol)"
            )
        adjoint = None
    else:
        kinds = (optx.AbstractLeastSquaresSolver, optx.AbstractMinimiser)
        if not isinstance(solver, kinds):
            raise ValueError(
                "`solver` must be None (Newton's method) or an optimistix least-squares "
                f"solver or minimiser, e.g. optimistix.GaussNewton(rtol, atol); got {solver!r}"
            )
        if adjoint is None:
            adjoint = optx.ImplicitAdjoint()
        elif not isinstance(adjoint, optx.AbstractAdjoint):
            raise ValueError(f"`adjoint` must be an optimistix adjoint, got {adjoint!r}")
    flags = (bool(throw), bool(structured), bool(return_info))
    cfg = (p.init_mode, solver, p.max_steps, p.rtol, p.atol, adjoint, *flags)
    mean, t_mean, info = _geodesic_kernel(p.q, p.w, p.t, p.q_init, cfg)
    return finish(p.cls, mean, t_mean, info, return_info)


def _manton_map(x: Array, args: tuple) -> Array:
    """Manton's step x ↦ x·exp(Σ w_k ω_k), ω_k = log(xᵀR_k), for one set (args: q (N, 4),
    normalised weights (N,)), normalised: the map does not see x's scale, so its fixed
    point is differentiable (the Jacobian of x − map(x) is the identity along x)."""
    q, wn = args
    r = relative_logs(x, q)
    step = jnp.stack(fused_sums(wn * r.x, wn * r.y, wn * r.z), axis=-1)
    return quat.normalize(quat.multiply(x, quat.exp(step)))


@jit(solver=True)
def _manton_kernel(q, w, t, q_init, cfg):
    import optimistix as optx

    from . import _solvers

    init_mode, max_steps, tol = cfg
    w, _, bad = mask_bad_weights(w)
    q0 = jax.lax.stop_gradient(start_wxyz(init_mode, q_init, q, w))
    wn = w / jnp.sum(w, axis=-1, keepdims=True)
    batch = q.shape[:-2]
    n = q.shape[-2]
    # A set stops once its step angle |δ| is below tol: ‖x − x·exp(δ)‖ = 2 sin(|δ|/4).
    fpi = _solvers.FixedPointIteration(0.0, 2.0 * math.sin(0.25 * tol), optx.two_norm)
    sol = per_set(
        lambda *a: _solvers.fixed_point_solve(_manton_map, a[0], a[1:], (fpi, max_steps)),
        q0.reshape(-1, 4),
        q.reshape(-1, n, 4),
        wn.reshape(-1, n),
    )
    qm = quat.canonical(sol.value.reshape((*batch, 4)))
    ok = (sol.result == optx.RESULTS.successful).reshape(batch) & finite_rows(qm)
    info = {"num_steps": sol.stats["num_steps"].reshape(batch), "converged": ok & ~bad}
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
    grows with the spread. ``optimistix.fixed_point`` with ``FixedPointIteration`` on the
    quaternion, per set under ``vmap``; differentiable (forward and reverse mode) by
    optimistix's ``ImplicitAdjoint``.

    Arguments:
        R: an `SO3` of batch shape (*b, N), or an `SE3`.
        weights: non-negative weights of shape (*b, N), default uniform.
        init: ``"quaternion"`` (default), ``"chordal"`` or an `SO3` of batch shape (*b,).
        max_steps: the iteration limit.
        tol: a set stops when its step angle is below this (default
            ``lie.tolerance(dtype, "solve")``: 1e-9 in float64, 1e-6 in float32).
        return_info: also return a dict with ``num_steps`` (the iterations, i.e. passes
            over the data) and ``converged`` (False for a set whose mean is not finite),
            each (*b,).

    Returns:
        An `SO3` (or `SE3`) of batch shape (*b,); with ``return_info`` a pair (mean, info).
    """
    if tol is not None and not (is_number(tol) and 0 < tol < np.inf):
        raise ValueError(f"`tol` must be a finite positive number, got {tol!r}")
    return_info = check_flag(return_info, "return_info")
    p = prepare_iterative(R, weights, init, max_steps, tol, tol, min_steps=0)
    mean, t_mean, info = _manton_kernel(p.q, p.w, p.t, p.q_init, (p.init_mode, p.max_steps, p.atol))
    return finish(p.cls, mean, t_mean, info, return_info)


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
