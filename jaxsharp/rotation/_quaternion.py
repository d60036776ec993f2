"""Unit quaternions ``q = (w, x, y, z)`` (scalar first) and Euler angles.

A quaternion describes the rotation of frame B relative to A exactly like a CRV does:
``quat_to_dcm(q) = C_ab`` (``v_a = C_ab @ v_b``), and for a CRV ``psi``
``quat_to_dcm(crv_to_quat(psi)) == crv_to_dcm(psi)``. Kinematics with the angular velocity in
the rotated frame: ``q_dot = 0.5 * q (x) (0, omega_b)``.

Euler angles ``(roll, pitch, yaw)`` are rotations about the body axes x, y, z of the A frame
(x aft, y starboard, z up; see :mod:`jaxsharp.conventions`) in the sequence
``C_ga = R_z(yaw) @ R_y(pitch) @ R_x(roll)``. With these axes a positive pitch raises the nose,
a positive roll raises the starboard wing and a positive yaw turns the nose to port.
"""

import jax.numpy as jnp
from jaxtyping import Array, Float

from ._crv import _safe_angle, rotation_x, rotation_y, rotation_z


def quat_multiply(p: Float[Array, "4"], q: Float[Array, "4"]) -> Float[Array, "4"]:
    """Hamilton product ``p (x) q`` (rotation q applied in the frame rotated by p)."""
    pw, pv = p[0], p[1:]
    qw, qv = q[0], q[1:]
    w = pw * qw - jnp.dot(pv, qv)
    v = pw * qv + qw * pv + jnp.cross(pv, qv)
    return jnp.concatenate([w[None], v])


def quat_conjugate(q: Float[Array, "4"]) -> Float[Array, "4"]:
    """Inverse rotation of a unit quaternion."""
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def quat_normalize(q: Float[Array, "4"]) -> Float[Array, "4"]:
    """Unit quaternion with a non-negative scalar part."""
    q = q / jnp.sqrt(jnp.dot(q, q))
    return jnp.where(q[0] < 0, -q, q)


def quat_to_dcm(q: Float[Array, "4"]) -> Float[Array, "3 3"]:
    """``C_ab`` of a unit quaternion."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
        ]
    )


def dcm_to_quat(c: Float[Array, "3 3"]) -> Float[Array, "4"]:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method, NaN-free)."""
    tr = jnp.trace(c)
    cands = jnp.stack([tr, c[0, 0], c[1, 1], c[2, 2]])
    k = jnp.argmax(cands)
    tiny = 1e-30

    def branch_w():
        s = 2 * jnp.sqrt(jnp.maximum(1 + tr, tiny))
        return jnp.stack([s / 4, (c[2, 1] - c[1, 2]) / s, (c[0, 2] - c[2, 0]) / s,
                          (c[1, 0] - c[0, 1]) / s])

    def branch_x():
        s = 2 * jnp.sqrt(jnp.maximum(1 + c[0, 0] - c[1, 1] - c[2, 2], tiny))
        return jnp.stack([(c[2, 1] - c[1, 2]) / s, s / 4, (c[0, 1] + c[1, 0]) / s,
                          (c[0, 2] + c[2, 0]) / s])

    def branch_y():
        s = 2 * jnp.sqrt(jnp.maximum(1 + c[1, 1] - c[0, 0] - c[2, 2], tiny))
        return jnp.stack([(c[0, 2] - c[2, 0]) / s, (c[0, 1] + c[1, 0]) / s, s / 4,
                          (c[1, 2] + c[2, 1]) / s])

    def branch_z():
        s = 2 * jnp.sqrt(jnp.maximum(1 + c[2, 2] - c[0, 0] - c[1, 1], tiny))
        return jnp.stack([(c[1, 0] - c[0, 1]) / s, (c[0, 2] + c[2, 0]) / s,
                          (c[1, 2] + c[2, 1]) / s, s / 4])

    q = jnp.select([k == 0, k == 1, k == 2], [branch_w(), branch_x(), branch_y()], branch_z())
    return quat_normalize(q)


def crv_to_quat(psi: Float[Array, "3"]) -> Float[Array, "4"]:
    """``q = (cos(phi/2), sin(phi/2) psi/phi)``."""
    phi2 = jnp.dot(psi, psi)
    phi, small = _safe_angle(phi2)
    half_sinc_series = 0.5 - phi2 / 48 + phi2**2 / 3840 - phi2**3 / 645120
    half_sinc = jnp.where(small, half_sinc_series, jnp.sin(0.5 * phi) / phi)
    w = jnp.where(small, 1 - phi2 / 8 + phi2**2 / 384 - phi2**3 / 46080, jnp.cos(0.5 * phi))
    return jnp.concatenate([w[None], half_sinc * psi])


def quat_to_crv(q: Float[Array, "4"]) -> Float[Array, "3"]:
    """CRV with ``|psi| <= pi`` of a unit quaternion."""
    q = quat_normalize(q)
    w, v = q[0], q[1:]
    s2 = jnp.dot(v, v)
    s, small = _safe_angle(s2 * 4)  # s = 2|v|, small when |v| < 0.05
    s = 0.5 * s
    # phi / |v| = 2 atan2(|v|, w) / |v|; series in t = |v|/w for small |v| (w close to 1)
    w_safe = jnp.where(small, w, 1.0)
    t2 = s2 / w_safe**2
    series = (2 / w_safe) * (1 - t2 / 3 + t2**2 / 5 - t2**3 / 7 + t2**4 / 9)
    exact = 2 * jnp.arctan2(s, w) / s
    return jnp.where(small, series, exact) * v


def quat_rate(q: Float[Array, "4"], omega_b: Float[Array, "3"]) -> Float[Array, "4"]:
    """``q_dot = 0.5 q (x) (0, omega_b)``, angular velocity in the rotated frame."""
    return 0.5 * quat_multiply(q, jnp.concatenate([jnp.zeros((1,), q.dtype), omega_b]))


def euler_to_dcm(euler: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """``C_ga = R_z(yaw) R_y(pitch) R_x(roll)`` from ``euler = (roll, pitch, yaw)`` (rad)."""
    return rotation_z(euler[2]) @ rotation_y(euler[1]) @ rotation_x(euler[0])


def dcm_to_euler(c_ga: Float[Array, "3 3"]) -> Float[Array, "3"]:
    """``(roll, pitch, yaw)`` (rad) of ``C_ga``; pitch in [-pi/2, pi/2]."""
    pitch = jnp.arcsin(jnp.clip(-c_ga[2, 0], -1.0, 1.0))
    roll = jnp.arctan2(c_ga[2, 1], c_ga[2, 2])
    yaw = jnp.arctan2(c_ga[1, 0], c_ga[0, 0])
    return jnp.stack([roll, pitch, yaw])


def euler_to_quat(euler: Float[Array, "3"]) -> Float[Array, "4"]:
    """Quaternion of ``C_ga`` for Euler angles ``(roll, pitch, yaw)``."""
    return dcm_to_quat(euler_to_dcm(euler))


def quat_to_euler(q: Float[Array, "4"]) -> Float[Array, "3"]:
    """Euler angles ``(roll, pitch, yaw)`` of the quaternion of ``C_ga``."""
    return dcm_to_euler(quat_to_dcm(q))


