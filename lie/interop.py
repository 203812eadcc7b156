"""Conversions between lietraj's groups and scipy's and jaxlie's types, as free functions.

scipy and jaxlie are optional: each conversion imports its library when called and raises
an `ImportError` that names the missing package. The conversions are methods of the
groups (`SO3.from_scipy`, `SO3.as_scipy`, `SO3.from_jaxlie`, `SO3.as_jaxlie` and the
`SE3` equivalents); the functions here call those methods, for code that prefers
functions. This module imports the groups; the groups do not import it.

Conventions bridged: scipy stores quaternions scalar last (``xyzw``), lietraj and jaxlie
scalar first (``wxyz``); scipy's rigid transform (``RigidTransform``, scipy ≥ 1.16) and
jaxlie's `SE3` are T = (R, t), p ↦ R p + t, as here. Quaternions coming in are normalised
with the canonical sign w ≥ 0 (`SO3.from_wxyz` / `from_xyzw`). scipy works in float64:
arrays going to scipy are float64 numpy arrays, and arrays coming back are in the default
float dtype (float64 with x64 enabled). jaxlie objects are JAX pytrees, so the jaxlie
conversions keep the dtype and work under `jit`.
"""

from __future__ import annotations

from typing import Any

from .se3 import SE3
from .so3 import SO3

__all__ = [
    "se3_as_jaxlie",
    "se3_as_scipy",
    "se3_from_jaxlie",
    "se3_from_scipy",
    "so3_as_jaxlie",
    "so3_as_scipy",
    "so3_from_jaxlie",
    "so3_from_scipy",
]


def so3_from_scipy(rotation: Any) -> SO3:
    """An `SO3` from a scipy `Rotation` of shape (*batch,); see `SO3.from_scipy`."""
    return SO3.from_scipy(rotation)


def so3_as_scipy(rotation: SO3) -> Any:
    """A scipy `Rotation` of an `SO3` (float64); see `SO3.as_scipy`."""
    return rotation.as_scipy()


def se3_from_scipy(transform: Any) -> SE3:
    """An `SE3` from a scipy `RigidTransform` of shape (*batch,); see `SE3.from_scipy`."""
    return SE3.from_scipy(transform)


def se3_as_scipy(transform: SE3) -> Any:
    """A scipy `RigidTransform` of an `SE3` (float64); see `SE3.as_scipy`."""
    return transform.as_scipy()


def so3_from_jaxlie(rotation: Any) -> SO3:
    """An `SO3` from a `jaxlie.SO3`; see `SO3.from_jaxlie`."""
    return SO3.from_jaxlie(rotation)


def so3_as_jaxlie(rotation: SO3) -> Any:
    """A `jaxlie.SO3` holding the same ``wxyz``; see `SO3.as_jaxlie`."""
    return rotation.as_jaxlie()


def se3_from_jaxlie(transform: Any) -> SE3:
    """An `SE3` from a `jaxlie.SE3`; see `SE3.from_jaxlie`."""
    return SE3.from_jaxlie(transform)


def se3_as_jaxlie(transform: SE3) -> Any:
    """A `jaxlie.SE3` with the same rotation and translation; see `SE3.as_jaxlie`."""
    return transform.as_jaxlie()


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
