"""Input time histories for manoeuvres: elevator (or any control) doublets and steps.

Each returns values at the times ``t`` (s, any shape), as a pure JAX function, so it can build
the ``controls`` history of :func:`~jaxsharp.coupled.coupled_simulate` (evaluated at ``t + dt``
for every step) or be differentiated with respect to its amplitude and timing.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["doublet", "step_input"]


def step_input(t, amplitude, start):
    """``amplitude`` for ``t >= start`` (s), 0 before."""
    t = jnp.asarray(t, jnp.float64)
    return jnp.where(t >= start, amplitude, 0.0) * jnp.ones_like(t)


def doublet(t, amplitude, start, duration):
    """A doublet: ``+amplitude`` on ``[start, start + duration/2)``, ``-amplitude`` on
    ``[start + duration/2, start + duration)``, 0 elsewhere (times in s)."""
    if isinstance(duration, int | float) and not duration > 0:
        raise ValueError(f"doublet: duration must be > 0 s, got {duration}.")
    t = jnp.asarray(t, jnp.float64)
    mid = start + 0.5 * duration
    return (step_input(t, amplitude, start) - 2.0 * step_input(t, amplitude, mid)
            + step_input(t, amplitude, start + duration))
