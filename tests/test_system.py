"""The coupled system object and its one ``simulate``: closed loop, gradients, adjoint memory,
trace counts.

Model: the Patil wing on the smallest mesh (4 elements, 2 chordwise panels, U dt = c / 2, a
closed wake of 8 chords) with a trailing-edge flap (25 % chord) on the outer half of the span,
in a 1-cos gust (2 m/s, 10 m) at 20 m/s, weakly coupled (the clamped-wing default). The
controller is the proportional law of :mod:`jaxsharp.control` from the root bending moment to
the flap. One forward program and one reverse-mode program, shared by every test through
module-level jitted functions: compiling and tracing them is most of this file's run time (7 min
on the loaded 2-core machine from an empty compilation cache, 4 min from a warm one, most of it
tracing the reverse-mode march). Slow: the checkpointed adjoint (a second reverse-mode
program) and the trimmed hale march (trim and the strongly coupled step).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsharp
from jaxsharp.beam import element_strains, reference_state, solve_static, zero_loads
from jaxsharp.cases import hale, patil_wing
from jaxsharp.control import Proportional
from jaxsharp.coupled import (
    AeroelasticModel,
    CoupledSettings,
    CoupledSystem,
    Inputs,
    Strong,
    Weak,
    attach_surface,
    freestream_a,
    simulate,
    steady_loads,
)
from jaxsharp.gust import OneMinusCosine
from jaxsharp.uvlm import Surface

M_CHORD = 2
N_STEPS = 30
KP = 1e-4  # rad of flap per N m of root bending moment
BENDING = ("root_moment_b", (1,))  # internal moment about y_b of the root element (N m)


def _flap_wing() -> AeroelasticModel:
    base = patil_wing(n_elements=4, m_chordwise=M_CHORD)
    s = base.surfaces[0]
    vertices_a = base.beam.node_positions_a[np.asarray(s.nodes)][None] + s.offsets_a
    surface = Surface(vertices_a, mirror=s.mirror, name=s.name)
    outer = np.arange(len(s.nodes)) >= len(s.nodes) // 2
    wing = attach_surface(base.beam, surface, s.nodes, controls=((0, 0.75, outer, 1.0),))
    return AeroelasticModel(base.beam, (wing,), base.rho, gravity=base.gravity,
                            control_names=("flap",), name="patil-flap")


def _system(model, u):
    return CoupledSystem(model, 1.0 / M_CHORD / u, u_inf_a=freestream_a(u, 0.0),
                         m_wake=8 * M_CHORD)


def _gust(u, length=10.0):
    # front on the leading edge at t = 0, convected with the stream past the clamped wing
    return OneMinusCosine(2.0, length, front_g=(-0.5, 0.0, 0.0), convection_speed=u)


def _bent(model, tip_force=2.0):
    """The wing in static equilibrium under a vertical tip force (N, up): a state whose root
    bending moment is about ``tip_force`` times the span (~30 N m; tip 0.14 m up)."""
    loads = zero_loads(model.beam)
    loads = eqx.tree_at(lambda b: b.dead_a, loads, loads.dead_a.at[-1, 2].set(tip_force))
    return solve_static(model.beam, loads).q


def _peak(solution, state0):
    """Smooth peak (Kreisselmeier-Steinhauser, rho = 20) of the squared root-bending-moment
    variation over the march, in units of (100 N m)^2."""
    dm = solution.outputs.root_moment_b[:, 1] - state0.outputs.root_moment_b[1]
    x = (dm / 100.0) ** 2
    rho = 20.0
    return jax.scipy.special.logsumexp(rho * x) / rho


# XLA's cheapest optimisation level for this file's programs: compiling, not running, is what
# these 30-step marches cost (measured on the 2-core machine: the forward march compiles in
# 49 s instead of ~150 s, the reverse-mode one in 144 s instead of 443 s; it runs in 8 s).
_CHEAP = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


# throw=False: the programs hold no Python callback (eqx.error_if), so the persistent
# compilation cache keeps them; the tests check outputs.newton_result themselves.
def _march(system, state0, controller, gust):
    return simulate(system, state0, N_STEPS, controller=controller, gust=gust, throw=False)


def _loss(kp, system, state0, controller, gust, checkpoints=None):
    controller = eqx.tree_at(lambda c: c.Kp, controller, kp)
    sol = simulate(system, state0, N_STEPS, controller=controller, gust=gust, throw=False,
                   checkpoints=checkpoints)
    return _peak(sol, state0)


_init = eqx.filter_jit(eqx.debug.assert_max_traces(lambda system, q: system.init(q=q),
                                                   max_traces=1), compiler_options=_CHEAP)
_march_jit = eqx.filter_jit(eqx.debug.assert_max_traces(_march, max_traces=1),
                            compiler_options=_CHEAP)
_grad_full = eqx.filter_jit(jax.grad(_loss), compiler_options=_CHEAP)
_grad_checkpointed = eqx.filter_jit(jax.grad(lambda *a: _loss(*a, checkpoints=4)),
                                    compiler_options=_CHEAP)


def _loss_forward(kp, system, state0, controller, gust):
    """The loss from the shared forward program (the peak taken outside it)."""
    controller = eqx.tree_at(lambda c: c.Kp, controller, jnp.asarray(kp, jnp.float64))
    return float(_peak(_march_jit(system, state0, controller, gust), state0))


@pytest.fixture(scope="module")
def wing():
    model = _flap_wing()
    system = _system(model, 20.0)
    state0 = _init(system, reference_state(model.beam))
    controller = Proportional(KP, BENDING[0], model.control_index("flap"), index=BENDING[1])
    return system, state0, controller, _gust(20.0)


# ------------------------------------------------------------------------------------------------
# The system object (no compilation)
# ------------------------------------------------------------------------------------------------


def test_default_coupling_is_strong_for_the_free_aircraft_and_weak_for_a_clamped_wing():
    aircraft = hale(n_wing=8, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=M_CHORD)
    system = CoupledSystem(aircraft, 0.01)
    assert isinstance(system.coupling, Strong)
    # the relaxed strong coupling of the CLI and tests/test_coupled_aircraft.py
    assert (system.coupling.n_subiterations, system.coupling.relaxation) == (2, 0.5)
    settings = system.settings  # derived: the flags come from the model
    assert settings.newmark.free_flying and settings.newmark.reference_node == 0
    assert settings.n_subiterations == 2
    wing = CoupledSystem(patil_wing(n_elements=4, m_chordwise=M_CHORD), 0.01)
    assert isinstance(wing.coupling, Weak) and wing.settings.n_subiterations == 0
    assert not wing.settings.newmark.free_flying
    # a legacy CoupledSettings maps onto the same strategies
    legacy = CoupledSettings(free_flying=True, m_wake=20, n_subiterations=3, relaxation=0.4)
    back = CoupledSystem.from_settings(aircraft, 0.01, legacy)
    assert back.coupling == Strong(3, 0.4) and back.m_wake == 20


def test_bad_strategies_are_clear_errors():
    model = patil_wing(n_elements=4, m_chordwise=M_CHORD)
    with pytest.raises(ValueError, match="n_subiterations"):
        Strong(0)
    with pytest.raises(ValueError, match="relaxation"):
        Strong(2, 0.0)
    with pytest.raises(ValueError, match="dt"):
        CoupledSystem(model, -0.01)
    with pytest.raises(ValueError, match="m_wake"):
        CoupledSystem(model, 0.01, m_wake=1)
    with pytest.raises(ValueError, match="output"):
        Proportional(1.0, "root_bending", 0)


def test_import_jaxsharp_loads_the_analysis_packages():
    for name in ("coupled", "cases", "linear", "control"):
        assert hasattr(jaxsharp, name)
    assert jaxsharp.coupled.simulate is simulate


# ------------------------------------------------------------------------------------------------
# The march
# ------------------------------------------------------------------------------------------------


def test_first_outputs_are_those_of_the_initial_state(wing):
    # From the wing bent by a tip force (then released) at 3 deg: the controller's first
    # sample (and its reference) are the initial state's outputs, not zeros, so the flap does
    # not see a false step at t = 0.
    system, _, controller, gust = wing
    model = system.model
    u_inf_a = jnp.asarray(freestream_a(20.0, np.deg2rad(3.0)), jnp.float64)
    system = eqx.tree_at(lambda s: s.u_inf_a, system, u_inf_a)
    q = _bent(model)
    state0 = _init(system, q)
    out0 = state0.outputs
    e = 0  # the root element
    moment = (model.beam.stiffness[e] @ element_strains(model.beam, q)[e])[3:]
    _, loads = eqx.filter_jit(steady_loads, compiler_options=_CHEAP)(model, q, u_inf_a,
                                                                    jnp.zeros(1))
    np.testing.assert_allclose(out0.root_moment_b, moment, rtol=1e-12)
    # the tip force's moment about the root element's midpoint, 2 N x 14 m
    np.testing.assert_allclose(abs(float(out0.root_moment_b[1])), 28.0, rtol=1e-2)
    np.testing.assert_allclose(out0.tip_deflection, q[-1, 2], rtol=1e-12)
    assert float(out0.tip_deflection) > 0.1
    np.testing.assert_allclose(out0.lift, loads.lift, rtol=1e-10)
    assert float(out0.time) == 0.0 and int(out0.newton_result) == 0
    sol = _march_jit(system, state0, controller, gust)
    assert np.all(np.asarray(sol.outputs.newton_result) == 0)
    flap = np.asarray(sol.outputs.controls[:, 0])
    assert flap[0] == 0.0  # Kp (r - y0) with r = y0
    assert np.abs(flap[1:]).max() > 1e-3
    np.testing.assert_allclose(sol.controller_state, out0.root_moment_b[1])


def test_gradient_of_the_peak_bending_moment_against_central_differences(wing):
    # d(peak)/dKp by reverse mode through the closed-loop march vs central differences,
    # Richardson-extrapolated from h = 1e-6 and 5e-7 (1 % and 0.5 % of Kp): the plain central
    # difference's truncation error (h^2 / 6 times the third derivative) is measured at 2e-7
    # of the derivative for h = 1e-6 (the loss is strongly nonlinear in Kp), the extrapolated
    # one O(h^4); round-off (eps |f| / h) stays below 1e-12 of it, and the beam's Newton
    # converges quadratically, so its stopping test leaves no noise at that level.
    system, state0, controller, gust = wing
    args = (system, state0, controller, gust)
    g = float(_grad_full(jnp.asarray(KP, jnp.float64), *args))

    def central(h):
        return (_loss_forward(KP + h, *args) - _loss_forward(KP - h, *args)) / (2 * h)

    d1, d2 = central(1e-6), central(5e-7)
    fd = (4.0 * d2 - d1) / 3.0
    print(f"d peak / d Kp: reverse {g:.12e}; central differences {d1:.12e} (h = 1e-6), "
          f"{d2:.12e} (5e-7), extrapolated {fd:.12e}: relative {abs(g - fd) / abs(fd):.1e}")
    assert abs(g) > 0.0
    assert abs(g - fd) <= 1e-6 * abs(fd)


@pytest.mark.slow
def test_checkpointed_adjoint_equals_the_full_memory_one(wing):
    # checkpoints=4: 4 segments of 8 steps (the last padded by 2 skipped steps) recomputed in
    # the backward pass; the same arithmetic, so the same gradient up to round-off (measured:
    # 2e-15 relative). Slow: a second reverse-mode program, with two levels of
    # rematerialization to trace (~6 min to trace and compile on the 2-core machine, loaded).
    system, state0, controller, gust = wing
    args = (system, state0, controller, gust)
    full = float(_grad_full(jnp.asarray(KP, jnp.float64), *args))
    bounded = float(_grad_checkpointed(jnp.asarray(KP, jnp.float64), *args))
    print(f"d peak / d Kp: full memory {full:.15e}, checkpointed {bounded:.15e}")
    assert abs(bounded - full) <= 1e-10 * abs(full)


def test_no_recompile_for_a_new_speed_gain_or_gust_length(wing):
    # One program for the march whatever the speed (free stream and time step), the gain and
    # the gust length: they are array leaves of the system, the controller and the gust.
    # simulate itself: traced (eqx.filter_eval_shape, nothing compiled) for new values, a
    # Python-float gain included, its program is traced once; the compiled march of this file
    # (_march_jit) runs them all from its one compilation.
    system, state0, controller, gust = wing
    model = system.model
    faster = _system(model, 23.0)
    state1 = _init(faster, reference_state(model.beam))
    cases = [(system, state0, controller, gust),
             (faster, state1, eqx.tree_at(lambda c: c.Kp, controller, 2e-4), _gust(23.0, 14.0)),
             (faster, state1, eqx.tree_at(lambda c: c.Kp, controller, jnp.asarray(-KP)),
              _gust(23.0, 7.0))]
    def traces():  # simulate's program, and its nested twin under JAXSHARP_MARCH_XLA_OPT
        fns = {id(f): f for f in (simulate.jitted, simulate.jitted_nested)}
        return sum(eqx.debug.get_num_traces(f) for f in fns.values())

    eqx.filter_eval_shape(simulate, *cases[0][:2], N_STEPS, controller=cases[0][2],
                          gust=cases[0][3])
    n_simulate = traces()
    assert n_simulate >= 1
    for sys_, s0, ctrl, g in cases[1:]:
        eqx.filter_eval_shape(simulate, sys_, s0, N_STEPS, controller=ctrl, gust=g)
    assert traces() == n_simulate
    for sys_, s0, ctrl, g in cases:
        ctrl = eqx.tree_at(lambda c: c.Kp, ctrl, jnp.asarray(ctrl.Kp, jnp.float64))
        sol = _march_jit(sys_, s0, ctrl, g)
        assert np.all(np.asarray(sol.outputs.newton_result) == 0)
    np.testing.assert_allclose(float(sol.outputs.time[-1]), N_STEPS / M_CHORD / 23.0,
                               rtol=1e-12)
    assert eqx.debug.get_num_traces(_march_jit) == 1
    assert eqx.debug.get_num_traces(_init) == 1


def test_bad_inputs_are_clear_errors(wing):
    # validated while tracing, before the step is compiled
    system, state0, controller, _ = wing
    with pytest.raises(ValueError, match="inputs.controls"):
        simulate(system, state0, N_STEPS, inputs=Inputs(controls=jnp.zeros((3, 1))))
    with pytest.raises(ValueError, match="n_steps"):
        simulate(system, state0, 0)
    with pytest.raises(ValueError, match="checkpoints"):
        simulate(system, state0, N_STEPS, checkpoints=0)
    # the state checks shared with linearize_system (coupled.check_system_state)
    longer = CoupledSystem(system.model, system.dt, u_inf_a=system.u_inf_a,
                           integrator=system.integrator, wake=system.wake,
                           coupling=system.coupling, m_wake=2 * system.m_wake)
    with pytest.raises(ValueError, match="simulate: state0's wake has"):
        simulate(longer, state0, N_STEPS)
    with pytest.raises(ValueError, match="state0 must be a jaxsharp.coupled.SystemState"):
        simulate(system, state0.beam, N_STEPS)


@pytest.mark.slow
def test_trimmed_aircraft_flies_on_with_the_trim_thrust():
    # The coarse hale of tests/test_coupled_aircraft.py, trimmed at 30 m/s and marched 1 s with
    # the defaults (strong coupling; inputs held: the trim controls and the trim thrust carried
    # by the state): the trimmed state is an equilibrium of the march, so the body velocity
    # stays put (bound 1e-4 m/s; measured ~1e-9) and the propellers keep the trim thrust.
    from jaxsharp.cases import HALE_SPEED
    from jaxsharp.coupled import NewmarkBeta, trim

    model = hale(n_wing=8, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=M_CHORD)
    sol = trim(model, jnp.asarray(HALE_SPEED))
    system = CoupledSystem(model, 1.0 / M_CHORD / HALE_SPEED, integrator=NewmarkBeta(0.02),
                           m_wake=10 * M_CHORD)
    state0 = system.init_trimmed(sol, HALE_SPEED)
    np.testing.assert_array_equal(state0.thrust, sol.thrust * np.ones(model.n_thrust))
    np.testing.assert_allclose(state0.outputs.v_a, state0.beam.v_a)
    n = int(round(1.0 * M_CHORD * HALE_SPEED))
    run = simulate(system, state0, n)
    out = run.outputs
    assert np.all(np.asarray(out.newton_result) == 0)
    np.testing.assert_array_equal(out.thrust, np.broadcast_to(state0.thrust, out.thrust.shape))
    dv = np.abs(np.asarray(out.v_a) - np.asarray(state0.beam.v_a)).max()
    print(f"1 s trimmed march: |dv| {dv:.2e} m/s, coupling residual "
          f"{float(np.max(out.coupling_change)):.1e} m")
    assert dv < 1e-4
