"""Both paths of lie's backend-chosen functions, called directly on the CPU.

`sincos` and `log_factor` pick a polynomial on the CPU and the native functions elsewhere
(`jax.lax.platform_dependent`); CI only has a CPU, so each path is called by name here and
compared with numpy references (long double where float64 needs checking) over wide
ranges and at the special points: 0, tiny, the quadrant and branch boundaries, w = 0, n = 0.
"""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import DTYPES

from lie import _numerics as nm

with_dtypes = pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: d.__name__)
EPS = {np.float32: float(np.finfo(np.float32).eps), np.float64: float(np.finfo(np.float64).eps)}
# The polynomial sin/cos reduce the argument exactly below these magnitudes.
EXACT_RANGE = {np.float32: 2.0**13, np.float64: 2.0**27}


def _around(x, dtype, k=2):
    """x and its k nearest floats of `dtype` on each side."""
    x = np.asarray(x, dtype)
    out = [x]
    lo, hi = x, x
    for _ in range(k):
        lo, hi = np.nextafter(lo, dtype(-np.inf)), np.nextafter(hi, dtype(np.inf))
        out += [lo, hi]
    return np.concatenate([np.ravel(o) for o in out])


def _sincos_points(dtype):
    rng = np.random.default_rng(0)
    top = EXACT_RANGE[dtype]
    k = np.arange(-16, 17)
    special = [
        [0.0, -0.0, 1e-30, -1e-30, 1e-8, np.finfo(dtype).tiny, 1.0, -1.0],
        k * (np.pi / 2),  # zeros of sin or cos
        (k + 0.5) * (np.pi / 2),  # where the reduction switches quadrant
        [top / 2, -top / 2, top * 0.99],
    ]
    pts = np.concatenate([_around(np.concatenate(special), dtype)])
    wide = np.concatenate(
        [
            rng.uniform(-10, 10, 2000),
            np.exp(rng.uniform(np.log(1e-6), np.log(top), 2000)) * rng.choice([-1, 1], 2000),
        ]
    )
    return np.concatenate([pts, wide.astype(dtype)]).astype(dtype)


@jax.jit
def _sincos_all(x):
    return {
        "polynomial": nm.sincos_polynomial(x),
        "native": nm.sincos_native(x),
        "chosen": nm.sincos(x),
        "sin": nm.sin(x),
        "cos": nm.cos(x),
    }


@with_dtypes
def test_sincos_both_paths_against_numpy(dtype):
    x = _sincos_points(dtype)
    out = _sincos_all(jnp.asarray(x))
    ref_sin, ref_cos = np.sin(x.astype(np.longdouble)), np.cos(x.astype(np.longdouble))
    # |sin| ≤ 1, so the error is measured against ulp(1): a few roundings of the dtype.
    for path in ("polynomial", "native"):
        s, c = (np.asarray(v, np.longdouble) for v in out[path])
        assert s.dtype == np.longdouble and out[path][0].dtype == dtype
        err = np.maximum(np.abs(s - ref_sin), np.abs(c - ref_cos)) / EPS[dtype]
        assert err.max() <= 4, (path, err.max(), x[np.argmax(err)])
    # exact values at ±0
    s, c = (np.asarray(v) for v in out["polynomial"])
    assert s[0] == 0 and c[0] == 1 and s[1] == 0 and c[1] == 1
    # on the CPU the chosen path is the polynomial, bit for bit
    for a, b in zip(out["chosen"], out["polynomial"]):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(out["sin"], out["polynomial"][0])
    np.testing.assert_array_equal(out["cos"], out["polynomial"][1])


@with_dtypes
def test_sincos_polynomial_stays_on_the_unit_circle_beyond_its_range(dtype):
    # Where no float resolves the angle any more, (sin, cos) is still a point on the circle.
    logs = np.linspace(np.log(EXACT_RANGE[dtype]), np.log(float(np.finfo(dtype).max)), 250)
    x = (np.exp(logs[:-1]) * np.where(np.arange(249) % 2, -1.0, 1.0)).astype(dtype)
    s, c = (np.asarray(v, np.float64) for v in _sincos_all(jnp.asarray(x))["polynomial"])
    assert np.all(np.isfinite(s)) and np.all(np.isfinite(c))
    np.testing.assert_allclose(s * s + c * c, 1.0, atol=4 * EPS[dtype])


@functools.partial(jax.jit, static_argnames="f")
def _grads(f, x):
    """Derivatives of each output of f (elementwise) w.r.t. each input, by forward mode.

    f returns a tuple of arrays; the result has one (N, len(outputs)) array per input.
    """
    return jax.vmap(jax.jacfwd(lambda *a: jnp.stack(f(*a)), argnums=tuple(range(len(x)))))(*x)


def _log_factor_polynomial(w, n2):
    return (nm.log_factor_polynomial(w, n2),)


def _log_factor_native(w, n2):
    return (nm.log_factor_native(w, n2),)


@with_dtypes
def test_sincos_gradients(dtype):
    # 0, the quadrant boundaries ±π/4 + kπ/2 (the reduction switches there) and others
    x = np.asarray(
        [0.0, 1e-20, 0.5, np.pi / 4, -np.pi / 4, 3 * np.pi / 4, np.pi / 2, 3.0, -7.0, 100.0], dtype
    )
    for f in (nm.sincos_polynomial, nm.sincos_native):
        (d,) = (np.asarray(v, np.float64) for v in _grads(f, (jnp.asarray(x),)))
        assert np.all(np.isfinite(d))
        xl = x.astype(np.float64)
        np.testing.assert_allclose(d[:, 0], np.cos(xl), atol=4 * EPS[dtype] * 8)
        np.testing.assert_allclose(d[:, 1], -np.sin(xl), atol=4 * EPS[dtype] * 8)
        assert d[0, 0] == 1 and d[0, 1] == 0  # exact at 0


# ---------------------------------------------------------------------------------------
# log_factor(w, n2) = θ/n with θ = 2 atan2(n, w), n = √n2, for w ≥ 0.


def _log_factor_reference(w, n2):
    w, n2 = np.asarray(w, np.longdouble), np.asarray(n2, np.longdouble)
    n = np.sqrt(n2)
    safe = np.where(n > 0, n, 1)
    return np.where(n > 0, 2 * np.arctan2(n, w) / safe, 2 / np.where(w > 0, w, 1))


def _log_factor_points(dtype):
    rng = np.random.default_rng(1)
    # random angles in (0, π] on the unit sphere, then at many scales
    theta = np.concatenate([rng.uniform(0, np.pi, 1000), np.geomspace(1e-6, np.pi, 200)])
    half = 0.5 * theta
    w, n = np.cos(half), np.sin(half)
    # the branch boundaries n/w = tan(π/16), tan(π/8), 1, tan(3π/16), and w = 0
    ratios = np.tan(np.array([1 / 16, 1 / 8, 3 / 16, 1 / 4, 3 / 8, 7 / 16]) * np.pi)
    bw = 1 / np.sqrt(1 + ratios**2)
    boundary_w = np.concatenate([_around(bw, np.float64, 3), [0.0, 0.0, 1e-12, 1e-30, 1.0, 1.0]])
    boundary_n = np.concatenate(
        [np.sqrt(1 - np.minimum(boundary_w[:-6], 1) ** 2), [1.0, 0.5, 1.0, 1.0, 0.0, 1e-12]]
    )
    w, n = np.concatenate([w, boundary_w]), np.concatenate([n, boundary_n])
    big = 1e150 if dtype == np.float64 else 1e15
    scales = [1.0, 1e-3, 1e3, 1 / big, big]
    w = np.concatenate([w * s for s in scales]).astype(dtype)
    n2 = (np.concatenate([n * s for s in scales]) ** 2).astype(dtype)
    # XLA's CPU flushes subnormal inputs to zero: keep w and n2 zero or normal.
    normal = (n2 == 0) | (n2 >= np.finfo(dtype).tiny)
    normal &= (w == 0) | (w >= np.finfo(dtype).tiny)
    return w[normal], n2[normal]


@jax.jit
def _log_factor_all(w, n2):
    return {
        "polynomial": nm.log_factor_polynomial(w, n2),
        "native": nm.log_factor_native(w, n2),
        "chosen": nm.log_factor(w, n2),
    }


@with_dtypes
def test_log_factor_both_paths_against_numpy(dtype):
    w, n2 = _log_factor_points(dtype)
    out = _log_factor_all(jnp.asarray(w), jnp.asarray(n2))
    ref = _log_factor_reference(w, n2)
    assert np.all(np.isfinite(ref))
    for path in ("polynomial", "native"):
        got = np.asarray(out[path], np.longdouble)
        assert out[path].dtype == dtype
        rel = np.abs(got - ref) / np.abs(ref) / EPS[dtype]
        assert rel.max() <= 8, (path, rel.max(), w[np.argmax(rel)], n2[np.argmax(rel)])
    np.testing.assert_array_equal(out["chosen"], out["polynomial"])


@with_dtypes
def test_log_factor_special_values(dtype):
    # n = 0: θ/n → 2/w; w = 0 (θ = π): π/n; both scale invariant: s(cw, c²n2) = s/c.
    w = np.asarray([1.0, 2.0, 0.25, 0.0, 0.0, 0.0], dtype)
    n2 = np.asarray([0.0, 0.0, 0.0, 1.0, 4.0, 0.25], dtype)
    want = np.asarray([2.0, 1.0, 8.0, np.pi, np.pi / 2, 2 * np.pi])
    out = _log_factor_all(jnp.asarray(w), jnp.asarray(n2))
    for path in ("polynomial", "native"):
        np.testing.assert_allclose(out[path], want, rtol=2 * EPS[dtype], err_msg=path)


@with_dtypes
def test_log_factor_gradients_at_n_zero_and_w_zero(dtype):
    # s = (2/w)(1 − z²/3 + …), z² = n2/w², near n = 0: ∂s/∂w = −2/w², ∂s/∂n2 = −2/(3w³).
    # s = 2 atan2(n, w)/n near w = 0: ∂s/∂w = −2/n², ∂s/∂n2 = −π/(2n³).
    w = np.asarray([1.0, 0.5, 0.0, 0.0], dtype)
    n2 = np.asarray([0.0, 0.0, 1.0, 0.25], dtype)
    n = np.sqrt(n2.astype(np.float64))
    ww = w.astype(np.float64)
    with np.errstate(divide="ignore"):
        dw = np.where(n2 == 0, -2 / ww**2, -2 / n**2)
        dn2 = np.where(n2 == 0, -2 / (3 * ww**3), -np.pi / (2 * n**3))
    for f in (_log_factor_polynomial, _log_factor_native):
        gw, gn2 = (
            np.asarray(v, np.float64)[:, 0] for v in _grads(f, (jnp.asarray(w), jnp.asarray(n2)))
        )
        assert np.all(np.isfinite(gw)) and np.all(np.isfinite(gn2)), f.__name__
        np.testing.assert_allclose(gw, dw, rtol=8 * EPS[dtype], err_msg=f.__name__)
        np.testing.assert_allclose(gn2, dn2, rtol=8 * EPS[dtype], err_msg=f.__name__)


def test_materialize_is_the_identity_in_value():
    x = jnp.linspace(-3.0, 3.0, 7)
    np.testing.assert_array_equal(jax.jit(nm.materialize)(x), x)
    a, b = jax.jit(nm.materialize)((x, 2 * x))
    np.testing.assert_array_equal(a, x)
    np.testing.assert_array_equal(b, 2 * x)
    np.testing.assert_array_equal(
        jax.jit(jax.grad(lambda y: jnp.sum(nm.materialize(y) ** 2)))(x), 2 * x
    )


# ---------------------------------------------------------------------------------------
# lie.kinematics.jacobian_coefficients: (f₁, f₂, g₁, g₂, h) of J_r, J_r⁻¹ and C.

_BERNOULLI = (1 / 6, -1 / 30, 1 / 42, -1 / 30, 5 / 66, -691 / 2730, 7 / 6, -3617 / 510)


def _jacobian_coefficients_reference(theta):
    """Long double: closed forms above θ = 0.5, Taylor series (to θ¹⁶) below."""
    t = np.asarray(theta, np.longdouble)
    out = np.zeros((5, t.size), np.longdouble)
    big = t > 0.5
    tb = t[big]
    s, c = np.sin(tb), np.cos(tb)
    out[:, big] = [
        (1 - c) / tb**2,
        (tb - s) / tb**3,
        (2 * c + tb * s - 2) / tb**4,
        (3 * s - tb * c - 2 * tb) / tb**5,
        (1 - (tb / 2) / np.tan(tb / 2)) / tb**2,
    ]
    t2 = t[~big] ** 2
    fact = [np.longdouble(math.factorial(k)) for k in range(24)]
    for k in range(9):
        sign = (-1) ** k
        out[0, ~big] += sign * t2**k / fact[2 * k + 2]
        out[1, ~big] += sign * t2**k / fact[2 * k + 3]
        out[2, ~big] += sign * (-2 - 2 * k) * t2**k / fact[2 * k + 4]  # m = k + 2
        out[3, ~big] += sign * (-2 - 2 * k) * t2**k / fact[2 * k + 5]
        if k < len(_BERNOULLI):
            out[4, ~big] += sign * np.longdouble(_BERNOULLI[k]) * t2**k / fact[2 * k + 2]
    return out.astype(np.float64)


@with_dtypes
def test_jacobian_coefficients_against_long_double(dtype):
    from lie import kinematics as kin

    theta = np.asarray(
        [0.0, 1e-30, 1e-8, 1e-4, 0.01, 0.3, 0.5, 0.7, 1.0, 2.0, 3.0, np.pi - 1e-6, np.pi]
    )
    axes = np.random.default_rng(3).normal(size=(theta.size, 3))
    p = (axes / np.linalg.norm(axes, axis=-1, keepdims=True) * theta[:, None]).astype(dtype)
    got = np.asarray(kin.jacobian_coefficients(jnp.asarray(p)), np.float64)
    assert got.shape == (5, theta.size)
    ref = _jacobian_coefficients_reference(np.linalg.norm(p.astype(np.float64), axis=-1))
    # Relative to the size of each coefficient (f₁ ≤ 1/2, f₂ ≤ 1/6, |g₁| ≤ 1/12, ...).
    scale = np.max(np.abs(ref), axis=1, keepdims=True)
    # g₂'s closed form cancels 160-fold at θ = 1 (float32: about 60 ulp).
    ulps = 256 if dtype == np.float32 else 64
    err = np.abs(got - ref) / scale
    assert np.max(err) <= ulps * EPS[dtype], (np.max(err, axis=1), np.argmax(err, axis=1))
    # Beyond 2π (h is singular at 2πk): the other four stay right.
    far = jnp.asarray(np.asarray([[7.0, 0.0, 0.0], [0.0, -10.0, 3.0]], dtype))
    ref_far = _jacobian_coefficients_reference(np.linalg.norm(np.asarray(far, np.float64), axis=-1))
    got_far = np.asarray(kin.jacobian_coefficients(far), np.float64)
    assert np.max(np.abs(got_far[:4] - ref_far[:4]) / scale[:4]) <= 256 * EPS[dtype]


def test_jacobian_coefficients_gradients_are_finite_at_zero_and_pi():
    from lie import kinematics as kin

    def total(p):
        return jnp.sum(kin.jacobian_coefficients(p) * jnp.asarray([1.0, 2.0, 3.0, 4.0, 5.0]))

    for p in ([0.0, 0.0, 0.0], [np.pi, 0.0, 0.0], [0.3, -0.2, 0.9]):
        x = np.asarray(p)
        g = np.asarray(jax.grad(total)(jnp.asarray(x)))
        assert np.all(np.isfinite(g))
        fd = [
            (total(jnp.asarray(x + d)) - total(jnp.asarray(x - d))) / 2e-6 for d in 1e-6 * np.eye(3)
        ]
        np.testing.assert_allclose(g, fd, atol=1e-7)
