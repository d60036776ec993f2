"""Structural design (issue 13): the box-spar sizing law against closed forms and a direct
integration of the walls, the design -> model map (baseline == the hale case, no recompile for a
new design), input validation, and every response's gradient against central differences.

Default tests use the small aircraft mesh the other tests use (``hale(n_wing=8, n_tail=2,
n_fin=1, n_fuselage=2, m_chordwise=1)``) and a 4-element clamped wing; the flutter and the
free-aircraft derivatives (jvp of the jacfwd linearization: minutes of compile) are slow.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsharp.beam import section_mass, section_stiffness
from jaxsharp.cases import HALE_SPEED, hale
from jaxsharp.design import (
    HALE_BASELINE_SKIN_M,
    HALE_BASELINE_WEB_M,
    BoxSpar,
    SparDesign,
    apply_design,
    box_section,
    clamped_hale_wing,
    divergence_speed,
    hale_baseline_design,
    hale_spar,
    thickness,
    trim_response,
    wing_elements,
    wing_structural_mass,
)

SMALL = dict(n_wing=8, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=1)


@pytest.fixture(scope="module")
def aircraft():
    return hale(**SMALL)


@pytest.fixture(scope="module")
def spar():
    return hale_spar()


def _walls(spar, t_s, t_w, n=2000):
    """Direct midpoint integration of the four walls' area, second moments (about the centroid)
    and the Bredt-Batho J from the wall list (an independent check of box_section)."""
    b, h = float(spar.width_m), float(spar.height_m)
    u = (np.arange(n) + 0.5) / n
    pts, dA, ds_t = [], [], 0.0
    for y0, z0, y1, z1, t in ((-b / 2, h / 2, b / 2, h / 2, t_s), (-b / 2, -h / 2, b / 2, -h / 2,
                                                                   t_s),
                              (-b / 2, -h / 2, -b / 2, h / 2, t_w), (b / 2, -h / 2, b / 2, h / 2,
                                                                     t_w)):
        length = np.hypot(y1 - y0, z1 - z0)
        pts.append(np.stack([y0 + u * (y1 - y0), z0 + u * (z1 - z0)], 1))
        dA.append(np.full(n, t * length / n))
        ds_t += length / t
    p, a = np.concatenate(pts), np.concatenate(dA)
    return a.sum(), np.sum(a * p[:, 1] ** 2), np.sum(a * p[:, 0] ** 2), 4 * (b * h) ** 2 / ds_t


def test_box_section_against_wall_integration(spar):
    t_s, t_w = 1.1e-3, 0.6e-3
    sec = box_section(spar, t_s, t_w)
    area, i_flap, i_edge, j = _walls(spar, t_s, t_w)
    e, g, rho = (float(x) for x in (spar.youngs_modulus, spar.shear_modulus, spar.density))
    # thin-walled: the skins' own I ~ b t^3 / 12 is dropped (1e-4 relative here) and the
    # midpoint rule integrates the webs' z^2 to 1/n^2
    np.testing.assert_allclose(float(sec.ea), e * area, rtol=1e-12)
    np.testing.assert_allclose(float(sec.ei_flap), e * i_flap, rtol=1e-6)
    np.testing.assert_allclose(float(sec.ei_edge - spar.edge_stiffness_extra), e * i_edge,
                               rtol=1e-6)
    np.testing.assert_allclose(float(sec.gj), g * j, rtol=1e-12)
    np.testing.assert_allclose(float(sec.structural_mass), rho * area, rtol=1e-12)
    np.testing.assert_allclose(float(sec.mass_per_length - sec.structural_mass),
                               float(spar.nonstructural_mass), rtol=1e-12)
    i = np.asarray(sec.inertia_cg_b)
    np.testing.assert_allclose(i[0], i[1] + i[2], rtol=1e-12)  # I_xx = I_yy + I_zz
    np.testing.assert_allclose(i[1] - float(spar.nonstructural_inertia[0]), rho * i_flap,
                               rtol=1e-6)


def test_square_tube_closed_forms():
    """A square tube of side a, wall t: J = a^3 t (Bredt-Batho), I = 2 a^3 t / 3."""
    a, t = 0.2, 1e-3
    sp = BoxSpar(youngs_modulus=1.0, shear_modulus=1.0, density=1.0, chord=1.0,
                 width_fraction=a, height_fraction=a)
    s = box_section(sp, t, t)
    np.testing.assert_allclose(float(s.gj), a**3 * t, rtol=1e-14)
    np.testing.assert_allclose(float(s.ei_flap), 2 * a**3 * t / 3, rtol=1e-14)
    np.testing.assert_allclose(float(s.ei_edge), 2 * a**3 * t / 3, rtol=1e-14)
    np.testing.assert_allclose(float(s.ea), 4 * a * t, rtol=1e-14)


def test_baseline_reproduces_the_hale_wing(aircraft, spar):
    """The uniform baseline gives the hale wing's GJ, EI_flap, EI_edge, mass and inertias
    exactly; EA and GA are the box's (1.75e7, 3.05e6, 3.67e6 N vs the case's 1e7 N)."""
    sec = box_section(spar, HALE_BASELINE_SKIN_M, HALE_BASELINE_WEB_M)
    k_hale = np.asarray(section_stiffness(1e7, 1e7, 1e7, 2e4, 4e4, 8e6))
    np.testing.assert_allclose(np.diag(np.asarray(sec.stiffness_matrix()))[3:],
                               np.diag(k_hale)[3:], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(sec.mass_matrix()),
                               np.asarray(section_mass(0.75, (0.1, 0.05, 0.05))), atol=1e-15)
    assert 0.5 < float(sec.structural_mass) / 0.75 < 0.8  # the box is most of the wing mass
    model = apply_design(aircraft, hale_baseline_design(2), spar)
    n_w = SMALL["n_wing"]
    np.testing.assert_array_equal(np.asarray(model.beam.stiffness[n_w:]),
                                  np.asarray(aircraft.beam.stiffness[n_w:]))
    np.testing.assert_allclose(np.asarray(model.beam.stiffness[:n_w, 3:, 3:]),
                               np.asarray(aircraft.beam.stiffness[:n_w, 3:, 3:]), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(model.beam.mass), np.asarray(aircraft.beam.mass),
                               atol=1e-15)
    # whole wing: 32 m of 0.542 kg/m
    np.testing.assert_allclose(float(wing_structural_mass(aircraft, hale_baseline_design(),
                                                          spar)),
                               32.0 * float(sec.structural_mass), rtol=1e-12)


def test_wing_elements_and_laws(aircraft, spar):
    w = wing_elements(aircraft)
    assert w.indices == tuple(range(SMALL["n_wing"])) and w.n_semi == 4
    np.testing.assert_allclose(sorted(set(w.eta)), [0.125, 0.375, 0.625, 0.875])
    wing = clamped_hale_wing(n_elements=4, m_chordwise=1)
    assert wing_elements(wing).eta == (0.125, 0.375, 0.625, 0.875)
    # log-linear taper: t(eta) = t_root * (t_tip / t_root) ** eta
    d = SparDesign(jnp.log(jnp.array([2e-3, 0.25])), jnp.log(jnp.array([1e-3, 1.0])))
    t_s, t_w = thickness(d, w)
    np.testing.assert_allclose(np.asarray(t_s), 2e-3 * 0.25 ** np.asarray(w.eta), rtol=1e-14)
    np.testing.assert_allclose(np.asarray(t_w), 1e-3 * np.ones(8), rtol=1e-14)
    # per element: semi-span element k on both sides
    pe = SparDesign(jnp.log(jnp.array([4.0, 3.0, 2.0, 1.0]) * 1e-3), jnp.log(jnp.ones(4) * 1e-3),
                    per_element=True)
    np.testing.assert_allclose(np.asarray(thickness(pe, w)[0]) * 1e3, [4, 3, 2, 1, 4, 3, 2, 1])
    # a thinner tip is lighter; the stiffness follows the thickness element by element
    m = apply_design(aircraft, pe, spar)
    gj = np.asarray(m.beam.stiffness[:4, 3, 3])
    assert np.all(np.diff(gj) < 0)
    assert float(wing_structural_mass(aircraft, pe, spar)) < float(
        wing_structural_mass(aircraft, SparDesign.uniform(4e-3, 1e-3, per_element=True,
                                                          n_coefficients=4), spar))


@pytest.mark.parametrize("make, match", [
    (lambda: SparDesign.uniform(0.0, 1e-3), "t_skin.*> 0"),
    (lambda: SparDesign.uniform(1e-3, -1e-3), "t_web.*> 0"),
    (lambda: SparDesign(jnp.zeros(2), jnp.zeros(3)), "same shape"),
    (lambda: SparDesign(jnp.zeros((2, 2)), jnp.zeros((2, 2))), r"shape \(k,\)"),
    (lambda: SparDesign(jnp.array([jnp.nan]), jnp.zeros(1)), "finite"),
    (lambda: hale_spar(chord=0.0), "chord.*> 0"),
    (lambda: hale_spar(width_fraction=1.5), r"width_fraction.*\(0, 1\]"),
    (lambda: hale_spar(youngs_modulus=-1.0), "youngs_modulus.*> 0"),
    (lambda: hale_spar(nonstructural_mass=-0.1), "nonstructural_mass.*>= 0"),
    (lambda: hale_spar(nonstructural_inertia=(0.1,)), r"nonstructural_inertia.*\(2,\)"),
    (lambda: box_section(hale_spar(), jnp.array([1e-3, 0.0]), 1e-3), "t_skin.*> 0"),
    (lambda: hale_baseline_design().from_vector(jnp.zeros(3)), r"shape \(4,\)"),
])
def test_invalid_inputs_raise(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_apply_design_validates(aircraft, spar):
    with pytest.raises(ValueError, match="per-element design needs 4"):
        apply_design(aircraft, SparDesign.uniform(1e-3, 1e-3, n_coefficients=3,
                                                  per_element=True), spar)
    with pytest.raises(ValueError, match="no lifting surface named 'spar'"):
        apply_design(aircraft, hale_baseline_design(), spar, surface="spar")
    with pytest.raises(ValueError, match="must be a BoxSpar"):
        apply_design(aircraft, hale_baseline_design(), None)


def test_mass_gradient_and_no_recompile(aircraft, spar):
    """Mass gradient by reverse mode vs central differences; a jitted design map traces once
    for any design and any spar (every float a traced leaf)."""
    d0 = hale_baseline_design(3)

    @eqx.filter_jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def mass_and_model(x, sp):
        d = d0.from_vector(x)
        return wing_structural_mass(aircraft, d, sp), apply_design(aircraft, d, sp).beam.mass

    x0 = d0.to_vector() + jnp.array([0.0, -0.3, 0.1, 0.0, 0.2, -0.1])
    f = lambda x: mass_and_model(x, spar)[0]  # noqa: E731
    g = jax.grad(f)(x0)
    h = 1e-6
    fd = np.array([(f(x0 + h * e) - f(x0 - h * e)) / (2 * h) for e in np.eye(6)])
    np.testing.assert_allclose(np.asarray(g), fd, rtol=1e-8)
    mass_and_model(x0 + 0.5, spar)
    mass_and_model(x0, hale_spar(density=1600.0, chord=1.2))


@pytest.fixture(scope="module")
def trimmed(aircraft, spar):
    return trim_response(aircraft, hale_baseline_design(2), spar, HALE_SPEED)


def test_baseline_trim_matches_the_hale_case(aircraft, trimmed):
    """The baseline's only difference from the case is the box's EA and GA (module docstring of
    jaxsharp.design._section): the trim agrees to 1e-3 (measured: tip 3.2077 vs 3.2073 m,
    alpha to 6e-6 relative)."""
    from jaxsharp.coupled import trim, wing_summary

    sol = trim(aircraft, HALE_SPEED)
    w = wing_summary(aircraft, sol)
    np.testing.assert_allclose(float(trimmed.tip_deflection), float(w.tip_deflection),
                               rtol=1e-3)
    np.testing.assert_allclose(float(trimmed.alpha), float(sol.alpha), rtol=1e-4)
    assert bool(trimmed.converged)


def test_trim_response_gradient_matches_fd(aircraft, spar, trimmed):
    """d(alpha, elevator, thrust, tip deflection) / d(design vector) by the implicit function
    theorem (jax.jacfwd through the trim) against central differences (step 1e-4 in ln t:
    truncation ~1e-9; the trim converges to ~1e-10 of the responses)."""
    from jaxsharp.coupled._static import _trim_jit

    d0 = hale_baseline_design(2)
    x0 = d0.to_vector()

    def f(x):
        r = trim_response(aircraft, d0.from_vector(x), spar, HALE_SPEED)
        return jnp.stack([r.alpha, r.elevator, r.thrust, r.tip_deflection])

    n = eqx.debug.get_num_traces(_trim_jit)
    jac = np.asarray(jax.jacfwd(f)(x0))
    h = 1e-4
    fd = np.stack([(np.asarray(f(x0 + h * e)) - np.asarray(f(x0 - h * e))) / (2 * h)
                   for e in np.eye(4)], 1)
    # a new design ran the baseline's compiled trim (the jacfwd traces its own jvp once)
    assert eqx.debug.get_num_traces(_trim_jit) <= n + 1
    scale = np.max(np.abs(fd), axis=1, keepdims=True)
    err = np.max(np.abs(jac - fd) / scale)
    print(f"trim jacobian vs central differences: max relative error {err:.2e}")
    assert err < 1e-6
    # thinner walls: a more flexible wing deflects more (the skin at the root most)
    assert np.all(jac[3] < 0) and np.argmin(jac[3]) == 0


def test_divergence_speed_and_gradient(spar):
    """The differentiable divergence speed equals jaxsharp.coupled.static_divergence_speed and
    its gradient (eigenvalue perturbation, jax.grad) matches central differences."""
    from jaxsharp.coupled import static_divergence_speed

    wing = clamped_hale_wing(n_elements=4, m_chordwise=1)
    d0 = hale_baseline_design(2)
    x0 = d0.to_vector()

    def f(x):
        return divergence_speed(apply_design(wing, d0.from_vector(x), spar))

    v0 = float(f(x0))
    np.testing.assert_allclose(v0, static_divergence_speed(apply_design(wing, d0, spar)),
                               rtol=1e-10)
    np.testing.assert_allclose(v0, static_divergence_speed(wing), rtol=1e-3)  # EA, GA only
    g = np.asarray(jax.grad(f)(x0))
    h = 1e-4
    fd = np.array([(float(f(x0 + h * e)) - float(f(x0 - h * e))) / (2 * h) for e in np.eye(4)])
    err = np.max(np.abs(g - fd)) / np.max(np.abs(fd))
    print(f"divergence {v0:.4f} m/s; gradient vs central differences {err:.2e}")
    assert err < 1e-6
    # torsion sets divergence: the webs (GJ) matter, the web at the root most
    assert g[2] > 0 and g[0] > 0


def _check_feasible_optimum(res, tip_max):
    assert res.success, res.message
    assert res.wing_mass_kg < res.baseline_wing_mass_kg
    assert all(v >= -1e-6 for v in res.constraints.values()), res.constraints
    assert res.responses["tip_deflection_m"] <= tip_max * (1 + 1e-6)
    assert res.n_iterations >= 1 and len(res.history) == res.n_evaluations
    t = np.concatenate([res.thickness_skin_m, res.thickness_web_m])
    assert np.all(t >= 3e-4 * (1 - 1e-9)) and np.all(t <= 5e-3 * (1 + 1e-9))


def test_optimize_divergence_and_deflection(aircraft, spar):
    """The study without flutter (the programs of the tests above: no new compile but the
    gradients'): the mass drops, every constraint holds, the deflection bound is active, and a
    uniformly thinner wing (1 % off every wall) would violate it (a constrained minimum, not an
    iteration cap)."""
    from jaxsharp.design import optimize

    wing = clamped_hale_wing(n_elements=4, m_chordwise=1)
    d0 = hale_baseline_design(2)
    res = optimize(aircraft, wing, spar, d0, u_inf=HALE_SPEED, flutter=False,
                   tip_deflection_max=4.0, min_gauge_m=3e-4)
    print(f"no-flutter study: {res.baseline_wing_mass_kg:.3f} -> {res.wing_mass_kg:.3f} kg, "
          f"{res.n_iterations} iterations, active {res.active}, {res.wall_s:.0f} s")
    _check_feasible_optimum(res, 4.0)
    assert "tip_deflection" in res.active
    thinner = res.design.from_vector(res.design.to_vector().at[0].add(-0.01)
                                     .at[2].add(-0.01))
    tip = float(trim_response(aircraft, thinner, spar, HALE_SPEED).tip_deflection)
    assert tip > 4.0
    # the recorded baseline is the start
    np.testing.assert_allclose(res.baseline_responses["tip_deflection_m"],
                               res.history[0]["tip_deflection_m"], rtol=1e-12)


def test_cli_design_json(capsys):
    """``jaxsharp design hale --no-flutter --no-check --json`` on the small mesh prints one JSON
    object with the optimum. ``--wing-chordwise 1``: the clamped wing of the tests above (the
    CLI's default is 4 panels), so the divergence programs are theirs, not compiled again."""
    import json

    from jaxsharp.cli import main

    assert main(["design", "hale", "--no-flutter", "--no-check", "--iterations", "3",
                 "--wing-chordwise", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["case"] == "hale" and out["n_iterations"] <= 3
    assert out["wing_mass_kg"] < out["baseline_wing_mass_kg"]
    assert out["responses"]["flutter_speed_m_s"] is None
    assert len(out["thickness_skin_mm"]) == 4 and out["check"] is None


# ------------------------------------------------------------------------------------------------
# slow: flutter and the free aircraft's linear model (jvp of the jacfwd linearization)
# ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def flutter_wing():
    """The smallest clamped hale wing that flutters here: 4 elements, M = 4, 8-chord wake (one
    chordwise panel, M = 1, finds no flutter crossing between 30 and 70 m/s)."""
    from jaxsharp.design import ClampedWingFlutter

    return ClampedWingFlutter(clamped_hale_wing(n_elements=4, m_chordwise=4), wake_chords=8.0)


@pytest.mark.slow  # the jvp of the linearization compiles for ~5-10 min on the loaded 2 cores
def test_flutter_speed_gradient_matches_fd(flutter_wing, spar):
    """d V_f / d(design) by the implicit function theorem (one jax.jvp per variable) against
    central differences of the flutter speed (Newton to 1e-12; step 1e-4 in ln t)."""
    d0 = hale_baseline_design(2)
    x0 = d0.to_vector()
    _, fr = flutter_wing.sweep(d0, spar, jnp.linspace(30.0, 70.0, 9))
    guess = (float(fr.flutter_speed_m_s), 1j * float(fr.flutter_frequency_rad_s))

    def vf(x):
        return flutter_wing(d0.from_vector(x), spar, guess[0], guess[1]).speed_m_s

    v0 = float(vf(x0))
    g = np.array([float(jax.jvp(vf, (x0,), (e,))[1]) for e in jnp.eye(4)])
    h = 1e-4
    fd = np.array([(float(vf(x0 + h * e)) - float(vf(x0 - h * e))) / (2 * h) for e in np.eye(4)])
    err = np.max(np.abs(g - fd)) / np.max(np.abs(fd))
    print(f"flutter {v0:.4f} m/s; dV_f/dx {g}; central differences {fd}; error {err:.2e}")
    assert 35.0 < v0 < 55.0
    assert err < 1e-5
    assert g[2] > 0  # thicker webs (GJ) delay flutter


@pytest.mark.slow  # compiles the flutter programs (or finds them in the persistent cache)
def test_optimize_with_flutter(aircraft, spar):
    """The design study of issue 13: flutter and divergence of the clamped wing >= 1.15 U,
    trimmed tip deflection <= 4 m, walls 0.3-5 mm; checked by a re-trim on 16 wing elements."""
    from jaxsharp.design import optimize

    wing = clamped_hale_wing(n_elements=4, m_chordwise=4)
    res = optimize(aircraft, wing, spar, hale_baseline_design(2), u_inf=HALE_SPEED,
                   tip_deflection_max=4.0, min_gauge_m=3e-4,
                   sweep_speeds=np.linspace(24.0, 72.0, 9),
                   check_mesh=dict(n_wing=16, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=2))
    print(res.as_dict())
    _check_feasible_optimum(res, 4.0)
    assert res.responses["flutter_speed_m_s"] >= 1.15 * HALE_SPEED * (1 - 1e-6)
    # the finer mesh's tip deflection is within 10 % of the optimiser's small mesh (the small
    # mesh's baseline deflects 3.21 m, the default hale mesh 3.09 m: 4 %)
    assert abs(res.check["tip_deflection_m"] / res.responses["tip_deflection_m"] - 1) < 0.10


@pytest.mark.slow  # the jvp of the aircraft linearization: many minutes of compile
def test_least_damped_eigenvalue_gradient_matches_fd(aircraft, spar):
    """Re s of the free aircraft's least-damped resolved eigenvalue: d/d(design) by the trim's
    implicit function theorem, a jvp of the jacfwd linearization and eigenvalue perturbation,
    against central differences."""
    from jaxsharp.design import aircraft_least_damped

    d0 = hale_baseline_design(2)
    x0 = d0.to_vector()

    def re_s(x):
        return jnp.real(aircraft_least_damped(aircraft, d0.from_vector(x), spar, HALE_SPEED,
                                              m_wake=8))

    s0 = float(re_s(x0))
    g = np.array([float(jax.jvp(re_s, (x0,), (e,))[1]) for e in jnp.eye(4)])
    h = 1e-4
    fd = np.array([(float(re_s(x0 + h * e)) - float(re_s(x0 - h * e))) / (2 * h)
                   for e in np.eye(4)])
    err = np.max(np.abs(g - fd)) / np.max(np.abs(fd))
    print(f"least-damped Re s {s0:.5f} 1/s; gradient {g}; FD {fd}; error {err:.2e}")
    assert err < 1e-4


@pytest.mark.slow  # the jvp of the aircraft linearization with gust inputs and the march
def test_peak_gust_rbm_gradient_matches_fd(aircraft, spar):
    """Peak root bending moment deviation in a 1-cos gust at 0.01 U of a fixed length near the
    critical one: gradient (trim IFT, jvp of the linearization, linear march) vs central
    differences."""
    from jaxsharp.design import peak_gust_rbm

    d0 = hale_baseline_design(2)
    x0 = d0.to_vector()

    def pk(x):
        return peak_gust_rbm(aircraft, d0.from_vector(x), spar, HALE_SPEED,
                             intensity=0.01 * HALE_SPEED, n_steps=120, m_wake=8,
                             length=46.0).peak

    p0 = float(pk(x0))
    g = np.array([float(jax.jvp(pk, (x0,), (e,))[1]) for e in jnp.eye(4)])
    h = 1e-4
    fd = np.array([(float(pk(x0 + h * e)) - float(pk(x0 - h * e))) / (2 * h)
                   for e in np.eye(4)])
    err = np.max(np.abs(g - fd)) / np.max(np.abs(fd))
    print(f"peak gust RBM {p0:.4f} N m; gradient {g}; FD {fd}; error {err:.2e}")
    assert err < 1e-4


@pytest.mark.parametrize("argv, fragment", [
    ("--joint", "--joint: the joint structure + gust-load-alleviation design needs --gust-bound"),
    ("--gust-bound 0", "--gust-bound"),
    ("--gust-bound 40 --gust-intensity 5", "--gust-intensity: must be at most 3 m/s"),
    ("--gust-bound 40 --joint --sigma-max 0.1", "--sigma-max"),
    ("--gust-bound 40 --joint --aileron-limit-deg 45", "--aileron-limit-deg: at most 30"),
    ("--gust-bound 40 --steps-per-panel 0", "--steps-per-panel"),
])
def test_cli_design_gust_arguments_refused(argv, fragment, monkeypatch, capsys):
    """Bad gust / joint-design arguments: one line naming the argument, exit 2, nothing run."""
    from jaxsharp import cli

    def refuse(*_, **__):
        raise AssertionError("the design study ran")

    monkeypatch.setattr(cli, "design_result", refuse)
    with pytest.raises(SystemExit) as exc:
        cli.main(["design", "hale", *argv.split()])
    assert exc.value.code == 2
    line = capsys.readouterr().err.strip()
    assert "\n" not in line and fragment in line, line


def test_cli_design_steps_per_panel_reach_the_gust_model(monkeypatch):
    """--steps-per-panel (default 2) reaches design_result, whose GustConstraint steps that many
    times per panel with the wake kept 8 panel chords long."""
    from jaxsharp import cli

    seen = []
    monkeypatch.setattr(cli, "design_result", lambda *a, **k: seen.append(k) or {})
    monkeypatch.setattr(cli, "_emit", lambda *a, **k: None)
    for argv, n in (([], 2), (["--steps-per-panel", "3"], 3)):
        assert cli.main(["design", "hale", "--gust-bound", "40", *argv]) == 0
        assert seen[-1]["steps_per_panel"] == n
        g = cli.design_gust_constraint(40.0, None, seen[-1]["steps_per_panel"])
        assert (g.steps_per_panel, g.m_wake, g.bound_n_m) == (n, 8 * n, 40.0)


def test_gust_settings_validate():
    from jaxsharp.design import GLADesign, GustConstraint

    for make, match in ((lambda: GustConstraint(-1.0), "bound_n_m"),
                        (lambda: GustConstraint(40.0, lengths=(0.0, 10.0)), "lengths"),
                        (lambda: GustConstraint(40.0, intensity=0.0), "intensity"),
                        (lambda: GLADesign(params=("Kd",)), "params"),
                        (lambda: GLADesign(sigma_max=0.0), "sigma_max")):
        with pytest.raises(ValueError, match=match):
            make()


# ------------------------------------------------------------------------------------------------
# slow: the gust constraint and the joint structure + gust-load-alleviation design
# ------------------------------------------------------------------------------------------------


@pytest.mark.slow  # re-trims and re-linearizes the small aircraft ~90 times: minutes
def test_gust_constraints_gradient_matches_fd(aircraft, spar):
    """The gust constraints (open loop, and closed by a P law from the root bending moment to
    aileron_sym: gust, aileron and eigenvalue-line constraints) at a tapered design. The
    structure's derivative (module jaxsharp.design._gust): the linearization differenced along
    the design direction and the trim's exact tangent, Richardson-extrapolated from steps
    1e-2 and 5e-3 (O(h^4)), then jax forward mode through the measures; the gain's by
    jax.jacfwd. Checked against the chain (re-trim, re-linearize, march):

    - gust and aileron rows: fourth-order central differences (5 points) at h = 2e-2. Step
      study (scratch runs, the same calls): along the line a central difference is 1.6e-2 /
      4.0e-3 off at h = 1e-2 / 5e-3 (the h^2 law), the extrapolation 1.0e-4 / 5.7e-6 from
      steps (2e-2, 1e-2) / (1e-2, 5e-3) (17.5x: the h^4 law), and a third level (2e-2, 1e-2,
      5e-3) moves it by 1.1e-6; the old split (held-trim jvp + one central difference at 1e-3)
      was 2e-4 off. The chain's fourth-order differences agree among h = 5e-3, 1e-2, 2e-2 and
      4e-2 to 2.5e-6..5.8e-6: the constraints carry ~1e-8 of round-off (measured below: the
      scatter of 9 values 1e-7 apart about their line, 8.7e-9 closed loop, 1.7e-8 open), so
      no difference of the chain resolves 1e-6 relative. Measured: 5.7e-6 (open loop), 5.1e-6
      / 4.7e-6 (gust / aileron, closed loop), each row against its largest entry; the central
      differences at h = 1e-3, 1.5e-5 / 1.4e-5 / 1.3e-5. Asserted 2e-5.
    - the eigenvalue-line row (KS of Re s of the resolved non-neutral closed-loop
      eigenvalues): the phugoid (-0.0054 +- 0.273i 1/s, eigenvalue condition number 61) sets
      it, the wing's under-resolved in-plane mode (-0.0093 + 24.6i 1/s here, condition number
      800) is 0.004 1/s below and rises 0.65 1/s per unit of the root web's ln t, so it takes
      over at -5e-3 in that variable: chain differences with steps >= 5e-3 straddle the KS's
      switch (measured: 0.97 at 5e-3, 67 at 1e-2 against 0.544), and smaller steps meet the
      eigenvalues' round-off (the row scatters by 1.6e-6, Re s by 3e-9 1/s), so that row's
      central differences (h = 1e-3) are good to ~1e-3: measured 4.9e-4, asserted 5e-3. Its
      exact check instead: the row's derivative along each tangent against first-order
      eigenvalue perturbation with LAPACK's left and right eigenvectors (dz = w^H dA v / w^H v,
      the KS's softmax weights): measured 5.5e-10, asserted 1e-7.
    - the march's forward mode against its reverse mode (jax.grad of the open-loop row dotted
      with the tangents): 1.2e-15, asserted 1e-10; the gain's derivative against central
      differences: 7.3e-7, asserted 1e-5.
    """
    import scipy.linalg

    from jaxsharp.control import PID, closed_loop_matrix
    from jaxsharp.design import GLADesign, GustConstraint, GustLoads, gust_measures
    from jaxsharp.design._gust import _fields, split_model

    d0 = hale_baseline_design(2)
    spec, gla = GustConstraint(45.0), GLADesign()
    loads = GustLoads(aircraft, spar, d0, HALE_SPEED, spec)
    x0 = d0.to_vector() + jnp.array([-0.05, 0.1, 0.02, -0.1])
    w, lengths = 0.01 * HALE_SPEED, jnp.asarray(spec.lengths)
    kp0 = jnp.array([-0.1 * np.deg2rad(10.0) / 45.0])

    def measures(gd, rest, kp, joint):
        g = eqx.combine(gd, rest)
        return gust_measures(g, kp, _fields(g, w, lengths), 160, spec.rho, spec.bound_n_m,
                             np.deg2rad(gla.limit_deg), gla.sigma_max, gla.rho_eig,
                             gla.actuator if joint else None, ("Kp",))[0]

    def c(x, joint):
        return np.asarray(measures(*split_model(loads.model(x)), kp0, joint))

    gd, rest = split_model(loads.model(x0))
    tangents = loads.tangents(x0)
    jac = {joint: np.stack([np.asarray(jax.jvp(lambda a: measures(a, rest, kp0, joint), (gd,),
                                               (t,))[1]) for t in tangents], 1)
           for joint in (False, True)}
    # the chain's fourth-order differences (gust, aileron rows) and central ones (all rows)
    h4, h2 = 2e-2, 1e-3
    fd4, fd2 = {False: [], True: []}, {False: [], True: []}
    for e in np.eye(4):
        for joint in (False, True):
            f = {k: c(x0 + k * h4 * e, joint) for k in (-2, -1, 1, 2)}
            fd4[joint].append((8 * (f[1] - f[-1]) - (f[2] - f[-2])) / (12 * h4))
            fd2[joint].append((c(x0 + h2 * e, joint) - c(x0 - h2 * e, joint)) / (2 * h2))
    fd4 = {k: np.stack(v, 1) for k, v in fd4.items()}
    fd2 = {k: np.stack(v, 1) for k, v in fd2.items()}
    for joint in (False, True):
        err4 = np.max(np.abs(jac[joint] - fd4[joint]), 1) / np.max(np.abs(fd4[joint]), 1)
        err2 = np.max(np.abs(jac[joint] - fd2[joint]), 1) / np.max(np.abs(fd2[joint]), 1)
        print(f"gust constraints (joint={joint}) d/dx {jac[joint].tolist()}; 4th-order FD "
              f"(h {h4}) {fd4[joint].tolist()}, error per row {err4.tolist()}; central "
              f"(h {h2}) error per row {err2.tolist()}")
        assert np.all(np.isfinite(jac[joint]))
        assert np.all(err4[:2] < 2e-5), err4
        assert not joint or err2[2] < 5e-3, err2
    # the round-off floor: the scatter of the constraints 1e-7 apart about their line
    ks_ = np.arange(-4, 5)
    vals = np.array([c(x0 + k * 1e-7 * np.eye(4)[0], True) for k in ks_])
    scatter = [float(np.std(vals[:, r] - np.polyval(np.polyfit(ks_, vals[:, r], 1), ks_)))
               for r in range(3)]
    print(f"constraint round-off (scatter about the line, 1e-7 steps): {scatter}")
    assert scatter[0] < 1e-7 and scatter[2] < 1e-5
    # the eigenvalue row against first-order eigenvalue perturbation (LAPACK's vectors)
    act = (f"controls[{gla.actuator}]",)

    def a_cl(gd_):
        return closed_loop_matrix(eqx.combine(gd_, rest), PID(kp0[0], 0.0),
                                  ("root_bending_moment",), act,
                                  structure=((False,), (False,), (False,)))

    dt, sig = float(rest.dt), abs(gla.sigma_max)
    z, vl, vr = scipy.linalg.eig(np.asarray(a_cl(gd)), left=True, right=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(z.astype(complex)) / dt
    keep = (np.abs(s.imag) <= 0.5 * np.pi / dt) & (np.abs(s) >= 1e-3)
    wts = np.exp(gla.rho_eig * sig * (s.real[keep] / sig - np.max(s.real[keep] / sig)))
    wts /= wts.sum()
    pert = []
    for t in tangents:
        da = np.asarray(jax.jvp(a_cl, (gd,), (t,))[1])
        dz = (np.einsum("ij,ij->j", vl.conj(), da @ vr) / np.einsum("ij,ij->j", vl.conj(), vr))
        with np.errstate(divide="ignore", invalid="ignore"):  # z = 0 ones are not kept
            pert.append(-np.sum(wts * np.real(dz / z)[keep] / dt) / sig)
    err_p = np.max(np.abs(jac[True][2] - pert)) / np.max(np.abs(pert))
    print(f"eigenvalue row {jac[True][2].tolist()}; by eigenvalue perturbation {pert}; "
          f"error {err_p:.2e}")
    assert err_p < 1e-7
    # the march: forward mode against reverse mode (open loop)
    grad = jax.grad(lambda a: measures(a, rest, kp0, False)[0])(gd)
    rev = [sum(float(jnp.vdot(g_, t_)) for g_, t_ in zip(jax.tree_util.tree_leaves(grad),
                                                         jax.tree_util.tree_leaves(t),
                                                         strict=True)) for t in tangents]
    err_r = np.max(np.abs(jac[False][0] - rev)) / np.max(np.abs(rev))
    print(f"open loop forward {jac[False][0].tolist()}, reverse {rev}; error {err_r:.2e}")
    assert err_r < 1e-10
    dk = np.asarray(jax.jacfwd(lambda k: measures(gd, rest, k, True))(kp0))[:, 0]
    hk = 1e-3 * float(kp0[0])
    fdk = (np.asarray(measures(gd, rest, kp0 + hk, True))
           - np.asarray(measures(gd, rest, kp0 - hk, True))) / (2 * hk)  # the trim: no gain
    err_k = np.max(np.abs(dk - fdk)) / np.max(np.abs(fdk))
    print(f"d/dKp {dk}; FD {fdk}; error {err_k:.2e}")
    assert err_k < 1e-5
    # a thicker root skin raises the gust peak (less margin); a more negative gain (the
    # alleviating sign: e = -dRBM, u = Kp e) lowers it (more margin)
    assert jac[True][0, 0] < 0 and dk[0] < 0


@pytest.mark.slow  # two SLSQP runs and two nonlinear marches: ~15 min on 2 cores, compiles
def test_optimize_gust_structure_only_vs_joint(aircraft, spar):
    """Issue 13's joint design: minimum mass with the peak gust RBM <= 45 N m, divergence and
    tip deflection <= 4 m: structure only, then with the RBM -> aileron_sym gain a design
    variable too (aileron <= 10 deg, every resolved non-neutral closed-loop eigenvalue left of
    -0.002 1/s), started from the structure-only optimum with the loop open. The gust model
    steps twice per chordwise panel (dt = c / (2 U), 16 wake rows: the same 8 chords), which
    resolves the wing's antisymmetric in-plane bending mode (20 rad/s) that dt = c / U put at
    Re s = +0.11 1/s at the structure-only optimum, so that optimum is a feasible joint start.
    Measured (-n0, 2 loaded cores; a scratch run of the same calls and this test, equal):
    baseline 17.338 kg, gust peak 51.56 N m; structure only 15.720 kg (-9.3 %) in 16 SLSQP
    iterations, converged, tip deflection and gust bound active (peak 44.71 N m, KS 45.00),
    its open loop's largest resolved non-neutral Re s -0.00364 1/s (inside the line); joint
    9.930 kg (-36.8 % against structure only) in 8 iterations, converged, tip deflection,
    eigenvalue line (largest Re s -0.00214 1/s) and minimum gauge active, the gust bound not
    (peak 41.91 N m): Kp -2.574e-4 rad/(N m), 0.62 deg of aileron. Wall: 815 s and 225 s in a
    scratch process with their compiles; 592 s and 192 s in this test alone (877 s in all);
    290 s and 128 s after the gradient test above. The alleviation takes the gust bound off
    the structure: the joint optimum is the deflection-bound design but for the eigenvalue
    line. Then both optima on the nonlinear model (below)."""
    from jaxsharp.design import GLADesign, GustConstraint, optimize

    wing = clamped_hale_wing(n_elements=4, m_chordwise=1)
    gla, max_iter = GLADesign(), 40
    kw = dict(u_inf=HALE_SPEED, flutter=False, tip_deflection_max=4.0, min_gauge_m=3e-4,
              max_iter=max_iter, gust=GustConstraint(45.0, steps_per_panel=2, m_wake=16))
    s = optimize(aircraft, wing, spar, hale_baseline_design(2), **kw)
    j = optimize(aircraft, wing, spar, s.design, gla=gla, **kw)
    for r in (s, j):
        print({k: v for k, v in r.as_dict().items() if k != "history"})
    print(f"structure only {s.wing_mass_kg:.4f} kg ({s.n_iterations} iterations, "
          f"{s.wall_s:.0f} s), joint {j.wing_mass_kg:.4f} kg ({j.n_iterations} iterations, "
          f"{j.wall_s:.0f} s; {j.message}), open-loop start Re s "
          f"{j.baseline_responses['loop_max_real_1_s']:.5f} 1/s")
    # both converged (SLSQP's test, not the iteration cap) and feasible
    for r in (s, j):
        _check_feasible_optimum(r, 4.0)
        assert r.n_iterations < max_iter
        assert r.responses["gust_peak_n_m"] <= 45.0 * (1 + 1e-6)
    assert "gust_rbm" in s.active and "tip_deflection" in s.active
    # the joint start (the structure-only optimum, loop open) is inside the eigenvalue line
    assert j.baseline_responses["loop_max_real_1_s"] < gla.sigma_max
    assert j.baseline_wing_mass_kg == pytest.approx(s.wing_mass_kg, rel=1e-12)
    assert j.responses["aileron_peak_deg"] <= 10.0
    assert j.responses["loop_max_real_1_s"] <= gla.sigma_max * (1 - 1e-3)
    assert j.responses["gains"]["Kp"] < 0  # the alleviating sign
    # what the joint design buys: measured 36.8 % lighter, the gust bound no longer active
    assert j.wing_mass_kg < 0.7 * s.wing_mass_kg
    assert "tip_deflection" in j.active and "gust_rbm" not in j.active
    # the optima on the nonlinear model: each trimmed optimum flown through its critical gust
    # (of the three lengths) by the nonlinear march (strong coupling, prescribed wake, trim
    # thrust held; the joint's P law as a PIDController root_moment_b[1] -> aileron_sym)
    # against its linear model (frozen 16-row wake). Measured: both at 46 m, 272 steps,
    # nonlinear / linear peak dRBM 44.964 / 44.710 N m (+0.57 %) structure only, 41.963 /
    # 41.906 N m (+0.14 %) joint (82 s and 66 s of march, compiles included); held to 2 %,
    # about three times the largest of these and of the baseline's +0.5..0.7 % at 0.01 U
    # (README, benchmarks/gust_nonlinear.py): the march's geometric and wake terms
    from jaxsharp.control import PID, PIDController, closed_loop_encounter
    from jaxsharp.design import GustLoads
    from jaxsharp.encounter import linear_encounter, nonlinear_encounter, one_minus_cosine

    spec, sensor = kw["gust"], ("root_bending_moment",)
    loads = GustLoads(aircraft, spar, s.design, HALE_SPEED, spec)
    for r in (s, j):
        x = r.design.to_vector()
        sol = loads.trim(x)
        g = loads.linear(x, sol)
        length = float(np.asarray(spec.lengths)[int(np.argmax(r.responses["gust_peaks_n_m"]))])
        n = int(np.ceil((length / HALE_SPEED + 3.0) / float(g.dt)))
        field = one_minus_cosine(g, 0.01 * HALE_SPEED, length)
        gains = r.responses.get("gains")
        if gains:
            pid = PID(gains["Kp"], 0.0)
            lin = closed_loop_encounter(g, pid, sensor, (f"controls[{gla.actuator}]",), field,
                                        n, outputs=sensor)
            ctrl = PIDController(pid, [("root_moment_b", (1,))],
                                 [aircraft.control_index(gla.actuator)], float(g.dt))
        else:
            lin, ctrl = linear_encounter(g, field, n, sensors=sensor), None
        model = apply_design(aircraft, r.design, spar)
        nl = nonlinear_encounter(model, sol, HALE_SPEED, field, n, dt=float(g.dt),
                                 m_wake=int(spec.m_wake), controller=ctrl, sensors=sensor)
        pk_nl = float(jnp.max(jnp.abs(nl["root_bending_moment"])))
        pk_l = float(jnp.max(jnp.abs(lin["root_bending_moment"])))
        print(f"nonlinear check ({'joint' if gains else 'structure only'}): {length} m gust, "
              f"peak dRBM nonlinear {pk_nl:.4f}, linear {pk_l:.4f} N m, ratio {pk_nl / pk_l:.5f}")
        np.testing.assert_allclose(pk_l, r.responses["gust_peak_n_m"], rtol=1e-6)
        assert abs(pk_nl / pk_l - 1.0) < 0.02
