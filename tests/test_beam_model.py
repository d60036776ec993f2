"""Beam model, builders, validation and energies: invariances, closed forms, AD vs FD, transforms.

Energies are jitted once per mesh (small meshes, 4-6 elements) to keep compile time low.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import check_transforms, finite_difference_jvp

from jaxsharp import beam
from jaxsharp import rotation as rot

KEY = jax.random.PRNGKey(7)


def _section():
    stiff = jnp.array(np.diag([3e3, 2e3, 1.5e3, 40.0, 60.0, 90.0]))
    stiff = stiff.at[3, 4].set(5.0).at[4, 3].set(5.0)  # a composite (twist-bend) coupling
    mass = beam.section_mass(1.3, jnp.array([0.04, 0.01, 0.03]), cg_b=(0.0, 0.05, -0.02))
    return stiff, mass


def _kinked_structure():
    """A cantilever with a kink (dihedral) and a branch sharing a node, plus two lumped masses."""
    stiff, mass = _section()
    a = beam.straight_beam((0, 0, 0), (0, 2, 0), 2, stiff, mass, y_b_direction_a=(-1, 0, 0))
    b = beam.straight_beam((0, 2, 0), (0, 3, 0.5), 2, stiff, mass, y_b_direction_a=(-1, 0, 0))
    c = beam.straight_beam((0, 2, 0), (1.0, 2, 0), 1, stiff, mass, y_b_direction_a=(0, 0, 1))
    model = beam.join_beams(a, b, c, clamped_nodes=(0,))
    return beam.add_lumped_masses(model, (3, 5), jnp.array([2.0, 0.5]),
                                  offset_a=jnp.array([[0.1, 0.0, -0.2], [0.0, 0.3, 0.1]]),
                                  inertia=jnp.stack([jnp.diag(jnp.array([0.1, 0.2, 0.3])),
                                                     0.05 * jnp.eye(3)]))


def _random_state(model, key, scale=0.3):
    k1, k2 = jax.random.split(key)
    q = beam.reference_state(model)
    dq = jax.random.normal(k1, q.shape)
    return q + scale * dq, jax.random.normal(k2, q.shape)


def _random_loads(model, key):
    k = jax.random.split(key, 4)
    n, e = model.n_nodes, model.n_elements
    return beam.BeamLoads(jax.random.normal(k[0], (n, 6)), jax.random.normal(k[1], (n, 6)),
                          jax.random.normal(k[2], (e, 6)), jax.random.normal(k[3], (3,)))


# ------------------------------------------------------------------------------------------------
# Builders and validation
# ------------------------------------------------------------------------------------------------


def test_straight_beam_and_patil_frames():
    m = beam.patil_wing_beam(4)
    np.testing.assert_allclose(m.node_positions_a[:, 1], np.linspace(0, 16, 5))
    f = np.asarray(m.element_frames_ab[0])
    # x_b = y_a (span), y_b = -x_a (forward), z_b = z_a (up): right handed
    np.testing.assert_allclose(f, np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]]), atol=1e-15)
    assert np.linalg.det(f) == pytest.approx(1.0)
    assert m.clamped_nodes == (0,)
    s = np.asarray(m.stiffness[0])
    assert s[4, 4] == 2e4 and s[5, 5] == 4e6 and s[3, 3] == 1e4  # flap about y_b, edge about z_b


def test_arc_builder_is_the_45_degree_bend():
    stiff, mass = _section()
    m = beam.arc_beam((100, 0, 0), (0, 0, 0), (0, 0, -1), np.pi / 4, 8, stiff, mass)
    np.testing.assert_allclose(m.node_positions_a[-1], [29.289321881, 70.710678119, 0], atol=1e-8)
    np.testing.assert_allclose(np.linalg.norm(m.node_positions_a - jnp.array([100.0, 0, 0]),
                                              axis=1), 100.0)
    # x_b along each chord, z_b normal to the plane
    np.testing.assert_allclose(np.abs(m.element_frames_ab[:, 2, 2]), 1.0)


def test_join_beams_shares_nodes_and_keeps_lumped_masses():
    m = _kinked_structure()
    assert m.n_nodes == 6 and m.n_elements == 5
    en = np.asarray(m.element_nodes)
    assert (en == [[0, 1], [1, 2], [2, 3], [3, 4], [2, 5]]).all()
    assert m.lumped_nodes == (3, 5)
    assert m.clamped_nodes == (0,)


def test_index_array_is_hashable_and_shared_meshes_do_not_retrace():
    m1, m2 = beam.patil_wing_beam(4), beam.patil_wing_beam(4, gj=1.5e4)
    assert m1.element_nodes is not m2.element_nodes
    assert hash(m1.element_nodes) == hash(m2.element_nodes) and m1.element_nodes == m2.element_nodes
    assert isinstance(m1.element_nodes[:, 0] == m1.element_nodes[:, 1], np.ndarray)

    @eqx.filter_jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def energy(model, q):
        return beam.strain_energy(model, q)

    s = m1.node_positions_a[:, 1]
    q = beam.reference_state(m1).at[:, 4].set(0.01 * s)  # pure twist (about y_a = x_b)
    assert float(energy(m2, q)) == pytest.approx(1.5 * float(energy(m1, q)), rel=1e-12)


def _valid_args():
    stiff, mass = _section()
    x = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    frames = np.broadcast_to(np.eye(3), (2, 3, 3))
    return dict(node_positions_a=x, element_frames_ab=frames,
                stiffness=jnp.broadcast_to(stiff, (2, 6, 6)),
                mass=jnp.broadcast_to(mass, (2, 6, 6)), element_nodes=np.array([[0, 1], [1, 2]]))


@pytest.mark.parametrize("change, field", [
    (dict(node_positions_a=np.zeros((3, 2))), "node_positions_a"),
    (dict(stiffness=jnp.zeros((2, 6, 6))), "stiffness"),
    (dict(stiffness=jnp.broadcast_to(-jnp.eye(6), (2, 6, 6))), "stiffness"),
    (dict(stiffness=jnp.broadcast_to(jnp.eye(6).at[0, 1].set(0.5), (2, 6, 6))), "stiffness"),
    (dict(mass=jnp.broadcast_to(-jnp.eye(6), (2, 6, 6))), "mass"),
    (dict(mass=jnp.ones((3, 6, 6))), "mass"),
    (dict(element_nodes=np.array([[0, 1], [1, 3]])), "element_nodes"),
    (dict(element_nodes=np.array([[0, 1], [1, 1]])), "element_nodes"),
    (dict(element_nodes=np.array([[0, 1], [0, 1]])), "disconnected"),
    (dict(element_nodes=np.array([[0.0, 1], [1, 2]])), "element_nodes"),
    (dict(node_positions_a=np.array([[0.0, 0, 0], [1, 0, 0], [1, 0, 0]])), "zero length"),
    (dict(element_frames_ab=2 * np.broadcast_to(np.eye(3), (2, 3, 3))), "element_frames_ab"),
    (dict(element_frames_ab=np.broadcast_to(np.eye(3)[[1, 0, 2]], (2, 3, 3))),
     "element_frames_ab"),
    (dict(clamped_nodes=(5,)), "clamped_nodes"),
    (dict(lumped_nodes=(1,), lumped_mass=jnp.array([-1.0])), "lumped_mass"),
    (dict(lumped_nodes=(7,)), "lumped_nodes"),
])
def test_bad_input_raises_naming_the_field(change, field):
    kwargs = _valid_args() | change
    with pytest.raises(ValueError, match=field):
        beam.BeamModel(**kwargs)


def test_builder_errors():
    stiff, mass = _section()
    with pytest.raises(ValueError, match="n_elements"):
        beam.straight_beam((0, 0, 0), (1, 0, 0), 0, stiff, mass, y_b_direction_a=(0, 1, 0))
    with pytest.raises(ValueError, match="y_b_direction_a"):
        beam.straight_beam((0, 0, 0), (1, 0, 0), 2, stiff, mass, y_b_direction_a=(1, 0, 0))
    with pytest.raises(ValueError, match="stiffness"):
        beam.straight_beam((0, 0, 0), (1, 0, 0), 2, jnp.ones((3, 6, 6)), mass,
                           y_b_direction_a=(0, 1, 0))
    with pytest.raises(ValueError, match="zero length"):
        beam.straight_beam((0, 0, 0), (0, 0, 0), 2, stiff, mass, y_b_direction_a=(0, 1, 0))
    m = beam.straight_beam((0, 0, 0), (1, 0, 0), 2, stiff, mass, y_b_direction_a=(0, 1, 0))
    with pytest.raises(ValueError, match="several disconnected"):
        beam.join_beams(m, beam.straight_beam((0, 5, 0), (1, 5, 0), 2, stiff, mass,
                                              y_b_direction_a=(0, 1, 0)), clamped_nodes=())
    with pytest.raises(ValueError, match="no clamped node"):
        beam.join_beams(m, beam.straight_beam((0, 5, 0), (1, 5, 0), 2, stiff, mass,
                                              y_b_direction_a=(0, 1, 0), clamped_nodes=()))
    with pytest.raises(ValueError, match="distributed_a"):
        beam.check_loads(m, beam.BeamLoads(jnp.zeros((3, 6)), jnp.zeros((3, 6)),
                                           jnp.zeros((3, 6)), jnp.zeros(3)))


# ------------------------------------------------------------------------------------------------
# Energies: invariances and closed forms
# ------------------------------------------------------------------------------------------------

_energy = jax.jit(beam.strain_energy)
_internal = jax.jit(beam.internal_forces)
_kinetic = jax.jit(beam.kinetic_energy)
_residual = jax.jit(beam.static_residual)
_tangent = jax.jit(beam.tangent_stiffness)
_mass = jax.jit(beam.mass_matrix)
_strains = jax.jit(beam.element_strains)
_external = jax.jit(beam.external_forces)


def test_reference_state_is_stress_free_and_rigid_motions_are_strain_free():
    model = _kinked_structure()
    q = beam.reference_state(model)
    assert abs(float(_energy(model, q))) < 1e-24  # roundoff of the stress-free subtraction
    # a large rigid rotation + translation of the whole (kinked, branched) structure
    psi = jnp.array([0.7, -1.9, 2.2])
    c = rot.crv_to_dcm(psi)
    r = model.node_positions_a @ c.T + jnp.array([1.0, -2.0, 3.0])
    q_rigid = jnp.concatenate([r, jnp.broadcast_to(psi, r.shape)], 1)
    strains = _strains(model, q_rigid)
    np.testing.assert_allclose(strains, 0.0, atol=1e-14)  # objectivity
    np.testing.assert_allclose(_internal(model, q_rigid), 0.0, atol=1e-10)


def test_constant_curvature_and_extension_strains():
    """Uniform twist / bending / stretch states give the exact strains of the element formula."""
    stiff, mass = _section()
    model = beam.straight_beam((0, 0, 0), (2, 0, 0), 4, stiff, mass, y_b_direction_a=(0, 1, 0))
    s = model.node_positions_a[:, 0]
    kappa = 0.3
    q = jnp.concatenate([1.01 * model.node_positions_a,
                         jnp.stack([kappa * s, 0 * s, 0 * s], 1)], 1)  # twist + 1 % stretch
    e = _strains(model, q)
    np.testing.assert_allclose(e[:, 3], kappa, rtol=1e-13)
    np.testing.assert_allclose(e[:, 0], 0.01, rtol=1e-12)
    np.testing.assert_allclose(e[:, [1, 2, 4, 5]], 0.0, atol=1e-14)
    # strain energy of a uniform state = L/2 eps S eps
    eps = e[0]
    assert float(_energy(model, q)) == pytest.approx(float(0.5 * 2.0 * eps @ stiff @ eps),
                                                     rel=1e-12)


def test_kinetic_energy_rigid_motions_closed_form():
    """Translation: 1/2 m_tot v^2; rotation of a straight beam about z_a through its root:
    1/2 w^2 (m L^3 / 3 + I_zz L) (two-point Gauss is exact for the quadratic velocity field)."""
    m_l, i_zz, span = 0.75, 0.099, 16.0
    model = beam.patil_wing_beam(4)
    q, zero = beam.reference_state(model), jnp.zeros((model.n_nodes, 6))
    v = jnp.array([1.0, -2.0, 0.5])
    assert float(_kinetic(model, q, zero, v, jnp.zeros(3))) == pytest.approx(
        0.5 * m_l * span * float(v @ v), rel=1e-13)
    w = 0.3
    expected = 0.5 * w**2 * (m_l * span**3 / 3 + i_zz * span)
    assert float(_kinetic(model, q, zero, jnp.zeros(3), jnp.array([0, 0, w]))) == pytest.approx(
        expected, rel=1e-13)


def test_kinetic_energy_moving_frame_equals_relative_velocity_field():
    """T(q, q_dot, v_a, w_a) = T(q, q_dot + rigid field of (v_a, w_a), 0, 0) for a deformed,
    kinked structure with CG offsets and lumped masses: R_dot += v + w x R and the nodal angular
    velocity += w (psi_dot += T^-1 C^T w)."""
    model = _kinked_structure()
    q, q_dot = _random_state(model, KEY)
    v, w = jnp.array([0.3, -1.2, 0.7]), jnp.array([0.4, 0.2, -0.9])
    psi = q[:, 3:]
    dpsi = jax.vmap(lambda p: rot.crv_tangent_inv(p) @ rot.crv_to_dcm(p).T @ w)(psi)
    rigid = jnp.concatenate([v + jnp.cross(w, q[:, :3]), dpsi], 1)
    t1 = _kinetic(model, q, q_dot, v, w)
    t2 = _kinetic(model, q, q_dot + rigid, jnp.zeros(3), jnp.zeros(3))
    assert float(t1) == pytest.approx(float(t2), rel=1e-12)


# ------------------------------------------------------------------------------------------------
# Derivatives against finite differences and jax
# ------------------------------------------------------------------------------------------------


def test_internal_forces_are_the_gradient_of_the_strain_energy():
    model = _kinked_structure()
    q, dq = _random_state(model, KEY)
    fd = finite_difference_jvp(lambda qq: _energy(model, qq), (q,), (dq,), eps=1e-6)
    ad = jnp.sum(_internal(model, q) * dq)
    assert float(ad) == pytest.approx(float(fd), rel=1e-7)  # FD truncation O(eps^2)


def test_tangent_matches_jacfwd_and_finite_differences_of_the_residual():
    """All load types (dead/follower forces and moments, distributed, gravity on CG offsets and
    lumped masses) at a deformed state."""
    model = _kinked_structure()
    loads = _random_loads(model, jax.random.PRNGKey(3))
    q, dq = _random_state(model, KEY)
    k = np.asarray(_tangent(model, loads, q))
    jac = np.asarray(jax.jit(jax.jacfwd(lambda qq: beam.static_residual(model, loads, qq)))(q))
    jac = jac.reshape(k.shape)
    np.testing.assert_allclose(k, jac, rtol=1e-12, atol=1e-10 * np.abs(k).max())
    fd = finite_difference_jvp(lambda qq: _residual(model, loads, qq), (q,), (dq,), eps=1e-6)
    np.testing.assert_allclose(k @ np.asarray(dq).ravel(), np.asarray(fd).ravel(), rtol=1e-6,
                               atol=1e-7 * np.abs(fd).max())


def test_residual_is_internal_minus_external():
    model = _kinked_structure()
    loads = _random_loads(model, jax.random.PRNGKey(4))
    q, _ = _random_state(model, KEY)
    np.testing.assert_allclose(_residual(model, loads, q),
                               _internal(model, q) - _external(model, loads, q), atol=1e-11)


def test_external_force_totals():
    """Gravity: total force = total mass g; distributed loads: total = sum f L; dead nodal
    forces unchanged by rotation; follower force rotates with the node."""
    model = _kinked_structure()
    lengths = np.asarray(beam.element_lengths(model))
    m_total = float(jnp.sum(model.mass[:, 0, 0] * lengths) + jnp.sum(model.lumped_mass))
    g = jnp.array([0.0, 0.0, -9.81])
    z = beam.zero_loads(model)
    q, _ = _random_state(model, KEY)
    f = _external(model, beam.BeamLoads(z.dead_a, z.follower, z.distributed_a, g), q)
    np.testing.assert_allclose(jnp.sum(f[:, :3], 0), m_total * g, rtol=1e-13)
    d = jnp.ones((model.n_elements, 6)) * jnp.array([1.0, 2.0, 3.0, 0, 0, 0])
    f = _external(model, beam.BeamLoads(z.dead_a, z.follower, d, z.gravity_a), q)
    np.testing.assert_allclose(jnp.sum(f[:, :3], 0), lengths.sum() * jnp.array([1.0, 2, 3]),
                               rtol=1e-13)
    fol = z.follower.at[4, 2].set(5.0)
    f = _external(model, beam.BeamLoads(z.dead_a, fol, z.distributed_a, z.gravity_a), q)
    np.testing.assert_allclose(f[4, :3], rot.crv_to_dcm(q[4, 3:]) @ jnp.array([0, 0, 5.0]),
                               rtol=1e-13)


def test_mass_matrix_is_the_hessian_of_the_kinetic_energy():
    model = _kinked_structure()
    q, q_dot = _random_state(model, KEY)
    mm = np.asarray(_mass(model, q))
    zero = jnp.zeros(3)
    hess = jax.jit(jax.hessian(lambda qd: beam.kinetic_energy(model, q, qd.reshape(q.shape),
                                                               zero, zero)))(q_dot.ravel())
    np.testing.assert_allclose(mm, hess, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(mm, mm.T, atol=1e-14)
    assert float(0.5 * q_dot.ravel() @ mm @ q_dot.ravel()) == pytest.approx(
        float(_kinetic(model, q, q_dot, zero, zero)), rel=1e-12)
    # rigid translation: u^T M u = total mass
    u = np.tile([1.0, 0, 0, 0, 0, 0], model.n_nodes)
    lengths = np.asarray(beam.element_lengths(model))
    m_total = float(jnp.sum(model.mass[:, 0, 0] * lengths) + jnp.sum(model.lumped_mass))
    assert u @ mm @ u == pytest.approx(m_total, rel=1e-13)
    momentum = jax.jit(jax.grad(lambda x: beam.kinetic_energy(model, q, x, zero, zero)))
    fd = finite_difference_jvp(momentum, (q_dot,), (q_dot,), eps=1e-5)
    np.testing.assert_allclose(mm @ q_dot.ravel(), np.asarray(fd).ravel(), rtol=1e-8, atol=1e-10)


def test_gradients_are_finite_at_the_reference_state():
    """psi = 0 everywhere (series branches of the rotation functions): NaN-free derivatives."""
    model = _kinked_structure()
    loads = _random_loads(model, jax.random.PRNGKey(5))
    q = beam.reference_state(model)
    assert np.all(np.isfinite(np.asarray(_tangent(model, loads, q))))
    g = jax.jit(jax.grad(lambda m: beam.strain_energy(m, q + 0.01)))(model)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(g))


def test_jit_and_vmap_match_plain_calls():
    """jit == plain (eager) for the strain energy of a small beam; vmap of the residual over
    states and over stiffness == a loop of single (jitted) calls."""
    stiff, mass = _section()
    small = beam.straight_beam((0, 0, 0), (1, 0.2, 0), 2, stiff, mass, y_b_direction_a=(0, 1, 0))
    qs = beam.reference_state(small) + 0.2 * jax.random.normal(KEY, (3, small.n_nodes, 6))
    check_transforms(lambda qq: beam.strain_energy(small, qq), (qs,), rtol=1e-12, atol=1e-12)
    model = _kinked_structure()
    loads = _random_loads(model, jax.random.PRNGKey(6))
    qs = beam.reference_state(model) + 0.2 * jax.random.normal(KEY, (3, model.n_nodes, 6))
    scales = jnp.array([0.5, 1.0, 2.0])
    models = jax.vmap(lambda c: eqx.tree_at(lambda m: m.stiffness, model, c * model.stiffness))(
        scales)
    batched = jax.jit(jax.vmap(_residual, (0, None, 0)))(models, loads, qs)
    for i in range(3):
        one = eqx.tree_at(lambda m: m.stiffness, model, scales[i] * model.stiffness)
        np.testing.assert_allclose(batched[i], _residual(one, loads, qs[i]), rtol=1e-12,
                                   atol=1e-10)


def test_jitted_matrices_match_their_plain_bodies():
    """The public matrices are jitted entry points (``jaxsharp._jit.jit_entry``): on a small
    beam they equal their eager (plain) bodies to round-off (rtol 1e-12)."""
    stiff, mass = _section()
    small = beam.straight_beam((0, 0, 0), (1, 0.2, 0), 2, stiff, mass, y_b_direction_a=(0, 1, 0))
    q = beam.reference_state(small) + 0.1 * jax.random.normal(KEY, (small.n_nodes, 6))
    loads = beam.zero_loads(small)
    for fn, args in ((beam.mass_matrix, (small, q)), (beam.tangent_stiffness, (small, loads, q))):
        np.testing.assert_allclose(fn(*args), fn.__wrapped__(*args), rtol=1e-12, atol=1e-10)
