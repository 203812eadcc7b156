"""Array utilities of the whole project: dtypes, input conversion, batch shapes, 3×3 helpers.

These handle shapes and dtypes at trace time (they are always on and cost nothing at run
time); they do not validate values (that is `lie.checks`, opt-in). `first_true` finds
the element a host-side refusal names. `lie.checks` re-exports the older ones under
their old names (``lie.checks.as_float_array`` …).

Shapes in annotations: quaternions (*batch, 4), vectors (*batch, 3), matrices
(*batch, 3, 3); the aliases `Quaternion`, `Vector` and `Matrix` below name them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float

Array = jax.Array
Quaternion = Float[Array, "*batch 4"]
Vector = Float[Array, "*batch 3"]
Matrix = Float[Array, "*batch 3 3"]

__all__ = [
    "as_float_array",
    "broadcast_batch",
    "default_float",
    "det3",
    "first_true",
    "is_concrete",
    "matmul",
]


def is_concrete(x) -> bool:
    """True when `x` holds values now (not a tracer inside jit, vmap or grad)."""
    return not isinstance(x, jax.core.Tracer)


def default_float(dtype=None):
    """The float dtype to use when the caller gave none (float64 only if x64 is on)."""
    return jnp.result_type(float) if dtype is None else jnp.dtype(dtype)


def as_float_array(x, name: str, trailing: tuple[int, ...] = ()) -> Array:
    """Converts `x` to a floating JAX array and checks its trailing dimensions.

    Arguments:
        x: array-like input.
        name: the argument's name, used in error messages.
        trailing: the required trailing shape, e.g. ``(3,)`` or ``(3, 3)``.

    Returns:
        `x` as a JAX array. Integer and boolean input is promoted to the default float
        dtype; floating input keeps its dtype.

    Raises:
        ValueError: if the trailing shape is wrong or the dtype is not real numeric.
    """
    if isinstance(x, jax.Array) or (hasattr(x, "shape") and hasattr(x, "dtype")):
        dtype = np.dtype(x.dtype)
    else:
        try:
            x = np.asarray(x)
        except Exception as e:  # ragged lists and the like
            raise ValueError(f"`{name}` could not be converted to an array: {e}") from None
        dtype = x.dtype
    if dtype.kind in "biu":
        x = jnp.asarray(x, dtype=jnp.result_type(float))
    elif dtype.kind == "f":
        x = jnp.asarray(x)
    else:
        raise ValueError(
            f"`{name}` must have a real floating (or integer) dtype, got {dtype} "
            f"with shape {tuple(np.shape(x))}"
        )
    k = len(trailing)
    if x.ndim < k or tuple(x.shape[x.ndim - k :]) != tuple(trailing):
        want = "(..., " + ", ".join(str(d) for d in trailing) + ")"
        raise ValueError(f"`{name}` must have shape {want}, got shape {tuple(x.shape)}")
    return x


def broadcast_batch(name_a: str, shape_a: tuple, name_b: str, shape_b: tuple) -> tuple:
    """Broadcasts two batch shapes like numpy, or raises a ValueError that names both."""
    try:
        return tuple(np.broadcast_shapes(tuple(shape_a), tuple(shape_b)))
    except ValueError:
        raise ValueError(
            f"batch shapes do not broadcast: `{name_a}` has batch shape {tuple(shape_a)} "
            f"and `{name_b}` has batch shape {tuple(shape_b)}"
        ) from None


def det3(m: Array) -> Array:
    """Determinants of (*, 3, 3) matrices by cofactors (fuses; no LU library call)."""
    a, b, c = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    d, e, f = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    g, h, i = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def first_true(mask: np.ndarray, shape: tuple[int, ...]) -> tuple[int, tuple[int, ...]] | None:
    """The first True entry of a host boolean array, for messages that name an element.

    Arguments:
        mask: booleans, any shape, read flattened (row-major).
        shape: the batch shape whose flattening `mask` is (() for a single element).

    Returns:
        (flat index, index into `shape` as a tuple of ints), or None if nothing is True.
    """
    flat = np.asarray(mask).reshape(-1)
    if not flat.any():
        return None
    i = int(np.argmax(flat))
    return i, (tuple(int(j) for j in np.unravel_index(i, shape)) if shape else ())


def matmul(a: jax.Array, b: jax.Array) -> jax.Array:
    """Batched small matrix product (*, i, j) @ (*, j, k) → (*, i, k), written out as a
    broadcast multiply-add over j (no ``dot_general``: for 3 × 3 blocks XLA's CPU backend
    fuses the written-out form with its neighbours, where a dot becomes a library call).
    The one small-matrix product of the packages (`splines` uses it too)."""
    out = a[..., :, 0, None] * b[..., None, 0, :]
    for j in range(1, a.shape[-1]):
        out = out + a[..., :, j, None] * b[..., None, j, :]
    return out


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
