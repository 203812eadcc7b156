"""Degenerate alignments (issue "No silent failures, second pass", class 1): coincident
positions, positions on the gravity axis and uncorrelated point sets are judged relative
to the data's magnitude in every fit (se3, sim3, Umeyama with and without scale, 4dof)
and refused on concrete input naming the argument; under jit the fit is NaN."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lie import SE3, SO3
from lie.align import align, align_umeyama
from lie.metrics import ape


def _poses(positions, dtype=np.float64, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(len(positions), 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return SE3(SO3(wxyz=jnp.asarray(q, dtype)), jnp.asarray(positions, dtype))


def _spread(n, seed=1):
    return np.random.default_rng(seed).normal(size=(n, 3))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("n", [3, 10, 100])
def test_umeyama_coincident_points_not_at_the_origin(dtype, n):
    # Rounding leaves singular values of ~1e-31 (float64): not exactly zero, still no fit.
    x = np.tile(np.array([1.0, 2.0, 3.0], dtype), (n, 1))
    y = _spread(n).astype(dtype)
    for with_scale in (False, True):
        with pytest.raises(ValueError, match="`source` points coincide"):
            align_umeyama(x, y, with_scale=with_scale)
        with pytest.raises(ValueError, match="`target` points coincide"):
            align_umeyama(y, x, with_scale=with_scale)
    # Scaled far away: the same, relative to the magnitude (1e6 · (1, 2, 3) + 1 ulp noise).
    big = (1e6 * x).astype(dtype)
    big[1] = np.nextafter(big[1], dtype(np.inf))
    with pytest.raises(ValueError, match="coincide"):
        align_umeyama(big, y, with_scale=True)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_small_real_spread_is_still_fitted(dtype):
    # A spread well above the dtype's resolution of the magnitude is a valid fit: 1e-3
    # relative in float32, 1e-9 in float64 (points at 1000 m spread over 1 µm).
    rel = 1e-3 if dtype == np.float32 else 1e-9
    rng = np.random.default_rng(2)
    centre = np.array([1000.0, -500.0, 200.0])
    local = rng.normal(size=(20, 3))
    rot = SO3.exp(jnp.array([0.3, -0.2, 0.5], jnp.float64))
    x = centre + 1000.0 * rel * local
    y = centre + 1000.0 * rel * np.asarray(rot.apply(jnp.asarray(local)))
    T, _ = align_umeyama(x.astype(dtype), y.astype(dtype))
    got = np.asarray(T.rotation.as_matrix(), np.float64)
    err = np.abs(got - np.asarray(rot.as_matrix())).max()
    assert err < (2e-2 if dtype == np.float32 else 1e-5), err


@pytest.mark.parametrize("method", ["se3", "sim3", "4dof"])
def test_align_coincident_positions_name_the_argument(method):
    pts = np.tile([1.0, 2.0, 3.0], (10, 1))
    same = _poses(pts)
    spread = _poses(_spread(10))
    with pytest.raises(ValueError, match="`estimate` positions coincide"):
        align(spread, same, method)
    with pytest.raises(ValueError, match="`reference` positions coincide"):
        align(same, spread, method)
    # The APE of identical rotations at one point is refused, not 114°.
    with pytest.raises(ValueError, match="coincide"):
        ape(same, same, align=method, relation="rotation_angle")


def test_weights_decide_which_points_count():
    x = _spread(8)
    x[:5] = [1.0, 2.0, 3.0]
    w = np.array([1.0] * 5 + [0.0] * 3)  # only the coincident points carry weight
    with pytest.raises(ValueError, match="`source` points coincide"):
        align_umeyama(x, _spread(8, seed=3), weights=w)
    align_umeyama(x, _spread(8, seed=3), weights=1.0 - w + 1.0)  # all weighted: fine


@pytest.mark.parametrize("gravity", [(0.0, 0.0, 1.0), (1.0, 2.0, -0.5)])
def test_4dof_on_the_gravity_axis(gravity):
    g = np.asarray(gravity) / np.linalg.norm(gravity)
    rng = np.random.default_rng(4)
    on_axis = np.array([0.5, -1.0, 2.0]) + np.outer(rng.normal(size=12), g)
    spread = _poses(_spread(12))
    with pytest.raises(ValueError, match="`estimate` positions lie on one line along `gravity`"):
        align(spread, _poses(on_axis), "4dof", gravity=gravity)
    with pytest.raises(ValueError, match="`reference` positions lie on one line along"):
        align(_poses(on_axis), spread, "4dof", gravity=gravity)
    # Off the axis by a real amount: a yaw is fitted.
    off = on_axis + 1e-3 * _spread(12, seed=5)
    sim = align(spread, _poses(off), "4dof", gravity=gravity)
    assert np.isfinite(np.asarray(sim.rotation.wxyz)).all()


@pytest.mark.parametrize("method", ["se3", "sim3", "4dof"])
def test_uncorrelated_positions(method):
    # Both sets spread out, but their cross-covariance is zero: every rotation fits alike.
    x = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]]) + np.array([3.0, 1.0, 2.0])
    y = np.array([[0.0, 1, 0], [0, 1, 0], [0, -1, 0], [0, -1, 0]]) + np.array([-1.0, 4.0, 0.5])
    with pytest.raises(ValueError, match="uncorrelated"):
        align(_poses(y), _poses(x), method)


def test_collinear_points_still_warn_not_raise():
    line = np.outer(np.linspace(0, 1, 10), [1.0, 2.0, 0.5]) + np.array([4.0, -2.0, 1.0])
    with pytest.warns(RuntimeWarning, match="collinear"):
        T, _ = align_umeyama(line, line + 1.0)
    np.testing.assert_allclose(T.apply(jnp.asarray(line)), line + 1.0, atol=1e-9)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_under_jit_a_degenerate_fit_is_nan(dtype):
    good_x, good_y = _spread(10).astype(dtype), _spread(10, seed=7).astype(dtype)
    same = np.tile(np.array([1.0, 2.0, 3.0], dtype), (10, 1))

    def fit(x, y):
        T, s = align_umeyama(x, y, with_scale=True)
        return T.rotation.wxyz, T.translation, s

    jitted = jax.jit(fit)
    for x, y in ((same, good_y), (good_x, same)):
        assert all(np.isnan(np.asarray(a)).all() for a in jitted(x, y))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        concrete = fit(good_x, good_y)
    for a, b in zip(jitted(good_x, good_y), concrete, strict=True):
        np.testing.assert_allclose(a, b, atol=10 * np.finfo(dtype).eps)
    on_axis = np.zeros((10, 3), dtype)
    on_axis[:, 2] = np.arange(10)
    yaw = jax.jit(lambda a, b: align(a, b, "4dof").rotation.wxyz)
    assert np.isnan(np.asarray(yaw(_poses(good_y, dtype), _poses(on_axis, dtype)))).all()
    assert np.isfinite(np.asarray(yaw(_poses(good_y, dtype), _poses(good_x, dtype)))).all()


def test_association_uses_exact_stamps_of_rows_closer_than_float64_seconds():
    from lie.align import associate
    from lie.trajectory import Trajectory

    ns = np.int64(1_700_000_000_000_000_000) + np.arange(5, dtype=np.int64) * 100
    poses = SE3.exp(jnp.asarray(np.random.default_rng(3).normal(size=(5, 6)), jnp.float64))
    ref = Trajectory(None, poses, stamps_ns=ns)
    est = Trajectory(None, poses, stamps_ns=ns)
    assert np.unique(ref.timestamps).size < 5  # float64 seconds merge some rows
    iq, ir = associate(est, ref, 1e-8)
    np.testing.assert_array_equal(iq, np.arange(5))
    np.testing.assert_array_equal(ir, np.arange(5))
