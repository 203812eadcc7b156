"""Clear errors of the evaluation (issue "No silent failures, second pass", class 10):
`ape`/`rpe` on no matched poses name the user's arguments, and the evaluate command reports
bad options and refused input in one line naming the option, not a traceback or an APE."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from common import load_evaluate_example

from lie import SE3, SO3
from lie.align import Sim3
from lie.io import Trajectory, load_tum, save_tum
from lie.metrics import ape, rpe

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
EMBEDDED = EXAMPLES / "data" / "freiburg1_xyz-groundtruth.txt"


_evaluate = load_evaluate_example


def test_no_matched_poses_names_the_arguments():
    empty = SE3(SO3.identity((0,)), jnp.zeros((0, 3)))
    for align in ("none", "se3", "origin"):
        with pytest.raises(ValueError, match=r"`reference` and `estimate` .*no matched poses"):
            ape(empty, empty, align=align)
        with pytest.raises(ValueError, match=r"`reference` and `estimate` .*no matched poses"):
            rpe(empty, empty, align=align)
    some = Trajectory(np.arange(3.0), SE3(SO3.identity((3,)), jnp.zeros((3, 3))))
    nothing = Trajectory(np.zeros(0), empty)
    with pytest.raises(ValueError, match="`reference` has no poses"):
        ape(nothing, some)
    with pytest.raises(ValueError, match="`estimate` has no poses"):
        rpe(some, nothing, offset="auto")


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["--offset", "abc"], "--offset"),
        (["--offset", "nan"], "--offset"),
        (["--n-align", "0"], "--n-align"),
        (["--max-dt", "-1"], "--max-dt"),
        (["--gravity", "0", "0", "0"], "--gravity"),
        (["--rpe-delta", "0"], "--rpe-delta"),
        (["--rpe-delta", "1.5"], "--rpe-delta"),
        (["--offset-window", "0"], "--offset-window"),
        (["--noise-cm", "-1"], "--noise-cm"),
        (["--seed", "x"], "--seed"),
    ],
)
def test_bad_options_are_one_line(argv, option, capsys):
    with pytest.raises(SystemExit) as exit_:
        _evaluate().main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"argument {option}:" in err, err


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A 9 s reference (the embedded sequence's start) and estimates of it, as TUM files:
    frozen (every position at one point), monocular (every third row at scale 0.02 in
    another frame, its clock 137 ms late); and late: the whole sequence, its clock 5 s off."""
    folder = tmp_path_factory.mktemp("evaluate_errors")
    full = load_tum(EMBEDDED)
    ref = full[:900]
    frame = Sim3(SO3.exp(jnp.array([0.1, -0.3, 1.2])), jnp.array([0.5, -2.0, 0.3]), 0.02)
    trajectories = {
        "ref": ref,
        "frozen": Trajectory(ref.timestamps, SE3(ref.poses.rotation, jnp.ones((900, 3)))),
        "late": Trajectory(full.timestamps[::3] + 5.0, full.poses[::3]),
        "mono": Trajectory(ref.timestamps[::3] + 0.137, frame.apply_to(ref.poses[::3])),
    }
    for name, traj in trajectories.items():
        save_tum(folder / f"{name}.txt", traj)
    return folder


def test_refused_input_is_one_line_not_an_ape(files, capsys):
    evaluate = _evaluate()
    assert evaluate.run(evaluate.main, ["--ref", str(files / "missing.txt")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "missing.txt" in err, err
    # An estimate whose positions all coincide (not at the origin): no alignment exists.
    common = ["--quick", "--out", str(files), "--ref", str(files / "ref.txt")]
    for align in ("se3", "sim3", "4dof"):
        argv = [*common, "--est", str(files / "frozen.txt"), "--align", align]
        assert evaluate.run(evaluate.main, argv) == 2
        out = capsys.readouterr()
        err = out.err.strip()
        assert len(err.splitlines()) == 1 and "`estimate` positions coincide" in err, err
        assert "APE" not in out.out
    # True offset 5 s, searched over ±1 s: the edge is refused, naming the option.
    argv = [*common[:3], "--est", str(files / "late.txt"), "--offset", "auto"]
    assert evaluate.run(evaluate.main, argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "edge" in err and "--offset-window" in err, err


def test_offset_auto_fits_the_chosen_alignment(files, monkeypatch):
    # `--offset auto --align sim3` finds the monocular estimate's offset with the Sim(3) fit.
    argv = ["--quick", "--out", str(files), "--ref", str(files / "ref.txt")]
    argv += ["--est", str(files / "mono.txt"), "--align", "sim3", "--offset", "auto"]
    evaluate = _evaluate()
    monkeypatch.setattr(evaluate, "plot", lambda *args: "")  # the figure is tested elsewhere
    res = evaluate.main(argv)
    assert res["offset"] == pytest.approx(-0.137, abs=1e-3)
    assert res["scale"] == pytest.approx(50.0, rel=1e-3)
    assert res["ape_translation"]["rmse"] < 1e-3
