"""jaxsharp.linear on the geometrically-exact beam: the Newmark residual of a clamped 4-element
Patil wing (jaxsharp.beam.newmark_residual) linearized by jax.jacfwd.

Checks: jacfwd matrices vs finite differences of the nonlinear residual, discrete eigenvalues vs
jaxsharp.beam.natural_modes through the Newmark frequency map, dense vs matrix-free simulation,
linear vs nonlinear response at small amplitude."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import CHEAP_COMPILE, finite_difference_jvp, random_like

import jaxsharp.beam as jb
import jaxsharp.linear as jl

DT = 0.05  # s; omega dt / 2 = 0.8 for the torsion/edge modes, so the atan map matters
N_ELEMENTS = 4


@pytest.fixture(scope="module")
def beam():
    model = jb.patil_wing_beam(N_ELEMENTS)
    settings = jb.Newmark()
    x0 = jb.initial_state(model, settings)
    dt = jnp.asarray(DT)

    def loads_of(u):
        return eqx.tree_at(lambda l: l.dead_a, jb.zero_loads(model),
                           jb.zero_loads(model).dead_a.at[-1, :3].set(u["tip_force_a"]))

    def residual(xn, x, u):
        return jb.newmark_residual(model, xn, x, loads_of(u), dt, settings)

    def outputs(x, u):
        return {"tip_deflection_a": x.q[-1, :3] - model.node_positions_a[-1]}

    u0 = {"tip_force_a": jnp.zeros(3)}
    lin = eqx.filter_jit(lambda xn, x, u: jl.linearize(residual, xn, x, u, dt=dt,
                                                       outputs=outputs))
    ss = lin(x0, x0, u0)
    return dict(model=model, settings=settings, x0=x0, u0=u0, residual=residual,
                outputs=outputs, loads_of=loads_of, lin=lin, ss=ss, dt=dt)


def test_names(beam):
    ss = beam["ss"]
    assert ss.states.names[ss.states.index("q[3,2]")] == "q[3,2]"
    assert "w_a[1]" in ss.states.names and "quat_ga[0]" in ss.states.names
    assert ss.inputs.names == ("tip_force_a[0]", "tip_force_a[1]", "tip_force_a[2]")
    assert ss.outputs.names[2] == "tip_deflection_a[2]"


def test_matrices_against_finite_differences(beam):
    # Linearized at a perturbed (non-equilibrium) state so every nonlinear term is active; the
    # products E d, A d, B d along random directions against central differences of the
    # nonlinear residual, compared in norm. E, A: eps = 1e-6, truncation ~eps^2 and round-off
    # ~1e-16 |R| / eps with |R| ~ 4e7 here (EA = 1e9 N times 1e-2 m perturbations) against
    # |E d| ~ 1e9: 1e-6. B: its columns are O(1) (N per N), so round-off at eps = 1e-6 would be
    # ~4e-3; the tip load enters linearly (no truncation error), so eps = 1e-3 and 1e-5.
    x0 = beam["x0"]
    key = jax.random.PRNGKey(3)
    k1, k2, k3, k4 = jax.random.split(key, 4)
    pert = jax.tree_util.tree_map(lambda a: 1e-2 * a, random_like(k1, x0))
    pert = eqx.tree_at(lambda s: (s.quat_ga, s.position_g), pert,
                       (jnp.zeros(4), jnp.zeros(3)))
    x_op = jax.tree_util.tree_map(jnp.add, x0, pert)
    u_op = {"tip_force_a": jnp.array([0.0, 0.0, 5.0])}
    ss = beam["lin"](x_op, x_op, u_op)
    lay = ss.states
    r = jax.jit(lambda xn, x, u: lay.ravel(beam["residual"](xn, x, u)))
    for mat, arg, key_ in ((ss.E, 0, k2), (-ss.A, 1, k3), (-ss.B, 2, k4)):
        primals = [x_op, x_op, u_op]
        d = random_like(key_, primals[arg])
        d_flat = (lay if arg < 2 else ss.inputs).ravel(d)

        def f(p, arg=arg):
            args = list(primals)
            args[arg] = p
            return r(*args)

        eps, tol = (1e-6, 1e-6) if arg < 2 else (1e-3, 1e-5)
        fd = finite_difference_jvp(f, (primals[arg],), (d,), eps=eps)
        got = mat @ d_flat
        assert jnp.linalg.norm(got - fd) <= tol * jnp.linalg.norm(fd), arg


def test_eigenvalues_match_natural_modes(beam):
    # Undamped Newmark (average acceleration) maps omega to the discrete frequency
    # 2/dt atan(omega dt/2) with |z| = 1. natural_modes solves K phi = omega^2 M phi with the
    # same energies, so the lowest 5 frequencies agree to the eigen-solvers' accuracy (1e-8
    # relative; the pencil also holds the 1e9 N axial stiffness).
    ss = beam["ss"]
    eg = jl.eigen(ss)
    s = np.asarray(eg.s)
    osc = s[s.imag > 1e-6]
    osc = osc[np.argsort(osc.imag)][:5]
    omega = np.asarray(jb.natural_modes(beam["model"], n_modes=5, label=False).omega_rad_s)
    np.testing.assert_allclose(osc.imag, 2 / DT * np.arctan(omega * DT / 2), rtol=1e-8)
    assert np.max(np.abs(osc.real)) < 1e-8 * np.max(np.abs(osc))
    # the constant states of the clamped structure (clamped-node q, nu, quat_ga, position_g)
    # stay at z = 1, s = 0, except the quaternion's norm direction, which the step normalises
    # away (z = 0, dropped); the accelerations and clamped rates are eliminated exactly.
    # position_g integrates v_a (a Jordan block at z = 1), so those come out to ~sqrt(eps)/dt.
    assert np.sum(np.abs(s) < 1e-5) == 6 + 6 + 3 + 3
    # shift-invert near the first flap frequency finds it (one mode: the next nearest are the
    # 18-fold neutral cluster at z = 1, with Jordan blocks, where Arnoldi converges slowly)
    si = jl.eigen(ss, n_modes=1, target=2.2j)
    # (agreement 3e-9: both solvers lose ~1e9 x eps on this pencil, as above)
    np.testing.assert_allclose(np.max(np.asarray(si.s).imag), osc[0].imag, rtol=1e-8)


def test_dense_vs_matrix_free_and_nonlinear(beam):
    ss, x0 = beam["ss"], beam["x0"]
    n = 60
    t = DT * np.arange(1, n + 1)
    f_z = np.where(t < 0.6, np.sin(np.pi * t / 0.6), 0.0)  # a 1 N half-sine tip pulse
    us = jnp.zeros((n, 3)).at[:, 2].set(f_z)
    dense = ss.simulate(None, us)
    tan = jl.tangent(beam["residual"], None, x0, beam["u0"], dt=beam["dt"],
                     outputs=beam["outputs"])
    mf = tan.simulate(None, us)
    # The same linear map evaluated two ways: the jacfwd matrices (E, A, B) vs jvps of the
    # nonlinear residual compiled in another program (different fusion and round-off in
    # entries up to EA/L ~ 1e9). cond(E) = 5e13 (axial stiffness vs unit Newmark rows), so
    # ~1e-16 relative differences in E show up as ~1e-8 of the amplitude in q (measured 1.1e-8)
    # and, times omega_axial^2 ~ 1e9 1/s^2, more in the accelerations. On a linear residual
    # with these very matrices the two paths agree to round-off (checked in test_linear.py).
    d, m = ss.states.unravel(dense.x), ss.states.unravel(mf.x)
    for field, tol in (("q", 1e-7), ("q_dot", 1e-7), ("q_ddot", 1e-5)):
        a, b = getattr(m, field), getattr(d, field)
        err = float(jnp.max(jnp.abs(a - b)) / jnp.max(jnp.abs(b)))
        assert err < tol, (field, err)
    err_y = float(jnp.max(jnp.abs(mf.y - dense.y)) / jnp.max(jnp.abs(dense.y)))
    assert err_y < 1e-7, err_y
    # nonlinear Newmark march with the same loads (loads of step k act at t_{k+1}, as the
    # residual's): tip deflection ~ 1e-2 m on a 16 m span, so geometric nonlinearity is
    # O((w/L)^2) ~ 1e-6 relative; Newton tolerance 1e-9. Agreement to 1e-4 of the peak.
    loads = jax.vmap(beam["loads_of"])({"tip_force_a": us})
    sol = eqx.filter_jit(jb.simulate, compiler_options=CHEAP_COMPILE)(  # one call
        beam["model"], x0, loads, beam["dt"], n, beam["settings"])
    nl_tip = sol.states.q[:, -1, :3] - beam["model"].node_positions_a[-1]
    lin_tip = jax.vmap(lambda x: ss.states.unravel(ss.x_op + x).q[-1, :3])(dense.x) - \
        beam["model"].node_positions_a[-1]
    peak = float(jnp.max(jnp.abs(lin_tip[:, 2])))
    assert peak > 1e-3
    # flap (z): the nonlinear correction is O((w/L)^2) relative ~ 1e-5 -> 1e-4 of the peak;
    # spanwise (y): the tip moves inward by the second-order shortening ~ (3/5) w^2 / L
    # (1.1e-4 m here) that a linear model does not have: bounded by w^2 / L, not compared
    np.testing.assert_allclose(nl_tip[:, 2], lin_tip[:, 2], rtol=0, atol=1e-4 * peak)
    np.testing.assert_allclose(nl_tip[:, 0], lin_tip[:, 0], rtol=0, atol=1e-4 * peak)
    assert float(jnp.max(jnp.abs(nl_tip[:, 1]))) < peak**2 / 16.0
    # outputs: y_k = C x_k is the tip deflection at t_k
    np.testing.assert_allclose(dense.y[:, 2], lin_tip[:-1, 2], rtol=0, atol=1e-12)
