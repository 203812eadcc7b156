"""One registry of spline kinds, shared by the contract tests (every kind) and the
kind-specific references. Each kind is built by `build(times, keys, **options)` from key
times (N,) or (*batch, N) and keys (*batch, N); the approximating B-spline takes the keys
as control points with t0 = times[0] and dt = (times[-1] − times[0])/(N − 3), so every
kind has the time range [times[0], times[-1]].
"""

import numpy as np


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
    return times, lie.SO3(wxyz=jnp.asarray(q, dtype))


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
