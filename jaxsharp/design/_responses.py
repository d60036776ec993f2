"""Differentiable responses of a design: trim of the aircraft, divergence and flutter of its
clamped wing, the free aircraft's least-damped eigenvalue and the peak gust root bending moment.

Every response is a function of ``(design, spar)`` for a fixed mesh (the model built once);
gradients come from the implicit function theorem (trim, flutter), eigenvalue perturbation
(divergence, least-damped eigenvalue) and autodiff through the linearization (``jax.jacfwd`` of
the coupled step) and the linear gust march.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._eigen import divergence_speed, least_damped_eigenvalue
from ._parametrization import SparDesign, WingElements, apply_design, wing_elements
from ._section import BoxSpar

__all__ = ["TrimResponse", "trim_response", "clamped_hale_wing", "wing_divergence_speed",
           "ClampedWingFlutter", "aircraft_least_damped", "GustLoad", "peak_gust_rbm"]


class TrimResponse(eqx.Module):
    """Trimmed level flight of a design: ``alpha`` (rad), ``elevator`` (rad), ``thrust`` (N per
    propeller), ``tip_deflection`` (m, vertical, starboard tip), ``root_bending_moment`` (N m),
    and ``converged``; differentiable (implicit function theorem of the trim)."""

    alpha: Float[Array, ""]
    elevator: Float[Array, ""]
    thrust: Float[Array, ""]
    tip_deflection: Float[Array, ""]
    root_bending_moment: Float[Array, ""]
    converged: Array


def trim_response(model, design: SparDesign, spar: BoxSpar, u_inf, **trim_kwargs
                  ) -> TrimResponse:
    """Trim the free-flying ``model`` with the wing of ``design`` at ``u_inf`` (m/s)
    (:func:`jaxsharp.coupled.trim`, one compiled program per mesh: a new design, spar or speed
    reuses it) and summarise it (:func:`jaxsharp.coupled.wing_summary`). Differentiable in
    ``design``, ``spar`` and ``u_inf`` (``jax.jvp`` / ``jax.jacfwd``; reverse mode too)."""
    from ..coupled import trim, wing_summary

    if not model.free_flying:
        raise ValueError(f"trim_response: model '{model.name}' is clamped; it needs a "
                         "free-flying aircraft (e.g. jaxsharp.cases.hale()).")
    m = apply_design(model, design, spar)
    sol = trim(m, u_inf, **trim_kwargs)
    w = wing_summary(m, sol)
    return TrimResponse(sol.alpha, sol.elevator, sol.thrust, w.tip_deflection,
                        w.root_bending_moment, sol.converged)


def clamped_hale_wing(*, n_elements: int = 4, m_chordwise: int = 4, mirror: bool = True):
    """The semi-wing of :func:`jaxsharp.cases.hale` as a clamped wing (16 m, chord 1 m, elastic
    axis and CG at mid-chord, the hale wing's sections, rho of 20 km, gravity off), surface
    named ``"wing"`` so that :func:`apply_design` finds it. The hale's 10 deg dihedral of the
    outer 4 m is ignored (a straight wing: the dihedral couples the outboard flap and edge
    motion, a small effect on the first flap-torsion flutter), and so are the fuselage, tail
    and payload (a wall at the root)."""
    from ..cases import HALE_RHO, clamped_wing

    return clamped_wing(span=16.0, chord=1.0, elastic_axis_fraction=0.5, cg_fraction=0.5,
                        mass_per_length=0.75, inertia_cg_b=(0.1, 0.05, 0.05), gj=2e4,
                        ei_flap=4e4, ei_edge=8e6, rho=HALE_RHO, n_elements=n_elements,
                        m_chordwise=m_chordwise, mirror=mirror, name="wing")


def wing_divergence_speed(wing, design: SparDesign, spar: BoxSpar) -> Float[Array, ""]:
    """Static divergence speed (m/s) of the clamped ``wing`` with the box of ``design``
    (:func:`~jaxsharp.design.divergence_speed`: differentiable by eigenvalue perturbation).
    One compile per mesh of the two Jacobians (and of their derivative)."""
    return divergence_speed(apply_design(wing, design, spar))


# ------------------------------------------------------------------------------------------------
# Flutter of the clamped wing
# ------------------------------------------------------------------------------------------------


@eqx.filter_jit
def _clamped_system(wing, elements, speed, design, spar, settings, q0):
    from ..linear import linearize_clamped_wing

    return linearize_clamped_wing(apply_design(wing, design, spar, wing=elements), speed,
                                  settings, q=q0)


class ClampedWingFlutter(eqx.Module):
    """Flutter of a clamped wing as a differentiable function of the design.

    ``wing``: the clamped model (e.g. :func:`clamped_hale_wing`); ``wake_chords``: frozen wake
    length (chords; ``U dt`` = one chordwise panel). ``__call__(design, spar, speed_guess,
    s_guess)`` returns the :class:`~jaxsharp.linear.FlutterPoint` by
    :func:`jaxsharp.linear.flutter_speed` (Newton on ``Re s(V) = 0`` on the host; derivative by
    the implicit function theorem from the pencil's eigenvectors and a jvp of the jacfwd
    linearization). One compiled linearization per mesh and one of its jvp: on a 2-core CPU the
    jvp's compile dominates (minutes; module :mod:`jaxsharp.design` docstring).
    """

    wing: object
    settings: object
    q0: Array
    elements: WingElements

    def __init__(self, wing, *, wake_chords: float = 8.0):
        from ..beam import reference_state
        from ..coupled import CoupledSettings
        from ..uvlm import FrozenWake

        if wing.free_flying:
            raise ValueError("ClampedWingFlutter: the model is free-flying (clamped wings "
                             "only).")
        m = wing.surfaces[0].offsets_a.shape[0] - 1
        self.wing = wing
        self.settings = CoupledSettings(free_flying=False, m_wake=max(int(round(wake_chords * m)),
                                                                      2), wake=FrozenWake())
        self.q0 = reference_state(wing.beam)
        self.elements = wing_elements(wing)

    def system(self, speed, params):
        """The linear model at ``speed`` (m/s) of the wing with ``params = (design, spar)``."""
        design, spar = params
        # a strong float64 speed: flutter_speed passes Python floats (weakly typed) and its
        # callbacks strong arrays; one compiled program (and one of its jvp) for both
        speed = jnp.asarray(speed, jnp.float64)
        return _clamped_system(self.wing, self.elements, speed, design, spar, self.settings,
                               self.q0)

    def __call__(self, design: SparDesign, spar: BoxSpar, speed_guess: float,
                 s_guess: complex | None = None):
        from ..linear import flutter_speed

        return flutter_speed(self.system, (design, spar), float(speed_guess), s_guess=s_guess)

    def sweep(self, design: SparDesign, spar: BoxSpar, speeds):
        """Tracked eigenvalues over ``speeds`` and their first crossings
        (:func:`jaxsharp.linear.eigen_sweep`, :func:`jaxsharp.linear.find_crossings`), e.g. to
        find the guesses for ``__call__``."""
        from ..linear import eigen_sweep, find_crossings

        sw = eigen_sweep(lambda v: self.system(v, (design, spar)), speeds, vmap=False)
        return sw, find_crossings(sw)


# ------------------------------------------------------------------------------------------------
# The free aircraft: least-damped eigenvalue and peak gust root bending moment
# ------------------------------------------------------------------------------------------------


@eqx.filter_jit
def _aircraft_system(model, elements, design, spar, trim_solution, u_inf, dt, settings):
    from ..linear import linearize_at_trim

    m = apply_design(model, design, spar, wing=elements)
    ss, _, _, _ = linearize_at_trim(m, trim_solution, u_inf, dt, settings, False, True, True)
    return ss


def _aircraft_settings(model, m_wake):
    from ..beam import Newmark
    from ..coupled import CoupledSettings
    from ..uvlm import FrozenWake

    return CoupledSettings(Newmark(0.0, free_flying=True, reference_node=model.reference_node),
                           wake=FrozenWake(), m_wake=int(m_wake), n_subiterations=1)


def aircraft_least_damped(model, design: SparDesign, spar: BoxSpar, u_inf, *, m_wake: int,
                          max_abs_imag: float | None = None, min_abs_s: float = 1e-3):
    """The least-damped continuous eigenvalue ``s`` (1/s) of the trimmed free aircraft with the
    wing of ``design`` (strongly coupled step, frozen wake of ``m_wake`` rows, ``U dt`` = one
    chordwise panel), among the oscillations the time step resolves (``|Im s| <=
    max_abs_imag``, default half the Nyquist frequency; real eigenvalues are all kept: a
    deadbeat one far beyond the time step is never the least damped) and ``|s| >= min_abs_s``
    (the neutral heading and position modes left out).

    Differentiable in ``design``/``spar``: the trim by the implicit function theorem, the
    linearization by forward-over-forward autodiff (a jvp of the ``jax.jacfwd`` of the coupled
    step), the eigenvalue by perturbation (:func:`least_damped_eigenvalue`). Cost: the jvp of the
    aircraft linearization is the heaviest compile of the package: on the small mesh it ran for
    over 25 min on a loaded 2-core, 24 GB machine without finishing (the slow test in
    tests/test_design.py has not yet run to the end); once compiled, one derivative direction
    costs about one linearization.
    """
    from ..coupled import panel_dt, trim

    u_inf = jnp.asarray(u_inf, jnp.float64)
    m = apply_design(model, design, spar)
    sol = trim(m, u_inf)
    dt = panel_dt(model, u_inf)
    ss = _aircraft_system(model, wing_elements(model), design, spar, sol, u_inf, dt,
                          _aircraft_settings(model, m_wake))
    limit = float(0.5 * np.pi / float(jax.lax.stop_gradient(dt))) if max_abs_imag is None \
        else float(max_abs_imag)
    return least_damped_eigenvalue(ss.A, ss.E, ss.dt, min_abs_s=min_abs_s, max_abs_imag=limit)


class GustLoad(eqx.Module):
    """Peak gust load of a design: ``peak`` (N m, max |deviation| of the root bending moment in
    a 1-cos gust of the critical length), ``length`` (m, the critical length: held fixed under
    differentiation, by the envelope theorem ``d peak / d length = 0`` there), and
    ``trim_root_bending_moment`` (N m, the static part; the upward gust's total is their sum)."""

    peak: Float[Array, ""]
    length: Float[Array, ""]
    trim_root_bending_moment: Float[Array, ""]


def _gust_model(model, design, spar, u_inf, m_wake):
    from ..coupled import trim
    from ..encounter import linear_gust_model

    m = apply_design(model, design, spar)
    sol = trim(m, u_inf)
    return linear_gust_model(m, u_inf, m_wake=m_wake, trim_solution=sol), sol


def peak_gust_rbm(model, design: SparDesign, spar: BoxSpar, u_inf, *, intensity, n_steps: int,
                  m_wake: int, length=None, lengths=None, sensor: str = "root_bending_moment"
                  ) -> GustLoad:
    """Peak root bending moment deviation (N m) of the trimmed aircraft with the wing of
    ``design`` in a 1-cos gust of ``intensity`` (m/s) on its linear model
    (:func:`jaxsharp.encounter.linear_gust_model`, ``n_steps`` steps): at ``length`` (m) if
    given, otherwise at the critical length (:func:`jaxsharp.encounter.critical_gust_length`
    over ``lengths``), which is then held fixed (stop-gradient: its derivative vanishes at an
    interior maximum, the envelope theorem).

    Differentiable in ``design`` through the trim (implicit function theorem), the
    linearization (jvp of a ``jax.jacfwd``) and the linear march; the peak is a max over time
    steps (differentiable where the maximum is attained at one step). Cost: like
    :func:`aircraft_least_damped` plus the march; its slow test's compile ran out of memory
    (LLVM) on the shared 24 GB test machine, so its gradient check is still to be measured.
    """
    from ..encounter import critical_gust_length, linear_encounter, one_minus_cosine, peak

    g, sol = _gust_model(model, design, spar, u_inf, m_wake)
    g1 = g.select((sensor,))
    if length is None:
        crit = critical_gust_length(jax.lax.stop_gradient(g1), intensity, n_steps,
                                    lengths=lengths, sensor=sensor)
        length = crit.length
    length = jax.lax.stop_gradient(jnp.asarray(length, jnp.float64))
    resp = linear_encounter(g1, one_minus_cosine(g1, intensity, length), n_steps)
    from ..coupled import wing_summary

    rbm0 = wing_summary(apply_design(model, design, spar), sol).root_bending_moment
    return GustLoad(peak(resp, sensor), length, rbm0)
