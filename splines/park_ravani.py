"""Park & Ravani (1997) C² cubic rotation splines, recursive and global.

Segment i (keys i → i+1, length h_i), τ = (t − t_i)/h_i ∈ [0, 1]:

    R(t) = R_i exp([p_i(τ)]×),   p_i(τ) = a_i τ³ + b_i τ² + c_i τ,   a_i + b_i + c_i = r_i,

r_i = log(R_iᵀ R_{i+1}). Body angular velocity ω = J_r(p) ṗ / h and acceleration
ω̇ = (J_r(p) p̈ + C(p, ṗ)) / h², dots in τ (Park & Ravani 1997; docs/design.md §4).

Two ways to choose the coefficients:

- ``method="recursive"``: the published forward recursion. Segment 0 starts from a given
  ω₀, ω̇₀ (default zero: b₀ = c₀ = 0), and each next segment copies ω and ω̇ from the end of
  the previous one: c_i = k J_r(r_{i−1}) ṗ_{i−1}(1), b_i = ½k² (J_r(r_{i−1}) p̈_{i−1}(1) +
  C(r_{i−1}, ṗ_{i−1}(1))), a_i = r_i − b_i − c_i with k = h_i/h_{i−1}. Implemented with
  `jax.lax.scan`. UNSTABLE: the linearised recursion has an eigenvalue ≈ −(2 + √3) per key,
  so the coefficients grow like 3.7ⁿ; only usable for a handful of keys.
- ``method="global"`` (default): the angular velocities ω_k at all keys are unknowns; each
  segment is the cubic Hermite polynomial with ṗ_i(0) = h_i ω_i and
  ṗ_i(1) = h_i J_r(r_i)⁻¹ ω_{i+1}, and ω̇ must be continuous at every interior key, plus
  either natural ends (ω̇ = 0 at both ends) or clamped ends (given ω at both ends). These are
  3N nonlinear equations, quadratic in the ω_k, with a block-tridiagonal Jacobian. They
  are solved by a damped Newton iteration from ω = 0, each step preceded, while far from
  the root, by solving every equation for its own key's velocity with the neighbours held
  (a cubic per key in closed form; docs/design.md §4.4): each step is one O(N) block solve
  (block Thomas elimination in short chunks in parallel, then the Schur-complement
  system on the chunk separators, partitioned the same way; `jax.lax.scan`), and since
  the equations are quadratic the merit along the Newton step is a quartic in the step
  length, minimised on a grid (docs/design.md §4.4). It stops when every key's update is
  below ``tol`` relative to that key's velocity scale; a solve that does not converge raises a
  `ValueError` naming a key (concrete input) or gives NaN for that sequence (under jit).
  Any optimistix root finder can be passed instead (`solver=`), applied to the same
  scaled equations. Reverse-mode gradients with respect to the key rotations and times
  come from the implicit function theorem (a `custom_vjp`: one transposed block solve),
  so `grad` costs about one more Newton step. Forward-mode derivatives (`jvp`,
  `jacfwd`) through the global constructor are not supported. The result stays bounded
  on long sequences.
"""

from __future__ import annotations

import functools
import warnings
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

import lie
from lie import kinematics as kin
from lie import quaternion as quat
from lie.compilation import jit

from ._base import (
    AbstractKnotSpline,
    Segment,
    check_vector,
    prepare_keys,
    segment_table,
)

__all__ = ["ParkRavani", "park_ravani_coefficients"]

_METHODS = ("global", "recursive")

#: The recursion warns once a coefficient exceeds this factor times max(π, ‖b₀‖, ‖c₀‖).
_RECURSIVE_BOUND = 1e3


def _recursive(r: Array, h: Array, w0: Array, dw0: Array):
    """The forward recursion of Park & Ravani (1997); r (S, 3), h (S,) → a, b, c, ω_k."""
    c0 = h[0] * w0
    b0 = 0.5 * h[0] * h[0] * dw0
    a0 = r[0] - b0 - c0

    def step(carry, inp):
        a, b, c, h_prev = carry
        r_prev, r_i, h_i = inp
        k = h_i / h_prev
        # ω and ω̇ at the end of the previous segment (in its τ units): ṗ(1), p̈(1).
        pd = 3.0 * a + 2.0 * b + c
        pdd = 6.0 * a + 2.0 * b
        c_new = k * kin.jr_apply(r_prev, pd)
        b_new = 0.5 * k * k * (kin.jr_apply(r_prev, pdd) + kin.jr_derivative_apply(r_prev, pd))
        a_new = r_i - b_new - c_new
        out = (a_new, b_new, c_new)
        return (*out, h_i), out

    _, (a, b, c) = jax.lax.scan(step, (a0, b0, c0, h[0]), (r[:-1], r[1:], h[1:]))
    a = jnp.concatenate([a0[None], a], axis=0)
    b = jnp.concatenate([b0[None], b], axis=0)
    c = jnp.concatenate([c0[None], c], axis=0)
    # Body ω at the keys: c_0/h_0 at the first, J_r(r_i) ṗ_i(1)/h_i at the end of segment i.
    w_end = kin.jr_apply(r, 3.0 * a + 2.0 * b + c) / h[:, None]
    return a, b, c, jnp.concatenate([c[:1] / h[0], w_end], axis=0)


def _hermite(r: Array, h: Array, w: Array, x: Array):
    """Cubic coefficients from the knot velocities w (S + 1, 3) and x = J_r(r)⁻¹ w[1:]
    (S, 3); r (S, 3), h (S, 1)."""
    c = h * w[:-1]
    d = h * x  # ṗ(1) with J_r(r) ṗ(1)/h = ω_{i+1}
    b = 3.0 * r - 2.0 * c - d
    a = -2.0 * r + c + d
    return a, b, c


# ---------------------------------------------------------------------------------------
# The global solve: Newton's method on the C² conditions (docs/design.md §4.4).


def _mm(a: Array, b: Array) -> Array:
    """Batched small matrix product (*, i, j) @ (*, j, k), written out over j (XLA's CPU
    backend turns a reduction over a tiny axis into a slow library call: 10× here)."""
    out = a[..., :, 0, None] * b[..., None, 0, :]
    for j in range(1, a.shape[-1]):
        out = out + a[..., :, j, None] * b[..., None, j, :]
    return out


def _mv(a: Array, x: Array) -> Array:
    """Batched matrix-vector product (*, i, j) @ (*, j), written out over j."""
    out = a[..., :, 0] * x[..., None, 0]
    for j in range(1, a.shape[-1]):
        out = out + a[..., :, j] * x[..., None, j]
    return out


def _operators(r: Array) -> tuple[Array, Array, Array, Array]:
    """J_r(r_i), J_r(r_i)⁻¹, N_i (S, 3, 3) and the coefficients (f₁, f₂, g₁, g₂, h) (5, S).

    From one set of coefficients (`lie.kinematics.jacobian_coefficients`), with K = [r]×:
    J_r = I − f₁K + f₂K², J_r⁻¹ = I + ½K + hK², and C(r, x) = (rᵀx) N x + f₂|x|² r with
    N = −f₂I − g₁K + g₂K², so that the Newton steps evaluate C and ∂C/∂x =
    N x rᵀ + (rᵀx) N + 2f₂ r xᵀ without trigonometry. J_r⁻¹'s coefficient is finite up to
    θ = π (the key steps' range)."""
    coef = kin.jacobian_coefficients(r)
    f1, f2, g1, g2, h = (c[:, None, None] for c in coef)
    k = kin.hat(r)
    k2 = _mm(k, k)
    eye = jnp.asarray(np.eye(3), r.dtype)[None]
    jr = eye - f1 * k + f2 * k2
    jr_inv = eye + 0.5 * k + h * k2
    bend = g2 * k2 - g1 * k - f2 * eye
    return jr, jr_inv, bend, coef


def _mm_t(a: Array, b: Array) -> Array:
    """Small matrix products with the batch axes last: (i, j, *B) @ (j, k, *B) → (i, k, *B).

    The block solve keeps its 3×3 blocks in this layout, so that every operation runs over
    contiguous batch vectors (with 3 × 3 as the last axes XLA's CPU code vectorises over
    axes of length 3: 1.2–1.5× slower here)."""
    out = a[:, 0, None] * b[None, 0]
    for j in range(1, a.shape[1]):
        out = out + a[:, j, None] * b[None, j]
    return out


#: Up to this many 3×3 matrices (`_inv3_t`) or keys (the Newton step's reductions) the
#: solve is written as the smaller program (a short sequence's first call is mostly its
#: compilation); above it as the one that stores fewer intermediates (runs faster).
_FEW = 128


def _inv3_t(a: Array) -> Array:
    """Inverse of 3×3 matrices (3, 3, *B) by the adjugate (the blocks are well conditioned).

    The cofactors a[i+1, j+1] a[i+2, j+2] − a[i+1, j+2] a[i+2, j+1] (indices mod 3) are
    the same products in the same order either way: for a few matrices (a short sequence's
    solve) they are products of the matrix with its rows and columns rotated, slices of the
    matrix repeated along both axes (a smaller program: compiles faster); for many, entry
    by entry, which XLA fuses without storing the rotated copies (at 10⁵ keys the
    whole-array form made the build 5–10 % slower)."""
    if a.size // 9 <= _FEW:
        twice = jnp.concatenate([a, a], axis=0)
        twice = jnp.concatenate([twice, twice], axis=1)
        c = twice[1:4, 1:4] * twice[2:5, 2:5] - twice[1:4, 2:5] * twice[2:5, 1:4]
        inv_det = 1.0 / (a[0, 0] * c[0, 0] + a[0, 1] * c[0, 1] + a[0, 2] * c[0, 2])
        return jnp.swapaxes(c, 0, 1) * inv_det[None, None]
    e = [
        [
            a[(i + 1) % 3, (j + 1) % 3] * a[(i + 2) % 3, (j + 2) % 3]
            - a[(i + 1) % 3, (j + 2) % 3] * a[(i + 2) % 3, (j + 1) % 3]
            for j in range(3)
        ]
        for i in range(3)
    ]
    inv_det = 1.0 / (a[0, 0] * e[0][0] + a[0, 1] * e[0][1] + a[0, 2] * e[0][2])
    return jnp.stack([jnp.stack([e[j][i] * inv_det for j in range(3)]) for i in range(3)])


def _thomas(lower: Array, diag: Array, upper: Array, rhs: Array, last_spike: bool = False):
    """Block Thomas elimination along axis 0, vectorised over the last axis.

    Arguments:
        lower, diag, upper: blocks (m, 3, 3, P) of P independent block-tridiagonal
            systems (lower[0] and upper[m − 1] are ignored).
        rhs: right-hand sides (m, 3, k, P).
        last_spike: also solve for the right-hand side that is −upper[m − 1] in the last
            row and zero elsewhere (3 columns). Its forward sweep is free: the eliminated
            last row is −x[m − 1] = −(reduced diag)⁻¹ upper[m − 1], which the sweep
            computes anyway, so only the back substitution runs for it.

    Returns:
        The solutions, shape (m, 3, k, P); with `last_spike` a pair (those, the spike's
        solution (m, 3, 3, P)).
    """
    zero_x = jnp.zeros(diag.shape[1:], diag.dtype)
    zero_y = jnp.zeros(rhs.shape[1:], rhs.dtype)

    def forward(carry, row):
        x_prev, y_prev = carry
        low, d, up, b = row
        inv = _inv3_t(d - _mm_t(low, x_prev))
        x, y = _mm_t(inv, up), _mm_t(inv, b - _mm_t(low, y_prev))
        return (x, y), (x, y)

    lower = lower.at[0].set(0.0)
    _, (x, y) = jax.lax.scan(forward, (zero_x, zero_y), (lower, diag, upper, rhs))

    # Back substitution; with `last_spike` also the spike's, s[m − 1] = −x[m − 1] and
    # s[k] = −x[k] s[k + 1] (the identity carried in).
    eye = jnp.broadcast_to(jnp.eye(3, dtype=diag.dtype)[..., None], zero_x.shape)

    def backward(carry, row):
        nxt, nxt_s = carry
        xk, yk = row
        out = yk - _mm_t(xk, nxt)
        out_s = None if nxt_s is None else -_mm_t(xk, nxt_s)
        return (out, out_s), (out, out_s)

    init = (zero_y, eye if last_spike else None)
    _, (sol, spike) = jax.lax.scan(backward, init, (x, y), reverse=True)
    return (sol, spike) if last_spike else sol


#: Rows per chunk of the partitioned block solve (a sequential step costs about the same
#: for one chunk or many, so chunks are short and the separator system recurses).
_CHUNK = 16

#: Up to this many rows one block Thomas elimination is used (a smaller program: compiles
#: about a third faster, and a sequential scan of this length costs well under 1 ms).
_DIRECT_ROWS = 128


def _block_solve(lower: Array, diag: Array, upper: Array, rhs: Array) -> Array:
    """Solves a block-tridiagonal system with 3×3 blocks; O(n) work, O(log n) scans.

    Row k reads lower[k] x_{k−1} + diag[k] x_k + upper[k] x_{k+1} = rhs[k] (lower[0] and
    upper[n − 1] must be zero). See `_block_solve_t`.

    Arguments:
        lower, diag, upper: (n, 3, 3) blocks.
        rhs: (n, 3).

    Returns:
        x, shape (n, 3).
    """
    t = functools.partial(jnp.transpose, axes=(1, 2, 0))
    return _block_solve_t(t(lower), t(diag), t(upper), rhs.T).T


def _block_solve_t(lower: Array, diag: Array, upper: Array, rhs: Array) -> Array:
    """`_block_solve` with the row axis last: blocks (3, 3, n), rhs and x (3, n).

    Up to `_DIRECT_ROWS` rows: one block Thomas elimination. Otherwise the rows are split
    into P chunks of m rows with one separator row after each chunk; the chunks are
    eliminated in parallel (block Thomas, `_thomas`), which leaves a block-tridiagonal
    system in the separators (their Schur complement, diagonally dominant when the matrix
    is), solved the same way (recursively).
    """
    n = diag.shape[-1]
    dtype = diag.dtype
    if n <= _DIRECT_ROWS:

        def rows_one(x):  # (..., n) -> (n, ..., 1)
            return jnp.moveaxis(x, -1, 0)[..., None]

        one = _thomas(rows_one(lower), rows_one(diag), rows_one(upper), rows_one(rhs[:, None]))
        return jnp.moveaxis(one[:, :, 0, 0], 0, -1)
    m = _CHUNK
    p = -(-(n + 1) // (m + 1))
    pad = p * (m + 1) - n

    def rows(x, fill):  # (..., n) -> (m + 1, ..., P): row j(m + 1) + i at [i, ..., j]
        x = jnp.concatenate([x, fill], axis=-1).reshape(*x.shape[:-1], p, m + 1)
        return jnp.moveaxis(x, -1, 0)

    zero = jnp.zeros((3, 3, pad), dtype)
    eye = jnp.broadcast_to(jnp.eye(3, dtype=dtype)[..., None], (3, 3, pad))
    low, d, up = rows(lower, zero), rows(diag, eye), rows(upper, zero)
    b = rows(rhs, jnp.zeros((3, pad), dtype))  # (m + 1, 3, P)
    # Chunks (m, …, P): right-hand sides [b, −lower at the first row, −upper at the last].
    cl, cd, cu, cb = low[:m], d[:m], up[:m], b[:m]
    spike_l = jnp.zeros((m, 3, 3, p), dtype).at[0].set(-cl[0])
    local, w = _thomas(cl, cd, cu, jnp.concatenate([cb[:, :, None], spike_l], axis=2), True)
    y, v = local[:, :, 0], local[:, :, 1:4]  # (m, 3, P), (m, 3, 3, P)
    # Separator j (after chunk j) couples the last row of chunk j and the first of j + 1;
    # chunk j's rows are y + v x_{s(j−1)} + w x_{s(j)}.
    sa, sd, sc, sb = low[m], d[m], up[m], b[m]

    def after(x):  # x at chunk j + 1, zero after the last
        return jnp.concatenate([x[..., 1:], jnp.zeros_like(x[..., :1])], axis=-1)

    v_next, w_next, y_next = after(v[0]), after(w[0]), after(y[0])
    r_low = _mm_t(sa, v[m - 1])
    r_diag = sd + _mm_t(sa, w[m - 1]) + _mm_t(sc, v_next)
    r_up = _mm_t(sc, w_next)
    r_rhs = sb - _mm_t(sa, y[m - 1][:, None])[:, 0] - _mm_t(sc, y_next[:, None])[:, 0]
    sep = _block_solve_t(r_low, r_diag, r_up, r_rhs)  # (3, P)
    sep_prev = jnp.concatenate([jnp.zeros_like(sep[:, :1]), sep[:, :-1]], axis=-1)
    x = y
    for j in range(3):
        x = x + v[:, :, j] * sep_prev[None, j : j + 1] + w[:, :, j] * sep[None, j : j + 1]
    out = jnp.concatenate([x, sep[None]], axis=0)  # (m + 1, 3, P)
    return jnp.moveaxis(out, 0, -1).reshape(3, -1)[:, :n]


class _System(NamedTuple):
    """The constant parts of the scaled C² equations of one key sequence (S segments)."""

    r: Array  # (S, 3) key steps
    h: Array  # (S,) segment lengths
    jr: Array  # (S, 3, 3) J_r(r_i)
    jr_inv: Array  # (S, 3, 3) J_r(r_i)⁻¹
    bend: Array  # (S, 3, 3) and
    radial: Array  # (S,): h_i C(r_i, x) = (r_iᵀx) bend_i x + radial_i |x|² r_i
    w_start: Array  # (S + 1,) weight of the segment starting at key k in row k
    w_end: Array  # (S + 1,) weight of the segment ending at key k in row k
    ends: Array | None  # (2, 3) clamped end velocities, or None (natural ends)
    axis: Array  # (S + 1, 3) and five (S + 1,) vectors: the rows split along r̂
    plane: tuple[Array, ...]  # (`_local_constants`; row 0 and clamped ends: linear)


def _system(r: Array, h: Array, ends: Array | None) -> _System:
    """The constant parts of the scaled equations for key steps r (S, 3), segment lengths
    h (S,) and clamped end velocities (2, 3) or None.

    Row k of the scaled equations is row k of docs/design.md §4.4 times
    h_{k−1}h_k/(2(h_{k−1} + h_k)) (h_0/2 and h_{S−1}/2 at the ends): the diagonal blocks
    are 4I plus the quadratic term, and the rows are in units of angular velocity."""
    one = jnp.ones((1,), h.dtype)
    total = h[:-1] + h[1:]
    w_start = jnp.concatenate([one, h[:-1] / total, 0.0 * one])
    w_end = jnp.concatenate([0.0 * one, h[1:] / total, one])
    jr, jr_inv, bend, coef = _operators(r)
    axis, plane = _local_constants(r, coef, w_end[1:] * h)
    # Rows without a quadratic term (row 0, clamped ends) read 4ω = b: the split with
    # j = 1, γ = μ = 0 and any axis.
    e_x = jnp.asarray([[1.0, 0.0, 0.0]], r.dtype)
    lin = (1.0, 0.0, 0.0, 0.0, 0.0)
    if ends is None:
        axis = jnp.concatenate([e_x, axis])
        plane = tuple(
            jnp.pad(x, (1, 0), constant_values=v) for x, v in zip(plane, lin, strict=True)
        )
    else:
        axis = jnp.concatenate([e_x, axis[:-1], e_x])
        plane = tuple(
            jnp.pad(x[:-1], 1, constant_values=v) for x, v in zip(plane, lin, strict=True)
        )
    bend = h[:, None, None] * bend
    return _System(r, h, jr, jr_inv, bend, h * coef[1], w_start, w_end, ends, axis, plane)


def _residual(w: Array, sys: _System) -> Array:
    """The scaled C² conditions F(ω), shape (S + 1, 3) (see `_residual_terms`)."""
    return _residual_terms(w, sys)[0]


def _neighbours(w: Array, sys: _System) -> tuple[Array, Array]:
    """Each row's part from the other keys, b (S + 1, 3), and x = J_r(r)⁻¹ω[1:] (S, 3).

    Row k of F is 4ω_k + Q_k(ω_k) − b_k, with the quadratic term Q_k of `_residual_terms`:
    segment i contributes 4ω_i + 2J_r(r_i)⁻¹ω_{i+1} − 6r_i/h_i (−2b_i/h_i, ω̇ at its start)
    to row i and 2J_r(r_i)ω_i + 4ω_{i+1} − 6r_i/h_i + h_i C(r_i, J_r(r_i)⁻¹ω_{i+1}) (ω̇ at
    its end) to row i + 1, weighted w_start and w_end (which sum to 1). A clamped end row is
    4(ω − ω_given): b = 4ω_given."""
    x = _mv(sys.jr_inv, w[1:])
    secant = 6.0 * sys.r / sys.h[:, None]
    z = jnp.zeros((1, 3), w.dtype)
    b = sys.w_start[:, None] * jnp.concatenate([secant - 2.0 * x, z])
    b = b + sys.w_end[:, None] * jnp.concatenate([z, secant - 2.0 * _mv(sys.jr, w[:-1])])
    if sys.ends is not None:
        b = jnp.concatenate([4.0 * sys.ends[:1], b[1:-1], 4.0 * sys.ends[1:]])
    return b, x


def _residual_terms(w: Array, sys: _System) -> tuple[Array, Array]:
    """The scaled C² conditions F(ω) = 4ω + Q(ω) − b (`_neighbours`), shape (S + 1, 3), and
    ‖row k's quadratic term Q_k‖∞ (S + 1,) (0 at the first key and at clamped ends); F is
    quadratic in ω. Q_k = w_end h_{k−1} C(r_{k−1}, J_r(r_{k−1})⁻¹ω_k) for k ≥ 1."""
    b, x = _neighbours(w, sys)
    quad = _quadratic_rows(x, sys)
    return 4.0 * w + quad - b, jnp.max(jnp.abs(quad), axis=-1)


def _quadratic_rows(x: Array, sys: _System) -> Array:
    """The rows' quadratic terms Q (S + 1, 3) for x = J_r(r)⁻¹ω[1:] (S, 3): row k ≥ 1 is
    w_end h_{k−1} C(r_{k−1}, x_{k−1}); 0 at the first key and at clamped ends."""
    quad = sys.w_end[1:, None] * _quadratic(x, sys)
    if sys.ends is not None:
        quad = jnp.concatenate([quad[:-1], jnp.zeros_like(quad[-1:])])
    return jnp.pad(quad, ((1, 0), (0, 0)))


def _quadratic(x: Array, sys: _System) -> Array:
    """h_i C(r_i, x_i) (S, 3) for x (S, 3) (`_operators`)."""
    rx, xx = _dot(sys.r, x)[:, None], _dot(x, x)[:, None]
    return rx * _mv(sys.bend, x) + (sys.radial[:, None] * xx) * sys.r


def _dot(a: Array, b: Array) -> Array:
    """Row-wise dot products (S,) of (S, 3) arrays, written out (no tiny reduction)."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _jacobian(w: Array, sys: _System) -> tuple[Array, Array, Array]:
    """The blocks (lower, diag, upper) of ∂F/∂ω, each (S + 1, 3, 3)."""
    x = _mv(sys.jr_inv, w[1:])
    # h ∂C/∂x = h (N x rᵀ + (rᵀx) N + 2f₂ r xᵀ) (`_operators`)
    rx = _dot(sys.r, x)[:, None, None]
    nx = _mv(sys.bend, x)
    radial = 2.0 * sys.radial[:, None, None] * sys.r[:, :, None]
    dc = nx[:, :, None] * sys.r[:, None, :] + rx * sys.bend + radial * x[:, None, :]
    zero = jnp.zeros((1, 3, 3), w.dtype)
    eye = jnp.asarray(np.eye(3), w.dtype)
    quad = jnp.concatenate([zero, _mm(dc, sys.jr_inv)])
    lower = sys.w_end[:, None, None] * jnp.concatenate([zero, 2.0 * sys.jr])
    diag = 4.0 * eye[None] + sys.w_end[:, None, None] * quad
    upper = sys.w_start[:, None, None] * jnp.concatenate([2.0 * sys.jr_inv, zero])
    if sys.ends is not None:
        four = 4.0 * eye[None]
        lower = jnp.concatenate([zero, lower[1:-1], zero])
        diag = jnp.concatenate([four, diag[1:-1], four])
        upper = jnp.concatenate([zero, upper[1:-1], zero])
    return lower, diag, upper


def _transpose(lower: Array, diag: Array, upper: Array) -> tuple[Array, Array, Array]:
    """The blocks of the transposed block-tridiagonal matrix."""
    zero = jnp.zeros_like(diag[:1])
    t = functools.partial(jnp.swapaxes, axis1=-1, axis2=-2)
    return (
        jnp.concatenate([zero, t(upper[:-1])]),
        t(diag),
        jnp.concatenate([t(lower[1:]), zero]),
    )


def _scale(w: Array, sys: _System) -> Array:
    """Per-key velocity scale of the stopping test: ‖ω_k‖∞ plus the secant speeds, at
    least the dtype's epsilon times the largest key's (and the smallest normal number): a
    key at rest between two repeated rotations, or a sequence of equal keys, has scale 0."""
    speed = jnp.max(jnp.abs(sys.r), axis=-1) / sys.h
    near = jnp.maximum(jnp.pad(speed, (0, 1)), jnp.pad(speed, (1, 0)))
    scale = jnp.max(jnp.abs(w), axis=-1) + near
    info = jnp.finfo(scale.dtype)
    return jnp.maximum(scale, info.eps * jnp.max(scale) + info.tiny)


def _stored(*xs: Array) -> tuple[Array, ...]:
    """Each x divided by a one that XLA cannot fold (bit for bit x; NaN stays NaN).

    XLA's CPU fusion copies chains of cheap elementwise operations into every consumer, so
    a value used by several later steps of a long scalar computation (the local solve's
    cubic) is recomputed in each, and the program grows with every use; a division is
    never copied, so the value is computed and stored once (a smaller program, faster to
    compile; elsewhere one division more)."""
    return tuple(x / jnp.where(x != x, 2.0, 1.0).astype(x.dtype) for x in xs)


def _local_constants(r: Array, coef: Array, m: Array) -> tuple[Array, tuple[Array, ...]]:
    """The split of row k ≥ 1 used by `_local_solve`, for r = r_{k−1} (S, 3), its
    coefficients (f₁, f₂, g₁, g₂, h) (5, S) (`lie.kinematics.jacobian_coefficients`) and
    the row's weight of C, m (S,) (its segment weight times h_{k−1}).

    Returns the unit axis r̂ (S, 3; e_x where r = 0) and five (S,) vectors: J_r(r) on the
    plane ⊥ r̂ as the complex number j = j_re + i j_im (i = r̂×), and the row's quadratic
    term m C(r, u r̂ + v) = u γ v + μ|v|² r̂ as γ = γ_re + i γ_im and μ. From
    J_r = I − f₁[r]× + f₂[r]×² and C(r, x) = (rᵀx)(−f₂I − g₁[r]× + g₂[r]×²)x + f₂|x|² r:
    j = 1 − θ²f₂ − iθf₁ (sin θ/θ − i(1 − cos θ)/θ), γ/m = θ(2f₂ − f₁) − iθ²g₁ and
    μ/m = θf₂, all without cancellation (the coefficients are series near θ = 0).
    """
    dtype = r.dtype
    t2 = _dot(r, r)
    moving = t2 > 0.0
    t = jnp.sqrt(jnp.where(moving, t2, 1.0))
    axis = jnp.where(moving[:, None], r / t[:, None], jnp.asarray([1.0, 0.0, 0.0], dtype))
    t = jnp.where(moving, t, 0.0)
    f1, f2, g1 = coef[0], coef[1], coef[2]
    plane = (1.0 - t2 * f2, -t * f1, m * t * (2.0 * f2 - f1), -m * t2 * g1, m * t * f2)
    return axis, plane


def _local_solve(w: Array, sys: _System) -> Array:
    """Knot velocities with every row of F solved for its own key, the neighbours held.

    Row k ≥ 1 reads 4ω_k + Q_k(ω_k) = b_k, with b_k the neighbours' part and the row's
    quadratic term Q_k(ω) = m C(r, J⁻¹ω) (r = r_{k−1}, m its weight times h_{k−1}). In
    x = J⁻¹ω = u r̂ + v (v ⊥ r̂), J and C respect the split: J r̂ = r̂ and J acts on the plane
    as a complex number j (i = r̂×), and m C(r, x) = u γ v + μ |v|² r̂ (γ complex, μ real;
    `_local_constants`). The row is then 4u + μ|v|² = b_∥ and (4j + γu) v = b_⊥: v follows
    from u, and with s = b_∥/4 − u, z₁ = 4j + γ b_∥/4 and σ = |γ| s/|z₁| the axial equation
    becomes the cubic σ³ − 2σ² cos φ + σ = κ (φ = arg γ/z₁, κ = μ|b_⊥|²|γ|/(4|z₁|³) ≥ 0).
    Its largest real root (the smallest u) is taken: where a row has three, that is the
    one the spline continued from the small-rotation limit takes, on every sequence
    tried (docs/design.md §4.4). Then ω = u r̂ + j v. Rows without a quadratic term (the
    first, clamped ends) are linear with diagonal 4I: the same formulas with j = 1,
    γ = μ = 0 give ω = b/4. A component that is not finite keeps its value in w.
    w (S + 1, 3); returns (S + 1, 3).
    """
    dtype = w.dtype
    (b,) = _stored(_neighbours(w, sys)[0])
    axis = sys.axis
    j_re, j_im, g_re, g_im, mu = sys.plane
    # Per component on (S,) vectors: stacking components along a last axis of length 3
    # makes a larger program.
    b_par = _dot(axis, b)
    (perp,) = _stored(b - b_par[:, None] * axis)
    axis2, b2 = jnp.concatenate([axis, axis], -1), jnp.concatenate([b, b], -1)
    turned = axis2[:, 1:4] * b2[:, 2:5] - axis2[:, 2:5] * b2[:, 1:4]  # r̂ × b = r̂ × b_⊥
    u1 = 0.25 * b_par
    z_re, z_im = 4.0 * j_re + g_re * u1, 4.0 * j_im + g_im * u1
    z2 = z_re * z_re + z_im * z_im
    z_abs, g_abs = jnp.sqrt(z2), jnp.sqrt(g_re * g_re + g_im * g_im)
    cos_phi = (g_re * z_re + g_im * z_im) / jnp.maximum(g_abs * z_abs, jnp.finfo(dtype).tiny)
    k = mu * _dot(perp, perp)
    cos_phi, kappa = _stored(cos_phi, k * g_abs / (4.0 * z2 * z_abs))
    (sigma,) = _stored(_largest_root(cos_phi, kappa))
    # s from σ, or (σ < 1/2, where 1 − 2σ cos φ + σ² ≥ 1/4) from 4 s |z(u)|² = κ's numerator.
    (s,) = _stored(
        jnp.where(
            sigma >= 0.5,
            sigma * z_abs / jnp.where(sigma >= 0.5, g_abs, 1.0),
            k / (4.0 * z2 * (1.0 - 2.0 * cos_phi * sigma + sigma * sigma)),
        )
    )
    # v = b_⊥ / z(u), z(u) = z₁ − γ s; ω_⊥ = j v = (re + i·im) b_⊥.
    zr, zi = z_re - g_re * s, z_im - g_im * s
    inv = 1.0 / (zr * zr + zi * zi)
    re, im = (j_re * zr + j_im * zi) * inv, (j_im * zr - j_re * zi) * inv
    out = (u1 - s)[:, None] * axis + re[:, None] * perp + im[:, None] * turned
    return jnp.where(jnp.isfinite(out), out, w)


def _largest_root(c: Array, kappa: Array) -> Array:
    """The largest real root σ ≥ 0 of σ³ − 2cσ² + σ = κ (|c| ≤ 1, κ ≥ 0), elementwise:
    Cardano's formula with one real root, the trigonometric one with three, then one
    Newton step where it reduces the residual (it repairs most of the cancellation in a
    small root; `_local_solve` uses a root below 1/2 only through 1 − 2cσ + σ²)."""
    shift = 2.0 * c / 3.0
    p = 1.0 - 4.0 * c * c / 3.0
    q = shift * (1.0 - shift * shift * 2.0) - kappa  # 2c/3 − 16c³/27 − κ
    disc = 0.25 * q * q + p * p * p / 27.0
    one = disc >= 0.0
    big = jnp.cbrt(-0.5 * q - jnp.where(q >= 0.0, 1.0, -1.0) * jnp.sqrt(jnp.where(one, disc, 0.0)))
    y_one = jnp.where(big != 0.0, big - p / (3.0 * jnp.where(big != 0.0, big, 1.0)), 0.0)
    rt = jnp.sqrt(jnp.where(one, 1.0, -p / 3.0))
    arg = jnp.clip(-0.5 * q / (rt * rt * rt), -1.0, 1.0)
    y_three = 2.0 * rt * jnp.cos(jnp.arccos(arg) / 3.0)
    sigma = jnp.where(one, y_one, y_three) + shift

    def residual(x):
        return x * (x * (x - 2.0 * c) + 1.0) - kappa

    f0 = residual(sigma)
    slope = sigma * (3.0 * sigma - 4.0 * c) + 1.0
    better = sigma - f0 / jnp.where(slope != 0.0, slope, 1.0)
    return jnp.where(jnp.abs(residual(better)) < jnp.abs(f0), better, sigma)


# Line-search weights α ∈ [1e-6, 1] (geometric): F is quadratic, so along the Newton step Δ
# (F + JΔ = 0) F(ω + αΔ) = (1 − α)F(ω) + α²F(ω + Δ), and the merit ½‖F(ω + αΔ)/ν‖² is a
# quartic in α, minimised over the grid. Row k is divided by ν_k = the key's velocity scale
# (`_scale`) plus half the size of its quadratic term at ω: rows where the quadratic term
# dominates (next to much shorter segments) then weigh by their relative residual and no
# longer force tiny steps on the whole sequence.
_ALPHAS = tuple(float(x) for x in np.geomspace(1e-6, 1.0, 64))
_QUADRATIC_WEIGHT = 0.5

#: Before a Newton step every row is solved for its own key (`_local_solve`) while the
#: previous step's largest relative update is above this (and before the first step).
_LOCAL_ABOVE = 1e-2
#: ... unless this many steps in a row after a sweep did not halve the largest update.
_SLOW_LOCAL = 2


def _newton(sys: _System, tol: float, max_steps: int):
    """Damped Newton iteration from ω = 0, each step preceded by local row solves while far
    from the root.

    Before a step whose predecessor moved some key by more than `_LOCAL_ABOVE` of its
    velocity scale (and before the first), every row of F is solved for its own key with
    the neighbours held (`_local_solve`: the quadratic term of a row next to a much shorter
    segment makes the linearised step overshoot by orders of magnitude, and damped steps
    alone then shrink it by about half per step), unless `_SLOW_LOCAL` steps in a row after
    such a sweep did not halve the largest update (then never again). Then the Newton step
    with the line search on the row-weighted merit. Stops when every key's update is within
    ``tol`` of its scale, on a non-finite step, or after ``max_steps`` steps.

    Returns:
        (ω, steps, converged, worst key (−1 when converged)).
    """
    n = sys.r.shape[0] + 1
    dtype = sys.r.dtype
    alphas = jnp.asarray(_ALPHAS, dtype)

    def cond(state):
        k, done = state[0], state[3]
        return (k < max_steps) & ~done

    def body(state):
        k, w, last, _, _, _, slow = state
        local = (last > _LOCAL_ABOVE) & (slow < _SLOW_LOCAL)
        if n <= _FEW:  # a select: the smaller program
            w = jnp.where(local, _local_solve(w, sys), w)
        else:  # long sequences: no sweep's work once it is off (2–3 % of a 10⁵-key build)
            w = jax.lax.cond(local, _local_solve, lambda w, sys: w, w, sys)
        f, quad = _residual_terms(w, sys)
        step = _block_solve(*_jacobian(w, sys), -f)
        # F is quadratic: F(ω + Δ) = F + JΔ + Q(Δ) = Q(Δ), the quadratic terms of the step.
        f_full = _quadratic_rows(_mv(sys.jr_inv, step[1:]), sys)
        scale = _scale(w, sys)
        nu = (scale + _QUADRATIC_WEIGHT * quad)[:, None]
        fs, gs = f / nu, f_full / nu
        # Short sequences: one reduction for the three sums and one for the finiteness
        # checks (every reduction is a kernel of its own); long ones: separate reductions
        # (a stacked operand is stored).
        few = n <= _FEW
        if few:
            a, b, c = jnp.sum(jnp.stack([fs * fs, fs * gs, gs * gs]), axis=(1, 2))
        else:
            a, b, c = jnp.sum(fs * fs), jnp.sum(fs * gs), jnp.sum(gs * gs)
        t = 1.0 - alphas
        alpha = alphas[jnp.argmin(t * t * a + 2.0 * t * alphas**2 * b + alphas**4 * c)]
        ratio = jnp.max(jnp.abs(step), axis=-1) / scale
        ratio = jnp.where(jnp.isfinite(ratio), ratio, jnp.inf)
        # Whether the step and the trial residual are finite, and whether the full step
        # is (the result when this step converges).
        checks = (jnp.isfinite(step) & jnp.isfinite(f_full), jnp.isfinite(w + step))
        if few:
            finite, full_finite = jnp.all(jnp.stack(checks), axis=(1, 2))
        else:
            finite, full_finite = jnp.all(checks[0]), jnp.all(checks[1])
        largest = jnp.max(ratio)
        small = (largest <= tol) & finite
        converged = small & full_finite
        w_next = w + jnp.where(small, 1.0, alpha) * step
        worst = jnp.where(converged, -1, jnp.argmax(ratio).astype(jnp.int32))
        # Local steps that do not halve the update in a row (a row whose root on this
        # spline is not its cubic's largest: the sweep would move it away every time)
        # turn the sweeps off for good.
        slow = jnp.where(local, jnp.where(largest > 0.5 * last, slow + 1, 0), slow)
        return k + 1, w_next, largest, small | ~finite, converged, worst, slow

    # The counters are int32 (the returned dtype): no conversions after the loop.
    state = (
        jnp.asarray(0, jnp.int32),
        jnp.zeros((n, 3), dtype),
        jnp.asarray(np.inf, dtype),
        jnp.asarray(False),
        jnp.asarray(False),
        jnp.asarray(0, jnp.int32),
        jnp.asarray(0, jnp.int32),
    )
    k, w, _, _, ok, worst, _ = jax.lax.while_loop(cond, body, state)
    return w, k, ok, worst


def _optimistix(sys: _System, tol: float, max_steps: int, solver):
    """An optimistix root finder applied to F: (ω, steps, converged, worst key)."""
    import optimistix as optx

    n = sys.r.shape[0] + 1
    w0 = jnp.zeros((n, 3), sys.r.dtype)
    sol: Any = optx.root_find(
        _residual,
        solver,
        w0,
        sys,
        max_steps=max_steps,
        adjoint=optx.RecursiveCheckpointAdjoint(),
        throw=False,
    )
    w = sol.value
    ok = (sol.result == optx.RESULTS.successful) & jnp.all(jnp.isfinite(w))
    bad = jnp.max(jnp.abs(_residual(w, sys)), axis=-1)
    worst = jnp.where(ok, -1, jnp.argmax(jnp.where(jnp.isfinite(bad), bad, jnp.inf)))
    return w, sol.stats["num_steps"], ok, worst


@functools.partial(jax.custom_vjp, nondiff_argnums=(3, 4, 5))
def _knot_velocities(r: Array, h: Array, ends: Array | None, tol: float, max_steps: int, solver):
    """Knot velocities ω solving F(ω) = 0, x = J_r(r)⁻¹ ω[1:] (for the Hermite coefficients,
    from the solve's J_r⁻¹) and (steps, converged, worst key)."""
    sys = _system(r, h, ends)
    if solver is None:
        w, k, ok, worst = _newton(sys, tol, max_steps)
    else:
        w, k, ok, worst = _optimistix(sys, tol, max_steps, solver)
    w = jnp.where(ok, w, jnp.nan)
    return w, _mv(sys.jr_inv, w[1:]), (k.astype(jnp.int32), ok, worst.astype(jnp.int32))


def _knot_velocities_fwd(r, h, ends, tol, max_steps, solver):
    out = _knot_velocities(r, h, ends, tol, max_steps, solver)
    return out, (r, h, ends, out[0])


def _knot_velocities_bwd(tol, max_steps, solver, res, cotangents):
    # Implicit function theorem at F(ω*, θ) = 0: solve (∂F/∂ω)ᵀ λ = ω̄, then
    # θ̄ = −(∂F/∂θ)ᵀ λ (docs/design.md §4.4): one more block-tridiagonal solve.
    r, h, ends, w = res
    # x = J_r(r)⁻¹ ω[1:] contributes to ω̄ and r̄ directly.
    _, vjp_x = jax.vjp(lambda r_, w_: kin.jr_inv_apply(r_, w_[1:]), r, w)
    r_bar_x, w_bar_x = vjp_x(cotangents[1])
    w_bar = cotangents[0] + w_bar_x
    lam = _block_solve(*_transpose(*_jacobian(w, _system(r, h, ends))), w_bar)
    _, vjp = jax.vjp(lambda r_, h_, e_: _residual(w, _system(r_, h_, e_)), r, h, ends)
    r_bar, h_bar, e_bar = vjp(lam)
    return r_bar_x - r_bar, -h_bar, None if e_bar is None else -e_bar


_knot_velocities.defvjp(_knot_velocities_fwd, _knot_velocities_bwd)


def _one_sequence(knots, q, ends, method: str, tol: float, max_steps: int, solver):
    """a, b, c (S, 3), the knot velocities (S + 1, 3) and (steps, converged, worst key)."""
    r = quat.log_relative(q[:-1], q[1:])
    h = jnp.diff(knots)
    if method == "recursive":
        a, b, c, w = _recursive(r, h, ends[0], ends[1])
        return (
            a,
            b,
            c,
            w,
            (jnp.asarray(0, jnp.int32), jnp.asarray(True), jnp.asarray(-1, jnp.int32)),
        )
    # optimistix keeps its error estimate in the default float dtype: with x64 on and
    # float32 keys its loop state would change dtype, so it solves in the default float.
    work = r.dtype if solver is None else jnp.promote_types(r.dtype, jnp.result_type(float))
    e = None if ends is None else ends.astype(work)
    w, x, info = _knot_velocities(r.astype(work), h.astype(work), e, tol, max_steps, solver)
    w = w.astype(r.dtype)
    a, b, c = _hermite(r, h[:, None], w, x.astype(r.dtype))
    return a, b, c, w, info


def park_ravani_coefficients(
    knots: Array,
    q: Array,
    ends: Array | None,
    method: str = "global",
    tol: float | None = None,
    max_steps: int = 256,
    solver: Any = None,
):
    """Park–Ravani coefficients of batched key sequences.

    Arguments:
        knots: key time offsets, shape (N,) or (*batch, N).
        q: key quaternions, shape (*batch, N, 4).
        ends: "recursive": (ω₀, ω̇₀), shape (*batch, 2, 3); "global": None (natural ends)
            or the clamped end velocities, shape (*batch, 2, 3).
        method: ``"global"`` or ``"recursive"``.
        tol: global only; relative tolerance on the Newton update of the knot velocities
            (default ``lie.tolerance(dtype, "newton")``).
        max_steps: global only; the limit on Newton steps.
        solver: global only; None (damped Newton) or an optimistix root finder.

    Returns:
        (a, b, c, knot_velocities, (steps, converged, worst)): (*batch, N − 1, 3) each,
        (*batch, N, 3) (NaN where the solve did not converge), and per sequence
        (*batch,) the iterations taken (int32; 0 for "recursive"), whether the solve
        converged (bool) and the key with the largest remaining update (int32, −1 when
        converged).
    """
    batch, n = q.shape[:-2], q.shape[-2]
    tol = lie.tolerance(q.dtype, "newton") if tol is None else float(tol)
    fn = functools.partial(
        _one_sequence, method=method, tol=tol, max_steps=int(max_steps), solver=solver
    )
    if not batch:
        return fn(knots, q, ends)
    nb = q.reshape(-1, n, 4).shape[0]
    shared = knots.ndim == 1
    k = knots if shared else knots.reshape(nb, n)
    e = None if ends is None else ends.reshape(nb, 2, 3)
    out = jax.vmap(fn, in_axes=(None if shared else 0, 0, None if e is None else 0))(
        k, q.reshape(nb, n, 4), e
    )
    return jax.tree.map(lambda x: x.reshape(*batch, *x.shape[1:]), out)


@jit(solver=True)
def _park_ravani_tables(knots, q, ends, method, tol, max_steps, solver):
    """a, b, c, the knot velocities, the solve's info and the rows [t_i, 1/h_i, q_i, a, b, c]."""
    a, b, c, w, info = park_ravani_coefficients(knots, q, ends, method, tol, max_steps, solver)
    return a, b, c, w, info, segment_table(knots, q[..., :-1, :], a, b, c)


def _where(index: tuple) -> str:
    return "[" + ", ".join(str(int(i)) for i in index) + "]"


def _refuse_non_finite(q: np.ndarray, name: str = "rotations") -> None:
    """Raises naming the first key with a non-finite component (concrete keys)."""
    bad = ~np.all(np.isfinite(q), axis=-1)
    if bad.any():
        k = np.unravel_index(int(np.argmax(bad)), bad.shape)
        raise ValueError(f"`{name}{_where(k)}` is not finite: {q[k].tolist()}")


def _refuse_unconverged(
    ok: np.ndarray, worst: np.ndarray, q: Array, max_steps: int, name: str = "rotations"
) -> None:
    """Raises naming the key with the largest remaining update of a failed global solve."""
    if ok.all():
        return
    b = np.unravel_index(int(np.argmax(~ok)), ok.shape)
    k = int(worst[b])
    seq = np.asarray(q)[b]
    steps = quat.angle(quat.relative(jnp.asarray(seq[:-1]), jnp.asarray(seq[1:])))
    near = np.asarray(steps)[max(k - 1, 0) : k + 1]
    raise ValueError(
        f"ParkRavani(method='global'): the C² equations did not converge within "
        f"max_steps={max_steps} Newton steps; the largest remaining update is at key "
        f"`{name}{_where((*b, k))}` (its key steps: {np.round(near, 4).tolist()} rad). "
        "Key steps near π are ambiguous (q and −q); insert a key or increase `max_steps`."
    )


def _warn_growth(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> None:
    """The recursion's RuntimeWarning once its coefficients outgrow their bound."""
    with np.errstate(over="ignore", invalid="ignore"):
        size = np.max(np.abs(np.stack([a, b, c])), axis=(0, -2, -1))
        start = np.maximum(np.abs(b[..., 0, :]).max(-1), np.abs(c[..., 0, :]).max(-1))
        bound = _RECURSIVE_BOUND * np.maximum(np.pi, start)
        bad = ~(size <= bound)
    if np.any(bad):
        warnings.warn(
            f"ParkRavani(method='recursive'): the coefficients grew to {float(np.max(size)):.3g} "
            f"(bound {float(np.max(bound)):.3g}): the recursion amplifies errors ≈3.7× per key; "
            "use method='global'",
            RuntimeWarning,
            stacklevel=3,
        )


class ParkRavani(AbstractKnotSpline):
    """Park & Ravani (1997) cubic rotation spline through key rotations (non-uniform times).

    R(t) = R_i exp([a_i τ³ + b_i τ² + c_i τ]×) on [t_i, t_{i+1}], τ = (t − t_i)/h_i.
    See the module docstring for the two methods; in short:

    - ``"global"`` (default): C² at every interior key, natural (zero angular acceleration)
      or clamped (given angular velocities) ends; bounded on long sequences. Solved with
      a damped Newton iteration on the C² conditions (block-tridiagonal Jacobian, one
      O(N) block solve per step), each step preceded, while far from the root, by solving
      every condition for its own key's velocity: 4–8 steps for key steps of 0.3–3 rad
      with spacings that vary by up to 10⁶ (up to about 10 for steps near π). Where the
      equations have several roots (very uneven spacing) it reaches the spline continued
      from the small-rotation limit (docs/design.md §4.4).
      With ``end_velocities=(r_0/h_0, r_{N−1}/h_{N−1})`` it is the spline scipy's
      `RotationSpline` computes.
    - ``"recursive"``: the published forward recursion via `jax.lax.scan` from a given
      initial angular velocity and acceleration (default zero). Exponentially unstable
      (≈3.7× growth per key): for a handful of keys only. Built from concrete input it
      emits a `RuntimeWarning` when a coefficient component exceeds
      ``1000 · max(π, ‖b_0‖∞, ‖c_0‖∞)`` in magnitude or is not finite.

    Arguments:
        times: key times, shape (N,) or (*batch, N), strictly increasing, N ≥ 2.
        rotations: key rotations, an `SO3` of batch shape (*batch, N).
        method: ``"global"`` or ``"recursive"``.
        end_velocities: global only; None for natural ends, or a pair (ω_start, ω_end) of
            body angular velocities, each shape (3,) or (*batch, 3), for clamped ends.
        initial_velocity: recursive only; body ω at times[0], shape (3,) or (*batch, 3)
            (default 0).
        initial_acceleration: recursive only; body ω̇ at times[0], shape (3,) or
            (*batch, 3) (default 0).
        tol: global only; the solve stops when every key's Newton update is below
            ``tol · (‖ω_k‖∞ + ‖r‖∞/h of its segments)`` (default
            ``lie.tolerance(dtype, "newton")``: 1e-10 in float64, 1e-5 in float32).
        max_steps: global only; maximum Newton steps (default 256).
            A solve that does not converge raises a `ValueError` naming the key with the
            largest remaining update (concrete input); under `jit` that sequence's knot
            velocities and values are NaN and `converged` is False.
        solver: global only; None (default) for the damped Newton iteration, or any
            optimistix root finder applied to the same equations F(ω) = 0 (rows scaled
            as in docs/design.md §4.4).
        extrapolate: outside [times[0], times[-1]]: ``"nan"`` (default), ``"clamp"`` or
            ``"extrapolate"`` (the end cubic with τ < 0 or τ > 1).

    Raises:
        ValueError: for non-finite concrete keys (naming the key), or when the global
            solve does not converge (naming the key).

    Attributes:
        keys: the key rotations.
        a, b, c: cubic coefficients per segment, shape (*batch, N − 1, 3) (in units of τ).
        knot_velocities: body angular velocity at each key, shape (*batch, N, 3).
        num_steps: iterations the global solve took per sequence, int32 (*batch,) (0 for
            "recursive").
        converged: whether the global solve converged, bool (*batch,) (True for
            "recursive").
        t_ref: the reference time (a static float; see `splines.AbstractSpline`).
    """

    keys: lie.SO3
    a: Array
    b: Array
    c: Array
    knot_velocities: Array
    num_steps: Array
    converged: Array
    _knots: Array
    _table: Array
    t_ref: float = eqx.field(static=True)
    extrapolate: str = eqx.field(static=True)

    def __init__(
        self,
        times: ArrayLike,
        rotations: lie.SO3,
        *,
        method: str = "global",
        end_velocities: Any = None,
        initial_velocity: ArrayLike | None = None,
        initial_acceleration: ArrayLike | None = None,
        tol: float | None = None,
        max_steps: int = 256,
        solver: Any = None,
        extrapolate: str = "nan",
    ):
        if method not in _METHODS:
            raise ValueError(f"`method` must be one of {_METHODS}, got {method!r}")
        self.extrapolate, self.t_ref, self._knots = prepare_keys(times, rotations, extrapolate)
        batch, dtype = rotations.batch_shape[:-1], rotations.dtype
        ends = None
        if method == "recursive":
            if end_velocities is not None:
                raise ValueError("`end_velocities` is for method='global'")
            zero = jnp.zeros(3, dtype)
            w0 = zero if initial_velocity is None else initial_velocity
            dw0 = zero if initial_acceleration is None else initial_acceleration
            ends = jnp.stack(
                [
                    check_vector(w0, "initial_velocity", batch, dtype),
                    check_vector(dw0, "initial_acceleration", batch, dtype),
                ],
                axis=-2,
            )
        else:
            if initial_velocity is not None or initial_acceleration is not None:
                raise ValueError(
                    "`initial_velocity` / `initial_acceleration` are for method='recursive'"
                )
            if end_velocities is not None:
                if len(end_velocities) != 2:
                    raise ValueError("`end_velocities` must be a pair (ω_start, ω_end)")
                ends = jnp.stack(
                    [
                        check_vector(end_velocities[0], "end_velocities[0]", batch, dtype),
                        check_vector(end_velocities[1], "end_velocities[1]", batch, dtype),
                    ],
                    axis=-2,
                )
        tol = lie.tolerance(dtype, "newton") if tol is None else float(tol)
        q = rotations.wxyz
        if lie.checks.is_concrete(q):
            _refuse_non_finite(np.asarray(q))
        self.keys = rotations
        a, b, c, w, info, self._table = _park_ravani_tables(
            self._knots, q, ends, method, tol, int(max_steps), solver
        )
        self.a, self.b, self.c, self.knot_velocities = a, b, c, w
        self.num_steps, self.converged, worst = info
        if method == "recursive":
            if all(lie.checks.is_concrete(x) for x in (a, b, c)):
                _warn_growth(np.asarray(a), np.asarray(b), np.asarray(c))
        elif lie.checks.is_concrete(worst) and lie.checks.is_concrete(self.converged):
            _refuse_unconverged(np.asarray(self.converged), np.asarray(worst), q, max_steps)

    @property
    def value_type(self) -> type:
        """`lie.SO3`."""
        return lie.SO3

    def _kernel(self, row: Array, tau: Array, order: int) -> Segment:
        q, a, b, c = row[:, :4], row[:, 4:7], row[:, 7:10], row[:, 10:13]
        s = tau[:, None]
        p = ((a * s + b) * s + c) * s
        value = quat.canonical(quat.multiply(q, quat.exp(p)))
        if order == 0:
            return Segment(value, None, (), ())
        pd = (3.0 * a * s + 2.0 * b) * s + c
        if order == 1:
            return Segment(value, None, (kin.jr_apply(p, pd),), ())
        w, dw = kin.exp_rates(p, pd, 6.0 * a * s + 2.0 * b)
        return Segment(value, None, (w, dw), ())
