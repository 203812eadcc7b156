"""Smooth a camera trajectory: noisy poses in, smoother poses out, errors measured.

    python examples/smooth_trajectory.py                       # embedded TUM fr1/xyz + noise
    python examples/smooth_trajectory.py --rot-sigma-deg 2 --trans-sigma-cm 0.5
    python examples/smooth_trajectory.py --sigma 0.04          # a fixed σ in seconds
    python examples/smooth_trajectory.py --trajectory path/to/groundtruth.txt   # TUM or EuRoC
    python examples/smooth_trajectory.py --trajectory fr2_desk_groundtruth.txt \
        --estimate fr2_desk_ORB.txt                            # smooth a real SLAM estimate

Without --estimate, the ground truth gets noise (σ per axis in degrees, σ per axis in cm,
seeded) and the noisy poses are smoothed. With --estimate, that file is the noisy input: its
timestamps are associated with the reference's (within 20 ms), it is aligned to the
reference by the SE(3) Umeyama fit of the associated positions, smoothed in its own time
base, and the errors are measured at the associated poses.

The smoothing strength comes from the data: `smoothing.select_sigma` scores Gaussian
windows in seconds by leave-one-out cross validation (each pose predicted by its window
without itself; no smoothing is always a candidate, so drift is left alone) and picks one σ
for the rotations and one for the translations. The poses are then smoothed with that
window (`smoothing.smooth(..., times=, sigma=)`) by the quaternion mean (``--means
quaternion chordal geodesic`` compares the three), and a cumulative B-spline is fitted to
them (`splines.fit_bspline`). Prints the cross-validation table, the rotation and
translation RMSE against the reference before and after, and the time of each phase; saves
a figure (top view with a zoomed inset, errors over time with rolling medians, the
cross-validation curves; one colour per meaning: reference black, noisy input grey, window
mean blue, B-spline orange).

The installed command ``lietraj-smooth FILE`` (`smoothing.commands`) smooths a trajectory
file the same way (its load, σ selection and smoothing are the functions used here) and
saves the result in the file's format.
"""

from __future__ import annotations

import time

_START = time.perf_counter()

import sys  # noqa: E402  (the import phase is timed from _START)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    EMBEDDED,
    add_noise,
    as_jax_times,
    base_parser,
    break_at_gaps,
    non_negative,
    preload_pyplot,
    print_table,
    pyplot,
    rmse,
    rolling_median,
    run,
    save_figure,
    use_compilation_cache,
)

from lie.align import align_umeyama, associate  # noqa: E402
from lie.commands.arguments import load_trajectory  # noqa: E402
from smoothing.commands import choose_sigma, selection_table, smooth_poses  # noqa: E402
from splines.fit import fit_bspline  # noqa: E402

METHODS = ("quaternion", "chordal", "geodesic")
#: One colour per meaning in every panel (reference, input, each window mean, B-spline).
COLOURS = {
    "reference": "black",
    "input": "0.55",
    "quaternion": "tab:blue",
    "chordal": "tab:cyan",
    "geodesic": "navy",
    "B-spline": "tab:orange",
}
_IMPORTED = time.perf_counter()


class Phases:
    """Wall-clock seconds per phase of the run, printed as a table at the end."""

    def __init__(self) -> None:
        self.rows: list[list] = [["imports (jax, lietraj, matplotlib later)", _IMPORTED - _START]]
        self._t = time.perf_counter()

    def done(self, name: str) -> None:
        now = time.perf_counter()
        self.rows.append([name, now - self._t])
        self._t = now

    def print(self) -> float:
        total = time.perf_counter() - _START
        print_table(
            "Phase times (wall clock)", ["phase", "wall time [s]"], [*self.rows, ["total", total]]
        )
        return total


def load(path: str, fmt: str):
    """A TUM or EuRoC file (`lie.commands.arguments.load_trajectory`, as lietraj-smooth
    reads it); prints its report."""
    traj, _ = load_trajectory(path, fmt)
    print(traj.report)
    return traj


def parse_args(argv=None):
    p = base_parser(__doc__.splitlines()[0])
    p.add_argument("--trajectory", default=str(EMBEDDED), help="reference trajectory file")
    p.add_argument("--format", choices=["auto", "tum", "euroc"], default="auto")
    p.add_argument("--estimate", default=None, help="a noisy estimate to smooth (TUM/EuRoC)")
    p.add_argument("--rot-sigma-deg", type=float, default=1.0, help="rotation noise per axis")
    p.add_argument("--trans-sigma-cm", type=float, default=1.0, help="position noise per axis")
    p.add_argument(
        "--sigma",
        type=float,
        default=None,
        help="a fixed Gaussian σ in seconds for rotations and translations (None: chosen "
        "by smoothing.select_sigma)",
    )
    p.add_argument(
        "--means",
        nargs="+",
        choices=METHODS,
        default=["quaternion"],
        help="the window means to run (at these noise levels the three agree to 1e-4 deg, "
        "and each costs its own compilation)",
    )
    p.add_argument("--knot-spacing", type=float, default=0.1, help="B-spline knot spacing [s]")
    return p.parse_args(argv)


def main(argv=None) -> dict:
    phases = Phases()
    args = parse_args(argv)
    preload_pyplot()  # the figure's import overlaps with the compilations
    use_compilation_cache(args)
    jax.config.update("jax_enable_x64", True)
    non_negative("--rot-sigma-deg", args.rot_sigma_deg)
    non_negative("--trans-sigma-cm", args.trans_sigma_cm)
    if args.sigma is not None:
        non_negative("--sigma", args.sigma)
    ref = load(args.trajectory, args.format)
    if args.estimate is None:
        n = 250 if args.quick else len(ref)
        t = ref.timestamps[:n]
        truth = ref.poses[:n]
        sig_r = np.deg2rad(args.rot_sigma_deg)
        sig_t = args.trans_sigma_cm / 100
        noisy = add_noise(truth, args.seed, sig_r, sig_t)
        truth_at = truth
        pick = np.arange(n)
        label = f"noise σ = {args.rot_sigma_deg}°, {args.trans_sigma_cm} cm per axis"
    else:
        est = load(args.estimate, args.format)
        iq, ir = associate(est.timestamps, ref.timestamps, max_dt=0.02)
        print(f"associated {iq.size} of {len(est)} estimated poses within 20 ms")
        align, _ = align_umeyama(est.poses.translation[iq], ref.poses.translation[ir])
        n = len(est) if not args.quick else min(len(est), 250)
        keep = iq < n
        iq, ir = iq[keep], ir[keep]
        t = est.timestamps[:n]
        noisy = align @ est.poses[:n]
        truth_at = ref.poses[jnp.asarray(ir)]
        pick = iq
        # Noise levels for the B-spline weights: from the raw estimate's error.
        r0, t0, _ = rmse(noisy[jnp.asarray(pick)], truth_at)
        sig_r, sig_t = np.deg2rad(max(r0, 0.05)), max(t0, 0.05) / 100
        label = f"estimate {args.estimate}"
    dt = float(np.median(np.diff(t)))
    print(f"{len(t)} poses, median dt {1e3 * dt:.1f} ms; {label}")
    phases.done("load and prepare")

    selection = None
    if args.sigma is None:
        selection = choose_sigma(noisy, t)
        sigma = selection.sigma
        print(selection_table(selection))
        phases.done("σ selection (select_sigma)")
    else:
        sigma = args.sigma
    pick_j = jnp.asarray(pick)
    rows, results, curves = [], {}, {}
    r_before, t_before, curve = rmse(noisy[pick_j], truth_at)
    rows.append(["input (noisy)", r_before, t_before, ""])
    results["before"] = {"rot_rmse_deg": r_before, "trans_rmse_cm": t_before}
    results["sigma"] = sigma
    curves["input"] = (curve, _trans_cm(noisy[pick_j], truth_at))
    smoothed = {}
    for method in args.means:
        t0 = time.perf_counter()
        out = smooth_poses(noisy, t, sigma, method=method)
        first = time.perf_counter() - t0
        r, tr, curve = rmse(out[pick_j], truth_at)
        rows.append([f"window, {method} mean", r, tr, first])
        results[method] = {"rot_rmse_deg": r, "trans_rmse_cm": tr, "first_call_s": first}
        curves[f"window, {method}"] = (curve, _trans_cm(out[pick_j], truth_at))
        smoothed[method] = out
    phases.done(f"smoothing ({', '.join(args.means)} mean, first call)")

    t0 = time.perf_counter()
    spline, info = fit_bspline(
        t - t[0],
        noisy,
        args.knot_spacing,
        rotation_sigma=sig_r,
        translation_sigma=sig_t,
        smoothness=(1e-3, 1e-2),
    )
    fitted = jax.block_until_ready(spline.evaluate(as_jax_times(t, t[0])))
    first = time.perf_counter() - t0
    r, tr, curve = rmse(fitted[pick_j], truth_at)
    rows.append([f"B-spline fit (knots every {args.knot_spacing} s)", r, tr, first])
    results["bspline"] = {
        "rot_rmse_deg": r,
        "trans_rmse_cm": tr,
        "first_call_s": first,
        "steps": int(info.num_steps),
    }
    curves["B-spline"] = (curve, _trans_cm(fitted[pick_j], truth_at))
    phases.done("B-spline fit (fit_bspline, first call)")
    print_table(
        "Error against the reference (RMSE over poses)",
        ["method", "rotation [deg]", "translation [cm]", "first call [s]"],
        rows,
    )

    results["figure"] = plot(
        args, t, pick, noisy, truth_at, smoothed[args.means[-1]], fitted, curves, selection
    )
    phases.done("figure")
    results["total_s"] = phases.print()
    return results


def _trans_cm(estimate, reference) -> np.ndarray:
    return 100 * np.linalg.norm(
        np.asarray(estimate.translation) - np.asarray(reference.translation), axis=-1
    )


def _zoom_window(tt: np.ndarray, xy: np.ndarray, seconds: float = 1.0) -> np.ndarray:
    """Indices of about `seconds` of samples around the slowest turn of the middle 80 %
    (where the curves separate most visibly)."""
    n = tt.size
    if n < 10:
        return np.arange(n)
    speed = np.linalg.norm(np.gradient(xy, axis=0), axis=-1)  # per sample
    lo, hi = n // 10, n - n // 10
    centre = lo + int(np.argmin(speed[lo:hi]))
    half = max(3, round(0.5 * seconds / max(float(np.median(np.diff(tt))), 1e-9)))
    return np.arange(max(0, centre - half), min(n, centre + half + 1))


def _top_view(ax, args, tt, pick, noisy, ref_xyz, named, max_gap) -> None:
    """The top view (reference and input) and an inset zoomed on one turn with every
    curve, each in its own colour."""
    inp = np.asarray(noisy.translation)[pick]
    ax.plot(*inp[:, :2].T, ".", ms=1.5, color=COLOURS["input"], label="input (noisy)")
    ref_xy = break_at_gaps(tt, ref_xyz[:, 0], ref_xyz[:, 1], max_gap=max_gap)[1:]
    ax.plot(*ref_xy, "-", color=COLOURS["reference"], lw=1.0, label="reference")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Trajectory seen from above (inset: zoom)")
    ax.axis("equal")
    idx = _zoom_window(tt, ref_xyz[:, :2], seconds=0.4)
    centre = 0.5 * (ref_xyz[idx, :2].min(axis=0) + ref_xyz[idx, :2].max(axis=0))
    half = 0.6 * max(float(np.ptp(ref_xyz[idx, :2], axis=0).max()), 0.01)
    (x0, y0), (x1, y1) = centre - half, centre + half
    inset = ax.inset_axes([0.02, 0.4, 0.34, 0.52])
    near = np.all(np.abs(inp[:, :2] - centre) <= half, axis=-1) & (np.abs(tt - tt[idx].mean()) < 1)
    inset.plot(*inp[near, :2].T, ".", ms=3, color=COLOURS["input"])
    inset.plot(*ref_xyz[idx, :2].T, "-", color=COLOURS["reference"], lw=1.6)
    for name, (poses, style, colour) in named.items():
        xyz = np.asarray(poses.translation)[pick]
        inset.plot(*xyz[idx, :2].T, style, color=colour, lw=1.4)
        ax.plot([], [], style, color=colour, lw=1.4, label=f"{name} (inset)")
    inset.set(xlim=(x0, x1), ylim=(y0, y1), xticks=[], yticks=[], aspect="equal")
    span = 100 * (x1 - x0)
    seconds = tt[idx[-1]] - tt[idx[0]]
    inset.set_title(f"zoom: {span:.1f} cm box, {seconds:.1f} s", fontsize=7)
    ax.indicate_inset([x0, y0, x1 - x0, y1 - y0], inset, edgecolor="0.3")
    ax.legend(fontsize=7, loc="lower right")


def plot(args, t, pick, noisy, truth_at, smoothed, fitted, curves, selection) -> str:
    """Top view with a zoomed inset; rotation and translation errors over time (raw input
    faint, rolling medians); the cross-validation curves with the chosen σ. One colour
    per meaning across the panels (`COLOURS`)."""
    plt = pyplot()
    size = (9.0, 6.3) if args.quick else (12.0, 8.4)
    fig, ((ax_xy, ax_r), (ax_cv, ax_t)) = plt.subplots(2, 2, figsize=size)
    tt = np.asarray(t, np.float64)[pick] - t[0]
    dt = float(np.median(np.diff(tt))) if tt.size > 1 else 1.0
    window = max(3, round(0.5 / dt) | 1)  # about half a second of samples
    max_gap = 5 * dt

    method = args.means[-1]
    named = {
        f"window, {method} mean": (smoothed, "-", COLOURS[method]),
        "B-spline": (fitted, "--", COLOURS["B-spline"]),
    }
    _top_view(ax_xy, args, tt, pick, noisy, np.asarray(truth_at.translation), named, max_gap)

    for ax, k, what, unit in (
        (ax_r, 0, "Rotation error", "deg"),
        (ax_t, 1, "Translation error", "cm"),
    ):
        for name, c in curves.items():
            y = c[k]
            if name == "input":
                colour, style = COLOURS["input"], "-"
                t_b, raw = break_at_gaps(tt, y, max_gap=max_gap)
                ax.plot(t_b, raw, color=colour, lw=0.4, alpha=0.35, label="input (each pose)")
            elif name == "B-spline":
                colour, style = COLOURS["B-spline"], "--"
            else:
                colour, style = COLOURS[name.split(", ")[-1]], "-"
            t_b, med = break_at_gaps(tt, rolling_median(y, window), max_gap=max_gap)
            ax.plot(t_b, med, style, color=colour, lw=1.3, label=f"{name}, rolling median")
        ax.set(xlabel="time [s]", ylabel=f"{what.lower()} [{unit}]", title=f"{what} over time")
        ax.set_ylim(bottom=0)
        ax.legend(fontsize=7, loc="upper right")

    if selection is not None:
        sig = np.asarray(selection.candidates)
        x = np.where(sig > 0, sig, sig[sig > 0].min() / 2)  # σ = 0 drawn left of the grid
        c_rot, c_tr = "tab:green", "tab:purple"
        ax_cv.semilogx(x, np.rad2deg(selection.cv_rotation), "o-", ms=3, color=c_rot,
                       label="rotation [deg] (left axis)")  # fmt: skip
        ax_cv2 = ax_cv.twinx()
        ax_cv2.semilogx(x, 100 * np.asarray(selection.cv_translation), "s--", ms=3, color=c_tr,
                        label="translation [cm] (right axis)")  # fmt: skip
        for s_val, colour, ls in (
            (selection.sigma_rotation, c_rot, "-"),
            (selection.sigma_translation, c_tr, "--"),
        ):
            ax_cv.axvline(s_val if s_val > 0 else x[0], color=colour, ls=ls, lw=0.8, alpha=0.6)
        ax_cv.set(xlabel="σ [s] (leftmost: no smoothing)", title="Cross validation of σ "
                  "(vertical lines: chosen)")  # fmt: skip
        ax_cv.set_ylabel("LOO rotation RMSE [deg]", color=c_rot)
        ax_cv.tick_params(axis="y", colors=c_rot)
        ax_cv2.set_ylabel("LOO translation RMSE [cm]", color=c_tr)
        ax_cv2.tick_params(axis="y", colors=c_tr)
        ax_cv.legend(fontsize=7, loc="upper left")
        ax_cv2.legend(fontsize=7, loc="upper right")
    else:
        ax_cv.axis("off")
        ax_cv.text(0.5, 0.5, f"fixed σ = {args.sigma} s", ha="center", va="center")
    # Fixed margins in inches (tight_layout would lay the figure out in an extra draw,
    # about 0.2 s here).
    (w_in, h_in), gap_w, gap_h = size, 1.5, 0.8  # the gaps hold the twin axis' labels
    fig.subplots_adjust(
        left=0.75 / w_in,
        right=1 - 0.75 / w_in,
        bottom=0.55 / h_in,
        top=1 - 0.35 / h_in,
        wspace=gap_w / ((w_in - 1.5 - gap_w) / 2),
        hspace=gap_h / ((h_in - 0.9 - gap_h) / 2),
    )
    return save_figure(fig, args.out, "smooth_trajectory.png")


if __name__ == "__main__":
    sys.exit(run(main, sys.argv[1:]))
