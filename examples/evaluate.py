"""Evaluate a trajectory estimate against a reference: APE and RPE tables and evo-style figures.

    python examples/evaluate.py                                  # a seeded noisy copy of the embedded data
    python examples/evaluate.py --ref groundtruth.txt --est orb_slam.txt \\
        --rpe-delta 1 --rpe-unit m                               # an estimate: APE, RPE per metre
    python examples/evaluate.py --ref gt.csv --est vio.txt --align 4dof --offset auto

Reads TUM, EuRoC (.csv) or KITTI (12 numbers per line) files, matches the estimate's
timestamps to the reference's (within --max-dt, after --offset seconds, or an estimated
offset with --offset auto), aligns it (--align se3 | sim3 | origin | 4dof | none, on the
first --n-align matched poses if given), prints the APE and RPE statistics as markdown
tables (evo's definitions, `lie.metrics`) and writes one figure: the trajectory seen from
above coloured by the translation error, the error over time with a rolling median, the
translation error per axis, and a histogram of the errors.

Without --est, the estimate is the reference every third row (about 33 Hz), with seeded
noise (--noise-cm per axis, --noise-deg per axis), in another frame, and with its clock
--shift seconds off: what a camera-rate SLAM estimate of that scene could look like.
"""

from __future__ import annotations

import argparse
import sys

import jax
import jax.numpy as jnp
import numpy as np
from _common import (
    EMBEDDED,
    add_noise,
    base_parser,
    break_at_gaps,
    finite_float,
    non_negative_float,
    positive_float,
    positive_int,
    print_table,
    pyplot,
    rolling_median,
    run,
    save_figure,
    use_compilation_cache,
)

from lie import SO3
from lie.align import ALIGNMENTS, Sim3, estimate_offset
from lie.io import Trajectory, load_euroc, load_kitti, load_tum
from lie.metrics import DELTA_UNITS, ape, rpe

STATS = ("rmse", "mean", "median", "std", "min", "max", "sse")


def load(path: str, fmt: str, times: str | None = None) -> Trajectory:
    """A trajectory file by format; "auto": .csv is EuRoC, 12 columns KITTI, else TUM."""
    if fmt == "auto":
        fmt = "euroc" if str(path).endswith(".csv") else _guess_columns(path)
    if fmt == "euroc":
        traj = load_euroc(path)
    elif fmt == "kitti":
        traj = load_kitti(path, timestamps=times)
    else:
        traj = load_tum(path)
    print(traj.report)
    return traj


def _guess_columns(path: str) -> str:
    with open(path, "rb") as f:
        for raw in f:
            text = raw.decode("utf-8", errors="replace").strip()
            if text and not text.startswith("#"):
                return "kitti" if len(text.split()) == 12 else "tum"
    return "tum"


def synthetic_estimate(ref: Trajectory, args) -> Trajectory:
    """Every third reference pose, noisy, in another frame, with a clock offset."""
    sub = ref[::3]
    sig_r = np.deg2rad(args.noise_deg)
    noisy = add_noise(sub.poses, args.seed, sig_r, args.noise_cm / 100)
    frame = Sim3(SO3.exp(jnp.array([0.1, -0.3, 1.2])), jnp.array([0.5, -2.0, 0.3]))
    return Trajectory(sub.timestamps + args.shift, frame.apply_to(noisy))


def _seconds_or_auto(text: str):
    """--offset: a finite number of seconds or "auto"."""
    if text == "auto":
        return text
    try:
        return finite_float(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be seconds or 'auto', got {text!r}") from None


def parse_args(argv=None):
    p = base_parser(__doc__.splitlines()[0])
    p.add_argument("--ref", default=str(EMBEDDED), help="reference trajectory (TUM/EuRoC/KITTI)")
    p.add_argument("--est", default=None, help="estimate (default: a noisy copy of --ref)")
    p.add_argument("--format", choices=["auto", "tum", "euroc", "kitti"], default="auto")
    p.add_argument("--ref-times", default=None, help="times file for a KITTI reference")
    p.add_argument("--est-times", default=None, help="times file for a KITTI estimate")
    p.add_argument("--align", choices=ALIGNMENTS, default="se3")
    p.add_argument("--n-align", type=positive_int, default=None, help="align on the first n poses")
    p.add_argument("--gravity", type=finite_float, nargs=3, default=(0.0, 0.0, 1.0))
    p.add_argument(
        "--max-dt", type=non_negative_float, default=0.02, help="association tolerance [s]"
    )
    p.add_argument(
        "--offset",
        type=_seconds_or_auto,
        default=0.0,
        help="seconds added to the estimate, or 'auto' (searched with the --align fit)",
    )
    p.add_argument(
        "--offset-window",
        type=positive_float,
        default=1.0,
        help="--offset auto searches [-w, w] seconds (default 1)",
    )
    p.add_argument("--rpe-delta", type=positive_float, default=1.0)
    p.add_argument("--rpe-unit", choices=DELTA_UNITS, default="frames")
    p.add_argument("--all-pairs", action="store_true", help="RPE over all pairs")
    p.add_argument(
        "--noise-cm", type=non_negative_float, default=1.0, help="synthetic estimate only"
    )
    p.add_argument(
        "--noise-deg", type=non_negative_float, default=0.5, help="synthetic estimate only"
    )
    p.add_argument("--shift", type=finite_float, default=0.0, help="synthetic clock offset [s]")
    args = p.parse_args(argv)
    if not any(args.gravity):
        p.error(f"argument --gravity: must be a non-zero vector, got {args.gravity}")
    if args.rpe_unit == "frames" and not float(args.rpe_delta).is_integer():
        p.error(
            f"argument --rpe-delta: must be an integer with --rpe-unit frames, got {args.rpe_delta:g}"
        )
    return args


def _row(name: str, res) -> list:
    return [name, res.errors.size, *(getattr(res.stats, k) for k in STATS)]


def main(argv=None) -> dict:
    args = parse_args(argv)
    use_compilation_cache(args)
    jax.config.update("jax_enable_x64", True)
    ref = load(args.ref, args.format, args.ref_times)
    if args.est is None:
        est = synthetic_estimate(ref, args)
        print(
            f"estimate: every third reference pose, noise {args.noise_cm} cm and "
            f"{args.noise_deg}° per axis (seed {args.seed}), clock {args.shift:+g} s"
        )
    else:
        est = load(args.est, args.format, args.est_times)

    if args.offset == "auto":
        try:
            found = estimate_offset(
                ref,
                est,
                max_dt=args.max_dt,
                window=args.offset_window,
                align=args.align,
                n_align=args.n_align,
                gravity=args.gravity,
            )
        except ValueError as err:
            text = str(err).replace("`window`", "--offset-window")
            raise ValueError(f"--offset auto: {text}") from None
        offset = found.offset
        print(
            f"estimated time offset {1e3 * offset:+.2f} ms ({args.align} fit: translation RMSE "
            f"{found.value:.4g} m with {found.matches} poses matched)"
        )
    else:
        offset = args.offset
    options = dict(align=args.align, n_align=args.n_align, gravity=args.gravity)
    options.update(max_dt=args.max_dt, offset=offset)
    a_t = ape(ref, est, **options)
    a_r = ape(ref, est, relation="rotation_angle", **options)
    rpe_args = (args.rpe_delta, args.rpe_unit)
    r_t = rpe(ref, est, *rpe_args, all_pairs=args.all_pairs, **options)
    r_r = rpe(ref, est, *rpe_args, relation="rotation_angle", all_pairs=args.all_pairs, **options)
    print(
        f"\nmatched {a_t.errors.size} of {len(est)} estimated poses within "
        f"{1e3 * args.max_dt:g} ms (offset {1e3 * offset:+.2f} ms); alignment "
        f"{args.align}{'' if args.n_align is None else f' on the first {args.n_align}'}: "
        f"{a_t.alignment!r}"
    )
    header = ["metric", "n", *STATS]
    print_table(
        "APE (absolute pose error, E = P⁻¹Q)",
        header,
        [_row("translation [m]", a_t), _row("rotation [deg]", a_r)],
    )
    unit = "frames" if args.rpe_unit == "frames" else args.rpe_unit
    print_table(
        f"RPE (relative pose error over {args.rpe_delta:g} {unit}, "
        f"{'all' if args.all_pairs else 'consecutive'} pairs)",
        header,
        [_row("translation [m]", r_t), _row("rotation [deg]", r_r)],
    )

    figure = plot(a_t, r_t, ref, args)
    return {
        "matches": int(a_t.errors.size),
        "estimate_rows": len(est),
        "offset": offset,
        "scale": float(a_t.alignment.scale),
        "ape_translation": a_t.stats.as_dict(),
        "ape_rotation_deg": a_r.stats.as_dict(),
        "rpe_translation": r_t.stats.as_dict(),
        "rpe_rotation_deg": r_r.stats.as_dict(),
        "rpe_pairs": int(r_t.errors.size),
        "figure": figure,
    }


def plot(a_t, r_t, ref: Trajectory, args) -> str:
    """The four evo-style panels of one evaluation, saved as out/evaluate.png."""
    plt = pyplot()
    from matplotlib.collections import LineCollection

    t0 = ref.timestamps[0]
    t = a_t.timestamps - t0
    err = 100 * a_t.errors  # cm
    p_ref = np.asarray(a_t.reference.translation)
    p_est = np.asarray(a_t.estimate.translation)
    dt = np.median(np.diff(t)) if t.size > 1 else 1.0
    max_gap = 5 * dt
    window = max(3, round(1.0 / dt) | 1)  # about one second of samples
    size = (9.0, 6.3) if args.quick else (12.0, 8.4)
    fig, axes = plt.subplots(2, 2, figsize=size)
    (ax_xy, ax_t), (ax_xyz, ax_h) = axes

    # Seen from above, coloured by the error (evo's colormap plot).
    full_ref = np.asarray(ref.poses.translation)
    ax_xy.plot(
        *break_at_gaps(ref.timestamps, full_ref[:, 0], full_ref[:, 1], max_gap=1.0)[1:],
        "--",
        color="0.55",
        lw=0.8,
        label="reference",
    )
    segments = np.stack([p_est[:-1, :2], p_est[1:, :2]], axis=1)
    keep = np.diff(t) <= max_gap
    lines = LineCollection(segments[keep], cmap="jet", linewidths=1.6)
    lines.set_array(0.5 * (err[:-1] + err[1:])[keep])
    ax_xy.add_collection(lines)
    ax_xy.autoscale()
    fig.colorbar(lines, ax=ax_xy, label="APE translation [cm]")
    ax_xy.set(
        xlabel="x [m]", ylabel="y [m]", title=f"Estimate seen from above ({args.align}-aligned)"
    )
    ax_xy.axis("equal")
    ax_xy.legend(fontsize=8, loc="best")

    # Error over time: raw samples faint, a rolling median, evo's statistics lines.
    s = a_t.stats
    tt, raw, med = break_at_gaps(t, err, rolling_median(err, window), max_gap=max_gap)
    ax_t.plot(tt, raw, color="0.75", lw=0.6, label="APE (raw)")
    ax_t.plot(tt, med, color="C0", lw=1.6, label=f"rolling median ({window} samples)")
    ax_t.axhline(100 * s.rmse, color="C3", lw=1, label=f"rmse {100 * s.rmse:.3g} cm")
    ax_t.axhline(100 * s.median, color="C2", lw=1, ls="--", label=f"median {100 * s.median:.3g} cm")
    ax_t.axhspan(
        100 * (s.mean - s.std), 100 * (s.mean + s.std), color="C1", alpha=0.12, label="mean ± std"
    )
    # The RPE: a rolling median when there are many pairs, the pairs themselves otherwise.
    r_time, r_err = r_t.timestamps - t0, 100 * r_t.errors
    label = f"RPE ({r_t.delta:g} {r_t.delta_unit})"
    if r_err.size >= 50:
        spacing = np.median(np.diff(r_time))
        r_med = rolling_median(r_err, window)
        rt, rm = break_at_gaps(r_time, r_med, max_gap=5 * spacing)
        ax_t.plot(rt, rm, color="C4", lw=1, alpha=0.8, label=f"{label}, rolling median")
    else:
        ax_t.plot(r_time, r_err, "o", color="C4", ms=3, alpha=0.8, label=f"{label}, per pair")
    ax_t.set(xlabel="time [s]", ylabel="translation error [cm]", title="Error over time")
    ax_t.set_ylim(bottom=0)
    ax_t.legend(fontsize=7, loc="upper right")

    # Translation error per axis (estimate − reference), rolling medians over the raw values.
    d = 100 * (p_est - p_ref)
    for k, name in enumerate("xyz"):
        tt, raw, med = break_at_gaps(t, d[:, k], rolling_median(d[:, k], window), max_gap=max_gap)
        ax_xyz.plot(tt, raw, color=f"C{k}", lw=0.4, alpha=0.35)
        ax_xyz.plot(tt, med, color=f"C{k}", lw=1.4, label=f"{name}")
    ax_xyz.axhline(0.0, color="k", lw=0.6)
    ax_xyz.set(
        xlabel="time [s]", ylabel="estimate − reference [cm]", title="Translation error per axis"
    )
    ax_xyz.legend(fontsize=8, ncol=3, loc="upper right")

    # Histogram of the APE.
    ax_h.hist(err, bins=min(80, max(10, err.size // 40)), color="C0", alpha=0.8)
    ax_h.axvline(100 * s.rmse, color="C3", lw=1.2, label="rmse")
    ax_h.axvline(100 * s.median, color="C2", lw=1.2, ls="--", label="median")
    ax_h.set(xlabel="APE translation [cm]", ylabel="poses", title=f"Histogram ({err.size} poses)")
    ax_h.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, args.out, "evaluate.png")


if __name__ == "__main__":
    sys.exit(run(main, sys.argv[1:]))
