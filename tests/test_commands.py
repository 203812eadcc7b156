"""The installed commands: lietraj-evaluate (lie.commands.evaluate) and lietraj-smooth
(smoothing.commands) on small files: their numbers against numpy, --help with defaults,
one-line errors with exit status 2, and the smoothed file's exact round trip."""

import csv
import inspect
import json
import re
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from lie import SE3, SO3
from lie.commands import evaluate
from lie.io import Trajectory, load_euroc, load_kitti, load_tum, save_kitti, save_tum
from lie.metrics import DELTA_UNITS, PAIR_SELECTIONS, RELATIONS, ape, rpe
from smoothing import commands as smooth_cmd

ROOT = Path(__file__).resolve().parents[1]
N = 150


def _truth(n=N):
    """A smooth 1.5 s camera path at 100 Hz (float64 numpy)."""
    t = np.linspace(0.0, 1.49, n)
    pos = np.stack([0.3 * np.sin(2 * t), 0.2 * np.cos(3 * t), 0.1 * t], axis=-1)
    rotvec = np.stack([0.2 * np.sin(t), 0.3 * t, 0.1 * np.cos(2 * t)], axis=-1)
    return t, pos, rotvec


def _poses(pos, rotvec):
    return SE3(SO3.exp(jnp.asarray(rotvec)), jnp.asarray(pos))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """ref.txt; shifted.txt: the reference moved by d = (1.2, -1.6, 0) cm and turned by a
    fixed 0.5° about z in the body frame; noisy.txt: 1 cm / 1° of seeded noise per axis."""
    folder = tmp_path_factory.mktemp("commands")
    t, pos, rotvec = _truth()
    t = t + 1305031102.0
    save_tum(folder / "ref.txt", Trajectory(t, _poses(pos, rotvec)))
    d = np.array([0.012, -0.016, 0.0])
    turn = SO3.exp(jnp.array([0.0, 0.0, np.deg2rad(0.5)]))
    shifted = SE3(SO3.exp(jnp.asarray(rotvec)) @ turn, jnp.asarray(pos + d))
    save_tum(folder / "shifted.txt", Trajectory(t, shifted))
    rng = np.random.default_rng(3)
    noisy = _poses(
        pos + 0.01 * rng.standard_normal(pos.shape),
        rotvec + np.deg2rad(1.0) * rng.standard_normal(rotvec.shape),
    )
    save_tum(folder / "noisy.txt", Trajectory(t, noisy))
    return folder


def test_evaluate_numbers_json_csv_and_figure(files, capsys):
    ref, est = str(files / "ref.txt"), str(files / "shifted.txt")
    out_json, out_csv, fig = files / "r.json", files / "r.csv", files / "f.png"
    argv = [ref, est, "--align", "none", "--results", str(out_json), "--plot", str(fig)]
    assert evaluate.main(argv) == 0
    printed = capsys.readouterr().out
    # Without alignment every pose is 2 cm and 0.5° off: the tables say so, in cm and deg.
    assert re.search(rf"\| translation \[cm\] +\| {N} +\| 2 +\| 2 +\|", printed), printed
    assert re.search(rf"\| rotation_angle \[deg\] +\| {N} +\| 0.5 +\|", printed), printed
    assert "alignment none:" in printed
    res = json.loads(out_json.read_text())
    a = res["ape"]
    assert a["translation"]["unit"] == "m" and a["translation"]["n"] == N
    assert a["translation"]["rmse"] == pytest.approx(0.02, rel=1e-9)
    assert a["translation"]["std"] == pytest.approx(0.0, abs=1e-9)
    assert a["rotation_angle"]["max"] == pytest.approx(0.5, rel=1e-6)
    assert res["rpe"]["translation"]["n"] == N - 1 and res["matches"] == N
    assert fig.stat().st_size > 10_000
    # CSV: one row per metric and relation, metres and degrees, full precision.
    assert evaluate.main([ref, est, "--align", "se3", "--results", str(out_csv)]) == 0
    rows = list(csv.DictReader(out_csv.read_text().splitlines()))
    assert [(r["metric"], r["relation"]) for r in rows] == [
        ("APE", "translation"),
        ("APE", "rotation_angle"),
        ("RPE", "translation"),
        ("RPE", "rotation_angle"),
    ]
    direct = ape(load_tum(ref), load_tum(est), align="se3")
    assert float(rows[0]["rmse"]) == direct.stats.rmse


def test_evaluate_aligns_only_when_asked_as_evo(files, capsys):
    ref, est = str(files / "ref.txt"), str(files / "noisy.txt")
    r, e = load_tum(ref), load_tum(est)

    def rmse(*options):
        ev = evaluate._work([ref, est, "--no-cache", *options], out=lambda text: None)
        return ev.ape["translation"].stats.rmse, ev

    # No --align: the estimate as given, as evo_ape without -a.
    plain, ev = rmse()
    assert plain == ape(r, e, align="none").stats.rmse and ev.options["align"] == "none"
    assert float(ev.ape["translation"].alignment.scale) == 1.0
    # --offset auto without -a searches with an SE(3) fit (the clocks, not the frames).
    _, ev = rmse("--offset", "auto", "--offset-window", "0.2")
    assert ev.offset_fit.alignment == "se3" and abs(ev.offset) < 5e-3
    assert ev.options["align"] == "none" and ev.ape["translation"].alignment.scale == 1.0
    # -a alone is se3; -as, -a -s, -sa and --align sim3 are evo's --align --correct_scale.
    assert rmse("-a")[0] == rmse("--align", "se3")[0] == ape(r, e, align="se3").stats.rmse
    sim = ape(r, e, align="sim3").stats.rmse
    for options in (["-as"], ["-a", "-s"], ["-sa"], ["--align", "--correct-scale"]):
        assert rmse(*options)[0] == sim, options
    assert rmse("--align", "sim3")[0] == sim
    # evo's combined flags with -p: -ap, -asp (the figure at -p's default name).
    for options, want in ((["-ap"], "se3"), (["-asp"], "sim3")):
        args = evaluate.build_parser().parse_args([ref, est, *options])
        evaluate.check_options(evaluate.build_parser(), args)
        assert (args.align, args.plot) == (want, "evaluate.png"), options
    # -s alone is evo's scale-only correction: positions times the Sim(3) fit's scale,
    # nothing rotated or moved (numpy on the positions).
    scaled, ev = rmse("-s")
    s = float(ape(r, e, align="sim3").alignment.scale)
    p_ref = np.asarray(r.poses.translation, np.float64)
    p_est = np.asarray(e.poses.translation, np.float64)
    want = np.sqrt(np.mean(np.sum((s * p_est - p_ref) ** 2, axis=-1)))
    assert s != 1.0 and scaled == pytest.approx(want, rel=1e-12)
    assert float(ev.ape["translation"].alignment.scale) == s
    evaluate._work([ref, est, "--no-cache", "-s"])
    assert "alignment scale only" in capsys.readouterr().out
    # -a before the files would take a file name as its method: the message says so.
    with pytest.raises(SystemExit):
        evaluate.main(["-a", ref, est])
    assert "-a alone goes after the files" in capsys.readouterr().err
    # A scale correction with another alignment is refused in one line.
    with pytest.raises(SystemExit) as exit_:
        evaluate.main([ref, est, "-s", "--align", "origin"])
    assert exit_.value.code == 2
    assert "argument -s/--correct-scale:" in capsys.readouterr().err


def test_evaluate_help_shows_defaults_and_the_evo_equivalent(capsys):
    with pytest.raises(SystemExit) as exit_:
        evaluate.main(["--help"])
    assert exit_.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    max_dt = inspect.signature(ape).parameters["max_dt"].default
    pairs = inspect.signature(rpe).parameters["pair_selection"].default
    # The library's choices appear without edits here: relations, delta units, pairs.
    for name in (*RELATIONS, *DELTA_UNITS, *PAIR_SELECTIONS):
        assert name in text, name
    for shown in (
        f"(default: {pairs})",
        f"association tolerance [s] (default: {max_dt})",
        "(default: none)",
        "(default: frames)",
        "(default: cm)",
        "evo_ape tum ref.txt est.txt --align --plot",
        "lietraj-evaluate ref.txt est.txt --align --plot",
    ):
        assert shown in text, shown


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["--max-dt", "-1"], "--max-dt"),
        (["--offset", "abc"], "--offset"),
        (["--align", "affine"], "--align"),
        (["--rpe-delta", "1.5"], "--rpe-delta"),
        (["--ape-relations", "nonsense"], "--ape-relations"),
    ],
)
def test_evaluate_bad_options_are_one_line(files, argv, option, capsys):
    with pytest.raises(SystemExit) as exit_:
        evaluate.main([str(files / "ref.txt"), str(files / "ref.txt"), *argv])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and re.search(rf"argument (-\w/)?{option}:", err), err
    assert err.startswith("lietraj-evaluate: error:")


def test_refused_input_is_one_line_with_status_2(files, capsys):
    assert evaluate.main([str(files / "missing.txt"), str(files / "ref.txt")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "missing.txt" in err, err
    assert evaluate.main([str(files / "ref.txt"), str(files / "ref.txt"), "--results", "x.txt"])
    err = capsys.readouterr().err.strip()
    assert "--results must end in .json or .csv" in err
    # A relation the library defines for RPE only, asked of the APE: the option is named.
    argv = [str(files / "ref.txt"), str(files / "ref.txt"), "--ape-relations"]
    assert evaluate.main([*argv, "point_distance_error_ratio"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--ape-relations:" in err, err


def test_a_figure_without_matplotlib_is_one_line(files, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # as if it were not installed
    argv = [str(files / "ref.txt"), str(files / "shifted.txt"), "--plot", str(files / "x.png")]
    assert evaluate.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install 'lietraj[examples]'" in err, err


def test_module_runs_as_a_program():
    run = subprocess.run(
        [sys.executable, "-m", "lie.commands.evaluate", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("usage: lietraj-evaluate") and "(default: none)" in run.stdout


# ---------------------------------------------------------------------------------------
# lietraj-smooth


def _odd_stamps(n):
    """TUM time texts that a float formatter would not write back: trailing zeros, mixed
    decimals, an exponent-free integer."""
    base = [f"{1305031102 + 0.01 * k:.6f}" for k in range(n)]
    base[0] = "1305031102"
    base[1] = "1305031102.0100000"
    base[2] = "1305031102.02"
    return base


def test_smooth_tum_round_trips_its_time_column_and_denoises(files, tmp_path, capsys):
    traj = load_tum(files / "noisy.txt")
    stamps = _odd_stamps(N)
    src = tmp_path / "odd.txt"
    lines = (files / "noisy.txt").read_text().splitlines()
    rows = [line.split(" ", 1)[1] for line in lines if not line.startswith("#")]
    src.write_text("# a header\n" + "".join(f"{s} {r}\n" for s, r in zip(stamps, rows)))
    assert smooth_cmd.main([str(src)]) == 0
    assert "σ by leave-one-out cross validation" in capsys.readouterr().out
    out = tmp_path / "odd_smoothed.txt"
    written = [line.split(" ", 1)[0] for line in out.read_text().splitlines()[1:]]
    assert written == stamps  # the time column's text, character for character
    smoothed = load_tum(out)
    np.testing.assert_array_equal(smoothed.stamps_ns, load_tum(src).stamps_ns)
    # Closer to the clean path than the noisy input (1 cm per axis, σ chosen from the data).
    _, pos, _ = _truth()
    before = np.sqrt(np.mean(np.sum((np.asarray(traj.poses.translation) - pos) ** 2, -1)))
    after = np.sqrt(np.mean(np.sum((np.asarray(smoothed.poses.translation) - pos) ** 2, -1)))
    assert after < 0.8 * before
    # σ = 0 is no smoothing: the poses come back to the written precision.
    again = tmp_path / "same.txt"
    assert smooth_cmd.main([str(src), "-o", str(again), "--sigma", "0"]) == 0
    same = load_tum(again)
    np.testing.assert_allclose(same.poses.translation, traj.poses.translation, atol=2e-9)
    np.testing.assert_allclose(same.poses.rotation.wxyz, traj.poses.rotation.wxyz, atol=2e-9)
    # Rows out of order: the loader sorts them, so the output is written from the exact
    # stamps (in time order) instead of the file's texts, and reads back to the same stamps.
    body = src.read_text().splitlines()
    body[1], body[2] = body[2], body[1]
    shuffled = tmp_path / "shuffled.txt"
    shuffled.write_text("\n".join(body) + "\n")
    assert smooth_cmd.main([str(shuffled), "--sigma", "0"]) == 0
    back = load_tum(tmp_path / "shuffled_smoothed.txt")
    np.testing.assert_array_equal(back.stamps_ns, load_tum(src).stamps_ns)


def test_smooth_euroc_and_kitti_keep_their_format(files, tmp_path, capsys):
    traj = load_tum(files / "noisy.txt")
    ns = 1403636580838555648 + 5_000_000 * np.arange(N, dtype=np.int64)
    xyz = np.asarray(traj.poses.translation)
    wxyz = np.asarray(traj.poses.rotation.wxyz)
    src = tmp_path / "data.csv"
    with open(src, "w") as f:
        f.write("#timestamp [ns], p_x, p_y, p_z, q_w, q_x, q_y, q_z, v_x\n")
        for k in range(N):
            f.write(
                ",".join(
                    [str(ns[k]), *map(str, xyz[k].tolist()), *map(str, wxyz[k].tolist()), "0.0"]
                )
                + "\n"
            )
    assert smooth_cmd.main([str(src), "--sigma", "0.02", "0.05"]) == 0
    out = load_euroc(tmp_path / "data_smoothed.csv")
    np.testing.assert_array_equal(out.stamps_ns, ns)
    assert np.all(np.isfinite(np.asarray(out.poses.translation)))
    # KITTI with a times file: the poses in KITTI form and the times beside them.
    kitti, times = tmp_path / "poses.txt", tmp_path / "times.txt"
    save_kitti(kitti, traj, times_path=times)
    assert smooth_cmd.main([str(kitti), "--times", str(times), "--sigma", "0.03"]) == 0
    back = load_kitti(
        tmp_path / "poses_smoothed.txt", timestamps=tmp_path / "poses_smoothed_times.txt"
    )
    np.testing.assert_array_equal(back.timestamps, load_kitti(kitti, timestamps=times).timestamps)
    assert "(kitti)" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--sigma", "-1"], "argument --sigma:"),
        (["--sigma", "1", "2", "3"], "argument --sigma: one or two values"),
        (["--method", "median"], "argument --method:"),
        (["-o", "IN"], "argument --output: must differ from the input"),
    ],
)
def test_smooth_bad_options_are_one_line(files, argv, message, capsys):
    src = str(files / "noisy.txt")
    with pytest.raises(SystemExit) as exit_:
        smooth_cmd.main([src, *(src if a == "IN" else a for a in argv)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err


def test_smooth_help_and_refused_files(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        smooth_cmd.main(["--help"])
    assert exit_.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: quaternion)" in text and "(default: nearest)" in text
    bad = tmp_path / "bad.txt"
    bad.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0 zero 0 0 0 1\n")
    assert smooth_cmd.main([str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.txt:2" in err, err
