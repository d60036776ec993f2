"""The aeroelastic model: one beam structure, the lifting surfaces attached to it, thrust, air.

A clamped model (wind-tunnel wing) has ``beam.clamped_nodes`` non-empty and sits still in G = A
with the free stream ``u_inf_a``. A free-flying model (aircraft) has exactly its reference node
clamped to A, and A carries the rigid-body motion (DESIGN.md Eq. 11).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..beam import BeamLoads, BeamModel, zero_loads
from ._mapping import AttachedSurface, lattice_from_beam


class AeroelasticModel(eqx.Module):
    """Beam + attached lifting surfaces + propellers + air (all physical values array leaves).

    Attributes:
        beam: the structure (:class:`~jaxsharp.beam.BeamModel`).
        surfaces: tuple of :class:`AttachedSurface` (lattice attached to beam nodes).
        rho: air density (kg/m^3).
        gravity: g (m/s^2) acting along -z_g; 0 switches gravity off.
        thrust_direction: (p, 3) unit direction of each propeller force in its node's triad
            (a follower force; ``(-1, 0, 0)`` is forward along the undeformed chord).
        core_radius: vortex core radius (m) of the UVLM.
        thrust_nodes: static (p,) beam nodes of the propellers (massless point forces).
        control_names: static names of the control inputs, e.g. ``("aileron", "elevator",
            "rudder")``; ``controls`` arrays are ordered like this.
        free_flying: static; True for an aircraft (reference node clamped to A, rigid-body DOFs).
        reference_node: static; the node at the origin of A.
        name: static label of the case.
    """

    beam: BeamModel
    surfaces: tuple[AttachedSurface, ...]
    rho: Float[Array, ""]
    gravity: Float[Array, ""]
    thrust_direction: Float[Array, "p 3"]
    core_radius: Float[Array, ""]
    thrust_nodes: tuple[int, ...] = eqx.field(static=True)
    control_names: tuple[str, ...] = eqx.field(static=True)
    free_flying: bool = eqx.field(static=True)
    reference_node: int = eqx.field(static=True)
    name: str = eqx.field(static=True)

    def __init__(self, beam, surfaces, rho, *, gravity=9.81, thrust_nodes=(),
                 thrust_direction=None, control_names=(), free_flying=False, reference_node=0,
                 core_radius=1e-4, name="model"):
        self.beam = beam
        self.surfaces = tuple(surfaces)
        self.rho = jnp.asarray(rho, jnp.float64)
        self.gravity = jnp.asarray(gravity, jnp.float64)
        self.thrust_nodes = tuple(int(k) for k in thrust_nodes)
        p = len(self.thrust_nodes)
        td = (jnp.tile(jnp.array([-1.0, 0.0, 0.0]), (p, 1)) if thrust_direction is None
              else jnp.asarray(thrust_direction, jnp.float64).reshape(p, 3))
        self.thrust_direction = td
        self.core_radius = jnp.asarray(core_radius, jnp.float64)
        self.control_names = tuple(control_names)
        self.free_flying = bool(free_flying)
        self.reference_node = int(reference_node)
        self.name = str(name)

    def __check_init__(self):
        if not isinstance(self.beam, BeamModel):
            raise ValueError("AeroelasticModel.beam must be a jaxsharp.beam.BeamModel.")
        if not all(isinstance(s, AttachedSurface) for s in self.surfaces):
            raise ValueError("AeroelasticModel.surfaces must be AttachedSurface objects (use "
                             "jaxsharp.coupled.attach_surface).")
        concrete = not isinstance(self.rho, jax.core.Tracer)
        if concrete and not float(self.rho) > 0:
            raise ValueError(f"AeroelasticModel.rho (air density, kg/m^3) must be > 0; got "
                             f"{float(self.rho)}.")
        if concrete and float(self.gravity) < 0:
            raise ValueError(f"AeroelasticModel.gravity (m/s^2) must be >= 0; got "
                             f"{float(self.gravity)}.")
        n = self.beam.n_nodes
        for k in self.thrust_nodes + (self.reference_node,):
            if not 0 <= k < n:
                raise ValueError(f"AeroelasticModel: node index {k} out of range [0, {n}) "
                                 "(thrust_nodes / reference_node).")
        n_ctrl = len(self.control_names)
        for s in self.surfaces:
            for ch in s.controls:
                if not 0 <= ch.channel < n_ctrl:
                    raise ValueError(f"AeroelasticModel: surface '{s.name}' uses control channel "
                                     f"{ch.channel} but control_names has {n_ctrl} entries.")
        if self.free_flying and tuple(self.beam.clamped_nodes) != (self.reference_node,):
            raise ValueError("AeroelasticModel: a free-flying model must clamp exactly its "
                             f"reference node {self.reference_node} to A; beam.clamped_nodes is "
                             f"{self.beam.clamped_nodes}.")

    @property
    def n_controls(self) -> int:
        return len(self.control_names)

    @property
    def n_thrust(self) -> int:
        return len(self.thrust_nodes)

    def control_index(self, name: str) -> int:
        """Index of a named control input (ValueError naming the known ones)."""
        if name not in self.control_names:
            raise ValueError(f"unknown control '{name}'; this model has {self.control_names}.")
        return self.control_names.index(name)


def lattice(model: AeroelasticModel, q, q_dot=None, controls=None, controls_dot=None):
    """Deformed lattice and vertex velocities relative to A for nodal state ``q`` (n, 6)."""
    q_dot = jnp.zeros_like(q) if q_dot is None else q_dot
    controls = jnp.zeros(model.n_controls) if controls is None else jnp.asarray(controls)
    controls_dot = jnp.zeros_like(controls) if controls_dot is None else controls_dot
    return lattice_from_beam(model.surfaces, q, q_dot, controls, controls_dot)


def thrust_loads(model: AeroelasticModel, thrust) -> Float[Array, "n 6"]:
    """Follower nodal loads (n, 6) of the propellers; ``thrust`` (p,) N each."""
    out = jnp.zeros((model.beam.n_nodes, 6))
    if model.n_thrust == 0:
        return out
    idx = np.asarray(model.thrust_nodes)
    f = jnp.asarray(thrust).reshape(-1)[:, None] * model.thrust_direction
    return out.at[idx, :3].add(f)


def structural_loads(model: AeroelasticModel, aero_nodal_a, thrust, gravity_a) -> BeamLoads:
    """:class:`BeamLoads` from aerodynamic nodal loads (n, 6) in A, thrust (p,), gravity (3,)."""
    base = zero_loads(model.beam)
    return BeamLoads(aero_nodal_a, thrust_loads(model, thrust), base.distributed_a, gravity_a)


def rigid_body_resultant(model: AeroelasticModel, q, generalized) -> Float[Array, "6"]:
    """Total force and moment about the origin of A (6,) equivalent to nodal generalized forces.

    ``generalized`` (n, 6) are forces conjugate to ``q``: a rigid virtual displacement
    ``(dr, dtheta)`` of the whole structure moves node k by ``dr + dtheta x R_k`` and rotates it
    by ``dpsi = T^-1 C^T dtheta``, so ``F = sum Q_R`` and
    ``M = sum R x Q_R + C T^-T Q_psi``.
    """
    from ..beam import rigid_resultants

    return rigid_resultants(model.beam, q, generalized)
