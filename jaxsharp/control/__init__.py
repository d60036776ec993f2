"""Control laws for the coupled march (:func:`jaxsharp.coupled.simulate`): controllers are
modules with their gains as leaves and their own state in the march's carry. A discrete MIMO
:class:`PID` (derivative filter, saturation and rate limits, anti-windup) runs in the march through
:class:`PIDController`, and around a linear plant through :func:`close_loop` (the closed-loop
descriptor system; eigenvalues by :func:`jaxsharp.linear.eigen`), :func:`critical_gain` and
:func:`simulate_closed_loop` (limited, differentiable with respect to the gains). A
:class:`SensorFilter` (notch, lead-lag, low-pass sections) filters a PID's measurements in all of
them."""

from ._closed_loop import ClosedLoopResponse as ClosedLoopResponse
from ._closed_loop import close_loop as close_loop
from ._closed_loop import critical_gain as critical_gain
from ._closed_loop import pid_state_space as pid_state_space
from ._closed_loop import simulate_closed_loop as simulate_closed_loop
from ._controller import AbstractController as AbstractController
from ._controller import Proportional as Proportional
from ._filter import SensorFilter as SensorFilter
from ._gla import ClosedLoopPeaks as ClosedLoopPeaks
from ._gla import LoopStability as LoopStability
from ._gla import closed_loop_encounter as closed_loop_encounter
from ._gla import closed_loop_matrix as closed_loop_matrix
from ._gla import closed_loop_stability as closed_loop_stability
from ._gla import closed_loop_sweep as closed_loop_sweep
from ._gla import critical_loop_gain as critical_loop_gain
from ._pid import PID as PID
from ._pid import PIDController as PIDController
from ._pid import PIDControllerState as PIDControllerState
from ._pid import PIDState as PIDState
from ._tuning import GLALoss as GLALoss
from ._tuning import TuningResult as TuningResult
from ._tuning import gla_loss as gla_loss
from ._tuning import ks as ks
from ._tuning import tune_gla as tune_gla
