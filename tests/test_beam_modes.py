"""Natural modes: the Patil wing, free-free rigid-body modes, modes about a loaded state, AD.

All clamped cases use 32-element chains so the jitted eigen-solve compiles once.
"""

import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsharp import beam

REF = json.loads((pathlib.Path(__file__).parent / "data" / "beam_references.json").read_text())


def test_patil_wing_clamped_frequencies():
    """32 elements (the aircraft mesh), all five reference frequencies within 1 %.

    Model: the analytic references are Euler-Bernoulli (no shear, no rotary inertia of bending)
    and St-Venant torsion. The test wing has EA = GA = 1e9 N (shear flexibility negligible),
    torsional inertia 0.1 kg m, and bending rotary inertias of a thin (10 %) section: flap
    (about the chord) 1e-3 kg m, edgewise 0.099 kg m (I_xx = I_yy + I_zz). Measured at 32
    elements: +0.004 %, +0.23 %, +0.67 % (flap 1-3; O(h^2) of the consistent-mass linear
    elements), +0.009 % torsion, -0.11 % edgewise (mostly its rotary inertia)."""
    ref = REF["patil_wing"]["omega_rad_s"]
    modes = beam.natural_modes(beam.patil_wing_beam(32), n_modes=5)
    assert modes.labels == ("flap 1", "flap 2", "torsion 1", "edge 1", "flap 3")
    for w, label in zip(np.asarray(modes.omega_rad_s), modes.labels, strict=True):
        assert w == pytest.approx(ref[label], rel=1e-2), label
    # unit modal mass, clamped root at rest
    np.testing.assert_allclose(modes.shapes[:, 0], 0.0)


@pytest.mark.slow  # a second mesh (16 elements) to compile; the static convergence is default
def test_patil_wing_frequencies_converge_with_the_mesh():
    """The third flap frequency (the slowest to converge) approaches the analytic value at
    second order: 16 -> 32 elements reduces the error by ~4 (between 3 and 5)."""
    ref = REF["patil_wing"]["omega_rad_s"]["flap 3"]
    errors = [abs(float(beam.natural_modes(beam.patil_wing_beam(n), n_modes=5,
                                           label=False).omega_rad_s[4]) - ref)
              for n in (16, 32)]
    assert 3.0 < errors[0] / errors[1] < 5.0


def test_free_free_structure_has_six_rigid_modes():
    """Free-free wing (no clamped node): six zero frequencies (to the roundoff level of the
    stiffness matrix: |omega| < 2e-3 rad/s with EA = GA = 1e9 N, i.e. < 1e-4 of the first elastic
    frequency) with zero strain, then the free-free Euler-Bernoulli flap frequencies
    (beta L = 4.730, 7.853) within 1 % at 32 elements."""
    wing = beam.patil_wing_beam(32)
    free = beam.BeamModel(wing.node_positions_a, wing.element_frames_ab, wing.stiffness,
                          wing.mass, np.asarray(wing.element_nodes), clamped_nodes=())
    modes = beam.natural_modes(free, n_modes=8)
    omega = np.asarray(modes.omega_rad_s)
    assert np.all(np.abs(omega[:6]) < 2e-3)
    assert modes.labels[:6] == ("rigid",) * 6
    q = beam.reference_state(free)
    strains = jax.jit(jax.vmap(lambda s: jax.jvp(lambda qq: beam.element_strains(free, qq), (q,),
                                                 (s,))[1]))(modes.shapes[:6])
    assert float(jnp.max(jnp.abs(strains))) < 1e-6 * float(jnp.max(jnp.abs(modes.shapes[:6])))
    ei, m, span = 2e4, 0.75, 16.0
    for w, beta_l in zip(omega[6:], REF["free_free_beam"]["beta_l"][:2], strict=True):
        assert w == pytest.approx((beta_l / span) ** 2 * np.sqrt(ei / m), rel=1e-2)
    assert modes.labels[6:] == ("flap 1", "flap 2")


def test_modes_about_a_loaded_state_find_the_euler_buckling_load():
    """Clamped-free column (32 elements) under a dead compressive tip load: about the static
    (axially shortened) state, the lowest frequency is real just below P_cr = pi^2 EI / (4 L^2)
    and imaginary (negative omega) just above it (+-2 %; the 32-element buckling load is within
    0.1 % of P_cr)."""
    ei, length = 2.0, 1.0
    s = beam.section_stiffness(1e6, 1e6, 1e6, ei, ei, 3 * ei)
    m = beam.section_mass(1.0, [1e-2, 1e-2, 1e-2])
    column = beam.straight_beam((0, 0, 0), (length, 0, 0), 32, s, m, y_b_direction_a=(0, 1, 0))
    p_cr = REF["euler_column"]["factor"] * ei / length**2
    lowest = []
    for factor in (0.98, 1.02):
        z = beam.zero_loads(column)
        loads = beam.BeamLoads(z.dead_a.at[-1, 0].set(-factor * p_cr), z.follower,
                               z.distributed_a, z.gravity_a)
        q = beam.solve_static(column, loads).q
        lowest.append(float(beam.natural_modes(column, q, loads, n_modes=5,
                                               label=False).omega_rad_s[0]))
    assert lowest[0] > 0 > lowest[1]
    unloaded = float(beam.natural_modes(column, n_modes=5, label=False).omega_rad_s[0])
    # omega^2 falls nearly linearly with the load: at 0.98 P_cr about 2 % of its unloaded value
    assert 0.0 < lowest[0] ** 2 / unloaded**2 < 0.05


def test_frequency_sensitivity_matches_finite_differences():
    """d(omega_flap1)/d(EI_flap) by jvp through the eigen-solve == central FD and ~ omega / (2 EI)
    (flap frequencies scale with sqrt(EI); shear/rotary effects < 0.1 %). FD step 1 % of EI:
    truncation h^2/8 ~ 1.3e-5 for a square root; the eigenvalues carry a ~1e-7 relative
    roundoff from the 1e9 N axial/shear stiffness (1e-5 after the division by h): rel 1e-4."""
    wing = beam.patil_wing_beam(32)

    def omega1(ei):
        stiff = wing.stiffness.at[:, 4, 4].set(ei)
        w = beam.BeamModel(wing.node_positions_a, wing.element_frames_ab, stiff, wing.mass,
                           np.asarray(wing.element_nodes))
        return beam.natural_modes(w, n_modes=5).omega_rad_s[0]

    ei = jnp.array(2e4)
    w0, dw = jax.jit(lambda e: jax.jvp(omega1, (e,), (jnp.ones_like(e),)))(ei)
    fd = (omega1(ei * (1 + 1e-2)) - omega1(ei * (1 - 1e-2))) / (2e-2 * ei)
    assert float(dw) == pytest.approx(float(fd), rel=1e-4)
    assert float(dw) == pytest.approx(float(w0) / (2 * 2e4), rel=1e-3)


def test_bad_mode_requests_raise():
    wing = beam.patil_wing_beam(4)
    with pytest.raises(ValueError, match="n_modes"):
        beam.natural_modes(wing, n_modes=0)
    with pytest.raises(ValueError, match="q must have shape"):
        beam.natural_modes(wing, q=jnp.zeros((3, 6)))
