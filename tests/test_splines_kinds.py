"""What is particular to each spline kind: independent references (scipy's RotationSpline,
CubicSpline and BSpline), the recursion's instability, SE(3) B-splines, q / −q keys and bad
input. The contract every kind shares is in test_splines_contract.py, which runs on the
same xdist worker: the float64 evaluations (`spline_everything_at`) are its compiled
programs."""

import itertools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from scipy.interpolate import BSpline, CubicSpline
from scipy.spatial.transform import Rotation, RotationSpline
from scipy.spatial.transform import Slerp as ScipySlerp
from spline_kinds import SPLINE_KINDS, qdist, spline_everything_at, spline_keys

import lie
import splines

pytestmark = pytest.mark.xdist_group("splines")

KINDS = {k.name: k for k in SPLINE_KINDS}
TIMES, KEYS = spline_keys(7)
rng = np.random.default_rng(1)
# Interior times, the key times, and 1e-7 either side of the interior keys (continuity).
Q = np.concatenate([rng.uniform(TIMES[0], TIMES[-1], 12), TIMES, TIMES[1:-1] + 1e-7])


def _scipy_spline(times, keys):
    return RotationSpline(times, Rotation.from_quat(np.asarray(keys.as_xyzw())))


def _values(spline, t=Q):
    """Rotation, ω and ω̇ (numpy) at times t."""
    q, _, w, dw = spline_everything_at(spline, t)
    return q, w, dw


# ---------------------------------------------------------------------------------------
# Park–Ravani.


def test_park_ravani_clamped_is_scipy_rotation_spline():
    s = KINDS["park_ravani_clamped"].build(TIMES, KEYS)
    q, w, dw = _values(s)
    ref = _scipy_spline(TIMES, KEYS)
    assert qdist(q, np.roll(ref(Q).as_quat(), 1, axis=-1)).max() <= 1e-9
    np.testing.assert_allclose(w, ref(Q, 1), atol=1e-8)
    np.testing.assert_allclose(dw, ref(Q, 2), atol=1e-8)
    r0 = (KEYS[0].inverse() @ KEYS[1]).log() / (TIMES[1] - TIMES[0])
    np.testing.assert_allclose(s.knot_velocities[0], r0, atol=1e-12)


def test_park_ravani_single_axis_is_natural_cubic_spline():
    angles = np.asarray([0.0, 0.4, 1.1, 0.9, 2.0, 2.2, 1.5])
    axis = np.asarray([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    s = splines.ParkRavani(TIMES, lie.SO3.exp(jnp.asarray(angles[:, None] * axis)))
    _, w, dw = _values(s)
    ref = CubicSpline(TIMES, angles, bc_type="natural")
    np.testing.assert_allclose(w, ref(Q, 1)[:, None] * axis, atol=1e-9)
    np.testing.assert_allclose(dw, ref(Q, 2)[:, None] * axis, atol=1e-9)


def test_recursive_from_global_state_reproduces_global():
    q_rec, w_rec, dw_rec = _values(KINDS["park_ravani_recursive"].build(TIMES, KEYS))
    q_glo, w_glo, dw_glo = _values(splines.ParkRavani(TIMES, KEYS))
    assert qdist(q_rec, q_glo).max() <= 1e-7
    np.testing.assert_allclose(w_rec, w_glo, atol=1e-6)
    np.testing.assert_allclose(dw_rec, dw_glo, atol=1e-5)


def test_recursive_grows_global_stays_bounded():
    n = 400
    r = np.random.default_rng(3)
    # Tiny steps keep the recursion linear long enough to read off its growth factor.
    tiny = lie.SO3.exp(jnp.asarray(np.cumsum(r.normal(size=(n, 3)) * 1e-9, axis=0)))
    with pytest.warns(RuntimeWarning, match="recursion"):
        rec = splines.ParkRavani(np.arange(n, dtype=np.float64), tiny, method="recursive")
    a = np.linalg.norm(np.asarray(rec.a[:12]), axis=-1)
    growth = (a[11] / a[5]) ** (1 / 6)
    assert abs(growth - (2 + np.sqrt(3))) < 0.05
    # Realistic keys: the recursion explodes, the global spline stays within a small
    # factor of scipy's RotationSpline (same C² cubic family, clamped ends).
    times = np.cumsum(r.uniform(0.8, 1.2, n))
    keys = lie.SO3.exp(jnp.asarray(np.cumsum(r.normal(size=(n, 3)) * 0.3, axis=0)))
    with pytest.warns(RuntimeWarning, match="recursion"):
        rec = splines.ParkRavani(times, keys, method="recursive")
    glo = splines.ParkRavani(times, keys)
    t = np.linspace(times[0], times[-1], 4000)
    peak = np.linalg.norm(np.asarray(glo.angular_acceleration(t)), axis=-1)
    peak_ref = np.linalg.norm(_scipy_spline(times, keys)(t, 2), axis=-1).max()
    assert peak.max() <= 2.0 * peak_ref
    a_rec = np.abs(np.asarray(rec.a))
    assert not np.all(np.isfinite(a_rec)) or a_rec.max() > 1e100
    assert np.all(np.isfinite(np.asarray(glo.a)))


def test_extrapolated_end_cubic():
    s = splines.ParkRavani(TIMES, KEYS, extrapolate="extrapolate")
    h = TIMES[-1] - TIMES[-2]
    # t_N + 0.3 is the last cubic at τ = 1 + 0.3/h: R_{N−2} exp(p(τ)).
    tau = 1.0 + 0.3 / h
    p = ((s.a[-1] * tau + s.b[-1]) * tau + s.c[-1]) * tau
    ref = (KEYS[-2] @ lie.SO3.exp(p)).wxyz
    assert qdist(s.evaluate(TIMES[-1] + 0.3).wxyz, ref) <= 1e-12


# ---------------------------------------------------------------------------------------
# Cumulative B-spline.


def _bspline(se3=False, dtype=np.float64, **kw):
    r = np.random.default_rng(7)
    rot = lie.SO3.exp(jnp.asarray(np.cumsum(r.normal(size=(8, 3)) * 0.5, axis=0), dtype))
    if se3:
        rot = lie.SE3(rot, jnp.asarray(r.normal(size=(8, 3)), dtype))
    return splines.CumulativeBSpline(rot, 0.3, 0.7, **kw)


def _bspline_times(b):
    lo, hi = (float(x) for x in b.time_range)
    return np.linspace(lo, hi, 17)


KNOTS = 0.3 + (np.arange(8 + 4) - 3) * 0.7  # scipy's knot vector for the same spline


def test_bspline_single_axis_matches_scipy_bspline():
    angles = np.asarray([0.0, 0.5, 0.2, 1.3, 1.0, 2.1, 2.0, 2.9])
    axis = np.asarray([0.0, 0.6, 0.8])
    b = splines.CumulativeBSpline(lie.SO3.exp(jnp.asarray(angles[:, None] * axis)), 0.3, 0.7)
    assert b.n_control == 8 and (float(b.t0), float(b.dt)) == (0.3, 0.7)
    ref = BSpline(KNOTS, angles, 3)
    t = _bspline_times(b)
    q, w, dw = _values(b, t)
    np.testing.assert_allclose(w, ref(t, 1)[:, None] * axis, atol=1e-10)
    np.testing.assert_allclose(dw, ref(t, 2)[:, None] * axis, atol=1e-10)
    q_ref = np.asarray(lie.SO3.exp(jnp.asarray(ref(t)[:, None] * axis)).wxyz)
    assert qdist(q, q_ref).max() <= 1e-12


@jax.jit
def _se3(spline, so3, t):
    out = spline.evaluate(t)
    return (
        out.rotation.wxyz,
        out.translation,
        spline.linear_velocity(t),
        spline.linear_acceleration(t),
        so3.evaluate(t).wxyz,
    )


def test_bspline_se3():
    b = _bspline(se3=True)
    assert b.is_se3 and b.value_type is lie.SE3
    rot_only = splines.CumulativeBSpline(b.control.rotation, 0.3, 0.7)
    t = _bspline_times(b)
    q, p, v, acc, q_rot = (np.asarray(x) for x in _se3(b, rot_only, jnp.asarray(t)))
    assert qdist(q, q_rot).max() <= 1e-13
    ref = BSpline(KNOTS, np.asarray(b.control.translation), 3)
    np.testing.assert_allclose(p, ref(t), atol=1e-12)
    np.testing.assert_allclose(v, ref(t, 1), atol=1e-11)
    np.testing.assert_allclose(acc, ref(t, 2), atol=1e-10)
    with pytest.raises(ValueError, match="SE3"):
        rot_only.linear_velocity(0.5)


def test_bspline_extrapolates_its_end_blends_smoothly():
    b = _bspline(extrapolate="extrapolate")
    lo, hi = (float(x) for x in b.time_range)
    eps = 1e-7
    t = np.concatenate([[lo - eps, lo + eps, hi - eps, hi + eps], _bspline_times(b)[4:]])
    _, w, dw = _values(b, t)
    assert np.abs(w[0] - w[1]).max() < 1e-5 and np.abs(w[2] - w[3]).max() < 1e-5
    assert np.abs(dw[0] - dw[1]).max() < 1e-5 and np.abs(dw[2] - dw[3]).max() < 1e-5


def test_bspline_with_traced_grid():
    # As fit_bspline uses it: control points, t0 and dt traced inside one jitted function.
    b = _bspline()

    @jax.jit
    def f(q, t0, dt, t):
        s = splines.CumulativeBSpline(lie.SO3(wxyz=q), t0, dt)
        lo, hi = s.time_range
        return s.evaluate(t).wxyz, s.angular_acceleration(t), lo, hi

    t = _bspline_times(b)
    q, dw, lo, hi = f(b.control.wxyz, 0.3, 0.7, jnp.asarray(t))
    ref_q, _, ref_dw = _values(b, t)
    assert qdist(q, ref_q).max() <= 1e-14
    np.testing.assert_allclose(dw, ref_dw, atol=1e-12)
    np.testing.assert_allclose([lo, hi], [0.3, 0.3 + 5 * 0.7], atol=1e-15)


# ---------------------------------------------------------------------------------------
# Keys as q or −q, repeated keys; pytree; bad input.


# ---------------------------------------------------------------------------------------
# Shoemake's Bézier spline.


def test_bezier_is_shoemakes_construction():
    """Control points by Double/Bisect and the curve by de Casteljau, both with scipy."""
    s = splines.BezierSpline(TIMES, KEYS)
    r = Rotation.from_quat(np.asarray(KEYS.as_xyzw()))

    def slerp(p, q, u):
        return p * Rotation.from_rotvec(u * (p.inv() * q).as_rotvec())

    def double(p, q):
        return q * p.inv() * q

    n = len(r)
    bisect = {k: slerp(double(r[k - 1], r[k]), r[k + 1], 0.5) for k in range(1, n - 1)}
    a = [slerp(r[0], r[1], 1 / 3)] + [slerp(r[k], bisect[k], 1 / 3) for k in range(1, n - 1)]
    b = [slerp(r[k], double(bisect[k], r[k]), 1 / 3) for k in range(1, n - 1)]
    b.append(slerp(r[n - 1], r[n - 2], 1 / 3))
    ctrl = [[r[i], a[i], b[i], r[i + 1]] for i in range(n - 1)]
    ref = np.stack([[np.roll(c.as_quat(), 1) for c in seg] for seg in ctrl])
    assert qdist(np.asarray(s.control.wxyz), ref).max() <= 1e-12
    i = np.clip(np.searchsorted(TIMES, Q, side="right") - 1, 0, n - 2)
    tau = (Q - TIMES[i]) / (TIMES[i + 1] - TIMES[i])
    expected = []
    for k, u in zip(i, tau, strict=True):
        pts = ctrl[k]
        while len(pts) > 1:
            pts = [slerp(p, q, u) for p, q in itertools.pairwise(pts)]
        expected.append(np.roll(pts[0].as_quat(), 1))
    assert qdist(_values(s)[0], np.stack(expected)).max() <= 1e-12


# ---------------------------------------------------------------------------------------
# Slerp (piecewise geodesic).


def test_slerp_is_scipy_slerp():
    s = splines.Slerp(TIMES, KEYS)
    q = _values(s)[0]
    ref = ScipySlerp(TIMES, Rotation.from_quat(np.asarray(KEYS.as_xyzw())))(Q)
    assert qdist(q, np.roll(ref.as_quat(), 1, axis=-1)).max() <= 1e-12
    np.testing.assert_array_equal(np.asarray(s(Q[:3]).wxyz), np.asarray(s.evaluate(Q[:3]).wxyz))


@jax.jit
def _se3_rates(spline, t):
    """Rotation, translation and its first two derivatives (autodiff), analytic rates."""

    def trans(tt):
        return spline.evaluate(tt).translation

    def velocity(tt):
        return jax.jvp(trans, (tt,), (jnp.ones_like(tt),))[1]

    p, dp = jax.jvp(trans, (t,), (jnp.ones_like(t),))
    ddp = jax.jvp(velocity, (t,), (jnp.ones_like(t),))[1]
    e = spline.evaluate(t)
    return e.rotation.wxyz, p, dp, ddp, spline.linear_velocity(t), spline.linear_acceleration(t)


def test_slerp_se3_is_the_screw_motion_between_poses():
    rot = np.asarray(KEYS.wxyz)
    p = np.cumsum(np.random.default_rng(2).normal(size=(len(TIMES), 3)), axis=0)
    poses = lie.SE3(lie.SO3(wxyz=jnp.asarray(rot)), jnp.asarray(p))
    s = splines.Slerp(TIMES, poses)
    assert s.value_type is lie.SE3
    q, trans, dp, ddp, v, acc = (np.asarray(x) for x in _se3_rates(s, jnp.asarray(Q)))
    # Independent reference: T_i expm(τ logm(T_i⁻¹ T_{i+1})) on 4 × 4 matrices.
    m = np.asarray(poses.as_matrix())
    i = np.clip(np.searchsorted(TIMES, Q, side="right") - 1, 0, len(TIMES) - 2)
    tau = (Q - TIMES[i]) / (TIMES[i + 1] - TIMES[i])
    want = np.stack(
        [
            m[k] @ scipy.linalg.expm(u * np.real(scipy.linalg.logm(np.linalg.inv(m[k]) @ m[k + 1])))
            for k, u in zip(i, tau, strict=True)
        ]
    )
    np.testing.assert_allclose(trans, want[:, :3, 3], atol=1e-9)
    got_r = np.asarray(lie.SO3(wxyz=jnp.asarray(q)).as_matrix())
    np.testing.assert_allclose(got_r, want[:, :3, :3], atol=1e-9)
    # Analytic linear rates against autodiff of the translation (inside the segments).
    inner = slice(0, 12)
    np.testing.assert_allclose(v[inner], dp[inner], atol=1e-10)
    np.testing.assert_allclose(acc[inner], ddp[inner], atol=1e-9)


@pytest.mark.parametrize("kind", [k for k in SPLINE_KINDS if k.interpolating], ids=repr)
def test_sign_flipped_and_duplicate_keys(kind):
    base = spline_everything_at(kind.build(TIMES, KEYS), Q)
    flipped = kind.build(TIMES, lie.SO3(wxyz=-KEYS.wxyz))
    q = spline_everything_at(flipped, Q)[0]
    assert qdist(q, base[0]).max() <= 1e-12
    # A key repeated as −q at the next time: a standstill segment, still finite and exact.
    dup = np.asarray(KEYS.wxyz).copy()
    dup[3] = -dup[2]
    out = spline_everything_at(kind.build(TIMES, lie.SO3(wxyz=dup)), Q)
    assert all(np.all(np.isfinite(x)) for x in out)
    assert qdist(out[0][12:19], dup).max() <= 1e-10


def test_pytree_and_immutability():
    s = splines.Squad(1.3e9 + TIMES, KEYS)
    leaves, treedef = jax.tree_util.tree_flatten(s)
    assert all(isinstance(x, jax.Array) for x in leaves)  # t_ref is not a leaf
    again = jax.tree_util.tree_unflatten(treedef, leaves)
    assert type(again) is splines.Squad and again.t_ref == s.t_ref == 1.3e9 + TIMES[0]
    np.testing.assert_array_equal(again.times, s.times)
    assert isinstance(s, splines.AbstractSpline) and isinstance(s, eqx.Module)
    with pytest.raises(AttributeError):
        s.keys = None  # type: ignore[misc]
    # Bound methods are hashable (by the spline's identity), so jax.jit(s.evaluate) works.
    assert hash(s.evaluate) == hash(s.evaluate) and hash(s) == hash(s) != hash(again)


def test_bad_input():
    with pytest.raises(ValueError, match="at least 2 keys"):
        splines.Squad([0.0], KEYS[:1])
    with pytest.raises(ValueError, match=r"strictly increasing: times\[0\]"):
        splines.ParkRavani(TIMES[::-1].copy(), KEYS)
    with pytest.raises(ValueError, match=r"times\[2\] = 1.0 and times\[3\] = 1.0"):
        splines.Squad(np.asarray([0.0, 0.5, 1.0, 1.0, 2.0, 3.0, 4.0]), KEYS)
    with pytest.raises(ValueError, match=r"finite: times\[1\] = nan"):
        splines.Squad(np.asarray([0.0, np.nan, 1.0, 1.5, 2.0, 3.0, 4.0]), KEYS)
    with pytest.raises(ValueError, match="mismatched lengths"):
        splines.BezierSpline(TIMES[:-1], KEYS)
    with pytest.raises(ValueError, match="method"):
        splines.ParkRavani(TIMES, KEYS, method="spline")
    with pytest.raises(ValueError, match="recursive"):
        splines.ParkRavani(TIMES, KEYS, initial_velocity=np.zeros(3))
    with pytest.raises(ValueError, match="end_velocities"):
        splines.ParkRavani(TIMES, KEYS, end_velocities=(np.zeros(3), np.zeros(4)))
    with pytest.raises(ValueError, match="4 keys"):
        splines.CumulativeBSpline(KEYS[:3], 0.0, 1.0)
    with pytest.raises(ValueError, match="positive"):
        splines.CumulativeBSpline(KEYS, 0.0, -1.0)
    with pytest.raises(ValueError, match=r"`t0` must have shape"):
        splines.CumulativeBSpline(KEYS, np.zeros(2), 1.0)
    with pytest.raises(ValueError, match=r"lie\.SO3"):
        splines.Squad(TIMES, np.asarray(KEYS.wxyz))
    with pytest.raises(ValueError, match="batch shape"):
        splines.Squad(TIMES, KEYS[0])
    with pytest.raises(ValueError, match="`t` must be real"):
        splines.Squad(TIMES, KEYS).evaluate(np.asarray([1j]))
