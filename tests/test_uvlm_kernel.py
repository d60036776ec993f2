"""Biot-Savart segment kernel and influence matrices: closed forms, NaN-free AD, mirror images."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from helpers import check_jvp_against_fd, check_transforms

from jaxsharp import uvlm
from jaxsharp.uvlm import _influence, _system


def closed_form(p, a, b):
    """Straight segment a->b, unit circulation: u = (cos t1 - cos t2) / (4 pi h) e_theta."""
    d = (b - a) / np.linalg.norm(b - a)
    r1, r2 = p - a, p - b
    foot = a + np.dot(r1, d) * d
    h = np.linalg.norm(p - foot)
    cos1 = np.dot(r1, d) / np.linalg.norm(r1)
    cos2 = np.dot(r2, d) / np.linalg.norm(r2)
    e = np.cross(d, (p - foot) / h)
    return (cos1 - cos2) / (4 * np.pi * h) * e


def test_segment_matches_closed_form():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b, p = rng.normal(size=(3, 3))
        u = np.asarray(uvlm.segment_velocity(jnp.asarray(p), jnp.asarray(a), jnp.asarray(b),
                                             1e-8))
        # tolerance: the Vatistas core changes the value by (rc/h)^4 / 2 ~ 1e-30 here
        np.testing.assert_allclose(u, closed_form(p, a, b), rtol=1e-10, atol=1e-14)


def test_infinite_line_limit_and_core():
    """A very long segment gives 1/(2 pi h); inside the core the Vatistas n=2 profile
    h / (2 pi sqrt(rc^4 + h^4)) holds, vanishing on the axis."""
    a, b = jnp.array([0.0, -1e6, 0.0]), jnp.array([0.0, 1e6, 0.0])
    rc = 0.1
    for h in [0.0, 0.01, 0.1, 1.0, 3.0]:
        p = jnp.array([0.0, 0.0, h])
        u = uvlm.segment_velocity(p, a, b, rc)
        expected = h / (2 * np.pi * np.sqrt(rc**4 + h**4))
        # tolerance: finite length 1e6 gives a relative error ~ (h/L)^2/2 < 1e-11
        np.testing.assert_allclose(float(u[0]), expected, rtol=1e-9,  # +x: right-handed about +y
                                   atol=1e-15)
        assert abs(float(u[1])) < 1e-15 and abs(float(u[2])) < 1e-15


def test_singular_points_are_nan_free():
    """On the axis, at an end point, on the extension and for a zero-length segment, values,
    gradients (reverse) and Jacobians (forward) are finite (double-where guards)."""
    o, e = jnp.zeros(3), jnp.array([1.0, 0.0, 0.0])
    p = jnp.stack([jnp.array([0.5, 0.0, 0.0]), o, jnp.array([2.0, 0.0, 0.0]),
                   jnp.array([0.3, 0.2, 0.1])])
    a = jnp.stack([o, o, o, o])
    b = jnp.stack([e, e, e, o])

    def f(p, a, b):
        u = uvlm.segment_velocity(p, a, b, 1e-3)
        return jnp.sum(u**2) + jnp.sum(u)

    val, grads = jax.jit(jax.vmap(jax.value_and_grad(f, argnums=(0, 1, 2))))(p, a, b)
    jac = jax.jit(jax.vmap(jax.jacfwd(lambda p, a, b: uvlm.segment_velocity(p, a, b, 1e-3))))(
        p, a, b)
    assert np.all(np.isfinite(np.asarray(val)))
    assert all(np.all(np.isfinite(np.asarray(g))) for g in grads)
    assert np.all(np.isfinite(np.asarray(jac)))
    np.testing.assert_allclose(val, 0.0, atol=1e-15)  # all four induce nothing there


def test_kernel_transforms_and_fd():
    key = jax.random.PRNGKey(1)
    pts = jax.random.normal(key, (5, 3, 3))
    f = jax.jit(lambda x: uvlm.segment_velocity(x[0], x[1], x[2], 1e-4))
    check_transforms(f, [pts])
    check_jvp_against_fd(f, (pts[0],))


def _wing(mirror, n=6, m=3):
    if mirror:
        return uvlm.build_surface(jnp.zeros(3), 1.0, 2.0, m, n, twist=0.05, dihedral=0.1,
                                  mirror=True)
    return uvlm.build_surface(jnp.zeros(3), 1.0, 2.0, m, n, twist=0.05, dihedral=0.1)


def test_mirror_image_equals_explicit_image():
    """A mirrored surface induces what the surface plus its explicit reflection (circulation of
    the same sign on the reflected grid, reversed spanwise order) induce."""
    s = _wing(False)
    v = s.vertices_a
    refl = (v * jnp.array([1.0, -1.0, 1.0]))[:, ::-1]
    gam = jnp.arange(1.0, 1.0 + s.m * s.n).reshape(s.m, s.n)
    pts = jnp.array([[0.3, 0.5, 0.2], [1.5, -0.7, -0.1], [-0.5, 0.0, 0.4]])
    g = uvlm.ring_vertices(v)
    gr = uvlm.ring_vertices(refl)
    u_m = jax.jit(lambda p, g, gam: _influence.grid_velocity_mirrored(p, g, gam, 1e-6, True))(
        pts, g, gam)
    u_e = jax.jit(lambda p, g, gr, gam: _influence.grid_velocity(p, g, gam, 1e-6)
                  + _influence.grid_velocity(p, gr, gam[:, ::-1], 1e-6))(pts, g, gr, gam)
    np.testing.assert_allclose(u_m, u_e, rtol=1e-12, atol=1e-14)


def test_blocked_equals_unblocked():
    s = _wing(True)
    g = uvlm.ring_vertices(s.vertices_a)
    gam = jnp.ones((s.m, s.n))
    pts = jax.random.normal(jax.random.PRNGKey(3), (37, 3))
    nrm = jnp.tile(jnp.array([0.0, 0.0, 1.0]), (37, 1))

    @eqx.filter_jit
    def both(chunk):
        return (_influence.grid_velocity_mirrored(pts, g, gam, 1e-6, True, chunk_size=chunk),
                _influence.ring_influence(pts, nrm, g, 1e-6, True, chunk))

    full, blocked = both(1000), both(8)
    np.testing.assert_allclose(blocked[0], full[0], rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(blocked[1], full[1], rtol=1e-13, atol=1e-15)


def test_influence_matrix_consistent_with_induced_velocity():
    """A_cb @ Gamma equals the normal component of the induced velocity at collocation points."""
    s = _wing(True)
    gam = jax.random.normal(jax.random.PRNGKey(2), (s.m, s.n))

    @jax.jit
    def both(v, gam):
        data = _system.lattice_data((s.with_vertices(v),), (jnp.zeros_like(v),))
        a = _system.bound_influence_matrix(data, 1e-6)
        geo = data.geometry[0]
        u = _influence.grid_velocity_mirrored(geo.collocation_a.reshape(-1, 3),
                                              geo.ring_vertices_a, gam, 1e-6, True)
        return a @ gam.reshape(-1), jnp.sum(u * geo.normal_a.reshape(-1, 3), -1)

    lhs, rhs = both(s.vertices_a, gam)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-11, atol=1e-13)


def test_influence_matrices_ad_vs_fd():
    s = _wing(True, n=4, m=2)
    wake = uvlm.straight_wake(uvlm.ring_vertices(s.vertices_a)[-1], jnp.array([1.0, 0, 0.05]),
                              0.5, 3)

    @jax.jit
    def a_cb(v):
        sv = s.with_vertices(v)
        return _system.bound_influence_matrix(
            _system.lattice_data((sv,), (jnp.zeros_like(v),)), 1e-6)

    @jax.jit
    def a_cw(v, w):
        sv = s.with_vertices(v)
        return _system.wake_influence_matrix(
            _system.lattice_data((sv,), (jnp.zeros_like(v),)), (w,), 1e-6)

    # tolerance: central differences with eps 1e-6 on O(1) geometry, truncation ~1e-10
    check_jvp_against_fd(a_cb, (s.vertices_a,), rtol=1e-6, atol=1e-8)
    check_jvp_against_fd(a_cw, (s.vertices_a, wake), rtol=1e-6, atol=1e-8)
    # reverse mode agrees with forward mode: <grad f, t> == jvp(f, t)
    t = jax.random.normal(jax.random.PRNGKey(5), s.vertices_a.shape)
    scal = jax.jit(lambda v: jnp.sum(jnp.sin(a_cb(v))))
    g = jax.jit(jax.grad(scal))(s.vertices_a)
    _, jv = jax.jvp(scal, (s.vertices_a,), (t,))
    np.testing.assert_allclose(float(jnp.sum(g * t)), float(jv), rtol=1e-10)


def test_pairs_kernel_equals_single_segment_kernel():
    """The per-component (T, S) kernel used by the influence blocks equals the broadcasting
    single-segment kernel tested above against the closed form (incl. on-axis targets)."""
    from jaxsharp.uvlm._biot_savart import segment_velocity_pairs

    key = jax.random.PRNGKey(11)
    k1, k2, k3 = jax.random.split(key, 3)
    points = jax.random.normal(k1, (7, 3))
    start = jax.random.normal(k2, (5, 3))
    end = jax.random.normal(k3, (5, 3))
    points = points.at[0].set(0.5 * (start[0] + end[0]))  # a target on a segment (zero)
    ux, uy, uz = segment_velocity_pairs(points, start, end, 1e-3)
    pairs = jnp.stack([ux, uy, uz], -1)
    single = uvlm.segment_velocity(points[:, None], start[None], end[None], 1e-3)
    np.testing.assert_allclose(pairs, single, rtol=1e-12, atol=1e-14)
    assert float(jnp.max(jnp.abs(pairs[0, 0]))) == 0.0
