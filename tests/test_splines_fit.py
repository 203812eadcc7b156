"""fit_bspline: the banded Levenberg–Marquardt default converges to a stationary point and denoises."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lie import SE3, SO3
from lie.align import pose_errors
from splines.fit import fit_bspline

# One xdist worker runs every test that fits a B-spline, so they share its compilation
# (fit_bspline pads problems to shape buckets for exactly this).
pytestmark = pytest.mark.xdist_group("bspline")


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


def test_banded_solver_converges_and_is_stationary(noisy_samples):
    # (The agreement with optimistix's Levenberg–Marquardt on the same problem is asserted
    # by tests/test_examples.py::test_fit_spline, which runs both.)
    t, _, noisy = noisy_samples
    kw = dict(rotation_sigma=0.02, translation_sigma=0.01, smoothness=(1e-3, 1e-3))
    spline, info = fit_bspline(t, noisy, 0.5, **kw)
    assert bool(info.converged) and int(info.num_steps) <= 10
    # Perturbing any control point raises the cost: the result is a local minimum.
    from splines.fit import _residuals

    init = spline.control
    zero = (jnp.zeros((spline.n_control, 3)), jnp.zeros((spline.n_control, 3)))
    args = (
        init,
        jnp.asarray(t),
        noisy,
        spline.t0,
        spline.dt,
        *_quadrature(spline),
        0.02,
        0.01,
        1e-3,
        1e-3,
    )
    cost = lambda step: sum(jnp.sum(r * r) for r in _residuals(step, args))  # noqa: E731
    c0 = cost(zero)
    np.testing.assert_allclose(c0, info.cost, rtol=1e-9)
    grad = jax.grad(cost)(zero)
    assert max(float(jnp.max(jnp.abs(g))) for g in grad) < 1e-3 * float(c0)


def _quadrature(spline):
    from splines.fit import _GL_NODES, _GL_WEIGHTS

    seg = np.arange(spline.n_control - 3)
    s = (
        float(spline.t0) + (seg[:, None] + np.asarray(_GL_NODES)[None, :]) * float(spline.dt)
    ).ravel()
    w = np.broadcast_to(np.asarray(_GL_WEIGHTS) * float(spline.dt), (seg.size, 2)).ravel()
    return jnp.asarray(s), jnp.asarray(w)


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
