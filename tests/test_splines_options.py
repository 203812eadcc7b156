"""Solver options are checked at entry (a `ValueError` naming the option, never a
"did not converge" blaming a key), `converged` means the C² conditions hold, forward-mode
derivatives through the Park–Ravani constructors, evaluation times whose leading axes do
not broadcast, and a `Trajectory` passed as key times."""

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

import lie
import splines
from lie.trajectory import Trajectory
from splines.banded_lm import BandedLevenbergMarquardt, least_squares
from splines.fit import fit_bspline


def _keys(n=6, seed=0, dtype=np.float64):
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.5, 2.0, n))
    return times, lie.SO3.exp(jnp.asarray(rng.normal(size=(n, 3)), dtype))


def _poses(n=6, seed=0):
    times, rot = _keys(n, seed)
    p = jnp.asarray(np.random.default_rng(seed + 1).normal(size=(n, 3)))
    return times, lie.SE3(rot, p)


BAD_TOL = [np.inf, -np.inf, np.nan, -1.0, 0.0, 0.5, 1e-1, "1e-3", True, 1j]
BAD_STEPS = [-1, 0, 1.5, "3", True, None, np.float64(4.0)]


@pytest.mark.parametrize("tol", BAD_TOL)
def test_park_ravani_and_se3_spline_refuse_bad_tol(tol):
    times, keys = _keys()
    with pytest.raises(ValueError, match=r"^`tol` must be"):
        splines.ParkRavani(times, keys, tol=tol)
    t2, poses = _poses()
    with pytest.raises(ValueError, match=r"^`tol` must be"):
        splines.SE3Spline(t2, poses, tol=tol)


@pytest.mark.parametrize("max_steps", BAD_STEPS)
def test_park_ravani_and_se3_spline_refuse_bad_max_steps(max_steps):
    times, keys = _keys()
    with pytest.raises(ValueError, match=r"^`max_steps` must be a positive integer"):
        splines.ParkRavani(times, keys, max_steps=max_steps)
    t2, poses = _poses()
    with pytest.raises(ValueError, match=r"^`max_steps` must be a positive integer"):
        splines.SE3Spline(t2, poses, max_steps=max_steps)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_converged_means_c2(dtype):
    """At the loosest tolerance accepted (given as numpy scalars), the angular acceleration
    is continuous at the keys (tol = inf used to report converged after one step with α
    jumping by 2.5e-2)."""
    times, keys = _keys(8, seed=1, dtype=dtype)
    s = splines.ParkRavani(times, keys, tol=np.float32(1e-2), max_steps=np.int64(256))
    assert bool(s.converged)
    e = 1e-4 if dtype == np.float32 else 1e-7
    k = times[1:-1]
    t = np.concatenate([k - e, k + e, np.linspace(times[0], times[-1], 100 - 2 * k.size)])
    alpha = np.asarray(s.angular_acceleration(t), np.float64)
    left, right = alpha[: k.size], alpha[k.size : 2 * k.size]
    assert np.max(np.abs(left - right)) < 2e-3 * np.max(np.abs(alpha))
    if dtype == np.float64:
        ref = splines.ParkRavani(times, keys)
        np.testing.assert_allclose(s.knot_velocities, ref.knot_velocities, atol=1e-3)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_end_velocities_are_refused(bad):
    times, keys = _keys()
    w = np.zeros(3)
    w_bad = np.array([0.0, bad, 0.0])
    with pytest.raises(ValueError, match=r"^`end_velocities\[1\]` must be finite.*\[1\]"):
        splines.ParkRavani(times, keys, end_velocities=(w, w_bad))
    with pytest.raises(ValueError, match=r"^`end_velocities\[0\]` must be finite"):
        splines.ParkRavani(times, keys, end_velocities=(w_bad, w))
    with pytest.raises(ValueError, match=r"^`initial_velocity` must be finite"):
        splines.ParkRavani(times, keys, method="recursive", initial_velocity=w_bad)
    with pytest.raises(ValueError, match=r"^`initial_acceleration` must be finite"):
        splines.ParkRavani(times, keys, method="recursive", initial_acceleration=w_bad)


def test_solver_must_be_a_root_finder():
    times, keys = _keys()
    for bad in ("newton", optx.BFGS(rtol=1e-8, atol=1e-8), 3):
        with pytest.raises(ValueError, match=r"^`solver` must be None or an optimistix root"):
            splines.ParkRavani(times, keys, solver=bad)


def test_under_jit_the_options_are_checked_at_trace_time():
    times, keys = _keys()
    with pytest.raises(ValueError, match=r"^`tol` must be"):
        jax.jit(lambda w: splines.ParkRavani(times, lie.SO3(wxyz=w), tol=np.inf).a)(keys.wxyz)


@pytest.mark.parametrize(
    ("options", "name"),
    [
        (dict(rtol=np.inf, atol=1e-8), "rtol"),
        (dict(rtol=np.nan, atol=1e-8), "rtol"),
        (dict(rtol=-1.0, atol=1e-8), "rtol"),
        (dict(rtol=1.0, atol=1e-8), "rtol"),
        (dict(rtol=1e-8, atol=np.inf), "atol"),
        (dict(rtol=1e-8, atol=-1.0), "atol"),
        (dict(rtol=1e-8, atol=np.nan), "atol"),
        (dict(rtol=1e-8, atol=1e-8, initial_damping=0.0), "initial_damping"),
        (dict(rtol=1e-8, atol=1e-8, initial_damping=np.inf), "initial_damping"),
        (dict(rtol="1e-8", atol=1e-8), "rtol"),
    ],
)
def test_banded_lm_refuses_bad_settings(options, name):
    with pytest.raises(ValueError, match=rf"^`{name}` must be"):
        BandedLevenbergMarquardt(**options)


@pytest.mark.parametrize("max_steps", [0, -3, 2.5, "4", True])
def test_banded_least_squares_refuses_bad_max_steps(max_steps):
    solver = BandedLevenbergMarquardt(rtol=1e-8, atol=1e-8)
    with pytest.raises(ValueError, match=r"^`max_steps` must be a positive integer"):
        least_squares(None, solver, jnp.zeros((2, 3)), None, max_steps)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("options", "name"),
    [
        (dict(solver="lm"), "solver"),
        (dict(solver=optx.Newton(rtol=1e-8, atol=1e-8)), "solver"),
        (dict(throw="yes"), "throw"),
        (dict(verbose=1), "verbose"),
        (dict(callback=3), "callback"),
    ],
)
def test_fit_bspline_refuses_bad_options(options, name):
    times, poses = _poses(12)
    with pytest.raises(ValueError, match=rf"^`{name}` must be"):
        fit_bspline(times, poses, 1.0, **options)


# ---- forward-mode derivatives through the constructors ------------------------------------


def _central(f, x, v, h=1e-6):
    return jax.tree.map(lambda a, b: (a - b) / (2 * h), f(x + h * v), f(x - h * v))


def test_jvp_through_park_ravani_with_clamped_ends():
    """Forward mode through the constructor (it raised "can't apply forward-mode autodiff
    (jvp) to a custom_vjp function"): the keys, the key times and the end velocities at
    once, against central differences; jacfwd's columns are jvps."""
    times, keys = _keys(4)
    x0 = jnp.concatenate(
        [keys.log().reshape(-1), jnp.asarray(times), jnp.asarray([0.1, -0.2, 0.3])]
    )
    t_eval = jnp.asarray([times[1] + 0.3, times[2] - 0.2])

    def f(x):
        w = x[-3:]
        s = splines.ParkRavani(x[12:16], lie.SO3.exp(x[:12].reshape(4, 3)), end_velocities=(w, -w))
        return s.knot_velocities, s.evaluate(t_eval).wxyz

    v = jnp.asarray(np.random.default_rng(3).normal(size=x0.shape))
    _, tangent = jax.jit(lambda x, v: jax.jvp(f, (x,), (v,)))(x0, v)
    for a, b in zip(tangent, _central(f, x0, v), strict=True):
        assert np.all(np.isfinite(a))
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    # The clamped start velocity is the given one: its tangent is the given tangent.
    np.testing.assert_allclose(tangent[0][0], v[-3:], atol=1e-12)


def test_jvp_through_se3_spline_batched():
    times, _ = _keys(4)
    rng = np.random.default_rng(5)
    xi0 = jnp.asarray(rng.normal(size=(2, 4, 6)))
    t_eval = jnp.asarray([times[0] + 0.4, times[3] - 0.1])

    def f(xi):
        return splines.SE3Spline(times, lie.SE3.exp(xi)).evaluate(t_eval).parameters()

    v = jnp.asarray(rng.normal(size=xi0.shape))
    _, tangent = jax.jit(lambda x, v: jax.jvp(f, (x,), (v,)))(xi0, v)
    np.testing.assert_allclose(tangent, _central(f, xi0, v), rtol=1e-6, atol=1e-7)


# ---- evaluation times and key times ---------------------------------------------------------


def test_evaluation_times_that_do_not_broadcast_name_t():
    rng = np.random.default_rng(0)
    keys = lie.SO3.exp(jnp.asarray(rng.normal(size=(2, 5, 3))))
    times = np.arange(5.0)
    for s in (splines.Slerp(times, keys),):
        for t in (np.zeros((3, 4)), np.zeros((2, 3, 4))):
            with pytest.raises(ValueError, match=r"^`t` of shape .* batch shape \(2,\)") as err:
                s.evaluate(t)
            assert str(t.shape) in str(err.value)
            with pytest.raises(ValueError, match=r"^`t` of shape"):
                s.angular_velocity(t)
            with pytest.raises(ValueError, match=r"^`t` of shape"):
                jax.jit(s.evaluate)(t)
    c = splines.CumulativeBSpline(keys, 0.0, 1.0)
    with pytest.raises(ValueError, match=r"^`t` of shape \(3, 4\).*batch shape \(2,\)"):
        c.evaluate(np.zeros((3, 4)))


def test_a_trajectory_as_key_times_says_what_to_pass():
    t, poses = _poses(4)
    traj = Trajectory(t, poses)
    for build in (
        lambda: splines.Slerp(traj, poses),
        lambda: splines.Slerp(times=traj, rotations=poses),
        lambda: splines.ParkRavani(traj, poses.rotation),
        lambda: splines.SE3Spline(traj, poses),
        lambda: splines.Squad(traj, poses.rotation),
    ):
        with pytest.raises(ValueError, match=r"^`times` is a Trajectory: pass traj\.timestamps"):
            build()
    with pytest.raises(ValueError, match=r"^`rotations` is a Trajectory: pass .*traj\.poses"):
        splines.Slerp(t, traj)
    with pytest.raises(ValueError, match=r"^`times` is a Trajectory"):
        fit_bspline(traj, poses, 1.0)
    with pytest.raises(ValueError, match=r"^`control` is a Trajectory: pass .*traj\.poses"):
        splines.CumulativeBSpline(traj, 0.0, 1.0)


def test_key_times_equal_as_float64_say_how_to_keep_them_apart():
    ns = 1403636579758555392 + np.array([0, 100, 5_000_000])
    _, poses = _poses(3)
    with pytest.raises(ValueError, match=r"strictly increasing.*stamps_ns - traj\.stamps_ns\[0\]"):
        splines.Slerp(ns / 1e9, poses)
    with pytest.raises(
        ValueError, match=r"strictly increasing: times\[1\] = 2\.0 and times\[2\] = 2\.0$"
    ):
        splines.Slerp(np.array([1.0, 2.0, 2.0]), poses)


def test_a_loose_optimistix_solver_does_not_report_converged():
    """optimistix.Newton(rtol=1e3, atol=1e3) used to report converged after one step with α
    jumping by 0.67 rad/s² at the keys; a tight one still converges."""
    times, keys = _keys(5, seed=1)
    with pytest.raises(ValueError, match=r"optimistix solve did not meet the C² equations"):
        splines.ParkRavani(times, keys, solver=optx.Newton(rtol=1e3, atol=1e3))
    s = splines.ParkRavani(times, keys, solver=optx.Newton(rtol=1e-9, atol=1e-9))
    ref = splines.ParkRavani(times, keys)
    np.testing.assert_allclose(s.knot_velocities, ref.knot_velocities, atol=1e-7)
