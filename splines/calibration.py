"""Gyroscope–camera calibration from feature tracks: `calibrate_gyro_camera`.

The unknowns of a phone video with its gyroscope are the time offset between the two
clocks, the rotation R_cg from the gyro's axes to the camera's (``gyro_to_camera``), the
gyro's bias b and the rolling shutter's readout time. With the library's conventions
(docs/video.md) row v of frame n is exposed at t(n, v) = t_n + offset + v · readout / H on
the gyro's clock, the camera rotation is R(t) = `splines.integrate_gyro` of
ω_cam = R_cg (ω_gyro − b), and a direction seen at pixel x_a in frame a (row v_a) is seen
in frame b at

    x̂_b ~ K R(t_b(v_b))ᵀ R(t_a(v_a)) K⁻¹ x_a,

each point's time taken from its own observed row (Forssén and Ringaby's symmetric
transfer error, CVPR 2010): `transfer_errors` returns x̂_b − x_b and the reverse
x̂_a − x_a for every tracked point. A pure rotation explains these exactly; translation
(parallax) and mistracks do not, so the calibration minimises a robust loss of them.

`calibrate_gyro_camera` does it in three steps:

1. **Time offset, coarse**: for each pair the rotation angle that the tracks show
   (`track_rotations`: a rotation-only Kabsch fit of the bearing vectors K⁻¹x, which does
   not depend on R_cg) is compared with the gyro's rotation angle between the two frames'
   mid-exposure times shifted by each offset of a grid (± ``offset_range``, step
   ``offset_step``); the offset with the least squared difference wins. Angles are
   invariant under R_cg, so this step needs no axes.
2. **Axes, initial**: the per-pair rotation vectors of the tracks against the gyro's
   (integrated in the gyro's own axes at the coarse offset) give R_cg by an orthogonal
   Procrustes fit; that fit and the candidates (the 24 proper signed axis permutations by
   default, or the given ``initial_gyro_to_camera``) are scored by the robust cost and
   the best one starts step 3.
3. **Refinement**: offset, R_cg (a tangent update R_cg exp([δ]×) on the group), bias (3)
   and readout together, by an optimistix least-squares solver (Gauss–Newton, with
   Levenberg–Marquardt as the fallback: ``solver=``) on the robust transfer errors,
   with gradients by automatic differentiation through `integrate_gyro` and the spline.
   The readout is kept inside [0, ``readout_max``] (default: the median frame period)
   by the reparametrisation readout = readout_max · sigmoid(s). The unknowns are
   scaled (offset in ms, bias in units of 0.01 rad/s) so that a unit step moves the
   residuals by comparable amounts.

The robust loss acts on each point's 2-vector error e (in pixels) through the residual
r · √(2ρ(‖e‖)) / ‖e‖, so ½Σ‖residual‖² = Σρ: Cauchy ρ(e) = (c²/2) log(1 + e²/c²) (default,
c = ``loss_scale`` = 0.5 px, about twice a good tracker's noise: flow that a rotation does
not explain — parallax, a dashboard that moves with the camera, mistracks — then weighs
little; on the shared drive a scale of 2 px lets it pull R_cg by 1–2°) or Huber.

Uncertainties are the Gauss–Newton covariance σ² (JᵀJ)⁻¹ of the robust residuals at the
solution (σ² = their mean square per degree of freedom), carried to the physical
parameters by the reparametrisation's derivative. It treats the errors as independent,
which they are not quite (the points of a pair share one motion, and unexplained
parallax is correlated): read the σ's as a lower bound. A readout at its bound has a
σ near zero there by construction (the sigmoid's slope); the result says so through
``readout_at_bound``.

Bad input raises `ValueError` naming the argument: too few valid tracks (fewer than
`MIN_TRACKS` over fewer than `MIN_PAIRS` pairs with at least 3 tracks each), non-finite
or out-of-image track positions where the mask is set, frame times (with the offset
search and the readout) outside the gyro log, gyro times not strictly increasing,
non-finite rates. The calibration is a host-level function (it searches and chooses on
the host); its inner programs are compiled.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

import lie
from lie.camera import PinholeCamera

from .gyro import integrate_gyro
from .tracks import signed_permutations, track_rotations, transfer_errors

Array = jax.Array

__all__ = [
    "MIN_PAIRS",
    "MIN_TRACKS",
    "Calibration",
    "calibrate_gyro_camera",
]

#: The fewest valid tracks (over all pairs) the calibration accepts.
MIN_TRACKS = 20
#: The fewest pairs with at least 3 valid tracks each the calibration accepts.
MIN_PAIRS = 3

_OFFSET_SCALE = 1e-3  # the offset's unknown is in ms
_BIAS_SCALE = 1e-2  # the bias's unknown is in 0.01 rad/s
_LOSSES = ("cauchy", "huber", "linear")
_TRACK_BUCKET = 32  # tracks per pair and gyro rows are padded to multiples of these
_GYRO_BUCKET = 128


@dataclasses.dataclass(frozen=True)
class Calibration:
    """The result of `calibrate_gyro_camera` (host values, float64).

    Attributes:
        time_offset: seconds added to the frame times to get the gyro clock.
        readout: seconds from the first row's exposure to the last's.
        gyro_to_camera: R_cg, an `lie.SO3` of batch shape ().
        bias: (3,) rad/s in the gyro's axes.
        time_offset_sigma, readout_sigma: their 1σ (seconds).
        gyro_to_camera_sigma: (3,) 1σ of the tangent update δ (R_cg exp([δ]×)), rad.
        bias_sigma: (3,) rad/s.
        covariance: (8, 8) in the order (offset, readout, δ (3), bias (3)), SI units.
        cost: the final robust cost Σρ (px²).
        rms: the root mean square of the robust residuals (px) per valid error vector.
        iterations: the solver's steps.
        converged: the solver succeeded and every result is finite.
        readout_at_bound: the readout lies within 0.1 % of 0 or of `readout_max`.
        readout_max: the readout's upper bound (seconds).
        coarse_offset: the offset found by the coarse search (seconds).
        offset_grid, offset_curve: the coarse search's offsets and its squared angle
            differences (rad²), (G,) each.
        initial_gyro_to_camera: (3, 3), the candidate that started the refinement.
        valid_tracks: the number of valid tracks used.
    """

    time_offset: float
    readout: float
    gyro_to_camera: lie.SO3
    bias: np.ndarray
    time_offset_sigma: float
    readout_sigma: float
    gyro_to_camera_sigma: np.ndarray
    bias_sigma: np.ndarray
    covariance: np.ndarray
    cost: float
    rms: float
    iterations: int
    converged: bool
    readout_at_bound: bool
    readout_max: float
    coarse_offset: float
    offset_grid: np.ndarray
    offset_curve: np.ndarray
    initial_gyro_to_camera: np.ndarray
    valid_tracks: int

    def as_dict(self) -> dict[str, Any]:
        """The values as JSON-ready Python numbers and lists (no grid, no covariance)."""
        return {
            "time_offset_s": self.time_offset,
            "time_offset_sigma_s": self.time_offset_sigma,
            "readout_s": self.readout,
            "readout_sigma_s": self.readout_sigma,
            "readout_at_bound": self.readout_at_bound,
            "readout_max_s": self.readout_max,
            "gyro_to_camera": np.asarray(self.gyro_to_camera.as_matrix()).tolist(),
            "gyro_to_camera_sigma_rad": self.gyro_to_camera_sigma.tolist(),
            "gyro_bias": self.bias.tolist(),
            "gyro_bias_sigma": self.bias_sigma.tolist(),
            "coarse_time_offset_s": self.coarse_offset,
            "cost": self.cost,
            "rms_px": self.rms,
            "iterations": self.iterations,
            "converged": self.converged,
            "valid_tracks": self.valid_tracks,
        }


def _robust(err: Array, loss: str, scale: Array) -> Array:
    """Residual vectors whose ½‖·‖² is ρ(‖err‖) (err (..., 2))."""
    if loss == "linear":
        return err
    e2 = jnp.sum(err**2, axis=-1, keepdims=True)
    c2 = scale * scale
    if loss == "cauchy":
        small = e2 < 1e-6 * c2
        safe = jnp.where(small, c2, e2)
        ratio = jnp.where(small, 1.0 - e2 / (4.0 * c2), jnp.sqrt(c2 * jnp.log1p(safe / c2) / safe))
        return err * ratio
    inside = e2 <= c2  # Huber
    safe = jnp.where(inside, 4.0 * c2, e2)
    e = jnp.sqrt(safe)
    return err * jnp.where(inside, 1.0, jnp.sqrt(scale * (2.0 * e - scale)) / e)


def _unpack(y: Array, data: dict[str, Any]) -> tuple[Array, Array, lie.SO3, Array]:
    offset = data["offset0"] + _OFFSET_SCALE * y[0]
    readout = data["readout_max"] * jax.nn.sigmoid(y[1])
    r_cg = lie.SO3(wxyz=data["r_cg0"]) @ lie.SO3.exp(y[2:5])
    bias = _BIAS_SCALE * y[5:8]
    return offset, readout, r_cg, bias


def _residuals(y: Array, data: dict[str, Any], loss: str) -> Array:
    offset, readout, r_cg, bias = _unpack(y, data)
    spline = integrate_gyro(data["gyro_times"], data["gyro_rates"], gyro_to_camera=r_cg, bias=bias)
    err = transfer_errors(
        spline, data["points_a"], data["points_b"], data["times_a"], data["times_b"],
        data["camera"], readout, offset,
    )  # fmt: skip
    res = _robust(err, loss, data["loss_scale"])
    res = jnp.where(data["mask"][..., None, None], res, 0.0)
    return res.reshape(-1)


_residuals_compiled = lie.compilation.jit(_residuals)


_SOLVERS = ("levenberg-marquardt", "gauss-newton", "auto")


def _solve(y0, data, loss: str, rtol: float, atol: float, max_steps: int, method: str):
    def fn(y, args):
        return _residuals(y, args, loss)

    solver: Any = (
        optx.LevenbergMarquardt(rtol=rtol, atol=atol)
        if method == _SOLVERS[0]
        else optx.GaussNewton(rtol=rtol, atol=atol)
    )
    sol: Any = optx.least_squares(
        fn, solver, y0, args=data, max_steps=max_steps, throw=False,
        adjoint=optx.RecursiveCheckpointAdjoint(),
    )  # fmt: skip
    ok = sol.result == optx.RESULTS.successful
    return sol.value, sol.stats["num_steps"], ok


_solve_compiled = lie.compilation.jit(_solve, solver=True)


def _jacobian(y: np.ndarray, data: dict[str, Any], loss: str) -> np.ndarray:
    """Central differences of the compiled residuals (n, 8), step 1e-4 in the scaled
    unknowns (one program for the candidates, the solution and the covariance)."""
    h = 1e-4 if np.dtype(y.dtype) == np.float64 else 1e-2
    cols = []
    for i in range(y.shape[0]):
        e = np.zeros_like(y)
        e[i] = h
        plus = _residuals_compiled(jnp.asarray(y + e), data, loss)
        minus = _residuals_compiled(jnp.asarray(y - e), data, loss)
        cols.append((np.asarray(plus, np.float64) - np.asarray(minus, np.float64)) / (2 * h))
    return np.stack(cols, axis=-1)


def _gyro_rotations(spline: Any, times_a: np.ndarray, times_b: np.ndarray) -> np.ndarray:
    """Rotation vectors log(R(t_a)ᵀR(t_b)) (…, 3) of a spline, as float64."""
    shape = times_a.shape
    dtype = spline.keys.dtype
    ra = spline(jnp.asarray(times_a.reshape(-1), dtype))
    rb = spline(jnp.asarray(times_b.reshape(-1), dtype))
    return np.asarray((ra.inverse() @ rb).log(), np.float64).reshape(*shape, 3)


def _procrustes(r_vis: np.ndarray, r_gyro: np.ndarray) -> np.ndarray:
    """R minimising Σ‖r_vis − R r_gyro‖² over proper rotations."""
    u, _, vt = np.linalg.svd(r_vis.T @ r_gyro)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def _padded_gyro(t: np.ndarray, r: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """The rows extended to a multiple of `_GYRO_BUCKET` by still rows after the last
    (never reached: the frame times were checked against the real rows)."""
    extra = (-t.shape[0]) % _GYRO_BUCKET
    t_pad = t[-1] + step * np.arange(1, extra + 1)
    return np.concatenate([t, t_pad]), np.concatenate([r, np.zeros((extra, 3), r.dtype)])


def _check_tracks(points_a: Any, points_b: Any, mask: Any, camera: PinholeCamera):
    pa = np.asarray(points_a, np.float64)
    pb = np.asarray(points_b, np.float64)
    if pa.ndim != 3 or pa.shape[-1] != 2:
        raise ValueError(f"`points_a` must have shape (P, M, 2), got {pa.shape}")
    if pb.shape != pa.shape:
        raise ValueError(f"`points_b` must have the shape of `points_a` {pa.shape}, got {pb.shape}")
    m = np.ones(pa.shape[:2], bool) if mask is None else np.asarray(mask)
    if m.shape != pa.shape[:2] or m.dtype != bool:
        raise ValueError(
            f"`mask` must be a bool array of shape {pa.shape[:2]}, got {m.dtype}{m.shape}"
        )
    lo = np.array([-0.5, -0.5])
    hi = np.array([camera.width - 0.5, camera.height - 0.5])
    for name, p in (("points_a", pa), ("points_b", pb)):
        bad_value = m & ~np.all(np.isfinite(p), axis=-1)
        if np.any(bad_value):
            i, j = np.argwhere(bad_value)[0]
            raise ValueError(
                f"`{name}` must be finite where `mask` is set, got {p[i, j]} at [{i}, {j}]"
            )
        outside = m & np.any((p < lo) | (p > hi), axis=-1)
        if np.any(outside):
            i, j = np.argwhere(outside)[0]
            raise ValueError(
                f"`{name}` must lie in the camera's {camera.width} × {camera.height} image "
                f"([-0.5, {camera.width - 0.5}] × [-0.5, {camera.height - 0.5}]), got {p[i, j]} "
                f"at [{i}, {j}]"
            )
    per_pair = m.sum(axis=1)
    good_pairs = int(np.sum(per_pair >= 3))
    if m.sum() < MIN_TRACKS or good_pairs < MIN_PAIRS:
        raise ValueError(
            f"`mask`: too few tracks for the calibration: {int(m.sum())} valid tracks in "
            f"{good_pairs} pairs with at least 3; need at least {MIN_TRACKS} tracks and "
            f"{MIN_PAIRS} such pairs"
        )
    safe = np.array([camera.width / 2.0, camera.height / 2.0])
    pa = np.where(m[..., None], pa, safe)
    pb = np.where(m[..., None], pb, safe)
    return pa, pb, m


def _check_gyro(gyro_times: Any, gyro_rates: Any) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(gyro_times, np.float64)
    r = np.asarray(gyro_rates)
    if t.ndim != 1 or t.shape[0] < 2:
        raise ValueError(f"`gyro_times` must have shape (N,) with N ≥ 2, got {t.shape}")
    if r.shape != (t.shape[0], 3):
        raise ValueError(f"`gyro_rates` must have shape ({t.shape[0]}, 3), got {r.shape}")
    bad = ~np.isfinite(t)
    if np.any(bad):
        raise ValueError(f"`gyro_times` must be finite, got {t[bad][0]} at row {np.argmax(bad)}")
    step = np.diff(t)
    if np.any(step <= 0):
        i = int(np.argmax(step <= 0)) + 1
        raise ValueError(
            f"`gyro_times` must increase strictly, got {t[i]} after {t[i - 1]} at row {i}"
        )
    bad_rate = ~np.all(np.isfinite(r), axis=-1)
    if np.any(bad_rate):
        i = int(np.argmax(bad_rate))
        raise ValueError(f"`gyro_rates` must be finite, got {r[i].tolist()} at row {i}")
    return t, r


def calibrate_gyro_camera(
    points_a: Any,
    points_b: Any,
    mask: Any,
    frame_times: Any,
    gyro_times: Any,
    gyro_rates: Any,
    camera: PinholeCamera,
    *,
    initial_gyro_to_camera: lie.SO3 | Any | None = None,
    offset_range: float = 0.1,
    offset_step: float = 5e-4,
    readout_max: float | None = None,
    loss: str = "cauchy",
    loss_scale: float = 0.5,
    refine: bool = True,
    rtol: float = 1e-7,
    atol: float = 1e-7,
    max_steps: int = 100,
    solver: str = "auto",
    dtype: Any = None,
) -> Calibration:
    """Estimates time offset, gyro-to-camera rotation, gyro bias and readout from tracks.

    The module's docstring gives the three steps (coarse offset search, initial axes,
    robust Levenberg–Marquardt refinement) and the conventions.

    Arguments:
        points_a, points_b: (P, M, 2) pixel positions (u, v) of up to M tracks between
            consecutive frames: pair p is frame p → frame p + 1 (a padded layout; pad
            entries are ignored through `mask`).
        mask: (P, M) bool, True for a valid track, or None (all valid).
        frame_times: (P + 1,) the frames' start times (seconds, the frames' clock).
        gyro_times: (N,) seconds, strictly increasing; the same clock up to the offset.
        gyro_rates: (N, 3) rad/s in the gyro's axes.
        camera: the `lie.camera.PinholeCamera` of the frames (its size bounds the tracks).
        initial_gyro_to_camera: an `lie.SO3` or (3, 3) matrix to start from; None (default)
            tries the 24 proper signed axis permutations. Either way the Procrustes fit of
            the per-pair rotations is scored beside it and the lower robust cost starts
            the refinement.
        offset_range: the coarse search covers ± this (seconds, default 0.1).
        offset_step: the coarse search's grid step (seconds, default 0.5 ms).
        readout_max: the readout's upper bound (default: the median frame period).
        loss: ``"cauchy"`` (default), ``"huber"`` or ``"linear"`` (plain least squares).
        loss_scale: the robust loss's scale in pixels (default 0.5).
        refine: run step 3; False returns the initial estimate (coarse offset, the chosen
            start of R_cg, zero bias, readout_max / 2) with NaN σ's, ``iterations`` 0 and
            ``converged`` False.
        rtol, atol, max_steps: the solver's tolerances and step limit.
        solver: optimistix's ``"gauss-newton"`` (a smaller program than
            Levenberg–Marquardt's: it compiles in about 60 % of the time, and from the
            start of step 2 it converges to the same point), ``"levenberg-marquardt"``, or
            ``"auto"`` (default): Gauss–Newton, and Levenberg–Marquardt from the same
            start when Gauss–Newton does not converge to a finite point of lower cost.
        dtype: the working float dtype (default: jax's default float; times are taken
            relative to the first frame in float64 first, so float32 keeps about 0.1 µs).

    Returns:
        A `Calibration`.

    Raises:
        ValueError: bad tracks, too few tracks, frame times outside the gyro log, bad gyro
            rows, or bad options, naming the argument.
    """
    if not isinstance(camera, PinholeCamera):
        raise TypeError(f"`camera` must be a lie.camera.PinholeCamera, got {type(camera).__name__}")
    if solver not in _SOLVERS:
        raise ValueError(f"`solver` must be one of {_SOLVERS}, got {solver!r}")
    if loss not in _LOSSES:
        raise ValueError(f"`loss` must be one of {_LOSSES}, got {loss!r}")
    if not (np.isfinite(loss_scale) and loss_scale > 0):
        raise ValueError(f"`loss_scale` must be finite and > 0, got {loss_scale!r}")
    if not (np.isfinite(offset_range) and offset_range >= 0):
        raise ValueError(f"`offset_range` must be finite and ≥ 0, got {offset_range!r}")
    if not (np.isfinite(offset_step) and offset_step > 0):
        raise ValueError(f"`offset_step` must be finite and > 0, got {offset_step!r}")
    pa, pb, m = _check_tracks(points_a, points_b, mask, camera)
    ft = np.asarray(frame_times, np.float64)
    if ft.shape != (pa.shape[0] + 1,):
        raise ValueError(
            f"`frame_times` must have shape ({pa.shape[0] + 1},) (P + 1), got {ft.shape}"
        )
    if not np.all(np.isfinite(ft)) or np.any(np.diff(ft) <= 0):
        raise ValueError("`frame_times` must be finite and strictly increasing")
    gt, gr = _check_gyro(gyro_times, gyro_rates)
    period = float(np.median(np.diff(ft)))
    ro_max = period if readout_max is None else float(readout_max)
    if not (np.isfinite(ro_max) and 0 < ro_max <= 1.01 * period):
        raise ValueError(
            f"`readout_max` must lie in (0, {1.01 * period}] (the median frame period, 1 % "
            f"tolerance), got {readout_max!r}"
        )
    lo, hi = ft[0] - offset_range, ft[-1] + offset_range + ro_max
    if lo < gt[0] or hi > gt[-1]:
        raise ValueError(
            f"`frame_times` with the offset search (± {offset_range} s) and the readout need "
            f"gyro rows over [{lo}, {hi}]; `gyro_times` covers [{gt[0]}, {gt[-1]}]"
        )
    dt = jnp.dtype(lie.arrays.default_float() if dtype is None else dtype)
    scale = float(loss_scale)
    # The gyro rows the search and the refinement can reach, times relative to frame 0.
    step = float(np.median(np.diff(gt)))
    keep = (gt >= lo - 3 * step) & (gt <= hi + 3 * step)
    first, last = (
        max(int(np.argmax(keep)) - 1, 0),
        min(len(gt) - int(np.argmax(keep[::-1])), len(gt)),
    )
    t_pad, r_pad = _padded_gyro(gt[first:last] - ft[0], gr[first:last], step)
    g_t, g_r = jnp.asarray(t_pad, dt), jnp.asarray(r_pad, dt)
    rel = ft - ft[0]
    times_a, times_b = jnp.asarray(rel[:-1], dt), jnp.asarray(rel[1:], dt)
    cam = jax.tree.map(lambda x: jnp.asarray(x, dt) if isinstance(x, jax.Array) else x, camera)
    pad = (-pa.shape[1]) % _TRACK_BUCKET  # padded tracks: one compiled program for more sizes
    pa_j = jnp.asarray(np.pad(pa, ((0, 0), (0, pad), (0, 0)), mode="edge"), dt)
    pb_j = jnp.asarray(np.pad(pb, ((0, 0), (0, pad), (0, 0)), mode="edge"), dt)
    m_j = jnp.asarray(np.pad(m, ((0, 0), (0, pad))))

    # 1. Coarse offset: gyro angles against the tracks' angles.
    r_vis = track_rotations(pa, pb, m, camera)
    good = m.sum(axis=1) >= 3
    theta_vis = np.linalg.norm(np.where(good[:, None], r_vis, 0.0), axis=-1)
    plain = integrate_gyro(g_t, g_r)
    grid = np.arange(-offset_range, offset_range + 0.5 * offset_step, offset_step)
    mid = 0.5 * ro_max
    ta, tb = rel[None, :-1] + grid[:, None] + mid, rel[None, 1:] + grid[:, None] + mid
    theta_g = np.linalg.norm(_gyro_rotations(plain, ta, tb), axis=-1)
    curve = np.sum((theta_g - theta_vis) ** 2 * good, axis=1)
    coarse = float(grid[int(np.argmin(curve))])

    # 2. Initial axes: the Procrustes fit beside the candidates, scored by the robust cost.
    r_gyro = _gyro_rotations(plain, rel[:-1] + coarse + mid, rel[1:] + coarse + mid)
    fit = _procrustes(r_vis[good], r_gyro[good])
    if initial_gyro_to_camera is None:
        given = signed_permutations()
    elif isinstance(initial_gyro_to_camera, lie.SO3):
        given = np.asarray(initial_gyro_to_camera.as_matrix(), np.float64)[None]
    else:
        given = np.asarray(initial_gyro_to_camera, np.float64).reshape(1, 3, 3)
    candidates = np.concatenate([given, fit[None]])
    quats = lie.SO3.from_matrix(jnp.asarray(candidates, dt), project=True).wxyz
    data = {
        "offset0": jnp.asarray(coarse, dt),
        "readout_max": jnp.asarray(ro_max, dt),
        "r_cg0": quats[0],
        "gyro_times": g_t,
        "gyro_rates": g_r,
        "points_a": pa_j,
        "points_b": pb_j,
        "times_a": times_a,
        "times_b": times_b,
        "mask": m_j,
        "camera": cam,
        "loss_scale": jnp.asarray(scale, dt),
    }
    y0 = jnp.zeros((8,), dt)
    costs = [
        0.5 * float(jnp.sum(_residuals_compiled(y0, {**data, "r_cg0": q}, loss) ** 2))
        for q in quats
    ]
    best = int(np.nanargmin(costs))
    data["r_cg0"] = quats[best]

    # 3. Refinement and covariance.
    if not refine:
        res = np.asarray(_residuals_compiled(y0, data, loss), np.float64)
        nan = np.full((res.shape[0], 8), np.nan)
        return _result(y0, 0, False, nan, res, data, m, candidates[best], coarse, grid, curve)
    y, steps, ok = _solve_compiled(y0, data, loss, float(rtol), float(atol), int(max_steps), solver)
    y_host = np.asarray(y)
    res = np.asarray(_residuals_compiled(y, data, loss), np.float64)
    jac = _jacobian(y_host, data, loss)
    return _result(y, steps, ok, jac, res, data, m, candidates[best], coarse, grid, curve)


def _result(y, steps, ok, jac, res, data, m, initial, coarse, grid, curve) -> Calibration:
    offset_j, readout_j, r_cg_j, bias_j = _unpack(y, data)
    y64 = np.asarray(y, np.float64)
    j = np.asarray(jac, np.float64)
    r = np.asarray(res, np.float64)
    n_err = 4 * int(m.sum())  # two 2-vectors per track
    dof = max(n_err - 8, 1)
    sigma2 = float(r @ r) / dof
    try:
        cov_y = sigma2 * np.linalg.inv(j.T @ j)
    except np.linalg.LinAlgError:
        cov_y = np.full((8, 8), np.inf)
    ro_max = float(data["readout_max"])
    s = 1.0 / (1.0 + np.exp(-y64[1]))
    scale = np.array([_OFFSET_SCALE, ro_max * s * (1 - s), 1, 1, 1, *([_BIAS_SCALE] * 3)])
    cov = cov_y * scale[:, None] * scale[None, :]
    sd = np.sqrt(np.abs(np.diag(cov)))
    values = np.concatenate(
        [np.ravel(offset_j), np.ravel(readout_j), np.ravel(r_cg_j.wxyz), np.ravel(bias_j)]
    )
    finite = bool(np.all(np.isfinite(values)) and np.all(np.isfinite(r)) and np.all(np.isfinite(j)))
    readout = float(readout_j)
    return Calibration(
        time_offset=float(offset_j),
        readout=readout,
        gyro_to_camera=r_cg_j,
        bias=np.asarray(bias_j, np.float64),
        time_offset_sigma=float(sd[0]),
        readout_sigma=float(sd[1]),
        gyro_to_camera_sigma=sd[2:5],
        bias_sigma=sd[5:8],
        covariance=cov,
        cost=0.5 * float(r @ r),
        rms=float(np.sqrt(float(r @ r) / max(n_err, 1))),
        iterations=int(steps),
        converged=bool(ok) and finite,
        readout_at_bound=bool(readout < 1e-3 * ro_max or readout > (1 - 1e-3) * ro_max),
        readout_max=ro_max,
        coarse_offset=coarse,
        offset_grid=grid,
        offset_curve=curve,
        initial_gyro_to_camera=initial,
        valid_tracks=int(m.sum()),
    )


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
