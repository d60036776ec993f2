"""Nonlinear coupled time marching (UVLM + Newmark beam): flutter of the Patil wing by time
marching below and above the flutter speed, weak against strong coupling, input validation.

The Patil wing (8 elements, M = 8 chordwise panels, U dt = c / 8, 96 wake rows = 12 chords)
starts undeformed at zero incidence with a twist-rate perturbation; the response is the tip twist.
Reference flutter speed 32.21 m/s (REFERENCES.md); the march must decay at 24 m/s (25 % below)
and grow at 36 m/s (12 % above, still below divergence at 37.3 m/s). M = 8 as in the linear
flutter study (32.3 m/s, tests/test_linear_coupled.py). Before the UVLM's unsteady loads were
made second order in 1/M (commit 5cbff0d) the pitching moment carried a first-order error of
about 0.9 / M, and with M = 4 this march grew already at 12-24 m/s.
"""

import functools

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import CHEAP_COMPILE

from jaxsharp._xla import march_jit_kwargs
from jaxsharp.cases import patil_wing
from jaxsharp.coupled import (
    CoupledSettings,
    coupled_initial_state,
    coupled_simulate,
    freestream_a,
)

M_CHORD = 8
N_STEPS = 480


def _model():
    return patil_wing(n_elements=8, m_chordwise=M_CHORD)


def _twist_rate(model):
    s = model.beam.node_positions_a[:, 1]
    return jnp.zeros((model.beam.n_nodes, 6)).at[:, 4].set(0.05 * s / 16.0)


def _march(model, u, n_steps, n_subiterations):
    settings = CoupledSettings(free_flying=False, m_wake=12 * M_CHORD,
                               n_subiterations=n_subiterations)
    dt = 1.0 / M_CHORD / u
    u_inf = freestream_a(u, 0.0)
    s0 = coupled_initial_state(model, dt, settings, q_dot=_twist_rate(model), u_inf_a=u_inf)
    return coupled_simulate(model, s0, dt, n_steps, settings, u_inf_a=u_inf, throw=False)


# two 480-step marches: compiled as a march (JAXSHARP_MARCH_XLA_OPT, conftest)
@functools.partial(eqx.filter_jit, **march_jit_kwargs())
def _weak(model, u):
    return _march(model, u, N_STEPS, 0).outputs


@pytest.fixture(scope="module")
def weak_runs():
    model = _model()
    return model, {u: _weak(model, jnp.asarray(u)) for u in (24.0, 36.0)}


def _envelope(x, n_windows=6):
    w = len(x) // n_windows
    return np.array([np.ptp(x[i * w:(i + 1) * w]) for i in range(n_windows)])


def test_patil_flutter_by_time_marching(weak_runs):
    # Tip twist peak-to-peak over six windows of 80 steps (0.42 s at 24 m/s, 0.28 s at 36):
    # measured 0.0029 -> 0.0015 rad at 24 m/s (decay) and 0.0042 -> 0.103 rad at 36 m/s
    # (growth x25). Bounds: the last window below 0.8x the first (decay) / above 5x (growth).
    _, runs = weak_runs
    for u, out in runs.items():
        assert np.all(np.asarray(out.newton_result) == 0), u
        assert np.all(np.isfinite(np.asarray(out.q)))
    below = _envelope(np.asarray(runs[24.0].q[:, -1, 4]))
    above = _envelope(np.asarray(runs[36.0].q[:, -1, 4]))
    print("tip twist envelope 24 m/s", below, "36 m/s", above)
    assert below[-1] < 0.8 * below[0]
    assert above[-1] > 5.0 * above[0]
    assert np.all(np.diff(above) > 0)  # monotone growth above the flutter speed


def test_weak_and_strong_coupling_agree(weak_runs):
    # 40 steps at 24 m/s (U dt = c / 8): the loosely coupled march (loads from the Newmark
    # predictor) and the strongly coupled one (3 sub-iterations, aero and structure consistent
    # at every step) agree to a small fraction of the response amplitude (bound 5 %), and the
    # last sub-iteration moved the structure by less than 1e-6 m (converged coupling).
    model, runs = weak_runs
    strong = eqx.filter_jit(lambda m, u: _march(m, u, 40, 3).outputs,  # one call
                            compiler_options=CHEAP_COMPILE)(model, jnp.asarray(24.0))
    tw_weak = np.asarray(runs[24.0].q[:40, -1, 4])
    tw_strong = np.asarray(strong.q[:, -1, 4])
    diff = np.abs(tw_weak - tw_strong).max() / np.abs(tw_strong).max()
    print(f"weak vs strong: max twist difference {diff:.2e} of the amplitude; last pass moved "
          f"{float(np.max(strong.coupling_change)):.1e} m")
    assert diff < 0.05
    assert float(np.max(strong.coupling_change)) < 1e-6


def test_bad_settings_are_clear_errors():
    model = _model()
    with pytest.raises(ValueError, match="free_flying"):
        _ = coupled_initial_state(model, 0.01, CoupledSettings(free_flying=True))
    with pytest.raises(ValueError, match="n_subiterations"):
        CoupledSettings(n_subiterations=-1)
    with pytest.raises(ValueError, match="m_wake"):
        CoupledSettings(m_wake=0)


def _gust_peak(n_elements, m_chord, wake_chords, panel_fraction, u=20.0, duration=1.0):
    """Peak tip deflection (m) of the Patil wing in a 1 m/s, 8 m 1-cos gust at ``u``: M
    chordwise panels, ``U dt = c / (M * panel_fraction)``, a closed wake of ``wake_chords``."""
    from jaxsharp.gust import OneMinusCosine

    model = patil_wing(n_elements=n_elements, m_chordwise=m_chord)
    dt = 1.0 / (m_chord * panel_fraction) / u
    settings = CoupledSettings(free_flying=False,
                               m_wake=int(round(wake_chords * m_chord * panel_fraction)))
    u_inf = freestream_a(u, 0.0)
    field = OneMinusCosine(1.0, 8.0, front_g=(-0.5, 0.0, 0.0), convection_speed=u)
    n = int(round(duration / dt))

    @eqx.filter_jit
    def run(model):
        s0 = coupled_initial_state(model, dt, settings, u_inf_a=u_inf, field=field)
        return coupled_simulate(model, s0, dt, n, settings, u_inf_a=u_inf, field=field,
                                throw=False).outputs

    out = run(model)
    assert np.all(np.asarray(out.newton_result) == 0)
    return float(np.max(np.asarray(out.tip_deflection)))


@pytest.mark.slow
def test_gust_response_converges_with_wake_length_and_time_step():
    # Patil wing (8 elements, M = 8) at 20 m/s in a 1-cos gust: the peak tip deflection
    # converges as the closed wake lengthens (6 -> 12 -> 24 chords: the change at least halves
    # and ends below 0.5 %) and as the time step halves (U dt = c/8 -> c/16, wake panels half
    # the bound panels: change below 3 %, the scheme being first order in the wake discretisation
    # of the shed vorticity). ~8 min.
    p6, p12, p24 = (_gust_peak(8, 8, w, 1) for w in (6, 12, 24))
    p12_fine = _gust_peak(8, 8, 12, 2)
    print(f"peak tip deflection: wake 6/12/24 chords {p6:.5f} {p12:.5f} {p24:.5f} m; "
          f"dt halved {p12_fine:.5f} m")
    assert abs(p24 - p12) < 0.5 * abs(p12 - p6) + 1e-9
    assert abs(p24 - p12) / p24 < 5e-3
    assert abs(p12_fine - p12) / p12_fine < 3e-2


def test_quasi_newton_sub_iterations_converge_where_aitken_diverges():
    # Each strong-coupling pass is a fixed-point map x -> H(x) of the beam state at t + dt.
    # Model problem: an affine H whose Jacobian has rank 3 and eigenvalues -3, -1.5 and 0.9
    # (added-mass-like modes: the plain iteration diverges on the first two). IQN-ILS on an
    # affine map is a Krylov method (Degroote et al. 2009): with r = H(x) - x its history of
    # differences spans the range of the Jacobian after three updates, so the error collapses
    # at the fourth pass (measured 4e-8 of the initial error, the ridge of the least squares)
    # and is at round-off at the fifth (1.7e-12; bound 1e-9). Aitken's scalar factor cannot
    # cancel eigenvalues of both signs: after five passes it is still 15 % off (bound 0.1 %).
    import jax
    from jax.flatten_util import ravel_pytree

    from jaxsharp.beam import DynamicState
    from jaxsharp.coupled._dynamics import (
        _aitken_init,
        _aitken_update,
        _quasi_newton_init,
        _quasi_newton_update,
    )

    rng = np.random.default_rng(3)
    n = 4
    state = DynamicState(*(jnp.asarray(rng.standard_normal(s)) for s in (
        (n, 6), (n, 6), (n, 6), 3, 3, 3, 3, 4, 3)))
    state = eqx.tree_at(lambda b: b.quat_ga, state, jnp.array([1.0, 0.0, 0.0, 0.0]))
    x_star, unravel = ravel_pytree(state)
    dim = x_star.size
    basis = np.linalg.qr(rng.standard_normal((dim, 3)))[0]
    # keep the quaternion out of the modes (it is renormalized after every update)
    qi = np.arange(dim)[np.asarray(ravel_pytree(eqx.tree_at(
        lambda b: b.quat_ga, jax.tree_util.tree_map(jnp.zeros_like, state),
        jnp.ones(4)))[0]) > 0]
    basis[qi] = 0.0
    basis = np.linalg.qr(basis)[0]
    jac = jnp.asarray(basis @ np.diag([-3.0, -1.5, 0.9]) @ basis.T)

    def h(beam):
        x, _ = ravel_pytree(beam)
        return unravel(x_star + jac @ (x - x_star))

    x0 = unravel(x_star + jnp.asarray(basis @ np.array([1e-3, -2e-3, 5e-4])))
    err0 = float(jnp.max(jnp.abs(ravel_pytree(x0)[0] - x_star)))

    class _S:
        n_subiterations, relaxation = 6, 0.5

    dt = 0.01
    for update, init, passes in ((_quasi_newton_update, _quasi_newton_init, 5),
                                 (_aitken_update, _aitken_init, 5)):
        beam_in, acc = x0, init(x0, _S)
        beam_out = h(beam_in)
        for k in range(1, passes + 1):
            beam_in, acc = update(k, beam_in, beam_out, acc, dt, _S.relaxation)
            beam_out = h(beam_in)
        err = float(jnp.max(jnp.abs(ravel_pytree(beam_out)[0] - x_star)))
        if update is _quasi_newton_update:
            assert err < 1e-9 * err0, err / err0
        else:
            assert err > 1e-3 * err0, err / err0
