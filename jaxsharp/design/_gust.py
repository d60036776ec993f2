"""The peak gust root bending moment as a design constraint, open loop or closed by a
gust-load-alleviation law whose gains are design variables too (issue 13's joint design).

The gust: 1-cos gusts of peak ``intensity`` (m/s, default 0.01 U) and a few ``lengths`` (m) on
the linear gust model (:func:`jaxsharp.encounter.linear_gust_model`) of the aircraft trimmed
with the wing of the design. The measures, KS aggregates (:func:`jaxsharp.control.ks`) over time,
both signs and the lengths, of quantities normalised to O(1)::

    gust     = KS |dRBM_b(t)| / bound                       (N m / N m)
    command  = KS |u_b(t)| / u_lim                          (joint design: the aileron)
    loop     = KS_i Re s_i / |sigma|                        (joint design: closed-loop eigenvalues)

``s_i = log(z_i) / dt`` of the closed-loop transition matrix
(:func:`jaxsharp.control.closed_loop_matrix`), among the resolved (``|Im s| <=`` half the
Nyquist frequency) and non-neutral (``|s| >= 1e-3`` 1/s: heading and altitude stay at
``z = 1``) eigenvalues; the loop constraint asks them left of the line ``Re s = sigma``.

Derivatives with respect to the design (:meth:`GustLoads.tangents`): the linear model
``G(p, op(p))`` depends on the design ``p`` through the structure and through the trimmed
operating point ``op`` (state, alpha, elevator, thrust), whose tangent ``op'(p)`` is exact (the
trim's implicit function theorem, ``jax.jacfwd``). ``dG/dp e_i`` is the derivative of the
linearization along the line ``(p + h e_i, op + h op' e_i)``, by a Richardson extrapolation of
two central differences (steps ``fd_step`` and ``fd_step / 2``: ``(4 D(h/2) - D(h)) / 3``,
truncation O(h^4)); the measures' derivatives in ``G`` and in the gains are jax (forward mode
through the march and ``eigvals``). Not autodiff along ``op'``: that jvp differentiates the
UVLM's geometry twice, a compile that did not finish in 25 min (and ran out of memory) on the
small mesh. One central difference is not enough: off the trimmed equilibrium the
linearization is strongly nonlinear in the step (its truncation error is 1.6e-2 of the gust
row's derivative at h = 1e-2, 4e-3 at 5e-3, the h^2 law), while the linear model's round-off
(~1e-8 of the constraints) rules out small steps; the extrapolation at h = 1e-2 agrees with
the chain's converged fourth-order differences (re-trim, re-linearize, march) to 5e-6, their
own scatter (tests/test_design.py has the step study). The earlier split, the held-trim jvp
of the linearization plus one central difference along ``op'``, was 10 (gust rows) to 330
(eigenvalue line) times the total in each part, and 2e-4 off at h = 1e-3.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._parametrization import apply_design

__all__ = ["GustConstraint", "GLADesign", "GustLoads", "gust_measures", "split_model"]

_SENSOR = "root_bending_moment"


@dataclasses.dataclass(frozen=True)
class GustConstraint:
    """The gust constraint of :func:`~jaxsharp.design.optimize`: peak root bending moment
    deviation at most ``bound_n_m`` (N m) in the 1-cos gusts of ``lengths`` (m) and peak
    ``intensity`` (m/s; None: 0.01 U), ``n_steps`` steps each (None: the longest gust's passage
    plus 3 s), on the linear model with ``m_wake`` frozen wake rows; KS parameter ``rho`` (on
    values normalised by the bound: conservative by at most ``log(n) / rho``); ``fd_step`` the
    larger step of the extrapolated central differences along the design and the trim's tangent
    (module docstring); ``steps_per_panel`` the gust model's time steps per chordwise panel
    (``dt = c / (M U steps_per_panel)``; 2 resolves the small hale's antisymmetric in-plane
    wing bending mode at 20 rad/s, which one step per panel (``dt = c / U``) puts at Re s =
    +0.11 1/s; keep the wake length with ``m_wake`` scaled alike)."""

    bound_n_m: float
    lengths: tuple = (30.0, 46.0, 70.0)
    intensity: float | None = None
    n_steps: int | None = None
    m_wake: int = 8
    rho: float = 200.0
    fd_step: float = 1e-2
    steps_per_panel: int = 1

    def __post_init__(self):
        if not (np.isfinite(self.bound_n_m) and self.bound_n_m > 0):
            raise ValueError(f"GustConstraint: bound_n_m (N m) must be finite and > 0; got "
                             f"{self.bound_n_m}.")
        lengths = np.atleast_1d(np.asarray(self.lengths, float))
        if lengths.ndim != 1 or not np.all(np.isfinite(lengths) & (lengths > 0)):
            raise ValueError(f"GustConstraint: lengths (m) must be finite and > 0; got "
                             f"{self.lengths}.")
        if self.intensity is not None and not float(self.intensity) > 0:
            raise ValueError(f"GustConstraint: intensity (m/s) must be > 0; got "
                             f"{self.intensity}.")
        if self.n_steps is not None and int(self.n_steps) < 1:
            raise ValueError(f"GustConstraint: n_steps must be >= 1; got {self.n_steps}.")
        if int(self.m_wake) < 2 or not self.rho > 0 or not self.fd_step > 0:
            raise ValueError("GustConstraint: need m_wake >= 2, rho > 0 and fd_step > 0; got "
                             f"{self.m_wake}, {self.rho}, {self.fd_step}.")
        if int(self.steps_per_panel) != self.steps_per_panel or int(self.steps_per_panel) < 1:
            raise ValueError("GustConstraint: steps_per_panel must be an int >= 1; got "
                             f"{self.steps_per_panel}.")


@dataclasses.dataclass(frozen=True)
class GLADesign:
    """The gust-load-alleviation law of the joint design: a :class:`~jaxsharp.control.PID` from
    the root bending moment deviation to ``actuator`` (e.g. ``'aileron_sym'``, the outboard
    ailerons together) with the gains ``params`` (``('Kp',)`` P, ``('Kp', 'Ki')`` PI) as design
    variables, scaled by ``limit / bound`` (rad per N m; Ki over the gust passage time);
    constraints: ``|u| <= limit_deg`` (KS over time and lengths) and every resolved,
    non-neutral closed-loop eigenvalue left of ``Re s = sigma_max`` (1/s, < 0: a stability
    margin), KS parameter ``rho_eig`` (s). The line is a requirement the structure-only design
    does not have: at zero gains it constrains the open-loop eigenvalues, so a structure-only
    optimum need not be a feasible joint start. The small hale's at a 45 N m bound on the gust
    model of one step per chordwise panel (dt = c / U) has an eigenvalue at Re s = +0.11 1/s,
    the wing's under-resolved antisymmetric in-plane bending mode; with two steps per panel
    (:class:`GustConstraint` ``steps_per_panel=2``) that mode is resolved and stable, the
    start is feasible, and the joint optimum is 36.8 % lighter than structure only
    (tests/test_design.py)."""

    actuator: str = "aileron_sym"
    params: tuple = ("Kp",)
    limit_deg: float = 10.0
    sigma_max: float = -0.002
    rho_eig: float = 5000.0

    def __post_init__(self):
        if not self.params or any(p not in ("Kp", "Ki") for p in self.params) or len(
                set(self.params)) != len(self.params):
            raise ValueError(f"GLADesign: params must be ('Kp',) or ('Kp', 'Ki'); got "
                             f"{self.params}.")
        if not 0 < self.limit_deg <= 30:
            raise ValueError(f"GLADesign: limit_deg must be in (0, 30]; got {self.limit_deg}.")
        if not self.sigma_max < 0:
            raise ValueError(f"GLADesign: sigma_max (1/s) must be < 0 (a margin); got "
                             f"{self.sigma_max}.")


def _fields(g, intensity, lengths):
    from ..encounter import one_minus_cosine

    return jax.vmap(lambda L: one_minus_cosine(g, intensity, L))(lengths)


@eqx.filter_jit
def gust_measures(g, gains, fields, n_steps: int, rho, bound, limit_rad, sigma, rho_eig,
                  actuator: str | None, params: tuple):
    """``(constraints, aux)`` of the module docstring for the linear gust model ``g``: open
    loop (``actuator`` None: ``constraints = [1 - gust]``) or closed by the PID of ``gains``
    (``len(params)``,) (``[1 - gust, 1 - command, (sigma - KS Re s) / |sigma|]``, each >= 0
    feasible). ``aux``: the exact peaks (``peak_n_m`` max
    over lengths, ``peaks_n_m`` per length, ``command_peak_rad``) and ``max_real_1_s`` the
    largest selected Re s. Differentiable in ``g`` and ``gains`` (jax)."""
    from ..control import PID, closed_loop_encounter, closed_loop_matrix, ks
    from ..encounter import linear_encounter

    g1 = g.select((_SENSOR,))
    if actuator is None:
        ys = jax.vmap(lambda f: linear_encounter(g1, f, n_steps).y[:, 0])(fields)
        us = None
    else:
        k = dict(zip(params, gains, strict=True))
        pid = PID(k.get("Kp", 0.0), k.get("Ki", 0.0))
        act = (f"controls[{actuator}]",)

        def one(f):
            r = closed_loop_encounter(g, pid, (_SENSOR,), act, f, n_steps, outputs=(_SENSOR,))
            return r.y[:, 0], r.commands[:, 0]

        ys, us = jax.vmap(one)(fields)
    gust = ks(jnp.concatenate([ys, -ys]) / bound, rho)
    aux = {"peak_n_m": jnp.max(jnp.abs(ys)), "peaks_n_m": jnp.max(jnp.abs(ys), axis=1),
           "gust_ks_n_m": gust * bound}
    if actuator is None:
        return jnp.stack([1.0 - gust]), aux
    command = ks(jnp.concatenate([us, -us]) / limit_rad, rho)
    structure = (("Ki" in params,), (False,), (False,))
    z = jnp.linalg.eigvals(closed_loop_matrix(g, pid, (_SENSOR,), act, structure=structure))
    mag2 = jnp.maximum(jnp.real(z) ** 2 + jnp.imag(z) ** 2, 1e-300)
    re_s = 0.5 * jnp.log(mag2) / g.dt
    im_s = jnp.abs(jnp.arctan2(jnp.imag(z), jnp.real(z))) / g.dt
    s_abs = jnp.sqrt(re_s ** 2 + im_s ** 2)
    keep = jax.lax.stop_gradient((im_s <= 0.5 * jnp.pi / g.dt) & (s_abs >= 1e-3))
    sel = jnp.where(keep, re_s, -jnp.inf)
    loop = ks(jnp.where(keep, re_s / jnp.abs(sigma), -1e3), rho_eig * jnp.abs(sigma))
    aux.update(command_peak_rad=jnp.max(jnp.abs(us)), max_real_1_s=jnp.max(sel),
               loop_ks_1_s=loop * jnp.abs(sigma))
    # (sigma - KS Re s) / |sigma| >= 0 with sigma < 0
    return jnp.stack([1.0 - gust, 1.0 - command, -1.0 - loop]), aux


def _inexact(tree):
    return eqx.partition(tree, eqx.is_inexact_array)


# the leaves of a LinearGustModel that depend on the design (dt, t0 and u_inf do not: a zero
# tangent of dt would meet the PID's infinite rate limit, inf x 0)
_DESIGN_LEAVES = ("a", "b_gust", "b_u", "c", "d_u", "points_g", "velocity_g", "y_op")


def split_model(g):
    """``(leaves that depend on the design, the rest)`` of a LinearGustModel
    (``eqx.combine`` joins them)."""
    spec = jax.tree_util.tree_map(lambda _: False, g)
    spec = eqx.tree_at(lambda m: tuple(getattr(m, k) for k in _DESIGN_LEAVES), spec,
                       replace=(True,) * len(_DESIGN_LEAVES))
    return eqx.partition(g, spec)


class GustLoads:
    """The linear gust model of a design and its derivative (module docstring), for one
    aircraft mesh: ``model(x)`` the :class:`~jaxsharp.encounter.LinearGustModel` of the design
    vector ``x`` (trimmed there), ``tangents(x)`` its derivative along every design variable
    (a list of the tangents of :func:`split_model`'s first part), each compiled once per
    mesh."""

    def __init__(self, aircraft, spar, design0, u_inf, spec: GustConstraint):
        from ..coupled import trim

        self.aircraft, self.spar, self.design0 = aircraft, spar, design0
        self.u_inf, self.spec = float(u_inf), spec
        self._trim = trim
        self._cache: dict = {}

    def _key(self, x):
        return np.asarray(x, float).tobytes()

    def trim(self, x):
        return self._trim(apply_design(self.aircraft, self.design0.from_vector(x), self.spar),
                          self.u_inf)

    def linear(self, x, sol):
        """The gust model of the structure of ``x`` about the operating point ``sol``."""
        from ..coupled import panel_dt
        from ..encounter import linear_gust_model

        m = apply_design(self.aircraft, self.design0.from_vector(x), self.spar)
        dt = panel_dt(m, self.u_inf) / int(self.spec.steps_per_panel)
        return linear_gust_model(m, self.u_inf, m_wake=int(self.spec.m_wake), dt=dt,
                                 trim_solution=sol)

    def model(self, x):
        x = jnp.asarray(x, jnp.float64)
        key = self._key(x)
        if key not in self._cache:
            sol = self.trim(x)
            self._cache = {key: (sol, self.linear(x, sol))}
        return self._cache[key][1]

    def tangents(self, x) -> list:
        x = jnp.asarray(x, jnp.float64)
        g = self.model(x)
        sol = self._cache[self._key(x)][0]
        dyn, static = _inexact(sol)
        # d op / dx by the trim's implicit function theorem: (n_x,) leading axis on every leaf
        d_sol = jax.jacfwd(lambda y: _inexact(self.trim(y))[0])(x)
        h = float(self.spec.fd_step)
        out = []
        for i, e in enumerate(jnp.eye(x.shape[0], dtype=jnp.float64)):
            v = jax.tree_util.tree_map(lambda d: d[..., i], d_sol)

            def at(step, e=e, v=v):
                s = eqx.combine(jax.tree_util.tree_map(lambda a, b: a + step * b, dyn, v),
                                static)
                return split_model(self.linear(x + step * e, s))[0]

            def central(step):
                gp, gm = at(step), at(-step)
                return jax.tree_util.tree_map(lambda a, b: (a - b) / (2 * step), gp, gm)

            # Richardson: (4 D(h/2) - D(h)) / 3 cancels the h^2 term (module docstring)
            out.append(jax.tree_util.tree_map(lambda a, b: (4.0 * b - a) / 3.0, central(h),
                                              central(0.5 * h)))
        del g
        return out
