"""Fixed-size wake buffer: shedding, convection strategies and truncation (no dynamic shapes).

A wake of one surface holds ``M_wake`` rows of rings: vertices ``(M_wake+1, N+1, 3)`` in A and
circulations ``(M_wake, N)``. Row 0 is attached to the trailing edge of the ring lattice. Each
step the rows shift by one (the oldest is dropped: truncation), the new row 0 takes the
trailing-edge ring's circulation of the previous step (Kutta condition / Kelvin's theorem) and the
old vertices move by ``dt`` times their convection velocity.

Far-wake closure (optional, ``far_wake``): the last row's downstream edge is pushed far away
along the reference relative wind, so the last row is a semi-infinite horseshoe carrying the
oldest kept circulation. Truncation then no longer leaves a starting vortex ``M_wake U dt``
behind the trailing edge, whose induced velocity is felt by surfaces downstream (a tail one
wake length behind the wing sees it fully), and the steady solution on the wake buffer equals
the steady horseshoe solution.
"""

import equinox as eqx
import jax.numpy as jnp


class WakeConvection(eqx.Module):
    """Strategy for the wake geometry (subclasses below)."""


class PrescribedWake(WakeConvection):
    """Wake vertices convect with the non-circulatory air velocity (free stream, body motion, gust
    field), without the vortex-induced part."""


class FreeWake(WakeConvection):
    """Force-free wake: air velocity plus the velocity induced by all bound and wake vortices.

    ``order``: static; 1 = explicit Euler, 2 = second-order Adams-Bashforth (Euler on a row's
    first step).
    """

    order: int = eqx.field(static=True, default=1)

    def __check_init__(self):
        if self.order not in (1, 2):
            raise ValueError(f"FreeWake.order must be 1 (Euler) or 2 (Adams-Bashforth 2); got "
                             f"{self.order}.")


class FrozenWake(WakeConvection):
    """Wake vertex positions held fixed (frozen aerodynamic geometry for linearisation) except
    the first row, which stays on the trailing edge; the circulations convect row by row.

    Meant for linearisation about a steady state: the wake's shape is not a state, but the
    Kutta condition keeps the shed vortex on the (moving) trailing edge, as in SHARPy's linear
    UVLM (whose wake derivatives act through the bound trailing-edge vertices only). A
    detached first row, fixed while the trailing edge moves, would leave a bound and a wake
    vortex of nearly equal strength a small distance apart, inside the vortex core: a
    nonlinear step from a kicked structure then did not converge (its strong coupling left
    3.5e-5 m after 40 passes on the small HALE; 7e-18 m attached). In a nonlinear march of a
    lifting surface that deforms a lot the frozen shape is still only an approximation: use
    the prescribed or free wake there."""


def shift_rows(new_row0, rows):
    """Prepend ``new_row0`` (shape of ``rows[0]``) and drop the oldest row of ``rows``."""
    return jnp.concatenate([new_row0[None], rows[:-1]], axis=0)


def close_far_wake(wake_vertices_a, direction_a, length):
    """Move the last vertex row of ``wake_vertices_a`` (M_wake+1, N+1, 3) to ``length`` (m, array
    or (N+1,)) beyond the row before it, along the unit vector of ``direction_a`` (3,)."""
    e = direction_a / jnp.linalg.norm(direction_a)
    length = jnp.broadcast_to(length, wake_vertices_a.shape[1:2])
    return wake_vertices_a.at[-1].set(wake_vertices_a[-2] + length[:, None] * e)


def straight_wake(trailing_edge_a, velocity_a, dt, m_wake):
    """Wake vertices ``(m_wake+1, N+1, 3)``: the trailing edge plus k dt velocity, k = 0..m_wake.

    ``velocity_a``: (N+1, 3) or (3,) convection velocity (m/s in A); ``dt`` (s).
    """
    k = jnp.arange(m_wake + 1, dtype=trailing_edge_a.dtype)
    return trailing_edge_a[None] + (k * dt)[:, None, None] * jnp.broadcast_to(
        velocity_a, trailing_edge_a.shape)[None]
