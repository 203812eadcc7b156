"""Continuous-time SE(3) trajectory optimisation with optax on the groups (`lie.manifold`).

    python examples/optimise_trajectory.py [--seeds 4] [--seconds 10] [--steps 1000]
                                           [--keep 0.3] [--outliers 0.05] [--quick] [--out out/]

Takes a stretch of the embedded TUM fr1/xyz ground truth (100 Hz), keeps a random subset
of the poses (irregular spacing), jitters their time stamps by up to ±3 ms, adds pose noise
(σ_R per axis, σ_t per coordinate) and replaces a fraction of the samples by outliers (15×
the noise). The same sample times are used for every noise seed, so the fits of all seeds
run as one `vmap`ped, jit-compiled optax loop:

- the unknowns are the control points of a cumulative cubic B-spline on SE(3)
  (`splines.CumulativeBSpline`), an `SE3` pytree; the gradient is taken in the tangent
  space (`lie.manifold.value_and_grad`) and each Adam step is applied with
  `lie.manifold.rplus`, which keeps every control point on the group;
- the loss is robust: a Huber function of each sample's normalised rotation and position
  residual norms (quadratic up to 2σ, linear beyond), plus the smoothness prior
  λ_α ∫‖α‖² + λ_a ∫‖a‖² of `splines.fit_bspline` (two-point Gauss–Legendre quadrature
  per knot interval).

`splines.fit_bspline` (least squares, Levenberg–Marquardt) fits the same spline to the same
samples for comparison; outside --quick the same Adam loop on the squared loss
(fit_bspline's own objective) shows that the robust loss, not the optimiser, makes the
difference (in 1000 steps Adam does not reach fit_bspline's optimum to high accuracy on
this ill-conditioned problem: the "LS cost" column says how close). The table reports
errors against the ground truth, at the sample times and on all 100 Hz poses of the
stretch ("dense"), averaged over the seeds; how far each result's least-squares cost
(fit_bspline's objective) is above fit_bspline's, relative, mean over the seeds; and the
times (all seeds; each optax loop is one compiled call: warm time, first call in
parentheses; fit_bspline: one call per seed, its compilation included).
"""

from __future__ import annotations

import math
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import (
    EMBEDDED,
    add_noise,
    base_parser,
    print_table,
    pyplot,
    rmse,
    run,
    save_figure,
    use_compilation_cache,
)

import lie
import splines
from lie.io import load_tum

# fit_bspline's quadrature: two Gauss–Legendre nodes per knot interval, weights dt/2.
_GL_NODES = (0.5 - 0.5 / math.sqrt(3.0), 0.5 + 0.5 / math.sqrt(3.0))
HUBER = 2.0  # in units of σ


def huber(e2, k):
    """Huber's ρ of the residual norm e, from e²: e² for e ≤ k, 2k e − k² beyond."""
    big = e2 > k * k
    # Double where: √ is not differentiable at 0, where the quadratic branch is used.
    e = jnp.sqrt(jnp.where(big, e2, 1.0))
    return jnp.where(big, 2.0 * k * e - k * k, e2)


def make_objective(t, dt, m, sigma_r, sigma_t, smoothness, robust):
    """The cost of control points (an SE3 of batch (m,)) given noisy poses at times t."""
    s = ((np.arange(m - 3)[:, None] + np.asarray(_GL_NODES)[None]) * dt).ravel()
    t, s = jnp.asarray(t), jnp.asarray(s)
    weight = 0.5 * dt

    def cost(control, poses):
        spline = splines.CumulativeBSpline(control, 0.0, dt)
        fitted = spline.evaluate(t)
        e_rot = jnp.sum(lie.rminus(poses.rotation, fitted.rotation) ** 2, axis=-1) / sigma_r**2
        e_pos = jnp.sum((fitted.translation - poses.translation) ** 2, axis=-1) / sigma_t**2
        if robust:
            e_rot, e_pos = huber(e_rot, HUBER), huber(e_pos, HUBER)
        alpha = spline.angular_acceleration(s)
        acc = spline.linear_acceleration(s)
        prior = smoothness[0] * jnp.sum(alpha**2) + smoothness[1] * jnp.sum(acc**2)
        return jnp.sum(e_rot) + jnp.sum(e_pos) + weight * prior

    return cost


def adam_fit(cost, steps, learning_rate):
    """control (M,), poses (N,) → (fitted control, cost per step): one compiled scan."""
    import optax

    schedule = optax.exponential_decay(learning_rate, steps, 1e-3)
    opt = optax.adam(schedule)

    def fit(control, poses):
        def step(carry, _):
            params, state = carry
            value, grads = lie.manifold.value_and_grad(cost)(params, poses)
            updates, state = opt.update(grads, state)
            return (lie.manifold.rplus(params, updates), state), value

        state = opt.init(lie.manifold.zero_tangents(control))
        (control, _), values = jax.lax.scan(step, (control, state), None, length=steps)
        return control, values

    return fit


def make_samples(traj, args, rng):
    """Sample indices into the trajectory, their (jittered, re-referenced) times."""
    t_all = traj.timestamps - traj.timestamps[0]
    stretch = np.flatnonzero(t_all <= args.seconds)
    n = max(8, round(args.keep * stretch.size))
    idx = np.sort(rng.choice(stretch, size=n, replace=False))
    jitter = rng.uniform(-0.003, 0.003, size=n)  # < half the 10 ms spacing: order is kept
    t = t_all[idx] + jitter
    return idx, t - t[0], t_all - t[0]


def main(argv=None) -> dict:
    p = base_parser(__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=4, help="noise seeds, fitted in one vmap")
    p.add_argument("--seconds", type=float, default=10.0, help="length of the stretch used")
    p.add_argument("--keep", type=float, default=0.3, help="fraction of the 100 Hz poses kept")
    p.add_argument("--outliers", type=float, default=0.05, help="fraction of outlier samples")
    p.add_argument("--steps", type=int, default=1000, help="Adam steps")
    p.add_argument("--learning-rate", type=float, default=1e-2)
    p.add_argument("--rot-sigma-deg", type=float, default=1.0)
    p.add_argument("--trans-sigma-cm", type=float, default=1.0)
    p.add_argument("--knot-spacing", type=float, default=0.2)
    args = p.parse_args(argv)
    use_compilation_cache(args)
    if args.quick:
        args.seeds, args.seconds, args.steps = 3, 4.0, 600
    try:
        import optax  # noqa: F401  (the examples extra)
    except ImportError:
        raise SystemExit("this example needs optax: pip install optax") from None
    jax.config.update("jax_enable_x64", True)

    traj = load_tum(EMBEDDED)
    rng = np.random.default_rng(args.seed)
    idx, t, t_all = make_samples(traj, args, rng)
    truth = traj.poses[jnp.asarray(idx)]
    sig_r, sig_t = np.deg2rad(args.rot_sigma_deg), args.trans_sigma_cm / 100
    n = t.size
    outlier = rng.uniform(size=(args.seeds, n)) < args.outliers
    noisy_list = []
    for s in range(args.seeds):
        normal = add_noise(truth, rng, sig_r, sig_t)
        wild = add_noise(truth, rng, 15 * sig_r, 15 * sig_t)
        noisy_list.append(
            jax.tree_util.tree_map(
                lambda a, b, o=outlier[s]: jnp.where(o[:, None], b, a), normal, wild
            )
        )
    noisy = lie.stack(noisy_list)  # batch (seeds, N)
    dt = args.knot_spacing
    m = math.ceil(t[-1] / dt * (1 + 1e-9)) + 3
    gaps = np.diff(t)
    print(
        f"{n} samples over {t[-1]:.1f} s (spacing {1e3 * gaps.min():.0f}–{1e3 * gaps.max():.0f}"
        f" ms), {int(outlier.sum())} outliers in {args.seeds} seeds; {m} control points"
    )

    smoothness = (1e-3, 1e-2)
    kw = dict(rotation_sigma=sig_r, translation_sigma=sig_t, smoothness=smoothness)
    # fit_bspline's initial guess: the sample nearest to each control point's centre.
    nearest = np.clip(np.searchsorted(t, (np.arange(m) - 1.0) * dt), 0, n - 1)
    init = noisy[:, jnp.asarray(nearest)]
    ls_cost = jax.jit(jax.vmap(make_objective(t, dt, m, sig_r, sig_t, smoothness, False)))

    results, rows, fits = {}, [], {}
    t0 = time.perf_counter()
    bsplines = [splines.fit_bspline(t, noisy[s], dt, **kw) for s in range(args.seeds)]
    # One solve per seed (one compilation, shared): the total, compilation included.
    fits["fit_bspline (least squares)"] = (
        lie.stack([b.control for b, _ in bsplines]),
        time.perf_counter() - t0,
        float("nan"),
    )
    methods = [("optax Adam, Huber loss", True)]
    if not args.quick:  # the same optimiser on fit_bspline's own (non-robust) objective
        methods.append(("optax Adam, squared loss", False))
    for name, robust in methods:
        cost = make_objective(t, dt, m, sig_r, sig_t, smoothness, robust)
        fit = jax.jit(jax.vmap(adam_fit(cost, args.steps, args.learning_rate)))
        t0 = time.perf_counter()
        control, values = jax.block_until_ready(fit(init, noisy))
        # Convergence: the relative change of the loss over the last tenth of the steps.
        tail = np.asarray(values[:, -max(1, args.steps // 10) :])
        results[f"{name} last change"] = float(np.max((tail[:, 0] - tail[:, -1]) / tail[:, -1]))
        first = time.perf_counter() - t0
        warm = float("nan")
        if not args.quick:
            t0 = time.perf_counter()
            jax.block_until_ready(fit(init, noisy))
            warm = time.perf_counter() - t0
        norms = np.linalg.norm(np.asarray(control.rotation.wxyz), axis=-1)
        results[f"{name} unit error"] = float(np.max(np.abs(norms - 1.0)))
        fits[name] = (control, first, warm)

    dense = np.flatnonzero((t_all >= 0) & (t_all <= t[-1]))
    r0, p0, _ = rmse(noisy, truth.broadcast_to(noisy.batch_shape))
    results["before"] = {"rot_rmse_deg": r0, "trans_rmse_cm": p0}
    rows.append(["noisy samples", r0, p0, "", "", ""])
    evaluate = jax.jit(
        jax.vmap(lambda c, times: splines.CumulativeBSpline(c, 0.0, dt).evaluate(times), (0, None))
    )
    dense_truth = traj.poses[jnp.asarray(dense)]
    reference = None  # fit_bspline's least-squares cost, per seed (its rows come first)
    for name, (control, first, warm) in fits.items():
        r, tr, _ = rmse(evaluate(control, jnp.asarray(t)), truth.broadcast_to(noisy.batch_shape))
        dense_fit = evaluate(control, jnp.asarray(t_all[dense]))
        rd, td, _ = rmse(dense_fit, dense_truth.broadcast_to(dense_fit.batch_shape))
        c = np.asarray(ls_cost(control, noisy))
        if reference is None:
            reference = c
        c = float(np.mean(c / reference - 1.0))
        time_text = f"{first:.3g}" if math.isnan(warm) else f"{warm:.3g} ({first:.3g})"
        rows.append([name, r, tr, f"{rd:.3f} / {td:.3f}", c, time_text])
        results[name] = {
            "rot_rmse_deg": r,
            "trans_rmse_cm": tr,
            "dense_rot_rmse_deg": rd,
            "dense_trans_rmse_cm": td,
            "ls_cost_excess": c,
        }
    print_table(
        f"Errors against the ground truth, mean over {args.seeds} seeds (RMSE at the samples; "
        "'dense' = on all 100 Hz poses)",
        [
            "method",
            "rotation [deg]",
            "translation [cm]",
            "dense rot [deg] / trans [cm]",
            "LS cost / fit_bspline's − 1",
            "time [s] (first call)",
        ],
        rows,
    )
    for name, _ in methods:
        print(
            f"{name}: max |‖q‖ − 1| over all control points "
            f"{results[name + ' unit error']:.1e}; loss change over the last tenth of the "
            f"steps {results[name + ' last change']:.1e} (relative)"
        )

    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.4))
    td_ = t_all[dense]
    x_noisy = np.asarray(noisy.translation[0, :, 0])
    ax1.plot(t, x_noisy, ".", ms=3, color="0.6", label="noisy samples (seed 0)")
    ax1.plot(t[outlier[0]], x_noisy[outlier[0]], "x", ms=5, color="r", label="outliers")
    ax1.plot(td_, np.asarray(dense_truth.translation[:, 0]), "k-", lw=1, label="ground truth")
    for name in ("fit_bspline (least squares)", "optax Adam, Huber loss"):
        pos = np.asarray(evaluate(fits[name][0][:1], jnp.asarray(td_)).translation[0])
        ax1.plot(td_, pos[:, 0], "-", lw=1.2, label=name)
        rot_err, _, per_pose = rmse(evaluate(fits[name][0][:1], jnp.asarray(td_))[0], dense_truth)
        ax2.plot(td_, per_pose, lw=1, label=f"{name} (RMSE {rot_err:.2f}°)")
    ax1.set(xlabel="time [s]", ylabel="x [m]", title="Position x (seed 0)")
    ax1.legend(fontsize=8)
    ax2.set(xlabel="time [s]", ylabel="rotation error [deg]", title="Rotation error (seed 0)")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    results["figure"] = save_figure(fig, args.out, "optimise_trajectory.png")
    return results


if __name__ == "__main__":
    sys.exit(run(main, sys.argv[1:]))
