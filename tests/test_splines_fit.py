"""fit_bspline and splines.banded_lm: the closed-form model against the public spline, the
solver against dense references, honest reports, validation, epoch times, progress and
compilations.

The agreement of the default solver with optimistix's Levenberg–Marquardt on the same
problem (final cost within 1e-6 relative) is asserted by tests/test_examples.py::
test_fit_spline, which runs examples/fit_spline.py with both (an optimistix compilation
takes about 15 s, so it is not repeated here).
"""

import collections
import contextlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

from lie import SE3, SO3
from lie.align import pose_errors
from splines import _fit_problem as P
from splines import banded_lm
from splines import fit as F
from splines.bspline import CumulativeBSpline
from splines.fit import FitProgress, fit_bspline

KW = dict(rotation_sigma=0.02, translation_sigma=0.01, smoothness=(1e-3, 1e-3))


def _truth(t):
    omega = np.stack([0.4 * np.sin(t), 0.3 * np.cos(0.7 * t), 0.2 * t], axis=-1)
    pos = np.stack([np.cos(t), np.sin(t), 0.1 * t], axis=-1)
    return SE3.from_rotation_translation(SO3.exp(jnp.asarray(omega)), jnp.asarray(pos))


def _noisy(t, seed=1):
    truth = _truth(t)
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    n = t.shape[0]
    return truth, SE3.from_rotation_translation(
        truth.rotation @ SO3.exp(0.02 * jax.random.normal(k1, (n, 3))),
        truth.translation + 0.01 * jax.random.normal(k2, (n, 3)),
    )


@pytest.fixture(scope="module")
def samples():
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 4.0, size=60))  # irregular sampling
    t[10] = t[11]  # a repeated timestamp is allowed
    truth, noisy = _noisy(t)
    return t, truth, noisy


@pytest.fixture(scope="module")
def fitted(samples):
    t, _, noisy = samples
    return fit_bspline(t, noisy, 0.5, **KW)


@contextlib.contextmanager
def _compilations():
    """Counts XLA compilations by function name inside the block."""
    counts = collections.Counter()

    def listener(event, duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            counts[kwargs.get("fun_name")] += 1

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield counts
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


def _solver_compiles(counts):
    return sum(v for k, v in counts.items() if "_solve" in str(k))


# ---------------------------------------------------------------------------------------
# The closed-form model against the objective written with the public spline methods.


# The objective written with CumulativeBSpline's public methods (`splines._fit_problem.residuals`),
# for a batch of right perturbations of the control points (one compilation; autodiff
# through the spline would take a minute to compile).
_reference_batch = jax.jit(jax.vmap(P.residuals, in_axes=(0, None)))
_H = 1e-5  # central differences: truncation ~h² and rounding ~1e-16/h, both below 1e-9


def _reference(control, t, poses, dt=0.5):
    """Residuals (a tuple of arrays), their Jacobians with respect to the rotation and the
    translation steps by central differences (each (rows, 3, M, 3)), the cost and its
    gradient (a pair of (M, 3))."""
    args = P.residual_args(t, poses, P.Weights(dt, 0.02, 0.01, 1e-3, 1e-3), control)
    m = control.batch_shape[0]
    eye = np.eye(6 * m).reshape(6 * m, 2, m, 3)
    steps = np.concatenate([np.zeros((1, 2, m, 3)), _H * eye, -_H * eye])
    out = _reference_batch((jnp.asarray(steps[:, 0]), jnp.asarray(steps[:, 1])), args)
    out = [np.asarray(r) for r in out]  # numpy from here: no eager JAX operations
    res = tuple(r[0] for r in out)
    # Perturbation k of 6M enumerates (part, control point, component).
    jac = tuple(
        ((r[1 : 1 + 6 * m] - r[1 + 6 * m :]) / (2 * _H))
        .reshape(2, m, 3, *r.shape[1:])
        .transpose(0, 3, 4, 1, 2)
        for r in out
    )  # residual group → (part, rows, 3, M, 3)
    costs = sum(np.sum(r * r, axis=(1, 2)) for r in out)
    grad = ((costs[1 : 1 + 6 * m] - costs[1 + 6 * m :]) / (2 * _H)).reshape(2, m, 3)
    return res, jac, costs[0], grad


@jax.jit
def _away_from_the_data(q0, p0):
    """Control points away from the data (the initial guess is too special a point)."""
    k1, k2 = jax.random.split(jax.random.PRNGKey(7))
    pert = SO3(wxyz=q0) @ SO3.exp(0.3 * jax.random.normal(k1, (q0.shape[0], 3), q0.dtype))
    return pert.wxyz, p0 + 0.1 * jax.random.normal(k2, p0.shape, p0.dtype)


def test_closed_form_residuals_and_jacobians_match_the_spline(samples):
    t, _, noisy = samples
    dt = 0.5
    q = np.asarray(noisy.rotation.wxyz)
    p = np.asarray(noisy.translation)
    m, _, q0, p0, data = P.prepare(t, q, p, P.Weights(dt, 0.02, 0.01, 1e-3, 1e-3), jnp.float64)
    q_c, p_c = _away_from_the_data(q0, p0)
    res, jac = (np.asarray(x) for x in jax.jit(P.rotation_residuals)(q_c, data))
    res_t = np.asarray(jax.jit(P.translation_residuals)(p_c, data))
    q_np, p_np = np.asarray(q_c)[:m], np.asarray(p_c)[:m]
    control = SE3(SO3(wxyz=jnp.asarray(q_np)), jnp.asarray(p_np))
    (r_rot, r_acc, r_pos, r_lin), jac_ref, _, _ = _reference(control, t, noisy, dt)
    n, n_pad, k = t.shape[0], 64, 2 * (m - 3)
    np.testing.assert_allclose(res[:n, :3], r_rot, atol=1e-12)
    np.testing.assert_allclose(res[n_pad : n_pad + k, 3:], r_acc, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(res_t[:n, :3], r_pos, atol=1e-10)
    np.testing.assert_allclose(res_t[n_pad : n_pad + k, 3:], r_lin, rtol=1e-9, atol=1e-9)
    # The local 3 × 12 blocks, scattered into the dense Jacobian (rows, M, 3).
    seg = np.asarray(data.segment)

    def dense(rows, cols):
        out = np.zeros((len(rows), 3, m, 3))
        for i, e in enumerate(rows):
            for c in range(12):
                out[i, :, seg[e] + c // 3, c % 3] = jac[e, c, cols]
        return out

    samples_ = np.arange(n)
    quad = np.arange(n_pad, n_pad + k)
    scale = float(np.max(np.abs(jac_ref[0][0])))
    np.testing.assert_allclose(dense(samples_, slice(0, 3)), jac_ref[0][0], atol=1e-7 * scale)
    scale = float(np.max(np.abs(jac_ref[1][0])))
    np.testing.assert_allclose(dense(quad, slice(3, 6)), jac_ref[1][0], atol=1e-7 * scale)
    # The translation rows: p(u) and p̈(u) are Σ_m rows[k, m] p_{i+m}.
    rows = np.asarray(data.translation_rows)
    for group, k, idx in ((2, 0, samples_), (3, 1, quad)):
        dense_t = np.zeros((len(idx), 3, m, 3))
        for i, e in enumerate(idx):
            for c in range(4):
                dense_t[i, :, seg[e] + c, :] += rows[e, k, c] * np.eye(3)
        np.testing.assert_allclose(dense_t, jac_ref[group][1], atol=1e-6 * np.max(np.abs(dense_t)))
    # Translation residuals do not depend on rotations and vice versa.
    assert float(np.max(np.abs(jac_ref[2][0]))) == 0.0
    assert float(np.max(np.abs(jac_ref[0][1]))) == 0.0


# ---------------------------------------------------------------------------------------
# The default solver.


def test_fit_is_a_stationary_point_of_the_objective(samples, fitted):
    t, _, noisy = samples
    spline, info = fitted
    assert bool(info.converged) and int(info.num_steps) <= 10
    _, _, c0, grad = _reference(spline.control, t, noisy)
    np.testing.assert_allclose(c0, info.cost, rtol=1e-9)
    assert float(np.max(np.abs(grad))) < 1e-5 * float(c0)


def test_fit_reduces_noise_and_covers_the_range(samples, fitted):
    t, truth, noisy = samples
    spline, _ = fitted
    lo, hi = spline.time_range
    assert float(lo) <= t[0] and float(hi) >= t[-1]
    r_fit, t_fit = pose_errors(spline.evaluate(jnp.asarray(t)), truth)
    r_noisy, t_noisy = pose_errors(noisy, truth)
    assert np.sqrt(np.mean(r_fit**2)) < 0.7 * np.sqrt(np.mean(r_noisy**2))
    assert np.sqrt(np.mean(t_fit**2)) < 0.7 * np.sqrt(np.mean(t_noisy**2))


def test_so3_fit_equals_the_rotation_part_of_the_se3_fit(samples, fitted):
    # The rotation and translation terms share no unknown: the SO(3) fit is the same
    # rotation spline, and its cost is the SE(3) cost without the translation terms.
    t, _, noisy = samples
    spline, _ = fitted
    spline_r, info_r = fit_bspline(t, noisy.rotation, 0.5, **KW)
    assert isinstance(spline_r.evaluate(1.0), SO3) and bool(info_r.converged)
    np.testing.assert_allclose(
        np.abs(np.sum(spline_r.control.wxyz * spline.control.rotation.wxyz, axis=-1)),
        1.0,
        atol=1e-9,
    )
    res, _, _, _ = _reference(spline.control, t, noisy)
    rot_cost = float(np.sum(res[0] ** 2) + np.sum(res[1] ** 2))
    np.testing.assert_allclose(float(info_r.cost), rot_cost, rtol=1e-8)


def test_float32_fit_agrees_with_float64(samples, fitted):
    t, _, noisy = samples
    spline, info = fitted
    noisy32 = SE3(
        SO3(wxyz=noisy.rotation.wxyz.astype(jnp.float32)), noisy.translation.astype(jnp.float32)
    )
    spline32, info32 = fit_bspline(t, noisy32, 0.5, **KW)
    assert spline32.control.dtype == jnp.float32
    assert bool(info32.converged)
    np.testing.assert_allclose(float(info32.cost), float(info.cost), rtol=1e-4)
    q32 = np.asarray(spline32.control.rotation.wxyz, np.float64)
    q32 /= np.linalg.norm(q32, axis=-1, keepdims=True)
    dot = np.abs(np.sum(q32 * np.asarray(spline.control.rotation.wxyz), -1))
    assert np.all(2 * np.arccos(np.minimum(dot, 1.0)) < 1e-3)  # rotations within 1e-3 rad
    np.testing.assert_allclose(spline32.control.translation, spline.control.translation, atol=1e-4)


def test_epoch_times_are_offsets_on_the_host(samples, fitted):
    # Raw epoch seconds with float32 poses: the fit works on float64 offsets, so it is
    # the fit of the offsets (before, every time fell in one float32 value and the spline
    # gave one pose for all times, reported as converged).
    t, truth, noisy = samples
    epoch = 1.3e9 + t
    noisy32 = SE3(
        SO3(wxyz=noisy.rotation.wxyz.astype(jnp.float32)), noisy.translation.astype(jnp.float32)
    )
    spline_e, info_e = fit_bspline(epoch, noisy32, 0.5, **KW)
    spline_o, info_o = fit_bspline(t, noisy32, 0.5, **KW)
    assert bool(info_e.converged)
    np.testing.assert_allclose(float(info_e.cost), float(info_o.cost), rtol=1e-5)
    np.testing.assert_allclose(
        spline_e.control.rotation.wxyz, spline_o.control.rotation.wxyz, atol=2e-5
    )
    np.testing.assert_allclose(
        spline_e.control.translation, spline_o.control.translation, atol=2e-5
    )
    # The fitted curve at the samples (evaluated at offsets from the first time).
    at_offsets = CumulativeBSpline(spline_e.control, 0.0, spline_e.dt)
    r_fit, _ = pose_errors(at_offsets.evaluate(jnp.asarray(t - t[0], jnp.float32)), truth)
    assert np.sqrt(np.mean(np.asarray(r_fit) ** 2)) < 0.02
    # In float64 the returned spline evaluates at the epoch times themselves.
    spline64, _ = fit_bspline(epoch, noisy, 0.5, **KW)
    np.testing.assert_allclose(float(spline64.t0), epoch[0], rtol=0, atol=1e-6)
    ref, _ = fitted
    np.testing.assert_allclose(
        spline64.evaluate(jnp.asarray(epoch)).translation,
        ref.evaluate(jnp.asarray(t)).translation,
        atol=1e-6,
    )


def test_no_recompilation_within_a_size_class(samples, fitted):
    t, _, noisy = samples
    del fitted  # compiled the (64 samples, 16 control points) class
    with _compilations() as counts:
        # 40 and 50 samples (class 64); 12 and 14 control points (class 16).
        fit_bspline(t[:40] * 1.0, noisy[:40], 0.5, **KW)
        fit_bspline(t[:50] * 1.25, noisy[:50], 0.5, **KW)
    assert _solver_compiles(counts) == 0, counts
    t2 = np.linspace(0.0, 4.0, 100)  # 100 samples: the next class, one compilation
    with _compilations() as counts:
        fit_bspline(t2, _noisy(t2)[1], 0.5, **KW)
    assert _solver_compiles(counts) == 1, counts


def test_optimistix_path_compiles_once_per_solver_configuration():
    # The optimistix path's program is cached on (solver, step limit, throw): equal
    # solvers must be the same static key, so that a second fit reuses the compilation
    # (tests/test_examples.py::test_fit_spline runs the path itself; it compiles for ~15 s).
    optx = pytest.importorskip("optimistix")
    a = optx.LevenbergMarquardt(rtol=1e-9, atol=1e-9)
    b = optx.LevenbergMarquardt(rtol=1e-9, atol=1e-9)
    assert a == b and hash(a) == hash(b)
    assert a != optx.LevenbergMarquardt(rtol=1e-8, atol=1e-9)


# ---------------------------------------------------------------------------------------
# Progress reports.


def test_progress_callback_and_verbose(samples, fitted, capsys):
    t, _, noisy = samples
    _, info = fitted
    seen = []
    _, info_cb = fit_bspline(t, noisy, 0.5, callback=seen.append, verbose=True, **KW)
    assert [p.step for p in seen] == list(range(1, int(info_cb.num_steps) + 1))
    assert all(isinstance(p, FitProgress) for p in seen)
    costs = [p.cost for p in seen]
    assert costs == sorted(costs, reverse=True)  # the best cost so far never rises
    np.testing.assert_allclose(costs[-1], float(info.cost), rtol=1e-12)
    lines = [x for x in capsys.readouterr().out.splitlines() if x.startswith("fit_bspline step")]
    assert len(lines) == len(seen)


def test_no_callback_is_traced_when_off(samples):
    t, _, noisy = samples
    q, p = np.asarray(noisy.rotation.wxyz), np.asarray(noisy.translation)
    _, nb, q0, p0, data = P.prepare(t, q, p, P.Weights(0.5, 0.02, 0.01, 1e-3, 1e-3), jnp.float64)
    settings = (1e-9, 1e-9, 1e-3, 30)

    def jaxpr(report):
        return str(
            jax.make_jaxpr(lambda *a: F._solve(*a, n_blocks=nb, se3=True, report=report))(
                q0, p0, data, settings
            )
        )

    assert "callback" not in jaxpr(())
    assert "callback" in jaxpr((print,))


# ---------------------------------------------------------------------------------------
# Bad input: concrete bad values raise ValueError naming the argument and the index.


def _bad(samples, **changes):
    t, _, noisy = samples
    kwargs = dict(times=t, poses=noisy, knot_spacing=0.5, **KW)
    kwargs.update(changes)
    times = kwargs.pop("times")
    poses = kwargs.pop("poses")
    knot = kwargs.pop("knot_spacing")
    return lambda: fit_bspline(times, poses, knot, **kwargs)


def _with(t, index, value):
    out = np.array(t, dtype=np.float64)
    out[index] = value
    return out


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda s: dict(times=s[0][:-1]), r"`times` must have shape \(60,\)"),
        (lambda s: dict(times=_with(s[0], 7, np.nan)), r"times\[7\] = nan"),
        (lambda s: dict(times=_with(s[0], 7, np.inf)), r"times\[7\] = inf"),
        (lambda s: dict(times=s[0][::-1].copy()), r"sorted .*times\[1\]"),
        (lambda s: dict(times=np.zeros(60)), "positive interval"),
        (lambda s: dict(times=s[0][:1], poses=s[2][:1]), "at least two samples"),
        (lambda s: dict(times=s[0].astype(str)), "real numbers"),
        (lambda s: dict(times=(1.3e9 + s[0]).astype(np.float32)), "float32.*float64"),
        (lambda s: dict(poses=s[2].translation), "`poses` must be an SE3 or SO3"),
        (
            lambda s: dict(poses=SE3(s[2].rotation, s[2].translation.at[5, 1].set(jnp.nan))),
            r"translations\)` must be finite: element 5",
        ),
        (
            lambda s: dict(poses=SO3(wxyz=s[2].rotation.wxyz.at[9, 0].set(jnp.nan))),
            r"quaternions\)` must be finite: element 9",
        ),
        (
            lambda s: dict(poses=SO3(wxyz=s[2].rotation.wxyz.at[3].set(0.0))),
            "zero quaternion at index 3",
        ),
        (lambda s: dict(knot_spacing=0.0), "`knot_spacing` must be positive"),
        (lambda s: dict(knot_spacing=np.nan), "`knot_spacing` must be positive"),
        (lambda s: dict(rotation_sigma=0.0), "`rotation_sigma` must be positive"),
        (lambda s: dict(translation_sigma=-1.0), "`translation_sigma` must be positive"),
        (lambda s: dict(rotation_sigma=np.nan), "`rotation_sigma` must be positive"),
        (lambda s: dict(smoothness=(-1e-3, 0.0)), r"smoothness\[0\].*-0.001"),
        (lambda s: dict(smoothness=(0.0, np.inf)), r"smoothness\[1\].*inf"),
        (lambda s: dict(smoothness=1e-3), "pair"),
        (lambda s: dict(max_steps=0), "`max_steps` must be a positive integer"),
        (lambda s: dict(max_steps=2.5), "`max_steps` must be a positive integer"),
        (lambda s: dict(max_steps=True), "`max_steps` must be a positive integer"),
        (lambda s: dict(verbose=True, solver=object()), "own `verbose`"),
    ],
)
def test_bad_input(samples, change, match):
    with pytest.raises(ValueError, match=match):
        _bad(samples, **change(samples))()


def test_traced_input_is_refused(samples):
    t, _, noisy = samples
    with pytest.raises(TypeError, match="concrete"):
        jax.jit(lambda tt: fit_bspline(tt, noisy, 0.5)[1].cost)(jnp.asarray(t))


def test_throw_when_not_converged(samples):
    t, _, noisy = samples
    _, info = fit_bspline(t, noisy, 0.5, max_steps=1, **KW)
    assert not bool(info.converged) and int(info.num_steps) == 1
    with pytest.raises(RuntimeError, match="did not converge in 1 steps"):
        fit_bspline(t, noisy, 0.5, max_steps=1, throw=True, **KW)


# ---------------------------------------------------------------------------------------
# splines.banded_lm on its own.


def _block_tridiagonal(rng, nb, s, batch=()):
    a = rng.normal(size=(*batch, nb, s, s))
    d = a @ np.swapaxes(a, -1, -2) + 4.0 * s * np.eye(s)
    u = rng.normal(size=(*batch, nb, s, s))
    u[..., -1, :, :] = 0.0
    dense = np.zeros((*batch, nb * s, nb * s))
    for i in range(nb):
        dense[..., i * s : (i + 1) * s, i * s : (i + 1) * s] = d[..., i, :, :]
        if i + 1 < nb:
            dense[..., i * s : (i + 1) * s, (i + 1) * s : (i + 2) * s] = u[..., i, :, :]
            dense[..., (i + 1) * s : (i + 2) * s, i * s : (i + 1) * s] = np.swapaxes(
                u[..., i, :, :], -1, -2
            )
    return d, u, dense


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_solve_block_tridiagonal_matches_a_dense_solve(dtype):
    rng = np.random.default_rng(3)
    nb, s = 7, 4
    d, u, dense = _block_tridiagonal(rng, nb, s, batch=(2,))
    b = rng.normal(size=(2, nb, s))
    # The solver's layout is block-first: (nb, *batch, S, S).
    x = banded_lm.solve_block_tridiagonal(
        jnp.asarray(np.moveaxis(d, 0, 1), dtype),
        jnp.asarray(np.moveaxis(u, 0, 1), dtype),
        jnp.asarray(np.moveaxis(b, 0, 1), dtype),
    )
    want = np.linalg.solve(dense, b.reshape(2, nb * s, 1))[..., 0].reshape(2, nb, s)
    tol = 1e-12 if dtype == np.float64 else 2e-5
    np.testing.assert_allclose(np.moveaxis(np.asarray(x), 0, 1), want, rtol=tol, atol=tol)


class _Chain:
    """r_i = y_i² − c_i (i < n) and r_{n+i} = y_{i+1} − y_i: a nonlinear chain, nb = n, S = 1."""

    def __init__(self, c, weight):
        self.c, self.weight = c, weight

    def residuals(self, y):
        return jnp.concatenate([y[:, 0] ** 2 - self.c, self.weight * (y[1:, 0] - y[:-1, 0])])

    def linearise(self, y, args):
        jac = jax.jacfwd(self.residuals)(y)[:, :, 0]
        r = self.residuals(y)
        h = jac.T @ jac
        n = y.shape[0]
        idx = jnp.arange(n)
        diag = h[idx, idx][:, None, None]
        upper = jnp.concatenate([h[idx[:-1], idx[:-1] + 1], jnp.zeros(1, y.dtype)])[:, None, None]
        return banded_lm.Linearisation(diag, upper, (jac.T @ r)[:, None], jnp.sum(r * r) + args)

    def retract(self, y, step, args):
        return y + step


def test_lm_reaches_the_minimum_and_reports_honestly():
    n = 6
    c = jnp.linspace(1.0, 2.0, n)
    problem = _Chain(c, 0.5)
    solver = banded_lm.BandedLevenbergMarquardt(rtol=1e-12, atol=1e-12)
    y0 = jnp.full((n, 1), 0.5)
    solve = jax.jit(lambda y0, extra: banded_lm.least_squares(problem, solver, y0, extra, 50))
    sol = solve(y0, 0.0)
    assert bool(sol.converged)
    ref = scipy.optimize.least_squares(
        lambda y: np.asarray(problem.residuals(jnp.asarray(y)[:, None])),
        np.full(n, 0.5),
        xtol=1e-15,
        ftol=1e-15,
        gtol=1e-15,
    )
    np.testing.assert_allclose(sol.value[:, 0], ref.x, rtol=1e-6)
    np.testing.assert_allclose(float(sol.cost), 2 * ref.cost, rtol=1e-10)
    # A non-finite cost at the initial point: not converged, and it says so at once.
    bad = solve(y0, jnp.nan)
    assert not bool(bad.converged) and int(bad.num_steps) == 1
    # The step limit: not converged.
    short = jax.jit(lambda y0: banded_lm.least_squares(problem, solver, y0, 0.0, 2))(y0)
    assert not bool(short.converged) and int(short.num_steps) == 2


def test_banded_lm_is_an_optimistix_solver():
    optx = pytest.importorskip("optimistix")
    n = 6
    problem = _Chain(jnp.linspace(1.0, 2.0, n), 0.5)
    solver = banded_lm.BandedLevenbergMarquardt(rtol=1e-12, atol=1e-12, retract=problem.retract)
    assert isinstance(solver, optx.AbstractLeastSquaresSolver)
    y0 = jnp.full((n, 1), 0.5)
    ours = banded_lm.least_squares(problem, solver, y0, 0.0, 50)
    sol = optx.least_squares(problem.linearise, solver, y0, 0.0, max_steps=50)
    assert sol.result == optx.RESULTS.successful
    assert int(sol.stats["num_steps"]) == int(ours.num_steps)
    np.testing.assert_array_equal(np.asarray(sol.value), np.asarray(ours.value))
    # optimistix's own step limit and `throw`.
    short = optx.least_squares(problem.linearise, solver, y0, 0.0, max_steps=2, throw=False)
    assert short.result == optx.RESULTS.nonlinear_max_steps_reached
    with pytest.raises(Exception, match="maximum number of steps"):
        optx.least_squares(problem.linearise, solver, y0, 0.0, max_steps=2, throw=True)
