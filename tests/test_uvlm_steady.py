"""Steady VLM: lift slopes (Helmbold, lifting line), induced drag, wake length, derivatives."""

import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import finite_difference_jvp

from jaxsharp import uvlm

REF = json.loads((pathlib.Path(__file__).parent / "data" / "uvlm_references.json").read_text())
ALPHA = jnp.asarray(0.02)
WAKE_L = jnp.asarray(1e4)


def rect(ar, m=4, n=16, spacing="half_cosine"):
    """Mirrored rectangular semi-wing of chord 1 and aspect ratio ``ar`` (full wing)."""
    return uvlm.build_surface(jnp.zeros(3), 1.0, jnp.asarray(ar / 2.0), m, n, mirror=True,
                              spanwise_spacing=spacing)


def elliptic(ar, m=4, n=32):
    """Mirrored elliptic semi-wing, root chord 1: AR = 8 b_half / (pi c0)."""
    return uvlm.build_surface(jnp.zeros(3), 1.0, jnp.asarray(ar * np.pi / 8.0), m, n,
                              mirror=True, elliptic=True, reference_chord_fraction=0.25)


def cl_alpha(surface, alpha=ALPHA):
    r = uvlm.steady_aero((surface,), 1.0, alpha, 1.0, wake_length=WAKE_L)
    return float(r.cl) / float(alpha), r


@pytest.mark.parametrize("ar", [4, 8, 16])
def test_rectangular_lift_slope_vs_helmbold(ar):
    """M x N = 4 x 16 per semi-span (cosine towards the tip): the VLM lies 4-6 % below Helmbold
    (lifting-surface results for rectangular plates lie a few % below Helmbold's formula, which
    is exact for elliptic loading only); tolerance band -7 % .. -2 %. The refinement study
    (slow test) shows the converged values 1-2 % lower still and monotone."""
    ref = REF["helmbold_lift_slope_per_rad"][str(ar)]
    val, _ = cl_alpha(rect(ar))
    err = val / ref - 1.0
    assert -0.07 < err < -0.02, (val, ref, err)


@pytest.mark.slow
@pytest.mark.parametrize("ar", [4, 8, 16])
def test_rectangular_lift_slope_convergence(ar):
    ref = REF["helmbold_lift_slope_per_rad"][str(ar)]
    vals = [cl_alpha(rect(ar, m, n, "uniform"))[0] for m, n in [(4, 16), (8, 32), (16, 64)]]
    d1, d2 = vals[0] - vals[1], vals[1] - vals[2]
    assert d1 > 0 and d2 > 0 and d2 < 0.7 * d1  # monotone, converging
    extrap = vals[2] - d2**2 / (d1 - d2)  # Aitken
    assert -0.10 < extrap / ref - 1.0 < -0.03, (vals, extrap, ref)


def test_2d_limit():
    """A 1e4-chord span with one spanwise panel (mirrored) is 2-D: CL_alpha = 2 pi, exactly for a
    flat plate with the 1/4-3/4 rule at any M; tolerance 2e-3 for the residual 3-D effect
    (~ c / span) and the inclined wake."""
    s = uvlm.build_surface(jnp.zeros(3), 1.0, 5e3, 4, 1, mirror=True)
    val, _ = cl_alpha(s)
    assert abs(val / REF["thin_airfoil_lift_slope_per_rad"]["value"] - 1) < 2e-3


def test_elliptic_wing_lift_slope_and_induced_drag():
    """Elliptic AR 8, 4 x 32 panels per semi-span: CL_alpha lies below lifting line
    2 pi AR/(AR+2) = 5.027 by the lifting-surface effect (expect -3 .. -6 %; Helmbold's low-AR
    correction 4.906 is within 3 %), and the span efficiency e = CL^2/(pi AR CDi) is 1 within
    2.5 % (the discrete tip loading gives e slightly above 1, converging as 1/N: 1.015 at N=32,
    1.009 at N=64)."""
    ar_nominal = 8.0
    s = elliptic(ar_nominal)
    val, r = cl_alpha(s)
    area = 2.0 * float(r.reference_area)
    ar = (2 * float(s.vertices_a[0, -1, 1])) ** 2 / area  # AR of the discretised planform
    ll = 2 * np.pi * ar / (ar + 2)
    helm = 2 * np.pi * ar / (2 + np.sqrt(ar**2 + 4))
    assert -0.06 < val / ll - 1 < -0.03, (val, ll)
    assert abs(val / helm - 1) < 0.03
    e = float(r.cl) ** 2 / (np.pi * ar * float(r.cdi))
    assert abs(e - REF["elliptic_lifting_line"]["span_efficiency"]) < 0.025, e


def test_wake_length_independence():
    """AR 8 (span 8 chords): horseshoe wakes of 2.5, 10 and 100 spans give the lift of a 1e4-chord
    wake to 2e-3, 2e-4 and 2e-6: the closing vortex's effect decays like (b / L)^2 (measured
    1.8e-3, 1.1e-4, 1.1e-6), so results are independent of the wake once it is long."""
    s = rect(8)
    cls = [float(uvlm.steady_aero((s,), 1.0, ALPHA, 1.0, wake_length=jnp.asarray(L)).cl)
           for L in [20.0, 80.0, 800.0, 1e4]]
    errs = [abs(c / cls[-1] - 1) for c in cls[:-1]]
    assert errs[0] < 2e-3 and errs[1] < 2e-4 and errs[2] < 2e-6, errs
    assert errs[0] > errs[1] > errs[2]


def test_lone_wing_equals_mirrored_semi_wing():
    half = rect(4, 4, 8, "uniform")
    full = uvlm.build_surface(jnp.array([0.0, -2.0, 0.0]), 1.0, 4.0, 4, 16)
    a = uvlm.steady_aero((half,), 1.0, ALPHA, 1.0, wake_length=WAKE_L)
    b = uvlm.steady_aero((full,), 1.0, ALPHA, 1.0, wake_length=WAKE_L)
    np.testing.assert_allclose(float(a.cl), float(b.cl), rtol=1e-10)
    np.testing.assert_allclose(float(a.cdi), float(b.cdi), rtol=1e-8)
    np.testing.assert_allclose(np.asarray(b.circulation[0][:, 8:]),
                               np.asarray(a.circulation[0]), rtol=1e-9)


def test_steady_derivatives_vs_fd():
    """d(cl, cdi, circulation)/d(vertices, alpha) by jvp equals central finite differences."""
    s = rect(4, 2, 4, "uniform")

    @jax.jit
    def f(v, alpha):
        r = uvlm.steady_aero((s.with_vertices(v),), 1.0, alpha, 1.0, wake_length=WAKE_L,
                             core_radius=1e-3)
        return r.cl, r.cdi, r.circulation[0], r.loads.panel_force_a[0]

    # The core radius must exceed the FD step: on a straight wing, segment midpoints lie on the
    # extensions of collinear neighbours, where the regularised velocity is smooth only on the
    # core scale (with rc = 1e-6 and eps = 1e-6 FD sees the core's curvature, not the slope).
    # The root of a mirrored semi-wing stays on the symmetry plane (a wing on a wall): moving it
    # off splits each root segment from its image, a core-scale singularity, so the tangent
    # keeps the root's y fixed.
    t_v = jax.random.normal(jax.random.PRNGKey(7), s.vertices_a.shape)
    t_v = t_v.at[:, 0, 1].set(0.0)
    tangents = (t_v, jnp.asarray(0.3))
    _, jvp = jax.jvp(f, (s.vertices_a, ALPHA), tangents)
    fd = finite_difference_jvp(f, (s.vertices_a, ALPHA), tangents, eps=1e-6)
    # tolerance: FD truncation and round-off with eps = 1e-6 on O(1) quantities
    for x, y in zip(jvp, fd, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-9)


def test_control_surface_linear_matches_nonlinear_at_small_deflection():
    """A 25 %-chord flap over the outer half: the linear (normal-rotation) model's lift
    increment matches the nonlinear (rotated panels) one to O(alpha, delta) (3 % at
    alpha = 0.02, delta = 0.01: the displaced collocation points and trailing edge)."""
    delta = jnp.asarray(0.01)

    def wing(linear):
        cs = uvlm.ControlSurface(0.75, (0.5, 1.0), delta, linear=linear)
        return uvlm.build_surface(jnp.zeros(3), 1.0, jnp.asarray(2.0), 4, 16, mirror=True,
                                  spanwise_spacing="half_cosine", controls=(cs,))

    base = float(uvlm.steady_aero((rect(4),), 1.0, ALPHA, 1.0, wake_length=WAKE_L).cl)
    lin = float(uvlm.steady_aero((wing(True),), 1.0, ALPHA, 1.0, wake_length=WAKE_L).cl)
    nl = float(uvlm.steady_aero((wing(False),), 1.0, ALPHA, 1.0, wake_length=WAKE_L).cl)
    assert lin > base and nl > base  # trailing edge down adds lift
    assert abs((lin - base) / (nl - base) - 1) < 0.03


# ------------------------------------------------------------------------------------------------
# Far field (Trefftz plane) against the near field (Kutta-Joukowski on the bound vortices)
# ------------------------------------------------------------------------------------------------


def _near_and_far(surfaces, alpha=0.1, core_radius=1e-6):
    u = jnp.array([np.cos(alpha), 0.0, np.sin(alpha)])
    gam, _, _, loads = uvlm.steady_solve(surfaces, uvlm.FlowConditions(u), 1.0,
                                         wake_length=jnp.asarray(3e4),
                                         core_radius=jnp.asarray(core_radius))
    return loads, uvlm.trefftz_plane(surfaces, gam, u, 1.0)


def test_trefftz_plane_matches_the_near_field_on_single_wings():
    """Momentum in the far field and Kutta-Joukowski on the bound lattice are two discretisations
    of the same induced drag: on single wings, flat or not (elliptic AR 8, rectangular AR 8,
    AR 32 with 10 deg dihedral, parabolic bending and linear twist), they agree within 0.5 %
    in drag and 0.2 % in lift (measured 0.09-0.45 % and 0.05-0.09 %), and the far-field span
    efficiency of the elliptic wing is 1 within 2.5 % (lifting line, REFERENCES.md). A mirrored
    semi-wing gives half the whole wing's far-field forces (1e-8)."""
    v = uvlm.build_surface(jnp.zeros(3), 1.0, jnp.asarray(16.0), 4, 32, mirror=True).vertices_a
    th = 0.1 * v[..., 1] / 16.0
    wings = {
        "elliptic AR 8": elliptic(8.0), "rectangle AR 8": rect(8),
        "dihedral": uvlm.Surface(v.at[..., 2].set(v[..., 1] * np.sin(0.17)).at[..., 1].set(
            v[..., 1] * np.cos(0.17)), mirror=True),
        "bent": uvlm.Surface(v.at[..., 2].add(0.01 * v[..., 1] ** 2), mirror=True),
        "twisted": uvlm.Surface(v.at[..., 0].set(0.25 + (v[..., 0] - 0.25) * jnp.cos(th)).at[
            ..., 2].set(-(v[..., 0] - 0.25) * jnp.sin(th)), mirror=True)}
    for name, s in wings.items():
        near, far = _near_and_far((s,))
        d, lift = float(far.drag_n / near.drag), float(far.lift_n / near.lift)
        print(f"{name}: far / near drag {d:.5f}, lift {lift:.6f}")
        assert abs(d - 1) < 5e-3 and abs(lift - 1) < 2e-3, name
    near, far = _near_and_far((elliptic(8.0),))
    s = elliptic(8.0)
    area = 2.0 * float(jnp.sum(uvlm.panel_areas(s.vertices_a)))
    ar = (2 * float(s.vertices_a[0, -1, 1])) ** 2 / area
    q_s = 0.5 * area
    e = (float(far.lift_n) * 2 / q_s) ** 2 / (np.pi * ar * float(far.drag_n) * 2 / q_s)
    assert abs(e - REF["elliptic_lifting_line"]["span_efficiency"]) < 0.025, e
    half = rect(4, 4, 8, "uniform")
    full = uvlm.build_surface(jnp.array([0.0, -2.0, 0.0]), 1.0, 4.0, 4, 16)
    (_, a), (_, b) = _near_and_far((half,)), _near_and_far((full,))
    np.testing.assert_allclose([2 * float(a.drag_n), 2 * float(a.lift_n)],
                               [float(b.drag_n), float(b.lift_n)], rtol=1e-8)


def test_trefftz_plane_with_a_tail_in_the_wing_wake_converges_to_the_near_field():
    """Wing (AR 32) and tail (span 5 m) 9.5 m behind it, 6 cm above the wing's straight wake (the
    hale geometry at its trim angle): the far field sums point vortices of two nearly coincident
    sheets, which is accurate only once the spanwise spacing is below their separation. With 16
    wing strips it is 2 % off the near field; refining the spanwise mesh 8 times brings it
    within 0.1 % (measured 1.9 %, 0.02 %), while the near field moves by 0.4 %: the near-field
    drag is the robust one (it is what the trim balances)."""
    alpha = 0.09
    z_tail = 10.0 * np.tan(alpha) + 0.06
    ratios, near_d = [], []
    for k in (1, 8):
        w = uvlm.build_surface(jnp.zeros(3), 1.0, jnp.asarray(16.0), 2, 16 * k, mirror=True)
        t = uvlm.build_surface(jnp.array([9.5, 0.0, z_tail]), 1.0, jnp.asarray(2.5), 2, 4 * k,
                               mirror=True)
        near, far = _near_and_far((w, t), alpha, core_radius=1e-4)  # hale's core
        ratios.append(float(far.drag_n / near.drag))
        near_d.append(float(near.drag))
    print(f"wing + tail: far / near drag {ratios}")
    assert abs(ratios[0] - 1) > 0.01
    assert abs(ratios[1] - 1) < 1e-3
    assert abs(near_d[1] / near_d[0] - 1) < 0.01


def test_trefftz_drag_derivative_matches_finite_differences():
    """d(far-field drag, lift)/d(alpha, vertices) through the steady solve: jvp against central
    differences (rtol 1e-6, eps 1e-6 on O(1e-2) quantities)."""
    s = rect(4, 2, 4, "uniform")

    @jax.jit
    def f(v, alpha):
        u = jnp.stack([jnp.cos(alpha), 0.0, jnp.sin(alpha)])
        surf = (s.with_vertices(v),)
        gam, _, _, _ = uvlm.steady_solve(surf, uvlm.FlowConditions(u), 1.0, wake_length=WAKE_L,
                                         core_radius=1e-3)
        far = uvlm.trefftz_plane(surf, gam, u, 1.0)
        return far.drag_n, far.lift_n

    t_v = jax.random.normal(jax.random.PRNGKey(3), s.vertices_a.shape).at[:, 0, 1].set(0.0)
    tangents = (t_v, jnp.asarray(0.3))
    _, jvp = jax.jvp(f, (s.vertices_a, ALPHA), tangents)
    fd = finite_difference_jvp(f, (s.vertices_a, ALPHA), tangents, eps=1e-6)
    for x, y in zip(jvp, fd, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-10)


def test_trefftz_plane_bad_input():
    s = rect(4, 2, 4, "uniform")
    with pytest.raises(ValueError, match="circulation arrays"):
        uvlm.trefftz_plane((s,), (), jnp.array([1.0, 0.0, 0.0]), 1.0)
