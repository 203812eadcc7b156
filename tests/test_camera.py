"""lie.camera: pinhole intrinsics, projection, rotation homographies.

References are written in numpy float64 from the formulas (K = [[fx, s, cx], [0, fy, cy],
[0, 0, 1]], x ~ K (X/Z, Y/Z, 1), H = K_to R_toᵀ R_from K⁻¹ with scipy's rotation
matrices); float32 and float64 are both run; gradients are checked against central
finite differences in float64.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import lie
from lie.camera import PinholeCamera, apply_homography, rotation_homography

DTYPES = [np.float32, np.float64]
with_dtypes = pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: d.__name__)
TOL = {np.float32: 2e-3, np.float64: 1e-9}  # pixels (values of a few hundred)
INTR = (520.0, 510.0, 399.5, 301.25, 0.75)  # fx, fy, cx, cy, skew


def _camera(dtype, intr=INTR, width=800, height=600):
    return PinholeCamera(*(jnp.asarray(x, dtype) for x in intr), width=width, height=height)


def _k_np(intr=INTR):
    fx, fy, cx, cy, s = intr
    return np.array([[fx, s, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def _points(n=7, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3))
    p[:, 2] = np.abs(p[:, 2]) + 0.5
    return p


@with_dtypes
def test_matrix_and_inverse(dtype):
    cam = _camera(dtype)
    K, Kinv = np.asarray(cam.matrix()), np.asarray(cam.inverse_matrix())
    assert K.dtype == dtype and Kinv.dtype == dtype
    np.testing.assert_allclose(K, _k_np(), rtol=1e-6)
    np.testing.assert_allclose(Kinv, np.linalg.inv(_k_np()), rtol=1e-6, atol=1e-9)
    again = PinholeCamera.from_matrix(K, width=800, height=600)
    np.testing.assert_array_equal(np.asarray(again.matrix()), K)


@with_dtypes
def test_project_backproject_against_numpy(dtype):
    cam = _camera(dtype)
    p = _points()
    h = (_k_np() @ p.T).T
    want = h[:, :2] / h[:, 2:]
    got = cam.project(jnp.asarray(p, dtype))
    assert got.dtype == dtype and got.shape == (7, 2)
    np.testing.assert_allclose(np.asarray(got, np.float64), want, atol=TOL[dtype] * 10, rtol=0)
    rays = np.asarray(cam.backproject(jnp.asarray(want, dtype)), np.float64)
    np.testing.assert_allclose(rays, p / p[:, 2:], atol=TOL[dtype] / 100, rtol=0)
    # behind or on the image plane's horizon: NaN in those rows only
    q = jnp.asarray([[0.1, 0.2, 0.0], [0.1, 0.2, -1.0], [0.1, 0.2, 1e-8]], dtype)
    out = np.asarray(cam.project(q))
    assert np.isnan(out[:2]).all() and np.isfinite(out[2]).all()


@with_dtypes
def test_rotation_homography_against_numpy(dtype):
    cam = _camera(dtype)
    zoomed = cam.zoomed(jnp.asarray(1.15, dtype))
    rng = np.random.default_rng(1)
    rv = rng.normal(scale=0.05, size=(2, 4, 3))
    rv[0, 0] = 0.0  # identity
    rv[1, 0] = [1e-8, 0, 0]  # next to it
    R_from, R_to = lie.SO3.exp(jnp.asarray(rv[0], dtype)), lie.SO3.exp(jnp.asarray(rv[1], dtype))
    uv = jnp.asarray([[0.0, 0.0], [799.0, 599.0], [400.0, 300.0], [12.5, 580.0]], dtype)

    @lie.compilation.jit
    def compute(R_from, R_to, cam, zoomed, uv):
        H = rotation_homography(R_from, R_to, cam, zoomed)
        d = (R_to.inverse() @ R_from).apply(cam.backproject(uv))
        one = lie.SO3.identity(dtype=dtype)
        return H, apply_homography(H, uv), zoomed.project(d), rotation_homography(one, one, cam)

    H, mapped, projected, eye = compute(R_from, R_to, cam, zoomed, uv)
    assert H.shape == (4, 3, 3) and H.dtype == dtype
    Kz = _k_np((INTR[0] * 1.15, INTR[1] * 1.15, INTR[2], INTR[3], INTR[4] * 1.15))
    Rf, Rt = Rotation.from_rotvec(rv[0]).as_matrix(), Rotation.from_rotvec(rv[1]).as_matrix()
    want = Kz @ np.swapaxes(Rt, -1, -2) @ Rf @ np.linalg.inv(_k_np())
    np.testing.assert_allclose(
        np.asarray(H, np.float64), want, rtol=TOL[dtype] / 10, atol=TOL[dtype]
    )
    got = np.asarray(mapped, np.float64)
    x = np.concatenate([np.asarray(uv, np.float64), np.ones((4, 1))], axis=1)
    hx = np.einsum("bij,bj->bi", want, x)
    np.testing.assert_allclose(got, hx[:, :2] / hx[:, 2:], atol=TOL[dtype] * 20, rtol=0)
    # the same as projecting the rotated back-projected ray
    np.testing.assert_allclose(got, np.asarray(projected, np.float64), atol=TOL[dtype] * 20)
    # identity rotations: H = K K⁻¹ = I for the same camera
    np.testing.assert_allclose(np.asarray(eye, np.float64), np.eye(3), atol=TOL[dtype] / 100)


def test_pixel_grid_and_zoom():
    cam = _camera(np.float32, width=5, height=3)
    g = np.asarray(cam.pixel_grid())
    assert g.shape == (3, 5, 2) and g.dtype == np.float32
    assert g[2, 4].tolist() == [4.0, 2.0] and g[0, 0].tolist() == [0.0, 0.0]
    assert cam.pixel_grid(jnp.float64).dtype == jnp.float64
    z = cam.zoomed(2.0)
    # a centred crop of half the image shown at full size: the principal point stays, a
    # pixel d away from it moves to 2d
    p = jnp.asarray([0.1, -0.2, 1.0], jnp.float32)
    c = np.array([INTR[2], INTR[3]])
    np.testing.assert_allclose(
        np.asarray(z.project(p)) - c, 2 * (np.asarray(cam.project(p)) - c), rtol=1e-6
    )


def test_batched_cameras_vmap_jit():
    fx = jnp.asarray([500.0, 600.0, 700.0])
    cam = PinholeCamera(fx, 510.0, 400.0, 300.0, width=800, height=600)
    assert cam.batch_shape == (3,) and cam.dtype == jnp.float64
    p = jnp.asarray(_points(3))
    direct = cam.project(p)
    mapped = jax.vmap(lambda c, q: c.project(q))(cam, p)
    compiled = lie.compilation.jit(lambda c, q: c.project(q))(cam, p)
    np.testing.assert_allclose(np.asarray(mapped), np.asarray(direct), rtol=1e-14)
    np.testing.assert_allclose(np.asarray(compiled), np.asarray(direct), rtol=1e-14)
    assert cam.matrix().shape == (3, 3, 3) and cam.inverse_matrix().shape == (3, 3, 3)
    # a camera batch against one point broadcasts; an incompatible batch is named
    assert cam.project(p[0]).shape == (3, 2)
    two = cam.project(jnp.stack([p, 2 * p]))  # points (2, 3, 3) against cameras (3,)
    np.testing.assert_allclose(np.asarray(two), np.stack([np.asarray(direct)] * 2), rtol=1e-14)
    assert cam.zoomed(jnp.asarray([1.0, 2.0, 3.0])).fx.tolist() == [500.0, 1200.0, 2100.0]
    with pytest.raises(ValueError, match="points"):
        cam.project(jnp.zeros((2, 3)))


def test_gradients_against_finite_differences():
    p0 = jnp.asarray([0.2, -0.1, 1.3])
    rv0 = jnp.asarray([0.03, -0.02, 0.05])
    uv0 = jnp.asarray([100.0, 500.0])

    def f(intr, p, rv):
        cam = PinholeCamera(*intr, width=800, height=600)
        H = rotation_homography(lie.SO3.exp(rv), lie.SO3.identity(), cam, cam.zoomed(1.1))
        return (
            jnp.sum(cam.project(p) * jnp.asarray([1.0, 0.7]))
            + jnp.sum(apply_homography(H, uv0) ** 2) * 1e-3
        )

    args = (jnp.asarray(INTR), p0, rv0)
    grads = lie.compilation.kernel(jax.grad(f, argnums=(0, 1, 2)))(*args)
    f = lie.compilation.kernel(f)
    for i, g in enumerate(grads):
        assert np.isfinite(np.asarray(g)).all()
        num = np.zeros(args[i].shape)
        for j in range(args[i].shape[0]):
            e = np.zeros(args[i].shape)
            h = 1e-6 * max(1.0, abs(float(args[i][j])))
            e[j] = h
            plus = [a + e if k == i else a for k, a in enumerate(args)]
            minus = [a - e if k == i else a for k, a in enumerate(args)]
            num[j] = (float(f(*plus)) - float(f(*minus))) / (2 * h)
        np.testing.assert_allclose(np.asarray(g), num, rtol=1e-5, atol=1e-6)


def test_refusals():
    with pytest.raises(ValueError, match="`width`"):
        PinholeCamera(1.0, 1.0, 0.0, 0.0, width=0, height=2)
    with pytest.raises(ValueError, match="`height`"):
        PinholeCamera(1.0, 1.0, 0.0, 0.0, width=2, height=2.5)
    with pytest.raises(ValueError, match="`fx`"):
        PinholeCamera(-1.0, 1.0, 0.0, 0.0, width=2, height=2)
    with pytest.raises(ValueError, match="`cy`"):
        PinholeCamera(1.0, 1.0, 0.0, np.nan, width=2, height=2)
    K = _k_np()
    for i, j, value in [(1, 0, 0.5), (2, 0, 0.1), (2, 1, 0.1), (2, 2, 2.0)]:
        bad = K.copy()
        bad[i, j] = value
        with pytest.raises(ValueError, match="`K`"):
            PinholeCamera.from_matrix(bad, width=800, height=600)
    with pytest.raises(ValueError, match="`K`"):
        PinholeCamera.from_matrix(np.eye(4), width=800, height=600)
    with pytest.raises(ValueError, match="`zoom`"):
        _camera(np.float64).zoomed(0.0)
    with pytest.raises(TypeError, match="R_from"):
        rotation_homography(np.eye(3), lie.SO3.identity(), _camera(np.float64))
    # under jit a bad matrix gives NaN for that camera only
    Ks = np.stack([K, K])
    Ks[1, 2, 2] = 2.0
    out = lie.compilation.jit(
        lambda k: PinholeCamera.from_matrix(k, width=800, height=600).project(
            jnp.asarray([0.0, 0.0, 1.0])
        )
    )(Ks)
    assert np.isfinite(np.asarray(out[0])).all() and np.isnan(np.asarray(out[1])).all()
    cam = _camera(np.float64)
    # a half turn puts the image behind the target camera: NaN, not a mirrored pixel
    half_turn = rotation_homography(
        lie.SO3.exp(jnp.asarray([0.0, np.pi, 0.0])), lie.SO3.identity(), cam
    )
    assert np.isnan(np.asarray(apply_homography(half_turn, jnp.asarray([400.0, 300.0])))).all()
    with pytest.raises(ValueError, match="`frames`"):
        cam.check_image(np.zeros((2, 600, 801, 3), np.uint8), "frames")
    assert cam.check_image(np.zeros((2, 600, 800, 3), np.uint8)) is not None
