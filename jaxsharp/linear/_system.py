"""One linearization of the coupled system: :func:`linearize_system`.

``linearize_system(system, state)`` linearizes one step of a
:class:`~jaxsharp.coupled.CoupledSystem` about a :class:`~jaxsharp.coupled.SystemState` (from
:meth:`~jaxsharp.coupled.CoupledSystem.init`, :meth:`~jaxsharp.coupled.CoupledSystem.init_trimmed`
or a march) and returns a :class:`SystemLinearization`: the operating point (the system, the
state, its controls and thrust) with the :class:`DescriptorStateSpace` of
:func:`~jaxsharp.linear.linearize_coupled` (states, inputs and outputs: that module's docstring).

It is the one jitted program of the coupled linearization: :func:`linearize_clamped_wing` (the
state from ``system.init(q=...)``), :func:`linearize_trimmed_aircraft` and
:func:`linearize_at_trim` (from ``system.init_trimmed``) call it, so a recipe and a direct call
on the same system run the same compiled program (``linearize_system.jitted``, whose traces
``eqx.debug.get_num_traces`` counts). Floats are traced (``dt``, ``u_inf_a``, the Newmark
damping, the model's arrays, the state), so a new speed or stiffness runs the same program;
static: mesh sizes, ``m_wake``, ``far_wake``, weak or strong coupling, ``gust``,
``internal_loads`` and ``outputs``.

Frozen wake: the wake geometry (vertices and their velocities) is not a state of the linear
model; it is held at ``state``'s but for the first row, which stays on the moving trailing
edge. That is the step of :class:`~jaxsharp.uvlm.FrozenWake`, so a
system with another wake (the prescribed wake of a nonlinear march, the free wake) is
linearized with ``FrozenWake()`` substituted, and the result's ``system`` is that substituted
system. ``state`` itself serves either way: the initial states do not depend on the wake
strategy.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._jit import strong_floats
from ..coupled import CoupledSystem, NewmarkBeta, Strong, SystemState, Weak, check_system_state
from ..uvlm import FrozenWake
from ._coupled import coupled_outputs, equilibrium_residual, linearize_coupled
from ._names import Layout
from ._statespace import DescriptorStateSpace

__all__ = ["SystemLinearization", "linearize_system"]


class SystemLinearization(eqx.Module):
    """A linear model of a :class:`~jaxsharp.coupled.CoupledSystem` and its operating point.

    - ``system``: the system linearized (``wake=FrozenWake()``, substituted where the system
      given had another wake; module docstring);
    - ``state``: the :class:`~jaxsharp.coupled.SystemState` linearized about (its ``controls``
      (c,) rad and ``thrust`` (p,) N are the operating inputs);
    - ``statespace``: the :class:`DescriptorStateSpace` ``E x+ = A x + B u, y = C x + D u`` of
      one step, in deviations from ``statespace.x_op, u_op, y_op``
      (:func:`~jaxsharp.linear.linearize_coupled` for the states, inputs and outputs).
    """

    system: CoupledSystem
    state: SystemState
    statespace: DescriptorStateSpace

    @property
    def model(self):
        """The :class:`~jaxsharp.coupled.AeroelasticModel`."""
        return self.system.model

    @property
    def dt(self) -> Float[Array, ""]:
        """Time step (s) of the discrete model."""
        return self.statespace.dt

    @property
    def controls(self) -> Float[Array, " c"]:
        """Control deflections (c,) rad at the operating point."""
        return self.state.controls

    @property
    def thrust(self) -> Float[Array, " p"]:
        """Thrust (p,) N per propeller at the operating point."""
        return self.state.thrust

    @property
    def airspeed(self) -> Float[Array, ""]:
        """Speed (m/s) of the air relative to the origin of A, ``|u_inf_a - v_a|``: the wind
        tunnel's speed for a clamped model, the flight speed in still air."""
        return jnp.linalg.norm(self.system.u_inf_a - self.state.beam.v_a)

    @property
    def states(self) -> Layout:
        return self.statespace.states

    @property
    def inputs(self) -> Layout:
        return self.statespace.inputs

    @property
    def outputs(self) -> Layout:
        return self.statespace.outputs

    @property
    def state_names(self) -> tuple[str, ...]:
        return self.statespace.states.names

    @property
    def input_names(self) -> tuple[str, ...]:
        return self.statespace.inputs.names

    @property
    def output_names(self) -> tuple[str, ...]:
        return self.statespace.outputs.names

    @property
    def n_states(self) -> int:
        return self.statespace.n_states

    @property
    def n_inputs(self) -> int:
        return self.statespace.n_inputs

    @property
    def n_outputs(self) -> int:
        return self.statespace.n_outputs

    def equilibrium_residual(self) -> Float[Array, "2"]:
        """``(structure, circulation)``: max |x+ - x| of one nonlinear step of ``system`` from
        ``state`` at its controls and thrust, over the structural (and rigid-body) entries and
        over the circulations (m^2/s) (:func:`~jaxsharp.linear.equilibrium_residual`); small
        where the operating point is a fixed point of the march. Compiles the nonlinear step
        (one program per mesh and coupling)."""
        return _equilibrium(self.system, self.state)


def _statespace(system: CoupledSystem, state: SystemState, gust: bool, internal_loads: bool,
                outputs) -> DescriptorStateSpace:
    coupled = state.coupled
    h = (coupled_outputs(system.model, coupled, internal_loads=internal_loads) if outputs is None
         else outputs(system.model, coupled))
    return linearize_coupled(system.model, coupled, system.dt, system.settings, system.u_inf_a,
                             thrust=state.thrust, outputs=h, gust=gust)


def _equilibrium_of(system: CoupledSystem, state: SystemState) -> Float[Array, "2"]:
    return jnp.stack(equilibrium_residual(system.model, state.coupled, system.dt,
                                          system.settings, system.u_inf_a, thrust=state.thrust))


_statespace_jit = eqx.filter_jit(eqx.debug.assert_max_traces(_statespace, max_traces=None))
_equilibrium = eqx.filter_jit(_equilibrium_of)


def _check(system, state, internal_loads, outputs):
    check_system_state(system, state, where="linearize_system")
    if outputs is not None and internal_loads:
        raise ValueError("linearize_system: give internal_loads=True or outputs, not both "
                         "(outputs replaces the default outputs, coupled_outputs).")


def linearize_system(system: CoupledSystem, state: SystemState, *, gust: bool = False,
                     internal_loads: bool = False, outputs=None) -> SystemLinearization:
    """Linearize one step of ``system`` about ``state``: a :class:`SystemLinearization`.

    - ``system``: :class:`~jaxsharp.coupled.CoupledSystem`, clamped or free-flying; a wake
      other than :class:`~jaxsharp.uvlm.FrozenWake` is replaced by ``FrozenWake()`` (module
      docstring). The coupling is that of the system's step: :class:`~jaxsharp.coupled.Weak`
      (loads on the Newmark predictor) or strong (any pass count: the converged monolithic
      step, loads on the structure at ``t + dt``).
    - ``state``: the operating point, a :class:`~jaxsharp.coupled.SystemState` of this
      system (its wake rows ``system.m_wake``); it should be a fixed point of the step
      (:meth:`SystemLinearization.equilibrium_residual`), and is linearized about anyway.
      Inputs ``u = [controls (c,) rad at t + dt, thrust (p,) N]`` are deviations from
      ``state.controls`` and ``state.thrust``.
    - ``gust`` (static): add the gust inputs, the air velocity in G (m/s) at every collocation
      point at ``t + dt`` (:func:`~jaxsharp.linear.gust_input_names`; sequences for a field
      from :func:`~jaxsharp.linear.gust_inputs`).
    - ``internal_loads`` (static): add ``internal_loads_b`` (n_elements, 6), every element's
      internal forces (N) and moments (N m) in its B frame, to the outputs.
    - ``outputs`` (static): None (the outputs of :func:`~jaxsharp.linear.coupled_outputs`) or
      a function ``outputs(model, state_eq) -> h`` with ``state_eq`` the
      :class:`~jaxsharp.coupled.CoupledState` and ``h(x, u)`` the outputs on the linear state
      and input pytrees, as ``coupled_outputs`` returns; a module-level function or an
      ``eqx.Module`` (its arrays traced), since a new closure traces again.

    One jitted program (``linearize_system.jitted``) per mesh, ``m_wake``, ``far_wake``, weak
    or strong coupling (every strong coupling, ``Strong(k)`` or ``QuasiNewton``, linearizes the
    same converged step in the same program) and static flag; every float traced. Validation
    (types, shapes, float64) runs before tracing.
    """
    _check(system, state, internal_loads, outputs)
    if not isinstance(system.wake, FrozenWake):
        system = _replace(system, wake=FrozenWake())
    system, state = strong_floats((system, state))
    ss = _statespace_jit(_canonical(system), state, bool(gust), bool(internal_loads), outputs)
    return SystemLinearization(system, state, ss)


def _replace(system: CoupledSystem, **changes) -> CoupledSystem:
    fields = {"u_inf_a": system.u_inf_a, "integrator": system.integrator, "wake": system.wake,
              "coupling": system.coupling, "m_wake": system.m_wake,
              "far_wake": system.far_wake, **changes}
    return CoupledSystem(system.model, system.dt, **fields)


def _canonical(system: CoupledSystem) -> CoupledSystem:
    """``system`` with what its linearization does not depend on set to defaults, so that
    those systems share one compiled program: the Newmark iteration controls (the residual
    holds the converged step) and the strong coupling's pass count, relaxation and tolerance
    (any strong coupling linearizes the converged monolithic step, ``Strong(1)``)."""
    integrator = NewmarkBeta(system.integrator.numerical_damping,
                             system.integrator.stiffness_damping)
    strong = system.coupling.n_subiterations > 0
    return _replace(system, integrator=integrator, coupling=Strong(1) if strong else Weak())


# the one compiled program; ``eqx.debug.get_num_traces(linearize_system.jitted)`` counts traces
linearize_system.jitted = _statespace_jit
