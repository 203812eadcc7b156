"""Runs the benchmarks and writes BENCHMARKS.md: one table per area, with the machine.

Run:  python examples/benchmarks/report.py                 (the reference, ~20 min on 2 cores)
      python examples/benchmarks/report.py --quick --output bench_quick.md
      python examples/benchmarks/report.py --tree ../old-checkout --output old.md
      python examples/benchmarks/report.py --areas lie splines --json rows.json

Each area runs in its own Python process (`--worker AREA`, below) with ``--tree`` first on
PYTHONPATH, so the same benchmark code measures another source tree of `lie`, `splines`
and `smoothing`; the areas that need cold processes or their own flags (first calls, the
fit, memory, forced host devices) start further processes themselves, with the same
PYTHONPATH. The benchmark scripts are those of this checkout; they use the public API
only. `compare.py` alternates two trees and prints new/old per operation.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
sys.path.insert(0, str(HERE))
from _timing import WARM, load, markdown  # noqa: E402

#: area -> the functions (module, name) that return its rows. Run in this order.
AREAS = {
    "lie": [("bench_lie", "rows")],
    "splines": [("bench_splines", "rows"), ("bench_park_ravani", "rows")],
    "smoothing": [("bench_smoothing", "rows")],
    "fit": [("bench_fit", "rows")],
    "latency": [
        ("compile_times", "rows"),
        ("compile_times", "main_job_rows"),
        ("compile_times", "import_rows"),
    ],
    "memory": [("mem_scale", "rows")],
    "scale": [("bench_scale", "rows")],
    "accuracy": [("sigma_selection", "rows")],
    "video": [("video_speed", "measure"), ("video_example", "rows")],
}

B = "python examples/benchmarks/"
#: table -> (heading, command that reproduces it, what it shows[, the time column's name]).
#: In BENCHMARKS.md order; a new table (e.g. the video figures) is one more entry here and
#: one more function in an area of AREAS.
TABLES = {
    "lie": (
        "`lie` maps",
        B + "bench_lie.py",
        "Batched maps, jitted (jaxlie's too); scipy's `Rotation` on float64 numpy arrays, "
        "float64 rows only.",
    ),
    "jacobians": (
        "SE(3) Jacobians",
        B + "bench_lie.py",
        "jaxlie's only SE(3) Jacobian, `SE3.jlog()` (∂ log(T exp(δ))/∂δ, the same matrix as "
        "J_r⁻¹ of log T), is the peer of every row.",
    ),
    "metrics": (
        "Trajectory metrics",
        B + "bench_lie.py",
        "Matched SE3 poses (a random walk and a perturbed copy), translation errors after "
        "SE(3) alignment; RPE over consecutive frames. evo computes the same definitions.",
    ),
    "spline_eval": (
        "Spline evaluation",
        B + "bench_splines.py",
        "100 keys at non-uniform times, float64, sorted random times; R(t) alone, and R(t) "
        "with ω and ω̇. Peers: scipy `Slerp` for `Slerp`, scipy `RotationSpline` (C² cubic "
        "in rotation vectors) for `ParkRavani` (C² as well).",
    ),
    "spline_build": (
        "Spline construction",
        (B + "bench_splines.py", B + "bench_park_ravani.py"),
        "The jitted build from times and keys (float64); scipy builds the same keys. "
        "The global Park–Ravani spline solves its C² equations by damped Newton.",
    ),
    "means": (
        "Rotation means",
        B + "bench_smoothing.py",
        "One set of N rotations, RMS spread 0.3 rad. scipy's `Rotation.mean` (Markley's "
        "eigenvector method) gives the chordal mean: it is the peer of the float64 chordal "
        "rows.",
    ),
    "smoothing": (
        "Smoothing",
        B + "bench_smoothing.py",
        "One trajectory of T poses, 5-tap binomial kernel, mode 'nearest'. Peer: a scipy loop "
        "with one weighted `Rotation.mean` per window (timed on at most 5000 windows, scaled "
        "to T). The time-aware rows take float64 epoch times at 100 Hz with jitter (σ for "
        "5-sample windows); `select_sigma` scores 14 candidate σ by cross validation.",
    ),
    "fit": (
        "Fitting",
        B + "bench_fit.py",
        "`splines.fit_bspline` on the embedded TUM fr1/xyz ground truth with 1° and 1 cm of "
        "noise, knots every 0.1 s, smoothness (1e-3, 1e-2). The first call is in a fresh process without compilation cache (median of the cold "
        "runs). No peer: scipy, jaxlie and evo do not fit Lie-group splines.",
        "warm call",
    ),
    "latency": (
        "First calls (compile latency)",
        B + "compile_times.py --main-job --imports",
        "Each entry point in a fresh process without compilation cache; its first call "
        "includes tracing and compilation (median of the cold runs; the setup "
        "is not timed); XLA's default flags. The main job is the whole process "
        "`examples/smooth_trajectory.py --no-cache` (its own XLA flags). The import rows are "
        "fresh `python -c` processes (median of 5), the dependencies alone first.",
        "first call",
    ),
    "memory": (
        "Memory",
        B + "mem_scale.py CASE --n N",
        "One process per row: the call is compiled, the peak RSS reset, the call run once. "
        "Peak RSS increase: the peak during the call minus the RSS before it. Spline inputs "
        "are the times.",
        "run time",
    ),
    "scale": (
        "Forced host devices",
        B + "bench_scale.py",
        "Inputs sharded over an n-device mesh of forced host "
        "devices (`--xla_force_host_platform_device_count`), best of the repeats. They share "
        "the machine's cores: this shows the partitioning's overhead, not scaling.",
        "1 device",
    ),
    "validation": (
        "Validation (`lie.checks`)",
        B + "bench_scale.py",
        "The same functions with validation off and on, one device; "
        "'same program when off' compares the lowered modules.",
        "checks off",
    ),
    "accuracy": (
        "Accuracy: σ chosen from the data",
        B + "sigma_selection.py",
        "RMSE against the reference; `select_sigma` sees only the noisy poses and their "
        "times, the best fixed σ needs the reference.",
    ),
    "video": (
        "Video warping",
        B + "video_speed.py",
        "One 800 × 600 RGB uint8 frame and float32 maps. `lie.image.remap` against "
        "`cv2.remap` (INTER_LINEAR, BORDER_CONSTANT) on the same maps, timed alternately "
        "call by call (median of 50; --quick: 20), the CPU time of all threads beside the "
        "wall time; the maps of a global-shutter rotation homography and of "
        "`splines.inverse_map` (frame k into frame k+1's rolling-shutter rows), alone and "
        "with the warp; frames/s.",
    ),
    "video_example": (
        "Video example: calibration, alignment, stabilisation",
        B + "video_example.py",
        "`examples/stabilise_video.py` on the shared phone frames 99–150 "
        "(`../shared/data/phone_gyro`), every parameter estimated from those frames; the "
        "figures are the example's `metrics.json` (its `psnr` and `jitter`, the source "
        "repository's definitions, on the written PNGs); uncertainties are 1σ from the Gauss–Newton "
        "covariance. The wall time is the whole process, cold (no compilation cache).",
        "wall time",
    ),
}


#: Tables whose command takes no --quick (the quick run measures fewer or smaller cases).
NO_QUICK = {"memory", "accuracy"}


def worker(area: str, quick: bool) -> None:
    """Runs one area in this process and prints its rows as the last line (JSON)."""
    import importlib

    rows = []
    for module, name in AREAS[area]:
        rows += getattr(importlib.import_module(module), name)(quick)
    import lie

    print(json.dumps({"rows": rows, "lie": os.path.dirname(lie.__file__)}))


def run_area(area: str, tree: Path, quick: bool) -> dict:
    """One area in a fresh process with `tree` first on PYTHONPATH: {"rows", "lie", "s"}."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(tree), env.get("PYTHONPATH")]))
    cmd = [sys.executable, str(HERE / "report.py"), "--worker", area]
    cmd += ["--quick"] if quick else []
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"area {area} failed:\n{proc.stderr[-3000:]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["s"] = time.perf_counter() - t0
    expected = (tree / "lie").resolve()
    if Path(out["lie"]).resolve() != expected:
        raise RuntimeError(f"area {area} imported lie from {out['lie']}, not {expected}")
    return out


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "not installed"


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _memory() -> str:
    try:
        with open("/proc/meminfo") as f:
            kib = int(next(x for x in f if x.startswith("MemTotal")).split()[1])
        return f", {kib / 2**20:.0f} GiB"
    except (OSError, StopIteration):
        return ""


def _commit(tree: Path) -> str:
    proc = subprocess.run(
        ["git", "-C", str(tree), "log", "-1", "--format=%h %cs"], capture_output=True, text=True
    )
    dirty = subprocess.run(
        ["git", "-C", str(tree), "status", "--porcelain", "--untracked-files=no"],
        capture_output=True,
        text=True,
    )
    commit = proc.stdout.strip() or "no git"
    return commit + (" + uncommitted changes" if dirty.stdout.strip() else "")


def _label(tree: Path) -> str:
    """A tree's name for the report: no absolute path of this machine goes into it."""
    return "this checkout" if tree.resolve() == ROOT.resolve() else f"the tree {tree.name!r}"


def header(tree: Path, quick: bool) -> dict:
    packages = ("jax", "jaxlib", "numpy", "scipy", "jaxlie", "evo", "equinox", "optimistix")
    return {
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": f"{_cpu()}, {os.cpu_count()} cores{_memory()}, {platform.system()}",
        "versions": {"python": platform.python_version()} | {p: _version(p) for p in packages},
        "tree": f"{_label(tree)} ({_commit(tree)})",
        "scripts": f"{_label(ROOT)} ({_commit(ROOT)})",
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "mode": "quick" if quick else "full",
        "load_start": load(),
    }


def render(head: dict, rows: list[dict]) -> str:
    """BENCHMARKS.md from the header and the rows."""
    v = head["versions"]
    versions = ", ".join(f"{k} {v[k]}" for k in v)
    mode = (
        "`--quick` (small sizes, few repeats: a test of the script, not reference figures)"
        if head["mode"] == "quick"
        else "full"
    )
    lines = [
        "# Benchmarks",
        "",
        "Written by `python examples/benchmarks/report.py` (do not edit by hand); each table "
        "names the script that prints it alone. Ratios are lietraj's time over the peer's, "
        "measured in the same process next to it on the same data (below 1: lietraj is "
        "faster); — where a row has no peer or the peer is not installed.",
        "",
        f"- Date: {head['date']}; run time {head.get('run_s', 0) / 60:.1f} min; mode {mode}",
        f"- Machine: {head['machine']}; CPU backend",
        f"- Versions: {versions}",
        f"- Source tree: {head['tree']}"
        + (
            ""
            if head["tree"] == head.get("scripts", head["tree"])
            else f"; benchmark scripts: {head['scripts']}"
        ),
        f"- XLA_FLAGS: `{head['xla_flags']}`" if head["xla_flags"] else "- XLA_FLAGS: not set",
        f"- Load average (1, 5, 15 min): {head['load_start']} at the start, "
        f"{head.get('load_end', '?')} at the end",
        f"- Warm times: {WARM}; every call blocked on with `jax.block_until_ready`; host "
        "(scipy) calls the same way.",
    ]
    if head.get("failed"):
        lines.append(
            f"- **Failed areas** (see the run's error output): {', '.join(head['failed'])}"
        )
    for table, (title, command, text, *label) in TABLES.items():
        selected = [r for r in rows if r["table"] == table]
        if not selected:
            continue
        quick = " --quick" if head["mode"] == "quick" and table not in NO_QUICK else ""
        commands = (command,) if isinstance(command, str) else command
        commands = " and ".join(f"`{c}{quick}`" for c in commands)
        lines += ["", f"## {title}", "", f"{commands}: {text}", ""]
        lines += markdown(selected, label=label[0] if label else "lietraj")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="small sizes, few repeats (minutes)")
    p.add_argument("--tree", default=str(ROOT), help="source tree to measure (default: here)")
    p.add_argument("--output", default=str(ROOT / "BENCHMARKS.md"), help="markdown file")
    p.add_argument("--json", default=None, help="also write the raw rows to this file")
    p.add_argument("--areas", nargs="*", choices=list(AREAS), help="only these areas")
    p.add_argument("--worker", choices=list(AREAS), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        worker(args.worker, args.quick)
        return
    tree = Path(args.tree).resolve()
    head = header(tree, args.quick)
    t0 = time.perf_counter()
    rows, failed = [], []
    for area in args.areas or list(AREAS):
        try:
            out = run_area(area, tree, args.quick)
        except RuntimeError as e:  # the other areas still run; the report says so
            print(e, file=sys.stderr, flush=True)
            failed.append(area)
            continue
        print(f"{area}: {len(out['rows'])} rows in {out['s']:.0f} s", file=sys.stderr, flush=True)
        rows += out["rows"]
    head["failed"] = failed
    head["run_s"] = time.perf_counter() - t0
    head["load_end"] = load()
    Path(args.output).write_text(render(head, rows))
    print(f"wrote {args.output}", file=sys.stderr)
    if args.json:
        Path(args.json).write_text(json.dumps({"header": head, "rows": rows}, indent=1))
    if failed:
        sys.exit(f"failed areas: {', '.join(failed)}")


if __name__ == "__main__":
    main()
