"""Gust input sequences for a linear model with gust inputs (``linearize_coupled(gust=True)``).

The linear model's gust inputs are the air velocities (m/s, G) at the collocation points of the
frozen equilibrium lattice at ``t + dt`` of each step. :func:`gust_inputs` evaluates a gust field
(any :mod:`jaxsharp.gust` field, or a pure ``field(x_g, t)``) there along the reference motion:
the equilibrium collocation points, carried in G by the operating point's flight velocity
``C_ga v_a`` (free flight) or fixed (clamped wing; a convecting field moves by itself).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._coupled import _surface_keys, gust_input_names

__all__ = ["collocation_points_g", "gust_inputs"]


def collocation_points_g(model, state) -> dict:
    """Collocation points (m, G) of ``model``'s lattice at coupled ``state``: a dict over
    surfaces (the keys of the gust inputs) of ``(M, N, 3)`` arrays."""
    from ..coupled import flow_conditions, lattice
    from ..uvlm import lattice_data, validate_lattice, validate_velocities

    b = state.beam
    lat, vel = lattice(model, b.q, b.q_dot, state.controls)
    lat = validate_lattice(lat)
    data = lattice_data(lat, validate_velocities(lat, vel))
    flow = flow_conditions(model, b, jnp.zeros(3), None)  # the attitude and origin of A in G
    return {k: flow.origin_g + g.collocation_a @ flow.c_ga.T
            for k, g in zip(_surface_keys(model), data.geometry, strict=True)}

def gust_inputs(system, model, state, field, n_steps: int) -> Float[Array, "N m"]:
    """Input sequence ``(n_steps, system.n_inputs)`` of a gust ``field`` for ``system`` (a
    :class:`DescriptorStateSpace` from :func:`linearize_coupled` with ``gust=True`` at ``state``,
    or one of its :meth:`~DescriptorStateSpace.select` ions keeping the gust inputs).

    Row ``k`` (the input of the step from ``t_k`` to ``t_k + dt``, ``t_k = t_0 + k dt``,
    ``t_0 = state.aero.time``) holds ``field(x_g(t_k + dt), t_k + dt)`` at every collocation point,
    ``x_g(t) = x_g(t_0) + (t - t_0) C_ga v_a`` (:func:`collocation_points_g`; the reference
    flight path); all other inputs are zero (deviations from the operating point).
    """
    n_steps = int(n_steps)
    names = gust_input_names(model)
    where = {n: i for i, n in enumerate(system.inputs.names)}
    missing = [n for n in names if n not in where]
    if missing:
        raise ValueError("gust_inputs: the system has no gust inputs "
                         f"(e.g. {missing[0]!r}); linearize with gust=True.")
    cols = np.array([where[n] for n in names], int)
    pts = collocation_points_g(model, state)
    keys = sorted(pts)  # the gust inputs' (sorted-key) order
    flat = jnp.concatenate([pts[k].reshape(-1, 3) for k in keys])  # (K, 3)
    from ..coupled import flow_conditions

    flow = flow_conditions(model, state.beam, jnp.zeros(3), None)
    v_g = flow.c_ga @ flow.v_a  # reference flight velocity in G (zero for a clamped model)
    t0 = state.aero.time
    dt = system.dt

    def row(k):
        t = t0 + (k + 1) * dt
        return field(flat + (t - t0) * v_g, t).reshape(-1)  # (K*3,) point-major, as the names

    g = jax.vmap(row)(jnp.arange(n_steps))
    return jnp.zeros((n_steps, system.n_inputs)).at[:, cols].set(g)
