"""Robust rotation averages: the Huber mean and the geodesic median (L1), by IRLS.

Conventions as in `smoothing.geodesic`: Hamilton quaternions ``wxyz``, w ≥ 0 on output;
averages reduce over the **last batch axis**; right perturbation R·exp(δ).

argmin_R Σ w_k ρ(θ(R, R_k)) is found by iteratively reweighted least squares (Hartley et
al. 2013, "Rotation averaging", §6 and Alg. 3): each iteration is a Manton step with the
weights w_k ψ(θ_k)/θ_k (one fused pass over the data): a fixed point, solved by
``optimistix.fixed_point`` with this package's `_solvers.TangentFixedPoint` on the
quaternion, per set under ``vmap`` (`_solve`); gradients come from optimistix's implicit
differentiation of the fixed point, i.e. of the stationarity condition
Σ w_k ψ(θ_k)/θ_k ω_k = 0.

Bad input: see docs/smoothing.md ("bad input → what you get").
"""

from __future__ import annotations

from typing import Any, TypeVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

import lie
from lie import quaternion as quat
from lie.compilation import jit

from . import _input
from ._reduce import fused_sums
from ._solve import finite_rows, per_set
from .geodesic import relative_logs, start_wxyz

__all__ = ["robust_mean"]

G = TypeVar("G", bound=lie.Group)

_LOSSES = ("huber", "l1")


def _irls_weights(theta2: Array, threshold: Array, l1: Array, eps: Array) -> Array:
    """The IRLS weights ψ(θ)/θ (Hartley et al. 2013, §6) of squared distances θ² (*b, N):
    Huber min(1, c/θ), or L1 1/θ (Weiszfeld) where `l1` (0 or 1, a float) is 1.

    Distances below eps are clamped to eps; the L1 weights are multiplied by eps (the
    largest possible 1/θ), so every weight is ≤ 1 and no sum can overflow.
    """
    # Double where: θ = ‖ω‖ has an infinite derivative at 0.
    pos = theta2 > eps * eps
    theta = jnp.where(pos, jnp.sqrt(jnp.where(pos, theta2, jnp.ones_like(theta2))), eps)
    return jnp.where(l1 > 0, eps / theta, jnp.minimum(1.0, threshold / theta))


def _irls_map(x: Array, args: tuple) -> tuple[Array, tuple]:
    """One IRLS step x ↦ x·exp(δ), δ = Σ u_k ω_k / Σ u_k, u_k = w_k ψ(θ_k)/θ_k, for one set
    (args: q (N, 4), w (N,), the parameters of `_irls_weights`), normalised (the map does
    not see x's scale, so its fixed point is differentiable), and δ (three components)."""
    q, w, params = args
    r = relative_logs(x, q)
    u = w * _irls_weights(r.theta2, *params)
    sx, sy, sz, total = fused_sums(u * r.x, u * r.y, u * r.z, u)
    inv = 1.0 / total
    step = (sx * inv, sy * inv, sz * inv)
    return quat.normalize(quat.multiply(x, quat.exp(jnp.stack(step, axis=-1)))), step


# The one compiled entry point of this module (`jit(solver=True)`: arrays traced, the
# configuration static).
@jit(solver=True)
def _robust_kernel(q, w, t, q_init, threshold, is_l1, cfg):
    import optimistix as optx

    from . import _solvers

    init_mode, max_steps, rtol, atol, throw = cfg
    w, _, bad = _input.mask_bad_weights(w)
    bad_threshold = ~(threshold > 0)  # NaN compares False; +inf is the L2 mean
    bad = bad | (bad_threshold & ~is_l1)
    threshold = jnp.where(bad_threshold, jnp.ones_like(threshold), threshold)
    # The distance clamp ε of the IRLS weights: 1e-6 rad in float64, 1e-3 in float32.
    eps = jnp.asarray(1e3 * lie.tolerance(q.dtype, "solve"), q.dtype)
    params = (threshold, is_l1.astype(q.dtype), eps)
    q0 = jax.lax.stop_gradient(start_wxyz(init_mode, q_init, q, w))
    batch = q.shape[:-2]
    n = q.shape[-2]
    # A set stops once every component of its step is below atol + rtol·|y|, y the sum of
    # its steps (the step is applied); optimistix differentiates the fixed point.
    solver = (_solvers.TangentFixedPoint(rtol, atol), max_steps)

    def solve(a, b, c):
        return _solvers.fixed_point_solve(_irls_map, a, (b, c, params), solver)

    sol = per_set(solve, q0.reshape(-1, 4), q.reshape(-1, n, 4), w.reshape(-1, n))
    mean = quat.canonical(sol.value.reshape((*batch, 4)))
    ok = (sol.result == optx.RESULTS.successful).reshape(batch) & ~bad
    if throw:
        mean = eqx.error_if(mean, ~(ok | bad), "robust_mean: the IRLS iteration did not converge")
    info = {"num_steps": sol.stats["num_steps"].reshape(batch), "converged": ok & finite_rows(mean)}
    return _input.nan_where(bad, mean), _input.translation_mean(t, w, bad), info


def _check_threshold(threshold: Any, dtype) -> Array:
    """The Huber threshold as a scalar array; a concrete non-positive one raises."""
    if isinstance(threshold, (bool, np.bool_)):
        raise ValueError(f"`threshold` must be a real scalar, got {threshold!r}")
    c = _input.real_array(threshold, "threshold")
    if c.ndim != 0 or c.dtype.kind not in "iuf":
        raise ValueError(f"`threshold` must be a real scalar, got {threshold!r}")
    if lie.checks.is_concrete(threshold):
        value = float(np.asarray(threshold))
        if not value > 0:
            raise ValueError(f"`threshold` must be positive (radians), got {value!r}")
    else:
        _input.report_if(~(c > 0), "threshold", "must be positive")
    return c.astype(dtype)


def robust_mean(
    R: G,
    weights: Float[ArrayLike, "*b N"] | None = None,
    *,
    loss: str = "huber",
    threshold: float | Float[ArrayLike, ""] = 0.1,
    init: Any = None,
    max_steps: int = 100,
    rtol: float | None = None,
    atol: float | None = None,
    throw: bool = False,
    return_info: bool = False,
) -> G | tuple[G, dict[str, Array]]:
    """Robust rotation average: argmin_R Σ w_k ρ(θ(R, R_k)) by IRLS on geodesic distance.

    ``loss="huber"``: ρ(θ) = θ²/2 for θ ≤ c, c(θ − c/2) beyond (c = `threshold`, radians).
    ``loss="l1"``: ρ(θ) = θ, the geodesic median, by the Weiszfeld algorithm on SO(3)
    (Hartley et al. 2013, Alg. 3). Each iteration takes a weighted Manton step with the
    IRLS weights w_k ψ(θ_k)/θ_k, R ← R exp(Σ u_k ω_k / Σ u_k), one fused pass over the
    data: ``optimistix.fixed_point`` on the quaternion (the solver
    `smoothing._solvers.TangentFixedPoint`); a set stops when every component of a step is
    below atol + rtol·|y| (y the sum of the steps from `init`; the step is applied).
    Gradients (w.r.t. the rotations, the weights and the threshold) come from implicit
    differentiation of the fixed point, i.e. of the stationarity condition
    Σ w_k ψ(θ_k)/θ_k ω_k = 0 (optimistix's ``ImplicitAdjoint``: forward and reverse mode).
    The translations of an `SE3` input are averaged with the given (not the IRLS) weights.
    Distances below a small ε (1e-6 rad in float64, 1e-3 in float32) are clamped to ε in
    the IRLS weights, so a mean that lands on a data point stays finite.

    Arguments:
        R: an `SO3` of batch shape (*b, N), or an `SE3`.
        weights: non-negative weights of shape (*b, N), default uniform.
        loss: ``"huber"`` or ``"l1"``.
        threshold: the Huber threshold c in radians, positive (ignored for ``"l1"``;
            ``inf`` gives the geodesic mean). A concrete value ≤ 0 or NaN raises
            ``ValueError``; a traced one gives NaN means (and is reported by name with
            validation on).
        init: ``"quaternion"`` (default), ``"chordal"`` or an `SO3` of batch shape (*b,).
        max_steps: the iteration limit (passes over the data).
        rtol, atol: step tolerances (default ``lie.tolerance(dtype, "solve")``: 1e-9 in
            float64, 1e-6 in float32).
        throw: raise if the iteration does not converge within `max_steps` (under
            ``jit`` a runtime error, ``equinox.error_if``); default False.
        return_info: also return a dict with ``num_steps`` (the iterations, i.e. passes
            over the data) and ``converged`` (False whenever the mean is not finite),
            each (*b,).

    Returns:
        An `SO3` (or `SE3`) of batch shape (*b,); with ``return_info`` a pair (mean, info).
    """
    if loss not in _LOSSES:
        raise ValueError(f"`loss` must be one of {_LOSSES}, got {loss!r}")
    throw = _input.check_flag(throw, "throw")
    return_info = _input.check_flag(return_info, "return_info")
    p = _input.prepare_iterative(R, weights, init, max_steps, rtol, atol)
    c = _check_threshold(threshold, p.q.dtype) if loss == "huber" else jnp.ones((), p.q.dtype)
    is_l1 = jnp.asarray(loss == "l1")  # traced: both losses share one compiled program
    cfg = (p.init_mode, p.max_steps, p.rtol, p.atol, bool(throw))
    mean, t_mean, info = _robust_kernel(p.q, p.w, p.t, p.q_init, c, is_l1, cfg)
    return _input.finish(p.cls, mean, t_mean, info, return_info)


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
