"""lie.manifold: retractions and tangent-space gradients over pytrees, and optax on them.

The optax tests fit a continuous-time SE(3) trajectory (a cumulative B-spline) with Adam
and L-BFGS stepping through `lie.manifold.rplus`, and compare the optimum with
`splines.fit_bspline` on the same objective, built here from public pieces only (see
`_objective`). They share the B-spline tests' worker so that fit_bspline compiles once.
"""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import DTYPES, numerical_jacobian
from hypothesis import given, settings
from hypothesis import strategies as st
from jax.flatten_util import ravel_pytree

import lie
import splines
from lie import SE3, SO3
from lie import manifold as mf

KEY = jax.random.PRNGKey(0)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _tree(dtype=np.float64, seed=0):
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    return {
        "R": SO3.sample_uniform(k1, (3,), dtype),
        "T": [SE3.sample_uniform(k2, (2, 2), dtype=dtype)],
        "x": jnp.arange(4.0, dtype=dtype),
        "none": None,
    }


def _deltas(tree, scale, seed):
    rng = np.random.default_rng(seed)
    shapes = {"R": (3, 3), "T": [(2, 2, 6)], "x": (4,), "none": None}
    return jax.tree_util.tree_map(lambda z: scale * rng.normal(size=z), shapes, is_leaf=_is_shape)


def _is_shape(x):
    return isinstance(x, tuple)


def _max_error(a, b):
    return max(
        float(np.max(np.abs(np.asarray(x) - np.asarray(y))))
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True)
    )


def _matrices(tree):
    return jax.tree_util.tree_map(
        lambda x: x.as_matrix() if isinstance(x, lie.Group) else x,
        tree,
        is_leaf=lambda x: isinstance(x, lie.Group),
    )


def test_pytree_structure_and_shapes():
    tree = _tree()
    zero = mf.zero_tangents(tree)
    assert zero["R"].shape == (3, 3) and zero["T"][0].shape == (2, 2, 6)
    assert zero["x"].shape == (4,) and zero["none"] is None
    assert all(np.all(np.asarray(z) == 0) for z in jax.tree_util.tree_leaves(zero))
    moved = jax.jit(mf.rplus)(tree, zero)
    assert isinstance(moved["R"], SO3) and isinstance(moved["T"][0], SE3)
    assert _max_error(moved, tree) < 1e-15
    back = jax.jit(mf.rminus)(moved, tree)
    assert jax.tree_util.tree_structure(back) == jax.tree_util.tree_structure(zero)


@jax.jit
def _round_trip(tree, delta):
    moved = mf.rplus(tree, delta)
    diff = mf.rminus(moved, tree)
    return _matrices(mf.rplus(tree, diff)), _matrices(moved), diff


@settings(max_examples=10)
@given(seed=st.integers(0, 2**16), scale=st.sampled_from([0.0, 1e-8, 0.3, 2.0]))
def test_rplus_rminus_round_trip(seed, scale):
    tree = _tree(np.float64, seed % 3)
    delta = _deltas(tree, scale, seed)
    back, moved, diff = _round_trip(tree, delta)
    assert _max_error(back, moved) < 1e-12
    if scale < 1:  # tangent vectors are unique below the angle π: rminus inverts rplus
        assert _max_error(diff, delta) < 1e-12


@jax.jit
def _single_groups(key):
    r = SO3.sample_uniform(key, (3, 1))
    d = jax.random.normal(key, (4, 3))
    b = SO3.sample_uniform(jax.random.PRNGKey(2), (4,))
    t = SE3.sample_uniform(key, (5,))
    xi = jax.random.normal(jax.random.PRNGKey(3), (5, 6))
    return [
        (lie.rplus(r, d).as_matrix(), (r @ SO3.exp(d)).as_matrix()),
        (lie.rminus(r, b), (b.inverse() @ r).log()),
        (lie.rplus(t, xi).as_matrix(), (t @ SE3.exp(xi)).as_matrix()),
        # jaxlie's order is the other one: its rminus(a, b) = log(a⁻¹b) is rminus(b, a) here.
        (lie.rminus(t, t[0]), (t[0].inverse() @ t).log()),
    ]


def test_single_groups_reduce_to_the_group_maps():
    pairs = _single_groups(KEY)
    assert pairs[0][0].shape == (3, 4, 3, 3) and pairs[1][0].shape == (3, 4, 3)
    for got, want in pairs:
        np.testing.assert_allclose(got, want, atol=1e-13)


def test_rplus_renormalises_and_is_exempt_from_validation():
    r = SO3(wxyz=np.asarray([[2.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, -0.5]]))
    with lie.checks.validation():
        out = jax.jit(mf.rplus)(r, np.zeros(3))
        tree = jax.jit(mf.normalize_all)({"r": r, "a": np.ones(2)})
    np.testing.assert_allclose(np.linalg.norm(out.wxyz, axis=-1), 1.0, atol=1e-15)
    assert float(np.min(out.wxyz[:, 0])) >= 0
    np.testing.assert_allclose(tree["r"].wxyz, [[1, 0, 0, 0], [0, 0, 0, -1]], atol=1e-15)
    np.testing.assert_array_equal(tree["a"], np.ones(2))


def _loss(tree, p):
    r, t = tree["R"], tree["T"][0]
    out = jnp.sum(jnp.sin(r.apply(p[:3]))) + jnp.sum(t.log() ** 2)
    return out + jnp.sum(jnp.cos(tree["x"])) * jnp.sum(r.log()[:, 0])


@pytest.mark.parametrize("dtype", DTYPES)
def test_grad_against_finite_differences(dtype):
    tree = _tree(dtype)
    p = np.random.default_rng(3).normal(size=(3, 3)).astype(dtype)
    value, g = jax.jit(mf.value_and_grad(_loss))(tree, p)
    assert value.dtype == dtype
    np.testing.assert_allclose(value, jax.jit(_loss)(tree, p), rtol=1e-6)
    flat, unflatten = ravel_pytree(mf.zero_tangents(tree))

    @jax.jit
    def f(v):
        tree64 = jax.tree_util.tree_map(lambda x: x.astype(np.float64), tree)
        return _loss(mf.rplus(tree64, unflatten(v)), p.astype(np.float64))

    ref = numerical_jacobian(f, np.zeros(flat.size))
    tol = 2e-3 if dtype == np.float32 else 1e-7
    np.testing.assert_allclose(ravel_pytree(g)[0], ref, atol=tol)


def test_grad_argnums_has_aux_and_kwargs():
    r = _tree()["R"]

    def f(a, w, scale=1.0):
        value = scale * jnp.sum(a.log() ** 2) * w
        return value, {"value": value}

    @jax.jit
    def run(r):
        both = mf.value_and_grad(f, argnums=(0, 1), has_aux=True)(r, 2.0, scale=0.5)
        return both, mf.grad(f, has_aux=True)(r, 2.0, scale=0.5), mf.grad(lambda a: f(a, 1.0)[0])(r)

    ((v, aux), (ga, gw)), (g_only, aux2), g_plain = run(r)
    np.testing.assert_allclose(aux["value"], v)
    assert ga.shape == (3, 3) and gw.shape == () and g_plain.shape == (3, 3)
    np.testing.assert_allclose(gw, v / 2.0)
    np.testing.assert_allclose(aux2["value"], aux["value"])
    np.testing.assert_allclose(g_only, ga, atol=1e-15)
    np.testing.assert_allclose(g_plain, ga, atol=1e-14)
    with pytest.raises(ValueError, match="argnums"):
        mf.grad(lambda a: 0.0, argnums=2)(r)


@jax.jit
def _cotangent_and_tangent(t, p):
    def f(x):
        return jnp.sum(x.apply(p) ** 3)

    return jax.grad(f)(t), mf.grad(f)(t)


def test_jax_grad_returns_a_cotangent_that_manifold_grad_converts():
    # jax.grad with respect to an SO3 gives ∂f/∂q in an SO3 (not a rotation); the tangent
    # gradient is its pairing with ∂(q ⊗ exp(δ))/∂δ = ½ q ⊗ (0, e_i) (and Rᵀ ∂f/∂t for SE3).
    t = _tree()["T"][0][0]
    cot, tangent = _cotangent_and_tangent(t, np.random.default_rng(4).normal(size=(2, 3)))
    assert isinstance(cot, SE3)
    norms = np.linalg.norm(cot.rotation.wxyz, axis=-1)
    assert np.max(np.abs(norms - 1)) > 1e-3
    q = np.asarray(t.rotation.wxyz)
    # q ⊗ (0, e_i) as a matrix acting on e_i: the columns of the left-multiplication matrix.
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    left = np.stack(
        [np.stack([-x, w, z, -y], -1), np.stack([-y, -z, w, x], -1), np.stack([-z, y, -x, w], -1)],
        -1,
    )  # (2, 4, 3): column i is q ⊗ (0, e_i)
    omega = 0.5 * np.einsum("bki,bk->bi", left, np.asarray(cot.rotation.wxyz))
    rot = np.asarray(t.rotation.as_matrix())
    v = np.einsum("bji,bj->bi", rot, np.asarray(cot.translation))
    np.testing.assert_allclose(tangent, np.concatenate([v, omega], -1), atol=1e-12)


def test_bad_input():
    with pytest.raises(ValueError, match="structure"):
        mf.rplus({"a": SO3.identity()}, {"b": jnp.zeros(3)})
    with pytest.raises(ValueError, match="both be SO3 or both SE3"):
        mf.rminus({"a": SO3.identity()}, {"a": SE3.identity()})
    with pytest.raises(ValueError, match="both be SO3 or both SE3"):
        mf.rminus([jnp.zeros(3)], [SO3.identity()])
    with pytest.raises(ValueError, match=r"`delta` must have shape \(\.\.\., 6\)"):
        mf.rplus(SE3.identity(), jnp.zeros(3))
    with pytest.raises(ValueError, match="batch shape"):
        mf.rplus(SO3.identity((2,)), jnp.zeros((3, 3)))


# ---------------------------------------------------------------------------------------
# optax: a continuous-time SE(3) fit reaches fit_bspline's optimum.

pytestmark_bspline = pytest.mark.xdist_group("bspline")

# Gauss–Legendre nodes on [0, 1] (two per knot interval) and fit_bspline's settings.
_GL = (0.5 - 0.5 / math.sqrt(3.0), 0.5 + 0.5 / math.sqrt(3.0))
_DT, _SIGMA, _SMOOTH, _STEPS = 0.3, 0.02, (1.0, 1.0), 1000


def _data(dtype):
    rng = np.random.default_rng(10)
    t = np.sort(rng.uniform(0.0, 2.0, 40))
    t[0], t[-1] = 0.0, 2.0
    rotvec = np.stack([0.8 * np.sin(1.3 * t), 0.5 * np.cos(0.7 * t), 0.4 * t], -1)
    pos = np.stack([np.cos(t), np.sin(1.5 * t), 0.3 * t], -1)
    rot = lie.rplus(
        SO3.exp(jnp.asarray(rotvec, dtype)), jnp.asarray(_SIGMA * rng.normal(size=(40, 3)), dtype)
    )
    return t, SE3(rot, jnp.asarray(pos + _SIGMA * rng.normal(size=(40, 3)), dtype))


def _objective(times, poses):
    """fit_bspline's problem from public pieces: its control points' initial guess and cost.

    fit_bspline (see its docstring) fits M = ⌈span/dt⌉ + 3 control points with the spline
    starting at the first sample time, initialised at the samples nearest to each control
    point's centre t₀ + (k − 1)·dt, and minimises Σ‖log(R(tₙ)⁻¹Rₙ)‖²/σ_R² +
    Σ‖p(tₙ) − pₙ‖²/σ_p² + λ_α ∫‖α‖² + λ_a ∫‖a‖², the integrals by two-point Gauss–Legendre
    quadrature on each knot interval (exact for ∫‖a‖², whose integrand is quadratic there).
    """
    t0, span = float(times[0]), float(times[-1] - times[0])
    m = math.ceil(span / _DT * (1 + 1e-9)) + 3
    nearest = np.clip(np.searchsorted(times, t0 + (np.arange(m) - 1.0) * _DT), 0, len(times) - 1)
    s = (t0 + (np.arange(m - 3)[:, None] + np.asarray(_GL)[None]) * _DT).ravel()
    dtype = poses.dtype
    t, s = jnp.asarray(times, dtype), jnp.asarray(s, dtype)
    w = 0.5 * _DT

    def cost(control):
        spline = splines.CumulativeBSpline(control, t0, _DT)
        fitted = spline.evaluate(t)
        r_rot = lie.rminus(poses.rotation, fitted.rotation) / _SIGMA
        r_pos = (fitted.translation - poses.translation) / _SIGMA
        alpha, acc = spline.angular_acceleration(s), spline.linear_acceleration(s)
        smooth = _SMOOTH[0] * w * jnp.sum(alpha * alpha) + _SMOOTH[1] * w * jnp.sum(acc * acc)
        return jnp.sum(r_rot * r_rot) + jnp.sum(r_pos * r_pos) + smooth

    return poses[jnp.asarray(nearest)], cost


def _adam(cost, init):
    import optax

    opt = optax.adam(optax.exponential_decay(3e-2, _STEPS, 1e-6 / 3e-2))

    def step(carry, _):
        params, state = carry
        value, grads = mf.value_and_grad(cost)(params)
        updates, state = opt.update(grads, state)
        return (mf.rplus(params, updates), state), value

    state = opt.init(mf.zero_tangents(init))
    (params, _), values = jax.lax.scan(step, (init, state), None, length=_STEPS)
    return params, values


def _lbfgs(cost, init):
    # L-BFGS remembers differences of parameters: it gets the running sum of the tangent
    # steps as its "parameters" (the steps are in each point's own right-perturbation
    # frame, transported unchanged), and its line search evaluates cost(x ⊕ (p − pₖ)).
    # A backtracking line search: the same optimum as optax's default zoom search, whose
    # program compiles about 2.5× longer.
    import optax

    opt = optax.lbfgs(linesearch=optax.scale_by_backtracking_linesearch(max_backtracking_steps=20))

    def step(carry, _):
        params, flat, state = carry
        value, grads = mf.value_and_grad(cost)(params)

        def along(p):
            return cost(mf.rplus(params, jax.tree_util.tree_map(jnp.subtract, p, flat)))

        updates, state = opt.update(grads, state, flat, value=value, grad=grads, value_fn=along)
        flat = jax.tree_util.tree_map(jnp.add, flat, updates)
        return (mf.rplus(params, updates), flat, state), value

    zero = mf.zero_tangents(init)
    (params, _, _), values = jax.lax.scan(step, (init, zero, opt.init(zero)), None, length=_STEPS)
    return params, values


@functools.lru_cache(maxsize=1)
def _reference_cost():
    """fit_bspline's optimum (float64), and its own report of the cost there."""
    times, poses = _data(np.float64)
    spline, info = splines.fit_bspline(
        times, poses, _DT, rotation_sigma=_SIGMA, translation_sigma=_SIGMA, smoothness=_SMOOTH
    )
    return float(jax.jit(_objective(times, poses)[1])(spline.control)), float(info.cost)


@pytestmark_bspline
@pytest.mark.parametrize(
    "method, dtype",
    [("adam", np.float64), ("lbfgs", np.float64), ("adam", np.float32)],
)
def test_optax_reaches_the_fit_bspline_optimum(method, dtype):
    pytest.importorskip("optax")
    reference, reported = _reference_cost()
    # The objective here is fit_bspline's: its reported cost at its solution agrees.
    np.testing.assert_allclose(reported, reference, rtol=1e-9)
    init, cost = _objective(*_data(dtype))
    params, values = jax.jit(_adam if method == "adam" else _lbfgs, static_argnums=0)(cost, init)
    assert params.dtype == dtype and np.all(np.isfinite(values))
    norms = np.linalg.norm(params.rotation.wxyz, axis=-1)
    assert np.max(np.abs(norms - 1.0)) <= (1e-6 if dtype == np.float64 else 1e-5)
    # Same optimum: the final cost within 1e-6 of fit_bspline's, relative (float32: the
    # float64 optimum, to 1e-5). The float32 data are the float64 data rounded, which moves
    # the optimum by about 1e-7 relative.
    final = float(jax.jit(cost)(params))
    rtol = 1e-6 if dtype == np.float64 else 1e-5
    assert abs(final - reference) <= rtol * reference, (final, reference)
    assert float(values[0]) > 2 * reference  # it started far from the optimum
