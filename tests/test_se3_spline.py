"""splines.SE3Spline: Park–Ravani on the rotation plus a natural cubic on the translation,
against ParkRavani and scipy's CubicSpline; C² at the keys, batches, float32, NaN outside
the range, gradients with respect to the keys."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from spline_kinds import qdist

import lie
import splines

N = 8


def _keys(batch=(), dtype=np.float64, seed=0):
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.4, 1.6, (*batch, N)), axis=-1) - 0.7
    rotvecs = np.cumsum(rng.normal(size=(*batch, N, 3)) * 0.7, axis=-2)
    trans = rng.normal(size=(*batch, N, 3))
    rot = lie.SO3.exp(jnp.asarray(rotvecs, dtype))
    return times, lie.SE3(rot, jnp.asarray(trans, dtype))


TIMES, POSES = _keys()
SPLINE = splines.SE3Spline(TIMES, POSES)
T = np.concatenate([np.linspace(TIMES[0], TIMES[-1], 23), TIMES])


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_passes_through_the_keys(dtype):
    _, poses = _keys(dtype=dtype)
    s = splines.SE3Spline(TIMES, poses)
    out = s.evaluate(TIMES)
    tol = 1e-10 if dtype == np.float64 else 1e-5
    assert out.translation.dtype == dtype
    assert qdist(out.rotation.wxyz, poses.rotation.wxyz).max() <= tol
    np.testing.assert_allclose(out.translation, poses.translation, atol=tol)


def test_translation_is_scipy_natural_cubic_spline():
    ref = CubicSpline(TIMES, np.asarray(POSES.translation), bc_type="natural")
    np.testing.assert_allclose(SPLINE.evaluate(T).translation, ref(T), atol=1e-10)
    np.testing.assert_allclose(SPLINE.linear_velocity(T), ref(T, 1), atol=1e-10)
    np.testing.assert_allclose(SPLINE.linear_acceleration(T), ref(T, 2), atol=1e-10)


def test_rotation_is_park_ravani():
    pr = splines.ParkRavani(TIMES, POSES.rotation)
    assert qdist(SPLINE.evaluate(T).rotation.wxyz, pr.evaluate(T).wxyz).max() <= 1e-12
    np.testing.assert_allclose(SPLINE.angular_velocity(T), pr.angular_velocity(T), atol=1e-12)
    np.testing.assert_allclose(
        SPLINE.angular_acceleration(T), pr.angular_acceleration(T), atol=1e-12
    )


def test_c2_at_the_interior_keys():
    eps = 1e-6
    tk = TIMES[1:-1]
    t = np.concatenate([tk - 1e-9, tk + 1e-9, tk - 2 * eps, tk + 2 * eps])
    w, dw = np.asarray(SPLINE.angular_velocity(t)), np.asarray(SPLINE.angular_acceleration(t))
    v, dv = np.asarray(SPLINE.linear_velocity(t)), np.asarray(SPLINE.linear_acceleration(t))
    k = len(tk)
    for rate, acc in ((w, dw), (v, dv)):
        # The rates and their derivatives agree from either side of each key ...
        np.testing.assert_allclose(rate[:k], rate[k : 2 * k], atol=1e-7)
        np.testing.assert_allclose(acc[:k], acc[k : 2 * k], atol=1e-7)
        # ... and the acceleration is the derivative of the rate (central differences
        # across the key, 4ε wide).
        fd = (rate[3 * k :] - rate[2 * k : 3 * k]) / (4 * eps)
        np.testing.assert_allclose(fd, 0.5 * (acc[:k] + acc[k : 2 * k]), atol=1e-4)
    # Natural ends: zero angular and linear acceleration at both ends.
    ends = TIMES[[0, -1]]
    np.testing.assert_allclose(SPLINE.angular_acceleration(ends), 0.0, atol=1e-9)
    np.testing.assert_allclose(SPLINE.linear_acceleration(ends), 0.0, atol=1e-9)


def test_batched_keys_match_each_element():
    times, poses = _keys(batch=(2,), seed=3)
    s = splines.SE3Spline(times, poses)
    t = np.linspace(times[:, :1].max(), times[:, -1:].min(), 9)
    out = s.evaluate(t)
    for i in range(2):
        ref = splines.SE3Spline(times[i], poses[i]).evaluate(t)
        assert qdist(out.rotation.wxyz[i], ref.rotation.wxyz).max() <= 1e-12
        np.testing.assert_allclose(out.translation[i], ref.translation, atol=1e-12)
    assert s.num_steps.shape == (2,) and bool(np.all(np.asarray(s.converged)))


def test_nan_outside_the_range_by_default():
    t = np.asarray([TIMES[0] - 0.1, TIMES[0], TIMES[-1], TIMES[-1] + 0.1])
    out = SPLINE.evaluate(t)
    bad = np.isnan(np.asarray(out.translation)).all(-1)
    np.testing.assert_array_equal(bad, [True, False, False, True])
    np.testing.assert_array_equal(np.isnan(np.asarray(out.rotation.wxyz)).all(-1), bad)
    assert np.isnan(np.asarray(SPLINE.linear_velocity(t[:1]))).all()


def test_gradient_wrt_keys_is_finite_and_matches_differences():
    t = jnp.asarray(np.linspace(TIMES[0] + 0.1, TIMES[-1] - 0.1, 5))

    def loss(x):
        poses = lie.SE3(POSES.rotation @ lie.SO3.exp(x[:, :3]), POSES.translation + x[:, 3:])
        s = splines.SE3Spline(TIMES, poses)
        out = s.evaluate(t)
        return jnp.sum(out.rotation.as_matrix() ** 3) + jnp.sum(out.translation**2)

    f = jax.jit(jax.value_and_grad(loss))
    x = jnp.asarray(np.random.default_rng(5).normal(size=(N, 6)) * 1e-3)
    g = np.asarray(f(x)[1])
    assert np.all(np.isfinite(g))
    v = np.random.default_rng(6).normal(size=x.shape)
    fd = (f(x + 1e-6 * v)[0] - f(x - 1e-6 * v)[0]) / 2e-6
    np.testing.assert_allclose(np.sum(g * v), fd, rtol=1e-6)
