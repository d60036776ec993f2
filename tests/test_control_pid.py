"""Discrete PID (Eq. 17 of the seed paper), its adapter to the coupled march, the linear closed
loop (LTI, timing, critical gain) and the limited, differentiable closed-loop march. Tiny
synthetic systems only."""

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
import pytest

from jaxsharp.control import (
    PID,
    PIDController,
    SensorFilter,
    close_loop,
    critical_gain,
    pid_state_space,
    simulate_closed_loop,
)
from jaxsharp.coupled import CoupledOutputs
from jaxsharp.linear import eigen, from_matrices

DT = 0.05
SENSORS = ("moment", "rate")
ACTUATORS = ("aileron", "flap")


def run(pid, ys, dt=DT, y0=None):
    """Commands of ``pid`` over measurements ``ys`` (N, n_s), initialised from ``y0``
    (default ``ys[0]``), eagerly."""
    ys = jnp.asarray(ys, jnp.float64)
    state = pid.init(ys[0] if y0 is None else jnp.asarray(y0, jnp.float64), dt=dt)
    us = []
    for y in ys:
        u, state = pid.step(y, state, jnp.asarray(dt))
        us.append(u)
    return np.asarray(jnp.stack(us))


@pytest.fixture(scope="module")
def plant():
    """6 states, inputs (aileron, gust, flap), outputs (moment, other, rate), E != I, spectral
    radius 0.9, a gust feedthrough ``D[:, gust] != 0`` and no actuator feedthrough."""
    rng = np.random.default_rng(3)
    n = 6
    m = rng.standard_normal((n, n))
    a_x = 0.9 * m / np.max(np.abs(np.linalg.eigvals(m)))
    e = np.eye(n) + 0.2 * rng.standard_normal((n, n))
    d = np.zeros((3, 3))
    d[:, 1] = rng.standard_normal(3)
    return from_matrices(e @ a_x, rng.standard_normal((n, 3)), rng.standard_normal((3, n)), d,
                         DT, E=e, input_names=["aileron", "gust", "flap"],
                         output_names=["moment", "other", "rate"])


@pytest.fixture(scope="module")
def mimo_pid():
    return PID([[0.3, -0.1], [0.05, 0.2]], [[0.5, 0.0], [0.1, 0.4]],
               [[0.01, 0.002], [0.0, 0.005]], Tf=[0.02, 0.05])


@pytest.fixture(scope="module")
def gusts():
    rng = np.random.default_rng(7)
    t = DT * np.arange(60)
    base = np.where(t < 0.5, 0.5 * (1 - np.cos(2 * np.pi * t / 0.5)), 0.0)
    return jnp.asarray(base[None, :, None] * (1.0 + 0.3 * rng.standard_normal((3, 1, 1))))


# ------------------------------------------------------------------------------------------------
# The law
# ------------------------------------------------------------------------------------------------


def test_eq17_closed_form_mimo_random_errors():
    """Unfiltered MIMO PID == Eq. 17 on a random error history, e_{-1} = e_0 (init(y0))."""
    rng = np.random.default_rng(0)
    kp, ki, kd = (rng.standard_normal((2, 3)) for _ in range(3))
    r = rng.standard_normal(3)
    ys = rng.standard_normal((12, 3))
    u = run(PID(kp, ki, kd, setpoint=r), ys)
    e = r - ys
    e_prev = np.concatenate([e[:1], e[:-1]])
    want = e @ kp.T + DT * np.cumsum(e, axis=0) @ ki.T + (e - e_prev) @ kd.T / DT
    np.testing.assert_allclose(u, want, rtol=1e-12, atol=1e-12)
    assert u.shape == (12, 2)


def test_constant_error_step_and_no_false_derivative_kick():
    """Constant error e: u_k = Kp e + Ki dt (k+1) e, plus Kd e / dt at k = 0 only when the
    error steps there (init from y = 0); none when init sees the same measurement."""
    kp, ki, kd, e = 2.0, 3.0, 0.1, 0.7
    pid = PID(kp, ki, kd)
    k = np.arange(8)
    steady = kp * e + ki * DT * (k + 1) * e
    ys = np.full((8, 1), -e)
    np.testing.assert_allclose(run(pid, ys)[:, 0], steady, rtol=1e-13)
    kick = steady + np.where(k == 0, kd * e / DT, 0.0)
    np.testing.assert_allclose(run(pid, ys, y0=[0.0])[:, 0], kick, rtol=1e-13)


def test_derivative_filter_closed_form():
    """Backward-Euler filter on a unit error step: d_k = Kd/(Tf+dt) (Tf/(Tf+dt))^k, whose sum
    times dt is Kd (the area of Kd times a unit step's derivative)."""
    kd, tf = 0.3, 0.12
    u = run(PID(0.0, 0.0, kd, Tf=tf), np.full((400, 1), -1.0), y0=[0.0])[:, 0]
    k = np.arange(400)
    np.testing.assert_allclose(u, kd / (tf + DT) * (tf / (tf + DT)) ** k, rtol=1e-12)
    assert abs(u.sum() * DT - kd) < 1e-12


@pytest.mark.parametrize("smooth", [False, True])
def test_limits_respected(smooth):
    rng = np.random.default_rng(1)
    u_max, rate = 0.4, 2.0
    ys = np.cumsum(rng.standard_normal((80, 1)), axis=0)
    pid = PID(1.5, 4.0, 0.05, Tf=0.02, u_max=u_max, rate_max=rate, smooth=smooth)
    u = run(pid, ys)[:, 0]
    free = run(PID(1.5, 4.0, 0.05, Tf=0.02), ys)[:, 0]
    assert np.max(np.abs(free)) > 3 * u_max  # the limits are active
    assert np.max(np.abs(u)) <= u_max * (1 + 1e-14)
    assert np.max(np.abs(np.diff(np.concatenate([[0.0], u])))) <= rate * DT * (1 + 1e-12)
    assert np.max(np.abs(u)) > 0.9 * u_max


def test_smooth_limits_close_to_hard_and_differentiable_at_the_limit():
    ys = 1e-3 * np.sin(np.arange(30))[:, None]  # commands ~1 % of the limits
    kw = dict(Tf=0.02, u_max=0.5, rate_max=5.0)
    hard = run(PID(2.0, 1.0, 0.01, **kw), ys)
    soft = run(PID(2.0, 1.0, 0.01, smooth=True, **kw), ys)
    diff = np.max(np.abs(soft - hard)) / np.max(np.abs(hard))
    assert 0 < diff < 1e-3

    def u_of(kp, smooth):  # one step from rest at exactly |v| = u_max
        pid = PID(kp, u_max=0.5, rate_max=100.0, smooth=smooth)
        return pid.step(jnp.array([-1.0]), pid.init(jnp.array([0.0])), jnp.asarray(DT))[0][0]

    g = jax.grad(u_of)(jnp.asarray(0.5), True)
    fd = (u_of(0.5 + 1e-6, True) - u_of(0.5 - 1e-6, True)) / 2e-6
    assert np.isfinite(g) and g > 0.1
    assert abs(g - fd) < 1e-8
    assert jax.grad(u_of)(jnp.asarray(0.6), False) == 0.0  # hard: nothing past the limit


def _overshoot(pid):
    """Overshoot of y after a unit setpoint step on x+ = 0.98 x + 0.02 u, y = x."""
    plant = from_matrices([[0.98]], [[0.02]], [[1.0]], [[0.0]], DT)
    y = simulate_closed_loop(plant, pid, ["y[0]"], ["u[0]"], jnp.zeros((300, 0))).y[:, 0]
    return float(jnp.max(y) - 1.0), float(jnp.abs(y[-1] - 1.0))


def test_anti_windup_reduces_overshoot():
    kw = dict(setpoint=1.0, u_max=1.5)
    none, _ = _overshoot(PID(2.0, 3.0, **kw))
    back, settled = _overshoot(PID(2.0, 3.0, Kt=5.0, **kw))
    clamp, _ = _overshoot(PID(2.0, 3.0, clamp=True, **kw))
    assert none > 0.2
    assert back < 0.5 * none and clamp < 0.5 * none
    assert settled < 1e-2  # it still reaches the setpoint


def test_shapes_and_promotion():
    siso = PID(2.0, 1.0)
    assert siso.Kp.shape == (1, 1) and siso.Tf.shape == (1,) and siso.setpoint.shape == (1,)
    pid = PID(np.ones((2, 3)), 0.5, u_max=[1.0, 2.0])
    assert pid.Ki.shape == (2, 3) and np.all(pid.Ki == 0.5) and pid.n_actuators == 2
    u, state = pid.step(jnp.ones(3), pid.init(jnp.zeros(3)), jnp.asarray(DT))
    assert u.shape == (2,) and state.error_prev.shape == (3,) and state.integral.shape == (2,)
    with pytest.raises(ValueError, match=r"y must have shape \(3,\)"):
        pid.step(jnp.ones(2), state, jnp.asarray(DT))


@pytest.mark.parametrize("kwargs, match", [
    (dict(Kp=np.ones((2, 3)), Ki=np.ones((3, 2))), r"PID.Ki must have shape \(2, 3\)"),
    (dict(Kp=np.ones(2)), r"PID.Kp must have shape \(n_actuators, n_sensors\)"),
    (dict(Kp=1.0, Tf=-0.1), r"PID.Tf must be finite and >= 0"),
    (dict(Kp=1.0, u_max=0.0), r"PID.u_max must be > 0"),
    (dict(Kp=1.0, rate_max=-1.0), r"PID.rate_max must be > 0"),
    (dict(Kp=np.nan), r"PID.Kp must be finite"),
    (dict(Kp=np.ones((2, 2)), Tf=[0.1, 0.1, 0.1]), r"PID.Tf must have shape \(2,\)"),
])
def test_bad_inputs(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PID(**kwargs)


def test_value_checks_skipped_for_tracers():
    """A traced Tf cannot be checked (the concrete one raises, above): no error under jit."""
    assert jax.jit(lambda tf: PID(1.0, Tf=tf).Tf[0])(-1.0) == -1.0


# ------------------------------------------------------------------------------------------------
# Adapter to the coupled march
# ------------------------------------------------------------------------------------------------


def _outputs(rng, n_controls=3, n_thrust=1):
    r = lambda *s: jnp.asarray(rng.standard_normal(s))  # noqa: E731
    return CoupledOutputs(r(), r(3), r(3), r(3), r(3), r(4, 6), r(), r(3), r(3), r(3), r(),
                          jnp.zeros(n_controls), jnp.zeros(n_thrust), jnp.asarray(0),
                          jnp.asarray(3), r())


@pytest.mark.parametrize("lag, filtered", [(0.0, False), (0.08, False), (0.08, True)])
def test_pid_controller_matches_array_pid(lag, filtered):
    rng = np.random.default_rng(5)
    f = SensorFilter.notch([1.5, 3.0, 2.0], 0.05, 0.5, n=3) if filtered else None
    pid = PID(rng.standard_normal((2, 3)), rng.standard_normal((2, 3)),
              0.01 * rng.standard_normal((2, 3)), Tf=0.03, u_max=2.0, rate_max=30.0,
              sensor_filter=f)
    ctrl = PIDController(pid, [("root_moment_b", (1,)), ("w_a", 1), "tip_deflection"],
                         [0, ((1, 1.0), (2, -1.0))], DT, lag=lag)
    outs = [_outputs(rng) for _ in range(6)]
    ys = np.array([[o.root_moment_b[1], o.w_a[1], o.tip_deflection] for o in outs])
    u = run(pid, ys - ys[0])  # deviations from the initial measurement
    p, pos = np.zeros_like(u), np.zeros(2)
    for k in range(len(u)):
        pos = (lag * pos + DT * u[k]) / (lag + DT)
        p[k] = pos
    want = np.stack([p[:, 0], p[:, 1], -p[:, 1]], axis=1)
    cstate = ctrl.init(outs[0])
    got = []
    for k, o in enumerate(outs):
        cmd, cstate = ctrl(k * DT, o, cstate)
        got.append(cmd.controls)
    np.testing.assert_allclose(np.stack(got), want, rtol=1e-13, atol=1e-15)
    assert np.max(np.abs(want)) > 1e-2


def test_pid_controller_thrust_channels():
    """Actuators on 'thrust[p]' channels: the thrust increments (N) M_T p beside the control
    increments M p; a controller without one leaves the thrust to the march (None)."""
    rng = np.random.default_rng(7)
    pid = PID(rng.standard_normal((2, 2)), 0.0, 0.01 * rng.standard_normal((2, 2)), Tf=0.03)
    both = (("thrust[0]", 1.0), ("thrust[1]", 1.0))
    ctrl = PIDController(pid, ["lift", ("w_a", 1)], [both, ((1, 1.0), ("thrust[1]", -0.5))], DT,
                         lag=0.05)
    outs = [_outputs(rng, n_thrust=2) for _ in range(5)]
    ys = np.array([[o.lift, o.w_a[1]] for o in outs])
    u = run(pid, ys - ys[0])
    p, pos = np.zeros_like(u), np.zeros(2)
    for k in range(len(u)):
        pos = (0.05 * pos + DT * u[k]) / (0.05 + DT)
        p[k] = pos
    cstate = ctrl.init(outs[0])
    controls, thrust = [], []
    for k, o in enumerate(outs):
        cmd, cstate = ctrl(k * DT, o, cstate)
        controls.append(cmd.controls)
        thrust.append(cmd.thrust)
    np.testing.assert_allclose(np.stack(controls), np.stack([0 * p[:, 0], p[:, 1], 0 * p[:, 0]],
                                                            1), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(np.stack(thrust), np.stack([p[:, 0], p[:, 0] - 0.5 * p[:, 1]], 1),
                               rtol=1e-13, atol=1e-15)
    assert np.max(np.abs(p)) > 1e-2
    plain = PIDController(PID(1.0), ["lift"], [1], DT)
    assert plain(0.0, outs[1], plain.init(outs[0]))[0].thrust is None
    with pytest.raises(ValueError, match="'thrust\\[2\\]' out of range: the model has 2"):
        bad = PIDController(PID(1.0), ["lift"], ["thrust[2]"], DT)
        bad(0.0, outs[1], bad.init(outs[0]))
    with pytest.raises(ValueError, match="a channel is a control index"):
        PIDController(PID(1.0), ["lift"], ["thrust(0)"], DT)


def test_pid_controller_setpoint_and_errors():
    rng = np.random.default_rng(6)
    o = _outputs(rng)
    ctrl = PIDController(PID(2.0), ["lift"], [1], DT, setpoint=0.5)
    cmd, _ = ctrl(0.0, o, ctrl.init(o))
    np.testing.assert_allclose(cmd.controls, [0.0, 2.0 * (0.5 - float(o.lift)), 0.0], rtol=1e-14)
    with pytest.raises(ValueError, match="not a CoupledOutputs field"):
        PIDController(PID(1.0), ["nope"], [0], DT)
    with pytest.raises(ValueError, match="1 given for a PID with 2 sensors"):
        PIDController(PID(np.ones((1, 2))), ["lift"], [0], DT)
    with pytest.raises(ValueError, match="index down to one component"):
        bad = PIDController(PID(1.0), [("w_a", ())], [0], DT)
        bad.init(o)
    with pytest.raises(ValueError, match="channel 5 out of range"):
        bad = PIDController(PID(1.0), ["lift"], [5], DT)
        bad(0.0, o, bad.init(o))


# ------------------------------------------------------------------------------------------------
# Linear closed loop
# ------------------------------------------------------------------------------------------------


def test_pid_state_space_matches_step(mimo_pid):
    lti = pid_state_space(mimo_pid, DT)
    assert lti.states.names == ("pid.integral[0]", "pid.integral[1]", "pid.error_prev[0]",
                                "pid.error_prev[1]", "pid.derivative[0]", "pid.derivative[1]")
    ys = np.random.default_rng(2).standard_normal((10, 2))
    x0 = jnp.concatenate([jnp.zeros(2), -ys[0], jnp.zeros(2)])
    np.testing.assert_allclose(lti.simulate(x0, ys).y, run(mimo_pid, ys), rtol=1e-12,
                               atol=1e-14)
    assert pid_state_space(PID(1.0, 0.0, 0.2), DT).states.names == ("pid.error_prev[0]",)


@pytest.fixture(scope="module")
def hand_loop(plant, mimo_pid, gusts):
    """A hand-written scan of the plant and pid.step (no limits), from a random x0."""
    s, a, w = np.array([0, 2]), np.array([0, 2]), np.array([1])
    x0 = jnp.asarray(np.random.default_rng(4).standard_normal(6))
    lu = jsl.lu_factor(plant.E)

    @jax.jit
    def loop(ws):
        def body(carry, wk):
            x, ps = carry
            u, ps = mimo_pid.step(plant.C[s] @ x + plant.D[s][:, w] @ wk, ps, plant.dt)
            y = plant.C @ x + plant.D[:, a] @ u + plant.D[:, w] @ wk
            return (jsl.lu_solve(lu, plant.A @ x + plant.B[:, a] @ u + plant.B[:, w] @ wk),
                    ps), (y, u)

        ps0 = mimo_pid.init(plant.C[s] @ x0 + plant.D[s][:, w] @ ws[0])
        return jax.lax.scan(body, (x0, ps0), ws)[1]

    return x0, loop(gusts[0])


def test_close_loop_timing_matches_hand_loop(plant, mimo_pid, gusts, hand_loop):
    x0, (y_hand, u_hand) = hand_loop
    cl = close_loop(plant, mimo_pid, SENSORS, ACTUATORS)
    assert cl.inputs.names == ("gust",)
    assert cl.outputs.names[-2:] == ("command.aileron", "command.flap")
    y0 = plant.C[np.array([0, 2])] @ x0 + plant.D[np.array([0, 2])][:, 1:2] @ gusts[0, 0]
    xc0 = jnp.concatenate([x0, jnp.zeros(2), -y0, jnp.zeros(2)])
    out = cl.simulate(xc0, gusts[0]).y
    ref = jnp.concatenate([y_hand, u_hand], axis=1)
    assert float(jnp.max(jnp.abs(u_hand))) > 1e-2
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12 * float(jnp.max(jnp.abs(ref))))
    # the limited march with no limits active is the same loop
    sim = simulate_closed_loop(plant, mimo_pid, SENSORS, ACTUATORS, gusts[0], x0)
    np.testing.assert_allclose(sim.y, y_hand, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sim.u, u_hand, rtol=1e-12, atol=1e-14)


def test_close_loop_lag_matches_march(plant, mimo_pid, gusts):
    lag = jnp.array([0.04, 0.1])
    cl = close_loop(plant, mimo_pid, SENSORS, ACTUATORS, actuator_lag=lag)
    assert cl.n_states == 6 + 6 + 2
    sim = simulate_closed_loop(plant, mimo_pid, SENSORS, ACTUATORS, gusts[1],
                               actuator_lag=lag)
    y0 = plant.D[np.array([0, 2])][:, 1:2] @ gusts[1, 0]
    xc0 = jnp.concatenate([jnp.zeros(8), -y0, jnp.zeros(4)])
    out = cl.simulate(xc0, gusts[1]).y
    ref = jnp.concatenate([sim.y, sim.u], axis=1)
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12 * float(jnp.max(jnp.abs(ref))))


def test_close_loop_rejects_feedthrough_and_bad_names(plant, mimo_pid):
    bad = eqx.tree_at(lambda p: p.D, plant, plant.D.at[0, 0].set(1.0))
    with pytest.raises(ValueError, match="algebraic loop"):
        close_loop(bad, mimo_pid, SENSORS, ACTUATORS)
    with pytest.raises(KeyError, match="sensors"):
        close_loop(plant, mimo_pid, ("moment", "nope"), ACTUATORS)
    with pytest.raises(ValueError, match="2 sensors and 1 actuators"):
        close_loop(plant, mimo_pid, SENSORS, ("aileron",))


def test_critical_gain_first_order_plant():
    """x+ = a x + b u, y = x, u = -g Kp y: pole a - b g Kp; |pole| = 1 at g Kp = (a+1)/b (and
    (a-1)/b for an unstable plant)."""
    a, b, kp = 0.5, 2.0, 0.2
    plant = from_matrices([[a]], [[b]], [[1.0]], [[0.0]], DT)
    pid = PID(kp)
    z = eigen(close_loop(plant, pid, ["y[0]"], ["u[0]"]), vectors=False, z_min=0.0).z
    np.testing.assert_allclose(z, [a - b * kp], atol=1e-14)
    g = critical_gain(plant, pid, ["y[0]"], ["u[0]"], 1.0)
    assert abs(g * kp - (a + 1) / b) < 1e-10
    assert critical_gain(plant, pid, ["y[0]"], ["u[0]"], -1.0) == 0.0
    a = 1.2
    unstable = from_matrices([[a]], [[b]], [[1.0]], [[0.0]], DT)
    pid = PID(0.5)  # pole 0.2
    assert abs(critical_gain(unstable, pid, ["y[0]"], ["u[0]"], 1.0) * 0.5 - (a + 1) / b) < 1e-10
    assert abs(critical_gain(unstable, pid, ["y[0]"], ["u[0]"], -1.0) * 0.5 - (a - 1) / b) < 1e-10


# ------------------------------------------------------------------------------------------------
# Limited march: gradients, vmap, no retrace
# ------------------------------------------------------------------------------------------------


def _limited(kp):
    return PID(kp, [[0.5, 0.0], [0.1, 0.4]], [[0.01, 0.002], [0.0, 0.005]], Tf=[0.02, 0.05],
               u_max=[0.3, 0.2], rate_max=[4.0, 3.0], Kt=2.0, smooth=True)


KP = np.array([[0.6, -0.2], [0.1, 0.5]])


def test_gradient_of_peak_loss_vs_finite_differences(plant, gusts):
    def loss(kp):
        r = simulate_closed_loop(plant, _limited(kp), SENSORS, ACTUATORS, 3.0 * gusts[0])
        m = r.y[:, 0] ** 2  # KS aggregate of the squared moment, rho = 50
        return jnp.max(m) + jnp.log(jnp.sum(jnp.exp(50.0 * (m - jnp.max(m))))) / 50.0

    grad = np.asarray(jax.grad(loss)(jnp.asarray(KP)))
    n0 = eqx.debug.get_num_traces(simulate_closed_loop.jitted)
    eps = 1e-5
    fd = np.zeros_like(KP)
    for i in np.ndindex(KP.shape):
        d = np.zeros_like(KP)
        d[i] = eps
        fd[i] = (loss(KP + d) - loss(KP - d)) / (2 * eps)
    # a saturating run: the smooth limits matter for the gradient
    u = simulate_closed_loop(plant, _limited(KP), SENSORS, ACTUATORS, 3.0 * gusts[0]).u
    assert float(jnp.max(jnp.abs(u[:, 0]))) > 0.8 * 0.3
    assert np.max(np.abs(grad)) > 1e-3
    rel = np.max(np.abs(grad - fd)) / np.max(np.abs(grad))
    assert rel < 1e-6, rel
    # new gains (and new limits, anti-windup gain, setpoint, gusts): no new trace
    other = eqx.tree_at(lambda p: (p.u_max, p.Kt, p.setpoint), _limited(2 * KP),
                        (jnp.array([0.5, 0.5]), jnp.array([0.0, 1.0]), jnp.array([0.1, 0.0])))
    simulate_closed_loop(plant, other, SENSORS, ACTUATORS, gusts[2])
    assert eqx.debug.get_num_traces(simulate_closed_loop.jitted) == n0


def test_vmap_over_gusts_equals_loop(plant, gusts):
    pid = _limited(KP)

    def peak(w):
        return simulate_closed_loop(plant, pid, SENSORS, ACTUATORS, w).y

    batched = jax.vmap(peak)(3.0 * gusts)
    looped = jnp.stack([peak(3.0 * w) for w in gusts])
    assert float(jnp.max(jnp.abs(looped[0] - looped[1]))) > 1e-3
    np.testing.assert_allclose(batched, looped, rtol=1e-12, atol=1e-13)


# ------------------------------------------------------------------------------------------------
# Sensor filter (second-order sections by Tustin with prewarping)
# ------------------------------------------------------------------------------------------------


def _prototype(f: SensorFilter, w_rad_s):
    """The continuous prototype H_j(i w) (F, n) from the coefficients (numpy)."""
    s_ = 1j * np.asarray(w_rad_s)[:, None]
    num, den = np.asarray(f.num), np.asarray(f.den)
    return ((num[:, 0] * s_ ** 2 + num[:, 1] * s_ + num[:, 2])
            / (den[:, 0] * s_ ** 2 + den[:, 1] * s_ + den[:, 2]))


FILTERS = {
    "notch": SensorFilter.notch(2.66, 0.05, 0.5),
    "lead_lag": SensorFilter.lead_lag(1.0, 4.0),
    "low_pass": SensorFilter.low_pass(3.0),
}


@pytest.mark.parametrize("name", list(FILTERS))
def test_sensor_filter_frequency_response_analytic(name):
    """The discrete section's response: its coefficients' polynomial ratio, its state-space
    matrices C (zI - A)^-1 B + D, and the prototype at the warped frequency k tan(w dt / 2)
    agree to round-off; at the prewarp frequency the prototype's value itself (closed forms:
    the notch's depth zeta_z / zeta_p, the lead-lag's phase atan(w/w_z) - atan(w/w_p) at
    sqrt(w_z w_p), the Butterworth's -i/sqrt(2) at its corner); unit DC gain."""
    dt = 1.0 / 30.0
    f = FILTERS[name]
    freqs = np.linspace(0.0, 0.49 / dt, 97)
    h = np.asarray(f.frequency_response(freqs, dt))[:, 0]
    A, B, C, D = (np.asarray(m) for m in f.matrices(dt))
    h_ss = np.array([(C @ np.linalg.solve(np.exp(2j * np.pi * fr * dt) * np.eye(2) - A, B)
                      + D)[0, 0] for fr in freqs])
    wp = float(f.prewarp_rad_s[0])
    k = wp / np.tan(0.5 * wp * dt)
    h_warp = _prototype(f, k * np.tan(np.pi * freqs * dt))[:, 0]
    np.testing.assert_allclose(h_ss, h, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(h_warp, h, rtol=1e-12, atol=1e-13)
    at = complex(np.asarray(f.frequency_response(wp / (2 * np.pi), dt))[0, 0])
    want = {"notch": 0.05 / 0.5,  # real at the centre: the depth zeta_z / zeta_p
            "lead_lag": 2.0 * np.exp(1j * (np.arctan(2.0) - np.arctan(0.5))),  # |H| sqrt(4/1)
            "low_pass": -1j / np.sqrt(2.0)}[name]  # 1 / (2 i zeta)
    assert abs(at - want) < 1e-12 * abs(want)
    assert abs(h[0] - 1.0) < 1e-13 and abs(float(f.dc_gain()[0]) - 1.0) < 1e-15


def test_sensor_filter_step_matches_lfilter_and_starts_steady():
    """step() (the state-space form) against scipy's direct-form lfilter of the same (b, a),
    per channel; from init(u0) a constant input gives dc_gain u0 at once."""
    from scipy.signal import lfilter

    dt = 0.02
    f = SensorFilter(np.stack([np.asarray(FILTERS[n].num[0]) for n in FILTERS]),
                     np.stack([np.asarray(FILTERS[n].den[0]) for n in FILTERS]),
                     [float(FILTERS[n].prewarp_rad_s[0]) for n in FILTERS])
    assert f.n_channels == 3
    u = np.random.default_rng(8).standard_normal((80, 3))
    state, ys = jnp.zeros((3, 2)), []
    step = eqx.filter_jit(SensorFilter.step)  # jitted against the plain step below
    for uk in u:
        y, state = step(f, uk, state, dt)
        ys.append(y)
    b, a = (np.asarray(m) for m in f.coefficients(dt))
    ref = np.stack([lfilter(b[j], a[j], u[:, j]) for j in range(3)], 1)
    np.testing.assert_allclose(np.stack(ys), ref, rtol=1e-11, atol=1e-12)
    y_plain, _ = f.step(u[0], jnp.ones((3, 2)), dt)
    np.testing.assert_allclose(step(f, u[0], jnp.ones((3, 2)), dt)[0], y_plain, rtol=1e-14)
    u0 = jnp.array([0.7, -1.3, 2.0])
    state = f.init(u0, dt)
    for _ in range(5):
        y, state = f.step(u0, state, dt)
        np.testing.assert_allclose(y, u0, rtol=1e-13)
    with pytest.raises(ValueError, match=r"den\[:, 2\]"):
        SensorFilter([1.0, 0.0, 1.0], [1.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="sensor_filter must be a SensorFilter of 2 channels"):
        PID(np.ones((1, 2)), sensor_filter=SensorFilter.notch(1.0, 0.1, 0.5))
    with pytest.raises(ValueError, match="needs dt"):
        PID(1.0, sensor_filter=SensorFilter.notch(1.0, 0.1, 0.5)).init(jnp.zeros(1))


@pytest.fixture(scope="module")
def filtered_pid(mimo_pid):
    return eqx.tree_at(lambda p: p.sensor_filter, mimo_pid,
                       SensorFilter(np.stack([np.asarray(FILTERS["notch"].num[0]),
                                              np.asarray(FILTERS["lead_lag"].num[0])]),
                                    np.stack([np.asarray(FILTERS["notch"].den[0]),
                                              np.asarray(FILTERS["lead_lag"].den[0])]),
                                    [float(FILTERS["notch"].prewarp_rad_s[0]),
                                     float(FILTERS["lead_lag"].prewarp_rad_s[0])]),
                       is_leaf=lambda x: x is None)


def test_pid_with_sensor_filter_lti_and_closed_loop(plant, filtered_pid, gusts):
    """The filtered PID's LTI (filter states last) equals its step; close_loop's descriptor
    system equals the limited march with no limits active (the filter in both)."""
    pid = filtered_pid
    lti = pid_state_space(pid, DT)
    assert lti.states.names[-4:] == ("pid.sensor_filter[0,0]", "pid.sensor_filter[0,1]",
                                     "pid.sensor_filter[1,0]", "pid.sensor_filter[1,1]")
    ys = np.random.default_rng(9).standard_normal((30, 2))
    f = pid.sensor_filter
    x0 = jnp.concatenate([jnp.zeros(2), -f.dc_gain() * ys[0], jnp.zeros(2),
                          f.init(ys[0], DT).reshape(-1)])
    u = run(pid, ys)
    assert np.max(np.abs(u - run(eqx.tree_at(lambda p: p.sensor_filter, pid, None), ys))) > 1e-2
    np.testing.assert_allclose(lti.simulate(x0, ys).y, u, rtol=1e-12, atol=1e-13)
    cl = close_loop(plant, pid, SENSORS, ACTUATORS)
    sim = simulate_closed_loop(plant, pid, SENSORS, ACTUATORS, gusts[0])
    y0 = plant.D[np.array([0, 2])][:, 1:2] @ gusts[0, 0]
    xc0 = jnp.concatenate([jnp.zeros(8), -f.dc_gain() * y0, jnp.zeros(2),
                           f.init(y0, DT).reshape(-1)])
    out = cl.simulate(xc0, gusts[0]).y
    ref = jnp.concatenate([sim.y, sim.u], axis=1)
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12 * float(jnp.max(jnp.abs(ref))))


def test_sensor_filter_gradient_vs_finite_differences(plant, gusts):
    """d(peak loss)/d(notch frequency, depth) through the jitted limited march, against
    central differences; a new filter frequency reuses the compiled program."""
    def pid_of(theta):
        f = SensorFilter.notch(theta[0], theta[1], 0.5, n=2)
        return eqx.tree_at(lambda p: p.sensor_filter, _limited(KP), f,
                           is_leaf=lambda x: x is None)

    def loss(theta):
        r = simulate_closed_loop(plant, pid_of(theta), SENSORS, ACTUATORS, 3.0 * gusts[0])
        m = r.y[:, 0] ** 2
        return jnp.max(m) + jnp.log(jnp.sum(jnp.exp(50.0 * (m - jnp.max(m))))) / 50.0

    theta = jnp.array([2.0, 0.1])
    grad = np.asarray(jax.grad(loss)(theta))
    n0 = eqx.debug.get_num_traces(simulate_closed_loop.jitted)
    fd = []
    for i, h in enumerate((1e-5, 1e-6)):
        e = jnp.zeros(2).at[i].set(h)
        fd.append((float(loss(theta + e)) - float(loss(theta - e))) / (2 * h))
    assert eqx.debug.get_num_traces(simulate_closed_loop.jitted) == n0
    assert np.all(np.abs(grad) > 1e-4)
    np.testing.assert_allclose(grad, fd, rtol=1e-6)
