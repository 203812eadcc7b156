"""Sim(3): the similarity transform p ↦ s R p + t that aligns trajectories.

`Sim3` is what `lie.align.align` returns (``"sim3"`` fits a scale for monocular
estimates; the rigid fits have s = 1). It moves points (`Sim3.apply`), poses and whole
trajectories (`Sim3.apply_to`; a trajectory's report records the alignment), inverts and
gives its 4×4 matrix. Conventions as for the groups: quaternions ``wxyz``, T = (R, t)
maps p ↦ R p + t, and S·T = (R_S R, s R_S t + t_S).
"""

from __future__ import annotations

from typing import Any, ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import _base, arrays, checks
from . import _numerics as nm
from . import quaternion as quat
from ._padding import call_padded
from .compilation import kernel
from .se3 import SE3
from .so3 import SO3
from .trajectory import Trajectory, _derived_report

__all__ = ["Sim3"]


class Sim3(eqx.Module):
    """A similarity transform p ↦ s R p + t: the result of `lie.align.align`.

    A JAX pytree (it passes through `jit`); rigid alignments have s = 1.

    Not a `lie.Group`: the base's contract is a batch of elements whose every parameter
    array has the batch axes first and one event axis last (indexing, broadcasting,
    `stack` and `concatenate` are written once on that layout), with exp, log, the
    adjoint and the group's Jacobians. A Sim3 is one transform (batch shape ()) whose
    scale is a scalar array without an event axis, and alignment needs none of the
    tangent-space maps; making it a Group would change the shape of `scale` and add a
    Sim(3) exp/log that nothing uses.

    Construct it with `Sim3.identity`, `Sim3.from_se3` or `Sim3.from_matrix` (a 4×4
    [[s R, t], [0, 1]], as evo's ``Sim3``). ``repr`` shows the values; ``==`` raises a
    `TypeError` (as for the groups), the hash is the identity.

    Arguments:
        rotation: an `SO3` of batch shape ().
        translation: shape (3,).
        scale: a positive scalar (refused when concrete; NaN under `jit` if not positive).
    """

    rotation: SO3
    translation: Array  # (3,)
    scale: Array  # ()

    # numpy defers to the methods here (no object arrays from ``array == S``), as for groups
    __array_ufunc__: ClassVar[None] = None

    def __init__(self, rotation: SO3, translation: Any, scale: Any = 1.0):
        if not isinstance(rotation, SO3) or rotation.batch_shape != ():
            raise ValueError("`rotation` must be an SO3 of batch shape ()")
        t = arrays.as_float_array(translation, "translation", (3,))
        if t.shape != (3,):
            raise ValueError(f"`translation` must have shape (3,), got {t.shape}")
        s = arrays.as_float_array(scale, "scale")
        if s.shape != ():
            raise ValueError(f"`scale` must be a scalar, got shape {s.shape}")
        if arrays.is_concrete(s):
            if not float(s) > 0:
                raise ValueError(f"`scale` must be positive, got {float(s)}")
        else:
            s = jnp.where(s > 0, s, jnp.nan)  # traced: a non-positive scale becomes NaN
        dtype = jnp.result_type(rotation.dtype, t.dtype, s.dtype)
        self.rotation = SO3(wxyz=rotation.wxyz.astype(dtype))
        self.translation = t.astype(dtype)
        self.scale = s.astype(dtype)

    @classmethod
    def identity(cls, dtype: Any = None) -> Sim3:
        """s = 1, R = I, t = 0."""
        r = SO3.identity((), dtype)
        return cls(r, jnp.zeros(3, r.dtype), jnp.ones((), r.dtype))

    @classmethod
    def from_se3(cls, transform: SE3, scale: Any = 1.0) -> Sim3:
        """The similarity with T's rotation and translation and the given scale."""
        if not isinstance(transform, SE3) or transform.batch_shape != ():
            raise ValueError("`transform` must be an SE3 of batch shape ()")
        return cls(transform.rotation, transform.translation, scale)

    def _checked(self) -> Sim3:
        """With validation on: a unit rotation, finite translation and scale (else no-op)."""
        if checks.is_enabled():
            checks.check_group(self.rotation, "rotation` of `Sim3")
            checks.check_finite(self.translation, "translation` of `Sim3")
            checks.check_finite(self.scale, "scale` of `Sim3")
        return self

    def apply(self, points: Any) -> Float[Array, "*batch 3"]:
        """s R p + t for points of shape (*batch, 3)."""
        self._checked()
        p = arrays.as_float_array(points, "points", (3,))
        p = checks.check_finite(p, "points")
        q = jnp.broadcast_to(self.rotation.wxyz, (*p.shape[:-1], 4))
        return self.scale * quat.rotate(q, p) + jnp.broadcast_to(self.translation, p.shape)

    def apply_to(self, poses: Any) -> Any:
        """The poses moved by the similarity: (R_S R_k, s R_S t_k + t_S).

        Arguments:
            poses: an `SE3` of any batch shape, or a `Trajectory` (its report records the
                alignment).

        Returns:
            The same kind of object as `poses`.
        """
        if isinstance(poses, Trajectory):
            moved = self.apply_to(poses.poses)
            note = f"aligned by {self!r}"
            report = _derived_report(poses.report, poses.timestamps, note)
            return Trajectory._make(poses.timestamps, moved, report, poses.stamps_ns)
        if not isinstance(poses, SE3):
            raise ValueError(
                f"`poses` must be an SE3 or a Trajectory, got {type(poses).__name__} "
                f"(use Sim3.apply for points)"
            )
        self._checked()
        checks.check_group(poses, "poses")
        q, t = poses.rotation.wxyz, poses.translation
        args = (self.rotation.wxyz, self.translation, self.scale)
        concrete = all(arrays.is_concrete(a) for a in (q, t, *args))
        if concrete and len(poses.batch_shape) == 1:
            rows = [np.asarray(q), np.asarray(t)]
            fills = [np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)]
            q, t = call_padded(lambda a, b: _move(*args, a, b), rows, fills)
        else:
            q, t = _move(*args, q, t)
        return SE3(SO3(wxyz=q), t)

    def inverse(self) -> Sim3:
        """p ↦ (Rᵀ (p − t)) / s."""
        self._checked()
        q = quat.conjugate(self.rotation.wxyz)
        t = -quat.rotate(q, self.translation) / self.scale
        return Sim3(SO3(wxyz=q), t, 1.0 / self.scale)

    def as_matrix(self) -> Float[Array, "4 4"]:
        """The 4×4 matrix [[s R, t], [0, 1]]."""
        self._checked()
        top = jnp.concatenate(
            [self.scale * quat.as_matrix(self.rotation.wxyz), self.translation[:, None]], axis=1
        )
        return jnp.concatenate([top, jnp.asarray([[0.0, 0.0, 0.0, 1.0]], top.dtype)], axis=0)

    @classmethod
    def from_matrix(cls, matrix: Any, project: bool = False) -> Sim3:
        """The similarity of a 4×4 matrix [[s R, t], [0, 1]] (the inverse of `as_matrix`).

        The scale is s = ‖A‖_F/√3 of the upper-left block A = s R (the root mean square
        of its column norms; for an exact similarity every column has norm s), and R is
        `SO3.from_matrix` of A/s.

        Arguments:
            matrix: shape (4, 4) (a `Sim3` is one transform; for a stack of matrices, one
                `Sim3` per matrix).
            project: passed to `SO3.from_matrix` for A/s: if True, A/s is replaced by the
                nearest rotation (any A with a positive determinant is accepted); if False
                (default), A/s must be orthonormal within ``lie.tolerance(dtype,
                "rotation_matrix")``.

        Returns:
            A `Sim3` in the matrix's dtype.

        Raises:
            ValueError: for another shape, or concrete matrices that are not similarities
                (naming `matrix`): a non-finite entry, det A ≤ 0 (a reflection, or a
                singular block), A/s not orthonormal (without `project`), or a last row
                other than (0, 0, 0, 1). Under `jit` such a matrix gives a NaN `Sim3` (the
                last row is not read).
        """
        m = arrays.as_float_array(matrix, "matrix", (4, 4))
        if m.shape != (4, 4):
            raise ValueError(
                f"`matrix` must have shape (4, 4), got {tuple(m.shape)} (a Sim3 is one "
                "transform: build one per matrix)"
            )
        if arrays.is_concrete(m):
            _refuse_non_similarity(np.asarray(m), project)
        block, t, s = _similarity_parts(m)
        rotation = SO3.from_matrix(block, project=project)
        if not arrays.is_concrete(rotation.wxyz):  # a refused matrix: all of the Sim3 NaN
            q, t, s = _nan_if_refused(rotation.wxyz, t, s)
            rotation = SO3(wxyz=q)
        return cls(rotation, t, s)

    def __repr__(self) -> str:
        """The values, as the groups show theirs: ``Sim3(scale=…, rotation=SO3(wxyz=…),
        translation=…)`` (a dtype other than float64 is named); shapes and dtype only
        inside a trace."""

        def fields(column: int) -> list[str]:
            q = "rotation=SO3(wxyz="
            return [
                f"scale={_base.format_array(self.scale, column + 6)}",
                f"{q}{_base.format_array(self.rotation.wxyz, column + len(q))})",
                f"translation={_base.format_array(self.translation, column + 12)}",
            ]

        return _base._repr_values(self, "Sim3", fields, ())

    def __eq__(self, other: object) -> bool:
        """Refused (`TypeError`) against a `Sim3` or a group, as for the groups: compare
        with `lie.testing.assert_close`, or the parts with `lie.geodesic_distance`. False
        against anything else (``align in ("se3", "sim3")`` works for a `Sim3`)."""
        if isinstance(other, Sim3 | _base.Group):
            raise TypeError(_base._eq_message(self, "=="))
        return NotImplemented

    def __ne__(self, other: object) -> bool:
        """Refused as ``==`` against a `Sim3` or a group; True against anything else."""
        if isinstance(other, Sim3 | _base.Group):
            raise TypeError(_base._eq_message(self, "!="))
        return NotImplemented

    #: Identity hash, consistent with ``==`` (see `lie.Group`).
    __hash__ = object.__hash__


@kernel
def _similarity_parts(m: Array) -> tuple[Array, Array, Array]:
    """(A/s, t, s) of [[A, t], [0, 1]] with s = ‖A‖_F/√3, NaN where det A ≤ 0."""
    a = m[:3, :3]
    s = jnp.sqrt(jnp.sum(a * a) / 3.0)
    s = jnp.where(arrays.det3(a) > 0, s, jnp.nan)
    return a / s, m[:3, 3], s


@kernel
def _nan_if_refused(q: Array, t: Array, s: Array) -> tuple[Array, Array, Array]:
    """(q, t, s), all NaN where q or s is (a matrix that `Sim3.from_matrix` refuses)."""
    bad = ~(jnp.all(jnp.isfinite(q)) & jnp.isfinite(s))
    return tuple(jnp.where(bad, jnp.nan, x) for x in (q, t, s))  # type: ignore[return-value]


def _refuse_non_similarity(m: np.ndarray, project: bool) -> None:
    """ValueError naming `matrix` when the (4, 4) matrix is not [[s R, t], [0, 1]]."""
    m64 = m.astype(np.float64)
    tol = nm.tolerance(m.dtype, "rotation_matrix")
    a = m64[:3, :3]
    problem = None
    if not np.all(np.isfinite(m64)):
        problem = "has a non-finite entry"
    elif not np.linalg.det(a) > 0:
        problem = (
            f"has an upper-left block with determinant {np.linalg.det(a):.3g} ≤ 0 "
            "(a reflection or a singular matrix)"
        )
    elif not np.all(np.abs(m64[3] - np.array([0.0, 0.0, 0.0, 1.0])) <= tol):
        problem = f"has the last row {m64[3].tolist()}, not [0, 0, 0, 1]"
    elif not project:
        r = a / np.sqrt(np.sum(a * a) / 3.0)
        err = float(np.max(np.abs(r.T @ r - np.eye(3))))
        if not err <= tol:
            problem = (
                f"is not a similarity: its block divided by the scale has max|RᵀR − I| = "
                f"{err:.2e} > {tol:.0e} (pass project=True for the nearest rotation)"
            )
    if problem is not None:
        raise ValueError(f"`matrix` {problem}: {m64.tolist()}")


@kernel
def _move(q_s: Array, t_s: Array, s: Array, q: Array, t: Array) -> tuple[Array, Array]:
    """Poses (q, t) (*batch) moved by the similarity (q_s, t_s, s), in the poses' dtype."""
    qs = jnp.broadcast_to(q_s, q.shape).astype(q.dtype)
    rot = quat.compose(qs, q)
    moved = s.astype(t.dtype) * quat.rotate(qs, t) + jnp.broadcast_to(t_s, t.shape).astype(t.dtype)
    return rot, moved


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
