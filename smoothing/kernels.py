"""Smoothing kernels in samples: odd-length, symmetric, non-negative, summing to one."""

from __future__ import annotations

import math
from typing import Any

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

import lie

from ._input import is_number

__all__ = ["binomial_kernel", "gaussian_kernel"]


def _float_dtype(dtype: Any) -> Any:
    """The result's dtype: jax's default float, or the given one if it is a float."""
    out = lie.checks.default_float(dtype)
    if out.kind != "f":
        raise ValueError(f"`dtype` must be a float dtype, got {dtype!r}")
    return out


def binomial_kernel(n: int, dtype: Any = None) -> Float[Array, " n"]:
    """The binomial kernel C(n−1, k) / 2ⁿ⁻¹, k = 0..n−1 (e.g. n = 5: [1, 4, 6, 4, 1]/16).

    It approximates a Gaussian of variance (n − 1)/4 samples. The taps are computed with
    exact integers and one correctly rounded division each, so any length works (taps
    below the dtype's smallest number are 0).

    Arguments:
        n: the number of taps, an odd positive integer (numpy integers accepted).
        dtype: float dtype of the result (default: jax's default float).

    Returns:
        An array of shape (n,).

    Raises:
        ValueError: if `n` is not an odd positive integer, or `dtype` not a float dtype.
    """
    if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)):
        raise ValueError(f"`n` must be an odd positive integer, got {n!r}")
    if n < 1 or n % 2 == 0:
        raise ValueError(f"`n` must be an odd positive integer, got {n!r}")
    n = int(n)
    scale = 2 ** (n - 1)
    taps = np.array([math.comb(n - 1, k) / scale for k in range(n)], dtype=np.float64)
    return jnp.asarray(taps / taps.sum(), dtype=_float_dtype(dtype))


def gaussian_kernel(
    sigma: float, radius: int | None = None, dtype: Any = None
) -> Float[Array, " taps"]:
    """The sampled Gaussian exp(−j²/(2σ²)), j = −radius..radius, normalised to sum 1.

    Arguments:
        sigma: the standard deviation in samples, > 0.
        radius: the half width; the kernel has 2·radius + 1 taps (default ⌈3σ⌉).
        dtype: float dtype of the result (default: jax's default float).

    Returns:
        An array of shape (2·radius + 1,).

    Raises:
        ValueError: if `sigma` is not a positive finite number (a string, a boolean, an
            array of more than one value, ≤ 0, NaN or inf), `radius` is negative or not an
            integer, or `dtype` is not a float dtype.
    """
    if np.ndim(sigma) == 0 and np.dtype(getattr(sigma, "dtype", object)).kind in "iuf":
        sigma = float(sigma)  # a 0-d numpy or JAX array
    if not (is_number(sigma) and 0 < sigma < math.inf):
        raise ValueError(f"`sigma` must be a positive finite number (samples), got {sigma!r}")
    sigma = float(sigma)
    if radius is None:
        radius = math.ceil(3.0 * sigma)
    if isinstance(radius, (bool, np.bool_)) or not isinstance(radius, (int, np.integer)):
        raise ValueError(f"`radius` must be a non-negative integer, got {radius!r}")
    if radius < 0:
        raise ValueError(f"`radius` must be a non-negative integer, got {radius!r}")
    j = np.arange(-int(radius), int(radius) + 1, dtype=np.float64)
    taps = np.exp(-0.5 * (j / sigma) ** 2)
    return jnp.asarray(taps / taps.sum(), dtype=_float_dtype(dtype))


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
