"""SE(3): rigid motions as a rotation (`SO3`) and a translation.

Conventions: the twist is ξ = (v, ω), **translation part first** (as Sophus, jaxlie,
manif and Barfoot order it); T = (R, t) maps p ↦ R p + t; perturbations are on the right,
T exp(δ). Batch axes lead and broadcast like numpy.
"""

from __future__ import annotations

import functools
from typing import Any, ClassVar, final

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from . import _base, _optional, arrays, checks
from . import _numerics as nm
from . import kinematics as kin
from . import quaternion as quat
from ._base import Group, _checked
from .compilation import kernel
from .so3 import SO3

__all__ = [
    "SE3",
    "se3_left_jacobian",
    "se3_left_jacobian_inverse",
    "se3_right_jacobian",
    "se3_right_jacobian_inverse",
]


@final
class SE3(Group):
    """A batch of rigid motions T = (R, t): p ↦ R p + t.

    An immutable JAX pytree with leaves ``rotation.wxyz`` (*batch, 4) and ``translation``
    (*batch, 3). ``SE3(rotation, translation)`` wraps them as they are (no checks of the
    values; with validation on, the first method that uses the result reports an invalid
    element); the batch shapes must be equal (use `SE3.from_rotation_translation` to
    broadcast).

    Other constructors: `SE3.exp`, `from_matrix`, `from_rotation_translation` (alias
    `from_rotation_and_translation`, jaxlie's name), `from_rotation`, `from_translation`,
    `identity`, `sample_uniform`, and from scipy's
    `RigidTransform` and jaxlie's `SE3` (`SE3.from_scipy`, `SE3.from_jaxlie`; these and
    `as_scipy`/`as_jaxlie` raise `ImportError` when the package, or scipy ≥ 1.16 for
    `RigidTransform`, is missing).

    ``repr`` shows the rotation's quaternions and the translations (abbreviated for large
    batches); ``T == T2`` raises a `TypeError` (see `SO3`), the hash is the identity. The
    peers' `inv`, `multiply`, `jlog` and `get_batch_axes` are accepted; jaxlie's
    ``T.rotation()``/``T.translation()`` are fields here (``T.rotation``), and ``T @ points``
    is ``T.apply(points)``.

    Gradients: ``jax.grad`` of a function of an `SE3` returns an `SE3` holding the
    cotangents of ``rotation.wxyz`` and ``translation``, which is not a rigid motion. For
    the gradient in the tangent space, ∂f(T exp(δ))/∂δ at δ = 0 (δ = (v, ω)), use
    `lie.manifold.grad`, and take optimiser steps with `lie.manifold.rplus`.

    Arguments:
        rotation: an `SO3` of batch shape (*batch,).
        translation: shape (*batch, 3).
    """

    tangent_dim: ClassVar[int] = 6
    parameter_dim: ClassVar[int] = 7
    matrix_dim: ClassVar[int] = 4
    _tangent_name: ClassVar[str] = "xi"

    rotation: SO3
    translation: Float[Array, "*batch 3"]

    def __init__(self, rotation: SO3, translation: Any):
        if not isinstance(rotation, SO3):
            raise ValueError(f"`rotation` must be an SO3, got {type(rotation).__name__}")
        t = arrays.as_float_array(translation, "translation", (3,))
        if tuple(t.shape[:-1]) != rotation.batch_shape:
            raise ValueError(
                f"`rotation` has batch shape {rotation.batch_shape} but `translation` has "
                f"shape {tuple(t.shape)}; use SE3.from_rotation_translation to broadcast"
            )
        self.rotation = rotation
        self.translation = t

    # ---- kernels ---------------------------------------------------------------------------
    @classmethod
    def _wrap(cls, wxyz: Array, translation: Array) -> SE3:
        # Internal results skip `__init__` (which converts and checks user input) and come
        # through the pytree path, as every SE3 that `jax.jit` returns does.
        return _tree().unflatten((wxyz, translation))

    @classmethod
    def _from_parameters(cls, params: Array) -> SE3:
        return cls._wrap(params[..., :4], params[..., 4:])

    @classmethod
    def _exp(cls, tangent: Array) -> SE3:
        v, omega = tangent[..., :3], tangent[..., 3:]
        # R = exp(ω), t = J_l(ω) v (Barfoot 2017, eq. 7.83).
        return cls._wrap(quat.exp(omega), kin.jl_apply(omega, v))

    def _log(self) -> Array:
        # ω = log R, v = J_l⁻¹(ω) t.
        omega = quat.log(self.rotation.wxyz)
        return jnp.concatenate([kin.jl_inv_apply(omega, self.translation), omega], axis=-1)

    def _inverse(self) -> SE3:
        q = self.rotation.wxyz
        return self._wrap(quat.conjugate(q), -quat.rotate_inverse(q, self.translation))

    def _compose(self, other: SE3) -> SE3:
        q1, q2 = self.rotation.wxyz, other.rotation.wxyz
        q = quat.compose(q1, q2)
        return self._wrap(q, quat.rotate(q1, other.translation) + self.translation)

    def _apply(self, points: Array) -> Array:
        return quat.rotate(self.rotation.wxyz, points) + self.translation

    def _as_matrix(self) -> Array:
        r = quat.as_matrix(self.rotation.wxyz)
        top = jnp.concatenate([r, self.translation[..., None]], axis=-1)
        bottom = jnp.broadcast_to(
            jnp.asarray([0.0, 0.0, 0.0, 1.0], self.dtype), (*self.batch_shape, 1, 4)
        )
        return jnp.concatenate([top, bottom], axis=-2)

    def _adjoint(self) -> Array:
        # Ad_T = [[R, [t]×R], [0, R]] for twists (v, ω).
        r = quat.as_matrix(self.rotation.wxyz)
        t = self.translation
        tx = _matrix(_skew(t[..., 0], t[..., 1], t[..., 2]), t)
        return _blocks(r, arrays.matmul(tx, r), r)

    def _invalid(self, atol: float) -> Array:
        bad_t = ~jnp.all(jnp.isfinite(self.translation), axis=-1)
        return self.rotation._invalid(atol) | bad_t

    def parameters(self) -> Float[Array, "*batch 7"]:
        """The parameters ``(w, x, y, z, tx, ty, tz)`` as one array, shape (*batch, 7)."""
        return jnp.concatenate([self.rotation.wxyz, self.translation], axis=-1)

    def parts(self) -> tuple[SO3, Array]:
        """(rotation, translation)."""
        return self.rotation, self.translation

    @classmethod
    def from_parts(cls, rotation: SO3, translation: Array | None) -> SE3:
        """``SE3(rotation, translation)`` (equal batch shapes); the inverse of `parts`."""
        if translation is None:
            raise ValueError("an SE3 needs a translation")
        return cls(rotation, translation)

    def normalize(self) -> SE3:
        """Re-normalises the rotations' quaternions (unit length, w ≥ 0)."""
        return self._wrap(quat.normalize(self.rotation.wxyz), self.translation)

    # ---- constructors ----------------------------------------------------------------------
    @classmethod
    def identity(cls, batch_shape: tuple[int, ...] | int = (), dtype: Any = None) -> SE3:
        """The identity motion, broadcast to `batch_shape`.

        Arguments:
            batch_shape: the batch shape of the result (an integer n means (n,)).
            dtype: a float dtype (default: the default float dtype).
        """
        r = SO3.identity(batch_shape, dtype)
        return cls._wrap(r.wxyz, jnp.zeros((*r.batch_shape, 3), r.dtype))

    @classmethod
    def from_rotation_translation(cls, rotation: SO3, translation: Any) -> SE3:
        """Builds T = (R, t), broadcasting the batch shapes of R and t.

        Arguments:
            rotation: an `SO3` of batch shape (*rbatch,).
            translation: shape (*tbatch, 3).

        Returns:
            An `SE3` of batch shape broadcast(rbatch, tbatch).
        """
        if not isinstance(rotation, SO3):
            raise ValueError(f"`rotation` must be an SO3, got {type(rotation).__name__}")
        t = arrays.as_float_array(translation, "translation", (3,))
        shape = arrays.broadcast_batch(
            "rotation", rotation.batch_shape, "translation", t.shape[:-1]
        )
        dtype = jnp.result_type(rotation.dtype, t.dtype)
        q = jnp.broadcast_to(rotation.wxyz, (*shape, 4)).astype(dtype)
        return cls._wrap(q, jnp.broadcast_to(t, (*shape, 3)).astype(dtype))

    @classmethod
    def from_rotation_and_translation(cls, rotation: SO3, translation: Any) -> SE3:
        """jaxlie's name for `from_rotation_translation` (the same arguments and result).

        Arguments:
            rotation: an `SO3` of batch shape (*rbatch,).
            translation: shape (*tbatch, 3).

        Returns:
            An `SE3` of batch shape broadcast(rbatch, tbatch).
        """
        return cls.from_rotation_translation(rotation, translation)

    @classmethod
    def from_rotation(cls, rotation: SO3) -> SE3:
        """The pure rotation (R, 0), batch shape that of `rotation`."""
        if not isinstance(rotation, SO3):
            raise ValueError(f"`rotation` must be an SO3, got {type(rotation).__name__}")
        return cls._wrap(rotation.wxyz, jnp.zeros((*rotation.batch_shape, 3), rotation.dtype))

    @classmethod
    def from_translation(cls, translation: Any) -> SE3:
        """The pure translation (I, t); `translation` of shape (*batch, 3)."""
        t = arrays.as_float_array(translation, "translation", (3,))
        return cls._wrap(SO3.identity(t.shape[:-1], t.dtype).wxyz, t)

    @classmethod
    def from_matrix(cls, matrix: Any, project: bool = False) -> SE3:
        """Motion from 4×4 homogeneous matrices [[R, t], [0, 1]].

        Arguments:
            matrix: shape (*batch, 4, 4).
            project: passed to `SO3.from_matrix` for the rotation block (which refuses
                blocks that are not rotations, see there).

        Returns:
            An `SE3` of batch shape (*batch,).

        Raises:
            ValueError: for concrete input whose last row is not (0, 0, 0, 1) (within the
                ``"rotation_matrix"`` tolerance) or whose rotation block is refused. Under
                `jit` the last row is not read.
        """
        m = arrays.as_float_array(matrix, "matrix", (4, 4))
        if arrays.is_concrete(m):
            _refuse_bad_last_row(np.asarray(m))
        r = SO3.from_matrix(m[..., :3, :3], project=project)
        return cls._wrap(r.wxyz, m[..., :3, 3])

    @classmethod
    def from_scipy(cls, transform: Any) -> SE3:
        """From a ``scipy.spatial.transform.RigidTransform`` (scipy ≥ 1.16).

        Arguments:
            transform: a scipy `RigidTransform` of shape (*batch,).

        Returns:
            An `SE3` of batch shape (*batch,) in the default float dtype.
        """
        rigid = _optional.scipy_rigid_transform("SE3.from_scipy")
        _optional.expect(transform, rigid, "transform", "scipy.spatial.transform.RigidTransform")
        translation, rotation = transform.as_components()
        r = SO3.from_scipy(rotation)
        return cls(r, np.asarray(translation, r.dtype))

    @classmethod
    def from_jaxlie(cls, transform: Any) -> SE3:
        """From a ``jaxlie.SE3`` (works under `jit`); the quaternion sign is made w ≥ 0.

        Arguments:
            transform: a `jaxlie.SE3` whose ``wxyz_xyz`` has shape (*batch, 7).

        Returns:
            An `SE3` of batch shape (*batch,).
        """
        p = _optional.jaxlie_instance(transform, "SE3", "transform").wxyz_xyz
        return cls(SO3.from_wxyz(p[..., :4]), p[..., 4:])

    @_checked
    def as_scipy(self) -> Any:
        """This motion as a ``scipy.spatial.transform.RigidTransform`` (float64)."""
        rigid = _optional.scipy_rigid_transform("SE3.as_scipy")
        rotation = _optional.scipy_rotation("SE3.as_scipy").from_quat(
            np.asarray(self.rotation.as_xyzw(), np.float64)
        )
        return rigid.from_components(np.asarray(self.translation, np.float64), rotation)

    @_checked
    def as_jaxlie(self) -> Any:
        """This motion as a ``jaxlie.SE3`` (parameters ``wxyz_xyz``; works under `jit`)."""
        return _optional.jaxlie("SE3.as_jaxlie").SE3(wxyz_xyz=self.parameters())

    def jlog(self) -> Float[Array, "*batch 6 6"]:
        """∂ log(T exp(δ))/∂δ at δ = 0: the inverse right Jacobian of log T, shape
        (*batch, 6, 6), twists (v, ω) (jaxlie's ``SE3.jlog``)."""
        return se3_right_jacobian_inverse(self.log())

    def _repr_fields(self, column: int) -> list[str]:
        q = "rotation=SO3(wxyz="
        return [
            f"{q}{_base.format_array(self.rotation.wxyz, column + len(q))})",
            f"translation={_base.format_array(self.translation, column + 12)}",
        ]

    @classmethod
    def exp(cls, xi: Any) -> SE3:
        """The exponential map: twist ξ = (v, ω) → motion; R = exp(ω), t = J_l(ω) v.

        Any finite ξ gives a finite motion with a unit quaternion, also where θ³ or
        ‖ω‖² overflow (t → n̂(n̂·v) as θ → ∞; docs/design.md §2.5).

        Arguments:
            xi: twists, shape (*batch, 6), translation part first.

        Returns:
            An `SE3` of batch shape (*batch,).
        """
        xi = checks.check_finite(arrays.as_float_array(xi, "xi", (6,)), "xi")
        return cls._exp(xi)

    @classmethod
    def sample_uniform(
        cls,
        key: Array,
        batch_shape: tuple[int, ...] = (),
        translation_scale: float = 1.0,
        dtype: Any = None,
    ) -> SE3:
        """Random motions: uniform (Haar) rotations and normal translations.

        Arguments:
            key: a `jax.random` key.
            batch_shape: the batch shape of the result.
            translation_scale: the standard deviation of each translation component.
            dtype: a float dtype (default: the default float dtype).
        """
        k1, k2 = jax.random.split(key)
        r = SO3.sample_uniform(k1, batch_shape, dtype)
        t = translation_scale * jax.random.normal(k2, (*batch_shape, 3), r.dtype)
        return cls._wrap(r.wxyz, t)


@functools.cache
def _tree() -> Any:
    """SE3's pytree structure (leaves ``rotation.wxyz``, ``translation``), taken once from
    an element built by `__init__`."""
    return jax.tree_util.tree_structure(SE3(SO3.identity(()), np.zeros(3)))


# ---------------------------------------------------------------------------------------
# Jacobians. Barfoot, "State Estimation for Robotics" (2017), eqs. 7.85-7.86, with the
# twist ordered (v, ω) as there. The blocks' entries are written out (nine (*batch,) arrays,
# row-major), stacked once into (*batch, 3, 3) arrays, and the one product needed (for the
# inverse) is a broadcast multiply-add: XLA's CPU backend turns batched 3×3 matrix products
# (dot_general) into library calls, and a 6×6 result assembled from 36 separate entries
# makes it recompute each entry's whole expression in its own loop.

_Block = tuple[Array, ...]  # the nine entries of a 3×3 matrix, row-major, each (*batch,)


def _skew(x: Array, y: Array, z: Array) -> _Block:
    zero = jnp.zeros_like(x)
    return (zero, -z, y, z, zero, -x, -y, x, zero)


def _skew_squared(x: Array, y: Array, z: Array) -> _Block:
    """[ω]×² = ωωᵀ − θ² I, with the diagonal written as −(y² + z²) etc. (no cancellation)."""
    xy, xz, yz = x * y, x * z, y * z
    return (-(y * y + z * z), xy, xz, xy, -(x * x + z * z), yz, xz, yz, -(x * x + y * y))


def _so3_block(c1: Array, skew: _Block, c2: Array, skew2: _Block) -> _Block:
    """I + c1 [ω]× + c2 [ω]×² (J_l, J_r and their inverses, by the choice of c1, c2)."""
    return tuple(
        (1.0 if k in (0, 4, 8) else 0.0) + c1 * a + c2 * b
        for k, (a, b) in enumerate(zip(skew, skew2, strict=True))
    )


def _matrix(entries: _Block, like: Array) -> Array:
    """The (*batch, 3, 3) array of nine row-major entries (each (*batch,))."""
    return jnp.stack(entries, axis=-1).reshape((*like.shape[:-1], 3, 3))


def _se3_q(
    xi: Array,
    skew: _Block,
    skew2: _Block,
    c_cos: Array,
    c_sin: Array,
    alpha1: Array,
    q3: Array,
) -> _Block:
    """Barfoot's Q(v, ω) block of the SE(3) left Jacobian, in closed form.

    Barfoot's Q = ½V + c₁(ΦV + VΦ + ΦVΦ) + c₂(Φ²V + VΦ² − 3ΦVΦ) + c₃(ΦVΦ² + Φ²VΦ), with
    Φ = [ω]×, V = [v]×, c₁ = (θ − sin θ)/θ³, c₂ = (θ² + 2 cos θ − 2)/(2θ⁴),
    c₃ = (2θ − 3 sin θ + θ cos θ)/(2θ⁵). With s = ωᵀv and the identities
    ΦV = vωᵀ − sI, ΦVΦ = −sΦ, Φ²V + VΦ² = [ω × (ω × v)]× − 2sΦ, ΦVΦ² = Φ²VΦ = −sΦ²:

        Q = (½ − θ²c₂) V + (2c₂ − c₁) s Φ + c₁ (vωᵀ + ωvᵀ − 2sI) − 2c₃ s Φ²,

    where ½ − θ²c₂ = (1 − cos θ)/θ² and 2c₂ − c₁ = (2 cos θ + θ sin θ − 2)/θ⁴ (the
    Park–Ravani coefficient `alpha1`), evaluated by their series near θ = 0;
    `q3` is c₃.
    """
    v0, v1, v2 = xi[..., 0], xi[..., 1], xi[..., 2]
    w0, w1, w2 = xi[..., 3], xi[..., 4], xi[..., 5]
    p0, p1, p2 = v0 * w0, v1 * w1, v2 * w2
    s = p0 + p1 + p2
    # vωᵀ + ωvᵀ − 2sI, its diagonal without cancellation.
    s01, s02, s12 = v0 * w1 + w0 * v1, v0 * w2 + w0 * v2, v1 * w2 + w1 * v2
    sym = (-2.0 * (p1 + p2), s01, s02, s01, -2.0 * (p0 + p2), s12, s02, s12, -2.0 * (p0 + p1))
    vx = _skew(v0, v1, v2)
    b_skew = alpha1 * s
    b_skew2 = -2.0 * q3 * s
    return tuple(
        c_cos * vx[k] + b_skew * skew[k] + c_sin * sym[k] + b_skew2 * skew2[k] for k in range(9)
    )


def _blocks(top_left: Array, top_right: Array, bottom_right: Array) -> Array:
    """[[A, B], [0, C]] of shape (*batch, 6, 6) from three (*batch, 3, 3) blocks."""
    top = jnp.concatenate([top_left, top_right], axis=-1)
    bottom = jnp.concatenate([jnp.zeros_like(top_left), bottom_right], axis=-1)
    return jnp.concatenate([top, bottom], axis=-2)


_Q_COEFFICIENTS = ("one_minus_cos", "t_minus_sin", "pr_alpha1", "se3_q3")
# The number of factors of ω in the product each coefficient multiplies (for the unit-axis
# forms of θ ≥ 1, `lie._numerics.large_angle_scale`): (1 − cos θ)/θ² [ω]×, (θ − sin θ)/θ³ [ω]×²,
# α₁ (ωᵀv) [ω]×, c₃ (ωᵀv) [ω]×², (1 − (θ/2)cot(θ/2))/θ² [ω]×².
_POWERS = {
    "one_minus_cos": 1,
    "t_minus_sin": 2,
    "pr_alpha1": 2,
    "se3_q3": 3,
    "left_jacobian_inverse": 2,
}


def _rotation_parts(
    xi: Array, *names: str
) -> tuple[Array, Array, Array, _Block, _Block, tuple[Array, ...]]:
    """(ξ', h, ρ, [e]×, [e]×², coefficients): e = ω, h = ½, ρ = 1 below θ = 1; above,
    e = n̂, h = θ/2, ρ = 1/θ and the coefficients `names` are c·θᵏ
    (`lie._numerics.large_angle_scale`); ξ' = (v, e); one sincos for all coefficients."""
    omega = xi[..., 3:]
    x, y, z = omega[..., 0], omega[..., 1], omega[..., 2]
    t2 = x * x + y * y + z * z
    e, half, rho, _ = nm.large_angle_scale(omega, t2)
    powers = tuple(_POWERS[n] for n in names)
    c = nm.coefficients(t2, *names, scale=(half, rho, powers))
    ex, ey, ez = e[..., 0], e[..., 1], e[..., 2]
    scaled = jnp.concatenate([xi[..., :3], e], axis=-1)
    return scaled, half, rho, _skew(ex, ey, ez), _skew_squared(ex, ey, ez), tuple(c)


def _q_block(xi: Array, rho: Array, skew: _Block, skew2: _Block, c: tuple[Array, ...]) -> Array:
    """Q(v, ω) from ξ' = (v, e) and the scaled coefficients: (1 − cos θ)/θ² multiplies
    [v]× (no factor of ω) and (θ − sin θ)/θ³ the products vωᵀ + ωvᵀ (one), hence the
    factors ρ (1 exactly below θ = 1)."""
    c_cos, c_sin, alpha1, q3 = c
    return _matrix(_se3_q(xi, skew, skew2, c_cos * rho, c_sin * rho, alpha1, q3), xi)


@kernel
def _left(xi: Array) -> Array:
    """[[J_l(ω), Q(v, ω)], [0, J_l(ω)]]; finite for every finite ξ."""
    scaled, _, rho, skew, skew2, c = _rotation_parts(xi, *_Q_COEFFICIENTS)
    j = _matrix(_so3_block(c[0], skew, c[1], skew2), xi)
    return _blocks(j, _q_block(scaled, rho, skew, skew2, c), j)


@kernel
def _left_inverse(xi: Array) -> Array:
    """[[J_l⁻¹, −J_l⁻¹ Q J_l⁻¹], [0, J_l⁻¹]]; finite for every finite ξ but θ = 2πk."""
    scaled, half, rho, skew, skew2, c = _rotation_parts(
        xi, *_Q_COEFFICIENTS, "left_jacobian_inverse"
    )
    jinv = _matrix(_so3_block(-half, skew, c[4], skew2), xi)
    q = _q_block(scaled, rho, skew, skew2, c[:4])
    return _blocks(jinv, -arrays.matmul(arrays.matmul(jinv, q), jinv), jinv)


def se3_left_jacobian(xi: Any) -> Float[Array, "*batch 6 6"]:
    """Left Jacobian of SE(3): exp(ξ + δ) ≈ exp(J_l(ξ) δ) exp(ξ).

    J_l(ξ) = [[J_l(ω), Q(v, ω)], [0, J_l(ω)]] for ξ = (v, ω) (Barfoot's Q block, written
    in closed form).

    Arguments:
        xi: twists, shape (*batch, 6), translation part first.

    Returns:
        shape (*batch, 6, 6).
    """
    return _left(arrays.as_float_array(xi, "xi", (6,)))


def se3_right_jacobian(xi: Any) -> Float[Array, "*batch 6 6"]:
    """Right Jacobian of SE(3): exp(ξ + δ) ≈ exp(ξ) exp(J_r(ξ) δ); J_r(ξ) = J_l(−ξ).

    Arguments:
        xi: twists, shape (*batch, 6).

    Returns:
        shape (*batch, 6, 6).
    """
    return _left(-arrays.as_float_array(xi, "xi", (6,)))


def se3_left_jacobian_inverse(xi: Any) -> Float[Array, "*batch 6 6"]:
    """Inverse of the SE(3) left Jacobian: [[J⁻¹, −J⁻¹ Q J⁻¹], [0, J⁻¹]].

    Singular where J_l(ω) is (θ = 2πk, k ≥ 1).

    Arguments:
        xi: twists, shape (*batch, 6).

    Returns:
        shape (*batch, 6, 6).
    """
    return _left_inverse(arrays.as_float_array(xi, "xi", (6,)))


def se3_right_jacobian_inverse(xi: Any) -> Float[Array, "*batch 6 6"]:
    """Inverse of the SE(3) right Jacobian, J_r⁻¹(ξ) = J_l⁻¹(−ξ).

    With ξ = log(T) this is the Jacobian of the log under right perturbations,
    ∂ log(T exp(δ))/∂δ at δ = 0 (jaxlie's ``SE3.jlog``).

    Arguments:
        xi: twists, shape (*batch, 6).

    Returns:
        shape (*batch, 6, 6).
    """
    return _left_inverse(-arrays.as_float_array(xi, "xi", (6,)))


def _refuse_bad_last_row(m: np.ndarray) -> None:
    """ValueError naming the first matrix (*batch, 4, 4) whose last row is not (0, 0, 0, 1)."""
    row = m[..., 3, :].reshape(-1, 4).astype(np.float64)
    tol = nm.tolerance(m.dtype, "rotation_matrix")
    bad = ~np.all(np.abs(row - np.array([0.0, 0.0, 0.0, 1.0])) <= tol, axis=-1)
    first = arrays.first_true(bad, m.shape[:-2])
    if first is not None:
        i, where = first
        raise ValueError(
            f"`matrix` at index {where} is not a rigid motion: its last row is "
            f"{row[i].tolist()}, not [0, 0, 0, 1]"
        )


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
