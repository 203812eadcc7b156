"""splines.calibration: gyro–camera calibration from tracks (synthetic and real frames).

The synthetic scene (kontiki's pattern): distant points seen by a rolling-shutter camera
turning on a known gyro trajectory (the truth is `integrate_gyro` of the simulated rates
with a known R_cg and bias), each point's row found by a fixed-point iteration written
here, noisy 0.5 px tracks. The real frames: the shared phone recording (skipped when
``../shared/data/phone_gyro`` is absent), KLT tracks computed once.

Both problems have the same array shapes (51 pairs × 400 tracks, 800 × 600, a similar
number of gyro rows), so they share the calibration's compiled programs.
"""

from __future__ import annotations

import common
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lie
import splines
from lie.camera import PinholeCamera

DATA = common.DATA / "phone_gyro"
KNOWN = np.array([[0.0, -1, 0], [-1, 0, 0], [0, 0, -1]])
INTRINSICS = (573.8534, 575.0448, 406.0101, 309.0112, -0.6974)
N_FRAMES, N_TRACKS = 52, 400


def _camera(dtype=jnp.float64) -> PinholeCamera:
    fx, fy, cx, cy, skew = (jnp.asarray(v, dtype) for v in INTRINSICS)
    return PinholeCamera(fx, fy, cx, cy, skew, width=800, height=600)


def _see(spline, k, t_frame, readout, d):
    """Pixels where directions d (n, 3) are seen by the rolling-shutter frame starting
    at t_frame: the fixed point v = row(π(K R(t_frame + v·readout/H)ᵀ d))."""
    v = np.full(d.shape[0], 300.0)
    for _ in range(12):  # contracts by ~0.03 per step
        r = np.asarray(spline(jnp.asarray(t_frame + v * readout / 600.0)).as_matrix())
        x = np.einsum("nji,nj->ni", r, d) @ k.T
        uv = x[:, :2] / x[:, 2:]
        v = uv[:, 1]
    return uv


def synthetic(seed=0, noise=0.5, readout=0.026, offset=0.012, n_frames=N_FRAMES):
    rng = np.random.default_rng(seed)
    r_cg = lie.SO3.from_matrix(KNOWN) @ lie.SO3.exp(jnp.array([0.02, -0.01, 0.015]))
    bias = np.array([0.01, -0.02, 0.005])
    period = 1 / 30.0
    gyro_t = np.arange(0.0, 0.3 + n_frames * period + 0.25, 1 / 412.0)
    f = rng.uniform(1, 6, (3, 3))
    phase = rng.uniform(0, 6, (3, 3))
    amp = rng.uniform(0.3, 0.7, (3, 3))
    w_cam = np.sum(amp * np.sin(2 * np.pi * f * gyro_t[:, None, None] + phase), axis=-1)
    w_gyro = w_cam @ np.asarray(r_cg.as_matrix()) + bias  # R_cgᵀ ω_cam + b, per row
    truth = splines.integrate_gyro(gyro_t, w_gyro, gyro_to_camera=r_cg, bias=bias)
    frame_t = 0.25 + period * np.arange(n_frames)  # frame clock; gyro clock = + offset
    cam = _camera()
    k = np.asarray(cam.matrix())
    k_inv = np.linalg.inv(k)
    pa = np.zeros((n_frames - 1, N_TRACKS, 2))
    pb = np.zeros_like(pa)
    mask = np.zeros(pa.shape[:2], bool)
    for p in range(n_frames - 1):
        x = np.stack([rng.uniform(5, 795, 2 * N_TRACKS), rng.uniform(5, 595, 2 * N_TRACKS),
                      np.ones(2 * N_TRACKS)], axis=-1)  # fmt: skip
        r_mid = np.asarray(truth(jnp.asarray(frame_t[p] + offset + period / 2)).as_matrix())
        d = (x @ k_inv.T) @ r_mid.T
        ua = _see(truth, k, frame_t[p] + offset, readout, d)
        ub = _see(truth, k, frame_t[p + 1] + offset, readout, d)
        ok = np.all((ua > 0) & (ua < [799, 599]) & (ub > 0) & (ub < [799, 599]), axis=-1)
        ua, ub = ua[ok][:N_TRACKS], ub[ok][:N_TRACKS]
        n = len(ua)
        pa[p, :n] = ua + noise * rng.standard_normal(ua.shape)
        pb[p, :n] = ub + noise * rng.standard_normal(ub.shape)
        mask[p, :n] = True
    return {"cam": cam, "r_cg": r_cg, "bias": bias, "gyro_t": gyro_t, "gyro_r": w_gyro,
            "frame_t": frame_t, "pa": pa, "pb": pb, "mask": mask, "readout": readout,
            "offset": offset, "truth": truth}  # fmt: skip


@pytest.fixture(scope="module")
def scene():
    return synthetic()


@pytest.fixture(scope="module")
def calibrated(scene):
    s = scene
    return splines.calibrate_gyro_camera(
        s["pa"], s["pb"], s["mask"], s["frame_t"], s["gyro_t"], s["gyro_r"], s["cam"]
    )


def test_synthetic_recovers_offset_readout_axes(scene, calibrated):
    c, s = calibrated, scene
    assert c.converged and c.iterations > 0
    assert abs(c.time_offset - s["offset"]) < 0.5e-3
    assert abs(c.readout - s["readout"]) < 0.01 * s["readout"]
    angle = float(np.degrees(lie.geodesic_distance(c.gyro_to_camera, s["r_cg"])))
    assert angle < 0.3
    np.testing.assert_allclose(c.bias, s["bias"], atol=5e-3)
    sig = [c.time_offset_sigma, c.readout_sigma, *c.gyro_to_camera_sigma, *c.bias_sigma]
    assert np.all(np.isfinite(sig)) and np.all(np.asarray(sig) > 0)
    # The errors lie within a few σ (the σ's are of the right size, not just finite).
    assert abs(c.time_offset - s["offset"]) < 5 * c.time_offset_sigma
    assert abs(c.readout - s["readout"]) < 5 * c.readout_sigma
    assert 0.4 < c.rms < 0.8  # the noise: 0.5 px per coordinate, a bit less after Cauchy


def test_levenberg_marquardt_agrees(scene, calibrated):
    """The default's Gauss–Newton and optimistix's Levenberg–Marquardt end at one point."""
    s = scene
    lm = splines.calibrate_gyro_camera(
        s["pa"], s["pb"], s["mask"], s["frame_t"], s["gyro_t"], s["gyro_r"], s["cam"],
        solver="levenberg-marquardt",
    )  # fmt: skip
    assert lm.converged
    assert abs(lm.time_offset - calibrated.time_offset) < 1e-7
    assert abs(lm.readout - calibrated.readout) < 1e-7
    assert float(lie.geodesic_distance(lm.gyro_to_camera, calibrated.gyro_to_camera)) < 1e-6
    np.testing.assert_allclose(lm.bias, calibrated.bias, atol=1e-6)


def test_exact_tracks_have_zero_transfer_error(scene):
    s = synthetic(seed=1, noise=0.0, n_frames=4)
    err = splines.transfer_errors(
        s["truth"], s["pa"], s["pb"], s["frame_t"][:-1], s["frame_t"][1:], s["cam"],
        s["readout"], s["offset"],
    )  # fmt: skip
    e = np.asarray(err)[s["mask"]]
    assert np.max(np.abs(e)) < 1e-6
    # A wrong readout or offset shows.
    err = splines.transfer_errors(
        s["truth"], s["pa"], s["pb"], s["frame_t"][:-1], s["frame_t"][1:], s["cam"],
        0.5 * s["readout"], s["offset"] + 0.003,
    )  # fmt: skip
    assert np.sqrt(np.mean(np.asarray(err)[s["mask"]] ** 2)) > 0.1


def _numpy_transfer(spline, pa, pb, ta, tb, k, readout, offset):
    """float64 numpy reference of the symmetric transfer errors (rotations from the spline)."""
    t_a = ta[:, None] + offset + pa[..., 1] * readout / 600.0
    t_b = tb[:, None] + offset + pb[..., 1] * readout / 600.0
    r_a = np.asarray(spline(jnp.asarray(t_a.reshape(-1), jnp.float64)).as_matrix(), np.float64)
    r_b = np.asarray(spline(jnp.asarray(t_b.reshape(-1), jnp.float64)).as_matrix(), np.float64)
    r_a, r_b = r_a.reshape(*pa.shape[:2], 3, 3), r_b.reshape(*pa.shape[:2], 3, 3)
    k_inv = np.linalg.inv(k)

    def h(x):
        return np.concatenate([x, np.ones((*x.shape[:-1], 1))], axis=-1)

    fwd = np.einsum("...ji,...jk,...kl,...l->...i", r_b, r_a, np.broadcast_to(k_inv, r_a.shape),
                    h(pa)) @ k.T  # fmt: skip
    bwd = np.einsum("...ji,...jk,...kl,...l->...i", r_a, r_b, np.broadcast_to(k_inv, r_a.shape),
                    h(pb)) @ k.T  # fmt: skip
    return np.stack([fwd[..., :2] / fwd[..., 2:] - pb, bwd[..., :2] / bwd[..., 2:] - pa], -2)


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_transfer_errors_against_numpy(scene, dtype):
    s = scene
    sl = slice(0, 3)
    rates = np.asarray(s["gyro_r"], dtype)
    spline = splines.integrate_gyro(s["gyro_t"], rates, gyro_to_camera=lie.SO3(wxyz=
        jnp.asarray(s["r_cg"].wxyz, dtype)), bias=np.asarray(s["bias"], dtype))  # fmt: skip
    pa, pb = s["pa"][sl], s["pb"][sl]
    ta, tb = s["frame_t"][:-1][sl], s["frame_t"][1:][sl]
    got = splines.transfer_errors(
        spline, jnp.asarray(pa, dtype), jnp.asarray(pb, dtype), ta, tb, _camera(dtype),
        s["readout"], s["offset"],
    )  # fmt: skip
    assert got.dtype == dtype and got.shape == (3, N_TRACKS, 2, 2)
    want = _numpy_transfer(spline, pa, pb, ta, tb, np.asarray(_camera().matrix()),
                           s["readout"], s["offset"])  # fmt: skip
    m = s["mask"][sl]
    tol = 2e-2 if dtype == jnp.float32 else 1e-8
    np.testing.assert_allclose(np.asarray(got, np.float64)[m], want[m], atol=tol)


def test_gradients_against_finite_differences(scene):
    """d(cost)/d(offset, readout, bias, R_cg tangent) through integrate_gyro and the spline."""
    s = scene
    pa, pb = jnp.asarray(s["pa"][:2, :6]), jnp.asarray(s["pb"][:2, :6])
    ta, tb = s["frame_t"][:2], s["frame_t"][1:3]
    rows = slice(0, 60)
    gt, gr = s["gyro_t"][rows], jnp.asarray(s["gyro_r"][rows])
    cam = _camera()

    def cost(x):
        r_cg = s["r_cg"] @ lie.SO3.exp(x[2:5])
        spline = splines.integrate_gyro(gt, gr, gyro_to_camera=r_cg, bias=x[5:8])
        e = splines.transfer_errors(spline, pa, pb, ta - 0.25, tb - 0.25, cam, x[1], x[0])
        return jnp.sum(jnp.sin(e))  # not at a minimum: every gradient component matters

    x0 = jnp.array([0.01, 0.02, 0.01, -0.02, 0.005, 0.01, -0.02, 0.005])
    g = np.asarray(jax.grad(cost)(x0))
    assert np.all(np.isfinite(g))
    h = 1e-6
    fd = np.array([(float(cost(x0.at[i].add(h))) - float(cost(x0.at[i].add(-h)))) / (2 * h)
                   for i in range(8)])  # fmt: skip
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-4 * np.max(np.abs(fd)))


def test_signed_permutations():
    p = splines.signed_permutations()
    assert p.shape == (24, 3, 3)
    np.testing.assert_array_equal(p[0], np.eye(3))
    np.testing.assert_allclose(np.linalg.det(p), 1.0)
    assert len({m.tobytes() for m in p}) == 24
    assert any(np.array_equal(m, KNOWN) for m in p)


def test_track_rotations_match_the_truth():
    s = synthetic(seed=2, noise=0.0, n_frames=3, readout=0.0)  # global shutter: exact
    r = splines.track_rotations(s["pa"], s["pb"], s["mask"], s["cam"])
    t = s["frame_t"] + s["offset"]
    q = s["truth"](jnp.asarray(t))
    want = np.asarray((q[:-1].inverse() @ q[1:]).log())
    np.testing.assert_allclose(r, want, atol=1e-9)


# ---------------------------------------------------------------------------------------
# Bad input: a ValueError naming the argument.


def _args(s, **change):
    a = {"points_a": s["pa"], "points_b": s["pb"], "mask": s["mask"],
         "frame_times": s["frame_t"], "gyro_times": s["gyro_t"], "gyro_rates": s["gyro_r"],
         "camera": s["cam"]}  # fmt: skip
    a.update(change)
    return a


def test_refusals(scene):
    s = scene
    few = np.zeros_like(s["mask"])
    few[:2, :5] = True
    with pytest.raises(ValueError, match=r"`mask`.*too few tracks.*at least 20"):
        splines.calibrate_gyro_camera(**_args(s, mask=few))
    with pytest.raises(ValueError, match=r"`frame_times`.*gyro rows"):
        splines.calibrate_gyro_camera(**_args(s, frame_times=s["frame_t"] + 1.0))
    rates = s["gyro_r"].copy()
    rates[7, 1] = np.nan
    with pytest.raises(ValueError, match=r"`gyro_rates` must be finite.*row 7"):
        splines.calibrate_gyro_camera(**_args(s, gyro_rates=rates))
    pa = s["pa"].copy()
    pa[3, 4, 0] = np.inf
    with pytest.raises(ValueError, match=r"`points_a` must be finite.*\[3, 4\]"):
        splines.calibrate_gyro_camera(**_args(s, points_a=pa))
    small = PinholeCamera(*INTRINSICS[:4], INTRINSICS[4], width=640, height=480)
    with pytest.raises(ValueError, match=r"`points_.` must lie in the camera's 640 × 480 image"):
        splines.calibrate_gyro_camera(**_args(s, camera=small))
    with pytest.raises(ValueError, match=r"`solver` must be one of"):
        splines.calibrate_gyro_camera(**_args(s), solver="newton")
    with pytest.raises(ValueError, match=r"`readout_max`"):
        splines.calibrate_gyro_camera(**_args(s), readout_max=0.05)
    times = s["gyro_t"].copy()
    times[9] = times[8]
    with pytest.raises(ValueError, match=r"`gyro_times` must increase strictly.*row 9"):
        splines.calibrate_gyro_camera(**_args(s, gyro_times=times))


# ---------------------------------------------------------------------------------------
# The shared phone recording.


@pytest.fixture(scope="module")
def real_tracks():
    if not (DATA / "frames").is_dir():
        pytest.skip(f"the shared recording is not here ({DATA.name} under ../shared/data)")
    cv2 = pytest.importorskip("cv2")
    gray = [cv2.imread(str(DATA / "frames" / f"RE_frame-{k}.jpg"), cv2.IMREAD_GRAYSCALE)
            for k in range(99, 99 + N_FRAMES)]  # fmt: skip
    pa = np.full((N_FRAMES - 1, N_TRACKS, 2), np.nan)
    pb = pa.copy()
    mask = np.zeros(pa.shape[:2], bool)
    for p in range(N_FRAMES - 1):
        p1 = cv2.goodFeaturesToTrack(gray[p], N_TRACKS, 0.01, 10)
        p2, ok, _ = cv2.calcOpticalFlowPyrLK(gray[p], gray[p + 1], p1, None)
        back, ok2, _ = cv2.calcOpticalFlowPyrLK(gray[p + 1], gray[p], p2, None)
        good = (ok[:, 0] == 1) & (ok2[:, 0] == 1)
        good &= np.linalg.norm(back[:, 0] - p1[:, 0], axis=-1) < 0.5
        good &= np.all((p2[:, 0] >= 0) & (p2[:, 0] <= [799, 599]), axis=-1)
        n = int(good.sum())
        pa[p, :n], pb[p, :n], mask[p, :n] = p1[good, 0], p2[good, 0], True
    frame_t = np.loadtxt(DATA / "framestamp.txt")[98 : 98 + N_FRAMES]
    gyro = np.loadtxt(DATA / "gyro.txt", delimiter=",")
    keep = (gyro[:, 3] > frame_t[0] - 0.3) & (gyro[:, 3] < frame_t[-1] + 0.3)
    return pa, pb, mask, frame_t, gyro[keep, 3], gyro[keep, :3]


def test_real_frames_from_every_start_find_the_source_mapping(real_tracks):
    """Started from the identity and from each of the 24 signed permutations, the
    calibration refines from the start or from the per-pair Procrustes fit, whichever has
    the lower robust cost; every such chosen start lies nearest to the source's hand-set
    mapping, and the refinement from each distinct chosen start (the refinement depends
    on nothing else) ends within 1° of it."""
    known = lie.SO3.from_matrix(KNOWN)
    cam = _camera()
    chosen: list[np.ndarray] = []
    for start in [np.eye(3), *splines.signed_permutations()]:
        c0 = splines.calibrate_gyro_camera(*real_tracks, cam, initial_gyro_to_camera=start,
                                           refine=False)  # fmt: skip
        assert not c0.converged and c0.iterations == 0
        np.testing.assert_array_equal(np.round(c0.initial_gyro_to_camera), KNOWN)
        if not any(np.array_equal(c0.initial_gyro_to_camera, m) for m in chosen):
            chosen.append(c0.initial_gyro_to_camera)
    assert 1 <= len(chosen) <= 3
    for start in chosen:
        c = splines.calibrate_gyro_camera(*real_tracks, cam, initial_gyro_to_camera=start)
        assert c.converged
        assert float(np.degrees(lie.geodesic_distance(c.gyro_to_camera, known))) < 1.0
        assert abs(c.time_offset) < 0.01 and 0.0 < c.readout < 0.0334
        assert np.isfinite(c.time_offset_sigma) and np.isfinite(c.readout_sigma)
