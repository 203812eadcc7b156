"""Static pinhole-camera geometry: intrinsics, projection, rotation homographies.

Conventions (docs/video.md): camera axes x right, y down, z forward (OpenCV); rotations
are camera → world, ``R(t)``, as everywhere in the library; pixels are (u, v) =
(column, row) with pixel centres at integers, so the image spans [−0.5, W − 0.5] ×
[−0.5, H − 0.5] and the centre of the top-left pixel is (0, 0). The intrinsic matrix is
K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]; a world direction d is seen at
x ~ K R(t)ᵀ d, so the pixel map from a camera at rotation R_from to one at R_to is the
homography H = K_to R_toᵀ R_from K⁻¹ (`rotation_homography`).

`PinholeCamera` is an `equinox.Module`: its five intrinsics are arrays (differentiable,
float32 or float64, optionally with leading batch axes that broadcast together) and its
image size is static. Every function here works under `jit`, `vmap` and `grad`.

Bad input: a non-positive or non-integer `width`/`height`, a non-finite or non-positive
concrete focal length, or a `K` that is not upper triangular with K[2, 2] = 1 raise a
`ValueError` naming the argument; under `jit` a bad focal length gives NaN in the results
of that camera only. Points with z ≤ 0 (behind the camera) project to NaN, and so do
homography images with a non-positive third coordinate.
"""

from __future__ import annotations

import operator
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import arrays
from .compilation import kernel
from .so3 import SO3

Array = jax.Array

__all__ = ["PinholeCamera", "apply_homography", "rotation_homography"]

_INTRINSICS = ("fx", "fy", "cx", "cy", "skew")


def _size(value: Any, name: str) -> int:
    """A positive Python int from `value` (an int, or a float/array holding one)."""
    if isinstance(value, bool) or isinstance(value, jax.core.Tracer):
        raise ValueError(f"`{name}` must be a positive integer (static), got {value!r}")
    try:
        as_int = operator.index(value)
    except TypeError:
        try:
            f = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"`{name}` must be a positive integer, got {value!r}") from None
        if not f.is_integer():
            raise ValueError(f"`{name}` must be a positive integer, got {value!r}") from None
        as_int = int(f)
    if as_int <= 0:
        raise ValueError(f"`{name}` must be a positive integer, got {value!r}")
    return int(as_int)


def _positive_or_nan(x: Array) -> Array:
    """`x` where it is > 0, NaN elsewhere (the traced counterpart of a refusal)."""
    return jnp.where(x > 0, x, jnp.nan)


class PinholeCamera(eqx.Module):
    """A pinhole camera: K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]] and an image size.

    Arguments:
        fx, fy: focal lengths in pixels, > 0; scalars or arrays of batch shape (*batch,).
        cx, cy: the principal point in pixels (pixel centres at integers).
        skew: K[0, 1] (0 for square pixel axes).
        width, height: the image size in pixels (static positive ints).

    The five intrinsics are broadcast to one batch shape and one float dtype (integer
    input becomes the default float). Concrete intrinsics are checked: non-finite
    values and non-positive focal lengths raise `ValueError` naming the argument.
    """

    fx: Array
    fy: Array
    cx: Array
    cy: Array
    skew: Array
    width: int = eqx.field(static=True)
    height: int = eqx.field(static=True)

    def __init__(
        self, fx: Any, fy: Any, cx: Any, cy: Any, skew: Any = 0.0, *, width: Any, height: Any
    ):
        given = (fx, fy, cx, cy, skew)
        values = [arrays.as_float_array(v, n) for v, n in zip(given, _INTRINSICS, strict=True)]
        shape: tuple[int, ...] = ()
        for v, n in zip(values, _INTRINSICS, strict=True):
            shape = arrays.broadcast_batch("intrinsics", shape, n, v.shape)
        # Python numbers take the dtype of the array arguments (as in jax's weak typing).
        typed = [v for v, g in zip(values, given, strict=True) if hasattr(g, "dtype")]
        dtype = jnp.result_type(*typed) if typed else arrays.default_float()
        if not jnp.issubdtype(dtype, jnp.floating):
            dtype = arrays.default_float()
        values = [jnp.broadcast_to(v.astype(dtype), shape) for v in values]
        for v, n in zip(values, _INTRINSICS, strict=True):
            if arrays.is_concrete(v):
                a = np.asarray(v)
                bad = ~np.isfinite(a) | ((a <= 0) if n in ("fx", "fy") else False)
                hit = arrays.first_true(bad, shape)
                if hit is not None:
                    what = "must be finite and > 0" if n in ("fx", "fy") else "must be finite"
                    raise ValueError(
                        f"`{n}` {what}, got {a.reshape(-1)[hit[0]]!r} at index {hit[1]}"
                    )
        self.fx, self.fy, self.cx, self.cy, self.skew = values
        self.width = _size(width, "width")
        self.height = _size(height, "height")

    @classmethod
    def from_matrix(cls, K: Any, *, width: Any, height: Any) -> PinholeCamera:
        """The camera of an intrinsic matrix.

        Arguments:
            K: (*batch, 3, 3), upper triangular with K[2, 2] = 1 (checked when concrete,
                to a relative tolerance of 1e-6 of the largest entry; under `jit` a
                violating matrix gives a camera whose results are NaN).
            width, height: the image size (static positive ints).

        Returns:
            A `PinholeCamera` of batch shape (*batch,).
        """
        K = arrays.as_float_array(K, "K", (3, 3))
        lower = jnp.stack([K[..., 1, 0], K[..., 2, 0], K[..., 2, 1], K[..., 2, 2] - 1], axis=-1)
        scale = jnp.maximum(1.0, jnp.max(jnp.abs(K), axis=(-2, -1)))
        bad = jnp.any(jnp.abs(lower) > 1e-6 * scale[..., None], axis=-1)
        if arrays.is_concrete(K):
            hit = arrays.first_true(np.asarray(bad), K.shape[:-2])
            if hit is not None:
                m = np.asarray(K).reshape(-1, 3, 3)[hit[0]]
                raise ValueError(
                    "`K` must be upper triangular with K[2, 2] = 1 ([[fx, skew, cx], "
                    f"[0, fy, cy], [0, 0, 1]]), got {m.tolist()} at index {hit[1]}"
                )
            fx, fy = K[..., 0, 0], K[..., 1, 1]
        else:
            fx = jnp.where(bad, jnp.nan, K[..., 0, 0])
            fy = jnp.where(bad, jnp.nan, K[..., 1, 1])
        return cls(fx, fy, K[..., 0, 2], K[..., 1, 2], K[..., 0, 1], width=width, height=height)

    # ---- properties ---------------------------------------------------------------------
    @property
    def batch_shape(self) -> tuple[int, ...]:
        """The batch shape of the intrinsics."""
        return tuple(self.fx.shape)

    @property
    def dtype(self) -> Any:
        """The float dtype of the intrinsics."""
        return self.fx.dtype

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.width, self.height

    def _k(self) -> tuple[Array, Array, Array, Array, Array]:
        """fx, fy (NaN where not > 0, for traced cameras), cx, cy, skew."""
        return _positive_or_nan(self.fx), _positive_or_nan(self.fy), self.cx, self.cy, self.skew

    # ---- matrices -----------------------------------------------------------------------
    def matrix(self) -> Array:
        """K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]], shape (*batch, 3, 3)."""
        return _matrix(self)

    def inverse_matrix(self) -> Array:
        """K⁻¹ in closed form, shape (*batch, 3, 3):
        [[1/fx, −s/(fx fy), (s cy − cx fy)/(fx fy)], [0, 1/fy, −cy/fy], [0, 0, 1]]."""
        return _inverse_matrix(self)

    # ---- projection ---------------------------------------------------------------------
    def project(self, points: Any) -> Array:
        """Pixels of camera-frame points or directions.

        Arguments:
            points: (*pbatch, 3) in the camera's axes (x right, y down, z forward); the
                batch broadcasts against the camera's.

        Returns:
            (*broadcast(batch, pbatch), 2) pixels (u, v) = K (x/z, y/z, 1); NaN where
            z ≤ 0 (behind the camera) or non-finite. Gradients are finite wherever z > 0.
        """
        p = arrays.as_float_array(points, "points", (3,))
        arrays.broadcast_batch("camera", self.batch_shape, "points", p.shape[:-1])
        return _project(self, p)

    def backproject(self, uv: Any) -> Array:
        """Rays through pixels.

        Arguments:
            uv: (*pbatch, 2) pixels (u, v); the batch broadcasts against the camera's.

        Returns:
            (*broadcast(batch, pbatch), 3) rays K⁻¹ (u, v, 1) in the camera's axes, z = 1.
        """
        uv = arrays.as_float_array(uv, "uv", (2,))
        arrays.broadcast_batch("camera", self.batch_shape, "uv", uv.shape[:-1])
        return _backproject(self, uv)

    def pixel_grid(self, dtype: Any = None) -> Array:
        """Every pixel centre: shape (height, width, 2) with grid[v, u] = (u, v).

        Arguments:
            dtype: the float dtype (default: the camera's).
        """
        dt = self.dtype if dtype is None else jnp.dtype(dtype)
        return _pixel_grid(width=self.width, height=self.height, dtype=np.dtype(dt).name)

    def zoomed(self, zoom: Any) -> PinholeCamera:
        """The camera with fx, fy and skew × `zoom` about the same principal point and of
        the same size: a centred crop of 1/zoom of the image shown at full size.

        Arguments:
            zoom: > 0, a scalar or an array broadcasting against the batch (*batch,).
                Concrete values ≤ 0 raise `ValueError` naming `zoom`; traced ones give
                NaN focal lengths.
        """
        z = arrays.as_float_array(zoom, "zoom")
        if arrays.is_concrete(z):
            hit = arrays.first_true(~(np.asarray(z) > 0) | ~np.isfinite(np.asarray(z)), z.shape)
            if hit is not None:
                raise ValueError(
                    f"`zoom` must be finite and > 0, got {np.asarray(z).reshape(-1)[hit[0]]!r}"
                )
        else:
            z = _positive_or_nan(z)
        shape = arrays.broadcast_batch("camera", self.batch_shape, "zoom", z.shape)
        z = jnp.broadcast_to(z, shape)
        fx, fy, cx, cy, s = (
            jnp.broadcast_to(k, shape) for k in (self.fx, self.fy, self.cx, self.cy, self.skew)
        )
        return PinholeCamera(fx * z, fy * z, cx, cy, s * z, width=self.width, height=self.height)

    def check_image(self, images: Any, name: str = "images") -> Any:
        """Checks that images (*batch, height, width) or (*batch, height, width, C) match
        the camera's size (a shape check at trace time).

        Returns:
            `images`, unchanged.

        Raises:
            ValueError: naming `name` when the size differs from (height, width).
        """
        shape = tuple(np.shape(images))
        ok = (len(shape) >= 2 and shape[-2:] == (self.height, self.width)) or (
            len(shape) >= 3 and shape[-3:-1] == (self.height, self.width)
        )
        if not ok:
            raise ValueError(
                f"`{name}` of shape {shape} does not match the camera's image size "
                f"(height {self.height}, width {self.width}): expected (..., {self.height}, "
                f"{self.width}) or (..., {self.height}, {self.width}, C)"
            )
        return images


# ---- the compiled bodies (one program per call; inside a caller's jit they inline) -----


@kernel
def _matrix(camera: PinholeCamera) -> Array:
    fx, fy, cx, cy, s = camera._k()
    zero, one = jnp.zeros_like(fx), jnp.ones_like(fx)
    rows = [jnp.stack(r, axis=-1) for r in ((fx, s, cx), (zero, fy, cy), (zero, zero, one))]
    return jnp.stack(rows, axis=-2)


@kernel
def _inverse_matrix(camera: PinholeCamera) -> Array:
    fx, fy, cx, cy, s = camera._k()
    zero, one = jnp.zeros_like(fx), jnp.ones_like(fx)
    fxfy = fx * fy
    rows = (
        (1 / fx, -s / fxfy, (s * cy - cx * fy) / fxfy),
        (zero, 1 / fy, -cy / fy),
        (zero, zero, one),
    )
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


@kernel(static_argnames=("width", "height", "dtype"))
def _pixel_grid(*, width: int, height: int, dtype: str) -> Array:
    u = jax.lax.broadcasted_iota(dtype, (height, width, 1), 1)
    v = jax.lax.broadcasted_iota(dtype, (height, width, 1), 0)
    return jnp.concatenate([u, v], axis=-1)


def _broadcast_intrinsics(camera: PinholeCamera, points: Array) -> tuple[Array, tuple[Array, ...]]:
    shape = tuple(np.broadcast_shapes(camera.batch_shape, points.shape[:-1]))
    points = jnp.broadcast_to(points, (*shape, points.shape[-1]))
    return points, tuple(jnp.broadcast_to(k, shape) for k in camera._k())


@kernel
def _project(camera: PinholeCamera, p: Array) -> Array:
    p, (fx, fy, cx, cy, s) = _broadcast_intrinsics(camera, p)
    z = p[..., 2]
    front = z > 0
    z_safe = jnp.where(front, z, jnp.ones_like(z))
    x, y = p[..., 0] / z_safe, p[..., 1] / z_safe
    u = fx * x + s * y + cx
    v = fy * y + cy
    return jnp.where(front[..., None], jnp.stack([u, v], axis=-1), jnp.nan)


@kernel
def _backproject(camera: PinholeCamera, uv: Array) -> Array:
    uv, (fx, fy, cx, cy, s) = _broadcast_intrinsics(camera, uv)
    y = (uv[..., 1] - cy) / fy
    x = (uv[..., 0] - cx - s * y) / fx
    return jnp.stack([x, y, jnp.ones_like(x)], axis=-1)


def _rotation_matrix(R: Any, name: str) -> Array:
    if not isinstance(R, SO3):
        raise TypeError(f"`{name}` must be a lie.SO3, got {type(R).__name__}")
    return R.as_matrix()


def rotation_homography(
    R_from: SO3, R_to: SO3, camera: PinholeCamera, camera_to: PinholeCamera | None = None
) -> Array:
    """The pixel map between two rotated cameras at one centre:
    H = K_to R_toᵀ R_from K⁻¹ (x_to ~ H x_from).

    Arguments:
        R_from, R_to: `lie.SO3` camera → world rotations, batch shapes broadcasting.
        camera: the source camera (K); batch broadcasts with the rotations.
        camera_to: the target camera (default: `camera`).

    Returns:
        (*batch, 3, 3) homographies; use `apply_homography` on pixels.
    """
    if not isinstance(camera, PinholeCamera):
        raise TypeError(f"`camera` must be a PinholeCamera, got {type(camera).__name__}")
    if camera_to is None:
        camera_to = camera
    elif not isinstance(camera_to, PinholeCamera):
        raise TypeError(f"`camera_to` must be a PinholeCamera, got {type(camera_to).__name__}")
    _rotation_matrix(R_from, "R_from")
    _rotation_matrix(R_to, "R_to")
    shape = arrays.broadcast_batch("R_from", R_from.batch_shape, "R_to", R_to.batch_shape)
    shape = arrays.broadcast_batch("rotations", shape, "camera", camera.batch_shape)
    arrays.broadcast_batch("rotations and camera", shape, "camera_to", camera_to.batch_shape)
    return _rotation_homography(R_from, R_to, camera, camera_to)


@kernel
def _rotation_homography(
    R_from: SO3, R_to: SO3, camera: PinholeCamera, camera_to: PinholeCamera
) -> Array:
    relative = (R_to.inverse() @ R_from).as_matrix()
    shape = tuple(
        np.broadcast_shapes(relative.shape[:-2], camera.batch_shape, camera_to.batch_shape)
    )

    def full(m: Array) -> Array:
        return jnp.broadcast_to(m, (*shape, 3, 3))

    k_inv, k_to = full(_inverse_matrix(camera)), full(_matrix(camera_to))
    return arrays.matmul(k_to, arrays.matmul(full(relative), k_inv))


def apply_homography(H: Any, uv: Any) -> Array:
    """Pixels mapped by homographies: (u', v') = (h₁·x / h₃·x, h₂·x / h₃·x), x = (u, v, 1).

    Arguments:
        H: (*hbatch, 3, 3).
        uv: (*pbatch, 2); batches broadcast.

    Returns:
        (*broadcast(hbatch, pbatch), 2); NaN where h₃·x ≤ 0 (for a `rotation_homography`:
        the direction lies behind the target camera) or non-finite. The overall sign of
        `H` therefore matters: scale a homography so that its third coordinate is
        positive on the image.
    """
    H = arrays.as_float_array(H, "H", (3, 3))
    uv = arrays.as_float_array(uv, "uv", (2,))
    arrays.broadcast_batch("H", H.shape[:-2], "uv", uv.shape[:-1])
    return _apply_homography(H, uv)


@kernel
def _apply_homography(H: Array, uv: Array) -> Array:
    shape = tuple(np.broadcast_shapes(H.shape[:-2], uv.shape[:-1]))
    H, uv = jnp.broadcast_to(H, (*shape, 3, 3)), jnp.broadcast_to(uv, (*shape, 2))
    u, v = uv[..., 0], uv[..., 1]
    x = H[..., 0, 0] * u + H[..., 0, 1] * v + H[..., 0, 2]
    y = H[..., 1, 0] * u + H[..., 1, 1] * v + H[..., 1, 2]
    w = H[..., 2, 0] * u + H[..., 2, 1] * v + H[..., 2, 2]
    front = w > 0
    w_safe = jnp.where(front, w, jnp.ones_like(w))
    out = jnp.stack([x / w_safe, y / w_safe], axis=-1)
    return jnp.where(front[..., None], out, jnp.nan)


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
