"""Fitting a uniform cubic cumulative B-spline to timed poses by nonlinear least squares.

The objective, over the control points R_k (and p_k for SE(3)):

    Σ_n ‖log(R(t_n)⁻¹ R_n)‖²/σ_R² + ‖p(t_n) − p_n‖²/σ_p²  +  λ_α ∫‖α‖² dt + λ_a ∫‖a‖² dt,

with α the body angular acceleration and a the linear acceleration of the spline; the
integrals use Gauss–Legendre quadrature with two points per knot interval (exact for the
translation part, whose acceleration is linear in each interval).

The default solver is `splines.banded_lm.BandedLevenbergMarquardt`. Each residual depends
on the four control points of its knot interval, so with blocks of three control points
the Gauss–Newton normal equations are block tridiagonal; the rotation terms depend on the
control rotations only and the translation terms (an R³ cubic B-spline, linear in the
control translations) on the control translations only, so they form two independent
block-tridiagonal systems, solved together. The rotation residuals and their Jacobians are
written in closed form (the rate recursion of Sommer et al. 2020, differentiated with the
right Jacobian of the exponential map) for all samples and quadrature points at once, in
a scan whose body is compiled once, so the compiled program stays small. Problem sizes
are padded to power-of-two classes (masked), so fits whose numbers of samples and of
control points fall in the same classes share one compiled program.

Any optimistix least-squares solver can be passed instead (``solver=``); it minimises the
same objective, written with the public `CumulativeBSpline` methods, with a dense Jacobian.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

import lie
from lie import kinematics
from lie import quaternion as quat
from lie.compilation import kernel

from .banded_lm import (
    BandedLevenbergMarquardt,
    Linearisation,
    LMState,
    least_squares,
)
from .bspline import CumulativeBSpline

__all__ = ["FitInfo", "FitProgress", "fit_bspline"]


class FitInfo(NamedTuple):
    """What the solver reports.

    Attributes:
        num_steps: solver steps taken (integer array).
        converged: whether the solver's convergence test ended the run and the result is
            finite (boolean array).
        cost: the final value of the objective (the sum of squared residuals).
    """

    num_steps: Int[Array, ""]
    converged: Bool[Array, ""]
    cost: Float[Array, ""]


class FitProgress(NamedTuple):
    """What `fit_bspline`'s progress callback receives after each solver step.

    Attributes:
        step: steps so far (one linearisation each).
        cost: the best value of the objective so far.
        step_size: max |δ| of the next step (radians: rotation steps of the control points).
        damping: the Levenberg–Marquardt damping μ of the next step.
        accepted: whether the point just evaluated lowered the cost.
    """

    step: int
    cost: float
    step_size: float
    damping: float
    accepted: bool


# Gauss–Legendre nodes on [0, 1] (two points; each weight 1/2).
_GL_NODES = (0.5 - 0.5 / math.sqrt(3.0), 0.5 + 0.5 / math.sqrt(3.0))
_GL_WEIGHT = 0.5


def _cumulative_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """λ_j(u), λ̇_j(u), λ̈_j(u) of the cumulative cubic basis, each (*S, 3) (float64).

    λ₁ = (5 + 3u − 3u² + u³)/6, λ₂ = (1 + 3u + 3u² − 2u³)/6, λ₃ = u³/6 (Kim, Kim & Shin
    1995); derivatives with respect to u.
    """
    u2, u3 = u * u, u * u * u
    lam = np.stack([5 + 3 * u - 3 * u2 + u3, 1 + 3 * u + 3 * u2 - 2 * u3, u3], axis=-1) / 6
    dlam = np.stack([3 - 6 * u + 3 * u2, 3 + 6 * u - 6 * u2, 3 * u2], axis=-1) / 6
    ddlam = np.stack([-6 + 6 * u, 6 - 12 * u, 6 * u], axis=-1) / 6
    return lam, dlam, ddlam


def _size_class(n: int, minimum: int) -> int:
    """The smallest power of two ≥ max(n, minimum): padding below 2×, few compilations."""
    return 1 << max(int(n), minimum - 1).bit_length() if n > minimum else minimum


# ---------------------------------------------------------------------------------------
# Input validation (concrete values; fit_bspline runs on the host and compiles its solver).


def _first_bad(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask.reshape(mask.shape[0], -1).any(axis=-1))[0])


def _positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"`{name}` must be a positive number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"`{name}` must be positive and finite, got {value!r}")
    return v


def _smoothness(value) -> tuple[float, float]:
    try:
        lam_r, lam_p = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(
            f"`smoothness` must be a pair (λ_α, λ_a) of non-negative numbers, got {value!r}"
        ) from None
    for name, v in (("smoothness[0] (λ_α)", lam_r), ("smoothness[1] (λ_a)", lam_p)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"`{name}` must be non-negative and finite, got {v!r}")
    return lam_r, lam_p


def _check_inputs(times, poses, knot_spacing, max_steps):
    """The validated inputs, on the host in float64: (times (N,), quaternions (N, 4),
    translations (N, 3) or None, knot spacing, max_steps)."""
    if not isinstance(poses, lie.Group) or len(poses.batch_shape) != 1:
        raise ValueError(f"`poses` must be an SE3 or SO3 of batch shape (N,), got {poses!r}")
    rotation, translation = poses.parts()
    for leaf in (rotation.wxyz, translation):
        if leaf is not None and not lie.checks.is_concrete(leaf):
            raise TypeError(
                "fit_bspline runs its own compiled solver and needs concrete `poses`: call "
                "it outside jit/vmap/grad"
            )
    if not lie.checks.is_concrete(times):
        raise TypeError("fit_bspline needs concrete `times`: call it outside jit/vmap/grad")
    n = poses.batch_shape[0]
    t_in = np.asarray(times)
    if t_in.dtype.kind not in "fiu":
        raise ValueError(f"`times` must be real numbers (seconds), got dtype {t_in.dtype}")
    t = t_in.astype(np.float64)
    if t.shape != (n,):
        raise ValueError(f"`times` must have shape ({n},) to match `poses`, got {t.shape}")
    if n < 2:
        raise ValueError(f"fit_bspline needs at least two samples, got {n}")
    bad = ~np.isfinite(t)
    if bad.any():
        i = _first_bad(bad)
        raise ValueError(f"`times` must be finite: times[{i}] = {float(t[i])!r}")
    down = np.flatnonzero(t[1:] < t[:-1])
    if down.size:
        i = int(down[0]) + 1
        raise ValueError(
            f"`times` must be sorted (non-decreasing): times[{i}] = {float(t[i])!r} < "
            f"times[{i - 1}] = {float(t[i - 1])!r}"
        )
    dt = _positive("knot_spacing", knot_spacing)
    if t_in.dtype.kind == "f":
        # Times that arrive rounded (e.g. float32 epoch seconds) cannot be repaired here.
        ulp = float(np.spacing(np.max(np.abs(t_in)).astype(t_in.dtype)))
        if ulp > 1e-3 * dt:
            raise ValueError(
                f"`times` ({t_in.dtype}) resolve only {ulp:.3g} s at |t| = "
                f"{float(np.max(np.abs(t))):.6g} s, too coarse for knot_spacing = {dt:g}: "
                "pass float64 times (e.g. a numpy array) or offsets from a reference time"
            )
    if not t[-1] > t[0]:
        raise ValueError(f"`times` must span a positive interval, all are {float(t[0])!r}")
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)):
        raise ValueError(f"`max_steps` must be a positive integer, got {max_steps!r}")
    if max_steps < 1:
        raise ValueError(f"`max_steps` must be a positive integer, got {max_steps!r}")
    q = np.asarray(rotation.wxyz, np.float64)
    p = None if translation is None else np.asarray(translation, np.float64)
    for name, x in (("poses (rotation quaternions)", q), ("poses (translations)", p)):
        if x is None:
            continue
        bad = ~np.isfinite(x)
        if bad.any():
            i = _first_bad(bad)
            raise ValueError(f"`{name}` must be finite: element {i} is {x[i].tolist()}")
    norm = np.linalg.norm(q, axis=-1)
    if not np.all(norm > 0):
        i = _first_bad(~(norm > 0))
        raise ValueError(f"`poses` holds a zero quaternion at index {i}")
    if lie.checks.is_enabled():
        lie.checks.check_group(poses, "poses")
    return t, q, p, dt, int(max_steps)


# ---------------------------------------------------------------------------------------
# The model: residuals and their Jacobians in closed form.
#
# Control point k holds the rotation R_k (a unit quaternion) and, for SE(3), p_k. Every
# evaluation point e (a sample or a quadrature point) lies in knot interval i at u ∈ [0, 1]
# and depends on control points i … i + 3 only. With the increments
# d_j = log(R_{i+j−1}⁻¹ R_{i+j}) and A_j = exp(λ_j d_j) (j = 1, 2, 3),
#
#   R(u) = R_i A₁ A₂ A₃,   and (Sommer et al. 2020) from ω = ω̇ = 0, for j = 1, 2, 3:
#   ω ← A_jᵀ ω + λ̇_j d_j,   ω̇ ← A_jᵀ ω̇ + λ̈_j d_j + ω × (λ̇_j d_j)   (per unit u).
#
# Perturbing the control rotations on the right, R_k exp(δ_k), moves d_j by
# Δd_j = J_r⁻¹(d_j) δ_{i+j} − J_l⁻¹(d_j) δ_{i+j−1} and A_j to A_j exp(T_j) with
# T_j = λ_j J_r(λ_j d_j) Δd_j; so R(u) moves to R(u) exp(E) with E ← A_jᵀ E + T_j (from
# E = δ_i), Δ(A_jᵀ v) = A_jᵀ Δv + [A_jᵀ v]× T_j, and the data residual r = log(R(u)⁻¹ R_n)
# by −J_l⁻¹(r) E. Each point's Jacobian is 3 × 12 (four control points × three
# components), carried through the recursion as a matrix. The recursion runs as a scan of
# four stages whose body is compiled once: stage j < 3 takes the log of the increment d_j,
# the last stage (λ = 0, so it leaves the recursion unchanged) the log of the data
# residual, so one log, one J_l⁻¹, one exp and one J_r serve the whole model.


class _Data(NamedTuple):
    """The evaluation points (samples, then quadrature points; padded and masked), packed
    into few arrays (each input array of the compiled loop costs a copy there)."""

    segment: Int[Array, " p"]  # knot interval i of each point
    basis: Float[Array, "3 4 p"]  # λ_j, λ̇_j, λ̈_j (j = 1, 2, 3) and a zero row (last stage)
    points: Float[Array, "p 17"]  # see the properties
    pinned: Float[Array, "nb 9"]  # 1 for the unknowns of padding control points, else 0

    @property
    def rotation(self) -> Array:
        """The observed rotation, (P, 4) (identity at quadrature points)."""
        return self.points[:, 0:4]

    @property
    def w_rotation(self) -> Array:
        """1/σ_R at samples, else 0; (P,)."""
        return self.points[:, 4]

    @property
    def w_angular(self) -> Array:
        """√(λ_α w_q dt)/dt² at quadrature points, else 0; (P,)."""
        return self.points[:, 5]

    @property
    def translation_rows(self) -> Array:
        """The weighted position and acceleration rows of control translations i … i + 3,
        (P, 2, 4)."""
        return self.points[:, 6:14].reshape(-1, 2, 4)

    @property
    def translation_target(self) -> Array:
        """The weighted observed translation (P, 3) (zero at quadrature points)."""
        return self.points[:, 14:17]


# Tangent matrices are stored by columns: (P, 12, 3) holds the 12 columns (control point
# column // 3, component column % 3) of a 3 × 12 Jacobian, so that rotations, cross
# products and the J_r maps of `lie.kinematics` act on them as on batches of vectors;
# 3 × 3 matrices likewise, m[..., k, :] = M e_k.
_E0 = np.eye(12, 3)  # E = δ_i: the identity in the first control point's columns


def _mm(a: Array, b: Array) -> Array:
    """The product AB of matrices stored by columns, (…, n, 3) = A (…, 3, 3) · B (…, n, 3)."""
    return (
        b[..., 0:1] * a[..., 0, None, :]
        + b[..., 1:2] * a[..., 1, None, :]
        + (b[..., 2:3] * a[..., 2, None, :])
    )


def _rotation_residuals(q: Array, data: _Data) -> tuple[Array, Array]:
    """Weighted rotation residuals (P, 6) and their Jacobians by columns (P, 12, 6).

    Residuals 0–2: log(R(u)⁻¹R_n)·w_rotation; 3–5: α·w_angular (α per unit u: the weight
    carries 1/dt²). Columns: the δ of control points i … i + 3.
    """
    seg = data.segment
    p_count, dtype = seg.shape[0], q.dtype
    units = jnp.broadcast_to(jnp.eye(3, dtype=dtype), (p_count, 2, 3, 3))
    blocks = jnp.arange(4)
    # Stage j (j < 3) relates control points i + j and i + j + 1; the last stage relates the
    # spline's value (the recursion's product) and the observation.
    ends = jnp.concatenate([q[seg[None, :] + jnp.arange(1, 4)[:, None]], data.rotation[None]])

    def stage(carry, xs):
        rot, start, state, _, _ = carry
        j, end, lam, dlam, ddlam = xs
        d = quat.log_relative(jnp.where(j == 3, rot, start), end)  # d_j, or r at the end
        # J_r⁻¹(d) and J_l⁻¹(d) = J_r⁻¹(−d) by columns, in one call.
        jinv = kinematics.jr_inv_apply(jnp.stack([d, -d], axis=1)[:, :, None, :], units)
        jl_inv = jinv[:, 1]
        # Δd_j = J_r⁻¹(d) δ_{j+1} − J_l⁻¹(d) δ_j, then T_j = λ J_r(λd) Δd_j.
        to = (blocks == j + 1).astype(dtype)[None, :, None, None]
        frm = (blocks == j).astype(dtype)[None, :, None, None]
        dd = (to * jinv[:, None, 0] - frm * jl_inv[:, None]).reshape(p_count, 12, 3)
        x = lam[:, None] * d
        t = lam[:, None, None] * kinematics.jr_apply(x[:, None, :], dd)
        a = quat.exp(x)
        # A_jᵀ applied to E, ∂ω, ∂ω̇, ω and ω̇ at once.
        turned = quat.rotate_inverse(a[:, None, :], state)
        e, dw, dacc = turned[:, 0:12], turned[:, 12:24], turned[:, 24:36]
        w, acc = turned[:, 36], turned[:, 37]
        vel = dlam[:, None] * d
        dvel = dlam[:, None, None] * dd
        e = e + t
        dw = dw + jnp.cross(w[:, None], t) + dvel
        dacc = dacc + jnp.cross(acc[:, None], t)
        w = w + vel
        acc = acc + ddlam[:, None] * d + jnp.cross(w, vel)
        dacc = (
            dacc
            + ddlam[:, None, None] * dd
            + jnp.cross(w[:, None], dvel)
            - jnp.cross(vel[:, None], dw)
        )
        state = jnp.concatenate([e, dw, dacc, w[:, None], acc[:, None]], axis=1)
        return (quat.multiply(rot, a), end, state, d, jl_inv), None

    state0 = jnp.zeros((p_count, 38, 3), dtype).at[:, :12].set(jnp.asarray(_E0, dtype))
    vec = jnp.zeros((p_count, 3), dtype)
    init = (q[seg], q[seg], state0, vec, jnp.zeros((p_count, 3, 3), dtype))
    xs = (jnp.arange(4), ends, data.basis[0], data.basis[1], data.basis[2])
    (_, _, state, r, jl_inv_r), _ = jax.lax.scan(stage, init, xs)
    e, dacc, acc = state[:, 0:12], state[:, 24:36], state[:, 37]
    dr = -_mm(jl_inv_r, e)  # ∂r = −J_l⁻¹(r) E
    w_r, w_a = data.w_rotation[:, None], data.w_angular[:, None]
    res = jnp.concatenate([w_r * r, w_a * acc], axis=-1)
    jac = jnp.concatenate([w_r[..., None] * dr, w_a[..., None] * dacc], axis=-1)
    return res, jac


def _translation_residuals(p: Array, data: _Data) -> Array:
    """Weighted translation residuals (P, 6): position (0–2) and acceleration (3–5). They
    are linear in the control translations i … i + 3 (`translation_jacobian`)."""
    local = p[data.segment[:, None] + jnp.arange(4)[None, :]]  # (P, 4, 3)
    fit = jnp.sum(data.translation_rows[..., None] * local[:, None], axis=2)  # (P, 2, 3)
    return jnp.concatenate([fit[:, 0] - data.translation_target, fit[:, 1]], axis=-1)


def _normal_equations(res: Array, jac: Array, segment: Array, n_blocks: int):
    """Sums per-point JᵀJ, Jᵀr and rᵀr into block-tridiagonal form.

    Arguments:
        res: residuals (P, B, 6) of B independent parts (rotation, translation).
        jac: their Jacobians by columns (P, B, 12, 6): the 3 unknowns of 4 control points.
        segment: the knot interval of each point, (P,).
        n_blocks: nb; blocks hold three control points (9 unknowns).

    Returns:
        (diagonal, upper, gradient, cost), shapes (nb, B, 9, 9), (nb, B, 9, 9), (nb, B, 9)
        and ().
    """
    # [J | r]ᵀ[J | r] per point holds JᵀJ, Jᵀr and rᵀr: one product, one scatter.
    ext = jnp.concatenate([jac, res[:, :, None, :]], axis=2)  # (P, B, 13, 6)
    h = jnp.einsum("pbar,pbcr->pbac", ext, ext)
    h = jax.ops.segment_sum(h, segment, num_segments=3 * n_blocks)  # (3nb, B, 13, 13)
    cost = jnp.sum(h[:, :, 12, 12])
    # Interval 3s + r touches control points 3s + r … 3s + r + 3, inside blocks s and s + 1:
    # its 12 × 12 block sits at offset 3r of the 18 × 18 window of blocks (s, s + 1).
    h = h.reshape((n_blocks, 3, *h.shape[1:]))
    none = (0, 0)
    win_h = jnp.zeros((n_blocks, h.shape[2], 18, 18), h.dtype)
    win_g = jnp.zeros((n_blocks, h.shape[2], 18), h.dtype)
    for r in range(3):
        win_h = win_h + jnp.pad(
            h[:, r, :, :12, :12], (none, none, (3 * r, 6 - 3 * r), (3 * r, 6 - 3 * r))
        )
        win_g = win_g + jnp.pad(h[:, r, :, :12, 12], (none, none, (3 * r, 6 - 3 * r)))
    # The window's lower-right quarter belongs to the next block's diagonal.
    diag = win_h[:, :, :9, :9] + jnp.pad(win_h[:-1, :, 9:, 9:], ((1, 0), none, none, none))
    grad = win_g[:, :, :9] + jnp.pad(win_g[:-1, :, 9:], ((1, 0), none, none))
    return diag, win_h[:, :, :9, 9:], grad, cost


class _SplineProblem(NamedTuple):
    """The fit as a `splines.banded_lm.BandedProblem`.

    y = (control quaternions (M', 4), control translations (M', 3)); the step space is
    (nb, B, 9): part 0 the rotation steps, part 1 (SE(3) only) the translation steps. The
    two parts share no residual, so their block-tridiagonal systems are independent.
    """

    n_blocks: int
    se3: bool

    def linearise(self, y, data: _Data) -> Linearisation:
        q, p = y
        res, jac = _rotation_residuals(q, data)
        if self.se3:
            res = jnp.stack([res, _translation_residuals(p, data)], axis=1)
            # Column (m, a), residual (k, x): rows[k, m] δ_ax; constant.
            rows = data.translation_rows.transpose(0, 2, 1)[:, :, None, :, None]
            eye = jnp.eye(3, dtype=q.dtype)[None, None, :, None, :]
            jac = jnp.stack([jac, (rows * eye).reshape(-1, 12, 6)], axis=1)
        else:
            res, jac = res[:, None], jac[:, None]
        diag, upper, grad, cost = _normal_equations(res, jac, data.segment, self.n_blocks)
        # Padding control points see no residual: an identity block keeps their step zero.
        eye = jnp.eye(9, dtype=diag.dtype)[None, None]
        diag = diag + data.pinned[:, None, :, None] * eye
        return Linearisation(diag, upper, grad, cost)

    def retract(self, y, step: Array, data: _Data):
        q, p = y
        m = q.shape[0]
        d_rot = step[:, 0].reshape(m, 3)
        # q ⊗ (1, δ/2), normalised: the derivative of q ⊗ exp(δ) at δ = 0, without an exp.
        one = jnp.ones_like(d_rot[:, :1])
        q = quat.normalize(quat.multiply(q, jnp.concatenate([one, 0.5 * d_rot], axis=-1)))
        if self.se3:
            p = p + step[:, 1].reshape(m, 3)
        return q, p


# Progress callbacks are looked up by a traced token, so a new callback does not recompile.
_CALLBACKS: dict[int, Callable[[FitProgress], None]] = {}
_TOKENS = itertools.count()


def _report(token, step, cost, step_size, damping, accepted):
    callback = _CALLBACKS.get(int(token))
    if callback is not None:
        callback(
            FitProgress(int(step), float(cost), float(step_size), float(damping), bool(accepted))
        )


def _solve(q0, p0, data, settings, token, *, n_blocks: int, se3: bool, report: bool):
    """The compiled fit: Levenberg–Marquardt from (q0, p0) on `data`."""
    rtol, atol, damping, max_steps = settings
    solver = BandedLevenbergMarquardt(rtol=rtol, atol=atol, initial_damping=damping)
    progress = None
    if report:

        def progress(s: LMState) -> None:
            jax.debug.callback(
                _report, token, s.num_steps, s.cost, s.step_size, s.damping, s.accepted
            )

    sol = least_squares(_SplineProblem(n_blocks, se3), solver, (q0, p0), data, max_steps, progress)
    q, p = sol.value
    return q, p, FitInfo(sol.num_steps, sol.converged, sol.cost)


_STATIC = ("n_blocks", "se3", "report")
#: `_solve` compiled as a solver program (`lie.compilation`).
_run = kernel(_solve, static_argnames=_STATIC, solver=True)


def _device(x, dtype) -> Array:
    """A host value as a device array of `dtype` (`jax.device_put` of a numpy array: unlike
    `jnp.asarray`, it compiles nothing, whatever the shape)."""
    return jax.device_put(np.asarray(x, dtype=jnp.dtype(dtype)))


def _prepare(t, q, p, dt, sigma_r, sigma_p, lam_r, lam_p, dtype):
    """Host-side setup in float64: knot intervals, basis values, weights and the initial
    control points, padded to the size classes. Returns (M, nb, q0, p0, data)."""
    n = t.shape[0]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    rel = t - t[0]
    m = math.ceil(rel[-1] / dt * (1 + 1e-9)) + 3
    n_blocks = -(-_size_class(m, 16) // 3)
    m_pad = 3 * n_blocks
    n_pad = _size_class(n, 16)
    k = 2 * (m - 3)  # quadrature points: two per knot interval of the valid range
    count = n_pad + 2 * m_pad
    s = rel / dt
    seg = np.zeros(count, np.int32)
    u = np.zeros(count)
    seg[:n] = np.clip(np.floor(s), 0, m - 4).astype(np.int32)
    u[:n] = s - seg[:n]
    seg[n_pad : n_pad + k] = np.repeat(np.arange(m - 3), 2)
    u[n_pad : n_pad + k] = np.tile(np.asarray(_GL_NODES), m - 3)
    lam, dlam, ddlam = (np.concatenate([x.T, np.zeros((1, count))]) for x in _cumulative_basis(u))
    sample = np.zeros(count)
    sample[:n] = 1.0
    quad = np.zeros(count)
    quad[n_pad : n_pad + k] = math.sqrt(_GL_WEIGHT * dt) / dt**2
    rot = np.zeros((count, 4))
    rot[:, 0] = 1.0
    rot[:n] = q
    # Translation rows: p(u) = Σ_m b_m p_{i+m} with b = (1 − λ₁, λ₁ − λ₂, λ₂ − λ₃, λ₃), and
    # its second derivative with the λ̈'s; weighted by 1/σ_p and √(λ_a w_q dt)/dt².
    b = np.concatenate([np.ones((1, count)), lam[:3]]) - lam
    bdd = np.concatenate([np.zeros((1, count)), ddlam[:3]]) - ddlam
    rows = np.zeros((count, 2, 4))
    target = np.zeros((count, 3))
    if p is not None:
        rows[:, 0] = (sample / sigma_p)[:, None] * b.T
        rows[:, 1] = (quad * math.sqrt(lam_p))[:, None] * bdd.T
        target[:n] = p / sigma_p
    # Initial control points: the sample nearest to the centre of each control point's
    # support, (k − 1)·dt after the first sample; padding repeats the last one.
    centres = (np.arange(m) - 1.0) * dt
    nearest = np.clip(np.searchsorted(rel, centres), 0, n - 1)
    nearest = np.concatenate([nearest, np.full(m_pad - m, nearest[-1])])
    q0 = q[nearest]
    p0 = np.zeros((m_pad, 3)) if p is None else p[nearest]

    def arr(x):
        return _device(x, dtype)

    pinned = (np.repeat(np.arange(m_pad), 3) >= 3 * m).reshape(n_blocks, 9)
    points = np.concatenate(
        [
            rot,
            (sample / sigma_r)[:, None],
            (quad * math.sqrt(lam_r))[:, None],
            rows.reshape(count, 8),
            target,
        ],
        axis=1,
    )
    data = _Data(
        segment=_device(seg, np.int32),
        basis=arr(np.stack([lam, dlam, ddlam])),
        points=arr(points),
        pinned=arr(pinned),
    )
    return m, n_blocks, arr(q0), arr(p0), data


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
    verbose: bool = False,
    callback: Callable[[FitProgress], None] | None = None,
):
    """Fits a uniform cubic cumulative B-spline to timed poses.

    Minimises Σ_n ‖log(R(t_n)⁻¹R_n)‖²/σ_R² + ‖p(t_n) − p_n‖²/σ_p²
    + λ_α ∫‖α‖² dt + λ_a ∫‖a‖² dt over the control points (α: body angular acceleration,
    a: linear acceleration; two Gauss–Legendre points per knot interval).

    The default solver is `splines.banded_lm.BandedLevenbergMarquardt` (Levenberg–Marquardt
    on block-tridiagonal normal equations, stopping tolerances ``lie.tolerance(dtype,
    "solve")``). It compiles once per dtype, pose type and size class: the numbers of
    samples and of control points rounded up to powers of two (padding is masked); the
    σ's, λ's, knot spacing and step limit are traced values. Times are handled in float64
    on the host, as offsets from the first time (positions likewise, from the first
    position), so epoch-scale times and large coordinates keep their precision in float32.

    Arguments:
        times: sample times in seconds, shape (N,): finite, sorted (non-decreasing:
            repeated times are allowed) and spanning a positive interval. Any real array;
            float64 keeps epoch-scale times exact (a float32 array too coarse for the knot
            spacing is refused).
        poses: an `SE3` (or `SO3`) of batch shape (N,), N ≥ 2, finite.
        knot_spacing: the spacing dt of the control points, seconds (> 0). The spline has
            M = ⌈(t_N − t_1)/dt⌉ + 3 control points and is valid on [t_1, t_1 + (M−3)·dt].
        rotation_sigma: σ_R, the expected rotation noise, radians (> 0).
        translation_sigma: σ_p, the expected position noise, in the poses' units (> 0).
        smoothness: (λ_α, λ_a) ≥ 0, the weights of ∫‖α‖² (rad²/s³) and ∫‖a‖² (units²/s³).
        solver: None for the default solver, or any optimistix least-squares solver (e.g.
            ``optimistix.LevenbergMarquardt(rtol=1e-9, atol=1e-9)``), which minimises the
            same objective with a dense Jacobian (practical for small problems only).
        max_steps: the step limit, a positive integer.
        throw: raise a `RuntimeError` when the solver has not converged (an optimistix
            solver raises its own error).
        verbose: print one line per step of the default solver (step, cost, step size,
            damping).
        callback: called with a `FitProgress` after each step of the default solver, from
            inside the compiled loop (`jax.debug.callback`). Without `verbose` and
            `callback` the loop contains no callback.

    Returns:
        (spline, info): the fitted `CumulativeBSpline` (SE3 or SO3 control points, t0 the
        first time) and a `FitInfo` (solver steps, whether it converged, the final cost).

    Raises:
        ValueError: a bad shape or value, naming the argument (and the first bad index).
        TypeError: traced inputs (fit_bspline runs on the host and cannot be traced).
    """
    t, q, p, dt, max_steps = _check_inputs(times, poses, knot_spacing, max_steps)
    sigma_r = _positive("rotation_sigma", rotation_sigma)
    sigma_p = _positive("translation_sigma", translation_sigma)
    lam_r, lam_p = _smoothness(smoothness)
    dtype = poses.dtype
    if solver is not None:
        if verbose or callback is not None:
            raise ValueError(
                "`verbose` and `callback` report the default solver's steps; an optimistix "
                "solver reports through its own `verbose` option"
            )
        return _fit_optimistix(
            t, poses, dt, sigma_r, sigma_p, lam_r, lam_p, solver, max_steps, throw
        )
    p_ref = None if p is None else p[0]
    m, n_blocks, q0, p0, data = _prepare(
        t, q, None if p is None else p - p_ref, dt, sigma_r, sigma_p, lam_r, lam_p, dtype
    )
    tol = lie.tolerance(dtype, "solve")
    settings = (
        _device(tol, dtype),
        _device(tol, dtype),
        _device(1e-3, dtype),
        _device(max_steps, np.int32),
    )
    reporters = [c for c in (callback, _print_progress if verbose else None) if c is not None]
    token = next(_TOKENS)
    if reporters:

        def report(progress: FitProgress) -> None:
            for c in reporters:
                c(progress)

        _CALLBACKS[token] = report
    try:
        q_fit, p_fit, info = _run(
            q0,
            p0,
            data,
            settings,
            _device(token, np.int32),
            n_blocks=n_blocks,
            se3=p is not None,
            report=bool(reporters),
        )
        # Blocks until the loop (and its callbacks) has finished.
        q_np = np.asarray(q_fit)[:m]
        p_np = np.asarray(p_fit)[:m]
    finally:
        _CALLBACKS.pop(token, None)
    rotation = lie.SO3(_device(q_np, dtype))
    control = rotation if p is None else lie.SE3(rotation, _device(p_np + p_ref, dtype))
    spline = CumulativeBSpline(control, float(t[0]), dt)
    if throw and not bool(info.converged):
        raise RuntimeError(
            f"fit_bspline did not converge in {int(info.num_steps)} steps (cost "
            f"{float(info.cost):.6g}): raise max_steps, or check the inputs and weights"
        )
    return spline, info


def _print_progress(p: FitProgress) -> None:
    note = "" if p.accepted else " (rejected: damping raised)"
    print(
        f"fit_bspline step {p.step}: cost {p.cost:.9g}, step {p.step_size:.3g}, "
        f"damping {p.damping:.3g}{note}",
        flush=True,
    )


# ---------------------------------------------------------------------------------------
# The optimistix path: the same objective through the public spline, dense Jacobian.


def _control(init, step):
    rot, trans = init.parts()
    d_rot, d_trans = step
    rot = lie.SO3(quat.multiply(rot.wxyz, quat.exp(d_rot)))
    return type(init).from_parts(rot, None if trans is None else trans + d_trans)


def _residuals(step, args):
    """The objective's weighted residuals through `CumulativeBSpline`'s public methods.

    `args` = (init, t, poses, dt, s, w_q, σ_R, σ_p, λ_α, λ_a): t and s are offsets from the
    first time (the spline's t0 is 0 here), w_q the quadrature weights (seconds).
    """
    init, t, poses, dt, s, w_q, sigma_r, sigma_p, lam_r, lam_p = args
    spline = CumulativeBSpline(_control(init, step), 0.0, dt)
    fit_rot, fit_trans = spline.evaluate(t).parts()
    data_rot, data_trans = poses.parts()
    out = [
        quat.log_relative(fit_rot.wxyz, data_rot.wxyz) / sigma_r,
        jnp.sqrt(lam_r * w_q)[:, None] * spline.angular_acceleration(s),
    ]
    if fit_trans is not None:
        out.append((fit_trans - data_trans) / sigma_p)
        out.append(jnp.sqrt(lam_p * w_q)[:, None] * spline.linear_acceleration(s))
    return tuple(out)


def _residual_args(t, poses, dt, sigma_r, sigma_p, lam_r, lam_p, init):
    """`_residuals`' args for a spline of len(init) control points starting at t[0]."""
    dtype = poses.dtype
    seg = np.arange(init.batch_shape[0] - 3)
    s = ((seg[:, None] + np.asarray(_GL_NODES)[None, :]) * dt).ravel()
    w_q = np.full(s.shape, _GL_WEIGHT * dt)
    return (
        init,
        jnp.asarray(t - t[0], dtype),
        poses,
        jnp.asarray(dt, dtype),
        jnp.asarray(s, dtype),
        jnp.asarray(w_q, dtype),
        jnp.asarray(sigma_r, dtype),
        jnp.asarray(sigma_p, dtype),
        jnp.asarray(lam_r, dtype),
        jnp.asarray(lam_p, dtype),
    )


@functools.partial(kernel, static_argnums=(2, 3, 4))
def _optimistix_solve(step0, args, solver, max_steps: int, throw: bool):
    """`optimistix.least_squares` on `_residuals`, one compiled program per solver (equal
    solvers hash equal), step limit, `throw` and shapes."""
    import optimistix as optx  # here only: it adds ~0.13 s to `import splines`

    sol: Any = optx.least_squares(
        _residuals, solver, step0, args=args, max_steps=max_steps, throw=throw
    )
    cost = jnp.sum(jnp.stack([jnp.sum(r * r) for r in _residuals(sol.value, args)]))
    finite = jnp.isfinite(cost)
    for leaf in jax.tree_util.tree_leaves(sol.value):
        finite = finite & jnp.all(jnp.isfinite(leaf))
    ok = (sol.result == optx.RESULTS.successful) & finite
    return sol.value, FitInfo(sol.stats["num_steps"], ok, cost)


def _fit_optimistix(t, poses, dt, sigma_r, sigma_p, lam_r, lam_p, solver, max_steps, throw):
    n = t.shape[0]
    rel = t - t[0]
    m = math.ceil(rel[-1] / dt * (1 + 1e-9)) + 3
    nearest = np.clip(np.searchsorted(rel, (np.arange(m) - 1.0) * dt), 0, n - 1)
    init = poses[jnp.asarray(nearest)]
    args = _residual_args(t, poses, dt, sigma_r, sigma_p, lam_r, lam_p, init)
    dtype = poses.dtype
    step0 = (jnp.zeros((m, 3), dtype), jnp.zeros((m, 3), dtype))
    step, info = _optimistix_solve(step0, args, solver, max_steps, throw)
    control = _control(init, step)
    return CumulativeBSpline(control, float(t[0]), dt), info
