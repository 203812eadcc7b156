"""The optional packages (scipy, jaxlie), imported when a conversion first needs them.

Each helper raises an `ImportError` naming the missing package and the method that needs
it (`what`), so ``SO3.as_scipy`` without scipy says so instead of failing at import.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any


def require(module: str, package: str, what: str) -> ModuleType:
    """`module`, or an ImportError saying that `what` needs the optional `package`."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise ImportError(
            f"{what} needs the optional package {package!r}, which is not installed "
            f"(pip install {package})"
        ) from e


def scipy_rotation(what: str) -> Any:
    """``scipy.spatial.transform.Rotation``."""
    return require("scipy.spatial.transform", "scipy", what).Rotation


def scipy_rigid_transform(what: str) -> Any:
    """``scipy.spatial.transform.RigidTransform`` (scipy ≥ 1.16)."""
    transform = require("scipy.spatial.transform", "scipy", what)
    if not hasattr(transform, "RigidTransform"):
        raise ImportError(
            f"{what} needs scipy.spatial.transform.RigidTransform (scipy >= 1.16); the "
            "installed scipy is older"
        )
    return transform.RigidTransform


def jaxlie(what: str) -> ModuleType:
    """The ``jaxlie`` module."""
    return require("jaxlie", "jaxlie", what)


def expect(value: Any, cls: Any, name: str, cls_name: str) -> None:
    """ValueError unless `value` is a `cls` (`name` is the argument, `cls_name` the type)."""
    if not isinstance(value, cls):
        raise ValueError(f"`{name}` must be a {cls_name}, got {type(value).__name__}")


def jaxlie_instance(value: Any, kind: str, name: str) -> Any:
    """`value`, which must be a ``jaxlie.<kind>`` (for ``<kind>.from_jaxlie``)."""
    expect(value, getattr(jaxlie(f"{kind}.from_jaxlie"), kind), name, f"jaxlie.{kind}")
    return value
