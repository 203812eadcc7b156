"""Private input handling shared by the averages and the smoother.

Bad input (DESIGN.md §5, issue 4): an empty set, a wrong rank or an even kernel is a shape
error and always raises ``ValueError``. Negative or non-finite weights, or weights that sum
to zero, raise ``ValueError`` when the weights are concrete; under ``jit`` (traced weights)
the affected averages are NaN in every component, and the computation itself runs on
harmless stand-in weights so that gradients stay finite (a double-where on the weights).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import lie


def split_group(x, name: str = "R"):
    """(wxyz (*b, 4), translation (*b, 3) or None, is_se3) of an `SO3` or `SE3`."""
    if isinstance(x, lie.SE3):
        return x.rotation.wxyz, x.translation, True
    if isinstance(x, lie.SO3):
        return x.wxyz, None, False
    raise ValueError(f"`{name}` must be a lie.SO3 or lie.SE3, got {type(x).__name__}")


def build_group(q, t, is_se3: bool):
    """Inverse of `split_group`."""
    if is_se3:
        return lie.SE3(lie.SO3(q), t)
    return lie.SO3(q)


def is_concrete(x) -> bool:
    """True when `x` holds values now (not a tracer inside jit / vmap / grad)."""
    return not isinstance(x, jax.core.Tracer)


def prepare_weights(weights, batch_shape: tuple[int, ...], dtype, name: str = "weights"):
    """Checks the weights of a set of batch shape (*b, N) (eagerly, before any jit).

    Returns:
        `w` of shape (*b, N) in `dtype` (ones when `weights` is None). Concrete bad
        values raise here; traced ones are masked later by `mask_bad_weights`.
    """
    if len(batch_shape) == 0:
        raise ValueError(
            "an average needs a set: the input has batch shape () but the average reduces "
            "over the last batch axis"
        )
    if batch_shape[-1] == 0:
        raise ValueError(f"cannot average an empty set (batch shape {batch_shape})")
    if weights is None:
        return jnp.ones(batch_shape, dtype)
    w = jnp.asarray(weights)
    if w.dtype.kind not in "biuf":
        raise ValueError(f"`{name}` must be real, got dtype {w.dtype}")
    w = w.astype(dtype)
    if tuple(w.shape) != tuple(batch_shape):
        if w.ndim > len(batch_shape):
            raise ValueError(
                f"`{name}` has shape {tuple(w.shape)}, the rotations have batch shape {batch_shape}"
            )
        try:
            w = jnp.broadcast_to(w, batch_shape)
        except ValueError:
            raise ValueError(
                f"`{name}` has shape {tuple(w.shape)}, which does not broadcast to the "
                f"batch shape {batch_shape} of the rotations"
            ) from None
    if is_concrete(weights):
        # Checked on the input itself: under an outer jit even jnp ops on constants trace.
        wn = np.broadcast_to(np.asarray(weights, np.float64), batch_shape)
        if not np.all(np.isfinite(wn)):
            raise ValueError(f"`{name}` must be finite")
        if np.any(wn < 0):
            raise ValueError(f"`{name}` must be non-negative")
        if np.any(wn.sum(axis=-1) <= 0):
            raise ValueError(f"`{name}` must not sum to zero over the averaged axis")
    return w


def mask_bad_weights(w):
    """(w_safe, bad) for weights (*b, N): rows with a negative or non-finite weight, or
    summing to zero, are flagged in `bad` (*b,) and replaced by ones in `w_safe`."""
    bad = jnp.any(w < 0, axis=-1) | jnp.any(~jnp.isfinite(w), axis=-1)
    bad = bad | ~(jnp.sum(w, axis=-1) > 0)
    return jnp.where(bad[..., None], jnp.ones_like(w), w), bad


def nan_where(bad, x):
    """x with NaN in every component of the rows where `bad` (*b,) is True; x (*b, d)."""
    return jnp.where(bad[..., None], jnp.full_like(x, jnp.nan), x)
