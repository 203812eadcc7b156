"""The constructor arguments of the splines: checked keys, key times and their reference
time, the extrapolation policy, per-segment tables.

Concrete arguments are checked on the host (float64), with errors that show the caller's
values and name the first bad index; traced ones are checked only with validation on
(`lie.checks`). See `splines.AbstractSpline` for the time reference and the policies.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

import lie

__all__ = [
    "EXTRAPOLATE",
    "SPACING_RTOL",
    "check_extrapolate",
    "check_keys",
    "check_vector",
    "key_times",
    "prepare_keys",
    "reference_time",
    "segment_table",
]

#: The extrapolation policies, the default first.
EXTRAPOLATE = ("nan", "clamp", "extrapolate")

#: Largest relative change of a key spacing accepted when key offsets are rounded to the
#: keys' dtype (0.1 %: in float32, 100 Hz keys over a hundred seconds fit, over a thousand
#: do not).
SPACING_RTOL = 1e-3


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
    """A vector argument of shape (3,) or (*batch, 3), broadcast to (*batch, 3)."""
    v = lie.checks.as_float_array(x, name, (3,)).astype(dtype)
    if v.shape != (3,) and v.shape != (*batch, 3):
        raise ValueError(f"`{name}` must have shape (3,) or {(*batch, 3)}, got {tuple(v.shape)}")
    return lie.checks.check_finite(jnp.broadcast_to(v, (*batch, 3)), name)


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
    if lie.checks.is_concrete(times):
        t = np.asarray(times)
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
            raise ValueError(
                f"`{name}` must be strictly increasing: {name}{_at(k)} = {float(t[k])!r} and "
                f"{name}{_at(k1)} = {float(t[k1])!r}"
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
