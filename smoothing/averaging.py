"""Averages of sets of rotations (and rigid motions).

Conventions: Hamilton quaternions, scalar first (``wxyz``), w ≥ 0 on output; rotation
vectors ω with ‖ω‖ = angle; right perturbation R·exp(δ). Every average reduces over the
**last batch axis**: an `SO3` of batch shape (*b, N) gives an `SO3` of batch shape (*b,).
An `SE3` input is averaged by averaging its rotations with the chosen method and its
translations by the weighted arithmetic mean Σ w_k t_k / Σ w_k.

Weights have the batch shape (*b, N) (or broadcast to it), are non-negative and do not all
vanish. Bad weights raise ``ValueError`` when they are concrete; under ``jit`` the average of
a bad set is NaN in every component (and its gradient is 0, not NaN).

Distances (DESIGN.md §5): geodesic θ(R, R_k) = ‖log(RᵀR_k)‖, chordal ‖R − R_k‖_F =
2√2 sin(θ/2), quaternion min‖q ∓ q_k‖ = 2 sin(θ/4). The geodesic (Karcher, ML under
isotropic noise) mean minimises Σ w_k θ(R, R_k)². It is unique when the data lie inside a
geodesic ball of radius π/2 (Manton 2004; Hartley et al. 2013, Thm. 4); the quaternion and
chordal means are closed-form second-order approximations of it (Gramkow 2001).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

import lie
from lie.so3 import nearest_rotation_matrix

from . import _quat as Q
from ._input import build_group, mask_bad_weights, nan_where, prepare_weights, split_group

__all__ = [
    "chordal_mean",
    "geodesic_mean",
    "manton_mean",
    "quaternion_mean",
    "robust_mean",
]

_POWER_ITERATIONS = 16


# ---------------------------------------------------------------------------------------
# Array kernels: q (*b, N, 4) unit quaternions, w (*b, N) valid weights -> (*b, 4).


def _dot(a, b):
    return jnp.sum(a * b, axis=-1)


def _soa(q):
    """The components (w, x, y, z), each (*b, N), of quaternions q (*b, N, 4).

    The per-step geodesic kernels work on these four vectors: elementwise code over them
    and plain sums fuse into one pass, about twice as fast on CPU as the same code on
    (N, 3) / (N, 4) arrays with small matrix products (measured)."""
    return q[..., 0], q[..., 1], q[..., 2], q[..., 3]


def markley_matrix(q, w):
    """S = Σ_k w_k q_k q_kᵀ (*b, 4, 4) of q (*b, N, 4), w (*b, N): one matrix product."""
    return jnp.matmul(jnp.swapaxes(w[..., None] * q, -1, -2), q)


def dominant_quaternion(s, v, iterations):
    """Power iteration v ← S v / ‖S v‖ for the top eigenvector of S (*, 4, 4) from v (*, 4)."""
    for _ in range(iterations):
        v = Q.normalize(jnp.matmul(s, v[..., None])[..., 0])
    return v


def aligned_sum(q, w, ref):
    """Σ_k w_k s_k q_k with s_k = sign(q_k·ref) ∈ {±1}; q (*b, N, 4), w (*b, N), ref (*b, 4)."""
    d = jnp.matmul(q, ref[..., :, None])[..., 0]
    ws = jnp.where(d < 0, -w, w)
    return jnp.matmul(ws[..., None, :], q)[..., 0, :]


def quaternion_mean_wxyz(q, w):
    """Sign-aligned weighted quaternion sum, normalised; (*b, N, 4), (*b, N) -> (*b, 4).

    The reference hemisphere is the dominant eigenvector of Markley's matrix
    S = Σ w_k q_k q_kᵀ (sign invariant), found by power iteration on the 4×4 matrix,
    started at the column of S with the largest diagonal entry. Aligning to one sample
    instead fails at large spread.
    """
    s = markley_matrix(q, w)
    start = jnp.argmax(jnp.diagonal(s, axis1=-2, axis2=-1), axis=-1)
    v = jnp.take_along_axis(s, start[..., None, None], axis=-1)[..., 0]
    v = dominant_quaternion(s, v, _POWER_ITERATIONS)
    return Q.canonical(Q.normalize(aligned_sum(q, w, v)))


def matrix_sum_from_markley(s):
    """Σ w_k R(q_k) (*, 3, 3) from S = Σ w_k q_k q_kᵀ (*, 4, 4) (R is quadratic in q).

    Uses w² + x² + y² + z² = 1 on the diagonal, e.g. R00 = w² + x² − y² − z².
    """
    ww, wx, wy, wz = s[..., 0, 0], s[..., 0, 1], s[..., 0, 2], s[..., 0, 3]
    xx, xy, xz = s[..., 1, 1], s[..., 1, 2], s[..., 1, 3]
    yy, yz, zz = s[..., 2, 2], s[..., 2, 3], s[..., 3, 3]
    rows = [
        [ww + xx - yy - zz, 2 * (xy - wz), 2 * (xz + wy)],
        [2 * (xy + wz), ww - xx + yy - zz, 2 * (yz - wx)],
        [2 * (xz - wy), 2 * (yz + wx), ww - xx - yy + zz],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def project_to_rotation(m):
    """Nearest rotation in Frobenius norm to M (*, 3, 3), as a unit quaternion (*, 4), w ≥ 0."""
    return Q.from_matrix(nearest_rotation_matrix(m))


def chordal_mean_wxyz(q, w):
    """Chordal L2 mean: project Σ w_k R_k onto SO(3); (*b, N, 4), (*b, N) -> (*b, 4)."""
    return project_to_rotation(matrix_sum_from_markley(markley_matrix(q, w)))


def _init_wxyz(init_mode, q_init, q, w):
    """The start R₀ (*b, 4): an aligned quaternion or chordal mean, or a given array."""
    if init_mode == "quaternion":
        return quaternion_mean_wxyz(q, w)
    if init_mode == "chordal":
        return chordal_mean_wxyz(q, w)
    return Q.normalize(q_init)


def _check_init(init, q):
    """(init_mode, q_init or None) from the public `init` argument."""
    if init is None:
        return "quaternion", None
    if isinstance(init, str):
        if init not in ("quaternion", "chordal"):
            raise ValueError(f"`init` must be 'quaternion', 'chordal' or an SO3, got {init!r}")
        return init, None
    q0, _, _ = split_group(init, "init")
    if tuple(q0.shape[:-1]) != tuple(q.shape[:-2]):
        raise ValueError(
            f"`init` has batch shape {tuple(q0.shape[:-1])}, expected {tuple(q.shape[:-2])}"
        )
    return "array", q0.astype(q.dtype)


def _relative_logs(q0, delta, q):
    """ω_k = log((R₀ exp δ)ᵀ R_k): q0 (4,), delta (3,), q (N, 4) -> (N, 3)."""
    centre = Q.qmul(q0, Q.qexp(delta))
    return Q.qlog(Q.qmul(Q.qconj(centre)[None, :], q))


def _relative_soa(centre, q):
    """Components (w ≥ 0, x, y, z), each (N,), of A_k = centre⁻¹ ⊗ q_k; centre (4,), q (N, 4)."""
    cw, cx, cy, cz = centre[0], -centre[1], -centre[2], -centre[3]
    qw, qx, qy, qz = _soa(q)
    aw = cw * qw - cx * qx - cy * qy - cz * qz
    ax = cw * qx + cx * qw + cy * qz - cz * qy
    ay = cw * qy - cx * qz + cy * qw + cz * qx
    az = cw * qz + cx * qy - cy * qx + cz * qw
    neg = aw < 0
    flip = [jnp.where(neg, -x, x) for x in (aw, ax, ay, az)]
    return flip[0], flip[1], flip[2], flip[3]


def _relative_log_soa(centre, q):
    """(ω_x, ω_y, ω_z, θ², aw, s, small) of ω_k = log(centre⁻¹ R_k), each (N,)."""
    aw, ax, ay, az = _relative_soa(centre, q)
    n2 = ax * ax + ay * ay + az * az
    small = n2 < Q.small_threshold(aw.dtype) * aw * aw
    scale = Q.log_scale(aw, n2)  # ω = s·v with s = θ/‖v‖ (DESIGN.md §2)
    return scale * ax, scale * ay, scale * az, scale * scale * n2, aw, scale, small


def _reduced_step_impl(delta, q0, q, w):
    """The negated Gauss-Newton step, in chart coordinates, of the N-residual problem.

    Residuals r_k(δ) = √w_k ω_k(δ), ω_k = log(exp(−δ) A_k), A_k = R₀ᵀR_k. Their Jacobian is
    −√w_k J_l⁻¹(ω_k) J_r(δ) (left perturbation of log: log(exp(ε)exp(ω)) ≈ ω + J_l⁻¹(ω)ε,
    Barfoot 2017 §7.1.5; exp(δ + dδ) ≈ exp(δ) exp(J_r(δ)dδ)). With J_l⁻ᵀ = J_r⁻¹ and
    J_r⁻¹(ω)ω = ω the normal equations collapse to 3×3:
        JᵀJ = J_r(δ)ᵀ H J_r(δ),  H = Σ w_k J_r⁻¹(ω_k) J_l⁻¹(ω_k),  Jᵀr = −J_r(δ)ᵀ Σ w_k ω_k,
    and J_r⁻¹J_l⁻¹ = (I + cK²)² − K²/4 = I + β(ωωᵀ − θ²I) with K = [ω]×, K⁴ = −θ²K²,
    c = (1 − (θ/2)cot(θ/2))/θ², β = 2c − c²θ² − 1/4. The Gauss-Newton step is
    J_r(δ)⁻¹ H⁻¹ Σ w_k ω_k; this returns its negative, ρ(δ), a 3-vector. One pass over the
    data: ten sums of elementwise products (H has six distinct entries).
    """
    centre = Q.qmul(q0, Q.qexp(delta))
    ox, oy, oz, theta2, aw, scale, small = _relative_log_soa(centre, q)
    # c = (1 − (θ/2)cot(θ/2))/θ², and (θ/2)cot(θ/2) = s·w/2 because tan(θ/2) = ‖v‖/w;
    # series 1/12 + θ²/720 + θ⁴/30240 (DESIGN.md §2).
    # Double-where: keep the unused branch finite so that its gradient is not NaN.
    t2_safe = jnp.where(small, jnp.ones_like(theta2), theta2)
    c_exact = (1.0 - 0.5 * scale * aw) / t2_safe
    c_series = 1.0 / 12.0 + theta2 / 720.0 + theta2 * theta2 / 30240.0
    c = jnp.where(small, c_series, c_exact)
    beta = 2.0 * c - c * c * theta2 - 0.25
    wb = w * beta
    diag = jnp.sum(w - wb * theta2)
    hxx, hxy, hxz = jnp.sum(wb * ox * ox), jnp.sum(wb * ox * oy), jnp.sum(wb * ox * oz)
    hyy, hyz, hzz = jnp.sum(wb * oy * oy), jnp.sum(wb * oy * oz), jnp.sum(wb * oz * oz)
    h = jnp.stack(
        [
            jnp.stack([diag + hxx, hxy, hxz]),
            jnp.stack([hxy, diag + hyy, hyz]),
            jnp.stack([hxz, hyz, diag + hzz]),
        ]
    )
    g = jnp.stack([jnp.sum(w * ox), jnp.sum(w * oy), jnp.sum(w * oz)])
    body_step = jnp.linalg.solve(h, g)
    return -(Q.left_jacobian_inverse(-delta) @ body_step)  # J_r⁻¹(δ) = J_l⁻¹(−δ)


@jax.custom_jvp
def _reduced_residual(delta, q0, q, w):
    return _reduced_step_impl(delta, q0, q, w)


@_reduced_residual.defjvp
def _reduced_residual_jvp(primals, tangents):
    # Declared Jacobian dρ/dδ := I, so that optimistix's Gauss-Newton step −J⁻¹ρ is exactly
    # the Gauss-Newton step of the N-residual problem. Only the derivative in δ is
    # declared: optimistix differentiates this function only at first order in δ (the
    # solver's linearisation and the implicit adjoint's rewrite ∇_δ ½‖ρ‖² = ρ); the implicit
    # adjoint then differentiates ρ itself (this rule's primal), whose zero set is the
    # stationarity condition Σ w_k ω_k = 0, exactly.
    out = _reduced_step_impl(*primals)
    return out, tangents[0]


def _full_residual(delta, args):
    q0, q, w = args
    # Double-where: √w has an infinite derivative at w = 0.
    pos = w > 0
    sw = jnp.where(pos, jnp.sqrt(jnp.where(pos, w, jnp.ones_like(w))), jnp.zeros_like(w))
    return sw[:, None] * _relative_logs(q0, delta, q)


def _default_tolerances(dtype, rtol, atol):
    # Gauss-Newton converges linearly at a rate ~ E[θ²]/10 here, and optimistix stops once
    # the last step is below tolerance, so the final error is ~10-100× below it. np.float64
    # (not a Python float): optimistix's FixedPointIteration keeps its error estimate in
    # float64 under x64, and a weakly typed tolerance would make it float32 for float32 y.
    tol = 1e-9 if jnp.finfo(dtype).bits >= 64 else 1e-6
    rtol = tol if rtol is None else rtol
    atol = tol if atol is None else atol
    return np.float64(rtol), np.float64(atol)


def _flatten_sets(q, w, q0):
    """(B, N, 4), (B, N), (B, 4) views of (*b, N, 4), (*b, N), (*b, 4)."""
    n = q.shape[-2]
    return q.reshape(-1, n, 4), w.reshape(-1, n), q0.reshape(-1, 4)


def _reduced_fn(delta, args):
    return _reduced_residual(delta, *args)


def _geodesic_solve(q0, q, w, solver, max_steps, adjoint, throw, reduced, with_cost):
    """One set: q0 (4,), q (N, 4), w (N,) -> (mean (4,), info dict)."""
    sol = optx.least_squares(
        _reduced_fn if reduced else _full_residual,
        solver,
        jnp.zeros((3,), q.dtype),
        args=(q0, q, w),
        max_steps=max_steps,
        adjoint=adjoint,
        throw=throw,
    )
    mean = Q.canonical(Q.qmul(q0, Q.qexp(sol.value)))
    info = {
        "num_steps": sol.stats["num_steps"],
        "converged": sol.result == optx.RESULTS.successful,
    }
    if with_cost:  # one more pass over the data: only when asked for
        info["cost"] = jnp.sum(w * _relative_log_soa(mean, q)[3])
    return mean, info


def _translation_mean(t, w, bad):
    if t is None:
        return None
    t_mean = jnp.matmul(w[..., None, :], t)[..., 0, :] / jnp.sum(w, axis=-1)[..., None]
    return nan_where(bad, t_mean)


def _closed_form_kernel(kernel):
    """jit-compiled (q, w, t) -> (mean wxyz, mean translation) for a closed-form mean."""

    def run(q, w, t):
        w, bad = mask_bad_weights(w)
        return nan_where(bad, kernel(Q.normalize(q), w)), _translation_mean(t, w, bad)

    return jax.jit(run)


_quaternion_kernel = _closed_form_kernel(quaternion_mean_wxyz)
_chordal_kernel = _closed_form_kernel(chordal_mean_wxyz)


def _geodesic_kernel(
    q,
    w,
    t,
    q_init,
    init_mode,
    solver,
    max_steps,
    rtol,
    atol,
    adjoint,
    throw,
    structured,
    return_info,
):
    w, bad = mask_bad_weights(w)
    q = Q.normalize(q)
    if solver is None:
        solver = optx.GaussNewton(rtol=rtol, atol=atol)
    if adjoint is None:
        adjoint = optx.ImplicitAdjoint()
    reduced = structured and isinstance(solver, optx.GaussNewton)
    # R₀ is held fixed under differentiation: the mean does not depend on it, and the
    # implicit adjoint differentiates the stationarity condition at the solution.
    q0 = jax.lax.stop_gradient(_init_wxyz(init_mode, q_init, q, w))
    batch = q.shape[:-2]
    qf, wf, q0f = _flatten_sets(q, w, q0)
    mean, info = jax.vmap(
        lambda a, b, c: _geodesic_solve(
            a, b, c, solver, max_steps, adjoint, throw, reduced, return_info
        )
    )(q0f, qf, wf)
    info = {k: v.reshape(batch) for k, v in info.items()}
    if return_info:
        info["cost"] = jnp.where(bad, jnp.nan, info["cost"])
    return nan_where(bad, mean.reshape((*batch, 4))), _translation_mean(t, w, bad), info


_GEODESIC_STATIC = (
    "init_mode",
    "solver",
    "max_steps",
    "rtol",
    "atol",
    "adjoint",
    "throw",
    "structured",
    "return_info",
)
_geodesic_kernel_jit = jax.jit(_geodesic_kernel, static_argnames=_GEODESIC_STATIC)


def _prepare(R, weights):
    q, t, is_se3 = split_group(R)
    q = lie.checks.check_nonzero_quaternion(q, "R")  # no-op unless validation is on
    w = prepare_weights(weights, tuple(q.shape[:-1]), q.dtype)
    return q, t, is_se3, w


# ---------------------------------------------------------------------------------------
# Public API.


def quaternion_mean(R, weights=None):
    """Quaternion (sign-aligned barycentre) mean: align signs, weighted sum, normalise.

    The signs are aligned to a robust reference, the dominant eigenvector of Markley's
    matrix Σ w_k q_k q_kᵀ found by power iteration on that 4×4 matrix (sign invariant, so
    q and −q give the same answer); aligning to the first element instead gives errors of
    tens of degrees at large spread. The result minimises Σ w_k min‖q ∓ q_k‖² over unit q
    among sign choices consistent with the reference (quaternion distance 2 sin(θ/4)).

    Arguments:
        R: an `SO3` of batch shape (*b, N), or an `SE3` (translations averaged by the
            weighted mean).
        weights: non-negative weights of shape (*b, N) (or broadcastable), default uniform.

    Returns:
        An `SO3` (or `SE3`) of batch shape (*b,).
    """
    q, t, is_se3, w = _prepare(R, weights)
    return build_group(*_quaternion_kernel(q, w, t), is_se3)


def chordal_mean(R, weights=None):
    """Chordal L2 mean: the rotation nearest (Frobenius) to M = Σ w_k R_k.

    With M = UΣVᵀ, the mean is U diag(1, 1, det(UVᵀ)) Vᵀ (Hartley et al. 2013, §5.2). It
    minimises Σ w_k ‖R − R_k‖²_F and equals Markley's eigenvector method (the top
    eigenvector of Σ w_k q_k q_kᵀ, Markley et al. 2007), which is what scipy's
    ``Rotation.mean`` computes. M is formed from Σ w_k q_k q_kᵀ (R is quadratic in q).

    Arguments:
        R: an `SO3` of batch shape (*b, N), or an `SE3`.
        weights: non-negative weights of shape (*b, N), default uniform.

    Returns:
        An `SO3` (or `SE3`) of batch shape (*b,).
    """
    q, t, is_se3, w = _prepare(R, weights)
    return build_group(*_chordal_kernel(q, w, t), is_se3)


def geodesic_mean(
    R,
    weights=None,
    *,
    solver: Any = None,
    init: Any = None,
    max_steps: int = 16,
    rtol: float | None = None,
    atol: float | None = None,
    adjoint: Any = None,
    throw: bool = False,
    return_info: bool = False,
    structured: bool = True,
):
    """Geodesic (Karcher / maximum-likelihood) mean: argmin_R Σ w_k θ(R, R_k)².

    Solved with ``optimistix.least_squares`` over a tangent step δ around R₀ = `init`, with
    residuals r_k(δ) = √w_k · log((R₀ exp δ)ᵀ R_k). The mean is unique (and the solve
    converges from the default start) when the data lie inside a geodesic ball of radius
    π/2; for wider sets it is a local minimiser near `init`.

    With a Gauss-Newton solver (the default ``optimistix.GaussNewton``) the solver is
    given an equivalent 3-residual problem: ρ(δ) = −J_r(δ)⁻¹ H⁻¹ Σ w_k ω_k with declared
    Jacobian I, whose Gauss-Newton iterates are exactly those of the N residuals (the
    residual Jacobian has analytic −√w_k J_l⁻¹(ω_k) J_r(δ) blocks, so the normal equations
    are 3×3; see ``_reduced_step_impl``). Any other optimistix least-squares solver or
    minimiser (e.g. ``LevenbergMarquardt``, ``BFGS``) gets the N residuals r_k.
    Gauss-Newton converges linearly here, at a rate of about E[θ²]/10 per step: at an RMS
    spread of 0.3 rad, four steps from the quaternion mean reach 1e-10 rad.

    Gradients (w.r.t. the rotations and the weights) use implicit differentiation
    (``optimistix.ImplicitAdjoint``) of the stationarity condition Σ w_k ω_k = 0.

    Arguments:
        R: an `SO3` of batch shape (*b, N), or an `SE3`.
        weights: non-negative weights of shape (*b, N), default uniform.
        solver: an optimistix least-squares solver or minimiser; default
            ``optimistix.GaussNewton(rtol, atol)``.
        init: the start R₀: ``"quaternion"`` (default), ``"chordal"``, or an `SO3` of batch
            shape (*b,). It is held fixed under differentiation (the mean does not depend
            on it).
        max_steps: the solver's step limit (optimistix counts the evaluation at the start:
            ``max_steps=k`` applies at most k − 1 updates).
        rtol, atol: tolerances of the default solver (default 1e-9 in float64, 1e-6 in
            float32; the solve stops once the last step is below them, and the error then
            is about E[θ²]/10 times smaller).
        adjoint: optimistix adjoint, default ``optimistix.ImplicitAdjoint()``.
        throw: passed to optimistix: raise if the solve fails (e.g. runs out of steps).
            Default False: check ``info["converged"]`` instead.
        return_info: also return a dict of arrays of shape (*b,): ``num_steps`` (the
            optimistix step count, which includes the final step that detects
            convergence), ``converged`` (bool) and ``cost`` (Σ w_k θ_k² at the result).
        structured: with a Gauss-Newton solver, use the equivalent 3-residual problem
            (default True); False hands optimistix the N residuals r_k (same iterates,
            autodiff Jacobian and a QR solve: slower, kept for comparison).

    Returns:
        An `SO3` (or `SE3`) of batch shape (*b,); with ``return_info`` a pair (mean, info).
    """
    q, t, is_se3, w = _prepare(R, weights)
    init_mode, q_init = _check_init(init, q)
    rtol, atol = _default_tolerances(q.dtype, rtol, atol)
    if solver is None and adjoint is None:
        # The default configuration is hashable: compile it once per shape.
        kernel = _geodesic_kernel_jit
        rtol, atol = float(rtol), float(atol)
    else:
        kernel = _geodesic_kernel  # optimistix's own filter_jit compiles the solve
    mean, t_mean, info = kernel(
        q,
        w,
        t,
        q_init,
        init_mode=init_mode,
        solver=solver,
        max_steps=max_steps,
        rtol=rtol,
        atol=atol,
        adjoint=adjoint,
        throw=throw,
        structured=structured,
        return_info=return_info,
    )
    out = build_group(mean, t_mean, is_se3)
    return (out, info) if return_info else out


def _manton_kernel(q, w, t, q_init, init_mode, max_steps, tol):
    w, bad = mask_bad_weights(w)
    q = Q.normalize(q)
    q0 = _init_wxyz(init_mode, q_init, q, w)
    wn = w / jnp.sum(w, axis=-1, keepdims=True)

    def step(qm):
        om = Q.qlog(Q.qmul(Q.qconj(qm)[..., None, :], q))
        delta = jnp.matmul(wn[..., None, :], om)[..., 0, :]
        return Q.normalize(Q.qmul(qm, Q.qexp(delta))), jnp.linalg.norm(delta, axis=-1)

    def cond(state):
        i, _, size = state
        return (i < max_steps) & jnp.any(size >= tol)

    def body(state):
        i, qm, _ = state
        qm, size = step(qm)
        return i + 1, qm, jnp.where(bad, jnp.zeros_like(size), size)

    init_size = jnp.full(q.shape[:-2], jnp.inf, q.dtype)
    n, qm, size = jax.lax.while_loop(cond, body, (jnp.asarray(0), q0, init_size))
    info = {"num_steps": n, "converged": size < tol}
    return nan_where(bad, Q.canonical(qm)), _translation_mean(t, w, bad), info


_manton_kernel_jit = jax.jit(_manton_kernel, static_argnames=("init_mode", "max_steps", "tol"))


def manton_mean(
    R,
    weights=None,
    *,
    init: Any = None,
    max_steps: int = 100,
    tol: float | None = None,
    return_info: bool = False,
):
    """Geodesic mean by Manton's fixed point R ← R exp(Σ w_k log(RᵀR_k) / Σ w_k).

    The classic baseline for `geodesic_mean` (Manton 2004): it converges to the unique mean
    when the data lie inside a geodesic ball of radius π/2, linearly, at a rate that
    grows with the spread. A ``lax.while_loop``: it supports ``jit``, ``vmap`` and
    forward-mode differentiation, but not ``jax.grad`` (use `geodesic_mean` for that).

    Arguments:
        R: an `SO3` of batch shape (*b, N), or an `SE3`.
        weights: non-negative weights of shape (*b, N), default uniform.
        init: ``"quaternion"`` (default), ``"chordal"`` or an `SO3` of batch shape (*b,).
        max_steps: the iteration limit.
        tol: stop when every set's step angle is below this (default 1e-12 in float64,
            1e-6 in float32).
        return_info: also return a dict with ``num_steps`` of shape () (iterations run,
            shared by the batch) and ``converged`` of shape (*b,).

    Returns:
        An `SO3` (or `SE3`) of batch shape (*b,); with ``return_info`` a pair (mean, info).
    """
    q, t, is_se3, w = _prepare(R, weights)
    init_mode, q_init = _check_init(init, q)
    if tol is None:
        tol = 1e-12 if jnp.finfo(q.dtype).bits >= 64 else 1e-6
    mean, t_mean, info = _manton_kernel_jit(
        q, w, t, q_init, init_mode=init_mode, max_steps=max_steps, tol=float(tol)
    )
    out = build_group(mean, t_mean, is_se3)
    return (out, info) if return_info else out


def _robust_fixed_point(delta, args):
    """One IRLS / Weiszfeld step in chart coordinates around R₀ (one set)."""
    q0, q, w, threshold, eps, is_l1 = args
    ox, oy, oz, theta2, _, _, _ = _relative_log_soa(Q.qmul(q0, Q.qexp(delta)), q)
    # Double-where: θ = ‖ω‖ has an infinite derivative at 0.
    pos = theta2 > eps * eps
    theta = jnp.where(pos, jnp.sqrt(jnp.where(pos, theta2, jnp.ones_like(theta2))), eps)
    # IRLS weights ψ(θ)/θ (Hartley et al. 2013, §6): Huber min(1, c/θ), L1 1/θ (Weiszfeld).
    u = w * jnp.where(is_l1, 1.0 / theta, jnp.minimum(1.0, threshold / theta))
    body_step = jnp.stack([jnp.sum(u * ox), jnp.sum(u * oy), jnp.sum(u * oz)]) / jnp.sum(u)
    return delta + Q.left_jacobian_inverse(-delta) @ body_step  # J_r⁻¹(δ) = J_l⁻¹(−δ)


def _robust_kernel(q, w, t, q_init, threshold, is_l1, init_mode, max_steps, rtol, atol, throw):
    w, bad = mask_bad_weights(w)
    q = Q.normalize(q)
    eps = jnp.asarray(1e-6 if jnp.finfo(q.dtype).bits >= 64 else 1e-3, q.dtype)
    q0 = jax.lax.stop_gradient(_init_wxyz(init_mode, q_init, q, w))
    batch = q.shape[:-2]
    qf, wf, q0f = _flatten_sets(q, w, q0)
    solver = optx.FixedPointIteration(rtol=np.float64(rtol), atol=np.float64(atol))
    thr = jnp.asarray(threshold, q.dtype)

    def one(a, b, c):
        sol = optx.fixed_point(
            _robust_fixed_point,
            solver,
            jnp.zeros((3,), q.dtype),
            args=(a, b, c, thr, eps, is_l1),
            max_steps=max_steps,
            throw=throw,
        )
        mean = Q.canonical(Q.qmul(a, Q.qexp(sol.value)))
        return mean, sol.stats["num_steps"], sol.result == optx.RESULTS.successful

    mean, steps, ok = jax.vmap(one)(q0f, qf, wf)
    info = {"num_steps": steps.reshape(batch), "converged": ok.reshape(batch)}
    return nan_where(bad, mean.reshape((*batch, 4))), _translation_mean(t, w, bad), info


_robust_kernel_jit = jax.jit(
    _robust_kernel,
    static_argnames=("init_mode", "max_steps", "rtol", "atol", "throw"),
)


def robust_mean(
    R,
    weights=None,
    *,
    loss: str = "huber",
    threshold: float = 0.1,
    init: Any = None,
    max_steps: int = 100,
    rtol: float | None = None,
    atol: float | None = None,
    throw: bool = False,
    return_info: bool = False,
):
    """Robust rotation average: argmin_R Σ w_k ρ(θ(R, R_k)) by IRLS on geodesic distance.

    ``loss="huber"``: ρ(θ) = θ²/2 for θ ≤ c, c(θ − c/2) beyond (c = `threshold`, radians).
    ``loss="l1"``: ρ(θ) = θ, the geodesic median, by the Weiszfeld algorithm on SO(3)
    (Hartley et al. 2013, Alg. 3). Each iteration takes a weighted Manton step with the
    IRLS weights w_k ψ(θ_k)/θ_k. The iteration is an ``optimistix.fixed_point`` in a chart
    around `init`, so gradients come from implicit differentiation (``ImplicitAdjoint``).
    The translations of an `SE3` input are averaged with the given (not the IRLS) weights.
    Distances below a small ε (1e-6 float64, 1e-3 float32) are clamped to ε in the IRLS
    weights, so a mean that lands on a data point stays finite.

    Arguments:
        R: an `SO3` of batch shape (*b, N), or an `SE3`.
        weights: non-negative weights of shape (*b, N), default uniform.
        loss: ``"huber"`` or ``"l1"``.
        threshold: the Huber threshold c in radians (ignored for ``"l1"``).
        init: ``"quaternion"`` (default), ``"chordal"`` or an `SO3` of batch shape (*b,).
        max_steps: the iteration limit.
        rtol, atol: fixed-point tolerances (default 1e-9 float64, 1e-6 float32).
        throw: raise if the iteration does not converge (default False).
        return_info: also return a dict with ``num_steps`` and ``converged``, each (*b,).

    Returns:
        An `SO3` (or `SE3`) of batch shape (*b,); with ``return_info`` a pair (mean, info).
    """
    if loss not in ("huber", "l1"):
        raise ValueError(f"`loss` must be 'huber' or 'l1', got {loss!r}")
    q, t, is_se3, w = _prepare(R, weights)
    init_mode, q_init = _check_init(init, q)
    rtol, atol = _default_tolerances(q.dtype, rtol, atol)
    mean, t_mean, info = _robust_kernel_jit(
        q,
        w,
        t,
        q_init,
        threshold,
        jnp.asarray(loss == "l1"),  # traced: both losses share one compiled program
        init_mode=init_mode,
        max_steps=max_steps,
        rtol=float(rtol),
        atol=float(atol),
        throw=throw,
    )
    out = build_group(mean, t_mean, is_se3)
    return (out, info) if return_info else out
