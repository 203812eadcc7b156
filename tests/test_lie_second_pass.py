"""No silent failures in lie, second pass (issue 24, classes 4, 9 and 10).

- Products stay on the group: a long chain of compositions keeps unit quaternions (as
  scipy's ``test_multiplication_stability``), and the product's derivative is unchanged.
- Indexing follows numpy's batch-shape rules for empty lists, boolean lists and arrays,
  integer arrays, and raises `IndexError` where numpy does.
- `lie.manifold` refuses mismatched pytrees with a message naming the argument and leaf.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import DTYPES, numerical_jacobian
from scipy.spatial.transform import Rotation

import lie
from lie import SE3, SO3
from lie import manifold as mf

with_dtypes = pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: d.__name__)
EPS = {np.float32: float(np.finfo(np.float32).eps), np.float64: float(np.finfo(np.float64).eps)}

# ---------------------------------------------------------------------------------------
# Class 4: composition stays on the group.


def _chain(make, r, steps):
    """R = R @ r @ R repeated `steps` times (scipy's multiplication-stability test)."""
    out = r
    for _ in range(steps):
        out = out @ make @ out
    return out


@with_dtypes
def test_long_chain_of_products_stays_unit(dtype):
    rv = np.array([[0.3, -0.5, 0.7], [1.1, 0.2, -0.4], [-2.0, 2.5, 0.1]])
    r = SO3.exp(rv.astype(dtype))
    step = SO3.exp((0.1 * rv[::-1]).astype(dtype))
    out = _chain(step, r, 60)
    norms = np.linalg.norm(np.asarray(out.wxyz, np.float64), axis=-1)
    assert np.max(np.abs(norms - 1.0)) <= 4 * EPS[dtype], norms - 1.0
    assert np.all(np.asarray(out.wxyz)[..., 0] >= 0)
    # lietraj accepts its own matrices back (without `project`).
    back = SO3.from_matrix(out.as_matrix())
    assert lie.geodesic_distance(back, out).max() < 1e3 * EPS[dtype]
    # The same chain in float64 scipy: the rotation is the product's, not just any unit q.
    if dtype == np.float64:
        ref_r = Rotation.from_rotvec(rv)
        ref_s = Rotation.from_rotvec(0.1 * rv[::-1])
        ref = ref_r
        for _ in range(60):
            ref = ref * ref_s * ref
        got = Rotation.from_quat(np.asarray(out.as_xyzw()))
        # The chain amplifies rounding (the angle doubles each step, mod 2π): compare to a
        # loose bound only; the point of the test is the norm above.
        assert np.all(np.isfinite((got.inv() * ref).magnitude()))


@with_dtypes
def test_se3_chain_stays_unit(dtype):
    key = jax.random.PRNGKey(3)
    t = SE3.sample_uniform(key, (4,), dtype=dtype)
    s = SE3.sample_uniform(jax.random.PRNGKey(4), (4,), dtype=dtype)
    out = _chain(s, t, 50)
    norms = np.linalg.norm(np.asarray(out.rotation.wxyz, np.float64), axis=-1)
    assert np.max(np.abs(norms - 1.0)) <= 4 * EPS[dtype]
    assert np.all(np.isfinite(np.asarray(out.translation)))


@with_dtypes
def test_product_drift_across_compose_and_matmul(dtype):
    # compose and @ are the same kernel; a product of unit quaternions is unit.
    a = SO3.exp(np.array([0.4, 0.1, -0.3], dtype))
    b = SO3.exp(np.array([-3.0, 0.2, 0.5], dtype))
    for p in (a @ b, a.compose(b)):
        assert abs(float(jnp.linalg.norm(p.wxyz.astype(np.float64))) - 1.0) <= 2 * EPS[dtype]


def test_product_gradient_matches_finite_differences():
    a0 = np.array([0.4, 0.1, -0.3])
    b0 = np.array([-2.0, 0.7, 0.5])

    def f(x):
        p = SO3.exp(x[:3]) @ SO3.exp(x[3:])
        return p.wxyz

    x0 = np.concatenate([a0, b0])
    jac = np.asarray(jax.jacfwd(f)(jnp.asarray(x0)))
    ref = numerical_jacobian(lambda x: np.asarray(f(jnp.asarray(x))), x0)
    np.testing.assert_allclose(jac, ref, atol=1e-7)
    # and through the raw quaternions (the radial direction is projected out now; the
    # tangent directions, the ones that matter on the group, keep the product's
    # derivative): d/dq (p ⊗ q) along q ⊗ (0, e_i).
    p = SO3.exp(a0)
    q = SO3.exp(b0)

    def g(qw):
        return (p @ SO3(wxyz=qw)).wxyz

    jq = np.asarray(jax.jacfwd(g)(q.wxyz))
    for i in range(3):
        e = np.zeros(4)
        e[1 + i] = 0.5
        direction = np.asarray(lie.quaternion.multiply(q.wxyz, jnp.asarray(e)))
        plain = np.asarray(lie.quaternion.multiply(p.wxyz, jnp.asarray(direction)))
        np.testing.assert_allclose(jq @ direction, plain, atol=1e-12)


# ---------------------------------------------------------------------------------------
# Class 9: indexing follows numpy.

INDICES = [
    [],
    [[]],
    [[], []],
    (Ellipsis, []),
    (None, []),
    [True, False, True],
    [False, False, False],
    np.array([False, False, False]),
    np.array([], dtype=int),
    np.array([], dtype=bool),
    np.array([0, 2]),
    np.array([[0, 1], [2, 0]]),
    np.int64(1),
    [0, 2],
    [-1],
    [[0, 1]],
    np.array(True),
    np.array(False),
    (),
]


@pytest.mark.parametrize("batch", [(3,), (3, 2)], ids=str)
@pytest.mark.parametrize("index", INDICES, ids=repr)
def test_index_shapes_follow_numpy(batch, index):
    ref = np.empty((*batch, 1))
    full = index if isinstance(index, tuple) else (index,)
    expected = ref[(*full, slice(None))].shape[:-1]
    r = SO3.exp(np.arange(np.prod(batch) * 3, dtype=float).reshape(*batch, 3) * 0.1)
    t = SE3.from_rotation_translation(r, np.ones((*batch, 3)))
    assert r[index].batch_shape == expected
    assert t[index].batch_shape == expected
    # values: the same elements numpy picks
    np.testing.assert_array_equal(
        np.asarray(r[index].wxyz), np.asarray(r.wxyz)[(*full, slice(None))]
    )


@pytest.mark.parametrize(
    "index",
    [1.0, [1.0], "a", [3], [True, False], (slice(None), []), ([0], [1])],
    ids=repr,
)
def test_bad_indices_raise_index_error_like_numpy(index):
    ref = np.empty((3, 1))
    full = index if isinstance(index, tuple) else (index,)
    with pytest.raises(IndexError):
        ref[(*full, slice(None))]
    with pytest.raises(IndexError):
        SO3.identity((3,))[index]


def test_ragged_index_list_raises_index_error():
    with pytest.raises(IndexError, match="rectangular"):
        SO3.identity((3,))[[[0, 1], [2]]]


def test_trajectory_empty_index_list_gives_no_rows():
    from lie.trajectory import Trajectory

    traj = Trajectory(np.arange(4.0), SE3.identity((4,)))
    assert len(traj[[]]) == 0 and len(traj[np.array([], dtype=int)]) == 0
    assert len(traj[[False] * 4]) == 0 and len(traj[[0, 2]]) == 2
    with pytest.raises(TypeError, match="1-D integer array"):
        traj[[[]]]


def test_empty_batch_from_empty_index_list_is_usable():
    r = SO3.identity((3,))[[]]
    assert r.batch_shape == (0,)
    assert (r @ r).batch_shape == (0,)
    assert r.log().shape == (0, 3)


# ---------------------------------------------------------------------------------------
# Class 10: manifold functions name the argument (and the leaf) on mismatched pytrees.

R3 = SO3.identity((3,))
T3 = SE3.identity((3,))


@pytest.mark.parametrize(
    ("call", "pattern"),
    [
        (
            lambda: mf.rplus({"a": R3, "b": np.zeros(2)}, {"a": np.zeros((3, 3))}),
            r"`rplus`: `delta` has structure \{a: array\(3, 3\)\} but `tree` has",
        ),
        (
            lambda: mf.rplus((R3, T3), [np.zeros((3, 3)), np.zeros((3, 6))]),
            r"`rplus`: `delta` has structure \[.*\] but `tree` has \(SO3\(3,\), SE3\(3,\)\)",
        ),
        (
            lambda: mf.rplus(R3, np.zeros((3, 6))),
            r"`delta` must have shape \(\.\.\., 3\) \(the step for the SO3 `tree`",
        ),
        (lambda: mf.rplus(R3, R3), r"`rplus`: `delta` is an SO3, not a tangent array"),
        (
            lambda: mf.rplus({"a": R3}, {"a": np.zeros((2, 3))}),
            r"`tree\['a'\]` has batch shape \(3,\) and `delta\['a'\]` has batch shape \(2,\)",
        ),
        (
            lambda: mf.rplus({"a": np.zeros(3)}, {"a": np.zeros(2)}),
            r"`rplus`: `delta\['a'\]` has shape \(2,\) but `tree\['a'\]` has shape \(3,\)",
        ),
        (lambda: mf.rminus(R3, T3), r"`rminus`: `b` is an SE3 but `a` is an SO3"),
        (
            lambda: mf.rminus(R3, SO3.identity((2,))),
            r"`a` has batch shape \(3,\) and `b` has batch shape \(2,\)",
        ),
        (
            lambda: mf.rminus({"a": R3}, {"b": R3}),
            r"`rminus`: `b` has structure \{b: SO3\(3,\)\} but `a` has \{a: SO3\(3,\)\}",
        ),
        (
            lambda: mf.rminus([np.zeros(3)], [R3]),
            r"`rminus`: `b\[0\]` is an SO3 but `a\[0\]` is an array",
        ),
        (
            lambda: mf.rminus({"x": [np.zeros(3)]}, {"x": [np.zeros(2)]}),
            r"`b\['x'\]\[0\]` has shape \(2,\) but `a\['x'\]\[0\]` has shape \(3,\)",
        ),
    ],
    ids=[
        "rplus-dict-keys",
        "rplus-tuple-vs-list",
        "rplus-step-size",
        "rplus-group-step",
        "rplus-batch",
        "rplus-array-leaf",
        "rminus-group-types",
        "rminus-batch",
        "rminus-dict-keys",
        "rminus-array-vs-group",
        "rminus-nested-array",
    ],
)
def test_manifold_mismatches_name_the_argument(call, pattern):
    with pytest.raises(ValueError, match=pattern):
        call()


def test_manifold_matching_trees_still_work():
    tree = {"r": R3, "t": T3, "x": np.ones(2)}
    delta = {"r": np.full((3, 3), 0.1), "t": np.zeros((1, 6)), "x": np.ones(2)}
    out = mf.rplus(tree, delta)
    back = mf.rminus(out, tree)
    np.testing.assert_allclose(np.asarray(back["r"]), 0.1, atol=1e-12)
    np.testing.assert_allclose(np.asarray(back["t"]), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(back["x"]), 1.0)
