"""The objective of `splines.fit_bspline`: its data, residuals, Jacobians and normal equations.

Over the control points R_k (and p_k for SE(3)) of a uniform cubic cumulative B-spline:

    Σ_n ‖log(R(t_n)⁻¹ R_n)‖²/σ_R² + ‖p(t_n) − p_n‖²/σ_p²  +  λ_α ∫‖α‖² dt + λ_a ∫‖a‖² dt,

α the body angular acceleration and a the linear acceleration of the spline; the
integrals by Gauss–Legendre quadrature with two points per knot interval (exact for the
translation part, whose acceleration is linear in each interval).

Two forms of it:

- the closed-form model (`prepare`, `SplineProblem`): the samples and quadrature points
  packed into a `Data`, padded to size classes, the residuals and their Jacobians in
  closed form and the Gauss–Newton normal equations in block-tridiagonal form, for
  `splines.banded_lm.BandedLevenbergMarquardt`;
- the dense form (`residuals`, `residual_args`): the same residuals through the public
  `CumulativeBSpline` methods, for any optimistix least-squares solver.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

import lie
from lie import kinematics
from lie import quaternion as quat

from ._banded import Linearisation, mm
from .bspline import CumulativeBSpline


class Weights(NamedTuple):
    """The objective's settings (host floats): knot spacing dt (s), σ_R, σ_p, λ_α, λ_a."""

    dt: float
    sigma_r: float
    sigma_p: float
    lam_r: float
    lam_p: float


# Gauss–Legendre nodes on [0, 1] (two points; each weight 1/2).
GL_NODES = (0.5 - 0.5 / math.sqrt(3.0), 0.5 + 0.5 / math.sqrt(3.0))
GL_WEIGHT = 0.5


def cumulative_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """λ_j(u), λ̇_j(u), λ̈_j(u) of the cumulative cubic basis, each (*S, 3) (float64).

    λ₁ = (5 + 3u − 3u² + u³)/6, λ₂ = (1 + 3u + 3u² − 2u³)/6, λ₃ = u³/6 (Kim, Kim & Shin
    1995); derivatives with respect to u.
    """
    u2, u3 = u * u, u * u * u
    lam = np.stack([5 + 3 * u - 3 * u2 + u3, 1 + 3 * u + 3 * u2 - 2 * u3, u3], axis=-1) / 6
    dlam = np.stack([3 - 6 * u + 3 * u2, 3 + 6 * u - 6 * u2, 3 * u2], axis=-1) / 6
    ddlam = np.stack([-6 + 6 * u, 6 - 12 * u, 6 * u], axis=-1) / 6
    return lam, dlam, ddlam


def size_class(n: int, minimum: int) -> int:
    """The smallest power of two ≥ max(n, minimum): padding below 2×, few compilations."""
    return 1 << max(int(n), minimum - 1).bit_length() if n > minimum else minimum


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


class Data(NamedTuple):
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


def rotation_residuals(q: Array, data: Data) -> tuple[Array, Array]:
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
    dr = -mm(e, jl_inv_r)  # ∂r = −J_l⁻¹(r) E (by columns: E's columns times J_l⁻¹ᵀ)
    w_r, w_a = data.w_rotation[:, None], data.w_angular[:, None]
    res = jnp.concatenate([w_r * r, w_a * acc], axis=-1)
    jac = jnp.concatenate([w_r[..., None] * dr, w_a[..., None] * dacc], axis=-1)
    return res, jac


def translation_residuals(p: Array, data: Data) -> Array:
    """Weighted translation residuals (P, 6): position (0–2) and acceleration (3–5). They
    are linear in the control translations i … i + 3 (`translation_jacobian`)."""
    local = p[data.segment[:, None] + jnp.arange(4)[None, :]]  # (P, 4, 3)
    fit = jnp.sum(data.translation_rows[..., None] * local[:, None], axis=2)  # (P, 2, 3)
    return jnp.concatenate([fit[:, 0] - data.translation_target, fit[:, 1]], axis=-1)


def normal_equations(res: Array, jac: Array, segment: Array, n_blocks: int):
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


class SplineProblem(NamedTuple):
    """The fit as a `splines.banded_lm.BandedProblem`.

    y = (control quaternions (M', 4), control translations (M', 3)); the step space is
    (nb, B, 9): part 0 the rotation steps, part 1 (SE(3) only) the translation steps. The
    two parts share no residual, so their block-tridiagonal systems are independent.
    """

    n_blocks: int
    se3: bool

    def linearise(self, y, data: Data) -> Linearisation:
        q, p = y
        res, jac = rotation_residuals(q, data)
        if self.se3:
            res = jnp.stack([res, translation_residuals(p, data)], axis=1)
            # Column (m, a), residual (k, x): rows[k, m] δ_ax; constant.
            rows = data.translation_rows.transpose(0, 2, 1)[:, :, None, :, None]
            eye = jnp.eye(3, dtype=q.dtype)[None, None, :, None, :]
            jac = jnp.stack([jac, (rows * eye).reshape(-1, 12, 6)], axis=1)
        else:
            res, jac = res[:, None], jac[:, None]
        diag, upper, grad, cost = normal_equations(res, jac, data.segment, self.n_blocks)
        # Padding control points see no residual: an identity block keeps their step zero.
        eye = jnp.eye(9, dtype=diag.dtype)[None, None]
        diag = diag + data.pinned[:, None, :, None] * eye
        return Linearisation(diag, upper, grad, cost)

    def retract(self, y, step: Array, data: Data):
        q, p = y
        m = q.shape[0]
        d_rot = step[:, 0].reshape(m, 3)
        # q ⊗ (1, δ/2), normalised: the derivative of q ⊗ exp(δ) at δ = 0, without an exp.
        one = jnp.ones_like(d_rot[:, :1])
        q = quat.normalize(quat.multiply(q, jnp.concatenate([one, 0.5 * d_rot], axis=-1)))
        if self.se3:
            p = p + step[:, 1].reshape(m, 3)
        return q, p


def device(x, dtype) -> Array:
    """A host value as a device array of `dtype` (`jax.device_put` of a numpy array: unlike
    `jnp.asarray`, it compiles nothing, whatever the shape)."""
    return jax.device_put(np.asarray(x, dtype=jnp.dtype(dtype)))


def prepare(t: np.ndarray, q: np.ndarray, p: np.ndarray | None, weights: Weights, dtype):
    """Host-side setup in float64: knot intervals, basis values, weights and the initial
    control points, padded to the size classes.

    Arguments:
        t: sample times (N,), float64; q: their quaternions (N, 4); p: translations (N, 3)
            or None (SO(3)); weights: the objective's settings; dtype: the solve's dtype.

    Returns:
        (M, nb, q0, p0, data): the number of control points, of 9-unknown blocks, the
        initial control quaternions and translations (padded) and the `Data`.
    """
    dt, sigma_r, sigma_p, lam_r, lam_p = weights
    n = t.shape[0]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    rel = t - t[0]
    m = math.ceil(rel[-1] / dt * (1 + 1e-9)) + 3
    n_blocks = -(-size_class(m, 16) // 3)
    m_pad = 3 * n_blocks
    n_pad = size_class(n, 16)
    k = 2 * (m - 3)  # quadrature points: two per knot interval of the valid range
    count = n_pad + 2 * m_pad
    s = rel / dt
    seg = np.zeros(count, np.int32)
    u = np.zeros(count)
    seg[:n] = np.clip(np.floor(s), 0, m - 4).astype(np.int32)
    u[:n] = s - seg[:n]
    seg[n_pad : n_pad + k] = np.repeat(np.arange(m - 3), 2)
    u[n_pad : n_pad + k] = np.tile(np.asarray(GL_NODES), m - 3)
    lam, dlam, ddlam = (np.concatenate([x.T, np.zeros((1, count))]) for x in cumulative_basis(u))
    sample = np.zeros(count)
    sample[:n] = 1.0
    quad = np.zeros(count)
    quad[n_pad : n_pad + k] = math.sqrt(GL_WEIGHT * dt) / dt**2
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
        return device(x, dtype)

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
    data = Data(
        segment=device(seg, np.int32),
        basis=arr(np.stack([lam, dlam, ddlam])),
        points=arr(points),
        pinned=arr(pinned),
    )
    return m, n_blocks, arr(q0), arr(p0), data


# ---------------------------------------------------------------------------------------
# The optimistix path: the same objective through the public spline, dense Jacobian.


def control_points(init, step):
    rot, trans = init.parts()
    d_rot, d_trans = step
    rot = lie.SO3(wxyz=quat.multiply(rot.wxyz, quat.exp(d_rot)))
    return type(init).from_parts(rot, None if trans is None else trans + d_trans)


class DenseArgs(NamedTuple):
    """The data of `residuals`: the initial control points, the sample times t and poses,
    the knot spacing, the quadrature times s and weights w_q (t and s are offsets from the
    first time: the spline's t0 is 0 here; w_q in seconds) and the objective's weights."""

    init: lie.SE3 | lie.SO3
    t: Float[Array, " n"]
    poses: lie.SE3 | lie.SO3
    dt: Float[Array, ""]
    s: Float[Array, " k"]
    w_q: Float[Array, " k"]
    sigma_r: Float[Array, ""]
    sigma_p: Float[Array, ""]
    lam_r: Float[Array, ""]
    lam_p: Float[Array, ""]


def residuals(step, args: DenseArgs):
    """The objective's weighted residuals through `CumulativeBSpline`'s public methods, for
    the control points ``control_points(args.init, step)``."""
    a = args
    spline = CumulativeBSpline(control_points(a.init, step), 0.0, a.dt)
    fit_rot, fit_trans = spline.evaluate(a.t).parts()
    data_rot, data_trans = a.poses.parts()
    out = [
        quat.log_relative(fit_rot.wxyz, data_rot.wxyz) / a.sigma_r,
        jnp.sqrt(a.lam_r * a.w_q)[:, None] * spline.angular_acceleration(a.s),
    ]
    if fit_trans is not None:
        out.append((fit_trans - data_trans) / a.sigma_p)
        out.append(jnp.sqrt(a.lam_p * a.w_q)[:, None] * spline.linear_acceleration(a.s))
    return tuple(out)


def residual_args(t: np.ndarray, poses, weights: Weights, init) -> DenseArgs:
    """`residuals`' args for a spline of len(init) control points starting at t[0]."""
    dtype = poses.dtype
    dt = weights.dt
    seg = np.arange(init.batch_shape[0] - 3)
    s = ((seg[:, None] + np.asarray(GL_NODES)[None, :]) * dt).ravel()
    w_q = np.full(s.shape, GL_WEIGHT * dt)

    def arr(x):
        return jnp.asarray(x, dtype)

    return DenseArgs(
        init,
        arr(t - t[0]),
        poses,
        arr(dt),
        arr(s),
        arr(w_q),
        arr(weights.sigma_r),
        arr(weights.sigma_p),
        arr(weights.lam_r),
        arr(weights.lam_p),
    )
