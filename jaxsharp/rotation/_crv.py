"""Cartesian rotation vectors (CRV), direction cosine matrices and the CRV tangent operator.

Convention (the only one in jaxsharp): a CRV ``psi`` (3,) describes the rotation of a frame B
relative to a frame A; ``crv_to_dcm(psi)`` returns ``C_ab`` with ``v_a = C_ab @ v_b`` and
``C_ab = expm(skew(psi))``. The tangent operator ``T(psi)`` gives the angular velocity (and the
curvature) in the rotated frame B: ``omega_b = T(psi) @ psi_dot`` with
``skew(omega_b) = C_ab.T @ C_ab_dot``.

All functions are NaN-free in value and gradient at ``psi = 0`` (series forms below
``|psi| < 0.1``; double-``where`` guards).
"""

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

_SKEW = np.zeros((3, 3, 3))  # skew(v)_ij = _SKEW_ijk v_k = -epsilon_ijk v_k
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _SKEW[_i, _j, _k], _SKEW[_j, _i, _k] = -1.0, 1.0
_SERIES_PHI2 = 1e-2  # |psi|^2 below which the Taylor series is used (error < 1e-17)


def skew(v: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """Skew-symmetric matrix with ``skew(a) @ b == cross(a, b)``.

    A product with the (negated) Levi-Civita tensor summed over its last index: every
    derivative of it is the same two fusible operations (the beam's Newton matrix
    differentiates rotations three times)."""
    return jnp.sum(jnp.asarray(_SKEW, v.dtype) * v, axis=-1)


def unskew(m: Float[Array, "3 3"]) -> Float[Array, "3"]:
    """Axial vector of the skew-symmetric part of ``m``."""
    return 0.5 * jnp.stack([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


def _safe_angle(phi2):
    """(phi, is_small) with a finite phi (and finite gradient) even at phi2 = 0."""
    small = phi2 < _SERIES_PHI2
    phi = jnp.sqrt(jnp.where(small, 1.0, phi2))
    return phi, small


def _rodrigues_coefficients(psi):
    """a = sin(phi)/phi, b = (1 - cos phi)/phi^2, c = (phi - sin phi)/phi^3."""
    phi2 = jnp.dot(psi, psi)
    phi, small = _safe_angle(phi2)
    s, co = jnp.sin(phi), jnp.cos(phi)
    x = phi2  # Horner forms of the Taylor series in phi^2 (fewer operations to differentiate)
    a_series = 1 + x * (-1 / 6 + x * (1 / 120 + x * (-1 / 5040 + x * (1 / 362880))))
    b_series = 0.5 + x * (-1 / 24 + x * (1 / 720 + x * (-1 / 40320 + x * (1 / 3628800))))
    c_series = 1 / 6 + x * (-1 / 120 + x * (1 / 5040 + x * (-1 / 362880 + x * (1 / 39916800))))
    inv = 1.0 / phi
    a = jnp.where(small, a_series, s * inv)
    b = jnp.where(small, b_series, (1 - co) * inv * inv)
    c = jnp.where(small, c_series, (phi - s) * inv * inv * inv)
    return a, b, c


def crv_to_dcm(psi: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """``C_ab = I + sin(phi)/phi K + (1 - cos phi)/phi^2 K^2``, ``K = skew(psi)``."""
    a, b, _ = _rodrigues_coefficients(psi)
    k = skew(psi)
    return jnp.eye(3, dtype=psi.dtype) + a * k + b * (k @ k)


def crv_tangent(psi: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """``T(psi) = I - (1 - cos phi)/phi^2 K + (phi - sin phi)/phi^3 K^2``.

    ``omega_b = T(psi) @ psi_dot`` (angular velocity in the rotated frame) and
    ``kappa_b = T(psi) @ psi'`` (curvature in the rotated frame).
    """
    _, b, c = _rodrigues_coefficients(psi)
    k = skew(psi)
    return jnp.eye(3, dtype=psi.dtype) - b * k + c * (k @ k)


def crv_tangent_inv(psi: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """Inverse of :func:`crv_tangent`: ``I + K/2 + (1 - (phi/2) cot(phi/2))/phi^2 K^2``.

    Singular at ``|psi| = 2 pi``; jaxsharp keeps ``|psi| <= pi`` by rescaling (see
    :func:`crv_rescale`).
    """
    phi2 = jnp.dot(psi, psi)
    phi, small = _safe_angle(phi2)
    p2, p4, p6 = phi2, phi2**2, phi2**3
    d_series = 1 / 12 + p2 / 720 + p4 / 30240 + p6 / 1209600
    half = 0.5 * phi
    d = jnp.where(small, d_series, (1 - half * jnp.cos(half) / jnp.sin(half)) / phi**2)
    k = skew(psi)
    return jnp.eye(3, dtype=psi.dtype) + 0.5 * k + d * (k @ k)


def crv_rescale(psi: Float[Array, "3"]) -> Float[Array, "3"]:
    """The CRV of the same rotation with norm in [0, pi]: ``psi (1 - 2 pi n / |psi|)``."""
    phi2 = jnp.dot(psi, psi)
    phi, small = _safe_angle(phi2)
    n = jnp.floor((phi + jnp.pi) / (2 * jnp.pi))
    scale = jnp.where(small, 1.0, 1.0 - 2 * jnp.pi * n / phi)
    return psi * scale


def dcm_to_crv(c_ab: Float[Array, "3 3"]) -> Float[Array, "3"]:
    """Inverse of :func:`crv_to_dcm`, returning the CRV with ``|psi| <= pi``."""
    from ._quaternion import dcm_to_quat, quat_to_crv

    return quat_to_crv(dcm_to_quat(c_ab))


def rotation_x(angle):
    """``C`` of a right-handed rotation by ``angle`` (rad) about x."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    one, zero = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([one, zero, zero]), jnp.stack([zero, c, -s]),
                      jnp.stack([zero, s, c])])


def rotation_y(angle):
    """``C`` of a right-handed rotation by ``angle`` (rad) about y."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    one, zero = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([c, zero, s]), jnp.stack([zero, one, zero]),
                      jnp.stack([-s, zero, c])])


def rotation_z(angle):
    """``C`` of a right-handed rotation by ``angle`` (rad) about z."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    one, zero = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([c, -s, zero]), jnp.stack([s, c, zero]),
                      jnp.stack([zero, zero, one])])
