"""Sizing law: a thin-walled rectangular box spar of a stated material.

The wing's structure is a closed single-cell rectangular box on the elastic axis (mid-chord),
midline width ``b = width_fraction * chord`` (chordwise, along y_b) and midline height
``h = height_fraction * chord`` (along z_b), two skins (top and bottom, thickness ``t_s``) and
two webs (thickness ``t_w``), thin-walled (``t << b, h``: terms of order ``t^3`` dropped):

- area ``A = 2 b t_s + 2 h t_w``; axial ``EA = E A``;
- shear ``GA_y = G 2 b t_s`` (chordwise shear carried by the skins), ``GA_z = G 2 h t_w``
  (vertical shear carried by the webs);
- torsion (Bredt-Batho, closed single cell): ``J = 4 A_e^2 / oint ds / t`` with the enclosed
  area ``A_e = b h`` and ``oint ds / t = 2 b / t_s + 2 h / t_w``; ``GJ = G J``;
- flap bending (about y_b): ``I_y = b t_s h^2 / 2 + t_w h^3 / 6``;
- edgewise bending (about z_b): ``I_z = t_s b^3 / 6 + h t_w b^2 / 2``, plus the stated edgewise
  stiffness ``edge_stiffness_extra`` of the structure outside the box (below);
- mass per length ``rho A`` and its rotary inertias per length about the section centroid,
  ``rho I_y`` (flap) and ``rho I_z`` (chordwise); torsional ``rho (I_y + I_z)``;
- a stated non-structural mass per length (ribs, covering, systems) and its rotary inertias,
  centred on the elastic axis, add to the mass: the centre of mass stays on the elastic axis.

Material (:func:`hale_spar`): a representative quasi-isotropic ``[0/+-45/90]s`` laminate of
standard-modulus carbon/epoxy at about 60 % fibre volume, ``E = 50 GPa``, ``nu = 0.30``,
``G = E / (2 (1 + nu)) = 19.23 GPa`` (in-plane isotropy of a quasi-isotropic laminate),
``rho = 1550 kg/m^3``: the middle of the handbook ranges of such laminates (E 45-55 GPa,
rho 1500-1600 kg/m^3; e.g. Daniel & Ishai, *Engineering Mechanics of Composite Materials*,
2nd ed., 2006, quasi-isotropic laminates). These are design-study values, not allowables.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

__all__ = ["BoxSpar", "SectionProperties", "box_section", "hale_spar", "HALE_BASELINE_SKIN_M",
           "HALE_BASELINE_WEB_M", "CARBON_EPOXY_QI"]

CARBON_EPOXY_QI = {"youngs_modulus": 50e9, "shear_modulus": 50e9 / (2 * 1.30),
                   "density": 1550.0}
"""Quasi-isotropic carbon/epoxy (module docstring): E (Pa), G (Pa), rho (kg/m^3)."""


def _f64(x):
    return jnp.asarray(x, jnp.float64)


def _concrete(*xs) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in xs)


class BoxSpar(eqx.Module):
    """The box spar's material and geometry and the non-designed part of the section (every
    float an array leaf: a new material or chord never recompiles).

    - ``youngs_modulus`` E (Pa), ``shear_modulus`` G (Pa), ``density`` rho (kg/m^3);
    - ``chord`` (m); ``width_fraction``, ``height_fraction``: the box's midline width and
      height as fractions of the chord;
    - ``nonstructural_mass`` (kg/m) and ``nonstructural_inertia`` (2,) (kg m: flap ``I_yy`` and
      chordwise ``I_zz`` rotary inertia per length), centred on the elastic axis;
    - ``edge_stiffness_extra`` (N m^2): edgewise bending stiffness of the structure outside the
      box (leading-edge and trailing-edge structure, not designed here; its mass is in the
      non-structural mass);
    Axial, shear, torsional and flap stiffness are the box's alone.
    """

    youngs_modulus: Float[Array, ""]
    shear_modulus: Float[Array, ""]
    density: Float[Array, ""]
    chord: Float[Array, ""]
    width_fraction: Float[Array, ""]
    height_fraction: Float[Array, ""]
    nonstructural_mass: Float[Array, ""]
    nonstructural_inertia: Float[Array, "2"]
    edge_stiffness_extra: Float[Array, ""]

    def __init__(self, *, youngs_modulus, shear_modulus, density, chord, width_fraction,
                 height_fraction, nonstructural_mass=0.0, nonstructural_inertia=(0.0, 0.0),
                 edge_stiffness_extra=0.0):
        self.youngs_modulus = _f64(youngs_modulus)
        self.shear_modulus = _f64(shear_modulus)
        self.density = _f64(density)
        self.chord = _f64(chord)
        self.width_fraction = _f64(width_fraction)
        self.height_fraction = _f64(height_fraction)
        self.nonstructural_mass = _f64(nonstructural_mass)
        self.nonstructural_inertia = _f64(nonstructural_inertia)
        self.edge_stiffness_extra = _f64(edge_stiffness_extra)

    def __check_init__(self):
        if self.nonstructural_inertia.shape != (2,):
            raise ValueError("BoxSpar.nonstructural_inertia must have shape (2,) (kg m: flap "
                             f"I_yy, chordwise I_zz), got {self.nonstructural_inertia.shape}.")
        for name, unit in (("youngs_modulus", "Pa"), ("shear_modulus", "Pa"),
                           ("density", "kg/m^3"), ("chord", "m"), ("width_fraction", "-"),
                           ("height_fraction", "-")):
            x = getattr(self, name)
            if x.shape != ():
                raise ValueError(f"BoxSpar.{name} ({unit}) must be a scalar, got shape "
                                 f"{x.shape}.")
            if _concrete(x) and not float(x) > 0:
                raise ValueError(f"BoxSpar.{name} ({unit}) must be > 0; got {float(x)}.")
        for name, unit in (("width_fraction", "of the chord"), ("height_fraction",
                                                                "of the chord")):
            x = getattr(self, name)
            if _concrete(x) and not float(x) <= 1.0:
                raise ValueError(f"BoxSpar.{name} ({unit}) must be in (0, 1]; got {float(x)}.")
        for name, unit in (("nonstructural_mass", "kg/m"), ("edge_stiffness_extra", "N m^2"),
                           ("nonstructural_inertia", "kg m")):
            x = getattr(self, name)
            if _concrete(x) and not bool(np.all(np.asarray(x) >= 0)):
                raise ValueError(f"BoxSpar.{name} ({unit}) must be >= 0; got {np.asarray(x)}.")

    @property
    def width_m(self):
        return self.width_fraction * self.chord

    @property
    def height_m(self):
        return self.height_fraction * self.chord


class SectionProperties(eqx.Module):
    """Section properties of the box (+ the stated non-structural part) for thicknesses of any
    shape ``(...)``: stiffness ``ea`` (N), ``ga_y``, ``ga_z`` (N), ``gj``, ``ei_flap`` (about
    y_b), ``ei_edge`` (about z_b) (N m^2); ``structural_mass`` (kg/m, the box alone),
    ``mass_per_length`` (kg/m, box + non-structural), ``inertia_cg_b`` (..., 3) (kg m:
    torsional I_xx, flap I_yy, chordwise I_zz per length, about the CG on the elastic axis)."""

    ea: Float[Array, "..."]
    ga_y: Float[Array, "..."]
    ga_z: Float[Array, "..."]
    gj: Float[Array, "..."]
    ei_flap: Float[Array, "..."]
    ei_edge: Float[Array, "..."]
    structural_mass: Float[Array, "..."]
    mass_per_length: Float[Array, "..."]
    inertia_cg_b: Float[Array, "... 3"]

    def stiffness_matrix(self) -> Float[Array, "... 6 6"]:
        """Diagonal sectional stiffness (..., 6, 6) in B (:func:`jaxsharp.beam.section_stiffness`
        order)."""
        d = jnp.stack([self.ea, self.ga_y, self.ga_z, self.gj, self.ei_flap, self.ei_edge], -1)
        return d[..., :, None] * jnp.eye(6)

    def mass_matrix(self) -> Float[Array, "... 6 6"]:
        """Sectional mass matrix (..., 6, 6) in B about the elastic axis (CG on it)."""
        m = self.mass_per_length[..., None, None] * jnp.diag(jnp.array([1.0, 1.0, 1.0, 0.0,
                                                                         0.0, 0.0]))
        j = jnp.pad(self.inertia_cg_b, [(0, 0)] * (self.inertia_cg_b.ndim - 1) + [(3, 0)])
        return m + j[..., :, None] * jnp.eye(6)


def box_section(spar: BoxSpar, t_skin, t_web) -> SectionProperties:
    """Section properties of ``spar`` for skin and web thicknesses ``t_skin``, ``t_web`` (m, any
    broadcastable shapes; > 0, checked when concrete): the sizing law of the module docstring.
    Pure jax: differentiable in the thicknesses and every leaf of ``spar``."""
    t_s, t_w = jnp.broadcast_arrays(_f64(t_skin), _f64(t_web))
    if _concrete(t_s, t_w):
        for name, t in (("t_skin", t_s), ("t_web", t_w)):
            if not bool(np.all(np.asarray(t) > 0)) or not bool(np.all(np.isfinite(t))):
                raise ValueError(f"box_section: {name} (m) must be finite and > 0 everywhere; "
                                 f"got min {float(np.min(np.asarray(t)))} (shape {t.shape}).")
    e, g, rho = spar.youngs_modulus, spar.shear_modulus, spar.density
    b, h = spar.width_m, spar.height_m
    area = 2.0 * b * t_s + 2.0 * h * t_w
    i_flap = 0.5 * b * t_s * h**2 + t_w * h**3 / 6.0
    i_edge = t_s * b**3 / 6.0 + 0.5 * h * t_w * b**2
    j = 4.0 * (b * h) ** 2 / (2.0 * b / t_s + 2.0 * h / t_w)
    m_s = rho * area
    i_yy = rho * i_flap + spar.nonstructural_inertia[0]
    i_zz = rho * i_edge + spar.nonstructural_inertia[1]
    return SectionProperties(
        ea=e * area, ga_y=g * 2.0 * b * t_s, ga_z=g * 2.0 * h * t_w, gj=g * j,
        ei_flap=e * i_flap, ei_edge=e * i_edge + spar.edge_stiffness_extra,
        structural_mass=m_s, mass_per_length=m_s + spar.nonstructural_mass,
        inertia_cg_b=jnp.stack([i_yy + i_zz, i_yy, i_zz], -1))


# ------------------------------------------------------------------------------------------------
# The hale wing's spar
# ------------------------------------------------------------------------------------------------

_HALE_WIDTH, _HALE_HEIGHT = 0.10, 0.12  # of the 1 m chord
_HALE_GJ, _HALE_EI_FLAP, _HALE_EI_EDGE = 2e4, 4e4, 8e6  # N m^2, jaxsharp.cases.hale's wing
_HALE_MASS, _HALE_INERTIA = 0.75, (0.05, 0.05)  # kg/m; flap, chordwise kg m (I_xx = 0.1)


def _baseline_thickness():
    """Skin and web thickness (m) at which the hale box has the hale wing's GJ and EI_flap
    exactly (two equations, two unknowns; Newton on the host at import)."""
    e, g = CARBON_EPOXY_QI["youngs_modulus"], CARBON_EPOXY_QI["shear_modulus"]
    b, h = _HALE_WIDTH, _HALE_HEIGHT
    x = np.log([8e-4, 8e-4])
    for _ in range(50):
        def res(x):
            ts, tw = np.exp(x)
            i_f = 0.5 * b * ts * h**2 + tw * h**3 / 6
            j = 4 * (b * h) ** 2 / (2 * b / ts + 2 * h / tw)
            return np.array([np.log(e * i_f / _HALE_EI_FLAP), np.log(g * j / _HALE_GJ)])
        r = res(x)
        jac = np.stack([(res(x + d) - r) / 1e-7 for d in np.eye(2) * 1e-7], 1)
        x = x - np.linalg.solve(jac, r)
        if np.max(np.abs(r)) < 1e-14:
            break
    return tuple(float(v) for v in np.exp(x))


_BASELINE = _baseline_thickness()
HALE_BASELINE_SKIN_M = _BASELINE[0]
"""Baseline skin thickness (m) of :func:`hale_spar`, 0.793 mm: with
:data:`HALE_BASELINE_WEB_M` the box has the hale wing's GJ = 2e4 and EI_flap = 4e4 N m^2
exactly."""
HALE_BASELINE_WEB_M = _BASELINE[1]
"""Baseline web thickness (m) of :func:`hale_spar`, 0.796 mm (with
:data:`HALE_BASELINE_SKIN_M`)."""


def hale_spar(**overrides) -> BoxSpar:
    """The box spar of :func:`jaxsharp.cases.hale`'s wing, calibrated so that the uniform
    baseline (:data:`HALE_BASELINE_SKIN_M`, :data:`HALE_BASELINE_WEB_M`) reproduces the case:

    - carbon/epoxy quasi-isotropic (:data:`CARBON_EPOXY_QI`), chord 1 m, box 10 % of the chord
      wide and 12 % tall (a spar in a 12-14 % thick section); with these proportions one wall
      thickness pair gives both the case's GJ = 2e4 and EI_flap = 4e4 N m^2
      (``GJ / EI_flap = 0.5``): 0.793 mm skins and 0.796 mm webs;
    - the box then weighs 0.542 kg/m; the non-structural mass (0.208 kg/m) brings the section to
      the case's 0.75 kg/m, and its inertias to the case's (I_yy, I_zz) = (0.05, 0.05) kg m
      (I_xx = 0.1 kg m);
    - the box's edgewise stiffness is only 3.0e4 N m^2 (a narrow box): the case's 8e6 N m^2,
      a "stiff enough not to matter" value, is reached by ``edge_stiffness_extra`` (the
      leading- and trailing-edge structure, kept fixed);
    - the box's EA = 1.75e7 N and GA_y = 3.05e6 N, GA_z = 3.67e6 N differ from the case's
      1e7 N (a value "high enough not to matter"): the static tip deflection of the trimmed
      aircraft changes by less than 1e-3 relative (tests/test_design.py).

    ``overrides`` replace any :class:`BoxSpar` field (e.g. a heavier non-structural mass).
    """
    e, g, rho = (CARBON_EPOXY_QI[k] for k in ("youngs_modulus", "shear_modulus", "density"))
    geo = dict(youngs_modulus=e, shear_modulus=g, density=rho, chord=1.0,
               width_fraction=_HALE_WIDTH, height_fraction=_HALE_HEIGHT)
    box = box_section(BoxSpar(**geo), HALE_BASELINE_SKIN_M, HALE_BASELINE_WEB_M)
    fields = dict(geo, nonstructural_mass=_HALE_MASS - float(box.structural_mass),
                  nonstructural_inertia=(_HALE_INERTIA[0] - float(box.inertia_cg_b[1]),
                                         _HALE_INERTIA[1] - float(box.inertia_cg_b[2])),
                  edge_stiffness_extra=_HALE_EI_EDGE - float(box.ei_edge))
    fields.update(overrides)
    return BoxSpar(**fields)
