"""Uniform cubic cumulative B-splines on SO(3) and SE(3).

Kim, Kim & Shin (1995), "A general construction scheme for unit quaternion curves with
simple high order derivatives"; Sommer, Usenko, Schubert, Demmel & Cremers (2020),
"Efficient derivative computation for cumulative B-splines on Lie groups". On segment i,
u ∈ [0, 1):

    R(u) = R_i Π_{j=1..3} exp(λ_j(u) d_j),   d_j = log(R_{i+j−1}⁻¹ R_{i+j}),
    λ₁ = (5 + 3u − 3u² + u³)/6,  λ₂ = (1 + 3u + 3u² − 2u³)/6,  λ₃ = u³/6

(the cumulative cubic B-spline basis). Body rates in O(k) (Sommer et al. 2020, Thm. 1 and
eq. 14): starting from ω = ω̇ = 0, for each j with A_j = exp(λ_j d_j):
ω ← A_jᵀ ω + λ̇_j d_j, then ω̇ ← A_jᵀ ω̇ + λ̈_j d_j + ω × (λ̇_j d_j).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import lie

from ._common import (
    FrozenSpline,
    as_time,
    call,
    exp_q,
    is_concrete,
    log_q,
    mul_q,
    register_spline,
    rotate_inv,
)

Array = jax.Array


def _basis(u: Array):
    """Cumulative cubic basis λ_j and its u-derivatives, each shape (*S, 3) (j = 1, 2, 3)."""
    u2 = u * u
    u3 = u2 * u
    lam = jnp.stack([(5.0 + 3.0 * u - 3.0 * u2 + u3), (1.0 + 3.0 * u + 3.0 * u2 - 2.0 * u3), u3],
                    axis=-1) / 6.0
    dlam = jnp.stack([(3.0 - 6.0 * u + 3.0 * u2), (3.0 + 6.0 * u - 6.0 * u2), 3.0 * u2],
                     axis=-1) / 6.0
    ddlam = jnp.stack([(-6.0 + 6.0 * u), (6.0 - 12.0 * u), 6.0 * u], axis=-1) / 6.0
    return lam, dlam, ddlam


@jax.jit
def _increments(q: Array) -> Array:
    """d_k = log(R_k⁻¹ R_{k+1}), shape (M − 1, 3)."""
    return log_q(mul_q(lie.SO3(q[:-1]).inverse().wxyz, q[1:]))


@register_spline(leaves=("control", "t0", "dt", "_d"), static=("is_se3",))
class CumulativeBSpline(FrozenSpline):
    """Uniform cubic cumulative B-spline on SO(3) (or SE(3)), C² by construction.

    An approximating spline: it does not pass through its control points. Control point k
    sits at time t0 + k·dt; the spline on [t0 + i·dt, t0 + (i + 1)·dt) is the blend of
    control points i, …, i + 3 (u = (t − t0)/dt − i). So with M control points the
    **valid time range is [t0, t0 + (M − 3)·dt]**; outside it the end segments' cubic
    blends are extrapolated (u < 0 or u > 1), which stays smooth but is no longer a convex
    blend of control points. (If control point k is to sit at the centre of its support,
    shift t0 by −dt.) The spline is differentiable in the control points, t0 and dt.

    For SE(3) control points the rotation is the SO(3) spline above and the translation
    an ordinary uniform cubic B-spline in R³ of the control translations (same basis).

    Arguments:
        control: control points, an `SO3` or `SE3` of batch shape (M,), M ≥ 4.
        t0: start time (scalar).
        dt: knot spacing (scalar, > 0).

    Attributes:
        is_se3: whether the control points (and `evaluate`'s results) are `SE3`.
    """

    __slots__ = ("_d", "control", "dt", "is_se3", "t0")

    def __init__(self, control, t0, dt):
        if isinstance(control, lie.SE3):
            rot, is_se3 = control.rotation, True
        elif isinstance(control, lie.SO3):
            rot, is_se3 = control, False
        else:
            raise ValueError(f"`control` must be a lie.SO3 or lie.SE3, got {type(control)}")
        if len(rot.batch_shape) != 1:
            raise ValueError(
                f"`control` must have batch shape (M,), got batch shape {rot.batch_shape}"
            )
        m = rot.batch_shape[0]
        if m < 4:
            raise ValueError(f"a cubic B-spline needs at least 4 control points, got {m}")
        dtype = rot.dtype
        if is_concrete(t0) and is_concrete(dt):
            t0_np, dt_np = np.asarray(t0), np.asarray(dt)
            if t0_np.shape != () or dt_np.shape != ():
                raise ValueError(
                    f"`t0` and `dt` must be scalars, got shapes {t0_np.shape}, {dt_np.shape}"
                )
            if not (np.isfinite(t0_np) and np.isfinite(dt_np) and dt_np > 0):
                raise ValueError(f"`dt` must be positive and `t0` finite, got t0={t0}, dt={dt}")
        t0 = jnp.asarray(t0, dtype)
        dt = jnp.asarray(dt, dtype)
        if t0.shape != () or dt.shape != ():
            raise ValueError(f"`t0` and `dt` must be scalars, got shapes {t0.shape}, {dt.shape}")
        d = _increments(rot.wxyz)
        self._set(control=control, t0=t0, dt=dt, _d=d, is_se3=is_se3)

    @property
    def n_control(self) -> int:
        """The number of control points M."""
        return self._d.shape[0] + 1

    @property
    def time_range(self) -> tuple[Array, Array]:
        """The valid time range (t0, t0 + (M − 3)·dt)."""
        return self.t0, self.t0 + (self.n_control - 3) * self.dt

    def _rot(self) -> lie.SO3:
        return self.control.rotation if self.is_se3 else self.control

    def _segment(self, t):
        t = as_time(t, self._d.dtype)
        s = (t - self.t0) / self.dt
        i = jnp.clip(jnp.floor(s).astype(jnp.int32), 0, self.n_control - 4)
        u = s - i.astype(s.dtype)
        return i, u

    def _increment_steps(self, i, lam):
        """λ_j d_{i+j} for j = 1, 2, 3, and their exponentials, each shape (*S, 3, ·)."""
        d = jnp.stack([self._d[i], self._d[i + 1], self._d[i + 2]], axis=-2)
        return d, exp_q(lam[..., None] * d)

    def _rotation(self, i, lam):
        _, a = self._increment_steps(i, lam)
        q = self._rot().wxyz[i]
        for j in range(3):
            q = mul_q(q, a[..., j, :])
        return q

    def _translation_steps(self, i, lam):
        # Σ_j λ_j (p_{i+j} − p_{i+j−1}): the cumulative form of the R³ cubic B-spline.
        p = self.control.translation
        out = lam[..., 0:1] * (p[i + 1] - p[i])
        for j in range(1, 3):
            out = out + lam[..., j : j + 1] * (p[i + j + 1] - p[i + j])
        return out

    def evaluate(self, t):
        """The spline at times t.

        Arguments:
            t: times, any shape (*S,).

        Returns:
            An `SO3` (or `SE3` for SE(3) control points) of batch shape (*S,).
        """
        return call(self, as_time(t, self._d.dtype), name="_evaluate")

    def _evaluate(self, t):
        i, u = self._segment(t)
        lam, _, _ = _basis(u)
        q = lie.SO3(self._rotation(i, lam))
        if self.is_se3:
            return lie.SE3(q, self.control.translation[i] + self._translation_steps(i, lam))
        return q

    def _rates(self, t):
        i, u = self._segment(t)
        lam, dlam, ddlam = _basis(u)
        d, a = self._increment_steps(i, lam)
        w = jnp.zeros((*u.shape, 3), u.dtype)
        dw = jnp.zeros((*u.shape, 3), u.dtype)
        for j in range(3):
            # Sommer et al. (2020), eq. 14: ω ← A_jᵀω + λ̇_j d_j; ω̇ ← A_jᵀω̇ + λ̈_j d_j + ω × λ̇_j d_j.
            rot = rotate_inv(a[..., j : j + 1, :], jnp.stack([w, dw], axis=-2))
            vel = dlam[..., j : j + 1] * d[..., j, :]
            w = rot[..., 0, :] + vel
            dw = rot[..., 1, :] + ddlam[..., j : j + 1] * d[..., j, :] + jnp.cross(w, vel)
        return w / self.dt, dw / (self.dt * self.dt)

    def angular_velocity(self, t) -> Array:
        """Body angular velocity ω (Ṙ = R[ω]×), analytic.

        Arguments:
            t: times, any shape (*S,).

        Returns:
            ω, shape (*S, 3).
        """
        return call(self, as_time(t, self._d.dtype), name="_velocity")

    def _velocity(self, t):
        return self._rates(t)[0]

    def _acceleration(self, t):
        return self._rates(t)[1]

    def angular_acceleration(self, t) -> Array:
        """Body angular acceleration ω̇, analytic.

        Arguments:
            t: times, any shape (*S,).

        Returns:
            ω̇, shape (*S, 3).
        """
        return call(self, as_time(t, self._d.dtype), name="_acceleration")

    def _check_se3(self):
        if not self.is_se3:
            raise ValueError("linear velocity/acceleration need SE3 control points")

    def linear_velocity(self, t) -> Array:
        """d/dt of the translation (world frame), for SE(3) control points.

        Arguments:
            t: times, any shape (*S,).

        Returns:
            shape (*S, 3).
        """
        self._check_se3()
        return call(self, as_time(t, self._d.dtype), name="_linear_velocity")

    def _linear_velocity(self, t):
        i, u = self._segment(t)
        _, dlam, _ = _basis(u)
        return self._translation_steps(i, dlam) / self.dt

    def linear_acceleration(self, t) -> Array:
        """d²/dt² of the translation (world frame), for SE(3) control points.

        Arguments:
            t: times, any shape (*S,).

        Returns:
            shape (*S, 3).
        """
        self._check_se3()
        return call(self, as_time(t, self._d.dtype), name="_linear_acceleration")

    def _linear_acceleration(self, t):
        i, u = self._segment(t)
        _, _, ddlam = _basis(u)
        return self._translation_steps(i, ddlam) / (self.dt * self.dt)
