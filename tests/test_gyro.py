"""splines.integrate_gyro: gyroscope rates → camera rotations, against exact and numpy
float64 references (RK4 on quaternions), gradients against finite differences, and the
refusals that name the row."""

import itertools

import common
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import qmul_np
from scipy.spatial.transform import Rotation

import lie
import splines
from splines.gyro import read_gyro

DATA = common.DATA / "phone_gyro"
R_CG = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # the hand-set one
N = 64


def _times(n=N, seed=0, t0=4.328e6, step=1 / 412):
    """Irregular epoch-scale sample times (float64): steps of 0.8 … 1.2 × `step`."""
    rng = np.random.default_rng(seed)
    return t0 + np.concatenate([[0.0], np.cumsum(step * rng.uniform(0.8, 1.2, n - 1))])


def _rate_at(s):
    """A smooth hand-shake-like rate (rad/s) whose axis turns, at times s from the start:
    shape (*s.shape, 3)."""
    s = np.asarray(s, np.float64)[..., None]
    freq, phase = np.array([3.1, 5.3, 2.2]), np.array([0.7, 1.9, 0.3])
    return np.array([0.6, 0.9, 0.4]) * np.sin(freq * 2 * np.pi * s / 3 + phase)


def _rates(times):
    return _rate_at(times - times[0])


def _qdist(p, q):
    p, q = np.asarray(p, np.float64), np.asarray(q, np.float64)
    sign = np.where(np.sum(p * q, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    return 4.0 * np.arcsin(np.clip(np.linalg.norm(p * sign - q, axis=-1) / 2.0, 0.0, 1.0))


def _rk4_keys(times, rate_at, substeps):
    """numpy float64 RK4 of q̇ = ½ q ⊗ (0, ω(t)) from the identity, q at every time."""
    q = np.array([1.0, 0.0, 0.0, 0.0])
    out = [q]
    for a, b in itertools.pairwise(times):
        h = (b - a) / substeps
        for k in range(substeps):
            t = a + k * h

            def f(t, q):
                return 0.5 * qmul_np(q, np.concatenate([[0.0], rate_at(t)]))

            k1 = f(t, q)
            k2 = f(t + h / 2, q + h / 2 * k1)
            k3 = f(t + h / 2, q + h / 2 * k2)
            k4 = f(t + h, q + h * k3)
            q = q + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            q = q / np.linalg.norm(q)
        out.append(q)
    return np.array(out)


def _lerp_rate(times, rates):
    return lambda t: np.array([np.interp(t, times, rates[:, j]) for j in range(3)])


@pytest.mark.parametrize(
    "dtype, method", [(np.float32, "linear"), (np.float64, "linear"), (np.float64, "hold")]
)
def test_constant_rate_is_exact(dtype, method):
    times = _times()
    w_gyro = np.array([0.4, -1.1, 0.7])
    bias = np.array([0.01, -0.02, 0.03])
    rates = np.broadcast_to(w_gyro + bias, (N, 3)).astype(dtype)
    r0 = Rotation.from_rotvec([0.3, -0.2, 2.0])
    s = splines.integrate_gyro(
        times,
        rates,
        gyro_to_camera=lie.SO3.from_matrix(R_CG.astype(dtype)),
        bias=bias.astype(dtype),
        initial=lie.SO3(wxyz=jnp.asarray(np.roll(r0.as_quat(), 1), dtype)),
        method=method,
    )
    assert s.dtype == dtype
    t_eval = np.concatenate([times, 0.5 * (times[:-1] + times[1:]), times[:3] + 1e-4])
    got = np.asarray(s(t_eval).wxyz, np.float64)
    w_cam = R_CG @ w_gyro
    ref = (r0 * Rotation.from_rotvec((t_eval - times[0])[:, None] * w_cam)).as_quat()
    tol = 2e-6 if dtype == np.float32 else 1e-12
    assert _qdist(got, np.roll(ref, 1, axis=-1)).max() < tol
    rate = np.asarray(s.angular_velocity(t_eval[:5]), np.float64)
    np.testing.assert_allclose(rate, np.broadcast_to(w_cam, rate.shape), atol=50 * tol)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_varying_rate_against_rk4(dtype):
    """The linear rule integrates the linearly interpolated rate to rounding; against the
    smooth rate itself it is second order (and the held rate first order)."""
    times = _times()
    rates = _rates(times)
    rel = times - times[0]  # the reference on small times: epoch-scale t loses 1e-9 s
    ref_lin = _rk4_keys(rel, _lerp_rate(rel, rates), substeps=8)
    s = splines.integrate_gyro(times, rates.astype(dtype))
    err = _qdist(np.asarray(s.keys.wxyz, np.float64), ref_lin).max()
    assert err < (2e-6 if dtype == np.float32 else 1e-11), err
    if dtype == np.float32:
        return

    # Convergence on the smooth rate (float64): errors at the last key for steps h, h/2.
    errs = {}
    for method in ("linear", "hold"):
        e = []
        for n in (N, 2 * N - 1):  # steps h and h/2 over the same span (N: compiled above)
            tt = np.linspace(0.0, 0.63, n)
            keys = splines.integrate_gyro(tt, _rate_at(tt), method=method).keys.wxyz
            ref = _rk4_keys(tt[[0, -1]], _rate_at, substeps=600)[-1]
            e.append(_qdist(np.asarray(keys)[-1], ref))
        errs[method] = e
    lin, hold = errs["linear"], errs["hold"]
    assert 3.5 < lin[0] / lin[1] < 4.5, lin  # second order
    assert 1.7 < hold[0] / hold[1] < 2.3, hold  # first order
    assert lin[1] < hold[1] / 50


def test_gradients_match_finite_differences():
    """∂/∂bias, ∂/∂R_cg (tangent, R_cg exp(δ)) and ∂/∂(time offset) of rotated vectors."""
    times = _times(32)
    rates = _rates(times)
    t_eval = times[3] + np.array([0.0123, 0.0311, 0.05])
    v = np.array([0.3, -0.5, 0.8])
    r_cg = lie.SO3.from_matrix(R_CG)

    # Times relative to times[0]: the evaluation times are traced under jacfwd.
    times_rel = times - times[0]

    def f_rel(x):
        bias, delta, tau = x[:3], x[3:6], x[6]
        s = splines.integrate_gyro(
            times_rel, rates, gyro_to_camera=r_cg @ lie.SO3.exp(delta), bias=bias
        )
        return s.evaluate(t_eval - times[0] + tau).apply(v).reshape(-1)

    x0 = np.array([0.01, -0.02, 0.005, 0.0, 0.0, 0.0, 0.0])
    jac = np.asarray(jax.jit(jax.jacfwd(f_rel))(jnp.asarray(x0)))
    f_rel = jax.jit(f_rel)
    num = np.zeros_like(jac)
    eps = 1e-6
    for i in range(x0.size):
        dx = np.zeros_like(x0)
        dx[i] = eps
        num[:, i] = (np.asarray(f_rel(x0 + dx)) - np.asarray(f_rel(x0 - dx))) / (2 * eps)
    assert np.all(np.isfinite(jac))
    np.testing.assert_allclose(jac, num, atol=1e-8)
    assert np.abs(jac).max() > 1e-3  # the derivatives are not trivially zero


def test_jit_and_vmap_match_eager():
    times = _times(32)
    rates = _rates(times)
    t_eval = times[0] + np.array([0.01, 0.02, 0.05])

    def at(bias):
        return splines.integrate_gyro(times, rates, bias=bias).evaluate(t_eval).wxyz

    biases = jnp.asarray(np.random.default_rng(2).normal(size=(3, 3)) * 0.05)
    eager = np.stack([np.asarray(at(b)) for b in biases])
    np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(at))(biases)), eager, atol=1e-13)


def test_refusals_name_the_row():
    times = _times(16)
    rates = _rates(times)
    rep = times.copy()
    rep[5] = rep[4]
    with pytest.raises(ValueError, match=r"`times` must be strictly increasing at row 5.*repeats"):
        splines.integrate_gyro(rep, rates)
    back = times.copy()
    back[7] = back[6] - 1e-3
    with pytest.raises(ValueError, match=r"at row 7 .*goes back"):
        splines.integrate_gyro(back, rates)
    gap = times.copy()
    gap[9:] += 0.1
    with pytest.raises(ValueError, match=r"`times` has a gap at row 9"):
        splines.integrate_gyro(gap, rates)
    splines.integrate_gyro(gap, rates, max_gap=0.2)  # bridged when asked
    bad = rates.copy()
    bad[11, 1] = np.nan
    with pytest.raises(ValueError, match=r"`rates` must be finite at row 11"):
        splines.integrate_gyro(times, bad)
    with pytest.raises(ValueError, match=r"`times` must have shape \(16,\)"):
        splines.integrate_gyro(times[:-1], rates)
    with pytest.raises(ValueError, match="`rates` must have shape"):
        splines.integrate_gyro(times, rates[:, :2])
    with pytest.raises(ValueError, match="`method`"):
        splines.integrate_gyro(times, rates, method="euler")
    with pytest.raises(ValueError, match="`max_gap`"):
        splines.integrate_gyro(times, rates, max_gap=-1.0)
    with pytest.raises(ValueError, match="`gyro_to_camera`"):
        splines.integrate_gyro(times, rates, gyro_to_camera=R_CG)
    with pytest.raises(ValueError, match="`bias` must be finite"):
        splines.integrate_gyro(times, rates, bias=[0.0, np.inf, 0.0])


def test_gaps_and_bad_rates_give_nan_on_their_intervals_only():
    """gaps="nan" (concrete) and traced input: NaN inside the bad interval; relative
    rotations on either side as without it."""
    times = _times(16)
    rates = _rates(times)
    gap = times.copy()
    gap[9:] += 0.1
    s = splines.integrate_gyro(gap, rates, gaps="nan")
    inside = np.asarray(s(np.array([gap[8], 0.5 * (gap[8] + gap[9])])).wxyz)
    assert np.all(np.isnan(inside))  # NaN on [t_8, t_9)
    assert np.all(np.isfinite(np.asarray(s(np.r_[gap[[0, 4, 9, 12, 15]], gap[8] - 1e-6]).wxyz)))
    # After the gap: the same relative motion as a log that starts at the gap's end.
    after = splines.integrate_gyro(gap[9:], rates[9:])
    k = np.asarray(s.keys.wxyz)[9:]
    rel = qmul_np(k[:1] * np.array([1, -1, -1, -1]), k)
    assert _qdist(rel, np.asarray(after.keys.wxyz)).max() < 1e-12

    bad = rates.copy()
    bad[11] = np.nan

    t_rel = times - times[0]

    def traced(r):
        s = splines.integrate_gyro(t_rel, r)
        return s.evaluate(0.5 * (t_rel[:-1] + t_rel[1:])).wxyz

    out = np.asarray(jax.jit(traced)(jnp.asarray(bad)))
    nan_rows = np.where(np.isnan(out).any(axis=-1))[0]
    assert nan_rows.tolist() == [10, 11]  # the two intervals that touch row 11
    clean = np.asarray(jax.jit(traced)(jnp.asarray(rates)))
    np.testing.assert_allclose(out[:10], clean[:10], atol=1e-13)


def test_read_gyro(tmp_path):
    path = tmp_path / "gyro.txt"
    path.write_text("0.1,0.2,0.3,10.0\n0.4,0.5,0.6,10.5\n\n")
    times, rates = read_gyro(path)
    np.testing.assert_array_equal(times, [10.0, 10.5])
    np.testing.assert_array_equal(rates, [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    times, rates = read_gyro(path, columns="t,wx,wy,wz")
    np.testing.assert_array_equal(times, [0.1, 0.4])
    path.write_text("0.1,0.2,0.3,10.0\n0.4,0.5,10.5\n")
    with pytest.raises(ValueError, match="line 2"):
        read_gyro(path)
    with pytest.raises(ValueError, match="`columns`"):
        read_gyro(path, columns="x,y,z,t")


@pytest.mark.skipif(not (DATA / "gyro.txt").exists(), reason="shared data not present")
def test_shared_log_gap_is_named():
    times, rates = read_gyro(DATA / "gyro.txt")
    assert times.shape == (29466,)
    with pytest.raises(ValueError, match="gap at row 29095"):
        splines.integrate_gyro(times, rates)
