"""Valid finite input at extreme magnitudes (issue 24, class 3): no overflow, no NaN.

- `SO3.from_matrix(s·R, project=True)` for s from 1e-30 to 3e38 (float32) and from 1e-300
  to 1e308 (float64), on the host check and in the compiled program.
- `SE3.exp` for |ω| beyond the overflow of θ³ and θ² (float32: 1e13 … 3e38), against a
  float64 reference.
- The SO(3) and SE(3) Jacobians and their inverses up to |ω| = 1e300 (float64) and the
  largest float32: finite, and equal to the large-angle limit (J_l → n̂n̂ᵀ) or to a
  float64 reference where the dtype still resolves the angle.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import DTYPES
from scipy.spatial.transform import Rotation

import lie
from lie import SE3, SO3

with_dtypes = pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: d.__name__)

SCALES = {
    np.float32: [1e-30, 1e-13, 1e-5, 1.0, 1e13, 1e30, 3e38],
    np.float64: [1e-300, 1e-103, 1e-13, 1.0, 1e13, 1e103, 1e300, 1e308],
}
ROTVECS = np.array([[0.3, -0.5, 2.9], [0.0, 0.0, 0.0], [3.14159, 0.0, 0.0], [1.0, -2.0, 0.5]])


def _hat(n):
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    o = np.zeros_like(x)
    return np.stack([o, -z, y, z, o, -x, -y, x, o], -1).reshape(*n.shape[:-1], 3, 3)


# ---------------------------------------------------------------------------------------
# from_matrix at any scale.


@with_dtypes
def test_from_matrix_projects_scaled_rotations(dtype):
    r = Rotation.from_rotvec(ROTVECS)
    scales = np.asarray(SCALES[dtype])
    mats = (scales[:, None, None, None] * r.as_matrix()[None]).astype(dtype)
    assert np.all(np.isfinite(mats))
    ref = np.roll(r.as_quat(canonical=True), 1, axis=-1)  # wxyz, w ≥ 0
    eager = SO3.from_matrix(mats, project=True)
    traced = jax.jit(lambda m: SO3.from_matrix(m, project=True).wxyz)(mats)
    tol = 2e-6 if dtype == np.float32 else 1e-14
    for q in (np.asarray(eager.wxyz), np.asarray(traced)):
        # the rotation by π has two canonical signs of its axis: compare rotations
        d = np.abs(np.abs(np.sum(q.astype(np.float64) * ref[None], axis=-1)) - 1.0)
        assert np.max(d) < tol, (np.max(d), scales[np.argmax(d.max(-1))])


@with_dtypes
def test_from_matrix_refuses_non_rotations_at_any_scale(dtype):
    r = Rotation.from_rotvec([0.3, -0.5, 2.9]).as_matrix()
    big = 1e30 if dtype == np.float32 else 1e300
    tiny = 1e-30 if dtype == np.float32 else 1e-300
    for s in (big, tiny):
        reflection = (s * r @ np.diag([1.0, 1.0, -1.0])).astype(dtype)
        rank_one = (s * np.outer([1.0, 2.0, 3.0], [0.5, -1.0, 2.0]) / 7.0).astype(dtype)
        for m in (reflection, rank_one):
            with pytest.raises(ValueError, match="determinant"):
                SO3.from_matrix(m, project=True)
        out = jax.jit(lambda m: SO3.from_matrix(m, project=True).wxyz)(
            np.stack([reflection, rank_one, (s * r).astype(dtype)])
        )
        out = np.asarray(out)
        assert np.all(np.isnan(out[:2])) and np.all(np.isfinite(out[2]))
    # without `project` a scaled rotation is refused as not orthonormal (not as non-finite)
    with pytest.raises(ValueError, match="not orthonormal"):
        SO3.from_matrix((big * r).astype(dtype))


def test_from_matrix_float64_subnormal_entries_on_the_host():
    r = Rotation.from_rotvec([0.3, -0.5, 2.9])
    q = SO3.from_matrix(1e-307 * r.as_matrix(), project=True)
    ref = np.roll(r.as_quat(canonical=True), 1)
    np.testing.assert_allclose(np.asarray(q.wxyz), ref, atol=1e-15)


# ---------------------------------------------------------------------------------------
# SE3.exp at large angles.


def _unit(w):
    """ω/|ω| in float64 without forming |ω|² (which overflows for |ω| ≥ 1e154)."""
    w = np.asarray(w, np.float64)
    u = w / np.max(np.abs(w), axis=-1, keepdims=True)
    return u / np.linalg.norm(u, axis=-1, keepdims=True)


def _jl_apply_reference(omega, v):
    """J_l(ω) v in float64 numpy, in the unit-axis form (θ ≤ ~1e300; sin/cos by numpy)."""
    omega = np.asarray(omega, np.float64)
    big = np.max(np.abs(omega), axis=-1, keepdims=True)
    u = omega / big
    theta = big[..., 0] * np.linalg.norm(u, axis=-1)
    n = u / np.linalg.norm(u, axis=-1, keepdims=True)
    a1 = (1.0 - np.cos(theta)) / theta
    a2 = 1.0 - np.sin(theta) / theta
    nxv = np.cross(n, v)
    return v + a1[..., None] * nxv + a2[..., None] * np.cross(n, nxv)


LARGE = {
    # float32: where sin/cos are still exact (≤ 2¹³), and beyond θ³, θ² and near the max
    np.float32: [2000.0, 5000.0, 1e7, 1e13, 1e16, 1e19, 1e25, 1e30, 3.0e38],
    np.float64: [3e6, 1e7, 1e20, 1e103, 1e155, 1e200, 1e300],
}
AXES = np.array([[0.6, 0.8, 0.0], [-0.48, 0.6, 0.64], [0.0, 0.0, -1.0]])


def _large_omegas(dtype):
    scales = np.asarray(LARGE[dtype])
    axes = AXES / np.linalg.norm(AXES, axis=-1, keepdims=True)
    omega = (scales[:, None, None] * axes[None] / 1.75).astype(dtype)  # |ω| ≤ max
    return scales, omega


@with_dtypes
def test_se3_exp_large_angles(dtype):
    _, omega = _large_omegas(dtype)
    v = np.broadcast_to(np.array([1.0, 2.0, 3.0], dtype), omega.shape)
    t = SE3.exp(np.concatenate([v, omega], axis=-1))
    got = np.asarray(t.translation, np.float64)
    ref = _jl_apply_reference(omega, v.astype(np.float64))
    assert np.all(np.isfinite(got))
    # where the dtype resolves the angle the sin/cos terms count; beyond, they are O(1/θ)
    tol = 2e-5 if dtype == np.float32 else 1e-12
    np.testing.assert_allclose(got, ref, atol=tol * np.linalg.norm(v[0]))
    norms = np.linalg.norm(np.asarray(t.rotation.wxyz, np.float64), axis=-1)
    np.testing.assert_allclose(norms, 1.0, atol=4 * np.finfo(dtype).eps)
    # the vector part of the rotation lies along ω
    vec = np.asarray(t.rotation.wxyz, np.float64)[..., 1:]
    cross = np.cross(vec, _unit(omega))
    assert np.max(np.abs(cross)) < 1e-5
    # the same J_l(ω) v from the matrix kernel
    jl = np.asarray(lie.so3_left_jacobian(omega), np.float64)
    np.testing.assert_allclose(
        np.einsum("...ij,...j->...i", jl, v), got, atol=tol * np.linalg.norm(v[0])
    )


def test_so3_exp_near_the_largest_float32_is_unit():
    omega = np.array([[-1.8e38, -2.4e38, 0.0], [3.0e38, 3.0e38, 3.0e38]], np.float32)
    q = np.asarray(SO3.exp(omega).wxyz, np.float64)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-6)
    n = _unit(omega)
    assert np.max(np.abs(np.cross(q[:, 1:], n))) < 1e-6


# ---------------------------------------------------------------------------------------
# SO(3) Jacobians at large angles.


@with_dtypes
def test_so3_jacobians_large_angles(dtype):
    scales, omega = _large_omegas(dtype)
    w64 = omega.astype(np.float64)
    big = np.max(np.abs(w64), axis=-1, keepdims=True)
    theta = big[..., 0] * np.linalg.norm(w64 / big, axis=-1)
    n = (w64 / big) / np.linalg.norm(w64 / big, axis=-1, keepdims=True)
    k, eye = _hat(n), np.eye(3)
    jl = np.asarray(lie.so3_left_jacobian(omega), np.float64)
    jr = np.asarray(lie.so3_right_jacobian(omega), np.float64)
    jli = np.asarray(lie.so3_left_jacobian_inverse(omega), np.float64)
    jri = np.asarray(lie.so3_right_jacobian_inverse(omega), np.float64)
    for m in (jl, jr, jli, jri):
        assert np.all(np.isfinite(m))
    # J_l against the unit-axis form (numpy's sin/cos: exact to O(1/θ) where the dtype
    # no longer resolves the angle), J_r = J_l(−ω) = J_lᵀ
    a1 = ((1.0 - np.cos(theta)) / theta)[..., None, None]
    a2 = (1.0 - np.sin(theta) / theta)[..., None, None]
    ref = eye + a1 * k + a2 * (k @ k)
    tol = 2e-5 if dtype == np.float32 else 1e-12
    np.testing.assert_allclose(jl, ref, atol=tol)
    np.testing.assert_allclose(jr, np.swapaxes(ref, -1, -2), atol=tol)
    # beyond 1e7 the limit: the projection on the axis
    far = scales >= 1e13
    np.testing.assert_allclose(jl[far], (n[..., :, None] * n[..., None, :])[far], atol=tol)
    # J_l⁻¹: the axis is fixed, the antisymmetric part is −(θ/2)[n̂]× and the symmetric
    # part is n̂n̂ᵀ + κ(I − n̂n̂ᵀ) with κ = (θ/2) cot(θ/2)
    nnt = n[..., :, None] * n[..., None, :]
    rel = 1e-5 if dtype == np.float32 else 1e-12
    for inv, sign in ((jli, 1.0), (jri, -1.0)):
        # (J⁻¹ has entries of size θ: its rounding is relative to θ)
        fixed = np.einsum("...ij,...j->...i", inv, n) - n
        np.testing.assert_allclose(fixed / theta[..., None], 0.0, atol=rel)
        anti = 0.5 * (inv - np.swapaxes(inv, -1, -2))
        np.testing.assert_allclose(anti / theta[..., None, None], -0.5 * sign * k, atol=rel, rtol=0)
        sym = 0.5 * (inv + np.swapaxes(inv, -1, -2)) - nnt
        kappa = np.trace(sym, axis1=-2, axis2=-1) / 2.0
        scale = np.maximum(1.0, np.abs(kappa))[..., None, None]
        np.testing.assert_allclose(
            sym / scale, (kappa[..., None, None] * (eye - nnt)) / scale, atol=rel
        )
    # where the dtype resolves the angle: J_l⁻¹ is the inverse of J_l
    near = scales <= (5000.0 if dtype == np.float32 else 1e7)
    prod = np.einsum("...ij,...jk->...ik", jli[near], jl[near])
    atol = 100 * np.finfo(dtype).eps * np.max(theta[near])
    np.testing.assert_allclose(prod, np.broadcast_to(eye, prod.shape), atol=atol)


def _barfoot_q(v, omega):
    """Barfoot's Q(v, ω) in float64 numpy (the textbook form, for θ ≤ ~1e7)."""
    theta = np.linalg.norm(omega)
    vx, wx = _hat(v), _hat(omega)
    c1 = (theta - np.sin(theta)) / theta**3
    c2 = (theta**2 + 2.0 * np.cos(theta) - 2.0) / (2.0 * theta**4)
    c3 = (2.0 * theta - 3.0 * np.sin(theta) + theta * np.cos(theta)) / (2.0 * theta**5)
    return (
        0.5 * vx
        + c1 * (wx @ vx + vx @ wx + wx @ vx @ wx)
        + c2 * (wx @ wx @ vx + vx @ wx @ wx - 3.0 * wx @ vx @ wx)
        + c3 * (wx @ vx @ wx @ wx + wx @ wx @ vx @ wx)
    )


@with_dtypes
def test_se3_jacobians_large_angles(dtype):
    scales, omega = _large_omegas(dtype)
    v = np.broadcast_to(np.array([1.0, -2.0, 0.5], dtype), omega.shape)
    xi = np.concatenate([v, omega], axis=-1)
    jl = np.asarray(lie.se3_left_jacobian(xi), np.float64)
    jli = np.asarray(lie.se3_left_jacobian_inverse(xi), np.float64)
    assert np.all(np.isfinite(jl)) and np.all(np.isfinite(jli))
    so3 = np.asarray(lie.so3_left_jacobian(omega), np.float64)
    np.testing.assert_allclose(jl[..., :3, :3], so3, atol=1e-6 if dtype == np.float32 else 1e-14)
    q = jl[..., :3, 3:]
    # Q(v, ω) → 0 like 1/θ
    theta = np.asarray(scales, np.float64) / 1.75
    assert np.all(np.abs(q) <= 10.0 * np.linalg.norm(v[0, 0]) / theta[:, None, None, None])
    if dtype == np.float64:
        for i in np.flatnonzero(scales <= 1e7):
            for j in range(omega.shape[1]):
                ref = _barfoot_q(v[i, j].astype(np.float64), omega[i, j].astype(np.float64))
                np.testing.assert_allclose(q[i, j], ref, atol=1e-12)
        # J⁻¹ J = I where the angle is resolved
        near = scales <= 1e7
        prod = np.einsum("...ij,...jk->...ik", jli[near], jl[near])
        np.testing.assert_allclose(prod, np.broadcast_to(np.eye(6), prod.shape), atol=1e-6)


@with_dtypes
def test_large_angle_gradients_are_finite_and_continuous(dtype):
    threshold = 1024.0 if dtype == np.float32 else 2.0**20
    n = np.array([0.6, 0.8, 0.0])
    huge = 1e30 if dtype == np.float32 else 1e300
    step = 1e-6 if dtype == np.float32 else 1e-12  # a few ulp of θ either side
    thetas = np.array([threshold * (1 - step), threshold * (1 + step), huge])
    omega = jnp.asarray((thetas[:, None] * n).astype(dtype))
    xi = jnp.concatenate([jnp.ones_like(omega), omega], axis=-1)

    def f(x):
        return jnp.sum(SE3.exp(x).translation) + jnp.sum(lie.so3_left_jacobian(x[..., 3:]))

    g = np.asarray(jax.jit(jax.grad(f))(xi))  # one program (eager grad compiles many)
    assert np.all(np.isfinite(g))
    # continuity across the switch to the scaled forms
    jl = np.asarray(lie.so3_left_jacobian(omega), np.float64)
    jli = np.asarray(lie.so3_left_jacobian_inverse(omega), np.float64)
    tol = 1e-3 if dtype == np.float32 else 1e-9
    np.testing.assert_allclose(jl[0], jl[1], atol=tol)
    # J_l⁻¹ varies fast there ((θ/2) cot(θ/2)): compare each side with J_l instead
    prod = np.einsum("...ij,...jk->...ik", jli[:2], jl[:2])
    np.testing.assert_allclose(prod, np.broadcast_to(np.eye(3), prod.shape), atol=tol)
