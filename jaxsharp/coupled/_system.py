"""The coupled system as one value, its state, and one jitted ``simulate``.

brax's split (``brax/base.py``): a :class:`CoupledSystem` holds what does not change during a
march (the model, the time step, the steady wind, and the strategy objects for the beam
integrator, the wake and the aero-structure coupling); a :class:`SystemState` what does (the
beam and UVLM states, the inputs at that time and the outputs there). Pure ``init``/``step``
methods; :func:`simulate` is a function of the system, in the shape of diffrax's
``diffeqsolve(terms, solver, ..., adjoint=, throw=)``.

The step is :func:`~jaxsharp.coupled.coupled_step` (its module docstring describes the scheme);
the system only derives its settings: ``free_flying`` and ``reference_node`` come from the
model, never from a second copy.

Every float is an array leaf (``dt``, ``u_inf_a``, Newmark damping, the model's arrays, a
controller's gains, a gust's amplitude and length), so a new value runs the same compiled
program and each is differentiable. Static: mesh sizes, ``m_wake``, ``far_wake``, the coupling
strategy and its pass count, ``n_steps``, ``checkpoints``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._jit import strong_floats
from .._xla import march_jit_kwargs
from ..beam import DynamicState, Newmark
from ..uvlm import PrescribedWake, UVLMState, WakeConvection
from ._dynamics import (
    _STEP_FAILED,
    CoupledOutputs,
    CoupledSettings,
    CoupledState,
    _failed,
    _history,
    _initial_state,
    _outputs,
    _raise_on_failure,
    _trimmed_conditions,
    coupled_step,
)
from ._model import AeroelasticModel

__all__ = ["NewmarkBeta", "Weak", "Strong", "AbstractCoupling", "default_coupling",
           "CoupledSystem", "SystemState", "Inputs", "SystemSolution", "simulate",
           "check_system_state"]


def _f64(x):
    return jnp.asarray(x, jnp.float64)


def _f64_or_none(x):
    return None if x is None else jnp.asarray(x, jnp.float64)


# ------------------------------------------------------------------------------------------------
# Strategies
# ------------------------------------------------------------------------------------------------


class NewmarkBeta(eqx.Module):
    """The beam's time integrator: implicit Newmark-beta (:class:`~jaxsharp.beam.Newmark`)
    without the flags the model already holds (``free_flying``, ``reference_node``).

    ``numerical_damping`` alpha (>= 0; ``gamma = 1/2 + alpha``, ``beta = (1 + alpha)^2 / 4``),
    ``stiffness_damping`` c_s (s; None, the default: no structural damping compiled): array
    leaves. Static: ``max_newton_steps``, ``tolerance``,
    ``full_newton`` (see :class:`~jaxsharp.beam.Newmark`).
    """

    numerical_damping: Float[Array, ""] = eqx.field(default=0.0, converter=_f64)
    stiffness_damping: Float[Array, ""] | None = eqx.field(default=None, converter=_f64_or_none)
    max_newton_steps: int = eqx.field(default=20, static=True)
    tolerance: float = eqx.field(default=1e-9, static=True)
    full_newton: bool = eqx.field(default=True, static=True)

    def for_model(self, model: AeroelasticModel) -> Newmark:
        """The beam solver's :class:`~jaxsharp.beam.Newmark` for ``model``."""
        return Newmark(self.numerical_damping, self.stiffness_damping,
                       free_flying=model.free_flying, reference_node=model.reference_node,
                       max_newton_steps=self.max_newton_steps, tolerance=self.tolerance,
                       full_newton=self.full_newton, throw=False)

    @classmethod
    def from_newmark(cls, newmark: Newmark) -> NewmarkBeta:
        """The integrator strategy of a :class:`~jaxsharp.beam.Newmark` (its flags dropped)."""
        return cls(newmark.numerical_damping, newmark.stiffness_damping,
                   max_newton_steps=newmark.max_newton_steps, tolerance=newmark.tolerance,
                   full_newton=newmark.full_newton)


class AbstractCoupling(eqx.Module):
    """How the UVLM and the beam meet within a step (:class:`Weak` or :class:`Strong`)."""

    @property
    def n_subiterations(self) -> int:
        raise NotImplementedError

    @property
    def relaxation(self) -> float:
        return 1.0

    @property
    def quasi_newton(self) -> bool:
        return False

    @property
    def tolerance(self) -> float:
        return 0.0


class Weak(AbstractCoupling):
    """Loose coupling: one aerodynamic pass on the Newmark predictor of the structure at
    ``t + dt``, then one beam step with those loads. Cheapest; unstable on aircraft whose light
    members carry about as much aerodynamic added mass as structural mass (``hale``'s tail and
    fin: growth about 1.2 per step, whatever ``dt``)."""

    @property
    def n_subiterations(self) -> int:
        return 0


class Strong(AbstractCoupling):
    """Strong coupling: ``n_subiterations`` more aero-structure passes per step, each from the
    same state at ``t``, on a structure at ``t + dt`` relaxed between the previous pass's input
    and output (Aitken's dynamic relaxation starting from ``relaxation``, 0 < relaxation <= 1);
    with ``tolerance`` > 0 (m) the remaining passes are skipped once a pass moved the structure
    by less. ``Strong()`` (2 passes from 0.5) is the march of ``hale`` in the CLI and the
    tests."""

    n_subiterations: int = eqx.field(default=2, static=True)
    relaxation: float = eqx.field(default=0.5, static=True)
    tolerance: float = eqx.field(default=0.0, static=True)

    def __check_init__(self):
        if not (isinstance(self.n_subiterations, int) and self.n_subiterations >= 1):
            raise ValueError(f"Strong.n_subiterations (extra aero-structure passes per step) "
                             f"must be an int >= 1, got {self.n_subiterations!r}; use Weak() "
                             "for none.")
        if not 0.0 < self.relaxation <= 1.0:
            raise ValueError(f"Strong.relaxation (first pass's under-relaxation factor) must be "
                             f"in (0, 1], got {self.relaxation!r}.")
        if not (isinstance(self.tolerance, (int, float)) and self.tolerance >= 0.0):
            raise ValueError(f"Strong.tolerance (m; skip the remaining passes once one moves the "
                             f"structure by less) must be >= 0, got {self.tolerance!r}.")


class QuasiNewton(Strong):
    """Strong coupling accelerated by interface quasi-Newton (IQN-ILS): up to
    ``n_subiterations`` more passes, each input ``H(x) + W c`` from the least-squares inverse
    Jacobian of the fixed-point residual built from the passes so far (the first relaxed by
    ``relaxation``), skipping the rest once a pass moved the structure by less than
    ``tolerance`` (m). After a velocity kick of the coarse ``hale`` it reaches round-off in
    fewer passes than Aitken's relaxation (README, "The free aircraft flies")."""

    n_subiterations: int = eqx.field(default=8, static=True)
    tolerance: float = eqx.field(default=1e-10, static=True)

    @property
    def quasi_newton(self) -> bool:
        return True


def default_coupling(model: AeroelasticModel) -> AbstractCoupling:
    """``Strong()`` for a free-flying model (stable on ``hale``), ``Weak()`` for a clamped one
    (the wind-tunnel marches and their tests)."""
    return Strong() if model.free_flying else Weak()


# ------------------------------------------------------------------------------------------------
# System, state, inputs
# ------------------------------------------------------------------------------------------------


class Inputs(eqx.Module):
    """Inputs of a step at ``t + dt``: ``controls`` (c,) rad and ``thrust`` (p,) N, or their
    histories with a leading ``(n_steps,)`` axis in :func:`simulate`. ``None``: held at the
    state's values (a controller's commands: no increment)."""

    controls: Float[Array, "... c"] | None = eqx.field(default=None, converter=_f64_or_none)
    thrust: Float[Array, "... p"] | None = eqx.field(default=None, converter=_f64_or_none)


class SystemState(eqx.Module):
    """State of a :class:`CoupledSystem` at time ``t`` (s): the beam
    (:class:`~jaxsharp.beam.DynamicState`, rigid body included), the UVLM
    (:class:`~jaxsharp.uvlm.UVLMState`, in A), the inputs at ``t`` (``controls`` (c,) rad, whose
    rate over a step moves the lattice; ``thrust`` (p,) N, held by :func:`simulate` unless
    given: the trim thrust after :meth:`CoupledSystem.init_trimmed`) and the ``outputs``
    (:class:`~jaxsharp.coupled.CoupledOutputs`) at ``t``, which a controller sees first."""

    beam: DynamicState
    aero: UVLMState
    controls: Float[Array, " c"]
    thrust: Float[Array, " p"]
    outputs: CoupledOutputs

    @property
    def time(self) -> Float[Array, ""]:
        return self.aero.time

    @property
    def coupled(self) -> CoupledState:
        """The :class:`~jaxsharp.coupled.CoupledState` of :func:`coupled_step`."""
        return CoupledState(self.beam, self.aero, self.controls)


class CoupledSystem(eqx.Module):
    """The coupled aeroelastic system: model, discretization and strategies.

    Attributes:
        model: :class:`~jaxsharp.coupled.AeroelasticModel` (clamped wing or aircraft).
        dt: time step (s); the wake buffer of :meth:`init` is laid out with it.
        u_inf_a: (3,) steady wind relative to G, in A (m/s): the wind-tunnel free stream of a
            clamped model (e.g. :func:`~jaxsharp.coupled.freestream_a`); zero (default) for an
            aircraft in still air, whose flight speed is the state's ``v_a``.
        integrator: :class:`NewmarkBeta` (default: average acceleration).
        wake: wake convection (:class:`~jaxsharp.uvlm.PrescribedWake` default,
            ``FreeWake``, ``FrozenWake``).
        coupling: :class:`Weak` or :class:`Strong`; default :func:`default_coupling`.
        m_wake: static wake rows (wake length ``m_wake U dt``).
        far_wake: static; close the wake with a semi-infinite last row
            (:class:`~jaxsharp.coupled.CoupledSettings`).
    """

    model: AeroelasticModel
    dt: Float[Array, ""]
    u_inf_a: Float[Array, "3"]
    integrator: NewmarkBeta
    wake: WakeConvection
    coupling: AbstractCoupling
    m_wake: int = eqx.field(static=True)
    far_wake: bool = eqx.field(static=True)

    def __init__(self, model: AeroelasticModel, dt, *, u_inf_a=None,
                 integrator: NewmarkBeta | None = None, wake: WakeConvection | None = None,
                 coupling: AbstractCoupling | None = None, m_wake: int = 40,
                 far_wake: bool = True):
        self.model = model
        self.dt = _f64(dt)
        self.u_inf_a = jnp.zeros(3) if u_inf_a is None else _f64(u_inf_a)
        self.integrator = NewmarkBeta() if integrator is None else integrator
        self.wake = PrescribedWake() if wake is None else wake
        self.coupling = default_coupling(model) if coupling is None else coupling
        self.m_wake = int(m_wake)
        self.far_wake = bool(far_wake)

    def __check_init__(self):
        for name, value, kind in (("model", self.model, AeroelasticModel),
                                  ("integrator", self.integrator, NewmarkBeta),
                                  ("wake", self.wake, WakeConvection),
                                  ("coupling", self.coupling, AbstractCoupling)):
            if not isinstance(value, kind):
                raise ValueError(f"CoupledSystem.{name} must be a {kind.__name__}, got "
                                 f"{type(value).__name__}.")
        if self.dt.shape != () or self.u_inf_a.shape != (3,):
            raise ValueError(f"CoupledSystem: dt must be a scalar (s) and u_inf_a (3,) (m/s); "
                             f"got shapes {self.dt.shape} and {self.u_inf_a.shape}.")
        if not isinstance(self.dt, jax.core.Tracer) and not float(self.dt) > 0:
            raise ValueError(f"CoupledSystem.dt (time step, s) must be > 0, got "
                             f"{float(self.dt)}.")
        if self.m_wake < 1 + self.far_wake:
            raise ValueError(f"CoupledSystem.m_wake (wake rows) must be >= {1 + self.far_wake}"
                             f"{' with far_wake' if self.far_wake else ''}, got {self.m_wake}.")

    @classmethod
    def from_settings(cls, model: AeroelasticModel, dt, settings: CoupledSettings, *,
                      u_inf_a=None) -> CoupledSystem:
        """The system of a :func:`coupled_simulate` call with these ``settings``."""
        n, omega = settings.n_subiterations, settings.relaxation
        return cls(model, dt, u_inf_a=u_inf_a,
                   integrator=NewmarkBeta.from_newmark(settings.newmark), wake=settings.wake,
                   coupling=((QuasiNewton if settings.quasi_newton else Strong)(
                       n, omega, settings.coupling_tolerance) if n else Weak()),
                   m_wake=settings.m_wake,
                   far_wake=settings.far_wake)

    @property
    def settings(self) -> CoupledSettings:
        """The :class:`~jaxsharp.coupled.CoupledSettings` of :func:`coupled_step`, derived."""
        return CoupledSettings(self.integrator.for_model(self.model), wake=self.wake,
                               n_subiterations=self.coupling.n_subiterations,
                               relaxation=self.coupling.relaxation, m_wake=self.m_wake,
                               far_wake=self.far_wake, quasi_newton=self.coupling.quasi_newton,
                               coupling_tolerance=self.coupling.tolerance)

    def init(self, *, q=None, q_dot=None, v_a=None, w_a=None, quat_ga=None, position_g=None,
             controls=None, thrust=None, gust=None, steady_wake: bool = True) -> SystemState:
        """State at t = 0 (:func:`~jaxsharp.coupled.coupled_initial_state`: beam at ``q`` with
        rates ``q_dot``, body velocities ``v_a, w_a`` in A, attitude ``quat_ga``, ``position_g``;
        ``controls`` (c,) rad, ``thrust`` (p,) N, default zero; the steady wake or an impulsive
        start) with its outputs: the aerodynamic totals are those the initial accelerations
        were solved with (the steady loads on the initial shape; zero for an impulsive start).
        """
        conditions = {"q": q, "q_dot": q_dot, "v_a": v_a, "w_a": w_a, "quat_ga": quat_ga,
                      "position_g": position_g, "controls": controls, "thrust": thrust}
        return _init(*strong_floats((self, conditions, gust)), bool(steady_wake))

    def init_trimmed(self, trim_solution, u_inf) -> SystemState:
        """Trimmed level flight at ``u_inf`` (m/s) from a :class:`~jaxsharp.coupled.TrimSolution`
        (:func:`~jaxsharp.coupled.trimmed_initial_state`); the state holds the trim thrust, so
        :func:`simulate` flies on with it."""
        return _init_trimmed(*strong_floats((self, trim_solution, u_inf)))

    def step(self, state: SystemState, inputs: Inputs | None = None, *, gust=None
             ) -> tuple[SystemState, CoupledOutputs]:
        """One coupled step ``t -> t + dt`` with ``inputs`` at ``t + dt`` (None or a None field:
        the state's) in the gust field ``gust`` (a :mod:`jaxsharp.gust` module, in G, or None).
        Failures are reported in ``outputs.newton_result``, never raised here."""
        inputs = Inputs() if inputs is None else inputs
        controls = state.controls if inputs.controls is None else inputs.controls
        thrust = state.thrust if inputs.thrust is None else inputs.thrust
        new, out = coupled_step(self.model, state.coupled, controls, thrust, self.dt,
                                self.settings, u_inf_a=self.u_inf_a, field=gust)
        return SystemState(new.beam, new.aero, new.controls, out.thrust, out), out


_CONDITIONS = ("q", "q_dot", "v_a", "w_a", "quat_ga", "position_g", "controls", "thrust")


def _initial(system: CoupledSystem, conditions: dict, gust, steady_wake: bool) -> SystemState:
    model = system.model
    conditions = {**dict.fromkeys(_CONDITIONS), **conditions}  # unnamed: the defaults
    coupled, loads = _initial_state(model, system.dt, system.settings, u_inf_a=system.u_inf_a,
                                    field=gust, steady_wake=steady_wake, **conditions)
    thrust = (jnp.zeros(model.n_thrust) if conditions["thrust"] is None
              else _f64(conditions["thrust"]).reshape(model.n_thrust))
    outputs = _outputs(model, coupled, loads, thrust, 0, 0, 0.0)
    return SystemState(coupled.beam, coupled.aero, coupled.controls, thrust, outputs)


def _initial_trimmed(system: CoupledSystem, trim_solution, u_inf) -> SystemState:
    return _initial(system, _trimmed_conditions(system.model, trim_solution, u_inf), None, True)


_init = eqx.filter_jit(eqx.debug.assert_max_traces(_initial, max_traces=None))
_init_trimmed = eqx.filter_jit(eqx.debug.assert_max_traces(_initial_trimmed, max_traces=None))


# ------------------------------------------------------------------------------------------------
# simulate
# ------------------------------------------------------------------------------------------------


class SystemSolution(eqx.Module):
    """:func:`simulate` result: the ``final`` state, the ``outputs`` at every step's
    ``t + dt`` stacked over ``(n_steps,)`` (those of the initial state are
    ``state0.outputs``), and the controller's final state (None without a controller)."""

    final: SystemState
    outputs: CoupledOutputs
    controller_state: object = None


def check_system_state(system: CoupledSystem, state: SystemState, *, where: str = "simulate",
                       name: str = "state") -> None:
    """Raise a ``ValueError`` naming ``where`` unless ``state`` belongs to ``system``.

    Checks, before any tracing: the types (:class:`CoupledSystem`, :class:`SystemState`), the
    controls ``(n_controls,)`` and thrust ``(n_thrust,)`` of the model, the nodal DOFs
    ``(n_nodes, 6)``, the wake's row count ``system.m_wake`` and float64. ``name``: the
    argument's name in the message (``state0`` for :func:`simulate`).
    """
    if not isinstance(system, CoupledSystem):
        raise ValueError(f"{where}: system must be a jaxsharp.coupled.CoupledSystem, got "
                         f"{type(system).__name__}.")
    if not isinstance(state, SystemState):
        raise ValueError(f"{where}: {name} must be a jaxsharp.coupled.SystemState "
                         f"(CoupledSystem.init or init_trimmed), got {type(state).__name__}.")
    m = system.model
    if state.controls.shape != (m.n_controls,) or state.thrust.shape != (m.n_thrust,):
        raise ValueError(f"{where}: {name} has controls {state.controls.shape} and thrust "
                         f"{state.thrust.shape}; model '{m.name}' has ({m.n_controls},) "
                         f"controls and ({m.n_thrust},) propellers.")
    if state.beam.q.shape != (m.beam.n_nodes, 6):
        raise ValueError(f"{where}: {name}.beam.q has shape {state.beam.q.shape}; model "
                         f"'{m.name}' has ({m.beam.n_nodes}, 6) nodal DOFs.")
    rows = {int(w.shape[0]) for w in state.aero.wake_circulation}
    if rows != {system.m_wake}:
        raise ValueError(f"{where}: {name}'s wake has {sorted(rows)} rows, system.m_wake is "
                         f"{system.m_wake}; build the state with this system (system.init or "
                         "init_trimmed).")
    if state.beam.q.dtype != jnp.float64:
        raise ValueError(f"{where}: {name} is {state.beam.q.dtype}; jaxsharp needs float64 "
                         "(jax_enable_x64, on when jaxsharp is imported).")


def _check_simulate(system, state0, n_steps, checkpoints):
    check_system_state(system, state0, where="simulate", name="state0")
    if not (isinstance(n_steps, int) and n_steps >= 1):
        raise ValueError(f"simulate: n_steps must be an int >= 1, got {n_steps!r}.")
    if checkpoints is not None and not (isinstance(checkpoints, int) and checkpoints >= 1):
        raise ValueError(f"simulate: checkpoints must be None or an int >= 1, got "
                         f"{checkpoints!r}.")


def _segmented_scan(body, carry, xs, n_steps: int, checkpoints: int | None):
    """``lax.scan(body, carry, xs)`` with reverse-mode memory bounded by ``checkpoints``.

    None: each step checkpointed (reverse mode keeps every step's carry: memory ~ n_steps
    states). k: two levels, k segments of ``s = ceil(n_steps / k)`` checkpointed steps, each
    segment itself checkpointed; reverse mode keeps the segments' first states and, while it
    runs back through one segment, that segment's states: ~ (k + s) states (least at
    k ~ sqrt(n_steps)), for one more forward pass. Steps past ``n_steps`` (padding of the last
    segment) pass the carry through (``skip``).
    """
    step = eqx.filter_checkpoint(body)
    if checkpoints is None:
        return jax.lax.scan(step, carry, xs, length=n_steps)
    s = -(-n_steps // checkpoints)
    k = -(-n_steps // s)
    pad = k * s - n_steps
    if pad:
        step = _skip_past_end(step)
        xs = jax.tree_util.tree_map(
            lambda a: jnp.concatenate([a, jnp.broadcast_to(a[-1:], (pad,) + a.shape[1:])]), xs)
        xs = (xs, jnp.arange(k * s) < n_steps)

    @eqx.filter_checkpoint
    def segment(c, xs_segment):
        return jax.lax.scan(step, c, xs_segment, length=s)

    xs = jax.tree_util.tree_map(lambda a: a.reshape((k, s) + a.shape[1:]), xs)
    carry, ys = jax.lax.scan(segment, carry, xs, length=k)
    ys = jax.tree_util.tree_map(lambda a: a.reshape((k * s,) + a.shape[2:])[:n_steps], ys)
    return carry, ys


def _skip_past_end(step):
    """``step`` on ``(x, on)``: ``step(carry, x)`` where ``on``, else the carry unchanged with
    the outputs of its state (``carry[0].outputs``)."""
    def skip(carry, _):
        return carry, carry[0].outputs

    def masked(carry, x_on):
        x, on = x_on
        return jax.lax.cond(on, step, skip, carry, x)

    return masked


def _plus(inputs: Inputs, commands: Inputs) -> Inputs:
    """Open-loop ``inputs`` plus a controller's ``commands`` (None: no increment)."""
    if not isinstance(commands, Inputs):
        raise ValueError("simulate: a controller must return (jaxsharp.coupled.Inputs, "
                         f"controller state); got {type(commands).__name__} commands.")
    return Inputs(*(u if du is None else u + du for u, du in
                    ((inputs.controls, commands.controls), (inputs.thrust, commands.thrust))))


def simulate(system: CoupledSystem, state0: SystemState, n_steps: int, *,
             inputs: Inputs | None = None, controller=None, gust=None, throw: bool = True,
             checkpoints: int | None = None) -> SystemSolution:
    """March ``n_steps`` steps of ``system.dt`` from ``state0`` with ``lax.scan``.

    One compiled program per mesh, strategies, ``n_steps``, ``checkpoints`` and kind of
    controller and gust: every float (the system's and the model's arrays, the state, the
    inputs, the controller's gains, the gust's parameters; Python floats included, promoted
    to arrays) is traced, so a new speed, gain or gust length runs the same program.

    - ``inputs``: open-loop :class:`Inputs` at every ``t + dt``, histories ``(n_steps, c)`` /
      ``(n_steps, p)`` or constants ``(c,)`` / ``(p,)``; a None field holds ``state0``'s value
      (its controls, and its thrust: the trim thrust after ``init_trimmed``, else zero).
    - ``controller``: closed loop; any module with ``init(outputs0) -> cstate`` and
      ``controller(t, outputs, cstate) -> (commands, cstate)`` (:mod:`jaxsharp.control`). It
      samples the outputs at ``t`` (first those of ``state0``) and its ``commands``
      (:class:`Inputs`, increments) are added to the open-loop inputs of the step to
      ``t + dt``; its state is carried by the scan, its gains are leaves (a new gain runs the
      same program; ``jax.grad`` with respect to them works).
    - ``gust``: air-velocity field in G (:mod:`jaxsharp.gust`), its parameters traced.
    - ``throw``: raise when a step failed (beam Newton not converged or non-finite
      aerodynamic loads): a ``RuntimeError`` naming the first failed step after the compiled
      march, or ``eqx.error_if`` under an outer transformation (jit, grad, vmap); False: see
      ``outputs.newton_result`` (vmapped sweeps). The compiled march is the same either way
      (and, without a Python callback in it, kept by the persistent compilation cache).
    - ``checkpoints``: reverse-mode memory budget. None: every step's state is kept (memory
      ~ n_steps states); k: ~ (k + n_steps / k) states, about one forward pass more (best
      near ``k = sqrt(n_steps)``). Forward results are the same either way.

    Returns a :class:`SystemSolution`.
    """
    _check_simulate(system, state0, n_steps, checkpoints)
    m = system.model
    inputs = Inputs() if inputs is None else inputs
    xs = Inputs(_history(state0.controls if inputs.controls is None else inputs.controls,
                         n_steps, m.n_controls, "inputs.controls", "simulate"),
                _history(state0.thrust if inputs.thrust is None else inputs.thrust,
                         n_steps, m.n_thrust, "inputs.thrust", "simulate"))
    args = strong_floats((system, state0, xs, controller, gust))
    sol = _run_march(args, n_steps=n_steps, checkpoints=checkpoints)
    return _checked(sol) if throw else sol


def _run_march(args, **static):
    """The compiled march; under an outer jit (or grad/vmap of one) without the compiler
    options of ``JAXSHARP_MARCH_XLA_OPT``, which JAX accepts on a top-level jit only."""
    if _simulate_nested is _simulate:
        return _simulate(*args, **static)
    if any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(args)):
        return _simulate_nested(*args, **static)
    try:
        return _simulate(*args, **static)
    except ValueError as err:  # nested, with every argument a constant of the outer trace
        if "compiler_options" not in str(err):
            raise
        return _simulate_nested(*args, **static)


def _checked(sol: SystemSolution) -> SystemSolution:
    """``sol``, or a clear error where a step failed (:func:`simulate`'s ``throw``)."""
    failed = _failed(sol.outputs)
    if isinstance(failed, jax.core.Tracer):
        return _raise_on_failure(sol, sol.outputs, "simulate")
    if np.any(failed):
        k = int(np.argmax(np.asarray(failed)))
        detail = (f" at step {k + 1} (t = {float(sol.outputs.time[k]):.6g} s, result "
                  f"{int(sol.outputs.newton_result[k])})")
        raise RuntimeError(_STEP_FAILED.format(where="simulate", detail=detail))
    return sol


def _march(system, state0, xs: Inputs, controller, gust, *, n_steps: int,
           checkpoints: int | None) -> SystemSolution:
    """:func:`simulate` after validation: ``xs`` the open-loop input histories."""
    cstate0 = None if controller is None else controller.init(state0.outputs)

    def body(carry, u):
        state, cstate = carry
        if controller is not None:
            commands, cstate = controller(state.time, state.outputs, cstate)
            u = _plus(u, commands)
        state, out = system.step(state, u, gust=gust)
        return (state, cstate), out

    (final, cstate), outputs = _segmented_scan(body, (state0, cstate0), xs, n_steps,
                                               checkpoints)
    return SystemSolution(final, outputs, cstate)


# the one compiled program; ``eqx.debug.get_num_traces(simulate.jitted)`` counts its traces
# (compiled at JAXSHARP_MARCH_XLA_OPT's level when it is set: jaxsharp._xla.march_jit_kwargs)
_simulate = eqx.filter_jit(eqx.debug.assert_max_traces(_march, max_traces=None),
                           **march_jit_kwargs())
# the same march for a call nested in another jit (no compiler options there; _run_march)
_simulate_nested = (eqx.filter_jit(eqx.debug.assert_max_traces(_march, max_traces=None))
                    if march_jit_kwargs() else _simulate)
simulate.jitted = _simulate
simulate.jitted_nested = _simulate_nested  # the same object unless the options are set
