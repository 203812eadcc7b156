"""No silent failures in lie (issue 10, items 2, 3 and 6), one class per test group.

- Non-rotations are refused by `SO3.from_matrix` / `SE3.from_matrix`: ValueError for
  concrete input, NaN under `jit` for exactly the refused elements.
- Quaternions are normalised robustly at extreme magnitudes.
- `SO3.exp` returns unit quaternions at any finite angle.
- Indexing follows numpy: IndexError exactly where numpy raises one.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from common import DTYPES, random_rotvecs
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import lie
from lie import SE3, SO3

with_dtypes = pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: d.__name__)
EPS = {np.float32: float(np.finfo(np.float32).eps), np.float64: float(np.finfo(np.float64).eps)}

# ---------------------------------------------------------------------------------------
# Non-rotations: from_matrix.

KINDS = ["zero", "minus_identity", "reflection", "singular", "rank_one", "scaled", "non_finite"]


def _bad_matrix(kind, r):
    """A 3×3 float64 matrix that is not a rotation, built from the rotation r."""
    if kind == "zero":
        return np.zeros((3, 3))
    if kind == "minus_identity":
        return -np.eye(3)
    if kind == "reflection":  # det = −1, orthonormal
        return r @ np.diag([1.0, -1.0, 1.0])
    if kind == "singular":  # rank 2, det = 0
        return r @ np.diag([1.0, 1.0, 0.0])
    if kind == "rank_one":
        return np.outer(r[:, 0], r[0])
    if kind == "scaled":  # det > 0 but far from orthonormal (accepted with project=True)
        return 2.0 * r
    if kind == "non_finite":
        m = r.copy()
        m[1, 2] = np.nan
        return m
    raise AssertionError(kind)


def _deviation(r, ratio, tol, rng):
    """R(I + S) with S symmetric, scaled so that max|MᵀM − I| = ratio · tol."""
    b = rng.normal(size=(3, 3))
    b = (b + b.T) / 2

    def err(s):
        m = r @ (np.eye(3) + s * b)
        return np.max(np.abs(m.T @ m - np.eye(3)))

    lo, hi = 0.0, 1.0
    for _ in range(100):  # err is increasing in s on [0, 1] for these small targets
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if err(mid) < ratio * tol else (lo, mid)
    return r @ (np.eye(3) + hi * b)


@functools.partial(jax.jit, static_argnames="project")
def _from_matrix_jit(m, project):
    return SO3.from_matrix(m, project=project).wxyz


class TestFromMatrixRefusesNonRotations:
    @with_dtypes
    @pytest.mark.parametrize("kind", KINDS)
    def test_concrete_raises(self, kind, dtype):
        r = Rotation.random(random_state=0).as_matrix()
        m = _bad_matrix(kind, r).astype(dtype)
        for project in (False, True):
            if kind == "scaled" and project:
                np.testing.assert_allclose(
                    SO3.from_matrix(m, project=True).as_matrix(), r, atol=1e-5
                )
                continue
            with pytest.raises(ValueError, match="`matrix` at index \\(\\) is not a rotation"):
                SO3.from_matrix(m, project=project)
            with pytest.raises(ValueError, match="is not a rotation"):
                SE3.from_matrix(
                    np.block([[m, np.ones((3, 1))], [np.zeros((1, 3)), 1]]), project=project
                )

    def test_message_names_the_index_and_the_problem(self):
        m = np.broadcast_to(np.eye(3), (2, 3, 3, 3)).copy()
        m[1, 2] = np.diag([1.0, 1.0, -1.0])
        with pytest.raises(ValueError, match=r"index \(1, 2\).*determinant -1"):
            SO3.from_matrix(m)
        m[1, 2] = np.eye(3) + 1e-2
        with pytest.raises(ValueError, match=r"index \(1, 2\).*not orthonormal.*project=True"):
            SO3.from_matrix(m)

    @settings(max_examples=10)
    @given(
        seed=st.integers(0, 2**31 - 1),
        bad=st.lists(st.booleans(), min_size=6, max_size=6),
        kind=st.sampled_from(KINDS),
        project=st.booleans(),
    )
    @with_dtypes
    def test_nan_under_jit_for_exactly_the_refused_elements(self, dtype, seed, bad, kind, project):
        rots = Rotation.random(6, random_state=seed).as_matrix()
        refused = np.asarray(bad) & ~(project and kind == "scaled")
        m = np.stack([_bad_matrix(kind, r) if b else r for r, b in zip(rots, bad)]).astype(dtype)
        q = np.asarray(_from_matrix_jit(jnp.asarray(m), project))
        np.testing.assert_array_equal(np.isnan(q).all(-1), refused)
        np.testing.assert_array_equal(np.isnan(q).any(-1), refused)
        good = ~np.asarray(bad)
        if good.any():
            ref = Rotation.from_matrix(rots[good]).as_quat()
            got = np.roll(q[good], -1, axis=-1)
            sign = np.sign(np.sum(got * ref, axis=-1, keepdims=True))
            np.testing.assert_allclose(got, sign * ref, atol=10 * EPS[dtype])
        if refused.any():
            with pytest.raises(ValueError, match="is not a rotation"):
                SO3.from_matrix(m, project=project)

    @settings(max_examples=10)
    @given(
        seed=st.integers(0, 2**31 - 1),
        ratio=st.one_of(st.floats(0.05, 0.9), st.floats(1.1, 20.0)),
    )
    @with_dtypes
    def test_orthogonality_tolerance(self, dtype, seed, ratio):
        # Accepted below lie.tolerance(dtype, "rotation_matrix"), refused above it (also
        # under jit, as NaN); project=True accepts both and returns the nearest rotation.
        tol = lie.tolerance(dtype, "rotation_matrix")
        rng = np.random.default_rng(seed)
        r = Rotation.random(random_state=seed).as_matrix()
        m = _deviation(r, ratio, tol, rng)
        mj = jnp.asarray(m[None], dtype)
        if ratio < 1:
            q = SO3.from_matrix(m.astype(dtype)).wxyz
            np.testing.assert_allclose(np.linalg.norm(q), 1.0, atol=4 * EPS[dtype])
            assert np.max(np.abs(SO3(wxyz=q).as_matrix() - r)) < 3 * ratio * tol
            assert not np.isnan(_from_matrix_jit(mj, False)).any()
        else:
            with pytest.raises(ValueError, match="not orthonormal"):
                SO3.from_matrix(m.astype(dtype))
            assert np.isnan(_from_matrix_jit(mj, False)).all()
        u, _, vt = np.linalg.svd(m)
        nearest = np.asarray(SO3(wxyz=_from_matrix_jit(mj, True)[0]).as_matrix())
        np.testing.assert_allclose(nearest, u @ vt, atol=100 * EPS[dtype])

    def test_refused_with_validation_on_under_jit(self):
        # project=True on a zero matrix used to become the identity, validation or not.
        with lie.checks.validation():
            f = jax.jit(lambda m: SO3.from_matrix(m, project=True).wxyz)
            errors = (lie.checks.CheckError, jax.errors.JaxRuntimeError)
            with pytest.raises(errors, match=r"`matrix`.*not a rotation matrix"):
                jax.block_until_ready(f(jnp.zeros((2, 3, 3))))

    def test_se3_under_jit(self):
        m = np.broadcast_to(np.eye(4), (3, 4, 4)).copy()
        m[1, :3, :3] = np.diag([-1.0, 1.0, 1.0])
        m[:, :3, 3] = 1.0
        out = jax.jit(lambda x: SE3.from_matrix(x).parameters())(m)
        out = np.asarray(out)
        assert np.isnan(out[1, :4]).all() and not np.isnan(out[[0, 2]]).any()


# ---------------------------------------------------------------------------------------
# Quaternion normalisation at extreme magnitudes.

# Components of these magnitudes square to below the smallest or above the largest float.
EXTREME = {np.float64: [1e-200, 1e200, 1e-300, 1e300], np.float32: [1e-35, 1e35, 1e-30, 1e30]}
EXPONENT_RANGE = {np.float64: 300, np.float32: 36}  # 10^±range: normal, finite floats


@jax.jit
def _normalize_all(q):
    return {
        "from_wxyz": SO3.from_wxyz(q).wxyz,
        "from_xyzw": SO3.from_xyzw(jnp.roll(q, -1, axis=-1)).wxyz,
        "normalize": lie.quaternion.normalize(q),
        "method": SO3(wxyz=q).normalize().wxyz,
    }


def _unit_direction(seed):
    """A random unit quaternion with no component below 0.05 in magnitude (so that scaled
    copies stay normal floats)."""
    q = np.random.default_rng(seed).normal(size=4)
    q = np.where(q < 0, -1.0, 1.0) * np.maximum(np.abs(q), 0.05)
    return q / np.linalg.norm(q)


class TestNormalisationAtExtremeMagnitudes:
    def _check(self, q, got, dtype):
        got = np.asarray(got, np.float64)
        np.testing.assert_allclose(np.linalg.norm(got, axis=-1), 1.0, atol=4 * EPS[dtype])
        assert np.all(got[..., 0] >= 0)
        # the rotation is the one of the stored (rounded) components
        ref = np.asarray(q, np.float64)
        ref = ref / np.abs(ref).max(-1, keepdims=True)
        ref = ref / np.linalg.norm(ref, axis=-1, keepdims=True)
        ref = np.where(ref[..., :1] < 0, -ref, ref)
        np.testing.assert_allclose(got, ref, atol=8 * EPS[dtype])

    @with_dtypes
    def test_fixed_extremes(self, dtype):
        u = _unit_direction(0)
        for s in EXTREME[dtype]:
            q = (u * s).astype(dtype)
            for got in (SO3.from_wxyz(q).wxyz, SO3.from_xyzw(np.roll(q, -1)).wxyz):
                self._check(q, got, dtype)
            for got in _normalize_all(jnp.asarray(q)).values():
                self._check(q, got, dtype)

    @with_dtypes
    def test_components_near_the_largest_float(self, dtype):
        # Largest component above 1/tiny (8.5e37 in float32, 4.5e307 in float64).
        big = np.finfo(dtype).max
        for q in ([big, -big, 0.0, big / 2], [0.0, 0.0, 0.25 * big, 0.0]):
            q = np.asarray(q, dtype)
            self._check(q, SO3.from_wxyz(q).wxyz, dtype)
            self._check(q, _normalize_all(jnp.asarray(q))["normalize"], dtype)

    @settings(max_examples=15)
    @given(seed=st.integers(0, 2**31 - 1), exponent=st.floats(-1.0, 1.0))
    @with_dtypes
    def test_any_scale(self, dtype, seed, exponent):
        u = _unit_direction(seed)
        q = (u * 10.0 ** (exponent * EXPONENT_RANGE[dtype])).astype(dtype)
        self._check(q, SO3.from_wxyz(q).wxyz, dtype)
        for got in _normalize_all(jnp.asarray(q)).values():
            self._check(q, got, dtype)

    @with_dtypes
    def test_zero_and_non_finite_refused(self, dtype):
        for bad in (np.zeros(4), [np.nan, 0, 0, 1], [np.inf, 0, 0, 0]):
            with pytest.raises(ValueError, match="cannot be normalised"):
                SO3.from_wxyz(np.asarray(bad, dtype))
            with pytest.raises(ValueError, match=r"`xyzw`.*cannot be normalised"):
                SO3.from_xyzw(np.asarray(bad, dtype))
        q = np.asarray([[1.0, 0, 0, 0], [0, 0, 0, 0], [0.5, 0.5, 0.5, 0.5]], dtype)
        out = _normalize_all(jnp.asarray(q))
        for k, v in out.items():
            np.testing.assert_array_equal(np.isnan(v).any(-1), [False, True, False], err_msg=k)

    @with_dtypes
    def test_subnormal_components_are_not_silently_wrong(self, dtype):
        # Concrete quaternions whose components are (partly) subnormal: the result is the
        # right rotation, or the input is refused with a ValueError; never NaN and never a
        # different rotation (XLA's CPU flushes subnormals to zero).
        tiny = np.finfo(dtype).tiny
        u = np.asarray([1.0, 2.0, -3.0, 4.0]) / np.sqrt(30.0)
        for scale in (tiny / 8, 4 * tiny):  # all subnormal; only w subnormal
            q = (u * scale).astype(dtype)
            try:
                got = SO3.from_wxyz(q).wxyz
            except ValueError:
                continue
            np.testing.assert_allclose(
                np.asarray(got, np.float64), u, atol=1e-6, err_msg=f"scale {scale}"
            )


# ---------------------------------------------------------------------------------------
# exp returns unit quaternions at any angle.

# Magnitudes up to which θ² is finite in the dtype (it overflows above ~1.3e154 and ~1.8e19).
SQUARE_OVERFLOW = {np.float64: 1e150, np.float32: 1e18}


@jax.jit
def _exp_params(omega):
    return SO3.exp(omega).wxyz, SE3.exp(
        jnp.concatenate([jnp.ones_like(omega), omega], -1)
    ).parameters()


class TestExpIsUnitAtAnyAngle:
    def _check_unit(self, q, dtype):
        q = np.asarray(q, np.float64)
        assert np.all(np.isfinite(q))
        np.testing.assert_allclose(np.linalg.norm(q[..., :4], axis=-1), 1.0, atol=4 * EPS[dtype])
        assert np.all(q[..., 0] >= 0)

    @with_dtypes
    def test_issue_examples(self, dtype):
        axis = np.asarray([1.0, -1 / 3, 0.5]) / np.linalg.norm([1.0, -1 / 3, 0.5])
        magnitude = {np.float64: 1e18, np.float32: 1e10}[dtype]
        omega = (axis * magnitude).astype(dtype)
        self._check_unit(SO3.exp(omega).wxyz, dtype)
        q, t = _exp_params(jnp.asarray(omega[None]))
        self._check_unit(q, dtype)
        self._check_unit(t, dtype)

    @settings(max_examples=15)
    @given(seed=st.integers(0, 2**31 - 1), exponent=st.floats(0.0, 1.0))
    @with_dtypes
    def test_random_large_angles(self, dtype, seed, exponent):
        omega = random_rotvecs(8, seed=seed) / np.pi
        omega *= 10.0 ** (exponent * np.log10(SQUARE_OVERFLOW[dtype]))
        q, t = _exp_params(jnp.asarray(omega, dtype))
        self._check_unit(q, dtype)
        self._check_unit(t, dtype)

    @with_dtypes
    def test_beyond_the_overflow_of_theta_squared(self, dtype):
        # ‖ω‖² overflows, ω itself is finite: the docstring promises a unit quaternion for
        # every finite ω.
        magnitude = {np.float64: 1e200, np.float32: 1e25}[dtype]
        omega = (np.asarray([[1.0, -0.5, 0.25]]) * magnitude).astype(dtype)
        assert np.all(np.isfinite(omega))
        q, _ = _exp_params(jnp.asarray(omega))
        self._check_unit(q, dtype)


# ---------------------------------------------------------------------------------------
# Indexing follows numpy's rules on the batch axes.

index_items = st.one_of(
    st.integers(-5, 5),
    st.slices(4),
    st.just(Ellipsis),
    st.just(None),
    st.lists(st.integers(-5, 5), min_size=1, max_size=3),
)


class TestIndexingLikeNumpy:
    @settings(max_examples=40)
    @given(
        index=st.lists(index_items, min_size=1, max_size=3).filter(
            lambda i: i.count(Ellipsis) <= 1 and sum(isinstance(x, list) for x in i) <= 1
        )
    )
    @pytest.mark.parametrize("group", [SO3, SE3], ids=lambda g: g.__name__)
    def test_index_error_exactly_where_numpy_raises(self, group, index):
        g = group.identity((3, 1, 2))
        index = tuple(np.asarray(i) if isinstance(i, list) else i for i in index)
        batch = np.zeros((3, 1, 2))  # numpy's verdict on the batch axes alone
        try:
            want = batch[index].shape
        except IndexError:
            with pytest.raises(IndexError):
                g[index]
            return
        assert g[index].batch_shape == want


@with_dtypes
def test_se3_from_matrix_refuses_a_bad_last_row(dtype):
    m = np.broadcast_to(np.eye(4), (2, 4, 4)).astype(dtype).copy()
    SE3.from_matrix(m)  # accepted
    m[1, 3] = [0.0, 0.0, 0.0, 2.0]
    with pytest.raises(ValueError, match=r"`matrix` at index \(1,\).*last row"):
        SE3.from_matrix(m)
    m[1, 3] = [0.1, 0.0, 0.0, 1.0]
    with pytest.raises(ValueError, match="not a rigid motion"):
        SE3.from_matrix(m)
