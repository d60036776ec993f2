"""Induced velocities of vortex-ring grids and aerodynamic influence matrices, evaluated in blocks.

A ring grid ``(P+1, Q+1, 3)`` with ring circulations ``(P, Q)`` is a set of spanwise segments
``(i, j) -> (i, j+1)`` of strength ``G[i, j] - G[i-1, j]`` and chordwise segments
``(i, j) -> (i+1, j)`` of strength ``G[i, j-1] - G[i, j]`` (zero beyond the edges); each shared
segment is evaluated once, and target-to-vertex distances are shared by the segments meeting at a
vertex. Targets are processed in chunks (``lax.map`` with ``batch_size``, rematerialised in
reverse mode) so memory is ``O(chunk * vertices)`` however long the wake.

Mirror images about y = 0 (a reflection ``R = diag(1, -1, 1)``): the image of a vortex system
induces ``R u(R p)`` at ``p``, so images are evaluated at reflected targets with the same grid.
"""

import jax
import jax.numpy as jnp

from ._biot_savart import segment_velocity_from_relative, unit_vectors

_REFLECT = jnp.array([1.0, -1.0, 1.0])


def segment_strengths(circulation):
    """(spanwise (P+1, Q), chordwise (P, Q+1)) segment strengths of ring circulations (P, Q)."""
    g = circulation
    zr = jnp.zeros((1, g.shape[1]), g.dtype)
    zc = jnp.zeros((g.shape[0], 1), g.dtype)
    span = jnp.concatenate([g, zr], 0) - jnp.concatenate([zr, g], 0)
    chord = jnp.concatenate([zc, g], 1) - jnp.concatenate([g, zc], 1)
    return span, chord


def _unit_segment_velocities(points, grid, core_radius):
    """Velocities per unit strength of all grid segments at ``points`` (T, 3).

    Returns (spanwise (T, P+1, Q, 3), chordwise (T, P, Q+1, 3)).
    """
    r = points[:, None, None, :] - grid[None]  # (T, P+1, Q+1, 3)
    e = unit_vectors(r)
    r0_span = grid[:, 1:] - grid[:, :-1]
    r0_chord = grid[1:] - grid[:-1]
    u_span = segment_velocity_from_relative(r[:, :, :-1], r[:, :, 1:], e[:, :, :-1],
                                            e[:, :, 1:], r0_span[None], core_radius)
    u_chord = segment_velocity_from_relative(r[:, :-1], r[:, 1:], e[:, :-1], e[:, 1:],
                                             r0_chord[None], core_radius)
    return u_span, u_chord


def _chunked(fn, points, chunk_size):
    """Apply ``fn`` (T, 3) -> (T, ...) over target chunks with bounded memory."""
    t = points.shape[0]
    if t <= chunk_size:
        return fn(points)
    f = jax.checkpoint(lambda p: fn(p[None])[0])
    return jax.lax.map(f, points, batch_size=chunk_size)


def segment_grid_velocity(points, grid, s_span, s_chord, core_radius, chunk_size=32):
    """Velocity (T, 3) at ``points`` (T, 3) of a grid's segments with given strengths
    (spanwise (P+1, Q), chordwise (P, Q+1))."""

    def fn(p):
        u_span, u_chord = _unit_segment_velocities(p, grid, core_radius)
        return (jnp.einsum("tpqk,pq->tk", u_span, s_span)
                + jnp.einsum("tpqk,pq->tk", u_chord, s_chord))

    return _chunked(fn, points, chunk_size)


def segment_grid_velocity_mirrored(points, grid, s_span, s_chord, core_radius, mirror,
                                   chunk_size=32):
    """:func:`segment_grid_velocity` plus, if ``mirror``, the image about y = 0."""
    u = segment_grid_velocity(points, grid, s_span, s_chord, core_radius, chunk_size)
    if mirror:
        u = u + _REFLECT * segment_grid_velocity(points * _REFLECT, grid, s_span, s_chord,
                                                 core_radius, chunk_size)
    return u


def grid_velocity(points, grid, circulation, core_radius, chunk_size=32):
    """Velocity (T, 3) induced at ``points`` (T, 3) by a ring grid with ring circulations."""
    s_span, s_chord = segment_strengths(circulation)
    return segment_grid_velocity(points, grid, s_span, s_chord, core_radius, chunk_size)


def grid_velocity_mirrored(points, grid, circulation, core_radius, mirror, chunk_size=32):
    """:func:`grid_velocity` plus, if ``mirror``, the image about y = 0."""
    s_span, s_chord = segment_strengths(circulation)
    return segment_grid_velocity_mirrored(points, grid, s_span, s_chord, core_radius, mirror,
                                          chunk_size)


def ring_influence(points, normals, grid, core_radius, mirror=False, chunk_size=32):
    """Normal wash (T, P, Q) at ``points`` along ``normals`` (T, 3) of unit-circulation rings."""

    def fn_one(p, nrm, reflect):
        pp = p * _REFLECT if reflect else p
        u_span, u_chord = _unit_segment_velocities(pp, grid, core_radius)
        u_ring = (u_span[:, :-1] - u_span[:, 1:] + u_chord[:, :, 1:] - u_chord[:, :, :-1])
        if reflect:
            u_ring = u_ring * _REFLECT
        return jnp.einsum("tpqk,tk->tpq", u_ring, nrm)

    def fn(pn):
        p, nrm = pn[:, :3], pn[:, 3:]
        out = fn_one(p, nrm, False)
        if mirror:
            out = out + fn_one(p, nrm, True)
        return out

    return _chunked(fn, jnp.concatenate([points, normals], axis=1), chunk_size)


def lattice_velocity_induced(points, grids, circulations, mirrors, core_radius, chunk_size=32):
    """Velocity (T, 3) at ``points`` induced by several ring grids (bound and wake)."""
    u = jnp.zeros_like(points)
    for grid, gam, mir in zip(grids, circulations, mirrors, strict=True):
        u = u + grid_velocity_mirrored(points, grid, gam, core_radius, mir, chunk_size)
    return u
