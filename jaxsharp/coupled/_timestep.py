"""The convective time step of a model: the air crosses one chordwise panel per step."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ._model import AeroelasticModel

__all__ = ["panel_length", "panel_dt"]


def panel_length(model: AeroelasticModel) -> Float[Array, ""]:
    """Length (m) of one chordwise panel of the main (first) surface, ``c / M``: ``c`` its
    largest chord (the extent along x_a of the reference offsets ``offsets_a`` (M+1, N+1, 3) at
    any spanwise station), ``M`` its chordwise panels. Pure jax (the model's arrays may be
    traced); the panel count is static."""
    if not model.surfaces:
        raise ValueError(f"panel_length: model '{model.name}' has no lifting surface (its first "
                         "surface sets the chordwise panel length).")
    offsets_a = model.surfaces[0].offsets_a
    return jnp.max(jnp.ptp(offsets_a[..., 0], axis=0)) / (offsets_a.shape[0] - 1)


def panel_dt(model: AeroelasticModel, u_inf) -> Float[Array, ""]:
    """Time step (s) in which air at ``u_inf`` (m/s) crosses one chordwise panel of the main
    (first) surface, :func:`panel_length` ``/ u_inf``: ``U dt = c / M``, the wake rows as long
    as the bound panels.

    Pure jax: ``u_inf`` and the model's arrays may be traced (jit, vmap, grad).
    """
    return panel_length(model) / jnp.asarray(u_inf, jnp.float64)
