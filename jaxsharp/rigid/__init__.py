"""Rigid-body kinematics of the body frame A in G: quaternion, Euler angles, gravity, path."""

from ._kinematics import euler_angles as euler_angles
from ._kinematics import euler_rate as euler_rate
from ._kinematics import euler_rate_matrix as euler_rate_matrix
from ._kinematics import gravity_a as gravity_a
from ._kinematics import gravity_g as gravity_g
from ._kinematics import position_g_dot as position_g_dot
from ._kinematics import position_g_step as position_g_step
from ._kinematics import quat_ga_normalize as quat_ga_normalize
from ._kinematics import quat_ga_rate as quat_ga_rate
from ._kinematics import quat_ga_step as quat_ga_step
