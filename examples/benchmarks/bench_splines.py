"""Benchmark of the rotation interpolants in `splines` against scipy (a script, not a test).

Prints three tables:

1. evaluation throughput at 10⁶ times (rotation only, and rotation + ω + ω̇ where the
   interpolant has rates) for piecewise slerp (on `splines.slerp`, and `splines.Slerp`),
   Squad, Shoemake's Bézier spline, Park–Ravani (global) and the cumulative B-spline, next
   to scipy's `Slerp` and `RotationSpline` on the same keys and times, in the same run;
2. construction time of the global Park–Ravani spline for 10³ and 10⁵ keys (and scipy's
   RotationSpline for comparison);
3. smoothness: ∫‖ω̇‖² dt of each interpolant on the same (uniformly timed) keys, and the
   largest jump of ω at a key.

Run:  PYTHONPATH=. python examples/benchmarks/bench_splines.py [--quick]
      PYTHONPATH=. python examples/benchmarks/bench_splines.py --kinds squad bezier b-spline
      (table 1 only, for the named interpolants; --n-eval and --repeats set its size)
"""

from __future__ import annotations

import argparse
import os
import time
import unicodedata

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation, RotationSpline, Slerp

jax.config.update("jax_enable_x64", True)

import lie  # noqa: E402
import splines  # noqa: E402


def _keys(n, seed=0, uniform=False, step=0.4):
    rng = np.random.default_rng(seed)
    dt = np.ones(n) if uniform else rng.uniform(0.5, 1.5, n)
    times = np.cumsum(dt) - dt[0]
    rotvecs = np.cumsum(rng.normal(size=(n, 3)) * step, axis=0)
    return times, lie.SO3.exp(jnp.asarray(rotvecs))


def _best(f, repeats):
    """Best wall time of `repeats` calls of f (which must block until done)."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        out.append(time.perf_counter() - t0)
    return min(out)


def _piecewise_slerp(times, keys):
    """Piecewise slerp through the keys (scipy's Slerp), on top of splines.slerp."""

    def evaluate(t):
        i = jnp.clip(jnp.searchsorted(times, t, side="right") - 1, 0, times.shape[0] - 2)
        tau = (t - times[i]) / (times[i + 1] - times[i])
        return splines.slerp(keys[i], keys[i + 1], tau)

    return evaluate


KINDS = {
    "Slerp (splines.Slerp)": lambda times, keys, n: splines.Slerp(times, keys),
    "Squad": lambda times, keys, n: splines.Squad(times, keys),
    "Bézier (Shoemake)": lambda times, keys, n: splines.BezierSpline(times, keys),
    "Park–Ravani (global)": lambda times, keys, n: splines.ParkRavani(times, keys),
    "cumulative B-spline": lambda times, keys, n: splines.CumulativeBSpline(
        keys, times[0], (times[-1] - times[0]) / (n - 3)
    ),
}


def _plain(name):
    """A name in lower-case ASCII (so "bezier" selects "Bézier")."""
    return unicodedata.normalize("NFKD", name).encode("ascii", "ignore").decode().lower()


def bench_evaluation(n_keys, n_eval, repeats, kinds=None):
    times, keys = _keys(n_keys)
    t = jnp.asarray(np.sort(np.random.default_rng(1).uniform(times[0], times[-1], n_eval)))
    tj = jnp.asarray(times)
    spl = {
        name: make(times, keys, n_keys)
        for name, make in KINDS.items()
        if not kinds or any(_plain(k) in _plain(name) for k in kinds)
    }
    rows = []

    def timed(name, fn, *args):
        jf = jax.jit(fn)
        t0 = time.perf_counter()
        jax.block_until_ready(jf(*args))
        compile_s = time.perf_counter() - t0
        best = _best(lambda: jax.block_until_ready(jf(*args)), repeats)
        return best, compile_s

    if not kinds:
        slerp_eval = _piecewise_slerp(tj, keys)
        best, comp = timed("slerp", lambda tt: slerp_eval(tt).wxyz, t)
        rows.append(("piecewise slerp", best, None, comp))
    for name, s in spl.items():
        b0, c0 = timed(name, lambda sp, tt: sp.evaluate(tt).wxyz, s, t)
        b2, _ = timed(
            name,
            lambda sp, tt: (
                sp.evaluate(tt).wxyz,
                sp.angular_velocity(tt),
                sp.angular_acceleration(tt),
            ),
            s,
            t,
        )
        rows.append((name, b0, b2, c0))
    rot = Rotation.from_quat(np.asarray(keys.as_xyzw()))
    tn = np.asarray(t)
    sl = Slerp(times, rot)
    rows.append(("scipy Slerp", _best(lambda: sl(tn), max(1, repeats // 2)), None, None))
    rs = RotationSpline(times, rot)
    b0 = _best(lambda: rs(tn), max(1, repeats // 2))
    b2 = _best(lambda: (rs(tn), rs(tn, 1), rs(tn, 2)), max(1, repeats // 2))
    rows.append(("scipy RotationSpline", b0, b2, None))
    ref0, ref2 = b0, b2
    by_name = {r[0]: r for r in rows}

    print(f"\n## Evaluation: {n_keys} keys (non-uniform times), {n_eval:.0e} times, float64\n")
    print(
        "| interpolant | R(t) [ms] | M evals/s | vs RotationSpline | R, ω, ω̇ [ms] "
        "| vs RotationSpline | compile [s] |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, t0, t2, comp in rows:
        c2 = f"{1e3 * t2:.1f}" if t2 is not None else "–"
        s2 = f"{ref2 / t2:.1f}×" if t2 is not None else "–"
        cs = f"{comp:.2f}" if comp is not None else "–"
        print(
            f"| {name} | {1e3 * t0:.1f} | {n_eval / t0 / 1e6:.1f} | {ref0 / t0:.1f}× | {c2} "
            f"| {s2} | {cs} |"
        )
    print(f"\nload average: {os.getloadavg()[0]:.2f}")
    if "Park–Ravani (global)" not in by_name or "Bézier (Shoemake)" not in by_name:
        return rows
    pr, bz = by_name["Park–Ravani (global)"], by_name["Bézier (Shoemake)"]
    small = t[: max(n_eval // 100, 1000)]
    bez = spl["Bézier (Shoemake)"]
    b_small, _ = timed(
        "bz",
        lambda sp, tt: (sp.evaluate(tt).wxyz, sp.angular_velocity(tt), sp.angular_acceleration(tt)),
        bez,
        small,
    )
    p_small, _ = timed(
        "pr",
        lambda sp, tt: (sp.evaluate(tt).wxyz, sp.angular_velocity(tt), sp.angular_acceleration(tt)),
        spl["Park–Ravani (global)"],
        small,
    )
    print(
        f"\nPark–Ravani vs Shoemake's Bézier: evaluation of R(t) {bz[1] / pr[1]:.1f}× "
        f"faster; R, ω, ω̇ at {small.shape[0]} times: P–R {1e3 * p_small:.1f} ms, Bézier "
        f"{1e3 * b_small:.1f} ms ({b_small / p_small:.0f}×). (P–R: one exp per point and "
        "analytic rates; Bézier: three exps per level of de Casteljau, analytic rates.)"
    )
    return rows


def bench_construction(sizes, repeats):
    print("\n## Construction of the global Park–Ravani spline (natural ends), float64\n")
    print(
        "| keys | jitted build [ms] | first call incl. compile [s] | Newton steps "
        "| scipy RotationSpline [ms] |"
    )
    print("|---:|---:|---:|---:|---:|")
    build = jax.jit(lambda t, q: splines.ParkRavani(t, lie.SO3(q)))
    out = {}
    for n in sizes:
        times, keys = _keys(n, seed=2, step=0.3)
        tj, qj = jnp.asarray(times), keys.wxyz
        t0 = time.perf_counter()
        jax.block_until_ready(build(tj, qj))
        first = time.perf_counter() - t0
        best = _best(lambda tj=tj, qj=qj: jax.block_until_ready(build(tj, qj)), repeats)
        rot = Rotation.from_quat(np.asarray(keys.as_xyzw()))
        sc = _best(lambda times=times, rot=rot: RotationSpline(times, rot), max(1, repeats // 2))
        iters = _newton_steps(tj, qj)
        print(f"| {n:.0e} | {1e3 * best:.1f} | {first:.2f} | {iters} | {1e3 * sc:.1f} |")
        out[n] = best
    return out


def _newton_steps(times, q):
    """How many Newton steps the default global solve takes."""
    return int(splines.ParkRavani(times, lie.SO3(q)).num_steps)


def bench_smoothness(n_keys, n_samples):
    times, keys = _keys(n_keys, seed=3, uniform=True, step=0.5)
    t = np.linspace(times[0], times[-1], n_samples)
    dt = t[1] - t[0]
    tj = jnp.asarray(t)
    rows = []
    spl = {
        "Slerp (splines.Slerp)": splines.Slerp(times, keys),
        "Squad": splines.Squad(times, keys),
        "Bézier (Shoemake)": splines.BezierSpline(times, keys),
        "Park–Ravani (global, natural)": splines.ParkRavani(times, keys),
        "cumulative B-spline (keys as control points; approximating)": splines.CumulativeBSpline(
            keys, times[0], 1.0
        ),
    }
    eps = 1e-6
    tk = jnp.asarray(times[1:-1])
    for name, s in spl.items():
        lo, hi = times[0], times[-1]
        if isinstance(s, splines.CumulativeBSpline):
            lo, hi = (float(x) for x in s.time_range)
            tt = jnp.asarray(np.linspace(lo, hi, n_samples))
            knots = jnp.asarray(np.arange(lo + 1.0, hi - 0.5, 1.0))
        else:
            tt, knots = tj, tk
        acc = np.asarray(jax.jit(type(s).angular_acceleration)(s, tt))
        integral = float(np.sum(np.sum(acc * acc, axis=-1)) * (hi - lo) / (n_samples - 1))
        w_l = np.asarray(s.angular_velocity(knots - eps))
        w_r = np.asarray(s.angular_velocity(knots + eps))
        rows.append((name, integral, np.abs(w_l - w_r).max()))
    rs = RotationSpline(times, Rotation.from_quat(np.asarray(keys.as_xyzw())))
    acc = rs(t, 2)
    rows.append(
        (
            "scipy RotationSpline (clamped ends)",
            float(np.sum(acc * acc) * dt),
            np.abs(rs(times[1:-1] - eps, 1) - rs(times[1:-1] + eps, 1)).max(),
        )
    )
    print(
        f"\n## Smoothness on {n_keys} uniformly timed keys (0.5 rad steps), {n_samples} samples\n"
    )
    print("| interpolant | ∫‖ω̇‖² dt | max jump of ω at a key |")
    print("|---|---:|---:|")
    for name, integral, jump in rows:
        print(f"| {name} | {integral:.2f} | {jump:.1e} |")
    print(
        "\n(Piecewise slerp: ω̇ = 0 inside segments but ω jumps at every key, so ∫‖ω̇‖² "
        "is infinite — impulses at the keys.)"
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, a few seconds")
    parser.add_argument(
        "--kinds",
        nargs="*",
        help="evaluation table only, for the interpolants whose names contain one of these "
        "substrings (e.g. --kinds squad bezier b-spline), next to scipy",
    )
    parser.add_argument("--n-eval", type=int, help="evaluation times (default 10⁶, --quick 10⁵)")
    parser.add_argument("--repeats", type=int, help="timed calls per entry (best is printed)")
    args = parser.parse_args()
    n_eval = 10**5 if args.quick else 10**6
    if args.n_eval:
        n_eval = args.n_eval
    repeats = args.repeats or (2 if args.quick else 5)
    sizes = (10**3, 10**4) if args.quick else (10**3, 10**5)
    print(f"jax {jax.__version__}, backend {jax.default_backend()}, devices {jax.devices()}")
    if args.kinds:
        bench_evaluation(100, n_eval, repeats, args.kinds)
        return
    bench_evaluation(100, n_eval, repeats)
    bench_construction(sizes, repeats)
    bench_smoothness(20, 20001 if args.quick else 200001)


if __name__ == "__main__":
    main()
