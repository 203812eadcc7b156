"""Construction of the global Park–Ravani spline (damped Newton) against scipy's
RotationSpline (a script, not a test).

For 10², 10³, 10⁴ and 10⁵ keys (random axes, steps uniform in [0.3, 1.0] rad, times
spaced uniformly in [0.5, 1.5] s, float64) prints: the warm jitted build (`_timing.WARM`:
median of samples after a warm-up call), scipy's RotationSpline build on the same keys, and the
Newton iterations. (--roots uses the solver's private functions.)

With --family: the Newton steps on the reference family instead (40 keys, random axes,
key steps uniform in [lo, hi] rad, spacings log-uniform over [1, ratio] s; 48 sequences
per row, float64 and float32): median, 90th percentile and largest step count, and how many
sequences converged.

With --roots: on the uneven rows of the family, how many sequences the solver puts on the
reference root of the C² equations, and how many a slightly different line search puts
there. On very uneven spacing the equations have several roots near each other, and which
one a damped Newton iteration reaches depends on its path. The reference is the root
continued from the small-rotation limit: the solutions for key steps s·r_i, s = 1/200,
2/200, …, 1, each from the previous one times the ratio of the s values (ten full Newton
steps per stage; at s = 1 the last update is below 1e-10; it uses splines._park_ravani_solve's
and splines._banded's internal functions). A solution is on it when its knot velocities agree with it to 1e-8
relative to the largest one. The third column shows how much the path of the damped
iteration decides which root it reaches.

With --random N: N batches of 6 random sequences per dtype (3–100 keys, key steps
uniform in a random sub-interval of [0, π − 10⁻⁶] rad, spacings log-uniform over a random
ratio up to 10⁸ (10³ in float32), natural ends or, for about a third, clamped ends with
random velocities): how many converged, and the median, 99th percentile and largest
number of Newton steps. A robustness sweep (seeded, so reproducible).

Run:  PYTHONPATH=. python examples/benchmarks/bench_park_ravani.py [--quick] [--family] [--roots]
      [--random N]
"""

from __future__ import annotations

import argparse
import os

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation, RotationSpline

jax.config.update("jax_enable_x64", True)

import sys  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import host_time, median_time, print_rows, row, sci  # noqa: E402

import lie  # noqa: E402
import splines  # noqa: E402


def _internals():
    """The solver's private modules (only --roots uses them; imported here so that the
    default table runs on any source tree)."""
    from splines import _banded, _park_ravani_solve

    return _banded, _park_ravani_solve


def _keys(n, seed=0):
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(n - 1, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    rel = Rotation.from_rotvec(axes * rng.uniform(0.3, 1.0, (n - 1, 1)))
    q = np.empty((n, 4))
    cur = Rotation.identity()
    q[0] = cur.as_quat()
    for i in range(n - 1):
        cur = cur * rel[i]
        q[i + 1] = cur.as_quat()
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5, 1.5, n - 1))])
    return times, Rotation.from_quat(q)


def _family(batch, n, lo, hi, ratio, seed):
    """Keys with random axes and steps in [lo, hi] rad; spacings log-uniform in [1, ratio]."""
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(batch, n - 1, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    steps = (axes * rng.uniform(lo, hi, (batch, n - 1, 1))).reshape(-1, 3)
    rel = Rotation.from_rotvec(steps)
    q = np.empty((batch, n, 4))
    for b in range(batch):
        cur = Rotation.identity()
        q[b, 0] = cur.as_quat()
        for i in range(n - 1):
            cur = cur * rel[b * (n - 1) + i]
            q[b, i + 1] = cur.as_quat()
    h = np.exp(rng.uniform(0.0, np.log(ratio), (batch, n - 1)))
    times = np.concatenate([np.zeros((batch, 1)), np.cumsum(h, axis=-1)], axis=-1)
    return times, np.roll(q, 1, axis=-1)


def _family_table():
    rows = [
        (1.0, 0.3, 3.0),
        (1.0, 3.1, 3.1),
        (1.0, np.pi - 1e-6, np.pi - 1e-6),
        (1e3, 0.3, 3.0),
        (1e6, 0.3, 3.0),
        (1e2, 2.5, 3.1),
        (1e6, 3.0, 3.14),
    ]
    print(
        "\n| dtype | spacing ratio | key steps [rad] | sequences | converged | median | p90 | max |"
    )
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    for dtype in (np.float64, np.float32):
        for ratio, lo, hi in rows:
            if dtype == np.float32 and ratio > 1e3:
                continue  # float32 offsets cannot keep 1 s spacings over ~1e7 s (refused)
            steps, ok = [], 0
            for seed in range(8):
                times, q = _family(6, 40, lo, hi, ratio, seed)
                s = splines.ParkRavani(times, lie.SO3(wxyz=jnp.asarray(q, dtype)))
                steps += np.asarray(s.num_steps).tolist()
                ok += int(np.sum(np.asarray(s.converged)))
            st = np.asarray(steps)
            print(
                f"| {np.dtype(dtype).name} | {ratio:.0e} | {lo:.4g}–{hi:.4g} | {st.size} | {ok} "
                f"| {np.median(st):.0f} | {np.percentile(st, 90):.0f} | {st.max()} |",
                flush=True,
            )


@jax.jit
def _continuation_stage(t, q, s, w):
    """Full Newton steps on the problem with key steps s·r_i from w; (ω, largest update)."""
    _banded, _pr = _internals()
    sys = _pr._system(s * lie.quaternion.log_relative(q[:-1], q[1:]), t, None)

    def step(_, w):
        return w + _banded.block_solve(*_pr._jacobian(w, sys), -_pr._residual(w, sys))

    w = jax.lax.fori_loop(0, 10, step, w)
    update = _banded.block_solve(*_pr._jacobian(w, sys), -_pr._residual(w, sys))
    return w, jnp.max(jnp.max(jnp.abs(update), axis=-1) / _pr._scale(w, sys))


_stages = jax.jit(jax.vmap(_continuation_stage, in_axes=(0, 0, None, 0)))


def _reference_roots(times, q, stages=200):
    """Knot velocities continued in s from the small-rotation limit, (batch, N, 3), and the
    largest relative Newton update left at s = 1."""
    h = jnp.diff(jnp.asarray(times), axis=-1)
    qj = jnp.asarray(q)
    w = jnp.zeros((*qj.shape[:-1], 3), qj.dtype)
    for j in range(1, stages + 1):
        w = w * (j / (j - 1)) if j > 1 else w
        w, update = _stages(h, qj, j / stages, w)
    return np.asarray(w), float(jnp.max(update))


def _roots_table():
    _, _pr = _internals()
    rows = [(1e3, 0.3, 3.0), (1e6, 0.3, 3.0)]
    grid = tuple(float(x) for x in np.geomspace(1e-6, 1.0, 128))
    print(
        "\n| spacing ratio | key steps [rad] | sequences | on the reference root "
        "| same with a 128-point line-search grid |"
    )
    print("|---:|---|---:|---:|---:|")
    for ratio, lo, hi in rows:
        on, on_grid, total = 0, 0, 0
        for seed in range(8):
            times, q = _family(6, 40, lo, hi, ratio, seed)
            ref, worst = _reference_roots(times, q)
            assert worst <= 1e-10, worst
            args = (jnp.asarray(times), jnp.asarray(q), None)
            w = np.asarray(splines.park_ravani.park_ravani_coefficients(*args)[3])
            saved = _pr._ALPHAS
            _pr._ALPHAS = grid
            try:
                w_grid = np.asarray(jax.jit(splines.park_ravani.park_ravani_coefficients)(*args)[3])
            finally:
                _pr._ALPHAS = saved
            size = np.max(np.abs(ref), axis=(-2, -1))
            on += int(np.sum(np.max(np.abs(w - ref), axis=(-2, -1)) <= 1e-8 * size))
            on_grid += int(np.sum(np.max(np.abs(w_grid - ref), axis=(-2, -1)) <= 1e-8 * size))
            total += len(q)
        print(f"| {ratio:.0e} | {lo:.4g}–{hi:.4g} | {total} | {on} | {on_grid} |", flush=True)


def _random_table(batches):
    print("\n| dtype | sequences | converged | median | p99 | max |")
    print("|---|---:|---:|---:|---:|---:|")
    build = jax.jit(splines.park_ravani.park_ravani_coefficients)
    for dtype in (np.float64, np.float32):
        rng = np.random.default_rng(2026)
        steps, ok = [], 0
        for _ in range(batches):
            n = int(rng.choice([3, 4, 6, 12, 40, 100]))
            ratio = float(10 ** rng.uniform(0, 8 if dtype == np.float64 else 3))
            lo = rng.uniform(0.0, 3.1)
            hi = min(np.pi - 1e-6, lo + rng.uniform(0, 1.0))
            times, q = _family(6, n, lo, hi, ratio, int(rng.integers(1 << 30)))
            ends = None
            if rng.uniform() < 0.3:
                speed = float(rng.choice([0.01, 1.0, 100.0])) / np.mean(np.diff(times[0]))
                ends = jnp.asarray(rng.normal(size=(2, 3)) * speed, dtype)
            for b in range(len(q)):
                info = build(jnp.asarray(times[b], dtype), jnp.asarray(q[b], dtype), ends)[4]
                steps.append(int(info[0]))
                ok += int(info[1])
        st = np.asarray(steps)
        print(
            f"| {np.dtype(dtype).name} | {st.size} | {ok} | {np.median(st):.0f} "
            f"| {np.percentile(st, 99):.0f} | {st.max()} |",
            flush=True,
        )


def rows(quick: bool = False, repeats: int = 5) -> list[dict]:
    """The jitted build of the global spline against scipy's RotationSpline (float64)."""
    sizes = (100, 1000) if quick else (100, 1000, 10_000, 100_000)
    build = jax.jit(lambda t, q: splines.ParkRavani(t, lie.SO3(wxyz=q)))
    out = []
    for n in sizes:
        times, rot = _keys(n)
        q = jnp.asarray(np.roll(rot.as_quat(), 1, axis=-1))
        tj = jnp.asarray(times)
        warm = median_time(build, tj, q, repeats=repeats)
        ref = host_time(RotationSpline, times, rot, repeats=max(3, repeats // 2))
        steps = int(build(tj, q).num_steps)
        extra = {"Newton steps": steps}
        out.append(
            row("spline_build", "ParkRavani", f"{sci(n)} keys", warm, {"scipy": ref}, **extra)
        )
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="10² and 10³ keys only")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--family", action="store_true", help="steps on the reference family")
    parser.add_argument("--roots", action="store_true", help="which root the solver reaches")
    parser.add_argument("--random", type=int, default=0, help="random sequences (batches of 6)")
    args = parser.parse_args()
    if args.random:
        print(f"load average before: {os.getloadavg()}")
        _random_table(args.random)
        print(f"\nload average after: {os.getloadavg()}")
        return
    if args.roots:
        print(f"load average before: {os.getloadavg()}")
        _roots_table()
        print(f"\nload average after: {os.getloadavg()}")
        return
    if args.family:
        print(f"load average before: {os.getloadavg()}")
        _family_table()
        print(f"\nload average after: {os.getloadavg()}")
        return
    print_rows(rows(args.quick, args.repeats))


if __name__ == "__main__":
    main()
