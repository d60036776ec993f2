"""Lattice builder (twist, dihedral, sweep, controls) and input validation."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxsharp import uvlm


def test_builder_geometry():
    s = uvlm.build_surface(jnp.array([1.0, 0.0, 0.5]), 2.0, 8.0, 4, 8, twist=0.1,
                           dihedral=0.2, sweep=0.3, taper=0.5, reference_chord_fraction=0.25)
    v = np.asarray(s.vertices_a)
    assert v.shape == (5, 9, 3)
    chord_root = np.linalg.norm(v[-1, 0] - v[0, 0])
    chord_tip = np.linalg.norm(v[-1, -1] - v[0, -1])
    np.testing.assert_allclose([chord_root, chord_tip], [2.0, 1.0], rtol=1e-12)
    # twist: nose up about the (dihedral-tilted) span axis, so in the x-z plane the root chord
    # is inclined by atan(tan(twist) cos(dihedral))
    te_minus_le = v[-1, 0] - v[0, 0]
    np.testing.assert_allclose(np.arctan2(-te_minus_le[2], te_minus_le[0]),
                               np.arctan(np.tan(0.1) * np.cos(0.2)), rtol=1e-12)
    # quarter-chord reference line: root at root_a, tip raised by dihedral and swept aft
    q = v[0] + 0.25 * (v[-1] - v[0])
    np.testing.assert_allclose(q[0], [1.0, 0.0, 0.5], atol=1e-12)
    d = q[-1] - q[0]
    np.testing.assert_allclose(np.arctan2(d[2], d[1]), 0.2, rtol=1e-12)
    np.testing.assert_allclose(d[0], 8.0 * np.tan(0.3), rtol=1e-12)
    geo = uvlm.ring_geometry(s)
    assert np.all(np.asarray(geo.normal_a)[..., 2] > 0.9)  # upward normals for a +y grid
    np.testing.assert_allclose(float(jnp.sum(geo.area)),
                               float(jnp.sum(uvlm.panel_areas(s.vertices_a))), rtol=1e-2)


def test_nonlinear_flap_rotates_trailing_edge_about_hinge():
    cs = uvlm.ControlSurface(0.75, (0.5, 1.0), jnp.asarray(0.2))
    s = uvlm.build_surface(jnp.zeros(3), 1.0, 4.0, 4, 8, controls=(cs,))
    v = np.asarray(s.vertices_a)
    # stations 4..8 (eta >= 0.5) deflected: TE down by sin(0.2) * 0.25, chord length kept
    np.testing.assert_allclose(v[-1, 4:, 2], -0.25 * np.sin(0.2), rtol=1e-12)
    np.testing.assert_allclose(v[-1, :4, 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(v[-1, 4:] - v[-2, 4:], axis=-1), 0.25,
                               rtol=1e-12)
    lin = uvlm.build_surface(jnp.zeros(3), 1.0, 4.0, 4, 8,
                             controls=(uvlm.ControlSurface(0.75, (0.5, 1.0), jnp.asarray(0.2),
                                                           linear=True),))
    rot = np.asarray(lin.normal_rotation)
    np.testing.assert_allclose(rot[-1, 4:], 0.2)
    np.testing.assert_allclose(rot[-1, 3], 0.1)  # the panel across the range end: half
    np.testing.assert_allclose(rot[:-1], 0.0)
    n = np.asarray(uvlm.ring_geometry(lin).normal_a)
    np.testing.assert_allclose(n[-1, 5], [np.sin(0.2), 0.0, np.cos(0.2)], atol=1e-12)


def test_validation_errors():
    good = uvlm.build_surface(jnp.zeros(3), 1.0, 2.0, 2, 2).vertices_a
    with pytest.raises(ValueError, match=r"vertices_a must have shape \(M\+1, N\+1, 3\)"):
        uvlm.Surface(jnp.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        uvlm.Surface(good.at[0, 0, 0].set(jnp.nan))
    with pytest.raises(ValueError, match="zero chordwise edge"):
        uvlm.Surface(good.at[1, 1].set(good[0, 1]))
    with pytest.raises(ValueError, match="float64"):
        uvlm.Surface(good.astype(jnp.float32))
    with pytest.raises(ValueError, match="chord must be > 0"):
        uvlm.build_surface(jnp.zeros(3), 0.0, 2.0, 2, 2)
    with pytest.raises(ValueError, match="span must be > 0"):
        uvlm.build_surface(jnp.zeros(3), 1.0, -1.0, 2, 2)
    with pytest.raises(ValueError, match="panel counts"):
        uvlm.build_surface(jnp.zeros(3), 1.0, 1.0, 0, 2)
    with pytest.raises(ValueError, match="spanwise_spacing"):
        uvlm.build_surface(jnp.zeros(3), 1.0, 1.0, 2, 2, spanwise_spacing="log")
    with pytest.raises(ValueError, match="hinge_chord_fraction"):
        uvlm.ControlSurface(1.2, (0.0, 1.0), jnp.asarray(0.1))
    with pytest.raises(ValueError, match="normal_rotation"):
        uvlm.Surface(good, normal_rotation=jnp.zeros((3, 3)))
    s = uvlm.Surface(good)
    with pytest.raises(ValueError, match="lattice_velocity_a"):
        uvlm.steady_solve((s,), uvlm.FlowConditions(jnp.array([1.0, 0, 0])), 1.0,
                          lattice_velocity_a=(jnp.zeros((2, 2, 3)),))
    with pytest.raises(ValueError, match="m_wake"):
        uvlm.init_state((s,), uvlm.FlowConditions(jnp.array([1.0, 0, 0])), 0.1, 0)
    with pytest.raises(ValueError, match="non-empty tuple"):
        uvlm.steady_aero((), 1.0, 0.1, 1.0)
