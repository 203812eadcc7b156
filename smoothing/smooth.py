"""Temporal smoothing of rotation (and rigid-motion) trajectories, in bounded memory.

A trajectory has time on its **last batch axis**: an `SO3` of batch shape (*b, T). Each
output sample t is a weighted average of the samples t + j, j = −h..h, with the kernel's
weights (K = 2h + 1 taps, K odd), computed as

- ``"quaternion"``: the sign-aligned kernel-weighted sum of quaternions, normalised (the
  lecture's recipe: a temporal convolution followed by normalisation; docs/design.md §5);
- ``"chordal"``: the kernel-weighted sum of rotation matrices, projected onto SO(3);
- ``"geodesic"``: the weighted geodesic (ML) mean of each window (`geodesic_mean`);
- ``"robust"``: the weighted robust mean of each window (`robust_mean`).

Edge modes (what the window sees beyond the ends of the sequence):

- ``"nearest"``: the sequence is extended by repeating its first and last samples.
- ``"shrink"``: the window shrinks symmetrically near the ends: at distance d from the
  nearest end only the taps |j| ≤ d are used (renormalised), so the end samples are kept
  unchanged and the window stays centred (no lag at the ends).
- ``"truncate"``: taps that fall outside the sequence are dropped and the remaining
  weights renormalised (a one-sided window near the ends).
- ``"wrap"``: periodic extension (for closed trajectories).

The translations of an `SE3` trajectory are smoothed by the same normalised weights.

**Memory.** The time axis is processed in blocks of about 2¹⁵ samples (of the whole
batch) in a ``lax.fori_loop``: each block reads its samples and a halo of h samples on
either side (edge samples or the other end at the ends of the sequence), computes its
windows and writes them into the output in place. The peak memory is the input, the
output and one block's temporaries, for every method and edge mode (the geodesic and
robust methods hold one block's (L, K) windows, about 2¹⁹ window samples). A trajectory
that fits in one block is one block: no loop.

Bad input: see docs/smoothing.md ("bad input → what you get").
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple, TypeVar

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

import lie
from lie import quaternion as quat
from lie.compilation import jit
from lie.io import Trajectory

from ._input import (
    build_group,
    check_flag,
    check_group_values,
    check_positive_int,
    nan_where,
    real_array,
    report_if,
    rescale,
    split_group,
    unit,
)
from ._time import TimeWindows, gaussian_weights, mask_bad_time_window, time_geometry, time_windows
from .closed_form import PAIRS, chordal_from_moments, dominant_quaternion
from .geodesic import geodesic_mean
from .robust import robust_mean

__all__ = ["smooth"]

G = TypeVar("G", bound=lie.Group)

_METHODS = ("quaternion", "chordal", "geodesic", "robust")
_MODES = ("nearest", "shrink", "truncate", "wrap")
_POWER_STEPS = 4
# Samples (over the whole batch) per block; the windows of the geodesic and robust methods
# count K samples each.
_BLOCK_ELEMENTS = 1 << 15
# The geodesic and robust methods: window samples (L·K over the batch) per block, at most
# 2¹⁵ windows. Fewer, larger blocks: each block's solve runs as long as its slowest window,
# so every extra block adds the iterations of its own slowest window.
_WINDOW_ELEMENTS = 1 << 19
# The (L, K) windows of the geodesic and robust methods are stacked from static slices up
# to this many taps, filled in a loop beyond.
_UNROLL = 33


class _Config(NamedTuple):
    method: str
    mode: str
    h: int  # half width of the window in samples
    block: int  # time samples per block
    with_info: bool
    exclude_centre: bool  # leave-one-out windows: the centre sample gets weight 0
    items: tuple  # options of the window means (geodesic, robust)
    may_be_empty: bool = False  # windows can lose every tap (time-aware windows)
    shared_sigma: bool = True  # the translations use the rotations' weights


# ---------------------------------------------------------------------------------------
# Kernel checks.


def _check_kernel(kernel, dtype):
    """The kernel as a (K,) array of `dtype`, after the eager shape and value checks."""
    k = real_array(kernel, "kernel")
    if k.ndim != 1:
        raise ValueError(f"`kernel` must be 1-D, got shape {tuple(k.shape)}")
    if k.shape[0] % 2 == 0:
        raise ValueError(f"`kernel` must have an odd number of taps, got {k.shape[0]}")
    if k.dtype.kind not in "biuf":
        raise ValueError(f"`kernel` must be real, got dtype {k.dtype}")
    if lie.checks.is_concrete(kernel):
        kn = np.asarray(kernel, np.float64)  # the input itself: jnp ops trace under jit
        if not np.all(np.isfinite(kn)) or np.any(kn < 0) or not np.max(kn) > 0:
            raise ValueError("`kernel` must be finite, non-negative and not sum to zero")
        if not np.max(kn.astype(np.dtype(dtype))) > 0:
            raise ValueError(f"`kernel` underflows to zero in {jnp.dtype(dtype).name}")
    else:
        report_if(_bad_kernel(k)[None], "kernel", "must be finite, non-negative and not all 0")
    return k.astype(dtype)


def _bad_kernel(k):
    return jnp.any(k < 0) | jnp.any(~jnp.isfinite(k)) | ~jnp.any(k > 0)


def _mask_bad_kernel(k):
    """(k_safe, bad): a bad kernel becomes ones; a good one is rescaled to a maximum in
    [½, 1) (any positive scale works, and no window sum can then overflow or underflow)."""
    bad = _bad_kernel(k)
    return rescale(jnp.where(bad, jnp.ones_like(k), k))[0], bad


# ---------------------------------------------------------------------------------------
# One block: windows of L consecutive samples, read with a halo of h samples per side.

# A tap's weights: weight(i) for the tap offset i ∈ [−h, h] (a Python int, or traced in a
# loop over long windows) -> (L,) or (*b, L) weights of the L windows of the block.
TapWeights = Callable[[Any], Array]


def _sample_weights(
    k: Array, mode: str, start: Array, length: int, t_len: int, exclude_centre: bool
) -> TapWeights:
    """The kernel's taps for the windows centred at samples start .. start + length − 1."""
    h = k.shape[0] // 2
    g = start + jnp.arange(length)  # the windows' centres (global sample indices)

    def weight(i):
        w = jnp.broadcast_to(jax.lax.dynamic_index_in_dim(k, i + h, keepdims=False), g.shape)
        if mode == "truncate":
            w = jnp.where((g + i >= 0) & (g + i <= t_len - 1), w, jnp.zeros_like(w))
        elif mode == "shrink":  # |i| ≤ distance to the nearest end
            w = jnp.where(jnp.abs(i) <= jnp.minimum(g, t_len - 1 - g), w, jnp.zeros_like(w))
        if exclude_centre:
            w = jnp.where(i == 0, jnp.zeros_like(w), w)
        return w

    return weight


def _taps(h: int, body, carry):
    """carry ← body(i, carry) for the tap offsets i = −h..h, in a ``lax.fori_loop``.

    A loop, also for short windows: its result is materialised once, where the same sum
    written out tap by tap is an elementwise chain that XLA recomputes inside every one of
    its consumers (the ten moments feed the power iteration entry by entry), which costs
    both compile time and run time. The first tap
    runs before the loop, so that the carry has the types of the body's output (inside
    `shard_map` the sums vary along the mesh axis, the zeros they start from do not).
    Windows of up to `_UNROLLED_TAPS` taps are written out with static offsets instead:
    XLA's partitioner turns static slices of a time-sharded input into a halo exchange,
    where a loop's dynamic slices make it gather the whole trajectory.
    """
    if 2 * h + 1 <= _UNROLLED_TAPS:
        for i in range(-h, h + 1):
            carry = body(i, carry)
        return carry
    return jax.lax.fori_loop(-h + 1, h + 1, body, body(-h, carry))


# Windows up to this many taps are summed with static offsets (see `_taps`).
_UNROLLED_TAPS = 7


def _tap(x: Array, i, h: int, length: int) -> Array:
    """The samples tap i reads: x (*b, length + 2h, d) -> (*b, length, d)."""
    if isinstance(i, int):
        return jax.lax.slice_in_dim(x, h + i, h + i + length, axis=-2)
    return jax.lax.dynamic_slice_in_dim(x, h + i, length, axis=-2)


def _outer(q: Array) -> Array:
    """The 10 distinct entries of q qᵀ, (*, 4) -> (*, 10)."""
    return jnp.stack([q[..., i] * q[..., j] for i, j in PAIRS], axis=-1)


class _Weights(NamedTuple):
    """The tap weights of one block's windows (see `TapWeights`), for the rotations and
    for the translations (the same function when they share them)."""

    rotation: TapWeights
    translation: TapWeights


def _block(qe, te, weights: _Weights, cfg: _Config, length: int):
    """Smooths the L = `length` windows of one block.

    qe (*b, L + 2h, 4), te (*b, L + 2h, 3) or None: the block's samples with their halo.
    Returns (wxyz (*b, L, 4), translation (*b, L, 3) or None, info of shape (*b, L)).
    """
    h = cfg.h
    qe = unit(qe)
    batch = qe.shape[:-2]
    dtype = qe.dtype
    shared = weights.translation is weights.rotation

    def w_of(i, fn=weights.rotation):
        return jnp.broadcast_to(fn(i).astype(dtype), (*batch, length))

    outer = _outer(qe) if cfg.method in ("quaternion", "chordal") else None

    def first_pass(i, acc):
        wi = w_of(i)
        total, moments, total_t, tsum = acc
        if outer is not None:
            moments = moments + wi[..., None] * _tap(outer, i, h, length)
        if te is not None:
            wt = wi if shared else w_of(i, weights.translation)
            total_t = total_t + wt
            tsum = tsum + wt[..., None] * _tap(te, i, h, length)
        return total + wi, moments, total_t, tsum

    zero = jnp.zeros((*batch, length), dtype)
    n_moments = 10 if cfg.method in ("quaternion", "chordal") else 0
    acc0 = (
        zero,
        jnp.zeros((*batch, length, n_moments), dtype),
        zero,
        None if te is None else jnp.zeros((*batch, length, 3), dtype),
    )
    total, moments, total_t, tsum = _taps(h, first_pass, acc0)
    # A window whose taps are all zero keeps its centre sample (double-where: the stand-in
    # sums keep the unused branch finite, so that gradients are not NaN). With a kernel in
    # samples, "nearest" and "wrap" windows see every tap, one of which is positive.
    may_be_empty = cfg.may_be_empty or cfg.mode in ("shrink", "truncate") or cfg.exclude_centre
    empty = ~(total > 0) if may_be_empty else None
    qc = _tap(qe, 0, h, length)
    info: dict[str, Array] = {}

    def unless_empty(fallback, x, none=empty):
        return x if none is None else jnp.where(none[..., None], fallback, x)

    if cfg.method in ("quaternion", "chordal"):
        moments = unless_empty(_outer(qc), moments)
        if cfg.method == "chordal":
            q_out = chordal_from_moments(moments)
        else:
            v = dominant_quaternion(moments, _POWER_STEPS)

            def aligned_sum(i, acc):
                qi = _tap(qe, i, h, length)
                s = jnp.where(jnp.sum(qi * v, axis=-1) < 0, -w_of(i), w_of(i))
                return acc + s[..., None] * qi

            qsum = _taps(h, aligned_sum, jnp.zeros((*batch, length, 4), dtype))
            q_out = quat.normalize(unless_empty(qc, qsum))
    else:
        q_out, info = _window_means(qe, w_of, empty, cfg, length)
    t_out = None
    if te is not None:
        total_t = total if shared else total_t
        empty_t = ~(total_t > 0) if may_be_empty else None
        tc = _tap(te, 0, h, length)
        safe = total_t if empty_t is None else jnp.where(empty_t, jnp.ones_like(total_t), total_t)
        t_out = unless_empty(tc, tsum / safe[..., None], empty_t)
    return q_out, t_out, info


def _window_means(qe, w_of, empty, cfg: _Config, length: int):
    """The geodesic or robust mean of each window: the block's (L, K) windows at once."""
    h, k_len = cfg.h, 2 * cfg.h + 1
    batch = qe.shape[:-2]
    if k_len <= _UNROLL:
        windows = jnp.stack([_tap(qe, i, h, length) for i in range(-h, h + 1)], axis=-2)
        weights = jnp.stack([w_of(i) for i in range(-h, h + 1)], axis=-1)
    else:

        def column(i, acc):
            win, wts = acc
            win = jax.lax.dynamic_update_index_in_dim(win, _tap(qe, i, h, length), i + h, -2)
            return win, jax.lax.dynamic_update_index_in_dim(wts, w_of(i), i + h, -1)

        acc = (
            jnp.zeros((*batch, length, k_len, 4), qe.dtype),
            jnp.zeros((*batch, length, k_len), qe.dtype),
        )
        windows, weights = jax.lax.fori_loop(-h, h + 1, column, acc)
    if empty is not None:
        centre = (jnp.arange(k_len) == h).astype(qe.dtype)
        weights = jnp.where(empty[..., None], centre, weights)
    mean = geodesic_mean if cfg.method == "geodesic" else robust_mean
    options = dict(cfg.items)
    # The public mean checks its options; validation of the (internal) windows is off.
    with lie.checks.validation(False):
        res = mean(lie.SO3(wxyz=windows), weights, return_info=cfg.with_info, **options)
    if isinstance(res, tuple):  # with cfg.with_info: (mean, info)
        return res[0].wxyz, res[1]
    return res.wxyz, {}


# ---------------------------------------------------------------------------------------
# The driver: one block, or a loop over blocks that writes into the output in place.


def _read(x: Array, start, length: int, h: int, mode: str) -> Array:
    """x's samples start − h .. start + length + h − 1 along axis −2 (edge or periodic)."""
    t_len = x.shape[-2]
    if length == t_len:
        # The whole sequence: padded with static slices, which keeps a sharding of the
        # time axis (XLA partitions them as halo exchanges; a gather is replicated).
        return _pad(x, h, mode, axis=x.ndim - 2)
    g = start - h + jnp.arange(length + 2 * h)
    idx = jnp.mod(g, t_len) if mode == "wrap" else jnp.clip(g, 0, t_len - 1)
    return jnp.take(x, idx, axis=-2, mode="clip")


def _pad(x: Array, h: int, mode: str, axis: int) -> Array:
    """x extended by h samples on either side of `axis`: periodic or repeated ends."""
    if h == 0:
        return x
    widths = [(0, 0)] * x.ndim
    widths[axis] = (h, h)
    return jnp.pad(x, widths, mode="wrap" if mode == "wrap" else "edge")


def _run(q, t, spec, cfg: _Config):
    """Smooths q (*b, T, 4) and t (*b, T, 3) or None with the kernel spec: a kernel in
    samples k (K,) or a `TimeWindows`."""
    t_len = q.shape[-2]
    length = min(cfg.block, t_len)
    n_blocks = math.ceil(t_len / length)

    def weights(start) -> _Weights:
        if not isinstance(spec, TimeWindows):
            w = _sample_weights(spec, cfg.mode, start, length, t_len, cfg.exclude_centre)
            return _Weights(w, w)
        geo = time_geometry(spec, cfg.mode, start, length, cfg.h)
        wr = gaussian_weights(geo, spec.sigma[0], spec.radius[0], spec.slack, cfg.exclude_centre)
        if t is None or cfg.shared_sigma:
            return _Weights(wr, wr)
        wt = gaussian_weights(geo, spec.sigma[1], spec.radius[1], spec.slack, cfg.exclude_centre)
        return _Weights(wr, wt)

    def block(start):
        te = None if t is None else _read(t, start, length, cfg.h, cfg.mode)
        return _block(_read(q, start, length, cfg.h, cfg.mode), te, weights(start), cfg, length)

    if n_blocks == 1:
        return block(jnp.asarray(0))
    axis = q.ndim - 2  # the time axis of every output: (*b, T, 4), (*b, T, 3), (*b, T)

    def body(i, outs):
        # The last block is shifted back to end at T (it recomputes a few windows).
        start = jnp.minimum(i * length, t_len - length)
        return jax.tree_util.tree_map(
            lambda o, p: jax.lax.dynamic_update_slice_in_dim(o, p, start, axis=axis),
            outs,
            block(start),
        )

    def buffer(s):  # the output for all of T of a block result s (*b, L, ...)
        # Zeros "like" the inputs: inside `shard_map` they then vary along the mesh axes
        # the inputs vary along, as the blocks written into them do (a loop's carry must
        # keep its type). Every sample is overwritten by a block.
        shape = (*s.shape[:axis], t_len, *s.shape[axis + 1 :])
        z = jnp.zeros_like(q, shape=shape, dtype=s.dtype)
        if t is not None:
            z = jnp.where(jnp.zeros_like(t, shape=shape, dtype=bool), z, z)
        return z

    outs0 = jax.tree_util.tree_map(buffer, jax.eval_shape(block, jnp.asarray(0)))
    return jax.lax.fori_loop(0, n_blocks, body, outs0)


# The one compiled entry point of this module: `jit(solver=True)` of `lie.compilation` (an
# `equinox.filter_jit` with the solver compile options, docs/design.md §6.4) traces the
# arrays and keys the compilation on everything else (the configuration, including the options of
# the window means, which may be optimistix solver objects).
@jit(solver=True)
def _smooth_kernel(q, spec, t, cfg: _Config):
    if isinstance(spec, TimeWindows):
        spec, bad = mask_bad_time_window(spec)
    else:
        spec, bad = _mask_bad_kernel(spec)
    q_out, t_out, info = _run(q, t, spec, cfg)
    batch = q.shape[:-1]
    bad = jnp.broadcast_to(bad, batch)
    if cfg.with_info:
        info = {**info, "converged": info["converged"] & ~bad}
    t_out = None if t_out is None else nan_where(bad, t_out)
    return nan_where(bad, q_out), t_out, info


def _block_length(block_size: Any, batch: tuple[int, ...], k_len: int, method: str) -> int:
    """Time samples per block: `block_size`, or about 2¹⁵ samples of the whole batch
    (2¹⁹ / K for the geodesic and robust methods, at most 2¹⁵)."""
    if block_size is not None:
        return check_positive_int(block_size, "block_size")
    rows = math.prod(batch[:-1])
    if method in ("geodesic", "robust"):
        return max(16, min(_BLOCK_ELEMENTS, _WINDOW_ELEMENTS // k_len) // rows)
    return max(16, _BLOCK_ELEMENTS // rows)


def smooth(
    trajectory: G,
    kernel: Float[ArrayLike, " K"] | None = None,
    *,
    times: Float[ArrayLike, "*b T"] | Trajectory | None = None,
    sigma: float | Float[ArrayLike, 2] | None = None,
    radius: float | Float[ArrayLike, 2] | None = None,
    max_gap: float | None = None,
    half_width: int | None = None,
    method: str = "quaternion",
    mode: str = "nearest",
    block_size: int | None = None,
    return_info: bool = False,
    **kwargs: Any,
) -> G | tuple[G, dict[str, Array]]:
    """Smooth a rotation or rigid-motion trajectory with a temporal kernel.

    Two ways to give the window:

    - a kernel in samples, ``smooth(trajectory, kernel)``: sample t + j gets weight
      kernel[h + j] (see the module notes);
    - a Gaussian in seconds on (possibly irregular) timestamps,
      ``smooth(trajectory, times=t, sigma=σ)``: sample j of the window of sample i gets
      weight exp(−(t_j − t_i)²/(2σ²)) for |t_j − t_i| ≤ `radius` (default 3σ); windows do
      not cross a time step longer than `max_gap` (a dropout: the samples beyond it are
      dropped, as at the ends in "truncate"; in "shrink" a gap counts as an end). At the
      ends of the sequence the edge modes apply as for kernels; the samples beyond the
      ends have times that continue at the mean time step (periodically for "wrap").
      σ = 0 is the limit σ → 0 (no smoothing; samples with equal times are averaged).

    See the module notes for the methods, edge modes and memory (the time-aware path
    works block by block too). Works under ``jit`` (the window length, `method` and
    `mode` are static) and ``vmap``, and is differentiable in the trajectory, the kernel
    values and σ.

    Arguments:
        trajectory: an `SO3` of batch shape (*b, T) (time on the last batch axis), or an
            `SE3` (translations smoothed with the same weights, or with their own σ).
        kernel: non-negative weights in samples, shape (K,), K odd, e.g.
            ``binomial_kernel(5)`` = [1, 4, 6, 4, 1]/16. It is normalised to sum 1 (per
            window, after the edge mode drops taps). Not given with `times`.
        times: timestamps in seconds, shape (T,) or (*b, T), non-decreasing (equal times
            are allowed), or a `lie.io.Trajectory` (its exact integer ns stamps when it
            has them). Concrete times are used as offsets from their first value,
            computed in float64 on the host (epoch seconds keep their precision), and
            traced in the poses' dtype (float32: as two floats, so that differences do
            not round; docs/smoothing.md). Under ``jit`` pass offsets.
        sigma: the Gaussian's standard deviation in seconds, ≥ 0; a pair (σ_rotation,
            σ_translation) smooths the translations of an `SE3` with their own σ (as
            `select_sigma` chooses them).
        radius: the window's half width in seconds (default 3σ; a pair like `sigma`).
        max_gap: the longest time step a window crosses, seconds (default five median time
            steps of concrete `times`; required under ``jit``).
        half_width: the most samples a window reaches on one side, h (the window holds up
            to 2h + 1 samples): by default the most samples within `radius` of any
            sample, computed from concrete times; required under ``jit`` (a static
            integer) or when σ or `radius` is traced.
        method: ``"quaternion"`` (default), ``"chordal"``, ``"geodesic"`` or ``"robust"``.
        mode: ``"nearest"`` (default), ``"shrink"``, ``"truncate"`` or ``"wrap"``.
        block_size: time samples per block (default: about 2¹⁵ samples of the whole batch,
            2¹⁹ / K, at most 2¹⁵, for the geodesic and robust methods); the result does
            not depend on it.
        return_info: with the geodesic and robust methods, also return the solver info
            of every window: a dict of arrays of shape (*b, T) (``num_steps``,
            ``converged``, and for the geodesic method ``cost``; see `geodesic_mean`).
        **kwargs: passed on to `geodesic_mean` / `robust_mean` (e.g. ``loss``,
            ``max_steps``); not accepted by the quaternion and chordal methods.

    Returns:
        An `SO3` (or `SE3`) of batch shape (*b, T); with ``return_info`` a pair
        (smoothed, info). A kernel with negative or non-finite taps, or summing to zero,
        raises ``ValueError`` when concrete and gives NaN under ``jit`` (likewise a
        negative or NaN σ or radius, or a max_gap ≤ 0). Any positive scale of the kernel
        works. A window whose remaining taps are all zero (a kernel with zero taps at the
        ends in the "shrink" and "truncate" modes, or a sample isolated by gaps) keeps its
        centre sample.

    Raises:
        ValueError: for an unknown method or mode, a kernel of even length or not 1-D,
            both or neither of `kernel` and `times`, times of the wrong shape, unsorted or
            non-finite concrete times, a float32 "wrap" period that would round, a bad
            concrete kernel, σ, radius or max_gap, a
            trajectory without a time axis or of length 0, a block size that is not a
            positive integer, or ``return_info`` with the quaternion or chordal method.
    """
    if method not in _METHODS:
        raise ValueError(f"`method` must be one of {_METHODS}, got {method!r}")
    if mode not in _MODES:
        raise ValueError(f"`mode` must be one of {_MODES}, got {mode!r}")
    return_info = check_flag(return_info, "return_info")
    if (kwargs or return_info) and method in ("quaternion", "chordal"):
        extra = sorted(kwargs) + (["return_info"] if return_info else [])
        raise ValueError(f"method {method!r} takes no extra arguments, got {extra}")
    if "init" in kwargs and not (kwargs["init"] is None or isinstance(kwargs["init"], str)):
        raise ValueError("`init` of the window means must be 'quaternion' or 'chordal'")
    if (kernel is None) == (times is None):
        raise ValueError("give either `kernel` (in samples) or `times` and `sigma` (seconds)")
    if times is None and not (
        sigma is None and radius is None and max_gap is None and half_width is None
    ):
        raise ValueError("`sigma`, `radius`, `max_gap` and `half_width` go with `times`")
    q, t, cls = split_group(trajectory, "trajectory")
    check_group_values(q, t, "trajectory")
    batch = tuple(q.shape[:-1])
    if len(batch) == 0:
        raise ValueError("`trajectory` needs a time axis (its last batch axis); got batch ()")
    if batch[-1] == 0:
        raise ValueError("cannot smooth an empty trajectory (T = 0)")
    spec: Any
    if times is None:
        spec = _check_kernel(kernel, q.dtype)
        h = spec.shape[0] // 2
        shared = True
    else:
        spec, h, shared = time_windows(
            times, batch, sigma, radius, max_gap, half_width, mode, q.dtype
        )
    block = _block_length(block_size, batch, 2 * h + 1, method)
    items = tuple(sorted(kwargs.items()))
    cfg = _Config(
        method,
        mode,
        h,
        block,
        bool(return_info),
        False,
        items,
        may_be_empty=times is not None,
        shared_sigma=shared,
    )
    q_out, t_out, info = _smooth_kernel(q, spec, t, cfg)
    out = build_group(cls, q_out, t_out)
    return (out, info) if return_info else out


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
