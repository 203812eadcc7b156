"""Video stabilisation on SO(3): a smoothed camera path under a crop constraint.

Inputs are the real camera's rotations (camera → world, `lie.SO3`) of each frame at R
sample rows, ``real_rows`` (*b, F, R) at the row indices ``rows`` (R,) — a
rolling-shutter frame sees each row at its own time, so each row has its own rotation —
and the `lie.camera.PinholeCamera` (K, width W, height H). The row rotation of any row v
is the slerp between the two sample rows around it (extrapolated along the end pair's
geodesic outside them; one sample row is a global shutter). The **reference rotation**
of frame k, r_k, is the one of the centre row (H − 1)/2.

**The output image.** Frame k of the output is the virtual (stabilised) camera V_k with
the intrinsics K_z = ``camera.zoomed(z)`` (fx, fy and skew × z about the same principal
point c: a centred crop of 1/z of the image shown at full size). Its pixel p shows the
world direction d = V_k K_z⁻¹ p, and takes its value from the real frame k where d was
seen: at the pixel x = K R_k(v)ᵀ d, v its own row. The row is found by the fixed-point
iteration v ← row of K R_k(v)ᵀ d, started at the row K K_z⁻¹ p of the unrotated
camera, 4 steps (the map contracts by about the image motion over the readout divided by
the image height, a few 10⁻² for a hand-held camera turning at 30–50°/s; the test
against a 30-step reference agrees to 10⁻⁴ px).

**The crop constraint.** The crop of frame k fits when every output border pixel maps into
[0, W − 1] × [0, H − 1] of the real frame (where a bilinear sample has all its
neighbours: `lie.image.remap`'s valid region). It is checked on `border` samples per
edge (32 by default, corners included), and `crop_margin` is the smallest distance (px)
of their source points to that rectangle's edges, negative outside, −inf behind the
camera. Under a global shutter a border edge maps to a straight line, and the distance
to a convex rectangle is smallest at its ends; the rolling shutter bends it (most where
the angular velocity changes within the readout), so between the samples it may come a
little closer: `stabilise` keeps a `margin` of 0.5 px at the samples (with 16 samples
per edge a synthetic path turning by 1.5° per frame lost 0.62 px between them, with 32
it lost 0.37 px).

**`stabilise`.** 1. The reference path r is smoothed by `method` ("plain",
"gaussian" or "adaptive": `exponential_filter`, `smoothing.smooth` with a Gaussian in
seconds, `adaptive_filter`) into s. 2. With ``zoom=None`` the zoom is the smallest z in
[1, `max_zoom`] at which s fits every frame (a vectorised bisection per frame over z —
a larger zoom is a smaller crop, so fitting is monotone in z — then the largest over the
frames), or `max_zoom` when s does not fit there. 3. Where a frame does not fit, the
virtual camera is pulled toward the real one: v_k ← slerp(v_k, r_k; λ_k) with the
smallest λ_k ∈ [0, 1] that fits (a bisection over λ, vectorised over the frames; λ = 1
is the real camera). So that the pulled path stays smooth, the pull is spread over the
neighbouring frames and repeated: the corrections e_k = v_k⁻¹ slerp(v_k, r_k; λ_k) are
smoothed by the same smoother (a path near the identity) and applied with a gain g,
v ← v · S(e)^g (`gain`, default 3: a smoother answers a pull confined to a few frames
with a much smaller bump, so g = 1 converges slowly; a larger g moves the path closer to
the real one than needed, smoothly), and the pull is found again; after `iterations`
rounds (default 4) a last pull is applied as it is. Every output
frame therefore fits (margin ≥ `margin`) unless even the real camera does not fit at
that zoom (a rolling-shutter frame whose rows turn by more than the crop leaves): then
the virtual camera is the real one and ``fits`` is False for that frame.

The pulls and zooms are chosen by comparisons (bisections), so gradients flow through
the smoothing and the slerps with the chosen λ and zoom held fixed.

Bad input: see docs/smoothing.md ("bad input → what you get").
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

import lie
from lie import quaternion as quat
from lie.camera import PinholeCamera
from lie.compilation import jit

from . import _time
from ._input import unit
from .exponential import (
    adaptive_path,
    check_rotations,
    per_trajectory,
    plain_path,
    slerp,
    time_steps,
)
from .smooth import smooth

__all__ = ["Stabilisation", "crop_fits", "crop_margin", "path_jitter", "stabilise"]

_METHODS = ("plain", "gaussian", "adaptive")
_ROW_STEPS = 4  # fixed-point steps for the source row of each border point
_BISECT_STEPS = 12  # bisection steps for the pull λ and the zoom


class Stabilisation(NamedTuple):
    """The result of `stabilise`, for trajectories of batch shape (*b,) with F frames.

    Attributes:
        virtual: the stabilised camera rotations (camera → world), `SO3` (*b, F).
        zoom: the output's zoom z (*b,): render with ``camera.zoomed(zoom)``.
        smoothed: the smoothed reference path before the crop constraint, `SO3` (*b, F).
        pull: how far each frame was pulled from `smoothed` by the constraint, radians
            (*b, F) (0 where the smoothed path fitted as it was).
        margin: the crop margin of each output frame in pixels (*b, F) (`crop_margin`).
        fits: (*b, F) bool, margin ≥ 0: every border sample has a source pixel.
    """

    virtual: lie.SO3
    zoom: Array
    smoothed: lie.SO3
    pull: Array
    margin: Array
    fits: Array


class _Config(NamedTuple):
    method: str
    half_width: int
    max_gap: float
    border: int
    iterations: int
    auto_zoom: bool


# ---------------------------------------------------------------------------------------
# Geometry: row rotations and the crop margin (raw arrays).


def _border_points(width: int, height: int, n: int, dtype: Any) -> Array:
    """(4n, 2) output pixels on the image border, n per edge, corners included once."""
    s = np.arange(n) / n
    w, h = width - 1.0, height - 1.0
    u = np.concatenate([s * w, np.full(n, w), (1 - s) * w, np.zeros(n)])
    v = np.concatenate([np.zeros(n), s * h, np.full(n, h), (1 - s) * h])
    return jnp.asarray(np.stack([u, v], axis=-1), dtype)


def _lead(x: Array, n: int) -> Array:
    """x with n leading axes of length 1 (explicit broadcasting: ranks never promote)."""
    return x.reshape((1,) * n + x.shape)


class _Rows(NamedTuple):
    """A frame's row rotations as slerp segments between its sample rows: row v in segment
    j = clip(index, 0, R − 2) has the rotation start[j] exp(w omega[j]), w = (v − rows[j]) /
    (rows[j + 1] − rows[j]) (w outside [0, 1] beyond the end rows)."""

    rows: Array  # (R,)
    start: Array  # (*b, F, max(R − 1, 1), 4)
    omega: Array  # (*b, F, max(R − 1, 1), 3)


def _segments(q_rows: Array, rows: Array) -> _Rows:
    if rows.shape[0] == 1:
        return _Rows(rows, q_rows, jnp.zeros((*q_rows.shape[:-1], 3), q_rows.dtype))
    start = q_rows[..., :-1, :]
    return _Rows(rows, start, quat.log_relative(start, q_rows[..., 1:, :]))


def _row_rotation(seg: _Rows, v: Array) -> Array:
    """The rotations of rows v (*b, F, P) -> (*b, F, P, 4)."""
    n_rows = seg.rows.shape[0]
    if n_rows == 1:
        return jnp.broadcast_to(seg.start, (*v.shape, 4))
    rows = seg.rows
    j = jnp.clip(jnp.searchsorted(rows, v, side="right") - 1, 0, n_rows - 2)
    w = (v - rows[j]) / (rows[j + 1] - rows[j])
    q0 = jnp.take_along_axis(seg.start, j[..., None], axis=-2)
    om = jnp.take_along_axis(seg.omega, j[..., None], axis=-2)
    q0 = jnp.broadcast_to(q0, (*v.shape, 4))
    return quat.multiply(q0, quat.exp(w[..., None] * jnp.broadcast_to(om, (*v.shape, 3))))


def _reference(seg: _Rows, height: int) -> Array:
    """The centre row's rotation of each frame, (*b, F, 4)."""
    v = jnp.full((*seg.start.shape[:-2], 1), 0.5 * (height - 1), seg.start.dtype)
    return quat.canonical(unit(_row_rotation(seg, v)[..., 0, :]))


def _margin(seg: _Rows, virtual, camera: PinholeCamera, zoom, border: int) -> Array:
    """The crop margin (px) of each frame: virtual (*b, F, 4), zoom (*b,) or (*b, F) ->
    (*b, F)."""
    w_px, h_px = camera.width, camera.height
    dtype = virtual.dtype
    p = _border_points(w_px, h_px, border, dtype)  # (P, 2)
    n_p = p.shape[0]
    batch = virtual.shape[:-1]  # (*b, F)
    z = zoom if zoom.ndim == len(batch) else jnp.broadcast_to(zoom[..., None], batch)
    c = _lead(jnp.stack([camera.cx, camera.cy]).astype(dtype), len(batch) + 1)
    # K_z⁻¹ p = K⁻¹ (c + (p − c)/z): the zoomed camera's rays through the border.
    pz = c + (_lead(p, len(batch)) - c) / z[..., None, None]  # (*b, F, P, 2)
    rays = camera.backproject(pz)
    shape = (*batch, n_p)
    d = quat.rotate(jnp.broadcast_to(virtual[..., None, :], (*shape, 4)), rays)

    def step(_, carry):  # source(v), then the next row: v ← the row it lands on
        v, _, _ = carry
        x = quat.rotate_inverse(_row_rotation(seg, jnp.clip(v, 0.0, h_px - 1.0)), d)
        uv = camera.project(x)
        return jnp.where(jnp.isfinite(uv[..., 1]), uv[..., 1], v), uv, x[..., 2]

    init = (pz[..., 1], jnp.zeros((*shape, 2), dtype), jnp.ones(shape, dtype))
    _, uv, depth = jax.lax.fori_loop(0, _ROW_STEPS + 1, step, init)
    u, vv = uv[..., 0], uv[..., 1]
    m = jnp.minimum(jnp.minimum(u, w_px - 1.0 - u), jnp.minimum(vv, h_px - 1.0 - vv))
    m = jnp.where(depth <= 0, -jnp.inf, m)
    return jnp.min(m, axis=-1)


# ---------------------------------------------------------------------------------------
# The constrained smoother.


def _smoother(cfg: _Config, offsets, dt, strength, speed):
    """S: quaternion paths (*b, F, 4) -> smoothed paths, for the configured method."""
    if cfg.method == "plain":
        return lambda q: plain_path(q, dt, strength)
    if cfg.method == "adaptive":
        return lambda q: adaptive_path(q, dt, strength, speed)

    def gaussian(q):
        bad = ~(strength >= 0) | ~jnp.isfinite(strength)
        sigma = jnp.where(bad, jnp.zeros_like(strength), strength)
        # One σ per trajectory: vmap over the batch when σ varies (smooth takes one σ).
        flat_q = q.reshape(-1, *q.shape[-2:])
        flat_s = jnp.broadcast_to(sigma, q.shape[:-2]).reshape(-1)

        def one(qi, si):
            with lie.checks.validation(False):
                out = smooth(
                    lie.SO3(wxyz=qi),
                    times=offsets,
                    sigma=si,
                    half_width=cfg.half_width,
                    max_gap=cfg.max_gap,
                )
            assert isinstance(out, lie.SO3)  # no return_info: the smoothed path alone
            return out.wxyz

        out = jax.vmap(one)(flat_q, flat_s).reshape(q.shape)
        return jnp.where(bad[..., None, None], jnp.full_like(out, jnp.nan), out)

    return gaussian


def _bisect(margin_of, lo, hi, pad, steps: int = _BISECT_STEPS):
    """(x, margin_of(x)): the smallest x in [lo, hi] whose margin is ≥ pad, elementwise,
    by bisection (arrays of one shape). The first step evaluates lo — when every element
    fits there the loop stops — the second hi, then midpoints; x only ever moves to points
    that fit, so it fits wherever any tried point does (x = hi, with its negative margin,
    where none does). One traced `margin_of`, no derivatives (the choice is held fixed)."""

    def body(carry):
        i, a, b, mb, _ = carry
        x = jnp.where(i == 0, a, jnp.where(i == 1, b, 0.5 * (a + b)))
        m = margin_of(x)
        ok = m >= pad
        second = i == 1
        a = jnp.where((i >= 2) & ~ok, x, a)
        b = jnp.where(~second & ok, x, b)
        mb = jnp.where(second | ok, m, mb)
        return i + 1, a, b, mb, (i == 0) & jnp.all(ok)

    def more(carry):
        return (carry[0] < steps + 2) & ~carry[4]

    init = (jnp.asarray(0), lo, hi, jnp.zeros_like(lo), jnp.asarray(False))
    _, _, x, m, _ = jax.lax.while_loop(more, body, init)
    return x, m


@jit(solver=True)
def _stabilise_kernel(
    q_rows, rows, offsets, dt, camera, strength, speed, zoom, max_zoom, pad, gain, cfg
):
    """The rounds of the module notes in one loop, so that the smoother and the margin
    are each traced once: round i computes v = base · S(x) (round 0: base = identity and
    x = r, so v = s, the smoothed path), then one bisection: over the zoom in round 0 when
    the zoom is chosen (λ = 0), over the pull λ otherwise; the next round smooths the pull
    e = v⁻¹ slerp(v, r; λ) (the identity after the zoom round)."""
    dtype = q_rows.dtype
    seg = _segments(q_rows, rows)
    r = _reference(seg, camera.height)
    smoother = _smoother(cfg, offsets, dt, strength, speed)
    frames = r.shape[:-1]
    zeros, ones = jnp.zeros(frames, dtype), jnp.ones(frames, dtype)
    top = jnp.broadcast_to(max_zoom[..., None], frames)

    def round_(i, carry):
        base, x, z, s, _, _ = carry
        sm = smoother(x)
        sm = jnp.where(i == 0, sm, quat.exp(gain * quat.log(sm)))  # S(e)^gain after round 0
        v = quat.canonical(unit(quat.multiply(base, sm)))
        s = jnp.where(i == 0, v, s)
        choose = (i == 0) & cfg.auto_zoom  # this round's bisection is over the zoom
        zb = jnp.broadcast_to(z[..., None], frames)

        fixed = jax.lax.stop_gradient((seg, v, r, zb, camera))  # the choice is held fixed

        def margin_of(t):
            sg, vv, rr, zz, cam = fixed
            lam = jnp.where(choose, zeros, t)
            return _margin(sg, slerp(vv, rr, lam), cam, jnp.where(choose, t, zz), cfg.border)

        t, m = _bisect(margin_of, jnp.where(choose, ones, zeros), jnp.where(choose, top, ones), pad)
        z = jnp.where(choose, jnp.max(t, axis=-1), z)
        w = slerp(v, r, jnp.where(choose, zeros, t))
        return v, quat.relative(v, w), z, s, w, m

    identity = jnp.broadcast_to(jnp.asarray([1, 0, 0, 0], dtype), r.shape)
    init = (identity, r, zoom, r, r, zeros)
    rounds = cfg.iterations + 1 + int(cfg.auto_zoom)
    _, _, zoom, s, w, m = jax.lax.fori_loop(0, rounds, round_, init)
    pull = quat.angle(quat.relative(s, w))
    return w, zoom, s, pull, m


def _gaussian_window(times: Any, offsets: np.ndarray, radius: float) -> tuple[int, float]:
    """(half width h, max_gap) of `smooth`'s Gaussian windows of `radius` seconds on
    `offsets` (F,) (the given `times` less the first), derived as `smooth` derives them
    from concrete times ("nearest" ends, the windows' slack, max_gap `GAP_STEPS` median
    positive steps), so that the vmapped `smooth` with a per-trajectory σ gets its own."""
    rows = offsets[None, :]
    median = _time.median_step(rows)
    max_gap = _time.GAP_STEPS * median if median > 0 else float("inf")
    return _time._half_width(rows, radius, "nearest", _time.input_unit(times)), max_gap


def _check_rows(rows: Any, n_rows: int, height: int, dtype: Any) -> Array:
    shape = tuple(np.shape(rows))
    if shape != (n_rows,):
        raise ValueError(f"`rows` must have shape ({n_rows},) (one per sample row), got {shape}")
    if lie.checks.is_concrete(rows):
        v = np.asarray(rows, np.float64)
        if not (np.all(np.isfinite(v)) and np.all(np.diff(v) > 0)):
            raise ValueError(f"`rows` must be finite and strictly increasing, got {v.tolist()}")
        if v[0] < 0 or v[-1] > height - 1:
            raise ValueError(
                f"`rows` must be row indices in [0, {height - 1}] (the camera's height "
                f"{height}), got {v[0]!r} … {v[-1]!r}"
            )
    return jnp.asarray(rows, dtype)


def _check_camera(camera: Any, dtype: Any) -> PinholeCamera:
    if not isinstance(camera, PinholeCamera):
        raise ValueError(
            f"`camera` must be a lie.camera.PinholeCamera, got {type(camera).__name__}"
        )
    if camera.batch_shape != ():
        raise ValueError(
            f"`camera` must be a single camera (batch shape ()), got {camera.batch_shape}"
        )
    return jax.tree.map(lambda x: jnp.asarray(x, dtype), camera)


def _check_geometry(real_rows, rows, camera):
    q_rows = check_rotations(real_rows, "real_rows", min_ndim=2)
    if q_rows.shape[-2] == 0:
        raise ValueError("`real_rows` needs at least one sample row (batch shape (*b, F, R))")
    cam = _check_camera(camera, q_rows.dtype)
    rows_a = _check_rows(rows, q_rows.shape[-2], cam.height, q_rows.dtype)
    return q_rows, rows_a, cam


@jit
def _margin_kernel(q_rows, rows, virtual, camera, zoom, border):
    return _margin(_segments(q_rows, rows), virtual, camera, zoom, border)


def crop_margin(
    real_rows: lie.SO3,
    rows: Float[ArrayLike, " R"],
    virtual: lie.SO3,
    camera: PinholeCamera,
    zoom: float | Float[ArrayLike, "*b"] = 1.0,
    *,
    border: int = 32,
) -> Float[Array, "*b F"]:
    """The crop margin of each output frame, in pixels (see the module notes).

    The smallest distance, over `border` samples per edge of the output border (corners
    included), from the source point in the real frame (its own row's rotation, the row
    found by iteration) to the edges of [0, W − 1] × [0, H − 1]; negative when a border
    pixel has no source, −inf when its direction is behind the real camera.

    Arguments:
        real_rows: the real camera's rotations at the sample rows, `SO3` (*b, F, R).
        rows: the sample rows' indices (R,), strictly increasing, in [0, H − 1].
        virtual: the virtual camera's rotations, `SO3` (*b, F).
        camera: the real camera (`lie.camera.PinholeCamera`, batch shape ()); the output
            camera is ``camera.zoomed(zoom)``.
        zoom: z ≥ 1, a scalar or one per trajectory (*b,).
        border: samples per edge (a static int ≥ 1).

    Returns:
        (*b, F) margins in the rotations' dtype; differentiable in the rotations, the
        intrinsics and the zoom (almost everywhere: a minimum over the samples).

    Raises:
        ValueError: naming the argument, for a wrong type or shape, `rows` not strictly
            increasing or outside the image, a zoom < 1 or non-finite, `border` < 1.
    """
    q_rows, rows_a, cam = _check_geometry(real_rows, rows, camera)
    qv = check_rotations(virtual, "virtual")
    if tuple(qv.shape[:-1]) != tuple(q_rows.shape[:-2]):
        raise ValueError(
            f"`virtual` must have batch shape {tuple(q_rows.shape[:-2])} (real_rows' (*b, "
            f"F)), got {tuple(qv.shape[:-1])}"
        )
    if not isinstance(border, (int, np.integer)) or isinstance(border, bool) or border < 1:
        raise ValueError(f"`border` must be an integer ≥ 1, got {border!r}")
    z = per_trajectory(zoom, "zoom", tuple(qv.shape[:-2]), qv.dtype, "zoom")
    return _margin_kernel(q_rows, rows_a, qv.astype(q_rows.dtype), cam, z, int(border))


def crop_fits(
    real_rows: lie.SO3,
    rows: Float[ArrayLike, " R"],
    virtual: lie.SO3,
    camera: PinholeCamera,
    zoom: float | Float[ArrayLike, "*b"] = 1.0,
    *,
    border: int = 32,
) -> Bool[Array, "*b F"]:
    """Whether each output frame's crop fits: ``crop_margin(...) >= 0`` (*b, F).

    Arguments and errors as `crop_margin`.
    """
    return crop_margin(real_rows, rows, virtual, camera, zoom, border=border) >= 0


def stabilise(
    real_rows: lie.SO3,
    rows: Float[ArrayLike, " R"],
    times: Float[ArrayLike, " F"],
    camera: PinholeCamera,
    *,
    method: str = "plain",
    tau: float | Float[ArrayLike, "*b"] | None = None,
    sigma: float | Float[ArrayLike, "*b"] | None = None,
    speed: float | Float[ArrayLike, "*b"] = 0.25,
    zoom: float | Float[ArrayLike, "*b"] | None = None,
    max_zoom: float = 1.2,
    margin: float = 0.5,
    iterations: int = 4,
    gain: float = 3.0,
    border: int = 32,
) -> Stabilisation:
    """A stabilised camera path whose zoomed crop fits every frame (module notes).

    Arguments:
        real_rows: the real camera's rotations (camera → world) at the sample rows of each
            frame, `SO3` (*b, F, R) (R = 1: a global shutter).
        rows: the sample rows' indices (R,), strictly increasing, in [0, H − 1].
        times: the frame times in seconds (F,), non-decreasing (the smoothers' time axis).
        camera: the real camera, a `lie.camera.PinholeCamera` of batch shape ().
        method: ``"plain"`` (`exponential_filter`, needs `tau`), ``"gaussian"``
            (`smoothing.smooth` with a Gaussian in seconds, needs `sigma`) or
            ``"adaptive"`` (`adaptive_filter`, needs `tau`, uses `speed`).
        tau, sigma: the smoothing strength in seconds (≥ 0), a scalar or one per
            trajectory (*b,).
        speed: ω_ref of the adaptive method, rad/s (> 0).
        zoom: the output zoom (≥ 1, scalar or (*b,)), or None to choose the smallest
            zoom ≤ `max_zoom` at which the smoothed path fits every frame.
        max_zoom: the largest zoom chosen with ``zoom=None`` (≥ 1).
        margin: the margin (px, ≥ 0) every border sample keeps inside the valid region.
        iterations: rounds of pulling and re-smoothing before the last pull (≥ 0).
        gain: the exponent g of the spread pull, v ← v · S(e)^g (≥ 0; module notes).
        border: border samples per edge (≥ 1).

    Returns:
        A `Stabilisation`: ``virtual`` (*b, F), ``zoom`` (*b,), ``smoothed``, ``pull``
        (rad), ``margin`` (px) and ``fits`` per frame.

    Raises:
        ValueError: naming the argument, for an unknown `method`, a missing or extra
            `tau`/`sigma`, bad values of the numbers above (concrete), and the shape and
            value errors of `crop_margin`; the gaussian method needs concrete `times`.
    """
    if method not in _METHODS:
        raise ValueError(f"`method` must be one of {_METHODS}, got {method!r}")
    needs, other = ("sigma", "tau") if method == "gaussian" else ("tau", "sigma")
    given = {"tau": tau, "sigma": sigma}
    if given[needs] is None:
        raise ValueError(f"method {method!r} needs `{needs}` (seconds)")
    if given[other] is not None:
        raise ValueError(f"method {method!r} takes `{needs}`, not `{other}`")
    q_rows, rows_a, cam = _check_geometry(real_rows, rows, camera)
    dtype = q_rows.dtype
    frames = tuple(q_rows.shape[:-2])
    if tuple(np.shape(times)) != (frames[-1],):
        raise ValueError(f"`times` must have shape ({frames[-1]},), got {tuple(np.shape(times))}")
    dt = time_steps(times, frames, dtype)
    strength = per_trajectory(given[needs], needs, frames[:-1], dtype, "nonneg")
    speed_a = per_trajectory(speed, "speed", frames[:-1], dtype, "positive")
    mz = per_trajectory(max_zoom, "max_zoom", frames[:-1], dtype, "zoom")
    z = (
        jnp.ones(frames[:-1], dtype)
        if zoom is None
        else per_trajectory(zoom, "zoom", frames[:-1], dtype, "zoom")
    )
    pad = per_trajectory(margin, "margin", (), dtype, "nonneg")
    gain_a = per_trajectory(gain, "gain", (), dtype, "nonneg")
    for value, name, low in ((iterations, "iterations", 0), (border, "border", 1)):
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
            raise ValueError(f"`{name}` must be an integer ≥ {low}, got {value!r}")
    half_width, max_gap = 0, float("inf")
    offsets = jnp.zeros((frames[-1],), dtype)
    if method == "gaussian":
        if not lie.checks.is_concrete(times) or not lie.checks.is_concrete(given[needs]):
            raise ValueError("the gaussian method needs concrete `times` and `sigma`")
        off = np.asarray(times, np.float64) - float(np.asarray(times, np.float64)[0])
        radius = 3.0 * float(np.max(np.asarray(given[needs])))
        half_width, max_gap = _gaussian_window(times, off, radius)
        offsets = jnp.asarray(off, dtype)
    cfg = _Config(method, half_width, max_gap, int(border), int(iterations), zoom is None)
    v, z_out, s, pull, m = _stabilise_kernel(
        q_rows, rows_a, offsets, dt, cam, strength, speed_a, z, mz, pad, gain_a, cfg
    )
    return Stabilisation(lie.SO3(wxyz=v), z_out, lie.SO3(wxyz=s), pull, m, m >= 0)


def path_jitter(
    rotations: lie.SO3, camera: PinholeCamera, zoom: float | Float[ArrayLike, "*b"] = 1.0
) -> Float[Array, "*b"]:
    """The jitter of a camera path: the RMS second difference of the image-centre path, px.

    The image centre c = (W/2, H/2) of frame k moves to H_k c in frame k + 1, with
    H_k = K_z R_{k+1}ᵀ R_k K_z⁻¹ (a global-shutter camera, K_z = ``camera.zoomed(zoom)``);
    the steps H_k c − c are summed into a path and the RMS norm of its second differences
    is returned (the jitter measure of the shared data's README, computed from the
    rotations instead of tracked features).

    Arguments:
        rotations: camera → world rotations, `SO3` (*b, F), F ≥ 4.
        camera: a `lie.camera.PinholeCamera` of batch shape ().
        zoom: z ≥ 1, scalar or (*b,).

    Returns:
        (*b,) pixels per frame².
    """
    q = check_rotations(rotations, "rotations")
    if q.shape[-2] < 4:
        raise ValueError(f"`rotations` needs at least 4 frames, got {q.shape[-2]}")
    cam = _check_camera(camera, q.dtype)
    z = per_trajectory(zoom, "zoom", tuple(q.shape[:-2]), q.dtype, "zoom")
    return _jitter_kernel(q, cam, z)


@jit
def _jitter_kernel(q, camera, zoom):
    n = q.ndim - 1  # (*b, F)
    c = _lead(jnp.asarray([camera.width / 2, camera.height / 2], q.dtype), n)
    pp = _lead(jnp.stack([camera.cx, camera.cy]).astype(q.dtype), n)
    z = zoom[..., None, None]
    ray = camera.backproject(pp + (c - pp) / z)  # (*b, 1, 3): K_z⁻¹ c
    rel = quat.relative(q[..., 1:, :], q[..., :-1, :])  # R_{k+1}ᵀ R_k
    x = quat.rotate(rel, jnp.broadcast_to(ray, (*rel.shape[:-1], 3)))
    moved = pp + (camera.project(x) - pp) * z  # K_z R_{k+1}ᵀ R_k K_z⁻¹ c
    path = jnp.cumsum(moved - c, axis=-2)
    d2 = path[..., 2:, :] - 2 * path[..., 1:-1, :] + path[..., :-2, :]
    return jnp.sqrt(jnp.mean(jnp.sum(d2 * d2, axis=-1), axis=-1))


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
