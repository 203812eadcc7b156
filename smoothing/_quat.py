"""Private quaternion kernels used by the averaging code.

Conventions (as in DESIGN.md §1 and the lie/ contract): Hamilton unit quaternions stored
scalar first, ``wxyz``; rotation vectors ω with ‖ω‖ = angle; right perturbation R·exp(δ).

These work on raw ``(*batch, 4)`` arrays rather than on ``lie.SO3`` objects so that the
averaging and smoothing kernels are plain elementwise array code that XLA fuses into a few
passes over the data (a pytree per operation costs nothing under jit, but the arrays also
let the code accept quaternions whose norm is not exactly 1: see ``qlog``).
"""

from __future__ import annotations

import jax.numpy as jnp

# The shared kernels come from lie (re-exported under the names this package uses).
from lie.quaternion import canonical as canonical
from lie.quaternion import conjugate as qconj  # noqa: F401
from lie.quaternion import multiply as qmul  # noqa: F401


def small_threshold(dtype) -> float:
    """Threshold on θ² (or ‖v‖²) below which the Taylor branches are used.

    float32 ≈ 1e-5 and float64 ≈ 1e-10 (DESIGN.md §2): there the truncated series is exact
    to working precision, and the exact formula starts losing digits below it.
    """
    return 1e-10 if jnp.finfo(dtype).bits >= 64 else 1e-5


def normalize(q):
    """q / ‖q‖ for (*, 4) arrays (no special case: callers guarantee ‖q‖ > 0)."""
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


def qexp(omega):
    """exp: rotation vector (*, 3) -> unit quaternion (*, 4).

    q = (cos θ/2, sin(θ/2)/θ · ω); series from DESIGN.md §2 for small θ².
    """
    theta2 = jnp.sum(omega * omega, axis=-1)
    small = theta2 < small_threshold(omega.dtype)
    # Double-where: keep the unused branch finite so that its gradient is not NaN.
    t2_safe = jnp.where(small, jnp.ones_like(theta2), theta2)
    theta = jnp.sqrt(t2_safe)
    half = 0.5 * theta
    cos_exact = jnp.cos(half)
    sinc_exact = jnp.sin(half) / theta
    cos_series = 1.0 - theta2 / 8.0 + theta2 * theta2 / 384.0
    sinc_series = 0.5 - theta2 / 48.0 + theta2 * theta2 / 3840.0
    w = jnp.where(small, cos_series, cos_exact)
    s = jnp.where(small, sinc_series, sinc_exact)
    return jnp.concatenate([w[..., None], s[..., None] * omega], axis=-1)


def log_scale(w, n2):
    """s = θ/‖v‖ with θ = 2·atan2(‖v‖, w), for w ≥ 0 (*,) and n2 = ‖v‖² (*,).

    So that log(q) = s·v. Near ‖v‖ = 0 the series 2/w·(1 − ‖v‖²/(3w²)) (DESIGN.md §2).
    The half angle atan2(n, w) is computed as one ``atan`` of min(n, w)/max(n, w) ∈ [0, 1]
    (then π/2 − atan(w/n) when n > w): the same value, about twice as fast as ``atan2``
    on CPU, and finite gradients at w = 0 (θ = π).
    """
    small = n2 < small_threshold(w.dtype) * w * w
    # Double-where: keep the unused branch finite so that its gradient is not NaN.
    n2_safe = jnp.where(small, jnp.ones_like(n2), n2)
    n = jnp.sqrt(n2_safe)
    w_safe = jnp.where(small, w, jnp.ones_like(w))
    big = n > w
    ratio = jnp.where(big, w, n) / jnp.where(big, n, w)
    at = jnp.arctan(ratio)
    half = jnp.where(big, 0.5 * jnp.pi - at, at)
    exact = 2.0 * half / n
    series = 2.0 / w_safe * (1.0 - n2 / (3.0 * w_safe * w_safe))
    return jnp.where(small, series, exact)


def qlog(q):
    """log: quaternion (*, 4) -> rotation vector (*, 3) with angle in [0, π].

    θ = 2·atan2(‖v‖, w) after making w ≥ 0, ω = θ/‖v‖ · v (DESIGN.md §2). The formula is
    invariant to the scale of q, so a quaternion that is not exactly unit gives the log of
    its normalised rotation.
    """
    q = canonical(q)
    v = q[..., 1:]
    return log_scale(q[..., 0], jnp.sum(v * v, axis=-1))[..., None] * v


def as_matrix(q):
    """Rotation matrix (*, 3, 3) of a unit quaternion (*, 4) (standard Hamilton formula)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def from_matrix(m):
    """Unit quaternion (*, 4), w ≥ 0, of a rotation matrix (*, 3, 3).

    Shepperd's method (DESIGN.md §2): compute the four candidates 4·q_i·q and keep the one
    built on the largest of (tr, R00, R11, R22), which is never small.
    """
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    cands = jnp.stack(
        [
            jnp.stack([1 + tr, m21 - m12, m02 - m20, m10 - m01], axis=-1),
            jnp.stack([m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20], axis=-1),
            jnp.stack([m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21], axis=-1),
            jnp.stack([m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], axis=-1),
        ],
        axis=-2,
    )
    diag = jnp.stack([tr, m00, m11, m22], axis=-1)
    best = jnp.argmax(diag, axis=-1)
    q = jnp.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    return canonical(normalize(q))


def left_jacobian_inverse(omega):
    """J_l⁻¹(ω) (*, 3, 3) = I − ½[ω]× + (1 − (θ/2)cot(θ/2))/θ² [ω]×² (DESIGN.md §2).

    The coefficient's series is 1/12 + θ²/720 + θ⁴/30240.
    """
    theta2 = jnp.sum(omega * omega, axis=-1)
    small = theta2 < small_threshold(omega.dtype)
    # Double-where: keep the unused branch finite so that its gradient is not NaN.
    t2_safe = jnp.where(small, jnp.ones_like(theta2), theta2)
    theta = jnp.sqrt(t2_safe)
    half = 0.5 * theta
    exact = (1.0 - half * jnp.cos(half) / jnp.sin(half)) / t2_safe
    series = 1.0 / 12.0 + theta2 / 720.0 + theta2 * theta2 / 30240.0
    c = jnp.where(small, series, exact)
    k = hat(omega)
    eye = jnp.broadcast_to(jnp.eye(3, dtype=omega.dtype), k.shape)
    return eye - 0.5 * k + c[..., None, None] * (k @ k)


def hat(omega):
    """[ω]× (*, 3, 3) of a (*, 3) vector."""
    x, y, z = omega[..., 0], omega[..., 1], omega[..., 2]
    zero = jnp.zeros_like(x)
    return jnp.stack(
        [
            jnp.stack([zero, -z, y], axis=-1),
            jnp.stack([z, zero, -x], axis=-1),
            jnp.stack([-y, x, zero], axis=-1),
        ],
        axis=-2,
    )
