"""The figures of docs/video.md's rolling-shutter section: gyro integration of the shared
log, inverse-map and warp speed at 800 × 600, and the middle-row guess's error against
the angular rate.

Run from the repository root::

    python examples/benchmarks/rolling_shutter_figures.py            # speed + guess error
    python examples/benchmarks/rolling_shutter_figures.py --x64      # float64 (the gyro log)

Medians (and the fastest) of 20 calls after compiling; the load average is printed first,
since other work on the machine stretches the medians.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np


def _ms(f, n: int = 20) -> tuple[float, float]:
    """(median, fastest) of n calls of f in milliseconds, after one call."""
    import jax

    jax.block_until_ready(f())
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        jax.block_until_ready(f())
        ts.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(ts)), 1e3 * float(np.min(ts))


def main(argv: list[str] | None = None) -> None:
    """Prints the figures (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--x64", action="store_true", help="float64 (and the shared gyro log)")
    p.add_argument("--no-guess", action="store_true", help="skip the middle-row table")
    args = p.parse_args(argv)
    import jax

    if args.x64:
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import splines
    from lie.camera import PinholeCamera
    from lie.image import remap

    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; x64 {args.x64}")
    log = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "phone_gyro"
    if args.x64 and (log / "gyro.txt").exists():
        t, r = splines.read_gyro(log / "gyro.txt")
        t0 = time.perf_counter()
        jax.block_until_ready(splines.integrate_gyro(t, r, gaps="nan").keys.wxyz)
        first = time.perf_counter() - t0
        med, low = _ms(lambda: splines.integrate_gyro(t, r, gaps="nan").keys.wxyz)
        print(f"integrate_gyro, {len(t)} rows: first call {first:.2f} s, {med:.1f} ({low:.1f}) ms")
    cam = PinholeCamera(573.8534, 575.0448, 406.0101, 309.0112, -0.6974, width=800, height=600)
    tg = np.arange(0, 2.0, 1 / 412)
    rates = np.c_[0.3 * np.sin(7 * tg), 0.8 * np.cos(5 * tg), 0.2 * np.sin(3 * tg)]
    path = splines.integrate_gyro(tg, rates)
    rs = splines.RollingShutterCamera(cam, 0.0333, 0.001)
    frame = jnp.asarray(np.random.default_rng(0).integers(0, 256, (600, 800, 3), np.uint8))
    targets = {"global": path(0.55), "next frame's rows": rs.row_rotations(path, 0.5 + 1 / 30)}
    print("| target | method | map | warp | map + warp |")
    print("|---|---|---|---|---|")
    for name, target in targets.items():
        for method in ("iterate", "middle_row"):

            def maps(target=target, method=method):
                return splines.inverse_map(path, rs, 0.5, target, method=method)

            m = maps()
            tm, tw, tb = (
                _ms(maps),
                _ms(lambda m=m: remap(frame, m)[0]),
                _ms(lambda maps=maps: remap(frame, maps())[0]),
            )
            print(
                f"| {name} | {method} | {tm[0]:.1f} ({tm[1]:.1f}) ms | {tw[0]:.1f} ({tw[1]:.1f}) "
                f"ms | {tb[0]:.1f} ({tb[1]:.1f}) ms, {1e3 / tb[0]:.0f} frames/s |"
            )
    if args.no_guess:
        return
    print("middle-row guess error, px (largest over pixels with a source), constant rate:")
    for axis_name, axis in (
        ("pitch (x)", [1.0, 0, 0]),
        ("yaw (y)", [0, 1.0, 0]),
        ("roll (z)", [0, 0, 1.0]),
    ):
        cells = []
        for rate in (0.1, 0.3, 1.0, 3.0):
            tt = np.arange(0, 0.4, 1 / 412)
            sp = splines.integrate_gyro(tt, np.broadcast_to(rate * np.asarray(axis), (tt.size, 3)))
            rsc = splines.RollingShutterCamera(cam, 0.0333)
            target = sp(0.1 + 0.0333 * 299.5 / 600)
            exact = np.asarray(splines.inverse_map(sp, rsc, 0.1, target))
            guess = np.asarray(splines.inverse_map(sp, rsc, 0.1, target, method="middle_row"))
            u, v = exact[..., 0], exact[..., 1]
            inside = (v >= 0) & (v <= 599) & (u >= 0) & (u <= 799)
            cells.append(f"{rate:g} rad/s: {np.abs(guess - exact)[inside].max():.3g}")
        print(f"  {axis_name}: " + "; ".join(cells))


if __name__ == "__main__":
    main()
