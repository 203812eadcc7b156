"""smooth_sharded on pieces longer than one block (the block loop inside shard_map).

A piece of more than 2¹⁵ samples is smoothed block by block in a loop whose carry must
vary along the mesh axis like the blocks written into it. One subprocess with 2 forced
host devices (``XLA_FLAGS`` must be set before jax starts); T = 2¹⁶ + 64, so each device
holds 32 800 samples, two blocks.
"""

import json
import os
import pathlib
import subprocess
import sys
import textwrap

ROOT = pathlib.Path(__file__).resolve().parents[1]

WORKER = textwrap.dedent(
    """
    import json
    import jax
    import jax.numpy as jnp
    jax.config.update("jax_enable_x64", True)
    from jax.sharding import AxisType
    import lie, smoothing

    T = (1 << 16) + 64
    k = smoothing.binomial_kernel(5)
    key1, key2 = jax.random.split(jax.random.PRNGKey(0))
    pose = lie.SE3(
        lie.SO3.exp(0.1 * jax.random.normal(key1, (T, 3))), jax.random.normal(key2, (T, 3))
    )
    out = {}
    for kind, mode in ((AxisType.Explicit, "wrap"), (AxisType.Auto, "nearest")):
        mesh = jax.make_mesh((2,), ("d",), axis_types=(kind,))
        name = f"{mode},{kind.name}"
        try:
            got = smoothing.smooth_sharded(pose, k, mesh, "d", mode=mode)
            ref = smoothing.smooth(pose, k, mode=mode)
            err = max(
                float(jnp.max(jnp.abs(got.rotation.wxyz - ref.rotation.wxyz))),
                float(jnp.max(jnp.abs(got.translation - ref.translation))),
            )
            out[name] = {"err": err}
        except Exception as e:  # reported, not raised: the test shows the message
            out[name] = {"error": f"{type(e).__name__}: {str(e)[:300]}"}
    print(json.dumps(out))
    """
)


def test_pieces_longer_than_a_block_are_smoothed_as_unsplit():
    env = dict(os.environ)
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
    ).strip()
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env.pop("LIETRAJ_CHECKS", None)
    proc = subprocess.run(
        [sys.executable, "-c", WORKER], capture_output=True, text=True, env=env, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    results = json.loads(proc.stdout.strip().splitlines()[-1])
    assert set(results) == {"wrap,Explicit", "nearest,Auto"}
    for name, r in results.items():
        assert "error" not in r, (name, r)
        assert r["err"] <= 1e-12, (name, r)
