"""The piecewise screw-motion interpolation of `lie.trajectory.Trajectory.interpolate`."""

from __future__ import annotations

import fractions

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from . import kinematics as kin
from ._decimal import NS, ns_to_seconds
from ._padding import call_padded
from .compilation import kernel
from .se3 import SE3
from .so3 import SO3


def exact_offsets(
    stamps_ns: np.ndarray, t: np.ndarray, t_ns: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """Knots and query times as float64 seconds from the first stamp, from the exact stamps
    (the query's own stamps when it has them, else its float seconds corrected by the
    first stamp's rounding)."""
    origin = int(stamps_ns[0])
    knots = ns_to_seconds(np.asarray(stamps_ns, np.int64) - origin)
    if t_ns is not None:
        return knots, ns_to_seconds(np.asarray(t_ns, np.int64) - origin)
    first = float(ns_to_seconds(stamps_ns[:1])[0])
    rounding = float(fractions.Fraction(first) - fractions.Fraction(origin, NS))
    return knots, (t - first) + rounding


EXTRAPOLATE = ("nan", "clamp", "extrapolate")


def interpolated(knots: np.ndarray, poses: SE3, t: np.ndarray, extrapolate: str) -> SE3:
    """The screw-motion interpolant of `poses` at knots (N,), N ≥ 2, at times t (M,).

    The segment and τ are found on the host in float64; one compiled kernel (padded to a
    size class) evaluates T_i exp(τ log(T_i⁻¹ T_{i+1})) for all M times.
    """
    inside = (t >= knots[0]) & (t <= knots[-1])
    if extrapolate == "nan":
        s = np.where(inside, t, knots[0])
    elif extrapolate == "clamp":
        s = np.clip(t, knots[0], knots[-1])
    else:
        s = t
    i = np.clip(np.searchsorted(knots, s, side="right") - 1, 0, knots.size - 2)
    tau = (s - knots[i]) / (knots[i + 1] - knots[i])
    dtype = np.dtype(poses.dtype)
    q, p = np.asarray(poses.rotation.wxyz), np.asarray(poses.translation)
    keep = inside if extrapolate == "nan" else np.ones_like(inside)
    rows = [q[i], p[i], q[i + 1], p[i + 1], tau.astype(dtype), keep]
    one = np.array([1.0, 0.0, 0.0, 0.0])
    fills = [one, np.zeros(3), one, np.zeros(3), np.zeros(()), np.ones((), bool)]
    q_t, p_t = call_padded(_screw_motion, rows, fills)
    return SE3(SO3(wxyz=q_t), p_t)


@kernel
def _screw_motion(
    q0: Array, p0: Array, q1: Array, p1: Array, tau: Array, keep: Array
) -> tuple[Array, Array]:
    """T_0 exp(τ log(T_0⁻¹ T_1)) of poses (q (*, 4), p (*, 3)) and fractions τ (*,);
    NaN where `keep` (*,) is False.

    log(T_0⁻¹ T_1) = (v, ω) with ω = log(q_0⁻¹ q_1) (the shorter arc) and
    v = J_l⁻¹(ω) R_0ᵀ(p_1 − p_0); then R = R_0 exp(τω) and p = p_0 + R_0 J_l(τω) τv
    (Barfoot 2017, eq. 7.83).
    """
    q, p = kin.screw(q0, p0, *kin.twist_between(q0, p0, q1, p1), tau)
    k = keep[..., None]
    return jnp.where(k, q, jnp.nan), jnp.where(k, p, jnp.nan)
