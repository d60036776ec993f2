"""Frames, axes, units and names used throughout jaxsharp (the one written record).

Frames (suffix of a variable = the frame its components are expressed in)
---------------------------------------------------------------------------
- ``_g``  G, inertial, flat Earth: x_g, y_g horizontal, z_g **up**; gravity is
  ``GRAVITY_DIRECTION_G * g = (0, 0, -g)``.
- ``_a``  A, body-fixed, origin at the wing-root reference node: x_a **aft** along the chord
  (from leading to trailing edge), y_a **starboard** along the wing, z_a **up** (right handed;
  the SHARPy convention). A moves with translational velocity ``v_a`` and angular velocity
  ``w_a``, both expressed in A. A free stream of speed U with the aircraft at zero incidence is
  ``u_inf_a = (U, 0, 0)``: the air flows from the leading edge to the trailing edge.
- ``_b``  B, the material frame of a beam cross-section: x_b along the beam reference line,
  y_b and z_b the section axes. ``C_ab = crv_to_dcm(psi)`` for the nodal CRV ``psi``.

Rotation matrices are named by their letters: ``v_g = C_ga @ v_a``, ``C_gb = C_ga @ C_ab``.
Orientation of A in G: unit quaternion ``quat_ga = (w, x, y, z)`` (scalar first) with
``quat_to_dcm(quat_ga) = C_ga``; Euler angles ``(roll, pitch, yaw)`` about the A axes with
``C_ga = R_z(yaw) R_y(pitch) R_x(roll)``: positive pitch = nose up, positive roll = starboard
wing up, positive yaw = nose to port (the signs follow the A axes, x aft and z up).

Angle of attack: with the A frame pitched nose-up by ``alpha`` relative to a horizontal flight
path, the free stream seen in A is ``U (cos alpha, 0, sin alpha)``, i.e. it has a positive z_a
(upward) component through the lifting surfaces.

Units and arrays
----------------
SI throughout (m, s, kg, N, rad). Degrees only in names ending ``_deg`` at user-facing edges.
Vectors have their components last: ``(..., 3)`` or ``(..., 6)``; leading axes are entities
(nodes, elements, panels, time steps). Beam section vectors are ordered
``[gamma_x, gamma_y, gamma_z, kappa_x, kappa_y, kappa_z]`` (axial and shear strains, then twist
and the two bending curvatures) and section forces ``[F_x, F_y, F_z, M_x, M_y, M_z]`` in B.
Nodal degrees of freedom are ``[R_a (3), psi (3)]`` per node.
"""

import numpy as np

STANDARD_GRAVITY = 9.81
"""g in m/s^2 used by the built-in cases (the seed paper's value)."""

GRAVITY_DIRECTION_G = np.array([0.0, 0.0, -1.0])
"""Unit vector of gravity in the inertial frame G (z_g up)."""
