"""select_sigma: σ by leave-one-out cross validation, against the APE of every candidate on
the embedded TUM data with added noise; no smoothing for noise-free drift; the real
ORB-SLAM estimate (../shared/data, skipped when absent) not made worse; bad input."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import DATA

import lie
import smoothing
from lie.io import Trajectory, load_tum

ROOT = Path(__file__).resolve().parents[1]
EMBEDDED = ROOT / "examples" / "data" / "freiburg1_xyz-groundtruth.txt"
SHARED = DATA
HALF_WIDTH = 120  # one compilation for every candidate's smoothing below


def noisy(truth, seed, rot_sigma, trans_sigma):
    """truth · exp(σ_R ε), translation + σ_t ε (ε standard normal per axis)."""
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    shape = (*truth.batch_shape, 3)
    eps_r = jax.random.normal(k1, shape, truth.dtype)
    eps_t = jax.random.normal(k2, shape, truth.dtype)
    return lie.SE3(
        lie.SO3(
            wxyz=lie.quaternion.multiply(truth.rotation.wxyz, lie.quaternion.exp(rot_sigma * eps_r))
        ),
        truth.translation + trans_sigma * eps_t,
    )


def ape(est, truth):
    """(rotation RMSE rad, translation RMSE) pose by pose (no alignment: same frame)."""
    q = lie.quaternion.relative(est.rotation.wxyz, truth.rotation.wxyz)
    rot = np.asarray(lie.quaternion.angle(q), np.float64)
    d = np.asarray(est.translation - truth.translation, np.float64)
    return np.sqrt(np.mean(rot**2)), np.sqrt(np.mean(np.sum(d**2, -1)))


@pytest.fixture(scope="module")
def embedded():
    return load_tum(EMBEDDED)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_noisy_embedded_data_gets_the_sigma_of_the_smallest_ape(embedded, dtype):
    truth = lie.SE3(
        lie.SO3(wxyz=embedded.poses.rotation.wxyz.astype(dtype)),
        embedded.poses.translation.astype(dtype),
    )
    est = noisy(truth, 0, np.deg2rad(1.0), 0.01)
    sel = smoothing.select_sigma(est, embedded)
    assert sel.candidates[0] == 0.0 and sel.cv_translation is not None
    apes = np.array(
        [
            ape(smoothing.smooth(est, times=embedded, sigma=float(s), half_width=HALF_WIDTH), truth)
            for s in sel.candidates
        ]
    )
    best = np.argmin(apes, axis=0)
    chosen = [list(sel.candidates).index(s) for s in sel.sigma]
    for part in (0, 1):  # rotation, translation
        assert apes[chosen[part], part] <= 1.1 * apes[best[part], part], (sel, apes)
        assert abs(chosen[part] - best[part]) <= 1, (sel, apes)  # one grid step: ×√2
    # It helps: the APE falls by more than half against the noisy input.
    assert np.all(apes[chosen, [0, 1]] < 0.5 * apes[0])
    # The noise estimate is the noise: √3 σ per sample.
    np.testing.assert_allclose(sel.noise_rotation, np.sqrt(3) * np.deg2rad(1.0), rtol=0.1)
    np.testing.assert_allclose(sel.noise_translation, np.sqrt(3) * 0.01, rtol=0.1)
    assert "chosen" in str(sel)


def test_noise_free_drift_is_left_alone(embedded):
    t = embedded.timestamps - embedded.timestamps[0]
    w = np.stack([np.sin(0.7 * t), np.cos(0.3 * t), 0.5 * np.sin(1.1 * t)], -1)
    drift = 0.02 * np.stack([t, np.sin(0.2 * t), 0 * t], -1)
    rot = lie.SO3.exp(jnp.asarray(w)) @ lie.SO3.exp(jnp.asarray(drift))
    pos = np.stack([np.sin(0.5 * t), np.cos(0.4 * t), 0.1 * t], -1) + 0.01 * t[:, None]
    sel = smoothing.select_sigma(lie.SE3(rot, jnp.asarray(pos)), embedded.timestamps)
    assert sel.sigma == (0.0, 0.0), sel
    # An SO3 trajectory: one σ, no translation curve.
    sel_r = smoothing.select_sigma(rot, embedded.timestamps, candidates=[0.01, 0.02])
    assert sel_r.sigma == 0.0 and sel_r.sigma_translation is None
    assert list(sel_r.candidates) == [0.0, 0.01, 0.02]


@pytest.mark.skipif(not (SHARED / "fr2_desk_ORB.txt").exists(), reason="../shared/data absent")
def test_drift_dominated_slam_estimate_is_not_made_worse():
    from lie.metrics import ape as evo_ape

    ref = load_tum(SHARED / "fr2_desk_groundtruth.txt")
    est = load_tum(SHARED / "fr2_desk_ORB.txt")
    sel = smoothing.select_sigma(est)
    out = smoothing.smooth(est.poses, times=est, sigma=sel.sigma)
    smoothed = Trajectory(est.timestamps, out, stamps_ns=est.stamps_ns)
    for relation in ("translation", "rotation_angle"):
        before = evo_ape(ref, est, relation=relation, align="se3").stats.rmse
        after = evo_ape(ref, smoothed, relation=relation, align="se3").stats.rmse
        assert after <= 1.01 * before, (relation, before, after, sel)


def test_bad_input_raises_naming_the_argument(embedded):
    poses = embedded.poses[:50]
    times = embedded.timestamps[:50]
    with pytest.raises(ValueError, match="`times`"):
        smoothing.select_sigma(poses)
    with pytest.raises(ValueError, match="`times`"):
        smoothing.select_sigma(embedded, embedded.timestamps)
    with pytest.raises(ValueError, match="`times`"):
        smoothing.select_sigma(poses, times[:-1])
    with pytest.raises(ValueError, match="`times`"):
        smoothing.select_sigma(poses, times[::-1])
    with pytest.raises(ValueError, match="`candidates`"):
        smoothing.select_sigma(poses, times, candidates=[-0.1])
    with pytest.raises(ValueError, match="`max_gap`"):
        smoothing.select_sigma(poses, times, max_gap=0.0)
    with pytest.raises(ValueError, match="`method`"):
        smoothing.select_sigma(poses, times, method="median")
    with pytest.raises(ValueError, match="`trajectory`"):
        smoothing.select_sigma(np.zeros((50, 4)), times)
    nan_pose = lie.SE3(poses.rotation, poses.translation.at[7, 1].set(np.nan))
    with pytest.raises(ValueError, match=r"`trajectory`.*translation at index \(7,\)"):
        smoothing.select_sigma(nan_pose, times)
    with pytest.raises(ValueError, match=r"`trajectory`.*concrete"):
        jax.jit(lambda p: smoothing.select_sigma(p, times).sigma_rotation)(poses)
