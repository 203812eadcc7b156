"""lie: SO(3) and SE(3) as differentiable, batched JAX pytrees.

Conventions: Hamilton quaternions stored scalar first (``wxyz``) with w ≥ 0 on output;
SO(3) tangent = rotation vector ω; SE(3) twist ξ = (v, ω), translation first; right
perturbations R exp(δ); batch axes lead and broadcast like numpy.

Layers, bottom up: `lie.arrays` (dtypes, input conversion, batch shapes), `lie.quaternion`
and `lie.kinematics` (raw-array kernels, the only place where quaternion and
rotation-vector arithmetic is written), the groups `SO3` and `SE3` (one abstract base,
`lie.Group`) with the similarity `lie.sim3.Sim3` beside them, `lie.manifold` (retractions
for optimisers), `lie.checks` (validation), `lie.euler` (Euler-angle kernels),
`lie.interop` (scipy and jaxlie conversions), `lie.trajectory` (timestamped poses),
`lie.io` (trajectory files), `lie.align` and `lie.metrics` (comparison), `lie.offset`
(clock offsets), `lie.camera` (pinhole geometry) and `lie.image` (bilinear resampling of
frames), `lie.testing` (assertions and strategies for users' tests) and `lie.commands`
(the installed command-line tools); `lie.compilation` makes every compiled function of the
packages.

Submodules: ``import lie`` gives every submodule above as an attribute (``lie.metrics.ape``
works without ``import lie.metrics``). The groups' own modules load with the package; the
others (`align`, `camera`, `commands`, `image`, `interop`, `io`, `metrics`, `offset`,
`sim3`, `testing`, `trajectory`) load on first use (PEP 562), as do the classes
`lie.PinholeCamera`, `lie.Sim3` and `lie.Trajectory` that they define. ``dir(lie)`` lists
the public names only.

Names shared with scipy and jaxlie. Where a peer's name means exactly what lietraj does,
it is accepted as a documented alias; where the meaning would differ it is left out:

- accepted, scipy ``Rotation``: ``from_rotvec``/``as_rotvec`` (= `SO3.exp`/`log`; with
  ``degrees``), ``from_matrix``/``as_matrix``, ``from_euler``/``as_euler`` (scipy's
  sequences), ``apply``, ``identity`` (``identity(n)`` too), ``inv`` (= `inverse`),
  ``magnitude`` (the angle in radians, shape (*batch,)); ``RigidTransform``:
  ``from_rotation``, ``from_translation``, ``from_matrix``/``as_matrix``, ``apply``,
  ``inv``, ``identity``, and ``rotation``/``translation`` (attributes there and here).
- accepted, jaxlie ``SO3``/``SE3``: ``from_rotation_and_translation``
  (= `SE3.from_rotation_translation`), ``multiply`` (= ``@``),
  ``from_rpy_radians``/``as_rpy_radians`` (R = R_z(yaw) R_y(pitch) R_x(roll); a named
  tuple roll, pitch, yaw), ``from_x_radians``/``from_y_radians``/``from_z_radians``,
  ``from_quaternion_xyzw``/``as_quaternion_xyzw`` (= `from_xyzw`/`as_xyzw`), ``jlog`` (the
  inverse right Jacobian of the log), ``get_batch_axes`` (= `batch_shape`),
  ``from_rotation``, ``from_translation``, ``from_matrix``/``as_matrix``, ``exp``/``log``,
  ``inverse``, ``identity``, ``normalize``, ``adjoint``, ``apply``, ``parameters()`` (the
  same layouts, ``wxyz`` and ``wxyz_xyz``), ``SO3.sample_uniform(key, batch_shape)``
  (Haar, as jaxlie).
- left out, scipy: ``from_quat``/``as_quat`` (scalar last in scipy, scalar first in the
  storage here: `SO3.from_xyzw`/`as_xyzw` name the order), ``random`` (another signature:
  `sample_uniform` takes a key), ``mean`` (the means of `smoothing`, with their own
  options), ``*`` as composition (``@`` here), ``__eq__``/``approx_equal`` (see ``==``),
  ``RigidTransform.from_components``/``from_exp_coords`` (other argument or coordinate
  orders: `from_rotation_translation`; twists here are (v, ω)).
- left out, jaxlie: ``rotation()``/``translation()`` as methods (fields here:
  ``T.rotation``, ``T.translation``), ``T @ points`` (``T.apply(points)``: ``@`` only
  composes), ``manifold.rminus`` (the other order: `lie.rminus` is log(b⁻¹a)), ``wxyz_xyz``
  as a field (``T.parameters()``), ``SE3.sample_uniform``'s translations (uniform in
  [−1, 1]³ there, normal with ``translation_scale`` here).
- ``==`` and ``!=`` between two elements (`SO3`, `SE3`, `Sim3`) refuse (`TypeError`): q
  and −q are one rotation, so comparing leaves is misleading; use `lie.testing.assert_close`
  or `lie.geodesic_distance`. Against other objects they are False / True; the hash is
  the identity.
"""

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from importlib.util import find_spec
from typing import TYPE_CHECKING, Any

from . import arrays as arrays
from . import checks as checks
from . import compilation as compilation
from . import euler as euler
from . import kinematics as kinematics
from . import manifold as manifold
from . import quaternion as quaternion
from . import se3 as se3
from . import so3 as so3
from ._base import Group as Group
from ._base import concatenate as concatenate
from ._base import stack as stack
from ._numerics import tolerance as tolerance
from ._polar import nearest_rotation_matrix as nearest_rotation_matrix
from .manifold import rminus as rminus
from .manifold import rplus as rplus
from .se3 import SE3 as SE3
from .se3 import se3_left_jacobian as se3_left_jacobian
from .se3 import se3_left_jacobian_inverse as se3_left_jacobian_inverse
from .se3 import se3_right_jacobian as se3_right_jacobian
from .se3 import se3_right_jacobian_inverse as se3_right_jacobian_inverse
from .so3 import SO3 as SO3
from .so3 import geodesic_distance as geodesic_distance
from .so3 import hat as hat
from .so3 import so3_left_jacobian as so3_left_jacobian
from .so3 import so3_left_jacobian_inverse as so3_left_jacobian_inverse
from .so3 import so3_right_jacobian as so3_right_jacobian
from .so3 import so3_right_jacobian_inverse as so3_right_jacobian_inverse
from .so3 import squared_geodesic_distance as squared_geodesic_distance
from .so3 import vee as vee

if TYPE_CHECKING:  # what the lazy attributes below are, for type checkers
    from . import align as align
    from . import camera as camera
    from . import image as image
    from . import interop as interop
    from . import io as io
    from . import metrics as metrics
    from . import offset as offset
    from . import sim3 as sim3
    from . import testing as testing
    from . import trajectory as trajectory
    from .camera import PinholeCamera as PinholeCamera
    from .sim3 import Sim3 as Sim3
    from .trajectory import Trajectory as Trajectory

try:
    __version__ = version("lietraj")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"

# Submodules imported on first access (PEP 562); `commands` and `testing` only where this
# installation has them.
_LAZY_MODULES = (
    "align",
    "camera",
    "commands",
    "image",
    "interop",
    "io",
    "metrics",
    "offset",
    "sim3",
    "testing",
    "trajectory",
)
_OPTIONAL_MODULES = ("commands", "testing")
# Classes of the lazy submodules, by the module that defines them.
_LAZY_NAMES = {"PinholeCamera": "camera", "Sim3": "sim3", "Trajectory": "trajectory"}
_PRESENT = tuple(
    m for m in _LAZY_MODULES if m not in _OPTIONAL_MODULES or find_spec(f"{__name__}.{m}")
)

__all__ = sorted(
    [
        "Group",
        "SE3",
        "SO3",
        "arrays",
        "checks",
        "compilation",
        "concatenate",
        "euler",
        "geodesic_distance",
        "hat",
        "kinematics",
        "manifold",
        "nearest_rotation_matrix",
        "quaternion",
        "rminus",
        "rplus",
        "se3",
        "se3_left_jacobian",
        "se3_left_jacobian_inverse",
        "se3_right_jacobian",
        "se3_right_jacobian_inverse",
        "so3",
        "so3_left_jacobian",
        "so3_left_jacobian_inverse",
        "so3_right_jacobian",
        "so3_right_jacobian_inverse",
        "squared_geodesic_distance",
        "stack",
        "tolerance",
        "vee",
        *_PRESENT,
        *_LAZY_NAMES,
    ]
)


def __getattr__(name: str) -> Any:
    """Imports a lazy submodule, or the module of a lazy class, on first access."""
    if name in _PRESENT:
        return import_module(f"{__name__}.{name}")  # (the import binds the attribute)
    if name in _LAZY_NAMES:
        value = getattr(import_module(f"{__name__}.{_LAZY_NAMES[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    """The public names (`__all__`): classes, functions and submodules."""
    return list(__all__)
