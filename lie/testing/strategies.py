"""hypothesis strategies for lietraj's inputs: rotations, poses, rotation vectors, batch
shapes and trajectories.

hypothesis is an optional dependency (``pip install lietraj[testing]``): this module
imports it only when a strategy is built, so ``import lie.testing`` works without it.

Each strategy draws a seed from hypothesis and generates the values with numpy's
``default_rng(seed)`` (no global random state), mixing uniformly random elements with
the awkward points that break rotation code: the identity and its negative, 1e-8 from
the identity, exactly π (w = 0) about random and coordinate axes, w = ±1e-12, negative
w, and rotation vectors with θ > 2π. The values are valid library inputs: unit
quaternions in the requested dtype (normalised in that dtype, stored with either sign),
finite translations, strictly increasing times.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import arrays
from ..se3 import SE3
from ..so3 import SO3
from ..trajectory import Trajectory

__all__ = ["batch_shapes", "poses", "rotation_vectors", "rotations", "trajectories"]

_NEAR = (None, "identity", "pi")
# About 1.7e9 s: Unix time in 2023 (times whose float64 spacing is 238 ns).
_EPOCH = 1_700_000_000.0


def _hypothesis() -> Any:
    """``hypothesis.strategies``, or an ImportError naming the extra that provides it."""
    try:
        import hypothesis.strategies as st
    except ImportError as e:
        raise ImportError(
            "lie.testing's strategies need hypothesis, which is not installed "
            "(pip install lietraj[testing])"
        ) from e
    return st


def _strategy(st: Any, value: Any) -> Any:
    """`value` if it is a strategy, else a strategy that always gives it."""
    return value if isinstance(value, st.SearchStrategy) else st.just(value)


def _dtypes(st: Any, dtype: Any) -> Any:
    """`_strategy` for a dtype, checking a plain dtype now (not at the first draw)."""
    if not isinstance(dtype, st.SearchStrategy):
        _dtype(dtype)
    return _strategy(st, dtype)


def _dtype(dtype: Any) -> np.dtype:
    dt = np.dtype(arrays.default_float(dtype))
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"`dtype` must be float32 or float64, got {dt}")
    if dt == np.float64 and arrays.default_float() != np.float64:
        raise ValueError("`dtype` float64 needs jax_enable_x64 (jax would make it float32)")
    return dt


def _seeds(st: Any) -> Any:
    return st.integers(min_value=0, max_value=2**63 - 1)


def _axes(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.normal(size=(n, 3))
    return a / np.linalg.norm(a, axis=-1, keepdims=True)


def _from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    half = 0.5 * angle[:, None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], -1)


def _quaternions(rng: np.random.Generator, n: int, near: str | None) -> np.ndarray:
    """n float64 quaternions (wxyz, unit, either sign) with awkward points mixed in."""
    axis = _axes(rng, n)
    coord = np.eye(3)[rng.integers(0, 3, n)] * rng.choice([-1.0, 1.0], (n, 1))
    tiny = rng.choice([-1e-12, 1e-12], n)
    if near == "identity":
        small = 10.0 ** rng.uniform(-12, -2, n)
        cases = [
            np.tile([1.0, 0, 0, 0], (n, 1)),
            np.tile([-1.0, 0, 0, 0], (n, 1)),
            _from_axis_angle(axis, np.full(n, 1e-8)),
            _from_axis_angle(axis, small),
            -_from_axis_angle(axis, small),
        ]
    elif near == "pi":
        below = np.pi - 10.0 ** rng.uniform(-12, -3, n)
        cases = [
            np.concatenate([np.zeros((n, 1)), axis], -1),  # exactly π
            np.concatenate([np.zeros((n, 1)), coord], -1),
            np.concatenate([tiny[:, None], axis], -1),  # w = ±1e-12
            _from_axis_angle(axis, below) * rng.choice([-1.0, 1.0], (n, 1)),
        ]
    else:
        uniform = rng.normal(size=(n, 4))  # uniform on S³; w < 0 half of the time
        cases = [
            uniform,
            uniform,
            uniform,
            np.tile([1.0, 0, 0, 0], (n, 1)),
            np.tile([-1.0, 0, 0, 0], (n, 1)),
            _from_axis_angle(axis, np.full(n, 1e-8)),
            np.concatenate([np.zeros((n, 1)), axis], -1),
            np.concatenate([tiny[:, None], coord], -1),
            -np.abs(uniform) * np.array([1.0, -1, 1, -1]),  # negative w
        ]
    pick = rng.integers(0, len(cases), n)
    q = np.stack(cases)[pick, np.arange(n)]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _unit_in(q: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """q cast to `dtype` and normalised there (so it is unit to that dtype's rounding)."""
    x = q.astype(dtype)
    return (x / np.linalg.norm(x, axis=-1, keepdims=True)).astype(dtype)


def _make_rotations(shape: tuple[int, ...], dtype: Any, near: str | None, seed: int) -> SO3:
    dt = _dtype(dtype)
    n = int(np.prod(shape, dtype=int))
    q = _quaternions(np.random.default_rng(seed), n, near)
    return SO3(wxyz=_unit_in(q, dt).reshape((*shape, 4)))


def _check_near(near: Any) -> None:
    if near not in _NEAR:
        raise ValueError(f"`near` must be None, 'identity' or 'pi', got {near!r}")


def rotations(batch_shape: Any = (), dtype: Any = None, near: str | None = None) -> Any:
    """A strategy of `SO3` batches.

    Arguments:
        batch_shape: a tuple, or a strategy of tuples (e.g. `batch_shapes()`).
        dtype: float32 or float64 (default: JAX's default float), or a strategy of them.
        near: None (uniform rotations mixed with every awkward point), ``"identity"``
            (the identity, its negative, 1e-8 and 1e-12 … 1e-2 rad from it) or ``"pi"``
            (angles of exactly π with w = 0, w = ±1e-12, and π − 1e-12 … π − 1e-3).

    Returns:
        A hypothesis strategy of `SO3` of batch shape `batch_shape` holding unit
        quaternions of `dtype` (stored with either sign). Each element is drawn on its
        own: with ``near=None`` a third are uniform rotations and the rest are spread
        over the awkward points (identity, −identity, 1e-8 rad, exactly π, w = ±1e-12,
        negative w).
    """
    st = _hypothesis()
    _check_near(near)
    return st.builds(
        _make_rotations,
        _strategy(st, batch_shape),
        _dtypes(st, dtype),
        st.just(near),
        _seeds(st),
    )


def _make_poses(
    shape: tuple[int, ...], dtype: Any, near: str | None, scale: float, seed: int
) -> SE3:
    dt = _dtype(dtype)
    rng = np.random.default_rng(seed)
    n = int(np.prod(shape, dtype=int))
    q = _quaternions(rng, n, near)
    t = rng.uniform(-scale, scale, (n, 3))
    t = np.where(rng.random((n, 1)) < 0.2, 0.0, t)  # some pure rotations
    return SE3(SO3(wxyz=_unit_in(q, dt).reshape((*shape, 4))), t.astype(dt).reshape((*shape, 3)))


def poses(
    batch_shape: Any = (), dtype: Any = None, near: str | None = None, max_translation: float = 10.0
) -> Any:
    """A strategy of `SE3` batches: rotations as `rotations` draws them, translations
    uniform in [−max_translation, max_translation]³ (and exactly 0 for about a fifth).

    Arguments:
        batch_shape: a tuple, or a strategy of tuples.
        dtype: float32 or float64 (default: JAX's default float), or a strategy of them.
        near: the rotations' awkward region, as in `rotations`.
        max_translation: the largest translation component, a float > 0.

    Returns:
        A hypothesis strategy of `SE3` of batch shape `batch_shape` and dtype `dtype`.
    """
    st = _hypothesis()
    _check_near(near)
    if not max_translation > 0:
        raise ValueError(f"`max_translation` must be > 0, got {max_translation!r}")
    return st.builds(
        _make_poses,
        _strategy(st, batch_shape),
        _dtypes(st, dtype),
        st.just(near),
        st.just(float(max_translation)),
        _seeds(st),
    )


def _make_rotvecs(shape: tuple[int, ...], dtype: Any, max_angle: float, seed: int) -> np.ndarray:
    dt = _dtype(dtype)
    rng = np.random.default_rng(seed)
    n = int(np.prod(shape, dtype=int))
    special = [a for a in (0.0, 1e-8, 1e-4, 0.5 * np.pi, np.pi, max_angle) if a <= max_angle]
    angle = rng.uniform(0.0, max_angle, n)
    if max_angle > 2 * np.pi:
        beyond = rng.uniform(2 * np.pi, max_angle, n)
        angle = np.where(rng.random(n) < 0.2, beyond, angle)
    angle = np.where(rng.random(n) < 0.4, rng.choice(special, n), angle)
    axis = _axes(rng, n)
    # π exactly about a coordinate axis as well as about random ones
    coord = np.eye(3)[rng.integers(0, 3, n)]
    axis = np.where(rng.random((n, 1)) < 0.2, coord, axis)
    return (axis * angle[:, None]).astype(dt).reshape((*shape, 3))


def rotation_vectors(batch_shape: Any = (), dtype: Any = None, max_angle: float = 3 * np.pi) -> Any:
    """A strategy of rotation vectors (numpy arrays of shape (*batch_shape, 3)).

    Angles are uniform in [0, max_angle], with about a fifth beyond 2π when max_angle
    allows, and the awkward angles 0, 1e-8, 1e-4, π/2, π and `max_angle` mixed in.

    Arguments:
        batch_shape: a tuple, or a strategy of tuples.
        dtype: float32 or float64 (default: JAX's default float), or a strategy of them.
        max_angle: the largest angle in radians, a float ≥ 0 (default 3π).

    Returns:
        A hypothesis strategy of numpy arrays of shape (*batch_shape, 3) and `dtype`.
    """
    st = _hypothesis()
    if not (np.isfinite(max_angle) and max_angle >= 0):
        raise ValueError(f"`max_angle` must be a finite number ≥ 0, got {max_angle!r}")
    return st.builds(
        _make_rotvecs,
        _strategy(st, batch_shape),
        _dtypes(st, dtype),
        st.just(float(max_angle)),
        _seeds(st),
    )


def batch_shapes(min_dims: int = 0, max_dims: int = 3, min_side: int = 1, max_side: int = 3) -> Any:
    """A strategy of batch shapes (tuples of ints), shrinking towards ``()``.

    Arguments:
        min_dims, max_dims: the range of the number of axes.
        min_side, max_side: the range of each axis's length (``min_side=0`` allows
            empty batches).

    Returns:
        A hypothesis strategy of tuples.
    """
    _hypothesis()
    from hypothesis.extra.numpy import array_shapes

    return array_shapes(min_dims=min_dims, max_dims=max_dims, min_side=min_side, max_side=max_side)


def _make_trajectory(
    n: int, dtype: Any, epoch: bool, min_step: float, max_step: float, max_rate: float, seed: int
) -> Trajectory:
    dt = _dtype(dtype)
    rng = np.random.default_rng(seed)
    if n < 1:
        raise ValueError(f"`n` must be ≥ 1, got {n!r}")
    steps = rng.uniform(min_step, max_step, n - 1)
    # A random walk: body increments of at most `max_rate` · step rad and 1 m/s · step.
    omega = _axes(rng, n - 1) * (rng.uniform(0, max_rate, (n - 1, 1)) * steps[:, None])
    q = [_quaternions(rng, 1, None)[0]]
    t = [rng.uniform(-1.0, 1.0, 3)]
    for k in range(n - 1):
        q.append(_qmul(q[-1], _exp(omega[k])))
        t.append(t[-1] + rng.uniform(-1.0, 1.0, 3) * steps[k])
    wxyz = _unit_in(np.stack(q), dt)
    poses = SE3(SO3(wxyz=wxyz), np.stack(t).astype(dt))
    if epoch:
        start = np.int64(_EPOCH * 1e9) + np.int64(rng.integers(0, 10**9))
        ns = start + np.concatenate([[0], np.cumsum(np.round(steps * 1e9).astype(np.int64))])
        # the seconds are derived from the stamps (None is documented; the annotation is narrower)
        return Trajectory(None, poses, stamps_ns=ns)  # type: ignore[arg-type]
    return Trajectory(np.concatenate([[0.0], np.cumsum(steps)]), poses)


def _exp(omega: np.ndarray) -> np.ndarray:
    """The unit quaternion exp(ω) (numpy float64): sin(θ/2)/θ = sinc(θ/2π)/2."""
    theta = float(np.linalg.norm(omega))
    return np.concatenate([[np.cos(0.5 * theta)], 0.5 * np.sinc(theta / (2 * np.pi)) * omega])


def _qmul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    w = p[0] * q[0] - p[1:] @ q[1:]
    v = p[0] * q[1:] + q[0] * p[1:] + np.cross(p[1:], q[1:])
    return np.concatenate([[w], v])


def trajectories(
    n: Any = None,
    dtype: Any = None,
    epoch: bool | None = None,
    min_step: float = 1e-3,
    max_step: float = 0.1,
    max_rate: float = 3.0,
) -> Any:
    """A strategy of `Trajectory`: a random walk of poses at strictly increasing times.

    Arguments:
        n: the number of poses, an int ≥ 1 or a strategy of ints (default 2 … 20).
        dtype: float32 or float64 for the poses (times are float64 seconds), or a
            strategy of them.
        epoch: True for Unix-epoch times (about 1.7e9 s, with exact int64 ``stamps_ns``),
            False for times from 0 s (float seconds only), None for either.
        min_step, max_step: the range of the time steps in seconds (0 < min ≤ max; with
            epoch times possible, min_step ≥ 1e-6: their float64 spacing is 238 ns).
        max_rate: the largest angular rate in rad/s (each step turns by at most
            max_rate · step).

    Returns:
        A hypothesis strategy of `Trajectory` of `n` poses.
    """
    st = _hypothesis()
    if not (0 < min_step <= max_step):
        raise ValueError(f"need 0 < `min_step` ≤ `max_step`, got {min_step!r}, {max_step!r}")
    if not max_rate >= 0:
        raise ValueError(f"`max_rate` must be ≥ 0, got {max_rate!r}")
    if epoch is not False and min_step < 1e-6:
        raise ValueError(
            f"`min_step` {min_step!r} s is below the float64 resolution of epoch times "
            "(238 ns): give epoch=False or min_step ≥ 1e-6"
        )
    sizes = st.integers(min_value=2, max_value=20) if n is None else _strategy(st, n)
    epochs = st.booleans() if epoch is None else st.just(bool(epoch))
    return st.builds(
        _make_trajectory,
        sizes,
        _dtypes(st, dtype),
        epochs,
        st.just(float(min_step)),
        st.just(float(max_step)),
        st.just(float(max_rate)),
        _seeds(st),
    )


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
