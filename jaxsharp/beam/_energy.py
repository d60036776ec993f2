"""Element energies of the geometrically-exact beam and their element-wise assembly.

2-node elements. Strains with objective interpolation and reduced (one-point, mid-element)
integration: for element ``e`` with nodes 1, 2, end frames ``C_i = crv_to_dcm(psi_i) @ E_e``
(``E_e = element_frames_ab[e]``), relative rotation ``phi = crv(C_1^T C_2)``, mid frame
``C_mid = C_1 exp(phi / 2)``:

    kappa_b = phi / L0 - kappa_0,     gamma_b = C_mid^T (R_2 - R_1) / L0 - gamma_0,

with ``gamma_0, kappa_0`` of the reference configuration (stress free), and the strain energy
``U_e = L0 / 2 [gamma; kappa]^T S_e [gamma; kappa]``.

Kinetic energy: two-point Gauss quadrature along the element (a consistent mass), with the frame
``C(s) = C_1 exp(s phi)``, linearly interpolated positions and velocities, and linearly
interpolated nodal angular velocities (in A) ``omega_i = C(psi_i) T(psi_i) psi_dot_i``:
``V_b = C(s)^T (v_a + w_a x R(s) + R_dot(s))``, ``W_b = C(s)^T (w_a + omega(s))`` (exact for
rigid-body motions). Lumped masses at their offset CG, with their inertia.

Everything else comes from jax: internal forces = grad of U (per element, vmapped, scatter-added),
tangent = Hessians per element plus the Jacobian of the nodal loads per node, mass matrix =
Hessian of the element kinetic energies in ``q_dot``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._jit import jit_entry
from ..rotation import (
    crv_tangent,
    crv_to_dcm,
    crv_to_quat,
    quat_conjugate,
    quat_multiply,
    quat_to_crv,
    quat_to_dcm,
    unskew,
)
from ._model import BeamLoads, BeamModel

__all__ = [
    "element_strains",
    "strain_energy",
    "internal_forces",
    "kinetic_energy",
    "potential_energy_gravity",
    "external_forces",
    "static_residual",
    "tangent_stiffness",
    "mass_matrix",
    "element_lengths",
]

_GAUSS = (0.5 - 0.5 / np.sqrt(3.0), 0.5 + 0.5 / np.sqrt(3.0))  # points on [0, 1], weights 1/2


# ------------------------------------------------------------------------------------------------
# Element kernels (unbatched)
# ------------------------------------------------------------------------------------------------


def _relative_rotation_a(psi1, psi2):
    """CRV (components in nodal triad 1 = A at reference) of ``C(psi1)^T C(psi2)``."""
    q = quat_multiply(quat_conjugate(crv_to_quat(psi1)), crv_to_quat(psi2))
    return quat_to_crv(q)


def _raw_strain(qe, frame_ab, length):
    """Element strain measures before the reference subtraction: (C_mid^T dR / L0, phi_b / L0).

    With unit quaternions ``p1, p2`` of the nodal rotations (``p2`` sign-aligned with ``p1``),
    ``phi = crv(p1* p2)`` and the mid frame ``exp(phi / 2)`` after ``p1`` is the normalized
    ``p1 + p2`` (the geodesic midpoint), so ``C_mid = quat_to_dcm((p1 + p2)/|p1 + p2|) @ E``.
    """
    r1, psi1, r2, psi2 = qe[0, :3], qe[0, 3:], qe[1, :3], qe[1, 3:]
    p1, p2 = crv_to_quat(psi1), crv_to_quat(psi2)
    p2 = jnp.where(jnp.dot(p1, p2) < 0, -p2, p2)
    phi_n = quat_to_crv(quat_multiply(quat_conjugate(p1), p2))  # in nodal triad 1
    p_mid = p1 + p2
    p_mid = p_mid / jnp.sqrt(jnp.dot(p_mid, p_mid))
    c_mid = quat_to_dcm(p_mid) @ frame_ab  # C_ab of the mid-element material frame
    gamma = c_mid.T @ (r2 - r1) / length
    kappa = frame_ab.T @ phi_n / length  # phi in B (frame_ab^T maps triad to B components)
    return jnp.concatenate([gamma, kappa])


def _element_strain(qe, strain_ref, frame_ab, length):
    return _raw_strain(qe, frame_ab, length) - strain_ref


def _element_strain_energy(qe, strain_ref, frame_ab, length, stiffness):
    eps = _element_strain(qe, strain_ref, frame_ab, length)
    return 0.5 * length * eps @ stiffness @ eps


def _gauss_frames(qe, frame_ab):
    """Material frames C_ab at the two Gauss points (list of (s, C_ab))."""
    psi1, psi2 = qe[0, 3:], qe[1, 3:]
    phi_n = _relative_rotation_a(psi1, psi2)
    c1 = crv_to_dcm(psi1)
    return [(s, c1 @ crv_to_dcm(s * phi_n) @ frame_ab) for s in _GAUSS]


def _nodal_omega_a(q_node, q_dot_node):
    """Angular velocity (rad/s) of a nodal triad relative to A, in A: ``C(psi) T(psi) psi_dot
    = T(psi)^T psi_dot`` (``C T = T^T``: the rotation matrix is not formed, one CRV function less
    to differentiate three times in the Newton matrix)."""
    return crv_tangent(q_node[3:]).T @ q_dot_node[3:]


def _element_kinetic_energy(qe, qe_dot, v_a, w_a, frame_ab, length, mass):
    om = jax.vmap(_nodal_omega_a)(qe, qe_dot)  # (2, 3)
    phi_n = _relative_rotation_a(qe[0, 3:], qe[1, 3:])
    c1 = crv_to_dcm(qe[0, 3:])

    def at(s):
        c_ab = c1 @ crv_to_dcm(s * phi_n) @ frame_ab
        w = jnp.stack([1 - s, s])
        r, r_dot, om_s = w @ qe[:, :3], w @ qe_dot[:, :3], w @ om
        vel_b = c_ab.T @ (v_a + jnp.cross(w_a, r) + r_dot)
        omega_b = c_ab.T @ (w_a + om_s)
        vw = jnp.concatenate([vel_b, omega_b])
        return vw @ mass @ vw

    return 0.25 * length * jnp.sum(jax.vmap(at)(jnp.asarray(_GAUSS, qe.dtype)))


def _mass_moments(mass):
    """(m (kg/m), m xi_b (kg)) from a sectional mass matrix."""
    return jnp.trace(mass[:3, :3]) / 3.0, unskew(mass[3:, :3])


def _lumped_kinetic_energy(q_node, q_dot_node, v_a, w_a, mass, offset, inertia):
    c = crv_to_dcm(q_node[3:])
    arm_a = c @ offset
    om_a = _nodal_omega_a(q_node, q_dot_node)
    vel_a = v_a + jnp.cross(w_a, q_node[:3] + arm_a) + q_dot_node[:3] + jnp.cross(om_a, arm_a)
    omega_t = c.T @ (w_a + om_a)  # in the nodal triad
    return 0.5 * mass * vel_a @ vel_a + 0.5 * omega_t @ inertia @ omega_t


def _nodal_gravity_potential(q_node, gravity_a, mass, first_moment_t):
    """``-g . (m R + C(psi) s_t)`` (J) of the mass lumped at a node: ``mass`` (kg) and its
    first moment ``s_t`` (kg m) about the node in the nodal triad."""
    return -gravity_a @ (mass * q_node[:3] + crv_to_dcm(q_node[3:]) @ first_moment_t)


def _nodal_gravity_and_load(q_node, gravity_a, mass, first_moment_t, dead_a, follower):
    """Generalized external force (6,) at a node: gravity of its lumped mass plus nodal loads."""
    grav = jax.grad(_nodal_gravity_potential)(q_node, gravity_a, mass, first_moment_t)
    return _nodal_generalized_force(q_node, dead_a, follower) - grav


def _nodal_generalized_force(q_node, dead_a, follower):
    """Generalized force (6,) conjugate to [R_a, psi] of a dead (A) and a follower (triad) load.

    Virtual work with the virtual rotation in the triad ``delta theta = T(psi) delta psi``:
    ``Q_R = F_a + C F_t``, ``Q_psi = T^T (C^T M_a + M_t)``.
    """
    psi = q_node[3:]
    c, t = crv_to_dcm(psi), crv_tangent(psi)
    q_r = dead_a[:3] + c @ follower[:3]
    q_psi = t.T @ (c.T @ dead_a[3:] + follower[3:])
    return jnp.concatenate([q_r, q_psi])


# ------------------------------------------------------------------------------------------------
# Assembly helpers
# ------------------------------------------------------------------------------------------------


def element_lengths(model: BeamModel) -> Float[Array, " e"]:
    """Reference element lengths L0 (m)."""
    en = np.asarray(model.element_nodes)
    d = model.node_positions_a[en[:, 1]] - model.node_positions_a[en[:, 0]]
    return jnp.sqrt(jnp.sum(d * d, axis=1))


def _reference_state(model):
    return jnp.concatenate([model.node_positions_a, jnp.zeros_like(model.node_positions_a)], 1)


def _gather(model, q):
    """(e, 2, 6) element DOFs from (n, 6)."""
    return q[np.asarray(model.element_nodes)]


def _element_dof_index(model) -> np.ndarray:
    """(e, 12) global DOF indices of each element (static)."""
    en = np.asarray(model.element_nodes)
    return (6 * en[:, :, None] + np.arange(6)).reshape(en.shape[0], 12)


def _scatter_vectors(model, fe):
    """Sum per-element nodal vectors (e, 2, 6) into (n, 6)."""
    return jnp.zeros((model.n_nodes, 6), fe.dtype).at[np.asarray(model.element_nodes)].add(fe)


def _scatter_matrices(n_dof, dof_index, blocks):
    """Sum blocks (m, d, d) into a dense (n_dof, n_dof) matrix at DOFs dof_index (m, d)."""
    rows = np.broadcast_to(dof_index[:, :, None], blocks.shape)
    cols = np.broadcast_to(dof_index[:, None, :], blocks.shape)
    flat = (rows * n_dof + cols).reshape(-1)  # a 1-D scatter is faster than a 2-D one on CPU
    out = jnp.zeros((n_dof * n_dof,), blocks.dtype).at[flat].add(blocks.reshape(-1))
    return out.reshape(n_dof, n_dof)


def _element_data(model):
    """(reference strains (e, 6), lengths (e,)) of every element."""
    lengths = element_lengths(model)
    qe_ref = _gather(model, _reference_state(model))
    strain_ref = jax.vmap(_raw_strain)(qe_ref, model.element_frames_ab, lengths)
    return strain_ref, lengths


def _nodal_mass_data(model):
    """Mass lumped at the nodes for gravity: (mass (n,) kg, first moment (n, 3) kg m in the
    nodal triad). Half of each element's mass and first moment ``m xi`` (rotated from B to the
    triad by the element frame) goes to each of its nodes; lumped masses add ``m`` and
    ``m offset``. Exact total gravity force; the moment of CG offsets to O(h^2)."""
    lengths = element_lengths(model)
    m, m_xi_b = jax.vmap(_mass_moments)(model.mass)
    half_m = 0.5 * lengths * m
    half_s = 0.5 * lengths[:, None] * jnp.einsum("eij,ej->ei", model.element_frames_ab, m_xi_b)
    en = np.asarray(model.element_nodes)
    mass = jnp.zeros(model.n_nodes).at[en].add(jnp.stack([half_m, half_m], 1))
    first = jnp.zeros((model.n_nodes, 3)).at[en].add(jnp.stack([half_s, half_s], 1))
    if model.n_lumped:
        idx = np.asarray(model.lumped_nodes)
        mass = mass.at[idx].add(model.lumped_mass)
        first = first.at[idx].add(model.lumped_mass[:, None] * model.lumped_offset_a)
    return mass, first


def _nodal_loads(model, loads):
    """Dead nodal loads (n, 6) in A including the lumped distributed loads (half per node)."""
    half = 0.5 * element_lengths(model)[:, None] * loads.distributed_a
    return loads.dead_a + _scatter_vectors(model, jnp.stack([half, half], 1))


# ------------------------------------------------------------------------------------------------
# Public functions
# ------------------------------------------------------------------------------------------------


def element_strains(model: BeamModel, q: Float[Array, "n 6"]) -> Float[Array, "e 6"]:
    """Element strains ``[gamma_b (3), kappa_b (3)]`` (dimensionless, 1/m) at mid-element, in B."""
    strain_ref, lengths = _element_data(model)
    return jax.vmap(_element_strain)(_gather(model, q), strain_ref, model.element_frames_ab,
                                     lengths)


def strain_energy(model: BeamModel, q: Float[Array, "n 6"]) -> Float[Array, ""]:
    """Total strain energy (J)."""
    strain_ref, lengths = _element_data(model)
    return jnp.sum(jax.vmap(_element_strain_energy)(
        _gather(model, q), strain_ref, model.element_frames_ab, lengths, model.stiffness))


def internal_forces(model: BeamModel, q: Float[Array, "n 6"]) -> Float[Array, "n 6"]:
    """``dU/dq`` (N, N m) per node: element gradients (vmapped) scatter-added."""
    strain_ref, lengths = _element_data(model)
    fe = jax.vmap(jax.grad(_element_strain_energy))(
        _gather(model, q), strain_ref, model.element_frames_ab, lengths, model.stiffness)
    return _scatter_vectors(model, fe)


def potential_energy_gravity(model: BeamModel, q: Float[Array, "n 6"],
                             gravity_a: Float[Array, "3"]) -> Float[Array, ""]:
    """Gravitational potential (J) of the beam (mass lumped at the nodes with its CG offsets)
    and the lumped masses, for the gravitational acceleration ``gravity_a`` (m/s^2, in A)."""
    mass, first = _nodal_mass_data(model)
    return jnp.sum(jax.vmap(_nodal_gravity_potential, (0, None, 0, 0))(q, gravity_a, mass,
                                                                       first))


def kinetic_energy(model: BeamModel, q: Float[Array, "n 6"], q_dot: Float[Array, "n 6"],
                   v_a: Float[Array, "3"], w_a: Float[Array, "3"]) -> Float[Array, ""]:
    """Kinetic energy (J) of the beam and lumped masses, A moving with ``v_a`` (m/s) and ``w_a``
    (rad/s), both in A: each material point moves with ``v_a + w_a x r_a + r_dot_a``."""
    qe, qde = _gather(model, q), _gather(model, q_dot)
    total = jnp.sum(jax.vmap(_element_kinetic_energy, (0, 0, None, None, 0, 0, 0))(
        qe, qde, v_a, w_a, model.element_frames_ab, element_lengths(model), model.mass))
    if model.n_lumped:
        idx = np.asarray(model.lumped_nodes)
        total = total + jnp.sum(jax.vmap(_lumped_kinetic_energy,
                                         (0, 0, None, None, 0, 0, 0))(
            q[idx], q_dot[idx], v_a, w_a, model.lumped_mass, model.lumped_offset_a,
            model.lumped_inertia))
    return total


def external_forces(model: BeamModel, loads: BeamLoads, q: Float[Array, "n 6"]
                    ) -> Float[Array, "n 6"]:
    """Generalized external forces (n, 6) conjugate to ``q`` (virtual work): nodal dead and
    follower loads, distributed loads (half to each element node) and gravity (minus the gradient
    of its potential, see :func:`potential_energy_gravity`)."""
    mass, first = _nodal_mass_data(model)
    return jax.vmap(_nodal_gravity_and_load, (0, None, 0, 0, 0, 0))(
        q, loads.gravity_a, mass, first, _nodal_loads(model, loads), loads.follower)


def static_residual(model: BeamModel, loads: BeamLoads, q: Float[Array, "n 6"]
                    ) -> Float[Array, "n 6"]:
    """Static equilibrium residual ``internal_forces - external_forces`` (n, 6) (N, N m)."""
    return internal_forces(model, q) - external_forces(model, loads, q)


def _value_and_jacobian(fn):
    """x -> (fn(x), d fn / dx) with one forward-mode pass."""
    def f(x, *args):
        out = fn(x, *args)
        return out, out
    def g(x, *args):
        jac, val = jax.jacfwd(f, has_aux=True)(x, *args)
        return val, jac
    return g


def _load_data(model: BeamModel, loads: BeamLoads):
    """Everything of the residual that does not depend on q (hoisted out of Newton loops):
    reference strains and lengths, nodal gravity masses, nodal dead loads."""
    strain_ref, lengths = _element_data(model)
    mass, first = _nodal_mass_data(model)
    return strain_ref, lengths, mass, first, _nodal_loads(model, loads)


def _residual_and_tangent(model: BeamModel, loads: BeamLoads, q: Float[Array, "n 6"],
                          data=None):
    """(residual (n, 6), tangent (6n, 6n)), both element-/node-wise assembled in one pass.
    ``data``: :func:`_load_data` of (model, loads) if already computed."""
    n_dof = 6 * model.n_nodes
    strain_ref, lengths, mass, first, dead = _load_data(model, loads) if data is None else data
    fe, he = jax.vmap(_value_and_jacobian(jax.grad(_element_strain_energy)))(
        _gather(model, q), strain_ref, model.element_frames_ab, lengths, model.stiffness)
    fn, kn = jax.vmap(_value_and_jacobian(_nodal_gravity_and_load), (0, None, 0, 0, 0, 0))(
        q, loads.gravity_a, mass, first, dead, loads.follower)
    res = _scatter_vectors(model, fe) - fn
    tangent = _scatter_matrices(n_dof, _element_dof_index(model),
                                he.reshape(model.n_elements, 12, 12))
    node_index = 6 * np.arange(model.n_nodes)[:, None] + np.arange(6)
    tangent = tangent + _scatter_matrices(n_dof, node_index, -kn)
    return res, tangent


@jit_entry
def tangent_stiffness(model: BeamModel, loads: BeamLoads, q: Float[Array, "n 6"]
                      ) -> Float[Array, "6n 6n"]:
    """``d(internal - external)/dq`` (6n, 6n), DOF order ``q.reshape(-1)``: element Hessians of
    the strain energy plus the node-wise Jacobians of gravity and the nodal (dead/follower) loads
    (the load stiffness), scatter-added. Not symmetric for non-conservative loads."""
    return _residual_and_tangent(model, loads, q)[1]


@jit_entry
def mass_matrix(model: BeamModel, q: Float[Array, "n 6"]) -> Float[Array, "6n 6n"]:
    """``d^2 T / d q_dot^2`` (6n, 6n) at ``q`` with zero rigid-body velocity, element-wise."""
    n_dof = 6 * model.n_nodes
    qe = _gather(model, q)
    zero3 = jnp.zeros((3,), q.dtype)

    def element_mass(qe_, frame, length, mass):
        f = lambda qd: _element_kinetic_energy(qe_, qd, zero3, zero3, frame, length, mass)
        return jax.hessian(f)(jnp.zeros_like(qe_)).reshape(12, 12)

    me = jax.vmap(element_mass)(qe, model.element_frames_ab, element_lengths(model), model.mass)
    mat = _scatter_matrices(n_dof, _element_dof_index(model), me)
    if model.n_lumped:
        idx = np.asarray(model.lumped_nodes)

        def lumped_mass(qn, m, off, inertia):
            f = lambda qd: _lumped_kinetic_energy(qn, qd, zero3, zero3, m, off, inertia)
            return jax.hessian(f)(jnp.zeros_like(qn))

        ml = jax.vmap(lumped_mass)(q[idx], model.lumped_mass, model.lumped_offset_a,
                                   model.lumped_inertia)
        lumped_index = 6 * idx[:, None] + np.arange(6)
        mat = mat + _scatter_matrices(n_dof, lumped_index, ml)
    return mat
