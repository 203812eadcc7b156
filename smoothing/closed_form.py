"""Closed-form rotation averages: the quaternion (sign-aligned barycentre) and chordal means.

Conventions: Hamilton quaternions, scalar first (``wxyz``), w ≥ 0 on output. Every
average reduces over the **last batch axis**: an `SO3` of batch shape (*b, N) gives an
`SO3` of batch shape (*b,). An `SE3` input is averaged by averaging its rotations and its
translations by the weighted arithmetic mean Σ w_k t_k / Σ w_k.

Both means are second-order approximations of the geodesic mean (Gramkow 2001; see
docs/design.md §5): the chordal mean minimises Σ w_k ‖R − R_k‖²_F (chordal distance
2√2 sin(θ/2)), the quaternion mean Σ w_k min‖q ∓ q_k‖² (quaternion distance 2 sin(θ/4)).

The array kernels (``*_wxyz``) work on raw arrays, q (*b, N, 4) quaternions (normalised
on the fly) and w (*b, N) valid weights; `smoothing.smooth` shares their parts, feeding
them the weighted second moments of its windows. Each mean is one pass over the data.

Bad input: see docs/smoothing.md ("bad input → what you get").
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

import lie
from lie import quaternion as quat
from lie.compilation import jit

from ._input import build_group, mask_bad_weights, nan_where, prepare, translation_mean
from ._reduce import fused_sums

__all__ = ["chordal_mean", "quaternion_mean"]

# 2⁴ = 16 power steps on a set's Markley matrix, by repeated squaring.
QUATERNION_SQUARINGS = 4

# The 10 distinct entries (i ≤ j) of the symmetric 4×4 matrix q qᵀ, in this order.
PAIRS = tuple((i, j) for i in range(4) for j in range(i, 4))
_INDEX = {p: n for n, p in enumerate(PAIRS)}


def second_moments(q: Array, w: Array, unit_tol: float | None = None) -> Any:
    """The 10 distinct entries of S = Σ_k w_k q̂_k q̂_kᵀ (*b, 10), q̂_k = q_k/‖q_k‖, of
    quaternions q (*b, N, 4) of any non-zero norm and weights w (*b, N).

    One pass over the data (`fused_sums`), with the normalisation folded into the
    weights (w_k/‖q_k‖²), so no normalised copy of q is made. ‖q_k‖² must not overflow: the
    rotations of an `SO3` are unit quaternions (validation checks this).

    With `unit_tol`, also counts (in the same pass) the quaternions with
    |‖q_k‖² − 1| > unit_tol, whatever their weight, and returns (S entries, counts (*b,)).
    """
    c = [q[..., i] for i in range(4)]
    m2 = c[0] * c[0] + c[1] * c[1] + c[2] * c[2] + c[3] * c[3]
    terms = [w / m2 * c[i] * c[j] for i, j in PAIRS]
    if unit_tol is None:
        return jnp.stack(fused_sums(*terms), axis=-1)
    far = jnp.where(jnp.abs(m2 - 1.0) > unit_tol, jnp.ones_like(m2), jnp.zeros_like(m2))
    *sums, count = fused_sums(*terms, far)
    return jnp.stack(sums, axis=-1), count


def _entry(m: list[Array], i: int, j: int) -> Array:
    """S_ij of the symmetric 4×4 matrix with the distinct entries m (10 arrays)."""
    return m[_INDEX[(min(i, j), max(i, j))]]


def dominant_quaternion(m: Array, steps: int, squarings: int = 0) -> Array:
    """A vector (*, 4) along the top eigenvector of Markley's matrix S, given by its
    distinct entries m (*, 10) (`second_moments` order); not normalised.

    Power iteration on P = S/tr(S): P is first squared `squarings` times by 4×4 matrix
    products (each square divided by its trace: 2^squarings power steps, for a few sets,
    where a loop costs more than its arithmetic), then the column of P with the largest
    diagonal entry (sign invariant, so q and −q give the same answer) is multiplied by P
    `steps` times in a ``lax.fori_loop`` (for many windows: a body compiled once, where
    unrolled elementwise products are recomputed by XLA's fusion in every consumer). P's
    eigenvalues lie in [0, 1] and its largest is ≥ ¼, so `steps` unnormalised products
    neither overflow nor underflow for the step counts used here. The result only decides
    the signs of an aligned sum, so a few steps suffice (the eigen-gap of a set of nearby
    rotations is large), and it is not differentiated (the signs are piecewise constant).
    """
    e = [m[..., n] for n in range(10)]
    e = [jax.lax.stop_gradient(x) for x in e]
    trace = e[0] + e[4] + e[7] + e[9]
    # Double where: an all-zero S (no data) gives zeros, not NaN.
    trace = jnp.where(trace > 0, trace, jnp.ones_like(trace))
    e = [x / trace for x in e]

    if squarings:  # products of 4×4 matrices: materialised, so unrolled is fine
        mat = jnp.stack([jnp.stack([_entry(e, i, j) for j in range(4)], -1) for i in range(4)], -2)
        for _ in range(squarings):
            mat = jnp.matmul(mat, mat)
            tr = jnp.trace(mat, axis1=-2, axis2=-1)[..., None, None]
            mat = mat / jnp.where(tr > 0, tr, jnp.ones_like(tr))
        e = [mat[..., i, j] for i, j in PAIRS]
    best = jnp.argmax(jnp.stack([_entry(e, i, i) for i in range(4)], axis=-1), axis=-1)
    zero = jnp.zeros_like(trace)
    v0 = [sum(jnp.where(best == j, _entry(e, i, j), zero) for j in range(4)) for i in range(4)]

    def step(_, v):
        return [sum(_entry(e, i, j) * v[j] for j in range(4)) for i in range(4)]

    if steps:
        v0 = jax.lax.fori_loop(0, steps, step, v0)
    return jnp.stack(v0, axis=-1)


def quaternion_mean_wxyz(q: Array, w: Array) -> Array:
    """Sign-aligned weighted sum of the normalised quaternions, normalised;
    (*b, N, 4), (*b, N) -> (*b, 4).

    The reference hemisphere is the dominant eigenvector of Markley's matrix (see
    `dominant_quaternion`); aligning to one sample instead fails at large spread.
    """
    ref = dominant_quaternion(second_moments(q, w), 0, QUATERNION_SQUARINGS)
    return quat.normalize(aligned_sum(q, w, ref))


def aligned_sum(q: Array, w: Array, ref: Array) -> Array:
    """Σ_k w_k s_k q_k/‖q_k‖ (*b, 4), not normalised, s_k = ±1 the sign that puts q_k in
    the hemisphere of ref (*b, 4) (any scale); q (*b, N, 4), w (*b, N). One pass.

    """
    c = [q[..., i] for i in range(4)]
    r = [ref[..., None, i] for i in range(4)]
    d = c[0] * r[0] + c[1] * r[1] + c[2] * r[2] + c[3] * r[3]
    ws = jnp.where(d < 0, -w, w) * jax.lax.rsqrt(
        c[0] * c[0] + c[1] * c[1] + c[2] * c[2] + c[3] * c[3]
    )
    return jnp.stack(fused_sums(*(ws * ci for ci in c)), axis=-1)


def matrix_sum(m: Array) -> Array:
    """Σ w_k R(q_k) (*, 3, 3) from the entries m (*, 10) of S = Σ w_k q_k q_kᵀ.

    R is quadratic in q; the diagonal uses w² + x² + y² + z² = 1 per sample, so that
    e.g. Σ w_k R00 = S_ww + S_xx − S_yy − S_zz.
    """
    ww, wx, wy, wz, xx, xy, xz, yy, yz, zz = (m[..., n] for n in range(10))
    rows = [
        [ww + xx - yy - zz, 2 * (xy - wz), 2 * (xz + wy)],
        [2 * (xy + wz), ww - xx + yy - zz, 2 * (yz - wx)],
        [2 * (xz - wy), 2 * (yz + wx), ww - xx - yy + zz],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def chordal_from_moments(m: Array) -> Array:
    """The chordal mean (*, 4) from the second moments m (*, 10): project Σ w_k R_k."""
    return quat.from_matrix(lie.nearest_rotation_matrix(matrix_sum(m)))


def chordal_mean_wxyz(q: Array, w: Array) -> Array:
    """Chordal L2 mean: Σ w_k R_k projected onto SO(3); (*b, N, 4), (*b, N) -> (*b, 4)."""
    return chordal_from_moments(second_moments(q, w))


def _closed_form(kernel):
    """The compiled (q, w, t) -> (mean wxyz, mean translation) of a closed-form mean."""

    def run(q, w, t):
        w, _, bad = mask_bad_weights(w)
        return nan_where(bad, kernel(q, w)), translation_mean(t, w, bad)

    return jit(run, solver=True)


_quaternion_kernel = _closed_form(quaternion_mean_wxyz)
_chordal_kernel = _closed_form(chordal_mean_wxyz)


def quaternion_mean(R: Any, weights: Float[ArrayLike, "*b N"] | None = None) -> Any:
    """Quaternion (sign-aligned barycentre) mean: align signs, weighted sum, normalise.

    The signs are aligned to a robust reference, the dominant eigenvector of Markley's
    matrix Σ w_k q_k q_kᵀ found by power iteration on that 4×4 matrix (sign invariant, so
    q and −q give the same answer); aligning to the first element instead gives errors of
    tens of degrees at large spread. The result minimises Σ w_k min‖q ∓ q_k‖² over unit q
    among sign choices consistent with the reference (quaternion distance 2 sin(θ/4)).

    Arguments:
        R: an `SO3` of batch shape (*b, N), or an `SE3` (translations averaged by the
            weighted mean).
        weights: non-negative weights of shape (*b, N) (or broadcastable), default uniform.
            Any positive scale works (they are rescaled by their maximum).

    Returns:
        An `SO3` (or `SE3`) of batch shape (*b,).
    """
    q, t, cls, w = prepare(R, weights)
    return build_group(cls, *_quaternion_kernel(q, w, t))


def chordal_mean(R: Any, weights: Float[ArrayLike, "*b N"] | None = None) -> Any:
    """Chordal L2 mean: the rotation nearest (Frobenius) to M = Σ w_k R_k.

    With M = UΣVᵀ, the mean is U diag(1, 1, det(UVᵀ)) Vᵀ (Hartley et al. 2013, §5.2). It
    minimises Σ w_k ‖R − R_k‖²_F and equals Markley's eigenvector method (the top
    eigenvector of Σ w_k q_k q_kᵀ, Markley et al. 2007), which is what scipy's
    ``Rotation.mean`` computes. M is formed from Σ w_k q_k q_kᵀ (R is quadratic in q), in
    one pass over the data.

    Arguments:
        R: an `SO3` of batch shape (*b, N), or an `SE3`.
        weights: non-negative weights of shape (*b, N), default uniform.

    Returns:
        An `SO3` (or `SE3`) of batch shape (*b,).
    """
    q, t, cls, w = prepare(R, weights)
    return build_group(cls, *_chordal_kernel(q, w, t))


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
