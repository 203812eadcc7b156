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

Which inputs the library checks (when on): `lie.SO3` (raw constructor: unit quaternions;
`from_wxyz` / `from_xyzw`: finite, non-zero; `from_matrix`: orthonormal with det +1, or
finite with ``project=True``; `exp`: finite), `lie.SE3` translations (finite), spline key
times (finite, strictly increasing) and the rotations given to `smoothing.smooth` and to
the averages (finite, non-zero).

Under `vmap` the callback runs once per mapped element, so the reported index is the
index inside one mapped slice. With sharded inputs under `jit` (automatic partitioning)
the index is global and the error is raised cleanly. Inside `jax.shard_map`, do not
leave validation on around code with collectives: a check that fails on one device stops
that device's program, the others wait at the next collective and XLA aborts the process
after its rendezvous timeout. Validate the global arrays before `shard_map` and trace the
body inside ``validation(False)`` (as `smoothing.smooth_sharded` does).
"""

from __future__ import annotations

import contextlib
import os

import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array

__all__ = [
    "CheckError",
    "check_finite",
    "check_nonzero_quaternion",
    "check_rotation_matrix",
    "check_sorted",
    "check_unit_quaternion",
    "disable",
    "enable",
    "is_enabled",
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
    """The default tolerance of the unit-norm and orthogonality checks: max(√eps, 1e-6)
    of `dtype` (3.5e-4 for float32, 1e-6 for float64). Loose enough for long chains of
    products and for float32 data cast to float64 (unit only to float32 precision), tight
    enough to catch a forgotten normalisation."""
    return max(float(np.sqrt(np.finfo(np.dtype(dtype)).eps)), 1e-6)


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
    i = jnp.argmax(flat_bad)
    value = jnp.reshape(x, (-1, *event))[i]
    jax.debug.callback(_host_raise(name, what, shape), jnp.any(flat_bad), i, value)


def _float(x) -> Array:
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.inexact) else x.astype(jnp.result_type(float))


# ---------------------------------------------------------------------------------------
# Checks. Each returns its input unchanged (the same object), so a hook is one line:
# ``x = checks.check_finite(x, "x")``.


def check_finite(x, name: str = "x"):
    """Reports the first non-finite (NaN or ±inf) element of `x`.

    Arguments:
        x: an array of any shape (*batch,).
        name: the argument's name, used in the error message.

    Returns:
        `x`, unchanged.
    """
    if not is_enabled():
        return x
    a = _float(x)
    _report(a, ~jnp.isfinite(a), 0, name, "is not finite")
    return x


def check_unit_quaternion(q, name: str = "wxyz", atol: float | None = None):
    """Reports the first quaternion that is non-finite or whose norm is not 1 ± `atol`.

    Arguments:
        q: quaternions, shape (*batch, 4).
        name: the argument's name, used in the error message.
        atol: tolerance on |‖q‖ − 1| (default `default_atol` of q's dtype).

    Returns:
        `q`, unchanged.
    """
    if not is_enabled():
        return q
    a = _float(q)
    tol = default_atol(a.dtype) if atol is None else atol
    norm = jnp.sqrt(jnp.sum(a * a, axis=-1))
    bad = ~(jnp.abs(norm - 1.0) <= tol)  # NaN compares False, so NaN counts as bad
    _report(a, bad, 1, name, f"is not a finite unit quaternion (tolerance {tol:.1e})")
    return q


def check_nonzero_quaternion(q, name: str = "wxyz"):
    """Reports the first quaternion that is non-finite or zero (cannot be normalised).

    Arguments:
        q: quaternions, shape (*batch, 4).
        name: the argument's name, used in the error message.

    Returns:
        `q`, unchanged.
    """
    if not is_enabled():
        return q
    a = _float(q)
    n2 = jnp.sum(a * a, axis=-1)
    bad = ~(jnp.isfinite(n2) & (n2 > 0)) | jnp.any(~jnp.isfinite(a), axis=-1)
    _report(a, bad, 1, name, "is not a finite non-zero quaternion")
    return q


def check_rotation_matrix(
    m, name: str = "matrix", atol: float | None = None, orthogonal: bool = True
):
    """Reports the first matrix that is non-finite or (if `orthogonal`) not a rotation.

    A rotation here means max |MᵀM − I| ≤ `atol` and det M > 0.

    Arguments:
        m: matrices, shape (*batch, 3, 3).
        name: the argument's name, used in the error message.
        atol: tolerance on the entries of MᵀM − I (default `default_atol` of m's dtype).
        orthogonal: if False, only finiteness is checked (for input that will be
            projected onto SO(3) anyway).

    Returns:
        `m`, unchanged.
    """
    if not is_enabled():
        return m
    a = _float(m)
    finite = jnp.all(jnp.isfinite(a), axis=(-2, -1))
    if not orthogonal:
        _report(a, ~finite, 2, name, "is not finite")
        return m
    tol = default_atol(a.dtype) if atol is None else atol
    gram = jnp.matmul(jnp.swapaxes(a, -1, -2), a)
    eye = jnp.broadcast_to(jnp.eye(3, dtype=a.dtype), gram.shape)
    err = jnp.max(jnp.abs(gram - eye), axis=(-2, -1))
    ok = finite & (err <= tol) & (jnp.linalg.det(a) > 0)
    _report(a, ~ok, 2, name, f"is not a rotation matrix (MᵀM = I ± {tol:.1e}, det > 0)")
    return m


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
    if not is_enabled():
        return t
    a = _float(t)
    bad = ~jnp.isfinite(a)
    if a.ndim > 0 and a.shape[-1] >= 2:
        step = a[..., 1:] - a[..., :-1]
        down = ~(step > 0) if strict else ~(step >= 0)
        # Pad with False in front so that the index is the one of t[..., k + 1].
        bad = bad | jnp.concatenate([jnp.zeros_like(down[..., :1]), down], axis=-1)
    order = "strictly increasing" if strict else "sorted"
    _report(a, bad, 0, name, f"is not finite and {order} (first bad element)")
    return t
