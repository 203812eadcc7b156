"""The raw quaternion layer: every quaternion and rotation-vector map, on plain arrays.

Hamilton convention, scalar first (``wxyz``). These functions take and return plain
arrays, so array code (the groups, splines, averaging, smoothing) calls them directly,
without wrapping values in `SO3` objects. They do not validate their input and do not
broadcast batch shapes of different rank: pass arrays whose batch shapes are equal (the
`SO3` methods check and broadcast). The groups, `lie.kinematics`, `splines` and
`smoothing` all compute with these kernels; nothing else in the project writes a
quaternion product, exp or log.

Shapes: quaternions (*, 4), rotation vectors (*, 3), matrices (*, 3, 3), points (*, 3).

Each function is a `jax.jit`-compiled program: called eagerly it runs as one compiled
kernel (compiled once per shape and dtype) instead of dozens of separately dispatched
operations; called inside another traced function it is inlined, so XLA fuses it with
its neighbours as usual.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from . import _numerics as nm
from .arrays import Quaternion, Vector
from .compilation import kernel

__all__ = [
    "angle",
    "as_matrix",
    "canonical",
    "compose",
    "conjugate",
    "exp",
    "from_matrix",
    "log",
    "log_factor",
    "log_relative",
    "multiply",
    "normalize",
    "relative",
    "rotate",
    "rotate_inverse",
]


@kernel
def canonical(q: Quaternion) -> Quaternion:
    """Flips q to −q where w < 0 (the canonical sign w ≥ 0); (*, 4) → (*, 4)."""
    return jnp.where(q[..., :1] < 0, -q, q)


@kernel
def conjugate(q: Quaternion) -> Quaternion:
    """The conjugate (the inverse of a unit quaternion); (*, 4) → (*, 4)."""
    return jnp.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


@kernel
def multiply(p: Quaternion, q: Quaternion) -> Quaternion:
    """Hamilton product p ⊗ q of (*, 4) arrays (sign not made canonical)."""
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


@kernel
def compose(p: Quaternion, q: Quaternion) -> Quaternion:
    """The product of rotations p ⊗ q, returned as a unit quaternion with w ≥ 0; (*, 4).

    The Hamilton product of two unit quaternions has norm 1 only to rounding, and the
    error grows without bound along a chain of products (R = R r R repeated); so the
    product is rescaled by one reciprocal square root of its squared norm, which keeps
    every result within a few ulp of the unit sphere. For unit inputs this changes the
    product by rounding only, and the derivative along the sphere is the product's.
    """
    r = multiply(p, q)
    w, x, y, z = r[..., 0:1], r[..., 1:2], r[..., 2:3], r[..., 3:4]
    r = r * jax.lax.rsqrt(w * w + x * x + y * y + z * z)
    return canonical(r)


@kernel
def relative(p: Quaternion, q: Quaternion) -> Quaternion:
    """p⁻¹ ⊗ q for unit quaternions (the rotation from p to q in p's frame); (*, 4)."""
    return multiply(conjugate(p), q)


@kernel
def normalize(q: Quaternion) -> Quaternion:
    """q/‖q‖ with the canonical sign w ≥ 0; (*, 4) → (*, 4).

    Robust at extreme magnitudes: q is first divided by its largest component (a power of
    two would do as well), so neither ‖q‖² of a 1e200 quaternion overflows nor that of a
    1e-200 one underflows. A zero or non-finite q gives NaN.
    """
    a = jnp.abs(q)
    m = jnp.maximum(jnp.maximum(a[..., 0:1], a[..., 1:2]), jnp.maximum(a[..., 2:3], a[..., 3:4]))
    # Scale by 2^-e (exact) with m = f·2^e, f in [½, 1): applied as two factors 2^-(e//2)
    # and 2^-(e - e//2), each a normal number, because 1/m itself is subnormal for m near
    # the largest float and the CPU flushes subnormals to zero. m = 0 (a zero quaternion)
    # or a non-finite q gives NaN below, the documented result.
    _, e = jnp.frexp(m)
    half = e // 2
    s = q * jnp.ldexp(jnp.ones_like(m), -half) * jnp.ldexp(jnp.ones_like(m), half - e)
    return canonical(s / _norm(s))


def _norm(q: Quaternion) -> Float[Array, "*batch 1"]:
    """‖q‖ of (*, 4) arrays with a trailing axis of 1, written out (no reduction).

    XLA's CPU backend turns small reductions into library calls that split a fused
    computation into several passes; four products and three sums stay in one.
    """
    w, x, y, z = q[..., 0:1], q[..., 1:2], q[..., 2:3], q[..., 3:4]
    return jnp.sqrt(w * w + x * x + y * y + z * z)


@kernel
def exp(omega: Vector) -> Quaternion:
    """exp: rotation vector (*, 3) → unit quaternion (*, 4) with w ≥ 0; NaN-free gradients.

    q = (cos θ/2, sin(θ/2)/θ · ω). Any finite ω gives a unit quaternion: angles beyond
    what the dtype can resolve still give a point on the unit sphere.
    """
    x, y, z = omega[..., 0], omega[..., 1], omega[..., 2]
    theta2 = x * x + y * y + z * z
    small = theta2 < nm.tolerance(omega.dtype, "small_angle")
    # Double where: the closed form never sees θ = 0, so its gradient cannot be NaN there.
    theta = jnp.sqrt(jnp.where(small, jnp.ones_like(theta2), theta2))
    # θ² overflows for finite ω beyond ~1e154 (f64) / 1e19 (f32): there θ/2 and the unit
    # axis n̂ come from ω scaled by a power of two (`_numerics.large_angle_scale`)
    # and the vector part is sin(θ/2) n̂ (sin(θ/2)/θ itself underflows near the largest
    # floats), so every finite ω still gives a unit quaternion. Elsewhere e = ω.
    huge = jnp.isinf(theta2)
    e, half, _, _ = nm.large_angle_scale(
        omega, jnp.where(huge, theta2, jnp.zeros_like(theta2)), store=False
    )
    sin_half, cos_half = nm.sincos(jnp.where(huge, half, 0.5 * theta))
    # Series: sin(θ/2)/θ ≈ ½ − θ²/48 + θ⁴/3840, cos(θ/2) ≈ 1 − θ²/8 + θ⁴/384.
    den = jnp.where(huge, jnp.ones_like(theta), theta)
    s = jnp.where(small, 0.5 - theta2 / 48.0 + theta2 * theta2 / 3840.0, sin_half / den)
    c = jnp.where(small, 1.0 - theta2 / 8.0 + theta2 * theta2 / 384.0, cos_half)
    # Canonical sign (w ≥ 0): for 2π < θ < 4π (mod 4π) the half angle has cos < 0.
    s = jnp.where(c < 0, -s, s)
    c = jnp.abs(c)
    # Materialise the two scalars before assembling the output, and the output's components
    # before stacking them: otherwise XLA's CPU fusion recomputes the whole scalar chain
    # once per output component (docs/design.md §6.2).
    s, c = nm.materialize((s, c))
    ex, ey, ez = e[..., 0], e[..., 1], e[..., 2]
    return jnp.stack(nm.materialize((c, s * ex, s * ey, s * ez)), axis=-1)


@kernel
def log_factor(w: Float[Array, "*batch"], n2: Float[Array, "*batch"]) -> Float[Array, "*batch"]:
    """s = θ/‖v‖ for a quaternion (w, v) with w ≥ 0 and ‖v‖² = n2, so that log(q) = s · v.

    θ = 2 atan2(‖v‖, w) is the rotation angle of q, for any positive scale of q. Smooth and
    NaN-free (value and gradients) at ‖v‖ = 0 and at w = 0 (θ = π). For code that works
    on quaternion components (four (N,) arrays) instead of (N, 4) arrays.

    Arguments:
        w: scalar parts, ≥ 0, shape (*batch,).
        n2: squared norms of the vector parts, shape (*batch,).

    Returns:
        s, shape (*batch,).
    """
    return nm.log_factor(w, n2)


@kernel
def log(q: Quaternion) -> Vector:
    """log: quaternion (*, 4), any sign → rotation vector (*, 3), angle ≤ π.

    Scale invariant for norms whose square is a normal float (‖q‖ from ~1e-19 to 1e19 in
    float32, 1e-154 to 1e154 in float64: the kernel forms ‖v‖², unscaled, to stay cheap);
    normalise other quaternions first (`normalize` works at any finite non-zero norm). At
    exactly π the axis sign is the one of the stored quaternion's vector part.
    """
    # Components, not a reduction over the last axis (see `_norm`).
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    sign = jnp.where(w < 0, -1.0, 1.0)  # log(q) = log(−q): work with w ≥ 0
    factor = sign * nm.log_factor(jnp.abs(w), x * x + y * y + z * z)
    # As in exp: materialise the scalar, and the components before stacking them.
    factor = nm.materialize(factor)
    return jnp.stack(nm.materialize((factor * x, factor * y, factor * z)), axis=-1)


@kernel
def log_relative(p: Quaternion, q: Quaternion) -> Vector:
    """log(p⁻¹ q): the rotation vector from p to q in p's frame, angle ≤ π; (*, 4) → (*, 3).

    For consecutive keys of a sequence ``k`` (*, N, 4): ``log_relative(k[..., :-1, :],
    k[..., 1:, :])``.
    """
    return log(relative(p, q))


@kernel
def angle(q: Quaternion) -> Float[Array, "*batch"]:
    """The rotation angle θ = 2 atan2(‖v‖, |w|) ∈ [0, π] of q (*, 4), at any scale whose
    square is a normal float (as `log`).

    Its gradient at θ = 0 is 0 (not NaN); a non-finite q gives NaN.
    """
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    n2 = x * x + y * y + z * z
    zero = n2 == 0
    # Double where: √n2 has an infinite derivative at 0.
    n = jnp.where(zero, jnp.zeros_like(n2), jnp.sqrt(jnp.where(zero, jnp.ones_like(n2), n2)))
    out = nm.log_factor(jnp.abs(w), n2) * n
    finite = jnp.isfinite(w) & jnp.isfinite(n2)
    return jnp.where(finite, out, jnp.nan)


@kernel
def as_matrix(q: Quaternion) -> Float[Array, "*batch 3 3"]:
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


@kernel
def from_matrix(m: Float[Array, "*batch 3 3"]) -> Quaternion:
    """Unit quaternions (w ≥ 0) of rotation matrices by Shepperd's method; (*, 3, 3) → (*, 4).

    The input is assumed to be a rotation (`lie.SO3.from_matrix` checks and refuses
    others). For a nearly orthogonal matrix the result is a unit quaternion close to it.
    """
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
    return canonical(q / _norm(q))


@kernel
def rotate(q: Quaternion, p: Vector) -> Vector:
    """Rotates points, R p; q (*, 4) unit, p (*, 3), equal batch shapes."""
    # p' = p + w t + v × t with t = 2 v × p (unit q).
    w = q[..., :1]
    v = q[..., 1:]
    t = 2.0 * jnp.cross(v, p)
    return p + w * t + jnp.cross(v, t)


@kernel
def rotate_inverse(q: Quaternion, p: Vector) -> Vector:
    """Rotates points by the inverse of q, Rᵀ p; q (*, 4) unit, p (*, 3)."""
    w = q[..., :1]
    v = -q[..., 1:]
    t = 2.0 * jnp.cross(v, p)
    return p + w * t + jnp.cross(v, t)


@kernel
def unit_log_terms(w: Float[Array, "*batch"]) -> tuple[Array, Array]:
    """(s(w), κ(w)) of a *unit* quaternion (w, v), w = cos(θ/2) ∈ [0, 1], as polynomials.

    s = θ/‖v‖ = 2 acos(w)/√(1 − w²) is `log_factor` (log(q) = s·v) and κ = (1 − s·w/2)/
    (1 − w²) = c(θ)s² the coefficient of v vᵀ in the Hessian of ½θ² (docs/design.md §5.2).
    Both are analytic near [0, 1] (singular at w = −1), so each is its Chebyshev
    interpolant in x = 1 − 2w, in monomial form (computed in extended precision; positive
    coefficients, so Horner's rule is well conditioned): no division, square root or branch,
    which XLA's CPU backend fuses with the rest of a pass over the data (§6.2). Relative
    accuracy on [0, 1]: s 6.6e-16 (degree 20, float64), 1.6e-7 (degree 8, float32); κ 5e-11
    (degree 14), 1.5e-6 (degree 8). For ‖q‖ = 1 to rounding only (a deviation ε gives O(ε)).
    """
    s_c: tuple[float, ...]
    k_c: tuple[float, ...]
    if jnp.dtype(w.dtype).itemsize <= 4:
        s_c = (2.4183991523122903, 0.5271987895457335, 0.13946590947165807, 0.03969404922428946,
               0.011729537848781058, 0.0034761966789566326, 0.0010674077127573655,
               0.00042710668675654, 0.0001342606967110374)  # fmt: skip
        k_c = (0.52720028256257, 0.278927784907833, 0.11902113873979198, 0.04695886886039559,
               0.017752311249746577, 0.006306109156891173, 0.0022894683417035273,
               0.0011399400820759219, 0.0004032455567832413)  # fmt: skip
    else:
        s_c = (2.4183991523122907, 0.5272002825625717, 0.13946638410410991, 0.03967429384493588,
               0.011723257949552668, 0.003545856921632065, 0.0010895479798993658,
               0.00033861990660572074, 0.00010614738746549752, 3.349820118867104e-05,
               1.0628630961913453e-05, 3.387605002969069e-06, 1.0836153665292007e-06,
               3.470283205706981e-07, 1.116239145479175e-07, 3.696460188029224e-08,
               1.1997443498728804e-08, 3.06439207175086e-09, 9.589908417393208e-10,
               6.956451359123068e-10, 2.3490155586376597e-10)  # fmt: skip
        k_c = (0.5272002825625698, 0.2789327684795331, 0.11902288162807369, 0.04689302170112585,
               0.01772928114252772, 0.006537396083684132, 0.002370376438074399,
               0.0008486709058199626, 0.0003013099474839891, 0.00010750005180946885,
               3.767729795884055e-05, 1.1478121199447355e-05, 3.996287846990398e-06,
               2.497969660155115e-06, 8.613550934000132e-07)  # fmt: skip
    x = 1.0 - 2.0 * w
    return nm.horner(x, s_c), nm.horner(x, k_c)


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
