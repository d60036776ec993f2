"""Newmark-beta time integration of the geometrically-exact beam, clamped or free flying.

Formulation (DESIGN.md Sections 2-3, seed Eqs. 8-11)
---------------------------------------------------
Nodal DOFs ``q: (n, 6) = [R_a (m), psi (rad)]`` relative to the body frame A; A moves with the
quasi-velocities ``nu = (v_a (m/s), w_a (rad/s))``, both expressed in A, its orientation in G is
``quat_ga`` (``C_ga = quat_to_dcm(quat_ga)``) and its origin is at ``position_g`` (m, in G).

With ``T(q, q_dot, v_a, w_a)`` (:func:`kinetic_energy`) and ``U(q)`` (:func:`strain_energy`) the
equations of motion are Lagrange's for the structure and the quasi-coordinate (Euler-Lagrange in
a moving frame) equations for the rigid body::

    d/dt(dT/dq_dot) - dT/dq + dU/dq + c_s d/dt(dU/dq) = Q_ext(q)                      (free q)
    d/dt(dT/dv_a) + w_a x dT/dv_a                  = F_a                              (free flight)
    d/dt(dT/dw_a) + w_a x dT/dw_a + v_a x dT/dv_a  = M_a

``d/dt`` of the momenta is a jvp of ``grad T`` along ``(q_dot, q_ddot, nu_dot)``; ``F_a, M_a``
(N, N m, in A, moments about the origin of A) are the resultants of all external loads, gravity
on every mass included, obtained from the generalised forces ``Q_ext`` of :func:`external_forces`
by a virtual rigid motion of the whole structure. ``c_s`` (s) is an optional Kelvin-Voigt
(stiffness-proportional) structural damping. Gravity: ``loads.gravity_a`` plus, when
``gravity_g`` is given, ``C_ga^T gravity_g`` evaluated at the current orientation.

Free flight: the reference node (``Newmark.reference_node``, node 0 by default) is clamped to A
(its ``q`` stays at the reference), every other node is free, and ``nu`` carries the rigid-body
motion. Clamped structures (``free_flying=False``) keep ``nu`` at its initial value (zero, or a
prescribed constant body motion) and skip the rigid-body equations.

Time discretisation (Newmark-beta, seed Eqs. 8-10): with ``gamma = 1/2 + alpha`` and
``beta = (1 + alpha)^2 / 4`` (``alpha = 0``: average acceleration, no numerical damping)::

    q+     = q + dt q_dot + dt^2 ((1/2 - beta) q_ddot + beta q_ddot+)
    q_dot+ = q_dot + dt ((1 - gamma) q_ddot + gamma q_ddot+)
    nu+    = nu + dt ((1 - gamma) nu_dot + gamma nu_dot+)
    quat_ga+    = quat_ga (x) exp(dt (w_a + w_a+) / 2)
    position_g+ = position_g + dt/2 (C_ga v_a + C_ga+ v_a+)

and the equations of motion at ``t + dt``. The unknown accelerations ``(q_ddot+, nu_dot+)`` are
found by Newton's method in a ``lax.while_loop``. Its Jacobian is exact and comes from jax: a
compressed (graph-coloured) set of jvps of the step residual gives the structural block, which is
as sparse as the element connectivity (nodes of one colour share no element row), plus 6 jvps for
the rigid-body columns and 6 vjps for the rigid-body rows; then one dense LU. Derivatives of the
step with respect to anything (state, loads, model, dt) come from the implicit function theorem
(``eqx.filter_custom_jvp`` + ``lax.custom_linear_solve``), so forward and reverse mode are exact
and never differentiate the Newton iterations. After each step nodal CRVs with ``|psi| > pi`` are
rescaled (with their rates, so angular velocities and accelerations are unchanged).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .. import results
from .._jit import jit_entry
from ..rigid import position_g_step, quat_ga_step
from ..rotation import crv_rescale, quat_to_dcm
from ._energy import (
    kinetic_energy,
    potential_energy_gravity,
    strain_energy,
    tangent_stiffness,
)
from ._eom import eom_jacobian, eom_residual, node_resultant
from ._model import BeamLoads, BeamModel, reference_state

__all__ = [
    "Newmark",
    "DynamicState",
    "NewtonStats",
    "DynamicsSolution",
    "initial_state",
    "newmark_step",
    "newmark_solve",
    "newmark_residual",
    "newmark_tangent",
    "equations_of_motion",
    "rigid_resultants",
    "damping_matrix",
    "tangent_matrices",
    "simulate",
    "total_energy",
    "momentum_g",
    "rescale_rotations",
]

RESULT_SUCCESS = results.SUCCESS
"""``NewtonStats.result`` of a Newmark step: converged (alias of
:data:`jaxsharp.results.SUCCESS`)."""
RESULT_MAX_STEPS = results.MAX_STEPS_REACHED
"""``NewtonStats.result``: the step's Newton loop reached ``max_newton_steps``."""
RESULT_NONFINITE = results.NONFINITE
"""``NewtonStats.result``: the Newton iterates became non-finite."""
_FLOOR = 1e3  # accepted round-off floor of the Newton update, in units of the tolerance


# ------------------------------------------------------------------------------------------------
# Settings and state
# ------------------------------------------------------------------------------------------------


class Newmark(eqx.Module):
    """Newmark-beta integrator settings and formulation switches.

    - ``numerical_damping`` alpha (dimensionless, >= 0): ``gamma = 1/2 + alpha``,
      ``beta = (1 + alpha)^2 / 4``; 0 = average acceleration (no numerical dissipation).
    - ``stiffness_damping`` c_s (s, >= 0) or None (the default): Kelvin-Voigt structural
      damping, damping forces ``c_s d/dt(dU/dq) = c_s K(q) q_dot`` (stiffness-proportional,
      Rayleigh-like; modal damping ratio ``c_s omega / 2``). None leaves the term out of the
      compiled step altogether (its exact Newton matrix is a third derivative of the strain
      energy: about a third of the element kernel's compile time); a number, 0.0 included, is a
      traced leaf, so a sweep over c_s compiles once.
    Static: ``free_flying`` (rigid-body equations on), ``reference_node`` (clamped to A in free
    flight), ``max_newton_steps``, ``tolerance`` (Newton stops when the update of every
    displacement ``beta dt^2 |d q_ddot|`` is below ``tolerance`` times the structure's size for
    translations and ``tolerance`` rad for rotations; likewise for the rigid body), ``throw``
    (raise on non-convergence; otherwise only the result code reports it), ``full_newton``
    (Jacobian at every iteration; ``False``: once per step, modified Newton).
    """

    numerical_damping: Float[Array, ""]
    stiffness_damping: Float[Array, ""] | None
    free_flying: bool = eqx.field(static=True)
    reference_node: int = eqx.field(static=True)
    max_newton_steps: int = eqx.field(static=True)
    tolerance: float = eqx.field(static=True)
    throw: bool = eqx.field(static=True)
    full_newton: bool = eqx.field(static=True)

    def __init__(self, numerical_damping: ArrayLike = 0.0,
                 stiffness_damping: ArrayLike | None = None, *,
                 free_flying: bool = False, reference_node: int = 0, max_newton_steps: int = 20,
                 tolerance: float = 1e-9, throw: bool = True, full_newton: bool = True):
        self.numerical_damping = jnp.asarray(numerical_damping, jnp.float64)
        self.stiffness_damping = (None if stiffness_damping is None
                                  else jnp.asarray(stiffness_damping, jnp.float64))
        self.free_flying = bool(free_flying)
        self.reference_node = int(reference_node)
        self.max_newton_steps = int(max_newton_steps)
        self.tolerance = float(tolerance)
        self.throw = bool(throw)
        self.full_newton = bool(full_newton)

    def __check_init__(self):
        for name in ("numerical_damping", "stiffness_damping"):
            x = getattr(self, name)
            if x is None:
                continue
            if x.shape != ():
                raise ValueError(f"Newmark.{name} must be a scalar, got shape {x.shape}.")
            if not isinstance(x, jax.core.Tracer) and not float(x) >= 0.0:
                unit = "dimensionless" if name == "numerical_damping" else "s"
                raise ValueError(f"Newmark.{name} ({unit}) must be >= 0, got {float(x)}.")
        if self.max_newton_steps < 1:
            raise ValueError(f"Newmark.max_newton_steps must be >= 1, got "
                             f"{self.max_newton_steps}.")
        if not self.tolerance > 0:
            raise ValueError(f"Newmark.tolerance must be > 0, got {self.tolerance}.")

    @property
    def gamma(self):
        return 0.5 + self.numerical_damping

    @property
    def beta(self):
        return 0.25 * (1.0 + self.numerical_damping) ** 2


class DynamicState(eqx.Module):
    """State of the (free-flying) beam at one time.

    ``q, q_dot, q_ddot`` (n, 6): nodal ``[R_a, psi]`` (m, rad) and rates (per s, per s^2),
    relative to A. ``v_a, w_a`` (3,): velocity (m/s) and angular velocity (rad/s) of A, in A;
    ``v_a_dot, w_a_dot`` (3,) their rates (the derivatives of the A components). ``quat_ga``
    (4,): orientation of A in G; ``position_g`` (3,): origin of A in G (m).
    """

    q: Float[Array, "n 6"]
    q_dot: Float[Array, "n 6"]
    q_ddot: Float[Array, "n 6"]
    v_a: Float[Array, "3"]
    w_a: Float[Array, "3"]
    v_a_dot: Float[Array, "3"]
    w_a_dot: Float[Array, "3"]
    quat_ga: Float[Array, "4"]
    position_g: Float[Array, "3"]

    @property
    def nu(self):
        return jnp.concatenate([self.v_a, self.w_a])

    @property
    def nu_dot(self):
        return jnp.concatenate([self.v_a_dot, self.w_a_dot])


class NewtonStats(eqx.Module):
    """Diagnostics of one implicit step: ``result`` (0 converged, 1 max steps, 2 non-finite),
    ``steps`` (Newton iterations), ``error`` (last scaled update, dimensionless)."""

    result: Int[Array, ""]
    steps: Int[Array, ""]
    error: Float[Array, ""]


class DynamicsSolution(eqx.Module):
    """Time histories from :func:`simulate`: ``ts`` (n_steps + 1,) s, ``states`` (a
    :class:`DynamicState` with a leading time axis n_steps + 1, the initial state first), and the
    Newton diagnostics ``stats`` with a leading axis n_steps."""

    ts: Float[Array, " t"]
    states: DynamicState
    stats: NewtonStats


# ------------------------------------------------------------------------------------------------
# Static layout: free DOFs and the colouring of the structural Jacobian
# ------------------------------------------------------------------------------------------------


class _Layout:
    """Free DOFs of a Newmark problem (numpy, computed at trace time): the unknowns are the
    accelerations of the free nodes (node order) and, in free flight, the rigid-body ``nu_dot``.
    ``dofs`` indexes them in the full ordering of ``_eom`` (6 per node, then 6 rigid-body)."""

    def __init__(self, n_nodes, fixed_nodes, n_rigid):
        fixed = np.zeros(n_nodes, bool)
        fixed[list(fixed_nodes)] = True
        self.n_nodes = n_nodes
        self.fixed_nodes = tuple(sorted(fixed_nodes))
        self.free_nodes = np.nonzero(~fixed)[0]
        self.node_mask = ~fixed
        self.n_struct = 6 * len(self.free_nodes)
        self.n_rigid = n_rigid
        self.n = self.n_struct + n_rigid
        struct = (6 * self.free_nodes[:, None] + np.arange(6)).reshape(-1)
        self.dofs = np.concatenate([struct, 6 * n_nodes + np.arange(n_rigid)]).astype(int)


@functools.lru_cache(maxsize=64)
def _layout_cached(n_nodes, fixed_nodes, n_rigid):
    return _Layout(n_nodes, fixed_nodes, n_rigid)


def _layout(model: BeamModel, settings: Newmark) -> _Layout:
    fixed = set(model.clamped_nodes)
    if settings.free_flying:
        ref = settings.reference_node
        if not 0 <= ref < model.n_nodes:
            raise ValueError(f"Newmark.reference_node = {ref} is out of range [0, "
                             f"{model.n_nodes}) for this model.")
        others = fixed - {ref}
        if others:
            raise ValueError("A free-flying structure may clamp only its reference node "
                             f"(Newmark.reference_node = {ref}) to A, but BeamModel.clamped_nodes"
                             f" = {model.clamped_nodes}; build the model with clamped_nodes=() "
                             f"or ({ref},).")
        fixed = {ref}
    if not fixed:
        raise ValueError("BeamModel.clamped_nodes is empty: a clamped-structure simulation needs "
                         "at least one clamped node (or use Newmark(free_flying=True)).")
    return _layout_cached(model.n_nodes, tuple(sorted(fixed)), 6 if settings.free_flying else 0)


def _to_full(layout: _Layout, x_struct, like):
    """(n, 6) array with the free-node values from ``x_struct`` (6 n_free,), ``like`` elsewhere."""
    return like.at[layout.free_nodes].set(x_struct.reshape(-1, 6))


def _to_struct(layout: _Layout, full):
    return full[layout.free_nodes].reshape(-1)


def _length_scale(model: BeamModel) -> Float[Array, ""]:
    x = model.node_positions_a
    return jax.lax.stop_gradient(jnp.maximum(jnp.max(jnp.abs(x - x[0])), 1.0))


# ------------------------------------------------------------------------------------------------
# Equations of motion
# ------------------------------------------------------------------------------------------------


def rigid_resultants(model: BeamModel, q: Float[Array, "n 6"],
                     generalized_forces: Float[Array, "n 6"]) -> Float[Array, "6"]:
    """Resultant force (N) and moment about the origin of A (N m), both in A, of nodal
    generalised forces ``Q`` (n, 6) conjugate to ``q`` (as from :func:`external_forces`).

    Virtual work of a virtual rigid motion (translation ``dr_a``, rotation ``dtheta_a``) of the
    whole structure: ``dR = dr + dtheta x R``, ``dpsi = T(psi)^-1 C(psi)^T dtheta``, so
    ``F = sum Q_R`` and ``M = sum (R x Q_R + C T^-T Q_psi)``.
    """
    del model
    return jnp.sum(jax.vmap(node_resultant)(q, generalized_forces), axis=0)


def equations_of_motion(model: BeamModel, q, q_dot, q_ddot, nu, nu_dot, loads: BeamLoads,
                        settings: Newmark, quat_ga=None, gravity_g=None):
    """Residuals of the equations of motion at one instant (see the module docstring).

    ``q, q_dot, q_ddot`` (n, 6); ``nu = (v_a, w_a)`` and ``nu_dot`` (6,) in A; gravity
    ``loads.gravity_a`` plus ``C_ga(quat_ga)^T gravity_g`` when ``gravity_g`` (3,) m/s^2 is given.
    Returns ``(r_q (n, 6), r_nu (6,))``: generalised forces conjugate to ``q`` (N, and N m per
    unit CRV) on every node (rows of clamped nodes included: there they are the reactions'
    opposite), and the rigid-body residuals ``(force (N), moment (N m))`` in A.
    """
    g_a = _gravity_a(loads, quat_ga, gravity_g)
    return eom_residual(model, loads, q, q_dot, q_ddot, nu, nu_dot, g_a,
                        settings.stiffness_damping)


def _gravity_a(loads: BeamLoads, quat_ga, gravity_g):
    """Gravity in A (m/s^2): ``loads.gravity_a`` plus ``C_ga^T gravity_g`` when given."""
    if gravity_g is None:
        return loads.gravity_a
    return loads.gravity_a + quat_to_dcm(quat_ga).T @ gravity_g


# ------------------------------------------------------------------------------------------------
# Newmark update and the step residual in the unknown accelerations
# ------------------------------------------------------------------------------------------------


def _advance(layout: _Layout, state: DynamicState, q_ddot_next, nu_dot_next, dt, settings):
    """Newmark relations: the state at t + dt from its accelerations (free nodes only move)."""
    beta, gamma = settings.beta, settings.gamma
    mask = jnp.asarray(layout.node_mask)[:, None]
    q_ddot_next = jnp.where(mask, q_ddot_next, 0.0)
    q = state.q + dt * state.q_dot + dt**2 * ((0.5 - beta) * state.q_ddot + beta * q_ddot_next)
    q_dot = state.q_dot + dt * ((1 - gamma) * state.q_ddot + gamma * q_ddot_next)
    q = jnp.where(mask, q, state.q)
    q_dot = jnp.where(mask, q_dot, state.q_dot)
    nu = state.nu + dt * ((1 - gamma) * state.nu_dot + gamma * nu_dot_next)
    quat = quat_ga_step(state.quat_ga, state.w_a, nu[3:], dt)
    pos = position_g_step(state.position_g, state.quat_ga, quat, state.v_a, nu[:3], dt)
    return DynamicState(q, q_dot, q_ddot_next, nu[:3], nu[3:], nu_dot_next[:3], nu_dot_next[3:],
                        quat, pos)


def _split_unknowns(layout: _Layout, state: DynamicState, x):
    q_ddot = _to_full(layout, x[:layout.n_struct], jnp.zeros_like(state.q))
    if layout.n_rigid:
        nu_dot = x[layout.n_struct:]
    else:
        nu_dot = jnp.zeros(6, x.dtype)
    return q_ddot, nu_dot


def _unknowns(layout: _Layout, state: DynamicState):
    parts = [_to_struct(layout, state.q_ddot)]
    if layout.n_rigid:
        parts.append(state.nu_dot)
    return jnp.concatenate(parts)


def _step_residual(x, model, state, loads, dt, settings, gravity_g):
    """Residual (layout.n,) of the equations of motion at t + dt for unknown accelerations x."""
    layout = _layout(model, settings)
    q_ddot, nu_dot = _split_unknowns(layout, state, x)
    nxt = _advance(layout, state, q_ddot, nu_dot, dt, settings)
    r_q, r_nu = equations_of_motion(model, nxt.q, nxt.q_dot, nxt.q_ddot, nxt.nu, nxt.nu_dot,
                                    loads, settings, nxt.quat_ga, gravity_g)
    parts = [_to_struct(layout, r_q)]
    if layout.n_rigid:
        parts.append(r_nu)
    return jnp.concatenate(parts)


def _step_jacobian(x, model, state, loads, dt, settings, gravity_g, mass_only=False,
                   matrix_only=False):
    """``(residual, d residual / dx)`` (layout.n,), (layout.n, layout.n) of the step in the
    unknown accelerations ``x``: the Newmark effective matrix ``M + gamma dt C + beta dt^2 K``
    with the rigid-body coupling (and, in free flight with ``gravity_g``, the change of gravity
    in A with the attitude), assembled element by element (``_eom.eom_jacobian``).
    ``mass_only``: the matrix of ``dt = 0`` (the mass matrix, with ``q``, ``q_dot`` and ``nu``
    not differentiated), for the consistent accelerations. ``matrix_only``: the matrix alone
    (the residual is not traced)."""
    layout = _layout(model, settings)
    q_ddot, nu_dot = _split_unknowns(layout, state, x)
    nxt = _advance(layout, state, q_ddot, nu_dot, dt, settings)
    g_a = _gravity_a(loads, nxt.quat_ga, gravity_g)
    dg = None
    if gravity_g is not None and layout.n_rigid and not mass_only:
        def g_of(nud):
            return _gravity_a(loads, _advance(layout, state, q_ddot, nud, dt, settings).quat_ga,
                              gravity_g)
        dg = jax.jacfwd(g_of)(nu_dot)
    c = settings.gamma * dt
    coefficients = (0.0, 0.0, 1.0, 0.0, 1.0) if mass_only else (settings.beta * dt**2, c, 1.0, c,
                                                                    1.0)
    jac = eom_jacobian(model, loads, nxt.q, nxt.q_dot, nxt.q_ddot, nxt.nu, nxt.nu_dot, g_a,
                       settings.stiffness_damping, coefficients, dg)
    jac = jac[np.ix_(layout.dofs, layout.dofs)]
    if matrix_only:
        return jac
    r_q, r_nu = eom_residual(model, loads, nxt.q, nxt.q_dot, nxt.q_ddot, nxt.nu, nxt.nu_dot, g_a,
                             settings.stiffness_damping)
    res = jnp.concatenate([_to_struct(layout, r_q)] + ([r_nu] if layout.n_rigid else []))
    return res, jac


def _update_scale(model, layout: _Layout, dt, settings):
    """Per-unknown factor turning an acceleration update into a dimensionless displacement
    update (``beta dt^2 / length`` for translations, ``beta dt^2 / 1 rad`` for rotations)."""
    length = _length_scale(model)
    per_node = jnp.concatenate([jnp.full(3, 1.0 / length), jnp.ones(3)])
    s = [jnp.tile(per_node, len(layout.free_nodes))]
    if layout.n_rigid:
        s.append(per_node)
    return settings.beta * dt**2 * jnp.concatenate(s)


def _newton(model, state, loads, dt, settings, gravity_g):
    layout = _layout(model, settings)
    fn = lambda x: _step_residual(x, model, state, loads, dt, settings, gravity_g)  # noqa: E731
    scale = _update_scale(model, layout, dt, settings)
    x0 = _unknowns(layout, state)
    tol = settings.tolerance

    def update(x, lu_piv, r):
        dx = -jsl.lu_solve(lu_piv, r)
        err = jnp.max(jnp.abs(dx * scale))
        return x + dx, err

    # Convergence: the scaled update is below ``tol``, or it has stopped contracting (less
    # than halving) below ``_FLOOR * tol``: the round-off floor of stiff structures (axial
    # stiffness 1e7-1e9 N makes the step matrix ill-conditioned), where more iterations only
    # move x by noise.
    def done(err, err_prev):
        return (err <= tol) | ((err > 0.5 * err_prev) & (err <= _FLOOR * tol))

    def cond(carry):
        _, k, err, err_prev, ok = carry
        return (k < settings.max_newton_steps) & ~done(err, err_prev) & ok

    if settings.full_newton:
        def body(carry):
            x, k, err_prev, _, _ = carry
            r, jac = _step_jacobian(x, model, state, loads, dt, settings, gravity_g)
            x, err = update(x, jsl.lu_factor(jac), r)
            return x, k + 1, err, err_prev, jnp.all(jnp.isfinite(x))

        inf = jnp.array(jnp.inf, x0.dtype)
        init = (x0, jnp.array(0), inf, inf, jnp.array(True))
    else:
        # modified Newton: the matrix at the predictor, factorized once; the residual is traced
        # once, in the loop (its first pass is the predictor's)
        lu_piv = jsl.lu_factor(_step_jacobian(x0, model, state, loads, dt, settings, gravity_g,
                                              matrix_only=True))

        def body(carry):
            x, k, err_prev, _, _ = carry
            x, err = update(x, lu_piv, fn(x))
            return x, k + 1, err, err_prev, jnp.all(jnp.isfinite(x))

        inf = jnp.array(jnp.inf, x0.dtype)
        init = (x0, jnp.array(0), inf, inf, jnp.array(True))
    x, k, err, err_prev, ok = jax.lax.while_loop(cond, body, init)
    result = jnp.where(~ok | ~jnp.isfinite(err), RESULT_NONFINITE,
                       jnp.where(done(err, err_prev), RESULT_SUCCESS, RESULT_MAX_STEPS))
    return x, NewtonStats(result, k, err)


@eqx.filter_custom_jvp
def _solve_accelerations(model, state, loads, dt, settings, gravity_g):
    return _newton(model, state, loads, dt, settings, gravity_g)


def _no_tangent(stats):
    """Symbolic-zero tangents for the (non-differentiable) Newton diagnostics."""
    return jax.tree_util.tree_map(lambda _: None, stats)


@_solve_accelerations.def_jvp
def _solve_accelerations_jvp(primals, tangents):
    model, state, loads, dt, settings, gravity_g = primals
    x, stats = _solve_accelerations(*primals)
    _, rhs = eqx.filter_jvp(lambda *p: _step_residual(x, *p), primals, tangents)
    if rhs is None:
        return (x, stats), (None, _no_tangent(stats))
    fn = lambda y: _step_residual(y, *primals)  # noqa: E731
    jac = _step_jacobian(x, *primals, matrix_only=True)
    lu_piv = jsl.lu_factor(jac)
    x_dot = -jax.lax.custom_linear_solve(
        lambda v: jax.jvp(fn, (x,), (v,))[1], rhs,
        solve=lambda _, b: jsl.lu_solve(lu_piv, b),
        transpose_solve=lambda _, b: jsl.lu_solve(lu_piv, b, trans=1))
    return (x, stats), (x_dot, _no_tangent(stats))


# ------------------------------------------------------------------------------------------------
# CRV rescaling
# ------------------------------------------------------------------------------------------------


def rescale_rotations(q, q_dot, q_ddot):
    """Nodal CRVs rescaled to ``|psi| <= pi`` (same rotations) with their rates mapped so that
    the angular velocity ``C T psi_dot`` and its rate are unchanged (a no-op for
    ``|psi| <= pi``). Arrays (n, 6)."""

    def one(p, pd, pdd):
        def rate(p_, pd_):
            return jax.jvp(crv_rescale, (p_,), (pd_,))

        (p1, pd1), (_, pdd1) = jax.jvp(rate, (p, pd), (pd, pdd))
        return p1, pd1, pdd1

    p, pd, pdd = jax.vmap(one)(q[:, 3:], q_dot[:, 3:], q_ddot[:, 3:])
    return (q.at[:, 3:].set(p), q_dot.at[:, 3:].set(pd), q_ddot.at[:, 3:].set(pdd))


# ------------------------------------------------------------------------------------------------
# Public step functions
# ------------------------------------------------------------------------------------------------


def _as_float(x):
    return jnp.asarray(x, jnp.float64)


def _check_state(model: BeamModel, state: DynamicState):
    n = model.n_nodes
    for name, shape in (("q", (n, 6)), ("q_dot", (n, 6)), ("q_ddot", (n, 6)), ("v_a", (3,)),
                        ("w_a", (3,)), ("v_a_dot", (3,)), ("w_a_dot", (3,)), ("quat_ga", (4,)),
                        ("position_g", (3,))):
        got = tuple(jnp.shape(getattr(state, name)))
        if got != shape:
            raise ValueError(f"DynamicState.{name} must have shape {shape} for this model "
                             f"({n} nodes), got {got}.")


def newmark_solve(model: BeamModel, state: DynamicState, loads: BeamLoads, dt: ArrayLike,
                  settings: Newmark, gravity_g: Float[Array, "3"] | None = None
                  ) -> tuple[DynamicState, NewtonStats]:
    """One implicit Newmark step ``t -> t + dt`` (s) with the loads at ``t + dt``.

    Returns the new state (CRVs rescaled to ``|psi| <= pi``) and the Newton diagnostics; never
    raises on non-convergence (see :func:`newmark_step`). Differentiable in forward and reverse
    mode with respect to every array (implicit function theorem).
    """
    _check_state(model, state)
    dt = _as_float(dt)
    gravity_g = None if gravity_g is None else _as_float(gravity_g)
    layout = _layout(model, settings)
    x, stats = _solve_accelerations(model, state, loads, dt, settings, gravity_g)
    q_ddot, nu_dot = _split_unknowns(layout, state, x)
    if not settings.free_flying:
        nu_dot = jnp.zeros(6, x.dtype)
    nxt = _advance(layout, state, q_ddot, nu_dot, dt, settings)
    q, q_dot, q_ddot = rescale_rotations(nxt.q, nxt.q_dot, nxt.q_ddot)
    return DynamicState(q, q_dot, q_ddot, nxt.v_a, nxt.w_a, nxt.v_a_dot, nxt.w_a_dot,
                        nxt.quat_ga, nxt.position_g), stats


def newmark_step(model: BeamModel, state: DynamicState, loads: BeamLoads, dt: ArrayLike,
                 settings: Newmark, gravity_g: Float[Array, "3"] | None = None) -> DynamicState:
    """:func:`newmark_solve` without the diagnostics; with ``settings.throw`` a Newton failure
    raises (``eqx.error_if``), otherwise check :func:`newmark_solve`'s result code."""
    nxt, stats = newmark_solve(model, state, loads, dt, settings, gravity_g)
    if settings.throw:
        nxt = eqx.error_if(nxt, stats.result != RESULT_SUCCESS,
                           "Newmark step: Newton did not converge (max steps or non-finite); "
                           "reduce dt, raise max_newton_steps, or use throw=False.")
    return nxt


@jit_entry
def newmark_residual(model: BeamModel, state_next: DynamicState, state: DynamicState,
                     loads: BeamLoads, dt: ArrayLike, settings: Newmark,
                     gravity_g: Float[Array, "3"] | None = None) -> DynamicState:
    """Residual ``R(x_{n+1}, x_n, u)`` of one Newmark step, shaped like a :class:`DynamicState`.

    Field by field: ``q`` and ``q_dot`` hold the Newmark displacement and velocity relations
    (clamped nodes: ``q+ - q``, ``q_dot+``), ``q_ddot`` the structural equations of motion
    (clamped nodes: ``q_ddot+``), ``v_a, w_a`` the Newmark relations of ``nu``, ``v_a_dot,
    w_a_dot`` the rigid-body equations (clamped structures: ``nu_dot+``), ``quat_ga`` and
    ``position_g`` the kinematic updates. It vanishes at the state returned by
    :func:`newmark_step` (before CRV rescaling, a no-op for ``|psi| <= pi``), so
    ``E = dR/dx_{n+1}``, ``A = -dR/dx_n``, ``B = -dR/du`` by ``jax.jacfwd``.
    """
    dt = _as_float(dt)
    gravity_g = None if gravity_g is None else _as_float(gravity_g)
    layout = _layout(model, settings)
    mask = jnp.asarray(layout.node_mask)[:, None]
    nu_dot_next = state_next.nu_dot if settings.free_flying else jnp.zeros(6)
    pred = _advance(layout, state, state_next.q_ddot, nu_dot_next, dt, settings)
    r_q, r_nu = equations_of_motion(model, state_next.q, state_next.q_dot, state_next.q_ddot,
                                    state_next.nu, state_next.nu_dot, loads, settings,
                                    state_next.quat_ga, gravity_g)
    res_q = jnp.where(mask, state_next.q - pred.q, state_next.q - state.q)
    res_qd = jnp.where(mask, state_next.q_dot - pred.q_dot, state_next.q_dot)
    res_qdd = jnp.where(mask, r_q, state_next.q_ddot)
    res_nu = state_next.nu - pred.nu
    res_nud = r_nu if settings.free_flying else state_next.nu_dot
    quat = quat_ga_step(state.quat_ga, state.w_a, state_next.w_a, dt)
    pos = position_g_step(state.position_g, state.quat_ga, state_next.quat_ga, state.v_a,
                          state_next.v_a, dt)
    return DynamicState(res_q, res_qd, res_qdd, res_nu[:3], res_nu[3:], res_nud[:3],
                        res_nud[3:], state_next.quat_ga - quat, state_next.position_g - pos)


@jit_entry
def newmark_tangent(model: BeamModel, state: DynamicState, loads: BeamLoads, dt: ArrayLike,
                    settings: Newmark, gravity_g=None, state_next: DynamicState | None = None
                    ) -> Float[Array, "m m"]:
    """Jacobian of the step's equations of motion with respect to the unknown accelerations
    (free-node ``q_ddot`` in node order, then ``(v_a_dot, w_a_dot)`` in free flight), i.e. the
    effective matrix ``M + gamma dt C + beta dt^2 K`` with the rigid-body coupling, assembled
    from compressed jvps (see the module docstring). Evaluated at the accelerations of
    ``state_next`` (default: those of ``state``)."""
    dt = _as_float(dt)
    gravity_g = None if gravity_g is None else _as_float(gravity_g)
    layout = _layout(model, settings)
    x = _unknowns(layout, state if state_next is None else state_next)
    return _step_jacobian(x, model, state, loads, dt, settings, gravity_g, matrix_only=True)


def initial_state(model: BeamModel, settings: Newmark, loads: BeamLoads | None = None, *,
                  q=None, q_dot=None, v_a=None, w_a=None, quat_ga=None, position_g=None,
                  gravity_g=None) -> DynamicState:
    """A :class:`DynamicState` with accelerations consistent with the equations of motion.

    Defaults: reference ``q``, zero rates, identity ``quat_ga``, origin ``position_g``. Clamped
    nodes (and the reference node in free flight) are put at their reference with zero rates.
    The accelerations solve the (linear in them) equations of motion exactly.
    """
    from ._model import zero_loads

    n = model.n_nodes
    ref = reference_state(model)
    q = ref if q is None else _as_float(q)
    q_dot = jnp.zeros((n, 6)) if q_dot is None else _as_float(q_dot)
    layout = _layout(model, settings)
    mask = jnp.asarray(layout.node_mask)[:, None]
    q = jnp.where(mask, q, ref)
    q_dot = jnp.where(mask, q_dot, 0.0)
    z3 = jnp.zeros(3)
    state = DynamicState(
        q, q_dot, jnp.zeros((n, 6)), z3 if v_a is None else _as_float(v_a),
        z3 if w_a is None else _as_float(w_a), z3, z3,
        jnp.array([1.0, 0, 0, 0]) if quat_ga is None else _as_float(quat_ga),
        z3 if position_g is None else _as_float(position_g))
    _check_state(model, state)
    loads = zero_loads(model) if loads is None else loads
    gravity_g = None if gravity_g is None else _as_float(gravity_g)
    return _consistent_accelerations(model, state, loads, settings, gravity_g)


@eqx.filter_jit
def _consistent_accelerations(model, state, loads, settings, gravity_g):
    # dt = 0: the step residual is the equations of motion at this instant, affine in x.
    layout = _layout(model, settings)
    x0 = jnp.zeros(layout.n)
    r, jac = _step_jacobian(x0, model, state, loads, jnp.zeros(()), settings, gravity_g,
                            mass_only=True)
    x = -jnp.linalg.solve(jac, r)
    q_ddot, nu_dot = _split_unknowns(layout, state, x)
    return DynamicState(state.q, state.q_dot, q_ddot, state.v_a, state.w_a, nu_dot[:3],
                        nu_dot[3:], state.quat_ga, state.position_g)


# ------------------------------------------------------------------------------------------------
# Linearised matrices (Eq. 9) and structural damping
# ------------------------------------------------------------------------------------------------


@jit_entry
def tangent_matrices(model: BeamModel, state: DynamicState, loads: BeamLoads, settings: Newmark,
                     gravity_g=None):
    """``(M, C, K)`` of the equations of motion linearised about ``state`` (seed Eq. 9).

    Unknown ordering as in :func:`newmark_tangent` (free-node DOFs, then ``nu`` in free
    flight). ``M = dR/d(q_ddot, nu_dot)``, ``C = dR/d(q_dot, nu)`` (gyroscopic, structural
    damping), ``K = dR/dq`` (elastic, geometric, follower loads; its rigid-body columns are zero,
    as position and orientation of A do not enter the equations except through gravity, which is
    held at the current orientation here). All from jax, assembled like the Newton Jacobian.
    """
    gravity_g = None if gravity_g is None else _as_float(gravity_g)
    layout = _layout(model, settings)
    g_a = _gravity_a(loads, state.quat_ga, gravity_g)
    s = state
    ix = np.ix_(layout.dofs, layout.dofs)

    def jac(coefficients):
        return eom_jacobian(model, loads, s.q, s.q_dot, s.q_ddot, s.nu, s.nu_dot, g_a,
                            settings.stiffness_damping, coefficients)[ix]

    return jac((0.0, 0.0, 1.0, 0.0, 1.0)), jac((0.0, 1.0, 0.0, 1.0, 0.0)), \
        jac((1.0, 0.0, 0.0, 0.0, 0.0))


def damping_matrix(model: BeamModel, q: Float[Array, "n 6"], settings: Newmark,
                   clamped_nodes=None) -> Float[Array, "f f"]:
    """Structural (Kelvin-Voigt) damping matrix ``c_s d2U/dq2`` on the free DOFs of
    ``model.clamped_nodes`` (or of ``clamped_nodes``), in N s/m etc.; element-wise from jax."""
    from ._model import zero_loads

    fixed = model.clamped_nodes if clamped_nodes is None else tuple(clamped_nodes)
    layout = _layout_cached(model.n_nodes, tuple(sorted(fixed)), 0)
    k = tangent_stiffness(model, zero_loads(model), q)[np.ix_(layout.dofs, layout.dofs)]
    if settings.stiffness_damping is None:
        return jnp.zeros_like(k)
    return settings.stiffness_damping * k


# ------------------------------------------------------------------------------------------------
# Time marching and invariants
# ------------------------------------------------------------------------------------------------


def simulate(model: BeamModel, state0: DynamicState,
             loads: BeamLoads | Callable[[Array, DynamicState], BeamLoads], dt: ArrayLike,
             n_steps: int, settings: Newmark, gravity_g=None, t0: ArrayLike = 0.0,
             checkpoint: bool = True) -> DynamicsSolution:
    """March ``n_steps`` Newmark steps of size ``dt`` (s) with ``lax.scan``.

    ``loads``: a :class:`BeamLoads` with a leading time axis ``n_steps`` (the loads at
    ``t0 + (k + 1) dt`` for step k), a :class:`BeamLoads` without it (constant), or a function
    ``loads(t_next, state)`` evaluated with the state at the start of each step (weak coupling;
    the aerodynamics supply their loads this way). Each step is wrapped in
    ``eqx.filter_checkpoint`` (``checkpoint=True``), so reverse-mode memory is one state per step.
    With ``settings.throw`` a failed step raises; the stacked ``stats`` report every step.
    """
    n_steps = int(n_steps)
    dt = _as_float(dt)
    t0 = _as_float(t0)
    gravity_g = None if gravity_g is None else _as_float(gravity_g)
    _check_state(model, state0)
    if callable(loads) and not isinstance(loads, BeamLoads):
        loads_fn, xs = loads, None
    else:
        time_axis = loads.dead_a.ndim == 3
        if time_axis and loads.dead_a.shape[0] != n_steps:
            raise ValueError(f"simulate: loads with a time axis must have n_steps = {n_steps} "
                             f"entries, got {loads.dead_a.shape[0]}.")
        xs = loads if time_axis else None
        loads_fn = None if time_axis else (lambda t, s: loads)

    def step(state, k, loads_k):
        t_next = t0 + (k + 1) * dt
        lk = loads_fn(t_next, state) if loads_fn is not None else loads_k
        nxt, stats = newmark_solve(model, state, lk, dt, settings, gravity_g)
        return nxt, stats

    if checkpoint:
        step = eqx.filter_checkpoint(step)

    def body(state, inp):
        k, loads_k = inp
        nxt, stats = step(state, k, loads_k)
        if settings.throw:
            nxt = eqx.error_if(nxt, stats.result != RESULT_SUCCESS,
                               "simulate: Newton did not converge in a Newmark step; reduce dt, "
                               "raise max_newton_steps, or use throw=False.")
        return nxt, (nxt, stats)

    _, (states, stats) = jax.lax.scan(body, state0, (jnp.arange(n_steps), xs), length=n_steps)
    states = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), state0, states)
    ts = t0 + dt * jnp.arange(n_steps + 1)
    return DynamicsSolution(ts, states, stats)


@jit_entry
def total_energy(model: BeamModel, state: DynamicState, gravity_g=None) -> Float[Array, ""]:
    """Kinetic plus strain energy (J); with ``gravity_g`` (3,) m/s^2 also the gravitational
    potential ``-g_g . sum m x_g`` of all masses (positions in G), zero at the origin of G."""
    t = kinetic_energy(model, state.q, state.q_dot, state.v_a, state.w_a)
    u = strain_energy(model, state.q)
    if gravity_g is None:
        return t + u
    g_g = _as_float(gravity_g)
    c_ga = quat_to_dcm(state.quat_ga)
    # total mass from T of a unit translation; -g_a . sum m r_a from the beam's own potential
    z = jnp.zeros_like(state.q)
    m_total = 2.0 * kinetic_energy(model, state.q, z, jnp.array([1.0, 0.0, 0.0]), jnp.zeros(3))
    v_grav = potential_energy_gravity(model, state.q, c_ga.T @ g_g)
    return t + u + v_grav - m_total * (g_g @ state.position_g)


@jit_entry
def momentum_g(model: BeamModel, state: DynamicState) -> Float[Array, "6"]:
    """Linear momentum (kg m/s) and angular momentum about the origin of G (kg m^2/s), in G:
    ``p_g = C_ga dT/dv_a``, ``h_g = C_ga dT/dw_a + position_g x p_g``."""
    grad_nu = jax.grad(lambda nu: kinetic_energy(model, state.q, state.q_dot, nu[:3], nu[3:]))(
        state.nu)
    c_ga = quat_to_dcm(state.quat_ga)
    p_g = c_ga @ grad_nu[:3]
    h_g = c_ga @ grad_nu[3:] + jnp.cross(state.position_g, p_g)
    return jnp.concatenate([p_g, h_g])
