"""examples/benchmarks/report.py: a tiny part of it, in process (the full run is minutes).

The `lie` rows of a run at N = 10 are rendered the way BENCHMARKS.md is written: one
table per area, the machine and versions in the header, every row with its peers'
columns, and none of the words of a diary.
"""

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples" / "benchmarks"))

import bench_lie  # noqa: E402
import report  # noqa: E402


def test_report_renders_a_tiny_lie_run():
    rows = bench_lie.map_rows([10], [np.float64], repeats=1)
    rows += bench_lie.jacobian_rows(10, repeats=1)
    assert {r["table"] for r in rows} == {"lie", "jacobians"}
    assert all(r["time"] > 0 for r in rows)
    head = report.header(ROOT, quick=True)
    head.update(run_s=1.0, load_end=head["load_start"])
    text = report.render(head, rows)
    lines = text.splitlines()
    assert lines[0] == "# Benchmarks"
    assert "## `lie` maps" in text and "## SE(3) Jacobians" in text
    for key in ("python", "jax", "jaxlib", "numpy", "scipy", "jaxlie"):
        assert f"{key} " in text
    assert "`python examples/benchmarks/bench_lie.py --quick`" in text
    tables = [line for line in lines if line.startswith("| operation")]
    assert len(tables) == 2
    assert "| jaxlie | lietraj / jaxlie | scipy | lietraj / scipy |" in tables[0]
    body = [line for line in lines if line.startswith("| SO3") or line.startswith("| SE3")]
    assert len(body) == 8  # one row per map at N = 10, float64
    assert all(line.count("|") == tables[0].count("|") for line in body)
    assert str(ROOT) not in text  # the header names no path of this machine


def test_every_table_of_the_areas_has_a_heading():
    names = {
        "lie",
        "jacobians",
        "metrics",
        "spline_eval",
        "spline_build",
        "means",
        "smoothing",
        "fit",
    }
    names |= {"latency", "memory", "scale", "validation", "accuracy", "video", "video_example"}
    assert names == set(report.TABLES)
    assert all(
        Path(ROOT / "examples" / "benchmarks" / f"{m}.py").exists()
        for fns in report.AREAS.values()
        for m, _ in fns
    )
