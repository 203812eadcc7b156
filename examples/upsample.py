"""Interpolation on real data: keep every 10th pose, reconstruct the rest, compare.

    python examples/upsample.py [--every 10] [--quick] [--out out/]

Takes the 100 Hz TUM fr1/xyz ground truth (embedded), keeps every `--every`-th rotation as
a key, and reconstructs the held-back rotations with piecewise slerp (`splines.Slerp`),
Squad (Shoemake), the global Park–Ravani spline, and a cumulative B-spline fitted to the
keys (an approximating spline, so it is fitted rather than built on the keys). Prints the
rotation error at the held-back poses and ∫‖α‖² dt of each interpolant; plots the angular speed
over time, where slerp's jumps at the keys and the splines' continuity are visible.
"""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np
from _common import (
    EMBEDDED,
    base_parser,
    print_table,
    pyplot,
    run,
    save_figure,
    timed,
    use_compilation_cache,
)

import splines
from lie import SO3, geodesic_distance
from lie.io import load_tum
from splines.fit import fit_bspline


def main(argv=None) -> dict:
    p = base_parser(__doc__.splitlines()[0])
    p.add_argument("--every", type=int, default=10, help="keep every k-th pose as a key")
    args = p.parse_args(argv)
    use_compilation_cache(args)
    jax.config.update("jax_enable_x64", True)
    traj = load_tum(EMBEDDED)
    n = 501 if args.quick else len(traj)
    t_all = jnp.asarray(traj.timestamps[:n] - traj.timestamps[0])
    rot = traj.poses.rotation[:n]
    k = args.every
    if k < 2:
        raise ValueError(f"--every must be at least 2, got {k}")
    key_idx = np.arange(0, n, k)
    held = np.setdiff1d(np.arange(key_idx[0], key_idx[-1] + 1), key_idx)
    tk, keys = t_all[key_idx], rot[jnp.asarray(key_idx)]
    th = t_all[held]
    print(
        f"{key_idx.size} keys every {k} samples ({1e3 * float(tk[1] - tk[0]):.0f} ms), "
        f"{held.size} held-back rotations"
    )

    builders = {
        "slerp (piecewise)": lambda: splines.Slerp(tk, keys),
        "Squad (Shoemake)": lambda: splines.Squad(tk, keys),
        "Park-Ravani (global)": lambda: splines.ParkRavani(tk, keys),
        "B-spline (fitted)": lambda: fit_bspline(
            np.asarray(tk), keys, float(tk[1] - tk[0]), rotation_sigma=1e-3, smoothness=(1e-8, 0.0)
        )[0],
    }
    fine = jnp.linspace(tk[0], tk[-1], 20 * key_idx.size)
    rows, results, speeds = [], {}, {}
    for name, build in builders.items():
        spline, t_build, _ = timed(lambda _, b=build: b(), None, repeats=1)
        ev = jax.jit(lambda s, t: s.evaluate(t).wxyz)
        _, _, t_eval = timed(ev, spline, th)
        err = np.rad2deg(
            np.asarray(geodesic_distance(SO3(wxyz=ev(spline, th)), rot[jnp.asarray(held)]))
        )
        alpha = np.asarray(spline.angular_acceleration(fine))
        integral = float(np.sum(alpha**2) * (fine[1] - fine[0]))
        speeds[name] = np.linalg.norm(np.asarray(spline.angular_velocity(fine)), axis=-1)
        rmse_deg = float(np.sqrt(np.mean(err**2)))
        rows.append([name, rmse_deg, float(err.max()), integral, t_build, t_eval])
        results[name] = {
            "rot_rmse_deg": rmse_deg,
            "max_deg": float(err.max()),
            "int_alpha2": integral,
        }
    print("(slerp: α = 0 inside segments; its velocity jumps at the keys are not in ∫‖α‖²)")
    print_table(
        "Rotation error at the held-back poses",
        ["method", "RMSE [deg]", "max [deg]", "∫‖α‖² dt", "build [s]", "eval [s]"],
        rows,
    )

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(10, 4))
    t_np = np.asarray(fine)
    window = t_np <= t_np[0] + (3.0 if not args.quick else 2.0)
    truth_speed = np.rad2deg(
        np.linalg.norm(np.asarray((rot[:-1].inverse() @ rot[1:]).log()), axis=-1)
        / np.diff(np.asarray(t_all))
    )
    tm = 0.5 * (np.asarray(t_all)[1:] + np.asarray(t_all)[:-1])
    ax.plot(
        tm[tm <= t_np[window][-1]],
        truth_speed[tm <= t_np[window][-1]],
        color="0.8",
        lw=0.8,
        label="ground truth (finite differences, 100 Hz)",
    )
    for name, s in speeds.items():
        # Dashed B-spline: it lies almost on the Park–Ravani curve.
        style = "--" if name.startswith("B-spline") else "-"
        ax.plot(t_np[window], np.rad2deg(s[window]), style, lw=1, label=name)
    for tkey in np.asarray(tk)[np.asarray(tk) <= t_np[window][-1]]:
        ax.axvline(tkey, color="0.9", lw=0.5, zorder=0)
    ax.set(
        xlabel="time [s]",
        ylabel="angular speed [deg/s]",
        title=f"Angular speed of each interpolant (keys every {k} samples, grey lines)",
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    results["figure"] = save_figure(fig, args.out, "upsample.png")
    return results


if __name__ == "__main__":
    sys.exit(run(main, sys.argv[1:]))
