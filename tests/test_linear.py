"""jaxsharp.linear on analytic systems: a Newmark-discretised oscillator (exact discrete
eigenvalues), a 2-DOF typical section with quasi-steady aerodynamics (flutter and divergence from
the Routh-Hurwitz criterion and the closed-form divergence dynamic pressure), synthetic flight
dynamics modes (labels), and the generic machinery (names, simulation, export, shift-invert)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import pytest
import scipy.linalg
import scipy.signal
from helpers import finite_difference_jvp
from scipy.optimize import brentq

import jaxsharp.linear as jl

# ------------------------------------------------------------------------------------------------
# A damped oscillator m a + c v + k x + k3 x^3 = f, Newmark (average acceleration) residual form
# ------------------------------------------------------------------------------------------------

M, C, K, K3 = 2.0, 0.3, 50.0, 4e3
DT = 0.05
BETA, GAMMA = 0.25, 0.5


def oscillator_residual(x_next, x, u, c=C, k3=K3):
    """R(x+, x, u) on the state {'x', 'v', 'a'} (m, m/s, m/s^2), input {'force'} (N)."""
    rx = x_next["x"] - x["x"] - DT * x["v"] - DT**2 * ((0.5 - BETA) * x["a"] + BETA * x_next["a"])
    rv = x_next["v"] - x["v"] - DT * ((1 - GAMMA) * x["a"] + GAMMA * x_next["a"])
    ra = (M * x_next["a"] + c * x_next["v"] + K * x_next["x"] + k3 * x_next["x"] ** 3
          - u["force"])
    return {"x": rx, "v": rv, "a": ra}


def oscillator_outputs(x, u):
    return {"displacement": x["x"], "spring_force": K * x["x"] + K3 * x["x"] ** 3}


ZERO_STATE = {"x": jnp.zeros(()), "v": jnp.zeros(()), "a": jnp.zeros(())}
ZERO_INPUT = {"force": jnp.zeros(())}


def cayley(lam, dt):
    """Trapezoidal rule (= Newmark average acceleration on a linear system): z = (1 + l dt/2) /
    (1 - l dt/2)."""
    return (1 + lam * dt / 2) / (1 - lam * dt / 2)


@pytest.fixture(scope="module")
def osc():
    return jl.linearize(oscillator_residual, None, ZERO_STATE, ZERO_INPUT, dt=jnp.asarray(DT),
                        outputs=oscillator_outputs)


def test_names_and_shapes(osc):
    assert osc.states.names == ("a", "v", "x")  # dict keys in sorted order
    assert osc.inputs.names == ("force",)
    assert osc.outputs.names == ("displacement", "spring_force")
    assert (osc.n_states, osc.n_inputs, osc.n_outputs) == (3, 1, 2)
    lay = jl.make_layout({"q": jnp.zeros((3, 6)), "w_a": jnp.zeros(3), "alpha": jnp.zeros(())})
    assert lay.names[0] == "alpha" and "q[2,5]" in lay.names and "w_a[1]" in lay.names
    assert lay.index("w_a[1]") == 1 + 18 + 1
    np.testing.assert_array_equal(lay.indices("q[1,*]"), 1 + 6 + np.arange(6))
    tree = {"q": jnp.arange(18.0).reshape(3, 6), "w_a": jnp.ones(3), "alpha": jnp.asarray(2.0)}
    back = lay.unravel(lay.ravel(tree))
    assert all(np.array_equal(back[k], tree[k]) for k in tree)
    labels = jl.make_layout(jnp.zeros(2), names=["root_bending_moment", "tip_deflection"])
    assert labels.index("root_bending_moment") == 0
    with pytest.raises(ValueError, match="float64"):
        jl.make_layout(jnp.zeros(2, jnp.float32))
    with pytest.raises(ValueError, match="float array"):
        jl.make_layout(jnp.zeros(2, int))


def test_matrices_against_finite_differences(osc):
    # The jacfwd matrices against central differences of the nonlinear residual, linearized at
    # a displaced state (x = 0.05 m, so the cubic spring matters): FD error ~ eps^2 R''' with
    # eps = 1e-6, far below 1e-7 relative.
    x_op = {"x": jnp.asarray(0.05), "v": jnp.asarray(0.2), "a": jnp.asarray(-1.0)}
    u_op = {"force": jnp.asarray(1.0)}
    ss = jl.linearize(oscillator_residual, x_op, x_op, u_op, dt=jnp.asarray(DT))
    lay = ss.states

    def r_flat(xn, x, u):
        return lay.ravel(oscillator_residual(lay.unravel(xn), lay.unravel(x), {"force": u[0]}))

    xf, uf = lay.ravel(x_op), jnp.array([1.0])
    for j in range(3):
        e_j = jnp.zeros(3).at[j].set(1.0)
        fd_e = finite_difference_jvp(lambda a: r_flat(a, xf, uf), (xf,), (e_j,))
        fd_a = finite_difference_jvp(lambda a: r_flat(xf, a, uf), (xf,), (e_j,))
        np.testing.assert_allclose(ss.E[:, j], fd_e, rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(-ss.A[:, j], fd_a, rtol=1e-7, atol=1e-8)
    fd_b = finite_difference_jvp(lambda a: r_flat(xf, xf, a), (uf,), (jnp.ones(1),))
    np.testing.assert_allclose(-ss.B[:, 0], fd_b, rtol=1e-7, atol=1e-8)


def _sorted(z):
    """Eigenvalues in a round-off-proof order: by imaginary part (``np.sort_complex`` orders
    a conjugate pair by its real parts, which differ in the last bit from run to run)."""
    z = np.asarray(z)
    return z[np.lexsort((z.real, z.imag))]


@pytest.mark.parametrize("c", [0.0, C])
def test_oscillator_discrete_eigenvalues(c):
    # Exact: the continuous eigenvalues of m s^2 + c s + k through the Cayley map (Newmark
    # average acceleration), to round-off (1e-11). Undamped: s = i 2/dt atan(omega dt/2).
    ss = jl.linearize(lambda a, b, u: oscillator_residual(a, b, u, c=c), None, ZERO_STATE,
                      ZERO_INPUT, dt=jnp.asarray(DT))
    lam = np.roots([M, c, K])
    z_ref = _sorted(cayley(lam, DT))
    for reduce in (True, False):  # exact elimination of the algebraic state, or |z| filter
        eg = jl.eigen(ss, reduce=reduce)
        assert eg.z.shape == (2,), eg.z
        np.testing.assert_allclose(_sorted(eg.z), z_ref, rtol=1e-11)
    if c == 0.0:
        omega = np.sqrt(K / M)
        np.testing.assert_allclose(np.abs(eg.s.imag), 2 / DT * np.arctan(omega * DT / 2),
                                   rtol=1e-11)
        np.testing.assert_allclose(eg.s.real, 0.0, atol=1e-10)
    # the jittable jax version (E invertible) has the algebraic z = 0 in addition
    z_jax = np.asarray(jax.jit(jl.discrete_eigenvalues)(ss.A, ss.E))
    z_jax = _sorted(z_jax[np.abs(z_jax) > 1e-10])
    np.testing.assert_allclose(z_jax, z_ref, rtol=1e-11)


def _nonlinear_march(x0, forces):
    """Newton on the nonlinear residual each step (reference for linear vs nonlinear)."""
    lay = jl.make_layout(ZERO_STATE)

    def step(x, f):
        r = lambda xn: lay.ravel(oscillator_residual(lay.unravel(xn), lay.unravel(x),  # noqa: E731
                                                     {"force": f}))
        xn = x
        for _ in range(6):
            xn = xn - jnp.linalg.solve(jax.jacfwd(r)(xn), r(xn))
        return xn, xn

    _, xs = jax.lax.scan(step, x0, forces)
    return jnp.concatenate([x0[None], xs])


def test_simulations_agree(osc):
    n = 400
    t = DT * jnp.arange(n)
    forces = jnp.sin(3.0 * t) * (t < 5.0)
    us = forces[:, None]
    x0 = jnp.array([0.0, 0.01, 0.0])
    x0 = x0.at[0].set(-(C * 0.01) / M)  # consistent acceleration for x = 0, v = 0.01
    dense = osc.simulate(x0, us)
    # matrix-free (tangent map of the residual), E factored once, and GMRES: same response to
    # round-off (1e-12 of the response amplitude; GMRES converges in <= 3 iterations here)
    tan = jl.tangent(oscillator_residual, None, ZERO_STATE, ZERO_INPUT, dt=jnp.asarray(DT),
                     outputs=oscillator_outputs)
    amp = float(jnp.max(jnp.abs(dense.x)))
    for solver in (None, lx.GMRES(rtol=1e-14, atol=1e-14, restart=3)):
        mf = tan.simulate(x0, us, solver=solver)
        np.testing.assert_allclose(mf.x, dense.x, rtol=0, atol=1e-12 * amp)
        np.testing.assert_allclose(mf.y, dense.y, rtol=0, atol=1e-12 * amp * K)
    # scipy export: the explicit form E^-1 A, E^-1 B gives the same response with dlsim
    sys = osc.to_scipy()
    _, y_sp, x_sp = scipy.signal.dlsim(sys, np.asarray(us), x0=np.asarray(x0))
    np.testing.assert_allclose(x_sp, dense.x[:-1], rtol=0, atol=1e-12 * amp)
    np.testing.assert_allclose(y_sp, dense.y, rtol=0, atol=1e-12 * amp * K)
    back = jl.from_matrices(sys.A, sys.B, sys.C, sys.D, sys.dt)
    np.testing.assert_allclose(back.simulate(x0, us).x, dense.x, rtol=0, atol=1e-12 * amp)
    # linear vs nonlinear at small amplitude: the cubic spring's relative effect is
    # k3 x^2 / k ~ 1e-4 at x ~ 4e-4 m (scale 0.02), so the responses agree to ~1e-4 relative;
    # scaling the amplitude down 10x cuts the relative error 100x (x^2), which shows the
    # difference is the nonlinearity and nothing else.
    errs = []
    for scale in (0.02, 0.002):
        lin = osc.simulate(scale * x0, scale * us).x
        nl = _nonlinear_march(scale * x0, scale * forces)
        errs.append(float(jnp.max(jnp.abs(nl - lin))) / float(jnp.max(jnp.abs(lin))))
    assert errs[0] < 1e-3, errs
    assert errs[1] < 1.5e-2 * errs[0], errs


def test_jit_and_no_retrace():
    @eqx.filter_jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def lin(x, u):
        return jl.linearize(oscillator_residual, x, x, u, dt=jnp.asarray(DT))

    plain = jl.linearize(oscillator_residual, ZERO_STATE, ZERO_STATE, ZERO_INPUT,
                         dt=jnp.asarray(DT))
    jitted = lin(ZERO_STATE, ZERO_INPUT)
    for f in ("E", "A", "B"):
        np.testing.assert_allclose(getattr(jitted, f), getattr(plain, f), rtol=1e-14, atol=0)
    f64 = lambda v: jnp.asarray(v, jnp.float64)  # noqa: E731  (strong dtype, as ZERO_STATE)
    lin({"x": f64(0.01), "v": f64(0.0), "a": f64(0.0)}, {"force": f64(2.0)})  # no new trace


def test_explicit_step_and_to_explicit(osc):
    ex = osc.to_explicit()
    np.testing.assert_allclose(ex.A, np.linalg.solve(osc.E, osc.A), rtol=1e-13, atol=1e-15)

    def step(x, u):  # a forward-Euler oscillator with a unit-delay output filter
        return {"x": x["x"] + DT * x["v"], "v": x["v"] + DT * (u - K * x["x"] - C * x["v"]) / M,
                "lag": 0.5 * x["lag"] + x["x"]}

    x0 = {"x": jnp.zeros(()), "v": jnp.zeros(()), "lag": jnp.zeros(())}
    ss = jl.linearize_step(step, x0, jnp.zeros(()), dt=jnp.asarray(DT))
    np.testing.assert_array_equal(ss.E, np.eye(3))
    us = jnp.ones((50, 1))
    mf = jl.tangent_step(step, x0, jnp.zeros(()), dt=jnp.asarray(DT)).simulate(None, us)
    np.testing.assert_allclose(mf.x, ss.simulate(None, us).x, rtol=1e-13, atol=1e-14)


# ------------------------------------------------------------------------------------------------
# Constraint elimination and shift-invert
# ------------------------------------------------------------------------------------------------


def _random_delay_system(n_dyn=6, n_chain=300, seed=0):
    """A stable dense block coupled to a long delay chain (a wake-like shift register) and an
    algebraic state (zero row of E): E x+ = A x."""
    rng = np.random.default_rng(seed)
    a_dyn = rng.standard_normal((n_dyn, n_dyn))
    a_dyn *= 0.95 / np.max(np.abs(np.linalg.eigvals(a_dyn)))
    n = n_dyn + n_chain + 1
    A = np.zeros((n, n))
    E = np.eye(n)
    A[:n_dyn, :n_dyn] = a_dyn
    A[n_dyn, 0] = 1.0  # chain input
    for i in range(n_dyn + 1, n_dyn + n_chain):
        A[i, i - 1] = 0.999  # shift with a slight decay
    A[:n_dyn, n_dyn + n_chain - 1] = 0.01 * rng.standard_normal(n_dyn)  # feedback from the end
    # algebraic state x_alg = x0 + x1 (0 = x0 + x1 - x_alg), feeding back into the block
    E[-1, -1] = 0.0
    A[-1, [0, 1, -1]] = [1.0, 1.0, -1.0]
    A[2, -1] = 0.1
    return A, E


def assert_same_eigenvalues(a, b, tol):
    """Equal as multisets (optimal matching, robust to the order of near-equal values)."""
    from scipy.optimize import linear_sum_assignment

    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    cost = np.abs(a[:, None] - b[None, :])
    r, c = linear_sum_assignment(cost)
    err = cost[r, c] / np.maximum(np.abs(b[c]), 1.0)
    assert np.max(err) < tol, np.max(err)


def test_reduce_pencil_and_shift_invert():
    A, E = _random_delay_system()
    dt = 0.1
    # reference: QZ of the full pencil, infinite eigenvalues dropped by hand
    alpha, beta = scipy.linalg.eig(A, E, right=False, homogeneous_eigvals=True)
    z_ref = alpha[np.abs(beta) > 1e-12] / beta[np.abs(beta) > 1e-12]
    a_r, e_r, T = jl.reduce_pencil(A, E)
    assert a_r.shape[0] == A.shape[0] - 1  # the algebraic state is eliminated exactly
    eg = jl.eigen((A, E, dt))
    assert len(eg.z) == len(z_ref)
    # the delay chain's eigenvalues cluster on a circle (a perturbed Jordan block, condition
    # ~1e6 here): 1e-8, not round-off
    assert_same_eigenvalues(eg.z, z_ref, 1e-8)
    v = np.asarray(eg.vectors)
    res = A @ v - E @ v * np.asarray(eg.z)[None]
    assert np.max(np.abs(res)) < 1e-8
    # shift-invert: the 5 eigenvalues nearest s0 match the dense ones nearest s0
    s0 = 0.5 + 2.0j
    si = jl.eigen((A, E, dt), n_modes=5, target=s0)
    s_all = np.asarray(eg.s)
    near = s_all[np.argsort(np.abs(np.exp(s_all * dt) - np.exp(s0 * dt)))[:5]]
    assert_same_eigenvalues(si.s, near, 1e-9)


# ------------------------------------------------------------------------------------------------
# Mode labels on synthetic flight dynamics
# ------------------------------------------------------------------------------------------------


def test_flight_mode_labels():
    names = ["v_a[0]", "v_a[2]", "w_a[1]", "quat_ga[2]", "v_a[1]", "w_a[2]", "w_a[0]",
             "quat_ga[1]", "quat_ga[3]", "q[0]", "q[1]"]
    n = len(names)
    a_c = np.zeros((n, n))

    def pair(i, j, sigma, omega):
        a_c[np.ix_([i, j], [i, j])] = [[sigma, omega], [-omega, sigma]]

    pair(0, 3, -0.01, 0.2)  # phugoid: speed and pitch attitude
    pair(1, 2, -2.0, 3.0)  # short period: heave and pitch rate
    pair(4, 5, -0.3, 1.2)  # Dutch roll: sideslip and yaw rate
    a_c[6, 6] = -5.0  # roll subsidence: roll rate
    a_c[7, 7] = -0.02  # spiral: bank
    a_c[8, 8] = 0.0  # heading: neutral
    pair(9, 10, -0.5, 20.0)  # a structural mode
    rng = np.random.default_rng(1)
    mix = np.eye(n) + 0.05 * rng.standard_normal((n, n))  # a little content everywhere
    a_c = mix @ a_c @ np.linalg.inv(mix)
    dt = 0.02
    ss = jl.from_matrices(scipy.linalg.expm(a_c * dt), np.zeros((n, 1)), np.zeros((1, n)),
                          np.zeros((1, 1)), dt, state_names=names)
    eg = jl.eigen(ss, labeler=jl.flight_mode_labels)
    got = {}
    for s, lab in zip(np.asarray(eg.s), eg.labels, strict=True):
        got.setdefault(lab, []).append(s)
    # eigenvalues survive the exact discretisation (expm) to round-off
    np.testing.assert_allclose(sorted(np.abs(np.imag(got["phugoid"]))), [0.2, 0.2], rtol=1e-9)
    np.testing.assert_allclose(np.real(got["short period"]), [-2.0, -2.0], rtol=1e-9)
    np.testing.assert_allclose(np.abs(np.imag(got["dutch roll"])), [1.2, 1.2], rtol=1e-9)
    np.testing.assert_allclose(np.real(got["roll"]), [-5.0], rtol=1e-9)
    np.testing.assert_allclose(np.real(got["spiral"]), [-0.02], rtol=1e-9)
    np.testing.assert_allclose(np.abs(np.imag(got["aeroelastic"])), [20.0, 20.0], rtol=1e-9)
    assert len(got["neutral"]) == 1
    assert "phugoid" in eg.table()


# ------------------------------------------------------------------------------------------------
# 2-DOF typical section, quasi-steady aerodynamics: flutter and divergence
# ------------------------------------------------------------------------------------------------

# plunge h (m, down), pitch alpha (rad, nose up) about the elastic axis; CG aft of the EA by
# s_a / m; aerodynamic centre ahead of the EA by e (m); lift L = q S CLa (alpha + h_dot / U)
TS = dict(m=1.0, s_a=0.1, i_a=0.25, k_h=1.0, rho=1.0, area=1.0, cla=2 * np.pi, e=0.2)
TS_DT = 0.05


def ts_matrices(speed, k_a, xp=jnp):
    q = 0.5 * TS["rho"] * speed**2
    lift = q * TS["area"] * TS["cla"]
    c = 0.5 * TS["rho"] * speed * TS["area"] * TS["cla"]
    mm = xp.array([[TS["m"], TS["s_a"]], [TS["s_a"], TS["i_a"]]])
    cc = xp.array([[c, 0.0 * c], [-TS["e"] * c, 0.0 * c]])
    kk = xp.array([[TS["k_h"] + 0.0 * lift, lift], [0.0 * lift, k_a - TS["e"] * lift]])
    return mm, cc, kk


def ts_system(speed, k_a):
    """Newmark (average acceleration) residual of M a + C v + K x = 0, linearized."""
    mm, cc, kk = ts_matrices(speed, k_a)

    def residual(xn, x, u):
        rx = xn["x"] - x["x"] - TS_DT * x["v"] - TS_DT**2 * (0.25 * x["a"] + 0.25 * xn["a"])
        rv = xn["v"] - x["v"] - TS_DT * 0.5 * (x["a"] + xn["a"])
        ra = mm @ xn["a"] + cc @ xn["v"] + kk @ xn["x"] - u
        return {"x": rx, "v": rv, "a": ra}

    z2 = jnp.zeros(2)
    x0 = {"x": z2, "v": z2, "a": z2}
    return jl.linearize(residual, None, x0, z2, dt=jnp.asarray(TS_DT))


def routh_hurwitz(speed, k_a):
    """Hurwitz determinant of det(M s^2 + C s + K) (zero at a Hopf crossing), numpy."""
    mm, cc, kk = ts_matrices(speed, k_a, xp=np)
    ent = lambda i, j: np.array([mm[i, j], cc[i, j], kk[i, j]])  # noqa: E731
    a4, a3, a2, a1, a0 = np.polysub(np.polymul(ent(0, 0), ent(1, 1)),
                                    np.polymul(ent(0, 1), ent(1, 0)))
    return a1 * a2 * a3 - a0 * a3**2 - a1**2 * a4, np.sqrt(a1 / a3)


def reference_flutter(k_a):
    v = brentq(lambda u: routh_hurwitz(u, k_a)[0], 0.05, 1.0, xtol=1e-15, rtol=1e-15)
    return v, routh_hurwitz(v, k_a)[1]


def test_typical_section_flutter_and_divergence():
    k_a = 1.0
    v_ref, w_ref = reference_flutter(k_a)
    v_div = np.sqrt(2 * k_a / (TS["e"] * TS["area"] * TS["cla"] * TS["rho"]))  # K singular
    speeds = jnp.linspace(0.1, 2.0, 96)
    sweep = jl.eigen_sweep(lambda v: ts_system(v, jnp.asarray(k_a)), speeds)
    res = jl.find_crossings(sweep)
    # linear interpolation between sweep points (dV = 0.02): error O(dV^2) ~ 1e-3 relative
    np.testing.assert_allclose(res.flutter_speed_m_s, v_ref, rtol=2e-3)
    # the trapezoidal rule maps the imaginary axis onto the unit circle exactly, so the
    # discrete flutter speed is the continuous one; the frequency maps as 2/dt atan(w dt/2)
    w_disc = 2 / TS_DT * np.arctan(w_ref * TS_DT / 2)
    np.testing.assert_allclose(res.flutter_frequency_rad_s, w_disc, rtol=5e-3)
    np.testing.assert_allclose(res.divergence_speed_m_s, v_div, rtol=2e-3)
    # Newton refinement: exact to the eigen-solver's accuracy (1e-9)
    fp = jl.flutter_speed(lambda v, p: ts_system(v, p), jnp.asarray(k_a),
                          float(res.flutter_speed_m_s))
    np.testing.assert_allclose(fp.speed_m_s, v_ref, rtol=1e-9)
    np.testing.assert_allclose(fp.frequency_rad_s, w_disc, rtol=1e-9)
    assert abs(float(fp.eigenvalue.real)) < 1e-9


def test_flutter_speed_derivative():
    k_a = jnp.asarray(1.0)
    fn = lambda v, p: ts_system(v, p)  # noqa: E731
    v0 = reference_flutter(1.0)[0]
    grad = jax.grad(lambda p: jl.flutter_speed(fn, p, v0).speed_m_s)(k_a)
    # references: central FD (h = 1e-5) of the Routh-Hurwitz flutter speed and of our own
    # flutter speed; FD truncation ~h^2 and Newton/brentq tolerances 1e-12 -> 1e-6 relative
    h = 1e-5
    fd_ref = (reference_flutter(1.0 + h)[0] - reference_flutter(1.0 - h)[0]) / (2 * h)
    fd_own = (jl.flutter_speed(fn, k_a + h, v0).speed_m_s
              - jl.flutter_speed(fn, k_a - h, v0).speed_m_s) / (2 * h)
    np.testing.assert_allclose(grad, fd_ref, rtol=1e-6)
    np.testing.assert_allclose(grad, fd_own, rtol=1e-6)
    # forward mode and jit give the same derivative, and the frequency derivative matches FD
    _, t = jax.jvp(lambda p: jl.flutter_speed(fn, p, v0), (k_a,), (jnp.ones(()),))
    np.testing.assert_allclose(t.speed_m_s, grad, rtol=1e-12)
    fd_w = (jl.flutter_speed(fn, k_a + h, v0).frequency_rad_s
            - jl.flutter_speed(fn, k_a - h, v0).frequency_rad_s) / (2 * h)
    np.testing.assert_allclose(t.frequency_rad_s, fd_w, rtol=1e-5)
    jit_grad = jax.jit(jax.grad(lambda p: jl.flutter_speed(fn, p, v0).speed_m_s))(k_a)
    np.testing.assert_allclose(jit_grad, grad, rtol=1e-12)


def test_identity_states_solve():
    # An oscillator loaded by a wake-like delay line of its own displacement (the line's rows
    # of E are the identity's, and the oscillator's row depends on the line's next values):
    # the structured solve (factor E only on the oscillator's states) equals the dense one.
    def residual(xn, x, u):
        r = oscillator_residual(xn, x, {"force": u["force"] - 30.0 * jnp.sum(
            0.7 ** jnp.arange(8) * xn["wake"])}, k3=0.0)
        r["wake"] = xn["wake"] - jnp.concatenate([x["x"][None], 0.99 * x["wake"][:-1]])
        return r

    x0 = dict(ZERO_STATE, wake=jnp.zeros(8))
    ss = jl.linearize(residual, None, x0, ZERO_INPUT, dt=jnp.asarray(DT))
    assert ss.states.names[2:4] == ("wake[0]", "wake[1]")  # dict keys sorted: a, v, wake, x
    us = jnp.sin(jnp.arange(200.0) * 0.2)[:, None]
    dense = ss.simulate(None, us)
    tan = jl.tangent(residual, None, x0, ZERO_INPUT, dt=jnp.asarray(DT))
    structured = tan.simulate(None, us, identity_states="wake[*]")
    amp = float(jnp.max(jnp.abs(dense.x)))
    np.testing.assert_allclose(structured.x, dense.x, rtol=0, atol=1e-12 * amp)
