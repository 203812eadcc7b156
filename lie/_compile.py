"""XLA compiler options for lietraj's solver and precomputation programs.

On jaxlib 0.10, XLA's CPU backend compiles the iterative programs of this project (Newton
and Levenberg–Marquardt loops, block solves, the means) and the spline constructors about
twice as fast with its classic code generator (``xla_cpu_use_fusion_emitters = False``) as
with the default fusion emitters, and runs them as fast. The default emitters produce
faster code for long elementwise kernels (spline evaluation at 10⁶ points is 2–4× slower
without them), so the option is given per program, not globally (docs/design.md §6.4).
"""

from __future__ import annotations

import functools
import importlib.metadata
import os
from collections.abc import Callable
from typing import Any, TypeVar, cast

import equinox as eqx
import jax

__all__ = ["compiler_options", "solver_jit"]

F = TypeVar("F", bound=Callable[..., Any])

_CLASSIC_EMITTERS = {"xla_cpu_use_fusion_emitters": False}


@functools.cache
def _measured_jaxlib() -> bool:
    """Whether the installed jaxlib is one the option was measured with (0.10.x): XLA
    refuses options it does not know, and a later XLA may compile differently."""
    try:
        return importlib.metadata.version("jaxlib").startswith("0.10.")
    except importlib.metadata.PackageNotFoundError:
        return False


def compiler_options() -> dict[str, bool]:
    """The ``compiler_options`` lietraj passes to ``jax.jit`` for its solver programs.

    ``{"xla_cpu_use_fusion_emitters": False}`` (XLA's classic CPU code generator: about half
    the compile time of these programs, same run time) when the default backend is the CPU
    and jaxlib is 0.10.x; otherwise, or when ``XLA_FLAGS`` already chooses the emitter, or
    when the environment sets ``LIETRAJ_XLA_DEFAULTS=1``, an empty dict (XLA's defaults).
    Users may pass the same options to their own ``jax.jit`` of a pipeline built on lietraj.

    Returns:
        A new dict (empty or with the one option).
    """
    if (
        os.environ.get("LIETRAJ_XLA_DEFAULTS") == "1"
        or "xla_cpu_use_fusion_emitters" in os.environ.get("XLA_FLAGS", "")
        or not _measured_jaxlib()
        or jax.default_backend() != "cpu"
    ):
        return {}
    return dict(_CLASSIC_EMITTERS)


def solver_jit(fn: F) -> F:
    """`equinox.filter_jit` of `fn` whose top-level calls compile with `compiler_options`.

    For solver and precomputation programs (iterative loops, small batched linear
    algebra), which compile about twice as fast with the classic CPU code generator and run
    as fast or faster. The options are read at each top-level call (so the backend is
    known and the environment may change); inside a caller's ``jit``, ``vmap`` or ``grad``
    the function is traced into the caller's program like any `equinox.filter_jit` (XLA
    takes compiler options only for a top-level program).

    Arguments:
        fn: the function; arrays in its arguments are traced, everything else is static.

    Returns:
        The compiled function, with the signature of `fn`.
    """
    plain = eqx.filter_jit(fn)
    jit: Any = eqx.filter_jit  # its stubs omit the keywords it passes to jax.jit
    # `compiler_options` is either empty or the one dict above: one variant with it.
    fast = jit(fn, compiler_options=dict(_CLASSIC_EMITTERS))

    @functools.wraps(fn)
    def call(*args: Any, **kwargs: Any) -> Any:
        traced = any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((args, kwargs)))
        if traced or not compiler_options():
            return plain(*args, **kwargs)
        try:
            return fast(*args, **kwargs)
        except ValueError as e:  # concrete arguments inside a caller's jit
            if "can only be passed to top-level" not in str(e):
                raise
            return plain(*args, **kwargs)

    return cast(F, call)
