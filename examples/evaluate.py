"""Evaluate a trajectory estimate against a reference: APE and RPE tables and evo-style figures.

    python examples/evaluate.py --align se3                      # a seeded noisy copy of the embedded data
    python examples/evaluate.py --ref groundtruth.txt --est orb_slam.txt \\
        --align se3 --rpe-delta 1 --rpe-unit m                   # an estimate: APE, RPE per metre
    python examples/evaluate.py --ref gt.csv --est vio.txt --align 4dof --offset auto

The installed command ``lietraj-evaluate REF EST [options]`` does the same on two files
(`lie.commands.evaluate`); this example calls its functions and adds the embedded demo.
Reads TUM, EuRoC (.csv) or KITTI (12 numbers per line) files, matches the estimate's
timestamps to the reference's (within --max-dt, after --offset seconds, or an estimated
offset with --offset auto), aligns it (--align se3 | sim3 | origin | 4dof | none, on the
first --n-align matched poses if given), prints the APE and RPE statistics as markdown
tables (evo's definitions, `lie.metrics`; lengths in --length-unit, angles in degrees) and
writes one figure: the trajectory seen from above coloured by the translation error, the
error over time with a rolling median, the translation error per axis, and a histogram of
the errors.

Without --est, the estimate is the reference every third row (about 33 Hz), with seeded
noise (--noise-cm per axis, --noise-deg per axis), in another frame, and with its clock
--shift seconds off: what a camera-rate SLAM estimate of that scene could look like.

Unlike ``lietraj-evaluate`` and evo, which align nothing unless asked, this example's
default is ``--align se3`` (its embedded estimate lies in another frame); ``--align none``
gives their default. Pass ``--align`` explicitly and both give the same numbers.
"""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np
from _common import (
    EMBEDDED,
    add_noise,
    base_parser,
    figure_path,
    finite_float,
    non_negative_float,
    run,
    use_compilation_cache,
)

from lie import SO3
from lie.align import Sim3
from lie.commands import evaluate as command
from lie.commands.arguments import load_trajectory
from lie.io import Trajectory


def load(path: str, fmt: str, times: str | None = None) -> Trajectory:
    """A trajectory file by format (`lie.commands.arguments.load_trajectory`); prints its
    report."""
    traj, _ = load_trajectory(path, fmt, times)
    print(traj.report)
    return traj


def synthetic_estimate(ref: Trajectory, args) -> Trajectory:
    """Every third reference pose, noisy, in another frame, with a clock offset."""
    sub = ref[::3]
    sig_r = np.deg2rad(args.noise_deg)
    noisy = add_noise(sub.poses, args.seed, sig_r, args.noise_cm / 100)
    frame = Sim3(SO3.exp(jnp.array([0.1, -0.3, 1.2])), jnp.array([0.5, -2.0, 0.3]))
    return Trajectory(sub.timestamps + args.shift, frame.apply_to(noisy))


def parse_args(argv=None):
    p = base_parser(__doc__.splitlines()[0])
    p.add_argument("--ref", default=str(EMBEDDED), help="reference trajectory (TUM/EuRoC/KITTI)")
    p.add_argument("--est", default=None, help="estimate (default: a noisy copy of --ref)")
    command.add_evaluation_options(p)
    # The demo's estimate is in another frame: this example aligns by default (the
    # installed command, as evo, does not); --align none gives the command's default.
    p.set_defaults(align="se3")
    p.epilog = __doc__.split("\n\n")[-1]
    p.add_argument(
        "--noise-cm", type=non_negative_float, default=1.0, help="synthetic estimate only"
    )
    p.add_argument(
        "--noise-deg", type=non_negative_float, default=0.5, help="synthetic estimate only"
    )
    p.add_argument("--shift", type=finite_float, default=0.0, help="synthetic clock offset [s]")
    args = p.parse_args(argv)
    command.check_options(p, args)
    return args


def main(argv=None) -> dict:
    args = parse_args(argv)
    use_compilation_cache(args)
    jax.config.update("jax_enable_x64", True)
    ref = load(args.ref, args.format, args.ref_times)
    if args.est is None:
        est = synthetic_estimate(ref, args)
        print(
            f"estimate: every third reference pose, noise {args.noise_cm} cm and "
            f"{args.noise_deg} deg per axis (seed {args.seed}), clock {args.shift:+g} s"
        )
    else:
        est = load(args.est, args.format, args.est_times)
    ev = command.evaluate(ref, est, args)
    print("\n" + command.describe(ev))
    figure = plot(ev, ref, args)
    a_t, r_t = ev.ape["translation"], ev.rpe["translation"]
    results = command.summary(ev)
    results.update(
        offset=ev.offset,
        scale=float(a_t.alignment.scale),
        ape_translation=a_t.stats.as_dict(),
        rpe_translation=r_t.stats.as_dict(),
        rpe_pairs=int(r_t.errors.size),
        figure=figure,
    )
    for name, res in (("ape", ev.ape), ("rpe", ev.rpe)):
        if "rotation_angle" in res:
            results[f"{name}_rotation_deg"] = res["rotation_angle"].stats.as_dict()
    return results


def plot(ev, ref: Trajectory, args) -> str:
    """The command's four evo-style panels (`lie.commands.evaluate.plot`) as
    out/evaluate.png."""
    size = (9.0, 6.3) if args.quick else (12.0, 8.4)
    path = command.plot(ev, ref, str(figure_path(args.out, "evaluate.png")), size=size)
    print(f"\nfigure: {path}")
    return path


if __name__ == "__main__":
    sys.exit(run(main, sys.argv[1:]))
