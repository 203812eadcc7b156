"""smoothing: rotation averaging and trajectory smoothing on SO(3) / SE(3).

Conventions (as in ``lie``): Hamilton quaternions scalar first (``wxyz``), w ≥ 0 on output;
rotation vectors ω with ‖ω‖ = angle; right perturbation R·exp(δ). Averages reduce over the
last batch axis; trajectories have time on the last batch axis.
"""

from .averaging import chordal_mean as chordal_mean
from .averaging import geodesic_mean as geodesic_mean
from .averaging import manton_mean as manton_mean
from .averaging import quaternion_mean as quaternion_mean
from .averaging import robust_mean as robust_mean
from .kernels import binomial_kernel as binomial_kernel
from .kernels import gaussian_kernel as gaussian_kernel
from .sharded import smooth_blocked as smooth_blocked
from .sharded import smooth_sharded as smooth_sharded
from .smooth import smooth as smooth

__all__ = [
    "binomial_kernel",
    "chordal_mean",
    "gaussian_kernel",
    "geodesic_mean",
    "manton_mean",
    "quaternion_mean",
    "robust_mean",
    "smooth",
    "smooth_blocked",
    "smooth_sharded",
]
