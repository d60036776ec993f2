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

from .. import results
from .._jit import jit_entry
from ..beam import (
    free_dofs,
    from_free,
    reference_state,
    rescale_free,
    static_residual,
    tangent_stiffness,
    to_free,
)
from ..rotation import rotation_y
from ..uvlm import FlowConditions, steady_solve
from ._mapping import nodal_aero_loads
from ._model import AeroelasticModel, lattice, rigid_body_resultant, structural_loads
from ._newton import newton_solve

_WAKE_LENGTH_FACTOR = 1000.0  # horseshoe length in units of the largest lattice extent
TRIM_MAX_ALPHA = float(np.deg2rad(30.0))
"""Largest trimmed angle of attack (rad, 30 deg): a converged trim beyond it is reported as
``TRIM_IMPLAUSIBLE``."""
TRIM_IMPLAUSIBLE = results.IMPLAUSIBLE
"""Trim result code: Newton converged, but to ``|alpha| > TRIM_MAX_ALPHA`` (no trim)."""


def freestream_a(u_inf, alpha, beta=0.0) -> Float[Array, "3"]:
    """Free stream in A (m/s) at angle of attack ``alpha`` and sideslip ``beta`` (rad)."""
    return u_inf * jnp.stack([jnp.cos(alpha) * jnp.cos(beta), jnp.sin(beta),
                              jnp.sin(alpha) * jnp.cos(beta)])


def gravity_in_a(g, pitch) -> Float[Array, "3"]:
    """Gravity (m/s^2) in A for a body pitched by ``pitch`` (rad) with zero roll and yaw."""
    return rotation_y(pitch).T @ jnp.stack([0.0, 0.0, -g])


def _steady_solution(model: AeroelasticModel, q, u_inf_a, controls):
    """(deformed lattice, bound circulation, UVLMLoads) of the steady VLM at nodal state ``q``,
    horseshoe wakes along the free stream."""
    lat, _ = lattice(model, q, controls=controls)
    ext = jnp.max(jnp.stack([jnp.max(jnp.abs(s.vertices_a)) for s in lat]))
    gam, _, _, loads = steady_solve(lat, FlowConditions(u_inf_a), model.rho,
                                    core_radius=model.core_radius,
                                    wake_length=_WAKE_LENGTH_FACTOR * jnp.maximum(ext, 1.0))
    return lat, gam, loads


def steady_loads(model: AeroelasticModel, q, u_inf_a, controls):
    """Steady VLM on the lattice deformed by ``q``: (nodal loads (n, 6) in A, UVLMLoads)."""
    lat, _, loads = _steady_solution(model, q, u_inf_a, controls)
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
    return jnp.concatenate([rescale_free(model.beam, x[:n_free], q_fixed), x[n_free:]])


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


_STATIC_AE_FAILED = ("static_aeroelastic: Newton did not converge{detail} (beyond static "
                     "divergence, or too large a load); inspect with throw=False "
                     "(residual_norm).")


def static_aeroelastic(model: AeroelasticModel, u_inf, alpha, *, controls=None, thrust=None,
                       gravity: bool = True, q0=None, max_steps: int = 40,
                       n_load_steps: int = 4, throw: bool = True) -> StaticAeroelasticSolution:
    """Nonlinear static aeroelastic equilibrium of a clamped model in a free stream.

    ``u_inf`` (m/s), ``alpha`` (rad, incidence of the free stream in the x_a-z_a plane);
    ``controls`` (c,) rad, ``thrust`` (p,) N; gravity along -z_a when ``gravity``. The loads
    are applied in ``n_load_steps`` increments (large deflections). Raises
    (``throw``) with the residual when Newton does not converge (e.g. beyond divergence): a
    ``RuntimeError`` after the compiled solve, or ``eqx.error_if`` under an outer
    transformation. The compiled solve itself (one program per mesh, ``gravity``,
    ``max_steps`` and ``n_load_steps``) has no Python callback, so the persistent compilation
    cache keeps it.
    """
    # floats as float64 arrays: a Python float would be static to filter_jit (a new speed or
    # incidence compiled again)
    u_inf, alpha = jnp.asarray(u_inf, jnp.float64), jnp.asarray(alpha, jnp.float64)
    sol = _static_aeroelastic_jit(model, u_inf, alpha, controls=controls, thrust=thrust,
                                  gravity=gravity, q0=q0, max_steps=max_steps,
                                  n_load_steps=n_load_steps)
    if not throw:
        return sol
    if not isinstance(sol.converged, jax.core.Tracer):
        if not bool(sol.converged):
            raise RuntimeError(_STATIC_AE_FAILED.format(
                detail=f" (residual max-norm {float(sol.residual_norm):.3e})"))
        return sol
    q = eqx.error_if(sol.q, ~sol.converged, _STATIC_AE_FAILED.format(detail=""))
    return eqx.tree_at(lambda s_: s_.q, sol, q)


@eqx.filter_jit
def _static_aeroelastic_jit(model, u_inf, alpha, *, controls, thrust, gravity, q0, max_steps,
                            n_load_steps):
    beam = model.beam
    args, q_start = _clamped_static_args(model, u_inf, alpha, controls, thrust, gravity, q0,
                                         "static_aeroelastic")
    sol = newton_solve(_static_residual_free, to_free(beam, q_start), args,
                       max_steps=max_steps, project=_project, n_load_steps=n_load_steps,
                       preconditioner=_static_preconditioner)
    q = from_free(beam, sol.x, reference_state(beam))
    aero, loads = steady_loads(model, q, args[1], args[2])
    return StaticAeroelasticSolution(q, aero, loads.lift, loads.drag, loads.force_a,
                                     sol.residual_norm, sol.n_steps, sol.converged)


def _clamped_static_args(model, u_inf, alpha, controls, thrust, gravity, q0, what: str):
    """The residual arguments ``(model, u_inf_a, controls, thrust, gravity_a)`` of a clamped
    static equilibrium (:func:`_static_residual_free`) and its starting state (default: the
    reference), for :func:`static_aeroelastic` and ``static_continuation`` (``what``)."""
    if model.free_flying:
        raise ValueError(f"{what} needs a clamped model; use trim() for an aircraft.")
    beam = model.beam
    controls = jnp.zeros(model.n_controls) if controls is None else jnp.asarray(controls)
    thrust = jnp.zeros(model.n_thrust) if thrust is None else jnp.asarray(thrust)
    u_inf_a = freestream_a(jnp.asarray(u_inf, jnp.float64), jnp.asarray(alpha, jnp.float64))
    g_a = jnp.stack([0.0, 0.0, -model.gravity]) * (1.0 if gravity else 0.0)
    q_start = reference_state(beam) if q0 is None else jnp.asarray(q0, jnp.float64)
    if q_start.shape != (beam.n_nodes, 6):
        raise ValueError(f"{what}: q0 must have shape ({beam.n_nodes}, 6); got "
                         f"{q_start.shape}.")
    return (model, u_inf_a, controls, thrust, g_a), q_start


# ----------------------------------------------------------------------------------------------
# trim of the free-flying aircraft
# ----------------------------------------------------------------------------------------------


class TrimSolution(eqx.Module):
    """Trimmed level flight: state ``q`` (n, 6), ``alpha`` (rad, = pitch), ``elevator`` (rad),
    ``thrust`` (N per propeller), ``controls`` (c,) rad, the aerodynamic loads, diagnostics.

    ``balance`` (3,): the longitudinal balance residual ``(F_x (N), F_z (N), M_y (N m))`` of all
    external loads (aerodynamic, thrust, gravity) in A about the origin of A, with the sign of
    :func:`rigid_body_resultant` of the structural residual (zero at trim).
    ``residual_norm``: max-norm of the whole trim residual (structural equilibrium in N, N m
    and the balance) at the returned state. ``result``: ``NEWTON_SUCCESS`` (0),
    ``NEWTON_MAX_STEPS_REACHED`` (1), ``NEWTON_NONFINITE`` (2) or ``TRIM_IMPLAUSIBLE`` (3:
    converged to ``|alpha| > 30 deg``, outside the attached-flow range: no trim).
    """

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
    balance: Float[Array, "3"]
    result: Int[Array, ""]


def _trim_unpack(x, args):
    model = args[0]
    beam = model.beam
    n_free = len(to_free(beam, reference_state(beam)))
    q = from_free(beam, x[:n_free], reference_state(beam))
    alpha, elevator, thrust = x[n_free], x[n_free + 1], x[n_free + 2]
    controls = jnp.zeros(model.n_controls).at[model.control_index("elevator")].set(elevator)
    return q, alpha, elevator, thrust, controls


def _trim_aero(x, args):
    """Nodal aerodynamic loads (n, 6) in A at the trim unknowns ``x`` (the only UVLM call)."""
    model, u_inf = args
    q, alpha, _, _, controls = _trim_unpack(x, args)
    return steady_loads(model, q, freestream_a(u_inf, alpha), controls)[0]


def _trim_residual_given_aero(x, aero, args, lam):
    """(trim residual (n,), BeamLoads, q) with the aerodynamic nodal loads ``aero`` given."""
    model, _ = args
    q, alpha, _, thrust, _ = _trim_unpack(x, args)
    loads = structural_loads(model, aero, thrust * jnp.ones(model.n_thrust),
                             gravity_in_a(model.gravity, alpha)).scale(lam)
    r = static_residual(model.beam, loads, q)
    balance = rigid_body_resultant(model, q, r)  # = -(total external load); internal cancels
    return jnp.concatenate([to_free(model.beam, r), balance[_BALANCE]]), loads, q


_BALANCE = np.array([0, 2, 4])  # F_x, F_z, M_y: the longitudinal balance of level flight
# finite-difference steps of the trim columns of the quasi-Newton Jacobian (alpha and elevator
# in rad, thrust relative); they only shape the approximate Jacobian, never a result
_FD_STEP = np.array([1e-6, 1e-6, 1e-6])


def _trim_residual(x, args, lam):
    return _trim_residual_given_aero(x, _trim_aero(x, args), args, lam)[0]


def _trim_approx_jacobian(x, args, lam):
    """Exact trim residual and the LU factors of a cheap approximation ``P`` of its Jacobian.

    ``P`` has (i) the structural tangent with the aerodynamic loads frozen at ``x`` (exact but
    for the aerodynamic stiffness, element-wise assembled), (ii) the columns of AoA, elevator
    and thrust by forward differences of the residual (one batched UVLM evaluation of 3
    states; the internal forces cancel exactly), and (iii) the balance rows of the frozen-aero
    tangent (the rigid-body resultant of each tangent column). Only the aerodynamic stiffness
    d(aero loads)/dq is missing, so the quasi-Newton iteration contracts at the rate
    ``|I - P^-1 J|`` (about 0.07 per iteration on the hale at 30 m/s) while the UVLM is never
    differentiated (fast compilation and run).
    """
    model, _ = args
    n = x.shape[0]
    n_free = n - 3
    h = jnp.asarray(_FD_STEP) * jnp.stack([1.0, 1.0, jnp.maximum(1.0, jnp.abs(x[-1]))])
    shifts = jnp.zeros((3, n), x.dtype).at[:, n_free:].set(jnp.diag(h))
    x_aero = jnp.concatenate([x[None], x[None] + shifts[:2]])  # thrust does not change aero
    aero = jax.vmap(_trim_aero, (0, None))(x_aero, args)
    xs = jnp.concatenate([x[None], x[None] + shifts])
    aeros = jnp.concatenate([aero, aero[:1]])
    rs = jax.vmap(lambda x_, a_: _trim_residual_given_aero(x_, a_, args, lam)[0])(xs, aeros)
    r = rs[0]
    cols = ((rs[1:] - r[None]) / h[:, None]).T  # (n, 3)
    _, loads, q = _trim_residual_given_aero(x, aero[0], args, lam)
    free = free_dofs(model.beam)
    k = tangent_stiffness(model.beam, loads, q)[:, free]  # (6 n_nodes, n_free)
    rows = jax.vmap(lambda col: rigid_body_resultant(model, q, col.reshape(-1, 6)),
                    in_axes=1)(k)[:, _BALANCE].T  # (3, n_free)
    p = jnp.zeros((n, n), x.dtype).at[:n_free, :n_free].set(k[free])
    p = p.at[n_free:, :n_free].set(rows).at[:, n_free:].set(cols)
    return r, jax.scipy.linalg.lu_factor(p)


def _trim_preconditioner(x, args, lam, jvp_fn):
    """Newton-Krylov baseline (``krylov=True``): block upper-triangular approximation of the
    trim Jacobian: the structural tangent, the exact columns of the trim unknowns (AoA,
    elevator, thrust: 3 jvps of the linearization) and zero for the (aeroelastic) dependence of
    the balance on the deformation."""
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


def _report_failure(residual_norm, result):
    jax.debug.print("trim: Newton did not converge: result {r} (1: max_steps reached, "
                    "2: non-finite), residual max-norm {n:.3e}", r=result, n=residual_norm)


_TRIM_FAILED = ("trim: Newton did not converge{detail}; inspect with throw=False "
                "(residual_norm, result), or start from a better alpha0/thrust0, raise "
                "max_steps or n_load_steps (or the speed: no trim exists below the stall "
                "speed).")


def trim(model: AeroelasticModel, u_inf, *, alpha0=0.05, elevator0=0.0, thrust0=None,
         q0=None, max_steps: int = 40, n_load_steps: int = 1, throw: bool = True,
         krylov: bool = False) -> TrimSolution:
    """Trim a free-flying model in steady level flight at ``u_inf`` (m/s).

    One Newton system for the structural equilibrium plus the longitudinal force and
    pitching-moment balance. Unknowns: nodal DOFs, AoA, elevator, thrust per propeller (equal on
    all). The residual is exact; the steps are quasi-Newton with the structural tangent, the
    trim-variable columns (forward differences) and frozen-aero balance rows (see
    ``_trim_approx_jacobian``), so the UVLM is never differentiated in the solve. ``krylov``
    (static): the previous Newton-Krylov solver (GMRES on the exact Jacobian), kept as a
    baseline; it compiles and runs several times slower.
    Differentiable in every array leaf of the model and ``u_inf`` by the implicit function
    theorem (GMRES on exact Jacobian-vector products, preconditioned by the approximation).
    One jitted program per mesh, ``max_steps``, ``n_load_steps`` and ``krylov``; ``throw`` is
    applied outside it. Non-convergence (``result`` 1 or 2) raises when ``throw``, with the
    residual max-norm in the message (or printed first when called under an outer
    transformation); with ``throw=False`` inspect ``converged``, ``result``, ``residual_norm``.
    """
    # floats as strong float64 arrays: a Python float is static to filter_jit (a new speed would
    # compile again) and a weakly typed array another signature (a second program)
    def f64(x):
        return None if x is None else jnp.asarray(x, jnp.float64)

    sol = _trim_jit(model, f64(u_inf), alpha0=f64(alpha0), elevator0=f64(elevator0),
                    thrust0=f64(thrust0), q0=q0, max_steps=max_steps,
                    n_load_steps=n_load_steps, krylov=krylov)
    if not throw:
        return sol
    if not isinstance(sol.converged, jax.core.Tracer):
        if not bool(sol.converged):
            raise RuntimeError(_TRIM_FAILED.format(
                detail=f" (result {int(sol.result)}: 1 max_steps reached, 2 non-finite, 3 a "
                       f"root with |alpha| > 30 deg; "
                       f"residual max-norm {float(sol.residual_norm):.3e})"))
        return sol
    jax.lax.cond(sol.converged, lambda: None,
                 lambda: _report_failure(sol.residual_norm, sol.result))
    q = eqx.error_if(sol.q, ~sol.converged, _TRIM_FAILED.format(
        detail=" (the residual max-norm and result code are printed above)"))
    return eqx.tree_at(lambda s_: s_.q, sol, q)


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)  # counts the traces (tests: no recompile)
def _trim_jit(model, u_inf, *, alpha0, elevator0, thrust0, q0, max_steps, n_load_steps,
              krylov):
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
    args = (model, u_inf)
    if krylov:
        sol = newton_solve(_trim_residual, x0, args, max_steps=max_steps, project=_project,
                           n_load_steps=n_load_steps, preconditioner=_trim_preconditioner)
    else:
        sol = newton_solve(_trim_residual, x0, args, max_steps=max_steps, project=_project,
                           n_load_steps=n_load_steps, approx_jacobian=_trim_approx_jacobian)
    q, alpha, elevator, thrust, controls = _trim_unpack(sol.x, args)
    u_inf_a = freestream_a(u_inf, alpha)
    aero, loads = steady_loads(model, q, u_inf_a, controls)
    res = _trim_residual_given_aero(jax.lax.stop_gradient(sol.x), jax.lax.stop_gradient(aero),
                                    jax.lax.stop_gradient(args), 1.0)[0]
    residual_norm = jnp.max(jnp.abs(res))
    balance = _trim_residual_given_aero(sol.x, aero, args, 1.0)[0][-3:]
    e_l = jnp.stack([-jnp.sin(alpha), 0.0, jnp.cos(alpha)])
    e_d = jnp.stack([jnp.cos(alpha), 0.0, jnp.sin(alpha)])
    # A root outside the attached-flow range of the (inviscid) VLM is not a level-flight trim
    # (e.g. a Newton path that wandered to alpha = 4.7 rad below the stall speed).
    plausible = jnp.abs(alpha) <= TRIM_MAX_ALPHA
    converged = sol.converged & plausible
    result = jnp.where(sol.converged & ~plausible, TRIM_IMPLAUSIBLE, sol.result)
    return TrimSolution(q, alpha, elevator, thrust, controls, aero, loads.force_a @ e_l,
                        loads.force_a @ e_d, residual_norm, sol.n_steps, converged,
                        balance, result)


class WingSummary(eqx.Module):
    """Static outputs of the starboard half of the lifting surface named ``"wing"``, in A.

    ``tip_deflection`` (m): vertical (z_a) displacement of the starboard tip node from its
    reference (undeformed, dihedral included) position; ``tip_height`` (m): z_a of the tip
    above the root; ``inward_tip_displacement`` (m): reference minus deformed y_a of the tip;
    ``tip_position_a`` (3,) m; ``root_moment_a`` (3,) N m: moment about the wing root (the origin
    of A) of all external loads (aerodynamic, thrust, gravity) on the starboard wing nodes,
    i.e. the internal load the root carries (exactly, for the discretised structure);
    ``root_bending_moment`` (N m): its x_a component (flap bending, tip up positive);
    ``root_element_bending_moment`` (N m): the flap bending moment ``S [gamma; kappa]`` of the
    starboard root element at its (reduced) integration point, half an element outboard (the
    value codes that report element loads from strains give; less than the root value by
    about the root shear force times half the element length).
    """

    tip_deflection: Float[Array, ""]
    tip_height: Float[Array, ""]
    inward_tip_displacement: Float[Array, ""]
    tip_position_a: Float[Array, "3"]
    root_moment_a: Float[Array, "3"]
    root_bending_moment: Float[Array, ""]
    root_element_bending_moment: Float[Array, ""]


@eqx.filter_jit
def wing_summary(model: AeroelasticModel, sol: TrimSolution) -> WingSummary:
    """Tip deflection, inward tip displacement and root bending moment of a trimmed aircraft
    whose lifting surface ``"wing"`` runs from the port tip through the reference node to the
    starboard tip (as in :func:`jaxsharp.cases.hale`)."""
    from ..beam import element_strains, external_forces

    names = [s.name for s in model.surfaces]
    if "wing" not in names:
        raise ValueError(f"wing_summary needs a surface named 'wing'; the model has {names}.")
    nodes = list(model.surfaces[names.index("wing")].nodes)
    if model.reference_node not in nodes:
        raise ValueError("wing_summary: the wing must pass through the reference node.")
    starboard = np.asarray(nodes[nodes.index(model.reference_node) + 1:])
    tip = int(starboard[-1])
    ref = reference_state(model.beam)
    loads = structural_loads(model, sol.aero_nodal_a, sol.thrust * jnp.ones(model.n_thrust),
                             gravity_in_a(model.gravity, sol.alpha))
    ext = external_forces(model.beam, loads, sol.q)
    mask = np.zeros((model.beam.n_nodes, 1))
    mask[starboard] = 1.0
    root = rigid_body_resultant(model, sol.q, ext * mask)[3:]
    r_tip = sol.q[tip, :3]
    en = np.asarray(model.beam.element_nodes)
    pair = {model.reference_node, int(starboard[0])}
    e_root = next(e for e in range(len(en)) if set(en[e].tolist()) == pair)
    stress = model.beam.stiffness[e_root] @ element_strains(model.beam, sol.q)[e_root]
    # flap bending about x_a: the y_b component of the section moment times y_b . x_a
    y_b_a = model.beam.element_frames_ab[e_root][:, 1]
    m_elem = stress[4] * y_b_a[0]
    return WingSummary(r_tip[2] - ref[tip, 2], r_tip[2] - sol.q[model.reference_node, 2],
                       ref[tip, 1] - r_tip[1], r_tip, root, root[0], m_elem)


def divergence_sweep(model: AeroelasticModel, speeds, alpha, **kwargs):
    """Static aeroelastic solutions over ``speeds`` (m/s) with ``throw=False``: the tip
    deflection grows without bound as U approaches static divergence (vmapped)."""
    speeds = jnp.asarray(speeds, jnp.float64)
    fn = lambda u: static_aeroelastic(model, u, alpha, throw=False, **kwargs)  # noqa: E731
    return jax.vmap(fn)(speeds)


@eqx.filter_jit
def divergence_matrices(model: AeroelasticModel):
    """``(K, K_a)`` on the free DOFs of a clamped ``model`` at its reference state: the
    structural tangent stiffness and the aerodynamic stiffness per unit ``U^2``
    (:func:`static_divergence_speed`, whose ``J(U) = K - U^2 K_a``)."""
    q0 = reference_state(model.beam)
    free = free_dofs(model.beam)
    zero_c, zero_p, zero_g = jnp.zeros(model.n_controls), jnp.zeros(model.n_thrust), jnp.zeros(3)

    def residual_free(x, u):
        q = from_free(model.beam, x, q0)
        return to_free(model.beam, _full_residual(model, q, freestream_a(u, 0.0), zero_c,
                                                  zero_p, zero_g))

    x0 = q0.reshape(-1)[free]
    j1 = jax.jacfwd(residual_free)(x0, jnp.asarray(1.0))  # K - K_a (U = 0 has no flow)
    k_a = (j1 - jax.jacfwd(residual_free)(x0, jnp.asarray(2.0))) / 3.0
    return j1 + k_a, k_a


def static_divergence_speed(model: AeroelasticModel):
    """Static divergence speed (m/s) of a clamped model about its undeformed reference state at
    zero incidence, from the steady aeroelastic eigenproblem.

    At zero incidence the steady VLM loads vanish at the reference state and are ``U^2`` times a
    function of the shape, so the tangent of the static residual on the free DOFs is
    ``J(U) = K - U^2 K_a`` (``K``: structural tangent stiffness, ``K_a``: aerodynamic stiffness
    per unit ``U^2``, from ``J`` at 1 and 2 m/s by ``jax.jacfwd``). Divergence is the lowest
    speed at which ``J`` is singular: ``U_D = 1 / sqrt(mu_max)`` for the largest positive real
    eigenvalue ``mu_max`` of ``K^-1 K_a``. Returns NaN when there is none (no divergence).
    This is the ``s = 0`` crossing of the linear dynamic model (whose closed far wake is the
    horseshoe wake here).
    """
    if model.free_flying:
        raise ValueError("static_divergence_speed: the model is free-flying (clamped wings only).")
    k_s, k_a = divergence_matrices(model)
    lam = np.linalg.eigvals(np.linalg.solve(np.asarray(k_s), np.asarray(k_a)))
    ok = (np.abs(lam.imag) <= 1e-9 * np.abs(lam)) & (lam.real > 0)
    lam_real = lam.real[ok]
    if lam_real.size == 0:
        return float("nan")
    return float(1.0 / np.sqrt(lam_real.max()))


class DragBreakdown(eqx.Module):
    """Where the trimmed aircraft's drag comes from, and what balances it (N; per surface in the
    order of ``surface_names``).

    - ``near_field_drag_n``, ``near_field_lift_n`` (S,): Kutta-Joukowski forces on each
      surface's bound vortices (the loads the trim balances) along / normal to the wind;
    - ``trefftz_drag_n``, ``trefftz_lift_n`` (S,): the same from the far field
      (:func:`~jaxsharp.uvlm.trefftz_plane`, the wake straight along the wind from the
      deformed trailing edges), an independent induced-drag estimate;
    - ``thrust_a`` (p, 3): each propeller's force in A (its follower direction turned with its
      node's rotation); ``thrust_inclination`` (p,) rad: the angle of each between its line and
      the flight direction (``-wind``); ``thrust_along_flight_n``: the total thrust component
      along the flight direction;
    - ``weight_n``: the total weight;
    - ``wind_axes_balance`` (2,): the sum of all external forces (aerodynamic, thrust, gravity)
      along the wind and along the lift direction; zero at trim, to the trim tolerance.

    The inviscid lattice has no profile or friction drag: all of its drag is induced drag. The
    far field is accurate only where the spanwise spacing is below the distance between wake
    sheets (a tail close to the wing's wake needs a finer mesh; README, drag of the trimmed hale).
    """

    surface_names: tuple[str, ...] = eqx.field(static=True)
    near_field_drag_n: Float[Array, " s"]
    near_field_lift_n: Float[Array, " s"]
    trefftz_drag_n: Float[Array, " s"]
    trefftz_lift_n: Float[Array, " s"]
    thrust_a: Float[Array, "p 3"]
    thrust_inclination: Float[Array, " p"]
    thrust_along_flight_n: Float[Array, ""]
    weight_n: Float[Array, ""]
    wind_axes_balance: Float[Array, "2"]


def _resultant_force(model, q, loads):
    from ..beam import external_forces

    return rigid_body_resultant(model, q, external_forces(model.beam, loads, q))[:3]


@jit_entry
def drag_breakdown(model: AeroelasticModel, sol: TrimSolution, u_inf) -> DragBreakdown:
    """The :class:`DragBreakdown` of a trim solution ``sol`` of ``model`` at ``u_inf`` (m/s)."""
    from ..beam import zero_loads
    from ..rotation import crv_to_dcm
    from ..uvlm import lift_drag_directions, trefftz_plane

    u_inf_a = freestream_a(u_inf, sol.alpha)
    e_lift, e_drag = lift_drag_directions(u_inf_a)
    lat, gam, loads = _steady_solution(model, sol.q, u_inf_a, sol.controls)
    far = trefftz_plane(lat, gam, u_inf_a, model.rho)
    idx = np.asarray(model.thrust_nodes, dtype=int)
    thrust = sol.thrust * jnp.ones(model.n_thrust)
    if model.n_thrust:
        rot = jax.vmap(crv_to_dcm)(sol.q[idx, 3:])
        thrust_a = thrust[:, None] * jnp.einsum("pij,pj->pi", rot, model.thrust_direction)
    else:
        thrust_a = jnp.zeros((0, 3))
    unit = thrust_a / jnp.maximum(jnp.linalg.norm(thrust_a, axis=1, keepdims=True), 1e-300)
    inclination = jnp.arccos(jnp.clip(-(unit @ e_drag), -1.0, 1.0))
    base = zero_loads(model.beam)
    weight_a = _resultant_force(model, sol.q, eqx.tree_at(
        lambda b: b.gravity_a, base, gravity_in_a(model.gravity, sol.alpha)))
    total = (loads.force_a + jnp.sum(thrust_a, axis=0) + weight_a)
    return DragBreakdown(
        tuple(s.name for s in model.surfaces), loads.surface_force_a @ e_drag,
        loads.surface_force_a @ e_lift, far.surface_drag_n, far.surface_lift_n, thrust_a,
        inclination, -jnp.sum(thrust_a, axis=0) @ e_drag, jnp.linalg.norm(weight_a),
        jnp.stack([total @ e_drag, total @ e_lift]))
