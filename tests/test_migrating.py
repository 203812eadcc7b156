"""docs/migrating.md: every row of its tables gives the peer's numbers.

The page's python blocks run in order in one namespace (the setup); each table row's peer
cell and lietraj cell are then evaluated there and compared: rotations and poses as
matrices (so q and −q agree), arrays with float64 tolerances, bare quaternion arrays up to
each quaternion's sign. Rows whose lietraj cell is ``—`` (no counterpart) and rows whose
note starts with *not compared* are exempt from the comparison (the latter still run). The
evo rows need evo; without it they are skipped with a reason.
"""

import importlib.util
import re
import shlex
from pathlib import Path

import jax
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "migrating.md"
HAS_EVO = importlib.util.find_spec("evo") is not None
NO_EVO = "evo is not installed (pip install evo): its rows are not run"
# The peers whose tables the page has, by the first header cell.
PEERS = ("scipy", "jaxlie", "evo")
# Float64 agreement: rotations and rates from two float64 implementations.
RTOL, ATOL = 1e-9, 1e-10


def _cells(line):
    """The cells of a markdown table row (no ``|`` inside code cells on this page)."""
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _code(cell):
    m = re.fullmatch(r"`([^`]+)`", cell)
    return m.group(1) if m else None


def _parse(text):
    """The python blocks, the table rows (peer, line, peer code, lietraj code, note) and
    the rows of the command table (line, evo command, lietraj command)."""
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    rows, commands = [], []
    peer = None
    for number, line in enumerate(text.splitlines(), 1):
        if not line.startswith("|"):
            peer = None
            continue
        cells = _cells(line)
        if cells[1] in ("lietraj", "lietraj command"):
            peer = cells[0]
            continue
        if peer is None or set(line) <= set("|- "):
            continue
        assert len(cells) == 3, f"docs/migrating.md:{number}: a row needs 3 cells: {line}"
        if peer == "evo command":
            commands.append((number, _code(cells[0]), _code(cells[1])))
        else:
            rows.append((peer, number, *cells))
    return blocks, rows, commands


BLOCKS, ROWS, COMMANDS = _parse(PAGE.read_text(encoding="utf-8"))


def _run(code, namespace):
    """Runs ``a; b; expr`` in `namespace` and returns the value of the last part."""
    *statements, last = [part.strip() for part in code.split(";")]
    for s in statements:
        exec(s, namespace)
    return eval(last, namespace)


def _numbers(x):
    """Plain float64 numbers (or tuples / dicts of them) for any value the cells give."""
    import lie
    from lie.trajectory import Trajectory

    if isinstance(x, dict):
        return {k: _numbers(v) for k, v in x.items()}
    if isinstance(x, tuple | list) and not all(isinstance(v, int | float | bool) for v in x):
        return tuple(_numbers(v) for v in x)
    if isinstance(x, lie.Group) or type(x).__name__ in ("Sim3",):
        return np.asarray(x.as_matrix(), np.float64)
    module = type(x).__module__
    if module.startswith(("scipy.spatial", "jaxlie")) and hasattr(x, "as_matrix"):
        return np.asarray(x.as_matrix(), np.float64)
    if isinstance(x, Trajectory):
        return (np.asarray(x.timestamps), np.asarray(x.poses.as_matrix(), np.float64))
    if module.startswith("evo") and hasattr(x, "poses_se3"):
        stamps = getattr(x, "timestamps", None)
        poses = np.asarray(x.poses_se3, np.float64)
        return poses if stamps is None else (np.asarray(stamps, np.float64), poses)
    return np.asarray(x, np.float64)


def _close(a, b):
    if a.shape != b.shape:
        return False
    if np.allclose(a, b, rtol=RTOL, atol=ATOL):
        return True
    # Quaternion arrays (…, 4) and (quaternion, translation) parameters (…, 7): up to
    # the sign of each quaternion.
    if a.ndim and a.shape[-1] in (4, 7):
        qa, qb = a[..., :4], b[..., :4]
        sign = np.where(np.sum(qa * qb, axis=-1, keepdims=True) < 0, -1.0, 1.0)
        rest = np.allclose(a[..., 4:], b[..., 4:], rtol=RTOL, atol=ATOL)
        return rest and np.allclose(qa, sign * qb, rtol=RTOL, atol=ATOL)
    return False


def _same(a, b, where=""):
    """Asserts that two `_numbers` results agree, naming where they first differ."""
    assert type(a) is type(b), f"{where}: {type(a).__name__} vs {type(b).__name__}"
    if isinstance(a, dict):
        assert sorted(a) == sorted(b), f"{where}: keys {sorted(a)} vs {sorted(b)}"
        for k in a:
            _same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, tuple):
        assert len(a) == len(b), f"{where}: {len(a)} vs {len(b)} parts"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    else:
        worst = np.max(np.abs(a - b)) if a.shape == b.shape and a.size else None
        assert _close(a, b), f"{where}: shapes {a.shape} vs {b.shape}, max |diff| {worst}"


@pytest.fixture(scope="module")
def namespace():
    ns = {}
    with jax.numpy_rank_promotion("allow"):  # user code, not library code
        for block in BLOCKS:
            exec(compile(block, str(PAGE), "exec"), ns)
    return ns


def _ids():
    return [f"{peer}:{number}:{_code(cell) or cell}"[:90] for peer, number, cell, *_ in ROWS]


@pytest.mark.parametrize("row", ROWS, ids=_ids())
def test_row_gives_the_peers_numbers(row, namespace):
    peer, number, peer_cell, lie_cell, note = row
    where = f"docs/migrating.md:{number}"
    if peer == "evo" and not HAS_EVO:
        pytest.skip(NO_EVO)
    peer_code = _code(peer_cell)
    assert peer_code, f"{where}: the {peer} cell is not one code span: {peer_cell}"
    with jax.numpy_rank_promotion("allow"):
        expected = _run(peer_code, namespace)
        if lie_cell == "—":
            assert note.startswith("no counterpart"), f"{where}: say 'no counterpart: …'"
            return
        lie_code = _code(lie_cell)
        assert lie_code, f"{where}: the lietraj cell is not one code span: {lie_cell}"
        got = _run(lie_code, namespace)
    if note.startswith("*not compared*"):
        return
    _same(_numbers(got), _numbers(expected), where)


def test_the_page_has_its_tables():
    peers = {peer for peer, *_ in ROWS}
    assert peers == set(PEERS)
    assert len(ROWS) >= 60
    exempt = [r for r in ROWS if r[3] == "—" or r[4].startswith("*not compared*")]
    assert len(exempt) <= 8, "most rows must compare numbers"


def test_the_comparison_can_fail():
    # The checks the rows rely on: a different rotation, a swapped quaternion order and a
    # different shape are told apart; q and −q are not.
    q = np.array([[0.9, 0.1, -0.3, 0.3]])
    q /= np.linalg.norm(q)
    assert _close(q, -q)
    assert not _close(q, np.roll(q, 1, axis=-1))
    assert not _close(q, q[0])
    assert not _close(np.eye(3), np.eye(3) + 1e-8)
    with pytest.raises(AssertionError):
        _same((np.zeros(2),), (np.zeros(2), np.zeros(2)))


# evo's command-line names and lietraj's (`lie.metrics.RELATIONS`, `DELTA_UNITS`).
EVO_RELATIONS = {
    "trans_part": "translation",
    "rot_part": "rotation_part",
    "angle_deg": "rotation_angle",
    "angle_rad": "rotation_angle_rad",
    "full": "full",
    "point_distance": "point_distance",
    "point_distance_error_ratio": "point_distance_error_ratio",
}
EVO_DELTA_UNITS = {"f": "frames", "m": "m", "d": "deg", "r": "rad"}
# lietraj's relation names that evo spells otherwise: the same numbers.
SAME_RELATION = {
    "translation_part": "translation",
    "rotation_angle_deg": "rotation_angle",
    "full_transformation": "full",
}


def _lietraj_request(argv):
    """What a ``lietraj-evaluate`` command line asks for, in evo's terms."""
    evaluate = pytest.importorskip(
        "lie.commands.evaluate", reason="lietraj-evaluate (lie.commands) is not available"
    )
    parser = evaluate.build_parser()
    a = parser.parse_args(argv)
    evaluate.check_options(parser, a)  # evo's -a -s: sim3
    relations = {
        "ape": {SAME_RELATION.get(r, r) for r in a.ape_relations},
        "rpe": {SAME_RELATION.get(r, r) for r in a.rpe_relations},
    }
    align = "scale" if a.align == "none" and getattr(a, "correct_scale", False) else a.align
    request = {"align": align, "n_align": a.n_align, "max_dt": a.max_dt, "offset": a.offset}
    request.update(delta=a.rpe_delta, unit=a.rpe_unit, all_pairs=a.all_pairs)
    return request, relations, a.format


def _evo_request(tool, argv):
    """What an ``evo_ape`` / ``evo_rpe`` command line asks for, read by evo's parser."""
    from evo.cli import ape_parser, rpe_parser

    a = (ape_parser if tool == "evo_ape" else rpe_parser).parser().parse_args(argv)
    align = "none"
    if a.align:
        align = "sim3" if a.correct_scale else "se3"
    elif a.align_origin:
        align = "origin"
    elif a.correct_scale:
        align = "scale"
    request = {"align": align, "n_align": None if a.n_to_align == -1 else a.n_to_align}
    if a.subcommand != "kitti":  # KITTI files have no times to associate
        request.update(max_dt=a.t_max_diff, offset=a.t_offset)
    if tool == "evo_rpe":
        request.update(delta=a.delta, unit=EVO_DELTA_UNITS[a.delta_unit], all_pairs=a.all_pairs)
    return request, EVO_RELATIONS[a.pose_relation], a.subcommand


# evo's settings module leaves a file open at import.
@pytest.mark.filterwarnings("ignore::ResourceWarning")
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.parametrize("row", COMMANDS, ids=[f"line{n}" for n, *_ in COMMANDS])
def test_command_asks_for_what_evo_does(row):
    number, evo_command, lie_command = row
    where = f"docs/migrating.md:{number}"
    tool, *evo_argv = shlex.split(evo_command)
    program, *lie_argv = shlex.split(lie_command)
    assert tool in ("evo_ape", "evo_rpe") and program == "lietraj-evaluate", where
    got, relations, fmt = _lietraj_request(lie_argv)
    if not HAS_EVO:
        pytest.skip(NO_EVO)
    expected, relation, subcommand = _evo_request(tool, evo_argv)
    assert {k: got[k] for k in expected} == expected, where
    assert relation in relations["ape" if tool == "evo_ape" else "rpe"], where
    assert fmt == subcommand or (fmt == "auto" and subcommand in ("tum", "euroc")), where


def test_the_traps_the_notes_name_are_real(namespace):
    # What the notes warn about gives different numbers: jaxlie's rminus order, scipy's
    # xyzw read as wxyz, scipy's (ω, v) exponential coordinates read as a twist, and
    # ParkRavani's natural ends instead of scipy's.
    ns = namespace
    with jax.numpy_rank_promotion("allow"):
        pairs = [
            ("jaxlie.manifold.rminus(Rj, Rj2)", "lie.rminus(R, R2)"),
            ("Rotation.from_quat(q_xyzw)", "lie.SO3(wxyz=q_xyzw)"),
            ("RigidTransform.from_exp_coords(xi)", "lie.SE3.exp(xi)"),
            ("RotationSpline(times, rk)(t)", "splines.ParkRavani(times, K).evaluate(t)"),
        ]
        for peer, wrong in pairs:
            with pytest.raises(AssertionError):
                _same(_numbers(_run(wrong, ns)), _numbers(_run(peer, ns)), wrong)
