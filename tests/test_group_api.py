"""The groups' public surface: lazy submodules, dir(), reprs with values, refused ``==``,
the peers' names (checked against scipy and jaxlie), `Sim3.from_matrix`, and the squared
geodesic distance with its gradients.
"""

import subprocess
import sys
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import jaxlie
import numpy as np
import pytest
from scipy.spatial.transform import RigidTransform, Rotation

import lie
from lie import SE3, SO3, Sim3
from tests.common import DTYPES, TOL

ROOT = Path(__file__).resolve().parents[1]


def _rotations(dtype):
    """Awkward and generic rotations: identity, 1e-8 from it, π about x and about an
    oblique axis, a negative-w quaternion and two generic ones."""
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    rotvecs = np.array(
        [
            [0.0, 0.0, 0.0],
            [1e-8, 0.0, 0.0],
            [np.pi, 0.0, 0.0],
            np.pi * axis,
            [0.3, -1.2, 0.5],
            [2.0, 1.0, -0.4],
        ]
    )
    return Rotation.from_rotvec(rotvecs), SO3.from_rotvec(rotvecs.astype(dtype))


# ---- import lie: submodules on first access, dir() ------------------------------------


def test_submodules_load_on_first_access():
    code = (
        "import sys, lie\n"
        "lazy = ['io', 'align', 'metrics', 'offset', 'trajectory', 'sim3', 'camera', 'image',"
        " 'interop']\n"
        "assert not [m for m in lazy if 'lie.' + m in sys.modules], sorted(sys.modules)\n"
        "assert callable(lie.metrics.ape) and callable(lie.align.align)\n"
        "assert lie.io.Trajectory is lie.Trajectory is lie.trajectory.Trajectory\n"
        "assert lie.Sim3 is lie.sim3.Sim3 and lie.PinholeCamera is lie.camera.PinholeCamera\n"
        "from lie import Sim3, Trajectory, testing\n"
        "assert lie.testing is testing and callable(testing.assert_close)\n"
        "for m in lazy:\n"
        "    assert getattr(lie, m).__name__ == 'lie.' + m\n"
        "try:\n"
        "    lie.no_such_module\n"
        "except AttributeError as e:\n"
        "    assert 'no_such_module' in str(e)\n"
        "else:\n"
        "    raise AssertionError('no AttributeError')\n"
        "print('ok')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


def test_a_missing_optional_submodule_is_an_attribute_error(monkeypatch):
    # as an installation without lie/commands sees it (`_PRESENT` is decided at import)
    monkeypatch.delattr(lie, "commands", raising=False)
    monkeypatch.setattr(lie, "_PRESENT", tuple(m for m in lie._PRESENT if m != "commands"))
    with pytest.raises(AttributeError, match="commands"):
        lie.commands  # noqa: B018
    assert not hasattr(lie, "commands")


@pytest.mark.parametrize(
    "module", [lie, lie.so3, lie.se3, lie.sim3, lie.euler, lie.interop], ids=lambda m: m.__name__
)
def test_dir_lists_the_public_names(module):
    names = dir(module)
    assert names == list(module.__all__)
    assert not [n for n in names if n.startswith("_")]
    assert all(hasattr(module, n) for n in names)


def test_dir_of_lie_has_the_documented_submodules():
    for name in ("io", "align", "metrics", "offset", "trajectory", "sim3", "testing", "so3"):
        assert name in dir(lie)
    assert "Sim3" in dir(lie) and "Trajectory" in dir(lie) and "SO3" in dir(lie)
    assert "annotations" not in dir(lie) and "import_module" not in dir(lie)


# ---- reprs ------------------------------------------------------------------------------


def test_repr_shows_the_values():
    assert repr(SO3.identity()) == "SO3(wxyz=[1., 0., 0., 0.])"
    r = SO3.from_rotvec([0.1, 0.2, 0.3])
    assert repr(r) == f"SO3(wxyz={np.array2string(np.asarray(r.wxyz), separator=', ')})"
    t = SE3.from_rotation_translation(r, np.array([1.0, -2.0, 0.5]))
    assert repr(t).startswith("SE3(rotation=SO3(wxyz=[0.98255098,")
    assert repr(t).endswith("translation=[ 1. , -2. ,  0.5])")
    r32 = SO3.identity((2,), jnp.float32)
    assert repr(r32) == (
        "SO3(wxyz=[[1., 0., 0., 0.],\n"
        "          [1., 0., 0., 0.]],\n"
        "    batch_shape=(2,),\n"
        "    dtype=float32)"
    )
    with np.printoptions(precision=3):
        assert repr(r) == "SO3(wxyz=[0.983, 0.05 , 0.099, 0.149])"
    s = Sim3(r, np.array([1.0, 2.0, 3.0]), 0.5)
    assert repr(s).startswith("Sim3(scale=0.5, rotation=SO3(wxyz=[0.98255098,")
    assert repr(s).endswith("translation=[1., 2., 3.])")


def test_repr_abbreviates_large_batches():
    big = SO3.sample_uniform(jax.random.key(0), (1000,), jnp.float32)
    text = repr(big)
    assert text.startswith("SO3(wxyz=[[") and "...," in text
    assert text.endswith("batch_shape=(1000,),\n    dtype=float32)")
    assert len(text.splitlines()) < 12
    poses = SE3.identity((500, 2))
    assert "..." in repr(poses) and "batch_shape=(500, 2)" in repr(poses)


def test_repr_under_tracing_shows_shape_and_dtype():
    seen = []

    def f(r):
        seen.append(repr(r))
        return r.log()

    jax.jit(f)(SO3.identity((3,)))
    jax.vmap(f)(SO3.identity((3,), jnp.float32))
    jax.grad(lambda q: (seen.append(repr(SE3(SO3(wxyz=q), jnp.zeros(3)))), q[0])[1])(
        jnp.array([1.0, 0.0, 0.0, 0.0])
    )
    assert seen == [
        "SO3(traced, batch_shape=(3,), dtype=float64)",
        "SO3(traced, batch_shape=(), dtype=float32)",
        "SE3(traced, batch_shape=(), dtype=float64)",
    ]
    abstract = jax.eval_shape(lambda: SO3.identity((4,)))
    assert repr(abstract) == "SO3(abstract, batch_shape=(4,), dtype=float64)"
    traced_sim = []
    jax.jit(lambda s: traced_sim.append(repr(Sim3(SO3.identity(), jnp.zeros(3), s))) or s)(2.0)
    assert traced_sim == ["Sim3(traced, batch_shape=(), dtype=float64)"]


def test_debug_print_inside_jit_and_vmap_shows_values(capfd):
    r = SO3.from_rotvec(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, np.pi / 2]]))
    jax.jit(lambda x: jax.debug.print("jit {x}", x=x))(r)
    jax.vmap(lambda x: jax.debug.print("vmap {x}", x=x))(r)
    jax.effects_barrier()
    out = capfd.readouterr().out
    assert "jit SO3(wxyz=[[1.        , 0.        , 0.        , 0.        ]," in out
    assert "batch_shape=(2,))" in out
    assert "vmap SO3(wxyz=[1., 0., 0., 0.])" in out
    assert "vmap SO3(wxyz=[0.70710678, 0.        , 0.        , 0.70710678])" in out


# ---- == refuses; hash is the identity -----------------------------------------------------


@pytest.mark.parametrize(
    "make",
    [
        lambda: SO3.from_rotvec([0.1, 0.2, 0.3]),
        lambda: SE3.identity((2,)),
        lambda: Sim3.identity(),
    ],
    ids=["SO3", "SE3", "Sim3"],
)
def test_equality_refuses_and_hash_is_identity(make):
    a, b = make(), make()
    for op in (lambda: a == b, lambda: a != b, lambda: a == a):
        with pytest.raises(TypeError, match=r"lie\.testing\.assert_close.*lie\.geodesic_distance"):
            op()
    assert hash(a) == object.__hash__(a) and hash(a) != hash(b)
    assert a in [a] and {a: 1}[a] == 1 and len({a, b}) == 2
    assert eqx.tree_equal(a, b)  # the leaves' comparison stays available
    # against other kinds of objects: an ordinary False, so membership tests keep working
    assert (a == "se3") is False and (a != None) is True  # noqa: E711
    assert a not in ("se3", "sim3", None) and (a == np.zeros(4)) is False
    with pytest.raises(TypeError, match="assert_close"):
        a == Sim3.identity() if not isinstance(a, Sim3) else a == SO3.identity()


def test_sign_of_q_is_why_equality_refuses():
    q = np.array([0.5, 0.5, -0.5, 0.5])
    a, b = SO3(wxyz=q), SO3(wxyz=-q)
    assert not eqx.tree_equal(a, b)  # different numbers ...
    assert float(lie.geodesic_distance(a, b)) == 0.0  # ... the same rotation


# ---- peers' names with the same meaning ----------------------------------------------


@pytest.mark.parametrize("dtype", DTYPES)
def test_scipy_names(dtype):
    ref, r = _rotations(dtype)
    tol = TOL[dtype]
    np.testing.assert_allclose(r.inv().as_matrix(), ref.inv().as_matrix(), atol=10 * tol)
    assert r.inv().dtype == dtype
    np.testing.assert_allclose(r.magnitude(), ref.magnitude(), rtol=tol, atol=tol)
    assert r.magnitude().shape == (6,) and r.magnitude().dtype == dtype
    not_pi = [0, 1, 4, 5]  # (at π the axis sign is a convention)
    np.testing.assert_allclose(
        r[not_pi].as_rotvec(degrees=True), ref[not_pi].as_rotvec(degrees=True), atol=1e-3
    )
    deg = np.array([[10.0, -20.0, 30.0], [0.0, 0.0, 0.0]], dtype)
    np.testing.assert_allclose(
        SO3.from_rotvec(deg, degrees=True).as_matrix(),
        Rotation.from_rotvec(deg.astype(np.float64), degrees=True).as_matrix(),
        atol=10 * tol,
    )
    ident = SO3.identity(3, dtype)
    assert ident.batch_shape == (3,) and ident.dtype == dtype
    np.testing.assert_array_equal(ident.as_matrix(), Rotation.identity(3).as_matrix())
    np.testing.assert_allclose(r.apply([1.0, 2.0, 3.0]), ref.apply([1.0, 2.0, 3.0]), atol=100 * tol)
    t = SE3.from_rotation_translation(r, np.arange(18.0, dtype=dtype).reshape(6, 3))
    ref_t = RigidTransform.from_components(np.arange(18.0).reshape(6, 3), ref)
    np.testing.assert_allclose(t.inv().as_matrix(), ref_t.inv().as_matrix(), atol=100 * tol)
    assert SE3.identity(2, dtype).batch_shape == (2,)


def _jaxlie_refs(roll, pitch, yaw, q, q_other, t):
    """jaxlie's results in float64 numpy (its batching trips the suite's rank-promotion
    check, so only its calls run with promotion allowed)."""
    f64 = lambda x: jnp.asarray(x, jnp.float64)  # noqa: E731
    with jax.numpy_rank_promotion("allow"):
        rot = jaxlie.SO3.from_rpy_radians(f64(roll), f64(pitch), f64(yaw))
        r, other = jaxlie.SO3(wxyz=f64(q)), jaxlie.SO3(wxyz=f64(q_other))
        pose = jaxlie.SE3.from_rotation_and_translation(jaxlie.SO3(wxyz=f64(q[4:])), f64(t))
        out = {
            "rpy_matrix": rot.as_matrix(),
            "rpy": tuple(rot.as_rpy_radians()),
            "axes": [getattr(jaxlie.SO3, f"from_{a}_radians")(f64(yaw)).as_matrix() for a in "xyz"],
            "multiply": r.multiply(other).as_matrix(),
            "batch_axes": r.get_batch_axes(),
            "xyzw": r.as_quaternion_xyzw(),
            "from_xyzw": jaxlie.SO3.from_quaternion_xyzw(r.as_quaternion_xyzw()).as_matrix(),
            "jlog": r.jlog(),
            "se3_params": pose.parameters(),
            "se3_jlog": pose.jlog(),
            "se3_translation": jaxlie.SE3.from_translation(f64(t)).as_matrix(),
            "se3_multiply": pose.multiply(pose).as_matrix(),
        }
    return jax.tree_util.tree_map(np.asarray, out)


@pytest.mark.parametrize("dtype", DTYPES)
def test_jaxlie_names(dtype):
    tol = TOL[dtype]
    roll = np.array([0.0, 1e-8, 0.3, -2.5, np.pi / 2 - 1e-3], dtype)
    pitch = np.array([0.0, 0.0, -1.2, 0.4, 1.0], dtype)
    yaw = np.array([0.0, 0.0, 0.5, 3.0, -np.pi], dtype)
    _, r = _rotations(dtype)
    other = SO3.from_rotvec(np.array([0.2, 0.1, -0.7], dtype))
    t = np.array([[0.5, -1.0, 2.0]], dtype)
    ref = _jaxlie_refs(roll, pitch, yaw, r.wxyz, other.wxyz, t)

    ours = SO3.from_rpy_radians(roll, pitch, yaw)
    assert ours.dtype == dtype and ours.batch_shape == (5,)
    np.testing.assert_allclose(ours.as_matrix(), ref["rpy_matrix"], atol=10 * tol)
    # jaxlie's convention is scipy's extrinsic "xyz" with (roll, pitch, yaw)
    scipy_ref = Rotation.from_euler("xyz", np.stack([roll, pitch, yaw], -1).astype(np.float64))
    np.testing.assert_allclose(ours.as_matrix(), scipy_ref.as_matrix(), atol=10 * tol)
    rpy = ours.as_rpy_radians()
    assert rpy._fields == ("roll", "pitch", "yaw")
    for got, want in zip(rpy, ref["rpy"], strict=True):
        assert got.shape == (5,)
        np.testing.assert_allclose(got, want, atol=1e3 * tol)
    rpy_scalar = SO3.from_rpy_radians(0.1, 0.2, 0.3).as_rpy_radians()
    np.testing.assert_allclose(np.array(rpy_scalar), [0.1, 0.2, 0.3], atol=1e-12)
    for axis, want in zip("xyz", ref["axes"], strict=True):
        got = getattr(SO3, f"from_{axis}_radians")(yaw)
        assert got.batch_shape == (5,) and got.dtype == dtype
        np.testing.assert_allclose(got.as_matrix(), want, atol=10 * tol)
    np.testing.assert_allclose(r.multiply(other).as_matrix(), ref["multiply"], atol=10 * tol)
    np.testing.assert_allclose(r.multiply(other).wxyz, (r @ other).wxyz, atol=tol)
    assert r.get_batch_axes() == tuple(ref["batch_axes"]) == (6,)
    np.testing.assert_allclose(r.as_quaternion_xyzw(), ref["xyzw"], atol=tol)
    back = SO3.from_quaternion_xyzw(ref["xyzw"].astype(dtype))
    assert back.dtype == dtype
    np.testing.assert_allclose(back.as_matrix(), ref["from_xyzw"], atol=10 * tol)
    # jlog away from π (jaxlie's is singular there)
    generic = [0, 1, 4, 5]
    np.testing.assert_allclose(r[generic].jlog(), ref["jlog"][generic], atol=1e3 * tol)
    pose = SE3.from_rotation_and_translation(r[4:], t)
    assert pose.batch_shape == (2,) and pose.dtype == dtype
    np.testing.assert_allclose(pose.parameters(), ref["se3_params"], atol=tol)
    np.testing.assert_allclose(pose.jlog(), ref["se3_jlog"], atol=1e3 * tol)
    np.testing.assert_allclose(
        SE3.from_translation(t).as_matrix(), ref["se3_translation"], atol=tol
    )
    np.testing.assert_allclose(pose.multiply(pose).as_matrix(), ref["se3_multiply"], atol=100 * tol)


def test_names_with_another_meaning_are_absent():
    # scipy's from_quat/as_quat are scalar last, lietraj's storage scalar first; random has
    # another signature; jaxlie's rotation()/translation() are methods, here fields.
    for name in ("from_quat", "as_quat", "random", "mean"):
        assert not hasattr(SO3, name), name
    t = SE3.identity()
    assert isinstance(t.rotation, SO3) and not callable(t.rotation)
    with pytest.raises(TypeError, match="apply"):
        t @ np.zeros(3)


# ---- Sim3.from_matrix ---------------------------------------------------------------------


def _similarity(scale, rotvec, t):
    m = np.eye(4)
    m[:3, :3] = scale * Rotation.from_rotvec(rotvec).as_matrix()
    m[:3, 3] = t
    return m


@pytest.mark.parametrize("dtype", DTYPES)
def test_sim3_from_matrix_round_trip(dtype):
    tol = TOL[dtype]
    for scale, rotvec in [(0.37, [0.3, -1.2, 0.5]), (1.0, [0.0, 0.0, 0.0]), (250.0, [np.pi, 0, 0])]:
        m = _similarity(scale, rotvec, [1.0, -2.0, 3.0])
        s = Sim3.from_matrix(m.astype(dtype))
        assert s.scale.dtype == dtype and s.translation.dtype == dtype
        np.testing.assert_allclose(float(s.scale), scale, rtol=10 * tol)
        np.testing.assert_allclose(s.as_matrix(), m, rtol=10 * tol, atol=10 * tol * scale)
        ref_r = Rotation.from_rotvec(rotvec)
        assert float((ref_r.inv() * s.rotation.as_scipy()).magnitude()) < 10 * np.sqrt(tol)
        pts = np.array([[0.1, 0.2, 0.3], [-4.0, 5.0, 6.0]])
        want = (m[:3, :3] @ pts.T).T + m[:3, 3]
        np.testing.assert_allclose(s.apply(pts.astype(dtype)), want, rtol=10 * tol, atol=1e3 * tol)


def test_sim3_from_matrix_refuses_non_similarities():
    good = _similarity(2.0, [0.3, -1.2, 0.5], [1.0, 2.0, 3.0])
    reflection = good.copy()
    reflection[:3, 0] *= -1
    shear = good.copy()
    shear[0, 1] += 0.3
    last_row = good.copy()
    last_row[3, 0] = 0.5
    nan = good.copy()
    nan[1, 3] = np.nan
    cases = [
        (reflection, "determinant"),
        (np.zeros((4, 4)), "determinant"),
        (shear, "not a similarity"),
        (last_row, "last row"),
        (nan, "non-finite"),
    ]
    for m, match in cases:
        with pytest.raises(ValueError, match=f"`matrix`.*{match}"):
            Sim3.from_matrix(m)
    with pytest.raises(ValueError, match=r"`matrix` must have shape \(4, 4\)"):
        Sim3.from_matrix(np.stack([good, good]))
    assert float(Sim3.from_matrix(shear, project=True).scale) > 0
    jitted = jax.jit(lambda m: Sim3.from_matrix(m).as_matrix())
    assert np.all(np.isnan(jitted(reflection)[:3])) and np.all(np.isnan(jitted(shear)[:3]))
    np.testing.assert_allclose(jitted(good), good, atol=1e-12)


# ---- geodesic distance: its gradient at 0, and the squared distance --------------------


def _near_pi(dtype):
    return np.array([np.pi - 1e-3, 0.0, 0.0], dtype)


@pytest.mark.parametrize("dtype", DTYPES)
def test_squared_geodesic_distance_values(dtype):
    ref, r = _rotations(dtype)
    ref_b = Rotation.from_rotvec([0.4, 0.4, -0.1])
    b = SO3.from_rotvec(np.array([0.4, 0.4, -0.1], dtype))
    want = (ref.inv() * ref_b).magnitude() ** 2
    got = lie.squared_geodesic_distance(r, b)
    assert got.dtype == dtype and got.shape == (6,)
    np.testing.assert_allclose(got, want, rtol=10 * TOL[dtype], atol=TOL[dtype])
    np.testing.assert_allclose(got, lie.geodesic_distance(r, b) ** 2, rtol=10 * TOL[dtype])
    # (not exactly 0: the relative product rounds, see geodesic_distance)
    np.testing.assert_allclose(lie.squared_geodesic_distance(r, r), 0.0, atol=TOL[dtype] ** 2)
    np.testing.assert_allclose(
        lie.squared_geodesic_distance(r[2], SO3.identity((), dtype)), np.pi**2, rtol=TOL[dtype]
    )
    bad = SO3(wxyz=np.array([[np.nan, 0, 0, 0], [1.0, 0, 0, 0]], dtype))
    out = jax.jit(lie.squared_geodesic_distance)(bad, SO3.identity((), dtype))
    assert np.isnan(out[0]) and out[1] == 0


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("where", ["zero", "1e-8", "generic", "near_pi"], ids=lambda w: w)
def test_squared_geodesic_distance_gradient(dtype, where):
    """∂/∂δ of d(b exp(δ + δ₀), b)² against central differences in float64."""
    # from the identity for the small offsets (a float32 product with a generic rotation
    # would round 1e-8 away), from a generic rotation elsewhere
    near = where in ("zero", "1e-8")
    b64 = SO3.identity() if near else SO3.from_rotvec(np.array([0.2, -0.5, 1.1]))
    start = {
        "zero": np.zeros(3),
        "1e-8": np.array([1e-8, -1e-8, 0.0]),
        "generic": np.array([0.4, 0.9, -0.3]),
        "near_pi": _near_pi(np.float64),
    }[where]

    def f(delta, b):
        return lie.squared_geodesic_distance(b @ SO3.exp(delta), b)

    b = SO3(wxyz=b64.wxyz.astype(dtype))
    grad_fn = jax.jit(jax.grad(f))
    grad = grad_fn(jnp.asarray(start, dtype), b)
    assert grad.dtype == dtype and np.all(np.isfinite(grad))
    eps = 1e-6
    points = np.concatenate([start + eps * np.eye(3), start - eps * np.eye(3)])
    values = np.asarray(jax.jit(jax.vmap(f, (0, None)))(points, b64))
    fd = (values[:3] - values[3:]) / (2 * eps)
    np.testing.assert_allclose(grad, fd, atol=1e-6 if dtype == np.float64 else 2e-3)
    # θ² = ‖δ‖² along the geodesic from b: the gradient is 2δ and the Hessian 2I at 0
    np.testing.assert_allclose(grad, 2 * start, atol=1e-6 if dtype == np.float64 else 2e-3)
    if where == "zero":  # the Hessian, by central differences of the gradient: 2I
        h = 1e-3
        hess = [(grad_fn(h * e, b) - grad_fn(-h * e, b)) / (2 * h) for e in np.eye(3, dtype=dtype)]
        np.testing.assert_allclose(np.array(hess), 2 * np.eye(3), atol=1e-3)


@pytest.mark.parametrize("dtype", DTYPES)
def test_gradients_at_zero_and_pi_are_finite(dtype):
    one = SO3.identity((), dtype)
    a = SO3.from_rotvec(np.array([0.3, -0.2, 0.9], dtype))
    for fn in (lie.geodesic_distance, lie.squared_geodesic_distance):
        # an exactly zero relative vector part (the identity against ±itself): gradient 0
        for other in (one, SO3(wxyz=-one.wxyz)):
            g = jax.grad(lambda p, o=other, fn=fn: fn(SO3(wxyz=p), o))(one.wxyz)
            np.testing.assert_array_equal(g, 0.0)
        # a generic rotation against itself: finite (the distance's gradient has unit
        # size in a direction set by rounding; the squared distance's is ~0)
        g = jax.grad(lambda p, fn=fn: fn(SO3(wxyz=p), a))(a.wxyz)
        assert np.all(np.isfinite(g))
        if fn is lie.squared_geodesic_distance:
            np.testing.assert_allclose(g, 0.0, atol=10 * TOL[dtype])
        at_pi = a @ SO3.exp(np.array([0.0, np.pi, 0.0], dtype))
        g = jax.grad(lambda p, fn=fn: fn(SO3(wxyz=p), a))(at_pi.wxyz)
        assert np.all(np.isfinite(g))
    # 1e-8 from b the distance's gradient has unit size (the kink of |x| at 0)
    g = jax.grad(lambda d: lie.geodesic_distance(SO3.exp(d), one))(
        jnp.array([1e-8, 0.0, 0.0], dtype)
    )
    np.testing.assert_allclose(g, [1.0, 0.0, 0.0], atol=10 * TOL[dtype])
