"""Shoemake's interpolating curves through key rotations: squad and the Bézier spline.

- `Squad` (Shoemake 1987): per segment, Squad(p, a, b, q; τ) =
  slerp(slerp(p, q; τ), slerp(a, b; τ); 2τ(1 − τ)) with intermediate points built from the
  neighbouring keys. C¹ at the keys; analytic body angular velocity and acceleration.
- `BezierSpline` (Shoemake 1985): per segment a cubic Bézier curve (de Casteljau with slerp)
  over q_n, a_n, b_{n+1}, q_{n+1}, with Shoemake's Double/Bisect control points shortened to
  a third of the arc. Tangent-continuous for uniformly spaced keys.

Both evaluate outside [times[0], times[-1]] by extrapolating the end segment (τ < 0 or
τ > 1 in the same formula). Keys given as q or −q give the same curve.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

import lie

from ._common import (
    FrozenSpline,
    as_time,
    call,
    check_rotations,
    check_times,
    conj_q,
    exp_q,
    jr_apply,
    jr_inv_apply,
    log_q,
    lookup,
    mul_q,
    pr_quadratic,
    register_spline,
    rotate_inv,
    segment_table,
)
from .interpolate import bezier, slerp

Array = jax.Array


def _segment_logs(q: Array) -> Array:
    """r_i = log(q_i⁻¹ q_{i+1}), shape (N − 1, 3)."""
    return log_q(mul_q(conj_q(q[:-1]), q[1:]))


def _body_rates_autodiff(f, t: Array) -> tuple[Array, Array]:
    """Body ω and ω̇ of a time-elementwise curve f: t (*S) → wxyz (*S, 4), by forward mode.

    ω = 2 vec(q* q̇) (Ṙ = R[ω]×); the second derivative by a nested jvp.
    """

    def omega(tt):
        q, qd = jax.jvp(f, (tt,), (jnp.ones_like(tt),))
        return 2.0 * mul_raw(conj_q(q), qd)[..., 1:]

    w, wd = jax.jvp(omega, (t,), (jnp.ones_like(t),))
    return w, wd


def mul_raw(p: Array, q: Array) -> Array:
    """Hamilton product without sign canonicalisation (for derivatives of quaternions)."""
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    w = pw * qw - jnp.sum(pv * qv, axis=-1, keepdims=True)
    v = pw * qv + qw * pv + jnp.cross(pv, qv)
    return jnp.concatenate([w, v], axis=-1)


@jax.jit
def _squad_setup(times: Array, q: Array):
    """Intermediate points a_n (outgoing), segment logs r_n and m_n = log(a_n⁻¹ b_{n+1})."""
    h = jnp.diff(times)[:, None]
    r = _segment_logs(q)
    v = r / h
    hl, hr = h[:-1], h[1:]
    interior = (hr * v[:-1] + hl * v[1:]) / (hl + hr)
    omega = jnp.concatenate([v[:1], interior, v[-1:]], axis=0)
    # Intermediate points such that dS/dτ at τ = 0 (body) is h_n ω_n: from
    # d/dτ Squad|₀ = r_n + 2 log(q_n⁻¹ a_n) (derivation in the class docstring).
    a = mul_q(q[:-1], exp_q(0.5 * (h * omega[:-1] - r)))
    b = mul_q(q[1:], exp_q(0.5 * (r - h * omega[1:])))
    m = log_q(mul_q(conj_q(a), b))
    return a, r, m, segment_table(times, q[:-1], a, r, m)


@register_spline(leaves=("times", "keys", "_a", "_r", "_m", "_table"))
class Squad(FrozenSpline):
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

    Evaluation before times[0] or after times[-1] extrapolates the end segment (same
    formula with τ < 0 or τ > 1).

    Arguments:
        times: key times, shape (N,), strictly increasing, N ≥ 2.
        rotations: key rotations, an `SO3` of batch shape (N,).
    """

    __slots__ = ("_a", "_m", "_r", "_table", "keys", "times")

    def __init__(self, times, rotations: lie.SO3):
        rotations = check_rotations(rotations)
        dtype = rotations.dtype
        times = check_times(times, rotations.batch_shape[0], dtype)
        a, r, m, table = _squad_setup(times, rotations.wxyz)
        self._set(times=times, keys=rotations, _a=a, _r=r, _m=m, _table=table)

    def _parts(self, t):
        tau, inv_h, row = lookup(self.times, self._table, t)
        return tau, 1.0 / inv_h, row[..., :4], row[..., 4:8], row[..., 8:11], row[..., 11:14]

    def evaluate(self, t) -> lie.SO3:
        """The interpolated rotations.

        Arguments:
            t: times, any shape (*S,).

        Returns:
            An `SO3` of batch shape (*S,).
        """
        return call(self, as_time(t, self.keys.dtype), name="_evaluate")

    def _inner(self, t):
        """X = slerp(q_i, q_{i+1}; τ), Y = slerp(a_i, b_{i+1}; τ) and Z = X⁻¹Y."""
        tau, h, p, a, r, m = self._parts(t)
        # Both inner slerps in one batched exp/multiply (smaller compiled program).
        base = jnp.stack([p, a], axis=-2)
        steps = tau[..., None, None] * jnp.stack([r, m], axis=-2)
        xy = mul_q(base, exp_q(steps))
        x, y = xy[..., 0, :], xy[..., 1, :]
        return tau, h, r, m, x, mul_q(conj_q(x), y)

    def _evaluate(self, t) -> lie.SO3:
        tau, _, _, _, x, z = self._inner(t)
        beta = 2.0 * tau * (1.0 - tau)
        return lie.SO3(mul_q(x, exp_q(beta[..., None] * log_q(z))))

    def _rates(self, t):
        tau, h, r, m, _, z = self._inner(t)
        lz = log_q(z)
        tau1 = tau[..., None]
        beta, dbeta, ddbeta = 2.0 * tau1 * (1.0 - tau1), 2.0 - 4.0 * tau1, -4.0
        # Z(τ) = exp(−τr) (p⁻¹a) exp(τm): body rate ω_Z = m − R_Zᵀ r, ω̇_Z = ω_Z × R_Zᵀ r.
        rz = rotate_inv(z, r)
        wz = m - rz
        dwz = jnp.cross(wz, rz)
        # L = log Z: J_r(L) L' = ω_Z and J_r(L) L'' + C(L, L') = ω̇_Z (Park & Ravani 1997).
        dl = jr_inv_apply(lz, wz)
        # S = X exp(φ), φ = βL: ω_S = R_Eᵀ r + J_r(φ)φ', ω̇_S = −ω_E × R_Eᵀ r + J_r(φ)φ'' + C.
        phi = beta * lz
        dphi = dbeta * lz + beta * dl
        quad = pr_quadratic(jnp.stack([lz, phi], axis=-2), jnp.stack([dl, dphi], axis=-2))
        ddl = jr_inv_apply(lz, dwz - quad[..., 0, :])
        ddphi = ddbeta * lz + 2.0 * dbeta * dl + beta * ddl
        re = rotate_inv(exp_q(phi), r)
        jr = jr_apply(phi[..., None, :], jnp.stack([dphi, ddphi], axis=-2))
        we = jr[..., 0, :]
        dwe = jr[..., 1, :] + quad[..., 1, :]
        h1 = h[..., None]
        return (re + we) / h1, (dwe - jnp.cross(we, re)) / (h1 * h1)

    def angular_velocity(self, t) -> Array:
        """Body angular velocity ω (Ṙ = R[ω]×), analytic.

        Arguments:
            t: times, any shape (*S,).

        Returns:
            ω, shape (*S, 3), in rad per unit of time.
        """
        return call(self, as_time(t, self.keys.dtype), name="_velocity")

    def _velocity(self, t):
        return self._rates(t)[0]

    def _acceleration(self, t):
        return self._rates(t)[1]

    def angular_acceleration(self, t) -> Array:
        """Body angular acceleration ω̇, analytic (jumps at the keys: squad is C¹).

        Arguments:
            t: times, any shape (*S,).

        Returns:
            ω̇, shape (*S, 3).
        """
        return call(self, as_time(t, self.keys.dtype), name="_acceleration")


@jax.jit
def _bezier_control(qw: Array) -> Array:
    """Shoemake's (1985) cubic Bézier control points per segment, shape (N − 1, 4, 4)."""
    q = lie.SO3(qw)
    dtype = qw.dtype
    third = jnp.asarray(1.0 / 3.0, dtype)
    if q.batch_shape[0] > 2:
        prev, cur, nxt = q[:-2], q[1:-1], q[2:]
        double = cur @ prev.inverse() @ cur  # Double(q_{n−1}, q_n) = q_n q_{n−1}⁻¹ q_n
        a_mid = slerp(double, nxt, jnp.asarray(0.5, dtype))  # Bisect(·, q_{n+1})
        b_mid = cur @ a_mid.inverse() @ cur  # Double(a_n, q_n)
        a_mid = slerp(cur, a_mid, third).wxyz
        b_mid = slerp(cur, b_mid, third).wxyz
    else:
        a_mid = b_mid = jnp.zeros((0, 4), dtype)
    a0 = slerp(q[0], q[1], third).wxyz[None]
    bn = slerp(q[-1], q[-2], third).wxyz[None]
    a = jnp.concatenate([a0, a_mid], axis=0)  # outgoing, keys 0 … N−2
    b = jnp.concatenate([b_mid, bn], axis=0)  # incoming, keys 1 … N−1
    return jnp.stack([qw[:-1], a, b, qw[1:]], axis=-2)


@register_spline(leaves=("times", "control", "_table"))
class BezierSpline(FrozenSpline):
    """Shoemake's (1985) piecewise cubic Bézier spline through key rotations.

    Segment i is `bezier([q_i, a_i, b_{i+1}, q_{i+1}], τ)`, τ = (t − t_i)/(t_{i+1} − t_i), with
    Double(p, q) = q p⁻¹ q (the reflection 2(p·q)q − p), Bisect(p, q) = slerp(p, q, ½),
    a_n = Bisect(Double(q_{n−1}, q_n), q_{n+1}), b_n = Double(a_n, q_n), both then moved to a
    third of the arc from q_n (Shoemake notes the tangent is otherwise three times too
    fast). End keys: a_0 = slerp(q_0, q_1, ⅓), b_N = slerp(q_N, q_{N−1}, ⅓).
    The construction ignores the key times, so ω is continuous at the keys only for
    uniformly spaced times (direction and size); it is not C².

    The angular velocity and acceleration are computed by forward-mode autodiff of
    `evaluate` (not analytic). Outside the time range the end segments extrapolate.

    Arguments:
        times: key times, shape (N,), strictly increasing, N ≥ 2.
        rotations: key rotations, an `SO3` of batch shape (N,).

    Attributes:
        control: the Bézier control points, an `SO3` of batch shape (N − 1, 4).
    """

    __slots__ = ("_table", "control", "times")

    def __init__(self, times, rotations: lie.SO3):
        rotations = check_rotations(rotations)
        times = check_times(times, rotations.batch_shape[0], rotations.dtype)
        ctrl = _bezier_control(rotations.wxyz)
        table = jax.jit(segment_table)(times, ctrl.reshape(ctrl.shape[0], 16))
        self._set(times=times, control=lie.SO3(ctrl), _table=table)

    def _segment(self, t):
        tau, _, row = lookup(self.times, self._table, t)
        return tau, lie.SO3(row.reshape(*row.shape[:-1], 4, 4))

    def evaluate(self, t) -> lie.SO3:
        """The interpolated rotations.

        Arguments:
            t: times, any shape (*S,).

        Returns:
            An `SO3` of batch shape (*S,).
        """
        return call(self, as_time(t, self.control.dtype), name="_evaluate")

    def _evaluate(self, t):
        tau, ctrl = self._segment(t)
        return bezier(ctrl, tau)

    def _wxyz(self, t):
        return self._evaluate(t).wxyz

    def _velocity(self, t):
        return _body_rates_autodiff(self._wxyz, t)[0]

    def _acceleration(self, t):
        return _body_rates_autodiff(self._wxyz, t)[1]

    def angular_velocity(self, t) -> Array:
        """Body angular velocity ω (Ṙ = R[ω]×) by forward-mode autodiff of `evaluate`.

        Arguments:
            t: times, any shape (*S,).

        Returns:
            ω, shape (*S, 3).
        """
        return call(self, as_time(t, self.control.dtype), name="_velocity")

    def angular_acceleration(self, t) -> Array:
        """Body angular acceleration ω̇ by forward-mode autodiff of `evaluate`.

        Arguments:
            t: times, any shape (*S,).

        Returns:
            ω̇, shape (*S, 3).
        """
        return call(self, as_time(t, self.control.dtype), name="_acceleration")
