"""Time-aware smoothing, smooth(traj, times=, sigma=): numpy loop references (irregular
times, gaps, equal times, every edge mode and method, float32 and float64), epoch-scale
times, exact ns stamps, jit/grad, and bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mean_references import angle_np, barycentre_np, chordal_np, irls_np, random_walk

import lie
import smoothing
from lie.io import Trajectory

T = 40
SIGMA = 0.15
GAP_STEPS = 5.0


def irregular_times(seed=0):
    """(T,) seconds: steps 0.05–0.15 s, two equal times, a gap of 2 s and an isolated
    sample (gaps on both sides of index 25)."""
    rng = np.random.default_rng(seed)
    steps = rng.uniform(0.05, 0.15, T - 1)
    steps[7] = 0.0  # equal times
    steps[14] = 2.0  # a dropout: windows do not cross it
    steps[24] = steps[25] = 1.5  # sample 25 alone between two gaps
    return np.concatenate([[0.0], np.cumsum(steps)])


def poses(seed=1, dtype=np.float64):
    q, _ = random_walk(seed, (), T, step=0.05, noise=0.02)
    t = np.cumsum(np.random.default_rng(seed).normal(size=(T, 3)), axis=0)
    return lie.SE3(lie.SO3(wxyz=jnp.asarray(q, dtype)), jnp.asarray(t, dtype)), q, t


def windows_np(times, sigma, radius, max_gap, mode):
    """The loop definition of the time-aware windows: for each sample i the (indices,
    weights) of its window, with the samples beyond the ends (times continuing at the mean
    step, or periodically) mapped to the indices whose values they repeat."""
    t = np.asarray(times, np.float64)
    n = len(t)
    step = (t[-1] - t[0]) / (n - 1)
    # The extended sequence: (time, index of the value, real?) in time order.
    m = int(np.ceil(radius / step)) + 2 if step > 0 else 0
    ext = [(t[j], j, True) for j in range(n)]
    if mode == "nearest":
        before = [(t[0] - k * step, 0, False) for k in range(m, 0, -1)]
        after = [(t[-1] + k * step, n - 1, False) for k in range(1, m + 1)]
        ext = before + ext + after
    elif mode == "wrap":
        period = t[-1] - t[0] + step
        before = [(t[j] - period, j, False) for j in range(n)]
        after = [(t[j] + period, j, False) for j in range(n)]
        ext = before + ext + after
    tau = np.array([e[0] for e in ext])
    cut = np.concatenate([[True], np.diff(tau) > max_gap])
    seg = np.cumsum(cut)
    offset = ext.index((t[0], 0, True))
    out = []
    for i in range(n):
        c = offset + i
        same = seg == seg[c]
        reach = radius
        if mode == "shrink":  # the distance to the segment's nearer end
            members = np.flatnonzero(same)
            reach = min(radius, tau[c] - tau[members[0]], tau[members[-1]] - tau[c])
        idx, w = [], []
        for j in np.flatnonzero(same):
            d = tau[j] - tau[c]
            if abs(d) <= reach:
                idx.append(ext[j][1])
                w.append(np.exp(-(d * d) / (2 * sigma**2)) if sigma > 0 else float(d == 0))
        out.append((np.array(idx), np.array(w)))
    return out


def reference(q, t, times, sigma, mode, method, radius=None, sigma_t=None):
    """(wxyz (T, 4), translation (T, 3)) by the loop definition, float64."""
    max_gap = GAP_STEPS * np.median(np.diff(times))
    wins = windows_np(times, sigma, 3 * sigma if radius is None else radius, max_gap, mode)
    wins_t = wins
    if sigma_t is not None:
        wins_t = windows_np(times, sigma_t, 3 * sigma_t, max_gap, mode)
    mean = {
        "quaternion": barycentre_np,
        "chordal": chordal_np,
        "geodesic": lambda x, w: irls_np(x, w, "l2"),
        "robust": lambda x, w: irls_np(x, w, "huber", c=0.1),
    }[method]
    qo = np.stack([mean(q[idx], w) for idx, w in wins])
    to = np.stack([(w[:, None] * t[idx]).sum(0) / w.sum() for idx, w in wins_t])
    return qo, to


def angle_err(a, b):
    """The largest rotation angle between two wxyz arrays (radians)."""
    return float(np.max(angle_np(np.asarray(a, np.float64), np.asarray(b, np.float64))))


CASES = [
    ("quaternion", "nearest", np.float64),
    ("quaternion", "shrink", np.float64),
    ("quaternion", "truncate", np.float64),
    ("quaternion", "wrap", np.float64),
    ("chordal", "shrink", np.float64),
    ("geodesic", "nearest", np.float64),
    ("robust", "truncate", np.float64),
    ("quaternion", "nearest", np.float32),
    ("chordal", "truncate", np.float32),
]


@pytest.mark.parametrize(("method", "mode", "dtype"), CASES)
def test_matches_the_loop_definition(method, mode, dtype):
    times = irregular_times()
    traj, q, t = poses(dtype=dtype)
    out = smoothing.smooth(traj, times=times, sigma=SIGMA, method=method, mode=mode)
    q_ref, t_ref = reference(q, t, times, SIGMA, mode, method)
    tol = 1e-10 if dtype == np.float64 else 2e-6
    if method in ("geodesic", "robust") and dtype == np.float64:
        tol = 1e-8  # the solvers' stopping tolerance
    assert angle_err(out.rotation.wxyz, q_ref) < tol
    np.testing.assert_allclose(np.asarray(out.translation), t_ref, atol=50 * tol, rtol=tol)
    assert out.dtype == dtype


def test_gaps_equal_times_and_an_isolated_sample():
    times = irregular_times()
    traj, q, t = poses()
    out = smoothing.smooth(traj, times=times, sigma=SIGMA, mode="truncate")
    # Sample 25 has no neighbour within max_gap: it is kept.
    assert angle_err(out.rotation.wxyz[25], q[25]) < 1e-14
    np.testing.assert_allclose(np.asarray(out.translation[25]), t[25], atol=1e-12)
    # Nothing crosses the 2 s dropout after sample 14: the same as smoothing the two parts.
    first = smoothing.smooth(
        traj[:15],
        times=times[:15],
        sigma=SIGMA,
        mode="truncate",
        max_gap=GAP_STEPS * np.median(np.diff(times)),
    )
    np.testing.assert_allclose(np.asarray(out.translation[:15]), first.translation, atol=1e-12)
    # σ = 0 is no smoothing, except that samples with equal times (7 and 8) are averaged.
    still = smoothing.smooth(traj, times=times, sigma=0.0)
    keep = np.setdiff1d(np.arange(T), [7, 8])
    np.testing.assert_allclose(np.asarray(still.translation[keep]), t[keep], atol=1e-12)
    np.testing.assert_allclose(np.asarray(still.translation[7]), (t[7] + t[8]) / 2, atol=1e-12)


def test_own_sigma_for_the_translations_and_an_explicit_radius():
    times = irregular_times()
    traj, q, t = poses()
    out = smoothing.smooth(traj, times=times, sigma=(SIGMA, 0.3), mode="truncate")
    q_ref, t_ref = reference(q, t, times, SIGMA, "truncate", "quaternion", sigma_t=0.3)
    assert angle_err(out.rotation.wxyz, q_ref) < 1e-10
    np.testing.assert_allclose(np.asarray(out.translation), t_ref, atol=1e-9)
    narrow = smoothing.smooth(traj.rotation, times=times, sigma=SIGMA, radius=0.2)
    q_ref, _ = reference(q, t, times, SIGMA, "nearest", "quaternion", radius=0.2)
    assert angle_err(narrow.wxyz, q_ref) < 1e-10


def test_epoch_times_and_exact_ns_stamps_float64_and_float32():
    times = irregular_times()
    epoch = 1.7e9 + times  # the float64 the reference sees
    traj, q, t = poses()
    q_ref, t_ref = reference(q, t, epoch - epoch[0], SIGMA, "nearest", "quaternion")
    out = smoothing.smooth(traj, times=epoch, sigma=SIGMA)
    assert angle_err(out.rotation.wxyz, q_ref) < 1e-10
    np.testing.assert_allclose(np.asarray(out.translation), t_ref, atol=1e-9)
    # float32 poses with epoch times: offsets on the host, so nothing rounds to 128 s.
    traj32, _, _ = poses(dtype=np.float32)
    out32 = smoothing.smooth(traj32, times=epoch, sigma=SIGMA)
    assert angle_err(out32.rotation.wxyz, q_ref) < 2e-6
    np.testing.assert_allclose(np.asarray(out32.translation), t_ref, atol=1e-4, rtol=2e-6)
    # A Trajectory gives its exact integer ns stamps.
    ns = 1_700_000_000_000_000_000 + np.round(times * 1e9).astype(np.int64)
    tr = Trajectory(None, traj, stamps_ns=ns)
    q_ns, t_ns = reference(q, t, (ns - ns[0]) * 1e-9, SIGMA, "nearest", "quaternion")
    out_ns = smoothing.smooth(traj, times=tr, sigma=SIGMA)
    assert angle_err(out_ns.rotation.wxyz, q_ns) < 1e-10
    np.testing.assert_allclose(np.asarray(out_ns.translation), t_ns, atol=1e-9)


def test_float32_over_a_long_span_is_exact_and_a_rounding_wrap_period_is_refused():
    # 10⁶ s between two bursts of 100 Hz samples: float32 offsets alone would round to
    # 0.06 s; as two floats (hi + lo) the differences stay exact.
    # (Jittered steps: on an exact grid, taps at exactly the radius are ties that float32
    # and float64 break differently.)
    jitter = np.random.default_rng(3).uniform(0.8, 1.2, 40)
    times = np.concatenate([[0.0], np.cumsum(0.01 * jitter[1:20])])
    times = np.concatenate([times, 1e6 + np.cumsum(0.013 * jitter[20:])])
    traj, q, t = poses()
    traj32, _, _ = poses(dtype=np.float32)
    out32 = smoothing.smooth(traj32, times=times, sigma=0.02, mode="shrink")
    q_ref, t_ref = reference(q, t, times, 0.02, "shrink", "quaternion")
    assert angle_err(out32.rotation.wxyz, q_ref) < 2e-6
    np.testing.assert_allclose(np.asarray(out32.translation), t_ref, atol=1e-4, rtol=2e-6)
    # "wrap" adds the period, which float32 rounds: refused with the fix; float64 is fine.
    with pytest.raises(ValueError, match=r"`times`.*float32.*'wrap'.*jax_enable_x64"):
        smoothing.smooth(traj32, times=times, sigma=0.02, mode="wrap")
    smoothing.smooth(traj, times=times, sigma=0.02, mode="wrap")


def test_under_jit_with_traced_times_and_sigma_and_its_gradient():
    times = irregular_times()
    traj, _, _ = poses()
    max_gap = GAP_STEPS * np.median(np.diff(times))

    @jax.jit
    def f(tr, tm, s):
        return smoothing.smooth(tr, times=tm, sigma=s, half_width=8, max_gap=max_gap)

    out = f(traj, jnp.asarray(times), jnp.asarray(SIGMA))
    ref = smoothing.smooth(traj, times=times, sigma=SIGMA)
    np.testing.assert_allclose(np.asarray(out.translation), ref.translation, atol=1e-12)
    # A bad traced σ gives NaN; a good one a finite derivative equal to central differences.
    assert np.all(np.isnan(np.asarray(f(traj, jnp.asarray(times), jnp.asarray(-1.0)).translation)))

    def loss(s):
        return jnp.sum(f(traj, jnp.asarray(times), s).translation ** 2)

    g = jax.grad(loss)(jnp.asarray(SIGMA))
    eps = 1e-6
    fd = (loss(jnp.asarray(SIGMA + eps)) - loss(jnp.asarray(SIGMA - eps))) / (2 * eps)
    np.testing.assert_allclose(float(g), float(fd), rtol=1e-5)


def test_bad_input_raises_naming_the_argument():
    times = irregular_times()
    traj, _, _ = poses()
    k = smoothing.binomial_kernel(5)
    bad_times = [
        (times[::-1], "non-decreasing"),
        (np.where(np.arange(T) == 3, np.nan, times), "finite"),
        (times[:-1], "shape"),
        (np.stack([times, times]), "shape"),
    ]
    for bad, what in bad_times:
        with pytest.raises(ValueError, match=rf"`times`.*{what}"):
            smoothing.smooth(traj, times=bad, sigma=SIGMA)
    for sigma in (-0.1, np.nan, np.inf):
        with pytest.raises(ValueError, match="`sigma`"):
            smoothing.smooth(traj, times=times, sigma=sigma)
    with pytest.raises(ValueError, match="`sigma`"):
        smoothing.smooth(traj, times=times, sigma=(0.1, 0.2, 0.3))
    with pytest.raises(ValueError, match="`sigma`"):
        smoothing.smooth(traj, times=times)
    with pytest.raises(ValueError, match="`radius`"):
        smoothing.smooth(traj, times=times, sigma=SIGMA, radius=-1.0)
    with pytest.raises(ValueError, match="`max_gap`"):
        smoothing.smooth(traj, times=times, sigma=SIGMA, max_gap=0.0)
    with pytest.raises(ValueError, match="`half_width`"):
        smoothing.smooth(traj, times=times, sigma=SIGMA, half_width=-1)
    with pytest.raises(ValueError, match="either `kernel`"):
        smoothing.smooth(traj, k, times=times, sigma=SIGMA)
    with pytest.raises(ValueError, match="go with `times`"):
        smoothing.smooth(traj, k, sigma=SIGMA)
    with pytest.raises(ValueError, match=r"`half_width`.*`max_gap`"):
        jax.jit(lambda tm: smoothing.smooth(traj, times=tm, sigma=SIGMA).translation)(times)


def test_a_batch_with_shared_or_per_row_times_equals_each_row():
    times = np.stack([irregular_times(0), 1.7e9 + irregular_times(5)])
    rows = [poses(seed)[0] for seed in (1, 2)]
    batch = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), *rows)
    out = smoothing.smooth(batch, times=times, sigma=SIGMA, mode="truncate")
    shared = smoothing.smooth(batch, times=times[0], sigma=SIGMA, mode="truncate")
    for r in range(2):
        one = smoothing.smooth(rows[r], times=times[r], sigma=SIGMA, mode="truncate")
        np.testing.assert_allclose(np.asarray(out.translation[r]), one.translation, atol=1e-12)
        assert angle_err(out.rotation.wxyz[r], one.rotation.wxyz) < 1e-12
        first = smoothing.smooth(rows[r], times=times[0], sigma=SIGMA, mode="truncate")
        np.testing.assert_allclose(np.asarray(shared.translation[r]), first.translation, atol=1e-12)
