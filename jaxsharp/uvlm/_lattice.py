"""Lifting surfaces: vertex grids, their vortex rings, collocation points, normals and builders.

A surface is a vertex grid ``vertices_a: (M+1, N+1, 3)`` in the body frame A (m): the first index
runs chordwise from the leading to the trailing edge, the second spanwise. Its vortex rings
(:func:`ring_geometry`) have their leading segment on each panel's quarter-chord line, their
collocation point at the panel's three-quarter chord, and the last ring's trailing segment a
quarter of the last panel behind the trailing edge, where the first wake row starts.

Sign conventions: the panel normal is ``(v[i+1,j+1] - v[i,j]) x (v[i,j+1] - v[i+1,j])``, which is
+z_a for a grid running aft (i) and to starboard (j). A positive ring circulation (vertex order
(i,j) -> (i,j+1) -> (i+1,j+1) -> (i+1,j)) produces a force along that normal in a stream along the
chord. Twist and control deflections are right-handed rotations about the spanwise direction of
the grid (nose up / trailing edge down for a surface that runs to starboard).
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..rotation import crv_to_dcm

_TINY = 1e-30


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


class Surface(eqx.Module):
    """One lifting surface: a vertex grid in A plus per-panel linear control rotations.

    Attributes:
        vertices_a: ``(M+1, N+1, 3)`` panel corner points in A (m), chordwise index first.
        normal_rotation: ``(M, N)`` rotation (rad) of each panel's normal about the local spanwise
            direction, the *linear* control-surface model (trailing edge down positive for a
            starboard-running grid). Zero by default.
        mirror: static; include the mirror image about the y_a = 0 plane (lattice and wake), as for
            a semi-wing clamped on a wall or the aircraft centreline.
        name: static label.
    """

    vertices_a: Float[Array, "m1 n1 3"]  # noqa: F722
    normal_rotation: Float[Array, "m n"]  # noqa: F722
    mirror: bool = eqx.field(static=True)
    name: str = eqx.field(static=True)

    def __init__(self, vertices_a, normal_rotation=None, mirror: bool = False,
                 name: str = "surface"):
        v = jnp.asarray(vertices_a)
        if v.ndim != 3 or v.shape[-1] != 3 or v.shape[0] < 2 or v.shape[1] < 2:
            raise ValueError(
                f"Surface '{name}': vertices_a must have shape (M+1, N+1, 3) with M, N >= 1 (m, in "
                f"frame A); got shape {v.shape}.")
        if v.dtype != jnp.float64:
            raise ValueError(f"Surface '{name}': vertices_a must be float64 (got {v.dtype}); "
                             "jaxsharp works in double precision.")
        m, n = v.shape[0] - 1, v.shape[1] - 1
        if normal_rotation is None:
            normal_rotation = jnp.zeros((m, n), dtype=v.dtype)
        r = jnp.asarray(normal_rotation, dtype=v.dtype)
        if r.shape != (m, n):
            raise ValueError(f"Surface '{name}': normal_rotation must have shape (M, N) = "
                             f"{(m, n)} (rad); got {r.shape}.")
        self.vertices_a = v
        self.normal_rotation = r
        self.mirror = bool(mirror)
        self.name = str(name)

    def __check_init__(self):
        v = self.vertices_a
        if not _is_concrete(v):
            return
        vn = np.asarray(v)
        if not np.all(np.isfinite(vn)):
            raise ValueError(f"Surface '{self.name}': vertices_a (shape {vn.shape}, m) contains "
                             "NaN or inf.")
        chord_edges = np.linalg.norm(vn[1:] - vn[:-1], axis=-1)
        span_edges = np.linalg.norm(vn[:, 1:] - vn[:, :-1], axis=-1)
        scale = max(float(np.max(chord_edges)), float(np.max(span_edges)), 1e-300)
        if np.min(chord_edges) <= 1e-12 * scale:
            i, j = np.unravel_index(np.argmin(chord_edges), chord_edges.shape)
            raise ValueError(f"Surface '{self.name}': zero chordwise edge length (m) between "
                             f"vertices ({i}, {j}) and ({i + 1}, {j}) of vertices_a "
                             f"{vn.shape}: zero chord or degenerate panel.")
        if np.min(span_edges) <= 1e-12 * scale:
            i, j = np.unravel_index(np.argmin(span_edges), span_edges.shape)
            raise ValueError(f"Surface '{self.name}': zero spanwise edge length (m) between "
                             f"vertices ({i}, {j}) and ({i}, {j + 1}) of vertices_a {vn.shape}.")
        d1 = vn[1:, 1:] - vn[:-1, :-1]
        d2 = vn[:-1, 1:] - vn[1:, :-1]
        area = 0.5 * np.linalg.norm(np.cross(d1, d2), axis=-1)
        if np.min(area) <= 1e-10 * scale**2:
            i, j = np.unravel_index(np.argmin(area), area.shape)
            raise ValueError(f"Surface '{self.name}': panel ({i}, {j}) of vertices_a "
                             f"{vn.shape} has zero area (m^2): degenerate panel.")
        if _is_concrete(self.normal_rotation) and not np.all(
                np.isfinite(np.asarray(self.normal_rotation))):
            raise ValueError(f"Surface '{self.name}': normal_rotation (rad) contains NaN or inf.")

    @property
    def m(self) -> int:
        """Chordwise panels."""
        return self.vertices_a.shape[0] - 1

    @property
    def n(self) -> int:
        """Spanwise panels."""
        return self.vertices_a.shape[1] - 1

    def with_vertices(self, vertices_a) -> Surface:
        """The same surface (flags, linear control rotations) on a new vertex grid."""
        return Surface(vertices_a, self.normal_rotation, self.mirror, self.name)


class RingGeometry(NamedTuple):
    """Vortex-ring lattice of a surface (all in A).

    ring_vertices_a: ``(M+1, N+1, 3)``; collocation_a, normal_a (unit), area (m^2): ``(M, N, ...)``.
    """

    ring_vertices_a: Array
    collocation_a: Array
    normal_a: Array
    area: Array


def _safe_normalize(v):
    sq = jnp.sum(v * v, axis=-1, keepdims=True)
    ok = sq > _TINY
    return jnp.where(ok, v / jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def ring_vertices(vertices_a):
    """Ring corner points (M+1, N+1, 3): quarter-chord of each panel, TE + a quarter last panel.

    Linear in ``vertices_a``, so applying it to vertex velocities gives ring-vertex velocities.
    """
    v = vertices_a
    inner = v[:-1] + 0.25 * (v[1:] - v[:-1])
    last = v[-1:] + 0.25 * (v[-1:] - v[-2:-1])
    return jnp.concatenate([inner, last], axis=0)


def collocation_points(vertices_a):
    """Panel three-quarter-chord mid-span points (M, N, 3); linear in ``vertices_a``."""
    v = vertices_a
    p = v[:-1] + 0.75 * (v[1:] - v[:-1])  # (M, N+1, 3) three-quarter chord on each station
    return 0.5 * (p[:, :-1] + p[:, 1:])


def ring_geometry(surface: Surface) -> RingGeometry:
    """Rings, collocation points, (control-rotated) unit normals and ring areas of a surface."""
    v = surface.vertices_a
    r = ring_vertices(v)
    d1 = v[1:, 1:] - v[:-1, :-1]
    d2 = v[:-1, 1:] - v[1:, :-1]
    n = _safe_normalize(jnp.cross(d1, d2))
    # linear control model: rotate the normal about the local spanwise direction
    span = _safe_normalize(0.5 * ((v[:-1, 1:] - v[:-1, :-1]) + (v[1:, 1:] - v[1:, :-1])))
    delta = surface.normal_rotation[..., None]
    n = jnp.cos(delta) * n + jnp.sin(delta) * jnp.cross(span, n)
    rd1 = r[1:, 1:] - r[:-1, :-1]
    rd2 = r[:-1, 1:] - r[1:, :-1]
    area = 0.5 * jnp.linalg.norm(jnp.cross(rd1, rd2), axis=-1)
    return RingGeometry(r, collocation_points(v), n, area)


def panel_areas(vertices_a):
    """Planform area of each panel (M, N) in m^2 (half the diagonal cross product)."""
    v = vertices_a
    return 0.5 * jnp.linalg.norm(jnp.cross(v[1:, 1:] - v[:-1, :-1], v[:-1, 1:] - v[1:, :-1]),
                                 axis=-1)


class ControlSurface(eqx.Module):
    """A trailing-edge control surface of a built surface.

    Attributes:
        hinge_chord_fraction: hinge position as a fraction of the local chord from the LE (-).
        span_range: static ``(eta_start, eta_end)``, fractions of the surface's span.
        deflection: rotation (rad) about the hinge line, trailing edge down positive (for a
            surface running to starboard); an array leaf (differentiable). Vertices on the
            stations within ``span_range`` rotate, so the panels next to the range ends are
            half deflected (the linear model gives them half the normal rotation too).
        linear: static; True rotates only the panel normals (quasi-steady linear model), False
            rotates the trailing-edge vertices about the hinge (nonlinear geometry).
    """

    hinge_chord_fraction: float = eqx.field(static=True)
    span_range: tuple[float, float] = eqx.field(static=True)
    deflection: Float[Array, ""]  # noqa: F722
    linear: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        if not 0.0 < self.hinge_chord_fraction < 1.0:
            raise ValueError("ControlSurface: hinge_chord_fraction must lie in (0, 1) (fraction "
                             f"of the chord); got {self.hinge_chord_fraction}.")
        a, b = self.span_range
        if not 0.0 <= a < b <= 1.0:
            raise ValueError("ControlSurface: span_range must satisfy 0 <= start < end <= 1 "
                             f"(fractions of the span); got {self.span_range}.")


def _spacing(n: int, kind: str, name: str) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n + 1)
    if kind == "uniform":
        return s
    if kind == "cosine":
        return 0.5 * (1.0 - np.cos(np.pi * s))
    if kind == "half_cosine":  # clustered towards the end (the tip of a semi-wing)
        return np.sin(0.5 * np.pi * s)
    raise ValueError(f"{name} must be 'uniform', 'cosine' or 'half_cosine'; got {kind!r}.")


def build_surface(
    root_a,
    chord,
    span,
    m: int,
    n: int,
    *,
    twist=0.0,
    twist_tip=None,
    dihedral=0.0,
    sweep=0.0,
    taper=1.0,
    elliptic: bool = False,
    reference_chord_fraction: float = 0.0,
    span_axis_a=(0.0, 1.0, 0.0),
    chordwise_spacing: Literal["uniform", "cosine"] = "uniform",
    spanwise_spacing: Literal["uniform", "cosine", "half_cosine"] = "uniform",
    controls: tuple[ControlSurface, ...] = (),
    mirror: bool = False,
    name: str = "surface",
) -> Surface:
    """Build a straight (optionally swept, tapered, twisted, dihedral) surface from a description.

    Args:
        root_a: (3,) root point of the reference line (at ``reference_chord_fraction`` of the
            root chord) in A (m).
        chord: root chord (m). ``taper``: tip/root chord ratio (linear). ``elliptic``: chord
            ``chord * sqrt(1 - eta^2)`` (a semi-wing; the tip chord is set to 1e-3 of the root
            chord to keep the tip panels non-degenerate).
        span: length (m) of the surface along ``span_axis_a`` (projected span).
        m, n: chordwise and spanwise panel counts.
        twist, twist_tip: incidence (rad) at the root / tip (linear in between), a right-handed
            rotation of the chord about the spanwise axis through the reference line.
        dihedral: rad, tip up, for a horizontal ``span_axis_a``. sweep: rad, tip aft.
        span_axis_a: direction of the span in A (+y for a starboard wing, +z for a fin).
        controls: trailing-edge control surfaces.
        mirror: include the mirror image about y_a = 0.

    Differentiable in all float arguments (chord, span, angles, deflections, root).
    """
    if m < 1 or n < 1:
        raise ValueError(f"build_surface '{name}': m and n (panel counts) must be >= 1; got "
                         f"m={m}, n={n}.")
    for label, val in (("chord", chord), ("span", span)):
        if _is_concrete(val) and not float(np.asarray(val)) > 0.0:
            raise ValueError(f"build_surface '{name}': {label} must be > 0 (m); got {val}.")
    if _is_concrete(taper) and not float(np.asarray(taper)) > 0.0:
        raise ValueError(f"build_surface '{name}': taper (tip/root chord ratio) must be > 0; "
                         f"got {taper}.")
    f64 = jnp.float64
    root_a = jnp.asarray(root_a, dtype=f64)
    if root_a.shape != (3,):
        raise ValueError(f"build_surface '{name}': root_a must have shape (3,) (m); got "
                         f"{root_a.shape}.")
    axis = np.asarray(span_axis_a, dtype=np.float64)
    if axis.shape != (3,) or np.linalg.norm(axis) == 0.0:
        raise ValueError(f"build_surface '{name}': span_axis_a must be a non-zero (3,) vector.")
    axis = axis / np.linalg.norm(axis)
    xi = jnp.asarray(_spacing(m, chordwise_spacing, "chordwise_spacing"))
    eta = jnp.asarray(_spacing(n, spanwise_spacing, "spanwise_spacing"))
    chord = jnp.asarray(chord, dtype=f64)
    span = jnp.asarray(span, dtype=f64)
    twist = jnp.asarray(twist, dtype=f64)
    twist_tip = twist if twist_tip is None else jnp.asarray(twist_tip, dtype=f64)
    dihedral = jnp.asarray(dihedral, dtype=f64)
    sweep = jnp.asarray(sweep, dtype=f64)
    ex = jnp.array([1.0, 0.0, 0.0])
    ez = jnp.array([0.0, 0.0, 1.0])
    if elliptic:
        cfac = jnp.sqrt(jnp.maximum(1.0 - eta**2, 1e-6))
    else:
        cfac = 1.0 + (jnp.asarray(taper, dtype=f64) - 1.0) * eta
    c_eta = chord * cfac  # (N+1,)
    # spanwise direction with dihedral (tip up) and the reference line with sweep (tip aft)
    horizontal = abs(axis[2]) < 1e-12
    d = jnp.asarray(axis) * jnp.cos(dihedral) + (ez * jnp.sin(dihedral) if horizontal else 0.0)
    ref = root_a + (eta * span)[:, None] * d + (eta * span * jnp.tan(sweep))[:, None] * ex
    theta = twist + (twist_tip - twist) * eta  # (N+1,)
    rots = jax.vmap(lambda th: crv_to_dcm(th * d))(theta)  # (N+1, 3, 3)
    chord_vec = c_eta[:, None] * jnp.einsum("nij,j->ni", rots, ex)  # (N+1, 3)
    le = ref - reference_chord_fraction * chord_vec
    verts = le[None, :, :] + xi[:, None, None] * chord_vec[None, :, :]  # (M+1, N+1, 3)
    normal_rotation = jnp.zeros((m, n), dtype=f64)
    xi_np = np.asarray(_spacing(m, chordwise_spacing, "chordwise_spacing"))
    eta_np = np.asarray(_spacing(n, spanwise_spacing, "spanwise_spacing"))
    for cs in controls:
        e0, e1 = cs.span_range
        tol = 1e-9
        stations = (eta_np >= e0 - tol) & (eta_np <= e1 + tol)  # (N+1,)
        delta = jnp.asarray(cs.deflection, dtype=f64)
        if cs.linear:
            xi_mid = 0.5 * (xi_np[:-1] + xi_np[1:])
            in_chord = xi_mid > cs.hinge_chord_fraction
            # as in the nonlinear model, whose end stations rotate, a panel with one station in
            # the span range is half deflected
            in_span = 0.5 * (stations[:-1].astype(float) + stations[1:].astype(float))
            mask = jnp.asarray(in_chord[:, None] * in_span[None, :], dtype=f64)
            normal_rotation = normal_rotation + mask * delta
        else:
            hinge = le + cs.hinge_chord_fraction * chord_vec  # (N+1, 3)
            rot = crv_to_dcm(delta * d)
            rotated = hinge[None] + jnp.einsum("ij,mnj->mni", rot, verts - hinge[None])
            aft = xi_np > cs.hinge_chord_fraction + tol
            mask = jnp.asarray(aft[:, None] & stations[None, :], dtype=f64)[..., None]
            verts = mask * rotated + (1.0 - mask) * verts
    return Surface(verts, normal_rotation, mirror=mirror, name=name)


def validate_lattice(lattice) -> tuple[Surface, ...]:
    """Check a lattice is a non-empty tuple of :class:`Surface` and return it as a tuple."""
    if isinstance(lattice, Surface):
        lattice = (lattice,)
    lattice = tuple(lattice)
    if not lattice or not all(isinstance(s, Surface) for s in lattice):
        raise ValueError("lattice must be a non-empty tuple of jaxsharp.uvlm.Surface; got "
                         f"{[type(s).__name__ for s in lattice]}.")
    return lattice


def validate_velocities(lattice, lattice_velocity_a):
    """Zero velocities by default; otherwise shapes must match the vertex grids (m/s, in A)."""
    if lattice_velocity_a is None:
        return tuple(jnp.zeros_like(s.vertices_a) for s in lattice)
    lattice_velocity_a = tuple(lattice_velocity_a)
    if len(lattice_velocity_a) != len(lattice):
        raise ValueError(f"lattice_velocity_a has {len(lattice_velocity_a)} entries for "
                         f"{len(lattice)} surfaces.")
    out = []
    for s, v in zip(lattice, lattice_velocity_a, strict=True):
        v = jnp.asarray(v)
        if v.shape != s.vertices_a.shape:
            raise ValueError(f"lattice_velocity_a for surface '{s.name}' must have shape "
                             f"{s.vertices_a.shape} (m/s, in A); got {v.shape}.")
        out.append(v)
    return tuple(out)
