"""lie: SO(3) and SE(3) as differentiable, batched JAX pytrees.

Conventions: Hamilton quaternions stored scalar first (``wxyz``) with w ≥ 0 on output;
SO(3) tangent = rotation vector ω; SE(3) twist ξ = (v, ω), translation first; right
perturbations R exp(δ); batch axes lead and broadcast like numpy.
"""

from importlib.metadata import PackageNotFoundError, version

from . import checks as checks
from . import quaternion as quaternion
from ._manifold import rminus as rminus
from ._manifold import rplus as rplus
from ._polar import nearest_rotation_matrix as nearest_rotation_matrix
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
    "checks",
    "geodesic_distance",
    "hat",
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
    "vee",
]
