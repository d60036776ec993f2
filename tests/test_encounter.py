"""Gust encounters of the free aircraft on its linear model (jaxsharp.encounter): the explicit
march against the descriptor model, Galilean invariance of the gust inputs, the vmapped sweep
against the loop, the critical gust length (golden section against a fine sweep, autodiff
slope against central differences), the DARPA gust's limit, the balanced-truncation ROM and the
sharded sweep; the ``gust`` and ``gust-sweep`` subcommands.

The small HALE of tests/test_linear_aircraft.py (8 wing elements, M = 1, 12 frozen wake rows,
U dt = c, 30 m/s): the same compiled linearization (shared through the persistent cache).
Measured on it: critical length 46.1 m on the starboard root bending moment at 0.3 m/s
(seed: 48 m on the full aircraft), peak |dRBM| 54.4 N m.
"""

import json
import os
import subprocess
import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsharp.encounter as en
import jaxsharp.linear as jl
from jaxsharp.cases import HALE_SPEED, hale
from jaxsharp.coupled import trim

MESH = {"n_wing": 8, "n_tail": 2, "n_fin": 1, "n_fuselage": 2, "m_chordwise": 1}
M_WAKE = 12
INTENSITY = 0.01 * HALE_SPEED  # the seed's V_g = 0.01 V
N_STEPS = 200  # 6.7 s: the aircraft through a 200 m gust and the response peaks after it


@pytest.fixture(scope="module")
def aircraft():
    model = hale(**MESH)
    sol = trim(model, jnp.asarray(HALE_SPEED))
    lin = jl.linearize_trimmed_aircraft(model, HALE_SPEED, m_wake=M_WAKE, trim_solution=sol,
                                        check_equilibrium=False, gust=True)
    g = en.gust_model_from_linearization(lin.system, model, lin.state, HALE_SPEED)
    return model, lin, g


def test_sensors_and_operating_point(aircraft):
    model, lin, g = aircraft
    for s in ("root_bending_moment", "root_bending_moment_port", "tip_deflection",
              "tip_deflection_port", "pitch_rate", "vertical_velocity_g", "load_factor",
              "altitude", "internal_loads_b[0,4]"):
        assert s in g.sensors
    assert g.n_states == lin.system.n_states + 1  # the altitude integrator
    y = dict(zip(g.sensors, np.asarray(g.y_op), strict=True))
    # symmetric trim: both wings carry the same root bending moment and tip deflection
    np.testing.assert_allclose(y["root_bending_moment_port"], y["root_bending_moment"],
                               rtol=1e-8)
    np.testing.assert_allclose(y["tip_deflection_port"], y["tip_deflection"], rtol=1e-8)
    assert y["tip_deflection"] > 0.1  # the flexible wing bends up in trim
    # level flight: load factor cos(alpha) (body z), no climb
    np.testing.assert_allclose(y["load_factor"], np.cos(float(lin.trim.alpha)), rtol=1e-9)
    assert abs(y["vertical_velocity_g"]) < 1e-9
    with pytest.raises(ValueError, match="unknown sensor 'rbm'"):
        g.sensor_index("rbm")


def test_explicit_march_equals_descriptor_model(aircraft):
    # the explicit LinearGustModel (E factored once) against DescriptorStateSpace.simulate (LU
    # solve every step) with the gust input sequence of jaxsharp.linear.gust_inputs: the same
    # model, round-off only (measured 1e-12 relative)
    model, lin, g = aircraft
    field = en.one_minus_cosine(g, INTENSITY, 40.0)
    n = 120
    r = en.linear_encounter(g, field, n)
    ss = lin.system
    us = jl.gust_inputs(ss, model, lin.state, field, n)
    ref = ss.simulate(None, us)
    k = ss.outputs.index("tip_deflection")
    tip = np.asarray(ref.x @ ss.C[k])
    err = np.abs(np.asarray(r["tip_deflection"]) - tip).max() / np.abs(tip).max()
    print(f"peak tip deflection {np.abs(tip).max():.4e} m; explicit - descriptor {err:.1e}")
    assert np.abs(tip).max() > 1e-3 and err < 1e-9


def test_uniform_updraft_is_galilean(aircraft):
    # An aircraft moving with a uniformly rising air mass feels nothing: the state with the body
    # velocity changed by the air's velocity (in A) and everything else at trim is a fixed
    # point of the linear step with the uniform gust input. Exact in the model (the gust input
    # and the body velocity enter the lattice's relative air velocity alike); measured 1e-13 of
    # the input's effect. The altitude integrator is the one state that moves (at w).
    model, lin, g = aircraft
    w = 0.5
    x = np.zeros(g.n_states)
    euler = np.asarray(lin.system.states.unravel(lin.system.x_op)["euler"])
    from jaxsharp.rotation import euler_to_dcm

    c_ga = np.asarray(euler_to_dcm(jnp.asarray(euler)))
    dv_a = c_ga.T @ np.array([0.0, 0.0, w])
    for k in range(3):
        x[list(g.states).index(f"v_a[{k}]")] = dv_a[k]
    wind = np.zeros(g.b_gust.shape[1]).reshape(-1, 3)
    wind[:, 2] = w
    kick = np.asarray(g.b_gust) @ wind.reshape(-1)
    nxt = np.asarray(g.a) @ x + kick
    h = list(g.states).index("altitude")
    other = np.arange(g.n_states) != h
    err = np.abs(nxt - x)[other].max() / np.abs(kick).max()
    print(f"uniform updraft: |x+ - x| / |B w| = {err:.1e}; climb {nxt[h] / float(g.dt):.6f} m/s")
    assert err < 1e-9
    np.testing.assert_allclose(nxt[h] / float(g.dt), w, rtol=1e-9)


def test_sweep_equals_loop_and_does_not_recompile(aircraft):
    _, _, g = aircraft
    lengths = jnp.array([20.0, 46.0, 90.0])
    sens = ("root_bending_moment", "tip_deflection", "pitch_rate")
    peaks = en.gust_length_sweep(g, lengths, INTENSITY, N_STEPS, sensors=sens)
    loop = [en.linear_encounter(g, en.one_minus_cosine(g, INTENSITY, float(L)), N_STEPS,
                                sensors=sens) for L in lengths]
    for i in range(3):
        for s in sens:
            np.testing.assert_allclose(peaks[s][i], en.peak(loop[i], s), rtol=1e-12)
    # a new batch of lengths and a new intensity run the same programs
    n_sweep = eqx.debug.get_num_traces(en._sweep._peaks_jit)
    n_march = eqx.debug.get_num_traces(en._response._linear_jit)
    en.gust_length_sweep(g, lengths + 1.0, 2 * INTENSITY, N_STEPS, sensors=sens)
    en.linear_encounter(g, en.one_minus_cosine(g, 0.5, 33.0), N_STEPS, sensors=sens)
    assert eqx.debug.get_num_traces(en._sweep._peaks_jit) == n_sweep
    assert eqx.debug.get_num_traces(en._response._linear_jit) == n_march
    # linear: the downward gust mirrors the upward one
    down = en.linear_encounter(g, en.one_minus_cosine(g, INTENSITY, 46.0, downward=True),
                               N_STEPS, sensors=sens)
    np.testing.assert_allclose(down.y, -loop[1].y, atol=1e-14 * float(jnp.abs(loop[1].y).max()))


def test_critical_gust_length(aircraft):
    # golden section inside the coarse sweep's bracket against a fine (0.25 m) sweep there, and
    # the autodiff slope of the peak against central differences away from the maximum
    _, _, g = aircraft
    crit = en.critical_gust_length(g, INTENSITY, N_STEPS, lengths=jnp.arange(10.0, 201.0, 10.0))
    fine = jnp.arange(float(crit.length) - 5.0, float(crit.length) + 5.0, 0.25)
    pk = en.gust_length_sweep(g, fine, INTENSITY, N_STEPS, sensors=("root_bending_moment",))
    best = float(fine[int(jnp.argmax(pk["root_bending_moment"]))])
    print(f"critical length {float(crit.length):.3f} m (fine sweep {best:.2f} m), peak "
          f"{float(crit.peak):.4f} N m, slope {float(crit.dpeak_dlength):.2e} N m/m, "
          f"{crit.iterations} golden-section steps")
    assert abs(float(crit.length) - best) <= 0.25
    assert float(crit.peak) >= float(pk["root_bending_moment"].max()) - 1e-9
    assert 30.0 < float(crit.length) < 70.0  # seed: 48 m on the full aircraft
    # at the maximum the slope is ~0 against the peak's variation per metre over the bracket
    assert abs(float(crit.dpeak_dlength)) < 1e-3 * float(crit.peak) / 10.0

    gs = g.select(("root_bending_moment",))

    def peak(L):
        return en._sweep._peak_of_length(gs, jnp.asarray(INTENSITY), None, N_STEPS, L)

    L0, h = 25.0, 1e-4
    slope = float(jax.jit(jax.grad(peak))(jnp.asarray(L0)))
    fd = float((peak(L0 + h) - peak(L0 - h)) / (2 * h))
    print(f"d peak / d L at {L0} m: autodiff {slope:.8e}, central differences {fd:.8e}")
    assert abs(slope - fd) < 1e-6 * abs(fd)


def test_darpa_gust(aircraft):
    # DARPA = 1-cos x cos(pi y / b): a very wide one is the 1-cos gust; the span-shaped one
    # (b = the 32 m span) against the uniform one on the root bending moment
    _, _, g = aircraft
    sens = ("root_bending_moment", "tip_deflection")
    one = en.linear_encounter(g, en.one_minus_cosine(g, INTENSITY, 46.0), N_STEPS, sensors=sens)
    wide = en.linear_encounter(g, en.one_minus_cosine(g, INTENSITY, 46.0, darpa_width=1e7),
                               N_STEPS, sensors=sens)
    np.testing.assert_allclose(wide.y, one.y, rtol=1e-8, atol=1e-10)
    darpa = en.linear_encounter(g, en.one_minus_cosine(g, INTENSITY, 46.0, darpa_width=32.0),
                                N_STEPS, sensors=sens)
    r1, rd = float(en.peak(one, sens[0])), float(en.peak(darpa, sens[0]))
    print(f"peak |dRBM| at 46 m: 1-cos {r1:.3f} N m, DARPA (32 m) {rd:.3f} N m")
    assert 0.2 * r1 < rd < r1  # less air pushes on the outer wing: a smaller root moment
    # ... but over the lengths the DARPA gust is the more severe (the seed's finding): its
    # critical length is about twice as long (measured 95.9 m, 61.87 N m against the uniform
    # gust's 46.1 m, 54.36 N m: +14 %; notebook 05 explains why)
    lengths = jnp.arange(10.0, 201.0, 10.0)
    uni = en.gust_length_sweep(g, lengths, INTENSITY, N_STEPS, sensors=sens)[sens[0]]
    dar = en.gust_length_sweep(g, lengths, INTENSITY, N_STEPS, sensors=sens,
                               darpa_width=32.0)[sens[0]]
    i_u, i_d = int(jnp.argmax(uni)), int(jnp.argmax(dar))
    print(f"worst: uniform {float(uni[i_u]):.2f} N m at {float(lengths[i_u]):g} m, DARPA "
          f"{float(dar[i_d]):.2f} N m at {float(lengths[i_d]):g} m")
    assert float(dar[i_d]) > 1.05 * float(uni[i_u]) and float(lengths[i_d]) > 70.0


def test_symmetric_and_lateral_gusts(aircraft):
    # the mirrored aircraft trimmed symmetrically: a vertical gust loads both wing roots alike
    # and rolls nothing; a side gust loads them antisymmetrically and pitches nothing (measured:
    # 1e-9, 2e-13, 4e-11, 4e-15 of the responses' scales)
    _, _, g = aircraft
    v = en.linear_encounter(g, en.one_minus_cosine(g, INTENSITY, 46.0), N_STEPS)
    s = en.linear_encounter(g, en.one_minus_cosine(g, INTENSITY, 46.0, lateral=True), N_STEPS)
    rbm = float(en.peak(v, "root_bending_moment"))
    assert float(jnp.abs(v["root_bending_moment"] - v["root_bending_moment_port"]).max()) \
        < 1e-7 * rbm
    assert float(en.peak(v, "w_a[0]")) < 1e-9 * float(en.peak(v, "pitch_rate"))
    side = float(en.peak(s, "root_bending_moment"))
    print(f"side gust: peak |dRBM| {side:.3f} N m each root, roll rate "
          f"{float(en.peak(s, 'w_a[0]')):.2e} rad/s, yaw rate {float(en.peak(s, 'w_a[2]')):.2e}")
    assert side > 0.01 * rbm
    assert float(jnp.abs(s["root_bending_moment"] + s["root_bending_moment_port"]).max()) \
        < 1e-7 * side
    assert float(en.peak(s, "pitch_rate")) < 1e-9 * float(en.peak(s, "w_a[0]"))


def test_balanced_truncation(aircraft):
    # the ROM's gust response within 1 % of the full model's peak on every main sensor
    # (measured 1.4e-6..2.2e-5, 282 of 408 states, 96 kept exactly), with the unstable,
    # neutral and near-Nyquist part kept exactly
    _, _, g = aircraft
    rom = en.balanced_truncation(g)
    field = en.one_minus_cosine(g, INTENSITY, 46.0)
    sens = ("root_bending_moment", "tip_deflection", "pitch_rate", "altitude", "load_factor")
    full = en.linear_encounter(g, field, N_STEPS, sensors=sens)
    red = en.linear_encounter(rom.model, field, N_STEPS, sensors=sens)
    print(f"ROM: {rom.model.n_states} of {g.n_states} states ({rom.n_unstable} kept exactly), "
          f"error bound {rom.error_bound:.1e}")
    assert rom.model.n_states < g.n_states
    for s in sens:
        err = float(jnp.abs(full[s] - red[s]).max() / en.peak(full, s))
        print(f"  {s}: {err:.2e} of the peak")
        assert err < 1e-2, s


def test_stein_schur_against_scipy():
    # the ROM's Gramian solver (bilinear map + trsyl on the real Schur form) against scipy's
    # solve_discrete_lyapunov on a random stable, non-normal system with complex pairs and a
    # nilpotent (wake-like shift) block, of 96 states so that the recursive blocks (64) split:
    # equal to 1e-9 of the largest entry (both backward stable, a well-conditioned operator)
    import scipy.linalg as sl

    from jaxsharp.encounter._rom import _SteinSchur

    rng = np.random.default_rng(3)
    n = 96
    a = rng.standard_normal((n, n))
    a[8:, 8:] *= 0.9 / np.max(np.abs(np.linalg.eigvals(a[8:, 8:])))
    a[:8, :8] = np.diag(np.ones(7), 1)  # a shift block: eigenvalue 0, Jordan block of 8
    a[:8, 8:] = 0.0  # block triangular: the spectrum is that of the two blocks
    t, z = sl.schur(a, output="real")
    assert np.count_nonzero(np.diag(t, -1)) >= 2  # complex pairs present
    b, c = rng.standard_normal((n, 3)), rng.standard_normal((2, n))
    s = _SteinSchur(t)
    p = s.controllability(z.T @ b)
    q = s.observability(c @ z)
    p_ref = sl.solve_discrete_lyapunov(t, z.T @ b @ b.T @ z)
    q_ref = sl.solve_discrete_lyapunov(t.T, z.T @ c.T @ c @ z)
    assert np.abs(p - p_ref).max() < 1e-9 * np.abs(p_ref).max()
    assert np.abs(q - q_ref).max() < 1e-9 * np.abs(q_ref).max()
    assert np.abs(t @ p @ t.T - p + z.T @ b @ b.T @ z).max() < 1e-11 * np.abs(p).max()


def test_linear_against_nonlinear_march(aircraft):
    # the nonlinear coupled march (strong coupling, prescribed wake) from trim through the
    # critical 1-cos gust at the seed's 0.01 V, the same sensors, against the linear model
    # (frozen wake). Measured: peak dRBM within 3 % and the history within 6 % of the peak;
    # the difference is first order (the linearization's frozen wake against the march's
    # convected one, as for the elevator doublet of notebook 04), not nonlinear. Notebook 05
    # runs the same program (5 s, the same sensors).
    model, lin, g = aircraft
    sens = ("root_bending_moment", "tip_deflection", "pitch_rate", "vertical_velocity_g")
    n = int(round(5.0 / float(g.dt)))
    field = en.one_minus_cosine(g, INTENSITY, 46.0)
    nl = en.nonlinear_encounter(model, lin.trim, HALE_SPEED, field, n, dt=g.dt, m_wake=M_WAKE,
                                sensors=sens)
    li = en.linear_encounter(g, field, n, sensors=sens)
    for s in ("root_bending_moment", "tip_deflection"):
        pl, pn = float(en.peak(li, s)), float(en.peak(nl, s))
        hist = float(jnp.abs(li[s] - nl[s]).max()) / pl
        print(f"{s}: peak linear {pl:.5g}, nonlinear {pn:.5g} ({pn / pl - 1:+.2%}); history "
              f"difference {hist:.2%} of the peak")
        assert abs(pn / pl - 1.0) < 0.06 and hist < 0.15, s


_SHARD_SCRIPT = r"""
import os
os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
os.environ["JAXSHARP_COMPILATION_CACHE"] = "0"
import jax, jax.numpy as jnp, numpy as np
import jaxsharp.encounter as en
from jaxsharp.encounter._model import LinearGustModel
assert jax.device_count() == 2
rng = np.random.default_rng(0)
n, k, m = 12, 4, 1
a = rng.standard_normal((n, n)); a *= 0.9 / np.abs(np.linalg.eigvals(a)).max()
g = LinearGustModel(jnp.asarray(a), jnp.asarray(rng.standard_normal((n, 3 * k))),
                    jnp.zeros((n, m)), jnp.asarray(rng.standard_normal((2, n))),
                    jnp.zeros((2, m)), jnp.asarray(rng.standard_normal((k, 3))),
                    jnp.array([-10.0, 0.0, 0.0]), jnp.asarray(0.0), jnp.asarray(0.1),
                    jnp.zeros(2), jnp.asarray(10.0), ("s0", "s1"), ("u",),
                    tuple(f"x{i}" for i in range(n)))
lengths = jnp.linspace(5.0, 40.0, 7)
one = en.gust_length_sweep(g, lengths, 1.0, 50)
two = en.gust_length_sweep(g, lengths, 1.0, 50, devices="all")
np.testing.assert_allclose(np.asarray(two.max), np.asarray(one.max), rtol=1e-13, atol=1e-15)
np.testing.assert_allclose(np.asarray(two.min), np.asarray(one.min), rtol=1e-13, atol=1e-15)
print("sharded == single", float(np.abs(np.asarray(two.max) - np.asarray(one.max)).max()))
"""


def test_sweep_sharded_over_two_devices_equals_one():
    # two virtual CPU devices (a fresh process: the device count is fixed at start-up), a small
    # random model, 7 lengths padded to 8 and split over the devices
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", _SHARD_SCRIPT], capture_output=True, text=True,
                         env=env, timeout=300)
    print(out.stdout, out.stderr[-2000:])
    assert out.returncode == 0 and "sharded == single" in out.stdout


def test_gust_cli(capsys, aircraft):
    from jaxsharp.cli import main

    mesh = []
    for k, v in MESH.items():
        mesh += [f"--{k.replace('_', '-')}", str(v)]
    assert main(["gust", "hale", "--length", "46", "--intensity", str(INTENSITY),
                 "--duration", "6.6", "--wake-chords", str(M_WAKE), "--json", *mesh]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    _, _, g = aircraft
    ref = en.linear_encounter(g, en.one_minus_cosine(g, INTENSITY, 46.0), 198)
    np.testing.assert_allclose(out["peak_rbm_variation_n_m"],
                               float(en.peak(ref, "root_bending_moment")), rtol=1e-9)
    assert {"peak_tip_deflection_variation_m", "peak_pitch_rate_deg_s",
            "peak_load_factor_variation"} <= set(out)
    assert main(["gust-sweep", "hale", "--lengths", "20:60:20", "--intensity",
                 str(INTENSITY), "--duration", "6.6", "--wake-chords", str(M_WAKE), "--json",
                 *mesh]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(out["lengths_m"]) == 3 and 20.0 <= out["critical_length_m"] <= 60.0
    # the closed loop: root bending moment -> symmetric ailerons at 2.4e-3 rad/(N m), about
    # half the gain that destabilises the loop (tests/test_control_gla.py): ~74 % less
    assert main(["gust", "hale", "--length", "46", "--intensity", str(INTENSITY),
                 "--duration", "6.6", "--wake-chords", str(M_WAKE), "--kp=-2.4e-3", "--json",
                 *mesh]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    print("closed loop", out["reduction_percent"], out["max_actuator_deg"])
    assert 60.0 < out["reduction_percent"] < 90.0 and out["max_actuator_deg"] < 10.0
    # the tuned gain: a stabilising law within the limits that cuts the design load
    assert main(["tune", "hale", "--lengths", "20:80:30", "--iterations", "20", "--duration",
                 "6.6", "--wake-chords", str(M_WAKE), "--json", *mesh]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    print("tuned", out["gains"], out["design_reduction_percent"], out["max_aileron_deg"],
          out["new_unstable_eigenvalues"])
    assert out["gains"]["kp"] < 0.0 and out["design_reduction_percent"] > 30.0
    assert out["max_aileron_deg"] <= 10.0 and out["new_unstable_eigenvalues"] == 0
    assert len(out["history"]["loss"]) == 21


# (peak, history) tolerances of the nonlinear thermal fly-through against the linear model, as
# fractions of the linear peak; measured (benchmarks/gust_nonlinear.py): altitude -0.31 % and
# 0.70 %, pitch -4.0 % and 4.1 %, root bending moment +0.62 % and 1.3 %
THERMAL_TOLERANCES = {"altitude": (0.02, 0.03), "pitch": (0.1, 0.1),
                      "root_bending_moment": (0.03, 0.05)}


@pytest.mark.slow
def test_nonlinear_thermal_fly_through(aircraft):
    # Allen's thermal (w* 1.5 m/s, mixing layer 1500 m, the aircraft 600 m above the ground, the
    # axis on the flight path 150 m ahead), 12 s: the nonlinear march meets the field where the
    # aircraft is (its lattice in G follows the integrated flight path), the linear model along
    # the reference path. Altitude, pitch and root bending moment histories against each other.
    from jaxsharp.gust import AllenThermal

    model, lin, g = aircraft
    d = np.asarray(g.velocity_g) / np.linalg.norm(np.asarray(g.velocity_g))
    th = AllenThermal(1.5, 1500.0, centre_g=150.0 * d + np.array([0.0, 0.0, -600.0]))
    n = int(round(12.0 / float(g.dt)))
    sens = ("altitude", "pitch", "root_bending_moment")
    nl = en.nonlinear_encounter(model, lin.trim, HALE_SPEED, th, n, dt=g.dt, m_wake=M_WAKE,
                                sensors=sens)
    li = en.linear_encounter(g, th, n, sensors=sens)
    for s, (peak_tol, hist_tol) in THERMAL_TOLERANCES.items():
        pl, pn = float(en.peak(li, s)), float(en.peak(nl, s))
        hist = float(jnp.abs(li[s] - nl[s]).max()) / pl
        print(f"{s}: peak linear {pl:.5g}, nonlinear {pn:.5g} ({pn / pl - 1:+.2%}); history "
              f"difference {hist:.2%} of the peak")
        assert abs(pn / pl - 1.0) < peak_tol and hist < hist_tol, s
    # the aircraft climbs in the thermal (measured: 5.99 m in both after 12 s)
    assert float(li["altitude"][-1]) > 3.0 and float(nl["altitude"][-1]) > 3.0
