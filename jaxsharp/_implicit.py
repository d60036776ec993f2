"""Derivatives of a root by the implicit function theorem (shared by every Newton solve).

``implicit_root(solve, residual, inputs, linear_solver)`` returns ``solve(inputs) = (x, aux)``,
where ``x`` is a root of ``residual(x, aux, inputs) = 0``. Its tangent along the tangents of the
array leaves of ``inputs`` is ``x_dot = -(dR/dx)^-1 (dR/dinputs . inputs_dot)``, one lineax solve
with ``dR/dx`` as a matrix-free Jacobian operator at the root: the iterations of ``solve`` are
never differentiated. ``aux`` (iteration counts, flags) has zero tangents. Reverse mode
transposes that solve (lineax), and the rule applies again to its own output, so derivatives of
any order are those of the root.

``solve`` and ``residual`` must be global functions (they are static arguments of a custom
derivative rule: a closure over traced arrays would leak them).
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import lineax as lx

__all__ = ["implicit_root"]


def implicit_root(solve: Callable, residual: Callable, inputs,
                  linear_solver: lx.AbstractLinearSolver):
    """``solve(inputs) -> (x, aux)`` with ``x`` differentiated implicitly (module docstring)."""
    return _root(solve, residual, inputs, linear_solver)


@eqx.filter_custom_jvp
def _root(solve, residual, inputs, linear_solver):
    return solve(inputs)


def _residual_in_x(x, args):
    residual, aux, inputs = args
    return residual(x, aux, inputs)


@_root.def_jvp
def _root_jvp(primals, tangents):
    solve, residual, inputs, linear_solver = primals
    t_inputs = tangents[2]
    x, aux = _root(solve, residual, inputs, linear_solver)
    no_aux_tangent = jax.tree_util.tree_map(lambda _: None, aux)
    _, rhs = eqx.filter_jvp(lambda inp: residual(x, aux, inp), (inputs,), (t_inputs,))
    if rhs is None:  # no input carries a tangent
        return (x, aux), (None, no_aux_tangent)
    operator = lx.JacobianLinearOperator(_residual_in_x, x, (residual, aux, inputs))
    x_dot = -lx.linear_solve(operator, rhs, linear_solver).value
    return (x, aux), (x_dot, no_aux_tangent)
