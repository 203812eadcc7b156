"""How lietraj compiles: the one module that calls `jax.jit` or `equinox.filter_jit`.

Every compiled function of the three packages is made by one of two decorators here:

- `kernel`: `jax.jit` for functions whose arguments are arrays (or pytrees of arrays) plus
  named static arguments — the raw-array kernels of `lie.quaternion` and
  `lie.kinematics`, the groups' conversions, the interpolation maps. Called eagerly, a
  kernel runs as one compiled program; inside a caller's `jit`, `vmap` or `grad` it is
  traced into the caller's program.
- `jit`: `equinox.filter_jit` (arrays traced, every other leaf static: methods,
  tolerances, solver objects) for functions of modules and options — spline constructors
  and evaluations, the means, smoothing, fitting. ``jit(fn, solver=True)`` marks an
  iterative or precomputation program (Newton and Levenberg–Marquardt loops, block
  solves, means): its top-level calls on the CPU compile with the fixed options
  `SOLVER_OPTIONS` (XLA's classic CPU code generator, which compiles such programs in
  about half the time and runs them as fast; long elementwise kernels keep XLA's default
  generator, which runs them faster).

A program's result depends on its inputs only: the options are the same for every call
of a function in a process (they depend on the backend, on whether XLA knows the option,
and on whether ``XLA_FLAGS`` already chooses the code generator; all fixed when the first
program compiles), so call 1 and call 100 run the same compiled program and give the
same bits. docs/design.md §6.4 says why the option exists.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Sequence
from typing import Any, TypeVar, cast

import equinox as eqx
import jax

__all__ = ["SOLVER_OPTIONS", "jit", "kernel", "solver_options"]

F = TypeVar("F", bound=Callable[..., Any])

#: The compiler options of solver programs on the CPU: XLA's classic code generator.
SOLVER_OPTIONS: dict[str, Any] = {"xla_cpu_use_fusion_emitters": False}


@functools.cache
def solver_options() -> dict[str, Any]:
    """The options `jit` passes to XLA for top-level calls of solver programs.

    `SOLVER_OPTIONS` when the default backend is the CPU, ``XLA_FLAGS`` does not already
    choose the code generator and this XLA accepts the option (tried once on a one-element
    program); otherwise ``{}`` (XLA's defaults). Read once per process, so it never changes
    between calls. Users may pass the same dict to their own ``jax.jit`` of a pipeline.

    Returns:
        A dict (do not modify it; copy it to change it).
    """
    if jax.default_backend() != "cpu" or "xla_cpu_use_fusion_emitters" in os.environ.get(
        "XLA_FLAGS", ""
    ):
        return {}
    try:
        jax.jit(lambda x: x + 1, compiler_options=SOLVER_OPTIONS).lower(1.0).compile()
    except Exception:  # an XLA without the option refuses it
        return {}
    return dict(SOLVER_OPTIONS)


def kernel(
    fn: F | None = None,
    *,
    static_argnames: str | Sequence[str] | None = None,
    static_argnums: Any = None,
    solver: bool = False,
) -> Any:
    """`jax.jit` of an array function (a decorator, with or without arguments).

    Arguments:
        fn: the function; its arguments are arrays or pytrees of arrays except the static
            ones.
        static_argnames, static_argnums: as for `jax.jit`.
        solver: compile its top-level calls with `solver_options`, as for `jit`.

    Returns:
        The compiled function, with the signature of `fn`.
    """
    if fn is None:
        return functools.partial(
            kernel, static_argnames=static_argnames, static_argnums=static_argnums, solver=solver
        )
    static = {"static_argnames": static_argnames, "static_argnums": static_argnums}
    plain = jax.jit(fn, **static)
    if not solver:
        return cast(F, plain)
    return _top_level_options(fn, plain, jax.jit(fn, **static, compiler_options=SOLVER_OPTIONS))


def jit(fn: F | None = None, *, solver: bool = False) -> Any:
    """`equinox.filter_jit` of `fn`: arrays in its arguments are traced, everything else
    is static (a decorator, with or without arguments).

    Arguments:
        fn: the function.
        solver: compile its top-level calls with `solver_options` (for iterative and
            precomputation programs; see the module's docstring). Inside a caller's
            ``jit``, ``vmap`` or ``grad`` it is traced into the caller's program, which
            the caller compiles with its own options (XLA takes options only for a
            top-level program).

    Returns:
        The compiled function, with the signature of `fn`.
    """
    if fn is None:
        return functools.partial(jit, solver=solver)
    plain = eqx.filter_jit(fn)
    if not solver:
        return cast(F, plain)
    filter_jit: Any = eqx.filter_jit  # its stubs omit the keywords it passes to jax.jit
    return _top_level_options(fn, plain, filter_jit(fn, compiler_options=SOLVER_OPTIONS))


def _top_level_options(fn: F, plain: Callable, tuned: Callable) -> F:
    """`tuned` (compiled with `SOLVER_OPTIONS`) for top-level calls when `solver_options`
    is not empty, `plain` otherwise and inside a caller's trace."""

    @functools.wraps(fn)
    def call(*args: Any, **kwargs: Any) -> Any:
        if not solver_options() or any(
            isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((args, kwargs))
        ):
            return plain(*args, **kwargs)
        try:
            return tuned(*args, **kwargs)
        except ValueError as e:  # concrete arguments inside a caller's trace
            if "can only be passed to top-level" not in str(e):
                raise
            return plain(*args, **kwargs)

    return cast(F, call)


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
