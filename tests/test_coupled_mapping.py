"""Beam <-> lattice mapping: geometry, velocities by jvp, and the force map as the transpose of
the linearised displacement map (virtual work, Eq. 13 of the seed)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsharp.beam import external_forces, reference_state, zero_loads
from jaxsharp.cases import hale, patil_wing
from jaxsharp.coupled import lattice, nodal_aero_loads, surface_vertices
from jaxsharp.rotation import crv_to_dcm

KEY = jax.random.PRNGKey(7)


def _perturbed_state(model, scale=0.05):
    q0 = reference_state(model.beam)
    dq = scale * jax.random.normal(KEY, q0.shape)
    dq = dq.at[np.asarray(model.beam.clamped_nodes)].set(0.0)
    return q0 + dq


def test_reference_lattice_matches_surface():
    model = patil_wing(n_elements=8)
    surf = model.surfaces[0]
    verts = surface_vertices(surf, reference_state(model.beam), jnp.zeros(0))
    # mid-chord elastic axis on the beam, chord 1 m along +x_a, span 16 m along +y_a
    np.testing.assert_allclose(verts[0, :, 0], -0.5, atol=1e-14)
    np.testing.assert_allclose(verts[-1, :, 0], 0.5, atol=1e-14)
    np.testing.assert_allclose(verts[0, [0, -1], 1], [0.0, 16.0], atol=1e-14)


def test_rigid_rotation_of_a_node_rotates_its_chord():
    model = patil_wing(n_elements=4)
    q = reference_state(model.beam)
    psi = jnp.array([0.0, 0.3, 0.0])  # nose-up twist about +y
    q = q.at[2, 3:].set(psi)
    verts = surface_vertices(model.surfaces[0], q, jnp.zeros(0))
    chord = verts[-1, 2] - verts[0, 2]
    np.testing.assert_allclose(chord, crv_to_dcm(psi) @ jnp.array([1.0, 0.0, 0.0]), atol=1e-14)


def test_vertex_velocity_is_time_derivative():
    model = hale(n_wing=8, n_tail=4, n_fin=2, n_fuselage=4, m_chordwise=2)
    q = _perturbed_state(model)
    q_dot = jax.random.normal(jax.random.PRNGKey(3), q.shape)
    controls = jnp.array([0.1, -0.05, 0.02])
    controls_dot = jnp.array([0.3, 0.2, -0.1])
    h = 1e-6
    lat_p, _ = lattice(model, q + h * q_dot, controls=controls + h * controls_dot)
    lat_m, _ = lattice(model, q - h * q_dot, controls=controls - h * controls_dot)
    _, vel = lattice(model, q, q_dot, controls, controls_dot)
    for sp, sm, v in zip(lat_p, lat_m, vel, strict=True):
        fd = (sp.vertices_a - sm.vertices_a) / (2 * h)
        np.testing.assert_allclose(v, fd, rtol=1e-7, atol=1e-8)


@pytest.mark.parametrize("case", ["patil", "hale"])
def test_force_map_is_transpose_of_displacement_map(case):
    """Generalized nodal forces from panel forces equal J^T F, J = d(panel points)/dq."""
    if case == "patil":
        model = patil_wing(n_elements=6)
    else:
        model = hale(n_wing=8, n_tail=4, n_fin=2, n_fuselage=4, m_chordwise=2)
    q = _perturbed_state(model)
    controls = jnp.zeros(model.n_controls)

    def panel_points(q_):
        lat, _ = lattice(model, q_, controls=controls)
        pts = []
        for s in lat:
            v = s.vertices_a
            quarter = 0.75 * v[:-1] + 0.25 * v[1:]
            pts.append(0.5 * (quarter[:, :-1] + quarter[:, 1:]))
        return tuple(pts)

    pts, vjp = jax.vjp(panel_points, q)
    forces = tuple(jax.random.normal(jax.random.PRNGKey(i), p.shape) for i, p in enumerate(pts))
    (q_bar,) = vjp(forces)
    lat, _ = lattice(model, q, controls=controls)
    nodal_a = nodal_aero_loads(model.surfaces, model.beam.n_nodes, q, lat, forces)
    loads = zero_loads(model.beam)
    loads = type(loads)(nodal_a, loads.follower, loads.distributed_a, loads.gravity_a)
    generalized = external_forces(model.beam, loads, q)
    np.testing.assert_allclose(generalized, q_bar, rtol=1e-11, atol=1e-11)
    # the total force is conserved by the lumping
    np.testing.assert_allclose(nodal_a[:, :3].sum(0), sum(f.sum((0, 1)) for f in forces),
                               rtol=1e-12)


def test_attach_rejects_node_off_chord_line():
    from jaxsharp.coupled import attach_surface
    from jaxsharp.uvlm import Surface

    model = patil_wing(n_elements=4)
    verts = np.asarray(model.surfaces[0].offsets_a) + np.asarray(
        model.beam.node_positions_a)[None]
    verts[..., 2] += 0.3  # lift the whole surface 0.3 m above the beam
    with pytest.raises(ValueError, match="off the chord line"):
        attach_surface(model.beam, Surface(jnp.asarray(verts)), np.arange(5))
