"""The log factor and the Hessian coefficient of a *unit* quaternion as polynomials in its
scalar part (private; the Newton pass of the geodesic mean).

For a unit quaternion (w, v) with w = cos(θ/2) ≥ 0 (θ ∈ [0, π]), log(q) = s(w)·v and the
Hessian of ½θ² along right perturbations is (θ/2)cot(θ/2)·I + κ(w)·v vᵀ (docs/design.md §5.2),
with

    s(w) = θ/‖v‖ = 2 acos(w)/√(1 − w²),   κ(w) = (1 − s(w)·w/2)/(1 − w²) = c(θ)·s(w)².

Both are analytic on a neighbourhood of [0, 1] (their nearest singularity is at w = −1,
θ = 2π), so each is a polynomial in x = 1 − 2w ∈ [−1, 1] to rounding: the coefficients
below are the monomial form of the Chebyshev interpolants (computed in extended precision;
all positive, decaying by about 0.3 per degree, so Horner's rule is well conditioned). A
polynomial has no division, square root or branch: XLA's CPU backend fuses it, with the
rest of a pass over the data, into one loop (a division or square root whose value has
several users splits that loop into several kernels, docs/design.md §6.2).

Accuracy (relative, on [0, 1], measured against the closed forms in extended precision;
tests/test_smoothing_newton.py checks it):
    s: 6.6e-16 (degree 20, float64), 1.6e-7 (degree 8, float32);
    κ: 4.1e-11 (degree 14, float64), 1.2e-6 (degree 8, float32): κ enters only the
       Hessian, whose relative error η slows Newton's convergence by a factor η per step.
The quaternion must be unit to rounding: a deviation ε of its norm gives errors O(ε).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array

__all__ = ["HESSIAN_ACCURACY", "unit_log_terms"]

# s(w) = Σ_k _S64[k] x^k, x = 1 − 2w (float64; _S32: float32).
_S64 = (
    2.4183991523122907,
    0.5272002825625717,
    0.13946638410410991,
    0.03967429384493588,
    0.011723257949552668,
    0.003545856921632065,
    0.0010895479798993658,
    0.00033861990660572074,
    0.00010614738746549752,
    3.349820118867104e-05,
    1.0628630961913453e-05,
    3.387605002969069e-06,
    1.0836153665292007e-06,
    3.470283205706981e-07,
    1.116239145479175e-07,
    3.696460188029224e-08,
    1.1997443498728804e-08,
    3.06439207175086e-09,
    9.589908417393208e-10,
    6.956451359123068e-10,
    2.3490155586376597e-10,
)
_S32 = (
    2.4183991523122903,
    0.5271987895457335,
    0.13946590947165807,
    0.03969404922428946,
    0.011729537848781058,
    0.0034761966789566326,
    0.0010674077127573655,
    0.00042710668675654,
    0.0001342606967110374,
)
# κ(w) = Σ_k _K64[k] x^k (float64; _K32: float32).
_K64 = (
    0.5272002825625698,
    0.2789327684795331,
    0.11902288162807369,
    0.04689302170112585,
    0.01772928114252772,
    0.006537396083684132,
    0.002370376438074399,
    0.0008486709058199626,
    0.0003013099474839891,
    0.00010750005180946885,
    3.767729795884055e-05,
    1.1478121199447355e-05,
    3.996287846990398e-06,
    2.497969660155115e-06,
    8.613550934000132e-07,
)
_K32 = (
    0.52720028256257,
    0.278927784907833,
    0.11902113873979198,
    0.04695886886039559,
    0.017752311249746577,
    0.006306109156891173,
    0.0022894683417035273,
    0.0011399400820759219,
    0.0004032455567832413,
)

#: Relative accuracy of κ (per dtype size): the Hessian's relative error.
HESSIAN_ACCURACY = {4: 1.5e-6, 8: 5e-11}


def _horner(coefficients: tuple[float, ...], x: Array) -> Array:
    acc = jnp.full_like(x, coefficients[-1])
    for c in coefficients[-2::-1]:
        acc = acc * x + c
    return acc


def unit_log_terms(w: Array) -> tuple[Array, Array]:
    """(s(w), κ(w)) for the scalar parts w ∈ [0, 1] of unit quaternions, any shape.

    Arguments:
        w: scalar parts, ≥ 0 (the sign of the quaternion chosen so), float32 or float64.

    Returns:
        s and κ, each of the shape of w.
    """
    x = 1.0 - 2.0 * w
    if jnp.dtype(w.dtype).itemsize <= 4:
        return _horner(_S32, x), _horner(_K32, x)
    return _horner(_S64, x), _horner(_K64, x)
