"""Trajectory files: the real TUM data (gaps, repeated stamps, sign flips), EuRoC, KITTI,
exact nanosecond time end to end, bad input, and the Trajectory container."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import DATA
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from lie import SE3, SO3
from lie.io import (
    Trajectory,
    TrajectoryFileError,
    load_euroc,
    load_kitti,
    load_tum,
    save_kitti,
    save_tum,
)

ROOT = Path(__file__).resolve().parents[1]
EMBEDDED = ROOT / "examples" / "data" / "freiburg1_xyz-groundtruth.txt"
SHARED = DATA
needs_shared = pytest.mark.skipif(
    not (SHARED / "fr2_desk_groundtruth.txt").exists(), reason="../shared/data not present"
)
EUROC_HEADER = "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_x, v_y, v_z\n"


def _poses(n, seed=0, dtype=np.float64):
    """Uniform rotations (w ≥ 0) and normal positions, built on the host (nothing to compile)."""
    q = Rotation.random(n, random_state=seed).as_quat(canonical=True)[:, [3, 0, 1, 2]]
    t = np.random.default_rng(seed).normal(size=(n, 3))
    return SE3(SO3(wxyz=jnp.asarray(q, dtype)), jnp.asarray(t, dtype))


def _euroc_text(ns, q_wxyz, p):
    rows = [
        ",".join([str(int(ns[i])), *(repr(float(v)) for v in (*p[i], *q_wxyz[i])), "0,0,0"]) + "\n"
        for i in range(len(ns))
    ]
    return EUROC_HEADER + "".join(rows)


# ---- the real files -------------------------------------------------------------------


def test_embedded_tum_file():
    traj = load_tum(EMBEDDED)
    assert len(traj) == 3000 and traj.poses.batch_shape == (3000,)
    raw = np.loadtxt(EMBEDDED, comments="#")
    np.testing.assert_array_equal(traj.timestamps, raw[:, 0])
    np.testing.assert_allclose(traj.poses.translation, raw[:, 1:4])
    # The decimal stamps are exact to the ns: kept as int64, and the seconds are the float64
    # nearest to the text (what np.loadtxt reads).
    text = [ln.split()[0] for ln in EMBEDDED.read_text().splitlines() if not ln.startswith("#")]
    whole = [int(s.split(".")[0]) * 10**9 + int(s.split(".")[1].ljust(9, "0")) for s in text]
    assert traj.stamps_ns.dtype == np.int64
    np.testing.assert_array_equal(traj.stamps_ns, whole)
    # Every stored qw < 0; ours are canonical (w ≥ 0) and unit, and the same rotations.
    assert np.all(raw[:, 7] < 0)
    q = np.asarray(traj.poses.rotation.wxyz)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-14)
    ref = Rotation.from_quat(raw[:, 4:8]).as_matrix()  # scipy normalises too
    np.testing.assert_allclose(traj.poses.rotation.as_matrix(), ref, atol=1e-12)
    rep = traj.report
    assert rep.rows == 3000 and rep.out_of_order == 0 and not rep.repeated
    assert 0 < rep.max_norm_error < 2e-4  # printed to 4 decimals
    assert "3000 rows" in str(rep) and "exact ns" in str(rep)


@needs_shared
def test_fr2_desk_gap_and_repeated_timestamp():
    path = SHARED / "fr2_desk_groundtruth.txt"
    traj = load_tum(path)
    rep = traj.report
    assert rep.rows == 20957 and traj.stamps_ns is not None
    # The repeated timestamp at lines 10862–10863 (README of the data).
    assert any(abs(t - 1311868229.5760) < 1e-6 and line == 10862 for t, line in rep.repeated)
    assert rep.dropped == len(rep.repeated) >= 1
    assert np.all(np.diff(traj.timestamps) > 0) and np.all(np.diff(traj.stamps_ns) > 0)
    # The 11.99 s mocap dropout is the longest gap.
    longest = max(rep.gaps, key=lambda g: g[1])
    assert abs(longest[0] - 1311868195.6079) < 1e-6 and abs(longest[1] - 11.9872) < 1e-3
    assert "repeated timestamps" in str(rep) and "gaps" in str(rep)
    keep_all = load_tum(path, duplicates="keep")
    assert len(keep_all) == 20957 and np.all(np.diff(keep_all.timestamps) >= 0)
    last = load_tum(path, duplicates="last")
    i = int(np.searchsorted(last.timestamps, 1311868229.5760))
    raw = np.loadtxt(path, comments="#")
    np.testing.assert_allclose(last.poses.translation[i], raw[10863 - 4, 1:4])  # 3 header lines


@needs_shared
def test_orb_estimate_loads():
    traj = load_tum(SHARED / "fr2_desk_ORB.txt")
    assert len(traj) == 2893
    np.testing.assert_allclose(traj.poses[0].as_matrix(), np.eye(4), atol=1e-12)


# ---- exact time ---------------------------------------------------------------------


def test_roundtrip_and_unsorted(tmp_path):
    t = np.array([3.0, 1.0, 2.0, 2.0])
    poses = SE3.from_rotation_translation(
        SO3.exp(np.array([[0.1, 0, 0], [0, 0.2, 0], [0, 0, 0.3], [0.3, 0.3, 0]])),
        np.arange(12.0).reshape(4, 3),
    )
    path = tmp_path / "traj.txt"
    save_tum(path, t, poses)
    traj = load_tum(path)
    assert traj.report.out_of_order == 1 and len(traj.report.repeated) == 1
    np.testing.assert_array_equal(traj.timestamps, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(
        traj.poses.translation, poses.translation[np.array([1, 2, 0])], atol=1e-9
    )
    np.testing.assert_allclose(
        traj.poses.rotation.as_matrix(), poses.rotation.as_matrix()[np.array([1, 2, 0])], atol=1e-8
    )
    with pytest.raises(ValueError, match="`timestamps` must have shape"):
        save_tum(path, t[:2], poses)


def test_euroc_exact_nanoseconds(tmp_path):
    rng = np.random.default_rng(0)
    q = Rotation.random(5, random_state=1).as_quat()[:, [3, 0, 1, 2]]
    p = rng.normal(size=(5, 3))
    # Rows 100 ns apart are distinct rows (float64 seconds resolve only ~240 ns here).
    ns = 1403636579758555392 + np.array([0, 100, 200, 5_000_000, 5_000_100])
    path = tmp_path / "data.csv"
    path.write_text(_euroc_text(ns, q, p))
    traj = load_euroc(path)
    assert len(traj) == 5 and not traj.report.repeated and traj.report.dropped == 0
    np.testing.assert_array_equal(traj.stamps_ns, ns)
    np.testing.assert_array_equal(traj.timestamps, [int(v) / 10**9 for v in ns])
    np.testing.assert_allclose(
        traj.poses.rotation.as_matrix(),
        Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix(),
        atol=1e-12,
    )
    np.testing.assert_allclose(traj.poses.translation, p)
    # Order and repeats are decided on the exact stamps: 100 ns out of order is sorted,
    # an exact repeat is one.
    order = np.array([1, 0, 2, 3, 3])
    path.write_text(_euroc_text(ns[order], q[order], p[order]))
    traj = load_euroc(path)
    assert traj.report.out_of_order == 1 and len(traj.report.repeated) == 1
    np.testing.assert_array_equal(traj.stamps_ns, ns[:4])
    # The exact stamps survive a TUM round trip digit for digit.
    save_tum(tmp_path / "t.txt", traj)
    back = load_tum(tmp_path / "t.txt")
    np.testing.assert_array_equal(back.stamps_ns, traj.stamps_ns)
    np.testing.assert_array_equal(back.timestamps, traj.timestamps)


ns_arrays = st.lists(
    st.integers(min_value=-(2**62), max_value=2**62), min_size=1, max_size=12, unique=True
).map(lambda v: np.sort(np.asarray(v, np.int64)))


@settings(max_examples=15)
@given(ns=ns_arrays)
def test_random_ns_stamps_round_trip_exactly(tmp_path_factory, ns):
    d = tmp_path_factory.mktemp("ns")
    n = ns.size
    poses = _poses(n)
    traj = Trajectory(None, poses, stamps_ns=ns)
    save_tum(d / "t.txt", traj)
    back = load_tum(d / "t.txt")
    np.testing.assert_array_equal(back.stamps_ns, ns)
    np.testing.assert_array_equal(back.timestamps, [int(v) / 10**9 for v in ns])
    # EuRoC csv with the same stamps.
    q = np.asarray(poses.rotation.wxyz)
    (d / "e.csv").write_text(_euroc_text(ns, q, np.asarray(poses.translation)))
    np.testing.assert_array_equal(load_euroc(d / "e.csv").stamps_ns, ns)


@settings(max_examples=15)
@given(
    t=st.lists(
        st.floats(min_value=-1e10, max_value=1e10, allow_nan=False),
        min_size=1,
        max_size=10,
        unique=True,
    )
)
def test_float_times_round_trip_exactly(tmp_path_factory, t):
    d = tmp_path_factory.mktemp("f")
    t = np.sort(np.asarray(t, np.float64))
    save_tum(d / "t.txt", t, _poses(t.size))
    back = load_tum(d / "t.txt")
    np.testing.assert_array_equal(back.timestamps, t)  # no sub-µs row lost or merged
    assert len(back) == t.size


def test_tum_beyond_nanoseconds_has_no_exact_stamps(tmp_path):
    path = tmp_path / "t.txt"
    path.write_text("1.0000000001 0 0 0 0 0 0 1\n1.0000000002 0 0 0 0 0 0 1\n")
    traj = load_tum(path)
    assert traj.stamps_ns is None and len(traj) == 2
    assert "no exact stamps" in traj.report.time_source


def test_save_tum_precision(tmp_path):
    poses = _poses(4)
    t = np.arange(4.0)
    for bad in (0, 3, 18, 2.5, True, "6"):
        with pytest.raises(ValueError, match="precision"):
            save_tum(tmp_path / "t.txt", t, poses, precision=bad)
    save_tum(tmp_path / "t.txt", t, poses, precision=np.int64(4))
    back = load_tum(tmp_path / "t.txt")
    angle = np.asarray(_angle(back.poses, poses))
    assert np.all(angle < 2e-4)  # the documented bound at 4 digits
    np.testing.assert_allclose(back.poses.translation, poses.translation, atol=5e-5)
    bad = SE3(poses.rotation, poses.translation.at[2, 1].set(jnp.nan))
    with pytest.raises(ValueError, match="pose 2 is not"):
        save_tum(tmp_path / "t.txt", t, bad)


def _angle(a, b):
    from lie import geodesic_distance

    return geodesic_distance(a.rotation, b.rotation)


# ---- bad input --------------------------------------------------------------------------


@pytest.mark.parametrize("loader", [load_tum, load_euroc, load_kitti])
@pytest.mark.parametrize("dtype", [np.int32, int, np.bool_, np.complex64])
def test_loaders_refuse_non_float_dtypes(loader, dtype):
    with pytest.raises(ValueError, match="`dtype` must be a floating dtype"):
        loader(EMBEDDED, dtype=dtype)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("scale", [1e200, 1e-200])
def test_extreme_quaternions_keep_their_rotation(tmp_path, dtype, scale):
    q = np.array([0.2, -0.4, 0.5, 0.74])  # xyzw, not unit
    path = tmp_path / "t.txt"
    path.write_text(f"1.0 1 2 3 {' '.join(repr(float(v * scale)) for v in q)}\n")
    traj = load_tum(path, dtype=dtype)
    assert traj.poses.dtype == dtype
    want = Rotation.from_quat(q).as_matrix()
    tol = 1e-6 if dtype == np.float32 else 1e-13
    np.testing.assert_allclose(traj.poses.rotation.as_matrix()[0], want, atol=tol)
    assert traj.report.max_norm_error > 0.5  # the report shows how far from unit it was


def test_float32_overflow_is_refused(tmp_path):
    path = tmp_path / "t.txt"
    path.write_text("1.0 0 0 0 0 0 0 1\n2.0 1e39 0 0 0 0 0 1\n")
    with pytest.raises(TrajectoryFileError, match=r":2: a position value does not fit in float32"):
        load_tum(path, dtype=np.float32)
    assert load_tum(path).poses.translation[1, 0] == 1e39


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"# a header\n\x00\x01\x02 binary\n", r":2: NUL byte: this is a binary file"),
        (
            "# caf\u00e9 latin-1\n1.0 0 0 0 0 0 0 1\n".encode("latin-1"),
            r":1: not UTF-8 text \(byte 0xe9",
        ),
        (b"\x89PNG\r\n\x1a\n", r":1: not UTF-8 text \(byte 0x89"),
    ],
)
def test_binary_and_latin1_files(tmp_path, content, message):
    path = tmp_path / "bad.txt"
    path.write_bytes(content)
    for loader in (load_tum, load_kitti):
        with pytest.raises(TrajectoryFileError, match=message) as err:
            loader(path)
        assert str(path) in str(err.value)


def test_utf8_bom_and_crlf(tmp_path):
    path = tmp_path / "t.txt"
    path.write_bytes("\ufeff# header\r\n1.5 0 0 0 0 0 0 1\r\n".encode())
    traj = load_tum(path)
    assert traj.stamps_ns.tolist() == [1_500_000_000]


@pytest.mark.parametrize(
    ("stamp", "message"),
    [
        ("99999999999999999999999", r":2: timestamp '9+' does not fit in int64 nanoseconds"),
        ("1403636579.758", r":2: EuRoC timestamps are integer nanoseconds, got '1403636579.758'"),
    ],
)
def test_euroc_bad_stamps(tmp_path, stamp, message):
    path = tmp_path / "data.csv"
    path.write_text(EUROC_HEADER + f"{stamp},0,0,0,1,0,0,0\n")
    with pytest.raises(TrajectoryFileError, match=message) as err:
        load_euroc(path)
    assert str(path) in str(err.value)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("", "no data lines"),
        ("# only a comment\n", "no data lines"),
        ("1.0 0 0 0 0 0 0\n", r":1: expected 8 columns .*got 7"),
        ("1.0 0 0 0 0 0 0 1\n2.0 0 0 x 0 0 0 1\n", r":2: could not read 'x' as a number"),
        ("1.0 0 0 0 0 0 0 0\n", r":1: zero quaternion"),
        ("1.0 0 0 0 0 0 0 1 5\n", r"expected 8 columns"),
        ("1.0 0 0 nan 0 0 0 1\n", r":1: non-finite value"),
        ("1.0 0 0 0 0 0 0 1\n2.0 inf 0 0 0 0 0 1\n", r":2: non-finite value"),
    ],
)
def test_malformed_files(tmp_path, content, message):
    path = tmp_path / "bad.txt"
    path.write_text(content)
    with pytest.raises(TrajectoryFileError, match=message) as err:
        load_tum(path)
    assert str(path) in str(err.value)


def test_missing_file_and_bad_policy(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nope\.txt"):
        load_tum(tmp_path / "nope.txt")
    with pytest.raises(ValueError, match="duplicates"):
        load_tum(EMBEDDED, duplicates="average")
    with pytest.raises(ValueError, match="gap_factor"):
        load_tum(EMBEDDED, gap_factor=-1)
    with pytest.raises(TrajectoryFileError, match="is a directory"):
        load_tum(tmp_path)


# ---- KITTI ------------------------------------------------------------------------------


def test_kitti_round_trip_and_times(tmp_path):
    poses = _poses(6, seed=3)
    save_kitti(tmp_path / "p.txt", poses)
    lines = (tmp_path / "p.txt").read_text().splitlines()
    assert len(lines) == 6 and all(len(ln.split()) == 12 for ln in lines)
    traj = load_kitti(tmp_path / "p.txt")
    np.testing.assert_array_equal(traj.timestamps, np.arange(6.0))
    assert traj.stamps_ns is None and "frame indices" in traj.report.time_source
    assert "frame indices" in str(traj.report)
    np.testing.assert_allclose(traj.poses.as_matrix(), poses.as_matrix(), atol=1e-9)
    assert traj.report.max_norm_error < 1e-8
    # Times as an array, and as a file written exactly beside the poses.
    t = 0.1 * np.arange(6) + 1e9
    with_t = load_kitti(tmp_path / "p.txt", timestamps=t)
    np.testing.assert_array_equal(with_t.timestamps, t)
    ns = 1_300_000_000_000_000_000 + 33_333_333 * np.arange(6)
    save_kitti(
        tmp_path / "q.txt", Trajectory(None, poses, stamps_ns=ns), times_path=tmp_path / "t.txt"
    )
    back = load_kitti(tmp_path / "q.txt", timestamps=tmp_path / "t.txt")
    np.testing.assert_array_equal(back.stamps_ns, ns)
    with pytest.raises(ValueError, match=r"`timestamps` must have shape \(6,\)"):
        load_kitti(tmp_path / "p.txt", timestamps=t[:5])
    with pytest.raises(ValueError, match="finite"):
        load_kitti(tmp_path / "p.txt", timestamps=np.full(6, np.nan))
    with pytest.raises(ValueError, match="times_path"):
        save_kitti(tmp_path / "q.txt", poses, times_path=tmp_path / "t.txt")


def test_kitti_projects_printed_rotations_and_refuses_others(tmp_path):
    r = Rotation.from_rotvec([0.3, -0.2, 0.9]).as_matrix()
    noisy = r + 2e-5 * np.random.default_rng(0).normal(size=(3, 3))  # few printed digits
    row = np.concatenate([noisy, [[1.0], [2.0], [3.0]]], axis=1).reshape(12)
    path = tmp_path / "p.txt"
    path.write_text(" ".join(f"{v:.6e}" for v in row) + "\n")
    traj = load_kitti(path)
    m = np.asarray(traj.poses.rotation.as_matrix())[0]
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(m, r, atol=1e-4)
    assert 1e-6 < traj.report.max_norm_error < 1e-3
    reflection = np.concatenate([-r, [[1.0], [2.0], [3.0]]], axis=1).reshape(12)
    path.write_text(" ".join(map(str, row)) + "\n" + " ".join(map(str, reflection)) + "\n")
    with pytest.raises(TrajectoryFileError, match=r":2: the 3×3 block is not a rotation \(det -1"):
        load_kitti(path)
    path.write_text("1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(TrajectoryFileError, match=r":1: expected 12 columns"):
        load_kitti(path)


# ---- the Trajectory container ----------------------------------------------------------


def test_trajectory_indexing_keeps_parts_consistent():
    traj = load_tum(EMBEDDED)
    n = len(traj)
    for sub, rows in [
        (traj[10:20], np.arange(10, 20)),
        (traj[::7], np.arange(0, n, 7)),
        (traj[-5:], np.arange(n - 5, n)),
        (traj[np.arange(n) % 3 == 0], np.arange(0, n, 3)),
        (traj[np.array([1, 5, 9])], np.array([1, 5, 9])),
        (traj[np.array([-2, -1])], np.array([n - 2, n - 1])),
    ]:
        assert len(sub) == rows.size
        np.testing.assert_array_equal(sub.timestamps, traj.timestamps[rows])
        np.testing.assert_array_equal(sub.stamps_ns, traj.stamps_ns[rows])
        np.testing.assert_array_equal(
            sub.poses.rotation.wxyz, np.asarray(traj.poses.rotation.wxyz)[rows]
        )
        np.testing.assert_array_equal(
            sub.poses.translation, np.asarray(traj.poses.translation)[rows]
        )
        assert sub.report.history[-1].startswith(("rows", "mask", f"{rows.size} of"))
        assert sub.report.path == traj.report.path
    assert traj[5:5].timestamps.shape == (0,) and "0 rows" in repr(traj[5:5])
    with pytest.raises(TypeError, match=r"traj\[3:3\+1\] is one row"):
        traj[3]
    with pytest.raises(TypeError, match="not iterable"):
        iter(traj)
    with pytest.raises(ValueError, match="reverse time"):
        traj[::-1]
    with pytest.raises(ValueError, match="strictly increasing"):
        traj[np.array([3, 1])]
    with pytest.raises(IndexError, match="out of bounds"):
        traj[np.array([0, n])]
    with pytest.raises(IndexError, match="boolean mask must have shape"):
        traj[np.ones(5, bool)]
    with pytest.raises(TypeError, match="1-D integer array"):
        traj[np.array([0.5])]
    # The arrays are read-only, so the parts cannot drift apart.
    with pytest.raises(ValueError, match="read-only"):
        traj.timestamps[0] = 0.0


def test_crop_and_repr():
    traj = load_tum(EMBEDDED)
    t = traj.timestamps
    c = traj.crop(t[100], t[199])
    assert len(c) == 100 and c.timestamps[0] == t[100] and c.timestamps[-1] == t[199]
    assert "crop" in c.report.history[-1] and c.report.gaps == ()
    assert len(traj.crop(t_end=t[9])) == 10 and len(traj.crop(t_start=t[-3])) == 3
    with pytest.raises(ValueError, match="keeps no row: the trajectory spans"):
        traj.crop(0.0, 10.0)  # relative seconds on epoch-stamped data
    with pytest.raises(ValueError, match="is after"):
        traj.crop(t[5], t[4])
    with pytest.raises(ValueError, match="finite"):
        traj.crop(np.nan)
    r = repr(traj)
    assert len(r) < 250, r
    for part in ("3000 rows", "30.09 s", "100 Hz", "exact ns", "1 gaps"):
        assert part in r


def test_trajectory_from_arrays():
    poses = _poses(4)
    traj = Trajectory(np.array([0.0, 0.1, 0.2, 1.0]), poses)
    assert traj.stamps_ns is None and traj.report.format == "arrays" and len(traj.report.gaps) == 1
    from_ns = Trajectory(None, poses, stamps_ns=np.array([0, 10**8, 2 * 10**8, 10**9]))
    np.testing.assert_array_equal(from_ns.timestamps, traj.timestamps)
    with pytest.raises(ValueError, match="disagree at index 3"):
        Trajectory(np.array([0.0, 0.1, 0.2, 0.6]), poses, stamps_ns=from_ns.stamps_ns)
    with pytest.raises(ValueError, match="must be sorted: index 2"):
        Trajectory(np.array([0.0, 0.2, 0.1, 0.3]), poses)
    with pytest.raises(ValueError, match="must be finite: index 1"):
        Trajectory(np.array([0.0, np.nan, 0.1, 0.3]), poses)
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        Trajectory(np.zeros(3), poses)
    with pytest.raises(ValueError, match="integers"):
        Trajectory(None, poses, stamps_ns=np.zeros(4))
    with pytest.raises(ValueError, match="SE3 of batch shape"):
        Trajectory(np.zeros(4), poses.rotation)
    with pytest.raises(TypeError, match="traced"):
        jax.jit(lambda t: Trajectory(t, poses).timestamps)(jnp.zeros(4))


def test_interpolate_screw_motion():
    traj = load_tum(EMBEDDED)[:50]
    t = traj.timestamps
    same = traj.interpolate(traj)
    np.testing.assert_allclose(same.poses.as_matrix(), traj.poses.as_matrix(), atol=1e-9)
    np.testing.assert_array_equal(same.stamps_ns, traj.stamps_ns)
    mid = 0.5 * (t[:-1] + t[1:])
    out = traj.interpolate(mid)
    # Screw motion halfway: T_k exp(½ log(T_k⁻¹ T_k+1)).
    a, b = traj.poses[:-1], traj.poses[1:]
    want = a @ SE3.exp(0.5 * (a.inverse() @ b).log())
    np.testing.assert_allclose(out.poses.as_matrix(), want.as_matrix(), atol=1e-6)
    assert "interpolated" in out.report.history[-1]
    outside = traj.interpolate(np.array([t[0] - 1.0, t[-1] + 1.0]))
    assert np.all(np.isnan(outside.poses.translation))
    assert np.all(np.isnan(outside.poses.rotation.wxyz))
    with pytest.raises(ValueError, match="sorted"):
        traj.interpolate(mid[::-1])


def test_interpolate_extrapolation_policies():
    traj = load_tum(EMBEDDED)[:20]
    t, m = traj.timestamps, np.asarray(traj.poses.as_matrix())
    before, after = t[0] - 0.5, t[-1] + 0.5
    clamped = traj.interpolate(np.array([before, after]), extrapolate="clamp")
    np.testing.assert_allclose(clamped.poses.as_matrix(), m[[0, -1]], atol=1e-9)
    # "extrapolate": the end segments' screw motions continued.
    out = traj.interpolate(np.array([before, after]), extrapolate="extrapolate")
    ends = [(0, 1, (before - t[0]) / (t[1] - t[0])), (-2, -1, (after - t[-2]) / (t[-1] - t[-2]))]
    for k, (i, j, tau) in enumerate(ends):
        a, b = traj.poses[i], traj.poses[j]
        want = a @ SE3.exp(tau * (a.inverse() @ b).log())
        np.testing.assert_allclose(out.poses[k].as_matrix(), want.as_matrix(), atol=1e-6)
    with pytest.raises(ValueError, match="extrapolate"):
        traj.interpolate(t[:2], extrapolate="wrap")


def test_interpolate_times_stamps_and_refusals():
    traj = load_tum(EMBEDDED)[:20]
    t = traj.timestamps
    out = traj.interpolate(t[3:6] + 1e-3, extrapolate="clamp")
    np.testing.assert_array_equal(out.timestamps, t[3:6] + 1e-3)
    assert out.poses.batch_shape == (3,) and out.poses.dtype == traj.poses.dtype
    assert out.stamps_ns is None and "interpolated at 3 times" in out.report.history[-1]
    other = traj[5:8]
    at = traj.interpolate(other)
    np.testing.assert_array_equal(at.stamps_ns, other.stamps_ns)
    np.testing.assert_allclose(at.poses.as_matrix(), other.poses.as_matrix(), atol=1e-9)
    repeated = Trajectory(np.array([0.0, 1.0, 1.0]), _poses(3))
    with pytest.raises(ValueError, match="strictly increasing timestamps"):
        repeated.interpolate(np.array([0.5]))
    with pytest.raises(ValueError, match=r"shape \(M,\)"):
        traj.interpolate(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="at least 2 rows"):
        traj[:1].interpolate(t[:1])
