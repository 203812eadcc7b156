"""The shared test harness: dtypes, tolerances, awkward points, group specs and references.

Everything here is plain numpy (float64) or thin wrappers around public lie names, so the
references are independent of the code under test: the matrix exponential (scipy), the
power series of the Jacobians in ad_ξ, finite differences.
"""

import dataclasses

import jax.numpy as jnp
import numpy as np
import scipy.linalg
from scipy.spatial.transform import Rotation

import lie

BATCH_SHAPES = [(), (1,), (3, 1, 2)]
DTYPES = [np.float32, np.float64]
# Tolerances for comparisons against an independent float64 reference.
TOL = {np.float32: 1e-5, np.float64: 1e-12}


def numerical_jacobian(f, x, eps=1e-6):
    """Central-difference Jacobian of f: R^n -> R^m at x (float64 numpy)."""
    x = np.asarray(x, np.float64)
    f0 = np.asarray(f(x))
    jac = np.zeros((*f0.shape, x.size))
    for i in range(x.size):
        dx = np.zeros_like(x)
        dx.flat[i] = eps
        jac[..., i] = (np.asarray(f(x + dx)) - np.asarray(f(x - dx))) / (2 * eps)
    return jac


def central_points(x, eps):
    """The 2n points x ± eps e_i of central differences for each row of x (N, n).

    Returns (N, n, 2, n): [k, i, 0] = x_k + eps e_i and [k, i, 1] = x_k − eps e_i, so one
    batched call evaluates every difference; see `central_differences`.
    """
    x = np.asarray(x, np.float64)
    step = eps * np.eye(x.shape[-1])
    return np.stack([x[:, None, :] + step, x[:, None, :] - step], axis=2)


def central_differences(values, eps):
    """Jacobians (N, *out, n) from f evaluated at `central_points`, shape (N, n, 2, *out)."""
    values = np.asarray(values, np.float64)
    d = (values[:, :, 0] - values[:, :, 1]) / (2 * eps)
    return np.moveaxis(d, 1, -1)


def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v)


AXES = [unit(a) for a in ([1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [-1, 2, 0.5])]


def awkward_rotvecs():
    """Rotation vectors at the awkward points: 0, 1e-8, π/2 (the half angle π/4 is a
    quadrant boundary of the CPU's sin/cos), π, π − 1e-6, θ > 2π."""
    out = [np.zeros(3)]
    for a in AXES:
        out += [1e-8 * a, 1e-4 * a, 0.5 * np.pi * a, np.pi * a, (np.pi - 1e-6) * a]
        out += [7.0 * a, (4 * np.pi + 0.3) * a]
    return np.stack(out)


def random_rotvecs(n, seed=0, scale=1.0):
    """n rotation vectors with uniform random axes and angles uniform in [0, π·scale)."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = rng.uniform(0, np.pi, size=(n, 1)) * scale
    return axis * angle


def awkward_quaternions():
    """Stored quaternions (wxyz, unit, NOT made canonical) at the awkward points.

    The identity (and its negative), exactly π about several axes (w = 0), π conjugated by
    random rotations (w = ±rounding), w = 1e-12, negative w, 1e-8 from the identity, and
    angles beyond 2π as exp would see them.
    """
    out = [[1.0, 0, 0, 0], [-1.0, 0, 0, 0]]
    out += [[0.0, *a] for a in AXES]  # exactly π
    conj = Rotation.random(4, random_state=11)
    pi_conj = (conj * Rotation.from_rotvec([np.pi, 0, 0]) * conj.inv()).as_quat()
    out += list(np.roll(pi_conj, 1, axis=-1))  # xyzw → wxyz
    out += [[1e-12, *a] for a in AXES[:3]]  # θ = π − 2e-12
    out += [[-1e-12, *a] for a in AXES[3:]]
    out += [
        [-0.5, 0.5, -0.5, 0.5],
        [-0.9, 0.1, 0.3, -0.2],
        [np.cos(5e-9), *(np.sin(5e-9) * AXES[4])],
    ]
    out += [[-np.cos(5e-9), *(np.sin(5e-9) * AXES[3])]]
    for theta in (7.0, 4 * np.pi + 0.3):  # cos(θ/2) < 0 for θ = 7
        out += [[np.cos(theta / 2), *(np.sin(theta / 2) * AXES[4])]]
    q = np.asarray(out, np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def canonical(q):
    """q with the sign that makes w ≥ 0 (numpy)."""
    q = np.asarray(q)
    return np.where(q[..., :1] < 0, -q, q)


def assert_same_quaternion(q, ref, atol, scalar=3):
    """q equals ref up to the sign ambiguity, allowed only where the scalar part ≈ 0.

    `scalar` is the index of the scalar component: 3 for scipy's xyzw, 0 for wxyz.
    """
    q, ref = np.asarray(q, np.float64), np.asarray(ref, np.float64)
    err = np.minimum(np.abs(q - ref).max(-1), np.abs(q + ref).max(-1))
    assert err.max() <= atol, err.max()
    ambiguous = np.abs(q - ref).max(-1) > atol
    assert np.all(np.abs(ref[ambiguous, scalar]) < 10 * atol), "sign differs away from w = 0"


# ---------------------------------------------------------------------------------------
# Groups: what the harness needs to know about each one, with numpy references.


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
        (``SO3(wxyz)``, ``SE3(SO3(wxyz), t)``: no normalisation)."""
        if not self.is_se3:
            return lie.SO3(params)
        return lie.SE3(lie.SO3(params[..., :4]), params[..., 4:])

    def element(self, wxyz, seed=0):
        """Elements wrapping the stored quaternions `wxyz` (N, 4) as they are, with random
        normal translations for SE3."""
        if not self.is_se3:
            return lie.SO3(wxyz)
        t = np.random.default_rng(seed).normal(size=(*np.shape(wxyz)[:-1], 3))
        return lie.SE3(lie.SO3(wxyz), jnp.asarray(t, jnp.asarray(wxyz).dtype))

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


# =======================================================================================
# smoothing: numpy / scipy references and samplers for the means and the smoother.
# Written with numpy and scipy only (no eager jax ops, which compile one by one).


def qmul_np(p, q):
    """Hamilton product of wxyz arrays (..., 4), numpy."""
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    w = pw * qw - np.sum(pv * qv, -1, keepdims=True)
    v = pw * qv + qw * pv + np.cross(pv, qv)
    return np.concatenate([w, v], -1)


def wxyz_of(rot):
    """wxyz (..., 4) of a scipy Rotation."""
    return np.roll(rot.as_quat(), 1, axis=-1)


def rotation_of(q):
    """scipy Rotation of wxyz quaternions (..., 4) (flattened to (n, 4))."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.roll(np.asarray(q, np.float64).reshape(-1, 4), -1, -1))


def tangent_perturb(q, eps):
    """q_k ⊗ exp(ε_k) in numpy: q (..., 4) wxyz, eps (..., 3)."""
    from scipy.spatial.transform import Rotation

    d = wxyz_of(Rotation.from_rotvec(np.reshape(eps, (-1, 3)))).reshape(np.shape(q))
    return qmul_np(q, d)


def sample_sets(seed, batch, spread):
    """wxyz (*batch, 4) float64: rotations about random centres (one per set, the last
    batch axis is the set), ω ~ N(0, spread²/3 I), so the RMS angle is `spread`."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    n_sets = int(np.prod(batch[:-1], dtype=int))
    centre = wxyz_of(Rotation.random(n_sets, random_state=seed)).reshape(*batch[:-1], 1, 4)
    omega = spread / np.sqrt(3.0) * rng.standard_normal((*batch, 3))
    return tangent_perturb(np.broadcast_to(centre, (*batch, 4)), omega)


def flip_signs(q, seed):
    """The same rotations (..., 4) with the sign of a random subset of quaternions flipped."""
    mask = np.random.default_rng(seed).random(np.shape(q)[:-1]) < 0.5
    return np.asarray(q) * np.where(mask, -1.0, 1.0)[..., None]


def angle_np(qa, qb):
    """θ(a, b) (...,) between wxyz arrays (broadcasting), numpy."""
    qa = np.asarray(qa, np.float64) * np.array([1.0, -1, -1, -1])
    rel = qmul_np(qa, np.asarray(qb, np.float64))
    return 2 * np.arctan2(np.linalg.norm(rel[..., 1:], axis=-1), np.abs(rel[..., 0]))


def chordal_np(q, w=None):
    """scipy's Rotation.mean (Markley), one set q (N, 4) wxyz -> (4,)."""
    w = np.ones(len(q)) if w is None else np.asarray(w, np.float64)
    return wxyz_of(rotation_of(q).mean(weights=w))


def barycentre_np(q, w=None):
    """The quaternion mean of a set with small spread: signs aligned to q[0]; (N, 4) -> (4,)."""
    w = np.ones(len(q)) if w is None else np.asarray(w, np.float64)
    q = np.asarray(q, np.float64)
    m = (w[:, None] * q * np.sign(q @ q[0])[:, None]).sum(0)
    return m / np.linalg.norm(m) * np.sign(m[0])


def irls_np(q, w=None, loss="l2", c=0.1, iters=2000):
    """Independent float64 reference of the geodesic mean (``loss="l2"``, Manton's
    iteration), the Huber mean (``"huber"``, threshold c) or the geodesic median (``"l1"``,
    Weiszfeld), by IRLS with scipy; one set q (N, 4) wxyz -> (4,)."""
    from scipy.spatial.transform import Rotation

    rots = rotation_of(q)
    w = np.ones(len(q)) if w is None else np.asarray(w, np.float64)
    m = rots.mean(weights=w)
    for _ in range(iters):
        om = (m.inv() * rots).as_rotvec()
        theta = np.maximum(np.linalg.norm(om, axis=1), 1e-12)
        psi = {"l2": np.ones_like(theta), "huber": np.minimum(1.0, c / theta), "l1": 1 / theta}
        u = w * psi[loss]
        step = om.T @ u / u.sum()
        m = m * Rotation.from_rotvec(step)
        if np.linalg.norm(step) < 1e-15:
            break
    q_out = wxyz_of(m)
    return q_out * np.sign(q_out[0])


def random_walk(seed, batch=(2,), t_len=40, step=0.08, noise=0.05):
    """(noisy, clean) wxyz (*batch, T, 4) float64: a random-walk rotation trajectory."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    q = wxyz_of(Rotation.random(int(np.prod(batch, dtype=int)), random_state=seed))
    q = np.broadcast_to(q.reshape(*batch, 1, 4), (*batch, t_len, 4)).copy()
    clean = tangent_perturb(q, np.cumsum(step * rng.standard_normal((*batch, t_len, 3)), axis=-2))
    return tangent_perturb(clean, noise * rng.standard_normal((*batch, t_len, 3))), clean


def window_loop(t_len, kernel, mode):
    """Per-window (indices, weights) of a sequence of length T, written out as a loop:
    the definition of the edge modes of `smoothing.smooth`."""
    h = len(kernel) // 2
    out = []
    for t in range(t_len):
        idx, w = [], []
        for j in range(-h, h + 1):
            s = t + j
            if mode == "nearest":
                s = min(max(s, 0), t_len - 1)
            elif mode == "wrap":
                s = s % t_len
            elif mode == "truncate" and not 0 <= s < t_len:
                continue
            elif mode == "shrink" and abs(j) > min(t, t_len - 1 - t):
                continue
            idx.append(s)
            w.append(kernel[j + h])
        out.append((np.array(idx), np.array(w, np.float64)))
    return out


# ---------------------------------------------------------------------------------------
# splines: one registry of spline kinds, shared by the contract tests (every kind) and the
# kind-specific references. Each kind is built by `build(times, keys, **options)` from key
# times (N,) or (*batch, N) and keys (*batch, N); the approximating B-spline takes the keys
# as control points with t0 = times[0] and dt = (times[-1] − times[0])/(N − 3), so every
# kind has the time range [times[0], times[-1]].


class SplineKind:
    """A spline kind under test.

    Attributes:
        name: the test id.
        build: (times, keys, **options) → spline.
        interpolating: passes through its keys at the key times.
        continuity: 0 (ω may jump at the knots), 1 (ω continuous) or 2 (ω̇ continuous).
        acceleration_continuous: whether ω̇ is continuous at the knots (default:
            continuity ≥ 2; piecewise slerp has ω̇ = 0 everywhere although ω jumps).
        uniform_times: the kind needs uniformly spaced key times.
        float32_tol: agreement of float32 with float64 values (rad); the unstable
            recursion amplifies rounding by ≈3.7 per key.
        variant_of: the kind whose evaluation kernel this one shares (only the
            construction differs), or None; checks of the kernel alone skip variants.
        cheap_build: the same kind with options whose construction compiles faster (for
            the gradient checks, which compile construction and evaluation together).
    """

    def __init__(
        self,
        name,
        build,
        interpolating=True,
        continuity=2,
        uniform_times=False,
        float32_tol=1e-5,
        variant_of=None,
        cheap_build=None,
        acceleration_continuous=None,
    ):
        self.name = name
        self.build = build
        self.variant_of = variant_of
        self.cheap_build = build if cheap_build is None else cheap_build
        self.interpolating = interpolating
        self.continuity = continuity
        if acceleration_continuous is None:
            acceleration_continuous = continuity >= 2
        self.acceleration_continuous = acceleration_continuous
        self.uniform_times = uniform_times
        self.float32_tol = float32_tol

    def __repr__(self):
        return self.name


def _bspline(times, keys, **options):
    import jax.numpy as jnp

    import lie
    import splines

    n = keys.batch_shape[-1]
    t = np.asarray(times) if lie.checks.is_concrete(times) else jnp.asarray(times)
    return splines.CumulativeBSpline(keys, t[..., 0], (t[..., -1] - t[..., 0]) / (n - 3), **options)


def _recursive(times, keys, **options):
    import splines

    # Started from the natural global spline's state at times[0] (ω₀ and ω̇₀ = 0), the
    # recursion reproduces it on a few keys (until the 3.7ⁿ growth amplifies rounding).
    w0 = splines.ParkRavani(times, keys).knot_velocities[..., 0, :]
    return splines.ParkRavani(times, keys, method="recursive", initial_velocity=w0, **options)


def _spline_kinds():
    import splines

    def end_rates(times, keys):
        # scipy RotationSpline's clamped ends: the secant rates of the end segments.
        import jax.numpy as jnp

        from lie import quaternion

        q = keys.wxyz
        t = jnp.asarray(times)
        h0 = jnp.broadcast_to(t[..., 1] - t[..., 0], q.shape[:-2])[..., None]
        h1 = jnp.broadcast_to(t[..., -1] - t[..., -2], q.shape[:-2])[..., None]
        r0 = quaternion.log_relative(q[..., 0, :], q[..., 1, :]) / h0
        r1 = quaternion.log_relative(q[..., -2, :], q[..., -1, :]) / h1
        return r0, r1

    return [
        SplineKind("squad", splines.Squad, continuity=1),
        SplineKind("bezier", splines.BezierSpline, continuity=0),
        SplineKind("slerp", splines.Slerp, continuity=0, acceleration_continuous=True),
        SplineKind("park_ravani", splines.ParkRavani),
        SplineKind(
            "park_ravani_clamped",
            lambda t, k, **o: splines.ParkRavani(t, k, end_velocities=end_rates(t, k), **o),
            variant_of="park_ravani",
        ),
        SplineKind(
            "park_ravani_recursive",
            _recursive,
            float32_tol=1e-2,
            variant_of="park_ravani",
            cheap_build=lambda t, k, **o: splines.ParkRavani(t, k, method="recursive", **o),
        ),
        SplineKind("bspline", _bspline, interpolating=False, uniform_times=True),
    ]


SPLINE_KINDS = _spline_kinds()


def spline_keys(n=7, batch=(), dtype=np.float64, seed=0, uniform=False):
    """Key times (*batch, n) (uniform: 0.9 apart) and SO3 keys (*batch, n) with random
    quaternion signs (q and −q are the same key)."""
    import jax.numpy as jnp

    import lie

    rng = np.random.default_rng(seed)
    steps = np.full((*batch, n), 0.9) if uniform else rng.uniform(0.4, 1.6, (*batch, n))
    times = np.cumsum(steps, axis=-1) - 0.7
    rotvecs = np.cumsum(rng.normal(size=(*batch, n, 3)) * 0.6, axis=-2)
    q = np.asarray(lie.SO3.exp(jnp.asarray(rotvecs)).wxyz)
    q = q * rng.choice([-1.0, 1.0], size=(*batch, n, 1))
    return times, lie.SO3(jnp.asarray(q, dtype))


def qdist(p, q):
    """Rotation angle between unit quaternions (numpy float64, sign-invariant, broadcasts)."""
    p, q = np.asarray(p, np.float64), np.asarray(q, np.float64)
    sign = np.where(np.sum(p * q, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    # The chord between sign-aligned unit quaternions is 2 sin(θ/4): exact for small θ.
    chord = np.linalg.norm(p * sign - q, axis=-1)
    return 4.0 * np.arcsin(np.clip(chord / 2.0, 0.0, 1.0))


def body_rate_np(q, qdot):
    """ω = 2 vec(q* q̇) (numpy), the body rate of a quaternion curve."""
    q, qdot = np.asarray(q, np.float64), np.asarray(qdot, np.float64)
    w, v = q[..., :1], q[..., 1:]
    wd, vd = qdot[..., :1], qdot[..., 1:]
    return 2.0 * (w * vd - wd * v - np.cross(v, vd))


def relative_rotvec_np(p, q):
    """log(p⁻¹q) of unit quaternions (numpy float64, scipy's Rotation)."""
    from scipy.spatial.transform import Rotation

    p = Rotation.from_quat(np.roll(np.asarray(p, np.float64).reshape(-1, 4), -1, axis=-1))
    q = Rotation.from_quat(np.roll(np.asarray(q, np.float64).reshape(-1, 4), -1, axis=-1))
    return (p.inv() * q).as_rotvec()


def _spline_programs():
    import jax
    import jax.numpy as jnp

    @jax.jit
    def everything(spline, t):
        """Rotation (with q̇ from a jvp of `evaluate`) and the analytic ω and ω̇."""

        def wxyz(tt):
            return spline.evaluate(tt).wxyz

        q, qd = jax.jvp(wxyz, (t,), (jnp.ones_like(t),))
        return q, qd, spline.angular_velocity(t), spline.angular_acceleration(t)

    @jax.jit
    def values(spline, t):
        """Rotation, ω and ω̇."""
        return spline.evaluate(t).wxyz, spline.angular_velocity(t), spline.angular_acceleration(t)

    return everything, values


# Jitted once for the whole suite (the spline is a pytree argument): one compiled program
# per spline kind, dtype and shape of t.
spline_everything, spline_values = _spline_programs()

# The number of times every float64 `spline_everything_at` call evaluates (padded): one
# compiled program per spline kind, shared by the contract and the kind-specific tests.
SPLINE_TIMES = 64


def spline_everything_at(spline, t):
    """[q, q̇, ω, ω̇] (numpy) of `spline_everything` at times t (T,) with T ≤ `SPLINE_TIMES`,
    evaluated at t padded with t[0] to `SPLINE_TIMES` times and cut back to T."""
    t = np.asarray(t, np.float64)
    if len(t) > SPLINE_TIMES:
        raise ValueError(f"at most {SPLINE_TIMES} times, got {len(t)}")
    padded = np.concatenate([t, np.full(SPLINE_TIMES - len(t), t[0])])
    return [np.asarray(x)[: len(t)] for x in spline_everything(spline, padded)]
