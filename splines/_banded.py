"""Banded linear algebra for the splines: small matrix products and block-tridiagonal solves.

Every spline computation that solves a (block-)tridiagonal system calls this module:

- `block_solve` / `block_solve_t`: a general block-tridiagonal system with s × s blocks
  (s = 1 or 3), by block Thomas elimination (`thomas`) — one sequential elimination up to
  `DIRECT_ROWS` rows, otherwise short chunks eliminated in parallel and the Schur
  complement on the chunk separators solved the same way (O(n) work in O(log n)
  sequential scans). Used by the Park–Ravani Newton steps and their adjoint.
- `tridiagonal`: the scalar case (s = 1) with several right-hand sides, through the same
  `thomas` elimination (the natural cubic spline of `SE3Spline`).
- `solve_block_tridiagonal`: a symmetric positive definite block-tridiagonal matrix, by
  block Cholesky (the same forward and backward sweeps, with an s × s Cholesky
  factorisation per pivot block; the Levenberg–Marquardt steps of `fit_bspline`).

The small products (`mm`, `mv`, `mtm`, `dot`; `mm_t` with the batch axes last) are written
out over the contracted axis: XLA's CPU backend turns a reduction over a tiny axis into a
slow library call, and the written-out form fuses with its neighbours. Without pivoting:
the matrices here are diagonally dominant or positive definite.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

import lie

__all__ = [
    "CHUNK",
    "DIRECT_ROWS",
    "FEW",
    "Linearisation",
    "block_solve",
    "block_solve_t",
    "dot",
    "inv_t",
    "mm",
    "mm_t",
    "mtm",
    "mv",
    "solve_block_tridiagonal",
    "thomas",
    "transpose_blocks",
    "tridiagonal",
]

#: Up to this many 3×3 matrices (`inv_t`) or keys (the Park–Ravani Newton step's
#: reductions) a computation is written as the smaller program (a short sequence's first
#: call is mostly its compilation); above it as the one that stores fewer intermediates.
FEW = 128

#: Rows per chunk of the partitioned block solve (a sequential step costs about the same
#: for one chunk or many, so chunks are short and the separator system recurses).
CHUNK = 16

#: Up to this many rows one sequential elimination is used (a smaller program that
#: compiles sooner; a sequential scan of this length is cheap).
DIRECT_ROWS = 128


# ---------------------------------------------------------------------------------------
# Small products.


#: Batched small matrix product (*, i, j) @ (*, j, k), written out over j (lie's own).
mm = lie.arrays.matmul


def mtm(a: Array, b: Array) -> Array:
    """Batched aᵀ @ b, (*, j, i) and (*, j, k) → (*, i, k), written out over j."""
    out = a[..., 0, :, None] * b[..., 0, None, :]
    for j in range(1, a.shape[-2]):
        out = out + a[..., j, :, None] * b[..., j, None, :]
    return out


def mv(a: Array, x: Array) -> Array:
    """Batched matrix-vector product (*, i, j) @ (*, j), written out over j."""
    out = a[..., :, 0] * x[..., None, 0]
    for j in range(1, a.shape[-1]):
        out = out + a[..., :, j] * x[..., None, j]
    return out


def dot(a: Array, b: Array) -> Array:
    """Dot products over the last axis, (*, n) · (*, n) → (*,), written out."""
    out = a[..., 0] * b[..., 0]
    for j in range(1, a.shape[-1]):
        out = out + a[..., j] * b[..., j]
    return out


def mm_t(a: Array, b: Array) -> Array:
    """Small matrix products with the batch axes last: (i, j, *B) @ (j, k, *B) → (i, k, *B).

    The block solves keep their blocks in this layout, so that every operation runs over
    contiguous batch vectors (with the blocks as the last axes XLA's CPU code vectorises
    over axes of length 3, which is slower)."""
    out = a[:, 0, None] * b[None, 0]
    for j in range(1, a.shape[1]):
        out = out + a[:, j, None] * b[None, j]
    return out


# ---------------------------------------------------------------------------------------
# General block-tridiagonal systems (batch axes last).


def inv_t(a: Array) -> Array:
    """Inverse of s × s matrices (s, s, *B) for s = 1 (a reciprocal) or s = 3 (`_inv3_t`)."""
    if a.shape[0] == 1:
        return 1.0 / a
    if a.shape[0] != 3:
        raise ValueError(f"blocks of size 1 or 3 only, got {a.shape[0]}")
    return _inv3_t(a)


def _inv3_t(a: Array) -> Array:
    """Inverse of 3×3 matrices (3, 3, *B) by the adjugate (the blocks are well conditioned).

    The cofactors a[i+1, j+1] a[i+2, j+2] − a[i+1, j+2] a[i+2, j+1] (indices mod 3) are
    the same products in the same order either way: for a few matrices (a short sequence's
    solve) they are products of the matrix with its rows and columns rotated, slices of the
    matrix repeated along both axes (a smaller program: compiles faster); for many, entry
    by entry, which XLA fuses without storing the rotated copies (fewer passes over memory for
    long sequences)."""
    if a.size // 9 <= FEW:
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


def thomas(lower: Array, diag: Array, upper: Array, rhs: Array, last_spike: bool = False):
    """Block Thomas elimination along axis 0, vectorised over the last axis.

    Arguments:
        lower, diag, upper: blocks (m, s, s, P) (s = 1 or 3) of P independent block-tridiagonal
            systems (lower[0] and upper[m − 1] are ignored).
        rhs: right-hand sides (m, s, k, P).
        last_spike: also solve for the right-hand side that is −upper[m − 1] in the last
            row and zero elsewhere (s columns). Its forward sweep is free: the eliminated
            last row is −x[m − 1] = −(reduced diag)⁻¹ upper[m − 1], which the sweep
            computes anyway, so only the back substitution runs for it.

    Returns:
        The solutions, shape (m, s, k, P); with `last_spike` a pair (those, the spike's
        solution (m, s, s, P)).
    """
    zero_x = jnp.zeros(diag.shape[1:], diag.dtype)
    zero_y = jnp.zeros(rhs.shape[1:], rhs.dtype)

    def forward(carry, row):
        x_prev, y_prev = carry
        low, d, up, b = row
        inv = inv_t(d - mm_t(low, x_prev))
        x, y = mm_t(inv, up), mm_t(inv, b - mm_t(low, y_prev))
        return (x, y), (x, y)

    lower = lower.at[0].set(0.0)
    _, (x, y) = jax.lax.scan(forward, (zero_x, zero_y), (lower, diag, upper, rhs))

    # Back substitution; with `last_spike` also the spike's, s[m − 1] = −x[m − 1] and
    # s[k] = −x[k] s[k + 1] (the identity carried in).
    eye = jnp.broadcast_to(jnp.eye(diag.shape[1], dtype=diag.dtype)[..., None], zero_x.shape)

    def backward(carry, row):
        nxt, nxt_s = carry
        xk, yk = row
        out = yk - mm_t(xk, nxt)
        out_s = None if nxt_s is None else -mm_t(xk, nxt_s)
        return (out, out_s), (out, out_s)

    init = (zero_y, eye if last_spike else None)
    _, (sol, spike) = jax.lax.scan(backward, init, (x, y), reverse=True)
    return (sol, spike) if last_spike else sol


def block_solve(lower: Array, diag: Array, upper: Array, rhs: Array) -> Array:
    """Solves a block-tridiagonal system with s × s blocks; O(n) work, O(log n) scans.

    Row k reads lower[k] x_{k−1} + diag[k] x_k + upper[k] x_{k+1} = rhs[k] (lower[0] and
    upper[n − 1] must be zero). See `block_solve_t`.

    Arguments:
        lower, diag, upper: (n, s, s) blocks (s = 1 or 3).
        rhs: (n, s).

    Returns:
        x, shape (n, s).
    """
    t = functools.partial(jnp.transpose, axes=(1, 2, 0))
    return block_solve_t(t(lower), t(diag), t(upper), rhs.T).T


def block_solve_t(lower: Array, diag: Array, upper: Array, rhs: Array) -> Array:
    """`block_solve` with the row axis last: blocks (s, s, n), rhs and x (s, n).

    Up to `DIRECT_ROWS` rows: one block Thomas elimination. Otherwise the rows are split
    into P chunks of m rows with one separator row after each chunk; the chunks are
    eliminated in parallel (block Thomas, `thomas`), which leaves a block-tridiagonal
    system in the separators (their Schur complement, diagonally dominant when the matrix
    is), solved the same way (recursively).
    """
    s, n = diag.shape[0], diag.shape[-1]
    dtype = diag.dtype
    if n <= DIRECT_ROWS:

        def rows_one(x):  # (..., n) -> (n, ..., 1)
            return jnp.moveaxis(x, -1, 0)[..., None]

        one = thomas(rows_one(lower), rows_one(diag), rows_one(upper), rows_one(rhs[:, None]))
        return jnp.moveaxis(one[:, :, 0, 0], 0, -1)
    m = CHUNK
    p = -(-(n + 1) // (m + 1))
    pad = p * (m + 1) - n

    def rows(x, fill):  # (..., n) -> (m + 1, ..., P): row j(m + 1) + i at [i, ..., j]
        x = jnp.concatenate([x, fill], axis=-1).reshape(*x.shape[:-1], p, m + 1)
        return jnp.moveaxis(x, -1, 0)

    zero = jnp.zeros((s, s, pad), dtype)
    eye = jnp.broadcast_to(jnp.eye(s, dtype=dtype)[..., None], (s, s, pad))
    low, d, up = rows(lower, zero), rows(diag, eye), rows(upper, zero)
    b = rows(rhs, jnp.zeros((s, pad), dtype))  # (m + 1, s, P)
    # Chunks (m, …, P): right-hand sides [b, −lower at the first row, −upper at the last].
    cl, cd, cu, cb = low[:m], d[:m], up[:m], b[:m]
    spike_l = jnp.zeros((m, s, s, p), dtype).at[0].set(-cl[0])
    local, w = thomas(cl, cd, cu, jnp.concatenate([cb[:, :, None], spike_l], axis=2), True)
    y, v = local[:, :, 0], local[:, :, 1:]  # (m, s, P), (m, s, s, P)
    # Separator j (after chunk j) couples the last row of chunk j and the first of j + 1;
    # chunk j's rows are y + v x_{s(j−1)} + w x_{s(j)}.
    sa, sd, sc, sb = low[m], d[m], up[m], b[m]

    def after(x):  # x at chunk j + 1, zero after the last
        return jnp.concatenate([x[..., 1:], jnp.zeros_like(x[..., :1])], axis=-1)

    v_next, w_next, y_next = after(v[0]), after(w[0]), after(y[0])
    r_low = mm_t(sa, v[m - 1])
    r_diag = sd + mm_t(sa, w[m - 1]) + mm_t(sc, v_next)
    r_up = mm_t(sc, w_next)
    r_rhs = sb - mm_t(sa, y[m - 1][:, None])[:, 0] - mm_t(sc, y_next[:, None])[:, 0]
    sep = block_solve_t(r_low, r_diag, r_up, r_rhs)  # (s, P)
    sep_prev = jnp.concatenate([jnp.zeros_like(sep[:, :1]), sep[:, :-1]], axis=-1)
    x = y
    for j in range(s):
        x = x + v[:, :, j] * sep_prev[None, j : j + 1] + w[:, :, j] * sep[None, j : j + 1]
    out = jnp.concatenate([x, sep[None]], axis=0)  # (m + 1, s, P)
    return jnp.moveaxis(out, 0, -1).reshape(s, -1)[:, :n]


def transpose_blocks(lower: Array, diag: Array, upper: Array) -> tuple[Array, Array, Array]:
    """The blocks (lower, diag, upper), each (n, s, s), of the transposed matrix."""
    zero = jnp.zeros_like(diag[:1])
    t = functools.partial(jnp.swapaxes, axis1=-1, axis2=-2)
    return (
        jnp.concatenate([zero, t(upper[:-1])]),
        t(diag),
        jnp.concatenate([t(lower[1:]), zero]),
    )


def tridiagonal(lower: Array, diag: Array, upper: Array, rhs: Array) -> Array:
    """Solves a scalar tridiagonal system (n,) (lower[0] = upper[n − 1] = 0) for rhs (n, k).

    Up to `DIRECT_ROWS` rows the scalar case of `thomas` (1 × 1 blocks: a small program);
    longer ones XLA's `tridiagonal_solve` (a library call, slower to lower but faster on
    long systems). Without pivoting: for diagonally dominant matrices.
    """
    if diag.shape[0] > DIRECT_ROWS:
        return jax.lax.linalg.tridiagonal_solve(lower, diag, upper, rhs)

    def blocks(x):  # (n,) -> (n, 1, 1, 1)
        return x[:, None, None, None]

    x = thomas(blocks(lower), blocks(diag), blocks(upper), rhs[:, None, :, None])
    return x[:, 0, :, 0]


# ---------------------------------------------------------------------------------------
# Symmetric positive definite block-tridiagonal systems (block axis first).


def solve_block_tridiagonal(
    diagonal: Float[Array, "nb *batch s s"],
    upper: Float[Array, "nb *batch s s"],
    rhs: Float[Array, "nb *batch s"],
) -> Float[Array, "nb *batch s"]:
    """Solves A x = rhs for symmetric positive definite block-tridiagonal matrices A.

    Block Cholesky (the block Thomas algorithm): a forward scan forms the Schur complements
    Ŝᵢ = Dᵢ − Uᵢ₋₁ᵀ Cᵢ₋₁ with Cᵢ = Ŝᵢ⁻¹ Uᵢ and yᵢ = Ŝᵢ⁻¹ (bᵢ − Uᵢ₋₁ᵀ yᵢ₋₁), a backward scan
    xᵢ = yᵢ − Cᵢ xᵢ₊₁; one S × S Cholesky factorisation per block and system. O(nb S³)
    work in two `lax.scan` loops whose bodies are compiled once. Where a Schur complement
    is not positive definite (A not SPD to working precision) the result is NaN.

    Arguments:
        diagonal: the diagonal blocks D, shape (nb, *batch, S, S): block i of each of the
            independent systems indexed by the batch axes.
        upper: U with ``U[i] = A[i, i + 1]`` (so ``A[i + 1, i] = U[i]ᵀ``), shape
            (nb, *batch, S, S); ``U[nb − 1]`` couples to nothing (it multiplies zero, so it
            must be finite; zero, typically).
        rhs: the right-hand sides b, shape (nb, *batch, S).

    Returns:
        x, shape (nb, *batch, S).
    """

    def forward(carry, blocks):
        c_prev, y_prev, u_prev = carry
        d, u, b = blocks
        chol = jnp.linalg.cholesky(d - mtm(u_prev, c_prev))
        rest = b - mtm(u_prev, y_prev[..., None])[..., 0]
        # One pair of triangular solves for Ŝ⁻¹ [U | b − Uᵀy].
        both = jax.scipy.linalg.cho_solve((chol, True), jnp.concatenate([u, rest[..., None]], -1))
        c, y = both[..., :-1], both[..., -1]
        return (c, y, u), (c, y)

    zero = jnp.zeros_like(diagonal[0])
    init = (zero, jnp.zeros_like(rhs[0]), zero)
    _, (c, y) = jax.lax.scan(forward, init, (diagonal, upper, rhs))

    def backward(x_next, blocks):
        c_i, y_i = blocks
        x = y_i - mv(c_i, x_next)
        return x, x

    _, x = jax.lax.scan(backward, jnp.zeros_like(rhs[0]), (c, y), reverse=True)
    return x


class Linearisation(NamedTuple):
    """The Gauss–Newton model of Σ r² at a point.

    Attributes:
        diagonal: the diagonal blocks of JᵀJ, shape (nb, *batch, S, S).
        upper: the blocks above the diagonal, ``upper[i] = (JᵀJ)[i, i + 1]``, shape
            (nb, *batch, S, S); the last one couples to nothing and must be finite.
        gradient: Jᵀr (half the gradient of the cost), shape (nb, *batch, S).
        cost: Σ r², a scalar.
    """

    diagonal: Float[Array, "nb *batch s s"]
    upper: Float[Array, "nb *batch s s"]
    gradient: Float[Array, "nb *batch s"]
    cost: Float[Array, ""]
