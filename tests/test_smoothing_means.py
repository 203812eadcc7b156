"""Rotation averages: scipy cross-checks, sign invariance, SE3, jit/vmap, dtypes, bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import lie
import smoothing

DTYPES = [np.float32, np.float64]
TOL = {np.float32: 2e-5, np.float64: 1e-11}
MEANS = {
    "quaternion": smoothing.quaternion_mean,
    "chordal": smoothing.chordal_mean,
    "geodesic": smoothing.geodesic_mean,
    "manton": smoothing.manton_mean,
    "robust": smoothing.robust_mean,
}


def qmul_np(p, q):
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    w = pw * qw - np.sum(pv * qv, -1, keepdims=True)
    v = pw * qv + qw * pv + np.cross(pv, qv)
    return np.concatenate([w, v], -1)


def sample(seed, batch, spread, dtype=np.float64):
    """Rotations around a random centre, ω ~ N(0, spread²/3 I): RMS angle `spread`.

    Built with numpy / scipy (no eager jax ops, which compile one by one)."""
    rng = np.random.default_rng(seed)
    centre = Rotation.random(int(np.prod(batch[:-1], dtype=int)), random_state=seed)
    c = np.roll(centre.as_quat().reshape(*batch[:-1], 1, 4), 1, axis=-1)
    omega = spread / np.sqrt(3.0) * rng.standard_normal((*batch, 3))
    d = np.roll(Rotation.from_rotvec(omega.reshape(-1, 3)).as_quat(), 1, axis=-1)
    q = qmul_np(np.broadcast_to(c, (*batch, 4)), d.reshape(*batch, 4))
    return lie.SO3(jnp.asarray(q, dtype))


def karcher_np(q, w=None, iters=200):
    """Independent float64 reference: Manton's iteration with scipy, one set q (N, 4) wxyz."""
    rots = Rotation.from_quat(np.roll(q, -1, -1))
    w = np.ones(len(q)) if w is None else np.asarray(w, np.float64)
    m = rots.mean(weights=w)
    for _ in range(iters):
        step = (m.inv() * rots).as_rotvec().T @ w / w.sum()
        m = m * Rotation.from_rotvec(step)
        if np.linalg.norm(step) < 1e-15:
            break
    return np.roll(m.as_quat(), 1)


def to_scipy(r):
    return Rotation.from_quat(np.roll(np.asarray(r.wxyz, np.float64).reshape(-1, 4), -1, -1))


def angle(a, b):
    """θ(a, b) in numpy from the quaternions (broadcasting batch shapes)."""
    qa, qb = np.asarray(a.wxyz, np.float64), np.asarray(b.wxyz, np.float64)
    qa = qa * np.array([1.0, -1, -1, -1])
    rel = qmul_np(qa, qb)
    return 2 * np.arctan2(np.linalg.norm(rel[..., 1:], axis=-1), np.abs(rel[..., 0]))


def flip_some(r, seed):
    """The same rotations with the sign of a random subset of quaternions flipped."""
    mask = np.random.default_rng(seed).random(r.batch_shape) < 0.5
    s = np.where(mask, -1.0, 1.0).astype(r.wxyz.dtype)[..., None]
    return lie.SO3(jnp.asarray(np.asarray(r.wxyz) * s))


@pytest.mark.parametrize("dtype", DTYPES)
def test_chordal_mean_equals_scipy_markley(dtype):
    r = sample(0, (40,), 0.6, dtype)
    w = np.random.default_rng(1).uniform(0.1, 2.0, 40).astype(dtype)
    ref = to_scipy(r).mean(weights=w)
    for weights, expected in ((None, to_scipy(r).mean()), (w, ref)):
        m = smoothing.chordal_mean(r, weights)
        assert m.wxyz.dtype == dtype
        got = Rotation.from_quat(np.asarray(np.roll(m.wxyz, -1, -1), np.float64))
        assert (got.inv() * expected).magnitude() < 30 * TOL[dtype]


def test_chordal_mean_is_the_frobenius_projection():
    # The chordal mean minimises Σ w‖R − R_k‖²_F: no small perturbation does better.
    r = sample(2, (25,), 1.0)
    m = smoothing.chordal_mean(r)
    mats = to_scipy(r).as_matrix()

    mean = to_scipy(m)

    def cost(rot):
        return np.sum((rot.as_matrix()[None] - mats) ** 2)

    c0 = cost(mean)
    for d in np.eye(3):
        for s in (1e-4, -1e-4):
            assert cost(mean * Rotation.from_rotvec(s * d)) > c0


def test_quaternion_mean_matches_aligned_barycentre():
    r = sample(3, (30,), 0.3)
    q = np.asarray(r.wxyz)
    q = q * np.sign(q @ q[0])[:, None]  # small spread: aligning to one sample is safe
    expected = q.sum(0) / np.linalg.norm(q.sum(0))
    expected *= np.sign(expected[0])
    np.testing.assert_allclose(np.asarray(smoothing.quaternion_mean(r).wxyz), expected, atol=1e-13)


def test_quaternion_mean_is_robust_to_the_reference_at_large_spread():
    # 0.8 rad RMS spread, and the first element is the sample farthest from the centre:
    # aligning to it flips the signs of samples on the far side (a wrong answer).
    r = sample(4, (400,), 0.8)
    ml = lie.SO3(jnp.asarray(karcher_np(np.asarray(r.wxyz))))
    order = np.argsort(-angle(r, ml))
    r = lie.SO3(jnp.asarray(np.asarray(r.wxyz)[order]))
    q = np.asarray(r.wxyz)

    def qcost(m):  # Σ_k min‖m ∓ q_k‖², what the quaternion mean minimises
        return np.sum(np.minimum(np.sum((q - m) ** 2, 1), np.sum((q + m) ** 2, 1)))

    naive = (q * np.sign(q @ q[0])[:, None]).sum(0)
    naive /= np.linalg.norm(naive)
    m = smoothing.quaternion_mean(r)
    assert angle(m, ml) < 0.02
    assert qcost(np.asarray(m.wxyz)) <= qcost(naive) + 1e-9
    # The naive reference really is wrong here (so the test can fail).
    assert angle(lie.SO3(jnp.asarray(naive)), ml) > 5 * angle(m, ml)


# Most tests share the set shape (2, 12) so that each method compiles few programs.
SHAPE = (2, 12)


@pytest.mark.parametrize("name", list(MEANS))
def test_sign_flips_identical_sets_and_weights(name):
    f = MEANS[name]
    r = sample(5, SHAPE, 0.7)
    a = f(r).wxyz
    np.testing.assert_allclose(np.asarray(f(flip_some(r, 6)).wxyz), np.asarray(a), atol=1e-12)
    assert np.all(np.asarray(a)[..., 0] >= 0)  # canonical sign on output
    # A set of identical rotations (some stored as −q) averages to that rotation.
    q = np.asarray(r.wxyz)
    same = lie.SO3(jnp.asarray(np.broadcast_to(q[:, :1], (*SHAPE, 4))))
    assert np.max(angle(f(flip_some(same, 7)), lie.SO3(q[:, 0]))) < 1e-10
    # Weights: one non-zero weight selects its rotation; scaling them changes nothing.
    w = np.zeros(SHAPE)
    w[:, 3] = 2.0
    assert np.max(angle(f(r, w), lie.SO3(q[:, 3]))) < 1e-7
    w2 = np.random.default_rng(14).uniform(0.1, 1.0, SHAPE)
    assert np.max(angle(f(r, w2), f(r, 7.0 * w2))) < 1e-10


@pytest.mark.parametrize("name", list(MEANS))
def test_float32_agrees_with_float64(name):
    r64 = sample(8, SHAPE, 0.5)
    r32 = lie.SO3(r64.wxyz.astype(jnp.float32))
    a = MEANS[name](r64)
    b = MEANS[name](r32)
    assert b.wxyz.dtype == jnp.float32
    assert np.max(angle(lie.SO3(b.wxyz.astype(jnp.float64)), a)) < 1e-4


@pytest.mark.parametrize("name", list(MEANS))
def test_se3_under_jit_with_a_bad_row(name):
    # SE3 input under jit: translation = weighted mean; a row whose weights are bad (here
    # negative, only visible at run time) is NaN in every component, the other is not.
    f = MEANS[name]
    r = sample(9, SHAPE, 0.4)
    t = jax.random.normal(jax.random.PRNGKey(10), (*SHAPE, 3))
    w = np.random.default_rng(11).uniform(0.5, 1.5, SHAPE)
    w_bad = w.copy()
    w_bad[1, 2] = -1.0
    m = jax.jit(f)(lie.SE3(r, t), jnp.asarray(w_bad))
    assert isinstance(m, lie.SE3) and m.batch_shape == (2,)
    expected_t = np.sum(w[0, :, None] * np.asarray(t[0]), 0) / np.sum(w[0])
    np.testing.assert_allclose(np.asarray(m.translation[0]), expected_t, atol=1e-12)
    np.testing.assert_allclose(np.asarray(m.rotation.wxyz[0]), np.asarray(f(r, w).wxyz[0]))
    assert np.all(np.isnan(np.asarray(m.rotation.wxyz[1])))
    assert np.all(np.isnan(np.asarray(m.translation[1])))
    # Weights summing to zero, under jit: NaN too.
    z = jax.jit(f)(lie.SE3(r, t), jnp.asarray(np.stack([w[0], 0 * w[1]])))
    assert np.all(np.isfinite(np.asarray(z.rotation.wxyz[0])))
    assert np.all(np.isnan(np.asarray(z.rotation.wxyz[1])))


@pytest.mark.parametrize("name", ["quaternion", "chordal", "geodesic"])
def test_vmap_and_batch_shapes(name):
    f = MEANS[name]
    r = sample(12, SHAPE, 0.5)
    vm = jax.vmap(f)(r)
    np.testing.assert_allclose(np.asarray(vm.wxyz), np.asarray(f(r).wxyz), atol=1e-12)
    if name == "geodesic":
        return  # its batch handling is the same code (a vmap over flattened sets)
    r4 = sample(13, (3, 1, 2, 12), 0.5)
    m4 = f(r4)
    assert m4.batch_shape == (3, 1, 2)
    np.testing.assert_allclose(
        np.asarray(m4.wxyz[2, 0, 1]), np.asarray(f(r4[2, 0]).wxyz[1]), atol=1e-12
    )


@pytest.mark.parametrize("name", list(MEANS))
def test_bad_input_raises_when_concrete(name):
    f = MEANS[name]
    r = sample(15, (5,), 0.3)
    with pytest.raises(ValueError, match="empty"):
        f(lie.SO3(jnp.zeros((0, 4))))
    with pytest.raises(ValueError, match="batch shape"):
        f(r[0])  # a single rotation: nothing to reduce over
    with pytest.raises(ValueError, match="non-negative"):
        f(r, jnp.asarray([1.0, -1.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="sum to zero"):
        f(r, jnp.zeros(5))
    with pytest.raises(ValueError, match="finite"):
        f(r, jnp.asarray([1.0, jnp.nan, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="shape"):
        f(r, jnp.ones(4))
    with pytest.raises(ValueError, match="SO3"):
        f(jnp.ones((5, 4)))


@pytest.mark.parametrize("name", list(MEANS))
def test_sets_around_a_half_turn(name):
    # Centres exactly at θ = π (w = 0, then w ≈ ±1e-12 after the noise, signs mixed) and a
    # set whose samples are exactly q and −q of one half-turn.
    f = MEANS[name]
    rng = np.random.default_rng(40)
    axes = rng.standard_normal((2, 1, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    centre = np.concatenate([np.zeros((2, 1, 1)), axes], axis=-1)  # w = 0: a half-turn
    noise = np.roll(Rotation.from_rotvec(0.2 * rng.standard_normal((24, 3))).as_quat(), 1, -1)
    q = qmul_np(np.broadcast_to(centre, (*SHAPE, 4)), noise.reshape(*SHAPE, 4))
    q[0, 0] = np.concatenate([[1e-12], axes[0, 0]]) / np.sqrt(1 + 1e-24)
    r = flip_some(lie.SO3(jnp.asarray(q)), 41)
    m = f(r)
    for i in range(2):
        ref = karcher_np(np.asarray(r.wxyz[i]))
        # (the Huber estimate is a different estimator: within the noise of the L2 mean)
        tol = 0.1 if name == "robust" else 0.01
        assert angle(lie.SO3(m.wxyz[i]), lie.SO3(jnp.asarray(ref))) < tol
    half = np.broadcast_to(centre, (*SHAPE, 4)) * np.where(np.arange(12) % 2, 1.0, -1.0)[:, None]
    mh = f(lie.SO3(jnp.asarray(half)))
    assert np.max(angle(mh, lie.SO3(jnp.asarray(centre[:, 0])))) < 1e-7
