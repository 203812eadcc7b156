"""Quaternion helpers used by the averaging code: lie's kernels under local names, plus
the few averaging-specific pieces (thresholds, plain normalisation, the log scale factor).

Conventions (as in DESIGN.md §1 and the lie/ contract): Hamilton unit quaternions stored
scalar first, ``wxyz``; rotation vectors ω with ‖ω‖ = angle; right perturbation R·exp(δ).

These work on raw ``(*batch, 4)`` arrays rather than on ``lie.SO3`` objects so that the
averaging and smoothing kernels are plain elementwise array code. ``qlog`` is scale
invariant, so quaternions whose norm is not exactly 1 give the log of their rotation.
"""

from __future__ import annotations

import jax.numpy as jnp

# The shared kernels come from lie (re-exported under the names this package uses).
from lie.quaternion import as_matrix as as_matrix
from lie.quaternion import canonical as canonical
from lie.quaternion import conjugate as qconj  # noqa: F401
from lie.quaternion import exp as qexp  # noqa: F401
from lie.quaternion import from_matrix as from_matrix
from lie.quaternion import log as qlog  # noqa: F401
from lie.quaternion import multiply as qmul  # noqa: F401
from lie.so3 import so3_left_jacobian_inverse as left_jacobian_inverse  # noqa: F401


def small_threshold(dtype) -> float:
    """Threshold on θ² (or ‖v‖²) below which the Taylor branches are used.

    float32 ≈ 1e-5 and float64 ≈ 1e-10 (DESIGN.md §2): there the truncated series is exact
    to working precision, and the exact formula starts losing digits below it.
    """
    return 1e-10 if jnp.finfo(dtype).bits >= 64 else 1e-5


def normalize(q):
    """q / ‖q‖ for (*, 4) arrays (no special case: callers guarantee ‖q‖ > 0)."""
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


def log_scale(w, n2):
    """s = θ/‖v‖ with θ = 2·atan2(‖v‖, w), for w ≥ 0 (*,) and n2 = ‖v‖² (*,).

    So that log(q) = s·v. Near ‖v‖ = 0 the series 2/w·(1 − ‖v‖²/(3w²)) (DESIGN.md §2).
    The half angle atan2(n, w) is computed as one ``atan`` of min(n, w)/max(n, w) ∈ [0, 1]
    (then π/2 − atan(w/n) when n > w): the same value, about twice as fast as ``atan2``
    on CPU, and finite gradients at w = 0 (θ = π).
    """
    small = n2 < small_threshold(w.dtype) * w * w
    # Double-where: keep the unused branch finite so that its gradient is not NaN.
    n2_safe = jnp.where(small, jnp.ones_like(n2), n2)
    n = jnp.sqrt(n2_safe)
    w_safe = jnp.where(small, w, jnp.ones_like(w))
    big = n > w
    ratio = jnp.where(big, w, n) / jnp.where(big, n, w)
    at = jnp.arctan(ratio)
    half = jnp.where(big, 0.5 * jnp.pi - at, at)
    exact = 2.0 * half / n
    series = 2.0 / w_safe * (1.0 - n2 / (3.0 * w_safe * w_safe))
    return jnp.where(small, series, exact)
