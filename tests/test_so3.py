"""What only SO3 has: scipy's Rotation as a reference, quaternion and matrix constructors,
the branch of the log at π, geodesic distance, uniform sampling and its bad-input messages.

The group axioms, awkward points, Jacobians, batching, pytree and Python-protocol checks
common to SO3 and SE3 are in test_groups.py.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import (
    AXES,
    DTYPES,
    TOL,
    assert_same_quaternion,
    awkward_rotvecs,
    numerical_jacobian,
    random_rotvecs,
)
from scipy.spatial.transform import Rotation

import lie
from lie import SO3

N_SCIPY = 10_000


def _canonical_xyzw(r):
    q = r.as_quat()
    return np.where(q[:, 3:] < 0, -q, q)


def _log_exp(x):
    return SO3.exp(x).log()


# Jitted once, reused by several tests (eager op-by-op dispatch compiles every primitive).
_jac_log_exp = {"fwd": jax.jit(jax.jacfwd(_log_exp)), "rev": jax.jit(jax.jacrev(_log_exp))}


# ---------------------------------------------------------------------------------------
# Against scipy on 10⁴ rotations with every awkward point in the mix, both dtypes.


@pytest.mark.parametrize("dtype", DTYPES)
def test_against_scipy(dtype):
    omega = random_rotvecs(N_SCIPY, scale=1.0)
    awkward = awkward_rotvecs()
    omega[: len(awkward)] = awkward
    ref = Rotation.from_rotvec(omega)
    tol = TOL[dtype]
    R = SO3.exp(jnp.asarray(omega, dtype))
    assert R.wxyz.dtype == dtype
    np.testing.assert_allclose(R.as_matrix(), ref.as_matrix(), atol=tol, rtol=0)
    assert_same_quaternion(R.as_xyzw(), _canonical_xyzw(ref), tol)
    # log of scipy's quaternions and of scipy's matrices.
    R_q = SO3.from_xyzw(jnp.asarray(ref.as_quat(), dtype))
    R_m = SO3.from_matrix(jnp.asarray(ref.as_matrix(), dtype))
    # at θ = π both ±axis are logarithms: compare those up to the sign
    at_pi = np.abs(ref.magnitude() - np.pi) < 1e-3
    for log in (np.asarray(R_q.log()), np.asarray(R_m.log())):
        np.testing.assert_allclose(log[~at_pi], ref.as_rotvec()[~at_pi], atol=4 * tol, rtol=0)
        np.testing.assert_allclose(
            np.abs(log[at_pi]), np.abs(ref.as_rotvec()[at_pi]), atol=4 * tol, rtol=0
        )
    assert_same_quaternion(R_m.as_xyzw(), _canonical_xyzw(ref), tol)
    # composition, inverse and action.
    other = Rotation.random(N_SCIPY, random_state=1)
    R2 = SO3.from_xyzw(jnp.asarray(other.as_quat(), dtype))
    np.testing.assert_allclose((R_q @ R2).as_matrix(), (ref * other).as_matrix(), atol=tol)
    np.testing.assert_allclose(R_q.inverse().as_matrix(), ref.inv().as_matrix(), atol=tol)
    p = np.random.default_rng(2).normal(size=(N_SCIPY, 3))
    np.testing.assert_allclose(R_q.apply(jnp.asarray(p, dtype)), ref.apply(p), atol=4 * tol)
    d = lie.geodesic_distance(R_q, R2)
    np.testing.assert_allclose(d, (ref.inv() * other).magnitude(), atol=10 * tol)


# ---------------------------------------------------------------------------------------
# Constructors at the awkward points.


@pytest.mark.parametrize("dtype", DTYPES)
def test_pi_rotations_from_matrix(dtype):
    # 180° about several axes and conjugated by other rotations: trace = −1, w = 0.
    conj = Rotation.random(20, random_state=3)
    base = Rotation.from_rotvec(np.pi * np.stack(AXES))
    mats = np.concatenate(
        [base.as_matrix(), (conj * Rotation.from_rotvec([np.pi, 0, 0]) * conj.inv()).as_matrix()]
    )
    R = SO3.from_matrix(jnp.asarray(mats, dtype))
    np.testing.assert_allclose(R.as_matrix(), mats, atol=4 * TOL[dtype])
    np.testing.assert_allclose(np.linalg.norm(R.log(), axis=-1), np.pi, atol=1e-6)


@pytest.mark.parametrize("dtype", DTYPES)
def test_quaternion_edge_cases(dtype):
    # w = 1e-12 (almost π), negative w (same rotation as −q), non-unit input.
    q = np.array([[1e-12, 1.0, 0.0, 0.0], [-0.5, 0.5, -0.5, 0.5], [-1.0, 0.0, 0.0, 0.0]])
    R = SO3.from_wxyz(jnp.asarray(q, dtype))
    R_neg = SO3.from_wxyz(jnp.asarray(-q, dtype))
    np.testing.assert_allclose(R.wxyz, R_neg.wxyz, atol=TOL[dtype])
    assert np.all(R.wxyz[:, 0] >= 0)
    ref = Rotation.from_quat(np.roll(q, -1, axis=-1))
    np.testing.assert_allclose(R.as_matrix(), ref.as_matrix(), atol=TOL[dtype])
    np.testing.assert_allclose(R.log(), SO3(wxyz=jnp.asarray(-q, dtype)).log(), atol=1e-6)
    scaled = SO3.from_wxyz(jnp.asarray(3.0 * q, dtype))
    np.testing.assert_allclose(scaled.wxyz, R.wxyz, atol=TOL[dtype])


# ---------------------------------------------------------------------------------------
# Gradients that only SO3 has (the four-way Jacobian checks are in test_groups.py).


def test_log_gradient_against_finite_differences():
    # d log(q)/dq for non-unit q as well (the log is scale invariant), away from π.
    log = jax.jit(lambda x: SO3(wxyz=x).log())
    jlog = jax.jit(jax.jacrev(log))
    pts = [p for p in awkward_rotvecs() if 1e-3 < np.linalg.norm(p) < 3.1]
    for p in [*pts, *random_rotvecs(5, seed=4)]:
        q = 1.5 * np.asarray(SO3.exp(jnp.asarray(p)).wxyz)
        num = numerical_jacobian(lambda x: log(jnp.asarray(x)), q)
        np.testing.assert_allclose(jlog(jnp.asarray(q)), num, atol=1e-7)


def test_log_gradient_at_pi():
    # d log(exp(ω))/dω = I just below π. Exactly at π the log may return −ω (both are
    # logarithms); on that branch log(exp(ω)) = ω − 2π ω/θ, whose derivative at θ = π is
    # 2 n nᵀ − I. Either is the exact derivative of the branch taken, and finite.
    for a in AXES:
        for theta in (np.pi, np.pi - 1e-6):
            x = jnp.asarray(theta * a)
            j = _jac_log_exp["rev"](x)
            flipped = np.allclose(_log_exp(x), -x, atol=1e-6)
            want = 2 * np.outer(a, a) - np.eye(3) if flipped else np.eye(3)
            np.testing.assert_allclose(j, want, atol=1e-6)
            j32 = _jac_log_exp["fwd"](jnp.asarray(theta * a, jnp.float32))
            assert np.all(np.isfinite(j32))


def test_from_matrix_gradient():
    p = random_rotvecs(3, seed=5)
    for omega in [*p, np.pi * AXES[3], np.zeros(3)]:
        m = np.asarray(SO3.exp(jnp.asarray(omega)).as_matrix())
        j = jax.jacfwd(lambda x: SO3.from_matrix(x).as_matrix())(jnp.asarray(m))
        assert np.all(np.isfinite(j))
        # Along the manifold: d/dt from_matrix(R exp(t hat e)) = R hat e.
        for e in np.eye(3):
            tangent = m @ np.asarray(lie.hat(jnp.asarray(e)))
            got = np.einsum("ijkl,kl->ij", j, tangent)
            np.testing.assert_allclose(got, tangent, atol=1e-9)


def test_projected_from_matrix_gradient_is_finite_at_a_rotation():
    # jax's SVD derivative divides by σ_i² − σ_j² = 0 at M = c·R; ours does not.
    r = SO3.exp(jnp.array([0.3, -0.2, 0.1])).as_matrix()
    c = jnp.arange(9.0).reshape(3, 3)
    f = jax.jit(jax.grad(lambda m: jnp.sum(SO3.from_matrix(m, project=True).as_matrix() * c)))
    g = f(3.0 * r)
    assert np.all(np.isfinite(g))
    num = numerical_jacobian(
        lambda m: np.sum(
            np.asarray(SO3.from_matrix(jnp.asarray(m).reshape(3, 3), project=True).as_matrix()) * c
        ),
        np.asarray(3.0 * r).ravel(),
    )
    np.testing.assert_allclose(g.ravel(), num, atol=1e-6)
    np.testing.assert_allclose(lie.nearest_rotation_matrix(3.0 * r), r, atol=1e-12)


# ---------------------------------------------------------------------------------------
# Jacobian series, geodesic distance, sampling.


def test_jacobian_series_branch_matches_closed_form():
    # Across the series threshold θ² = 1 the two branches agree to rounding.
    for theta in (1.0 - 1e-9, 1.0 + 1e-9, 0.3, 2.5):
        x = jnp.asarray(theta * AXES[4])
        k = np.asarray(lie.hat(x))
        ref = (
            np.eye(3)
            + (1 - np.cos(theta)) / theta**2 * k
            + (theta - np.sin(theta)) / theta**3 * k @ k
        )
        np.testing.assert_allclose(lie.so3_left_jacobian(x), ref, atol=1e-14)
        d = (1 - 0.5 * theta / np.tan(0.5 * theta)) / theta**2
        ref_inv = np.eye(3) - 0.5 * k + d * k @ k
        np.testing.assert_allclose(lie.so3_left_jacobian_inverse(x), ref_inv, atol=1e-14)


def test_geodesic_distance_gradients():
    # At exactly equal rotations the (non-differentiable) distance has gradient 0; at
    # rotations equal up to rounding it is a finite subgradient.
    ident = SO3.identity()
    g = jax.grad(lambda q: lie.geodesic_distance(SO3(wxyz=q), ident))(ident.wxyz)
    np.testing.assert_array_equal(g, np.zeros(4))
    a = SO3.exp(jnp.asarray([0.3, -0.2, 0.1]))
    g = jax.grad(lambda q: lie.geodesic_distance(SO3(wxyz=q), a))(a.wxyz)
    assert np.all(np.isfinite(g)) and np.linalg.norm(g) <= 4.0
    b = SO3.exp(jnp.asarray([np.pi, 0.0, 0.0])) @ a
    np.testing.assert_allclose(lie.geodesic_distance(a, b), np.pi, atol=1e-12)
    g = jax.grad(lambda w: lie.geodesic_distance(SO3.exp(w), a))(jnp.asarray([1.0, 2.0, 0.5]))
    assert np.all(np.isfinite(g))
    g = jax.grad(lambda q: lie.geodesic_distance(SO3(wxyz=q), a))(b.wxyz)
    assert np.all(np.isfinite(g))


def test_geodesic_distance_broadcasts():
    a = SO3.sample_uniform(jax.random.PRNGKey(0), (3, 1))
    b = SO3.sample_uniform(jax.random.PRNGKey(1), (4,))
    d = lie.geodesic_distance(a, b)
    assert d.shape == (3, 4)
    ra = Rotation.from_quat(np.asarray(a.as_xyzw()).reshape(3, 4))
    rb = Rotation.from_quat(np.asarray(b.as_xyzw()))
    ref = np.stack([(ra[i].inv() * rb).magnitude() for i in range(3)])
    np.testing.assert_allclose(d, ref, atol=1e-12)


def test_sample_uniform_is_uniform():
    R = SO3.sample_uniform(jax.random.PRNGKey(3), (20_000,))
    # E[R] = 0 for the Haar measure; the angle density is (1 − cos θ)/π.
    assert np.max(np.abs(np.mean(R.as_matrix(), axis=0))) < 0.02
    theta = np.linalg.norm(R.log(), axis=-1)
    np.testing.assert_allclose(np.mean(theta), np.pi / 2 + 2 / np.pi, atol=0.02)


# ---------------------------------------------------------------------------------------
# Bad input.


def test_bad_input_raises_with_names():
    with pytest.raises(
        ValueError, match=r"`omega` must have shape \(\.\.\., 3\), got shape \(2, 5\)"
    ):
        SO3.exp(jnp.zeros((2, 5)))
    with pytest.raises(ValueError, match="`matrix`"):
        SO3.from_matrix(jnp.zeros((3, 4)))
    with pytest.raises(ValueError, match="`wxyz`"):
        SO3.from_wxyz(jnp.zeros(3))
    with pytest.raises(ValueError, match="`xyzw`"):
        SO3.from_xyzw(jnp.zeros((2, 2)))
    with pytest.raises(ValueError, match="dtype"):
        SO3.exp(jnp.zeros(3, jnp.complex64))
    with pytest.raises(ValueError, match="dtype"):
        SO3.exp(np.array(["a", "b", "c"]))
    with pytest.raises(ValueError, match=r"batch shape \(3,\).*batch shape \(4,\)"):
        SO3.identity((3,)) @ SO3.identity((4,))
    with pytest.raises(ValueError, match="points"):
        SO3.identity((3,)).apply(jnp.zeros((4, 3)))
    with pytest.raises(ValueError, match="`points`"):
        SO3.identity().apply(jnp.zeros(2))
    # Errors are raised at trace time, inside jit too.
    with pytest.raises(ValueError, match="`omega`"):
        jax.jit(SO3.exp)(jnp.zeros(4))


def test_integer_input_is_promoted():
    R = SO3.exp(np.array([1, 0, 0]))
    assert jnp.issubdtype(R.dtype, jnp.floating)
    np.testing.assert_allclose(R.log(), [1.0, 0.0, 0.0], atol=1e-12)
    assert jnp.issubdtype(SO3.from_wxyz([1, 0, 0, 0]).dtype, jnp.floating)
    assert lie.hat([1, 2, 3]).dtype == jnp.float64
