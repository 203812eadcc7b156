"""Retractions for optimisation on the groups: the solver sees a flat tangent step δ."""

from __future__ import annotations

from typing import TypeVar

import jax

from .se3 import SE3
from .so3 import SO3

G = TypeVar("G", SO3, SE3)


def rplus(g: G, delta) -> G:
    """Right retraction g ⊕ δ = g exp(δ).

    Arguments:
        g: an `SO3` or `SE3` of batch shape (*batch,).
        delta: tangent steps, shape (*batch, 3) for SO3 or (*batch, 6) for SE3 (v, ω);
            batch shapes broadcast.

    Returns:
        The same group type as `g`.
    """
    if not isinstance(g, (SO3, SE3)):
        raise ValueError(f"`g` must be an SO3 or SE3, got {type(g).__name__}")
    return g @ type(g).exp(delta)


def rminus(a: G, b: G) -> jax.Array:
    """Right difference a ⊖ b = log(b⁻¹ a), so that rplus(b, rminus(a, b)) == a.

    Arguments:
        a, b: the same group type, broadcastable batch shapes.

    Returns:
        Tangent vectors, shape (*batch, 3) or (*batch, 6).
    """
    if type(a) is not type(b) or not isinstance(a, (SO3, SE3)):
        raise ValueError(
            f"`a` and `b` must both be SO3 or both SE3, got {type(a).__name__} and "
            f"{type(b).__name__}"
        )
    return (b.inverse() @ a).log()
