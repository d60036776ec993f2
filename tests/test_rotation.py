"""Rotation conventions: round trips, tangent operator against jacfwd, NaN-free at zero."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import check_jvp_against_fd, check_transforms

from jaxsharp import rotation as rot

KEY = jax.random.PRNGKey(42)
# Rotations from tiny (series branch) to almost pi, plus a few random directions.
PSIS = [
    np.array([0.0, 0.0, 0.0]),
    np.array([1e-9, -2e-9, 3e-9]),
    np.array([0.03, -0.04, 0.05]),
    np.array([0.3, 0.2, -0.9]),
    np.array([1.0, 2.0, -0.5]),
    np.array([0.0, 0.0, 3.1]),
]


@pytest.mark.parametrize("psi", PSIS)
def test_dcm_is_rotation_and_matches_expm(psi):
    import scipy.linalg

    c = np.asarray(rot.crv_to_dcm(jnp.asarray(psi)))
    np.testing.assert_allclose(c @ c.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(c) == pytest.approx(1.0, abs=1e-13)
    np.testing.assert_allclose(c, scipy.linalg.expm(np.asarray(rot.skew(jnp.asarray(psi)))),
                               atol=1e-13)


@pytest.mark.parametrize("psi", PSIS)
def test_round_trips(psi):
    psi = jnp.asarray(psi)
    np.testing.assert_allclose(rot.dcm_to_crv(rot.crv_to_dcm(psi)), psi, atol=1e-12)
    np.testing.assert_allclose(rot.quat_to_crv(rot.crv_to_quat(psi)), psi, atol=1e-12)
    np.testing.assert_allclose(rot.quat_to_dcm(rot.crv_to_quat(psi)), rot.crv_to_dcm(psi),
                               atol=1e-14)
    np.testing.assert_allclose(rot.crv_tangent(psi) @ rot.crv_tangent_inv(psi), np.eye(3),
                               atol=1e-12)


def test_rescale_keeps_rotation():
    psi = jnp.array([2.0, -5.0, 4.0])  # |psi| = 6.7 > 2 pi
    small = rot.crv_rescale(psi)
    assert float(jnp.linalg.norm(small)) <= np.pi + 1e-12
    np.testing.assert_allclose(rot.crv_to_dcm(small), rot.crv_to_dcm(psi), atol=1e-13)


@pytest.mark.parametrize("psi", PSIS[:-1])
def test_tangent_operator_is_angular_velocity(psi):
    """skew(T(psi) psi_dot) == C^T dC/dt, with dC/dt from jax.jvp (the defining property)."""
    psi = jnp.asarray(psi)
    psi_dot = jnp.array([0.7, -0.2, 0.4])
    c, c_dot = jax.jvp(rot.crv_to_dcm, (psi,), (psi_dot,))
    omega_b = rot.crv_tangent(psi) @ psi_dot
    np.testing.assert_allclose(rot.skew(omega_b), c.T @ c_dot, atol=1e-12)


def test_quaternion_rate_matches_dcm_rate():
    q = rot.crv_to_quat(jnp.array([0.3, -0.5, 0.8]))
    omega_b = jnp.array([0.2, 1.5, -0.7])
    q_dot = rot.quat_rate(q, omega_b)
    c, c_dot = jax.jvp(rot.quat_to_dcm, (q,), (q_dot,))
    np.testing.assert_allclose(c_dot, c @ rot.skew(omega_b), atol=1e-13)


def test_composition_matches_quaternion_product():
    p, q = jnp.array([0.2, 0.1, -0.3]), jnp.array([-1.0, 0.4, 0.9])
    pq = rot.quat_multiply(rot.crv_to_quat(p), rot.crv_to_quat(q))
    np.testing.assert_allclose(rot.quat_to_dcm(pq), rot.crv_to_dcm(p) @ rot.crv_to_dcm(q),
                               atol=1e-14)


def test_euler_conventions():
    """Positive pitch raises the nose (the nose points along -x_a); round trip of the angles."""
    c_ga = rot.euler_to_dcm(jnp.array([0.0, 0.1, 0.0]))
    nose_g = c_ga @ jnp.array([-1.0, 0.0, 0.0])
    assert float(nose_g[2]) > 0
    c_ga = rot.euler_to_dcm(jnp.array([0.1, 0.0, 0.0]))
    starboard_tip_g = c_ga @ jnp.array([0.0, 1.0, 0.0])
    assert float(starboard_tip_g[2]) > 0
    euler = jnp.array([0.3, -0.4, 1.2])
    np.testing.assert_allclose(rot.dcm_to_euler(rot.euler_to_dcm(euler)), euler, atol=1e-13)
    np.testing.assert_allclose(rot.quat_to_euler(rot.euler_to_quat(euler)), euler, atol=1e-12)


@pytest.mark.parametrize(
    "fn", [rot.crv_to_dcm, rot.crv_tangent, rot.crv_tangent_inv, rot.crv_to_quat,
           lambda p: rot.dcm_to_crv(rot.crv_to_dcm(p))])
def test_gradients_finite_at_zero_and_match_fd(fn):
    zero = jnp.zeros(3)
    jac = jax.jacfwd(fn)(zero)
    assert np.all(np.isfinite(np.asarray(jac)))
    jac_rev = jax.jacrev(fn)(zero)
    np.testing.assert_allclose(jac, jac_rev, atol=1e-14)
    hess = jax.jacfwd(jax.jacfwd(fn))(zero)
    assert np.all(np.isfinite(np.asarray(hess)))
    for psi in PSIS[2:5]:
        check_jvp_against_fd(fn, (jnp.asarray(psi),), rtol=1e-6, atol=1e-8)


def test_series_branch_is_continuous():
    """Values and first derivatives agree on both sides of the series threshold."""
    d = jnp.array([0.6, -0.8, 0.0])
    for fn in (rot.crv_to_dcm, rot.crv_tangent, rot.crv_tangent_inv):
        below, above = fn(d * (0.1 - 1e-9)), fn(d * (0.1 + 1e-9))
        np.testing.assert_allclose(below, above, atol=1e-8)
        jb = jax.jacfwd(fn)(d * (0.1 - 1e-9))
        ja = jax.jacfwd(fn)(d * (0.1 + 1e-9))
        np.testing.assert_allclose(jb, ja, atol=1e-7)


def test_jit_and_vmap():
    batch = jax.random.normal(KEY, (5, 3))
    for fn in (rot.crv_to_dcm, rot.crv_tangent, rot.crv_to_quat):
        check_transforms(fn, [batch])
