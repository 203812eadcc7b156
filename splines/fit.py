"""Fitting a cumulative B-spline to noisy poses by nonlinear least squares (optimistix).

The unknowns are tangent steps of the control points, R_k exp(δ_k) and p_k + τ_k, around
an initial guess taken from the data, so the solver works in a flat space. The residuals:

- data: log(R(t_n)⁻¹ R_n)/σ_R and (p(t_n) − p_n)/σ_p for every sample n;
- smoothness: √(λ_α w_q) α(s_q) and √(λ_a w_q) a(s_q) at Gauss–Legendre points s_q (two per
  knot interval), so that their squares sum to λ_α ∫‖α‖² dt + λ_a ∫‖a‖² dt, with α the body
  angular acceleration and a the linear acceleration of the spline.

The default solver is `optimistix.LevenbergMarquardt` (Gauss–Newton with a trust region);
any optimistix least-squares solver may be passed.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

import lie
from lie import quaternion as quat

from .bspline import CumulativeBSpline, _basis

Array = jax.Array

__all__ = ["FitInfo", "fit_bspline"]


class FitInfo(NamedTuple):
    """What the solver reports.

    Attributes:
        num_steps: solver steps taken (integer array).
        converged: whether optimistix reported success (boolean array).
        cost: the final value of the objective (sum of squared residuals).
    """

    num_steps: Array
    converged: Array
    cost: Array


# Gauss–Legendre nodes on [0, 1] (two points) and their weights.
_GL_NODES = (0.5 - 0.5 / math.sqrt(3.0), 0.5 + 0.5 / math.sqrt(3.0))
_GL_WEIGHTS = (0.5, 0.5)


def _control(init: lie.SE3 | lie.SO3, step) -> lie.SE3 | lie.SO3:
    d_rot, d_trans = step
    if isinstance(init, lie.SE3):
        rot = init.rotation @ lie.SO3.exp(d_rot)
        return lie.SE3(rot, init.translation + d_trans)
    return init @ lie.SO3.exp(d_rot)


def _residuals(step, args):
    init, t, poses, t0, dt, s, w_q, sigma_r, sigma_p, lam_r, lam_p = args
    spline = CumulativeBSpline(_control(init, step), t0, dt)
    fitted = spline.evaluate(t)
    is_se3 = isinstance(init, lie.SE3)
    rot_fit = fitted.rotation if is_se3 else fitted
    rot_data = poses.rotation if is_se3 else poses
    out = [(rot_fit.inverse() @ rot_data).log() / sigma_r]
    out.append(jnp.sqrt(lam_r * w_q)[:, None] * spline.angular_acceleration(s))
    if is_se3:
        out.append((fitted.translation - poses.translation) / sigma_p)
        out.append(jnp.sqrt(lam_p * w_q)[:, None] * spline.linear_acceleration(s))
    return tuple(out)


def fit_bspline(
    times,
    poses,
    knot_spacing: float,
    *,
    rotation_sigma: float = 1.0,
    translation_sigma: float = 1.0,
    smoothness: tuple[float, float] = (1e-4, 1e-4),
    solver=None,
    max_steps: int = 30,
    throw: bool = False,
):
    """Fits a uniform cubic cumulative B-spline to timed poses.

    Minimises Σ_n ‖log(R(t_n)⁻¹R_n)‖²/σ_R² + ‖p(t_n) − p_n‖²/σ_p²
    + λ_α ∫‖α‖² dt + λ_a ∫‖a‖² dt over the control points.

    Arguments:
        times: sample times in seconds, shape (N,), sorted, as a float64 numpy array or any
            array (subtract a reference time first: epoch seconds need float64, and the
            spline stores times in the poses' dtype).
        poses: an `SE3` (or `SO3`) of batch shape (N,). Repeated timestamps are allowed.
        knot_spacing: the spacing dt of the control points, seconds. The spline has
            M = ⌈(t_N − t_1)/dt⌉ + 3 control points and is valid on [t_1, t_1 + (M−3)·dt].
        rotation_sigma: σ_R, the expected rotation noise, radians (weights the data term).
        translation_sigma: σ_p, the expected position noise (in the poses' units).
        smoothness: (λ_α, λ_a), the weights of ∫‖α‖² (rad²/s³) and ∫‖a‖² (units²/s³).
        solver: an optimistix least-squares solver; default
            ``optimistix.LevenbergMarquardt(rtol=1e-8, atol=1e-8)`` (1e-5 in float32).
        max_steps: the solver's step limit.
        throw: passed to `optimistix.least_squares` (raise if not converged).

    Returns:
        (spline, info): the fitted `CumulativeBSpline` (SE3 or SO3 control points) and a
        `FitInfo` (solver steps, whether it converged, the final cost).
    """
    if not isinstance(poses, (lie.SE3, lie.SO3)) or len(poses.batch_shape) != 1:
        raise ValueError(f"`poses` must be an SE3 or SO3 of batch shape (N,), got {poses!r}")
    t_np = np.asarray(times, np.float64)
    n = poses.batch_shape[0]
    if t_np.shape != (n,):
        raise ValueError(f"`times` must have shape ({n},) to match `poses`, got {t_np.shape}")
    if n < 2 or np.any(np.diff(t_np) < 0):
        raise ValueError("`times` must hold at least two samples, sorted")
    if not knot_spacing > 0:
        raise ValueError(f"`knot_spacing` must be positive, got {knot_spacing}")
    dtype = poses.dtype
    t_first, span = float(t_np[0]), float(t_np[-1] - t_np[0])
    m = math.ceil(span / knot_spacing * (1 + 1e-9)) + 3
    # Initial control points: the sample nearest to the centre of each control point's
    # support, t_first + (k − 1)·dt.
    centres = t_first + (np.arange(m) - 1.0) * knot_spacing
    nearest = np.clip(np.searchsorted(t_np, centres), 0, n - 1)
    init = poses[jnp.asarray(nearest)]
    # Quadrature points for the smoothness integrals over the valid range.
    seg = np.arange(m - 3)
    s = (t_first + (seg[:, None] + np.asarray(_GL_NODES)[None, :]) * knot_spacing).ravel()
    w_q = np.broadcast_to(np.asarray(_GL_WEIGHTS) * knot_spacing, (m - 3, 2)).ravel()
    lam_r, lam_p = float(smoothness[0]), float(smoothness[1])
    if solver is None:
        return _fit_banded(
            t_np,
            poses,
            knot_spacing,
            m,
            nearest,
            rotation_sigma,
            translation_sigma,
            lam_r,
            lam_p,
            max_steps,
        )
    step0 = (jnp.zeros((m, 3), dtype), jnp.zeros((m, 3), dtype))
    args = (
        init,
        jnp.asarray(t_np, dtype),
        poses,
        jnp.asarray(t_first, dtype),
        jnp.asarray(knot_spacing, dtype),
        jnp.asarray(s, dtype),
        jnp.asarray(w_q, dtype),
        jnp.asarray(rotation_sigma, dtype),
        jnp.asarray(translation_sigma, dtype),
        jnp.asarray(lam_r, dtype),
        jnp.asarray(lam_p, dtype),
    )
    step, info = _solve(solver, step0, args, max_steps, throw)
    return CumulativeBSpline(_control(init, step), args[3], args[4]), info


# ---------------------------------------------------------------------------------------
# The default solver: Levenberg–Marquardt on the normal equations, assembled from local
# Jacobians. Every residual block (a sample, or a quadrature point) depends on the four
# control points of its segment only, so its Jacobian is 6 × 24; JᵀJ is block-banded and is
# assembled by scatter-adding those small blocks and solved by a block-tridiagonal Cholesky
# recursion: O(N + M) work per step. This is the same Gauss–Newton model optimistix builds,
# without materialising the (6N × 6M) Jacobian or a dense (6M × 6M) matrix.


def _local(delta, q4, p4, u):
    """Pose, body angular acceleration and linear acceleration of a 4-point segment.

    The control points are perturbed by δ (4, 6) with the *first-order* retraction
    q ⊗ (1, δ/2), p + δ: it has the same value and derivative at δ = 0 as q ⊗ exp(δ), and
    the solver only ever differentiates at δ = 0, so this is exact for the Jacobians and
    keeps the compiled model small. Units: u ∈ [0, 1) and derivatives per u (dt = 1).
    """
    one = jnp.ones((4, 1), q4.dtype)
    q = quat.multiply(q4, jnp.concatenate([one, 0.5 * delta[:, :3]], axis=-1))
    p = p4 + delta[:, 3:]
    d = quat.log(quat.multiply(quat.conjugate(q[:-1]), q[1:]))
    lam, dlam, ddlam = _basis(u)
    r = q[0]
    w = jnp.zeros(3, q.dtype)
    dw = jnp.zeros(3, q.dtype)
    # Sommer et al. (2020) recursion for the body rates, as in CumulativeBSpline.
    for j in range(3):
        a = quat.exp(lam[j] * d[j])
        r = quat.multiply(r, a)
        vel = dlam[j] * d[j]
        w = quat.rotate_inverse(a, w) + vel
        dw = quat.rotate_inverse(a, dw) + ddlam[j] * d[j] + jnp.cross(w, vel)
    dp = p[1:] - p[:-1]
    return r, p[0] + lam @ dp, dw, ddlam @ dp


def _data_block(delta, q4, p4, u, q_data, p_data, w_r, w_p):
    r, pos, _, _ = _local(delta, q4, p4, u)
    rot = quat.log(quat.multiply(quat.conjugate(r), q_data))
    return jnp.concatenate([w_r * rot, w_p * (pos - p_data)])


def _smooth_block(delta, q4, p4, u, scale_r, scale_p):
    _, _, dw, acc = _local(delta, q4, p4, u)
    return jnp.concatenate([scale_r * dw, scale_p * acc])


def _blocks(fn, q, p, seg, *rest):
    """Residuals (K, 6) and local Jacobians (K, 6, 24) of K blocks at segments `seg`."""
    idx = seg[:, None] + jnp.arange(4)[None, :]
    zero = jnp.zeros((4, 6), q.dtype)

    def one(q4, p4, *r):
        f = lambda d: fn(d, q4, p4, *r)  # noqa: E731
        return f(zero), jax.jacfwd(f)(zero).reshape(6, 24)

    return jax.vmap(one)(q[idx], p[idx], *rest)


# Three consecutive control points form a super-block of S = 18 unknowns. A residual block
# touches four consecutive control points, which lie in at most two adjacent super-blocks,
# so JᵀJ is block-tridiagonal in super-blocks: diagonal blocks D_i and upper blocks U_i
# (coupling i and i + 1; the lower ones are U_iᵀ).
_S = 18


def _assemble(seg, r, jac, nb):
    """Scatter-adds JᵀJ and Jᵀr of the blocks into block-tridiagonal storage.

    Returns (D (nb, S, S), U (nb, S, S), g (nb, S)); U[nb − 1] is zero.
    """
    cols = (6 * seg)[:, None] + jnp.arange(24)[None, :]  # global unknown of each column
    jtj = jnp.einsum("kra,krb->kab", jac, jac)
    jtr = jnp.einsum("kra,kr->ka", jac, r)
    sb, off = cols // _S, cols % _S
    sa, sbb = sb[:, :, None], sb[:, None, :]
    inner = (sa * _S + off[:, :, None]) * _S + off[:, None, :]
    size = nb * _S * _S
    # Same super-block → D; the next one → U; the previous one is U's transpose: dropped.
    index = jnp.where(sa == sbb, inner, jnp.where(sbb == sa + 1, size + inner, 2 * size))
    flat = jnp.zeros((2 * size,), r.dtype).at[index.reshape(-1)].add(jtj.reshape(-1), mode="drop")
    g = jnp.zeros((nb * _S,), r.dtype).at[cols].add(jtr)
    d = flat[:size].reshape(nb, _S, _S)
    u = flat[size:].reshape(nb, _S, _S)
    return d, u, g.reshape(nb, _S)


def _solve_block_tridiagonal(d, u, g):
    """Solves the SPD block-tridiagonal system (block Thomas / block Cholesky), O(nb S³)."""

    def forward(carry, x):
        c_prev, y_prev, u_prev = carry
        d_i, u_i, g_i = x
        low = u_prev.T
        chol = jnp.linalg.cholesky(d_i - low @ c_prev)
        c_i = jax.scipy.linalg.cho_solve((chol, True), u_i)
        y_i = jax.scipy.linalg.cho_solve((chol, True), g_i - low @ y_prev)
        return (c_i, y_i, u_i), (c_i, y_i)

    zero = jnp.zeros_like(d[0])
    _, (c, y) = jax.lax.scan(forward, (zero, jnp.zeros_like(g[0]), zero), (d, u, g))

    def backward(x_next, cy):
        c_i, y_i = cy
        x_i = y_i - c_i @ x_next
        return x_i, x_i

    _, x = jax.lax.scan(backward, jnp.zeros_like(g[0]), (c, y), reverse=True)
    return x


def _banded_lm(control, data, max_steps, tol):
    seg_d, u_d, q_d, p_d, w_r, w_p, seg_s, u_s, sc_r, sc_p = data
    m = control.batch_shape[0]
    nb = m // 3

    def linearise(ctrl):
        q, p = ctrl.rotation.wxyz, ctrl.translation
        r1, j1 = _blocks(_data_block, q, p, seg_d, u_d, q_d, p_d, w_r, w_p)
        r2, j2 = _blocks(_smooth_block, q, p, seg_s, u_s, sc_r, sc_p)
        d1, u1, g1 = _assemble(seg_d, r1, j1, nb)
        d2, u2, g2 = _assemble(seg_s, r2, j2, nb)
        return (d1 + d2, u1 + u2), g1 + g2, jnp.sum(r1 * r1) + jnp.sum(r2 * r2)

    def retract(ctrl, step):
        step = step.reshape(m, 6)
        rot = ctrl.rotation @ lie.SO3.exp(step[:, :3])
        return lie.SE3(rot, ctrl.translation + step[:, 3:])

    def select(flag, a, b):
        return jax.tree_util.tree_map(lambda x, y: jnp.where(flag, x, y), a, b)

    # Each pass linearises at the trial point only (one copy of the model in the compiled
    # loop): a trial that lowers the cost is accepted with its linearisation, otherwise the
    # damping grows and the step is recomputed from the last accepted point.
    def body(state):
        trial, best, mu, k, _ = state
        h, g, c = linearise(trial)
        better = c < best[3]
        done = better & (best[3] - c <= tol * c)
        best = select(better, (trial, h, g, c), best)
        mu = jnp.where(better, mu / 3.0, mu * 4.0)
        ctrl, (dd, uu), g, _ = best
        diag = jnp.diagonal(dd, axis1=-2, axis2=-1)
        # Marquardt's scaling, plus a floor that keeps unobserved directions finite.
        damp = mu * diag + 1e-9 * (1.0 + jnp.max(diag))
        a = dd + damp[..., :, None] * jnp.eye(_S, dtype=dd.dtype)[None]
        step = -_solve_block_tridiagonal(a, uu, g).reshape(-1)
        done = done | (jnp.max(jnp.abs(step)) < tol)
        return retract(ctrl, step), best, mu, k + 1, done

    def cond(state):
        return (state[3] < max_steps) & ~state[4]

    dtype = control.dtype
    zero = jnp.zeros((nb, _S, _S), dtype)
    best0 = (control, (zero, zero), jnp.zeros((nb, _S), dtype), jnp.asarray(jnp.inf, dtype))
    init = (control, best0, jnp.asarray(1e-3, dtype), 0, False)
    _, best, _, k, done = jax.lax.while_loop(cond, body, init)
    return best[0], FitInfo(k, done, best[3])


_banded_lm_jit = jax.jit(_banded_lm, static_argnums=(2, 3))


def _bucket(n: int, size: int) -> int:
    return max(size, -(-n // size) * size)


def _fit_banded(t_np, poses, knot_spacing, m, nearest, sigma_r, sigma_p, lam_r, lam_p, steps):
    """The default path. Problem sizes are padded up to buckets (data blocks to a multiple
    of 256, control points to a multiple of 48) with zero-weight blocks, so that fits of
    similar size share one compiled solver instead of compiling again."""
    n, dtype = t_np.shape[0], poses.dtype
    is_se3 = isinstance(poses, lie.SE3)
    se3 = poses if is_se3 else lie.SE3(poses, jnp.zeros((n, 3), dtype))
    m_pad, n_pad = _bucket(m, 48), _bucket(n, 256)
    k_s = 2 * (m - 3)
    k_s_pad = 2 * (m_pad - 3)
    t_first = float(t_np[0])
    rel = (t_np - t_first) / knot_spacing
    seg_d = np.zeros(n_pad, np.int32)
    seg_d[:n] = np.clip(np.floor(rel).astype(np.int32), 0, m - 4)
    u_d = np.zeros(n_pad)
    u_d[:n] = rel - seg_d[:n]
    w_d = np.zeros(n_pad)
    w_d[:n] = 1.0
    seg_s = np.zeros(k_s_pad, np.int32)
    seg_s[:k_s] = np.repeat(np.arange(m - 3), 2)
    u_s = np.zeros(k_s_pad)
    u_s[:k_s] = np.tile(np.asarray(_GL_NODES), m - 3)
    w_s = np.zeros(k_s_pad)
    w_s[:k_s] = np.sqrt(np.asarray(_GL_WEIGHTS[0]) * knot_spacing) / knot_spacing**2
    pad_d = np.concatenate([np.arange(n), np.zeros(n_pad - n, int)])
    pad_c = np.concatenate([nearest, np.full(m_pad - m, nearest[-1])])
    ctrl0 = se3[jnp.asarray(pad_c)]
    w_p = 1.0 / sigma_p if is_se3 else 0.0
    data = (
        jnp.asarray(seg_d),
        jnp.asarray(u_d, dtype),
        se3.rotation.wxyz[jnp.asarray(pad_d)],
        se3.translation[jnp.asarray(pad_d)],
        jnp.asarray(w_d / sigma_r, dtype),
        jnp.asarray(w_d * w_p, dtype),
        jnp.asarray(seg_s),
        jnp.asarray(u_s, dtype),
        jnp.asarray(w_s * math.sqrt(lam_r), dtype),
        jnp.asarray(w_s * math.sqrt(lam_p if is_se3 else 0.0), dtype),
    )
    tol = 1e-10 if jnp.dtype(dtype).itemsize > 4 else 1e-6
    ctrl, info = _banded_lm_jit(ctrl0, data, steps, tol)
    ctrl = ctrl[:m]
    control = ctrl if is_se3 else ctrl.rotation
    return CumulativeBSpline(control, jnp.asarray(t_first, dtype), knot_spacing), info


@functools.lru_cache(maxsize=16)
def _jitted_solve(solver, max_steps: int, throw: bool):
    """One compiled solve per (solver, settings); new shapes retrace as usual."""

    def solve(step0, args):
        sol = optx.least_squares(
            _residuals, solver, step0, args=args, max_steps=max_steps, throw=throw
        )
        cost = sum(jnp.sum(r * r) for r in _residuals(sol.value, args))
        return sol.value, FitInfo(
            sol.stats["num_steps"], sol.result == optx.RESULTS.successful, cost
        )

    return jax.jit(solve)


def _solve(solver, step0, args, max_steps, throw):
    try:
        fn = _jitted_solve(solver, max_steps, throw)
    except TypeError:  # an unhashable solver: compile for this call only
        fn = _jitted_solve.__wrapped__(solver, max_steps, throw)
    return fn(step0, args)
