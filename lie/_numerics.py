"""Shared numerical helpers: input checks, safe norms and the small-angle coefficients.

Every coefficient that is a ratio of the form f(θ)/θᵏ with cancellation at θ = 0 is computed
by `taylor_or_exact`: a Taylor series in θ² below a threshold and the closed form above it,
written as a *double where*. A plain `jnp.where(small, series, exact)` is not enough: the
unused branch still runs in the backward pass, and 0 · ∞ there gives NaN. So the argument
of each branch is first replaced, inside the other branch's region, by a harmless value.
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
# Input checks (run at trace time: they look at shapes and dtypes only).


def as_float_array(x, name: str, trailing: tuple[int, ...]) -> Array:
    """Converts `x` to a floating JAX array and checks its trailing dimensions.

    Arguments:
        x: array-like input.
        name: the argument's name, used in error messages.
        trailing: the required trailing shape, e.g. ``(3,)`` or ``(3, 3)``.

    Returns:
        `x` as a JAX array. Integer and boolean input is promoted to the default float
        dtype; floating input keeps its dtype.

    Raises:
        ValueError: if the trailing shape is wrong or the dtype is not real numeric.
    """
    if isinstance(x, jax.Array) or (hasattr(x, "shape") and hasattr(x, "dtype")):
        dtype = np.dtype(x.dtype)
    else:
        try:
            x = np.asarray(x)
        except Exception as e:  # ragged lists and the like
            raise ValueError(f"`{name}` could not be converted to an array: {e}") from None
        dtype = x.dtype
    if dtype.kind in "biu":
        x = jnp.asarray(x, dtype=jnp.result_type(float))
    elif dtype.kind == "f":
        x = jnp.asarray(x)
    else:
        raise ValueError(
            f"`{name}` must have a real floating (or integer) dtype, got {dtype} "
            f"with shape {tuple(np.shape(x))}"
        )
    k = len(trailing)
    if x.ndim < k or tuple(x.shape[x.ndim - k :]) != tuple(trailing):
        want = "(..., " + ", ".join(str(d) for d in trailing) + ")"
        raise ValueError(f"`{name}` must have shape {want}, got shape {tuple(x.shape)}")
    return x


def broadcast_batch(name_a: str, shape_a: tuple, name_b: str, shape_b: tuple) -> tuple:
    """Broadcasts two batch shapes like numpy, or raises a ValueError that names both."""
    try:
        return tuple(np.broadcast_shapes(tuple(shape_a), tuple(shape_b)))
    except ValueError:
        raise ValueError(
            f"batch shapes do not broadcast: `{name_a}` has batch shape {tuple(shape_a)} "
            f"and `{name_b}` has batch shape {tuple(shape_b)}"
        ) from None


def default_float(dtype=None):
    """The float dtype to use when the caller gave none (float64 only if x64 is on)."""
    return jnp.result_type(float) if dtype is None else jnp.dtype(dtype)


# ---------------------------------------------------------------------------------------
# Thresholds.


def small_angle_threshold(dtype) -> float:
    """Threshold on θ² below which the exp/log maps use their short series.

    The short series (three terms) are exact to rounding there; above it the closed forms
    lose nothing. float32 → 1e-5, float64 → 1e-10 (DESIGN.md §2).
    """
    return 1e-5 if jnp.dtype(dtype).itemsize <= 4 else 1e-10


# The long-series threshold: the coefficients below cancel catastrophically in closed form
# near 0 (relative error ~ ε/θ⁴ for the θ⁵ ones), so they switch to a long Taylor series for
# θ² < 1; with the terms up to θ¹⁶ kept the truncation error there is below 1e-17.
_LONG_SERIES_THRESHOLD = 1.0
_N_TERMS = 10


def horner(x: Array, coefficients: Sequence[float]) -> Array:
    """Evaluates Σ c_k x^k by Horner's rule (coefficients in increasing order)."""
    out = jnp.full_like(x, coefficients[-1])
    for c in reversed(coefficients[:-1]):
        out = out * x + c
    return out


def taylor_or_exact(
    theta2: Array,
    coefficients: Sequence[float],
    exact: Callable[[Array, Array], Array],
    threshold: float = _LONG_SERIES_THRESHOLD,
) -> Array:
    """f(θ) from a series in θ² near 0 and a closed form elsewhere, with NaN-free gradients.

    Arguments:
        theta2: θ², shape (*batch,).
        coefficients: Taylor coefficients of f in powers of θ² (increasing order).
        exact: closed form, called as ``exact(theta, theta2)``.
        threshold: the series is used where θ² < threshold.

    Returns:
        f(θ), shape (*batch,).
    """
    small = theta2 < threshold
    # Double where: the closed form never sees θ² ≈ 0 and the series never sees large θ²,
    # so neither branch can produce an inf or NaN that leaks into the gradient.
    theta2_exact = jnp.where(small, jnp.ones_like(theta2), theta2)
    theta2_series = jnp.where(small, theta2, jnp.zeros_like(theta2))
    exact_value = exact(jnp.sqrt(theta2_exact), theta2_exact)
    return jnp.where(small, horner(theta2_series, coefficients), exact_value)


def safe_norm(x: Array, axis: int = -1, keepdims: bool = False) -> Array:
    """Euclidean norm along `axis` whose gradient at x = 0 is exactly 0 (not NaN).

    Arguments:
        x: array of any shape.
        axis: the reduced axis.
        keepdims: keep the reduced axis with size 1.

    Returns:
        ‖x‖ along `axis`.
    """
    n2 = jnp.sum(x * x, axis=axis, keepdims=keepdims)
    zero = n2 == 0
    # Double where: sqrt' is infinite at 0, so the square root never sees 0.
    n = jnp.sqrt(jnp.where(zero, jnp.ones_like(n2), n2))
    return jnp.where(zero, jnp.zeros_like(n2), n)


# ---------------------------------------------------------------------------------------
# Coefficients of the exp map and its Jacobians (all as functions of θ²).
# Series from the Taylor series of sin and cos; see e.g. Barfoot, "State Estimation for
# Robotics" (2017), §7.1.3 and eq. 7.86 for the SE(3) Q block.

_f = math.factorial


def coeff_one_minus_cos(theta2: Array) -> Array:
    """(1 − cos θ)/θ² = Σ (−1)ᵏ θ²ᵏ/(2k+2)!; shape (*batch,)."""
    c = [(-1) ** k / _f(2 * k + 2) for k in range(_N_TERMS)]
    return taylor_or_exact(theta2, c, lambda t, t2: (1.0 - jnp.cos(t)) / t2)


def coeff_t_minus_sin(theta2: Array) -> Array:
    """(θ − sin θ)/θ³ = Σ (−1)ᵏ θ²ᵏ/(2k+3)!; shape (*batch,)."""
    c = [(-1) ** k / _f(2 * k + 3) for k in range(_N_TERMS)]
    return taylor_or_exact(theta2, c, lambda t, t2: (t - jnp.sin(t)) / (t2 * t))


def coeff_se3_q2(theta2: Array) -> Array:
    """(θ² + 2 cos θ − 2)/(2θ⁴) = Σ (−1)ʲ θ²ʲ/(2j+4)!  (Barfoot's Q, second coefficient)."""
    c = [(-1) ** j / _f(2 * j + 4) for j in range(_N_TERMS)]
    return taylor_or_exact(theta2, c, lambda t, t2: (t2 + 2.0 * jnp.cos(t) - 2.0) / (2.0 * t2 * t2))


def coeff_se3_q3(theta2: Array) -> Array:
    """(2θ − 3 sin θ + θ cos θ)/(2θ⁵) = Σ_{k≥2} (−1)ᵏ (k−1)/(2k+1)! θ²⁽ᵏ⁻²⁾  (Barfoot's Q)."""
    c = [(-1) ** k * (k - 1) / _f(2 * k + 1) for k in range(2, 2 + _N_TERMS)]
    return taylor_or_exact(
        theta2,
        c,
        lambda t, t2: (2.0 * t - 3.0 * jnp.sin(t) + t * jnp.cos(t)) / (2.0 * t2 * t2 * t),
    )


def coeff_pr_alpha1(theta2: Array) -> Array:
    """(2 cos θ + θ sin θ − 2)/θ⁴ = Σ_{k≥2} (−1)ᵏ 2(1−k)/(2k)! θ²⁽ᵏ⁻²⁾ (Park–Ravani C)."""
    c = [(-1) ** k * 2 * (1 - k) / _f(2 * k) for k in range(2, 2 + _N_TERMS)]
    return taylor_or_exact(
        theta2, c, lambda t, t2: (2.0 * jnp.cos(t) + t * jnp.sin(t) - 2.0) / (t2 * t2)
    )


def coeff_pr_alpha2(theta2: Array) -> Array:
    """(3 sin θ − θ cos θ − 2θ)/θ⁵ = Σ_{k≥2} (−1)ᵏ (2−2k)/(2k+1)! θ²⁽ᵏ⁻²⁾ (Park–Ravani C)."""
    c = [(-1) ** k * (2 - 2 * k) / _f(2 * k + 1) for k in range(2, 2 + _N_TERMS)]
    return taylor_or_exact(
        theta2,
        c,
        lambda t, t2: (3.0 * jnp.sin(t) - t * jnp.cos(t) - 2.0 * t) / (t2 * t2 * t),
    )


def coeff_left_jacobian_inverse(theta2: Array) -> Array:
    """(1 − (θ/2) cot(θ/2))/θ² = 1/12 + θ²/720 + θ⁴/30240 + … (Bernoulli numbers).

    Singular at θ = 2π (the exp map's Jacobian is singular there); finite for θ < 2π.
    """
    # (x cot x) = Σ (−1)ⁿ 2²ⁿ B₂ₙ x²ⁿ/(2n)!, with x = θ/2.
    bern = [1.0, 1 / 6, -1 / 30, 1 / 42, -1 / 30, 5 / 66, -691 / 2730, 7 / 6, -3617 / 510]
    c = [(-1) ** (n + 1) * bern[n] / _f(2 * n) for n in range(1, len(bern))]
    return taylor_or_exact(
        theta2,
        c,
        lambda t, t2: (1.0 - 0.5 * t * jnp.cos(0.5 * t) / jnp.sin(0.5 * t)) / t2,
    )


# ---------------------------------------------------------------------------------------
# Vectorisable sin/cos and atan2.
#
# XLA's CPU backend evaluates sin, cos and atan2 element by element through libm (about
# 10 ns each here), which made them the whole cost of exp and log. These versions are plain
# multiply-adds that XLA vectorises: a Cody–Waite range reduction and Taylor polynomials,
# whose truncation error is below the dtype's rounding (the number of terms depends on the
# dtype). The argument reduction is exact for |x| < 2¹³ (float32) and 2²⁷ (float64);
# rotation angles are far inside that.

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
# Taylor terms kept: |r| ≤ π/4 gives a truncation error below 2e-9 (float32) / 5e-17.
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


def sincos(x: Array) -> tuple[Array, Array]:
    """(sin x, cos x) by multiply-adds only; accurate to a few ulp for |x| < 2¹³/2²⁷.

    Arguments:
        x: any shape, floating.

    Returns:
        (sin x, cos x), each of the shape of x. Differentiable (the derivative is that of
        the polynomials, accurate to the same order).
    """
    size = _size(x)
    c1, c2, c3 = _REDUCTION[size]
    k = jnp.round(x * (1.0 / float(_PI_2)))
    r = ((x - k * c1) - k * c2) - k * c3  # r ∈ [−π/4, π/4]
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


def atan_over_z(z2: Array) -> Array:
    """atan(z)/z as a polynomial in z², for z² ≤ tan²(π/16) (smooth, NaN-free at 0)."""
    return horner(z2, _ATAN_COEFFS[_size(z2)])


def atan2_reduce(y: Array, x: Array) -> tuple[Array, Array, Array]:
    """Reduces atan2(y, x), y ≥ 0, x ≥ 0 (not both 0), to a small argument.

    Returns (z, base, flip) with |z| ≤ tan(π/16) such that atan2(y, x) = a if not flip
    else π/2 − a, where a = base + atan(z) = base + z · atan_over_z(z²). Uses
    atan(q) = π/2 − atan(1/q) and atan(q) = atan(c) + atan((q − c)/(1 + c q)) with
    c = tan(π/16) or tan(3π/16); one division.
    """
    flip = y > x
    num = jnp.where(flip, x, y)
    den = jnp.where(flip, y, x)  # q = num/den ∈ [0, 1]
    upper = num > _TAN_PI_8 * den
    c = jnp.where(upper, _TAN_3PI_16, _TAN_PI_16)
    z = (num - c * den) / (den + c * num)
    base = jnp.where(upper, 3 * math.pi / 16, math.pi / 16)
    return z, base, flip
