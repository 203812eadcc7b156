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
`lie.io` (trajectory files), `lie.align` and `lie.metrics` (comparison), `lie.camera`
(pinhole geometry) and `lie.image` (bilinear resampling of frames);
`lie.compilation` makes every compiled function of the packages.
"""

from importlib.metadata import PackageNotFoundError, version

from . import arrays as arrays
from . import camera as camera
from . import checks as checks
from . import compilation as compilation
from . import euler as euler
from . import image as image
from . import interop as interop
from . import kinematics as kinematics
from . import manifold as manifold
from . import quaternion as quaternion
from ._base import Group as Group
from ._base import concatenate as concatenate
from ._base import stack as stack
from ._numerics import tolerance as tolerance
from ._polar import nearest_rotation_matrix as nearest_rotation_matrix
from .camera import PinholeCamera as PinholeCamera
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
from .so3 import vee as vee

try:
    __version__ = version("lietraj")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"

__all__ = [
    "SE3",
    "SO3",
    "Group",
    "PinholeCamera",
    "arrays",
    "camera",
    "checks",
    "compilation",
    "concatenate",
    "euler",
    "geodesic_distance",
    "hat",
    "image",
    "interop",
    "kinematics",
    "manifold",
    "nearest_rotation_matrix",
    "quaternion",
    "rminus",
    "rplus",
    "se3_left_jacobian",
    "se3_left_jacobian_inverse",
    "se3_right_jacobian",
    "se3_right_jacobian_inverse",
    "so3_left_jacobian",
    "so3_left_jacobian_inverse",
    "so3_right_jacobian",
    "so3_right_jacobian_inverse",
    "stack",
    "tolerance",
    "vee",
]
