"""Geodesic, Manton and robust means: convergence, optimality, solvers, gradients, outliers."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest
from scipy.spatial.transform import Rotation
from test_smoothing_means import SHAPE, angle, karcher_np, qmul_np, sample

import lie
import smoothing


def tangent_perturb(q, eps):
    """q_k ⊗ exp(ε_k) in numpy: q (..., 4), eps (..., 3)."""
    d = np.roll(Rotation.from_rotvec(eps.reshape(-1, 3)).as_quat(), 1, -1).reshape(q.shape)
    return qmul_np(q, d)


def test_gauss_newton_reaches_1e10_in_four_steps_at_0p3_rad():
    # RMS spread 0.3 rad, from the default start (the quaternion mean). With the step
    # tolerance at 1e-15 the solver cannot stop early, and max_steps=5 allows exactly four
    # Gauss-Newton updates (optimistix counts the evaluation at the start).
    r = sample(20, (3, 200), 0.3)
    q = np.asarray(r.wxyz)
    refs = [lie.SO3(jnp.asarray(karcher_np(q[i]))) for i in range(3)]
    m, info = smoothing.geodesic_mean(r, max_steps=5, rtol=1e-15, atol=1e-15, return_info=True)
    assert np.all(np.asarray(info["num_steps"]) == 5)
    start = smoothing.quaternion_mean(r)
    for i in range(3):
        assert angle(lie.SO3(m.wxyz[i]), refs[i]) < 1e-10
        assert angle(lie.SO3(start.wxyz[i]), refs[i]) > 1e-6  # it had work to do


def test_geodesic_mean_is_stationary_and_beats_the_cheap_means():
    r = sample(21, SHAPE, 0.8)
    w = np.random.default_rng(22).uniform(0.2, 1.0, SHAPE)
    m, info = smoothing.geodesic_mean(r, w, return_info=True)
    q, qm = np.asarray(r.wxyz), np.asarray(m.wxyz)
    for i in range(2):
        rel = Rotation.from_quat(np.roll(qm[i], -1)).inv() * Rotation.from_quat(
            np.roll(q[i], -1, -1)
        )
        om = rel.as_rotvec()
        assert np.linalg.norm(w[i] @ om) < 1e-9  # Σ w_k log(RᵀR_k) = 0
        np.testing.assert_allclose(float(info["cost"][i]), np.sum(w[i] * np.sum(om**2, 1)))
        ref = karcher_np(q[i], w[i])
        assert angle(lie.SO3(jnp.asarray(qm[i])), lie.SO3(jnp.asarray(ref))) < 1e-10
    for cheap in (smoothing.quaternion_mean, smoothing.chordal_mean):
        c = cheap(r, w)
        assert np.all(angle(c, m) > 1e-6)  # the cheap means differ at 0.8 rad ...
        assert np.all(angle(c, m) < 0.05)  # ... but not by much


def test_manton_and_other_solvers_agree():
    r = sample(23, SHAPE, 0.6)
    m = smoothing.geodesic_mean(r)
    mm, info = smoothing.manton_mean(r, return_info=True)
    assert np.max(angle(mm, m)) < 1e-9 and bool(np.all(np.asarray(info["converged"])))
    lm = smoothing.geodesic_mean(r, solver=optx.LevenbergMarquardt(rtol=1e-10, atol=1e-10))
    assert np.max(angle(lm, m)) < 1e-9
    with pytest.raises(ValueError, match="init"):
        smoothing.geodesic_mean(r, init="median")


GRAD_MEANS = {
    "quaternion": smoothing.quaternion_mean,
    "chordal": smoothing.chordal_mean,
    "geodesic": smoothing.geodesic_mean,
    # Weiszfeld converges slowly: a tight tolerance so that finite differences of the
    # solution are accurate.
    "robust_l1": lambda r, w: smoothing.robust_mean(
        r, w, loss="l1", rtol=1e-14, atol=1e-14, max_steps=2000
    ),
}


@functools.lru_cache
def loss_and_grad(name):
    """Scalar of the mean of perturbed data, a fixed linear functional of log(M_ref⁻¹ M),
    and its jax.grad w.r.t. the tangent perturbations ε (2, 6, 3) and the weights (2, 6)."""
    f = GRAD_MEANS[name]
    c = jnp.asarray([[0.3, -1.0, 0.7], [1.1, 0.4, -0.2]])

    def loss(eps, w, q, ref_q):
        m = f(lie.SO3(q) @ lie.SO3.exp(eps), w)
        return jnp.sum(c * (lie.SO3(ref_q).inverse() @ m).log())

    vg = jax.jit(jax.value_and_grad(loss, argnums=(0, 1)))
    return (lambda *a: vg(*a)[0]), (lambda *a: vg(*a)[1])


@pytest.mark.parametrize("name", list(GRAD_MEANS))
def test_gradients_match_finite_differences(name):
    # jax.grad w.r.t. tangent perturbations of every rotation and w.r.t. the weights,
    # against central differences of the same function (float64).
    r = sample(24, (2, 6), 0.5)
    q = np.asarray(r.wxyz)
    w = np.random.default_rng(25).uniform(0.5, 1.5, (2, 6))
    ref = np.stack([karcher_np(q[i], w[i]) for i in range(2)])  # any nearby rotation
    loss, grad = loss_and_grad(name)
    eps0 = np.zeros((2, 6, 3))
    g_eps, g_w = grad(eps0, w, q, ref)
    h = 1e-6
    fd_eps = np.zeros_like(eps0)
    for idx in np.ndindex(eps0.shape):
        d = np.zeros_like(eps0)
        d[idx] = h
        fd_eps[idx] = (loss(eps0 + d, w, q, ref) - loss(eps0 - d, w, q, ref)) / (2 * h)
    fd_w = np.zeros_like(w)
    for idx in np.ndindex(w.shape):
        d = np.zeros_like(w)
        d[idx] = h
        fd_w[idx] = (loss(eps0, w + d, q, ref) - loss(eps0, w - d, q, ref)) / (2 * h)
    np.testing.assert_allclose(np.asarray(g_eps), fd_eps, atol=2e-7)
    np.testing.assert_allclose(np.asarray(g_w), fd_w, atol=2e-7)
    assert np.max(np.abs(fd_w)) > 1e-3  # the check is not vacuous


@pytest.mark.parametrize("name", list(GRAD_MEANS))
def test_gradient_is_finite_at_coincident_rotations_and_zero_weights(name):
    # All samples equal (every relative angle exactly 0, three equal singular values for
    # the chordal SVD) and a zero weight: the gradients must stay finite.
    q = np.asarray(sample(26, (2, 6), 0.5).wxyz)
    same = np.array(np.broadcast_to(q[:, :1], (2, 6, 4)))
    w = np.array([[1.0, 0.0, 1, 1, 1, 1], [1.0] * 6])
    _, grad = loss_and_grad(name)
    g = grad(np.zeros((2, 6, 3)), w, same, same[:, 0])
    assert all(np.all(np.isfinite(np.asarray(x))) for x in g)
    # Moving one sample moves the mean by its weight share: ∂M/∂ε_k = w_k / Σw.
    c = np.array([[0.3, -1.0, 0.7], [1.1, 0.4, -0.2]])
    g_eps = np.asarray(g[0])
    np.testing.assert_allclose(g_eps[1, 2], c[1] / 6, atol=1e-7)
    np.testing.assert_allclose(g_eps[0, 0], c[0] / 5, atol=1e-7)
    np.testing.assert_allclose(g_eps[0, 1], 0.0, atol=1e-7)


def test_robust_mean_resists_gross_outliers():
    # 20% gross outliers, a consistent error (a cluster about 2 rad away, as from a
    # mis-registered segment), among inliers of 0.1 rad RMS spread.
    r = sample(27, (2, 50), 0.1)
    q = np.array(r.wxyz)
    rng = np.random.default_rng(28)
    out_idx = rng.choice(50, 10, replace=False)
    axis = rng.standard_normal((2, 1, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    offset = 2.0 * axis + 0.3 * rng.standard_normal((2, 10, 3))
    q[:, out_idx] = tangent_perturb(q[:, out_idx], offset)
    inlier = np.setdiff1d(np.arange(50), out_idx)
    r_out = lie.SO3(jnp.asarray(q))
    truth = lie.SO3(jnp.asarray(np.stack([karcher_np(q[i, inlier]) for i in range(2)])))
    errors = {}
    for loss in ("huber", "l1"):
        m, info = smoothing.robust_mean(r_out, loss=loss, return_info=True)
        assert bool(np.all(np.asarray(info["converged"])))
        errors[loss] = np.max(angle(m, truth))
    # (The L1 median keeps a small bias; the inlier mean itself is uncertain by ~0.01.)
    assert errors["l1"] < 0.05 and errors["huber"] < 0.05
    for l2 in (smoothing.quaternion_mean, smoothing.chordal_mean, smoothing.geodesic_mean):
        # pulled away by the outliers (by roughly 20% of 2 rad), 4× the robust errors
        assert np.min(angle(l2(r_out), truth)) > 0.2
    with pytest.raises(ValueError, match="loss"):
        smoothing.robust_mean(r_out, loss="cauchy")


def test_float32_geodesic_converges():
    r = lie.SO3(sample(30, SHAPE, 0.3).wxyz.astype(jnp.float32))
    m, info = smoothing.geodesic_mean(r, return_info=True)
    assert m.wxyz.dtype == jnp.float32 and bool(np.all(np.asarray(info["converged"])))
    ref = [karcher_np(np.asarray(r.wxyz[i], np.float64)) for i in range(2)]
    assert np.max(angle(lie.SO3(jnp.asarray(np.stack(ref))), lie.SO3(m.wxyz))) < 2e-6
