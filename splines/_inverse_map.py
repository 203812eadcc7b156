"""Sampling maps from a target camera into a rolling-shutter frame: the computation of
`splines.rolling_shutter.inverse_map`.

For output pixel x = (x, y) of the target camera (intrinsics K_t, a rotation R_t(y) per
output row: one for all rows for a global-shutter virtual camera, or another frame's row
rotations), the world direction it sees is d = R_t(y) K_t⁻¹ (x, y, 1). The source frame
saw d in its row v where v = Y(v), Y(v) the row of π(K R(t(n, v))ᵀ d) (row time t(n, v) of
`RollingShutterCamera`); the map entry is the source pixel (U(v), Y(v)) at that root.

How it is computed, for all pixels at once (one compiled program; no loop over rows or
pixels):

- The source rotations are evaluated once, at every source row's time, and kept as the
  matrices N_j = K Q_jᵀ with Q_j = R_mᵀ R(t(n, j)) relative to the middle row's rotation
  R_m (j = 0 … H − 1); between rows N(v) is the linear blend of its two rows' matrices
  (the projection does not see the blend's scale). The blend differs from the spline by
  about 1e-12 rad, apart from where a gyro sample's rate step Δω falls inside a row: up to
  ‖Δω‖ δt / 4 there (δt the line delay; 2e-5 px on hand shake at 800 × 600).
- Per pixel, e = R_mᵀ d = B_y (x, y, 1) with B_y = R_mᵀ R_t(y) K_t⁻¹ per output row, and
  N(v) e = K R(t(n, v))ᵀ d: a lookup is 18 scalar gathers (two rows' matrices) per pixel.
- The row (``method="iterate"``): on a coarse grid (every `GRID`-th pixel, the grid
  continued past the last row and column), the middle-row guess v₀ = Y(m) (no lookup:
  N = K there), then the secant method on g(v) = v − Y(v) from (m, v₀) until every grid
  point's update is below 1e-3 px (float32) or 1e-9 px (float64); Y's slope is the
  rolling shutter's small coupling (about 0.03 per rad/s for a 33 ms readout), so three
  or four steps suffice. The grid's roots are interpolated linearly to every pixel
  (reshapes and broadcasts, no gathers) and one lookup there gives the map: its row
  misses the root by the slope times the interpolation error (below 1e-3 rows).
- ``method="middle_row"``: what gyroflow's shader does (the middle row's matrix picks the
  row, that row's matrix maps the pixel): the map is (U(v₀), Y(v₀)), one lookup per
  pixel, with an error of about λ |v₀ − v*| px (λ the slope above): docs/video.md has
  figures.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

import lie
from lie import quaternion as quat
from lie.camera import PinholeCamera
from lie.compilation import jit

from ._base import AbstractSpline

__all__ = ["GRID", "METHODS", "MapInfo", "maps_compiled"]

#: The row solvers of `inverse_map`, the default first.
METHODS = ("iterate", "middle_row")

#: The spacing in pixels of the coarse grid on which ``"iterate"`` solves for the row.
GRID = 4


class MapInfo(NamedTuple):
    """What `inverse_map` returns with ``full_output=True`` besides the maps.

    Attributes:
        num_steps: the secant steps run (0 for ``"middle_row"``), shape ().
        residual: the largest |Y(v) − v| over the pixels with a finite map, in source
            rows: how far the map is from consistent (the middle-row guess's own error for
            ``"middle_row"``), shape ().
    """

    num_steps: Array
    residual: Array


def _gather(table: Array, index: Array) -> Array:
    return table.at[index].get(mode="promise_in_bounds")


def _largest(x: Array) -> Array:
    """max |x| over the finite entries (0 if none)."""
    return jnp.max(jnp.where(jnp.isfinite(x), jnp.abs(x), jnp.zeros_like(x)))


def _stored(x: Array) -> Array:
    """x, computed once and stored: divided by a one that XLA cannot fold (x / 1 is x
    bit for bit), so that XLA's CPU backend does not fuse the small tables' computation
    into every pixel's gather (it copies cheap producers into each consumer, not
    divisions). Without it the per-row quaternions were recomputed per pixel."""
    return x / jnp.where(x != x, 2.0, 1.0).astype(x.dtype)


def _maps(
    spline: AbstractSpline,
    rs: Any,
    base: Array,
    target_q: Array,
    target_camera: PinholeCamera,
    middle_only: bool,
    max_steps: int,
    with_residual: bool,
):
    cam = rs.camera
    h_in = cam.height
    dtype = base.dtype
    tol = 1e-9 if dtype == jnp.float64 else 1e-3
    mid = (h_in - 1) / 2
    rows = jnp.arange(h_in, dtype=dtype)
    delays = rs.row_delays(jnp.concatenate([rows, jnp.full((1,), mid, dtype)]))
    q_all = spline.evaluate(base + delays.astype(dtype)).wxyz  # every row, then the middle
    q_mid = q_all[-1:]
    # N_j = K Q_jᵀ with Q_j = R_mᵀ R_j, so that N_j e = K R_jᵀ d for e = R_mᵀ d; rows
    # between j and j + 1 blend N_j and N_{j+1} linearly.
    q_rel = quat.relative(jnp.broadcast_to(q_mid, (h_in, 4)), q_all[:-1])
    k_mat = cam.matrix().astype(dtype)
    n_tab = lie.arrays.matmul(
        jnp.broadcast_to(k_mat, (h_in, 3, 3)), quat.as_matrix(quat.conjugate(q_rel))
    ).reshape(h_in, 9)
    d_tab = jnp.concatenate([n_tab[1:] - n_tab[:-1], n_tab[-1:] - n_tab[-2:-1]])
    n_tab, d_tab = _stored(n_tab), _stored(d_tab)
    n_cols = [n_tab[:, k] for k in range(9)]
    d_cols = [d_tab[:, k] for k in range(9)]

    # e = B_y (x, y, 1) with B_y = R_mᵀ R_t(y) K_t⁻¹ per output row.
    h_out, w_out = target_camera.height, target_camera.width
    tq = jnp.broadcast_to(target_q, (h_out, 4))
    rel_t = quat.as_matrix(quat.relative(jnp.broadcast_to(q_mid, (h_out, 4)), tq))
    k_inv = jnp.broadcast_to(target_camera.inverse_matrix().astype(dtype), (h_out, 3, 3))
    b = lie.arrays.matmul(rel_t, k_inv)

    def directions(b_rows, xs, ys):
        """e for the pixels (xs (W,), ys (R,)) of rows with matrices b_rows (R, 3, 3)."""
        return [
            b_rows[:, k, 0][:, None] * xs[None, :]
            + (b_rows[:, k, 1] * ys + b_rows[:, k, 2])[:, None]
            for k in range(3)
        ]

    def pixel(r):
        front = r[2] > 0
        z = jnp.where(front, r[2], jnp.ones_like(r[2]))
        nan = jnp.full_like(z, jnp.nan)
        return jnp.where(front, r[0] / z, nan), jnp.where(front, r[1] / z, nan)

    def seen(e, v, tables=(n_cols, d_cols), store=True):
        """(U(v), Y(v)): where the rotation of (fractional) source row v sees e."""
        n_cols, d_cols = tables
        jf = jnp.clip(jnp.floor(v), 0, h_in - 2)
        jf = jnp.where(jnp.isfinite(jf), jf, jnp.zeros_like(jf))
        j = jf.astype(jnp.int32)
        f = v - jf
        r = []
        for i in range(3):
            at = sum(_gather(n_cols[3 * i + k], j) * e[k] for k in range(3))
            slope = sum(_gather(d_cols[3 * i + k], j) * e[k] for k in range(3))
            r.append(at + f * slope)
        u, y = pixel(r)
        if not store:  # used once (the map): let XLA fuse them into the output
            return u, y
        return _stored(u), _stored(y)  # each used twice: computed once

    def middle_guess(e):
        """The row where the middle row's rotation (N = K there) sees e."""
        return pixel([sum(k_mat[i, k] * e[k] for k in range(3)) for i in range(3)])[1]

    xs = jnp.arange(w_out, dtype=dtype)
    ys = jnp.arange(h_out, dtype=dtype)
    e = directions(b, xs, ys)
    if middle_only:
        v0 = middle_guess(e)
        u, y = seen(e, v0, store=with_residual)
        residual = _largest(y - v0) if with_residual else jnp.asarray(jnp.nan, dtype)
        return jnp.stack([u, y], axis=-1), MapInfo(jnp.zeros((), jnp.int32), residual)

    # The root on a coarse grid (every GRID-th pixel, the grid continued past the last
    # row and column), by the secant method from the middle-row guess.
    n_x, n_y = -(-w_out // GRID) + 1, -(-h_out // GRID) + 1
    # The coarse rows' matrices, continued linearly past the last output row.
    ys_c = np.arange(n_y) * GRID
    lo_c = np.clip(ys_c, 0, max(h_out - 2, 0))
    hi_c = np.minimum(lo_c + 1, h_out - 1)
    frac = jnp.asarray(ys_c - lo_c, dtype)[:, None, None]
    b_c = b[lo_c] + frac * (b[hi_c] - b[lo_c])
    e_c = directions(b_c, jnp.arange(n_x, dtype=dtype) * GRID, jnp.asarray(ys_c, dtype))
    # The solve runs on values without gradients (a `while_loop`): derivatives of the
    # maps hold the interpolated row fixed.
    e_c, tables = jax.lax.stop_gradient((e_c, (n_cols, d_cols)))
    v0 = jax.lax.stop_gradient(middle_guess(e_c))
    _, y1 = seen(e_c, v0, tables)

    def cond(state):
        k, _, _, _, _, step = state
        return (k < max_steps) & (step > tol)

    def body(state):
        k, v_prev, g_prev, v, g, _ = state
        den = g - g_prev
        ok = den != 0
        v_new = jnp.where(ok, v - g * (v - v_prev) / jnp.where(ok, den, 1), v)
        _, y = seen(e_c, v_new, tables)
        return k + 1, v, g, v_new, v_new - y, _largest(v_new - v)

    m = jnp.full_like(v0, mid)
    inf = jnp.asarray(jnp.inf, dtype)
    init = (jnp.zeros((), jnp.int32), m, m - v0, v0, v0 - y1, inf)
    k, _, _, v_c, _, _ = jax.lax.while_loop(cond, body, init)
    v_c = jax.lax.stop_gradient(v_c)
    # The root linearly interpolated to every pixel (reshapes and broadcasts, no
    # gathers), then one fixed-point lookup there: the map's row error is the slope
    # dY/dv (≈ 0.03 per rad/s) times the interpolation error (below 1e-3 rows).
    v_full = _upsample(_upsample(v_c, w_out, 1), h_out, 0)
    u, y = seen(e, v_full, store=with_residual)
    residual = _largest(y - v_full) if with_residual else jnp.asarray(jnp.nan, dtype)
    return jnp.stack([u, y], axis=-1), MapInfo(k, residual)


def _upsample(x: Array, size: int, axis: int) -> Array:
    """Linear interpolation along `axis` of samples at 0, GRID, 2·GRID, … (at least
    ⌈size/GRID⌉ + 1 of them) to the points 0, 1, …, size − 1."""
    x = jnp.moveaxis(x, axis, -1)
    lo, hi = x[..., :-1, None], x[..., 1:, None]
    w = (jnp.arange(GRID, dtype=x.dtype) / GRID).reshape((1,) * (lo.ndim - 1) + (GRID,))
    out = (lo + w * (hi - lo)).reshape(*x.shape[:-1], -1)[..., :size]
    return jnp.moveaxis(out, -1, axis)


#: The maps of `splines.rolling_shutter.inverse_map`: (spline with t_ref = 0, the
#: `RollingShutterCamera`, the source frame's time offset (), target quaternions (4,) or
#: (H_out, 4), target camera, middle_only, max_steps, with_residual) → (maps, `MapInfo`;
#: its residual NaN unless with_residual).
maps_compiled = jit(_maps, solver=True)
