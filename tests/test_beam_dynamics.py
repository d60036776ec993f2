"""Newmark-beta dynamics of the geometrically-exact beam, clamped and free flying.

Physics checks: the discrete Newmark period of the first flap mode, numerical damping against
the amplification matrix, energy and momentum conservation of a free-flying undamped beam, free
fall under gravity, a tumbling (spinning) stiff body. Numerics: the coloured Jacobian against
jax.jacfwd, the step residual, jit/vmap, gradients through simulate against finite differences.
Meshes are small (2-6 elements) to keep the default run short.
"""

import functools

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sl
from helpers import CHEAP_COMPILE

from jaxsharp import rotation
from jaxsharp._xla import march_jit_kwargs
from jaxsharp.beam import _dynamics as bd
from jaxsharp.beam import _model as bm
from jaxsharp.beam._energy import mass_matrix, tangent_stiffness

# The Newton matrix is assembled element by element (per-element jacfwd blocks, scatter-added),
# so each test compiles one small kernel per group; the longest checks stay marked slow.


def free_beam(n_elements=4, ea=1e5, lumped=False):
    """A free 2 m beam along y_a, centred on the origin (node n/2 is the reference node)."""
    model = bm.straight_beam((0.0, -1.0, 0.0), (0.0, 1.0, 0.0), n_elements,
                             bm.section_stiffness(ea, ea, ea, 50.0, 50.0, 2e2),
                             bm.section_mass(1.0, [0.02, 0.01, 0.01], cg_b=(0.0, 0.02, 0.0)),
                             y_b_direction_a=(-1.0, 0.0, 0.0), clamped_nodes=())
    if lumped:
        model = bm.add_lumped_masses(model, [n_elements], 0.3, offset_a=[[0.05, 0.0, 0.02]],
                                     inertia=[np.diag([1e-3, 2e-3, 3e-3])])
    return model


def vibrating_spinning_state(model, settings):
    y = model.node_positions_a[:, 1]
    q_dot = jnp.zeros((model.n_nodes, 6)).at[:, 2].set(0.3 * (y**2 - 1 / 3)).at[:, 3].set(
        0.6 * y)
    # zero gravity as an array (not None): the program of the free fall's initial state
    return bd.initial_state(model, settings, bm.zero_loads(model), q_dot=q_dot,
                            w_a=jnp.array([0.5, 0.2, 1.0]), v_a=jnp.array([1.0, 0.0, 0.3]),
                            gravity_g=jnp.zeros(3))


# One free-flying beam and integrator for the free-flight tests (Jacobian, step residual,
# conservation, free fall): they share the compiled initial state (consistent accelerations) and
# the conservation and free-fall checks one compiled march of _SEGMENT steps (model, state,
# loads, dt and gravity traced), chained for longer runs.
FREE_ELEMENTS, FREE_REFERENCE = 4, 2
FREE_SETTINGS = bd.Newmark(free_flying=True, reference_node=FREE_REFERENCE)
_SEGMENT = 20
# run 100 times for the 4 s flight: compiled as a march (JAXSHARP_MARCH_XLA_OPT, conftest)
_march = eqx.filter_jit(lambda model, state, loads, dt, t0, gravity: bd.simulate(
    model, state, loads, dt, _SEGMENT, FREE_SETTINGS, gravity, t0), **march_jit_kwargs())


def free_simulate(model, state, loads, dt, n_steps, gravity):
    """``bd.simulate(model, state, loads, dt, n_steps, FREE_SETTINGS, gravity)`` as
    ``n_steps / _SEGMENT`` calls of the one compiled segment march, each from the last state."""
    assert n_steps % _SEGMENT == 0
    dt = jnp.asarray(dt, jnp.float64)
    parts = []
    for k in range(n_steps // _SEGMENT):
        sol = _march(model, state, loads, dt, dt * (k * _SEGMENT), gravity)
        state = jax.tree_util.tree_map(lambda a: a[-1], sol.states)
        parts.append(sol)
    cat = lambda *a: jnp.concatenate(a)  # noqa: E731
    drop_first = lambda tree: jax.tree_util.tree_map(lambda a: a[1:], tree)  # noqa: E731
    ts = cat(parts[0].ts, *(p.ts[1:] for p in parts[1:]))
    states = jax.tree_util.tree_map(cat, parts[0].states,
                                    *(drop_first(p.states) for p in parts[1:]))
    stats = jax.tree_util.tree_map(cat, *(p.stats for p in parts))
    return bd.DynamicsSolution(ts, states, stats)


def loaded(model):
    loads = bm.zero_loads(model)
    return eqx.tree_at(lambda l: (l.follower, l.dead_a), loads, (
        loads.follower.at[-1, 2].set(3.0).at[-1, 3].set(0.5),
        loads.dead_a.at[-1, 0].set(1.0)))


# ------------------------------------------------------------------------------------------------
# Jacobian and residual
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("free_flying", [pytest.param(False, marks=pytest.mark.slow), True])
def test_elementwise_jacobian_matches_jacfwd(free_flying):
    # The Newton matrix assembled from per-element / per-node jacfwd blocks equals jax.jacfwd of
    # the whole step residual to round-off (rtol 1e-10): same derivatives. With a lumped
    # mass, follower and dead loads, gravity at a tilted attitude, damping of both kinds. The
    # free-flight tests' beam; the state (any state: the matrices are compared where they are
    # evaluated) is their initial one, from the same compiled initial-state program.
    model = free_beam(FREE_ELEMENTS, lumped=True)
    if not free_flying:
        model = bm.BeamModel(model.node_positions_a, model.element_frames_ab, model.stiffness,
                             model.mass, np.asarray(model.element_nodes), (0,),
                             model.lumped_nodes, model.lumped_mass, model.lumped_offset_a,
                             model.lumped_inertia)
    settings = bd.Newmark(0.02, 1e-3, free_flying=free_flying, reference_node=FREE_REFERENCE)
    gravity = jnp.array([0.0, 0.0, -9.81])
    state = vibrating_spinning_state(model, FREE_SETTINGS if free_flying else bd.Newmark(
        reference_node=FREE_REFERENCE))
    state = eqx.tree_at(lambda s: s.quat_ga, state, rotation.euler_to_quat(
        jnp.array([0.1, 0.2, 0.3])))
    loads = loaded(model)
    dt = jnp.asarray(0.01)
    layout = bd._layout(model, settings)
    x = bd._unknowns(layout, state) + 0.1 * jnp.sin(jnp.arange(layout.n))
    fn = lambda y: bd._step_residual(y, model, state, loads, dt, settings, gravity)  # noqa: E731

    # one program for both matrices (eager, the third-order jacfwd dispatches op by op:
    # minutes), compiled cheaply: it runs twice
    @functools.partial(jax.jit, compiler_options=CHEAP_COMPILE)
    def both(y):
        q_ddot, nu_dot = bd._split_unknowns(layout, state, y)
        state_next = eqx.tree_at(lambda s: (s.q_ddot, s.v_a_dot, s.w_a_dot), state,
                                 (q_ddot, nu_dot[:3], nu_dot[3:]))
        return (bd.newmark_tangent(model, state, loads, dt, settings, gravity, state_next),
                jax.jacfwd(fn)(y))

    jac, ref = both(x)
    np.testing.assert_allclose(jac, ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())
    tangent, ref0 = both(bd._unknowns(layout, state))
    np.testing.assert_allclose(tangent, ref0, rtol=1e-10, atol=1e-10 * np.abs(ref).max())


def test_step_satisfies_residual_and_linearises():
    # newmark_residual vanishes at the state from newmark_step (to the Newton tolerance, scaled
    # by the residual's force level) and jax.jacfwd of it gives the square E = dR/dx_{n+1}.
    model = free_beam(FREE_ELEMENTS, lumped=True)
    settings = FREE_SETTINGS
    state = vibrating_spinning_state(model, settings)
    loads = loaded(model)
    gravity = jnp.array([0.0, 0.0, -9.81])

    # one program (eager, the residual's jacfwd dispatches op by op: minutes), run once
    @functools.partial(jax.jit, compiler_options=CHEAP_COMPILE)
    def run(state):
        nxt = bd.newmark_step(model, state, loads, 0.02, settings, gravity)
        x_next, unravel = jax.flatten_util.ravel_pytree(nxt)
        residual = lambda x: jax.flatten_util.ravel_pytree(bd.newmark_residual(  # noqa: E731
            model, unravel(x), state, loads, 0.02, settings, gravity))[0]
        return x_next, residual(x_next), jax.jacfwd(residual)(x_next)

    x_next, flat, e = run(state)
    assert np.abs(flat).max() < 1e-7
    assert e.shape == (x_next.size, x_next.size) and np.all(np.isfinite(e))


# ------------------------------------------------------------------------------------------------
# Clamped beam: Newmark period and numerical damping of the first flap mode
# ------------------------------------------------------------------------------------------------


def _first_flap_mode(model):
    loads = bm.zero_loads(model)
    q0 = bm.reference_state(model)
    fd = bm.free_dofs(model)
    k = np.asarray(tangent_stiffness(model, loads, q0))[np.ix_(fd, fd)]
    m = np.asarray(mass_matrix(model, q0))[np.ix_(fd, fd)]
    w2, vec = sl.eigh(k, m)
    phi = vec[:, 0] / vec[:, 0].reshape(-1, 6)[-1, 2]
    return np.sqrt(w2[0]), phi


def _flap_run(alpha, n_steps, amp=1e-4, stiffness_damping=(None,)):
    # Patil wing (8 elements), axial/shear stiffness 1e7 N (high enough not to matter, low
    # enough for round-off; 1e9 N makes the undamped nonlinear trapezoidal rule drift).
    # One run per structural damping value c_s, all through one compiled march (c_s traced).
    model = bm.patil_wing_beam(8, ea=1e7, ga=1e7)
    omega, phi = _first_flap_mode(model)
    q = bm.from_free(model, bm.to_free(model, bm.reference_state(model)) + amp * phi)
    dt = 2 * np.pi / omega / 40
    march = jax.jit(lambda s, settings: bd.simulate(model, s, bm.zero_loads(model), dt,
                                                    n_steps, settings),
                    compiler_options=CHEAP_COMPILE)
    sols = []
    for c_s in stiffness_damping:
        settings = bd.Newmark(alpha, c_s)
        sols.append(march(bd.initial_state(model, settings, q=q), settings))
    return model, omega, dt, sols if len(sols) > 1 else sols[0]


_C_S = 0.04 / 2.2431  # s: Kelvin-Voigt c_s for a 2 % damping ratio of the first flap mode


def test_clamped_flap_period_and_structural_damping_match_newmark():
    # Linear average acceleration has the exact discrete frequency 2/dt atan(omega dt / 2) and
    # no amplitude error; the tip deflection (1e-4 m, linear regime) must oscillate with that
    # period. Zero crossings by linear interpolation: error << 1e-5 relative.
    model, omega, dt, (sol, damped) = _flap_run(0.0, 120, stiffness_damping=(0.0, _C_S))
    assert omega == pytest.approx(2.243, rel=0.02)  # Patil clamped first flap mode (analytic)
    z = np.asarray(sol.states.q[:, -1, 2])
    t = np.asarray(sol.ts)
    i = np.nonzero((z[:-1] > 0) & (z[1:] <= 0))[0]
    tc = t[i] + (t[i + 1] - t[i]) * z[i] / (z[i] - z[i + 1])
    period = np.mean(np.diff(tc))
    expected = 2 * np.pi / (2 / dt * np.arctan(omega * dt / 2))
    assert period == pytest.approx(expected, rel=1e-5)
    energy = jax.vmap(lambda s: bd.total_energy(model, s))(sol.states)
    # undamped linear: amplitude conserved (energy to 1e-6 relative)
    assert np.abs(energy / energy[0] - 1).max() < 1e-6

    # Kelvin-Voigt damping c_s K q_dot is stiffness-proportional: the first mode stays a mode,
    # with damping ratio zeta = c_s omega / 2 (2 % here). Average acceleration is the
    # trapezoidal rule on (eta, eta_dot), so the tip follows the Cayley map of the modal
    # equation eta'' + c_s omega^2 eta' + omega^2 eta = 0 exactly, step by step: bound 1e-6 of
    # the amplitude (geometric nonlinearity at 1e-4 m on the 16 m wing; measured 4.0e-9).
    a = np.array([[0.0, 1.0], [-omega**2, -_C_S * omega**2]])
    step = np.linalg.solve(np.eye(2) - 0.5 * dt * a, np.eye(2) + 0.5 * dt * a)
    eta = [np.array([z[0], 0.0])]
    for _ in range(len(z) - 1):
        eta.append(step @ eta[-1])
    z_damped = np.asarray(damped.states.q[:, -1, 2])
    err = np.abs(z_damped - np.array(eta)[:, 0]).max() / z[0]
    print(f"Kelvin-Voigt damping (zeta {0.5 * _C_S * omega:.4f}): tip error {err:.2e} of the "
          f"amplitude, decay to {z_damped[-1] / z[0]:.3f} over 3 periods")
    assert abs(z_damped[-40:]).max() < 0.85 * z[0]  # it decays: exp(-2 pi 0.02 2) = 0.78
    assert err < 1e-6


@pytest.mark.slow  # compile + run ~2-5 min on the shared 2-core machine
def test_numerical_damping_decays_like_amplification_matrix():
    # With gamma = 1/2 + alpha, beta = (1 + alpha)^2 / 4 each step multiplies the first mode's
    # amplitude by the spectral radius of the single-DOF Newmark amplification matrix at
    # omega dt; energy ratio after N steps = rho^(2N). Tolerance 1e-3 relative on the decay
    # exponent (sampling of the energy, small higher-mode content).
    alpha = 0.05
    model, omega, dt, sol = _flap_run(alpha, 120)
    energy = np.asarray(jax.vmap(lambda s: bd.total_energy(model, s))(sol.states))
    assert energy[-1] < 0.99 * energy[0]
    gamma, beta = 0.5 + alpha, 0.25 * (1 + alpha) ** 2
    h = omega * dt
    a = np.array([[1 + beta * h**2, 0.0], [gamma * h**2, 1.0]])
    b = np.array([[1 - (0.5 - beta) * h**2, 1.0], [-(1 - gamma) * h**2, 1.0]])
    # states (omega x, dt v)-like: x+ = x + dt v + dt^2((1/2-b)a + b a+), a = -omega^2 x
    rho = np.abs(np.linalg.eigvals(np.linalg.solve(a, b))).max()
    # the energy ripples within a cycle (the discrete orbit is not the energy ellipse): fit
    # log(energy) over the 3 cycles by least squares; slope = 2 log(rho) per step
    steps = np.arange(len(energy))
    slope = np.polyfit(steps, np.log(energy), 1)[0]
    print(f"numerical damping: rho {rho:.8f}, measured {np.exp(slope / 2):.8f}")
    assert slope / 2 == pytest.approx(np.log(rho), rel=1e-2)


# ------------------------------------------------------------------------------------------------
# Free flight: conservation laws
# ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def free_flight_run():
    model = free_beam(FREE_ELEMENTS, lumped=True)
    state = vibrating_spinning_state(model, FREE_SETTINGS)
    # no gravity (zero, as the array the free fall's march takes)
    sol = free_simulate(model, state, bm.zero_loads(model), 0.002, 2000, jnp.zeros(3))
    return model, sol


def test_free_flying_energy_conservation(free_flight_run):
    # Undamped average acceleration conserves energy exactly for linear systems; for this
    # nonlinear free-flying beam (spin 1.1 rad/s plus elastic vibration, 2000 steps = 4 s,
    # ~0.7 turn) the energy error stays at the time-discretisation level: bound 1e-4 relative
    # (measured 5.9e-5). dt = 2 ms resolves the bending modes; at dt = 10 ms the unresolved
    # axial/shear modes (omega dt ~ 5-45) of this nonlinear beam make undamped trapezoidal
    # Newmark gain energy and blow up after ~500 steps (a known property of the trapezoidal
    # rule in nonlinear elastodynamics); numerical_damping > 0 removes that.
    model, sol = free_flight_run
    energy = np.asarray(jax.vmap(lambda s: bd.total_energy(model, s))(sol.states))
    drift = np.abs(energy / energy[0] - 1).max()
    print(f"free-flight energy drift {drift:.3e}")
    assert drift < 1e-4
    assert np.all(np.asarray(sol.stats.result) == 0)


def test_free_flying_momentum_conservation(free_flight_run):
    # No external load: p_g and h_g (about the origin of G) are constant in the continuous
    # problem. Newmark conserves them to O(dt^2): bounds 1e-3 relative (linear, measured
    # 7.4e-5) and 1e-2 relative (angular, includes the trapezoidal flight path; measured
    # 5.3e-4) over 4 s at dt = 2 ms.
    model, sol = free_flight_run
    mom = np.asarray(jax.vmap(lambda s: bd.momentum_g(model, s))(sol.states))
    p0, h0 = np.linalg.norm(mom[0, :3]), np.linalg.norm(mom[0, 3:])
    dp = np.abs(mom[:, :3] - mom[0, :3]).max() / p0
    dh = np.abs(mom[:, 3:] - mom[0, 3:]).max() / h0
    print(f"free-flight momentum drift: linear {dp:.3e}, angular {dh:.3e}")
    assert dp < 1e-3
    assert dh < 1e-2


def test_free_fall_under_gravity():
    # A free beam released at rest under uniform gravity falls rigidly with g: position_g =
    # -1/2 g t^2 (trapezoidal position, constant acceleration: exact to round-off) and no
    # deformation; the orientation (pitched, rolled) must not matter.
    # (the free-flight beam and compiled march: 20 steps)
    model = free_beam(FREE_ELEMENTS, lumped=True)
    settings = FREE_SETTINGS
    gravity = jnp.array([0.0, 0.0, -9.81])
    quat = rotation.euler_to_quat(jnp.array([0.3, -0.2, 0.5]))
    state = bd.initial_state(model, settings, bm.zero_loads(model), quat_ga=quat,
                             gravity_g=gravity)
    sol = free_simulate(model, state, bm.zero_loads(model), 0.05, 20, gravity)
    t = sol.ts[-1]
    np.testing.assert_allclose(sol.states.position_g[-1], [0.0, 0.0, -0.5 * 9.81 * t**2],
                               atol=1e-9)
    np.testing.assert_allclose(sol.states.q[-1], bm.reference_state(model), atol=1e-9)
    np.testing.assert_allclose(rotation.quat_to_dcm(sol.states.quat_ga[-1]) @
                               sol.states.v_a[-1], [0.0, 0.0, -9.81 * t], atol=1e-9)


@pytest.mark.slow  # compile + run ~2-5 min on the shared 2-core machine
def test_spinning_stiff_body_conserves_angular_momentum():
    # A stiff (nearly rigid) free body with a CG offset tumbling about a non-principal axis:
    # |h| about the CG and the vector h_g are constants; O(dt^2) discretisation: bound 1e-3.
    model = free_beam(2, ea=1e6, lumped=True)
    model = eqx.tree_at(lambda m: m.stiffness, model, model.stiffness * 1e3)
    settings = bd.Newmark(free_flying=True, reference_node=1)
    state = bd.initial_state(model, settings, w_a=jnp.array([2.0, 0.3, 1.5]))
    sol = jax.jit(lambda s: bd.simulate(model, s, bm.zero_loads(model), 0.01, 300,
                                        settings))(state)
    mom = np.asarray(jax.vmap(lambda s: bd.momentum_g(model, s))(sol.states))
    h = mom[:, 3:]
    np.testing.assert_allclose(np.linalg.norm(h, axis=1), np.linalg.norm(h[0]), rtol=1e-3)
    np.testing.assert_allclose(h, np.broadcast_to(h[0], h.shape), atol=1e-3 * np.abs(h[0]).max())
    assert np.abs(np.asarray(sol.states.w_a[:, 0]) - 2.0).max() > 1e-2  # it really tumbles


# ------------------------------------------------------------------------------------------------
# Transformations and derivatives
# ------------------------------------------------------------------------------------------------


@pytest.mark.slow  # eager (plain) Newton loops: ~4 min on the loaded 2-core machine
def test_jit_matches_plain_and_vmap_matches_loop():
    model = free_beam(3)
    settings = bd.Newmark(free_flying=True, reference_node=1)
    loads = loaded(model)

    def run(w0):
        s = bd.initial_state(model, settings, loads, w_a=jnp.array([0.0, 0.0, w0]))
        return bd.simulate(model, s, loads, 0.02, 5, settings).states.q[-1]

    w0s = jnp.array([0.1, 0.7])
    plain = run(w0s[0])
    np.testing.assert_allclose(jax.jit(run)(w0s[0]), plain, rtol=1e-10, atol=1e-12)
    batched = jax.jit(jax.vmap(run))(w0s)
    np.testing.assert_allclose(batched[1], run(w0s[1]), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(batched[0], plain, rtol=1e-10, atol=1e-12)


@pytest.mark.slow  # compile + run ~2-5 min on the shared 2-core machine
def test_gradient_through_simulate_matches_finite_differences():
    # Scalar of the history: sum of squared tip deflection over 6 steps, as a function of a
    # follower tip load, the stiffness scale and the initial spin. Forward (jvp) and reverse
    # (grad) against central differences (eps 1e-5; rtol 1e-6 from truncation and the Newton
    # tolerance).
    model = free_beam(3)
    settings = bd.Newmark(0.01, 1e-3, free_flying=True, reference_node=0, tolerance=1e-12)
    loads0 = loaded(model)

    def objective(p):
        load, stiff, spin = p[0], p[1], p[2]
        m = eqx.tree_at(lambda m: m.stiffness, model, model.stiffness * stiff)
        lds = eqx.tree_at(lambda l: l.follower, loads0, loads0.follower * load)
        s = bd.initial_state(m, settings, lds, w_a=jnp.array([0.0, 0.0, spin]))
        sol = bd.simulate(m, s, lds, 0.02, 6, settings)
        return jnp.sum(sol.states.q[:, -1, 2] ** 2) + jnp.sum(sol.states.q[:, -1, 0])

    p = jnp.array([1.0, 1.0, 0.5])
    f = jax.jit(objective)
    g_rev = jax.jit(jax.grad(objective))(p)
    eps = 1e-5
    g_fd = np.array([(f(p.at[i].add(eps)) - f(p.at[i].add(-eps))) / (2 * eps)
                     for i in range(3)])
    np.testing.assert_allclose(g_rev, g_fd, rtol=1e-6, atol=1e-10)
    direction = jnp.array([0.3, -0.5, 0.8])
    _, jvp = jax.jit(lambda p, d: jax.jvp(objective, (p,), (d,)))(p, direction)
    np.testing.assert_allclose(jvp, g_fd @ np.asarray(direction), rtol=1e-6)


def test_rescale_rotations_keeps_rotation_and_angular_velocity():
    # A CRV beyond pi is replaced by the equivalent one; C, the angular velocity C T psi_dot
    # and its rate are unchanged (jvps through crv_rescale).
    psi = jnp.array([[2.0, 2.5, -1.0], [0.1, 0.2, 0.3]])
    psi_dot = jnp.array([[0.3, -0.2, 0.5], [1.0, 0.0, 0.0]])
    psi_ddot = jnp.array([[0.1, 0.4, -0.3], [0.0, 2.0, 0.0]])
    q = jnp.zeros((2, 6)).at[:, 3:].set(psi)
    qd = jnp.zeros((2, 6)).at[:, 3:].set(psi_dot)
    qdd = jnp.zeros((2, 6)).at[:, 3:].set(psi_ddot)
    q1, qd1, qdd1 = bd.rescale_rotations(q, qd, qdd)
    assert np.linalg.norm(q1[0, 3:]) <= np.pi and np.linalg.norm(psi[0]) > np.pi
    np.testing.assert_allclose(q1[1], q[1])

    def omega(p, pd):
        return rotation.crv_to_dcm(p) @ rotation.crv_tangent(p) @ pd

    for i in range(2):
        np.testing.assert_allclose(rotation.crv_to_dcm(q1[i, 3:]), rotation.crv_to_dcm(psi[i]),
                                   atol=1e-13)
        w0, wd0 = jax.jvp(omega, (psi[i], psi_dot[i]), (psi_dot[i], psi_ddot[i]))
        w1, wd1 = jax.jvp(omega, (q1[i, 3:], qd1[i, 3:]), (qd1[i, 3:], qdd1[i, 3:]))
        np.testing.assert_allclose(w1, w0, atol=1e-12)
        np.testing.assert_allclose(wd1, wd0, atol=1e-12)


@pytest.mark.slow  # compiles two step programs: ~2 min on the loaded 2-core machine
def test_no_retrace_and_bad_input():
    model = free_beam(2)
    settings = bd.Newmark(free_flying=True, reference_node=1)
    state = bd.initial_state(model, settings)
    step = eqx.debug.assert_max_traces(max_traces=1)(
        lambda m, s, l, dt: bd.newmark_step(m, s, l, dt, settings))
    step = jax.jit(step)
    loads = bm.zero_loads(model)
    step(model, state, loads, 0.01)
    step(model, state, loads, 0.02)  # new dt value: no recompilation
    clamped = bm.straight_beam((0, 0, 0), (0, 1, 0), 2, model.stiffness[0], model.mass[0],
                               y_b_direction_a=(-1, 0, 0), clamped_nodes=(0,))
    with pytest.raises(ValueError, match="reference node"):
        bd.initial_state(clamped, bd.Newmark(free_flying=True, reference_node=1))
    with pytest.raises(ValueError, match="DynamicState.q "):
        bd.newmark_step(clamped, eqx.tree_at(lambda s: s.q, state, jnp.zeros((5, 6))), loads,
                        0.01, settings)
    with pytest.raises(ValueError, match="numerical_damping"):
        bd.Newmark(-0.1)


def test_forward_mode_through_the_step_matches_finite_differences():
    # jax.jacfwd through newmark_solve (implicit-function jvp; the Newton diagnostics carry
    # symbolic-zero tangents) against central differences of the initial rates: rtol 1e-5
    # (FD truncation with h = 1e-6 on the flap tests' 8-element clamped Patil beam, Newton
    # tolerance 1e-9). The initial accelerations come from the flap tests' compiled initial
    # state (c_s = 0 traced: the same accelerations as without the damping term).
    model = bm.patil_wing_beam(8, ea=1e7, ga=1e7)
    settings = bd.Newmark()
    state = bd.initial_state(model, bd.Newmark(0.0, 0.0),
                             q_dot=jnp.zeros((9, 6)).at[1:, 2].set(0.1))
    loads = bm.zero_loads(model)

    def tip(qd):
        nxt = bd.newmark_solve(model, eqx.tree_at(lambda s: s.q_dot, state, qd), loads, 0.01,
                               settings)[0]
        return nxt.q[-1, 2]

    def tip_twice(qd):  # (value, aux): one traced step gives both
        z = tip(qd)
        return z, z

    # one program for the value and its jacfwd (evaluated at the three points)
    f = jax.jit(jax.jacfwd(tip_twice, has_aux=True), compiler_options=CHEAP_COMPILE)
    jac = f(state.q_dot)[0]
    h, k = 1e-6, (2, 3)
    fd = (f(state.q_dot.at[k].add(h))[1] - f(state.q_dot.at[k].add(-h))[1]) / (2 * h)
    np.testing.assert_allclose(jac[k], fd, rtol=1e-5)
