"""The constructor arguments of the splines: checked keys, key times and their reference
time, the extrapolation policy, per-segment tables.

Concrete arguments are checked on the host (float64), with errors that show the caller's
values and name the first bad index; traced ones are checked only with validation on
(`lie.checks`). See `splines.AbstractSpline` for the time reference and the policies.
"""

from __future__ import annotations

import numbers
import sys
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

import lie

__all__ = [
    "EXTRAPOLATE",
    "SPACING_RTOL",
    "TOL_MAX",
    "check_extrapolate",
    "check_keys",
    "check_max_steps",
    "check_solver",
    "check_tol",
    "check_vector",
    "key_times",
    "prepare_keys",
    "reference_time",
    "refuse_trajectory",
    "segment_table",
]

#: The extrapolation policies, the default first.
EXTRAPOLATE = ("nan", "clamp", "extrapolate")

#: Largest relative change of a key spacing accepted when key offsets are rounded to the
#: keys' dtype (0.1 %: in float32, 100 Hz keys over a hundred seconds fit, over a thousand
#: do not).
SPACING_RTOL = 1e-3

#: The loosest Newton tolerance accepted (`check_tol`): the update relative to each key's
#: velocity scale. Above it the solve may stop while its local sweeps still run (they stop
#: below 1e-2, `splines._park_ravani_solve`), a step or two from the root: at tol = 0.5 the
#: angular acceleration of a converged spline jumped by 5 % of its size at the keys.
TOL_MAX = 1e-2


# ---------------------------------------------------------------------------------------
# Constructor helpers.


def check_extrapolate(extrapolate: Any) -> str:
    """The extrapolation policy, checked (one of `EXTRAPOLATE`)."""
    if extrapolate not in EXTRAPOLATE:
        raise ValueError(f"`extrapolate` must be one of {EXTRAPOLATE}, got {extrapolate!r}")
    return str(extrapolate)


def check_keys(keys: Any, name: str, groups: tuple[type, ...] = (lie.SO3,), least: int = 2):
    """Checks that `keys` is a group batch (*batch, N) with N ≥ `least` keys on its last axis.

    With validation on (`lie.checks`) the values are checked too, under `name`.
    """
    refuse_trajectory(keys, name)
    if not isinstance(keys, groups):
        kinds = " or ".join(f"lie.{g.__name__}" for g in groups)
        raise ValueError(f"`{name}` must be a {kinds}, got {type(keys).__name__}")
    group: Any = keys
    shape = group.batch_shape
    if len(shape) < 1:
        raise ValueError(
            f"`{name}` must have the keys on its last batch axis (batch shape (*batch, N)), "
            f"got batch shape {shape}"
        )
    if shape[-1] < least:
        raise ValueError(f"need at least {least} keys, got {shape[-1]} in `{name}`")
    return lie.checks.check_group(keys, name)


def check_vector(x: Any, name: str, batch: tuple[int, ...], dtype) -> Array:
    """A vector argument of shape (3,) or (*batch, 3), broadcast to (*batch, 3); concrete
    values must be finite (a `ValueError` naming the argument and the index)."""
    refuse_trajectory(x, name)
    v = lie.checks.as_float_array(x, name, (3,)).astype(dtype)
    if v.shape != (3,) and v.shape != (*batch, 3):
        raise ValueError(f"`{name}` must have shape (3,) or {(*batch, 3)}, got {tuple(v.shape)}")
    if lie.checks.is_concrete(v):
        a = np.asarray(v)
        if not np.all(np.isfinite(a)):
            k = np.unravel_index(int(np.argmax(~np.isfinite(a))), a.shape)
            raise ValueError(f"`{name}` must be finite: {name}{_at(k)} = {float(a[k])!r}")
    return lie.checks.check_finite(jnp.broadcast_to(v, (*batch, 3)), name)


def _real_scalar(x: Any) -> bool:
    """A concrete real number: a Python or numpy real (not bool), or a 0-d real array."""
    if isinstance(x, (bool, np.bool_)):
        return False
    if isinstance(x, numbers.Real):
        return True
    return (
        lie.checks.is_concrete(x)
        and hasattr(x, "dtype")
        and np.ndim(x) == 0
        and np.asarray(x).dtype.kind in "fiu"
    )


def check_tol(tol: Any, dtype, name: str = "tol") -> float:
    """A Newton tolerance: None (``lie.tolerance(dtype, "newton")``) or a real number in
    (0, `TOL_MAX`], as a Python float (it is static: a traced tolerance is refused)."""
    if tol is None:
        return lie.tolerance(dtype, "newton")
    if _real_scalar(tol):
        v = float(tol)
        if 0.0 < v <= TOL_MAX:
            return v
    default = lie.tolerance(dtype, "newton")
    raise ValueError(
        f"`{name}` must be a number in (0, {TOL_MAX:g}] (the Newton update relative to each "
        f"key's velocity scale; default {default:g} for {jnp.dtype(dtype).name}), got {tol!r}: "
        "a looser stop reports converged on a spline that is not C², and a tolerance that is "
        "not positive cannot be met"
    )


def check_max_steps(max_steps: Any, name: str = "max_steps") -> int:
    """An iteration limit: a positive Python or numpy integer (not bool), as an int."""
    if isinstance(max_steps, (bool, np.bool_)) or not isinstance(max_steps, numbers.Integral):
        raise ValueError(f"`{name}` must be a positive integer, got {max_steps!r}")
    if int(max_steps) < 1:
        raise ValueError(f"`{name}` must be a positive integer, got {max_steps!r}")
    return int(max_steps)


def check_solver(solver: Any, kind: str = "root") -> Any:
    """None, or an optimistix solver of `kind`: ``"root"`` (an `AbstractRootFinder`) or
    ``"least_squares"`` (an `AbstractLeastSquaresSolver` or `AbstractMinimiser`)."""
    if solver is None:
        return None
    import optimistix as optx  # here: `import splines` does not import optimistix

    if kind == "root":
        ok, what = isinstance(solver, optx.AbstractRootFinder), "root finder"
        example = "optimistix.Newton(rtol=1e-8, atol=1e-8)"
    else:
        types = (optx.AbstractLeastSquaresSolver, optx.AbstractMinimiser)
        ok, what = isinstance(solver, types), "least-squares solver or minimiser"
        example = "optimistix.LevenbergMarquardt(rtol=1e-9, atol=1e-9)"
    if not ok:
        raise ValueError(
            f"`solver` must be None or an optimistix {what} (e.g. {example}), got "
            f"{type(solver).__name__}"
        )
    return solver


def refuse_trajectory(x: Any, name: str) -> None:
    """A `lie.trajectory.Trajectory` passed where arrays or groups are expected: a
    `ValueError` naming the argument and saying what to pass."""
    # Without `lie.trajectory` imported nothing is a Trajectory (and it stays unimported).
    module = sys.modules.get("lie.trajectory")
    if module is not None and isinstance(x, module.Trajectory):
        if name in ("rotations", "poses", "control"):
            raise ValueError(
                f"`{name}` is a Trajectory: pass its poses, traj.poses (an SE3; "
                "traj.poses.rotation for the rotations), with its times traj.timestamps"
            )
        raise ValueError(
            f"`{name}` is a Trajectory: pass traj.timestamps (float64 seconds) as `{name}` "
            "and traj.poses as the keys"
        )


def reference_time(first: float, span: float) -> float:
    """The reference time of concrete times starting at `first` and spanning `span`.

    Zero when the times lie within their span of zero (their offsets are the times
    themselves), else the first time: epoch-scale times become small offsets.
    """
    return 0.0 if abs(first) <= span else float(first)


def _at(k: tuple) -> str:
    """An index as the caller would write it: ``[3]`` or ``[1, 3]``."""
    return "[" + ", ".join(str(int(i)) for i in k) + "]"


def _refuse_rounded_spacing(name, t, t_ref, off64, off, dtype) -> None:
    """Raises if rounding the offsets to `dtype` changes a key spacing by > SPACING_RTOL."""
    d64 = np.diff(off64, axis=-1)
    d = np.diff(np.asarray(off, np.float64), axis=-1)
    err = np.abs(d - d64) / d64
    if err.size and err.max() > SPACING_RTOL:
        k = np.unravel_index(int(np.argmax(err)), err.shape)
        k1 = (*k[:-1], k[-1] + 1)
        raise ValueError(
            f"`{name}` cannot keep its spacing in {jnp.dtype(dtype).name}: {name}{_at(k)} = "
            f"{float(t[k])!r} and {name}{_at(k1)} = {float(t[k1])!r} are {float(d64[k]):.6g} "
            f"apart, but as offsets from the reference time {t_ref!r} they become "
            f"{float(d[k]):.6g} apart ({float(err[k]):.2%} off). Use float64 keys "
            "(jax.config.update('jax_enable_x64', True) and float64 rotations), or split "
            "the sequence into shorter pieces."
        )


def key_times(times: Any, n: int, batch: tuple[int, ...], dtype, name: str = "times"):
    """Key times → (t_ref, offsets): shape (N,) shared or (*batch, N) per element.

    Concrete times are checked (finite, strictly increasing, their spacing representable
    in `dtype`) in float64 on the host, with errors that show the caller's values. Traced
    times keep ``t_ref = 0`` and are checked only with validation on.

    Arguments:
        times: the key times, shape (N,) or (*batch, N).
        n: the number of keys N.
        batch: the batch shape of the keys.
        dtype: the keys' float dtype (the dtype of the offsets).
        name: the argument's name in messages.

    Returns:
        (t_ref, offsets): a Python float and an array of `dtype`.
    """
    shapes = f"({n},) or {(*batch, n)}"
    refuse_trajectory(times, name)
    if lie.checks.is_concrete(times):
        try:
            t = np.asarray(times)
        except (TypeError, ValueError) as e:
            raise ValueError(
                f"`{name}` must be an array of times, got {type(times).__name__}: {e}"
            ) from None
        if t.dtype.kind not in "fiu":
            raise ValueError(f"`{name}` must be real, got dtype {t.dtype}")
        t = t.astype(np.float64)
        if t.ndim == 1 and t.shape[0] != n:
            raise ValueError(f"mismatched lengths: {t.shape[-1]} times but {n} keys in `{name}`")
        if t.shape not in ((n,), (*batch, n)):
            raise ValueError(f"`{name}` must have shape {shapes}, got {t.shape}")
        if not np.all(np.isfinite(t)):
            k = np.unravel_index(int(np.argmax(~np.isfinite(t))), t.shape)
            raise ValueError(f"`{name}` must be finite: {name}{_at(k)} = {float(t[k])!r}")
        step = np.diff(t, axis=-1)
        if np.any(step <= 0):
            k = np.unravel_index(int(np.argmax(step <= 0)), step.shape)
            k1 = (*k[:-1], k[-1] + 1)
            hint = ""
            if t[k] == t[k1] and abs(float(t[k])) >= 2.0**20:
                hint = (
                    f" (if they were distinct stamps, float64 cannot tell them apart at this "
                    f"magnitude, {float(np.spacing(t[k])):.3g} s apart: pass offsets from a "
                    "reference time, e.g. (traj.stamps_ns - traj.stamps_ns[0]) * 1e-9)"
                )
            raise ValueError(
                f"`{name}` must be strictly increasing: {name}{_at(k)} = {float(t[k])!r} and "
                f"{name}{_at(k1)} = {float(t[k1])!r}{hint}"
            )
        first = float(t[..., 0].min())
        t_ref = reference_time(first, float(t[..., -1].max()) - first)
        off64 = t - t_ref
        off = off64.astype(dtype)
        _refuse_rounded_spacing(name, t, t_ref, off64, off, dtype)
        return t_ref, jax.device_put(off)  # a transfer: `jnp.asarray` compiles a copy
    traced = jnp.asarray(times)
    if not jnp.issubdtype(traced.dtype, jnp.floating) and not jnp.issubdtype(
        traced.dtype, jnp.integer
    ):
        raise ValueError(f"`{name}` must be real, got dtype {traced.dtype}")
    if traced.shape not in ((n,), (*batch, n)):
        raise ValueError(f"`{name}` must have shape {shapes}, got {tuple(traced.shape)}")
    return 0.0, lie.checks.check_sorted(traced.astype(dtype), name)


def prepare_keys(
    times: Any, rotations: Any, extrapolate: Any, groups: tuple[type, ...] = (lie.SO3,)
) -> tuple[str, float, Array]:
    """The checked constructor arguments of a spline through key rotations (or poses).

    Arguments:
        times: the key times, shape (N,) or (*batch, N).
        rotations: the keys, a group batch (*batch, N), N ≥ 2, of one of `groups`.
        extrapolate: the extrapolation policy.
        groups: the accepted key types.

    Returns:
        (extrapolate, t_ref, offsets): see `check_extrapolate` and `key_times`.
    """
    policy = check_extrapolate(extrapolate)
    refuse_trajectory(times, "times")
    check_keys(rotations, "rotations", groups)
    shape = rotations.batch_shape
    t_ref, knots = key_times(times, shape[-1], shape[:-1], rotations.dtype)
    return policy, t_ref, knots


def segment_table(knots: Array, *columns: Array) -> Array:
    """Per-segment rows [t_i, 1/h_i, columns…] of a spline with key times `knots`.

    Arguments:
        knots: key time offsets, shape (N,) or (*batch, N).
        columns: per-segment data, each shape (*batch, N − 1, k).

    Returns:
        The table, shape (*batch, N − 1, 2 + Σk).
    """
    lead = columns[0].shape[:-1]
    start = jnp.broadcast_to(knots[..., :-1], lead)[..., None]
    inv_h = jnp.broadcast_to(1.0 / jnp.diff(knots, axis=-1), lead)[..., None]
    return jnp.concatenate([start, inv_h, *columns], axis=-1)
