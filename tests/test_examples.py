"""Every example runs in --quick mode and its own claim holds (what CI checks)."""

import importlib.util
import sys
from pathlib import Path

import pytest
from common import DATA

# One xdist worker runs every test that fits a B-spline, so they share its compilation
# (fit_bspline pads problems to shape buckets for exactly this).
pytestmark = pytest.mark.xdist_group("bspline")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SHARED = DATA


def _load(name):
    if str(EXAMPLES) not in sys.path:
        sys.path.insert(0, str(EXAMPLES))
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_quickstart(capsys):
    _load("quickstart").main()
    assert "fitted rotation vector" in capsys.readouterr().out


def test_smooth_trajectory(tmp_path):
    res = _load("smooth_trajectory").main(
        ["--quick", "--out", str(tmp_path), "--means", "quaternion", "chordal", "geodesic"]
    )
    before = res["before"]
    for method in ("quaternion", "chordal", "geodesic", "bspline"):
        assert res[method]["rot_rmse_deg"] < 0.6 * before["rot_rmse_deg"], method
        assert res[method]["trans_rmse_cm"] < 0.6 * before["trans_rmse_cm"], method
    assert Path(res["figure"]).stat().st_size > 10_000


@pytest.mark.skipif(not (SHARED / "fr2_desk_ORB.txt").exists(), reason="../shared/data absent")
def test_smooth_trajectory_on_a_real_estimate(tmp_path):
    res = _load("smooth_trajectory").main(
        [
            "--quick",
            "--out",
            str(tmp_path),
            "--trajectory",
            str(SHARED / "fr2_desk_groundtruth.txt"),
            "--estimate",
            str(SHARED / "fr2_desk_ORB.txt"),
        ]
    )
    # A real, metric-scale estimate: about 1 cm and 1° after alignment (data README). Its
    # error is drift: the σ chosen from the data must not make it worse by more than 1 %.
    before = res["before"]
    assert before["trans_rmse_cm"] < 3.0 and before["rot_rmse_deg"] < 3.0
    assert res["quaternion"]["trans_rmse_cm"] <= 1.01 * before["trans_rmse_cm"]
    assert res["quaternion"]["rot_rmse_deg"] <= 1.01 * before["rot_rmse_deg"]
    assert res["bspline"]["trans_rmse_cm"] < 1.5 * before["trans_rmse_cm"]


def test_fit_spline(tmp_path):
    res = _load("fit_spline").main(["--quick", "--out", str(tmp_path)])
    o, b = res["B-spline, optimistix LM"], res["B-spline, banded LM (default)"]
    assert abs(o["cost"] - b["cost"]) <= 1e-6 * b["cost"]  # same optimum, two solvers
    assert b["rot_rmse_deg"] < 0.7 * res["before"]["rot_rmse_deg"]
    assert b["trans_rmse_cm"] < 0.7 * res["before"]["trans_rmse_cm"]
    assert Path(res["figure"]).exists()


def test_upsample(tmp_path):
    res = _load("upsample").main(["--quick", "--out", str(tmp_path)])
    slerp = res["slerp (piecewise)"]["rot_rmse_deg"]
    for name in ("Squad (Shoemake)", "Park-Ravani (global)", "B-spline (fitted)"):
        assert res[name]["rot_rmse_deg"] < slerp, name
        assert res[name]["max_deg"] < 2.0
    # Park–Ravani's C² spline bends less than Squad's C¹ curve on the same keys.
    assert res["Park-Ravani (global)"]["int_alpha2"] < res["Squad (Shoemake)"]["int_alpha2"]
    assert Path(res["figure"]).exists()


def test_stabilise(tmp_path):
    res = _load("stabilise").main(["--quick", "--out", str(tmp_path)])
    assert res["warp_error_px"] < 1e-6
    assert res["jitter_after"] < 0.2 * res["jitter_before"]
    assert Path(res["figure"]).exists()


def test_examples_reject_bad_noise(tmp_path):
    with pytest.raises(ValueError, match="non-negative"):
        _load("smooth_trajectory").main(
            ["--quick", "--out", str(tmp_path), "--rot-sigma-deg", "-1"]
        )
