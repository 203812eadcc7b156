"""`assert_close`: group-aware comparison of concrete values for tests.

Rotations are compared by the geodesic angle of a⁻¹b (so q and −q are equal), poses by
that angle and the distance of their translations, similarities by those and their
scales, arrays elementwise as numpy's ``assert_allclose`` does. Everything is computed on
the host in float64 from the given values; nothing is compiled.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._base import Group
from .._numerics import tolerance
from ..se3 import SE3
from ..sim3 import Sim3
from ..so3 import SO3
from ..trajectory import Trajectory

__all__ = ["assert_close", "default_tolerance"]

# Default atol and rtol by the itemsize of the less precise floating input.
_DEFAULTS = {2: 1e-2, 4: 1e-5, 8: 1e-10}
# Timestamps: a nanosecond, or this many float64 spacings at their magnitude.
_TIME_ULPS = 4
_MAX_REPORTED = 8
_SPECIAL = (Group, Sim3, Trajectory)


def default_tolerance(dtype: Any) -> float:
    """The default `atol` and `rtol` of `assert_close` for `dtype`.

    Arguments:
        dtype: a floating dtype (an integer or boolean dtype gives 0: exact comparison).

    Returns:
        1e-2 for 16-bit floats, 1e-5 for float32, 1e-10 for float64 (a Python float).
    """
    dt = np.dtype(dtype)
    if not _inexact(dt):
        return 0.0
    if jnp.issubdtype(dt, jnp.complexfloating):
        return _DEFAULTS[min(8, dt.itemsize // 2)]
    return _DEFAULTS[min(8, max(2, dt.itemsize))]


def assert_close(
    actual: Any, expected: Any, *, atol: float | None = None, rtol: float | None = None
) -> None:
    """Raises `AssertionError` unless `actual` and `expected` are equal to a tolerance.

    Both may be an `SO3`, `SE3`, `Sim3`, `Trajectory`, an array (numpy, JAX, or a Python
    number), or a pytree (dicts, lists, tuples, equinox modules) of them with the same
    structure. Leaves are compared pairwise:

    - `SO3`: by the angle θ = ‖log(a⁻¹b)‖ of each element, θ ≤ atol (radians); q and −q
      are the same rotation. A quaternion whose norm is not 1 to
      ``lie.tolerance(dtype, "unit")`` fails (compare ``.wxyz`` as arrays to compare raw
      parameters).
    - `SE3`: the angle as for SO3, and the translations by their distance,
      ‖t_a − t_b‖ ≤ atol + rtol ‖t_b‖.
    - `Sim3`: as SE3, and the scales by |s_a − s_b| ≤ atol + rtol |s_b|.
    - `Trajectory`: the timestamps to a nanosecond (or 4 float64 spacings at epoch-scale
      times, whichever is larger), the integer stamps exactly, and the poses as SE3.
    - arrays: |a − b| ≤ atol + rtol |b| elementwise (numpy's rule); integer and boolean
      arrays exactly unless a tolerance is given.

    Batch and array shapes must be equal (no broadcasting); the types must match (an SO3
    is not an SE3 nor an array). As in numpy, NaN equals NaN in the same place (a
    quaternion with a non-finite component equals another such one at the same index),
    NaN against a number fails, and infinities must match in sign.

    Tolerances: `atol` and `rtol` default to `default_tolerance` of the less precise of the
    two values' dtypes (1e-5 for float32, 1e-10 for float64; exact for integers), each
    independently: ``atol=1e-6`` keeps the default `rtol`.

    The message names, for every differing leaf, its pytree path, the count of failing
    elements, the worst element's index and both values (quaternions wxyz, translations),
    with the angle between the rotations in degrees and the translation difference.

    Arguments:
        actual: the value under test.
        expected: the reference, of the same structure, types and shapes.
        atol: absolute tolerance (radians for angles, the translations' unit for
            translations), a float ≥ 0.
        rtol: relative tolerance (translations, scales and arrays), a float ≥ 0.

    Raises:
        AssertionError: the values differ (the message says where and by how much).
        TypeError: a value is traced (under `jit`, `vmap` or `grad`): this is a test
            helper and needs concrete values; compare the function's outputs instead.
        ValueError: `atol` or `rtol` is negative or not finite.
    """
    for name, value in (("atol", atol), ("rtol", rtol)):
        if value is not None and not (np.isfinite(value) and value >= 0):
            raise ValueError(f"`{name}` must be a finite number ≥ 0, got {value!r}")
    _require_concrete(actual, expected)
    pa, ta = jax.tree_util.tree_flatten_with_path(actual, is_leaf=_is_special)
    pe, te = jax.tree_util.tree_flatten_with_path(expected, is_leaf=_is_special)
    if not _same_structure(ta, te):
        raise AssertionError(_structure_message(pa, pe, ta, te))
    failures: list[str] = []
    for (path, a), (_, e) in zip(pa, pe, strict=True):
        failures += _compare_leaf(jax.tree_util.keystr(path), a, e, atol, rtol)
    if failures:
        shown = failures[:_MAX_REPORTED]
        more = len(failures) - len(shown)
        tail = [f"... and {more} more differing leaves"] if more else []
        raise AssertionError("\n".join(["values differ:", *shown, *tail]))


def _same_structure(ta: Any, te: Any) -> bool:
    try:
        return bool(ta == te)
    except (TypeError, ValueError):  # static fields whose == is not a bool (arrays, groups)
        return str(ta) == str(te)


def _is_special(x: Any) -> bool:
    return isinstance(x, _SPECIAL)


def _require_concrete(*trees: Any) -> None:
    leaves = jax.tree_util.tree_leaves(trees, is_leaf=lambda x: isinstance(x, Trajectory))
    for leaf in leaves:
        if isinstance(leaf, jax.core.Tracer):
            raise TypeError(
                "lie.testing.assert_close needs concrete values, got a traced array (it "
                "was called under jit, vmap or grad): compare the outputs of the "
                "transformed function outside it"
            )


def _structure_message(pa: Sequence, pe: Sequence, ta: Any, te: Any) -> str:
    ka = [jax.tree_util.keystr(p) for p, _ in pa]
    ke = [jax.tree_util.keystr(p) for p, _ in pe]
    only_a = [k for k in ka if k not in set(ke)]
    only_e = [k for k in ke if k not in set(ka)]
    lines = ["the structures differ:"]
    if only_a:
        lines.append(f"  only in actual: {_where(only_a[0])}" + _more(only_a))
    if only_e:
        lines.append(f"  only in expected: {_where(only_e[0])}" + _more(only_e))
    if not (only_a or only_e):
        lines += [f"  actual   {ta}", f"  expected {te}"]
    return "\n".join(lines)


def _more(keys: list[str]) -> str:
    return f" (and {len(keys) - 1} more)" if len(keys) > 1 else ""


def _where(path: str) -> str:
    return path if path else "(top level)"


def _type_name(x: Any) -> str:
    if isinstance(x, _SPECIAL):
        return type(x).__name__
    return "array" if hasattr(x, "shape") and hasattr(x, "dtype") else type(x).__name__


def _compare_leaf(path: str, a: Any, e: Any, atol: float | None, rtol: float | None) -> list[str]:
    if _is_special(a) or _is_special(e):
        if type(a) is not type(e):
            return [f"at {_where(path)}: actual is {_type_name(a)}, expected is {_type_name(e)}"]
        if isinstance(a, Trajectory):
            return _compare_trajectory(path, a, e, atol, rtol)
        return _compare_group(path, a, e, atol, rtol)
    return _compare_array(path, a, e, atol, rtol)


def _host(x: Any) -> np.ndarray:
    return np.asarray(x)


def _inexact(dt: np.dtype) -> bool:
    # jnp's test: numpy does not count bfloat16 and the other ml_dtypes floats as inexact
    return bool(jnp.issubdtype(dt, jnp.inexact))


def _numeric(x: np.ndarray) -> np.ndarray:
    """x, with ml_dtypes floats (bfloat16, float8) as float32 so that numpy computes."""
    if _inexact(x.dtype) and not np.issubdtype(x.dtype, np.inexact):
        return x.astype(np.float32)
    return x


def _tolerances(
    dtypes: Sequence[Any], atol: float | None, rtol: float | None
) -> tuple[float, float, Any]:
    floats = [np.dtype(d) for d in dtypes if _inexact(np.dtype(d))]
    low = min(floats, key=lambda d: d.itemsize) if floats else None
    default = default_tolerance(low) if low is not None else 0.0
    a = default if atol is None else float(atol)
    r = default if rtol is None else float(rtol)
    return a, r, low


def _fmt(x: Any) -> str:
    """Values as the shortest decimals that round-trip in their own dtype."""
    x = np.asarray(x)
    if x.ndim == 0:
        return str(x[()])
    return "[" + ", ".join(str(v) for v in x.reshape(-1)) + "]"


def _index(flat: int, shape: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(int(i) for i in np.unravel_index(flat, shape)) if shape else ()


def _score(err: np.ndarray, tol: np.ndarray | float) -> np.ndarray:
    """err / tol with 0/0 = 0 and x/0 = inf (NaN errors are set to inf by the callers)."""
    tol = np.broadcast_to(np.asarray(tol, np.float64), err.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(tol > 0, err / np.where(tol > 0, tol, 1.0), np.where(err > 0, np.inf, 0.0))
    return s


# ---------------------------------------------------------------------------------------
# Arrays.


def _compare_array(path: str, a: Any, e: Any, atol: float | None, rtol: float | None) -> list[str]:
    a, e = _host(a), _host(e)
    where = _where(path)
    if not (_inexact(a.dtype) or a.dtype.kind in "biu") or not (
        _inexact(e.dtype) or e.dtype.kind in "biu"
    ):
        same = a.shape == e.shape and bool(np.all(a == e))
        return [] if same else [f"at {where}: actual {a!r} != expected {e!r}"]
    if a.shape != e.shape:
        return [f"at {where}: shapes differ: actual {a.shape}, expected {e.shape}"]
    at, rt, _ = _tolerances([a.dtype, e.dtype], atol, rtol)
    dtypes = (a.dtype, e.dtype)
    a, e = _numeric(a), _numeric(e)
    work = np.result_type(a.dtype, e.dtype, np.float64)
    x, y = a.astype(work), e.astype(work)
    both_nan = np.isnan(x) & np.isnan(y)
    equal = (a == e) | both_nan
    # A non-finite value equals only the same non-finite value (NaN, or ±inf of one sign).
    mismatch = ~equal & ~(np.isfinite(x) & np.isfinite(y))
    with np.errstate(invalid="ignore", over="ignore"):
        err = np.where(equal | mismatch, 0.0, np.abs(x - y)).astype(np.float64)
        bound = at + rt * np.abs(np.where(np.isfinite(y), y, 0.0)).astype(np.float64)
    score = np.where(mismatch, np.inf, _score(err, bound))
    bad = score > 1
    if not bad.any():
        return []
    k = int(np.argmax(np.where(bad, score, -1.0)))
    i = _index(k, a.shape)
    head = (
        f"at {where}: array {a.shape} {_dtype_names(*dtypes)} "
        f"(|actual − expected| ≤ {at:.1e} + {rt:.1e}·|expected|): "
        f"{int(bad.sum())} of {a.size} elements differ; worst at index {i}:"
    )
    xa, ye = x.reshape(-1)[k], y.reshape(-1)[k]
    lines = [
        head,
        f"  actual   {_fmt(a.reshape(-1)[k])}",
        f"  expected {_fmt(e.reshape(-1)[k])}",
    ]
    with np.errstate(invalid="ignore", divide="ignore"):
        d = abs(xa - ye)
        rel = d / abs(ye) if ye != 0 else np.inf
    lines.append(f"  |difference| {d:.3e} (relative {rel:.3e})")
    return ["\n".join(lines)]


def _dtype_names(*dtypes: Any) -> str:
    names = sorted({np.dtype(d).name for d in dtypes})
    return names[0] if len(names) == 1 else " vs ".join(np.dtype(d).name for d in dtypes)


# ---------------------------------------------------------------------------------------
# Groups.


def _parts(g: Any) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(wxyz, translation or None, scale or None) as host arrays."""
    if isinstance(g, SO3):
        return _host(g.wxyz), None, None
    if isinstance(g, SE3):
        return _host(g.rotation.wxyz), _host(g.translation), None
    if isinstance(g, Sim3):
        return _host(g.rotation.wxyz), _host(g.translation), _host(g.scale)
    rotation, translation = g.parts()  # another Group: its rotation and translation
    return _host(rotation.wxyz), None if translation is None else _host(translation), None


def _rotation_angle(qa: np.ndarray, qe: np.ndarray) -> np.ndarray:
    """The angle of conj(qa) ⊗ qe (radians, float64), scale invariant in both."""
    qa, qe = qa.astype(np.float64), qe.astype(np.float64)
    aw, av = qa[..., 0], qa[..., 1:]
    ew, ev = qe[..., 0], qe[..., 1:]
    w = aw * ew + np.sum(av * ev, -1)
    v = aw[..., None] * ev - ew[..., None] * av - np.cross(av, ev)
    return 2.0 * np.arctan2(np.linalg.norm(v, axis=-1), np.abs(w))


def _compare_group(path: str, a: Any, e: Any, atol: float | None, rtol: float | None) -> list[str]:
    kind = type(a).__name__
    where = _where(path)
    qa, ta, sa = _parts(a)
    qe, te, se = _parts(e)
    shape = qa.shape[:-1]
    if qa.shape != qe.shape:
        return [f"at {where}: batch shapes differ: actual {kind} {shape}, expected {qe.shape[:-1]}"]
    dtypes = [x.dtype for x in (qa, ta, sa, qe, te, se) if x is not None]
    at, rt, low = _tolerances(dtypes, atol, rtol)
    unit = tolerance(low if low is not None else np.float64, "unit")

    # Rotations: non-finite matches non-finite; a non-unit quaternion fails.
    fin_a, fin_e = np.isfinite(qa).all(-1), np.isfinite(qe).all(-1)
    with np.errstate(invalid="ignore", over="ignore"):
        na = np.linalg.norm(qa.astype(np.float64), axis=-1)
        ne = np.linalg.norm(qe.astype(np.float64), axis=-1)
        angle = _rotation_angle(qa, qe)
    nonunit = (fin_a & (np.abs(na - 1) > unit)) | (fin_e & (np.abs(ne - 1) > unit))
    rot_err = np.where(fin_a & fin_e, angle, np.where(fin_a == fin_e, 0.0, np.inf))
    rot_err = np.where(nonunit, np.inf, rot_err)
    score = _score(rot_err, at)
    reasons = {"nonunit": nonunit, "nan": fin_a != fin_e}

    dist = None
    if ta is not None and te is not None:
        dist, bound = _distance(ta, te, at, rt)
        score = np.maximum(score, _score(dist, bound))
    sdiff = None
    if sa is not None and se is not None:
        sdiff, sbound = _distance(sa[..., None], se[..., None], at, rt)
        score = np.maximum(score, _score(sdiff, sbound))
    bad = score > 1
    if not bad.any():
        return []
    k = int(np.argmax(np.where(bad, score, -1.0).reshape(-1)))
    i = _index(k, shape)
    flat = lambda x: x.reshape((-1, *x.shape[len(shape) :]))[k]  # noqa: E731
    tol_text = f"angle ≤ {at:.1e} rad"
    if dist is not None:
        tol_text += f", ‖Δt‖ ≤ {at:.1e} + {rt:.1e}·‖t‖"
    head = (
        f"at {where}: {kind} batch shape {shape} {_dtype_names(qa.dtype, qe.dtype)} "
        f"({tol_text}): {int(bad.sum())} of {int(np.prod(shape, dtype=int))} elements "
        f"differ; worst at index {i}:"
    )
    lines = [
        head,
        f"  actual   wxyz {_fmt(flat(qa))}",
        f"  expected wxyz {_fmt(flat(qe))}",
    ]
    if flat(reasons["nan"]):
        lines.append("  one quaternion is not finite, the other is")
    elif flat(reasons["nonunit"]):
        lines.append(
            f"  not a unit quaternion: norms {float(flat(na)):.9g} and {float(flat(ne)):.9g} "
            f"(tolerance {unit:.1e})"
        )
    else:
        th = float(flat(angle))
        lines.append(f"  angle between them {np.degrees(th):.6g}° ({th:.3e} rad)")
    if ta is not None and te is not None and dist is not None:
        lines += [f"  actual   xyz {_fmt(flat(ta))}", f"  expected xyz {_fmt(flat(te))}"]
        lines.append(f"  translation difference ‖Δt‖ {float(flat(dist)):.3e}")
    if sa is not None and se is not None and sdiff is not None:
        lines.append(
            f"  scales {_fmt(flat(sa))} and {_fmt(flat(se))} (|Δs| {float(flat(sdiff)):.3e})"
        )
    return ["\n".join(lines)]


def _distance(x: np.ndarray, y: np.ndarray, at: float, rt: float) -> tuple[np.ndarray, np.ndarray]:
    """(‖x − y‖ over the last axis, at + rt ‖y‖): matching NaNs and equal infinities count
    as equal components; any other non-finite difference gives an infinite distance."""
    x64, y64 = x.astype(np.float64), y.astype(np.float64)
    both_nan = np.isnan(x64) & np.isnan(y64)
    with np.errstate(invalid="ignore", over="ignore"):
        d = np.where((x64 == y64) | both_nan, 0.0, x64 - y64)
        dist = np.sqrt(np.sum(d * d, -1))
        dist = np.where(np.isnan(dist), np.inf, dist)
        norm = np.sqrt(np.sum(np.where(np.isfinite(y64), y64, 0.0) ** 2, -1))
    return dist, at + rt * norm


# ---------------------------------------------------------------------------------------
# Trajectories.


def _compare_trajectory(
    path: str, a: Trajectory, e: Trajectory, atol: float | None, rtol: float | None
) -> list[str]:
    where = _where(path)
    if len(a) != len(e):
        return [f"at {where}: Trajectory lengths differ: actual {len(a)}, expected {len(e)}"]
    out = []
    ts, te = np.asarray(a.timestamps, np.float64), np.asarray(e.timestamps, np.float64)
    tol = np.maximum(1e-9, _TIME_ULPS * np.spacing(np.abs(te)))
    err = np.abs(ts - te)
    bad = ~(err <= tol)
    if bad.any():
        k = int(np.argmax(np.where(bad, err / tol, -1.0)))
        out.append(
            f"at {path}.timestamps: {int(bad.sum())} of {len(a)} times differ by more than "
            f"a nanosecond; worst at index ({k},): actual {ts[k]!r} s, expected {te[k]!r} s"
        )
    if (a.stamps_ns is None) != (e.stamps_ns is None):
        has = "actual" if a.stamps_ns is not None else "expected"
        out.append(f"at {path}.stamps_ns: only {has} has integer stamps")
    elif a.stamps_ns is not None and e.stamps_ns is not None:
        diff = np.flatnonzero(np.asarray(a.stamps_ns) != np.asarray(e.stamps_ns))
        if diff.size:
            k = int(diff[0])
            out.append(
                f"at {path}.stamps_ns: {diff.size} of {len(a)} stamps differ; first at index "
                f"({k},): actual {int(a.stamps_ns[k])} ns, expected {int(e.stamps_ns[k])} ns"
            )
    out += _compare_group(f"{path}.poses", a.poses, e.poses, atol, rtol)
    return out
