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
import numpy as np

__all__ = ["compiler_options", "solver_jit"]

F = TypeVar("F", bound=Callable[..., Any])

_CLASSIC_EMITTERS = {"xla_cpu_use_fusion_emitters": False}

#: Programs whose array arguments hold at most this many elements in all (a spline of a
#: hundred keys, a mean of a thousand rotations) compile with `_QUICK` as well.
SMALL_ELEMENTS = 1 << 13

#: After this many calls of one argument signature with `_QUICK`, `solver_jit` compiles
#: that signature again without it (1.5–3× faster runs from then on).
TIER_UP = 64
#: Signatures counted per function at most (then the counts start again).
_MAX_SIGNATURES = 4096

#: LLVM's optimisation off: XLA's part of such a program's first call takes about half
#: the time, and the program runs 1.5–3× longer, a few milliseconds at most at this size
#: (docs/design.md §6.4).
_QUICK = {"xla_backend_optimization_level": 0}


@functools.cache
def _measured_jaxlib() -> bool:
    """Whether the installed jaxlib is one the option was measured with (0.10.x): XLA
    refuses options it does not know, and a later XLA may compile differently."""
    try:
        return importlib.metadata.version("jaxlib").startswith("0.10.")
    except importlib.metadata.PackageNotFoundError:
        return False


def compiler_options(elements: int | None = None) -> dict[str, Any]:
    """The ``compiler_options`` lietraj passes to ``jax.jit`` for its solver programs.

    ``{"xla_cpu_use_fusion_emitters": False}`` (XLA's classic CPU code generator: about half
    the compile time of these programs, same run time) when the default backend is the CPU
    and jaxlib is 0.10.x; otherwise, or when ``XLA_FLAGS`` already chooses the emitter, or
    when the environment sets ``LIETRAJ_XLA_DEFAULTS=1``, an empty dict (XLA's defaults).
    Users may pass the same options to their own ``jax.jit`` of a pipeline built on lietraj.

    Arguments:
        elements: the number of array elements in the program's arguments, if known: up to
            2¹³ (`SMALL_ELEMENTS`) the (non-empty) options also turn LLVM's optimisation off
            (``"xla_backend_optimization_level": 0``), which halves XLA's compile time of
            such a program and makes it run 1.5–3× longer (`solver_jit` uses them for the
            first `TIER_UP` calls of an argument signature).

    Returns:
        A new dict (empty, or the emitter option, or both options).
    """
    if (
        os.environ.get("LIETRAJ_XLA_DEFAULTS") == "1"
        or "xla_cpu_use_fusion_emitters" in os.environ.get("XLA_FLAGS", "")
        or not _measured_jaxlib()
        or jax.default_backend() != "cpu"
    ):
        return {}
    if elements is not None and elements <= SMALL_ELEMENTS:
        return {**_CLASSIC_EMITTERS, **_QUICK}
    return dict(_CLASSIC_EMITTERS)


def solver_jit(fn: F, *, quick: bool = True) -> F:
    """`equinox.filter_jit` of `fn` whose top-level calls compile with `compiler_options`.

    For solver and precomputation programs (iterative loops, small batched linear
    algebra), which compile about twice as fast with the classic CPU code generator and run
    as fast or faster. The options are read at each top-level call (so the backend is
    known and the environment may change); inside a caller's ``jit``, ``vmap`` or ``grad``
    the function is traced into the caller's program like any `equinox.filter_jit` (XLA
    takes compiler options only for a top-level program).

    Arguments:
        fn: the function; arrays in its arguments are traced, everything else is static.
        quick: calls whose array arguments hold at most 2¹³ elements in all
            also compile with LLVM's optimisation off (see `compiler_options`): a small
            solve's first call is mostly its compilation, which this halves, and its run
            time (1.5–3× longer) is a few milliseconds at most. A tiered compiler: once
            one argument signature has been called `TIER_UP` times, it is compiled again
            with the optimisation, for the calls after. False for programs run many times
            on small inputs from the start (the splines' evaluations).

    Returns:
        The compiled function, with the signature of `fn`.
    """
    plain = eqx.filter_jit(fn)
    jit: Any = eqx.filter_jit  # its stubs omit the keywords it passes to jax.jit
    # `compiler_options` is empty or one of two dicts: a variant for each.
    fast = jit(fn, compiler_options=dict(_CLASSIC_EMITTERS))
    lean = jit(fn, compiler_options={**_CLASSIC_EMITTERS, **_QUICK})
    calls: dict[Any, int] = {}  # quick calls per argument signature

    @functools.wraps(fn)
    def call(*args: Any, **kwargs: Any) -> Any:
        leaves, tree = jax.tree.flatten((args, kwargs))
        if any(isinstance(x, jax.core.Tracer) for x in leaves):
            return plain(*args, **kwargs)
        arrays = [isinstance(x, (jax.Array, np.ndarray)) for x in leaves]
        elements = sum(x.size for x, a in zip(leaves, arrays, strict=True) if a)
        options = compiler_options(elements if quick else None)
        if not options:
            return plain(*args, **kwargs)
        variant = fast
        if _QUICK.keys() <= options.keys():
            key = _signature(tree, leaves, arrays)
            if key not in calls and len(calls) >= _MAX_SIGNATURES:
                calls.clear()  # bounded memory (those signatures start their count again)
            calls[key] = calls.get(key, 0) + 1
            if calls[key] <= TIER_UP:
                variant = lean
        try:
            return variant(*args, **kwargs)
        except ValueError as e:  # concrete arguments inside a caller's jit
            if "can only be passed to top-level" not in str(e):
                raise
            return plain(*args, **kwargs)

    return cast(F, call)


def _signature(tree: Any, leaves: list, arrays: list[bool]) -> Any:
    """What a compiled program depends on: the structure, the arrays' shapes and dtypes and
    the other leaves (static; by identity where they cannot be hashed)."""
    out: list[Any] = [tree]
    for x, a in zip(leaves, arrays, strict=True):
        if a:
            out.append((x.shape, x.dtype))
        else:
            try:
                hash(x)
                out.append(x)
            except TypeError:
                out.append(id(x))
    return tuple(out)
