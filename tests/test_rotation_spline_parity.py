"""`ParkRavani(times, keys, end_velocities="scipy")` is scipy's `RotationSpline`: values,
angular rates (order 1) and accelerations (order 2) at many times, on random,
near-identity, uneven and near-π key sets, batched, under `jit`, in float32, with finite
gradients; natural ends are another curve."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, RotationSpline
from spline_kinds import qdist

import lie
import splines
from splines.park_ravani import park_ravani_coefficients

N = 12  # keys per set: one size, so that the batched construction compiles once


class ConvergedRotationSpline(RotationSpline):
    """scipy's `RotationSpline` with its fixed-point iteration for the knot rates run to
    convergence (scipy stops after 10 iterations at 1e-9, short of the root on large or
    uneven steps). `MAX_ITER` and `TOL` are the class's own settings."""

    MAX_ITER = 400
    TOL = 1e-15


def _key_set(lo, hi, ratio, seed, zero_steps=(), start_angle=None):
    """Times (N,) and scipy rotations (N,): random axes, steps in [lo, hi] rad, spacings
    log-uniform in [1, ratio] (times from 5 s), the first key random (or at `start_angle`
    from the identity)."""
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(N - 1, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    steps = axes * rng.uniform(lo, hi, (N - 1, 1))
    steps[list(zero_steps)] = 0.0
    if start_angle is None:
        first = Rotation.random(random_state=rng)
    else:
        first = Rotation.from_rotvec(start_angle * np.array([0.6, 0.0, 0.8]))
    rots = [first]
    for step in steps:
        rots.append(rots[-1] * Rotation.from_rotvec(step))
    h = np.exp(rng.uniform(0.0, np.log(ratio), N - 1))
    times = 5.0 + np.concatenate([[0.0], np.cumsum(h)])
    return times, Rotation.concatenate(rots)


# (name, key set, whether scipy's own 10 iterations reach the root on it)
SETS = [
    ("random", _key_set(0.1, 1.0, 1.0, 0), True),
    ("near_identity", _key_set(1e-9, 1e-8, 1.0, 1, start_angle=1e-8), True),
    ("uneven", _key_set(0.05, 0.5, 30.0, 2), True),
    ("repeated_keys", _key_set(0.1, 0.8, 3.0, 3, zero_steps=(0, 4, 10)), True),
    ("large", _key_set(2.5, 3.1, 1.0, 4), False),
    ("near_pi", _key_set(3.1, np.pi - 1e-4, 3.0, 5), False),
]


def _wxyz(rot):
    return np.roll(rot.as_quat(), 1, axis=-1)


def _eval_times(times, count=401):
    """Many times in the range: a grid, the keys themselves and points 1e-9 s beside them."""
    grid = np.linspace(times[0], times[-1], count)
    near = np.concatenate([times[1:-1] - 1e-9, times[1:-1] + 1e-9])
    return np.sort(np.concatenate([grid, times, near]))


@pytest.fixture(scope="module")
def batched():
    """One batched float64 spline (6, N) with per-set key times."""
    times = np.stack([s[1][0] for s in SETS])
    q = np.stack([_wxyz(s[1][1]) for s in SETS])
    return splines.ParkRavani(times, lie.SO3(wxyz=jnp.asarray(q)), end_velocities="scipy")


def _compare(spline, index, ref, t):
    value = np.asarray(spline.evaluate(t).wxyz)[index]
    rate = np.asarray(spline.angular_velocity(t))[index]
    acc = np.asarray(spline.angular_acceleration(t))[index]
    return (
        qdist(value, _wxyz(ref(t))).max(),
        np.abs(rate - ref(t, 1)).max(),
        np.abs(acc - ref(t, 2)).max(),
    )


@pytest.mark.parametrize("index", range(len(SETS)), ids=[s[0] for s in SETS])
def test_equals_scipy_to_1e10(batched, index):
    _, (times, rots), scipy_converges = SETS[index]
    assert bool(np.asarray(batched.converged)[index])
    # (T,) times evaluate every row of the batch (NaN outside a row's range); row `index`
    # is compared.
    t = _eval_times(times)
    converged = ConvergedRotationSpline(times, rots)
    d_value, d_rate, d_acc = _compare(batched, index, converged, t)
    assert d_value <= 1e-10 and d_rate <= 1e-10 and d_acc <= 1e-10, (d_value, d_rate, d_acc)
    scipy = RotationSpline(times, rots)
    d_scipy = _compare(batched, index, scipy, t)
    if scipy_converges:
        # scipy as shipped (10 iterations, stop at 1e-9) gives the same curve.
        assert max(d_scipy) <= 1e-10, d_scipy
    else:
        # Here scipy stops before its own equations are met: its angular acceleration
        # jumps at the interior keys, where this spline's is continuous.
        assert max(d_scipy) > 1e-6, d_scipy
        k = times[1:-1]
        jump = np.abs(scipy(k - 1e-9, 2) - scipy(k + 1e-9, 2)).max()
        ours = np.asarray(batched.angular_acceleration(np.concatenate([k - 1e-9, k + 1e-9])))
        ours = ours[index]
        assert jump > 1e-4 and np.abs(ours[: k.size] - ours[k.size :]).max() < 1e-6


def test_scipy_rates_are_body_rates():
    # scipy's order=1 is the body rate (Ṙ = R[ω]×), as this library's angular_velocity:
    # checked against finite differences of scipy's own rotations in both frames.
    times, rots = SETS[0][1]
    ref = RotationSpline(times, rots)
    t = np.linspace(times[0] + 0.1, times[-1] - 0.1, 9)
    d = 1e-6
    body = (ref(t - d).inv() * ref(t + d)).as_rotvec() / (2 * d)
    world = (ref(t + d) * ref(t - d).inv()).as_rotvec() / (2 * d)
    np.testing.assert_allclose(ref(t, 1), body, atol=1e-7)
    assert np.abs(ref(t, 1) - world).max() > 0.1


def test_two_keys():
    # scipy's two-key spline is the slerp (no solve): so is this one.
    times, rots = SETS[0][1]
    times, rots = times[:2], rots[:2]
    s = splines.ParkRavani(times, lie.SO3(wxyz=jnp.asarray(_wxyz(rots))), end_velocities="scipy")
    ref = RotationSpline(times, rots)
    t = np.linspace(times[0], times[-1], 101)
    assert qdist(s.evaluate(t).wxyz, _wxyz(ref(t))).max() <= 1e-12
    np.testing.assert_allclose(s.angular_velocity(t), ref(t, 1), atol=1e-12)
    np.testing.assert_allclose(s.angular_acceleration(t), ref(t, 2), atol=1e-11)


def test_float32_under_jit_and_shared_times():
    # float32 keys, built and evaluated inside one jit, key times shared by the batch:
    # scipy's curve to float32 accuracy (the knot rates are solved in float32).
    names = ("random", "uneven", "large")
    times = SETS[0][1][0]
    rots = [rot for name, (_, rot), _ in SETS if name in names]
    q = np.stack([_wxyz(r) for r in rots]).astype(np.float32)
    t = _eval_times(times, 101)

    @jax.jit
    def build_and_evaluate(times, q, t):
        s = splines.ParkRavani(times, lie.SO3(wxyz=q), end_velocities="scipy")
        return s.evaluate(t).wxyz, s.angular_velocity(t), s.angular_acceleration(t)

    value, rate, acc = (np.asarray(x) for x in build_and_evaluate(times, q, t))
    assert value.dtype == np.float32
    for i, rot in enumerate(rots):
        ref = ConvergedRotationSpline(times, rot)
        # Measured: 2e-6 rad, 4e-6 rad/s and 1.4e-5 rad/s² at worst (the large steps).
        assert qdist(value[i], _wxyz(ref(t))).max() <= 1e-5
        scale = 1.0 + np.abs(ref(t, 2)).max()
        assert np.abs(rate[i] - ref(t, 1)).max() <= 1e-5 * scale
        assert np.abs(acc[i] - ref(t, 2)).max() <= 2e-5 * scale


def test_gradients_are_finite_and_match_differences():
    # Through the end condition (the secant rates depend on the keys and the times) and
    # the solve: d/d(keys, times) of a loss on values and angular rates, against central differences.
    times, rots = SETS[2][1]
    keys = lie.SO3(wxyz=jnp.asarray(_wxyz(rots)))
    t = jnp.asarray(np.linspace(times[0], times[-1], 9))

    def loss(x, dt):
        s = splines.ParkRavani(times + dt, keys @ lie.SO3.exp(x), end_velocities="scipy")
        return jnp.sum(s.angular_velocity(t) ** 2) + jnp.sum(s.evaluate(t).wxyz[..., 1])

    f = jax.jit(jax.value_and_grad(loss, argnums=(0, 1)))
    x = jnp.asarray(np.random.default_rng(7).normal(size=(N, 3)) * 1e-3)
    dt = jnp.zeros(N).at[1:-1].set(np.random.default_rng(8).uniform(-0.05, 0.05, N - 2))
    _, (gx, gt) = f(x, dt)
    assert np.all(np.isfinite(gx)) and np.all(np.isfinite(gt))
    rng = np.random.default_rng(9)
    vx, vt = rng.normal(size=x.shape), np.concatenate([[0.0], rng.normal(size=N - 2), [0.0]])
    e = 1e-6
    fd = (f(x + e * vx, dt + e * vt)[0] - f(x - e * vx, dt - e * vt)[0]) / (2 * e)
    np.testing.assert_allclose(np.sum(gx * vx) + np.sum(gt * vt), fd, rtol=1e-6)


def test_natural_ends_are_another_curve(batched):
    # The default (natural: ω̇ = 0 at both ends) differs from scipy's clamped secant ends
    # by degrees near the ends; at the ends it has ω̇ = 0 and scipy's has ω = the secant rate.
    times, rots = SETS[0][1]
    keys = lie.SO3(wxyz=jnp.asarray(_wxyz(rots)))
    natural = splines.ParkRavani(times, keys)
    t = _eval_times(times)
    gap = np.rad2deg(qdist(natural.evaluate(t).wxyz, _wxyz(RotationSpline(times, rots)(t))))
    assert gap.max() > 1.0
    ends = np.array([times[0], times[-1]])
    np.testing.assert_allclose(natural.angular_acceleration(ends), 0.0, atol=1e-9)
    secant = rots[:-1].inv() * rots[1:]
    h = np.diff(times)
    w = np.asarray(batched.angular_velocity(ends))[0]
    np.testing.assert_allclose(w[0], secant[0].as_rotvec() / h[0], atol=1e-12)
    np.testing.assert_allclose(w[1], secant[-1].as_rotvec() / h[-1], atol=1e-12)


def test_bad_end_condition_is_named():
    times, rots = SETS[0][1]
    keys = lie.SO3(wxyz=jnp.asarray(_wxyz(rots)))
    with pytest.raises(ValueError, match="`end_velocities` must be None, 'scipy'"):
        splines.ParkRavani(times, keys, end_velocities="natural")
    with pytest.raises(ValueError, match="`end_velocities` is for method='global'"):
        splines.ParkRavani(times, keys, method="recursive", end_velocities="scipy")
    with pytest.raises(ValueError, match="`ends` must be None, 'scipy'"):
        park_ravani_coefficients(jnp.asarray(times), keys.wxyz, "scipy", method="recursive")
