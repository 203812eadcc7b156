"""lietraj-smooth: smooth a trajectory file with a Gaussian window in seconds.

    lietraj-smooth estimate.txt                   # σ from the data → estimate_smoothed.txt
    lietraj-smooth estimate.txt -o out.txt --sigma 0.05     # a fixed σ [s]
    lietraj-smooth data.csv --sigma 0.02 0.08     # σ_rotation, σ_translation (EuRoC csv)
    lietraj-smooth poses.txt --times times.txt    # KITTI poses with their times file

Reads a TUM, EuRoC (.csv) or KITTI (12 numbers per line) file, chooses σ by leave-one-out
cross validation (`smoothing.select_sigma`: one σ for the rotations and one for the
translations, no smoothing always a candidate; it assumes white noise, so coloured noise
such as hand tremor is kept as signal) or takes --sigma, smooths the poses
(`smoothing.smooth(poses, times=, sigma=)`: windows in seconds that do not cross a gap
longer than --max-gap), and saves them in the input's format with the input's timestamps
exactly: a TUM or EuRoC file keeps its time column's text character for character, a
KITTI file its row order (its times file, if given, is written beside the output). A EuRoC
output has the eight pose columns (the input's velocity and bias columns are not written).
Without a times file KITTI rows are 1 s apart (frame indices), so σ is then in frames.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from lie import SE3
from lie.commands.arguments import (
    FORMATS,
    LENGTH_UNITS,
    OneLineParser,
    format_table,
    load_trajectory,
    non_negative_float,
    positive_float,
    run,
    use_compilation_cache,
)
from lie.io import Trajectory, save_kitti, save_tum

from .selection import SigmaSelection, select_sigma
from .smooth import _METHODS, _MODES, smooth

__all__ = [
    "build_parser",
    "choose_sigma",
    "default_output",
    "main",
    "save_trajectory",
    "selection_table",
    "smooth_poses",
    "time_column",
]

_EUROC_HEADER = (
    "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []"
)


def build_parser(prog: str = "lietraj-smooth") -> OneLineParser:
    """The ``lietraj-smooth`` parser (its ``--help`` shows every default)."""
    doc = __doc__ or ""
    p = OneLineParser(prog=prog, description=doc.split("\n\n", 1)[1])
    p.add_argument("input", help="trajectory file (TUM, EuRoC .csv or KITTI)")
    p.add_argument(
        "-o",
        "--output",
        default=None,
        help="output file, same format (default: the input's name with _smoothed)",
    )
    p.add_argument("--format", choices=FORMATS, default="auto", help="the input's format")
    p.add_argument("--times", default=None, help="times file of a KITTI input [s per line]")
    p.add_argument(
        "--sigma",
        type=non_negative_float,
        nargs="+",
        default=None,
        metavar="SECONDS",
        help="Gaussian σ [s]: one for rotations and translations, or two (rotation, "
        "translation); default: chosen by smoothing.select_sigma",
    )
    p.add_argument("--method", choices=_METHODS, default="quaternion", help="window mean")
    p.add_argument("--mode", choices=_MODES, default="nearest", help="edge mode")
    p.add_argument(
        "--max-gap",
        type=positive_float,
        default=None,
        help="longest time step a window crosses [s] (default: five median steps)",
    )
    p.add_argument("--precision", type=int, default=9, help="decimals of the written pose values")
    p.add_argument(
        "--no-cache", action="store_true", help="do not use JAX's persistent compilation cache"
    )
    return p


def choose_sigma(
    poses: SE3, times: Any, *, method: str = "quaternion", max_gap: float | None = None
) -> SigmaSelection:
    """σ from the data: `smoothing.select_sigma` (leave-one-out cross validation).

    Arguments:
        poses: an `SE3` of batch shape (T,).
        times: seconds (T,), or a `lie.io.Trajectory` (its exact stamps).
        method: the window mean the σ is meant for.
        max_gap: the longest step a window crosses [s] (default five median steps).

    Returns:
        The `SigmaSelection` (``.sigma`` is the pair to pass to `smooth_poses`).
    """
    return select_sigma(poses, times, method=method, max_gap=max_gap)


def smooth_poses(
    poses: SE3,
    times: Any,
    sigma: float | Sequence[float],
    *,
    method: str = "quaternion",
    mode: str = "nearest",
    max_gap: float | None = None,
) -> SE3:
    """The poses smoothed by Gaussian windows in seconds (`smoothing.smooth`).

    Arguments:
        poses: an `SE3` of batch shape (T,).
        times: seconds (T,), or a `lie.io.Trajectory` (its exact stamps).
        sigma: σ [s], or (σ_rotation, σ_translation).
        method, mode, max_gap: as in `smoothing.smooth`.

    Returns:
        An `SE3` of batch shape (T,), computed (blocked until ready).
    """
    s = float(sigma) if isinstance(sigma, (int, float)) else np.array(sigma, np.float64)
    out = smooth(poses, times=times, sigma=s, method=method, mode=mode, max_gap=max_gap)
    return jax.block_until_ready(out)


def selection_table(selection: SigmaSelection, length_unit: str = "cm") -> str:
    """The cross-validation curve of `select_sigma` as a markdown table with units (σ in
    seconds, rotation RMSE in degrees, translation RMSE in `length_unit`), the chosen
    rows marked with *, and a line with the choice and the noise estimates."""
    k = LENGTH_UNITS[length_unit]
    se3 = selection.cv_translation is not None
    header = ["σ [s]", "LOO rotation RMSE [deg]"]
    header += [f"LOO translation RMSE [{length_unit}]"] if se3 else []
    rows = []
    for i, s in enumerate(np.asarray(selection.candidates, np.float64)):
        rot = f"{np.rad2deg(selection.cv_rotation[i]):.4g}"
        row = [f"{s:.4g}", rot + (" *" if s == selection.sigma_rotation else "")]
        if se3:
            tr = f"{k * selection.cv_translation[i]:.4g}"  # type: ignore[index]
            row.append(tr + (" *" if s == selection.sigma_translation else ""))
        rows.append(row)
    noise = f"noise {np.rad2deg(selection.noise_rotation):.3g} deg"
    chosen = f"chosen: σ_rotation = {selection.sigma_rotation:.4g} s"
    if se3:
        chosen += f", σ_translation = {selection.sigma_translation:.4g} s"
        noise += f", {k * selection.noise_translation:.3g} {length_unit}"  # type: ignore[operator]
    text = format_table("σ by leave-one-out cross validation (* = chosen)", header, rows)
    return f"{text}\n{chosen} ({selection.n_scored} samples scored; {noise} per sample)"


def default_output(path: str | os.PathLike) -> str:
    """The default output of ``lietraj-smooth``: ``name_smoothed.ext`` beside the input."""
    p = Path(path)
    return str(p.with_name(f"{p.stem}_smoothed{p.suffix}"))


def time_column(path: str | os.PathLike, fmt: str) -> list[str]:
    """The time field's text of each data row of a TUM (``"tum"``) or EuRoC (``"euroc"``)
    file, in file order (comment, blank and header lines skipped)."""
    sep = "," if fmt == "euroc" else None
    out = []
    with open(path, encoding="utf-8") as f:
        for line in f:
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            field = text.split(sep, 1)[0].strip()
            try:
                float(field)
            except ValueError:
                continue  # a header line
            out.append(field)
    return out


def _source_stamps(
    source: str | os.PathLike | None, fmt: str, traj: Trajectory
) -> list[str] | None:
    """The source file's time texts when they are the trajectory's rows one for one (same
    count, same order: no repeated or reordered rows dropped or sorted by the loader)."""
    if source is None:
        return None
    texts = time_column(source, fmt)
    if len(texts) != len(traj):
        return None
    if fmt == "euroc":
        if traj.stamps_ns is None or [int(v) for v in texts] != traj.stamps_ns.tolist():
            return None
        return texts
    if not np.array_equal(np.array([float(v) for v in texts]), traj.timestamps):
        return None
    return texts


def save_trajectory(
    path: str | os.PathLike,
    traj: Trajectory,
    fmt: str,
    *,
    source: str | os.PathLike | None = None,
    times_path: str | os.PathLike | None = None,
    precision: int = 9,
) -> None:
    """Writes `traj` as `fmt` (``"tum"``, ``"euroc"`` or ``"kitti"``).

    Arguments:
        path: the output file.
        traj: the trajectory.
        fmt: the format.
        source: the file `traj`'s times came from: when its rows are `traj`'s one for one,
            its time texts are written unchanged (TUM, EuRoC); otherwise the times are
            written exactly as `lie.io.save_tum` writes them (from the ns stamps when
            there are any, else the shortest float64 decimal).
        times_path: KITTI only: also write the times there, one per line.
        precision: decimals of the pose values (4 to 17).

    Raises:
        ValueError: an unknown format, non-finite poses or a bad precision.
    """
    if fmt == "kitti":
        save_kitti(path, traj, precision=precision, times_path=times_path)
        return
    if fmt not in ("tum", "euroc"):
        raise ValueError(f"`fmt` must be 'tum', 'euroc' or 'kitti', got {fmt!r}")
    stamps = _source_stamps(source, fmt, traj)
    # lie.io writes the values (and checks them); the time column is then replaced.
    save_tum(path, traj, precision=precision)
    with open(path, encoding="utf-8") as f:
        rows = [line.rstrip("\n").split(" ") for line in f if not line.startswith("#")]
    with open(path, "w", encoding="utf-8") as f:
        if fmt == "tum":
            f.write("# timestamp tx ty tz qx qy qz qw\n")
        else:
            f.write(_EUROC_HEADER + "\n")
        for i, row in enumerate(rows):
            t, (x, y, z, qx, qy, qz, qw) = row[0], row[1:8]
            if stamps is not None:
                t = stamps[i]
            if fmt == "tum":
                f.write(" ".join([t, x, y, z, qx, qy, qz, qw]) + "\n")
            else:
                ns = t if stamps is not None else str(int(traj.stamps_ns[i]))  # type: ignore[index]
                f.write(",".join([ns, x, y, z, qw, qx, qy, qz]) + "\n")


def _work(argv: Sequence[str] | None, out: Callable[[str], Any] = print) -> dict[str, Any]:
    p = build_parser()
    args = p.parse_args(argv)
    if args.sigma is not None and len(args.sigma) > 2:
        p.error(f"argument --sigma: one or two values, got {len(args.sigma)}")
    if args.times is not None and args.format not in ("auto", "kitti"):
        p.error("argument --times: a times file is for KITTI input")
    output = args.output or default_output(args.input)
    if os.path.abspath(output) == os.path.abspath(args.input):
        p.error("argument --output: must differ from the input (it would be overwritten)")
    use_compilation_cache(not args.no_cache)
    jax.config.update("jax_enable_x64", True)
    traj, fmt = load_trajectory(args.input, args.format, args.times)
    out(f"input: {traj.report}")
    selection = None
    if args.sigma is None:
        selection = choose_sigma(traj.poses, traj, method=args.method, max_gap=args.max_gap)
        sigma: Any = selection.sigma
        out(selection_table(selection))
    else:
        sigma = args.sigma[0] if len(args.sigma) == 1 else tuple(args.sigma)
    poses = smooth_poses(
        traj.poses, traj, sigma, method=args.method, mode=args.mode, max_gap=args.max_gap
    )
    smoothed = Trajectory(traj.timestamps, poses, stamps_ns=traj.stamps_ns)
    times_out = None
    if fmt == "kitti" and args.times is not None:
        times_out = str(Path(output).with_name(f"{Path(output).stem}_times.txt"))
    save_trajectory(
        output,
        smoothed,
        fmt,
        source=args.input,
        times_path=times_out,
        precision=args.precision,
    )
    pair = sigma if isinstance(sigma, tuple) else (sigma, sigma)
    out(
        f"\nsmoothed {len(traj)} poses ({args.method} mean, σ = {pair[0]:.4g} s rotation, "
        f"{pair[1]:.4g} s translation) → {output} ({fmt})"
        + (f", times → {times_out}" if times_out else "")
    )
    return {"output": output, "format": fmt, "sigma": pair, "selection": selection}


def main(argv: Sequence[str] | None = None) -> int:
    """The ``lietraj-smooth`` command (see the module notes or ``--help``) on `argv` (None:
    ``sys.argv[1:]``); returns the exit status: 0, or 2 after a one-line error (bad options
    exit through `SystemExit` with status 2)."""
    return run(_work, argv, prog="lietraj-smooth")


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)


if __name__ == "__main__":
    sys.exit(main())
