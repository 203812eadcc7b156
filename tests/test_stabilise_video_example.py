"""examples/stabilise_video.py --quick on the embedded excerpt: its claims, from its files."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "stabilise_video.py"
FIRST, LAST = 99, 110  # the excerpt's frames
KNOWN = np.array([[0.0, -1, 0], [-1, 0, 0], [0, 0, -1]])


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    pytest.importorskip("cv2")
    pytest.importorskip("imageio")
    pytest.importorskip("matplotlib")
    out = tmp_path_factory.mktemp("stabilise_video")
    env = {**os.environ, "LIETRAJ_COMPILATION_CACHE": "0"}
    proc = subprocess.run(
        [sys.executable, str(EXAMPLE), "--quick", "--out", str(out)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, json.loads((out / "metrics.json").read_text()), proc.stdout


def test_files(run):
    import cv2

    out, metrics, _ = run
    aligned = sorted((out / "aligned").glob("*.png"))
    stabilised = sorted((out / "stabilised").glob("*.png"))
    assert [p.name for p in aligned] == sorted(f"{k}.png" for k in range(FIRST, LAST))
    assert [p.name for p in stabilised] == sorted(f"{k}.png" for k in range(FIRST, LAST + 1))
    for p in aligned + stabilised:
        img = cv2.imread(str(p))
        assert img.shape == (600, 800, 3) and img.dtype == np.uint8
    assert (out / "side_by_side.gif").stat().st_size > 10_000
    assert (out / "stabilise_video.png").stat().st_size > 10_000
    assert metrics["frames"] == [FIRST, LAST]


def test_alignment_and_stabilisation_claims(run):
    out, m, stdout = run
    pairs = m["pairs"]
    assert [q["k"] for q in pairs] == list(range(FIRST, LAST))
    before = np.mean([q["psnr_before_db"] for q in pairs])
    after = np.mean([q["psnr_after_db"] for q in pairs])
    assert after > before + 1.0  # the warp explains much of the motion
    assert np.isclose(after, m["mean_psnr_after_db"])
    assert 1.0 <= m["zoom"] <= 1.2
    assert m["black_fraction_max"] <= 0.01
    assert m["jitter_out_px"] < m["jitter_in_px"]
    # The PSNR of the written PNG files, recomputed here with the data README's function.
    import cv2

    sys.path.insert(0, str(EXAMPLE.parent))
    from stabilise_video import psnr

    frames = ROOT / "examples" / "data" / "phone_gyro" / "frames"
    k = pairs[3]["k"]
    warped = cv2.imread(str(out / "aligned" / f"{k}.png"))
    target = cv2.imread(str(frames / f"RE_frame-{k + 1}.jpg"))
    assert np.isclose(psnr(warped, target), pairs[3]["psnr_after_db"])
    assert "aligned PSNR" in stdout


def test_calibration_claims(run):
    _, m, _ = run
    c = m["calibration"]
    assert c["converged"]
    for key in ("time_offset_sigma_s", "readout_sigma_s"):
        assert np.isfinite(c[key]) and c[key] > 0
    assert np.all(np.isfinite(c["gyro_to_camera_sigma_rad"] + c["gyro_bias_sigma"]))
    assert abs(c["time_offset_s"]) <= 0.1 and 0 <= c["readout_s"] <= c["readout_max_s"]
    r = np.asarray(c["gyro_to_camera"])
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-6)
    # Twelve frames with 150 tracks each pin the axes to a few degrees only (the full
    # 52 frames: within 0.3°): the nearest signed permutation is the source's mapping.
    np.testing.assert_array_equal(np.round(r), KNOWN)
    assert m["known_gyro_to_camera_angle_deg"] < 5.0
