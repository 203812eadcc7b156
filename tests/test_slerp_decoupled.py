"""splines.Slerp(..., decoupled=True): the decoupled SE(3) motion through timed keys."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lie
import lie.testing as lt
import splines

TIMES = np.array([0.0, 0.7, 1.5, 2.0, 3.1])
CENTRE = np.array([0.3, -0.2, 0.5])


def _keys(dtype, batch=()):
    rng = np.random.default_rng(4)
    rot = lie.SO3.exp(jnp.asarray(rng.normal(size=(*batch, 5, 3)), dtype))
    return lie.SE3(rot, jnp.asarray(rng.normal(size=(*batch, 5, 3)), dtype))


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
@pytest.mark.parametrize("centre", [None, CENTRE])
def test_equals_se3_decoupled_on_each_segment(dtype, centre):
    keys = _keys(dtype)
    spline = splines.Slerp(TIMES, keys, decoupled=True, centre=centre)
    atol = 1e-5 if dtype == jnp.float32 else 1e-12
    for i in range(len(TIMES) - 1):
        tau = np.array([0.0, 0.25, 0.6, 1.0])
        t = TIMES[i] + tau * (TIMES[i + 1] - TIMES[i])
        ref = splines.se3_decoupled(keys[i], keys[i + 1], jnp.asarray(tau, dtype), centre=centre)
        lt.assert_close(spline(t), ref, atol=atol, rtol=0.0)  # angle and translation


def test_the_centre_moves_on_straight_lines_and_the_rates_are_its_derivatives():
    keys = _keys(jnp.float64)
    spline = splines.Slerp(TIMES, keys, decoupled=True, centre=CENTRE)
    c = jnp.asarray(CENTRE)
    t = np.linspace(0.05, 3.05, 13)
    out = spline(t)
    world = np.asarray(out.translation + out.rotation.apply(c))
    key_world = np.asarray(keys.translation + keys.rotation.apply(c))
    i = np.searchsorted(TIMES, t) - 1
    tau = (t - TIMES[i]) / (TIMES[i + 1] - TIMES[i])
    line = key_world[i] + tau[:, None] * (key_world[i + 1] - key_world[i])
    np.testing.assert_allclose(world, line, atol=1e-12)
    h = 1e-5
    fd_v = (spline(t + h).translation - spline(t - h).translation) / (2 * h)
    fd_a = (spline.linear_velocity(t + h) - spline.linear_velocity(t - h)) / (2 * h)
    np.testing.assert_allclose(spline.linear_velocity(t), fd_v, atol=1e-8)
    np.testing.assert_allclose(spline.linear_acceleration(t), fd_a, atol=1e-7)
    # The rotation is the same as the screw motion's (and as SO(3) Slerp's).
    screw = splines.Slerp(TIMES, keys)
    np.testing.assert_allclose(spline.angular_velocity(t), screw.angular_velocity(t), atol=1e-12)


def test_batched_keys_with_a_centre_per_element_and_gradients():
    keys = _keys(jnp.float64, (2,))
    centres = np.stack([CENTRE, -CENTRE])
    spline = splines.Slerp(TIMES, keys, decoupled=True, centre=centres)
    t = np.array([0.2, 1.1, 2.9])
    out = spline(t)
    assert out.batch_shape == (2, 3)
    for b in range(2):
        one = splines.Slerp(TIMES, keys[b], decoupled=True, centre=centres[b])(t)
        lt.assert_close(out[b], one, atol=1e-12)

    def loss(c):
        return jnp.sum(splines.Slerp(TIMES, keys, decoupled=True, centre=c)(t).translation ** 2)

    g = jax.grad(loss)(jnp.asarray(centres))
    assert np.all(np.isfinite(g))
    assert np.isnan(spline(np.array([4.0])).translation).all()  # NaN outside by default


def test_bad_arguments():
    keys = _keys(jnp.float64)
    with pytest.raises(ValueError, match="`decoupled` must be True or False"):
        splines.Slerp(TIMES, keys, decoupled=1)
    with pytest.raises(ValueError, match="needs decoupled=True"):
        splines.Slerp(TIMES, keys, centre=CENTRE)
    with pytest.raises(ValueError, match="SE3 keys only"):
        splines.Slerp(TIMES, keys.rotation, decoupled=True)
    with pytest.raises(ValueError, match="`centre` must have shape"):
        splines.Slerp(TIMES, keys, decoupled=True, centre=np.zeros((2, 3)))
