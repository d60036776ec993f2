"""Linearize any discrete step with jax: dense matrices by ``jax.jacfwd``, or a matrix-free
tangent step by ``jax.linearize``.

Implicit step in residual form ``R(x_next, x, u) = 0`` (pytrees ``x``, ``u``; ``R`` returns a
pytree with as many entries as ``x``), linearized about a solution ``(x_next, x, u)``
(an equilibrium: ``x_next = x``)::

    E dx+ = A dx + B du,   E = dR/dx_next,  A = -dR/dx,  B = -dR/du
    dy    = C dx + D du,   C = dh/dx,       D = dh/du     for outputs y = h(x, u)

Explicit step ``x+ = f(x, u)``: ``E = I``, ``A = df/dx``, ``B = df/du``.
No Jacobian is written by hand: every matrix is a ``jax.jacfwd`` of the user's function.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import lineax as lx
import numpy as np
from jaxtyping import Array, Float

from ._names import Layout, make_layout
from ._statespace import DescriptorStateSpace, LinearResponse

__all__ = ["linearize", "linearize_step", "tangent", "tangent_step", "TangentSystem"]


def _no_outputs(x, u):
    return jnp.zeros(0)


def _zeros(struct_tree):
    return jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), struct_tree)


def _flat_problem(x, u, outputs, state_names, input_names, output_names):
    xs = make_layout(x, "x", state_names)
    us = make_layout(u, "u", input_names)
    h = _no_outputs if outputs is None else outputs
    ys = make_layout(_zeros(jax.eval_shape(h, x, u)), "y", output_names)
    return xs, us, ys, h


def _residual_layout(residual, x_next, x, u, xs):
    r_layout = make_layout(_zeros(jax.eval_shape(residual, x_next, x, u)), "r")
    if r_layout.size != xs.size:
        raise ValueError(f"linearize: the residual has {r_layout.size} entries but the state "
                         f"has {xs.size}; R(x_next, x, u) must be square in x_next.")
    return r_layout


def _check_dt(dt):
    dt = jnp.asarray(dt)
    if dt.shape != ():
        raise ValueError(f"linearize: dt (s) must be a scalar, got shape {dt.shape}.")
    return dt.astype(jnp.float64)


def linearize(residual: Callable, x_next, x, u, *, dt, outputs: Callable | None = None,
              state_names: Sequence[str] | None = None,
              input_names: Sequence[str] | None = None,
              output_names: Sequence[str] | None = None) -> DescriptorStateSpace:
    """Descriptor state space of the implicit step ``R(x_next, x, u) = 0`` about a solution.

    - ``residual(x_next, x, u)``: pure function of pytrees of float64 arrays (close over the
      model; the residual's entries must be as many as the state's).
    - ``x_next, x, u``: the linearization point (``x_next=None`` means ``x``, an equilibrium).
    - ``dt`` (s): the step, for the continuous-time map ``s = log(z) / dt`` and time axes.
    - ``outputs(x, u)``: optional output pytree ``y = h(x, u)`` (e.g. a dict
      ``{'root_bending_moment': ..., 'tip_deflection': ...}``) giving C and D.
    - ``*_names``: optional labels, one per flat entry (default: pytree paths, ``q[3,2]``).

    Jittable and differentiable (``eqx.filter_jit`` it, or ``vmap`` over parameters closed
    over by ``residual``).
    """
    x_next = x if x_next is None else x_next
    dt = _check_dt(dt)
    xs, us, ys, h = _flat_problem(x, u, outputs, state_names, input_names, output_names)
    r_layout = _residual_layout(residual, x_next, x, u, xs)

    def r_flat(xn_f, x_f, u_f):
        return r_layout.ravel(residual(xs.unravel(xn_f), xs.unravel(x_f), us.unravel(u_f)))

    def h_flat(x_f, u_f):
        return ys.ravel(h(xs.unravel(x_f), us.unravel(u_f)))

    xn0, x0, u0 = xs.ravel(x_next), xs.ravel(x), us.ravel(u)
    e, a, b = jax.jacfwd(r_flat, argnums=(0, 1, 2))(xn0, x0, u0)
    c, d = jax.jacfwd(h_flat, argnums=(0, 1))(x0, u0)
    return DescriptorStateSpace(e, -a, -b, c, d, dt, xn0, u0, h_flat(x0, u0), xs, us, ys)


def linearize_step(step: Callable, x, u, *, dt, outputs: Callable | None = None,
                   state_names: Sequence[str] | None = None,
                   input_names: Sequence[str] | None = None,
                   output_names: Sequence[str] | None = None) -> DescriptorStateSpace:
    """State space (``E = I``) of an explicit step ``x+ = step(x, u)`` about ``(x, u)``.
    Arguments as in :func:`linearize`; ``step`` returns a pytree shaped like ``x``."""
    dt = _check_dt(dt)
    xs, us, ys, h = _flat_problem(x, u, outputs, state_names, input_names, output_names)

    def f_flat(x_f, u_f):
        return xs.ravel(step(xs.unravel(x_f), us.unravel(u_f)))

    def h_flat(x_f, u_f):
        return ys.ravel(h(xs.unravel(x_f), us.unravel(u_f)))

    x0, u0 = xs.ravel(x), us.ravel(u)
    a, b = jax.jacfwd(f_flat, argnums=(0, 1))(x0, u0)
    c, d = jax.jacfwd(h_flat, argnums=(0, 1))(x0, u0)
    return DescriptorStateSpace(jnp.eye(xs.size), a, b, c, d, dt, x0, u0, h_flat(x0, u0), xs, us,
                                ys)


# ------------------------------------------------------------------------------------------------
# Matrix-free: the tangent map of the step
# ------------------------------------------------------------------------------------------------


class TangentSystem(eqx.Module):
    """Matrix-free linear system: the tangent map (``jax.linearize``) of the step about its
    operating point. Same equations and conventions as :class:`DescriptorStateSpace`, but no
    matrix is formed; ``E dx+ = rhs`` is solved by a lineax solver: ``lx.GMRES`` (matrix-free)
    or ``lx.LU()`` (E materialised by jvps and factored once per simulation).

    Build with :func:`tangent` (implicit) or :func:`tangent_step` (explicit). ``function`` is the
    user's residual / step (static), the operating point ``x_next_op, x_op, u_op`` arrays.
    """

    function: Callable
    output_function: Callable
    explicit: bool = eqx.field(static=True)
    x_next_op: Float[Array, " n"]
    x_op: Float[Array, " n"]
    u_op: Float[Array, " m"]
    dt: Float[Array, ""]
    states: Layout = eqx.field(static=True)
    inputs: Layout = eqx.field(static=True)
    outputs: Layout = eqx.field(static=True)
    residual_layout: Layout | None = eqx.field(static=True)

    @property
    def n_states(self) -> int:
        return self.states.size

    def _flat_fns(self):
        xs, us, ys = self.states, self.inputs, self.outputs

        def h_flat(x_f, u_f):
            return ys.ravel(self.output_function(xs.unravel(x_f), us.unravel(u_f)))

        if self.explicit:
            def f_flat(x_f, u_f):
                return xs.ravel(self.function(xs.unravel(x_f), us.unravel(u_f)))
            return f_flat, h_flat

        def r_flat(xn_f, x_f, u_f):
            return self.residual_layout.ravel(
                self.function(xs.unravel(xn_f), xs.unravel(x_f), us.unravel(u_f)))
        return r_flat, h_flat

    def linear_maps(self):
        """``(step_rhs, e_matvec, out)``: ``step_rhs(dx, du) = A dx + B du``, ``e_matvec(v) =
        E v`` and ``out(dx, du) = C dx + D du`` as linear functions (from ``jax.linearize``)."""
        fn, h_flat = self._flat_fns()
        _, out = jax.linearize(h_flat, self.x_op, self.u_op)
        if self.explicit:
            _, f_lin = jax.linearize(fn, self.x_op, self.u_op)
            return f_lin, (lambda v: v), out
        _, r_lin = jax.linearize(fn, self.x_next_op, self.x_op, self.u_op)
        zx, zu = jnp.zeros_like(self.x_op), jnp.zeros_like(self.u_op)
        return (lambda dx, du: -r_lin(zx, dx, du)), (lambda v: r_lin(v, zx, zu)), out

    def simulate(self, x0: Float[Array, " n"] | None, us: Float[Array, "N m"],
                 solver: lx.AbstractLinearSolver | None = None, *,
                 identity_states=None) -> LinearResponse:
        """March the tangent step over ``us`` (N, m) from ``x0`` (n,; None = 0).

        ``solver``: a lineax solver for ``E dx+ = rhs`` (default ``lx.LU()``: E materialised
        by jvps and factored once; ``lx.GMRES(rtol, atol, restart=...)`` never forms E).
        ``identity_states``: names (wildcards, e.g. ``'wake_circulation*'``) or indices of
        states whose residual row is ``x_next_i - f_i(x, u)``, i.e. a row of E equal to the
        identity's (wake convection, delays, kinematic updates; the residual must list its
        entries in the state's order). Then ``E = [[E_rr, E_ri], [0, I]]`` and only ``E_rr``
        is materialised and factored: a step costs one jvp of the residual plus a solve of the
        size of the non-trivial states, so wake convection stays O(n) (needs ``lx.LU()``).
        Ignored for explicit steps."""
        idx = None
        if identity_states is not None and not self.explicit:
            idx = identity_states
            if isinstance(idx, str) or (isinstance(idx, list | tuple) and idx and
                                        isinstance(idx[0], str)):
                idx = (self.states.indices(idx) if isinstance(idx, str)
                       else [self.states.index(n) for n in idx])
            idx = tuple(int(i) for i in np.unique(np.asarray(idx, int)))
            if self.residual_layout.treedef != self.states.treedef:
                raise ValueError("simulate(identity_states=...): the residual pytree must have "
                                 "the structure of the state (row i of E is state i's).")
        return _simulate_tangent(self, x0, us, lx.LU() if solver is None else solver, idx)


_E_CHUNK = 48  # tangent columns of E per batch (bounds memory, as the coupled linearization)


@eqx.filter_jit
def _simulate_tangent(sys: TangentSystem, x0, us, solver, identity) -> LinearResponse:
    us = jnp.asarray(us)
    if us.ndim != 2 or us.shape[1] != sys.inputs.size:
        raise ValueError(f"simulate: us must have shape (n_steps, {sys.inputs.size}), got "
                         f"{us.shape}.")
    x0 = jnp.zeros(sys.n_states) if x0 is None else jnp.asarray(x0)
    rhs, e_mv, out = sys.linear_maps()
    if sys.explicit:
        solve = lambda b: b  # noqa: E731
    elif identity:
        ident = np.asarray(identity, int)
        rest = np.setdiff1d(np.arange(sys.n_states), ident)
        # columns E[rest, j] for j in rest, _E_CHUNK jvps at a time (one vmap over a thousand
        # structural columns of the coupled UVLM step asked for 114 GB)
        n_rest, chunk = len(rest), min(_E_CHUNK, len(rest))
        n_chunks = -(-n_rest // chunk)
        cols = np.concatenate([rest, np.full(n_chunks * chunk - n_rest, rest[0])])
        basis = jnp.zeros((n_chunks * chunk, sys.n_states)).at[
            np.arange(n_chunks * chunk), cols].set(1.0).reshape(n_chunks, chunk, sys.n_states)
        e_cols = jax.lax.map(jax.vmap(e_mv), basis).reshape(n_chunks * chunk, sys.n_states)
        e_rr = e_cols[:n_rest][:, rest].T
        lu = jsl.lu_factor(e_rr)

        def solve(b):
            x_i = jnp.zeros_like(b).at[ident].set(b[ident])
            r = b - e_mv(x_i)  # rows rest: b_r - E_ri x_i
            return x_i.at[rest].set(jsl.lu_solve(lu, r[rest]))
    else:
        struct = jax.ShapeDtypeStruct((sys.n_states,), jnp.float64)
        op = lx.FunctionLinearOperator(e_mv, struct)
        if isinstance(solver, lx.LU | lx.QR | lx.SVD):
            op = lx.MatrixLinearOperator(op.as_matrix())  # E by n jvps, factored once below
        state = solver.init(op, {})

        def solve(b):
            return lx.linear_solve(op, b, solver, state=state).value

    def body(x, u):
        x_next = solve(rhs(x, u))
        return x_next, (x_next, out(x, u))

    _, (xs, ys) = jax.lax.scan(body, x0, us)
    ts = sys.dt * jnp.arange(us.shape[0] + 1)
    return LinearResponse(ts, jnp.concatenate([x0[None], xs]), ys)


def tangent(residual: Callable, x_next, x, u, *, dt, outputs: Callable | None = None,
            state_names: Sequence[str] | None = None, input_names: Sequence[str] | None = None,
            output_names: Sequence[str] | None = None) -> TangentSystem:
    """Matrix-free counterpart of :func:`linearize` (same arguments): a :class:`TangentSystem`.
    ``residual`` and ``outputs`` are held as fields: plain functions are static under
    ``eqx.filter_jit`` (pass the same object between calls, not a fresh lambda, to avoid
    recompiling), modules or ``jax.tree_util.Partial`` keep their arrays dynamic."""
    x_next = x if x_next is None else x_next
    dt = _check_dt(dt)
    xs, us, ys, h = _flat_problem(x, u, outputs, state_names, input_names, output_names)
    r_layout = _residual_layout(residual, x_next, x, u, xs)
    return TangentSystem(residual, h, False, xs.ravel(x_next), xs.ravel(x), us.ravel(u), dt, xs,
                         us, ys, r_layout)


def tangent_step(step: Callable, x, u, *, dt, outputs: Callable | None = None,
                 state_names: Sequence[str] | None = None,
                 input_names: Sequence[str] | None = None,
                 output_names: Sequence[str] | None = None) -> TangentSystem:
    """Matrix-free counterpart of :func:`linearize_step`."""
    dt = _check_dt(dt)
    xs, us, ys, h = _flat_problem(x, u, outputs, state_names, input_names, output_names)
    x0 = xs.ravel(x)
    return TangentSystem(step, h, True, x0, x0, us.ravel(u), dt, xs, us, ys, None)
