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
from jaxsharp.uvlm import FlowConditions, init_state, ring_vertices, uvlm_step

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


@pytest.mark.parametrize("case,te_row", [("patil", True), ("patil", False), ("hale", True)])
def test_force_map_is_transpose_of_displacement_map(case, te_row):
    """Generalized nodal forces from panel forces equal J^T F, J = d(panel points)/dq, for the
    UVLM's (M+1, N) ring-segment forces (te_row) and for (M, N) leading-segment forces."""
    def rows(m):
        return m + 1 if te_row else m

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
            r = ring_vertices(s.vertices_a)  # rows 0..M-1 leading segments, row M the TE one
            pts.append(0.5 * (r[:, :-1] + r[:, 1:])[:rows(s.vertices_a.shape[0] - 1)])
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


def test_nodal_loads_carry_the_uvlm_moment():
    """A twisting Patil wing (twist and twist rate growing along the span) in its first UVLM step
    (impulsive start: unsteady term and trailing-edge segment force large): the vertex velocities
    equal central differences of the vertex positions along q_dot, and the nodal forces and
    moments from nodal_aero_loads have the UVLM's total force and its moment about the origin
    (virtual work lumping is exact, so the beam sees the UVLM's pitching moment)."""
    model = patil_wing(n_elements=4, m_chordwise=4)
    q0 = reference_state(model.beam)
    eta = q0[:, 1] / 16.0  # 0 at the clamped root, 1 at the tip
    q = q0.at[:, 4].set(0.02 * eta)
    q_dot = jnp.zeros_like(q).at[:, 4].set(0.5 * eta).at[:, 2].set(0.3 * eta)
    lat, vel = lattice(model, q, q_dot)
    h = 1e-6
    fd = (lattice(model, q + h * q_dot)[0][0].vertices_a
          - lattice(model, q - h * q_dot)[0][0].vertices_a) / (2 * h)
    np.testing.assert_allclose(vel[0], fd, rtol=1e-7, atol=1e-9)
    u, dt = 12.0, 1.0 / (4 * 12.0)
    flow = FlowConditions(jnp.array([u, 0.0, 0.3]))
    _, loads = uvlm_step(lat, vel, flow, init_state(lat, flow, dt, 4), dt, 0.0889)
    assert loads.panel_force_a[0].shape == (5, 4, 3)  # M + 1 ring rows, N = 4 strips
    nodal = nodal_aero_loads(model.surfaces, model.beam.n_nodes, q, lat, loads.panel_force_a)
    np.testing.assert_allclose(nodal[:, :3].sum(0), loads.force_a, rtol=1e-12, atol=1e-12)
    moment = jnp.sum(jnp.cross(q[:, :3], nodal[:, :3]) + nodal[:, 3:], axis=0)
    np.testing.assert_allclose(moment, loads.moment_a, rtol=1e-11, atol=1e-10)
