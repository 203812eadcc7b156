"""Helpers for testing code that uses lietraj: comparison, strategies, CheckError.

- `assert_close(actual, expected, *, atol=None, rtol=None)`: a group-aware
  ``assert_allclose`` for `SO3`, `SE3`, `Sim3`, `Trajectory`, arrays and pytrees of them
  (rotations compared by angle, so q and −q are equal; tolerances from the dtype; the
  message names the pytree path, the worst element and the angle between the values).
- hypothesis strategies (`rotations`, `poses`, `rotation_vectors`, `batch_shapes`,
  `trajectories`, also in `lie.testing.strategies`) that mix the awkward points into
  random values; hypothesis is the optional extra ``lietraj[testing]``, imported only
  when a strategy is built.
- `raises_check_error(match=None)`: catches a `lie.checks.CheckError` whether it is
  raised directly or carried out of a compiled program by a `jax.errors.JaxRuntimeError`.

Needs only the runtime dependencies (jax, numpy, equinox). docs/testing.md shows the
patterns.
"""

from ._compare import assert_close as assert_close
from ._compare import default_tolerance as default_tolerance
from ._raises import CheckErrorInfo as CheckErrorInfo
from ._raises import raises_check_error as raises_check_error
from .strategies import batch_shapes as batch_shapes
from .strategies import poses as poses
from .strategies import rotation_vectors as rotation_vectors
from .strategies import rotations as rotations
from .strategies import trajectories as trajectories

__all__ = [
    "CheckErrorInfo",
    "assert_close",
    "batch_shapes",
    "default_tolerance",
    "poses",
    "raises_check_error",
    "rotation_vectors",
    "rotations",
    "strategies",
    "trajectories",
]


def __dir__() -> list[str]:
    return list(__all__)
