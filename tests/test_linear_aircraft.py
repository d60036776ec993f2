"""Linearization of the trimmed free-flying aircraft (jaxsharp.linear._coupled in free flight,
jaxsharp.linear._aircraft) and its stability; the ``stability`` and ``flutter`` subcommands.

A small HALE (8 wing elements, 2 tail, 1 fin, 2 fuselage, one chordwise panel, 12 frozen wake
rows; U dt = c) keeps the default run affordable: one compiled trim and one compiled
linearization serve every test here (the rigid aircraft is ``stiffness_factor=1e3``, the same
program), the CLI test included. The finite-difference test runs with the default 1e-4 m
vortex core: the frozen wake's first row follows the trailing edge, so the trailing-edge ring
segments and the wake's first row stay coincident under any perturbation. (With a detached
first row they moved apart inside the core, where the induced velocity of a vortex a distance
eps away grows like eps / rc^2: central differences saw it, the exact derivative at eps = 0,
zero by the on-axis guard of the Biot-Savart kernel, did not, up to 13 % in single columns;
the test then needed a 1e-2 m core.)

Measured on this mesh with the attached first wake row (406 states, strong coupling, U = 30
m/s): flexible short period -2.028 +- 1.528i, phugoid -0.0046 +- 0.294i, Dutch roll
-0.455 +- 1.407i (detached: -2.000 +- 1.474i, -0.0052 +- 0.300i, -0.453 +- 1.391i); 1e3-stiff
short period -5.226 +- 1.679i and Dutch roll -0.528 +- 1.426i, unchanged to 1e-4.
Earlier, on this mesh (UVLM loads before 5cbff0d):
short period -5.26 +- 2.02i (1e3-stiff) and -2.03 +- 1.49i (flexible), rigid Dutch roll
-0.52 +- 1.44i (seed: rigid -4.53 +- 1.67i and -0.41 +- 1.3i, flexible short period
-2.18 +- 1.57i). On the reduced mesh of the stability study (16 wing panels, tail 4, fin 2,
fuselage 5, M = 4, 60 wake rows, 2000 states, UVLM loads of 5cbff0d): rigid phugoid
-0.0128 +- 0.270i, short period -4.13 +- 2.29i, Dutch roll -0.501 +- 1.382i, spiral +0.031
(unstable), unchanged by the attached first wake row; flexible, attached (detached): phugoid
-0.0076 +- 0.288i (-0.0101 +- 0.289i), short period -1.78 +- 1.61i (-2.00 +- 1.77i), Dutch
roll -0.432 +- 1.364i (-0.416 +- 1.267i), spiral -0.053 (-0.051); unstable eigenvalues only
near the Nyquist frequency (`jaxsharp stability hale`).
"""

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import meshio
import numpy as np
import pytest

import jaxsharp.linear as jl
from jaxsharp.cases import HALE_SPEED, hale
from jaxsharp.cli import main
from jaxsharp.coupled import trim
from jaxsharp.linear._coupled import coupled_residual, coupled_state_vector

MESH = {"n_wing": 8, "n_tail": 2, "n_fin": 1, "n_fuselage": 2, "m_chordwise": 1}
M_WAKE = 12
N_NODES = 14  # 9 wing + 2 fuselage + 2 tail + 1 fin; the reference node (root) is not a state


def _aircraft(factor, core_radius=1e-4, check_equilibrium=False):
    model = hale(**MESH, stiffness_factor=factor, core_radius=core_radius)
    sol = trim(model, jnp.asarray(HALE_SPEED))
    return model, jl.linearize_trimmed_aircraft(model, HALE_SPEED, m_wake=M_WAKE,
                                                trim_solution=sol,
                                                check_equilibrium=check_equilibrium)


@pytest.fixture(scope="module")
def flexible():
    return _aircraft(1.0)


@pytest.fixture(scope="module")
def rigid():
    return _aircraft(1e3)


def test_state_names_and_size(flexible):
    model, lin = flexible
    ss = lin.system
    names = ss.states.names
    n_rings = 8 + 2 + 1
    assert ss.n_states == (18 * (N_NODES - 1) + 5 * 3 + 4 + 2 * n_rings + M_WAKE * n_rings)
    for n in ("v_a[0]", "w_a[1]", "v_a_dot[2]", "w_a_dot[0]", "euler[0]", "euler[1]",
              "euler[2]", "q[1,2]", "controls[1]", "gamma_wake.tail[11,1]"):
        assert n in names
    assert "q[0,0]" not in names and not any(n.startswith("quat_ga") for n in names)
    assert ss.outputs.names == ("euler[0]", "euler[1]", "euler[2]", "root_bending_moment",
                                "tip_deflection", "tip_twist", "v_a[0]", "v_a[1]", "v_a[2]",
                                "w_a[0]", "w_a[1]", "w_a[2]")
    assert ss.inputs.names == ("controls[aileron]", "controls[elevator]", "controls[rudder]",
                               "controls[aileron_sym]",
                               "thrust[0]", "thrust[1]")
    # the operating point: pitched by the trimmed AoA, flying forward
    x = ss.states.unravel(ss.x_op)
    np.testing.assert_allclose(x["euler"], [0.0, float(lin.trim.alpha), 0.0], atol=1e-12)
    assert float(x["v_a"][0]) == pytest.approx(-HALE_SPEED * np.cos(float(lin.trim.alpha)))
    # outputs pick the states: pitch rate is w_a[1]
    c = np.asarray(ss.C)
    assert c[ss.outputs.index("w_a[1]"), ss.states.index("w_a[1]")] == 1.0


@pytest.mark.slow  # compiles the nonlinear coupled step with the linearization (~3 min)
def test_trimmed_state_is_an_equilibrium():
    # one nonlinear (strongly coupled) step from the trimmed flexible aircraft (closed far
    # wake, as trim's horseshoe wake) changes it by the Newton tolerance only: measured 1.8e-3
    # (largest entry: accelerations, m/s^2) and 2.4e-7 m^2/s (circulation)
    _, lin = _aircraft(1.0, check_equilibrium=True)
    beam, aero = (float(r) for r in lin.equilibrium_residual)
    print("equilibrium residual", beam, aero)
    assert beam < 1e-2 and aero < 1e-5


def test_jacobians_against_finite_differences(flexible):
    # E = dR/dx+, A = -dR/dx, B = -dR/du against central differences of the residual along
    # random directions per state group (scaled to the group's size), with the default vortex
    # core (module docstring)
    model, lin = flexible
    ss = lin.system
    xs, us = ss.states, ss.inputs
    x0 = coupled_state_vector(model, lin.state)
    res = coupled_residual(model, lin.state, lin.dt, _settings(), jnp.zeros(3))
    rl = jl.make_layout(x0, "r")
    nc = model.n_controls  # the inputs: controls, then thrust (the gust columns dropped)

    def u_tree(u):
        return {"controls": u[:nc], "thrust": u[nc:]}

    rf = jax.jit(lambda xn, x, u: rl.ravel(res(xs.unravel(xn), xs.unravel(x), u_tree(u))))
    xf, uf = ss.x_op, ss.u_op
    rng = np.random.default_rng(1)
    groups = {}
    for i, n in enumerate(xs.names):
        groups.setdefault(n.split("[")[0].split(".")[0], []).append(i)
    h = 1e-6
    for g, idx in groups.items():
        d = np.zeros(xs.size)
        d[idx] = rng.standard_normal(len(idx))
        for mat, which in ((ss.E, 0), (-ss.A, 1)):
            args_p, args_m = [xf, xf, uf], [xf, xf, uf]
            args_p[which] = xf + h * d
            args_m[which] = xf - h * d
            fd = np.asarray(rf(*args_p) - rf(*args_m)) / (2 * h)
            an = np.asarray(mat) @ d
            floor = 1e-9 * max(np.abs(an).max(), np.abs(fd).max(), 1e-12)
            for rows_g, rows in groups.items():  # each residual group on its own scale
                scale = max(np.abs(an[rows]).max(), np.abs(fd[rows]).max(), floor)
                # measured up to 1.2e-6 (circulation columns): round-off of the differences
                assert np.abs(fd[rows] - an[rows]).max() < 1e-5 * scale, (g, rows_g, which)
    for _ in range(3):
        d = rng.standard_normal(us.size)
        fd = np.asarray(rf(xf, xf, uf + h * d) - rf(xf, xf, uf - h * d)) / (2 * h)
        an = -np.asarray(ss.B) @ d
        assert np.abs(fd - an).max() < 1e-5 * np.abs(an).max()


def _settings(n_subiterations=1):
    from jaxsharp.beam import Newmark
    from jaxsharp.coupled import CoupledSettings
    from jaxsharp.uvlm import FrozenWake

    # the linearized step is the strongly coupled one (linearize_trimmed_aircraft's default)
    return CoupledSettings(Newmark(free_flying=True, reference_node=0), wake=FrozenWake(),
                           m_wake=M_WAKE, n_subiterations=n_subiterations)


@pytest.mark.slow  # compiles the nonlinear coupled step (~2 min with the cached fixture)
def test_residual_vanishes_on_the_nonlinear_step(flexible):
    # R(step(x), x, u) = 0 from a perturbed state (pitch rate, roll rate, heave): the residual
    # linearized is the nonlinear march's, Euler angles and free-flight rows included. The
    # step's strong-coupling sub-iterations must be converged first (asserted; measured
    # 7e-18 m after 40 Aitken passes). Before the frozen wake's first row followed the
    # trailing edge they did not converge from this kick (3.5e-5 m after 40 Aitken passes,
    # 3.2e-3 m after 10 IQN-ILS passes): the kicked trailing edge left the frozen row inside
    # the vortex core, where the pass is far from smooth in the displacement.
    # "Vanishes" is measured in the state: the Newton correction E^-1 R(x+, x, u) that would
    # make x+ satisfy the residual. The residual itself is a force on the stiff fuselage, tail
    # and fin rows, where round-off of the step (1e-15 m) times their stiffness leaves 1e-5 N
    # (against 1.06 N without the step); the correction is 2e-15 m.
    from jaxsharp.coupled import coupled_step

    model, lin = flexible
    st = lin.state
    beam = eqx.tree_at(lambda b: (b.w_a, b.v_a), st.beam,
                       (st.beam.w_a + jnp.array([0.001, 0.002, -0.001]),
                        st.beam.v_a + jnp.array([0.0, 0.01, 0.02])))
    s0 = eqx.tree_at(lambda s: s.beam, st, beam)
    thrust = lin.trim.thrust * jnp.ones(model.n_thrust)
    s1, out = eqx.filter_jit(coupled_step)(model, s0, st.controls, thrust, lin.dt,
                                           _settings(40), u_inf_a=jnp.zeros(3))
    assert int(out.newton_result) == 0
    print("fixed-point residual", float(out.coupling_change))
    assert float(out.coupling_change) < 1e-12
    res = coupled_residual(model, st, lin.dt, _settings(), jnp.zeros(3))
    u = {"controls": st.controls, "thrust": thrust}
    x0, x1 = coupled_state_vector(model, s0), coupled_state_vector(model, s1)
    ss = lin.system
    rl = jl.make_layout(x0, "r")
    correction = ss.states.unravel(jnp.asarray(np.linalg.solve(
        np.asarray(ss.E), -np.asarray(rl.ravel(eqx.filter_jit(res)(x1, x0, u))))))
    for key in correction:
        d = jax.tree_util.tree_leaves(correction[key])
        step = jax.tree_util.tree_leaves(jax.tree_util.tree_map(lambda a, b: a - b, x1[key],
                                                                x0[key]))
        size = max((float(jnp.max(jnp.abs(a))) for a in step if a.size), default=0.0)
        worst = max((float(jnp.max(jnp.abs(a))) for a in d if a.size), default=0.0)
        print(key, "correction", worst, "step", size)
        assert worst <= 1e-9 * size + 1e-15, key


def _flight_modes(lin):
    eig = jl.aircraft_stability(lin)
    s = np.asarray(eig.s)
    return eig, s


def test_rigid_aircraft_flight_modes(rigid):
    # a labelled, stable phugoid, short period and Dutch roll (conjugate pairs), the heading
    # mode neutral; the flight-dynamics range |s| < 30 1/s has no unstable oscillation (the
    # spiral is a real root: see the report in the module docstring)
    _, lin = rigid
    eig, s = _flight_modes(lin)
    labels = np.array(eig.labels)
    print(eig.table(40))
    for lab in ("phugoid", "short period", "dutch roll"):
        assert np.sum(labels == lab) == 2, lab
        assert np.all(s[labels == lab].real < 0.0), lab
    sp = s[labels == "short period"][0]
    ph = s[labels == "phugoid"][0]
    assert abs(ph.imag) < abs(sp.imag) and ph.real > sp.real  # slow, lightly damped phugoid
    assert np.sum(labels == "neutral") >= 1  # heading
    slow = (np.abs(s) < 30.0) & (np.abs(s.imag) > 1e-9)
    assert s[slow].real.max() < 1e-6


def test_flexibility_reduces_short_period_damping(flexible, rigid):
    # seed: flexibility roughly halves the real part of the short period (-4.53 -> -2.18)
    s_mode = {}
    for key, (_, lin) in (("flexible", flexible), ("rigid", rigid)):
        eig, s = _flight_modes(lin)
        s_mode[key] = s[np.array(eig.labels) == "short period"]
    print(s_mode)
    assert len(s_mode["flexible"]) == 2
    assert s_mode["flexible"][0].real > s_mode["rigid"][0].real  # less damped when flexible


def test_stability_cli_json(capsys, rigid):
    argv = ["stability", "hale", "--rigid", "--json", "--wake-chords", str(M_WAKE),
            "--no-equilibrium-check"]
    for k, v in MESH.items():
        argv += [f"--{k.replace('_', '-')}", str(v)]
    assert main(argv) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert "linearization" in captured.err
    assert out["n_states"] == rigid[1].system.n_states
    assert {"re", "im", "label"} <= set(out["eigenvalues"][0])
    assert "short period" in out["flight_modes"] and "phugoid" in out["flight_modes"]


def test_stability_cli_vtk_mode_shapes(capsys, tmp_path, flexible):
    # jaxsharp stability --vtk on the flexible fixture's mesh (no --rigid: the compiled trim
    # and linearization are the fixture's): one series per labelled flight mode (the Im s >= 0
    # member) and per low oscillatory elastic mode, each the beam and the lattice over one
    # period about the trimmed shape. Measured: 8 flight modes (phugoid, spiral, dutch roll,
    # short period, roll, lateral, longitudinal, longitudinal real) and 2 elastic ones (of 4
    # asked: |s| <= 60 1/s has no more), 24 frames of 14 beam nodes / 13 lines and 28 lattice
    # points / 11 quads; the largest nodal displacement 9.8-10.4 % of the span (the default
    # amplitude sets it to 10 % to first order; the rigid-body rotation is applied finite)
    from jaxsharp.io import model_meshes

    model, lin = flexible
    out_dir = tmp_path / "modes"
    argv = ["stability", "hale", "--vtk", str(out_dir), "--json", "--wake-chords", str(M_WAKE),
            "--no-equilibrium-check"]
    for k, v in MESH.items():
        argv += [f"--{k.replace('_', '-')}", str(v)]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_states"] == lin.system.n_states
    modes = out["vtk_modes"]
    assert out["vtk_files"] == [m["file"] for m in modes]
    labels = [m["label"] for m in modes]
    assert set(out["flight_modes"]) - {"unresolved"} == set(labels) - {"aeroelastic"}
    assert {"phugoid", "short period", "dutch roll"} <= set(labels)
    assert str(out_dir / "short_period.pvd") in out["vtk_files"]
    assert 1 <= labels.count("aeroelastic") <= 4
    assert str(out_dir / "elastic_01.pvd") in out["vtk_files"]
    assert all(m["im"] >= 0.0 for m in modes)
    # the trimmed shape the frames move about
    q = np.asarray(lin.state.beam.q)
    trimmed = model_meshes(model, q, np.asarray(lin.state.controls))
    span = np.ptp(q[:, :3], axis=0).max()
    for m in modes:
        pvd = Path(m["file"])
        assert pvd.parent == out_dir and pvd.is_file()
        sets = ET.parse(pvd).getroot().find("Collection").findall("DataSet")
        assert [d.get("name") for d in sets] == ["lattice", "beam"] * 24
        meshes = [meshio.read(pvd.parent / d.get("file")) for d in sets]
        lattices, beams = meshes[0::2], meshes[1::2]
        for b in beams:
            assert b.points.shape == (model.beam.n_nodes, 3)
            assert b.cells_dict["line"].shape == (model.beam.n_elements, 2)
        for lat in lattices:
            assert lat.points.shape == trimmed["lattice"].points.shape
            assert lat.cells_dict["quad"].shape == trimmed["lattice"].cells_dict["quad"].shape
        moved = np.stack([b.points for b in beams]) - q[:, :3]
        peak = np.abs(moved).max()
        print(m["label"], pvd.name, f"largest nodal displacement {peak / span:.4f} x span")
        assert 0.09 * span < peak < 0.11 * span  # the default amplitude
        # the shape moves: half a period apart the frames differ by about twice the peak
        assert np.abs(beams[12].points - beams[0].points).max() > 0.5 * peak
        assert np.abs(lattices[12].points - lattices[0].points).max() > 0.05 * peak
    # the rigid-body rotation the frames apply (jaxsharp.io.eigenvector_rigid_motion, from the
    # Euler-angle entries) is the integral of the body rates w_a over the eigenvalue (the
    # step's trapezoidal rule, w dt / 2 (z + 1) / (z - 1)): measured 3e-8 to 1.4e-6 relative
    from jaxsharp.io import eigenvector_rigid_motion

    eig, s = _flight_modes(lin)
    ss = lin.system
    for m in modes:
        i = int(np.argmin(np.abs(s - complex(m["re"], m["im"]))))
        v = np.asarray(eig.vectors[:, i])
        rotation, _ = eigenvector_rigid_motion(ss, v, s[i])
        w = ss.states.unravel(jnp.asarray(v.real))["w_a"] \
            + 1j * ss.states.unravel(jnp.asarray(v.imag))["w_a"]
        z = complex(eig.z[i])
        integral = np.asarray(w) * float(lin.dt) / 2 * (z + 1) / (z - 1)
        scale = max(np.abs(rotation).max(), 1e-300)
        assert np.abs(rotation - integral).max() < 1e-4 * scale, m["label"]


def test_stability_cli_rejects_wings():
    with pytest.raises(SystemExit, match="clamped wing"):
        main(["stability", "patil-wing"])
    with pytest.raises(SystemExit, match="unknown case"):
        main(["stability", "nope"])
    with pytest.raises(SystemExit, match="free-flying"):
        main(["flutter", "hale"])


@pytest.mark.slow  # the default sweep: Patil wing 8 elements, M = 8, 7 speeds (~3-5 min)
def test_flutter_cli_json(capsys):
    # the linear model of tests/test_linear_coupled.py swept 20..44 m/s every 4 m/s: measured
    # flutter 32.26 m/s at 22.94 rad/s, divergence 39.6 m/s with the second-order UVLM loads
    # (5cbff0d; 27.5 m/s at 25.4 rad/s before), references 32.21 m/s, 22.61 rad/s, 37.29 m/s
    assert main(["flutter", "patil-wing", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"flutter_speed_m_s", "flutter_frequency_rad_s", "divergence_speed_m_s"} <= set(out)
    print(out)
    assert 28.0 < out["flutter_speed_m_s"] < 36.0
    assert 20.0 < out["flutter_frequency_rad_s"] < 26.0
    assert out["divergence_speed_m_s"] is None or out["divergence_speed_m_s"] > 36.0
