"""Rotation splines in `splines` against scipy's `Slerp` and `RotationSpline`, in one process.

Run:  python examples/benchmarks/bench_splines.py               (10⁶ times)
      python examples/benchmarks/bench_splines.py --quick       (10⁵ times)
      python examples/benchmarks/bench_splines.py --smoothness  (∫‖ω̇‖² dt and jumps of ω)

Evaluation: 100 keys at non-uniform times, float64, R(t) and (R, ω, ω̇) at sorted random
times; construction: the jitted build of each spline from 10³ keys (the global
Park–Ravani build at 10²–10⁵ keys is bench_park_ravani.py's table). Peers: scipy's `Slerp`
for `splines.Slerp`, scipy's `RotationSpline` (a C² cubic in rotation vectors) for the
global Park–Ravani spline (C² as well), on the same keys and times. Warm times:
`_timing.WARM` (median of samples after a warm-up call). Only the public API is used.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import host_time, median_time, print_rows, row, sci

jax.config.update("jax_enable_x64", True)

import lie  # noqa: E402
import splines  # noqa: E402


def _scipy():
    try:
        from scipy.spatial.transform import Rotation, RotationSpline, Slerp
    except ImportError:
        return None
    return Rotation, RotationSpline, Slerp


def _keys(n, seed=0, uniform=False, step=0.4):
    rng = np.random.default_rng(seed)
    dt = np.ones(n) if uniform else rng.uniform(0.5, 1.5, n)
    times = np.cumsum(dt) - dt[0]
    rotvecs = np.cumsum(rng.normal(size=(n, 3)) * step, axis=0)
    return times, lie.SO3.exp(jnp.asarray(rotvecs))


def _poses(keys, seed=0):
    rng = np.random.default_rng(seed)
    return lie.SE3(keys, jnp.asarray(np.cumsum(rng.normal(size=(keys.wxyz.shape[0], 3)), 0)))


#: name -> spline from (times, SO3 keys, number of keys)
KINDS = {
    "Slerp": lambda times, keys, n: splines.Slerp(times, keys),
    "Squad": lambda times, keys, n: splines.Squad(times, keys),
    "BezierSpline": lambda times, keys, n: splines.BezierSpline(times, keys),
    "ParkRavani": lambda times, keys, n: splines.ParkRavani(times, keys),
    "CumulativeBSpline": lambda times, keys, n: splines.CumulativeBSpline(
        keys, times[0], (times[-1] - times[0]) / (n - 3)
    ),
    "SE3Spline": lambda times, keys, n: splines.SE3Spline(times, _poses(keys)),
}


def _value(x):
    return x.wxyz if isinstance(x, lie.SO3) else x.parameters()


def _evaluate(sp, t):
    return _value(sp.evaluate(t))


def _with_rates(sp, t):
    return _value(sp.evaluate(t)), sp.angular_velocity(t), sp.angular_acceleration(t)


def evaluation_rows(n_keys, n_eval, repeats):
    times, keys = _keys(n_keys)
    rng = np.random.default_rng(1)
    t = jnp.asarray(np.sort(rng.uniform(times[0], times[-1], n_eval)))
    sc = _scipy()
    peer = {}
    if sc is not None:
        Rotation, RotationSpline, Slerp = sc
        rot = Rotation.from_quat(np.array(keys.as_xyzw()))
        tn = np.array(t)
        sl, rs = Slerp(times, rot), RotationSpline(times, rot)
        reps = max(3, repeats // 2)
        peer["Slerp"] = ("scipy", host_time(lambda: sl(tn), repeats=reps), None)
        peer["ParkRavani"] = (
            "scipy",
            host_time(lambda: rs(tn), repeats=reps),
            host_time(lambda: (rs(tn), rs(tn, 1), rs(tn, 2)), repeats=reps),
        )
    out = []
    size = f"{n_keys} keys, {sci(n_eval)} times"
    for name, make in KINDS.items():
        sp = make(times, keys, n_keys)
        p_name, p0, p2 = peer.get(name, ("scipy", None, None))
        t0 = median_time(jax.jit(_evaluate), sp, t, repeats=repeats)
        out.append(row("spline_eval", f"{name}.evaluate", size, t0, {p_name: p0}))
        t2 = median_time(jax.jit(_with_rates), sp, t, repeats=repeats)
        out.append(row("spline_eval", f"{name}: R, ω, ω̇", size, t2, {p_name: p2}))
    return out


def _build(name):
    if name == "SE3Spline":
        return jax.jit(lambda t, q, x: splines.SE3Spline(t, lie.SE3(lie.SO3(wxyz=q), x)))
    if name == "CumulativeBSpline":
        return jax.jit(lambda t, q, x: splines.CumulativeBSpline(lie.SO3(wxyz=q), t[0], 1.0))
    return jax.jit(lambda t, q, x: KINDS[name](t, lie.SO3(wxyz=q), q.shape[0]))


def construction_rows(n, repeats):
    """The jitted build of each kind from n keys (ParkRavani: bench_park_ravani.py)."""
    sc = _scipy()
    times, keys = _keys(n, seed=2, step=0.3)
    tj, qj = jnp.asarray(times), keys.wxyz
    xj = _poses(keys).translation
    out = []
    for name in ("Slerp", "Squad", "BezierSpline", "SE3Spline"):
        t = median_time(_build(name), tj, qj, xj, repeats=repeats)
        p = None
        if sc is not None and name == "Slerp":
            Rotation, _, Slerp = sc
            rot = Rotation.from_quat(np.array(keys.as_xyzw()))
            p = host_time(Slerp, times, rot, repeats=max(3, repeats // 2))
        out.append(row("spline_build", name, f"{sci(n)} keys", t, {"scipy": p}))
    return out


def smoothness_rows(n_keys=20, n_samples=200_001):
    """∫‖ω̇‖² dt over the key range and the largest jump of ω at a key (uniform times)."""
    times, keys = _keys(n_keys, seed=3, uniform=True, step=0.5)
    eps = 1e-6
    out = []
    for name in ("Squad", "BezierSpline", "ParkRavani"):
        s = KINDS[name](times, keys, n_keys)
        tt = jnp.asarray(np.linspace(times[0], times[-1], n_samples))
        acc = np.asarray(jax.jit(type(s).angular_acceleration)(s, tt))
        integral = float(np.sum(acc * acc) * (times[-1] - times[0]) / (n_samples - 1))
        knots = jnp.asarray(times[1:-1])
        jump = np.abs(np.asarray(s.angular_velocity(knots - eps) - s.angular_velocity(knots + eps)))
        out.append((name, integral, float(jump.max())))
    sc = _scipy()
    if sc is not None:
        rs = sc[1](times, sc[0].from_quat(np.array(keys.as_xyzw())))
        t = np.linspace(times[0], times[-1], n_samples)
        acc = rs(t, 2)
        jump = np.abs(rs(times[1:-1] - eps, 1) - rs(times[1:-1] + eps, 1)).max()
        out.append(("scipy RotationSpline", float(np.sum(acc * acc) * (t[1] - t[0])), jump))
    return out


def rows(quick: bool = False) -> list[dict]:
    repeats = 5 if quick else 7
    n_eval = 10**5 if quick else 10**6
    return evaluation_rows(100, n_eval, repeats) + construction_rows(1000, repeats)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, few repeats")
    parser.add_argument("--smoothness", action="store_true", help="the smoothness table only")
    args = parser.parse_args(argv)
    if args.smoothness:
        print("| interpolant | ∫‖ω̇‖² dt | largest jump of ω at a key |\n|---|---:|---:|")
        for name, integral, jump in smoothness_rows():
            print(f"| {name} | {integral:.2f} | {jump:.1e} |")
        return
    print_rows(rows(args.quick))


if __name__ == "__main__":
    main()
