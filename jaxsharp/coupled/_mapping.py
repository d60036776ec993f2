"""Beam <-> lattice mapping (Eqs. 12-13 of the seed paper).

Each vertex ``(i, j)`` of a lifting surface is rigidly attached to one beam node ``k = nodes[j]``
at a fixed offset ``xi`` in the nodal triad (which coincides with A in the reference state)::

    zeta_a[i, j] = R_a[k] + C(psi_k) @ xi[i, j]          (Eq. 12)

Control surfaces rotate the offsets of the vertices aft of their hinge about the local hinge
axis before this map (nonlinear geometry). Vertex velocities relative to A are the exact time
derivative of the map (a ``jax.jvp`` along ``q_dot`` and the control rates). Aerodynamic panel
forces are lumped onto the nodes by virtual work (Eq. 13): a force ``F`` at the midpoint of a
spanwise ring segment acts half at each of its two ring vertices, each ring vertex being a fixed
linear combination of two surface vertices of its column, and a vertex force ``f`` gives the
node ``f`` and the moment ``(zeta - R_k) x f``, both in A. This is exactly the transpose of the
linearised displacement map (tested), so the nodal moments are the moments of the panel forces
at their points.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..beam import BeamModel, IndexArray
from ..rotation import crv_to_dcm
from ..uvlm import Surface


class ControlChannel(eqx.Module):
    """A trailing-edge control surface on an attached lifting surface.

    Static: ``channel`` index into the control input vector; ``vertex_mask`` (M+1, N+1) bool of
    the vertices that rotate (aft of the hinge, inside the span range). Arrays: ``hinge_a``
    (N+1, 3) hinge point offsets from the column's node, ``axis_a`` (N+1, 3) unit hinge axes
    (right-handed rotation = trailing edge down for a starboard-running surface), ``sign`` (N+1,)
    +1/-1 per column (antisymmetric ailerons).
    """

    hinge_a: Float[Array, "n1 3"]
    axis_a: Float[Array, "n1 3"]
    sign: Float[Array, " n1"]
    vertex_mask: IndexArray = eqx.field(static=True)  # 0/1 ints (hashable)
    channel: int = eqx.field(static=True)


class AttachedSurface(eqx.Module):
    """A lifting surface attached to beam nodes.

    ``offsets_a`` (M+1, N+1, 3): reference offset of every vertex from its node, in the nodal
    triad (= A at reference) (m). Static: ``nodes`` (N+1,) beam node of each spanwise column,
    ``mirror`` (image about y_a = 0), ``name``, ``controls`` (tuple of :class:`ControlChannel`).
    """

    offsets_a: Float[Array, "m1 n1 3"]
    controls: tuple[ControlChannel, ...]
    nodes: tuple[int, ...] = eqx.field(static=True)
    mirror: bool = eqx.field(static=True)
    name: str = eqx.field(static=True)

    @property
    def shape(self) -> tuple[int, int]:
        """(M, N) panel counts."""
        return self.offsets_a.shape[0] - 1, self.offsets_a.shape[1] - 1


def attach_surface(beam: BeamModel, surface: Surface, nodes, *, controls=(),
                   tol: float = 1e-6) -> AttachedSurface:
    """Attach a reference (undeformed) ``surface`` to the beam ``nodes`` (one per spanwise column).

    ``controls``: tuple of ``(channel, hinge_chord_fraction, columns, sign)`` where ``columns`` is
    a (N+1,) bool mask (or index list) of the spanwise columns the control spans and ``sign`` a
    scalar or (N+1,) array (+1: trailing edge down for a positive input).
    The node of each column must lie on the column's chord line (checked to ``tol`` m): the beam is
    the surface's reference line.
    """
    verts = np.asarray(surface.vertices_a)
    m1, n1, _ = verts.shape
    nodes = tuple(int(k) for k in np.asarray(nodes).reshape(-1))
    if len(nodes) != n1:
        raise ValueError(f"attach_surface '{surface.name}': nodes must give one beam node per "
                         f"spanwise vertex column ({n1}); got {len(nodes)}.")
    if min(nodes) < 0 or max(nodes) >= beam.n_nodes:
        raise ValueError(f"attach_surface '{surface.name}': node index out of range "
                         f"[0, {beam.n_nodes}).")
    r0 = np.asarray(beam.node_positions_a)[list(nodes)]  # (N+1, 3)
    offsets = verts - r0[None]
    chord_vec = verts[-1] - verts[0]  # (N+1, 3)
    for j in range(n1):
        c = chord_vec[j] / np.linalg.norm(chord_vec[j])
        rel = r0[j] - verts[0, j]
        off_line = np.linalg.norm(rel - np.dot(rel, c) * c)
        if off_line > tol * max(1.0, np.linalg.norm(chord_vec[j])):
            raise ValueError(f"attach_surface '{surface.name}': beam node {nodes[j]} is "
                             f"{off_line:.3g} m off the chord line of column {j}; the beam must "
                             "be the reference line of the surface.")
    chans = []
    for channel, hinge_fraction, columns, sign in controls:
        cols = np.zeros(n1, bool)
        cols[np.asarray(columns)] = True
        if np.asarray(columns).dtype == bool:
            cols = np.asarray(columns, bool)
        if not 0.0 < hinge_fraction < 1.0:
            raise ValueError(f"attach_surface '{surface.name}': hinge_chord_fraction must lie in "
                             f"(0, 1); got {hinge_fraction}.")
        frac = np.linalg.norm(verts - verts[:1], axis=-1) / np.linalg.norm(chord_vec, axis=-1)
        mask = (frac > hinge_fraction + 1e-9) & cols[None, :]
        hinge = verts[0] + hinge_fraction * chord_vec - r0  # (N+1, 3)
        span = np.gradient(verts[0], axis=0)
        span /= np.linalg.norm(span, axis=-1, keepdims=True)
        chans.append(ControlChannel(jnp.asarray(hinge), jnp.asarray(span),
                                    jnp.broadcast_to(jnp.asarray(sign, jnp.float64), (n1,)),
                                    IndexArray(mask.astype(np.int64)), int(channel)))
    return AttachedSurface(jnp.asarray(offsets), tuple(chans), nodes, surface.mirror,
                           surface.name)


def _deflected_offsets(surf: AttachedSurface, controls):
    """Vertex offsets (M+1, N+1, 3) with every control channel's rotation applied."""
    xi = surf.offsets_a
    for ch in surf.controls:
        delta = controls[ch.channel] * ch.sign  # (N+1,)
        rot = jax.vmap(lambda d, ax: crv_to_dcm(d * ax))(delta, ch.axis_a)  # (N+1, 3, 3)
        rotated = ch.hinge_a[None] + jnp.einsum("nij,mnj->mni", rot, xi - ch.hinge_a[None])
        xi = jnp.where(np.asarray(ch.vertex_mask, bool)[..., None], rotated, xi)
    return xi


def surface_vertices(surf: AttachedSurface, q: Float[Array, "n 6"], controls
                     ) -> Float[Array, "m1 n1 3"]:
    """Deformed vertex grid in A (Eq. 12) for nodal DOFs ``q`` and control inputs (rad)."""
    idx = np.asarray(surf.nodes)
    r = q[idx, :3]
    c = jax.vmap(crv_to_dcm)(q[idx, 3:])  # (N+1, 3, 3)
    xi = _deflected_offsets(surf, controls)
    return r[None] + jnp.einsum("nij,mnj->mni", c, xi)


def lattice_from_beam(surfaces: tuple[AttachedSurface, ...], q, q_dot, controls, controls_dot):
    """Lattice (tuple of :class:`~jaxsharp.uvlm.Surface`) and vertex velocities relative to A.

    ``q, q_dot`` (n, 6) nodal DOFs and rates; ``controls, controls_dot`` (c,) control deflections
    (rad) and rates (rad/s). Velocities are ``d zeta_a / dt`` by ``jax.jvp`` of Eq. 12.
    """
    lattice, velocities = [], []
    for s in surfaces:
        v, v_dot = jax.jvp(lambda q_, c_, s=s: surface_vertices(s, q_, c_), (q, controls),
                           (q_dot, controls_dot))
        lattice.append(Surface(v, mirror=s.mirror, name=s.name))
        velocities.append(v_dot)
    return tuple(lattice), tuple(velocities)


def nodal_aero_loads(surfaces: tuple[AttachedSurface, ...], n_nodes: int, q, lattice,
                     panel_force_a) -> Float[Array, "n 6"]:
    """Nodal forces and moments in A (n, 6) about the deformed nodes from panel forces (Eq. 13).

    ``panel_force_a``: tuple of forces (N, in A) at the midpoints of the spanwise ring segments,
    per surface either ``(M+1, N, 3)`` (as returned by the UVLM: rows 0..M-1 the rings' leading
    segments, row M the trailing-edge ring segment) or ``(M, N, 3)`` (leading segments only).
    Ring row i < M runs between the quarter-chord points ``0.75 v_i + 0.25 v_i+1`` of panel row
    i, row M between ``1.25 v_M - 0.25 v_M-1`` (``uvlm.ring_vertices``); these points are linear
    in the vertices, so each force is distributed onto the vertices with the same weights
    (virtual work: exact forces and moments).
    """
    out = jnp.zeros((n_nodes, 6), q.dtype)
    for s, lat, f in zip(surfaces, lattice, panel_force_a, strict=True):
        verts = lat.vertices_a
        m, n = s.shape
        if f.shape[0] not in (m, m + 1) or f.shape[1:] != (n, 3):
            raise ValueError(f"nodal_aero_loads '{s.name}': panel forces of shape {f.shape}; "
                             f"expected ({m + 1}, {n}, 3) or ({m}, {n}, 3).")
        w = 0.5 * f  # to each of columns j, j+1 of the segment's ring row
        per_row = jnp.zeros((f.shape[0], n + 1, 3), f.dtype).at[:, :-1].add(w).at[:, 1:].add(w)
        vf = jnp.zeros((m + 1, n + 1, 3), f.dtype)  # vertex forces (M+1, N+1, 3)
        vf = vf.at[:-1].add(0.75 * per_row[:m]).at[1:].add(0.25 * per_row[:m])
        if f.shape[0] == m + 1:  # trailing-edge ring segment
            vf = vf.at[m].add(1.25 * per_row[m]).at[m - 1].add(-0.25 * per_row[m])
        idx = np.asarray(s.nodes)
        arm = verts - q[idx, :3][None]
        node_f = jnp.sum(vf, axis=0)  # (N+1, 3)
        node_m = jnp.sum(jnp.cross(arm, vf), axis=0)
        out = out.at[idx, :3].add(node_f).at[idx, 3:].add(node_m)
    return out
