"""The SE(3) Jacobians (closed-form Q block) against the 0.1 formula, expm/logm and jaxlie.

Awkward points: θ = 0, 1e-8, both sides of the coefficients' series threshold θ² = 1,
π − 1e-6, exactly π about several axes, θ between π and 2π; float32 and float64.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from common import AXES, DTYPES, numerical_jacobian

import lie
from lie import SE3

FUNCTIONS = (
    lie.se3_left_jacobian,
    lie.se3_right_jacobian,
    lie.se3_left_jacobian_inverse,
    lie.se3_right_jacobian_inverse,
)


def _twists():
    rng = np.random.default_rng(0)
    out = []
    for axis in AXES:
        for theta in (0.0, 1e-8, 1e-4, 0.5, 1.0 - 1e-9, 1.0 + 1e-9, 2.0, np.pi - 1e-6, np.pi, 4.5):
            out.append(np.concatenate([rng.normal(size=3), theta * axis]))
    out.append(np.concatenate([rng.normal(size=3), np.zeros(3)]))
    out.append(np.zeros(6))
    return np.stack(out)


# ---------------------------------------------------------------------------------------
# The 0.1 implementation, in numpy: J_l from its series/closed form and Barfoot's Q from
# eleven 3×3 products, with coefficients from long Taylor series below θ = 1.


def _coefficient(theta, series, exact):
    if theta < 1.0:
        return sum(c * theta ** (2 * k) for k, c in enumerate(series))
    return exact(theta)


_F = math.factorial
_C_COS = ([(-1) ** k / _F(2 * k + 2) for k in range(20)], lambda t: (1 - math.cos(t)) / t**2)
_C_SIN = ([(-1) ** k / _F(2 * k + 3) for k in range(20)], lambda t: (t - math.sin(t)) / t**3)
_C_Q2 = (
    [(-1) ** k / _F(2 * k + 4) for k in range(20)],
    lambda t: (t * t + 2 * math.cos(t) - 2) / (2 * t**4),
)
_C_Q3 = (
    [(-1) ** k * (k - 1) / _F(2 * k + 1) for k in range(2, 22)],
    lambda t: (2 * t - 3 * math.sin(t) + t * math.cos(t)) / (2 * t**5),
)


def _hat(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def _reference(xi):
    """(J_l, J_r, J_l⁻¹, J_r⁻¹) of a float64 twist by the 0.1 formulas."""

    def left(x):
        v, w = x[:3], x[3:]
        t = float(np.linalg.norm(w))
        c_cos, c_sin = _coefficient(t, *_C_COS), _coefficient(t, *_C_SIN)
        c2, c3 = _coefficient(t, *_C_Q2), _coefficient(t, *_C_Q3)
        wx, vx = _hat(w), _hat(v)
        j = np.eye(3) + c_cos * wx + c_sin * wx @ wx
        wv, vw, ww = wx @ vx, vx @ wx, wx @ wx
        wvw = wv @ wx
        q = (
            0.5 * vx
            + c_sin * (wv + vw + wvw)
            + c2 * (ww @ vx + vw @ wx - 3 * wvw)
            + c3 * (wvw @ wx + ww @ vw)
        )
        return np.block([[j, q], [np.zeros((3, 3)), j]])

    jl, jr = left(xi), left(-xi)
    return jl, jr, np.linalg.inv(jl), np.linalg.inv(jr)


def _twist_matrix(xi):
    m = np.zeros((4, 4))
    m[:3, :3] = _hat(xi[3:])
    m[:3, 3] = xi[:3]
    return m


def _vee(m):
    return np.array([m[0, 3], m[1, 3], m[2, 3], m[2, 1], m[0, 2], m[1, 0]])


@jax.jit
def _all(xi):
    return tuple(f(xi) for f in FUNCTIONS)


@pytest.mark.parametrize("dtype", DTYPES)
def test_values_match_the_01_formula_at_awkward_points(dtype):
    xis = _twists()
    got = _all(jnp.asarray(xis, dtype))
    assert all(g.dtype == dtype and g.shape == (len(xis), 6, 6) for g in got)
    for n, xi in enumerate(xis):
        theta = np.linalg.norm(xi[3:])
        scale = (1 + np.abs(xi).max()) ** 2
        for k, want in enumerate(_reference(xi)):
            if k >= 2 and theta > 4:  # the inverses grow like 1/(2π − θ)
                scale *= 10
            tol = (1e-13 if dtype == np.float64 else 2e-6) * scale
            np.testing.assert_allclose(got[k][n], want, atol=tol, err_msg=f"{k} at {xi}")


def test_against_expm_logm_finite_differences():
    # J_l(ξ) = ∂/∂δ log(exp(ξ + δ) exp(ξ)⁻¹), J_r(ξ) = ∂/∂δ log(exp(ξ)⁻¹ exp(ξ + δ)) at 0,
    # with scipy's expm/logm (an independent exp and log).
    for xi in _twists()[::3]:
        e_inv = scipy.linalg.expm(-_twist_matrix(xi))

        def left(d, xi=xi, e_inv=e_inv):
            return _vee(
                np.real(scipy.linalg.logm(scipy.linalg.expm(_twist_matrix(xi + d)) @ e_inv))
            )

        def right(d, xi=xi, e_inv=e_inv):
            return _vee(
                np.real(scipy.linalg.logm(e_inv @ scipy.linalg.expm(_twist_matrix(xi + d))))
            )

        jl, jr, jl_inv, jr_inv = (np.asarray(j) for j in _all(jnp.asarray(xi[None])))
        scale = 1 + np.abs(xi).max() ** 2
        np.testing.assert_allclose(jl[0], numerical_jacobian(left, np.zeros(6)), atol=1e-8 * scale)
        np.testing.assert_allclose(jr[0], numerical_jacobian(right, np.zeros(6)), atol=1e-8 * scale)
        if np.linalg.norm(xi[3:]) < 4:
            np.testing.assert_allclose(jl_inv[0] @ jl[0], np.eye(6), atol=1e-12 * scale)
            np.testing.assert_allclose(jr_inv[0] @ jr[0], np.eye(6), atol=1e-12 * scale)


@pytest.mark.parametrize("dtype", DTYPES)
def test_right_inverse_is_jaxlie_jlog(dtype):
    jaxlie = pytest.importorskip("jaxlie")
    # jaxlie's closed form cancels catastrophically for 0 < θ ≲ 0.1 (about ε/θ⁴; at θ = 1e-4
    # its entries are off by 1e-4, where ours agree with the 0.1 series and with expm/logm).
    xis = _twists()
    theta = np.linalg.norm(xis[:, 3:], axis=-1)
    xis = xis[(theta == 0) | ((theta > 0.3) & (theta < np.pi - 1e-3))]

    @jax.jit
    def both(xi):
        t = SE3.exp(xi)
        with jax.numpy_rank_promotion("allow"):
            ref = jaxlie.SE3(t.parameters()).jlog()
        return lie.se3_right_jacobian_inverse(t.log()), ref

    ours, ref = both(jnp.asarray(xis, dtype))
    np.testing.assert_allclose(ours, ref, atol=1e-10 if dtype == np.float64 else 2e-4)


@pytest.mark.parametrize("dtype", DTYPES)
def test_gradients_finite_at_awkward_points_and_match_finite_differences(dtype):
    xis = jnp.asarray(_twists(), dtype)
    # The right Jacobians are the left ones at −ξ (the same code): the left ones suffice.
    fns = (lie.se3_left_jacobian, lie.se3_left_jacobian_inverse)
    grads = jax.jit(jax.vmap(lambda x: tuple(jax.jacfwd(f)(x) for f in fns)))(xis)
    rev = jax.jit(jax.vmap(jax.jacrev(lie.se3_left_jacobian_inverse)))(xis)
    assert all(np.all(np.isfinite(g)) for g in grads) and np.all(np.isfinite(rev))
    atol = 1e-4 if dtype == np.float32 else 1e-12
    np.testing.assert_allclose(rev, grads[1], rtol=1e-4, atol=atol)
    if dtype == np.float64:
        f = jax.jit(lie.se3_left_jacobian)
        for n in (3, 13, 27):  # generic points on both sides of the series threshold
            ref = numerical_jacobian(f, np.asarray(xis[n]))
            np.testing.assert_allclose(grads[0][n], ref, atol=1e-7)


def test_bad_element_is_nan_only_there():
    xi = np.random.default_rng(1).normal(size=(4, 6))
    xi[2, 4] = np.nan
    for out in _all(jnp.asarray(xi)):
        bad = ~np.all(np.isfinite(np.asarray(out)), axis=(-2, -1))
        np.testing.assert_array_equal(bad, [False, False, True, False])
    with pytest.raises(ValueError, match=r"`xi` must have shape \(\.\.\., 6\)"):
        lie.se3_left_jacobian(jnp.zeros(3))
