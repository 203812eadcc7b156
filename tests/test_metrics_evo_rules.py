"""evo's rules in `lie.metrics` without evo installed: relations and their names and
units, the path length, the float64 host copy of loaded poses, the same numbers with
``jax_enable_x64`` on and off (two subprocesses on a small file), and the pair rules
against evo's own filter functions when evo is there (random data with ties)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import lie.align
import lie.io
import lie.metrics
import lie.offset
import lie.trajectory
from lie import _pairs
from lie.io import load_tum
from lie.metrics import (
    DEFAULT_MAX_DT,
    PAIR_SELECTIONS,
    RELATION_UNITS,
    RELATIONS,
    ape,
    path_length,
    rpe,
)

ROOT = Path(__file__).resolve().parents[1]


def _write_pair(directory, n=120, seed=3):
    """A reference and a noisy, shifted, scaled estimate as TUM files (float64 digits)."""
    rng = np.random.default_rng(seed)
    t = 1311868164.0 + 0.05 * np.arange(n)
    rv = np.cumsum(rng.normal(0, 0.05, (n, 3)), axis=0)
    p = np.cumsum(rng.normal(0, 0.03, (n, 3)), axis=0)
    q = Rotation.from_rotvec(rv).as_quat()  # xyzw
    noise = Rotation.from_rotvec(rng.normal(0, 0.01, (n, 3)))
    q_est = (Rotation.from_quat(q) * noise).as_quat()
    p_est = 0.8 * p + rng.normal(0, 0.004, (n, 3)) + [1.0, -2.0, 0.5]
    paths = []
    for name, qq, pp, dt in (("ref", q, p, 0.0), ("est", q_est, p_est, 0.003)):
        rows = [
            f"{ti + dt:.6f} " + " ".join(f"{v:.9f}" for v in (*pi, *qi))
            for ti, pi, qi in zip(t, pp, qq, strict=True)
        ]
        path = Path(directory) / f"{name}.txt"
        path.write_text("\n".join(rows) + "\n")
        paths.append(path)
    return paths


CASES = [
    ("ape", dict(relation="translation", align="se3")),
    ("ape", dict(relation="rotation_angle_rad", align="sim3")),
    ("ape", dict(relation="full_transformation", align="origin")),
    ("rpe", dict(delta=0.2, delta_unit="m", relation="rotation_part", all_pairs=True)),
    ("rpe", dict(delta=5.0, delta_unit="deg", relation="point_distance_error_ratio")),
    ("rpe", dict(delta=4.0, delta_unit="deg", relation="translation_part", all_pairs=True)),
]


def _numbers(ref_path, est_path):
    """Every case's errors (repr of each float, so the comparison is exact)."""
    ref, est = load_tum(ref_path), load_tum(est_path)
    out = {}
    for k, (what, kwargs) in enumerate(CASES):
        kw = dict(kwargs)
        if what == "ape":
            r = ape(ref, est, **kw)
        else:
            r = rpe(ref, est, kw.pop("delta"), kw.pop("delta_unit"), **kw)
        out[str(k)] = [repr(float(e)) for e in r.errors] + [repr(r.stats.rmse)]
    out["path"] = repr(path_length(ref))
    out["dtype"] = str(ref.poses.dtype)
    return out


def test_same_numbers_with_x64_on_and_off(tmp_path):
    ref, est = _write_pair(tmp_path)
    procs = {}
    for flag in ("1", "0"):
        env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
        env["JAX_ENABLE_X64"] = flag
        out = tmp_path / f"x64_{flag}.json"
        cmd = [sys.executable, __file__, str(ref), str(est), str(out)]
        procs[flag] = (subprocess.Popen(cmd, cwd=ROOT, env=env, stderr=subprocess.PIPE), out)
    results = {}
    for flag, (proc, out) in procs.items():
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err.decode()
        results[flag] = json.loads(out.read_text())
    on, off = results["1"], results["0"]
    assert (on.pop("dtype"), off.pop("dtype")) == ("float64", "float32")
    assert on == off
    # And the same as this process computes.
    here = _numbers(ref, est)
    here.pop("dtype")
    assert here == on


def test_loaded_poses_keep_their_float64_values(tmp_path):
    ref_path, _ = _write_pair(tmp_path)
    f32 = load_tum(ref_path, dtype=np.float32)
    f64 = load_tum(ref_path, dtype=np.float64)
    q32, p32 = f32.host_poses
    q64, p64 = f64.host_poses
    np.testing.assert_array_equal(q32, q64)
    np.testing.assert_array_equal(p32, p64)
    assert p32.dtype == np.float64 and not p32.flags.writeable
    # The file's digits, exactly (parsed as float64).
    first = [float(v) for v in ref_path.read_text().split("\n")[0].split()[1:4]]
    np.testing.assert_array_equal(p32[0], first)
    # Rows, crops and matches keep them; the metrics give float64-exact numbers.
    np.testing.assert_array_equal(f32[5:9].host_poses[1], p64[5:9])
    assert ape(f32, f64).stats.max < 1e-12
    # Built from arrays: the poses converted.
    built = lie.trajectory.Trajectory(f32.timestamps, f32.poses)
    np.testing.assert_array_equal(built.host_poses[1], np.asarray(f32.poses.translation))


def test_kitti_keeps_float64_rotations(tmp_path):
    rng = np.random.default_rng(5)
    r = Rotation.from_rotvec(rng.normal(0, 1.0, (6, 3))).as_matrix()
    m = r + rng.normal(0, 1e-4, r.shape)  # printed with few digits: nearly orthonormal
    t = rng.normal(0, 5.0, (6, 3))
    rows = [
        " ".join(f"{v:.6f}" for v in np.hstack([mi, ti[:, None]]).ravel())
        for mi, ti in zip(m, t, strict=True)
    ]
    path = tmp_path / "poses.txt"
    path.write_text("\n".join(rows) + "\n")
    f32 = lie.io.load_kitti(path, dtype=np.float32)
    f64 = lie.io.load_kitti(path, dtype=np.float64)
    np.testing.assert_array_equal(f32.host_poses[0], f64.host_poses[0])
    # The nearest rotation (polar factor), as the float64 poses hold it.
    np.testing.assert_allclose(f32.host_poses[0], np.asarray(f64.poses.rotation.wxyz), atol=1e-12)
    read = np.loadtxt(path).reshape(-1, 3, 4)
    u, _, vt = np.linalg.svd(read[:, :, :3])
    polar = Rotation.from_matrix(u @ vt).as_quat()[:, [3, 0, 1, 2]]
    polar *= np.sign(polar[:, :1])
    np.testing.assert_allclose(f32.host_poses[0], polar, atol=1e-12)
    np.testing.assert_array_equal(f32.host_poses[1], read[:, :, 3])


def test_relation_names_units_and_aliases(tmp_path):
    ref, est = (load_tum(p) for p in _write_pair(tmp_path))
    assert set(RELATION_UNITS) == set(RELATIONS)
    assert RELATION_UNITS["point_distance_error_ratio"] == "%"
    assert RELATION_UNITS["rotation_angle_rad"] == "rad"
    assert RELATION_UNITS["rotation_part"] == ""
    for ours, evos in [
        ("translation", "translation_part"),
        ("rotation_angle", "rotation_angle_deg"),
        ("full", "full_transformation"),
        ("translation", "point_distance"),
    ]:
        a, b = ape(ref, est, relation=ours), ape(ref, est, relation=evos)
        np.testing.assert_array_equal(a.errors, b.errors)
        assert b.relation == evos and b.unit == RELATION_UNITS[evos]
    deg = ape(ref, est, relation="rotation_angle").errors
    rad = ape(ref, est, relation="rotation_angle_rad").errors
    np.testing.assert_allclose(np.deg2rad(deg), rad, rtol=1e-14)
    # ‖R − I‖_F from the matrices, against the angle form.
    res = ape(ref, est, relation="rotation_part")
    e = np.linalg.inv(_mats(res.estimate)) @ _mats(res.reference)
    fro = np.linalg.norm(e[:, :3, :3] - np.eye(3), axis=(1, 2))
    np.testing.assert_allclose(res.errors, fro, rtol=1e-6)
    with pytest.raises(ValueError, match="RPE only"):
        ape(ref, est, relation="point_distance_error_ratio")
    # RPE point distances, by hand.
    r = rpe(ref, est, 3, "frames", relation="point_distance")
    i, j = r.pairs.T
    pr = np.asarray(r.reference.translation, np.float64)
    pe = np.asarray(r.estimate.translation, np.float64)
    d_ref = np.linalg.norm(pr[i] - pr[j], axis=-1)
    d_est = np.linalg.norm(pe[i] - pe[j], axis=-1)
    np.testing.assert_allclose(r.errors, np.abs(d_ref - d_est), rtol=1e-5, atol=1e-9)
    ratio = rpe(ref, est, 3, "frames", relation="point_distance_error_ratio")
    np.testing.assert_allclose(ratio.errors, 100 * np.abs(d_ref - d_est) / d_ref, rtol=1e-5)
    assert ratio.unit == "%" and "%" in str(ratio)


def _mats(poses):
    q = np.asarray(poses.rotation.wxyz, np.float64)
    m = np.tile(np.eye(4), (q.shape[0], 1, 1))
    m[:, :3, :3] = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
    m[:, :3, 3] = np.asarray(poses.translation, np.float64)
    return m


def test_path_length(tmp_path):
    ref = load_tum(_write_pair(tmp_path)[0])
    p = np.loadtxt(tmp_path / "ref.txt")[:, 1:4]
    expected = sum(np.linalg.norm(p[k + 1] - p[k]) for k in range(len(p) - 1))
    assert path_length(ref) == pytest.approx(expected, rel=1e-13)
    assert ref.path_length == path_length(ref)
    assert path_length(ref.poses) == pytest.approx(expected, rel=1e-6)
    assert path_length(p) == pytest.approx(expected, rel=1e-13)
    assert path_length(p[:1]) == 0.0
    with pytest.raises(ValueError, match="positions"):
        path_length(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        path_length(np.array([[0.0, 0, 0], [np.nan, 0, 0]]))


def test_defaults_and_options():
    assert DEFAULT_MAX_DT == 0.01 and PAIR_SELECTIONS == ("evo", "nearest")
    for fn in (ape, rpe, lie.align.estimate_offset, lie.align.associate_trajectories):
        import inspect

        assert inspect.signature(fn).parameters["max_dt"].default == 0.01, fn
    assert inspect.signature(rpe).parameters["pair_selection"].default == "evo"


def test_rpe_option_errors(tmp_path):
    ref, est = (load_tum(p) for p in _write_pair(tmp_path))
    with pytest.raises(ValueError, match="pair_selection"):
        rpe(ref, est, 1, pair_selection="all")
    with pytest.raises(ValueError, match="at most 180"):
        rpe(ref, est, 200.0, "deg", all_pairs=True)
    with pytest.raises(ValueError, match="gives no pose pair"):
        rpe(ref, est, 1000.0, "m")


@pytest.mark.parametrize("module", [lie.align, lie.metrics, lie.io, lie.offset, lie.trajectory])
def test_dir_shows_public_names(module):
    assert dir(module) == sorted(module.__all__) or dir(module) == list(module.__all__)
    assert not [n for n in dir(module) if n.startswith("_")]


def _random_poses(rng, n, ties):
    rv = np.cumsum(rng.normal(0, 0.08, (n, 3)), axis=0)
    p = np.cumsum(rng.normal(0, 0.05, (n, 3)), axis=0)
    if ties:  # standing still: repeated positions and rotations
        for k in rng.choice(n - 1, n // 4, replace=False):
            p[k + 1], rv[k + 1] = p[k], rv[k]
    m = np.tile(np.eye(4), (n, 1, 1))
    m[:, :3, :3] = Rotation.from_rotvec(rv).as_matrix()
    m[:, :3, 3] = p
    return m


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pairs_equal_evos_filters(seed):
    filters = pytest.importorskip("evo.core.filters", reason="evo is not installed")
    rng = np.random.default_rng(seed)
    m = _random_poses(rng, 60, ties=seed > 0)
    r, p = m[:, :3, :3], m[:, :3, 3]
    q = np.asarray(Rotation.from_matrix(r).as_quat()[:, [3, 0, 1, 2]])
    poses = list(m)
    chooser = (r, p, q, None)
    for all_pairs in (False, True):
        for delta in (0.1, 0.3):
            want = filters.filter_pairs_by_path(poses, delta, 0.1 * delta, all_pairs)
            got = _pairs.select("m", delta, all_pairs, 0.1, "evo", chooser)
            assert got.tolist() == [list(x) for x in want], (all_pairs, delta)
        for delta, unit in ((10.0, "deg"), (0.3, "rad")):
            want = filters.filter_pairs_by_angle(
                poses, delta, 0.1 * delta, unit == "deg", all_pairs
            )
            got = _pairs.select(unit, delta, all_pairs, 0.1, "evo", chooser)
            assert got.tolist() == [list(x) for x in want], (all_pairs, delta, unit)
        for delta in (1, 7):
            want = filters.filter_pairs_by_index(poses, delta, all_pairs)
            got = _pairs.select("frames", delta, all_pairs, 0.1, "evo", chooser)
            assert got.tolist() == [list(x) for x in want]


if __name__ == "__main__":
    Path(sys.argv[3]).write_text(json.dumps(_numbers(sys.argv[1], sys.argv[2])))
