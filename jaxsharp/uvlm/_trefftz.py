"""Far-field (Trefftz-plane) lift and induced drag of a lattice's steady wake.

An independent check of the near-field (Kutta-Joukowski) forces of :func:`steady_solve`: far
downstream the wake of each trailing-edge strip is a pair of infinite vortex lines along the
wind direction ``e = u_ref / |u_ref|``. Strip ``j`` of a surface runs from ``A = P_j`` to
``B = P_{j+1}`` (``P``: the last row of ring vertices, where the wake leaves; the strip carries
the last ring's circulation ``Gamma_j``, oriented like the rings' spanwise segments), so in the
plane normal to ``e`` it leaves a vortex ``+Gamma_j`` at ``B`` and ``-Gamma_j`` at ``A`` (axis
``+e``). A mirrored surface adds its image about ``y_a = 0`` with its segments reversed.

With ``w_j`` the velocity these 2-D vortices induce at the midpoint of strip ``j`` (all strips
and images; twice the induced velocity at a lifting line) and ``ds_j = B - A`` projected on the
plane, Kutta-Joukowski in the far field gives

    L_vec = rho |u_ref| sum_j Gamma_j e x ds_j,      D_i = rho / 2 sum_j Gamma_j (w_j x ds_j) . e

(N, in A). The wake is taken straight along ``e`` from the trailing edge (the steady horseshoe
wake of :func:`steady_solve`; for a deformed lattice the trailing edge is wherever the
deformation put it). Sums run over the modelled strips only (not images), like the near-field
loads, so a mirrored semi-wing gives half the whole wing's forces.
"""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._jit import jit_entry
from ._influence import _REFLECT
from ._lattice import ring_vertices, validate_lattice
from ._loads import lift_drag_directions


class TrefftzResult(eqx.Module):
    """Far-field forces of a steady wake (N; vectors in A).

    lift_n, drag_n: totals (lift: the component along the near-field lift direction of
    :func:`lift_drag_directions`; drag: along the wind); lift_a: (3,) the whole far-field force
    normal to the wind; surface_lift_n, surface_drag_n: (S,) per surface (induced by all).
    """

    lift_n: Float[Array, ""]  # noqa: F722
    drag_n: Float[Array, ""]  # noqa: F722
    lift_a: Float[Array, "3"]
    surface_lift_n: Float[Array, " s"]  # noqa: F722
    surface_drag_n: Float[Array, " s"]  # noqa: F722


def _strips(surface, circulation, e):
    """(A, B, Gamma) of the modelled strips and of the images, projected on the plane."""
    p = ring_vertices(surface.vertices_a)[-1]
    p = p - (p @ e)[:, None] * e
    a, b, g = p[:-1], p[1:], circulation[-1]
    return (a, b, g), ((b * _REFLECT, a * _REFLECT, g) if surface.mirror else None)


@jit_entry
def trefftz_plane(lattice, circulation, u_ref_a, rho) -> TrefftzResult:
    """Far-field lift and induced drag (module docstring) of ``lattice`` (tuple of
    :class:`Surface`) with its steady bound ``circulation`` (tuple of (M, N), m^2/s, e.g. from
    :func:`steady_solve`) in the wind ``u_ref_a`` (3,) m/s relative to A, density ``rho``
    (kg/m^3)."""
    lattice = validate_lattice(lattice)
    if len(circulation) != len(lattice):
        raise ValueError(f"trefftz_plane: {len(circulation)} circulation arrays for "
                         f"{len(lattice)} surfaces.")
    u_ref_a = jnp.asarray(u_ref_a, jnp.float64)
    rho = jnp.asarray(rho, jnp.float64)
    speed = jnp.linalg.norm(u_ref_a)
    e = u_ref_a / speed
    own, every = [], []
    for s, gam in zip(lattice, circulation, strict=True):
        mine, image = _strips(s, jnp.asarray(gam, jnp.float64), e)
        own.append(mine)
        every.append(mine)
        if image is not None:
            every.append(image)
    # 2-D vortices: +Gamma at B, -Gamma at A, all strips and images
    points = jnp.concatenate([jnp.concatenate([b, a]) for a, b, _ in every])
    kappa = jnp.concatenate([jnp.concatenate([g, -g]) for _, _, g in every])

    def induced(x):  # (K, 3) -> (K, 3): sum kappa / (2 pi r^2) e x r
        r = x[:, None, :] - points[None, :, :]
        r2 = jnp.sum(r * r, axis=-1)
        return jnp.einsum("kp,kpi->ki", kappa / (2 * jnp.pi * r2), jnp.cross(e, r))

    lifts, drags, lift_a = [], [], jnp.zeros(3)
    e_lift, _ = lift_drag_directions(u_ref_a)
    for a, b, g in own:
        ds = b - a
        w = induced(0.5 * (a + b))
        f_lift = rho * speed * jnp.sum(g[:, None] * jnp.cross(e, ds), axis=0)
        lift_a = lift_a + f_lift
        lifts.append(f_lift @ e_lift)
        drags.append(0.5 * rho * jnp.sum(g * (jnp.cross(w, ds) @ e)))
    lifts, drags = jnp.stack(lifts), jnp.stack(drags)
    return TrefftzResult(jnp.sum(lifts), jnp.sum(drags), lift_a, lifts, drags)


__all__ = ["TrefftzResult", "trefftz_plane"]
