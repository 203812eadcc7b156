"""What feature tracks say about camera rotation: `transfer_errors`, `track_rotations`.

Tracks are arrays: (P, M, 2) pixel positions (u, v) of up to M features in the two frames
of each of P pairs, with a (P, M) bool mask for the valid ones (a padded layout; the
library knows nothing of how they were found). With the library's conventions
(docs/video.md) row v of a frame starting at t_n is exposed at t_n + offset +
v · readout / H, and a direction seen at x_a in frame a is seen in frame b at
x̂_b ~ K R(t_b)ᵀ R(t_a) K⁻¹ x_a when the camera only rotates.

- `transfer_errors`: Forssén and Ringaby's symmetric transfer errors (CVPR 2010) of every
  track under a rotation spline, each point's time from its own observed row;
  differentiable (the calibration minimises them).
- `track_rotations`: a rotation-only fit per pair that ignores the rolling shutter (a
  starting point that needs neither the gyro nor its axes).
- `signed_permutations`: the 24 proper signed axis permutations (candidate gyro axes).
"""

from __future__ import annotations

import itertools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import lie
from lie.camera import PinholeCamera

Array = jax.Array

__all__ = ["signed_permutations", "track_rotations", "transfer_errors"]


def signed_permutations() -> np.ndarray:
    """The 24 proper signed axis permutations (rotation matrices with one ±1 per row).

    Returns:
        (24, 3, 3) float64, the identity first.
    """
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[np.arange(3), perm] = signs
            if np.linalg.det(m) > 0:
                out.append(m)
    return np.stack(out)


def track_rotations(points_a: Any, points_b: Any, mask: Any, camera: PinholeCamera) -> np.ndarray:
    """The camera's rotation between two frames that tracks show, rotation-only fit.

    A rotation-only Kabsch fit of the bearing vectors f = K⁻¹x/‖K⁻¹x‖ with three
    Cauchy-reweighted refits (scale 2 px) against mistracks, ignoring the rolling
    shutter: the rotation R_aᵀR_b of frame b's camera relative to frame a's, as a rotation
    vector in frame a's camera axes (f_b = R_bᵀR_a f_a for a pure rotation). It is
    independent of the gyro and of R_cg. A host (numpy, float64) computation.

    Arguments:
        points_a, points_b: (*P, M, 2) pixel positions (u, v) of M tracks in the two frames.
        mask: (*P, M) bool, True for valid tracks (invalid entries must still be finite).
        camera: the `lie.camera.PinholeCamera`.

    Returns:
        (*P, 3) float64 rotation vectors (rad); NaN for a pair with < 3 valid tracks.
    """
    k_inv = np.asarray(camera.inverse_matrix(), np.float64)
    pa, pb = np.asarray(points_a, np.float64), np.asarray(points_b, np.float64)
    m = np.asarray(mask, bool)

    def bearings(p: np.ndarray) -> np.ndarray:
        ray = np.concatenate([p, np.ones((*p.shape[:-1], 1))], axis=-1) @ k_inv.T
        return ray / np.linalg.norm(ray, axis=-1, keepdims=True)

    def kabsch(w: np.ndarray) -> np.ndarray:
        c = np.einsum("...n,...ni,...nj->...ij", w, fb, fa)
        u, _, vt = np.linalg.svd(c)
        d = np.sign(np.linalg.det(u @ vt))
        u[..., :, 2] *= d[..., None]
        return u @ vt

    fa, fb = bearings(pa), bearings(pb)
    w = m.astype(np.float64)
    pixel = 1.0 / float(np.asarray(camera.fx).reshape(-1)[0])  # one pixel as an angle
    for _ in range(3):
        q = kabsch(w)
        err = np.linalg.norm(fb - np.einsum("...ij,...nj->...ni", q, fa), axis=-1) / pixel
        w = m / (1.0 + (err / 2.0) ** 2)
    q = np.swapaxes(kabsch(w), -1, -2)  # R_aᵀ R_b = Qᵀ
    out = np.asarray(lie.SO3.from_matrix(jnp.asarray(q), project=True).log(), np.float64)
    return np.where((m.sum(axis=-1) >= 3)[..., None], out, np.nan)


def transfer_errors(
    rotations: Any,
    points_a: Any,
    points_b: Any,
    times_a: Any,
    times_b: Any,
    camera: PinholeCamera,
    readout: Any,
    time_offset: Any = 0.0,
) -> Array:
    """The symmetric transfer errors of tracks under a rolling-shutter rotation model.

    Point x_a (row v_a) of frame a and x_b (row v_b) of frame b are seen at
    t_a = times_a + time_offset + v_a · readout / H (and the same for b); with
    R = ``rotations(t)``, x̂_b ~ K R(t_b)ᵀ R(t_a) K⁻¹ x_a and x̂_a ~ K R(t_a)ᵀ R(t_b) K⁻¹ x_b.

    Arguments:
        rotations: a spline of camera → world rotations (e.g. `splines.integrate_gyro`'s),
            called with times of shape (T,).
        points_a, points_b: (P, M, 2) pixel positions (u, v).
        times_a, times_b: (P,) the two frames' start times (first row), on the spline's
            clock minus `time_offset`.
        camera: the `lie.camera.PinholeCamera` (its height H sets the row times).
        readout: seconds from the first row to the last (H rows).
        time_offset: seconds added to the frame times.

    Returns:
        (P, M, 2, 2): [..., 0, :] = x̂_b − x_b, [..., 1, :] = x̂_a − x_a, in pixels.
        Differentiable with respect to the spline's parameters, `readout`, `time_offset`
        and the points; works under `jit`.
    """
    pa = jnp.asarray(points_a)
    pb = jnp.asarray(points_b, pa.dtype)
    n_pairs, n_tracks = pa.shape[0], pa.shape[1]
    line = jnp.asarray(readout, pa.dtype) / camera.height
    t_a = jnp.asarray(times_a, pa.dtype)[:, None] + time_offset + pa[..., 1] * line
    t_b = jnp.asarray(times_b, pa.dtype)[:, None] + time_offset + pb[..., 1] * line
    # One evaluation of the spline for both frames' times (one traced evaluation).
    both = rotations(jnp.concatenate([t_a.reshape(-1), t_b.reshape(-1)])).as_matrix()
    r_a, r_b = (m.reshape(n_pairs, n_tracks, 3, 3) for m in jnp.split(both, 2))
    rel = jnp.einsum("...ji,...jk->...ik", r_b, r_a)  # R_bᵀ R_a
    ray_a, ray_b = camera.backproject(pa), camera.backproject(pb)
    to_b = camera.project(jnp.einsum("...ij,...j->...i", rel, ray_a))
    to_a = camera.project(jnp.einsum("...ji,...j->...i", rel, ray_b))
    return jnp.stack([to_b - pb, to_a - pa], axis=-2)


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
