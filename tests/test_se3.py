"""What only SE3 has: the rotation/translation constructors, the action against scipy,
Barfoot's Q block, translation sampling and its bad-input messages.

exp against the 4×4 matrix exponential, log, the group axioms, Jacobians, jaxlie, batching
and the Python protocol are checked for SE3 and SO3 alike in test_groups.py.
"""

from math import factorial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import AXES, DTYPES
from scipy.spatial.transform import Rotation

import lie
from lie import SE3, SO3


def test_against_scipy_rotation_part():
    rot = Rotation.random(1000, random_state=6)
    t = np.random.default_rng(6).normal(size=(1000, 3))
    T = SE3.from_rotation_translation(SO3.from_xyzw(rot.as_quat()), t)
    p = np.random.default_rng(7).normal(size=(1000, 3))
    np.testing.assert_allclose(T.apply(p), rot.apply(p) + t, atol=1e-12)
    np.testing.assert_allclose(T.inverse().apply(T.apply(p)), p, atol=1e-12)


def test_constructors():
    dtype = np.float64
    r = SO3.sample_uniform(jax.random.PRNGKey(0), (4, 1), dtype=dtype)
    t = jnp.asarray(np.random.default_rng(1).normal(size=(5, 3)), dtype)
    T = SE3.from_rotation_translation(r, t)  # batch shapes (4, 1) and (5,) broadcast
    assert T.batch_shape == (4, 5) and T.dtype == dtype
    np.testing.assert_array_equal(T.translation, np.broadcast_to(t, (4, 5, 3)))
    np.testing.assert_array_equal(T.rotation.wxyz, np.broadcast_to(r.wxyz, (4, 5, 4)))
    assert T.rotation.batch_shape == (4, 5) and T.translation.shape == (4, 5, 3)
    m = np.asarray(T.as_matrix())
    np.testing.assert_array_equal(m[..., 3, :], np.broadcast_to([0, 0, 0, 1], (4, 5, 4)))
    np.testing.assert_allclose(SE3.from_matrix(m).parameters(), T.parameters(), atol=1e-6)
    rot = SE3.from_rotation(r)
    np.testing.assert_array_equal(rot.translation, np.zeros((4, 1, 3)))
    np.testing.assert_array_equal(rot.rotation.wxyz, r.wxyz)
    tr = SE3.from_translation(t)
    np.testing.assert_array_equal(tr.rotation.wxyz, SO3.identity((5,), dtype).wxyz)
    assert tr.dtype == dtype
    np.testing.assert_array_equal(
        SE3.from_parts(r, r.apply(np.ones(3))).parameters()[..., :4], r.wxyz
    )
    # float32 translations with an identity rotation of the default dtype: one result dtype
    c = SE3.from_rotation_translation(SO3.identity(), jnp.zeros((7, 3), jnp.float32))
    assert c.batch_shape == (7,)
    assert c.rotation.dtype == c.translation.dtype


@pytest.mark.parametrize("dtype", DTYPES)
def test_constructors_keep_the_dtype(dtype):
    r = SO3.identity((2,), dtype)
    t = jnp.ones((2, 3), dtype)
    for T in (
        SE3.from_rotation_translation(r, t),
        SE3.from_rotation(r),
        SE3.from_translation(t),
        SE3.from_parts(r, t),
        SE3.identity((2,), dtype),
    ):
        assert T.dtype == dtype and T.translation.dtype == dtype and T.batch_shape == (2,)


def test_sample_uniform_translation_scale():
    T = SE3.sample_uniform(jax.random.PRNGKey(4), (20_000,), translation_scale=3.0)
    t = np.asarray(T.translation)
    np.testing.assert_allclose(t.mean(0), 0.0, atol=0.1)
    np.testing.assert_allclose(t.std(0), 3.0, rtol=0.03)
    assert np.max(np.abs(np.mean(T.rotation.as_matrix(), axis=0))) < 0.02


def test_q_block_series_matches_closed_form():
    # Barfoot's Q block on both sides of the series threshold θ² = 1, against the
    # double series Q = Σ_{n,m} ω^ⁿ v^ ω^ᵐ / (n+m+2)! summed to convergence.
    rng = np.random.default_rng(9)
    for theta in (1e-8, 0.5, 1.0 - 1e-9, 1.0 + 1e-9, 2.0, 3.0):
        omega = theta * AXES[4]
        v = rng.normal(size=3)
        w, vx = np.asarray(lie.hat(jnp.asarray(omega))), np.asarray(lie.hat(jnp.asarray(v)))
        ref = np.zeros((3, 3))
        powers = [np.linalg.matrix_power(w, k) for k in range(40)]
        for n in range(30):
            for m in range(30 - n):
                ref += powers[n] @ vx @ powers[m] / factorial(n + m + 2)
        got = lie.se3_left_jacobian(jnp.asarray(np.concatenate([v, omega])))[:3, 3:]
        np.testing.assert_allclose(got, ref, atol=1e-13)


def test_bad_input():
    with pytest.raises(ValueError, match=r"`xi` must have shape \(\.\.\., 6\)"):
        SE3.exp(jnp.zeros(5))
    with pytest.raises(ValueError, match="`matrix`"):
        SE3.from_matrix(jnp.zeros((3, 3)))
    with pytest.raises(ValueError, match="batch shape"):
        SE3.from_rotation_translation(SO3.identity((2,)), jnp.zeros((3, 3)))
    with pytest.raises(ValueError, match="`translation`"):
        SE3(SO3.identity((2,)), jnp.zeros((3, 3)))
    with pytest.raises(ValueError, match="must be an SO3"):
        SE3(jnp.zeros(4), jnp.zeros(3))
    with pytest.raises(ValueError, match="batch shape"):
        SE3.identity((2,)) @ SE3.identity((3,))
    with pytest.raises(ValueError, match="both be SO3 or both SE3"):
        lie.rminus(SE3.identity(), SO3.identity())
