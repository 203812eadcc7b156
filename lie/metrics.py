"""Trajectory error metrics: absolute and relative pose error (APE, RPE) and their statistics.

The definitions are evo's (M. Grupp, *evo: Python package for the evaluation of odometry
and SLAM*), which follow Sturm et al., "A Benchmark for the Evaluation of RGB-D SLAM
Systems" (IROS 2012):

- **APE** of matched poses P_k (estimate, after the alignment asked for with ``align=``;
  by default none, as evo) and Q_k (reference): E_k = P_k⁻¹ Q_k.
- **RPE** over a pair (i, j) of matched poses: E_ij = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j), the
  error of the estimated motion from i to j. Pairs are `delta` apart in frames, metres of
  path, seconds, or degrees of accumulated rotation; by default consecutive pairs (each
  pair starts where the previous one ended), or every pose as a start (``all_pairs``).

Each error pose E reduces to a number by the relation (`RELATIONS`; evo's names are
accepted beside the shorter ones): ``"translation"`` = ``"translation_part"`` ‖t(E)‖ (m;
for APE the distance between the positions), ``"rotation_angle"`` =
``"rotation_angle_deg"`` the angle θ of R(E) (deg), ``"rotation_angle_rad"`` θ (rad),
``"rotation_part"`` ‖R(E) − I₃‖_F (no unit), ``"full"`` = ``"full_transformation"``
‖E − I₄‖_F (no unit), ``"point_distance"`` (m; RPE: |‖q_i − q_j‖ − ‖p_i − p_j‖|, APE: the
translation) and ``"point_distance_error_ratio"`` (RPE only: that difference in percent of
the reference's ‖q_i − q_j‖). The statistics are evo's: rmse, mean, median, std
(population, ddof = 0), min, max and sse (Σ e²).

These functions run on the host in float64 numpy (association, alignment, pair selection,
relations, statistics), on `Trajectory.host_poses` — for loaded files the parsed values —
so their numbers are the same with ``jax_enable_x64`` on or off, and nothing is compiled.
"""

from __future__ import annotations

import dataclasses
import numbers
import warnings
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import _fits, _host, _pairs, _relations
from ._numerics import tolerance
from ._pairs import PAIR_SELECTIONS
from ._relations import RELATIONS
from .align import ALIGNMENTS, Sim3, associate_trajectories, estimate_offset
from .se3 import SE3
from .so3 import SO3
from .trajectory import Trajectory

__all__ = [
    "DEFAULT_MAX_DT",
    "DELTA_UNITS",
    "PAIR_SELECTIONS",
    "RELATIONS",
    "RELATION_UNITS",
    "ErrorStatistics",
    "MetricResult",
    "ape",
    "path_length",
    "rpe",
    "statistics",
]

#: The units of the RPE pair distance `delta`.
DELTA_UNITS = ("frames", "m", "s", "deg", "rad")
#: The unit of each relation's errors ("" = no unit; "%" for the RPE ratio).
RELATION_UNITS = dict(_relations.UNITS)
#: The association tolerance of `ape`, `rpe` (and `lie.align`'s association and offset
#: search), seconds: evo's ``t_max_diff``.
DEFAULT_MAX_DT = 0.01


def __dir__() -> list[str]:
    return list(__all__)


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
    """The statistics of an error array (see `ErrorStatistics`), in float64.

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


def path_length(poses: Any) -> float:
    """The distance travelled, metres: Σ ‖p_k+1 − p_k‖ over consecutive positions (evo's
    ``path_length``), in float64 on the host.

    Arguments:
        poses: a `Trajectory` (its `Trajectory.host_poses`: a loaded file's parsed
            values), an `SE3` of batch shape (N,), or positions of shape (N, 3).

    Returns:
        The length as a float (0 for fewer than two poses).

    Raises:
        ValueError: another shape, or non-finite positions. TypeError: traced input.
    """
    if isinstance(poses, Trajectory):
        p = poses.host_poses[1]
    else:
        leaf = poses.translation if isinstance(poses, SE3) else poses
        if isinstance(leaf, jax.core.Tracer):
            raise TypeError("`path_length` runs on the host: call it outside jit/vmap/grad")
        p = np.asarray(leaf, np.float64)
        if p.ndim != 2 or p.shape[-1] != 3:
            raise ValueError(
                f"`poses` must be a Trajectory, an SE3 of batch shape (N,) or positions "
                f"(N, 3), got shape {p.shape}"
            )
    bad = np.flatnonzero(~np.all(np.isfinite(p), axis=-1))
    if bad.size:
        raise ValueError(f"`poses` has a non-finite position at row {int(bad[0])}")
    return float(np.sum(np.linalg.norm(p[:-1] - p[1:], axis=-1))) if len(p) > 1 else 0.0


@dataclasses.dataclass(frozen=True, eq=False)
class MetricResult:
    """The result of `ape` or `rpe`.

    Attributes:
        metric: ``"APE"`` or ``"RPE"``.
        relation: the pose relation as given (one of `RELATIONS`).
        unit: the errors' unit (`RELATION_UNITS`): ``"m"``, ``"deg"``, ``"rad"``, ``"%"``
            or ``""`` (no unit).
        errors: per pose (APE) or per pair (RPE), float64 numpy, shape (K,).
        stats: their `ErrorStatistics`.
        timestamps: the reference time of each error (APE: the pose's; RPE: the pair's
            second pose's), shape (K,); frame indices when the inputs were poses.
        pairs: indices (i, j) into `reference`/`estimate` of each error, shape (K, 2)
            (APE: (k, k)).
        reference: the matched reference poses, `SE3` (M,) (in the default float dtype;
            the errors were computed in float64).
        estimate: the matched estimate poses after alignment, `SE3` (M,).
        alignment: the `Sim3` applied to the estimate (the identity without alignment).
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
# Shared preparation: association, finiteness, alignment (all float64 on the host).


@dataclasses.dataclass(frozen=True)
class _Matched:
    """Matched poses: SE3 objects for the result, float64 host arrays for the numbers."""

    ref: SE3
    est: SE3  # aligned
    t_ref: np.ndarray | None
    t_est: np.ndarray | None
    r_ref: np.ndarray
    p_ref: np.ndarray
    r_est: np.ndarray  # aligned
    p_est: np.ndarray  # aligned
    q_est: np.ndarray  # aligned
    sim: Sim3
    offset: float


def _host_arrays(x: Any, name: str) -> tuple[np.ndarray, np.ndarray, Any]:
    """(wxyz, xyz) float64 of matched poses and the dtype whose resolution they carry
    (float64 for a loaded file's parsed values); refuses non-finite or non-unit ones."""
    if isinstance(x, Trajectory):
        q, p = x.host_poses
        exact = "_host" in x.__dict__
        dtype = np.float64 if exact else np.dtype(x.poses.dtype)
    else:
        q = np.asarray(x.rotation.wxyz, np.float64)
        p = np.asarray(x.translation, np.float64)
        dtype = np.dtype(x.dtype)
    bad = ~(np.all(np.isfinite(q), axis=-1) & np.all(np.isfinite(p), axis=-1))
    if bad.any():
        raise ValueError(f"`{name}` has a non-finite pose at row {int(np.argmax(bad))}")
    norm = np.linalg.norm(q, axis=-1)
    off = np.abs(norm - 1.0) > tolerance(dtype, "unit")
    if off.any():
        i = int(np.argmax(off))
        raise ValueError(
            f"`{name}` has a non-unit quaternion at row {i} (|q| = {norm[i]:.6g}); build "
            f"rotations with SO3.from_wxyz or .normalize()"
        )
    return q / norm[:, None], p, dtype


def _fit(method: str, host: tuple, n: Any, gravity: Any, dtype: Any):
    """The alignment (R (3, 3), t (3,), s) of the estimate onto the reference, float64:
    the formulas of `lie._fits` (those of `lie.align.align`), run in numpy."""
    r_ref, p_ref, r_est, p_est = host
    count = _fits.aligned_count(n, p_ref.shape[0], "n_align")
    if method == "none":
        return np.eye(3), np.zeros(3), 1.0
    if method == "origin":
        r = r_ref[0] @ r_est[0].T
        return r, p_ref[0] - r @ p_est[0], 1.0
    x, y, w = p_est[:count], p_ref[:count], np.ones(count)
    what, names = f"align({method!r})", ("estimate", "reference")
    if method == "4dof":
        if count < 2:
            raise ValueError(f"a 4-DoF alignment needs at least 2 pose pairs, got {count}")
        g = np.asarray(gravity, np.float64)
        norm = float(np.linalg.norm(g)) if g.shape == (3,) else float("nan")
        if not (np.isfinite(norm) and norm > 0):
            raise ValueError(f"`gravity` must be a finite non-zero vector (3,), got {gravity!r}")
        g = g / norm
        _fits.check_points(x, y, w, g, names, what, dtype, "positions")
        sin_part, cos_part, mx, my = _fits.yaw_core(np, x, y, w, g)
        r = _host.axis_rotation(g, sin_part, cos_part)
        return r, my - r @ mx, 1.0
    if count < 3:
        raise ValueError(f"a {method} alignment needs at least 3 pose pairs, got {count}")
    d = _fits.check_points(x, y, w, None, names, what, dtype, "positions")
    if d[1] <= tolerance(dtype, "unit") * d[0]:
        warnings.warn(
            f"{what}: the positions are (nearly) collinear, so the rotation about their line "
            f"is not determined by the fit (singular values {d.tolist()})",
            RuntimeWarning,
            stacklevel=4,
        )
    r, t, s, _ = _fits.umeyama_core(np, x, y, w, method == "sim3")
    return r, t, float(s)


def _check_traced(x: Any, name: str, where: str) -> None:
    leaf = x.timestamps if isinstance(x, Trajectory) else getattr(x, "translation", None)
    if isinstance(leaf, jax.core.Tracer) or (
        isinstance(x, SE3) and isinstance(x.rotation.wxyz, jax.core.Tracer)
    ):
        raise TypeError(
            f"`{name}` of `{where}` is traced: metrics run on the host (association, "
            f"pair selection, statistics); call them outside jit/vmap/grad"
        )


def _prepare(reference, estimate, align_with, n_align, gravity, max_dt, offset, where):
    """The matched, aligned poses (`_Matched`)."""
    _check_traced(reference, "reference", where)
    _check_traced(estimate, "estimate", where)
    if align_with is None:  # the default, as evo: no alignment
        align_with = "none"
    if not isinstance(align_with, Sim3) and not (
        isinstance(align_with, str) and align_with in ALIGNMENTS
    ):
        raise ValueError(f"`align` must be None, one of {ALIGNMENTS} or a Sim3, got {align_with!r}")
    if isinstance(reference, Trajectory) and isinstance(estimate, Trajectory):
        for name, traj in (("reference", reference), ("estimate", estimate)):
            if len(traj) == 0:
                raise ValueError(f"`{name}` has no poses")
        if isinstance(offset, str):
            if offset != "auto":
                raise ValueError(f"`offset` must be seconds or 'auto', got {offset!r}")
            # The search fits the alignment that the errors will be measured after; without
            # one it fits SE(3): an unfitted search would compare the frames, not the clocks.
            search = "se3" if align_with == "none" else align_with
            found = estimate_offset(
                reference, estimate, max_dt=max_dt, align=search, n_align=n_align,
                gravity=gravity,
            )  # fmt: skip
            offset = found.offset
        ref_m, est_m = associate_trajectories(reference, estimate, max_dt, offset=offset)
        ref, est = ref_m.poses, est_m.poses
        src_ref: Any = ref_m
        src_est: Any = est_m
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
        src_ref, src_est = reference, estimate
    else:
        raise ValueError(
            f"`reference` and `estimate` must both be Trajectory objects (matched by time) "
            f"or both SE3 of batch shape (N,) (already matched), got "
            f"{type(reference).__name__} and {type(estimate).__name__}"
        )
    if ref.batch_shape[0] == 0:
        raise ValueError("`reference` and `estimate` hold no matched poses (they are empty)")
    q_ref, p_ref, d_ref = _host_arrays(src_ref, "reference")
    q_est, p_est, d_est = _host_arrays(src_est, "estimate")
    r_ref, r_est = _host.matrices(q_ref), _host.matrices(q_est)
    if isinstance(align_with, Sim3):
        sim = align_with
        r_s = _host.matrices(np.asarray(sim.rotation.wxyz, np.float64))
        t_s = np.asarray(sim.translation, np.float64)
        s = float(sim.scale)
    else:
        dtype = np.promote_types(d_ref, d_est)
        host = (r_ref, p_ref, r_est, p_est)
        r_s, t_s, s = _fit(align_with, host, n_align, gravity, dtype)
        sim = Sim3(SO3(wxyz=jnp.asarray(_host.quaternions(r_s))), jnp.asarray(t_s), s)
    r_al, p_al = _host.transformed(r_s, t_s, s, r_est, p_est)
    q_al = _host.quaternions(r_al)
    est_al = SE3(SO3(wxyz=jnp.asarray(q_al, est.dtype)), jnp.asarray(p_al, est.dtype))
    return _Matched(ref, est_al, t_ref, t_est, r_ref, p_ref, r_al, p_al, q_al, sim, float(offset))


def _check_relation(relation: Any, metric: str) -> None:
    if not isinstance(relation, str) or relation not in RELATIONS:
        raise ValueError(f"`relation` must be one of {RELATIONS}, got {relation!r}")
    if metric == "APE" and relation in _relations.RPE_ONLY:
        raise ValueError(
            f"`relation` {relation!r} is defined for RPE only (a ratio of pair distances)"
        )


def _result(metric, relation, errors, timestamps, pairs, m: _Matched, delta=None, unit=None):
    """The `MetricResult` of `errors`, their statistics and the relation's unit."""
    return MetricResult(
        metric=metric,
        relation=relation,
        unit=RELATION_UNITS[relation],
        errors=errors,
        stats=statistics(errors),
        timestamps=timestamps,
        pairs=pairs,
        reference=m.ref,
        estimate=m.est,
        alignment=m.sim,
        offset=m.offset,
        delta=delta,
        delta_unit=unit,
    )


# ---------------------------------------------------------------------------------------
# APE.


def ape(
    reference: Any,
    estimate: Any,
    *,
    relation: str = "translation",
    align: Any = None,
    n_align: int | None = None,
    gravity: Any = (0.0, 0.0, 1.0),
    max_dt: float = DEFAULT_MAX_DT,
    offset: Any = 0.0,
) -> MetricResult:
    """The absolute pose error of `estimate` against `reference` (evo's APE), in float64.

    Arguments:
        reference, estimate: `Trajectory` objects (matched by time: `associate`, within
            `max_dt`, after adding `offset` to the estimate's times), or `SE3` of batch
            shape (N,) already matched pose by pose.
        relation: one of `RELATIONS` except ``"point_distance_error_ratio"``: default
            ``"translation"`` (m); ``"rotation_angle"`` (deg), ``"full"``, evo's names…
        align: None (default) or ``"none"``: no alignment, as evo's ``APE`` and
            ``evo_ape`` without ``--align``; ``"se3"``: Umeyama on the matched poses (evo's
            ``--align``); ``"sim3"`` (evo's ``--align --correct_scale``), ``"origin"``
            (``--align_origin``), ``"4dof"``, or a `Sim3` to apply (see `lie.align.align`).
        n_align: fit the alignment to the first n matched poses only (evo's
            ``n_to_align``); None: all.
        gravity: the gravity axis for ``align="4dof"``.
        max_dt: association tolerance, seconds (default 0.01, evo's ``t_max_diff``).
        offset: seconds added to the estimate's times, or ``"auto"`` (`estimate_offset`,
            searched with this call's `align`, `n_align` and `gravity`; without alignment
            with an SE(3) fit, which finds the clocks' offset whatever the frames).

    Returns:
        A `MetricResult` with one error per matched pose.

    Raises:
        ValueError: unknown options, no matched poses (naming `reference`/`estimate`), a
            non-finite pose, too few or degenerate poses for the alignment, or an
            ``"auto"`` offset at the edge of the search window. TypeError: traced input
            (these functions run on the host).
    """
    _check_relation(relation, "APE")
    m = _prepare(reference, estimate, align, n_align, gravity, max_dt, offset, "ape")
    if _relations.canonical(relation) in ("translation", "point_distance"):
        errors = np.linalg.norm(m.p_est - m.p_ref, axis=-1)  # as evo: ‖p − q‖
    else:
        errors = _relations.of_error_poses(
            relation, *_host.between(m.r_est, m.p_est, m.r_ref, m.p_ref)
        )
    k = errors.size
    stamps = np.arange(k, dtype=np.float64) if m.t_ref is None else m.t_ref
    pairs = np.stack([np.arange(k), np.arange(k)], axis=-1)
    return _result("APE", relation, errors, stamps, pairs, m)


# ---------------------------------------------------------------------------------------
# RPE.


def rpe(
    reference: Any,
    estimate: Any,
    delta: float = 1,
    delta_unit: str = "frames",
    *,
    relation: str = "translation",
    all_pairs: bool = False,
    pair_selection: str = "evo",
    pairs_from: str = "estimate",
    rel_tol: float = 0.1,
    align: Any = None,
    n_align: int | None = None,
    gravity: Any = (0.0, 0.0, 1.0),
    max_dt: float = DEFAULT_MAX_DT,
    offset: Any = 0.0,
) -> MetricResult:
    """The relative pose error of `estimate` against `reference` (evo's RPE), in float64.

    Pairs (i, j) of matched poses are chosen as evo's ``filters`` choose them, along one
    trajectory (`pairs_from`, default the aligned estimate, as evo): by frame index
    (``"frames"``), travelled path (``"m"``), time (``"s"``, the library's own) or rotation
    angle (``"deg"``, ``"rad"``). Consecutive pairs (default): the first starts at pose 0;
    the steps between consecutive poses (‖Δp‖, the angle of R_kᵀR_k+1, Δt) are summed until
    the sum reaches delta, where the pair ends and the next starts (frames: (0, δ),
    (δ, 2δ), …). With `all_pairs`: frames (i, i + δ); m and s: for each i the j whose
    accumulated distance from i is nearest to δ, kept within ``rel_tol · δ``; deg and rad
    (``pair_selection="evo"``, default): every j > i whose direct angle to i lies within
    δ ± rel_tol · δ (so many pairs per pose); ``pair_selection="nearest"``: one partner per
    pose, the j whose accumulated angle is nearest to δ, as for m.

    Arguments:
        reference, estimate: as in `ape`.
        delta: the pair distance: a positive integer for frames, positive otherwise (at
            most 180° / π for angles with all pairs).
        delta_unit: one of `DELTA_UNITS` (``"s"`` needs Trajectory inputs).
        relation: one of `RELATIONS` (default ``"translation"``, m).
        all_pairs: every pose starts a pair (see above).
        pair_selection: one of `PAIR_SELECTIONS` (all-pairs angle modes; see above).
        pairs_from: ``"estimate"`` or ``"reference"``: whose poses choose the pairs.
        rel_tol: the all-pairs tolerance, relative to delta (evo's ``rel_delta_tol``).
        align, n_align, gravity, max_dt, offset: as in `ape` (default: no alignment, as
            evo's ``RPE``; a rigid alignment does not change the RPE, a Sim(3) one corrects
            the estimate's scale).

    Returns:
        A `MetricResult` with one error per pair (``"point_distance_error_ratio"`` leaves
        out pairs whose reference distance is zero, as evo).

    Raises:
        ValueError: unknown options, a bad `delta`, no pair (the message says how far the
            trajectory reaches), and the errors of `ape`.
    """
    _check_relation(relation, "RPE")
    if delta_unit not in DELTA_UNITS:
        raise ValueError(f"`delta_unit` must be one of {DELTA_UNITS}, got {delta_unit!r}")
    if pairs_from not in ("estimate", "reference"):
        raise ValueError(f"`pairs_from` must be 'estimate' or 'reference', got {pairs_from!r}")
    if pair_selection not in PAIR_SELECTIONS:
        raise ValueError(
            f"`pair_selection` must be one of {PAIR_SELECTIONS}, got {pair_selection!r}"
        )
    if delta_unit == "frames":
        if isinstance(delta, bool) or not (
            isinstance(delta, numbers.Integral) or (isinstance(delta, float) and delta.is_integer())
        ):
            raise ValueError(f"`delta` in frames must be a positive integer, got {delta!r}")
    d = float(delta) if isinstance(delta, numbers.Real) else float("nan")
    if not (np.isfinite(d) and d > 0):
        raise ValueError(f"`delta` must be positive and finite, got {delta!r}")
    limit = {"deg": 180.0, "rad": np.pi}.get(delta_unit)
    if all_pairs and pair_selection == "evo" and limit is not None and d > limit:
        raise ValueError(
            f"`delta` must be at most {limit:g} {delta_unit} for all pairs by angle (the "
            f"direct angle between two rotations), got {d:g}"
        )
    tol = float(rel_tol)
    if not (np.isfinite(tol) and tol >= 0):
        raise ValueError(f"`rel_tol` must be non-negative, got {rel_tol!r}")
    m = _prepare(reference, estimate, align, n_align, gravity, max_dt, offset, "rpe")
    if delta_unit == "s" and m.t_ref is None:
        raise ValueError("`delta_unit='s'` needs times: pass Trajectory objects")
    if pairs_from == "estimate":
        chooser = (m.r_est, m.p_est, m.q_est, m.t_est)
    else:
        chooser = (m.r_ref, m.p_ref, _host.quaternions(m.r_ref), m.t_ref)
    pairs = _pairs.select(delta_unit, d, all_pairs, tol, pair_selection, chooser)
    if pairs.shape[0] == 0:
        step = _pairs.steps(delta_unit, *chooser[:2], chooser[3])
        reach = float(np.sum(step))
        reach = float(np.rad2deg(reach)) if delta_unit == "deg" else reach
        raise ValueError(
            f"delta = {d:g} {delta_unit} gives no pose pair: the {pairs_from} reaches "
            f"{reach:.6g} {delta_unit} over {m.p_ref.shape[0]} matched poses (try a smaller "
            f"delta{' or a larger rel_tol' if all_pairs else ''})"
        )
    i, j = pairs[:, 0], pairs[:, 1]
    rel = _relations.canonical(relation)
    if rel in ("point_distance", "point_distance_error_ratio"):
        ratio = rel == "point_distance_error_ratio"
        errors, keep = _relations.point_distances(m.p_ref, m.p_est, i, j, ratio)
        if keep.size == 0:
            raise ValueError("every pair's reference distance is zero: no distance ratio")
        pairs, j = pairs[keep], j[keep]
    else:
        q_rel = _host.between(m.r_ref[i], m.p_ref[i], m.r_ref[j], m.p_ref[j])
        p_rel = _host.between(m.r_est[i], m.p_est[i], m.r_est[j], m.p_est[j])
        errors = _relations.of_error_poses(relation, *_host.between(*q_rel, *p_rel))
    stamps = np.arange(m.p_ref.shape[0], dtype=np.float64) if m.t_ref is None else m.t_ref
    return _result("RPE", relation, errors, stamps[j], pairs, m, d, delta_unit)
