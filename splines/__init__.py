"""splines: interpolation and splines on SO(3) and SE(3) for JAX.

Conventions (as in `lie`): Hamilton unit quaternions stored scalar first (wxyz), w ≥ 0 on
output; rotation vectors ω (‖ω‖ = angle); angular velocities and accelerations are in the
BODY frame (Ṙ = R[ω]×). Every spline is an `AbstractSpline`: a JAX pytree with a valid
time range (`time_range`), an extrapolation policy outside it (``extrapolate="nan"`` by
default, or ``"clamp"``, ``"extrapolate"``), a static float64 reference time (`t_ref`)
and optional leading batch axes; the last axis of the evaluation times is time
(docs/splines.md).

``dir(splines)`` lists the public names only: `__all__` and the public submodules.
"""

from importlib import import_module
from types import ModuleType

from ._base import AbstractSpline
from .bspline import CumulativeBSpline
from .calibration import Calibration, calibrate_gyro_camera
from .chunked import evaluate_in_chunks
from .fit import fit_bspline
from .gyro import integrate_gyro, read_gyro
from .interpolate import bezier, se3_decoupled, se3_geodesic, slerp
from .park_ravani import ParkRavani
from .piecewise import Slerp
from .rolling_shutter import RollingShutterCamera, inverse_map
from .se3_spline import SE3Spline
from .shoemake import BezierSpline, Squad
from .tracks import signed_permutations, track_rotations, transfer_errors

__all__ = [
    "AbstractSpline",
    "BezierSpline",
    "Calibration",
    "CumulativeBSpline",
    "ParkRavani",
    "RollingShutterCamera",
    "SE3Spline",
    "Slerp",
    "Squad",
    "bezier",
    "calibrate_gyro_camera",
    "evaluate_in_chunks",
    "fit_bspline",
    "integrate_gyro",
    "inverse_map",
    "read_gyro",
    "se3_decoupled",
    "se3_geodesic",
    "signed_permutations",
    "slerp",
    "track_rotations",
    "transfer_errors",
]

#: The public submodules (attributes of the package once it is imported).
_SUBMODULES = (
    "banded_lm",
    "bspline",
    "calibration",
    "chunked",
    "fit",
    "gyro",
    "interpolate",
    "park_ravani",
    "piecewise",
    "rolling_shutter",
    "se3_spline",
    "shoemake",
    "tracks",
)


def __getattr__(name: str) -> ModuleType:
    """`splines.banded_lm` loads on first use (no other module of the package needs it at
    import)."""
    if name == "banded_lm":
        return import_module(".banded_lm", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    """The public names: `__all__` and the public submodules."""
    return sorted({*__all__, *_SUBMODULES})
