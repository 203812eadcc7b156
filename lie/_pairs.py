"""The RPE's pose pairs (`lie.metrics.rpe`), as evo's ``filters.filter_pairs_by_*`` choose
them, on float64 host arrays.

Consecutive pairs (every unit): the first pair starts at pose 0; the step along the unit's
coordinate (1 per frame, ‖p_k+1 − p_k‖, the angle of R_kᵀR_k+1, t_k+1 − t_k) is summed
until the sum reaches delta; that pose ends the pair and starts the next (the sum restarts
at 0). Frames: (0, δ), (δ, 2δ), …

All pairs, ``selection="evo"``: frames (i, i + δ); metres and seconds: for each i the j > i
whose accumulated distance c_j − c_i is nearest to δ (the first on a tie), kept when within
the tolerance; angles: every j > i whose direct angle to i (the angle of R_iᵀR_j) lies in
[δ − tol, δ + tol]. ``selection="nearest"`` keeps one partner per pose for angles too: the
j whose accumulated angle is nearest to δ, as for metres.
"""

from __future__ import annotations

import numpy as np

from . import _host

#: The pair selections of `lie.metrics.rpe` (``all_pairs=True``).
PAIR_SELECTIONS = ("evo", "nearest")


def steps(unit: str, r: np.ndarray, p: np.ndarray, times: np.ndarray | None) -> np.ndarray:
    """The coordinate's step between consecutive poses (M − 1,): m, s, 1 for frames,
    radians for both angle units."""
    m = p.shape[0]
    if unit == "frames":
        return np.ones(max(m - 1, 0))
    if unit == "s":
        assert times is not None
        return np.diff(times)
    if unit == "m":
        return np.linalg.norm(p[1:] - p[:-1], axis=-1)
    # Angles in radians for both angle units (evo compares radians with deg2rad(δ)).
    rel, _ = _host.between(r[:-1], p[:-1], r[1:], p[1:])
    return _host.angles(rel)


def consecutive(step: np.ndarray, delta: float) -> np.ndarray:
    """Consecutive pairs (K, 2) from the steps (M − 1,) (see the module doc)."""
    ends = [0]
    total = 0.0
    for k, s in enumerate(step.tolist(), start=1):
        total += s
        if total >= delta:
            ends.append(k)
            total = 0.0
    e = np.asarray(ends, np.int64)
    return np.stack([e[:-1], e[1:]], axis=-1)


def nearest(c: np.ndarray, delta: float, tol: float) -> np.ndarray:
    """For each i < M − 1 the first j > i minimising |(c_j − c_i) − δ|, kept when that is
    ≤ tol (c non-decreasing, (M,)): pairs (K, 2). evo's argmin over all j, found near the
    sorted position of c_i + δ (the minimum of a monotone difference is next to it)."""
    m = c.size
    if m < 2:
        return np.zeros((0, 2), np.int64)
    i = np.arange(m - 1)
    k = np.searchsorted(c, c[i] + delta, side="left")
    best = np.full(i.size, -1)
    err = np.full(i.size, np.inf)
    # The candidates next to the sorted position, and the first pose of each one's run of
    # equal c (argmin returns the first of equal values).
    cands = [k + d for d in (-2, -1, 0, 1)]
    cands += [np.searchsorted(c, c[np.clip(x, 0, m - 1)], side="left") for x in cands[:2]]
    for cand in cands:
        cand = np.maximum(cand, i + 1)
        ok = cand < m
        cj = np.where(ok, cand, m - 1)
        e = np.where(ok, np.abs((c[cj] - c[i]) - delta), np.inf)
        better = (e < err) | ((e == err) & (cj < best))
        best, err = np.where(better, cj, best), np.where(better, e, err)
    keep = err <= tol
    return np.stack([i[keep], best[keep]], axis=-1).astype(np.int64)


def within_angle(q: np.ndarray, delta: float, tol: float) -> np.ndarray:
    """Every pair i < j whose direct rotation angle (radians, of unit quaternions q (M, 4))
    lies in [δ − tol, δ + tol]: pairs (K, 2) sorted by i then j.

    θ = 4 atan2(√(1 − |d|), √(1 + |d|)) from d = q_i · q_j (one matrix product per block of
    rows): relative rounding ~1e-14 at the tolerance's bounds, 1e-8 rad near θ = 0."""
    m = q.shape[0]
    lo, hi = delta - tol, delta + tol
    out = [np.zeros((0, 2), np.int64)]
    rows = max(1, (1 << 22) // max(m, 1))
    for start in range(0, max(m - 1, 0), rows):
        stop = min(start + rows, m - 1)
        d = np.minimum(np.abs(q[start:stop] @ q[start + 1 :].T), 1.0)
        a = 4.0 * np.arctan2(np.sqrt(1.0 - d), np.sqrt(1.0 + d))
        # Column c of row r is pose start + 1 + c; keep j > i.
        ok = (a >= lo) & (a <= hi)
        ok &= np.arange(start + 1, m)[None, :] > np.arange(start, stop)[:, None]
        ii, jj = np.nonzero(ok)
        out.append(np.stack([ii + start, jj + start + 1], axis=-1).astype(np.int64))
    return np.concatenate(out)


def select(
    unit: str,
    delta: float,
    all_pairs: bool,
    rel_tol: float,
    selection: str,
    chooser: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None],
) -> np.ndarray:
    """The pairs (K, 2) of `lie.metrics.rpe` along the chooser's (R, p, q, times)."""
    r, p, q, times = chooser
    m = p.shape[0]
    if unit == "frames":
        d = int(delta)
        if all_pairs:
            i = np.arange(max(m - d, 0))
            return np.stack([i, i + d], axis=-1).astype(np.int64)
        e = np.arange(0, m, d)
        return np.stack([e[:-1], e[1:]], axis=-1).astype(np.int64)
    step = steps(unit, r, p, times)
    tol = delta * rel_tol
    if unit == "deg":
        delta, tol = float(np.deg2rad(delta)), float(np.deg2rad(tol))
    if not all_pairs:
        return consecutive(step, delta)
    if unit in ("deg", "rad") and selection == "evo":
        return within_angle(q, delta, tol)
    c = np.concatenate([[0.0], np.cumsum(step)])
    return nearest(c, delta, tol)
