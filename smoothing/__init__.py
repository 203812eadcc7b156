"""smoothing: rotation averaging and trajectory smoothing on SO(3) / SE(3).

Conventions (as in ``lie``): Hamilton quaternions scalar first (``wxyz``), w ≥ 0 on output;
rotation vectors ω with ‖ω‖ = angle; right perturbation R·exp(δ). Averages reduce over the
last batch axis; trajectories have time on the last batch axis.

Modules, one concept each: `closed_form` (quaternion and chordal means), `geodesic`
(Newton's method or any optimistix solver, and Manton's iteration), `robust` (Huber and
L1 by IRLS), `kernels`, `smooth` (windowed averages along time, in samples or in
seconds), `selection` (σ from the data by cross validation), `sharded` (split along
time), `exponential` (the forward–backward slerp filters) and `stabilise` (a camera path
for video stabilisation under a crop constraint). The iterative means are optimistix
solves (`_solvers`, `_solve`).
"""

from .closed_form import chordal_mean as chordal_mean
from .closed_form import quaternion_mean as quaternion_mean
from .exponential import adaptive_filter as adaptive_filter
from .exponential import exponential_filter as exponential_filter
from .geodesic import geodesic_mean as geodesic_mean
from .geodesic import manton_mean as manton_mean
from .kernels import binomial_kernel as binomial_kernel
from .kernels import gaussian_kernel as gaussian_kernel
from .robust import robust_mean as robust_mean
from .selection import SigmaSelection as SigmaSelection
from .selection import select_sigma as select_sigma
from .sharded import smooth_blocked as smooth_blocked
from .sharded import smooth_sharded as smooth_sharded
from .smooth import smooth as smooth
from .stabilise import Stabilisation as Stabilisation
from .stabilise import crop_fits as crop_fits
from .stabilise import crop_margin as crop_margin
from .stabilise import path_jitter as path_jitter
from .stabilise import stabilise as stabilise

__all__ = [
    "SigmaSelection",
    "Stabilisation",
    "adaptive_filter",
    "binomial_kernel",
    "chordal_mean",
    "crop_fits",
    "crop_margin",
    "exponential_filter",
    "gaussian_kernel",
    "geodesic_mean",
    "manton_mean",
    "path_jitter",
    "quaternion_mean",
    "robust_mean",
    "select_sigma",
    "smooth",
    "smooth_blocked",
    "smooth_sharded",
    "stabilise",
]

# The public submodules (each also importable as ``smoothing.<name>``).
_SUBMODULES = (
    "closed_form",
    "commands",
    "exponential",
    "geodesic",
    "kernels",
    "robust",
    "selection",
    "sharded",
    "smooth",
    "stabilise",
)


def __dir__() -> list[str]:
    """The public names: `__all__` and the public submodules."""
    return sorted({*__all__, *_SUBMODULES})
