"""Newton's method with the exact jax Jacobian and implicit differentiation of the root.

Used by the coupled static aeroelastic solution and the trim: the residual is a pure function
``residual(x, args) -> (n,)``; the Jacobian is ``jax.jacfwd`` of it (exact), the linear solves
are lineax LU, and derivatives of the root with respect to every array leaf of ``args`` come from
the implicit function theorem (:mod:`jaxsharp._implicit`), never from unrolling the
iterations. An optional ``project(x, args)`` maps iterates onto an equivalent representative
(CRV rescaling) after every update.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
from jaxtyping import Array, Bool, Float, Int

from .. import results
from .._implicit import implicit_root

NEWTON_SUCCESS = results.SUCCESS
"""``NewtonSolution.result``: converged (alias of :data:`jaxsharp.results.SUCCESS`)."""
NEWTON_MAX_STEPS_REACHED = results.MAX_STEPS_REACHED
"""``NewtonSolution.result``: a load step did not converge within ``max_steps`` iterations."""
NEWTON_NONFINITE = results.NONFINITE
"""``NewtonSolution.result``: the iterates became non-finite (diverged)."""


class NewtonSolution(eqx.Module):
    """Root ``x``, max-norm of the residual, iterations used, convergence flag, result code.

    ``residual_norm`` is at ``x`` for the dense and Krylov steps; for the quasi-Newton step it
    is at the last iterate before the final (converged, tiny) update (the caller usually
    evaluates its own outputs at ``x`` anyway). ``result``: ``NEWTON_SUCCESS`` (0),
    ``NEWTON_MAX_STEPS_REACHED`` (1) or ``NEWTON_NONFINITE`` (2).
    """

    x: Float[Array, " n"]
    residual_norm: Float[Array, ""]
    n_steps: Int[Array, ""]
    converged: Bool[Array, ""]
    result: Int[Array, ""]


class _Config(eqx.Module):
    residual: Callable = eqx.field(static=True)
    project: Callable | None = eqx.field(static=True)
    max_steps: int = eqx.field(static=True)
    atol: float = eqx.field(static=True)
    rtol: float = eqx.field(static=True)
    max_step_norm: float | None = eqx.field(static=True)
    n_load_steps: int = eqx.field(static=True)
    preconditioner: Callable | None = eqx.field(static=True)
    approx_jacobian: Callable | None = eqx.field(static=True)
    ift_rtol: float = eqx.field(static=True)


def _newton(x_start, lu_start, args, lam, cfg):
    """Newton iterations at load factor ``lam`` from ``x_start``: (x, lu, (its, done, finite,
    last residual norm)); ``lu`` are the LU factors of the last quasi-Newton ``P`` (None for the
    other steps)."""

    def cond(c):
        _, _, it, done, finite, _ = c
        return (~done) & finite & (it < cfg.max_steps)

    def body(c):
        x, lu, it, _, _, _ = c
        if cfg.approx_jacobian is not None:
            r, lu = cfg.approx_jacobian(x, args, lam)
            dx = jax.scipy.linalg.lu_solve(lu, -r)
        elif cfg.preconditioner is None:
            r = cfg.residual(x, args, lam)
            jac = jax.jacfwd(cfg.residual)(x, args, lam)
            dx = lx.linear_solve(lx.MatrixLinearOperator(jac), -r, lx.LU(), throw=False).value
        else:
            r = cfg.residual(x, args, lam)
            dx = _krylov_step(x, r, args, lam, cfg)
        if cfg.max_step_norm is not None:  # damping of huge first steps (divergent flutter etc.)
            big = jnp.max(jnp.abs(dx))
            dx = dx * jnp.minimum(1.0, cfg.max_step_norm / jnp.maximum(big, 1e-300))
        x_new = x + dx
        if cfg.project is not None:
            x_new = cfg.project(x_new, args)
        finite = jnp.all(jnp.isfinite(x_new))
        small = jnp.max(jnp.abs(dx)) <= cfg.atol + cfg.rtol * jnp.max(jnp.abs(x_new))
        return x_new, lu, it + 1, small & finite, finite, jnp.max(jnp.abs(r))

    init = (x_start, lu_start, jnp.array(0), jnp.array(False), jnp.all(jnp.isfinite(x_start)),
            jnp.asarray(jnp.inf, x_start.dtype))
    x, lu, it, done, finite, rnorm = jax.lax.while_loop(cond, body, init)
    return x, lu, (it, done & finite, finite, rnorm)


def _krylov_step(x, r, args, lam, cfg):
    """Newton step by GMRES on the exact (matrix-free, jvp) Jacobian, right-preconditioned by
    the LU factors of an approximate Jacobian (e.g. the structural tangent)."""
    fn = lambda v: cfg.residual(v, args, lam)  # noqa: E731
    _, jvp_fn = jax.linearize(fn, x)
    lu = jax.scipy.linalg.lu_factor(cfg.preconditioner(x, args, lam, jvp_fn))
    struct = jax.ShapeDtypeStruct(x.shape, x.dtype)
    # right preconditioning: solve (J P) y = -r, dx = P y, with P = approx^-1 (y0 = -r is exact
    # when the approximation is)
    apply_p = lambda v: jax.scipy.linalg.lu_solve(lu, v)  # noqa: E731
    op = lx.FunctionLinearOperator(lambda y: jvp_fn(apply_p(y)), struct)
    sol = lx.linear_solve(op, -r, lx.GMRES(rtol=1e-7, atol=1e-14, restart=30, max_steps=60),
                          options={"y0": -r}, throw=False)
    return apply_p(sol.value)


def _lu_placeholder(x0, args, cfg):
    """Zero LU factors of the quasi-Newton ``P`` (shape and dtype only), or None."""
    if cfg.approx_jacobian is None:
        return None
    shapes = jax.eval_shape(cfg.approx_jacobian, x0, args, jnp.asarray(1.0, x0.dtype))[1]
    return jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)


def _primal(inputs):
    x0, args, cfg = inputs
    lams = jnp.arange(1, cfg.n_load_steps + 1, dtype=x0.dtype) / cfg.n_load_steps

    def load_step(carry, lam):
        x, lu = carry
        x, lu, stats = _newton(x, lu, args, lam, cfg)
        return (x, lu), stats

    (x, lu), (its, oks, finite, rnorm) = jax.lax.scan(
        load_step, (x0, _lu_placeholder(x0, args, cfg)), lams)
    return x, (jnp.sum(its), jnp.all(oks), jnp.all(finite), rnorm[-1], lu)


def _rewrite(x, aux, inputs):
    _, args, cfg = inputs
    r = cfg.residual(x, args, jnp.asarray(1.0, x.dtype))
    if cfg.approx_jacobian is None:
        return r
    return jax.scipy.linalg.lu_solve(aux[-1], r)  # same root; Jacobian P^-1 J there


def newton_solve(residual: Callable, x0, args, *, max_steps: int = 30, atol: float = 1e-8,
                 rtol: float = 1e-10, project: Callable | None = None,
                 max_step_norm: float | None = None, n_load_steps: int = 1,
                 preconditioner: Callable | None = None,
                 approx_jacobian: Callable | None = None,
                 ift_rtol: float = 1e-10) -> NewtonSolution:
    """Solve ``residual(x, args, 1.0) = 0`` from ``x0``; differentiable in ``args`` (IFT).

    ``residual(x, args, lam)`` takes a continuation factor ``lam`` (the load factor): Newton
    converges at ``lam = k / n_load_steps`` for k = 1..n_load_steps in turn (``lax.scan``), each
    from the previous root. ``residual`` and ``project`` must be global (hashable, static)
    functions. With ``preconditioner(x, args, lam, jvp_fn) -> (n, n)`` (an approximate
    Jacobian, e.g. the structural tangent; ``jvp_fn`` is the exact linearized residual at x)
    each Newton step is solved by GMRES on the exact matrix-free Jacobian, right-preconditioned
    by the LU factors of the approximation (Newton-Krylov). With
    ``approx_jacobian(x, args, lam) -> (residual (n,), lu_factor(P))`` (the exact residual and
    the LU factors of an approximate Jacobian ``P``) each step is ``dx = -P^-1 r`` (quasi-Newton),
    and derivatives come from GMRES (relative tolerance ``ift_rtol``) on the exact Jacobian
    preconditioned by ``P``. Otherwise the dense ``jax.jacfwd`` Jacobian is LU-solved.
    Convergence when
    the Newton step satisfies ``max|dx| <= atol + rtol max|x|``. The caller decides whether
    non-convergence raises (see ``converged`` and ``residual_norm``).
    """
    if int(n_load_steps) < 1 or int(max_steps) < 1:
        raise ValueError(f"newton_solve: n_load_steps ({n_load_steps}) and max_steps "
                         f"({max_steps}) must be positive integers.")
    if preconditioner is not None and approx_jacobian is not None:
        raise ValueError("newton_solve: give either preconditioner (Newton-Krylov) or "
                         "approx_jacobian (quasi-Newton), not both.")
    cfg = _Config(residual, project, int(max_steps), float(atol), float(rtol), max_step_norm,
                  int(n_load_steps), preconditioner, approx_jacobian, float(ift_rtol))
    x0 = jax.lax.stop_gradient(jnp.asarray(x0, jnp.float64))
    if approx_jacobian is None:
        solver = lx.LU()
    else:  # P^-1 J is close to the identity: a few GMRES iterations
        solver = lx.GMRES(rtol=cfg.ift_rtol, atol=1e-14, restart=40, max_steps=200)
    x, (n_steps, converged, finite, rnorm, _) = implicit_root(_primal, _rewrite, (x0, args, cfg),
                                                               solver)
    if approx_jacobian is None:
        rnorm = jnp.max(jnp.abs(cfg.residual(jax.lax.stop_gradient(x),
                                             jax.lax.stop_gradient(args), 1.0)))
    result = jnp.where(converged, NEWTON_SUCCESS,
                       jnp.where(finite, NEWTON_MAX_STEPS_REACHED, NEWTON_NONFINITE))
    return NewtonSolution(x, rnorm, n_steps, converged, result.astype(jnp.int32))
