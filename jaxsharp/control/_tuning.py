"""Gradient tuning of a gust-load-alleviation PID (optax) on the linear gust model.

The loss of a :class:`~jaxsharp.control.PID` over a batch of 1-cos (or DARPA) gusts of lengths
``L_b`` (:class:`GLALoss`):

    J = KS_b( KS_t |y_b(t)| / P_b )                                      (peak load ratio)
        + w ( relu(KS_{b,t} |u| / u_lim - 1)^2 + relu(KS_{b,t} |du/dt| / rate_lim - 1)^2 )
        + w_s sum_{i, f in (1, m)} relu(|z_i(f K)|^2 - r^2)^2                (stability)

``y_b`` the closed-loop deviation of the load sensor (default the root bending moment, N m) in
the encounter of :func:`~jaxsharp.control.closed_loop_encounter`, ``P_b`` its open-loop peak,
``KS_rho(v) = max v + log(sum exp(rho (v - max v))) / rho`` the Kreisselmeier-Steinhauser
aggregate (an upper bound of the max, smooth, within ``log(n) / rho`` of it) over time, over
both signs, and over the batch; ``z_i`` the eigenvalues of the closed-loop transition matrix
(:func:`~jaxsharp.control.closed_loop_matrix`, ``jnp.linalg.eigvals``: differentiable) of the
loop with the gains ``K`` and with the gains times the ``gain_margin`` ``m`` (default 2: 6 dB),
and ``r`` the ``stability_radius`` (default: 1, or the open loop's spectral radius where larger,
times 1 + 1e-6: the free aircraft's heading and altitude integrators sit at z = 1 and the
UVLM's near-Nyquist modes just outside, by 6.5e-8 on the hale, where the feedback leaves
them). The limits are penalties (the KS upper bound makes them conservative by about
``log(n_eff) / rho``); the result reports the exact peaks. With ``stability_power=1`` the
stability term is the hinge ``relu(|z_i|^2 - r^2)`` itself, an exact penalty (zero inside,
a finite slope at the boundary): the squared hinge's slope vanishes at the boundary, and for an
eigenvalue the gains move slowly (the hale's UVLM pair at 13.5 Hz, |z| up by 4.5e-4 per unit
factor on the gains) it balances the load's gradient only well outside ``r``.

:func:`tune_gla` descends ``J`` with an optax optimizer on the gains scaled to O(1)
(``Kp`` by ``u_lim / max P_b``, ``Ki`` by that over ``tau``, ``Kd`` by that times ``tau``,
``tau = mean(L_b) / u_inf`` the gust's passage time), gradients by ``jax.grad`` through the
closed-loop scan, and returns the best iterate (smallest worst peak ratio) that keeps the
limits, the loop within ``r`` and the margin loop within ``r (1 + margin_tol)``. With
``'filter'`` among its ``params`` it tunes the PID's :class:`~jaxsharp.control.SensorFilter`
too, one second-order section per sensor (:meth:`~jaxsharp.control.SensorFilter.section`), its
design variables the logs of the zero and pole frequencies and dampings.
Tune on a reduced model (:func:`jaxsharp.encounter.balanced_truncation`) and pass the full one
as ``validate=`` for the reported figures.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float

from ..encounter import LinearGustModel, gust_length_sweep, one_minus_cosine
from ._filter import SensorFilter
from ._gla import (
    _loop,
    _march,
    _matrix,
    _names,
    _rates,
    closed_loop_stability,
    closed_loop_sweep,
)
from ._pid import PID, _concrete, _scaled_gains

__all__ = ["GLALoss", "gla_loss", "tune_gla", "TuningResult", "ks"]

_GAINS = ("Kp", "Ki", "Kd")
_PARAMS = _GAINS + ("filter",)
# the sensor filter's design variables per channel, logs of (SensorFilter.section_parameters)
_SECTION = ("zero_hz", "zero_damping", "pole_hz", "pole_damping")
_LIMIT_RAD = float(np.deg2rad(10.0))  # default aileron limit: 10 deg
_RATE_LIMIT_RAD_S = float(np.deg2rad(100.0))  # default rate limit: 100 deg/s


def ks(v: Float[Array, "..."], rho) -> Float[Array, ""]:
    """Kreisselmeier-Steinhauser aggregate of all of ``v``: ``max v + log(sum exp(rho (v - max
    v))) / rho``, an upper bound of ``max v`` within ``log(v.size) / rho``, smooth (the max is
    shifted out with its gradient stopped, which leaves the value and its gradient exact)."""
    v = jnp.ravel(v)
    m = jax.lax.stop_gradient(jnp.max(v))
    return m + jnp.log(jnp.sum(jnp.exp(rho * (v - m)))) / rho


def _relu2(x):
    return jnp.square(jnp.maximum(x, 0.0))


class GLALoss(eqx.Module):
    """The tuning loss of the module docstring as a callable ``loss(pid) -> (J, aux)``.

    Leaves: ``g`` (the :class:`~jaxsharp.encounter.LinearGustModel` marched), ``fields`` (a
    batch of gust fields), ``open_peak`` (B,) the load sensor's open-loop peaks (N m),
    ``limit_rad`` () and ``rate_limit_rad_s`` () the command limits (inf: none),
    ``stability_radius`` (), ``gain_margin`` (), ``rho_time``, ``rho_batch`` the KS
    parameters (over time on values normalised to O(1), and over the batch),
    ``penalty_weight``, ``stability_weight``.
    Static: ``n_steps``, the loop's indices, and ``structure`` (the PID states kept in the
    stability matrix). ``aux``: dict of ``peak`` (B,) the exact closed-loop peaks (N m),
    ``command_peak`` (rad) and ``rate_peak`` (rad/s) over the batch, ``ratio``, ``limits``
    and ``stability`` (the three terms), ``radius`` and ``margin_radius`` the spectral radii of
    the loop and of the loop with the gains x ``gain_margin``."""

    g: LinearGustModel
    fields: object
    open_peak: Float[Array, " b"]
    limit_rad: Float[Array, ""]
    rate_limit_rad_s: Float[Array, ""]
    stability_radius: Float[Array, ""]
    gain_margin: Float[Array, ""]
    rho_time: Float[Array, ""]
    rho_batch: Float[Array, ""]
    penalty_weight: Float[Array, ""]
    stability_weight: Float[Array, ""]
    n_steps: int = eqx.field(static=True)
    loop: tuple = eqx.field(static=True)
    structure: tuple = eqx.field(static=True)
    stability_power: int = eqx.field(static=True, default=2)

    def __call__(self, pid: PID):
        s, a, o = self.loop
        g = self.g

        def one(field):
            ys, us = _march(g, pid, s, a, o, field, self.n_steps)
            return ys[:, 0], us

        ys, us = jax.vmap(one)(self.fields)  # (B, N + 1), (B, N, n_a)
        rates = _rates_batch(us, g.dt)
        y_n = ys / self.open_peak[:, None]
        per_gust = jax.vmap(lambda v: ks(jnp.concatenate([v, -v]), self.rho_time))(y_n)
        ratio = ks(per_gust, self.rho_batch)
        u_ks = ks(jnp.concatenate([us, -us]) / self.limit_rad, self.rho_time)
        r_ks = ks(rates / self.rate_limit_rad_s, self.rho_time)
        limits = _relu2(u_ks - 1.0) + _relu2(r_ks - 1.0)
        stability, radii = 0.0, []
        for factor in (1.0, self.gain_margin):  # the loop and the loop with the gains x margin
            z = jnp.linalg.eigvals(_matrix(g, _scaled_gains(pid, factor), s, a,
                                           self.structure))
            mag2 = jnp.real(z) ** 2 + jnp.imag(z) ** 2  # |z|^2: smooth at z = 0
            excess = jnp.maximum(mag2 - self.stability_radius ** 2, 0.0)
            stability = stability + jnp.sum(excess if self.stability_power == 1
                                            else jnp.square(excess))
            radii.append(jnp.sqrt(jax.lax.stop_gradient(jnp.max(mag2))))
        loss = ratio + self.penalty_weight * limits + self.stability_weight * stability
        aux = {"peak": jnp.max(jnp.abs(ys), axis=1), "command_peak": jnp.max(jnp.abs(us)),
               "rate_peak": jnp.max(rates), "ratio": ratio, "limits": limits,
               "stability": stability, "radius": radii[0], "margin_radius": radii[1]}
        return loss, aux


def _rates_batch(us, dt):
    return jax.vmap(lambda u: _rates(u, dt))(us)


def _structure_for(pid: PID, params) -> tuple:
    """The PID states the stability matrix keeps: those the concrete gains of ``pid`` need,
    plus those that the tuned ``params`` can switch on."""
    ki, kd, tf = (np.asarray(x) for x in (pid.Ki, pid.Kd, pid.Tf))
    keep_i = np.any(ki != 0, axis=1) | ("Ki" in params)
    keep_e = np.any(kd != 0, axis=0) | ("Kd" in params)
    keep_d = (np.any(kd != 0, axis=1) | ("Kd" in params)) & (tf > 0)
    n_a, n_s = pid.Kp.shape
    return tuple(tuple(bool(b) for b in np.broadcast_to(k, (n,)))
                 for k, n in ((keep_i, n_a), (keep_e, n_s), (keep_d, n_a)))


def _open_radius(g: LinearGustModel, rtol: float = 1e-6) -> float:
    """The default stability radius: 1, or the open loop's spectral radius where that is
    larger (the marginal rigid-body integrators at z = 1 and the UVLM's near-Nyquist modes just
    outside the unit circle stay where the feedback leaves them), times ``1 + rtol``."""
    z = np.linalg.eigvals(np.asarray(g.a))
    return max(1.0, float(np.max(np.abs(z)))) * (1.0 + rtol)


def _fields(g, lengths, intensity, darpa_width):
    return jax.vmap(lambda L: one_minus_cosine(g, intensity, L, darpa_width=darpa_width))(
        lengths)


def gla_loss(g: LinearGustModel, pid: PID, sensors: Sequence[str], actuators: Sequence[str],
             lengths, intensity, n_steps: int, *, load: str = "root_bending_moment",
             darpa_width=None, limit_rad=_LIMIT_RAD, rate_limit_rad_s=_RATE_LIMIT_RAD_S,
             stability_radius=None, gain_margin=2.0, rho_time=100.0, rho_batch=50.0,
             penalty_weight=100.0, stability_weight=1e4, params: Sequence[str] = _GAINS,
             stability_power: int = 2) -> GLALoss:
    """The :class:`GLALoss` of ``pid`` on ``g`` for the 1-cos gusts (or DARPA, ``darpa_width``
    m) of peak ``intensity`` (m/s) and ``lengths`` (B,) m, ``n_steps`` each, the load sensor
    ``load``; the open-loop peaks computed here. ``params``: the gains to be tuned (their PID
    states are kept in the stability matrix even where ``pid``'s gains are zero; ``'filter'``
    there changes nothing here: the sensor filter's states are always kept; an unknown name,
    or ``'filter'`` for a PID without a sensor filter or with one that is not a section:
    ``ValueError``). ``stability_power``: 2 the squared hinge (default), 1 the exact hinge
    (module docstring)."""
    _check_params(tuple(params), pid, "gla_loss")
    if stability_power not in (1, 2):
        raise ValueError(f"gla_loss: stability_power must be 1 (the exact hinge) or 2 (its "
                         f"square), got {stability_power!r}.")
    lengths = jnp.atleast_1d(jnp.asarray(lengths, jnp.float64))
    s, a, _ = _loop(g, pid, sensors, actuators, (), "gla_loss")
    o = tuple(int(i) for i in g.sensor_index((load,)))
    open_peak = gust_length_sweep(g, lengths, intensity, n_steps, sensors=(load,),
                                  darpa_width=darpa_width)[load]
    if stability_radius is None:
        stability_radius = _open_radius(g)
    f64 = lambda x: jnp.asarray(x, jnp.float64)  # noqa: E731
    return GLALoss(g, _fields(g, lengths, intensity, darpa_width), open_peak, f64(limit_rad),
                   f64(rate_limit_rad_s), f64(stability_radius), f64(gain_margin), f64(rho_time),
                   f64(rho_batch), f64(penalty_weight), f64(stability_weight), int(n_steps),
                   (s, a, o), _structure_for(pid, tuple(params)), int(stability_power))


class TuningResult(eqx.Module):
    """:func:`tune_gla` result.

    ``pid`` the tuned law (the best iterate that keeps the limits and the stability radius;
    the last iterate when none does: ``feasible`` False); ``history`` dict of (n_iterations +
    1,) arrays: ``loss``, ``ratio``, ``command_peak`` (rad), ``rate_peak`` (rad/s) and
    ``peak`` (n_iterations + 1, B) N m on the tuning model, and per tuned name its values: a
    gain (n_iterations + 1, n_a, n_s), ``'filter'`` (n_iterations + 1, n_s, 4) the section's
    ``zero_hz, zero_damping, pole_hz, pole_damping``; ``best`` its iterate. On the
    validation model: ``lengths`` (B,) m, ``open_peak``, ``closed_peak`` (B,) N m,
    ``reduction_percent`` (B,) per length, ``design_reduction_percent`` that of the design
    load, ``100 (1 - max_b closed / max_b open)``, ``max_command_deg``, ``max_rate_deg_s``,
    ``stability`` (:class:`~jaxsharp.control.LoopStability`); ``margin_factors`` (6,) factors on
    all the tuned gains strictly between 1 and ``gain_margin`` (geometric), at which the
    validation model's loop was checked, and ``margin_unstable`` (6,) its new unstable
    eigenvalues at each (:func:`closed_loop_stability`): the loss holds the loop at x 1 and x
    ``gain_margin`` only, and a loop can be stable at both and unstable between, so
    ``feasible`` also requires zero at every factor; ``wall_s`` the tuning
    loop's wall time (s, compile included), ``compile_s`` the first step's."""

    pid: PID
    history: dict
    best: int
    feasible: bool
    lengths: np.ndarray
    open_peak: np.ndarray
    closed_peak: np.ndarray
    reduction_percent: np.ndarray
    design_reduction_percent: float
    max_command_deg: float
    max_rate_deg_s: float
    stability: object
    margin_factors: np.ndarray
    margin_unstable: np.ndarray
    wall_s: float
    compile_s: float


def _check_params(params: tuple, pid: PID, what: str) -> None:
    bad = [p for p in params if p not in _PARAMS]
    if bad or not params or len(set(params)) != len(params):
        raise ValueError(f"{what}: params must be distinct names among {_PARAMS}, got "
                         f"{params}.")
    if "filter" in params:
        if pid.sensor_filter is None:
            raise ValueError(f"{what}: params has 'filter' but the PID has no sensor_filter; "
                             "give it the section to start from (e.g. SensorFilter.section "
                             "with equal zero and pole pairs: the identity).")
        sp = pid.sensor_filter.section_parameters()  # ValueError unless a section
        v = np.stack([np.asarray(sp[k]) for k in _SECTION])
        if not np.all(np.isfinite(v) & (v > 0)):
            raise ValueError(f"{what}: the sensor filter's section parameters must be finite "
                             f"and > 0 to be tuned in logs, got {v.T.tolist()} (zero_hz, "
                             "zero_damping, pole_hz, pole_damping per channel).")


def _filter_theta(f: SensorFilter):
    """(n, 4): logs of the section's zero and pole frequencies (Hz) and dampings."""
    sp = f.section_parameters()
    return jnp.log(jnp.stack([sp[k] for k in _SECTION], 1))


def _with(pid: PID, params, values):
    """``pid`` with the gains of ``params`` replaced by ``values``, and its sensor filter, for
    ``'filter'``, by the section of the (n_s, 4) logs given (:func:`_filter_theta`; its DC gain
    and prewarp kept)."""
    gains = [(n, v) for n, v in zip(params, values, strict=True) if n != "filter"]
    if gains:
        pid = eqx.tree_at(lambda p: tuple(getattr(p, n) for n, _ in gains), pid,
                          tuple(v for _, v in gains))
    if "filter" in params:
        f0 = pid.sensor_filter
        sp = f0.section_parameters()
        e = jnp.exp(values[params.index("filter")])
        f = SensorFilter.section(e[:, 0], e[:, 1], e[:, 2], e[:, 3], dc_gain=sp["dc_gain"],
                                 prewarp_rad_s=sp["prewarp_rad_s"], n=f0.n_channels)
        pid = eqx.tree_at(lambda p: p.sensor_filter, pid, f)
    return pid


def tune_gla(g: LinearGustModel, pid0: PID, sensors: Sequence[str], actuators: Sequence[str],
             lengths, intensity, n_steps: int, *, darpa_width=None,
             limit_rad=_LIMIT_RAD, rate_limit_rad_s=_RATE_LIMIT_RAD_S,
             stability_radius=None, gain_margin=2.0, optimizer=None, n_iterations: int = 60,
             params: Sequence[str] = _GAINS, load: str = "root_bending_moment",
             validate: LinearGustModel | None = None, margin_tol: float = 1e-3,
             scale: dict | None = None, **loss_kwargs) -> TuningResult:
    """Tune the gains ``params`` of ``pid0`` (its other leaves and limits kept) on the linear
    gust model ``g`` (module docstring): ``n_iterations`` steps of ``optimizer`` (default
    ``optax.adam(0.05)`` on the scaled gains) on :func:`gla_loss` over the gust ``lengths``
    (m) of peak ``intensity`` (m/s), ``n_steps`` each. ``validate``: the model on which the
    tuned law's figures are reported (default ``g``; e.g. the full model when ``g`` is a
    balanced truncation). ``scale``: the gains' units for the optimizer, a dict of arrays
    broadcastable to (n_a, n_s) per gain name replacing the defaults (e.g. the critical gain
    per sensor for a MIMO law whose sensors have different units). Other keywords go to
    :func:`gla_loss`.

    ``params`` may also hold ``'filter'``: ``pid0``'s sensor filter, one second-order section
    per sensor (:meth:`SensorFilter.section`, e.g. the identity as equal zero and pole pairs),
    is tuned with the gains, its design variables the logs of its zero and pole frequencies (Hz)
    and dampings, (n_s, 4) divided by ``scale['filter']`` (default 1: a step of 0.05 moves a
    frequency or a damping by 5 %), its DC gain and prewarp kept; the filter's poles stay
    in the left half-plane (positive dampings), the margin loop scales the gains only (the
    filter is part of the plant the margin is taken on); its values per iterate are in
    ``history['filter']`` (:class:`TuningResult`). The filter's margin in the reported
    figures is that of the validation model: on a ROM, whose open spectral radius differs from
    the full model's, hold a slightly larger ``gain_margin`` than the one to be reported."""
    params = tuple(params)
    _check_params(params, pid0, "tune_gla")
    if _concrete(pid0.Kp) is None:
        raise ValueError("tune_gla: pid0 must have concrete gains (call it outside jit).")
    unknown = set(scale or {}) - set(_PARAMS)
    if unknown:
        raise ValueError(f"tune_gla: scale keys must be among {_PARAMS}, got {sorted(unknown)}.")
    optimizer = optax.adam(0.05) if optimizer is None else optimizer
    loss = gla_loss(g, pid0, sensors, actuators, lengths, intensity, n_steps, load=load,
                    darpa_width=darpa_width, limit_rad=limit_rad,
                    rate_limit_rad_s=rate_limit_rad_s, stability_radius=stability_radius,
                    gain_margin=gain_margin, params=params, **loss_kwargs)
    lengths = np.atleast_1d(np.asarray(lengths, float))
    k_p = float(limit_rad) / float(jnp.max(loss.open_peak))
    tau = float(np.mean(lengths)) / float(g.u_inf)
    scale = {"Kp": k_p, "Ki": k_p / tau, "Kd": k_p * tau, "filter": 1.0} | {
        k: jnp.asarray(v, jnp.float64) for k, v in (scale or {}).items()}

    def value_of(name):
        return _filter_theta(pid0.sensor_filter) if name == "filter" else getattr(pid0, name)

    theta0 = tuple(value_of(n) / scale[n] for n in params)

    def law(theta):
        return _with(pid0, params, [t * scale[n] for t, n in zip(theta, params, strict=True)])

    def objective(theta, loss):
        return loss(law(theta))

    @eqx.filter_jit
    def step(theta, opt_state, loss):
        (value, aux), grad = jax.value_and_grad(objective, has_aux=True)(theta, loss)
        updates, opt_state = optimizer.update(grad, opt_state, theta)
        return optax.apply_updates(theta, updates), opt_state, value, aux

    theta, opt_state = theta0, optimizer.init(theta0)
    keys = ("ratio", "command_peak", "rate_peak", "peak", "stability", "radius",
            "margin_radius")
    thetas, hist = [], {k: [] for k in ("loss",) + keys}
    t_start = time.perf_counter()
    compile_s = 0.0
    for it in range(n_iterations + 1):
        new_theta, new_state, value, aux = step(theta, opt_state, loss)
        if it == 0:
            jax.block_until_ready(value)
            compile_s = time.perf_counter() - t_start
        thetas.append(theta)
        hist["loss"].append(value)
        for k in keys:
            hist[k].append(aux[k])
        theta, opt_state = new_theta, new_state
    hist = {k: np.asarray(jnp.stack(v)) for k, v in hist.items()}
    wall_s = time.perf_counter() - t_start
    for i, n in enumerate(params):
        v = np.stack([np.asarray(t[i]) for t in thetas]) * np.asarray(scale[n])
        hist[n] = np.exp(v) if n == "filter" else v
    r = float(loss.stability_radius)
    ok = ((hist["command_peak"] <= float(limit_rad))
          & (hist["rate_peak"] <= float(rate_limit_rad_s)) & (hist["radius"] <= r)
          & (hist["margin_radius"] <= r * (1.0 + margin_tol)))
    worst = np.max(hist["peak"] / np.asarray(loss.open_peak)[None], axis=1)
    feasible = bool(np.any(ok))
    best = int(np.argmin(np.where(ok, worst, np.inf))) if feasible else n_iterations
    return _report(validate if validate is not None else g, law(thetas[best]), sensors,
                   actuators, lengths, intensity, n_steps, darpa_width, load, hist, best,
                   feasible, wall_s, compile_s, float(gain_margin))


# factors on the tuned gains strictly between 1 and gain_margin (geometric) at which the
# reported law's loop is checked; the loss itself holds the loop at x 1 and x gain_margin
_N_MARGIN_FACTORS = 6


def _margin_scan(g, pid, sensors, actuators, gain_margin):
    factors = np.geomspace(1.0, max(gain_margin, 1.0), _N_MARGIN_FACTORS + 2)[1:-1]
    unstable = np.array([closed_loop_stability(g, _scaled_gains(pid, k), sensors,
                                               actuators).new_unstable for k in factors])
    return factors, unstable


def _report(g, pid, sensors, actuators, lengths, intensity, n_steps, darpa_width, load, hist,
            best, feasible, wall_s, compile_s, gain_margin) -> TuningResult:
    open_peak = np.asarray(gust_length_sweep(g, jnp.asarray(lengths), intensity, n_steps,
                                             sensors=(load,), darpa_width=darpa_width)[load])
    fields = _fields(g, jnp.asarray(lengths), intensity, darpa_width)
    cl = closed_loop_sweep(g, pid, sensors, actuators, fields, n_steps, outputs=(load,))
    closed = np.asarray(cl[load])
    red = 100.0 * (1.0 - closed / open_peak)
    factors, unstable = _margin_scan(g, pid, _names(sensors), _names(actuators), gain_margin)
    feasible = bool(feasible and not np.any(unstable))
    return TuningResult(pid, hist, best, feasible, lengths, open_peak, closed, red,
                        float(100.0 * (1.0 - closed.max() / open_peak.max())),
                        float(np.rad2deg(np.max(np.asarray(cl.command_peak)))),
                        float(np.rad2deg(np.max(np.asarray(cl.rate_peak)))),
                        closed_loop_stability(g, pid, _names(sensors), _names(actuators)),
                        factors, unstable, wall_s, compile_s)
