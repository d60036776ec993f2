"""Induced velocities and aerodynamic influence matrices of vortex-segment systems, in one block.

Every vortex grid (bound rings, wakes, their mirror images) is flattened into one list of straight
segments ``start -> end`` (a :class:`SegmentSystem`), whose strengths are differences of entries
of one circulation vector: ``sigma_s = G[plus_s] - G[minus_s]`` (static indices; index ``n`` is a
zero). A ring grid ``(P+1, Q+1, 3)`` with ring circulations ``(P, Q)`` gives spanwise segments
``(i, j) -> (i, j+1)`` of strength ``G[i, j] - G[i-1, j]`` and chordwise segments
``(i, j) -> (i+1, j)`` of strength ``G[i, j-1] - G[i, j]`` (zero beyond the edges): each shared
segment is evaluated once, and segments whose two indices coincide (exactly zero strength, e.g.
the inner spanwise lines of a steady wake) are dropped.

All (targets x segments) pairs are evaluated as one dense, fused block. Only above
:data:`PAIR_BUDGET` pairs are the targets split into equal chunks (``lax.map`` over a padded
``(chunks, chunk, ...)`` array, rematerialised in reverse mode), so memory stays bounded however
long the wake while small lattices compile to a single block.

Mirror images about y = 0 (a reflection ``R = diag(1, -1, 1)``): the image of a segment
``a -> b`` induces ``R u(R p; a, b) = u(p; R b, R a)`` at ``p``, so it is the extra segment
``R b -> R a`` with the same strength.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._biot_savart import segment_velocity_pairs

_REFLECT = np.array([1.0, -1.0, 1.0])  # numpy: importing jaxsharp creates no JAX array
PAIR_BUDGET = 2**20  # target-segment pairs evaluated in one block before chunking the targets


class SegmentSystem(NamedTuple):
    """Flat list of vortex segments (A frame, m) with static strength indices.

    start, end: ``(S, 3)``; plus, minus: ``(S,)`` numpy int arrays into a circulation vector of
    length ``n`` extended by one zero (index ``n``).
    """

    start: jax.Array
    end: jax.Array
    plus: np.ndarray
    minus: np.ndarray
    n: int

    @property
    def size(self) -> int:
        return int(self.plus.shape[0])

    def strengths(self, circulation):
        """Segment strengths (S,) from the circulation vector (n,)."""
        g = jnp.concatenate([jnp.reshape(circulation, (-1,)),
                             jnp.zeros((1,), jnp.result_type(circulation))])
        return g[self.plus] - g[self.minus]


def grid_segments(grid):
    """Start and end points (S, 3) of a grid's spanwise then chordwise segments (row-major)."""
    span_a, span_b = grid[:, :-1], grid[:, 1:]
    chord_a, chord_b = grid[:-1], grid[1:]
    return (jnp.concatenate([span_a.reshape(-1, 3), chord_a.reshape(-1, 3)]),
            jnp.concatenate([span_b.reshape(-1, 3), chord_b.reshape(-1, 3)]))


def grid_indices(ring_index, zero):
    """Strength indices (plus, minus) of a grid's segments for ring indices ``(P, Q)`` (numpy)."""
    ri = np.asarray(ring_index)
    p, q = ri.shape
    zr = np.full((1, q), zero)
    zc = np.full((p, 1), zero)
    span_plus = np.concatenate([ri, zr], 0)  # (P+1, Q)
    span_minus = np.concatenate([zr, ri], 0)
    chord_plus = np.concatenate([zc, ri], 1)  # (P, Q+1)
    chord_minus = np.concatenate([ri, zc], 1)
    return (np.concatenate([span_plus.ravel(), chord_plus.ravel()]),
            np.concatenate([span_minus.ravel(), chord_minus.ravel()]))


def build_system(grids, ring_indices, mirrors, n) -> SegmentSystem:
    """One :class:`SegmentSystem` from ring grids ``(P+1, Q+1, 3)``, their ring indices
    ``(P, Q)`` into a circulation vector of length ``n`` and static mirror flags."""
    starts, ends, plus, minus = [], [], [], []
    for grid, ri, mir in zip(grids, ring_indices, mirrors, strict=True):
        a, b = grid_segments(grid)
        ip, im = grid_indices(ri, n)
        keep = ip != im  # exactly zero strength otherwise
        if not np.all(keep):
            a, b, ip, im = a[keep], b[keep], ip[keep], im[keep]
        starts.append(a)
        ends.append(b)
        plus.append(ip)
        minus.append(im)
        if mir:
            starts.append(b * _REFLECT)
            ends.append(a * _REFLECT)
            plus.append(ip)
            minus.append(im)
    return SegmentSystem(jnp.concatenate(starts), jnp.concatenate(ends),
                         np.concatenate(plus).astype(np.int32),
                         np.concatenate(minus).astype(np.int32), int(n))


def grid_system(grid, mirror=False) -> SegmentSystem:
    """System of one ring grid whose circulation vector is its ``(P, Q)`` rings, row-major."""
    p, q = grid.shape[0] - 1, grid.shape[1] - 1
    return build_system((grid,), (np.arange(p * q).reshape(p, q),), (mirror,), p * q)


def concat_systems(systems) -> tuple:
    """(start, end) of several systems concatenated, for a single evaluation pass."""
    return (jnp.concatenate([s.start for s in systems]),
            jnp.concatenate([s.end for s in systems]))


def chunk_for(n_targets, n_segments, chunk_size=None) -> int:
    """Targets per block: all of them below :data:`PAIR_BUDGET` pairs unless ``chunk_size``."""
    if chunk_size is not None:
        return max(1, int(chunk_size))
    if n_targets * max(n_segments, 1) <= PAIR_BUDGET:
        return max(n_targets, 1)
    return max(8, PAIR_BUDGET // max(n_segments, 1))


def map_targets(fn, targets, chunk):
    """``fn(*targets)`` over the leading (target) axis of the arrays ``targets`` in chunks of
    ``chunk`` (padded, ``lax.map``, rematerialised in reverse mode); one block if it fits."""
    t = targets[0].shape[0]
    if t <= chunk:
        return fn(*targets)
    n = -(-t // chunk)
    pad = n * chunk - t

    def prep(x):
        if pad:
            x = jnp.concatenate([x, jnp.broadcast_to(x[-1:], (pad,) + x.shape[1:])])
        return x.reshape((n, chunk) + x.shape[1:])

    out = jax.lax.map(jax.checkpoint(lambda xs: fn(*xs)), tuple(prep(x) for x in targets))
    return jax.tree_util.tree_map(lambda o: o.reshape((n * chunk,) + o.shape[2:])[:t], out)


def segments_velocity(points, start, end, strength, core_radius, chunk_size=None):
    """Velocity (T, 3) at ``points`` (T, 3) of segments (S, 3) with strengths (S,)."""
    if start.shape[0] == 0:
        return jnp.zeros_like(points)

    def fn(p):
        u = segment_velocity_pairs(p, start, end, core_radius)
        return jnp.stack([jnp.sum(uk * strength[None], axis=1) for uk in u], axis=-1)

    return map_targets(fn, (points,), chunk_for(points.shape[0], start.shape[0], chunk_size))


def system_velocity(points, systems, circulations, core_radius, chunk_size=None):
    """Velocity (T, 3) at ``points`` induced by ``systems`` with their circulation vectors."""
    start, end = concat_systems(systems)
    strength = jnp.concatenate([s.strengths(g) for s, g in zip(systems, circulations,
                                                                strict=True)])
    return segments_velocity(points, start, end, strength, core_radius, chunk_size)


def _columns(w, system):
    """``W D`` (T, n): normal wash per unit circulation from per-segment wash ``w`` (T, S)."""
    out = jnp.zeros((w.shape[0], system.n + 1), w.dtype)
    out = out.at[:, system.plus].add(w).at[:, system.minus].add(-w)
    return out[:, :system.n]


def normal_influence(points, normals, unknown, core_radius, chunk_size=None, known=(),
                     known_circulations=()):
    """Influence matrix (T, n) of the ``unknown`` system's circulations on the normal wash at
    ``points`` along ``normals`` (T, 3), and the wash (T,) of the ``known`` systems with their
    circulations, evaluated in one pass over all segments."""
    sk = sum(s.size for s in known)
    start, end = concat_systems((unknown,) + tuple(known))
    known_strength = (jnp.concatenate([s.strengths(g) for s, g in zip(
        known, known_circulations, strict=True)]) if known else None)
    su = unknown.size

    def fn(p, nrm):
        u = segment_velocity_pairs(p, start, end, core_radius)
        w = u[0] * nrm[:, 0:1] + u[1] * nrm[:, 1:2] + u[2] * nrm[:, 2:3]
        a = _columns(w[:, :su], unknown)
        wash = w[:, su:] @ known_strength if sk else jnp.zeros(p.shape[0], p.dtype)
        return a, wash

    return map_targets(fn, (points, normals), chunk_for(points.shape[0], su + sk, chunk_size))


# ---- single-grid conveniences (public API) ----

def segment_strengths(circulation):
    """(spanwise (P+1, Q), chordwise (P, Q+1)) segment strengths of ring circulations (P, Q)."""
    g = circulation
    zr = jnp.zeros((1, g.shape[1]), g.dtype)
    zc = jnp.zeros((g.shape[0], 1), g.dtype)
    span = jnp.concatenate([g, zr], 0) - jnp.concatenate([zr, g], 0)
    chord = jnp.concatenate([zc, g], 1) - jnp.concatenate([g, zc], 1)
    return span, chord


def grid_velocity(points, grid, circulation, core_radius, chunk_size=None):
    """Velocity (T, 3) induced at ``points`` (T, 3) by a ring grid with ring circulations."""
    return grid_velocity_mirrored(points, grid, circulation, core_radius, False, chunk_size)


def grid_velocity_mirrored(points, grid, circulation, core_radius, mirror, chunk_size=None):
    """:func:`grid_velocity` plus, if ``mirror``, the image about y = 0."""
    return system_velocity(points, (grid_system(grid, mirror),), (circulation,), core_radius,
                           chunk_size)


def ring_influence(points, normals, grid, core_radius, mirror=False, chunk_size=None):
    """Normal wash (T, P, Q) at ``points`` along ``normals`` (T, 3) of unit-circulation rings."""
    a, _ = normal_influence(points, normals, grid_system(grid, mirror), core_radius, chunk_size)
    return a.reshape(points.shape[0], grid.shape[0] - 1, grid.shape[1] - 1)


def lattice_velocity_induced(points, grids, circulations, mirrors, core_radius,
                             chunk_size=None):
    """Velocity (T, 3) at ``points`` induced by several ring grids (bound and wake)."""
    systems = tuple(grid_system(g, m) for g, m in zip(grids, mirrors, strict=True))
    return system_velocity(points, systems, circulations, core_radius, chunk_size)
