"""Every option of smoothing's public functions refuses a value it cannot mean (a string, None,
a boolean where a number goes, a non-finite or negative number, an array of the wrong
shape) with a ValueError naming the argument, before anything is computed."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lie
import smoothing

N = 12
R = lie.SO3.exp(jnp.asarray(np.random.default_rng(0).normal(size=(N, 3)) * 0.1))
TIMES = np.arange(N) * 0.01
K = np.array([1.0, 2.0, 1.0])


def smooth_time(**kw):
    return lambda: smoothing.smooth(R, **{"times": TIMES, "sigma": 0.02, **kw})


SMOOTH_TIME = [
    ("sigma", "0.1"),
    ("sigma", True),
    ("sigma", 1j),
    ("sigma", [0.1, "a"]),
    ("sigma", [0.1, 0.2, 0.3]),
    ("sigma", [[0.1]]),
    ("sigma", np.nan),
    ("sigma", -1.0),
    ("sigma", np.inf),
    ("sigma", object()),
    ("radius", "1"),
    ("radius", True),
    ("radius", np.nan),
    ("radius", -1.0),
    ("radius", np.inf),
    ("radius", [1.0, 2.0, 3.0]),
    ("max_gap", "1"),
    ("max_gap", [1.0, 2.0]),
    ("max_gap", True),
    ("max_gap", 0.0),
    ("max_gap", -1.0),
    ("max_gap", np.nan),
    ("half_width", 2.5),
    ("half_width", "3"),
    ("half_width", -1),
    ("block_size", "3"),
    ("block_size", 0),
    ("method", None),
    ("mode", None),
    ("times", [str(x) for x in TIMES]),
    ("times", np.ones(N, bool)),
    ("times", TIMES[:, None]),
]


@pytest.mark.parametrize(("name", "value"), SMOOTH_TIME, ids=lambda x: repr(x)[:20])
def test_smooth_in_seconds_refuses_bad_options_by_name(name, value):
    with pytest.raises(ValueError, match=f"`{name}`"):
        smooth_time(**{name: value})()


def test_smooth_sigma_string_under_jit_names_sigma():
    with pytest.raises(ValueError, match="`sigma`"):
        jax.jit(lambda r: smoothing.smooth(lie.SO3(wxyz=r), times=TIMES, sigma="0.1").wxyz)(R.wxyz)


OTHERS = [
    ("kernel", lambda: smoothing.smooth(R, "abc")),
    ("kernel", lambda: smoothing.smooth(R, ["1", "2", "1"])),
    ("kernel", lambda: smoothing.smooth(R, [1.0, None, 1.0])),
    ("return_info", lambda: smoothing.smooth(R, K, method="geodesic", return_info="yes")),
    ("return_info", lambda: smoothing.smooth(R, K, method="geodesic", return_info=None)),
    ("threshold", lambda: smoothing.smooth(R, K, method="robust", threshold="0.1")),
    ("block_size", lambda: smoothing.smooth_blocked(R, K, block_size="8")),
    ("weights", lambda: smoothing.quaternion_mean(R, ["1"] * N)),
    ("weights", lambda: smoothing.chordal_mean(R, [1.0] * (N - 1) + [None])),
    ("threshold", lambda: smoothing.robust_mean(R, threshold="0.1")),
    ("threshold", lambda: smoothing.robust_mean(R, threshold=None)),
    ("threshold", lambda: smoothing.robust_mean(R, threshold=True)),
    ("threshold", lambda: smoothing.robust_mean(R, threshold=[0.1, 0.2])),
    ("loss", lambda: smoothing.robust_mean(R, loss=None)),
    ("max_steps", lambda: smoothing.robust_mean(R, max_steps=None)),
    ("rtol", lambda: smoothing.robust_mean(R, rtol=np.inf)),
    ("atol", lambda: smoothing.robust_mean(R, atol=np.inf)),
    ("rtol", lambda: smoothing.robust_mean(R, rtol="1e-3")),
    ("rtol", lambda: smoothing.robust_mean(R, rtol=True)),
    ("throw", lambda: smoothing.robust_mean(R, throw="no")),
    ("return_info", lambda: smoothing.robust_mean(R, return_info=1)),
    ("rtol", lambda: smoothing.geodesic_mean(R, rtol=np.inf)),
    ("atol", lambda: smoothing.geodesic_mean(R, atol=-1.0)),
    ("throw", lambda: smoothing.geodesic_mean(R, throw=None)),
    ("structured", lambda: smoothing.geodesic_mean(R, structured="no")),
    ("return_info", lambda: smoothing.geodesic_mean(R, return_info="yes")),
    ("tol", lambda: smoothing.manton_mean(R, tol=np.inf)),
    ("tol", lambda: smoothing.manton_mean(R, tol="1e-3")),
    ("tol", lambda: smoothing.manton_mean(R, tol=True)),
    ("return_info", lambda: smoothing.manton_mean(R, return_info="yes")),
    ("sigma", lambda: smoothing.gaussian_kernel("0.1")),
    ("sigma", lambda: smoothing.gaussian_kernel(None)),
    ("sigma", lambda: smoothing.gaussian_kernel(np.array([1.0, 2.0]))),
    ("sigma", lambda: smoothing.gaussian_kernel(True)),
    ("sigma", lambda: smoothing.gaussian_kernel(np.inf)),
    ("dtype", lambda: smoothing.gaussian_kernel(1.0, dtype="int32")),
    ("dtype", lambda: smoothing.binomial_kernel(5, dtype=np.int64)),
    ("n", lambda: smoothing.binomial_kernel(5.0)),
    ("candidates", lambda: smoothing.select_sigma(R, TIMES, candidates=["0.1"])),
    ("candidates", lambda: smoothing.select_sigma(R, TIMES, candidates="0.1")),
    ("candidates", lambda: smoothing.select_sigma(R, TIMES, candidates=[[0.01, 0.02]])),
    ("candidates", lambda: smoothing.select_sigma(R, TIMES, candidates=[True])),
    ("max_gap", lambda: smoothing.select_sigma(R, TIMES, max_gap="1")),
    ("max_gap", lambda: smoothing.select_sigma(R, TIMES, max_gap=[1.0, 2.0])),
    ("max_gap", lambda: smoothing.select_sigma(R, TIMES, max_gap=True)),
    ("times", lambda: smoothing.select_sigma(R, [str(x) for x in TIMES])),
    ("times", lambda: smoothing.select_sigma(R, None)),
    ("method", lambda: smoothing.select_sigma(R, TIMES, method=None)),
    ("solver", lambda: smoothing.geodesic_mean(R, solver="gauss-newton")),
    ("mesh", lambda: smoothing.smooth_sharded(R, K, "mesh", "d")),
]


@pytest.mark.parametrize(
    ("name", "call"), OTHERS, ids=[f"{n}-{i}" for i, (n, _) in enumerate(OTHERS)]
)
def test_other_options_are_refused_by_name(name, call):
    with pytest.raises(ValueError, match=f"`{name}`"):
        call()
