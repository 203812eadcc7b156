"""splines.RollingShutterCamera and splines.inverse_map on synthetic scenes: a camera on
a known smooth rotation (gyro-integrated), world directions seen row by row; projection
against a numpy/scipy bisection reference, rectification against the global-shutter
projection, implicit-function gradients against finite differences, inverse maps against
the projection, the middle-row guess's error against the angular rate, refusals."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.spatial.transform import Slerp as ScipySlerp

import lie
import splines
from lie.camera import PinholeCamera

T0 = 4.328e6  # epoch-scale gyro clock, as the phone's
READOUT = 0.0333
OFFSET = 0.0021
FRAME = T0 + 0.5


def _camera(dtype=np.float64, scale=1.0):
    k = np.array([573.8534, 575.0448, 406.0101, 309.0112, -0.6974]) * scale
    return PinholeCamera(
        *(np.asarray(x, dtype) for x in k), width=int(800 * scale), height=int(600 * scale)
    )


def _spline(dtype=np.float64, amplitude=1.0, seed=0):
    """A smooth hand-shake-like rotation from 412 Hz gyro rates over 1 s."""
    t = T0 + np.arange(0, 1.0, 1 / 412)
    s = t - T0
    freq, phase = np.array([3.1, 5.3, 2.2]), np.array([0.7, 1.9, 0.3])
    rates = amplitude * np.array([0.6, 0.9, 0.4]) * np.sin(2 * np.pi * freq * s[:, None] + phase)
    return splines.integrate_gyro(t, rates.astype(dtype))


def _scipy_rotations(spline):
    """scipy's Slerp through the spline's keys, as a function of the absolute time t
    given as (T0, t − T0): epoch seconds themselves resolve only 1e-9 s."""
    q = np.asarray(spline.keys.wxyz, np.float64)
    t_rel = np.asarray(spline.times) - T0 if spline.t_ref != 0 else np.asarray(spline.times)
    slerp = ScipySlerp(t_rel, Rotation.from_quat(q[:, [1, 2, 3, 0]]))
    return lambda rel: slerp(rel)


def _directions(spline, cam, n=64, seed=0, t=0.517):
    """World directions seen at random pixels by the camera at time T0 + t (global
    shutter; t relative to the spline's own clock when that has no reference time)."""
    uv = np.random.default_rng(seed).uniform([20, 20], [cam.width - 20, cam.height - 20], (n, 2))
    rays = np.array(cam.backproject(uv), np.float64)
    return _scipy_rotations(spline)(t).apply(rays), uv


def _bisection(spline, cam, frame_rel, d, readout, offset, direction="down"):
    """The row v with v = row(π(K R(t(v))ᵀ d)) by 200 bisection steps in float64 numpy;
    `frame_rel` = the frame time − T0."""
    rot = _scipy_rotations(spline)
    k = np.asarray(cam.matrix(), np.float64)
    h = cam.height

    def seen(v):
        r = v if direction == "down" else (h - 1) - v
        t = frame_rel + offset + r * readout / h
        x = rot(t).inv().apply(d) @ k.T
        return x[:, 0] / x[:, 2], x[:, 1] / x[:, 2]

    lo, hi = np.full(len(d), -0.5 * h), np.full(len(d), 1.5 * h)
    for _ in range(200):
        m = 0.5 * (lo + hi)
        g = m - seen(m)[1]
        lo, hi = np.where(g < 0, m, lo), np.where(g < 0, hi, m)
    v = 0.5 * (lo + hi)
    return np.stack([seen(v)[0], v], axis=-1)


def test_row_times_and_readout_bounds():
    cam = _camera()
    rs = splines.RollingShutterCamera(cam, READOUT, OFFSET)
    frames = T0 + np.array([0.0, 1 / 30])
    t = rs.row_times(frames)
    assert t.shape == (2, 600) and t.dtype == np.float64
    np.testing.assert_allclose(t[1, 300] - frames[1], OFFSET + 300 * READOUT / 600, atol=1e-12)
    up = splines.RollingShutterCamera(cam, READOUT, OFFSET, direction="up")
    np.testing.assert_allclose(up.row_times(frames, rows=[599.0])[:, 0] - frames, OFFSET, atol=1e-9)
    periods = T0 + np.arange(10) / 30.0
    splines.RollingShutterCamera(cam, 1 / 30 * 1.005, frame_times=periods)  # 1 % tolerance
    with pytest.raises(ValueError, match=r"`readout` .* longer than the frame period"):
        splines.RollingShutterCamera(cam, 0.04, frame_times=periods)
    for bad in (-1e-3, np.nan, np.inf):
        with pytest.raises(ValueError, match="`readout` must be finite and ≥ 0"):
            splines.RollingShutterCamera(cam, bad)
    with pytest.raises(ValueError, match="`time_offset` must be finite"):
        splines.RollingShutterCamera(cam, READOUT, np.nan)
    with pytest.raises(ValueError, match="`direction`"):
        splines.RollingShutterCamera(cam, READOUT, direction="left")
    traced = jax.jit(lambda r: splines.RollingShutterCamera(cam, r, frame_times=periods).readout)
    assert np.isnan(traced(0.05)) and traced(0.03) == pytest.approx(0.03)


@pytest.mark.parametrize(
    "dtype, direction", [(np.float64, "down"), (np.float64, "up"), (np.float32, "down")]
)
def test_projection_matches_bisection(dtype, direction):
    spline, cam = _spline(dtype), _camera(dtype)
    d, _ = _directions(spline, cam)
    rs = splines.RollingShutterCamera(cam, dtype(READOUT), dtype(OFFSET), direction=direction)
    out = rs.project(spline, FRAME, d.astype(dtype), full_output=True)
    ref = _bisection(spline, cam, FRAME - T0, d, READOUT, OFFSET, direction)
    err = np.abs(np.asarray(out.uv, np.float64) - ref).max()
    assert err < (1e-9 if dtype == np.float64 else 2e-3), err
    assert bool(np.all(out.converged)) and 1 <= int(out.num_steps) <= 5
    r = ref[:, 1] if direction == "down" else 599 - ref[:, 1]
    np.testing.assert_allclose(np.asarray(out.dt), OFFSET + r * READOUT / 600, atol=1e-7)


def test_projection_of_points_by_a_moving_camera():
    """An SE3-valued spline (rotation slerp, centre on straight lines): world points,
    x_cam = R(t)ᵀ (p − c(t)), against bisection in numpy/scipy."""
    rng = np.random.default_rng(3)
    times = np.linspace(0.0, 1.0, 11)
    rot = Rotation.from_rotvec(np.cumsum(rng.normal(scale=0.05, size=(11, 3)), axis=0))
    centres = np.cumsum(rng.normal(scale=0.3, size=(11, 3)), axis=0)
    poses = lie.SE3(lie.SO3(wxyz=jnp.asarray(np.roll(rot.as_quat(), 1, axis=-1))), centres)
    spline = splines.Slerp(times, poses, decoupled=True)
    cam = _camera()
    frame = 0.4
    c0 = np.array([np.interp(frame, times, centres[:, j]) for j in range(3)])
    uv0 = rng.uniform([50, 50], [750, 550], (16, 2))
    depth = rng.uniform(3.0, 30.0, (16, 1))
    r_frame = ScipySlerp(times, rot)(frame)
    points = c0 + r_frame.apply(np.asarray(cam.backproject(uv0)) * depth)
    rs = splines.RollingShutterCamera(cam, READOUT, OFFSET)
    uv, _ = rs.project(spline, frame, points)

    def seen(v):
        t = frame + OFFSET + v * READOUT / 600
        c = np.stack([np.interp(t, times, centres[:, j]) for j in range(3)], axis=-1)
        x = ScipySlerp(times, rot)(t).inv().apply(points - c) @ np.asarray(cam.matrix()).T
        return x[:, 0] / x[:, 2], x[:, 1] / x[:, 2]

    lo, hi = np.full(16, -300.0), np.full(16, 900.0)
    for _ in range(200):
        m = 0.5 * (lo + hi)
        g = m - seen(m)[1]
        lo, hi = np.where(g < 0, m, lo), np.where(g < 0, hi, m)
    v = 0.5 * (lo + hi)
    ref = np.stack([seen(v)[0], v], axis=-1)
    assert np.abs(np.asarray(uv) - ref).max() < 1e-9


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_rectified_points_equal_global_shutter_projection(dtype):
    spline, cam = _spline(dtype), _camera(dtype)
    d, _ = _directions(spline, cam)
    rs = splines.RollingShutterCamera(cam, dtype(READOUT), dtype(OFFSET))
    uv, _ = rs.project(spline, FRAME, d.astype(dtype))
    ref_time = FRAME + 0.011
    gs = _scipy_rotations(spline)(ref_time - T0).inv().apply(d) @ np.asarray(cam.matrix()).T
    gs = gs[:, :2] / gs[:, 2:]
    got = np.asarray(rs.rectify_points(spline, FRAME, uv, reference_time=ref_time), np.float64)
    assert np.abs(got - gs).max() < (1e-6 if dtype == np.float64 else 2e-3)
    # Per-row homographies at integer rows: K R(t_ref)ᵀ R(t(n, v)) K⁻¹ (scipy reference).
    hs = np.asarray(rs.rectifying_homographies(spline, FRAME, ref_time), np.float64)
    assert hs.shape == (600, 3, 3)
    rot, k = _scipy_rotations(spline), np.asarray(cam.matrix(), np.float64)
    rows = np.array([0, 299, 599])
    times = FRAME - T0 + OFFSET + rows * READOUT / 600
    ref = k @ (rot(ref_time - T0).inv() * rot(times)).as_matrix() @ np.linalg.inv(k)
    np.testing.assert_allclose(hs[rows], ref, rtol=1e-5 if dtype == np.float32 else 1e-10)


def test_projection_gradients_match_finite_differences():
    """Implicit-function derivatives of uv and dt with respect to readout, offset, frame
    time and the points, forward and reverse mode, against central differences (the
    spline's own derivatives in the bias and axes: tests/test_gyro.py)."""
    t = np.arange(0, 1.0, 1 / 412)  # relative gyro clock: traced frame times
    rates = 0.8 * np.sin(2 * np.pi * np.array([3.1, 5.3, 2.2]) * t[:, None] + 0.4)
    cam = _camera()
    spline = splines.integrate_gyro(t, rates)
    d, _ = _directions(spline, cam, n=4)

    def f(x):
        rs = splines.RollingShutterCamera(cam, x[0], x[1])
        uv, dt = rs.project(spline, 0.5 + x[2], d + x[None, 3:6])
        return jnp.concatenate([uv.reshape(-1), dt])

    x0 = jnp.asarray([READOUT, OFFSET, 0.0, 0.0, 0.0, 0.0])
    fwd, rev = jax.jit(lambda x: (jax.jacfwd(f)(x), jax.jacrev(f)(x)))(x0)
    fwd, rev = np.asarray(fwd), np.asarray(rev)
    f_c = jax.jit(f)
    eps = 1e-6
    num = np.stack(
        [
            (np.asarray(f_c(x0.at[i].add(eps))) - np.asarray(f_c(x0.at[i].add(-eps)))) / (2 * eps)
            for i in range(x0.size)
        ],
        axis=-1,
    )
    assert np.all(np.isfinite(fwd)) and np.abs(fwd[:8, :3]).min() > 1e-3
    scale = np.maximum(1.0, np.abs(num))
    assert np.abs((fwd - num) / scale).max() < 1e-5
    np.testing.assert_allclose(rev, fwd, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_inverse_map_matches_projection(dtype):
    """Maps to a global-shutter target and to the next frame's rolling-shutter rows."""
    spline, cam = _spline(dtype), _camera(dtype, scale=0.25)
    rs = splines.RollingShutterCamera(cam, dtype(READOUT), dtype(OFFSET))
    nxt = FRAME + 1 / 30
    targets = {"rows": rs.row_rotations(spline, nxt)}
    if dtype == np.float64:
        targets["global"] = spline(FRAME + 0.02)
    grid = np.asarray(cam.pixel_grid(np.float64))[::7, ::9].reshape(-1, 2)
    for name, target in targets.items():
        maps, info = splines.inverse_map(spline, rs, FRAME, target, full_output=True)
        assert maps.shape == (150, 200, 2) and maps.dtype == dtype, name
        rows = grid[:, 1].astype(int)
        r_t = target if target.batch_shape == () else target[rows]
        d = np.array(r_t.apply(cam.backproject(grid.astype(dtype))), np.float64)
        ref = _bisection(spline, cam, FRAME - T0, d, READOUT, OFFSET)
        got = np.asarray(maps, np.float64)[::7, ::9].reshape(-1, 2)
        err = np.abs(got - ref).max()
        # The rows' rotations are blended linearly between rows: where a gyro sample's
        # rate step (here up to 0.07 rad/s) falls inside a row (222 µs at this size),
        # the blend is off by up to ‖Δω‖ δt / 4 · f ≈ 6e-4 px.
        assert err < 1.5e-3, (name, err)
        assert float(info.residual) < 5e-3 and 1 <= int(info.num_steps) <= 5, (name, info)


def _middle_row_error(rate, cam, readout=READOUT):
    """Largest |middle-row map − iterated map| (px) over pixels with a source, for a
    constant pitch rate (the rows' motion is vertical: the guess's worst case)."""
    t = T0 + np.arange(0, 1.0, 1 / 412)  # the shapes of `_spline`: its programs again
    spline = splines.integrate_gyro(t, np.broadcast_to([rate, 0.3 * rate, 0.0], (t.size, 3)))
    rs = splines.RollingShutterCamera(cam, readout)
    frame = FRAME
    target = spline(frame + readout / 2)
    exact = np.asarray(splines.inverse_map(spline, rs, frame, target))
    guess = np.asarray(splines.inverse_map(spline, rs, frame, target, method="middle_row"))
    inside = (exact[..., 1] >= 0) & (exact[..., 1] <= cam.height - 1)
    return float(np.abs(guess - exact)[inside].max())


def test_middle_row_guess_error_grows_with_the_rate():
    cam = _camera(scale=0.25)
    errs = [_middle_row_error(r, cam) for r in (0.1, 1.0, 3.0)]
    # The guess's error is about λ²·(rows from the middle): quadratic in the rate.
    assert errs[0] < errs[1] < errs[2], errs
    assert 50 < errs[2] / errs[0] < 2000, errs


def test_frames_outside_the_log_are_refused():
    spline, cam = _spline(), _camera()
    rs = splines.RollingShutterCamera(cam, READOUT, OFFSET)
    d, _ = _directions(spline, cam, n=2)
    late = T0 + 0.99  # the rows end after the gyro log's last sample
    with pytest.raises(ValueError, match="`frame_time` leaves the rotations' time range"):
        rs.project(spline, late, d)
    with pytest.raises(ValueError, match="`frame_time`"):
        rs.row_rotations(spline, T0 - 0.01)
    with pytest.raises(ValueError, match="`source_frame_time` leaves"):
        splines.inverse_map(spline, rs, late, spline(FRAME))
    with pytest.raises(ValueError, match="`target_rotations` must have batch shape"):
        splines.inverse_map(spline, rs, FRAME, lie.SO3.identity((3,), jnp.float64))
    with pytest.raises(ValueError, match="`method`"):
        splines.inverse_map(spline, rs, FRAME, spline(FRAME), method="guess")
    # Under jit the frame time is not known: the rows outside the log are NaN.
    out = jax.jit(lambda t: rs.project(spline, t, d)[0])(jnp.float64(late))
    assert np.all(np.isnan(np.asarray(out)))
