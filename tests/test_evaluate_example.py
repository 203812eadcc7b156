"""examples/evaluate.py in --quick mode (what CI runs): its printed numbers hold."""

from pathlib import Path

import numpy as np
import pytest
from common import DATA, load_evaluate_example

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SHARED = DATA
needs_shared = pytest.mark.skipif(
    not (SHARED / "fr2_desk_ORB.txt").exists(), reason="../shared/data absent"
)


_evaluate = load_evaluate_example


def test_embedded_noisy_copy(tmp_path, capsys):
    res = _evaluate().main(
        ["--quick", "--out", str(tmp_path), "--shift", "0.15", "--offset", "auto"]
    )
    out = capsys.readouterr().out
    assert "| translation [cm]     | 1000" in out and "estimated time offset" in out
    # The clock offset is found, every pose matches, and the errors are the seeded noise:
    # 1 cm and 0.5° per axis, so √3 cm and √3 · 0.5° per pose (white noise: RPE √6 cm).
    assert res["offset"] == pytest.approx(-0.15, abs=3e-3)
    assert res["matches"] == res["estimate_rows"] == 1000
    assert res["scale"] == 1.0
    assert res["ape_translation"]["rmse"] == pytest.approx(0.01 * np.sqrt(3), rel=0.05)
    assert res["ape_rotation_deg"]["rmse"] == pytest.approx(0.5 * np.sqrt(3), rel=0.05)
    assert res["rpe_translation"]["rmse"] == pytest.approx(0.01 * np.sqrt(6), rel=0.05)
    assert res["rpe_pairs"] == 999
    assert Path(res["figure"]).stat().st_size > 10_000


def test_sim3_and_first_n_on_the_embedded_data(tmp_path):
    res = _evaluate().main(
        [
            "--quick",
            "--out",
            str(tmp_path),
            "--align",
            "sim3",
            "--n-align",
            "200",
            "--rpe-delta",
            "0.5",
            "--rpe-unit",
            "s",
        ]
    )
    assert res["scale"] == pytest.approx(1.0, abs=0.05)
    assert res["ape_translation"]["rmse"] < 0.03
    assert res["rpe_pairs"] >= 55  # 30 s of data in 0.5 s pairs


@needs_shared
def test_orb_slam_on_fr2_desk(tmp_path, capsys):
    args = [
        "--quick",
        "--out",
        str(tmp_path),
        "--ref",
        str(SHARED / "fr2_desk_groundtruth.txt"),
        "--est",
        str(SHARED / "fr2_desk_ORB.txt"),
    ]
    evaluate = _evaluate()
    args += ["--max-dt", "0.02"]
    res = evaluate.main([*args, "--rpe-delta", "1", "--rpe-unit", "m"])
    # The data README: SE(3)-aligned ATE RMSE 0.81 cm (max 2.4 cm), median rotation error
    # 0.95°, about 2225 of 2893 poses within 20 ms.
    ape = res["ape_translation"]
    assert ape["rmse"] == pytest.approx(0.0081, abs=2e-4) and ape["max"] == pytest.approx(
        0.024, abs=1e-3
    )
    assert res["ape_rotation_deg"]["median"] == pytest.approx(0.95, abs=0.02)
    assert 2200 <= res["matches"] <= 2230 and res["estimate_rows"] == 2893
    assert 0.005 < res["rpe_translation"]["rmse"] < 0.03
    assert "| translation [cm]     | 2223" in capsys.readouterr().out
    sim = evaluate.main([*args, "--align", "sim3"])
    assert sim["scale"] == pytest.approx(0.997, abs=1e-3)
    assert sim["ape_translation"]["rmse"] < ape["rmse"]


@needs_shared
def test_documented_tables_are_the_commands_output(capsys):
    # docs/evaluation.md shows the fr2/desk tables of `-a --rpe-delta 1 --rpe-unit m`: the
    # command prints every line of that block, and without -a it aligns nothing.
    from lie.commands import evaluate as command

    page = (EXAMPLES.parent / "docs" / "evaluation.md").read_text(encoding="utf-8")
    start = page.index("```text\nmatched 2174 of 2893")
    block = page[start:].split("\n", 1)[1].split("```", 1)[0]
    files = [str(SHARED / "fr2_desk_groundtruth.txt"), str(SHARED / "fr2_desk_ORB.txt")]
    options = ["--no-cache", "--rpe-delta", "1", "--rpe-unit", "m"]
    command._work([*files, "-a", *options])
    printed = capsys.readouterr().out.splitlines()
    missing = [line for line in block.splitlines() if line and line not in printed]
    assert not missing, missing
    plain = command._work([*files, *options], out=lambda text: None)
    assert plain.options["align"] == "none"
    assert plain.ape["translation"].stats.rmse == pytest.approx(3.174, abs=1e-3)
