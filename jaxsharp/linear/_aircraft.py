"""Linear model and stability of a trimmed free-flying aircraft (DESIGN.md §6-§7, seed Eq. 16).

:func:`linearize_trimmed_aircraft` trims the aircraft in level flight
(:func:`~jaxsharp.coupled.trim`), builds the trimmed state
(:meth:`~jaxsharp.coupled.CoupledSystem.init_trimmed`, that of
:func:`~jaxsharp.coupled.trimmed_initial_state`: attitude pitched by the trimmed AoA, flying
forward in still air, the steady UVLM solution on a straight frozen wake) and linearizes one
coupled step there (:func:`~jaxsharp.linear.linearize_system`, whose states are those of
:func:`linearize_coupled`: structure, rigid-body velocities and rates, Euler angles, bound and
wake circulations, controls). :func:`aircraft_stability` gives the eigenvalues
with flight-mode labels (phugoid, short period, Dutch roll, roll, spiral, aeroelastic) from the
kinetic-energy content of each eigenvector (:func:`kinetic_energy_scales`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._coupled import _free_nodes
from ._eigen import Eigen, FlightModeGroups, eigen, flight_mode_labels
from ._statespace import DescriptorStateSpace
from ._system import SystemLinearization, linearize_system

__all__ = ["AircraftLinearization", "linearize_trimmed_aircraft", "aircraft_stability",
           "kinetic_energy_scales"]


class AircraftLinearization(eqx.Module):
    """A trimmed aircraft's linear model.

    - ``system``: the :class:`DescriptorStateSpace` of one coupled step (states of
      :func:`linearize_coupled` for a free-flying model; inputs ``controls`` (aileron, elevator,
      rudder, rad) and ``thrust`` (N per propeller); outputs ``tip_deflection``, ``tip_twist``,
      ``root_bending_moment``, ``v_a``, ``w_a``, ``euler``);
    - ``trim``: the :class:`~jaxsharp.coupled.TrimSolution`; ``state``: the trimmed
      :class:`~jaxsharp.coupled.CoupledState` (the operating point);
    - ``u_inf`` (m/s), ``dt`` (s);
    - ``equilibrium_residual`` (2,): max |x+ - x| of one nonlinear step from the operating point
      over the structural and rigid-body entries and over the circulations (m^2/s)
      (:func:`equilibrium_residual`; NaN unless ``check_equilibrium``); small when the trimmed
      state is a fixed point of the march;
    - ``mode_scales`` (n_states,): per-state scales for :func:`flight_mode_labels`
      (:func:`kinetic_energy_scales`).
    """

    system: DescriptorStateSpace
    trim: object
    state: object
    u_inf: Float[Array, ""]
    dt: Float[Array, ""]
    equilibrium_residual: Float[Array, "2"]
    mode_scales: Float[Array, " n"]


def kinetic_energy_scales(model, system: DescriptorStateSpace, state) -> Float[Array, " n"]:
    """Per-state scales ``1 / sqrt(M_ii)`` for the velocity-level states ``q_dot[i,j]``, ``v_a[k]``,
    ``w_a[k]`` (``M_ii`` the diagonal of the mass matrix of the structure and rigid body at
    ``state``, the Hessian of :func:`~jaxsharp.beam.kinetic_energy`), ``inf`` for all others.

    With these :func:`flight_mode_labels` weighs an eigenvector's entries by their (diagonal)
    kinetic energy: rigid-body velocities against deformation rates, independent of units, with
    displacements, accelerations and circulations left out (the latter are slaved to the motion
    and carry no mass; a mode with no velocity content at all falls back to unscaled weights).
    """
    from ..beam import kinetic_energy

    b = state.beam
    n = model.beam.n_nodes

    def energy(v):
        return kinetic_energy(model.beam, b.q, v[:6 * n].reshape(n, 6), v[6 * n:6 * n + 3],
                              v[6 * n + 3:])

    v0 = jnp.concatenate([b.q_dot.reshape(-1), b.v_a, b.w_a])
    diag = jnp.diagonal(jax.hessian(energy)(v0))
    free = _free_nodes(model)
    where = {f"q_dot[{int(k)},{j}]": 6 * int(k) + j for k in free for j in range(6)}
    where.update({f"v_a[{k}]": 6 * n + k for k in range(3)})
    where.update({f"w_a[{k}]": 6 * n + 3 + k for k in range(3)})
    idx = np.array([where.get(name, -1) for name in system.states.names], int)
    m = jnp.where(jnp.asarray(idx >= 0), diag[np.maximum(idx, 0)], 0.0)
    return jnp.where(m > 0.0, 1.0 / jnp.sqrt(jnp.where(m > 0.0, m, 1.0)), jnp.inf)


_kinetic_energy_scales = eqx.filter_jit(kinetic_energy_scales)


def _at_trim(system, trim_solution, u_inf, check_equilibrium: bool, gust: bool,
             internal_loads: bool):
    """``(linearization, equilibrium residual (2,) or NaN, mode scales)`` of ``system`` in the
    trimmed level flight of ``trim_solution`` at ``u_inf`` (m/s): jitted pieces, shared with
    :func:`~jaxsharp.linear.linearize_system` and the march's ``init_trimmed``."""
    lin = linearize_system(system, system.init_trimmed(trim_solution, u_inf), gust=gust,
                           internal_loads=internal_loads)
    res = lin.equilibrium_residual() if check_equilibrium else jnp.full(2, jnp.nan)
    return lin, res, _kinetic_energy_scales(system.model, lin.statespace, lin.state.coupled)


@eqx.filter_jit
def linearize_at_trim(model, trim_solution, u_inf, dt, settings, check_equilibrium, gust,
                      internal_loads):
    """The traced core of :func:`linearize_trimmed_aircraft` (jittable, no trim, no selection):
    ``(system, state, equilibrium residual (2,) or NaN, mode scales)`` of ``model`` at the
    ``trim_solution``, speed ``u_inf`` (m/s), step ``dt`` (s) and ``CoupledSettings``; the
    static flags ``check_equilibrium``, ``gust`` and ``internal_loads`` as there. A recipe on
    :func:`~jaxsharp.linear.linearize_system` (``CoupledSystem.from_settings`` and
    ``init_trimmed``); ``state`` is the trimmed :class:`~jaxsharp.coupled.CoupledState`."""
    from ..coupled import CoupledSystem

    lin, res, scales = _at_trim(CoupledSystem.from_settings(model, dt, settings),
                                trim_solution, u_inf, check_equilibrium, gust, internal_loads)
    return lin.statespace, lin.state.coupled, res, scales


def linearize_trimmed_aircraft(model, u_inf, *, m_wake: int, dt=None, trim_solution=None,
                               numerical_damping=0.0, n_subiterations: int = 1,
                               check_equilibrium: bool = True, gust: bool = False,
                               internal_loads: bool = False) -> AircraftLinearization:
    """Trim a free-flying ``model`` at ``u_inf`` (m/s) and linearize its coupled step there.

    - ``m_wake`` (static): frozen wake rows (wake length ``m_wake u_inf dt``; the last row is
      closed far downstream where :class:`~jaxsharp.coupled.CoupledSettings` does so).
    - ``dt`` (s): default one chordwise panel of the first surface per step, ``c / (M U)``.
    - ``trim_solution``: reuse a :class:`~jaxsharp.coupled.TrimSolution` (default: trim now;
      failure raises).
    - ``numerical_damping``: Newmark alpha of the structure and rigid body (0: average
      acceleration, which leaves the unresolved structural modes near the Nyquist frequency on
      the unit circle); ``n_subiterations``: > 0 (default) the strongly coupled step (loads on
      the structure at t + dt, the converged monolithic scheme), 0 weak coupling (loads on the
      Newmark predictor). On the HALE the weakly coupled step has spurious unstable eigenvalues
      near the Nyquist frequency (up to Re s = +57 1/s for the 1e3-stiff aircraft, +21 1/s for
      the flexible one, 16 wing panels, M = 4) that strong coupling removes or weakens.

    - ``check_equilibrium`` (static): also take one nonlinear step from the operating point
      (``equilibrium_residual``; NaN when off), which compiles the nonlinear coupled step too.
    - ``gust`` (static): add the gust inputs (air velocity in G at every collocation point,
      :func:`linearize_coupled`; sequences for a field from :func:`~jaxsharp.linear.gust_inputs`);
      ``internal_loads`` (static): add every element's internal loads to the outputs
      (:func:`~jaxsharp.linear.coupled_outputs`).

    A recipe on :func:`~jaxsharp.linear.linearize_system`: the
    :class:`~jaxsharp.coupled.CoupledSystem` ``(model, dt, integrator=NewmarkBeta(
    numerical_damping), wake=FrozenWake(), coupling=Strong(n_subiterations) or Weak(),
    m_wake)`` linearized about ``system.init_trimmed(trim_solution, u_inf)``; the same
    compiled programs as those calls. One compiled linearization per mesh, ``m_wake`` and
    coupling; ``u_inf``, ``dt``, ``numerical_damping`` and the model's arrays are traced.
    """
    from ..coupled import CoupledSystem, NewmarkBeta, Strong, Weak, panel_dt, trim
    from ..uvlm import FrozenWake

    if not model.free_flying:
        raise ValueError(f"linearize_trimmed_aircraft: model '{model.name}' is clamped; use "
                         "linearize_clamped_wing (or linearize_coupled) for wings.")
    u_inf = jnp.asarray(u_inf, jnp.float64)
    dt = panel_dt(model, u_inf) if dt is None else jnp.asarray(dt, jnp.float64)
    if trim_solution is None:
        trim_solution = trim(model, u_inf)
    system = CoupledSystem(model, dt, integrator=NewmarkBeta(numerical_damping),
                           wake=FrozenWake(),
                           coupling=Strong(int(n_subiterations)) if n_subiterations else Weak(),
                           m_wake=int(m_wake))
    # one compiled program per mesh, wake and coupling: the gust inputs and the element loads
    # are always linearized (the gust columns add ~15 % to the run on the full aircraft, a
    # second program would add its whole compile) and dropped here when not asked for
    lin, res, scales = _at_trim(system, trim_solution, u_inf, bool(check_equilibrium), True,
                                True)
    ss = lin.statespace
    if not gust:
        ss = ss.select(inputs=np.array([i for i, n in enumerate(ss.inputs.names)
                                        if not n.startswith("gust.")], int))
    if not internal_loads:
        ss = ss.select(outputs=np.array([i for i, n in enumerate(ss.outputs.names)
                                         if not n.startswith("internal_loads_b")], int))
    return AircraftLinearization(ss, trim_solution, lin.state.coupled, u_inf, dt, res, scales)


def aircraft_stability(lin: AircraftLinearization | SystemLinearization, *,
                       n_modes: int | None = None, target: complex = 0.0,
                       groups: FlightModeGroups | None = None,
                       resolved_rad_s: float | None = None) -> Eigen:
    """Eigenvalues of a trimmed aircraft's linear model (least stable first) with flight-mode
    labels from the kinetic-energy content of the eigenvectors.

    ``lin``: an :class:`AircraftLinearization`, or the :class:`SystemLinearization` of a
    free-flying system (:func:`~jaxsharp.linear.linearize_system`; its mode scales are
    computed here, :func:`kinetic_energy_scales`).

    ``n_modes=None``: all finite eigenvalues (dense QZ after exact elimination of the constraint
    rows; two thousand states take about a minute); ``n_modes=k``: the k nearest ``target``
    (1/s) by shift-invert Arnoldi. Labels: :func:`flight_mode_labels` with ``lin.mode_scales``
    on the eigenvalues with ``|s| <= resolved_rad_s`` (default half the Nyquist frequency
    ``pi / (2 dt)``): ``'aeroelastic'`` where deformation rates carry more than half of the
    kinetic energy of the eigenvector, ``'neutral'`` for the heading mode (``s = 0``); faster
    ones are ``'unresolved'`` (modes the time step does not resolve, whose discrete eigenvalues
    are numerical: fast oscillations, and real ones decaying by more than a factor
    ``exp(pi / 2)`` per step, e.g. ``z ~ 1e-9``, which a bound on ``|Im s|`` alone let through
    and named after their content, a "roll" at -1250 1/s).
    """
    if isinstance(lin, SystemLinearization):
        if not lin.model.free_flying:
            raise ValueError(f"aircraft_stability: model '{lin.model.name}' is clamped (flight "
                             "modes need a free-flying model); use jaxsharp.linear.eigen.")
        system = lin.statespace
        scales = np.asarray(_kinetic_energy_scales(lin.model, system, lin.state.coupled))
    else:
        system, scales = lin.system, np.asarray(lin.mode_scales)
    dt = float(lin.dt)
    limit = 0.5 * np.pi / dt if resolved_rad_s is None else float(resolved_rad_s)

    def labeler(e):
        s = np.asarray(e.s)
        ok = np.nonzero(np.abs(s) <= limit)[0]
        sub = Eigen(e.z[ok], e.s[ok], e.vectors[:, ok], e.dt, e.names)
        labels = np.array(["unresolved"] * len(s), dtype=object)
        labels[ok] = flight_mode_labels(sub, groups, scales=scales)
        return tuple(str(x) for x in labels)

    return eigen(system, n_modes=n_modes, target=target, labeler=labeler)
