"""Unsteady vortex-lattice method (UVLM) in the body frame A (see :mod:`jaxsharp.conventions`).

Lifting surfaces are vertex grids ``(M+1, N+1, 3)`` in A; a lattice is a tuple of
:class:`Surface`. :func:`uvlm_step` is the pure time step, :func:`simulate` a ``lax.scan`` over
prescribed motion, :func:`steady_solve` / :func:`steady_aero` the steady solution,
:func:`trefftz_plane` its far-field lift and induced drag.
"""

from ._biot_savart import safe_norm as safe_norm
from ._biot_savart import segment_velocity as segment_velocity
from ._flow import FlowConditions as FlowConditions
from ._influence import grid_velocity as grid_velocity
from ._influence import ring_influence as ring_influence
from ._influence import segment_strengths as segment_strengths
from ._lattice import ControlSurface as ControlSurface
from ._lattice import RingGeometry as RingGeometry
from ._lattice import Surface as Surface
from ._lattice import build_surface as build_surface
from ._lattice import collocation_points as collocation_points
from ._lattice import panel_areas as panel_areas
from ._lattice import ring_geometry as ring_geometry
from ._lattice import ring_vertices as ring_vertices
from ._lattice import validate_lattice as validate_lattice
from ._lattice import validate_velocities as validate_velocities
from ._loads import UVLMLoads as UVLMLoads
from ._loads import lift_drag_directions as lift_drag_directions
from ._steady import SteadyAeroResult as SteadyAeroResult
from ._steady import horseshoe_wake as horseshoe_wake
from ._steady import steady_aero as steady_aero
from ._steady import steady_solve as steady_solve
from ._system import bound_influence_matrix as bound_influence_matrix
from ._system import lattice_data as lattice_data
from ._system import wake_influence_matrix as wake_influence_matrix
from ._trefftz import TrefftzResult as TrefftzResult
from ._trefftz import trefftz_plane as trefftz_plane
from ._unsteady import UVLMState as UVLMState
from ._unsteady import induced_velocity as induced_velocity
from ._unsteady import init_state as init_state
from ._unsteady import simulate as simulate
from ._unsteady import uvlm_step as uvlm_step
from ._wake import FreeWake as FreeWake
from ._wake import FrozenWake as FrozenWake
from ._wake import PrescribedWake as PrescribedWake
from ._wake import WakeConvection as WakeConvection
from ._wake import straight_wake as straight_wake
