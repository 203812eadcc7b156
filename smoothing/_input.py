"""Input handling shared by the averages and the smoother (private).

What bad input gives (docs/smoothing.md has the table):

- A wrong type, an empty set, a set without an averaged axis or weights of the wrong shape
  always raise ``ValueError`` at trace time, naming the argument.
- Negative or non-finite weights, or weights whose sum over the averaged axis is zero,
  raise ``ValueError`` when they are concrete. Under ``jit`` (traced weights) the average
  of such a set is NaN in every component, and the computation runs on harmless stand-in
  weights so that gradients stay finite (a double-where on the weights). With validation
  on (`lie.checks`), traced bad weights are reported by name (``weights``) instead.
- Valid weights are rescaled by their largest entry before use: the averages are scale
  invariant, and after the rescaling no sum can overflow or underflow, whatever the scale
  of the weights (1e-300 and 1e300 in float64 both work). Weights are cast to the
  rotations' dtype first; concrete weights that underflow to zero there raise.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import lie

from ._reduce import fused_sums

Array = jax.Array


# ---------------------------------------------------------------------------------------
# Groups as raw arrays.


def split_group(x: Any, name: str) -> tuple[Array, Array | None, type[lie.Group]]:
    """(wxyz (*b, 4), translation (*b, 3) or None, the group type) of an `SO3` / `SE3`."""
    if not isinstance(x, lie.Group):
        raise ValueError(f"`{name}` must be a lie.SO3 or lie.SE3, got {type(x).__name__}")
    rotation, translation = x.parts()
    return rotation.wxyz, translation, type(x)


def build_group(cls: type[lie.Group], q: Array, t: Array | None) -> Any:
    """The inverse of `split_group` (unchecked: `q` comes from the library's kernels)."""
    return cls.from_parts(lie.SO3(wxyz=q), t)


def unit(q: Array) -> Array:
    """q/‖q‖ for quaternions (*, 4) of a moderate norm (an `SO3`'s are unit; validation
    checks them), written out in a few operations.

    For arrays that many passes read: XLA recomputes an elementwise producer inside each
    of its consumers, and `lie.quaternion.normalize` (robust at any scale, a few dozen
    operations) would be copied into every one of them; it is applied to results instead.
    """
    w, x, y, z = q[..., 0:1], q[..., 1:2], q[..., 2:3], q[..., 3:4]
    return q * jax.lax.rsqrt(w * w + x * x + y * y + z * z)


def check_group_values(q: Array, t: Array | None, name: str) -> None:
    """With validation on: the rotations must be non-zero and finite, translations finite."""
    lie.checks.check_nonzero_quaternion(q, name)
    if t is not None:
        lie.checks.check_finite(t, f"{name}` translation `")


# ---------------------------------------------------------------------------------------
# Value checks under validation that lie.checks has no ready-made function for.


def _raise_at(name: str, what: str, shape: tuple[int, ...]):
    def callback(any_bad, flat_index):
        if bool(any_bad):
            where = tuple(int(i) for i in np.unravel_index(int(flat_index), shape))
            raise lie.checks.CheckError(f"`{name}` {what} (first at index {where})")

    return callback


def report_if(bad: Array, name: str, what: str) -> None:
    """With validation on, raises `lie.checks.CheckError` naming `name` if any `bad`.

    On concrete input it raises now; under ``jit`` it raises from the compiled program
    (through ``jax.debug.callback``), like the checks in `lie.checks`.
    """
    if not lie.checks.is_enabled() or bad.size == 0:
        return
    shape = tuple(bad.shape)
    flat = jnp.reshape(bad, (-1,))
    if lie.checks.is_concrete(flat):
        _raise_at(name, what, shape)(np.any(flat), np.argmax(flat))
        return
    jax.debug.callback(_raise_at(name, what, shape), jnp.any(flat), jnp.argmax(flat))


# ---------------------------------------------------------------------------------------
# Weights.


def prepare_weights(weights: Any, batch_shape: tuple[int, ...], dtype, name: str = "weights"):
    """Checks the weights of a set of batch shape (*b, N); concrete bad values raise here.

    Returns:
        The weights as an array of shape (*b, N) in `dtype` (ones when `weights` is None).
        Traced bad values are masked later by `mask_bad_weights`.
    """
    if len(batch_shape) == 0:
        raise ValueError(
            "an average needs a set: the input has batch shape () but the average reduces "
            "over the last batch axis"
        )
    if batch_shape[-1] == 0:
        raise ValueError(f"cannot average an empty set (batch shape {batch_shape})")
    if weights is None:
        # numpy, not jnp: an eager jnp.ones is a compiled program of its own (a first call
        # pays for its compilation); the means compile the arrays they are given anyway.
        return np.ones(batch_shape, np.dtype(dtype))
    w = real_array(weights, name)
    if tuple(w.shape) != tuple(batch_shape):
        if w.ndim > len(batch_shape):
            raise ValueError(
                f"`{name}` has shape {tuple(w.shape)}, the rotations have batch shape {batch_shape}"
            )
        try:
            w = jnp.broadcast_to(w, batch_shape)
        except ValueError:
            raise ValueError(
                f"`{name}` has shape {tuple(w.shape)}, which does not broadcast to the "
                f"batch shape {batch_shape} of the rotations"
            ) from None
    if lie.checks.is_concrete(weights):
        # Checked on the input itself: under an outer jit even jnp ops on constants trace.
        wn = np.broadcast_to(np.asarray(weights, np.float64), batch_shape)
        if not np.all(np.isfinite(wn)):
            raise ValueError(f"`{name}` must be finite")
        if np.any(wn < 0):
            raise ValueError(f"`{name}` must be non-negative")
        if np.any(np.max(wn, axis=-1) <= 0):
            raise ValueError(f"`{name}` must not sum to zero over the averaged axis")
    else:
        report_if(bad_weight_rows(w), name, "must be finite, non-negative and not all zero")
    if lie.checks.is_concrete(weights):
        cast = np.broadcast_to(np.asarray(weights, np.float64), batch_shape).astype(dtype)
        if not np.all(np.max(cast, axis=-1) > 0):
            raise ValueError(f"`{name}` underflow to zero in {np.dtype(dtype).name}")
    w = w.astype(dtype)
    return w


def bad_weight_rows(w: Array) -> Array:
    """(*b,) True where a row of w (*b, N) has a negative or non-finite entry or is all 0."""
    return jnp.any(w < 0, axis=-1) | jnp.any(~jnp.isfinite(w), axis=-1) | ~jnp.any(w > 0, axis=-1)


def rescale(w: Array) -> tuple[Array, Array]:
    """(w / s, s) for non-negative rows w (*b, N) with a positive finite maximum, where
    s (*b,) is the power of two that puts each row's maximum in [½, 1).

    A power of two (`jnp.ldexp`), not the maximum itself: XLA divides by multiplying with
    the reciprocal, and 1/max of a float32 above 2¹²⁶ is subnormal, which the CPU flushes
    to zero.
    """
    _, e = jnp.frexp(jnp.max(w, axis=-1))
    return jnp.ldexp(w, -e[..., None]), jnp.ldexp(jnp.ones_like(w[..., 0]), e)


def mask_bad_weights(w: Array) -> tuple[Array, Array, Array]:
    """(w_safe, scale, bad) for weights (*b, N).

    Rows flagged in `bad` (*b,) (see `bad_weight_rows`) are replaced by ones. Every row of
    `w_safe` is divided by `scale` (*b,) (see `rescale`), so that its maximum lies in
    [½, 1) and its sum in [½, N): no later sum or product of weights overflows or
    underflows.
    """
    bad = bad_weight_rows(w)
    w = jnp.where(bad[..., None], jnp.ones_like(w), w)
    return *rescale(w), bad


def nan_where(bad: Array, x: Array) -> Array:
    """x with NaN in every component of the rows where `bad` (*b,) is True; x (*b, d)."""
    return jnp.where(bad[..., None], jnp.full_like(x, jnp.nan), x)


def translation_mean(t: Array | None, w: Array, bad: Array) -> Array | None:
    """Σ w_k t_k / Σ w_k over the last batch axis: t (*b, N, 3), w (*b, N) -> (*b, 3)."""
    if t is None:
        return None
    sx, sy, sz, total = fused_sums(w * t[..., 0], w * t[..., 1], w * t[..., 2], w)
    return nan_where(bad, jnp.stack([sx, sy, sz], axis=-1) / total[..., None])


# ---------------------------------------------------------------------------------------
# Iterative means: the start and the tolerances.


def check_init(init: Any, q: Array, default: str = "quaternion") -> tuple[str, Array | None]:
    """(init_mode, q_init or None) from the public `init` argument of an iterative mean
    (None: the `default` start, ``"quaternion"`` or ``"chordal"``)."""
    if init is None:
        return default, None
    if isinstance(init, str):
        if init not in ("quaternion", "chordal"):
            raise ValueError(f"`init` must be 'quaternion', 'chordal' or an SO3, got {init!r}")
        return init, None
    q0, t0, _ = split_group(init, "init")
    if t0 is not None:
        raise ValueError("`init` must be an SO3 (the start rotation), got an SE3")
    if tuple(q0.shape[:-1]) != tuple(q.shape[:-2]):
        raise ValueError(
            f"`init` has batch shape {tuple(q0.shape[:-1])}, expected {tuple(q.shape[:-2])}"
        )
    lie.checks.check_nonzero_quaternion(q0, "init")
    return "array", q0.astype(q.dtype)


def solver_tolerances(dtype, rtol: float | None, atol: float | None) -> tuple[float, float]:
    """(rtol, atol), defaulting to ``lie.tolerance(dtype, "solve")``; refuses bad values
    (not a number, negative, NaN or infinite: an infinite tolerance would report any
    first step as converged)."""
    tol = lie.tolerance(dtype, "solve")
    rtol = tol if rtol is None else rtol
    atol = tol if atol is None else atol
    for name, value in (("rtol", rtol), ("atol", atol)):
        if not (is_number(value) and 0 <= value < np.inf):
            raise ValueError(f"`{name}` must be a finite non-negative number, got {value!r}")
    return float(rtol), float(atol)


def is_number(value: Any) -> bool:
    """True for a Python or numpy real scalar that is not a boolean (nor a string)."""
    if isinstance(value, (bool, np.bool_)):
        return False
    return isinstance(value, (int, float, np.floating, np.integer))


def check_flag(value: Any, name: str) -> bool:
    """`value` as a bool if it is one (Python or numpy): a string such as "no" is truthy."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"`{name}` must be True or False, got {value!r}")
    return bool(value)


def real_array(x: Any, name: str) -> Array:
    """`x` as a JAX array if it holds real numbers (booleans count as 0/1 weights);
    strings, None entries and other objects raise ValueError naming `name`."""
    dtype = getattr(x, "dtype", None)
    if dtype is None:
        try:
            dtype = np.asarray(x).dtype
        except (TypeError, ValueError):  # ragged sequences
            dtype = np.dtype(object)
    if np.dtype(dtype).kind not in "biuf":
        raise ValueError(f"`{name}` must hold real numbers, got {x!r} (dtype {dtype})")
    return jnp.asarray(x)


def check_positive_int(value: Any, name: str, minimum: int = 1) -> int:
    """`value` as a Python int if it is an integer ≥ `minimum` (numpy integers accepted)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"`{name}` must be an integer ≥ {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"`{name}` must be an integer ≥ {minimum}, got {value!r}")
    return int(value)


def prepare(
    R: Any, weights: Any, name: str = "R"
) -> tuple[Array, Array | None, type[lie.Group], Array]:
    """(q, t, group type, w) of the public arguments of an average, checked."""
    q, t, cls = split_group(R, name)
    check_group_values(q, t, name)
    w = prepare_weights(weights, tuple(q.shape[:-1]), q.dtype)
    return q, t, cls, w


class Problem(NamedTuple):
    """The checked arguments of an iterative average (see `prepare_iterative`)."""

    q: Array  # (*b, N, 4)
    t: Array | None  # (*b, N, 3)
    cls: type[lie.Group]
    w: Array  # (*b, N)
    init_mode: str
    q_init: Array | None  # (*b, 4)
    max_steps: int
    rtol: float
    atol: float


def prepare_iterative(
    R: Any,
    weights: Any,
    init: Any,
    max_steps: Any,
    rtol: Any,
    atol: Any,
    min_steps: int = 1,
    default_init: str = "quaternion",
) -> Problem:
    """`prepare` plus the start, step limit and tolerances of an iterative average."""
    q, t, cls, w = prepare(R, weights)
    init_mode, q_init = check_init(init, q, default_init)
    steps = check_positive_int(max_steps, "max_steps", minimum=min_steps)
    rtol, atol = solver_tolerances(q.dtype, rtol, atol)
    return Problem(q, t, cls, w, init_mode, q_init, steps, rtol, atol)


def finish(cls: type[lie.Group], mean: Array, t_mean: Array | None, info: Any, with_info: bool):
    """The public result of an average: the group, or (group, info) with `with_info`."""
    out = build_group(cls, mean, t_mean)
    return (out, info) if with_info else out
