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

import jax
import jax.numpy as jnp

from . import _numerics as nm
from . import checks
from ._polar import nearest_rotation_matrix
from .quaternion import as_matrix as _as_matrix
from .quaternion import canonical as _canonical
from .quaternion import exp as _exp_wxyz
from .quaternion import from_matrix as _from_matrix
from .quaternion import log as _log_wxyz
from .quaternion import multiply as _multiply
from .quaternion import rotate as _apply

Array = jax.Array


def _hat(omega: Array) -> Array:
    x, y, z = omega[..., 0], omega[..., 1], omega[..., 2]
    o = jnp.zeros_like(x)
    m = jnp.stack([o, -z, y, z, o, -x, -y, x, o], axis=-1)
    return m.reshape((*omega.shape[:-1], 3, 3))


# ---------------------------------------------------------------------------------------


@jax.tree_util.register_pytree_node_class
class SO3:
    """A batch of 3D rotations, held as unit quaternions ``wxyz`` of shape (*batch, 4).

    An immutable JAX pytree with one leaf, so it passes through `jax.jit`, `jax.vmap`
    and `jax.grad`. Batch axes lead and broadcast like numpy.

    Construct it with `SO3.exp`, `SO3.from_matrix`, `SO3.from_wxyz`, `SO3.from_xyzw`,
    `SO3.identity` or `SO3.sample_uniform`. ``SO3(wxyz)`` wraps the array as it is,
    without normalising it.

    Arguments:
        wxyz: unit quaternions, scalar first, shape (*batch, 4).
    """

    __slots__ = ("wxyz",)
    wxyz: Array

    def __init__(self, wxyz):
        wxyz = checks.check_unit_quaternion(nm.as_float_array(wxyz, "wxyz", (4,)), "wxyz")
        object.__setattr__(self, "wxyz", wxyz)

    def __setattr__(self, name, value):
        raise AttributeError("SO3 is immutable")

    # pytree protocol -------------------------------------------------------------------
    def tree_flatten(self):
        return (self.wxyz,), None

    @classmethod
    def tree_unflatten(cls, aux, children):
        obj = object.__new__(cls)
        object.__setattr__(obj, "wxyz", children[0])
        return obj

    @classmethod
    def _wrap(cls, wxyz: Array) -> SO3:
        return cls.tree_unflatten(None, (wxyz,))

    # constructors ----------------------------------------------------------------------
    @classmethod
    def identity(cls, batch_shape: tuple[int, ...] = (), dtype=None) -> SO3:
        """The identity rotation, broadcast to `batch_shape`.

        Arguments:
            batch_shape: the batch shape of the result.
            dtype: a float dtype (default: float64 with x64 enabled, else float32).

        Returns:
            An `SO3` of batch shape `batch_shape`.
        """
        q = jnp.zeros((*batch_shape, 4), nm.default_float(dtype)).at[..., 0].set(1.0)
        return cls._wrap(q)

    @classmethod
    def exp(cls, omega) -> SO3:
        """The exponential map: rotation vector → rotation.

        Arguments:
            omega: rotation vectors, shape (*batch, 3); ‖ω‖ is the angle in radians, any
                size (angles beyond 2π wrap around).

        Returns:
            An `SO3` of batch shape (*batch,), with w ≥ 0.
        """
        omega = checks.check_finite(nm.as_float_array(omega, "omega", (3,)), "omega")
        return cls._wrap(_exp_wxyz(omega))

    @classmethod
    def from_matrix(cls, matrix, project: bool = False) -> SO3:
        """Rotation from 3×3 rotation matrices (Shepperd's method, stable at all angles).

        Arguments:
            matrix: shape (*batch, 3, 3).
            project: if False (default) the input is assumed orthonormal; a slightly
                non-orthogonal matrix still gives a valid rotation that is close to it
                (to first order in the deviation), but not exactly the nearest one. If
                True, the input is first replaced by the nearest rotation matrix in the
                Frobenius norm (`nearest_rotation_matrix`: SVD with the determinant sign
                corrected, and a derivative that stays finite at exact rotations), at the
                price of an SVD per matrix.

        Returns:
            An `SO3` of batch shape (*batch,), with w ≥ 0.
        """
        m = nm.as_float_array(matrix, "matrix", (3, 3))
        m = checks.check_rotation_matrix(m, "matrix", orthogonal=not project)
        if project:
            m = nearest_rotation_matrix(m)
        return cls._wrap(_from_matrix(m))

    @classmethod
    def from_wxyz(cls, wxyz) -> SO3:
        """Rotation from quaternions in scalar-first order, normalised to unit length.

        Arguments:
            wxyz: quaternions (w, x, y, z), shape (*batch, 4), any non-zero length; the
                sign is made canonical (w ≥ 0). A zero quaternion gives NaN.

        Returns:
            An `SO3` of batch shape (*batch,).
        """
        q = checks.check_nonzero_quaternion(nm.as_float_array(wxyz, "wxyz", (4,)), "wxyz")
        return cls._wrap(_canonical(q / jnp.linalg.norm(q, axis=-1, keepdims=True)))

    @classmethod
    def from_xyzw(cls, xyzw) -> SO3:
        """Rotation from quaternions in scalar-last order (scipy's), normalised.

        Arguments:
            xyzw: quaternions (x, y, z, w), shape (*batch, 4), any non-zero length.

        Returns:
            An `SO3` of batch shape (*batch,), with w ≥ 0.
        """
        q = nm.as_float_array(xyzw, "xyzw", (4,))
        return cls.from_wxyz(jnp.roll(q, 1, axis=-1))

    @classmethod
    def sample_uniform(cls, key: Array, batch_shape: tuple[int, ...] = (), dtype=None) -> SO3:
        """Rotations drawn uniformly (Haar measure) from SO(3).

        Arguments:
            key: a `jax.random` key.
            batch_shape: the batch shape of the result.
            dtype: a float dtype (default: the default float dtype).

        Returns:
            An `SO3` of batch shape `batch_shape`.
        """
        q = jax.random.normal(key, (*batch_shape, 4), nm.default_float(dtype))
        return cls.from_wxyz(q)

    # properties ------------------------------------------------------------------------
    @property
    def batch_shape(self) -> tuple[int, ...]:
        """The batch shape (the shape of `wxyz` without its last axis)."""
        return tuple(self.wxyz.shape[:-1])

    @property
    def dtype(self):
        """The float dtype of the parameters."""
        return self.wxyz.dtype

    # maps ------------------------------------------------------------------------------
    def log(self) -> Array:
        """The logarithm: rotation → rotation vector with angle in [0, π].

        Computed from the quaternion with atan2 (exact near 0 and π). At exactly π the
        axis sign is the one of the stored quaternion's vector part.

        Returns:
            Rotation vectors, shape (*batch, 3).
        """
        return _log_wxyz(self.wxyz)

    def as_matrix(self) -> Array:
        """The rotation matrices, shape (*batch, 3, 3)."""
        return _as_matrix(self.wxyz)

    def as_xyzw(self) -> Array:
        """The quaternions in scalar-last order (scipy's), shape (*batch, 4)."""
        return jnp.roll(self.wxyz, -1, axis=-1)

    def inverse(self) -> SO3:
        """The inverse rotations (the conjugate quaternions)."""
        return self._wrap(jnp.concatenate([self.wxyz[..., :1], -self.wxyz[..., 1:]], axis=-1))

    def normalize(self) -> SO3:
        """Re-normalises the quaternions to unit length, with w ≥ 0."""
        return SO3.from_wxyz(self.wxyz)

    def __matmul__(self, other: SO3) -> SO3:
        """Composition ``self ∘ other`` (apply `other` first); batch shapes broadcast."""
        if not isinstance(other, SO3):
            return NotImplemented
        shape = nm.broadcast_batch("self", self.batch_shape, "other", other.batch_shape)
        p = jnp.broadcast_to(self.wxyz, (*shape, 4))
        q = jnp.broadcast_to(other.wxyz, (*shape, 4))
        return self._wrap(_canonical(_multiply(p, q)))

    def apply(self, points) -> Array:
        """Rotates points.

        Arguments:
            points: shape (*pbatch, 3); (*pbatch,) broadcasts against the batch shape.

        Returns:
            Rotated points, shape (*broadcast(batch, pbatch), 3).
        """
        p = nm.as_float_array(points, "points", (3,))
        shape = nm.broadcast_batch("rotation", self.batch_shape, "points", p.shape[:-1])
        q = jnp.broadcast_to(self.wxyz, (*shape, 4))
        p = jnp.broadcast_to(p, (*shape, 3))
        return _apply(q, p)

    def adjoint(self) -> Array:
        """The adjoint matrix Ad_R, which for SO(3) is R itself; shape (*batch, 3, 3).

        R exp(δ) = exp(Ad_R δ) R.
        """
        return self.as_matrix()

    # batch indexing --------------------------------------------------------------------
    def __getitem__(self, index) -> SO3:
        """Indexes the batch axes: ``R[2:5]``, ``R[:, 0]``, ``R[mask]``."""
        if not isinstance(index, tuple):
            index = (index,)
        return self._wrap(self.wxyz[(*index, slice(None))])

    def __repr__(self) -> str:
        return f"SO3(batch_shape={self.batch_shape}, dtype={self.dtype})"


# ---------------------------------------------------------------------------------------
# Free functions.


def hat(omega) -> Array:
    """The skew-symmetric matrix [ω]× with [ω]× p = ω × p.

    Arguments:
        omega: shape (*batch, 3).

    Returns:
        shape (*batch, 3, 3).
    """
    return _hat(nm.as_float_array(omega, "omega", (3,)))


def vee(matrix) -> Array:
    """Inverse of `hat`: the vector of a skew-symmetric matrix.

    Only the skew part is read: vee(M) = vee((M − Mᵀ)/2).

    Arguments:
        matrix: shape (*batch, 3, 3).

    Returns:
        shape (*batch, 3).
    """
    m = nm.as_float_array(matrix, "matrix", (3, 3))
    return 0.5 * jnp.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]],
        axis=-1,
    )


def _jacobian(omega: Array, c1: Array, c2: Array) -> Array:
    """I + c1 [ω]× + c2 [ω]×², with c1, c2 of shape (*batch,)."""
    k = _hat(omega)
    eye = jnp.broadcast_to(jnp.eye(3, dtype=omega.dtype), k.shape)
    return eye + c1[..., None, None] * k + c2[..., None, None] * (k @ k)


def _left_jacobian(omega: Array) -> Array:
    t2 = jnp.sum(omega * omega, axis=-1)
    return _jacobian(omega, nm.coeff_one_minus_cos(t2), nm.coeff_t_minus_sin(t2))


def _left_jacobian_inverse(omega: Array) -> Array:
    t2 = jnp.sum(omega * omega, axis=-1)
    return _jacobian(omega, jnp.full_like(t2, -0.5), nm.coeff_left_jacobian_inverse(t2))


def so3_left_jacobian(omega) -> Array:
    """Left Jacobian of SO(3): exp(ω + δ) ≈ exp(J_l(ω) δ) exp(ω).

    J_l(ω) = I + (1 − cos θ)/θ² [ω]× + (θ − sin θ)/θ³ [ω]×².

    Arguments:
        omega: shape (*batch, 3).

    Returns:
        shape (*batch, 3, 3).
    """
    return _left_jacobian(nm.as_float_array(omega, "omega", (3,)))


def so3_right_jacobian(omega) -> Array:
    """Right Jacobian of SO(3): exp(ω + δ) ≈ exp(ω) exp(J_r(ω) δ); J_r(ω) = J_l(−ω).

    Arguments:
        omega: shape (*batch, 3).

    Returns:
        shape (*batch, 3, 3).
    """
    return _left_jacobian(-nm.as_float_array(omega, "omega", (3,)))


def so3_left_jacobian_inverse(omega) -> Array:
    """Inverse of the left Jacobian: I − ½[ω]× + (1 − (θ/2)cot(θ/2))/θ² [ω]×².

    Singular at θ = 2π k (k ≥ 1), where J_l is not invertible.

    Arguments:
        omega: shape (*batch, 3).

    Returns:
        shape (*batch, 3, 3).
    """
    return _left_jacobian_inverse(nm.as_float_array(omega, "omega", (3,)))


def so3_right_jacobian_inverse(omega) -> Array:
    """Inverse of the right Jacobian, J_r⁻¹(ω) = J_l⁻¹(−ω).

    Arguments:
        omega: shape (*batch, 3).

    Returns:
        shape (*batch, 3, 3).
    """
    return _left_jacobian_inverse(-nm.as_float_array(omega, "omega", (3,)))


def geodesic_distance(a: SO3, b: SO3) -> Array:
    """The geodesic distance d(a, b) = ‖log(aᵀb)‖: the relative angle, in [0, π].

    Computed as 2 atan2(‖v‖, |w|) of the relative quaternion (accurate at all angles). Its
    gradient at a = b is finite (0 for bit-identical rotations). The distance is not
    differentiable there: use the squared distance ‖log(aᵀb)‖² for smooth objectives.

    Arguments:
        a, b: `SO3` with broadcastable batch shapes.

    Returns:
        Angles in radians, shape broadcast(a.batch_shape, b.batch_shape).
    """
    rel = (a.inverse() @ b).wxyz
    angle = 2.0 * jnp.arctan2(nm.safe_norm(rel[..., 1:]), jnp.abs(rel[..., 0]))
    # atan2(inf, inf) is finite: keep a non-finite input visible in its own element.
    finite = jnp.all(jnp.isfinite(rel), axis=-1)
    return jnp.where(finite, angle, jnp.nan)
