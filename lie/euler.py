"""Euler angles on raw arrays: quaternions from and to three elementary rotations.

The conventions are scipy's (``scipy.spatial.transform.Rotation.from_euler/as_euler``):
a sequence of one to three axes from ``"xyz"``, all lower case for **extrinsic** rotations
(about the fixed axes, applied in the order written: ``"xyz"`` with angles (a, b, c) is
R = R_z(c) R_y(b) R_x(a)) or all upper case for **intrinsic** ones (about the moving axes:
``"XYZ"`` is R = R_x(a) R_y(b) R_z(c)). Consecutive axes differ. Decompositions (`as_euler`)
use three axes, in any of the 12 orders: the six Tait–Bryan orders (all axes different,
second angle in [−π/2, π/2]) and the six proper Euler orders (first = third axis, second
angle in [0, π]); the first and third angles are in [−π, π].

The decomposition is the direct quaternion method of Bernardes & Viollet (2022,
"Quaternion to Euler angles conversion: A direct, general and computationally efficient
method", PLoS ONE 17(11)). At gimbal lock (second angle 0 or π for proper orders, ±π/2
for Tait–Bryan ones) only the sum or the difference of the first and third angles is
determined; as scipy does, the third angle is then 0 (without a warning here) and the
first one carries the rotation. Gimbal lock is detected where the decomposition's
two-component norms differ by a factor below 8 ε of the dtype (so the error of setting
the third angle to 0 stays at rounding level); nearer to the singularity than that the
general formula is used and is exact to rounding as a rotation.

Gradients: both maps are differentiable wherever the decomposition is smooth (away from
gimbal lock); at gimbal lock the gradient of `as_euler` is finite (not NaN) but not
meaningful.

Shapes: quaternions (*, 4) ``wxyz``; angles (*, n) for a sequence of n axes, in radians.
These functions do not validate values (`lie.SO3.from_euler` / `as_euler` parse and check).
Each is `jax.jit`-compiled with the sequence static (one program when called eagerly,
inlined inside a caller's trace).
"""

from __future__ import annotations

import functools
import itertools
import math
from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Float

from . import _numerics as nm
from . import quaternion as quat
from .compilation import kernel

__all__ = ["RollPitchYaw", "as_euler", "from_euler", "parse_sequence"]

_AXES = "xyz"


class RollPitchYaw(NamedTuple):
    """Roll, pitch and yaw in radians, each of shape (*batch,), with
    R = R_z(yaw) R_y(pitch) R_x(roll) (jaxlie's ``RollPitchYaw``; `lie.SO3.as_rpy_radians`)."""

    roll: Array
    pitch: Array
    yaw: Array


def parse_sequence(seq: str, n_axes: tuple[int, ...] = (1, 2, 3)) -> tuple[tuple[int, ...], bool]:
    """Parses an axis sequence such as ``"xyz"`` or ``"ZYX"``.

    Arguments:
        seq: one to three characters from ``"xyz"`` (extrinsic) or ``"XYZ"`` (intrinsic),
            consecutive axes different.
        n_axes: the accepted lengths.

    Returns:
        (axes, extrinsic): the axis indices (0, 1, 2 for x, y, z) and whether the
        rotations are extrinsic.

    Raises:
        ValueError: for anything else, naming the rule broken.
    """
    if not isinstance(seq, str) or len(seq) not in n_axes:
        lengths = " or ".join(str(n) for n in n_axes)
        raise ValueError(
            f"`seq` must be a string of {lengths} axes from 'xyz' or 'XYZ', got {seq!r}"
        )
    if seq.lower() != seq and seq.upper() != seq:
        raise ValueError(
            f"`seq` must be all lower case (extrinsic) or all upper case (intrinsic), got {seq!r}"
        )
    if any(c not in _AXES for c in seq.lower()):
        raise ValueError(f"`seq` must use the axes 'x', 'y', 'z' only, got {seq!r}")
    if any(a == b for a, b in itertools.pairwise(seq)):
        raise ValueError(f"consecutive axes of `seq` must differ, got {seq!r}")
    return tuple(_AXES.index(c) for c in seq.lower()), seq.islower()


def _elementary(axis: int, sin_half: Array, cos_half: Array) -> Array:
    """The quaternion (*, 4) of a rotation about a coordinate axis, from sin and cos of half
    its angle (each (*,))."""
    zero = jnp.zeros_like(sin_half)
    parts = [cos_half, zero, zero, zero]
    parts[1 + axis] = sin_half
    return jnp.stack(parts, axis=-1)


@functools.partial(kernel, static_argnums=0)
def from_euler(seq: str, angles: Float[Array, "*batch n"]) -> Float[Array, "*batch 4"]:
    """Unit quaternions (w ≥ 0) from Euler angles in scipy's conventions.

    Arguments:
        seq: the axis sequence (see the module docstring), n = len(seq) axes.
        angles: radians, shape (*batch, n).

    Returns:
        Quaternions ``wxyz``, shape (*batch, 4).
    """
    axes, extrinsic = parse_sequence(seq)
    sin_half, cos_half = nm.sincos(0.5 * angles)
    q = _elementary(axes[0], sin_half[..., 0], cos_half[..., 0])
    for k in range(1, len(axes)):
        r = _elementary(axes[k], sin_half[..., k], cos_half[..., k])
        # Extrinsic: each new rotation about a fixed axis acts after (left of) the others;
        # intrinsic: about the moved axis, i.e. on the right.
        q = quat.multiply(r, q) if extrinsic else quat.multiply(q, r)
    return quat.canonical(q)


def _safe_hypot(x: Array, y: Array) -> Array:
    n2 = x * x + y * y
    zero = n2 == 0
    # Double where: √ has an infinite derivative at 0.
    return jnp.where(zero, jnp.zeros_like(n2), jnp.sqrt(jnp.where(zero, jnp.ones_like(n2), n2)))


def _wrap(angle: Array) -> Array:
    """Maps angles in [−2π, 2π] to [−π, π]."""
    two_pi = 2.0 * math.pi
    return jnp.where(
        angle > math.pi, angle - two_pi, jnp.where(angle < -math.pi, angle + two_pi, angle)
    )


@functools.partial(kernel, static_argnums=0)
def as_euler(seq: str, q: Float[Array, "*batch 4"]) -> Float[Array, "*batch 3"]:
    """Euler angles of unit quaternions in scipy's conventions (three axes).

    Arguments:
        seq: a sequence of three axes (see the module docstring).
        q: unit quaternions ``wxyz``, shape (*batch, 4), any sign.

    Returns:
        Angles in radians, shape (*batch, 3): the first and third in [−π, π], the second
        in [0, π] (proper Euler orders) or [−π/2, π/2] (Tait–Bryan orders). At gimbal lock
        the third angle is 0.
    """
    axes, extrinsic = parse_sequence(seq, (3,))
    # The method is written for extrinsic sequences; an intrinsic sequence is the reversed
    # extrinsic one with the angles reversed.
    i, j, k = axes if extrinsic else axes[::-1]
    proper = i == k
    if proper:
        k = 3 - i - j
    sign = (i - j) * (j - k) * (k - i) // 2  # +1 for an even permutation (i, j, k), −1 odd
    w, qi, qj, qk = q[..., 0], q[..., 1 + i], q[..., 1 + j], q[..., 1 + k]
    if proper:
        a, b, c, d = w, qi, qj, sign * qk
    else:
        # A Tait–Bryan order is a proper one about the axes (i, j, i) after a quarter turn
        # about j, which mixes the quaternion's components as below.
        a, b, c, d = w - qj, qi + sign * qk, qj + w, sign * qk - qi
    n_ab, n_cd = _safe_hypot(a, b), _safe_hypot(c, d)
    middle = 2.0 * jnp.arctan2(n_cd, n_ab)
    tol = 8.0 * float(jnp.finfo(q.dtype).eps)
    at_zero = n_cd <= tol * n_ab  # middle angle 0: only the sum is determined
    at_pi = n_ab <= tol * n_cd  # middle angle π: only the difference is determined
    # Double where: atan2 has no derivative at (0, 0), which is where each one is unused.
    half_sum = jnp.arctan2(jnp.where(at_pi, 0.0, b), jnp.where(at_pi, 1.0, a))
    half_diff = jnp.arctan2(jnp.where(at_zero, 0.0, d), jnp.where(at_zero, 1.0, c))
    first = half_sum - half_diff
    last = half_sum + half_diff
    # At gimbal lock the angle that is returned third is set to 0: `last` for an
    # extrinsic sequence, `first` for an intrinsic one (returned reversed).
    if extrinsic:
        first = jnp.where(at_zero, 2.0 * half_sum, jnp.where(at_pi, -2.0 * half_diff, first))
        last = jnp.where(at_zero | at_pi, 0.0, last)
    else:
        last = jnp.where(at_zero, 2.0 * half_sum, jnp.where(at_pi, 2.0 * half_diff, last))
        first = jnp.where(at_zero | at_pi, 0.0, first)
    if not proper:
        last = sign * last
        middle = middle - 0.5 * math.pi
    first, last = _wrap(first), _wrap(last)
    out = (first, middle, last) if extrinsic else (last, middle, first)
    return jnp.stack(out, axis=-1)


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
