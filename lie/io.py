"""Reading and writing trajectory files: TUM RGB-D, EuRoC ground-truth csv and KITTI poses.

Every loader returns a `lie.trajectory.Trajectory` (also importable from here, with
`TrajectoryReport`): timestamps in seconds (float64 numpy: epoch times need float64, so
they never go through JAX's default float32), the exact integer nanoseconds ``stamps_ns``
(int64) when the file has them (EuRoC always; TUM when every decimal timestamp is exact
to the nanosecond, parsed without a float by `lie._decimal`), and the poses as an `SE3`
batch of shape (T,). The
loaders normalise the rotations, sort the rows by time, apply a policy for repeated
timestamps, and report what they found (`Trajectory.report`): rows, repeated timestamps,
out-of-order rows, gaps, and how far the stored rotations were from exact. Ordering and
repeats are decided on the exact stamps when there are any (two EuRoC rows 100 ns apart
are two rows). Anything that cannot be read — a malformed line, a field outside the formats'
number syntax (ASCII digits, sign, decimal point, exponent: not ``1_000``, other scripts'
digits or Unicode blanks, which Python's `float` reads; the file, line and column are
named), a non-finite value, a zero quaternion, a binary or non-UTF-8 file, a stamp that
does not fit in int64 nanoseconds — raises `TrajectoryFileError` naming the file and the
line.

The writers round-trip exactly: times are written from ``stamps_ns`` digit for digit when
present, otherwise as the shortest decimal that reads back as the same float64.

Poses are taken as written in the file. For TUM, EuRoC and KITTI ground truth that is
T_world_body (body/camera coordinates → world).
"""

from __future__ import annotations

import math
import numbers
import os
import re
from collections.abc import Iterator
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import _host, arrays
from . import quaternion as quat
from ._decimal import INT64_MAX, NON_FINITE, decimal_ns, format_ns, integer_ns, is_number
from ._decimal import ns_to_seconds as _ns_to_seconds
from ._padding import call_padded
from .compilation import kernel
from .se3 import SE3
from .so3 import SO3
from .trajectory import (
    Trajectory,
    TrajectoryReport,
    _finite_float,
    _format_seconds,
    _gaps,
    _require_concrete,
    _seconds,
)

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


def __dir__() -> list[str]:
    return list(__all__)


_TUM_COLUMNS = "timestamp tx ty tz qx qy qz qw"
_EUROC_COLUMNS = "timestamp[ns] px py pz qw qx qy qz [...]"
_KITTI_COLUMNS = "r11 r12 r13 tx r21 r22 r23 ty r31 r32 r33 tz"
# Fewer digits than this destroy rotations: rounding a quaternion component to p decimals
# moves the rotation by up to 2·10⁻ᵖ rad (4 digits: 0.011°, the TUM ground truth's own).
_MIN_PRECISION = 4
_MAX_PRECISION = 17
# A KITTI rotation block further than this from orthonormal (max |RᵀR − I|) is refused;
# closer ones (printed with few digits) are projected onto the nearest rotation.
_KITTI_ORTHOGONALITY_TOL = 1e-2
# The blanks around and between fields: ASCII only (a no-break space is part of a field).
_BLANKS = " \t\r\n\f\v"
_BLANK_RUN = re.compile(r"[ \t\r\n\f\v]+")
_SYNTAX = "the format's numbers are ASCII digits with an optional sign, decimal point and exponent"


class TrajectoryFileError(ValueError):
    """A trajectory file that cannot be read: the message names the file and the line."""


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
        text = line.strip(_BLANKS)
        if not text or text.startswith("#"):
            continue
        if not seen_data and sep == "," and not (text[0].isdigit() or text[0] in "+-."):
            continue  # a csv header without '#'
        seen_data = True
        if sep is None:
            fields = _BLANK_RUN.split(text)
        else:
            fields = [x.strip(_BLANKS) for x in text.split(sep)]
        if len(fields) < ncols or (exact and len(fields) != ncols):
            raise TrajectoryFileError(
                f"{path}:{lineno}: expected {ncols} columns ({describe}), "
                f"got {len(fields)}: {text[:80]!r}"
            )
        values = [_number(x, path, lineno, col, text) for col, x in enumerate(fields[:ncols], 1)]
        rows.append(values)
        lines.append(lineno)
        stamps.append(fields[0])
    if not rows:
        raise TrajectoryFileError(f"{path}: no data lines ({describe} expected)")
    return np.asarray(rows, np.float64), np.asarray(lines), stamps


def _number(x: str, path: str, lineno: int, column: int, text: str) -> float:
    """The float64 of a field in the formats' number syntax (`lie._decimal.NUMBER`), or
    `TrajectoryFileError` naming the line and column (``1_000``, other scripts' digits and
    Unicode blanks, which `float` reads, are refused; so are ``nan`` and ``inf``)."""
    if is_number(x):
        v = float(x)
        if math.isfinite(v):
            return v
    if is_number(x) or NON_FINITE.fullmatch(x):  # 1e999 overflows to inf
        raise TrajectoryFileError(
            f"{path}:{lineno}: non-finite value {x!r} in column {column}: {text[:80]!r}"
        )
    raise TrajectoryFileError(
        f"{path}:{lineno}: could not read {x[:40]!r} as a number (column {column}): {_SYNTAX}"
    )


def _decimal_stamps(stamps: list[str]) -> np.ndarray | None:
    """Exact ns of every decimal timestamp, or None if one is not exact to the ns."""
    out = []
    for s in stamps:
        v = decimal_ns(s)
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
    options: tuple[str, float, Any],
    time_source: str,
) -> Trajectory:
    """Sorts, applies the repeat policy, builds the rotations and the report.

    `options` are the loader's (duplicates, gap_factor, dtype), the dtype already checked.
    """
    duplicates, gap_factor, dtype = options
    gap_factor = _finite_float(gap_factor, "gap_factor")
    if gap_factor <= 0:
        raise ValueError(f"`gap_factor` must be positive, got {gap_factor!r}")
    rows, out_of_order, repeated, dropped = _select_rows(t, ns, lines, duplicates)
    t, xyz, rotations, lines = t[rows], xyz[rows], rotations[rows], lines[rows]
    ns = None if ns is None else ns[rows]
    if fmt == "kitti":
        rotation, max_error = _kitti_rotations(rotations, path, lines, dtype)
        # The float64 copy for evaluation: the nearest rotation of each block, in numpy.
        wxyz = _host.quaternions(_host.nearest_rotations(rotations))
    else:
        wxyz, max_error = _unit_quaternions(rotations, path, lines)
        q = _bucketed(_normalize, _cast(wxyz, dtype, path, lines, "quaternion"), _IDENTITY_Q)
        rotation = SO3(wxyz=q)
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
    host = (wxyz, np.asarray(xyz, np.float64))
    return Trajectory._make(t, SE3(rotation, translation), report, ns, host)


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
            number in the format's syntax (naming its column), a non-finite value, a zero
            quaternion, a value that overflows `dtype`, or a binary / non-UTF-8 file; the
            message names the file and line.
        ValueError: a bad `duplicates`, `gap_factor` or `dtype`.
    """
    options = (duplicates, gap_factor, _check_dtype(dtype))
    path = os.fspath(path)
    values, lines, stamps = _parse_rows(path, None, 8, _TUM_COLUMNS, exact=True)
    ns = _decimal_stamps(stamps)
    source = (
        "exact ns stamps (decimal seconds)"
        if ns is not None
        else "float seconds (the decimals go beyond ns or beyond int64: no exact stamps)"
    )
    wxyz = values[:, [7, 4, 5, 6]]
    return _finish(path, "tum", values[:, 0], ns, values[:, 1:4], wxyz, lines, options, source)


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
    options = (duplicates, gap_factor, _check_dtype(dtype))
    path = os.fspath(path)
    values, lines, stamps = _parse_rows(path, ",", 8, _EUROC_COLUMNS, exact=False)
    ns = np.empty(len(stamps), np.int64)
    for i, s in enumerate(stamps):
        v = integer_ns(s)
        if v is None:
            raise TrajectoryFileError(
                f"{path}:{lines[i]}: EuRoC timestamps are integer nanoseconds, got {s[:40]!r}"
            )
        if not -INT64_MAX <= v <= INT64_MAX:
            raise TrajectoryFileError(
                f"{path}:{lines[i]}: timestamp {s[:40]!r} does not fit in int64 nanoseconds "
                f"(|t| < 9.2e18 ns, about year 2262)"
            )
        ns[i] = v
    t, xyz, wxyz = _ns_to_seconds(ns), values[:, 1:4], values[:, 4:8]
    source = "exact ns stamps (integer nanoseconds)"
    return _finish(path, "euroc", t, ns, xyz, wxyz, lines, options, source)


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
    return SO3(wxyz=q), float(np.max(err))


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
    options = (duplicates, gap_factor, _check_dtype(dtype))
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
        t = _seconds(timestamps, "timestamps")
        if t.shape != (n,):
            raise ValueError(f"`timestamps` must have shape ({n},) (one per pose), got {t.shape}")
        bad = np.flatnonzero(~np.isfinite(t))
        if bad.size:
            raise ValueError(f"`timestamps` must be finite: index {int(bad[0])} is {t[bad[0]]}")
        source = "times given as an array"
    m = values.reshape(n, 3, 4)
    return _finish(path, "kitti", t, ns, m[:, :, 3], m[:, :, :3], lines, options, source)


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
    t = _seconds(timestamps, "timestamps")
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
    times = [format_ns(v) for v in ns.tolist()] if ns is not None else map(_format_seconds, t)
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
                f.writelines(format_ns(v) + "\n" for v in traj.stamps_ns.tolist())
            else:
                f.writelines(_format_seconds(v) + "\n" for v in traj.timestamps)
