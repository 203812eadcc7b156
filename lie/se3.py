"""SE(3): rigid motions as a rotation (`SO3`) and a translation.

Conventions: the twist is ξ = (v, ω), **translation part first** (as Sophus, jaxlie,
manif and Barfoot order it); T = (R, t) maps p ↦ R p + t; perturbations are on the right,
T exp(δ). Batch axes lead and broadcast like numpy.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import _numerics as nm
from . import checks
from .so3 import SO3, _apply, _as_matrix, _hat, _left_jacobian, _left_jacobian_inverse

Array = jax.Array


@jax.tree_util.register_pytree_node_class
class SE3:
    """A batch of rigid motions T = (R, t): p ↦ R p + t.

    An immutable JAX pytree with leaves ``rotation.wxyz`` (*batch, 4) and ``translation``
    (*batch, 3). ``SE3(rotation, translation)`` wraps them as they are; the batch shapes
    must be equal (use `SE3.from_rotation_translation` to broadcast).

    Arguments:
        rotation: an `SO3` of batch shape (*batch,).
        translation: shape (*batch, 3).
    """

    __slots__ = ("rotation", "translation")
    rotation: SO3
    translation: Array

    def __init__(self, rotation: SO3, translation):
        if not isinstance(rotation, SO3):
            raise ValueError(f"`rotation` must be an SO3, got {type(rotation).__name__}")
        t = nm.as_float_array(translation, "translation", (3,))
        t = checks.check_finite(t, "translation")
        if tuple(t.shape[:-1]) != rotation.batch_shape:
            raise ValueError(
                f"`rotation` has batch shape {rotation.batch_shape} but `translation` has "
                f"shape {tuple(t.shape)}; use SE3.from_rotation_translation to broadcast"
            )
        object.__setattr__(self, "rotation", rotation)
        object.__setattr__(self, "translation", t)

    def __setattr__(self, name, value):
        raise AttributeError("SE3 is immutable")

    def tree_flatten(self):
        return (self.rotation, self.translation), None

    @classmethod
    def tree_unflatten(cls, aux, children):
        obj = object.__new__(cls)
        object.__setattr__(obj, "rotation", children[0])
        object.__setattr__(obj, "translation", children[1])
        return obj

    @classmethod
    def _wrap(cls, wxyz: Array, t: Array) -> SE3:
        return cls.tree_unflatten(None, (SO3._wrap(wxyz), t))

    # constructors ----------------------------------------------------------------------
    @classmethod
    def identity(cls, batch_shape: tuple[int, ...] = (), dtype=None) -> SE3:
        """The identity motion, broadcast to `batch_shape`.

        Arguments:
            batch_shape: the batch shape of the result.
            dtype: a float dtype (default: the default float dtype).
        """
        r = SO3.identity(batch_shape, dtype)
        return cls._wrap(r.wxyz, jnp.zeros((*batch_shape, 3), r.dtype))

    @classmethod
    def from_rotation_translation(cls, rotation: SO3, translation) -> SE3:
        """Builds T = (R, t), broadcasting the batch shapes of R and t.

        Arguments:
            rotation: an `SO3` of batch shape (*rbatch,).
            translation: shape (*tbatch, 3).

        Returns:
            An `SE3` of batch shape broadcast(rbatch, tbatch).
        """
        if not isinstance(rotation, SO3):
            raise ValueError(f"`rotation` must be an SO3, got {type(rotation).__name__}")
        t = nm.as_float_array(translation, "translation", (3,))
        shape = nm.broadcast_batch("rotation", rotation.batch_shape, "translation", t.shape[:-1])
        q = jnp.broadcast_to(rotation.wxyz, (*shape, 4))
        t = jnp.broadcast_to(t, (*shape, 3))
        dtype = jnp.result_type(q, t)
        return cls._wrap(q.astype(dtype), t.astype(dtype))

    @classmethod
    def from_matrix(cls, matrix, project: bool = False) -> SE3:
        """Motion from 4×4 homogeneous matrices [[R, t], [0, 1]] (the last row is not read).

        Arguments:
            matrix: shape (*batch, 4, 4).
            project: passed to `SO3.from_matrix` for the rotation block.

        Returns:
            An `SE3` of batch shape (*batch,).
        """
        m = nm.as_float_array(matrix, "matrix", (4, 4))
        r = SO3.from_matrix(m[..., :3, :3], project=project)
        return cls._wrap(r.wxyz, m[..., :3, 3])

    @classmethod
    def exp(cls, xi) -> SE3:
        """The exponential map: twist ξ = (v, ω) → motion.

        R = exp(ω), t = J_l(ω) v (Barfoot 2017, eq. 7.83).

        Arguments:
            xi: twists, shape (*batch, 6), translation part first.

        Returns:
            An `SE3` of batch shape (*batch,).
        """
        xi = nm.as_float_array(xi, "xi", (6,))
        v, omega = xi[..., :3], xi[..., 3:]
        r = SO3.exp(omega)
        t2 = jnp.sum(omega * omega, axis=-1)
        a = nm.coeff_one_minus_cos(t2)[..., None]
        b = nm.coeff_t_minus_sin(t2)[..., None]
        wv = jnp.cross(omega, v)
        t = v + a * wv + b * jnp.cross(omega, wv)
        return cls._wrap(r.wxyz, t)

    # properties ------------------------------------------------------------------------
    @property
    def batch_shape(self) -> tuple[int, ...]:
        """The batch shape."""
        return self.rotation.batch_shape

    @property
    def dtype(self):
        """The float dtype of the parameters."""
        return self.translation.dtype

    # maps ------------------------------------------------------------------------------
    def log(self) -> Array:
        """The logarithm: motion → twist (v, ω), with ‖ω‖ in [0, π].

        ω = log R, v = J_l⁻¹(ω) t.

        Returns:
            Twists, shape (*batch, 6).
        """
        omega = self.rotation.log()
        t = self.translation
        t2 = jnp.sum(omega * omega, axis=-1)
        d = nm.coeff_left_jacobian_inverse(t2)[..., None]
        wt = jnp.cross(omega, t)
        v = t - 0.5 * wt + d * jnp.cross(omega, wt)
        return jnp.concatenate([v, omega], axis=-1)

    def as_matrix(self) -> Array:
        """The homogeneous matrices [[R, t], [0, 1]], shape (*batch, 4, 4)."""
        r = _as_matrix(self.rotation.wxyz)
        top = jnp.concatenate([r, self.translation[..., None]], axis=-1)
        bottom = jnp.broadcast_to(
            jnp.asarray([0.0, 0.0, 0.0, 1.0], self.dtype), (*self.batch_shape, 1, 4)
        )
        return jnp.concatenate([top, bottom], axis=-2)

    def inverse(self) -> SE3:
        """The inverse motions T⁻¹ = (Rᵀ, −Rᵀ t)."""
        rinv = self.rotation.inverse()
        return SE3._wrap(rinv.wxyz, -_apply(rinv.wxyz, self.translation))

    def __matmul__(self, other: SE3) -> SE3:
        """Composition ``self ∘ other`` = (R₁R₂, R₁t₂ + t₁); batch shapes broadcast."""
        if not isinstance(other, SE3):
            return NotImplemented
        shape = nm.broadcast_batch("self", self.batch_shape, "other", other.batch_shape)
        rot = self.rotation @ other.rotation
        q1 = jnp.broadcast_to(self.rotation.wxyz, (*shape, 4))
        t1 = jnp.broadcast_to(self.translation, (*shape, 3))
        t2 = jnp.broadcast_to(other.translation, (*shape, 3))
        return SE3._wrap(rot.wxyz, _apply(q1, t2) + t1)

    def apply(self, points) -> Array:
        """Transforms points: p ↦ R p + t.

        Arguments:
            points: shape (*pbatch, 3); (*pbatch,) broadcasts against the batch shape.

        Returns:
            shape (*broadcast(batch, pbatch), 3).
        """
        p = self.rotation.apply(points)
        return p + jnp.broadcast_to(self.translation, p.shape)

    def adjoint(self) -> Array:
        """The adjoint Ad_T = [[R, [t]×R], [0, R]] for twists (v, ω); shape (*batch, 6, 6).

        T exp(δ) = exp(Ad_T δ) T.
        """
        r = _as_matrix(self.rotation.wxyz)
        tr = _hat(self.translation) @ r
        zero = jnp.zeros_like(r)
        top = jnp.concatenate([r, tr], axis=-1)
        bottom = jnp.concatenate([zero, r], axis=-1)
        return jnp.concatenate([top, bottom], axis=-2)

    def __getitem__(self, index) -> SE3:
        """Indexes the batch axes: ``T[2:5]``, ``T[:, 0]``."""
        if not isinstance(index, tuple):
            index = (index,)
        rot = self.rotation[index]
        return SE3._wrap(rot.wxyz, self.translation[(*index, slice(None))])

    def __repr__(self) -> str:
        return f"SE3(batch_shape={self.batch_shape}, dtype={self.dtype})"


# ---------------------------------------------------------------------------------------
# Jacobians. Barfoot, "State Estimation for Robotics" (2017), eqs. 7.85-7.86, with the
# twist ordered (v, ω) as there.


def _se3_q(v: Array, omega: Array) -> Array:
    """Barfoot's Q(v, ω) block of the SE(3) left Jacobian; shape (*batch, 3, 3)."""
    t2 = jnp.sum(omega * omega, axis=-1)
    c1 = nm.coeff_t_minus_sin(t2)[..., None, None]
    c2 = nm.coeff_se3_q2(t2)[..., None, None]
    c3 = nm.coeff_se3_q3(t2)[..., None, None]
    vx, wx = _hat(v), _hat(omega)
    wv = wx @ vx
    vw = vx @ wx
    wvw = wv @ wx
    ww = wx @ wx
    return (
        0.5 * vx
        + c1 * (wv + vw + wvw)
        + c2 * (ww @ vx + vw @ wx - 3.0 * wvw)
        + c3 * (wvw @ wx + ww @ vw)
    )


def _blocks(top_left: Array, top_right: Array, bottom_right: Array) -> Array:
    zero = jnp.zeros_like(top_left)
    top = jnp.concatenate([top_left, top_right], axis=-1)
    bottom = jnp.concatenate([zero, bottom_right], axis=-1)
    return jnp.concatenate([top, bottom], axis=-2)


def se3_left_jacobian(xi) -> Array:
    """Left Jacobian of SE(3): exp(ξ + δ) ≈ exp(J_l(ξ) δ) exp(ξ).

    J_l(ξ) = [[J_l(ω), Q(v, ω)], [0, J_l(ω)]] for ξ = (v, ω).

    Arguments:
        xi: twists, shape (*batch, 6), translation part first.

    Returns:
        shape (*batch, 6, 6).
    """
    xi = nm.as_float_array(xi, "xi", (6,))
    v, omega = xi[..., :3], xi[..., 3:]
    j = _left_jacobian(omega)
    return _blocks(j, _se3_q(v, omega), j)


def se3_right_jacobian(xi) -> Array:
    """Right Jacobian of SE(3): exp(ξ + δ) ≈ exp(ξ) exp(J_r(ξ) δ); J_r(ξ) = J_l(−ξ).

    Arguments:
        xi: twists, shape (*batch, 6).

    Returns:
        shape (*batch, 6, 6).
    """
    xi = nm.as_float_array(xi, "xi", (6,))
    return se3_left_jacobian(-xi)


def se3_left_jacobian_inverse(xi) -> Array:
    """Inverse of the SE(3) left Jacobian: [[J⁻¹, −J⁻¹ Q J⁻¹], [0, J⁻¹]].

    Arguments:
        xi: twists, shape (*batch, 6).

    Returns:
        shape (*batch, 6, 6).
    """
    xi = nm.as_float_array(xi, "xi", (6,))
    v, omega = xi[..., :3], xi[..., 3:]
    jinv = _left_jacobian_inverse(omega)
    return _blocks(jinv, -jinv @ _se3_q(v, omega) @ jinv, jinv)


def se3_right_jacobian_inverse(xi) -> Array:
    """Inverse of the SE(3) right Jacobian, J_r⁻¹(ξ) = J_l⁻¹(−ξ).

    Arguments:
        xi: twists, shape (*batch, 6).

    Returns:
        shape (*batch, 6, 6).
    """
    xi = nm.as_float_array(xi, "xi", (6,))
    return se3_left_jacobian_inverse(-xi)
