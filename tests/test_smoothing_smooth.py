"""Trajectory smoothing: scipy / numpy loop references, edge modes, SE3, jit/vmap, memory."""

import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import qmul_np, tangent_perturb
from hypothesis import given, settings
from mean_references import angle_np, flip_signs, irls_np, random_walk, window_loop
from scipy.spatial.transform import Rotation

import lie
import smoothing

T = 40
K5 = np.array([1.0, 4, 6, 4, 1]) / 16
METHODS = ["quaternion", "chordal", "geodesic", "robust"]


def trajectory(seed, batch=(2,), t_len=T, step=0.08, noise=0.05):
    return random_walk(seed, batch, t_len, step, noise)


def angle(a, b):
    """θ between two SO3 (or wxyz arrays), numpy."""
    qa = np.asarray(getattr(a, "wxyz", a))
    qb = np.asarray(getattr(b, "wxyz", b))
    return angle_np(qa, qb)


@pytest.mark.parametrize("mode", ["nearest", "shrink", "truncate", "wrap"])
def test_chordal_method_equals_a_scipy_loop(mode):
    q, _ = trajectory(1)
    out = np.asarray(
        smoothing.smooth(lie.SO3(wxyz=jnp.asarray(q)), K5, method="chordal", mode=mode).wxyz
    )
    for b in range(2):
        rots = Rotation.from_quat(np.roll(q[b], -1, -1))
        for t, (idx, w) in enumerate(window_loop(T, K5, mode)):
            ref = rots[idx].mean(weights=w)
            got = Rotation.from_quat(np.roll(out[b, t], -1))
            assert (ref.inv() * got).magnitude() < 1e-12


def test_quaternion_and_geodesic_methods_equal_loop_references():
    q, _ = trajectory(2)
    r = lie.SO3(wxyz=jnp.asarray(q))
    quat = np.asarray(smoothing.smooth(r, K5, mode="truncate").wxyz)
    geo = np.asarray(smoothing.smooth(r, K5, method="geodesic", mode="shrink").wxyz)
    for b in range(2):
        for t, (idx, w) in enumerate(window_loop(T, K5, "truncate")):
            win = q[b, idx]
            aligned = win * np.sign(win @ q[b, t])[:, None]
            ref = w @ aligned
            ref = ref / np.linalg.norm(ref) * np.sign(ref[0])
            np.testing.assert_allclose(quat[b, t], ref, atol=1e-12)
        for t, (idx, w) in enumerate(window_loop(T, K5, "shrink")):
            g = irls_np(q[b, idx], w)
            assert angle(lie.SO3(wxyz=jnp.asarray(geo[b, t])), lie.SO3(wxyz=jnp.asarray(g))) < 1e-9


def test_quaternion_method_equals_quaternion_mean_per_window_even_with_a_glitch():
    # A gross outlier (3 rad away: its quaternion is nearly orthogonal to its neighbours')
    # at the centre of a window, in a fast-turning trajectory: aligning the window to its
    # centre sample would give its good samples mixed signs; the window's own Markley
    # reference does not.
    q, _ = trajectory(11, step=0.05, noise=0.0)
    centre = q[0, 20].copy()
    for t, a in zip((18, 19, 21, 22), (-0.4, -0.2, 0.2, 0.4)):
        q[0, t] = tangent_perturb(centre, np.array([a, 0.0, 0.0]))
    # q·q_k = ±0.1 sin(a/2): the neighbours' signs relative to the glitch straddle 0.
    q[0, 20] = qmul_np(centre, np.array([0.0, 0.1, 0.0, np.sqrt(0.99)]))
    q[1, 7] = -q[1, 7]
    out = np.asarray(smoothing.smooth(lie.SO3(wxyz=jnp.asarray(q)), K5, mode="shrink").wxyz)
    idx_w = [window_loop(T, K5, "shrink") for b in range(2)]
    wins = np.stack(
        [
            np.stack([np.pad(q[b, i], ((0, 5 - len(i)), (0, 0)), mode="edge") for i, _ in idx_w[b]])
            for b in range(2)
        ]
    )
    ws = np.stack([np.stack([np.pad(w, (0, 5 - len(w))) for _, w in idx_w[b]]) for b in range(2)])
    ref = smoothing.quaternion_mean(lie.SO3(wxyz=jnp.asarray(wins)), jnp.asarray(ws))
    np.testing.assert_allclose(out, np.asarray(ref.wxyz), atol=1e-10)
    # The good samples of the glitch's window all get the sign of their own hemisphere.
    win = q[0, 18:23]
    v = np.asarray(ref.wxyz[0, 20])
    good = np.delete(win, 2, axis=0)
    signs = np.sign(good @ v) * np.sign(good @ good[1])
    assert np.all(signs == signs[0]) and np.min(np.abs(good @ v)) > 0.3


def test_edge_modes_and_constant_trajectories():
    q, _ = trajectory(3)
    r = lie.SO3(wxyz=jnp.asarray(q))
    # shrink keeps the first and last samples (their window is a single sample).
    s = np.asarray(smoothing.smooth(r, K5, mode="shrink").wxyz)
    q_canon = q * np.sign(q[..., :1])
    np.testing.assert_allclose(s[:, [0, -1]], q_canon[:, [0, -1]], atol=1e-14)
    # wrap on a sequence repeated twice equals nearest in the middle of it.
    q2 = np.concatenate([q, q], axis=-2)
    w2 = np.asarray(smoothing.smooth(lie.SO3(wxyz=jnp.asarray(q2)), K5, mode="wrap").wxyz)
    n2 = np.asarray(smoothing.smooth(lie.SO3(wxyz=jnp.asarray(q2)), K5, mode="nearest").wxyz)
    np.testing.assert_allclose(w2[:, 2 : 2 * T - 2], n2[:, 2 : 2 * T - 2], atol=1e-14)
    np.testing.assert_allclose(w2[:, :T], w2[:, T:], atol=1e-12)  # periodic output
    # A constant trajectory is unchanged by every method and mode.
    const = lie.SO3(wxyz=jnp.asarray(np.broadcast_to(q[:, :1], q.shape)))
    for method in METHODS:
        out = smoothing.smooth(const, K5, method=method, mode="shrink")
        assert np.max(angle(out, lie.SO3(wxyz=q[:, :1]))) < 1e-9, method


def test_smoothing_reduces_noise_and_methods_agree():
    q, clean = trajectory(4, step=0.01, noise=0.05)
    r = lie.SO3(wxyz=jnp.asarray(q))
    truth = lie.SO3(wxyz=jnp.asarray(clean))
    raw = np.sqrt(np.mean(angle(r, truth) ** 2))
    outs = {m: smoothing.smooth(r, K5, method=m, mode="shrink") for m in METHODS}
    for m, out in outs.items():
        assert np.sqrt(np.mean(angle(out, truth) ** 2)) < 0.8 * raw, m
    assert np.max(angle(outs["quaternion"], outs["geodesic"])) < 1e-3
    assert np.max(angle(outs["chordal"], outs["geodesic"])) < 1e-3


@pytest.mark.parametrize("method", METHODS)
def test_sign_flips_se3_jit_and_vmap(method):
    q, _ = trajectory(5)
    r = lie.SO3(wxyz=jnp.asarray(q))
    t = jnp.asarray(np.cumsum(np.random.default_rng(6).standard_normal((2, T, 3)), axis=-2))
    base = smoothing.smooth(lie.SE3(r, t), K5, method=method, mode="shrink")
    flipped = smoothing.smooth(
        lie.SE3(lie.SO3(wxyz=jnp.asarray(flip_signs(q, 7))), t), K5, method=method, mode="shrink"
    )
    np.testing.assert_allclose(
        np.asarray(flipped.rotation.wxyz), np.asarray(base.rotation.wxyz), atol=1e-12
    )
    # Translation: the same normalised kernel weights as the rotation windows.
    tn = np.asarray(t)
    for tt, (idx, w) in enumerate(window_loop(T, K5, "shrink")):
        np.testing.assert_allclose(
            np.asarray(base.translation[0, tt]), w @ tn[0, idx] / w.sum(), atol=1e-12
        )
    if method in ("geodesic", "robust"):
        return  # vmap of the window means is tested in test_smoothing_means
    # vmap over trajectories and jit give the batched result.
    f = jax.jit(jax.vmap(lambda x: smoothing.smooth(x, K5, method=method, mode="shrink")))
    vm = f(lie.SE3(r, t))
    np.testing.assert_allclose(
        np.asarray(vm.rotation.wxyz), np.asarray(base.rotation.wxyz), atol=1e-12
    )
    np.testing.assert_allclose(np.asarray(vm.translation), np.asarray(base.translation), atol=1e-12)


def largest_intermediate(fn, x):
    """The element count of the largest array any equation of fn's jaxpr produces."""

    def walk(jp):
        for eqn in jp.eqns:
            for v in eqn.outvars:
                yield int(np.prod(v.aval.shape, dtype=int))
            for p in eqn.params.values():
                for sub in p if isinstance(p, (tuple, list)) else (p,):
                    inner = getattr(sub, "jaxpr", sub)
                    if hasattr(inner, "eqns"):
                        yield from walk(inner)

    return max(walk(jax.make_jaxpr(fn)(x).jaxpr))


@pytest.mark.parametrize("method", ["quaternion", "chordal"])
def test_float32_and_memory_stays_linear_in_t(method):
    q, _ = trajectory(8, batch=(1,), t_len=1000)
    r32 = lie.SO3(wxyz=jnp.asarray(q, jnp.float32))
    out32 = smoothing.smooth(r32, smoothing.binomial_kernel(9, dtype=jnp.float32), method=method)
    out64 = smoothing.smooth(
        lie.SO3(wxyz=jnp.asarray(q)), smoothing.binomial_kernel(9), method=method
    )
    assert out32.wxyz.dtype == jnp.float32
    assert np.max(angle(out32, out64)) < 1e-5
    # No intermediate near the size of the (T, K, 4) windows (1000 × 15 × 4 = 60000
    # elements): the convolution is K shifted slices; the largest arrays are O(T) with a
    # small factor independent of K (e.g. the 4 Shepperd candidates, (T, 4, 4)).
    kernel = smoothing.binomial_kernel(15)
    largest = largest_intermediate(
        lambda x: smoothing.smooth(x, kernel, method=method).wxyz, lie.SO3(wxyz=jnp.asarray(q))
    )
    assert 4000 <= largest < 1000 * 15 * 4 / 3


def test_geodesic_windows_do_materialise():
    # The contrast that shows the memory test can fail: the geodesic method gathers the
    # (T, K, 4) windows.
    q, _ = trajectory(8, batch=(1,), t_len=1000)
    kernel = smoothing.binomial_kernel(15)
    largest = largest_intermediate(
        lambda x: smoothing.smooth(x, kernel, method="geodesic").wxyz, lie.SO3(wxyz=jnp.asarray(q))
    )
    assert largest >= 1000 * 15 * 4


def test_gradient_through_smoothing_is_finite():
    # The chordal method's SVD projection is the delicate one: windows of identical
    # rotations have three equal singular values (jax's SVD derivative is NaN there).
    q, _ = trajectory(9)
    const = jnp.asarray(np.broadcast_to(q[:, :1], q.shape))

    def loss(wxyz, kernel):
        return jnp.sum(smoothing.smooth(lie.SO3(wxyz=wxyz), kernel, method="chordal").log() ** 2)

    grad = jax.jit(jax.grad(loss, argnums=(0, 1)))
    for x in (jnp.asarray(q), const):
        g = grad(x, jnp.asarray(K5))
        assert all(np.all(np.isfinite(np.asarray(v))) for v in g)
    assert np.max(np.abs(np.asarray(grad(jnp.asarray(q), jnp.asarray(K5))[1]))) > 1e-3


def test_bad_input():
    q, _ = trajectory(10)
    r = lie.SO3(wxyz=jnp.asarray(q))
    with pytest.raises(ValueError, match="odd"):
        smoothing.smooth(r, np.ones(4))
    with pytest.raises(ValueError, match="1-D"):
        smoothing.smooth(r, np.ones((1, 5)))
    with pytest.raises(ValueError, match="non-negative"):
        smoothing.smooth(r, np.array([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="non-negative"):
        smoothing.smooth(r, np.zeros(3))
    with pytest.raises(ValueError, match="method"):
        smoothing.smooth(r, K5, method="slerp")
    with pytest.raises(ValueError, match="mode"):
        smoothing.smooth(r, K5, mode="reflect")
    with pytest.raises(ValueError, match="time axis"):
        smoothing.smooth(r[0, 0], K5)
    with pytest.raises(ValueError, match="empty"):
        smoothing.smooth(lie.SO3(wxyz=jnp.zeros((0, 4))), K5)
    with pytest.raises(ValueError, match="extra"):
        smoothing.smooth(r, K5, method="quaternion", loss="l1")
    # Under jit a bad kernel gives NaN (documented), not garbage.
    out = jax.jit(lambda k: smoothing.smooth(r, k).wxyz)(jnp.asarray([1.0, -3.0, 1.0]))
    assert np.all(np.isnan(np.asarray(out)))


def test_kernels():
    np.testing.assert_allclose(np.asarray(smoothing.binomial_kernel(5)), K5)
    np.testing.assert_allclose(np.asarray(smoothing.binomial_kernel(1)), [1.0])
    g = np.asarray(smoothing.gaussian_kernel(1.5))
    assert g.shape == (11,) and abs(g.sum() - 1) < 1e-15 and np.allclose(g, g[::-1])
    assert np.argmax(g) == 5 and np.all(np.diff(g[:6]) > 0)
    assert smoothing.gaussian_kernel(2.0, radius=2, dtype=jnp.float32).dtype == jnp.float32
    for bad in (4, 0, -1, 2.0):
        with pytest.raises(ValueError):
            smoothing.binomial_kernel(bad)
    with pytest.raises(ValueError):
        smoothing.gaussian_kernel(0.0)
    with pytest.raises(ValueError):
        smoothing.gaussian_kernel(1.0, radius=-1)


def window_reference(q, kernel, mode):
    """The quaternion method by definition, one sequence q (T, 4): per window, the
    normalised weights (the centre sample alone if they are all zero), signs aligned to
    the centre sample (small steps), weighted sum, normalised."""
    out = []
    for t, (idx, w) in enumerate(window_loop(len(q), kernel, mode)):
        if not w.sum() > 0:
            w = (idx == t).astype(np.float64)
        win = q[idx] * np.sign(q[idx] @ q[t])[:, None]
        m = w @ win
        out.append(m / np.linalg.norm(m) * np.sign(m[0]))
    return np.stack(out)


@settings(max_examples=6)
@given(
    zeros=st.lists(st.booleans(), min_size=5, max_size=5),
    exponent=st.sampled_from([-300, -30, 0, 30, 300]),
    mode=st.sampled_from(["nearest", "shrink", "truncate", "wrap"]),
)
def test_kernels_with_zero_taps_and_any_scale_stay_finite(zeros, exponent, mode):
    # Valid kernels (non-negative, some tap positive) with zero taps at the ends or the
    # centre, at any scale: every window is finite; an all-zero window keeps its centre.
    taps = np.array([1.0, 3.0, 4.0, 2.0, 1.5])
    taps[np.array(zeros)] = 0.0
    if not taps.any():
        taps[0] = 1.0
    kernel = taps * 10.0**exponent
    q, _ = trajectory(12, step=0.02, noise=0.02)
    out = np.asarray(smoothing.smooth(lie.SO3(wxyz=jnp.asarray(q)), kernel, mode=mode).wxyz)
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out[1], window_reference(q[1], taps, mode), atol=1e-12)


def test_return_info_of_the_iterative_methods():
    q, _ = trajectory(13)
    r = lie.SO3(wxyz=jnp.asarray(q))
    out, info = smoothing.smooth(r, K5, method="geodesic", mode="shrink", return_info=True)
    assert set(info) == {"num_steps", "converged", "cost"}
    assert all(v.shape == (2, T) for v in info.values())
    assert bool(np.all(np.asarray(info["converged"])))
    same = smoothing.smooth(r, K5, method="geodesic", mode="shrink")
    # The same values (two compiled programs: equal up to the last bit's rounding).
    np.testing.assert_allclose(np.asarray(out.wxyz), np.asarray(same.wxyz), rtol=0, atol=4e-16)
    _, info = smoothing.smooth(r, K5, method="robust", mode="shrink", return_info=True)
    assert info["converged"].shape == (2, T)
    with pytest.raises(ValueError, match="return_info"):
        smoothing.smooth(r, K5, return_info=True)


def test_clear_errors_for_block_sizes_axis_names_and_long_binomials():
    q, _ = trajectory(14)
    r = lie.SO3(wxyz=jnp.asarray(q))
    ref = smoothing.smooth(r, K5)
    out = smoothing.smooth_blocked(r, K5, block_size=np.int64(7))  # numpy integers work
    np.testing.assert_allclose(np.asarray(out.wxyz), np.asarray(ref.wxyz), atol=1e-14)
    for bad in (0, 7.0, True, "7"):
        with pytest.raises(ValueError, match="block_size"):
            smoothing.smooth_blocked(r, K5, block_size=bad)
    mesh = jax.sharding.Mesh(np.array(jax.devices()[:1]), ("t",))
    with pytest.raises(ValueError, match=r"'time' is not an axis of the mesh .*\('t',\)"):
        smoothing.smooth_sharded(r, K5, mesh, "time")
    # Long binomial kernels: exact taps, no overflow (2001 taps used to give NaN).
    k = np.asarray(smoothing.binomial_kernel(np.int64(2001)))
    assert k.shape == (2001,) and np.all(np.isfinite(k)) and abs(k.sum() - 1) < 1e-12
    np.testing.assert_allclose(k, k[::-1], rtol=0, atol=0)
    np.testing.assert_allclose(k[1000] / k[999], 1001 / 1000, rtol=1e-13)
    assert np.argmax(k) == 1000


def test_traced_bad_kernel_is_named_under_validation():
    q, _ = trajectory(15)
    f = jax.jit(lambda k: smoothing.smooth(lie.SO3(wxyz=jnp.asarray(q)), k).wxyz)
    with lie.checks.validation():
        with pytest.raises(jax.errors.JaxRuntimeError, match="`kernel` must be finite"):
            jax.block_until_ready(f(jnp.asarray([1.0, -2.0, 1.0])))


@pytest.mark.parametrize(
    ("method", "mode", "se3"),
    [
        ("quaternion", "nearest", True),
        ("chordal", "shrink", False),
        ("geodesic", "truncate", False),
        ("robust", "wrap", False),
    ],
)
def test_smooth_itself_works_in_bounded_memory(method, mode, se3):
    # XLA's buffer accounting (compiled, not run): the temporaries are one block's, well
    # below the input at 2^21 samples (a direct computation needs 7-12x the input).
    k32 = smoothing.binomial_kernel(5, dtype=jnp.float32)

    def temp_bytes(t_len):
        q = jax.ShapeDtypeStruct((t_len, 4), jnp.float32)
        if se3:
            t = jax.ShapeDtypeStruct((t_len, 3), jnp.float32)
            f = jax.jit(
                lambda q, t: jax.tree_util.tree_leaves(
                    smoothing.smooth(lie.SE3(lie.SO3(wxyz=q), t), k32, method=method, mode=mode)
                )
            )
            stats = f.lower(q, t).compile().memory_analysis()
        else:
            f = jax.jit(
                lambda q: smoothing.smooth(lie.SO3(wxyz=q), k32, method=method, mode=mode).wxyz
            )
            stats = f.lower(q).compile().memory_analysis()
        return stats.temp_size_in_bytes

    assert temp_bytes(1 << 21) < 0.5 * (1 << 21) * (28 if se3 else 16)
