"""Reverse mode of the UVLM (issue 16): velocity evaluations transposed by the closed-form
adjoint (``jaxsharp.uvlm._biot_savart.velocity_sum_adjoint``) give the plain (JAX-linearized)
gradients to round-off, equal forward mode and central differences, and survive ``jit`` and
``vmap``."""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import CHEAP_COMPILE, finite_difference_jvp

from jaxsharp import uvlm
from jaxsharp.uvlm import _influence, _steady

# a twisted 3 x 6 rectangular wing. The core radius (5 cm) is far above the FD step: segment
# midpoints lie on the lines of collinear neighbours, where the regularised velocity varies on
# the core's scale (FD truncation ~ (eps / rc)^2, see test_uvlm_steady).
WING = uvlm.build_surface(jnp.array([0.0, -2.0, 0.0]), 1.0, 4.0, 3, 6, twist=0.05)
ALPHA = jnp.asarray(0.08)
RC = 0.05
EPS = 1e-5
cheap_jit = functools.partial(jax.jit, compiler_options=CHEAP_COMPILE)


@pytest.fixture
def plain(monkeypatch):
    """Switch to the plain derivative of the blocks (the path before issue 16). The jitted
    entry points are replaced by their Python bodies, so that the plain program is traced
    afresh rather than taken from the trace cache of the lean one."""
    def use():
        monkeypatch.setattr(_influence, "_CLOSED_FORM_ADJOINT", False)
        for mod, name in [(uvlm, "steady_aero"), (_steady, "steady_solve"),
                          (uvlm, "uvlm_step"), (uvlm, "init_state")]:
            monkeypatch.setattr(mod, name, getattr(mod, name).__wrapped__)
    return use


def _steady_scalar(v, alpha):
    r = uvlm.steady_aero((WING.with_vertices(v),), 1.0, alpha, 1.0, core_radius=RC,
                         wake_length=jnp.asarray(50.0))
    return r.cl + 3.0 * r.cdi + 0.1 * r.moment_a[1]


def _step_fn():
    """A scalar of one free-wake step (circulations, wake vertices, loads) of a 2 x 3 wing
    from a given state, as a function of vertices, vertex velocities, circulations and the
    free stream (every kernel argument moves)."""
    s = uvlm.build_surface(jnp.array([0.0, -1.0, 0.0]), 1.0, 2.0, 2, 3, twist=0.03)
    dt = jnp.asarray(0.25)

    def f(v, vel, gam, u_inf):
        flow = uvlm.FlowConditions(u_inf)
        lat = (s.with_vertices(v),)
        st = uvlm.init_state(lat, flow, dt, 3)
        st = eqx.tree_at(lambda x: (x.circulation, x.wake_circulation), st,
                         ((gam[:2],), (gam[2:],)))
        new, loads = uvlm.uvlm_step(lat, (vel,), flow, st, dt, 1.0, wake=uvlm.FreeWake(2),
                                    core_radius=RC)
        return (jnp.sum(jnp.sin(new.circulation[0])) + jnp.sum(new.wake_vertices_a[0] ** 2)
                + jnp.sum(jnp.cos(loads.panel_force_a[0])) + loads.moment_a[0])

    key = jax.random.split(jax.random.PRNGKey(0), 6)
    primals = (s.vertices_a, 0.1 * jax.random.normal(key[0], s.vertices_a.shape),
               0.1 * jax.random.normal(key[1], (5, 3)), jnp.array([1.0, 0.0, 0.08]))
    tangents = (jax.random.normal(key[2], s.vertices_a.shape),
                jax.random.normal(key[3], s.vertices_a.shape),
                jax.random.normal(key[4], (5, 3)), jnp.array([0.1, 0.2, -0.3]))
    return f, primals, tangents


def _dot(a, b):
    return sum(float(jnp.sum(x * y)) for x, y in zip(jax.tree_util.tree_leaves(a),
                                                      jax.tree_util.tree_leaves(b),
                                                      strict=True))


def _check(f, primals, tangents, plain, batch=None):
    """lean grad == plain grad (1e-12 relative), <grad, t> == jvp (1e-10) == central
    differences (1e-6 relative: eps 1e-5 against a 5 cm core, truncation ~1e-8, round-off
    ~1e-11); with ``batch`` (a second value of the last argument) vmap of the gradient over the
    two equals the single gradient (1e-12). One program for the lean gradient, the jvp, the
    differences and the batch, one for the plain gradient (both at XLA's cheapest level)."""
    argnums = tuple(range(len(primals)))
    grad = jax.grad(f, argnums)

    def lean(*p):
        out = grad(*p), jax.jvp(f, p, tangents)[1], finite_difference_jvp(f, p, tangents, EPS)
        if batch is None:
            return out
        last = jnp.stack([p[-1], batch])
        return out + (jax.vmap(lambda x: grad(*p[:-1], x))(last),)

    res = cheap_jit(lean)(*primals)
    g, jv, fd = res[:3]
    plain()
    g_plain = cheap_jit(grad)(*primals)
    for a, b in zip(g, g_plain, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * float(jnp.max(jnp.abs(b))))
    np.testing.assert_allclose(_dot(g, tangents), float(jv), rtol=1e-10)
    np.testing.assert_allclose(float(jv), float(fd), rtol=1e-6)
    if batch is not None:
        for a, b in zip(res[3], g, strict=True):
            np.testing.assert_allclose(a[0], b, rtol=1e-12, atol=1e-14)
    return g


def test_steady_gradient_lean_equals_plain_forward_and_fd(plain):
    """d(CL + 3 CDi + 0.1 Cm)/d(vertices, alpha) of the steady solve; vmap over alpha."""
    t = (jax.random.normal(jax.random.PRNGKey(3), WING.vertices_a.shape), jnp.asarray(0.7))
    _check(_steady_scalar, (WING.vertices_a, ALPHA), t, plain, batch=jnp.asarray(0.02))


def test_step_gradient_lean_equals_plain_forward_and_fd(plain):
    """One free-wake step (AB2): vertices, vertex velocities, circulations, free stream."""
    f, primals, tangents = _step_fn()
    _check(f, primals, tangents, plain)
