"""Small helpers shared by the examples: noise, error tables, timing, figure output."""

from __future__ import annotations

import argparse
import importlib.metadata
import os
import threading
import time
from pathlib import Path

#: XLA's classic CPU code generator: on jaxlib 0.10 it compiles the examples' programs
#: faster than the default fusion emitters (`compile_times.py --classic-emitter` measures
#: it), with the same results.
FAST_CPU_COMPILE = "--xla_cpu_use_fusion_emitters=false"


def _prefer_fast_cpu_compilation() -> None:
    """Adds `FAST_CPU_COMPILE` to XLA_FLAGS before JAX starts its backend, on the jaxlib
    versions it was measured with (0.10.x; XLA refuses flags it does not know), unless the
    user already chose a value."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" in flags:
        return
    try:
        version = importlib.metadata.version("jaxlib")
    except importlib.metadata.PackageNotFoundError:
        return
    if version.startswith("0.10."):
        os.environ["XLA_FLAGS"] = (flags + " " + FAST_CPU_COMPILE).strip()


_prefer_fast_cpu_compilation()

import jax  # noqa: E402  (after XLA_FLAGS: the backend reads them when it starts)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from lie import SE3, SO3  # noqa: E402
from lie.commands import arguments  # noqa: E402
from lie.commands.arguments import (  # noqa: E402, F401  (the examples import them from here)
    OneLineParser,
    finite_float,
    non_negative_float,
    positive_float,
    positive_int,
)
from lie.commands.figures import break_at_gaps, rolling_median  # noqa: E402, F401

HERE = Path(__file__).resolve().parent
EMBEDDED = HERE / "data" / "freiburg1_xyz-groundtruth.txt"
SHARED = HERE.parent.parent / "shared" / "data"


def run(main, argv=None) -> int:
    """Runs an example's `main(argv)` as a command (`lie.commands.arguments.run`): a bad
    option, a missing or unreadable file and input the library refuses end in one line on
    stderr and exit status 2 instead of a traceback. Returns the exit status."""
    return arguments.run(main, argv)


def base_parser(description: str) -> argparse.ArgumentParser:
    """The options every example has: --quick, --out, --seed, --no-cache. Its errors are
    one line (`OneLineParser`)."""
    p = OneLineParser(description=description)
    p.add_argument("--quick", action="store_true", help="a small, fast run (what CI runs)")
    p.add_argument("--out", default="out", help="folder for the figures")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise")
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="do not use JAX's persistent compilation cache (otherwise on, under "
        "$XDG_CACHE_HOME/lietraj or ~/.cache/lietraj)",
    )
    return p


def use_compilation_cache(args: argparse.Namespace) -> str | None:
    """Switches JAX's persistent compilation cache on unless --no-cache
    (`lie.commands.arguments.use_compilation_cache`; LIETRAJ_COMPILATION_CACHE=0, as the
    test suite sets, also keeps it off). Returns the folder, or None when off."""
    return arguments.use_compilation_cache(not args.no_cache)


def non_negative(name: str, value: float) -> float:
    if not value >= 0:
        raise ValueError(f"{name} must be non-negative, got {value}")
    return value


def add_noise(poses: SE3, seed, rot_sigma_rad: float, trans_sigma: float) -> SE3:
    """Right-multiplies exp(σ_R ε) with ε ~ N(0, I₃) and adds σ_t N(0, I₃) to positions.

    σ_R is the standard deviation per axis, so the RMS rotation error is √3 σ_R. `seed` is
    an int or a `numpy.random.Generator`: the normals are drawn on the host by numpy (no
    sampler to compile), and the perturbation is one compiled program.
    """
    non_negative("the rotation noise sigma", rot_sigma_rad)
    non_negative("the translation noise sigma", trans_sigma)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    dtype = np.dtype(poses.dtype)
    eps = rng.standard_normal((2, *poses.batch_shape, 3)).astype(dtype)
    return _perturb(poses, eps, dtype.type(rot_sigma_rad), dtype.type(trans_sigma))


@jax.jit
def _perturb(poses: SE3, eps, rot_sigma_rad, trans_sigma) -> SE3:
    rot = poses.rotation @ SO3.exp(rot_sigma_rad * eps[0])
    return SE3(rot, poses.translation + trans_sigma * eps[1])


def rmse(estimate, reference) -> tuple[float, float, np.ndarray]:
    """(rotation RMSE in degrees, translation RMSE in cm, per-pose rotation error in deg).

    Computed with numpy on the host (the angle of q_ref⁻¹ q_est, the distance of the
    positions): an independent check of the library, and nothing to compile.
    """
    qe = np.asarray(estimate.rotation.wxyz, np.float64)
    qr = np.asarray(reference.rotation.wxyz, np.float64)
    w = np.abs(np.sum(qe * qr, axis=-1))  # |scalar part of q_ref⁻¹ q_est|
    v = np.linalg.norm(
        qr[..., :1] * qe[..., 1:] - qe[..., :1] * qr[..., 1:] - np.cross(qr[..., 1:], qe[..., 1:]),
        axis=-1,
    )
    rot_deg = np.rad2deg(2 * np.arctan2(v, w))
    trans = np.linalg.norm(
        np.asarray(estimate.translation, np.float64) - np.asarray(reference.translation), axis=-1
    )
    return (
        float(np.sqrt(np.mean(rot_deg**2))),
        float(100 * np.sqrt(np.mean(np.asarray(trans) ** 2))),
        rot_deg,
    )


def timed(fn, *args, repeats: int = 3):
    """(result, first-call seconds incl. compilation, median warm seconds).

    With repeats=0 the warm time is reported as NaN (not measured).
    """
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    if repeats == 0:
        return out, first, float("nan")
    warm = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        warm.append(time.perf_counter() - t0)
    return out, first, float(np.median(warm))


def print_table(title: str, header: list[str], rows: list[list]) -> None:
    """Prints a markdown table under a title (`lie.commands.arguments.format_table`)."""
    print(arguments.format_table(title, header, rows))


def figure_path(out: str, name: str) -> Path:
    path = Path(out)
    path.mkdir(parents=True, exist_ok=True)
    return path / name


def save_figure(fig, out: str, name: str) -> str:
    """Saves `fig` as out/name, closes it, prints and returns the path."""
    path = figure_path(out, name)
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    print(f"\nfigure: {path}")
    return str(path)


def pyplot():
    """matplotlib's pyplot with a non-interactive backend."""
    if _PRELOAD is not None:
        _PRELOAD.join()
    return _import_pyplot()


_PRELOAD: threading.Thread | None = None


def preload_pyplot() -> None:
    """Starts importing matplotlib in a background thread (about 0.5 s here), so that it
    overlaps with JAX's compilations, which release the interpreter; `pyplot` waits for
    it. The import is the same either way (Python's import lock serialises the two)."""
    global _PRELOAD
    if _PRELOAD is None:
        _PRELOAD = threading.Thread(target=_import_pyplot, daemon=True)
        _PRELOAD.start()


def _import_pyplot():
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def as_jax_times(t: np.ndarray, t_ref: float) -> jax.Array:
    """Seconds relative to t_ref (epoch times do not fit float32)."""
    return jnp.asarray(np.asarray(t, np.float64) - t_ref)
