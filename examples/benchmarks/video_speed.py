"""Video warping speed: `lie.image.remap` against OpenCV, and maps + warp per frame.

Run:  python examples/benchmarks/video_speed.py            (50 calls per row)
      python examples/benchmarks/video_speed.py --quick    (20 calls per row)

One 800 × 600 RGB uint8 frame and float32 sampling maps (a small rotation of the phone
video's camera, so almost every pixel has a source). Rows:

- ``remap``: `lie.image.remap` against ``cv2.remap(..., INTER_LINEAR,
  BORDER_CONSTANT)`` on the same precomputed maps (uint8 in and out).
- ``maps (global shutter)``: the sampling map of a rotated global-shutter camera
  (`lie.camera.rotation_homography` applied to every pixel), alone and with the warp
  in one compiled program.
- ``maps (rolling shutter)``: frame k into frame k+1's rolling-shutter rows: the row
  rotations from the gyro spline and `splines.rolling_shutter.inverse_map` (the source
  row solved by iteration), alone, then with the warp as two calls and as one compiled
  program (`lie.compilation.jit`), when `splines.rolling_shutter` is there.

Each time is the median of ≥ 20 calls after a compiling call, every call blocked on; the
two sides of a comparison are timed alternately, call by call, so that a change of the
machine's load hits both. The CPU time (all threads of the process) is given beside the
wall time: on a loaded machine it is the steadier of the two.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import load, print_rows, row

import lie
from lie.camera import PinholeCamera, apply_homography, rotation_homography

WIDTH, HEIGHT = 800, 600
TABLE = "video"
#: The phone video's intrinsics (docs of the shared data; only their scale matters here).
INTRINSICS = (573.8534, 575.0448, 406.0101, 309.0112, -0.6974)


def _calls(functions, n: int) -> list[tuple[float, float]]:
    """(median wall time, median CPU time) in seconds of each function, called n times
    each after one warm-up call, alternately."""
    for f in functions:
        f()
    wall: list[list[float]] = [[] for _ in functions]
    cpu: list[list[float]] = [[] for _ in functions]
    for _ in range(n):
        for k, f in enumerate(functions):
            c0, t0 = time.process_time(), time.perf_counter()
            f()
            wall[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
    return [(statistics.median(w), statistics.median(c)) for w, c in zip(wall, cpu, strict=True)]


def _frame(seed: int = 0) -> np.ndarray:
    """A textured 800 × 600 RGB uint8 frame (smooth pattern plus noise)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float32)
    base = 128 + 60 * np.sin(xx / 17.0)[..., None] * np.cos(yy / 23.0)[..., None]
    noisy = base + rng.normal(scale=20.0, size=(HEIGHT, WIDTH, 3))
    return np.clip(np.round(noisy), 0, 255).astype(np.uint8)


def _setup():
    cam = PinholeCamera(*(np.float32(x) for x in INTRINSICS), width=WIDTH, height=HEIGHT)
    grid = cam.pixel_grid(jnp.float32)
    R_from = lie.SO3.exp(jnp.asarray([0.004, -0.006, 0.01], jnp.float32))
    R_to = lie.SO3.identity(dtype=jnp.float32)

    def maps_of(r_from, r_to):
        # output pixel x (camera R_to) samples the source (camera R_from) at H⁻¹ x
        H = rotation_homography(r_to, r_from, cam)
        return apply_homography(H, grid)

    return cam, R_from, R_to, maps_of


def _rolling_shutter(cam, image):
    """Timed calls for frame k warped into frame k+1's rolling-shutter geometry (output
    row v at frame k+1's row-v time), as the aligned output of the video example: the
    row rotations of frame k+1 from the gyro spline, then
    `splines.rolling_shutter.inverse_map` (the source row solved by iteration), then
    the warp. The gyro path turns at a constant 0.35 rad/s, 30 frames/s, a readout of
    30 ms. Returns [(operation, call)], empty when `splines.rolling_shutter` is missing
    or its API does not fit (said on stdout)."""
    try:
        import splines
        from splines import rolling_shutter

        rate = np.asarray([0.2, -0.25, 0.1], np.float32)
        t = np.arange(0.0, 1.0, 1 / 400)
        path = splines.integrate_gyro(t, np.broadcast_to(rate, (t.size, 3)).copy())
        rs = rolling_shutter.RollingShutterCamera(cam, 0.03)

        def maps_of(path, rs, t0, t1):
            target = rs.row_rotations(path, t1)
            return rolling_shutter.inverse_map(path, rs, t0, target, cam)

        def maps_and_warp(image, path, rs, t0, t1):
            return lie.image.remap(image, maps_of(path, rs, t0, t1))

        fused = lie.compilation.jit(maps_and_warp)
        t0, t1 = jnp.float32(0.5), jnp.float32(0.5 + 1 / 30)
        jax.block_until_ready(fused(image, path, rs, t0, t1))
    except Exception as e:  # an API that moved: say so instead of failing the table
        print(f"(rolling-shutter rows not measured: {type(e).__name__}: {e})")
        return []
    return [
        ("maps (rolling shutter, inverse_map)", lambda: maps_of(path, rs, 0.5, 0.5 + 1 / 30)),
        (
            "maps + warp (rolling shutter), two calls",
            lambda: lie.image.remap(image, maps_of(path, rs, 0.5, 0.5 + 1 / 30)),
        ),
        (
            "maps + warp (rolling shutter), one program",
            lambda: fused(image, path, rs, t0, t1),
        ),
    ]


def measure(quick: bool) -> list[dict]:
    """The rows of the video speed table (see the module docstring)."""
    import cv2

    n = 20 if quick else 50
    frame = _frame()
    cam, R_from, R_to, maps_of = _setup()
    maps_kernel = lie.compilation.kernel(maps_of)

    def maps_and_warp(image, r_from, r_to):
        return lie.image.remap(image, maps_of(r_from, r_to))

    fused = lie.compilation.kernel(maps_and_warp)
    maps = np.asarray(maps_kernel(R_from, R_to), np.float32)
    mx, my = np.ascontiguousarray(maps[..., 0]), np.ascontiguousarray(maps[..., 1])
    image, device_maps = jnp.asarray(frame), jnp.asarray(maps)

    out, valid = lie.image.remap(image, device_maps)
    ref = cv2.remap(frame, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    inner = np.array(valid)
    inner[:2], inner[-2:], inner[:, :2], inner[:, -2:] = False, False, False, False
    worst = int(np.abs(np.asarray(out, int) - ref.astype(int))[inner].max())

    (lie_w, lie_c), (cv_w, cv_c) = _calls(
        [
            lambda: jax.block_until_ready(lie.image.remap(image, device_maps)),
            lambda: cv2.remap(frame, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT),
        ],
        n,
    )
    size = f"{WIDTH} × {HEIGHT} RGB uint8"
    rows = [
        row(
            TABLE,
            "remap (bilinear, validity mask)",
            size,
            lie_w,
            {"OpenCV remap": cv_w},
            **{
                "CPU time": f"{lie_c * 1e3:.3g} ms (OpenCV {cv_c * 1e3:.3g} ms, "
                f"ratio {lie_c / cv_c:.2f})",
                "frames/s": f"{1 / lie_w:.0f}",
                "max |Δ| inside": f"{worst} level",
            },
        )
    ]
    timed = [
        ("maps (global shutter, rotation homography)", lambda: maps_kernel(R_from, R_to)),
        ("maps + warp (global shutter), one program", lambda: fused(image, R_from, R_to)),
    ]
    timed += _rolling_shutter(cam, image)
    results = _calls([lambda f=f: jax.block_until_ready(f()) for _, f in timed], n)
    for (op, _), (wall, cpu) in zip(timed, results, strict=True):
        extra = {"CPU time": f"{cpu * 1e3:.3g} ms", "frames/s": f"{1 / wall:.0f}"}
        rows.append(row(TABLE, op, size, wall, **extra))
    return rows


def main(argv=None) -> None:
    """Prints the table (markdown) and the load average."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="20 calls per row instead of 50")
    args = p.parse_args(argv)
    print(f"load average before: {load()}; backend: {jax.default_backend()}")
    print_rows(measure(args.quick))


if __name__ == "__main__":
    main()
