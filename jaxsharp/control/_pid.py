"""Discrete parallel PID (MIMO) with derivative filter, limits and anti-windup, and its adapter
to the coupled march.

The law (the seed paper's Eq. 17), sampled every ``dt`` (s), error ``e_k = r - y_k``:

    u_k = Kp e_k + Ki dt sum_{j<=k} e_j + d_k,
    d_k = (Tf d_{k-1} + Kd (e_k - e_{k-1})) / (Tf + dt)

(the derivative term discretized by backward Euler; ``Tf = 0`` gives the plain difference
``Kd (e_k - e_{k-1}) / dt``). ``e_{-1}`` is the initial error (:meth:`PID.init` from the initial
measurement), so the first derivative sample sees no false step.

Limits, applied to the unlimited command ``v_k`` in this order: position saturation to
``[-u_max, u_max]`` then a rate limit of ``rate_max`` (1/s times the command's unit) about the
previous command, ``u_k = u_{k-1} + clip(sat(v_k) - u_{k-1}, -rate_max dt, rate_max dt)``; both
limits hold exactly, and with ``smooth=True`` (``sat(v) = u_max tanh(v / u_max)``, the clip by
``rate_max dt tanh(. / (rate_max dt))``) too, with derivatives everywhere. ``inf`` means no
limit. Anti-windup: back-calculation, the integrator gets ``dt Kt (u_k - v_k)`` after each step
(``Kt`` (n_a,) 1/s; 0 = none), and/or (static ``clamp=True``) conditional integration: an
actuator's integrator increment is dropped when its command is limited and the increment pushes
further into the limit (a hard switch, also with ``smooth=True``).

Sensor filter (optional, ``sensor_filter=``): a :class:`~jaxsharp.control.SensorFilter` on the
measurement vector, ``e_k = r - F(y)_k`` (e.g. a notch on a structural mode); its state starts
at the steady state of the initial measurement (:meth:`PID.init`).
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..coupled import CoupledOutputs, Inputs
from ._controller import AbstractController
from ._filter import SensorFilter

__all__ = ["PID", "PIDState", "PIDController", "PIDControllerState"]


def _concrete(x):
    """``x`` as a numpy array, or None for a tracer (checks run on concrete values only)."""
    try:
        return np.asarray(x)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def _f64(x):
    return jnp.asarray(x, jnp.float64)


def _fill(x, shape):
    """A float64 array; a scalar is broadcast to ``shape`` (any other shape is kept so that
    ``__check_init__`` can name it)."""
    x = _f64(x)
    return jnp.full(shape, x) if x.ndim == 0 else x


def _sat(v, v_max, smooth: bool):
    """``clip(v, -v_max, v_max)``, or ``v_max tanh(v / v_max)`` (``v_max = inf``: identity, with
    NaN-free derivatives)."""
    if not smooth:
        return jnp.clip(v, -v_max, v_max)
    finite = jnp.isfinite(v_max)
    safe = jnp.where(finite, v_max, 1.0)
    return jnp.where(finite, safe * jnp.tanh(v / safe), v)


class PIDState(eqx.Module):
    """State of a :class:`PID` after step ``k``: ``integral`` (n_a,) ``Ki dt sum e`` plus the
    back-calculation (command units); ``error_prev`` (n_s,) ``e_k``; ``derivative`` (n_a,) the
    filtered derivative term ``d_k``; ``command`` (n_a,) the limited command ``u_k``;
    ``sensor_filter`` (n_s, 2) the sensor filter's state (None without a filter)."""

    integral: Float[Array, " n_a"]
    error_prev: Float[Array, " n_s"]
    derivative: Float[Array, " n_a"]
    command: Float[Array, " n_a"]
    sensor_filter: Float[Array, "n_s 2"] | None = None


class PID(eqx.Module):
    """Discrete parallel PID, ``n_s`` sensors to ``n_a`` actuators (module docstring).

    Array leaves: ``Kp`` (n_a, n_s) command per unit error, ``Ki`` (n_a, n_s) per unit error
    and second, ``Kd`` (n_a, n_s) per unit error rate (error unit times s); ``Tf`` (n_a,) s
    derivative filter time constant (0 = unfiltered); ``setpoint`` (n_s,) ``r`` (default 0:
    regulate deviations); ``u_max`` (n_a,) saturation and ``rate_max`` (n_a,) rate limit (per
    s; ``inf`` = none); ``Kt`` (n_a,) 1/s back-calculation gain (0 = none); ``sensor_filter``
    a :class:`~jaxsharp.control.SensorFilter` of ``n_s`` channels on the measurements (None:
    none; its coefficients are leaves too). A scalar argument
    fills its whole shape (a scalar ``Kp`` alone is a SISO PID: ``(1, 1)``); the shape comes
    from the first 2-D gain. Static: ``smooth`` (tanh limits, differentiable), ``clamp``
    (conditional integration).

    Pure functions: ``init(y0[, u0, dt]) -> PIDState``, ``step(y, state, dt) -> (u,
    state)``.
    """

    Kp: Float[Array, "n_a n_s"]
    Ki: Float[Array, "n_a n_s"]
    Kd: Float[Array, "n_a n_s"]
    Tf: Float[Array, " n_a"]
    setpoint: Float[Array, " n_s"]
    u_max: Float[Array, " n_a"]
    rate_max: Float[Array, " n_a"]
    Kt: Float[Array, " n_a"]
    sensor_filter: SensorFilter | None
    smooth: bool = eqx.field(static=True)
    clamp: bool = eqx.field(static=True)

    def __init__(self, Kp, Ki=0.0, Kd=0.0, *, Tf=0.0, setpoint=0.0, u_max=jnp.inf,
                 rate_max=jnp.inf, Kt=0.0, sensor_filter: SensorFilter | None = None,
                 smooth: bool = False, clamp: bool = False):
        gains = [_f64(k) for k in (Kp, Ki, Kd)]
        shape = next((k.shape for k in gains if k.ndim == 2), (1, 1))
        self.Kp, self.Ki, self.Kd = (_fill(k, shape) for k in gains)
        n_a, n_s = shape
        self.Tf = _fill(Tf, (n_a,))
        self.setpoint = _fill(setpoint, (n_s,))
        self.u_max = _fill(u_max, (n_a,))
        self.rate_max = _fill(rate_max, (n_a,))
        self.Kt = _fill(Kt, (n_a,))
        self.sensor_filter = sensor_filter
        self.smooth = bool(smooth)
        self.clamp = bool(clamp)

    def __check_init__(self):
        shape = self.Kp.shape
        if len(shape) != 2:
            raise ValueError(f"PID.Kp must have shape (n_actuators, n_sensors) (or be a scalar "
                             f"for SISO), got {shape}.")
        n_a, n_s = shape
        want = {"Ki": (n_a, n_s), "Kd": (n_a, n_s), "Tf": (n_a,), "setpoint": (n_s,),
                "u_max": (n_a,), "rate_max": (n_a,), "Kt": (n_a,)}
        for name, w in want.items():
            got = getattr(self, name).shape
            if got != w:
                raise ValueError(f"PID.{name} must have shape {w} (or be a scalar) for "
                                 f"{n_a} actuators and {n_s} sensors (Kp {shape}), got {got}.")
        checks = {"Kp": (np.isfinite, "finite"), "Ki": (np.isfinite, "finite"),
                  "Kd": (np.isfinite, "finite"), "Kt": (np.isfinite, "finite"),
                  "setpoint": (np.isfinite, "finite"),
                  "Tf": (lambda x: np.isfinite(x) & (x >= 0), "finite and >= 0 s"),
                  "u_max": (lambda x: x > 0, "> 0 (inf: no saturation)"),
                  "rate_max": (lambda x: x > 0, "> 0 per s (inf: no rate limit)")}
        for name, (ok, what) in checks.items():
            val = _concrete(getattr(self, name))
            if val is not None and not np.all(ok(val)):
                raise ValueError(f"PID.{name} must be {what}, got {val.tolist()}.")
        f = self.sensor_filter
        if f is not None and (not isinstance(f, SensorFilter) or f.n_channels != n_s):
            got = f.n_channels if isinstance(f, SensorFilter) else type(f).__name__
            raise ValueError(f"PID.sensor_filter must be a SensorFilter of {n_s} channels (one "
                             f"per sensor), got {got}.")

    @property
    def n_sensors(self) -> int:
        return self.Kp.shape[1]

    @property
    def n_actuators(self) -> int:
        return self.Kp.shape[0]

    def init(self, y0: Float[Array, " n_s"], u0: Float[Array, " n_a"] | None = None,
             dt=None) -> PIDState:
        """The state before the first step: zero integral and derivative, ``error_prev`` the
        initial error ``r - F(y0)`` (no false derivative step), ``command`` ``u0`` (the command
        the rate limit starts from; default 0), the sensor filter at its steady state for
        ``y0`` (then ``F(y0) = dc_gain y0``; ``dt`` (s), the sampling step, is needed for it)."""
        y0 = jnp.asarray(y0, jnp.float64)
        if y0.shape != (self.n_sensors,):
            raise ValueError(f"PID.init: y0 must have shape ({self.n_sensors},), got "
                             f"{y0.shape}.")
        zero = jnp.zeros(self.n_actuators)
        u0 = zero if u0 is None else jnp.broadcast_to(_f64(u0), zero.shape)
        f = self.sensor_filter
        if f is None:
            return PIDState(zero, self.setpoint - y0, zero, u0)
        if dt is None:
            raise ValueError("PID.init: a PID with a sensor_filter needs dt (s) to start the "
                             "filter at its steady state.")
        return PIDState(zero, self.setpoint - f.dc_gain() * y0, zero, u0, f.init(y0, dt))

    def limit(self, v: Float[Array, " n_a"], u_prev: Float[Array, " n_a"], dt
              ) -> Float[Array, " n_a"]:
        """The limited command from the unlimited ``v`` and the previous command ``u_prev``:
        saturation, then the rate limit about ``u_prev``."""
        u_sat = _sat(v, self.u_max, self.smooth)
        return u_prev + _sat(u_sat - u_prev, self.rate_max * dt, self.smooth)

    def step(self, y: Float[Array, " n_s"], state: PIDState, dt: Float[Array, ""]
             ) -> tuple[Float[Array, " n_a"], PIDState]:
        """One sample: the command ``u_k`` (n_a,) from the measurement ``y_k`` (n_s,) and the
        state after step ``k - 1``, time step ``dt`` (s); returns ``(u_k, state_k)``."""
        y = jnp.asarray(y, jnp.float64)
        if y.shape != (self.n_sensors,):
            raise ValueError(f"PID.step: y must have shape ({self.n_sensors},), got {y.shape}.")
        f_state = state.sensor_filter
        if self.sensor_filter is not None:
            y, f_state = self.sensor_filter.step(y, f_state, dt)
        e = self.setpoint - y
        d_integral = dt * (self.Ki @ e)
        integral = state.integral + d_integral
        derivative = (self.Tf * state.derivative + self.Kd @ (e - state.error_prev)) / (
            self.Tf + dt)
        proportional = self.Kp @ e
        v = proportional + integral + derivative
        u = self.limit(v, state.command, dt)
        if self.clamp:
            hold = (v - u) * d_integral > 0
            integral = jnp.where(hold, state.integral, integral)
            v = proportional + integral + derivative
            u = self.limit(v, state.command, dt)
        integral = integral + dt * self.Kt * (u - v)
        return u, PIDState(integral, e, derivative, u, f_state)


# ------------------------------------------------------------------------------------------------
# Adapter to jaxsharp.coupled.simulate
# ------------------------------------------------------------------------------------------------


def _scaled_gains(pid: PID, k) -> PID:
    """``pid`` with ``Kp, Ki, Kd`` all multiplied by ``k`` (a simultaneous gain margin's law);
    its filters, limits and lags kept. Traceable in ``k`` and the gains."""
    return eqx.tree_at(lambda q: (q.Kp, q.Ki, q.Kd), pid, (k * pid.Kp, k * pid.Ki, k * pid.Kd))


def _sensor_spec(spec) -> tuple[str, tuple[int, ...]]:
    if isinstance(spec, str):
        return spec, ()
    field, index = spec
    index = (index,) if isinstance(index, int | np.integer) else tuple(index)
    return str(field), tuple(int(i) for i in index)


_THRUST = re.compile(r"thrust\[(\d+)\]")


def _channel(c) -> int | str:
    """A control index (int), or a thrust channel ``'thrust[p]'`` (kept as that string)."""
    if isinstance(c, str):
        if not _THRUST.fullmatch(c):
            raise ValueError(f"PIDController.actuators: a channel is a control index (int) or "
                             f"'thrust[p]' (propeller p), got '{c}'.")
        return c
    return int(c)


def _actuator_spec(spec) -> tuple[tuple[int | str, float], ...]:
    if isinstance(spec, int | np.integer | str):
        return ((_channel(spec), 1.0),)
    return tuple((_channel(c), float(s)) for c, s in spec)


class PIDControllerState(eqx.Module):
    """State of a :class:`PIDController`: ``pid`` (:class:`PIDState`), ``reference`` (n_s,)
    the measurement subtracted before the PID (the initial one, or zeros when ``absolute``),
    ``position`` (n_a,) the lagged actuator command."""

    pid: PIDState
    reference: Float[Array, " n_s"]
    position: Float[Array, " n_a"]


class PIDController(AbstractController):
    """A :class:`PID` in the coupled march (:func:`jaxsharp.coupled.simulate`).

    - ``sensors`` (static): one ``(field, index)`` per PID input, a
      :class:`~jaxsharp.coupled.CoupledOutputs` field and its component, e.g.
      ``("root_moment_b", (1,))`` (root bending about y_b, N m), ``("w_a", (1,))`` (pitch rate,
      rad/s), ``"tip_deflection"`` (m; a bare name is index ``()``).
    - ``actuators`` (static): one per PID output, a channel, or ``((channel, sign), ...)`` for
      an actuator driving several channels (e.g. ``((0, 1.0), (3, -1.0))``). A channel is a
      control index (its command in rad) or ``'thrust[p]'``, propeller ``p``'s thrust (N,
      added to the trim thrust the march holds; e.g. ``(("thrust[0]", 1.0), ("thrust[1]",
      1.0))`` for both propellers together).
      Sign convention: a positive command is the control's positive deflection (rad; trailing
      edge down for flaps and ailerons; the hale's aileron channel puts the starboard trailing
      edge down), or more thrust.
    - ``dt`` () s: the march's time step (a leaf; must equal the system's).
    - ``lag`` (n_a,) s: first-order actuator lag, backward Euler ``p_k = (lag p_{k-1} + dt u_k)
      / (lag + dt)`` on the limited command (0 = none, ``p_k = u_k``); the commands are the
      increments ``M p_k`` over the open-loop controls.
    - ``absolute`` (static): False (default) feeds the PID the deviation ``y - y0`` from the
      initial (trim) measurement, so its setpoint is a deviation (0: regulate back to trim);
      True feeds the absolute ``y`` (what ``setpoint=`` in the constructor sets).
    """

    pid: PID
    dt: Float[Array, ""]
    lag: Float[Array, " n_a"]
    sensors: tuple[tuple[str, tuple[int, ...]], ...] = eqx.field(static=True)
    actuators: tuple[tuple[tuple[int | str, float], ...], ...] = eqx.field(static=True)
    absolute: bool = eqx.field(static=True)

    def __init__(self, pid: PID, sensors: Sequence, actuators: Sequence, dt, *, lag=0.0,
                 setpoint=None, absolute: bool = False):
        if setpoint is not None:
            pid = eqx.tree_at(lambda p: p.setpoint, pid,
                              jnp.broadcast_to(_f64(setpoint), pid.setpoint.shape))
            absolute = True
        self.pid = pid
        self.dt = _f64(dt)
        self.lag = _fill(lag, (pid.n_actuators,))
        self.sensors = tuple(_sensor_spec(s) for s in sensors)
        self.actuators = tuple(_actuator_spec(a) for a in actuators)
        self.absolute = bool(absolute)

    def __check_init__(self):
        if len(self.sensors) != self.pid.n_sensors:
            raise ValueError(f"PIDController.sensors: {len(self.sensors)} given for a PID with "
                             f"{self.pid.n_sensors} sensors (Kp {self.pid.Kp.shape}).")
        if len(self.actuators) != self.pid.n_actuators:
            raise ValueError(f"PIDController.actuators: {len(self.actuators)} given for a PID "
                             f"with {self.pid.n_actuators} actuators (Kp {self.pid.Kp.shape}).")
        for field, _ in self.sensors:
            if field not in CoupledOutputs.__dataclass_fields__:
                raise ValueError(f"PIDController.sensors: '{field}' is not a CoupledOutputs "
                                 f"field; known: {', '.join(CoupledOutputs.__dataclass_fields__)}.")
        for a in self.actuators:
            if not a or any(isinstance(c, int) and c < 0 for c, _ in a):
                raise ValueError(f"PIDController.actuators: channels must be >= 0, got {a}.")
        if self.dt.shape != ():
            raise ValueError(f"PIDController.dt must be a scalar (s), got shape {self.dt.shape}.")
        if self.lag.shape != (self.pid.n_actuators,):
            raise ValueError(f"PIDController.lag must have shape ({self.pid.n_actuators},) s, "
                             f"got {self.lag.shape}.")
        dt, lag = _concrete(self.dt), _concrete(self.lag)
        if dt is not None and not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"PIDController.dt must be finite and > 0 s, got {dt.tolist()}.")
        if lag is not None and not np.all(np.isfinite(lag) & (lag >= 0)):
            raise ValueError(f"PIDController.lag must be finite and >= 0 s, got "
                             f"{lag.tolist()}.")

    def measure(self, outputs: CoupledOutputs) -> Float[Array, " n_s"]:
        """The sensor vector ``y`` (n_s,) (absolute) from the outputs."""
        ys = []
        for field, index in self.sensors:
            y = jnp.asarray(getattr(outputs, field))[index]
            if y.shape != ():
                raise ValueError(f"PIDController: {field}{list(index)} has shape {y.shape}; "
                                 "give the index down to one component.")
            ys.append(y)
        return jnp.stack(ys)

    def mixing(self, n_controls: int) -> np.ndarray:
        """``M`` (n_controls, n_a): control increments ``M p`` from the actuator commands."""
        m = np.zeros((n_controls, self.pid.n_actuators))
        for i, a in enumerate(self.actuators):
            for c, s in a:
                if isinstance(c, str):
                    continue
                if c >= n_controls:
                    raise ValueError(f"PIDController.actuators: channel {c} out of range: the "
                                     f"model has {n_controls} controls.")
                m[c, i] += s
        return m

    @property
    def drives_thrust(self) -> bool:
        """Whether an actuator drives a ``'thrust[p]'`` channel."""
        return any(isinstance(c, str) for a in self.actuators for c, _ in a)

    def thrust_mixing(self, n_thrust: int) -> np.ndarray:
        """``M_T`` (n_thrust, n_a): thrust increments ``M_T p`` (N) from the actuator
        commands."""
        m = np.zeros((n_thrust, self.pid.n_actuators))
        for i, a in enumerate(self.actuators):
            for c, s in a:
                if not isinstance(c, str):
                    continue
                p = int(_THRUST.fullmatch(c).group(1))
                if p >= n_thrust:
                    raise ValueError(f"PIDController.actuators: '{c}' out of range: the model "
                                     f"has {n_thrust} propellers.")
                m[p, i] += s
        return m

    def init(self, outputs0: CoupledOutputs) -> PIDControllerState:
        y0 = self.measure(outputs0)
        ref = jnp.zeros_like(y0) if self.absolute else y0
        return PIDControllerState(self.pid.init(y0 - ref, dt=self.dt), ref,
                                  jnp.zeros(self.pid.n_actuators))

    def __call__(self, t, outputs: CoupledOutputs, cstate: PIDControllerState):
        u, pstate = self.pid.step(self.measure(outputs) - cstate.reference, cstate.pid, self.dt)
        position = (self.lag * cstate.position + self.dt * u) / (self.lag + self.dt)
        controls = jnp.asarray(self.mixing(outputs.controls.shape[-1])) @ position
        thrust = (jnp.asarray(self.thrust_mixing(outputs.thrust.shape[-1])) @ position
                  if self.drives_thrust else None)
        return (Inputs(controls=controls, thrust=thrust),
                PIDControllerState(pstate, cstate.reference, position))
