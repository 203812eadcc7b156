"""Uniform cubic cumulative B-splines on SO(3) and SE(3).

Kim, Kim & Shin (1995), "A general construction scheme for unit quaternion curves with
simple high order derivatives"; Sommer, Usenko, Schubert, Demmel & Cremers (2020),
"Efficient derivative computation for cumulative B-splines on Lie groups". On segment i,
u ∈ [0, 1):

    R(u) = R_i Π_{j=1..3} exp(λ_j(u) d_j),   d_j = log(R_{i+j−1}⁻¹ R_{i+j}),
    λ₁ = (5 + 3u − 3u² + u³)/6,  λ₂ = (1 + 3u + 3u² − 2u³)/6,  λ₃ = u³/6

(the cumulative cubic B-spline basis; docs/design.md §4). Body rates in O(k) (Sommer et
al. 2020, Thm. 1 and eq. 14): starting from ω = ω̇ = 0, for each j with A_j = exp(λ_j d_j):
ω ← A_jᵀ ω + λ̇_j d_j, then ω̇ ← A_jᵀ ω̇ + λ̈_j d_j + ω × (λ̇_j d_j).
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

import lie
from lie import quaternion as quat
from lie.compilation import jit

from ._base import AbstractSpline, Segment, row_values
from ._keys import SPACING_RTOL, check_extrapolate, check_keys, reference_time
from .interpolate import scaled

__all__ = ["CumulativeBSpline", "cumulative_basis"]


def cumulative_basis(u: Array) -> tuple[Array, Array, Array]:
    """Cumulative cubic B-spline basis λ_j(u) and its u-derivatives, j = 1, 2, 3.

    Arguments:
        u: local coordinates, shape (*S,).

    Returns:
        (λ, λ', λ''), each shape (*S, 3).
    """
    u2 = u * u
    u3 = u2 * u
    lam = jnp.stack([5.0 + 3.0 * u - 3.0 * u2 + u3, 1.0 + 3.0 * u + 3.0 * u2 - 2.0 * u3, u3], -1)
    dlam = jnp.stack([3.0 - 6.0 * u + 3.0 * u2, 3.0 + 6.0 * u - 6.0 * u2, 3.0 * u2], -1)
    ddlam = jnp.stack([-6.0 + 6.0 * u, 6.0 - 12.0 * u, 6.0 * u], -1)
    return lam / 6.0, dlam / 6.0, ddlam / 6.0


def _grid(t0: Any, dt: Any, batch: tuple[int, ...], span: int, dtype):
    """(t_ref, start and end offsets, dt): concrete values checked on the host in float64.

    The end t0 + span·dt is computed on the host too, so a concrete end time given by the
    caller rounds to the same offset and is inside the range.
    """
    shapes = f"() or {batch}"
    for name, x in (("t0", t0), ("dt", dt)):
        if np.shape(x) not in ((), batch):
            raise ValueError(f"`{name}` must have shape {shapes}, got {np.shape(x)}")
    width = dt_min = 0.0
    if lie.checks.is_concrete(dt):
        dt_np = np.asarray(dt, np.float64)
        if not np.all(np.isfinite(dt_np) & (dt_np > 0)):
            raise ValueError(f"`dt` must be positive and finite, got dt={dt}")
        width, dt_min = span * float(dt_np.max()), float(dt_np.min())
        dt_out = jnp.asarray(dt_np.astype(dtype))
    else:
        dt_out = jnp.asarray(dt).astype(dtype)
    if not lie.checks.is_concrete(t0):
        t0_j = jnp.asarray(t0).astype(dtype)
        return 0.0, t0_j, t0_j + span * dt_out, dt_out
    t0_np = np.asarray(t0, np.float64)
    if not np.all(np.isfinite(t0_np)):
        raise ValueError(f"`t0` must be finite, got t0={t0}")
    t_ref = reference_time(float(t0_np.min()), width)
    off64 = t0_np - t_ref
    off = off64.astype(dtype)
    if np.any(np.abs(np.asarray(off, np.float64) - off64) > SPACING_RTOL * dt_min):
        raise ValueError(
            f"`t0` = {t0!r} cannot be held in {jnp.dtype(dtype).name} to the knot spacing "
            f"dt = {dt!r}; use float64 control points (jax.config.update("
            "'jax_enable_x64', True)), or split the sequence into shorter pieces."
        )
    if lie.checks.is_concrete(dt):
        end = jnp.asarray((t0_np + span * np.asarray(dt, np.float64) - t_ref).astype(dtype))
    else:
        end = jnp.asarray(off) + span * dt_out
    return t_ref, jnp.asarray(off), end, dt_out


@jit(solver=True)
def _bspline_table(q: Array, p: Array | None) -> Array:
    """Rows [q_i, d_i, d_{i+1}, d_{i+2}(, p_i, Δp_i, Δp_{i+1}, Δp_{i+2})] per segment i of
    control points (*batch, M): (*batch, M − 3, 13 or 25)."""
    m = q.shape[-2]
    d = quat.log_relative(q[..., :-1, :], q[..., 1:, :])
    cols = [q[..., : m - 3, :], d[..., : m - 3, :], d[..., 1 : m - 2, :], d[..., 2:, :]]
    if p is not None:
        dp = p[..., 1:, :] - p[..., :-1, :]
        cols += [p[..., : m - 3, :], dp[..., : m - 3, :], dp[..., 1 : m - 2, :], dp[..., 2:, :]]
    return jnp.concatenate(cols, axis=-1)


class CumulativeBSpline(AbstractSpline):
    """Uniform cubic cumulative B-spline on SO(3) (or SE(3)), C² by construction.

    An approximating spline: it does not pass through its control points. Control point k
    sits at time t0 + k·dt; the spline on [t0 + i·dt, t0 + (i + 1)·dt) is the blend of
    control points i, …, i + 3 (u = (t − t0)/dt − i). So with M control points the
    **valid time range is [t0, t0 + (M − 3)·dt]**; outside it the policy ``extrapolate``
    applies (``"extrapolate"`` continues the end segments' cubic blends, which stays smooth
    but is no longer a convex blend of control points). (If control point k is to sit at
    the centre of its support, shift t0 by −dt.) The spline is differentiable in the
    control points, t0 and dt.

    For SE(3) control points the rotation is the SO(3) spline above and the translation
    an ordinary uniform cubic B-spline in R³ of the control translations (same basis).

    Arguments:
        control: control points, an `SO3` or `SE3` of batch shape (*batch, M), M ≥ 4.
        t0: start time, scalar or shape (*batch,). A concrete float64 t0 is kept exactly
            (as `t_ref` plus an offset in the control points' dtype).
        dt: knot spacing, scalar or shape (*batch,), > 0.
        extrapolate: outside the valid range: ``"nan"`` (default), ``"clamp"`` or
            ``"extrapolate"``.

    Attributes:
        control: the control points.
        dt: the knot spacing.
        t_ref: the reference time (a static float; see `splines.AbstractSpline`).
    """

    control: lie.SO3 | lie.SE3
    dt: Array
    _t0: Array
    _t_end: Array
    _table: Array
    t_ref: float = eqx.field(static=True)
    extrapolate: str = eqx.field(static=True)

    def __init__(
        self, control: lie.SO3 | lie.SE3, t0: ArrayLike, dt: ArrayLike, *, extrapolate="nan"
    ):
        self.extrapolate = check_extrapolate(extrapolate)
        check_keys(control, "control", (lie.SO3, lie.SE3), least=4)
        rot, trans = control.parts()
        batch, m = control.batch_shape[:-1], control.batch_shape[-1]
        self.t_ref, self._t0, self._t_end, self.dt = _grid(t0, dt, batch, m - 3, control.dtype)
        self.control = control
        self._table = _bspline_table(rot.wxyz, trans)

    @property
    def value_type(self) -> type:
        """`lie.SO3` or `lie.SE3`, as the control points."""
        return type(self.control)

    @property
    def is_se3(self) -> bool:
        """Whether the control points (and `evaluate`'s results) are `SE3`."""
        return isinstance(self.control, lie.SE3)

    @property
    def n_control(self) -> int:
        """The number of control points M."""
        return self._table.shape[-2] + 3

    @property
    def t0(self) -> Any:
        """The start time t0 (absolute), shape () or (*batch,)."""
        return self._absolute(self._t0)

    def _bounds(self) -> tuple[Array, Array]:
        return self._t0, self._t_end

    def _locate(self, s: Array, b: Array | None) -> tuple[Array, Array, Array]:
        table = self._table
        n_seg, width = table.shape[-2], table.shape[-1]
        rows = s.shape[0]
        t0, dt = row_values(self._t0, b, rows), row_values(self.dt, b, rows)
        x = (s - t0) / dt
        i = jnp.clip(jnp.floor(x), 0, n_seg - 1)
        tau = (x - i).reshape(-1)
        i = i.astype(jnp.int32)
        if b is not None:
            i = b[:, None] * n_seg + i
        inv_h = jnp.broadcast_to(1.0 / dt, s.shape).reshape(-1)
        return table.reshape(-1, width)[i.reshape(-1)], tau, inv_h

    def _kernel(self, row: Array, tau: Array, order: int) -> Segment:
        n = tau.shape[0]
        d = row[:, 4:13].reshape(n, 3, 3)
        lam, dlam, ddlam = cumulative_basis(tau)
        # The three factors A_j = exp(λ_j d_j) in one exp, then R_i A₁A₂A₃.
        steps = quat.exp(scaled(lam, d))
        q = row[:, :4]
        for j in range(3):
            q = quat.multiply(q, steps[:, j])
        q = quat.canonical(q)
        trans = None
        linear: tuple[Array, ...] = ()
        if row.shape[-1] > 13:
            p, dp = row[:, 13:16], row[:, 16:25].reshape(n, 3, 3)

            def blend(weights):
                # Σ_j w_j (p_{i+j} − p_{i+j−1}): the cumulative form of the R³ cubic B-spline.
                return sum(weights[:, j : j + 1] * dp[:, j] for j in range(3))

            trans = p + blend(lam)
            linear = (blend(dlam), blend(ddlam))[:order]
        if order == 0:
            return Segment(q, trans, (), linear)
        vel = dlam[:, :, None] * d
        acc = ddlam[:, :, None] * d

        w = dw = jnp.zeros_like(d[:, 0])
        for j in range(3):
            # Sommer et al. (2020), eq. 14: ω ← A_jᵀω + λ̇_j d_j; ω̇ ← A_jᵀω̇ + λ̈_j d_j + ω × λ̇_j d_j.
            a = steps[:, j]
            w = quat.rotate_inverse(a, w) + vel[:, j]
            if order == 2:
                dw = quat.rotate_inverse(a, dw) + acc[:, j] + jnp.cross(w, vel[:, j])
        return Segment(q, trans, (w, dw)[:order], linear)


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
