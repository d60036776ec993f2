"""The Pazy wing (Technion; AePW3 Large Deflection Working Group): natural modes against the
published beam, the finite-element model and the ground vibration test; flutter of the
undeformed wing (slow).

References (tests/data/pazy_references.json, every number with its file in the public AePW3
data of Riso and Cesnik, github.com/UM-A2SRL/AePW3-LDWG):
- modes: UM/NAST on the same equivalent beam; the Technion built-up finite-element model
  (GFEM) the beam was identified from; the ground vibration test (Avin et al. 2022);
- static aeroelastic: the Technion wind-tunnel tip deflections (Avin et al. 2022) and UM/NAST
  with its UVLM on the same beam;
- flutter: UM/NAST and Nastran's doublet lattice on the undeformed wing (there is no test of
  the undeformed wing; the measured onsets are for the wing deformed at 3-7 deg).
"""

import json
import pathlib

import numpy as np
import pytest

from jaxsharp.beam import natural_modes
from jaxsharp.cases import pazy_wing

REF = json.loads((pathlib.Path(__file__).parent / "data" / "pazy_references.json").read_text())
MODES = REF["modes_hz"]


@pytest.fixture(scope="module")
def modes_hz():
    """The five lowest frequencies (Hz) and labels with and without the skin (one compiled
    program: the two models differ in values only)."""
    out = {}
    for skin in (True, False):
        m = natural_modes(pazy_wing(skin=skin).beam, n_modes=5)
        out[skin] = (np.asarray(m.omega_rad_s) / (2 * np.pi), m.labels)
    return out


def test_pazy_modes_against_the_published_beam(modes_hz):
    """The same equivalent beam in UM/NAST: within 0.1 % (measured: 2e-4 at most). The
    remaining difference is the element (jaxsharp's 2-node geometrically exact elements vs
    UM/NAST's strain-based ones) on the same 15 segments with the same lumped inertia."""
    for skin, key in ((True, "um_nast_beam_skin1"), (False, "um_nast_beam_skin0")):
        f, labels = modes_hz[skin]
        np.testing.assert_allclose(f, MODES[key]["hz"], rtol=1e-3)
        assert labels == tuple(MODES["labels"])


def test_pazy_modes_against_the_finite_element_model_and_the_test(modes_hz):
    """Against the Technion GFEM with its flexible tip rod and the GVT (wing with skin).

    The beam was identified from the GFEM with a rigid tip rod (within 0.5 % of it here, 0.9 %
    on the in-plane mode); the flexible rod lowers the torsion mode by 3 % (41.97 -> 40.74 Hz),
    so torsion is 2.8 % above the flexible-tip GFEM: tolerance 3.5 % on torsion, 1.5 % on the
    rest. The GVT: flap 1 is 1.6 % below the test (so is the GFEM), the other flap modes and
    torsion within 2 %; the test's 60.7 Hz in-plane mode involves the flexible tip rod and has
    no counterpart in a rigid-tip beam (not compared)."""
    f, _ = modes_hz[True]
    np.testing.assert_allclose(f, MODES["gfem_rigid_tip_skin1"]["hz"], rtol=1e-2)
    flexible = np.asarray(MODES["gfem_flexible_tip_skin1"]["hz"])
    np.testing.assert_allclose(f[[0, 1, 3, 4]], flexible[[0, 1, 3, 4]], rtol=1.5e-2)
    assert f[2] == pytest.approx(flexible[2], rel=3.5e-2)
    assert f[2] > flexible[2]  # the rigid-tip identification stiffens torsion
    gvt = MODES["gvt_skin1"]["hz_by_label"]
    for i, label in enumerate(MODES["labels"][:4]):
        assert f[i] == pytest.approx(gvt[label], rel=2e-2), label


def test_pazy_coarse_beam_keeps_the_inertia():
    """A beam on a subset of the stations attaches each station's mass to the two nodes around
    it at its own place: mass, first and second moments about the root equal the published
    model's (no compilation)."""
    def moments(model):
        b = model.beam
        r = np.asarray(b.node_positions_a)[list(b.lumped_nodes)] + np.asarray(b.lumped_offset_a)
        m = np.asarray(b.lumped_mass)
        return (m.sum(), np.einsum("k,ki->i", m, r), np.einsum("k,ki,kj->ij", m, r, r),
                np.asarray(b.lumped_inertia).sum(0))

    full = moments(pazy_wing())
    for n in (4, 8):
        coarse = moments(pazy_wing(n_elements=n))
        for a, b in zip(full, coarse, strict=True):
            np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-15)
    assert full[0] == pytest.approx(0.35659554, rel=1e-7)  # kg, with the tip rod


@pytest.mark.parametrize("kwargs, field", [
    (dict(n_elements=0), "n_elements"), (dict(n_elements=16), "n_elements"),
    (dict(n_elements=2.5), "n_elements"), (dict(n_elements=True), "n_elements"),
    (dict(m_chordwise=0), "m_chordwise"), (dict(skin="yes"), "skin"),
    (dict(rho=-1.0), "rho"), (dict(rho=float("nan")), "rho"), (dict(rho=(1.0, 2.0)), "rho")])
def test_pazy_bad_input(kwargs, field):
    with pytest.raises(ValueError, match=field):
        pazy_wing(**kwargs)


# ------------------------------------------------------------------------------------------------
# flutter of the undeformed wing (slow)
# ------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_pazy_flutter_undeformed():
    """Flutter of the straight wing at zero incidence (coupled UVLM + beam linearized by
    jacfwd; 15 elements, M = 4, 8-chord wake; measured 64.66 m/s at 34.56 Hz, flap 2 / torsion
    1, with seven near-Nyquist neutral crossings at 55-60 m/s left out; 10 min on the loaded
    2-core machine, empty cache) against UM/NAST's tip-loss strip theory
    (72.4 m/s, 34.7 Hz) and Nastran's doublet lattice (67.3 m/s, 34.7 Hz) on the same wing;
    no test exists for the undeformed wing. Tolerance 15 % in speed (the spread of the two
    references is 7.6 %), 10 % in frequency."""
    from jaxsharp.linear import wing_flutter

    ref = REF["flutter"]["undeformed_um_nast_3d"]
    res = wing_flutter(pazy_wing(m_chordwise=4), np.arange(50.0, 101.0, 5.0), wake_chords=8.0)
    print("pazy flutter", res.flutter_speed_m_s, res.flutter_frequency_rad_s / (2 * np.pi),
          res.flutter_branch, res.left_out)
    assert res.flutter_speed_m_s == pytest.approx(ref["sol145_speed_m_s"], rel=0.15)
    assert res.flutter_speed_m_s == pytest.approx(ref["um_nast_speed_m_s"], rel=0.15)
    assert res.flutter_frequency_rad_s / (2 * np.pi) == pytest.approx(
        ref["sol145_frequency_hz"], rel=0.10)


# ------------------------------------------------------------------------------------------------
# static aeroelastic tip deflection and twist (slow)
# ------------------------------------------------------------------------------------------------

# The workshop points, from the undeformed wing, by adaptive continuation in the load factor
# (static_continuation; one compiled program: speed and angle are traced arrays). The equal load
# increments of static_aeroelastic fail at 5 deg / 50 m/s (with 4 or 16 increments): a Newton
# step is linear in the rotations, and an increment that turns the wing by a few hundredths of a
# radian leaves a spurious chordwise shear strain of order (flap rotation) x (twist) in the
# shear-penalised beam (GA = 1e9 N), i.e. residuals of 1e4-1e5 N whose geometric stiffness
# sends the next steps off (README); the continuation halves such an increment.
_STATIC_POINTS = ((5.0, 10.0), (5.0, 30.0), (5.0, 50.0), (7.0, 30.0), (7.0, 40.0))
# Load increments of the previous path (static_aeroelastic) where it converges: 16 (the default
# 4 fail at 7 deg, 30 and 40 m/s).
_LOAD_STEPS = 16


def _tip_deflection_and_twist(model, q):
    """Tip vertical displacement at the half chord (% of the 0.55 m semispan) and tip twist
    (deg, nose up, from the deformed chord direction: the test's leading/trailing-edge
    difference)."""
    from jaxsharp.beam import reference_state
    from jaxsharp.cases._pazy import PAZY_CHORD, PAZY_REFERENCE_AXIS, PAZY_SEMISPAN
    from jaxsharp.rotation import crv_to_dcm

    q = np.asarray(q)
    z_ref = float(np.asarray(reference_state(model.beam))[-1, 2])
    chord_a = np.asarray(crv_to_dcm(q[-1, 3:])) @ np.array([1.0, 0.0, 0.0])
    half_chord_z = q[-1, 2] + (0.5 - PAZY_REFERENCE_AXIS) * PAZY_CHORD * chord_a[2]
    return (100.0 * (half_chord_z - z_ref) / PAZY_SEMISPAN,
            float(np.degrees(np.arctan2(-chord_a[2], chord_a[0]))))


@pytest.fixture(scope="module")
def static_points():
    """Static equilibria at the workshop points by static_continuation from the undeformed
    wing: {(alpha_deg, u): (tip %, twist deg, q)}."""
    import jax.numpy as jnp

    from jaxsharp.coupled import static_continuation

    model = pazy_wing()
    out = {}
    for alpha_deg, u in _STATIC_POINTS:
        sol = static_continuation(model, jnp.asarray(u, jnp.float64),
                                  jnp.asarray(np.deg2rad(alpha_deg), jnp.float64))
        out[(alpha_deg, u)] = _tip_deflection_and_twist(model, sol.q) + (np.asarray(sol.q),)
        print("pazy static", alpha_deg, u, out[(alpha_deg, u)][:2], int(sol.n_steps),
              int(sol.n_increments), int(sol.n_rejected), float(sol.residual_norm))
    return out


def _ref(name):
    return {(p["alpha_deg"], p["u_m_s"]): p for p in REF["static_aeroelastic"][name]["points"]}


@pytest.mark.slow
def test_pazy_static_against_the_um_nast_uvlm(static_points):
    """Against UM/NAST with its UVLM on the same equivalent beam: tip deflection within 5 %
    (measured +3.0 % at 10 m/s, +2.0 and +0.08 % at 5 deg / 30 and 50 m/s, +2.1 and +1.2 % at
    7 deg / 30 and 40 m/s), tip twist within 15 % from 30 m/s (measured -8.0, -9.7, -8.0 and
    -8.8 %; at 10 m/s the twist, 0.06 deg, is not compared). Both are inviscid lattices on the
    same beam: what remains is the lattice (M = 4 flat panels here, horseshoe wakes along the
    free stream) and the beam element."""
    ref = _ref("um_nast_uvlm")
    for key, (tip, twist, _) in static_points.items():
        assert tip == pytest.approx(ref[key]["tip_uz_percent"], rel=0.05), key
        if key[1] >= 30.0:
            assert twist == pytest.approx(ref[key]["tip_twist_deg"], rel=0.15), key


@pytest.mark.slow
def test_pazy_static_against_the_wind_tunnel(static_points):
    """Against the Technion wind-tunnel tests. Tip deflection within 15 % from 30 m/s (measured
    +11.0 and +4.4 % at 5 deg, 30 and 50 m/s, -2.5 and -2.2 % at 7 deg, 30 and 40 m/s; UM/NAST's
    UVLM +8.8, +4.3, -4.5 and -3.3 %): the flat inviscid lattice
    has neither the NACA 0018's thickness nor its boundary layer and lifts more than the
    tested section at Re = 2e5 at 5 deg (UM/NAST's UVLM over-predicts the same way, +8.8 %;
    at 7 deg / 30 m/s the two lattices lie 2.5 and 4.5 % below the test). At 10 m/s (8 mm of
    deflection) the test lies 33 % above the lattice and 37 % above UM/NAST's: within 30 % of
    the test's value only. Tip twist within 35 % from 30 m/s (measured -17, -9.2, -20 and
    -32.5 %; UM/NAST's -10, +0.6, -13 and -26 %): the measured twist scatters by 0.1-0.2 deg
    from one speed to the next (0.62, 0.69, 0.87 deg at 29, 30, 31 m/s, 5 deg; 2.08, 1.94,
    2.15 deg at 39, 40, 41 m/s, 7 deg)."""
    ref = _ref("experiment")
    for key, (tip, twist, _) in static_points.items():
        rel = 0.15 if key[1] >= 30.0 else 0.30
        assert tip == pytest.approx(ref[key]["tip_uz_percent"], rel=rel), key
        if key[1] >= 30.0:
            assert twist == pytest.approx(ref[key]["tip_twist_deg"], rel=0.35), key


@pytest.mark.slow
def test_pazy_static_continuation_matches_the_load_increments(static_points):
    """Where static_aeroelastic's 16 equal load increments converge (5 deg / 30 m/s and 7 deg /
    40 m/s), the continuation finds the same equilibrium: nodal states within 1e-7 (m, rad;
    both stop on a Newton step below 1e-8 + 1e-10 max|x|, the old one's GMRES steps to a
    relative 1e-7)."""
    import jax.numpy as jnp

    from jaxsharp.coupled import static_aeroelastic

    model = pazy_wing()
    for alpha_deg, u in ((5.0, 30.0), (7.0, 40.0)):
        old = static_aeroelastic(model, jnp.asarray(u, jnp.float64),
                                 jnp.asarray(np.deg2rad(alpha_deg), jnp.float64),
                                 n_load_steps=_LOAD_STEPS)
        np.testing.assert_allclose(static_points[(alpha_deg, u)][2], np.asarray(old.q),
                                   rtol=0, atol=1e-7)


def _coarse_tip(u, alpha, **kwargs):
    from jaxsharp.coupled import static_continuation

    sol = static_continuation(pazy_wing(n_elements=4, m_chordwise=2), u, alpha, **kwargs)
    return sol.q[-1, 2], sol


@pytest.mark.slow
def test_pazy_static_continuation_derivative_and_failure():
    """Coarse wing (4 elements, M = 2), 5 deg: d(tip z)/dU by the implicit function theorem
    against a central difference (h = 1e-2 m/s: truncation (h / U)^2 ~ 1e-7 relative; the
    solves stop on Newton steps below 1e-8 m, after which the error is far smaller: agreement
    within 1e-5 relative, measured 4.7e-7 with h = 1e-3); and a continuation that cannot reach the
    full load (one attempt of 3 Newton iterations for the whole load at 50 m/s) reports it:
    converged False, load factor 0, a finite residual, the start state (no NaN), and raises
    with throw=True."""
    import jax
    import jax.numpy as jnp

    alpha = jnp.asarray(np.deg2rad(5.0), jnp.float64)
    u = jnp.asarray(30.0, jnp.float64)
    d_ift = jax.jacfwd(lambda v: _coarse_tip(v, alpha)[0])(u)
    h = 1e-2
    d_fd = (_coarse_tip(u + h, alpha)[0] - _coarse_tip(u - h, alpha)[0]) / (2 * h)
    assert float(d_ift) == pytest.approx(float(d_fd), rel=1e-5)
    kw = dict(first_increment=1.0, max_increment=1.0, max_attempts=1, max_newton=3)
    _, bad = _coarse_tip(jnp.asarray(50.0, jnp.float64), alpha, throw=False, **kw)
    assert not bool(bad.converged)
    assert float(bad.load_factor) == 0.0 and int(bad.n_rejected) == 1
    assert np.isfinite(float(bad.residual_norm)) and float(bad.residual_norm) > 1e-3
    assert np.all(np.isfinite(np.asarray(bad.q)))
    with pytest.raises(RuntimeError, match="load factor reached 0"):
        _coarse_tip(jnp.asarray(50.0, jnp.float64), alpha, **kw)


@pytest.mark.parametrize("kwargs", [dict(min_increment=0.0), dict(first_increment=0.5,
                                                                  max_increment=0.25),
                                    dict(max_newton=0), dict(max_attempts=2.5)])
def test_pazy_static_continuation_bad_settings(kwargs):
    from jaxsharp.coupled import static_continuation

    with pytest.raises(ValueError, match="continuation_solve"):
        static_continuation(pazy_wing(n_elements=2, m_chordwise=1), 10.0, 0.05, **kwargs)


def test_pazy_static_continuation_bad_start():
    from jaxsharp.coupled import static_continuation

    with pytest.raises(ValueError, match="q0 must have shape"):
        static_continuation(pazy_wing(n_elements=2, m_chordwise=1), 10.0, 0.05,
                            q0=np.zeros((2, 6)))


# ------------------------------------------------------------------------------------------------
# flutter of the deformed wing (slow)
# ------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_pazy_flutter_deformed():
    """Flutter of the wing deformed at 3, 5 and 7 deg: at each speed the coupled UVLM + beam
    step (15 elements, M = 4, 8-chord frozen wake, U dt = one panel) is linearized about the
    static equilibrium there (static_continuation, each speed from the previous one), and the
    branch of the flap 2 / torsion hump mode (the least damped eigenvalue between 20 and 40 Hz;
    the aerodynamic lag states there decay at -1e3 1/s and faster) is followed over four speeds
    around the onset (one compiled linearization: speed, state and angle traced). Measured:
    Re s = -1.25, -0.60, +0.22, +1.18 1/s at 46-49 m/s (3 deg); -0.97, -0.27, +0.71, +1.83 at
    40-43 m/s (5 deg; -1.81 at 38, +2.91 at 46 m/s in a script sweep); -1.28, -0.81, -0.06,
    +1.07 at 35-38 m/s (7 deg); crossings (linear between the bracketing speeds) at 47.74 m/s,
    32.0 Hz; 41.28 m/s, 31.2 Hz; 37.05 m/s, 30.6 Hz: 1/25-1/27 of the Nyquist frequency of the
    step, far inside what it resolves (the positive near-Nyquist eigenvalues at 750-900 Hz are
    the unresolved modes wing_flutter leaves out). Against UM/NAST's deformed flutter (same
    beam, its UVLM) 48.24, 41.44, 37.19 m/s: -1.0, -0.4, -0.4 %, within 5 %; against the test's
    onsets 49, 43, 38 m/s: -2.6, -4.0, -2.5 %, and 30.0, 29.9, 29.4 Hz: +6.6, +4.2, +4.1 %, within
    10 %. The lattices lie below the test as their static deflection lies above it (+4.4 % at
    5 deg / 50 m/s, +11 % at 30 m/s): the hump mode's coupling grows with the deflection, and
    UM/NAST's UVLM, over-predicting the deflection the same way, is low as well. The damping is
    not converged in the time step: at 5 deg with U dt = half a panel (64 wake rows, the same 8
    chords; script) Re s = -1.39, -0.26, +1.03 1/s at 41, 42, 43 m/s, the crossing at 42.20 m/s,
    30.5 Hz (+2.2 % in speed, -2.3 % in frequency against one panel); the tolerances hold for
    both steps."""
    import jax
    import jax.numpy as jnp

    from jaxsharp.coupled import CoupledSettings, static_continuation
    from jaxsharp.linear import eigen, linearize_clamped_wing
    from jaxsharp.uvlm import FrozenWake

    refs = {p["alpha_deg"]: p for p in REF["flutter"]["deformed_onset_experiment"]["points"]}
    model = pazy_wing()
    settings = CoupledSettings(free_flying=False, m_wake=32, wake=FrozenWake())
    lin = jax.jit(lambda u, q, a: linearize_clamped_wing(model, u, settings, alpha=a, q=q))
    f64 = lambda v: jnp.asarray(v, jnp.float64)  # noqa: E731
    for alpha_deg, first in ((5.0, 40.0), (7.0, 35.0), (3.0, 46.0)):
        ref = refs[alpha_deg]
        alpha = f64(np.deg2rad(alpha_deg))
        q = static_continuation(model, f64(30.0), alpha).q
        u_prev, branch = 30.0, []
        speeds = first + np.arange(4.0)
        for u in speeds:
            q = static_continuation(model, f64(u), alpha, q0=q, lam0=(u_prev / u) ** 2).q
            u_prev = u
            s = np.asarray(eigen(lin(f64(u), q, alpha), vectors=False).s)
            band = s[(s.imag > 2 * np.pi * 20.0) & (s.imag < 2 * np.pi * 40.0)]
            branch.append(band[np.argmax(band.real)])
            print("pazy deformed flutter", alpha_deg, u, branch[-1],
                  branch[-1].imag / (2 * np.pi))
        re = np.array([b.real for b in branch])
        assert re[0] < 0.0 < re[-1], alpha_deg
        k = int(np.argmax(re > 0.0))  # first unstable speed
        w = -re[k - 1] / (re[k] - re[k - 1])
        speed = speeds[k - 1] + w
        freq_hz = ((1 - w) * branch[k - 1].imag + w * branch[k].imag) / (2 * np.pi)
        print("pazy deformed flutter crossing", alpha_deg, speed, freq_hz)
        assert speed == pytest.approx(ref["um_nast_speed_m_s"], rel=0.05), alpha_deg
        assert speed == pytest.approx(ref["speed_m_s"], rel=0.10), alpha_deg
        assert freq_hz == pytest.approx(ref["frequency_hz"], rel=0.10), alpha_deg


# ------------------------------------------------------------------------------------------------
# the public sweep of the deformed wing: wing_flutter(..., alpha=...)
# ------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_pazy_flutter_deformed_public_sweep():
    """wing_flutter(alpha=5 deg) on the wing and mesh of test_pazy_flutter_deformed (15
    elements, M = 4, 8-chord wake, U dt = one panel) over 40-43 m/s: each speed linearized about
    its static_continuation equilibrium, the crossing checked at dt / 2 about the same
    equilibria and refined by secant. The test above (its own loop, linear interpolation
    between 41 and 42 m/s) measured 41.275 m/s, 31.16 Hz; the secant root lies above the chord
    of the convex Re s(U) (a parabola through 40-42 m/s puts it at 41.30 m/s, +0.07 %):
    tolerance 0.3 % in speed, 0.5 % in frequency. Measured: 41.302 m/s, 31.133 Hz, frequency
    change at dt / 2 0.1 %, branch "flap 2 / edge 1": on the undeformed wing's modes the hump
    mode of the wing bent by 30 % of its span is flap 56 %, torsion 20 %, edge 20 % (the bent
    wing couples its torsion with the in-plane bending; flap largest and the three above 95 %
    asserted). The static tip deflection grows with the speed, and UM/NAST's deformed
    41.44 m/s is within 5 % (-0.3 %). 11.5 min on the loaded 2-core machine (-n0, -O0)."""
    from jaxsharp.linear import wing_flutter

    ref = {p["alpha_deg"]: p for p in REF["flutter"]["deformed_onset_experiment"]["points"]}[5.0]
    res = wing_flutter(pazy_wing(), np.arange(40.0, 43.5, 1.0), wake_chords=8.0,
                       alpha=np.deg2rad(5.0))
    f_hz = res.flutter_frequency_rad_s / (2 * np.pi)
    print("pazy deformed public", res.flutter_speed_m_s, f_hz, res.flutter_branch,
          res.flutter_content["kinds"], res.flutter_frequency_change,
          res.flutter_speed_fine_dt_m_s, res.left_out)
    assert res.flutter_speed_m_s == pytest.approx(41.275, rel=3e-3)
    assert f_hz == pytest.approx(31.16, rel=5e-3)
    kinds = res.flutter_content["kinds"]
    assert res.flutter_branch.startswith("flap 2") and max(kinds, key=kinds.get) == "flap"
    assert kinds["flap"] + kinds["torsion"] + kinds["edge"] > 0.95
    assert res.flutter_frequency_change < res.resolution_tol
    assert res.flutter_speed_m_s == pytest.approx(ref["um_nast_speed_m_s"], rel=0.05)
    assert res.alpha_rad == pytest.approx(np.deg2rad(5.0))
    tip = res.equilibria[:, -1, 2]
    assert res.equilibria.shape == (4, 16, 6) and np.all(np.diff(tip) > 0.0)
    assert 40.0 < res.flutter_speed_m_s < 43.0
    assert res.flutter_equilibrium[-1, 2] == pytest.approx(
        np.interp(res.flutter_speed_m_s, res.speeds_m_s, tip), rel=2e-2)


@pytest.mark.parametrize("kwargs, match", [
    (dict(alpha=float("nan")), "alpha must be a finite real angle"),
    (dict(alpha=np.array([0.1, 0.2])), "alpha must be a finite real angle"),
    (dict(alpha=True), "alpha must be a finite real angle"),
    (dict(alpha=2.0), "alpha must be a finite real angle"),
    (dict(alpha="5"), "alpha must be a finite real angle"),
    (dict(continuation=dict(max_attempts=3)), "continuation has no effect without alpha"),
    (dict(alpha=0.05, continuation=dict(q0=None)), "continuation may not set"),
    (dict(alpha=0.05, continuation=[("max_attempts", 3)]), "continuation must be a dict")])
def test_wing_flutter_deformed_bad_input(kwargs, match):
    """Refused before anything is solved or compiled."""
    from jaxsharp.linear import wing_flutter

    with pytest.raises(ValueError, match=match):
        wing_flutter(pazy_wing(n_elements=2, m_chordwise=1), [10.0, 20.0], **kwargs)


def test_wing_flutter_deformed_without_equilibrium():
    """A speed of the sweep where the continuation does not reach the full load (forced: one
    attempt of 3 Newton iterations for the whole load at 5 deg / 50 m/s, as in the
    continuation's own failure test) raises, naming the speed and the load factor reached,
    before any linearization (never a NaN sweep)."""
    from jaxsharp.linear import wing_flutter

    kw = dict(first_increment=1.0, max_increment=1.0, max_attempts=1, max_newton=3)
    with pytest.raises(RuntimeError, match=r"no static aeroelastic equilibrium at U = 50 m/s, "
                                           r"alpha = 5 deg: static_continuation reached the "
                                           r"load factor 0 "):
        wing_flutter(pazy_wing(n_elements=4, m_chordwise=2), [50.0, 60.0],
                     alpha=np.deg2rad(5.0), continuation=kw)


def test_pazy_flutter_cli_alpha(monkeypatch, capsys):
    """`jaxsharp flutter pazy-wing --alpha-deg 5`: the incidence reaches wing_flutter in rad,
    the JSON reports it with the static tip displacement at each speed; a speed without an
    equilibrium exits with wing_flutter's message; an angle outside the CLI's range is refused.
    (wing_flutter and the divergence solve are replaced: the analysis itself is the slow
    public-sweep test's.)"""
    import json as json_

    import jaxsharp.coupled
    import jaxsharp.linear
    from jaxsharp import cli
    from jaxsharp.beam import reference_state
    from jaxsharp.linear import WingFlutter

    seen = {}

    def fake(model, speeds, **kw):
        seen.update(kw)
        q0 = np.asarray(reference_state(model.beam))
        eq = np.stack([q0 + 1e-3 * u * np.eye(1, 6, 2) for u in speeds])  # tip z 1 mm per m/s
        return WingFlutter(None, None, None, None, None, None, None, None, (),
                           np.asarray(speeds), np.full((len(speeds), 1), -1.0 + 0j),
                           np.ones(len(speeds)), 1, 2, 0.05, 0.5,
                           alpha_rad=kw["alpha"], equilibria=eq)

    monkeypatch.setattr(jaxsharp.linear, "wing_flutter", fake)
    monkeypatch.setattr(jaxsharp.coupled, "static_divergence_speed", lambda m: float("inf"))
    argv = ["flutter", "pazy-wing", "--n-elements", "2", "--m-chordwise", "1", "--u-min", "30",
            "--u-max", "40", "--u-step", "10"]
    assert cli.main(argv + ["--alpha-deg", "5", "--json"]) == 0
    out = json_.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert seen["alpha"] == pytest.approx(np.deg2rad(5.0), rel=1e-15)
    assert out["alpha_deg"] == 5.0
    np.testing.assert_allclose(out["static_tip_displacement_m"], [[0, 0, 0.03], [0, 0, 0.04]],
                               atol=1e-15)
    assert cli.main(argv + ["--json"]) == 0  # undeformed: alpha None, no static displacement
    out = json_.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert seen["alpha"] is None and out["alpha_deg"] is None
    assert "static_tip_displacement_m" not in out

    def no_equilibrium(model, speeds, **kw):
        raise RuntimeError("wing_flutter: no static aeroelastic equilibrium at U = 40 m/s")

    monkeypatch.setattr(jaxsharp.linear, "wing_flutter", no_equilibrium)
    with pytest.raises(SystemExit, match="jaxsharp: wing_flutter: no static aeroelastic "
                                         "equilibrium at U = 40 m/s"):
        cli.main(argv + ["--alpha-deg", "5"])
    with pytest.raises(SystemExit) as exc:
        cli.main(argv + ["--alpha-deg", "25"])
    assert exc.value.code == 2 and "--alpha-deg" in capsys.readouterr().err
