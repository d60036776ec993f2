"""Gust-load alleviation: a :class:`~jaxsharp.control.PID` closed around the explicit linear gust
model of :mod:`jaxsharp.encounter` (:class:`~jaxsharp.encounter.LinearGustModel`).

Timing (that of :func:`jaxsharp.coupled.simulate`'s controller and of
:func:`jaxsharp.encounter.linear_encounter`): at step ``k`` the PID sees the sensor deviations
``y_k = C_s x_k`` (at ``t_k``; the operating point's zero deviation first), its limited command
``u_k`` (rad for the control surfaces) is the actuator input of the step

    x_{k+1} = a x_k + b_gust w_{k+1} + b_u[:, actuators] u_k,

``w_{k+1}`` the gust at the collocation points at ``t_{k+1}``. The response rows are
``y[k + 1] = c x_{k+1} + d_u[:, actuators] u_k`` (those of :func:`linear_encounter` fed the
same commands). A feedthrough ``d_u[sensors, actuators] != 0`` would be an algebraic loop and is
refused. The PID's limits (saturation, rate) and anti-windup act in the march;
:func:`closed_loop_matrix` and :func:`closed_loop_stability` are those of the unlimited law.
"""

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..encounter import GustResponse, LinearGustModel
from ..encounter import gust_inputs_at as _gust_at
from ._closed_loop import _pid_matrices, _structure
from ._pid import PID, _concrete, _scaled_gains

__all__ = ["closed_loop_encounter", "closed_loop_sweep", "ClosedLoopPeaks",
           "closed_loop_matrix", "closed_loop_stability", "critical_loop_gain", "LoopStability"]


def _names(x) -> tuple[str, ...]:
    return (x,) if isinstance(x, str) else tuple(x)


def _loop(g: LinearGustModel, pid: PID, sensors, actuators, outputs, what: str):
    """Static index tuples ``(sensors, actuators, outputs)`` with the checks of the loop."""
    sensors, actuators = _names(sensors), _names(actuators)
    if len(sensors) != pid.n_sensors or len(actuators) != pid.n_actuators:
        raise ValueError(f"{what}: {len(sensors)} sensors and {len(actuators)} actuators given "
                         f"for a PID with Kp of shape {pid.Kp.shape} (n_actuators, n_sensors).")
    s = tuple(int(i) for i in g.sensor_index(sensors))
    a = tuple(int(i) for i in g.input_index(actuators))
    if len(set(a)) != len(a):
        raise ValueError(f"{what}: actuators must not repeat, got {actuators}.")
    o = tuple(range(len(g.sensors))) if outputs is None else tuple(
        int(i) for i in g.sensor_index(_names(outputs)))
    d = _concrete(g.d_u)
    if d is not None and np.any(d[np.ix_(s, a)] != 0):
        raise ValueError(f"{what}: the model has a feedthrough d_u[sensors, actuators] != 0, an "
                         "algebraic loop with a command sampled from the sensors at the same "
                         "time; feed back sensors that see the actuators through the states.")
    return s, a, o


def _march(g: LinearGustModel, pid: PID, s, a, o, field, n_steps: int):
    """Histories ``(y (N + 1, q) of the sensors o, u (N, n_a))`` of one closed-loop encounter."""
    s, a, o = (np.asarray(i, int) for i in (s, a, o))
    c_s, b_a = g.c[s], g.b_u[:, a]
    c_o, d_oa = g.c[o], g.d_u[np.ix_(o, a)]

    def body(carry, k):
        x, ps = carry
        u, ps = pid.step(c_s @ x, ps, g.dt)
        x_next = g.a @ x + g.b_gust @ _gust_at(g, field, k) + b_a @ u
        return (x_next, ps), (c_o @ x_next + d_oa @ u, u)

    x0 = jnp.zeros(g.n_states)
    _, (ys, us) = jax.lax.scan(body, (x0, pid.init(c_s @ x0, dt=g.dt)), jnp.arange(n_steps))
    return jnp.concatenate([(c_o @ x0)[None], ys]), us


def _encounter(g, pid, s, a, o, field, n_steps):
    ys, us = _march(g, pid, s, a, o, field, n_steps)
    o_np = np.asarray(o, int)
    return GustResponse(g.t0 + g.dt * jnp.arange(n_steps + 1), ys, g.y_op[o_np], us,
                        tuple(g.sensors[i] for i in o))


_encounter_jit = eqx.filter_jit(eqx.debug.assert_max_traces(_encounter, max_traces=None))


def _check_steps(n_steps, what):
    if not (isinstance(n_steps, int) and n_steps >= 1):
        raise ValueError(f"{what}: n_steps must be an int >= 1, got {n_steps!r}.")


def closed_loop_encounter(g: LinearGustModel, pid: PID, sensors: Sequence[str],
                          actuators: Sequence[str], field, n_steps: int, *,
                          outputs: Sequence[str] | None = None) -> GustResponse:
    """March the linear gust model ``g`` with ``pid`` feeding the deviations of ``sensors`` (n_s
    names of ``g.sensors``) back to ``actuators`` (n_a names of ``g.inputs``, e.g.
    ``'controls[aileron_sym]'``, positive = both trailing edges down), ``n_steps`` steps
    through the gust ``field`` (module docstring's timing; the PID's limits included).

    Returns a :class:`~jaxsharp.encounter.GustResponse` of the sensors ``outputs`` (default
    all), ``commands`` (N, n_a) the limited actuator commands (rad), in the order of
    ``actuators``. One jitted ``lax.scan``: new gains, limits or gust parameters reuse the
    compiled program (``closed_loop_encounter.jitted``); differentiable with respect to every
    leaf (gains, model, field)."""
    _check_steps(n_steps, "closed_loop_encounter")
    s, a, o = _loop(g, pid, sensors, actuators, outputs, "closed_loop_encounter")
    return _encounter_jit(g, pid, s, a, o, field, n_steps)


closed_loop_encounter.jitted = _encounter_jit


class ClosedLoopPeaks(eqx.Module):
    """:func:`closed_loop_sweep` result per batch member: ``peaks`` (B, q) max |deviation| of the
    sensors kept, ``command_peak`` (B, n_a) max |u| (rad), ``rate_peak`` (B, n_a) max
    |u_k - u_{k-1}| / dt (rad/s; ``u_{-1} = 0``); ``sensors``, ``actuators`` (static names)."""

    peaks: Float[Array, "b q"]
    command_peak: Float[Array, "b n_a"]
    rate_peak: Float[Array, "b n_a"]
    sensors: tuple[str, ...] = eqx.field(static=True)
    actuators: tuple[str, ...] = eqx.field(static=True)

    def __getitem__(self, name: str) -> Float[Array, " b"]:
        """max |deviation| of sensor ``name`` per batch member."""
        if name not in self.sensors:
            raise KeyError(f"unknown sensor '{name}'; the sweep kept {', '.join(self.sensors)}.")
        return self.peaks[:, self.sensors.index(name)]


def _rates(us, dt):
    """|u_k - u_{k-1}| / dt (N, n_a), from a zero command before the first step."""
    return jnp.abs(jnp.diff(us, axis=0, prepend=jnp.zeros_like(us[:1]))) / dt


def _sweep(g, pid, s, a, o, fields, n_steps):
    def one(field):
        ys, us = _march(g, pid, s, a, o, field, n_steps)
        return (jnp.max(jnp.abs(ys), 0), jnp.max(jnp.abs(us), 0),
                jnp.max(_rates(us, g.dt), 0))

    return jax.vmap(one)(fields)


_sweep_jit = eqx.filter_jit(eqx.debug.assert_max_traces(_sweep, max_traces=None))


def closed_loop_sweep(g: LinearGustModel, pid: PID, sensors: Sequence[str],
                      actuators: Sequence[str], fields, n_steps: int, *,
                      outputs: Sequence[str] = ("root_bending_moment",)) -> ClosedLoopPeaks:
    """:func:`closed_loop_encounter` over a batch of gust ``fields`` (a field module whose array
    leaves have a leading batch axis, e.g. ``jax.vmap(lambda L: one_minus_cosine(g, w, L))(Ls)``)
    in one vmapped, jitted march: the peaks of ``outputs`` and of the commands and their rates
    per member (:class:`ClosedLoopPeaks`). New gains or a new batch of the same size reuse the
    compiled program (``closed_loop_sweep.jitted``)."""
    from ..encounter import batch_size as _batch_size

    _check_steps(n_steps, "closed_loop_sweep")
    s, a, o = _loop(g, pid, sensors, actuators, outputs, "closed_loop_sweep")
    _batch_size(fields)
    peaks, u_pk, rate_pk = _sweep_jit(g, pid, s, a, o, fields, n_steps)
    return ClosedLoopPeaks(peaks, u_pk, rate_pk, tuple(g.sensors[i] for i in o),
                           _names(actuators))


closed_loop_sweep.jitted = _sweep_jit


# ------------------------------------------------------------------------------------------------
# The closed-loop transition matrix and its stability
# ------------------------------------------------------------------------------------------------


def _matrix(g, pid, s, a, structure):
    s, a = np.asarray(s, int), np.asarray(a, int)
    ak, bk, ck, dk, _ = _pid_matrices(pid, g.dt, structure)
    c_s, b_a = g.c[s], g.b_u[:, a]
    return jnp.block([[g.a + b_a @ dk @ c_s, b_a @ ck], [bk @ c_s, ak]])


def closed_loop_matrix(g: LinearGustModel, pid: PID, sensors: Sequence[str],
                       actuators: Sequence[str], *, structure=None) -> Float[Array, "n1 n1"]:
    """The explicit closed-loop transition matrix of ``g`` and the unlimited ``pid`` (module
    docstring's timing), states ``[x, pid states]`` as
    :func:`~jaxsharp.control.pid_state_space`'s (integral, previous error, filtered
    derivative; only those the concrete gains need, all of them for traced gains, or the
    ``structure`` given: three boolean arrays (n_a,), (n_s,), (n_a,); then the sensor filter's
    two per sensor, when the PID has one). Traceable and differentiable in the gains (and the
    filter's coefficients)."""
    s, a, _ = _loop(g, pid, sensors, actuators, (), "closed_loop_matrix")
    structure = _structure(pid) if structure is None else structure
    return _matrix(g, pid, s, a, tuple(np.asarray(m, bool) for m in structure))


class LoopStability(eqx.Module):
    """:func:`closed_loop_stability` result (host numbers): ``spectral_radius`` max |z| and
    ``max_real`` (1/s) max Re s, ``s = log(z) / dt``, of the closed loop; ``open_*`` the same
    of the open loop ``g.a``; ``new_unstable`` the closed-loop eigenvalues with |z| > 1 +
    ``tol`` beyond the open loop's count there (0: the feedback destabilises nothing)."""

    spectral_radius: float
    max_real: float
    open_spectral_radius: float
    open_max_real: float
    new_unstable: int


def _real_s(z, dt):
    z = z[np.abs(z) > 0]
    return float(np.max(np.log(np.abs(z))) / dt) if z.size else -np.inf


def closed_loop_stability(g: LinearGustModel, pid: PID, sensors: Sequence[str],
                          actuators: Sequence[str], *, tol: float = 1e-9) -> LoopStability:
    """Eigenvalues of :func:`closed_loop_matrix` (dense numpy) against those of the open loop:
    spectral radius, max real part of the continuous eigenvalues, and the count of unstable
    eigenvalues the feedback adds (:class:`LoopStability`). Host computation."""
    return _stability(g, pid, sensors, actuators, tol, np.linalg.eigvals(np.asarray(g.a)))


def _stability(g, pid, sensors, actuators, tol, z_ol) -> LoopStability:
    """:func:`closed_loop_stability` with the open loop's eigenvalues ``z_ol`` given."""
    dt = float(g.dt)
    z_cl = np.linalg.eigvals(np.asarray(closed_loop_matrix(g, pid, sensors, actuators)))
    n_cl = int(np.sum(np.abs(z_cl) > 1.0 + tol))
    n_ol = int(np.sum(np.abs(z_ol) > 1.0 + tol))
    return LoopStability(float(np.max(np.abs(z_cl))), _real_s(z_cl, dt),
                         float(np.max(np.abs(z_ol))), _real_s(z_ol, dt), max(n_cl - n_ol, 0))


def critical_loop_gain(g: LinearGustModel, pid: PID, sensors: Sequence[str],
                       actuators: Sequence[str], *, lo: float = 1e-5, hi: float = 1e-1,
                       rtol: float = 1e-2) -> float:
    """The factor ``k`` scaling ``Kp, Ki, Kd`` of ``pid`` together at which the closed loop of
    the gust model first adds an unstable eigenvalue to the open loop's
    (:func:`closed_loop_stability`'s ``new_unstable``; the free aircraft's neutral heading and
    altitude modes at ``|z| = 1`` do not count), by geometric bisection in ``[lo, hi]`` to
    ``rtol`` relative. With ``pid = PID(sign)`` it is the critical ``|Kp|`` of a P law.
    Raises ``ValueError`` unless the loop is stable at ``lo`` and unstable at ``hi``. Host
    computation (:func:`jaxsharp.control.critical_gain` is the spectral-radius version for a
    descriptor plant)."""
    z_ol = np.linalg.eigvals(np.asarray(g.a))  # once: the bisection needs the closed loop's

    def unstable(k):
        return _stability(g, _scaled_gains(pid, k), sensors, actuators, 1e-9,
                          z_ol).new_unstable > 0

    if unstable(lo) or not unstable(hi):
        raise ValueError(f"critical_loop_gain: the loop is not stable at the factor {lo:g} and "
                         f"unstable at {hi:g}: no critical gain between.")
    while hi / lo > 1.0 + rtol:
        mid = float(np.sqrt(lo * hi))
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    return float(np.sqrt(lo * hi))
