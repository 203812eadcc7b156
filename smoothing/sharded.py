"""Smoothing very long trajectories: split along time across devices or into blocks.

`smooth_sharded` cuts the time axis into one piece per device, gives each piece a halo of
h = K // 2 samples from its neighbours (so every window sees exactly the samples it sees in
the unsplit sequence), smooths the piece with `smoothing.smooth` and drops the halo again.
The result equals ``smooth(trajectory, kernel, method=..., mode=...)`` to rounding.

- `smooth_sharded`: the time axis is sharded over one axis of a device mesh; the halos are
  exchanged between neighbouring devices with `jax.lax.ppermute` inside `jax.shard_map`.
  (Plain ``jax.jit(smooth)`` on a time-sharded input is also correct: XLA partitions the
  shifted slices itself. This function makes the communication explicit: two halo
  transfers of h samples per device, nothing else.)
- `smooth_blocked`: `smooth` with an explicit number of time samples per block (`smooth`
  itself works block by block in bounded memory; this alias is kept for compatibility).

`smooth_sharded` supports the edge modes ``"nearest"`` and ``"wrap"``: in ``"shrink"`` and
``"truncate"`` the weights depend on the distance to the ends of the whole sequence.
"""

from __future__ import annotations

from typing import Any, TypeVar

import jax
import jax.numpy as jnp
from jax.sharding import PartitionSpec as P
from jaxtyping import Array, ArrayLike, Float

import lie

from ._input import build_group, split_group
from .smooth import smooth

__all__ = ["smooth_blocked", "smooth_sharded"]

_MODES = ("nearest", "wrap")

G = TypeVar("G", bound=lie.Group)


def _check(trajectory, kernel, mode: str):
    if mode not in _MODES:
        raise ValueError(
            f"`mode` must be one of {_MODES} for split trajectories, got {mode!r} (in "
            "'shrink' and 'truncate' the weights depend on the distance to the ends)"
        )
    q, t, cls = split_group(trajectory, "trajectory")
    if q.ndim < 2:
        raise ValueError("`trajectory` needs a time axis (its last batch axis); got batch ()")
    k_len = jnp.shape(kernel)[0] if jnp.ndim(kernel) == 1 else None
    if k_len is None or k_len % 2 == 0:
        raise ValueError(f"`kernel` must be 1-D with an odd number of taps, got {kernel!r}")
    return q, t, cls, k_len // 2


def _smooth_piece(parts, kernel, h: int, method: str, kwargs):
    """Smooths one piece whose arrays (*b, h + L + h, d) carry h halo samples per side."""
    q, t = parts
    piece = lie.SO3(wxyz=q) if t is None else lie.SE3(lie.SO3(wxyz=q), t)
    out = smooth(piece, kernel, method=method, mode="nearest", **kwargs)
    qo, to, _ = split_group(out, "trajectory")
    length = q.shape[-2] - 2 * h

    def crop(x):
        return None if x is None else jax.lax.slice_in_dim(x, h, h + length, axis=-2)

    return crop(qo), crop(to)


def smooth_sharded(
    trajectory,
    kernel,
    mesh: jax.sharding.Mesh,
    axis_name: str,
    *,
    method: str = "quaternion",
    mode: str = "nearest",
    **kwargs,
):
    """Smooths a trajectory whose time axis is sharded over the mesh axis `axis_name`.

    Each device holds T / n consecutive samples (n = the size of that mesh axis), receives
    the h = K // 2 samples on either side of its block from its neighbours
    (`jax.lax.ppermute`; at the ends of the sequence the ``"nearest"`` or ``"wrap"`` edge
    samples), smooths its block and keeps it: the output is sharded like the input and
    never gathered on one device. Works inside and outside `jax.jit`.

    Arguments:
        trajectory: an `SO3` (or `SE3`) of batch shape (*b, T); T must be a multiple of n
            with T / n ≥ h. Leading batch axes are replicated over the mesh in the
            computation (only the time axis is split).
        kernel: the smoothing weights, shape (K,), K odd (as in `smooth`).
        mesh: the device mesh.
        axis_name: the mesh axis the time axis is split over.
        method: as in `smooth`.
        mode: ``"nearest"`` (default) or ``"wrap"``.
        **kwargs: passed on to `smooth` (for the geodesic and robust methods).

    Returns:
        An `SO3` (or `SE3`) of batch shape (*b, T), time-sharded over `axis_name`.

    Raises:
        ValueError: for an unsupported mode, a bad kernel, `mesh` not a mesh, an
            `axis_name` not of the mesh, T not a multiple of n, or blocks shorter than h.
    """
    q, t, cls, h = _check(trajectory, kernel, mode)
    if kwargs.get("return_info") or "block_size" in kwargs:
        raise ValueError("smooth_sharded takes neither `return_info` nor `block_size`")
    if not isinstance(mesh, (jax.sharding.Mesh, jax.sharding.AbstractMesh)):
        raise ValueError(f"`mesh` must be a jax.sharding.Mesh, got {type(mesh).__name__}")
    if axis_name not in mesh.axis_names:
        raise ValueError(
            f"`axis_name` {axis_name!r} is not an axis of the mesh (its axes are "
            f"{tuple(mesh.axis_names)})"
        )
    n = mesh.shape[axis_name]
    t_len = q.shape[-2]
    if t_len % n:
        raise ValueError(f"T = {t_len} is not a multiple of the mesh axis size {n}")
    if t_len // n < h:
        raise ValueError(f"blocks of {t_len // n} samples are shorter than the halo h = {h}")
    cyclic = mode == "wrap"
    to_next = [(i, i + 1) for i in range(n - 1)] + ([(n - 1, 0)] if cyclic else [])
    to_prev = [(i + 1, i) for i in range(n - 1)] + ([(0, n - 1)] if cyclic else [])

    def halo(x):
        """(*b, L, d) local block -> (*b, h + L + h, d) with the neighbours' samples."""
        if h == 0:
            return x
        length = x.shape[-2]
        tail = jax.lax.slice_in_dim(x, length - h, length, axis=-2)
        head = jax.lax.slice_in_dim(x, 0, h, axis=-2)
        if cyclic:
            if n == 1:
                return jnp.concatenate([tail, x, head], axis=-2)
            left = jax.lax.ppermute(tail, axis_name, to_next)  # the previous block's end
            right = jax.lax.ppermute(head, axis_name, to_prev)  # the next block's start
            return jnp.concatenate([left, x, right], axis=-2)
        # "nearest": the first and last devices repeat their end samples.
        first = jnp.repeat(jax.lax.slice_in_dim(x, 0, 1, axis=-2), h, axis=-2)
        last = jnp.repeat(jax.lax.slice_in_dim(x, length - 1, length, axis=-2), h, axis=-2)
        if n == 1:
            return jnp.concatenate([first, x, last], axis=-2)
        i = jax.lax.axis_index(axis_name)
        left = jnp.where(i == 0, first, jax.lax.ppermute(tail, axis_name, to_next))
        right = jnp.where(i == n - 1, last, jax.lax.ppermute(head, axis_name, to_prev))
        return jnp.concatenate([left, x, right], axis=-2)

    def local(q_blk, t_blk):
        parts = (halo(q_blk), None if t_blk is None else halo(t_blk))
        return _smooth_piece(parts, kernel, h, method, kwargs)

    spec = P(*([None] * (q.ndim - 2)), axis_name, None)
    sharding = jax.sharding.NamedSharding(mesh, spec)
    axis_type = dict(zip(mesh.axis_names, mesh.axis_types, strict=True))[axis_name]
    explicit = axis_type == jax.sharding.AxisType.Explicit

    def place(x):  # shard_map needs its inputs laid out as in_specs says
        if x is None:
            return None
        if explicit:
            return jax.sharding.reshard(x, sharding)
        return jax.lax.with_sharding_constraint(x, sharding)

    # Validation (lie.checks) runs here on the whole array, with global indices. Inside
    # shard_map it is switched off: a check failing on one device would leave the others
    # waiting at the next halo exchange.
    q = lie.checks.check_nonzero_quaternion(q, "trajectory")
    q, t = place(q), place(t)
    with lie.checks.validation(False):
        if t is None:
            rotations = jax.shard_map(
                lambda a: local(a, None)[0], mesh=mesh, in_specs=(spec,), out_specs=spec
            )
            return build_group(cls, rotations(q), None)
        poses = jax.shard_map(local, mesh=mesh, in_specs=(spec, spec), out_specs=(spec, spec))
        q_out, t_out = poses(q, t)
    return build_group(cls, q_out, t_out)


def smooth_blocked(
    trajectory: G,
    kernel: Float[ArrayLike, " K"],
    block_size: int = 1 << 16,
    *,
    method: str = "quaternion",
    mode: str = "nearest",
    **kwargs: Any,
) -> G | tuple[G, dict[str, Array]]:
    """`smooth` with an explicit block size: ``smooth(..., block_size=block_size)``.

    Kept for compatibility: `smooth` itself processes long trajectories block by block in
    bounded memory (see its notes); this alias only fixes the number B of time samples
    per block. Every method and edge mode is supported.

    Arguments:
        trajectory: an `SO3` (or `SE3`) of batch shape (*b, T).
        kernel: the smoothing weights, shape (K,), K odd (as in `smooth`).
        block_size: time samples per block B, an integer ≥ 1 (numpy integers accepted).
        method, mode: as in `smooth`.
        **kwargs: passed on to `smooth`.

    Returns:
        As `smooth`: an `SO3` (or `SE3`) of batch shape (*b, T).

    Raises:
        ValueError: as `smooth`, and for a block size that is not a positive integer.
    """
    return smooth(trajectory, kernel, method=method, mode=mode, block_size=block_size, **kwargs)


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
