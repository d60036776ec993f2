"""Nonlinear time marching of the coupled aircraft (or clamped wing): UVLM + Newmark beam.

One pure step ``t -> t + dt`` (DESIGN.md §5):

1. the structure at ``t + dt`` is predicted (weak coupling: Newmark predictor
   ``q + dt q_dot + dt^2/2 q_ddot``, rigid body likewise) or taken from the previous
   sub-iteration (strong coupling);
2. the lattice (Eq. 12) and its vertex velocities relative to A follow from that structure and
   the control inputs; the air moves relative to A with ``u_inf_a - v_a - w_a x r`` plus the gust
   field (evaluated in G along the flight path);
3. one UVLM step from the aerodynamic state at ``t`` gives the panel forces at ``t + dt``, mapped
   to nodal forces and moments (Eq. 13, virtual work);
4. one implicit Newmark step of the (free-flying) beam with those aerodynamic loads (dead, in A),
   the propellers' thrust (follower) and gravity (rotating with the attitude).

With ``n_subiterations = k > 0`` (strong coupling) steps 2-4 are repeated ``k`` more times, each
from the same state at ``t``, on a structure at ``t + dt`` relaxed between the previous input and
output (Aitken's dynamic relaxation, starting from ``relaxation``; or, with ``quasi_newton``,
interface quasi-Newton IQN-ILS, whose least-squares inverse Jacobian of the passes so far
cancels several modes of either sign at once where Aitken's single factor cannot), so the
aerodynamic and structural states at ``t + dt`` agree; the last fixed-point residual of the
structure is reported, and with ``coupling_tolerance`` the passes stop once one moves the
structure by less. All passes are one traced pass inside a loop (one compilation).
Relaxation matters when light members carry large aerodynamic added mass: on the
``hale`` aircraft the tail and fin (0.08 kg/m, 1 m chord) have about as much added mass as
structural mass in roll, and the weakly coupled march (and plain Gauss-Seidel sub-iterations)
is then unstable at a growth of about 1.2 per step, whatever ``dt`` (the classic added-mass
instability of partitioned schemes).

Everything is a pure function of arrays, marched with ``lax.scan`` and checkpointed per step, so
any output is differentiable in forward and reverse mode with respect to the model, the initial
state, the inputs and the gust (the beam step by the implicit function theorem, the UVLM step
directly).

Clamped models (``model.free_flying = False``) stand in a wind tunnel: the free stream
``u_inf_a`` blows over a structure fixed at its clamped nodes, A = G.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .. import results
from ..beam import (
    RESULT_SUCCESS,
    DynamicState,
    Newmark,
    element_strains,
    initial_state,
    newmark_solve,
    reference_state,
)
from ..rigid import euler_angles, position_g_step, quat_ga_step
from ..rotation import euler_to_quat, quat_to_dcm
from ..uvlm import FlowConditions, PrescribedWake, UVLMState, WakeConvection, init_state, uvlm_step
from ._mapping import nodal_aero_loads
from ._model import AeroelasticModel, lattice, structural_loads

__all__ = [
    "CoupledSettings",
    "CoupledState",
    "CoupledOutputs",
    "CoupledSolution",
    "coupled_initial_state",
    "coupled_step",
    "coupled_simulate",
    "trimmed_initial_state",
]


class CoupledSettings(eqx.Module):
    """Strategy of the coupled march (static except the Newmark arrays).

    ``newmark``: beam integrator (its ``free_flying`` must match the model); ``wake``: UVLM wake
    convection (prescribed, free or frozen); ``n_subiterations``: 0 = weak (loose) coupling, k > 0
    = strong coupling with k extra aero-structure passes per step; ``relaxation``: the first
    sub-iteration's under-relaxation factor (0 < relaxation <= 1; later ones by Aitken's rule,
    module docstring); ``quasi_newton``: accelerate the sub-iterations by interface
    quasi-Newton (IQN-ILS) instead of Aitken's rule; ``coupling_tolerance`` (m): skip the
    remaining sub-iterations once a pass moved the structure by less (0: always all of them);
    ``m_wake``: wake rows (fixed
    wake length ``m_wake U dt``); ``far_wake``: close the wake with a semi-infinite last row
    (default; :mod:`jaxsharp.uvlm._wake`), as the steady horseshoe wake of trim and the static
    solution does. Without it the truncated wake ends in a starting vortex ``m_wake U dt``
    behind each trailing edge: on an aircraft whose tail sits about one wake length behind the
    wing it changes the tail load, and the trimmed state is no equilibrium of the march.
    """

    newmark: Newmark
    wake: WakeConvection = eqx.field(static=True)
    n_subiterations: int = eqx.field(static=True)
    relaxation: float = eqx.field(static=True)
    m_wake: int = eqx.field(static=True)
    far_wake: bool = eqx.field(static=True)
    quasi_newton: bool = eqx.field(static=True)
    coupling_tolerance: float = eqx.field(static=True)

    def __init__(self, newmark: Newmark | None = None, *, wake: WakeConvection | None = None,
                 n_subiterations: int = 0, relaxation: float = 0.5, m_wake: int = 40,
                 free_flying: bool = True, far_wake: bool = True, quasi_newton: bool = False,
                 coupling_tolerance: float = 0.0):
        self.newmark = (Newmark(free_flying=free_flying, reference_node=0) if newmark is None
                        else newmark)
        self.wake = PrescribedWake() if wake is None else wake
        self.n_subiterations = int(n_subiterations)
        self.m_wake = int(m_wake)
        self.far_wake = bool(far_wake)
        self.quasi_newton = bool(quasi_newton)
        self.coupling_tolerance = float(coupling_tolerance)
        if not self.coupling_tolerance >= 0.0:
            raise ValueError(f"CoupledSettings.coupling_tolerance (m) must be >= 0, got "
                             f"{self.coupling_tolerance}.")
        self.relaxation = float(relaxation)
        if not 0.0 < self.relaxation <= 1.0:
            raise ValueError(f"CoupledSettings.relaxation must be in (0, 1], got "
                             f"{self.relaxation}.")
        if self.n_subiterations < 0:
            raise ValueError(f"CoupledSettings.n_subiterations must be >= 0, got "
                             f"{self.n_subiterations}.")
        if self.m_wake < 1 + self.far_wake:
            raise ValueError(f"CoupledSettings.m_wake (wake rows) must be >= "
                             f"{1 + self.far_wake}{' with far_wake' if self.far_wake else ''}, "
                             f"got {self.m_wake}.")


class CoupledState(eqx.Module):
    """State of the coupled system at one time: the beam (:class:`~jaxsharp.beam.DynamicState`,
    incl. rigid-body velocities, attitude ``quat_ga`` and ``position_g``), the UVLM
    (:class:`~jaxsharp.uvlm.UVLMState`, in A) and the control deflections ``controls`` (c,) rad
    at that time (their rate over a step moves the lattice)."""

    beam: DynamicState
    aero: UVLMState
    controls: Float[Array, " c"]


class CoupledOutputs(eqx.Module):
    """Outputs recorded per step (at ``t + dt``), all SI, in A unless named ``_g``.

    ``time`` s; ``position_g`` (3,) m (flight path); ``euler`` (3,) rad (roll, pitch, yaw);
    ``v_a`` m/s, ``w_a`` rad/s (3,) body velocities; ``q`` (n, 6) nodal DOFs; ``tip_deflection``
    m (z_a of ``tip_node`` above its reference); ``root_moment_b`` (3,) N m internal moment
    (torsion, bending about y_b, bending about z_b) of ``root_element`` from its strains;
    ``aero_force_a``, ``aero_moment_a`` (3,) total aerodynamic force and moment about the origin
    of A; ``lift`` N; ``controls`` (c,) rad; ``thrust`` (p,) N; ``newton_result``,
    ``newton_steps`` of the beam step; ``coupling_change`` m: the largest nodal displacement
    between the structure the last aerodynamic pass was computed on and the structure it
    produced (strong coupling: the last fixed-point residual; weak coupling: the predictor's
    error).
    """

    time: Float[Array, ""]
    position_g: Float[Array, "3"]
    euler: Float[Array, "3"]
    v_a: Float[Array, "3"]
    w_a: Float[Array, "3"]
    q: Float[Array, "n 6"]
    tip_deflection: Float[Array, ""]
    root_moment_b: Float[Array, "3"]
    aero_force_a: Float[Array, "3"]
    aero_moment_a: Float[Array, "3"]
    lift: Float[Array, ""]
    controls: Float[Array, " c"]
    thrust: Float[Array, " p"]
    newton_result: Int[Array, ""]
    newton_steps: Int[Array, ""]
    coupling_change: Float[Array, ""]


class CoupledSolution(eqx.Module):
    """:func:`coupled_simulate` result: ``final`` state and ``outputs`` stacked over steps."""

    final: CoupledState
    outputs: CoupledOutputs


# ------------------------------------------------------------------------------------------------
# Helpers
# ------------------------------------------------------------------------------------------------


def wing_monitor_nodes(model: AeroelasticModel):
    """(tip node, root element) of the surface named 'wing' (or of the first surface), from
    static connectivity only: its last attached node (the starboard tip: surfaces run from port
    to starboard, or from the root outward), and the element joining the reference (or first
    clamped) node to the next node of that surface towards the tip."""
    names = [s.name for s in model.surfaces]
    nodes = list(model.surfaces[names.index("wing")].nodes if "wing" in names
                 else model.surfaces[0].nodes)
    tip = int(nodes[-1])
    root = model.reference_node if model.free_flying else int(model.beam.clamped_nodes[0])
    en = np.asarray(model.beam.element_nodes)
    root_element = 0
    if root in nodes and nodes.index(root) + 1 < len(nodes):
        nxt = nodes[nodes.index(root) + 1]
        hits = [e for e in range(len(en)) if set(en[e].tolist()) == {root, nxt}]
        root_element = int(hits[0]) if hits else 0
    return tip, root_element


def _far_wake_length(lat):
    """Length (m) of the far-wake closure: that of the steady horseshoe wakes of trim and the
    static solution (1000 times the largest lattice extent)."""
    from ._static import _WAKE_LENGTH_FACTOR

    ext = jnp.max(jnp.stack([jnp.max(jnp.abs(s.vertices_a)) for s in lat]))
    return _WAKE_LENGTH_FACTOR * jnp.maximum(ext, 1.0)


def flow_conditions(model: AeroelasticModel, beam: DynamicState, u_inf_a, field):
    """The :class:`~jaxsharp.uvlm.FlowConditions` of ``model`` in the beam state ``beam``: free
    stream ``u_inf_a`` (m/s, A), and for a free-flying model the body velocities, attitude and
    position of A in G that the gust ``field`` is sampled with."""
    c_ga = quat_to_dcm(beam.quat_ga)
    if model.free_flying:
        return FlowConditions(u_inf_a, beam.v_a, beam.w_a, c_ga, beam.position_g, field)
    return FlowConditions(u_inf_a, None, None, None, None, field)


def predict_state(beam: DynamicState, dt) -> DynamicState:
    """Second-order Taylor predictor of the beam state at ``t + dt`` (weak coupling)."""
    q = beam.q + dt * beam.q_dot + 0.5 * dt**2 * beam.q_ddot
    q_dot = beam.q_dot + dt * beam.q_ddot
    v_a = beam.v_a + dt * beam.v_a_dot
    w_a = beam.w_a + dt * beam.w_a_dot
    quat = quat_ga_step(beam.quat_ga, beam.w_a, w_a, dt)
    pos = position_g_step(beam.position_g, beam.quat_ga, quat, beam.v_a, v_a, dt)
    return DynamicState(q, q_dot, beam.q_ddot, v_a, w_a, beam.v_a_dot, beam.w_a_dot, quat, pos)


def _fixed_point_residual(beam_out: DynamicState, beam_in: DynamicState, dt):
    """Change of what the lattice sees (displacements, and rates times ``dt``: metres and
    radians) between the structure a pass started from and the one it returned, flat."""
    d = [beam_out.q - beam_in.q, dt * (beam_out.q_dot - beam_in.q_dot),
         dt * (beam_out.v_a - beam_in.v_a), dt * (beam_out.w_a - beam_in.w_a)]
    return jnp.concatenate([x.reshape(-1) for x in d])


def _relax(beam_in: DynamicState, beam_out: DynamicState, omega) -> DynamicState:
    """``beam_in + omega (beam_out - beam_in)`` field by field (quaternion renormalized)."""
    mixed = jax.tree_util.tree_map(lambda a, b: a + omega * (b - a), beam_in, beam_out)
    return eqx.tree_at(lambda s: s.quat_ga, mixed,
                       mixed.quat_ga / jnp.linalg.norm(mixed.quat_ga))


def _aitken_init(beam: DynamicState, settings):
    """(previous fixed-point residual, previous relaxation factor) before the first pass."""
    return jnp.zeros_like(_fixed_point_residual(beam, beam, 0.0)), jnp.asarray(
        settings.relaxation, jnp.float64)


def _aitken_update(k, beam_in, beam_out, acc, dt, relaxation):
    """Next input of pass ``k >= 1`` by Aitken's dynamic relaxation (``relaxation`` first)."""
    r_prev, omega = acc
    r = _fixed_point_residual(beam_out, beam_in, dt)
    dr = r - r_prev
    den = jnp.dot(dr, dr)
    aitken = -omega * jnp.dot(r_prev, dr) / jnp.where(den > 0.0, den, 1.0)
    omega = jnp.where((k == 1) | (den <= 0.0), relaxation, jnp.clip(aitken, 0.05, 1.0))
    return _relax(beam_in, beam_out, omega), (r, omega)


def _interface_scales(dt):
    """Per-field scales that make a beam state a vector of lengths and angles: rates times
    ``dt``, accelerations times ``dt^2`` (the quasi-Newton least squares weighs them alike)."""
    return DynamicState(1.0, dt, dt**2, dt, dt, dt**2, dt**2, 1.0, 1.0)


def _to_interface(beam: DynamicState, dt):
    s = _interface_scales(dt)
    return jnp.concatenate([(a * b).reshape(-1) for a, b in zip(
        jax.tree_util.tree_leaves(beam), jax.tree_util.tree_leaves(s), strict=True)])


def _from_interface(x, like: DynamicState, dt) -> DynamicState:
    leaves, treedef = jax.tree_util.tree_flatten(like)
    scales = jax.tree_util.tree_leaves(_interface_scales(dt))
    out, i = [], 0
    for a, sc in zip(leaves, scales, strict=True):
        out.append(x[i:i + a.size].reshape(a.shape) / sc)
        i += a.size
    beam = jax.tree_util.tree_unflatten(treedef, out)
    return eqx.tree_at(lambda b: b.quat_ga, beam, beam.quat_ga / jnp.linalg.norm(beam.quat_ga))


def _quasi_newton_init(beam: DynamicState, settings):
    """Empty IQN-ILS history: differences of residuals ``V`` and of outputs ``W`` (m, n), the
    previous residual and output (n,), the number of stored differences."""
    n = _to_interface(beam, 1.0).size
    m = settings.n_subiterations
    z = jnp.zeros((m, n))
    return z, z, jnp.zeros(n), jnp.zeros(n), jnp.zeros((), jnp.int32)


def _quasi_newton_update(k, beam_in, beam_out, acc, dt, relaxation):
    """Next input of pass ``k >= 1`` by interface quasi-Newton with least squares (IQN-ILS,
    Degroote et al. 2009): the inverse Jacobian of the fixed-point residual ``r = H(x) - x``
    is approximated from the differences of the passes so far, ``x+ = H(x) + W c`` with ``c``
    minimizing ``|V c + r|``; the first update is the relaxation ``x + relaxation r``. On an
    affine map it is a Krylov method: it cancels modes of either sign at once (added-mass modes
    with factors below -1 make the plain iteration diverge), which Aitken's single factor
    cannot (tests/test_coupled_dynamics.py)."""
    big_v, big_w, r_prev, out_prev, count = acc
    x, x_out = _to_interface(beam_in, dt), _to_interface(beam_out, dt)
    r = x_out - x
    has_prev = count > 0
    big_v = jnp.where(has_prev, jnp.roll(big_v, 1, axis=0).at[0].set(r - r_prev), big_v)
    big_w = jnp.where(has_prev, jnp.roll(big_w, 1, axis=0).at[0].set(x_out - out_prev), big_w)
    # least squares by the normal equations with unit-scaled columns (their norms fall by
    # orders of magnitude as the passes converge) and a 1e-13 ridge; empty rows give c = 0
    norms = jnp.sqrt(jnp.sum(big_v**2, axis=1))
    d = jnp.where(norms > 0.0, 1.0 / jnp.where(norms > 0.0, norms, 1.0), 0.0)
    gram = (d[:, None] * d[None, :]) * (big_v @ big_v.T) + 1e-13 * jnp.eye(d.size)
    c = d * jnp.linalg.solve(gram, -d * (big_v @ r))
    x_next = jnp.where(has_prev, x_out + big_w.T @ c, x + relaxation * r)
    acc = (big_v, big_w, r, x_out, jnp.minimum(count + 1, big_v.shape[0]))
    return _from_interface(x_next, beam_in, dt), acc


def _check(model: AeroelasticModel, settings: CoupledSettings):
    if settings.newmark.free_flying != model.free_flying:
        raise ValueError(f"CoupledSettings.newmark.free_flying = {settings.newmark.free_flying} "
                         f"but model '{model.name}' has free_flying = {model.free_flying}; build"
                         " the settings with CoupledSettings(free_flying=model.free_flying).")
    if model.free_flying and settings.newmark.reference_node != model.reference_node:
        raise ValueError("CoupledSettings.newmark.reference_node must equal "
                         f"model.reference_node ({model.reference_node}).")


# ------------------------------------------------------------------------------------------------
# The step
# ------------------------------------------------------------------------------------------------


def _aero_structure_pass(model, state, beam_next, controls, thrust, dt, settings, u_inf_a,
                         field, gravity_g):
    """UVLM step on the structure ``beam_next`` at t + dt, then the beam step with its loads."""
    controls_dot = (controls - state.controls) / dt
    lat, vel = lattice(model, beam_next.q, beam_next.q_dot, controls, controls_dot)
    flow = flow_conditions(model, beam_next, u_inf_a, field)
    aero, loads = uvlm_step(lat, vel, flow, state.aero, dt, model.rho, wake=settings.wake,
                            core_radius=model.core_radius, throw=False,
                            far_wake=settings.far_wake)
    nodal = nodal_aero_loads(model.surfaces, model.beam.n_nodes, beam_next.q, lat,
                             loads.panel_force_a)
    beam_loads = structural_loads(model, nodal, thrust, jnp.zeros(3))
    beam, stats = newmark_solve(model.beam, state.beam, beam_loads, dt, settings.newmark,
                                gravity_g)
    return beam, aero, loads, stats


# traced once per step program: its second call (the loop body after the placeholder shapes) finds
# the trace of the first in equinox's cache
_pass = eqx.filter_jit(lambda beam_next, model, state, controls, thrust, dt, settings, u_inf_a,
                       field, gravity_g: _aero_structure_pass(
                           model, state, beam_next, controls, thrust, dt, settings, u_inf_a,
                           field, gravity_g))


def coupled_step(model: AeroelasticModel, state: CoupledState, controls, thrust, dt,
                 settings: CoupledSettings, *, u_inf_a=None, field=None
                 ) -> tuple[CoupledState, CoupledOutputs]:
    """One coupled step ``t -> t + dt`` (s) (module docstring).

    ``controls`` (c,) rad and ``thrust`` (p,) N at ``t + dt``; ``u_inf_a`` (3,) m/s: steady
    wind relative to G expressed in A (default zero for an aircraft flying in still air; the
    wind-tunnel free stream for a clamped model); ``field``: gust field in G (a
    :mod:`jaxsharp.gust` module) or None. Returns the new state and the outputs at ``t + dt``.
    Failures (beam Newton, non-finite circulation) are reported in the outputs, never silent:
    :func:`coupled_simulate` raises on them unless ``throw=False``.
    """
    _check(model, settings)
    dt = jnp.asarray(dt, jnp.float64)
    controls = jnp.asarray(controls, jnp.float64).reshape(model.n_controls)
    thrust = jnp.asarray(thrust, jnp.float64).reshape(model.n_thrust)
    u_inf_a = jnp.zeros(3) if u_inf_a is None else jnp.asarray(u_inf_a, jnp.float64)
    gravity_g = jnp.stack([0.0, 0.0, -model.gravity])

    beam_pred = predict_state(state.beam, dt)
    args = (model, state, controls, thrust, dt, settings, u_inf_a, field, gravity_g)
    if not settings.n_subiterations:
        beam, aero, loads, stats = _pass(beam_pred, *args)
        change = jnp.max(jnp.abs(beam.q[:, :3] - beam_pred.q[:, :3]))
    else:
        # All 1 + n_subiterations passes are one traced (and compiled) pass in the loop: pass 0
        # starts from the predictor, pass k > 0 from the accelerated previous input/output.
        update, acc0 = (_quasi_newton_update, _quasi_newton_init(beam_pred, settings)) \
            if settings.quasi_newton else (_aitken_update, _aitken_init(beam_pred, settings))

        def one_pass(k, carry):
            beam_in, acc, beam, aero, loads, stats, _ = carry
            nxt, acc_next = update(k, beam_in, beam, acc, dt, settings.relaxation)
            first = k == 0
            pick = lambda a, b: jax.tree_util.tree_map(  # noqa: E731
                lambda x, y: jnp.where(first, x, y), a, b)
            beam_in, acc = pick(beam_pred, nxt), pick(acc0, acc_next)
            out = _pass(beam_in, *args)
            return (beam_in, acc, *out, jnp.max(jnp.abs(out[0].q[:, :3] - beam_in.q[:, :3])))

        if settings.coupling_tolerance > 0.0:
            # the remaining passes are skipped once a pass changed the structure by less than
            # the tolerance (a cond, so the march stays reverse-differentiable)
            def body(k, carry):
                return jax.lax.cond((k > 0) & (carry[-1] < settings.coupling_tolerance),
                                    lambda c: c, lambda c: one_pass(k, c), carry)
        else:
            body = one_pass

        placeholder = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype),
                                             jax.eval_shape(_pass, beam_pred, *args))
        carry = (beam_pred, acc0, beam_pred, *placeholder[1:], jnp.asarray(jnp.inf))
        _, _, beam, aero, loads, stats, change = jax.lax.fori_loop(
            0, 1 + settings.n_subiterations, body, carry)

    new = CoupledState(beam, aero, controls)
    return new, _outputs(model, new, loads, thrust, stats.result, stats.steps, change)


def _outputs(model, state: CoupledState, loads, thrust, result, steps, change
             ) -> CoupledOutputs:
    """The outputs at ``state`` given the aerodynamic ``loads`` (:class:`UVLMLoads`) the state's
    beam accelerations were solved with, the ``thrust`` (p,) N, the beam step's ``result``
    code and Newton ``steps``, and the coupling ``change`` (m)."""
    tip, root_element = wing_monitor_nodes(model)
    b = state.beam
    ref = reference_state(model.beam)
    strain = element_strains(model.beam, b.q)[root_element]
    moment_b = (model.beam.stiffness[root_element] @ strain)[3:]
    ok = jnp.all(jnp.isfinite(loads.force_a))
    # strongly typed diagnostics: the same types whether they come from a step or a state
    result = jnp.asarray(jnp.where(ok, result, results.NONFINITE), jnp.int64)
    return CoupledOutputs(state.aero.time, b.position_g, euler_angles(b.quat_ga), b.v_a, b.w_a,
                          b.q, b.q[tip, 2] - ref[tip, 2], moment_b, loads.force_a,
                          loads.moment_a, loads.lift, state.controls, thrust, result,
                          jnp.asarray(steps, jnp.int64), jnp.asarray(change, jnp.float64))


# ------------------------------------------------------------------------------------------------
# Initial states and the march
# ------------------------------------------------------------------------------------------------


@eqx.filter_jit
def coupled_initial_state(model: AeroelasticModel, dt, settings: CoupledSettings, *, q=None,
                          q_dot=None, v_a=None, w_a=None, quat_ga=None, position_g=None,
                          controls=None, thrust=None, u_inf_a=None, field=None,
                          steady_wake: bool = True) -> CoupledState:
    """Coupled state at t = 0: the beam at ``q`` (default: reference) with structural rates
    ``q_dot`` (default zero; a velocity perturbation excites modes without an incompatible
    strain), body velocities ``v_a, w_a`` (A) and attitude ``quat_ga``; the UVLM on a straight
    wake of ``settings.m_wake`` rows with the steady solution on it (``steady_wake=True``) or
    zero circulation (impulsive start). The beam accelerations solve the equations of motion
    with gravity, ``thrust`` (p,) N and the steady aerodynamic loads on the initial shape (zero
    loads for an impulsive start), so a trimmed state starts at rest in A."""
    return _initial_state(model, dt, settings, q=q, q_dot=q_dot, v_a=v_a, w_a=w_a,
                          quat_ga=quat_ga, position_g=position_g, controls=controls,
                          thrust=thrust, u_inf_a=u_inf_a, field=field,
                          steady_wake=steady_wake)[0]


def _initial_state(model, dt, settings, *, q, q_dot, v_a, w_a, quat_ga, position_g, controls,
                   thrust, u_inf_a, field, steady_wake):
    """:func:`coupled_initial_state` (unjitted) and the aerodynamic :class:`UVLMLoads` its beam
    accelerations were solved with (zero for an impulsive start)."""
    from ._static import steady_loads

    _check(model, settings)
    controls = jnp.zeros(model.n_controls) if controls is None else jnp.asarray(
        controls, jnp.float64)
    thrust = jnp.zeros(model.n_thrust) if thrust is None else jnp.asarray(thrust, jnp.float64)
    u_inf_a = jnp.zeros(3) if u_inf_a is None else jnp.asarray(u_inf_a, jnp.float64)
    q = reference_state(model.beam) if q is None else jnp.asarray(q, jnp.float64)
    v0 = jnp.zeros(3) if v_a is None else jnp.asarray(v_a, jnp.float64)
    if steady_wake:
        aero_nodal, aero_loads = steady_loads(model, q, u_inf_a - v0, controls)
    else:
        aero_nodal, aero_loads = jax.tree_util.tree_map(
            lambda a: jnp.zeros(a.shape, a.dtype),
            jax.eval_shape(steady_loads, model, q, u_inf_a - v0, controls))
    loads = structural_loads(model, aero_nodal, thrust, jnp.zeros(3))
    beam0 = initial_state(model.beam, settings.newmark, loads, q=q, q_dot=q_dot, v_a=v_a, w_a=w_a,
                          quat_ga=quat_ga, position_g=position_g,
                          gravity_g=jnp.stack([0.0, 0.0, -model.gravity]))
    lat, vel = lattice(model, beam0.q, None, controls, None)
    flow = flow_conditions(model, beam0, u_inf_a, field)
    aero = init_state(lat, flow, dt, settings.m_wake, steady=steady_wake,
                      core_radius=model.core_radius,
                      far_wake_length=_far_wake_length(lat) if settings.far_wake else None)
    return CoupledState(beam0, aero, controls), aero_loads


def trimmed_initial_state(model: AeroelasticModel, trim_solution, dt, settings: CoupledSettings,
                          u_inf) -> CoupledState:
    """Coupled state in trimmed level flight at speed ``u_inf`` (m/s) from a
    :class:`~jaxsharp.coupled.TrimSolution`: body attitude pitched by the trimmed AoA, body
    velocity ``v_a = -U (cos alpha, 0, sin alpha)`` (flying forward, still air), the trimmed
    deformation and controls, and the steady UVLM solution on a straight wake."""
    return coupled_initial_state(model, dt, settings,
                                 **_trimmed_conditions(model, trim_solution, u_inf))


def _trimmed_conditions(model, trim_solution, u_inf) -> dict:
    """Initial-state arguments of trimmed level flight at ``u_inf`` (m/s): ``q``, ``v_a``,
    ``quat_ga``, ``controls`` and ``thrust`` (p,) N (:func:`trimmed_initial_state`)."""
    alpha = trim_solution.alpha
    v_a = -jnp.asarray(u_inf, jnp.float64) * jnp.stack([jnp.cos(alpha), 0.0, jnp.sin(alpha)])
    quat = euler_to_quat(jnp.stack([0.0, alpha, 0.0]))
    thrust = trim_solution.thrust * jnp.ones(model.n_thrust)
    return {"q": trim_solution.q, "v_a": v_a, "quat_ga": quat,
            "controls": trim_solution.controls, "thrust": thrust}


def coupled_simulate(model: AeroelasticModel, state0: CoupledState, dt, n_steps: int,
                     settings: CoupledSettings, *, controls=None, thrust=None,
                     policy: Callable | None = None, u_inf_a=None, field=None,
                     throw: bool = True, checkpoint: bool = True) -> CoupledSolution:
    """March ``n_steps`` coupled steps of ``dt`` (s) with ``lax.scan``.

    Inputs per step, at ``t + dt``: ``controls`` (n_steps, c) rad and ``thrust`` (n_steps, p) N
    (or (c,), (p,) held constant; default: the state's controls and zero thrust), or a
    ``policy(t_next, state, outputs_prev) -> (controls, thrust)`` (closed loop, any pure JAX
    function; ``outputs_prev`` are the outputs of the previous step, those of a zero step at the
    start). ``throw``: raise (``eqx.error_if``) when a step fails (beam Newton not converged or
    non-finite aerodynamics); otherwise the failure is in ``outputs.newton_result``.
    """
    _check(model, settings)
    n_steps = int(n_steps)
    dt = jnp.asarray(dt, jnp.float64)
    c_hist = _history(state0.controls if controls is None else controls, n_steps,
                      model.n_controls, "controls")
    t_hist = _history(jnp.zeros(model.n_thrust) if thrust is None else thrust, n_steps,
                      model.n_thrust, "thrust")

    def step(state, u_c, u_t, out_prev):
        if policy is not None:
            u_c, u_t = policy(state.aero.time + dt, state, out_prev)
        return coupled_step(model, state, u_c, u_t, dt, settings, u_inf_a=u_inf_a, field=field)

    if checkpoint:
        step = eqx.filter_checkpoint(step)

    def body(carry, inp):
        state, out_prev = carry
        nxt, out = step(state, *inp, out_prev)
        if throw:
            nxt = _raise_on_failure(nxt, out, "coupled_simulate")
        return (nxt, out), out

    out0 = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), jax.eval_shape(
        lambda: coupled_step(model, state0, c_hist[0], t_hist[0], dt, settings,
                             u_inf_a=u_inf_a, field=field)[1]))
    (final, _), outs = jax.lax.scan(body, (state0, out0), (c_hist, t_hist), length=n_steps)
    return CoupledSolution(final, outs)


_STEP_FAILED = ("{where}: a step failed{detail} (beam Newton not converged or non-finite "
                "aerodynamic loads); reduce dt, check the inputs, or pass throw=False and "
                "inspect outputs.newton_result.")


def _failed(outputs: CoupledOutputs):
    """Where the steps that produced ``outputs`` failed (bool, shaped like their result)."""
    return outputs.newton_result != RESULT_SUCCESS


def _raise_on_failure(tree, outputs: CoupledOutputs, where: str):
    """``tree``, raising (``eqx.error_if``) where a step that produced ``outputs`` failed."""
    return eqx.error_if(tree, _failed(outputs), _STEP_FAILED.format(where=where, detail=""))


def _history(x, n_steps, width, name, where="coupled_simulate"):
    x = jnp.asarray(x, jnp.float64)
    if x.ndim == 1:
        x = jnp.broadcast_to(x, (n_steps, width))
    if x.shape != (n_steps, width):
        raise ValueError(f"{where}: {name} must have shape ({width},) or "
                         f"({n_steps}, {width}); got {x.shape}.")
    return x

