"""Trajectories: timestamped poses and what was done to them (`Trajectory`, `TrajectoryReport`).

A `Trajectory` holds timestamps in seconds (float64 numpy: epoch times need float64, so
they never go through JAX's default float32), optionally the exact integer nanoseconds
``stamps_ns`` (int64), and the poses as an `SE3` batch of shape (T,). It lives on the
host (its constructor refuses traced values); slicing, masks, `crop` and `interpolate`
return trajectories whose times, stamps, poses and report agree, and the report records
each step. The file formats that produce and store trajectories are in `lie.io`.

Poses are as the source gives them; for TUM, EuRoC and KITTI ground truth that is
T_world_body (body/camera coordinates → world).
"""

from __future__ import annotations

import dataclasses
import numbers
import os
from collections.abc import Iterator
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._decimal import INT64_MAX
from ._decimal import ns_to_seconds as _ns_to_seconds
from ._interpolation import EXTRAPOLATE, exact_offsets, interpolated
from .se3 import SE3
from .so3 import SO3

__all__ = ["Trajectory", "TrajectoryReport"]


def __dir__() -> list[str]:
    return list(__all__)


@dataclasses.dataclass(frozen=True)
class TrajectoryReport:
    """What a loader found in a file (and what was done to the trajectory since).

    Attributes:
        path: the file (``"<arrays>"`` for a trajectory built from arrays).
        rows: data rows read.
        out_of_order: rows whose timestamp was smaller than the one before (sorted).
        repeated: timestamps that occurred more than once, with their first file lines.
        dropped: rows removed by the repeated-timestamp policy.
        policy: the policy applied to repeated timestamps.
        gaps: (time, duration) of each step longer than `gap_factor` × the median step,
            in the current rows.
        median_dt: the median time step of the current rows, seconds.
        max_norm_error: how far the stored rotations were from exact: max | ‖q‖ − 1 | of
            the quaternions (TUM, EuRoC) or max |RᵀR − I| of the matrices (KITTI).
        format: ``"tum"``, ``"euroc"``, ``"kitti"`` or ``"arrays"``.
        time_source: where the times come from (exact ns stamps, float seconds, frame
            indices, a times file).
        gap_factor: the gap threshold, in median steps.
        history: what was done since loading (slicing, cropping, interpolation, alignment),
            oldest first.
    """

    path: str
    rows: int
    out_of_order: int
    repeated: tuple[tuple[float, int], ...]
    dropped: int
    policy: str
    gaps: tuple[tuple[float, float], ...]
    median_dt: float
    max_norm_error: float
    format: str = "tum"
    time_source: str = ""
    gap_factor: float = 5.0
    history: tuple[str, ...] = ()

    def __str__(self) -> str:
        what = "max |R^T R - I|" if self.format == "kitti" else "max | |q| - 1 |"
        lines = [
            f"{self.path}: {self.rows} rows, median dt {1e3 * self.median_dt:.2f} ms, "
            f"{what} = {self.max_norm_error:.1e}"
        ]
        if self.time_source:
            lines.append(f"  times: {self.time_source}")
        if self.out_of_order:
            lines.append(f"  {self.out_of_order} rows out of time order: sorted by time")
        if self.repeated:
            where = ", ".join(f"t={t:.4f} (line {ln})" for t, ln in self.repeated[:3])
            more = f" and {len(self.repeated) - 3} more" if len(self.repeated) > 3 else ""
            lines.append(
                f"  {len(self.repeated)} repeated timestamps ({where}{more}): policy "
                f"'{self.policy}', {self.dropped} rows dropped"
            )
        if self.gaps:
            longest = max(self.gaps, key=lambda g: g[1])
            lines.append(
                f"  {len(self.gaps)} gaps longer than {self.gap_factor:g} median steps; the "
                f"longest {longest[1]:.3f} s at t={longest[0]:.4f}"
            )
        lines.extend(f"  then: {h}" for h in self.history)
        return "\n".join(lines)

    def summary(self) -> str:
        """One line: the file name, repeats, gaps and what was done since loading."""
        parts = [os.path.basename(self.path) or self.path]
        if self.repeated:
            parts.append(f"{len(self.repeated)} repeated ({self.dropped} dropped)")
        if self.out_of_order:
            parts.append(f"{self.out_of_order} out of order")
        parts.append(f"{len(self.gaps)} gaps")
        parts.extend(self.history)
        return "; ".join(parts)


@dataclasses.dataclass(frozen=True, eq=False, repr=False)
class Trajectory:
    """Timestamped poses, as read from a file or built from arrays.

    ``Trajectory(timestamps, poses)`` checks its arguments and builds a report;
    ``Trajectory(None, poses, stamps_ns=ns)`` takes the times from integer nanoseconds.
    ``len(traj)``, slicing (``traj[10:20]``), boolean masks and sorted integer index arrays
    return trajectories whose timestamps, stamps, poses and report agree; `crop` keeps a
    time range and `interpolate` evaluates the poses at other times.

    Attributes:
        timestamps: seconds, float64 numpy array of shape (T,), non-decreasing (strictly
            increasing unless the loader's policy was "keep"). With ``stamps_ns`` it is the
            float64 nearest to ``stamps_ns · 1e-9``; rows whose stamps are closer than
            float64 resolves at their magnitude (about 238 ns at epoch times) then share a
            float64 second (`interpolate` uses the stamps there).
        poses: an `SE3` of batch shape (T,).
        report: what the loader found (`TrajectoryReport`).
        stamps_ns: the exact times in integer nanoseconds, int64 numpy array of shape (T,),
            or None when the source had none (float seconds beyond ns precision, frame
            indices).

    `host_poses` gives the poses as float64 numpy arrays: for a loaded file the parsed
    values themselves (exact also when ``poses`` is float32, e.g. with ``jax_enable_x64``
    off), which is what `lie.metrics` evaluates.
    """

    timestamps: np.ndarray
    poses: SE3
    report: TrajectoryReport = None  # type: ignore[assignment]
    stamps_ns: np.ndarray | None = None
    _: dataclasses.KW_ONLY
    # The library's own results (`_make`): consistent parts, frozen but not checked again.
    _trusted: dataclasses.InitVar[bool] = False

    def __post_init__(self, _trusted: bool) -> None:
        if _trusted:
            object.__setattr__(self, "timestamps", _frozen(self.timestamps, np.float64))
            if self.stamps_ns is not None:
                object.__setattr__(self, "stamps_ns", _frozen(self.stamps_ns, np.int64))
            return
        poses = self.poses
        if not isinstance(poses, SE3) or len(poses.batch_shape) != 1:
            shape = poses.batch_shape if isinstance(poses, SE3) else type(poses).__name__
            raise ValueError(f"`poses` must be an SE3 of batch shape (T,), got {shape}")
        _require_concrete(poses.translation, "poses", "Trajectory")
        n = poses.batch_shape[0]
        ns = None
        if self.stamps_ns is not None:
            ns = _as_ns_array(self.stamps_ns, n)
        if self.timestamps is None:
            if ns is None:
                raise ValueError("`timestamps` is None: give the times or `stamps_ns`")
            t = _ns_to_seconds(ns)
        else:
            _require_concrete(self.timestamps, "timestamps", "Trajectory")
            t = _seconds(self.timestamps, "timestamps")
            if t.shape != (n,):
                raise ValueError(
                    f"`timestamps` must have shape ({n},) to match `poses`, got {t.shape}"
                )
            if ns is not None:
                exact = _ns_to_seconds(ns)
                off = np.flatnonzero(np.abs(t - exact) > 2 * np.spacing(np.abs(exact)))
                if off.size:
                    i = int(off[0])
                    raise ValueError(
                        f"`timestamps` and `stamps_ns` disagree at index {i}: {t[i]!r} s vs "
                        f"{int(ns[i])} ns (give only `stamps_ns` to derive the seconds)"
                    )
                t = exact
        _check_times(t, "timestamps")
        if ns is not None and np.any(np.diff(ns) < 0):
            i = int(np.argmax(np.diff(ns) < 0)) + 1
            raise ValueError(f"`stamps_ns` must be sorted: index {i} is before index {i - 1}")
        object.__setattr__(self, "timestamps", _frozen(t, np.float64))
        object.__setattr__(self, "stamps_ns", None if ns is None else _frozen(ns, np.int64))
        if self.report is None:
            time_source = "exact ns stamps" if ns is not None else "float seconds"
            object.__setattr__(
                self, "report", _arrays_report(t, poses.translation.shape[0], time_source)
            )
        elif not isinstance(self.report, TrajectoryReport):
            raise ValueError(
                f"`report` must be a TrajectoryReport or None, got {type(self.report).__name__}"
            )

    @classmethod
    def _make(
        cls,
        t: np.ndarray,
        poses: SE3,
        report: TrajectoryReport,
        ns: np.ndarray | None,
        host: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> Trajectory:
        """Wraps consistent parts without checking them (the library's own results);
        `host` is the float64 (wxyz (T, 4), xyz (T, 3)) of the same poses, when known more
        exactly than `poses` holds them."""
        traj = cls(t, poses, report, ns, _trusted=True)
        if host is not None:
            q, p = (_frozen(a, np.float64) for a in host)
            object.__setattr__(traj, "_host", (q, p))
        return traj

    @property
    def host_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """The poses as float64 numpy arrays: (wxyz (T, 4), positions (T, 3)), read-only.

        For a trajectory from a loader (and its rows, crops and matches) these are the
        parsed values, normalised in float64, whatever the dtype of `poses`; otherwise
        `poses` converted to float64. `lie.metrics` evaluates these, so its numbers do not
        depend on ``jax_enable_x64``.
        """
        host = self.__dict__.get("_host")
        if host is not None:
            return host
        q = _frozen(np.asarray(self.poses.rotation.wxyz), np.float64)
        p = _frozen(np.asarray(self.poses.translation), np.float64)
        return q, p

    # ---- sequence protocol ---------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.timestamps.shape[0])

    def __iter__(self) -> Iterator[Any]:
        raise TypeError(
            "a Trajectory is not iterable row by row: use traj.timestamps and traj.poses "
            "(or zip(traj.timestamps, traj.poses))"
        )

    def __getitem__(self, index: Any) -> Trajectory:
        """Rows as a new `Trajectory`: a slice, a boolean mask of shape (T,), or sorted
        integer indices. A single integer raises `TypeError` (a trajectory of one row is
        ``traj[i:i + 1]``; its parts are ``traj.timestamps[i]`` and ``traj.poses[i]``)."""
        n = len(self)
        if isinstance(index, numbers.Integral):
            raise TypeError(
                f"traj[{index}]: index a Trajectory with a slice, a mask or an index array "
                f"(traj[{index}:{index}+1] is one row); traj.poses[{index}] is one pose"
            )
        if isinstance(index, slice):
            start, stop, step = index.indices(n)
            if step < 0:
                raise ValueError("a Trajectory slice cannot reverse time (negative step)")
            rows = np.arange(start, stop, step)
            note = f"rows [{index.start}:{index.stop}" + (f":{step}]" if step != 1 else "]")
            note = note.replace("None", "")
            return self._take(rows, index, f"{note}: {rows.size} of {n} rows")
        _require_concrete(index, "index", "Trajectory.__getitem__")
        idx = np.asarray(index)
        if idx.size == 0 and idx.dtype.kind == "f" and isinstance(index, list | tuple):
            idx = idx.astype(np.intp)  # numpy reads an empty list as integer indices
        if idx.dtype == np.bool_:
            if idx.shape != (n,):
                raise IndexError(f"a boolean mask must have shape ({n},), got {idx.shape}")
            rows = np.flatnonzero(idx)
            return self._take(rows, rows, f"mask: {rows.size} of {n} rows")
        if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
            raise TypeError(
                "index a Trajectory with a slice, a boolean mask (T,) or a 1-D integer array; "
                f"got {type(index).__name__} with dtype {idx.dtype} and shape {idx.shape}"
            )
        if idx.size and (idx.min() < -n or idx.max() >= n):
            bad = int(idx[np.argmax((idx < -n) | (idx >= n))])
            raise IndexError(f"index {bad} is out of bounds for a Trajectory of {n} rows")
        rows = np.where(idx < 0, idx + n, idx)
        if np.any(np.diff(rows) <= 0):
            raise ValueError(
                "integer indices of a Trajectory must be strictly increasing (rows stay in "
                "time order and are not repeated)"
            )
        return self._take(rows, rows, f"{rows.size} of {n} rows by index")

    def _take(self, rows: np.ndarray, index: Any, note: str) -> Trajectory:
        t = self.timestamps[rows]
        ns = None if self.stamps_ns is None else self.stamps_ns[rows]
        # Host-side gathers: JAX would compile a gather for every new row count.
        q, p = np.asarray(self.poses.rotation.wxyz), np.asarray(self.poses.translation)
        poses = SE3(SO3(wxyz=jnp.asarray(q[index])), jnp.asarray(p[index]))
        host = self.__dict__.get("_host")
        host = None if host is None else (host[0][index], host[1][index])
        return Trajectory._make(t, poses, _derived_report(self.report, t, note), ns, host)

    # ---- time ----------------------------------------------------------------------------
    def crop(self, t_start: float | None = None, t_end: float | None = None) -> Trajectory:
        """The rows with t_start ≤ t ≤ t_end (both inclusive; None: no bound).

        Arguments:
            t_start, t_end: seconds, in the trajectory's own time base (epoch seconds for
                TUM/EuRoC files, frame indices for KITTI without times).

        Returns:
            A `Trajectory` with those rows.

        Raises:
            ValueError: a non-finite bound, t_start > t_end, or a range that holds no row
                (the message shows the trajectory's span).
        """
        _require_concrete(t_start, "t_start", "Trajectory.crop")
        _require_concrete(t_end, "t_end", "Trajectory.crop")
        lo = -np.inf if t_start is None else _finite_float(t_start, "t_start")
        hi = np.inf if t_end is None else _finite_float(t_end, "t_end")
        if lo > hi:
            raise ValueError(f"`t_start` ({lo!r}) is after `t_end` ({hi!r})")
        t = self.timestamps
        rows = np.flatnonzero((t >= lo) & (t <= hi))
        if rows.size == 0:
            span = f"[{t[0]!r}, {t[-1]!r}]" if t.size else "empty"
            raise ValueError(
                f"crop to [{lo!r}, {hi!r}] s keeps no row: the trajectory spans {span} s "
                f"(times are in the file's time base, e.g. epoch seconds)"
            )
        s = slice(int(rows[0]), int(rows[-1]) + 1)
        bounds = f"[{_format_seconds(lo)}, {_format_seconds(hi)}]"
        return self._take(rows, s, f"crop to {bounds} s: {rows.size} of {len(self)} rows")

    def interpolate(self, t: Any, *, extrapolate: str = "nan") -> Trajectory:
        """The poses at other times, by the screw motion between neighbouring rows.

        Between rows i and i + 1 (times t_i < t_{i+1}), with τ = (t − t_i)/(t_{i+1} − t_i),
        the pose is T_i exp(τ log(T_i⁻¹ T_{i+1})): the rotation is the slerp of the two
        rotations (the shorter arc) and the position moves on the screw motion between
        them (a straight line when the rotations are equal). τ is computed in float64 from
        the float64 timestamps, so epoch times lose no resolution. Where rows closer than
        float64 seconds resolve share a float64 second (EuRoC rows < ~240 ns apart), the
        knots are the exact ``stamps_ns`` instead, as offsets from the first (and so are
        the query's stamps when `t` is a `Trajectory` with stamps). The same curve as
        `splines.Slerp` of the poses.

        Arguments:
            t: times in seconds (same time base), a sorted array of shape (M,), or another
                `Trajectory` (its times and exact stamps are used).
            extrapolate: outside the trajectory's time range: ``"nan"`` (default: NaN
                poses), ``"clamp"`` (the first or last pose) or ``"extrapolate"`` (the end
                segment's screw motion continued).

        Returns:
            A `Trajectory` of M rows.

        Raises:
            ValueError: repeated timestamps (interpolation needs strictly increasing
                times or exact stamps; the message names the index and what to do), fewer
                than two rows, times that are not finite and sorted, or an
                unknown `extrapolate`.
        """
        if isinstance(t, Trajectory):
            times, ns = t.timestamps, t.stamps_ns
        else:
            _require_concrete(t, "t", "Trajectory.interpolate")
            times, ns = _seconds(t, "t"), None
            if times.ndim != 1:
                raise ValueError(f"`t` must have shape (M,), got {times.shape}")
            _check_times(times, "t")
        knots, query = self.timestamps, times
        if np.any(np.diff(knots) <= 0):
            # Rows closer than float64 seconds resolve at their magnitude (≈ 238 ns at epoch
            # times) share a float64 second; their exact stamps still tell them apart.
            if self.stamps_ns is None or np.any(np.diff(self.stamps_ns) <= 0):
                raise ValueError(self._repeat_advice())
            knots, query = exact_offsets(self.stamps_ns, times, ns)
        if len(self) < 2:
            raise ValueError(f"interpolation needs at least 2 rows, got {len(self)}")
        if extrapolate not in EXTRAPOLATE:
            raise ValueError(f"`extrapolate` must be one of {EXTRAPOLATE}, got {extrapolate!r}")
        poses = interpolated(knots, self.poses, query, extrapolate)
        note = f"interpolated at {times.size} times (Slerp, extrapolate={extrapolate!r})"
        return Trajectory._make(times, poses, _derived_report(self.report, times, note), ns)

    def _repeat_advice(self) -> str:
        """Why `interpolate` refuses these rows, and what to do (by where they came from)."""
        t = self.timestamps
        i = int(np.argmax(np.diff(t) <= 0)) + 1
        what = (
            f"interpolation needs strictly increasing timestamps: index {i} repeats t = {t[i]!r} s"
        )
        report = self.report
        if report.format != "arrays" and report.policy == "keep":
            return (
                f"{what} (the file was loaded with duplicates='keep'): load it with "
                "duplicates='first' or 'last'"
            )
        return (
            f"{what}: keep one row per time, e.g. "
            "traj[np.concatenate([[True], np.diff(traj.timestamps) > 0])]"
        )

    @property
    def duration(self) -> float:
        """t[-1] − t[0], seconds (0 for fewer than two rows)."""
        t = self.timestamps
        return float(t[-1] - t[0]) if t.size > 1 else 0.0

    @property
    def path_length(self) -> float:
        """The distance travelled, metres: Σ ‖p_k+1 − p_k‖ over consecutive positions, in
        float64 from `host_poses` (evo's ``path_length``; 0 for fewer than two rows)."""
        p = self.host_poses[1]
        return float(np.sum(np.linalg.norm(p[:-1] - p[1:], axis=-1))) if len(p) > 1 else 0.0

    def __repr__(self) -> str:
        n = len(self)
        if n == 0:
            return f"Trajectory(0 rows; {self.report.summary()})"
        t = self.timestamps
        rate = f", {1.0 / self.report.median_dt:.4g} Hz" if self.report.median_dt > 0 else ""
        stamps = ", exact ns stamps" if self.stamps_ns is not None else ""
        return (
            f"Trajectory({n} rows, t = {t[0]:.3f} … {t[-1]:.3f} s ({self.duration:.2f} s)"
            f"{rate}{stamps}, {self.poses.dtype}; {self.report.summary()})"
        )


# ---------------------------------------------------------------------------------------
# Time helpers.


def _frozen(x: Any, dtype: Any) -> np.ndarray:
    """A read-only array of x (copied unless it is already a read-only array of dtype, so a
    caller's array is never frozen or shared)."""
    a = np.asarray(x)
    if a.dtype == dtype and not a.flags.writeable:
        return a
    a = np.array(a, dtype, copy=True)
    a.setflags(write=False)
    return a


def _seconds(x: Any, name: str) -> np.ndarray:
    """Times given as numbers → a float64 array (a copy); text or other non-numbers raise
    a `ValueError` naming `name` (numpy would read the strings "1_000" or "١٢" as 1000
    and 12, as Python's `float` does)."""
    raw = np.asarray(x)
    numeric = raw.dtype.kind in "iuf" or (
        raw.dtype.kind == "O"
        and all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in raw.flat)
    )
    if not numeric:
        hint = " (text: read it with lie.io's loaders)" if raw.dtype.kind in "USO" else ""
        raise ValueError(f"`{name}` must be numbers (seconds), got dtype {raw.dtype}{hint}")
    return np.array(raw, np.float64)


def _format_seconds(t: float) -> str:
    """The shortest positional decimal that reads back as the same float64."""
    return np.format_float_positional(t, unique=True, trim="0")


def _check_times(t: np.ndarray, name: str) -> None:
    """Finite and non-decreasing, or ValueError naming the first bad index."""
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"`{name}` must be finite: index {i} is {t[i]!r}")
    down = np.flatnonzero(np.diff(t) < 0)
    if down.size:
        i = int(down[0]) + 1
        raise ValueError(
            f"`{name}` must be sorted: index {i} ({t[i]!r}) is before index {i - 1} ({t[i - 1]!r})"
        )


def _as_ns_array(stamps_ns: Any, n: int) -> np.ndarray:
    _require_concrete(stamps_ns, "stamps_ns", "Trajectory")
    raw = np.asarray(stamps_ns)
    if not np.issubdtype(raw.dtype, np.integer):
        raise ValueError(f"`stamps_ns` must be integers (int64 nanoseconds), got {raw.dtype}")
    if raw.shape != (n,):
        raise ValueError(f"`stamps_ns` must have shape ({n},) to match `poses`, got {raw.shape}")
    if raw.dtype == np.uint64 and raw.size and raw.max() > INT64_MAX:
        raise ValueError("`stamps_ns` does not fit in int64 nanoseconds")
    return raw.astype(np.int64)


def _finite_float(x: Any, name: str) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"`{name}` must be a number of seconds, got {x!r}") from None
    if not np.isfinite(v):
        raise ValueError(f"`{name}` must be finite, got {v!r}")
    return v


def _require_concrete(x: Any, name: str, where: str) -> None:
    if isinstance(x, jax.core.Tracer):
        raise TypeError(
            f"`{name}` of `{where}` is traced (inside jit/vmap/grad): trajectories and their "
            f"files live on the host; build them outside the transformation"
        )


def _gaps(t: np.ndarray, gap_factor: float) -> tuple[float, tuple[tuple[float, float], ...]]:
    dt = np.diff(t)
    if not dt.size:
        return 0.0, ()
    median_dt = float(np.median(dt))
    idx = np.flatnonzero(dt > gap_factor * median_dt)
    return median_dt, tuple((float(t[i]), float(dt[i])) for i in idx)


def _arrays_report(t: np.ndarray, rows: int, time_source: str) -> TrajectoryReport:
    median_dt, gaps = _gaps(t, 5.0)
    same = np.flatnonzero(np.diff(t) == 0)
    return TrajectoryReport(
        path="<arrays>",
        rows=rows,
        out_of_order=0,
        repeated=tuple((float(t[i]), int(i)) for i in same),
        dropped=0,
        policy="keep",
        gaps=gaps,
        median_dt=median_dt,
        max_norm_error=0.0,
        format="arrays",
        time_source=time_source,
    )


def _derived_report(report: TrajectoryReport, t: np.ndarray, note: str) -> TrajectoryReport:
    median_dt, gaps = _gaps(t, report.gap_factor)
    return dataclasses.replace(
        report, gaps=gaps, median_dt=median_dt, history=(*report.history, note)
    )
