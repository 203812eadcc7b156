"""SO(3): 3D rotations as unit quaternions.

Conventions (the same everywhere in lietraj):

- Quaternions are Hamilton, unit, stored **scalar first**: ``wxyz``,
  q = (cos θ/2, sin θ/2 · n̂). Every quaternion the library returns has w ≥ 0
  (q and −q are the same rotation; w ≥ 0 is the canonical choice).
- The tangent is the rotation vector ω ∈ R³ with ‖ω‖ = θ, the angle.
- Perturbations are on the right: R exp(δ). Jacobians follow that convention.
- Batch axes lead and broadcast like numpy: an `SO3` of batch shape (B, N) holds a
  (B, N, 4) array.
"""

from __future__ import annotations

import functools
import math
from typing import Any, ClassVar, final

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import _base, _optional, arrays, checks, euler
from . import _numerics as nm
from . import quaternion as quat
from ._base import Group, _checked
from ._polar import nearest_rotation_matrix
from ._so3_maps import (
    _refuse_non_rotations,
    _refuse_zero_quaternions,
    _rescale_subnormal,
    hat,
    so3_left_jacobian,
    so3_left_jacobian_inverse,
    so3_right_jacobian,
    so3_right_jacobian_inverse,
    vee,
)
from .compilation import kernel

__all__ = [
    "SO3",
    "geodesic_distance",
    "hat",
    "so3_left_jacobian",
    "so3_left_jacobian_inverse",
    "so3_right_jacobian",
    "so3_right_jacobian_inverse",
    "squared_geodesic_distance",
    "vee",
]


@final
class SO3(Group):
    """A batch of 3D rotations, held as unit quaternions ``wxyz`` of shape (*batch, 4).

    An immutable JAX pytree with one leaf, so it passes through `jax.jit`, `jax.vmap`
    and `jax.grad`. Batch axes lead and broadcast like numpy. ``len(R)`` and iteration run
    over the first batch axis; ``R[i]`` indexes the batch.

    Construct it with `SO3.exp` (alias `from_rotvec`), `SO3.from_matrix`,
    `SO3.from_wxyz`, `SO3.from_xyzw`, `SO3.from_euler`, `SO3.identity`,
    `SO3.sample_uniform`, or from scipy and jaxlie (`SO3.from_scipy`, `SO3.from_jaxlie`;
    these and `as_scipy`/`as_jaxlie` raise `ImportError` when the package is missing).
    ``SO3(wxyz=q)`` wraps the array as it is, without normalising or checking it; with
    validation on (`lie.checks`), the first method that uses it reports a non-unit
    quaternion. scipy's and jaxlie's names with the same meaning are accepted:
    `from_rpy_radians`, `from_x_radians` (y, z), `as_rpy_radians`, `from_quaternion_xyzw`,
    `as_quaternion_xyzw`, `magnitude`, `inv`, `multiply`, `jlog`, `get_batch_axes` (the
    list, and the names left out, is in the `lie` module's docstring).

    ``repr`` shows the quaternions (abbreviated for large batches); ``R == R2`` raises a
    `TypeError` (q and −q are one rotation: use `lie.testing.assert_close` or
    `geodesic_distance`); the hash is the object's identity.

    Gradients: ``jax.grad`` of a function of an `SO3` returns an `SO3` whose ``wxyz`` is
    the cotangent ∂f/∂q, which is not a rotation (do not use its methods). For the
    gradient in the tangent space, ∂f(R exp(δ))/∂δ at δ = 0, use `lie.manifold.grad`, and
    take optimiser steps with `lie.manifold.rplus`.

    Arguments:
        wxyz: unit quaternions, scalar first, shape (*batch, 4).
    """

    tangent_dim: ClassVar[int] = 3
    parameter_dim: ClassVar[int] = 4
    matrix_dim: ClassVar[int] = 3
    _tangent_name: ClassVar[str] = "omega"

    wxyz: Float[Array, "*batch 4"]

    def __init__(self, *args: Any, wxyz: Any = None):
        if args or wxyz is None:
            raise TypeError(
                "SO3 takes its quaternion by keyword, scalar first: SO3(wxyz=q); "
                "SO3.from_wxyz(q) also normalises, SO3.from_xyzw(q) reads scipy's order"
            )
        self.wxyz = arrays.as_float_array(wxyz, "wxyz", (4,))

    # ---- kernels ---------------------------------------------------------------------------
    @classmethod
    def _from_parameters(cls, params: Array) -> SO3:
        # Internal results skip `__init__` (which converts and checks user input) and come
        # through the pytree path, as every SO3 that `jax.jit` returns does.
        return _tree().unflatten((params,))

    @classmethod
    def _exp(cls, tangent: Array) -> SO3:
        return cls._from_parameters(quat.exp(tangent))

    def _log(self) -> Array:
        return quat.log(self.wxyz)

    def _inverse(self) -> SO3:
        return self._from_parameters(quat.conjugate(self.wxyz))

    def _compose(self, other: SO3) -> SO3:
        return self._from_parameters(quat.compose(self.wxyz, other.wxyz))

    def _apply(self, points: Array) -> Array:
        return quat.rotate(self.wxyz, points)

    def _as_matrix(self) -> Array:
        return quat.as_matrix(self.wxyz)

    def _adjoint(self) -> Array:
        return quat.as_matrix(self.wxyz)

    def _invalid(self, atol: float) -> Array:
        q = self.wxyz
        norm = jnp.sqrt(jnp.sum(q * q, axis=-1))
        return ~(jnp.abs(norm - 1.0) <= atol)  # NaN compares False, so NaN is invalid

    def parameters(self) -> Float[Array, "*batch 4"]:
        """The quaternions ``wxyz``, shape (*batch, 4)."""
        return self.wxyz

    def parts(self) -> tuple[SO3, None]:
        """(self, None): a rotation has no translation."""
        return self, None

    @classmethod
    def from_parts(cls, rotation: SO3, translation: Array | None = None) -> SO3:
        """`rotation` itself (`translation` must be None); the inverse of `parts`."""
        if translation is not None:
            raise ValueError("an SO3 has no translation: use SE3.from_parts")
        if not isinstance(rotation, SO3):
            raise ValueError(f"`rotation` must be an SO3, got {type(rotation).__name__}")
        return rotation

    def normalize(self) -> SO3:
        """Re-normalises the quaternions to unit length, with w ≥ 0 (robust at any scale)."""
        return self._from_parameters(quat.normalize(self.wxyz))

    # ---- constructors ----------------------------------------------------------------------
    @classmethod
    def identity(cls, batch_shape: tuple[int, ...] | int = (), dtype: Any = None) -> SO3:
        """The identity rotation, broadcast to `batch_shape`.

        Arguments:
            batch_shape: the batch shape of the result; an integer n means (n,) (as
                scipy's ``Rotation.identity(n)``).
            dtype: a float dtype (default: float64 with x64 enabled, else float32).
        """
        shape = _shape(batch_shape)
        q = jnp.zeros((*shape, 4), arrays.default_float(dtype)).at[..., 0].set(1.0)
        return cls._from_parameters(q)

    @classmethod
    def exp(cls, omega: Any) -> SO3:
        """The exponential map: rotation vector → rotation.

        Arguments:
            omega: rotation vectors, shape (*batch, 3); ‖ω‖ is the angle in radians, any
                size (angles beyond 2π wrap around; the result is a unit quaternion for
                every finite ω).

        Returns:
            An `SO3` of batch shape (*batch,), with w ≥ 0.
        """
        omega = checks.check_finite(arrays.as_float_array(omega, "omega", (3,)), "omega")
        return cls._exp(omega)

    @classmethod
    def from_rotvec(cls, rotvec: Any, degrees: bool = False) -> SO3:
        """Rotation from rotation vectors (scipy's name for `SO3.exp`).

        Arguments:
            rotvec: shape (*batch, 3), the angle (the norm) in radians, or in degrees with
                ``degrees=True`` (as scipy's ``Rotation.from_rotvec``).
            degrees: whether the norms are in degrees.

        Returns:
            An `SO3` of batch shape (*batch,), with w ≥ 0.
        """
        rotvec = checks.check_finite(arrays.as_float_array(rotvec, "rotvec", (3,)), "rotvec")
        return cls._exp(rotvec * (math.pi / 180.0) if degrees else rotvec)

    @classmethod
    def from_rpy_radians(cls, roll: Any, pitch: Any, yaw: Any) -> SO3:
        """Rotation from roll, pitch and yaw (jaxlie's name and convention).

        R = R_z(yaw) R_y(pitch) R_x(roll): roll about x is applied first, then pitch about
        the fixed y, then yaw about the fixed z; the same as ``from_euler("xyz", [roll,
        pitch, yaw])``.

        Arguments:
            roll, pitch, yaw: angles in radians, broadcastable shapes (*batch,).

        Returns:
            An `SO3` of batch shape (*batch,), with w ≥ 0.
        """
        angles = [
            arrays.as_float_array(a, n) for a, n in ((roll, "roll"), (pitch, "pitch"), (yaw, "yaw"))
        ]
        return cls.from_euler("xyz", jnp.stack(jnp.broadcast_arrays(*angles), axis=-1))

    @classmethod
    def from_x_radians(cls, theta: Any) -> SO3:
        """Rotation by `theta` (radians, shape (*batch,)) about the x axis (jaxlie's name)."""
        return cls._about("x", theta)

    @classmethod
    def from_y_radians(cls, theta: Any) -> SO3:
        """Rotation by `theta` (radians, shape (*batch,)) about the y axis (jaxlie's name)."""
        return cls._about("y", theta)

    @classmethod
    def from_z_radians(cls, theta: Any) -> SO3:
        """Rotation by `theta` (radians, shape (*batch,)) about the z axis (jaxlie's name)."""
        return cls._about("z", theta)

    @classmethod
    def _about(cls, axis: str, theta: Any) -> SO3:
        return cls.from_euler(axis, arrays.as_float_array(theta, "theta")[..., None])

    @classmethod
    def from_matrix(cls, matrix: Any, project: bool = False) -> SO3:
        """Rotation from 3×3 rotation matrices (Shepperd's method, stable at all angles).

        Matrices that are not rotations are refused: a non-positive determinant (a
        reflection, or a singular matrix such as 0), a non-finite entry, or, without
        `project`, an orthogonality error max|MᵀM − I| above
        ``lie.tolerance(dtype, "rotation_matrix")`` (1e-3 in float32, 1e-4 in float64).
        Concrete input raises `ValueError` naming the first such matrix; under `jit` those
        elements are NaN.

        Arguments:
            matrix: shape (*batch, 3, 3).
            project: if False (default) the input must be orthonormal within the tolerance
                above; the result is then a rotation close to it (to first order in the
                deviation). If True, the input is first replaced by the nearest rotation
                matrix in the Frobenius norm (`lie.nearest_rotation_matrix`: SVD with the
                determinant sign corrected, and a derivative that stays finite at exact
                rotations), at the price of an SVD per matrix; any matrix with a positive
                determinant (relative to its scale) is accepted, at any finite scale
                (s·R for s from the smallest to the largest normal float: the matrix is
                scaled by a power of two before its determinant and SVD are formed).

        Returns:
            An `SO3` of batch shape (*batch,), with w ≥ 0.

        Raises:
            ValueError: for a wrong shape or dtype, or concrete matrices that are not
                rotations (see above).
        """
        m = arrays.as_float_array(matrix, "matrix", (3, 3))
        tol = nm.tolerance(m.dtype, "rotation_matrix")
        if arrays.is_concrete(m):
            _refuse_non_rotations(np.asarray(m), tol, project)
            if project:  # (without `project` the input has entries of size 1)
                m = _rescale_subnormal(m, axes=(-2, -1))
        checks.check_rotation_matrix(m, "matrix", orthogonal=not project)
        return cls._from_parameters(_from_matrix(m, tol, project))

    @classmethod
    def from_wxyz(cls, wxyz: Any) -> SO3:
        """Rotation from quaternions in scalar-first order, normalised to unit length.

        Arguments:
            wxyz: quaternions (w, x, y, z), shape (*batch, 4), any non-zero finite length
                (normalised robustly: 1e-200 and 1e200 work); the sign is made canonical
                (w ≥ 0). A zero or non-finite quaternion raises `ValueError` when concrete
                and gives NaN under `jit`.

        Returns:
            An `SO3` of batch shape (*batch,).
        """
        q = arrays.as_float_array(wxyz, "wxyz", (4,))
        if arrays.is_concrete(q):
            _refuse_zero_quaternions(np.asarray(q), "wxyz")
            q = _rescale_subnormal(q)
        checks.check_nonzero_quaternion(q, "wxyz")
        return cls._from_parameters(quat.normalize(q))

    @classmethod
    def from_xyzw(cls, xyzw: Any) -> SO3:
        """Rotation from quaternions in scalar-last order (scipy's), normalised.

        Arguments:
            xyzw: quaternions (x, y, z, w), shape (*batch, 4), any non-zero finite length.

        Returns:
            An `SO3` of batch shape (*batch,), with w ≥ 0.
        """
        q = arrays.as_float_array(xyzw, "xyzw", (4,))
        if arrays.is_concrete(q):
            _refuse_zero_quaternions(np.asarray(q), "xyzw")
            q = _rescale_subnormal(q)
        checks.check_nonzero_quaternion(q, "xyzw")
        return cls._from_parameters(quat.normalize(jnp.roll(q, 1, axis=-1)))

    @classmethod
    def from_quaternion_xyzw(cls, xyzw: Any) -> SO3:
        """jaxlie's name for `from_xyzw` (quaternions scalar last, shape (*batch, 4))."""
        return cls.from_xyzw(xyzw)

    @classmethod
    def sample_uniform(
        cls, key: Array, batch_shape: tuple[int, ...] = (), dtype: Any = None
    ) -> SO3:
        """Rotations drawn uniformly (Haar measure) from SO(3).

        Arguments:
            key: a `jax.random` key.
            batch_shape: the batch shape of the result.
            dtype: a float dtype (default: the default float dtype).
        """
        q = jax.random.normal(key, (*batch_shape, 4), arrays.default_float(dtype))
        return cls._from_parameters(quat.normalize(q))

    @classmethod
    def from_euler(cls, seq: str, angles: Any, degrees: bool = False) -> SO3:
        """Rotation from Euler angles, in scipy's conventions (`Rotation.from_euler`).

        Arguments:
            seq: one to three axes from ``"xyz"``: lower case for extrinsic rotations
                (about the fixed axes, ``"xyz"`` with angles (a, b, c) is
                R_z(c) R_y(b) R_x(a)), upper case for intrinsic ones (about the moving
                axes, ``"XYZ"`` is R_x(a) R_y(b) R_z(c)); consecutive axes differ.
            angles: shape (*batch, len(seq)).
            degrees: whether the angles are in degrees (default radians).

        Returns:
            An `SO3` of batch shape (*batch,), with w ≥ 0.
        """
        axes, _ = euler.parse_sequence(seq)
        a = checks.check_finite(arrays.as_float_array(angles, "angles", (len(axes),)), "angles")
        if degrees:
            a = a * (math.pi / 180.0)
        return cls._from_parameters(euler.from_euler(seq, a))

    @classmethod
    def from_scipy(cls, rotation: Any) -> SO3:
        """From a ``scipy.spatial.transform.Rotation`` (one rotation or a stack).

        Arguments:
            rotation: a scipy `Rotation` of shape (*batch,) (() for a single rotation).

        Returns:
            An `SO3` of batch shape (*batch,) in the default float dtype.
        """
        rotation_class = _optional.scipy_rotation("SO3.from_scipy")
        _optional.expect(rotation, rotation_class, "rotation", "scipy.spatial.transform.Rotation")
        return cls.from_xyzw(np.asarray(rotation.as_quat()))

    @classmethod
    def from_jaxlie(cls, rotation: Any) -> SO3:
        """From a ``jaxlie.SO3`` (works under `jit`); the sign is made canonical (w ≥ 0).

        Arguments:
            rotation: a `jaxlie.SO3` whose ``wxyz`` has shape (*batch, 4).

        Returns:
            An `SO3` of batch shape (*batch,).
        """
        return cls.from_wxyz(_optional.jaxlie_instance(rotation, "SO3", "rotation").wxyz)

    # ---- conversions -----------------------------------------------------------------------
    @_checked
    def as_euler(self, seq: str, degrees: bool = False) -> Float[Array, "*batch 3"]:
        """Euler angles in scipy's conventions (`Rotation.as_euler`); see `from_euler`.

        The first and third angles are in [−π, π], the second in [0, π] for proper Euler
        sequences (first axis = third, e.g. ``"zxz"``) and in [−π/2, π/2] for Tait–Bryan
        ones (e.g. ``"xyz"``). At gimbal lock (second angle 0 or π, resp. ±π/2) only the
        sum or difference of the other two is determined: the third angle is then 0 (as
        in scipy, without a warning). Differentiable away from gimbal lock.

        Arguments:
            seq: three axes, ``"xyz"``-style (extrinsic) or ``"XYZ"``-style (intrinsic).
            degrees: return degrees instead of radians.

        Returns:
            Angles, shape (*batch, 3).
        """
        euler.parse_sequence(seq, (3,))
        angles = euler.as_euler(seq, self.wxyz)
        return angles * (180.0 / math.pi) if degrees else angles

    @_checked
    def as_scipy(self) -> Any:
        """This rotation as a ``scipy.spatial.transform.Rotation`` (float64).

        A batch of shape () gives a single rotation, (N,) a stack; more batch axes need a
        scipy whose `Rotation` accepts them (1.17 does).
        """
        rotation = _optional.scipy_rotation("SO3.as_scipy")
        return rotation.from_quat(np.asarray(self.as_xyzw(), np.float64))

    @_checked
    def as_jaxlie(self) -> Any:
        """This rotation as a ``jaxlie.SO3`` (the same ``wxyz``; works under `jit`)."""
        return _optional.jaxlie("SO3.as_jaxlie").SO3(wxyz=self.wxyz)

    def as_xyzw(self) -> Float[Array, "*batch 4"]:
        """The quaternions in scalar-last order (scipy's), shape (*batch, 4)."""
        return jnp.roll(self.wxyz, -1, axis=-1)

    def as_quaternion_xyzw(self) -> Float[Array, "*batch 4"]:
        """jaxlie's name for `as_xyzw`: the quaternions scalar last, shape (*batch, 4)."""
        return self.as_xyzw()

    def as_rotvec(self, degrees: bool = False) -> Float[Array, "*batch 3"]:
        """Rotation vectors (scipy's name for `log`), shape (*batch, 3), angle in [0, π]
        (in degrees, [0, 180], with ``degrees=True``)."""
        omega = self.log()
        return omega * (180.0 / math.pi) if degrees else omega

    @_checked
    def magnitude(self) -> Float[Array, "*batch"]:
        """The rotation angles θ = ‖log R‖ in radians, in [0, π], shape (*batch,) (scipy's
        ``Rotation.magnitude``; `geodesic_distance` from the identity)."""
        return quat.angle(self.wxyz)

    def as_rpy_radians(self) -> euler.RollPitchYaw:
        """(roll, pitch, yaw) with R = R_z(yaw) R_y(pitch) R_x(roll) (jaxlie's name and
        convention; the inverse of `from_rpy_radians`): a named tuple of three (*batch,)
        arrays, roll and yaw in [−π, π], pitch in [−π/2, π/2] (``as_euler("xyz")``)."""
        a = self.as_euler("xyz")
        return euler.RollPitchYaw(a[..., 0], a[..., 1], a[..., 2])

    def jlog(self) -> Float[Array, "*batch 3 3"]:
        """∂ log(R exp(δ))/∂δ at δ = 0: the inverse right Jacobian of log R, shape
        (*batch, 3, 3) (jaxlie's ``SO3.jlog``)."""
        return so3_right_jacobian_inverse(self.log())

    def _repr_fields(self, column: int) -> list[str]:
        return [f"wxyz={_base.format_array(self.wxyz, column + 5)}"]


def _shape(batch_shape: tuple[int, ...] | int) -> tuple[int, ...]:
    """A batch shape given as a tuple or as one integer n (meaning (n,))."""
    if isinstance(batch_shape, int | np.integer):
        return (int(batch_shape),)
    return tuple(batch_shape)


@functools.cache
def _tree() -> Any:
    """SO3's pytree structure (one leaf), taken once from an element built by `__init__`."""
    return jax.tree_util.tree_structure(SO3(wxyz=np.array([1.0, 0.0, 0.0, 0.0])))


# ---------------------------------------------------------------------------------------
# Refusing non-rotations.


@functools.partial(kernel, static_argnames=("tol", "project"))
def _from_matrix(m: Array, tol: float, project: bool) -> Array:
    """Quaternions of rotation matrices; refused elements (see `SO3.from_matrix`) are NaN."""
    bad = checks.non_rotation_mask(m, tol, project)
    # Refused elements become NaN matrices, so every later value of theirs is NaN.
    m = jnp.where(bad[..., None, None], jnp.nan, m)
    if project:  # (the SVD is accurate at any scale; only the mask's det needed scaling)
        m = nearest_rotation_matrix(m)
    return quat.from_matrix(m)


# ---------------------------------------------------------------------------------------
# Free functions.


def geodesic_distance(a: SO3, b: SO3) -> Float[Array, "*batch"]:
    """The geodesic distance d(a, b) = ‖log(a⁻¹b)‖: the relative angle, in [0, π].

    Computed as 2 atan2(‖v‖, |w|) of the relative quaternion (accurate at all angles).
    A non-finite element gives NaN in that element.

    Gradient at zero distance: d is not differentiable where a = b (it behaves like |x|
    there), and what `jax.grad` returns there is finite but not meaningful. It is exactly
    0 only where the relative quaternion's vector part is exactly 0 (e.g. the identity
    against itself, or against −1). For generic a = b the relative product rounds to a
    vector part of a few ε (the compiled product contracts into fused multiply-adds), so
    d(a, a) is about 2e-8 in float32 and 2e-17 in float64, and the gradient has unit size
    in a direction set by the rounding; 1e-8 rad apart it is the unit direction away from
    b. For losses use `squared_geodesic_distance`, smooth at 0 (gradient about 2d there).

    Arguments:
        a, b: `SO3` with broadcastable batch shapes.

    Returns:
        Angles in radians, shape broadcast(a.batch_shape, b.batch_shape).
    """
    a, b = _distance_pair(a, b)
    return quat.angle(quat.relative(a.wxyz, b.wxyz))


def squared_geodesic_distance(a: SO3, b: SO3) -> Float[Array, "*batch"]:
    """The squared geodesic distance d(a, b)² = ‖log(a⁻¹b)‖², in [0, π²], for losses.

    Smooth at a = b (its gradient there is 0 and its Hessian finite: θ² = (θ/‖v‖)² ‖v‖²
    with the factor θ/‖v‖ evaluated by its series near 0, never dividing by ‖v‖), and
    finite, with finite gradients, up to and at θ = π (where the distance itself has a
    kink: the rotations at angle π from b form its cut locus). Equal to
    ``geodesic_distance(a, b) ** 2`` and to ½‖logm(aᵀb)‖²_F. A non-finite element gives
    NaN in that element.

    Arguments:
        a, b: `SO3` with broadcastable batch shapes.

    Returns:
        Squared angles in rad², shape broadcast(a.batch_shape, b.batch_shape).
    """
    a, b = _distance_pair(a, b)
    return _squared_angle(quat.relative(a.wxyz, b.wxyz))


def _distance_pair(a: Any, b: Any) -> tuple[SO3, SO3]:
    if not isinstance(a, SO3) or not isinstance(b, SO3):
        raise ValueError(f"`a` and `b` must be SO3, got {type(a).__name__} and {type(b).__name__}")
    checks.check_group(a, "a")
    checks.check_group(b, "b")
    return a._broadcast_pair(b, ("a", "b"))


@kernel
def _squared_angle(q: Array) -> Array:
    """θ² = (θ/n)² n² of quaternions (*, 4), n = ‖v‖: smooth at n = 0 (docs/design.md §2.2)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    n2 = x * x + y * y + z * z
    factor = quat.log_factor(jnp.abs(w), n2)
    return factor * factor * n2


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
