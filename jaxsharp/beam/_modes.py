"""Natural modes of a beam model about any (deformed) static state.

Generalized symmetric eigenproblem ``K phi = omega^2 M phi`` on the free DOFs, with ``K`` the
tangent stiffness at ``q`` (including the load stiffness of ``loads``, symmetrized: the modes of a
non-conservative load case are those of its symmetric part) and ``M`` the mass matrix at ``q``:
``M = L L^T`` (Cholesky), ``eigh(L^-1 K L^-T)``, ``phi = L^-T v`` (unit modal mass).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import solve_triangular
from jaxtyping import Array, Float

from ._energy import _element_data, element_strains, mass_matrix, tangent_stiffness
from ._model import BeamLoads, BeamModel, check_loads, free_dofs, reference_state, zero_loads

__all__ = ["Modes", "natural_modes", "mode_labels", "MODE_KINDS"]

MODE_KINDS = ("axial", "shear", "torsion", "flap", "edge")
"""Strain-energy groups used by :func:`mode_labels`: gamma_x (axial), gamma_y/gamma_z (shear),
kappa_x (torsion), kappa_y (``flap``: bending about y_b) and kappa_z (``edge``: bending about
z_b). The names follow the wing convention (y_b along the chord, z_b normal to the wing)."""


class Modes(eqx.Module):
    """Natural modes, ascending frequency.

    - ``omega_rad_s`` (m,): circular frequencies (rad/s); a negative value ``-sqrt(-lambda)``
      marks a negative eigenvalue ``lambda`` of the stiffness (an unstable state).
    - ``shapes`` (m, n, 6): mode shapes on all nodes (clamped DOFs zero), unit modal mass
      ``phi^T M phi = 1``, sign such that the largest component is positive.
    - ``labels``: tuple of m strings (``"flap 1"``, ``"torsion 1"``, ``"rigid"``, ...) from the
      dominant strain-energy group of each mode (:func:`mode_labels`), or None when computed
      under a jax transformation.
    """

    omega_rad_s: Float[Array, " m"]
    shapes: Float[Array, "m n 6"]
    labels: tuple[str, ...] | None = eqx.field(static=True, default=None)


def _eig_shifted(k, m, shift):
    """Lowest eigenpairs of (k, m) through ``(k + shift m)^-1 m`` (accurate for the lowest and the
    zero-frequency modes): ``k + shift m = L L^T``, ``eigh(L^-1 m L^-T) = mu``,
    ``lambda = 1/mu - shift``; modes unit modal mass."""
    chol = jnp.linalg.cholesky(k + shift * m)
    a = solve_triangular(chol, solve_triangular(chol, m, lower=True).T, lower=True)
    mu, v = jnp.linalg.eigh(0.5 * (a + a.T))
    mu, v = mu[::-1], v[:, ::-1]  # largest mu = lowest lambda first
    phi = solve_triangular(chol.T, v, lower=False)
    modal_mass = jnp.einsum("im,ij,jm->m", phi, m, phi)
    phi = phi / jnp.sqrt(modal_mass)
    lam = 1.0 / mu - shift
    return lam, phi, jnp.all(jnp.isfinite(chol))


def _eig_mass_cholesky(k, m):
    """Eigenpairs of (k, m) through ``m = L L^T``, ``eigh(L^-1 k L^-T)`` (any definiteness of k)."""
    chol = jnp.linalg.cholesky(m)
    a = solve_triangular(chol, solve_triangular(chol, k, lower=True).T, lower=True)
    lam, v = jnp.linalg.eigh(0.5 * (a + a.T))
    return lam, solve_triangular(chol.T, v, lower=False), jnp.all(jnp.isfinite(chol))


def _strain_energy_fractions(model, q, shape):
    """(5,) fractions of the strain energy of a mode shape in the groups of MODE_KINDS."""
    _, lengths = _element_data(model)
    _, de = jax.jvp(lambda qq: element_strains(model, qq), (q,), (shape,))
    s_de = jnp.einsum("eij,ej->ei", model.stiffness, de)
    e = 0.5 * lengths[:, None] * de * s_de  # (e, 6) energy per strain component
    groups = jnp.stack([e[:, 0].sum(), e[:, 1].sum() + e[:, 2].sum(), e[:, 3].sum(),
                        e[:, 4].sum(), e[:, 5].sum()])
    return groups / jnp.maximum(jnp.sum(jnp.abs(groups)), 1e-300)


@eqx.filter_jit
def _modes_core(model, q, loads, n_modes, shift):
    free = free_dofs(model)
    k = tangent_stiffness(model, loads, q)[free][:, free]
    k = 0.5 * (k + k.T)
    m = mass_matrix(model, q)[free][:, free]
    lam_s, phi_s, ok_s = _eig_shifted(k, m, shift)
    lam, phi, ok_m = jax.lax.cond(
        ok_s, lambda: (lam_s, phi_s, ok_s), lambda: _eig_mass_cholesky(k, m))
    lam, phi = lam[:n_modes], phi[:, :n_modes]
    big = jnp.argmax(jnp.abs(phi), axis=0)
    phi = phi * jnp.sign(phi[big, jnp.arange(phi.shape[1])])
    mag = jnp.abs(lam)
    pos = mag > 0
    root = jnp.sqrt(jnp.where(pos, mag, 1.0))  # double-where: finite gradient at lambda = 0
    omega = jnp.where(pos, jnp.sign(lam) * root, 0.0)
    shapes = jnp.zeros((n_modes, 6 * model.n_nodes), phi.dtype).at[:, free].set(phi.T)
    shapes = shapes.reshape(n_modes, model.n_nodes, 6)
    fractions = jax.vmap(lambda s: _strain_energy_fractions(model, q, s))(shapes)
    # roundoff level of an eigenvalue (unit modal mass): a few thousand eps max|K|
    zero_level = 1e4 * jnp.finfo(k.dtype).eps * jnp.max(jnp.abs(k))
    return omega, shapes, fractions, ok_m, zero_level


def natural_modes(model: BeamModel, q: Float[Array, "n 6"] | None = None,
                  loads: BeamLoads | None = None, n_modes: int = 10, *,
                  shift: float = 1.0, label: bool = True) -> Modes:
    """The ``n_modes`` lowest natural modes about the state ``q`` (default: the reference state)
    with the load stiffness of ``loads`` (default: none). Free structures (no clamped node) have
    six zero-frequency rigid-body modes.

    Solved as the symmetric problem of ``(K + shift M, M)`` (Cholesky of ``K + shift M``, eigh),
    which keeps the lowest and the zero-frequency modes accurate even with very stiff axial/shear
    and tiny rotary inertia; ``shift`` (rad^2/s^2) should be of the order of the lowest
    eigenvalues of interest. Where ``K + shift M`` is not positive definite (a state with
    eigenvalues below ``-shift``), the Cholesky factor of ``M`` is used instead. Raises ValueError
    when neither factorization exists (a DOF without inertia: give every section some rotary
    inertia).

    Differentiable and jittable in its arrays (labels are only computed for concrete values).
    """
    n_free = len(free_dofs(model))
    if not 1 <= int(n_modes) <= n_free:
        raise ValueError(f"natural_modes: n_modes must be in [1, {n_free}] (free DOFs), got "
                         f"{n_modes}.")
    q = reference_state(model) if q is None else q
    loads = zero_loads(model) if loads is None else loads
    check_loads(model, loads)
    if jnp.shape(q) != (model.n_nodes, 6):
        raise ValueError(f"natural_modes: q must have shape ({model.n_nodes}, 6), got "
                         f"{jnp.shape(q)}.")
    omega, shapes, fractions, ok, zero_level = _modes_core(model, q, loads, int(n_modes),
                                               jnp.asarray(shift, jnp.float64))
    labels = None
    concrete = not any(isinstance(x, jax.core.Tracer) for x in
                       jax.tree_util.tree_leaves((model, q, loads, omega)))
    if concrete:
        if not bool(ok):
            raise ValueError("natural_modes: the mass matrix is not positive definite on the free "
                             "DOFs (BeamModel.mass / lumped masses leave a DOF without inertia).")
        if label:
            labels = _labels(np.asarray(omega), np.asarray(fractions), float(zero_level))
    return Modes(omega_rad_s=omega, shapes=shapes, labels=labels)


@eqx.filter_jit
def mode_energy_fractions(model: BeamModel, q, shapes) -> Float[Array, "m 5"]:
    """(m, 5) fractions of each mode's strain energy in the groups of :data:`MODE_KINDS`, from
    the linearized element strains along the mode shapes (m, n, 6) about ``q``."""
    return jax.vmap(lambda s: _strain_energy_fractions(model, q, s))(shapes)


def _labels(omega, frac, zero_level):
    counts = dict.fromkeys(MODE_KINDS, 0)
    out = []
    for w, f in zip(omega, frac, strict=True):
        if w * w <= zero_level or not np.all(np.isfinite(f)):
            out.append("rigid")
            continue
        kind = MODE_KINDS[int(np.argmax(f))]
        counts[kind] += 1
        out.append(f"{kind} {counts[kind]}")
    return tuple(out)


def mode_labels(model: BeamModel, q, omega_rad_s, shapes, zero_level: float = 1e-8
                ) -> tuple[str, ...]:
    """Labels from the dominant strain-energy group (:data:`MODE_KINDS`), numbered per group;
    ``"rigid"`` for modes with ``omega^2 <= zero_level`` (rad^2/s^2; :func:`natural_modes` uses
    the roundoff level of its stiffness matrix, ``1e4 eps max|K|`` per unit modal mass)."""
    return _labels(np.asarray(omega_rad_s), np.asarray(mode_energy_fractions(model, q, shapes)),
                   zero_level)
