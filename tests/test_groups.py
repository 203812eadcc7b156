"""One harness for every group (jaxlie's general_group_test, Sophus's and manif's awkward
points): SO3 and SE3 × batch shapes (), (1,), (3, 1, 2) × float32 / float64.

Each check compiles one program per (group, shape, dtype) and reuses it across hypothesis
examples; the references are numpy: matrix products, scipy's matrix exponential, the
power series of the Jacobians in ad_ξ and central differences.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import jaxlie
import numpy as np
import pytest
from common import (
    AXES,
    BATCH_SHAPES,
    DTYPES,
    TOL,
    awkward_quaternions,
    awkward_rotvecs,
    canonical,
    central_differences,
    central_points,
    random_rotvecs,
)
from group_specs import GROUPS
from scipy.spatial.transform import Rotation

import lie

# Every test here runs on one xdist worker: eager dispatch compiles each primitive once per
# process, and the tangent suite is shared by several tests.
pytestmark = pytest.mark.xdist_group("groups")

with_groups = pytest.mark.parametrize("spec", GROUPS, ids=lambda s: s.name)
with_shapes = pytest.mark.parametrize("shape", BATCH_SHAPES, ids=str)
with_dtypes = pytest.mark.parametrize("dtype", DTYPES, ids=lambda d: d.__name__)


def _quaternion(params):
    return np.asarray(params)[..., :4]


def _assert_unit_canonical(params, dtype, what):
    q = _quaternion(params).astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=4 * TOL[dtype], err_msg=what)
    assert np.all(q[..., 0] >= 0), f"{what}: w < 0"


# ---------------------------------------------------------------------------------------
# Axioms and identities on random batches of every shape (one compile per case).


def _clip_angle(xi, max_angle):
    """Scales tangents so that their rotation angle is at most `max_angle`."""
    theta = jnp.sqrt(jnp.sum(xi[..., -3:] ** 2, axis=-1, keepdims=True))
    return xi * jnp.minimum(1.0, max_angle / jnp.maximum(theta, 1e-30))


def _per_element(group, g, h, x, t):
    """The group's maps on (g, h, points x, tangents t), for batched/vmapped/jitted runs."""
    return {
        "compose": (g @ h).parameters(),
        "inverse": g.inverse().parameters(),
        "log": g.log(),
        "apply": g.apply(x),
        "matrix": g.as_matrix(),
        "adjoint": g.adjoint(),
        "exp": group.exp(t).parameters(),
    }


def _axioms(key, group, shape, dtype):
    """Every identity on random batches of `shape`, run eagerly: op-by-op dispatch shares
    each primitive's compilation across shapes, groups and tests (one jitted program per
    case would compile ~10× longer)."""
    ks = jax.random.split(key, 7)
    a, b, c = (group.sample_uniform(k, shape, dtype=dtype) for k in ks[:3])
    d = group.sample_uniform(ks[3], shape[-1:], dtype=dtype)  # broadcasts against `shape`
    p = jax.random.normal(ks[4], (*shape, 3), dtype)
    p0 = jax.random.normal(ks[5], (3,), dtype)
    delta = _clip_angle(jax.random.normal(ks[6], (*shape, group.tangent_dim), dtype), 2.5)
    e = group.identity(shape, dtype)
    ad = a.adjoint()
    ad_delta = jnp.einsum("...ij,...j->...i", ad, delta)

    batched = _per_element(group, a, b, p, delta)
    # vmap over the first batch axis (the same array shapes, so eager dispatch reuses the
    # compiled primitives); an unbatched element has no axis to map over.
    vmapped = jax.vmap(functools.partial(_per_element, group))(a, b, p, delta) if shape else batched
    return {
        "A": a.parameters(),
        "B": b.parameters(),
        "D": d.parameters(),
        "Ma": a.as_matrix(),
        "Mb": b.as_matrix(),
        "Mc": c.as_matrix(),
        "Md": d.as_matrix(),
        "p": p,
        "p0": p0,
        "delta": delta,
        "ad": ad,
        "batched": batched,
        "vmapped": vmapped,
        "ae": (a @ e).parameters(),
        "ea": (e @ a).parameters(),
        "e_log": e.log(),
        "e_matrix": e.as_matrix(),
        "e_apply": e.apply(p),
        "a_ainv": (a @ a.inverse()).as_matrix(),
        "ainv_a": (a.inverse() @ a).as_matrix(),
        "ainv_inv": a.inverse().inverse().parameters(),
        "ab_inv": (a @ b).inverse().as_matrix(),
        "binv_ainv": (b.inverse() @ a.inverse()).as_matrix(),
        "ab": (a @ b).parameters(),
        "ab_matrix": (a @ b).as_matrix(),
        "ab_c": ((a @ b) @ c).as_matrix(),
        "a_bc": (a @ (b @ c)).as_matrix(),
        "compose_method": a.compose(b).parameters(),
        "ad_matrix": (a @ d).as_matrix(),
        "da_matrix": (d @ a).as_matrix(),
        "ainv_matrix": a.inverse().as_matrix(),
        "apply": a.apply(p),
        "apply_one_point": a.apply(p0),
        "apply_broadcast": d.apply(p),
        "exp_log": group.exp(a.log()).as_matrix(),
        "log": a.log(),
        "exp_delta": group.exp(delta).parameters(),
        "log_exp": group.exp(delta).log(),
        "from_matrix": group.from_matrix(a.as_matrix()).parameters(),
        "conjugated_exp": (a @ group.exp(delta) @ a.inverse()).as_matrix(),
        "exp_ad": group.exp(ad_delta).as_matrix(),
        "rplus_rminus": lie.rplus(b, lie.rminus(a, b)).as_matrix(),
        "rminus_rplus": lie.rminus(lie.rplus(a, delta), a),
        "rminus_self": lie.rminus(a, a),
        "rplus": lie.rplus(a, delta).as_matrix(),
        "rplus_broadcast": lie.rplus(d, delta).as_matrix(),
        "from_parts": type(a).from_parts(*a.parts()).parameters(),
        "broadcast_to": d.broadcast_to(shape).parameters(),
        "normalize": a.normalize().parameters(),
    }


def _homogeneous_apply(m, p):
    """Applies (…, m, m) matrices to points (…, 3) as numpy (3×3: R p; 4×4: R p + t)."""
    rp = np.einsum("...ij,...j->...i", m[..., :3, :3], p)
    return rp + m[..., :3, 3] if m.shape[-1] == 4 else rp


class _Axioms:
    """The outputs of `_axioms` for one case, as numpy arrays, and what the checks share."""

    def __init__(self, spec, shape, dtype, seed):
        self.spec, self.shape, self.dtype = spec, shape, dtype
        key = jax.random.PRNGKey(seed)
        self.out = jax.tree.map(np.asarray, _axioms(key, spec.group, shape, dtype))
        self.tol = {np.float32: 2e-5, np.float64: 1e-12}[dtype]
        m = spec.group.matrix_dim
        self.eye = np.broadcast_to(np.eye(m), (*shape, m, m))
        self.f = {
            k: np.asarray(v, np.float64) for k, v in self.out.items() if not isinstance(v, dict)
        }

    def close(self, got, want, what, factor=1.0):
        np.testing.assert_allclose(got, want, atol=factor * self.tol, rtol=0, err_msg=what)


@functools.cache
def _case(spec, shape, dtype, seed):
    """Computed once per case and shared by the axiom tests below (one test per axiom)."""
    return _Axioms(spec, shape, dtype, seed)


# Two explicit PRNG seeds per case.
with_cases = pytest.mark.parametrize("seed", [0, 1])
axiom_case = [with_groups, with_shapes, with_dtypes, with_cases]


def _axiom_test(fn):
    for mark in reversed(axiom_case):
        fn = mark(fn)
    return fn


@_axiom_test
def test_maps_keep_the_dtype_and_batch_shape(spec, shape, dtype, seed):
    c = _case(spec, shape, dtype, seed)
    for k, v in c.out.items():
        if not isinstance(v, dict):
            assert v.dtype == dtype, k
            assert v.shape[: len(shape)] == shape or k in ("D", "Md", "p0"), k
    assert c.out["A"].shape == (*shape, spec.group.parameter_dim)
    assert c.out["log"].shape == (*shape, spec.dim)
    assert c.out["ad"].shape == (*shape, spec.dim, spec.dim)


@_axiom_test
def test_identity_is_neutral(spec, shape, dtype, seed):
    c = _case(spec, shape, dtype, seed)
    c.close(c.f["ae"], c.f["A"], "a e = a")
    c.close(c.f["ea"], c.f["A"], "e a = a")
    np.testing.assert_array_equal(c.out["e_log"], 0.0)
    np.testing.assert_array_equal(c.out["e_matrix"], c.eye)
    np.testing.assert_array_equal(c.out["e_apply"], c.out["p"])


@_axiom_test
def test_inverse_inverts(spec, shape, dtype, seed):
    c = _case(spec, shape, dtype, seed)
    c.close(c.f["a_ainv"], c.eye, "a a⁻¹ = e")
    c.close(c.f["ainv_a"], c.eye, "a⁻¹ a = e")
    c.close(c.f["ainv_inv"], c.f["A"], "(a⁻¹)⁻¹ = a")
    c.close(c.f["ab_inv"], c.f["binv_ainv"], "(ab)⁻¹ = b⁻¹a⁻¹")
    c.close(c.f["ainv_matrix"], np.linalg.inv(c.f["Ma"]), "M(a⁻¹) = M(a)⁻¹", 4)


@_axiom_test
def test_composition_is_associative_and_matches_matrices(spec, shape, dtype, seed):
    c = _case(spec, shape, dtype, seed)
    Ma, Mb, Mc, Md = c.f["Ma"], c.f["Mb"], c.f["Mc"], c.f["Md"]
    c.close(c.f["ab_c"], c.f["a_bc"], "(ab)c = a(bc)", 4)
    c.close(c.f["ab_matrix"], Ma @ Mb, "M(ab) = M(a) M(b)")
    c.close(c.f["ab_c"], Ma @ Mb @ Mc, "M(abc)", 4)
    c.close(c.f["ad_matrix"], Ma @ Md, "broadcast a d")
    c.close(c.f["da_matrix"], Md @ Ma, "broadcast d a")
    np.testing.assert_array_equal(c.out["compose_method"], c.out["ab"])


@_axiom_test
def test_apply_is_the_matrix_action(spec, shape, dtype, seed):
    c = _case(spec, shape, dtype, seed)
    c.close(c.f["apply"], _homogeneous_apply(c.f["Ma"], c.f["p"]), "apply = matrix")
    c.close(c.f["apply_one_point"], _homogeneous_apply(c.f["Ma"], c.f["p0"]), "apply one point")
    c.close(c.f["apply_broadcast"], _homogeneous_apply(c.f["Md"], c.f["p"]), "apply broadcast")


@_axiom_test
def test_exp_and_log_invert_each_other(spec, shape, dtype, seed):
    c = _case(spec, shape, dtype, seed)
    c.close(c.f["exp_log"], c.f["Ma"], "exp(log a) = a", 4)
    c.close(c.f["log_exp"], c.f["delta"], "log(exp δ) = δ", 4)
    assert np.all(np.linalg.norm(c.f["log"][..., -3:], axis=-1) <= np.pi + 4 * c.tol)
    c.close(c.f["from_matrix"], c.f["A"], "from_matrix(M(a)) = a", 4)
    c.close(c.f["normalize"], c.f["A"], "normalize(a) = a")


@_axiom_test
def test_adjoint_moves_a_perturbation_across(spec, shape, dtype, seed):
    # a exp(δ) a⁻¹ = exp(Ad_a δ) and M(a) δ^ M(a)⁻¹ = (Ad_a δ)^
    c = _case(spec, shape, dtype, seed)
    Ma = c.f["Ma"]
    c.close(c.f["conjugated_exp"], c.f["exp_ad"], "a exp(δ) a⁻¹ = exp(Ad δ)", 4)
    ad_delta = np.einsum("...ij,...j->...i", c.f["ad"], c.f["delta"])
    c.close(Ma @ spec.hat(c.f["delta"]) @ np.linalg.inv(Ma), spec.hat(ad_delta), "Ad hat", 4)


@_axiom_test
def test_retractions_invert_each_other(spec, shape, dtype, seed):
    c = _case(spec, shape, dtype, seed)
    Ma, Md = c.f["Ma"], c.f["Md"]
    expd = spec.exp_matrix(c.f["delta"]).reshape(Ma.shape)
    c.close(c.f["rplus_rminus"], Ma, "b ⊕ (a ⊖ b) = a", 4)
    c.close(c.f["rminus_rplus"], c.f["delta"], "(a ⊕ δ) ⊖ a = δ", 4)
    c.close(c.f["rminus_self"], 0.0, "a ⊖ a = 0")
    c.close(c.f["rplus"], Ma @ expd, "a ⊕ δ", 4)
    c.close(c.f["rplus_broadcast"], Md @ expd, "d ⊕ δ", 4)


@_axiom_test
def test_parts_and_broadcast_to_round_trip(spec, shape, dtype, seed):
    c = _case(spec, shape, dtype, seed)
    np.testing.assert_array_equal(c.out["from_parts"], c.out["A"])
    np.testing.assert_array_equal(
        c.out["broadcast_to"], np.broadcast_to(c.out["D"], c.out["A"].shape)
    )


@_axiom_test
def test_every_map_returns_unit_quaternions_with_w_nonnegative(spec, shape, dtype, seed):
    c = _case(spec, shape, dtype, seed)
    for k in ("A", "B", "ab", "exp_delta", "from_matrix", "normalize", "ainv_inv"):
        _assert_unit_canonical(c.out[k], dtype, k)


@_axiom_test
def test_vmap_agrees_with_the_batched_maps(spec, shape, dtype, seed):
    c = _case(spec, shape, dtype, seed)
    for k, v in c.out["batched"].items():
        np.testing.assert_allclose(c.out["vmapped"][k], v, atol=c.tol, rtol=0, err_msg=f"vmap {k}")


# ---------------------------------------------------------------------------------------
# Awkward elements: stored quaternions at π (also conjugated), w = ±1e-12, negative w,
# ±identity, 1e-8 from the identity, θ > 2π.


@functools.partial(jax.jit, static_argnames="spec")
def _element_maps(g, g_negated, p, xi, spec):
    group = spec.group
    log = g.log()
    return {
        "matrix": g.as_matrix(),
        "log": log,
        "log_negated": g_negated.log(),
        "exp_log": group.exp(log).as_matrix(),
        "exp_log_params": group.exp(log).parameters(),
        "inverse": g.inverse().as_matrix(),
        "g_ginv": (g @ g.inverse()).as_matrix(),
        "g_g": (g @ g).as_matrix(),
        "from_matrix": group.from_matrix(g.as_matrix()).parameters(),
        "normalize": g.normalize().parameters(),
        "apply": g.apply(p),
        "ad_xi": jnp.einsum("...ij,...j->...i", g.adjoint(), xi),
        "grad_log": jax.vmap(jax.jacrev(lambda q: spec.from_parameters(q).log()))(g.parameters()),
    }


@with_groups
@with_dtypes
def test_awkward_elements(spec, dtype):
    q = awkward_quaternions()
    n = len(q)
    g = spec.element(jnp.asarray(q, dtype))
    g_negated = spec.from_parameters(g.parameters().at[..., :4].multiply(-1))
    rng = np.random.default_rng(3)
    p, xi = rng.normal(size=(n, 3)), rng.normal(size=(n, spec.dim))
    out = _element_maps(g, g_negated, jnp.asarray(p, dtype), jnp.asarray(xi, dtype), spec)
    out = {k: np.asarray(v, np.float64) for k, v in out.items()}
    tol = 4 * TOL[dtype]
    ref = Rotation.from_quat(np.roll(q, -1, axis=-1))
    m = out["matrix"]
    np.testing.assert_allclose(m[..., :3, :3], ref.as_matrix(), atol=tol)
    np.testing.assert_allclose(out["exp_log"], m, atol=tol, err_msg="exp(log g) = g")
    np.testing.assert_allclose(out["inverse"], np.linalg.inv(m), atol=tol)
    eye = np.broadcast_to(np.eye(m.shape[-1]), m.shape)
    np.testing.assert_allclose(out["g_ginv"], eye, atol=tol)
    np.testing.assert_allclose(out["g_g"], m @ m, atol=tol)
    np.testing.assert_allclose(out["apply"], _homogeneous_apply(m, p), atol=tol)
    # log: the angle is in [0, π] and agrees with scipy's; q and −q have the same log
    theta = np.linalg.norm(out["log"][..., -3:], axis=-1)
    np.testing.assert_allclose(theta, ref.magnitude(), atol=tol)
    assert np.all(theta <= np.pi + tol)
    inside = theta < np.pi - 1e-3  # at π both ±axis are logarithms
    np.testing.assert_allclose(out["log_negated"][inside], out["log"][inside], atol=tol)
    np.testing.assert_allclose(
        np.abs(out["log_negated"][..., -3:]), np.abs(out["log"][..., -3:]), atol=tol
    )
    # canonical outputs; normalize keeps the rotation and makes w ≥ 0
    for k in ("exp_log_params", "from_matrix", "normalize"):
        _assert_unit_canonical(out[k], dtype, k)
    params = np.asarray(g.parameters(), np.float64)
    np.testing.assert_allclose(out["normalize"][..., :4], canonical(params[..., :4]), atol=tol)
    got = Rotation.from_quat(np.roll(out["from_matrix"][..., :4], -1, axis=-1)).as_matrix()
    np.testing.assert_allclose(got, ref.as_matrix(), atol=tol)
    # the log's derivative w.r.t. the parameters is finite everywhere, also at π
    assert np.all(np.isfinite(out["grad_log"]))
    # Ad_g from the defining identity M ξ^ M⁻¹ = (Ad_g ξ)^
    lhs = m @ spec.hat(xi) @ np.linalg.inv(m)
    np.testing.assert_allclose(lhs, spec.hat(out["ad_xi"]), atol=10 * tol)


# ---------------------------------------------------------------------------------------
# Awkward tangents: exp/log values and the Jacobians four ways (jacfwd vs jacrev vs central
# differences; analytic vs autodiff; on-manifold differences; exact at 0 and finite at π).


def _tangent_points(spec):
    """ξ = 0 exactly, the awkward rotation vectors (with translations for SE3), and random
    tangents with angles up to 3π."""
    awkward = spec.tangents(awkward_rotvecs(), seed=1)
    rand = spec.tangents(random_rotvecs(40, seed=2, scale=3.0), seed=3)
    return np.concatenate([np.zeros((1, spec.dim)), awkward, rand])


def _tangent_maps(spec, full, x):
    """Everything about exp at one tangent x (d,), vmapped by `_tangent_suite`.

    With `full` False (float32) the reverse-mode Jacobians of exp's parameters and matrix,
    the autodiff definition of J_r and the derivatives of J_l and J_l⁻¹ are left out (the
    float64 run checks them; compiling the suite is the largest cost of this file)."""
    group = spec.group
    zero = jnp.zeros_like(x)
    g = group.exp(x)

    def params(y):
        return group.exp(y).parameters()

    def log_exp(y):
        return group.exp(y).log()

    def matrix(y):
        return group.exp(y).as_matrix()

    out = {"params": params(x), "log_exp": log_exp(x), "matrix": matrix(x)}
    for name, f in (("params", params), ("log_exp", log_exp), ("matrix", matrix)):
        out[f"{name}_fwd"] = jax.jacfwd(f)(x)
        if full or name == "log_exp":
            out[f"{name}_rev"] = jax.jacrev(f)(x)
    # analytic Jacobians, and their definition by autodiff: exp(x + δ) = exp(J_l δ) exp(x)
    # = exp(x) exp(J_r δ) to first order
    out["jl"] = spec.left_jacobian(x)
    out["jr"] = spec.right_jacobian(x)
    out["jl_inv"] = spec.left_jacobian_inverse(x)
    out["jr_inv"] = spec.right_jacobian_inverse(x)
    out["d_left"] = jax.jacfwd(lambda d: (group.exp(x + d) @ g.inverse()).log())(zero)
    if full:
        out["d_right"] = jax.jacfwd(lambda d: lie.rminus(group.exp(x + d), g))(zero)
        out["grad_jl"] = jax.jacfwd(spec.left_jacobian)(x)
        out["grad_jl_inv"] = jax.jacrev(spec.left_jacobian_inverse)(x)
    return out


@functools.partial(jax.jit, static_argnames=("spec", "full"))
def _tangent_suite(x, spec, full):
    return jax.vmap(functools.partial(_tangent_maps, spec, full))(x)


@functools.partial(jax.jit, static_argnames="spec")
def _perturbed(x, base, spec):
    """exp at perturbed points x (M, d), and the on-manifold differences from exp(base)."""
    group = spec.group
    g, h = group.exp(x), group.exp(base)
    return {
        "params": g.parameters(),
        "log_exp": g.log(),
        "matrix": g.as_matrix(),
        "right": lie.rminus(g, h),  # log(exp(base)⁻¹ exp(x)) ≈ J_r(base) (x − base)
        "left": (g @ h.inverse()).log(),  # log(exp(x) exp(base)⁻¹) ≈ J_l(base) (x − base)
    }


@functools.cache
def _suite(spec, dtype):
    x = _tangent_points(spec)
    out = _tangent_suite(jnp.asarray(x, dtype), spec, full=dtype == np.float64)
    return x, {k: np.asarray(v, np.float64) for k, v in out.items()}


@with_groups
@with_dtypes
def test_exp_log_at_awkward_tangents(spec, dtype):
    x, out = _suite(spec, dtype)
    theta = spec.rotation_angle(x)
    scale = 1 + np.abs(x).max(-1)
    tol = {np.float32: 2e-5, np.float64: 1e-12}[dtype]
    # exp against scipy's matrix exponential, unit and canonical
    ref = spec.exp_matrix(x)
    err = np.abs(out["matrix"] - ref).max((-2, -1)) / scale
    assert err.max() <= tol, (err.max(), x[np.argmax(err)])
    _assert_unit_canonical(out["params"], dtype, "exp")
    # log(exp ξ) = ξ inside the cut locus, and the log's angle is at most π
    inside = theta < np.pi - 1e-6
    err = np.abs(out["log_exp"] - x).max(-1)[inside] / scale[inside]
    assert err.max() <= (1e-10 if dtype == np.float64 else 2e-4), err.max()
    assert np.all(spec.rotation_angle(out["log_exp"]) <= np.pi + 4 * tol)
    # every derivative is finite, also at 0, 1e-8, π and beyond 2π
    for k, v in out.items():
        assert np.all(np.isfinite(v)), k


@with_groups
@with_dtypes
def test_jacobians_forward_reverse_and_series(spec, dtype):
    x, out = _suite(spec, dtype)
    theta = spec.rotation_angle(x)
    scale = (1 + np.abs(x).max(-1))[:, None, None] ** 2
    # measured: ≤ 4e-7 (float32) and 4e-15 (float64) relative to (1 + |ξ|)²
    tol = {np.float32: 4e-6, np.float64: 1e-13}[dtype]
    for name in ("params", "log_exp", "matrix") if dtype == np.float64 else ("log_exp",):
        f, r = out[f"{name}_fwd"], out[f"{name}_rev"]
        np.testing.assert_allclose(f, r, atol=tol, rtol=0, err_msg=name)
    eye = np.eye(spec.dim)
    # analytic Jacobians against their power series Σ ad_ξᵏ/(k+1)! and each other
    small = theta < 2 * np.pi - 0.1  # J_l is singular at 2π
    jl_ref = spec.left_jacobian_series(x)
    jr_ref = spec.left_jacobian_series(-x)
    assert np.all(np.abs(out["jl"] - jl_ref) <= tol * scale), "J_l vs series"
    assert np.all(np.abs(out["jr"] - jr_ref) <= tol * scale), "J_r vs series"
    assert np.all(np.abs(out["jl_inv"][small] @ out["jl"][small] - eye) <= tol * scale[small])
    assert np.all(np.abs(out["jr_inv"][small] @ out["jr"][small] - eye) <= tol * scale[small])
    # analytic vs autodiff of the definition (every angle: the log is taken near e)
    assert np.all(np.abs(out["jl"] - out["d_left"]) <= tol * scale), "J_l vs autodiff"
    if "d_right" in out:
        assert np.all(np.abs(out["jr"] - out["d_right"]) <= tol * scale), "J_r vs autodiff"
    # d log(exp ξ)/dξ = I inside the cut locus
    inside = theta < np.pi - 1e-3
    err = np.abs(out["log_exp_fwd"][inside] - eye) / scale[inside]
    assert err.max() <= tol, err.max()


def test_jacobians_against_finite_differences():
    # float64: central differences with ε = 1e-6 are accurate to ~1e-9 where f is smooth.
    for spec in GROUPS:
        x, out = _suite(spec, np.float64)
        eps = 1e-6
        pts = central_points(x, eps)
        flat = pts.reshape(-1, spec.dim)
        base = np.repeat(x, 2 * spec.dim, axis=0)
        vals = _perturbed(jnp.asarray(flat), jnp.asarray(base), spec)
        num = {
            k: central_differences(np.asarray(v).reshape(*pts.shape[:3], *v.shape[1:]), eps)
            for k, v in vals.items()
        }
        theta = spec.rotation_angle(x)
        scale = (1 + np.abs(x).max(-1)) ** 2
        # exp's parameters jump where the canonical sign flips (θ = π, 3π, …); the log of
        # exp(ξ) jumps at the cut locus θ = π.
        odd_pi = np.abs(np.remainder(theta, 2 * np.pi) - np.pi) < 1e-3
        smooth = {"params": ~odd_pi, "log_exp": theta < np.pi - 1e-3, "matrix": theta >= 0}
        for k, mask in smooth.items():
            err = np.abs(out[f"{k}_fwd"] - num[k]).reshape(len(x), -1).max(-1) / scale
            assert err[mask].max() < 1e-7, (spec.name, k, err[mask].max())
        # on-manifold differences: the right and left Jacobians at every angle
        for k, jac in (("right", "jr"), ("left", "jl")):
            err = np.abs(out[jac] - num[k]).reshape(len(x), -1).max(-1) / scale
            assert err.max() < 1e-7, (spec.name, k, err.max())


@with_groups
@with_dtypes
def test_jacobians_exact_at_identity_and_finite_at_pi(spec, dtype):
    x, out = _suite(spec, dtype)
    assert np.all(x[0] == 0)
    eye = np.eye(spec.dim)
    # at ξ = 0 exactly: d log(exp ξ)/dξ = I, J = J⁻¹ = I, d M(exp ξ)/dξ_i = ξ_i^
    for k in ("log_exp_fwd", "log_exp_rev", "jl", "jr", "jl_inv", "jr_inv"):
        np.testing.assert_array_equal(out[k][0], eye, err_msg=k)
    generators = spec.hat(np.eye(spec.dim))
    for k in ("matrix_fwd", "matrix_rev") if "matrix_rev" in out else ("matrix_fwd",):
        np.testing.assert_array_equal(np.moveaxis(out[k][0], -1, 0), generators, err_msg=k)
    # d params/dξ at 0: quaternion ½[0; I] on ω, and for SE3 the translation I on v
    want = np.zeros((spec.group.parameter_dim, spec.dim))
    want[1:4, -3:] = 0.5 * np.eye(3)
    if spec.is_se3:
        want[4:, :3] = np.eye(3)
    for k in ("params_fwd", "params_rev") if "params_rev" in out else ("params_fwd",):
        np.testing.assert_array_equal(out[k][0], want, err_msg=k)
    for k in ("d_left", "d_right") if "d_right" in out else ("d_left",):
        np.testing.assert_allclose(out[k][0], eye, atol=TOL[dtype], err_msg=k)
    # near the identity the log∘exp Jacobian is the identity to rounding
    theta = spec.rotation_angle(x)
    near = (theta > 0) & (theta < 1e-3)
    assert near.sum() >= 10
    np.testing.assert_allclose(
        out["log_exp_fwd"][near],
        np.broadcast_to(eye, (near.sum(), *eye.shape)),
        atol=10 * TOL[dtype] * (1 + np.abs(x).max()),
    )
    # at θ = π: J_l agrees with its series and every derivative is finite
    at_pi = np.abs(theta - np.pi) < 1e-12
    assert at_pi.sum() == len(AXES)
    jl_ref = spec.left_jacobian_series(x[at_pi])
    np.testing.assert_allclose(
        out["jl"][at_pi],
        jl_ref,
        atol=(1e-12 if dtype == np.float64 else 2e-5) * (1 + np.abs(x).max()) ** 2,
    )
    for k, v in out.items():
        assert np.all(np.isfinite(v[at_pi])), k


# ---------------------------------------------------------------------------------------
# jit, vmap and eager agree; pytrees.


@functools.partial(jax.jit, static_argnums=0)
def _per_element_jit(group, g, h, x, t):
    return _per_element(group, g, h, x, t)


@with_groups
def test_jit_and_eager_agree(spec):
    # (vmap against batched evaluation: test_group_axioms)
    shape = (3, 1, 2)
    ks = jax.random.split(jax.random.PRNGKey(7), 4)
    g, h = (spec.group.sample_uniform(k, shape) for k in ks[:2])
    x = jax.random.normal(ks[2], (*shape, 3))
    t = jax.random.normal(ks[3], (*shape, spec.dim))
    eager = _per_element(spec.group, g, h, x, t)
    jitted = _per_element_jit(spec.group, g, h, x, t)
    for k, v in eager.items():
        np.testing.assert_allclose(jitted[k], v, atol=1e-14, rtol=0, err_msg=k)


@with_groups
def test_pytree(spec):
    g = spec.group.sample_uniform(jax.random.PRNGKey(0), (3, 1, 2))
    leaves, treedef = jax.tree.flatten(g)
    assert len(leaves) == (2 if spec.is_se3 else 1)
    assert all(leaf.shape[:3] == (3, 1, 2) for leaf in leaves)
    back = jax.tree.unflatten(treedef, leaves)
    assert type(back) is spec.group and eqx.tree_equal(back, g)
    doubled = jax.tree.map(lambda v: 2 * v, g)
    assert type(doubled) is spec.group
    np.testing.assert_array_equal(doubled.parameters(), 2 * g.parameters())
    # through jit and vmap as an argument and a result
    out = jax.jit(lambda a: a.inverse() @ a)(g)
    assert type(out) is spec.group and out.batch_shape == (3, 1, 2)
    logs = jax.vmap(lambda a: a.log(), in_axes=0, out_axes=0)(g)
    np.testing.assert_allclose(logs, g.log(), atol=1e-14)
    # grad w.r.t. a group is a cotangent of the same structure (not a group element)
    p = jnp.ones(3)
    cot = jax.grad(lambda a: jnp.sum(a.apply(p)))(g)
    assert type(cot) is spec.group and cot.batch_shape == (3, 1, 2)
    assert np.all(np.isfinite(cot.parameters()))
    # immutable; repr names the group; numpy cannot turn it into an object array
    field = "translation" if spec.is_se3 else "wxyz"
    with pytest.raises(AttributeError):
        setattr(g, field, getattr(g, field))
    assert spec.name in repr(g) and "(3, 1, 2)" in repr(g)
    with pytest.raises(TypeError, match="not an array"):
        np.asarray(g)


@with_groups
@with_dtypes
def test_identity_and_dtype(spec, dtype):
    e = spec.group.identity((3, 1, 2), dtype=dtype)
    assert e.dtype == dtype and e.batch_shape == (3, 1, 2)
    np.testing.assert_array_equal(e.log(), np.zeros((3, 1, 2, spec.dim)))
    g = spec.group.exp(jnp.zeros(spec.dim, dtype))
    assert g.dtype == dtype
    np.testing.assert_array_equal(g.parameters(), spec.group.identity(dtype=dtype).parameters())
    assert spec.group.sample_uniform(jax.random.PRNGKey(0), (2,), dtype=dtype).dtype == dtype


# ---------------------------------------------------------------------------------------
# The Python protocol: indexing, len, iteration, `@` with arrays.


@with_groups
@with_shapes
def test_len_iter_and_indexing(spec, shape):
    g = spec.group.sample_uniform(jax.random.PRNGKey(1), shape)
    params = np.asarray(g.parameters())
    if shape == ():
        with pytest.raises(TypeError, match="len"):
            len(g)
        with pytest.raises(TypeError):
            iter(g)
        with pytest.raises(IndexError):
            g[0]
        np.testing.assert_array_equal(g[...].parameters(), params)
        return
    assert len(g) == shape[0]
    items = list(g)
    assert len(items) == shape[0]
    for i, item in enumerate(items):
        assert type(item) is spec.group and item.batch_shape == shape[1:]
        np.testing.assert_array_equal(item.parameters(), params[i])
    n = shape[0]
    np.testing.assert_array_equal(g[-1].parameters(), params[-1])
    np.testing.assert_array_equal(g[np.int64(n - 1)].parameters(), params[n - 1])
    np.testing.assert_array_equal(g[jnp.asarray(0)].parameters(), params[0])
    np.testing.assert_array_equal(g[np.array([0, n - 1])].parameters(), params[[0, n - 1]])
    np.testing.assert_array_equal(g[np.ones(n, bool)].parameters(), params)
    assert g[0:1].batch_shape == (1, *shape[1:])
    assert g[..., 0].batch_shape == shape[:-1]
    assert g[None].batch_shape == (1, *shape)
    # concrete indices out of range raise IndexError, on any axis, in any integer form
    for bad in (n, -n - 1, np.int64(n), jnp.asarray(n), np.array([0, n]), [n]):
        with pytest.raises(IndexError, match="out of bounds"):
            g[bad]
    with pytest.raises(IndexError):
        g[(0,) * (len(shape) + 1)]
    with pytest.raises(IndexError, match="out of bounds"):
        g[..., shape[-1]]
    # a traced index under jit cannot raise: JAX clamps it, as everywhere
    out = jax.jit(lambda a, i: a[i].parameters())(g, n + 5)
    np.testing.assert_array_equal(out, params[n - 1])


def test_index_on_every_axis():
    g = lie.SE3.sample_uniform(jax.random.PRNGKey(2), (3, 1, 2))
    params = np.asarray(g.parameters())
    np.testing.assert_array_equal(g[2, 0, 1].parameters(), params[2, 0, 1])
    np.testing.assert_array_equal(g[:, 0].parameters(), params[:, 0])
    np.testing.assert_array_equal(g[1:3, :, -1].parameters(), params[1:3, :, -1])
    for bad in ((0, 1), (0, 0, 2), (0, 0, -3), (Ellipsis, -3), (slice(None), 1)):
        with pytest.raises(IndexError, match="out of bounds"):
            g[bad]


@with_groups
def test_matmul_with_arrays_points_to_apply(spec):
    g = spec.group.identity((2,))
    for points in (np.ones(3), jnp.ones(3), np.ones((2, 3)), [1.0, 2.0, 3.0]):
        with pytest.raises(TypeError, match=r"\.apply"):
            g @ points
        if not isinstance(points, list):
            with pytest.raises(TypeError, match=r"\.apply"):
                points @ g
    other = (lie.SO3 if spec.is_se3 else lie.SE3).identity((2,))
    with pytest.raises(TypeError, match="cannot compose"):
        g @ other


# ---------------------------------------------------------------------------------------
# Against jaxlie (an independent implementation with the same conventions: wxyz, (v, ω)).


@with_groups
def test_against_jaxlie(spec):
    x = spec.tangents(random_rotvecs(300, seed=3), seed=4)
    y = spec.tangents(random_rotvecs(300, seed=5, scale=2.0), seed=6)
    theirs = {lie.SO3: jaxlie.SO3, lie.SE3: jaxlie.SE3}[spec.group]
    ours_a, ours_b = spec.group.exp(jnp.asarray(x)), spec.group.exp(jnp.asarray(y))
    p = np.random.default_rng(7).normal(size=(300, 3))
    with jax.numpy_rank_promotion("allow"):  # jaxlie relies on implicit rank promotion
        a, b = theirs.exp(jnp.asarray(x)), theirs.exp(jnp.asarray(y))
        ref = {
            "matrix": a.as_matrix(),
            "log": a.log(),
            "compose": (a @ b).as_matrix(),
            "inverse": a.inverse().as_matrix(),
            "apply": jax.vmap(lambda g, q: g @ q)(a, jnp.asarray(p)),
            "adjoint": a.adjoint(),
        }
    ours = {
        "matrix": ours_a.as_matrix(),
        "log": ours_a.log(),
        "compose": (ours_a @ ours_b).as_matrix(),
        "inverse": ours_a.inverse().as_matrix(),
        "apply": ours_a.apply(p),
        "adjoint": ours_a.adjoint(),
    }
    for k, v in ours.items():
        np.testing.assert_allclose(v, ref[k], atol=1e-10, err_msg=k)
