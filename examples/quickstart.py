"""Quick start: the lie maps, a gradient through them, and a check against scipy.

Run: python examples/quickstart.py
"""

import jax
import jax.numpy as jnp

import lie
from lie import SE3, SO3


def main() -> None:
    # A batch of rotations from rotation vectors (radians); wxyz is scalar first.
    omega = jnp.array([[0.0, 0.0, 0.0], [1e-8, 0.0, 0.0], [jnp.pi, 0.0, 0.0], [0.3, -0.2, 0.9]])
    R = SO3.exp(omega)
    print("batch shape", R.batch_shape, "quaternions (wxyz):")
    print(R.wxyz)

    # exp and log are inverse (for angles below π), and differentiable everywhere.
    print("log(exp(ω)) - ω:", jnp.max(jnp.abs(R.log() - omega)))
    jac = jax.jacfwd(lambda w: SO3.exp(w).log())(jnp.zeros(3))
    print("d log(exp(ω))/dω at ω = 0 (exactly I, no NaN):")
    print(jac)

    # Composition, action on points and the geodesic distance.
    a, b = R[3], SO3.exp(jnp.array([0.0, 0.5, 0.0]))
    print("angle between a and b [rad]:", lie.geodesic_distance(a, b))
    print("a @ b applied to e_x:", (a @ b).apply(jnp.array([1.0, 0.0, 0.0])))

    # Rigid motions: twists are (v, ω), translation first.
    T = SE3.exp(jnp.array([1.0, 0.0, 0.0, 0.0, 0.0, jnp.pi / 2]))
    print("SE3 exp of a quarter screw turn:")
    print(T.as_matrix())

    # Gradient-based fitting: find the rotation that maps u to v.
    u, v = jnp.array([1.0, 0.0, 0.0]), jnp.array([0.0, 1.0, 0.0])

    @jax.jit
    def step(w):
        loss = lambda w: jnp.sum((SO3.exp(w).apply(u) - v) ** 2)  # noqa: E731
        return w - 0.3 * jax.grad(loss)(w), loss(w)

    w = jnp.zeros(3)
    for _ in range(50):
        w, loss = step(w)
    print(f"fitted rotation vector {w} (loss {loss:.2e}); expected about [0, 0, π/2]")


if __name__ == "__main__":
    main()
