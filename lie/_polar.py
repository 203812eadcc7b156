"""The nearest rotation matrix (special orthogonal polar factor), with a stable derivative."""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jax.Array


def _svd_polar(m):
    u, s, vt = jnp.linalg.svd(m, full_matrices=False)
    d = jnp.linalg.det(u @ vt)
    fix = jnp.stack([jnp.ones_like(d), jnp.ones_like(d), d], axis=-1)  # diag(1, 1, det)
    return (u * fix[..., None, :]) @ vt, s, vt, fix


@jax.custom_jvp
def nearest_rotation_matrix(m: Array) -> Array:
    """The rotation nearest to M in the Frobenius norm: argmax_{R ∈ SO(3)} tr(RᵀM).

    R = U diag(1, 1, det(UVᵀ)) Vᵀ for M = UΣVᵀ: the sign fix goes on the smallest singular
    pair (flipping an arbitrary column of UVᵀ is a known bug). Its derivative is a custom
    JVP that only divides by σ_i + σ_j, so it stays finite where jax's SVD derivative
    (which divides by σ_i² − σ_j²) is NaN: at M = c·R, e.g. an exact rotation.

    Arguments:
        m: matrices, shape (*batch, 3, 3).

    Returns:
        Rotation matrices, shape (*batch, 3, 3).
    """
    return _svd_polar(m)[0]


@nearest_rotation_matrix.defjvp
def _nearest_rotation_matrix_jvp(primals, tangents):
    # jax's SVD derivative divides by σ_i² − σ_j², which is 0 for a set of identical
    # rotations (M = cR has three equal singular values). The projection itself only
    # depends on σ_i + σ_j: with R stationary for tr(RᵀM), RᵀM = VΛVᵀ symmetric,
    # Λ = diag(σ1, σ2, det·σ3); differentiating, dR = RΞ with Ξ skew and
    # ΞS + SΞ = A − Aᵀ (S = RᵀM, A = RᵀdM), i.e. in the V basis
    # Ξ'_ij = (A'_ij − A'_ji)/(λ_i + λ_j), A' = D Uᵀ dM V.
    (m,), (dm,) = primals, tangents
    r, s, vt, fix = _svd_polar(m)
    v = jnp.swapaxes(vt, -1, -2)
    u = r @ v * fix[..., None, :]  # U = R V D (D = D⁻¹)
    a = fix[..., :, None] * (jnp.swapaxes(u, -1, -2) @ dm @ v)
    lam = s * fix
    denom = lam[..., :, None] + lam[..., None, :]
    # Double-where: λ_i + λ_j = 0 only for a rank-deficient M (the projection is not
    # unique there); keep the derivative finite.
    ok = jnp.abs(denom) > jnp.finfo(m.dtype).tiny
    xi = (a - jnp.swapaxes(a, -1, -2)) / jnp.where(ok, denom, jnp.ones_like(denom))
    xi = jnp.where(ok, xi, jnp.zeros_like(xi))
    return r, r @ v @ xi @ vt
