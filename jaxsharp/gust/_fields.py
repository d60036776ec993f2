"""Air-velocity fields in the inertial frame G: ``field(x_g (..., 3), t) -> u_g (..., 3)`` (m/s).

Discrete gusts share one geometry. A point ``x_g`` at time ``t`` has travelled a distance

    s = (x_g - front_g) . direction_g + convection_speed * t

into the gust: ``front_g`` is a point of the gust front at ``t = 0``, ``direction_g`` the unit
vector along which points penetrate the gust. Two ways to use it:
- frozen gust in G that the aircraft flies into: ``convection_speed = 0`` and ``direction_g`` the
  flight direction (the aircraft's motion carries its points into the gust);
- gust convected past a fixed wing (wind tunnel): ``direction_g`` pointing *upstream* (e.g.
  ``(-1, 0, 0)`` for a stream along +x) and ``convection_speed`` = the free-stream speed.
The gust velocity is ``profile(s) * velocity_direction_g`` (default +z_g, an updraft).
"""

from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

_F64 = jnp.float64


def _arr(x, shape=(), name="value"):
    a = jnp.asarray(x, dtype=_F64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}; got {a.shape}.")
    return a


def _unit(x, name):
    a = _arr(x, (3,), name)
    nrm = jnp.linalg.norm(a)
    try:
        if float(nrm) == 0.0:
            raise ValueError(f"{name} must be a non-zero (3,) vector.")
    except TypeError:  # traced
        pass
    return a / nrm


class GustField(eqx.Module):
    """Base class of velocity fields in G."""

    def __call__(self, x_g, t):
        raise NotImplementedError


class Uniform(GustField):
    """Uniform air velocity ``velocity_g`` (3,) m/s everywhere and always."""

    velocity_g: Float[Array, "3"]

    def __init__(self, velocity_g):
        self.velocity_g = _arr(velocity_g, (3,), "Uniform.velocity_g (m/s)")

    def __call__(self, x_g, t):
        return jnp.broadcast_to(self.velocity_g, jnp.shape(x_g))


class _Discrete(GustField):
    amplitude: Float[Array, ""]  # noqa: F722
    front_g: Float[Array, "3"]
    direction_g: Float[Array, "3"]
    convection_speed: Float[Array, ""]  # noqa: F722
    velocity_direction_g: Float[Array, "3"]

    def _s(self, x_g, t):
        return jnp.sum((x_g - self.front_g) * self.direction_g, axis=-1) \
            + self.convection_speed * t

    def _init_common(self, amplitude, front_g, direction_g, convection_speed,
                     velocity_direction_g, cls):
        self.amplitude = _arr(amplitude, (), f"{cls}.amplitude (m/s)")
        self.front_g = _arr(front_g, (3,), f"{cls}.front_g (m)")
        self.direction_g = _unit(direction_g, f"{cls}.direction_g")
        self.convection_speed = _arr(convection_speed, (), f"{cls}.convection_speed (m/s)")
        self.velocity_direction_g = _unit(velocity_direction_g, f"{cls}.velocity_direction_g")

    def profile(self, x_g, t):
        raise NotImplementedError

    def __call__(self, x_g, t):
        return self.profile(x_g, t)[..., None] * self.velocity_direction_g


class OneMinusCosine(_Discrete):
    """Spanwise-constant 1-cos gust (seed Eqs. 18-19).

    ``w = (amplitude / 2) (1 - cos(2 pi s / length))`` for ``0 <= s <= length``, else 0; the peak
    is ``amplitude`` (m/s) at ``s = length / 2``. ``length`` = gust length L_g (m).
    """

    length: Float[Array, ""]  # noqa: F722

    def __init__(self, amplitude, length, *, front_g=(0.0, 0.0, 0.0),
                 direction_g=(-1.0, 0.0, 0.0), convection_speed=0.0,
                 velocity_direction_g=(0.0, 0.0, 1.0)):
        self._init_common(amplitude, front_g, direction_g, convection_speed,
                          velocity_direction_g, "OneMinusCosine")
        self.length = _arr(length, (), "OneMinusCosine.length (m)")
        try:
            if float(self.length) <= 0:
                raise ValueError(f"OneMinusCosine.length must be > 0 (m); got {length}.")
        except TypeError:
            pass

    def profile(self, x_g, t):
        s = self._s(x_g, t)
        inside = (s >= 0.0) & (s <= self.length)
        return jnp.where(inside, 0.5 * self.amplitude
                         * (1.0 - jnp.cos(2.0 * jnp.pi * s / self.length)), 0.0)


class DARPA(OneMinusCosine):
    """1-cos gust times a spanwise shape (DARPA gust).

    ``w = OneMinusCosine(s) * cos(pi y / span_width)`` for ``|y| <= span_width / 2`` and 0
    beyond, with ``y = (x_g - centre_g) . span_axis_g``. Sign convention: the shape is positive
    (same sense as ``amplitude``) across the whole gust width and peaks at ``y = 0``; choose
    ``span_width`` as the *full* width (e.g. the wing span, so the tips see zero gust). A negative
    ``amplitude`` gives a downdraft.
    """

    span_width: Float[Array, ""]  # noqa: F722
    centre_g: Float[Array, "3"]
    span_axis_g: Float[Array, "3"]

    def __init__(self, amplitude, length, span_width, *, centre_g=(0.0, 0.0, 0.0),
                 span_axis_g=(0.0, 1.0, 0.0), **kwargs):
        super().__init__(amplitude, length, **kwargs)
        self.span_width = _arr(span_width, (), "DARPA.span_width (m)")
        self.centre_g = _arr(centre_g, (3,), "DARPA.centre_g (m)")
        self.span_axis_g = _unit(span_axis_g, "DARPA.span_axis_g")

    def profile(self, x_g, t):
        y = jnp.sum((x_g - self.centre_g) * self.span_axis_g, axis=-1)
        shape = jnp.where(jnp.abs(y) <= 0.5 * self.span_width,
                          jnp.cos(jnp.pi * y / self.span_width), 0.0)
        return super().profile(x_g, t) * shape


class SharpEdged(_Discrete):
    """Sharp-edged gust (Kussner): ``w = amplitude`` for ``s >= 0``, else 0."""

    def __init__(self, amplitude, *, front_g=(0.0, 0.0, 0.0), direction_g=(-1.0, 0.0, 0.0),
                 convection_speed=0.0, velocity_direction_g=(0.0, 0.0, 1.0)):
        self._init_common(amplitude, front_g, direction_g, convection_speed,
                          velocity_direction_g, "SharpEdged")

    def profile(self, x_g, t):
        s = self._s(x_g, t)
        return jnp.where(s >= 0.0, self.amplitude, 0.0) * jnp.ones_like(s)


class Harmonic(_Discrete):
    """Sinusoidal gust (Sears): ``w = amplitude * sin(2 pi s / wavelength + phase)`` for all s.

    Convected at speed U past a fixed wing, the frequency is ``omega = 2 pi U / wavelength`` and
    the reduced frequency ``k = omega b / U = pi c / wavelength``.
    """

    wavelength: Float[Array, ""]  # noqa: F722
    phase: Float[Array, ""]  # noqa: F722

    def __init__(self, amplitude, wavelength, *, phase=0.0, front_g=(0.0, 0.0, 0.0),
                 direction_g=(-1.0, 0.0, 0.0), convection_speed=0.0,
                 velocity_direction_g=(0.0, 0.0, 1.0)):
        self._init_common(amplitude, front_g, direction_g, convection_speed,
                          velocity_direction_g, "Harmonic")
        self.wavelength = _arr(wavelength, (), "Harmonic.wavelength (m)")
        self.phase = _arr(phase, (), "Harmonic.phase (rad)")

    def profile(self, x_g, t):
        s = self._s(x_g, t)
        return self.amplitude * jnp.sin(2.0 * jnp.pi * s / self.wavelength + self.phase)


class FunctionField(GustField):
    """Any pure function: ``fn(x_g, t)`` or, with ``params`` (a pytree of arrays, the
    differentiable leaves), ``fn(x_g, t, params)``; returns ``(..., 3)`` m/s in G."""

    fn: Callable = eqx.field(static=True)
    params: object = None

    def __call__(self, x_g, t):
        out = self.fn(x_g, t) if self.params is None else self.fn(x_g, t, self.params)
        return jnp.broadcast_to(out, jnp.shape(x_g))


class Updraft(GustField):
    """Stationary axisymmetric thermal (Gedeon's bell-shaped updraft, Gedeon 1986, as used in
    thermal-soaring studies):

        w(r) = w_core * exp(-(r/radius)^2) * (1 - (r/radius)^2),

    vertical (+z_g) velocity, ``r`` the horizontal distance from the axis through ``centre_g``
    (m): peak ``w_core`` (m/s) on the axis, zero at ``r = radius``, a weak sink ring (minimum
    ``-w_core e^-2`` at ``r = sqrt(2) radius``) outside, decaying to zero far away.
    ``drift_velocity_g`` (3,) moves the axis with the wind (m/s).
    """

    w_core: Float[Array, ""]  # noqa: F722
    radius: Float[Array, ""]  # noqa: F722
    centre_g: Float[Array, "3"]
    drift_velocity_g: Float[Array, "3"]

    def __init__(self, w_core, radius, centre_g=(0.0, 0.0, 0.0),
                 drift_velocity_g=(0.0, 0.0, 0.0)):
        self.w_core = _arr(w_core, (), "Updraft.w_core (m/s)")
        self.radius = _arr(radius, (), "Updraft.radius (m)")
        self.centre_g = _arr(centre_g, (3,), "Updraft.centre_g (m)")
        self.drift_velocity_g = _arr(drift_velocity_g, (3,), "Updraft.drift_velocity_g (m/s)")
        try:
            if float(self.radius) <= 0:
                raise ValueError(f"Updraft.radius must be > 0 (m); got {radius}.")
        except TypeError:
            pass

    def __call__(self, x_g, t):
        d = x_g - (self.centre_g + self.drift_velocity_g * t)
        q = (d[..., 0] ** 2 + d[..., 1] ** 2) / self.radius**2
        w = self.w_core * jnp.exp(-q) * (1.0 - q)
        return jnp.stack([jnp.zeros_like(w), jnp.zeros_like(w), w], axis=-1)
