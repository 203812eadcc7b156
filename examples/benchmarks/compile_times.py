"""First call (cold: fresh process, no compilation cache) vs warm call of each public entry point.

Run:  python examples/benchmarks/compile_times.py            (every entry point, 3 cold runs)
      python examples/benchmarks/compile_times.py --quick    (every sixth, 1 cold run)
      python examples/benchmarks/compile_times.py --main-job (also the whole main job)
      python examples/benchmarks/compile_times.py --only fit_bspline smooth
      python examples/benchmarks/compile_times.py --classic-emitter   (the examples' setting)

Each entry point runs in its own fresh Python process with JAX's persistent compilation
cache off, so its first call pays tracing and compilation exactly as a new user's first
call does. The setup (imports, data) is not timed. Printed: the median over the cold runs
of the first call (wall and CPU seconds of the process: the CPU time is less sensitive to
other load on a shared machine) and of the second (warm) call. XLA's default CPU code
generator is used unless ``--classic-emitter`` adds ``--xla_cpu_use_fusion_emitters=false``
to XLA_FLAGS (what the examples do on jaxlib 0.10).
The target: a first call within 1 s for every public map, spline build and evaluation
and mean (fit_bspline: 3 s, its run included).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import fmt_time, print_rows, row  # noqa: E402

COMMON = """
import time, json, sys
import numpy as np
import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
import lie, splines, smoothing

# Data made with numpy only, so that no lietraj program is compiled before the timed call.
rng = np.random.default_rng(0)

def np_exp(w):
    th = np.linalg.norm(w, axis=-1, keepdims=True)
    return np.concatenate([np.cos(th / 2), np.sinc(th / (2 * np.pi)) / 2 * w], axis=-1)

def np_matrix(q):
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                     2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                     2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
                    -1).reshape(*q.shape[:-1], 3, 3)

omega = jnp.asarray(rng.normal(size=(1000, 3)))
xi = jnp.asarray(rng.normal(size=(1000, 6)))
q1, q2 = np_exp(rng.normal(size=(1000, 3))), np_exp(rng.normal(size=(1000, 3)))
R, R2 = lie.SO3(wxyz=jnp.asarray(q1)), lie.SO3(wxyz=jnp.asarray(q2))
T = lie.SE3(R, jnp.asarray(rng.normal(size=(1000, 3))))
M = np_matrix(q1)
times = np.sort(rng.uniform(0, 10, 100)); times[0] = 0.0; times[-1] = 10.0
keys = lie.SO3(wxyz=jnp.asarray(np_exp(np.cumsum(0.2 * rng.normal(size=(100, 3)), axis=0))))
t_eval = jnp.linspace(0.0, 10.0, 1000)
sets = lie.SO3(wxyz=jnp.asarray(q1.reshape(10, 100, 4)))
traj = lie.SE3(R, jnp.asarray(np.cumsum(rng.normal(size=(1000, 3)), axis=0)))
T2 = lie.SE3(R2, jnp.asarray(rng.normal(size=(1000, 3))))
poses = lie.SE3(keys, jnp.asarray(np.cumsum(rng.normal(size=(100, 3)), axis=0)))
control = lie.SO3(wxyz=jnp.asarray(q1.reshape(250, 4, 4)))
kernel = np.exp(-0.5 * (np.arange(-6, 7) / 2.0) ** 2); kernel /= kernel.sum()
"""

# name: (setup, call). The call is timed twice: first (cold) and second (warm).
ENTRIES: dict[str, tuple[str, str]] = {
    "SO3.exp": ("", "lie.SO3.exp(omega).wxyz"),
    "SO3.log": ("", "R.log()"),
    "SO3.from_matrix": ("", "lie.SO3.from_matrix(M).wxyz"),
    "SO3 @ SO3": ("", "(R @ R2).wxyz"),
    "SO3.apply": ("", "R.apply(omega)"),
    "SE3.exp": ("", "lie.SE3.exp(xi).translation"),
    "SE3.log": ("", "T.log()"),
    "se3_right_jacobian_inverse": ("", "lie.se3_right_jacobian_inverse(xi)"),
    "so3_left_jacobian_inverse": ("", "lie.so3_left_jacobian_inverse(omega)"),
    "SE3 @ SE3": ("", "(T @ T2).translation"),
    "SE3.apply": ("", "T.apply(omega)"),
    "SE3.inverse": ("", "T.inverse().translation"),
    "SE3.as_matrix": ("", "T.as_matrix()"),
    "SE3.from_matrix": ("", "lie.SE3.from_matrix(np.asarray(T.as_matrix())).translation"),
    "SE3.adjoint": ("", "T.adjoint()"),
    "SO3.as_euler": ("", "R.as_euler('zyx')"),
    "SO3.from_euler": ("", "lie.SO3.from_euler('zyx', omega).wxyz"),
    "rplus (SE3)": ("", "lie.rplus(T, xi).translation"),
    "rminus (SE3)": ("", "lie.rminus(T, T2)"),
    "geodesic_distance": ("", "lie.geodesic_distance(R, R2)"),
    "nearest_rotation_matrix": ("", "lie.nearest_rotation_matrix(jnp.asarray(M))"),
    "slerp": ("", "splines.slerp(R, R2, 0.3).wxyz"),
    "se3_geodesic": ("", "splines.se3_geodesic(T, T2, 0.3).translation"),
    "se3_decoupled": ("", "splines.se3_decoupled(T, T2, 0.3).translation"),
    "bezier": ("", "splines.bezier(control, 0.3).wxyz"),
    "Slerp build+evaluate": ("", "splines.Slerp(times, keys).evaluate(t_eval).wxyz"),
    "Slerp SE3 build+evaluate": ("", "splines.Slerp(times, poses).evaluate(t_eval).translation"),
    "Squad build+evaluate": ("", "splines.Squad(times, keys).evaluate(t_eval).wxyz"),
    "BezierSpline build+evaluate": ("", "splines.BezierSpline(times, keys).evaluate(t_eval).wxyz"),
    "ParkRavani build+evaluate": ("", "splines.ParkRavani(times, keys).evaluate(t_eval).wxyz"),
    "ParkRavani angular_acceleration": (
        "s = splines.ParkRavani(times, keys); jax.block_until_ready(s.knot_velocities)",
        "s.angular_acceleration(t_eval)",
    ),
    "SE3Spline build+evaluate": (
        "",
        "splines.SE3Spline(times, poses).evaluate(t_eval).translation",
    ),
    "CumulativeBSpline evaluate": (
        "b = splines.CumulativeBSpline(keys, 0.0, 0.1)",
        "b.evaluate(jnp.linspace(0.0, 9.7, 1000)).wxyz",
    ),
    "quaternion_mean": ("", "smoothing.quaternion_mean(sets).wxyz"),
    "chordal_mean": ("", "smoothing.chordal_mean(sets).wxyz"),
    "geodesic_mean": ("", "smoothing.geodesic_mean(sets).wxyz"),
    "robust_mean": ("", "smoothing.robust_mean(sets).wxyz"),
    "manton_mean": ("", "smoothing.manton_mean(sets).wxyz"),
    "smooth quaternion": ("", "smoothing.smooth(traj, kernel).translation"),
    "smooth geodesic": ("", "smoothing.smooth(traj, kernel, method='geodesic').translation"),
    "lie.metrics.ape (1000 matched poses)": (
        "import lie.metrics",
        "lie.metrics.ape(T, T2, align='se3').errors",
    ),
    "lie.metrics.rpe (1000 matched poses)": (
        "import lie.metrics",
        "lie.metrics.rpe(T, T2, align='se3').errors",
    ),
    "fit_bspline (3000 poses)": (
        textwrap.dedent(
            """
            from lie.io import load_tum
            ref = load_tum("examples/data/freiburg1_xyz-groundtruth.txt")
            k1, k2 = jax.random.split(jax.random.PRNGKey(0))
            n = len(ref)
            noisy = lie.SE3(ref.poses.rotation @ lie.SO3.exp(np.deg2rad(1.0) * jax.random.normal(k1, (n, 3))),
                            ref.poses.translation + 0.01 * jax.random.normal(k2, (n, 3)))
            tt = ref.timestamps - ref.timestamps[0]
            """
        ),
        "splines.fit_bspline(tt, noisy, 0.1, rotation_sigma=np.deg2rad(1.0), "
        "translation_sigma=0.01, smoothness=(1e-3, 1e-2))[0].control.translation",
    ),
}


CLASSIC_EMITTER = "--xla_cpu_use_fusion_emitters=false"


def child_env(classic: bool = False) -> dict:
    """A cold child's environment: no compilation cache; an outer PYTHONPATH (another
    source tree, see report.py --tree) comes before this checkout."""
    env = dict(os.environ)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env["JAX_ENABLE_COMPILATION_CACHE"] = "false"
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [env.get("PYTHONPATH"), str(ROOT)]))
    if classic:
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + CLASSIC_EMITTER).strip()
    return env


def _child(name: str, classic: bool) -> dict:
    setup, call = ENTRIES[name]
    code = (
        COMMON
        + setup
        + f"""
c0 = time.process_time(); t0 = time.perf_counter(); jax.block_until_ready({call})
first = time.perf_counter() - t0; cpu = time.process_time() - c0
t0 = time.perf_counter(); jax.block_until_ready({call}); warm = time.perf_counter() - t0
print(json.dumps({{"first": first, "cpu": cpu, "warm": warm}}))
"""
    )
    out = subprocess.run(
        # -P: the working directory (this checkout, for the data files) is not put first
        # on sys.path, so PYTHONPATH decides which tree is imported (report.py --tree).
        [sys.executable, "-P", "-c", code],
        cwd=ROOT,
        env=child_env(classic),
        capture_output=True,
        text=True,
    )
    if out.returncode != 0:
        return {"error": out.stderr.strip().splitlines()[-1] if out.stderr else "failed"}
    return json.loads(out.stdout.strip().splitlines()[-1])


def _size(name: str) -> str:
    """The size of an entry point's arguments (COMMON's data)."""
    if "fit_bspline" in name:
        return "3000 poses"
    if "_mean" in name:
        return "10 sets of 100"
    if name.startswith("smooth"):
        return "T = 1000"
    if "build" in name or "ParkRavani" in name or "BSpline" in name:
        return "100 keys, 10³ times"
    if name == "bezier":
        return "250 × 4 control points"
    return "10³"


def _median(values):
    return sorted(values)[len(values) // 2]


def rows(quick: bool = False, runs: int = 3, only=None, classic: bool = False) -> list[dict]:
    """One row per entry point: the first call (median over cold processes), its CPU time
    and the warm (second) call."""
    runs = 1 if quick else runs
    names = [n for n in ENTRIES if not only or any(s in n for s in only)]
    if quick and not only:
        names = names[::6]  # every sixth entry point
    out = []
    for name in names:
        results = [_child(name, classic) for _ in range(runs)]
        errors = [r["error"] for r in results if "error" in r]
        if errors:
            out.append(row("latency", name, _size(name), None, error=errors[0][:80]))
            continue
        first = _median([r["first"] for r in results])
        cpu = _median([r["cpu"] for r in results])
        warm = _median([r["warm"] for r in results])
        out.append(
            row(
                "latency",
                name,
                _size(name),
                first,
                **{"first call, CPU": fmt_time(cpu), "warm call": fmt_time(warm)},
            )
        )
    return out


def _phases(stdout: str) -> dict:
    """The main job's "Phase times" table: {phase: seconds}."""
    lines = stdout.splitlines()
    try:
        start = next(i for i, x in enumerate(lines) if x.startswith("Phase times")) + 3
    except StopIteration:
        return {}
    out = {}
    for line in lines[start:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if not line.startswith("|") or len(cells) != 2:
            break
        out[cells[0]] = float(cells[1])
    return out


def main_job_rows(quick: bool = False, runs: int = 3) -> list[dict]:
    """The main job, ``examples/smooth_trajectory.py --no-cache``, as a whole cold process
    (imports, data, select_sigma, smoothing, the B-spline fit and the figure), and the
    phase times it prints (medians over the runs)."""
    import tempfile
    import time

    runs = 1 if quick else runs
    op = "main job: examples/smooth_trajectory.py --no-cache" + (" --quick" if quick else "")
    times, phases = [], []
    with tempfile.TemporaryDirectory() as out_dir:
        cmd = [sys.executable, str(ROOT / "examples" / "smooth_trajectory.py"), "--no-cache"]
        cmd += ["--out", out_dir] + (["--quick"] if quick else [])
        for _ in range(runs):
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, cwd=ROOT, env=child_env(), capture_output=True, text=True)
            times.append(time.perf_counter() - t0)
            if proc.returncode != 0:
                err = proc.stderr.strip().splitlines()[-1] if proc.stderr else "failed"
                return [row("latency", op, "whole process", None, error=err[:80])]
            phases.append(_phases(proc.stdout))
    out = [row("latency", op, "whole process", _median(times))]
    for name in phases[0]:
        if name != "total":
            values = [p[name] for p in phases if name in p]
            out.append(row("latency", f"main job, phase: {name}", "", _median(values)))
    return out


IMPORTS = {
    "import jax, equinox, optimistix (the dependencies)": "import jax, equinox, optimistix",
    "import lie (submodules load on first use)": "import lie",
    "import lie, splines, smoothing": "import lie, splines, smoothing",
    "import lie; every lie submodule touched": (
        "import lie; [getattr(lie, m) for m in ('io', 'align', 'metrics', 'offset', "
        "'trajectory', 'sim3', 'camera', 'image', 'testing', 'commands')]"
    ),
}


def import_rows(quick: bool = False, runs: int = 5) -> list[dict]:
    """The wall time of a fresh ``python -c "import ..."`` process (median of the runs), the
    dependencies alone first: what `import lie` costs on top of JAX."""
    import time

    runs = 1 if quick else runs
    out = []
    for op, code in IMPORTS.items():
        times = []
        for _ in range(runs):
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=child_env())
            times.append(time.perf_counter() - t0)
            if proc.returncode != 0:
                return [*out, row("latency", op, "whole process", None, error="failed")]
        out.append(row("latency", op, "whole process", _median(times)))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="one cold run of every sixth entry")
    p.add_argument("--runs", type=int, default=3, help="cold runs per entry point")
    p.add_argument("--only", nargs="*", help="substrings of entry point names to run")
    p.add_argument("--main-job", action="store_true", help="also time the main job")
    p.add_argument("--imports", action="store_true", help="also time `import lie` and peers")
    p.add_argument(
        "--classic-emitter",
        action="store_true",
        help=f"add {CLASSIC_EMITTER} to XLA_FLAGS (XLA's classic CPU code generator)",
    )
    args = p.parse_args()
    out = rows(args.quick, args.runs, args.only, args.classic_emitter)
    if args.main_job:
        out += main_job_rows(args.quick, args.runs)
    if args.imports:
        out += import_rows(args.quick)
    print_rows(out)


if __name__ == "__main__":
    main()
