"""Opt-in input validation that also works inside `jax.jit`, `vmap` and `grad`.

Off by default and free when off: every ``check_*`` function then returns its input
untouched, so the traced program (jaxpr, HLO) is exactly the one without checks. When on,
each check adds a reduction over its input and one `jax.debug.callback` that raises
`CheckError` on the host, naming the argument, the problem and the (multi-)index of the
first offending element. Under `jit` the error surfaces as a `jax.errors.JaxRuntimeError`
whose message contains the `CheckError` text (raised when the result is computed or
blocked on); on concrete (non-traced) input the `CheckError` is raised directly.

The on/off state is part of jit's cache key (`jax.make_user_context`), so a function
compiled with checks off is re-traced when they are switched on, and vice versa.

Usage::

    import lie.checks

    with lie.checks.validation():          # or lie.checks.enable() / disable()
        f_jitted(R)                        # raises on a non-unit quaternion inside

The environment variable ``LIETRAJ_CHECKS=1`` switches validation on at import.

Where the library checks (when on): at its public entry points, on the caller's
arguments, under the caller's argument names. Every public method of `lie.SO3` / `lie.SE3`
checks ``self`` and its group arguments (so an invalid leaf that arrived through
``tree_unflatten``, e.g. an optimiser's update, is caught when it is next used), and its
array arguments (finite rotation vectors, twists and points). ``SO3(wxyz=q)`` and
``SE3(rotation, translation)`` only wrap their arrays: the first method that uses the
result checks it. `from_matrix` checks its matrices, `from_wxyz`/`from_xyzw` report zero
or non-finite quaternions; they and `normalize` do not require unit norm (they exist to
fix it). Splines check their keys and key times, the averages and `smoothing.smooth`
their rotations and weights. Internal computations construct their intermediate groups
through an unchecked path, so a check never fires on a value the caller did not pass.

Under `vmap` the callback runs once per mapped element, so the reported index is the
index inside one mapped slice. With sharded inputs under `jit` (automatic partitioning)
the index is global and the error is raised cleanly. Inside `jax.shard_map`, do not
leave validation on around code with collectives: a check that fails on one device stops
that device's program, the others wait at the next collective and XLA aborts the process
after its rendezvous timeout. Validate the global arrays before `shard_map` and trace the
body inside ``validation(False)`` (as `smoothing.smooth_sharded` does).

The trace-time array utilities (`as_float_array`, `broadcast_batch`, `default_float`,
`is_concrete`, `det3`) live in `lie.arrays`; they are re-exported here under their old
names so that ``lie.checks.as_float_array`` and the like keep working.
"""

from __future__ import annotations

import contextlib
import functools
import os
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._numerics import tolerance
from .arrays import as_float_array as as_float_array
from .arrays import broadcast_batch as broadcast_batch
from .arrays import default_float as default_float
from .arrays import det3 as det3
from .arrays import is_concrete as is_concrete

Array = jax.Array

__all__ = [
    "CheckError",
    "as_float_array",
    "broadcast_batch",
    "check_finite",
    "check_group",
    "check_nonzero_quaternion",
    "check_rotation_matrix",
    "check_sorted",
    "check_unit_quaternion",
    "default_atol",
    "default_float",
    "disable",
    "enable",
    "is_concrete",
    "is_enabled",
    "non_rotation_mask",
    "scale_to_unit",
    "validation",
]


class CheckError(ValueError):
    """An input failed a validation check (raised only while validation is on)."""


# The switch lives in a jit-cache-sensitive context: changing it re-traces jitted code.
_STATE = jax.make_user_context(os.environ.get("LIETRAJ_CHECKS", "0") not in ("", "0"))


def enable() -> None:
    """Switches validation on (globally, for every thread without a `validation` block)."""
    _STATE.set_global(True)


def disable() -> None:
    """Switches validation off (the default)."""
    _STATE.set_global(False)


def is_enabled() -> bool:
    """Whether validation is on here (inside a `validation` block: that block's value)."""
    return bool(_STATE.value)


@contextlib.contextmanager
def validation(enabled: bool = True):
    """Context manager: validation on (or, with ``enabled=False``, off) inside the block.

    Arguments:
        enabled: the state inside the block.
    """
    with _STATE(bool(enabled)):
        yield


def default_atol(dtype) -> float:
    """The default tolerance of the unit-norm and orthogonality checks,
    ``lie.tolerance(dtype, "unit")``: max(√eps, 1e-6) of `dtype` (3.5e-4 for float32, 1e-6
    for float64). Loose enough for long chains of products and for float32 data cast to
    float64 (unit only to float32 precision), tight enough to catch a forgotten
    normalisation."""
    return tolerance(dtype, "unit")


# ---------------------------------------------------------------------------------------
# Machinery: `bad` is a boolean array of the batch shape; report its first True entry.


def _message(name: str, what: str, shape: tuple[int, ...], flat_index: int, value) -> str:
    where = tuple(int(i) for i in np.unravel_index(int(flat_index), shape)) if shape else ()
    return f"`{name}` {what} at index {where}: {np.asarray(value)!r}"


def _host_raise(name: str, what: str, shape: tuple[int, ...]):
    def callback(any_bad, flat_index, value):
        if bool(any_bad):
            raise CheckError(_message(name, what, shape, flat_index, value))

    return callback


def _report(x: Array, bad: Array, trailing: int, name: str, what: str) -> None:
    """Raises (now, or from inside the compiled program) if any entry of `bad` is True.

    x: the checked array, shape (*batch, *event) with `trailing` event axes; bad: (*batch,).
    """
    shape = tuple(bad.shape)
    event = tuple(x.shape[x.ndim - trailing :]) if trailing else ()
    flat_bad = jnp.reshape(bad, (-1,))
    if flat_bad.shape[0] == 0:
        return
    if not isinstance(x, jax.core.Tracer) and not isinstance(bad, jax.core.Tracer):
        b = np.asarray(flat_bad)
        if b.any():
            i = int(np.argmax(b))
            raise CheckError(_message(name, what, shape, i, np.asarray(x).reshape((-1, *event))[i]))
        return
    first = jnp.argmax(flat_bad)
    value = jnp.reshape(x, (-1, *event))[first]
    jax.debug.callback(_host_raise(name, what, shape), jnp.any(flat_bad), first, value)


def _float(x) -> Array:
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.inexact) else x.astype(jnp.result_type(float))


def _array_check(check: Callable[..., None]) -> Callable[..., Any]:
    """A check of one array: while validation is off it only returns its input; when on,
    `check` receives the input as a float array and reports through `_report`. The input
    is returned unchanged (the same object) either way."""

    @functools.wraps(check)
    def wrapper(x, /, *args, **kwargs):
        if is_enabled():
            check(_float(x), *args, **kwargs)
        return x

    return wrapper


# ---------------------------------------------------------------------------------------
# Checks. Each returns its input unchanged (the same object), so a hook is one line:
# ``x = checks.check_finite(x, "x")``.


@_array_check
def check_finite(x, name: str = "x"):
    """Reports the first non-finite (NaN or ±inf) element of `x`.

    Arguments:
        x: an array of any shape (*batch,).
        name: the argument's name, used in the error message.

    Returns:
        `x`, unchanged.
    """
    _report(x, ~jnp.isfinite(x), 0, name, "is not finite")


@_array_check
def check_unit_quaternion(q, name: str = "wxyz", atol: float | None = None):
    """Reports the first quaternion that is non-finite or whose norm is not 1 ± `atol`.

    Arguments:
        q: quaternions, shape (*batch, 4).
        name: the argument's name, used in the error message.
        atol: tolerance on |‖q‖ − 1| (default `default_atol` of q's dtype).

    Returns:
        `q`, unchanged.
    """
    tol = default_atol(q.dtype) if atol is None else atol
    norm = jnp.sqrt(jnp.sum(q * q, axis=-1))
    bad = ~(jnp.abs(norm - 1.0) <= tol)  # NaN compares False, so NaN counts as bad
    _report(q, bad, 1, name, f"is not a finite unit quaternion (tolerance {tol:.1e})")


@_array_check
def check_nonzero_quaternion(q, name: str = "wxyz"):
    """Reports the first quaternion that is non-finite or zero (cannot be normalised).

    Arguments:
        q: quaternions, shape (*batch, 4).
        name: the argument's name, used in the error message.

    Returns:
        `q`, unchanged.
    """
    # No squared norm (it overflows for components above ~1e154, which normalise fine).
    bad = jnp.all(q == 0, axis=-1) | jnp.any(~jnp.isfinite(q), axis=-1)
    _report(q, bad, 1, name, "is not a finite non-zero quaternion")


def scale_to_unit(m: Array) -> Array:
    """Matrices (*batch, 3, 3) divided by their largest |m_ij| (as two factors
    1/√max, each a normal number where 1/max would be subnormal and flushed to zero on the
    CPU), so that the largest entry of the result is 1 to rounding, at any scale (a zero
    matrix stays zero; a non-finite one gives NaN)."""
    a = jnp.abs(m)
    big = a[..., 0, 0]
    for i, j in [(i, j) for i in range(3) for j in range(3)][1:]:
        big = jnp.maximum(big, a[..., i, j])  # written out: see `non_rotation_mask`
    ok = (big >= jnp.finfo(m.dtype).tiny) & jnp.isfinite(big)
    r = jax.lax.rsqrt(jnp.where(ok, big, jnp.ones_like(big)))[..., None, None]
    return jnp.where(jnp.isfinite(big)[..., None, None], m * r * r, jnp.nan)


def non_rotation_mask(m: Array, tol: float, project: bool) -> Array:
    """Boolean (*batch,): non-finite, det ≤ 0, or (without project) not orthonormal.

    Written elementwise (no reductions over the small axes, which XLA's CPU backend turns
    into separate passes); NaN compares False, so a non-finite matrix is flagged too.
    """
    # The determinant relative to the matrix's scale (s³, with s² the mean squared column
    # norm; 1 for a rotation): a singular matrix rounds to a tiny determinant of either
    # sign, so "det > 0" alone would accept a rank-one matrix half of the time. Both are
    # formed, with `project`, from the matrix scaled to entries of size 1 (the ratio is
    # scale invariant; det of s·R overflows in float32 for s ≥ 1e13 and underflows for
    # s ≤ 1e-13). A non-finite entry makes the scaled matrix NaN, so it is flagged too.
    # (Without `project` a matrix passes only with entries of size 1: no scaling needed.)
    unit = scale_to_unit(m) if project else m
    det = det3(unit)
    s2 = jnp.sum(unit * unit, axis=(-2, -1)) / 3.0
    ok = (det > tol * s2 * jnp.sqrt(s2)) & jnp.isfinite(det)
    if not project:
        cols = [m[..., :, j] for j in range(3)]

        def dot(a, b):
            return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]

        errors = [
            jnp.abs(dot(cols[i], cols[j]) - (1.0 if i == j else 0.0))
            for i in range(3)
            for j in range(i, 3)
        ]
        err = errors[0]
        for e in errors[1:]:
            err = jnp.maximum(err, e)
        ok = ok & (err <= tol)
    return ~ok


@_array_check
def check_rotation_matrix(
    m, name: str = "matrix", atol: float | None = None, orthogonal: bool = True
):
    """Reports the first matrix that is not a rotation (see `non_rotation_mask`).

    Arguments:
        m: matrices, shape (*batch, 3, 3).
        name: the argument's name, used in the error message.
        atol: tolerance on the entries of MᵀM − I (default
            ``lie.tolerance(dtype, "rotation_matrix")``).
        orthogonal: if False, only a positive determinant and finiteness are required
            (for input that will be projected onto SO(3) anyway).

    Returns:
        `m`, unchanged.
    """
    tol = tolerance(m.dtype, "rotation_matrix") if atol is None else atol
    bad = non_rotation_mask(m, tol, project=not orthogonal)
    what = f"(MᵀM = I ± {tol:.1e}, det > 0)" if orthogonal else "(finite, det > 0)"
    _report(m, bad, 2, name, f"is not a rotation matrix {what}")


def check_group(g: Any, name: str = "g"):
    """Reports the first element of an `SO3` / `SE3` batch that is not a valid group element.

    Valid means: finite, with a unit quaternion (to `default_atol`) and, for SE3, a
    finite translation.

    Arguments:
        g: an `SO3` or `SE3` of batch shape (*batch,).
        name: the argument's name, used in the error message.

    Returns:
        `g`, unchanged.
    """
    if not is_enabled():
        return g
    params = g.parameters()
    tol = default_atol(params.dtype)
    _report(
        params,
        g._invalid(tol),
        1,
        name,
        f"is not a valid {type(g).__name__} (finite, unit quaternion to {tol:.1e})",
    )
    return g


@_array_check
def check_sorted(t, name: str = "times", strict: bool = True):
    """Reports non-finite entries and the first out-of-order step along the last axis.

    Arguments:
        t: times, shape (*batch, N) (sorted along the last axis).
        name: the argument's name, used in the error message.
        strict: require t[k+1] > t[k] (default) rather than t[k+1] ≥ t[k].

    Returns:
        `t`, unchanged. The reported index is that of the first element that is
        non-finite or not greater than (if not `strict`: less than) its predecessor.
    """
    bad = ~jnp.isfinite(t)
    if t.ndim > 0 and t.shape[-1] >= 2:
        step = t[..., 1:] - t[..., :-1]
        down = ~(step > 0) if strict else ~(step >= 0)
        # Pad with False in front so that the index is the one of t[..., k + 1].
        bad = bad | jnp.concatenate([jnp.zeros_like(down[..., :1]), down], axis=-1)
    order = "strictly increasing" if strict else "sorted"
    _report(t, bad, 0, name, f"is not finite and {order} (first bad element)")


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
