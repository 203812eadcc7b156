"""Batched `lie` maps and SE(3) Jacobians against jaxlie and scipy, in one process.

Run:  python examples/benchmarks/bench_lie.py            (N = 10³ and 10⁶; float32, float64)
      python examples/benchmarks/bench_lie.py --quick    (N = 10³ and 10⁴; few repeats)

Every function is jitted (jaxlie's too) and timed warm (`_timing.WARM`:
the median of samples after a warm-up call, every call blocked on). scipy's `Rotation` runs on float64 numpy arrays and is shown on
the float64 rows only. The SE(3) Jacobian table (N = 10⁴, float64) compares the four
``lie.se3_*_jacobian*`` functions of a twist and ``se3_right_jacobian_inverse(T.log())``
with jaxlie's ``SE3.jlog()`` (∂ log(T exp(δ))/∂δ: the same matrix as J_r⁻¹ of log T).
The metrics table times ``lie.metrics.ape`` and ``rpe`` (eager calls, as a user makes
them) against evo's APE and RPE on the same matched poses, where evo is installed.
Only the public API of `lie` is used.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import host_time, median_time, print_rows, row, sci

import lie
from lie import SE3, SO3


def _peers():
    """jaxlie and scipy's Rotation, or None where not installed."""
    try:
        import jaxlie
    except ImportError:
        jaxlie = None
    try:
        from scipy.spatial.transform import Rotation
    except ImportError:
        Rotation = None
    return jaxlie, Rotation


def _ops(jaxlie, Rotation):
    """name -> (ours, jaxlie's or None, scipy's or None, input names)."""
    jl = jaxlie is not None
    sp = Rotation is not None
    return {
        "SO3.exp → wxyz": (
            lambda w: SO3.exp(w).wxyz,
            jl and (lambda w: jaxlie.SO3.exp(w).wxyz),
            sp and (lambda w: Rotation.from_rotvec(w).as_quat()),
            ("omega",),
        ),
        "SO3.exp → matrix": (
            lambda w: SO3.exp(w).as_matrix(),
            jl and (lambda w: jaxlie.SO3.exp(w).as_matrix()),
            sp and (lambda w: Rotation.from_rotvec(w).as_matrix()),
            ("omega",),
        ),
        "SO3.log": (
            lambda q: SO3(wxyz=q).log(),
            jl and (lambda q: jaxlie.SO3(q).log()),
            sp and (lambda r: r.as_rotvec()),
            ("quat",),
        ),
        "SO3.from_matrix → log": (
            lambda m: SO3.from_matrix(m).log(),
            jl and (lambda m: jaxlie.SO3.from_matrix(m).log()),
            sp and (lambda m: Rotation.from_matrix(m).as_rotvec()),
            ("matrix",),
        ),
        "SO3 @ SO3": (
            lambda a, b: (SO3(wxyz=a) @ SO3(wxyz=b)).wxyz,
            jl and (lambda a, b: (jaxlie.SO3(a) @ jaxlie.SO3(b)).wxyz),
            sp and (lambda a, b: (a * b).as_quat()),
            ("quat", "quat2"),
        ),
        "SO3.apply": (
            lambda q, p: SO3(wxyz=q).apply(p),
            jl and (lambda q, p: jaxlie.SO3(q) @ p),
            sp and (lambda r, p: r.apply(p)),
            ("quat", "omega"),
        ),
        "SE3.exp": (
            lambda xi: SE3.exp(xi).parameters(),
            jl and (lambda xi: jaxlie.SE3.exp(xi).wxyz_xyz),
            None,
            ("xi",),
        ),
        "SE3.log": (
            lambda p: SE3(SO3(wxyz=p[..., :4]), p[..., 4:]).log(),
            jl and (lambda p: jaxlie.SE3(p).log()),
            None,
            ("pose",),
        ),
    }


def _inputs(n, dtype, seed=0):
    rng = np.random.default_rng(seed)
    omega = rng.normal(size=(n, 3)) * 1.2
    r = SO3.exp(jnp.asarray(omega))
    r2 = SO3.exp(jnp.asarray(rng.normal(size=(n, 3))))
    xi = rng.normal(size=(n, 6))
    return {
        "omega": jnp.asarray(omega, dtype),
        "quat": jnp.asarray(r.wxyz, dtype),
        "quat2": jnp.asarray(r2.wxyz, dtype),
        "matrix": jnp.asarray(r.as_matrix(), dtype),
        "xi": jnp.asarray(xi, dtype),
        "pose": jnp.asarray(SE3.exp(jnp.asarray(xi)).parameters(), dtype),
    }


def _scipy_inputs(data, Rotation):
    """The same inputs for scipy (float64, scalar-last quaternions as Rotation objects)."""
    out = {k: np.array(v, np.float64) for k, v in data.items()}
    for k in ("quat", "quat2"):
        out[k] = Rotation.from_quat(np.roll(out[k], -1, axis=-1))
    return out


def _rank_promotion():
    return jax.numpy_rank_promotion("allow")  # jaxlie broadcasts implicitly


def map_rows(sizes, dtypes, repeats):
    jaxlie, Rotation = _peers()
    out = []
    for dtype in dtypes:
        for n in sizes:
            data = _inputs(n, dtype)
            sp_data = _scipy_inputs(data, Rotation) if Rotation is not None else None
            for name, (ours, theirs, scipy_fn, names) in _ops(jaxlie, Rotation).items():
                args = [data[k] for k in names]
                t = median_time(jax.jit(ours), *args, repeats=repeats)
                peers = {"jaxlie": None, "scipy": None}
                if theirs:
                    with _rank_promotion():
                        peers["jaxlie"] = median_time(jax.jit(theirs), *args, repeats=repeats)
                if scipy_fn and np.dtype(dtype) == np.float64:
                    sp_args = [sp_data[k] for k in names]
                    peers["scipy"] = host_time(scipy_fn, *sp_args, repeats=max(3, repeats // 3))
                size = f"{sci(n)}, {np.dtype(dtype).name}"
                out.append(row("lie", name, size, t, peers))
    return out


JACOBIANS = {
    "se3_left_jacobian(ξ)": (lie.se3_left_jacobian, "xi"),
    "se3_right_jacobian(ξ)": (lie.se3_right_jacobian, "xi"),
    "se3_left_jacobian_inverse(ξ)": (lie.se3_left_jacobian_inverse, "xi"),
    "se3_right_jacobian_inverse(ξ)": (lie.se3_right_jacobian_inverse, "xi"),
    "se3_right_jacobian_inverse(T.log())": (
        lambda p: lie.se3_right_jacobian_inverse(SE3(SO3(wxyz=p[..., :4]), p[..., 4:]).log()),
        "pose",
    ),
}


def jacobian_rows(n, repeats):
    jaxlie, _ = _peers()
    data = _inputs(n, np.float64, seed=3)
    ref = None
    if jaxlie is not None:
        with _rank_promotion():
            ref = median_time(
                jax.jit(lambda p: jaxlie.SE3(p).jlog()), data["pose"], repeats=repeats
            )
    out = []
    for name, (fn, arg) in JACOBIANS.items():
        t = median_time(jax.jit(fn), data[arg], repeats=repeats)
        out.append(row("jacobians", name, f"{sci(n)}, float64", t, {"jaxlie SE3.jlog": ref}))
    return out


def _evo(reference, estimate, which):
    """evo's APE or RPE (translation, SE(3) alignment, consecutive frame pairs) as a
    function of no arguments, or None where evo is not installed."""
    try:
        import copy

        from evo.core import metrics
        from evo.core.trajectory import PoseTrajectory3D
        from evo.core.units import Unit
    except ImportError:
        return None

    def traj(p):
        stamps = np.arange(p.shape[0], dtype=np.float64)
        return PoseTrajectory3D(
            positions_xyz=p[:, 4:], orientations_quat_wxyz=p[:, :4], timestamps=stamps
        )

    ref, est = traj(reference), traj(estimate)
    relation = metrics.PoseRelation.translation_part

    def run():
        aligned = copy.deepcopy(est)
        aligned.align(ref)
        if which == "ape":
            m = metrics.APE(relation)
        else:
            m = metrics.RPE(relation, delta=1.0, delta_unit=Unit.frames, all_pairs=False)
        m.process_data((ref, aligned))
        return m.get_statistic(metrics.StatisticsType.rmse)

    return run


def metric_rows(n, repeats):
    """lie.metrics.ape and rpe on n matched SE3 poses against evo (if installed)."""
    import lie.metrics

    rng = np.random.default_rng(4)
    ref = SE3.exp(jnp.asarray(np.cumsum(0.05 * rng.normal(size=(n, 6)), axis=0)))
    est = ref @ SE3.exp(jnp.asarray(0.01 * rng.normal(size=(n, 6))))
    p_ref, p_est = np.array(ref.parameters()), np.array(est.parameters())
    out = []
    for name, fn in (("ape", lie.metrics.ape), ("rpe", lie.metrics.rpe)):
        t = median_time(lambda a, b, fn=fn: fn(a, b, align="se3").errors, ref, est, repeats=repeats)
        peer, t_evo, note = _evo(p_ref, p_est, name), None, {}
        try:
            t_evo = host_time(peer, repeats=repeats) if peer is not None else None
        except Exception as e:  # an evo version with another API: say so, go on
            note = {"note": f"evo failed: {type(e).__name__}"}
        op = f"lie.metrics.{name} (translation, SE(3) alignment)"
        out.append(row("metrics", op, f"{sci(n)} matched poses", t, {"evo": t_evo}, **note))
    return out


def rows(quick: bool = False) -> list[dict]:
    """The `lie` maps, SE(3) Jacobian and trajectory metrics tables."""
    jax.config.update("jax_enable_x64", True)  # so float64 rows really are float64
    sizes = [1_000, 10_000] if quick else [1_000, 1_000_000]
    repeats = 5 if quick else 15
    out = map_rows(sizes, [np.float32, np.float64], repeats)
    out += jacobian_rows(10_000 if not quick else 1_000, repeats)
    return out + metric_rows(1_000 if quick else 10_000, repeats)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, few repeats")
    args = parser.parse_args(argv)
    print_rows(rows(args.quick))


if __name__ == "__main__":
    with contextlib.suppress(KeyboardInterrupt):
        main()
