"""Discrete-time descriptor state space ``E x+ = A x + B u, y = C x + D u`` and its simulation.

All vectors are deviations from the operating point ``(x_op, u_op, y_op)`` the system was
linearized about; absolute values are ``states.unravel(x_op + dx)``. Time step ``dt`` (s).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from jaxtyping import Array, Float

from ._names import Layout, make_layout

__all__ = ["DescriptorStateSpace", "LinearResponse", "from_matrices"]


class LinearResponse(eqx.Module):
    """Response of a linear simulation: ``ts`` (N + 1,) s; ``x`` (N + 1, n) state deviations,
    the initial state first; ``y`` (N, p) output deviations ``C x_k + D u_k`` at ``ts[:-1]``
    (the convention of ``scipy.signal.dlsim``)."""

    ts: Float[Array, " t"]
    x: Float[Array, "t n"]
    y: Float[Array, "t1 p"]


class DescriptorStateSpace(eqx.Module):
    """``E x+ = A x + B u``, ``y = C x + D u``, time step ``dt`` (s).

    - ``E, A`` (n, n), ``B`` (n, m), ``C`` (p, n), ``D`` (p, m); ``dt`` () s.
    - ``x_op`` (n,), ``u_op`` (m,), ``y_op`` (p,): the operating point (flattened).
    - ``states``, ``inputs``, ``outputs``: :class:`Layout` (static) with the names of every
      entry (``states.names``) and the map between flat vectors and pytrees.
    """

    E: Float[Array, "n n"]
    A: Float[Array, "n n"]
    B: Float[Array, "n m"]
    C: Float[Array, "p n"]
    D: Float[Array, "p m"]
    dt: Float[Array, ""]
    x_op: Float[Array, " n"]
    u_op: Float[Array, " m"]
    y_op: Float[Array, " p"]
    states: Layout = eqx.field(static=True)
    inputs: Layout = eqx.field(static=True)
    outputs: Layout = eqx.field(static=True)

    def __check_init__(self):
        n, m, p = self.states.size, self.inputs.size, self.outputs.size
        want = {"E": (n, n), "A": (n, n), "B": (n, m), "C": (p, n), "D": (p, m), "dt": (),
                "x_op": (n,), "u_op": (m,), "y_op": (p,)}
        for name, shape in want.items():
            got = jnp.shape(getattr(self, name))
            if got != shape:
                raise ValueError(f"DescriptorStateSpace.{name} must have shape {shape} for "
                                 f"{n} states, {m} inputs and {p} outputs, got {got}.")

    @property
    def n_states(self) -> int:
        return self.states.size

    @property
    def n_inputs(self) -> int:
        return self.inputs.size

    @property
    def n_outputs(self) -> int:
        return self.outputs.size

    # -------------------------------------------------------------------------------------------
    def simulate(self, x0: Float[Array, " n"] | None, us: Float[Array, "N m"]) -> LinearResponse:
        """March ``E x+ = A x + B u`` over the inputs ``us`` (N, m) from ``x0`` (n,; None = 0),
        with ``E`` LU-factored once (``lax.scan``)."""
        return _simulate_dense(self, x0, us)

    def to_explicit(self) -> DescriptorStateSpace:
        """The explicit system ``x+ = E^-1 A x + E^-1 B u`` (E = I); needs an invertible E."""
        lu = jsl.lu_factor(self.E)
        a = jsl.lu_solve(lu, self.A)
        b = jsl.lu_solve(lu, self.B)
        return eqx.tree_at(lambda s: (s.E, s.A, s.B), self, (jnp.eye(self.n_states), a, b))

    def to_scipy(self):
        """``scipy.signal.dlti`` (explicit form ``E^-1 A, E^-1 B, C, D``, ``dt``)."""
        import scipy.signal

        ex = self.to_explicit()
        return scipy.signal.dlti(np.asarray(ex.A), np.asarray(ex.B), np.asarray(ex.C),
                                 np.asarray(ex.D), dt=float(self.dt))

    def to_control(self):
        """python-control ``StateSpace`` (discrete, explicit form) with the state, input and
        output names; raises ImportError when python-control is not installed."""
        try:
            import control
        except ImportError as err:  # pragma: no cover - optional dependency
            raise ImportError("DescriptorStateSpace.to_control needs python-control "
                              "(pip install control).") from err
        ex = self.to_explicit()
        return control.ss(np.asarray(ex.A), np.asarray(ex.B), np.asarray(ex.C),
                          np.asarray(ex.D), float(self.dt), states=list(self.states.names),
                          inputs=list(self.inputs.names), outputs=list(self.outputs.names))

    def select(self, *, inputs=None, outputs=None) -> DescriptorStateSpace:
        """The same system restricted to some inputs and/or outputs (names, wildcard patterns
        or index arrays, see :meth:`Layout.indices`)."""
        out = self
        if inputs is not None:
            idx = _as_indices(self.inputs, inputs)
            lay = _sub_layout(self.inputs, idx)
            out = eqx.tree_at(lambda s: (s.B, s.D, s.u_op), out,
                              (out.B[:, idx], out.D[:, idx], out.u_op[idx]))
            out = _replace_static(out, inputs=lay)
        if outputs is not None:
            idx = _as_indices(self.outputs, outputs)
            lay = _sub_layout(self.outputs, idx)
            out = eqx.tree_at(lambda s: (s.C, s.D, s.y_op), out,
                              (out.C[idx], out.D[idx], out.y_op[idx]))
            out = _replace_static(out, outputs=lay)
        return out


def _as_indices(layout: Layout, sel) -> np.ndarray:
    if isinstance(sel, np.ndarray | list | tuple) and len(sel) and not isinstance(sel[0], str):
        return np.asarray(sel, int)
    if isinstance(sel, list | tuple):
        return np.asarray([layout.index(n) for n in sel], int)
    idx = layout.indices(sel)
    if idx.size == 0:
        raise KeyError(f"no entry matches {sel!r}")
    return idx


def _sub_layout(layout: Layout, idx) -> Layout:
    names = [layout.names[i] for i in idx]
    return make_layout(jnp.zeros(len(names)), names=names)


def _replace_static(ss: DescriptorStateSpace, **kw) -> DescriptorStateSpace:
    fields = {k: getattr(ss, k) for k in ("E", "A", "B", "C", "D", "dt", "x_op", "u_op", "y_op",
                                          "states", "inputs", "outputs")}
    fields.update(kw)
    return DescriptorStateSpace(**fields)


def from_matrices(A, B, C, D, dt, E=None, *, state_names=None, input_names=None,
                  output_names=None) -> DescriptorStateSpace:
    """A :class:`DescriptorStateSpace` from matrices (``E`` default identity; operating point
    zero); names default to ``x[i]``, ``u[i]``, ``y[i]``."""
    A = jnp.asarray(A, jnp.float64)
    B = jnp.asarray(B, jnp.float64)
    C = jnp.asarray(C, jnp.float64)
    D = jnp.asarray(D, jnp.float64)
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    E = jnp.eye(n) if E is None else jnp.asarray(E, jnp.float64)
    return DescriptorStateSpace(
        E, A, B, C, D, jnp.asarray(dt, jnp.float64), jnp.zeros(n), jnp.zeros(m), jnp.zeros(p),
        make_layout(jnp.zeros(n), "x", state_names), make_layout(jnp.zeros(m), "u", input_names),
        make_layout(jnp.zeros(p), "y", output_names))


@eqx.filter_jit
def _simulate_dense(ss: DescriptorStateSpace, x0, us) -> LinearResponse:
    us = jnp.asarray(us)
    if us.ndim != 2 or us.shape[1] != ss.n_inputs:
        raise ValueError(f"simulate: us must have shape (n_steps, {ss.n_inputs}), got "
                         f"{us.shape}.")
    x0 = jnp.zeros(ss.n_states) if x0 is None else jnp.asarray(x0)
    lu = jsl.lu_factor(ss.E)

    def body(x, u):
        x_next = jsl.lu_solve(lu, ss.A @ x + ss.B @ u)
        return x_next, (x_next, ss.C @ x + ss.D @ u)

    _, (xs, ys) = jax.lax.scan(body, x0, us)
    ts = ss.dt * jnp.arange(us.shape[0] + 1)
    return LinearResponse(ts, jnp.concatenate([x0[None], xs]), ys)
