"""Trajectory comparison helpers: association, Umeyama alignment, pose errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lie import SE3, SO3
from lie.align import align_umeyama, associate, pose_errors


def test_associate_nearest_within_tolerance():
    tq = np.array([0.0, 0.011, 0.05, 0.099, 0.2, 0.2001])
    tr = np.array([0.0, 0.01, 0.1, 0.2])
    iq, ir = associate(tq, tr, max_dt=0.005)
    # 0.05 has no partner; 0.2 and 0.2001 compete for 0.2 and the closer one wins.
    np.testing.assert_array_equal(iq, [0, 1, 3, 4])
    np.testing.assert_array_equal(ir, [0, 1, 2, 3])
    with pytest.raises(ValueError, match="sorted"):
        associate(tq[::-1], tr, 0.01)


@pytest.mark.parametrize("with_scale", [False, True])
def test_umeyama_recovers_a_known_transform(with_scale):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(100, 3))
    rot = Rotation.random(random_state=1)
    s = 1.7 if with_scale else 1.0
    y = s * rot.apply(x) + np.array([0.3, -2.0, 1.0]) + 1e-9 * rng.normal(size=x.shape)
    T, scale = align_umeyama(x, y, with_scale=with_scale)
    np.testing.assert_allclose(T.rotation.as_matrix(), rot.as_matrix(), atol=1e-8)
    np.testing.assert_allclose(T.translation, [0.3, -2.0, 1.0], atol=1e-8)
    np.testing.assert_allclose(scale, s, atol=1e-8)
    # A reflection-like configuration still gives a rotation (det correction).
    T2, _ = align_umeyama(x, x * np.array([1.0, 1.0, -1.0]))
    np.testing.assert_allclose(np.linalg.det(T2.rotation.as_matrix()), 1.0, atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        align_umeyama(x, y[:5])


def test_pose_errors():
    a = SE3.exp(jax.random.normal(jax.random.PRNGKey(0), (10, 6)))
    delta = SE3.from_rotation_translation(
        SO3.exp(jnp.array([0.0, 0.0, 0.1])), jnp.array([0.3, 0.4, 0.0])
    )
    b = a @ delta
    rot, trans = pose_errors(b, a)
    np.testing.assert_allclose(rot, 0.1, atol=1e-12)
    np.testing.assert_allclose(trans, 0.5, atol=1e-12)
    rot, trans = pose_errors(b.rotation, a.rotation)
    np.testing.assert_allclose(rot, 0.1, atol=1e-12)
    with pytest.raises(ValueError, match="both be SE3 or both SO3"):
        pose_errors(a, a.rotation)
