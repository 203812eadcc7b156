"""Rotation-vector kinematics on raw arrays: hat, the SO(3) Jacobians and the rates of exp.

For a curve R(s) = R₀ exp([p(s)]×) the body angular velocity is ω = J_r(p) ṗ and the
body angular acceleration ω̇ = J_r(p) p̈ + C(p, ṗ), where C(p, ṗ) = (d/ds J_r(p(s))) ṗ
(Park & Ravani 1997; the same quantities drive scipy's ``RotationSpline``). Every spline
and the Gauss–Newton reductions use these functions; the matrix forms back the public
``lie.so3_*_jacobian*`` functions.

Conventions: J_l(ω) = I + (1 − cos θ)/θ² [ω]× + (θ − sin θ)/θ³ [ω]×² and
J_r(ω) = J_l(−ω), so exp(ω + δ) ≈ exp(J_l(ω) δ) exp(ω) ≈ exp(ω) exp(J_r(ω) δ);
J_l⁻¹(ω) = I − ½[ω]× + (1 − (θ/2) cot(θ/2))/θ² [ω]×², singular at θ = 2πk, k ≥ 1.
All coefficients are evaluated by series near θ = 0 with NaN-free gradients.

Shapes: rotation vectors and the vectors they act on (*, 3), matrices (*, 3, 3); batch
shapes of the arguments must be equal. Each function is `jax.jit`-compiled (as in
`lie.quaternion`: one kernel when called eagerly, inlined inside a caller's trace).
"""

from __future__ import annotations

from typing import cast

import jax.numpy as jnp
from jaxtyping import Array, Float

from . import _numerics as nm
from . import quaternion as quat
from .arrays import Matrix, Quaternion, Vector
from .compilation import kernel

__all__ = [
    "exp_rates",
    "hat",
    "jacobian_coefficients",
    "jl_apply",
    "jl_inv_apply",
    "jr_apply",
    "jr_derivative_apply",
    "jr_inv_apply",
    "left_jacobian",
    "left_jacobian_inverse",
    "screw",
    "twist_between",
]


@kernel
def hat(omega: Vector) -> Matrix:
    """[ω]×, the skew-symmetric matrix with [ω]× p = ω × p; (*, 3) → (*, 3, 3)."""
    x, y, z = omega[..., 0], omega[..., 1], omega[..., 2]
    o = jnp.zeros_like(x)
    m = jnp.stack([o, -z, y, z, o, -x, -y, x, o], axis=-1)
    return m.reshape((*omega.shape[:-1], 3, 3))


def _theta2(p: Vector) -> Float[Array, "*batch"]:
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    return x * x + y * y + z * z


def _matrix(omega: Vector, c1: Float[Array, "*batch"], c2: Float[Array, "*batch"]) -> Matrix:
    """I + c1 [ω]× + c2 [ω]×²."""
    k = hat(omega)
    eye = jnp.broadcast_to(jnp.eye(3, dtype=omega.dtype), k.shape)
    return eye + c1[..., None, None] * k + c2[..., None, None] * (k @ k)


def _jr_apply(p: Vector, v: Vector, f1: Array, f2: Array) -> Vector:
    """v − f1 p × v + f2 p × (p × v) for coefficients f1, f2 of shape (*batch, 1)."""
    pxv = jnp.cross(p, v)
    return v - f1 * pxv + f2 * jnp.cross(p, pxv)


def _jr_derivative_apply(p: Vector, pd: Vector, g1: Array, g2: Array, f2: Array) -> Vector:
    """C(p, ṗ) from its coefficients g₁, g₂, (θ − sin θ)/θ³, each (*batch, 1)."""
    dp = jnp.sum(p * pd, axis=-1, keepdims=True)
    pxd = jnp.cross(p, pd)
    return -dp * g1 * pxd + dp * g2 * jnp.cross(p, pxd) + f2 * jnp.cross(pd, pxd)


# The four maps below hold for every finite rotation vector: for θ ≥ 1 they work with the
# unit axis and coefficients c·θᵏ (`lie._numerics.large_angle_scale`), so neither θ³ nor
# ωωᵀ overflows: J_l(ω) → the projection n̂n̂ᵀ as θ → ∞, and J_l⁻¹ stays finite (its
# entries grow like θ). Below θ = 1 they are the series in ω, as everywhere else.


@kernel
def left_jacobian(omega: Vector) -> Matrix:
    """J_l(ω), shape (*, 3, 3); J_r(ω) = J_l(−ω). Finite for every finite ω."""
    t2 = _theta2(omega)
    e, half, rho, _ = nm.large_angle_scale(omega, t2)
    c = nm.coefficients(t2, "one_minus_cos", "t_minus_sin", scale=(half, rho, (1, 2)))
    return _matrix(e, c[0], c[1])


@kernel
def left_jacobian_inverse(omega: Vector) -> Matrix:
    """J_l⁻¹(ω), shape (*, 3, 3); J_r⁻¹(ω) = J_l⁻¹(−ω). Finite for every finite ω
    except θ = 2πk (k ≥ 1)."""
    t2 = _theta2(omega)
    e, half, rho, _ = nm.large_angle_scale(omega, t2)
    h = nm.coefficients(t2, "left_jacobian_inverse", scale=(half, rho, (2,)))[0]
    return _matrix(e, -half, h)


@kernel
def jr_apply(p: Vector, v: Vector) -> Vector:
    """J_r(p) v = v − (1 − cos θ)/θ² p × v + (θ − sin θ)/θ³ p × (p × v); every finite p."""
    t2 = _theta2(p)
    e, half, rho, _ = nm.large_angle_scale(p, t2)
    f1, f2 = nm.coefficients(
        t2, "one_minus_cos", "t_minus_sin", stacked=False, scale=(half, rho, (1, 2))
    )
    return _jr_apply(e, v, f1[..., None], f2[..., None])


@kernel
def jr_inv_apply(p: Vector, v: Vector) -> Vector:
    """J_r⁻¹(p) v = v + ½ p × v + (1 − (θ/2) cot(θ/2))/θ² p × (p × v); every finite p."""
    t2 = _theta2(p)
    e, half, rho, _ = nm.large_angle_scale(p, t2)
    h = nm.coefficients(t2, "left_jacobian_inverse", stacked=False, scale=(half, rho, (2,)))[0]
    pxv = jnp.cross(e, v)
    return v + half[..., None] * pxv + h[..., None] * jnp.cross(e, pxv)


@kernel
def jl_apply(omega: Vector, v: Vector) -> Vector:
    """J_l(ω) v = J_r(−ω) v (e.g. the translation t = J_l(ω) v of SE(3)'s exp)."""
    return jr_apply(-omega, v)


@kernel
def jl_inv_apply(omega: Vector, v: Vector) -> Vector:
    """J_l⁻¹(ω) v = J_r⁻¹(−ω) v (e.g. v = J_l⁻¹(ω) t of SE(3)'s log)."""
    return jr_inv_apply(-omega, v)


@kernel
def jr_derivative_apply(p: Vector, pd: Vector) -> Vector:
    """C(p, ṗ) = (d/ds J_r(p(s))) ṗ, the quadratic term of the angular acceleration.

    C = −(pᵀṗ) g₁ p × ṗ + (pᵀṗ) g₂ p × (p × ṗ) + (θ − sin θ)/θ³ ṗ × (p × ṗ) with
    g₁ = (2 cos θ + θ sin θ − 2)/θ⁴ and g₂ = (3 sin θ − θ cos θ − 2θ)/θ⁵
    (Park & Ravani 1997).
    """
    c = nm.coefficients(_theta2(p), "pr_alpha1", "pr_alpha2", "t_minus_sin")
    return _jr_derivative_apply(p, pd, c[0][..., None], c[1][..., None], c[2][..., None])


@kernel
def jacobian_coefficients(p: Vector) -> Array:
    """The scalar coefficients of J_r(p), J_r(p)⁻¹ and C(p, ·), from one θ and one sincos.

    With K = [p]×: J_r = I − f₁K + f₂K², J_r⁻¹ = I + ½K + hK² and
    C(p, x) = (pᵀx)(−f₂I − g₁K + g₂K²) x + f₂|x|² p (`jr_derivative_apply`), where
    f₁ = (1 − cos θ)/θ², f₂ = (θ − sin θ)/θ³, g₁ = (2 cos θ + θ sin θ − 2)/θ⁴,
    g₂ = (3 sin θ − θ cos θ − 2θ)/θ⁵ and h = (1 − (θ/2) cot(θ/2))/θ² (singular at
    θ = 2πk, k ≥ 1). For code that assembles these operators itself (the Park–Ravani
    solve); series near θ = 0, NaN-free gradients.

    Arguments:
        p: rotation vectors, shape (*, 3).

    Returns:
        (f₁, f₂, g₁, g₂, h) stacked on a leading axis, shape (5, *).
    """
    names = ("one_minus_cos", "t_minus_sin", "pr_alpha1", "pr_alpha2", "left_jacobian_inverse")
    return cast(Array, nm.coefficients(_theta2(p), *names))


@kernel
def exp_rates(p: Vector, pd: Vector, pdd: Vector) -> tuple[Vector, Vector]:
    """Body angular velocity and acceleration of R₀ exp([p(s)]×) from p, ṗ, p̈.

    Returns:
        (ω, ω̇) = (J_r(p) ṗ, J_r(p) p̈ + C(p, ṗ)), each (*, 3), in units of s.
    """
    names = ("one_minus_cos", "t_minus_sin", "pr_alpha1", "pr_alpha2")
    c = nm.coefficients(_theta2(p), *names)
    f1, f2, g1, g2 = (c[k][..., None] for k in range(4))
    omega_dot = _jr_apply(p, pdd, f1, f2) + _jr_derivative_apply(p, pd, g1, g2, f2)
    return _jr_apply(p, pd, f1, f2), omega_dot


@kernel
def twist_between(q0: Quaternion, p0: Vector, q1: Quaternion, p1: Vector) -> tuple[Vector, Vector]:
    """log(T₀⁻¹T₁) of poses given as (quaternion, translation) pairs: the twist (v, ω) in
    T₀'s frame, returned as (ω, v), each (*, 3).

    ω = log(q₀⁻¹q₁) (the shorter arc) and v = J_l⁻¹(ω) R₀ᵀ(p₁ − p₀) (docs/design.md §3).
    Raw arrays of equal batch shapes.
    """
    omega = quat.log_relative(q0, q1)
    return omega, jl_inv_apply(omega, quat.rotate_inverse(q0, p1 - p0))


@kernel
def screw(
    q0: Quaternion, p0: Vector, omega: Vector, v: Vector, w: Float[Array, "*batch"]
) -> tuple[Quaternion, Vector]:
    """T₀ exp(w ξ) for the twist ξ = (v, ω) in T₀'s frame: (quaternion (*, 4), translation
    (*, 3)), the quaternion canonical.

    exp(w ξ) = (exp(w ω), J_l(w ω) w v) (docs/design.md §3), so the translation is
    p₀ + R₀ J_l(w ω) w v: the screw motion from T₀ along ξ. Raw arrays of equal batch
    shapes.
    """
    wb = w[..., None]
    wo = wb * omega
    q = quat.canonical(quat.multiply(q0, quat.exp(wo)))
    return q, p0 + quat.rotate(q0, jl_apply(wo, wb * v))


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
