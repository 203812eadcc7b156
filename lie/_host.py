"""Pose algebra in float64 numpy on the host, for evaluation (`lie.metrics`, `lie.offset`).

The metrics compare concrete trajectories, so they need no tracing: they compute with
rotation matrices in float64, as evo does, whatever ``jax_enable_x64`` says. Poses are
(R (..., 3, 3), t (..., 3)) pairs of float64 arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def matrices(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions q (..., 4), wxyz."""
    w, x, y, z = np.moveaxis(np.asarray(q, np.float64), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quaternions(r: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4), wxyz with w ≥ 0, of rotation matrices r (..., 3, 3)
    (Shepperd's method: the largest of the trace and the diagonal chooses the formula)."""
    r = np.asarray(r, np.float64)
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    tr = m00 + m11 + m22
    cands = np.stack(
        [
            np.stack([1 + tr, r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0],
                      r[..., 1, 0] - r[..., 0, 1]], -1),
            np.stack([r[..., 2, 1] - r[..., 1, 2], 1 + m00 - m11 - m22,
                      r[..., 0, 1] + r[..., 1, 0], r[..., 0, 2] + r[..., 2, 0]], -1),
            np.stack([r[..., 0, 2] - r[..., 2, 0], r[..., 0, 1] + r[..., 1, 0],
                      1 - m00 + m11 - m22, r[..., 1, 2] + r[..., 2, 1]], -1),
            np.stack([r[..., 1, 0] - r[..., 0, 1], r[..., 0, 2] + r[..., 2, 0],
                      r[..., 1, 2] + r[..., 2, 1], 1 - m00 - m11 + m22], -1),
        ],
        -2,
    )  # fmt: skip
    k = np.argmax(np.stack([tr, m00, m11, m22], -1), axis=-1)
    q = np.take_along_axis(cands, k[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def nearest_rotations(m: np.ndarray) -> np.ndarray:
    """The nearest rotation matrix (the polar factor, det +1) of each 3×3 block (..., 3, 3)."""
    u, _, vt = np.linalg.svd(np.asarray(m, np.float64))
    d = np.sign(np.linalg.det(u @ vt))
    u = u * np.concatenate([np.ones_like(u[..., :1, :2]), d[..., None, None]], axis=-1)
    return u @ vt


def angles(r: np.ndarray) -> np.ndarray:
    """The rotation angle θ ∈ [0, π] of matrices r (..., 3, 3), radians: atan2 of the
    skew part's norm and the trace (accurate at 0 and at π; never acos of the trace)."""
    s = np.stack(
        [r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]],
        -1,
    )
    c = r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2] - 1.0
    return np.arctan2(np.linalg.norm(s, axis=-1), c)


def between(ra: np.ndarray, ta: np.ndarray, rb: np.ndarray, tb: np.ndarray):
    """a⁻¹ b of poses (R, t): (R_aᵀ R_b, R_aᵀ (t_b − t_a))."""
    rat = np.swapaxes(ra, -1, -2)
    return rat @ rb, (rat @ (tb - ta)[..., None])[..., 0]


def transformed(r_s: np.ndarray, t_s: np.ndarray, s: float, r: np.ndarray, t: np.ndarray):
    """The similarity (R_S, t_S, s) applied to poses (R, t): (R_S R, s R_S t + t_S)."""
    return r_s @ r, s * (t @ r_s.T) + t_s


def axis_rotation(g: np.ndarray, sin_part: Any, cos_part: Any) -> np.ndarray:
    """The rotation about the unit axis g (3,) by ψ = atan2(sin_part, cos_part), as a
    matrix (Rodrigues, from the normalised pair: no trigonometry)."""
    h = float(np.hypot(sin_part, cos_part))
    s, c = float(sin_part) / h, float(cos_part) / h
    k = np.array([[0.0, -g[2], g[1]], [g[2], 0.0, -g[0]], [-g[1], g[0], 0.0]])
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)
