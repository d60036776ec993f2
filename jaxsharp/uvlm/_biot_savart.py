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
