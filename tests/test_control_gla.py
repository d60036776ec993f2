"""Gust-load alleviation (issue 12): a PID from the root bending moment to the symmetric
outboard ailerons around the hale's linear gust model (jaxsharp.control._gla, _tuning).

One linear gust model (the lead's mesh, 12 frozen wake rows, U dt = c: the compiled
linearization is shared with tests/test_encounter*.py through the persistent cache), 200 steps
(6.7 s of flight at dt = 1/30 s), the 1-cos gust of intensity 0.01 U = 0.3 m/s.

Measured (408 states): critical length 46.06 m, open-loop peak dRBM 54.36 N m (negative: RBM <
0 is up-bending here); +1 deg of aileron_sym (trailing edges down) gives dRBM -38.7 N m after
1.7 s, so alleviation needs u = +k dRBM, i.e. Kp < 0 in the PID's e = -y convention. The
RBM -> aileron_sym loop loses stability at |Kp| = 4.766e-3 rad/(N m) (a 2.66 Hz elastic mode,
s = +0.12 + 16.7i 1/s at 1.01x), where the reduction at the critical gust is ~79 %; at half of
it (6 dB gain margin) 74.4 % at the critical gust and 69.3 % of the design load over 20-90 m
(seed Fig. 8: 68 %), with 2.3 deg of aileron.

Richer law (issue 12, continued): RBM + tip deflection -> aileron_sym, Kp = (-4.341e-3
rad/(N m), -1.072 rad/m), Kd = 4.341e-4 rad s/(N m) on the RBM with Tf = 0.4 s, at half the
critical factor (1.821) of its direction (6 dB simultaneous gain margin): 78.7 % at the critical
gust (hand P 74.4 %), design 73.4 % (69.3 %), 87.7 % at 90 m, 2.58 deg, 14.0 deg/s (limits 10
deg, 100 deg/s). Clipped Adam on the ROM (gains in critical-gain units per sensor, 25 steps,
14.6 s) refines it to 77.9 % / design 73.9 % (its margin loop at |z| = 1.0005, within
tune_gla's margin_tol). The P law does not reach 80 % within the 6 dB margin: the elastic mode
at the loop's phase crossing (2.80 Hz, |G| = 210.7 N m/rad against 1131 at the gust's 0.65 Hz;
1/210.7 = 4.746e-3, the bisection's critical gain 4.739e-3) sets the gain; the P law at 0.25 /
0.5 / 0.6 / 0.7 / 0.8 / 0.9 of it: 56.0 / 73.8 / 77.7 / 80.6 / 82.7 / 84.3 % (design 51.8 /
68.4 / 71.5 / 73.6 / 75.6 / 77.3 %): 80 % needs a 3.1 dB margin. A notch on the mode
(SensorFilter.notch, 2.66 Hz, pole damping 0.1-0.35) lowers the critical gain to 0.66-0.91 of
the P law's (its phase lag moves the crossing to 1.6-2.1 Hz): 60.0-71.2 % at its 6 dB.
A lead-notch section on the RBM (zeros 3.5 Hz / 0.13 below poles 4.9 Hz / 0.12) moves the
crossing up to 3.68 Hz instead: its critical gain is 1.43x the P law's, and at half of it 81.0 %
at the critical gust (design 75.9 %), the 80 % goal, with the margin sensitive to the section's
place (5 % low: 2.9 dB; test_lead_notch_law_reaches_80_percent).
Nonlinear march (PIDController, root_moment_b[1] -> channel 3, 150 steps): hand P law peak dRBM
13.696 N m vs linear 13.941 N m (1.76 %). Thermal (Updraft 2 m/s, 60 m, 150 m ahead; altitude +
pitch -> elevator PD): |dh| 4.37 -> 1.82 m, |dtheta| 0.49 -> 3.34 deg, 5.84 deg of elevator; one
slow divergence at +2.97e-3 1/s with the thrust held, which a throttle loop (flight speed and
altitude -> both propellers, 2 N/(m/s), 0.2 N/m) removes: every resolved non-neutral closed-loop
eigenvalue then left of -0.043 1/s, |dV| 1.02 -> 0.90 m/s, |dT| 1.91 N per propeller.
"""

import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxsharp.cases import hale
from jaxsharp.control import (
    PID,
    SensorFilter,
    close_loop,
    closed_loop_encounter,
    closed_loop_matrix,
    closed_loop_stability,
    closed_loop_sweep,
    critical_loop_gain,
    gla_loss,
    tune_gla,
)
from jaxsharp.coupled import trim
from jaxsharp.encounter import (
    balanced_truncation,
    critical_gust_length,
    linear_encounter,
    one_minus_cosine,
)
from jaxsharp.encounter._response import _gust_at
from jaxsharp.linear import from_matrices

MESH = {"n_wing": 8, "n_tail": 2, "n_fin": 1, "n_fuselage": 2, "m_chordwise": 1}
U = 30.0
INTENSITY = 0.01 * U  # m/s
N_STEPS = 200
S = ("root_bending_moment",)
A = ("controls[aileron_sym]",)
OUT = ("root_bending_moment", "tip_deflection", "pitch_rate")
LIMIT = np.deg2rad(10.0)


@pytest.fixture(scope="module")
def hale_gust():
    from jaxsharp.encounter import linear_gust_model

    model = hale(**MESH)
    sol = trim(model, jnp.asarray(U))
    g = linear_gust_model(model, U, m_wake=12, trim_solution=sol)
    crit = critical_gust_length(g, INTENSITY, N_STEPS, lengths=jnp.arange(10.0, 150.0, 5.0))
    return g, float(crit.length)


def _critical_gain(g):
    """|Kp| at which the P loop RBM -> aileron_sym (Kp < 0) first adds an unstable eigenvalue
    (control.critical_loop_gain, bisection to 1e-4)."""
    return critical_loop_gain(g, PID(-1.0), S, A, lo=1e-4, hi=2e-2, rtol=1e-4)


@pytest.fixture(scope="module")
def p_law(hale_gust):
    g, _ = hale_gust
    k_c = _critical_gain(g)
    return k_c, PID(-0.5 * k_c)  # the hand-tuned law: 6 dB gain margin


def test_zero_gains_equal_open_loop_and_commands_replay(hale_gust):
    g, length = hale_gust
    field = one_minus_cosine(g, INTENSITY, length)
    open_ = linear_encounter(g, field, N_STEPS, sensors=OUT)
    zero = closed_loop_encounter(g, PID(0.0), S, A, field, N_STEPS, outputs=OUT)
    # the same operations with a zero command: equal to round-off of a few ulps of the peak
    err = float(jnp.max(jnp.abs(zero.y - open_.y)))
    print(f"zero gains vs open loop: max |dy| {err:.2e} (peak dRBM "
          f"{float(jnp.max(jnp.abs(open_['root_bending_moment']))):.3f} N m)")
    assert err <= 1e-13 * float(jnp.max(jnp.abs(open_.y)))
    assert float(jnp.max(jnp.abs(zero.commands))) == 0.0
    # a closed loop's commands fed open loop give its response (the timing of linear_encounter)
    pid = PID(-1e-3, -2e-3, -1e-4, Tf=0.1)
    cl = closed_loop_encounter(g, pid, S, A, field, N_STEPS, outputs=OUT)
    u = jnp.zeros((N_STEPS, len(g.inputs))).at[:, g.input_index(A)].set(cl.commands)
    replay = linear_encounter(g, field, N_STEPS, inputs=u, sensors=OUT)
    rel = float(jnp.max(jnp.abs(replay.y - cl.y)) / jnp.max(jnp.abs(cl.y)))
    print(f"closed loop vs its commands replayed open loop: {rel:.2e} relative")
    assert rel < 1e-12  # round-off of a 200-step march


def test_matches_close_loop_descriptor_system(hale_gust):
    g, length = hale_gust
    gs = g.select(OUT)
    b = jnp.concatenate([gs.b_gust, gs.b_u], 1)
    k3 = gs.b_gust.shape[1]
    names = [f"w[{i}]" for i in range(k3)] + list(gs.inputs)
    plant = from_matrices(gs.a, b, gs.c, jnp.zeros((len(OUT), b.shape[1])), gs.dt,
                          input_names=names,
                          output_names=list(gs.sensors))
    pid = PID(-1e-3, -2e-3, -1e-4, Tf=0.1)
    cl = close_loop(plant, pid, S, A)
    # the same transition matrix as closed_loop_matrix (states: plant, then the PID's)
    a_cl = np.asarray(closed_loop_matrix(gs, pid, S, A))
    err_a = np.max(np.abs(np.asarray(cl.A) - a_cl)) / np.max(np.abs(a_cl))
    # march the descriptor closed loop (E = I) with the gust inputs and the other inputs at 0
    field = one_minus_cosine(g, INTENSITY, length)
    w = np.asarray(jax.vmap(lambda k: _gust_at(g, field, k))(jnp.arange(N_STEPS)))
    w_all = np.concatenate([w, np.zeros((N_STEPS, cl.n_inputs - k3))], 1)
    A_, B_, C_ = (np.asarray(m) for m in (cl.A, cl.B, cl.C))
    x = np.zeros(cl.n_states)
    ys = [C_ @ x]
    for k in range(N_STEPS):
        x = A_ @ x + B_ @ w_all[k]
        ys.append(C_ @ x)
    ys = np.asarray(ys)[:, :len(OUT)]
    ours = np.asarray(closed_loop_encounter(g, pid, S, A, field, N_STEPS, outputs=OUT).y)
    err_y = np.max(np.abs(ours - ys)) / np.max(np.abs(ys))
    print(f"vs close_loop: transition matrix {err_a:.2e}, 200-step histories {err_y:.2e} "
          "relative")
    assert err_a < 1e-14 and err_y < 1e-11  # the same arithmetic in another order: round-off


def test_p_law_sign_gain_and_figures(hale_gust, p_law):
    """The seed's Fig. 8 study: RBM fed back to aileron_sym under the critical gust."""
    g, length = hale_gust
    k_c, pid = p_law
    field = one_minus_cosine(g, INTENSITY, length)
    open_ = linear_encounter(g, field, N_STEPS, sensors=OUT)
    n0 = eqx.debug.get_num_traces(closed_loop_encounter.jitted)
    rows = {}
    for f in (-0.25, 0.25, 0.5, 0.9):  # a new gain: the same compiled program
        r = closed_loop_encounter(g, PID(-f * k_c), S, A, field, N_STEPS, outputs=OUT)
        rows[f] = {s: float(jnp.max(jnp.abs(r[s]))) for s in OUT}
        rows[f]["u_deg"] = float(np.rad2deg(jnp.max(jnp.abs(r.commands))))
    assert eqx.debug.get_num_traces(closed_loop_encounter.jitted) - n0 <= 1
    op = {s: float(jnp.max(jnp.abs(open_[s]))) for s in OUT}
    st = closed_loop_stability(g, pid, S, A)
    print(f"critical |Kp| {k_c:.4e} rad/(N m); hand-tuned Kp = {float(pid.Kp[0, 0]):.4e}")
    print(f"open loop: {op}")
    for f, row in rows.items():
        print(f"Kp = {-f:+.2f} k_c: {row}, reduction "
              f"{100 * (1 - row['root_bending_moment'] / op['root_bending_moment']):.1f} %")
    print(f"hand-tuned loop: {st}")
    # the sign: u = +k dRBM (Kp < 0) alleviates, the other sign amplifies
    assert rows[0.25]["root_bending_moment"] < op["root_bending_moment"]
    assert rows[-0.25]["root_bending_moment"] > op["root_bending_moment"]
    red = 1 - rows[0.5]["root_bending_moment"] / op["root_bending_moment"]
    # measured 74.4 %: the 6 dB law alleviates at least 60 % within the 10 deg limit, stably
    assert red > 0.6 and rows[0.5]["u_deg"] <= 10.0 and st.new_unstable == 0
    assert rows[0.5]["tip_deflection"] < op["tip_deflection"]


def test_pitch_rate_wing_tail_balance(hale_gust, p_law):
    """Why the RBM -> aileron law raises the peak pitch rate here (+22 %) where the seed's
    Fig. 8 (d) shows it reduced. The gust's pitch rate is the small difference of two large
    opposite parts (the gust inputs split by collocation point, the linear model marched in
    numpy): the wing's lift increment ahead of the centre of mass alone pitches the nose up to
    +0.82 deg/s (at 1.03 s), the tail's alone down to -1.00 deg/s (1.10 s); together +0.011
    deg/s at t1 = 0.81 s (the gust's peak at the wing), -0.192 deg/s at t2 = 1.14 s (at the
    tail) and a +0.213 deg/s rebound at 1.80 s, the open-loop peak. The ailerons do what the
    seed says: trailing edges up they pitch the nose down (-1 deg held: -0.08 deg/s after 0.2 s)
    and take lift off the wing, i.e. off its nose-up part; the balance tips to the tail's
    nose-down: -0.257 deg/s at t2, the peak -0.260 deg/s at 1.17 s (the aileron part -0.064
    deg/s at t2, by superposition). Not the near-critical 2.66 Hz mode: below 1.5 Hz the peak
    grows too (+32 %), and the growth rises with the gain from +7 % at 0.1 k_c. The seed's text
    describes a wing-dominated (nose-up) gust pitch rate on its 32 + 8 panel, 4-chordwise mesh;
    on this 8 + 2 panel, 1-chordwise one the two parts nearly cancel."""
    g, length = hale_gust
    _, pid = p_law
    dt = float(g.dt)
    field = one_minus_cosine(g, INTENSITY, length)
    w = np.asarray(jax.vmap(lambda k: _gust_at(g, field, k))(jnp.arange(N_STEPS)))
    v = np.asarray(g.velocity_g)
    tail = np.repeat(np.asarray(g.points_g) @ (v / np.linalg.norm(v)) < -5.0, 3)
    a, b_g = np.asarray(g.a), np.asarray(g.b_gust)
    b_a = np.asarray(g.b_u[:, g.input_index(A)]).ravel()
    c_q = np.asarray(g.c[g.sensor_index(("pitch_rate",))]).ravel()

    def march(wk, uk=0.0):
        x, q = np.zeros(len(a)), [0.0]
        for k in range(N_STEPS):
            x = a @ x + b_g @ wk[k] + b_a * uk
            q.append(c_q @ x)
        return np.rad2deg(np.asarray(q))

    q_all, q_wing, q_tail = march(w), march(w * ~tail), march(w * tail)
    q_step = march(np.zeros_like(w), np.deg2rad(-1.0))  # aileron_sym -1 deg held, no gust
    op = linear_encounter(g, field, N_STEPS, sensors=OUT)
    cl = closed_loop_encounter(g, pid, S, A, field, N_STEPS, outputs=OUT)
    q_op, q_cl = (np.rad2deg(np.asarray(r["pitch_rate"])) for r in (op, cl))
    k_t2 = int(round((1.0 + length / 2 + 10.0) / float(g.u_inf) / dt))
    print(f"pitch rate (deg/s): wing-only gust max {q_wing.max():+.4f}, tail-only min "
          f"{q_tail.min():+.4f}, both: peak {q_all[np.argmax(np.abs(q_all))]:+.4f}; aileron "
          f"-1 deg at 0.2 s {q_step[6]:+.4f}; open {q_op[np.argmax(np.abs(q_op))]:+.4f} at "
          f"{dt * np.argmax(np.abs(q_op)):.2f} s, closed {q_cl[np.argmax(np.abs(q_cl))]:+.4f} at "
          f"{dt * np.argmax(np.abs(q_cl)):.2f} s; at t2 {q_op[k_t2]:+.4f} -> {q_cl[k_t2]:+.4f}")
    # the split is the linear model itself (round-off of the numpy march)
    np.testing.assert_allclose(q_all, q_op, rtol=0, atol=1e-10 * np.max(np.abs(q_op)))
    # two large opposite parts (measured +0.82 / -1.00 deg/s) and a small sum (0.21 deg/s)
    assert q_wing.max() > 3.0 * np.max(np.abs(q_all)) and q_tail.min() < -3.0 * np.max(
        np.abs(q_all))
    # the ailerons' own pitching: nose down for trailing edges up (the seed's mechanism)
    assert q_step[6] < 0.0
    # the closed loop: a larger, nose-down peak near t2 (measured +22 %, 1.17 s vs t2 1.14 s)
    assert 1.1 < np.max(np.abs(q_cl)) / np.max(np.abs(q_op)) < 1.4
    assert q_cl[np.argmax(np.abs(q_cl))] < 0.0 and abs(np.argmax(np.abs(q_cl)) - k_t2) <= 3


def test_sweep_matches_encounters(hale_gust, p_law):
    g, _ = hale_gust
    _, pid = p_law
    lengths = jnp.array([20.0, 46.06, 90.0])
    fields = jax.vmap(lambda L: one_minus_cosine(g, INTENSITY, L))(lengths)
    pk = closed_loop_sweep(g, pid, S, A, fields, N_STEPS)
    for i, L in enumerate(np.asarray(lengths)):
        r = closed_loop_encounter(g, pid, S, A, one_minus_cosine(g, INTENSITY, L), N_STEPS,
                                  outputs=OUT)
        u = np.asarray(r.commands[:, 0])
        rate = np.max(np.abs(np.diff(u, prepend=0.0))) / float(g.dt)
        print(f"L = {L} m: peak dRBM {float(pk['root_bending_moment'][i]):.4f} N m, "
              f"|u| {np.rad2deg(float(pk.command_peak[i, 0])):.3f} deg, "
              f"|du/dt| {np.rad2deg(float(pk.rate_peak[i, 0])):.2f} deg/s")
        # the same march vmapped: equal to round-off
        np.testing.assert_allclose(float(pk["root_bending_moment"][i]),
                                   float(jnp.max(jnp.abs(r["root_bending_moment"]))), rtol=1e-12)
        np.testing.assert_allclose(float(pk.command_peak[i, 0]), np.max(np.abs(u)), rtol=1e-12)
        np.testing.assert_allclose(float(pk.rate_peak[i, 0]), rate, rtol=1e-10)


@pytest.fixture(scope="module")
def rom(hale_gust):
    g, _ = hale_gust
    return balanced_truncation(g).model


def test_loss_gradient_vs_finite_differences(hale_gust, rom):
    g, length = hale_gust
    pid = PID(-2e-3, 0.0, 1e-5, Tf=0.1)
    loss = gla_loss(rom, pid, S, A, [20.0, length], INTENSITY, N_STEPS, params=("Kp", "Kd"))

    def f(theta):
        p = eqx.tree_at(lambda q: (q.Kp, q.Kd), pid, (theta[:1, None], theta[1:, None]))
        return loss(p)[0]

    # |Kp| = 2e-3: inside the 6 dB margin (stability term 0); 3e-3: the loop with twice the
    # gains is unstable (one elastic pair outside the unit circle), so the eigenvalue hinge's
    # gradient is checked too
    vg, fj = eqx.filter_jit(jax.value_and_grad(f)), eqx.filter_jit(f)
    for theta in (jnp.array([-2e-3, 1e-5]), jnp.array([-3e-3, 1e-5])):
        value, grad = vg(theta)
        fd = []
        for i in range(2):
            h = 1e-5 * abs(float(theta[i]))
            e = jnp.zeros(2).at[i].set(h)
            fd.append((float(fj(theta + e)) - float(fj(theta - e))) / (2 * h))
        rel = np.abs(np.asarray(grad) - fd) / np.abs(fd)
        print(f"gains {np.asarray(theta)}: loss {float(value):.6f}, grad "
              f"{np.asarray(grad)}, FD {fd}, rel err {rel}")
        # central differences with h = 1e-5 relative: truncation ~1e-10, round-off ~1e-11
        assert np.all(rel < 1e-6)


def test_tuning(hale_gust, rom, p_law):
    g, length = hale_gust
    k_c, hand = p_law
    lengths = [20.0, length, 90.0]
    pid0 = PID(-0.25 * k_c, Tf=0.1)  # a cautious start: a quarter of the critical gain
    t = time.perf_counter()
    res = tune_gla(rom, pid0, S, A, lengths, INTENSITY, N_STEPS, params=("Kp",),
                   optimizer=optax.adam(0.01), n_iterations=60, validate=g,
                   stability_weight=1e4)
    wall = time.perf_counter() - t
    h = res.history
    fields = jax.vmap(lambda L: one_minus_cosine(g, INTENSITY, L))(jnp.asarray(lengths))
    hand_pk = closed_loop_sweep(g, hand, S, A, fields, N_STEPS)
    print(f"tuning: {len(h['loss']) - 1} iterations, {wall:.1f} s (first step "
          f"{res.compile_s:.1f} s), best iterate {res.best}, feasible {res.feasible}")
    print(f"loss {h['loss'][0]:.4f} -> {h['loss'][res.best]:.4f}; gains Kp "
          f"{float(res.pid.Kp[0, 0]):.4e} Ki {float(res.pid.Ki[0, 0]):.3e} Kd "
          f"{float(res.pid.Kd[0, 0]):.3e}")
    print(f"full model: open {res.open_peak}, closed {res.closed_peak} N m, reduction "
          f"{res.reduction_percent} %, design {res.design_reduction_percent:.1f} %, "
          f"|u| {res.max_command_deg:.2f} deg, |du/dt| {res.max_rate_deg_s:.1f} deg/s")
    print(f"hand-tuned P law (full model): closed {np.asarray(hand_pk['root_bending_moment'])}")
    print(res.stability)
    # the loss falls (the best feasible iterate well below the start), the law keeps its limits
    assert res.feasible and h["loss"][res.best] < 0.9 * h["loss"][0]
    assert res.max_command_deg <= 10.0 and res.stability.new_unstable == 0
    # the loss holds the loop at x1 and x2 the gains; between them the result checks it too
    # (a law stable at both and unstable between was found by a host search): the tuned law
    # is stable at every factor, and the scan does see instability where it is (a P law at 0.8
    # of its critical gain goes unstable from x1.25)
    from jaxsharp.control._tuning import _margin_scan

    assert np.all(res.margin_unstable == 0) and 1.0 < res.margin_factors.min()
    assert res.margin_factors.max() < 2.0
    f, u = _margin_scan(g, PID(-0.8 * k_c), S, A, 2.0)
    assert np.all(u[f < 1.2] == 0) and np.all(u[f > 1.3] > 0), (f, u)
    # the tuned law reaches the hand-tuned 6 dB law's design load within 5 % (both sit on the
    # same gain-margin boundary for a P law)
    assert res.closed_peak.max() <= 1.05 * float(jnp.max(hand_pk["root_bending_moment"]))


# ------------------------------------------------------------------------------------------------
# issue 12, continued: a richer law, its gradient refinement, the nonlinear check, a thermal
# ------------------------------------------------------------------------------------------------

S2 = ("root_bending_moment", "tip_deflection")
# the MIMO law's direction (found by a host scan of the 6 dB law's reduction): gains per
# sensor in units of the P law's critical gain scaled by the sensor's open-loop peak at the
# critical gust; Kd on the RBM (0.1 s x that unit) with a 0.4 s filter
DIRECTION = {"Kp": (-1.0, -0.5), "Kd": (1.0, 0.0), "Tf": 0.4}


def _margin_factor(g, pid, sensors, lo=0.2, hi=6.0, rtol=1e-3):
    """The factor c at which the loop with all the gains of ``pid`` times c first adds an
    unstable eigenvalue (the simultaneous gain margin; bisection)."""
    def unstable(c):
        p = eqx.tree_at(lambda q: (q.Kp, q.Kd), pid, (c * pid.Kp, c * pid.Kd))
        return closed_loop_stability(g, p, sensors, A).new_unstable > 0

    assert not unstable(lo) and unstable(hi)
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    return lo


@pytest.fixture(scope="module")
def mimo_law(hale_gust, p_law):
    g, length = hale_gust
    k_c, _ = p_law
    open_ = linear_encounter(g, one_minus_cosine(g, INTENSITY, length), N_STEPS, sensors=S2)
    pk = np.array([float(jnp.max(jnp.abs(open_[s]))) for s in S2])
    unit = k_c * pk[0] / pk  # rad per sensor unit
    kp = np.asarray(DIRECTION["Kp"]) * unit
    kd = 0.1 * np.asarray(DIRECTION["Kd"]) * unit
    pid = PID(kp[None], 0.0, kd[None], Tf=DIRECTION["Tf"])
    c = _margin_factor(g, pid, S2)
    law = eqx.tree_at(lambda q: (q.Kp, q.Kd), pid, (0.5 * c * pid.Kp, 0.5 * c * pid.Kd))
    return law, c, unit


def _figures(g, pid, sensors, lengths):
    fields = jax.vmap(lambda L: one_minus_cosine(g, INTENSITY, L))(jnp.asarray(lengths))
    cl = closed_loop_sweep(g, pid, sensors, A, fields, N_STEPS)
    from jaxsharp.encounter import gust_length_sweep
    op = np.asarray(gust_length_sweep(g, jnp.asarray(lengths), INTENSITY, N_STEPS,
                                      sensors=("root_bending_moment",))["root_bending_moment"])
    closed = np.asarray(cl["root_bending_moment"])
    return {"open": op, "closed": closed, "red": 100 * (1 - closed / op),
            "design": 100 * (1 - closed.max() / op.max()),
            "u_deg": float(np.rad2deg(np.max(np.asarray(cl.command_peak)))),
            "rate_deg_s": float(np.rad2deg(np.max(np.asarray(cl.rate_peak))))}


def test_mimo_law_beats_p_law(hale_gust, p_law, mimo_law):
    """RBM + tip deflection -> aileron_sym with a filtered RBM derivative, at half its
    simultaneous critical gain factor (6 dB), against the hand-tuned P law."""
    g, length = hale_gust
    _, hand = p_law
    law, c, _ = mimo_law
    lengths = [20.0, length, 90.0]
    f_h, f_m = _figures(g, hand, S, lengths), _figures(g, law, S2, lengths)
    st = closed_loop_stability(g, law, S2, A)
    st2 = closed_loop_stability(g, eqx.tree_at(lambda q: (q.Kp, q.Kd), law,
                                               (2 * law.Kp, 2 * law.Kd)), S2, A)
    print(f"MIMO law: Kp {np.asarray(law.Kp)}, Kd {np.asarray(law.Kd)}, Tf "
          f"{float(law.Tf[0])} s; critical factor of the direction {c:.3f}")
    for name, f in (("hand P", f_h), ("MIMO", f_m)):
        print(f"{name}: open {f['open']}, closed {f['closed']} N m, reduction {f['red']} %, "
              f"design {f['design']:.1f} %, |u| {f['u_deg']:.2f} deg, |du/dt| "
              f"{f['rate_deg_s']:.1f} deg/s")
    print(f"MIMO loop {st}; gains x2 {st2}")
    # measured: 76.0 % vs 73.8 % at the critical gust, 71.7 % vs 68.4 % design, better at
    # every length (before the frozen wake's first row followed the trailing edge: 78.7 % vs
    # 74.4 % and 73.4 % vs 69.3 %); the margin on the gain (x2) holds by construction
    # (bisection to 1e-3), limits far inside
    assert np.all(f_m["red"] > f_h["red"])
    assert f_m["red"][1] >= f_h["red"][1] + 2.0 and f_m["design"] >= f_h["design"] + 3.0
    assert st.new_unstable == 0 and st2.new_unstable == 0
    assert f_m["u_deg"] <= 10.0 and f_m["rate_deg_s"] <= 100.0


def test_mimo_tuning_gradient(hale_gust, rom, p_law, mimo_law):
    """optax refinement of the MIMO law's Kp, Kd on the ROM, gains in units of the critical
    gain per sensor, clipped Adam; figures on the full model."""
    g, length = hale_gust
    law, _, unit = mimo_law
    lengths = [20.0, length, 90.0]
    scale = {"Kp": unit[None], "Kd": 0.1 * unit[None]}
    t = time.perf_counter()
    res = tune_gla(rom, law, S2, A, lengths, INTENSITY, N_STEPS, params=("Kp", "Kd"),
                   optimizer=optax.chain(optax.clip_by_global_norm(0.1), optax.adam(0.01)),
                   n_iterations=25, validate=g, scale=scale, stability_weight=1e3)
    wall = time.perf_counter() - t
    f0 = _figures(g, law, S2, lengths)
    h = res.history
    print(f"MIMO tuning: {wall:.1f} s (first step {res.compile_s:.1f} s), best {res.best}, "
          f"feasible {res.feasible}, loss {h['loss'][0]:.4f} -> {h['loss'][res.best]:.4f}")
    print(f"tuned Kp {np.asarray(res.pid.Kp)}, Kd {np.asarray(res.pid.Kd)}; reduction "
          f"{res.reduction_percent} % (start {f0['red']}), design "
          f"{res.design_reduction_percent:.1f} % (start {f0['design']:.1f}), |u| "
          f"{res.max_command_deg:.2f} deg, |du/dt| {res.max_rate_deg_s:.1f} deg/s; "
          f"{res.stability}; margin radius {h['margin_radius'][res.best]:.9f}")
    # the best feasible iterate is never worse than the start (iterate 0) on the ROM; on the
    # full model within 0.5 points of the start (ROM error), and the limits hold
    assert res.feasible and h["ratio"][res.best] <= h["ratio"][0] + 1e-12
    assert res.design_reduction_percent >= f0["design"] - 0.5
    assert res.max_command_deg <= 10.0 and res.stability.new_unstable == 0


# ------------------------------------------------------------------------------------------------
# issue 12's 80 % goal: the P law on the RBM through a lead-notch section, at a 6 dB margin
# ------------------------------------------------------------------------------------------------

# the section (found by a host Nelder-Mead search over one second-order section and the gain on
# this model, round values kept): a lightly damped zero pair below a pole pair, unit DC gain
LEAD_NOTCH = {"zero_hz": 3.5, "zero_damping": 0.13, "pole_hz": 4.9, "pole_damping": 0.12}


def _lead_notch(detune=1.0):
    """SensorFilter (s^2 / wz^2 + 2 zz s / wz + 1) / (s^2 / wp^2 + 2 zp s / wp + 1) of
    LEAD_NOTCH, both frequencies times ``detune``, plain Tustin (no prewarp)."""
    p = LEAD_NOTCH
    wz, wp = (2 * np.pi * detune * p[k] for k in ("zero_hz", "pole_hz"))
    return SensorFilter([1 / wz ** 2, 2 * p["zero_damping"] / wz, 1.0],
                        [1 / wp ** 2, 2 * p["pole_damping"] / wp, 1.0])


def _plant_response(g, freq_hz):
    """G(exp(i w dt)) from aileron_sym to the root bending moment (N m/rad), dense solves."""
    a, b = np.asarray(g.a), np.asarray(g.b_u[:, g.input_index(A)]).ravel()
    c_s = np.asarray(g.c[g.sensor_index(S)]).ravel()
    z = np.exp(1j * 2 * np.pi * np.atleast_1d(freq_hz) * float(g.dt))
    return np.array([c_s @ np.linalg.solve(zi * np.eye(len(a)) - a, b) for zi in z])


def test_lead_notch_law_reaches_80_percent(hale_gust, p_law):
    """RBM -> aileron_sym through a lead-notch section at half its own critical gain (6 dB
    simultaneous gain margin): 81.0 % at the critical gust (the 6 dB P law 73.8 %), better at
    every length (design load 75.9 % against 68.4 %), 2.21 deg and 14.7 deg/s of aileron. Why
    it works: the P law's loop reaches positive feedback at 2.80 Hz, where |G| = 210.7 N m/rad
    is only 5.4 times below the gust band's 1131; the section keeps |F| ~ 1 in the gust band
    (0.983 at 0.65 Hz, +1.0 deg) and gives |F| 0.577 with +21.5 deg of lead at 2.80 Hz, so the
    crossing moves up to 3.685 Hz, where |G F| = 1 / k_f: the critical gain rises 1.43x, and
    so does the gain in the gust band.

    Its limits, measured on the host (numpy, 6000 frequencies up to the Nyquist 15 Hz; not
    asserted here): the modulus margin stays the P law's (max |S| 2.19 at 1.95 Hz, P law 2.22
    at 1.86 Hz); a second crossing near the Nyquist frequency (13.54 Hz, the UVLM's dynamics at
    one chord per step) sits at |L| 0.45, 6.9 dB; and the margin rests on the section's place
    against the loop's 3.5-3.7 Hz feature: the section 5 % low (both frequencies x 0.95) at the
    same gain leaves 1.39x, 2.9 dB (asserted: < 1.6x), 5 % high 2.23x. Asked for more (6 dB
    with the section detuned +-5 %, 12 dB above 8 Hz, max |S| <= 2.25), the same host search
    (Nelder-Mead, 8 starts) finds at most 77.5 % with one section on the RBM, 77.2 % with the
    PID's filtered derivative as a lead-lag beside it (it went to beta = 1, none) and the same
    with a second section on the tip deflection (its gain went to 0; one start), 78.6 % with
    the elevator beside the aileron on the same filtered RBM (5 starts; -0.072 of the P law's
    critical gain, 0.31 deg; as a P law without the section the elevator's gain goes to 0 and
    74.0 %): 80 % at 6 dB is reached on this model, without margin to spare for its
    frequencies."""
    g, length = hale_gust
    k_c, hand = p_law
    t0 = time.perf_counter()
    # the law's gain: half the section's critical gain (its lower bracket: a stable loop)
    k_f = critical_loop_gain(g, PID(-1.0, sensor_filter=_lead_notch()), S, A, lo=4e-3,
                             hi=1.2e-2, rtol=1e-3) / 1.001

    def law(c=1.0, detune=1.0):
        return PID(-0.5 * c * k_f, sensor_filter=_lead_notch(detune))

    lengths = [20.0, length, 90.0]
    f_h, f_n = _figures(g, hand, S, lengths), _figures(g, law(), S, lengths)
    # the simultaneous margin: stable with every gain up to twice the law's (spot checks; on the
    # host every crossing of L with the positive real axis over 0-15 Hz is below 1/2: 0.4994 at
    # 3.68 Hz, 0.447 at 13.54 Hz, 0.207 at 12.02 Hz, so no eigenvalue crosses |z| = 1 for c < 2);
    # the section 5 % low (both frequencies x 0.95) at the law's gain: stable, not with x 1.6
    new = {c: closed_loop_stability(g, law(c), S, A).new_unstable for c in (0.5, 1.0, 1.5, 2.0)}
    low = {c: closed_loop_stability(g, law(c, 0.95), S, A).new_unstable for c in (1.0, 1.6)}
    # the loop: the section's response, and the new phase crossing (bisection on Im L)
    fil = law().sensor_filter

    def loop(f):
        return 0.5 * k_f * complex(fil.frequency_response(f, g.dt)[0, 0]) * complex(
            _plant_response(g, f)[0])

    f_band, f_old = (complex(fil.frequency_response(f, g.dt)[0, 0]) for f in (0.65, 2.80))
    lo_f, hi_f = 3.3, 4.0
    l_lo = loop(lo_f)
    assert l_lo.imag * loop(hi_f).imag < 0
    for _ in range(14):
        mid = 0.5 * (lo_f + hi_f)
        l_mid = loop(mid)
        if l_lo.imag * l_mid.imag < 0:
            hi_f = mid
        else:
            lo_f, l_lo = mid, l_mid
    l_x = loop(0.5 * (lo_f + hi_f))
    print(f"lead-notch law ({time.perf_counter() - t0:.1f} s): critical gain {k_f:.4e} = "
          f"{k_f / k_c:.3f} x the P law's; Kp {-0.5 * k_f:.4e}; new unstable at c x the gains "
          f"{new}, with the section 5 % low {low}")
    for name, f in (("hand P", f_h), ("lead-notch", f_n)):
        print(f"{name}: open {f['open']}, closed {f['closed']} N m, reduction {f['red']} %, "
              f"design {f['design']:.1f} %, |u| {f['u_deg']:.2f} deg, |du/dt| "
              f"{f['rate_deg_s']:.1f} deg/s")
    print(f"F(0.65 Hz) {abs(f_band):.3f} at {np.degrees(np.angle(f_band)):+.1f} deg, F(2.80 Hz) "
          f"{abs(f_old):.3f} at {np.degrees(np.angle(f_old)):+.1f} deg; loop crossing at "
          f"{lo_f:.4f} Hz, L = {l_x.real:.4f} {l_x.imag:+.1e}i")
    # the goal: >= 80 % at the critical gust (measured 80.98 %), better than the 6 dB P law at
    # every length (34.5 / 81.0 / 85.5 % against 22.1 / 73.8 / 80.3 % at 20 / 46.4 / 90 m), the
    # aileron inside +-10 deg and 100 deg/s (measured 2.21 deg, 14.7 deg/s)
    assert f_n["red"][1] >= 80.0 and np.all(f_n["red"] > f_h["red"] + 3.0)
    assert f_n["u_deg"] <= 10.0 and f_n["rate_deg_s"] <= 100.0
    # the 6 dB simultaneous gain margin
    assert all(v == 0 for v in new.values())
    # the mechanism: the gain rises 1.43x (measured); |F| ~ 1 in the gust band, attenuation with
    # lead at the P law's 2.80 Hz crossing; at the new crossing L = 1/2 (k_f = 1 / |G F| there:
    # the eigenvalue bisection, 1e-3, and the frequency bisection agree)
    assert 1.3 < k_f / k_c < 1.6
    assert abs(abs(f_band) - 1.0) < 0.03 and abs(f_old) < 0.7 and np.angle(f_old) > 0.2
    assert 3.5 < lo_f < 3.8 and abs(l_x.real - 0.5) < 2e-3 and abs(l_x.imag) < 1e-3
    # the sensitivity to the section's place: 5 % low it leaves less than 1.6x (4.1 dB;
    # measured 1.39x, 2.9 dB)
    assert low[1.0] == 0 and low[1.6] > 0


# ------------------------------------------------------------------------------------------------
# the section tuned by optax with the gain (tune_gla params=("Kp", "filter"))
# ------------------------------------------------------------------------------------------------

FILTER_P = ("Kp", "filter")


def test_filter_section_gradient_and_errors(hale_gust, rom, p_law):
    """The loss's gradient with respect to the section's design variables (logs of its zero and
    pole frequencies and dampings) and Kp, against central differences, with the exact
    stability hinge (stability_power=1) inactive and active; the section's parametrisation
    round trip; bad input."""
    from jaxsharp.control._tuning import _filter_theta, _with

    g, length = hale_gust
    k_c, _ = p_law
    # the parametrisation: SensorFilter.section is the lead-notch test's section (same
    # coefficients), section_parameters inverts it, equal pairs are the identity
    sec = SensorFilter.section(3.5, 0.13, 4.9, 0.12)
    np.testing.assert_allclose(np.asarray(sec.num), np.asarray(_lead_notch().num), rtol=1e-14)
    np.testing.assert_allclose(np.asarray(sec.den), np.asarray(_lead_notch().den), rtol=1e-14)
    sp = sec.section_parameters()
    np.testing.assert_allclose([float(sp[k][0]) for k in ("zero_hz", "zero_damping", "pole_hz",
                                                          "pole_damping", "dc_gain")],
                               [3.5, 0.13, 4.9, 0.12, 1.0], rtol=1e-14)
    eye = SensorFilter.section(4.0, 0.2, 4.0, 0.2).frequency_response([0.3, 3.0, 14.0], g.dt)
    assert float(jnp.max(jnp.abs(eye - 1.0))) < 1e-14
    for c in (0.25, 0.9):  # a mild lead at round frequencies, x2.1 stable / unstable
        pid = PID(-c * k_c, sensor_filter=SensorFilter.section(3.0, 0.3, 6.0, 0.3))
        loss = gla_loss(rom, pid, S, A, [length], INTENSITY, N_STEPS, params=FILTER_P,
                        stability_power=1, gain_margin=2.1)

        def f(th, pid=pid, loss=loss):
            return loss(_with(pid, FILTER_P, [th[:1, None] * k_c, th[1:].reshape(1, 4)]))

        th0 = jnp.concatenate([pid.Kp.ravel() / k_c, _filter_theta(pid.sensor_filter).ravel()])
        (_, aux), grad = eqx.filter_jit(jax.value_and_grad(f, has_aux=True))(th0)
        fj = eqx.filter_jit(lambda t, f=f: f(t)[0])
        h = 1e-5  # the design variables are O(1) (Kp / k_c, logs)
        fd = np.array([(float(fj(th0.at[i].add(h))) - float(fj(th0.at[i].add(-h)))) / (2 * h)
                       for i in range(5)])
        rel = np.abs(np.asarray(grad) - fd) / np.abs(fd)
        print(f"x{c} k_c, lead 3 -> 6 Hz: stability term {float(aux['stability']):.3e} "
              f"(margin radius {float(aux['margin_radius']):.6f}), grad {np.asarray(grad)}, FD "
              f"{fd}, rel err {rel}")
        # measured: at most 2.9e-8 (h = 1e-5: truncation ~1e-10 of the O(1) curvature, round-off
        # ~1e-11 / h of the loss's 1e-16 relative); the hinge active only at 0.9
        assert (float(aux["stability"]) > 0) == (c > 0.5)
        assert np.all(rel < 1e-6)
    # bad input: a clear error before any compiling
    bad = [(dict(params=("Kp", "Tf")), "params must be"),
           (dict(params=("Kp", "Kp")), "params must be"),
           (dict(params=FILTER_P, pid0=PID(-1e-3)), "no sensor_filter"),
           (dict(params=FILTER_P, pid0=PID(-1e-3, sensor_filter=SensorFilter.low_pass(5.0))),
            "second-order section"),
           (dict(params=FILTER_P, stability_power=3), "stability_power"),
           (dict(params=FILTER_P, scale={"filer": 1.0}), "scale keys")]
    for kw, msg in bad:
        pid0 = kw.pop("pid0", PID(-1e-3, sensor_filter=sec))
        with pytest.raises(ValueError, match=msg):
            tune_gla(rom, pid0, S, A, [length], INTENSITY, N_STEPS, **kw)


@pytest.mark.slow
def test_tuning_the_filter_reaches_80_percent(hale_gust, rom, p_law):
    """Gradient descent alone (clipped Adam on the ROM, 60 steps) from the identity section (zero
    and pole pairs both at 4 Hz, damping 0.2) and a cautious gain (0.35 of the P law's critical
    gain) tunes Kp and the section together: >= 80 % at the critical gust on the full model,
    stable with the gains up to x2 (6 dB) there, within the aileron limits."""
    from jaxsharp.control._gla import _scaled_gains

    g, length = hale_gust
    k_c, hand = p_law
    pid0 = PID(-0.35 * k_c, sensor_filter=SensorFilter.section(4.0, 0.2, 4.0, 0.2))
    t = time.perf_counter()
    # gain_margin 2.1 on the ROM: its open spectral radius (1 + 8.8e-6, balanced truncation's
    # near-Nyquist UVLM pair) is the hinge's r, which on the full model (1 + 6e-8) would leave the
    # 13.5 Hz pair unstable at x2 by ~7e-6 in |z| (measured with gain_margin 2)
    res = tune_gla(rom, pid0, S, A, [length], INTENSITY, N_STEPS, params=FILTER_P,
                   optimizer=optax.chain(optax.clip_by_global_norm(1.0), optax.adam(0.05)),
                   n_iterations=60, validate=g, gain_margin=2.1, stability_power=1,
                   margin_tol=0.0)
    wall = time.perf_counter() - t
    h = res.history
    for i in range(0, len(h["loss"]), 5):
        print(f"{i:3d} loss {h['loss'][i]:10.4f} ratio {h['ratio'][i]:.4f} Kp/k_c "
              f"{float(h['Kp'][i, 0, 0]) / k_c:+.3f} section {h['filter'][i, 0]} margin radius "
              f"{h['margin_radius'][i]:.7f}")
    sp = {k: float(v[0]) for k, v in res.pid.sensor_filter.section_parameters().items()}
    print(f"{wall:.1f} s (first step {res.compile_s:.1f} s), best {res.best}, feasible "
          f"{res.feasible}; Kp {float(res.pid.Kp[0, 0]):.4e} = "
          f"{float(res.pid.Kp[0, 0]) / k_c:.3f} k_c, section {sp}")
    print(f"full model: reduction {res.reduction_percent} %, |u| {res.max_command_deg:.2f} deg, "
          f"|du/dt| {res.max_rate_deg_s:.1f} deg/s, margin scan {res.margin_unstable}")
    at2 = closed_loop_stability(g, _scaled_gains(res.pid, 2.0), S, A)
    f_t, f_h = _figures(g, res.pid, S, [20.0, length, 90.0]), _figures(g, hand, S,
                                                                      [20.0, length, 90.0])
    print(f"20 / crit / 90 m: tuned {f_t['red']} % (design {f_t['design']:.1f}), 6 dB P law "
          f"{f_h['red']} % (design {f_h['design']:.1f}); x2 on the full model {at2}")
    # measured: 82.95 % (ROM ratio 0.362 -> 0.194 at the best iterate, 59), Kp 0.811 k_c,
    # section zeros 3.54 Hz / 0.136, poles 4.33 Hz / 0.249; 1.93 deg, 7.1 deg/s; 66.9 / 83.0 /
    # 87.1 % at 20 / 46.4 / 90 m (the 6 dB P law 56.7 / 73.8 / 80.3), design 75.8 % (68.4)
    assert res.feasible and res.reduction_percent[0] >= 80.0
    assert h["ratio"][res.best] < h["ratio"][0] - 0.1
    assert res.max_command_deg <= 10.0 and res.max_rate_deg_s <= 100.0
    assert res.stability.new_unstable == 0 and np.all(res.margin_unstable == 0)
    assert at2.new_unstable == 0


def test_nonlinear_closed_loop(hale_gust, p_law):
    """The hand-tuned P law in the nonlinear march (PIDController, root_moment_b[1] ->
    aileron_sym) against the linear closed loop at 0.01 U through the critical gust."""
    from jaxsharp.control import PIDController
    from jaxsharp.encounter import nonlinear_encounter

    g, length = hale_gust
    _, hand = p_law
    n = 150
    model = hale(**MESH)
    sol = trim(model, jnp.asarray(U))
    field = one_minus_cosine(g, INTENSITY, length)
    ctrl = PIDController(hand, [("root_moment_b", (1,))], [3], float(g.dt))
    t = time.perf_counter()
    nl = nonlinear_encounter(model, sol, U, field, n, dt=float(g.dt), m_wake=12,
                             controller=ctrl, sensors=("root_bending_moment",))
    wall = time.perf_counter() - t
    lin = closed_loop_encounter(g, hand, S, A, field, n, outputs=("root_bending_moment",))
    open_ = linear_encounter(g, field, n, sensors=("root_bending_moment",))
    pk_nl = float(jnp.max(jnp.abs(nl["root_bending_moment"])))
    pk_l = float(jnp.max(jnp.abs(lin["root_bending_moment"])))
    pk_o = float(jnp.max(jnp.abs(open_["root_bending_moment"])))
    u_nl = float(np.rad2deg(jnp.max(jnp.abs(nl.commands[:, 3]))))
    u_l = float(np.rad2deg(jnp.max(jnp.abs(lin.commands))))
    diff = abs(pk_nl - pk_l) / pk_l
    print(f"nonlinear march with the P law: {wall:.1f} s; peak dRBM nonlinear {pk_nl:.3f}, "
          f"linear {pk_l:.3f} N m (open {pk_o:.3f}); difference {100 * diff:.2f} %; "
          f"|u| {u_nl:.3f} vs {u_l:.3f} deg")
    # measured 1.76 % (the nonlinear march's geometric and wake terms against the frozen
    # 12-row linear wake at 0.3 m/s): 5 %, about three times that
    assert diff < 0.05


def _speed(g, r):
    """The flight-speed deviation (m/s) |v_a| - |v_a0| to first order, from the v_a[0], v_a[2]
    deviations of a response (the trim velocity (-29.90, 0, -2.45) m/s in A: x aft)."""
    v0 = np.asarray(g.y_op[g.sensor_index(("v_a[0]", "v_a[2]"))])
    return (v0[0] * np.asarray(r["v_a[0]"]) + v0[1] * np.asarray(r["v_a[2]"])) / np.hypot(*v0)


def _resolved_eigs(g, pid, sensors, actuators):
    """The closed-loop eigenvalues s = log(z) / dt (1/s) the time step resolves (|Im s| <= half
    the Nyquist frequency; the UVLM's near-Nyquist modes left out), split into the non-neutral
    ones (|s| >= 1e-3, largest real part first) and the neutral rest."""
    z = np.linalg.eigvals(np.asarray(closed_loop_matrix(g, pid, sensors, actuators)))
    z = z[np.abs(z) > 0]
    s = np.log(z.astype(complex)) / float(g.dt)
    s = s[np.abs(s.imag) <= 0.5 * np.pi / float(g.dt)]
    live = s[np.abs(s) >= 1e-3]
    return live[np.argsort(-live.real)], s[np.abs(s) < 1e-3]


def test_elevator_altitude_hold_through_thermal(hale_gust):
    """A PD law altitude + pitch -> elevator (linear model) through Gedeon's updraft, 2 m/s
    core, 60 m radius, its axis 150 m ahead on the flight path; 400 steps (13.3 s). Then the
    throttle loop: flight speed (and altitude) -> both propellers' thrust beside it (one 3 x 3
    MIMO PID), which removes the slow divergence that the elevator alone leaves at constant
    thrust.

    Measured (408 states; trim thrust 2.27 N per propeller): elevator alone |dh| 4.37 -> 1.82
    m, |dtheta| 0.49 -> 3.34 deg, 5.84 deg of elevator, a real divergence at s = +2.97e-3 1/s
    (altitude 1 m with +1.46 m/s of speed: the elevator holds height by trading speed, whose
    energy nothing removes at constant thrust; over 60 s the speed error grows to -1.06 m/s).
    With the throttle, dT = -2 N/(m/s) dV - 0.2 N/m dh per propeller: every resolved non-neutral
    closed-loop eigenvalue left of Re s = -0.0431 1/s (that one the former divergence, now a
    real mode; the slow ones -0.0431, -0.0543, -0.450 1/s; next the 24.98 rad/s elastic pair at
    -0.0486 1/s, as in the open loop), only the heading neutral (|s| 6.7e-15); in the thermal
    |dh| 1.82 m (the peak is the elevator's), dh at the end 0.63 -> 0.47 m, |dV| 1.02 -> 0.90
    m/s, |dT| 1.91 N per propeller, below the trim thrust (the total thrust stays positive).
    The figures hold without the thrust limit (the unlimited law's eigenvalues apply)."""
    from jaxsharp.gust import Updraft

    g, _ = hale_gust
    v = np.asarray(g.velocity_g)
    field = Updraft(2.0, 60.0, centre_g=150.0 * v / np.linalg.norm(v))
    n = 400
    sens, act = ("altitude", "pitch"), ("controls[elevator]",)
    # +1 deg of elevator (trailing edge down) sinks the aircraft (-2.01 m after 5 s): holding
    # altitude needs u = +k h, Kp < 0 in e = -y; pitch fed back the same way, Kd on altitude
    pid = PID(jnp.array([[-0.05, -2.0]]), 0.0, jnp.array([[-0.1, 0.0]]), Tf=0.1)
    out = ("altitude", "pitch", "root_bending_moment", "v_a[0]", "v_a[2]")
    op = linear_encounter(g, field, n, sensors=out)
    cl = closed_loop_encounter(g, pid, sens, act, field, n, outputs=out)
    fig = {k: (float(jnp.max(jnp.abs(op[s]))), float(jnp.max(jnp.abs(cl[s]))))
           for k, s in (("alt_m", "altitude"), ("pitch", "pitch"),
                        ("rbm", "root_bending_moment"))}
    u = np.asarray(cl.commands[:, 0])
    st = closed_loop_stability(g, pid, sens, act)
    live, _ = _resolved_eigs(g, pid, sens, act)
    print(f"thermal: |dh| open {fig['alt_m'][0]:.3f} m, closed {fig['alt_m'][1]:.3f} m; "
          f"|dtheta| open {np.rad2deg(fig['pitch'][0]):.3f} deg, closed "
          f"{np.rad2deg(fig['pitch'][1]):.3f} deg; |dRBM| {fig['rbm']}; |elevator| "
          f"{np.rad2deg(np.max(np.abs(u))):.2f} deg, |rate| "
          f"{np.rad2deg(np.max(np.abs(np.diff(u, prepend=0.0)))) / float(g.dt):.1f} deg/s; {st}; "
          f"largest resolved eigenvalues {live[:3]}")
    # measured 4.37 m -> 1.82 m (-58 %): assert at least 50 % within the 10 deg limit; the
    # pitch excursion grows (0.49 -> 3.3 deg: the law trades attitude for height)
    assert fig["alt_m"][1] <= 0.5 * fig["alt_m"][0]
    assert np.max(np.abs(u)) <= LIMIT
    # altitude feedback at constant thrust leaves one slow real divergence (measured +2.97e-3
    # 1/s, a time constant of ~340 s, 25 times the encounter): bounded here, not hidden
    assert 1e-3 < live[0].real < 5e-3 and abs(live[0].imag) < 1e-9

    # the throttle loop: sensors altitude, pitch, v_a[0] (m/s; x_a aft, so a speed loss is
    # dv_a[0] > 0 and needs more thrust, u = +k dv_a[0]: Kp < 0); both propellers (N each)
    sens3 = ("altitude", "pitch", "v_a[0]")
    act3 = ("controls[elevator]", "thrust[0]", "thrust[1]")
    k_v, k_h = 2.0, 0.2  # N/(m/s), N/m per propeller
    kp = jnp.array([[-0.05, -2.0, 0.0], [k_h, 0.0, -k_v], [k_h, 0.0, -k_v]])
    kd = jnp.zeros((3, 3)).at[0, 0].set(-0.1)
    pid3 = PID(kp, 0.0, kd, Tf=0.1)
    cl3 = closed_loop_encounter(g, pid3, sens3, act3, field, n, outputs=out)
    live3, neutral3 = _resolved_eigs(g, pid3, sens3, act3)
    slow3 = live3[np.abs(live3) < 1.0]
    dv, dv3 = np.max(np.abs(_speed(g, cl))), np.max(np.abs(_speed(g, cl3)))
    h_end, h3_end = float(cl["altitude"][-1]), float(cl3["altitude"][-1])
    thrust = float(jnp.max(jnp.abs(cl3.commands[:, 1:])))
    alt3 = float(jnp.max(jnp.abs(cl3["altitude"])))
    print(f"with the throttle loop: largest resolved eigenvalues {live3[:3]}, slow ones "
          f"{slow3}, neutral {neutral3}; |dh| {alt3:.3f} m, dh at 13.3 s {h_end:.3f} -> "
          f"{h3_end:.3f} m; |dV| {dv:.3f} -> {dv3:.3f} m/s; |dT| {thrust:.2f} N per propeller; "
          f"|elevator| {np.rad2deg(float(jnp.max(jnp.abs(cl3.commands[:, 0])))):.2f} deg")
    # stable: every resolved non-neutral eigenvalue left of the axis, the slow ones (the former
    # divergence among them) left of -0.02 1/s (measured -0.043: half of it, for the model's
    # round-off and mesh changes); the only neutral one the heading (measured |s| 6.7e-15)
    assert live3[0].real < 0.0 and np.all(slow3.real < -0.02)
    assert len(neutral3) == 1 and abs(neutral3[0]) < 1e-9
    # the thermal: the same altitude peak within 1 % (the elevator sets it), less speed error
    # (1.02 -> 0.90 m/s measured) and less altitude left at the end (0.63 -> 0.47 m); the
    # thrust change below the 2.27 N trim thrust per propeller (measured 1.91 N)
    assert abs(alt3 - fig["alt_m"][1]) < 0.01 * fig["alt_m"][1]
    assert dv3 < 0.95 * dv and abs(h3_end) < 0.85 * abs(h_end)
    assert thrust < 2.2 and float(jnp.max(jnp.abs(cl3.commands[:, 0]))) <= LIMIT


@pytest.mark.slow
def test_throttle_loop_nonlinear_march(hale_gust):
    """The 3 x 3 law of the thermal test (altitude, pitch, flight speed -> elevator and both
    propellers' thrust) in the nonlinear march (PIDController with 'thrust[p]' channels)
    against the linear closed loop, at small amplitude: a 0.2 m/s updraft of 40 m radius, its
    axis 60 m ahead on the flight path, 200 steps (6.7 s).

    Measured (53.7 s for the march, compile included, load 4): peaks nonlinear / linear
    altitude 0.1626 / 0.1609 m, pitch 0.3172 / 0.3145 deg, v_a[0] 0.0566 / 0.0565 m/s, root
    bending moment 44.09 / 42.76 N m, elevator 0.810 / 0.784 deg, thrust 0.1308 / 0.1313 N per
    propeller; the largest history differences 2.20 / 2.04 / 1.60 / 3.86 / 4.98 / 1.13 % of the
    linear peaks. Those are the linear model's (its frozen 12-row wake and its altitude state
    integrating vz_g, against the march's wake and flight path: the P law's check shows 1.76 %
    on the peak RBM), not the amplitude's: at a quarter of it (0.05 m/s) 2.09 / 2.05 / 1.55 /
    3.74 / 4.57 / 1.06 %. The tolerances are about twice them."""
    from jaxsharp.control import PIDController
    from jaxsharp.coupled import CoupledSystem, simulate
    from jaxsharp.encounter._response import _nonlinear_response
    from jaxsharp.gust import Updraft

    g, _ = hale_gust
    n = 200
    v = np.asarray(g.velocity_g)
    field = Updraft(0.2, 40.0, centre_g=60.0 * v / np.linalg.norm(v))
    sens3 = ("altitude", "pitch", "v_a[0]")
    act3 = ("controls[elevator]", "thrust[0]", "thrust[1]")
    kp = jnp.array([[-0.05, -2.0, 0.0], [0.2, 0.0, -2.0], [0.2, 0.0, -2.0]])
    pid3 = PID(kp, 0.0, jnp.zeros((3, 3)).at[0, 0].set(-0.1), Tf=0.1)
    out = ("altitude", "pitch", "v_a[0]", "root_bending_moment")
    lin = closed_loop_encounter(g, pid3, sens3, act3, field, n, outputs=out)
    # the same law on the march's outputs: altitude position_g[2] (G z up), pitch euler[1],
    # v_a[0]; the elevator is control 1 (g.inputs' order), the thrust channels in N
    elevator = int(g.input_index(("controls[elevator]",))[0])
    ctrl = PIDController(pid3, [("position_g", 2), ("euler", 1), ("v_a", 0)],
                         [elevator, "thrust[0]", "thrust[1]"], float(g.dt))
    model = hale(**MESH)
    sol = trim(model, jnp.asarray(U))
    system = CoupledSystem(model, float(g.dt), m_wake=12)
    s0 = system.init_trimmed(sol, U)
    t = time.perf_counter()
    res = simulate(system, s0, n, controller=ctrl, gust=field)
    wall = time.perf_counter() - t
    nl = _nonlinear_response(model, s0.outputs, res.outputs, g.dt, out)
    thrust_nl = np.asarray(res.outputs.thrust - s0.thrust[None])
    elev_nl = np.asarray(res.outputs.controls[:, elevator] - s0.controls[elevator])
    u_lin = np.asarray(lin.commands)
    def row(a_, b_):
        a_, b_ = np.asarray(a_), np.asarray(b_)
        return (float(np.max(np.abs(a_))), float(np.max(np.abs(b_))),
                float(np.max(np.abs(a_ - b_)) / np.max(np.abs(b_))))

    rows = {s: row(nl[s], lin[s]) for s in out}
    rows["elevator"] = row(elev_nl, u_lin[:, 0])
    rows["thrust"] = row(thrust_nl, u_lin[:, 1:])
    print(f"nonlinear march with the throttle loop: {wall:.1f} s")
    for k, (p_nl, p_l, d) in rows.items():
        print(f"{k}: peak nonlinear {p_nl:.5g}, linear {p_l:.5g}; max history difference "
              f"{100 * d:.2f} % of the linear peak")
    tol = {"altitude": 0.05, "pitch": 0.05, "v_a[0]": 0.05, "root_bending_moment": 0.08,
           "elevator": 0.1, "thrust": 0.05}
    # both propellers get the same command (the law is symmetric), the thrust moves
    np.testing.assert_allclose(thrust_nl[:, 0], thrust_nl[:, 1], rtol=1e-9, atol=1e-12)
    assert rows["thrust"][1] > 0.02
    for k, (_, _, d) in rows.items():
        assert d < tol[k], k
