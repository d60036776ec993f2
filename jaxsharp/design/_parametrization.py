"""Wall-thickness laws over the span and the map (model, design) -> model.

A :class:`SparDesign` holds the logarithms of the skin and web thicknesses, either as a
polynomial in the normalised arc length ``eta = s / semi_span`` from the wing root (``k``
coefficients: 1 uniform, 2 log-linear taper, 3 log-quadratic) or one value per element of a
semi-span (``per_element=True``). ``t = exp(ln t)`` stays positive for any real design vector,
which is what a gradient-based optimiser moves. Both semi-spans of a wing get the same
thicknesses (symmetric design); an element's thickness is the law's value at its mid-point.

:func:`apply_design` replaces the wing elements' ``beam.stiffness`` and ``beam.mass`` of a model
with those of the sizing law (:func:`~jaxsharp.design.box_section`) by ``eqx.tree_at``; the
wing's element indices and mid-point arc lengths are static (from the mesh), every float a
traced leaf, so a new design (or a new spar material) runs the same compiled program.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._section import HALE_BASELINE_SKIN_M, HALE_BASELINE_WEB_M, BoxSpar, box_section

__all__ = ["SparDesign", "WingElements", "wing_elements", "apply_design", "thickness",
           "wing_structural_mass", "hale_baseline_design"]


def _concrete(*xs) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(xs))


class SparDesign(eqx.Module):
    """Design variables of the box spar: ``log_skin``, ``log_web`` (k,) the logarithms of the
    skin and web thickness (ln of metres), polynomial coefficients in ``eta`` (lowest degree
    first) or, with ``per_element`` (static), one value per semi-span element, root first."""

    log_skin: Float[Array, " k"]
    log_web: Float[Array, " k"]
    per_element: bool = eqx.field(static=True, default=False)

    def __init__(self, log_skin, log_web, per_element: bool = False):
        self.log_skin = jnp.asarray(log_skin, jnp.float64)
        self.log_web = jnp.asarray(log_web, jnp.float64)
        self.per_element = bool(per_element)

    def __check_init__(self):
        for name in ("log_skin", "log_web"):
            x = getattr(self, name)
            if x.ndim != 1 or x.shape[0] < 1:
                raise ValueError(f"SparDesign.{name} must have shape (k,) with k >= 1 (ln m: "
                                 f"polynomial coefficients or one per element), got {x.shape}.")
            if _concrete(x) and not bool(np.all(np.isfinite(np.asarray(x)))):
                raise ValueError(f"SparDesign.{name} (ln m) must be finite.")
        if self.log_skin.shape != self.log_web.shape:
            raise ValueError("SparDesign.log_skin and log_web must have the same shape, got "
                             f"{self.log_skin.shape} and {self.log_web.shape}.")

    @classmethod
    def uniform(cls, t_skin, t_web, *, n_coefficients: int = 1, per_element: bool = False):
        """A spanwise-uniform design of thicknesses ``t_skin``, ``t_web`` (m, > 0) with
        ``n_coefficients`` law coefficients (higher ones zero) or elements (``per_element``)."""
        for name, t in (("t_skin", t_skin), ("t_web", t_web)):
            if _concrete(t) and not (np.ndim(t) == 0 and float(t) > 0 and np.isfinite(t)):
                raise ValueError(f"SparDesign.uniform: {name} (m) must be a finite scalar > 0; "
                                 f"got {t}.")
        if int(n_coefficients) < 1:
            raise ValueError(f"SparDesign.uniform: n_coefficients must be >= 1; got "
                             f"{n_coefficients}.")
        k = int(n_coefficients)
        if per_element:
            return cls(jnp.full(k, jnp.log(t_skin)), jnp.full(k, jnp.log(t_web)), True)
        first = jnp.zeros(k).at[0].set(1.0)
        return cls(first * jnp.log(t_skin), first * jnp.log(t_web), False)

    @property
    def n_variables(self) -> int:
        return 2 * self.log_skin.shape[0]

    def to_vector(self) -> Float[Array, " 2k"]:
        """The design vector ``[log_skin, log_web]`` (2k,)."""
        return jnp.concatenate([self.log_skin, self.log_web])

    def from_vector(self, x) -> SparDesign:
        """A design of the same kind from a vector (2k,) (traced or concrete)."""
        x = jnp.asarray(x, jnp.float64)
        k = self.log_skin.shape[0]
        if x.shape != (2 * k,):
            raise ValueError(f"SparDesign.from_vector: need shape ({2 * k},) "
                             f"([log_skin, log_web]), got {x.shape}.")
        return SparDesign(x[:k], x[k:], self.per_element)


def hale_baseline_design(n_coefficients: int = 2, per_element: bool = False) -> SparDesign:
    """The uniform baseline of :func:`~jaxsharp.design.hale_spar` (0.793 mm skins, 0.796 mm
    webs: the hale wing's GJ and EI_flap), as a law of ``n_coefficients`` coefficients."""
    return SparDesign.uniform(HALE_BASELINE_SKIN_M, HALE_BASELINE_WEB_M,
                              n_coefficients=n_coefficients, per_element=per_element)


class WingElements(eqx.Module):
    """The wing's elements in a model (static, from the mesh): ``indices`` (w,) into
    ``beam.stiffness``; ``eta`` (w,) mid-point arc length over the semi-span (0 root, 1 tip);
    ``semi_index`` (w,) the element's position from the root on its semi-span (0..n_semi-1);
    ``n_semi`` elements per semi-span; ``semi_span_m``."""

    indices: tuple[int, ...] = eqx.field(static=True)
    eta: tuple[float, ...] = eqx.field(static=True)
    semi_index: tuple[int, ...] = eqx.field(static=True)
    n_semi: int = eqx.field(static=True)
    semi_span_m: float = eqx.field(static=True)


def wing_elements(model, surface: str = "wing") -> WingElements:
    """The elements joining consecutive nodes of the lifting surface named ``surface`` (e.g. the
    hale's whole wing through the reference node, or a clamped semi-wing from its clamped root),
    with their mid-point arc lengths from the root (the reference node of a free-flying model,
    the clamped node of a clamped one)."""
    names = [s.name for s in model.surfaces]
    if surface not in names:
        raise ValueError(f"wing_elements: no lifting surface named '{surface}'; the model has "
                         f"{names}.")
    nodes = list(model.surfaces[names.index(surface)].nodes)
    root = (model.reference_node if model.free_flying else
            next((n for n in model.beam.clamped_nodes if n in nodes), None))
    if root is None or root not in nodes:
        raise ValueError(f"wing_elements: surface '{surface}' must pass through the model's root "
                         "node (the reference node, or a clamped node).")
    if not _concrete(model.beam.node_positions_a):
        raise ValueError("wing_elements: the model's node positions are traced (inside jit); "
                         "call wing_elements(model) outside and pass it as apply_design(..., "
                         "wing=...).")
    x = np.asarray(model.beam.node_positions_a)
    en = np.asarray(model.beam.element_nodes)
    pair_to_e = {frozenset(map(int, p)): e for e, p in enumerate(en)}
    r = nodes.index(root)
    out = []  # (element, arc length of its mid-point, position from the root)
    semi_lengths = []
    for side in (nodes[r::-1], nodes[r:]):
        s, k = 0.0, 0
        for a, b in zip(side[:-1], side[1:], strict=True):
            e = pair_to_e.get(frozenset((int(a), int(b))))
            if e is None:
                raise ValueError(f"wing_elements: nodes {a} and {b} of surface '{surface}' are "
                                 "not joined by one element.")
            length = float(np.linalg.norm(x[b] - x[a]))
            out.append((e, s + 0.5 * length, k))
            s += length
            k += 1
        if k:
            semi_lengths.append((s, k))
    if len({k for _, k in semi_lengths}) != 1 or (len(semi_lengths) == 2 and abs(
            semi_lengths[0][0] - semi_lengths[1][0]) > 1e-9 * semi_lengths[0][0]):
        raise ValueError("wing_elements: the two semi-spans must have the same length and "
                         f"element count; got {semi_lengths}.")
    semi, n_semi = semi_lengths[0]
    out.sort()
    return WingElements(tuple(e for e, _, _ in out), tuple(s / semi for _, s, _ in out),
                        tuple(k for _, _, k in out), n_semi, semi)


def thickness(design: SparDesign, wing: WingElements):
    """Skin and web thickness (m) of every wing element, ``(t_skin (w,), t_web (w,))``."""
    if design.per_element:
        if design.log_skin.shape[0] != wing.n_semi:
            raise ValueError(f"thickness: a per-element design needs {wing.n_semi} values per "
                             f"semi-span (the mesh's), got {design.log_skin.shape[0]}.")
        idx = np.asarray(wing.semi_index)
        return jnp.exp(design.log_skin[idx]), jnp.exp(design.log_web[idx])
    eta = np.asarray(wing.eta)
    powers = eta[:, None] ** np.arange(design.log_skin.shape[0])[None, :]
    return jnp.exp(powers @ design.log_skin), jnp.exp(powers @ design.log_web)


def apply_design(model, design: SparDesign, spar: BoxSpar, *, surface: str = "wing",
                 wing: WingElements | None = None):
    """``model`` with its wing elements' ``beam.stiffness`` and ``beam.mass`` those of the box
    ``spar`` of thicknesses ``design`` (``eqx.tree_at``; every other leaf unchanged). Jittable
    and differentiable in ``design`` and ``spar``; the wing's elements are found from the mesh
    (:func:`wing_elements`), or given as ``wing`` (static: needed when the model itself is a
    traced argument of a jitted function)."""
    if not isinstance(design, SparDesign):
        raise ValueError(f"apply_design: design must be a SparDesign, got {type(design)}.")
    if not isinstance(spar, BoxSpar):
        raise ValueError(f"apply_design: spar must be a BoxSpar, got {type(spar)}.")
    wing = wing_elements(model, surface) if wing is None else wing
    t_s, t_w = thickness(design, wing)
    sec = box_section(spar, t_s, t_w)
    idx = np.asarray(wing.indices)
    k = model.beam.stiffness.at[idx].set(sec.stiffness_matrix())
    m = model.beam.mass.at[idx].set(sec.mass_matrix())
    return eqx.tree_at(lambda mo: (mo.beam.stiffness, mo.beam.mass), model, (k, m))


def wing_structural_mass(model, design: SparDesign, spar: BoxSpar, *, surface: str = "wing",
                         wing: WingElements | None = None) -> Float[Array, ""]:
    """Mass (kg) of the box spar over the whole wing (both semi-spans of an aircraft; the
    semi-span of a clamped wing): sum of ``rho A`` times the element lengths. Differentiable;
    ``wing`` as in :func:`apply_design`."""
    wing = wing_elements(model, surface) if wing is None else wing
    t_s, t_w = thickness(design, wing)
    sec = box_section(spar, t_s, t_w)
    en = np.asarray(model.beam.element_nodes)[np.asarray(wing.indices)]
    x = model.beam.node_positions_a
    length = jnp.linalg.norm(x[en[:, 1]] - x[en[:, 0]], axis=1)
    return jnp.sum(sec.structural_mass * length)
