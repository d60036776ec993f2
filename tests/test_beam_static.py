"""Nonlinear statics against published/analytic references; implicit derivatives vs FD; transforms.

Meshes are limited to 8, 16 and 32 elements of one chain topology (clamped node 0), so the jitted
solve compiles once per size and is shared by all cases (new array values do not recompile).
"""

import functools
import json
import pathlib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import CHEAP_COMPILE, finite_difference_jvp, random_like

from jaxsharp import beam
from jaxsharp import rotation as rot

REF = json.loads((pathlib.Path(__file__).parent / "data" / "beam_references.json").read_text())


def cantilever(n, ei=1.0, length=1.0, stiff=1e8):
    """Straight cantilever along x_a (node 0 clamped), bending about y_b = y_a with EI; axial and
    shear stiffness ``stiff`` (N) so high that the inextensible elastica is recovered."""
    s = beam.section_stiffness(stiff, stiff, stiff, ei, ei, ei)
    m = beam.section_mass(1.0, [1e-2, 1e-2, 1e-2])
    return beam.straight_beam((0, 0, 0), (length, 0, 0), n, s, m, y_b_direction_a=(0, 1, 0))


def tip_loads(model, dof, value):
    z = beam.zero_loads(model)
    return beam.BeamLoads(z.dead_a.at[-1, dof].set(value), z.follower, z.distributed_a,
                          z.gravity_a)


def bend(n):
    r = REF["bend_45deg"]
    e, g = r["E"], r["G"]
    s = beam.section_stiffness(e * r["area"], g * r["area"], g * r["area"],
                               g * r["polar_inertia_used_for_gj"], e * r["inertia"],
                               e * r["inertia"])
    m = beam.section_mass(1.0, [1 / 6, 1 / 12, 1 / 12])
    return beam.arc_beam((r["radius"], 0, 0), (0, 0, 0), (0, 0, -1), r["angle_rad"], n, s, m)


# ------------------------------------------------------------------------------------------------
# References
# ------------------------------------------------------------------------------------------------


def test_elastica_mattiasson():
    """Dead tip load on a cantilever, lambda = P L^2 / EI = 1, 2, 5, 10: v/L, (L - x)/L and the
    tip rotation. 32 elements within 5e-4 relative (+1e-5 absolute): the O(h^2) discretization
    error of 2-node elements, measured ~0.25/N^2 (2.5e-4 at N = 32, the tip rotation being the
    slowest). Richardson extrapolation of 16 and 32 elements within 3e-5 absolute: Mattiasson's
    5-digit rounding (5e-6) plus the O(h^4) remainder."""
    fine, coarse = cantilever(32), cantilever(16)
    for row, steps in zip(REF["elastica_tip_load"]["rows"], (1, 2, 4, 6), strict=True):
        lam = float(row["lambda"])
        tips = []
        for model in (fine, coarse):
            sol = beam.solve_static(model, tip_loads(model, 2, lam), n_load_steps=steps)
            assert bool(sol.converged)
            tip = np.asarray(sol.q[-1])
            # the tip rotates about -y_a (the load along +z bends the beam upward)
            tips.append(np.array([tip[2], 1 - tip[0], -tip[4]]))
        ref = np.array([row["v_over_l"], row["shortening_over_l"], row["theta_tip_rad"]])
        np.testing.assert_allclose(tips[0], ref, rtol=5e-4, atol=1e-5)
        extrapolated = (4 * tips[0] - tips[1]) / 3
        np.testing.assert_allclose(extrapolated, ref, atol=3e-5)


def test_static_mesh_convergence_is_second_order():
    """Tip deflection error of the elastica at lambda = 2 against Mattiasson for 8, 16, 32
    elements: the error falls by ~4 per halving (2-node elements, one-point integration)."""
    ref = REF["elastica_tip_load"]["rows"][1]["v_over_l"]
    errors = []
    for n in (8, 16, 32):
        model = cantilever(n)
        sol = beam.solve_static(model, tip_loads(model, 2, 2.0), n_load_steps=2)
        errors.append(abs(float(sol.q[-1, 2]) - ref))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert errors[0] > errors[1] > errors[2]
    # order 2 within 0.25: the reference's 5th digit (5e-6) is 10 % of the 32-element error
    np.testing.assert_allclose(orders, 2.0, atol=0.25)


@pytest.mark.parametrize("turns, steps", [(1, 2), (2, 4)])
def test_pure_moment_rolls_the_beam_into_full_circles(turns, steps):
    """M = 2 pi EI / L per turn (EI 2, L 1): the tip returns to the root with its original
    orientation (CRVs rescaled to |psi| <= pi), to the solver tolerance."""
    r = REF["pure_tip_moment"]
    model = cantilever(32, ei=r["ei_n_m2"], length=r["length_m"], stiff=1e6)
    moment = r["moments_n_m"]["one_turn" if turns == 1 else "two_turns"]
    sol = beam.solve_static(model, tip_loads(model, 5, moment), n_load_steps=steps)
    assert bool(sol.converged)
    np.testing.assert_allclose(sol.q[-1, :3], 0.0, atol=1e-9)
    np.testing.assert_allclose(rot.crv_to_dcm(sol.q[-1, 3:]), np.eye(3), atol=1e-9)
    assert float(jnp.max(jnp.linalg.norm(sol.q[:, 3:], axis=1))) <= np.pi + 1e-12


def test_intermediate_moment_gives_the_exact_arc():
    """M = pi EI / L (half circle). The discrete solution has its nodes exactly on a circle of
    radius rho = L0 / (2 sin(alpha/2)), alpha = M L0 / EI (zero axial/shear strain, constant
    curvature), to the solver tolerance; the continuum arc (radius EI/M) differs by the O(h^2)
    polygon effect, alpha^2/24 = 4e-4 relative at 32 elements (tolerance 1e-3 L)."""
    r = REF["pure_tip_moment"]
    ei, length, n = r["ei_n_m2"], r["length_m"], 32
    model = cantilever(n, ei=ei, length=length, stiff=1e6)
    moment = np.pi * ei / length
    sol = beam.solve_static(model, tip_loads(model, 5, moment))
    l0 = length / n
    alpha = moment * l0 / ei
    rho = l0 / (2 * np.sin(alpha / 2))
    k = np.arange(n + 1)
    nodes = np.stack([rho * np.sin(k * alpha), 0 * k, -rho * (1 - np.cos(k * alpha))], 1)
    # a positive moment about z_a rolls the beam towards +y_a
    nodes = np.stack([nodes[:, 0], -nodes[:, 2], 0 * k], 1)
    np.testing.assert_allclose(sol.q[:, :3], nodes, atol=1e-9)
    radius = ei / moment
    exact_tip = [radius * np.sin(length / radius), radius * (1 - np.cos(length / radius)), 0]
    np.testing.assert_allclose(sol.q[-1, :3], exact_tip, atol=1e-3 * length)
    assert float(sol.q[-1, 5]) == pytest.approx(np.pi, abs=1e-9)


def test_45_degree_bend():
    """Tip positions at P = 300 and 600. 8 elements against Simo & Vu-Quoc (8 elements):
    0.06 (0.06 % of the radius: same mesh, different element formulations, references printed to
    4 digits); against Bathe & Bolourchi: 0.7 (their 3-digit values differ from Simo & Vu-Quoc by
    up to 0.6). Converged mesh (32 elements; 16 -> 32 changes the tip by < 0.03): within 0.15 of
    Simo & Vu-Quoc (their own 8-element discretization error). GJ = G (I_y + I_z) as in
    Simo & Vu-Quoc (a torsion constant of 0.141 instead moves the tip by ~0.3)."""
    tips = REF["bend_45deg"]["tip"]
    for n, tol in ((8, 0.06), (32, 0.15)):
        model = bend(n)
        np.testing.assert_allclose(model.node_positions_a[-1], REF["bend_45deg"]["tip_start"],
                                   atol=5e-3)
        for p, steps in ((300, 6), (600, 12)):
            sol = beam.solve_static(model, tip_loads(model, 2, float(p)), n_load_steps=steps)
            tip = np.asarray(sol.q[-1, :3])
            np.testing.assert_allclose(tip, tips[str(p)]["simo_vu_quoc"], atol=tol)
            if n == 8:
                np.testing.assert_allclose(tip, tips[str(p)]["bathe_bolourchi"], atol=0.7)


# ------------------------------------------------------------------------------------------------
# Implicit derivatives
# ------------------------------------------------------------------------------------------------


def _tip_z(model, loads):
    return beam.solve_static(model, loads, n_load_steps=2, rtol=1e-13, atol=1e-13).q[-1, 2]


def test_implicit_derivatives_forward_reverse_and_fd():
    """Derivatives of the tip deflection at a large deflection (lambda ~ 1.5, with follower,
    distributed and gravity loads) by the implicit function theorem, forward (jvp) and reverse
    (transpose of the same linearization), against central finite differences of the solve:
    (a) d(tip)/d(EI) (the flap EI of every element), FD step 1e-5 EI;
    (b) a random direction of every array leaf of the model and the loads (geometry, frames,
        stiffness, mass, nodal/follower/distributed loads, gravity), FD step 1e-6.
    Tolerance 1e-6 relative: FD truncation ~1e-10, solver error ~1e-15 (quadratic convergence
    below the 1e-13 step tolerance)."""
    model = cantilever(8)
    z = beam.zero_loads(model)
    loads = beam.BeamLoads(z.dead_a.at[-1, 2].set(1.5).at[4, 1].set(0.3),
                           z.follower.at[-1, 0].set(-0.2), z.distributed_a.at[:, 2].set(0.5),
                           jnp.array([0.0, 0.0, -0.3]))
    zeros = jax.tree_util.tree_map(jnp.zeros_like, (model, loads))
    d_ei = eqx.tree_at(lambda d: d[0].stiffness, zeros,
                       zeros[0].stiffness.at[:, 4, 4].set(1.0))
    d_rand = random_like(jax.random.PRNGKey(1), (model, loads))
    # keep the random direction physical: small symmetric section perturbations
    d_rand = eqx.tree_at(lambda d: (d[0].stiffness, d[0].mass), d_rand,
                         (0.01 * (d_rand[0].stiffness + d_rand[0].stiffness.mT),
                          0.01 * (d_rand[0].mass + d_rand[0].mass.mT)))

    def dot(a, b):
        return sum(jnp.sum(x * y) for x, y in zip(jax.tree_util.tree_leaves(a),
                                                 jax.tree_util.tree_leaves(b), strict=True))

    @functools.partial(jax.jit, compiler_options=CHEAP_COMPILE)  # compiled for one call
    def derivatives(m, l, d1, d2):
        _, f_jvp = jax.linearize(_tip_z, m, l)
        grads = jax.linear_transpose(f_jvp, m, l)(jnp.array(1.0))
        return f_jvp(*d1), f_jvp(*d2), dot(grads, d1), dot(grads, d2)

    fwd_ei, fwd_rand, rev_ei, rev_rand = derivatives(model, loads, d_ei, d_rand)
    fd_ei = finite_difference_jvp(_tip_z, (model, loads), d_ei, eps=1e-5)
    fd_rand = finite_difference_jvp(_tip_z, (model, loads), d_rand, eps=1e-6)
    assert float(fwd_ei) < 0  # stiffer -> smaller deflection
    for ad, fd in ((fwd_ei, fd_ei), (rev_ei, fd_ei), (fwd_rand, fd_rand), (rev_rand, fd_rand)):
        assert float(ad) == pytest.approx(float(fd), rel=1e-6, abs=1e-9)


# ------------------------------------------------------------------------------------------------
# Transforms, recompilation, errors
# ------------------------------------------------------------------------------------------------


def test_vmap_over_loads_matches_single_solves_and_one_failure_does_not_abort():
    """vmap over tip loads == single solves; with throw=False a member that cannot converge in
    the allowed iterations is reported (result code, residual) without aborting the batch."""
    model = cantilever(8)
    values = jnp.array([0.5, 2.0, 10.0])
    steps = jnp.array([50, 50, 2])

    def one(p, k):
        return beam.solve_static(model, tip_loads(model, 2, p), n_load_steps=2, max_steps=k,
                                 throw=False)

    batched = jax.vmap(one)(values, steps)
    for i in range(2):
        single = beam.solve_static(model, tip_loads(model, 2, values[i]), n_load_steps=2).q
        np.testing.assert_allclose(batched.q[i], single, rtol=1e-10, atol=1e-12)
    assert np.asarray(batched.converged).tolist() == [True, True, False]
    assert int(batched.result[2]) == beam.STATIC_MAX_STEPS_REACHED
    assert float(batched.residual_norm[2]) > 1e-3 > float(batched.residual_norm[1])
    with pytest.raises(Exception, match="did not converge"):
        beam.solve_static(model, tip_loads(model, 2, 10.0), max_steps=2).q.block_until_ready()


def test_new_values_do_not_recompile():
    """A second call with a separately built model (new values: EI, length), new loads and other
    numbers of load steps / iterations / tolerances does not retrace the jitted solve."""
    from jaxsharp.beam import _static

    model = cantilever(8)
    beam.solve_static(model, tip_loads(model, 2, 1.0)).q.block_until_ready()
    before = eqx.debug.get_num_traces(_static._solve_static_traced)
    other = cantilever(8, ei=2.0, length=1.3)
    sol = beam.solve_static(other, tip_loads(other, 2, 3.0), n_load_steps=3, max_steps=30,
                            rtol=1e-9)
    sol.q.block_until_ready()
    assert eqx.debug.get_num_traces(_static._solve_static_traced) == before
    assert float(sol.q[-1, 2]) > 0


def test_bad_calls_raise():
    model = cantilever(8)
    free = beam.BeamModel(model.node_positions_a, model.element_frames_ab, model.stiffness,
                          model.mass, np.asarray(model.element_nodes), clamped_nodes=())
    with pytest.raises(ValueError, match="clamped_nodes"):
        beam.solve_static(free, beam.zero_loads(free))
    with pytest.raises(ValueError, match="dead_a"):
        beam.solve_static(model, beam.zero_loads(cantilever(4)))
    with pytest.raises(ValueError, match="q0"):
        beam.solve_static(model, beam.zero_loads(model), q0=jnp.zeros((3, 6)))
    z = beam.zero_loads(model)
    f32 = beam.BeamLoads(z.dead_a, z.follower, z.distributed_a, z.gravity_a)
    f32 = eqx.tree_at(lambda l: l.gravity_a, f32, jnp.zeros(3, jnp.float32))
    with pytest.raises(ValueError, match="float64"):
        beam.solve_static(model, f32)
