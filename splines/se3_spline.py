"""A C² interpolating spline on SE(3): Park–Ravani on the rotation, a natural cubic on the
translation (the decoupled model, docs/design.md §3.3 and §4.4).

On segment i (keys i → i + 1, length h_i), τ = (t − t_i)/h_i ∈ [0, 1]:

    R(t) = R_i exp([a_i τ³ + b_i τ² + c_i τ]×)   (`ParkRavani`, global, natural ends),
    p(t) = p_i + e_i τ + f_i τ² + g_i τ³          (natural cubic spline of the positions),

with e_i = Δ_i − h_i²(2M_i + M_{i+1})/6, f_i = h_i² M_i/2, g_i = h_i²(M_{i+1} − M_i)/6,
Δ_i = p_{i+1} − p_i and M the second derivatives at the keys: M_0 = M_{N−1} = 0 and
h_{i−1}M_{i−1} + 2(h_{i−1} + h_i)M_i + h_iM_{i+1} = 6(Δ_i/h_i − Δ_{i−1}/h_{i−1}) at the
interior keys (one tridiagonal solve). The rotation and the translation are C² and
independent: the translation is what scipy's ``CubicSpline(bc_type="natural")`` gives.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

import lie
from lie.compilation import jit

from ._banded import tridiagonal
from ._base import Segment
from ._keys import check_max_steps, check_tol, prepare_keys, segment_table
from .park_ravani import (
    AbstractParkRavaniSpline,
    _refuse_non_finite,
    _refuse_unconverged,
    park_ravani_coefficients,
)

__all__ = ["SE3Spline", "natural_cubic_coefficients"]


def _natural_one(knots: Array, p: Array) -> tuple[Array, Array, Array]:
    """e, f, g (S, 3) of one sequence: knots (N,), positions (N, 3)."""
    h = jnp.diff(knots)[:, None]
    delta = jnp.diff(p, axis=0)
    slope = delta / h
    n = p.shape[0]
    dtype = p.dtype
    if n == 2:
        m = jnp.zeros_like(p)
    else:
        hh = h[:, 0]
        zero, one = jnp.zeros((1,), dtype), jnp.ones((1,), dtype)
        lower = jnp.concatenate([zero, hh[:-1], zero])
        diag = jnp.concatenate([one, 2.0 * (hh[:-1] + hh[1:]), one])
        upper = jnp.concatenate([zero, hh[1:], zero])
        z3 = jnp.zeros((1, 3), dtype)
        rhs = jnp.concatenate([z3, 6.0 * (slope[1:] - slope[:-1]), z3])
        m = tridiagonal(lower, diag, upper, rhs)
    h2 = h * h
    e = delta - h2 * (2.0 * m[:-1] + m[1:]) / 6.0
    f = 0.5 * h2 * m[:-1]
    g = h2 * (m[1:] - m[:-1]) / 6.0
    return e, f, g


def natural_cubic_coefficients(knots: Array, p: Array) -> tuple[Array, Array, Array]:
    """Natural cubic spline coefficients (in τ) of batched position sequences.

    Arguments:
        knots: key time offsets, shape (N,) or (*batch, N).
        p: positions, shape (*batch, N, 3).

    Returns:
        (e, f, g), each (*batch, N − 1, 3): p(τ) = p_i + e_i τ + f_i τ² + g_i τ³.
    """
    batch, n = p.shape[:-2], p.shape[-2]
    if not batch:
        return _natural_one(knots, p)
    nb = p.reshape(-1, n, 3).shape[0]
    shared = knots.ndim == 1
    k = knots if shared else knots.reshape(nb, n)
    out = jax.vmap(_natural_one, in_axes=(None if shared else 0, 0))(k, p.reshape(nb, n, 3))
    return tuple(x.reshape(*batch, *x.shape[1:]) for x in out)  # type: ignore[return-value]


@jit(solver=True)
def _se3_tables(knots, q, p, tol, max_steps):
    """Rotation coefficients, solve info and rows [t_i, 1/h_i, q_i, a, b, c, p_i, e, f, g]."""
    a, b, c, w, info = park_ravani_coefficients(knots, q, None, "global", tol, max_steps)
    e, f, g = natural_cubic_coefficients(knots, p)
    table = segment_table(knots, q[..., :-1, :], a, b, c, p[..., :-1, :], e, f, g)
    return a, b, c, w, info, table


class SE3Spline(AbstractParkRavaniSpline):
    """C² interpolating spline through key poses: Park–Ravani (global, natural ends) on the
    rotation and a natural cubic spline on the translation (the decoupled model).

    The rotation is exactly ``ParkRavani(times, poses.rotation)``; the translation is the
    natural cubic spline of the key translations (scipy's ``CubicSpline(times, p,
    bc_type="natural")``), independent of the rotation. Both are C² at the interior keys
    with zero second derivatives (zero angular and linear acceleration) at the ends.

    Arguments:
        times: key times, shape (N,) or (*batch, N), strictly increasing, N ≥ 2.
        poses: key poses, an `SE3` of batch shape (*batch, N).
        tol: tolerance of the rotation's Newton solve, in (0, 1e-2] (see `ParkRavani`).
        max_steps: iteration limit of the rotation's Newton solve, a positive integer
            (see `ParkRavani`).
        extrapolate: outside [times[0], times[-1]]: ``"nan"`` (default), ``"clamp"`` or
            ``"extrapolate"`` (the end cubics continued).

    Raises:
        ValueError: for a bad `tol` or `max_steps` (named, before any solve), non-finite
            concrete key rotations or a rotation solve that does not converge (naming the
            key); see `ParkRavani`.

    Attributes:
        keys: the key poses.
        a, b, c: the rotation's cubic coefficients per segment, (*batch, N − 1, 3).
        knot_velocities: body angular velocity at each key, (*batch, N, 3).
        num_steps: iterations of the rotation's Newton solve, int32 (*batch,).
        converged: whether that solve converged, bool (*batch,).
        t_ref: the reference time (a static float; see `splines.AbstractSpline`).

    Rates: `angular_velocity` / `angular_acceleration` in the body frame,
    `linear_velocity` / `linear_acceleration` the derivatives of the translation (world
    frame).
    """

    keys: lie.SE3

    def __init__(
        self,
        times: ArrayLike,
        poses: lie.SE3,
        *,
        tol: float | None = None,
        max_steps: int = 32,
        extrapolate: str = "nan",
    ):
        tol = check_tol(tol, poses.dtype if isinstance(poses, lie.SE3) else float)
        max_steps = check_max_steps(max_steps)
        self.extrapolate, self.t_ref, self._knots = prepare_keys(
            times, poses, extrapolate, (lie.SE3,)
        )
        rot, trans = poses.parts()
        q = rot.wxyz
        assert trans is not None
        if lie.checks.is_concrete(q):
            _refuse_non_finite(np.asarray(q), "poses.rotation")
        self.keys = poses
        a, b, c, w, info, self._table = _se3_tables(
            self._knots, q, trans.astype(q.dtype), tol, max_steps
        )
        self.a, self.b, self.c, self.knot_velocities = a, b, c, w
        self.num_steps, self.converged, worst = info
        if lie.checks.is_concrete(worst) and lie.checks.is_concrete(self.converged):
            _refuse_unconverged(
                np.asarray(self.converged), np.asarray(worst), q, max_steps, "poses", tol
            )

    @property
    def value_type(self) -> type:
        """`lie.SE3`."""
        return lie.SE3

    def _kernel(self, row: Array, tau: Array, order: int) -> Segment:
        value, angular = self._rotation(row, tau, order)
        p0, e, f, g = row[:, 13:16], row[:, 16:19], row[:, 19:22], row[:, 22:25]
        s = tau[:, None]
        trans = p0 + ((g * s + f) * s + e) * s
        if order == 0:
            return Segment(value, trans, (), ())
        dp = (3.0 * g * s + 2.0 * f) * s + e
        return Segment(value, trans, angular, (dp, 6.0 * g * s + 2.0 * f)[:order])


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
