"""Several sums over the last axis in one pass over the data (private)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array


@jax.custom_jvp
def fused_sums(*xs: Array) -> tuple[Array, ...]:
    """(Σ_n x[..., n] for x in xs): the sums over the last axis of arrays of equal shape.

    One variadic ``lax.reduce``: XLA's CPU backend computes it in a single loop over the
    data, where separate ``jnp.sum`` calls each become their own loop and read the data
    once each. Differentiable in forward and reverse mode (the sums are linear; the
    tangents are plain sums).

    Arguments:
        xs: arrays of the same shape (*b, N).

    Returns:
        A tuple of arrays of shape (*b,).
    """
    zeros = tuple(jnp.zeros((), x.dtype) for x in xs)
    axis = xs[0].ndim - 1
    return tuple(jax.lax.reduce(xs, zeros, _add, (axis,)))


def _add(a, b):
    return tuple(p + q for p, q in zip(a, b, strict=True))


@fused_sums.defjvp
def _fused_sums_jvp(primals, tangents):
    return fused_sums(*primals), tuple(jnp.sum(t, axis=-1) for t in tangents)
