"""The alignment fits' formulas, written once for numpy and jax.numpy, and when a fit is
degenerate.

`lie.align` runs them as compiled, differentiable programs (jax.numpy); the offset search
of `lie.offset` runs them batched over candidate offsets on the host (numpy).

**Degeneracy, relative to the data's scale.** A fit of y ≈ s R x + t is undetermined when
a point set has no spread, when it lies on one line along the gravity axis (the yaw fit
sees only the components across it), or when the two sets are uncorrelated (their
cross-covariance vanishes: every rotation fits alike). None of these is ever exactly zero
in floating point: centring points at 1e6 leaves rounding of about 1e6·ε. So the spread
σ = √(Σ w̄ ‖x − x̄‖²) (across the axis for the yaw) is compared with the magnitude
r = √(Σ w̄ ‖x‖²) of the same points: degenerate when σ ≤ `COINCIDE_ULPS`·ε·r, with ε the
machine epsilon of the data's dtype; and the cross-covariance's largest singular value
(the yaw fit's |(sin, cos) part|) is compared with σ_x σ_y by the same factor.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

#: The alignment methods of `lie.align.align`.
ALIGNMENTS = ("se3", "sim3", "origin", "4dof", "none")

#: The spread below which points count as coinciding, in units of ε·magnitude (ε the
#: machine epsilon of the data's dtype): 100, far above the rounding of centring them
#: and far below any measured spread (1.2e-5 of the magnitude in float32, 2.2e-14 in
#: float64).
COINCIDE_ULPS = 100


def aligned_count(n: Any, total: int, name: str) -> int:
    """How many leading poses an alignment uses: all `total` for ``n=None``, else
    min(n, total); a non-integer or non-positive `n` is refused, naming the argument."""
    if n is None:
        return total
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1:
        raise ValueError(f"`{name}` must be a positive integer or None, got {n!r}")
    return min(int(n), total)


def relative_tolerance(dtype: Any) -> float:
    """`COINCIDE_ULPS`·ε of `dtype` (float32 or narrower: float32's ε)."""
    dt = np.dtype(dtype)
    eps = float(np.finfo(np.float32 if dt.itemsize <= 4 else dt).eps)
    return COINCIDE_ULPS * eps


def _centre(xp: Any, wn: Any, x: Any) -> tuple[Any, Any]:
    m = xp.sum(wn[..., None] * x, axis=-2)
    return m, x - m[..., None, :]


def _like(xp: Any, g: Any, c: Any) -> Any:
    """The axis g (3,) with as many (leading, unit) axes as c (JAX refuses rank promotion)."""
    return xp.reshape(g, (1,) * (c.ndim - 1) + (3,))


def _across(xp: Any, c: Any, g: Any) -> Any:
    """The components of c (..., N, 3) perpendicular to the unit axis g (3,)."""
    g = _like(xp, g, c)
    return c - xp.sum(c * g, axis=-1, keepdims=True) * g


def spread_and_size(xp: Any, x: Any, wn: Any, g: Any = None) -> tuple[Any, Any]:
    """(σ, r): the weighted spread of x (..., N, 3) about its centroid (across the unit
    axis g when given) and its weighted RMS magnitude; wn (..., N) sums to one."""
    _, c = _centre(xp, wn, x)
    if g is not None:
        c = _across(xp, c, g)
    spread = xp.sqrt(xp.sum(wn * xp.sum(c * c, axis=-1), axis=-1))
    size = xp.sqrt(xp.sum(wn * xp.sum(x * x, axis=-1), axis=-1))
    return spread, size


def umeyama_core(xp: Any, x: Any, y: Any, w: Any, with_scale: bool):
    """Weighted Umeyama fit of y ≈ s R x + t, batched over leading axes; xp is numpy or
    jax.numpy (one formula for the differentiable fit and the host-side offset search).

    x, y: (..., N, 3); w: (..., N), non-negative with a positive sum.
    Returns (R (..., 3, 3), t (..., 3), s (...,), singular values (..., 3)).
    """
    wn = w / xp.sum(w, axis=-1, keepdims=True)
    mx, xc = _centre(xp, wn, x)
    my, yc = _centre(xp, wn, y)
    cov = xp.swapaxes(wn[..., None] * yc, -1, -2) @ xc  # Σ w (y − ȳ)(x − x̄)ᵀ
    u, d, vt = xp.linalg.svd(cov)
    sign = xp.sign(xp.linalg.det(u) * xp.linalg.det(vt))
    sign = xp.where(sign == 0, xp.ones_like(sign), sign)
    ones = xp.ones_like(sign)
    s_diag = xp.stack([ones, ones, sign], axis=-1)
    r = (u * s_diag[..., None, :]) @ vt
    if with_scale:
        var_x = xp.sum(wn * xp.sum(xc * xc, axis=-1), axis=-1)
        scale = xp.sum(d * s_diag, axis=-1) / var_x
    else:
        scale = ones
    t = my - scale[..., None] * (r @ mx[..., None])[..., 0]
    return r, t, scale, d


def yaw_core(xp: Any, x: Any, y: Any, w: Any, g: Any):
    """The yaw fit of y ≈ R_g(ψ) x + t about the unit axis g (3,), batched over leading
    axes: (sin part, cos part, x̄, ȳ) with ψ = atan2(sin part, cos part) and
    t = ȳ − R_g(ψ) x̄. x, y: (..., N, 3); w: (..., N) as in `umeyama_core`."""
    wn = w / xp.sum(w, axis=-1, keepdims=True)
    mx, xc = _centre(xp, wn, x)
    my, yc = _centre(xp, wn, y)
    # Only the components perpendicular to g are rotated by a yaw.
    xh, yh = _across(xp, xc, g), _across(xp, yc, g)
    sin_part = xp.sum(wn * xp.sum(xp.cross(xh, yh) * _like(xp, g, xh), axis=-1), axis=-1)
    cos_part = xp.sum(wn * xp.sum(xh * yh, axis=-1), axis=-1)
    return sin_part, cos_part, mx, my


def degenerate(xp: Any, x: Any, y: Any, w: Any, g: Any, d0: Any, tol: float) -> Any:
    """Whether the fit of y ≈ s R x + t is undetermined (see the module doc), batched.

    x, y: (..., N, 3); w: (..., N) as in `umeyama_core`; g: the unit gravity axis (3,)
    for the yaw fit, else None; d0: the fit's largest cross-covariance singular value
    (the yaw fit: |(sin, cos) part|); tol: `relative_tolerance` of the data's dtype.
    """
    wn = w / xp.sum(w, axis=-1, keepdims=True)
    sx, rx = spread_and_size(xp, x, wn, g)
    sy, ry = spread_and_size(xp, y, wn, g)
    # `not (a > b)` also catches NaN.
    return ~((sx > tol * rx) & (sy > tol * ry) & (d0 > tol * sx * sy))


def check_points(
    x: np.ndarray,
    y: np.ndarray,
    w: np.ndarray | None,
    g: np.ndarray | None,
    names: tuple[str, str],
    what: str,
    dtype: Any,
    noun: str = "points",
) -> np.ndarray:
    """Concrete points: the degeneracy test in float64 on the host, raising `ValueError`
    that names the argument (`names` of x and y; `noun` what they hold). Returns the
    singular values of the cross-covariance (se3/sim3) or [|(sin, cos) part|] (yaw fit,
    g given)."""
    x64, y64 = np.asarray(x, np.float64), np.asarray(y, np.float64)
    for pts, name in ((x64, names[0]), (y64, names[1])):
        bad = np.flatnonzero(~np.all(np.isfinite(pts), axis=-1))
        if bad.size:
            raise ValueError(f"{what}: the `{name}` {noun} are not finite (row {int(bad[0])})")
    w64 = np.ones(x64.shape[0]) if w is None else np.asarray(w, np.float64)
    wn = w64 / w64.sum()
    tol = relative_tolerance(dtype)
    g64 = None if g is None else np.asarray(g, np.float64)
    undefined = "no rotation or scale is defined" if g64 is None else "the yaw is not defined"
    spreads = []
    for pts, name in ((x64, names[0]), (y64, names[1])):
        for axis in (None, g64) if g64 is not None else (None,):
            spread, size = (float(v) for v in spread_and_size(np, pts, wn, axis))
            if spread > tol * size:
                continue
            limit = f"{COINCIDE_ULPS}·ε({np.dtype(dtype).name}) of their magnitude {size:.3g}"
            if axis is None:
                raise ValueError(
                    f"{what}: the `{name}` {noun} coincide (their spread {spread:.3g} is "
                    f"below {limit}): {undefined}"
                )
            raise ValueError(
                f"{what}: the `{name}` {noun} lie on one line along `gravity` (their spread "
                f"across it, {spread:.3g}, is below {limit}): {undefined}"
            )
        spreads.append(spread)
    if g64 is None:
        _, _, _, d = umeyama_core(np, x64, y64, w64, False)
    else:
        sin_part, cos_part, _, _ = yaw_core(np, x64, y64, w64, g64)
        d = np.array([math.hypot(float(sin_part), float(cos_part))])
    if not d[0] > tol * spreads[0] * spreads[1]:
        raise ValueError(
            f"{what}: the `{names[0]}` and `{names[1]}` {noun} are uncorrelated (their "
            f"cross-covariance is {float(d[0]):.3g}, against spreads {spreads[0]:.3g} and "
            f"{spreads[1]:.3g}): every rotation fits them alike"
        )
    return d
