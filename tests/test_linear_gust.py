"""Gust inputs of the linear coupled model (``linearize_coupled(gust=True)``, ``gust_inputs``):
the linear gust response of the clamped Patil wing against the nonlinear march through the same
1-cos field at small amplitude, and the steady response to a uniform updraft against the
static aeroelastic solution at the equivalent incidence.

Patil wing, 4 elements, M = 4 chordwise panels, U = 20 m/s, U dt = c / 4, frozen wake of 32
rows (8 chords) closed far downstream, weak coupling (as the nonlinear march).
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import CHEAP_COMPILE

import jaxsharp.linear as jl
from jaxsharp.beam import reference_state
from jaxsharp.cases import patil_wing
from jaxsharp.coupled import (
    CoupledSettings,
    coupled_initial_state,
    coupled_simulate,
    freestream_a,
)
from jaxsharp.gust import OneMinusCosine
from jaxsharp.uvlm import FrozenWake

M_CHORD = 4
U = 20.0
SETTINGS = CoupledSettings(free_flying=False, m_wake=8 * M_CHORD, wake=FrozenWake())
N_STEPS = 80  # 1 s: the gust (0.3 s) and two periods of the first flap mode
AMPLITUDE = 1e-3  # m/s: w_g / U = 5e-5 rad, deep in the linear range


def _gust():
    # convected past the clamped wing at U, front 1 m ahead of the leading edge at t = 0
    return OneMinusCosine(AMPLITUDE, 6.0, front_g=(-1.5, 0.0, 0.0), direction_g=(-1.0, 0.0, 0.0),
                          convection_speed=U)


@pytest.fixture(scope="module")
def case():
    model = patil_wing(n_elements=4, m_chordwise=M_CHORD)
    q0 = reference_state(model.beam)
    # the compiled linearization of tests/test_linear_system.py (same wing, settings and flags;
    # the two files run one after the other on one worker: conftest)
    ss = jl.linearize_clamped_wing(model, jnp.asarray(U), SETTINGS, q=q0, gust=True,
                                   internal_loads=True)
    dt = 1.0 / M_CHORD / U
    s0 = coupled_initial_state(model, dt, SETTINGS, q=q0, u_inf_a=freestream_a(U, 0.0))
    return model, q0, ss, s0


def test_gust_input_names_and_sequence(case):
    model, _, ss, s0 = case
    names = jl.gust_input_names(model)
    assert len(names) == M_CHORD * 4 * 3  # 4 spanwise panels (one per element), 3 components
    assert names[0] == "gust.patil-wing[0,0,0]" and names[-1] == "gust.patil-wing[3,3,2]"
    assert ss.inputs.names == tuple(names)  # the clamped wing has no controls or thrust
    us = jl.gust_inputs(ss, model, s0, _gust(), N_STEPS)
    assert us.shape == (N_STEPS, ss.n_inputs)
    comp = np.asarray(us).reshape(N_STEPS, -1, 3)
    assert np.all(comp[..., :2] == 0.0)  # a vertical gust
    # sampled every U dt = 0.25 m of the 6 m profile: within 0.5 % of the peak
    np.testing.assert_allclose(comp[..., 2].max(), AMPLITUDE, rtol=5e-3)
    # the leading panel row meets the gust first, every spanwise station at the same time
    first = np.argmax(comp[..., 2] > 0.0, axis=0).reshape(M_CHORD, 4)
    assert np.all(first[0] == first[0, 0]) and np.all(np.diff(first[:, 0]) >= 0)
    with pytest.raises(ValueError, match="gust=True"):
        jl.gust_inputs(ss.select(inputs=[]), model, s0, _gust(), 3)


def test_linear_gust_response_matches_nonlinear(case):
    # Tip deflection through a 1e-3 m/s, 6 m gust: linear (gust inputs at the collocation
    # points) against the nonlinear march with the field (evaluated at the collocation points
    # and segment midpoints of the moving lattice). Measured 3.0e-4 of the 2.34e-4 m peak;
    # bound 2e-3: the nonlinear terms are ~1e-4 of it, the rest is the segment velocities,
    # which the linear model takes as the mean of the adjacent panels' collocation values (a
    # second-order difference in the panel size, on the small Kutta-Joukowski gust term).
    model, q0, ss, s0 = case
    gust = _gust()
    dt = 1.0 / M_CHORD / U
    sol = eqx.filter_jit(lambda m, s, g: coupled_simulate(  # one call
        m, s, dt, N_STEPS, SETTINGS, u_inf_a=freestream_a(U, 0.0), field=g, throw=False),
        compiler_options=CHEAP_COMPILE)(model, s0, gust)
    tip_nl = np.asarray(sol.outputs.tip_deflection)
    lin = ss.simulate(None, jl.gust_inputs(ss, model, s0, gust, N_STEPS))
    k = ss.outputs.index("tip_deflection")
    tip_lin = np.asarray(lin.x[1:] @ ss.C[k])  # states at t_1 .. t_N, as the march's outputs
    peak = np.abs(tip_nl).max()
    err = np.abs(tip_lin - tip_nl).max() / peak
    print(f"gust peak tip deflection {peak:.4e} m; linear - nonlinear {err:.2e} of the peak")
    assert peak > 1e-5  # ~ (w_g / U) x the static tip deflection per radian
    assert err < 2e-3


def test_uniform_updraft_equals_incidence(case):
    # The steady linear response to a uniform updraft w is that to an incidence w / U: solve
    # (E - A) x = B u for the constant gust input and compare the tip deflection with the
    # static aeroelastic solution at alpha = w / U (linear range). Measured: equal to 7
    # digits (2.864412e-3 m); bound 1e-4: the frozen wake (8 chords closed by a horseshoe) is
    # the steady wake, and the static solve's nonlinearity at 5e-5 rad is ~1e-5.
    from jaxsharp.coupled import static_aeroelastic

    model, q0, ss, s0 = case
    w = AMPLITUDE
    u = np.zeros(ss.n_inputs)
    u[ss.inputs.indices("gust.*,2]")] = w
    x = np.linalg.solve(np.asarray(ss.E - ss.A), np.asarray(ss.B) @ u)
    tip_lin = float(ss.C[ss.outputs.index("tip_deflection")] @ x)
    st = static_aeroelastic(model, U, w / U, gravity=False)
    ref = reference_state(model.beam)
    tip_static = float(st.q[-1, 2] - ref[-1, 2])
    print(f"uniform updraft tip deflection: linear {tip_lin:.6e} m, static {tip_static:.6e} m")
    np.testing.assert_allclose(tip_lin, tip_static, rtol=1e-4)
    # the internal load distribution (element forces and moments, outputs internal_loads_b)
    # against stiffness @ strain of the static solution: bending moment and shear per element
    from jaxsharp.beam import element_strains

    idx = ss.outputs.indices("internal_loads_b*")
    loads_lin = (np.asarray(ss.C)[idx] @ x).reshape(-1, 6)
    loads_static = np.asarray(jnp.einsum("eij,ej->ei", model.beam.stiffness,
                                         element_strains(model.beam, st.q)))
    bending = np.abs(loads_static[:, 4]).max()
    print(f"root bending moment {loads_static[0, 4]:.4e} N m")
    assert bending > 0.0
    np.testing.assert_allclose(loads_lin[:, 4], loads_static[:, 4], rtol=1e-4,
                               atol=1e-6 * bending)
    np.testing.assert_allclose(loads_lin[:, 2], loads_static[:, 2], rtol=1e-4,
                               atol=1e-6 * np.abs(loads_static[:, 2]).max())
