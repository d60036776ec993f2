"""Rigid-body kinematics of the body frame A in the inertial frame G.

Orientation: unit quaternion ``quat_ga = (w, x, y, z)`` with ``quat_to_dcm(quat_ga) = C_ga``
(``v_g = C_ga @ v_a``); Euler angles ``(roll, pitch, yaw)`` (rad) with
``C_ga = R_z(yaw) R_y(pitch) R_x(roll)`` (see :mod:`jaxsharp.conventions`). The angular velocity
``w_a`` (rad/s) and the translational velocity ``v_a`` (m/s) of the origin of A are expressed in A.
Every rotation comes from :mod:`jaxsharp.rotation`.
"""

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..conventions import GRAVITY_DIRECTION_G, STANDARD_GRAVITY
from ..rotation import (
    crv_to_quat,
    dcm_to_euler,
    euler_to_dcm,
    quat_multiply,
    quat_rate,
    quat_to_dcm,
    unskew,
)

__all__ = [
    "quat_ga_rate",
    "quat_ga_step",
    "quat_ga_normalize",
    "euler_angles",
    "euler_rate",
    "euler_rate_matrix",
    "gravity_a",
    "gravity_g",
    "position_g_dot",
    "position_g_step",
]


def quat_ga_normalize(quat_ga: Float[Array, "4"]) -> Float[Array, "4"]:
    """``quat_ga / |quat_ga|`` (no sign flip, so a time history of it stays continuous)."""
    return quat_ga / jnp.sqrt(jnp.dot(quat_ga, quat_ga))


def quat_ga_rate(quat_ga: Float[Array, "4"], w_a: Float[Array, "3"]) -> Float[Array, "4"]:
    """``d quat_ga / dt = 0.5 quat_ga (x) (0, w_a)`` (1/s), ``w_a`` in A (rad/s)."""
    return quat_rate(quat_ga, w_a)


def quat_ga_step(quat_ga: Float[Array, "4"], w_a_start: Float[Array, "3"],
                 w_a_end: Float[Array, "3"], dt: ArrayLike) -> Float[Array, "4"]:
    """Orientation after a step ``dt`` (s): exponential map of the mid-step angular velocity.

    ``quat_ga(t + dt) = quat_ga(t) (x) exp(dt (w_a_start + w_a_end) / 2)``, exact for a constant
    rotation axis in A with an angular speed linear in time, second order otherwise.
    """
    dq = crv_to_quat(0.5 * dt * (w_a_start + w_a_end))
    return quat_ga_normalize(quat_multiply(quat_ga, dq))


def euler_angles(quat_ga: Float[Array, "4"]) -> Float[Array, "3"]:
    """``(roll, pitch, yaw)`` (rad) of ``C_ga = quat_to_dcm(quat_ga)``; pitch in [-pi/2, pi/2]."""
    return dcm_to_euler(quat_to_dcm(quat_ga))


def euler_rate_matrix(euler: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """``E(euler)`` with ``w_a = E @ euler_dot`` (angular velocity in A, rad/s): column k is the
    axial vector of ``C_ga^T dC_ga/d euler_k`` (from jax, no hand-derived matrix); also the
    body-axis rotation vector of small Euler-angle changes. Singular at pitch = +-pi/2."""
    c_ga = euler_to_dcm(euler)
    dc = jax.jacfwd(euler_to_dcm)(euler)  # (3, 3, 3): d C_ga / d euler_k in the last axis
    return jax.vmap(lambda dck: unskew(c_ga.T @ dck), in_axes=2, out_axes=1)(dc)


def euler_rate(euler: Float[Array, "3"], w_a: Float[Array, "3"]) -> Float[Array, "3"]:
    """Rates of ``(roll, pitch, yaw)`` (rad/s) for the angular velocity ``w_a`` (rad/s, in A):
    ``euler_dot = E(euler)^-1 w_a`` (:func:`euler_rate_matrix`)."""
    return jnp.linalg.solve(euler_rate_matrix(euler), w_a)


def gravity_g(g: ArrayLike = STANDARD_GRAVITY) -> Float[Array, "3"]:
    """Gravitational acceleration in G (m/s^2): ``(0, 0, -g)`` (z_g up)."""
    return jnp.asarray(g, jnp.float64) * jnp.asarray(GRAVITY_DIRECTION_G)


def gravity_a(quat_ga: Float[Array, "4"], g: ArrayLike = STANDARD_GRAVITY) -> Float[Array, "3"]:
    """Gravitational acceleration in A (m/s^2): ``C_ga^T (0, 0, -g)``."""
    return quat_to_dcm(quat_ga).T @ gravity_g(g)


def position_g_dot(quat_ga: Float[Array, "4"], v_a: Float[Array, "3"]) -> Float[Array, "3"]:
    """Flight-path rate of the origin of A in G (m/s): ``C_ga @ v_a``."""
    return quat_to_dcm(quat_ga) @ v_a


def position_g_step(position_g: Float[Array, "3"], quat_ga_start: Float[Array, "4"],
                    quat_ga_end: Float[Array, "4"], v_a_start: Float[Array, "3"],
                    v_a_end: Float[Array, "3"], dt: ArrayLike) -> Float[Array, "3"]:
    """Position of the origin of A in G (m) after a step ``dt`` (s), trapezoidal rule on
    ``C_ga v_a`` (exact for a constant acceleration in G; second order otherwise)."""
    return position_g + 0.5 * dt * (position_g_dot(quat_ga_start, v_a_start)
                                    + position_g_dot(quat_ga_end, v_a_end))
