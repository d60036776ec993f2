"""A :class:`~jaxsharp.control.PID` around a linear plant
(:class:`~jaxsharp.linear.DescriptorStateSpace`): the PID as a discrete LTI, the closed-loop
descriptor system, its critical gain, and a limited (saturation, rate) closed-loop march.

Timing, the same as :func:`jaxsharp.coupled.simulate`'s: at step ``k`` the controller sees the
sensor outputs ``y_k = C_s x_k + D_sw w_k`` and its command ``u_k`` is the actuator input of the
step ``x_k -> x_{k+1}``: ``E x_{k+1} = A x_k + B_a u_k + B_w w_k`` (``w`` the remaining,
exogenous inputs, e.g. gust inputs). A feedthrough from the actuators to the sensors
(``D[sensors, actuators] != 0``) would make this an algebraic loop and is refused. All vectors
are deviations from the plant's operating point.

Closed-loop eigenvalues: :func:`jaxsharp.linear.eigen` of :func:`close_loop`'s system.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from jaxtyping import Array, Float

from ..linear import DescriptorStateSpace, make_layout
from ..linear import eigen as _eigen
from ._pid import PID, _concrete, _fill, _scaled_gains

__all__ = ["pid_state_space", "close_loop", "critical_gain", "simulate_closed_loop",
           "ClosedLoopResponse"]


# ------------------------------------------------------------------------------------------------
# The PID as an LTI
# ------------------------------------------------------------------------------------------------


def _structure(pid: PID) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which states the LTI needs (all when the gains are tracers): an integrator per actuator
    with a nonzero ``Ki`` row, a previous error per sensor with a nonzero ``Kd`` column, a filter
    state per actuator with ``Tf > 0`` and a nonzero ``Kd`` row."""
    ki, kd, tf = _concrete(pid.Ki), _concrete(pid.Kd), _concrete(pid.Tf)
    n_a, n_s = pid.Kp.shape
    keep_i = np.ones(n_a, bool) if ki is None else np.any(ki != 0, axis=1)
    keep_e = np.ones(n_s, bool) if kd is None else np.any(kd != 0, axis=0)
    keep_d = (np.ones(n_a, bool) if kd is None or tf is None
              else np.any(kd != 0, axis=1) & (tf > 0))
    return keep_i, keep_e, keep_d


def _pid_matrices(pid: PID, dt, structure):
    """``(A, B, C, D, names)`` of the unlimited PID from the measurement (``e = -y``) to the
    command; states ``[integral, error_prev, derivative]`` (after the previous step)."""
    n_a, n_s = pid.Kp.shape
    g = 1.0 / (pid.Tf + dt)  # (n_a,)
    gkd = g[:, None] * pid.Kd
    alpha = jnp.diag(pid.Tf * g)
    z = jnp.zeros
    A = jnp.block([[jnp.eye(n_a), z((n_a, n_s)), z((n_a, n_a))],
                   [z((n_s, n_a)), z((n_s, n_s)), z((n_s, n_a))],
                   [z((n_a, n_a)), -gkd, alpha]])
    B = jnp.concatenate([-dt * pid.Ki, -jnp.eye(n_s), -gkd])
    C = jnp.concatenate([jnp.eye(n_a), -gkd, alpha], axis=1)
    D = -(pid.Kp + dt * pid.Ki + gkd)
    names = ([f"pid.integral[{i}]" for i in range(n_a)]
             + [f"pid.error_prev[{j}]" for j in range(n_s)]
             + [f"pid.derivative[{i}]" for i in range(n_a)])
    keep = np.nonzero(np.concatenate(structure))[0]
    A, B, C, names = A[keep][:, keep], B[keep], C[:, keep], tuple(names[i] for i in keep)
    if pid.sensor_filter is None:
        return A, B, C, D, names
    # the sensor filter in series before the law: y -> F -> PID, states [pid, filter]
    Af, Bf, Cf, Df = pid.sensor_filter.matrices(dt)
    nf = Af.shape[0]
    A = jnp.block([[A, B @ Cf], [jnp.zeros((nf, A.shape[0])), Af]])
    B = jnp.concatenate([B @ Df, Bf])
    C = jnp.concatenate([C, D @ Cf], axis=1)
    names = names + tuple(f"pid.sensor_filter[{j},{i}]" for j in range(nf // 2)
                          for i in range(2))
    return A, B, C, D @ Df, names


def _layout(names):
    return make_layout(jnp.zeros(len(names)), names=list(names))


def pid_state_space(pid: PID, dt) -> DescriptorStateSpace:
    """The PID without limits as a discrete LTI ``x+ = A x + B y, u = C x + D y`` from the
    sensor deviations ``y`` (n_s,) (error ``e = -y``; the setpoint, a constant, is not part of
    it) to the commands ``u`` (n_a,), time step ``dt`` (s).

    States (after the previous step), only those needed when the gains are concrete:
    ``pid.integral[i]`` (a nonzero ``Ki`` row), ``pid.error_prev[j]`` (a nonzero ``Kd``
    column), ``pid.derivative[i]`` (``Tf > 0`` and a nonzero ``Kd`` row). To start as
    ``pid.init(y0)``: integral and derivative 0, ``error_prev = -y0``. With a sensor filter,
    its states ``pid.sensor_filter[j,i]`` last (:meth:`SensorFilter.matrices`; start them at
    ``SensorFilter.init(y0, dt)``, ``error_prev`` at ``-dc_gain y0``). Inputs
    ``pid.measurement[j]``, outputs ``pid.command[i]``.
    """
    dt = jnp.asarray(dt, jnp.float64)
    A, B, C, D, names = _pid_matrices(pid, dt, _structure(pid))
    n = len(names)
    return DescriptorStateSpace(
        jnp.eye(n), A, B, C, D, dt, jnp.zeros(n), jnp.zeros(pid.n_sensors),
        jnp.zeros(pid.n_actuators), _layout(names),
        _layout([f"pid.measurement[{j}]" for j in range(pid.n_sensors)]),
        _layout([f"pid.command[{i}]" for i in range(pid.n_actuators)]))


def _with_lag(A, B, C, D, names, lag, dt):
    """Append the actuator lag ``p_k = alpha p_{k-1} + beta u_k`` (``alpha = lag / (lag + dt)``,
    ``beta = dt / (lag + dt)``) to a controller LTI; the output becomes ``p_k``."""
    n_a = C.shape[0]
    alpha = lag / (lag + dt)
    beta = (dt / (lag + dt))[:, None]
    A = jnp.block([[A, jnp.zeros((A.shape[0], n_a))], [beta * C, jnp.diag(alpha)]])
    B = jnp.concatenate([B, beta * D])
    C = jnp.concatenate([beta * C, jnp.diag(alpha)], axis=1)
    return A, B, C, beta * D, names + tuple(f"lag.position[{i}]" for i in range(n_a))


# ------------------------------------------------------------------------------------------------
# Closing the loop
# ------------------------------------------------------------------------------------------------


def _indices(layout, names, what: str) -> tuple[int, ...]:
    if isinstance(names, str):
        names = (names,)
    try:
        return tuple(int(layout.index(n)) for n in names)
    except KeyError as err:
        raise KeyError(f"close_loop: {what}: {err.args[0]}") from None


def _loop_indices(plant: DescriptorStateSpace, pid: PID, sensors, actuators):
    s = _indices(plant.outputs, sensors, "sensors")
    a = _indices(plant.inputs, actuators, "actuators")
    if len(s) != pid.n_sensors or len(a) != pid.n_actuators:
        raise ValueError(f"close_loop: {len(s)} sensors and {len(a)} actuators given for a PID "
                         f"with Kp of shape {pid.Kp.shape} (n_actuators, n_sensors).")
    if len(set(a)) != len(a) or len(set(s)) != len(s):
        raise ValueError("close_loop: sensors and actuators must not repeat.")
    w = tuple(i for i in range(plant.n_inputs) if i not in a)
    d = _concrete(plant.D)
    if d is not None and np.any(d[np.ix_(s, a)] != 0):
        raise ValueError("close_loop: the plant has a feedthrough D[sensors, actuators] != 0, an "
                         "algebraic loop with a command sampled from the outputs at the same "
                         "time; give a plant whose sensors do not see the actuator inputs "
                         "directly (e.g. measure one step later or through the states).")
    return s, a, w


def _lag(lag, n_a):
    return None if lag is None else _fill(lag, (n_a,))


def _controller(pid, dt, structure, lag):
    A, B, C, D, names = _pid_matrices(pid, dt, structure)
    if lag is not None:
        A, B, C, D, names = _with_lag(A, B, C, D, names, lag, dt)
    return A, B, C, D, names


def _closed(plant, K, s, a, w):
    Ak, Bk, Ck, Dk, k_names = K
    s, a, w = (np.asarray(i, int) for i in (s, a, w))
    n, nk = plant.n_states, Ak.shape[0]
    Cs, Dsw = plant.C[s], plant.D[np.ix_(s, w)]
    Ba, Bw = plant.B[:, a], plant.B[:, w]
    Da, Dw = plant.D[:, a], plant.D[:, w]
    E = jnp.block([[plant.E, jnp.zeros((n, nk))], [jnp.zeros((nk, n)), jnp.eye(nk)]])
    A = jnp.block([[plant.A + Ba @ Dk @ Cs, Ba @ Ck], [Bk @ Cs, Ak]])
    B = jnp.concatenate([Bw + Ba @ Dk @ Dsw, Bk @ Dsw])
    C = jnp.block([[plant.C + Da @ Dk @ Cs, Da @ Ck], [Dk @ Cs, Ck]])
    D = jnp.concatenate([Dw + Da @ Dk @ Dsw, Dk @ Dsw])
    return E, A, B, C, D, k_names


def close_loop(plant: DescriptorStateSpace, pid: PID, sensors: Sequence[str],
               actuators: Sequence[str], *, actuator_lag=None) -> DescriptorStateSpace:
    """The closed loop of ``plant`` and the unlimited ``pid`` (module docstring's timing),
    ``u = PID(-y_sensors)``, as a descriptor system.

    - ``sensors``: plant output names fed back (n_s); ``actuators``: plant input names driven
      (n_a); the other plant inputs are the closed loop's inputs (same names).
    - ``actuator_lag`` (n_a,) s or None: first-order lag between the command and the plant
      input (backward Euler, as :class:`PIDController`'s), states ``lag.position[i]``.
    - States: the plant's, then :func:`pid_state_space`'s (``pid.error_prev`` starts at
      ``-y_sensors_0`` to match ``pid.init``), then the lag's. ``E = diag(E_plant, I)``.
    - Outputs: every plant output, then ``command.<actuator name>`` (the plant's actuator
      inputs, after the lag). Operating point: the plant's.

    Raises ValueError for a feedthrough ``D[sensors, actuators] != 0`` (an algebraic loop).
    """
    s, a, w = _loop_indices(plant, pid, sensors, actuators)
    K = _controller(pid, plant.dt, _structure(pid), _lag(actuator_lag, pid.n_actuators))
    E, A, B, C, D, k_names = _closed(plant, K, s, a, w)
    nk = len(k_names)
    in_names = plant.inputs.names
    return DescriptorStateSpace(
        E, A, B, C, D, plant.dt, jnp.concatenate([plant.x_op, jnp.zeros(nk)]),
        plant.u_op[np.asarray(w, int)],
        jnp.concatenate([plant.y_op, plant.u_op[np.asarray(a, int)]]),
        _layout(plant.states.names + k_names), _layout([in_names[i] for i in w]),
        _layout(plant.outputs.names + tuple(f"command.{in_names[i]}" for i in a)))


def critical_gain(plant: DescriptorStateSpace, pid: PID, sensors: Sequence[str],
                  actuators: Sequence[str], direction: float = 1.0, *, actuator_lag=None,
                  g_max: float = 1e6, g_min: float = 1e-6, n_grid: int = 121,
                  rtol: float = 1e-12) -> float:
    """The gain multiplier ``g`` (scaling ``Kp, Ki, Kd`` of ``pid`` together) at which the
    spectral radius of :func:`close_loop`'s system first crosses 1, moving from the nominal
    ``g = 1`` up (``direction > 0``, to ``g_max``) or down (``direction < 0``, to ``g_min`` and
    then 0): the upper and lower gain margins.

    The closed-loop matrices are affine in ``g`` (the state set taken from ``pid``); the
    largest ``|z|`` of the dense eigenvalues (:func:`jaxsharp.linear.eigen`, unreduced QZ) is
    scanned on a geometric grid of ``n_grid`` points and the first crossing bisected to
    ``rtol`` relative. Returns ``inf`` (up) or ``0.0`` (down) when the stability never changes.
    Host computation (numpy/scipy), not traceable.
    """
    s, a, w = _loop_indices(plant, pid, sensors, actuators)
    structure = _structure(pid)
    lag = _lag(actuator_lag, pid.n_actuators)

    def matrices(scale):
        p = _scaled_gains(pid, scale)
        E, A, *_ = _closed(plant, _controller(p, plant.dt, structure, lag), s, a, w)
        return np.asarray(E), np.asarray(A)

    E, A1 = matrices(1.0)
    A0 = matrices(0.0)[1]
    A1 = A1 - A0
    dt = float(plant.dt)

    def unstable(g) -> bool:
        z = _eigen((A0 + g * A1, E, dt), reduce=False, vectors=False, z_min=0.0).z
        return bool(np.max(np.abs(np.asarray(z)), initial=0.0) > 1.0)

    if direction > 0:
        grid = np.geomspace(1.0, g_max, n_grid)
    else:
        grid = np.concatenate([np.geomspace(1.0, g_min, n_grid), [0.0]])
    nominal = unstable(grid[0])
    for lo, hi in zip(grid[:-1], grid[1:], strict=True):
        if unstable(hi) != nominal:
            while abs(hi - lo) > rtol * max(abs(hi), abs(lo)):
                mid = 0.5 * (lo + hi)
                if unstable(mid) == nominal:
                    lo = mid
                else:
                    hi = mid
            return float(0.5 * (lo + hi))
    return math.inf if direction > 0 else 0.0


# ------------------------------------------------------------------------------------------------
# Limited closed-loop march
# ------------------------------------------------------------------------------------------------


class ClosedLoopResponse(eqx.Module):
    """:func:`simulate_closed_loop`'s result: ``ts`` (N + 1,) s; ``x`` (N + 1, n) plant state
    deviations, the initial state first; ``y`` (N, p) every plant output at ``ts[:-1]``;
    ``u`` (N, n_a) the actuator inputs of the steps (limited commands, after the lag)."""

    ts: Float[Array, " t"]
    x: Float[Array, "t n"]
    y: Float[Array, "t1 p"]
    u: Float[Array, "t1 n_a"]


def _march(plant, pid, lag, w, x0, s, a, iw):
    s, a, iw = (np.asarray(i, int) for i in (s, a, iw))
    Cs, Dsw = plant.C[s], plant.D[np.ix_(s, iw)]
    Ba, Bw = plant.B[:, a], plant.B[:, iw]
    Da, Dw = plant.D[:, a], plant.D[:, iw]
    dt = plant.dt
    lu = jsl.lu_factor(plant.E)
    x0 = jnp.zeros(plant.n_states) if x0 is None else jnp.asarray(x0, jnp.float64)

    def body(carry, wk):
        x, ps, p_prev = carry
        u, ps = pid.step(Cs @ x + Dsw @ wk, ps, dt)
        p = u if lag is None else (lag * p_prev + dt * u) / (lag + dt)
        y = plant.C @ x + Da @ p + Dw @ wk
        x_next = jsl.lu_solve(lu, plant.A @ x + Ba @ p + Bw @ wk)
        return (x_next, ps, p), (x_next, y, p)

    carry0 = (x0, pid.init(Cs @ x0 + Dsw @ w[0], dt=dt), jnp.zeros(pid.n_actuators))
    _, (xs, ys, us) = jax.lax.scan(body, carry0, w)
    ts = dt * jnp.arange(w.shape[0] + 1)
    return ClosedLoopResponse(ts, jnp.concatenate([x0[None], xs]), ys, us)


# one compiled program per (plant size, PID structure, static flags); counts its traces
_march_jit = eqx.filter_jit(eqx.debug.assert_max_traces(_march, max_traces=None))


def simulate_closed_loop(plant: DescriptorStateSpace, pid: PID, sensors: Sequence[str],
                         actuators: Sequence[str], w: Float[Array, "N n_w"],
                         x0: Float[Array, " n"] | None = None, *, actuator_lag=None
                         ) -> ClosedLoopResponse:
    """March the plant with the PID, its limits and anti-windup included (one jitted
    ``lax.scan``, ``E`` LU-factored once), the module docstring's timing.

    ``w`` (N, n_w): the exogenous inputs (the plant inputs other than ``actuators``, in plant
    order); ``x0`` (n,) the initial plant state (None = 0); the PID starts from
    ``pid.init(y_sensors_0)`` and a zero command; ``actuator_lag`` (n_a,) s or None as in
    :func:`close_loop`. Differentiable with respect to every leaf (gains, limits, plant, ``w``);
    a new value of any of them reuses the compiled program (``simulate_closed_loop.jitted``).
    """
    s, a, iw = _loop_indices(plant, pid, sensors, actuators)
    w = jnp.asarray(w, jnp.float64)
    if w.ndim != 2 or w.shape[1] != len(iw) or w.shape[0] < 1:
        raise ValueError(f"simulate_closed_loop: w must have shape (n_steps, {len(iw)}) (the "
                         f"plant inputs other than the actuators), got {w.shape}.")
    return _march_jit(plant, pid, _lag(actuator_lag, pid.n_actuators), w, x0, s, a, iw)


simulate_closed_loop.jitted = _march_jit
