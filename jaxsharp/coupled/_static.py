"""Static aeroelastic equilibrium (steady VLM on the deformed shape + nonlinear beam) and trim.

Both are one Newton system with the exact jax Jacobian (``newton_solve``) and are
differentiable by the implicit function theorem. The aerodynamics is the steady vortex lattice
with horseshoe wakes along the free stream (a very long fixed wake), so a wake never ends near a
downstream surface.

- :func:`static_aeroelastic` (clamped model): unknowns the free nodal DOFs.
- :func:`trim` (free-flying model, steady level flight at speed U): unknowns the nodal DOFs of
  every node but the reference node, the angle of attack (= pitch attitude), the elevator and the
  thrust per propeller; equations the structural equilibrium plus the balance of the longitudinal
  forces and the pitching moment of the whole aircraft (Fig. 5 of the seed in one Newton loop).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ..beam import (
    free_dofs,
    from_free,
    reference_state,
    static_residual,
    tangent_stiffness,
    to_free,
)
from ..beam._static import _rescale_free
from ..rotation import rotation_y
from ..uvlm import FlowConditions, steady_solve
from ._mapping import nodal_aero_loads
from ._model import AeroelasticModel, lattice, rigid_body_resultant, structural_loads
from ._newton import newton_solve

_WAKE_LENGTH_FACTOR = 1000.0  # horseshoe length in units of the largest lattice extent


def freestream_a(u_inf, alpha, beta=0.0) -> Float[Array, "3"]:
    """Free stream in A (m/s) at angle of attack ``alpha`` and sideslip ``beta`` (rad)."""
    return u_inf * jnp.stack([jnp.cos(alpha) * jnp.cos(beta), jnp.sin(beta),
                              jnp.sin(alpha) * jnp.cos(beta)])


def gravity_in_a(g, pitch) -> Float[Array, "3"]:
    """Gravity (m/s^2) in A for a body pitched by ``pitch`` (rad) with zero roll and yaw."""
    return rotation_y(pitch).T @ jnp.stack([0.0, 0.0, -g])


def steady_loads(model: AeroelasticModel, q, u_inf_a, controls):
    """Steady VLM on the lattice deformed by ``q``: (nodal loads (n, 6) in A, UVLMLoads)."""
    lat, _ = lattice(model, q, controls=controls)
    ext = jnp.max(jnp.stack([jnp.max(jnp.abs(s.vertices_a)) for s in lat]))
    _, _, _, loads = steady_solve(lat, FlowConditions(u_inf_a), model.rho,
                                  core_radius=model.core_radius,
                                  wake_length=_WAKE_LENGTH_FACTOR * jnp.maximum(ext, 1.0))
    aero = nodal_aero_loads(model.surfaces, model.beam.n_nodes, q, lat, loads.panel_force_a)
    return aero, loads


def _full_residual(model, q, u_inf_a, controls, thrust, gravity_a, lam=1.0):
    """Structural residual (n, 6) with every external load (aero, thrust, gravity) times lam."""
    aero, _ = steady_loads(model, q, u_inf_a, controls)
    loads = structural_loads(model, aero, thrust, gravity_a).scale(lam)
    return static_residual(model.beam, loads, q)


def _structural_tangent_free(model, q, u_inf_a, controls, thrust, gravity_a, lam):
    """Structural tangent on the free DOFs with the aerodynamic loads frozen at ``q``: the
    preconditioner of the Newton-Krylov solves (exact but for the aerodynamic stiffness)."""
    aero, _ = steady_loads(model, q, u_inf_a, controls)
    loads = structural_loads(model, aero, thrust, gravity_a).scale(lam)
    free = free_dofs(model.beam)
    return tangent_stiffness(model.beam, loads, q)[free][:, free]


def _project(x, args):
    model = args[0]
    n_free = len(to_free(model.beam, reference_state(model.beam)))
    q_fixed = reference_state(model.beam)
    return jnp.concatenate([_rescale_free(model.beam, x[:n_free], q_fixed), x[n_free:]])


# ----------------------------------------------------------------------------------------------
# clamped static aeroelastic equilibrium
# ----------------------------------------------------------------------------------------------


class StaticAeroelasticSolution(eqx.Module):
    """Equilibrium nodal state ``q`` (n, 6), the aerodynamic loads there, solver diagnostics."""

    q: Float[Array, "n 6"]
    aero_nodal_a: Float[Array, "n 6"]
    lift_n: Float[Array, ""]
    drag_n: Float[Array, ""]
    force_a: Float[Array, "3"]
    residual_norm: Float[Array, ""]
    n_steps: Int[Array, ""]
    converged: Bool[Array, ""]


def _static_residual_free(x, args, lam):
    model, u_inf_a, controls, thrust, gravity_a = args
    q = from_free(model.beam, x, reference_state(model.beam))
    return to_free(model.beam, _full_residual(model, q, u_inf_a, controls, thrust, gravity_a,
                                              lam))


def _static_preconditioner(x, args, lam, jvp_fn):
    del jvp_fn
    model, u_inf_a, controls, thrust, gravity_a = args
    q = from_free(model.beam, x, reference_state(model.beam))
    return _structural_tangent_free(model, q, u_inf_a, controls, thrust, gravity_a, lam)


@eqx.filter_jit
def static_aeroelastic(model: AeroelasticModel, u_inf, alpha, *, controls=None, thrust=None,
                       gravity: bool = True, q0=None, max_steps: int = 40,
                       n_load_steps: int = 4, throw: bool = True) -> StaticAeroelasticSolution:
    """Nonlinear static aeroelastic equilibrium of a clamped model in a free stream.

    ``u_inf`` (m/s), ``alpha`` (rad, incidence of the free stream in the x_a-z_a plane);
    ``controls`` (c,) rad, ``thrust`` (p,) N; gravity along -z_a when ``gravity``. The loads
    are applied in ``n_load_steps`` increments (large deflections). Raises
    (``throw``) with the residual when Newton does not converge (e.g. beyond divergence).
    """
    if model.free_flying:
        raise ValueError("static_aeroelastic needs a clamped model; use trim() for an aircraft.")
    beam = model.beam
    controls = jnp.zeros(model.n_controls) if controls is None else jnp.asarray(controls)
    thrust = jnp.zeros(model.n_thrust) if thrust is None else jnp.asarray(thrust)
    u_inf_a = freestream_a(jnp.asarray(u_inf, jnp.float64), jnp.asarray(alpha, jnp.float64))
    g_a = jnp.stack([0.0, 0.0, -model.gravity]) * (1.0 if gravity else 0.0)
    q_start = reference_state(beam) if q0 is None else q0
    args = (model, u_inf_a, controls, thrust, g_a)
    sol = newton_solve(_static_residual_free, to_free(beam, q_start), args,
                       max_steps=max_steps, project=_project, n_load_steps=n_load_steps,
                       preconditioner=_static_preconditioner)
    q = from_free(beam, sol.x, reference_state(beam))
    if throw:
        q = eqx.error_if(q, ~sol.converged, "static_aeroelastic: Newton did not converge "
                         "(beyond static divergence, or too large a load); inspect with "
                         "throw=False (residual_norm).")
    aero, loads = steady_loads(model, q, u_inf_a, controls)
    return StaticAeroelasticSolution(q, aero, loads.lift, loads.drag, loads.force_a,
                                     sol.residual_norm, sol.n_steps, sol.converged)


# ----------------------------------------------------------------------------------------------
# trim of the free-flying aircraft
# ----------------------------------------------------------------------------------------------


class TrimSolution(eqx.Module):
    """Trimmed level flight: state ``q`` (n, 6), ``alpha`` (rad, = pitch), ``elevator`` (rad),
    ``thrust`` (N per propeller), ``controls`` (c,) rad, the aerodynamic loads, diagnostics."""

    q: Float[Array, "n 6"]
    alpha: Float[Array, ""]
    elevator: Float[Array, ""]
    thrust: Float[Array, ""]
    controls: Float[Array, " c"]
    aero_nodal_a: Float[Array, "n 6"]
    lift_n: Float[Array, ""]
    drag_n: Float[Array, ""]
    residual_norm: Float[Array, ""]
    n_steps: Int[Array, ""]
    converged: Bool[Array, ""]


def _trim_unpack(x, args):
    model = args[0]
    beam = model.beam
    n_free = len(to_free(beam, reference_state(beam)))
    q = from_free(beam, x[:n_free], reference_state(beam))
    alpha, elevator, thrust = x[n_free], x[n_free + 1], x[n_free + 2]
    controls = jnp.zeros(model.n_controls).at[model.control_index("elevator")].set(elevator)
    return q, alpha, elevator, thrust, controls


def _trim_residual(x, args, lam):
    model, u_inf = args
    q, alpha, _, thrust, controls = _trim_unpack(x, args)
    r = _full_residual(model, q, freestream_a(u_inf, alpha), controls,
                       thrust * jnp.ones(model.n_thrust), gravity_in_a(model.gravity, alpha),
                       lam)
    balance = rigid_body_resultant(model, q, r)  # = -(total external load); internal cancels
    return jnp.concatenate([to_free(model.beam, r), balance[np.array([0, 2, 4])]])


def _trim_preconditioner(x, args, lam, jvp_fn):
    """Block upper-triangular approximation of the trim Jacobian: the structural tangent, the
    exact columns of the trim unknowns (AoA, elevator, thrust: 3 jvps of the linearization) and
    zero for the (aeroelastic) dependence of the balance on the deformation."""
    model, u_inf = args
    q, alpha, _, thrust, controls = _trim_unpack(x, args)
    n_free = x.shape[0] - 3
    k = _structural_tangent_free(model, q, freestream_a(u_inf, alpha), controls,
                                 thrust * jnp.ones(model.n_thrust),
                                 gravity_in_a(model.gravity, alpha), lam)
    basis = jnp.eye(x.shape[0], dtype=x.dtype)[n_free:]
    cols = jax.vmap(jvp_fn)(basis).T  # (n, 3)
    jac = jnp.zeros((x.shape[0], x.shape[0]), x.dtype).at[:n_free, :n_free].set(k)
    return jac.at[:, n_free:].set(cols)


@eqx.filter_jit
def trim(model: AeroelasticModel, u_inf, *, alpha0=0.05, elevator0=0.0, thrust0=None,
         q0=None, max_steps: int = 40, n_load_steps: int = 4, throw: bool = True
         ) -> TrimSolution:
    """Trim a free-flying model in steady level flight at ``u_inf`` (m/s): Newton with the exact
    jax Jacobian on the structural equilibrium plus longitudinal force and pitching-moment
    balance. Unknowns: nodal DOFs, AoA, elevator, thrust per propeller (equal on all).
    Differentiable in every array leaf of the model and ``u_inf`` (implicit function theorem).
    Raises (``throw``) with the residual when it does not converge.
    """
    if not model.free_flying:
        raise ValueError("trim needs a free-flying model (AeroelasticModel(free_flying=True)).")
    if model.n_thrust == 0 or "elevator" not in model.control_names:
        raise ValueError("trim needs propellers (thrust_nodes) and an 'elevator' control.")
    beam = model.beam
    u_inf = jnp.asarray(u_inf, jnp.float64)
    q_start = reference_state(beam) if q0 is None else q0
    if thrust0 is None:
        thrust0 = 0.02 * model.gravity * 50.0 / model.n_thrust
    x0 = jnp.concatenate([to_free(beam, q_start),
                          jnp.stack([jnp.asarray(alpha0, jnp.float64),
                                     jnp.asarray(elevator0, jnp.float64),
                                     jnp.asarray(thrust0, jnp.float64)])])
    sol = newton_solve(_trim_residual, x0, (model, u_inf), max_steps=max_steps,
                       project=_project, n_load_steps=n_load_steps,
                       preconditioner=_trim_preconditioner)
    q, alpha, elevator, thrust, controls = _trim_unpack(sol.x, (model, u_inf))
    if throw:
        q = eqx.error_if(q, ~sol.converged, "trim: Newton did not converge; inspect with "
                         "throw=False (residual_norm), or start from a better alpha0/thrust0.")
    aero, loads = steady_loads(model, q, freestream_a(u_inf, alpha), controls)
    e_l = jnp.stack([-jnp.sin(alpha), 0.0, jnp.cos(alpha)])
    e_d = jnp.stack([jnp.cos(alpha), 0.0, jnp.sin(alpha)])
    return TrimSolution(q, alpha, elevator, thrust, controls, aero, loads.force_a @ e_l,
                        loads.force_a @ e_d, sol.residual_norm, sol.n_steps, sol.converged)


def divergence_sweep(model: AeroelasticModel, speeds, alpha, **kwargs):
    """Static aeroelastic solutions over ``speeds`` (m/s) with ``throw=False``: the tip
    deflection grows without bound as U approaches static divergence (vmapped)."""
    speeds = jnp.asarray(speeds, jnp.float64)
    fn = lambda u: static_aeroelastic(model, u, alpha, throw=False, **kwargs)  # noqa: E731
    return jax.vmap(fn)(speeds)
