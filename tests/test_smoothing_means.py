"""One harness for every rotation average: the same checks, parametrised over the means.

Each mean is checked against its own independent reference (scipy / numpy), with weights,
over batch shapes and under jit/vmap, for SE3 input, in both dtypes, for bad input, at
half-turns, and (where it is differentiable) for its gradients. Solver-specific behaviour
(convergence rates, other solvers, outliers) is in test_smoothing_solvers.py.
"""

import functools
from typing import Any, NamedTuple

import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import tangent_perturb
from hypothesis import given, settings
from mean_references import angle_np, barycentre_np, chordal_np, flip_signs, irls_np, sample_sets

import lie
import smoothing


class Mean(NamedTuple):
    fn: Any  # (R, weights) -> the mean
    reference: Any  # numpy reference of one set: (q (N, 4), w (N,)) -> (4,)
    tol: float  # float64 agreement with the reference, radians
    differentiable: bool  # jax.grad is supported


MEANS = {
    "quaternion": Mean(smoothing.quaternion_mean, barycentre_np, 1e-12, True),
    "chordal": Mean(smoothing.chordal_mean, chordal_np, 1e-12, True),
    "geodesic": Mean(smoothing.geodesic_mean, irls_np, 1e-10, True),
    "manton": Mean(smoothing.manton_mean, irls_np, 1e-9, False),
    "robust": Mean(
        smoothing.robust_mean, functools.partial(irls_np, loss="huber", c=0.1), 1e-8, False
    ),
    # Weiszfeld converges slowly: a tight tolerance so that finite differences of the
    # solution are accurate.
    "robust_l1": Mean(
        lambda r, w=None: smoothing.robust_mean(
            r, w, loss="l1", rtol=1e-14, atol=1e-14, max_steps=2000
        ),
        functools.partial(irls_np, loss="l1"),
        1e-7,
        True,
    ),
}
NAMES = list(MEANS)
# Most tests share the set shape (2, 12), so that each mean compiles few programs.
SHAPE = (2, 12)


def so3(q, dtype=np.float64):
    return lie.SO3(wxyz=jnp.asarray(q, dtype))


def max_angle(a, b):
    return float(np.max(angle_np(np.asarray(a.wxyz), np.asarray(b.wxyz))))


@pytest.mark.parametrize("name", NAMES)
def test_matches_its_reference_with_and_without_weights(name):
    spec = MEANS[name]
    q = sample_sets(1, SHAPE, 0.5)
    w = np.random.default_rng(2).uniform(0.1, 2.0, SHAPE)
    for weights in (None, w):
        m = np.asarray(spec.fn(so3(q), weights).wxyz)
        assert np.all(m[..., 0] >= 0)  # canonical sign on output
        for i in range(SHAPE[0]):
            ref = spec.reference(q[i], None if weights is None else w[i])
            assert angle_np(m[i], ref) < spec.tol, (i, angle_np(m[i], ref))


@pytest.mark.parametrize("name", NAMES)
def test_sign_flips_identical_sets_and_weights(name):
    f = MEANS[name].fn
    q = sample_sets(5, SHAPE, 0.7)
    a = f(so3(q))
    assert max_angle(f(so3(flip_signs(q, 6))), a) < 1e-12
    # A set of identical rotations (some stored as −q) averages to that rotation.
    same = np.broadcast_to(q[:, :1], (*SHAPE, 4))
    assert max_angle(f(so3(flip_signs(same, 7))), so3(q[:, 0])) < 1e-10
    # Weights: one non-zero weight selects its rotation; scaling them changes nothing.
    w = np.zeros(SHAPE)
    w[:, 3] = 2.0
    assert max_angle(f(so3(q), w), so3(q[:, 3])) < 1e-7
    w2 = np.random.default_rng(14).uniform(0.1, 1.0, SHAPE)
    assert max_angle(f(so3(q), w2), f(so3(q), 7.0 * w2)) < 1e-10


@pytest.mark.parametrize("name", NAMES)
def test_float32_agrees_with_float64(name):
    q = sample_sets(8, SHAPE, 0.5)
    a = MEANS[name].fn(so3(q))
    b = MEANS[name].fn(so3(q, np.float32))
    assert b.wxyz.dtype == jnp.float32
    assert max_angle(b, a) < 1e-4


@pytest.mark.parametrize("name", NAMES)
def test_se3_under_jit_with_a_bad_row(name):
    # SE3 input under jit: translation = weighted mean; a row whose weights are bad (here
    # negative, only visible at run time) is NaN in every component, the other is not.
    f = MEANS[name].fn
    r = so3(sample_sets(9, SHAPE, 0.4))
    t = np.random.default_rng(10).standard_normal((*SHAPE, 3))
    w = np.random.default_rng(11).uniform(0.5, 1.5, SHAPE)
    w_bad = w.copy()
    w_bad[1, 2] = -1.0
    g = jax.jit(f)
    m = g(lie.SE3(r, t), jnp.asarray(w_bad))
    assert isinstance(m, lie.SE3) and m.batch_shape == (2,)
    expected_t = np.sum(w[0, :, None] * t[0], 0) / np.sum(w[0])
    np.testing.assert_allclose(np.asarray(m.translation[0]), expected_t, atol=1e-12)
    np.testing.assert_allclose(np.asarray(m.rotation.wxyz[0]), np.asarray(f(r, w).wxyz[0]))
    assert np.all(np.isnan(np.asarray(m.rotation.wxyz[1])))
    assert np.all(np.isnan(np.asarray(m.translation[1])))
    # Weights summing to zero, under jit: NaN too.
    z = g(lie.SE3(r, t), jnp.asarray(np.stack([w[0], 0 * w[1]])))
    assert np.all(np.isfinite(np.asarray(z.rotation.wxyz[0])))
    assert np.all(np.isnan(np.asarray(z.rotation.wxyz[1])))


@pytest.mark.parametrize("name", NAMES)
def test_vmap_and_batch_shapes(name):
    f = MEANS[name].fn
    q = sample_sets(12, SHAPE, 0.5)
    vm = jax.vmap(f)(so3(q))
    np.testing.assert_allclose(np.asarray(vm.wxyz), np.asarray(f(so3(q)).wxyz), atol=1e-12)
    q4 = sample_sets(13, (3, 1, 2, 12), 0.5)
    m4 = f(so3(q4))
    assert m4.batch_shape == (3, 1, 2)
    np.testing.assert_allclose(
        np.asarray(m4.wxyz[2, 0]), np.asarray(f(so3(q4[2, 0])).wxyz), atol=1e-12
    )


@pytest.mark.parametrize("name", NAMES)
def test_bad_input_raises_when_concrete(name):
    f = MEANS[name].fn
    r = so3(sample_sets(15, SHAPE, 0.3))
    with pytest.raises(ValueError, match="empty"):
        f(lie.SO3(wxyz=jnp.zeros((0, 4))))
    with pytest.raises(ValueError, match="batch shape"):
        f(r[0, 0])  # a single rotation: nothing to reduce over
    w = np.ones(SHAPE)
    for value, match in ((-1.0, "non-negative"), (np.nan, "finite"), (np.inf, "finite")):
        bad = w.copy()
        bad[1, 4] = value
        with pytest.raises(ValueError, match=match):
            f(r, bad)
    with pytest.raises(ValueError, match="sum to zero"):
        f(r, np.zeros(SHAPE))
    with pytest.raises(ValueError, match="shape"):
        f(r, jnp.ones(4))
    with pytest.raises(ValueError, match="SO3"):
        f(jnp.ones((5, 4)))


@pytest.mark.parametrize("name", NAMES)
def test_sets_around_a_half_turn(name):
    # Centres exactly at θ = π (w = 0, then w ≈ ±1e-12 after the noise, signs mixed) and a
    # set whose samples are exactly q and −q of one half-turn.
    f = MEANS[name].fn
    rng = np.random.default_rng(40)
    axes = rng.standard_normal((2, 1, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    centre = np.concatenate([np.zeros((2, 1, 1)), axes], axis=-1)  # w = 0: a half-turn
    q = tangent_perturb(
        np.broadcast_to(centre, (*SHAPE, 4)), 0.2 * rng.standard_normal((*SHAPE, 3))
    )
    q[0, 0] = np.concatenate([[1e-12], axes[0, 0]]) / np.sqrt(1 + 1e-24)
    q = flip_signs(q, 41)
    m = np.asarray(f(so3(q)).wxyz)
    for i in range(2):
        ref = irls_np(q[i])
        # (the robust estimates are other estimators: within the noise of the L2 mean)
        tol = 0.1 if name.startswith("robust") else 0.01
        assert angle_np(m[i], ref) < tol
    half = np.broadcast_to(centre, (*SHAPE, 4)) * np.where(np.arange(12) % 2, 1.0, -1.0)[:, None]
    assert max_angle(f(so3(half)), so3(centre[:, 0])) < 1e-7


GRAD_NAMES = [n for n in NAMES if MEANS[n].differentiable]


@functools.lru_cache
def loss_and_grad(name):
    """Scalar of the mean of perturbed data, a fixed linear functional of log(M_ref⁻¹ M),
    and its jax.grad w.r.t. the tangent perturbations ε (2, 6, 3) and the weights (2, 6)."""
    f = MEANS[name].fn
    c = jnp.asarray([[0.3, -1.0, 0.7], [1.1, 0.4, -0.2]])

    def loss(eps, w, q, ref_q):
        m = f(lie.SO3(wxyz=q) @ lie.SO3.exp(eps), w)
        return jnp.sum(c * (lie.SO3(wxyz=ref_q).inverse() @ m).log())

    vg = jax.jit(jax.value_and_grad(loss, argnums=(0, 1)))
    return (lambda *a: vg(*a)[0]), (lambda *a: vg(*a)[1])


@pytest.mark.parametrize("name", GRAD_NAMES)
def test_gradients_match_finite_differences(name):
    # jax.grad w.r.t. tangent perturbations of every rotation and w.r.t. the weights,
    # against central differences of the same function (float64).
    q = sample_sets(24, (2, 6), 0.5)
    w = np.random.default_rng(25).uniform(0.5, 1.5, (2, 6))
    ref = np.stack([irls_np(q[i], w[i]) for i in range(2)])  # any nearby rotation
    loss, grad = loss_and_grad(name)
    eps0 = np.zeros((2, 6, 3))
    g_eps, g_w = grad(eps0, w, q, ref)
    h = 1e-6
    fd_eps = np.zeros_like(eps0)
    for idx in np.ndindex(eps0.shape):
        d = np.zeros_like(eps0)
        d[idx] = h
        fd_eps[idx] = (loss(eps0 + d, w, q, ref) - loss(eps0 - d, w, q, ref)) / (2 * h)
    fd_w = np.zeros_like(w)
    for idx in np.ndindex(w.shape):
        d = np.zeros_like(w)
        d[idx] = h
        fd_w[idx] = (loss(eps0, w + d, q, ref) - loss(eps0, w - d, q, ref)) / (2 * h)
    np.testing.assert_allclose(np.asarray(g_eps), fd_eps, atol=2e-7)
    np.testing.assert_allclose(np.asarray(g_w), fd_w, atol=2e-7)
    assert np.max(np.abs(fd_w)) > 1e-3  # the check is not vacuous


@pytest.mark.parametrize("name", GRAD_NAMES)
def test_gradient_is_finite_at_coincident_rotations_and_zero_weights(name):
    # All samples equal (every relative angle exactly 0, three equal singular values for
    # the chordal SVD) and a zero weight: the gradients must stay finite.
    q = sample_sets(26, (2, 6), 0.5)
    same = np.array(np.broadcast_to(q[:, :1], (2, 6, 4)))
    w = np.array([[1.0, 0.0, 1, 1, 1, 1], [1.0] * 6])
    _, grad = loss_and_grad(name)
    g = grad(np.zeros((2, 6, 3)), w, same, same[:, 0])
    assert all(np.all(np.isfinite(np.asarray(x))) for x in g)
    # Moving one sample moves the mean by its weight share: ∂M/∂ε_k = w_k / Σw.
    c = np.array([[0.3, -1.0, 0.7], [1.1, 0.4, -0.2]])
    g_eps = np.asarray(g[0])
    np.testing.assert_allclose(g_eps[1, 2], c[1] / 6, atol=1e-7)
    np.testing.assert_allclose(g_eps[0, 0], c[0] / 5, atol=1e-7)
    np.testing.assert_allclose(g_eps[0, 1], 0.0, atol=1e-7)


def test_quaternion_mean_is_robust_to_the_reference_at_large_spread():
    # 0.8 rad RMS spread, and the first element is the sample farthest from the centre:
    # aligning to it flips the signs of samples on the far side (a wrong answer).
    q = sample_sets(4, (400,), 0.8)
    ml = irls_np(q)
    q = q[np.argsort(-angle_np(q, ml))]

    def qcost(m):  # Σ_k min‖m ∓ q_k‖², what the quaternion mean minimises
        return np.sum(np.minimum(np.sum((q - m) ** 2, 1), np.sum((q + m) ** 2, 1)))

    naive = (q * np.sign(q @ q[0])[:, None]).sum(0)
    naive /= np.linalg.norm(naive)
    m = np.asarray(smoothing.quaternion_mean(so3(q)).wxyz)
    assert angle_np(m, ml) < 0.02
    assert qcost(m) <= qcost(naive) + 1e-9
    # The naive reference really is wrong here (so the test can fail).
    assert angle_np(naive, ml) > 5 * angle_np(m, ml)


def test_chordal_mean_is_the_frobenius_projection():
    # The chordal mean minimises Σ w‖R − R_k‖²_F: no small perturbation does better.
    from scipy.spatial.transform import Rotation

    q = sample_sets(2, (25,), 1.0)
    mats = Rotation.from_quat(np.roll(q, -1, -1)).as_matrix()
    mean = Rotation.from_quat(np.roll(np.asarray(smoothing.chordal_mean(so3(q)).wxyz), -1))

    def cost(rot):
        return np.sum((rot.as_matrix()[None] - mats) ** 2)

    c0 = cost(mean)
    for d in np.eye(3):
        for s in (1e-4, -1e-4):
            assert cost(mean * Rotation.from_rotvec(s * d)) > c0


# Valid but extreme weights (issue 10, item 5): any positive scale gives the mean of the
# unscaled weights. The sums that normalise them must neither overflow nor underflow.
SCALES = {np.float64: (-300, 308), np.float32: (-36, 38)}


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=4)
@given(exponent=st.floats(0.0, 1.0), uniform=st.booleans())
def test_any_weight_scale_gives_the_same_mean(name, dtype, exponent, uniform):
    lo, hi = SCALES[dtype]
    scale = 10.0 ** (lo + exponent * (hi - lo))
    f = MEANS[name].fn
    r = so3(sample_sets(50, SHAPE, 0.4), dtype)
    w = np.ones(SHAPE) if uniform else np.random.default_rng(51).uniform(0.1, 1.0, SHAPE)
    ref = f(r, w.astype(dtype))
    m = f(r, (scale * w).astype(dtype))
    assert np.all(np.isfinite(np.asarray(m.wxyz))), scale
    assert max_angle(m, ref) < (1e-10 if dtype == np.float64 else 1e-5), scale


def test_traced_bad_weights_are_named_under_validation():
    # Under jit the weights' values are unknown at trace time: with validation on, the
    # check names the argument (not the NaN output) and the first bad set.
    r = so3(sample_sets(52, SHAPE, 0.3))
    w = np.ones(SHAPE)
    w[1, 3] = -1.0
    f = jax.jit(smoothing.quaternion_mean)
    with lie.checks.validation():
        with pytest.raises(jax.errors.JaxRuntimeError, match=r"`weights` must be .* index \(1,\)"):
            jax.block_until_ready(f(r, jnp.asarray(w)).wxyz)
    assert np.all(np.isnan(np.asarray(f(r, jnp.asarray(w)).wxyz[1])))  # off again: NaN
