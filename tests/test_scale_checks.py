"""lie.checks: opt-in validation inside jit; off by default and free when off (issue 6)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lie
import smoothing
import splines
from lie import checks

KERNEL = np.array([1.0, 2.0, 1.0]) / 4.0


@pytest.fixture(autouse=True)
def _off():
    checks.disable()
    yield
    checks.disable()


def _quats(n=5):
    return lie.SO3.exp(0.3 * jnp.arange(3.0 * n).reshape(n, 3)).wxyz


def _pipeline(q, m, times):
    """Uses every hooked entry point: SO3(), from_wxyz, from_matrix, exp, SE3(), spline
    key times and smooth()."""
    r = lie.SO3(wxyz=q) @ lie.SO3.from_wxyz(2.0 * q) @ lie.SO3.from_matrix(m)
    r = r @ lie.SO3.exp(r.log())
    pose = lie.SE3(r, r.log())
    s = smoothing.smooth(pose, KERNEL).rotation.wxyz[0]
    return splines.Squad(times, r).evaluate(times[1]).wxyz + s


def _args():
    q = _quats()
    return q, lie.SO3(wxyz=q).as_matrix(), jnp.arange(5.0)


def _jaxpr(f, *args):
    return str(jax.make_jaxpr(f)(*args))


def test_off_by_default_returns_input_itself():
    assert not checks.is_enabled()
    x = jnp.ones((3, 4))
    for check in (
        checks.check_finite,
        checks.check_unit_quaternion,
        checks.check_nonzero_quaternion,
        checks.check_sorted,
    ):
        assert check(x) is x
    m = jnp.ones((2, 3, 3))
    assert checks.check_rotation_matrix(m) is m


def test_off_is_free_jaxpr_and_hlo_identical():
    args = _args()
    off = _jaxpr(_pipeline, *args)
    hlo_off = jax.jit(_pipeline).lower(*args).as_text()
    with checks.validation():
        on = _jaxpr(_pipeline, *args)
    assert "debug_callback" not in off
    assert on.count("debug_callback") >= 7  # one per hook at least
    # Switching on and off again leaves no trace: the same program as before.
    assert _jaxpr(_pipeline, *args) == off
    assert jax.jit(_pipeline).lower(*args).as_text() == hlo_off


def test_toggling_retraces_jitted_functions():
    f = jax.jit(lambda q: lie.SO3(wxyz=q).log())
    bad = _quats().at[3].multiply(1.5)
    f(bad)  # compiled with checks off: no error
    with checks.validation(), pytest.raises(Exception, match=r"index \(3,\)"):
        jax.block_until_ready(f(bad))
    f(bad)  # and off again


def _raises_in_jit(f, *args, match):
    with checks.validation(), pytest.raises(jax.errors.JaxRuntimeError, match=match):
        jax.block_until_ready(jax.jit(f)(*args))


def test_non_unit_quaternion_in_jit_with_index():
    q = jnp.broadcast_to(_quats(), (2, 5, 4)).at[1, 2, 0].add(0.1)
    _raises_in_jit(
        lambda q: lie.SO3(wxyz=q).log(),
        q,
        match=r"CheckError: `self` of `SO3.log` is not a valid SO3 .* index \(1, 2\)",
    )


def test_non_orthogonal_matrix_in_jit_with_index():
    m = lie.SO3(wxyz=_quats()).as_matrix().at[4, 0, 1].add(1e-2)
    _raises_in_jit(lie.SO3.from_matrix, m, match=r"`matrix` is not a rotation .* index \(4,\)")
    reflection = jnp.broadcast_to(jnp.diag(jnp.array([1.0, 1.0, -1.0])), (3, 3, 3))
    _raises_in_jit(lie.SO3.from_matrix, reflection, match=r"index \(0,\)")
    # project=True accepts any finite matrix with det > 0, still reports non-finite ones
    with checks.validation():
        jax.block_until_ready(jax.jit(lambda a: lie.SO3.from_matrix(a, project=True))(m))
    _raises_in_jit(
        lambda a: lie.SO3.from_matrix(a, project=True),
        m.at[2, 1, 1].set(jnp.inf),
        match=r"`matrix` is not a rotation matrix \(finite, det > 0\) at index \(2,\)",
    )


def test_unsorted_and_non_finite_spline_times_in_jit():
    r = lie.SO3(wxyz=_quats())
    with checks.validation():
        f = jax.jit(lambda t: splines.Squad(t, r).evaluate(0.5).wxyz)  # compiled once
        for times, index in (([0.0, 1.0, 3.0, 2.0, 4.0], 3), ([0.0, 1.0, jnp.nan, 3.0, 4.0], 2)):
            with pytest.raises(
                jax.errors.JaxRuntimeError,
                match=rf"`times` is not finite and strictly .* index \({index},\)",
            ):
                jax.block_until_ready(f(jnp.array(times)))


def test_non_finite_inputs_in_jit():
    _raises_in_jit(
        lie.SO3.exp,
        jnp.zeros((4, 3)).at[1, 2].set(jnp.nan),
        match=r"`omega` is not finite at index \(1, 2\)",
    )
    q = jnp.broadcast_to(_quats(), (3, 5, 4))
    _raises_in_jit(
        lambda a: smoothing.smooth(lie.SO3.from_wxyz(a), KERNEL).wxyz,
        q.at[2, 4, 1].set(jnp.inf),
        match=r"index \(2, 4\)",
    )
    _raises_in_jit(
        lie.SO3.from_wxyz,
        jnp.zeros((2, 4)),
        match=r"not a finite non-zero quaternion at index \(0,\)",
    )
    r = lie.SO3(wxyz=_quats())
    _raises_in_jit(
        lambda t: lie.SE3(r, t).log(),
        jnp.zeros((5, 3)).at[3, 0].set(-jnp.inf),
        match=r"`self` of `SE3.log` is not a valid SE3 .* at index \(3,\)",
    )


def test_eager_raises_check_error_directly():
    # SO3(wxyz=q) wraps without checking; the first method that uses it reports the element.
    r = lie.SO3(wxyz=jnp.array([[1.0, 0, 0, 0], [0.0, 0, 0, 0]]))
    with checks.validation(), pytest.raises(checks.CheckError, match=r"index \(1,\)"):
        r.log()


def test_valid_input_passes_with_same_values_and_gradients():
    args = _args()
    f = jax.jit(
        lambda q, m, t: (
            lie.SE3(lie.SO3.exp(lie.SO3(wxyz=q).log()), t[:, None] * q[:, 1:])
            @ lie.SE3(lie.SO3.from_matrix(m), q[:, :3])
        ).log()
    )

    def loss(q, m):
        return jnp.sum((lie.SO3(wxyz=q) @ lie.SO3.from_matrix(m) @ lie.SO3.from_wxyz(q)).log() ** 2)

    g = jax.jit(jax.grad(loss, argnums=(0, 1)))
    v_off, g_off = f(*args), g(*args[:2])
    with checks.validation():
        v_on, g_on = jax.block_until_ready((f(*args), g(*args[:2])))
        vm = jax.vmap(lambda q: lie.SO3(wxyz=q).log())(jnp.stack([args[0], args[0]]))
    # Same values and gradients (to rounding: the callbacks change XLA's fusion).
    np.testing.assert_allclose(v_on, v_off, rtol=1e-13, atol=1e-15)
    for a, b in zip(g_on, g_off, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-15)
    assert vm.shape == (2, 5, 3)


def test_context_manager_nests_and_restores():
    with checks.validation():
        assert checks.is_enabled()
        with checks.validation(False):
            assert not checks.is_enabled()
        assert checks.is_enabled()
    assert not checks.is_enabled()
    checks.enable()
    assert checks.is_enabled()
