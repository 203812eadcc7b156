"""Rotation averages and trajectory smoothing (`smoothing`) against scipy, in one process.

Run:  python examples/benchmarks/bench_smoothing.py           (means of 10², 10⁴; T = 10⁵)
      python examples/benchmarks/bench_smoothing.py --quick   (means of 10², 10³; T = 10⁴)

Means of one set of N rotations (RMS spread 0.3 rad), float32 and float64: quaternion,
chordal, geodesic, robust (Huber) and Manton's iteration. The peer is scipy's
``Rotation.mean`` (Markley's eigenvector method, float64), which gives the chordal mean:
it is shown on the float64 chordal rows.

Smoothing one trajectory of T poses (a random walk plus noise) with the 5-tap binomial
kernel, mode "nearest", each method; the peer is the straightforward scipy loop, one
weighted ``Rotation.mean`` per window (timed on at most 5000 windows and scaled to T: it
is linear in T). The time-aware path (``smooth(..., times=, sigma=)``, 100 Hz with jitter,
σ for 5-sample windows) and ``select_sigma`` on 3000 SE3 poses follow.

Warm times: `_timing.WARM` (median of samples after a warm-up call). Public API only.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import host_time, median_time, print_rows, row, sci

jax.config.update("jax_enable_x64", True)

import lie  # noqa: E402
import smoothing  # noqa: E402


def _rotation():
    try:
        from scipy.spatial.transform import Rotation
    except ImportError:
        return None
    return Rotation


def _quats(n, spread, seed=0):
    """n unit quaternions (wxyz, float64) spread around a random centre."""
    rng = np.random.default_rng(seed)
    centre = lie.SO3.exp(jnp.asarray(rng.normal(size=3)))
    omega = spread / np.sqrt(3.0) * rng.standard_normal((n, 3))
    return np.array((centre @ lie.SO3.exp(jnp.asarray(omega))).wxyz)


MEANS = {
    "quaternion_mean": smoothing.quaternion_mean,
    "chordal_mean": smoothing.chordal_mean,
    "geodesic_mean": smoothing.geodesic_mean,
    "robust_mean": smoothing.robust_mean,
    "manton_mean": smoothing.manton_mean,
}


def mean_rows(sizes, repeats):
    Rotation = _rotation()
    out = []
    for n in sizes:
        q = _quats(n, 0.3)
        scipy_t = None
        if Rotation is not None:
            rot = Rotation.from_quat(np.roll(q, -1, axis=-1))
            scipy_t = host_time(rot.mean, repeats=repeats)
        for dtype in (np.float32, np.float64):
            r = lie.SO3(wxyz=jnp.asarray(q, dtype))
            for name, fn in MEANS.items():
                t = median_time(jax.jit(lambda x, fn=fn: fn(x).wxyz), r, repeats=repeats)
                peer = scipy_t if name == "chordal_mean" and dtype == np.float64 else None
                size = f"{sci(n)}, {np.dtype(dtype).name}"
                out.append(row("means", name, size, t, {"scipy Rotation.mean": peer}))
    return out


def _trajectory(t_len, seed):
    rng = np.random.default_rng(seed)
    walk = np.cumsum(0.01 * rng.standard_normal((t_len, 3)), axis=0)
    noise = 0.02 * rng.standard_normal((t_len, 3))
    r = lie.SO3.exp(jnp.asarray(walk)) @ lie.SO3.exp(jnp.asarray(noise))
    return np.array(r.wxyz), walk


def _scipy_loop(Rotation, quat_xyzw, kernel, count):
    """One weighted Rotation.mean per window (mode "nearest"), over the first `count`."""
    t_len, h = len(quat_xyzw), len(kernel) // 2
    rots = Rotation.from_quat(quat_xyzw)
    for t in range(count):
        idx = np.clip(np.arange(t - h, t + h + 1), 0, t_len - 1)
        rots[idx].mean(weights=kernel)


def smoothing_rows(t_len, repeats):
    Rotation = _rotation()
    q, walk = _trajectory(t_len, 1)
    kernel = np.asarray(smoothing.binomial_kernel(5))
    loop = None
    if Rotation is not None:
        count = min(t_len, 5000)
        t0 = time.perf_counter()
        _scipy_loop(Rotation, np.roll(q, -1, axis=-1), kernel, count)
        loop = (time.perf_counter() - t0) * t_len / count
    out = []
    size = f"T = {sci(t_len)}"
    for dtype in (np.float32, np.float64):
        r = lie.SO3(wxyz=jnp.asarray(q, dtype))
        k = jnp.asarray(kernel, dtype)
        for method in ("quaternion", "chordal", "geodesic", "robust"):
            f = jax.jit(lambda x, k=k, m=method: smoothing.smooth(x, k, method=m).wxyz)
            t = median_time(f, r, repeats=repeats)
            out.append(
                row(
                    "smoothing",
                    f"smooth, {method}",
                    f"{size}, {np.dtype(dtype).name}",
                    t,
                    {"scipy loop": loop},
                )
            )
    # The time-aware path: concrete times on the host, so not one jitted program.
    rng = np.random.default_rng(2)
    times = 1.7e9 + 0.01 * (np.arange(t_len) + 0.1 * rng.random(t_len))
    sigma = 0.01 * 2 / 3  # radius 3σ = 2 steps: 5-sample windows
    for method in ("quaternion", "chordal", "geodesic"):
        r = lie.SO3(wxyz=jnp.asarray(q))
        t = median_time(
            lambda x, m=method: smoothing.smooth(x, times=times, sigma=sigma, method=m).wxyz,
            r,
            repeats=repeats,
        )
        out.append(row("smoothing", f"smooth(times=, sigma=), {method}", f"{size}, float64", t))
    n = min(3000, t_len)
    poses = lie.SE3(lie.SO3(wxyz=jnp.asarray(q[:n])), jnp.asarray(walk[:n]))
    t = median_time(
        lambda x: smoothing.select_sigma(x, times[:n]).sigma_rotation,
        poses,
        repeats=max(3, repeats // 2),
    )
    out.append(row("smoothing", "select_sigma (SE3)", f"T = {n}, float64", t))
    return out


def rows(quick: bool = False) -> list[dict]:
    repeats = 5 if quick else 15
    sizes = (100, 1000) if quick else (100, 10_000)
    t_len = 10_000 if quick else 100_000
    return mean_rows(sizes, repeats) + smoothing_rows(t_len, max(3, repeats // 2))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, few repeats")
    args = parser.parse_args(argv)
    print_rows(rows(args.quick))


if __name__ == "__main__":
    main(sys.argv[1:])
