"""Geometrically-exact composite beam: model, energies, static solve, modes, dynamics.

Model and loads (``_model``), energies and element-wise assembly (``_energy``), the nonlinear
static solve (``_static``), natural modes (``_modes``) and the Newmark-beta dynamics of clamped
and free-flying beams (``_dynamics``).
"""

from ._dynamics import RESULT_MAX_STEPS as RESULT_MAX_STEPS
from ._dynamics import RESULT_NONFINITE as RESULT_NONFINITE
from ._dynamics import RESULT_SUCCESS as RESULT_SUCCESS
from ._dynamics import DynamicsSolution as DynamicsSolution
from ._dynamics import DynamicState as DynamicState
from ._dynamics import Newmark as Newmark
from ._dynamics import NewtonStats as NewtonStats
from ._dynamics import damping_matrix as damping_matrix
from ._dynamics import equations_of_motion as equations_of_motion
from ._dynamics import initial_state as initial_state
from ._dynamics import momentum_g as momentum_g
from ._dynamics import newmark_residual as newmark_residual
from ._dynamics import newmark_solve as newmark_solve
from ._dynamics import newmark_step as newmark_step
from ._dynamics import newmark_tangent as newmark_tangent
from ._dynamics import rescale_rotations as rescale_rotations
from ._dynamics import rigid_resultants as rigid_resultants
from ._dynamics import simulate as simulate
from ._dynamics import tangent_matrices as tangent_matrices
from ._dynamics import total_energy as total_energy
from ._energy import element_lengths as element_lengths
from ._energy import element_strains as element_strains
from ._energy import external_forces as external_forces
from ._energy import internal_forces as internal_forces
from ._energy import kinetic_energy as kinetic_energy
from ._energy import mass_matrix as mass_matrix
from ._energy import potential_energy_gravity as potential_energy_gravity
from ._energy import static_residual as static_residual
from ._energy import strain_energy as strain_energy
from ._energy import tangent_stiffness as tangent_stiffness
from ._model import BeamLoads as BeamLoads
from ._model import BeamModel as BeamModel
from ._model import IndexArray as IndexArray
from ._model import add_lumped_masses as add_lumped_masses
from ._model import arc_beam as arc_beam
from ._model import beam_from_nodes as beam_from_nodes
from ._model import check_loads as check_loads
from ._model import free_dofs as free_dofs
from ._model import from_free as from_free
from ._model import join_beams as join_beams
from ._model import patil_wing_beam as patil_wing_beam
from ._model import reference_state as reference_state
from ._model import section_mass as section_mass
from ._model import section_stiffness as section_stiffness
from ._model import straight_beam as straight_beam
from ._model import to_free as to_free
from ._model import zero_loads as zero_loads
from ._modes import MODE_KINDS as MODE_KINDS
from ._modes import Modes as Modes
from ._modes import mode_energy_fractions as mode_energy_fractions
from ._modes import mode_labels as mode_labels
from ._modes import natural_modes as natural_modes
from ._static import STATIC_MAX_STEPS_REACHED as STATIC_MAX_STEPS_REACHED
from ._static import STATIC_NONFINITE as STATIC_NONFINITE
from ._static import STATIC_SUCCESS as STATIC_SUCCESS
from ._static import StaticSolution as StaticSolution
from ._static import rescale_free as rescale_free
from ._static import solve_static as solve_static
