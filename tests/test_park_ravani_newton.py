"""The global Park–Ravani solve (damped Newton on the C² conditions): iteration counts on
the reference family, awkward spacings and steps near π, honest failures, scipy's
RotationSpline, gradients, and the recursive method's growth warning."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation, RotationSpline
from spline_kinds import qdist

import lie
import splines
from splines import _banded
from splines import _park_ravani_solve as _pr


def _family(batch, n=40, lo=0.3, hi=3.0, ratio=1.0, seed=0):
    """Keys with random axes and steps in [lo, hi] rad; spacings log-uniform in [1, ratio]."""
    rng = np.random.default_rng(seed)
    axes = rng.normal(size=(batch, n - 1, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    steps = axes * rng.uniform(lo, hi, (batch, n - 1, 1))
    q = np.zeros((batch, n, 4))
    q[:, 0, 0] = 1.0
    rel = np.roll(Rotation.from_rotvec(steps.reshape(-1, 3)).as_quat(), 1, -1).reshape(
        batch, n - 1, 4
    )
    for i in range(n - 1):
        q[:, i + 1] = np.asarray(
            lie.quaternion.multiply(jnp.asarray(q[:, i]), jnp.asarray(rel[:, i]))
        )
    h = np.exp(rng.uniform(0.0, np.log(ratio), (batch, n - 1)))
    times = np.concatenate([np.zeros((batch, 1)), np.cumsum(h, axis=-1)], axis=-1)
    return times, q


def _c2_jumps(s, times):
    """|ω̇(t_k⁻) − ω̇(t_k⁺)| at the interior keys relative to the largest |ω̇|, from the
    cubic coefficients (independent of the solver): the C² conditions the solve enforces."""
    a, b, c = (np.asarray(x, np.float64) for x in (s.a, s.b, s.c))
    h = np.diff(np.asarray(times, np.float64))[:, None]
    # End of each segment (τ = 1) in its own τ units, then per second.
    _, dw_end = lie.kinematics.exp_rates(
        jnp.asarray(a + b + c), jnp.asarray(3 * a + 2 * b + c), jnp.asarray(6 * a + 2 * b)
    )
    left = np.asarray(dw_end)[:-1] / h[:-1] ** 2
    right = 2 * b[1:] / h[1:] ** 2  # at τ = 0: p = 0, so ω̇ = p̈/h²
    size = max(np.abs(left).max(), np.abs(right).max())
    return np.abs(left - right).max() / size


@pytest.mark.parametrize(
    ("dtype", "ratio", "most"),
    [
        (np.float64, 1.0, 6),
        (np.float64, 1e3, 8),
        (np.float64, 1e6, 8),
        (np.float32, 1.0, 6),
        (np.float32, 1e3, 8),
        # float32 keys with spacings over 1e6 span ~1e7 s: their offsets cannot keep the
        # 1 s spacings, and the constructor refuses them (tests/test_splines_contract.py).
    ],
)
def test_reference_family_converges(dtype, ratio, most):
    times, q = _family(6, ratio=ratio, seed=int(ratio))
    s = splines.ParkRavani(times, lie.SO3(wxyz=jnp.asarray(q, dtype)))
    steps = np.asarray(s.num_steps)
    assert np.all(np.asarray(s.converged))
    assert steps.max() <= most, steps
    # Through the keys, C¹ by construction; the C² residual is what the solve drove to 0.
    np.testing.assert_array_less(
        qdist(s.evaluate(times).wxyz, q).max(), 1e-10 if dtype == np.float64 else 1e-5
    )
    if dtype == np.float64:
        for i in range(len(q)):
            assert (
                _c2_jumps(splines.ParkRavani(times[i], lie.SO3(wxyz=jnp.asarray(q[i]))), times[i])
                < 1e-9
            )


def test_gaps_of_a_microsecond_and_a_kilosecond():
    # Next to the 1e-6 s segments the knot velocities are ~1e6 rad/s, and the 1 s and
    # 1e3 s segments beside them wind through many turns: the quadratic term dominates
    # those rows. Damped Newton alone took 39 steps here; with the local row solves, 6.
    rng = np.random.default_rng(3)
    h = np.asarray([1.0, 1e-6, 1.0, 1e3, 1.0, 1e-6, 1e3, 1.0])
    times = np.concatenate([[0.0], np.cumsum(h)])
    keys = lie.SO3.exp(jnp.asarray(np.cumsum(rng.normal(size=(9, 3)) * 0.5, axis=0)))
    s = splines.ParkRavani(times, keys)
    assert bool(s.converged) and int(s.num_steps) <= 8
    assert np.all(np.isfinite(np.asarray(s.knot_velocities)))
    assert _c2_jumps(s, times) < 1e-9
    assert qdist(s.evaluate(times).wxyz, keys.wxyz).max() <= 1e-9


@jax.jit
@functools.partial(jax.vmap, in_axes=(0, 0, None, 0))
def _stage(times, q, s, w):
    """Ten full Newton steps on the problem with key steps s·r_i, from w."""
    r = lie.quaternion.log_relative(q[:-1], q[1:])
    sys = _pr._system(s * r, jnp.diff(times), None)
    for _ in range(10):
        w = w + _banded.block_solve(*_pr._jacobian(w, sys), -_pr._residual(w, sys))
    return w


def _continued_root(times, q, stages=100):
    """The knot velocities followed from the small-rotation limit: the problems with key
    steps s·r_i for s = 1/stages … 1, each solved by full Newton steps from the previous
    solution scaled by the ratio of the s values (the root at s → 0 is the linear one)."""
    w = jnp.zeros((*q.shape[:-1], 3), jnp.float64)
    for j in range(1, stages + 1):
        w = _stage(jnp.asarray(times), jnp.asarray(q), j / stages, w * (j / max(j - 1, 1)))
    return np.asarray(w)


@pytest.mark.parametrize(("ratio", "lo", "hi", "seed"), [(1e6, 0.3, 3.0, 7), (1e2, 2.5, 3.1, 105)])
def test_the_root_is_the_one_continued_from_small_rotations(ratio, lo, hi, seed):
    # On very uneven spacing the C² equations have several roots close together; the
    # spline is the one followed continuously from the small-rotation limit (where the
    # equations are linear, one root). The second family holds the sequence (index 4) on
    # which damped Newton alone stalled at a local minimum of its merit (it then needed a
    # continuation and 127 steps).
    times, q = _family(6, ratio=ratio, lo=lo, hi=hi, seed=seed)
    s = splines.ParkRavani(times, lie.SO3(wxyz=jnp.asarray(q)))
    assert np.all(np.asarray(s.converged)) and np.asarray(s.num_steps).max() <= 9
    ref = _continued_root(times, q)
    w = np.asarray(s.knot_velocities)
    size = np.max(np.abs(ref), axis=(-2, -1), keepdims=True)
    np.testing.assert_array_less(np.max(np.abs(w - ref) / size, axis=(-2, -1)), 1e-8)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_largest_root_of_the_local_cubic(dtype):
    # σ³ − 2cσ² + σ = κ against numpy's companion-matrix roots, over one and three real
    # roots, κ from 1e-12 to 1e12 and c at ±1 and near the three-root boundary √3/2.
    rng = np.random.default_rng(0)
    c = np.concatenate([rng.uniform(-1, 1, 300), [1.0, -1.0, 0.0, 0.866, 0.867, 0.99]])
    kappa = np.concatenate([10 ** rng.uniform(-12, 12, 300), [1e-6, 0.5, 0.0, 0.38, 0.38, 0.02]])
    got = np.asarray(_pr._largest_root(jnp.asarray(c, dtype), jnp.asarray(kappa, dtype)))
    for ci, ki, gi in zip(c, kappa, got):
        roots = np.roots([1.0, -2.0 * ci, 1.0, -ki])
        real = roots[np.abs(roots.imag) <= 1e-6 * np.maximum(1.0, np.abs(roots))].real
        want = real.max()
        # Relative to the root plus a little absolute error (a root below 1/2 enters the
        # local solve only through 1 − 2cσ + σ²), or (near a double root, where it is ill
        # conditioned) the cubic's residual at it.
        rtol, atol = (2e-3, 1e-6) if dtype == np.float32 else (1e-9, 1e-14)
        close = abs(gi - want) <= rtol * want + atol
        flat = abs(gi * (gi * (gi - 2 * ci) + 1) - ki) <= 1e-5 * max(ki, 1e-30)
        assert close or (flat and abs(gi - want) <= 1e-2 * max(want, 1.0)), (ci, ki, gi, want)


def _row_roots(r, m, b):
    """Every real x with 4 J_r(r) x + m C(r, x) = b (numpy; x = u r̂ + v, the cubic in u
    from the split along r̂, its roots by numpy), largest u first."""
    th = np.linalg.norm(r)
    e = r / th
    a1, b1 = (1 - np.cos(th)) / th**2, (th - np.sin(th)) / th**3
    da = np.sin(th) / th**2 - 2 * (1 - np.cos(th)) / th**3
    db = (1 - np.cos(th)) / th**3 - 3 * (th - np.sin(th)) / th**4
    b_par = e @ b
    bp = b - b_par * e
    e1 = bp / np.linalg.norm(bp)
    e2 = np.cross(e, e1)
    big_b = np.linalg.norm(bp)
    j = (1 - b1 * th**2) - 1j * a1 * th  # J_r on the plane, i = r̂×
    c1 = -th * (db * th + b1 + 1j * da)  # C(r, u r̂ + v) = u c1 v + θ β |v|² r̂
    z0, z1, z2 = abs(4 * j) ** 2, 2 * m * (np.conj(4 * j) * c1).real, m**2 * abs(c1) ** 2
    poly = np.polymul([-4.0, b_par], [z2, z1, z0])
    poly[-1] -= m * b1 * th * big_b**2
    out = []
    for u in np.roots(poly):
        if abs(u.imag) <= 1e-9 * max(1.0, abs(u)):
            v = big_b / (4 * j + m * c1 * u.real)
            out.append(u.real * e + v.real * e1 + v.imag * e2)
    return sorted(out, key=lambda x: -(x @ e))


@pytest.mark.parametrize("ratio", [1.0, 1e4])
def test_local_solve_solves_each_row_for_its_own_key(ratio):
    # Each returned ω_k zeroes row k of F with the neighbours at their old values, and it
    # is the row's root of smallest axial part u among all real roots (a numpy enumeration
    # from the closed forms of J_r and C); rows 0 and N − 1 of clamped ends are the given
    # velocities.
    times, q = _family(1, n=12, lo=0.3, hi=3.0, ratio=ratio, seed=4)
    r = lie.quaternion.log_relative(jnp.asarray(q[0, :-1]), jnp.asarray(q[0, 1:]))
    h = jnp.diff(jnp.asarray(times[0]))
    rng = np.random.default_rng(1)
    scale = float(np.max(np.abs(np.asarray(r) / np.asarray(h)[:, None])))
    w = jnp.asarray(rng.normal(size=(12, 3)) * scale)
    sys = _pr._system(r, h, None)
    new = np.asarray(_pr._local_solve(w, sys))
    f_old = np.asarray(_pr._residual(w, sys))
    for k in range(12):
        mixed = np.asarray(w).copy()
        mixed[k] = new[k]
        row = np.asarray(_pr._residual(jnp.asarray(mixed), sys))[k]
        assert np.max(np.abs(row)) <= 1e-9 * max(1.0, np.max(np.abs(f_old))), k
        if k > 0:
            m = float(sys.w_end[k] * sys.h[k - 1])
            jr_inv = np.asarray(sys.jr_inv[k - 1])
            quad = m * np.asarray(
                lie.kinematics.jr_derivative_apply(r[k - 1], jnp.asarray(jr_inv @ np.asarray(w[k])))
            )
            b = 4 * np.asarray(w[k]) + quad - f_old[k]  # the neighbours' part of row k
            roots = _row_roots(np.asarray(r[k - 1]), m, b)
            np.testing.assert_allclose(jr_inv @ new[k], roots[-1], rtol=1e-7, atol=1e-9 * scale)
    ends = jnp.asarray(rng.normal(size=(2, 3)))
    clamped = np.asarray(_pr._local_solve(w, _pr._system(r, h, ends)))
    np.testing.assert_array_equal(clamped[[0, -1]], np.asarray(ends))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_keys_at_rest_converge(dtype):
    # Equal keys (a body at rest) and a run of repeated keys before a move: keys whose
    # velocity scale (‖ω‖ and the secant speeds around it) is 0. The stopping test once
    # divided 0 by 0 there and never stopped.
    rest = lie.SO3(wxyz=jnp.asarray(np.tile([1.0, 0.0, 0.0, 0.0], (5, 1)), dtype))
    s = splines.ParkRavani(np.arange(5.0), rest)
    assert bool(s.converged) and int(s.num_steps) == 1
    np.testing.assert_array_equal(np.asarray(s.knot_velocities), 0.0)
    clamped = splines.ParkRavani(np.arange(5.0), rest, end_velocities=(np.zeros(3), np.zeros(3)))
    assert bool(clamped.converged)
    steps = jnp.asarray([[0.0, 0.0, 0.0]] * 3 + [[0.5, 0.2, 3.0]], dtype)
    keys = lie.SO3.exp(jnp.cumsum(steps, axis=0))
    times = np.asarray([0.0, 1e-3, 1.0, 10.0])
    s = splines.ParkRavani(times, keys)
    assert bool(s.converged) and int(s.num_steps) <= 4
    np.testing.assert_array_less(
        qdist(s.evaluate(times).wxyz, keys.wxyz).max(), 1e-10 if dtype == np.float64 else 1e-5
    )


def test_sweeps_that_do_not_help_are_turned_off():
    # float32, small steps, clamped ends: on three of these sequences a row next to the
    # clamped start has its root on this spline at a root of its cubic other than the
    # largest, so every local sweep moved it away again (about 100 steps before the solve
    # escaped). Two sweeps in a row that do not halve the update turn them off.
    times, q = _family(6, n=40, lo=0.0445, hi=0.3018, ratio=33.34, seed=545550480)
    ends = (np.asarray([0.76, 8.07, -7.05]), np.asarray([2.58, 2.22, -3.18]))
    keys = lie.SO3(wxyz=jnp.asarray(q, np.float32))
    s = splines.ParkRavani(times.astype(np.float32), keys, end_velocities=ends)
    assert np.all(np.asarray(s.converged)) and np.asarray(s.num_steps).max() <= 8


@pytest.mark.parametrize("angle", [3.1, np.pi - 1e-6])
def test_steps_close_to_pi(angle):
    times, q = _family(1, n=12, lo=angle, hi=angle, seed=5)
    s = splines.ParkRavani(times[0], lie.SO3(wxyz=jnp.asarray(q[0])))
    assert bool(s.converged) and int(s.num_steps) <= 8
    assert qdist(s.evaluate(times[0]).wxyz, q[0]).max() <= 1e-9


@pytest.mark.parametrize("n", [40, 400])
def test_scipy_rotation_spline_to_1e10(n):
    # 40 keys: one block Thomas elimination; 400: the partitioned block solve, whose
    # separator system is partitioned again.
    times, q = _family(1, n=n, lo=0.1, hi=1.0, ratio=3.0, seed=8)
    times, q = times[0], q[0]
    keys = lie.SO3(wxyz=jnp.asarray(q))
    s = splines.ParkRavani(times, keys, end_velocities="scipy")
    ref = RotationSpline(times, Rotation.from_quat(np.roll(q, -1, axis=-1)))
    t = np.linspace(times[0], times[-1], 301)
    assert qdist(s.evaluate(t).wxyz, np.roll(ref(t).as_quat(), 1, axis=-1)).max() <= 1e-10
    np.testing.assert_allclose(s.angular_velocity(t), ref(t, 1), atol=1e-10)
    np.testing.assert_allclose(s.angular_acceleration(t), ref(t, 2), atol=1e-10)


def test_not_converging_names_a_key():
    times, q = _family(1, n=12, seed=2)
    keys = lie.SO3(wxyz=jnp.asarray(q[0]))
    with pytest.raises(ValueError, match=r"did not converge.*rotations\[\d+\]"):
        splines.ParkRavani(times[0], keys, max_steps=1)
    # Under jit nothing can raise: that sequence is NaN and `converged` says so.
    s = jax.jit(lambda t, w: splines.ParkRavani(t, lie.SO3(wxyz=w), max_steps=1))(times[0], q[0])
    assert not bool(s.converged)
    assert np.all(np.isnan(np.asarray(s.evaluate(times[0][:3]).wxyz)))


def test_non_finite_key_is_named():
    q = np.array(lie.SO3.exp(jnp.asarray(np.random.default_rng(0).normal(size=(6, 3)))).wxyz)
    q[4, 2] = np.nan
    with pytest.raises(ValueError, match=r"rotations\[4\]"):
        splines.ParkRavani(np.arange(6.0), lie.SO3(wxyz=jnp.asarray(q)))


def test_gradient_wrt_keys_is_finite_and_matches_differences():
    times, q = _family(1, n=10, lo=0.5, hi=2.5, ratio=10.0, seed=11)
    times, keys = times[0], lie.SO3(wxyz=jnp.asarray(q[0]))
    t = jnp.asarray(np.linspace(times[0], times[-1], 7))

    def loss(x):
        s = splines.ParkRavani(times, keys @ lie.SO3.exp(x))
        return jnp.sum(s.angular_velocity(t) ** 2) + jnp.sum(s.evaluate(t).wxyz[..., 1])

    f = jax.jit(jax.value_and_grad(loss))
    x = jnp.asarray(np.random.default_rng(2).normal(size=(10, 3)) * 1e-3)
    g = np.asarray(f(x)[1])
    assert np.all(np.isfinite(g))
    v = np.random.default_rng(3).normal(size=x.shape)
    fd = (f(x + 1e-6 * v)[0] - f(x - 1e-6 * v)[0]) / 2e-6
    np.testing.assert_allclose(np.sum(g * v), fd, rtol=1e-6)


def test_recursive_warns_past_its_bound():
    times, q = _family(1, n=30, lo=0.2, hi=0.6, seed=4)
    keys = lie.SO3(wxyz=jnp.asarray(q[0]))
    with pytest.warns(RuntimeWarning, match="recursion"):
        splines.ParkRavani(times[0], keys, method="recursive")
    # A handful of keys stays within the bound: no warning (warnings are errors here).
    splines.ParkRavani(times[0][:4], lie.SO3(wxyz=keys.wxyz[:4]), method="recursive")
