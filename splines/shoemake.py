"""Shoemake's interpolating curves through key rotations: squad and the Bézier spline.

- `Squad` (Shoemake 1987): per segment, Squad(p, a, b, q; τ) =
  slerp(slerp(p, q; τ), slerp(a, b; τ); 2τ(1 − τ)) with intermediate points built from the
  neighbouring keys. C¹ at the keys; analytic body angular velocity and acceleration.
- `BezierSpline` (Shoemake 1985): per segment a cubic Bézier curve (de Casteljau with slerp)
  over q_n, a_n, b_{n+1}, q_{n+1}, with Shoemake's Double/Bisect control points shortened to
  a third of the arc. Tangent-continuous for uniformly spaced keys.

Both are `AbstractSpline`s: time range [times[0], times[-1]], the ``extrapolate=`` policy
outside it, batched keys. Keys given as q or −q give the same curve (docs/design.md §4).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

import lie
from lie import quaternion as quat
from lie.compilation import jit

from ._base import AbstractKnotSpline, Segment
from ._keys import prepare_keys, segment_table
from .interpolate import scaled, slerp_rates, slerp_wxyz

__all__ = ["BezierSpline", "Squad"]


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)


def _squad_points(knots: Array, q: Array):
    """Outgoing intermediate points a_n, segment logs r_n and m_n = log(a_n⁻¹ b_{n+1}).

    knots (*batch, N) and keys q (*batch, N, 4) → a, r, m of shape (*batch, N − 1, ·).
    """
    h = jnp.diff(knots, axis=-1)[..., None]
    r = quat.log_relative(q[..., :-1, :], q[..., 1:, :])
    v = r / h
    hl, hr = h[..., :-1, :], h[..., 1:, :]
    interior = (hr * v[..., :-1, :] + hl * v[..., 1:, :]) / (hl + hr)
    omega = jnp.concatenate([v[..., :1, :], interior, v[..., -1:, :]], axis=-2)
    # Intermediate points such that dS/dτ at τ = 0 (body) is h_n ω_n: from
    # d/dτ Squad|₀ = r_n + 2 log(q_n⁻¹ a_n) (derivation in the class docstring). The
    # outgoing a_n and incoming b_{n+1} of each segment in one exp and one product.
    half = 0.5 * jnp.stack([h * omega[..., :-1, :] - r, r - h * omega[..., 1:, :]], axis=-2)
    ends = jnp.stack([q[..., :-1, :], q[..., 1:, :]], axis=-2)
    ab = quat.multiply(ends, quat.exp(half))
    a, b = ab[..., 0, :], ab[..., 1, :]
    return a, r, quat.log_relative(a, b)


class Squad(AbstractKnotSpline):
    """Shoemake's squad through key rotations, C¹ at the keys (non-uniform times).

    On segment i, τ = (t − t_i)/(t_{i+1} − t_i):
    S(τ) = slerp(slerp(q_i, q_{i+1}; τ), slerp(a_i, b_{i+1}; τ); 2τ(1 − τ)) (Shoemake 1987).
    With uniform times the intermediate points are Shoemake's
    s_n = q_n exp(−(log(q_n⁻¹q_{n+1}) + log(q_n⁻¹q_{n−1}))/4) (a_n = b_n = s_n, written with
    rotation vectors). For non-uniform times a single s_n cannot make ω continuous, so the
    outgoing a_n = q_n exp((h_n ω_n − r_n)/2) and incoming b_n = q_n exp((r_{n−1} − h_{n−1} ω_n)/2)
    are chosen to give the same body angular velocity ω_n at the key from both sides, with
    ω_n the Bessel estimate (h_n v_{n−1} + h_{n−1} v_n)/(h_{n−1} + h_n) of the secant rates
    v_n = r_n/h_n (r_n = log(q_n⁻¹q_{n+1}), h_n the segment length); this reduces to
    Shoemake's s_n for uniform times. At the end keys a_0 = q_0 and b_N = q_N (ω = v there).
    The angular acceleration jumps at the keys (squad is C¹, not C²).

    Arguments:
        times: key times, shape (N,) or (*batch, N), strictly increasing, N ≥ 2.
            Concrete float64 times are stored as offsets from `t_ref`.
        rotations: key rotations, an `SO3` of batch shape (*batch, N).
        extrapolate: outside [times[0], times[-1]]: ``"nan"`` (default), ``"clamp"`` or
            ``"extrapolate"`` (the end segment's formula with τ < 0 or τ > 1).

    Attributes:
        keys: the key rotations.
        t_ref: the reference time (a static float; see `splines.AbstractSpline`).
    """

    keys: lie.SO3

    def __init__(self, times: ArrayLike, rotations: lie.SO3, *, extrapolate: str = "nan"):
        self.extrapolate, self.t_ref, self._knots = prepare_keys(times, rotations, extrapolate)
        self.keys = rotations
        self._table = _squad_table(self._knots, rotations.wxyz)

    @property
    def value_type(self) -> type:
        """`lie.SO3`."""
        return lie.SO3

    def _kernel(self, row: Array, tau: Array, order: int) -> Segment:
        n = tau.shape[0]
        base, steps = row[:, :8].reshape(n, 2, 4), row[:, 8:14].reshape(n, 2, 3)
        # X = slerp(q_i, q_{i+1}; τ) = q_i exp(τ r_i) and Y = slerp(a_i, b_{i+1}; τ) =
        # a_i exp(τ m_i) in one exp (its input scaled per component, see
        # `splines.interpolate.scaled`); their body rates are the constants r_i and m_i.
        xy = quat.multiply(base, quat.exp(scaled(jnp.broadcast_to(tau[:, None], (n, 2)), steps)))
        beta = 2.0 * tau * (1.0 - tau)
        rates_beta = (2.0 - 4.0 * tau, jnp.full_like(tau, -4.0))
        value, rates = slerp_rates(
            xy[:, 0], xy[:, 1], beta, (steps[:, 0], None), (steps[:, 1], None), rates_beta, order
        )
        return Segment(quat.canonical(value), None, rates, ())


@jit(solver=True)
def _squad_table(knots: Array, q: Array) -> Array:
    """Rows [t_i, 1/h_i, q_i, a_i, r_i, m_i] (*batch, N − 1, 16) of keys q (*batch, N, 4)."""
    a, r, m = _squad_points(jnp.broadcast_to(knots, q.shape[:-1]), q)
    return segment_table(knots, q[..., :-1, :], a, r, m)


def _bezier_control(q: Array) -> tuple[Array, Array]:
    """Shoemake's (1985) cubic Bézier control points per segment and de Casteljau's
    first-level logs.

    Keys q (*batch, N, 4) → control points (*batch, N − 1, 4, 4), rows [q_n, a_n, b_{n+1},
    q_{n+1}], and the logs L_k = log(P_k⁻¹P_{k+1}) of consecutive control points,
    (*batch, N − 1, 3, 3).
    """
    n = q.shape[-2]
    first, last = q[..., :1, :], q[..., -1:, :]
    # Each a_n and b_n is a third of the arc from q_n towards a target: the middle keys'
    # targets come from Double(p, q) = q p⁻¹ q (the reflection 2(p·q)q − p) and
    # Bisect(p, q) = slerp(p, q, ½); the end keys' targets are their neighbours.
    origins, targets = [first, last], [q[..., 1:2, :], q[..., -2:-1, :]]
    if n > 2:
        prev, cur, nxt = q[..., :-2, :], q[..., 1:-1, :], q[..., 2:, :]
        double = quat.multiply(quat.multiply(cur, quat.conjugate(prev)), cur)

        # Bisect(p, q) = slerp(p, q, ½) = (p̂ + q̂)/‖p̂ + q̂‖ for the unit p̂, q̂, with q̂'s
        # sign taking the shorter arc (p̂·q̂ ≥ 0, so ‖p̂ + q̂‖ ≥ √2): no log or exp. (a_mid's
        # sign does not matter: it is only used through sign-invariant logs and b_mid.)
        def dot(a, b):  # component-wise (no reduction over the axis of 4)
            return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]

        d, e = [double[..., i] for i in range(4)], [nxt[..., i] for i in range(4)]
        scale_d, scale_e = jax.lax.rsqrt(dot(d, d)), jax.lax.rsqrt(dot(e, e))
        scale_e = jnp.where(dot(d, e) < 0, -scale_e, scale_e)
        s = [d[i] * scale_d + e[i] * scale_e for i in range(4)]
        a_mid = jnp.stack([si * jax.lax.rsqrt(dot(s, s)) for si in s], axis=-1)
        b_mid = quat.multiply(quat.multiply(cur, quat.conjugate(a_mid)), cur)
        origins, targets = [*origins, cur, cur], [*targets, a_mid, b_mid]
    origin, target = jnp.concatenate(origins, axis=-2), jnp.concatenate(targets, axis=-2)
    # One log and one exp for every a_n and b_n: p = o exp(⅓ r), r = log(o⁻¹ target).
    r = quat.log_relative(origin, target)
    third = jnp.full(origin.shape[:-1], 1.0 / 3.0, q.dtype)
    p = slerp_wxyz(origin, r, third)
    m = n - 2
    a = jnp.concatenate([p[..., :1, :], p[..., 2 : 2 + m, :]], axis=-2)  # outgoing, 0 … N−2
    b = jnp.concatenate([p[..., 2 + m :, :], p[..., 1:2, :]], axis=-2)  # incoming, 1 … N−1
    # The outer level-1 logs are the thirds themselves: log(q_n⁻¹ a_n) = ⅓ r_a and
    # log(b_{n+1}⁻¹ q_{n+1}) = −⅓ r_b (⅓ r is within the log's range); only the middle one
    # log(a_n⁻¹ b_{n+1}) is computed.
    ra = jnp.concatenate([r[..., :1, :], r[..., 2 : 2 + m, :]], axis=-2)
    rb = jnp.concatenate([r[..., 2 + m :, :], r[..., 1:2, :]], axis=-2)
    logs = jnp.stack([ra / 3.0, quat.log_relative(a, b), -rb / 3.0], axis=-2)
    return jnp.stack([q[..., :-1, :], a, b, q[..., 1:, :]], axis=-2), logs


@jit(solver=True)
def _bezier_tables(knots: Array, q: Array) -> tuple[Array, Array]:
    """Control points (*batch, N − 1, 4, 4) and the rows [t_i, 1/h_i, P₀, P₁, P₂, L₀, L₁,
    L₂] with the level-1 logs L_k = log(P_k⁻¹P_{k+1}) of de Casteljau's first level."""
    ctrl, logs = _bezier_control(q)
    batch = ctrl.shape[:-2]
    points = ctrl[..., :-1, :].reshape(*batch, 12)
    return ctrl, segment_table(knots, points, logs.reshape(*batch, 9))


class BezierSpline(AbstractKnotSpline):
    """Shoemake's (1985) piecewise cubic Bézier spline through key rotations.

    Segment i is `bezier([q_i, a_i, b_{i+1}, q_{i+1}], τ)`, τ = (t − t_i)/(t_{i+1} − t_i), with
    Double(p, q) = q p⁻¹ q (the reflection 2(p·q)q − p), Bisect(p, q) = slerp(p, q, ½),
    a_n = Bisect(Double(q_{n−1}, q_n), q_{n+1}), b_n = Double(a_n, q_n), both then moved to a
    third of the arc from q_n (Shoemake notes the tangent is otherwise three times too
    fast). End keys: a_0 = slerp(q_0, q_1, ⅓), b_N = slerp(q_N, q_{N−1}, ⅓).
    The construction ignores the key times, so ω is continuous at the keys only for
    uniformly spaced times (direction and size); it is not C².

    The angular velocity and acceleration are analytic, level by level through de
    Casteljau's construction (`splines.interpolate.slerp_rates`).

    Arguments:
        times: key times, shape (N,) or (*batch, N), strictly increasing, N ≥ 2.
        rotations: key rotations, an `SO3` of batch shape (*batch, N).
        extrapolate: outside [times[0], times[-1]]: ``"nan"`` (default), ``"clamp"`` or
            ``"extrapolate"``.

    Attributes:
        control: the Bézier control points, an `SO3` of batch shape (*batch, N − 1, 4).
        t_ref: the reference time (a static float; see `splines.AbstractSpline`).
    """

    control: lie.SO3

    def __init__(self, times: ArrayLike, rotations: lie.SO3, *, extrapolate: str = "nan"):
        self.extrapolate, self.t_ref, self._knots = prepare_keys(times, rotations, extrapolate)
        ctrl, self._table = _bezier_tables(self._knots, rotations.wxyz)
        self.control = lie.SO3(wxyz=ctrl)

    @property
    def value_type(self) -> type:
        """`lie.SO3`."""
        return lie.SO3

    def _kernel(self, row: Array, tau: Array, order: int) -> Segment:
        n = tau.shape[0]
        points, logs = row[:, :12].reshape(n, 3, 4), row[:, 12:21].reshape(n, 3, 3)
        # Level 1 (fixed end points): P_k exp(τ L_k), body rates L_k (constant).
        q = quat.multiply(points, quat.exp(scaled(jnp.broadcast_to(tau[:, None], (n, 3)), logs)))
        zero = jnp.zeros_like(logs)
        u = jnp.broadcast_to(tau[:, None], (n, 2))
        du = (jnp.ones_like(u), None)

        # Levels 2 and 3: slerps between moving points, weight τ (τ' = 1), in a loop of
        # fixed width 3 (level 3 uses the first two entries). The loop carries each level's
        # points and rates as arrays, so every level is computed once.
        def level(_, state):
            q, w, dw = state
            rates_a = (w[:, :2], dw[:, :2])[:order]
            rates_b = (w[:, 1:], dw[:, 1:])[:order]
            nxt, rates = slerp_rates(q[:, :2], q[:, 1:], u, rates_a, rates_b, du, order)
            pad = (*rates, zero[:, :2], zero[:, :2])[:2]
            return (
                jnp.concatenate([nxt, q[:, 2:]], axis=1),
                jnp.concatenate([pad[0], w[:, 2:]], axis=1),
                jnp.concatenate([pad[1], dw[:, 2:]], axis=1),
            )

        q, w, dw = jax.lax.fori_loop(0, 2, level, (q, logs, zero))
        return Segment(quat.canonical(q[:, 0]), None, (w[:, 0], dw[:, 0])[:order], ())
