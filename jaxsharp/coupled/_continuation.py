"""Static aeroelastic equilibrium by adaptive continuation in the load factor.

:func:`static_aeroelastic` applies the loads in ``n_load_steps`` equal increments, each solved by
Newton-Krylov. On a very flexible wing whose beam is axially stiff and shear-penalised (the Pazy
wing: ``EA`` 1e7 N, ``GA`` 1e9 N, ``EI`` 4.5 N m^2), a Newton step is linear in the nodal
rotations: a rotation increment of ``dpsi`` leaves a spurious axial / shear strain of order
``dpsi^2`` (e.g. 0.09 rad of flap with 0.007 rad of twist: 3e-4), i.e. a residual of 1e5 N
once multiplied by ``GA``; the tangent at such a state carries the geometric stiffness of these
spurious internal forces and the next steps wander off (rotation steps of 0.7 rad and more).
Equal increments fail wherever one increment turns the wing by more than a few hundredths of a
radian.

:func:`static_continuation` takes the load factor ``lam`` (which scales every external load:
the aerodynamic loads, i.e. the dynamic pressure, thrust and gravity) from ``lam0`` to 1 in
increments it sizes itself, all inside one compiled program (``lax.while_loop``): each
increment is predicted by the secant through the last two equilibria and corrected by Newton
with the dense ``jax.jacfwd`` Jacobian (LU); an increment whose Newton does not converge within
``max_newton`` iterations, or becomes non-finite, is rejected and halved; one that converges
within ``grow_below`` iterations lets the next grow by 1.5 (up to ``max_increment``). The
solve fails (``converged`` False, the residual max-norm reported) when the increment falls
below ``min_increment`` or ``max_attempts`` increments were tried. The root is differentiated
by the implicit function theorem (never through the iterations).
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
from jaxtyping import Array, Float, Int

from .._implicit import implicit_root
from ..beam import from_free, reference_state, to_free
from ._model import AeroelasticModel
from ._static import (
    StaticAeroelasticSolution,
    _clamped_static_args,
    _project,
    _static_residual_free,
    steady_loads,
)


class ContinuationSolution(StaticAeroelasticSolution):
    """Equilibrium of :func:`static_continuation`: a
    :class:`~jaxsharp.coupled.StaticAeroelasticSolution` (``n_steps``: Newton iterations of the
    accepted and rejected increments together) with the path's diagnostics.

    ``load_factor``: the last load factor reached (1 when converged); ``n_increments``:
    accepted increments; ``n_rejected``: rejected (halved) ones; ``residual_norm``: max-norm of
    the residual at ``q`` at the full load (N, N m).
    """

    load_factor: Float[Array, ""]
    n_increments: Int[Array, ""]
    n_rejected: Int[Array, ""]


class _Config(eqx.Module):
    residual: Callable = eqx.field(static=True)
    project: Callable | None = eqx.field(static=True)
    max_newton: int = eqx.field(static=True)
    atol: float = eqx.field(static=True)
    rtol: float = eqx.field(static=True)
    first_increment: float = eqx.field(static=True)
    min_increment: float = eqx.field(static=True)
    max_increment: float = eqx.field(static=True)
    grow_below: int = eqx.field(static=True)
    max_attempts: int = eqx.field(static=True)


def _corrector(x_start, args, lam, cfg):
    """Dense Newton at load factor ``lam`` from ``x_start``: (x, converged, iterations)."""

    def cond(c):
        _, it, done, finite = c
        return (~done) & finite & (it < cfg.max_newton)

    def body(c):
        x, it, _, _ = c
        r = cfg.residual(x, args, lam)
        jac = jax.jacfwd(cfg.residual)(x, args, lam)
        dx = lx.linear_solve(lx.MatrixLinearOperator(jac), -r, lx.LU(), throw=False).value
        x_new = x + dx
        if cfg.project is not None:
            x_new = cfg.project(x_new, args)
        finite = jnp.all(jnp.isfinite(x_new))
        small = jnp.max(jnp.abs(dx)) <= cfg.atol + cfg.rtol * jnp.max(jnp.abs(x_new))
        return x_new, it + 1, small & finite, finite

    init = (x_start, jnp.array(0), jnp.array(False), jnp.all(jnp.isfinite(x_start)))
    x, it, done, _ = jax.lax.while_loop(cond, body, init)
    return x, done, it


def _path(inputs):
    """The continuation from ``(x0, lam0)`` to load factor 1: (x, (load factor, Newton
    iterations, accepted, rejected))."""
    x0, lam0, args, cfg = inputs
    dtype = x0.dtype

    def cond(c):
        _, lam, dlam, _, _, _, _, _, attempts = c
        return (lam < 1.0) & (dlam >= cfg.min_increment) & (attempts < cfg.max_attempts)

    def body(c):
        x, lam, dlam, x_prev, lam_prev, its, n_ok, n_rej, attempts = c
        lam_new = jnp.minimum(lam + dlam, 1.0)
        # secant through the last two equilibria (none yet: the last one)
        has_prev = lam > lam_prev
        slope = jnp.where(has_prev, (lam_new - lam) / jnp.where(has_prev, lam - lam_prev, 1.0),
                          0.0)
        x_pred = x + slope * (x - x_prev)
        if cfg.project is not None:
            x_pred = cfg.project(x_pred, args)
        x_new, ok, n_it = _corrector(x_pred, args, lam_new, cfg)
        grow = jnp.where(n_it <= cfg.grow_below, 1.5, 1.0)
        dlam_next = jnp.where(ok, jnp.minimum(grow * dlam, cfg.max_increment), 0.5 * dlam)
        return (jnp.where(ok, x_new, x), jnp.where(ok, lam_new, lam), dlam_next,
                jnp.where(ok, x, x_prev), jnp.where(ok, lam, lam_prev), its + n_it,
                n_ok + ok, n_rej + (~ok), attempts + 1)

    lam0 = jnp.asarray(lam0, dtype)
    zero = jnp.array(0)
    init = (x0, lam0, jnp.asarray(cfg.first_increment, dtype), x0, lam0, zero, zero, zero,
            zero)
    x, lam, _, _, _, its, n_ok, n_rej, _ = jax.lax.while_loop(cond, body, init)
    return x, (lam, its, n_ok, n_rej)


def _full_load_residual(x, aux, inputs):
    del aux
    _, _, args, cfg = inputs
    return cfg.residual(x, args, jnp.asarray(1.0, x.dtype))


def continuation_solve(residual: Callable, x0, args, *, lam0=0.0, project: Callable | None = None,
                       max_newton: int = 20, atol: float = 1e-8, rtol: float = 1e-10,
                       first_increment: float = 0.25, min_increment: float = 1e-4,
                       max_increment: float = 0.25, grow_below: int = 6,
                       max_attempts: int = 200):
    """Solve ``residual(x, args, 1.0) = 0`` by adaptive continuation in ``lam`` from ``x0``
    (an equilibrium at ``lam0``, or a guess of one) (module docstring).

    Returns ``(x, converged, residual max-norm at lam = 1, load factor reached, Newton
    iterations, accepted increments, rejected increments)``; ``x`` is differentiable in the
    array leaves of ``args`` (implicit function theorem, dense LU). ``residual`` and
    ``project`` must be global (hashable) functions; Newton converges when
    ``max|dx| <= atol + rtol max|x|``.
    """
    if not (0.0 < float(min_increment) <= float(first_increment) <= float(max_increment)
            <= 1.0):
        raise ValueError(f"continuation_solve: need 0 < min_increment ({min_increment}) <= "
                         f"first_increment ({first_increment}) <= max_increment "
                         f"({max_increment}) <= 1.")
    for name, v in (("max_newton", max_newton), ("max_attempts", max_attempts),
                    ("grow_below", grow_below)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"continuation_solve: {name} must be a positive integer; got "
                             f"{v!r}.")
    cfg = _Config(residual, project, int(max_newton), float(atol), float(rtol),
                  float(first_increment), float(min_increment), float(max_increment),
                  int(grow_below), int(max_attempts))
    x0 = jax.lax.stop_gradient(jnp.asarray(x0, jnp.float64))
    lam0 = jax.lax.stop_gradient(jnp.asarray(lam0, jnp.float64))
    x, (lam, its, n_ok, n_rej) = implicit_root(_path, _full_load_residual,
                                               (x0, lam0, args, cfg), lx.LU())
    rnorm = jnp.max(jnp.abs(residual(jax.lax.stop_gradient(x), jax.lax.stop_gradient(args),
                                     jnp.asarray(1.0, jnp.float64))))
    converged = (lam >= 1.0) & jnp.all(jnp.isfinite(x)) & jnp.isfinite(rnorm)
    return x, converged, rnorm, lam, its, n_ok, n_rej


_FAILED = ("static_continuation: the continuation did not reach the full load{detail}; "
           "inspect with throw=False (load_factor, residual_norm), or lower min_increment / "
           "raise max_attempts (beyond static divergence no equilibrium exists).")


def static_continuation(model: AeroelasticModel, u_inf, alpha, *, controls=None, thrust=None,
                        gravity: bool = True, q0=None, lam0=0.0, max_newton: int = 20,
                        first_increment: float = 0.25, min_increment: float = 1e-4,
                        max_increment: float = 0.25, max_attempts: int = 200,
                        throw: bool = True) -> ContinuationSolution:
    """Nonlinear static aeroelastic equilibrium of a clamped model by adaptive continuation in
    the load factor (module docstring): the same equations as
    :func:`~jaxsharp.coupled.static_aeroelastic` (steady VLM with horseshoe wakes on the
    deformed lattice + geometrically exact beam), for large deflections where its equal load
    increments fail.

    ``u_inf`` (m/s), ``alpha`` (rad) and ``lam0`` are traced (one compiled program per mesh,
    ``gravity`` and the integer / increment settings). ``q0`` (n, 6): the equilibrium at load
    factor ``lam0`` to start from (default: the undeformed wing at 0). Since the steady loads
    scale with ``U^2``, an equilibrium at speed ``U1`` without gravity or thrust is the one at
    ``lam0 = (U1 / u_inf)^2`` for ``u_inf``. Non-convergence raises (``throw``) with the load
    factor reached and the residual max-norm: a ``RuntimeError`` after the compiled solve, or
    ``eqx.error_if`` under an outer transformation; with ``throw=False`` inspect
    ``converged``, ``load_factor`` and ``residual_norm`` (never a silent NaN: a non-finite
    iterate rejects its increment). Differentiable in the model's arrays, ``u_inf`` and
    ``alpha`` by the implicit function theorem.
    """
    f64 = lambda v: jnp.asarray(v, jnp.float64)  # noqa: E731
    sol = _static_continuation_jit(model, f64(u_inf), f64(alpha), controls=controls,
                                   thrust=thrust, gravity=gravity, q0=q0, lam0=f64(lam0),
                                   max_newton=max_newton, first_increment=first_increment,
                                   min_increment=min_increment, max_increment=max_increment,
                                   max_attempts=max_attempts)
    if not throw:
        return sol
    if not isinstance(sol.converged, jax.core.Tracer):
        if not bool(sol.converged):
            raise RuntimeError(_FAILED.format(
                detail=f" (load factor reached {float(sol.load_factor):.4g}, residual "
                       f"max-norm at the full load {float(sol.residual_norm):.3e})"))
        return sol
    q = eqx.error_if(sol.q, ~sol.converged, _FAILED.format(detail=""))
    return eqx.tree_at(lambda s_: s_.q, sol, q)


@eqx.filter_jit
@eqx.debug.assert_max_traces(max_traces=None)  # counts the traces (tests: no recompile)
def _static_continuation_jit(model, u_inf, alpha, *, controls, thrust, gravity, q0, lam0,
                             max_newton, first_increment, min_increment, max_increment,
                             max_attempts):
    beam = model.beam
    args, q_start = _clamped_static_args(model, u_inf, alpha, controls, thrust, gravity, q0,
                                         "static_continuation")
    x, converged, rnorm, lam, its, n_ok, n_rej = continuation_solve(
        _static_residual_free, to_free(beam, q_start), args, lam0=lam0, project=_project,
        max_newton=max_newton, first_increment=first_increment, min_increment=min_increment,
        max_increment=max_increment, max_attempts=max_attempts)
    q = from_free(beam, x, reference_state(beam))
    aero, loads = steady_loads(model, q, args[1], args[2])
    return ContinuationSolution(q, aero, loads.lift, loads.drag, loads.force_a, rnorm, its,
                                converged, lam, n_ok, n_rej)
