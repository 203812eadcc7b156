"""Windows in seconds on regular grids, and the edge cases of σ = 0 and of `select_sigma`.

On a regular grid the default radius 3σ of σ = k steps is a whole number of steps, so the
time difference to the window's last tap rounds either side of the radius. The window
must not depend on that last bit: every interior window has the same taps and a unit
spike the same response everywhere (the sampled Gaussian), whatever the rate, the time
origin (epoch seconds), the times' dtype and the poses' dtype. σ = 0 with equal times
averages them (no weight for the samples beyond the ends); `select_sigma` uses the median
of the positive steps and refuses what it cannot score.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mean_references import angle_np, random_walk

import lie
import smoothing

T = 128
CENTRES = np.arange(48, 80)  # 2h ≤ c ≤ T − 1 − 2h for h = 24 (σ = 8 steps)
STEPS = (1, 2, 4, 8)  # σ in steps: the default candidates of select_sigma include them


def spikes(dtype):
    """SE3 of batch (len(CENTRES), T): identity rotations, a unit x-translation at the
    row's centre."""
    tr = np.zeros((len(CENTRES), T, 3))
    tr[np.arange(len(CENTRES)), CENTRES, 0] = 1.0
    rot = lie.SO3.identity((len(CENTRES), T), dtype=dtype)
    return lie.SE3(rot, jnp.asarray(tr, dtype))


def gaussian_response(s):
    """The sampled Gaussian of σ = s steps over |k| ≤ 3s, normalised: (6s + 1,)."""
    k = np.arange(-3 * s, 3 * s + 1, dtype=np.float64)
    w = np.exp(-0.5 * (k / s) ** 2)
    return w / w.sum()


GRIDS = [
    # rate (Hz), time origin (s), times dtype, poses dtype, tolerance (of the peak)
    (100.0, 0.0, np.float64, np.float64, 1e-12),
    (30.0, 0.0, np.float64, np.float64, 1e-12),
    (412.0, 0.0, np.float64, np.float64, 1e-12),
    (100.0, 1.7e9, np.float64, np.float64, 1e-4),  # epoch times round to 2.4e-7 s
    (412.0, 1.7e9, np.float64, np.float64, 5e-4),
    (30.0, 1.7e9, np.float64, np.float32, 1e-4),
    (100.0, 0.0, np.float32, np.float32, 1e-5),  # float32 offsets, float32 poses
    (412.0, 0.0, np.float32, np.float64, 1e-5),
]


@pytest.mark.parametrize(("rate", "origin", "t_dtype", "dtype", "tol"), GRIDS)
def test_every_interior_window_of_a_regular_grid_has_the_same_taps(
    rate, origin, t_dtype, dtype, tol
):
    step = 1.0 / rate
    times = (origin + np.arange(T) * step).astype(t_dtype)
    traj = spikes(dtype)
    for s in STEPS:
        # One program for every σ: h = 24 is σ = 8 steps' own half width (the default
        # half width of σ = 2 steps is in the test below).
        out = smoothing.smooth(traj, times=times, sigma=s * step, half_width=24)
        x = np.asarray(out.translation[..., 0], np.float64)
        taps = np.count_nonzero(x > 0, axis=-1)
        assert np.all(taps == 6 * s + 1), (s, np.unique(taps))
        ref = gaussian_response(s)
        for row, c in enumerate(CENTRES):
            got = x[row, c - 3 * s : c + 3 * s + 1]
            np.testing.assert_allclose(got, ref, rtol=0, atol=tol * ref.max())


def test_traced_times_get_the_same_windows():
    # Under jit the slack is computed in the program from the traced times.
    step = 0.01
    times = jnp.asarray(np.arange(T) * step)

    @jax.jit
    def f(tr, tm):
        return smoothing.smooth(tr, times=tm, sigma=2 * step, half_width=24, max_gap=0.05)

    x = np.asarray(f(spikes(np.float64), times).translation[..., 0])
    assert np.all(np.count_nonzero(x > 0, axis=-1) == 13)
    ref = gaussian_response(2)
    for row, c in enumerate(CENTRES):
        np.testing.assert_allclose(x[row, c - 6 : c + 7], ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("mode", ["nearest", "shrink", "truncate", "wrap"])
def test_smoothing_does_not_depend_on_the_time_origin(mode):
    # The same grid from two origins rounds its differences differently; σ = 2 steps,
    # radius 6 steps, the default half width.
    q, _ = random_walk(3, (), 60, step=0.05, noise=0.02)
    tr = np.cumsum(np.random.default_rng(3).normal(size=(60, 3)), axis=0)
    traj = lie.SE3(lie.SO3(wxyz=jnp.asarray(q)), jnp.asarray(tr))
    grid = np.arange(60) * 0.01
    a = smoothing.smooth(traj, times=grid, sigma=0.02, mode=mode)
    b = smoothing.smooth(traj, times=0.37 + grid, sigma=0.02, mode=mode)
    np.testing.assert_allclose(np.asarray(a.translation), b.translation, atol=1e-9)
    assert float(np.max(angle_np(np.asarray(a.rotation.wxyz), np.asarray(b.rotation.wxyz)))) < 1e-9


def test_selection_scores_do_not_depend_on_the_time_origin():
    q, _ = random_walk(4, (), 80, step=0.05, noise=0.02)
    traj = lie.SO3(wxyz=jnp.asarray(q))
    grid = np.arange(80) * 0.01
    a = smoothing.select_sigma(traj, grid)
    b = smoothing.select_sigma(traj, 0.37 + grid)
    np.testing.assert_allclose(a.cv_rotation, b.cv_rotation, rtol=1e-9)


# ---------------------------------------------------------------------------------------
# σ = 0 and equal times.


def noisy_rotations(n, seed=0):
    rng = np.random.default_rng(seed)
    return lie.SO3.exp(jnp.asarray(rng.normal(size=(n, 3)) * 0.3))


@pytest.mark.parametrize("mode", ["nearest", "shrink", "truncate", "wrap"])
@pytest.mark.parametrize("sigma", [0.0, 0.1])
def test_all_times_equal_gives_the_mean_of_all_samples(mode, sigma):
    R = noisy_rotations(9)
    tr = jnp.asarray(np.random.default_rng(1).normal(size=(9, 3)))
    traj = lie.SE3(R, tr)
    out = smoothing.smooth(traj, times=np.full(9, 5.0), sigma=sigma, mode=mode)
    mean = smoothing.quaternion_mean(R)
    for k in range(9):
        assert float(angle_np(np.asarray(out.rotation.wxyz[k]), np.asarray(mean.wxyz))) < 1e-12
        np.testing.assert_allclose(np.asarray(out.translation[k]), np.mean(tr, 0), atol=1e-12)


@pytest.mark.parametrize("method", ["chordal", "geodesic"])
def test_all_times_equal_gives_each_methods_mean(method):
    R = noisy_rotations(9, 3)
    out = smoothing.smooth(R, times=np.zeros(9), sigma=0.0, method=method)
    mean = {"chordal": smoothing.chordal_mean, "geodesic": smoothing.geodesic_mean}[method](R)
    err = angle_np(np.asarray(out.wxyz), np.asarray(mean.wxyz)[None])
    assert float(np.max(err)) < 1e-9


@pytest.mark.parametrize("mode", ["nearest", "wrap"])  # the modes that add samples
def test_sigma_zero_averages_equal_time_groups_at_the_ends(mode):
    times = np.array([0.0, 0.0, 0.0, 0.1, 0.2, 0.3, 0.3])
    tr = jnp.asarray(np.random.default_rng(2).normal(size=(7, 3)))
    traj = lie.SE3(noisy_rotations(7, 2), tr)
    out = smoothing.smooth(traj, times=times, sigma=0.0, mode=mode)
    want = np.asarray(tr).copy()
    want[:3] = np.mean(want[:3], 0)
    want[5:] = np.mean(want[5:], 0)
    np.testing.assert_allclose(np.asarray(out.translation), want, atol=1e-12)


# ---------------------------------------------------------------------------------------
# select_sigma's edge cases.


def test_duplicated_timestamps_still_select_smoothing():
    # Every pose logged twice (same time, independent noise): the median step is 0, the
    # median positive step is the sampling period.
    n = 100
    t = np.arange(n) * 0.01
    truth = lie.SO3.exp(jnp.asarray(np.stack([np.sin(t), np.cos(2 * t), t], -1) * 0.5))
    times = np.repeat(t, 2)
    truth2 = lie.SO3(wxyz=jnp.repeat(truth.wxyz, 2, axis=0))
    eps = np.random.default_rng(5).normal(size=(2 * n, 3)) * np.deg2rad(1.0)
    est = truth2 @ lie.SO3.exp(jnp.asarray(eps))
    sel = smoothing.select_sigma(est, times)
    assert sel.sigma_rotation > 0
    assert sel.candidates.size > 1 and np.isclose(sel.candidates[1], 0.005)
    assert np.isclose(sel.max_gap, 0.05)

    def err(x):
        return float(np.sqrt(np.mean(angle_np(np.asarray(x.wxyz), np.asarray(truth2.wxyz)) ** 2)))

    smoothed = smoothing.smooth(est, times=times, sigma=sel.sigma)
    assert err(smoothed) < err(est) / 2


def test_selection_refuses_what_it_cannot_score():
    R = noisy_rotations(20)
    times = np.arange(20) * 0.1
    with pytest.raises(ValueError, match=r"`trajectory`.*3 samples"):
        smoothing.select_sigma(R[:2], times[:2])
    # Every step longer than max_gap: no sample has a neighbour to be predicted from.
    with pytest.raises(ValueError, match="`max_gap`"):
        smoothing.select_sigma(R, times, max_gap=0.05)
    # Pairs only (no sample with both neighbours within max_gap): the noise of σ = 0
    # cannot be estimated.
    pairs = np.repeat(np.arange(10) * 1.0, 2) + np.tile([0.0, 0.1], 10)
    with pytest.raises(ValueError, match="`max_gap`"):
        smoothing.select_sigma(R, pairs, max_gap=0.5)
    # All times equal: no step at all.
    with pytest.raises(ValueError, match="`times`"):
        smoothing.select_sigma(R, np.zeros(20))
