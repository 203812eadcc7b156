"""Rolling-shutter video from a phone gyroscope: calibrate, align, stabilise.

    python examples/stabilise_video.py [--frames DIR --gyro FILE --frame-times FILE]
        [--first N --last M] [--out DIR] [--quick] [--sweep] [--split-half]

Defaults: the embedded excerpt (examples/data/phone_gyro/, frames 99–110 of a hand-held
phone recording), so a fresh clone runs it. Frame k is ``DIR/RE_frame-k.jpg``
(``--pattern``); the time of frame k is line k of the frame-time file (counting from 1);
the gyro file has lines ``wx,wy,wz,t`` (rad/s in the gyro's axes, seconds). The
intrinsics (``--intrinsics fx,fy,cx,cy,skew``) default to the ones stated for this
recording; nothing else is taken from outside the frames.

1. **Tracks**: OpenCV's `goodFeaturesToTrack` + `calcOpticalFlowPyrLK` between
   consecutive frames, kept where the backward track returns within 0.5 px.
2. **Calibration** (`splines.calibrate_gyro_camera`, from these frames only): the time
   offset, the gyro-to-camera rotation, the gyro bias and the readout time, with 1σ.
3. **Aligned frames**: ``OUT/aligned/k.png`` for k = N … M−1 is frame k warped into
   frame k+1's rolling-shutter geometry: output pixel (u, v) is at frame k+1's row-v
   time and takes its value (bilinear) from where frame k saw that direction
   (`splines.inverse_map` to the next frame's row rotations, `lie.image.remap`); no
   source → black.
4. **Stabilised frames**: ``OUT/stabilised/k.png`` for k = N … M, rectified (one rotation
   per output frame), on the smoothed path of `smoothing.stabilise` (the
   forward–backward exponential filter under the crop constraint, zoom chosen so that
   every output pixel has a source, ≤ 1.2).
5. ``OUT/metrics.json`` (calibration ± σ, PSNR per pair before/after with the source
   repository's definition (`psnr`) on the written PNGs against the input JPEGs, the zoom,
   the jitter of input and output (`jitter`), the black-pixel maximum, timings),
   ``OUT/side_by_side.gif`` and ``OUT/stabilise_video.png`` (camera angles before/after
   smoothing, PSNR per pair, the calibrated values).

``--sweep`` adds how the mean PSNR varies with the offset (± 2, 5, 10 ms) and the readout
(0.8 … 1.2 ×) around the estimate, on every third pair; ``--split-half`` calibrates on the
first half of the frames and scores the aligned PSNR of the second half with it.
"""

from __future__ import annotations

import itertools
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
from _common import OneLineParser, run, use_compilation_cache

HERE = Path(__file__).resolve().parent
EXCERPT = HERE / "data" / "phone_gyro"
#: The intrinsics the recording's source states for its 800 × 600 frames (fx, fy, cx, cy, skew).
INTRINSICS = (573.8534, 575.0448, 406.0101, 309.0112, -0.6974)
KNOWN_GYRO_TO_CAMERA = [[0, -1, 0], [-1, 0, 0], [0, 0, -1]]


def psnr(warped: np.ndarray, target: np.ndarray) -> float:
    """The source repository's PSNR (uint8 BGR, 15-px border cut, channels summed)."""
    import cv2

    a = np.float32(warped[15:-15, 15:-15])
    b = np.float32(target[15:-15, 15:-15])
    mse = cv2.norm(a, b, cv2.NORM_L2SQR) / (a.shape[0] * a.shape[1])
    return 100.0 if mse == 0 else 20 * math.log10(255.0 / math.sqrt(mse))


def jitter(frames: list[np.ndarray]) -> float:
    """The jitter of a frame sequence (px/frame²): the RMS second difference of the
    image centre's path, from KLT + RANSAC homographies between consecutive frames."""
    import cv2

    c = np.array([frames[0].shape[1] / 2, frames[0].shape[0] / 2, 1.0])
    steps = []
    for a, b in itertools.pairwise(frames):
        g1, g2 = (cv2.cvtColor(x, cv2.COLOR_BGR2GRAY) for x in (a, b))
        p1 = cv2.goodFeaturesToTrack(g1, 400, 0.01, 10)
        p2, ok, _ = cv2.calcOpticalFlowPyrLK(g1, g2, p1, None)
        H, _ = cv2.findHomography(p1[ok[:, 0] == 1], p2[ok[:, 0] == 1], cv2.RANSAC, 2.0)
        m = H @ c
        steps.append(m[:2] / m[2] - c[:2])
    path = np.cumsum(steps, axis=0)
    return float(np.sqrt(np.mean(np.sum(np.diff(path, n=2, axis=0) ** 2, axis=1))))


def klt_tracks(images: list[np.ndarray], max_corners: int, fb_px: float = 0.5):
    """Forward–backward checked KLT tracks between consecutive frames, padded.

    Returns (points_a, points_b, mask): (P, max_corners, 2) float64 and (P, max_corners)
    bool for the P = len(images) − 1 pairs (pad entries are NaN, mask False)."""
    import cv2

    gray = [cv2.cvtColor(x, cv2.COLOR_BGR2GRAY) for x in images]
    n_pairs = len(images) - 1
    pa = np.full((n_pairs, max_corners, 2), np.nan)
    pb = np.full((n_pairs, max_corners, 2), np.nan)
    mask = np.zeros((n_pairs, max_corners), bool)
    h, w = gray[0].shape
    lk = {"winSize": (21, 21), "maxLevel": 3}
    for p in range(n_pairs):
        g1, g2 = gray[p], gray[p + 1]
        p1 = cv2.goodFeaturesToTrack(g1, max_corners, 0.01, 10)
        if p1 is None:
            continue
        p2, ok, _ = cv2.calcOpticalFlowPyrLK(g1, g2, p1, None, **lk)
        back, ok_back, _ = cv2.calcOpticalFlowPyrLK(g2, g1, p2, None, **lk)
        inside = np.all((p2[:, 0] >= 0) & (p2[:, 0] <= [w - 1, h - 1]), axis=-1)
        returned = np.linalg.norm(back[:, 0] - p1[:, 0], axis=-1) < fb_px
        good = (ok[:, 0] == 1) & (ok_back[:, 0] == 1) & returned & inside
        n = int(good.sum())
        pa[p, :n], pb[p, :n], mask[p, :n] = p1[good, 0], p2[good, 0], True
    return pa, pb, mask


def read_inputs(args):
    """Frames (BGR uint8), their times, and the gyro rows around them."""
    import cv2

    frame_times_all = np.loadtxt(args.frame_times, ndmin=1)
    ks = list(range(args.first, args.last + 1))
    if args.first < 1 or args.last > len(frame_times_all):
        raise ValueError(
            f"--first/--last: frames {args.first}…{args.last} need lines 1…"
            f"{len(frame_times_all)} of {args.frame_times}"
        )
    images = []
    for k in ks:
        path = Path(args.frames) / args.pattern.format(k)
        img = cv2.imread(str(path))
        if img is None:
            raise OSError(f"--frames: cannot read {path}")
        images.append(img)
    times = frame_times_all[np.array(ks) - 1]
    gyro = np.loadtxt(args.gyro, delimiter=",", ndmin=2)
    if gyro.shape[1] != 4:
        raise ValueError(f"--gyro: lines must be wx,wy,wz,t, got {gyro.shape[1]} columns")
    margin = 0.35  # the ± 0.1 s offset search, the readout and a spare
    keep = (gyro[:, 3] >= times[0] - margin) & (gyro[:, 3] <= times[-1] + margin)
    if keep.sum() < 2:
        raise ValueError(f"--gyro: no rows within {margin} s of the frames' times")
    return ks, images, times, gyro[keep, 3], gyro[keep, :3]


def camera_of(args, images):
    import lie.camera

    h, w = images[0].shape[:2]
    fx, fy, cx, cy, skew = args.intrinsics
    camera = lie.camera.PinholeCamera(fx, fy, cx, cy, skew, width=w, height=h)
    for k, img in enumerate(images):
        if img.shape[:2] != images[0].shape[:2]:
            raise ValueError(f"--frames: frame {args.first + k} is {img.shape[1]} × "
                             f"{img.shape[0]}, the first is {w} × {h}")  # fmt: skip
    return camera


class Warper:
    """The calibrated rotations and the compiled map + remap steps (float32 maps)."""

    def __init__(self, cal, gyro_t, gyro_r, camera, frame_times):
        import jax.numpy as jnp

        import lie
        import splines

        r32 = lie.SO3(wxyz=jnp.asarray(cal.gyro_to_camera.wxyz, jnp.float32))
        self.spline = splines.integrate_gyro(
            gyro_t, np.asarray(gyro_r, np.float32), gyro_to_camera=r32,
            bias=np.asarray(cal.bias, np.float32),
        )  # fmt: skip
        self.camera = camera
        self.rs = splines.RollingShutterCamera(
            camera, np.float32(cal.readout), np.float32(cal.time_offset), frame_times=frame_times
        )

    def aligned(self, image, t_source, t_target):
        """Frame at t_source warped into the rolling-shutter geometry of the frame at t_target."""
        import lie.image
        import splines

        target = self.rs.row_rotations(self.spline, t_target)
        maps = splines.inverse_map(self.spline, self.rs, t_source, target)
        out, _ = lie.image.remap(image, maps)
        return np.asarray(out)

    def stabilised(self, image, t_source, virtual, zoom):
        import lie.image
        import splines

        maps = splines.inverse_map(
            self.spline, self.rs, t_source, virtual, self.camera.zoomed(zoom)
        )
        out, _ = lie.image.remap(image, maps)
        return np.asarray(out)


def calibrate(tracks, times, gyro_t, gyro_r, camera):
    import splines

    return splines.calibrate_gyro_camera(*tracks, times, gyro_t, gyro_r, camera)


def aligned_scores(warper, images, times, pairs):
    """Mean PSNR of the aligned pairs (index into `images`), in memory (PNG is lossless)."""
    return float(np.mean([psnr(warper.aligned(images[p], times[p], times[p + 1]), images[p + 1])
                          for p in pairs]))  # fmt: skip


def sweep(cal, gyro_t, gyro_r, camera, images, times, pairs):
    """Mean PSNR over `pairs` with the offset or the readout moved from the estimate."""
    rows = []
    for d in (-0.010, -0.005, -0.002, 0.0, 0.002, 0.005, 0.010):
        w = Warper(dataclass_replace(cal, time_offset=cal.time_offset + d), gyro_t, gyro_r,
                   camera, times)  # fmt: skip
        rows.append({"offset_delta_s": d, "readout_factor": 1.0,
                     "mean_psnr_db": aligned_scores(w, images, times, pairs)})  # fmt: skip
    for f in (0.8, 0.9, 1.1, 1.2):
        ro = min(cal.readout * f, 1.0099 * float(np.median(np.diff(times))))
        w = Warper(dataclass_replace(cal, readout=ro), gyro_t, gyro_r, camera, times)
        rows.append({"offset_delta_s": 0.0, "readout_factor": f, "readout_s": ro,
                     "at_bound": ro < cal.readout * f,
                     "mean_psnr_db": aligned_scores(w, images, times, pairs)})  # fmt: skip
    return rows


def dataclass_replace(cal, **changes):
    import dataclasses

    return dataclasses.replace(cal, **changes)


def main(argv=None) -> None:
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", default=str(EXCERPT / "frames"), help="folder of the frames")
    p.add_argument("--pattern", default="RE_frame-{}.jpg", help="frame k's file name ({} = k)")
    p.add_argument("--gyro", default=str(EXCERPT / "gyro.txt"), help="wx,wy,wz,t lines")
    p.add_argument("--frame-times", default=str(EXCERPT / "framestamp.txt"),
                   help="frame k's time on line k")  # fmt: skip
    p.add_argument("--first", type=int, default=99, help="first frame (default 99)")
    p.add_argument("--last", type=int, default=110, help="last frame (default 110)")
    p.add_argument("--out", default="out/stabilise_video", help="output folder")
    p.add_argument("--intrinsics", type=lambda s: tuple(float(x) for x in s.split(",")),
                   default=INTRINSICS, help="fx,fy,cx,cy,skew (pixels)")  # fmt: skip
    p.add_argument("--tau", type=float, default=0.5, help="smoothing time constant (s)")
    p.add_argument("--corners", type=int, default=400, help="KLT features per frame")
    p.add_argument("--quick", action="store_true", help="fewer features, small GIF (CI)")
    p.add_argument("--sweep", action="store_true", help="PSNR against offset and readout")
    p.add_argument("--split-half", action="store_true",
                   help="calibrate on the first half, score the second half")  # fmt: skip
    p.add_argument("--no-cache", action="store_true", help="no persistent compilation cache")
    args = p.parse_args(argv)
    if len(args.intrinsics) != 5:
        raise ValueError("--intrinsics: must be five numbers fx,fy,cx,cy,skew")
    if args.last - args.first < 3:
        raise ValueError(f"--first/--last: need at least 4 frames, got {args.first}…{args.last}")
    import jax

    jax.config.update("jax_enable_x64", True)
    use_compilation_cache(args)
    import cv2

    import lie
    import smoothing

    clock = {"start": time.perf_counter()}
    out = Path(args.out)
    (out / "aligned").mkdir(parents=True, exist_ok=True)
    (out / "stabilised").mkdir(parents=True, exist_ok=True)
    ks, images, times, gyro_t, gyro_r = read_inputs(args)
    camera = camera_of(args, images)
    corners = 150 if args.quick else args.corners
    clock["read_s"] = time.perf_counter() - clock["start"]

    t0 = time.perf_counter()
    tracks = klt_tracks(images, corners)
    clock["tracks_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    cal = calibrate(tracks, times, gyro_t, gyro_r, camera)
    clock["calibrate_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    warper = Warper(cal, gyro_t, gyro_r, camera, times)
    pairs = []
    for i in range(len(ks) - 1):
        warped = warper.aligned(images[i], times[i], times[i + 1])
        path = out / "aligned" / f"{ks[i]}.png"
        cv2.imwrite(str(path), warped)
        written = cv2.imread(str(path))
        target = images[i + 1]
        pairs.append({"k": ks[i], "psnr_before_db": psnr(images[i], target),
                      "psnr_after_db": psnr(written, target)})  # fmt: skip
    clock["aligned_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    rows = np.linspace(0.0, camera.height - 1.0, 9)
    real_rows = warper.rs.row_rotations(warper.spline, times, rows)  # (F, R)
    stab = smoothing.stabilise(real_rows, rows.astype(np.float32), times - times[0], camera,
                               method="plain", tau=args.tau)  # fmt: skip
    zoom = float(stab.zoom)
    stabilised, black = [], []
    for i, k in enumerate(ks):
        frame = warper.stabilised(images[i], times[i], stab.virtual[i], zoom)
        cv2.imwrite(str(out / "stabilised" / f"{k}.png"), frame)
        stabilised.append(cv2.imread(str(out / "stabilised" / f"{k}.png")))
        black.append(float(np.mean(np.all(stabilised[-1] == 0, axis=-1))))
    clock["stabilised_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    jitter_in, jitter_out = jitter(images), jitter(stabilised)
    metrics = {
        "frames": [ks[0], ks[-1]],
        "calibration": cal.as_dict(),
        "known_gyro_to_camera_angle_deg": float(np.degrees(lie.geodesic_distance(
            cal.gyro_to_camera, lie.SO3.from_matrix(np.array(KNOWN_GYRO_TO_CAMERA, float))))),
        "pairs": pairs,
        "mean_psnr_before_db": float(np.mean([q["psnr_before_db"] for q in pairs])),
        "mean_psnr_after_db": float(np.mean([q["psnr_after_db"] for q in pairs])),
        "zoom": zoom,
        "stabilised_fits": bool(np.all(np.asarray(stab.fits))),
        "jitter_in_px": jitter_in,
        "jitter_out_px": jitter_out,
        "black_fraction_max": float(max(black)),
        "input_black_fraction_max": float(max(np.mean(np.all(x == 0, axis=-1)) for x in images)),
        "tau_s": args.tau,
        "tracks_per_frame": corners,
    }  # fmt: skip
    if args.sweep:
        every = list(range(0, len(ks) - 1, 3))
        metrics["sweep"] = {"pairs": [ks[i] for i in every],
                            "rows": sweep(cal, gyro_t, gyro_r, camera, images, times, every)}  # fmt: skip
    if args.split_half:
        half = len(ks) // 2
        # The same arrays with the second half's tracks masked out: only frames
        # first … first + half inform this calibration.
        half_mask = tracks[2].copy()
        half_mask[half:] = False
        first = calibrate((tracks[0], tracks[1], half_mask), times, gyro_t, gyro_r, camera)
        second = list(range(half, len(ks) - 1))
        w_half = Warper(first, gyro_t, gyro_r, camera, times)
        metrics["split_half"] = {
            "calibrated_on": [ks[0], ks[half]],
            "scored_pairs": [ks[second[0]], ks[second[-1]]],
            "calibration": first.as_dict(),
            "mean_psnr_db": aligned_scores(w_half, images, times, second),
            "mean_psnr_full_calibration_db": float(np.mean([pairs[i]["psnr_after_db"]
                                                            for i in second])),
            "mean_psnr_before_db": float(np.mean([pairs[i]["psnr_before_db"] for i in second])),
        }  # fmt: skip
    clock["metrics_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    write_gif(out / "side_by_side.gif", images, stabilised, 160 if args.quick else 320)
    write_figure(out / "stabilise_video.png", times, real_rows, stab, pairs, cal)
    clock["outputs_s"] = time.perf_counter() - t0
    clock["total_s"] = time.perf_counter() - clock["start"]
    metrics["timings"] = clock
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1))
    c = metrics["calibration"]
    print(f"frames {ks[0]}…{ks[-1]}: offset {1e3 * c['time_offset_s']:.2f} ± "
          f"{1e3 * c['time_offset_sigma_s']:.2f} ms, readout {1e3 * c['readout_s']:.2f} ± "
          f"{1e3 * c['readout_sigma_s']:.2f} ms, R_cg {metrics['known_gyro_to_camera_angle_deg']:.2f}° "
          f"from the source's mapping")  # fmt: skip
    print(f"aligned PSNR {metrics['mean_psnr_before_db']:.2f} → {metrics['mean_psnr_after_db']:.2f} dB; "
          f"jitter {jitter_in:.2f} → {jitter_out:.2f} px/frame²; zoom {zoom:.3f}; black max "
          f"{100 * metrics['black_fraction_max']:.3f} %; {clock['total_s']:.1f} s → {out}")  # fmt: skip


def write_gif(path, images, stabilised, width):
    import cv2
    import imageio.v2 as imageio

    frames = []
    for a, b in zip(images, stabilised, strict=True):
        h = round(a.shape[0] * width / a.shape[1])
        pair = [cv2.resize(x, (width, h), interpolation=cv2.INTER_AREA) for x in (a, b)]
        frames.append(cv2.cvtColor(np.concatenate(pair, axis=1), cv2.COLOR_BGR2RGB))
    imageio.mimsave(path, frames, duration=1 / 15, loop=0)


def write_figure(path, times, real_rows, stab, pairs, cal):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import lie

    t = times - times[0]
    centre = lie.SO3(wxyz=real_rows.wxyz[:, real_rows.wxyz.shape[1] // 2])
    angles = {}
    for name, r in (("input", centre), ("stabilised", stab.virtual)):
        rel = lie.SO3(wxyz=r.wxyz[:1]).inverse() @ r
        angles[name] = np.degrees(np.asarray(rel.log()))
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.6), width_ratios=[1.3, 1.3, 0.75])
    for i, axis in enumerate("xyz"):
        ax[0].plot(t, angles["input"][:, i], color=f"C{i}", alpha=0.5, label=f"{axis} input")
        ax[0].plot(t, angles["stabilised"][:, i], color=f"C{i}", label=f"{axis} stabilised")
    ax[0].set(xlabel="time (s)", ylabel="camera rotation from frame 0 (°)")
    ax[0].legend(fontsize=7, ncol=2)
    k = [q["k"] for q in pairs]
    ax[1].plot(k, [q["psnr_before_db"] for q in pairs], "o-", label="no warp")
    ax[1].plot(k, [q["psnr_after_db"] for q in pairs], "o-", label="gyro, calibrated")
    ax[1].set(xlabel="pair k → k+1", ylabel="PSNR (dB, the source's definition)")
    ax[1].legend(fontsize=8)
    c = cal.as_dict()
    text = "\n".join([
        f"time offset {1e3 * c['time_offset_s']:.2f} ± {1e3 * c['time_offset_sigma_s']:.2f} ms",
        f"readout {1e3 * c['readout_s']:.2f} ± {1e3 * c['readout_sigma_s']:.2f} ms",
        f"bias [{', '.join(f'{b:.4f}' for b in c['gyro_bias'])}] rad/s",
        "R_cg = " + np.array2string(np.round(np.asarray(c["gyro_to_camera"]), 3)),
        f"zoom {float(stab.zoom):.3f}",
    ])  # fmt: skip
    ax[2].axis("off")
    ax[2].text(0.0, 0.5, text, family="monospace", fontsize=8, va="center")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(run(main))
