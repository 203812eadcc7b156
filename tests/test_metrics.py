"""APE and RPE against independent numpy/scipy references (4×4 matrices, loop-based pair
selection), on the embedded TUM data and, when present, the real ORB-SLAM estimate."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import DATA
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from lie import SE3, SO3, _pairs
from lie.align import Sim3
from lie.io import Trajectory, load_tum
from lie.metrics import ape, rpe, statistics

ROOT = Path(__file__).resolve().parents[1]
EMBEDDED = ROOT / "examples" / "data" / "freiburg1_xyz-groundtruth.txt"
SHARED = DATA
needs_shared = pytest.mark.skipif(
    not (SHARED / "fr2_desk_ORB.txt").exists(), reason="../shared/data not present"
)


# ---- independent references -----------------------------------------------------------


def mats(poses):
    """4×4 matrices of an SE3 batch (N,), by scipy."""
    q = np.asarray(poses.rotation.wxyz, np.float64)
    m = np.zeros((q.shape[0], 4, 4))
    m[:, :3, :3] = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
    m[:, :3, 3] = np.asarray(poses.translation, np.float64)
    m[:, 3, 3] = 1.0
    return m


def relation_values(e, relation):
    if relation == "translation":
        return np.linalg.norm(e[:, :3, 3], axis=-1)
    if relation == "rotation_angle":
        return np.rad2deg(Rotation.from_matrix(e[:, :3, :3]).magnitude())
    return np.linalg.norm(e - np.eye(4), axis=(1, 2))  # Frobenius


def umeyama(x, y, with_scale=False):
    mx, my = x.mean(0), y.mean(0)
    u, d, vt = np.linalg.svd((y - my).T @ (x - mx) / len(x))
    s = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    r = u @ s @ vt
    c = np.trace(np.diag(d) @ s) / np.mean(np.sum((x - mx) ** 2, axis=1)) if with_scale else 1.0
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = c * r, my - c * r @ mx
    return out


def aligned(m_est, sim4):
    """Poses moved by a similarity 4×4 [[sR, t], [0, 1]]: rotation R R_k, position sR p + t."""
    s = np.cbrt(np.linalg.det(sim4[:3, :3]))
    out = m_est.copy()
    out[:, :3, :3] = (sim4[:3, :3] / s) @ m_est[:, :3, :3]
    out[:, :3, 3] = m_est[:, :3, 3] @ sim4[:3, :3].T + sim4[:3, 3]
    return out


def step_loop(unit, m, t):
    """The steps between consecutive poses (radians for both angle units), one by one."""
    out = []
    for k in range(1, len(m)):
        if unit == "frames":
            step = 1.0
        elif unit == "s":
            step = t[k] - t[k - 1]
        elif unit == "m":
            step = np.linalg.norm(m[k, :3, 3] - m[k - 1, :3, 3])
        else:
            step = Rotation.from_matrix(m[k - 1, :3, :3].T @ m[k, :3, :3]).magnitude()
        out.append(step)
    return np.asarray(out)


def measure_loop(unit, m, t):
    """The pair coordinate, accumulated step by step."""
    return np.concatenate([[0.0], np.cumsum(step_loop(unit, m, t))])


def pairs_loop(c, delta, all_pairs, rel_tol, frames=False, steps=None):
    """evo's pair rules (filters.filter_pairs_by_*), written as loops."""
    m = len(c)
    if all_pairs and frames:
        return np.asarray([(i, i + delta) for i in range(m - delta)]).reshape(-1, 2)
    if all_pairs:
        out = []
        for i in range(m - 1):
            e = np.abs(c[i + 1 :] - c[i] - delta)
            j = int(np.argmin(e))
            if e[j] <= rel_tol * delta:
                out.append((i, i + 1 + j))
        return np.asarray(out).reshape(-1, 2)
    steps = np.diff(c) if steps is None else steps
    out, start, total = [], 0, 0.0
    for j in range(1, m):
        total += steps[j - 1]
        if total >= delta:
            out.append((start, j))
            start, total = j, 0.0
    return np.asarray(out).reshape(-1, 2)


def angle_pairs_loop(m, delta, rel_tol):
    """evo's all-pairs angle rule: every j > i whose direct angle to i is within δ ± tol
    (the angle of R_iᵀR_j from its matrix: atan2 of the skew part and the trace)."""
    r = m[:, :3, :3]
    out = []
    for i in range(len(m) - 1):
        e = np.einsum("ji,njk->nik", r[i], r[i + 1 :])
        skew = np.stack([e[:, 2, 1] - e[:, 1, 2], e[:, 0, 2] - e[:, 2, 0], e[:, 1, 0] - e[:, 0, 1]])
        a = np.arctan2(np.linalg.norm(skew, axis=0), np.trace(e, axis1=1, axis2=2) - 1)
        ok = np.flatnonzero((a >= delta - rel_tol * delta) & (a <= delta + rel_tol * delta))
        out += [(i, i + 1 + j) for j in ok]
    return np.asarray(out).reshape(-1, 2)


# ---- data ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def data():
    """The embedded ground truth and a seeded noisy copy in another frame and scale."""
    ref = load_tum(EMBEDDED)
    rng = np.random.default_rng(0)
    n = len(ref)
    m = mats(ref.poses)
    noise_r = Rotation.from_rotvec(np.deg2rad(0.5) * rng.normal(size=(n, 3))).as_matrix()
    m_noisy = m.copy()
    m_noisy[:, :3, :3] = m[:, :3, :3] @ noise_r
    m_noisy[:, :3, 3] += 0.01 * rng.normal(size=(n, 3))
    frame = np.eye(4)
    frame[:3, :3] = 1.3 * Rotation.from_rotvec([0.2, -0.5, 2.0]).as_matrix()
    frame[:3, 3] = [2.0, -1.0, 0.4]
    m_est = aligned(m_noisy, frame)
    q = Rotation.from_matrix(m_est[:, :3, :3]).as_quat()[:, [3, 0, 1, 2]]
    est = Trajectory(ref.timestamps, SE3(SO3(wxyz=jnp.asarray(q)), jnp.asarray(m_est[:, :3, 3])))
    return ref, est


# ---- statistics ------------------------------------------------------------------------------


def test_statistics_are_evos():
    e = np.random.default_rng(1).gamma(2.0, size=101)
    s = statistics(e)
    assert s.rmse == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-15)
    assert (s.mean, s.median, s.min, s.max) == (np.mean(e), np.median(e), e.min(), e.max())
    assert s.std == pytest.approx(np.std(e, ddof=0), rel=1e-15)
    assert s.sse == pytest.approx(np.sum(e**2), rel=1e-15)
    assert list(s.as_dict()) == ["rmse", "mean", "median", "std", "min", "max", "sse"]
    with pytest.raises(ValueError, match="K ≥ 1"):
        statistics([])
    with pytest.raises(ValueError, match="finite: index 2"):
        statistics([1.0, 2.0, np.nan])


# ---- APE -------------------------------------------------------------------------------------


@pytest.mark.parametrize("with_scale", [False, True])
def test_ape_against_numpy(data, with_scale):
    ref, est = data
    method = "sim3" if with_scale else "se3"
    q_m, p_m = mats(ref.poses), mats(est.poses)
    sim4 = umeyama(p_m[:, :3, 3], q_m[:, :3, 3], with_scale)
    np.testing.assert_allclose(ape(ref, est, align=method).alignment.as_matrix(), sim4, atol=1e-9)
    e = np.linalg.inv(aligned(p_m, sim4)) @ q_m  # evo: E = P⁻¹ Q
    for relation in ("translation", "rotation_angle", "full"):
        res = ape(ref, est, relation=relation, align=method)
        np.testing.assert_allclose(res.errors, relation_values(e, relation), rtol=1e-8, atol=1e-9)
        assert res.stats.rmse == pytest.approx(
            np.sqrt(np.mean(relation_values(e, relation) ** 2)), rel=1e-8
        )
        np.testing.assert_array_equal(res.timestamps, ref.timestamps)
        assert res.unit == {"translation": "m", "rotation_angle": "deg", "full": ""}[relation]
    # With the right scale, the APE is the noise: √3 · 1 cm per pose, 0.5° per axis.
    if with_scale:
        # (Umeyama's scale is biased low by the noise in the estimate: errors in variables.)
        assert res.alignment.scale == pytest.approx(1 / 1.3, rel=0.015)
        t = ape(ref, est, align=method).stats.rmse
        assert t == pytest.approx(0.01 * np.sqrt(3), rel=0.05)
        r = ape(ref, est, align=method, relation="rotation_angle").stats.rmse
        assert r == pytest.approx(0.5 * np.sqrt(3), rel=0.05)
    assert "APE translation [m], 3000 poses: rmse" in str(ape(ref, est, align=method))


def test_ape_origin_first_n_and_given_alignment(data):
    ref, est = data
    q_m, p_m = mats(ref.poses), mats(est.poses)
    org = ape(ref, est, align="origin", relation="full")
    sim4 = q_m[0] @ np.linalg.inv(p_m[0])
    np.testing.assert_allclose(
        org.errors, relation_values(np.linalg.inv(sim4 @ p_m) @ q_m, "full"), atol=1e-9
    )
    assert org.errors[0] < 1e-12
    first = ape(ref, est, align="sim3", n_align=300)
    sim4 = umeyama(p_m[:300, :3, 3], q_m[:300, :3, 3], True)
    np.testing.assert_allclose(first.alignment.as_matrix(), sim4, atol=1e-9)
    given = ape(ref, est, align=first.alignment)
    np.testing.assert_allclose(given.errors, first.errors, atol=1e-12)
    # Matched SE3 poses instead of trajectories give the same errors.
    poses = ape(ref.poses, est.poses, align="sim3")
    np.testing.assert_allclose(poses.errors, ape(ref, est, align="sim3").errors, atol=1e-12)
    np.testing.assert_array_equal(poses.timestamps, np.arange(len(ref)))


def test_ape_associates_by_time_and_offset(data):
    ref, est = data
    sub = est[::4]
    shifted = Trajectory(sub.timestamps + 0.5, sub.poses)
    a = ape(ref, sub, align="sim3")
    b = ape(ref, shifted, align="sim3", offset=-0.5)
    assert a.errors.size == b.errors.size == len(sub)
    np.testing.assert_allclose(b.errors, a.errors, atol=1e-12)
    c = ape(ref, shifted, align="sim3", offset="auto")
    assert c.offset == pytest.approx(-0.5, abs=2e-3) and c.errors.size == len(sub)


def test_ape_float32(data):
    ref, est = data
    f32 = lambda tr: Trajectory(  # noqa: E731
        tr.timestamps,
        SE3(
            SO3(wxyz=tr.poses.rotation.wxyz.astype(jnp.float32)),
            tr.poses.translation.astype(jnp.float32),
        ),
    )
    r64 = ape(ref, est, align="sim3")
    r32 = ape(f32(ref), f32(est), align="sim3")
    assert r32.estimate.dtype == jnp.float32
    np.testing.assert_allclose(r32.errors, r64.errors, atol=2e-5)
    a64 = ape(ref, est, align="sim3", relation="rotation_angle")
    a32 = ape(f32(ref), f32(est), align="sim3", relation="rotation_angle")
    np.testing.assert_allclose(a32.errors, a64.errors, atol=5e-3)  # degrees


# ---- RPE -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("delta", "unit", "all_pairs"),
    [
        (1, "frames", False),
        (10, "frames", True),
        (0.5, "m", False),
        (0.2, "m", True),
        (1.0, "s", False),
        (5.0, "deg", False),
        (0.05, "rad", True),
    ],
)
def test_rpe_against_numpy(data, delta, unit, all_pairs):
    ref, est = data
    res = rpe(ref, est, delta, unit, all_pairs=all_pairs, align="sim3")
    q_m = mats(ref.poses)
    p_m = aligned(mats(est.poses), umeyama(mats(est.poses)[:, :3, 3], q_m[:, :3, 3], True))
    # Pairs from the aligned estimate (evo); angles compared in radians (evo's deg2rad(δ)).
    d = np.deg2rad(delta) if unit == "deg" else delta
    steps = step_loop(unit, p_m, est.timestamps)
    c = np.concatenate([[0.0], np.cumsum(steps)])
    if all_pairs and unit in ("deg", "rad"):
        pairs = angle_pairs_loop(p_m, d, 0.1)
    else:
        pairs = pairs_loop(c, d, all_pairs, 0.1, frames=unit == "frames", steps=steps)
    np.testing.assert_array_equal(res.pairs, pairs)
    if all_pairs and unit in ("deg", "rad"):
        # The nearest-partner selection: one j per pose, along the accumulated angle.
        near = rpe(ref, est, delta, unit, all_pairs=True, pair_selection="nearest", align="sim3")
        np.testing.assert_array_equal(near.pairs, pairs_loop(c, d, True, 0.1))
    i, j = pairs[:, 0], pairs[:, 1]
    inv = np.linalg.inv
    e = inv(inv(q_m[i]) @ q_m[j]) @ (inv(p_m[i]) @ p_m[j])
    for relation in ("translation", "rotation_angle", "full"):
        got = rpe(ref, est, delta, unit, all_pairs=all_pairs, align="sim3", relation=relation)
        np.testing.assert_allclose(got.errors, relation_values(e, relation), rtol=1e-7, atol=1e-9)
    np.testing.assert_array_equal(res.timestamps, ref.timestamps[j])
    assert res.delta == delta and res.delta_unit == unit


def test_rpe_invariances_and_references(data):
    ref, est = data
    # A rigid alignment does not change the RPE.
    a = rpe(ref, est, 10, "frames", align="se3", relation="full")
    b = rpe(ref, est, 10, "frames", align="none", relation="full")
    np.testing.assert_allclose(a.errors, b.errors, atol=1e-9)
    # Frame pairs (0, δ), (δ, 2δ), … as evo's consecutive mode.
    np.testing.assert_array_equal(a.pairs[:3], [[0, 10], [10, 20], [20, 30]])
    # White noise: the translation RPE over one frame is the difference of two noises, √6 σ.
    one = rpe(ref, est, 1, "frames", align="sim3")
    assert one.stats.rmse == pytest.approx(0.01 * np.sqrt(6), rel=0.05)
    # Pairs chosen on the reference's path instead of the noisy estimate's.
    by_ref = rpe(ref, est, 0.5, "m", pairs_from="reference", align="sim3")
    c = measure_loop("m", mats(ref.poses), ref.timestamps)
    np.testing.assert_array_equal(by_ref.pairs, pairs_loop(c, 0.5, False, 0.1))


def test_default_is_no_alignment_as_evo(data):
    ref, est = data
    # evo's APE/RPE align nothing unless asked: the default, None and "none" are the same.
    default, none, none_str = ape(ref, est), ape(ref, est, align=None), ape(ref, est, align="none")
    np.testing.assert_array_equal(default.errors, none.errors)
    np.testing.assert_array_equal(default.errors, none_str.errors)
    np.testing.assert_allclose(default.alignment.as_matrix(), np.eye(4), atol=0)
    # The errors are those of the estimate as given (numpy on the 4×4 matrices, no fit).
    m_ref, m_est = mats(ref.poses), mats(est.poses)
    want = relation_values(np.linalg.inv(m_est) @ m_ref, "translation")
    np.testing.assert_allclose(default.errors, want, rtol=1e-9)
    # The estimate lies in another frame and scale: aligning changes everything.
    assert ape(ref, est, align="sim3").stats.rmse < 0.01 * default.stats.rmse
    # The RPE too: no alignment by default, so a scaled estimate's RPE keeps its scale.
    r_def, r_sim = rpe(ref, est, 10, "frames"), rpe(ref, est, 10, "frames", align="sim3")
    np.testing.assert_array_equal(r_def.errors, rpe(ref, est, 10, "frames", align=None).errors)
    i, j = r_def.pairs.T
    e = np.linalg.inv(np.linalg.inv(m_ref[i]) @ m_ref[j]) @ (np.linalg.inv(m_est[i]) @ m_est[j])
    np.testing.assert_allclose(r_def.errors, relation_values(e, "translation"), rtol=1e-9)
    assert r_def.stats.rmse > 1.2 * r_sim.stats.rmse  # scale 1.3 left in
    # The default's offset search fits SE(3) (a search without a fit would compare the
    # frames): the clocks' offset of an estimate in another frame, errors unaligned.
    late = Trajectory(est.timestamps + 0.3, est.poses)
    found = ape(ref, late, offset="auto")
    assert found.offset == pytest.approx(-0.3, abs=2e-3)
    assert found.offset == ape(ref, late, align="se3", offset="auto").offset
    assert float(found.alignment.scale) == 1.0 and found.stats.rmse > 1.0


pair_inputs = st.tuples(
    st.lists(st.floats(0.0, 2.0), min_size=2, max_size=60),
    st.floats(0.05, 5.0),
    st.booleans(),
)


@settings(max_examples=40)
@given(pair_inputs)
def test_pair_selection_matches_the_loop(args):
    steps, delta, all_pairs = args
    c = np.concatenate([[0.0], np.cumsum(steps)])
    got = (
        _pairs.nearest(c, delta, 0.1 * delta)
        if all_pairs
        else _pairs.consecutive(np.asarray(steps), delta)
    )
    np.testing.assert_array_equal(got, pairs_loop(c, delta, all_pairs, 0.1, steps=steps))


def test_metrics_bad_input(data):
    ref, est = data
    for kwargs, msg in [
        (dict(relation="angle"), "`relation` must be one of"),
        (dict(align="sim2"), "`align` must be None, one of"),
        (dict(offset="later"), "seconds or 'auto'"),
    ]:
        with pytest.raises(ValueError, match=msg):
            ape(ref, est, **kwargs)
    for args, msg in [
        ((0, "frames"), "positive"),
        ((1.5, "frames"), "positive integer"),
        ((-1.0, "m"), "positive"),
        ((np.nan, "s"), "positive"),
        ((1, "km"), "`delta_unit` must be one of"),
        ((1000.0, "m"), r"gives no pose pair: the estimate reaches"),
    ]:
        with pytest.raises(ValueError, match=msg):
            rpe(ref, est, *args)
    with pytest.raises(ValueError, match="needs times"):
        rpe(ref.poses, est.poses, 1.0, "s")
    with pytest.raises(ValueError, match="`offset` needs times"):
        ape(ref.poses, est.poses, offset=0.1)
    with pytest.raises(ValueError, match="equal batch shape"):
        ape(ref.poses, est.poses[:10])
    with pytest.raises(ValueError, match="both be Trajectory objects"):
        ape(ref, est.poses)
    bad = Trajectory(
        est.timestamps, SE3(est.poses.rotation, est.poses.translation.at[7, 0].set(jnp.nan))
    )
    with pytest.raises(ValueError, match="`estimate` has a non-finite pose at row 7"):
        ape(ref, bad)
    twice = SE3(SO3(wxyz=2 * est.poses.rotation.wxyz), est.poses.translation)
    with pytest.raises(ValueError, match=r"non-unit quaternion at row 0 \(\|q\| = 2\)"):
        ape(ref.poses, twice)
    with pytest.raises(TypeError, match="traced"):
        jax.jit(lambda p: ape(p, p).stats.rmse)(ref.poses[:10])
    with pytest.raises(ValueError, match="at least 3"):
        ape(ref.poses[:2], est.poses[:2], align="se3")
    assert isinstance(ape(ref.poses[:2], est.poses[:2], align="origin").alignment, Sim3)


# ---- real data -------------------------------------------------------------------------------


@needs_shared
def test_orb_slam_estimate():
    gt = load_tum(SHARED / "fr2_desk_groundtruth.txt")
    orb = load_tum(SHARED / "fr2_desk_ORB.txt")
    # evo's association tolerance (10 ms, the default) matches 2174 poses; these figures
    # are at 20 ms.
    assert ape(gt, orb).errors.size == 2174
    se3 = ape(gt, orb, max_dt=0.02, align="se3")
    # The data README: SE(3)-aligned ATE RMSE 0.81 cm (max 2.4 cm), Sim(3) scale 0.997,
    # median rotation error 0.95°, about 2225 of 2893 poses matched within 20 ms.
    assert se3.stats.rmse == pytest.approx(0.0081, abs=2e-4)
    assert se3.stats.max == pytest.approx(0.024, abs=1e-3)
    assert 2200 <= se3.errors.size <= 2230
    sim = ape(gt, orb, max_dt=0.02, align="sim3")
    assert float(sim.alignment.scale) == pytest.approx(0.997, abs=1e-3)
    rot = ape(gt, orb, max_dt=0.02, align="se3", relation="rotation_angle")
    assert rot.stats.median == pytest.approx(0.95, abs=0.02)
    q_m, p_m = mats(se3.reference), mats(se3.estimate)
    np.testing.assert_allclose(
        se3.errors, relation_values(np.linalg.inv(p_m) @ q_m, "translation"), atol=1e-12
    )
    # evo 1.38.1 (evo_ape/evo_rpe -a) given the same 2223 matched pairs prints these.
    assert se3.stats.rmse == pytest.approx(0.008144, abs=1e-6) and se3.errors.size == 2223
    assert sim.stats.rmse == pytest.approx(0.006186, abs=1e-6)
    assert ape(gt, orb, max_dt=0.02, align="se3", relation="full").stats.rmse == pytest.approx(
        0.025830, abs=1e-6
    )
    assert rot.stats.rmse == pytest.approx(0.993123, abs=1e-6)
    assert ape(gt, orb, max_dt=0.02, align="origin").stats.rmse == pytest.approx(0.042337, abs=1e-6)
    first = ape(gt, orb, max_dt=0.02, align="sim3", n_align=300)  # evo --n_to_align 300
    assert first.stats.rmse == pytest.approx(0.015994, abs=1e-6)
    # The RPE without alignment (the default): a rigid alignment does not change it.
    for args, kwargs, n, rmse in [
        ((1, "frames"), {}, 2222, 0.003582),
        ((10, "frames"), dict(all_pairs=True), 2213, 0.005868),
        ((1.0, "m"), {}, 19, 0.013236),
        ((0.5, "m"), dict(all_pairs=True), 2035, 0.009051),
        ((10.0, "deg"), {}, 87, 0.008030),
    ]:
        res = rpe(gt, orb, *args, max_dt=0.02, **kwargs)
        assert res.errors.size == n and res.stats.rmse == pytest.approx(rmse, abs=1e-6), args
    angle = rpe(gt, orb, 10, "frames", all_pairs=True, max_dt=0.02, relation="rotation_angle")
    assert angle.stats.rmse == pytest.approx(0.398521, abs=1e-6)
