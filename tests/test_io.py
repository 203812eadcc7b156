"""Trajectory files: the real TUM data (gaps, repeated stamps, sign flips), EuRoC, bad input."""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lie import SE3, SO3
from lie.io import TrajectoryFileError, load_euroc, load_tum, save_tum

ROOT = Path(__file__).resolve().parents[1]
EMBEDDED = ROOT / "examples" / "data" / "freiburg1_xyz-groundtruth.txt"
SHARED = ROOT.parent / "shared" / "data"
needs_shared = pytest.mark.skipif(
    not (SHARED / "fr2_desk_groundtruth.txt").exists(), reason="../shared/data not present"
)


def test_embedded_tum_file():
    traj = load_tum(EMBEDDED)
    assert len(traj) == 3000 and traj.poses.batch_shape == (3000,)
    raw = np.loadtxt(EMBEDDED, comments="#")
    np.testing.assert_array_equal(traj.timestamps, raw[:, 0])
    np.testing.assert_allclose(traj.poses.translation, raw[:, 1:4])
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
    assert "3000 rows" in str(rep)


@needs_shared
def test_fr2_desk_gap_and_repeated_timestamp():
    path = SHARED / "fr2_desk_groundtruth.txt"
    traj = load_tum(path)
    rep = traj.report
    assert rep.rows == 20957
    # The repeated timestamp at lines 10862–10863 (README of the data).
    assert any(abs(t - 1311868229.5760) < 1e-6 and line == 10862 for t, line in rep.repeated)
    assert rep.dropped == len(rep.repeated) >= 1
    assert np.all(np.diff(traj.timestamps) > 0)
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


def test_euroc(tmp_path):
    rng = np.random.default_rng(0)
    q = Rotation.random(5, random_state=1).as_quat()  # xyzw
    p = rng.normal(size=(5, 3))
    ns = 1403636579758555392 + np.arange(5) * 5_000_000
    header = "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_x, v_y, v_z\n"
    lines = [
        f"{ns[i]},{p[i, 0]},{p[i, 1]},{p[i, 2]},{q[i, 3]},{q[i, 0]},{q[i, 1]},{q[i, 2]},0,0,0\n"
        for i in range(5)
    ]
    path = tmp_path / "data.csv"
    path.write_text(header + "".join(lines))
    traj = load_euroc(path)
    # float64 seconds resolve ~0.24 µs at current epoch times.
    np.testing.assert_allclose(np.diff(traj.timestamps), 0.005, atol=5e-7)
    np.testing.assert_allclose(
        traj.poses.rotation.as_matrix(), Rotation.from_quat(q).as_matrix(), atol=1e-12
    )
    np.testing.assert_allclose(traj.poses.translation, p)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("", "no data lines"),
        ("# only a comment\n", "no data lines"),
        ("1.0 0 0 0 0 0 0\n", r":1: expected 8 columns .*got 7"),
        ("1.0 0 0 0 0 0 0 1\n2.0 0 0 x 0 0 0 1\n", r":2: could not read 'x' as a number"),
        ("1.0 0 0 0 0 0 0 0\n", r":1: zero quaternion"),
        ("1.0 0 0 0 0 0 0 1 5\n", r"expected 8 columns"),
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
