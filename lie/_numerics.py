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

import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array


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


def coeff_sin_over_t(theta2: Array) -> Array:
    """sin θ / θ = Σ (−1)ᵏ θ²ᵏ/(2k+1)!; shape (*batch,)."""
    c = [(-1) ** k / _f(2 * k + 1) for k in range(_N_TERMS)]
    return taylor_or_exact(theta2, c, lambda t, t2: jnp.sin(t) / t)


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
