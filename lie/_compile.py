"""XLA compiler options for lietraj's larger programs (solvers, spline builds).

On jaxlib 0.10, XLA's CPU backend compiles the iterative programs of this project (Newton
and Levenberg–Marquardt loops, block solves) about twice as fast with its classic code
generator (``xla_cpu_use_fusion_emitters = False``) as with the default fusion emitters, and
runs them as fast. The default emitters produce faster code for long elementwise kernels
(spline evaluation at 10⁶ points is 2–4× slower without them), so the option is given per
program, to the solver programs only, not globally (docs/design.md §6.4).
"""

from __future__ import annotations

import functools
import importlib.metadata
import os

import jax

__all__ = ["compiler_options"]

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
