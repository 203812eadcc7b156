"""Gradient-based trajectory optimisation: fit an SE(3) B-spline to noisy, irregular poses.

    python examples/fit_spline.py [--samples 400] [--seconds 12] [--quick] [--out out/]

Takes a stretch of the embedded TUM fr1/xyz ground truth, draws irregular sample times
(uniform at random), adds pose noise, and fits a cumulative cubic B-spline on SE(3) by
minimising the data residuals plus λ_α ∫‖α‖² + λ_a ∫‖a‖² (angular and linear acceleration)
with `optimistix.LevenbergMarquardt`, jit-compiled, through `splines.fit_bspline(...,
solver=...)`. The same problem is then solved by the library's default solver,
`splines.banded_lm.BandedLevenbergMarquardt` (same objective, closed-form Jacobians and
block-tridiagonal normal equations), with a progress line from inside its compiled loop,
to show they agree and what the structure buys. Windowed smoothers at the same noise are run on the same samples (as a
sequence, ignoring the irregular spacing) for comparison. Errors are measured against the
ground truth at the samples and, for the spline, on the whole 100 Hz ground truth.
"""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from _common import (
    EMBEDDED,
    add_noise,
    base_parser,
    print_table,
    pyplot,
    rmse,
    run,
    save_figure,
    timed,
    use_compilation_cache,
)

import smoothing
from lie.io import load_tum
from splines.fit import fit_bspline

_smooth = jax.jit(
    lambda x, kernel, method: smoothing.smooth(x, kernel, method=method, mode="shrink"),
    static_argnames="method",
)


def main(argv=None) -> dict:
    p = base_parser(__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=400, help="number of irregular samples")
    p.add_argument("--seconds", type=float, default=12.0, help="length of the stretch used")
    p.add_argument("--rot-sigma-deg", type=float, default=1.0)
    p.add_argument("--trans-sigma-cm", type=float, default=1.0)
    p.add_argument("--knot-spacing", type=float, default=0.2)
    args = p.parse_args(argv)
    use_compilation_cache(args)
    if args.quick:
        args.samples, args.seconds = 120, 4.0
    jax.config.update("jax_enable_x64", True)
    traj = load_tum(EMBEDDED)
    t_all = traj.timestamps - traj.timestamps[0]
    stretch = np.flatnonzero(t_all <= args.seconds)
    rng = np.random.default_rng(args.seed)
    idx = np.sort(rng.choice(stretch, size=min(args.samples, stretch.size), replace=False))
    t = t_all[idx]
    truth = traj.poses[jnp.asarray(idx)]
    sig_r, sig_t = np.deg2rad(args.rot_sigma_deg), args.trans_sigma_cm / 100
    noisy = add_noise(truth, rng, sig_r, sig_t)
    gaps = np.diff(t)
    print(
        f"{t.size} samples over {t[-1] - t[0]:.1f} s, spacing {1e3 * gaps.min():.0f}–"
        f"{1e3 * gaps.max():.0f} ms (median {1e3 * np.median(gaps):.0f} ms)"
    )

    kw = dict(rotation_sigma=sig_r, translation_sigma=sig_t, smoothness=(1e-3, 1e-2))
    solver = optx.LevenbergMarquardt(rtol=1e-9, atol=1e-9)
    reps = 0 if args.quick else 1  # quick: no second (warm) run
    (spline_o, info_o), first_o, warm_o = timed(
        lambda _: fit_bspline(t, noisy, args.knot_spacing, solver=solver, **kw), None, repeats=reps
    )

    def progress(p):  # one line, rewritten after each solver step
        print(f"\r  banded LM: step {p.step}, cost {p.cost:.9g}, step {p.step_size:.2g}", end="")

    (spline_b, info_b), first_b, warm_b = timed(
        lambda _: fit_bspline(t, noisy, args.knot_spacing, callback=progress, **kw),
        None,
        repeats=reps,
    )
    print()
    m = spline_o.n_control
    print(f"{m} control points ({6 * m} unknowns), {t.size * 6 + (m - 3) * 12} residuals")

    rows, results = [], {}
    r0, t0_, _ = rmse(noisy, truth)
    rows.append(["noisy samples", r0, t0_, "", "", ""])
    results["before"] = {"rot_rmse_deg": r0, "trans_rmse_cm": t0_}
    tj = jnp.asarray(t)
    dense = np.flatnonzero((t_all >= t[0]) & (t_all <= t[-1]))
    for name, spline, info, first, warm in (
        ("B-spline, optimistix LM", spline_o, info_o, first_o, warm_o),
        ("B-spline, banded LM (default)", spline_b, info_b, first_b, warm_b),
    ):
        r, tr, _ = rmse(spline.evaluate(tj), truth)
        rd, td, _ = rmse(spline.evaluate(jnp.asarray(t_all[dense])), traj.poses[jnp.asarray(dense)])
        rows.append(
            [
                name,
                r,
                tr,
                f"{rd:.3f} / {td:.3f}",
                f"{warm:.3g} ({first:.3g})",
                f"{int(info.num_steps)} / {float(info.cost):.6g}",
            ]
        )
        results[name] = {
            "rot_rmse_deg": r,
            "trans_rmse_cm": tr,
            "dense_rot_rmse_deg": rd,
            "dense_trans_rmse_cm": td,
            "time_s": warm,
            "cost": float(info.cost),
        }
    kernel = smoothing.gaussian_kernel(2.0, 6)
    for method in ("quaternion", "geodesic"):
        out, _, warm = timed(lambda x, m=method: _smooth(x, kernel, method=m), noisy)
        r, tr, _ = rmse(out, truth)
        rows.append([f"window σ=2 samples, {method}", r, tr, "", warm, ""])
        results[method] = {"rot_rmse_deg": r, "trans_rmse_cm": tr, "time_s": warm}
    print_table(
        "Error against the ground truth (RMSE at the samples; 'dense' = on all 100 Hz poses)",
        [
            "method",
            "rotation [deg]",
            "translation [cm]",
            "dense rot [deg] / trans [cm]",
            "time [s] (first call)",
            "steps / final cost",
        ],
        rows,
    )

    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.4))
    td_ = t_all[dense]
    pos = np.asarray(spline_b.evaluate(jnp.asarray(td_)).translation)
    ax1.plot(t, np.asarray(noisy.translation)[:, 0], ".", ms=3, color="0.6", label="noisy samples")
    ax1.plot(td_, np.asarray(traj.poses.translation)[dense, 0], "k-", lw=1, label="ground truth")
    ax1.plot(td_, pos[:, 0], "-", lw=1.2, label="fitted B-spline")
    ax1.set(xlabel="time [s]", ylabel="x [m]", title="Position x")
    ax1.legend(fontsize=8)
    omega = np.rad2deg(
        np.linalg.norm(np.asarray(spline_b.angular_velocity(jnp.asarray(td_))), axis=-1)
    )
    ax2.plot(td_, omega, lw=1, label="B-spline |ω|")
    ax2.set(
        xlabel="time [s]", ylabel="angular speed [deg/s]", title="Body angular speed of the fit"
    )
    ax2.legend(fontsize=8)
    fig.tight_layout()
    results["figure"] = save_figure(fig, args.out, "fit_spline.png")
    return results


if __name__ == "__main__":
    sys.exit(run(main, sys.argv[1:]))
