"""Estimating a constant clock offset between two trajectories (`estimate_offset`).

A camera's and a motion-capture system's clocks often differ by a constant. The search
shifts the estimate's times by candidate offsets, fits at each the alignment the caller
will evaluate with (``"se3"``, ``"sim3"`` for a monocular estimate's scale, ``"4dof"``,
``"origin"``, ``"none"`` or a given `Sim3`) and keeps the offset whose fitted estimate is
closest to the reference. It never answers outside its window: an optimum at the window's
edge may lie beyond it, so it is refused with a `ValueError` that says to widen `window`.
`lie.align` re-exports `estimate_offset` and `TimeOffset`; `lie.metrics.ape`/`rpe` call it
for ``offset="auto"`` with their own ``align=``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from . import _fits, _host
from .sim3 import Sim3
from .trajectory import Trajectory

__all__ = ["TimeOffset", "estimate_offset"]


def __dir__() -> list[str]:
    return list(__all__)


def _seconds(x: Any, name: str, positive: bool = False) -> float:
    """`x` as finite non-negative (or positive) seconds, or a `ValueError` naming `name`."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"`{name}` must be a number of seconds, got {x!r}") from None
    if not np.isfinite(v) or v < 0 or (positive and v == 0):
        what = "positive" if positive else "non-negative"
        raise ValueError(f"`{name}` must be finite and {what}, got {v!r}")
    return v


def _nearest(r: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest sorted reference time r for each q (any shape), and |q − r_j|."""
    if r.size == 1:
        j = np.zeros(q.shape, np.int64)
    else:
        j = np.clip(np.searchsorted(r, q), 1, r.size - 1)
        left = np.abs(q - r[j - 1]) <= np.abs(q - r[j])
        j = np.where(left, j - 1, j)
    return j, np.abs(q - r[j])


def _finite_positions(p: np.ndarray, name: str) -> np.ndarray:
    bad = ~np.all(np.isfinite(p), axis=-1)
    if bad.any():
        raise ValueError(f"`{name}` has a non-finite position at row {int(np.argmax(bad))}")
    return p


@dataclasses.dataclass(frozen=True)
class TimeOffset:
    """The result of `estimate_offset`.

    Attributes:
        offset: seconds to add to the estimate's times (t_est + offset ≈ t_ref), within
            the search window.
        criterion: ``"ape"`` or ``"matches"``.
        value: the criterion at `offset` (translation RMSE in metres, or the match count).
        matches: estimate poses with a reference time within `max_dt` at `offset`.
        offsets: the coarse grid searched, seconds, shape (C,).
        values: the criterion on that grid, shape (C,) (inf where too few poses matched).
        alignment: the alignment fitted at each offset (``"none"`` for a given `Sim3`,
            which is applied first).
    """

    offset: float
    criterion: str
    value: float
    matches: int
    offsets: np.ndarray
    values: np.ndarray
    alignment: str = "se3"


def _search_alignment(align: Any, with_scale: Any, n_align: Any, gravity: Any):
    """(method, n or None, unit gravity or None) of the search, validated."""
    if isinstance(align, Sim3) or align is None:
        method = "none"
    elif isinstance(align, str) and align in _fits.ALIGNMENTS:
        method = align
    else:
        raise ValueError(
            f"`align` must be None, one of {_fits.ALIGNMENTS} or a Sim3, got {align!r}"
        )
    if not isinstance(with_scale, bool):
        raise ValueError(f"`with_scale` must be True or False, got {with_scale!r}")
    if with_scale:
        if align not in ("se3", "sim3"):
            raise ValueError(
                f"`with_scale=True` means align='sim3' and contradicts align={align!r}"
            )
        method = "sim3"
    _fits.aligned_count(n_align, 1, "n_align")  # refuses a bad n_align before the search
    g = None
    if method == "4dof":
        g = np.asarray(gravity, np.float64)
        norm = float(np.linalg.norm(g)) if g.shape == (3,) else float("nan")
        if not (np.isfinite(norm) and norm > 0):
            raise ValueError(f"`gravity` must be a finite non-zero vector (3,), got {gravity!r}")
        g = g / norm
    return method, None if n_align is None else int(n_align), g


def _rotation_at(tr: np.ndarray, q_ref: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The reference rotation matrices at times t (C,) inside its span: the slerp of the
    neighbouring rows (the rotational counterpart of the positions' linear interpolation)."""
    if tr.size == 1:
        return np.broadcast_to(_host.matrices(q_ref[0]), (*t.shape, 3, 3))
    i = np.clip(np.searchsorted(tr, t, side="right") - 1, 0, tr.size - 2)
    h = tr[i + 1] - tr[i]
    f = np.clip(np.where(h > 0, (t - tr[i]) / np.where(h > 0, h, 1.0), 0.0), 0.0, 1.0)
    a, b = q_ref[i], q_ref[i + 1]
    dot = np.sum(a * b, axis=-1)
    b = np.where(dot[:, None] < 0, -b, b)
    theta = np.arccos(np.clip(np.abs(dot), 0.0, 1.0))
    sin = np.sin(theta)
    small = sin < 1e-9
    safe = np.where(small, 1.0, sin)
    wa = np.where(small, 1 - f, np.sin((1 - f) * theta) / safe)
    wb = np.where(small, f, np.sin(f * theta) / safe)
    q = wa[:, None] * a + wb[:, None] * b
    return _host.matrices(q / np.linalg.norm(q, axis=-1, keepdims=True))


def _fitted(method, x, y, w, g, first, r_ref0, r_est) -> np.ndarray:
    """The estimate positions x (C, N, 3) after the `method` fit to y (C, N, 3) with
    weights w (C, N); for "origin", `first` (C,) is the first matched row, r_ref0 (C, 3, 3)
    the reference rotation at its time and r_est (N, 3, 3) the estimate's rotations."""
    if method == "none":
        return x
    if method == "origin":
        c = np.arange(x.shape[0])
        r = r_ref0 @ np.swapaxes(r_est[first], -1, -2)
        return y[c, first][:, None, :] + np.einsum("cij,cnj->cni", r, x - x[c, first][:, None])
    if method == "4dof":
        sin_part, cos_part, mx, my = _fits.yaw_core(np, x, y, w, g)
        psi = np.arctan2(sin_part, cos_part)[:, None, None]
        cross = np.array([[0.0, -g[2], g[1]], [g[2], 0.0, -g[0]], [-g[1], g[0], 0.0]])  # g ×
        r = np.cos(psi) * np.eye(3) + np.sin(psi) * cross + (1 - np.cos(psi)) * np.outer(g, g)
        t = my - np.einsum("cij,cj->ci", r, mx)
        return np.einsum("cij,cnj->cni", r, x) + t[:, None, :]
    r, t, s, _ = _fits.umeyama_core(np, x, y, w, method == "sim3")
    return s[:, None, None] * np.einsum("cij,cnj->cni", r, x) + t[:, None, :]


def estimate_offset(
    reference: Trajectory,
    estimate: Trajectory,
    *,
    max_dt: float = 0.01,
    window: float = 1.0,
    step: float | None = None,
    criterion: str = "ape",
    align: Any = "se3",
    n_align: int | None = None,
    gravity: Any = (0.0, 0.0, 1.0),
    with_scale: bool = False,
) -> TimeOffset:
    """Estimates a constant time offset between two trajectories' clocks.

    ``criterion="ape"`` (default) minimises the translation RMSE after the `align` fit
    (the one the evaluation will use: a scaled monocular estimate needs ``"sim3"``), with
    the reference positions linearly interpolated at the shifted estimate times (and, for
    ``"origin"``, its rotation slerped): a smooth function of the offset, searched on a
    grid and refined twice around the best point (final resolution step/100). Offsets at
    which fewer than half as many poses match as at the best-matching offset are not
    considered (shifting the estimate into a gap would otherwise drop its hardest part).
    ``criterion="matches"`` maximises the number of estimate poses with a reference time
    within `max_dt` (the centre of the best plateau, at grid resolution): useful for large
    offsets between streams sampled at similar rates, blind when the reference is much
    denser than `max_dt`.

    Arguments:
        reference, estimate: `Trajectory` objects in the same time base up to the offset.
        max_dt: a shifted estimate time counts as matched when a reference time is within
            this many seconds.
        window: search offsets in [−window, window] seconds; the answer is always inside.
        step: the coarse grid step, at most `window` (default window/50).
        criterion: ``"ape"`` or ``"matches"``.
        align: the alignment fitted at each offset (``"ape"`` criterion): ``"se3"``
            (default: the search compares the estimate's shape, whatever its frame),
            ``"sim3"``, ``"origin"``, ``"4dof"``, ``"none"`` (or None, `lie.metrics.ape`'s
            default), or a `Sim3` applied to the estimate (see `lie.align.align`).
        n_align: fit the alignment to the first n matched poses at each offset.
        gravity: the gravity axis for ``"4dof"``, shape (3,).
        with_scale: the same as ``align="sim3"`` (kept for existing callers).

    Returns:
        A `TimeOffset`; pass ``result.offset`` as ``offset=`` to `associate`.

    Raises:
        ValueError: bad arguments (``step > window``, naming `step`); no offset in the
            window with at least 3 matches; the best offset at the window's edge (the
            true one may lie beyond: the message says to widen `window`).
    """
    if not isinstance(reference, Trajectory) or not isinstance(estimate, Trajectory):
        raise ValueError("`reference` and `estimate` must be Trajectory objects")
    if criterion not in ("ape", "matches"):
        raise ValueError(f"`criterion` must be 'ape' or 'matches', got {criterion!r}")
    method, n_fit, g = _search_alignment(align, with_scale, n_align, gravity)
    max_dt = _seconds(max_dt, "max_dt")
    window = _seconds(window, "window", positive=True)
    step = window / 50 if step is None else _seconds(step, "step", positive=True)
    if step > window:
        raise ValueError(
            f"`step` must be at most `window` ({window:g} s), got {step:g} s: no grid point "
            f"would lie inside the window but 0"
        )
    if len(reference) == 0 or len(estimate) == 0:
        raise ValueError("`reference` and `estimate` must not be empty")
    t0 = reference.timestamps[0]
    tr = reference.timestamps - t0
    te = estimate.timestamps - t0
    # The float64 poses (a loaded file's parsed values, whatever the poses' dtype).
    q_ref_all, p_ref = reference.host_poses
    q_est, p_est = estimate.host_poses
    if isinstance(align, Sim3):
        r_s = _host.matrices(np.asarray(align.rotation.wxyz, np.float64))
        p_est = float(align.scale) * (p_est @ r_s.T) + np.asarray(align.translation, np.float64)
    p_ref = _finite_positions(p_ref, "reference")
    p_est = _finite_positions(p_est, "estimate")
    q_ref = r_est = None
    if method == "origin":
        q_ref, r_est = q_ref_all, _host.matrices(q_est)

    def matched(offsets: np.ndarray) -> np.ndarray:
        q = te[None, :] + offsets[:, None]
        _, dist = _nearest(tr, q)
        return (dist <= max_dt) & (q >= tr[0]) & (q <= tr[-1])

    def ape(offsets: np.ndarray, floor: float) -> tuple[np.ndarray, np.ndarray]:
        values, counts = [], []
        for chunk in np.array_split(offsets, max(1, -(-offsets.size // 32))):
            ok = matched(chunk)
            q = te[None, :] + chunk[:, None]
            y = np.stack([np.interp(q, tr, p_ref[:, k]) for k in range(3)], axis=-1)
            w = ok.astype(np.float64)
            n = w.sum(-1)
            w_fit = w if n_fit is None else w * (np.cumsum(ok, axis=-1) <= n_fit)
            w_fit = np.where(w_fit.sum(-1, keepdims=True) > 0, w_fit, 1.0)
            x = np.broadcast_to(p_est, y.shape)
            first = np.argmax(ok, axis=-1)
            r0 = None
            if q_ref is not None:
                r0 = _rotation_at(tr, q_ref, np.clip(q[np.arange(q.shape[0]), first], 0, tr[-1]))
            with np.errstate(all="ignore"):  # degenerate offsets: non-finite, dropped below
                fitted = _fitted(method, x, y, w_fit, g, first, r0, r_est)
                sq = np.sum((y - fitted) ** 2, axis=-1)
                rmse = np.sqrt(np.sum(w * sq, -1) / np.maximum(n, 1))
            ok_rows = (n >= 3) & (n >= floor) & np.isfinite(rmse)
            values.append(np.where(ok_rows, rmse, np.inf))
            counts.append(n)
        return np.concatenate(values), np.concatenate(counts)

    k = int(np.floor(window / step * (1 + 1e-12)))
    grid = step * np.arange(-k, k + 1, dtype=np.float64)
    if grid[-1] < window:  # the window's ends are always searched
        grid = np.concatenate([[-window], grid, [window]])
    counts = matched(grid).sum(-1).astype(np.float64)
    if counts.max() < 3:
        raise ValueError(
            f"no offset in [−{window}, {window}] s matches 3 estimate poses within {max_dt} s"
        )

    def inside(i: int, j: int) -> None:
        if i == 0 or j == grid.size - 1:
            raise ValueError(
                f"the best offset is at the edge of the search window [−{window:g}, "
                f"{window:g}] s ({grid[i if i == 0 else j]:+g} s): the clocks may differ by "
                f"more; search a wider `window`"
            )

    if criterion == "matches":
        best = counts.max()
        i = int(np.argmax(counts == best))
        j = i
        while j + 1 < counts.size and counts[j + 1] == best:
            j += 1
        inside(i, j)
        offset = 0.5 * (grid[i] + grid[j])
        n = int(matched(np.asarray([offset])).sum())
        return TimeOffset(float(offset), criterion, float(n), n, grid, counts, method)
    floor = 0.5 * counts.max()
    values, _ = ape(grid, floor)
    if not np.isfinite(values).any():
        raise ValueError(
            f"no offset in [−{window}, {window}] s gives a defined {method} fit of the "
            f"matched positions"
        )
    i = int(np.argmin(values))
    inside(i, i)
    offset, h = float(grid[i]), step
    for _ in range(2):  # refine: ±one step of the previous level, 21 points
        fine = np.clip(offset + np.linspace(-h, h, 21), -window, window)
        v, _ = ape(fine, floor)
        offset, h = float(fine[int(np.argmin(v))]), h / 10
    value, count = ape(np.asarray([offset]), floor)
    return TimeOffset(offset, criterion, float(value[0]), int(count[0]), grid, values, method)
