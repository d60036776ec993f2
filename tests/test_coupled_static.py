"""Static aeroelastic equilibrium of the clamped Patil wing (steady VLM + nonlinear beam)."""

import jax.numpy as jnp
import numpy as np

from jaxsharp.beam import static_residual
from jaxsharp.cases import patil_wing
from jaxsharp.coupled import static_aeroelastic, structural_loads

ALPHA = np.deg2rad(2.0)


def test_static_aeroelastic_converges_and_amplifies_towards_divergence():
    """Tip deflection grows faster than the dynamic pressure as U approaches divergence
    (about 37 m/s for the Patil wing): the aeroelastic amplification 1/(1 - q/q_D) of a wing whose
    twist increases the lift. Checked between 15 and 30 m/s with a coarse mesh."""
    model = patil_wing(n_elements=8, m_chordwise=2)
    tips, lifts = [], []
    for u in (15.0, 30.0):
        sol = static_aeroelastic(model, jnp.asarray(u), jnp.asarray(ALPHA))
        assert bool(sol.converged)
        # the returned state is an equilibrium of the full nonlinear residual
        loads = structural_loads(model, sol.aero_nodal_a, jnp.zeros(0), jnp.zeros(3))
        res = static_residual(model.beam, loads, sol.q)
        assert float(jnp.max(jnp.abs(res[1:]))) < 1e-5
        # the lumped nodal forces carry the whole aerodynamic force
        np.testing.assert_allclose(sol.aero_nodal_a[:, :3].sum(0), sol.force_a, rtol=1e-10)
        tips.append(float(sol.q[-1, 2]))
        lifts.append(float(sol.lift_n))
    q_ratio = (30.0 / 15.0) ** 2
    assert tips[1] / tips[0] > 1.2 * q_ratio
    assert lifts[1] / lifts[0] > q_ratio
