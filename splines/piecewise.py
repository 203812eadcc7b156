"""Piecewise geodesic interpolation through key rotations or poses: `Slerp`.

On segment i (keys i → i + 1, length h_i), τ = (t − t_i)/h_i ∈ [0, 1]:

- SO(3): R(t) = R_i exp(τ r_i), r_i = log(R_iᵀR_{i+1}) (slerp, docs/design.md §4.1);
  body angular velocity r_i/h_i, angular acceleration 0.
- SE(3): T(t) = T_i exp(τ ξ_i), ξ_i = (v_i, ω_i) = log(T_i⁻¹T_{i+1}) (a screw motion,
  `splines.se3_geodesic`); the translation is p_i + R_i J_l(τω_i) τ v_i, its derivative
  R(t) v_i/h_i and its second derivative R(t)(ω_i × v_i)/h_i² (world frame).
- SE(3), ``decoupled=True`` (`splines.se3_decoupled`): the rotation as for SO(3), and a
  body point c (``centre``, body coordinates; default the origin) moves on the straight
  line between its key positions c_i = p_i + R_i c: p(t) = c_i + τ(c_{i+1} − c_i) − R(t)c,
  so the body turns about that point (free rigid-body motion). Linear velocity
  ((c_{i+1} − c_i) − R(t)(ω_i × c))/h_i, acceleration −R(t)(ω_i × (ω_i × c))/h_i².

The curve passes through every key and is continuous; ω jumps at the keys. It is the
time-indexed form of scipy's `Slerp` (which is SO(3) only and raises outside the range,
where this one follows ``extrapolate=``).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

import lie
from lie import kinematics as kin
from lie import quaternion as quat
from lie.compilation import jit

from ._base import AbstractKnotSpline, Segment
from ._keys import prepare_keys, segment_table

__all__ = ["Slerp"]


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)


def centre_array(centre: ArrayLike, batch: tuple[int, ...]) -> Array:
    """The checked body point c, shape (3,) or (*batch, 3)."""
    c = lie.checks.as_float_array(centre, "centre", (3,))
    if c.ndim > 1 and tuple(c.shape[:-1]) != tuple(batch):
        raise ValueError(f"`centre` must have shape (3,) or {(*batch, 3)}, got {c.shape}")
    return c


@jit(solver=True)
def _slerp_table(knots: Array, q: Array, p: Array | None, centre: Array | None) -> Array:
    """Rows [t_i, 1/h_i, q_i, ω_i(, p_i, v_i | c_i, c_{i+1} − c_i, c)] per segment:
    (*batch, N − 1, 9, 15 or 18)."""
    q0, q1 = q[..., :-1, :], q[..., 1:, :]
    omega = quat.log_relative(q0, q1)
    if p is None:
        return segment_table(knots, q0, omega)
    if centre is not None:
        c = jnp.broadcast_to(centre[..., None, :], p.shape)
        world = p + quat.rotate(q, c)
        c_seg = c[..., :-1, :]
        return segment_table(
            knots, q0, omega, world[..., :-1, :], world[..., 1:, :] - world[..., :-1, :], c_seg
        )
    # log(T_i⁻¹T_{i+1}) = (J_l⁻¹(ω) R_iᵀ(p_{i+1} − p_i), ω) (docs/design.md §3).
    v = kin.jl_inv_apply(omega, quat.rotate_inverse(q0, p[..., 1:, :] - p[..., :-1, :]))
    return segment_table(knots, q0, omega, p[..., :-1, :], v)


class Slerp(AbstractKnotSpline):
    """Piecewise slerp (SO(3)) or screw motion (SE(3)) through keys at given times.

    Like scipy's `Slerp`: ``Slerp(times, rotations)(t)``; here also for `SE3` keys (the
    SE(3) geodesic between neighbouring poses, as `splines.se3_geodesic`, or with
    ``decoupled=True`` the decoupled motion of `splines.se3_decoupled`), batched, and
    traceable. On segment i, τ = (t − t_i)/(t_{i+1} − t_i), the value is R_i exp(τ r_i)
    with r_i = log(R_iᵀR_{i+1}) (the shorter arc: q and −q are the same key). C⁰: the
    angular velocity r_i/h_i is constant on each segment and jumps at the keys.

    Arguments:
        times: key times, shape (N,) or (*batch, N), strictly increasing, N ≥ 2. Concrete
            float64 times are kept exactly (as `t_ref` plus offsets in the keys' dtype).
        rotations: the keys, an `SO3` or `SE3` of batch shape (*batch, N).
        extrapolate: outside [times[0], times[-1]]: ``"nan"`` (default; scipy raises
            there), ``"clamp"`` or ``"extrapolate"`` (the end segment's geodesic
            continued).
        decoupled: `SE3` keys only: False (default) for the screw motion, True for the
            decoupled motion (a body point on straight lines, the body turning about it).
        centre: with ``decoupled=True``, the body point c in body coordinates, shape (3,)
            or (*batch, 3) (default: the frame origin, so the translation is interpolated
            linearly).

    Attributes:
        keys: the keys.
        t_ref: the reference time (a static float; see `splines.AbstractSpline`).
    """

    keys: lie.SO3 | lie.SE3

    def __init__(
        self,
        times: ArrayLike,
        rotations: lie.SO3 | lie.SE3,
        *,
        extrapolate: str = "nan",
        decoupled: bool = False,
        centre: ArrayLike | None = None,
    ):
        self.extrapolate, self.t_ref, self._knots = prepare_keys(
            times, rotations, extrapolate, (lie.SO3, lie.SE3)
        )
        rot, trans = rotations.parts()
        if not isinstance(decoupled, bool):
            raise ValueError(f"`decoupled` must be True or False, got {decoupled!r}")
        if (decoupled or centre is not None) and trans is None:
            raise ValueError("`decoupled` and `centre` apply to SE3 keys only")
        if centre is not None and not decoupled:
            raise ValueError("`centre` needs decoupled=True (the screw motion has no centre)")
        c = None
        if decoupled:
            batch = rotations.batch_shape[:-1]
            c = jnp.zeros((3,), rot.dtype) if centre is None else centre_array(centre, batch)
            c = jnp.broadcast_to(c.astype(rot.dtype), (*batch, 3))
        self.keys = rotations
        self._table = _slerp_table(self._knots, rot.wxyz, trans, c)

    @property
    def value_type(self) -> type:
        """`lie.SO3` or `lie.SE3`, as the keys."""
        return type(self.keys)

    def __call__(self, t: ArrayLike) -> lie.SO3 | lie.SE3:
        """The interpolant at times t (scipy's spelling of `evaluate`).

        Arguments:
            t: times, as for `evaluate`.

        Returns:
            As `evaluate`.
        """
        return self.evaluate(t)

    def _kernel(self, row: Array, tau: Array, order: int) -> Segment:
        q0, omega = row[:, 0:4], row[:, 4:7]
        s = tau[:, None]
        q = quat.multiply(q0, quat.exp(s * omega))
        zero = jnp.zeros_like(omega)
        angular = (omega, zero)[:order]
        if row.shape[-1] == 7:
            return Segment(quat.canonical(q), None, angular, ())
        linear: tuple[Array, ...] = ()
        if row.shape[-1] == 16:  # decoupled: [q0, ω, c_i, c_{i+1} − c_i, c]
            c0, dc, c = row[:, 7:10], row[:, 10:13], row[:, 13:16]
            trans = c0 + s * dc - quat.rotate(q, c)
            if order >= 1:
                wc = jnp.cross(omega, c)
                linear = (dc - quat.rotate(q, wc), -quat.rotate(q, jnp.cross(omega, wc)))
                linear = linear[:order]
            return Segment(quat.canonical(q), trans, angular, linear)
        p0, v = row[:, 7:10], row[:, 10:13]
        trans = p0 + quat.rotate(q0, kin.jl_apply(s * omega, s * v))
        if order >= 1:
            dp = quat.rotate(q, v)
            linear = (dp, quat.rotate(q, jnp.cross(omega, v)))[:order]
        return Segment(quat.canonical(q), trans, angular, linear)
