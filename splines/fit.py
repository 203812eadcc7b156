"""Fitting a uniform cubic cumulative B-spline to timed poses by nonlinear least squares.

The objective, over the control points R_k (and p_k for SE(3)):

    Σ_n ‖log(R(t_n)⁻¹ R_n)‖²/σ_R² + ‖p(t_n) − p_n‖²/σ_p²  +  λ_α ∫‖α‖² dt + λ_a ∫‖a‖² dt,

with α the body angular acceleration and a the linear acceleration of the spline; the
integrals use Gauss–Legendre quadrature with two points per knot interval (exact for the
translation part, whose acceleration is linear in each interval).

The objective's two forms (closed-form model and dense residuals) are in
`splines._fit_problem`. The default solver is `splines.banded_lm.BandedLevenbergMarquardt`
(through ``optimistix.least_squares``). Each residual depends
on the four control points of its knot interval, so with blocks of three control points
the Gauss–Newton normal equations are block tridiagonal; the rotation terms depend on the
control rotations only and the translation terms (an R³ cubic B-spline, linear in the
control translations) on the control translations only, so they form two independent
block-tridiagonal systems, solved together. The rotation residuals and their Jacobians are
written in closed form (the rate recursion of Sommer et al. 2020, differentiated with the
right Jacobian of the exponential map) for all samples and quadrature points at once, in
a scan whose body is compiled once, so the compiled program stays small. Problem sizes
are padded to power-of-two classes (masked), so fits whose numbers of samples and of
control points fall in the same classes share one compiled program.

Any optimistix least-squares solver can be passed instead (``solver=``); it minimises the
same objective, written with the public `CumulativeBSpline` methods, with a dense Jacobian.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

import lie
from lie.compilation import kernel

from . import _fit_problem as problem
from ._keys import check_solver, refuse_trajectory
from .bspline import CumulativeBSpline

__all__ = ["FitInfo", "FitProgress", "fit_bspline"]


class FitInfo(NamedTuple):
    """What the solver reports.

    Attributes:
        num_steps: solver steps taken (integer array).
        converged: whether the solver's convergence test ended the run and the result is
            finite (boolean array).
        cost: the final value of the objective (the sum of squared residuals).
    """

    num_steps: Int[Array, ""]
    converged: Bool[Array, ""]
    cost: Float[Array, ""]


class FitProgress(NamedTuple):
    """What `fit_bspline`'s progress callback receives after each solver step.

    Attributes:
        step: steps so far (one linearisation each).
        cost: the best value of the objective so far.
        step_size: max |δ| of the next step (radians: rotation steps of the control points).
        damping: the Levenberg–Marquardt damping μ of the next step.
        accepted: whether the point just evaluated lowered the cost.
    """

    step: int
    cost: float
    step_size: float
    damping: float
    accepted: bool


# ---------------------------------------------------------------------------------------
# Input validation (concrete values; fit_bspline runs on the host and compiles its solver).


def _first_bad(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask.reshape(mask.shape[0], -1).any(axis=-1))[0])


def _positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"`{name}` must be a positive number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"`{name}` must be positive and finite, got {value!r}")
    return v


def _smoothness(value) -> tuple[float, float]:
    try:
        lam_r, lam_p = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(
            f"`smoothness` must be a pair (λ_α, λ_a) of non-negative numbers, got {value!r}"
        ) from None
    for name, v in (("smoothness[0] (λ_α)", lam_r), ("smoothness[1] (λ_a)", lam_p)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"`{name}` must be non-negative and finite, got {v!r}")
    return lam_r, lam_p


def _check_inputs(times, poses, knot_spacing, max_steps):
    """The validated inputs, on the host in float64: (times (N,), quaternions (N, 4),
    translations (N, 3) or None, knot spacing, max_steps)."""
    if not isinstance(poses, lie.Group) or len(poses.batch_shape) != 1:
        raise ValueError(f"`poses` must be an SE3 or SO3 of batch shape (N,), got {poses!r}")
    rotation, translation = poses.parts()
    for leaf in (rotation.wxyz, translation):
        if leaf is not None and not lie.checks.is_concrete(leaf):
            raise TypeError(
                "fit_bspline runs its own compiled solver and needs concrete `poses`: call "
                "it outside jit/vmap/grad"
            )
    if not lie.checks.is_concrete(times):
        raise TypeError("fit_bspline needs concrete `times`: call it outside jit/vmap/grad")
    n = poses.batch_shape[0]
    t_in = np.asarray(times)
    if t_in.dtype.kind not in "fiu":
        raise ValueError(f"`times` must be real numbers (seconds), got dtype {t_in.dtype}")
    t = t_in.astype(np.float64)
    if t.shape != (n,):
        raise ValueError(f"`times` must have shape ({n},) to match `poses`, got {t.shape}")
    if n < 2:
        raise ValueError(f"fit_bspline needs at least two samples, got {n}")
    bad = ~np.isfinite(t)
    if bad.any():
        i = _first_bad(bad)
        raise ValueError(f"`times` must be finite: times[{i}] = {float(t[i])!r}")
    down = np.flatnonzero(t[1:] < t[:-1])
    if down.size:
        i = int(down[0]) + 1
        raise ValueError(
            f"`times` must be sorted (non-decreasing): times[{i}] = {float(t[i])!r} < "
            f"times[{i - 1}] = {float(t[i - 1])!r}"
        )
    dt = _positive("knot_spacing", knot_spacing)
    if t_in.dtype.kind == "f":
        # Times that arrive rounded (e.g. float32 epoch seconds) cannot be repaired here.
        ulp = float(np.spacing(np.max(np.abs(t_in)).astype(t_in.dtype)))
        if ulp > 1e-3 * dt:
            raise ValueError(
                f"`times` ({t_in.dtype}) resolve only {ulp:.3g} s at |t| = "
                f"{float(np.max(np.abs(t))):.6g} s, too coarse for knot_spacing = {dt:g}: "
                "pass float64 times (e.g. a numpy array) or offsets from a reference time"
            )
    if not t[-1] > t[0]:
        raise ValueError(f"`times` must span a positive interval, all are {float(t[0])!r}")
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)):
        raise ValueError(f"`max_steps` must be a positive integer, got {max_steps!r}")
    if max_steps < 1:
        raise ValueError(f"`max_steps` must be a positive integer, got {max_steps!r}")
    q = np.asarray(rotation.wxyz, np.float64)
    p = None if translation is None else np.asarray(translation, np.float64)
    for name, x in (("poses (rotation quaternions)", q), ("poses (translations)", p)):
        if x is None:
            continue
        bad = ~np.isfinite(x)
        if bad.any():
            i = _first_bad(bad)
            raise ValueError(f"`{name}` must be finite: element {i} is {x[i].tolist()}")
    norm = np.linalg.norm(q, axis=-1)
    if not np.all(norm > 0):
        i = _first_bad(~(norm > 0))
        raise ValueError(f"`poses` holds a zero quaternion at index {i}")
    if lie.checks.is_enabled():
        lie.checks.check_group(poses, "poses")
    return t, q, p, dt, int(max_steps)


# ---------------------------------------------------------------------------------------
# The default solver's compiled program.


class _Settings(NamedTuple):
    """The solver's traced settings (device scalars: changing them does not recompile)."""

    rtol: Array
    atol: Array
    damping: Array
    max_steps: Array


def _report(reporters: tuple[Callable[[FitProgress], None], ...], step, cost, size, mu, ok):
    """The host side of the progress callback: one `FitProgress` to every reporter."""
    progress = FitProgress(int(step), float(cost), float(size), float(mu), bool(ok))
    for reporter in reporters:
        reporter(progress)


def _solve(q0, p0, data, settings, *, n_blocks: int, se3: bool, report: tuple = ()):
    """The compiled fit: Levenberg–Marquardt from (q0, p0) on `data`.

    `report` (static) holds the progress reporters, called on the host after each step
    through `jax.debug.callback`. They are part of the program: each distinct tuple
    compiles its own (a user's callback costs one compilation; ``verbose`` alone reuses
    one program), and with none the loop contains no callback. The alternative, a
    module-level table of callbacks looked up by a traced token, compiled nothing new per
    callback but kept global state alive between calls.
    """
    # optimistix (through banded_lm) is imported on the first fit, not with `splines`.
    from .banded_lm import BandedLevenbergMarquardt, LMState, least_squares

    rtol, atol, damping, max_steps = settings
    progress = None
    if report:
        host = functools.partial(_report, report)

        def progress(s: LMState) -> None:
            jax.debug.callback(host, s.num_steps, s.cost, s.step_size, s.damping, s.accepted)

    solver = BandedLevenbergMarquardt(rtol=rtol, atol=atol, initial_damping=damping)
    spline_problem = problem.SplineProblem(n_blocks, se3)
    sol = least_squares(spline_problem, solver, (q0, p0), data, max_steps, progress)
    q, p = sol.value
    return q, p, FitInfo(sol.num_steps, sol.converged, sol.cost)


#: `_solve` compiled as a solver program (`lie.compilation`).
_run = kernel(_solve, static_argnames=("n_blocks", "se3", "report"), solver=True)


def fit_bspline(
    times,
    poses,
    knot_spacing: float,
    *,
    rotation_sigma: float = 1.0,
    translation_sigma: float = 1.0,
    smoothness: tuple[float, float] = (1e-4, 1e-4),
    solver=None,
    max_steps: int = 30,
    throw: bool = False,
    verbose: bool = False,
    callback: Callable[[FitProgress], None] | None = None,
):
    """Fits a uniform cubic cumulative B-spline to timed poses.

    Minimises Σ_n ‖log(R(t_n)⁻¹R_n)‖²/σ_R² + ‖p(t_n) − p_n‖²/σ_p²
    + λ_α ∫‖α‖² dt + λ_a ∫‖a‖² dt over the control points (α: body angular acceleration,
    a: linear acceleration; two Gauss–Legendre points per knot interval).

    The default solver is `splines.banded_lm.BandedLevenbergMarquardt` (Levenberg–Marquardt
    on block-tridiagonal normal equations, stopping tolerances ``lie.tolerance(dtype,
    "solve")``). It compiles once per dtype, pose type and size class: the numbers of
    samples and of control points rounded up to powers of two (padding is masked); the
    σ's, λ's, knot spacing and step limit are traced values. Times are handled in float64
    on the host, as offsets from the first time (positions likewise, from the first
    position), so epoch-scale times and large coordinates keep their precision in float32.

    Arguments:
        times: sample times in seconds, shape (N,): finite, sorted (non-decreasing:
            repeated times are allowed) and spanning a positive interval. Any real array;
            float64 keeps epoch-scale times exact (a float32 array too coarse for the knot
            spacing is refused).
        poses: an `SE3` (or `SO3`) of batch shape (N,), N ≥ 2, finite.
        knot_spacing: the spacing dt of the control points, seconds (> 0). The spline has
            M = ⌈(t_N − t_1)/dt⌉ + 3 control points and is valid on [t_1, t_1 + (M−3)·dt].
        rotation_sigma: σ_R, the expected rotation noise, radians (> 0).
        translation_sigma: σ_p, the expected position noise, in the poses' units (> 0).
        smoothness: (λ_α, λ_a) ≥ 0, the weights of ∫‖α‖² (rad²/s³) and ∫‖a‖² (units²/s³).
        solver: None for the default solver, or any optimistix least-squares solver (e.g.
            ``optimistix.LevenbergMarquardt(rtol=1e-9, atol=1e-9)``), which minimises the
            same objective with a dense Jacobian (practical for small problems only).
        max_steps: the step limit, a positive integer.
        throw: raise a `RuntimeError` when the solver has not converged (an optimistix
            solver raises its own error).
        verbose: print one line per step of the default solver (step, cost, step size,
            damping).
        callback: called with a `FitProgress` after each step of the default solver, from
            inside the compiled loop (`jax.debug.callback`). The callback is part of the
            compiled program: a new callback object compiles the solver once more (pass
            the same function to reuse it). Without `verbose` and `callback` the loop
            contains no callback.

    Returns:
        (spline, info): the fitted `CumulativeBSpline` (SE3 or SO3 control points, t0 the
        first time) and a `FitInfo` (solver steps, whether it converged, the final cost).

    Raises:
        ValueError: a bad shape or value, naming the argument (and the first bad index);
            a `solver` that is not an optimistix least-squares solver or minimiser; `throw`
            or `verbose` not a bool; a `callback` that is not callable.
        TypeError: traced inputs (fit_bspline runs on the host and cannot be traced).
    """
    refuse_trajectory(times, "times")
    refuse_trajectory(poses, "poses")
    t, q, p, dt, max_steps = _check_inputs(times, poses, knot_spacing, max_steps)
    for name, flag in (("throw", throw), ("verbose", verbose)):
        if not isinstance(flag, (bool, np.bool_)):
            raise ValueError(f"`{name}` must be True or False, got {flag!r}")
    if callback is not None and not callable(callback):
        raise ValueError(
            f"`callback` must be None or a function of a FitProgress, got {callback!r}"
        )
    sigma_r = _positive("rotation_sigma", rotation_sigma)
    sigma_p = _positive("translation_sigma", translation_sigma)
    weights = problem.Weights(dt, sigma_r, sigma_p, *_smoothness(smoothness))
    dtype = poses.dtype
    if solver is not None:
        if verbose or callback is not None:
            raise ValueError(
                "`verbose` and `callback` report the default solver's steps; an optimistix "
                "solver reports through its own `verbose` option"
            )
        check_solver(solver, "least_squares")
        return _fit_optimistix(t, poses, weights, solver, max_steps, throw)
    p_ref = None if p is None else p[0]
    m, n_blocks, q0, p0, data = problem.prepare(
        t, q, None if p is None else p - p_ref, weights, dtype
    )
    tol = lie.tolerance(dtype, "solve")
    device = problem.device
    settings = _Settings(
        device(tol, dtype), device(tol, dtype), device(1e-3, dtype), device(max_steps, np.int32)
    )
    report = tuple(c for c in (callback, _print_progress if verbose else None) if c is not None)
    q_fit, p_fit, info = _run(
        q0, p0, data, settings, n_blocks=n_blocks, se3=p is not None, report=report
    )
    # Blocks until the loop (and its callbacks) has finished.
    q_np = np.asarray(q_fit)[:m]
    p_np = np.asarray(p_fit)[:m]
    rotation = lie.SO3(wxyz=device(q_np, dtype))
    control = rotation if p is None else lie.SE3(rotation, device(p_np + p_ref, dtype))
    spline = CumulativeBSpline(control, float(t[0]), dt)
    if throw and not bool(info.converged):
        raise RuntimeError(
            f"fit_bspline did not converge in {int(info.num_steps)} steps (cost "
            f"{float(info.cost):.6g}): raise max_steps, or check the inputs and weights"
        )
    return spline, info


def _print_progress(p: FitProgress) -> None:
    note = "" if p.accepted else " (rejected: damping raised)"
    print(
        f"fit_bspline step {p.step}: cost {p.cost:.9g}, step {p.step_size:.3g}, "
        f"damping {p.damping:.3g}{note}",
        flush=True,
    )


# ---------------------------------------------------------------------------------------
# The optimistix path: the same objective through the public spline, dense Jacobian.


@functools.partial(kernel, static_argnums=(2, 3, 4))
def _optimistix_solve(step0, args, solver, max_steps: int, throw: bool):
    """`optimistix.least_squares` on `problem.residuals`, one compiled program per solver (equal
    solvers hash equal), step limit, `throw` and shapes."""
    import optimistix as optx  # here: not imported by `import splines`

    sol: Any = optx.least_squares(
        problem.residuals, solver, step0, args=args, max_steps=max_steps, throw=throw
    )
    cost = jnp.sum(jnp.stack([jnp.sum(r * r) for r in problem.residuals(sol.value, args)]))
    finite = jnp.isfinite(cost)
    for leaf in jax.tree_util.tree_leaves(sol.value):
        finite = finite & jnp.all(jnp.isfinite(leaf))
    ok = (sol.result == optx.RESULTS.successful) & finite
    return sol.value, FitInfo(sol.stats["num_steps"], ok, cost)


def _fit_optimistix(t, poses, weights: problem.Weights, solver, max_steps: int, throw: bool):
    """`fit_bspline` with an optimistix solver on the dense form of the objective."""
    dt = weights.dt
    n = t.shape[0]
    rel = t - t[0]
    m = math.ceil(rel[-1] / dt * (1 + 1e-9)) + 3
    nearest = np.clip(np.searchsorted(rel, (np.arange(m) - 1.0) * dt), 0, n - 1)
    init = poses[jnp.asarray(nearest)]
    args = problem.residual_args(t, poses, weights, init)
    dtype = poses.dtype
    step0 = (jnp.zeros((m, 3), dtype), jnp.zeros((m, 3), dtype))
    step, info = _optimistix_solve(step0, args, solver, max_steps, throw)
    control = problem.control_points(init, step)
    return CumulativeBSpline(control, float(t[0]), dt), info


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
