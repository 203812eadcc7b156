"""Exponential smoothing of rotation paths on SO(3): the forward–backward slerp filter.

The plain filter (gyroflow calls it "plain 3D") runs an exponential moving average on the
group, forward and then backward in time. For rotations q_0 … q_{F−1} at times t_i and a
time constant τ (seconds), with α_i = 1 − exp(−Δt_i/τ) on the step Δt_i = t_i − t_{i−1}:

- forward: f_0 = q_0, f_i = slerp(f_{i−1}, q_i; α_i);
- backward, over the forward result: b_{F−1} = f_{F−1}, b_i = slerp(b_{i+1}, f_i; α_{i+1}).

slerp(p, q; w) = p exp(w log(p⁻¹q)) (the shorter arc). Irregular steps are handled by the
per-step α_i (an equal time gives α = 0: the sample is absorbed into the running value).
τ = 0 gives α = 1, the identity map. Each pass alone lags a moving path by about ω τ
(rad, for an angular speed ω); on a constant-rate path the backward pass leads by as much,
so away from the ends (a few τ) the output lies on the input's geodesic with no lag. Near
the ends the two transients do not cancel: the last samples lag and the first ones lead
by up to the same ω τ.

The velocity-adaptive filter smooths less where the camera pans: it first runs the plain
filter, takes the angular speed of that smoothed path on each step,
ω_i = θ(s_{i−1}⁻¹ s_i)/Δt_i, and then runs the plain filter again on the input with a
time constant per step

    τ_i = τ / (1 + ω_i / ω_ref),

ω_ref (`speed`, rad/s) the speed at which τ is halved. When the camera is nearly still
(ω ≪ ω_ref) the full τ applies; during a pan the lag of one pass, ω τ_i = ω τ / (1 +
ω/ω_ref), stays below τ ω_ref however fast the pan, so intended motion is followed.
``speed=inf`` is the plain filter.

Both are one `lax.scan` per pass over the time axis, batched over leading axes, in
float32 or float64, and differentiable in the rotations, the times and τ (and ω_ref).

Bad input: see docs/smoothing.md ("bad input → what you get").
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

import lie
from lie import quaternion as quat
from lie.compilation import jit

from ._input import unit

__all__ = ["adaptive_filter", "exponential_filter"]


def slerp(p: Array, q: Array, w: Array) -> Array:
    """p exp(w log(p⁻¹q)) for quaternions p, q (*, 4) and weights w (*,) (the shorter
    arc; w outside [0, 1] extrapolates along the geodesic); canonical sign."""
    r = quat.multiply(p, quat.exp(w[..., None] * quat.log_relative(p, q)))
    return quat.canonical(unit(r))


def step_weights(dt: Array, tau: Array) -> Array:
    """α = 1 − exp(−Δt/τ) (α = 1 where τ = 0), dt and tau of one shape."""
    positive = tau > 0
    safe = jnp.where(positive, tau, jnp.ones_like(tau))  # double where: no 0/0 gradient
    return jnp.where(positive, -jnp.expm1(-dt / safe), jnp.ones_like(dt))


def forward_backward(q: Array, alpha: Array) -> Array:
    """The forward pass then the backward pass (module notes) of q (*b, F, 4) with the
    step weights alpha (*b, F − 1) (alpha[..., i] for the step from sample i to i + 1)."""
    if q.shape[-2] < 2:
        return q
    qt = jnp.moveaxis(q, -2, 0)
    at = jnp.moveaxis(alpha, -1, 0)

    def step(carry, xs):
        qi, ai = xs
        out = slerp(carry, qi, ai)
        return out, out

    _, f = jax.lax.scan(step, qt[0], (qt[1:], at))
    f = jnp.concatenate([qt[:1], f], axis=0)
    _, b = jax.lax.scan(step, f[-1], (f[:-1], at), reverse=True)
    return jnp.moveaxis(jnp.concatenate([b, f[-1:]], axis=0), 0, -2)


def _bad_scalar(x: Array) -> Array:
    return ~(x >= 0) | ~jnp.isfinite(x)


def _nan_rows(bad: Array, q: Array) -> Array:
    """q (*b, F, 4) with NaN in the trajectories where bad (*b,) is True."""
    return jnp.where(bad[..., None, None], jnp.full_like(q, jnp.nan), q)


def plain_path(q: Array, dt: Array, tau: Array) -> Array:
    """The plain filter of q (*b, F, 4); dt (*b, F − 1), tau (*b,). A negative or
    non-finite τ gives NaN in that trajectory."""
    bad = _bad_scalar(tau)
    tau = jnp.where(bad, jnp.zeros_like(tau), tau)
    alpha = step_weights(dt, jnp.broadcast_to(tau[..., None], dt.shape))
    return _nan_rows(bad, forward_backward(q, alpha))


def adaptive_path(q: Array, dt: Array, tau: Array, speed: Array) -> Array:
    """The velocity-adaptive filter of q (*b, F, 4) (module notes); dt (*b, F − 1), tau and
    speed (*b,). A bad τ or a speed that is not > 0 gives NaN in that trajectory."""
    bad = _bad_scalar(tau) | ~(speed > 0)
    tau = jnp.where(bad, jnp.zeros_like(tau), tau)
    speed = jnp.where(bad, jnp.ones_like(speed), speed)
    shape = dt.shape
    tau_b = jnp.broadcast_to(tau[..., None], shape)
    s = forward_backward(q, step_weights(dt, tau_b))
    if q.shape[-2] < 2:
        return _nan_rows(bad, s)
    angle = quat.angle(quat.relative(s[..., :-1, :], s[..., 1:, :]))
    moving = dt > 0
    omega = jnp.where(moving, angle / jnp.where(moving, dt, jnp.ones_like(dt)), 0.0)
    tau_i = tau_b / (1.0 + omega / jnp.broadcast_to(speed[..., None], shape))
    return _nan_rows(bad, forward_backward(q, step_weights(dt, tau_i)))


@jit
def _plain_kernel(q, dt, tau):
    return plain_path(q, dt, tau)


@jit
def _adaptive_kernel(q, dt, tau, speed):
    return adaptive_path(q, dt, tau, speed)


# ---------------------------------------------------------------------------------------
# Argument checks shared with `smoothing.stabilise`.


def check_rotations(rotations: Any, name: str, min_ndim: int = 1) -> Array:
    """The quaternions (*b, F, 4) of an `SO3` with at least `min_ndim` batch axes."""
    if not isinstance(rotations, lie.SO3):
        raise ValueError(f"`{name}` must be a lie.SO3, got {type(rotations).__name__}")
    q = rotations.wxyz
    if q.ndim - 1 < min_ndim or q.shape[-2] == 0:
        raise ValueError(
            f"`{name}` needs {min_ndim} batch axis/axes (time last) and at least one "
            f"sample, got batch shape {tuple(q.shape[:-1])}"
        )
    lie.checks.check_nonzero_quaternion(q, name)
    return q


def time_steps(times: Any, batch: tuple[int, ...], dtype: Any) -> Array:
    """Δt (*batch[:-1], F − 1) in `dtype` of `times` (F,) or (*batch); concrete times are
    checked (finite, non-decreasing) and differenced in float64 on the host."""
    n = batch[-1]
    shape = tuple(np.shape(times))
    if shape not in ((n,), batch):
        raise ValueError(f"`times` must have shape ({n},) or {batch}, got {shape}")
    kind = np.dtype(getattr(times, "dtype", None) or np.asarray(times).dtype).kind
    if kind not in "biuf":
        raise ValueError(f"`times` must be real numbers (seconds), got dtype kind {kind!r}")
    if lie.checks.is_concrete(times):
        t = np.asarray(times, np.float64)
        if not np.all(np.isfinite(t)):
            i = np.unravel_index(int(np.argmin(np.isfinite(t))), t.shape)
            raise ValueError(f"`times` must be finite, got {t[i]!r} at index {i}")
        d = np.diff(t, axis=-1)
        if np.any(d < 0):
            i = np.unravel_index(int(np.argmax(d < 0)), d.shape)
            raise ValueError(
                f"`times` must be non-decreasing: the time at {(*i[:-1], i[-1] + 1)} is "
                f"before the one at {i} ({t[(*i[:-1], i[-1] + 1)]!r} < {t[i]!r})"
            )
        dt = jnp.asarray(d, dtype)
    else:
        lie.checks.check_sorted(times, "times", strict=False)
        tj = jnp.asarray(times, dtype)
        dt = tj[..., 1:] - tj[..., :-1]
    return jnp.broadcast_to(dt, (*batch[:-1], n - 1))


def per_trajectory(x: Any, name: str, batch: tuple[int, ...], dtype: Any, rule: str) -> Array:
    """A scalar or (*b,) parameter broadcast to the trajectories' batch (*b,) in `dtype`;
    concrete values must satisfy `rule` ("nonneg": finite ≥ 0, "positive": > 0, may be
    inf, "zoom": finite ≥ 1)."""
    a = jnp.asarray(x)
    if a.dtype.kind not in "biuf":
        raise ValueError(f"`{name}` must be a real number, got dtype {a.dtype}")
    try:
        a = jnp.broadcast_to(a, batch)
    except ValueError:
        raise ValueError(
            f"`{name}` must be a scalar or broadcast to the batch shape {batch}, got shape "
            f"{tuple(a.shape)}"
        ) from None
    if lie.checks.is_concrete(x):
        v = np.asarray(x, np.float64)
        ok = {
            "nonneg": np.isfinite(v) & (v >= 0),
            "positive": v > 0,
            "zoom": np.isfinite(v) & (v >= 1),
        }[rule]
        if not np.all(ok):
            what = {
                "nonneg": "finite and ≥ 0",
                "positive": "> 0 (inf allowed)",
                "zoom": "finite and ≥ 1",
            }[rule]
            raise ValueError(f"`{name}` must be {what}, got {x!r}")
    return a.astype(dtype)


def exponential_filter(
    rotations: lie.SO3,
    times: Float[ArrayLike, "*b F"],
    tau: float | Float[ArrayLike, "*b"],
) -> lie.SO3:
    """The forward–backward exponential slerp filter ("plain 3D") of rotation paths.

    See the module notes for the recursion: α_i = 1 − exp(−Δt_i/τ) per step, a forward
    pass f_i = slerp(f_{i−1}, q_i; α_i), then the same backward over f. τ = 0 is the
    identity map; a constant-rate path is followed without lag away from the ends.

    Arguments:
        rotations: an `SO3` of batch shape (*b, F), time on the last axis (e.g. camera →
            world rotations per frame).
        times: seconds, shape (F,) or (*b, F), non-decreasing (equal times allowed).
            Concrete times are differenced in float64 on the host.
        tau: the time constant in seconds, ≥ 0; a scalar or one per trajectory (*b,).

    Returns:
        The filtered `SO3`, batch shape (*b, F), in the rotations' dtype. Under ``jit`` a
        negative or non-finite τ gives NaN in that trajectory.

    Raises:
        ValueError: `rotations` not an `SO3` with a time axis; `times` of the wrong
            shape, non-finite or decreasing (concrete); `tau` negative, non-finite or of
            a shape that does not broadcast (concrete).
    """
    q = check_rotations(rotations, "rotations")
    batch = tuple(q.shape[:-1])
    dt = time_steps(times, batch, q.dtype)
    tau_a = per_trajectory(tau, "tau", batch[:-1], q.dtype, "nonneg")
    return lie.SO3(wxyz=_plain_kernel(q, dt, tau_a))


def adaptive_filter(
    rotations: lie.SO3,
    times: Float[ArrayLike, "*b F"],
    tau: float | Float[ArrayLike, "*b"],
    *,
    speed: float | Float[ArrayLike, "*b"] = 0.25,
) -> lie.SO3:
    """The velocity-adaptive forward–backward slerp filter: τ_i = τ / (1 + ω_i/ω_ref).

    ω_i is the angular speed (rad/s) of the plain-filtered path on step i; the input is
    then filtered again with the time constant τ_i of each step (module notes): full
    smoothing when the camera is nearly still, less during pans (one pass lags a pan by
    less than τ ω_ref).

    Arguments:
        rotations: an `SO3` of batch shape (*b, F), time on the last axis.
        times: seconds, shape (F,) or (*b, F), non-decreasing.
        tau: the time constant when still, seconds, ≥ 0; scalar or (*b,).
        speed: ω_ref, the angular speed (rad/s) that halves τ, > 0 (default 0.25 rad/s,
            about 14°/s); ``inf`` gives the plain filter. Scalar or (*b,).

    Returns:
        The filtered `SO3`, batch shape (*b, F). Under ``jit`` a bad τ or speed gives NaN
        in that trajectory.

    Raises:
        ValueError: as `exponential_filter`, and for a concrete `speed` that is not > 0.
    """
    q = check_rotations(rotations, "rotations")
    batch = tuple(q.shape[:-1])
    dt = time_steps(times, batch, q.dtype)
    tau_a = per_trajectory(tau, "tau", batch[:-1], q.dtype, "nonneg")
    speed_a = per_trajectory(speed, "speed", batch[:-1], q.dtype, "positive")
    return lie.SO3(wxyz=_adaptive_kernel(q, dt, tau_a, speed_a))


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
