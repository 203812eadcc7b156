"""lie.testing: assert_close passes and fails where it should (with the message it
promises), the hypothesis strategies generate valid inputs that cover the awkward points,
and raises_check_error catches a CheckError eagerly and out of a compiled program.

The references are independent: angles from scipy's Rotation, norms and steps in numpy.
"""

import re
import subprocess
import sys
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import DTYPES, rotation_of
from hypothesis import given, settings
from scipy.spatial.transform import Rotation

import lie
import lie.checks
import lie.compilation
import lie.testing as lt
from lie.sim3 import Sim3
from lie.trajectory import Trajectory

ROOT = Path(__file__).resolve().parents[1]


def so3(rotvec, dtype=np.float64):
    q = np.roll(Rotation.from_rotvec(np.reshape(rotvec, (-1, 3))).as_quat(), 1, -1)
    return lie.SO3(wxyz=q.reshape((*np.shape(rotvec)[:-1], 4)).astype(dtype))


def turned(R, angle, axis=(1.0, 0.0, 0.0)):
    """R ∘ exp(angle · axis), computed in float64 numpy (scipy)."""
    ref = rotation_of(R.wxyz) * Rotation.from_rotvec(angle * np.asarray(axis))
    q = np.roll(ref.as_quat(), 1, -1).reshape(R.wxyz.shape)
    return lie.SO3(wxyz=q.astype(R.dtype))


def failure(actual, expected, **kw):
    with pytest.raises(AssertionError) as info:
        lt.assert_close(actual, expected, **kw)
    return str(info.value)


# ---------------------------------------------------------------------------------------
# assert_close


@pytest.mark.parametrize("dtype", DTYPES)
def test_q_and_minus_q_are_equal(dtype):
    R = so3(np.array([[0.1, 0.2, 0.3], [0.0, 0.0, 0.0], [np.pi, 0.0, 0.0]]), dtype)
    lt.assert_close(R, lie.SO3(wxyz=-R.wxyz))
    T = lie.SE3(R, np.ones((3, 3), dtype))
    lt.assert_close(T, lie.SE3(lie.SO3(wxyz=-R.wxyz), np.ones((3, 3), dtype)))
    # raw leaves differ, so a leafwise comparison would fail
    with pytest.raises(AssertionError):
        np.testing.assert_allclose(R.wxyz, -R.wxyz)


def test_one_milliradian_fails_in_float64_with_the_message():
    R = so3(np.array([[0.1, 0.2, 0.3], [0.4, -0.5, 0.6], [1.0, 0.0, 0.0]]))
    R2 = lie.SO3(wxyz=np.asarray(R.wxyz).copy())
    bad = turned(R[1:2], 1e-3)
    wxyz = np.array(R.wxyz)
    wxyz[1] = -np.asarray(bad.wxyz)[0]  # the other sign as well
    msg = failure({"keys": [lie.SO3(wxyz=wxyz)]}, {"keys": [R2]})
    assert "['keys'][0]" in msg
    assert "1 of 3 elements differ" in msg
    assert "worst at index (1,)" in msg
    assert "SO3 batch shape (3,) float64" in msg
    # both quaternions, as stored
    assert str(-np.asarray(bad.wxyz)[0][0]) in msg
    assert str(np.asarray(R.wxyz)[1][0]) in msg
    # the angle in degrees, as scipy measures it
    ref = (rotation_of(wxyz[1]).inv() * rotation_of(R.wxyz[1])).magnitude()[0]
    degrees = float(re.search(r"angle between them ([0-9.e+-]+)°", msg).group(1))
    assert degrees == pytest.approx(np.degrees(ref), rel=1e-5)
    assert degrees == pytest.approx(np.degrees(1e-3), rel=1e-6)


@pytest.mark.parametrize("angle", [0.0, 1e-8, np.pi / 2, np.pi - 1e-6, np.pi])
def test_reported_angle_matches_scipy_at_awkward_points(angle):
    R = so3(np.array([0.3, -0.2, 0.1]))
    R2 = turned(R, angle + 2e-4, axis=(0.0, 0.6, 0.8))
    R1 = turned(R, angle, axis=(0.0, 0.6, 0.8))
    msg = failure(R2, R1)
    rad = float(re.search(r"\(([0-9.e+-]+) rad\)", msg).group(1))
    ref = (rotation_of(R2.wxyz).inv() * rotation_of(R1.wxyz)).magnitude()[0]
    assert rad == pytest.approx(ref, rel=1e-3)


def test_tolerance_from_the_dtype():
    assert lt.default_tolerance(np.float64) == 1e-10
    assert lt.default_tolerance(np.float32) == 1e-5
    assert lt.default_tolerance(np.int32) == 0.0
    R = so3(np.array([0.1, 0.2, 0.3]))
    R32 = lie.SO3(wxyz=R.wxyz.astype(np.float32))
    near = turned(R, 1e-6)
    failure(near, R)  # float64: 1e-6 rad is too much
    lt.assert_close(lie.SO3(wxyz=near.wxyz.astype(np.float32)), R32)  # float32: within
    # the lower precision of the two wins, in either order
    lt.assert_close(lie.SO3(wxyz=near.wxyz.astype(np.float32)), R)
    lt.assert_close(near, R32)
    # atol given: the default gives way
    lt.assert_close(near, R, atol=1e-5)
    failure(lie.SO3(wxyz=near.wxyz.astype(np.float32)), R32, atol=1e-8)
    # arrays: float32 rounding passes, float64 needs 1e-10
    x = np.linspace(1.0, 2.0, 5)
    lt.assert_close(x.astype(np.float32), x)
    failure(x + 1e-8, x)
    lt.assert_close(x + 1e-8, x, atol=1e-7)
    lt.assert_close(x * (1 + 1e-6), x, rtol=2e-6)
    with pytest.raises(ValueError, match="`atol`"):
        lt.assert_close(x, x, atol=-1.0)


def test_arrays_follow_numpy_nan_and_inf_rules():
    a = np.array([1.0, np.nan, np.inf, -np.inf])
    lt.assert_close(a, a.copy())
    msg = failure(np.array([1.0, 2.0, np.inf, -np.inf]), a)
    assert "1 of 4 elements differ" in msg and "worst at index (1,)" in msg
    failure(np.array([1.0, np.nan, -np.inf, -np.inf]), a)
    # the same as numpy's own rule on these values
    np.testing.assert_allclose(a, a.copy())
    # integers: exact
    lt.assert_close(np.arange(3), np.arange(3))
    failure(np.arange(3), np.arange(3) + np.array([0, 0, 1]))
    # shapes must match (no broadcasting)
    assert "shapes differ" in failure(np.zeros(3), np.zeros((1, 3)))
    lt.assert_close(1.0, np.float32(1.0))
    # bfloat16 (numpy does not call it inexact): the 16-bit tolerance
    half = jnp.linspace(0.0, 1.0, 4, dtype=jnp.bfloat16)
    lt.assert_close(half, np.linspace(0.0, 1.0, 4))
    assert "bfloat16" in failure(half, np.linspace(0.0, 1.1, 4))


def test_groups_nan_rules():
    q = np.array([[1.0, 0, 0, 0], [np.nan, 0, 0, 0]])
    lt.assert_close(lie.SO3(wxyz=q), lie.SO3(wxyz=q.copy()))
    msg = failure(lie.SO3(wxyz=q), lie.SO3(wxyz=np.array([[1.0, 0, 0, 0], [1.0, 0, 0, 0]])))
    assert "worst at index (1,)" in msg and "not finite" in msg
    t = np.array([[0.0, np.nan, 1.0], [0.0, 0.0, 0.0]])
    R = lie.SO3.identity((2,))
    lt.assert_close(lie.SE3(R, t), lie.SE3(R, t.copy()))
    failure(lie.SE3(R, t), lie.SE3(R, np.zeros((2, 3))))


def test_non_unit_quaternion_fails():
    msg = failure(lie.SO3(wxyz=np.array([2.0, 0, 0, 0])), lie.SO3.identity())
    assert "not a unit quaternion" in msg and "norms 2" in msg


def test_pose_message_shows_translations_and_their_difference():
    R = so3(np.array([[0.1, 0.2, 0.3], [0.3, 0.2, 0.1]]))
    t = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    t2 = t + np.array([[0.0, 0.0, 0.0], [0.0, 3e-3, 4e-3]])
    msg = failure({"poses": lie.SE3(R, t2)}, {"poses": lie.SE3(R, t)})
    assert "['poses']" in msg and "worst at index (1,)" in msg
    assert "actual   xyz [4.0, 5.003, 6.004]" in msg
    assert "expected xyz [4.0, 5.0, 6.0]" in msg
    assert "translation difference ‖Δt‖ 5.000e-03" in msg
    assert "angle between them 0°" in msg
    lt.assert_close(lie.SE3(R, t2), lie.SE3(R, t), atol=6e-3)
    # rtol scales with the translation's norm
    lt.assert_close(lie.SE3(R, t * (1 + 1e-6)), lie.SE3(R, t), rtol=1e-6)


def test_sim3_and_trajectory():
    R = so3(np.array([0.1, 0.2, 0.3]))
    S = Sim3(R, np.ones(3), 2.0)
    lt.assert_close(S, Sim3(lie.SO3(wxyz=-R.wxyz), np.ones(3), 2.0))
    assert "|Δs|" in failure(S, Sim3(R, np.ones(3), 2.001))
    poses = lie.SE3(so3(np.full((3, 3), 0.1)), np.zeros((3, 3)))
    a = Trajectory(np.array([0.0, 0.5, 1.0]), poses)
    lt.assert_close(a, Trajectory(np.array([0.0, 0.5, 1.0]), poses))
    msg = failure(a, Trajectory(np.array([0.0, 0.5, 1.001]), poses))
    assert ".timestamps" in msg and "index (2,)" in msg
    moved = lie.SE3(poses.rotation, np.array([[0.0, 0, 0], [0, 0, 0], [0, 0, 1.0]]))
    assert "['t'].poses" in failure({"t": a}, {"t": Trajectory(a.timestamps, moved)})


def test_types_structures_and_batch_shapes_must_match():
    R = lie.SO3.identity((2,))
    T = lie.SE3.identity((2,))
    assert "actual is SO3, expected is SE3" in failure(R, T)
    assert "actual is SO3, expected is array" in failure(R, np.asarray(R.wxyz))
    assert "batch shapes differ" in failure(R, lie.SO3.identity((3,)))
    msg = failure({"a": R, "b": 1.0}, {"a": R, "c": 1.0})
    assert "only in actual: ['b']" in msg and "only in expected: ['c']" in msg
    failure([R], [R, R])

    class Pair(eqx.Module):
        first: lie.SO3
        second: jax.Array

    good = Pair(R, jnp.zeros(2))
    lt.assert_close(good, Pair(lie.SO3(wxyz=-R.wxyz), jnp.zeros(2)))
    msg = failure(good, Pair(R, jnp.array([0.0, 1.0])))
    assert "at .second" in msg and "worst at index (1,)" in msg


def test_refuses_traced_values():
    R = lie.SO3.identity()

    def f(q):
        lt.assert_close(lie.SO3(wxyz=q), R)
        return q

    with pytest.raises(TypeError, match="concrete values"):
        jax.eval_shape(f, R.wxyz)
    with pytest.raises(TypeError, match="concrete values"):
        lie.compilation.kernel(f)(R.wxyz)


# ---------------------------------------------------------------------------------------
# raises_check_error


@pytest.fixture(scope="module")
def jitted_log():
    return lie.compilation.kernel(lambda q: lie.SO3(wxyz=q).log())


def test_raises_check_error_eager_and_jitted(jitted_log):
    bad = jnp.array([2.0, 0.0, 0.0, 0.0])
    with lie.checks.validation():
        with lt.raises_check_error(match=r"not a valid SO3") as info:
            lie.SO3(wxyz=bad).log()
        assert isinstance(info.error, lie.checks.CheckError)
        with lt.raises_check_error(match=r"`self` of `SO3\.log`") as info:
            jitted_log(bad).block_until_ready()
        assert isinstance(info.error, jax.errors.JaxRuntimeError)
        assert "not a valid SO3" in info.message and "CpuCallback" not in info.message
        # what the helper exists for: pytest.raises(CheckError) misses the jitted case
        with pytest.raises(jax.errors.JaxRuntimeError):
            with pytest.raises(lie.checks.CheckError):
                jitted_log(bad).block_until_ready()


def test_raises_check_error_fails_otherwise(jitted_log):
    with pytest.raises(AssertionError, match=r"no CheckError was raised.*validation is off"):
        with lt.raises_check_error():
            lie.SO3(wxyz=jnp.array([2.0, 0.0, 0.0, 0.0])).log()  # validation off: no check
    with lie.checks.validation():
        with pytest.raises(AssertionError, match="no CheckError was raised"):
            with lt.raises_check_error():
                jitted_log(jnp.array([1.0, 0.0, 0.0, 0.0])).block_until_ready()
        with pytest.raises(AssertionError, match="does not match"):
            with lt.raises_check_error(match="something else"):
                lie.SO3(wxyz=jnp.array([2.0, 0.0, 0.0, 0.0])).log()
    with pytest.raises(KeyError):  # other errors pass through unchanged
        with lt.raises_check_error():
            raise KeyError("x")


# ---------------------------------------------------------------------------------------
# strategies


def _unit_to(q, dtype):
    n = np.linalg.norm(np.asarray(q, np.float64), axis=-1)
    return np.all(np.abs(n - 1) <= 4 * np.finfo(dtype).eps)


def _angles(q):
    q = np.asarray(q, np.float64).reshape(-1, 4)
    return 2 * np.arctan2(np.linalg.norm(q[:, 1:], axis=-1), np.abs(q[:, 0]))


@pytest.mark.parametrize("dtype", DTYPES)
def test_rotations_are_valid_and_cover_the_awkward_points(dtype):
    seen = {"identity": 0, "minus identity": 0, "1e-8": 0, "pi": 0, "negative w": 0}
    shapes = set()

    @settings(max_examples=12)
    @given(lt.rotations(lt.batch_shapes(max_side=4), dtype))
    def check(R):
        q = np.asarray(R.wxyz)
        shapes.add(R.batch_shape)
        assert R.dtype == dtype and q.shape == (*R.batch_shape, 4)
        assert _unit_to(q, dtype)
        flat = q.reshape(-1, 4)
        angle = _angles(flat)
        seen["identity"] += int(np.sum(np.all(flat == [1, 0, 0, 0], -1)))
        seen["minus identity"] += int(np.sum(np.all(flat == [-1, 0, 0, 0], -1)))
        seen["1e-8"] += int(np.sum(np.abs(angle - 1e-8) < 1e-9))
        seen["pi"] += int(np.sum(flat[:, 0] == 0))
        seen["negative w"] += int(np.sum(flat[:, 0] < -1e-3))

    check()
    assert () in shapes and len(shapes) > 3
    assert all(v > 0 for v in seen.values()), seen


@pytest.mark.parametrize("near", ["identity", "pi"])
def test_rotations_near(near):
    @settings(max_examples=5)
    @given(lt.rotations((6,), np.float64, near=near))
    def check(R):
        angle = _angles(R.wxyz)
        assert _unit_to(R.wxyz, np.float64)
        if near == "identity":
            assert np.all(angle <= 1e-2 + 1e-12)
        else:
            assert np.all(angle >= np.pi - 1e-3 - 1e-12)

    check()
    with pytest.raises(ValueError, match="`near`"):
        lt.rotations(near="zero")
    with pytest.raises(ValueError, match="`dtype` must be float32 or float64"):
        lt.poses(dtype=np.int32)


def test_poses_and_rotation_vectors():
    @settings(max_examples=5)
    @given(lt.poses((3,), np.float32), lt.rotation_vectors((16,), np.float64))
    def check(T, omega):
        assert isinstance(T, lie.SE3) and T.batch_shape == (3,) and T.dtype == np.float32
        assert np.all(np.isfinite(np.asarray(T.translation)))
        assert np.all(np.abs(np.asarray(T.translation)) <= 10.0)
        assert _unit_to(T.rotation.wxyz, np.float32)
        with lie.checks.validation():  # what the library's own checks accept
            lie.checks.check_group(T, "T")
        assert omega.dtype == np.float64 and omega.shape == (16, 3)
        angle = np.linalg.norm(omega, axis=-1)
        assert np.all(angle <= 3 * np.pi * (1 + 1e-12))
        angles.extend(angle)

    angles = []
    check()
    angles = np.asarray(angles)
    assert np.any(angles == 0) and np.any(angles > 2 * np.pi)
    assert np.any(np.abs(angles - np.pi) < 1e-12) and np.any(np.abs(angles - 1e-8) < 1e-20)

    @settings(max_examples=5)
    @given(lt.rotation_vectors((4,), max_angle=1.0))
    def small(omega):
        assert np.all(np.linalg.norm(omega, axis=-1) <= 1.0 + 1e-12)

    small()


def test_trajectories():
    kinds = set()

    @settings(max_examples=8)
    @given(lt.trajectories(dtype=np.float64))
    def check(tr):
        assert isinstance(tr, Trajectory) and 2 <= len(tr) <= 20
        assert np.all(np.diff(tr.timestamps) > 0)
        assert _unit_to(tr.poses.rotation.wxyz, np.float64)
        if tr.stamps_ns is not None:
            assert tr.timestamps[0] > 1e9 and np.all(np.diff(tr.stamps_ns) > 0)
            kinds.add("epoch")
        else:
            assert tr.timestamps[0] == 0.0
            kinds.add("zero")
        # consecutive poses turn by at most max_rate · step
        q = np.asarray(tr.poses.rotation.wxyz)
        step = (rotation_of(q[:-1]).inv() * rotation_of(q[1:])).magnitude()
        assert np.all(step <= 3.0 * np.diff(tr.timestamps) + 1e-9)

    check()
    assert kinds == {"epoch", "zero"}

    @settings(max_examples=3)
    @given(lt.trajectories(n=5, epoch=True))
    def fixed(tr):
        assert len(tr) == 5 and tr.stamps_ns is not None

    fixed()
    with pytest.raises(ValueError, match="`min_step`"):
        lt.trajectories(min_step=1e-7)
    lt.trajectories(min_step=1e-7, epoch=False)


def test_import_without_hypothesis():
    code = (
        "import sys; sys.modules['hypothesis'] = None\n"
        "import lie.testing as lt\n"
        "lt.assert_close(lt.default_tolerance('float32'), 1e-5)\n"
        "try:\n    lt.rotations()\nexcept ImportError as e:\n    print(e)\n"
    )
    env = {"JAX_PLATFORMS": "cpu", "PATH": ""}
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, env=env
    )
    assert out.returncode == 0, out.stderr
    assert "pip install lietraj[testing]" in out.stdout


def test_dir_shows_public_names_only():
    assert dir(lt) == list(lt.__all__)
    assert all(not n.startswith("_") for n in dir(lt))
