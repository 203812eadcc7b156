"""The global Park–Ravani solve: the C² conditions on the knot velocities and their Newton
iteration (docs/design.md §4.4; the spline kind is `splines.park_ravani.ParkRavani`).

For key steps r_i = log(R_iᵀR_{i+1}) and segment lengths h_i, the knot velocities ω_k make
every segment the cubic Hermite polynomial with ṗ_i(0) = h_i ω_i and
ṗ_i(1) = h_i J_r(r_i)⁻¹ ω_{i+1}; the unknowns solve F(ω) = 0, the scaled conditions that
ω̇ is continuous at every interior key, plus natural (ω̇ = 0) or clamped (given ω) ends.
F is quadratic in ω with a block-tridiagonal Jacobian. This module holds:

- the equations (`_system`, `_residual`, `_jacobian`);
- the damped Newton iteration (`_newton`): each step one O(N) block solve
  (`splines._banded.block_solve`), preceded while far from the root by the local sweep
  (`_local_solve`: every row solved for its own key, a cubic per key in closed form),
  with the merit along the step a quartic in the step length minimised on a grid;
- the optimistix path (`_optimistix`), for any optimistix root finder on the same F;
- `knot_velocities`, the solve with derivatives from the implicit function theorem (a
  `custom_jvp` whose tangent is one block solve, transposed for reverse mode).
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from lie import kinematics as kin

from ._banded import FEW, block_solve, dot, mm, mv, transpose_blocks

__all__ = ["knot_velocities"]


def _operators(r: Array) -> tuple[Array, Array, Array, Array]:
    """J_r(r_i), J_r(r_i)⁻¹, N_i (S, 3, 3) and the coefficients (f₁, f₂, g₁, g₂, h) (5, S).

    From one set of coefficients (`lie.kinematics.jacobian_coefficients`), with K = [r]×:
    J_r = I − f₁K + f₂K², J_r⁻¹ = I + ½K + hK², and C(r, x) = (rᵀx) N x + f₂|x|² r with
    N = −f₂I − g₁K + g₂K², so that the Newton steps evaluate C and ∂C/∂x =
    N x rᵀ + (rᵀx) N + 2f₂ r xᵀ without trigonometry. J_r⁻¹'s coefficient is finite up to
    θ = π (the key steps' range)."""
    coef = kin.jacobian_coefficients(r)
    f1, f2, g1, g2, h = (c[:, None, None] for c in coef)
    k = kin.hat(r)
    k2 = mm(k, k)
    eye = jnp.asarray(np.eye(3), r.dtype)[None]
    jr = eye - f1 * k + f2 * k2
    jr_inv = eye + 0.5 * k + h * k2
    bend = g2 * k2 - g1 * k - f2 * eye
    return jr, jr_inv, bend, coef


class _System(NamedTuple):
    """The constant parts of the scaled C² equations of one key sequence (S segments)."""

    r: Array  # (S, 3) key steps
    h: Array  # (S,) segment lengths
    jr: Array  # (S, 3, 3) J_r(r_i)
    jr_inv: Array  # (S, 3, 3) J_r(r_i)⁻¹
    bend: Array  # (S, 3, 3) and
    radial: Array  # (S,): h_i C(r_i, x) = (r_iᵀx) bend_i x + radial_i |x|² r_i
    w_start: Array  # (S + 1,) weight of the segment starting at key k in row k
    w_end: Array  # (S + 1,) weight of the segment ending at key k in row k
    ends: Array | None  # (2, 3) clamped end velocities, or None (natural ends)
    axis: Array  # (S + 1, 3) and five (S + 1,) vectors: the rows split along r̂
    plane: tuple[Array, ...]  # (`_local_constants`; row 0 and clamped ends: linear)


def _system(r: Array, h: Array, ends: Array | None) -> _System:
    """The constant parts of the scaled equations for key steps r (S, 3), segment lengths
    h (S,) and clamped end velocities (2, 3) or None.

    Row k of the scaled equations is row k of docs/design.md §4.4 times
    h_{k−1}h_k/(2(h_{k−1} + h_k)) (h_0/2 and h_{S−1}/2 at the ends): the diagonal blocks
    are 4I plus the quadratic term, and the rows are in units of angular velocity."""
    one = jnp.ones((1,), h.dtype)
    total = h[:-1] + h[1:]
    w_start = jnp.concatenate([one, h[:-1] / total, 0.0 * one])
    w_end = jnp.concatenate([0.0 * one, h[1:] / total, one])
    jr, jr_inv, bend, coef = _operators(r)
    axis, plane = _local_constants(r, coef, w_end[1:] * h)
    # Rows without a quadratic term (row 0, clamped ends) read 4ω = b: the split with
    # j = 1, γ = μ = 0 and any axis.
    e_x = jnp.asarray([[1.0, 0.0, 0.0]], r.dtype)
    lin = (1.0, 0.0, 0.0, 0.0, 0.0)
    if ends is None:
        axis = jnp.concatenate([e_x, axis])
        plane = tuple(
            jnp.pad(x, (1, 0), constant_values=v) for x, v in zip(plane, lin, strict=True)
        )
    else:
        axis = jnp.concatenate([e_x, axis[:-1], e_x])
        plane = tuple(
            jnp.pad(x[:-1], 1, constant_values=v) for x, v in zip(plane, lin, strict=True)
        )
    bend = h[:, None, None] * bend
    return _System(r, h, jr, jr_inv, bend, h * coef[1], w_start, w_end, ends, axis, plane)


def _residual(w: Array, sys: _System) -> Array:
    """The scaled C² conditions F(ω), shape (S + 1, 3) (see `_residual_terms`)."""
    return _residual_terms(w, sys)[0]


def _neighbours(w: Array, sys: _System) -> tuple[Array, Array]:
    """Each row's part from the other keys, b (S + 1, 3), and x = J_r(r)⁻¹ω[1:] (S, 3).

    Row k of F is 4ω_k + Q_k(ω_k) − b_k, with the quadratic term Q_k of `_residual_terms`:
    segment i contributes 4ω_i + 2J_r(r_i)⁻¹ω_{i+1} − 6r_i/h_i (−2b_i/h_i, ω̇ at its start)
    to row i and 2J_r(r_i)ω_i + 4ω_{i+1} − 6r_i/h_i + h_i C(r_i, J_r(r_i)⁻¹ω_{i+1}) (ω̇ at
    its end) to row i + 1, weighted w_start and w_end (which sum to 1). A clamped end row is
    4(ω − ω_given): b = 4ω_given."""
    x = mv(sys.jr_inv, w[1:])
    secant = 6.0 * sys.r / sys.h[:, None]
    z = jnp.zeros((1, 3), w.dtype)
    b = sys.w_start[:, None] * jnp.concatenate([secant - 2.0 * x, z])
    b = b + sys.w_end[:, None] * jnp.concatenate([z, secant - 2.0 * mv(sys.jr, w[:-1])])
    if sys.ends is not None:
        b = jnp.concatenate([4.0 * sys.ends[:1], b[1:-1], 4.0 * sys.ends[1:]])
    return b, x


def _residual_terms(w: Array, sys: _System) -> tuple[Array, Array]:
    """The scaled C² conditions F(ω) = 4ω + Q(ω) − b (`_neighbours`), shape (S + 1, 3), and
    ‖row k's quadratic term Q_k‖∞ (S + 1,) (0 at the first key and at clamped ends); F is
    quadratic in ω. Q_k = w_end h_{k−1} C(r_{k−1}, J_r(r_{k−1})⁻¹ω_k) for k ≥ 1."""
    b, x = _neighbours(w, sys)
    quad = _quadratic_rows(x, sys)
    return 4.0 * w + quad - b, jnp.max(jnp.abs(quad), axis=-1)


def _quadratic_rows(x: Array, sys: _System) -> Array:
    """The rows' quadratic terms Q (S + 1, 3) for x = J_r(r)⁻¹ω[1:] (S, 3): row k ≥ 1 is
    w_end h_{k−1} C(r_{k−1}, x_{k−1}); 0 at the first key and at clamped ends."""
    quad = sys.w_end[1:, None] * _quadratic(x, sys)
    if sys.ends is not None:
        quad = jnp.concatenate([quad[:-1], jnp.zeros_like(quad[-1:])])
    return jnp.pad(quad, ((1, 0), (0, 0)))


def _quadratic(x: Array, sys: _System) -> Array:
    """h_i C(r_i, x_i) (S, 3) for x (S, 3) (`_operators`)."""
    rx, xx = dot(sys.r, x)[:, None], dot(x, x)[:, None]
    return rx * mv(sys.bend, x) + (sys.radial[:, None] * xx) * sys.r


def _jacobian(w: Array, sys: _System) -> tuple[Array, Array, Array]:
    """The blocks (lower, diag, upper) of ∂F/∂ω, each (S + 1, 3, 3)."""
    x = mv(sys.jr_inv, w[1:])
    # h ∂C/∂x = h (N x rᵀ + (rᵀx) N + 2f₂ r xᵀ) (`_operators`)
    rx = dot(sys.r, x)[:, None, None]
    nx = mv(sys.bend, x)
    radial = 2.0 * sys.radial[:, None, None] * sys.r[:, :, None]
    dc = nx[:, :, None] * sys.r[:, None, :] + rx * sys.bend + radial * x[:, None, :]
    zero = jnp.zeros((1, 3, 3), w.dtype)
    eye = jnp.asarray(np.eye(3), w.dtype)
    quad = jnp.concatenate([zero, mm(dc, sys.jr_inv)])
    lower = sys.w_end[:, None, None] * jnp.concatenate([zero, 2.0 * sys.jr])
    diag = 4.0 * eye[None] + sys.w_end[:, None, None] * quad
    upper = sys.w_start[:, None, None] * jnp.concatenate([2.0 * sys.jr_inv, zero])
    if sys.ends is not None:
        four = 4.0 * eye[None]
        lower = jnp.concatenate([zero, lower[1:-1], zero])
        diag = jnp.concatenate([four, diag[1:-1], four])
        upper = jnp.concatenate([zero, upper[1:-1], zero])
    return lower, diag, upper


def _scale(w: Array, sys: _System) -> Array:
    """Per-key velocity scale of the stopping test: ‖ω_k‖∞ plus the secant speeds, at
    least the dtype's epsilon times the largest key's (and the smallest normal number): a
    key at rest between two repeated rotations, or a sequence of equal keys, has scale 0."""
    speed = jnp.max(jnp.abs(sys.r), axis=-1) / sys.h
    near = jnp.maximum(jnp.pad(speed, (0, 1)), jnp.pad(speed, (1, 0)))
    scale = jnp.max(jnp.abs(w), axis=-1) + near
    info = jnp.finfo(scale.dtype)
    return jnp.maximum(scale, info.eps * jnp.max(scale) + info.tiny)


def _stored(*xs: Array) -> tuple[Array, ...]:
    """Each x divided by a one that XLA cannot fold (bit for bit x; NaN stays NaN).

    XLA's CPU fusion copies chains of cheap elementwise operations into every consumer, so
    a value used by several later steps of a long scalar computation (the local solve's
    cubic) is recomputed in each, and the program grows with every use; a division is
    never copied, so the value is computed and stored once (a smaller program, faster to
    compile; elsewhere one division more)."""
    return tuple(x / jnp.where(x != x, 2.0, 1.0).astype(x.dtype) for x in xs)


def _local_constants(r: Array, coef: Array, m: Array) -> tuple[Array, tuple[Array, ...]]:
    """The split of row k ≥ 1 used by `_local_solve`, for r = r_{k−1} (S, 3), its
    coefficients (f₁, f₂, g₁, g₂, h) (5, S) (`lie.kinematics.jacobian_coefficients`) and
    the row's weight of C, m (S,) (its segment weight times h_{k−1}).

    Returns the unit axis r̂ (S, 3; e_x where r = 0) and five (S,) vectors: J_r(r) on the
    plane ⊥ r̂ as the complex number j = j_re + i j_im (i = r̂×), and the row's quadratic
    term m C(r, u r̂ + v) = u γ v + μ|v|² r̂ as γ = γ_re + i γ_im and μ. From
    J_r = I − f₁[r]× + f₂[r]×² and C(r, x) = (rᵀx)(−f₂I − g₁[r]× + g₂[r]×²)x + f₂|x|² r:
    j = 1 − θ²f₂ − iθf₁ (sin θ/θ − i(1 − cos θ)/θ), γ/m = θ(2f₂ − f₁) − iθ²g₁ and
    μ/m = θf₂, all without cancellation (the coefficients are series near θ = 0).
    """
    dtype = r.dtype
    t2 = dot(r, r)
    moving = t2 > 0.0
    t = jnp.sqrt(jnp.where(moving, t2, 1.0))
    axis = jnp.where(moving[:, None], r / t[:, None], jnp.asarray([1.0, 0.0, 0.0], dtype))
    t = jnp.where(moving, t, 0.0)
    f1, f2, g1 = coef[0], coef[1], coef[2]
    plane = (1.0 - t2 * f2, -t * f1, m * t * (2.0 * f2 - f1), -m * t2 * g1, m * t * f2)
    return axis, plane


def _local_solve(w: Array, sys: _System) -> Array:
    """Knot velocities with every row of F solved for its own key, the neighbours held.

    Row k ≥ 1 reads 4ω_k + Q_k(ω_k) = b_k, with b_k the neighbours' part and the row's
    quadratic term Q_k(ω) = m C(r, J⁻¹ω) (r = r_{k−1}, m its weight times h_{k−1}). In
    x = J⁻¹ω = u r̂ + v (v ⊥ r̂), J and C respect the split: J r̂ = r̂ and J acts on the plane
    as a complex number j (i = r̂×), and m C(r, x) = u γ v + μ |v|² r̂ (γ complex, μ real;
    `_local_constants`). The row is then 4u + μ|v|² = b_∥ and (4j + γu) v = b_⊥: v follows
    from u, and with s = b_∥/4 − u, z₁ = 4j + γ b_∥/4 and σ = |γ| s/|z₁| the axial equation
    becomes the cubic σ³ − 2σ² cos φ + σ = κ (φ = arg γ/z₁, κ = μ|b_⊥|²|γ|/(4|z₁|³) ≥ 0).
    Its largest real root (the smallest u) is taken: where a row has three, that is the
    one the spline continued from the small-rotation limit takes, on every sequence
    tried (docs/design.md §4.4). Then ω = u r̂ + j v. Rows without a quadratic term (the
    first, clamped ends) are linear with diagonal 4I: the same formulas with j = 1,
    γ = μ = 0 give ω = b/4. A component that is not finite keeps its value in w.
    w (S + 1, 3); returns (S + 1, 3).
    """
    dtype = w.dtype
    (b,) = _stored(_neighbours(w, sys)[0])
    axis = sys.axis
    j_re, j_im, g_re, g_im, mu = sys.plane
    # Per component on (S,) vectors: stacking components along a last axis of length 3
    # makes a larger program.
    b_par = dot(axis, b)
    (perp,) = _stored(b - b_par[:, None] * axis)
    axis2, b2 = jnp.concatenate([axis, axis], -1), jnp.concatenate([b, b], -1)
    turned = axis2[:, 1:4] * b2[:, 2:5] - axis2[:, 2:5] * b2[:, 1:4]  # r̂ × b = r̂ × b_⊥
    u1 = 0.25 * b_par
    z_re, z_im = 4.0 * j_re + g_re * u1, 4.0 * j_im + g_im * u1
    z2 = z_re * z_re + z_im * z_im
    z_abs, g_abs = jnp.sqrt(z2), jnp.sqrt(g_re * g_re + g_im * g_im)
    cos_phi = (g_re * z_re + g_im * z_im) / jnp.maximum(g_abs * z_abs, jnp.finfo(dtype).tiny)
    k = mu * dot(perp, perp)
    cos_phi, kappa = _stored(cos_phi, k * g_abs / (4.0 * z2 * z_abs))
    (sigma,) = _stored(_largest_root(cos_phi, kappa))
    # s from σ, or (σ < 1/2, where 1 − 2σ cos φ + σ² ≥ 1/4) from 4 s |z(u)|² = κ's numerator.
    (s,) = _stored(
        jnp.where(
            sigma >= 0.5,
            sigma * z_abs / jnp.where(sigma >= 0.5, g_abs, 1.0),
            k / (4.0 * z2 * (1.0 - 2.0 * cos_phi * sigma + sigma * sigma)),
        )
    )
    # v = b_⊥ / z(u), z(u) = z₁ − γ s; ω_⊥ = j v = (re + i·im) b_⊥.
    zr, zi = z_re - g_re * s, z_im - g_im * s
    inv = 1.0 / (zr * zr + zi * zi)
    re, im = (j_re * zr + j_im * zi) * inv, (j_im * zr - j_re * zi) * inv
    out = (u1 - s)[:, None] * axis + re[:, None] * perp + im[:, None] * turned
    return jnp.where(jnp.isfinite(out), out, w)


def _largest_root(c: Array, kappa: Array) -> Array:
    """The largest real root σ ≥ 0 of σ³ − 2cσ² + σ = κ (|c| ≤ 1, κ ≥ 0), elementwise:
    Cardano's formula with one real root, the trigonometric one with three, then one
    Newton step where it reduces the residual (it repairs most of the cancellation in a
    small root; `_local_solve` uses a root below 1/2 only through 1 − 2cσ + σ²)."""
    shift = 2.0 * c / 3.0
    p = 1.0 - 4.0 * c * c / 3.0
    q = shift * (1.0 - shift * shift * 2.0) - kappa  # 2c/3 − 16c³/27 − κ
    disc = 0.25 * q * q + p * p * p / 27.0
    one = disc >= 0.0
    big = jnp.cbrt(-0.5 * q - jnp.where(q >= 0.0, 1.0, -1.0) * jnp.sqrt(jnp.where(one, disc, 0.0)))
    y_one = jnp.where(big != 0.0, big - p / (3.0 * jnp.where(big != 0.0, big, 1.0)), 0.0)
    rt = jnp.sqrt(jnp.where(one, 1.0, -p / 3.0))
    arg = jnp.clip(-0.5 * q / (rt * rt * rt), -1.0, 1.0)
    y_three = 2.0 * rt * jnp.cos(jnp.arccos(arg) / 3.0)
    sigma = jnp.where(one, y_one, y_three) + shift

    def residual(x):
        return x * (x * (x - 2.0 * c) + 1.0) - kappa

    f0 = residual(sigma)
    slope = sigma * (3.0 * sigma - 4.0 * c) + 1.0
    better = sigma - f0 / jnp.where(slope != 0.0, slope, 1.0)
    return jnp.where(jnp.abs(residual(better)) < jnp.abs(f0), better, sigma)


# Line-search weights α ∈ [1e-6, 1] (geometric): F is quadratic, so along the Newton step Δ
# (F + JΔ = 0) F(ω + αΔ) = (1 − α)F(ω) + α²F(ω + Δ), and the merit ½‖F(ω + αΔ)/ν‖² is a
# quartic in α, minimised over the grid. Row k is divided by ν_k = the key's velocity scale
# (`_scale`) plus half the size of its quadratic term at ω: rows where the quadratic term
# dominates (next to much shorter segments) then weigh by their relative residual and no
# longer force tiny steps on the whole sequence.
_ALPHAS = tuple(float(x) for x in np.geomspace(1e-6, 1.0, 64))
_QUADRATIC_WEIGHT = 0.5

#: Before a Newton step every row is solved for its own key (`_local_solve`) while the
#: previous step's largest relative update is above this (and before the first step).
_LOCAL_ABOVE = 1e-2
#: ... unless this many steps in a row after a sweep did not halve the largest update.
_SLOW_LOCAL = 2


def _newton(sys: _System, tol: float, max_steps: int):
    """Damped Newton iteration from ω = 0, each step preceded by local row solves while far
    from the root.

    Before a step whose predecessor moved some key by more than `_LOCAL_ABOVE` of its
    velocity scale (and before the first), every row of F is solved for its own key with
    the neighbours held (`_local_solve`: the quadratic term of a row next to a much shorter
    segment makes the linearised step overshoot by orders of magnitude, and damped steps
    alone then shrink it by about half per step), unless `_SLOW_LOCAL` steps in a row after
    such a sweep did not halve the largest update (then never again). Then the Newton step
    with the line search on the row-weighted merit. Stops when every key's update is within
    ``tol`` of its scale, on a non-finite step, or after ``max_steps`` steps.

    Returns:
        (ω, steps, converged, worst key (−1 when converged)).
    """
    n = sys.r.shape[0] + 1
    dtype = sys.r.dtype
    alphas = jnp.asarray(_ALPHAS, dtype)

    def cond(state):
        k, done = state[0], state[3]
        return (k < max_steps) & ~done

    def body(state):
        k, w, last, _, _, _, slow = state
        local = (last > _LOCAL_ABOVE) & (slow < _SLOW_LOCAL)
        if n <= FEW:  # a select: the smaller program
            w = jnp.where(local, _local_solve(w, sys), w)
        else:  # long sequences: no sweep's work once the sweeps are off
            w = jax.lax.cond(local, _local_solve, lambda w, sys: w, w, sys)
        f, quad = _residual_terms(w, sys)
        step = block_solve(*_jacobian(w, sys), -f)
        # F is quadratic: F(ω + Δ) = F + JΔ + Q(Δ) = Q(Δ), the quadratic terms of the step.
        f_full = _quadratic_rows(mv(sys.jr_inv, step[1:]), sys)
        scale = _scale(w, sys)
        nu = (scale + _QUADRATIC_WEIGHT * quad)[:, None]
        fs, gs = f / nu, f_full / nu
        # Short sequences: one reduction for the three sums and one for the finiteness
        # checks (every reduction is a kernel of its own); long ones: separate reductions
        # (a stacked operand is stored).
        few = n <= FEW
        if few:
            a, b, c = jnp.sum(jnp.stack([fs * fs, fs * gs, gs * gs]), axis=(1, 2))
        else:
            a, b, c = jnp.sum(fs * fs), jnp.sum(fs * gs), jnp.sum(gs * gs)
        t = 1.0 - alphas
        alpha = alphas[jnp.argmin(t * t * a + 2.0 * t * alphas**2 * b + alphas**4 * c)]
        ratio = jnp.max(jnp.abs(step), axis=-1) / scale
        ratio = jnp.where(jnp.isfinite(ratio), ratio, jnp.inf)
        # Whether the step and the trial residual are finite, and whether the full step
        # is (the result when this step converges).
        checks = (jnp.isfinite(step) & jnp.isfinite(f_full), jnp.isfinite(w + step))
        if few:
            finite, full_finite = jnp.all(jnp.stack(checks), axis=(1, 2))
        else:
            finite, full_finite = jnp.all(checks[0]), jnp.all(checks[1])
        largest = jnp.max(ratio)
        small = (largest <= tol) & finite
        converged = small & full_finite
        w_next = w + jnp.where(small, 1.0, alpha) * step
        worst = jnp.where(converged, -1, jnp.argmax(ratio).astype(jnp.int32))
        # Local steps that do not halve the update in a row (a row whose root on this
        # spline is not its cubic's largest: the sweep would move it away every time)
        # turn the sweeps off for good.
        slow = jnp.where(local, jnp.where(largest > 0.5 * last, slow + 1, 0), slow)
        return k + 1, w_next, largest, small | ~finite, converged, worst, slow

    # The counters are int32 (the returned dtype): no conversions after the loop.
    state = (
        jnp.asarray(0, jnp.int32),
        jnp.zeros((n, 3), dtype),
        jnp.asarray(np.inf, dtype),
        jnp.asarray(False),
        jnp.asarray(False),
        jnp.asarray(0, jnp.int32),
        jnp.asarray(0, jnp.int32),
    )
    k, w, _, _, ok, worst, _ = jax.lax.while_loop(cond, body, state)
    return w, k, ok, worst


def _optimistix(sys: _System, tol: float, max_steps: int, solver):
    """An optimistix root finder applied to F: (ω, steps, converged, worst key); converged
    when the solver succeeds and every row |F_k|/4 is within √tol of the key's velocity
    scale (`_scale`)."""
    import optimistix as optx

    n = sys.r.shape[0] + 1
    w0 = jnp.zeros((n, 3), sys.r.dtype)
    sol: Any = optx.root_find(
        _residual,
        solver,
        w0,
        sys,
        max_steps=max_steps,
        adjoint=optx.RecursiveCheckpointAdjoint(),
        throw=False,
    )
    w = sol.value
    # The solver's own tolerances may be loose: converged also needs every row of F within
    # 4√tol of its key's velocity scale (a Jacobi estimate of the update, |F_k|/4, within √tol).
    bad = jnp.max(jnp.abs(_residual(w, sys)), axis=-1) / (4.0 * _scale(w, sys))
    bad = jnp.where(jnp.isfinite(bad), bad, jnp.inf)
    ok = (sol.result == optx.RESULTS.successful) & jnp.all(jnp.isfinite(w))
    ok = ok & (jnp.max(bad) <= float(np.sqrt(tol)))
    worst = jnp.where(ok, -1, jnp.argmax(bad))
    return w, sol.stats["num_steps"], ok, worst


def _solve(r: Array, h: Array, ends: Array | None, tol: float, max_steps: int, solver):
    """The solve of `knot_velocities` (its primal)."""
    sys = _system(r, h, ends)
    if solver is None:
        w, k, ok, worst = _newton(sys, tol, max_steps)
    else:
        w, k, ok, worst = _optimistix(sys, tol, max_steps, solver)
    w = jnp.where(ok, w, jnp.nan)
    return w, mv(sys.jr_inv, w[1:]), (k.astype(jnp.int32), ok, worst.astype(jnp.int32))


@functools.partial(jax.custom_jvp, nondiff_argnums=(3, 4, 5))
def knot_velocities(r: Array, h: Array, ends: Array | None, tol: float, max_steps: int, solver):
    """Knot velocities ω solving F(ω) = 0, x = J_r(r)⁻¹ ω[1:] (for the Hermite coefficients,
    from the solve's J_r⁻¹) and (steps, converged, worst key).

    Derivatives (both modes) from the implicit function theorem: a `custom_jvp` whose
    tangent is one block-tridiagonal solve, ω̇ = −(∂F/∂ω)⁻¹ (∂F/∂θ) θ̇, written as a
    `jax.lax.custom_linear_solve` whose transpose is the transposed block solve, so that
    reverse mode costs one transposed solve (as a `custom_vjp` would) and `jvp`/`jacfwd`
    work too."""
    return _solve(r, h, ends, tol, max_steps, solver)


def _block_matvec(lower: Array, diag: Array, upper: Array, v: Array) -> Array:
    """The block-tridiagonal product: row k is lower[k] v[k−1] + diag[k] v[k] + upper[k] v[k+1]
    (blocks (n, 3, 3), v (n, 3))."""
    z = jnp.zeros_like(v[:1])
    before = jnp.concatenate([z, v[:-1]])
    after = jnp.concatenate([v[1:], z])
    return mv(lower, before) + mv(diag, v) + mv(upper, after)


@knot_velocities.defjvp
def _knot_velocities_jvp(tol, max_steps, solver, primals, tangents):
    # Implicit function theorem at F(ω*, θ) = 0: (∂F/∂ω) ω̇ = −(∂F/∂θ) θ̇ (docs/design.md
    # §4.4): one more block-tridiagonal solve; its transpose (reverse mode) the transposed one.
    r, h, ends = primals
    out = _solve(r, h, ends, tol, max_steps, solver)
    w = out[0]
    _, f_dot = jax.jvp(lambda r_, h_, e_: _residual(w, _system(r_, h_, e_)), primals, tangents)
    blocks = _jacobian(w, _system(r, h, ends))
    blocks_t = transpose_blocks(*blocks)
    w_dot = jax.lax.custom_linear_solve(
        functools.partial(_block_matvec, *blocks),
        -f_dot,
        solve=lambda _, b: block_solve(*blocks, b),
        transpose_solve=lambda _, b: block_solve(*blocks_t, b),
    )
    # x = J_r(r)⁻¹ ω[1:] depends on r directly too.
    _, x_dot = jax.jvp(lambda r_, w_: kin.jr_inv_apply(r_, w_[1:]), (r, w), (tangents[0], w_dot))
    info_dot = tuple(np.zeros(np.shape(v), jax.dtypes.float0) for v in out[2])
    return out, (w_dot, x_dot, info_dot)
