"""Smoothing kernels: odd-length, symmetric, non-negative, summing to one."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

__all__ = ["binomial_kernel", "gaussian_kernel"]


def _default_dtype(dtype):
    return jnp.result_type(float) if dtype is None else jnp.dtype(dtype)


def binomial_kernel(n: int, dtype=None):
    """The binomial kernel C(n−1, k) / 2ⁿ⁻¹, k = 0..n−1 (e.g. n = 5: [1, 4, 6, 4, 1]/16).

    It approximates a Gaussian of variance (n − 1)/4 samples.

    Arguments:
        n: the number of taps, odd and ≥ 1.
        dtype: float dtype of the result (default: jax's default float).

    Returns:
        An array of shape (n,).

    Raises:
        ValueError: if `n` is not an odd positive integer.
    """
    if not isinstance(n, (int, np.integer)) or n < 1 or n % 2 == 0:
        raise ValueError(f"`n` must be an odd positive integer, got {n!r}")
    taps = np.array([math.comb(n - 1, k) for k in range(n)], dtype=np.float64)
    return jnp.asarray(taps / taps.sum(), dtype=_default_dtype(dtype))


def gaussian_kernel(sigma: float, radius: int | None = None, dtype=None):
    """The sampled Gaussian exp(−j²/(2σ²)), j = −radius..radius, normalised to sum 1.

    Arguments:
        sigma: the standard deviation in samples, > 0.
        radius: the half width; the kernel has 2·radius + 1 taps (default ⌈3σ⌉).
        dtype: float dtype of the result (default: jax's default float).

    Returns:
        An array of shape (2·radius + 1,).

    Raises:
        ValueError: if `sigma` ≤ 0 or `radius` is negative or not an integer.
    """
    sigma = float(sigma)
    if not sigma > 0 or not math.isfinite(sigma):
        raise ValueError(f"`sigma` must be positive and finite, got {sigma!r}")
    if radius is None:
        radius = math.ceil(3.0 * sigma)
    if not isinstance(radius, (int, np.integer)) or radius < 0:
        raise ValueError(f"`radius` must be a non-negative integer, got {radius!r}")
    j = np.arange(-radius, radius + 1, dtype=np.float64)
    taps = np.exp(-0.5 * (j / sigma) ** 2)
    return jnp.asarray(taps / taps.sum(), dtype=_default_dtype(dtype))
