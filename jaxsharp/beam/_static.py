"""Nonlinear static equilibrium of a beam model, differentiable by the implicit function theorem.

``solve_static`` runs Newton's method in a ``lax.while_loop`` on the free DOFs with the
element-assembled tangent and a dense LU solve (lineax), stepping the loads (all of them, gravity
included) through ``n_load_steps`` equal factors in a ``lax.scan``. After every Newton update the
nodal CRVs are rescaled to ``|psi| <= pi`` (``crv_rescale``), so rotations of several turns are
fine. Derivatives of the solution with respect to every array leaf of the model and the loads come
from the implicit function theorem at the converged state
(:func:`jaxsharp._implicit.implicit_root`), in forward and reverse mode; the iterations
themselves are never differentiated.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .. import results
from .._implicit import implicit_root
from ..rotation import crv_rescale
from ._energy import _load_data, _residual_and_tangent, static_residual
from ._model import BeamLoads, BeamModel, check_loads, free_dofs, from_free, reference_state

__all__ = ["StaticSolution", "solve_static", "rescale_free", "STATIC_SUCCESS",
           "STATIC_MAX_STEPS_REACHED", "STATIC_NONFINITE"]

STATIC_SUCCESS = results.SUCCESS
"""``StaticSolution.result``: converged (alias of :data:`jaxsharp.results.SUCCESS`)."""
STATIC_MAX_STEPS_REACHED = results.MAX_STEPS_REACHED
"""``StaticSolution.result``: a load step did not converge within ``max_steps`` iterations."""
STATIC_NONFINITE = results.NONFINITE
"""``StaticSolution.result``: the iterates became non-finite (diverged)."""


class StaticSolution(eqx.Module):
    """Result of :func:`solve_static`.

    - ``q`` (n, 6): nodal ``[R_a (m), psi (rad)]`` at equilibrium (``|psi| <= pi``).
    - ``residual_norm`` (): max-norm of the free-DOF residual at the full load (N, N m).
    - ``n_steps`` (): Newton iterations, summed over the load steps.
    - ``converged`` (): every load step met the step tolerance with finite iterates.
    - ``result`` (): ``STATIC_SUCCESS`` (0), ``STATIC_MAX_STEPS_REACHED`` (1) or
      ``STATIC_NONFINITE`` (2).
    """

    q: Float[Array, "n 6"]
    residual_norm: Float[Array, ""]
    n_steps: Int[Array, ""]
    converged: Bool[Array, ""]
    result: Int[Array, ""]


def rescale_free(model, x, q_fixed):
    """The free DOF vector ``x`` with every nodal rotation vector brought to its shortest
    equivalent (:func:`~jaxsharp.rotation.crv_rescale`); ``q_fixed`` fills the clamped DOFs."""
    q = from_free(model, x, q_fixed)
    psi = jax.vmap(crv_rescale)(q[:, 3:])
    return jnp.concatenate([q[:, :3], psi], 1).reshape(-1)[free_dofs(model)]


def _step_scale(dx, rot_mask, max_rotation):
    """Factor <= 1 that limits the largest nodal rotation increment of a Newton step to
    ``max_rotation`` (rad): a damped Newton far from the solution, full steps close to it."""
    big = jnp.max(jnp.where(rot_mask, jnp.abs(dx), 0.0))
    return jnp.where(big > max_rotation, max_rotation / jnp.where(big > 0, big, 1.0), 1.0)


def _newton_primal(inputs):
    """(x_free, (n_steps, all_converged, finite)) by load-stepped Newton. Global function (for
    implicit_root); the number of load steps, iteration cap and tolerances are traced values."""
    model, loads, x0, (n_load_steps, max_steps, rtol, atol, max_rotation) = inputs
    free = free_dofs(model)
    q_fixed = reference_state(model)
    rot_mask = np.tile(np.arange(6) >= 3, model.n_nodes)[free]

    def residual_and_tangent(x, lam):
        scaled = loads.scale(lam)
        data = _load_data(model, scaled)
        q = from_free(model, x, q_fixed)
        r, k = _residual_and_tangent(model, scaled, q, data)
        return r.reshape(-1)[free], k[free][:, free]

    def newton(x_start, lam):
        def cond(c):
            _, it, done, finite = c
            return (~done) & finite & (it < max_steps)

        def body(c):
            x, it, _, _ = c
            r, k = residual_and_tangent(x, lam)
            dx = lx.linear_solve(lx.MatrixLinearOperator(k), -r, lx.LU(), throw=False).value
            dx = dx * _step_scale(dx, rot_mask, max_rotation)
            x_new = rescale_free(model, x + dx, q_fixed)
            finite = jnp.all(jnp.isfinite(x_new))
            small = jnp.max(jnp.abs(dx)) <= atol + rtol * jnp.max(jnp.abs(x_new))
            return x_new, it + 1, small & finite, finite

        init = (x_start, jnp.zeros((), jnp.int32), jnp.array(False),
                jnp.all(jnp.isfinite(x_start)))
        return jax.lax.while_loop(cond, body, init)

    def load_step(k, c):
        x, total, all_done, all_finite = c
        lam = (k + 1).astype(x.dtype) / n_load_steps.astype(x.dtype)
        x, it, done, finite = newton(x, lam)
        return x, total + it, all_done & done, all_finite & finite

    init = (x0, jnp.zeros((), jnp.int32), jnp.array(True), jnp.array(True))
    x, total, done, finite = jax.lax.fori_loop(0, n_load_steps, load_step, init)
    return x, (total, done, finite)


def _newton_rewrite(x, aux, inputs):
    """Free-DOF residual whose root is the solution (the implicit function). Global."""
    del aux
    model, loads, _, _ = inputs
    q = from_free(model, x, reference_state(model))
    return static_residual(model, loads, q).reshape(-1)[free_dofs(model)]


def _check_float64(tree, name):
    for leaf in jax.tree_util.tree_leaves(eqx.filter(tree, eqx.is_inexact_array)):
        if leaf.dtype != jnp.float64:
            raise ValueError(f"{name} must be float64 (jaxsharp enables jax_enable_x64 on "
                             f"import), got an array of dtype {leaf.dtype}.")


def solve_static(model: BeamModel, loads: BeamLoads, *, q0: Float[Array, "n 6"] | None = None,
                 n_load_steps: int = 1, max_steps: int = 50, rtol: float = 1e-10,
                 atol: float = 1e-10, max_rotation: float = float("inf"),
                 throw: bool = True) -> StaticSolution:
    """Nonlinear static equilibrium ``internal_forces(q) = external_forces(loads, q)``.

    Arguments: ``model`` (needs at least one clamped node), ``loads``; ``q0`` (n, 6) initial
    guess (default the reference state; not differentiated); ``n_load_steps`` equal load
    increments (all loads and gravity scaled together); ``max_steps`` Newton iterations per
    increment; convergence when the Newton step satisfies ``max|dx| <= atol + rtol max|x|``
    (x = free DOFs, m and rad); ``max_rotation`` (rad, default no limit): Newton steps whose
    largest nodal rotation increment exceeds it are shortened to it (a damped Newton far from
    the solution; more load steps are usually the better remedy); ``throw``: raise when
    not converged (a ``RuntimeError`` after the solve; ``eqx.error_if`` when called under an
    outer ``jit``/``vmap``/``grad``), else only report it in the result (for vmapped sweeps).

    Differentiable (forward and reverse) with respect to every array leaf of ``model`` and
    ``loads`` through the implicit function theorem at the solution. One jitted program per mesh
    (``throw`` is applied outside it, so the program can be read from the persistent compilation
    cache): new array values, ``n_load_steps``, ``max_steps`` and tolerances do not
    recompile (they are traced).
    """
    if not model.clamped_nodes:
        raise ValueError("solve_static: BeamModel.clamped_nodes is empty; a free structure has "
                         "no static equilibrium under general loads (clamp a node).")
    check_loads(model, loads)
    _check_float64(model, "BeamModel")
    _check_float64(loads, "BeamLoads")
    if isinstance(n_load_steps, int) and n_load_steps < 1 or isinstance(
            max_steps, int) and max_steps < 1:
        raise ValueError(f"solve_static: n_load_steps ({n_load_steps}) and max_steps "
                         f"({max_steps}) must be positive integers.")
    if q0 is not None and jnp.shape(q0) != (model.n_nodes, 6):
        raise ValueError(f"solve_static: q0 must have shape ({model.n_nodes}, 6) (m, rad), got "
                         f"{jnp.shape(q0)}.")
    settings = (jnp.asarray(n_load_steps, jnp.int32), jnp.asarray(max_steps, jnp.int32),
                jnp.asarray(rtol, jnp.float64), jnp.asarray(atol, jnp.float64),
                jnp.asarray(max_rotation, jnp.float64))
    sol = _solve_static_jit(model, loads, q0, settings)
    if not throw:
        return sol
    # Raised here, outside the compiled solve, when the result is concrete: a program with an
    # eqx.error_if calls back into Python, and JAX does not write such programs to the
    # persistent compilation cache (jaxsharp._cache). Under an outer jit/vmap/grad the check is
    # an error_if in the caller's program, as before.
    if not isinstance(sol.converged, jax.core.Tracer):
        if not bool(jnp.all(sol.converged)):
            raise RuntimeError(f"{_STATIC_FAILED} (result {np.asarray(sol.result).tolist()}, "
                               f"residual max-norm {np.asarray(sol.residual_norm).tolist()})")
        return sol
    q = eqx.error_if(sol.q, ~sol.converged, _STATIC_FAILED)
    return eqx.tree_at(lambda s_: s_.q, sol, q)


_STATIC_FAILED = ("solve_static: Newton's method did not converge (a load step reached max_steps "
                  "or the iterates became non-finite); use more n_load_steps or max_steps, or "
                  "throw=False to inspect StaticSolution.residual_norm and .result.")


def _solve_static_impl(model, loads, q0, settings):
    free = free_dofs(model)
    q_start = reference_state(model) if q0 is None else jnp.asarray(q0, jnp.float64)
    x0 = jax.lax.stop_gradient(q_start.reshape(-1)[free])
    settings = jax.lax.stop_gradient(settings)
    x, (n_steps, done, finite) = implicit_root(_newton_primal, _newton_rewrite,
                                               (model, loads, x0, settings), lx.LU())
    q = from_free(model, x, reference_state(model))
    res = _newton_rewrite(jax.lax.stop_gradient(x), None, jax.lax.stop_gradient(
        (model, loads, x0, settings)))
    residual_norm = jnp.max(jnp.abs(res))
    converged = done & finite
    result = jnp.where(converged, STATIC_SUCCESS,
                       jnp.where(finite, STATIC_MAX_STEPS_REACHED, STATIC_NONFINITE))
    return StaticSolution(q=q, residual_norm=residual_norm, n_steps=n_steps,
                          converged=converged, result=result.astype(jnp.int32))


# the trace count is inspectable with eqx.debug.get_num_traces (tests: no recompilation)
_solve_static_traced = eqx.debug.assert_max_traces(_solve_static_impl, max_traces=None)
_solve_static_jit = eqx.filter_jit(_solve_static_traced)
