"""The suite's settings and its time budget, in one place.

Budget (the suite is dominated by XLA compile time on a small machine):

- XLA compiles at backend optimisation level 0 and emits fused loops with its classic
  (elemental) CPU emitter instead of the MLIR fusion emitters (``XLA_FLAGS``, set here
  before jax starts its backend and inherited by subprocesses such as the sharding
  worker): the tests check values, not speed (benchmarks run at the default settings).
  The classic emitter compiles this suite's programs in about half the CPU time. Two
  different compiled programs may then differ in the last bit: compare them to the
  rounding, not bit for bit.
- The persistent compilation cache is off, so a run measures the cold suite.
- Two pytest-xdist workers with ``--dist loadgroup``, and every test module is a group of
  its own (unless its tests name a group with ``pytest.mark.xdist_group(name)``, which
  several modules share): the tests of one group run on one worker and share its compiled
  programs, module-level caches and eager dispatch. Distributing single tests instead
  compiles the shared programs on both workers (measured on three spline and smoothing
  modules: 18 % more compilations).
  ``-n N``, ``-n 0``, ``--dist`` and ``--tx`` on the command line take precedence.
- hypothesis: 25 examples unless a test says fewer, derandomised, no deadline.

Strictness: x64 is on so float64 tests mean float64 (float32 tests pass explicit dtypes);
rank promotion raises, so silent broadcasting between arrays of different rank is a
failure; warnings are errors (``filterwarnings`` in pyproject.toml).
"""

import importlib.metadata
import os
import sys
from pathlib import Path

import pytest

# Import the packages of this checkout (not whatever an editable install points at).
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

XLA_FLAGS = "--xla_backend_optimization_level=0"
# The classic CPU emitter's flag exists in the jaxlib versions this was measured with; XLA
# aborts on flags it does not know, so other versions keep their default emitter.
if importlib.metadata.version("jaxlib").startswith("0.10."):
    XLA_FLAGS += " --xla_cpu_use_fusion_emitters=false"
N_WORKERS = 2
DIST = "loadgroup"

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + XLA_FLAGS).strip()

import jax  # noqa: E402  (after XLA_FLAGS)
from hypothesis import HealthCheck, settings  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
jax.config.update("jax_enable_compilation_cache", False)
# The examples switch the persistent cache on unless told not to (also in subprocesses).
os.environ["LIETRAJ_COMPILATION_CACHE"] = "0"

settings.register_profile(
    "lietraj",
    max_examples=25,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("lietraj")


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config):
    """Defaults xdist to `N_WORKERS` workers, and to `DIST` whenever it distributes.

    Runs before xdist's own hook (both are tryfirst; this initial conftest registers
    later, so it is called first). In a worker it only switches on sending group names.
    """
    if hasattr(config, "workerinput"):
        # A worker parses the command line again, without the options set here: it sends
        # its tests' group names to the scheduler only if told (`pytest_configure_node`).
        if config.workerinput.get("lietraj_loadgroup"):
            config.option.loadgroup = True
        return
    if not config.pluginmanager.hasplugin("xdist"):
        return
    option = config.option
    if option.tx or config.getoption("usepdb", False):
        return
    if option.numprocesses is None:
        option.numprocesses = N_WORKERS
    if option.numprocesses != 0 and option.dist == "no":
        option.dist = DIST


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """Tells each xdist worker whether the run distributes by group (see above)."""
    node.workerinput["lietraj_loadgroup"] = node.config.option.dist == "loadgroup"


def pytest_configure(config):
    # xdist registers its mark itself; without xdist (``-p no:xdist``) the marks stay known.
    config.addinivalue_line("markers", "xdist_group(name): run these tests on one worker")


def pytest_collection_modifyitems(config, items):
    """Puts every test without an ``xdist_group`` mark in its module's group (see above)."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
