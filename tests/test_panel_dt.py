"""jaxsharp.coupled.panel_dt: the convective time step c / M / U of a model's first surface."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsharp.cases import goland_wing, hale, patil_wing
from jaxsharp.coupled import panel_dt, panel_length

SMALL_HALE = dict(n_wing=8, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=1)


@pytest.mark.parametrize("build, chord_m, m", [
    (lambda: hale(**SMALL_HALE), 1.0, 1),                      # the tests' coarse hale
    (lambda: hale(n_wing=16, n_tail=4, n_fin=2, n_fuselage=5, m_chordwise=4), 1.0, 4),
    (lambda: patil_wing(n_elements=4, m_chordwise=4), 1.0, 4),
    (lambda: goland_wing(n_elements=4, m_chordwise=8), 1.8288, 8),  # 6 ft chord
])
def test_panel_dt_is_chord_over_panels_over_speed(build, chord_m, m):
    model = build()
    u = 30.0
    dt = panel_dt(model, u)
    assert dt.shape == () and dt.dtype == jnp.float64
    np.testing.assert_allclose(float(dt), chord_m / m / u, rtol=1e-15)
    # the rule it replaces (tests/test_design.py's models, the linear recipes): the chord of
    # the first spanwise station, |TE - LE|: the same on these straight, untwisted surfaces
    v = np.asarray(model.surfaces[0].offsets_a)
    assert float(dt) == np.linalg.norm(v[-1, 0] - v[0, 0]) / (v.shape[0] - 1) / u
    np.testing.assert_allclose(float(panel_length(model)), chord_m / m, rtol=1e-15)


def test_panel_dt_traced():
    model = hale(**SMALL_HALE)
    plain = panel_dt(model, 25.0)
    assert float(eqx.filter_jit(panel_dt)(model, 25.0)) == float(plain)
    assert float(jax.jit(lambda u: panel_dt(model, u))(25.0)) == float(plain)
    speeds = jnp.array([10.0, 25.0, 40.0])
    np.testing.assert_allclose(jax.vmap(lambda u: panel_dt(model, u))(speeds), 1.0 / speeds,
                               rtol=1e-15)
    np.testing.assert_allclose(jax.grad(lambda u: panel_dt(model, u))(25.0), -1.0 / 25.0**2,
                               rtol=1e-14)


def test_panel_dt_needs_a_surface():
    model = hale(**SMALL_HALE)
    bare = eqx.tree_at(lambda m: m.surfaces, model, ())
    with pytest.raises(ValueError, match="no lifting surface"):
        panel_dt(bare, 30.0)
    with pytest.raises(ValueError, match="panel_length: model"):
        panel_length(bare)
