"""The row solve of `splines.RollingShutterCamera.project`: Newton's method on
g(v) = v − Y(v), Y(v) the row where row v's rotation sees the point, with the implicit
function theorem's derivatives (splines.rolling_shutter's docstring has the method)."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array

from lie.compilation import jit

from ._base import AbstractSpline

__all__ = ["Projection", "project_compiled"]


class Projection(NamedTuple):
    """What `RollingShutterCamera.project` returns with ``full_output=True``.

    Attributes:
        uv: pixels (*P, 2), NaN where the solve failed or the point is behind the camera.
        dt: the time each point was seen, in seconds after its frame's time t_n
            (time_offset + r(v) · readout / H), shape (*P,).
        num_steps: the Newton iterations run (the largest over the points), shape ().
        converged: per point, whether the last update was below the tolerance, (*P,).
    """

    uv: Array
    dt: Array
    num_steps: Array
    converged: Array


def _pose_points(spline: AbstractSpline, s: Array, points: Array) -> Array:
    """Camera-frame coordinates of world directions (SO3 spline) or points (SE3) at s."""
    return spline.evaluate(s).inverse().apply(points)  # Rᵀd, or Rᵀ(p − c) for poses


def _project_rows(rs: Any, spline: AbstractSpline, base, points, v):
    """(u, v') seen at row v's time for every point: the fixed-point map of the solve."""
    s = base + rs.row_delays(v).astype(base.dtype)
    cam = _pose_points(spline, s, points)
    uv = rs.camera.project(cam)
    return uv


def _project(rs: Any, spline: AbstractSpline, base, points, max_steps: int):
    shape = base.shape
    base_f, pts = base.reshape(-1), points.reshape(-1, 3)
    n = base_f.shape[0]
    dtype = base.dtype
    f64 = dtype == jnp.float64
    tol = 1e-9 if f64 else 1e-3
    # g′ by a forward difference over `delta` rows, from the same evaluation as g (one
    # spline evaluation of 2P times per step: a forward-mode derivative through the
    # spline compiled to a program several times larger). Its error only slows Newton's
    # convergence, by a factor of about 1e-6 per step.
    delta = 1e-3 if f64 else 0.5
    stop = jax.lax.stop_gradient
    c_rs, c_sp, c_base, c_pts = jax.tree_util.tree_map(stop, (rs, spline, base_f, pts))
    base2 = jnp.concatenate([c_base, c_base])
    pts2 = jnp.concatenate([c_pts, c_pts])

    def seen_and_slope(v):
        uv = _project_rows(c_rs, c_sp, base2, pts2, jnp.concatenate([v, v + delta]))
        return uv[:n], (uv[n:] - uv[:n]) / delta

    def cond(state):
        k, _, step, _ = state
        return (k < max_steps) & jnp.any(~(jnp.abs(step) <= tol) & ~jnp.isnan(step))

    def body(state):
        k, v, _, _ = state
        uv, duv = seen_and_slope(v)
        step = (v - uv[:, 1]) / (1 - duv[:, 1])
        return k + 1, v - step, step, duv

    v0 = jnp.full_like(base_f, (rs.height - 1) / 2)  # start at the middle row
    inf = jnp.full_like(v0, jnp.inf)
    init = (jnp.zeros((), jnp.int32), v0, inf, jnp.zeros((n, 2), dtype))
    k, v_star, step, slope = jax.lax.while_loop(cond, body, init)
    converged = jnp.abs(step) <= tol
    v_star = stop(jnp.where(converged, v_star, jnp.nan))
    # One Newton step at the root, differentiated: the implicit function theorem's
    # derivative dv = −∂g/∂θ / g′ (its value moves by the last residual only), and
    # u = U(θ, v*) + ∂U/∂v (v − v*) for the total derivative of u.
    seen = _project_rows(rs, spline, base_f, pts, v_star)
    slope = stop(slope)
    v = v_star - (v_star - seen[:, 1]) / (1 - slope[:, 1])
    uv = jnp.stack([seen[:, 0] + slope[:, 0] * (v - v_star), v], axis=-1)
    uv = jnp.where(converged[:, None], uv, jnp.nan)
    dt = rs.row_delays(v).astype(dtype)
    return Projection(uv.reshape(*shape, 2), dt.reshape(shape), k, converged.reshape(shape))


#: `RollingShutterCamera.project`'s solve: (camera, spline with t_ref = 0, frame offsets
#: (*P,), points (*P, 3), max_steps) → `Projection`.
project_compiled = jit(_project, solver=True)
