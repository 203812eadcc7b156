"""Choosing the smoothing strength σ from the data, without ground truth.

`select_sigma` scores candidate Gaussian widths σ (seconds) by leave-one-out cross
validation: each sample is predicted by the weighted mean of its time window *without
itself*, and the prediction error is measured as the APE measures errors, the rotation
angle and the translation distance, root mean square over the samples. For noise that is
independent from sample to sample, the expected score is the noise variance plus the mean
squared error of the smoothed trajectory against the truth (docs/smoothing.md, "Choosing
σ"), so the σ of the smallest score is the best σ for the trajectory's own noise.

No smoothing (σ = 0) is always a candidate. Its leave-one-out score is not defined by a
window (a window of one sample predicts nothing), so it gets its expected value, the
noise plus the noise that no smoothing leaves in: √2 ν̂, with ν̂ the noise estimated from
the pseudo-residuals of Gasser, Sroka and Jennen-Steinmetz (each sample against the
interpolation of its two neighbours; the signal's curvature adds only O(Δ²)). An estimate
whose error is drift rather than noise (smooth in time) has ν̂ ≈ 0, so σ = 0 wins and the
estimate is left alone. Rotations and translations each get the σ of their own smallest
score.

**It assumes white measurement noise** (uncorrelated from sample to sample): it separates
the signal from that noise only. Coloured noise, correlated over several samples (hand
tremor, a camera's shake, a filter's lag), is predictable from a sample's neighbours, so
cross validation sees it as signal and keeps it: σ comes out small and the noise estimate
low (an AR(1) noise of 1° correlated over 20 samples: σ = Δ/2, its 1.8° error kept, where
white noise of the same size is estimated at its size and reduced 4×;
tests/test_select_sigma_white_noise.py). Remove such motion with a σ of your own choice.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

import lie
from lie import quaternion as quat
from lie.compilation import jit
from lie.io import Trajectory

from . import _time
from ._input import split_group, unit
from .smooth import _METHODS, _block_length, _Config, _run

__all__ = ["SigmaSelection", "select_sigma"]

# Default candidates: 0 and the median time step Δ times 2^(k/2), k = −2..10 (Δ/2 to 32Δ).
_STEPS = 2.0 ** (np.arange(-2, 11) / 2)


@dataclasses.dataclass(frozen=True)
class SigmaSelection:
    """The result of `select_sigma`.

    Attributes:
        sigma_rotation: the chosen σ for the rotations, seconds (0.0: no smoothing).
        sigma_translation: the chosen σ for the translations, seconds, or None for an
            `SO3` trajectory.
        candidates: the σ scored, seconds, shape (C,), increasing, candidates[0] = 0.
        cv_rotation: the leave-one-out RMS rotation error of each candidate, radians, (C,).
        cv_translation: the leave-one-out RMS translation error of each candidate, in the
            trajectory's length unit, (C,), or None for an `SO3` trajectory.
            The score of σ = 0 (index 0) is √2 × the noise estimate (module notes).
        noise_rotation: the estimated rotation noise, RMS angle per sample, radians.
        noise_translation: the estimated translation noise, RMS distance per sample (None
            for an `SO3` trajectory).
        n_scored: the samples scored (those with a neighbour within `max_gap`).
        max_gap: the longest time step the windows cross, seconds.
    """

    sigma_rotation: float
    sigma_translation: float | None
    candidates: np.ndarray
    cv_rotation: np.ndarray
    cv_translation: np.ndarray | None
    noise_rotation: float
    noise_translation: float | None
    n_scored: int
    max_gap: float

    @property
    def sigma(self) -> float | tuple[float, float]:
        """What to pass to ``smooth(..., times=, sigma=)``: σ_rotation for an `SO3`
        trajectory, the pair (σ_rotation, σ_translation) for an `SE3` one."""
        if self.sigma_translation is None:
            return self.sigma_rotation
        return (self.sigma_rotation, self.sigma_translation)

    def __str__(self) -> str:
        """A markdown table of the curve, the chosen rows marked with *."""
        se3 = self.cv_translation is not None
        head = "| σ [s] | LOO rotation RMSE [deg] |" + (" LOO translation RMSE |" if se3 else "")
        lines = [head, "|---|---|" + ("---|" if se3 else "")]
        for k, s in enumerate(self.candidates):
            mark_r = " *" if s == self.sigma_rotation else ""
            row = f"| {s:.4g} | {np.rad2deg(self.cv_rotation[k]):.4g}{mark_r} |"
            if self.cv_translation is not None:
                mark_t = " *" if s == self.sigma_translation else ""
                row += f" {self.cv_translation[k]:.4g}{mark_t} |"
            lines.append(row)
        chosen = f"σ_rotation = {self.sigma_rotation:.4g} s"
        if self.sigma_translation is not None:
            chosen += f", σ_translation = {self.sigma_translation:.4g} s"
        noise = f"noise {np.rad2deg(self.noise_rotation):.3g} deg"
        if self.noise_translation is not None:
            noise += f", {self.noise_translation:.3g}"
        summary = f"chosen: {chosen} ({self.n_scored} samples scored; {noise} per sample)"
        return "\n".join([*lines, summary])


@jit(solver=True)
def _scores(q, t, tw: _time.TimeWindows, sigmas, valid, inner, cfg: _Config):
    """The cross-validation scores, one program for all candidates.

    q (*b, T, 4), t (*b, T, 3) or None, tw: the windows (σ and radius are replaced),
    sigmas (C,) positive, valid (*b, T): the samples scored, inner (*b, T − 2): the
    interior samples whose two neighbours are within max_gap on either side.

    Returns (rotation (C,), translation (C,), noise_rotation (), noise_translation ()):
    the leave-one-out RMS prediction errors (a `lax.map` over the candidates: the memory
    of one smoothing pass; radius max(3σ, max_gap), so that the nearest neighbours always
    count), and the noise estimates of `_noise` (translation ones are zeros when t is None).
    """
    q = unit(q)
    weight = valid.astype(q.dtype)
    count = jnp.maximum(jnp.sum(weight), 1)

    def one(sigma):
        radius = jnp.maximum(3 * sigma, tw.max_gap)
        spec = tw._replace(
            sigma=jnp.broadcast_to(sigma, (2,)), radius=jnp.broadcast_to(radius, (2,))
        )
        q_loo, t_loo, _ = _run(q, t, spec, cfg)
        angle = quat.angle(quat.relative(q_loo, q))
        rot = jnp.sqrt(jnp.sum(weight * angle**2) / count)
        if t is None:
            return rot, jnp.zeros_like(rot)
        dist2 = jnp.sum((t_loo - t) ** 2, axis=-1)
        return rot, jnp.sqrt(jnp.sum(weight * dist2) / count)

    rot, trans = jax.lax.map(one, sigmas)
    lo = None if tw.times_lo is None else jnp.broadcast_to(tw.times_lo, q.shape[:-1])
    return (rot, trans, *_noise(q, t, jnp.broadcast_to(tw.times, q.shape[:-1]), lo, inner))


def _noise(q, t, times, times_lo, inner):
    """Noise standard deviations (per sample: RMS angle, RMS distance) from the
    pseudo-residuals of Gasser, Sroka and Jennen-Steinmetz (Biometrika 1986): each
    interior sample against the interpolation of its two neighbours at its time,
    r_i = y_i ⊖ interp(y_{i−1}, y_{i+1}; b_i), b_i = (t_i − t_{i−1})/(t_{i+1} − t_{i−1}),
    whose variance is (1 + a_i² + b_i²) ν² for independent noise of variance ν² (a_i = 1 −
    b_i), the signal's own curvature contributing O(Δ²) only. Rotations interpolate by
    nlerp (the sign-aligned, linearly interpolated quaternion; `quat.angle` takes any
    scale), which differs from slerp by O(φ³) for a step φ between the neighbours.
    Returns zeros for the translation when t is None."""
    weight = inner.astype(q.dtype)
    count = jnp.maximum(jnp.sum(weight), 1)
    span, before = times[..., 2:] - times[..., :-2], times[..., 1:-1] - times[..., :-2]
    if times_lo is not None:  # the two-float offsets (see smoothing._time)
        span = span + (times_lo[..., 2:] - times_lo[..., :-2])
        before = before + (times_lo[..., 1:-1] - times_lo[..., :-2])
    b = jnp.where(inner, before / jnp.where(inner, span, jnp.ones_like(span)), 0.5)
    a = 1 - b
    var = 1 + a * a + b * b
    qa, qc, qb = q[..., :-2, :], q[..., 1:-1, :], q[..., 2:, :]
    sign = jnp.where(jnp.sum(qa * qb, axis=-1) < 0, -1.0, 1.0).astype(q.dtype)
    q_mid = a[..., None] * qa + (b * sign)[..., None] * qb  # nlerp (unnormalised)
    angle = quat.angle(quat.relative(q_mid, qc))
    rot = jnp.sqrt(jnp.sum(weight * angle**2 / var) / count)
    if t is None:
        return rot, jnp.zeros_like(rot)
    r = t[..., 1:-1, :] - (a[..., None] * t[..., :-2, :] + b[..., None] * t[..., 2:, :])
    return rot, jnp.sqrt(jnp.sum(weight * jnp.sum(r * r, axis=-1) / var) / count)


def _candidates(candidates: Any, median_dt: float) -> np.ndarray:
    """The sorted unique candidates with 0 first."""
    if candidates is None:
        if not median_dt > 0:
            return np.zeros(1)
        return np.concatenate([[0.0], median_dt * _STEPS])
    if not lie.checks.is_concrete(candidates):
        raise ValueError("`candidates` must be concrete: select_sigma returns Python numbers")
    try:
        raw = np.asarray(candidates)
    except (TypeError, ValueError):  # ragged sequences
        raw = np.asarray(None)
    if raw.dtype.kind not in "iuf" or raw.ndim > 1:
        raise ValueError(
            f"`candidates` must be a 1-D array of seconds, got {candidates!r} (shape "
            f"{raw.shape}, dtype {raw.dtype})"
        )
    c = raw.astype(np.float64).reshape(-1)
    if c.size == 0 or not np.all(np.isfinite(c)) or np.any(c < 0):
        raise ValueError(f"`candidates` must be finite, non-negative seconds, got {candidates!r}")
    return np.unique(np.concatenate([[0.0], c]))


def select_sigma(
    trajectory: lie.Group | Trajectory,
    times: Float[ArrayLike, "*b T"] | Trajectory | None = None,
    *,
    candidates: Float[ArrayLike, " C"] | None = None,
    max_gap: float | None = None,
    method: str = "quaternion",
    block_size: int | None = None,
) -> SigmaSelection:
    """Choose the Gaussian σ (seconds) of ``smooth(..., times=, sigma=)`` from the data.

    Leave-one-out cross validation (see the module notes): for each candidate σ, every
    sample is predicted by its window without itself (edge mode "truncate", windows that
    do not cross a step longer than `max_gap`, radius max(3σ, max_gap)), and the root mean
    square prediction error is taken over the samples that have a neighbour within
    `max_gap`. All candidates run in one compiled program (a loop over them), in the
    memory of one smoothing pass.

    It assumes white (uncorrelated) measurement noise and separates the signal from that
    noise only: coloured noise, correlated over several samples (hand tremor), is
    predictable from the neighbours and is kept as signal (σ comes out small; module
    notes).

    Arguments:
        trajectory: an `SO3` or `SE3` of batch shape (*b, T), time on the last batch axis,
            or a `lie.io.Trajectory` (its poses and times; `times` is then not given).
        times: timestamps in seconds, (T,) or (*b, T), non-decreasing, concrete; or a
            `lie.io.Trajectory` (its exact integer ns stamps when it has them).
        candidates: the σ to score, seconds, ≥ 0 (0, no smoothing, is always added).
            Default: 0 and Δ · 2^(k/2) for k = −2..10 (Δ/2 to 32Δ), Δ the median step.
        max_gap: the longest time step a window crosses, seconds (default five median
            steps), as in `smooth`.
        method: the window mean, as in `smooth` (default ``"quaternion"``; the chosen σ
            is meant for the same method).
        block_size: time samples per block, as in `smooth`.

    Returns:
        A `SigmaSelection`: ``.sigma`` to pass to `smooth`, the chosen σ of the rotations
        and of the translations, and the cross-validation curves (``str()`` prints them as
        a table).

    Raises:
        ValueError: for a trajectory that is not an `SO3`/`SE3`/`Trajectory`, is traced or
            has a non-finite pose; times missing, of the wrong shape, non-finite or
            decreasing; bad candidates or max_gap; fewer than 2 samples; an unknown method.
    """
    if isinstance(trajectory, Trajectory):
        if times is not None:
            raise ValueError("`times` comes from the `Trajectory`: do not give it as well")
        times, trajectory = trajectory, trajectory.poses
    if times is None:
        raise ValueError("`times` (seconds) is required: the windows are Gaussians in time")
    if method not in _METHODS:
        raise ValueError(f"`method` must be one of {_METHODS}, got {method!r}")
    q, t, _ = split_group(trajectory, "trajectory")
    if not (lie.checks.is_concrete(q) and (t is None or lie.checks.is_concrete(t))):
        raise ValueError("`trajectory` must be concrete: select_sigma returns Python numbers")
    for part, x in (("rotation", q), ("translation", t)):
        bad = None if x is None else ~np.all(np.isfinite(np.asarray(x)), axis=-1)
        if bad is not None and np.any(bad):
            i = tuple(int(k) for k in np.argwhere(bad)[0])
            raise ValueError(f"`trajectory` has a non-finite {part} at index {i}")
    batch = tuple(q.shape[:-1])
    if len(batch) == 0 or batch[-1] < 3:
        raise ValueError(
            f"`trajectory` needs at least 3 samples along time (the noise estimate takes "
            f"each sample with its two neighbours), got batch {batch}"
        )
    t_len = batch[-1]
    shape = (t_len,) if isinstance(times, Trajectory) else tuple(np.shape(times))
    if len(shape) == 0 or shape[-1] != t_len or (len(shape) > 1 and shape != batch):
        raise ValueError(
            f"`times` must have shape ({t_len},) or the trajectory's batch shape {batch}, "
            f"got {shape}"
        )
    if not (isinstance(times, Trajectory) or lie.checks.is_concrete(times)):
        raise ValueError("`times` must be concrete: select_sigma returns Python numbers")
    offsets, t0 = _time.host_offsets(times, t_len)
    steps = np.diff(offsets, axis=-1)
    # The median of the positive steps: repeated timestamps are samples, not steps.
    median_dt = _time.median_step(offsets)
    if not median_dt > 0:
        raise ValueError("`times` are all equal: there is no time step to choose σ in")
    if max_gap is None:
        max_gap = _time.GAP_STEPS * median_dt
    else:
        _time.check_seconds(max_gap, "max_gap", positive=True)
        max_gap = float(max_gap)
    slack = _time.time_slack(times, offsets)
    cand = _candidates(candidates, median_dt)
    positive = cand[cand > 0]
    smallest = float(positive[0]) if positive.size else 0.0
    _time.split_offsets(offsets, t0, smallest, q.dtype, "truncate")
    # Reach of the largest window; an infinite max_gap (all times equal) reaches nothing
    # more than the candidates' radius.
    reach = max(3.0 * float(cand[-1]), max_gap if np.isfinite(max_gap) else 0.0)
    near = steps <= max_gap + slack  # as the windows compare (smoothing._time)
    pad = np.zeros((steps.shape[0], 1), bool)
    valid = np.concatenate([near, pad], -1) | np.concatenate([pad, near], -1)
    rows = offsets.shape[0]
    tw, h, _ = _time.time_windows(
        offsets.reshape(shape) if rows > 1 else offsets[0],
        batch,
        float(cand[-1]),
        reach,
        max_gap,
        None,
        "truncate",
        q.dtype,
    )
    cfg = _Config(
        method,
        "truncate",
        h,
        _block_length(block_size, batch, 2 * h + 1, method),
        False,
        True,
        (),
        may_be_empty=True,
        shared_sigma=True,
    )
    valid_b = np.broadcast_to(valid.reshape(shape), batch)
    span_ok = (offsets[..., 2:] - offsets[..., :-2]) > 0
    inner = near[..., 1:] & near[..., :-1] & span_ok
    inner_b = np.broadcast_to(inner.reshape((*shape[:-1], t_len - 2)), (*batch[:-1], t_len - 2))
    if not np.any(valid_b):
        raise ValueError(
            f"no sample has a neighbour within `max_gap` = {max_gap!r} s: nothing to score "
            "(give a longer max_gap)"
        )
    if not np.any(inner_b):
        raise ValueError(
            f"no sample has both neighbours within `max_gap` = {max_gap!r} s (at distinct "
            "times): the noise, and so the score of σ = 0, cannot be estimated (give a "
            "longer max_gap, or at least 3 samples)"
        )
    rot, trans, nu_r, nu_t = _scores(
        q, t, tw, np.asarray(cand[1:], tw.times.dtype), valid_b, inner_b, cfg
    )
    # No smoothing: its expected leave-one-out score is the noise plus the noise it
    # leaves in, √2 ν (module notes).
    rot = np.concatenate([[np.sqrt(2.0) * float(nu_r)], np.asarray(rot, np.float64)])
    trans = np.concatenate([[np.sqrt(2.0) * float(nu_t)], np.asarray(trans, np.float64)])
    s_rot = float(cand[int(np.argmin(rot))])
    s_t = None if t is None else float(cand[int(np.argmin(trans))])
    return SigmaSelection(
        sigma_rotation=s_rot,
        sigma_translation=s_t,
        candidates=cand,
        cv_rotation=rot,
        cv_translation=None if t is None else trans,
        noise_rotation=float(nu_r),
        noise_translation=None if t is None else float(nu_t),
        n_scored=int(np.count_nonzero(valid_b)),
        max_gap=float(max_gap),
    )


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
