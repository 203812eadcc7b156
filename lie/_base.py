"""The abstract matrix Lie group that `SO3` and `SE3` implement.

Why an `equinox.Module`: a group element is an immutable dataclass pytree (it passes
through `jax.jit`, `vmap` and `grad` with its arrays as leaves), and equinox's
"abstract or final" pattern (abstract methods and `AbstractClassVar`s here, concrete
final classes in `so3.py` and `se3.py`, nothing overridden) makes the contract explicit.
equinox is already a dependency of optimistix, and `equinox.filter_jit` is what the
splines use to reuse compiled programs.

What lives here is written once for both groups: the checked public methods (`log`,
`inverse`, `@`, `apply`, `as_matrix`, `adjoint`), batch handling (`batch_shape`,
broadcasting, indexing, `len`, iteration, `broadcast_to`) and the Python protocol
(`repr` with the values, ``==`` between elements refused, identity `hash`, refusing
``R @ array``; the peers' names `inv`, `multiply`, `get_batch_axes`). Each final class
supplies its kernels as private methods that work on equal batch shapes and never validate.

Validation (`lie.checks`): with validation on, each public method checks ``self`` and its
group arguments on entry, naming them in the message; internal code builds its
intermediate groups with `_from_parameters` (no checks), so a check only ever fires on a
value the caller passed in.
"""

from __future__ import annotations

import abc
import functools
import inspect
import numbers
from collections.abc import Callable, Iterator, Sequence
from typing import Any, ClassVar, TypeVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from . import arrays, checks

G = TypeVar("G", bound="Group")


def _checked(method: Callable) -> Callable:
    """With validation on, checks ``self`` and every group argument of a public method."""
    signature = inspect.signature(method)

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        if checks.is_enabled():
            where = f"{type(self).__name__}.{method.__name__}"
            bound = signature.bind(self, *args, **kwargs)
            for name, value in bound.arguments.items():
                if isinstance(value, Group):
                    checks.check_group(value, f"{name}` of `{where}")
        return method(self, *args, **kwargs)

    return wrapper


class Group(eqx.Module):
    """A batch of elements of a matrix Lie group (abstract; `SO3` and `SE3` are final).

    Batch axes lead and broadcast like numpy. The group acts on points of R³; its tangent
    space has `tangent_dim` coordinates and perturbations are on the right, g exp(δ).
    """

    #: size of the tangent space (3 for SO3, 6 for SE3).
    tangent_dim: eqx.AbstractClassVar[int]
    #: size of the parameter vector (4 for SO3: wxyz; 7 for SE3: wxyz and xyz).
    parameter_dim: eqx.AbstractClassVar[int]
    #: size of the matrix representation (3 for SO3, 4 for SE3).
    matrix_dim: eqx.AbstractClassVar[int]
    #: name of the tangent argument in messages ("omega" or "xi").
    _tangent_name: eqx.AbstractClassVar[str]

    # Numpy must not turn a group into an object array (``np.asarray(R)``) or apply its
    # own ``@``: both defer to the methods below.
    __array_ufunc__: ClassVar[None] = None

    # ---- per-group kernels (equal batch shapes, no validation) --------------------------
    @classmethod
    @abc.abstractmethod
    def _exp(cls: type[G], tangent: Array) -> G:
        """exp of tangents (*batch, tangent_dim)."""

    @abc.abstractmethod
    def _log(self) -> Array:
        """log, shape (*batch, tangent_dim)."""

    @abc.abstractmethod
    def _inverse(self: G) -> G:
        """The inverse."""

    @abc.abstractmethod
    def _compose(self: G, other: G) -> G:
        """self ∘ other for equal batch shapes."""

    @abc.abstractmethod
    def _apply(self, points: Array) -> Array:
        """The action on points (*batch, 3), equal batch shapes."""

    @abc.abstractmethod
    def _as_matrix(self) -> Array:
        """Matrices (*batch, matrix_dim, matrix_dim)."""

    @abc.abstractmethod
    def _adjoint(self) -> Array:
        """Adjoint matrices (*batch, tangent_dim, tangent_dim)."""

    @abc.abstractmethod
    def _invalid(self, atol: float) -> Array:
        """Boolean (*batch,): elements that are non-finite or not on the group."""

    @classmethod
    @abc.abstractmethod
    def _from_parameters(cls: type[G], params: Array) -> G:
        """Wraps parameters (*batch, parameter_dim) without copying or checking."""

    @abc.abstractmethod
    def parameters(self) -> Array:
        """The parameters as one array, shape (*batch, parameter_dim) (not validated)."""

    @abc.abstractmethod
    def parts(self) -> tuple[Any, Array | None]:
        """(rotation, translation): the `SO3` part and the translation (None for SO3).

        With `from_parts` this lets code treat both groups alike, e.g. average the
        rotations one way and the translations (if any) another.
        """

    @classmethod
    @abc.abstractmethod
    def from_parts(cls: type[G], rotation: Any, translation: Array | None) -> G:
        """The inverse of `parts`: an element from its rotation and translation (or None)."""

    @abc.abstractmethod
    def normalize(self: G) -> G:
        """Projects the parameters back onto the group (unit quaternions, w ≥ 0)."""

    # ---- public constructors every group has ---------------------------------------------
    @classmethod
    @abc.abstractmethod
    def identity(cls: type[G], batch_shape: tuple[int, ...] = (), dtype: Any = None) -> G:
        """The identity element, broadcast to `batch_shape`."""

    @classmethod
    @abc.abstractmethod
    def exp(cls: type[G], tangent: Any) -> G:
        """The exponential map from the tangent space."""

    @classmethod
    @abc.abstractmethod
    def sample_uniform(cls: type[G], key: Array, batch_shape: tuple[int, ...] = ()) -> G:
        """Random elements (see the final classes for the distribution)."""

    # ---- batch ----------------------------------------------------------------------------
    # Both read the parameter arrays' shapes and dtypes (`parameters()` would concatenate
    # SE3's two arrays: a device copy, and a program compiled for each new shape).
    @property
    def batch_shape(self) -> tuple[int, ...]:
        """The batch shape (the leading axes of every parameter array)."""
        return tuple(jax.tree_util.tree_leaves(self)[0].shape[:-1])

    @property
    def dtype(self) -> Any:
        """The float dtype of the parameters."""
        return jnp.result_type(*(x.dtype for x in jax.tree_util.tree_leaves(self)))

    def _map_leaves(self: G, fn: Callable[[Array], Array]) -> G:
        """Applies `fn` to every parameter array, given with its trailing event axis last."""
        return jax.tree_util.tree_map(fn, self)

    def broadcast_to(self: G, batch_shape: tuple[int, ...]) -> G:
        """The batch broadcast to `batch_shape` (like ``numpy.broadcast_to``)."""
        shape = tuple(batch_shape)
        arrays.broadcast_batch("self", self.batch_shape, "batch_shape", shape)
        return self._map_leaves(lambda x: jnp.broadcast_to(x, (*shape, x.shape[-1])))

    def _broadcast_pair(self: G, other: G, names: tuple[str, str]) -> tuple[G, G]:
        shape = arrays.broadcast_batch(names[0], self.batch_shape, names[1], other.batch_shape)
        a = self if self.batch_shape == shape else self.broadcast_to(shape)
        b = other if other.batch_shape == shape else other.broadcast_to(shape)
        return a, b

    def __getitem__(self: G, index: Any) -> G:
        """Indexes the batch axes: ``R[2]``, ``R[2:5]``, ``R[:, 0]``, ``R[mask]``, ``R[idx]``.

        The batch shape of the result is numpy's for an array of the batch shape: empty
        index lists (``R[[]]``, ``R[[[]]]``) give empty batches, boolean lists and arrays
        (also all False) select, integer lists and arrays gather. A concrete integer index
        out of range, a mask of the wrong length, too many indices, or an index that is
        not an integer, a boolean, a slice, ``None`` or ``...`` (a float, a string, a
        ragged list) raise `IndexError`, as numpy does; traced indices under `jit` are
        clamped, as everywhere in JAX.
        """
        index = index if isinstance(index, tuple) else (index,)
        index = tuple(_index_entry(i) for i in index)
        _check_index(index, self.batch_shape, type(self).__name__)
        return self._map_leaves(lambda x: x[(*index, slice(None))])

    def __len__(self) -> int:
        """The length of the first batch axis (a scalar element has no length)."""
        shape = self.batch_shape
        if not shape:
            raise TypeError(f"len() of an unbatched {type(self).__name__} (batch shape ())")
        return shape[0]

    def __iter__(self: G) -> Iterator[G]:
        """Iterates over the first batch axis (a scalar element is not iterable)."""
        return (self[i] for i in range(len(self)))

    def __array__(self, *args, **kwargs):
        raise TypeError(
            f"a {type(self).__name__} is not an array: use .parameters(), .as_matrix() "
            f"or .log() for its numbers"
        )

    def __repr__(self) -> str:
        """The values, numpy-like: ``SO3(wxyz=[1., 0., 0., 0.])``.

        Batches add ``batch_shape=…``, dtypes other than float64 add ``dtype=…``; large
        batches are abbreviated with numpy's print options (`numpy.printoptions`:
        ``threshold``, ``edgeitems``, ``precision``). Inside `jit`, `vmap` or `grad` (traced
        leaves) it shows the batch shape and dtype only and never forces a value.
        """
        return _repr_values(self, type(self).__name__, self._repr_fields, self.batch_shape)

    def _repr_fields(self, column: int) -> list[str]:
        """``name=values`` strings of the parameter arrays, continuation lines indented to
        `column` (the column where each field starts)."""
        return [f"parameters={format_array(self.parameters(), column + 11)}"]

    # ---- comparison ------------------------------------------------------------------------
    def __eq__(self, other: object) -> bool:
        """Refused (`TypeError`) against another group element (or a `Sim3`): q and −q are
        the same rotation, so comparing the stored numbers exactly says nothing reliable
        about the elements. Compare with `lie.testing.assert_close` (sign-invariant,
        tolerance from the dtype) or `lie.geodesic_distance`; ``eqx.tree_equal(a, b)``
        compares the stored leaves. Against anything else (a string, None) it is False,
        so ``R in ("se3", None)`` still works."""
        if isinstance(other, Group):
            raise TypeError(_eq_message(self, "=="))
        return NotImplemented

    def __ne__(self, other: object) -> bool:
        """Refused as ``==`` against a group element (or a `Sim3`); True against others."""
        if isinstance(other, Group):
            raise TypeError(_eq_message(self, "!="))
        return NotImplemented

    #: Identity hash (``object.__hash__``), consistent with ``==``, which never holds for
    #: two elements: a group can key a dict or sit in a set as an object, never by value.
    __hash__ = object.__hash__

    # ---- checked public maps --------------------------------------------------------------
    @_checked
    def log(self) -> Array:
        """The logarithm: element → tangent vector, shape (*batch, tangent_dim)."""
        return self._log()

    @_checked
    def inverse(self: G) -> G:
        """The inverse elements."""
        return self._inverse()

    @_checked
    def as_matrix(self) -> Array:
        """The matrix representation, shape (*batch, matrix_dim, matrix_dim)."""
        return self._as_matrix()

    @_checked
    def adjoint(self) -> Array:
        """The adjoint matrix Ad_g (g exp(δ) = exp(Ad_g δ) g), shape (*batch, d, d)."""
        return self._adjoint()

    @_checked
    def apply(self, points: Any) -> Array:
        """Acts on points of R³.

        Arguments:
            points: shape (*pbatch, 3); (*pbatch,) broadcasts against the batch shape.

        Returns:
            The transformed points, shape (*broadcast(batch, pbatch), 3).
        """
        p = checks.check_finite(arrays.as_float_array(points, "points", (3,)), "points")
        shape = arrays.broadcast_batch("self", self.batch_shape, "points", p.shape[:-1])
        g = self if self.batch_shape == shape else self.broadcast_to(shape)
        return g._apply(jnp.broadcast_to(p, (*shape, 3)).astype(jnp.result_type(p, self.dtype)))

    @_checked
    def compose(self: G, other: G) -> G:
        """``self ∘ other`` (apply `other` first), the same as ``self @ other``.

        Arguments:
            other: an element of the same group; batch shapes broadcast.
        """
        if type(other) is not type(self):
            raise TypeError(
                f"cannot compose {type(self).__name__} with {type(other).__name__}"
                + _points_hint(self, other)
            )
        a, b = self._broadcast_pair(other, ("self", "other"))
        return a._compose(b)

    def __matmul__(self: G, other: Any) -> G:
        """Composition ``self ∘ other`` (apply `other` first); batch shapes broadcast."""
        return self.compose(other)

    # ---- peers' names for the same maps (docs/migrating.md) ---------------------------------
    def multiply(self: G, other: G) -> G:
        """``self @ other`` (jaxlie's name for composition); batch shapes broadcast."""
        return self.compose(other)

    def inv(self: G) -> G:
        """The inverse elements (scipy's name for `inverse`)."""
        return self.inverse()

    def get_batch_axes(self) -> tuple[int, ...]:
        """The batch shape (jaxlie's name for `batch_shape`)."""
        return self.batch_shape

    def __rmatmul__(self, other: Any):
        raise TypeError(
            f"unsupported operand for @: {type(other).__name__} @ {type(self).__name__}"
            + _points_hint(self, other)
        )


def format_array(x: Any, column: int) -> str:
    """numpy's text of `x` (``, `` separators, the current print options; the line width
    counted from `column`), continuation lines indented to `column`."""
    width = np.get_printoptions()["linewidth"] + column
    return np.array2string(np.asarray(x), width, separator=", ", prefix=" " * column)


def _is_value(x: Any) -> bool:
    return isinstance(x, np.ndarray | jax.Array) and arrays.is_concrete(x)


def _repr_values(
    obj: Any, name: str, fields: Callable[[int], list[str]], batch_shape: tuple[int, ...]
) -> str:
    """``name(field=…, …, batch_shape=…, dtype=…)`` for a pytree whose leaves hold values;
    the batch shape and dtype alone for traced (or abstract) leaves."""
    leaves = jax.tree_util.tree_leaves(obj)
    try:
        dtype = np.dtype(jnp.result_type(*(x.dtype for x in leaves)))
    except (AttributeError, TypeError):
        dtype = None
    tail = [f"batch_shape={batch_shape}"] if batch_shape else []
    if dtype is not None and dtype != np.float64:
        tail.append(f"dtype={dtype}")
    if not leaves or not all(_is_value(x) for x in leaves):
        kind = "traced" if any(isinstance(x, jax.core.Tracer) for x in leaves) else "abstract"
        return f"{name}({', '.join([kind, f'batch_shape={batch_shape}', f'dtype={dtype}'])})"
    column = len(name) + 1
    parts = fields(column) + tail
    sep = ",\n" + " " * column if any("\n" in p for p in parts) else ", "
    return f"{name}({sep.join(parts)})"


def _eq_message(g: Any, op: str) -> str:
    name = type(g).__name__
    return (
        f"{name} {op} {name} is not defined: q and −q are the same rotation, so an exact "
        "comparison of the stored numbers is misleading. Use "
        "lie.testing.assert_close(a, b) (sign-invariant, tolerance from the dtype) or "
        "lie.geodesic_distance(a, b) (the angle); eqx.tree_equal(a, b) compares the "
        "stored leaves, `a is b` the objects"
    )


def _same_type(groups: Sequence[G], what: str) -> list[G]:
    items = list(groups)
    if not items:
        raise ValueError(f"`{what}` needs at least one group")
    first = type(items[0])
    if not isinstance(items[0], Group) or any(type(g) is not first for g in items):
        names = sorted({type(g).__name__ for g in items})
        raise ValueError(f"`{what}` needs groups of one type (SO3 or SE3), got {names}")
    return items


def _batch_axis(axis: int, ndim: int, what: str) -> int:
    if not -ndim <= axis < ndim:
        raise ValueError(f"`axis` {axis} is out of range for {what} with {ndim} batch axes")
    return axis % ndim


def stack(groups: Sequence[G], axis: int = 0) -> G:
    """Stacks groups of one type along a new batch axis (like ``numpy.stack``).

    Arguments:
        groups: a non-empty sequence of `SO3` (or of `SE3`) of equal batch shape (*batch,).
        axis: the position of the new axis among the batch axes of the result, in
            [−(b + 1), b] for b = len(batch); negative values count from the last batch
            axis (−1 makes the new axis the last batch axis, before the parameters).

    Returns:
        A group of batch shape (*batch[:axis], len(groups), *batch[axis:]).
    """
    items = _same_type(groups, "stack")
    shapes = {g.batch_shape for g in items}
    if len(shapes) != 1:
        raise ValueError(f"`stack` needs equal batch shapes, got {sorted(shapes)}")
    ax = _batch_axis(axis, len(items[0].batch_shape) + 1, "the result of `stack`")
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs, axis=ax), *items)


def concatenate(groups: Sequence[G], axis: int = 0) -> G:
    """Joins groups of one type along an existing batch axis (like ``numpy.concatenate``).

    Arguments:
        groups: a non-empty sequence of `SO3` (or of `SE3`) with at least one batch axis,
            batch shapes equal except along `axis`.
        axis: a batch axis, in [−b, b) for b batch axes (−1: the last batch axis).

    Returns:
        A group whose batch shape is the common one, with the lengths along `axis` summed.
    """
    items = _same_type(groups, "concatenate")
    ndim = len(items[0].batch_shape)
    if ndim == 0 or any(len(g.batch_shape) != ndim for g in items):
        shapes = [g.batch_shape for g in items]
        raise ValueError(
            f"`concatenate` needs groups with the same number (≥ 1) of batch axes, got {shapes}"
        )
    ax = _batch_axis(axis, ndim, "`concatenate`")
    rest = {g.batch_shape[:ax] + g.batch_shape[ax + 1 :] for g in items}
    if len(rest) != 1:
        shapes = [g.batch_shape for g in items]
        raise ValueError(
            f"`concatenate` needs batch shapes that agree except along axis {axis}, got {shapes}"
        )
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs, axis=ax), *items)


def _points_hint(g: Group, other: Any) -> str:
    if isinstance(other, Group):
        return ""
    return f"; to transform points use {type(g).__name__}.apply(points)"


def _check_index(index: tuple, shape: tuple[int, ...], what: str) -> None:
    """Raises IndexError for concrete integer indices outside the batch axes they index."""
    n_axes = sum(
        1 for i in index if i is not None and i is not Ellipsis and not _is_bool_mask(i)
    ) + sum(np.ndim(i) for i in index if _is_bool_mask(i))
    if n_axes > len(shape):
        raise IndexError(
            f"too many indices for a {what} of batch shape {shape}: {n_axes} were given"
        )
    axis = 0
    for pos, i in enumerate(index):
        if i is None:
            continue
        if i is Ellipsis:
            rest = index[pos + 1 :]
            axis = len(shape) - sum(
                np.ndim(j) if _is_bool_mask(j) else 1
                for j in rest
                if j is not None and j is not Ellipsis
            )
            continue
        if _is_bool_mask(i):
            axis += int(np.ndim(i))
            continue
        if isinstance(i, slice) or not arrays.is_concrete(i):
            axis += 1
            continue
        if isinstance(i, numbers.Integral) or (
            hasattr(i, "dtype") and np.issubdtype(np.dtype(i.dtype), np.integer)
        ):
            values = np.asarray(i)
            n = shape[axis]
            if values.size and (values.min() < -n or values.max() >= n):
                bad = int(values.flat[np.argmax((values < -n) | (values >= n))])
                raise IndexError(
                    f"index {bad} is out of bounds for axis {axis} of a {what} with "
                    f"batch shape {shape}"
                )
        axis += 1


def _index_entry(i: Any) -> Any:
    """One entry of an index tuple as numpy reads it: lists become integer or boolean
    arrays (an empty list an empty integer array); anything numpy would not accept as an
    index raises `IndexError` naming it."""
    if i is None or i is Ellipsis or isinstance(i, slice | bool | np.bool_ | numbers.Integral):
        return i
    if isinstance(i, list | tuple):
        try:
            a = np.asarray(i)
        except ValueError:
            raise IndexError(f"an index list must be rectangular, got {i!r}") from None
        if a.size == 0 and a.dtype.kind == "f":  # numpy reads [] and [[]] as integers
            a = a.astype(np.intp)
        i = a
    kind = np.dtype(i.dtype).kind if hasattr(i, "dtype") else None
    if kind not in ("b", "i", "u"):
        what = f"dtype {i.dtype}" if kind is not None else f"type {type(i).__name__}"
        raise IndexError(
            "only integers, slices (`:`), ellipsis (`...`), None and integer or boolean "
            f"arrays are valid indices; got {what}"
        )
    return i


def _is_bool_mask(i: Any) -> bool:
    return hasattr(i, "dtype") and np.dtype(i.dtype) == np.bool_
