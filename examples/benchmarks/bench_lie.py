"""Benchmark of the batched SO(3) maps against jaxlie, scipy and the memory floor.

Run:  python examples/benchmarks/bench_lie.py            (N = 1e3, 1e5, 1e6; both dtypes)
      python examples/benchmarks/bench_lie.py --quick    (N = 1e3, 1e4; a few repeats)

For each operation and N it prints the median wall time over repeats, the ratio to the
"floor" (a jitted function that reads the same input and writes an output of the same
shape and dtype, one add per element: the cost of moving the bytes), the ratio to jaxlie
and to scipy, and the compile time of our jitted function. Every number in a row is
measured in the same run, one after the other.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from lie import SO3

try:  # optional comparison libraries
    import jaxlie
except ImportError:  # pragma: no cover
    jaxlie = None
try:
    from scipy.spatial.transform import Rotation
except ImportError:  # pragma: no cover
    Rotation = None


def _median_time(fn, *args, repeats):
    jax.block_until_ready(fn(*args))  # warm up (compiled already for jitted fns)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _compile_time(fn, *args):
    t0 = time.perf_counter()
    jax.jit(fn).lower(*args).compile()
    return time.perf_counter() - t0


# Our operations, jaxlie's and scipy's, and the floor for each (same input, same output).
OPS = {
    "exp->quat": dict(
        ours=lambda w: SO3.exp(w).wxyz,
        jaxlie=lambda w: jaxlie.SO3.exp(w).wxyz,
        scipy=lambda w: Rotation.from_rotvec(w).as_quat(),
        floor=lambda w: jnp.concatenate([w, w[..., :1]], axis=-1) + 1,
        input="omega",
    ),
    "exp->matrix": dict(
        ours=lambda w: SO3.exp(w).as_matrix(),
        jaxlie=lambda w: jaxlie.SO3.exp(w).as_matrix(),
        scipy=lambda w: Rotation.from_rotvec(w).as_matrix(),
        floor=lambda w: jnp.concatenate([w, w, w], axis=-1).reshape((*w.shape[:-1], 3, 3)) + 1,
        input="omega",
    ),
    "log": dict(
        ours=lambda q: SO3(q).log(),
        jaxlie=lambda q: jaxlie.SO3(q).log(),
        scipy=lambda q: Rotation.from_quat(q).as_rotvec(),
        floor=lambda q: q[..., 1:] + q[..., :1],
        input="quat",
    ),
    "from_matrix->log": dict(
        ours=lambda m: SO3.from_matrix(m).log(),
        jaxlie=lambda m: jaxlie.SO3.from_matrix(m).log(),
        scipy=lambda m: Rotation.from_matrix(m).as_rotvec(),
        floor=lambda m: jnp.sum(m, axis=-1),
        input="matrix",
    ),
}


def _inputs(n, dtype, seed=0):
    rng = np.random.default_rng(seed)
    omega = rng.normal(size=(n, 3)) * 1.2
    r = SO3.exp(jnp.asarray(omega))
    return {
        "omega": np.asarray(omega, dtype),
        "quat": np.asarray(r.wxyz, dtype),
        "matrix": np.asarray(r.as_matrix(), dtype),
        # scipy takes scalar-last quaternions
        "quat_xyzw": np.asarray(r.as_xyzw(), np.float64),
    }


def run(sizes, dtypes, repeats_for):
    rows = []
    for dtype in dtypes:
        for n in sizes:
            data = _inputs(n, dtype)
            reps = repeats_for(n)
            for name, op in OPS.items():
                x_np = data[op["input"]]
                x = jnp.asarray(x_np)
                ours = jax.jit(op["ours"])
                floor = jax.jit(op["floor"])
                t_compile = _compile_time(op["ours"], x)
                t_ours = _median_time(ours, x, repeats=reps)
                t_floor = _median_time(floor, x, repeats=reps)
                t_jaxlie = t_scipy = float("nan")
                if jaxlie is not None:
                    with jax.numpy_rank_promotion("allow"):
                        t_jaxlie = _median_time(jax.jit(op["jaxlie"]), x, repeats=reps)
                if Rotation is not None:
                    x_sp = (
                        data["quat_xyzw"] if op["input"] == "quat" else np.asarray(x_np, np.float64)
                    )
                    t_scipy = _median_time(op["scipy"], x_sp, repeats=max(1, reps // 3))
                rows.append(
                    (name, np.dtype(dtype).name, n, t_ours, t_floor, t_jaxlie, t_scipy, t_compile)
                )
                print(_format_row(rows[-1]), flush=True)
    return rows


HEADER = (
    f"| {'op':<17}| {'dtype':<8}| {'N':>8} | {'ours [ms]':>10} | {'/ floor':>8} | "
    f"{'/ jaxlie':>8} | {'/ scipy':>8} | {'compile [s]':>11} |"
)


def _format_row(row):
    name, dtype, n, t, floor, tj, ts, tc = row
    return (
        f"| {name:<17}| {dtype:<8}| {n:>8.0e} | {1e3 * t:>10.3f} | {t / floor:>8.2f} | "
        f"{t / tj:>8.2f} | {t / ts:>8.3f} | {tc:>11.3f} |"
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, few repeats")
    parser.add_argument("--sizes", type=int, nargs="*", help="override the batch sizes")
    parser.add_argument("--dtypes", nargs="*", default=["float32", "float64"])
    args = parser.parse_args()
    jax.config.update("jax_enable_x64", True)  # so float64 rows really are float64
    if args.quick:
        sizes, reps = [1_000, 10_000], (lambda n: 5)
    else:
        sizes, reps = [1_000, 100_000, 1_000_000], (lambda n: 50 if n <= 100_000 else 15)
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}, {jax.device_count()} device(s)")
    print(HEADER)
    print("|" + "|".join("-" * (len(c)) for c in HEADER.split("|")[1:-1]) + "|")
    if args.sizes:
        sizes = args.sizes
    run(sizes, [np.dtype(d).type for d in args.dtypes], reps)


if __name__ == "__main__":
    main()
