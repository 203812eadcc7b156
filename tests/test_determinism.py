"""One way to compile, and results that depend on the inputs only.

The determinism check runs every entry point of `examples/benchmarks/compile_times.py` 100
times in a subprocess with the environment a user has (no ``XLA_FLAGS``: the suite's
conftest sets global compiler flags, under which no call-count dependence could show) and
asserts that every call returns the first call's bits.
"""

import ast
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lie
from lie import compilation

ROOT = Path(__file__).resolve().parents[1]
CALLS = 100

WORKER = """
import hashlib, json, sys
sys.path.insert(0, {root!r})
sys.path.insert(0, {bench!r})
from compile_times import COMMON, ENTRIES
exec(COMMON)
import jax

def digest(x):
    h = hashlib.sha256()
    for leaf in jax.tree.leaves(x):
        a = np.asarray(leaf)
        h.update(str((a.shape, a.dtype)).encode()); h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()

bad = {{}}
for name, (setup, call) in ENTRIES.items():
    exec(setup)
    first = digest(eval(call))
    for k in range(1, {calls}):
        if digest(eval(call)) != first:
            bad[name] = k + 1
            break
print(json.dumps({{"checked": len(ENTRIES), "changed": bad}}))
"""


def test_every_entry_point_gives_the_same_bits_for_100_calls():
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["JAX_ENABLE_COMPILATION_CACHE"] = "false"
    env["PYTHONPATH"] = str(ROOT)
    code = WORKER.format(root=str(ROOT), bench=str(ROOT / "examples" / "benchmarks"), calls=CALLS)
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    out = ast.literal_eval(proc.stdout.strip().splitlines()[-1].replace("true", "True"))
    assert out["checked"] >= 40
    assert out["changed"] == {}, f"results changed at these calls: {out['changed']}"


def test_library_code_compiles_only_through_lie_compilation():
    # `jax.jit(` and `filter_jit(` appear in one module of the packages.
    offenders = []
    for package in ("lie", "splines", "smoothing"):
        for path in sorted((ROOT / package).rglob("*.py")):
            if path.name == "compilation.py":
                continue
            for n, line in enumerate(path.read_text().splitlines(), 1):
                code = line.split("#")[0]
                if "jax.jit(" in code.replace("``jax.jit(", "") or "filter_jit(" in code:
                    if "`" not in code:
                        offenders.append(f"{path.relative_to(ROOT)}:{n}")
    assert offenders == []


def test_compiler_knobs_are_not_in_the_top_level_namespace():
    for name in ("solver_jit", "compiler_options", "TIER_UP"):
        assert not hasattr(lie, name)


def test_solver_options_are_fixed_per_process():
    options = compilation.solver_options()
    assert compilation.solver_options() is options
    if jax.default_backend() != "cpu" or "xla_cpu_use_fusion_emitters" in os.environ.get(
        "XLA_FLAGS", ""
    ):
        assert options == {}
    else:
        assert options in ({}, compilation.SOLVER_OPTIONS)


def _newton_sqrt(x, steps):
    return jax.lax.fori_loop(0, steps, lambda _, y: 0.5 * (y + x / y), jnp.ones_like(x))


@pytest.mark.parametrize("make", ["jit", "kernel"])
def test_solver_programs_work_top_level_and_inside_a_callers_trace(make):
    if make == "jit":
        f = compilation.jit(_newton_sqrt, solver=True)
    else:
        f = compilation.kernel(_newton_sqrt, static_argnums=1, solver=True)
    x = jnp.asarray(4.0)
    first = f(x, 30)
    assert first == 2.0
    assert all(f(x, 30) == first for _ in range(5))
    # Traced arguments, and concrete ones inside a caller's jit, trace into the caller.
    assert jax.jit(lambda y: f(y, 30))(x) == 2.0
    assert jax.jit(lambda y: f(jnp.asarray(9.0), 30) + 0 * y)(x) == 3.0
    g = jax.grad(lambda y: f(y, 30))(x)
    np.testing.assert_allclose(g, 0.25, rtol=1e-6)
    assert jax.vmap(lambda y: f(y, 30))(jnp.asarray([1.0, 16.0])).tolist() == [1.0, 4.0]
