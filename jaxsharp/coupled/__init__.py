"""Coupling of the beam and the UVLM: mapping, static aeroelasticity, trim, time marching.

The march: a :class:`CoupledSystem` (model, time step, integrator / wake / coupling strategies),
its :class:`SystemState`, and :func:`simulate` (open loop or with a controller module). The
older :func:`coupled_step` / :func:`coupled_simulate` with :class:`CoupledSettings` remain.
"""

from ._continuation import ContinuationSolution as ContinuationSolution
from ._continuation import continuation_solve as continuation_solve
from ._continuation import static_continuation as static_continuation
from ._dynamics import CoupledOutputs as CoupledOutputs
from ._dynamics import CoupledSettings as CoupledSettings
from ._dynamics import CoupledSolution as CoupledSolution
from ._dynamics import CoupledState as CoupledState
from ._dynamics import coupled_initial_state as coupled_initial_state
from ._dynamics import coupled_simulate as coupled_simulate
from ._dynamics import coupled_step as coupled_step
from ._dynamics import flow_conditions as flow_conditions
from ._dynamics import predict_state as predict_state
from ._dynamics import trimmed_initial_state as trimmed_initial_state
from ._dynamics import wing_monitor_nodes as wing_monitor_nodes
from ._inputs import doublet as doublet
from ._inputs import step_input as step_input
from ._mapping import AttachedSurface as AttachedSurface
from ._mapping import ControlChannel as ControlChannel
from ._mapping import attach_surface as attach_surface
from ._mapping import lattice_from_beam as lattice_from_beam
from ._mapping import nodal_aero_loads as nodal_aero_loads
from ._mapping import surface_vertices as surface_vertices
from ._model import AeroelasticModel as AeroelasticModel
from ._model import lattice as lattice
from ._model import rigid_body_resultant as rigid_body_resultant
from ._model import structural_loads as structural_loads
from ._model import thrust_loads as thrust_loads
from ._newton import NEWTON_MAX_STEPS_REACHED as NEWTON_MAX_STEPS_REACHED
from ._newton import NEWTON_NONFINITE as NEWTON_NONFINITE
from ._newton import NEWTON_SUCCESS as NEWTON_SUCCESS
from ._newton import NewtonSolution as NewtonSolution
from ._newton import newton_solve as newton_solve
from ._static import TRIM_IMPLAUSIBLE as TRIM_IMPLAUSIBLE
from ._static import TRIM_MAX_ALPHA as TRIM_MAX_ALPHA
from ._static import DragBreakdown as DragBreakdown
from ._static import StaticAeroelasticSolution as StaticAeroelasticSolution
from ._static import TrimSolution as TrimSolution
from ._static import WingSummary as WingSummary
from ._static import divergence_matrices as divergence_matrices
from ._static import divergence_sweep as divergence_sweep
from ._static import drag_breakdown as drag_breakdown
from ._static import freestream_a as freestream_a
from ._static import gravity_in_a as gravity_in_a
from ._static import static_aeroelastic as static_aeroelastic
from ._static import static_divergence_speed as static_divergence_speed
from ._static import steady_loads as steady_loads
from ._static import trim as trim
from ._static import wing_summary as wing_summary
from ._system import AbstractCoupling as AbstractCoupling
from ._system import CoupledSystem as CoupledSystem
from ._system import Inputs as Inputs
from ._system import NewmarkBeta as NewmarkBeta
from ._system import QuasiNewton as QuasiNewton
from ._system import Strong as Strong
from ._system import SystemSolution as SystemSolution
from ._system import SystemState as SystemState
from ._system import Weak as Weak
from ._system import check_system_state as check_system_state
from ._system import default_coupling as default_coupling
from ._system import simulate as simulate
from ._timestep import panel_dt as panel_dt
from ._timestep import panel_length as panel_length
