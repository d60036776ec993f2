"""Beam model (mesh, sections, lumped masses, boundary conditions), loads and builders.

Frames: positions and loads with suffix ``_a`` are in the body frame A; section properties are in
the element material frame B (x_b along the element, y_b and z_b the section axes); the reference
material frame of element ``e`` is ``C_ab = element_frames_ab[e]`` (columns = x_b, y_b, z_b in A).
Nodal degrees of freedom ``q: (n_nodes, 6) = [R_a (m), psi (rad)]``; the nodal triad coincides
with A in the reference configuration (``psi = 0``), and the material frame of element ``e`` at one
of its nodes is ``crv_to_dcm(psi_node) @ element_frames_ab[e]``.

Section vectors are ordered ``[gamma_x, gamma_y, gamma_z, kappa_x, kappa_y, kappa_z]`` (see
:mod:`jaxsharp.conventions`), so ``stiffness[e]`` (6, 6) has units
``[[N, N m], [N m, N m^2]]`` and ``mass[e]`` (6, 6), per unit length about the reference line,
``[[kg/m, kg], [kg, kg m]]``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

__all__ = [
    "BeamModel",
    "BeamLoads",
    "IndexArray",
    "section_stiffness",
    "section_mass",
    "straight_beam",
    "arc_beam",
    "beam_from_nodes",
    "join_beams",
    "add_lumped_masses",
    "patil_wing_beam",
    "zero_loads",
    "reference_state",
    "free_dofs",
    "to_free",
    "from_free",
]


class IndexArray(np.ndarray):
    """A read-only integer ``np.ndarray`` that is hashable and compares by value.

    Used for static index fields of modules (``BeamModel.element_nodes``) so that two models built
    separately with the same mesh share one compiled program under ``jit``. Indexing and ufuncs
    return plain ``np.ndarray``; only ``IndexArray == IndexArray`` returns a single bool.
    """

    def __new__(cls, value):
        arr = np.array(value, dtype=np.int64).view(cls)
        arr.flags.writeable = False
        return arr

    def __hash__(self):
        return hash((self.shape, self.tobytes()))

    def __eq__(self, other):
        if isinstance(other, IndexArray):
            return self.shape == other.shape and bool(np.array_equal(np.asarray(self),
                                                                     np.asarray(other)))
        return np.asarray(self) == other

    def __ne__(self, other):
        if isinstance(other, IndexArray):
            return not self.__eq__(other)
        return np.asarray(self) != other

    def __getitem__(self, key):
        return np.asarray(self)[key]

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        inputs = tuple(np.asarray(x) if isinstance(x, IndexArray) else x for x in inputs)
        return getattr(ufunc, method)(*inputs, **kwargs)

    def __reduce__(self):
        return (IndexArray, (np.asarray(self).tolist(),))

    def __repr__(self):
        return f"IndexArray({np.asarray(self).tolist()})"


# An IndexArray is a pytree without leaves (static metadata), so equinox does not warn about it
# in a static field and jax never traces it.
jax.tree_util.register_pytree_node(
    IndexArray, lambda x: ((), (x.shape, tuple(np.asarray(x).ravel().tolist()))),
    lambda aux, _: IndexArray(np.array(aux[1], np.int64).reshape(aux[0])))


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _check_shape(name, x, shape, units):
    got = tuple(np.shape(x))
    ok = len(got) == len(shape) and all(s is None or g == s for g, s in zip(got, shape,
                                                                              strict=True))
    if not ok:
        want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"BeamModel.{name} must have shape {want} ({units}), got {got}.")


def _check_symmetric_definite(name, x, positive_definite, units):
    mats = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(mats)):
        raise ValueError(f"BeamModel.{name} ({units}) contains non-finite values.")
    for i, m in enumerate(mats):
        scale = max(np.max(np.abs(m)), 1e-300)
        if np.max(np.abs(m - m.T)) > 1e-10 * scale:
            raise ValueError(f"BeamModel.{name}[{i}] ({units}, shape {m.shape}) must be "
                             f"symmetric; max |S - S^T| = {np.max(np.abs(m - m.T)):.3e}.")
        eig = np.linalg.eigvalsh(0.5 * (m + m.T))
        if positive_definite and eig[0] <= 1e-14 * scale:
            raise ValueError(f"BeamModel.{name}[{i}] ({units}, shape {m.shape}) must be "
                             f"positive definite; smallest eigenvalue {eig[0]:.3e}.")
        if not positive_definite and eig[0] < -1e-12 * scale:
            raise ValueError(f"BeamModel.{name}[{i}] ({units}, shape {m.shape}) must be "
                             f"positive semi-definite; smallest eigenvalue {eig[0]:.3e}.")


def _components(n_nodes, element_nodes):
    """Connected-component label of every node (union-find on the static connectivity)."""
    parent = list(range(n_nodes))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b in np.asarray(element_nodes):
        ra, rb = find(int(a)), find(int(b))
        if ra != rb:
            parent[ra] = rb
    return np.array([find(i) for i in range(n_nodes)])


class BeamModel(eqx.Module):
    """A structure of 2-node geometrically-exact beam elements (one or several joined beams).

    Array leaves (differentiable):
    - ``node_positions_a`` (n, 3): reference nodal positions in A (m).
    - ``element_frames_ab`` (e, 3, 3): reference material frame of each element (columns x_b,
      y_b, z_b expressed in A; x_b along the element from its first to its second node).
    - ``stiffness`` (e, 6, 6): sectional stiffness in B, order [gamma_xyz, kappa_xyz]; SPD.
    - ``mass`` (e, 6, 6): sectional mass per unit length in B about the reference line
      (``[[m I, -m skew(xi)], [m skew(xi), J]]`` for a CG offset ``xi_b``); symmetric PSD.
    - ``lumped_mass`` (k,) (kg), ``lumped_offset_a`` (k, 3) CG offset from its node in the nodal
      triad (= A at reference) (m), ``lumped_inertia`` (k, 3, 3) about its own CG in the nodal
      triad (kg m^2).
    Static: ``element_nodes`` (e, 2) int (an :class:`IndexArray`), ``lumped_nodes`` and
    ``clamped_nodes`` (tuples of node indices; clamped = all 6 DOFs fixed; ``()`` = free).

    Shapes are validated at construction; values (SPD sections, positive lengths, connectivity)
    are validated whenever the arrays are concrete (not under a jax transformation).
    """

    node_positions_a: Float[Array, "n 3"]
    element_frames_ab: Float[Array, "e 3 3"]
    stiffness: Float[Array, "e 6 6"]
    mass: Float[Array, "e 6 6"]
    lumped_mass: Float[Array, " k"]
    lumped_offset_a: Float[Array, "k 3"]
    lumped_inertia: Float[Array, "k 3 3"]
    element_nodes: IndexArray = eqx.field(static=True)
    lumped_nodes: tuple[int, ...] = eqx.field(static=True)
    clamped_nodes: tuple[int, ...] = eqx.field(static=True)

    def __init__(self, node_positions_a, element_frames_ab, stiffness, mass, element_nodes,
                 clamped_nodes=(0,), lumped_nodes=(), lumped_mass=None, lumped_offset_a=None,
                 lumped_inertia=None):
        def as_float(x):
            return x if isinstance(x, jax.Array) and x.dtype == jnp.float64 else jnp.asarray(
                x, dtype=jnp.float64)

        self.node_positions_a = as_float(node_positions_a)
        self.element_frames_ab = as_float(element_frames_ab)
        self.stiffness = as_float(stiffness)
        self.mass = as_float(mass)
        en = np.asarray(element_nodes)
        if en.ndim != 2 or en.shape[1] != 2 or not np.issubdtype(en.dtype, np.integer):
            raise ValueError("BeamModel.element_nodes must be an integer array of shape "
                             f"(n_elements, 2) (node indices), got shape {en.shape}, "
                             f"dtype {en.dtype}.")
        self.element_nodes = IndexArray(en)
        self.lumped_nodes = tuple(int(i) for i in lumped_nodes)
        self.clamped_nodes = tuple(int(i) for i in clamped_nodes)
        k = len(self.lumped_nodes)
        self.lumped_mass = as_float(jnp.zeros((k,)) if lumped_mass is None else lumped_mass)
        self.lumped_offset_a = as_float(jnp.zeros((k, 3)) if lumped_offset_a is None
                                        else lumped_offset_a)
        self.lumped_inertia = as_float(jnp.zeros((k, 3, 3)) if lumped_inertia is None
                                       else lumped_inertia)

    @property
    def n_nodes(self) -> int:
        return self.node_positions_a.shape[0]

    @property
    def n_elements(self) -> int:
        return self.element_nodes.shape[0]

    @property
    def n_lumped(self) -> int:
        return len(self.lumped_nodes)

    def __check_init__(self):
        n = self.node_positions_a.shape[0] if self.node_positions_a.ndim >= 1 else -1
        e = self.element_nodes.shape[0]
        k = len(self.lumped_nodes)
        _check_shape("node_positions_a", self.node_positions_a, (None, 3), "m, in A")
        if n < 2:
            raise ValueError(f"BeamModel.node_positions_a needs at least 2 nodes, got {n}.")
        if e < 1:
            raise ValueError("BeamModel.element_nodes needs at least one element, got (0, 2).")
        _check_shape("element_frames_ab", self.element_frames_ab, (e, 3, 3),
                     "dimensionless rotation matrices, one per element")
        _check_shape("stiffness", self.stiffness, (e, 6, 6), "N, N m, N m^2; one per element")
        _check_shape("mass", self.mass, (e, 6, 6), "kg/m, kg, kg m; one per element")
        _check_shape("lumped_mass", self.lumped_mass, (k,), "kg, one per lumped node")
        _check_shape("lumped_offset_a", self.lumped_offset_a, (k, 3), "m, nodal triad")
        _check_shape("lumped_inertia", self.lumped_inertia, (k, 3, 3), "kg m^2, nodal triad")
        en = np.asarray(self.element_nodes)
        if en.min() < 0 or en.max() >= n:
            raise ValueError(f"BeamModel.element_nodes has node indices out of range [0, {n}): "
                             f"min {en.min()}, max {en.max()}.")
        if np.any(en[:, 0] == en[:, 1]):
            bad = int(np.nonzero(en[:, 0] == en[:, 1])[0][0])
            raise ValueError(f"BeamModel.element_nodes[{bad}] connects node {en[bad, 0]} to "
                             "itself.")
        used = np.zeros(n, bool)
        used[en.ravel()] = True
        if not used.all():
            raise ValueError("BeamModel.element_nodes leaves nodes disconnected (in no element): "
                             f"{np.nonzero(~used)[0].tolist()}.")
        for name, idx in (("clamped_nodes", self.clamped_nodes),
                          ("lumped_nodes", self.lumped_nodes)):
            for i in idx:
                if not 0 <= i < n:
                    raise ValueError(f"BeamModel.{name} contains node {i}, out of range "
                                     f"[0, {n}).")
        if len(set(self.clamped_nodes)) != len(self.clamped_nodes):
            raise ValueError(f"BeamModel.clamped_nodes has duplicates: {self.clamped_nodes}.")
        comp = _components(n, en)
        roots = np.unique(comp)
        if self.clamped_nodes:
            held = {comp[i] for i in self.clamped_nodes}
            loose = [int(r) for r in roots if r not in held]
            if loose:
                raise ValueError("BeamModel.element_nodes: a part of the structure is connected "
                                 "to no clamped node (nodes "
                                 f"{np.nonzero(comp == loose[0])[0].tolist()}).")
        elif len(roots) > 1:
            raise ValueError("BeamModel.element_nodes describes several disconnected parts "
                             f"({len(roots)}) of a free structure.")

        leaves = (self.node_positions_a, self.element_frames_ab, self.stiffness, self.mass,
                  self.lumped_mass, self.lumped_offset_a, self.lumped_inertia)
        if not all(_is_concrete(x) for x in leaves):
            return
        x = np.asarray(self.node_positions_a)
        if not np.all(np.isfinite(x)):
            raise ValueError("BeamModel.node_positions_a (m) contains non-finite values.")
        d = x[en[:, 1]] - x[en[:, 0]]
        length = np.linalg.norm(d, axis=1)
        scale = max(np.max(np.abs(x)), 1.0)
        if np.any(length <= 1e-12 * scale):
            bad = int(np.argmin(length))
            raise ValueError(f"BeamModel: element {bad} (nodes {en[bad].tolist()}) has zero "
                             f"length ({length[bad]:.3e} m).")
        frames = np.asarray(self.element_frames_ab)
        orth = np.max(np.abs(np.einsum("eji,ejk->eik", frames, frames) - np.eye(3)), axis=(1, 2))
        det = np.linalg.det(frames)
        if np.any(orth > 1e-8) or np.any(det < 0):
            bad = int(np.argmax(orth + (det < 0)))
            raise ValueError(f"BeamModel.element_frames_ab[{bad}] (3, 3) is not a proper "
                             "rotation matrix (orthonormal, det +1).")
        along = np.einsum("ei,ei->e", frames[:, :, 0], d / length[:, None])
        if np.any(along < 1 - 1e-8):
            bad = int(np.argmin(along))
            raise ValueError(f"BeamModel.element_frames_ab[{bad}]: x_b (first column) must "
                             "point along the element from its first to its second node.")
        _check_symmetric_definite("stiffness", self.stiffness, True, "N, N m, N m^2")
        _check_symmetric_definite("mass", self.mass, False, "kg/m, kg, kg m")
        if np.any(np.asarray(self.lumped_mass) < 0) or not np.all(
                np.isfinite(np.asarray(self.lumped_mass))):
            raise ValueError("BeamModel.lumped_mass (kg) must be finite and non-negative.")
        if k:
            _check_symmetric_definite("lumped_inertia", self.lumped_inertia, False, "kg m^2")


class BeamLoads(eqx.Module):
    """External loads on a :class:`BeamModel` (all array leaves, differentiable).

    - ``dead_a`` (n, 6): nodal forces (N) and moments (N m) fixed in A.
    - ``follower`` (n, 6): nodal forces and moments fixed in the nodal triad (they rotate with
      ``crv_to_dcm(psi)``; components in the reference triad = A at reference).
    - ``distributed_a`` (e, 6): dead distributed force (N/m) and moment (N m/m) per unit
      length on each element, in A (lumped half to each node of the element).
    - ``gravity_a`` (3,): gravitational acceleration in A (m/s^2), acting on the beam mass
      (with its CG offsets) and the lumped masses.
    """

    dead_a: Float[Array, "n 6"]
    follower: Float[Array, "n 6"]
    distributed_a: Float[Array, "e 6"]
    gravity_a: Float[Array, "3"]

    def __init__(self, dead_a, follower, distributed_a, gravity_a):
        self.dead_a = jnp.asarray(dead_a, dtype=jnp.float64)
        self.follower = jnp.asarray(follower, dtype=jnp.float64)
        self.distributed_a = jnp.asarray(distributed_a, dtype=jnp.float64)
        self.gravity_a = jnp.asarray(gravity_a, dtype=jnp.float64)

    def __check_init__(self):
        for name, ndim, last in (("dead_a", 2, 6), ("follower", 2, 6), ("distributed_a", 2, 6),
                                 ("gravity_a", 1, 3)):
            x = getattr(self, name)
            if x.ndim != ndim or x.shape[-1] != last:
                want = "(n_nodes, 6)" if name in ("dead_a", "follower") else (
                    "(n_elements, 6)" if name == "distributed_a" else "(3,)")
                raise ValueError(f"BeamLoads.{name} must have shape {want}, got {x.shape}.")

    def scale(self, factor) -> BeamLoads:
        """All loads (gravity included) multiplied by ``factor``."""
        return jax.tree_util.tree_map(lambda x: factor * x, self)


def check_loads(model: BeamModel, loads: BeamLoads):
    """Raise ValueError when the load arrays do not match the model's mesh."""
    n, e = model.n_nodes, model.n_elements
    for name, want in (("dead_a", (n, 6)), ("follower", (n, 6)), ("distributed_a", (e, 6)),
                       ("gravity_a", (3,))):
        got = tuple(getattr(loads, name).shape)
        if got != want:
            raise ValueError(f"BeamLoads.{name} must have shape {want} for this model "
                             f"({n} nodes, {e} elements), got {got}.")


def zero_loads(model: BeamModel) -> BeamLoads:
    """Loads of the right shapes, all zero (gravity off)."""
    return BeamLoads(jnp.zeros((model.n_nodes, 6)), jnp.zeros((model.n_nodes, 6)),
                     jnp.zeros((model.n_elements, 6)), jnp.zeros((3,)))


def reference_state(model: BeamModel) -> Float[Array, "n 6"]:
    """``q`` at the reference configuration: ``[node_positions_a, 0]``."""
    return jnp.concatenate([model.node_positions_a, jnp.zeros_like(model.node_positions_a)], 1)


def free_dofs(model: BeamModel) -> np.ndarray:
    """Indices (into ``q.reshape(-1)``, length 6 n) of the DOFs not clamped, ascending."""
    mask = np.ones((model.n_nodes, 6), bool)
    mask[list(model.clamped_nodes), :] = False
    return np.nonzero(mask.reshape(-1))[0]


def to_free(model: BeamModel, q: Float[Array, "n 6"]) -> Float[Array, " f"]:
    """The free-DOF vector of a full state ``q`` (n, 6)."""
    return q.reshape(-1)[free_dofs(model)]


def from_free(model: BeamModel, x: Float[Array, " f"], q_fixed=None) -> Float[Array, "n 6"]:
    """Full state (n, 6) from the free-DOF vector; clamped DOFs from ``q_fixed`` (default: the
    reference state, i.e. clamped nodes at their reference position with ``psi = 0``)."""
    q_fixed = reference_state(model) if q_fixed is None else q_fixed
    return q_fixed.reshape(-1).at[free_dofs(model)].set(x).reshape(model.n_nodes, 6)


# ------------------------------------------------------------------------------------------------
# Sections
# ------------------------------------------------------------------------------------------------


def section_stiffness(ea, ga_y, ga_z, gj, ei_y, ei_z) -> Float[Array, "6 6"]:
    """Diagonal sectional stiffness (6, 6) in B: axial EA (N), shear GA_y, GA_z (N), torsion GJ,
    bending EI_y (about y_b) and EI_z (about z_b) (N m^2)."""
    return jnp.diag(jnp.stack([jnp.asarray(v, jnp.float64) for v in
                               (ea, ga_y, ga_z, gj, ei_y, ei_z)]))


def section_mass(mass_per_length, inertia_cg_b, cg_b=(0.0, 0.0, 0.0)) -> Float[Array, "6 6"]:
    """Sectional mass matrix (6, 6) per unit length about the reference line, in B.

    ``mass_per_length`` (kg/m); ``inertia_cg_b`` (3,) diagonal or (3, 3) inertia per unit length
    about the section's CG (kg m); ``cg_b`` (3,) CG offset from the reference line in B (m).
    Returns ``[[m I, -m skew(xi)], [m skew(xi), J_cg - m skew(xi)^2]]``.
    """
    from ..rotation import skew

    m = jnp.asarray(mass_per_length, jnp.float64)
    j = jnp.asarray(inertia_cg_b, jnp.float64)
    j = jnp.diag(j) if j.ndim == 1 else j
    xi = skew(jnp.asarray(cg_b, jnp.float64))
    top = jnp.concatenate([m * jnp.eye(3), -m * xi], 1)
    bottom = jnp.concatenate([m * xi, j - m * xi @ xi], 1)
    return jnp.concatenate([top, bottom], 0)


# ------------------------------------------------------------------------------------------------
# Builders
# ------------------------------------------------------------------------------------------------


def _per_element(name, x, e, shape):
    x = jnp.asarray(x, jnp.float64)
    if x.shape == shape:
        return jnp.broadcast_to(x, (e,) + shape)
    if x.shape == (e,) + shape:
        return x
    raise ValueError(f"{name} must have shape {shape} (uniform) or {(e,) + shape} (one per "
                     f"element), got {x.shape}.")


def _frames_from_chords(chords_a, y_b_directions_a):
    """Element frames: x_b along the chord, y_b the normalized part of the given direction
    orthogonal to x_b, z_b = x_b x y_b (numpy, at build time)."""
    x = chords_a / np.linalg.norm(chords_a, axis=1, keepdims=True)
    y = y_b_directions_a - np.einsum("ei,ei->e", y_b_directions_a, x)[:, None] * x
    ny = np.linalg.norm(y, axis=1)
    if np.any(ny < 1e-8):
        bad = int(np.argmin(ny))
        raise ValueError(f"y_b_direction_a is parallel to element {bad} (need a direction with a "
                         "component normal to the beam axis).")
    y = y / ny[:, None]
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=2)


def beam_from_nodes(node_positions_a, element_nodes, stiffness, mass, *, y_b_direction_a,
                    clamped_nodes=(0,), lumped_nodes=(), lumped_mass=None, lumped_offset_a=None,
                    lumped_inertia=None) -> BeamModel:
    """General builder: nodes (n, 3) in A (m), connectivity (e, 2), sections (6, 6) or (e, 6, 6).

    ``y_b_direction_a`` (3,) or (e, 3): direction of the section axis y_b of every element (its
    component normal to the element is used); z_b = x_b x y_b. Several beams may share nodes
    (rigid joints, kinks and branches are allowed).
    """
    x = np.asarray(node_positions_a, float)
    en = np.asarray(element_nodes)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"node_positions_a must have shape (n_nodes, 3) (m, in A), got "
                         f"{x.shape}.")
    if en.ndim != 2 or en.shape[1] != 2 or not np.issubdtype(en.dtype, np.integer):
        raise ValueError(f"element_nodes must be an integer array of shape (n_elements, 2), "
                         f"got shape {en.shape}, dtype {en.dtype}.")
    if en.size and (en.min() < 0 or en.max() >= len(x)):
        raise ValueError(f"element_nodes has node indices out of range [0, {len(x)}).")
    e = en.shape[0]
    chords = x[en[:, 1]] - x[en[:, 0]]
    if np.any(np.linalg.norm(chords, axis=1) <= 1e-12 * max(np.max(np.abs(x)), 1.0)):
        bad = int(np.argmin(np.linalg.norm(chords, axis=1)))
        raise ValueError(f"element {bad} (nodes {en[bad].tolist()}) has zero length.")
    ydir = np.broadcast_to(np.asarray(y_b_direction_a, float), (e, 3))
    frames = _frames_from_chords(chords, ydir)
    return BeamModel(
        node_positions_a=x, element_frames_ab=frames,
        stiffness=_per_element("stiffness", stiffness, e, (6, 6)),
        mass=_per_element("mass", mass, e, (6, 6)), element_nodes=en,
        clamped_nodes=clamped_nodes, lumped_nodes=lumped_nodes, lumped_mass=lumped_mass,
        lumped_offset_a=lumped_offset_a, lumped_inertia=lumped_inertia)


def straight_beam(start_a, end_a, n_elements: int, stiffness, mass, *, y_b_direction_a,
                  clamped_nodes=(0,), **lumped) -> BeamModel:
    """A straight beam from ``start_a`` to ``end_a`` (m, in A) with ``n_elements`` equal elements;
    nodes numbered from the start (node 0) to the end (node ``n_elements``)."""
    if int(n_elements) < 1:
        raise ValueError(f"n_elements must be a positive integer, got {n_elements}.")
    s = np.linspace(0.0, 1.0, int(n_elements) + 1)[:, None]
    x = (1 - s) * np.asarray(start_a, float) + s * np.asarray(end_a, float)
    en = np.stack([np.arange(n_elements), np.arange(1, n_elements + 1)], 1)
    return beam_from_nodes(x, en, stiffness, mass, y_b_direction_a=y_b_direction_a,
                           clamped_nodes=clamped_nodes, **lumped)


def arc_beam(center_a, start_a, axis_a, angle, n_elements: int, stiffness, mass, *,
             clamped_nodes=(0,), **lumped) -> BeamModel:
    """A circular arc: ``start_a`` rotated about ``axis_a`` (through ``center_a``) by angles
    0..``angle`` (rad), nodes on the arc, straight elements between them (a polygon: the
    reference curvature sits at the nodes as rigid kinks, converging as O(h^2)).

    Section axes: z_b along ``axis_a`` (normal to the plane of the arc), y_b = z_b x x_b.
    The 45-degree bend: ``arc_beam((100, 0, 0), (0, 0, 0), (0, 0, -1), pi / 4, 8, ...)`` runs
    from the origin to (29.29, 70.71, 0).
    """
    from ..rotation import crv_to_dcm

    axis = np.asarray(axis_a, float)
    axis = axis / np.linalg.norm(axis)
    c = np.asarray(center_a, float)
    r0 = np.asarray(start_a, float) - c
    thetas = np.linspace(0.0, float(angle), int(n_elements) + 1)
    rotations = np.asarray(jax.jit(jax.vmap(crv_to_dcm))(jnp.asarray(thetas[:, None] * axis)))
    x = c + rotations @ r0
    en = np.stack([np.arange(n_elements), np.arange(1, n_elements + 1)], 1)
    chords = x[1:] - x[:-1]
    ydir = np.cross(np.broadcast_to(axis, chords.shape), chords)
    return beam_from_nodes(x, en, stiffness, mass, y_b_direction_a=ydir,
                           clamped_nodes=clamped_nodes, **lumped)


def join_beams(*beams: BeamModel, tol: float = 1e-9, clamped_nodes=None) -> BeamModel:
    """Join beams into one structure: nodes closer than ``tol`` (m) are merged (rigid joints).

    Node numbering: the first beam's nodes, then each further beam's new nodes in order.
    Clamped nodes: the union of the beams' clamped nodes, unless ``clamped_nodes`` is given
    (indices in the joined numbering). Lumped masses are kept on their (merged) nodes.
    """
    if not beams:
        raise ValueError("join_beams needs at least one beam.")
    xs, maps = [], []
    for b in beams:
        xb = np.asarray(b.node_positions_a)
        m = np.empty(len(xb), int)
        for i, p in enumerate(xb):
            hit = -1
            if xs:
                d = np.linalg.norm(np.asarray(xs) - p, axis=1)
                j = int(np.argmin(d))
                if d[j] <= tol:
                    hit = j
            if hit < 0:
                xs.append(p)
                hit = len(xs) - 1
            m[i] = hit
        maps.append(m)
    en = np.concatenate([m[np.asarray(b.element_nodes)] for b, m in zip(beams, maps,
                                                                          strict=True)])
    cl = (sorted({int(m[i]) for b, m in zip(beams, maps, strict=True) for i in b.clamped_nodes})
          if clamped_nodes is None else clamped_nodes)
    cat = lambda name: jnp.concatenate([getattr(b, name) for b in beams])  # noqa: E731
    return BeamModel(
        node_positions_a=np.asarray(xs), element_frames_ab=cat("element_frames_ab"),
        stiffness=cat("stiffness"), mass=cat("mass"), element_nodes=en, clamped_nodes=tuple(cl),
        lumped_nodes=tuple(int(m[i]) for b, m in zip(beams, maps, strict=True)
                           for i in b.lumped_nodes),
        lumped_mass=cat("lumped_mass"), lumped_offset_a=cat("lumped_offset_a"),
        lumped_inertia=cat("lumped_inertia"))


def add_lumped_masses(model: BeamModel, nodes, mass, offset_a=None, inertia=None) -> BeamModel:
    """A copy of ``model`` with point masses added at ``nodes``: ``mass`` (k,) kg, ``offset_a``
    (k, 3) CG offset in the nodal triad (m), ``inertia`` (k, 3, 3) about the CG (kg m^2)."""
    nodes = tuple(int(i) for i in np.atleast_1d(nodes))
    k = len(nodes)
    mass = jnp.broadcast_to(jnp.asarray(mass, jnp.float64), (k,))
    offset_a = jnp.zeros((k, 3)) if offset_a is None else jnp.asarray(offset_a, jnp.float64)
    inertia = jnp.zeros((k, 3, 3)) if inertia is None else jnp.asarray(inertia, jnp.float64)
    if offset_a.shape != (k, 3) or inertia.shape != (k, 3, 3):
        raise ValueError(f"add_lumped_masses: offset_a must be ({k}, 3) (m) and inertia "
                         f"({k}, 3, 3) (kg m^2), got {offset_a.shape} and {inertia.shape}.")
    return BeamModel(
        model.node_positions_a, model.element_frames_ab, model.stiffness, model.mass,
        np.asarray(model.element_nodes), model.clamped_nodes, model.lumped_nodes + nodes,
        jnp.concatenate([model.lumped_mass, mass]),
        jnp.concatenate([model.lumped_offset_a, offset_a]),
        jnp.concatenate([model.lumped_inertia, inertia]))


def patil_wing_beam(n_elements: int = 32, *, span: float = 16.0, mass_per_length: float = 0.75,
                    torsional_inertia: float = 0.1, flap_rotary_inertia: float = 1e-3,
                    edge_rotary_inertia: float | None = None, gj: float = 1e4,
                    ei_flap: float = 2e4, ei_edge: float = 4e6, ea: float = 1e9,
                    ga: float = 1e9, stiffness_factor: float = 1.0,
                    root_a: ArrayLike = (0.0, 0.0, 0.0)) -> BeamModel:
    """The Patil-Hodges-Cesnik HALE wing (J. Aircraft 38(1), 2001) as a clamped beam.

    Semi-span ``span`` (m) along +y_a from ``root_a`` (node 0, clamped), reference line = elastic
    axis = CG at mid-chord. Material frame: x_b = y_a (spanwise), y_b = -x_a (chordwise,
    forward), z_b = z_a (up), right handed; so flap bending is about y_b (EI_y = ``ei_flap``)
    and edgewise bending about z_b (EI_z = ``ei_edge``).

    Mass per unit length 0.75 kg/m, torsional inertia I_xx = 0.1 kg m. The bending rotary
    inertias are not in the reference: for a thin section I_xx = I_yy + I_zz with the flap one
    (about the chord, I_yy ~ thickness^2) tiny, so the default is I_yy = 1e-3 kg m (a 10 %
    thick section) and I_zz = I_xx - I_yy. Axial and shear stiffness ``ea``, ``ga`` (N) are high
    so they do not matter. ``stiffness_factor`` multiplies the whole stiffness matrix (2 for the
    test aircraft of DESIGN.md).
    """
    i_zz = torsional_inertia - flap_rotary_inertia if edge_rotary_inertia is None else \
        edge_rotary_inertia
    stiff = stiffness_factor * section_stiffness(ea, ga, ga, gj, ei_flap, ei_edge)
    mass = section_mass(mass_per_length, jnp.array([torsional_inertia, flap_rotary_inertia,
                                                    i_zz]))
    root = np.asarray(root_a, float)
    return straight_beam(root, root + np.array([0.0, span, 0.0]), n_elements, stiff, mass,
                         y_b_direction_a=(-1.0, 0.0, 0.0), clamped_nodes=(0,))
