"""Trim of the free-flying HALE (DESIGN.md §5, §8): balance, seed values, rigid vs flexible,
implicit derivatives, failure reporting.

Every default test runs the full default ``hale()`` mesh (compilation, ~35 s on a 2-core CPU,
does not depend on the mesh; a trim then runs in ~0.3 s). The rigid aircraft is built as
``hale(stiffness_factor=1e3)``, which has the same arrays as ``hale(rigid=True)`` (checked) but
the same static name, so it reuses the compiled program.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import CHEAP_COMPILE

from jaxsharp.cases import HALE_SPEED, hale
from jaxsharp.coupled import (
    NEWTON_MAX_STEPS_REACHED,
    NEWTON_NONFINITE,
    NEWTON_SUCCESS,
    TRIM_IMPLAUSIBLE,
    TRIM_MAX_ALPHA,
    drag_breakdown,
    trim,
    wing_summary,
)

# seed paper, trimmed flexible aircraft at 30 m/s, 20 km (REFERENCES.md)
SEED_TIP_DEFLECTION_M = 3.22
SEED_INWARD_TIP_M = 0.28
SEED_ROOT_BENDING_N_M = 1865.0
SEMI_SPAN_M = 16.0
WEIGHT_N = 75.4 * 9.81
N_WING_ELEMENTS = 32  # default hale(): the first 32 elements are the wing


@pytest.fixture(scope="module")
def flexible():
    model = hale()
    return model, trim(model, jnp.asarray(HALE_SPEED))


@pytest.fixture(scope="module")
def rigid():
    model = hale(stiffness_factor=1e3)
    return model, trim(model, jnp.asarray(HALE_SPEED))


def _check_balanced(model, sol):
    assert bool(sol.converged) and int(sol.result) == NEWTON_SUCCESS
    # net external F_x, F_z (N) and M_y (N m): Newton converges them to round-off
    assert float(jnp.max(jnp.abs(sol.balance))) < 1e-6
    # whole residual: the internal forces EA * strain of the stiffest members (EA up to
    # max|K| = 1e10 N flexible, 1e13 N rigid) carry a round-off floor ~1e-15 max|K| (measured
    # 3e-5 N and 6e-2 N), far below the ~1e2 N nodal loads
    assert float(sol.residual_norm) < 1e-13 * float(jnp.max(jnp.abs(model.beam.stiffness)))
    # level flight: lift carries the weight (less the thrust's and drag's small vertical parts)
    assert float(sol.lift_n) == pytest.approx(WEIGHT_N, rel=0.01)


def test_flexible_trim_balances(flexible):
    _check_balanced(*flexible)


def test_rigid_trim_balances(rigid):
    np.testing.assert_array_equal(np.asarray(hale(rigid=True).beam.stiffness),
                                  np.asarray(rigid[0].beam.stiffness))
    _check_balanced(*rigid)


def test_flexible_trim_against_seed(flexible):
    """Trim values against the seed. Our case reconstructs the seed's lost stiffness (twice
    the Patil wing, DESIGN.md §8), so agreement within 10 % is what the reconstruction supports
    (REFERENCES.md: 10-20 %); the values are reported, not tuned."""
    model, sol = flexible
    w = wing_summary(model, sol)
    # measured (this model): tip deflection 3.09 m, root bending moment 1984 N m
    assert float(w.tip_deflection) == pytest.approx(SEED_TIP_DEFLECTION_M, rel=0.10)
    assert float(w.root_bending_moment) == pytest.approx(SEED_ROOT_BENDING_N_M, rel=0.10)
    # the seed's 1865 N m matches (0.1 %) our root element's moment at its integration point,
    # half an element (0.5 m) outboard: 1867 N m; the root-node value is larger by about the
    # root shear times 0.5 m. Likely the seed's definition; 10 % for the same reason as above
    assert float(w.root_element_bending_moment) == pytest.approx(SEED_ROOT_BENDING_N_M,
                                                                  rel=0.10)
    assert 0.0 < float(w.root_bending_moment - w.root_element_bending_moment) < 200.0
    # plausible trim: a few degrees AoA, a nose-up (negative, trailing edge up) elevator and
    # a thrust equal to the induced drag (no profile drag in the VLM)
    assert 2.0 < np.rad2deg(float(sol.alpha)) < 8.0
    assert np.rad2deg(float(sol.elevator)) < 0.0
    assert float(sol.thrust) * model.n_thrust == pytest.approx(float(sol.drag_n), rel=0.05)


def _inward_lower_bound(tip_rise_m, dihedral_deg=10.0, outboard_m=4.0):
    """Least inward tip displacement (m) of an inextensible 16 m semi-wing (straight inboard,
    ``dihedral_deg`` on the outer ``outboard_m``) whose tip rises ``tip_rise_m`` above its
    reference height: among all shapes, the straight line through the root (constant slope)
    minimises it (Lagrange: the slope angle is constant wherever it is free)."""
    dih = np.deg2rad(dihedral_deg)
    y_ref = SEMI_SPAN_M - outboard_m + outboard_m * np.cos(dih)
    z_ref = outboard_m * np.sin(dih)
    theta = np.arcsin((z_ref + tip_rise_m) / SEMI_SPAN_M)
    return y_ref - SEMI_SPAN_M * np.cos(theta)


def test_drag_breakdown_of_the_trimmed_aircraft(flexible, rigid):
    # By surface and by cause, from a second steady solve on the trimmed lattice: the
    # near-field forces are the trim's (1e-9 relative: the same solve), all external forces
    # balance in wind axes (1e-6 N, the trim tolerance), the thrust along the flight path is the
    # drag, and the propellers' follower thrust (along -x of their nodes' triads) is inclined to
    # the flight path by alpha plus the local rotation of the node. The far field
    # (Trefftz plane) is printed, not asserted: the tail sits centimetres from the wing's wake,
    # where it needs a finer spanwise mesh than hale's (test_uvlm_steady, wing + tail).
    for name, (model, sol) in (("flexible", flexible), ("rigid", rigid)):
        b = drag_breakdown(model, sol, HALE_SPEED)
        near_d = float(jnp.sum(b.near_field_drag_n))
        np.testing.assert_allclose(near_d, float(sol.drag_n), rtol=1e-9)
        np.testing.assert_allclose(float(jnp.sum(b.near_field_lift_n)), float(sol.lift_n),
                                   rtol=1e-9)
        assert float(jnp.max(jnp.abs(b.wind_axes_balance))) < 1e-6
        np.testing.assert_allclose(float(b.thrust_along_flight_n), near_d, rtol=1e-6)
        np.testing.assert_allclose(float(b.weight_n), WEIGHT_N, rtol=1e-3)
        incl = np.rad2deg(np.asarray(b.thrust_inclination))
        alpha = np.rad2deg(float(sol.alpha))
        assert np.all(np.abs(incl - alpha) < 1.0)
        print(f"{name}: alpha {alpha:.3f} deg, thrust inclination {incl} deg; drag near / far "
              + ", ".join(f"{n} {float(d):.3f} / {float(f):.3f} N" for n, d, f in
                          zip(b.surface_names, b.near_field_drag_n, b.trefftz_drag_n,
                              strict=True))
              + f"; total {near_d:.3f} / {float(jnp.sum(b.trefftz_drag_n)):.3f} N")


def test_inward_tip_displacement_is_kinematically_consistent(flexible):
    """Our inward tip displacement (0.53 m) differs from the seed's 0.28 m. It is not a
    definition question of the inward value alone: for an inextensible 16 m semi-wing the seed's
    own 3.22 m tip deflection forces at least 0.43 m inward (0.33 m without dihedral), so the
    seed pair is inconsistent unless its 3.22 m is the tip height above the root including the
    0.69 m dihedral rise (then the bound is 0.27 m, met only by a nearly straight, hinge-like
    wing). We therefore check our value against the kinematics, not against 0.28 m."""
    model, sol = flexible
    w = wing_summary(model, sol)
    assert _inward_lower_bound(SEED_TIP_DEFLECTION_M) > SEED_INWARD_TIP_M + 0.1
    assert _inward_lower_bound(SEED_TIP_DEFLECTION_M, dihedral_deg=0.0) > SEED_INWARD_TIP_M
    bound = _inward_lower_bound(float(w.tip_deflection))
    # a bent (curved) wing moves inward more than the straight-line bound, by ~20-40 %
    assert bound < float(w.inward_tip_displacement) < 1.6 * bound
    # the wing is practically inextensible (EA = 1e7 N): the arc length is kept
    starboard = np.asarray(model.surfaces[0].nodes[N_WING_ELEMENTS // 2:])
    r = np.asarray(sol.q[starboard, :3])
    arc = np.sum(np.linalg.norm(np.diff(r, axis=0), axis=1))
    assert arc == pytest.approx(SEMI_SPAN_M, abs=1e-3)


def test_rigid_versus_flexible_trends(flexible, rigid):
    """The aerodynamic centre (quarter chord) lies ahead of the elastic axis (mid-chord), so
    lift twists the flexible wing nose up (wash-in): the flexible aircraft trims at a lower AoA.
    The 1e3-stiffer wing deflects ~1e3 times less; both carry the same weight."""
    (mf, sf), (mr, sr) = flexible, rigid
    wf, wr = wing_summary(mf, sf), wing_summary(mr, sr)
    assert float(sf.alpha) < float(sr.alpha) - np.deg2rad(0.3)
    assert 500.0 < float(wf.tip_deflection) / float(wr.tip_deflection) < 2000.0
    assert float(wr.inward_tip_displacement) < 1e-3
    assert float(sf.lift_n) == pytest.approx(float(sr.lift_n), rel=0.01)
    # wash-in grows outboard, moving the lift outboard: a larger root bending moment
    # (measured 1984 N m flexible, 1779 N m rigid, +11.5 %) for the same total lift
    assert 1.03 < float(wf.root_bending_moment) / float(wr.root_bending_moment) < 1.25


def _with_wing_gj(model, scale):
    k = model.beam.stiffness
    k = k.at[:N_WING_ELEMENTS, 3, 3].multiply(scale)
    return eqx.tree_at(lambda m: m.beam.stiffness, model, k)


def test_trimmed_alpha_derivative_in_wing_gj_matches_fd(flexible):
    """d(trimmed AoA)/d(ln GJ_wing) by the implicit function theorem (forward mode) against
    central finite differences of the trim (step 1 %: truncation ~1e-4 relative; the trim
    converges to ~1e-10 rad, far below the 1e-5 rad differences)."""
    model, _ = flexible
    u = jnp.asarray(HALE_SPEED)

    def alpha(scale):
        return trim(_with_wing_gj(model, scale), u).alpha

    # the jvp in a program of the test's own, compiled cheaply (one call); the differences run
    # the fixture's compiled trim
    d_ad = eqx.filter_jit(lambda s: jax.jvp(alpha, (s,), (jnp.ones_like(s),))[1],
                          compiler_options=CHEAP_COMPILE)(jnp.asarray(1.0))
    eps = 1e-2
    d_fd = (alpha(jnp.asarray(1.0 + eps)) - alpha(jnp.asarray(1.0 - eps))) / (2 * eps)
    # a stiffer wing twists less (less wash-in), so it needs more AoA
    assert float(d_ad) > 0.0
    np.testing.assert_allclose(float(d_ad), float(d_fd), rtol=2e-3)


def test_new_speed_or_python_float_does_not_recompile(flexible):
    # trim's floats are traced: a Python float, a weakly typed array and a new speed all run
    # the program the fixture compiled (its speed a jnp.asarray)
    import equinox as eqx

    from jaxsharp.coupled._static import _trim_jit

    model, sol = flexible
    n = eqx.debug.get_num_traces(_trim_jit)
    again = trim(model, HALE_SPEED)
    other = trim(model, 31.0, alpha0=0.06)
    assert eqx.debug.get_num_traces(_trim_jit) == n
    np.testing.assert_allclose(float(again.alpha), float(sol.alpha), rtol=1e-12)
    assert float(other.alpha) < float(sol.alpha)  # faster: less incidence


def test_trim_failure_is_a_clear_error(flexible):
    """At 4 m/s no AoA gives enough lift (CL ~ 20 needed): Newton cannot converge and trim
    raises (throw=True) with the residual in a message that says what to do."""
    model, _ = flexible
    with pytest.raises(RuntimeError, match="trim: Newton did not converge.*residual max-norm"):
        trim(model, jnp.asarray(4.0))


def test_trim_failure_result_code_without_throw(flexible):
    """With throw=False a non-converged trim reports its result code and residual instead of
    raising (for vmapped sweeps); throw is applied outside the compiled program."""
    model, _ = flexible
    sol = trim(model, jnp.asarray(4.0), throw=False)
    assert not bool(sol.converged)
    assert int(sol.result) in (NEWTON_MAX_STEPS_REACHED, NEWTON_NONFINITE, TRIM_IMPLAUSIBLE)
    # either the residual is large/NaN, or Newton found an unphysical root (|alpha| > 30 deg)
    assert (not float(sol.residual_norm) < 1.0) or abs(float(sol.alpha)) > TRIM_MAX_ALPHA


@pytest.mark.slow
def test_trim_max_steps_reached(flexible):
    """max_steps=1 (a new program: iteration caps are static) stops with result code 1."""
    model, _ = flexible
    sol = trim(model, jnp.asarray(HALE_SPEED), max_steps=1, throw=False)
    assert int(sol.result) == NEWTON_MAX_STEPS_REACHED
    with pytest.raises(RuntimeError, match="result 1"):
        trim(model, jnp.asarray(HALE_SPEED), max_steps=1)


@pytest.mark.slow
def test_trim_jit_matches_plain():
    """The jitted trim equals the same computation run op by op (jax.disable_jit), on a coarse
    mesh (eager execution is slow)."""
    model = hale(n_wing=8, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=1)
    u = jnp.asarray(HALE_SPEED)
    jitted = trim(model, u)
    with jax.disable_jit():
        plain = trim(model, u)
    for name in ("alpha", "elevator", "thrust"):
        np.testing.assert_allclose(float(getattr(plain, name)), float(getattr(jitted, name)),
                                   rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(np.asarray(plain.q), np.asarray(jitted.q), atol=1e-8)


@pytest.mark.slow
def test_trim_matches_newton_krylov_baseline(flexible):
    """The quasi-Newton trim and the previous Newton-Krylov trim (krylov=True) find the same
    root (the residual is the same; only the Newton steps differ)."""
    model, sol = flexible
    base = trim(model, jnp.asarray(HALE_SPEED), krylov=True, n_load_steps=4)
    for name in ("alpha", "elevator", "thrust"):
        np.testing.assert_allclose(float(getattr(base, name)), float(getattr(sol, name)),
                                   rtol=1e-6)
    np.testing.assert_allclose(np.asarray(base.q), np.asarray(sol.q), atol=1e-6)


@pytest.mark.slow
def test_trimmed_alpha_gradient_reverse_mode(flexible):
    """Reverse mode (jax.grad) of the trimmed AoA in the wing GJ equals forward mode."""
    model, _ = flexible
    u = jnp.asarray(HALE_SPEED)

    def alpha(scale):
        return trim(_with_wing_gj(model, scale), u).alpha

    g = jax.grad(alpha)(jnp.asarray(1.0))
    _, d = jax.jvp(alpha, (jnp.asarray(1.0),), (jnp.asarray(1.0),))
    np.testing.assert_allclose(float(g), float(d), rtol=1e-6)
