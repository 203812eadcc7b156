"""Gyroscope rates → a continuous camera rotation R(t): `integrate_gyro`, `read_gyro`.

A gyroscope reports body angular rates ω_gyro,i at times t_i in its own axes. In the
camera's axes (x right, y down, z forward) the rate is

    ω_cam,i = R_cg (ω_gyro,i − b)

with R_cg = ``gyro_to_camera`` (a proper rotation) and the bias b in the gyro's axes, and
the camera → world rotation obeys Ṙ = R[ω_cam]× (the library's body-frame convention):
R(t + dt) = R(t) exp([ω_cam dt]×).

`integrate_gyro` keys R_i at every sample time by a cumulative product of per-interval
increments, R_{i+1} = R_i exp([φ_i]×), and returns the piecewise slerp through the keys
(`splines.Slerp`): on each interval that is exactly the motion at the constant rate
φ_i/h_i, so the spline is evaluable (and differentiable) at any time on the gyro clock.
The increment φ_i over the interval [t_i, t_{i+1}] (h_i = t_{i+1} − t_i):

- ``method="linear"`` (default): the rate taken as varying linearly between its samples,
  and the rotation over the interval from the first two terms of its Magnus expansion,
  φ_i = h_i (ω_i + ω_{i+1})/2 + h_i² (ω_i × ω_{i+1})/12: the trapezoid rule plus the
  coning correction (the rotation that a rate turning its axis within the interval
  adds). For the linear rate the error per interval is of third order in
  h‖ω‖ and ‖ω_{i+1} − ω_i‖ together (about 1e-14 rad per 2.4 ms interval at 1 rad/s);
  for a smooth rate the integration is second order in h (the trapezoid rule's
  h³ω̈/12 per interval remains), against first order for a held rate. Neither end of an
  interval is favoured, so the rule adds no time shift of its own.
- ``method="hold"``: each rate held over its sample interval, φ_i = h_i ω_i (zero-order
  hold, the rate at t_i until t_{i+1}: first order, and a time shift of half a sample
  interval, h/2 ≈ 1.2 ms at 412 Hz, against the linear rule). For comparison with tools
  that integrate this way.

The product is a sequential scan of quaternion products on the CPU (the fastest there)
and a parallel prefix product (``jax.lax.associative_scan``) on accelerators,
renormalised at the end (its speed on a whole recording's log: docs/video.md).

Input rules (the library's two-sided convention, docs/bad_input.md). Concrete input is
checked on the host, with errors that name the row (0-based: row i is line i + 1 of a
file): times not finite or not strictly increasing (a repeated or decreasing stamp), a
step longer than ``max_gap`` (default 5 median steps: up to three dropped samples are
bridged by the linear rate, a longer gap is refused, since what the camera did during it
is unknown), non-finite rates. Under ``jit`` (traced times or rates) nothing can raise:
the spline is NaN on every interval that a gap or a non-finite rate touches, and the
integration goes on past it with no rotation over that interval (``gaps="nan"`` does the
same on concrete input). Rotations relative to each other on the same side of such an
interval stay right; across it they lack the interval's unknown rotation.
"""

from __future__ import annotations

import os
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

import lie
from lie import quaternion as quat
from lie.compilation import jit

from .piecewise import Slerp

__all__ = ["DEFAULT_GAP_STEPS", "METHODS", "integrate_gyro", "read_gyro"]

#: The integration rules of `integrate_gyro`, the default first.
METHODS = ("linear", "hold")

#: The default ``max_gap`` of `integrate_gyro`, in median sample steps.
DEFAULT_GAP_STEPS = 5.0


def _row_error(name: str, what: str, row: int, detail: str) -> ValueError:
    return ValueError(f"`{name}` {what} at row {row} (line {row + 1} of a file): {detail}")


def _check_times_host(t: np.ndarray, max_gap: Any, gaps: str) -> tuple[np.ndarray, float]:
    """Concrete times: finite, strictly increasing; the gap mask (N − 1,) and the bound."""
    bad = ~np.isfinite(t)
    if bad.any():
        i = int(np.argmax(bad))
        raise _row_error("times", "must be finite", i, f"times[{i}] = {float(t[i])!r}")
    step = np.diff(t)
    down = step <= 0
    if down.any():
        i = int(np.argmax(down)) + 1
        kind = "repeats" if step[i - 1] == 0 else "goes back from"
        raise _row_error(
            "times",
            "must be strictly increasing",
            i,
            f"times[{i}] = {float(t[i])!r} {kind} times[{i - 1}] = {float(t[i - 1])!r}",
        )
    bound = _gap_bound_host(step, max_gap)
    gap = step > bound
    if gap.any() and gaps == "raise":
        i = int(np.argmax(gap)) + 1
        raise _row_error(
            "times",
            "has a gap",
            i,
            f"times[{i}] − times[{i - 1}] = {float(step[i - 1]):.6g} s exceeds max_gap = "
            f"{bound:.6g} s (median step {float(np.median(step)):.6g} s). Integrate the rows "
            f"on either side separately (e.g. times[:{i}]), pass a larger `max_gap` to bridge "
            'it, or gaps="nan" for a spline that is NaN inside it',
        )
    return gap, bound


def _gap_bound_host(step: np.ndarray, max_gap: Any) -> float:
    if max_gap is None:
        return float(DEFAULT_GAP_STEPS * np.median(step))
    return float(max_gap)


def _check_rates_host(r: np.ndarray) -> None:
    bad = ~np.all(np.isfinite(r), axis=-1)
    if bad.any():
        i = int(np.argmax(bad))
        raise _row_error("rates", "must be finite", i, f"rates[{i}] = {r[i].tolist()!r}")


def _check_max_gap(max_gap: Any) -> None:
    if max_gap is None:
        return
    if lie.checks.is_concrete(max_gap):
        g = np.asarray(max_gap, np.float64)
        if g.shape != () or not (g > 0):
            raise ValueError(f"`max_gap` must be a positive number of seconds, got {max_gap!r}")


@jit
def _integrate(
    dt: Array,
    rates: Array,
    q_cg: Array,
    bias: Array,
    q0: Array,
    gap: Array,
    linear: bool,
) -> tuple[Array, Array]:
    """Keys (N, 4) and the mask of unusable intervals (N − 1,) from steps dt (N − 1,)."""
    q_cg = jnp.broadcast_to(q_cg[None, :], (rates.shape[0], 4))
    w = quat.rotate(q_cg, rates - bias[None, :])  # ω_cam,i, (N, 3)
    h = dt[:, None]
    if linear:
        w0, w1 = w[:-1], w[1:]
        phi = 0.5 * h * (w0 + w1) + (h * h / 12.0) * jnp.cross(w0, w1)
    else:
        phi = h * w[:-1]
    bad = gap | ~jnp.all(jnp.isfinite(phi), axis=-1)
    phi = jnp.where(bad[:, None], jnp.zeros_like(phi), phi)  # continue past a bad interval
    steps = jnp.concatenate([q0[None, :], quat.exp(phi)], axis=0)
    return quat.normalize(_cumulative_product(steps)), bad


def _cumulative_product(steps: Array) -> Array:
    """q_0 ⊗ q_1 ⊗ … ⊗ q_i for every i of quaternions (N, 4).

    On the CPU a sequential ``lax.scan`` (it compiles and runs faster there than the
    parallel prefix product, docs/video.md); on accelerators the parallel prefix product
    (``lax.associative_scan``, log₂ N deep), where a sequential loop pays a launch per
    step. Chosen by the default backend, fixed per process.
    """
    if jax.default_backend() != "cpu":
        return jax.lax.associative_scan(quat.multiply, steps)

    def body(c, q):
        c = quat.multiply(c, q)
        return c, c

    _, rest = jax.lax.scan(body, steps[0], steps[1:])
    return jnp.concatenate([steps[:1], rest])


def _with_nan_intervals(spline: Slerp, bad: Array) -> Slerp:
    """The spline with NaN data on the intervals marked `bad` (N − 1,)."""
    table = spline._table
    data = jnp.where(bad[:, None], jnp.nan, table[:, 2:])
    new_table = jnp.concatenate([table[:, :2], data], axis=-1)
    return eqx.tree_at(lambda s: s._table, spline, new_table)


def integrate_gyro(
    times: ArrayLike,
    rates: ArrayLike,
    *,
    gyro_to_camera: lie.SO3 | None = None,
    bias: ArrayLike | None = None,
    initial: lie.SO3 | None = None,
    method: str = "linear",
    max_gap: Any = None,
    gaps: str = "raise",
    extrapolate: str = "nan",
) -> Slerp:
    """Integrates gyroscope rates into camera → world rotations R(t), a `splines.Slerp`.

    R(t_0) = ``initial``, R_{i+1} = R_i exp([φ_i]×) with φ_i the rotation over
    [t_i, t_{i+1}] at the camera-frame rate ω_cam = R_cg (ω_gyro − b) (the module's
    docstring gives the rules), and the piecewise slerp between the keys. Differentiable
    with respect to `rates`, `bias`, `gyro_to_camera`, `initial` and the evaluation time
    (so a time offset added to the frame times); works under `jit` and `vmap`.

    Arguments:
        times: sample times in seconds, shape (N,), N ≥ 2, strictly increasing. Concrete
            float64 times keep their resolution (the spline's `t_ref` is the first time);
            traced times are used as given (pass offsets from a reference of your own,
            then evaluate at offsets too). In float32 the spacing of the offsets must
            survive rounding (`splines.Slerp`'s rule): a long log needs float64 rates, or
            a slice of the rows around the times you need.
        rates: angular rates in rad/s in the gyroscope's axes, shape (N, 3); their float
            dtype is the spline's.
        gyro_to_camera: R_cg, an `SO3` of batch shape () (default: the identity).
        bias: b, the gyro's rate offset in its own axes, shape (3,) (default zeros).
        initial: R(t_0), an `SO3` of batch shape () (default: the identity).
        method: ``"linear"`` (default; the rate linear between samples: trapezoid plus
            coning term) or ``"hold"`` (each rate held over its interval).
        max_gap: the longest accepted step in seconds (default: 5 × the median step).
        gaps: on concrete times with a step longer than `max_gap`: ``"raise"`` (default,
            a `ValueError` naming the row) or ``"nan"`` (the spline is NaN inside it).
            Traced times always get ``"nan"``'s handling.
        extrapolate: outside [t_0, t_{N−1}], as for `splines.Slerp` (default ``"nan"``).

    Returns:
        A `splines.Slerp` of `SO3` keys R_i at `times` (batch shape (N,) keys, spline batch
        shape ()); ``spline(t)`` is R(t), ``spline.angular_velocity(t)`` the camera-frame
        rate of the interval containing t.

    Raises:
        ValueError: wrong shapes or options (also under `jit`); on concrete input, times
            not finite, repeated, decreasing or with a gap (`gaps="raise"`), or rates not
            finite, naming the row.
    """
    if method not in METHODS:
        raise ValueError(f"`method` must be one of {METHODS}, got {method!r}")
    if gaps not in ("raise", "nan"):
        raise ValueError(f"`gaps` must be 'raise' or 'nan', got {gaps!r}")
    _check_max_gap(max_gap)
    r = lie.checks.as_float_array(rates, "rates", (3,))
    if r.ndim != 2 or r.shape[0] < 2:
        raise ValueError(f"`rates` must have shape (N, 3) with N ≥ 2, got {tuple(r.shape)}")
    n = r.shape[0]
    dtype = r.dtype
    if lie.checks.is_concrete(rates):
        _check_rates_host(np.asarray(rates))
    if lie.checks.is_concrete(times):
        t = np.asarray(times)
        if t.dtype.kind not in "fiu":
            raise ValueError(f"`times` must be real, got dtype {t.dtype}")
        t = np.asarray(t, np.float64)
        if t.shape != (n,):
            raise ValueError(f"`times` must have shape ({n},) to match `rates`, got {t.shape}")
        gap_host, _ = _check_times_host(t, max_gap, gaps)
        dt = jax.device_put(np.diff(t).astype(dtype))
        gap = jax.device_put(gap_host)
    else:
        tt = jnp.asarray(times)
        if tt.shape != (n,) or not jnp.issubdtype(tt.dtype, jnp.floating):
            raise ValueError(
                f"`times` must be a float array of shape ({n},), got {tt.dtype}{tuple(tt.shape)}"
            )
        # Key times kept non-decreasing (a running maximum), so that the segment lookup
        # stays well defined; every interval whose step is not positive, was changed by
        # that, or exceeds the bound is NaN.
        knots = jax.lax.cummax(tt)
        step = jnp.diff(tt)
        bound = DEFAULT_GAP_STEPS * jnp.median(step) if max_gap is None else max_gap
        gap = ~(step > 0) | (jnp.diff(knots) != step) | (step > bound)
        dt = jnp.where(gap, jnp.ones_like(step), step).astype(dtype)
    q_cg = _rotation(gyro_to_camera, "gyro_to_camera", dtype)
    q0 = _rotation(initial, "initial", dtype)
    b = jnp.zeros((3,), dtype) if bias is None else lie.checks.as_float_array(bias, "bias", (3,))
    if b.shape != (3,):
        raise ValueError(f"`bias` must have shape (3,), got {tuple(b.shape)}")
    if lie.checks.is_concrete(b) and not np.all(np.isfinite(np.asarray(b))):
        raise ValueError(f"`bias` must be finite, got {np.asarray(b).tolist()!r}")
    keys, bad = _integrate(dt, r, q_cg, b.astype(dtype), q0, gap, method == "linear")
    times_out: Any = t if lie.checks.is_concrete(times) else knots
    spline = Slerp(times_out, lie.SO3(wxyz=keys), extrapolate=extrapolate)
    if lie.checks.is_concrete(bad) and not np.any(np.asarray(bad)):
        return spline
    return _with_nan_intervals(spline, bad)


def _rotation(g: Any, name: str, dtype: Any) -> Array:
    """The quaternion (4,) of an optional scalar `SO3` argument (identity by default)."""
    if g is None:
        return jnp.asarray([1.0, 0.0, 0.0, 0.0], dtype)
    if not isinstance(g, lie.SO3):
        raise ValueError(f"`{name}` must be a lie.SO3, got {type(g).__name__}")
    if g.batch_shape != ():
        raise ValueError(f"`{name}` must have batch shape (), got {g.batch_shape}")
    q = g.wxyz.astype(dtype)
    if lie.checks.is_concrete(q) and not np.all(np.isfinite(np.asarray(q))):
        raise ValueError(f"`{name}` must be finite, got {np.asarray(q).tolist()!r}")
    return q


def read_gyro(path: str | os.PathLike, *, columns: str = "wx,wy,wz,t") -> tuple[Any, Any]:
    """Reads a comma-separated gyroscope log: one sample a line.

    Arguments:
        path: the file.
        columns: the order of the four columns, a comma-separated permutation of
            ``wx, wy, wz, t`` (default ``"wx,wy,wz,t"``: rates in rad/s, then the time in
            seconds).

    Returns:
        (times, rates): float64 numpy arrays of shapes (N,) and (N, 3), in file order (not
        checked: `integrate_gyro` checks them and names the row).

    Raises:
        ValueError: `columns` not a permutation of the four names, or a line that is not
            four numbers (naming the line).
    """
    names = [c.strip() for c in columns.split(",")]
    if sorted(names) != ["t", "wx", "wy", "wz"]:
        raise ValueError(f"`columns` must order 'wx', 'wy', 'wz', 't', got {columns!r}")
    rows = []
    with open(path, encoding="utf-8") as f:
        for k, line in enumerate(f, start=1):
            text = line.strip()
            if not text:
                continue
            parts = text.split(",")
            try:
                if len(parts) != 4:
                    raise ValueError
                rows.append([float(p) for p in parts])
            except ValueError:
                raise ValueError(
                    f"{os.fspath(path)!s}, line {k}: expected four comma-separated numbers "
                    f"({columns}), got {text[:80]!r}"
                ) from None
    data = np.asarray(rows, np.float64).reshape(-1, 4)
    idx = {name: i for i, name in enumerate(names)}
    times = data[:, idx["t"]]
    rates = data[:, [idx["wx"], idx["wy"], idx["wz"]]]
    return times, rates


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
