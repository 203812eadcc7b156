"""`lie.compiler_options`, `lie.solver_jit` and the splines' build compile wrapper."""

import importlib.metadata

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lie
from splines._base import compiled

ON_010 = importlib.metadata.version("jaxlib").startswith("0.10.")
CLASSIC = {"xla_cpu_use_fusion_emitters": False}


def test_options_follow_the_environment(monkeypatch):
    monkeypatch.delenv("LIETRAJ_XLA_DEFAULTS", raising=False)
    monkeypatch.setenv("XLA_FLAGS", "")
    expected = CLASSIC if ON_010 and jax.default_backend() == "cpu" else {}
    assert lie.compiler_options() == expected
    # The user's own choice of emitter, or the opt-out, leaves XLA's defaults alone.
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=true")
    assert lie.compiler_options() == {}
    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.setenv("LIETRAJ_XLA_DEFAULTS", "1")
    assert lie.compiler_options() == {}
    # A new dict each time: callers may not change the project's options.
    monkeypatch.delenv("LIETRAJ_XLA_DEFAULTS")
    lie.compiler_options()["extra"] = True
    assert "extra" not in lie.compiler_options()


def test_small_programs_also_turn_llvm_optimisation_off(monkeypatch):
    monkeypatch.delenv("LIETRAJ_XLA_DEFAULTS", raising=False)
    monkeypatch.setenv("XLA_FLAGS", "")
    if not (ON_010 and jax.default_backend() == "cpu"):
        assert lie.compiler_options(10) == {}
        return
    quick = {**CLASSIC, "xla_backend_optimization_level": 0}
    assert lie.compiler_options(0) == quick
    assert lie.compiler_options(1 << 13) == quick
    assert lie.compiler_options((1 << 13) + 1) == CLASSIC
    assert lie.compiler_options() == CLASSIC
    # The user's choice of emitter leaves XLA's defaults alone at any size.
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=true")
    assert lie.compiler_options(10) == {}


@pytest.mark.skipif(not ON_010, reason="the option is only used on jaxlib 0.10")
def test_solver_wrapper_compiles_with_the_options(monkeypatch):
    monkeypatch.delenv("LIETRAJ_XLA_DEFAULTS", raising=False)
    monkeypatch.setenv("XLA_FLAGS", "")

    def newton_sqrt(x, steps):
        def body(_, y):
            return 0.5 * (y + x / y)

        return jax.lax.fori_loop(0, steps, body, jnp.ones_like(x))

    fast = compiled(build=True)(newton_sqrt)
    assert lie.solver_jit(newton_sqrt)(jnp.asarray(4.0), 30) == 2.0
    plain = compiled(newton_sqrt)
    x = jnp.linspace(1.0, 9.0, 5)
    np.testing.assert_array_equal(fast(x, 30), plain(x, 30))
    np.testing.assert_allclose(fast(x, 30), np.sqrt(np.asarray(x)), rtol=1e-15)
    # Above 2¹³ elements, and with quick=False, the optimised variant (same values).
    big = jnp.linspace(1.0, 9.0, (1 << 13) + 1)
    np.testing.assert_allclose(fast(big, 30), np.sqrt(np.asarray(big)), rtol=1e-15)
    slow = lie.solver_jit(newton_sqrt, quick=False)
    np.testing.assert_allclose(slow(x, 30), np.sqrt(np.asarray(x)), rtol=1e-15)
    # Inside a caller's trace the wrapper inlines, like the plain one (XLA takes compiler
    # options only for a top-level program): traced arguments, concrete ones, vmap, grad.
    np.testing.assert_array_equal(jax.jit(lambda y: fast(y, 30))(x), plain(x, 30))
    np.testing.assert_array_equal(jax.jit(lambda: fast(x, 30))(), plain(x, 30))
    np.testing.assert_array_equal(jax.vmap(lambda y: fast(y, 30))(x), plain(x, 30))
    grad = jax.grad(lambda y: jnp.sum(fast(y, 30)))(x)
    np.testing.assert_allclose(grad, 0.5 / np.sqrt(np.asarray(x)), rtol=1e-12)
    # XLA on this jaxlib accepts the option (a later one may refuse it: hence the gate).
    lowered = jax.jit(newton_sqrt, static_argnums=1, compiler_options=CLASSIC).lower(x, 30)
    assert lowered.compile()(x) is not None


@pytest.mark.skipif(not ON_010, reason="the option is only used on jaxlib 0.10")
def test_a_signature_called_often_is_compiled_again_optimised(monkeypatch, caplog):
    from lie import _compile

    monkeypatch.delenv("LIETRAJ_XLA_DEFAULTS", raising=False)
    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.setattr(_compile, "TIER_UP", 2)

    def halve(x, k):
        return x * 0.5**k

    f = lie.solver_jit(halve)
    x = jnp.arange(4.0)
    compiled_at = []
    with jax.log_compiles():
        for i in range(5):
            caplog.clear()
            np.testing.assert_array_equal(f(x, 3), np.arange(4.0) / 8)
            if any("Finished XLA compilation" in r.getMessage() for r in caplog.records):
                compiled_at.append(i)
    # The quick program at the first call, the optimised one after TIER_UP calls, then none;
    # another signature (a new static argument) starts at the quick level again.
    assert compiled_at == [0, 2]
    with jax.log_compiles():
        caplog.clear()
        f(x, 4)
        assert any("Finished XLA compilation" in r.getMessage() for r in caplog.records)
