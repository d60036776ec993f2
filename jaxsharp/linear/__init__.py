"""Linearization of any discrete step with jax, descriptor state spaces, stability and flutter.

The coupled system: ``linearize_system(system, state)`` linearizes one step of a
:class:`~jaxsharp.coupled.CoupledSystem` about a :class:`~jaxsharp.coupled.SystemState` (frozen
wake substituted) and returns a :class:`SystemLinearization` (the operating point and its
:class:`DescriptorStateSpace`); it is the one compiled program behind the recipes
``linearize_clamped_wing`` (a wind-tunnel wing at a speed) and ``linearize_trimmed_aircraft``
(trim, then linearize), and ``linearize_coupled`` is its traced core on explicit arguments.

Any step: ``linearize`` (implicit step ``R(x_next, x, u) = 0``) and ``linearize_step`` (explicit
``x+ = f(x, u)``) give a :class:`DescriptorStateSpace` ``E x+ = A x + B u, y = C x + D u`` by
``jax.jacfwd``; ``tangent``/``tangent_step`` give the matrix-free :class:`TangentSystem` (the
``jax.linearize`` tangent map of the step). ``eigen`` computes discrete and continuous
eigenvalues (dense QZ after exact elimination of constraint rows, or shift-invert Arnoldi),
``flight_mode_labels`` names them, ``gust_inputs`` gives the gust input sequence of a field
(``linearize_coupled(gust=True)``), ``eigen_sweep``/``find_crossings``/``flutter_speed`` give
flutter and divergence, the flutter speed being differentiable. ``linearize_trimmed_aircraft``
and ``aircraft_stability`` give the labelled flight and aeroelastic modes of a trimmed
free-flying aircraft.
"""

from ._aircraft import AircraftLinearization as AircraftLinearization
from ._aircraft import aircraft_stability as aircraft_stability
from ._aircraft import kinetic_energy_scales as kinetic_energy_scales
from ._aircraft import linearize_at_trim as linearize_at_trim
from ._aircraft import linearize_trimmed_aircraft as linearize_trimmed_aircraft
from ._coupled import coupled_equilibrium as coupled_equilibrium
from ._coupled import coupled_outputs as coupled_outputs
from ._coupled import coupled_residual as coupled_residual
from ._coupled import coupled_state_vector as coupled_state_vector
from ._coupled import equilibrium_residual as equilibrium_residual
from ._coupled import free_nodes as free_nodes
from ._coupled import gust_input_names as gust_input_names
from ._coupled import linearize_clamped_wing as linearize_clamped_wing
from ._coupled import linearize_coupled as linearize_coupled
from ._eigen import Eigen as Eigen
from ._eigen import FlightModeGroups as FlightModeGroups
from ._eigen import discrete_eigenvalues as discrete_eigenvalues
from ._eigen import eigen as eigen
from ._eigen import flight_mode_labels as flight_mode_labels
from ._eigen import left_right_vectors as left_right_vectors
from ._eigen import reduce_pencil as reduce_pencil
from ._eigen import to_continuous as to_continuous
from ._flutter import EigenSweep as EigenSweep
from ._flutter import FlutterPoint as FlutterPoint
from ._flutter import FlutterResult as FlutterResult
from ._flutter import eigen_sweep as eigen_sweep
from ._flutter import find_crossings as find_crossings
from ._flutter import flutter_speed as flutter_speed
from ._gust import collocation_points_g as collocation_points_g
from ._gust import gust_inputs as gust_inputs
from ._linearize import TangentSystem as TangentSystem
from ._linearize import linearize as linearize
from ._linearize import linearize_step as linearize_step
from ._linearize import tangent as tangent
from ._linearize import tangent_step as tangent_step
from ._names import Layout as Layout
from ._names import make_layout as make_layout
from ._statespace import DescriptorStateSpace as DescriptorStateSpace
from ._statespace import LinearResponse as LinearResponse
from ._statespace import from_matrices as from_matrices
from ._system import SystemLinearization as SystemLinearization
from ._system import linearize_system as linearize_system
from ._wing_flutter import WingFlutter as WingFlutter
from ._wing_flutter import wing_flutter as wing_flutter
