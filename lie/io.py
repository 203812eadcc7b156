"""Reading and writing trajectory files: TUM RGB-D, EuRoC ground-truth csv and KITTI poses.

Every loader returns a `Trajectory`: timestamps in seconds (float64 numpy: epoch times need
float64, so they never go through JAX's default float32), the exact integer nanoseconds
``stamps_ns`` (int64) when the file has them (EuRoC always; TUM when every decimal
timestamp is exact to the nanosecond), and the poses as an `SE3` batch of shape (T,). The
loaders normalise the rotations, sort the rows by time, apply a policy for repeated
timestamps, and report what they found (`Trajectory.report`): rows, repeated timestamps,
out-of-order rows, gaps, and how far the stored rotations were from exact. Ordering and
repeats are decided on the exact stamps when there are any (two EuRoC rows 100 ns apart
are two rows). Anything that cannot be read — a malformed line, a non-finite value, a zero
quaternion, a binary or non-UTF-8 file, a stamp that does not fit in int64 nanoseconds —
raises `TrajectoryFileError` naming the file and the line.

The writers round-trip exactly: times are written from ``stamps_ns`` digit for digit when
present, otherwise as the shortest decimal that reads back as the same float64.

Poses are taken as written in the file. For TUM, EuRoC and KITTI ground truth that is
T_world_body (body/camera coordinates → world).
"""

from __future__ import annotations

import dataclasses
import decimal
import numbers
import os
import re
from collections.abc import Iterator
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import arrays
from . import quaternion as quat
from ._padding import call_padded
from .compilation import kernel
from .se3 import SE3
from .so3 import SO3

__all__ = [
    "Trajectory",
    "TrajectoryFileError",
    "TrajectoryReport",
    "load_euroc",
    "load_kitti",
    "load_tum",
    "save_kitti",
    "save_tum",
]

_TUM_COLUMNS = "timestamp tx ty tz qx qy qz qw"
_EUROC_COLUMNS = "timestamp[ns] px py pz qw qx qy qz [...]"
_KITTI_COLUMNS = "r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz"
_NS = 1_000_000_000
_INT64_MAX = np.iinfo(np.int64).max
# Fewer digits than this destroy rotations: rounding a quaternion component to p decimals
# moves the rotation by up to 2·10⁻ᵖ rad (4 digits: 0.011°, the TUM ground truth's own).
_MIN_PRECISION = 4
_MAX_PRECISION = 17
# A KITTI rotation block further than this from orthonormal (max |RᵀR − I|) is refused;
# closer ones (printed with few digits) are projected onto the nearest rotation.
_KITTI_ORTHOGONALITY_TOL = 1e-2


class TrajectoryFileError(ValueError):
    """A trajectory file that cannot be read: the message names the file and the line."""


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
            float64 nearest to ``stamps_ns · 1e-9``.
        poses: an `SE3` of batch shape (T,).
        report: what the loader found (`TrajectoryReport`).
        stamps_ns: the exact times in integer nanoseconds, int64 numpy array of shape (T,),
            or None when the source had none (float seconds beyond ns precision, frame
            indices).
    """

    timestamps: np.ndarray
    poses: SE3
    report: TrajectoryReport = None  # type: ignore[assignment]
    stamps_ns: np.ndarray | None = None

    def __post_init__(self) -> None:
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
            t = np.array(self.timestamps, np.float64)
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
        cls, t: np.ndarray, poses: SE3, report: TrajectoryReport, ns: np.ndarray | None
    ) -> Trajectory:
        """Wraps consistent parts without checking them (the library's own results)."""
        obj = object.__new__(cls)
        t = _frozen(t, np.float64)
        ns = None if ns is None else _frozen(ns, np.int64)
        for name, value in (("timestamps", t), ("poses", poses), ("report", report)):
            object.__setattr__(obj, name, value)
        object.__setattr__(obj, "stamps_ns", ns)
        return obj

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
        poses = SE3(SO3(jnp.asarray(q[index])), jnp.asarray(p[index]))
        return Trajectory._make(t, poses, _derived_report(self.report, t, note), ns)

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
        """The poses at other times, by `splines.Slerp` (screw motion between the rows).

        Arguments:
            t: times in seconds (same time base), a sorted array of shape (M,), or another
                `Trajectory` (its times and exact stamps are used).
            extrapolate: outside the trajectory's time range: ``"nan"`` (default: NaN
                poses), ``"clamp"`` or ``"extrapolate"``, as `splines.Slerp`.

        Returns:
            A `Trajectory` of M rows.

        Raises:
            ValueError: repeated timestamps (interpolation needs strictly increasing
                times), or times that are not finite and sorted.
        """
        import splines  # lazily: data flows from lie to splines, never back at import

        if isinstance(t, Trajectory):
            times, ns = t.timestamps, t.stamps_ns
        else:
            _require_concrete(t, "t", "Trajectory.interpolate")
            times, ns = np.asarray(t, np.float64), None
            if times.ndim != 1:
                raise ValueError(f"`t` must have shape (M,), got {times.shape}")
            _check_times(times, "t")
        if np.any(np.diff(self.timestamps) <= 0):
            raise ValueError(
                "interpolation needs strictly increasing timestamps; this trajectory has "
                "repeated ones (load it with duplicates='first' or 'last')"
            )
        slerp = splines.Slerp(  # type: ignore[attr-defined,unused-ignore]
            self.timestamps, self.poses, extrapolate=extrapolate
        )
        poses = slerp.evaluate(times)
        note = f"interpolated at {times.size} times (Slerp, extrapolate={extrapolate!r})"
        return Trajectory._make(times, poses, _derived_report(self.report, times, note), ns)

    @property
    def duration(self) -> float:
        """t[-1] − t[0], seconds (0 for fewer than two rows)."""
        t = self.timestamps
        return float(t[-1] - t[0]) if t.size > 1 else 0.0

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


def _ns_to_seconds(stamps_ns: Any) -> np.ndarray:
    """Integer nanoseconds → the nearest float64 seconds (correctly rounded, not ns·1e-9).

    Arguments:
        stamps_ns: integers, shape (T,).

    Returns:
        float64 seconds, shape (T,).
    """
    ns = np.asarray(stamps_ns, np.int64)
    if ns.size == 0 or np.max(np.abs(ns)) <= 2**53:
        return ns.astype(np.float64) / 1e9  # exact operands: one correctly rounded division
    # Python's int / int rounds correctly at any size.
    return np.array([int(v) / _NS for v in ns.tolist()], np.float64)


_PLAIN_DECIMAL = re.compile(r"([+-]?)([0-9]{0,12})(?:\.([0-9]{0,9}))?")


def _decimal_ns(text: str) -> int | None:
    """The exact integer ns of a decimal seconds string, or None if not exact to the ns."""
    plain = _PLAIN_DECIMAL.fullmatch(text)
    if plain is not None:  # the common case, "1305031102.175304", without Decimal
        sign, whole, frac = plain.groups()
        value = int(whole or "0") * _NS + int((frac or "").ljust(9, "0"))
        value = -value if sign == "-" else value
        return value if -_INT64_MAX <= value <= _INT64_MAX else None
    exact = _decimal_integer(text, 9, 20)
    return exact if exact is not None and -_INT64_MAX <= exact <= _INT64_MAX else None


def _integer_ns(text: str) -> int | None:
    """An exact integer (any decimal notation with an integral value), or None."""
    return _decimal_integer(text, 0, 40)


def _decimal_integer(text: str, shift_digits: int, max_digits: int) -> int | None:
    """The decimal `text` times 10^shift_digits as an exact int, or None when it is not a
    finite decimal or not integral after the shift; a value with more than `max_digits`
    digits gives 10^max_digits (too large, reported by the caller)."""
    try:
        d = decimal.Decimal(text)
    except decimal.InvalidOperation:
        return None
    if not d.is_finite():
        return None
    sign, digits, exponent = d.as_tuple()
    assert isinstance(exponent, int)
    mantissa = int("".join(map(str, digits))) if digits else 0
    shift = exponent + shift_digits
    if mantissa == 0:
        return 0
    if shift >= 0:
        if len(digits) + shift > max_digits:  # avoids huge powers of ten
            return 10**max_digits
        value = mantissa * 10**shift
    elif -shift > len(digits):  # a non-zero fraction after the shift
        return None
    else:
        q, r = divmod(mantissa, 10**-shift)
        if r:
            return None
        value = q
    return -value if sign else value


def _format_ns(ns: int) -> str:
    """Exact decimal seconds of an integer ns, without trailing zeros ("12.5", "-0.000001")."""
    sign = "-" if ns < 0 else ""
    whole, frac = divmod(abs(int(ns)), _NS)
    digits = f"{frac:09d}".rstrip("0") or "0"
    return f"{sign}{whole}.{digits}"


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
    if raw.dtype == np.uint64 and raw.size and raw.max() > _INT64_MAX:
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


# ---------------------------------------------------------------------------------------
# Reading.


def _check_dtype(dtype: Any) -> Any:
    dtype = arrays.default_float(dtype)
    if not jnp.issubdtype(dtype, jnp.floating):
        raise ValueError(
            f"`dtype` must be a floating dtype (float32 or float64), got {dtype}: integer "
            f"poses would truncate positions and cannot hold rotations"
        )
    return dtype


def _lines(path: str) -> Iterator[tuple[int, str]]:
    """(line number, text) of each line, decoded as UTF-8 line by line."""
    with open(path, "rb") as f:
        for lineno, raw in enumerate(f, start=1):
            if b"\x00" in raw:
                raise TrajectoryFileError(
                    f"{path}:{lineno}: NUL byte: this is a binary file, not a text trajectory"
                )
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as e:
                raise TrajectoryFileError(
                    f"{path}:{lineno}: not UTF-8 text (byte 0x{raw[e.start]:02x} at column "
                    f"{e.start + 1}): a binary file, or text in another encoding such as "
                    f"Latin-1 (convert it to UTF-8)"
                ) from None
            if lineno == 1:
                text = text.removeprefix("\ufeff")  # a UTF-8 byte-order mark
            yield lineno, text


def _parse_rows(path: str, sep: str | None, ncols: int, describe: str, exact: bool):
    """Reads numeric rows; returns (values (n, ncols) float64, file line numbers, col 0 text)."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"trajectory file not found: {path}")
    if os.path.isdir(path):
        raise TrajectoryFileError(f"{path}: is a directory, not a trajectory file")
    rows, lines, stamps = [], [], []
    seen_data = False
    for lineno, line in _lines(path):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        if not seen_data and sep == "," and not (text[0].isdigit() or text[0] in "+-."):
            continue  # a csv header without '#'
        seen_data = True
        fields = [x.strip() for x in text.split(sep)]
        if len(fields) < ncols or (exact and len(fields) != ncols):
            raise TrajectoryFileError(
                f"{path}:{lineno}: expected {ncols} columns ({describe}), "
                f"got {len(fields)}: {text[:80]!r}"
            )
        try:
            values = [float(x) for x in fields[:ncols]]
        except ValueError:
            bad = next(x for x in fields[:ncols] if not _is_float(x))
            raise TrajectoryFileError(
                f"{path}:{lineno}: could not read {bad[:40]!r} as a number"
            ) from None
        if not np.all(np.isfinite(values)):
            raise TrajectoryFileError(f"{path}:{lineno}: non-finite value in {text[:80]!r}")
        rows.append(values)
        lines.append(lineno)
        stamps.append(fields[0])
    if not rows:
        raise TrajectoryFileError(f"{path}: no data lines ({describe} expected)")
    return np.asarray(rows, np.float64), np.asarray(lines), stamps


def _is_float(x: str) -> bool:
    try:
        float(x)
    except ValueError:
        return False
    return True


def _decimal_stamps(stamps: list[str]) -> np.ndarray | None:
    """Exact ns of every decimal timestamp, or None if one is not exact to the ns."""
    out = []
    for s in stamps:
        v = _decimal_ns(s)
        if v is None:
            return None
        out.append(v)
    return np.asarray(out, np.int64)


def _select_rows(t: np.ndarray, ns: np.ndarray | None, lines: np.ndarray, duplicates: str):
    """Sorts by time (exact stamps when there are any) and applies the repeat policy.

    Returns (rows to keep, in time order; out_of_order; repeated; dropped).
    """
    if duplicates not in ("first", "last", "keep"):
        raise ValueError(f"`duplicates` must be 'first', 'last' or 'keep', got {duplicates!r}")
    key = ns if ns is not None else t
    out_of_order = int(np.sum(np.diff(key) < 0))
    order = np.argsort(key, kind="stable")
    k = key[order]
    same = np.concatenate([[False], np.diff(k) == 0])  # row equals the previous time
    starts = np.flatnonzero(same & ~np.concatenate([[False], same[:-1]])) - 1
    repeated = tuple((float(t[order[i]]), int(lines[order[i]])) for i in starts)
    if duplicates == "first":
        keep = ~same
    elif duplicates == "last":
        keep = ~np.concatenate([same[1:], [False]])
    else:
        keep = np.ones_like(same)
    return order[keep], out_of_order, repeated, int(np.sum(~keep))


def _cast(values: np.ndarray, dtype: Any, path: str, lines: np.ndarray, what: str) -> np.ndarray:
    """float64 values → dtype, refusing values that overflow it (naming the line)."""
    with np.errstate(over="ignore"):
        out = np.asarray(values, dtype=np.dtype(dtype))
    bad = ~np.all(np.isfinite(out.reshape(out.shape[0], -1)), axis=-1)
    if bad.any():
        i = int(np.argmax(bad))
        raise TrajectoryFileError(
            f"{path}:{lines[i]}: a {what} value does not fit in {np.dtype(dtype)} "
            f"({values[i].tolist()}); load with dtype=np.float64"
        )
    return out


# Compiled once per power-of-two size class (at least 256 rows), not once per file length.
_normalize = kernel(quat.normalize)
_nearest_rotation_wxyz = kernel(lambda m: SO3.from_matrix(m, project=True).wxyz)
_IDENTITY_Q = np.array([1.0, 0.0, 0.0, 0.0])


def _bucketed(fn: Any, x: np.ndarray, pad: np.ndarray) -> jax.Array:
    """fn(x) for a compiled row-wise fn of one array (see `lie._padding.call_padded`)."""
    return call_padded(fn, [x], [pad])[0]


def _unit_quaternions(wxyz: np.ndarray, path: str, lines: np.ndarray):
    """Robust float64 normalisation (scaled by the largest component first)."""
    m = np.max(np.abs(wxyz), axis=-1, keepdims=True)
    if np.any(m == 0):
        i = int(np.argmax(m[:, 0] == 0))
        raise TrajectoryFileError(f"{path}:{lines[i]}: zero quaternion")
    s = wxyz / m
    n = np.linalg.norm(s, axis=-1, keepdims=True)
    norms = (m * n)[:, 0]
    return s / n, float(np.max(np.abs(norms - 1.0)))


def _finish(
    path: str,
    fmt: str,
    t: np.ndarray,
    ns: np.ndarray | None,
    xyz: np.ndarray,
    rotations: np.ndarray,
    lines: np.ndarray,
    duplicates: str,
    gap_factor: float,
    dtype: Any,
    time_source: str,
) -> Trajectory:
    """Sorts, applies the repeat policy, builds the rotations and the report."""
    gap_factor = _finite_float(gap_factor, "gap_factor")
    if gap_factor <= 0:
        raise ValueError(f"`gap_factor` must be positive, got {gap_factor!r}")
    rows, out_of_order, repeated, dropped = _select_rows(t, ns, lines, duplicates)
    t, xyz, rotations, lines = t[rows], xyz[rows], rotations[rows], lines[rows]
    ns = None if ns is None else ns[rows]
    if fmt == "kitti":
        rotation, max_error = _kitti_rotations(rotations, path, lines, dtype)
    else:
        wxyz, max_error = _unit_quaternions(rotations, path, lines)
        q = _bucketed(_normalize, _cast(wxyz, dtype, path, lines, "quaternion"), _IDENTITY_Q)
        rotation = SO3(q)
    translation = jnp.asarray(_cast(xyz, dtype, path, lines, "position"))
    median_dt, gaps = _gaps(t, gap_factor)
    report = TrajectoryReport(
        path=str(path),
        rows=int(lines.size + dropped),
        out_of_order=out_of_order,
        repeated=repeated,
        dropped=dropped,
        policy=duplicates,
        gaps=gaps,
        median_dt=median_dt,
        max_norm_error=max_error,
        format=fmt,
        time_source=time_source,
        gap_factor=gap_factor,
    )
    return Trajectory._make(t, SE3(rotation, translation), report, ns)


def load_tum(
    path: str | os.PathLike,
    *,
    duplicates: str = "first",
    gap_factor: float = 5.0,
    dtype: Any = None,
) -> Trajectory:
    """Loads a TUM RGB-D trajectory: lines ``timestamp tx ty tz qx qy qz qw``.

    The quaternion is scalar last in the file; it is normalised (robustly: 1e200 and 1e-200
    quaternions give the right rotation, and the report shows their norm error) and made
    canonical. Lines starting with ``#`` and blank lines are skipped. Rows are sorted by
    time. When every timestamp is a decimal exact to the nanosecond (as TUM files are), the
    trajectory also keeps the exact ``stamps_ns`` and decides order and repeats on them;
    the float64 seconds are the nearest to the decimal text either way.

    Arguments:
        path: the file (UTF-8 or ASCII text).
        duplicates: what to do with rows that repeat a timestamp: "first" (default) keeps
            the first of them, "last" the last, "keep" keeps all (times are then only
            non-decreasing).
        gap_factor: steps longer than this many median steps are reported as gaps.
        dtype: floating dtype of the poses (default: the default float dtype); integer
            dtypes are refused.

    Returns:
        A `Trajectory` (timestamps (T,) float64 seconds, stamps_ns (T,) int64 or None,
        poses SE3 (T,), report).

    Raises:
        FileNotFoundError: the file does not exist.
        TrajectoryFileError: an empty file, a line without 8 columns, a field that is not a
            number, a non-finite value, a zero quaternion, a value that overflows `dtype`,
            or a binary / non-UTF-8 file; the message names the file and line.
        ValueError: a bad `duplicates`, `gap_factor` or `dtype`.
    """
    dtype = _check_dtype(dtype)
    path = os.fspath(path)
    values, lines, stamps = _parse_rows(path, None, 8, _TUM_COLUMNS, exact=True)
    ns = _decimal_stamps(stamps)
    source = (
        "exact ns stamps (decimal seconds)"
        if ns is not None
        else "float seconds (the decimals go beyond ns or beyond int64: no exact stamps)"
    )
    wxyz = values[:, [7, 4, 5, 6]]
    return _finish(
        path,
        "tum",
        values[:, 0],
        ns,
        values[:, 1:4],
        wxyz,
        lines,
        duplicates,
        gap_factor,
        dtype,
        source,
    )


def load_euroc(
    path: str | os.PathLike,
    *,
    duplicates: str = "first",
    gap_factor: float = 5.0,
    dtype: Any = None,
) -> Trajectory:
    """Loads EuRoC MAV ground truth csv: ``timestamp[ns], px, py, pz, qw, qx, qy, qz, ...``.

    Timestamps are integer nanoseconds: kept exactly in ``stamps_ns`` (int64), which decide
    order and repeats (rows 100 ns apart are distinct), and converted to the nearest float64
    seconds. The quaternion is scalar first. Columns after the eighth (velocity, biases)
    are ignored. A header line (with or without ``#``) is skipped.

    Arguments:
        path: the csv file (e.g. ``state_groundtruth_estimate0/data.csv``).
        duplicates, gap_factor, dtype: as in `load_tum`.

    Returns:
        A `Trajectory` with ``stamps_ns``.

    Raises:
        FileNotFoundError, ValueError: as in `load_tum`.
        TrajectoryFileError: as in `load_tum`, and a timestamp that is not an integer or
            does not fit in int64 nanoseconds (the message names the line).
    """
    dtype = _check_dtype(dtype)
    path = os.fspath(path)
    values, lines, stamps = _parse_rows(path, ",", 8, _EUROC_COLUMNS, exact=False)
    ns = np.empty(len(stamps), np.int64)
    for i, s in enumerate(stamps):
        v = _integer_ns(s)
        if v is None:
            raise TrajectoryFileError(
                f"{path}:{lines[i]}: EuRoC timestamps are integer nanoseconds, got {s[:40]!r}"
            )
        if not -_INT64_MAX <= v <= _INT64_MAX:
            raise TrajectoryFileError(
                f"{path}:{lines[i]}: timestamp {s[:40]!r} does not fit in int64 nanoseconds "
                f"(|t| < 9.2e18 ns, about year 2262)"
            )
        ns[i] = v
    return _finish(
        path,
        "euroc",
        _ns_to_seconds(ns),
        ns,
        values[:, 1:4],
        values[:, 4:8],
        lines,
        duplicates,
        gap_factor,
        dtype,
        "exact ns stamps (integer nanoseconds)",
    )


def _kitti_rotations(m: np.ndarray, path: str, lines: np.ndarray, dtype: Any):
    """Refuses blocks far from rotations (naming the line); projects the rest."""
    det = np.linalg.det(m)
    err = np.max(np.abs(np.swapaxes(m, -1, -2) @ m - np.eye(3)), axis=(-2, -1))
    bad = ~(det > 0) | ~(err <= _KITTI_ORTHOGONALITY_TOL)
    if bad.any():
        i = int(np.argmax(bad))
        raise TrajectoryFileError(
            f"{path}:{lines[i]}: the 3×3 block is not a rotation (det {det[i]:.3g}, "
            f"max |RᵀR − I| = {err[i]:.2g} > {_KITTI_ORTHOGONALITY_TOL:g})"
        )
    # The stored matrices are only orthonormal to the printed digits: use the nearest
    # rotation (the polar factor) of each.
    q = _bucketed(_nearest_rotation_wxyz, np.asarray(m, np.dtype(dtype)), np.eye(3))
    return SO3(q), float(np.max(err))


def load_kitti(
    path: str | os.PathLike,
    timestamps: Any = None,
    *,
    duplicates: str = "first",
    gap_factor: float = 5.0,
    dtype: Any = None,
) -> Trajectory:
    """Loads a KITTI pose file: 12 numbers per line, the 3×4 matrix [R | t] row by row.

    KITTI files have no times. Without `timestamps` the rows get their frame indices
    0, 1, 2, … as times (the report says so); give the times as an array or as a file
    with one time in seconds per line (KITTI odometry's ``times.txt``). The rotation blocks
    are printed with few digits, so each is replaced by its nearest rotation matrix; a
    block with a non-positive determinant or further than 1e-2 (max |RᵀR − I|) from
    orthonormal is refused.

    Arguments:
        path: the pose file.
        timestamps: None (frame indices), seconds of shape (T,), or a path to a times file.
        duplicates, gap_factor, dtype: as in `load_tum` (repeats can only come from given
            times).

    Returns:
        A `Trajectory` (``stamps_ns`` from a times file whose decimals are exact to the ns,
        otherwise None).

    Raises:
        FileNotFoundError, ValueError: as in `load_tum`; also `timestamps` of the wrong
            length or non-finite.
        TrajectoryFileError: as in `load_tum` (12 columns), a block that is not a rotation,
            or a malformed times file.
    """
    dtype = _check_dtype(dtype)
    path = os.fspath(path)
    values, lines, _ = _parse_rows(path, None, 12, _KITTI_COLUMNS, exact=True)
    n = values.shape[0]
    ns = None
    if timestamps is None:
        t = np.arange(n, dtype=np.float64)
        source = "frame indices 0, 1, 2, … (KITTI files have no times)"
    elif isinstance(timestamps, (str, os.PathLike)):
        tpath = os.fspath(timestamps)
        tvals, _, tstamps = _parse_rows(tpath, None, 1, "one time in seconds", True)
        if tvals.shape[0] != n:
            raise TrajectoryFileError(
                f"{tpath}: {tvals.shape[0]} times for the {n} poses of {path}"
            )
        t = tvals[:, 0]
        ns = _decimal_stamps(tstamps)
        source = f"times file {tpath}" + (" (exact ns)" if ns is not None else "")
    else:
        _require_concrete(timestamps, "timestamps", "load_kitti")
        t = np.array(timestamps, np.float64)
        if t.shape != (n,):
            raise ValueError(f"`timestamps` must have shape ({n},) (one per pose), got {t.shape}")
        bad = np.flatnonzero(~np.isfinite(t))
        if bad.size:
            raise ValueError(f"`timestamps` must be finite: index {int(bad[0])} is {t[bad[0]]}")
        source = "times given as an array"
    m = values.reshape(n, 3, 4)
    return _finish(
        path,
        "kitti",
        t,
        ns,
        m[:, :, 3],
        m[:, :, :3],
        lines,
        duplicates,
        gap_factor,
        dtype,
        source,
    )


# ---------------------------------------------------------------------------------------
# Writing.


def _check_precision(precision: Any) -> int:
    if isinstance(precision, bool) or not isinstance(precision, numbers.Integral):
        raise ValueError(f"`precision` must be an integer, got {precision!r}")
    p = int(precision)
    if not _MIN_PRECISION <= p <= _MAX_PRECISION:
        raise ValueError(
            f"`precision` must be between {_MIN_PRECISION} and {_MAX_PRECISION}, got {p}: "
            f"rounding quaternions to p decimals moves rotations by up to 2e-p rad "
            f"(p = 0 writes the identity for most poses)"
        )
    return p


def _rows_to_write(
    what: str, timestamps: Any, poses: Any
) -> tuple[np.ndarray, np.ndarray | None, SE3]:
    """(float64 seconds, exact ns or None, poses) from a Trajectory or (times, poses)."""
    if isinstance(timestamps, Trajectory):
        if poses is not None:
            raise ValueError(f"{what}: give a Trajectory, or timestamps and poses, not both")
        return timestamps.timestamps, timestamps.stamps_ns, timestamps.poses
    _require_concrete(timestamps, "timestamps", what)
    t = np.asarray(timestamps, np.float64)
    if not isinstance(poses, SE3) or poses.batch_shape != t.shape or t.ndim != 1:
        shape = poses.batch_shape if isinstance(poses, SE3) else type(poses).__name__
        raise ValueError(
            f"`timestamps` must have shape (T,) and `poses` be an SE3 of batch shape (T,); "
            f"got {t.shape} and {shape}"
        )
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise ValueError(f"`timestamps` must be finite: index {int(bad[0])} is {t[bad[0]]}")
    return t, None, poses


def _pose_arrays(poses: SE3, what: str) -> tuple[np.ndarray, np.ndarray]:
    _require_concrete(poses.translation, "poses", what)
    xyz = np.asarray(poses.translation, np.float64)
    wxyz = np.asarray(poses.rotation.wxyz, np.float64)
    bad = ~(np.all(np.isfinite(xyz), axis=-1) & np.all(np.isfinite(wxyz), axis=-1))
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"`poses` must be finite: pose {i} is not ({what} would not read back)")
    return xyz, wxyz


def save_tum(
    path: str | os.PathLike, timestamps: Any, poses: SE3 | None = None, *, precision: int = 9
) -> None:
    """Writes a TUM trajectory file: ``timestamp tx ty tz qx qy qz qw`` per line.

    Times round-trip exactly: from the trajectory's ``stamps_ns`` digit for digit when it
    has them, otherwise as the shortest decimal that reads back as the same float64 (so no
    two distinct times can merge). Poses are written with `precision` decimals.

    Arguments:
        path: the output file.
        timestamps: a `Trajectory` (then `poses` is omitted), or seconds of shape (T,).
        poses: an `SE3` of batch shape (T,).
        precision: decimals of the pose values, 4 to 17 (fewer would move rotations by
            more than 2e-4 rad; at 0 every rotation would become the identity).

    Raises:
        ValueError: mismatched shapes, non-finite times or poses, or a bad `precision`.
    """
    p = _check_precision(precision)
    t, ns, poses = _rows_to_write("save_tum", timestamps, poses)
    xyz, wxyz = _pose_arrays(poses, "save_tum")
    xyzw = wxyz[:, [1, 2, 3, 0]]
    times = [_format_ns(v) for v in ns.tolist()] if ns is not None else map(_format_seconds, t)
    with open(path, "w", encoding="utf-8") as f:
        f.write(f"# {_TUM_COLUMNS}\n")
        for i, stamp in enumerate(times):
            vals = " ".join(f"{v:.{p}f}" for v in (*xyz[i], *xyzw[i]))
            f.write(f"{stamp} {vals}\n")


def save_kitti(
    path: str | os.PathLike,
    poses: Any,
    *,
    precision: int = 9,
    times_path: str | os.PathLike | None = None,
) -> None:
    """Writes a KITTI pose file: the 3×4 matrix [R | t] row by row, 12 numbers per line.

    Arguments:
        path: the output file.
        poses: an `SE3` of batch shape (T,), or a `Trajectory`.
        precision: digits after the point in scientific notation, 4 to 17.
        times_path: also write the times, one per line (exact, as in `save_tum`); needs a
            `Trajectory`.

    Raises:
        ValueError: not an SE3 (T,) or Trajectory, non-finite poses, a bad `precision`, or
            `times_path` without times.
    """
    p = _check_precision(precision)
    traj = poses if isinstance(poses, Trajectory) else None
    se3 = traj.poses if traj is not None else poses
    if not isinstance(se3, SE3) or len(se3.batch_shape) != 1:
        shape = se3.batch_shape if isinstance(se3, SE3) else type(se3).__name__
        raise ValueError(f"`poses` must be an SE3 of batch shape (T,) or a Trajectory, got {shape}")
    if times_path is not None and traj is None:
        raise ValueError("`times_path` needs a Trajectory (an SE3 has no times)")
    xyz, _ = _pose_arrays(se3, "save_kitti")
    r = np.asarray(se3.rotation.as_matrix(), np.float64)
    m = np.concatenate([r, xyz[:, :, None]], axis=-1).reshape(-1, 12)
    with open(path, "w", encoding="utf-8") as f:
        for row in m:
            f.write(" ".join(f"{v:.{p}e}" for v in row) + "\n")
    if traj is not None and times_path is not None:
        with open(times_path, "w", encoding="utf-8") as f:
            if traj.stamps_ns is not None:
                f.writelines(_format_ns(v) + "\n" for v in traj.stamps_ns.tolist())
            else:
                f.writelines(_format_seconds(v) + "\n" for v in traj.timestamps)
