"""Stabilisation on SO(3) (smoothing.exponential, smoothing.stabilise): the exponential
slerp filters against float64 scipy loops (irregular and equal times, both dtypes), the
identity at τ = 0, a constant-rate path, the crop margin against a numpy reference with
the row found by a long fixed-point iteration, the crop guarantee and the jitter target on
a synthetic shaky rolling-shutter path (checked densely on every border pixel, in numpy),
gradients against finite differences, and bad input."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

import lie
import smoothing
from lie.camera import PinholeCamera

W, H = 800, 600
INTRINSICS = dict(fx=573.8534, fy=575.0448, cx=406.0101, cy=309.0112, skew=-0.6974)
FPS = 30.0


def camera(dtype=np.float64):
    k = {n: np.asarray(v, dtype) for n, v in INTRINSICS.items()}
    return PinholeCamera(**k, width=W, height=H)


def matrix(zoom=1.0):
    i = INTRINSICS
    return np.array(
        [[i["fx"] * zoom, i["skew"] * zoom, i["cx"]], [0, i["fy"] * zoom, i["cy"]], [0, 0, 1]]
    )


def to_scipy(q):
    q = np.asarray(q, np.float64)
    return Rotation.from_quat(np.concatenate([q[..., 1:], q[..., :1]], axis=-1).reshape(-1, 4))


def angle_between(a, b):
    """Angles (rad) between quaternion arrays (*, 4) (wxyz)."""
    ra, rb = to_scipy(a), to_scipy(b)
    return (ra.inv() * rb).magnitude().reshape(np.shape(a)[:-1])


# ---------------------------------------------------------------------------------------
# References: float64 loops with scipy's rotations.


def slerp_np(p, q, w):
    return p * Rotation.from_rotvec(w * (p.inv() * q).as_rotvec())


def forward_backward_np(path, alphas):
    """path: a list of scipy rotations; alphas[i]: the weight of the step i -> i + 1."""
    f = [path[0]]
    for i in range(1, len(path)):
        f.append(slerp_np(f[-1], path[i], alphas[i - 1]))
    b = [None] * len(path)
    b[-1] = f[-1]
    for i in range(len(path) - 2, -1, -1):
        b[i] = slerp_np(b[i + 1], f[i], alphas[i])
    return b


def plain_np(q, times, tau):
    path = list(to_scipy(q))
    dt = np.diff(times)
    alphas = np.ones_like(dt) if tau == 0 else 1 - np.exp(-dt / tau)
    return forward_backward_np(path, alphas)


def adaptive_np(q, times, tau, speed):
    s = plain_np(q, times, tau)
    dt = np.diff(times)
    omega = np.array(
        [(s[i].inv() * s[i + 1]).magnitude() / dt[i] if dt[i] > 0 else 0 for i in range(len(dt))]
    )
    tau_i = tau / (1 + omega / speed)
    return forward_backward_np(list(to_scipy(q)), 1 - np.exp(-dt / tau_i))


def arrays(values):
    """A tuple of float64 arrays (strongly typed: one compiled program for all calls)."""
    return tuple(jnp.asarray(np.asarray(v, np.float64)) for v in values)


def as_wxyz(rotations):
    x = np.stack([r.as_quat() for r in rotations])
    return np.concatenate([x[:, 3:], x[:, :3]], axis=-1)


def shaky(seed, frames=50, jitter_deg=1.0, pan_deg_s=10.0):
    """Per-frame rotation vectors: a slow pan about the camera's y axis plus a random walk
    of `jitter_deg` per frame and axis."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / FPS
    walk = np.cumsum(rng.normal(scale=np.deg2rad(jitter_deg), size=(frames, 3)), axis=0)
    pan = np.stack([np.zeros(frames), np.deg2rad(pan_deg_s) * t, np.zeros(frames)], axis=-1)
    return t, walk + pan


def rolling_rows(t, rotvecs, n_rows=9, readout=0.03):
    """(real_rows (F, R, 4) wxyz, rows (R,)): the path (slerp between the frames) at the
    row times t_k + (v − (H − 1)/2) · readout / H of R rows v."""
    rows = np.linspace(0, H - 1, n_rows)
    at = t[:, None] + (rows[None, :] - (H - 1) / 2) * readout / H
    rot = Slerp(t, Rotation.from_rotvec(rotvecs))(np.clip(at, t[0], t[-1]).reshape(-1))
    x = rot.as_quat().reshape(len(t), n_rows, 4)
    return np.concatenate([x[..., 3:], x[..., :3]], axis=-1), rows


def margins_np(q_rows, rows, virtual, zoom, points, steps=30):
    """The crop margin of each frame in float64: every output point's source in the real
    frame with the row rotation of the row it lands on (fixed point, `steps` steps; a row
    between two sample rows has their slerp, scipy's rotations)."""
    frames, n_rows = q_rows.shape[:2]
    K, Kz_inv = matrix(), np.linalg.inv(matrix(zoom))
    ph = np.concatenate([points, np.ones((len(points), 1))], axis=1)
    d = np.einsum("fij,jk,pk->fpi", to_scipy(virtual).as_matrix(), Kz_inv, ph)
    r = to_scipy(q_rows).as_matrix().reshape(frames, n_rows, 3, 3)
    seg = (to_scipy(q_rows[:, :-1]).inv() * to_scipy(q_rows[:, 1:])).as_rotvec()
    seg = seg.reshape(frames, n_rows - 1, 3)
    v = np.full(d.shape[:2], (H - 1) / 2)
    f = np.arange(frames)[:, None]
    for _ in range(steps):
        vc = np.clip(v, 0, H - 1)
        j = np.clip(np.searchsorted(rows, vc, side="right") - 1, 0, n_rows - 2)
        w = (vc - rows[j]) / (rows[j + 1] - rows[j])
        step = Rotation.from_rotvec((w[..., None] * seg[f, j]).reshape(-1, 3)).as_matrix()
        m = np.einsum("fpij,fpjk->fpik", r[f, j], step.reshape(*j.shape, 3, 3))
        x = np.einsum("fpji,fpj->fpi", m, d)  # R(v)ᵀ d
        uv = np.einsum("ij,fpj->fpi", K, x)
        uv = uv[..., :2] / uv[..., 2:]
        v = uv[..., 1]
    u, v = uv[..., 0], uv[..., 1]
    return np.min(np.minimum(np.minimum(u, W - 1 - u), np.minimum(v, H - 1 - v)), axis=1)


def jitter_np(q, zoom=1.0):
    """RMS second difference of the image-centre path under K_z (the data README's
    measure, from the homographies K_z R_{k+1}ᵀ R_k K_z⁻¹)."""
    K = matrix(zoom)
    m = to_scipy(q).as_matrix()
    c = np.array([W / 2, H / 2, 1.0])
    steps = []
    for a, b in itertools.pairwise(m):
        x = K @ b.T @ a @ np.linalg.inv(K) @ c
        steps.append(x[:2] / x[2] - c[:2])
    path = np.cumsum(steps, axis=0)
    return float(np.sqrt(np.mean(np.sum(np.diff(path, n=2, axis=0) ** 2, axis=1))))


def dense_border():
    u, v = np.arange(W, dtype=float), np.arange(H, dtype=float)
    return np.concatenate(
        [
            np.stack([u, np.zeros(W)], -1),
            np.stack([u, np.full(W, H - 1.0)], -1),
            np.stack([np.zeros(H), v], -1),
            np.stack([np.full(H, W - 1.0), v], -1),
        ]
    )


# ---------------------------------------------------------------------------------------
# The filters.

F_FILTER = 48


def irregular(seed=3):
    rng = np.random.default_rng(seed)
    steps = rng.uniform(0.5, 1.5, F_FILTER - 1) / FPS
    steps[5] = 0.0  # an equal time
    return np.concatenate([[0.0], np.cumsum(steps)])


@pytest.mark.parametrize("dtype, tol", [(np.float64, 1e-12), (np.float32, 3e-6)])
def test_filters_match_scipy_loops(dtype, tol):
    times = irregular()
    q = np.stack([shaky(s, F_FILTER, 3.0, 30.0)[1] for s in (0, 1)])  # (2, F, 3)
    qa = lie.SO3.exp(jnp.asarray(q, dtype))
    taus = np.array([0.1, 0.35])
    plain = smoothing.exponential_filter(qa, times, jnp.asarray(taus, dtype))
    adaptive = smoothing.adaptive_filter(qa, times, jnp.asarray(taus, dtype), speed=0.5)
    assert plain.wxyz.dtype == dtype and adaptive.wxyz.dtype == dtype
    for b in range(2):
        wxyz = np.asarray(qa.wxyz[b], np.float64)
        ref = as_wxyz(plain_np(wxyz, times, taus[b]))
        assert np.max(angle_between(plain.wxyz[b], ref)) < tol
        ref = as_wxyz(adaptive_np(wxyz, times, taus[b], 0.5))
        assert np.max(angle_between(adaptive.wxyz[b], ref)) < tol
    assert np.all(np.asarray(plain.wxyz[..., 0]) >= 0)


def test_filter_identity_at_zero_tau_and_plain_at_infinite_speed():
    times = irregular()
    q = lie.SO3.exp(jnp.asarray(np.stack([shaky(s, F_FILTER, 3.0, 30.0)[1] for s in (2, 3)])))
    out = smoothing.exponential_filter(q, times, 0.0)  # equal times too: α = 1 at τ = 0
    assert np.max(angle_between(out.wxyz, q.wxyz)) < 1e-12
    # τ → 0: an equal time (α = 0) absorbs its sample; elsewhere the identity.
    out = smoothing.exponential_filter(q, times, 1e-9)
    keep = np.diff(times, prepend=-1.0) > 0
    keep[np.flatnonzero(~keep) - 1] = False
    assert np.max(angle_between(out.wxyz, q.wxyz)[:, keep]) < 1e-12
    ada = smoothing.adaptive_filter(q, times, 0.2, speed=np.inf)
    plain = smoothing.exponential_filter(q, times, 0.2)
    assert np.max(angle_between(ada.wxyz, plain.wxyz)) < 1e-13


def test_constant_rate_path_stays_on_the_geodesic_without_lag_inside():
    """Each pass lags a constant-rate path by L = ωΔt (1 − α)/α; the backward pass leads by
    as much, so the interior is the input (to (1 − α)^k of the distance k to an end), the
    last sample lags by L(1 − (1 − α)^(F−1)), and every output lies on the geodesic."""
    frames, tau, dt = 120, 0.1, 1 / FPS
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    omega = 0.6  # rad/s
    base = Rotation.from_rotvec([0.4, 0.1, -0.2])
    angles = omega * dt * np.arange(frames)
    path = base * Rotation.from_rotvec(angles[:, None] * axis)
    x = path.as_quat()
    q = lie.SO3(wxyz=jnp.asarray(np.concatenate([x[:, 3:], x[:, :3]], axis=-1)))
    out = smoothing.exponential_filter(q, np.arange(frames) * dt, tau)
    rel = (base.inv() * to_scipy(out.wxyz)).as_rotvec()  # along `axis` on the geodesic
    assert np.max(np.linalg.norm(np.cross(rel, axis), axis=1)) < 1e-12
    got = rel @ axis
    alpha = 1 - np.exp(-dt / tau)
    lag = omega * dt * (1 - alpha) / alpha
    assert abs((angles[-1] - got[-1]) - lag * (1 - (1 - alpha) ** (frames - 1))) < 1e-12
    inside = slice(40, frames - 40)  # 40 frames = 13 τ from either end
    assert np.max(np.abs(got[inside] - angles[inside])) < lag * (1 - alpha) ** 40 * 3


def test_adaptive_follows_pans_and_smooths_when_still():
    """A still, jittery camera, then a fast pan: the adaptive filter keeps (nearly) the
    plain filter's smoothing while still and lags the pan less."""
    rng = np.random.default_rng(4)
    t = np.arange(F_FILTER) / FPS
    pan = np.where(t > 0.8, 1.5 * (t - 0.8), 0.0)  # 1.5 rad/s from t = 0.8 s
    truth = np.stack([np.zeros(F_FILTER), pan, np.zeros(F_FILTER)], -1)
    rv = truth + rng.normal(scale=np.deg2rad(0.3), size=(2, F_FILTER, 3))
    q = lie.SO3.exp(jnp.asarray(rv))
    plain = smoothing.exponential_filter(q, t, 0.3)
    ada = smoothing.adaptive_filter(q, t, 0.3, speed=0.25)
    truth_q = np.asarray(lie.SO3.exp(jnp.asarray(truth)).wxyz)
    for b in range(2):
        err_plain = angle_between(plain.wxyz[b], truth_q)
        err_ada = angle_between(ada.wxyz[b], truth_q)
        moving = t > 0.8
        assert np.max(err_ada[moving]) < 0.5 * np.max(err_plain[moving])
        still = t < 0.5
        rms_ada = np.sqrt(np.mean(err_ada[still] ** 2))
        assert rms_ada < 1.5 * np.sqrt(np.mean(err_plain[still] ** 2))


def test_filter_derivatives_match_finite_differences():
    """Directional derivatives (forward mode) of the adaptive filter (which runs the plain
    one first) in the rotations, τ and ω_ref, against central differences; finite at τ = 0
    (the identity map)."""
    times = irregular()
    _, rv = shaky(5, F_FILTER, 2.0, 20.0)
    weights = jnp.asarray(np.random.default_rng(6).normal(size=(F_FILTER, 4)))

    def loss(x):  # x = (rotation vectors (F, 3), τ, ω_ref); the plain filter is its first pass
        q = lie.SO3.exp(x[0])
        return jnp.sum(weights * smoothing.adaptive_filter(q, times, x[1], speed=x[2]).wxyz)

    jvp = jax.jit(lambda x, d: jax.jvp(loss, (x,), (d,)))
    x = (rv, 0.2, 0.4)
    e = np.zeros(rv.shape)
    e[7, 1] = 1.0
    zero = np.zeros(rv.shape)
    h = 1e-6
    for d in [(e, 0.0, 0.0), (zero, 1.0, 0.0), (zero, 0.0, 1.0)]:
        _, want = jvp(arrays(x), arrays(d))  # one compiled program for every call
        up = jvp(arrays(a + h * b for a, b in zip(x, d)), arrays(d))[0]
        dn = jvp(arrays(a - h * b for a, b in zip(x, d)), arrays(d))[0]
        fd = float(up - dn) / (2 * h)
        assert abs(float(want) - fd) < 1e-6 * max(1, abs(fd))
    assert np.isfinite(float(jvp(arrays((rv, 0.0, 0.4)), arrays((e, 1.0, 1.0)))[1]))


# ---------------------------------------------------------------------------------------
# The crop margin and the constrained path.


@pytest.fixture(scope="module")
def scene():
    t, rv = shaky(7)
    q_rows, rows = rolling_rows(t, rv)
    return t, q_rows, rows


@pytest.mark.parametrize("dtype, tol", [(np.float64, 1e-4), (np.float32, 5e-2)])
def test_crop_margin_matches_numpy(scene, dtype, tol):
    t, q_rows, rows = scene
    virtual = np.asarray(smoothing.exponential_filter(lie.SO3(wxyz=q_rows[:, 4]), t, 0.2).wxyz)
    zoom = 1.15
    got = smoothing.crop_margin(
        lie.SO3(wxyz=jnp.asarray(q_rows, dtype)),
        rows,
        lie.SO3(wxyz=jnp.asarray(virtual, dtype)),
        camera(dtype),
        jnp.asarray(zoom, dtype),
        border=16,
    )
    s = np.arange(16) / 16
    pts = np.concatenate(
        [
            np.stack([s * (W - 1), np.zeros(16)], -1),
            np.stack([np.full(16, W - 1.0), s * (H - 1)], -1),
            np.stack([(1 - s) * (W - 1), np.full(16, H - 1.0)], -1),
            np.stack([np.zeros(16), (1 - s) * (H - 1)], -1),
        ]
    )
    ref = margins_np(q_rows, rows, virtual, zoom, pts)
    assert got.dtype == dtype
    assert np.max(np.abs(np.asarray(got, np.float64) - ref)) < tol  # px
    assert np.any(ref < 0) and np.any(ref > 0)  # both sides of the constraint are tested
    fits = smoothing.crop_fits(
        lie.SO3(wxyz=q_rows), rows, lie.SO3(wxyz=virtual), camera(), zoom, border=16
    )
    assert np.array_equal(np.asarray(fits), ref >= 0)


def test_crop_margin_derivatives(scene):
    """Forward-mode derivatives of a frame's margin in the zoom and fx against central
    differences."""
    _, q_rows, rows = scene
    virtual = lie.SO3(wxyz=jnp.asarray(q_rows[:, 4]))

    def margin(x):
        zoom, fx = x
        cam = PinholeCamera(fx, 575.0448, 406.0101, 309.0112, -0.6974, width=W, height=H)
        return smoothing.crop_margin(lie.SO3(wxyz=q_rows), rows, virtual, cam, zoom)[10]

    jvp = jax.jit(lambda x, d: jax.jvp(margin, (x,), (d,)))
    x = (1.1, 573.8534)
    for d, h in [((1.0, 0.0), 1e-6), ((0.0, 1.0), 1e-4)]:
        _, want = jvp(arrays(x), arrays(d))
        up = jvp(arrays(a + h * b for a, b in zip(x, d)), arrays(d))[0]
        dn = jvp(arrays(a - h * b for a, b in zip(x, d)), arrays(d))[0]
        fd = float(up - dn) / (2 * h)
        assert np.isfinite(float(want)) and abs(float(want) - fd) < 1e-5 * max(1.0, abs(fd))


@pytest.mark.parametrize(
    "method, strength, dtype, zoom",
    [
        ("plain", {"tau": 0.3}, np.float64, None),
        ("gaussian", {"sigma": 0.2}, np.float64, None),
        ("adaptive", {"tau": 0.3}, np.float32, 1.1),  # two trajectories, a fixed zoom
    ],
)
def test_stabilised_crop_fits_every_frame_and_cuts_jitter(scene, method, strength, dtype, zoom):
    """Every border pixel of every output frame has a source (checked densely in numpy),
    the zoom is at most 1.2 and the jitter is at most 0.3× the input's. The plain filter
    at the zoom cap and the adaptive one at a fixed zoom of 1.1 are pulled by the crop
    constraint."""
    t, q_rows, rows = scene
    q = q_rows[None]
    if zoom is not None:  # and a second, shakier trajectory
        q = np.stack([q_rows, rolling_rows(*shaky(8, jitter_deg=1.5))[0]])
    q = q.astype(dtype)
    res = smoothing.stabilise(
        lie.SO3(wxyz=jnp.asarray(q)), rows, t, camera(dtype), method=method, zoom=zoom, **strength
    )
    assert res.virtual.wxyz.shape == (*q.shape[:2], 4) and res.virtual.wxyz.dtype == dtype
    assert bool(np.all(np.asarray(res.fits)))
    assert float(np.min(res.margin)) >= 0.5 - 1e-4  # the default margin, on the samples
    for b in range(len(q)):
        z = float(res.zoom[b])
        assert 1.0 <= z <= 1.2 + 1e-6 and (zoom is None or z == pytest.approx(zoom))
        virtual = np.asarray(res.virtual.wxyz[b], np.float64)
        real = q[b].astype(np.float64)
        dense = margins_np(real, rows, virtual, z, dense_border(), steps=6)
        assert np.min(dense) >= 0.0, (method, b, np.min(dense))
        j_real, j_out = jitter_np(real[:, 4]), jitter_np(virtual, z)
        assert j_out <= 0.3 * j_real, (method, b, j_out, j_real)
        unit = virtual / np.linalg.norm(virtual, axis=-1, keepdims=True)
        j_lib = float(smoothing.path_jitter(lie.SO3(wxyz=jnp.asarray(unit)), camera(), z))
        assert abs(j_lib - j_out) < 1e-9 * j_real
        pull = np.asarray(res.pull[b], np.float64)
        expect = angle_between(virtual, np.asarray(res.smoothed.wxyz[b], np.float64))
        assert np.max(np.abs(pull - expect)) < (1e-7 if dtype == np.float64 else 1e-3)
        if method != "gaussian":  # these are pulled by the constraint
            assert np.max(pull) > 1e-3
    if method == "plain":
        assert float(res.zoom[0]) == pytest.approx(1.2)


# ---------------------------------------------------------------------------------------
# Bad input.


def test_bad_input_names_the_argument(scene):
    t, q_rows, rows = scene
    real = lie.SO3(wxyz=q_rows)
    cam = camera()
    with pytest.raises(ValueError, match="`tau`"):
        smoothing.exponential_filter(real[:, 0], t, -1.0)
    with pytest.raises(ValueError, match="`tau`"):
        smoothing.exponential_filter(real[:, 0], t, np.nan)
    with pytest.raises(ValueError, match="`speed`"):
        smoothing.adaptive_filter(real[:, 0], t, 0.1, speed=0.0)
    with pytest.raises(ValueError, match="`times`"):
        smoothing.exponential_filter(real[:, 0], t[::-1], 0.1)
    with pytest.raises(ValueError, match="`times`"):
        smoothing.exponential_filter(real[:, 0], t[:-1], 0.1)
    with pytest.raises(ValueError, match="`rotations`"):
        smoothing.exponential_filter(q_rows, t, 0.1)
    with pytest.raises(ValueError, match="`method`"):
        smoothing.stabilise(real, rows, t, cam, method="gyroflow", tau=0.1)
    with pytest.raises(ValueError, match="`sigma`"):
        smoothing.stabilise(real, rows, t, cam, method="gaussian", tau=0.1)
    with pytest.raises(ValueError, match="`tau`"):
        smoothing.stabilise(real, rows, t, cam, method="plain")
    with pytest.raises(ValueError, match="`sigma`"):
        smoothing.stabilise(real, rows, t, cam, method="gaussian", sigma=-0.1)
    with pytest.raises(ValueError, match="`zoom`"):
        smoothing.stabilise(real, rows, t, cam, tau=0.1, zoom=0.9)
    with pytest.raises(ValueError, match="`max_zoom`"):
        smoothing.stabilise(real, rows, t, cam, tau=0.1, max_zoom=np.inf)
    with pytest.raises(ValueError, match="`rows`"):
        smoothing.stabilise(real, rows[::-1], t, cam, tau=0.1)
    with pytest.raises(ValueError, match="`rows`"):
        smoothing.stabilise(real, rows + 1.0, t, cam, tau=0.1)
    with pytest.raises(ValueError, match="`camera`"):
        smoothing.stabilise(real, rows, t, np.eye(3), tau=0.1)
    with pytest.raises(ValueError, match="`virtual`"):
        smoothing.crop_margin(real, rows, real[:-1, 0], cam)
    with pytest.raises(ValueError, match="`iterations`"):
        smoothing.stabilise(real, rows, t, cam, tau=0.1, iterations=-1)


def test_traced_bad_tau_gives_nan_in_that_trajectory_only():
    times = irregular()
    q = lie.SO3.exp(jnp.asarray(np.stack([shaky(s, F_FILTER)[1] for s in (0, 1)])))
    out = jax.jit(lambda tau: smoothing.exponential_filter(q, times, tau).wxyz)(
        jnp.asarray([0.1, -1.0])
    )
    assert np.all(np.isfinite(np.asarray(out[0]))) and np.all(np.isnan(np.asarray(out[1])))
