"""Quaternion kernels on raw arrays: the functional layer under `SO3`.

Hamilton convention, scalar first (``wxyz``), unit quaternions. These take and return plain
arrays, so array code (averaging, smoothing, splines) can use them without wrapping and
unwrapping `SO3` objects. They do not check shapes and do not broadcast batch shapes of
different rank: pass arrays with equal batch shapes (the `SO3` methods do the checks and
the broadcasting).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from . import _numerics as nm

Array = jax.Array

__all__ = [
    "as_matrix",
    "canonical",
    "conjugate",
    "exp",
    "from_matrix",
    "log",
    "multiply",
    "normalize",
    "rotate",
    "rotate_inverse",
]


# whose batch shapes are already equal.


def _norm(q: Array) -> Array:
    """‖q‖ of (*, 4) arrays with a trailing axis of 1, written out (no reduction)."""
    w, x, y, z = q[..., 0:1], q[..., 1:2], q[..., 2:3], q[..., 3:4]
    return jnp.sqrt(w * w + x * x + y * y + z * z)


def canonical(q: Array) -> Array:
    """Flips q to −q where w < 0 (the canonical sign w ≥ 0); (*, 4) → (*, 4)."""
    return jnp.where(q[..., :1] < 0, -q, q)


def exp(omega: Array) -> Array:
    """exp: rotation vector (*, 3) → unit quaternion (*, 4), w ≥ 0; NaN-free gradients."""
    x, y, z = omega[..., 0], omega[..., 1], omega[..., 2]
    theta2 = x * x + y * y + z * z
    small = theta2 < nm.small_angle_threshold(omega.dtype)
    # Double where: the closed form never sees θ = 0, so its gradient cannot be NaN there.
    theta = jnp.sqrt(jnp.where(small, jnp.ones_like(theta2), theta2))
    sin_half, cos_half = nm.sincos(0.5 * theta)
    # Series: sin(θ/2)/θ ≈ ½ − θ²/48 + θ⁴/3840, cos(θ/2) ≈ 1 − θ²/8 + θ⁴/384.
    s = jnp.where(small, 0.5 - theta2 / 48.0 + theta2 * theta2 / 3840.0, sin_half / theta)
    c = jnp.where(small, 1.0 - theta2 / 8.0 + theta2 * theta2 / 384.0, cos_half)
    # Canonical sign (w ≥ 0): for 2π < θ < 4π (mod 4π) the half angle has cos < 0.
    s = jnp.where(c < 0, -s, s)
    c = jnp.abs(c)
    # Materialise the two scalars before assembling the output: otherwise XLA's CPU fusion
    # recomputes the whole scalar chain once per output component (measured 1.8× slower).
    s, c = jax.lax.optimization_barrier((s, c))
    return jnp.concatenate([c[..., None], s[..., None] * omega], axis=-1)


def log(q: Array) -> Array:
    """log: quaternion (*, 4), any sign and non-zero norm → rotation vector (*, 3), angle ≤ π."""
    # Components, not a reduction over the last axis: XLA's CPU backend turns small
    # reductions into library calls that split the computation into many passes.
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    sign = jnp.where(w < 0, -1.0, 1.0)  # log(q) = log(−q): work with w ≥ 0
    w = jnp.abs(w)
    n2 = x * x + y * y + z * z
    # ω = (θ/n) v with θ = 2 atan2(n, w), n = ‖v‖. For θ < π/8 (n < tan(π/16) w) write
    # θ/n = (2/w) · atan(z)/z with z = n/w: a polynomial in z², smooth at n = 0, with no
    # division by n. Elsewhere n ≥ sin(π/16)‖q‖ and the division is safe. Both branches
    # share one polynomial evaluation.
    near = n2 < (nm._TAN_PI_16**2) * (w * w)
    # Double where: each branch only sees arguments from its own region.
    ws = jnp.where(near, w, jnp.ones_like(w))
    n = jnp.sqrt(jnp.where(near, jnp.ones_like(n2), n2))
    z, base, far_flip = nm.atan2_reduce(n, w)
    poly = nm.atan_over_z(jnp.where(near, n2 / (ws * ws), z * z))
    half = base + z * poly
    half = jnp.where(far_flip, 0.5 * math.pi - half, half)
    factor = jnp.where(near, 2.0 / ws * poly, 2.0 * half / n)
    # As in exp: materialise the scalar before the (…, 3) product.
    factor = jax.lax.optimization_barrier(sign * factor)
    return factor[..., None] * q[..., 1:]


def multiply(p: Array, q: Array) -> Array:
    """Hamilton product p ⊗ q of (*, 4) arrays (not made canonical)."""
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def as_matrix(q: Array) -> Array:
    """Rotation matrices of unit quaternions; (*, 4) → (*, 3, 3)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = jnp.stack(
        [
            1.0 - 2.0 * (yy + zz),
            2.0 * (xy - wz),
            2.0 * (xz + wy),
            2.0 * (xy + wz),
            1.0 - 2.0 * (xx + zz),
            2.0 * (yz - wx),
            2.0 * (xz - wy),
            2.0 * (yz + wx),
            1.0 - 2.0 * (xx + yy),
        ],
        axis=-1,
    )
    return m.reshape((*q.shape[:-1], 3, 3))


def from_matrix(m: Array) -> Array:
    """Unit quaternions (w ≥ 0) of rotation matrices by Shepperd's method; (*, 3, 3) → (*, 4)."""
    # Shepperd (1978): of the four expressions 4w², 4x², 4y², 4z² pick the largest, so the
    # division is by a number ≥ 1 and nothing cancels. Each row below is 4 q_i · q.
    r00, r01, r02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    r10, r11, r12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    r20, r21, r22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    t0 = 1.0 + r00 + r11 + r22
    t1 = 1.0 + r00 - r11 - r22
    t2 = 1.0 - r00 + r11 - r22
    t3 = 1.0 - r00 - r11 + r22
    a, b, c = r21 - r12, r02 - r20, r10 - r01
    d, e, f = r01 + r10, r02 + r20, r12 + r21
    use0 = (t0 >= t1) & (t0 >= t2) & (t0 >= t3)
    use1 = ~use0 & (t1 >= t2) & (t1 >= t3)
    use2 = ~use0 & ~use1 & (t2 >= t3)

    def pick(k0, k1, k2, k3):
        return jnp.where(use0, k0, jnp.where(use1, k1, jnp.where(use2, k2, k3)))

    q = jnp.stack([pick(t0, a, b, c), pick(a, t1, d, e), pick(b, d, t2, f), pick(c, e, f, t3)], -1)
    # Dividing by the row's norm (= 2√t_i for a rotation) gives a unit quaternion for any
    # input; the chosen row is never near zero for a rotation matrix.
    q = q / _norm(q)
    return canonical(q)


def rotate(q: Array, p: Array) -> Array:
    """Rotates points: R p; q (*, 4) unit, p (*, 3), equal batch shapes."""
    # p' = p + w t + v × t with t = 2 v × p (unit q).
    w = q[..., :1]
    v = q[..., 1:]
    t = 2.0 * jnp.cross(v, p)
    return p + w * t + jnp.cross(v, t)


def conjugate(q: Array) -> Array:
    """The conjugate (the inverse of a unit quaternion); (*, 4) → (*, 4)."""
    return jnp.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


def normalize(q: Array) -> Array:
    """q/‖q‖ with the canonical sign w ≥ 0; (*, 4) → (*, 4). A zero q gives NaN."""
    return canonical(q / _norm(q))


def rotate_inverse(q: Array, p: Array) -> Array:
    """Rotates points by the inverse of q: Rᵀ p; q (*, 4), p (*, 3)."""
    return rotate(conjugate(q), p)
