"""References and samplers for the rotation means and the smoother: numpy and scipy only
(no eager jax operations, which compile one by one).
"""

import numpy as np
from common import qmul_np, rotation_of, tangent_perturb, wxyz_of
from scipy.spatial.transform import Rotation


def sample_sets(seed, batch, spread):
    """wxyz (*batch, 4) float64: rotations about random centres (one per set, the last
    batch axis is the set), ω ~ N(0, spread²/3 I), so the RMS angle is `spread`."""

    rng = np.random.default_rng(seed)
    n_sets = int(np.prod(batch[:-1], dtype=int))
    centre = wxyz_of(Rotation.random(n_sets, random_state=seed)).reshape(*batch[:-1], 1, 4)
    omega = spread / np.sqrt(3.0) * rng.standard_normal((*batch, 3))
    return tangent_perturb(np.broadcast_to(centre, (*batch, 4)), omega)


def flip_signs(q, seed):
    """The same rotations (..., 4) with the sign of a random subset of quaternions flipped."""
    mask = np.random.default_rng(seed).random(np.shape(q)[:-1]) < 0.5
    return np.asarray(q) * np.where(mask, -1.0, 1.0)[..., None]


def angle_np(qa, qb):
    """θ(a, b) (...,) between wxyz arrays (broadcasting), numpy."""
    qa = np.asarray(qa, np.float64) * np.array([1.0, -1, -1, -1])
    rel = qmul_np(qa, np.asarray(qb, np.float64))
    return 2 * np.arctan2(np.linalg.norm(rel[..., 1:], axis=-1), np.abs(rel[..., 0]))


def chordal_np(q, w=None):
    """scipy's Rotation.mean (Markley), one set q (N, 4) wxyz -> (4,)."""
    w = np.ones(len(q)) if w is None else np.asarray(w, np.float64)
    return wxyz_of(rotation_of(q).mean(weights=w))


def barycentre_np(q, w=None):
    """The quaternion mean of a set with small spread: signs aligned to q[0]; (N, 4) -> (4,)."""
    w = np.ones(len(q)) if w is None else np.asarray(w, np.float64)
    q = np.asarray(q, np.float64)
    m = (w[:, None] * q * np.sign(q @ q[0])[:, None]).sum(0)
    return m / np.linalg.norm(m) * np.sign(m[0])


def irls_np(q, w=None, loss="l2", c=0.1, iters=2000):
    """Independent float64 reference of the geodesic mean (``loss="l2"``, Manton's
    iteration), the Huber mean (``"huber"``, threshold c) or the geodesic median (``"l1"``,
    Weiszfeld), by IRLS with scipy; one set q (N, 4) wxyz -> (4,)."""

    rots = rotation_of(q)
    w = np.ones(len(q)) if w is None else np.asarray(w, np.float64)
    m = rots.mean(weights=w)
    for _ in range(iters):
        om = (m.inv() * rots).as_rotvec()
        theta = np.maximum(np.linalg.norm(om, axis=1), 1e-12)
        psi = {"l2": np.ones_like(theta), "huber": np.minimum(1.0, c / theta), "l1": 1 / theta}
        u = w * psi[loss]
        step = om.T @ u / u.sum()
        m = m * Rotation.from_rotvec(step)
        if np.linalg.norm(step) < 1e-15:
            break
    q_out = wxyz_of(m)
    return q_out * np.sign(q_out[0])


def random_walk(seed, batch=(2,), t_len=40, step=0.08, noise=0.05):
    """(noisy, clean) wxyz (*batch, T, 4) float64: a random-walk rotation trajectory."""

    rng = np.random.default_rng(seed)
    q = wxyz_of(Rotation.random(int(np.prod(batch, dtype=int)), random_state=seed))
    q = np.broadcast_to(q.reshape(*batch, 1, 4), (*batch, t_len, 4)).copy()
    clean = tangent_perturb(q, np.cumsum(step * rng.standard_normal((*batch, t_len, 3)), axis=-2))
    return tangent_perturb(clean, noise * rng.standard_normal((*batch, t_len, 3))), clean


def window_loop(t_len, kernel, mode):
    """Per-window (indices, weights) of a sequence of length T, written out as a loop:
    the definition of the edge modes of `smoothing.smooth`."""
    h = len(kernel) // 2
    out = []
    for t in range(t_len):
        idx, w = [], []
        for j in range(-h, h + 1):
            s = t + j
            if mode == "nearest":
                s = min(max(s, 0), t_len - 1)
            elif mode == "wrap":
                s = s % t_len
            elif mode == "truncate" and not 0 <= s < t_len:
                continue
            elif mode == "shrink" and abs(j) > min(t, t_len - 1 - t):
                continue
            idx.append(s)
            w.append(kernel[j + h])
        out.append((np.array(idx), np.array(w, np.float64)))
    return out
