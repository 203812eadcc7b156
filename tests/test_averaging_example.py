"""Runs examples/averaging_accuracy.py --quick and asserts the measured claims.

Definitions (as in the example): spread s = RMS angle of the samples about their centre;
angle = θ(R_cheap, R_ML), the angle between a cheap average and the geodesic mean;
rel_angle = angle / s; excess = (C(R_cheap) − C(R_ML)) / C(R_ML) with C(R) = Σ θ(R, R_k)²;
metric = relative error of the squared distance a cheap mean minimises against θ², at θ = s.
"""

import importlib.util
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPT = os.path.join(HERE, "..", "examples", "averaging_accuracy.py")


def load_example():
    spec = importlib.util.spec_from_file_location("averaging_accuracy", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_quick_mode_measures_the_lecture_claim(tmp_path):
    res = load_example().main(["--quick", "--out", str(tmp_path)])
    assert os.path.getsize(res["png"]) > 10_000
    i40 = int(np.flatnonzero(res["spread_deg"] == 40)[0])
    for name in ("quaternion", "chordal"):
        # "Within 5% at 40°": every error definition above is below 5% there.
        assert res[f"rel_angle_{name}"][i40] < 0.05
        assert res[f"excess_{name}"][i40] < 0.05
        assert abs(res[f"metric_{name}"][i40]) < 0.05
    # Gramkow's squared-metric errors at 40°: −1% (quaternion), −4% (chordal).
    np.testing.assert_allclose(res["metric_quaternion"][i40], -0.0101, atol=5e-4)
    np.testing.assert_allclose(res["metric_chordal"][i40], -0.0400, atol=5e-4)
    # "The quaternion one is closer to the ML one": measured, at every non-zero spread
    # (about 4× closer in angle and ~15× smaller cost excess in these runs).
    nz = res["spread_deg"] > 0
    assert np.all(res["angle_quaternion"][nz] < res["angle_chordal"][nz])
    assert np.all(res["excess_quaternion"][nz] < res["excess_chordal"][nz])
    # At spread 0 all three means coincide.
    assert res["angle_quaternion"][0] < 1e-6 and res["angle_chordal"][0] < 1e-6
