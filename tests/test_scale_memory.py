"""Bounded memory for long inputs: smooth's blocks and the splines' chunks equal the one-program
results (every method, edge mode, SE(3), the time-aware path; jit, vmap, grad), and
smooth_blocked / smooth_sharded on one device equal smooth."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lie
import smoothing

KERNEL = smoothing.binomial_kernel(5)


def _traj(shape, seed=0):
    rng = np.random.default_rng(seed)
    rot = lie.SO3.exp(0.2 * np.cumsum(rng.normal(size=(*shape, 3)), axis=-2))
    return lie.SE3(rot, np.cumsum(rng.normal(size=(*shape, 3)), axis=-2))


def _leaves(x):
    return [np.asarray(a) for a in jax.tree_util.tree_leaves(x)]


def test_blocked_chordal_and_one_block():
    traj = _traj((23,)).rotation
    ref = smoothing.smooth(traj, KERNEL, method="chordal")
    out = smoothing.smooth_blocked(traj, KERNEL, 8, method="chordal")
    np.testing.assert_allclose(out.wxyz, ref.wxyz, rtol=0, atol=1e-14)
    same = smoothing.smooth_blocked(traj, KERNEL, 64, method="chordal")  # T ≤ B
    np.testing.assert_array_equal(same.wxyz, ref.wxyz)


def test_sharded_on_a_one_device_mesh_equals_smooth():
    mesh = jax.sharding.Mesh(np.array(jax.devices()[:1]), ("t",))
    traj = _traj((3, 16)).rotation  # (the 4-device runs are in test_scale_sharding.py)
    ref = smoothing.smooth(traj, KERNEL, mode="wrap")
    out = smoothing.smooth_sharded(traj, KERNEL, mesh, "t", mode="wrap")
    np.testing.assert_allclose(out.wxyz, ref.wxyz, rtol=0, atol=1e-14)


def test_blocked_memory_is_bounded():
    # XLA's own buffer accounting: one block's temporaries, not whole-sequence copies.
    t_len = 1 << 18
    q = jax.ShapeDtypeStruct((t_len, 4), jnp.float32)
    k32 = smoothing.binomial_kernel(5, dtype=jnp.float32)
    f = jax.jit(lambda q: smoothing.smooth_blocked(lie.SO3(wxyz=q), k32, 1 << 12).wxyz)
    stats = f.lower(q).compile().memory_analysis()
    input_bytes = t_len * 4 * 4
    assert stats.temp_size_in_bytes < 0.25 * input_bytes, stats


def test_split_smoothing_rejects_bad_arguments():
    traj = _traj((12,)).rotation
    mesh = jax.sharding.Mesh(np.array(jax.devices()[:1]), ("t",))
    with pytest.raises(ValueError, match="truncate"):
        smoothing.smooth_sharded(traj, KERNEL, mesh, "t", mode="truncate")
    with pytest.raises(ValueError, match="block_size"):
        smoothing.smooth_blocked(traj, KERNEL, 0)
    with pytest.raises(ValueError, match="odd"):
        smoothing.smooth_blocked(traj, np.ones(4) / 4, 4)
    with pytest.raises(ValueError, match="halo"):
        smoothing.smooth_sharded(traj[:1], smoothing.binomial_kernel(5), mesh, "t")


def test_spline_evaluation_in_chunks_is_equal_and_bounded():
    import splines

    keys = lie.SO3.exp(jnp.asarray(np.random.default_rng(1).normal(size=(40, 3))))
    spline = splines.CumulativeBSpline(keys, 0.0, 0.1)
    t = jnp.linspace(0.0, 3.7, 1000).reshape(10, 100)
    ref = spline.evaluate(t)
    out = splines.evaluate_in_chunks(spline.evaluate, t, chunk_size=64)
    assert out.batch_shape == (10, 100)
    np.testing.assert_allclose(out.wxyz, ref.wxyz, rtol=0, atol=1e-14)
    w = splines.evaluate_in_chunks(spline.angular_velocity, t, chunk_size=64)
    np.testing.assert_allclose(w, spline.angular_velocity(t), rtol=0, atol=1e-12)
    # XLA's buffer accounting at 2^20 float32 times: the public evaluate chunks by itself
    # (above the threshold) and evaluate_in_chunks holds one chunk's temporaries; the one-
    # program evaluation (the private `chunking` set beyond the size) holds several outputs.
    n = 1 << 20
    keys32 = lie.SO3(wxyz=keys.wxyz.astype(jnp.float32))
    ts = jax.ShapeDtypeStruct((n,), jnp.float32)
    sp32 = splines.CumulativeBSpline(keys32, 0.0, 0.1)

    def temp_bytes(f):
        return jax.jit(f).lower(ts).compile().memory_analysis().temp_size_in_bytes

    full = temp_bytes(lambda s: sp32._evaluate(s, 0, chunking=(n, n))[0])
    auto = temp_bytes(lambda s: sp32.evaluate(s).wxyz)
    chunked = temp_bytes(lambda s: splines.evaluate_in_chunks(sp32.evaluate, s, 1 << 14).wxyz)
    output_bytes = n * 4 * 4
    assert max(auto, chunked) < 0.5 * output_bytes < full, (auto, chunked, full)


def _while_loops(fn, *args):
    """The number of loops (scan, while) in fn's jaxpr, nested jaxprs included."""
    text = str(jax.make_jaxpr(fn)(*args))
    return text.count("scan[") + text.count("while[")


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_spline_chunks_equal_one_program_under_jit_vmap_and_grad(dtype):
    # The chunked path (taken above a size threshold; here forced with the private
    # `chunking` = (largest direct size, points per chunk)) against the one program.
    import splines

    rng = np.random.default_rng(3)
    tol = 1e-5 if dtype == jnp.float32 else 1e-13
    control = lie.SE3(lie.SO3.exp(rng.normal(size=(2, 30, 3))), rng.normal(size=(2, 30, 3)))
    control = jax.tree_util.tree_map(lambda x: x.astype(dtype), control)
    spline = splines.CumulativeBSpline(control, 0.0, 0.1)  # a batch of 2 SE(3) splines
    t = jnp.asarray(np.sort(rng.uniform(0.0, 2.7, (2, 50))), dtype)
    t = t.at[1, 7].set(3.5)  # outside the range: NaN in both
    direct = (1 << 30, 1)

    def values(sp, s, chunking, order=0, linear=False):
        return sp._evaluate(s, order, linear, chunking=chunking)

    def close(a, b, scale=1.0):
        np.testing.assert_allclose(a, b, rtol=10 * tol, atol=scale * tol)

    # Chunks along time (16 of 50 times per row), of whole rows (2 rows of 50), and of
    # rows of width 1 (a scalar time).
    assert _while_loops(lambda s: values(spline, s, direct), t) == 0
    for chunking in ((0, 16), (0, 128)):
        f = jax.jit(lambda s, c=chunking: values(spline, s, c))
        assert _while_loops(f, t) == 1
        for a, b in zip(f(t), values(spline, t, direct), strict=True):
            close(a, b)
    if dtype == jnp.float32:
        return
    close(values(spline, t, (0, 16), 2)[0], values(spline, t, direct, 2)[0], 10.0)
    s0 = jnp.asarray(1.3, dtype)
    close(values(spline, s0, (0, 1))[0], values(spline, s0, direct)[0])
    # vmap over a batch of time arrays, and gradients in the spline's data and the times.
    tv = jnp.stack([t, t + 0.01])
    vm = jax.vmap(lambda s: values(spline, s, (0, 16))[0])(tv)
    close(vm, jnp.stack([values(spline, s, direct)[0] for s in tv]))
    tin = t.at[1, 7].set(1.0)

    def loss(sp, s, chunking):
        q, p = values(sp, s, chunking)
        return jnp.sum(q[..., 1:] ** 2) + jnp.sum(jnp.sin(p))

    grad = jax.jit(jax.grad(loss, argnums=(0, 1)), static_argnums=2)
    for a, b in zip(
        jax.tree_util.tree_leaves(grad(spline, tin, (0, 16))),
        jax.tree_util.tree_leaves(grad(spline, tin, direct)),
        strict=True,
    ):
        assert np.all(np.isfinite(a))
        close(a, b, 100.0)  # (the chunks' contributions are summed in another order)


SMOOTH_CASES = [
    # (method, mode, dtype, SE3, time-aware)
    ("quaternion", "shrink", jnp.float32, True, False),
    ("chordal", "truncate", jnp.float64, False, False),
    ("geodesic", "wrap", jnp.float32, False, False),
    ("robust", "nearest", jnp.float64, True, False),
    ("quaternion", "truncate", jnp.float32, True, True),
    ("geodesic", "shrink", jnp.float64, False, True),
]


@pytest.mark.parametrize(("method", "mode", "dtype", "se3", "timed"), SMOOTH_CASES)
def test_smooth_blocks_equal_one_block(method, mode, dtype, se3, timed):
    # The loop over blocks (taken above the block size, by default about 2^15 samples;
    # here forced with block_size) against the one-block program, for the methods, modes,
    # SE(3) and the time-aware path, in both dtypes; gradients too.
    pose = jax.tree_util.tree_map(lambda x: x.astype(dtype), _traj((2, 37), seed=4))
    traj = pose if se3 else pose.rotation
    tol = 2e-5 if dtype == jnp.float32 else 1e-12
    times = np.cumsum(np.random.default_rng(5).uniform(0.05, 0.15, 37))
    times[20:] += 1.0  # a gap

    def run(x, block, sigma=0.12):
        if timed:
            return smoothing.smooth(
                x,
                times=times,
                sigma=sigma,
                half_width=7,
                max_gap=0.75,
                method=method,
                mode=mode,
                block_size=block,
            )
        return smoothing.smooth(x, KERNEL, method=method, mode=mode, block_size=block)

    one, blocked = jax.jit(lambda x: run(x, None)), jax.jit(lambda x: run(x, 10))
    assert _while_loops(blocked, traj) == _while_loops(one, traj) + 1
    for a, b in zip(_leaves(blocked(traj)), _leaves(one(traj)), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=tol)
    if method in ("geodesic", "robust") or timed:
        return  # (their gradients go through the same block loop)

    def loss(x, block):
        out = run(x, block)
        return sum(jnp.sum(jnp.sin(leaf)) for leaf in jax.tree_util.tree_leaves(out))

    g_one = jax.grad(loss)(traj, None)
    g_blocked = jax.grad(loss)(traj, 10)
    for a, b in zip(_leaves(g_blocked), _leaves(g_one), strict=True):
        assert np.all(np.isfinite(a))
        np.testing.assert_allclose(a, b, rtol=0, atol=10 * tol)


def test_chunks_keep_epoch_times_exact_and_refuse_bad_sizes():
    import splines

    keys = lie.SO3.exp(jnp.asarray(np.random.default_rng(2).normal(size=(5, 3))))
    times = 1.3e9 + np.array([0.0, 1.0, 2.0, 3.0, 4.0])  # t_ref ≠ 0
    spline = splines.Slerp(times, keys)
    t = 1.3e9 + np.linspace(0.0, 4.0, 37)
    # Not NaN: the chunks get offsets from t_ref, not epoch seconds. The two are different
    # programs (one direct evaluation, one loop over chunks): equal to the last bit or two,
    # not bitwise.
    out = splines.evaluate_in_chunks(spline.evaluate, t, chunk_size=8)
    np.testing.assert_allclose(out.wxyz, spline.evaluate(t).wxyz, rtol=0, atol=4e-16)
    rates = splines.evaluate_in_chunks(spline.angular_velocity, t, chunk_size=8)
    np.testing.assert_allclose(rates, spline.angular_velocity(t), rtol=0, atol=4e-15)
    for bad in (-1, 0, 2.5, True):
        with pytest.raises(ValueError, match="`chunk_size` must be a positive integer"):
            splines.evaluate_in_chunks(spline.evaluate, t, chunk_size=bad)
