"""Evaluating a function of times at very many times in bounded memory.

The splines' own methods (`evaluate` and the rates) already work in chunks above a size
threshold (see `splines.AbstractSpline`); `evaluate_in_chunks` does the same for any
per-time function, with a chunk size of the caller's choosing.
"""

from __future__ import annotations

import operator
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

import lie

from ._base import AbstractSpline

__all__ = ["evaluate_in_chunks"]


def evaluate_in_chunks(fn: Callable, t, chunk_size: int = 1 << 16):
    """Applies a per-time function to times of any shape, `chunk_size` times at a time.

    XLA materialises every intermediate of a per-time computation at the full length of
    `t`, so evaluating 10⁷ times at once needs several times the output's memory. This
    runs ``jax.vmap(fn)`` over chunks of `chunk_size` times in a ``lax.fori_loop`` that
    writes each chunk into the output in place (the last chunk shifted back to end at the
    last time): the peak memory is the output plus one chunk's temporaries, and the result
    is the same. (A spline's own `evaluate` and rates chunk by themselves; this is for
    other functions, or another chunk size.)

    Arguments:
        fn: a function of times, e.g. ``spline.evaluate`` or ``spline.angular_velocity``;
            it is called (under `vmap`) on scalar times and must return arrays or a pytree
            such as an `SO3`.
        t: times, any shape (*S,). For a bound method of a spline (``spline.evaluate``)
            concrete times are absolute, as in the method itself: they are reduced to
            offsets from the spline's `t_ref` in float64 first. Any other `fn` receives
            the times as they are (traced, in their dtype).
        chunk_size: times per chunk, a positive integer.

    Returns:
        ``fn(t)`` with leading shape (*S,).

    Raises:
        ValueError: if `chunk_size` is not a positive integer.
    """
    try:
        size = operator.index(chunk_size)
    except TypeError:
        size = 0
    if isinstance(chunk_size, bool) or size < 1:
        raise ValueError(f"`chunk_size` must be a positive integer, got {chunk_size!r}")
    owner = getattr(fn, "__self__", None)
    if isinstance(owner, AbstractSpline) and owner.t_ref != 0.0 and lie.checks.is_concrete(t):
        # Inside the loop the times are traced: subtract t_ref here, on the host in float64,
        # and evaluate a copy of the spline whose reference time is zero.
        t = owner._offsets(np.asarray(t))
        fn = getattr(owner._for_compiled(), fn.__name__)
    t = jnp.asarray(t)
    shape = t.shape
    flat = t.reshape(-1)
    n = flat.shape[0]
    if n <= size:
        out = jax.vmap(fn)(flat)
    else:
        n_chunks = -(-n // size)

        def piece(start):
            return jax.vmap(fn)(jax.lax.dynamic_slice_in_dim(flat, start, size))

        def body(i, outs):
            start = jnp.minimum(i * size, n - size)
            return jax.tree_util.tree_map(
                lambda o, x: jax.lax.dynamic_update_slice_in_dim(o, x, start, axis=0),
                outs,
                piece(start),
            )

        shapes = jax.eval_shape(piece, jnp.zeros((), jnp.int32))
        init = jax.tree_util.tree_map(lambda x: jnp.zeros((n, *x.shape[1:]), x.dtype), shapes)
        out = jax.lax.fori_loop(0, n_chunks, body, init)
    return jax.tree_util.tree_map(lambda x: x.reshape(*shape, *x.shape[1:]), out)


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
