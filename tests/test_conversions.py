"""Conversions and constructors users look for: Euler angles (scipy's conventions), rotation
vectors, SE3.from_translation/from_rotation, sample_uniform, lie.stack/concatenate, and
scipy/jaxlie round trips."""

import functools
import itertools
import math
import sys
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import DTYPES, numerical_jacobian, wxyz_of
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import lie
import lie.testing as lt
from lie import SE3, SO3

ORDERS = ["".join(p) for p in itertools.product("xyz", repeat=3) if p[0] != p[1] and p[1] != p[2]]
SEQUENCES = ORDERS + [s.upper() for s in ORDERS]  # 12 extrinsic and 12 intrinsic
SHORT = ["x", "Y", "zx", "XZ", "yz"]
MATRIX_TOL = {np.float32: 2e-6, np.float64: 1e-12}


def _gimbal_middle(seq):
    """The middle angles at which `seq` is in gimbal lock."""
    return (0.0, np.pi) if seq[0].lower() == seq[2].lower() else (np.pi / 2, -np.pi / 2)


# Every sequence in float64; in float32 (compiled separately) a Tait–Bryan and a proper
# order of each kind, extrinsic and intrinsic.
SEQUENCES_F32 = ("xyz", "ZXZ", "yxy", "ZYX")
N = 8  # rotations per sequence


def _sequences(dtype):
    return tuple(SEQUENCES) if dtype == np.float64 else SEQUENCES_F32


@functools.partial(jax.jit, static_argnums=0)
def _euler_program(seqs, q, angles):
    """One compiled program per dtype. For each sequence i: our angles of q[i] (S, N, 4),
    the quaternions of our from_euler of those angles, our from_euler of angles[i]
    (S, N, 3), and for the short sequences from_euler of the leading angles[0] columns."""
    ours = [lie.euler.as_euler(s, q[i]) for i, s in enumerate(seqs)]
    back = [lie.euler.from_euler(s, a) for s, a in zip(seqs, ours, strict=True)]
    direct = [SO3.from_euler(s, angles[i]).wxyz for i, s in enumerate(seqs)]
    short = [SO3.from_euler(s, angles[0][:, : len(s)]).wxyz for s in SHORT]
    return jnp.stack(ours), jnp.stack(back), jnp.stack(direct), jnp.stack(short)


def _matrices(wxyz):
    """Rotation matrices of quaternions (*, 4) by scipy (float64)."""
    q = np.asarray(wxyz, np.float64)
    return (
        Rotation.from_quat(np.roll(q, -1, axis=-1).reshape(-1, 4))
        .as_matrix()
        .reshape((*q.shape[:-1], 3, 3))
    )


def _run(dtype, angles_per_sequence):
    """Runs the program on scipy's quaternions of the given angles (dict seq → (N, 3))."""
    seqs = _sequences(dtype)
    angles = np.stack([angles_per_sequence[s] for s in seqs])
    q = np.stack(
        [np.roll(Rotation.from_euler(s, angles[i]).as_quat(), 1, -1) for i, s in enumerate(seqs)]
    )
    q[:, ::3] *= -1  # negative-w quaternions: the same rotations
    out = _euler_program(seqs, jnp.asarray(q, dtype), jnp.asarray(angles, dtype))
    assert all(o.dtype == dtype for o in out)
    return seqs, angles, q, [np.asarray(o) for o in out]


@pytest.mark.parametrize("dtype", DTYPES)
def test_from_euler_matches_scipy(dtype):
    rng = np.random.default_rng(0)
    a = rng.uniform(-7, 7, size=(N, 3))
    a[0] = 0.0
    a[1] = [np.pi, -np.pi / 2, 4 * np.pi + 0.3]
    a = a.astype(dtype).astype(np.float64)  # exact in both dtypes
    seqs, angles, _, (_, _, direct, short) = _run(dtype, dict.fromkeys(SEQUENCES, a))
    # by the angle to scipy's rotation (sign-invariant), keyed by sequence in the message
    ours = {s: SO3(wxyz=direct[i]) for i, s in enumerate(seqs)}
    ours |= {f"short {s}": SO3(wxyz=short[i]) for i, s in enumerate(SHORT)}
    want = {s: SO3(wxyz=wxyz_of(Rotation.from_euler(s, angles[i]))) for i, s in enumerate(seqs)}
    want |= {f"short {s}": SO3(wxyz=wxyz_of(Rotation.from_euler(s, a[:, : len(s)]))) for s in SHORT}
    lt.assert_close(ours, want, atol=MATRIX_TOL[dtype])
    assert all(np.all(direct[i][:, 0] >= 0) for i in range(len(seqs)))
    deg = SO3.from_euler("ZYX", np.degrees(a[:3]), degrees=True)
    lt.assert_close(deg, SO3(wxyz=wxyz_of(Rotation.from_euler("ZYX", a[:3]))), atol=1e-12)


def _angle_sets(middle_kind, base):
    """Angles (N, 3) for each sequence: generic, at gimbal lock, or 1e-9 from it."""
    out = {}
    for s in SEQUENCES:
        a = base.copy()
        gimbal = _gimbal_middle(s)
        if middle_kind != "generic":
            a[:, 1] = np.where(np.arange(len(a)) % 2 == 0, gimbal[0], gimbal[1])
            if middle_kind == "near":
                a[:, 1] += np.where(a[:, 1] > 1, -1e-9, 1e-9)
        out[s] = a
    return out


@settings(max_examples=8)
@given(
    seed=st.integers(0, 2**20),
    middle=st.sampled_from(["generic", "gimbal", "near"]),
    dtype=st.sampled_from(DTYPES),
)
def test_as_euler_decomposes_as_scipy_does(seed, middle, dtype):
    # The same rotations as scipy (matrices compared, not angles); the angle ranges; at
    # gimbal lock the third angle is 0 — with no warning (the suite turns warnings into
    # errors).
    base = np.random.default_rng(seed).uniform(-np.pi, np.pi, size=(N, 3))
    base[:, 1] = np.random.default_rng(seed + 1).uniform(0.05, np.pi - 0.05, size=N)
    tol = MATRIX_TOL[dtype]
    seqs, angles, q, (ours, back, _, _) = _run(dtype, _angle_sets(middle, base))
    for i, s in enumerate(seqs):
        a = ours[i].astype(np.float64)
        want = _matrices(q[i].astype(dtype))
        np.testing.assert_allclose(_matrices(back[i]), want, atol=10 * tol, err_msg=s)
        np.testing.assert_allclose(Rotation.from_euler(s, a).as_matrix(), want, atol=10 * tol)
        assert np.all(np.abs(a[:, [0, 2]]) <= np.pi + 1e-6)
        lo, hi = (0.0, np.pi) if s[0].lower() == s[2].lower() else (-np.pi / 2, np.pi / 2)
        assert np.all((a[:, 1] >= lo - 1e-6) & (a[:, 1] <= hi + 1e-6))
        rot = Rotation.from_euler(s, angles[i])
        with warnings.catch_warnings():  # scipy warns at gimbal lock; lietraj does not
            warnings.simplefilter("ignore", UserWarning)
            reference = rot.as_euler(s)
        if middle == "gimbal" and dtype == np.float64:
            np.testing.assert_array_equal(a[:, 2], 0.0)
            np.testing.assert_allclose(a, reference, atol=1e-12)
        if middle == "generic":
            np.testing.assert_allclose(a, reference, atol=1e3 * tol)


def test_as_euler_method_degrees_and_validation():
    r = SO3.from_euler("XYZ", [0.1, 0.2, 0.3])
    np.testing.assert_allclose(r.as_euler("XYZ"), [0.1, 0.2, 0.3], atol=1e-15)
    np.testing.assert_allclose(r.as_euler("XYZ", degrees=True), np.degrees([0.1, 0.2, 0.3]))
    with lie.checks.validation(), pytest.raises(lie.checks.CheckError, match="self"):
        SO3(wxyz=jnp.asarray([2.0, 0.0, 0.0, 0.0])).as_euler("xyz")
    for bad, match in [
        ("xyzx", "1 or 2 or 3 axes"),
        ("xY", "lower case"),
        ("xxz", "consecutive"),
        ("abc", "'x', 'y', 'z'"),
        (3, "string"),
    ]:
        with pytest.raises(ValueError, match=match):
            SO3.from_euler(bad, np.zeros(3))
    with pytest.raises(ValueError, match="3 axes"):
        r.as_euler("xy")
    with pytest.raises(ValueError, match=r"`angles` must have shape \(\.\.\., 2\)"):
        SO3.from_euler("xy", np.zeros(3))


@pytest.mark.parametrize("dtype", DTYPES)
def test_euler_gradients(dtype):
    # Differentiable where the decomposition is smooth; finite at gimbal lock.
    angles = np.array([[0.3, -1.1, 2.0], [-2.5, 0.7, 0.4]])
    q = np.asarray(SO3.from_euler("zyx", angles).wxyz)

    @jax.jit
    def grads(q, a):
        return (
            jax.vmap(jax.jacfwd(lambda x: lie.euler.as_euler("zyx", x)))(q),
            jax.vmap(jax.jacrev(lambda x: lie.euler.as_euler("ZXZ", x)))(q),
            jax.vmap(jax.jacfwd(lambda x: lie.euler.from_euler("zyx", x)))(a),
        )

    g_as, g_proper, g_from = grads(jnp.asarray(q, dtype), jnp.asarray(angles, dtype))
    tol = 1e-7 if dtype == np.float64 else 2e-3
    as64 = jax.jit(lambda x: lie.euler.as_euler("zyx", x))
    from64 = jax.jit(lambda x: lie.euler.from_euler("zyx", x))
    for n in range(2):
        np.testing.assert_allclose(g_as[n], numerical_jacobian(as64, q[n]), atol=tol)
        np.testing.assert_allclose(g_from[n], numerical_jacobian(from64, angles[n]), atol=tol)
    assert np.all(np.isfinite(g_proper))
    locked = SO3.from_euler("zyx", [[0.3, np.pi / 2, 0.0], [0.2, -np.pi / 2, 0.0]]).wxyz
    g_locked = grads(jnp.asarray(locked, dtype), jnp.asarray(angles, dtype))[0]
    assert np.all(np.isfinite(g_locked))
    zxz_locked = SO3.from_euler("ZXZ", [[0.3, 0.0, 0.0], [0.2, np.pi, 0.0]]).wxyz
    assert np.all(np.isfinite(grads(jnp.asarray(zxz_locked, dtype), jnp.asarray(angles, dtype))[1]))


def test_rotvec_aliases_and_se3_constructors():
    w = np.random.default_rng(1).normal(size=(5, 3))
    np.testing.assert_array_equal(SO3.from_rotvec(w).wxyz, SO3.exp(w).wxyz)
    np.testing.assert_allclose(SO3.from_rotvec(w).as_rotvec(), Rotation.from_rotvec(w).as_rotvec())
    t = SE3.from_translation(np.ones((2, 3), np.float32))
    assert t.batch_shape == (2,) and t.dtype == np.float32
    np.testing.assert_array_equal(
        t.as_matrix(), np.broadcast_to(_homogeneous(np.eye(3), 1.0), (2, 4, 4))
    )
    r = SO3.exp(w)
    tr = SE3.from_rotation(r)
    assert tr.batch_shape == (5,)
    np.testing.assert_array_equal(tr.translation, np.zeros((5, 3)))
    np.testing.assert_allclose(tr.as_matrix()[:, :3, :3], r.as_matrix())
    np.testing.assert_allclose((SE3.from_translation(w) @ tr).apply(np.zeros(3)), w, atol=1e-15)
    with pytest.raises(ValueError, match="must be an SO3"):
        SE3.from_rotation(np.zeros(4))


def _homogeneous(r, t):
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return m


def test_sample_uniform():
    key = jax.random.PRNGKey(3)
    r = SO3.sample_uniform(key, (4000,))
    assert r.batch_shape == (4000,) and r.dtype == np.float64
    np.testing.assert_array_equal(SO3.sample_uniform(key, (4000,)).wxyz, r.wxyz)  # seeded
    np.testing.assert_allclose(np.linalg.norm(r.wxyz, axis=-1), 1.0, atol=1e-15)
    assert np.all(np.asarray(r.wxyz[:, 0]) >= 0)
    # Haar measure: E[R] = 0, and the angle has density (1 − cos θ)/π, mean π/2 + 2/π.
    assert np.max(np.abs(np.mean(r.as_matrix(), axis=0))) < 0.05
    theta = np.linalg.norm(r.log(), axis=-1)
    assert abs(theta.mean() - (np.pi / 2 + 2 / np.pi)) < 0.03
    t = SE3.sample_uniform(key, (4000,), translation_scale=2.5)
    assert t.batch_shape == (4000,)
    np.testing.assert_allclose(np.std(t.translation, axis=0), 2.5, rtol=0.06)
    assert np.max(np.abs(np.mean(t.translation, axis=0))) < 0.2
    small = SE3.sample_uniform(key, (2, 3), dtype=np.float32)
    assert small.batch_shape == (2, 3) and small.dtype == np.float32
    assert SE3.sample_uniform(key).batch_shape == ()


def test_stack_and_concatenate():
    a = SO3.sample_uniform(jax.random.PRNGKey(0), (4, 2))
    b = SO3.sample_uniform(jax.random.PRNGKey(1), (4, 2))
    s = lie.stack([a, b])
    assert s.batch_shape == (2, 4, 2)
    np.testing.assert_array_equal(s[1].wxyz, b.wxyz)
    assert lie.stack([a, b], axis=-1).batch_shape == (4, 2, 2)
    assert lie.stack([a, b], axis=1).batch_shape == (4, 2, 2)
    np.testing.assert_array_equal(lie.stack([a, b], axis=-1)[..., 1].wxyz, b.wxyz)
    c = lie.concatenate([a, b, a], axis=-1)
    assert c.batch_shape == (4, 6)
    np.testing.assert_array_equal(c[:, 2:4].wxyz, b.wxyz)
    assert lie.concatenate([a, b]).batch_shape == (8, 2)
    t = SE3.sample_uniform(jax.random.PRNGKey(2), (3,))
    st_ = lie.stack([t, t])
    assert isinstance(st_, SE3) and st_.batch_shape == (2, 3)
    np.testing.assert_array_equal(lie.concatenate([t, t]).translation[3:], t.translation)
    assert lie.stack([SO3.identity(), SO3.identity()]).batch_shape == (2,)
    with pytest.raises(ValueError, match="one type"):
        lie.stack([a, SE3.identity((4, 2))])
    with pytest.raises(ValueError, match="equal batch shapes"):
        lie.stack([a, b[:3]])
    with pytest.raises(ValueError, match="except along axis"):
        lie.concatenate([a, b[:, :1]], axis=0)
    with pytest.raises(ValueError, match="batch axes"):
        lie.concatenate([SO3.identity(), SO3.identity()])
    with pytest.raises(ValueError, match="out of range"):
        lie.stack([a, b], axis=3)
    with pytest.raises(ValueError, match="at least one"):
        lie.concatenate([])


def test_scipy_round_trips():
    rot = Rotation.random(6, random_state=4)
    r = SO3.from_scipy(rot)
    assert r.batch_shape == (6,)
    lt.assert_close(r, SO3(wxyz=wxyz_of(rot)), atol=1e-15)
    np.testing.assert_allclose(r.as_matrix(), rot.as_matrix(), atol=1e-15)
    back = r.as_scipy()
    assert isinstance(back, Rotation)
    np.testing.assert_allclose(back.as_matrix(), rot.as_matrix(), atol=1e-15)
    single = SO3.from_scipy(rot[0])
    assert single.batch_shape == () and single.as_scipy().single
    np.testing.assert_allclose(
        SO3.from_euler("xyz", [0.1, 0.2, 0.3]).as_scipy().as_euler("xyz"), [0.1, 0.2, 0.3]
    )
    with pytest.raises(ValueError, match=r"scipy\.spatial\.transform\.Rotation"):
        SO3.from_scipy(np.eye(3))
    transform = pytest.importorskip("scipy.spatial.transform")
    if not hasattr(transform, "RigidTransform"):
        pytest.skip("scipy < 1.16 has no RigidTransform")
    t = SE3.sample_uniform(jax.random.PRNGKey(5), (6,))
    rigid = t.as_scipy()
    assert isinstance(rigid, transform.RigidTransform)
    np.testing.assert_allclose(rigid.as_matrix(), t.as_matrix(), atol=1e-15)
    lt.assert_close(SE3.from_scipy(rigid), t, atol=1e-15)
    with pytest.raises(ValueError, match="RigidTransform"):
        SE3.from_scipy(rot)


def test_jaxlie_round_trips_under_jit():
    jaxlie = pytest.importorskip("jaxlie")
    t = SE3.sample_uniform(jax.random.PRNGKey(6), (4,))

    @jax.jit
    def round_trip(t):
        jl = t.as_jaxlie()
        return jl, SE3.from_jaxlie(jl), SO3.from_jaxlie(t.rotation.as_jaxlie())

    jl, back, rot = round_trip(t)
    assert isinstance(jl, jaxlie.SE3)
    np.testing.assert_allclose(back.parameters(), t.parameters(), atol=1e-15)
    np.testing.assert_allclose(rot.wxyz, t.rotation.wxyz, atol=1e-15)
    with jax.numpy_rank_promotion("allow"):
        np.testing.assert_allclose(jl.as_matrix(), t.as_matrix(), atol=1e-15)
    flipped = jaxlie.SO3(-t.rotation.wxyz)  # jaxlie allows w < 0; lietraj's sign is w ≥ 0
    np.testing.assert_allclose(SO3.from_jaxlie(flipped).wxyz, t.rotation.wxyz, atol=1e-15)
    with pytest.raises(ValueError, match=r"jaxlie\.SE3"):
        SE3.from_jaxlie(jl.rotation())


def test_missing_optional_packages_raise_a_clear_import_error(monkeypatch):
    r = SO3.identity()
    monkeypatch.setitem(sys.modules, "jaxlie", None)
    with pytest.raises(ImportError, match=r"SO3\.as_jaxlie needs the optional package 'jaxlie'"):
        r.as_jaxlie()
    monkeypatch.setitem(sys.modules, "scipy.spatial.transform", None)
    with pytest.raises(ImportError, match=r"SE3\.as_scipy needs the optional package 'scipy'"):
        SE3.identity().as_scipy()
    assert math.isfinite(float(r.log()[0]))  # nothing else was affected
