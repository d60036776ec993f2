"""Implicit differentiation of a root (jaxsharp._implicit), on a scalar-by-vector problem with a
closed-form derivative: ``x_i = p_i cos(x_i) + q`` (Kepler-like, one root per component)."""

import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np

from jaxsharp._implicit import implicit_root


def _residual(x, aux, inputs):
    del aux
    p, q = inputs
    return x - p * jnp.cos(x) - q


def _solve(inputs):
    """Newton in a while loop; aux = (iterations, converged)."""
    def body(c):
        x, k = c
        r = _residual(x, None, inputs)
        return x - r / (1 + inputs[0] * jnp.sin(x)), k + 1

    def cond(c):
        x, k = c
        return (k < 50) & (jnp.max(jnp.abs(_residual(x, None, inputs))) > 1e-15)

    x, k = jax.lax.while_loop(cond, body, (jnp.zeros_like(inputs[0]), jnp.array(0)))
    return x, (k, k < 50)


def _root(p, q):
    return implicit_root(_solve, _residual, (p, q), lx.LU())[0]


P = jnp.array([0.3, 0.5, 0.7])
Q = jnp.asarray(0.4)


def test_root_and_its_aux():
    x, (k, ok) = implicit_root(_solve, _residual, (P, Q), lx.LU())
    assert bool(ok) and int(k) < 10
    np.testing.assert_allclose(x, P * jnp.cos(x) + Q, rtol=0, atol=1e-15)


def test_forward_and_reverse_derivatives_equal_the_closed_form_and_differences():
    x = _root(P, Q)
    d = 1 + P * jnp.sin(x)  # dR/dx (diagonal)
    dx_dp_exact = jnp.diag(jnp.cos(x) / d)
    dx_dq_exact = 1 / d
    np.testing.assert_allclose(jax.jacfwd(_root)(P, Q), dx_dp_exact, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(jax.jacrev(_root)(P, Q), dx_dp_exact, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(jax.jacrev(_root, argnums=1)(P, Q), dx_dq_exact, rtol=1e-13)
    h = 1e-6  # central differences: truncation O(h^2) ~ 1e-12
    fd = (_root(P, Q + h) - _root(P, Q - h)) / (2 * h)
    np.testing.assert_allclose(fd, dx_dq_exact, rtol=1e-8)
    # jitted gradient equals the plain one
    g = lambda p: jnp.sum(_root(p, Q) ** 2)  # noqa: E731
    np.testing.assert_allclose(jax.jit(jax.grad(g))(P), jax.grad(g)(P), rtol=1e-15)


def test_second_derivative_matches_differences_of_the_first():
    f = lambda q: _root(P, q)  # noqa: E731
    d1 = jax.jacfwd(f)
    h = 1e-5
    fd = (d1(Q + h) - d1(Q - h)) / (2 * h)
    np.testing.assert_allclose(jax.jacfwd(d1)(Q), fd, rtol=1e-7)
    np.testing.assert_allclose(jax.jacrev(d1)(Q), fd, rtol=1e-7)
