"""The pose relations of `lie.metrics`: how an error pose becomes a number, and its unit.

Every relation is computed on the host in float64 from rotation matrices and positions
(`lie._host`), as evo computes it. evo's names (``translation_part``, ``rotation_part``,
``rotation_angle_rad``, ``rotation_angle_deg``, ``full_transformation``,
``point_distance``, ``point_distance_error_ratio``) are accepted beside the library's
shorter ones; a pair of names for one relation gives identical numbers.
"""

from __future__ import annotations

import numpy as np

from . import _host

#: The library's names and evo's, with the unit of each ("" = no unit).
UNITS = {
    "translation": "m",
    "rotation_angle": "deg",
    "full": "",
    "translation_part": "m",
    "rotation_angle_deg": "deg",
    "rotation_angle_rad": "rad",
    "rotation_part": "",
    "full_transformation": "",
    "point_distance": "m",
    "point_distance_error_ratio": "%",
}
RELATIONS = tuple(UNITS)
#: The same relation under another name.
CANONICAL = {
    "translation_part": "translation",
    "rotation_angle_deg": "rotation_angle",
    "full_transformation": "full",
}
#: Relations that only RPE defines (a ratio of pair distances).
RPE_ONLY = ("point_distance_error_ratio",)


def canonical(relation: str) -> str:
    """The library's name of `relation` (evo's aliases map to it)."""
    return CANONICAL.get(relation, relation)


def of_error_poses(relation: str, r: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The relation's value (K,) of error poses E = (R (K, 3, 3), t (K, 3)), float64.

    ‖R − I‖_F = 2√2 sin(θ/2) and ‖E − I₄‖_F = √(8 sin²(θ/2) + ‖t‖²) are written through the
    angle θ, so they stay exact for tiny errors.
    """
    rel = canonical(relation)
    if rel in ("translation", "point_distance"):
        return np.linalg.norm(t, axis=-1)
    theta = _host.angles(r)
    if rel == "rotation_angle":
        return np.rad2deg(theta)
    if rel == "rotation_angle_rad":
        return theta
    chord2 = 8.0 * np.sin(0.5 * theta) ** 2
    if rel == "rotation_part":
        return np.sqrt(chord2)
    if rel == "full":
        return np.sqrt(chord2 + np.sum(t * t, axis=-1))
    raise ValueError(f"`relation` {relation!r} needs pairs of poses")  # pragma: no cover


def point_distances(
    p_ref: np.ndarray, p_est: np.ndarray, i: np.ndarray, j: np.ndarray, ratio: bool
) -> tuple[np.ndarray, np.ndarray]:
    """evo's RPE point distance |‖q_i − q_j‖ − ‖p_i − p_j‖| of each pair (metres), or with
    `ratio` that difference in percent of the reference's ‖q_i − q_j‖, pairs whose
    reference distance is zero left out. Returns (errors, kept pair rows)."""
    d_ref = np.linalg.norm(p_ref[i] - p_ref[j], axis=-1)
    d_est = np.linalg.norm(p_est[i] - p_est[j], axis=-1)
    err = np.abs(d_ref - d_est)
    if not ratio:
        return err, np.arange(err.size)
    keep = np.flatnonzero(d_ref)
    return err[keep] / d_ref[keep] * 100, keep
