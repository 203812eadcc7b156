"""Video stabilisation in one picture: smooth the camera rotations, warp each frame.

    python examples/stabilise.py [--frames 300] [--shake-deg 0.6] [--quick] [--out out/]

A camera pans slowly (the intended motion) and shakes (random rotations per frame). From
the shaky rotations alone, `smoothing.smooth` estimates the intended path; each frame is
then corrected by the rotation C_k = R_smooth,kᵀ R_shaky,k (rotations camera → world, as in
TUM files; with world → camera rotations this is R_smooth R_shakyᵀ), which acts on the image
as the homography H_k = K C_k K⁻¹. The example checks that H_k maps where a fixed distant
landmark appears in the shaky frame onto where it appears for the smooth camera, and
measures the jitter (RMS frame-to-frame acceleration of the landmark's image, px/frame²)
before and after.
"""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np
from _common import (
    base_parser,
    non_negative,
    print_table,
    pyplot,
    run,
    save_figure,
    use_compilation_cache,
)

import smoothing
from lie import SO3, geodesic_distance


def project(k: np.ndarray, r_cw: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Pixel of a world direction seen by cameras with world → camera rotations (T, 3, 3)."""
    d = r_cw @ direction
    uvw = d @ k.T
    return uvw[..., :2] / uvw[..., 2:]


def jitter(px: np.ndarray) -> float:
    """RMS of the second difference of an image track, px/frame²."""
    return float(np.sqrt(np.mean(np.sum(np.diff(px, n=2, axis=0) ** 2, axis=-1))))


def main(argv=None) -> dict:
    p = base_parser(__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--shake-deg", type=float, default=0.6, help="shake σ per axis, degrees")
    p.add_argument("--sigma-frames", type=float, default=6.0, help="smoothing window σ")
    args = p.parse_args(argv)
    use_compilation_cache(args)
    non_negative("--shake-deg", args.shake_deg)
    jax.config.update("jax_enable_x64", True)
    n = 120 if args.quick else args.frames
    f = np.arange(n)
    # The intended path: a slow pan and tilt (camera → world rotations).
    intended = SO3.exp(
        jnp.asarray(
            np.stack(
                [
                    0.05 * np.sin(2 * np.pi * f / 200),
                    0.4 * np.sin(2 * np.pi * f / 400),
                    np.zeros(n),
                ],
                -1,
            )
        )
    )
    shake = SO3.exp(
        np.deg2rad(args.shake_deg) * jax.random.normal(jax.random.PRNGKey(args.seed), (n, 3))
    )
    shaky = intended @ shake
    radius = int(np.ceil(3 * args.sigma_frames))
    smooth = smoothing.smooth(
        shaky,
        smoothing.gaussian_kernel(args.sigma_frames, radius),
        method="quaternion",
        mode="shrink",
    )
    correction = smooth.inverse() @ shaky  # C_k = R_smoothᵀ R_shaky

    width, height, focal = 640, 480, 500.0
    k = np.array([[focal, 0, width / 2], [0, focal, height / 2], [0, 0, 1.0]])
    h = k @ np.asarray(correction.as_matrix()) @ np.linalg.inv(k)  # (n, 3, 3)
    landmark = np.array([0.1, -0.05, 1.0])  # a distant point: only rotation matters
    r_shaky = np.asarray(shaky.inverse().as_matrix())
    r_smooth = np.asarray(smooth.inverse().as_matrix())
    px_shaky = project(k, r_shaky, landmark)
    px_smooth = project(k, r_smooth, landmark)
    px_intended = project(k, np.asarray(intended.inverse().as_matrix()), landmark)
    warped = np.einsum("nij,nj->ni", h, np.concatenate([px_shaky, np.ones((n, 1))], -1))
    px_warped = warped[:, :2] / warped[:, 2:]
    warp_error = float(np.max(np.abs(px_warped - px_smooth)))
    j_before, j_after = jitter(px_shaky), jitter(px_warped)
    err_before = np.rad2deg(np.asarray(geodesic_distance(shaky, intended)))
    err_after = np.rad2deg(np.asarray(geodesic_distance(smooth, intended)))
    rows = [
        ["shaky video", j_before, float(np.sqrt(np.mean(err_before**2)))],
        ["stabilised (warped by H_k)", j_after, float(np.sqrt(np.mean(err_after**2)))],
    ]
    print_table(
        f"{n} frames, shake σ = {args.shake_deg}° per axis, window σ = {args.sigma_frames} frames",
        ["", "jitter [px/frame²]", "rotation error to the intended path [deg]"],
        rows,
    )
    print(
        f"homography check: H_k(shaky pixel) vs smooth-camera pixel, max error {warp_error:.2e} px"
    )

    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.4))
    ax1.plot(*px_shaky.T, "-", color="0.6", lw=0.8, label="shaky video")
    ax1.plot(*px_warped.T, "-", lw=1.5, label="stabilised")
    ax1.plot(*px_intended.T, "k--", lw=0.8, label="intended motion")
    ax1.set(xlabel="u [px]", ylabel="v [px]", title="Where a distant landmark appears in the image")
    ax1.invert_yaxis()
    ax1.legend(fontsize=8)
    angle = np.rad2deg(np.linalg.norm(np.asarray(correction.log()), axis=-1))
    ax2.plot(f, angle, lw=1)
    ax2.set(
        xlabel="frame", ylabel="correction angle [deg]", title="Per-frame correcting rotation C_k"
    )
    fig.tight_layout()
    path = save_figure(fig, args.out, "stabilise.png")
    return {
        "jitter_before": j_before,
        "jitter_after": j_after,
        "warp_error_px": warp_error,
        "figure": path,
    }


if __name__ == "__main__":
    sys.exit(run(main, sys.argv[1:]))
