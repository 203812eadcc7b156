"""Comparing trajectories: time association, alignment and pose errors.

What SLAM evaluation does before it reports an error: match the estimate's timestamps to
the reference's (optionally after a constant time offset, given or estimated), express the
estimate in the reference's frame with the best transform of the matched poses, then
measure the errors (`lie.metrics`).

Alignments (`align`), each the transform S with S·estimate ≈ reference:

- ``"se3"``: the rigid motion minimising Σ ‖p_ref − (R p_est + t)‖² over the matched
  positions (Umeyama 1991, "Least-squares estimation of transformation parameters between
  two point patterns", with the determinant correction so that R is a rotation);
- ``"sim3"``: the same with a scale s (monocular estimates have an arbitrary scale);
- ``"origin"``: S = T_ref,0 T_est,0⁻¹, so that the first poses coincide;
- ``"4dof"``: a rotation about the gravity axis (yaw) and a translation only — what a
  visual-inertial estimate leaves unobservable, since it knows where "down" is;
- ``"none"``: the identity.

Any of the fits can use only the first n matched poses (``n=``). The result is a
`lie.sim3.Sim3` (rotation, translation, scale; also importable from here), applied with
`Sim3.apply` (points) or `Sim3.apply_to` (poses, trajectories).

Every fit judges degeneracy relative to the data's scale (`lie._fits`): positions that
coincide (their spread within 100 ε of their magnitude, at any point, not only the
origin), 4dof positions on one line along the gravity axis, and uncorrelated sets raise a
`ValueError` naming the argument on concrete input and give NaN under `jit`. The offset
search (`estimate_offset`, `TimeOffset`) lives in `lie.offset` and is re-exported here.
"""

from __future__ import annotations

import functools
import warnings
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from . import _fits, arrays, checks
from . import quaternion as quat
from ._base import Group
from ._fits import ALIGNMENTS
from ._numerics import tolerance
from ._padding import bucket_size, pad_rows
from .compilation import kernel
from .offset import TimeOffset, _nearest, _seconds, estimate_offset
from .se3 import SE3
from .sim3 import Sim3
from .so3 import SO3, geodesic_distance
from .trajectory import Trajectory, _finite_float

__all__ = [
    "ALIGNMENTS",
    "Sim3",
    "TimeOffset",
    "align",
    "align_umeyama",
    "associate",
    "associate_trajectories",
    "estimate_offset",
    "pose_errors",
]


def __dir__() -> list[str]:
    return list(__all__)


# ---------------------------------------------------------------------------------------
# Time association.


def _host_times(x: Any, name: str, where: str) -> np.ndarray:
    if isinstance(x, Trajectory):
        return x.timestamps
    if isinstance(x, jax.core.Tracer):
        raise TypeError(
            f"`{name}` of `{where}` is traced (inside jit/vmap/grad): association runs on "
            f"the host, call it outside the transformation"
        )
    t = np.asarray(x, np.float64)
    if t.ndim != 1:
        raise ValueError(f"`{name}` must have shape (N,), got {t.shape}")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise ValueError(f"`{name}` must be finite: index {int(bad[0])} is {t[bad[0]]!r}")
    down = np.flatnonzero(np.diff(t) < 0)
    if down.size:
        raise ValueError(f"`{name}` must be sorted: index {int(down[0]) + 1} is out of order")
    return t


def associate(
    t_query: Any, t_reference: Any, max_dt: float, *, offset: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Matches each query time (+ `offset`) to the nearest reference time within `max_dt`.

    Each reference time is used at most once (the closest query wins). Works on float64
    numpy times (epoch seconds need float64), on the host.

    Arguments:
        t_query: times, shape (N,), sorted (or a `Trajectory`).
        t_reference: times, shape (M,), sorted (or a `Trajectory`).
        max_dt: the largest accepted |t_query + offset − t_reference|, seconds.
        offset: seconds added to the query times before matching (a constant clock offset
            of the query's source; `estimate_offset` estimates it).

    Returns:
        (i_query, i_reference): integer index arrays of equal length K ≤ min(N, M), with
        increasing i_query (and increasing i_reference).

    Raises:
        ValueError: times that are not 1-D, finite and sorted; an empty reference; a
            negative or non-finite `max_dt` or `offset`.
    """
    tq = _host_times(t_query, "t_query", "associate")
    tr = _host_times(t_reference, "t_reference", "associate")
    max_dt = _seconds(max_dt, "max_dt")
    off = _finite_float(offset, "offset")
    if tr.size == 0:
        raise ValueError("`t_reference` is empty")
    if tq.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    # Differences relative to the reference's start keep the float64 resolution of the
    # offsets (epoch seconds themselves resolve only ~0.24 µs).
    t0 = tr[0]
    q, r = (tq - t0) + off, tr - t0
    ns_q, ns_r = (getattr(x, "stamps_ns", None) for x in (t_query, t_reference))
    shared = bool(np.any(np.diff(tq) == 0) or np.any(np.diff(tr) == 0))
    if ns_q is not None and ns_r is not None and shared:
        # Rows closer than float64 epoch seconds resolve (they share a second) and exact
        # stamps on both sides: offsets from the reference's first stamp in integer ns
        # keep them apart. Otherwise the float64 seconds, as evo matches them.
        q = (ns_q - ns_r[0]) * 1e-9 + off
        r = (ns_r - ns_r[0]) * 1e-9
    j, dist = _nearest(r, q)
    ok = dist <= max_dt
    iq, ir, dist = np.flatnonzero(ok), j[ok], dist[ok]
    if iq.size == 0:
        return iq, ir
    # One query per reference time: keep the closest.
    order = np.lexsort((dist, ir))
    first = np.concatenate([[True], np.diff(ir[order]) != 0])
    keep = np.sort(order[first])
    return iq[keep], ir[keep]


def associate_trajectories(
    reference: Trajectory, estimate: Trajectory, max_dt: float = 0.01, *, offset: float = 0.0
) -> tuple[Trajectory, Trajectory]:
    """The matched rows of two trajectories (`associate` of their times).

    Arguments:
        reference, estimate: `Trajectory` objects.
        max_dt: the largest accepted time difference, seconds (default 10 ms, evo's
            ``t_max_diff``).
        offset: seconds added to the estimate's times before matching.

    Returns:
        (reference rows, estimate rows): two trajectories of equal length K whose k-th rows
        belong together; each keeps its own timestamps, and their reports say how they
        were matched.

    Raises:
        ValueError: as `associate`, or if no row matches (the message shows both spans).
    """
    if not isinstance(reference, Trajectory) or not isinstance(estimate, Trajectory):
        raise ValueError(
            f"`reference` and `estimate` must be Trajectory objects, got "
            f"{type(reference).__name__} and {type(estimate).__name__}"
        )
    ie, ir = associate(estimate, reference, max_dt, offset=offset)
    if ie.size == 0:
        raise ValueError(
            f"no estimate time is within {max_dt} s of a reference time (offset {offset} s): "
            f"the reference spans [{reference.timestamps[0]!r}, {reference.timestamps[-1]!r}] "
            f"s and the estimate [{estimate.timestamps[0]!r}, {estimate.timestamps[-1]!r}] s"
        )
    how = f"matched within {max_dt:g} s (offset {offset:g} s)"
    ref = reference._take(ir, ir, f"{how}: {ir.size} of {len(reference)} rows")
    est = estimate._take(ie, ie, f"{how}: {ie.size} of {len(estimate)} rows")
    return ref, est


# ---------------------------------------------------------------------------------------
# Alignment.


def _points_and_weights(source: Any, target: Any, weights: Any) -> tuple[Array, Array, Array]:
    x = arrays.as_float_array(source, "source", (3,))
    y = arrays.as_float_array(target, "target", (3,))
    if x.ndim != 2 or x.shape != y.shape:
        raise ValueError(
            f"`source` and `target` must both have shape (N, 3), got {x.shape} and {y.shape}"
        )
    dtype = jnp.result_type(x.dtype, y.dtype)
    x, y = x.astype(dtype), y.astype(dtype)
    if weights is None:
        w: Any = np.ones(x.shape[:1], np.dtype(dtype))  # a constant: no program of its own
    else:
        w = arrays.as_float_array(weights, "weights").astype(dtype)
        if w.shape != x.shape[:1]:
            raise ValueError(f"`weights` must have shape ({x.shape[0]},), got {w.shape}")
        if arrays.is_concrete(w):
            wn = np.asarray(w)
            if not np.all(np.isfinite(wn) & (wn >= 0)) or not wn.sum() > 0:
                raise ValueError("`weights` must be finite, non-negative and not all zero")
    if not arrays.is_concrete(w):
        # Traced weights cannot raise: negative ones, or all zero, make the whole fit NaN.
        w = jnp.where(jnp.all(w >= 0) & (jnp.sum(w) > 0), w, jnp.nan)
    x = checks.check_finite(x, "source")
    y = checks.check_finite(y, "target")
    return x, y, w


def _check_points(x: Any, y: Any, w: Any, g: Any, names, what: str, noun: str) -> None:
    """Concrete points: refuses degenerate ones (`lie._fits.check_points`, naming the
    argument) and warns when se3/sim3 points are collinear; traced ones pass (the fit is
    then NaN where degenerate)."""
    if not all(arrays.is_concrete(a) for a in (x, y, w, g)):
        return
    g64 = None if g is None else np.asarray(g, np.float64)
    d = _fits.check_points(x, y, w, g64, names, what, x.dtype, noun)
    if g is None and d[1] <= tolerance(x.dtype, "unit") * d[0]:
        warnings.warn(
            f"{what}: the {noun} are (nearly) collinear, so the rotation about their line "
            f"is not determined by the fit (singular values {d.tolist()})",
            RuntimeWarning,
            stacklevel=3,
        )


def _checked(fit: tuple, what: str, dtype: Any) -> tuple:
    """A concrete fit that came out NaN although the host test passed (a fit at the
    edge of the dtype's resolution) is refused as well."""
    if all(arrays.is_concrete(a) for a in fit) and not all(
        np.all(np.isfinite(np.asarray(a))) for a in fit
    ):
        raise ValueError(
            f"{what}: the fit is not defined at the resolution of {np.dtype(dtype).name} "
            f"(the points nearly coincide, or are nearly uncorrelated)"
        )
    return fit


def align_umeyama(
    source: Any, target: Any, *, with_scale: bool = False, weights: Any = None
) -> tuple[SE3, Array]:
    """The rigid (or similarity) transform that best maps `source` points onto `target`.

    Minimises Σ w_k ‖target_k − (s R source_k + t)‖² (Umeyama 1991), with the determinant
    correction so that R is a rotation. Differentiable and traceable. Degeneracy is judged
    relative to the data's scale (`lie._fits`): on concrete input coincident `source` or
    `target` points (spread within 100 ε of their magnitude) and uncorrelated point sets
    raise `ValueError` naming the argument, collinear points warn (the rotation about
    their line is then arbitrary); under `jit` a degenerate fit is NaN.

    Arguments:
        source: points, shape (N, 3), N ≥ 3 not all collinear.
        target: points, shape (N, 3).
        with_scale: also estimate the scale s (Sim(3)); otherwise s = 1.
        weights: optional non-negative weights, shape (N,).

    Returns:
        (T, s): an `SE3` (batch shape ()) with T(p) = R p + t, and the scale s (a scalar
        array; 1 without `with_scale`). The similarity is p ↦ s R p + t (see `align` for
        the same as a `Sim3`).
    """
    x, y, w = _points_and_weights(source, target, weights)
    if x.shape[0] < 3:
        raise ValueError(f"align_umeyama needs at least 3 point pairs, got {x.shape[0]}")
    _check_points(x, y, w, None, ("source", "target"), "align_umeyama", "points")
    g: Any = np.zeros(3, np.dtype(x.dtype))
    fit = _run_fit(x, y, w, g, "sim3" if with_scale else "se3")
    q, t, scale = _checked(fit, "align_umeyama", x.dtype)
    return SE3(SO3(wxyz=q), t), scale


@functools.partial(kernel, static_argnames="method")
def _fit(x: Array, y: Array, w: Array, g: Array, method: str):
    """(wxyz, t, s) of the se3 / sim3 / 4dof fit of y ≈ s R x + t, all NaN where the fit
    is degenerate (`lie._fits.degenerate`)."""
    if method == "4dof":
        # The yaw ψ about unit axis g and translation t minimising Σ w ‖y − (R_g(ψ) x + t)‖².
        sin_part, cos_part, mx, my = _fits.yaw_core(jnp, x, y, w, g)
        q = quat.exp(jnp.arctan2(sin_part, cos_part) * g)
        t, scale = my - quat.rotate(q, mx), jnp.ones((), x.dtype)
        axis, d0 = g, jnp.hypot(sin_part, cos_part)
    else:
        r, t, scale, d = _fits.umeyama_core(jnp, x, y, w, method == "sim3")
        q, axis, d0 = quat.from_matrix(r), None, d[0]
    bad = _fits.degenerate(jnp, x, y, w, axis, d0, _fits.relative_tolerance(x.dtype))
    return tuple(jnp.where(bad, jnp.nan, a) for a in (q, t, scale))


def _run_fit(x: Array, y: Array, w: Array, g: Array, method: str):
    """`_fit`, with concrete points padded by zero-weight rows to a size class (one
    compilation for similar lengths); traced points go straight in."""
    if not all(arrays.is_concrete(a) for a in (x, y, w, g)):
        return _fit(x, y, w, g, method)
    size = bucket_size(x.shape[0])
    zero = np.zeros(3, x.dtype)
    xp, yp = pad_rows(x, size, zero), pad_rows(y, size, zero)
    return _fit(xp, yp, pad_rows(w, size, np.zeros((), w.dtype)), g, method)


def _poses(x: Any, name: str) -> SE3:
    poses = x.poses if isinstance(x, Trajectory) else x
    if not isinstance(poses, SE3) or len(poses.batch_shape) != 1:
        shape = poses.batch_shape if isinstance(poses, SE3) else type(poses).__name__
        raise ValueError(
            f"`{name}` must be an SE3 of batch shape (N,) or a Trajectory, got {shape}"
        )
    return poses


def align(
    reference: Any,
    estimate: Any,
    method: str = "se3",
    *,
    n: int | None = None,
    gravity: Any = (0.0, 0.0, 1.0),
    weights: Any = None,
) -> Sim3:
    """The transform S with S·estimate ≈ reference, for matched poses (see the module doc).

    Arguments:
        reference, estimate: matched poses, `SE3` of batch shape (N,) each (the k-th poses
            belong together, e.g. from `associate_trajectories`), or `Trajectory` objects
            of equal length.
        method: ``"se3"``, ``"sim3"``, ``"origin"``, ``"4dof"`` or ``"none"``.
        n: use only the first n pose pairs (se3/sim3 need n ≥ 3, 4dof n ≥ 2); None: all.
            ``"origin"`` always uses the first pair.
        gravity: the gravity axis of both frames for ``"4dof"``, shape (3,) (normalised).
        weights: optional non-negative weights of the pairs, shape (N,) (se3/sim3/4dof).

    Returns:
        A `Sim3` (scale 1 except for ``"sim3"``). Traceable under `jit` for SE3 inputs.

    Raises:
        ValueError: unknown `method`, mismatched or too few poses, a zero `gravity`, or
            degenerate positions of `estimate` or `reference` (coincident; for 4dof on one
            line along `gravity`; uncorrelated), judged relative to their magnitude (under
            `jit` the result is NaN instead); a `RuntimeWarning` when se3/sim3 positions
            are collinear.
    """
    if method not in ALIGNMENTS:
        raise ValueError(f"`method` must be one of {ALIGNMENTS}, got {method!r}")
    ref, est = _poses(reference, "reference"), _poses(estimate, "estimate")
    if ref.batch_shape != est.batch_shape:
        raise ValueError(
            f"`reference` and `estimate` must hold matched poses of equal length, got "
            f"{ref.batch_shape[0]} and {est.batch_shape[0]} (associate them first)"
        )
    checks.check_group(ref, "reference")
    checks.check_group(est, "estimate")
    dtype = jnp.result_type(ref.dtype, est.dtype)
    total = ref.batch_shape[0]
    count = _fits.aligned_count(n, total, "n")
    if method == "none":
        return Sim3.identity(dtype)
    if total == 0:
        raise ValueError("`reference` and `estimate` are empty")
    if method == "origin":
        q_ref, q_est = ref.rotation.wxyz[0].astype(dtype), est.rotation.wxyz[0].astype(dtype)
        q = quat.canonical(quat.multiply(q_ref, quat.conjugate(q_est)))
        t = ref.translation[0].astype(dtype) - quat.rotate(q, est.translation[0].astype(dtype))
        return Sim3(SO3(wxyz=q), t, jnp.ones((), dtype))
    x: Any = est.translation
    y: Any = ref.translation
    w_all: Any = None if weights is None else arrays.as_float_array(weights, "weights")
    if w_all is not None and w_all.shape != (total,):
        raise ValueError(f"`weights` must have shape ({total},), got {w_all.shape}")
    if all(arrays.is_concrete(a) for a in (x, y, w_all)):
        # Host slices: an eager JAX slice would compile for every new length.
        x, y = np.asarray(x, dtype)[:count], np.asarray(y, dtype)[:count]
        w_all = None if w_all is None else np.asarray(w_all)
    else:
        x, y = x[:count].astype(dtype), y[:count].astype(dtype)
    x, y, w = _points_and_weights(x, y, None if w_all is None else w_all[:count])
    g: Any = np.zeros(3, np.dtype(dtype))
    if method == "4dof":
        if count < 2:
            raise ValueError(f"a 4-DoF alignment needs at least 2 pose pairs, got {count}")
        g = arrays.as_float_array(gravity, "gravity", (3,)).astype(dtype)
        if g.shape != (3,):
            raise ValueError(f"`gravity` must have shape (3,), got {g.shape}")
        if arrays.is_concrete(g):
            g_norm = float(np.linalg.norm(np.asarray(g, np.float64)))
            if not (np.isfinite(g_norm) and g_norm > 0):
                raise ValueError(f"`gravity` must be a finite non-zero vector, got {g}")
        g = g / jnp.sqrt(jnp.sum(g * g))
    elif count < 3:
        raise ValueError(f"a {method} alignment needs at least 3 pose pairs, got {count}")
    what = f"align({method!r})"
    names = ("estimate", "reference")
    _check_points(x, y, w, g if method == "4dof" else None, names, what, "positions")
    q, t, scale = _checked(_run_fit(x, y, w, g, method), what, dtype)
    return Sim3(SO3(wxyz=q), t, scale)


# ---------------------------------------------------------------------------------------
# Per-pose errors.


def pose_errors(estimate: Group, reference: Group) -> tuple[jax.Array, jax.Array]:
    """Per-pose rotation and translation errors of `estimate` against `reference`.

    Arguments:
        estimate, reference: `SE3` (or `SO3`, then the translation error is zero) with
            broadcastable batch shapes.

    Returns:
        (rotation_error, translation_error): the relative angle in radians and the distance
        between the positions, each of the broadcast batch shape.
    """
    if not isinstance(estimate, Group) or type(estimate) is not type(reference):
        raise ValueError(
            f"`estimate` and `reference` must both be SE3 or both SO3, got "
            f"{type(estimate).__name__} and {type(reference).__name__}"
        )
    checks.check_group(estimate, "estimate")
    checks.check_group(reference, "reference")
    (r_est, t_est), (r_ref, t_ref) = estimate.parts(), reference.parts()
    rot = geodesic_distance(r_est, r_ref)
    if t_est is None or t_ref is None:
        return rot, jnp.zeros_like(rot)
    diff = t_est - t_ref
    return rot, jnp.sqrt(jnp.sum(diff * diff, axis=-1))
