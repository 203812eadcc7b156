"""A rolling-shutter camera on a continuous-time rotation: row times, projection with the
row found by Newton's method, per-row homographies and inverse sampling maps.

Conventions (docs/video.md): camera → world rotations R(t) (any SO3-valued spline of the
library, e.g. `splines.integrate_gyro`'s; or an SE3-valued one for moving cameras),
OpenCV camera axes, pixels (u, v) = (column, row) with centres at integers. Row v of the
H rows of frame n is read at

    t(n, v) = t_n + time_offset + r(v) · readout / H,   r(v) = v (``direction="down"``,
    the default: rows from v = 0 down) or H − 1 − v (``"up"``),

for any real v (the same formula continues beyond the image). A world direction d is
seen in frame n at the pixel x = π(K R(t(n, v))ᵀ d) whose row is v itself: the row is the
root of g(v) = v − row(π(K R(t(n, v))ᵀ d)).

- `RollingShutterCamera.project` finds that root by Newton's method from the middle row
  (g′ by a forward difference over 1e-3 rows (float64) or half a row (float32), from the
  same spline evaluation as g), until the update is below 1e-9 px (float64) or 1e-3 px
  (float32): 3–4 iterations at hand-shake rates. The derivatives of the result are the implicit
  function theorem's, dv = −∂g/∂θ / g′: the loop runs on values without gradients, and
  one Newton step at the root, differentiated, carries them (at the root it changes the
  value by the last residual only).
- `row_homographies` / `rectifying_homographies`: H_v = K_to R_toᵀ R(t(n, v)) K⁻¹ per row,
  from the rolling-shutter frame to a camera at one rotation R_to (a global-shutter
  camera at a reference time: rectification; or a virtual, stabilised camera).
- `inverse_map` (in `splines._inverse_map`): for every output pixel of a target camera
  (with a rotation per output row), the source pixel of a rolling-shutter frame that saw
  the same direction, the source row solved by iteration for all pixels at once.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

import lie
from lie.camera import PinholeCamera, rotation_homography

from ._base import AbstractSpline
from ._inverse_map import METHODS, MapInfo, maps_compiled
from ._row_solve import Projection, project_compiled

__all__ = [
    "DIRECTIONS",
    "METHODS",
    "READOUT_TOLERANCE",
    "MapInfo",
    "Projection",
    "RollingShutterCamera",
    "check_frame_times",
    "inverse_map",
    "time_offsets",
]

#: The row orders: rows read from v = 0 down (the default), or from the bottom up.
DIRECTIONS = ("down", "up")

#: A readout may exceed the median frame period by this fraction (frame steps vary by a
#: few ns).
READOUT_TOLERANCE = 0.01


def _scalar(x: Any, name: str) -> Array:
    a = lie.checks.as_float_array(x, name)
    if a.shape != ():
        raise ValueError(f"`{name}` must be a scalar, got shape {tuple(a.shape)}")
    return a


def _median_period(frame_times: Any) -> float:
    t = np.asarray(frame_times, np.float64).reshape(-1)
    if t.size < 2:
        raise ValueError("`frame_times` needs at least 2 frames to bound the readout")
    return float(np.median(np.diff(np.sort(t))))


def check_frame_times(spline: AbstractSpline, start: Any, stop: Any, name: str) -> None:
    """Raises `ValueError` naming `name` if concrete times [start, stop] (absolute, any
    shape) leave the spline's valid range; does nothing for traced times."""
    if not (lie.checks.is_concrete(start) and lie.checks.is_concrete(stop)):
        return
    lo, hi = spline.time_range
    if not (lie.checks.is_concrete(lo) and lie.checks.is_concrete(hi)):
        return
    a = np.asarray(start, np.float64)
    b = np.asarray(stop, np.float64)
    bad = ~(a >= np.min(lo)) | ~(b <= np.max(hi))
    if np.any(bad):
        k = int(np.argmax(bad.reshape(-1)))
        a_k, b_k = float(a.reshape(-1)[k]), float(np.broadcast_to(b, a.shape).reshape(-1)[k])
        raise ValueError(
            f"`{name}` leaves the rotations' time range [{float(np.min(lo))!r}, "
            f"{float(np.max(hi))!r}]: the rows of frame index {k} span [{a_k!r}, {b_k!r}] "
            "(time offset and readout included); outside it the spline is NaN "
            "(extrapolate='nan'). Trim the frames to the gyro log or extend the log."
        )


def time_offsets(spline: AbstractSpline, t: Any, dtype: Any) -> Array:
    """Absolute times → offsets from the spline's `t_ref` in `dtype` (float64 on the host
    for concrete times; in the times' own dtype when traced)."""
    if lie.checks.is_concrete(t):
        return jnp.asarray((np.asarray(t, np.float64) - spline.t_ref).astype(dtype))
    traced = jnp.asarray(t)
    if spline.t_ref != 0.0:
        traced = traced - spline.t_ref
    return traced.astype(dtype)


def _check_spline(rotations: Any) -> AbstractSpline:
    if not isinstance(rotations, AbstractSpline):
        raise ValueError(
            f"`rotations` must be a spline of the library (e.g. splines.integrate_gyro's), "
            f"got {type(rotations).__name__}"
        )
    return rotations


class RollingShutterCamera(eqx.Module):
    """A pinhole camera whose rows are read one after another over `readout` seconds.

    Arguments:
        camera: a `lie.camera.PinholeCamera` (batch shape ()).
        readout: the time from the first row read to the H-th (H × the line delay), in
            seconds, ≥ 0 and finite (a scalar; differentiable).
        time_offset: added to every frame time (the camera clock's offset from the
            rotations' clock), seconds (a scalar; differentiable).
        direction: ``"down"`` (default: row 0 first) or ``"up"`` (the bottom row first).
        frame_times: optional frame times (F,); when given (concrete) the readout must not
            exceed their median period by more than 1 % (`READOUT_TOLERANCE`).

    Raises:
        ValueError: a concrete readout that is negative, not finite or longer than the
            frame period, a non-finite time offset, or a bad `direction`, naming the
            argument. Under `jit` such a readout gives NaN row times.
    """

    camera: PinholeCamera
    readout: Array
    time_offset: Array
    direction: str = eqx.field(static=True)

    def __init__(
        self,
        camera: PinholeCamera,
        readout: ArrayLike,
        time_offset: ArrayLike = 0.0,
        *,
        direction: str = "down",
        frame_times: ArrayLike | None = None,
    ):
        if not isinstance(camera, PinholeCamera):
            raise ValueError(f"`camera` must be a lie.camera.PinholeCamera, got {type(camera)}")
        if camera.batch_shape != ():
            raise ValueError(f"`camera` must have batch shape (), got {camera.batch_shape}")
        if direction not in DIRECTIONS:
            raise ValueError(f"`direction` must be one of {DIRECTIONS}, got {direction!r}")
        r = _scalar(readout, "readout")
        off = _scalar(time_offset, "time_offset")
        bound = None
        if frame_times is not None and lie.checks.is_concrete(frame_times):
            bound = _median_period(frame_times) * (1 + READOUT_TOLERANCE)
        if lie.checks.is_concrete(r):
            value = float(np.asarray(r))
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"`readout` must be finite and ≥ 0 seconds, got {value!r}")
            if bound is not None and value > bound:
                raise ValueError(
                    f"`readout` = {value!r} s is longer than the frame period "
                    f"({bound / (1 + READOUT_TOLERANCE)!r} s, median of `frame_times`, "
                    f"+{READOUT_TOLERANCE:.0%}): a frame's rows cannot take longer to read "
                    "than the frame lasts"
                )
        else:
            ok = (r >= 0) & jnp.isfinite(r)
            if bound is not None:
                ok = ok & (r <= bound)
            r = jnp.where(ok, r, jnp.nan)
        if lie.checks.is_concrete(off) and not np.isfinite(np.asarray(off)):
            raise ValueError(f"`time_offset` must be finite, got {float(np.asarray(off))!r}")
        self.camera = camera
        self.readout = r
        self.time_offset = off
        self.direction = direction

    @property
    def height(self) -> int:
        """The number of rows H."""
        return self.camera.height

    @property
    def line_delay(self) -> Array:
        """readout / H: the time between two consecutive rows, seconds."""
        return self.readout / self.camera.height

    def _read_index(self, rows: Array) -> Array:
        """r(v): v (down) or H − 1 − v (up)."""
        if self.direction == "down":
            return rows
        return (self.camera.height - 1) - rows

    def _rows(self, rows: Any, dtype: Any) -> Array:
        if rows is None:
            return jnp.arange(self.camera.height, dtype=dtype)
        return lie.checks.as_float_array(rows, "rows").astype(dtype)

    def row_delays(self, rows: ArrayLike | None = None) -> Array:
        """time_offset + r(v) · readout / H: row times after the frame time, seconds.

        Arguments:
            rows: row coordinates v, any shape (default: every row, 0 … H − 1).

        Returns:
            The delays, the shape of `rows` ((H,) by default).
        """
        dtype = jnp.result_type(self.readout, self.camera.dtype)
        v = self._rows(rows, dtype)
        return self.time_offset + self._read_index(v) * self.line_delay

    def row_times(self, frame_times: ArrayLike, rows: ArrayLike | None = None) -> Any:
        """The read-out times t(n, v) = t_n + time_offset + r(v) · readout / H.

        Arguments:
            frame_times: frame times t_n, shape (*F,) (absolute seconds).
            rows: row coordinates v, shape (R,) (default: every row, 0 … H − 1).

        Returns:
            (*F, R): float64 numpy for concrete input (exact time), else a traced array in
            the promoted dtype of the inputs.
        """
        delays = self.row_delays(rows)
        if all(lie.checks.is_concrete(x) for x in (frame_times, delays)):
            t = np.asarray(frame_times, np.float64)
            return t[..., None] + np.asarray(delays, np.float64)
        traced = jnp.asarray(frame_times)
        return traced[..., None] + delays

    def _frame_offsets(self, rotations: AbstractSpline, frame_time: Any, dtype: Any) -> Array:
        """Frame times as offsets from the spline's `t_ref`, checked against its range."""
        first = self.row_delays(jnp.asarray(0.0))
        last = self.row_delays(jnp.asarray(self.camera.height - 1.0))
        lo = jnp.minimum(first, last)
        hi = jnp.maximum(first, last)
        if all(lie.checks.is_concrete(x) for x in (frame_time, lo, hi)):
            t = np.asarray(frame_time, np.float64)
            check_frame_times(
                rotations, t + float(np.asarray(lo)), t + float(np.asarray(hi)), "frame_time"
            )
        return time_offsets(rotations, frame_time, dtype)

    def row_rotations(
        self, rotations: AbstractSpline, frame_time: ArrayLike, rows: ArrayLike | None = None
    ) -> Any:
        """The camera rotation at each row's read-out time.

        Arguments:
            rotations: an SO3- (or SE3-) valued spline of the library.
            frame_time: the frame time t_n, shape () or (*F,).
            rows: row coordinates, shape (R,) (default every row).

        Returns:
            An `SO3` (or `SE3`) of batch shape (*F, R).

        Raises:
            ValueError: concrete frame rows outside the spline's range, naming
                `frame_time`.
        """
        spline = _check_spline(rotations)
        dtype = jnp.result_type(spline.dtype, self.readout)
        base = self._frame_offsets(spline, frame_time, dtype)
        s = base[..., None] + self.row_delays(rows).astype(dtype)
        return spline._for_compiled().evaluate(s)

    def project(
        self,
        rotations: AbstractSpline,
        frame_time: ArrayLike,
        points: ArrayLike,
        *,
        max_steps: int = 20,
        full_output: bool = False,
    ) -> Any:
        """Where frame `frame_time` sees world directions (or points): the row by Newton's
        method (the module's docstring), the derivatives by the implicit function theorem.

        Arguments:
            rotations: camera → world rotations, an SO3-valued spline (`points` are then
                world directions; the camera turns about its centre) or an SE3-valued one
                (camera → world poses; `points` are world points).
            frame_time: the frame time t_n (absolute seconds as the spline's; concrete
                times are reduced on the host in float64), shape () or broadcasting
                against the points' batch (*P,).
            points: (*P, 3).
            max_steps: the most Newton iterations (static).
            full_output: return a `Projection` (with the step count and convergence)
                instead of (uv, dt).

        Returns:
            (uv (*P, 2), dt (*P,)): the pixels and the times they were seen, in seconds
            after t_n. NaN for points behind the camera and where Newton's method did not
            converge (not finite, or the update still above the tolerance after
            `max_steps`). The solved row may lie outside the image (points outside the
            field of view keep the row formula continued).

        Raises:
            ValueError: concrete frame rows outside the spline's range (`frame_time`),
                points of the wrong shape (`points`).
        """
        spline = _check_spline(rotations)
        p = lie.checks.as_float_array(points, "points", (3,))
        dtype = jnp.result_type(spline.dtype, self.readout, self.camera.dtype, p.dtype)
        base = self._frame_offsets(spline, frame_time, dtype)
        shape = lie.checks.broadcast_batch("frame_time", base.shape, "points", p.shape[:-1])
        out = project_compiled(
            self,
            spline._for_compiled(),
            jnp.broadcast_to(base, shape).astype(dtype),
            jnp.broadcast_to(p, (*shape, 3)).astype(dtype),
            int(max_steps),
        )
        if full_output:
            return out
        return out.uv, out.dt

    def row_homographies(
        self,
        rotations: AbstractSpline,
        frame_time: ArrayLike,
        target: lie.SO3,
        target_camera: PinholeCamera | None = None,
        rows: ArrayLike | None = None,
    ) -> Array:
        """Per-row homographies from this rolling-shutter frame to a camera at rotation(s)
        `target`: H_v = K_to R_toᵀ R(t(n, v)) K⁻¹ (x_to ~ H_v x for a pixel x in row v).

        Arguments:
            rotations: an SO3-valued spline (camera → world).
            frame_time: the frame time t_n, shape ().
            target: the target camera's rotation (camera → world), an `SO3` of batch
                shape () or (R,) (one per row).
            target_camera: the target's intrinsics (default: this camera's; e.g.
                ``camera.zoomed(z)``).
            rows: row coordinates, shape (R,) (default every row, R = H).

        Returns:
            (R, 3, 3).
        """
        if not isinstance(target, lie.SO3):
            raise ValueError(f"`target` must be a lie.SO3, got {type(target).__name__}")
        r_rows = self.row_rotations(rotations, frame_time, rows)
        if not isinstance(r_rows, lie.SO3):
            raise ValueError("`rotations` must be SO3-valued for homographies")
        return rotation_homography(r_rows, target, self.camera, target_camera)

    def rectifying_homographies(
        self,
        rotations: AbstractSpline,
        frame_time: ArrayLike,
        reference_time: ArrayLike | None = None,
        target_camera: PinholeCamera | None = None,
        rows: ArrayLike | None = None,
    ) -> Array:
        """Per-row homographies from this rolling-shutter frame to the global-shutter
        camera at `reference_time` (rectification under pure rotation).

        Arguments:
            rotations: an SO3-valued spline.
            frame_time: the frame time t_n, shape ().
            reference_time: the global-shutter time (absolute; default the frame's
                middle-row time t(n, (H − 1)/2)).
            target_camera: as for `row_homographies`.
            rows: as for `row_homographies`.

        Returns:
            (R, 3, 3).
        """
        spline = _check_spline(rotations)
        if reference_time is None:
            target = self.row_rotations(spline, frame_time, jnp.asarray((self.height - 1) / 2))
        else:
            s = time_offsets(spline, reference_time, spline.dtype)
            target = spline._for_compiled().evaluate(s)
        return self.row_homographies(spline, frame_time, target, target_camera, rows)

    def rectify_points(
        self,
        rotations: AbstractSpline,
        frame_time: ArrayLike,
        uv: ArrayLike,
        reference_time: ArrayLike | None = None,
        target_camera: PinholeCamera | None = None,
    ) -> Array:
        """Pixels of this rolling-shutter frame → the global-shutter camera at
        `reference_time`, each through the homography of its own (fractional) row.

        Arguments:
            rotations: an SO3-valued spline.
            frame_time: the frame time t_n, shape ().
            uv: (*P, 2) pixels of the frame.
            reference_time, target_camera: as for `rectifying_homographies`.

        Returns:
            (*P, 2) pixels of the global-shutter camera.
        """
        x = lie.checks.as_float_array(uv, "uv", (2,))
        flat = x.reshape(-1, 2)
        h = self.rectifying_homographies(
            rotations, frame_time, reference_time, target_camera, rows=flat[:, 1]
        )
        return lie.camera.apply_homography(h, flat).reshape(x.shape)


def inverse_map(
    rotations: AbstractSpline,
    rs_camera: RollingShutterCamera,
    source_frame_time: ArrayLike,
    target_rotations: lie.SO3,
    target_camera: PinholeCamera | None = None,
    *,
    method: str = "iterate",
    max_steps: int = 8,
    full_output: bool = False,
) -> Any:
    """Sampling maps (OpenCV `remap`'s convention, for `lie.image.remap`) from a target
    camera into the rolling-shutter frame taken at `source_frame_time`.

    ``maps[y, x] = (source column, source row)``: the pixel of the source frame that saw
    the direction which output pixel (x, y) sees. Pass the maps and the source image to
    `lie.image.remap`; pixels whose source lies outside the source image come out invalid
    there.

    Arguments:
        rotations: the camera → world rotations, an SO3-valued spline (e.g.
            `splines.integrate_gyro`'s).
        rs_camera: the source's `RollingShutterCamera` (intrinsics, readout, offset).
        source_frame_time: the source frame's time t_n, shape () (absolute, as the
            spline's times).
        target_rotations: the target camera's rotation per output row, an `SO3` of batch
            shape () (a global-shutter, e.g. stabilised, virtual camera) or (H_out,) (e.g.
            ``rs_camera.row_rotations(rotations, t_next)``: the next frame's
            rolling-shutter geometry).
        target_camera: the target's intrinsics and size (default: the source camera; e.g.
            ``camera.zoomed(z)`` for a zoomed crop).
        method: ``"iterate"`` (default: the secant method to 1e-3 px in float32, 1e-9 px
            in float64) or ``"middle_row"`` (one lookup from the middle row's guess, as
            gyroflow's shader).
        max_steps: the most secant steps (static).
        full_output: also return a `MapInfo` (steps run, largest residual).

    Returns:
        maps (H_out, W_out, 2) in the spline's dtype (or (maps, info)). NaN where the
        direction lies behind the source camera. Works under `jit` and `vmap` (e.g. over
        frames); derivatives of the maps (forward or reverse mode) hold each pixel's
        solved source row fixed, so they miss the row's own dependence on the
        parameters, a relative error of about the row's slope dY/dv (≈ 0.03 per rad/s
        for a 33 ms readout). For exact derivatives of where a direction is seen, use
        `RollingShutterCamera.project`.

    Raises:
        ValueError: concrete source rows outside the spline's range (naming
            `source_frame_time`), a target batch shape other than () or (H_out,) (naming
            `target_rotations`), an unknown `method`.
    """
    if method not in METHODS:
        raise ValueError(f"`method` must be one of {METHODS}, got {method!r}")
    if not isinstance(rotations, AbstractSpline) or rotations.value_type is not lie.SO3:
        raise ValueError("`rotations` must be an SO3-valued spline of the library")
    if not isinstance(rs_camera, RollingShutterCamera):
        raise ValueError(f"`rs_camera` must be a RollingShutterCamera, got {type(rs_camera)}")
    target_camera = rs_camera.camera if target_camera is None else target_camera
    if not isinstance(target_camera, PinholeCamera) or target_camera.batch_shape != ():
        raise ValueError("`target_camera` must be a PinholeCamera of batch shape ()")
    if not isinstance(target_rotations, lie.SO3):
        raise ValueError(f"`target_rotations` must be a lie.SO3, got {type(target_rotations)}")
    if target_rotations.batch_shape not in ((), (target_camera.height,)):
        raise ValueError(
            f"`target_rotations` must have batch shape () or ({target_camera.height},) (one "
            f"per output row), got {target_rotations.batch_shape}"
        )
    t = jnp.asarray(source_frame_time) if not lie.checks.is_concrete(source_frame_time) else None
    if t is not None and t.shape != ():
        raise ValueError(f"`source_frame_time` must be a scalar, got shape {t.shape}")
    dtype = jnp.result_type(rotations.dtype, rs_camera.readout)
    delays = rs_camera.row_delays(jnp.asarray([0.0, rs_camera.height - 1.0]))
    if lie.checks.is_concrete(source_frame_time) and lie.checks.is_concrete(delays):
        t0 = np.asarray(source_frame_time, np.float64)
        if t0.shape != ():
            raise ValueError(f"`source_frame_time` must be a scalar, got shape {t0.shape}")
        d = np.asarray(delays, np.float64)
        check_frame_times(rotations, t0 + d.min(), t0 + d.max(), "source_frame_time")
    base = time_offsets(rotations, source_frame_time, dtype)
    maps, info = maps_compiled(
        rotations._for_compiled(),
        rs_camera,
        base,
        target_rotations.wxyz.astype(dtype),
        target_camera,
        method == "middle_row",
        int(max_steps),
        bool(full_output),
    )
    return (maps, info) if full_output else maps


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
