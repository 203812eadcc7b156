"""Evaluating a spline at very many times in bounded memory."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

__all__ = ["evaluate_in_chunks"]


def evaluate_in_chunks(fn: Callable, t, chunk_size: int = 1 << 16):
    """Applies a per-time function to times of any shape, `chunk_size` times at a time.

    XLA materialises every intermediate of a spline evaluation at the full length of `t`
    (the gathers of the segment data, each exp and product), so evaluating 10⁷ times at once
    needs several times the output's memory. This runs `fn` over chunks with
    `jax.lax.map(..., batch_size=chunk_size)`: the temporaries are those of one chunk, and
    the result is the same.

    Arguments:
        fn: a function of times, e.g. ``spline.evaluate`` or ``spline.angular_velocity``;
            it is called (under `vmap`) on scalar times and must return arrays or a pytree
            such as an `SO3`.
        t: times, any shape (*S,).
        chunk_size: times per chunk.

    Returns:
        ``fn(t)`` with leading shape (*S,).
    """
    t = jnp.asarray(t)
    shape = t.shape
    flat = t.reshape(-1)
    out = jax.lax.map(fn, flat, batch_size=chunk_size)
    return jax.tree_util.tree_map(lambda x: x.reshape(*shape, *x.shape[1:]), out)
