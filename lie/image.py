"""Bilinear resampling of images through sampling maps, batched over frames.

The map convention is OpenCV `remap`'s: ``maps[..., y, x, :] = (source column, source
row)``, pixel centres at integers, so output pixel (x, y) takes the source's value at
(maps[y, x, 0], maps[y, x, 1]) by bilinear interpolation of its four neighbours. An output
pixel is *valid* when its source point lies in [0, W_in − 1] × [0, H_in − 1] (both ends
included; a non-finite map entry is invalid) and invalid pixels get `fill`. uint8 images
give uint8 results rounded to nearest (halves up, as OpenCV rounds); float images give
results of the same float dtype, and are differentiable with respect to the image and the
maps (the weights are; the integer neighbour indices are piecewise constant).

How it is computed (one compiled program per shape): the four integer neighbour indices
and the four weights are computed once per output pixel; uint8 pixels of two to four
channels are packed into one 32-bit word, so each neighbour is one scalar gather from a
flat array of words (XLA's CPU gather of scalars is several times faster than a gather of
rows), and the blended channels go back into one word per pixel; other images gather
from the flat array of values. uint8 is blended in float32, floats in their own dtype
(at least float32). docs/video.md states the conventions;
``examples/benchmarks/video_speed.py`` measures the speed against OpenCV's `remap`.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import arrays
from ._numerics import materialize
from .compilation import kernel

Array = jax.Array

__all__ = ["remap", "remap_chunks", "remap_in_chunks"]

#: The largest flat index into one image (int32 indices; frames are resampled one by one).
_MAX_INDEX = 2**31 - 1


def _layout(
    images: Any, maps: Any, channels: bool | None
) -> tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...], bool]:
    """Checks dtypes and shapes at trace time; returns (image batch, map batch,
    broadcast batch, whether `images` has a channel axis)."""
    dt = np.dtype(images.dtype)
    if not (dt == np.uint8 or dt.kind == "f"):
        raise ValueError(
            f"`images` must be uint8 or floating, got {dt} with shape {tuple(images.shape)}"
        )
    mt = np.dtype(maps.dtype)
    if mt.kind != "f":
        raise ValueError(f"`maps` must be floating, got {mt} with shape {tuple(maps.shape)}")
    if maps.ndim < 3 or maps.shape[-1] != 2:
        raise ValueError(
            f"`maps` must have shape (..., H_out, W_out, 2), got shape {tuple(maps.shape)}"
        )
    if channels is None:
        channels = images.ndim >= 3 and images.shape[-1] <= 4
    spatial = 3 if channels else 2
    if images.ndim < spatial:
        want = "(..., H_in, W_in, C)" if channels else "(..., H_in, W_in)"
        raise ValueError(f"`images` must have shape {want}, got shape {tuple(images.shape)}")
    if any(d == 0 for d in images.shape[images.ndim - spatial :]):
        raise ValueError(f"`images` must not be empty, got shape {tuple(images.shape)}")
    image_batch = tuple(images.shape[: images.ndim - spatial])
    map_batch = tuple(maps.shape[:-3])
    batch = arrays.broadcast_batch("images", image_batch, "maps", map_batch)
    return image_batch, map_batch, batch, bool(channels)


def _fill_value(fill: Any, dtype: Any, channels: int) -> Any:
    """`fill` as an array of `dtype` of shape (channels,) (numpy when concrete, so that
    no device operation runs before the kernel); concrete fills are checked to be
    representable in `dtype`."""
    if np.ndim(fill) > 1 or (np.ndim(fill) == 1 and np.shape(fill)[0] not in (1, channels)):
        raise ValueError(
            f"`fill` must be a scalar or have shape ({channels},), got shape {np.shape(fill)}"
        )
    if not arrays.is_concrete(fill):
        return jnp.broadcast_to(jnp.asarray(fill).astype(dtype), (channels,))
    f = np.asarray(fill)
    if f.dtype.kind not in "biuf" or (
        np.dtype(dtype) == np.uint8
        and not (np.all(f >= 0) & np.all(f <= 255) & np.all(f == np.round(f)))
    ):
        raise ValueError(f"`fill` must be representable in {np.dtype(dtype)}, got {f!r}")
    return np.broadcast_to(f.astype(dtype), (channels,))


def _neighbours(maps: Array, height: int, width: int):
    """Valid mask, flat index of the top-left neighbour (int32) and the four weights
    (w00, w01, w10, w11) of every output pixel, for an H_in × W_in source."""
    x, y = maps[..., 0], maps[..., 1]
    valid = (x >= 0) & (x <= width - 1) & (y >= 0) & (y <= height - 1)
    zero = jnp.zeros_like(x)
    x = jnp.where(valid, x, zero)
    y = jnp.where(valid, y, zero)
    x0 = jnp.minimum(jnp.floor(x), max(width - 2, 0))
    y0 = jnp.minimum(jnp.floor(y), max(height - 2, 0))
    ax, ay = x - x0, y - y0
    bx, by = 1 - ax, 1 - ay
    weights = (bx * by, ax * by, bx * ay, ax * ay)
    index = y0.astype(jnp.int32) * width + x0.astype(jnp.int32)
    return valid, index, weights


def _blend(weights: tuple[Array, ...], values: list[Array]) -> Array:
    """w00 p00 + w01 p01 + w10 p10 + w11 p11 (exact at integer positions: weights 1, 0)."""
    return (
        weights[0] * values[0]
        + weights[1] * values[1]
        + weights[2] * values[2]
        + weights[3] * values[3]
    )


def _pack(images: Array, channels: int) -> Array:
    """uint8 (..., C) with C ≤ 4 → uint32 (...) holding channel c in bits 8c … 8c + 7."""
    words = images[..., 0].astype(jnp.uint32)
    for c in range(1, channels):
        words = words | (images[..., c].astype(jnp.uint32) << (8 * c))
    return words


def _frame(image: Array, maps: Array, fill: Array) -> tuple[Array, Array]:
    """One output frame: image (H, W, C), maps (H_out, W_out, 2), fill (C,) →
    (out (H_out, W_out, C), valid (H_out, W_out))."""
    height, width, n_channels = image.shape
    # computed once: maps made in the same program (a homography per pixel) would
    # otherwise be recomputed inside each gather and each channel (7× slower on the CPU)
    maps = materialize(maps)
    valid, index, weights = _neighbours(maps, height, width)
    step_x = 1 if width > 1 else 0
    step_y = width if height > 1 else 0
    corners = (index, index + step_x, index + step_y, index + step_x + step_y)
    integer = image.dtype == jnp.uint8
    blend = jnp.float32 if integer else jnp.promote_types(image.dtype, jnp.float32)
    weights = tuple(w.astype(blend) for w in weights)

    def gather(flat: Array, i: Array) -> Array:
        return flat.at[i].get(mode="promise_in_bounds", unique_indices=False)

    if integer and 1 < n_channels <= 4:
        words = _pack(image, n_channels).reshape(-1)
        if maps.size:
            # words // 1 with a divisor XLA cannot fold: XLA does not copy a division into
            # its consumers, so the words are packed once instead of inside each of the
            # four gathers (lie._numerics.materialize does the same for floats).
            words = words // (jnp.isnan(maps[0, 0, 0]).astype(jnp.uint32) + 1)
        samples = [gather(words, i) for i in corners]
        word = jnp.zeros(samples[0].shape, jnp.uint32)
        for c in range(n_channels):
            parts = [((s >> (8 * c)) & 255).astype(blend) for s in samples]
            level = jnp.floor(_blend(weights, parts) + 0.5).astype(jnp.uint32)
            word = word | (level << (8 * c))
        word = jnp.where(valid, word, _pack(fill, n_channels))
        # One word per pixel, split into its bytes by a bitcast, rather than each channel
        # blended into a byte of its own: XLA's CPU code for the per-channel form
        # recomputes the weights per byte (BENCHMARKS.md, "Video warping"). Byte c is
        # bits 8c … 8c + 7 on the little-endian machines XLA runs on; the tests check the
        # channel order.
        out = jax.lax.bitcast_convert_type(word, jnp.uint8)[..., :n_channels]
    else:
        flat = image.reshape(-1)
        if n_channels == 1:  # one scalar gather per neighbour, no packing
            samples = [gather(flat, i)[..., None].astype(blend) for i in corners]
        else:
            lane = jnp.arange(n_channels, dtype=jnp.int32).reshape(1, 1, n_channels)
            samples = [
                gather(flat, i[..., None] * n_channels + lane).astype(blend) for i in corners
            ]
        out = _blend(tuple(w[..., None] for w in weights), samples)
        if integer:
            out = jnp.floor(out + 0.5)
        out = jnp.where(valid[..., None], out.astype(image.dtype), jnp.reshape(fill, (1, 1, -1)))
    return out, valid


@kernel(static_argnames=("has_channels", "batch", "image_index"))
def _remap(
    images: Array,
    maps: Array,
    fill: Array,
    *,
    has_channels: bool,
    batch: tuple[int, ...],
    image_index: tuple[int, ...],
):
    """The compiled body: images (*ibatch, H, W[, C]), maps (*mbatch, H_out, W_out, 2),
    batch = broadcast(ibatch, mbatch); image_index: for each of the prod(batch) outputs
    (flattened), the flat index of the image it samples (static). Frames are resampled
    one after the other (a loop in the program): each frame's intermediates stay small
    enough for the CPU's caches (a batch of 8 frames at once took twice the time per
    frame)."""
    spatial = images.shape[images.ndim - (3 if has_channels else 2) :]
    height, width = spatial[:2]
    n_channels = spatial[2] if has_channels else 1
    out_h, out_w = maps.shape[-3:-1]
    n_out = len(image_index)
    images = images.reshape(-1, height, width, n_channels)
    maps = jnp.broadcast_to(maps, (*batch, out_h, out_w, 2)).reshape(n_out, out_h, out_w, 2)
    fill = jnp.asarray(fill)
    if n_out == 1:
        out, valid = _frame(images[image_index[0]], maps[0], fill)
        out, valid = out[None], valid[None]
    elif image_index == tuple(range(n_out)) and images.shape[0] == n_out:
        out, valid = jax.lax.map(lambda xs: _frame(xs[0], xs[1], fill), (images, maps))
    else:
        which = jnp.asarray(np.asarray(image_index, np.int32))
        out, valid = jax.lax.map(lambda xs: _frame(images[xs[0]], xs[1], fill), (which, maps))
    out = out.reshape(*batch, out_h, out_w, *((n_channels,) if has_channels else ()))
    return out, valid.reshape(*batch, out_h, out_w)


def remap(
    images: Any, maps: Any, *, fill: Any = 0, channels: bool | None = None
) -> tuple[Array, Array]:
    """Bilinear resampling of images through sampling maps (OpenCV `remap`'s convention).

    Arguments:
        images: (*ibatch, H_in, W_in, C) or (*ibatch, H_in, W_in), uint8 or floating.
        maps: (*mbatch, H_out, W_out, 2), floating: ``maps[..., y, x, :]`` = (source
            column, source row) of output pixel (x, y), pixel centres at integers. The
            batch shapes broadcast (one map for many frames, many maps for one frame).
        fill: the value of invalid output pixels: a scalar or one value per channel (C,);
            for uint8 images an integer in [0, 255].
        channels: whether the last axis of `images` is a channel axis. By default it is
            when `images` has at least 3 axes and its last axis has at most 4 entries;
            pass True or False to say so for other shapes.

    Returns:
        (out, valid): out (*batch, H_out, W_out, C) (or without C, as `images`) of the
        images' dtype (uint8 rounded to nearest, halves up); valid (*batch, H_out, W_out)
        bool, True where the source point lies in [0, W_in − 1] × [0, H_in − 1] (a
        non-finite map entry is invalid). *batch = broadcast(ibatch, mbatch).

    Raises:
        ValueError: at trace time for a dtype or shape of `images`, `maps` or `fill` that
            does not fit (naming it), batches that do not broadcast, and images of more
            than 2**31 - 1 elements each.
    """
    if not (hasattr(images, "shape") and hasattr(images, "dtype")):
        images = np.asarray(images)
    if not (hasattr(maps, "shape") and hasattr(maps, "dtype")):
        maps = np.asarray(maps)
    image_batch, _, batch, has_channels = _layout(images, maps, channels)
    spatial = images.shape[len(image_batch) :]
    n_images = int(np.prod(image_batch, dtype=np.int64))
    if int(np.prod(spatial, dtype=np.int64)) > _MAX_INDEX:
        raise ValueError(
            f"`images` of shape {tuple(images.shape)}: one image has more than 2**31 - 1 "
            f"elements (32-bit indices)"
        )
    n_channels = spatial[2] if has_channels else 1
    fill_value = _fill_value(fill, images.dtype, n_channels)
    image_index = tuple(
        int(i) for i in np.broadcast_to(np.arange(n_images).reshape(image_batch), batch).reshape(-1)
    )
    return _remap(
        jnp.asarray(images),
        jnp.asarray(maps),
        fill_value,
        has_channels=has_channels,
        batch=batch,
        image_index=image_index,
    )


def remap_chunks(
    images: Any, maps: Any, *, chunk: int, fill: Any = 0, channels: bool | None = None
) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """`remap` of a long video a few frames at a time: yields each piece as it is done,
    so that neither the device nor the host holds more than one piece of the output
    (write each piece to disk, then drop it).

    The first axis of the broadcast batch (the frames) is cut into pieces of `chunk`
    frames; each piece is moved to the device, resampled by one compiled program (the
    last piece is padded to `chunk` frames, so every piece reuses it) and copied back to
    the host. `images` and `maps` may be numpy arrays or memory maps on the host; either
    may lack the frame axis (or have it of size 1), and is then shared by every frame.

    Arguments:
        images: (F, *rest, H_in, W_in[, C]) or broadcasting to it, as for `remap`.
        maps: (F, *rest, H_out, W_out, 2) or broadcasting to it.
        chunk: frames per piece (a positive int).
        fill, channels: as for `remap`.

    Yields:
        (start, out, valid): the first frame's index and numpy arrays of frames
        start … start + n − 1 (n ≤ chunk), equal to those of ``remap(images, maps, ...)``.
    """
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk <= 0:
        raise ValueError(f"`chunk` must be a positive int, got {chunk!r}")
    chunk = int(chunk)
    if not (hasattr(images, "shape") and hasattr(images, "dtype")):
        images = np.asarray(images)
    if not (hasattr(maps, "shape") and hasattr(maps, "dtype")):
        maps = np.asarray(maps)
    image_batch, map_batch, batch, has_channels = _layout(images, maps, channels)
    if not batch:
        raise ValueError("`images` and `maps` have no batch axis to cut into chunks: use remap")
    return _pieces(images, maps, image_batch, map_batch, batch, chunk, fill, has_channels)


def _pieces(images, maps, image_batch, map_batch, batch, chunk, fill, has_channels):
    """The generator of `remap_chunks` (its arguments are checked before the first piece)."""

    def piece(x: Any, own_batch: tuple[int, ...], start: int, stop: int) -> Any:
        if len(own_batch) < len(batch) or own_batch[0] == 1:
            return x  # shared by every frame
        part = np.asarray(x[start:stop])
        if stop - start < chunk:  # pad to one program's size with the last frame
            part = np.concatenate([part, np.repeat(part[-1:], chunk - (stop - start), axis=0)])
        return part

    for start in range(0, batch[0], chunk):
        stop = min(start + chunk, batch[0])
        im = piece(images, image_batch, start, stop)
        mp = piece(maps, map_batch, start, stop)
        out, valid = remap(im, mp, fill=fill, channels=has_channels)
        yield start, np.asarray(out)[: stop - start], np.asarray(valid)[: stop - start]


def remap_in_chunks(
    images: Any, maps: Any, *, chunk: int, fill: Any = 0, channels: bool | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """`remap` of a long video `chunk` frames at a time, with bounded device memory:
    `remap_chunks`'s pieces joined into host arrays.

    Arguments:
        images: (F, *rest, H_in, W_in[, C]) or broadcasting to it, as for `remap`.
        maps: (F, *rest, H_out, W_out, 2) or broadcasting to it.
        chunk: frames per piece (a positive int).
        fill, channels: as for `remap`.

    Returns:
        (out, valid) as numpy arrays, equal to ``remap(images, maps, ...)``.
    """
    pieces = list(remap_chunks(images, maps, chunk=chunk, fill=fill, channels=channels))
    return np.concatenate([p[1] for p in pieces]), np.concatenate([p[2] for p in pieces])


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
