"""Optimisation on the groups: retractions and gradients over pytrees that hold groups.

A first-order optimiser (optax) or a least-squares solver (optimistix) works in a flat
space: it sees tangent steps δ, and the objective evaluates g ⊕ δ = g exp(δ). The helpers
here do that for any pytree whose leaves are `SO3` / `SE3` elements or plain arrays (plain
arrays are Euclidean: ⊕ is ``+`` and ⊖ is ``-``). For a group leaf of batch shape
(*batch,) the matching tangent leaf has shape (*batch, 3) (SO3: a rotation vector) or
(*batch, 6) (SE3: a twist (v, ω), translation first).

Conventions: right perturbations, and ``rminus(a, b) = log(b⁻¹ a)`` (a ⊖ b, as manif and
Solà write it), so that ``rplus(b, rminus(a, b)) == a``. jaxlie.manifold uses the same
names with the arguments of `rminus` the other way round (its ``rminus(a, b) = log(a⁻¹ b)``).

The optax pattern (Adam; every step stays on the group because `rplus` renormalises)::

    opt = optax.adam(1e-2)
    state = opt.init(lie.manifold.zero_tangents(params))

    def step(params, state):
        loss, grads = lie.manifold.value_and_grad(objective)(params)
        updates, state = opt.update(grads, state)
        return lie.manifold.rplus(params, updates), state

`jax.grad` with respect to an `SO3` returns an `SO3` whose ``wxyz`` holds the cotangent
∂f/∂q (not a rotation); `grad` here returns ∂f(g exp(δ))/∂δ at δ = 0 instead, an array of
tangent shape that optimisers can use directly.

These helpers do not validate their arguments (`lie.checks`): they run inside optimiser
loops on values the optimiser produced; the group methods called by the objective check
them when validation is on.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import jax
import jax.numpy as jnp
from jaxtyping import Array

from . import arrays
from . import quaternion as quat
from ._base import Group
from .compilation import kernel

__all__ = ["grad", "normalize_all", "rminus", "rplus", "value_and_grad", "zero_tangents"]

T = TypeVar("T")


def _is_group(x: Any) -> bool:
    return isinstance(x, Group)


def _retract(g: Group, delta: Any, name: str, g_name: str = "tree") -> Group:
    """g exp(δ) with the batch shapes broadcast, without renormalising or validating."""
    d = arrays.as_float_array(delta, name, (g.tangent_dim,))
    shape = arrays.broadcast_batch(g_name, g.batch_shape, name, d.shape[:-1])
    dtype = jnp.result_type(g.dtype, d.dtype)
    g = g if g.batch_shape == shape else g.broadcast_to(shape)
    d = jnp.broadcast_to(d, (*shape, g.tangent_dim)).astype(dtype)
    rot, trans = g.parts()
    step_rot, step_trans = type(g)._exp(d).parts()
    q = rot.wxyz.astype(dtype)
    # (R, t)(R_δ, t_δ) = (R R_δ, R t_δ + t); the plain product (no sign flip) keeps
    # g exp(0) == g bit for bit, so that value_and_grad's value is f(g).
    new_rot = type(rot)._from_parameters(quat.multiply(q, step_rot.wxyz))
    if trans is None or step_trans is None:
        return type(g).from_parts(new_rot, None)
    return type(g).from_parts(new_rot, trans.astype(dtype) + quat.rotate(q, step_trans))


def _describe(tree: Any) -> str:
    """A short picture of a pytree for messages: groups and arrays by type and shape."""

    def leaf(x: Any) -> str:
        if _is_group(x):
            return f"{type(x).__name__}{x.batch_shape}"
        if hasattr(x, "shape"):
            return f"array{tuple(x.shape)}"
        return type(x).__name__

    text = str(jax.tree_util.tree_map(leaf, tree, is_leaf=_is_group)).replace("'", "")
    return text if len(text) <= 160 else text[:157] + "..."


def _map_pairs(
    on_group: Callable,
    on_array: Callable,
    tree: Any,
    other: Any,
    names: tuple[str, str, str],
) -> Any:
    """Maps over `tree` (groups are leaves) and the matching leaves of `other`.

    ``names`` = (function, name of `tree`, name of `other`), for messages; the leaf
    functions get each pair's names (with the leaf's path, e.g. ``delta['a']``).
    """
    fn, tree_name, other_name = names
    paths_leaves, treedef = jax.tree_util.tree_flatten_with_path(tree, is_leaf=_is_group)
    try:
        others = treedef.flatten_up_to(other)  # type: ignore[attr-defined]  # (jaxlib stub)
    except (ValueError, TypeError):
        raise ValueError(
            f"`{fn}`: `{other_name}` has structure {_describe(other)} but `{tree_name}` has "
            f"{_describe(tree)}; they must match (a tangent array for each group leaf)"
        ) from None
    out = []
    for (path, a), b in zip(paths_leaves, others, strict=True):
        key = jax.tree_util.keystr(path)
        pair = (f"{tree_name}{key}", f"{other_name}{key}")
        out.append(on_group(a, b, *pair) if _is_group(a) else on_array(a, b, *pair))
    return jax.tree_util.tree_unflatten(treedef, out)


def _array_pair(fn: str, op: Callable) -> Callable:
    """The ⊕/⊖ of array leaves (``+``/``-``), refusing groups and shapes that do not
    broadcast with a message naming both leaves."""

    def on_array(x: Any, y: Any, x_name: str, y_name: str) -> Any:
        if _is_group(y):
            raise ValueError(
                f"`{fn}`: `{y_name}` is an {type(y).__name__} but `{x_name}` is an array "
                "(they must both be SO3 or both SE3 at each group leaf, or both arrays)"
            )
        try:
            jnp.broadcast_shapes(jnp.shape(x), jnp.shape(y))
        except (ValueError, TypeError):
            raise ValueError(
                f"`{fn}`: `{y_name}` has shape {jnp.shape(y)} but `{x_name}` has shape "
                f"{jnp.shape(x)}; they must broadcast"
            ) from None
        return op(x, y)

    return on_array


def _check_step(g: Group, d: Any, g_name: str, d_name: str) -> Any:
    """The tangent step of group leaf `g`, its trailing shape and batch shape checked."""
    if _is_group(d):
        raise ValueError(
            f"`rplus`: `{d_name}` is an {type(d).__name__}, not a tangent array (the step "
            f"for the {type(g).__name__} `{g_name}` has shape (*batch, {g.tangent_dim}))"
        )
    d = arrays.as_float_array(d, d_name, ())
    if d.ndim == 0 or d.shape[-1] != g.tangent_dim:
        raise ValueError(
            f"`rplus`: `{d_name}` must have shape (..., {g.tangent_dim}) (the step for the "
            f"{type(g).__name__} `{g_name}` of batch shape {g.batch_shape}), got shape "
            f"{tuple(d.shape)}"
        )
    arrays.broadcast_batch(g_name, g.batch_shape, d_name, d.shape[:-1])
    return d


def rplus(tree: T, delta: Any) -> T:
    """Right retraction g ⊕ δ = g exp(δ), renormalised, for every group leaf of a pytree.

    On a single group this is ``g @ type(g).exp(delta)`` followed by `normalize` (unit
    quaternions with w ≥ 0), so a long sequence of steps (an optimiser loop) stays on the
    group to rounding. Plain array leaves get ``x + delta``.

    Arguments:
        tree: an `SO3` or `SE3` of batch shape (*batch,), or a pytree containing groups
            and arrays.
        delta: tangent steps with the structure of `tree`: for each group leaf an array
            of shape (*batch, 3) (SO3) or (*batch, 6) (SE3, (v, ω)); group and step batch
            shapes broadcast. For each array leaf an array that broadcasts against it.

    Returns:
        A pytree of the structure of `tree` (a group of the same type for a single group).
    """

    def on_group(g: Group, d: Any, g_name: str, d_name: str) -> Group:
        return _rplus_group(g, _check_step(g, d, g_name, d_name))

    return _map_pairs(on_group, _array_pair("rplus", jnp.add), tree, delta, _RPLUS_NAMES)


_RPLUS_NAMES = ("rplus", "tree", "delta")


# Each group leaf's ⊕ and ⊖ is one compiled program (called eagerly, their steps would run
# as about ten separate programs, each compiled on its first call); inside a caller's trace
# they inline.
@kernel
def _rplus_group(g: Group, d: Any) -> Group:
    return _retract(g, d, "delta").normalize()


@kernel
def _rminus_group(x: Group, y: Group) -> Array:
    x, y = x._broadcast_pair(y, ("a", "b"))
    return y._inverse()._compose(x)._log()


def rminus(a: T, b: T) -> Any:
    """Right difference a ⊖ b = log(b⁻¹ a), so that ``rplus(b, rminus(a, b)) == a``.

    jaxlie's `rminus(a, b)` is log(a⁻¹ b), the other order: lietraj's ``rminus(a, b)`` is
    jaxlie's ``rminus(b, a)``.

    Arguments:
        a: an `SO3` or `SE3`, or a pytree of groups and arrays.
        b: the same type (or a pytree of the same structure, the same group type at each
            group leaf); group batch shapes broadcast.

    Returns:
        For a single group, tangent vectors of shape (*batch, 3) or (*batch, 6); for a
        pytree, the tangent pytree (the structure of `a` with each group leaf replaced by
        its tangent array and each array leaf by ``a - b``).
    """

    def on_group(x: Group, y: Any, x_name: str, y_name: str) -> Array:
        if type(y) is not type(x):
            what = f"an {type(y).__name__}" if _is_group(y) else "an array"
            raise ValueError(
                f"`rminus`: `{y_name}` is {what} but `{x_name}` is an {type(x).__name__} "
                "(they must both be SO3 or both SE3 at each group leaf)"
            )
        arrays.broadcast_batch(x_name, x.batch_shape, y_name, y.batch_shape)
        return _rminus_group(x, y)

    return _map_pairs(on_group, _array_pair("rminus", jnp.subtract), a, b, ("rminus", "a", "b"))


def zero_tangents(tree: Any) -> Any:
    """Zero tangent steps for every leaf: the δ = 0 at which `grad` differentiates.

    Arguments:
        tree: an `SO3` or `SE3` of batch shape (*batch,), or a pytree of groups and arrays.

    Returns:
        The tangent pytree: zeros of shape (*batch, tangent_dim) in the group's dtype for
        each group leaf, ``zeros_like(x)`` for each array leaf (initialise an optimiser's
        state with it: ``opt.init(zero_tangents(params))``).
    """

    def zero(x: Any) -> Any:
        if _is_group(x):
            return jnp.zeros((*x.batch_shape, x.tangent_dim), x.dtype)
        return jnp.zeros_like(x)

    return jax.tree_util.tree_map(zero, tree, is_leaf=_is_group)


def normalize_all(tree: T) -> T:
    """Projects every group leaf back onto its group (`Group.normalize`); arrays unchanged.

    Arguments:
        tree: an `SO3` or `SE3`, or a pytree of groups and arrays.

    Returns:
        The same structure with unit quaternions (w ≥ 0) in every group leaf.
    """
    return jax.tree_util.tree_map(
        lambda x: x.normalize() if _is_group(x) else x, tree, is_leaf=_is_group
    )


def value_and_grad(
    f: Callable[..., Any], argnums: int | Sequence[int] = 0, has_aux: bool = False
) -> Callable[..., tuple[Any, Any]]:
    """Like `jax.value_and_grad`, with gradients in the right-perturbation tangent space.

    For a group leaf g of an argument, the gradient is ∂f(g exp(δ))/∂δ at δ = 0, an array
    of shape (*batch, 3) (SO3) or (*batch, 6) (SE3); for an array leaf it is the ordinary
    gradient. A steepest-descent step is ``rplus(params, -lr * grad)``.

    Arguments:
        f: a function returning a scalar (with `has_aux`: a pair (scalar, aux)).
        argnums: which positional argument(s) to differentiate, as in `jax.grad`.
        has_aux: whether `f` returns (value, aux), as in `jax.grad`.

    Returns:
        A function with the signature of `f` returning ``(value, grads)`` (with `has_aux`:
        ``((value, aux), grads)``), where grads is a tangent pytree (see `zero_tangents`)
        for one `argnums` and a tuple of them for a sequence.
    """
    nums = (argnums,) if isinstance(argnums, int) else tuple(argnums)

    @functools.wraps(f)
    def wrapped(*args: Any, **kwargs: Any) -> tuple[Any, Any]:
        if any(i >= len(args) or i < -len(args) for i in nums):
            raise ValueError(
                f"`argnums` {argnums} refers to a positional argument that was not given "
                f"({len(args)} positional arguments)"
            )

        def at_deltas(*deltas: Any) -> Any:
            moved = list(args)
            for i, d in zip(nums, deltas, strict=True):
                moved[i] = _map_pairs(
                    lambda g, s, *_: _retract(g, s, "delta"),
                    lambda x, y, *_: x + y,
                    args[i],
                    d,
                    ("value_and_grad", "args", "delta"),
                )
            return f(*moved, **kwargs)

        zeros = [zero_tangents(args[i]) for i in nums]
        value, grads = jax.value_and_grad(at_deltas, tuple(range(len(nums))), has_aux=has_aux)(
            *zeros
        )
        return value, grads[0] if isinstance(argnums, int) else grads

    return wrapped


def grad(
    f: Callable[..., Any], argnums: int | Sequence[int] = 0, has_aux: bool = False
) -> Callable[..., Any]:
    """Like `jax.grad`, with gradients in the right-perturbation tangent space.

    For a group leaf g, the gradient is ∂f(g exp(δ))/∂δ at δ = 0 (see `value_and_grad`).

    Arguments:
        f: a function returning a scalar (with `has_aux`: a pair (scalar, aux)).
        argnums: which positional argument(s) to differentiate, as in `jax.grad`.
        has_aux: whether `f` returns (value, aux).

    Returns:
        A function with the signature of `f` returning the tangent gradient pytree (with
        `has_aux`: ``(grads, aux)``, as `jax.grad` does).
    """
    vg = value_and_grad(f, argnums, has_aux)

    @functools.wraps(f)
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        value, grads = vg(*args, **kwargs)
        return (grads, value[1]) if has_aux else grads

    return wrapped


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
