"""The abstract spline: evaluation, rates, time reference, extrapolation and batches,
written once.

Every spline of this package is an `AbstractSpline` (an `equinox.Module`; the concrete
kinds are final and override nothing the base defines). A spline is a valid time range, a
table of per-segment data, a segment lookup and a segment kernel:

- **The segment table** `_table` (*batch, S, K): what the kind precomputes per segment.
- **The segment lookup** `_locate`: the segment row, local coordinate τ and 1/h of each
  evaluation time (`searchsorted` on the key times for `AbstractKnotSpline`, a floor on
  the uniform grid for the B-spline).
- **The segment kernel** `_kernel`: the value and its τ-derivatives on gathered rows.

The base class writes once what every kind shares: `evaluate`, `angular_velocity`,
`angular_acceleration` and, for SE(3)-valued splines, `linear_velocity` and
`linear_acceleration` (τ-derivatives scaled by the segment's 1/h).

- **Time reference** (`t_ref`): a static Python float (pytree aux data, never traced).
  Concrete key times (float64 on the host) are stored as offsets from it in the keys'
  dtype, so epoch-scale times keep their resolution in float32. Concrete evaluation times
  are reduced to offsets in float64 on the host; traced ones in their own dtype. Concrete
  key times within their span of zero keep ``t_ref = 0``; traced key times always do.
- **Valid range and extrapolation** (`time_range`, ``extrapolate=``): outside the range
  the result is NaN (``"nan"``, the default), the end value with zero rates
  (``"clamp"``), or the end segment's formula continued (``"extrapolate"``). The end
  points are inside the range.
- **Batches**: keys with leading batch axes (*batch, N); key times shared (N,) or per
  element (*batch, N). The last axis of the evaluation times is time and its leading axes
  broadcast against the batch: t of shape (T,) gives (*batch, T); (*batch, T) is
  elementwise; a scalar t gives (*batch,). Batch shapes are read off the leaves, so a
  spline built inside `vmap` and returned from it evaluates correctly outside.

Memory: an evaluation of more than `DIRECT_POINTS` points (batch rows × times) loops over
chunks of `CHUNK_POINTS` points, writing each into the output in place, so that its peak
memory is the output plus one chunk's temporaries (one program for all points holds
several times the output; docs/memory.md). The chunk size is decided at trace time from
the shapes; smaller evaluations are one program. The same holds under `jit`, `vmap` and
`grad`.

Compilation: the evaluation core and each kind's precomputation are compiled with
`lie.compilation.jit` (`equinox.filter_jit`; the precomputations as solver programs), so
that eager calls run one cached program each instead of dispatching (and compiling) every
primitive separately; inside a caller's `jit` they inline. The evaluation core never reads `t_ref`
(it sees offsets only), so it runs on a copy with ``t_ref = 0``: splines that differ only
in their reference time share one program.

Constructors validate their concrete arguments on the host (errors show the caller's
values; the checks are in `splines._keys`), then precompute their segment tables with
plain `jax.numpy` in a compiled function.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from collections.abc import Callable
from typing import Any, NamedTuple, TypeVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

import lie
from lie.compilation import jit

__all__ = ["AbstractKnotSpline", "AbstractSpline", "Segment", "row_values"]


#: Evaluations of at most this many points (batch rows × times) are one computation; larger
#: ones loop over chunks of `CHUNK_POINTS` points, so that their peak memory is the output
#: plus one chunk's temporaries (a direct evaluation holds several times its output: XLA
#: materialises each intermediate, ~100 bytes per point, at the full length).
DIRECT_POINTS = 1 << 18
#: Up to this many (points × knots) an evaluation finds its segments by comparing every
#: point with every knot (`KnotSpline._locate`), beyond it by binary search.
COMPARE_ALL = 1 << 17
#: Points per chunk of a large evaluation (see `DIRECT_POINTS`): small enough that a chunk's
#: intermediates stay in the CPU's caches (smaller chunks ran slower, larger ones no
#: faster).
CHUNK_POINTS = 1 << 14

S = TypeVar("S", bound="AbstractSpline")
F = TypeVar("F", bound=Callable[..., Any])


class Segment(NamedTuple):
    """What a segment kernel returns for P points (derivatives with respect to τ).

    Attributes:
        rotation: unit quaternions (wxyz), shape (P, 4).
        translation: translations, shape (P, 3), or None for SO(3)-valued splines.
        angular: body angular rates (dω/dτ⁰ = ω_τ, then its τ-derivative), each (P, 3):
            as many as the requested order.
        linear: derivatives of the translation with respect to τ (world frame), each
            (P, 3), as many as the requested order (empty for SO(3)-valued splines).
    """

    rotation: Array
    translation: Array | None
    angular: tuple[Array, ...]
    linear: tuple[Array, ...]


def row_values(x: Array, b: Array | None, n_rows: int) -> Array:
    """A per-batch-element quantity (shape () or (*batch,)) as a column (R, 1)."""
    if x.ndim == 0 or b is None:
        return jnp.broadcast_to(jnp.reshape(x, (-1,))[:1], (n_rows,))[:, None]
    return jnp.reshape(x, (-1,))[b][:, None]


# ---------------------------------------------------------------------------------------
# The base classes.


class AbstractSpline(eqx.Module):
    """A spline on SO(3) or SE(3) (abstract): batched, time-referenced, policy on range.

    Subclasses provide the fields `t_ref` and `extrapolate` (both static) and `_table` (the
    per-segment data, shape (*batch, S, K): the batch shape and dtype are read off it), the
    type of the values, the valid range `_bounds` (offsets), the segment lookup `_locate`
    and the segment kernel `_kernel`.
    """

    t_ref: eqx.AbstractVar[float]
    extrapolate: eqx.AbstractVar[str]
    _table: eqx.AbstractVar[Array]

    # Equality and hash by identity, both (an equinox Module compares by tree equality and
    # hashes its leaves, which fails for array fields): bound methods are then hashable
    # and comparable, so ``jax.jit(spline.evaluate)`` works. Compare two splines' values
    # with ``equinox.tree_equal``.
    def __eq__(self, other: object) -> bool:
        """Identity: a spline equals only itself (values: ``equinox.tree_equal``)."""
        return self is other

    def __hash__(self) -> int:
        """Identity, consistent with `__eq__`."""
        return id(self)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """The batch shape (*batch,) of the spline (read off its segment table)."""
        return tuple(self._table.shape[:-2])

    @property
    def dtype(self) -> Any:
        """The float dtype of the spline's data."""
        return self._table.dtype

    # ---- what a kind supplies -----------------------------------------------------------

    @property
    @abc.abstractmethod
    def value_type(self) -> type:
        """The type of the values, `lie.SO3` or `lie.SE3`."""

    @abc.abstractmethod
    def _bounds(self) -> tuple[Array, Array]:
        """Offsets (from `t_ref`) of the valid range's ends, each shape () or (*batch,)."""

    @abc.abstractmethod
    def _locate(self, s: Array, b: Array | None) -> tuple[Array, Array, Array]:
        """Segment rows, local coordinates and 1/h of offsets s (R, T), flattened to P.

        Arguments:
            s: time offsets inside the range (or beyond it, to extrapolate), shape (R, T).
            b: the flat batch index of each row, shape (R,), or None (one spline).

        Returns:
            (row (P, K), tau (P,), inv_h (P,)) with P = R·T.
        """

    @abc.abstractmethod
    def _kernel(self, row: Array, tau: Array, order: int) -> Segment:
        """The segment kernel: value and τ-derivatives up to `order` (0, 1 or 2).

        Arguments:
            row: the segments' data (the kind's own layout), shape (P, K).
            tau: local coordinates, shape (P,).
            order: the highest derivative needed.
        """

    # ---- shared --------------------------------------------------------------------------
    def _absolute(self, offset: Array) -> Any:
        """t_ref + offset: float64 numpy when concrete, in the offsets' dtype when traced."""
        if lie.checks.is_concrete(offset):
            return np.asarray(offset, np.float64) + self.t_ref
        return offset + self.t_ref

    @property
    def time_range(self) -> tuple[Any, Any]:
        """The valid time range (start, end), end points included; each () or (*batch,).

        Absolute times (`t_ref` added): float64 numpy values for a concrete spline, traced
        values (in the spline's dtype) under `jit`.
        """
        lo, hi = self._bounds()
        return self._absolute(lo), self._absolute(hi)

    def _offsets(self, t: Any) -> Array:
        """Evaluation times as offsets from `t_ref` in the spline's dtype.

        Concrete t: subtracted in float64 on the host; traced t: in t's own dtype.
        """
        dtype = self.dtype
        if lie.checks.is_concrete(t):
            x = np.asarray(t)
            if x.dtype.kind not in "fiu":
                raise ValueError(f"`t` must be real, got dtype {x.dtype}")
            if self.t_ref == 0.0:
                return jnp.asarray(t, dtype)
            return jnp.asarray((x.astype(np.float64) - self.t_ref).astype(dtype))
        traced = jnp.asarray(t)
        kind = traced.dtype
        if not jnp.issubdtype(kind, jnp.floating) and not jnp.issubdtype(kind, jnp.integer):
            raise ValueError(f"`t` must be real, got dtype {kind}")
        if not jnp.issubdtype(kind, jnp.floating):
            traced = traced.astype(dtype)
        if self.t_ref != 0.0:
            traced = traced - self.t_ref  # in t's own dtype
        return traced.astype(dtype)

    def _for_compiled(self: S) -> S:
        """This spline with ``t_ref = 0`` for the compiled core, which sees offsets only.

        The copy shares every field but `t_ref` and is made as equinox's `tree_unflatten`
        makes a Module: without the constructor (the kinds' constructors take keys and
        options, not fields, so `dataclasses.replace` cannot call them, and `eqx.tree_at`
        replaces leaves only, while `t_ref` is static). Creating it is O(number of
        fields), with no array operation.
        """
        if self.t_ref == 0.0:
            return self
        out = object.__new__(type(self))
        for f in dataclasses.fields(self):
            object.__setattr__(out, f.name, getattr(self, f.name))
        object.__setattr__(out, "t_ref", 0.0)
        return out

    def _points(self, s: Array, order: int, linear: bool, chunking: tuple[int, int] | None):
        """The compiled core: values (order 0) or one rate of offsets s, any shape.

        Up to `chunking[0]` points (batch rows times times) are one computation; more run
        in chunks of about `chunking[1]` points (see `_in_chunks`). None: the defaults
        `DIRECT_POINTS` and `CHUNK_POINTS`.
        """
        direct, chunk = (DIRECT_POINTS, CHUNK_POINTS) if chunking is None else chunking
        batch = self.batch_shape
        if s.ndim == 0:
            out_shape = batch
            rows, width = math.prod(batch), 1
        else:
            lead = _time_batch(batch, tuple(s.shape))
            out_shape = (*lead, s.shape[-1])
            rows, width = math.prod(lead), s.shape[-1]
        s2 = jnp.broadcast_to(s, out_shape).reshape(rows, width)
        b = None
        if batch:
            index = jnp.arange(math.prod(batch), dtype=jnp.int32).reshape(batch)
            lead_shape = out_shape if s.ndim == 0 else out_shape[:-1]
            b = jnp.broadcast_to(index, lead_shape).reshape(rows)
        lo, hi = self._bounds()
        lo, hi = row_values(lo, b, rows), row_values(hi, b, rows)

        def points(s2, b, lo, hi):
            return self._rows(s2, b, lo, hi, order, linear)

        if rows * width <= direct:
            outs = points(s2, b, lo, hi)
        else:
            outs = _in_chunks(points, s2, b, lo, hi, chunk)
        return tuple(None if x is None else x.reshape(*out_shape, x.shape[-1]) for x in outs)

    def _rows(self, s2: Array, b: Array | None, lo: Array, hi: Array, order: int, linear: bool):
        """Values or one rate at offsets s2 (R, T) of rows b (R,) or None (one spline),
        whose valid ranges are [lo, hi] (R, 1): a tuple of (R·T, d) arrays (or None)."""
        inside = (s2 >= lo) & (s2 <= hi)
        policy = self.extrapolate
        if policy == "nan":
            # Double where: the kernel only ever sees times inside the range, so a time
            # outside (or NaN) cannot put a NaN into the gradients of the keys.
            s_eval = jnp.where(inside, s2, jnp.broadcast_to(lo, s2.shape))
        elif policy == "clamp":
            s_eval = jnp.clip(s2, lo, hi)
        else:
            s_eval = s2
        row, tau, inv_h = self._locate(s_eval, b)
        seg = self._kernel(row, tau, order)
        if order == 0:
            outs: tuple = (seg.rotation, seg.translation)
        else:
            rate = (seg.linear if linear else seg.angular)[order - 1]
            scale = inv_h if order == 1 else inv_h * inv_h
            rate = rate * scale[:, None]
            if policy == "clamp":
                # The clamped curve stands still outside the range.
                outside = ((s2 < lo) | (s2 > hi)).reshape(-1)
                rate = jnp.where(outside[:, None], jnp.zeros_like(rate), rate)
            outs = (rate,)
        if policy == "nan":
            keep = inside.reshape(-1)[:, None]
            outs = tuple(None if x is None else jnp.where(keep, x, jnp.nan) for x in outs)
        return outs

    def _evaluate(
        self, t: Any, order: int, linear: bool = False, chunking: tuple[int, int] | None = None
    ):
        s = self._offsets(t)
        return _evaluate_compiled(self._for_compiled(), s, order, linear, chunking)

    # ---- the public methods --------------------------------------------------------------
    def evaluate(self, t: ArrayLike) -> Any:
        """The spline at times t.

        Arguments:
            t: times, shape (*lead, T) (the last axis is time; `lead` broadcasts against
                the batch shape) or a scalar. Times are absolute, concrete or traced:
                concrete times have `t_ref` subtracted in float64 on the host, traced
                times (under `jit`) in their own dtype. Under `jit` pass float64 times
                (x64 on) for epoch-scale times; with x64 off (float32 arguments) build
                the spline from key times relative to a reference of your own and pass
                t relative to it too (docs/splines.md).

        Returns:
            An `SO3` (or `SE3` for SE(3)-valued splines) of batch shape
            (*broadcast(batch, lead), T), or (*batch,) for a scalar t.
        """
        rotation, translation = self._evaluate(t, 0)
        if translation is None:
            return lie.SO3(wxyz=rotation)
        return lie.SE3(lie.SO3(wxyz=rotation), translation)

    def angular_velocity(self, t: ArrayLike) -> Float[Array, "*batch T 3"]:
        """Body angular velocity ω (Ṙ = R[ω]×) at times t.

        Arguments:
            t: times, as for `evaluate`.

        Returns:
            ω in rad per unit of time, shape (*broadcast(batch, lead), T, 3).
        """
        return self._evaluate(t, 1)[0]

    def angular_acceleration(self, t: ArrayLike) -> Float[Array, "*batch T 3"]:
        """Body angular acceleration ω̇ at times t.

        Arguments:
            t: times, as for `evaluate`.

        Returns:
            ω̇, shape (*broadcast(batch, lead), T, 3).
        """
        return self._evaluate(t, 2)[0]

    def _check_linear(self) -> None:
        if self.value_type is not lie.SE3:
            raise ValueError(
                f"linear velocity/acceleration need an SE3-valued spline; this "
                f"{type(self).__name__} is SO3-valued"
            )

    def linear_velocity(self, t: ArrayLike) -> Float[Array, "*batch T 3"]:
        """Derivative of the translation (world frame) at times t, for SE(3) values.

        Arguments:
            t: times, as for `evaluate`.

        Returns:
            shape (*broadcast(batch, lead), T, 3).
        """
        self._check_linear()
        return self._evaluate(t, 1, linear=True)[0]

    def linear_acceleration(self, t: ArrayLike) -> Float[Array, "*batch T 3"]:
        """Second derivative of the translation (world frame) at times t, for SE(3) values.

        Arguments:
            t: times, as for `evaluate`.

        Returns:
            shape (*broadcast(batch, lead), T, 3).
        """
        self._check_linear()
        return self._evaluate(t, 2, linear=True)[0]


def _time_batch(batch: tuple[int, ...], shape: tuple[int, ...]) -> tuple[int, ...]:
    """The leading axes of evaluation times of `shape` broadcast against the spline's
    `batch`, or a `ValueError` naming `t`, its shape and the batch shape."""
    try:
        return tuple(np.broadcast_shapes(batch, shape[:-1]))
    except ValueError:
        fits = "(" + ", ".join([*map(str, batch), "T"]) + ")"
        raise ValueError(
            f"`t` of shape {shape} does not fit the spline's batch shape {batch}: the last "
            f"axis of `t` is time and its leading axes {shape[:-1]} must broadcast against "
            f"{batch} (pass t of shape (T,), {fits} or a scalar)"
        ) from None


def _evaluate_points(
    spline: AbstractSpline, s: Array, order: int, linear: bool, chunking: tuple[int, int] | None
):
    """`AbstractSpline._points` as one compiled program per kind, shapes and order."""
    return spline._points(s, order, linear, chunking)


_evaluate_compiled = jit(_evaluate_points)


def _in_chunks(points: Callable, s2: Array, b: Array | None, lo: Array, hi: Array, chunk: int):
    """`points(s2, b, lo, hi)` (flat (R·T, d) outputs) over chunks of about `chunk` points.

    A chunk is C = min(T, chunk) consecutive times of max(1, chunk // C) rows, so its
    temporaries are those of about `chunk` points. A ``lax.fori_loop`` over the chunks
    writes each chunk's values into the (R, T, d) outputs in place (the last chunk of a
    row, or the last rows, shifted back to end at the edge: a few points are computed
    twice, nothing is padded or concatenated), so the peak memory is the output plus one
    chunk. Returns the outputs, shape (R, T, d).
    """
    rows, width = s2.shape
    wc = min(width, chunk)
    rc = min(rows, max(1, chunk // wc))
    n_w, n_r = -(-width // wc), -(-rows // rc)

    def piece(r0, w0):
        s_c = jax.lax.dynamic_slice(s2, (r0, w0), (rc, wc))
        b_c = None if b is None else jax.lax.dynamic_slice_in_dim(b, r0, rc)
        lo_c = jax.lax.dynamic_slice_in_dim(lo, r0, rc)
        hi_c = jax.lax.dynamic_slice_in_dim(hi, r0, rc)
        outs = points(s_c, b_c, lo_c, hi_c)
        return tuple(None if x is None else x.reshape(rc, wc, x.shape[-1]) for x in outs)

    def body(i, outs):
        r0 = jnp.minimum((i // n_w) * rc, rows - rc)
        w0 = jnp.minimum((i % n_w) * wc, width - wc)
        new = piece(r0, w0)
        return tuple(
            None if o is None else jax.lax.dynamic_update_slice(o, x, (r0, w0, 0))
            for o, x in zip(outs, new, strict=True)
        )

    zero = jnp.zeros((), jnp.int32)
    shapes = jax.eval_shape(piece, zero, zero)
    init = tuple(
        None if x is None else jnp.zeros((rows, width, x.shape[-1]), x.dtype) for x in shapes
    )
    return jax.lax.fori_loop(0, n_r * n_w, body, init)


class AbstractKnotSpline(AbstractSpline):
    """A spline whose segments join at key times (segment lookup by `searchsorted`).

    The fields every such kind has (its constructor sets them; `prepare_keys` gives the
    first three): `extrapolate`, `t_ref`, `_knots` (key time offsets, (N,) or
    (*batch, N)) and `_table` (per-segment rows [t_i, 1/h_i, data…], shape
    (*batch, N − 1, K); see `segment_table`).
    """

    _knots: Array
    _table: Array
    t_ref: float = eqx.field(static=True)
    extrapolate: str = eqx.field(static=True)

    @property
    def times(self) -> Any:
        """The key times, shape (N,) or (*batch, N) (absolute: `t_ref` added)."""
        return self._absolute(self._knots)

    def _bounds(self) -> tuple[Array, Array]:
        return self._knots[..., 0], self._knots[..., -1]

    def _locate(self, s: Array, b: Array | None) -> tuple[Array, Array, Array]:
        knots, table = self._knots, self._table
        n_seg, width = table.shape[-2], table.shape[-1]
        # Few points times knots: every point compared with every knot, one fused
        # reduction (a smaller program, and faster at this size); otherwise the binary
        # search as an unrolled loop (fastest on CPU for many points).
        few = s.size * knots.shape[-1] <= COMPARE_ALL
        method = "compare_all" if few else "scan_unrolled"
        if knots.ndim == 1:
            i = jnp.searchsorted(knots, s, side="right", method=method) - 1
        else:
            per_row = knots.reshape(-1, knots.shape[-1])[b]

            def search(k, x):
                return jnp.searchsorted(k, x, side="right", method=method)

            i = jax.vmap(search)(per_row, s) - 1
        i = jnp.clip(i, 0, n_seg - 1)
        if b is not None:
            i = b[:, None] * n_seg + i
        row = table.reshape(-1, width)[i.reshape(-1)]
        inv_h = row[:, 1]
        tau = (s.reshape(-1) - row[:, 0]) * inv_h
        return row[:, 2:], tau, inv_h
