"""Steady vortex-lattice solution on a fixed wake whose rows carry the trailing-edge circulation,
and steady rigid aerodynamics of a set of surfaces at an angle of attack."""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._jit import jit_entry
from ._flow import FlowConditions
from ._lattice import panel_areas, ring_vertices, validate_lattice, validate_velocities
from ._loads import UVLMLoads, lift_drag_directions
from ._system import (
    flatten,
    lattice_data,
    loads_and_velocities,
    noncirculatory_wash,
    solve,
    steady_influence_matrix,
    steady_system,
    unflatten,
)
from ._wake import straight_wake


def steady_circulation(data, flow, t, wake_vertices_a, core_radius, chunk_size=None):
    """Bound circulations (tuple of (M, N)) with every wake row at its strip's TE circulation."""
    a = steady_influence_matrix(data, wake_vertices_a, core_radius, chunk_size)
    return unflatten(data, solve(a, -noncirculatory_wash(data, flow, t)))


def _horseshoe(ring_vertices_a, direction_a, length):
    d = jnp.asarray(direction_a, jnp.float64)
    d = d / jnp.linalg.norm(d)
    return tuple(straight_wake(r[-1], d, jnp.asarray(length), 1) for r in ring_vertices_a)


def horseshoe_wake(lattice, direction_a, length):
    """One-row wakes from each trailing edge along ``direction_a`` (3,) over ``length`` (m):
    with the trailing-edge circulation on that row, equivalent to horseshoe vortices."""
    return _horseshoe(tuple(ring_vertices(s.vertices_a) for s in validate_lattice(lattice)),
                      direction_a, length)


@jit_entry
def steady_solve(lattice, flow: FlowConditions, rho, *, wake_vertices_a=None,
                 lattice_velocity_a=None, wake_length=None, core_radius=1e-6,
                 moment_point_a=None, t=0.0, chunk_size: int | None = None):
    """Steady circulation and loads on ``lattice`` in ``flow``.

    Args:
        wake_vertices_a: tuple of ``(M_wake+1, N+1, 3)`` fixed wake grids (m, A); default a
            horseshoe wake along the free stream ``u_inf_a - v_a`` of length ``wake_length``
            (default 1000 times the largest lattice extent).
        lattice_velocity_a: steady vertex velocities (m/s), normally None.
        chunk_size: static; targets per Biot-Savart block, None (default) = automatic (one
            dense block below 2^20 target-segment pairs).
    Returns: ``(circulation tuple of (M, N), wake_circulation tuple of (M_wake, N),
        wake_vertices_a, UVLMLoads)``.
    """
    lattice = validate_lattice(lattice)
    vel = validate_velocities(lattice, lattice_velocity_a)
    data = lattice_data(lattice, vel)
    t = jnp.asarray(t, jnp.float64)
    if wake_vertices_a is None:
        if wake_length is None:
            ext = jnp.max(jnp.stack([jnp.max(jnp.abs(s.vertices_a)) for s in lattice]))
            wake_length = 1000.0 * jnp.maximum(ext, 1.0)
        wake_vertices_a = _horseshoe(tuple(g.ring_vertices_a for g in data.geometry),
                                     flow.u_inf_a - flow.v_a, wake_length)
    wake_vertices_a = tuple(wake_vertices_a)
    system = steady_system(data, wake_vertices_a)
    gam = steady_circulation(data, flow, t, wake_vertices_a, core_radius, chunk_size)
    wgam = tuple(jnp.broadcast_to(g[-1], (w.shape[0] - 1, g.shape[1]))
                 for g, w in zip(gam, wake_vertices_a, strict=True))
    mp = jnp.zeros(3) if moment_point_a is None else jnp.asarray(moment_point_a, jnp.float64)
    zeros = tuple(jnp.zeros_like(g) for g in gam)
    loads, _ = loads_and_velocities(data, flow, t, jnp.asarray(rho, jnp.float64), gam, zeros,
                                    tuple(g[-1] for g in gam), (system,), (flatten(gam),),
                                    jnp.zeros((0, 3)), core_radius, mp, chunk_size)
    return gam, wgam, wake_vertices_a, loads


class SteadyAeroResult(eqx.Module):
    """Steady rigid aerodynamics (forces in A unless named lift/drag).

    cl, cdi: lift and induced-drag coefficients on ``reference_area``; lift_n, drag_n (N);
    force_a, moment_a (N, N m about ``moment_point_a``); surface_lift_n, surface_drag_n (S,);
    reference_area (m^2); circulation: tuple of (M, N); loads: the :class:`UVLMLoads`.
    """

    cl: Float[Array, ""]  # noqa: F722
    cdi: Float[Array, ""]  # noqa: F722
    lift_n: Float[Array, ""]  # noqa: F722
    drag_n: Float[Array, ""]  # noqa: F722
    force_a: Float[Array, "3"]
    moment_a: Float[Array, "3"]
    surface_lift_n: Float[Array, " s"]  # noqa: F722
    surface_drag_n: Float[Array, " s"]  # noqa: F722
    reference_area: Float[Array, ""]  # noqa: F722
    circulation: tuple
    loads: UVLMLoads


@jit_entry
def steady_aero(surfaces, u_inf, alpha, rho, *, beta=0.0, reference_area=None,
                moment_point_a=None, core_radius=1e-6, wake_length=None,
                chunk_size: int | None = None) -> SteadyAeroResult:
    """Steady rigid aerodynamics at angle of attack ``alpha`` (rad) and sideslip ``beta`` (rad).

    The free stream in A is ``u_inf * (cos alpha cos beta, sin beta, sin alpha cos beta)``
    (m/s); wakes are horseshoes
    along it. ``reference_area`` defaults to the planform area of the modelled surfaces (the
    lattice itself, without mirror images: for a mirrored semi-wing the coefficients are those
    of the whole wing). Lift is normal to the free stream in the x_a-z_a plane; drag along it.
    """
    lattice = validate_lattice(surfaces)
    alpha = jnp.asarray(alpha, jnp.float64)
    beta = jnp.asarray(beta, jnp.float64)
    u_inf = jnp.asarray(u_inf, jnp.float64)
    rho = jnp.asarray(rho, jnp.float64)
    u_a = u_inf * jnp.stack([jnp.cos(alpha) * jnp.cos(beta), jnp.sin(beta),
                             jnp.sin(alpha) * jnp.cos(beta)])
    flow = FlowConditions(u_a)
    gam, _, _, loads = steady_solve(lattice, flow, rho, wake_length=wake_length,
                                    core_radius=core_radius, moment_point_a=moment_point_a,
                                    chunk_size=chunk_size)
    if reference_area is None:
        reference_area = sum(jnp.sum(panel_areas(s.vertices_a)) for s in lattice)
    s_ref = jnp.asarray(reference_area, jnp.float64)
    q = 0.5 * rho * u_inf**2
    e_l, e_d = lift_drag_directions(u_a)
    return SteadyAeroResult(
        cl=loads.lift / (q * s_ref), cdi=loads.drag / (q * s_ref), lift_n=loads.lift,
        drag_n=loads.drag, force_a=loads.force_a, moment_a=loads.moment_a,
        surface_lift_n=loads.surface_force_a @ e_l, surface_drag_n=loads.surface_force_a @ e_d,
        reference_area=s_ref, circulation=gam, loads=loads)
