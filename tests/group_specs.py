"""What the group tests need to know about each group, with independent numpy references:
the matrix exponential (scipy), the power series of the Jacobians in ad_ξ.
"""

import dataclasses

import jax.numpy as jnp
import numpy as np
import scipy.linalg

import lie


def hat3(w):
    """[ω]× of (..., 3) float64 arrays (numpy)."""
    w = np.asarray(w, np.float64)
    o = np.zeros(w.shape[:-1])
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    return np.stack([o, -z, y, z, o, -x, -y, x, o], axis=-1).reshape((*w.shape[:-1], 3, 3))


@dataclasses.dataclass(frozen=True)
class GroupSpec:
    """A group under test and its independent (numpy) references."""

    group: type
    left_jacobian: object
    right_jacobian: object
    left_jacobian_inverse: object
    right_jacobian_inverse: object

    @property
    def name(self):
        return self.group.__name__

    @property
    def dim(self):
        return self.group.tangent_dim

    @property
    def is_se3(self):
        return self.group is lie.SE3

    def tangents(self, omega, seed=0, scale=1.0):
        """Tangent vectors with rotation part `omega` (N, 3): ω itself, or (v, ω) with a
        random translation part of size `scale`."""
        omega = np.asarray(omega, np.float64)
        if not self.is_se3:
            return omega
        v = scale * np.random.default_rng(seed).normal(size=omega.shape)
        return np.concatenate([v, omega], axis=-1)

    def rotation_angle(self, xi):
        return np.linalg.norm(np.asarray(xi)[..., -3:], axis=-1)

    def from_parameters(self, params):
        """The element with these parameters (wxyz, or wxyz and xyz), wrapped as they are
        (``SO3(wxyz=wxyz)``, ``SE3(SO3(wxyz=wxyz), t)``: no normalisation)."""
        if not self.is_se3:
            return lie.SO3(wxyz=params)
        return lie.SE3(lie.SO3(wxyz=params[..., :4]), params[..., 4:])

    def element(self, wxyz, seed=0):
        """Elements wrapping the stored quaternions `wxyz` (N, 4) as they are, with random
        normal translations for SE3."""
        if not self.is_se3:
            return lie.SO3(wxyz=wxyz)
        t = np.random.default_rng(seed).normal(size=(*np.shape(wxyz)[:-1], 3))
        return lie.SE3(lie.SO3(wxyz=wxyz), jnp.asarray(t, jnp.asarray(wxyz).dtype))

    def hat(self, xi):
        """The Lie algebra matrix of tangents (..., d): [ω]× (3×3) or [[[ω]×, v], [0, 0]]."""
        xi = np.asarray(xi, np.float64)
        if not self.is_se3:
            return hat3(xi)
        m = np.zeros((*xi.shape[:-1], 4, 4))
        m[..., :3, :3] = hat3(xi[..., 3:])
        m[..., :3, 3] = xi[..., :3]
        return m

    def ad(self, xi):
        """ad_ξ (..., d, d): [ω]× or [[[ω]×, [v]×], [0, [ω]×]] for ξ = (v, ω)."""
        xi = np.asarray(xi, np.float64)
        if not self.is_se3:
            return hat3(xi)
        w, v = hat3(xi[..., 3:]), hat3(xi[..., :3])
        top = np.concatenate([w, v], axis=-1)
        bottom = np.concatenate([np.zeros_like(w), w], axis=-1)
        return np.concatenate([top, bottom], axis=-2)

    def exp_matrix(self, xi):
        """exp of the Lie algebra matrix, by scipy's matrix exponential (N, m, m)."""
        return np.stack([scipy.linalg.expm(m) for m in self.hat(np.reshape(xi, (-1, self.dim)))])

    def left_jacobian_series(self, xi, terms=60):
        """J_l(ξ) = Σ_k ad_ξᵏ/(k+1)! (float64 numpy; accurate for |ξ| up to a few π)."""
        ad = self.ad(xi)
        out = np.zeros_like(ad)
        term = np.broadcast_to(np.eye(self.dim), ad.shape).copy()
        for k in range(terms):
            out += term
            term = term @ ad / (k + 2)
        return out


SO3_SPEC = GroupSpec(
    lie.SO3,
    lie.so3_left_jacobian,
    lie.so3_right_jacobian,
    lie.so3_left_jacobian_inverse,
    lie.so3_right_jacobian_inverse,
)
SE3_SPEC = GroupSpec(
    lie.SE3,
    lie.se3_left_jacobian,
    lie.se3_right_jacobian,
    lie.se3_left_jacobian_inverse,
    lie.se3_right_jacobian_inverse,
)
GROUPS = [SO3_SPEC, SE3_SPEC]
