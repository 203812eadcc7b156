"""Time-aware windows of `smooth` (private): Gaussian weights of the time differences.

`time_windows` turns the public arguments (times, σ, radius, max_gap, half_width) into a
`TimeWindows` of traced arrays and the static half width h of the windows (in samples).
Concrete times become offsets from their first value, computed in float64 on the host, so
that epoch-scale times keep their precision in the differences the weights use. In a
dtype narrower than float64 the offsets are carried as two floats, hi + lo (hi the
rounded offset, lo the rest), and time differences are taken as (hi_j − hi_i) + (lo_j −
lo_i): the hi difference of nearby samples is exact (Sterbenz), so differences keep about
twice the dtype's precision whatever the span. Only the period of "wrap" rounds; a span
whose rounding there exceeds `_F32_TIME_TOL` σ is refused with what to do instead.
`time_geometry` and `gaussian_weights` give one block's weights (see `smooth._block`).

Every comparison of a time difference with a length in seconds (the radius, the distance
to a segment's end in "shrink", max_gap) allows the slack ε = `SLACK_STEPS` · Δ₊ + 2u
(`time_slack`; Δ₊ the median positive time step, u the rounding unit of the largest given
time): on a regular grid a radius of a whole number of steps (3σ for σ = k steps) is met
by time differences that round either side of it, and the window must not depend on
that last bit.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import lie
from lie.io import Trajectory

from ._input import check_positive_int

Array = jax.Array

# Default max_gap: five median time steps (as lie.io's gap report).
GAP_STEPS = 5.0
# Float32 offsets must give the time differences to this fraction of σ (the weights are
# then good to about 3 × this, relative).
_F32_TIME_TOL = 1e-3
# Samples per chunk when counting the samples within the radius (bounded host memory).
_CHUNK = 1 << 20
# The slack of every comparison of a time difference with a length in seconds, as a
# fraction of the median positive time step (see the module notes).
SLACK_STEPS = 1e-3


class TimeWindows(NamedTuple):
    """A time-aware window (traced arrays): Gaussian weights of the time differences."""

    times: Array  # (T,) or (*b, T) seconds (offsets, rounded: "hi"), non-decreasing
    times_lo: Array | None  # the same shape: offsets − hi ("lo"); None when hi is exact
    sigma: Array  # (2,) standard deviations in seconds: for rotations, for translations
    radius: Array  # (2,) half widths in seconds: for rotations, for translations
    max_gap: Array  # () windows do not cross a time step longer than this (+ slack)
    slack: Array  # () ε, seconds: the tolerance of every comparison with a length


class Geometry(NamedTuple):
    """The times around one block's windows (see `time_geometry`)."""

    tau: Array  # (*bt, n) times of the samples start − h − 1 .. start + L + h (hi)
    tau_lo: Array | None  # (*bt, n) their lo parts (see `TimeWindows`)
    seg: Array  # (*bt, n) segment numbers: a step longer than max_gap starts a segment
    to_end: Array  # (*bt, L) distance from each centre to its segment's nearer end
    h: int
    length: int


def time_geometry(tw: TimeWindows, mode: str, start: Any, length: int, h: int) -> Geometry:
    """The times of a block's windows, with one sample more halo than the windows reach.

    Beyond the ends the times continue at the mean step Δ = (t_{T−1} − t_0)/(T − 1), or
    periodically (period t_{T−1} − t_0 + Δ) for "wrap". In "shrink" and "truncate" the
    ends of the sequence end a segment too, and in "nearest" and "wrap" when the mean
    step is 0 (all times equal: no time beyond the ends to give the repeated samples).
    A step is a gap when it exceeds max_gap + ε (`TimeWindows.slack`).
    """
    times, lo = tw.times, tw.times_lo
    lead, t_len = times.shape[:-1], times.shape[-1]
    n = length + 2 * h + 2
    g = jnp.broadcast_to(start - (h + 1) + jnp.arange(n), (*lead, n))
    span = times[..., -1:] - times[..., :1]
    if lo is not None:
        span = span + (lo[..., -1:] - lo[..., :1])
    step = span / max(t_len - 1, 1)
    if mode == "wrap":
        src = jnp.mod(g, t_len)
        extra = jnp.floor_divide(g, t_len).astype(times.dtype) * (span + step)
    else:
        src = jnp.clip(g, 0, t_len - 1)
        extra = (g - src).astype(times.dtype) * step
    tau = jnp.take_along_axis(times, src, axis=-1)
    if lo is None:
        tau, tau_lo = tau + extra, None
    else:
        tau_lo = jnp.take_along_axis(lo, src, axis=-1) + extra
    step_ok = _difference(tau, tau_lo, 1, 0) <= tw.max_gap + tw.slack
    real = (g >= 0) & (g <= t_len - 1)
    edge = real[..., 1:] != real[..., :-1]
    if mode in ("shrink", "truncate"):
        step_ok = step_ok & ~edge
    else:  # the repeated samples would sit at the end's own time
        step_ok = step_ok & ~(edge & ~(step > 0))
    cut = jnp.concatenate([jnp.ones_like(step_ok[..., :1]), ~step_ok], axis=-1)
    seg = jnp.cumsum(cut.astype(jnp.int32), axis=-1)
    to_end = jnp.full((*lead, length), jnp.inf, times.dtype)
    if mode == "shrink":
        # Each sample's segment starts at `begin` and ends at `end` (indices in the block);
        # a segment that reaches the block's edge goes on beyond every window.
        k = jnp.broadcast_to(jnp.arange(n), cut.shape)
        begin = jax.lax.cummax(jnp.where(cut, k, 0), axis=cut.ndim - 1)
        stop = jnp.concatenate([cut[..., 1:], jnp.ones_like(cut[..., :1])], axis=-1)
        end = jax.lax.cummin(jnp.where(stop, k, n - 1), axis=cut.ndim - 1, reverse=True)
        begin_c, end_c = centred(begin, 0, h, length), centred(end, 0, h, length)
        centre = jnp.broadcast_to(h + 1 + jnp.arange(length), begin_c.shape)

        def between(a, b):  # τ_b − τ_a for index arrays into the block
            d = jnp.take_along_axis(tau, b, -1) - jnp.take_along_axis(tau, a, -1)
            if tau_lo is None:
                return d
            return d + (jnp.take_along_axis(tau_lo, b, -1) - jnp.take_along_axis(tau_lo, a, -1))

        inf = jnp.full(centre.shape, jnp.inf, times.dtype)
        before = jnp.where(begin_c == 0, inf, between(begin_c, centre))
        after = jnp.where(end_c == n - 1, inf, between(centre, end_c))
        to_end = jnp.minimum(before, after)
    return Geometry(tau, tau_lo, seg, to_end, h, length)


def _difference(hi: Array, lo: Array | None, a: int, b: int) -> Array:
    """x[..., a:] − x[..., b:] over the common length (a, b ∈ {0, 1}) for x = hi + lo."""
    n = hi.shape[-1] - max(a, b)

    def part(x):
        return x[..., a : a + n] - x[..., b : b + n]

    return part(hi) if lo is None else part(hi) + part(lo)


def centred(x: Array, i: Any, h: int, length: int) -> Array:
    """x[..., h + 1 + i + j] for the block's windows j = 0..L−1 (x with a halo of h + 1)."""
    return jax.lax.dynamic_slice_in_dim(x, h + 1 + i, length, axis=x.ndim - 1)


def gaussian_weights(
    geo: Geometry, sigma: Array, radius: Array, slack: Array, exclude_centre: bool
):
    """weight(i) → (*bt, L): exp(−(τ_{j+i} − τ_j)²/(2σ²)) for the taps of the same segment
    within `radius` (and, for "shrink", within the distance to the segment's nearer end),
    plus the slack ε (`TimeWindows.slack`, passed as `slack`).

    With `exclude_centre` (leave-one-out windows) the centre tap gets 0 and the weights are
    divided by the nearer neighbour's, so that they never all underflow, even for σ much
    shorter than a time step; σ = 0 is the limit σ → 0 (only the nearest taps count).
    """
    h, length = geo.h, geo.length
    tau_c, seg_c = centred(geo.tau, 0, h, length), centred(geo.seg, 0, h, length)
    tau_lo = geo.tau_lo
    lo_c = None if tau_lo is None else centred(tau_lo, 0, h, length)
    reach = jnp.minimum(radius, geo.to_end) + slack

    def d2_ok(i):
        d = centred(geo.tau, i, h, length) - tau_c
        if tau_lo is not None and lo_c is not None:
            d = d + (centred(tau_lo, i, h, length) - lo_c)
        return d * d, (centred(geo.seg, i, h, length) == seg_c) & (jnp.abs(d) <= reach)

    if exclude_centre and h > 0:
        # The nearest valid neighbour is at i = ±1 (sorted times): its weight becomes 1.
        (dl, okl), (dr, okr) = d2_ok(-1), d2_ok(1)
        inf = jnp.full_like(dl, jnp.inf)
        shift = jnp.minimum(jnp.where(okl, dl, inf), jnp.where(okr, dr, inf))
        shift = jnp.where(jnp.isfinite(shift), shift, jnp.zeros_like(shift))
    else:
        shift = jnp.zeros_like(tau_c)
    positive = sigma > 0
    # Double-where: σ = 0 never divides.
    scale = 0.5 / jnp.where(positive, sigma, jnp.ones_like(sigma)) ** 2

    def exponent(e):
        limit = jnp.where(e > 0, jnp.full_like(e, jnp.inf), jnp.zeros_like(e))
        return jnp.where(positive, e * scale, limit)

    def weight(i):
        d2, ok = d2_ok(i)
        if exclude_centre:
            ok = ok & (jnp.asarray(i) != 0)
        return jnp.where(ok, jnp.exp(-exponent(d2 - shift)), jnp.zeros_like(d2))

    return weight


def bad_time_window(tw: TimeWindows) -> Array:
    """() True for a negative or non-finite σ, a negative or NaN radius, max_gap ≤ 0 or NaN."""
    return (
        jnp.any(~(tw.sigma >= 0))
        | jnp.any(~jnp.isfinite(tw.sigma))
        | jnp.any(~(tw.radius >= 0))
        | ~(tw.max_gap > 0)
    )


def mask_bad_time_window(tw: TimeWindows) -> tuple[TimeWindows, Array]:
    """(stand-in window, bad): a bad window runs on σ = radius = max_gap = 1 (finite
    gradients), and its result is replaced by NaN."""
    bad = bad_time_window(tw)

    def safe(x):
        return jnp.where(bad, jnp.ones_like(x), x)

    return tw._replace(sigma=safe(tw.sigma), radius=safe(tw.radius), max_gap=safe(tw.max_gap)), bad


# ---------------------------------------------------------------------------------------
# The public arguments.


def check_real(x: Any, name: str, pair: bool = True) -> None:
    """Refuses what is not a real number (or, with `pair`, a pair of them): strings, None,
    booleans, complex numbers, other shapes; traced values by their dtype and shape."""
    dtype = getattr(x, "dtype", None)
    try:
        shape = tuple(np.shape(x))
        if dtype is None:
            dtype = np.asarray(x).dtype
    except (TypeError, ValueError):  # ragged sequences and other objects
        shape, dtype = (), np.dtype(object)
    shape_ok = shape == () or (pair and shape == (2,))
    if np.dtype(dtype).kind not in "iuf" or not shape_ok:
        what = "a number or a pair (rotation, translation)" if pair else "a number"
        raise ValueError(
            f"`{name}` must be {what} in seconds, got {x!r} (shape {shape}, dtype {dtype})"
        )


def _pair(x: Any, name: str) -> Array:
    """A scalar or a pair (rotations, translations) as a (2,) float array."""
    check_real(x, name)
    return jnp.broadcast_to(jnp.asarray(x), (2,))


def _one_value(x: Any) -> bool:
    """True for a scalar, or a concrete pair of equal values (one set of weights)."""
    a = jnp.asarray(x)
    if a.ndim == 0:
        return True
    return lie.checks.is_concrete(a) and bool(np.all(np.asarray(a) == np.asarray(a).flat[0]))


def check_seconds(x: Any, name: str, positive: bool = False) -> None:
    """σ and radius must be real numbers or pairs (max_gap a number); concrete ones finite
    and ≥ 0 (max_gap > 0, may be inf)."""
    check_real(x, name, pair=name != "max_gap")
    if not lie.checks.is_concrete(x):
        return
    v = np.asarray(x, np.float64)
    ok = (v > 0) if positive else (v >= 0)
    if not np.all(ok & ~np.isnan(v)):
        what = "positive" if positive else "non-negative"
        raise ValueError(f"`{name}` must be {what} (seconds), got {x!r}")
    if name != "max_gap" and not np.all(np.isfinite(v)):
        raise ValueError(f"`{name}` must be finite (seconds), got {x!r}")


def host_offsets(times: Any, t_len: int) -> tuple[np.ndarray, float]:
    """(offsets (rows, T) float64 from the first time of each row, first time of row 0)
    of concrete `times` or a `lie.io.Trajectory` (its exact integer ns when it has them).
    Raises ValueError for non-finite or decreasing times."""
    if isinstance(times, Trajectory):
        if times.stamps_ns is not None:
            ns = np.asarray(times.stamps_ns, np.int64)[None]
            return (ns - ns[:, :1]).astype(np.float64) * 1e-9, float(times.timestamps[0])
        times = times.timestamps
    kind = np.asarray(times).dtype.kind
    if kind not in "iuf":
        raise ValueError(f"`times` must be real numbers (seconds), got dtype kind {kind!r}")
    tn = np.asarray(times, np.float64).reshape(-1, t_len)
    if not np.all(np.isfinite(tn)):
        i = np.unravel_index(int(np.argmin(np.isfinite(tn))), np.shape(times))
        raise ValueError(f"`times` must be finite, got {np.asarray(times)[i]!r} at index {i}")
    offsets = tn - tn[:, :1]
    back = np.diff(offsets, axis=-1) < 0
    if np.any(back):
        r, k = np.unravel_index(int(np.argmax(back)), back.shape)
        raise ValueError(
            f"`times` must be non-decreasing along the time axis: time {k + 1} of row {r} "
            f"({tn[r, k + 1]!r}) is before time {k} ({tn[r, k]!r})"
        )
    return offsets, float(tn[0, 0])


def median_step(offsets: np.ndarray) -> float:
    """The median of the positive time steps of host `offsets` (rows, T); 0.0 when every
    time is equal (equal times are repeated samples, not steps)."""
    steps = np.diff(offsets, axis=-1)
    positive = steps[steps > 0]
    return float(np.median(positive)) if positive.size else 0.0


def input_unit(times: Any) -> float:
    """u: the spacing of the largest |time| of concrete `times` in their own float dtype
    (their rounding); 0 for integer times and a `Trajectory`'s exact ns stamps."""
    values = times
    if isinstance(times, Trajectory):
        values = None if times.stamps_ns is not None else times.timestamps
    if values is None:
        return 0.0
    a = np.asarray(values)
    if a.dtype.kind != "f" or not a.size:
        return 0.0
    return float(np.spacing(np.max(np.abs(a)).astype(a.dtype)))


def time_slack(times: Any, offsets: np.ndarray) -> float:
    """ε = `SLACK_STEPS` · Δ₊ + 2u of concrete `times` (module notes): Δ₊ the median
    positive step of their `offsets` (rows, T), u = `input_unit(times)`."""
    return SLACK_STEPS * median_step(offsets) + 2.0 * input_unit(times)


def _traced_slack(times: Array) -> Array:
    """`time_slack` of traced `times` (*b, T), computed in the program."""
    times = jnp.asarray(times)
    if times.dtype.kind != "f":
        times = times.astype(lie.checks.default_float(None))
    steps = jnp.diff(times, axis=-1)
    median = jnp.nanmedian(jnp.where(steps > 0, steps, jnp.nan))
    median = jnp.where(jnp.isfinite(median), median, jnp.zeros_like(median))
    unit = jnp.spacing(jnp.max(jnp.abs(times)))
    unit = jnp.where(jnp.isfinite(unit), unit, jnp.zeros_like(unit))
    return SLACK_STEPS * median + 2.0 * unit


def split_offsets(
    offsets: np.ndarray, t0: float, sigma: Any, dtype: Any, mode: str
) -> tuple[np.ndarray, np.ndarray | None]:
    """(hi, lo) of float64 `offsets` in `dtype` (lo None for float64; see the module notes).

    Raises ValueError when time differences would still be off by more than
    `_F32_TIME_TOL` σ (the "wrap" period rounds to the dtype) or, for σ = 0 or a traced σ,
    by half the smallest positive time step (times would merge or reorder).
    """
    if jnp.dtype(dtype) == jnp.float64:
        return offsets, None
    hi = offsets.astype(dtype)
    lo = (offsets - hi.astype(np.float64)).astype(dtype)
    if offsets.shape[-1] < 2:
        return hi, lo
    err = 2.0 * float(np.max(np.abs(hi.astype(np.float64) + lo.astype(np.float64) - offsets)))
    span = float(np.max(offsets[:, -1]))
    if mode == "wrap":  # the period is rounded to the dtype, at the seam
        err += 4.0 * float(np.spacing(np.asarray(span, dtype)))
    s = np.asarray(sigma, np.float64) if lie.checks.is_concrete(sigma) else np.zeros(1)
    s = s[s > 0]
    if s.size:
        bound, what = _F32_TIME_TOL * float(np.min(s)), f"{_F32_TIME_TOL} × sigma"
    else:
        steps = np.diff(offsets, axis=-1)
        positive = steps[steps > 0]
        if not positive.size:
            return hi, lo
        bound, what = 0.5 * float(np.min(positive)), "half the smallest time step"
    if err > bound:
        raise ValueError(
            f"`times` spans {span!r} s (from {t0!r}): in {jnp.dtype(dtype).name} "
            f"(mode {mode!r}) its time differences are good to only {err:.3g} s, more than "
            f"{what} = {bound:.3g} s; enable float64 (jax.config.update('jax_enable_x64', "
            "True)) and smooth float64 poses, or smooth shorter pieces"
        )
    return hi, lo


def _half_width(offsets: np.ndarray, radius: float, mode: str, unit: float = 0.0) -> int:
    """The most samples within `radius` + 2ε seconds on one side of any sample (rows of
    `offsets`), counting the samples beyond the ends for "nearest" and "wrap" (none where
    all times are equal: see `time_geometry`). ε = `SLACK_STEPS` · Δ₊ + 2 `unit` is the
    windows' slack (`time_slack`); twice it, so that this count on the host never misses
    a tap that the program's comparison (rounded differently) takes."""
    radius = radius + 2.0 * (SLACK_STEPS * median_step(offsets) + 2.0 * unit)
    best = 0
    t_len = offsets.shape[-1]
    for row in offsets:
        step = (row[-1] - row[0]) / max(t_len - 1, 1)
        ext = row
        shift = 0
        if mode == "wrap" and step > 0:
            period = row[-1] - row[0] + step
            ext = np.concatenate([row - period, row, row + period])
            shift = t_len
        for a in range(0, t_len, _CHUNK):
            idx = np.arange(a, min(a + _CHUNK, t_len)) + shift
            right = np.searchsorted(ext, ext[idx] + radius, side="right") - 1 - idx
            left = idx - np.searchsorted(ext, ext[idx] - radius, side="left")
            best = max(best, int(right.max(initial=0)), int(left.max(initial=0)))
        if mode == "nearest" and step > 0:
            best = max(best, int(np.floor(radius / step)))
    return best


def time_windows(
    times: Any,
    batch: tuple[int, ...],
    sigma: Any,
    radius: Any,
    max_gap: Any,
    half_width: Any,
    mode: str,
    dtype: Any,
) -> tuple[TimeWindows, int, bool]:
    """(the checked `TimeWindows`, the half width h (samples) of the windows, whether the
    translations share the rotations' weights: one σ and one radius)."""
    t_len = batch[-1]
    if sigma is None:
        raise ValueError("`times` needs `sigma` (the Gaussian's standard deviation, seconds)")
    shape = (t_len,) if isinstance(times, Trajectory) else tuple(np.shape(times))
    if len(shape) == 0 or shape[-1] != t_len or (len(shape) > 1 and shape != batch):
        raise ValueError(
            f"`times` must have shape ({t_len},) or the trajectory's batch shape {batch}, "
            f"got {shape}"
        )
    values = times.timestamps if isinstance(times, Trajectory) else times
    kind = np.dtype(getattr(values, "dtype", None) or np.asarray(values).dtype).kind
    if kind not in "iuf":
        raise ValueError(f"`times` must be real numbers (seconds), got dtype kind {kind!r}")
    check_seconds(sigma, "sigma")
    sig = _pair(sigma, "sigma")
    if radius is not None:
        check_seconds(radius, "radius")
    rad = 3.0 * sig if radius is None else _pair(radius, "radius")
    if max_gap is not None:
        check_seconds(max_gap, "max_gap", positive=True)
    float_dtype = jnp.dtype(dtype)  # the poses' (float) dtype: the same whatever x64 says
    slack: Any
    if isinstance(times, Trajectory) or lie.checks.is_concrete(times):
        offsets, t0 = host_offsets(times, t_len)
        hi, lo = split_offsets(offsets, t0, sigma, float_dtype, mode)
        slack = time_slack(times, offsets)
        if max_gap is None:
            median = median_step(offsets)
            max_gap = GAP_STEPS * median if median > 0 else np.inf
        if half_width is None:
            if not lie.checks.is_concrete(rad):
                raise ValueError("a traced `sigma` or `radius` needs `half_width` (samples)")
            reach = float(np.max(np.asarray(rad)))
            half_width = _half_width(offsets, reach, mode, input_unit(times))
        t_arr = jnp.asarray(hi.reshape(shape), float_dtype)
        t_lo = None if lo is None else jnp.asarray(lo.reshape(shape), float_dtype)
    else:
        lie.checks.check_sorted(times, "times", strict=False)
        if max_gap is None or half_width is None:
            raise ValueError(
                "traced `times` (under jit) need `half_width` (samples) and `max_gap` "
                "(seconds), which are otherwise derived from concrete times"
            )
        t_arr = jnp.asarray(times).astype(float_dtype)
        t_lo = None
        slack = _traced_slack(times)
    h = check_positive_int(half_width, "half_width", minimum=0)
    tw = TimeWindows(
        t_arr,
        t_lo,
        sig.astype(float_dtype),
        rad.astype(float_dtype),
        jnp.asarray(max_gap, float_dtype),
        jnp.asarray(slack, float_dtype),
    )
    shared = _one_value(sigma) and (radius is None or _one_value(radius))
    return tw, h, shared
