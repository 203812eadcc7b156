"""Test helpers shared by every module: dtypes, tolerances, finite differences, the
awkward points, and numpy quaternion references.

Plain numpy (float64) and scipy, so the references are independent of the code under test.
"""

import os
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

# The external test data (the TUM RGB-D fr2/desk ground truth and ORB-SLAM estimate from
# evo's test data, and the phone recording `phone_gyro/`): the folder named by the
# LIETRAJ_DATA environment variable, else the data folder of the development checkout.
# Tests that need a file skip with a reason where it is absent.
DATA = Path(
    os.environ.get("LIETRAJ_DATA") or Path(__file__).resolve().parents[2] / "shared" / "data"
)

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


def load_evaluate_example():
    """examples/evaluate.py as a module (examples/ on sys.path for its `_common`)."""
    import importlib.util
    import sys
    from pathlib import Path

    examples = Path(__file__).resolve().parents[1] / "examples"
    if str(examples) not in sys.path:
        sys.path.insert(0, str(examples))
    spec = importlib.util.spec_from_file_location("evaluate", examples / "evaluate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
