"""APE and RPE against evo itself, on the shared fr2/desk files, with x64 on and off.

evo (the ``[evo]`` extra) computes every case in this process; lietraj computes them here
(x64 on, as the suite runs) and in a subprocess with ``JAX_ENABLE_X64=0`` (this file run
as a script), started first so that it overlaps evo's work. Every statistic must agree to
6 significant digits and every pair count exactly. evo's RPE pair search and error poses are computed once per
(delta, unit, all pairs) and shared by its relations (memos around evo's own functions).
The angle cases (evo: one scipy call per pose or pair) use the estimate's first 400 rows
(evo's all-pairs angle search on the whole file takes 30 s).
"""

import copy
import json
import os
import subprocess
import sys
from pathlib import Path

import common
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA = common.DATA
GT, ORB = DATA / "fr2_desk_groundtruth.txt", DATA / "fr2_desk_ORB.txt"
SHORT_ROWS = 400

CHEAP = ("full_transformation", "translation_part", "rotation_part", "point_distance")
ANGLES = ("rotation_angle_deg", "rotation_angle_rad")  # evo: one scipy call per pose
# None: `ape`'s default (no alignment), against evo's default (no alignment either).
ALIGNS = (("se3", None), ("sim3", None), ("origin", None), (None, None))
# (relation, align, n_align, estimate file)
APE_CASES = [(rel, a, n, "full") for rel in CHEAP for a, n in ALIGNS]
APE_CASES += [
    ("translation_part", "se3", 300, "full"),
    ("full_transformation", "sim3", 300, "full"),
]
APE_CASES += [("rotation_angle_deg", a, n, "short") for a, n in ALIGNS]
APE_CASES += [("rotation_angle_rad", "se3", None, "short")]
# (delta, unit, all_pairs, estimate file, relations)
RPE_PAIRS = [
    (1, "frames", False, "full", CHEAP),
    (10, "frames", True, "full", CHEAP),
    (0.5, "m", False, "full", (*CHEAP, *ANGLES)),
    (0.5, "m", True, "full", CHEAP),
    (5.0, "deg", False, "short", (*CHEAP, *ANGLES)),
    (0.1, "rad", False, "short", (*CHEAP, *ANGLES)),
    (10.0, "deg", True, "short", (*CHEAP, *ANGLES)),
    (0.15, "rad", True, "short", CHEAP),
]
RPE_CASES = [
    (rel, delta, unit, all_pairs, which)
    for delta, unit, all_pairs, which, rels in RPE_PAIRS
    for rel in (*rels, "point_distance_error_ratio")
]


def _key(kind, case):
    return f"{kind}:" + ":".join(str(c) for c in case)


def _short_file(directory):
    path = Path(directory) / "fr2_desk_ORB_first400.txt"
    if not path.exists():
        lines = ORB.read_text().splitlines(keepends=True)
        path.write_text("".join(lines[:SHORT_ROWS]))
    return path


def lietraj_results(short_path):
    """Every case computed by lietraj: {key: (count, stats dict)}."""
    from lie.io import load_tum
    from lie.metrics import ape, rpe

    ref = load_tum(str(GT))
    est = {"full": load_tum(str(ORB)), "short": load_tum(str(short_path))}
    out = {}
    for rel, align, n, which in APE_CASES:
        kw = {} if align is None else {"align": align}  # None: the default
        r = ape(ref, est[which], relation=rel, n_align=n, **kw)
        out[_key("ape", (rel, align, n, which))] = (int(r.errors.size), r.stats.as_dict())
    for rel, delta, unit, all_pairs, which in RPE_CASES:
        r = rpe(ref, est[which], delta, unit, relation=rel, all_pairs=all_pairs)  # no align
        key = _key("rpe", (rel, delta, unit, all_pairs, which))
        out[key] = (int(r.errors.size), r.stats.as_dict())
    return out


def _evo_results(short_path):
    from evo.core import metrics, sync
    from evo.core.units import Unit
    from evo.tools import file_interface

    memo = {}
    original = metrics.id_pairs_from_delta

    def id_pairs(poses, delta, delta_unit, rel_tol=0.1, all_pairs=False):
        key = (id(poses), len(poses), delta, delta_unit, rel_tol, all_pairs)
        if key not in memo:
            memo[key] = (poses, original(poses, delta, delta_unit, rel_tol, all_pairs))
        return memo[key][1]

    base_memo = {}
    original_base = metrics.RPE.rpe_base

    def rpe_base(*poses):
        # The pose arrays live in the trajectories for the whole run: their ids are keys.
        key = tuple(id(p) for p in poses)
        if key not in base_memo:
            base_memo[key] = original_base(*poses)
        return base_memo[key]

    units = {"frames": Unit.frames, "m": Unit.meters, "deg": Unit.degrees, "rad": Unit.radians}
    ref_raw = file_interface.read_tum_trajectory_file(str(GT))
    matched = {}
    for which, path in (("full", ORB), ("short", short_path)):
        est_raw = file_interface.read_tum_trajectory_file(str(path))
        matched[which] = sync.associate_trajectories(ref_raw, est_raw, max_diff=0.01)

    def aligned(which, align, n):
        ref, est = matched[which]
        est = copy.deepcopy(est)
        if align in ("se3", "sim3"):
            est.align(ref, correct_scale=align == "sim3", n=-1 if n is None else n)
        elif align == "origin":
            est.align_origin(ref)
        return ref, est

    def stats(metric):
        s = metric.get_all_statistics()
        return int(metric.error.size), {k: float(s[k]) for k in s}

    out = {}
    for rel, align, n, which in APE_CASES:
        m = metrics.APE(metrics.PoseRelation[rel])
        m.process_data(aligned(which, align, n))
        out[_key("ape", (rel, align, n, which))] = stats(m)
    plain = {which: aligned(which, None, None) for which in matched}  # evo's default
    metrics.id_pairs_from_delta = id_pairs
    metrics.RPE.rpe_base = staticmethod(rpe_base)
    try:
        for rel, delta, unit, all_pairs, which in RPE_CASES:
            m = metrics.RPE(metrics.PoseRelation[rel], delta, units[unit], 0.1, all_pairs)
            m.process_data(plain[which])
            out[_key("rpe", (rel, delta, unit, all_pairs, which))] = stats(m)
    finally:
        metrics.id_pairs_from_delta = original
        metrics.RPE.rpe_base = staticmethod(original_base)
    return out


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    pytest.importorskip("evo", reason="evo is not installed (pip install '.[evo]')")
    if not (GT.exists() and ORB.exists()):
        pytest.skip(f"the shared fr2/desk files are absent ({DATA})")
    short = _short_file(tmp_path_factory.mktemp("evo_parity"))
    out_json = short.parent / "x64_off.json"
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    env["JAX_ENABLE_X64"] = "0"
    worker = subprocess.Popen(
        [sys.executable, __file__, str(short), str(out_json)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        evo = _evo_results(short)
        x64_on = lietraj_results(short)
        log, _ = worker.communicate(timeout=300)
    finally:
        if worker.poll() is None:
            worker.kill()
    assert worker.returncode == 0, log
    x64_off = {k: tuple(v) for k, v in json.loads(out_json.read_text()).items()}
    return evo, {"on": x64_on, "off": x64_off}


def _compare(evo, ours, key):
    (n_evo, s_evo), (n_ours, s_ours) = evo[key], ours[key]
    assert n_ours == n_evo, f"{key}: {n_ours} errors vs evo's {n_evo}"
    # 6 significant digits; values at evo's rounding noise (an origin alignment's first
    # pose: 0 here, 6e-16 in evo) compare to 1e-12 of the largest error.
    atol = 1e-12 * abs(s_evo["max"])
    for name, value in s_evo.items():
        assert np.isclose(s_ours[name], value, rtol=5e-7, atol=atol), (
            f"{key} {name}: {s_ours[name]!r} vs evo's {value!r}"
        )


@pytest.mark.parametrize("x64", ["on", "off"])
def test_ape_equals_evo(results, x64):
    evo, ours = results
    for case in APE_CASES:
        _compare(evo, ours[x64], _key("ape", case))


@pytest.mark.parametrize("x64", ["on", "off"])
def test_rpe_equals_evo(results, x64):
    evo, ours = results
    for case in RPE_CASES:
        _compare(evo, ours[x64], _key("rpe", case))


def test_x64_on_and_off_give_the_same_numbers(results):
    _, ours = results
    assert ours["on"].keys() == ours["off"].keys()
    for key, (n, stats) in ours["on"].items():
        assert ours["off"][key][0] == n
        for name, value in stats.items():
            assert np.isclose(ours["off"][key][1][name], value, rtol=1e-12, atol=0), key


COMMAND_OPTIONS = {  # lietraj-evaluate's options and evo_ape/evo_rpe's
    (): {},
    ("-a",): dict(align=True),
    ("-as",): dict(align=True, correct_scale=True),
    ("-s",): dict(correct_scale=True),
    ("--align", "origin"): dict(align_origin=True),
    ("-a", "--n-align", "300"): dict(align=True, n_to_align=300),
}


def test_command_options_give_evo_ape_and_rpe(results):
    # What an evo user types gives evo's numbers: lietraj-evaluate with evo's spellings
    # against evo's own evo_ape / evo_rpe functions (main_ape.ape, main_rpe.rpe).
    from evo import main_ape, main_rpe
    from evo.core import metrics, sync
    from evo.core.units import Unit
    from evo.tools import file_interface

    from lie.commands import evaluate

    ref_raw = file_interface.read_tum_trajectory_file(str(GT))
    est_raw = file_interface.read_tum_trajectory_file(str(ORB))
    ref_m, est_m = sync.associate_trajectories(ref_raw, est_raw, max_diff=0.01)
    relation = metrics.PoseRelation.translation_part
    for options, evo_options in COMMAND_OPTIONS.items():
        argv = [str(GT), str(ORB), "--no-cache", "--ape-relations", "translation", *options]
        ev = evaluate._work([*argv, "--rpe-relations", "translation"], out=lambda text: None)
        want = main_ape.ape(ref_m, copy.deepcopy(est_m), relation, **evo_options).stats
        want_rpe = main_rpe.rpe(
            ref_m, copy.deepcopy(est_m), relation, delta=1, delta_unit=Unit.frames, **evo_options
        ).stats
        for res, evo in ((ev.ape["translation"], want), (ev.rpe["translation"], want_rpe)):
            for name, value in evo.items():
                got = res.stats.as_dict()[name]
                assert np.isclose(got, value, rtol=5e-7, atol=1e-12 * abs(evo["max"])), (
                    f"{options} {res.metric} {name}: {got!r} vs evo's {value!r}"
                )


def test_all_pairs_angle_takes_every_pair_in_tolerance(results):
    # evo pairs each pose with every pose whose direct angle is within δ ± 10 %: more
    # pairs than poses (one partner per pose would give fewer).
    _, ours = results
    n, _ = ours["on"][_key("rpe", ("translation_part", 10.0, "deg", True, "short"))]
    assert n > SHORT_ROWS


if __name__ == "__main__":
    short_path, out_path = sys.argv[1], sys.argv[2]
    Path(out_path).write_text(json.dumps(lietraj_results(short_path)))
