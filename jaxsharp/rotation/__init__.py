"""Rotations: the one home of jaxsharp's rotation conventions (see :mod:`jaxsharp.conventions`)."""

from ._crv import crv_rescale as crv_rescale
from ._crv import crv_tangent as crv_tangent
from ._crv import crv_tangent_inv as crv_tangent_inv
from ._crv import crv_to_dcm as crv_to_dcm
from ._crv import dcm_to_crv as dcm_to_crv
from ._crv import rotation_x as rotation_x
from ._crv import rotation_y as rotation_y
from ._crv import rotation_z as rotation_z
from ._crv import skew as skew
from ._crv import unskew as unskew
from ._quaternion import crv_to_quat as crv_to_quat
from ._quaternion import dcm_to_euler as dcm_to_euler
from ._quaternion import dcm_to_quat as dcm_to_quat
from ._quaternion import euler_to_dcm as euler_to_dcm
from ._quaternion import euler_to_quat as euler_to_quat
from ._quaternion import quat_conjugate as quat_conjugate
from ._quaternion import quat_multiply as quat_multiply
from ._quaternion import quat_normalize as quat_normalize
from ._quaternion import quat_rate as quat_rate
from ._quaternion import quat_to_crv as quat_to_crv
from ._quaternion import quat_to_dcm as quat_to_dcm
from ._quaternion import quat_to_euler as quat_to_euler
