"""Numerical building blocks: tolerances, small-angle coefficients, backend-chosen sin/cos/atan.

Everything here works on raw arrays and is private to `lie`; the public faces are
`lie.tolerance` and the kernels of `lie.quaternion` and `lie.kinematics`.

**Small-angle coefficients.** Every coefficient of the form f(θ)/θᵏ that cancels at θ = 0
is computed by `coefficients`: a Taylor series in θ² below a threshold and the closed
form above it, written as a *double where*; the coefficients one function needs share one
θ, one sincos and one switch. A plain ``jnp.where(small, series, exact)`` is
not enough: the unused branch still runs in the backward pass, and 0 · ∞ there gives NaN.
So the argument of each branch is first replaced, inside the other branch's region, by a
harmless value.

**Backend-chosen elementary functions.** XLA's CPU backend evaluates ``sin``, ``cos`` and
``atan2`` one element at a time through libm, not vectorised, so they dominate the cost
of exp and log. On the CPU this module therefore uses
polynomials that XLA vectorises, and materialises their results (`materialize`: a
division by a one XLA cannot fold; otherwise XLA's CPU fusion treats the cheap-looking
polynomials as free and recomputes them once per consumer element). On every other
backend the native ``jnp.sin``/``cos``/``arctan2`` are used and nothing is materialised.
The choice is made with ``jax.lax.platform_dependent`` at lowering time, so a compiled
program contains only one of the two paths. This is the only module in the project that
knows which backend it runs on, and the only one that materialises values.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from decimal import Decimal, getcontext

import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array
getcontext().prec = 60

# ---------------------------------------------------------------------------------------
# Tolerances: one table for the whole project.

_TOLERANCES: dict[str, tuple[float, float]] = {
    # θ² below which the exp/log maps use their short (three-term) series: exact to
    # rounding there, and the closed forms lose nothing above it.
    "small_angle": (1e-5, 1e-10),
    # |‖q‖ − 1| and the entries of MᵀM − I accepted as "a rotation": max(√eps, 1e-6).
    # Loose enough for long chains of products and for float32 data cast to float64.
    "unit": (float(np.sqrt(np.finfo(np.float32).eps)), 1e-6),
    # Orthogonality error beyond which a matrix is refused as "not a rotation".
    "rotation_matrix": (1e-3, 1e-4),
    # Stopping tolerance of the iterative solvers (Gauss–Newton, IRLS, LM, fixed points).
    "solve": (1e-6, 1e-9),
    # Stopping tolerance of Newton's method on the Park–Ravani knot velocities (relative).
    "newton": (1e-5, 1e-10),
}


def tolerance(dtype, kind: str) -> float:
    """The project's tolerance of `kind` for `dtype` (float32 and narrower, or float64).

    Arguments:
        dtype: a floating dtype.
        kind: one of ``"small_angle"`` (θ² threshold of the short series), ``"unit"``
            (accepted |‖q‖ − 1| and orthogonality error of validation checks),
            ``"rotation_matrix"`` (orthogonality error beyond which a matrix is refused),
            ``"solve"`` (stopping tolerance of the iterative solvers) or ``"newton"``
            (relative stopping tolerance of Newton solves).

    Returns:
        The tolerance, a Python float.
    """
    try:
        low, high = _TOLERANCES[kind]
    except KeyError:
        raise ValueError(f"`kind` must be one of {sorted(_TOLERANCES)}, got {kind!r}") from None
    return low if jnp.dtype(dtype).itemsize <= 4 else high


# ---------------------------------------------------------------------------------------
# Series.

# The long-series threshold: the coefficients below cancel catastrophically in closed form
# near 0 (relative error ~ ε/θ⁴ for the θ⁵ ones), so they switch to a long Taylor series for
# θ² < 1; with the terms up to θ¹⁸ kept the truncation error there is below 1e-17.
_LONG_SERIES_THRESHOLD = 1.0
_N_TERMS = 10


def horner(x: Array, coefficients: Sequence[float]) -> Array:
    """Evaluates Σ c_k x^k by Horner's rule (coefficients in increasing order)."""
    out = jnp.full_like(x, coefficients[-1])
    for c in reversed(coefficients[:-1]):
        out = out * x + c
    return out


def safe_norm(x: Array, axis: int = -1, keepdims: bool = False) -> Array:
    """Euclidean norm along `axis` whose gradient at x = 0 is exactly 0 (not NaN)."""
    n2 = jnp.sum(x * x, axis=axis, keepdims=keepdims)
    zero = n2 == 0
    # Double where: sqrt' is infinite at 0, so the square root never sees 0.
    n = jnp.sqrt(jnp.where(zero, jnp.ones_like(n2), n2))
    return jnp.where(zero, jnp.zeros_like(n2), n)


# ---------------------------------------------------------------------------------------
# Coefficients of the exp map and its Jacobians (all as functions of θ²). Series from the
# Taylor series of sin and cos; Barfoot, "State Estimation for Robotics" (2017), §7.1.3
# and eq. 7.86 (SE(3) Q block); Park & Ravani (1997) for the C(p, ṗ) term.

_f = math.factorial
# (x cot x) = Σ (−1)ⁿ 2²ⁿ B₂ₙ x²ⁿ/(2n)!, with x = θ/2 (Bernoulli numbers B₂ₙ).
_BERNOULLI = [1.0, 1 / 6, -1 / 30, 1 / 42, -1 / 30, 5 / 66, -691 / 2730, 7 / 6, -3617 / 510]

# name: Taylor coefficients in powers of θ² (increasing order).
_SERIES: dict[str, list[float]] = {
    # (1 − cos θ)/θ² = Σ (−1)ᵏ θ²ᵏ/(2k+2)!
    "one_minus_cos": [(-1) ** k / _f(2 * k + 2) for k in range(_N_TERMS)],
    # (θ − sin θ)/θ³ = Σ (−1)ᵏ θ²ᵏ/(2k+3)!
    "t_minus_sin": [(-1) ** k / _f(2 * k + 3) for k in range(_N_TERMS)],
    # (θ² + 2 cos θ − 2)/(2θ⁴) = Σ (−1)ʲ θ²ʲ/(2j+4)!  (Barfoot's Q, second coefficient)
    "se3_q2": [(-1) ** j / _f(2 * j + 4) for j in range(_N_TERMS)],
    # (2θ − 3 sin θ + θ cos θ)/(2θ⁵) = Σ_{k≥2} (−1)ᵏ (k−1)/(2k+1)! θ²⁽ᵏ⁻²⁾  (Barfoot's Q)
    "se3_q3": [(-1) ** k * (k - 1) / _f(2 * k + 1) for k in range(2, 2 + _N_TERMS)],
    # (2 cos θ + θ sin θ − 2)/θ⁴ = Σ_{k≥2} (−1)ᵏ 2(1−k)/(2k)! θ²⁽ᵏ⁻²⁾  (Park–Ravani C)
    "pr_alpha1": [(-1) ** k * 2 * (1 - k) / _f(2 * k) for k in range(2, 2 + _N_TERMS)],
    # (3 sin θ − θ cos θ − 2θ)/θ⁵ = Σ_{k≥2} (−1)ᵏ (2−2k)/(2k+1)! θ²⁽ᵏ⁻²⁾  (Park–Ravani C)
    "pr_alpha2": [(-1) ** k * (2 - 2 * k) / _f(2 * k + 1) for k in range(2, 2 + _N_TERMS)],
    # (1 − (θ/2) cot(θ/2))/θ² = 1/12 + θ²/720 + θ⁴/30240 + …; singular at θ = 2π.
    "left_jacobian_inverse": [
        (-1) ** (n + 1) * _BERNOULLI[n] / _f(2 * n) for n in range(1, len(_BERNOULLI))
    ],
}


# Each closed form is a numerator over a denominator, both short linear combinations of a
# few shared terms: name: ({numerator term: weight}, {denominator term: weight}).
_CLOSED_FORMS: dict[str, tuple[dict[str, float], dict[str, float]]] = {
    "one_minus_cos": ({"1-cos": 1.0}, {"t2": 1.0}),
    "t_minus_sin": ({"t-sin": 1.0}, {"t3": 1.0}),
    "se3_q2": ({"t2": 1.0, "1-cos": -2.0}, {"t4": 2.0}),
    "se3_q3": ({"t-sin": 3.0, "t(1-cos)": -1.0}, {"t5": 2.0}),
    "pr_alpha1": ({"t sin": 1.0, "1-cos": -2.0}, {"t4": 1.0}),
    "pr_alpha2": ({"t(1-cos)": 1.0, "t-sin": -3.0}, {"t5": 1.0}),
    # (1 − (θ/2) cot(θ/2))/θ² = (sin(θ/2) − (θ/2) cos(θ/2))/(θ² sin(θ/2)).
    "left_jacobian_inverse": ({"sh-(t/2)ch": 1.0}, {"t2 sh": 1.0}),
}


def _terms(theta: Array, theta2: Array, sh: Array, ch: Array) -> dict[str, Callable[[], Array]]:
    """The terms of `_CLOSED_FORMS` from one half-angle sincos (sh, ch) = sincos(θ/2):
    sin θ = 2 sin(θ/2) cos(θ/2) and 1 − cos θ = 2 sin²(θ/2) (no cancellation). Lazy: only
    the terms used are traced."""
    s = 2.0 * sh * ch
    omc = 2.0 * sh * sh
    return {
        "1-cos": lambda: omc,
        "t-sin": lambda: theta - s,
        "t(1-cos)": lambda: theta * omc,
        "t sin": lambda: theta * s,
        "sh-(t/2)ch": lambda: sh - 0.5 * theta * ch,
        "t2": lambda: theta2,
        "t3": lambda: theta2 * theta,
        "t4": lambda: theta2 * theta2,
        "t5": lambda: theta2 * theta2 * theta,
        "t2 sh": lambda: theta2 * sh,
    }


def _ratio(terms: dict[str, Callable[[], Array]], weights: dict[str, float]) -> Array:
    """Σ weight · term over one side of a closed form (terms in a fixed order)."""
    parts = [w * terms[t]() if w != 1.0 else terms[t]() for t, w in sorted(weights.items())]
    out = parts[0]
    for part in parts[1:]:
        out = out + part
    return out


# ---------------------------------------------------------------------------------------
# The unit-axis forms. For large θ the closed forms' denominators θ³ … θ⁵ overflow long
# before ω does (θ⁵ at 5e7 in float32), and the products of ω that the coefficients
# multiply (ωωᵀ in [ω]×²) overflow where the coefficients underflow. The maps that take
# a ``scale`` (the SO(3)/SE(3) Jacobians, J_r v, J_r⁻¹ v) therefore write everything
# outside the series region (θ ≥ 1) with the unit axis, ω = θ n̂, and each coefficient c
# that multiplies a product of k factors of ω as c·θᵏ, of size ≤ 1 or θ (J_l⁻¹'s
# 1 − (θ/2)cot(θ/2)); e.g. J_l = I + ((1 − cos θ)/θ)[n̂]× + (1 − sin θ/θ)[n̂]×². θ and n̂
# come from ω, times a power of two c where |ω|² would overflow (exact); θ itself may
# exceed the largest float (|ω| ≤ √3 · max), so only θ/2 and 1/θ are formed, and nothing
# is divided by a huge number (XLA's CPU backend divides through a reciprocal, which is
# flushed to zero there). In the series region n̂ is replaced by ω and θᵏ by 1.

# θ² beyond which ω is scaled by c before its norm is formed; (c·2⁵⁰)² is normal and
# 3(c·2¹²⁸)² ≤ 3·2¹¹⁸ (float32), likewise for float64.
_HUGE_THETA2 = {4: 2.0**100, 8: 2.0**1000}
_HUGE_SCALE = {4: 2.0**-69, 8: 2.0**-520}


def large_angle_scale(
    omega: Array, theta2: Array, store: bool = True
) -> tuple[Array, Array, Array, Array]:
    """(e, h, ρ, axis) for the unit-axis forms of `coefficients`.

    Where θ² ≥ 1 (``axis``, also where θ² overflows): e = n̂ = ω/θ, h = θ/2 and ρ = 1/θ
    (which may underflow to 0). Elsewhere e = ω, h = ½ and ρ = 1 exactly, so that
    ``2h · [e]×`` and ``ρ · x`` are ``[ω]×`` and ``x`` bit for bit.

    Arguments:
        omega: rotation vectors, shape (*batch, 3).
        theta2: their squared norms (may be inf), shape (*batch,).
        store: `materialize` e, h and ρ (for kernels that read them in many outputs).

    Returns:
        e (*batch, 3), h (*batch,), ρ (*batch,) and the boolean mask ``axis`` (*batch,).
    """
    size = _size(theta2)
    axis = ~(theta2 < _LONG_SERIES_THRESHOLD)  # also inf (and NaN)
    # (The factor is data, not a constant: XLA reassociates products with constants, and
    # c · rsqrt(·) alone is subnormal, flushed to zero on the CPU.)
    huge = ~(theta2 < _HUGE_THETA2[size])
    factor = jnp.where(huge, jnp.asarray(_HUGE_SCALE[size], theta2.dtype), jnp.ones_like(theta2))
    w = omega * factor[..., None]
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    # Double where: rsqrt never sees the (possibly 0) small angles.
    t2 = jnp.where(axis, x * x + y * y + z * z, jnp.ones_like(theta2))
    inv = jax.lax.rsqrt(t2)
    e = jnp.where(axis[..., None], w * inv[..., None], omega)
    half = jnp.where(axis, jnp.sqrt(t2) * (0.5 / factor), jnp.full_like(theta2, 0.5))
    rho = jnp.where(axis, inv * factor, jnp.ones_like(theta2))
    if store:  # stored once: the matrix kernels read e, h and ρ in every entry
        e, half, rho = materialize((e, half, rho))
    return e, half, rho, axis


def _axis_form(name: str, k: int, half: Array, rho: Array, sh: Array, ch: Array) -> Array:
    """c·θᵏ of the coefficient `name` (θ/2 = half with sincos (sh, ch), ρ = 1/θ)."""
    s = 2.0 * sh * ch  # sin θ
    omc = 2.0 * sh * sh  # 1 − cos θ
    # name: (B, p) with c·θᵏ = B·θ^(k−p)
    forms = {
        "one_minus_cos": (omc, 2),
        "t_minus_sin": (1.0 - s * rho, 2),
        "left_jacobian_inverse": (1.0 - half * ch / sh, 2),
        "pr_alpha1": (s - 2.0 * omc * rho, 3),
        "pr_alpha2": (omc - 3.0 * (1.0 - s * rho), 4),
        "se3_q2": (0.5 * (1.0 - 2.0 * omc * rho * rho), 2),
        "se3_q3": (0.5 * (3.0 * (1.0 - s * rho) - omc), 4),
    }
    b, p = forms[name]
    for _ in range(abs(k - p)):  # θ^(k−p): products only (no division by θ)
        b = b * rho if k < p else b * (2.0 * half)
    return b


def coefficients(
    theta2: Array,
    *names: str,
    stacked: bool = True,
    scale: tuple[Array, Array, Sequence[int]] | None = None,
) -> Array | tuple[Array, ...]:
    """Coefficients f(θ)/θᵏ of the exp map and its Jacobians, from θ², sharing one θ, one
    sincos and one small-angle switch.

    Each is a long Taylor series in θ² for θ² < 1 and its closed form elsewhere, written as
    one double where for all of them: the closed forms never see θ² ≈ 0 and the series
    never see large θ², so no branch can produce an inf or NaN that leaks into a gradient.

    The coefficients are computed together on a leading axis, as numerator/denominator
    (the series over 1: exact), each a weighted sum of shared terms broadcast over that
    axis, with one Horner evaluation for all the series. XLA copies cheap elementwise
    chains into every consumer but not a division with several users, so the polynomial
    sincos, the switch and the series are compiled once, not once per entry of the matrix
    or vector assembled from the coefficients.

    With ``stacked=False`` each coefficient is instead its own where of its series and
    its closed form (one division each): XLA then copies the sincos into each closed form
    and the series into each consumer: a larger program, but no stored intermediates,
    which suits code where few coefficients feed a small result (such as J_r v).

    Arguments:
        theta2: θ², shape (*batch,).
        names: any of ``"one_minus_cos"`` ((1 − cos θ)/θ²), ``"t_minus_sin"``
            ((θ − sin θ)/θ³), ``"se3_q2"`` ((θ² + 2 cos θ − 2)/(2θ⁴)), ``"se3_q3"``
            ((2θ − 3 sin θ + θ cos θ)/(2θ⁵)), ``"pr_alpha1"`` ((2 cos θ + θ sin θ − 2)/θ⁴),
            ``"pr_alpha2"`` ((3 sin θ − θ cos θ − 2θ)/θ⁵) and ``"left_jacobian_inverse"``
            ((1 − (θ/2) cot(θ/2))/θ², singular at θ = 2πk, k ≥ 1).
        stacked: one stacked division (default) or one per coefficient.
        scale: (h, ρ, powers) with h, ρ from `large_angle_scale` and for each name the
            number k of factors of ω in the product it multiplies: for θ ≥ 1 the result
            is then c·θᵏ (to multiply products of the unit axis n̂), finite for every
            finite ω; below, c (the series).

    Returns:
        shape (len(names), *batch) (a tuple of len(names) arrays (*batch,) when not
        `stacked`): the coefficients in the order given.
    """
    dtype = theta2.dtype
    shape = (len(names), *theta2.shape)
    lanes = (len(names),) + (1,) * theta2.ndim

    def weights(values: Sequence[float]) -> Array:
        """Per-coefficient constants, broadcast along the leading axis."""
        return jnp.broadcast_to(jnp.asarray(np.reshape(values, lanes), dtype), shape)

    def spread(x: Array) -> Array:
        return jnp.broadcast_to(x[None], shape)

    def combination(terms: dict[str, Callable[[], Array]], side: int) -> Array:
        used = sorted({t for n in names for t in _CLOSED_FORMS[n][side]})
        parts = []
        for t in used:
            w = [_CLOSED_FORMS[n][side].get(t, 0.0) for n in names]
            part = weights(w) * spread(terms[t]())
            if 0.0 in w:  # selected away, not multiplied by 0: θ⁵ may overflow for huge θ
                part = jnp.where(weights([x != 0.0 for x in w]) > 0, part, 0.0)
            parts.append(part)
        out = parts[0]
        for part in parts[1:]:
            out = out + part
        return out

    small = theta2 < _LONG_SERIES_THRESHOLD
    theta2_series = spread(jnp.where(small, theta2, jnp.zeros_like(theta2)))
    n_terms = max(len(_SERIES[n]) for n in names)
    if scale is not None:
        # The unit-axis forms (above) for θ ≥ 1, the series below: one sincos of θ/2.
        half, rho, powers = scale
        sh, ch = sincos(half)
        forms = [_axis_form(n, k, half, rho, sh, ch) for n, k in zip(names, powers, strict=True)]
        if not stacked:
            return tuple(
                jnp.where(small, horner(theta2_series[0], _SERIES[n]), f)
                for n, f in zip(names, forms, strict=True)
            )
        exact = jnp.stack(forms)
    else:
        theta2_exact = jnp.where(small, jnp.ones_like(theta2), theta2)
        theta = jnp.sqrt(theta2_exact)
        sh, ch = sincos(0.5 * theta)
        terms = _terms(theta, theta2_exact, sh, ch)
        if not stacked:
            return tuple(
                jnp.where(
                    small,
                    horner(theta2_series[0], _SERIES[n]),
                    _ratio(terms, _CLOSED_FORMS[n][0]) / _ratio(terms, _CLOSED_FORMS[n][1]),
                )
                for n in names
            )
    # Horner across the leading axis; shorter series padded with zeros (adds 0 exactly).
    table = [_SERIES[n] + [0.0] * (n_terms - len(_SERIES[n])) for n in names]
    series = weights([c[-1] for c in table])
    for k in range(n_terms - 2, -1, -1):
        series = series * theta2_series + weights([c[k] for c in table])
    small = spread(small)
    if scale is not None:
        # Stored once (a division XLA does not copy into each consumer), as `num / den`
        # below is: otherwise the sincos and the forms are recomputed per matrix entry.
        return materialize(jnp.where(small, series, exact))
    num, den = combination(terms, 0), combination(terms, 1)
    return jnp.where(small, series, num) / jnp.where(small, jnp.ones_like(den), den)


# ---------------------------------------------------------------------------------------
# Backend-chosen sin/cos and the half angle of the log map.
#
# The polynomial versions are plain multiply-adds that XLA vectorises: a Cody–Waite range
# reduction and Taylor polynomials whose truncation error is below the dtype's rounding
# (the number of terms depends on the dtype). The reduction is exact for |x| < 2¹³
# (float32) and 2²⁷ (float64); beyond that the reduced argument is clipped to [−0.8, 0.8]
# (a little beyond π/4, where the polynomials are still exact to rounding), so the results
# stay a point on the unit circle (sin² + cos² = 1) even where no float can resolve the
# angle any more.

_PI_2 = Decimal("1.57079632679489661923132169163975144209858469968755291048747")


def _cody_waite(bits: int, parts: int, dtype) -> tuple[float, ...]:
    """π/2 as a sum of floats, each but the last with at most `bits` significant bits."""
    out, rest = [], _PI_2
    for i in range(parts):
        x = float(rest)
        if i < parts - 1:
            m, e = math.frexp(x)
            x = math.ldexp(math.floor(m * 2**bits) / 2**bits, e)
        x = float(np.asarray(x, dtype))
        out.append(x)
        rest -= Decimal(x)
    return tuple(out)


_REDUCTION = {4: _cody_waite(11, 3, np.float32), 8: _cody_waite(26, 3, np.float64)}
# Taylor terms kept: |r| ≤ 0.8 gives a truncation error below 3e-9 (float32) / 7e-17.
_SIN_TERMS = {4: 5, 8: 8}
_SIN_COEFFS = {k: [(-1) ** j / _f(2 * j + 1) for j in range(n)] for k, n in _SIN_TERMS.items()}
_COS_COEFFS = {k: [(-1) ** j / _f(2 * j) for j in range(n + 1)] for k, n in _SIN_TERMS.items()}
# atan(z)/z = Σ (−z²)ᵏ/(2k+1) for |z| ≤ tan(π/16) ≈ 0.199: terms until 0.199^(2k+1) < ε.
_ATAN_TERMS = {4: 7, 8: 13}
_ATAN_COEFFS = {k: [(-1) ** j / (2 * j + 1) for j in range(n)] for k, n in _ATAN_TERMS.items()}
_TAN_PI_8 = math.tan(math.pi / 8)
_TAN_PI_16 = math.tan(math.pi / 16)
_TAN_3PI_16 = math.tan(3 * math.pi / 16)


def _size(x: Array) -> int:
    return 8 if jnp.dtype(x.dtype).itemsize > 4 else 4


def sincos_polynomial(x: Array) -> tuple[Array, Array]:
    """(sin x, cos x) by multiply-adds only (the CPU path); accurate to a few ulp for
    |x| < 2¹³ (float32) / 2²⁷ (float64), and on the unit circle beyond.

    Arguments:
        x: any shape, floating.

    Returns:
        (sin x, cos x), each of the shape of x.
    """
    size = _size(x)
    c1, c2, c3 = _REDUCTION[size]
    k = jnp.round(x * (1.0 / float(_PI_2)))
    # |r| ≤ π/4 + ulp(x) where the reduction is exact (k may round to the far side of a
    # half-integer). Clipping at exactly π/4 would move such r by up to ulp(x) and halve
    # the derivative at r = ±π/4, so only the inexact range's values are clipped.
    r = ((x - k * c1) - k * c2) - k * c3
    r = jnp.clip(r, -0.8, 0.8)
    r2 = r * r
    s = r * horner(r2, _SIN_COEFFS[size])
    c = horner(r2, _COS_COEFFS[size])
    q = k - 4.0 * jnp.floor(0.25 * k)  # quadrant 0..3
    swap = (q == 1.0) | (q == 3.0)
    sin_x = jnp.where(swap, c, s)
    cos_x = jnp.where(swap, s, c)
    sin_x = jnp.where(q >= 2.0, -sin_x, sin_x)
    cos_x = jnp.where((q == 1.0) | (q == 2.0), -cos_x, cos_x)
    return sin_x, cos_x


def sincos_native(x: Array) -> tuple[Array, Array]:
    """(sin x, cos x) with the backend's own functions (every backend but the CPU)."""
    return jnp.sin(x), jnp.cos(x)


def sincos(x: Array) -> tuple[Array, Array]:
    """(sin x, cos x): the polynomial on the CPU, the native functions elsewhere."""
    return jax.lax.platform_dependent(x, cpu=sincos_polynomial, default=sincos_native)


def sin(x: Array) -> Array:
    """sin x (backend-chosen, see `sincos`)."""
    return sincos(x)[0]


def cos(x: Array) -> Array:
    """cos x (backend-chosen, see `sincos`)."""
    return sincos(x)[1]


def _atan_over_z(z2: Array) -> Array:
    """atan(z)/z as a polynomial in z², for z² ≤ tan²(π/16) (smooth, NaN-free at 0)."""
    return horner(z2, _ATAN_COEFFS[_size(z2)])


def _small_log(w: Array, n2: Array) -> Array:
    """Where the log's half angle is small: n2 < tan²(π/16) w² (θ < π/8)."""
    return n2 < (_TAN_PI_16**2) * (w * w)


def log_factor_polynomial(w: Array, n2: Array) -> Array:
    """θ/n with θ = 2 atan2(n, w), n = √n2, for w ≥ 0 (the CPU path); see `log_factor`."""
    # For θ < π/8 write θ/n = (2/w) · atan(z)/z with z = n/w: a polynomial in z², smooth at
    # n = 0, with no division by n. Elsewhere n ≥ sin(π/16)‖q‖ and dividing by n is safe;
    # atan2 is reduced with atan(q) = π/2 − atan(1/q) and
    # atan(q) = atan(c) + atan((q − c)/(1 + c q)), c = tan(π/16) or tan(3π/16), to the same
    # polynomial. Both branches share one polynomial evaluation.
    near = _small_log(w, n2)
    # Double where: each branch only sees arguments from its own region.
    ws = jnp.where(near, w, jnp.ones_like(w))
    n = jnp.sqrt(jnp.where(near, jnp.ones_like(n2), n2))
    flip = n > w
    num = jnp.where(flip, w, n)
    den = jnp.where(flip, n, w)  # num/den ∈ [0, 1]
    upper = num > _TAN_PI_8 * den
    c = jnp.where(upper, _TAN_3PI_16, _TAN_PI_16)
    z = (num - c * den) / (den + c * num)
    base = jnp.where(upper, 3 * math.pi / 16, math.pi / 16)
    poly = _atan_over_z(jnp.where(near, n2 / (ws * ws), z * z))
    half = base + z * poly
    half = jnp.where(flip, 0.5 * math.pi - half, half)
    return jnp.where(near, 2.0 / ws * poly, 2.0 * half / n)


def log_factor_native(w: Array, n2: Array) -> Array:
    """θ/n with θ = 2 atan2(n, w), for w ≥ 0, with the backend's ``arctan2``."""
    near = _small_log(w, n2)
    ws = jnp.where(near, w, jnp.ones_like(w))
    n = jnp.sqrt(jnp.where(near, jnp.ones_like(n2), n2))
    z2 = n2 / (ws * ws)
    # Series of atan(z)/z in z² = n²/w² (z² ≤ 0.04 here): truncation below the rounding.
    series = 2.0 / ws * _atan_over_z(jnp.where(near, z2, jnp.zeros_like(z2)))
    return jnp.where(near, series, 2.0 * jnp.arctan2(n, w) / n)


def log_factor(w: Array, n2: Array) -> Array:
    """The factor s = θ/‖v‖ of the quaternion log, log(q) = s · v, for w ≥ 0.

    θ = 2 atan2(‖v‖, w) is the rotation angle of q = (w, v) (any positive scale), so the
    result is scale invariant. Smooth and NaN-free (also in its gradients) at ‖v‖ = 0 and
    at w = 0 (θ = π).

    Arguments:
        w: the scalar parts, ≥ 0, shape (*batch,).
        n2: ‖v‖², shape (*batch,).

    Returns:
        s, shape (*batch,).
    """
    return jax.lax.platform_dependent(w, n2, cpu=log_factor_polynomial, default=log_factor_native)


# ---------------------------------------------------------------------------------------
# Materialising values (the CPU's fusion recomputes the polynomials otherwise).


def _divide_by_one(x):
    """x / 1 with a divisor XLA cannot fold: bit for bit x (and NaN stays NaN)."""
    if not jnp.issubdtype(x.dtype, jnp.floating):
        return x
    one = jnp.where(x != x, jnp.asarray(2.0, x.dtype), jnp.asarray(1.0, x.dtype))
    return x / one


def _divided_by_one(x):
    return jax.tree.map(_divide_by_one, x)


def _identity(x):
    return x


def materialize(x):
    """Makes XLA compute `x` (an array or a tuple of arrays) once, on the CPU only.

    XLA's CPU backend treats the polynomial sin/cos/atan above as cheap and fuses a
    producer into each consumer element, so chains like log → exp → product recompute the
    same values many times. XLA does, however, refuse to copy an *expensive* operation (a
    division) into several consumers: so each value is divided by a one that XLA cannot
    fold (``where(x != x, 2, 1)``; x / 1 is x bit for bit, NaN stays NaN, the gradient is
    the identity's), and the fusion that computes it stores it once. (An
    ``optimization_barrier`` does not survive into the compiled CPU program on jaxlib
    0.10.2; the division does, so the spline evaluations that reuse such values compute
    each of them once, docs/design.md §6.2.) Elsewhere (no polynomials) it is the
    identity, and XLA fuses as it likes.
    """
    return jax.lax.platform_dependent(x, cpu=_divided_by_one, default=_identity)
