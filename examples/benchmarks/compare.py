"""The same benchmarks on two source trees, alternated, and new / old per operation.

Run:  python examples/benchmarks/compare.py ../old-checkout             (this checkout is new)
      python examples/benchmarks/compare.py OLD --new NEW --rounds 3 --areas lie splines
      python examples/benchmarks/compare.py OLD --quick --areas lie      (a fast check)

Each round runs every area once per tree, one fresh process per area (report.py's worker,
with the tree first on PYTHONPATH), alternating the order (old, new; then new, old) so
that a slow phase of the machine hits both trees alike. Printed, per operation: the median
over the rounds of each tree's time (warm calls; for `latency`, the cold first call) and
new / old (below 1: the new tree is faster). It writes no BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _timing import fmt_ratio, fmt_time, load  # noqa: E402
from report import AREAS, ROOT, _commit, run_area  # noqa: E402

#: What the time of a table's rows is.
KIND = {"latency": "first call", "memory": "one call", "scale": "1 device, best"}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("old", help="the old source tree (e.g. a git worktree of an earlier commit)")
    p.add_argument("--new", default=str(ROOT), help="the new source tree (default: here)")
    p.add_argument("--rounds", type=int, default=2, help="runs of each area per tree")
    p.add_argument("--quick", action="store_true", help="the areas' small sizes")
    p.add_argument(
        "--areas",
        nargs="*",
        choices=list(AREAS),
        default=["lie", "splines", "smoothing", "fit"],
        help="areas to compare (default: the warm ones and the fit)",
    )
    p.add_argument("--json", default=None, help="also write the raw times to this file")
    args = p.parse_args(argv)
    trees = {"old": Path(args.old).resolve(), "new": Path(args.new).resolve()}
    start = load()
    times: dict[tuple, dict[str, list]] = {}
    for k in range(args.rounds):
        order = ("old", "new") if k % 2 == 0 else ("new", "old")
        for area in args.areas:
            for which in order:
                out = run_area(area, trees[which], args.quick)
                print(f"round {k + 1}: {area} {which} {out['s']:.0f} s", file=sys.stderr)
                for r in out["rows"]:
                    key = (r["table"], r["op"], r["size"])
                    times.setdefault(key, {"old": [], "new": []})[which].append(r["time"])
    print(f"old: {trees['old']} ({_commit(trees['old'])})")
    print(f"new: {trees['new']} ({_commit(trees['new'])})")
    print(
        f"{args.rounds} rounds, alternating; load average {start} at the start, {load()} at the end"
    )
    print("\n| table | operation | size | time | old | new | new / old |")
    print("|---|---|---|---|---|---|---|")
    medians = {}
    for (table, op, size), t in times.items():
        m = {w: statistics.median(v) if v and None not in v else None for w, v in t.items()}
        medians[f"{table} | {op} | {size}"] = m
        print(
            f"| {table} | {op} | {size} | {KIND.get(table, 'warm')} | {fmt_time(m['old'])} "
            f"| {fmt_time(m['new'])} | {fmt_ratio(m['new'], m['old'])} |"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(medians, indent=1))
    return medians


if __name__ == "__main__":
    main()
