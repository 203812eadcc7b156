"""Park & Ravani (1997) C² cubic rotation splines, recursive and global.

Segment i (keys i → i+1, length h_i), τ = (t − t_i)/h_i ∈ [0, 1]:

    R(t) = R_i exp([p_i(τ)]×),   p_i(τ) = a_i τ³ + b_i τ² + c_i τ,   a_i + b_i + c_i = r_i,

r_i = log(R_iᵀ R_{i+1}). Body angular velocity ω = J_r(p) ṗ / h and acceleration
ω̇ = (J_r(p) p̈ + C(p, ṗ)) / h², dots in τ (Park & Ravani 1997; docs/design.md §4).

Two ways to choose the coefficients:

- ``method="recursive"``: the published forward recursion. Segment 0 starts from a given
  ω₀, ω̇₀ (default zero: b₀ = c₀ = 0), and each next segment copies ω and ω̇ from the end of
  the previous one: c_i = k J_r(r_{i−1}) ṗ_{i−1}(1), b_i = ½k² (J_r(r_{i−1}) p̈_{i−1}(1) +
  C(r_{i−1}, ṗ_{i−1}(1))), a_i = r_i − b_i − c_i with k = h_i/h_{i−1}. Implemented with
  `jax.lax.scan`. UNSTABLE: the linearised recursion has an eigenvalue ≈ −(2 + √3) per key,
  so the coefficients grow like 3.7ⁿ; only usable for a handful of keys.
- ``method="global"`` (default): the angular velocities ω_k at all keys are unknowns; each
  segment is the cubic Hermite polynomial with ṗ_i(0) = h_i ω_i and
  ṗ_i(1) = h_i J_r(r_i)⁻¹ ω_{i+1}, and ω̇ must be continuous at every interior key, plus
  either natural ends (ω̇ = 0 at both ends) or clamped ends (given ω at both ends, or
  ``end_velocities="scipy"``: the end segments' secant rates, scipy's `RotationSpline`). These are
  3N nonlinear equations, quadratic in the ω_k, with a block-tridiagonal Jacobian. They
  are solved by a damped Newton iteration from ω = 0, each step preceded, while far from
  the root, by solving every equation for its own key's velocity with the neighbours held
  (a cubic per key in closed form; docs/design.md §4.4; the solve is in
  `splines._park_ravani_solve`): each step is one O(N) block solve
  (`splines._banded.block_solve`: block Thomas elimination in short chunks in parallel,
  then the Schur-complement system on the chunk separators, partitioned the same way), and
  since the equations are quadratic the merit along the Newton step is a quartic in the step
  length, minimised on a grid (docs/design.md §4.4). It stops when every key's update is
  below ``tol`` relative to that key's velocity scale; a solve that does not converge raises a
  `ValueError` naming a key (concrete input) or gives NaN for that sequence (under jit).
  Any optimistix root finder can be passed instead (`solver=`), applied to the same
  scaled equations. Derivatives with respect to the key rotations, the key times and the
  clamped end velocities come from the implicit function theorem (a `custom_jvp` whose
  tangent is one block solve, a `jax.lax.custom_linear_solve` whose transpose is the
  transposed block solve): `jvp`/`jacfwd` cost one block solve per direction and `grad`
  one transposed solve, about one more Newton step. The result stays bounded on long
  sequences.
"""

from __future__ import annotations

import functools
import warnings
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

import lie
from lie import kinematics as kin
from lie import quaternion as quat
from lie.compilation import jit

from ._base import AbstractKnotSpline, Segment
from ._keys import (
    check_max_steps,
    check_solver,
    check_tol,
    check_vector,
    prepare_keys,
    segment_table,
)
from ._park_ravani_solve import knot_velocities

__all__ = ["ParkRavani", "park_ravani_coefficients"]


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)


_METHODS = ("global", "recursive")

#: ``end_velocities=_SCIPY_ENDS``: the ends clamped to the end segments' secant rates, the
#: end condition of scipy's `RotationSpline`.
_SCIPY_ENDS = "scipy"

#: The recursion warns once a coefficient exceeds this factor times max(π, ‖b₀‖, ‖c₀‖).
_RECURSIVE_BOUND = 1e3


def _recursive(r: Array, h: Array, w0: Array, dw0: Array):
    """The forward recursion of Park & Ravani (1997); r (S, 3), h (S,) → a, b, c, ω_k."""
    c0 = h[0] * w0
    b0 = 0.5 * h[0] * h[0] * dw0
    a0 = r[0] - b0 - c0

    def step(carry, inp):
        a, b, c, h_prev = carry
        r_prev, r_i, h_i = inp
        k = h_i / h_prev
        # ω and ω̇ at the end of the previous segment (in its τ units): ṗ(1), p̈(1).
        pd = 3.0 * a + 2.0 * b + c
        pdd = 6.0 * a + 2.0 * b
        c_new = k * kin.jr_apply(r_prev, pd)
        b_new = 0.5 * k * k * (kin.jr_apply(r_prev, pdd) + kin.jr_derivative_apply(r_prev, pd))
        a_new = r_i - b_new - c_new
        out = (a_new, b_new, c_new)
        return (*out, h_i), out

    _, (a, b, c) = jax.lax.scan(step, (a0, b0, c0, h[0]), (r[:-1], r[1:], h[1:]))
    a = jnp.concatenate([a0[None], a], axis=0)
    b = jnp.concatenate([b0[None], b], axis=0)
    c = jnp.concatenate([c0[None], c], axis=0)
    # Body ω at the keys: c_0/h_0 at the first, J_r(r_i) ṗ_i(1)/h_i at the end of segment i.
    w_end = kin.jr_apply(r, 3.0 * a + 2.0 * b + c) / h[:, None]
    return a, b, c, jnp.concatenate([c[:1] / h[0], w_end], axis=0)


def _hermite(r: Array, h: Array, w: Array, x: Array):
    """Cubic coefficients from the knot velocities w (S + 1, 3) and x = J_r(r)⁻¹ w[1:]
    (S, 3); r (S, 3), h (S, 1)."""
    c = h * w[:-1]
    d = h * x  # ṗ(1) with J_r(r) ṗ(1)/h = ω_{i+1}
    b = 3.0 * r - 2.0 * c - d
    a = -2.0 * r + c + d
    return a, b, c


def _one_sequence(
    knots, q, ends, method: str, tol: float, max_steps: int, solver, secant_ends: bool = False
):
    """a, b, c (S, 3), the knot velocities (S + 1, 3) and (steps, converged, worst key).

    With `secant_ends` the ends are clamped to the end segments' secant rates r_0/h_0 and
    r_{S−1}/h_{S−1} (scipy's `RotationSpline`; `ends` is then ignored)."""
    r = quat.log_relative(q[:-1], q[1:])
    h = jnp.diff(knots)
    if secant_ends:
        ends = jnp.stack([r[0] / h[0], r[-1] / h[-1]])
    if method == "recursive":
        a, b, c, w = _recursive(r, h, ends[0], ends[1])
        return (
            a,
            b,
            c,
            w,
            (jnp.asarray(0, jnp.int32), jnp.asarray(True), jnp.asarray(-1, jnp.int32)),
        )
    # optimistix keeps its error estimate in the default float dtype: with x64 on and
    # float32 keys its loop state would change dtype, so it solves in the default float.
    work = r.dtype if solver is None else jnp.promote_types(r.dtype, jnp.result_type(float))
    e = None if ends is None else ends.astype(work)
    w, x, info = knot_velocities(r.astype(work), h.astype(work), e, tol, max_steps, solver)
    w = w.astype(r.dtype)
    a, b, c = _hermite(r, h[:, None], w, x.astype(r.dtype))
    return a, b, c, w, info


def park_ravani_coefficients(
    knots: Array,
    q: Array,
    ends: Array | str | None,
    method: str = "global",
    tol: float | None = None,
    max_steps: int = 256,
    solver: Any = None,
):
    """Park–Ravani coefficients of batched key sequences.

    Arguments:
        knots: key time offsets, shape (N,) or (*batch, N).
        q: key quaternions, shape (*batch, N, 4).
        ends: "recursive": (ω₀, ω̇₀), shape (*batch, 2, 3); "global": None (natural ends),
            the clamped end velocities, shape (*batch, 2, 3), or ``"scipy"`` (clamped to
            the end segments' secant rates r_0/h_0 and r_{N−2}/h_{N−2}, as scipy's
            `RotationSpline`).
        method: ``"global"`` or ``"recursive"``.
        tol: global only; relative tolerance on the Newton update of the knot velocities,
            in (0, 1e-2] (default ``lie.tolerance(dtype, "newton")``).
        max_steps: global only; the limit on Newton steps, a positive integer.
        solver: global only; None (damped Newton) or an optimistix root finder.

    Returns:
        (a, b, c, knot_velocities, (steps, converged, worst)): (*batch, N − 1, 3) each,
        (*batch, N, 3) (NaN where the solve did not converge), and per sequence
        (*batch,) the iterations taken (int32; 0 for "recursive"), whether the solve
        converged (bool) and the key with the largest remaining update (int32, −1 when
        converged).
    """
    batch, n = q.shape[:-2], q.shape[-2]
    tol = check_tol(tol, q.dtype)
    secant = isinstance(ends, str)
    if secant and (ends != _SCIPY_ENDS or method != "global"):
        raise ValueError(
            f"`ends` must be None, {_SCIPY_ENDS!r} (method='global') or an array, got {ends!r}"
        )
    fn = functools.partial(
        _one_sequence,
        method=method,
        tol=tol,
        max_steps=check_max_steps(max_steps),
        solver=check_solver(solver),
        secant_ends=secant,
    )
    given = None if isinstance(ends, str) else ends
    if not batch:
        return fn(knots, q, given)
    nb = q.reshape(-1, n, 4).shape[0]
    shared = knots.ndim == 1
    k = knots if shared else knots.reshape(nb, n)
    e = None if given is None else given.reshape(nb, 2, 3)
    out = jax.vmap(fn, in_axes=(None if shared else 0, 0, None if e is None else 0))(
        k, q.reshape(nb, n, 4), e
    )
    return jax.tree.map(lambda x: x.reshape(*batch, *x.shape[1:]), out)


@jit(solver=True)
def _park_ravani_tables(knots, q, ends, method, tol, max_steps, solver):
    """a, b, c, the knot velocities, the solve's info and the rows [t_i, 1/h_i, q_i, a, b, c]."""
    a, b, c, w, info = park_ravani_coefficients(knots, q, ends, method, tol, max_steps, solver)
    return a, b, c, w, info, segment_table(knots, q[..., :-1, :], a, b, c)


def _where(index: tuple) -> str:
    return "[" + ", ".join(str(int(i)) for i in index) + "]"


def _refuse_non_finite(q: np.ndarray, name: str = "rotations") -> None:
    """Raises naming the first key with a non-finite component (concrete keys)."""
    bad = ~np.all(np.isfinite(q), axis=-1)
    if bad.any():
        k = np.unravel_index(int(np.argmax(bad)), bad.shape)
        raise ValueError(f"`{name}{_where(k)}` is not finite: {q[k].tolist()}")


def _refuse_unconverged(
    ok: np.ndarray,
    worst: np.ndarray,
    q: Array,
    max_steps: int,
    name: str = "rotations",
    tol: float | None = None,
    solver: Any = None,
) -> None:
    """Raises naming the key with the largest remaining update of a failed global solve
    (or, for a `tol` below the dtype's default, saying that rounding may not reach it; for
    an optimistix `solver`, that its result does not meet the C² equations)."""
    if ok.all():
        return
    if solver is not None:
        b = np.unravel_index(int(np.argmax(~ok)), ok.shape)
        raise ValueError(
            f"ParkRavani(solver={type(solver).__name__}): the optimistix solve did not meet "
            f"the C² equations (each row within 4√tol of its key's velocity scale, "
            f"tol={tol:g}) within max_steps={max_steps}; the largest remaining residual is at "
            f"key `{name}{_where((*b, int(worst[b])))}`: tighten the solver's rtol/atol, "
            "raise `max_steps`, or use the default solver (solver=None)"
        )
    default = lie.tolerance(q.dtype, "newton")
    if tol is not None and tol < default:
        raise ValueError(
            f"ParkRavani(method='global'): the C² equations did not converge within "
            f"max_steps={max_steps} Newton steps to tol={tol:g}, below the default "
            f"{default:g} for {jnp.dtype(q.dtype).name}: rounding can keep the updates above "
            "it; use a larger `tol` (or float64 keys)"
        )
    b = np.unravel_index(int(np.argmax(~ok)), ok.shape)
    k = int(worst[b])
    seq = np.asarray(q)[b]
    steps = quat.angle(quat.relative(jnp.asarray(seq[:-1]), jnp.asarray(seq[1:])))
    near = np.asarray(steps)[max(k - 1, 0) : k + 1]
    raise ValueError(
        f"ParkRavani(method='global'): the C² equations did not converge within "
        f"max_steps={max_steps} Newton steps; the largest remaining update is at key "
        f"`{name}{_where((*b, k))}` (its key steps: {np.round(near, 4).tolist()} rad). "
        "Key steps near π are ambiguous (q and −q); insert a key or increase `max_steps`."
    )


def _warn_growth(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> None:
    """The recursion's RuntimeWarning once its coefficients outgrow their bound."""
    with np.errstate(over="ignore", invalid="ignore"):
        size = np.max(np.abs(np.stack([a, b, c])), axis=(0, -2, -1))
        start = np.maximum(np.abs(b[..., 0, :]).max(-1), np.abs(c[..., 0, :]).max(-1))
        bound = _RECURSIVE_BOUND * np.maximum(np.pi, start)
        bad = ~(size <= bound)
    if np.any(bad):
        warnings.warn(
            f"ParkRavani(method='recursive'): the coefficients grew to {float(np.max(size)):.3g} "
            f"(bound {float(np.max(bound)):.3g}): the recursion amplifies errors ≈3.7× per key; "
            "use method='global'",
            RuntimeWarning,
            stacklevel=3,
        )


class AbstractParkRavaniSpline(AbstractKnotSpline):
    """A knot spline whose rotation is a Park–Ravani cubic per segment, from the global
    solve or the recursion (`ParkRavani`; the rotation of `SE3Spline`): the solve's fields
    and the rotation's segment kernel. Rows start [q_i, a_i, b_i, c_i] (`segment_table`).
    """

    a: Array
    b: Array
    c: Array
    knot_velocities: Array
    num_steps: Array
    converged: Array

    def _rotation(self, row: Array, tau: Array, order: int) -> tuple[Array, tuple[Array, ...]]:
        """R(τ) = q_i exp([a τ³ + b τ² + c τ]×) (canonical) and its body τ-rates."""
        q, a, b, c = row[:, :4], row[:, 4:7], row[:, 7:10], row[:, 10:13]
        s = tau[:, None]
        p = ((a * s + b) * s + c) * s
        value = quat.canonical(quat.multiply(q, quat.exp(p)))
        if order == 0:
            return value, ()
        pd = (3.0 * a * s + 2.0 * b) * s + c
        if order == 1:
            return value, (kin.jr_apply(p, pd),)
        w, dw = kin.exp_rates(p, pd, 6.0 * a * s + 2.0 * b)
        return value, (w, dw)


class ParkRavani(AbstractParkRavaniSpline):
    """Park & Ravani (1997) cubic rotation spline through key rotations (non-uniform times).

    R(t) = R_i exp([a_i τ³ + b_i τ² + c_i τ]×) on [t_i, t_{i+1}], τ = (t − t_i)/h_i.
    See the module docstring for the two methods; in short:

    - ``"global"`` (default): C² at every interior key, natural (zero angular acceleration)
      or clamped (given angular velocities) ends; bounded on long sequences. Solved with
      a damped Newton iteration on the C² conditions (block-tridiagonal Jacobian, one
      O(N) block solve per step), each step preceded, while far from the root, by solving
      every condition for its own key's velocity: 4–8 steps for key steps of 0.3–3 rad
      with spacings that vary by up to 10⁶ (up to about 10 for steps near π). Where the
      equations have several roots (very uneven spacing) it reaches the spline continued
      from the small-rotation limit (docs/design.md §4.4).
    - ``end_velocities="scipy"``: the end condition of scipy's `RotationSpline` (the end
      angular velocities clamped to the end segments' secant rates r_0/h_0 and
      r_{N−2}/h_{N−2}, r_i = log(R_iᵀR_{i+1}), h_i = t_{i+1} − t_i): the same curve, rates
      and accelerations as ``RotationSpline(times, rotations)(t, order)`` (body-frame rates
      both; equal to 1e-10 in float64, tests/test_rotation_spline_parity.py). scipy stops
      its fixed-point iteration for the knot rates after 10 steps: on large or very uneven
      key steps it stops short of its own C² equations (its ω̇ then jumps at the keys),
      and this spline is the one its iteration converges to. The default natural ends
      (ω̇ = 0 at both ends) are another curve on the same keys: they differ from scipy's
      mostly in the end segments, by about a degree for key steps below 1 rad and up to
      tens of degrees for steps near π (30° measured).
    - ``"recursive"``: the published forward recursion via `jax.lax.scan` from a given
      initial angular velocity and acceleration (default zero). Exponentially unstable
      (≈3.7× growth per key): for a handful of keys only. Built from concrete input it
      emits a `RuntimeWarning` when a coefficient component exceeds
      ``1000 · max(π, ‖b_0‖∞, ‖c_0‖∞)`` in magnitude or is not finite.

    Arguments:
        times: key times, shape (N,) or (*batch, N), strictly increasing, N ≥ 2.
        rotations: key rotations, an `SO3` of batch shape (*batch, N).
        method: ``"global"`` or ``"recursive"``.
        end_velocities: global only; None for natural ends, ``"scipy"`` for scipy's
            `RotationSpline` (clamped to the end segments' secant rates), or a pair
            (ω_start, ω_end) of body angular velocities, each shape (3,) or (*batch, 3),
            for clamped ends.
        initial_velocity: recursive only; body ω at times[0], shape (3,) or (*batch, 3)
            (default 0).
        initial_acceleration: recursive only; body ω̇ at times[0], shape (3,) or
            (*batch, 3) (default 0).
        tol: global only; the solve stops when every key's Newton update is below
            ``tol · (‖ω_k‖∞ + ‖r‖∞/h of its segments)`` (default
            ``lie.tolerance(dtype, "newton")``: 1e-10 in float64, 1e-5 in float32). A
            number in (0, 1e-2]: a looser stop would report converged on a spline that is
            not C² (a `ValueError` naming `tol` otherwise).
        max_steps: global only; maximum Newton steps (default 256), a positive integer.
            A solve that does not converge raises a `ValueError` naming the key with the
            largest remaining update (concrete input); under `jit` that sequence's knot
            velocities and values are NaN and `converged` is False.
        solver: global only; None (default) for the damped Newton iteration, or any
            optimistix root finder applied to the same equations F(ω) = 0 (rows scaled
            as in docs/design.md §4.4). Its result counts as converged when the solver
            succeeds and every row |F_k|/4 is within √tol of the key's velocity scale, so
            loose solver tolerances cannot report a spline that is not C².
        extrapolate: outside [times[0], times[-1]]: ``"nan"`` (default), ``"clamp"`` or
            ``"extrapolate"`` (the end cubic with τ < 0 or τ > 1).

    Raises:
        ValueError: for a bad option (`tol`, `max_steps`, `solver`, `method`, an
            `end_velocities` string other than ``"scipy"``, or non-finite
            concrete `end_velocities` / `initial_velocity` / `initial_acceleration`, named,
            before any solve), non-finite concrete keys (naming the key), or when the
            global solve does not converge (naming the key).

    Attributes:
        keys: the key rotations.
        a, b, c: cubic coefficients per segment, shape (*batch, N − 1, 3) (in units of τ).
        knot_velocities: body angular velocity at each key, shape (*batch, N, 3).
        num_steps: iterations the global solve took per sequence, int32 (*batch,) (0 for
            "recursive").
        converged: whether the global solve converged, bool (*batch,) (True for
            "recursive").
        t_ref: the reference time (a static float; see `splines.AbstractSpline`).
    """

    keys: lie.SO3

    def __init__(
        self,
        times: ArrayLike,
        rotations: lie.SO3,
        *,
        method: str = "global",
        end_velocities: Any = None,
        initial_velocity: ArrayLike | None = None,
        initial_acceleration: ArrayLike | None = None,
        tol: float | None = None,
        max_steps: int = 256,
        solver: Any = None,
        extrapolate: str = "nan",
    ):
        if method not in _METHODS:
            raise ValueError(f"`method` must be one of {_METHODS}, got {method!r}")
        # The options first: a bad one is named, never reported as a failed solve.
        tol = check_tol(tol, rotations.dtype if isinstance(rotations, lie.SO3) else float)
        max_steps = check_max_steps(max_steps)
        solver = check_solver(solver)
        self.extrapolate, self.t_ref, self._knots = prepare_keys(times, rotations, extrapolate)
        batch, dtype = rotations.batch_shape[:-1], rotations.dtype
        ends: Array | str | None = None
        if method == "recursive":
            if end_velocities is not None:
                raise ValueError("`end_velocities` is for method='global'")
            zero = jnp.zeros(3, dtype)
            w0 = zero if initial_velocity is None else initial_velocity
            dw0 = zero if initial_acceleration is None else initial_acceleration
            ends = jnp.stack(
                [
                    check_vector(w0, "initial_velocity", batch, dtype),
                    check_vector(dw0, "initial_acceleration", batch, dtype),
                ],
                axis=-2,
            )
        else:
            if initial_velocity is not None or initial_acceleration is not None:
                raise ValueError(
                    "`initial_velocity` / `initial_acceleration` are for method='recursive'"
                )
            if isinstance(end_velocities, str):
                if end_velocities != _SCIPY_ENDS:
                    raise ValueError(
                        f"`end_velocities` must be None, {_SCIPY_ENDS!r} or a pair "
                        f"(ω_start, ω_end), got {end_velocities!r}"
                    )
                ends = _SCIPY_ENDS
            elif end_velocities is not None:
                if len(end_velocities) != 2:
                    raise ValueError("`end_velocities` must be a pair (ω_start, ω_end)")
                ends = jnp.stack(
                    [
                        check_vector(end_velocities[0], "end_velocities[0]", batch, dtype),
                        check_vector(end_velocities[1], "end_velocities[1]", batch, dtype),
                    ],
                    axis=-2,
                )
        q = rotations.wxyz
        if lie.checks.is_concrete(q):
            _refuse_non_finite(np.asarray(q))
        self.keys = rotations
        a, b, c, w, info, self._table = _park_ravani_tables(
            self._knots, q, ends, method, tol, max_steps, solver
        )
        self.a, self.b, self.c, self.knot_velocities = a, b, c, w
        self.num_steps, self.converged, worst = info
        if method == "recursive":
            if all(lie.checks.is_concrete(x) for x in (a, b, c)):
                _warn_growth(np.asarray(a), np.asarray(b), np.asarray(c))
        elif lie.checks.is_concrete(worst) and lie.checks.is_concrete(self.converged):
            _refuse_unconverged(
                np.asarray(self.converged), np.asarray(worst), q, max_steps, tol=tol, solver=solver
            )

    @property
    def value_type(self) -> type:
        """`lie.SO3`."""
        return lie.SO3

    def _kernel(self, row: Array, tau: Array, order: int) -> Segment:
        value, angular = self._rotation(row, tau, order)
        return Segment(value, None, angular, ())
