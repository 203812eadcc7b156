"""Robust rotation averages: the Huber mean and the geodesic median (L1), by IRLS.

Conventions as in `smoothing.geodesic`: Hamilton quaternions ``wxyz``, w ≥ 0 on output;
averages reduce over the **last batch axis**; right perturbation R·exp(δ).

argmin_R Σ w_k ρ(θ(R, R_k)) is found by iteratively reweighted least squares (Hartley et
al. 2013, "Rotation averaging", §6 and Alg. 3): each iteration is a Manton step with the
weights w_k ψ(θ_k)/θ_k (one fused pass over the data), in one ``lax.while_loop`` over the
whole batch; gradients come from implicit differentiation of the stationarity condition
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

from ._input import (
    finish,
    mask_bad_weights,
    nan_where,
    prepare_iterative,
    report_if,
    translation_mean,
)
from ._reduce import fused_sums
from ._solve import finite_rows, implicit, step_is_small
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


def robust_stationarity(m: Array, q: Array, w: Array, params: tuple) -> Array:
    """Σ w_k ψ(θ_k)/θ_k · log(mᵀR_k) (B, 3): zero at the robust mean (`implicit`'s Φ)."""
    r = relative_logs(m, q)
    u = w * _irls_weights(r.theta2, *params)
    return jnp.stack(fused_sums(u * r.x, u * r.y, u * r.z), axis=-1)


def irls_steps(q, w, x0, skip, params, max_steps: int, rtol: float, atol: float):
    """IRLS for sets q (B, N, 4), w (B, N) from x0 (B, 4): R ← R exp(Σ u_k ω_k / Σ u_k),
    u_k = w_k ψ(θ_k)/θ_k, one fused pass over the data per iteration, in a
    ``lax.while_loop``. A set stops, converged, once its step is below the tolerance
    (`step_is_small`; the step is applied); a set whose step is not finite stops, not
    converged; sets flagged in `skip` (B,) are not iterated.

    Returns:
        (means (B, 4), passes over the data per set (B,), converged (B,)).
    """
    batch = x0.shape[:-1]

    def cond(state):
        i, *_, active, _ = state
        return (i < max_steps) & jnp.any(active)

    def body(state):
        i, x, y, steps, active, done = state
        r = relative_logs(x, q)
        u = w * _irls_weights(r.theta2, *params)
        sx, sy, sz, total = fused_sums(u * r.x, u * r.y, u * r.z, u)
        inv = 1.0 / total
        step = (sx * inv, sy * inv, sz * inv)
        # NaN or ±inf in any component makes this sum non-finite.
        move = active & jnp.isfinite(step[0] + step[1] + step[2])
        x = jnp.where(move[..., None], quat.multiply(x, quat.exp(jnp.stack(step, -1))), x)
        y = tuple(jnp.where(move, yi + si, yi) for yi, si in zip(y, step, strict=True))
        now = move & step_is_small(step, y, rtol, atol)
        steps = steps + active.astype(steps.dtype)
        return i + 1, x, y, steps, move & ~now, done | now

    zero = (jnp.zeros(batch, q.dtype),) * 3
    steps0 = jnp.zeros(batch, jnp.int32)
    state = (jnp.asarray(0), x0, zero, steps0, ~skip, skip & False)
    _, x, _, steps, _, done = jax.lax.while_loop(cond, body, state)
    # Products of unit quaternions: unit to rounding, no renormalisation needed.
    return quat.canonical(x), steps, done


# The one compiled entry point of this module (`lie.solver_jit`: arrays traced, the
# configuration static).
@jit(solver=True)
def _robust_kernel(q, w, t, q_init, threshold, is_l1, cfg):
    init_mode, max_steps, rtol, atol, throw = cfg
    w, _, bad = mask_bad_weights(w)
    bad_threshold = ~(threshold > 0)  # NaN compares False; +inf is the L2 mean
    bad = bad | (bad_threshold & ~is_l1)
    threshold = jnp.where(bad_threshold, jnp.ones_like(threshold), threshold)
    # The distance clamp ε of the IRLS weights: 1e-6 rad in float64, 1e-3 in float32.
    eps = jnp.asarray(1e3 * lie.tolerance(q.dtype, "solve"), q.dtype)
    params = (threshold, is_l1.astype(q.dtype), eps)
    q0 = jax.lax.stop_gradient(start_wxyz(init_mode, q_init, q, w))
    batch = q.shape[:-2]
    n = q.shape[-2]
    qf, wf, bf = q.reshape(-1, n, 4), w.reshape(-1, n), bad.reshape(-1)
    m, steps, ok = irls_steps(qf, wf, q0.reshape(-1, 4), bf, params, max_steps, rtol, atol)
    if throw:
        m = eqx.error_if(m, ~(ok | bf), "robust_mean: the IRLS iteration did not converge")
    # Gradients: implicit differentiation of the stationarity condition at the mean.
    mean = implicit(robust_stationarity, jax.lax.stop_gradient(m), qf, wf, params)
    ok = ok & finite_rows(mean)
    info = {"num_steps": steps.reshape(batch), "converged": ok.reshape(batch) & ~bad}
    return nan_where(bad, mean.reshape((*batch, 4))), translation_mean(t, w, bad), info


def _check_threshold(threshold: Any, dtype) -> Array:
    """The Huber threshold as a scalar array; a concrete non-positive one raises."""
    c = jnp.asarray(threshold)
    if c.ndim != 0 or c.dtype.kind not in "biuf":
        raise ValueError(f"`threshold` must be a real scalar, got {threshold!r}")
    if lie.checks.is_concrete(threshold):
        value = float(np.asarray(threshold))
        if not value > 0:
            raise ValueError(f"`threshold` must be positive (radians), got {value!r}")
    else:
        report_if(~(c > 0), "threshold", "must be positive")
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
    data, in one ``lax.while_loop``; the iteration stops when every component of a step is
    below atol + rtol·|y| (y the sum of the steps from `init`; the step is applied).
    Gradients (w.r.t. the rotations, the weights and the threshold) come from implicit
    differentiation of the stationarity condition Σ w_k ψ(θ_k)/θ_k ω_k = 0 (a
    ``jax.custom_jvp``: forward and reverse mode).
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
    p = prepare_iterative(R, weights, init, max_steps, rtol, atol)
    c = _check_threshold(threshold, p.q.dtype) if loss == "huber" else jnp.ones((), p.q.dtype)
    is_l1 = jnp.asarray(loss == "l1")  # traced: both losses share one compiled program
    cfg = (p.init_mode, p.max_steps, p.rtol, p.atol, bool(throw))
    mean, t_mean, info = _robust_kernel(p.q, p.w, p.t, p.q_init, c, is_l1, cfg)
    return finish(p.cls, mean, t_mean, info, return_info)
