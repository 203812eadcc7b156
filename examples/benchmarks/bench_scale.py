"""Scale benchmark: sharded throughput at 1, 2 and 4 host devices, and validation overhead.

    PYTHONPATH=. python examples/benchmarks/bench_scale.py [--quick]

For each device count n the script starts itself in a subprocess with
``XLA_FLAGS=--xla_force_host_platform_device_count=n``, places the inputs with a
`NamedSharding` over an n-device mesh (batch axis, or the time axis for the long
trajectory) and times the jitted call (best of several runs after a warm-up). The forced
host devices share the machine's cores, so on a 2-core machine nothing speeds up beyond
2 devices: the table shows the partitioning overhead, not a scaling result. Then, in this
process on one device, it times the same functions with `lie.checks` validation off and
on (the time column: checks off). Prints markdown tables.
"""

import argparse
import json
import os
import subprocess
import sys
import time

import jax
import jax.numpy as jnp

import lie
import smoothing


def best_time(f, *args, repeats: int = 5) -> float:
    """Best wall time of ``f(*args)`` over `repeats` runs after one warm-up call."""
    jax.block_until_ready(f(*args))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def _sizes(quick: bool) -> dict:
    if quick:
        return {"maps": 1 << 18, "traj": (32, 4096), "long": 1 << 18, "repeats": 3}
    return {"maps": 1 << 21, "traj": (64, 16384), "long": 1 << 21, "repeats": 5}


def _workloads(sizes):
    """name -> (function, inputs, axis to shard, number of items processed)."""
    key = jax.random.PRNGKey(0)
    k1, k2 = jax.random.split(key)
    n = sizes["maps"]
    omega = jax.random.normal(k1, (n, 3), jnp.float32)
    rot = lie.SO3.exp(omega)
    b, t = sizes["traj"]
    traj = lie.SO3.exp(0.05 * jnp.cumsum(jax.random.normal(k2, (b, t, 3), jnp.float32), 1))
    long = lie.SO3.exp(0.05 * jnp.cumsum(jax.random.normal(k2, (sizes["long"], 3), jnp.float32), 0))
    kernel = smoothing.binomial_kernel(5, dtype=jnp.float32)
    return {
        "SO3.exp": (lambda w: lie.SO3.exp(w).wxyz, omega, n),
        "SO3.log": (lambda r: r.log(), rot, n),
        "compose": (lambda r: (r @ r).wxyz, rot, n),
        "smooth (batch of trajectories)": (lambda r: smoothing.smooth(r, kernel).wxyz, traj, b * t),
        "smooth (one trajectory, time split)": (
            lambda r: smoothing.smooth(r, kernel).wxyz,
            long,
            sizes["long"],
        ),
    }


def worker(quick: bool) -> None:
    """Runs in a subprocess with n forced devices; prints JSON {name: seconds}."""
    from jax.sharding import AxisType, NamedSharding
    from jax.sharding import PartitionSpec as P

    sizes = _sizes(quick)
    n_dev = len(jax.devices())
    mesh = jax.make_mesh((n_dev,), ("d",), axis_types=(AxisType.Auto,))
    out = {"devices": n_dev}
    kernel = smoothing.binomial_kernel(5, dtype=jnp.float32)
    work = _workloads(sizes)
    long = work["smooth (one trajectory, time split)"][1]
    cases = {name: (f, x) for name, (f, x, _) in work.items()}
    cases["smooth_sharded (one trajectory, halo exchange)"] = (
        lambda r: smoothing.smooth_sharded(r, kernel, mesh, "d").wxyz,
        long,
    )
    for name, (f, x) in cases.items():
        placed = jax.device_put(x, NamedSharding(mesh, P("d")))
        try:
            out[name] = best_time(jax.jit(f), placed, repeats=sizes["repeats"])
        except Exception as e:  # a failure is reported in the table, not hidden
            out[name] = None
            out.setdefault("errors", {})[name] = f"{type(e).__name__}: {str(e)[:70]}"
    print(json.dumps(out))


def validation_overhead(quick: bool):
    """(name, off seconds, on seconds, identical HLO when off) on one device."""
    sizes = _sizes(quick)
    rows = []
    work = _workloads(sizes)
    kernel = smoothing.binomial_kernel(5, dtype=jnp.float32)
    cases = {
        "SO3(wxyz=q).log()  [unit check]": (
            lambda q: lie.SO3(wxyz=q).log(),
            work["SO3.log"][1].wxyz,
        ),
        "SO3.exp  [finite check]": (lambda w: lie.SO3.exp(w).wxyz, work["SO3.exp"][1]),
        "SO3.from_matrix  [rotation check]": (
            lambda m: lie.SO3.from_matrix(m).wxyz,
            work["SO3.log"][1].as_matrix(),
        ),
        "smooth  [trajectory check + SO3()]": (
            lambda q: smoothing.smooth(lie.SO3(wxyz=q), kernel).wxyz,
            work["smooth (batch of trajectories)"][1].wxyz,
        ),
    }
    for name, (f, x) in cases.items():
        hlo_plain = jax.jit(f).lower(x).as_text()
        off = best_time(jax.jit(f), x, repeats=sizes["repeats"])
        with lie.checks.validation():
            on = best_time(jax.jit(f), x, repeats=sizes["repeats"])
        lie.checks.disable()
        same = jax.jit(f).lower(x).as_text() == hlo_plain and "callback" not in hlo_plain
        rows.append((name, x.shape, off, on, same))
    return rows


def rows(quick: bool = False) -> list[dict]:
    """Sharded throughput (one subprocess per device count) and validation overhead."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _timing import fmt_time, row

    sizes = _sizes(quick)
    results = []
    for n in (1, 2, 4):
        env = dict(os.environ)
        env["XLA_FLAGS"] = (
            env.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={n}"
        ).strip()
        cmd = [sys.executable, __file__, "--worker"] + (["--quick"] if quick else [])
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
        results.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    items = {name: count for name, (_, _, count) in _workloads(sizes).items()}
    items["smooth_sharded (one trajectory, halo exchange)"] = sizes["long"]
    out = []
    for name, count in items.items():
        extra = {f"{r['devices']} devices": fmt_time(r[name]) for r in results[1:]}
        errors = [r["errors"][name] for r in results if name in r.get("errors", {})]
        if errors:
            extra["error"] = f"{len(errors)} of {len(results)} device counts: {errors[0]}"
        out.append(row("scale", name, f"{count}, float32", results[0][name], **extra))
    for name, shape, off, on, same in validation_overhead(quick):
        out.append(
            row(
                "validation",
                name,
                str(tuple(shape)),
                off,
                **{
                    "checks on": fmt_time(on),
                    "overhead": f"{(on / off - 1) * 100:+.0f}%",
                    "same program when off": same,
                },
            )
        )
    return out


def main():
    """Parent: one subprocess per device count, then the validation overhead here."""
    p = argparse.ArgumentParser()
    p.add_argument("--quick", action="store_true", help="small sizes (about a minute)")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.worker:
        worker(a.quick)
        return
    from _timing import print_rows

    print_rows(rows(a.quick))


if __name__ == "__main__":
    main()
