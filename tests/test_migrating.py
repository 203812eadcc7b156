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
    """The python blocks and the table rows (peer, line, peer code, lietraj code, note)."""
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    rows = []
    peer = None
    for number, line in enumerate(text.splitlines(), 1):
        if not line.startswith("|"):
            peer = None
            continue
        cells = _cells(line)
        if cells[0] in PEERS and cells[1] == "lietraj":
            peer = cells[0]
            continue
        if peer is None or set(line) <= set("|- "):
            continue
        assert len(cells) == 3, f"docs/migrating.md:{number}: a row needs 3 cells: {line}"
        rows.append((peer, number, *cells))
    return blocks, rows


BLOCKS, ROWS = _parse(PAGE.read_text(encoding="utf-8"))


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
