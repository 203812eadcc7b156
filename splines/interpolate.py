"""Two-point interpolation on SO(3) and SE(3), and Shoemake's Bézier curves.

- `slerp`: the SO(3) geodesic R_a exp(w log(R_aᵀR_b)) (Shoemake 1985).
- `se3_geodesic`: the SE(3) geodesic T₁ exp(w log(T₁⁻¹T₂)), a screw motion.
- `se3_decoupled`: slerp of the rotation and a straight line for a chosen body point (what a
  free rigid body does: its centre of mass moves on a straight line; docs/design.md §3).
- `bezier`: de Casteljau's algorithm with slerp (Shoemake 1985), any degree.

Batch shapes broadcast like numpy; quaternions on output have w ≥ 0. The raw-array forms
(`slerp_wxyz`, `screw_wxyz`) work on equal batch shapes and are what the
time-indexed splines call.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

import lie
from lie import kinematics as kin
from lie import quaternion as quat
from lie.compilation import kernel

__all__ = [
    "bezier",
    "scaled",
    "screw_wxyz",
    "se3_decoupled",
    "se3_geodesic",
    "slerp",
    "slerp_rates",
    "slerp_wxyz",
]


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)


Quaternion = Float[Array, "*batch 4"]
Vector = Float[Array, "*batch 3"]


def _weights(w: Any, dtype) -> Array:
    w = jnp.asarray(w)
    if not jnp.issubdtype(w.dtype, jnp.floating) and not jnp.issubdtype(w.dtype, jnp.integer):
        raise ValueError(f"`w` must be real, got dtype {w.dtype}")
    return w.astype(dtype)


def _check(x: Any, name: str, group: type) -> None:
    if not isinstance(x, group):
        raise ValueError(f"`{name}` must be a lie.{group.__name__}, got {type(x).__name__}")
    lie.checks.check_group(x, name)


def _pair(a: Any, b: Any, w: ArrayLike, names: tuple[str, str], group: type):
    """Checks a pair of group arguments and a weight: (dtype, w, pair shape, full shape)."""
    _check(a, names[0], group)
    _check(b, names[1], group)
    dtype = jnp.result_type(a.dtype, b.dtype)
    w = _weights(w, dtype)
    pair = lie.checks.broadcast_batch(names[0], a.batch_shape, names[1], b.batch_shape)
    shape = lie.checks.broadcast_batch(" and ".join(names), pair, "w", w.shape)
    return dtype, w, pair, shape


def slerp_wxyz(qa: Quaternion, r: Vector, w: Float[Array, "*batch"]) -> Quaternion:
    """q_a exp(w r) with w ≥ 0 on output: the slerp from q_a along r = log(q_a⁻¹q_b).

    Raw arrays of equal batch shapes: qa (*, 4), r (*, 3), w (*,).
    """
    return quat.canonical(quat.multiply(qa, quat.exp(scaled(w, r))))


def scaled(w: Float[Array, "*batch"], v: Vector) -> Vector:
    """w · v for weights w (*,) and vectors v (*, 3), written per component.

    The same values as ``w[..., None] * v``. Written per component, an exp that consumes
    it compiles on the CPU to fewer passes over its points than with the broadcast
    product (so Squad and the Bézier spline evaluate faster).

    Arguments:
        w: weights, shape (*batch,).
        v: vectors, shape (*batch, 3).

    Returns:
        w · v, shape (*batch, 3).
    """
    return jnp.stack([w * v[..., k] for k in range(v.shape[-1])], axis=-1)


def slerp_rates(
    a: Quaternion,
    b: Quaternion,
    s: Float[Array, "*batch"],
    rates_a: tuple[Vector | None, ...],
    rates_b: tuple[Vector | None, ...],
    rates_s: tuple[Float[Array, "*batch"] | None, ...],
    order: int,
) -> tuple[Quaternion, tuple[Vector, ...]]:
    """S = a exp(s log(a⁻¹b)) for moving a, b and s, with its body rates up to `order`.

    With Z = a⁻¹b, L = log Z, φ = sL and E = exp(φ) (so S = aE), body rates compose as
    ω_Z = ω_b − R_Zᵀω_a, ω̇_Z = ω̇_b − R_Zᵀω̇_a + ω_Z × R_Zᵀω_a;
    L̇ = J_r⁻¹(L) ω_Z, L̈ = J_r⁻¹(L)(ω̇_Z − C(L, L̇)) (Park & Ravani 1997);
    ω_S = R_Eᵀω_a + J_r(φ)φ̇, ω̇_S = R_Eᵀω̇_a − ω_E × R_Eᵀω_a + J_r(φ)φ̈ + C(φ, φ̇)
    with ω_E = J_r(φ)φ̇. This is the level of a de Casteljau or squad curve.

    Arguments:
        a, b: the end points (not canonical), shape (*, 4).
        s: the weight, shape (*,).
        rates_a, rates_b: (ω, ω̇) of the end points, each (*, 3) or None for zero, at
            least `order` of them.
        rates_s: (ṡ, s̈), each (*,) or None for zero.
        order: 0, 1 or 2.

    Returns:
        (S (*, 4) not canonical, (ω_S, ω̇_S)[:order]).
    """
    z = quat.relative(a, b)
    lz = quat.log(z)
    phi = scaled(s, lz)
    e = quat.exp(phi)
    out = quat.multiply(a, e)
    if order == 0:
        return out, ()
    wa, wb, ds = rates_a[0], rates_b[0], rates_s[0]
    ra = None if wa is None else quat.rotate_inverse(z, wa)
    wz = (jnp.zeros_like(lz) if wb is None else wb) - (0.0 if ra is None else ra)
    dl = kin.jr_inv_apply(lz, wz)
    dphi = scaled(s, dl) if ds is None else scaled(ds, lz) + scaled(s, dl)
    we = kin.jr_apply(phi, dphi)
    re = None if wa is None else quat.rotate_inverse(e, wa)
    w = we if re is None else re + we
    if order == 1:
        return out, (w,)
    dwa, dwb, dds = rates_a[1], rates_b[1], rates_s[1]
    dwz = jnp.zeros_like(lz) if dwb is None else dwb
    if dwa is not None:
        dwz = dwz - quat.rotate_inverse(z, dwa)
    if ra is not None:
        dwz = dwz + jnp.cross(wz, ra)
    ddl = kin.jr_inv_apply(lz, dwz - kin.jr_derivative_apply(lz, dl))
    ddphi = scaled(s, ddl)
    if ds is not None:
        ddphi = ddphi + scaled(2.0 * ds, dl)
    if dds is not None:
        ddphi = ddphi + scaled(dds, lz)
    dw = kin.jr_apply(phi, ddphi) + kin.jr_derivative_apply(phi, dphi)
    if re is not None:
        dw = dw - jnp.cross(we, re)
    if dwa is not None:
        dw = dw + quat.rotate_inverse(e, dwa)
    return out, (w, dw)


#: T₁ exp(w ξ) for the twist ξ = (v, ω) in T₁'s frame, as (quaternion, translation): the
#: screw motion, `lie.kinematics.screw`.
screw_wxyz = kin.screw


def slerp(a: lie.SO3, b: lie.SO3, w: ArrayLike) -> lie.SO3:
    """Spherical linear interpolation a (a⁻¹b)^w = R_a exp(w log(R_aᵀ R_b)).

    Takes the shorter arc (the relative rotation's angle is in [0, π]), so a quaternion and
    its negative give the same result. Exact at w = 0 (a) and w = 1 (b); w outside [0, 1]
    extrapolates along the same geodesic. Gradients in a, b and w are finite everywhere,
    including a == b, a given as −b, and relative angles at π (where the geodesic is not
    unique and the result is the one picked by `lie.quaternion.log`).

    Arguments:
        a: start rotations, batch shape (*a,).
        b: end rotations, batch shape (*b,).
        w: interpolation parameter, scalar or shape (*w,).

    Returns:
        An `SO3` of batch shape broadcast(a, b, w).
    """
    dtype, w, pair, shape = _pair(a, b, w, ("a", "b"), lie.SO3)
    return lie.SO3(wxyz=_slerp_program(a.wxyz, b.wxyz, w, pair, shape, dtype))


# The public two-point maps are each one compiled program (called eagerly, their steps
# would otherwise compile and run as a dozen separate programs); inside a caller's trace
# they inline. Shapes and dtype are static.
_static = kernel(static_argnames=("pair", "shape", "dtype"))


@_static
def _slerp_program(qa, qb, w, pair, shape, dtype):
    qa = jnp.broadcast_to(qa, (*pair, 4)).astype(dtype)
    r = quat.log_relative(qa, jnp.broadcast_to(qb, (*pair, 4)).astype(dtype))
    qa, r = jnp.broadcast_to(qa, (*shape, 4)), jnp.broadcast_to(r, (*shape, 3))
    return slerp_wxyz(qa, r, jnp.broadcast_to(w, shape))


def _se3_pair(t1: lie.SE3, t2: lie.SE3, w: ArrayLike):
    dtype, w, pair, shape = _pair(t1, t2, w, ("t1", "t2"), lie.SE3)
    parts = (t1.rotation.wxyz, t1.translation, t2.rotation.wxyz, t2.translation)
    return parts, pair, shape, w, dtype


def _broadcast_parts(parts, pair, dtype):
    return [jnp.broadcast_to(x, (*pair, x.shape[-1])).astype(dtype) for x in parts]


def se3_geodesic(t1: lie.SE3, t2: lie.SE3, w: ArrayLike) -> lie.SE3:
    """SE(3) geodesic (screw) interpolation T₁ exp(w log(T₁⁻¹T₂)).

    The body moves along a screw: it rotates about a fixed axis in space while translating
    along it, so a point (for example the centre of mass) moves on a helix, not a straight
    line. Compare `se3_decoupled`.

    Arguments:
        t1: start poses, batch shape (*a,).
        t2: end poses, batch shape (*b,).
        w: interpolation parameter, scalar or shape (*w,); outside [0, 1] extrapolates.

    Returns:
        An `SE3` of batch shape broadcast(a, b, w).
    """
    parts, pair, shape, w, dtype = _se3_pair(t1, t2, w)
    q, p = _screw_program(parts, w, pair, shape, dtype)
    return lie.SE3(lie.SO3(wxyz=q), p)


@_static
def _screw_program(parts, w, pair, shape, dtype):
    q1, p1, q2, p2 = _broadcast_parts(parts, pair, dtype)
    omega, v = kin.twist_between(q1, p1, q2, p2)  # log(T₁⁻¹T₂)
    q1, p1, omega, v = (jnp.broadcast_to(x, (*shape, x.shape[-1])) for x in (q1, p1, omega, v))
    return screw_wxyz(q1, p1, omega, v, jnp.broadcast_to(w, shape))


def se3_decoupled(
    t1: lie.SE3, t2: lie.SE3, w: ArrayLike, centre: ArrayLike | None = None
) -> lie.SE3:
    """Decoupled SE(3) interpolation: slerp of the rotation, straight line for a body point.

    With c the chosen body point in body coordinates (e.g. the centre of mass) and
    p_k = R_k c + t_k its world position, the result is R(w) = slerp(R₁, R₂, w) and
    t(w) = p(w) − R(w) c with p(w) = (1 − w) p₁ + w p₂, so the point c moves on the segment
    [p₁, p₂] while the body rotates about it (free rigid-body motion; docs/design.md §3).

    Arguments:
        t1: start poses, batch shape (*a,).
        t2: end poses, batch shape (*b,).
        w: interpolation parameter, scalar or shape (*w,); outside [0, 1] extrapolates.
        centre: the body point c, shape (*c, 3) in body coordinates; default the frame
            origin (then the translation is interpolated linearly).

    Returns:
        An `SE3` of batch shape broadcast(a, b, w, c).
    """
    parts, pair, shape, w, dtype = _se3_pair(t1, t2, w)
    c: Any = np.zeros((3,), dtype)
    if centre is not None:
        c = lie.checks.as_float_array(centre, "centre", (3,))
    shape = lie.checks.broadcast_batch("poses", shape, "centre", c.shape[:-1])
    q, p = _decoupled_program(parts, w, c, pair, shape, dtype)
    return lie.SE3(lie.SO3(wxyz=q), p)


@_static
def _decoupled_program(parts, w, c, pair, shape, dtype):
    parts = _broadcast_parts(parts, pair, dtype)
    q1, p1, q2, p2 = (jnp.broadcast_to(x, (*shape, x.shape[-1])) for x in parts)
    c = jnp.broadcast_to(c.astype(dtype), (*shape, 3))
    w = jnp.broadcast_to(w, shape)
    c1 = p1 + quat.rotate(q1, c)
    c2 = p2 + quat.rotate(q2, c)
    q = slerp_wxyz(q1, quat.log_relative(q1, q2), w)
    centre_w = c1 + w[..., None] * (c2 - c1)
    return q, centre_w - quat.rotate(q, c)


def bezier(control: lie.SO3, u: ArrayLike) -> lie.SO3:
    """Bézier curve on SO(3) by de Casteljau's algorithm with slerp (Shoemake 1985).

    For control points q₀ … q_n the curve is built by n levels of slerps between
    neighbours (n, then n − 1, …, then one). It passes through q₀ at u = 0 and q_n at
    u = 1 and is tangent there to the geodesics towards q₁ and q_{n−1}.

    Arguments:
        control: control rotations with the control points on the LAST batch axis, batch
            shape (*batch, n + 1), n ≥ 1 (the degree).
        u: curve parameter, scalar or shape (*u,); [0, 1] is the curve, outside it
            extrapolates.

    Returns:
        An `SO3` of batch shape broadcast(batch, u).
    """
    _check(control, "control", lie.SO3)
    if len(control.batch_shape) < 1 or control.batch_shape[-1] < 2:
        raise ValueError(
            "`control` needs at least two control points on its last batch axis, got "
            f"batch shape {control.batch_shape}"
        )
    u = _weights(u, control.dtype)
    shape = lie.checks.broadcast_batch("control[..., 0]", control.batch_shape[:-1], "u", u.shape)
    return lie.SO3(wxyz=_bezier_program(control.wxyz, u, shape))


@kernel(static_argnames="shape")
def _bezier_program(wxyz, u, shape):
    n1 = wxyz.shape[-2]
    pts = jnp.broadcast_to(wxyz, (*shape, n1, 4))
    uu = jnp.broadcast_to(u, shape)
    # Every degree at fixed width in a fori_loop (the tail entries are ignored), so the
    # slerp is compiled once (unrolled, the cubic's six slerps made a program that was
    # slow to compile).
    u2 = jnp.broadcast_to(uu[..., None, None], (*shape, n1 - 1, 1))

    def level(_, q):
        p = q[..., :-1, :]
        s = quat.multiply(p, quat.exp(u2 * quat.log_relative(p, q[..., 1:, :])))
        return jnp.concatenate([s, q[..., -1:, :]], axis=-2)

    return quat.canonical(jax.lax.fori_loop(0, n1 - 1, level, pts)[..., 0, :])
