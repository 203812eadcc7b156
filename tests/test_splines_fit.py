"""fit_bspline: the banded Levenberg–Marquardt default against optimistix, and its accuracy."""

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

from lie import SE3, SO3
from lie.align import pose_errors
from splines.fit import fit_bspline


def _truth(t):
    omega = np.stack([0.4 * np.sin(t), 0.3 * np.cos(0.7 * t), 0.2 * t], axis=-1)
    pos = np.stack([np.cos(t), np.sin(t), 0.1 * t], axis=-1)
    return SE3.from_rotation_translation(SO3.exp(jnp.asarray(omega)), jnp.asarray(pos))


@pytest.fixture(scope="module")
def noisy_samples():
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 4.0, size=60))  # irregular sampling
    truth = _truth(t)
    k1, k2 = jax.random.split(jax.random.PRNGKey(1))
    noisy = SE3.from_rotation_translation(
        truth.rotation @ SO3.exp(0.02 * jax.random.normal(k1, (60, 3))),
        truth.translation + 0.01 * jax.random.normal(k2, (60, 3)),
    )
    return t, truth, noisy


def test_banded_solver_matches_optimistix(noisy_samples):
    t, _, noisy = noisy_samples
    kw = dict(rotation_sigma=0.02, translation_sigma=0.01, smoothness=(1e-3, 1e-3))
    spline_b, info_b = fit_bspline(t, noisy, 0.5, **kw)
    spline_o, info_o = fit_bspline(
        t, noisy, 0.5, solver=optx.LevenbergMarquardt(rtol=1e-10, atol=1e-10), **kw
    )
    assert bool(info_b.converged) and bool(info_o.converged)
    assert int(info_b.num_steps) <= 10
    np.testing.assert_allclose(info_b.cost, info_o.cost, rtol=1e-6)
    s = jnp.linspace(t[0], t[-1], 50)
    rb, tb = pose_errors(spline_b.evaluate(s), spline_o.evaluate(s))
    assert float(jnp.max(rb)) < 1e-5 and float(jnp.max(tb)) < 1e-5


def test_fit_reduces_noise_and_covers_the_range(noisy_samples):
    t, truth, noisy = noisy_samples
    spline, _ = fit_bspline(t, noisy, 0.5, rotation_sigma=0.02, translation_sigma=0.01)
    lo, hi = spline.time_range
    assert float(lo) <= t[0] and float(hi) >= t[-1]
    r_fit, t_fit = pose_errors(spline.evaluate(jnp.asarray(t)), truth)
    r_noisy, t_noisy = pose_errors(noisy, truth)
    assert np.sqrt(np.mean(r_fit**2)) < 0.7 * np.sqrt(np.mean(r_noisy**2))
    assert np.sqrt(np.mean(t_fit**2)) < 0.7 * np.sqrt(np.mean(t_noisy**2))
    # SO3-only fit gives SO3 control points.
    spline_r, _ = fit_bspline(t, noisy.rotation, 0.5, rotation_sigma=0.02)
    assert isinstance(spline_r.evaluate(1.0), SO3)


def test_bad_input(noisy_samples):
    t, _, noisy = noisy_samples
    with pytest.raises(ValueError, match="`times` must have shape"):
        fit_bspline(t[:-1], noisy, 0.5)
    with pytest.raises(ValueError, match="sorted"):
        fit_bspline(t[::-1], noisy, 0.5)
    with pytest.raises(ValueError, match="knot_spacing"):
        fit_bspline(t, noisy, 0.0)
    with pytest.raises(ValueError, match="`poses`"):
        fit_bspline(t, noisy.translation, 0.5)
