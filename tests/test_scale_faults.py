"""A NaN or ±inf in one element of a batch stays in that element (issue 6).

For every batched function: put a non-finite value into one component of one batch
element (hypothesis picks the element, the argument, the component and the value) and
check that the outputs of all other elements are bit-for-bit the clean ones, and that the
poisoned element's output is not finite. An average over a set that contains a NaN is NaN
(the set is the batch element); a smoothed trajectory is poisoned only within the kernel's
half-width of the bad sample.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import lie
import smoothing
import splines

B = 5  # batch elements
KERNEL = smoothing.binomial_kernel(5)
_rng = np.random.default_rng(6)
_CTRL = lie.SO3.exp(_rng.normal(size=(6, 3)))
_BSPLINE = splines.CumulativeBSpline(_CTRL, 0.0, 1.0)
_SQUAD = splines.Squad(np.arange(6.0), _CTRL)
_PARK = splines.ParkRavani(np.arange(6.0), _CTRL)


def _unit(shape):
    q = _rng.normal(size=(*shape, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _se3(q, t):
    return lie.SE3(lie.SO3(wxyz=q), t)


def _cat(pose):
    """(*b, 7): rotation wxyz and translation side by side."""
    return jnp.concatenate([pose.rotation.wxyz, pose.translation], axis=-1)


_OTHER = _se3(_unit(()), np.array([0.3, -1.0, 2.0]))


# name: (function of raw arrays whose leading axis is the batch, example inputs)
CASES = {
    "SO3.exp": (lambda w: lie.SO3.exp(w).wxyz, [_rng.normal(size=(B, 3))]),
    "SO3.log": (lambda q: lie.SO3(wxyz=q).log(), [_unit((B,))]),
    "SO3.compose": (
        lambda p, q: (lie.SO3(wxyz=p) @ lie.SO3(wxyz=q)).wxyz,
        [_unit((B,)), _unit((B,))],
    ),
    "SO3.apply": (lambda q, x: lie.SO3(wxyz=q).apply(x), [_unit((B,)), _rng.normal(size=(B, 3))]),
    "SO3.from_matrix": (
        lambda m: lie.SO3.from_matrix(m).wxyz,
        [np.asarray(lie.SO3(wxyz=_unit((B,))).as_matrix())],
    ),
    "SO3.from_wxyz": (lambda q: lie.SO3.from_wxyz(q).wxyz, [_rng.normal(size=(B, 4))]),
    "SO3.as_matrix": (lambda q: lie.SO3(wxyz=q).as_matrix(), [_unit((B,))]),
    "so3_left_jacobian": (lie.so3_left_jacobian, [_rng.normal(size=(B, 3))]),
    "se3_left_jacobian_inverse": (lie.se3_left_jacobian_inverse, [_rng.normal(size=(B, 6))]),
    "SE3.adjoint": (lambda q, t: _se3(q, t).adjoint(), [_unit((B,)), _rng.normal(size=(B, 3))]),
    "geodesic_distance": (
        lambda p, q: lie.geodesic_distance(lie.SO3(wxyz=p), lie.SO3(wxyz=q)),
        [_unit((B,)), _unit((B,))],
    ),
    "SE3.exp": (lambda x: _cat(lie.SE3.exp(x)), [_rng.normal(size=(B, 6))]),
    "SE3.log": (lambda q, t: _se3(q, t).log(), [_unit((B,)), _rng.normal(size=(B, 3))]),
    "SE3.compose": (
        lambda q, t: _cat(_se3(q, t) @ _OTHER),
        [_unit((B,)), _rng.normal(size=(B, 3))],
    ),
    "slerp": (
        lambda p, q, w: splines.slerp(lie.SO3(wxyz=p), lie.SO3(wxyz=q), w).wxyz,
        [_unit((B,)), _unit((B,)), _rng.uniform(size=B)],
    ),
    "se3_geodesic": (
        lambda q, t, w: _cat(splines.se3_geodesic(_se3(q, t), _OTHER, w)),
        [_unit((B,)), _rng.normal(size=(B, 3)), _rng.uniform(size=B)],
    ),
    "se3_decoupled": (
        lambda q, t, w: _cat(splines.se3_decoupled(_se3(q, t), _OTHER, w)),
        [_unit((B,)), _rng.normal(size=(B, 3)), _rng.uniform(size=B)],
    ),
    "CumulativeBSpline.evaluate": (lambda t: _BSPLINE.evaluate(t).wxyz, [np.linspace(0.0, 2.9, B)]),
    "Squad.evaluate": (lambda t: _SQUAD.evaluate(t).wxyz, [np.linspace(0.0, 4.9, B)]),
    "ParkRavani.evaluate": (lambda t: _PARK.evaluate(t).wxyz, [np.linspace(0.0, 4.9, B)]),
    "quaternion_mean": (lambda q: smoothing.quaternion_mean(lie.SO3(wxyz=q)).wxyz, [_unit((B, 4))]),
    "chordal_mean": (lambda q: smoothing.chordal_mean(lie.SO3(wxyz=q)).wxyz, [_unit((B, 4))]),
    "geodesic_mean": (lambda q: smoothing.geodesic_mean(lie.SO3(wxyz=q)).wxyz, [_unit((B, 4))]),
    "manton_mean": (lambda q: smoothing.manton_mean(lie.SO3(wxyz=q)).wxyz, [_unit((B, 4))]),
    "robust_mean": (lambda q: smoothing.robust_mean(lie.SO3(wxyz=q)).wxyz, [_unit((B, 4))]),
    "quaternion_mean(SE3)": (
        lambda q, t: _cat(smoothing.quaternion_mean(_se3(q, t))),
        [_unit((B, 4)), _rng.normal(size=(B, 4, 3))],
    ),
    "smooth[quaternion] over trajectories": (
        lambda q: smoothing.smooth(lie.SO3(wxyz=q), KERNEL).wxyz,
        [_unit((B, 7))],
    ),
    "smooth[chordal] over trajectories": (
        lambda q: smoothing.smooth(lie.SO3(wxyz=q), KERNEL, method="chordal").wxyz,
        [_unit((B, 7))],
    ),
}
_JITTED = {name: jax.jit(f) for name, (f, _) in CASES.items()}
_CLEAN = {}


def _flat(out):
    return np.asarray(out).reshape(B, -1)


def _clean(name):
    if name not in _CLEAN:
        _CLEAN[name] = _flat(_JITTED[name](*CASES[name][1]))
    return _CLEAN[name]


BAD = st.sampled_from([np.nan, np.inf, -np.inf])


@pytest.mark.parametrize("name", list(CASES))
@settings(max_examples=3)
@given(data=st.data(), bad=BAD)
def test_fault_stays_in_its_batch_element(name, data, bad):
    args = [np.array(a, dtype=np.float64) for a in CASES[name][1]]
    a = data.draw(st.integers(0, len(args) - 1), label="argument")
    i = data.draw(st.integers(0, B - 1), label="element")
    c = data.draw(st.integers(0, args[a][i].size - 1), label="component")
    args[a].reshape(B, -1)[i, c] = bad  # a view: writes into args[a]
    out = _flat(_JITTED[name](*args))
    clean = _clean(name)
    others = np.arange(B) != i
    # The neighbours are untouched: bit-for-bit for the closed forms; for the iterative
    # means the batched loop runs on until the poisoned set gives up, which may move the
    # converged neighbours by rounding (seen: 2e-14 for manton_mean), never to NaN.
    assert np.all(np.isfinite(out[others]))
    np.testing.assert_allclose(out[others], clean[others], rtol=0, atol=1e-12)
    if name == "geodesic_distance" and np.isinf(bad):
        return  # known: finite output, see test_geodesic_distance_of_inf_is_not_finite
    assert not np.all(np.isfinite(out[i])), out[i]
    if np.isnan(bad):
        assert np.any(np.isnan(out[i])), out[i]


def test_geodesic_distance_of_inf_is_not_finite():
    # atan2(inf, inf) is finite, so geodesic_distance masks non-finite relative quaternions.
    q = np.array(_unit((2,)))
    q[0, 0] = np.inf
    d = _JITTED["geodesic_distance"](q, _unit((2,)))
    assert not np.isfinite(d[0])


_SMOOTH_ONE = jax.jit(lambda q: smoothing.smooth(lie.SO3(wxyz=q), KERNEL).wxyz)
_TRAJ = _unit((16,))


@settings(max_examples=5)
@given(t=st.integers(0, 15), c=st.integers(0, 3), bad=BAD)
def test_fault_in_a_trajectory_stays_within_the_window(t, c, bad):
    h = KERNEL.shape[0] // 2
    q = np.array(_TRAJ)
    q[t, c] = bad
    out = np.asarray(_SMOOTH_ONE(q))
    clean = np.asarray(_SMOOTH_ONE(_TRAJ))
    far = np.abs(np.arange(16) - t) > h
    np.testing.assert_array_equal(out[far], clean[far])
    assert not np.all(np.isfinite(out[t]))
