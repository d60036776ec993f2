"""The flutter speed of the coupled (UVLM + beam) Patil wing is differentiable: d V_f / d GJ by
``flutter_speed`` (implicit function theorem on Re s(V, GJ) = 0, eigenvalue derivatives from the
pencil's left and right eigenvectors, jvps of the jacfwd linearization) against central finite
differences of the flutter speed itself.

Coarse Patil wing (4 elements, M = 4, 8-chord frozen wake closed far downstream, weak
coupling, 232 states): flutter 31.10 m/s at 23.6 rad/s (8 elements and M = 8 give 32.26 m/s at
22.9 rad/s; reference 32.21 m/s at 22.61 rad/s). Measured: d V_f / d GJ = 1.6142e-3 (m/s) per
N m^2 (+10 % GJ: about +1.6 m/s), central differences (step 1e-3 GJ) agree to 1.2e-7.

Slow: the first flutter solve compiles the jvp of the linearization (about 10 min on the
loaded 2-core machine; the differences then take seconds).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsharp.linear as jl
from jaxsharp.beam import reference_state
from jaxsharp.cases import patil_wing
from jaxsharp.coupled import CoupledSettings
from jaxsharp.uvlm import FrozenWake

M_CHORD = 4
SETTINGS = CoupledSettings(free_flying=False, m_wake=8 * M_CHORD, wake=FrozenWake())
MODEL = patil_wing(n_elements=4, m_chordwise=M_CHORD)
Q0 = reference_state(MODEL.beam)
GJ0 = 1e4  # N m^2, Patil's torsional stiffness


def _with_gj(model, factor):
    k = model.beam.stiffness
    return eqx.tree_at(lambda m: m.beam.stiffness, model, k.at[:, 3, 3].multiply(factor))


@eqx.filter_jit
def _system(speed, factor):
    return jl.linearize_clamped_wing(_with_gj(MODEL, factor), speed, SETTINGS, q=Q0)


def _flutter(factor):
    return jl.flutter_speed(_system, factor, 31.0, s_guess=23.6j)


@pytest.mark.slow  # ~15 min: compiles the linearization's jvp (module docstring)
def test_flutter_speed_derivative_in_gj_matches_finite_differences():
    factor = jnp.asarray(1.0)
    point, tangent = jax.jvp(_flutter, (factor,), (jnp.asarray(1.0),))
    h = 1e-3
    fd = (float(_flutter(factor + h).speed_m_s) - float(_flutter(factor - h).speed_m_s)) / (2 * h)
    dv_dgj = float(tangent.speed_m_s) / GJ0
    print(f"flutter {float(point.speed_m_s):.4f} m/s at {float(point.frequency_rad_s):.3f} "
          f"rad/s; dV_f/dGJ {dv_dgj:.4e} (m/s)/(N m^2), finite differences {fd / GJ0:.4e}")
    assert abs(float(point.eigenvalue.real)) < 1e-8
    assert 28.0 < float(point.speed_m_s) < 34.0
    # more torsional stiffness delays flutter
    assert float(tangent.speed_m_s) > 0.0
    np.testing.assert_allclose(float(tangent.speed_m_s), fd, rtol=1e-4)
