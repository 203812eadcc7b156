"""Latency of `splines.fit_bspline`: first call (compilation included) against a warm call.

Each case runs in a fresh Python process with JAX's persistent compilation cache off (the
environment variable JAX_COMPILATION_CACHE_DIR is removed as well), so the first call
compiles from nothing; the table shows the median of the runs. The workload is the one of
`examples/smooth_trajectory.py`: the embedded TUM fr1/xyz ground truth (3000 poses), seeded noise of 1° and 1 cm per axis,
knots every 0.1 s, smoothness (1e-3, 1e-2). Columns:

- first call: the wall time of the first `fit_bspline` call, from the call to the
  returned spline (blocked on), compilation and the solver's run included;
- warm call (the time column): the same call again (median of three);
- compiles (first): XLA compilations during the first call (the solver's program, and
  what the returned `CumulativeBSpline` compiles for itself);
- compiles (same class): solver compilations for a second problem in the same size classes
  (the first 90% of the samples: fewer samples and fewer knots); 0 means no
  recompilation.

Run:  python examples/benchmarks/bench_fit.py [--runs 3] [--quick] [--case NAME ...]

No peer: none of scipy, jaxlie or evo fits a Lie-group spline.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
sys.path.insert(0, str(HERE))
from _timing import fmt_time, print_rows, row  # noqa: E402

CASES = {
    "SE3 float64, 3000 poses": dict(x64=True, n=None, se3=True),
    "SE3 float32, 3000 poses": dict(x64=False, n=None, se3=True),
    "SO3 float64, 3000 poses": dict(x64=True, n=None, se3=False),
    "SE3 float64, 600 poses": dict(x64=True, n=600, se3=True),
}


def child(case: str) -> None:
    """One cold measurement, printed as JSON (runs in its own process)."""
    spec = CASES[case]
    import jax

    jax.config.update("jax_enable_compilation_cache", False)
    jax.config.update("jax_enable_x64", spec["x64"])
    import numpy as np

    sys.path.insert(0, str(ROOT / "examples"))
    from _common import EMBEDDED, add_noise

    from lie.io import load_tum
    from splines import fit_bspline

    counts: dict[str, int] = {}

    def listener(event, duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            name = str(kwargs.get("fun_name"))
            counts[name] = counts.get(name, 0) + 1

    ref = load_tum(EMBEDDED)
    n = spec["n"] or len(ref)
    t = ref.timestamps[:n]
    noisy = add_noise(ref.poses[:n], 0, np.deg2rad(1.0), 0.01)
    poses = noisy if spec["se3"] else noisy.rotation
    jax.block_until_ready(poses)

    def fit(times, p):
        spline, info = fit_bspline(
            times - times[0],
            p,
            0.1,
            rotation_sigma=np.deg2rad(1.0),
            translation_sigma=0.01,
            smoothness=(1e-3, 1e-2),
        )
        jax.block_until_ready(spline.control)
        return info

    jax.monitoring.register_event_duration_secs_listener(listener)
    t0 = time.perf_counter()
    info = fit(t, poses)
    first = time.perf_counter() - t0
    first_counts = dict(counts)
    warm = []
    for _ in range(3):
        t0 = time.perf_counter()
        fit(t, poses)
        warm.append(time.perf_counter() - t0)
    counts.clear()
    k = int(0.9 * n)
    fit(t[:k], poses[:k])
    print(
        json.dumps(
            {
                "first": first,
                "warm": statistics.median(warm),
                "compiles_first": sum(first_counts.values()),
                "compiled": sorted(first_counts),
                "solver_compiles_first": sum(v for c, v in first_counts.items() if "_solve" in c),
                "solver_compiles_same_class": sum(v for c, v in counts.items() if "_solve" in c),
                "steps": int(info.num_steps),
                "converged": bool(info.converged),
                "cost": float(info.cost),
            }
        )
    )


def child_env() -> dict:
    """The environment of a cold child: no compilation cache; an outer PYTHONPATH (another
    source tree, see report.py --tree) comes before this checkout."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["JAX_ENABLE_COMPILATION_CACHE"] = "false"
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [env.get("PYTHONPATH"), str(ROOT)]))
    return env


def run(case: str) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--child", case],
        check=True,
        capture_output=True,
        text=True,
        env=child_env(),
        cwd=ROOT,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def rows(quick: bool = False, runs: int = 3, cases=None) -> list[dict]:
    """One row per case: the warm call's time, the first call's and the solver's counts."""
    cases = cases or (list(CASES)[:2] if quick else list(CASES))
    runs = 1 if quick else runs
    out = []
    for case in cases:
        results = [run(case) for _ in range(runs)]
        first = statistics.median(r["first"] for r in results)
        warm = statistics.median(r["warm"] for r in results)
        r0 = results[0]
        name, size = case.split(", ", 1)
        out.append(
            row(
                "fit",
                f"fit_bspline, {name}",
                size,
                warm,
                **{
                    "first call": fmt_time(first),
                    "compilations (first call)": r0["compiles_first"],
                    "recompilations (same size class)": max(
                        r["solver_compiles_same_class"] for r in results
                    ),
                    "steps": r0["steps"],
                    "converged": r0["converged"],
                },
            )
        )
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3, help="cold runs per case (median)")
    p.add_argument("--quick", action="store_true", help="two cases, one run")
    p.add_argument("--case", action="append", choices=list(CASES), help="run only these cases")
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child is not None:
        child(args.child)
        return
    print_rows(rows(args.quick, args.runs, args.case))


if __name__ == "__main__":
    main(sys.argv[1:])
