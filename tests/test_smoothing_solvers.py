"""The iterative means as solvers: convergence, optimality, other solvers, outliers.

The checks every mean shares (references, weights, batches, SE3, dtypes, gradients, bad
input) are in the harness, test_smoothing_means.py.
"""

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest
from common import rotation_of, tangent_perturb
from mean_references import angle_np, irls_np, sample_sets

import lie
import smoothing

SHAPE = (2, 12)  # as in test_smoothing_means.py: shared compilations


def so3(q, dtype=np.float64):
    return lie.SO3(wxyz=jnp.asarray(q, dtype))


def test_gauss_newton_reaches_1e10_in_four_steps_at_0p3_rad():
    # RMS spread 0.3 rad, from the quaternion mean, with optimistix's Gauss–Newton. With the
    # step tolerance at 1e-15 the solver cannot stop early, and max_steps=5 allows exactly
    # four Gauss–Newton updates (optimistix counts the evaluation at the start).
    q = sample_sets(20, (3, 200), 0.3)
    gn = optx.GaussNewton(rtol=1e-15, atol=1e-15)
    m, info = smoothing.geodesic_mean(
        so3(q), solver=gn, init="quaternion", max_steps=5, return_info=True
    )
    assert np.all(np.asarray(info["num_steps"]) == 5)
    start = np.asarray(smoothing.quaternion_mean(so3(q)).wxyz)
    for i in range(3):
        ref = irls_np(q[i])
        assert angle_np(np.asarray(m.wxyz[i]), ref) < 1e-10
        assert angle_np(start[i], ref) > 1e-6  # it had work to do


def test_newton_converges_quadratically_in_two_passes_at_0p3_rad():
    # The default solver from the default start (the quaternion mean): one Newton update
    # reaches the tolerance, and either its bound on the next step (`predicted_step`) or
    # the second pass over the data confirms it (num_steps counts the passes). With the
    # tolerance at 0 it cannot stop: max_steps=k applies k − 1 updates, and each squares
    # the error (measured constant 1e-5 to 1e-3 here, ≤ 1 asked).
    q = sample_sets(20, (3, 200), 0.3)
    ref = np.stack([irls_np(q[i]) for i in range(3)])
    m, info = smoothing.geodesic_mean(so3(q), return_info=True)
    steps = np.asarray(info["num_steps"])
    assert np.all((steps == 1) | (steps == 2)) and np.any(steps == 2)
    assert np.all(np.asarray(info["converged"]))
    err = angle_np(np.asarray(m.wxyz), ref)
    assert np.all(err[steps == 2] < 1e-12) and np.all(err[steps == 1] < 1e-9)
    errors = []
    for k in (1, 2, 3):
        mk, info_k = smoothing.geodesic_mean(
            so3(q), max_steps=k, rtol=0.0, atol=0.0, return_info=True
        )
        assert not np.any(np.asarray(info_k["converged"]))  # it never says so falsely
        errors.append(angle_np(np.asarray(mk.wxyz), ref))
    start = np.asarray(smoothing.quaternion_mean(so3(q)).wxyz)
    np.testing.assert_allclose(errors[0], angle_np(start, ref), atol=1e-15)  # one pass: x0
    assert np.all(errors[0] > 1e-5)  # it had work to do
    assert np.all(errors[1] <= errors[0] ** 2)
    assert np.all(errors[2] < 1e-14)


def test_geodesic_mean_is_stationary_and_beats_the_cheap_means():
    q = sample_sets(21, SHAPE, 0.8)
    w = np.random.default_rng(22).uniform(0.2, 1.0, SHAPE)
    m, info = smoothing.geodesic_mean(so3(q), w, return_info=True)
    qm = np.asarray(m.wxyz)
    for i in range(2):
        om = (rotation_of(qm[i]).inv() * rotation_of(q[i])).as_rotvec()
        assert np.linalg.norm(w[i] @ om) < 1e-9  # Σ w_k log(RᵀR_k) = 0
        np.testing.assert_allclose(float(info["cost"][i]), np.sum(w[i] * np.sum(om**2, 1)))
    for cheap in (smoothing.quaternion_mean, smoothing.chordal_mean):
        a = angle_np(np.asarray(cheap(so3(q), w).wxyz), qm)
        assert np.all(a > 1e-6)  # the cheap means differ at 0.8 rad ...
        assert np.all(a < 0.05)  # ... but not by much


def test_manton_and_other_solvers_agree():
    r = so3(sample_sets(23, SHAPE, 0.6))
    m = np.asarray(smoothing.geodesic_mean(r).wxyz)
    mm, info = smoothing.manton_mean(r, return_info=True)
    assert np.max(angle_np(np.asarray(mm.wxyz), m)) < 1e-9
    assert bool(np.all(np.asarray(info["converged"])))
    lm = smoothing.geodesic_mean(r, solver=optx.LevenbergMarquardt(rtol=1e-10, atol=1e-10))
    assert np.max(angle_np(np.asarray(lm.wxyz), m)) < 1e-9
    with pytest.raises(ValueError, match="init"):
        smoothing.geodesic_mean(r, init="median")


def test_manton_is_differentiated_like_the_geodesic_mean():
    # Both solve Σ w_k log(RᵀR_k) = 0 and are differentiated through it (optimistix's
    # implicit adjoint of Manton's fixed point, of the Newton root): the same gradient.
    q = jnp.asarray(sample_sets(29, (2, 8), 0.5))
    w = jnp.asarray(np.random.default_rng(30).uniform(0.5, 1.5, (2, 8)))
    c = jnp.asarray([[0.3, -1.0, 0.7], [1.1, 0.4, -0.2]])

    def loss(mean):
        def f(eps, w):
            m = mean(lie.SO3(wxyz=q) @ lie.SO3.exp(eps), w)
            return jnp.sum(c * (lie.SO3(wxyz=q[:, 0]).inverse() @ m).log())

        return jax.grad(f, argnums=(0, 1))(jnp.zeros((2, 8, 3)), w)

    manton = loss(lambda r, w: smoothing.manton_mean(r, w, tol=1e-13))
    for a, b in zip(manton, loss(smoothing.geodesic_mean), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-9)


def test_robust_mean_resists_gross_outliers():
    # 20% gross outliers, a consistent error (a cluster about 2 rad away, as from a
    # mis-registered segment), among inliers of 0.1 rad RMS spread.
    q = sample_sets(27, (2, 50), 0.1)
    rng = np.random.default_rng(28)
    out_idx = rng.choice(50, 10, replace=False)
    axis = rng.standard_normal((2, 1, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    offset = 2.0 * axis + 0.3 * rng.standard_normal((2, 10, 3))
    q[:, out_idx] = tangent_perturb(q[:, out_idx], offset)
    inlier = np.setdiff1d(np.arange(50), out_idx)
    truth = np.stack([irls_np(q[i, inlier]) for i in range(2)])
    errors = {}
    for loss in ("huber", "l1"):
        m, info = smoothing.robust_mean(so3(q), loss=loss, return_info=True)
        assert bool(np.all(np.asarray(info["converged"])))
        errors[loss] = np.max(angle_np(np.asarray(m.wxyz), truth))
    # (The L1 median keeps a small bias; the inlier mean itself is uncertain by ~0.01.)
    assert errors["l1"] < 0.05 and errors["huber"] < 0.05
    for l2 in (smoothing.quaternion_mean, smoothing.chordal_mean, smoothing.geodesic_mean):
        # pulled away by the outliers (by roughly 20% of 2 rad), 4× the robust errors
        assert np.min(angle_np(np.asarray(l2(so3(q)).wxyz), truth)) > 0.2
    with pytest.raises(ValueError, match="loss"):
        smoothing.robust_mean(so3(q), loss="cauchy")


def test_float32_geodesic_converges():
    q = sample_sets(30, SHAPE, 0.3)
    m, info = smoothing.geodesic_mean(so3(q, np.float32), return_info=True)
    assert m.wxyz.dtype == jnp.float32 and bool(np.all(np.asarray(info["converged"])))
    ref = np.stack([irls_np(q[i]) for i in range(2)])
    assert np.max(angle_np(np.asarray(m.wxyz, np.float64), ref)) < 2e-6


def test_robust_threshold_must_be_positive():
    # A negative threshold used to give the L1 median silently, and 0 gave NaN.
    r = so3(sample_sets(31, SHAPE, 0.3))
    for bad in (-0.1, 0.0, np.nan):
        with pytest.raises(ValueError, match="threshold"):
            smoothing.robust_mean(r, threshold=bad)
    f = jax.jit(lambda c: smoothing.robust_mean(r, threshold=c, return_info=True))
    m, info = f(jnp.asarray(-0.1))
    assert np.all(np.isnan(np.asarray(m.wxyz))) and not np.any(np.asarray(info["converged"]))
    with lie.checks.validation():
        with pytest.raises(jax.errors.JaxRuntimeError, match="`threshold` must be positive"):
            jax.block_until_ready(f(jnp.asarray(0.0))[0].wxyz)
    smoothing.robust_mean(r, loss="l1", threshold=-1.0)  # ignored by the L1 loss
    inf = smoothing.robust_mean(r, threshold=np.inf)  # Huber with c = ∞ is the L2 mean
    assert (
        np.max(angle_np(np.asarray(inf.wxyz), np.asarray(smoothing.geodesic_mean(r).wxyz))) < 1e-8
    )


@pytest.mark.parametrize("name", ["geodesic", "manton", "robust"])
def test_not_converged_on_non_finite_sets(name):
    # A NaN rotation in one set under jit: that mean is NaN and its solver does not say
    # converged; the other set is unaffected.
    f = {
        "geodesic": smoothing.geodesic_mean,
        "manton": smoothing.manton_mean,
        "robust": smoothing.robust_mean,
    }[name]
    q = sample_sets(32, SHAPE, 0.3)
    q[1, 5] = np.nan
    m, info = jax.jit(lambda x: f(lie.SO3(wxyz=x), return_info=True))(jnp.asarray(q))
    ok = np.asarray(info["converged"])
    assert np.all(np.isnan(np.asarray(m.wxyz[1])))
    assert ok.shape == (2,) and bool(ok[0]) and not bool(ok[1])
    if name == "geodesic":
        assert np.isfinite(float(info["cost"][0])) and np.isnan(float(info["cost"][1]))
