"""The package's own solvers of the iterative means: `geodesic_mean`'s default Newton
root finder (`smoothing._solvers.NewtonMean`, an optimistix solver) and `robust_mean`'s
IRLS fixed point (one fused pass over the data per step, per set under ``vmap``,
gradients by optimistix's implicit differentiation of the stationarity condition).

Checked against independent float64 references (scipy's Karcher / IRLS iteration to 1e-15
steps, sets whose mean is known by symmetry) in both dtypes, on awkward sets (one sample,
samples near π from the mean, sets wider than the ball where the mean is unique, uniform
random sets, weights over 300 decades), for the same minimiser as optimistix's
Gauss–Newton (the solver it replaces) from the same start, honest ``converged`` flags, and
gradients (finite differences, forward = reverse mode, finite at the awkward sets).
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest
from common import rotation_of, tangent_perturb
from mean_references import angle_np, irls_np, sample_sets
from scipy.spatial.transform import Rotation

import lie
import smoothing

SHAPE = (2, 12)  # as in test_smoothing_means.py: shared compilations
TOL = {np.float64: 1e-12, np.float32: 3e-6}  # against a float64 reference, radians


def so3(q, dtype=np.float64):
    return lie.SO3(wxyz=jnp.asarray(q, dtype))


def stationarity_np(m, q, w=None):
    """|Σ w_k log(mᵀR_k)| and Σ w_k θ_k² of one set in float64 (scipy)."""
    om = (rotation_of(np.asarray(m, np.float64)).inv() * rotation_of(q)).as_rotvec()
    w = np.ones(len(q)) if w is None else w
    return np.linalg.norm(w @ om), float(w @ np.sum(om**2, axis=1))


def star(a, seed):
    """Two sets of 6 rotations c·exp(±a u_j), three random axes u_j: the centre c is a
    stationary point by symmetry (a local minimum for a < π), at distance a from all."""
    rng = np.random.default_rng(seed)
    c = rng.standard_normal((2, 1, 4))
    c /= np.linalg.norm(c, axis=-1, keepdims=True)
    u = rng.standard_normal((2, 3, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    omega = np.concatenate([a * u, -a * u], axis=1)
    return tangent_perturb(np.broadcast_to(c, (2, 6, 4)), omega), c[:, 0]


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_newton_matches_the_karcher_reference(dtype):
    # Tight and wide sets, with weights over twelve decades (one sample nearly ignored).
    w = np.random.default_rng(60).uniform(0.1, 2.0, SHAPE)
    w[:, 0] = 1e-12
    for spread, seed in ((0.05, 61), (0.8, 62)):
        q = sample_sets(seed, SHAPE, spread)
        m, info = smoothing.geodesic_mean(so3(q, dtype), w.astype(dtype), return_info=True)
        assert m.wxyz.dtype == dtype and bool(np.all(np.asarray(info["converged"])))
        ref = np.stack([irls_np(q[i], w[i]) for i in range(2)])
        assert np.max(angle_np(np.asarray(m.wxyz, np.float64), ref)) < TOL[dtype]


def test_weights_over_three_hundred_decades():
    q = sample_sets(63, SHAPE, 0.5)
    w = 10.0 ** np.random.default_rng(64).uniform(-300, 0, SHAPE)
    m = smoothing.geodesic_mean(so3(q), w)
    ref = np.stack([irls_np(q[i], w[i]) for i in range(2)])
    assert np.max(angle_np(np.asarray(m.wxyz), ref)) < 1e-12


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_one_sample_is_its_own_mean(dtype):
    q = sample_sets(65, (2, 1), 0.5)
    m, info = smoothing.geodesic_mean(so3(q, dtype), return_info=True)
    assert np.max(angle_np(np.asarray(m.wxyz, np.float64), q[:, 0])) < TOL[dtype]
    assert np.all(np.asarray(info["num_steps"]) == 1)  # the start is already the mean
    assert bool(np.all(np.asarray(info["converged"])))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_symmetric_sets_inside_and_beyond_the_ball(dtype):
    # a = 1 (inside the ball of radius π/2): the mean is the centre, from the default start.
    q, c = star(1.0, 66)
    m, info = smoothing.geodesic_mean(so3(q, dtype), return_info=True)
    assert np.max(angle_np(np.asarray(m.wxyz, np.float64), c)) < TOL[dtype]
    # a = 2.5 (beyond it): the centre is a local minimum; Newton returns to it from a start
    # 0.06 rad away.
    q, c = star(2.5, 67)
    start = so3(tangent_perturb(c, np.array([[0.05, -0.02, 0.03], [-0.04, 0.01, 0.02]])), dtype)
    m, info = smoothing.geodesic_mean(so3(q, dtype), init=start, return_info=True)
    assert bool(np.all(np.asarray(info["converged"])))
    assert np.max(angle_np(np.asarray(m.wxyz, np.float64), c)) < 10 * TOL[dtype]


def test_samples_near_pi_from_the_mean():
    # Every sample at π − 1e-3 (and π − 1e-6) from the centre: the Hessian across each
    # sample nearly vanishes and the cost has kinks (the cut locus) within 1e-3 of the
    # centre. From the centre Newton stays there; from the default start it reaches
    # another stationary point, of lower cost, and says so only when it is one.
    for a in (np.pi - 1e-3, np.pi - 1e-6):
        q, c = star(a, 68)
        m, info = smoothing.geodesic_mean(so3(q), init=so3(c), return_info=True)
        assert bool(np.all(np.asarray(info["converged"])))
        assert np.max(angle_np(np.asarray(m.wxyz), c)) < 1e-12
        m, info = smoothing.geodesic_mean(so3(q), return_info=True)
        for i in range(2):
            assert bool(info["converged"][i])
            grad, cost = stationarity_np(m.wxyz[i], q[i])
            assert grad < 1e-9 and cost <= stationarity_np(c[i], q[i])[1]
            np.testing.assert_allclose(float(info["cost"][i]), cost, rtol=1e-12)


def test_same_minimiser_as_optimistix_gauss_newton():
    # The solver replaced as the default, from the same (default) start: tight, wide and
    # uniform random sets (the last have several local minima; both reach the same one).
    gn = optx.GaussNewton(rtol=1e-12, atol=1e-12)
    uniform = np.roll(Rotation.random(24, random_state=69).as_quat(), 1, -1).reshape((*SHAPE, 4))
    for q in (sample_sets(70, SHAPE, 0.3), sample_sets(71, SHAPE, 1.2), uniform):
        m, info = smoothing.geodesic_mean(so3(q), return_info=True)
        ref, ref_info = smoothing.geodesic_mean(so3(q), solver=gn, max_steps=500, return_info=True)
        assert bool(np.all(np.asarray(info["converged"])))
        assert bool(np.all(np.asarray(ref_info["converged"])))
        assert np.max(angle_np(np.asarray(m.wxyz), np.asarray(ref.wxyz))) < 1e-9
        for i in range(2):
            assert stationarity_np(m.wxyz[i], q[i])[0] < 1e-12


def test_converged_is_honest_and_throw_raises():
    q = sample_sets(72, SHAPE, 0.5)
    # One evaluation may stop only through the bound on the next step: a set that says so
    # is within the tolerance of the reference. A zero tolerance never stops.
    m, info = smoothing.geodesic_mean(so3(q), max_steps=1, return_info=True)
    ref = np.stack([irls_np(q[i]) for i in range(2)])
    ok = np.asarray(info["converged"])
    assert np.all(angle_np(np.asarray(m.wxyz), ref)[ok] < 1e-9)
    _, info = smoothing.geodesic_mean(so3(q), rtol=0.0, atol=0.0, return_info=True)
    assert not np.any(np.asarray(info["converged"]))
    _, info = smoothing.robust_mean(so3(q), rtol=0.0, atol=0.0, return_info=True)
    assert not np.any(np.asarray(info["converged"]))
    with pytest.raises(RuntimeError, match="did not converge"):
        r = so3(q)
        jax.block_until_ready(smoothing.geodesic_mean(r, atol=0.0, rtol=0.0, throw=True).wxyz)
    f = jax.jit(lambda x: smoothing.robust_mean(lie.SO3(wxyz=x), max_steps=2, throw=True).wxyz)
    with pytest.raises(RuntimeError, match="did not converge"):
        jax.block_until_ready(f(jnp.asarray(q)))


def test_adjoint_belongs_to_optimistix_solvers():
    r = so3(sample_sets(73, SHAPE, 0.3))
    with pytest.raises(ValueError, match="adjoint"):
        smoothing.geodesic_mean(r, adjoint=optx.RecursiveCheckpointAdjoint())
    a = smoothing.geodesic_mean(r, adjoint=optx.ImplicitAdjoint())  # the same thing
    b = smoothing.geodesic_mean(
        r, solver=optx.GaussNewton(rtol=1e-12, atol=1e-12), adjoint=optx.ImplicitAdjoint()
    )
    assert np.max(angle_np(np.asarray(a.wxyz), np.asarray(b.wxyz))) < 1e-10


MEANS = {
    "geodesic": (smoothing.geodesic_mean, "l2"),
    "huber": (functools.partial(smoothing.robust_mean, threshold=0.1, atol=1e-13), "huber"),
    "l1": (functools.partial(smoothing.robust_mean, loss="l1", atol=1e-13), "l1"),
}


@pytest.mark.parametrize("name", list(MEANS))
def test_forward_and_reverse_mode_agree_with_the_reference(name):
    # The custom_jvp serves both modes: the directional derivative by jax.jvp equals
    # grad · v, and (a central difference of the numpy reference solver, not the code
    # under test) the derivative of the mean itself.
    mean, kind = MEANS[name]
    q = sample_sets(74, (2, 6), 0.5)
    w = np.random.default_rng(75).uniform(0.5, 1.5, (2, 6))
    ref = np.stack([irls_np(q[i], w[i], loss=kind) for i in range(2)])
    cvec = np.array([[0.3, -1.0, 0.7], [1.1, 0.4, -0.2]])
    rng = np.random.default_rng(76)
    v_eps, v_w = rng.standard_normal((2, 6, 3)), rng.standard_normal((2, 6))

    def loss(eps, w):
        m = mean(lie.SO3(wxyz=jnp.asarray(q)) @ lie.SO3.exp(eps), w)
        return jnp.sum(cvec * (lie.SO3(wxyz=jnp.asarray(ref)).inverse() @ m).log())

    args = (jnp.zeros((2, 6, 3)), jnp.asarray(w))
    g_eps, g_w = jax.grad(loss, argnums=(0, 1))(*args)
    _, tangent = jax.jvp(loss, args, (jnp.asarray(v_eps), jnp.asarray(v_w)))
    reverse = float(jnp.sum(g_eps * v_eps) + jnp.sum(g_w * v_w))
    np.testing.assert_allclose(float(tangent), reverse, rtol=1e-10)

    def loss_np(t):  # the same scalar, along the direction t·v, with the reference solver
        qq, ww = tangent_perturb(q, t * v_eps), w + t * v_w
        m = np.stack([irls_np(qq[i], ww[i], loss=kind, iters=20000) for i in range(2)])
        return float(np.sum(cvec * (rotation_of(ref).inv() * rotation_of(m)).as_rotvec()))

    h = 1e-5
    fd = (loss_np(h) - loss_np(-h)) / (2 * h)
    assert abs(reverse - fd) < 1e-6 * max(1.0, abs(fd)), (reverse, fd)


def test_gradients_are_finite_at_awkward_sets():
    # One sample (∂M/∂ε = I) and samples near π from the mean.
    c = jnp.asarray([[0.3, -1.0, 0.7], [1.1, 0.4, -0.2]])

    def loss(eps, q, ref, init):
        m = smoothing.geodesic_mean(lie.SO3(wxyz=q) @ lie.SO3.exp(eps), init=init)
        return jnp.sum(c * (lie.SO3(wxyz=ref).inverse() @ m).log())

    q1 = sample_sets(76, (2, 1), 0.5)
    g = jax.grad(loss)(jnp.zeros((2, 1, 3)), jnp.asarray(q1), jnp.asarray(q1[:, 0]), None)
    np.testing.assert_allclose(np.asarray(g), np.asarray(c)[:, None], atol=1e-9)
    q, centre = star(np.pi - 1e-3, 77)
    g = jax.grad(loss)(jnp.zeros((2, 6, 3)), jnp.asarray(q), jnp.asarray(centre), so3(centre))
    assert np.all(np.isfinite(np.asarray(g)))
    assert np.abs(np.asarray(g)).max() > 1e-3  # not vacuously zero


@pytest.mark.parametrize("loss", ["huber", "l1"])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_robust_loop_matches_its_reference(loss, dtype):
    q = sample_sets(78, SHAPE, 0.4)
    w = np.random.default_rng(79).uniform(0.2, 1.0, SHAPE)
    m, info = smoothing.robust_mean(so3(q, dtype), w.astype(dtype), loss=loss, return_info=True)
    assert m.wxyz.dtype == dtype and bool(np.all(np.asarray(info["converged"])))
    ref = np.stack([irls_np(q[i], w[i], loss=loss, c=0.1, iters=20000) for i in range(2)])
    tol = {np.float64: 1e-8, np.float32: 1e-5}[dtype]  # linear convergence: error ≈ step
    assert np.max(angle_np(np.asarray(m.wxyz, np.float64), ref)) < tol


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_unit_log_polynomials_match_the_closed_forms(dtype):
    # s(w) = θ/‖v‖ and κ(w) = (1 − s·w/2)/(1 − w²) of a unit quaternion, w = cos(θ/2),
    # on [0, 1] with the ends (θ = π at w = 0, the identity at w = 1) and 1e-8 from them.
    from lie.quaternion import unit_log_terms
    from smoothing._solvers import HESSIAN_ACCURACY

    w = np.concatenate([np.linspace(0.0, 1.0, 4001), [1e-8, 1 - 1e-8, 1 - 1e-16]])
    n = np.sqrt((1 - w) * (1 + w))
    theta = 2 * np.arctan2(n, w)
    s_ref = np.where(n > 0, theta / np.where(n > 0, n, 1.0), 2.0)
    far = n > 0.05  # κ's closed form cancels near the identity: its series there
    k_ref = np.where(far, (1 - s_ref * w / 2) / np.where(far, n * n, 1.0), 0.0)
    t2 = theta**2
    k_ref = np.where(far, k_ref, (1 / 12 + t2 / 720 + t2**2 / 30240) * s_ref**2)
    s, k = (np.asarray(x, np.float64) for x in unit_log_terms(jnp.asarray(w, dtype)))
    eps = np.finfo(dtype).eps
    assert np.max(np.abs(s - s_ref) / s_ref) < 4 * eps
    assert np.max(np.abs(k - k_ref) / k_ref) < HESSIAN_ACCURACY[np.dtype(dtype).itemsize] + 4 * eps
    assert np.all(
        np.isfinite(jax.jacfwd(lambda x: unit_log_terms(x)[0])(jnp.asarray(w[:5], dtype)))
    )


def test_the_bound_on_the_next_step_holds():
    # The bound of `predicted_step` after one Newton step from the quaternion mean, against
    # the true error of that step (float64 reference), over spreads 0.05–1.4 rad, 3 to 2000
    # samples and random weights: it must never be below the error it bounds.
    from smoothing import _solvers as g
    from smoothing.geodesic import start_wxyz

    rng = np.random.default_rng(90)
    checked = 0
    for i, (spread, n) in enumerate([(a, b) for a in (0.05, 0.3, 0.8, 1.4) for b in (3, 40, 2000)]):
        q = sample_sets(91 + i, (4, n), spread)
        w = rng.uniform(0.05, 1.0, (4, n))
        qj, wj = jnp.asarray(q), jnp.asarray(w)
        x0 = start_wxyz("quaternion", None, qj, wj)
        p = g.newton_pass(x0, qj, wj)
        bound = np.asarray(g.predicted_step(p, p.step, jnp.sum(wj, -1), qj.dtype))
        x1 = lie.quaternion.multiply(x0, lie.quaternion.exp(jnp.stack(p.step, -1)))
        for b in range(4):
            err = angle_np(np.asarray(x1[b]), irls_np(q[b], w[b]))
            if np.isfinite(bound[b]):
                checked += 1
                assert err <= bound[b] + 1e-15, (spread, n, b, err, bound[b])
    assert checked >= 24  # the bound applies to most of these sets


@pytest.mark.parametrize("scale", [1 + 1e-6, 1 - 3e-4, 1 + 4e-4, 2.0])
def test_non_unit_rotations(scale):
    # The Newton pass normalises each sample by two Newton steps for 1/‖q‖: exact for
    # |‖q‖² − 1| ≤ 1e-3 (validation accepts 1e-6 in float64, 3.5e-4 in float32); a set
    # with a rotation further off (possible with validation off) says it did not converge.
    q = sample_sets(95, SHAPE, 0.4)
    ref = smoothing.geodesic_mean(so3(q))
    with lie.checks.validation(False):
        for init in ("quaternion", "chordal", so3(q[:, 0])):
            m, info = smoothing.geodesic_mean(so3(q * scale), init=init, return_info=True)
            if scale == 2.0:
                assert not np.any(np.asarray(info["converged"]))
                continue
            assert bool(np.all(np.asarray(info["converged"])))
            assert np.max(angle_np(np.asarray(m.wxyz), np.asarray(ref.wxyz))) < 1e-13
