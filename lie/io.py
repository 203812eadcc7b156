"""Reading and writing trajectory files: TUM RGB-D format and EuRoC ground-truth csv.

Both loaders return a `Trajectory`: timestamps in seconds (float64 numpy: epoch times need
float64, so they never go through JAX's default float32) and the poses as an `SE3` batch of
shape (T,). They normalise the quaternions, sort the rows by time, apply a policy for
repeated timestamps, and report what they found (`Trajectory.report`): rows, repeated
timestamps, out-of-order rows, gaps, and how far the stored quaternions were from unit
length. A malformed line raises `TrajectoryFileError` naming the file and the line number.

Poses are taken as written in the file. For TUM and EuRoC ground truth that is
T_world_body (body/camera coordinates → world).
"""

from __future__ import annotations

import dataclasses
import os

import jax.numpy as jnp
import numpy as np

from .se3 import SE3
from .so3 import SO3

__all__ = [
    "Trajectory",
    "TrajectoryFileError",
    "TrajectoryReport",
    "load_euroc",
    "load_tum",
    "save_tum",
]

_TUM_COLUMNS = "timestamp tx ty tz qx qy qz qw"
_EUROC_COLUMNS = "timestamp[ns] px py pz qw qx qy qz [...]"


class TrajectoryFileError(ValueError):
    """A trajectory file that cannot be read: the message names the file and the line."""


@dataclasses.dataclass(frozen=True)
class TrajectoryReport:
    """What a loader found in a file.

    Attributes:
        path: the file.
        rows: data rows read.
        out_of_order: rows whose timestamp was smaller than the one before (sorted).
        repeated: timestamps that occurred more than once, with their first file lines.
        dropped: rows removed by the repeated-timestamp policy.
        policy: the policy applied to repeated timestamps.
        gaps: (time, duration) of each gap longer than `gap_factor` × the median step.
        median_dt: the median time step, seconds.
        max_norm_error: max | ‖q‖ − 1 | of the stored quaternions (before normalising).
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

    def __str__(self) -> str:
        lines = [
            f"{self.path}: {self.rows} rows, median dt {1e3 * self.median_dt:.2f} ms, "
            f"max | |q| - 1 | = {self.max_norm_error:.1e}"
        ]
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
                f"  {len(self.gaps)} gaps longer than the gap threshold; the longest "
                f"{longest[1]:.3f} s at t={longest[0]:.4f}"
            )
        return "\n".join(lines)


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """Timestamps and poses read from a file.

    Attributes:
        timestamps: seconds, float64 numpy array of shape (T,), strictly increasing unless
            the policy was "keep".
        poses: an `SE3` of batch shape (T,).
        report: what the loader found (`TrajectoryReport`).
    """

    timestamps: np.ndarray
    poses: SE3
    report: TrajectoryReport

    def __len__(self) -> int:
        return int(self.timestamps.shape[0])


def _parse_rows(path: str, sep: str | None, ncols: int, describe: str, exact: bool):
    """Reads numeric rows; returns (values (n, ncols) float64, file line numbers, raw col 0)."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"trajectory file not found: {path}")
    rows, lines, stamps = [], [], []
    with open(path, encoding="utf-8") as f:
        for lineno, line in enumerate(f, start=1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            if lineno == 1 and sep == "," and not text[0].isdigit():
                continue  # a csv header without '#'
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
                    f"{path}:{lineno}: could not read {bad!r} as a number"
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


def _build(path, t, xyz, wxyz, lines, duplicates, gap_factor, dtype) -> Trajectory:
    if duplicates not in ("first", "last", "keep"):
        raise ValueError(f"`duplicates` must be 'first', 'last' or 'keep', got {duplicates!r}")
    norms = np.linalg.norm(wxyz, axis=-1)
    if np.any(norms == 0):
        i = int(np.argmax(norms == 0))
        raise TrajectoryFileError(f"{path}:{lines[i]}: zero quaternion")
    out_of_order = int(np.sum(np.diff(t) < 0))
    order = np.argsort(t, kind="stable")
    t, xyz, wxyz, lines = t[order], xyz[order], wxyz[order], lines[order]
    same = np.concatenate([[False], np.diff(t) == 0])  # row equals the previous time
    starts = np.flatnonzero(same & ~np.concatenate([[False], same[:-1]])) - 1
    repeated = tuple((float(t[i]), int(lines[i])) for i in starts)
    if duplicates == "first":
        keep = ~same
    elif duplicates == "last":
        keep = ~np.concatenate([same[1:], [False]])
    else:
        keep = np.ones_like(same)
    dropped = int(np.sum(~keep))
    t, xyz, wxyz = t[keep], xyz[keep], wxyz[keep]
    dt = np.diff(t)
    median_dt = float(np.median(dt)) if dt.size else 0.0
    gap_idx = np.flatnonzero(dt > gap_factor * median_dt) if dt.size else np.zeros(0, int)
    gaps = tuple((float(t[i]), float(dt[i])) for i in gap_idx)
    report = TrajectoryReport(
        path=str(path),
        rows=int(order.size),
        out_of_order=out_of_order,
        repeated=repeated,
        dropped=dropped,
        policy=duplicates,
        gaps=gaps,
        median_dt=median_dt,
        max_norm_error=float(np.max(np.abs(norms - 1.0))),
    )
    dtype = jnp.result_type(float) if dtype is None else dtype
    rotation = SO3.from_wxyz(jnp.asarray(wxyz, dtype))
    poses = SE3.from_rotation_translation(rotation, jnp.asarray(xyz, dtype))
    return Trajectory(timestamps=t, poses=poses, report=report)


def load_tum(
    path: str | os.PathLike,
    *,
    duplicates: str = "first",
    gap_factor: float = 5.0,
    dtype=None,
) -> Trajectory:
    """Loads a TUM RGB-D trajectory: lines ``timestamp tx ty tz qx qy qz qw``.

    The quaternion is scalar last in the file; it is normalised and made canonical. Lines
    starting with ``#`` and blank lines are skipped. Rows are sorted by time.

    Arguments:
        path: the file.
        duplicates: what to do with rows that repeat a timestamp: "first" (default) keeps
            the first of them, "last" the last, "keep" keeps all (times are then only
            non-decreasing).
        gap_factor: steps longer than this many median steps are reported as gaps.
        dtype: float dtype of the poses (default: the default float dtype).

    Returns:
        A `Trajectory` (timestamps (T,) float64 seconds, poses SE3 (T,), report).

    Raises:
        FileNotFoundError: the file does not exist.
        TrajectoryFileError: an empty file, a line without 8 columns, a field that is not a
            number, or a zero quaternion; the message names the file and line.
    """
    path = os.fspath(path)
    values, lines, _ = _parse_rows(path, None, 8, _TUM_COLUMNS, exact=True)
    wxyz = values[:, [7, 4, 5, 6]]
    return _build(path, values[:, 0], values[:, 1:4], wxyz, lines, duplicates, gap_factor, dtype)


def load_euroc(
    path: str | os.PathLike,
    *,
    duplicates: str = "first",
    gap_factor: float = 5.0,
    dtype=None,
) -> Trajectory:
    """Loads EuRoC MAV ground truth csv: ``timestamp[ns], px, py, pz, qw, qx, qy, qz, ...``.

    Timestamps are integer nanoseconds, converted to float64 seconds (which resolve about
    0.24 µs at current epoch times); the quaternion is
    scalar first. Columns after the eighth (velocity, biases) are ignored. A header line
    (with or without ``#``) is skipped.

    Arguments:
        path: the csv file (e.g. ``state_groundtruth_estimate0/data.csv``).
        duplicates, gap_factor, dtype: as in `load_tum`.

    Returns:
        A `Trajectory`.

    Raises:
        FileNotFoundError, TrajectoryFileError: as in `load_tum`.
    """
    path = os.fspath(path)
    values, lines, stamps = _parse_rows(path, ",", 8, _EUROC_COLUMNS, exact=False)
    try:  # exact integer nanoseconds, then float64 seconds
        t = np.asarray([int(s) for s in stamps], np.int64).astype(np.float64) * 1e-9
    except ValueError:
        t = values[:, 0] * 1e-9
    return _build(path, t, values[:, 1:4], values[:, 4:8], lines, duplicates, gap_factor, dtype)


def save_tum(path: str | os.PathLike, timestamps, poses: SE3, *, precision: int = 9) -> None:
    """Writes a TUM trajectory file: ``timestamp tx ty tz qx qy qz qw`` per line.

    Arguments:
        path: the output file.
        timestamps: seconds, shape (T,).
        poses: an `SE3` of batch shape (T,).
        precision: digits after the decimal point for the pose values.
    """
    t = np.asarray(timestamps, np.float64)
    if not isinstance(poses, SE3) or poses.batch_shape != t.shape or t.ndim != 1:
        shape = poses.batch_shape if isinstance(poses, SE3) else type(poses).__name__
        raise ValueError(
            f"`timestamps` must have shape (T,) and `poses` be an SE3 of batch shape (T,); "
            f"got {t.shape} and {shape}"
        )
    xyz = np.asarray(poses.translation, np.float64)
    xyzw = np.asarray(poses.rotation.as_xyzw(), np.float64)
    with open(path, "w", encoding="utf-8") as f:
        f.write("# timestamp tx ty tz qx qy qz qw\n")
        for i in range(t.shape[0]):
            vals = " ".join(f"{v:.{precision}f}" for v in (*xyz[i], *xyzw[i]))
            f.write(f"{t[i]:.6f} {vals}\n")
