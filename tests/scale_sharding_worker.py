"""Worker for tests/test_scale_sharding.py: run with 4 forced host devices, print JSON.

For every case it computes the single-device result (jit, one device), places the inputs with a
`NamedSharding` over a 4-device mesh, runs the same function under `jax.jit` (no other
change) and reports the largest difference, the output's partition spec, the number of
devices holding it and the shapes of the per-device shards. Each case is reported
separately, so one failing case does not hide the others.

Usage: ``XLA_FLAGS=--xla_force_host_platform_device_count=4 python scale_sharding_worker.py``
"""

import json
import sys
import time
import traceback

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

from jax.sharding import AxisType, NamedSharding  # noqa: E402
from jax.sharding import PartitionSpec as P  # noqa: E402

import lie  # noqa: E402
import smoothing  # noqa: E402
import splines  # noqa: E402


def describe(out, ref):
    """Error and placement of a sharded output against the single-device reference."""
    leaves = jax.tree_util.tree_leaves(out)
    refs = jax.tree_util.tree_leaves(ref)
    err = max(float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) for a, b in zip(leaves, refs))
    first = leaves[0]
    return {
        "err": err,
        "finite": bool(all(np.all(np.isfinite(np.asarray(x))) for x in leaves)),
        "spec": [str(s) for s in first.sharding.spec],
        "n_devices": len(first.sharding.device_set),
        "replicated": bool(first.sharding.is_fully_replicated),
        "global_shape": list(first.shape),
        "shard_shapes": [list(s.data.shape) for s in first.addressable_shards],
    }


def main():
    """Runs every case and prints one JSON object {case: result or {"error": ...}}."""
    assert len(jax.devices()) == 4, jax.devices()
    auto = jax.make_mesh((4,), ("d",), axis_types=(AxisType.Auto,))
    explicit = jax.make_mesh((4,), ("d",), axis_types=(AxisType.Explicit,))
    kernel = smoothing.binomial_kernel(5)
    key = jax.random.PRNGKey(0)
    k1, k2, k3 = jax.random.split(key, 3)
    om = jax.random.normal(k1, (8, 6, 3))
    rot = lie.SO3.exp(om)
    rot2 = lie.SO3.exp(jax.random.normal(k2, (8, 6, 3)))
    pose = lie.SE3.exp(jax.random.normal(k3, (8, 6, 6)))
    sets = lie.SO3.exp(0.3 * om)  # 8 sets of 6 rotations
    traj = lie.SO3.exp(0.2 * jnp.cumsum(om, axis=1))  # 8 trajectories of 6 samples
    ctrl = lie.SO3.exp(0.5 * om[0])
    times = jnp.linspace(0.0, 3.0, 8 * 16).reshape(8, 16)  # inside the range [0, 3]
    bspline = splines.CumulativeBSpline(ctrl, 0.0, 1.0)
    long_rot = lie.SO3.exp(0.1 * jnp.cumsum(jax.random.normal(k2, (64, 3)), axis=0))
    long_pose = lie.SE3(long_rot, jnp.cumsum(jax.random.normal(k3, (64, 3)), axis=0))

    batch = {  # batch axis 0 sharded over "d"
        "SO3.exp": (lambda w: lie.SO3.exp(w), om),
        "SO3.log": (lambda r: r.log(), rot),
        "SO3.compose": (lambda a, b: a @ b, rot, rot2),
        "SO3.from_matrix": (lambda m: lie.SO3.from_matrix(m), rot.as_matrix()),
        "SE3.log": (lambda t: t.log(), pose),
        "quaternion_mean": (smoothing.quaternion_mean, sets),
        "chordal_mean": (smoothing.chordal_mean, sets),
        "geodesic_mean": (smoothing.geodesic_mean, sets),
        "CumulativeBSpline.evaluate": (bspline.evaluate, times),
        "smooth[quaternion]": (lambda r: smoothing.smooth(r, kernel), traj),
    }
    results = {}

    def run(name, mesh, f, args, spec):
        start = time.perf_counter()
        try:
            ref = jax.jit(f)(*args)
            placed = [jax.device_put(a, NamedSharding(mesh, spec)) for a in args]
            results[name] = describe(jax.jit(f)(*placed), ref)
            results[name]["seconds"] = time.perf_counter() - start
        except Exception:  # reported per case; the test prints the traceback
            results[name] = {"error": traceback.format_exc(limit=3)}

    for name, (f, *args) in batch.items():
        run(name, auto, f, args, P("d"))

    # One long trajectory split along time (windows cross the shard boundaries): XLA's own
    # partitioning of smooth() and the explicit halo exchange, both edge modes, both mesh
    # axis types (jax.make_mesh makes Explicit axes by default), SO3 and SE3.
    run(
        "time/jit(smooth)[nearest]", auto, lambda r: smoothing.smooth(r, kernel), [long_rot], P("d")
    )
    # More than one block (the bounded-memory loop): correct, but XLA replicates the loop.
    run(
        "time/jit(smooth)[nearest,blocks]",
        auto,
        lambda r: smoothing.smooth(r, kernel, block_size=16),
        [long_rot],
        P("d"),
    )
    for mode, mesh_name, mesh, traj_ in (
        ("nearest", "auto", auto, long_rot),
        ("wrap", "explicit", explicit, long_rot),
        ("nearest", "auto,SE3", auto, long_pose),
    ):
        run(
            f"time/smooth_sharded[{mode},{mesh_name}]",
            mesh,
            lambda r, m=mode, me=mesh: smoothing.smooth_sharded(r, kernel, me, "d", mode=m),
            [traj_],
            P("d"),
        )

    # What the partitioner emits for the long trajectory (communication per call).
    placed = jax.device_put(long_rot, NamedSharding(auto, P("d")))
    ops = ("all-gather", "collective-permute", "all-reduce", "all-to-all")
    for name, f in (
        ("jit(smooth)", lambda r: smoothing.smooth(r, kernel)),
        ("smooth_sharded", lambda r: smoothing.smooth_sharded(r, kernel, auto, "d")),
    ):
        hlo = jax.jit(f).lower(placed).compile().as_text()
        results[f"hlo/{name}"] = {
            op: hlo.count(f" {op}(") + hlo.count(f" {op}-start(") for op in ops
        }
    # Validation mode with a bad sample on one device: a clean error with the global index
    # (a check failing inside shard_map on one device would deadlock the halo exchange).
    bad = jax.device_put(
        lie.SO3(wxyz=long_rot.wxyz.at[40, 0].set(jnp.nan)), NamedSharding(auto, P("d"))
    )
    with lie.checks.validation():
        try:
            jax.block_until_ready(
                jax.jit(lambda r: smoothing.smooth_sharded(r, kernel, auto, "d").wxyz)(bad)
            )
            results["checks/smooth_sharded"] = {"message": None}
        except Exception as e:  # the message is what the test checks
            results["checks/smooth_sharded"] = {"message": str(e)[-2000:]}
    json.dump(results, sys.stdout)


if __name__ == "__main__":
    main()
