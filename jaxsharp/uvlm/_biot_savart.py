"""Biot-Savart law for straight vortex segments with a regularised (Vatistas n = 2) core.

For a segment from ``a`` to ``b`` with circulation ``gamma`` and a target point ``p``
(``r1 = p - a``, ``r2 = p - b``, ``r0 = b - a``, ``c = r1 x r2``), the singular law is

    u = gamma / (4 pi) * c / |c|^2 * r0 . (r1/|r1| - r2/|r2|),

and the distance to the segment's axis is ``h = |c| / |r0|``. The Vatistas n = 2 core multiplies
the singular velocity by ``h^2 / sqrt(rc^4 + h^4)``, giving

    u = gamma / (4 pi) * c * r0 . (r1/|r1| - r2/|r2|) / sqrt(rc^4 |r0|^4 + |c|^4),

finite everywhere (zero on the axis) for ``rc > 0``. Zero-length segments, targets on a
segment end and targets on the segment's line (``h < 1e-10 |r0|``, e.g. its own midpoint) give
zero; both are guarded with the double-``where`` trick so values *and*
gradients stay finite.
"""

import jax.numpy as jnp

_TINY = 1e-30
_INV_4PI = 1.0 / (4.0 * jnp.pi)
_ON_AXIS = 1e-20  # (h / |r0|)^2 below which a target is on the segment's line


def safe_norm(x, axis=-1, keepdims=False):
    """Euclidean norm with a finite gradient at zero (double ``where``)."""
    sq = jnp.sum(x * x, axis=axis, keepdims=keepdims)
    ok = sq > _TINY
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def _unit_and_norm(r):
    sq = jnp.sum(r * r, axis=-1, keepdims=True)
    ok = sq > _TINY
    nrm = jnp.sqrt(jnp.where(ok, sq, 1.0))
    return jnp.where(ok, r / nrm, 0.0)


def segment_velocity(point, start, end, core_radius=1e-6):
    """Velocity (m/s) induced at ``point`` by a unit-circulation segment ``start -> end``.

    All arguments broadcast over leading axes: ``(..., 3)`` points and segment ends in the same
    frame (m); the result is in that frame. Right-handed about ``end - start``.
    """
    u = _kernel([point[..., c] for c in range(3)], [start[..., c] for c in range(3)],
                [end[..., c] for c in range(3)], core_radius)
    return jnp.stack(u, axis=-1)


def unit_vectors(r):
    """Unit vectors of ``(..., 3)`` with zero (and finite gradients) at zero length."""
    return _unit_and_norm(r)


def segment_velocity_pairs(points, start, end, core_radius):
    """Velocity components per unit circulation of every segment at every point.

    The same regularised law as :func:`segment_velocity`, written per component
    on ``(T, S)`` arrays (fast, vectorised along the segments) with ``r0 . (e1 - e2)`` evaluated
    as ``r0 . r1 / |r1| - r0 . r2 / |r2|``.

    Args:
        points: ``(T, 3)`` targets (m). start, end: ``(S, 3)`` segment ends (m).
    Returns: ``(u_x, u_y, u_z)``, each ``(T, S)`` (m/s per m^2/s of circulation).
    """
    p = [points[:, k:k + 1] for k in range(3)]
    a = [start[None, :, k] for k in range(3)]
    b = [end[None, :, k] for k in range(3)]
    return _kernel(p, a, b, core_radius)


def _kernel(p, a, b, core_radius):
    """The regularised law on broadcasting component lists ``p, a, b`` (3 arrays each)."""
    r1 = [p[k] - a[k] for k in range(3)]
    r2 = [p[k] - b[k] for k in range(3)]
    r0 = [b[k] - a[k] for k in range(3)]

    def inv_norm(r):
        sq = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
        ok = sq > _TINY
        return jnp.where(ok, 1.0 / jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)

    dot = ((r0[0] * r1[0] + r0[1] * r1[1] + r0[2] * r1[2]) * inv_norm(r1)
           - (r0[0] * r2[0] + r0[1] * r2[1] + r0[2] * r2[2]) * inv_norm(r2))
    c = (r1[1] * r2[2] - r1[2] * r2[1], r1[2] * r2[0] - r1[0] * r2[2],
         r1[0] * r2[1] - r1[1] * r2[0])
    c2 = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
    l2 = r0[0] * r0[0] + r0[1] * r0[1] + r0[2] * r0[2]
    ok = l2 > _TINY
    l2s = jnp.where(ok, l2, 1.0)
    on_axis = c2 <= _ON_AXIS * l2s * l2s
    ok = ok & ~on_axis
    c2s = jnp.where(on_axis, l2s * l2s, c2)
    rc2 = core_radius * core_radius
    den = jnp.sqrt(rc2 * rc2 * l2s * l2s + c2s * c2s)
    scale = jnp.where(ok, _INV_4PI * dot / den, 0.0)
    return c[0] * scale, c[1] * scale, c[2] * scale


def _cross(x, y):
    return (x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0])


def _dot(x, y):
    return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]


def velocity_sum_adjoint(points, start, end, strength, core_radius, cotangent):
    """Reverse-mode derivative of ``u_t = sum_s strength_s K(points_t; start_s, end_s)``.

    For cotangents ``cotangent`` (T, 3) of the velocities (T, 3), returns the cotangents of
    ``points`` (T, 3), ``start``, ``end`` (S, 3) and ``strength`` (S,), from the closed-form
    gradient of the per-pair scalar ``f = strength_s w_t . K(r1, r2)`` (``w = cotangent``;
    :func:`pair_adjoint`). One fused pass over the pairs: equal to JAX's own reverse mode of the
    kernel to round-off and several times cheaper, since that one materialises its per-pair
    intermediates (benchmarks/uvlm.py).
    """
    pts, a, b, qpsi, _ = pair_adjoint(points, start, end, cotangent, strength[None, :],
                                      core_radius)
    return pts, a, b, jnp.sum(qpsi, axis=0)


def wash_adjoint(points, normals, start, end, core_radius, cotangent):
    """Reverse-mode derivative of the normal wash ``w_ts = normals_t . K(points_t; start_s,
    end_s)`` (T, S) for its cotangent (T, S): cotangents of points, normals (T, 3), start and
    end (S, 3) (:func:`pair_adjoint` with ``w = normals`` and the pair weights ``cotangent``)."""
    pts, a, b, _, ck = pair_adjoint(points, start, end, normals, cotangent, core_radius)
    return pts, jnp.stack([jnp.sum(x, axis=1) for x in ck], axis=-1), a, b


def pair_adjoint(points, start, end, w, weight, core_radius):
    """Closed-form gradient of ``F = sum_ts weight_ts w_t . K(points_t; start_s, end_s)``.

    ``w`` (T, 3) per target, ``weight`` (T, S) or (1, S) per pair. With ``r1 = p - a``,
    ``r2 = p - b``, ``r0 = b - a``, ``D = r0 . r1 / |r1| - r0 . r2 / |r2|``, ``c = r1 x r2``,
    ``den = sqrt(rc^4 |r0|^4 + |c|^4)`` and ``psi = D / (4 pi den)`` (so ``K = c psi``), the
    per-pair ``f = w . K`` has

        df/dr1 = psi (r2 x w) + (w . c) dpsi/dr1,   df/dr2 = psi (w x r1) + (w . c) dpsi/dr2,
        dpsi/dr = dD/dr / (4 pi den) - psi (rc^4 |r0|^2 d|r0|^2/dr + |c|^2 d|c|^2/dr) / den^2,

    the points receiving ``df/dr1 + df/dr2`` and the segment ends minus ``df/dr1``,
    ``df/dr2``; the same guards as :func:`_kernel` (zero where the velocity is zero).
    Returns ``(dF/dpoints (T, 3), dF/dstart, dF/dend (S, 3), (w . K) (T, S),
    weight K (3 arrays (T, S)))``, the last two for the callers' own reductions.
    """
    p = [points[:, k:k + 1] for k in range(3)]
    a = [start[None, :, k] for k in range(3)]
    b = [end[None, :, k] for k in range(3)]
    w = [w[:, k:k + 1] for k in range(3)]
    r1 = [p[k] - a[k] for k in range(3)]
    r2 = [p[k] - b[k] for k in range(3)]
    r0 = [b[k] - a[k] for k in range(3)]

    def inv_norm(r):
        sq = _dot(r, r)
        ok = sq > _TINY
        return jnp.where(ok, 1.0 / jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)

    i1, i2 = inv_norm(r1), inv_norm(r2)
    d1, d2 = _dot(r0, r1), _dot(r0, r2)
    c = _cross(r1, r2)
    c2 = _dot(c, c)
    l2 = _dot(r0, r0)
    ok = l2 > _TINY
    l2s = jnp.where(ok, l2, 1.0)
    on_axis = c2 <= _ON_AXIS * l2s * l2s
    ok = ok & ~on_axis
    c2s = jnp.where(on_axis, l2s * l2s, c2)
    rc4 = (core_radius * core_radius) ** 2
    den2 = rc4 * l2s * l2s + c2s * c2s
    s = jnp.where(ok, _INV_4PI / jnp.sqrt(den2), 0.0)
    psi = (d1 * i1 - d2 * i2) * s
    q = _dot(w, c)
    e = 2.0 * psi / den2
    r2c, cr1 = _cross(r2, c), _cross(c, r1)
    r2w, wr1 = _cross(r2, w), _cross(w, r1)
    i13, i23 = d1 * i1 * i1 * i1, d2 * i2 * i2 * i2
    g1, g2 = [], []
    for k in range(3):
        dd1 = (r1[k] + r0[k]) * i1 - i13 * r1[k] - r2[k] * i2
        dd2 = -r1[k] * i1 - (r0[k] - r2[k]) * i2 + i23 * r2[k]
        dp1 = s * dd1 - e * (rc4 * l2s * r0[k] + c2s * r2c[k])
        dp2 = s * dd2 - e * (-rc4 * l2s * r0[k] + c2s * cr1[k])
        g1.append(weight * (psi * r2w[k] + q * dp1))
        g2.append(weight * (psi * wr1[k] + q * dp2))
    points_ct = jnp.stack([jnp.sum(g1[k] + g2[k], axis=1) for k in range(3)], axis=-1)
    start_ct = -jnp.stack([jnp.sum(g1[k], axis=0) for k in range(3)], axis=-1)
    end_ct = -jnp.stack([jnp.sum(g2[k], axis=0) for k in range(3)], axis=-1)
    return points_ct, start_ct, end_ct, q * psi, [weight * ck * psi for ck in c]
