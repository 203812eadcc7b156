"""Levenberg–Marquardt for least-squares problems whose normal equations are block tridiagonal.

The problem: minimise the cost C(y) = Σ r(y)², where the unknown y is any pytree (the solver
never looks inside it) and a step δ has shape (nb, *batch, S): nb blocks of S unknowns
along the first axis, such that a residual couples at most two neighbouring blocks, and
optionally several independent systems on the batch axes (parts of the unknowns that
share no residual). The Gauss–Newton matrix JᵀJ is then block tridiagonal and a step costs
O(nb S³) instead of the O((nb S)³) of a dense solve. The problem supplies two functions
(the `BandedProblem` protocol):

- ``linearise(y, args) -> Linearisation``: the cost at y, g = Jᵀr (half the gradient of
  C) and the blocks of JᵀJ, where J is the Jacobian of the residuals r with respect to δ
  at δ = 0;
- ``retract(y, step, args) -> y``: the point y ⊞ δ. Any retraction whose derivative at
  δ = 0 is the one J was taken with will do (for rotations R exp(δ) or a first-order
  substitute): the solver's fixed points are those of the cost, not of the retraction.

The iteration (Madsen, Nielsen & Tingleff, "Methods for non-linear least squares problems",
2004, Algorithm 3.16, with Marquardt's diagonal scaling): at the best point so far, solve

    (JᵀJ + μ D) δ = −Jᵀr,   D = diag(JᵀJ), floored at 1e-6 × its largest entry per system,

and try y ⊞ δ. The trial is accepted if its cost is finite and lower; the damping μ
follows the gain ratio ρ = (actual decrease)/(decrease predicted by the linear model):
after an acceptance μ ← μ · max(1/3, 1 − (2ρ − 1)³) and ν ← 2, after a rejection
μ ← μ · ν and ν ← 2ν. Each iteration linearises once, at the trial point, so the compiled
loop holds one copy of the problem: an accepted trial's linearisation gives the next
step, and after a rejection the next iteration linearises the best point again (one extra
linearisation per rejection, instead of carrying the best point's normal equations).

Termination: **converged** when, at an accepted point, (i) the step that led there lowered
the cost by at most ``rtol · cost``, or (ii) the next step is at most ``atol`` in every
component (max norm, in the units of the step space; a step that small no longer moves
the point), or (iii) the linear model predicts that the next step lowers the cost by at
most ``rtol · cost`` while μ ≤ 1 (close to the Gauss–Newton model; at that level the
decrease is lost in rounding, in float32 especially). The run also ends, not converged,
when the initial point's cost is not finite or after ``max_steps`` linearisations. The
result is the best point seen, and ``converged`` is False whenever its cost or any of its
leaves is not finite.

`BandedLevenbergMarquardt` is an `optimistix.AbstractLeastSquaresSolver`: the function
given to ``optimistix.least_squares`` is the problem's ``linearise`` (it returns the banded
Gauss–Newton model, a `Linearisation`, rather than the residuals: that is how the solver
sees the band), and the solver holds the problem's ``retract``. optimistix's ``max_steps``
(each step is one linearisation), ``throw`` and ``has_aux`` apply; a traced step limit
(changing it does not recompile) may be given as ``options={"step_limit": n}``. The solve
is not differentiable: optimistix's implicit adjoint would differentiate ½Σ (function
output)², which here is not the cost, and the loop's selections (the first step's infinite
reference cost) give NaN through a checkpointed adjoint. `least_squares` is the same call
for a `BandedProblem`, returning an `LMSolution`.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from ._banded import Linearisation, solve_block_tridiagonal

__all__ = [
    "BandedLevenbergMarquardt",
    "BandedProblem",
    "LMSolution",
    "LMState",
    "Linearisation",
    "least_squares",
    "solve_block_tridiagonal",
]

Scalar = Float[Array, ""]


class BandedProblem(Protocol):
    """What `least_squares` needs from a problem (see the module docstring)."""

    def linearise(self, y: Any, args: Any) -> Linearisation:
        """The cost, Jᵀr and the blocks of JᵀJ at y."""
        ...

    def retract(self, y: Any, step: Float[Array, "nb *batch s"], args: Any) -> Any:
        """The point y ⊞ step."""
        ...


def add_step(y: Array, step: Array, args: Any) -> Array:
    """The retraction y + step of a single array y shaped like the step."""
    del args
    return y + step


class LMState(NamedTuple):
    """The iteration's state (see `BandedLevenbergMarquardt`).

    Attributes:
        best: the best point so far (the initial point before the first step).
        cost: its cost (inf before the first step).
        trial: the point the next step linearises.
        predicted: the decrease of the cost the linear model predicts for the trial.
        damping: μ.
        growth: ν, the factor of the next increase of μ.
        step_size: max |δ| of the last step computed.
        accepted: whether the last linearised point was accepted (if not, the trial is the
            best point, linearised again).
        num_steps: linearisations so far.
        done: whether the iteration has ended.
        converged: whether it ended by a convergence test.
    """

    best: Any
    cost: Scalar
    trial: Any
    predicted: Scalar
    damping: Scalar
    growth: Scalar
    step_size: Scalar
    accepted: Bool[Array, ""]
    num_steps: Int[Array, ""]
    done: Bool[Array, ""]
    converged: Bool[Array, ""]


class LMSolution(NamedTuple):
    """The result of `least_squares`.

    Attributes:
        value: the best point found (a pytree like the initial point).
        num_steps: the number of linearisations (integer array).
        converged: whether a convergence test ended the run and the result is finite
            (boolean array).
        cost: Σ r² at `value`.
    """

    value: Any
    num_steps: Int[Array, ""]
    converged: Bool[Array, ""]
    cost: Scalar


class BandedLevenbergMarquardt(optx.AbstractLeastSquaresSolver):
    """Levenberg–Marquardt on block-tridiagonal normal equations (see the module docstring).

    An `optimistix.AbstractLeastSquaresSolver` whose function returns the banded
    Gauss–Newton model: ``optimistix.least_squares(linearise, solver, y0, args)``. Each
    optimistix step linearises once; the y it carries is the best point so far. The
    settings may be traced values, so changing them does not recompile.

    Arguments:
        rtol: relative decrease of the cost below which an accepted step ends the run,
            in [0, 1).
        atol: max-norm of a step below which the run ends (units of the step space),
            finite and ≥ 0.
        initial_damping: μ at the start (relative to diag(JᵀJ)), finite and > 0.
            Concrete settings out of range raise a `ValueError` naming them.
        retract: the problem's ``retract(y, step, args)`` (default `add_step`, y + step).
        progress: None, or called inside the loop with the `LMState` after each step
            (e.g. to emit a `jax.debug.callback`); it is part of the compiled program.
        norm: optimistix's norm field (not read: the step test is in the max norm).
    """

    # Python floats or traced scalars (optimistix annotates them as floats).
    rtol: float
    atol: float
    initial_damping: float = 1e-3
    retract: Callable[[Any, Array, Any], Any] = eqx.field(static=True, default=add_step)
    progress: Callable[[LMState], None] | None = eqx.field(static=True, default=None)
    #: optimistix's interface asks for a norm; the step test is always in the max norm.
    norm: Callable[[Any], Scalar] = eqx.field(static=True, default=optx.max_norm)

    def __check_init__(self) -> None:
        """Concrete settings are checked (traced ones are taken as given): ``rtol`` in
        [0, 1) (at 1 any accepted step would end the run as converged), ``atol`` ≥ 0 and
        finite, ``initial_damping`` > 0 and finite."""
        _check_setting("rtol", self.rtol, 0.0, 1.0, "a number in [0, 1)")
        _check_setting("atol", self.atol, 0.0, np.inf, "a finite number ≥ 0")
        _check_setting("initial_damping", self.initial_damping, None, np.inf, "a finite number > 0")

    def init(self, fn, y, args, options, f_struct, aux_struct, tags) -> LMState:
        """The state before the first step (which linearises at `y`)."""
        del fn, args, options, f_struct, aux_struct, tags
        dtype = jnp.result_type(*jax.tree_util.tree_leaves(y))
        zero = jnp.zeros((), dtype)
        return LMState(
            best=y,
            cost=jnp.asarray(jnp.inf, dtype),
            trial=y,
            predicted=zero,
            damping=jnp.asarray(self.initial_damping, dtype),
            growth=jnp.asarray(2.0, dtype),
            step_size=jnp.asarray(jnp.inf, dtype),
            accepted=jnp.asarray(False),
            num_steps=jnp.asarray(0, jnp.int32),
            done=jnp.asarray(False),
            converged=jnp.asarray(False),
        )

    def step(self, fn, y, args, options, state: LMState, tags):
        """Linearises at the trial point, accepts or rejects it, and sets the next trial.

        Returns (the best point so far, the state, the function's aux at the trial)."""
        del y, options, tags
        lin, aux = fn(state.trial, args)
        # The trial is the best point itself: the first step, or the one after a rejection.
        again = ~state.accepted
        decrease = state.cost - lin.cost
        finite = jnp.isfinite(lin.cost)
        accept = finite & (again | (decrease > 0))
        # Nielsen's update; linearising the best point again changes neither μ nor ν.
        moved = accept & ~again
        rho = decrease / jnp.where(again, 1.0, state.predicted)
        factor = jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
        damping = jnp.where(
            moved,
            state.damping * factor,
            jnp.where(accept, state.damping, state.damping * state.growth),
        )
        damping = jnp.minimum(damping, jnp.asarray(1e30, damping.dtype))
        growth = jnp.where(moved, 2.0, jnp.where(accept, state.growth, 2.0 * state.growth))
        small_decrease = moved & (decrease <= self.rtol * lin.cost)
        step, predicted = _damped_step(lin, damping)
        step_size = jnp.max(jnp.abs(step))
        small_step = accept & (step_size <= self.atol)
        # The next step is not worth taking: the model (close to Gauss–Newton's while μ ≤ 1)
        # predicts a decrease below rtol · cost, which rounding could not even resolve.
        small_model = accept & (damping <= 1.0) & (predicted <= self.rtol * lin.cost)
        failed = again & ~finite  # the initial point's cost is not finite
        converged = ~failed & (small_decrease | small_step | small_model)
        best = jax.tree_util.tree_map(lambda a, b: jnp.where(accept, a, b), state.trial, state.best)
        ahead = self.retract(state.trial, step, args)
        new = LMState(
            best=best,
            cost=jnp.where(accept, lin.cost, state.cost),
            trial=jax.tree_util.tree_map(lambda a, b: jnp.where(accept, a, b), ahead, best),
            predicted=predicted,
            damping=damping,
            growth=growth,
            step_size=jnp.where(accept, step_size, state.step_size),
            accepted=accept,
            num_steps=state.num_steps + 1,
            done=converged | failed,
            converged=converged,
        )
        if self.progress is not None:
            self.progress(new)
        return best, new, aux

    def terminate(self, fn, y, args, options, state: LMState, tags):
        """Whether the iteration has ended, and how: converged (successful), the initial
        point's cost not finite (divergence) or ``options["step_limit"]`` reached."""
        del fn, y, args, tags
        limit = options.get("step_limit")
        at_limit = jnp.asarray(False) if limit is None else state.num_steps >= limit
        result = optx.RESULTS.where(
            state.converged,
            optx.RESULTS.successful,
            optx.RESULTS.where(
                state.done, optx.RESULTS.nonlinear_divergence, optx.RESULTS.successful
            ),
        )
        result = optx.RESULTS.where(
            ~state.done & at_limit, optx.RESULTS.nonlinear_max_steps_reached, result
        )
        return state.done | at_limit, result

    def postprocess(self, fn, y, aux, args, options, state: LMState, tags, result):
        """The best point, with ``stats`` "num_steps" (linearisations, int32), "cost" (Σ r²
        there) and "converged" (a convergence test ended the run and the point and its
        cost are finite)."""
        del fn, y, args, options, tags
        finite = jnp.isfinite(state.cost)
        for leaf in jax.tree_util.tree_leaves(state.best):
            finite = finite & jnp.all(jnp.isfinite(leaf))
        stats = {
            "num_steps": state.num_steps,
            "cost": state.cost,
            "converged": state.converged & finite,
        }
        return state.best, aux, stats


def _check_setting(name: str, value: Any, low: float | None, high: float, what: str) -> None:
    """A concrete real setting with low ≤ value < high (low None: value > 0), or a
    `ValueError` naming it; traced values pass."""
    if isinstance(value, jax.core.Tracer):
        return
    ok = not isinstance(value, (bool, np.bool_))
    if ok:
        try:
            a = np.asarray(value)
            ok = a.ndim == 0 and a.dtype.kind in "fiu"
        except (TypeError, ValueError):
            ok = False
    if ok:
        v = float(a)
        ok = (v > 0.0 if low is None else v >= low) and v < high
    if not ok:
        raise ValueError(f"`{name}` must be {what}, got {value!r}")


def _damped_step(model: Linearisation, damping: Scalar) -> tuple[Array, Scalar]:
    """δ = −(JᵀJ + μD)⁻¹ Jᵀr and the decrease δᵀ(μDδ − Jᵀr) the linear model predicts."""
    d = model.diagonal
    eye = jnp.eye(d.shape[-1], dtype=d.dtype)[(None,) * (d.ndim - 2)]
    diag = jnp.sum(d * eye, axis=-1)  # (nb, *batch, S)
    # Marquardt's scaling D = diag(JᵀJ), floored per system so that unknowns that no
    # residual sees keep a positive damping.
    axes = (0, diag.ndim - 1)
    scale = jnp.maximum(diag, 1e-6 * jnp.max(diag, axis=axes, keepdims=True))
    damped = d + (damping * scale)[..., :, None] * eye
    step = -solve_block_tridiagonal(damped, model.upper, model.gradient)
    predicted = jnp.sum(step * (damping * scale * step - model.gradient))
    return step, predicted


def least_squares(
    problem: BandedProblem,
    solver: BandedLevenbergMarquardt,
    y0: Any,
    args: Any,
    max_steps: int | Int[Array, ""],
    progress: Callable[[LMState], None] | None = None,
) -> LMSolution:
    """Minimises Σ r² of a block-tridiagonal problem from `y0` (traceable; jit it).

    ``optimistix.least_squares(problem.linearise, solver, y0, args)`` with the solver's
    ``retract`` set to ``problem.retract``, the step limit as a traced option (no
    recompilation when it changes) and ``throw=False``.

    Arguments:
        problem: a `BandedProblem`.
        solver: the `BandedLevenbergMarquardt` settings.
        y0: the initial point (a pytree).
        args: passed to the problem's functions.
        max_steps: the most linearisations (a traced integer is fine: no recompilation).
        progress: called inside the loop with the state after each step (e.g. to emit a
            `jax.debug.callback`); None traces nothing.

    Returns:
        An `LMSolution`.

    Raises:
        ValueError: a concrete `max_steps` that is not a positive integer.
    """
    if not isinstance(max_steps, jax.core.Tracer):
        steps = max_steps
        if isinstance(steps, jax.Array) and steps.ndim == 0 and steps.dtype.kind in "iu":
            steps = int(steps)
        if isinstance(steps, (bool, np.bool_)) or not isinstance(steps, numbers.Integral):
            raise ValueError(f"`max_steps` must be a positive integer, got {max_steps!r}")
        if int(steps) < 1:
            raise ValueError(f"`max_steps` must be a positive integer, got {max_steps!r}")
    solver = dataclasses.replace(solver, retract=problem.retract, progress=progress)
    sol: Any = optx.least_squares(
        problem.linearise,
        solver,
        y0,
        args,
        options={"step_limit": jnp.asarray(max_steps, jnp.int32)},
        max_steps=None,
        throw=False,
    )
    ok = sol.stats["converged"] & (sol.result == optx.RESULTS.successful)
    return LMSolution(sol.value, sol.stats["num_steps"], ok, sol.stats["cost"])


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
