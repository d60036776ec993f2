"""Equations of motion of the (free-flying) beam, element by element, and their Jacobians.

The residual of the equations of motion (module docstring of ``_dynamics``) is a sum of local
contributions, each a small unbatched kernel of its own nodes' ``(q, q_dot, q_ddot)`` and of the
rigid-body ``(nu, nu_dot)``:

- element ``e`` (2 nodes): inertia ``d/dt(dT_e/dq_dot) - dT_e/dq`` and elastic forces
  ``dU_e/dq + c_s d/dt(dU_e/dq)`` on its 12 DOFs, and its share of the rigid-body equations
  ``d/dt(dT_e/dnu) + nu x dT_e/dnu`` (the cross products are linear in the momenta, so the sum of
  the element shares is the whole);
- lumped mass ``l`` (1 node): the same with its kinetic energy;
- node ``i``: minus the generalised external force (dead, follower, distributed and gravity
  loads) and minus its resultant on the rigid body (virtual rigid motion).

Jacobians are taken per kernel with ``jax.jacfwd`` along a weighted combination of the local
variables (``q += c_q a, q_dot += c_qd a, q_ddot += c_qdd a`` for the nodal direction ``a`` and
``nu += c_nu b, nu_dot += c_nud b`` for the rigid direction ``b``), vmapped over elements, lumped
masses and nodes, and scatter-added into one dense matrix: the Newmark effective matrix is the
combination ``(beta dt^2, gamma dt, 1, gamma dt, 1)``, the mass, damping and stiffness matrices
are ``(0, 0, 1, 0, 1)``, ``(0, 1, 0, 1, 0)`` and ``(1, 0, 0, 0, 0)``. The cost grows linearly with
the number of elements and compiles as one small kernel per group, independent of mesh size.

Full DOF ordering: ``6 i + k`` for node ``i``, component ``k`` of ``[R_a, psi]``, then the six
rigid-body DOFs ``(v_a, w_a)`` at ``6 n ... 6 n + 5``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..rotation import crv_tangent_inv, crv_to_dcm
from ._energy import (
    _element_data,
    _element_kinetic_energy,
    _element_strain_energy,
    _lumped_kinetic_energy,
    _nodal_gravity_and_load,
    _nodal_loads,
    _nodal_mass_data,
    _scatter_matrices,
)

# ------------------------------------------------------------------------------------------------
# Kernels (unbatched): local residuals (r_q (k, 6), r_nu (6,))
# ------------------------------------------------------------------------------------------------


def _inertial(kinetic, q, q_dot, q_ddot, nu, nu_dot):
    """Lagrange inertia terms of a kinetic energy ``kinetic(q, q_dot, v_a, w_a)`` of local DOFs
    ``q (k, 6)``: ``(d/dt dT/dq_dot - dT/dq, d/dt dT/dnu + rigid cross terms)``."""

    def momenta(q_, qd_, nu_):  # (dT/dq_dot, dT/dnu): T is quadratic in the velocities
        return jax.grad(lambda b, c: kinetic(q_, b, c[:3], c[3:]), argnums=(0, 1))(qd_, nu_)

    # d/dt of the momenta along (q_dot, q_ddot, nu_dot); dT/dq apart, outside that jvp (its
    # tangent, unused, was traced with it)
    (_, dt_dnu), (ddt_dqd, ddt_dnu) = jax.jvp(momenta, (q, q_dot, nu), (q_dot, q_ddot, nu_dot))
    dt_dq = jax.grad(lambda a: kinetic(a, q_dot, nu[:3], nu[3:]))(q)
    v, w = nu[:3], nu[3:]
    p_v, p_w = dt_dnu[:3], dt_dnu[3:]
    r_v = ddt_dnu[:3] + jnp.cross(w, p_v)
    r_w = ddt_dnu[3:] + jnp.cross(w, p_w) + jnp.cross(v, p_v)
    return ddt_dqd - dt_dq, jnp.concatenate([r_v, r_w])


def _element_eom(qe, qe_dot, qe_ddot, nu, nu_dot, data):
    frame, length, mass, stiffness, strain_ref, c_s = data
    kinetic = lambda a, b, v, w: _element_kinetic_energy(a, b, v, w, frame, length, mass)
    r_q, r_nu = _inertial(kinetic, qe, qe_dot, qe_ddot, nu, nu_dot)
    grad_u = lambda x: jax.grad(_element_strain_energy)(x, strain_ref, frame, length, stiffness)
    if c_s is None:  # no structural damping: the term is not traced (Newmark.stiffness_damping)
        return r_q + grad_u(qe), r_nu
    f_int, f_int_dot = jax.jvp(grad_u, (qe,), (qe_dot,))
    return r_q + f_int + c_s * f_int_dot, r_nu


def _lumped_eom(qn, qn_dot, qn_ddot, nu, nu_dot, data):
    mass, offset, inertia = data
    kinetic = lambda a, b, v, w: _lumped_kinetic_energy(a[0], b[0], v, w, mass, offset, inertia)
    return _inertial(kinetic, qn, qn_dot, qn_ddot, nu, nu_dot)


def node_resultant(q_node, generalized):
    """Force (N) and moment about the origin of A (N m), in A (6,), equivalent to a generalised
    force ``generalized`` (6,) conjugate to the nodal DOFs ``q_node = [R_a, psi]``: a virtual rigid
    motion ``(dr, dtheta)`` moves the node by ``dr + dtheta x R`` and rotates it by ``dpsi =
    T^-1 C^T dtheta``, so ``F = Q_R`` and ``M = R x Q_R + C T^-T Q_psi``."""
    psi = q_node[3:]
    m_psi = crv_to_dcm(psi) @ (crv_tangent_inv(psi).T @ generalized[3:])
    return jnp.concatenate([generalized[:3], jnp.cross(q_node[:3], generalized[:3]) + m_psi])


def _nodal_eom(qn, gravity_a, data):
    """Minus the generalised external force on a node and minus its rigid-body resultant."""
    mass, first, dead, follower = data
    f = _nodal_gravity_and_load(qn[0], gravity_a, mass, first, dead, follower)
    return -f[None], -node_resultant(qn[0], f)


# ------------------------------------------------------------------------------------------------
# Group data and evaluation
# ------------------------------------------------------------------------------------------------


def _groups(model, loads, stiffness_damping):
    """[(node index (m, k) numpy, kernel, data pytree with leading axis m, uses gravity)]."""
    strain_ref, lengths = _element_data(model)
    c_s = None if stiffness_damping is None else jnp.broadcast_to(stiffness_damping,
                                                                    lengths.shape)
    en = np.asarray(model.element_nodes)
    groups = [(en, _element_eom, (model.element_frames_ab, lengths, model.mass, model.stiffness,
                                  strain_ref, c_s), False)]
    if model.n_lumped:
        idx = np.asarray(model.lumped_nodes)[:, None]
        groups.append((idx, _lumped_eom, (model.lumped_mass, model.lumped_offset_a,
                                          model.lumped_inertia), False))
    mass, first = _nodal_mass_data(model)
    nodes = np.arange(model.n_nodes)[:, None]
    groups.append((nodes, _nodal_eom, (mass, first, _nodal_loads(model, loads), loads.follower),
                   True))
    return groups


def _call(kernel, uses_gravity, ql, qdl, qddl, nu, nu_dot, gravity_a, data):
    if uses_gravity:
        return kernel(ql, gravity_a, data)
    return kernel(ql, qdl, qddl, nu, nu_dot, data)


def eom_residual(model, loads, q, q_dot, q_ddot, nu, nu_dot, gravity_a, stiffness_damping):
    """Residual of the equations of motion: ``(r_q (n, 6), r_nu (6,))`` (N, N m), with gravity
    ``gravity_a`` (3,) m/s^2 in A (replacing ``loads.gravity_a``)."""
    r_q = jnp.zeros_like(q)
    r_nu = jnp.zeros(6, q.dtype)
    for idx, kernel, data, grav in _groups(model, loads, stiffness_damping):
        fn = lambda ql, qdl, qddl, d, k=kernel, g=grav: _call(k, g, ql, qdl, qddl, nu, nu_dot,
                                                              gravity_a, d)
        rq, rn = jax.vmap(fn)(q[idx], q_dot[idx], q_ddot[idx], data)
        r_q = r_q.at[idx].add(rq)
        r_nu = r_nu + jnp.sum(rn, axis=0)
    return r_q, r_nu


def _along(x, c, direction):
    """``x + c direction``; a coefficient that is a Python zero leaves ``x`` out of the
    differentiation altogether (no tangent traced through it: the mass, damping and stiffness
    matrices then compile as Jacobians in one group of variables only)."""
    if isinstance(c, (int, float)) and c == 0:
        return x
    return x + c * direction


def eom_jacobian(model, loads, q, q_dot, q_ddot, nu, nu_dot, gravity_a, stiffness_damping,
                 coefficients, dgravity_dnu=None):
    """Dense Jacobian ``(6 n + 6, 6 n + 6)`` of the residual (full DOF ordering, module
    docstring) along the combined direction of ``coefficients = (c_q, c_qd, c_qdd, c_nu,
    c_nud)`` (a Python zero leaves that variable undifferentiated); ``dgravity_dnu`` (3, 6):
    derivative of ``gravity_a`` along the rigid direction
    (orientation of A changing with the unknowns), or None (gravity held)."""
    c_q, c_qd, c_qdd, c_nu, c_nud = coefficients
    n = model.n_nodes
    n_dof = 6 * n + 6
    jac = jnp.zeros((n_dof, n_dof), q.dtype)
    for idx, kernel, data, grav in _groups(model, loads, stiffness_damping):
        k = idx.shape[1]

        def local(ql, qdl, qddl, d, kernel=kernel, grav=grav, k=k):
            def fn(z):
                a, b = z[:6 * k].reshape(k, 6), z[6 * k:]
                g = gravity_a if dgravity_dnu is None or not grav else gravity_a + \
                    dgravity_dnu @ b
                rq, rn = _call(kernel, grav, _along(ql, c_q, a), _along(qdl, c_qd, a),
                               _along(qddl, c_qdd, a), _along(nu, c_nu, b),
                               _along(nu_dot, c_nud, b), g, d)
                return jnp.concatenate([rq.reshape(-1), rn])
            return jax.jacfwd(fn)(jnp.zeros(6 * k + 6, q.dtype))

        blocks = jax.vmap(local)(q[idx], q_dot[idx], q_ddot[idx], data)
        dof = np.concatenate([(6 * idx[:, :, None] + np.arange(6)).reshape(len(idx), 6 * k),
                              np.broadcast_to(6 * n + np.arange(6), (len(idx), 6))], axis=1)
        jac = jac + _scatter_matrices(n_dof, dof, blocks)
    return jac


__all__ = ["eom_residual", "eom_jacobian", "node_resultant"]
