"""``jaxsharp.linear.linearize_system``, the one linearization of the coupled system, against its
recipes: ``linearize_clamped_wing`` on the same system runs the same compiled program (no second
trace) and gives bitwise the same matrices, a new speed traces nothing again, a prescribed-wake
system is linearized with the frozen wake substituted, and the argument errors (raised before
tracing).

The Patil wing of tests/test_linear_gust.py (4 elements, M = 4 chordwise panels, U dt = c / 4 at
20 m/s, frozen wake of 32 rows closed far downstream, weak coupling; 232 states), gust inputs
and element loads on: one compiled linearization (and one initial state) for the whole file.
Slow: the small hale of tests/test_encounter.py through ``linearize_trimmed_aircraft`` and
``linearize_system`` (its program is the one those tests compile).
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsharp.linear as jl
from jaxsharp.beam import reference_state
from jaxsharp.cases import patil_wing
from jaxsharp.coupled import CoupledSettings, CoupledSystem, freestream_a
from jaxsharp.uvlm import FrozenWake, PrescribedWake

M_CHORD = 4
U = 20.0
SETTINGS = CoupledSettings(free_flying=False, m_wake=8 * M_CHORD, wake=FrozenWake())
MODEL = patil_wing(n_elements=4, m_chordwise=M_CHORD)
Q0 = reference_state(MODEL.beam)
FLAGS = {"gust": True, "internal_loads": True}


def _traces():
    return eqx.debug.get_num_traces(jl.linearize_system.jitted)


def _matrices(ss):
    return {k: np.asarray(getattr(ss, k)) for k in ("E", "A", "B", "C", "D", "dt", "x_op",
                                                    "u_op", "y_op")}


def _assert_same(ss, other):
    assert ss.states.names == other.states.names
    assert ss.inputs.names == other.inputs.names
    assert ss.outputs.names == other.outputs.names
    for k, v in _matrices(ss).items():
        np.testing.assert_array_equal(v, _matrices(other)[k], err_msg=k)


def _system(speed, dt):
    """The system ``linearize_clamped_wing`` builds from ``SETTINGS`` at ``speed`` (m/s)."""
    return CoupledSystem.from_settings(MODEL, dt, SETTINGS, u_inf_a=freestream_a(speed, 0.0))


@pytest.fixture(scope="module")
def wing():
    n0 = _traces()
    ss = jl.linearize_clamped_wing(MODEL, U, SETTINGS, q=Q0, **FLAGS)
    n1 = _traces()
    system = _system(U, ss.dt)
    lin = jl.linearize_system(system, system.init(q=Q0), **FLAGS)
    return ss, lin, n1 - n0, _traces() - n1


def test_clamped_wing_recipe_is_linearize_system(wing):
    ss, lin, recipe_traces, direct_traces = wing
    assert recipe_traces <= 1  # 0 if this process traced it already
    assert direct_traces == 0  # the same compiled program
    _assert_same(ss, lin.statespace)
    # q, q_dot, q_ddot of 4 free nodes; bound circulations and rates (4 x 4); 32 wake rows
    assert ss.n_states == 3 * 4 * 6 + 2 * 16 + 32 * 4 == lin.n_states
    assert lin.output_names[:3] == ("internal_loads_b[0,0]", "internal_loads_b[0,1]",
                                    "internal_loads_b[0,2]")
    assert lin.input_names == tuple(jl.gust_input_names(MODEL))


def test_operating_point_and_names(wing):
    _, lin, _, _ = wing
    assert isinstance(lin.system.wake, FrozenWake)
    np.testing.assert_allclose(float(lin.dt), 1.0 / M_CHORD / U, rtol=1e-15)
    assert float(lin.dt) == float(lin.system.dt)
    np.testing.assert_allclose(float(lin.airspeed), U, rtol=1e-15)
    assert lin.controls.shape == (0,) and lin.thrust.shape == (0,)
    assert lin.state_names == lin.states.names and "q[4,4]" in lin.state_names
    assert "gamma_wake.patil-wing[31,3]" in lin.state_names
    assert (lin.n_inputs, lin.n_outputs) == (lin.statespace.n_inputs, lin.statespace.n_outputs)
    np.testing.assert_array_equal(lin.state.beam.q, Q0)


def test_new_speed_runs_the_same_program(wing):
    # floats are traced: a new speed (dt and u_inf_a), given as a Python float or an array,
    # through the recipe or directly, traces nothing again
    _, lin, _, _ = wing
    n0 = _traces()
    ss = jl.linearize_clamped_wing(MODEL, 25.0, SETTINGS, q=Q0, **FLAGS)
    system = _system(jnp.asarray(25.0), ss.dt)
    direct = jl.linearize_system(system, system.init(q=Q0), **FLAGS)
    assert _traces() == n0
    _assert_same(ss, direct.statespace)
    np.testing.assert_allclose(float(ss.dt), 1.0 / M_CHORD / 25.0, rtol=1e-15)
    assert not np.array_equal(np.asarray(ss.A), np.asarray(lin.statespace.A))


def test_prescribed_wake_is_linearized_frozen(wing):
    # the wake geometry is no state of the linear model: a system with the march's prescribed
    # wake is linearized with FrozenWake() substituted (the same program and matrices); the
    # initial state does not depend on the wake strategy
    ss, lin, _, _ = wing
    prescribed = CoupledSystem(MODEL, ss.dt, u_inf_a=freestream_a(U, 0.0),
                               m_wake=SETTINGS.m_wake)  # default: prescribed wake, Weak()
    state = prescribed.init(q=Q0)
    n0 = _traces()
    other = jl.linearize_system(prescribed, state, **FLAGS)
    assert _traces() == n0
    assert isinstance(other.system.wake, FrozenWake)
    assert isinstance(prescribed.wake, PrescribedWake)  # the system given is unchanged
    _assert_same(lin.statespace, other.statespace)


def test_argument_errors_before_tracing(wing):
    _, lin, _, _ = wing
    system, state = lin.system, lin.state
    n0 = _traces()
    with pytest.raises(ValueError, match="CoupledSystem"):
        jl.linearize_system(MODEL, state)
    with pytest.raises(ValueError, match="SystemState"):
        jl.linearize_system(system, state.coupled)
    longer = CoupledSystem(MODEL, system.dt, u_inf_a=system.u_inf_a, m_wake=2 * system.m_wake)
    with pytest.raises(ValueError, match="wake has"):
        jl.linearize_system(longer, state)
    with pytest.raises(ValueError, match="not both"):
        jl.linearize_system(system, state, internal_loads=True, outputs=jl.coupled_outputs)
    single = eqx.tree_at(lambda s: s.beam.q, state, state.beam.q.astype(jnp.float32))
    with pytest.raises(ValueError, match="float64"):
        jl.linearize_system(system, single)
    with pytest.raises(ValueError, match="clamped"):
        jl.aircraft_stability(lin)
    assert _traces() == n0


# ------------------------------------------------------------------------------------------------
# The trimmed aircraft (slow: the small hale's linearization, shared with test_encounter)
# ------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_trimmed_aircraft_recipe_is_linearize_system():
    from jaxsharp.cases import HALE_SPEED, hale
    from jaxsharp.coupled import trim

    model = hale(n_wing=8, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=1)
    sol = trim(model, jnp.asarray(HALE_SPEED))
    recipe = jl.linearize_trimmed_aircraft(model, HALE_SPEED, m_wake=12, trim_solution=sol,
                                           check_equilibrium=False, gust=True)
    # the march's system (prescribed wake, Strong() coupling: the recipe's Strong(1) is the
    # same converged step, in the same program), linearized with the frozen wake
    system = CoupledSystem(model, recipe.dt, m_wake=12)
    n0 = _traces()
    lin = jl.linearize_system(system, system.init_trimmed(sol, HALE_SPEED), gust=True,
                              internal_loads=True)
    assert _traces() == n0
    keep = [i for i, n in enumerate(lin.output_names) if not n.startswith("internal_loads_b")]
    _assert_same(recipe.system, lin.statespace.select(outputs=np.array(keep, int)))
    np.testing.assert_allclose(float(lin.airspeed), HALE_SPEED, rtol=1e-12)
    np.testing.assert_array_equal(lin.thrust, sol.thrust * np.ones(model.n_thrust))
    a = jl.aircraft_stability(recipe, n_modes=8)
    b = jl.aircraft_stability(lin, n_modes=8)
    np.testing.assert_array_equal(np.asarray(a.s), np.asarray(b.s))
    assert a.labels == b.labels
    # the march's strongly coupled step from the operating point: it stays put
    structure, circulation = np.asarray(lin.equilibrium_residual())
    assert structure < 1e-2 and circulation < 1e-5
