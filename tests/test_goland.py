"""The Goland wing (Goland 1945): natural modes, strip-theory reference, UVLM flutter.

References (tests/data/goland_references.json):
- modes: the coupled bending-torsion modes of the uniform Euler-Bernoulli / St-Venant cantilever,
  by an independent fine finite-element model (tests/strip_theory.py, 400 cubic elements);
- flutter, strip theory: Goland's 137.2 m/s at 70.7 rad/s is for sea-level air
  (rho = 1.225 kg/m^3); the independent V-g solution with Theodorsen strip theory
  (tests/strip_theory.py) reproduces it, and gives 146.7 m/s at 69.7 rad/s at the case's
  rho = 1.02 kg/m^3 (the density the UVLM literature and SHARPy use for this wing);
- flutter, 3-D: SHARPy's UVLM (M = 16, N = 32, 10-chord wake, rho = 1.02): 166 m/s.
"""

import json
import pathlib

import numpy as np
import pytest
import strip_theory as st

from jaxsharp.beam import natural_modes
from jaxsharp.cases import goland_wing

REF = json.loads((pathlib.Path(__file__).parent / "data" / "goland_references.json")
                 .read_text())
CASE = dict(span=6.096, chord=1.8288, ea_fraction=0.33, mass_per_length=35.71,
            inertia_ea=8.64, cg_aft_of_ea=0.1 * 1.8288, ei=9.77221e6, gj=0.987581e6)


def _ritz_case():
    return {k: CASE[k] for k in ("span", "mass_per_length", "inertia_ea", "cg_aft_of_ea",
                                 "ei", "gj")}


def test_reference_modes_converged():
    """The reference FE model is converged (400 vs 200 elements) and its lowest frequencies
    are those recorded in the data file."""
    om_400 = st.bending_torsion_modes(**_ritz_case(), n_modes=4, n_elements=400)[0]
    om_200 = st.bending_torsion_modes(**_ritz_case(), n_modes=4, n_elements=200)[0]
    np.testing.assert_allclose(om_200, om_400, rtol=2e-5)
    np.testing.assert_allclose(om_400, REF["modes_rad_s"]["omega"], rtol=1e-5)


def test_goland_modes_against_reference():
    """jaxsharp's beam (2-node elements, O(h^2)) against the reference: 32 elements within
    0.2 % on the four lowest modes (measured 0.05 %), labels by strain energy."""
    modes = natural_modes(goland_wing(n_elements=32).beam, n_modes=4)
    np.testing.assert_allclose(np.asarray(modes.omega_rad_s), REF["modes_rad_s"]["omega"],
                               rtol=2e-3)
    assert modes.labels == tuple(REF["modes_rad_s"]["labels"])


def test_strip_theory_reproduces_goland():
    """The strip-theory reference at sea level reproduces Goland's published flutter point
    (0.2 % in speed, 1 % in frequency: his series solution against converged modes)."""
    g = REF["flutter_strip_theory"]
    u, om, _ = st.strip_theory_flutter(**CASE, rho=g["goland_1945"]["rho"])
    assert u == pytest.approx(g["goland_1945"]["speed_m_s"], rel=3e-3)
    assert om == pytest.approx(g["goland_1945"]["frequency_rad_s"], rel=1.5e-2)
    u, om, _ = st.strip_theory_flutter(**CASE, rho=g["case_density"]["rho"])
    assert u == pytest.approx(g["case_density"]["speed_m_s"], rel=1e-3)
    assert om == pytest.approx(g["case_density"]["frequency_rad_s"], rel=1e-3)


def test_theodorsen_typical_section():
    """The reference's aerodynamics on the classical typical section (mu = 20, a = -1/5,
    x_theta = 0.1, r^2 = 6/25, omega_h / omega_theta = 0.4): U / (b omega_theta) = 2.18,
    omega / omega_theta = 0.65 by the V-g method (Hodges & Pierce, Introduction to Structural
    Dynamics and Aeroelasticity, 2nd ed., Sec. 5.5)."""
    u, om = st.typical_section_flutter(mu=20.0, a=-0.2, x_theta=0.1, r2=6 / 25, sigma=0.4)
    assert u == pytest.approx(2.18, abs=0.01)
    assert om == pytest.approx(0.65, abs=0.01)


# ------------------------------------------------------------------------------------------------
# jaxsharp: coupled UVLM + beam linearization, clamped at the root, mirror image at the root
# ------------------------------------------------------------------------------------------------

MESH = dict(n_elements=4, m_chordwise=4)  # the default run's mesh; the CLI's is 8 x 8
WAKE_CHORDS = 8.0


@pytest.fixture(scope="module")
def flutter():
    from jaxsharp.linear import wing_flutter

    return wing_flutter(goland_wing(**MESH), np.arange(100.0, 221.0, 20.0),
                        wake_chords=WAKE_CHORDS)


def test_goland_flutter_point(flutter):
    """Bending-torsion flutter (measured on this mesh: 158.0 m/s at 71.5 rad/s).

    3-D against strip theory at the same density: the UVLM's lift slope is lower (AR 6.7 with
    the mirror image: about 0.77 of 2 pi) and falls to zero at the tip, where the torsion mode
    moves most, so the flutter speed is higher than strip theory's 146.7 m/s; SHARPy's UVLM on
    a fine mesh gives 166 m/s. Bounds: 150-175 m/s and within 10 % of SHARPy (coarse mesh,
    see the convergence table in README); frequency within 5 % of strip theory's 69.7 rad/s.
    """
    strip = REF["flutter_strip_theory"]["case_density"]
    assert flutter.flutter_speed_m_s > strip["speed_m_s"]
    assert 150.0 < flutter.flutter_speed_m_s < 175.0
    assert flutter.flutter_speed_m_s == pytest.approx(REF["flutter_uvlm"]["sharpy"]["speed_m_s"],
                                                      rel=0.10)
    assert flutter.flutter_frequency_rad_s == pytest.approx(strip["frequency_rad_s"], rel=0.05)
    assert abs(flutter.flutter_eigenvalue.real) < 1e-4  # the refined crossing
    assert flutter.flutter_frequency_change < flutter.resolution_tol


def test_goland_flutter_branch_content(flutter):
    """The fluttering branch is the coupled first bending and first torsion modes."""
    content = flutter.flutter_content
    assert content["kinds"]["flap"] + content["kinds"]["torsion"] > 0.99
    assert set(list(content["modes"])[:2]) == {"flap 1", "torsion 1"}
    assert flutter.flutter_branch in ("flap 1 / torsion 1", "torsion 1 / flap 1")


def _spurious_crossings(result):
    """The flutter-kind crossings of the tracked sweep below the reported flutter point, the
    flutter crossing itself (its frequency, interpolated between the sweep speeds) not counted."""
    from jaxsharp.linear._flutter import crossings

    cands = crossings(result.speeds_m_s, result.eigenvalues, re_tol=1e-6, im_tol=1e-6)
    return [c for c in cands if c[1] == "flutter" and c[0] < result.flutter_speed_m_s
            and abs(c[4] - result.flutter_frequency_rad_s) > 0.05 * result.flutter_frequency_rad_s]


def test_goland_unresolved_crossings_left_out(flutter):
    """The old kind of answer (a crossing at 120 m/s of a mode near the Nyquist frequency,
    748 rad/s here, reported as flutter) is left out, with its reason. Such a mode is neutral:
    its damping moves by ~3e-8 of |s| across the sweep, so whether its round-off-sized real part
    changes sign in a given run is itself round-off (a dry run found none, CI one): every crossing
    below the flutter point is listed, however many the run has, and the time-step screen that
    rejects such modes is checked on the mode itself in test_wing_flutter_checks."""
    spurious = _spurious_crossings(flutter)
    assert len(flutter.left_out) == len(spurious)
    for lo, c in zip(flutter.left_out, spurious, strict=True):
        assert lo["speed_m_s"] == pytest.approx(c[0], rel=1e-12)
        assert lo["speed_m_s"] < flutter.flutter_speed_m_s
        assert lo["frequency_rad_s"] > 5.0 * flutter.flutter_frequency_rad_s
        assert lo["reason"].startswith(("neutral", "not resolved by the time step"))


def test_wing_flutter_checks(flutter):
    """Without the neutral screen every near-Nyquist crossing reaches the time-step check and
    fails it, while the flutter crossing passes it: the same flutter point. The check itself,
    on the near-Nyquist neutral branch at 120 m/s (the largest frequency among the branches
    with |Re s| < 1e-3 |s|): no eigenvalue with its mode shape at dt / 2, or a frequency that
    moves by more than the tolerance. Reuses the compiled linearization of the fixture."""
    from jaxsharp.coupled import panel_length
    from jaxsharp.linear import wing_flutter
    from jaxsharp.linear._wing_flutter import _Linearizer, _same_mode

    model = goland_wing(**MESH)
    again = wing_flutter(model, np.asarray(flutter.speeds_m_s), wake_chords=WAKE_CHORDS,
                         neutral_tol=0.0)
    assert again.flutter_speed_m_s == pytest.approx(flutter.flutter_speed_m_s, rel=1e-9)
    assert len(again.left_out) == len(_spurious_crossings(again))
    for lo in again.left_out:
        assert lo["reason"].startswith("not resolved by the time step")

    i = int(np.argmin(np.abs(flutter.speeds_m_s - 120.0)))
    s_all = flutter.eigenvalues[i]
    neutral = s_all[np.isfinite(s_all) & (np.abs(s_all.real) < 1e-3 * np.abs(s_all))
                    & (s_all.imag > 0)]
    s_hi = complex(neutral[np.argmax(neutral.imag)])
    assert s_hi.imag > 5.0 * flutter.flutter_frequency_rad_s
    panel = float(panel_length(model))
    base = _Linearizer(model, flutter.m_wake, panel)
    fine = base.refined(panel * flutter.check_dt_factor)
    _, change = _same_mode(base, fine, float(flutter.speeds_m_s[i]), s_hi)
    assert change > flutter.resolution_tol


def test_goland_divergence():
    """Static divergence from the steady aeroelastic eigenproblem (measured 324.3 m/s on this
    mesh): above steady strip theory's 276.6 m/s, as tip loss raises divergence more than
    flutter (REFERENCES.md on the Patil wing)."""
    from jaxsharp.coupled import static_divergence_speed

    u_d = static_divergence_speed(goland_wing(**MESH))
    assert u_d > REF["flutter_strip_theory"]["divergence_m_s"]["speed_m_s"]
    assert 300.0 < u_d < 350.0
