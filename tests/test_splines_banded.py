"""splines._banded: the small products and the block-tridiagonal solves against numpy
(float64: x64 is on in the tests)."""

import jax.numpy as jnp
import numpy as np
import pytest

from splines import _banded as B


def _dense(lower, diag, upper):
    """The dense matrix of blocks (n, s, s) (row k: lower[k], diag[k], upper[k])."""
    n, s = diag.shape[0], diag.shape[1]
    a = np.zeros((n * s, n * s))
    for k in range(n):
        a[k * s : (k + 1) * s, k * s : (k + 1) * s] = diag[k]
        if k > 0:
            a[k * s : (k + 1) * s, (k - 1) * s : k * s] = lower[k]
        if k + 1 < n:
            a[k * s : (k + 1) * s, (k + 1) * s : (k + 2) * s] = upper[k]
    return a


def _system(rng, n, s):
    lower = rng.normal(size=(n, s, s))
    upper = rng.normal(size=(n, s, s))
    lower[0] = 0.0
    upper[-1] = 0.0
    diag = rng.normal(size=(n, s, s)) + 8.0 * s * np.eye(s)  # diagonally dominant
    return lower, diag, upper


@pytest.mark.parametrize("s", [1, 3])
@pytest.mark.parametrize("n", [5, B.DIRECT_ROWS, 3 * B.DIRECT_ROWS + 7])
def test_block_solve_matches_a_dense_solve(n, s):
    rng = np.random.default_rng(n + s)
    lower, diag, upper = _system(rng, n, s)
    rhs = rng.normal(size=(n, s))
    x = B.block_solve(*(jnp.asarray(a) for a in (lower, diag, upper, rhs)))
    want = np.linalg.solve(_dense(lower, diag, upper), rhs.reshape(-1)).reshape(n, s)
    np.testing.assert_allclose(np.asarray(x), want, rtol=1e-12, atol=1e-12)
    # The transposed blocks solve the transposed system.
    xt = B.block_solve(*B.transpose_blocks(*map(jnp.asarray, (lower, diag, upper))), rhs)
    want_t = np.linalg.solve(_dense(lower, diag, upper).T, rhs.reshape(-1)).reshape(n, s)
    np.testing.assert_allclose(np.asarray(xt), want_t, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("n", [4, B.DIRECT_ROWS, B.DIRECT_ROWS + 1])
def test_scalar_tridiagonal_matches_a_dense_solve(n):
    rng = np.random.default_rng(n)
    lower, diag, upper = (x[:, 0, 0] for x in _system(rng, n, 1))
    rhs = rng.normal(size=(n, 3))
    x = B.tridiagonal(*(jnp.asarray(a) for a in (lower, diag, upper, rhs)))
    dense = np.diag(diag) + np.diag(lower[1:], -1) + np.diag(upper[:-1], 1)
    np.testing.assert_allclose(np.asarray(x), np.linalg.solve(dense, rhs), rtol=1e-12)


def test_small_products():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(5, 3, 4)), rng.normal(size=(5, 4, 2))
    c, v = rng.normal(size=(5, 3, 2)), rng.normal(size=(5, 4))
    np.testing.assert_allclose(np.asarray(B.mm(a, b)), a @ b, rtol=1e-13)
    np.testing.assert_allclose(np.asarray(B.mtm(a, c)), np.swapaxes(a, -1, -2) @ c, rtol=1e-13)
    np.testing.assert_allclose(np.asarray(B.mv(a, v)), (a @ v[..., None])[..., 0], rtol=1e-13)
    np.testing.assert_allclose(np.asarray(B.dot(v, v)), np.sum(v * v, -1), rtol=1e-13)
    at, bt = np.moveaxis(a, 0, -1), np.moveaxis(b, 0, -1)
    np.testing.assert_allclose(np.asarray(B.mm_t(at, bt)), np.moveaxis(a @ b, 0, -1), rtol=1e-13)
