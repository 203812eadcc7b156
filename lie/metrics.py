"""Trajectory error metrics: absolute and relative pose error (APE, RPE) and their statistics.

The definitions are evo's (M. Grupp, *evo: Python package for the evaluation of odometry
and SLAM*), which follow Sturm et al., "A Benchmark for the Evaluation of RGB-D SLAM
Systems" (IROS 2012):

- **APE** of matched poses P_k (estimate, after alignment) and Q_k (reference):
  E_k = P_k⁻¹ Q_k.
- **RPE** over a pair (i, j) of matched poses: E_ij = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j), the
  error of the estimated motion from i to j. Pairs are `delta` apart in frames, metres of
  path, seconds, or degrees of accumulated rotation; by default consecutive pairs (each
  pair starts where the previous one ended), or every pose as a start (``all_pairs``).

Each error pose E reduces to a number by the relation: ``"translation"`` ‖t(E)‖ (metres;
for APE the distance between the positions), ``"rotation_angle"`` the angle of R(E)
(degrees), ``"full"`` ‖E − I₄‖_F (no unit; = √(8 sin²(θ/2) + ‖t‖²)). The statistics are
evo's: rmse, mean, median, std (population), min, max and sse (Σ e²).

These functions run on the host: they associate by time, choose pairs and summarise,
calling compiled kernels for the pose algebra (padded to power-of-two sizes, so trajectories
of similar length share one compilation).
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import quaternion as quat
from ._numerics import tolerance
from ._padding import call_padded
from .align import ALIGNMENTS, Sim3, align, associate_trajectories, estimate_offset
from .compilation import kernel
from .se3 import SE3
from .trajectory import Trajectory

__all__ = [
    "DELTA_UNITS",
    "RELATIONS",
    "ErrorStatistics",
    "MetricResult",
    "ape",
    "rpe",
    "statistics",
]

#: The pose relations of `ape` and `rpe`.
RELATIONS = ("translation", "rotation_angle", "full")
#: The units of the RPE pair distance `delta`.
DELTA_UNITS = ("frames", "m", "s", "deg", "rad")
_RELATION_UNITS = {"translation": "m", "rotation_angle": "deg", "full": ""}


@dataclasses.dataclass(frozen=True)
class ErrorStatistics:
    """evo's statistics of an error array e (K,).

    Attributes:
        rmse: √(mean e²).
        mean, median, min, max: of e.
        std: the population standard deviation of e (numpy's default, ddof = 0).
        sse: Σ e².
    """

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    sse: float

    def as_dict(self) -> dict[str, float]:
        """The statistics by name, in evo's order."""
        return dataclasses.asdict(self)


def statistics(errors: Any) -> ErrorStatistics:
    """The statistics of an error array (see `ErrorStatistics`).

    Arguments:
        errors: shape (K,), K ≥ 1, finite.

    Raises:
        ValueError: an empty or non-finite array.
    """
    if isinstance(errors, jax.core.Tracer):
        raise TypeError("`statistics` runs on the host: call it outside jit/vmap/grad")
    e = np.asarray(errors, np.float64)
    if e.ndim != 1 or e.size == 0:
        raise ValueError(f"`errors` must have shape (K,) with K ≥ 1, got {e.shape}")
    bad = np.flatnonzero(~np.isfinite(e))
    if bad.size:
        raise ValueError(f"`errors` must be finite: index {int(bad[0])} is {e[bad[0]]}")
    sq = e * e
    return ErrorStatistics(
        rmse=float(np.sqrt(np.mean(sq))),
        mean=float(np.mean(e)),
        median=float(np.median(e)),
        std=float(np.std(e)),
        min=float(np.min(e)),
        max=float(np.max(e)),
        sse=float(np.sum(sq)),
    )


@dataclasses.dataclass(frozen=True, eq=False)
class MetricResult:
    """The result of `ape` or `rpe`.

    Attributes:
        metric: ``"APE"`` or ``"RPE"``.
        relation: the pose relation (`RELATIONS`).
        unit: the errors' unit: ``"m"``, ``"deg"`` or ``""`` (``"full"``).
        errors: per pose (APE) or per pair (RPE), float64 numpy, shape (K,).
        stats: their `ErrorStatistics`.
        timestamps: the reference time of each error (APE: the pose's; RPE: the pair's
            second pose's), shape (K,); frame indices when the inputs were poses.
        pairs: indices (i, j) into `reference`/`estimate` of each error, shape (K, 2)
            (APE: (k, k)).
        reference: the matched reference poses, `SE3` (M,).
        estimate: the matched estimate poses after alignment, `SE3` (M,).
        alignment: the `Sim3` applied to the estimate.
        offset: the time offset added to the estimate's times before matching, seconds.
        delta, delta_unit: the RPE pair distance (None for APE).
    """

    metric: str
    relation: str
    unit: str
    errors: np.ndarray
    stats: ErrorStatistics
    timestamps: np.ndarray
    pairs: np.ndarray
    reference: SE3
    estimate: SE3
    alignment: Sim3
    offset: float
    delta: float | None = None
    delta_unit: str | None = None

    def __str__(self) -> str:
        unit = f" [{self.unit}]" if self.unit else ""
        what = f", delta {self.delta:g} {self.delta_unit}" if self.delta is not None else ""
        s = self.stats
        return (
            f"{self.metric} {self.relation}{unit}{what}, {self.errors.size} "
            f"{'pairs' if self.metric == 'RPE' else 'poses'}: rmse {s.rmse:.6g}, mean "
            f"{s.mean:.6g}, median {s.median:.6g}, std {s.std:.6g}, min {s.min:.6g}, "
            f"max {s.max:.6g}"
        )


# ---------------------------------------------------------------------------------------
# Compiled kernels (raw quaternion layer), padded to power-of-two sizes.


def _relation_values(q: jax.Array, t: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(‖t‖, angle θ in degrees, ‖E − I‖_F) of error poses E = (q, t)."""
    v = q[..., 1:]
    sin_half2 = jnp.sum(v * v, axis=-1)  # |v| = sin(θ/2) for a unit quaternion
    tn2 = jnp.sum(t * t, axis=-1)
    full = jnp.sqrt(8.0 * sin_half2 + tn2)
    return jnp.sqrt(tn2), jnp.rad2deg(quat.angle(q)), full


def _between(qa: jax.Array, ta: jax.Array, qb: jax.Array, tb: jax.Array):
    """a⁻¹ b of poses (q, t)."""
    return quat.relative(qa, qb), quat.rotate_inverse(qa, tb - ta)


@kernel
def _ape_kernel(q_est, t_est, q_ref, t_ref):
    # E = P⁻¹ Q (evo's APE).
    return _relation_values(*_between(q_est, t_est, q_ref, t_ref))


@kernel
def _rpe_kernel(qi, ti, qj, tj, pi, pti, pj, ptj):
    # E = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j) (evo's RPE).
    q_ref, t_ref = _between(qi, ti, qj, tj)
    q_est, t_est = _between(pi, pti, pj, ptj)
    return _relation_values(*_between(q_ref, t_ref, q_est, t_est))


def _padded_call(kernel: Any, arrays: list[np.ndarray]) -> list[np.ndarray]:
    """kernel(*arrays) on rows padded with identity poses (see `lie.io`'s size classes)."""
    fills = [np.array([1.0, 0.0, 0.0, 0.0]) if a.shape[1] == 4 else np.zeros(3) for a in arrays]
    return [np.asarray(o, np.float64) for o in call_padded(kernel, arrays, fills)]


def _host_poses(poses: SE3) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(poses.rotation.wxyz), np.asarray(poses.translation)


# ---------------------------------------------------------------------------------------
# Shared preparation: association, finiteness, alignment.


def _check_finite_poses(poses: SE3, name: str) -> None:
    """Non-finite poses and non-unit quaternions are refused (the inputs are concrete)."""
    q, t = _host_poses(poses)
    bad = ~(np.all(np.isfinite(q), axis=-1) & np.all(np.isfinite(t), axis=-1))
    if bad.any():
        raise ValueError(f"`{name}` has a non-finite pose at row {int(np.argmax(bad))}")
    norm = np.linalg.norm(q.astype(np.float64), axis=-1)
    off = np.abs(norm - 1.0) > tolerance(poses.dtype, "unit")
    if off.any():
        i = int(np.argmax(off))
        raise ValueError(
            f"`{name}` has a non-unit quaternion at row {i} (|q| = {norm[i]:.6g}); build "
            f"rotations with SO3.from_wxyz or .normalize()"
        )


def _prepare(reference, estimate, align_with, n_align, gravity, max_dt, offset, where):
    """(matched reference SE3, aligned matched estimate SE3, their times or None,
    reference-side times or None, Sim3, offset)."""
    for name, x in (("reference", reference), ("estimate", estimate)):
        leaf = x.timestamps if isinstance(x, Trajectory) else getattr(x, "translation", None)
        if isinstance(leaf, jax.core.Tracer) or (
            isinstance(x, SE3) and isinstance(x.rotation.wxyz, jax.core.Tracer)
        ):
            raise TypeError(
                f"`{name}` of `{where}` is traced: metrics run on the host (association, "
                f"pair selection, statistics); call them outside jit/vmap/grad"
            )
    if not isinstance(align_with, Sim3) and not (
        isinstance(align_with, str) and align_with in ALIGNMENTS
    ):
        raise ValueError(f"`align` must be one of {ALIGNMENTS} or a Sim3, got {align_with!r}")
    if isinstance(reference, Trajectory) and isinstance(estimate, Trajectory):
        for name, traj in (("reference", reference), ("estimate", estimate)):
            if len(traj) == 0:
                raise ValueError(f"`{name}` has no poses")
        if isinstance(offset, str):
            if offset != "auto":
                raise ValueError(f"`offset` must be seconds or 'auto', got {offset!r}")
            # The search fits the alignment that the errors will be measured after.
            found = estimate_offset(
                reference,
                estimate,
                max_dt=max_dt,
                align=align_with,
                n_align=n_align,
                gravity=gravity,
            )
            offset = found.offset
        ref_m, est_m = associate_trajectories(reference, estimate, max_dt, offset=offset)
        ref, est = ref_m.poses, est_m.poses
        t_ref, t_est = ref_m.timestamps, est_m.timestamps
    elif isinstance(reference, SE3) and isinstance(estimate, SE3):
        if isinstance(offset, str) or offset != 0:
            raise ValueError(
                "`offset` needs times: pass Trajectory objects (SE3 inputs are matched poses)"
            )
        if len(reference.batch_shape) != 1 or reference.batch_shape != estimate.batch_shape:
            raise ValueError(
                f"`reference` and `estimate` must be matched SE3 of equal batch shape (N,), "
                f"got {reference.batch_shape} and {estimate.batch_shape}"
            )
        ref, est, t_ref, t_est = reference, estimate, None, None
    else:
        raise ValueError(
            f"`reference` and `estimate` must both be Trajectory objects (matched by time) "
            f"or both SE3 of batch shape (N,) (already matched), got "
            f"{type(reference).__name__} and {type(estimate).__name__}"
        )
    if ref.batch_shape[0] == 0:
        raise ValueError("`reference` and `estimate` hold no matched poses (they are empty)")
    _check_finite_poses(ref, "reference")
    _check_finite_poses(est, "estimate")
    if isinstance(align_with, Sim3):
        sim = align_with
    else:
        sim = align(ref, est, align_with, n=n_align, gravity=gravity)
    return ref, sim.apply_to(est), t_ref, t_est, sim, float(offset)


def _check_relation(relation: str) -> None:
    if relation not in RELATIONS:
        raise ValueError(f"`relation` must be one of {RELATIONS}, got {relation!r}")


def _pick(values: list[np.ndarray], relation: str) -> np.ndarray:
    return values[RELATIONS.index(relation)]


def _result(
    metric: str,
    relation: str,
    errors: np.ndarray,
    timestamps: np.ndarray,
    pairs: np.ndarray,
    matched: tuple[SE3, SE3, Sim3, float],
    delta: float | None = None,
    delta_unit: str | None = None,
) -> MetricResult:
    """The `MetricResult` of `errors`: their statistics, the unit of `relation`, and the
    matched (reference, aligned estimate, alignment, offset) from `_prepare`."""
    ref, est, sim, off = matched
    return MetricResult(
        metric=metric,
        relation=relation,
        unit=_RELATION_UNITS[relation],
        errors=errors,
        stats=statistics(errors),
        timestamps=timestamps,
        pairs=pairs,
        reference=ref,
        estimate=est,
        alignment=sim,
        offset=off,
        delta=delta,
        delta_unit=delta_unit,
    )


# ---------------------------------------------------------------------------------------
# APE.


def ape(
    reference: Any,
    estimate: Any,
    *,
    relation: str = "translation",
    align: Any = "se3",
    n_align: int | None = None,
    gravity: Any = (0.0, 0.0, 1.0),
    max_dt: float = 0.02,
    offset: Any = 0.0,
) -> MetricResult:
    """The absolute pose error of `estimate` against `reference` (evo's APE).

    Arguments:
        reference, estimate: `Trajectory` objects (matched by time: `associate`, within
            `max_dt`, after adding `offset` to the estimate's times), or `SE3` of batch
            shape (N,) already matched pose by pose.
        relation: ``"translation"`` (m), ``"rotation_angle"`` (deg) or ``"full"``.
        align: ``"se3"`` (default), ``"sim3"``, ``"origin"``, ``"4dof"``, ``"none"``, or a
            `Sim3` to apply (see `lie.align.align`).
        n_align: fit the alignment to the first n matched poses only.
        gravity: the gravity axis for ``align="4dof"``.
        max_dt: association tolerance, seconds.
        offset: seconds added to the estimate's times, or ``"auto"`` (`estimate_offset`,
            searched with this call's `align`, `n_align` and `gravity`).

    Returns:
        A `MetricResult` with one error per matched pose.

    Raises:
        ValueError: unknown options, no matched poses (naming `reference`/`estimate`), a
            non-finite pose, too few or degenerate poses for the alignment, or an
            ``"auto"`` offset at the edge of the search window. TypeError: traced input
            (these functions run on the host).
    """
    _check_relation(relation)
    ref, est, t_ref, _, sim, off = _prepare(
        reference, estimate, align, n_align, gravity, max_dt, offset, "ape"
    )
    qe, te = _host_poses(est)
    qr, tr = _host_poses(ref)
    errors = _pick(_padded_call(_ape_kernel, [qe, te, qr, tr]), relation)
    m = errors.size
    stamps = np.arange(m, dtype=np.float64) if t_ref is None else t_ref
    pairs = np.stack([np.arange(m), np.arange(m)], axis=-1)
    return _result("APE", relation, errors, stamps, pairs, (ref, est, sim, off))


# ---------------------------------------------------------------------------------------
# RPE.


def _measure(unit: str, poses: SE3, times: np.ndarray | None) -> np.ndarray:
    """The non-decreasing coordinate c (M,) along which pairs are `delta` apart."""
    m = poses.batch_shape[0]
    if unit == "frames":
        return np.arange(m, dtype=np.float64)
    if unit == "s":
        if times is None:
            raise ValueError("`delta_unit='s'` needs times: pass Trajectory objects")
        return times - times[0]
    q, t = _host_poses(poses)
    if unit == "m":
        step = np.linalg.norm(np.diff(np.asarray(t, np.float64), axis=0), axis=-1)
    else:
        # The angle between consecutive poses: APE's kernel on (P_k, P_k+1).
        _, step, _ = _padded_call(_ape_kernel, [q[:-1], t[:-1], q[1:], t[1:]])
        step = step if unit == "deg" else np.deg2rad(step)
    return np.concatenate([[0.0], np.cumsum(step)])


def _pairs(c: np.ndarray, delta: float, all_pairs: bool, rel_tol: float) -> np.ndarray:
    """Index pairs (i, j), i < j, with c[j] − c[i] reaching `delta` (see `rpe`)."""
    m = c.size
    if all_pairs:
        i = np.arange(m)
        k = np.searchsorted(c, c + delta, side="left")
        # Below the target: the first pose of a run of equal c (ties go to the nearer pose).
        below = np.maximum(np.searchsorted(c, c[np.maximum(k - 1, 0)], side="left"), i + 1)
        best = np.full(m, -1)
        err = np.full(m, np.inf)
        for cand in (below, k):
            ok = (cand > i) & (cand < m)
            cj = np.where(ok, cand, 0)
            e = np.where(ok, np.abs(c[cj] - c - delta), np.inf)
            better = e < err
            best, err = np.where(better, cj, best), np.where(better, e, err)
        keep = err <= rel_tol * delta
        return np.stack([i[keep], best[keep]], axis=-1)
    out = []
    start = 0
    while True:
        j = int(np.searchsorted(c, c[start] + delta, side="left"))
        # searchsorted compares with a rounded sum: settle on the exact condition.
        j = max(j, start + 1)
        while j < m and c[j] - c[start] < delta:
            j += 1
        while j - 1 > start and c[j - 1] - c[start] >= delta:
            j -= 1
        if j >= m:
            break
        out.append((start, j))
        start = j
    return np.asarray(out, np.int64).reshape(-1, 2)


def rpe(
    reference: Any,
    estimate: Any,
    delta: float = 1,
    delta_unit: str = "frames",
    *,
    relation: str = "translation",
    all_pairs: bool = False,
    pairs_from: str = "estimate",
    rel_tol: float = 0.1,
    align: Any = "se3",
    n_align: int | None = None,
    gravity: Any = (0.0, 0.0, 1.0),
    max_dt: float = 0.02,
    offset: Any = 0.0,
) -> MetricResult:
    """The relative pose error of `estimate` against `reference` (evo's RPE).

    Pairs (i, j) of matched poses are chosen along a coordinate c of one trajectory
    (`pairs_from`, default the aligned estimate, as evo): the frame index (``"frames"``),
    the travelled path length (``"m"``), the time (``"s"``) or the accumulated rotation
    angle between consecutive poses (``"deg"``, ``"rad"``). Consecutive pairs (default):
    the first starts at pose 0, each ends at the first pose with c[j] − c[i] ≥ delta and
    the next starts there (for frames: pairs (0, δ), (δ, 2δ), …, as evo). With
    `all_pairs`, every pose i starts a pair: j = i + δ for frames, otherwise the j whose
    c[j] − c[i] is nearest to δ, kept when within ``rel_tol · δ`` of it. This is evo's
    pair selection except in its all-pairs angle mode, which pairs i with every j whose
    direct angle to it is within the tolerance.

    Arguments:
        reference, estimate: as in `ape`.
        delta: the pair distance: a positive integer for frames, positive otherwise.
        delta_unit: one of `DELTA_UNITS` (``"s"`` needs Trajectory inputs).
        relation: ``"translation"`` (m), ``"rotation_angle"`` (deg) or ``"full"``.
        all_pairs: every pose starts a pair (see above).
        pairs_from: ``"estimate"`` or ``"reference"``: whose coordinate chooses the pairs.
        rel_tol: the all-pairs tolerance, relative to delta.
        align, n_align, gravity, max_dt, offset: as in `ape` (a rigid alignment does not
            change the RPE; a Sim(3) one corrects the estimate's scale).

    Returns:
        A `MetricResult` with one error per pair.

    Raises:
        ValueError: unknown options, a bad `delta`, no pair (the message says how far the
            trajectory reaches), and the errors of `ape`.
    """
    _check_relation(relation)
    if delta_unit not in DELTA_UNITS:
        raise ValueError(f"`delta_unit` must be one of {DELTA_UNITS}, got {delta_unit!r}")
    if pairs_from not in ("estimate", "reference"):
        raise ValueError(f"`pairs_from` must be 'estimate' or 'reference', got {pairs_from!r}")
    if delta_unit == "frames":
        if isinstance(delta, bool) or not (
            isinstance(delta, numbers.Integral) or (isinstance(delta, float) and delta.is_integer())
        ):
            raise ValueError(f"`delta` in frames must be a positive integer, got {delta!r}")
    d = float(delta) if isinstance(delta, numbers.Real) else float("nan")
    if not (np.isfinite(d) and d > 0):
        raise ValueError(f"`delta` must be positive and finite, got {delta!r}")
    tol = float(rel_tol)
    if not (np.isfinite(tol) and tol >= 0):
        raise ValueError(f"`rel_tol` must be non-negative, got {rel_tol!r}")
    ref, est, t_ref, t_est, sim, off = _prepare(
        reference, estimate, align, n_align, gravity, max_dt, offset, "rpe"
    )
    chooser, times = (est, t_est) if pairs_from == "estimate" else (ref, t_ref)
    c = _measure(delta_unit, chooser, times)
    # Frame pairs are exact: (i, i + δ).
    pairs = _pairs(c, d, all_pairs, 0.0 if delta_unit == "frames" else tol)
    if pairs.shape[0] == 0:
        unit = delta_unit
        raise ValueError(
            f"delta = {d:g} {unit} gives no pose pair: the {pairs_from} reaches "
            f"{c[-1]:.6g} {unit} over {c.size} matched poses (try a smaller delta)"
        )
    i, j = pairs[:, 0], pairs[:, 1]
    qr, tr = _host_poses(ref)
    qe, te = _host_poses(est)
    values = _padded_call(_rpe_kernel, [qr[i], tr[i], qr[j], tr[j], qe[i], te[i], qe[j], te[j]])
    errors = _pick(values, relation)
    stamps = np.arange(ref.batch_shape[0], dtype=np.float64) if t_ref is None else t_ref
    matched = (ref, est, sim, off)
    return _result("RPE", relation, errors, stamps[j], pairs, matched, d, delta_unit)
