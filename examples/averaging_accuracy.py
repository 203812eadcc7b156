"""How close are the cheap rotation averages to the geodesic (ML) mean?

For each spread s (degrees), draws `trials` sets of N rotations R_k = C·exp(ω_k) around a
random centre C, with ω_k ~ N(0, (s²/3)·I) so that the RMS angle from C is s, and reports

- ``angle``: θ(R_cheap, R_ML), the angle between the cheap average and the geodesic mean
  (mean over trials, degrees), and ``angle/s``, the same relative to the spread;
- ``excess``: (C(R_cheap) − C(R_ML)) / C(R_ML), the relative excess of the ML cost
  C(R) = Σ_k θ(R, R_k)² (mean over trials);
- ``metric``: the relative error of the squared distance each cheap mean minimises, against
  θ², at θ = s: quaternion 16 sin²(θ/4)/θ² − 1, chordal 4 sin²(θ/2)/θ² − 1 (the comparison
  in Gramkow 2001; −1 % and −4 % at 40°);
- the time per set of each method (jit-compiled, the whole batch of trials in one call).

Run:  python examples/averaging_accuracy.py [--quick] [--out out/]
It prints a table and saves ``averaging_accuracy.png`` in the output folder.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

import lie
import smoothing

jax.config.update("jax_enable_x64", True)

CHEAP = {"quaternion": smoothing.quaternion_mean, "chordal": smoothing.chordal_mean}


def metric_error(method: str, theta: np.ndarray) -> np.ndarray:
    """Relative error of the squared distance a cheap mean minimises, against θ²."""
    theta = np.asarray(theta, np.float64)
    safe = np.where(theta > 0, theta, 1.0)
    if method == "quaternion":
        err = 16 * np.sin(safe / 4) ** 2 / safe**2 - 1
    else:
        err = 4 * np.sin(safe / 2) ** 2 / safe**2 - 1
    return np.where(theta > 0, err, 0.0)


def sample_sets(key, spread_rad: float, trials: int, n: int) -> lie.SO3:
    """(trials, n) rotations around random centres with RMS angle `spread_rad`."""
    k1, k2 = jax.random.split(key)
    centre = lie.SO3.sample_uniform(k1, (trials, 1))
    omega = spread_rad / np.sqrt(3.0) * jax.random.normal(k2, (trials, n, 3))
    return centre @ lie.SO3.exp(omega)


@jax.jit
def _cost_jit(mean: lie.SO3, rotations: lie.SO3):
    n = rotations.batch_shape[-1]
    m = lie.SO3(wxyz=jnp.broadcast_to(mean.wxyz[..., None, :], (*mean.batch_shape, n, 4)))
    return jnp.sum(lie.geodesic_distance(m, rotations) ** 2, axis=-1)


def _cost(mean: lie.SO3, rotations: lie.SO3) -> np.ndarray:
    """C(R) = Σ_k θ(R, R_k)² per set."""
    return np.asarray(_cost_jit(mean, rotations))


_angle = jax.jit(lie.geodesic_distance)


def _time(fn, arg, repeats: int) -> float:
    jax.block_until_ready(fn(arg))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(arg))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def run(spreads_deg, trials: int, n: int, repeats: int, seed: int = 0) -> dict:
    """Measures every spread; returns a dict of arrays indexed like `spreads_deg`."""
    fns = {name: jax.jit(f) for name, f in CHEAP.items()}
    fns["geodesic"] = jax.jit(lambda r: smoothing.geodesic_mean(r, max_steps=64))
    out = {"spread_deg": np.asarray(spreads_deg, np.float64)}
    for key in ("angle", "rel_angle", "excess", "metric"):
        for name in CHEAP:
            out[f"{key}_{name}"] = []
    for name in fns:
        out[f"time_{name}"] = []
    for i, deg in enumerate(spreads_deg):
        s = np.deg2rad(deg)
        rotations = sample_sets(jax.random.PRNGKey(seed + i), s, trials, n)
        ml = fns["geodesic"](rotations)
        c_ml = _cost(ml, rotations)
        for name in CHEAP:
            m = fns[name](rotations)
            angle = np.asarray(_angle(m, ml))
            c = _cost(m, rotations)
            # At spread 0 every sample equals the centre and both costs are 0.
            excess = np.where(c_ml > 1e-20, (c - c_ml) / np.where(c_ml > 1e-20, c_ml, 1.0), 0.0)
            out[f"angle_{name}"].append(np.rad2deg(angle.mean()))
            out[f"rel_angle_{name}"].append(angle.mean() / s if s > 0 else 0.0)
            out[f"excess_{name}"].append(excess.mean())
            out[f"metric_{name}"].append(float(metric_error(name, s)))
        for name, fn in fns.items():
            out[f"time_{name}"].append(_time(fn, rotations, repeats) / trials)
    return {k: np.asarray(v) for k, v in out.items()}


def print_table(res: dict, trials: int, n: int) -> str:
    lines = [
        f"N = {n} rotations per set, {trials} sets per spread (float64, CPU); "
        "angle = θ(cheap, ML) in degrees; excess = relative excess of Σθ²; "
        "metric = relative error of the minimised squared distance vs θ² at θ = spread.",
        f"{'spread':>7} | {'quat angle':>10} {'quat excess':>11} {'quat metric':>11} | "
        f"{'chord angle':>11} {'chord excess':>12} {'chord metric':>12} | "
        f"{'t quat':>8} {'t chord':>8} {'t geo':>8} (µs/set)",
    ]
    for i, deg in enumerate(res["spread_deg"]):
        lines.append(
            f"{deg:6.0f}° | {res['angle_quaternion'][i]:10.2e} {res['excess_quaternion'][i]:11.2e} "
            f"{res['metric_quaternion'][i]:+11.2%} | {res['angle_chordal'][i]:11.2e} "
            f"{res['excess_chordal'][i]:12.2e} {res['metric_chordal'][i]:+12.2%} | "
            f"{1e6 * res['time_quaternion'][i]:8.1f} {1e6 * res['time_chordal'][i]:8.1f} "
            f"{1e6 * res['time_geodesic'][i]:8.1f}"
        )
    text = "\n".join(lines)
    print(text)
    return text


def plot(res: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    s = res["spread_deg"]
    for name, style in (("quaternion", "o-"), ("chordal", "s--")):
        axes[0].semilogy(s[1:], res[f"angle_{name}"][1:], style, label=name)
        axes[1].semilogy(s[1:], res[f"excess_{name}"][1:], style, label=name)
        axes[2].plot(s, 100 * res[f"metric_{name}"], style, label=name)
    axes[0].set_title("angle to the geodesic mean (deg)")
    axes[1].set_title("relative excess of Σθ²")
    axes[2].set_title("squared-metric error vs θ² (%)")
    for ax in axes:
        ax.set_xlabel("spread (RMS angle, deg)")
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a few spreads, small sets")
    parser.add_argument("--out", default="out", help="folder for the PNG (default out/)")
    args = parser.parse_args(argv)
    if args.quick:
        spreads, trials, n, repeats = [0, 20, 40, 90], 8, 64, 3
    else:
        spreads, trials, n, repeats = list(range(0, 91, 10)), 50, 500, 10
    res = run(spreads, trials, n, repeats)
    print_table(res, trials, n)
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "averaging_accuracy.png")
    plot(res, path)
    print(f"saved {path}")
    res["png"] = path
    return res


if __name__ == "__main__":
    main()
