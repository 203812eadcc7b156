"""Benchmark: rotation averages and trajectory smoothing (smoothing/), one run, CPU.

Part 1, averages of one set of N rotations (N = 100 and 10⁴; float32 and float64; RMS
spread 0.3 rad): quaternion, chordal, geodesic (the default Newton solver, and optimistix
Gauss-Newton on the structured 3-residual problem for comparison), robust (Huber IRLS),
Manton's fixed point, and scipy's ``Rotation.mean`` (Markley; float64 only). Every jax
function is jit-compiled and timed after a warm-up call, all methods in turn in every
round, best of the rounds (`best_times`); the geodesic/chordal ratio is taken within the
same run.

Part 2, smoothing one trajectory of T = 10⁵ poses with the 5-tap binomial kernel, mode
"nearest": time per method, and the ratio against a straightforward scipy loop (one
``Rotation.mean(weights=...)`` per window). With ``--quick`` the scipy loop runs over the
first 5 000 windows only and is scaled to T (it is linear in T); the jax methods always
run on the full trajectory.

Part 3, the time-aware path (``smooth(..., times=, sigma=)``) on the same trajectory at
100 Hz with jittered timestamps and σ for 5-sample windows, against the kernel path of
the same width (same run), and ``select_sigma`` on T = 3000 poses: its first call
(compilation included, in this process) and a warm call.

Run:  python examples/benchmarks/bench_smoothing.py [--quick] [--part means|smooth|time]

The load average is printed before and after (timings on a loaded machine are noisy).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from scipy.spatial.transform import Rotation

import lie
import smoothing

jax.config.update("jax_enable_x64", True)


def timeit(fn, *args, repeats=10, budget=2.0):
    """Median wall time (s) of fn(*args) after one warm-up call."""
    jax.block_until_ready(fn(*args))
    times = []
    start = time.perf_counter()
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
        if time.perf_counter() - start > budget:
            break
    return float(np.median(times))


def best_times(fns: dict, *args, repeats=10, sample=2e-3):
    """Best per-call time (s) of each fn(*args) over `repeats` samples, the functions taken
    in turn in every round (so slow phases of the machine hit all of them alike). A sample
    is the mean of enough back-to-back calls to take about `sample` seconds: for calls of
    tens of microseconds the best sample is the least noisy estimate of their cost."""
    number = {}
    for name, fn in fns.items():
        jax.block_until_ready(fn(*args))
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        number[name] = max(1, int(sample / max(time.perf_counter() - t0, 1e-7)))
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(number[name]):
                out = fn(*args)
            jax.block_until_ready(out)
            best[name] = min(best[name], (time.perf_counter() - t0) / number[name])
    return best


def sample_set(n, spread, seed=0):
    rng = np.random.default_rng(seed)
    omega = spread / np.sqrt(3.0) * rng.standard_normal((n, 3))
    centre = Rotation.random(random_state=seed)
    return centre * Rotation.from_rotvec(omega)


def to_so3(rot: Rotation, dtype) -> lie.SO3:
    return lie.SO3(jnp.asarray(np.roll(rot.as_quat(), 1, axis=-1), dtype))


def wxyz(x):
    return x.wxyz


def bench_means(sizes, repeats, options=None):
    """Times of jitted calls; `options`: the outer jit's compiler options (None: XLA's)."""

    def jit(f):
        return jax.jit(f, compiler_options=options or None)

    def gauss_newton(r):  # the previous default solver (float64 tolerances: optimistix's)
        tol = np.float64(lie.tolerance(r.dtype, "solve"))
        return smoothing.geodesic_mean(r, solver=optx.GaussNewton(rtol=tol, atol=tol))

    fns = {
        "quaternion": jit(lambda r: wxyz(smoothing.quaternion_mean(r))),
        "chordal": jit(lambda r: wxyz(smoothing.chordal_mean(r))),
        "geodesic (Newton, default)": jit(lambda r: wxyz(smoothing.geodesic_mean(r))),
        "geodesic (optimistix GN)": jit(lambda r: wxyz(gauss_newton(r))),
        "robust (Huber IRLS)": jit(lambda r: wxyz(smoothing.robust_mean(r))),
        "Manton iteration": jit(lambda r: wxyz(smoothing.manton_mean(r))),
    }
    rows = []
    for n in sizes:
        rot = sample_set(n, 0.3)
        for dtype in (jnp.float32, jnp.float64):
            r = to_so3(rot, dtype)
            timed = dict(fns)
            if dtype == jnp.float64:
                timed["scipy Rotation.mean"] = lambda _, rot=rot: rot.mean()
            times = best_times(timed, r, repeats=repeats)
            _, info = smoothing.geodesic_mean(r, return_info=True)
            tol = np.float64(lie.tolerance(r.dtype, "solve"))
            _, gn_info = smoothing.geodesic_mean(
                r, solver=optx.GaussNewton(rtol=tol, atol=tol), return_info=True
            )
            steps = (int(info["num_steps"]), int(gn_info["num_steps"]))
            rows.append((n, jnp.dtype(dtype).name, times, steps))
    return rows


def print_means(rows, label=""):
    names = list(rows[0][2]) + (["scipy Rotation.mean"] if "scipy" not in rows[0][2] else [])
    names = list(dict.fromkeys(names))
    print(
        f"\n### Averages of N rotations (RMS spread 0.3 rad), µs per call (best of the rounds){label}\n"
    )
    head = (
        "| N | dtype | "
        + " | ".join(names)
        + " | geodesic / chordal | chordal / scipy | Newton passes | GN steps |"
    )
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for n, dtype, times, (newton, gn) in rows:
        cells = [f"{1e6 * times[k]:.0f}" if k in times else "–" for k in names]
        ratio = times["geodesic (Newton, default)"] / times["chordal"]
        scipy = times.get("scipy Rotation.mean")
        vs_scipy = f"{times['chordal'] / scipy:.2f}×" if scipy else "–"
        print(
            f"| {n} | {dtype} | "
            + " | ".join(cells)
            + f" | {ratio:.1f}× | {vs_scipy} | {newton} | {gn} |"
        )


def scipy_smooth_loop(quat_xyzw, kernel, count):
    """The straightforward reference: one Rotation.mean per window (mode "nearest")."""
    t_len, h = len(quat_xyzw), len(kernel) // 2
    rots = Rotation.from_quat(quat_xyzw)
    out = []
    for t in range(count):
        idx = np.clip(np.arange(t - h, t + h + 1), 0, t_len - 1)
        out.append(rots[idx].mean(weights=kernel).as_quat())
    return np.array(out)


def bench_smoothing(t_len, quick, repeats):
    rng = np.random.default_rng(1)
    walk = np.cumsum(0.01 * rng.standard_normal((t_len, 3)), axis=0)
    noisy = Rotation.from_rotvec(walk) * Rotation.from_rotvec(
        0.02 * rng.standard_normal((t_len, 3))
    )
    kernel = np.asarray(smoothing.binomial_kernel(5))
    rows = []
    count = 5000 if quick else t_len
    t0 = time.perf_counter()
    scipy_smooth_loop(noisy.as_quat(), kernel, count)
    t_scipy = (time.perf_counter() - t0) * t_len / count
    for dtype in (jnp.float32, jnp.float64):
        r = to_so3(noisy, dtype)
        k = jnp.asarray(kernel, dtype)
        for method in ("quaternion", "chordal", "geodesic", "robust"):
            f = jax.jit(lambda x, k=k, m=method: smoothing.smooth(x, k, method=m).wxyz)
            reps = repeats if method in ("quaternion", "chordal") else 3
            rows.append((jnp.dtype(dtype).name, method, timeit(f, r, repeats=reps)))
    return rows, t_scipy, count


def print_smoothing(rows, t_scipy, t_len, count):
    print(f"\n### Smoothing T = {t_len} poses, 5-tap binomial kernel, mode 'nearest'\n")
    scaled = "" if count == t_len else f" (timed on {count} windows, scaled to T)"
    print(f"scipy loop (one Rotation.mean per window): {t_scipy:.2f} s{scaled}\n")
    print("| dtype | method | time (ms) | speed-up vs scipy loop |")
    print("|---|---|---|---|")
    for dtype, method, t in rows:
        print(f"| {dtype} | {method} | {1e3 * t:.1f} | {t_scipy / t:.0f}× |")


def bench_time(t_len, repeats):
    """(rows, selection timings): the time-aware path against the kernel path."""
    rng = np.random.default_rng(2)
    walk = np.cumsum(0.01 * rng.standard_normal((t_len, 3)), axis=0)
    rot = Rotation.from_rotvec(walk) * Rotation.from_rotvec(0.02 * rng.standard_normal((t_len, 3)))
    times = 1.7e9 + 0.01 * (np.arange(t_len) + 0.1 * rng.random(t_len))
    sigma = 0.01 * 2 / 3  # radius 3σ = 2 steps: 5-sample windows
    kernel = np.exp(-0.5 * (np.arange(-2, 3) * 0.01 / sigma) ** 2)
    rows = []
    for dtype in (jnp.float32, jnp.float64):
        r = to_so3(rot, dtype)
        k = jnp.asarray(kernel, dtype)
        for method in ("quaternion", "chordal", "geodesic"):
            reps = repeats if method != "geodesic" else 3
            f_k = jax.jit(lambda x, k=k, m=method: smoothing.smooth(x, k, method=m).wxyz)
            t_k = timeit(f_k, r, repeats=reps)
            try:
                t_t = timeit(
                    lambda x, m=method: (
                        smoothing.smooth(x, times=times, sigma=sigma, method=m).wxyz
                    ),
                    r,
                    repeats=reps,
                )
            except ValueError as e:  # a refusal is reported, not hidden
                t_t = float("nan")
                print(f"{jnp.dtype(dtype).name} time-aware {method}: refused ({str(e)[:60]}…)")
            rows.append((jnp.dtype(dtype).name, method, t_k, t_t))
    n = 3000
    r = lie.SE3(to_so3(rot[:n], jnp.float64), jnp.asarray(walk[:n]))
    t0 = time.perf_counter()
    smoothing.select_sigma(r, times[:n])
    first = time.perf_counter() - t0
    warm = timeit(lambda x: smoothing.select_sigma(x, times[:n]).sigma_rotation, r, repeats=repeats)
    return rows, (n, first, warm)


def print_time(rows, sel, t_len):
    print(f"\n### Time-aware smoothing, T = {t_len} at 100 Hz (jittered), 5-sample windows\n")
    print("| dtype | method | kernel path (ms) | time-aware (ms) | ratio |")
    print("|---|---|---|---|---|")
    for dtype, method, t_k, t_t in rows:
        print(f"| {dtype} | {method} | {1e3 * t_k:.1f} | {1e3 * t_t:.1f} | {t_t / t_k:.2f}× |")
    n, first, warm = sel
    print(
        f"\nselect_sigma, T = {n} SE3 poses, 14 candidates: first call {first:.2f} s "
        f"(compilation included), warm {1e3 * warm:.0f} ms"
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, short scipy loop")
    parser.add_argument("--part", choices=["all", "means", "smooth", "time"], default="all")
    args = parser.parse_args(argv)
    repeats = 5 if args.quick else 20
    print(
        f"jax {jax.__version__}, {platform.processor() or platform.machine()}, "
        f"{jax.devices()[0].platform}; one run; load average {os.getloadavg()[0]:.2f}"
    )
    t_len = 100_000
    if args.part in ("all", "means"):
        print_means(bench_means([100, 10_000], repeats), ", jitted with XLA's defaults")
        options = lie.compilation.solver_options()
        if options:
            label = f", jitted with lie.compilation.solver_options() = {options}"
            print_means(bench_means([100, 10_000], repeats, options), label)
    if args.part in ("all", "smooth"):
        rows, t_scipy, count = bench_smoothing(t_len, args.quick, repeats)
        print_smoothing(rows, t_scipy, t_len, count)
    if args.part in ("all", "time"):
        rows, sel = bench_time(t_len, repeats)
        print_time(rows, sel, t_len)
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
