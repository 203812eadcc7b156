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
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ._banded import solve_block_tridiagonal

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


class Linearisation(NamedTuple):
    """The Gauss–Newton model of Σ r² at a point.

    Attributes:
        diagonal: the diagonal blocks of JᵀJ, shape (nb, *batch, S, S).
        upper: the blocks above the diagonal, ``upper[i] = (JᵀJ)[i, i + 1]``, shape
            (nb, *batch, S, S); the last one couples to nothing and must be finite.
        gradient: Jᵀr (half the gradient of the cost), shape (nb, *batch, S).
        cost: Σ r², a scalar.
    """

    diagonal: Float[Array, "nb *batch s s"]
    upper: Float[Array, "nb *batch s s"]
    gradient: Float[Array, "nb *batch s"]
    cost: Scalar


class BandedProblem(Protocol):
    """What `least_squares` needs from a problem (see the module docstring)."""

    def linearise(self, y: Any, args: Any) -> Linearisation:
        """The cost, Jᵀr and the blocks of JᵀJ at y."""
        ...

    def retract(self, y: Any, step: Float[Array, "nb *batch s"], args: Any) -> Any:
        """The point y ⊞ step."""
        ...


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


class BandedLevenbergMarquardt(eqx.Module):
    """Levenberg–Marquardt on block-tridiagonal normal equations (see the module docstring).

    Shaped like an optimistix solver: `init`, `step`, `terminate` and `postprocess`, driven
    by `least_squares` in a `lax.while_loop`. The settings may be traced values, so
    changing them does not recompile.

    Arguments:
        rtol: relative decrease of the cost below which an accepted step ends the run.
        atol: max-norm of a step below which the run ends (units of the step space).
        initial_damping: μ at the start (relative to diag(JᵀJ)).
    """

    rtol: float | Scalar
    atol: float | Scalar
    initial_damping: float | Scalar = 1e-3

    def init(self, y0: Any) -> LMState:
        """The state before the first step (which linearises at `y0`)."""
        dtype = jnp.result_type(*jax.tree_util.tree_leaves(y0))
        zero = jnp.zeros((), dtype)
        return LMState(
            best=y0,
            cost=jnp.asarray(jnp.inf, dtype),
            trial=y0,
            predicted=zero,
            damping=jnp.asarray(self.initial_damping, dtype),
            growth=jnp.asarray(2.0, dtype),
            step_size=jnp.asarray(jnp.inf, dtype),
            accepted=jnp.asarray(False),
            num_steps=jnp.asarray(0, jnp.int32),
            done=jnp.asarray(False),
            converged=jnp.asarray(False),
        )

    def step(self, problem: BandedProblem, args: Any, state: LMState) -> LMState:
        """Linearises at the trial point, accepts or rejects it, and sets the next trial."""
        lin = problem.linearise(state.trial, args)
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
        ahead = problem.retract(state.trial, step, args)
        return LMState(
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

    def terminate(self, state: LMState) -> Bool[Array, ""]:
        """Whether the iteration has ended (by convergence or failure; not the step limit)."""
        return state.done

    def postprocess(self, state: LMState) -> LMSolution:
        """The best point and what the run reports about it."""
        finite = jnp.isfinite(state.cost)
        for leaf in jax.tree_util.tree_leaves(state.best):
            finite = finite & jnp.all(jnp.isfinite(leaf))
        return LMSolution(
            value=state.best,
            num_steps=state.num_steps,
            converged=state.converged & finite,
            cost=state.cost,
        )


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
    """

    def cond(s: LMState):
        return ~solver.terminate(s) & (s.num_steps < max_steps)

    def body(s: LMState):
        s = solver.step(problem, args, s)
        if progress is not None:
            progress(s)
        return s

    return solver.postprocess(jax.lax.while_loop(cond, body, solver.init(y0)))
