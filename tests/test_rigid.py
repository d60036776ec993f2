"""Rigid-body kinematics: quaternion integration, Euler angles and rates, gravity, flight path."""

import jax
import jax.numpy as jnp
import numpy as np
from helpers import check_jvp_against_fd

from jaxsharp import rigid, rotation


def _integrate(w_fn, dt, n, quat0):
    q = quat0
    for k in range(n):
        q = rigid.quat_ga_step(q, w_fn(k * dt), w_fn((k + 1) * dt), dt)
    return q


def test_quaternion_constant_rate_is_exact():
    # Constant w_a: C_ga(t) = C_ga(0) expm(skew(w t)) exactly; the exponential map of the mid-step
    # rate is exact here, so only round-off remains (1e-12 after 100 steps).
    w = jnp.array([0.3, -0.7, 1.1])
    q0 = rotation.euler_to_quat(jnp.array([0.2, -0.1, 0.4]))
    q = _integrate(lambda t: w, 0.05, 100, q0)
    c_exact = rotation.quat_to_dcm(q0) @ rotation.crv_to_dcm(w * 5.0)
    np.testing.assert_allclose(rotation.quat_to_dcm(q), c_exact, atol=1e-12)
    assert abs(float(jnp.linalg.norm(q)) - 1.0) < 1e-14


def test_quaternion_second_order_for_varying_axis():
    # w_a(t) with a rotating axis: no closed form; reference from a 1e4-step run. The scheme is
    # second order: halving dt divides the error by 4 (ratio in [3.5, 4.5]).
    w_fn = lambda t: jnp.array([jnp.cos(2 * t), jnp.sin(2 * t), 0.5])  # noqa: E731
    q0 = jnp.array([1.0, 0.0, 0.0, 0.0])
    ref = rotation.quat_to_dcm(_integrate_scan(w_fn, 2.0 / 10000, 10000, q0))
    errs = [np.abs(rotation.quat_to_dcm(_integrate_scan(w_fn, 2.0 / n, n, q0)) - ref).max()
            for n in (50, 100)]
    assert 3.5 < errs[0] / errs[1] < 4.5, errs


def _integrate_scan(w_fn, dt, n, q0):
    def body(q, k):
        return rigid.quat_ga_step(q, w_fn(k * dt), w_fn((k + 1) * dt), dt), None
    return jax.lax.scan(body, q0, jnp.arange(n))[0]


def test_euler_angles_round_trip_and_signs():
    euler = jnp.array([0.3, -0.4, 1.2])
    np.testing.assert_allclose(rigid.euler_angles(rotation.euler_to_quat(euler)), euler,
                               atol=1e-13)
    # nose-up pitch theta: gravity in A gains a +x_a (aft) component g sin(theta)
    theta = 0.1
    g_a = rigid.gravity_a(rotation.euler_to_quat(jnp.array([0.0, theta, 0.0])), 9.81)
    np.testing.assert_allclose(g_a, 9.81 * np.array([np.sin(theta), 0.0, -np.cos(theta)]),
                               atol=1e-14)
    # positive roll phi (starboard wing up, port wing down): gravity in A points to port (-y_a)
    g_a = rigid.gravity_a(rotation.euler_to_quat(jnp.array([0.2, 0.0, 0.0])), 9.81)
    np.testing.assert_allclose(g_a, 9.81 * np.array([0.0, -np.sin(0.2), -np.cos(0.2)]),
                               atol=1e-14)


def test_euler_rate_matches_derivative_of_euler_angles():
    # d/dt euler_angles(quat(t)) with quat_dot = quat_rate(quat, w): jvp vs euler_rate (exact
    # kinematics, round-off tolerance).
    euler = jnp.array([0.3, -0.4, 1.2])
    w = jnp.array([0.5, -0.2, 0.9])
    q = rotation.euler_to_quat(euler)
    _, rate = jax.jvp(rigid.euler_angles, (q,), (rigid.quat_ga_rate(q, w),))
    np.testing.assert_allclose(rigid.euler_rate(euler, w), rate, atol=1e-12)
    check_jvp_against_fd(rigid.euler_rate, (euler, w))


def test_steady_turn_flight_path_is_a_circle():
    # v_a = (-U, 0, 0) (flying nose first, x_a aft), yaw rate r about z_a: a circle of radius U/r
    # in G. Trapezoidal position with exact orientation: error O(dt^2), about U r^2 dt^2 t / 12
    # = 2e-5 m at dt = 0.01 s over a quarter turn; bound 1e-4 m.
    u, r = 10.0, 0.5
    v = jnp.array([-u, 0.0, 0.0])
    w = jnp.array([0.0, 0.0, r])
    dt, n = 0.01, int(round(np.pi / 2 / r / 0.01))

    def body(carry, _):
        q, x = carry
        q1 = rigid.quat_ga_step(q, w, w, dt)
        return (q1, rigid.position_g_step(x, q, q1, v, v, dt)), None

    (q, x), _ = jax.lax.scan(body, (jnp.array([1.0, 0, 0, 0]), jnp.zeros(3)), None, length=n)
    t = n * dt
    exact = (u / r) * np.array([-np.sin(r * t), -(1 - np.cos(r * t)), 0.0])
    np.testing.assert_allclose(x, exact, atol=1e-4)
    np.testing.assert_allclose(rigid.position_g_dot(q, v),
                               -u * np.array([np.cos(r * t), np.sin(r * t), 0.0]), atol=1e-10)


def test_transforms():
    q = jax.vmap(rotation.euler_to_quat)(jnp.array([[0.1, 0.2, 0.3], [-0.3, 0.1, 2.0]]))
    w = jnp.array([[0.1, 0.2, 0.3], [1.0, -1.0, 0.5]])
    f = lambda q, w: rigid.quat_ga_step(q, w, 2 * w, 0.1)  # noqa: E731
    np.testing.assert_allclose(jax.jit(f)(q[0], w[0]), f(q[0], w[0]), atol=1e-15)
    np.testing.assert_allclose(jax.vmap(f)(q, w), jnp.stack([f(q[i], w[i]) for i in range(2)]),
                               atol=1e-15)
    check_jvp_against_fd(f, (q[1], w[1]))
    check_jvp_against_fd(rigid.gravity_a, (q[1], jnp.asarray(9.81)))
