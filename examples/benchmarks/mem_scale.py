"""Peak memory (and run time) of smoothing and spline evaluation at 10⁷ samples (float32).

Run each case in its own process (about 2 GB, a few seconds; the geodesic and robust
methods half a minute). The script compiles the call first, then resets the process's
peak resident set size (Linux ``/proc/self/clear_refs``) and runs it once: ``op_peak`` is
the peak RSS during the call minus the RSS just before it (the runtime, the compiled code
and the input are resident by then), and ``s`` the call's run time (compilation excluded):

    PYTHONPATH=. /usr/bin/time -v python examples/benchmarks/mem_scale.py smooth
    PYTHONPATH=. /usr/bin/time -v python examples/benchmarks/mem_scale.py spline
    PYTHONPATH=. /usr/bin/time -v python examples/benchmarks/mem_scale.py none   # baseline

(`--json` prints the result as one JSON line; `rows()` runs the report's cases.)

Cases:

- ``smooth``: `smoothing.smooth` of an SO3 trajectory of T poses with a 5-tap binomial
  kernel (``--taps``); ``--method`` and ``--mode`` choose the mean and the edge mode,
  ``--se3`` SE3 poses, ``--block B`` the block size (default: smooth's own choice;
  ``--block 10000000`` is one block, the program without the loop, for comparison).
- ``smooth_time``: the time-aware path, ``times=`` float64 epoch seconds on the host at
  100 Hz, σ for 5-tap windows, float32 poses (``--f64`` float64; ``--se3``); the input
  counts the times' bytes too. Run twice, the second call measured (the times are
  concrete, so the call is not one jitted program).
- ``smooth_blocked``: the alias `smoothing.smooth_blocked` with ``--block`` samples per
  block.
- ``spline``: a spline of 1000 keys (``--kind``: bspline, bspline_se3, slerp, slerp_se3,
  squad, bezier, park_ravani, se3spline) at T times over its range; ``--rate`` evaluate
  (default), angular_velocity, angular_acceleration, linear_velocity,
  linear_acceleration; ``--direct``: the one-program evaluation (the spline's private
  chunking threshold set beyond T), for comparison with the chunked default.
- ``spline_map``: ``splines.evaluate_in_chunks(spline.evaluate, t, --block)``.
- ``none``: only the input is built.

Every method, edge mode and spline kind (one process each):

    for m in quaternion chordal geodesic robust; do for e in nearest shrink truncate wrap; do
      PYTHONPATH=. python examples/benchmarks/mem_scale.py smooth --method $m --mode $e
    done; done
    for k in bspline bspline_se3 slerp slerp_se3 squad bezier park_ravani se3spline; do
      PYTHONPATH=. python examples/benchmarks/mem_scale.py spline --kind $k
    done
"""

import argparse
import json
import resource
import time

import jax
import jax.numpy as jnp
import numpy as np

import lie
import smoothing
import splines

KINDS = ("bspline", "bspline_se3", "slerp", "slerp_se3", "squad", "bezier", "park_ravani")
KINDS = (*KINDS, "se3spline")
RATES = {
    "evaluate": (0, False),
    "angular_velocity": (1, False),
    "angular_acceleration": (2, False),
    "linear_velocity": (1, True),
    "linear_acceleration": (2, True),
}


def peak_mb() -> float:
    """The process's peak resident set size so far, in MB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e6


def reset_peak() -> None:
    """Resets the kernel's peak RSS (VmHWM) of this process (Linux)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError as e:
        raise SystemExit(f"this script needs /proc/self/clear_refs (Linux): {e}") from e


def hwm_mb() -> float:
    """The peak resident set size since the last `reset_peak`, in MB (VmHWM)."""
    with open("/proc/self/status") as f:
        line = next(x for x in f if x.startswith("VmHWM:"))
    return int(line.split()[1]) * 1024 / 1e6


def rss_mb() -> float:
    """The process's current resident set size, in MB."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 1e6


def _poses(n: int, se3: bool, dtype=jnp.float32):
    """n poses (all the same unit quaternion): built by one broadcast, so making the input
    does not raise the peak above what the measured operation needs."""
    q = jax.jit(lambda: jnp.full((n, 4), 0.5, dtype))()
    r = lie.SO3(wxyz=q)
    return lie.SE3(r, jax.jit(lambda: jnp.zeros((n, 3), dtype))()) if se3 else r


def _spline(kind: str):
    """A float32 spline of 1000 keys (random rotations, unit-normal translations) at key
    times 0, 1, …, 999 (the B-spline: 1000 control points, spacing 1)."""
    key = jax.random.PRNGKey(0)
    n = 1000
    rot = lie.SO3.sample_uniform(key, (n,), jnp.float32)
    pose = lie.SE3(rot, jax.random.normal(key, (n, 3), jnp.float32))
    times = np.arange(n, dtype=np.float64)
    if kind == "bspline":
        return splines.CumulativeBSpline(rot, 0.0, 1.0)
    if kind == "bspline_se3":
        return splines.CumulativeBSpline(pose, 0.0, 1.0)
    if kind in ("slerp", "slerp_se3"):
        return splines.Slerp(times, rot if kind == "slerp" else pose)
    if kind == "se3spline":
        return splines.SE3Spline(times, pose)
    cls = {"squad": splines.Squad, "bezier": splines.BezierSpline}.get(kind, splines.ParkRavani)
    return cls(times, rot)


def _outputs(out):
    return [x for x in jax.tree_util.tree_leaves(out) if x is not None]


def main(argv=None):
    """Builds the input, reports its size, runs the chosen case once, reports the output."""
    p = argparse.ArgumentParser()
    cases = ["smooth", "smooth_se3", "smooth_blocked", "smooth_time", "spline", "spline_map"]
    p.add_argument("case", choices=[*cases, "none"])
    p.add_argument("--method", default="quaternion")
    p.add_argument("--mode", default="nearest")
    p.add_argument("--block", type=int, default=None)
    p.add_argument("--n", type=int, default=10_000_000)
    p.add_argument("--taps", type=int, default=5)
    p.add_argument("--se3", action="store_true", help="smooth, smooth_time: SE3 poses")
    p.add_argument("--f64", action="store_true", help="smooth_time: float64 poses")
    p.add_argument("--kind", default="bspline", choices=KINDS)
    p.add_argument("--rate", default="evaluate", choices=list(RATES))
    p.add_argument("--direct", action="store_true", help="spline: one program, no chunks")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line")
    a = p.parse_args(argv)
    se3 = a.se3 or a.case == "smooth_se3"
    label = f"case={a.case}"
    times = None
    if a.case.startswith("spline"):
        spline = _spline(a.kind)
        lo, hi = (float(x) for x in spline.time_range)
        x = jax.jit(lambda: jnp.linspace(lo, hi, a.n, dtype=jnp.float32))()
        label += f" kind={a.kind} rate={a.rate}"
        if a.case == "spline":
            order, linear = RATES[a.rate]
            if a.direct:
                label += " direct"

                def run(t):
                    return _outputs(spline._evaluate(t, order, linear, chunking=(a.n, a.n)))

            else:

                def run(t):
                    return _outputs(getattr(spline, a.rate)(t))

        else:
            block = a.block or 1 << 16
            label += f" block={block}"

            def run(t):
                fn = getattr(spline, a.rate)
                return _outputs(splines.evaluate_in_chunks(fn, t, block))

    elif a.case == "smooth_time":
        # Epoch-scale float64 seconds on the host at 100 Hz with a little jitter; σ such
        # that the windows hold `--taps` samples (radius 3σ = (taps // 2) steps). Float32
        # poses by default (the offsets then travel as two float32 arrays).
        jax.config.update("jax_enable_x64", True)
        x = _poses(a.n, se3, jnp.float64 if a.f64 else jnp.float32)
        rng = np.random.default_rng(0)
        times = 1.7e9 + 0.01 * (np.arange(a.n) + 0.01 * rng.random(a.n))
        sigma = 0.01 * (a.taps // 2) / 3
        label += f" method={a.method} mode={a.mode} se3={se3} block={a.block}"

        def run(r):
            out = smoothing.smooth(
                r, times=times, sigma=sigma, method=a.method, mode=a.mode, block_size=a.block
            )
            return _outputs(out)

    else:
        x = _poses(a.n, se3)
        kernel = smoothing.binomial_kernel(a.taps, dtype=jnp.float32)
        label += f" method={a.method} mode={a.mode} se3={se3} block={a.block}"
        if a.case == "smooth_blocked":
            block = a.block or 1 << 16

            def run(r):
                out = smoothing.smooth_blocked(r, kernel, block, method=a.method, mode=a.mode)
                return _outputs(out)

        else:

            def run(r):
                out = smoothing.smooth(r, kernel, method=a.method, mode=a.mode, block_size=a.block)
                return _outputs(out)

    jax.block_until_ready(x)
    in_mb = sum(leaf.nbytes for leaf in jax.tree_util.tree_leaves(x)) / 1e6
    rss_input = rss_mb()
    if a.case == "none":
        print(f"{label} n={a.n} input={in_mb:.1f} MB rss={rss_input:.1f} MB")
        return
    if times is None:
        compiled = jax.jit(run).lower(x).compile()
        temp = compiled.memory_analysis().temp_size_in_bytes / 1e6
        call = compiled
    else:
        in_mb += times.nbytes / 1e6  # the float64 times are part of the input
        jax.block_until_ready(run(x))  # compiles (the second call is measured)
        temp, call = float("nan"), run
    reset_peak()
    before = rss_mb()
    if times is not None:
        # What the first call left resident (allocator caches) would hide part of the
        # second call's peak: measure from the resident size before the first call (an
        # upper bound: it also counts what compiling left behind).
        before = min(before, rss_input)
    t0 = time.perf_counter()
    out = jax.block_until_ready(call(x))
    seconds = time.perf_counter() - t0
    peak = hwm_mb()
    out_mb = sum(leaf.nbytes for leaf in out) / 1e6
    op = peak - before
    if a.json:
        print(
            json.dumps(
                dict(
                    label=label,
                    n=a.n,
                    input_mb=in_mb,
                    output_mb=out_mb,
                    temp_mb=temp,
                    rss_before_mb=before,
                    peak_mb=peak,
                    op_peak_mb=op,
                    seconds=seconds,
                )
            )
        )
        return
    print(
        f"{label} n={a.n} input={in_mb:.1f} MB output={out_mb:.1f} MB XLA_temp={temp:.1f} MB "
        f"rss_before={before:.1f} MB peak={peak:.1f} MB op_peak={op:.1f} MB = "
        f"{op / in_mb:.2f}x input = {op / out_mb:.2f}x output; {seconds:.2f} s"
    )


#: The cases of the report: (operation, size label, arguments), quick ones first.
REPORT_CASES = [
    ("smooth, quaternion, nearest", "SO3", ["smooth"]),
    ("CumulativeBSpline.evaluate", "times, 1000 keys", ["spline", "--kind", "bspline"]),
    ("smooth(times=, sigma=), quaternion", "SO3 + float64 times", ["smooth_time"]),
    ("ParkRavani.evaluate", "times, 1000 keys", ["spline", "--kind", "park_ravani"]),
    ("smooth, geodesic, nearest", "SO3", ["smooth", "--method", "geodesic"]),
    ("smooth, quaternion, nearest", "SE3", ["smooth", "--se3"]),
    (
        "CumulativeBSpline.angular_velocity",
        "times, 1000 keys",
        ["spline", "--kind", "bspline", "--rate", "angular_velocity"],
    ),
    ("Slerp.evaluate", "times, 1000 keys", ["spline", "--kind", "slerp"]),
    ("SE3Spline.evaluate", "times, 1000 keys", ["spline", "--kind", "se3spline"]),
]


def rows(quick: bool = False) -> list[dict]:
    """One process per case (peak RSS of the call above the RSS before it)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    here = Path(__file__).resolve().parent
    sys.path.insert(0, str(here))
    from _timing import row, sci

    root = here.parent.parent
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [env.get("PYTHONPATH"), str(root)]))
    n = 10**6 if quick else 10**7
    out = []
    for op, what, args in REPORT_CASES[:4] if quick else REPORT_CASES:
        cmd = [sys.executable, __file__, *args, "--n", str(n), "--json"]
        proc = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            err = proc.stderr.strip().splitlines()[-1] if proc.stderr else "failed"
            out.append(row("memory", op, f"{sci(n)} {what}", None, error=err[:80]))
            continue
        r = json.loads(proc.stdout.strip().splitlines()[-1])
        temp = r["temp_mb"]
        ratio = r["op_peak_mb"] / max(r["input_mb"], r["output_mb"])
        out.append(
            row(
                "memory",
                op,
                f"{sci(n)} {what}, float32",
                r["seconds"],
                **{
                    "arguments": "`" + " ".join(args) + "`",
                    "input": f"{r['input_mb']:.0f} MB",
                    "output": f"{r['output_mb']:.0f} MB",
                    "peak RSS increase": f"{r['op_peak_mb']:.0f} MB",
                    "× max(input, output)": f"{ratio:.2f}",
                    "XLA temporaries": "—" if temp != temp else f"{temp:.1f} MB",
                },
            )
        )
    return out


if __name__ == "__main__":
    main()
