"""Lattice-level assembly shared by the steady and unsteady solvers.

Unknowns are the bound ring circulations of all surfaces, flattened surface by surface
(row-major ``(M, N)`` each). The non-penetration condition at the collocation points reads
``A_cb Gamma_b + A_cw Gamma_w + w = 0`` (seed Eq. 1), with ``w`` the normal component of the
non-circulatory velocity (air relative to A, minus lattice motion).
"""

from typing import NamedTuple

import jax.numpy as jnp
import lineax as lx

from ._influence import lattice_velocity_induced, ring_influence
from ._lattice import RingGeometry, collocation_points, ring_geometry, ring_vertices
from ._loads import assemble_loads, panel_loads, segment_geometry, surface_segment_strengths


class LatticeData(NamedTuple):
    """Per-surface ring geometry and velocities (tuples over surfaces)."""

    geometry: tuple  # RingGeometry per surface
    ring_velocity_a: tuple  # (M+1, N+1, 3)
    collocation_velocity_a: tuple  # (M, N, 3)
    mirrors: tuple  # static bools


def lattice_data(lattice, lattice_velocity_a) -> LatticeData:
    geoms = tuple(ring_geometry(s) for s in lattice)
    rv = tuple(ring_vertices(v) for v in lattice_velocity_a)
    cv = tuple(collocation_points(v) for v in lattice_velocity_a)
    return LatticeData(geoms, rv, cv, tuple(s.mirror for s in lattice))


def _flat_colloc(data: LatticeData):
    pts = jnp.concatenate([g.collocation_a.reshape(-1, 3) for g in data.geometry])
    nrm = jnp.concatenate([g.normal_a.reshape(-1, 3) for g in data.geometry])
    return pts, nrm


def bound_influence_matrix(data: LatticeData, core_radius, chunk_size=32):
    """``A_cb`` (K, K): normal wash at every collocation point of every unit bound ring."""
    pts, nrm = _flat_colloc(data)
    cols = [ring_influence(pts, nrm, g.ring_vertices_a, core_radius, mir, chunk_size)
            .reshape(pts.shape[0], -1) for g, mir in zip(data.geometry, data.mirrors, strict=True)]
    return jnp.concatenate(cols, axis=1)


def wake_influence_matrix(data: LatticeData, wake_vertices_a, core_radius, chunk_size=32):
    """``A_cw`` (K, sum M_wake N): normal wash at the collocation points of unit wake rings."""
    pts, nrm = _flat_colloc(data)
    cols = [ring_influence(pts, nrm, w, core_radius, mir, chunk_size).reshape(pts.shape[0], -1)
            for w, mir in zip(wake_vertices_a, data.mirrors, strict=True)]
    return jnp.concatenate(cols, axis=1)


def steady_wake_matrix(data: LatticeData, wake_vertices_a, core_radius, chunk_size=32):
    """Influence of wakes whose rows all carry their strip's trailing-edge circulation, added to
    the trailing-edge columns of ``A_cb`` (K, K)."""
    pts, nrm = _flat_colloc(data)
    blocks = []
    for g, w, mir in zip(data.geometry, wake_vertices_a, data.mirrors, strict=True):
        m, n = g.collocation_a.shape[:2]
        strip = ring_influence(pts, nrm, w, core_radius, mir, chunk_size).sum(axis=1)  # (K, N)
        blk = jnp.zeros((pts.shape[0], m, n), pts.dtype).at[:, m - 1, :].set(strip)
        blocks.append(blk.reshape(pts.shape[0], -1))
    return jnp.concatenate(blocks, axis=1)


def noncirculatory_wash(data: LatticeData, flow, t):
    """``w`` (K,): (air velocity relative to A - lattice velocity) . normal at collocation."""
    out = []
    for g, cv in zip(data.geometry, data.collocation_velocity_a, strict=True):
        u = flow(g.collocation_a, t) - cv
        out.append(jnp.sum(u * g.normal_a, axis=-1).reshape(-1))
    return jnp.concatenate(out)


def wake_wash(data: LatticeData, wake_vertices_a, wake_circulation, core_radius, chunk_size=32):
    """Normal wash (K,) at the collocation points induced by the wakes' known circulation."""
    pts, nrm = _flat_colloc(data)
    u = lattice_velocity_induced(pts, wake_vertices_a, wake_circulation, data.mirrors,
                                 core_radius, chunk_size)
    return jnp.sum(u * nrm, axis=-1)


def solve(a, rhs):
    """LU solve of the non-penetration system (lineax; differentiable)."""
    return lx.linear_solve(lx.MatrixLinearOperator(a), rhs, solver=lx.LU()).value


def unflatten(data: LatticeData, flat):
    out, k = [], 0
    for g in data.geometry:
        m, n = g.collocation_a.shape[:2]
        out.append(flat[k:k + m * n].reshape(m, n))
        k += m * n
    return tuple(out)


def loads_and_velocities(data: LatticeData, flow, t, rho, circulation, circulation_dot,
                         wake_vertices_a, wake_circulation, extra_points, core_radius,
                         moment_point_a, chunk_size=32):
    """Loads on the lattice and total velocity (air + induced) at ``extra_points`` (P, 3).

    One pass over all vortex grids serves both the segment midpoints (loads) and the extra
    targets (free-wake vertices), so a free-wake step evaluates each source once.
    """
    segs, targets = [], []
    for g in data.geometry:
        span_seg, chord_seg = segment_geometry(g.ring_vertices_a)
        segs.append((span_seg, chord_seg))
        targets += [span_seg[0].reshape(-1, 3), chord_seg[0].reshape(-1, 3)]
    targets.append(extra_points)
    pts = jnp.concatenate(targets)
    grids = tuple(g.ring_vertices_a for g in data.geometry) + tuple(wake_vertices_a)
    gams = tuple(circulation) + tuple(wake_circulation)
    u = lattice_velocity_induced(pts, grids, gams, data.mirrors * 2, core_radius, chunk_size)
    u = u + flow(pts, t)
    forces, points, k = [], [], 0
    for g, rv, (span_seg, chord_seg), gam, gdot, gw in zip(
            data.geometry, data.ring_velocity_a, segs, circulation, circulation_dot,
            wake_circulation, strict=True):
        ns, nc = span_seg[0].shape[0] * span_seg[0].shape[1], chord_seg[0].shape[0] * \
            chord_seg[0].shape[1]
        v_span = u[k:k + ns].reshape(span_seg[0].shape) - 0.5 * (rv[:, :-1] + rv[:, 1:])
        k += ns
        v_chord = u[k:k + nc].reshape(chord_seg[0].shape) - 0.5 * (rv[:-1] + rv[1:])
        k += nc
        s_span, s_chord = surface_segment_strengths(gam, gw[0])
        f, p = panel_loads(rho, s_span, s_chord, span_seg, chord_seg, v_span, v_chord, gdot,
                           g.area, g.normal_a)
        forces.append(f)
        points.append(p)
    u_ref = flow.u_inf_a - flow.v_a
    loads = assemble_loads(forces, points, u_ref, moment_point_a)
    return loads, u[k:]


__all__ = ["LatticeData", "RingGeometry"]
