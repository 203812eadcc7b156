"""splines: slerp, SE(3) geodesic vs decoupled interpolation, Bézier (de Casteljau)."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

import lie
import splines

# (The suite's compiler options are set once, in conftest.py.)
jit = jax.jit


def _rotvecs(n, seed, scale=1.0):
    return np.random.default_rng(seed).normal(size=(n, 3)) * scale


# Jitted once per shape: eager dispatch compiles every primitive separately and is slow.
slerp = jit(splines.slerp)
bezier = jit(splines.bezier)
se3_geodesic = jit(splines.se3_geodesic)
se3_decoupled = jit(splines.se3_decoupled)


def _qdist(p, q):
    """Rotation angle between quaternions (numpy, broadcasting): the sign-aligned chord
    between unit quaternions is 2 sin(θ/4)."""
    p, q = np.asarray(p, np.float64), np.asarray(q, np.float64)
    sign = np.where(np.sum(p * q, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    chord = np.linalg.norm(p * sign - q, axis=-1)
    return 4.0 * np.arcsin(np.clip(chord / 2.0, 0.0, 1.0))


def _angle(a: lie.SO3, b: lie.SO3):
    # numpy, not lie.geodesic_distance: no compilation per shape.
    return _qdist(a.wxyz, b.wxyz)


def _np_apply(pose: lie.SE3, c):
    """T c = R c + t in numpy via scipy (independent of lie)."""
    q = np.asarray(pose.rotation.wxyz, np.float64)
    rot = Rotation.from_quat(np.roll(q.reshape(-1, 4), -1, axis=-1))
    t = np.asarray(pose.translation, np.float64).reshape(-1, 3)
    return (rot.apply(np.array(np.broadcast_to(np.asarray(c), t.shape))) + t).reshape(
        (*q.shape[:-1], 3)
    )


# ---------------------------------------------------------------------------------------
# slerp


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_slerp_matches_scipy(dtype):
    tol = 1e-5 if dtype == np.float32 else 1e-12
    ra = _rotvecs(16, 0)
    rb = _rotvecs(16, 1)
    w = np.random.default_rng(2).uniform(0, 1, size=16)
    a = lie.SO3.exp(jnp.asarray(ra, dtype))
    b = lie.SO3.exp(jnp.asarray(rb, dtype))
    out = slerp(a, b, jnp.asarray(w, dtype))
    assert out.dtype == dtype and out.batch_shape == (16,)
    ref = np.stack(
        [
            Slerp([0.0, 1.0], Rotation.from_rotvec([ra[k], rb[k]]))(w[k]).as_matrix()
            for k in range(16)
        ]
    )
    np.testing.assert_allclose(np.asarray(out.as_matrix(), np.float64), ref, atol=tol)


def test_slerp_exact_at_ends_and_shorter_arc():
    a = lie.SO3.exp(jnp.asarray(_rotvecs(8, 3)))
    b = lie.SO3.exp(jnp.asarray(_rotvecs(8, 4)))
    assert _angle(slerp(a, b, 0.0), a).max() <= 1e-10
    assert _angle(slerp(a, b, 1.0), b).max() <= 1e-10
    # −b is the same rotation: same curve, and the angle along it is w · θ(a, b) ≤ π/2 · …
    minus_b = lie.SO3(wxyz=-b.wxyz)
    w = jnp.linspace(0.0, 1.0, 5)[:, None]
    np.testing.assert_allclose(slerp(a, minus_b, w).wxyz, slerp(a, b, w).wxyz, atol=1e-12)
    theta = _angle(a, b)
    np.testing.assert_allclose(_angle(a, slerp(a, b, w)), np.asarray(w) * theta, atol=1e-12)


def test_slerp_broadcasts_and_extrapolates():
    a = lie.SO3.exp(jnp.asarray(_rotvecs(3, 5, 0.4)).reshape(3, 1, 3))
    b = lie.SO3.exp(jnp.asarray(_rotvecs(4, 6, 0.4)).reshape(1, 4, 3))
    w = jnp.asarray([-0.5, 0.3, 1.5]).reshape(3, 1, 1)
    out = slerp(a, b, w)
    assert out.batch_shape == (3, 3, 4)
    # One element against the formula a exp(w log(a⁻¹b)).
    ai, bj = a[1, 0], b[0, 2]
    ref = ai @ lie.SO3.exp(1.5 * (ai.inverse() @ bj).log())
    assert _qdist(np.asarray(out.wxyz)[2, 1, 2], ref.wxyz) <= 1e-12
    # Extrapolation stays on the geodesic: the angle from a grows like |w| θ.
    theta = _angle(a, b)
    assert np.allclose(_angle(a, out), np.abs(np.asarray(w)) * theta, atol=1e-10)


def _slerp_loss(qa, qb, w):
    out = splines.slerp(lie.SO3(wxyz=qa), lie.SO3(wxyz=qb), w)
    return jnp.sum(out.as_matrix() * jnp.arange(9.0).reshape(3, 3))


def test_slerp_gradients_finite_at_awkward_points():
    grad = jit(jax.grad(_slerp_loss, argnums=(0, 1, 2)))
    qa = lie.SO3.exp(jnp.asarray([0.3, -0.2, 0.5])).wxyz
    axis = jnp.asarray([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    cases = {
        "a == b": qa,
        "a == -b": -qa,
        "1e-8 apart": (lie.SO3(wxyz=qa) @ lie.SO3.exp(1e-8 * axis)).wxyz,
        "angle pi": (lie.SO3(wxyz=qa) @ lie.SO3.exp(jnp.pi * axis)).wxyz,
        "angle pi - 1e-6": (lie.SO3(wxyz=qa) @ lie.SO3.exp((jnp.pi - 1e-6) * axis)).wxyz,
    }
    for name, qb in cases.items():
        for w in (0.0, 0.3, 1.0):
            g = grad(qa, qb, jnp.asarray(w))
            assert all(bool(jnp.all(jnp.isfinite(x))) for x in g), name


def test_slerp_gradient_matches_finite_differences():
    qa = lie.SO3.exp(jnp.asarray([0.3, -0.2, 0.5])).wxyz
    qb = lie.SO3.exp(jnp.asarray([-1.0, 0.7, 0.2])).wxyz

    def loss(x):
        return _slerp_loss(x[:4], x[4:8], x[8])

    f = jit(loss)
    x = np.concatenate([qa, qb, [0.37]])
    g = np.asarray(jit(jax.grad(loss))(x))
    rng = np.random.default_rng(0)
    for _ in range(3):
        v = rng.normal(size=x.shape)
        fd = (f(x + 1e-6 * v) - f(x - 1e-6 * v)) / 2e-6
        np.testing.assert_allclose(np.dot(g, v), fd, rtol=1e-6)


# ---------------------------------------------------------------------------------------
# SE(3)


def _poses():
    r = lie.SO3.exp(jnp.asarray([[0.1, 0.2, -0.3], [1.2, -0.4, 0.9]]))
    t = jnp.asarray([[0.0, 0.0, 0.0], [2.0, -1.0, 0.5]])
    return lie.SE3(r[0], t[0]), lie.SE3(r[1], t[1])


def _distance_to_segment(p, a, b):
    d = b - a
    s = np.clip(np.sum((p - a) * d, axis=-1) / np.sum(d * d), 0.0, 1.0)
    return np.linalg.norm(p - (a + s[..., None] * d), axis=-1)


def test_se3_decoupled_centre_on_segment_geodesic_not():
    t1, t2 = _poses()
    centre = jnp.asarray([0.3, -0.5, 0.8])  # centre of mass, body coordinates
    w = jnp.linspace(0.0, 1.0, 11)
    dec = se3_decoupled(t1, t2, w, centre=centre)
    geo = se3_geodesic(t1, t2, w)
    p1, p2 = _np_apply(t1, centre), _np_apply(t2, centre)
    p_dec = _np_apply(dec, centre)
    p_geo = _np_apply(geo, centre)
    assert _distance_to_segment(p_dec, p1, p2).max() <= 1e-12
    np.testing.assert_allclose(p_dec, p1 + np.asarray(w)[:, None] * (p2 - p1), atol=1e-12)
    # The screw motion moves the same body point on a helix, well off the segment.
    assert _distance_to_segment(p_geo, p1, p2).max() > 0.05
    # Both share the slerped rotation and the end poses.
    assert _angle(dec.rotation, slerp(t1.rotation, t2.rotation, w)).max() <= 1e-12
    assert _angle(geo.rotation, slerp(t1.rotation, t2.rotation, w)).max() <= 1e-12
    for out in (dec, geo):
        q, t = np.asarray(out.rotation.wxyz), np.asarray(out.translation)
        assert _qdist(q[0], t1.rotation.wxyz) <= 1e-12 and _qdist(q[-1], t2.rotation.wxyz) <= 1e-12
        np.testing.assert_allclose(t[0], t1.translation, atol=1e-12)
        np.testing.assert_allclose(t[-1], t2.translation, atol=1e-12)


def test_se3_geodesic_is_one_parameter_subgroup():
    t1, t2 = _poses()
    half = se3_geodesic(t1, t2, 0.5)
    step = t1.inverse() @ half
    np.testing.assert_allclose(
        (step @ step).as_matrix(), (t1.inverse() @ t2).as_matrix(), atol=1e-12
    )
    # Default centre = frame origin: the translation moves on a straight line.
    dec = se3_decoupled(t1, t2, 0.25)
    np.testing.assert_allclose(
        dec.translation, 0.75 * t1.translation + 0.25 * t2.translation, atol=1e-12
    )


# ---------------------------------------------------------------------------------------
# Bézier


@jit
def _bezier_checks(qw, u):
    q = lie.SO3(wxyz=qw)
    out = splines.bezier(q, u)
    deg1 = splines.bezier(q[:2], u)
    # Tangent at u = 0: body rate 2 vec(q* q̇) = n·log(q₀⁻¹q₁) for a degree-n curve.
    q0, qdot = jax.jvp(lambda x: splines.bezier(q, x).wxyz, (u[0],), (jnp.ones_like(u[0]),))
    omega = 2.0 * (q0[0] * qdot[1:] - qdot[0] * q0[1:] - jnp.cross(q0[1:], qdot[1:]))
    return out.wxyz, deg1.wxyz, omega


def _scipy_de_casteljau(rot: Rotation, u: float) -> Rotation:
    """Independent reference: de Casteljau with scipy rotations, slerp = a exp(u log(a⁻¹b))."""
    pts = list(rot)
    while len(pts) > 1:
        pts = [
            a * Rotation.from_rotvec(u * (a.inv() * b).as_rotvec())
            for a, b in itertools.pairwise(pts)
        ]
    return pts[0]


def test_bezier_de_casteljau():
    rv = _rotvecs(4, 7, 0.6)
    q = lie.SO3.exp(jnp.asarray(rv))
    u = np.asarray([0.0, 0.2, 0.7, 1.0])
    out, deg1, omega = _bezier_checks(q.wxyz, jnp.asarray(u))
    rot = Rotation.from_rotvec(rv)
    ref = np.stack([np.roll(_scipy_de_casteljau(rot, x).as_quat(), 1) for x in u])
    ref1 = np.stack([np.roll(_scipy_de_casteljau(rot[:2], x).as_quat(), 1) for x in u])
    qw = np.asarray(q.wxyz)
    assert _qdist(out[0], qw[0]) <= 1e-10 and _qdist(out[-1], qw[-1]) <= 1e-10
    assert _qdist(out, ref).max() <= 1e-12 and _qdist(deg1, ref1).max() <= 1e-12
    assert _qdist(out[1:3], qw[1:3]).min() > 1e-2  # not trivially equal to the keys
    np.testing.assert_allclose(omega, 3.0 * (rot[0].inv() * rot[1]).as_rotvec(), atol=1e-10)


def test_bezier_batched_control_and_float32():
    q = lie.SO3.exp(jnp.asarray(_rotvecs(6, 8, 0.5), jnp.float32).reshape(2, 3, 3))
    u = jnp.asarray([[0.1], [0.5], [0.9], [0.3], [0.0]], jnp.float32)
    out = bezier(q, u)
    assert out.batch_shape == (5, 2) and out.dtype == jnp.float32
    ref = bezier(lie.SO3(wxyz=q.wxyz[1].astype(jnp.float64)), 0.9)
    assert _qdist(np.asarray(out.wxyz)[2, 1], ref.wxyz) <= 1e-5


def test_bad_input():
    q = lie.SO3.exp(jnp.zeros((1, 3)))
    with pytest.raises(ValueError, match="two control points"):
        bezier(q, 0.5)
    with pytest.raises(ValueError, match="broadcast"):
        slerp(lie.SO3.identity((2,)), lie.SO3.identity((3,)), 0.5)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_scaled_is_the_broadcast_product(dtype):
    # splines.interpolate.scaled is w[..., None] * v written per component: the same bits.
    rng = np.random.default_rng(7)
    w = rng.normal(size=(5, 2)).astype(dtype)
    v = (rng.normal(size=(5, 2, 3)) * 10.0 ** rng.uniform(-8, 3, size=(5, 2, 1))).astype(dtype)
    got = jax.jit(splines.interpolate.scaled)(jnp.asarray(w), jnp.asarray(v))
    assert got.dtype == dtype
    np.testing.assert_array_equal(got, w[..., None] * v)
