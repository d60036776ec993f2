"""Air velocity relative to the body frame A, as a pure module evaluated at any points."""

from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float


class FlowConditions(eqx.Module):
    """Non-circulatory air velocity relative to A (everything but the vortex-induced part).

    ``u_air_a(x_a, t) = u_inf_a - v_a - w_a x x_a + C_ga^T field(origin_g + C_ga x_a, t)``

    Attributes:
        u_inf_a: (3,) free stream in A (m/s); ``U (cos alpha, 0, sin alpha)`` at incidence alpha.
        v_a, w_a: (3,) translational (m/s) and angular (rad/s) velocity of A, in A.
        c_ga: (3, 3) orientation of A in G (``v_g = c_ga @ v_a``).
        origin_g: (3,) position of A's origin in G (m).
        field: optional external air velocity in G, ``field(x_g (..., 3), t) -> (..., 3)`` m/s
            (a :mod:`jaxsharp.gust` module or any pure callable/module).
    """

    u_inf_a: Float[Array, "3"]
    v_a: Float[Array, "3"]
    w_a: Float[Array, "3"]
    c_ga: Float[Array, "3 3"]  # noqa: F722
    origin_g: Float[Array, "3"]
    field: Callable | None

    def __init__(self, u_inf_a, v_a=None, w_a=None, c_ga=None, origin_g=None, field=None):
        f64 = jnp.float64
        self.u_inf_a = jnp.asarray(u_inf_a, dtype=f64)
        self.v_a = jnp.zeros(3, f64) if v_a is None else jnp.asarray(v_a, dtype=f64)
        self.w_a = jnp.zeros(3, f64) if w_a is None else jnp.asarray(w_a, dtype=f64)
        self.c_ga = jnp.eye(3, dtype=f64) if c_ga is None else jnp.asarray(c_ga, dtype=f64)
        self.origin_g = jnp.zeros(3, f64) if origin_g is None else jnp.asarray(origin_g, f64)
        self.field = field
        for nm, val, shp, unit in (("u_inf_a", self.u_inf_a, (3,), "m/s"),
                                   ("v_a", self.v_a, (3,), "m/s"),
                                   ("w_a", self.w_a, (3,), "rad/s"),
                                   ("c_ga", self.c_ga, (3, 3), "-"),
                                   ("origin_g", self.origin_g, (3,), "m")):
            if val.shape != shp:
                raise ValueError(f"FlowConditions: {nm} must have shape {shp} ({unit}); got "
                                 f"{val.shape}.")

    def rigid(self, x_a):
        """Free stream minus rigid-body motion at ``x_a`` (..., 3), m/s in A."""
        return self.u_inf_a - self.v_a - jnp.cross(self.w_a, x_a)

    def __call__(self, x_a, t):
        """Air velocity relative to A at points ``x_a`` (..., 3) and time ``t`` (s), in A."""
        u = self.rigid(x_a)
        if self.field is not None:
            x_g = self.origin_g + x_a @ self.c_ga.T
            u = u + self.field(x_g, t) @ self.c_ga
        return u
