"""The spline contract, checked for every spline kind (tests/spline_kinds.py: SPLINE_KINDS).

Values and rates (analytic vs jax.jvp of `evaluate` and vs finite differences), passing
through the keys, continuity at the knots, float32 and float64, the extrapolation policies
and the time range, batched keys and times, splines built inside `vmap`, gradients with
respect to the keys and the key times, and epoch-scale times in float32.

Each check compiles one program per kind (the spline is a pytree argument), and results
are shared between tests through module-level caches. The float64 evaluation
(`spline_everything_at`) is the same compiled program as in test_splines_kinds.py: both
modules run on one xdist worker.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from spline_kinds import (
    SPLINE_KINDS,
    body_rate_np,
    qdist,
    relative_rotvec_np,
    spline_everything_at,
    spline_keys,
    spline_values,
)

import lie
import splines

pytestmark = pytest.mark.xdist_group("splines")

EPOCH = 1.3e9  # seconds: epoch-scale times
EPS = 1e-7  # half-width of the knot neighbourhoods for the continuity checks
H = 1e-4  # finite-difference step
N_KEYS = 7


def _times_keys(kind, dtype=np.float64, **kw):
    return spline_keys(N_KEYS, dtype=dtype, uniform=kind.uniform_times, **kw)


def _knots(kind, times):
    """The interior knots: the interior key times, or the B-spline's interior knots."""
    if kind.name == "bspline":
        dt = (times[-1] - times[0]) / (N_KEYS - 3)
        return times[0] + dt * np.arange(1, N_KEYS - 3)
    return times[1:-1]


class Query:
    """Evaluation times of one kind and the slices that pick each group out."""

    def __init__(self, kind, times):
        rng = np.random.default_rng(1)
        knots = _knots(kind, times)
        inner = rng.uniform(times[0] + 2 * H, times[-1] - 2 * H, 12)
        groups = {
            "keys": times,
            "left": knots - EPS,
            "right": knots + EPS,
            "inner": inner,
            "plus": inner + H,
            "minus": inner - H,
            "ends": times[[0, -1]],
            "outside": np.asarray([times[0] - 0.3, times[-1] + 0.3]),
        }
        self.slices, start = {}, 0
        for name, x in groups.items():
            self.slices[name] = slice(start, start + len(x))
            start += len(x)
        self.t = np.concatenate(list(groups.values()))

    def __getitem__(self, name):
        return self.slices[name]


_CACHE = {}


def _results(kind):
    """(times, keys, spline, query, [q, q̇, ω, ω̇]) of a kind in float64."""
    if kind.name not in _CACHE:
        times, keys = _times_keys(kind)
        s = kind.build(times, keys)
        query = Query(kind, times)
        out = spline_everything_at(s, query.t)
        _CACHE[kind.name] = (times, keys, s, query, out)
    return _CACHE[kind.name]


@pytest.fixture(params=SPLINE_KINDS, ids=lambda k: k.name)
def kind(request):
    return request.param


@pytest.fixture(params=[k for k in SPLINE_KINDS if k.variant_of is None], ids=lambda k: k.name)
def kernel_kind(request):
    """The kinds with their own evaluation kernel (variants differ only in construction)."""
    return request.param


# ---------------------------------------------------------------------------------------
# Values and rates.


def test_passes_through_its_keys(kind):
    _, keys, _, query, (q, *_) = _results(kind)
    assert q.dtype == np.float64 and q.shape == (len(query.t), 4)
    if kind.interpolating:
        assert qdist(q[query["keys"]], keys.wxyz).max() <= 1e-10
    else:
        # An approximating spline: not trivially equal to its control points.
        assert qdist(q[query["keys"]][1:-1], keys.wxyz[1:-1]).min() > 1e-3
    inside = q[: query["ends"].stop]
    assert np.all(inside[:, 0] >= 0)  # canonical sign
    np.testing.assert_allclose(np.linalg.norm(inside, axis=-1), 1.0, atol=1e-12)


def test_continuity_at_the_knots(kind):
    _, _, _, query, (q, _, w, dw) = _results(kind)
    left, right = query["left"], query["right"]
    assert qdist(q[left], q[right]).max() <= 1e-5
    jump_w = np.abs(w[left] - w[right]).max()
    jump_dw = np.abs(dw[left] - dw[right]).max()
    # The checks can fail: Shoemake's Bézier spline ignores the (non-uniform) times, so ω
    # jumps (as for piecewise slerp); squad is only C¹, so ω̇ jumps.
    assert (jump_w <= 1e-5) == (kind.continuity >= 1), jump_w
    assert (jump_dw <= 1e-5) == kind.acceleration_continuous, jump_dw


def test_rates_match_autodiff_and_finite_differences(kind):
    _, _, _, query, (q, qd, w, dw) = _results(kind)
    inside = slice(0, query["ends"].stop)
    # ω against a jvp of `evaluate`: ω = 2 vec(q* q̇).
    np.testing.assert_allclose(w[inside], body_rate_np(q, qd)[inside], atol=1e-10)
    # Central differences (independent of autodiff): the body rate at t is
    # log(R(t − h)⁻¹ R(t + h)) / 2h and ω̇ is the difference quotient of ω, both O(h²).
    plus, minus, inner = query["plus"], query["minus"], query["inner"]
    fd_w = relative_rotvec_np(q[minus], q[plus]) / (2 * H)
    np.testing.assert_allclose(w[inner], fd_w, atol=1e-6)
    np.testing.assert_allclose(dw[inner], (w[plus] - w[minus]) / (2 * H), atol=1e-6)


def test_float32_matches_float64(kind):
    """float32 keys with epoch-scale key times (1.3e9 s): values and rates to float32
    precision, evaluated under jit at float64 epoch times (reduced to offsets in float64)."""
    times, keys, _, query, out64 = _results(kind)
    s32 = kind.build(EPOCH + times, lie.SO3(wxyz=keys.wxyz.astype(jnp.float32)))
    assert s32.dtype == jnp.float32
    assert s32.t_ref == EPOCH + times[0] and isinstance(s32.t_ref, float)
    # The keys, the ends (inside the range) and interior points.
    pick = np.r_[query["keys"], query["ends"], query["inner"]]
    out32 = [np.asarray(x) for x in spline_values(s32, jnp.asarray(EPOCH + query.t[pick]))]
    assert all(x.dtype == np.float32 for x in out32)
    q64, w64, dw64 = out64[0][pick], out64[2][pick], out64[3][pick]
    tol = kind.float32_tol
    assert qdist(out32[0], q64).max() <= tol
    np.testing.assert_allclose(out32[1], w64, atol=10 * tol * (1.0 + np.abs(w64).max()))
    np.testing.assert_allclose(out32[2], dw64, atol=100 * tol * (1.0 + np.abs(dw64).max()))


# ---------------------------------------------------------------------------------------
# The time range and the extrapolation policies.


def test_outside_the_range_is_nan_by_default(kind):
    times, _, s, query, (q, _, w, dw) = _results(kind)
    lo, hi = s.time_range
    assert (float(lo), float(hi)) == (times[0], times[-1])
    ends, out = query["ends"], query["outside"]
    assert np.all(np.isfinite(q[ends])) and np.all(np.isfinite(w[ends]))  # ends inside
    assert np.all(np.isnan(q[out])) and np.all(np.isnan(w[out])) and np.all(np.isnan(dw[out]))
    assert s.extrapolate == "nan"


@jax.jit
def _policies(clamp, extra, t):
    return (
        clamp.evaluate(t).wxyz,
        clamp.angular_velocity(t),
        extra.evaluate(t).wxyz,
        extra.angular_velocity(t),
    )


def test_clamp_and_extrapolate(kernel_kind):
    kind = kernel_kind
    times, keys, _, _, _ = _results(kind)
    clamp = kind.build(times, keys, extrapolate="clamp")
    extra = kind.build(times, keys, extrapolate="extrapolate")
    lo, hi = times[0], times[-1]
    t = np.asarray([lo - 0.3, lo - EPS, lo, lo + EPS, hi - EPS, hi, hi + EPS, hi + 0.3, hi + 100])
    qc, wc, qe, we = (np.asarray(x) for x in _policies(clamp, extra, jnp.asarray(t)))
    # Clamp: the end pose, standing still.
    assert qdist(qc[[0, 1]], qc[2]).max() <= 1e-15 and qdist(qc[[6, 7, 8]], qc[5]).max() <= 1e-15
    assert np.all(wc[[0, 1, 6, 7, 8]] == 0.0) and np.all(np.abs(wc[[2, 5]]) > 0)
    # Extrapolate: the end segments continue smoothly, unit quaternions far out.
    assert np.all(np.isfinite(qe)) and qdist(qe[0], qe[2]) > 1e-3
    assert np.abs(we[1] - we[3]).max() < 1e-5 and np.abs(we[4] - we[6]).max() < 1e-5
    np.testing.assert_allclose(np.linalg.norm(qe, axis=-1), 1.0, atol=1e-12)
    # Inside the range all policies agree (two compiled programs: to rounding).
    np.testing.assert_allclose(qc[2:6], qe[2:6], rtol=0, atol=8 * np.finfo(np.float64).eps)
    with pytest.raises(ValueError, match="extrapolate"):
        kind.build(times, keys, extrapolate="linear")


# ---------------------------------------------------------------------------------------
# Batches and vmap.

BATCH = (2, 3)


@jax.jit
def _batched(spline, t):
    return spline.evaluate(t).wxyz, spline.angular_velocity(t)


@pytest.mark.parametrize("shared", [True, False], ids=["shared-times", "per-element-times"])
def test_batched_keys_and_times(kind, shared):
    times, keys = _times_keys(kind, batch=BATCH, seed=3)
    times = times[0, 0] if shared else times
    s = kind.build(times, keys)
    assert s.batch_shape == BATCH
    tb = np.broadcast_to(times, (*BATCH, N_KEYS))
    # Times (*batch, T), elementwise, inside every element's range.
    lo, hi = tb[..., 0].max(), tb[..., -1].min()
    t = lo + (hi - lo) * np.random.default_rng(4).uniform(size=(*BATCH, 5))
    q, w = (np.asarray(x) for x in _batched(s, jnp.asarray(t)))
    assert q.shape == (*BATCH, 5, 4) and w.shape == (*BATCH, 5, 3)
    for i in np.ndindex(BATCH):
        ref_q, _, ref_w, _ = spline_everything_at(kind.build(tb[i], keys[i]), t[i])
        assert qdist(q[i], ref_q).max() <= 1e-12
        np.testing.assert_allclose(w[i], ref_w, atol=1e-11)


def test_time_shapes_broadcast_against_the_batch():
    kind = SPLINE_KINDS[0]
    times, keys = _times_keys(kind, batch=BATCH, seed=3)
    s = kind.build(times[0, 0], keys)
    t = np.linspace(1.0, 2.0, 5)
    out = s.evaluate(np.stack([t, t + 0.5, t + 1.0]))  # (3, T) against the batch (2, 3)
    assert out.batch_shape == (*BATCH, 5)
    for j in range(3):
        np.testing.assert_array_equal(out.wxyz[:, j], s.evaluate(t + 0.5 * j).wxyz[:, j])
    assert s.evaluate(1.5).batch_shape == BATCH
    assert s.angular_velocity(1.5).shape == (*BATCH, 3)
    with pytest.raises(ValueError, match="broadcast"):
        s.evaluate(np.zeros((4, 5)))
    # An unbatched spline: the leading axes of t are the output's.
    one = kind.build(times[0, 0], keys[0, 0])
    assert one.evaluate(np.zeros((2, 4, 5)) + 1.0).batch_shape == (2, 4, 5)
    assert one.evaluate(1.0).batch_shape == ()


def test_built_inside_vmap(kind):
    times, keys = _times_keys(kind, batch=BATCH, seed=3)

    def build(t, q):
        return kind.build(t, lie.SO3(wxyz=q))

    built = jax.vmap(jax.vmap(build))(jnp.asarray(times), keys.wxyz)
    assert type(built) is type(_results(kind)[2]) and built.batch_shape == BATCH
    direct = kind.build(times, keys)
    lo, hi = times[..., 0].max(), times[..., -1].min()
    t = jnp.asarray(lo + (hi - lo) * np.random.default_rng(4).uniform(size=(*BATCH, 5)))
    # The same compiled program as the per-element batch (t_ref = 0 for both).
    q, w = (np.asarray(x) for x in _batched(built, t))
    q_ref, w_ref = (np.asarray(x) for x in _batched(direct, t))
    assert qdist(q, q_ref).max() <= 1e-12
    np.testing.assert_allclose(w, w_ref, atol=1e-11)


# ---------------------------------------------------------------------------------------
# Gradients.


@pytest.mark.parametrize(
    "kind", [k for k in SPLINE_KINDS if k.name != "park_ravani_clamped"], ids=lambda k: k.name
)
def test_gradients_wrt_keys_and_times(kind):
    times, keys, _, _, _ = _results(kind)
    target = jnp.asarray([[0.8, -0.3, 0.4], [0.1, 0.9, 0.2], [-0.5, 0.2, 0.7]])
    t_eval = jnp.asarray(np.linspace(times[0] + 0.2, times[-1] - 0.2, 5))
    n = N_KEYS

    def loss(x):
        # Right perturbations of the keys, a shift of each key time and of the evaluation
        # times; the spline is built inside the traced function (t_ref = 0).
        k = keys @ lie.SO3.exp(x[: 3 * n].reshape(n, 3))
        s = kind.cheap_build(jnp.asarray(times) + x[3 * n : 4 * n], k)
        m = s.evaluate(t_eval + x[-1]).as_matrix()
        return jnp.sum((m - jnp.broadcast_to(target, m.shape)) ** 2)

    f = jax.jit(jax.value_and_grad(loss))
    x = np.random.default_rng(6).normal(size=4 * n + 1) * 1e-3
    g = np.asarray(f(x)[1])
    assert np.all(np.isfinite(g)) and np.abs(g[3 * n : 4 * n]).max() > 1e-6
    rng = np.random.default_rng(7)
    for _ in range(2):
        # A small step: the recursion's 3.7ⁿ growth makes the loss strongly curved.
        v = rng.normal(size=x.shape)
        fd = (f(x + 1e-8 * v)[0] - f(x - 1e-8 * v)[0]) / 2e-8
        np.testing.assert_allclose(np.dot(g, v), fd, rtol=1e-5, atol=1e-6)


# ---------------------------------------------------------------------------------------
# Time: epoch-scale key times in float32 (see also test_float32_matches_float64).


def test_epoch_scale_times_eagerly(kernel_kind):
    kind = kernel_kind
    times, keys, _, query, out64 = _results(kind)
    s32 = kind.build(EPOCH + times, lie.SO3(wxyz=keys.wxyz.astype(jnp.float32)))
    lo, hi = s32.time_range
    # The range in float32 offsets: exact to float32 resolution, and the ends are inside.
    np.testing.assert_allclose([lo, hi], EPOCH + times[[0, -1]], rtol=0, atol=1e-6)
    # Concrete epoch times are reduced to offsets in float64 on the host: float32
    # precision, not 128 s of rounding.
    pick = np.r_[query["ends"], query["inner"]]
    q = np.asarray(s32.evaluate(EPOCH + query.t[pick]).wxyz, np.float64)
    assert qdist(q, out64[0][pick]).max() <= kind.float32_tol


def test_rounded_key_spacing_is_refused():
    keys = lie.SO3.identity((3,), jnp.float32)
    bad = EPOCH + np.asarray([0.0, 1e4, 1e4 + 0.01])
    with pytest.raises(ValueError, match=r"1300010000\.01.*float64"):
        splines.Squad(bad, keys)
    with pytest.raises(ValueError, match="float64"):
        splines.ParkRavani(bad - EPOCH, keys)
    ok = splines.Squad(bad, lie.SO3.identity((3,), jnp.float64))
    assert ok.t_ref == EPOCH
