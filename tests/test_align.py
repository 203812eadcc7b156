"""Trajectory comparison: association (with time offsets), Umeyama and its variants
(SE(3), Sim(3), origin, first n, 4-DoF), the Sim3 result, offset estimation, pose errors."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import DATA, numerical_jacobian
from scipy.spatial.transform import Rotation

import lie.checks
from lie import SE3, SO3
from lie._fits import umeyama_core as _umeyama_core
from lie.align import (
    Sim3,
    align,
    align_umeyama,
    associate,
    associate_trajectories,
    estimate_offset,
    pose_errors,
)
from lie.io import Trajectory, load_tum

ROOT = Path(__file__).resolve().parents[1]
EMBEDDED = ROOT / "examples" / "data" / "freiburg1_xyz-groundtruth.txt"
SHARED = DATA
needs_shared = pytest.mark.skipif(
    not (SHARED / "fr2_desk_ORB.txt").exists(), reason="../shared/data not present"
)


def _numpy_umeyama(x, y, with_scale):
    """An independent textbook Umeyama (unweighted), float64."""
    mx, my = x.mean(0), y.mean(0)
    cov = (y - my).T @ (x - mx) / len(x)
    u, d, vt = np.linalg.svd(cov)
    s = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    r = u @ s @ vt
    c = np.trace(np.diag(d) @ s) / np.mean(np.sum((x - mx) ** 2, axis=1)) if with_scale else 1.0
    return r, my - c * r @ mx, c


def mats(poses):
    """4×4 matrices of an SE3 batch, by scipy (independent of lie, and nothing to compile)."""
    q = np.asarray(poses.rotation.wxyz, np.float64).reshape(-1, 4)
    m = np.zeros((q.shape[0], 4, 4))
    m[:, :3, :3] = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
    m[:, :3, 3] = np.asarray(poses.translation, np.float64).reshape(-1, 3)
    m[:, 3, 3] = 1.0
    return m.reshape(*poses.batch_shape, 4, 4)


def _sim_apply_numpy(sim, poses):
    """(s R R_k, s R t_k + t) with 4×4 matrices."""
    m = mats(poses)
    r = mats(SE3(sim.rotation, sim.translation))[:3, :3]
    out = m.copy()
    out[:, :3, :3] = r @ m[:, :3, :3]
    out[:, :3, 3] = float(sim.scale) * m[:, :3, 3] @ r.T + np.asarray(sim.translation)
    return out


def _random_poses(n, seed, scale=1.0):
    """Uniform rotations and normal translations, built on the host."""
    q = Rotation.random(n, random_state=seed).as_quat()[:, [3, 0, 1, 2]]
    t = scale * np.random.default_rng(seed).normal(size=(n, 3))
    return SE3(SO3(wxyz=jnp.asarray(q)), jnp.asarray(t))


# ---- association -----------------------------------------------------------------------


def test_associate_nearest_within_tolerance():
    tq = np.array([0.0, 0.011, 0.05, 0.099, 0.2, 0.2001])
    tr = np.array([0.0, 0.01, 0.1, 0.2])
    iq, ir = associate(tq, tr, max_dt=0.005)
    # 0.05 has no partner; 0.2 and 0.2001 compete for 0.2 and the closer one wins.
    np.testing.assert_array_equal(iq, [0, 1, 3, 4])
    np.testing.assert_array_equal(ir, [0, 1, 2, 3])
    with pytest.raises(ValueError, match="sorted"):
        associate(tq[::-1], tr, 0.01)


def test_associate_with_an_offset():
    rng = np.random.default_rng(0)
    tr = 1.3e9 + np.cumsum(rng.uniform(0.009, 0.011, 500))
    tq = tr[::3] - 0.2373 + rng.uniform(-1e-3, 1e-3, tr[::3].size)
    iq, ir = associate(tq, tr, 0.003, offset=0.2373)
    np.testing.assert_array_equal(iq, np.arange(tq.size))
    np.testing.assert_array_equal(ir, np.arange(0, 500, 3))
    iq0, ir0 = associate(tq, tr, 0.003)
    assert np.all(ir0 != 3 * iq0)  # without the offset every match is wrong
    for bad, msg in [
        (dict(max_dt=-1.0), "max_dt"),
        (dict(max_dt=np.nan), "max_dt"),
        (dict(max_dt=0.01, offset=np.inf), "offset"),
    ]:
        with pytest.raises(ValueError, match=msg):
            associate(tq, tr, **bad)
    with pytest.raises(ValueError, match="finite: index 1"):
        associate(np.array([0.0, np.nan, 1.0]), tr, 0.01)  # NaN slips past a diff < 0 check
    with pytest.raises(TypeError, match="traced"):
        jax.jit(lambda t: associate(t, tr, 0.01)[0])(jnp.asarray(tq))


def test_associate_trajectories():
    ref = load_tum(EMBEDDED)
    est = Trajectory(ref.timestamps[5::4] + 0.25, ref.poses[5::4])
    r, e = associate_trajectories(ref, est, 0.004, offset=-0.25)
    assert len(r) == len(e) == len(est)
    np.testing.assert_array_equal(r.stamps_ns, ref.stamps_ns[5::4])
    np.testing.assert_array_equal(e.timestamps, est.timestamps)
    assert "matched within" in r.report.history[-1] and "offset -0.25" in e.report.history[-1]
    with pytest.raises(ValueError, match="no estimate time is within"):
        associate_trajectories(ref, Trajectory(est.timestamps + 100.0, est.poses))


# ---- Umeyama ------------------------------------------------------------------------------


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


def test_umeyama_noisy_against_numpy_float32_float64_and_batched_core():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(60, 3))
    y = 0.8 * Rotation.random(random_state=2).apply(x) + 0.5 + 0.05 * rng.normal(size=x.shape)
    for with_scale in (False, True):
        r, t, c = _numpy_umeyama(x, y, with_scale)
        T, s = align_umeyama(x, y, with_scale=with_scale)
        np.testing.assert_allclose(T.rotation.as_matrix(), r, atol=1e-12)
        np.testing.assert_allclose(T.translation, t, atol=1e-12)
        np.testing.assert_allclose(s, c, atol=1e-12)
        T32, s32 = align_umeyama(x.astype(np.float32), y.astype(np.float32), with_scale=with_scale)
        assert T32.dtype == jnp.float32
        np.testing.assert_allclose(T32.rotation.as_matrix(), r, atol=2e-5)
        np.testing.assert_allclose(s32, c, atol=2e-5)
        # The numpy path of the same formula (used by the offset search), batched over 2.
        w = np.ones((2, 60))
        rb, _, sb, _ = _umeyama_core(np, np.stack([x, x]), np.stack([y, y]), w, with_scale)
        np.testing.assert_allclose(rb[1], r, atol=1e-12)
        np.testing.assert_allclose(sb[0], c, atol=1e-12)
    # Weights: zero-weight rows do not count.
    y_bad = y.copy()
    y_bad[:10] += 100.0
    w = np.r_[np.zeros(10), np.ones(50)]
    T, _ = align_umeyama(x, y_bad, weights=w)
    r, t, _ = _numpy_umeyama(x[10:], y[10:], False)
    np.testing.assert_allclose(T.rotation.as_matrix(), r, atol=1e-12)
    with pytest.raises(ValueError, match="weights"):
        align_umeyama(x, y, weights=-w)
    # Under jit a bad weight cannot raise: the fit is NaN.
    fit = jax.jit(lambda w: align_umeyama(x, y, weights=w)[0].translation)
    assert np.all(np.isnan(fit(-w))) and np.all(np.isnan(fit(0 * w)))
    assert np.all(np.isfinite(fit(w)))


def test_umeyama_degenerate_input():
    with pytest.raises(ValueError, match="at least 3"):
        align_umeyama(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="coincide"):
        align_umeyama(np.ones((5, 3)), np.ones((5, 3)))
    line = np.outer(np.linspace(0, 1, 10), [1.0, 2.0, 0.5])
    with pytest.warns(RuntimeWarning, match="collinear"):
        T, _ = align_umeyama(line, line + 1.0)
    np.testing.assert_allclose(T.apply(jnp.asarray(line)), line + 1.0, atol=1e-9)
    with pytest.raises(ValueError, match="finite"):
        align_umeyama(np.full((4, 3), np.nan), np.zeros((4, 3)))


def test_umeyama_under_jit_and_grad():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(8, 3))
    y = Rotation.random(random_state=4).apply(x) + 0.1 * rng.normal(size=x.shape)
    T = align_umeyama(x, y)[0]
    Tj = jax.jit(lambda a, b: align_umeyama(a, b)[0])(x, y)
    np.testing.assert_allclose(Tj.parameters(), T.parameters(), atol=1e-12)

    def f(flat):
        T, s = align_umeyama(flat.reshape(8, 3), y, with_scale=True)
        return jnp.sum(T.translation * jnp.array([1.0, -2.0, 0.5])) + s

    g = jax.grad(f)(jnp.asarray(x.reshape(-1)))
    num = numerical_jacobian(lambda v: f(jnp.asarray(v)), x.reshape(-1))
    np.testing.assert_allclose(g, num, atol=1e-6)


# ---- alignment variants ------------------------------------------------------------------


@pytest.fixture(scope="module")
def pair():
    """A reference and an estimate in another frame (rotation, translation, scale 0.8)."""
    ref = _random_poses(40, 0, scale=2.0)
    true = Sim3(SO3.exp(jnp.array([0.4, -1.1, 0.7])), jnp.array([1.0, -3.0, 0.5]), 0.8)
    est = true.inverse().apply_to(ref)
    return ref, est, true


def test_align_se3_sim3_origin_none(pair):
    ref, est, true = pair
    sim = align(ref, est, "sim3")
    np.testing.assert_allclose(sim.as_matrix(), true.as_matrix(), atol=1e-10)
    np.testing.assert_allclose(mats(sim.apply_to(est)), mats(ref), atol=1e-10)
    # SE(3) on scale-free data: the numpy reference.
    rigid_est = Sim3(true.rotation, true.translation).inverse().apply_to(ref)
    rigid = align(ref, rigid_est, "se3")
    r, t, _ = _numpy_umeyama(np.asarray(rigid_est.translation), np.asarray(ref.translation), False)
    np.testing.assert_allclose(rigid.rotation.as_matrix(), r, atol=1e-12)
    np.testing.assert_allclose(rigid.translation, t, atol=1e-12)
    assert float(rigid.scale) == 1.0
    # Origin: the first poses coincide; the transform is T_ref,0 T_est,0⁻¹.
    noisy = SE3(est.rotation, est.translation + 0.01)
    org = align(ref, noisy, "origin")
    m_ref, m_est = mats(ref), mats(noisy)
    np.testing.assert_allclose(org.as_matrix(), m_ref[0] @ np.linalg.inv(m_est[0]), atol=1e-12)
    np.testing.assert_allclose(mats(org.apply_to(noisy))[0], m_ref[0], atol=1e-12)
    np.testing.assert_allclose(align(ref, est, "none").as_matrix(), np.eye(4))
    # Works on Trajectories of matched rows and under jit.
    t = np.arange(40.0)
    via = align(Trajectory(t, ref), Trajectory(t, est), "sim3")
    np.testing.assert_allclose(via.as_matrix(), sim.as_matrix(), atol=1e-12)
    jitted = jax.jit(lambda a, b: align(a, b, "sim3"))(ref, est)
    np.testing.assert_allclose(jitted.as_matrix(), sim.as_matrix(), atol=1e-10)


def test_align_first_n(pair):
    ref, est, true = pair
    # The estimate follows `true` for the first 15 poses, then drifts away.
    later = Sim3(SO3.exp(jnp.array([0.0, 0.0, 0.3])), jnp.array([0.5, 0.0, 0.0]))
    drifted = SE3(
        SO3(wxyz=jnp.concatenate([est.rotation.wxyz[:15], later.apply_to(est[15:]).rotation.wxyz])),
        jnp.concatenate([est.translation[:15], later.apply_to(est[15:]).translation]),
    )
    first = align(ref, drifted, "sim3", n=15)
    np.testing.assert_allclose(first.as_matrix(), true.as_matrix(), atol=1e-10)
    assert not np.allclose(align(ref, drifted, "sim3").as_matrix(), true.as_matrix(), atol=1e-3)
    with pytest.raises(ValueError, match="at least 3"):
        align(ref, drifted, "se3", n=2)
    with pytest.raises(ValueError, match="positive integer"):
        align(ref, drifted, "se3", n=0)


@pytest.mark.parametrize("gravity", [(0.0, 0.0, 1.0), (0.0, -1.0, 0.0), (1.0, 2.0, -0.5)])
def test_align_4dof(gravity):
    g = np.asarray(gravity) / np.linalg.norm(gravity)
    rng = np.random.default_rng(5)
    ref = _random_poses(50, 1, scale=1.5)
    yaw = Sim3(SO3.exp(jnp.asarray(1.2 * g)), jnp.array([0.3, -0.7, 2.0]))
    p = np.asarray(yaw.inverse().apply_to(ref).translation) + 0.02 * rng.normal(size=(50, 3))
    est = SE3(yaw.inverse().apply_to(ref).rotation, jnp.asarray(p))
    sim = align(ref, est, "4dof", gravity=gravity)
    # The fitted rotation is about g only.
    rotvec = np.asarray(sim.rotation.log())
    np.testing.assert_allclose(np.cross(rotvec, g), 0.0, atol=1e-12)
    np.testing.assert_allclose(rotvec @ g, 1.2, atol=0.02)
    # It is the least-squares optimum over yaw and translation: compare with a brute-force
    # search over yaw (translation in closed form for each yaw).
    x, y = p, np.asarray(ref.translation)

    def cost(psi):
        r = Rotation.from_rotvec(psi * g).as_matrix()
        t = y.mean(0) - r @ x.mean(0)
        return np.sum((y - x @ r.T - t) ** 2)

    psis = np.linspace(1.0, 1.4, 4001)
    best = psis[np.argmin([cost(v) for v in psis])]
    np.testing.assert_allclose(rotvec @ g, best, atol=2e-4)
    assert cost(float(rotvec @ g)) <= cost(best) + 1e-12
    # A tilted estimate cannot be fixed by a yaw: the 4-DoF fit is worse than SE(3).
    tilted = Sim3(SO3.exp(jnp.asarray(0.3 * np.cross(g, [0.6, 0.8, 0.0]))), jnp.zeros(3))
    e2 = tilted.apply_to(est)
    res4 = np.asarray(align(ref, e2, "4dof", gravity=gravity).apply_to(e2).translation) - y
    res6 = np.asarray(align(ref, e2, "se3").apply_to(e2).translation) - y
    assert np.sum(res4**2) > 2 * np.sum(res6**2)
    with pytest.raises(ValueError, match="non-zero"):
        align(ref, est, "4dof", gravity=(0.0, 0.0, 0.0))


def test_align_bad_input(pair):
    ref, est, _ = pair
    with pytest.raises(ValueError, match="`method` must be one of"):
        align(ref, est, "se2")
    with pytest.raises(ValueError, match="equal length"):
        align(ref, est[:10])
    with pytest.raises(ValueError, match="SE3 of batch shape"):
        align(ref.rotation, est)


# ---- Sim3 ---------------------------------------------------------------------------------


def test_sim3_apply_inverse_matrix(pair):
    _, _, sim = pair
    rng = np.random.default_rng(6)
    pts = rng.normal(size=(7, 3))
    m = np.asarray(sim.as_matrix())
    want = pts @ m[:3, :3].T + m[:3, 3]
    np.testing.assert_allclose(sim.apply(pts), want, atol=1e-12)
    np.testing.assert_allclose(
        m[:3, :3], 0.8 * Rotation.from_rotvec([0.4, -1.1, 0.7]).as_matrix(), atol=1e-12
    )
    np.testing.assert_allclose(sim.inverse().apply(sim.apply(pts)), pts, atol=1e-12)
    np.testing.assert_allclose(sim.inverse().as_matrix(), np.linalg.inv(m), atol=1e-12)
    poses = _random_poses(5, 7)
    np.testing.assert_allclose(mats(sim.apply_to(poses)), _sim_apply_numpy(sim, poses), atol=1e-12)
    traj = Trajectory(np.arange(5.0), poses)
    moved = sim.apply_to(traj)
    assert isinstance(moved, Trajectory) and "aligned by Sim3(scale=0.8" in moved.report.history[-1]
    np.testing.assert_array_equal(moved.timestamps, traj.timestamps)
    assert "Sim3(scale=0.8, rotation" in repr(sim)
    with pytest.raises(ValueError, match="positive"):
        Sim3(SO3.identity(), jnp.zeros(3), -1.0)
    assert np.isnan(jax.jit(lambda s: Sim3(SO3.identity(), jnp.zeros(3), s).scale)(-1.0))
    skewed = Sim3(SO3(wxyz=jnp.array([2.0, 0.0, 0.0, 0.0])), jnp.zeros(3))
    with lie.checks.validation(), pytest.raises(lie.checks.CheckError, match="rotation` of `Sim3"):
        skewed.apply(pts)
    with pytest.raises(ValueError, match="apply for points"):
        sim.apply_to(jnp.zeros((4, 3)))
    s2 = Sim3.from_se3(SE3.exp(jnp.array([0.1, 0.2, 0.3, 0.0, 0.5, 0.0])), 2.0)
    assert float(s2.scale) == 2.0
    np.testing.assert_allclose(Sim3.identity().as_matrix(), np.eye(4))


# ---- time offsets ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def embedded():
    return load_tum(EMBEDDED)


def test_estimate_offset_ape(embedded):
    ref = embedded
    rng = np.random.default_rng(7)
    sub = ref[::3]
    noisy = SE3(sub.poses.rotation, sub.poses.translation + 0.002 * rng.normal(size=(len(sub), 3)))
    est = Trajectory(sub.timestamps - 0.0734, noisy)  # the estimate's clock is 73.4 ms behind
    found = estimate_offset(ref, est, max_dt=0.02, window=0.5)
    assert abs(found.offset - 0.0734) < 1e-3, found.offset
    assert found.criterion == "ape" and found.matches > 0.95 * len(est)
    assert found.values.shape == found.offsets.shape and found.value == pytest.approx(
        0.002 * np.sqrt(3), rel=0.2
    )
    with pytest.raises(ValueError, match="criterion"):
        estimate_offset(ref, est, criterion="icp")
    with pytest.raises(ValueError, match="no offset in"):
        estimate_offset(ref, Trajectory(est.timestamps + 50.0, noisy), window=0.5)


def test_estimate_offset_matches(embedded):
    ref = embedded.crop(t_end=embedded.timestamps[0] + 10.0)
    est = Trajectory(ref.timestamps - 0.31, ref.poses)  # same stamps, 0.31 s earlier
    found = estimate_offset(ref, est, max_dt=0.001, window=0.6, step=0.01, criterion="matches")
    assert abs(found.offset - 0.31) <= 0.01, found.offset
    assert found.matches > 0.9 * len(est)


@needs_shared
def test_estimate_offset_on_orb_slam():
    gt = load_tum(SHARED / "fr2_desk_groundtruth.txt")
    orb = load_tum(SHARED / "fr2_desk_ORB.txt")
    base = estimate_offset(gt, orb)
    shifted = estimate_offset(gt, Trajectory(orb.timestamps + 0.3, orb.poses))
    assert abs(base.offset) < 0.01  # the files are already synchronised to a few ms
    assert abs(shifted.offset - (base.offset - 0.3)) < 1e-3
    assert abs(shifted.value - 0.0081) < 5e-4  # the SE(3)-aligned ATE of the data README


# ---- pose errors ----------------------------------------------------------------------------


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
    bad = SE3(a.rotation, a.translation.at[3, 0].set(jnp.nan))
    assert np.isnan(pose_errors(bad, a)[1][3])  # NaN in that element only
    with lie.checks.validation(), pytest.raises(lie.checks.CheckError, match=r"`estimate`.*\(3,\)"):
        pose_errors(bad, a)
