"""Differentiable extreme eigenvalues: the static divergence speed of a clamped wing and the
least-damped eigenvalue of a linear model.

Both solve the eigenproblem on the host (``jax.pure_callback``) and differentiate by the
first-order perturbation of a simple eigenvalue (``jax.custom_jvp``): for ``A r = mu B r``,
``l^H A = mu l^H B``, ``dmu = l^H (dA - mu dB) r / (l^H B r)``. Only the matrices are
differentiated (forward or reverse mode, through whatever built them), never the eigensolver.
A repeated (defective or degenerate) eigenvalue has no derivative; the tests use simple ones.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

__all__ = ["divergence_speed", "largest_real_generalized_eigenvalue",
           "least_damped_eigenvalue"]


def _host_largest_real(a, b):
    """Largest positive real ``mu`` of ``a r = mu b r`` with its left and right vectors (real
    arithmetic); NaN when there is none."""
    a, b = np.asarray(a), np.asarray(b)
    w, vl, vr = scipy.linalg.eig(a, b, left=True, right=True)
    ok = np.isfinite(w) & (np.abs(w.imag) <= 1e-9 * np.maximum(np.abs(w), 1e-300)) & (
        w.real > 0)
    n = a.shape[0]
    if not np.any(ok):
        return np.float64(np.nan), np.full(n, np.nan), np.full(n, np.nan)
    i = np.nonzero(ok)[0][np.argmax(w.real[ok])]
    return (np.float64(w[i].real), np.asarray(vl[:, i].real, np.float64),
            np.asarray(vr[:, i].real, np.float64))


def _solve_real(a, b):
    n = a.shape[0]
    shapes = (jax.ShapeDtypeStruct((), jnp.float64), jax.ShapeDtypeStruct((n,), jnp.float64),
              jax.ShapeDtypeStruct((n,), jnp.float64))
    return jax.pure_callback(_host_largest_real, shapes, a, b, vmap_method="sequential")


@jax.custom_jvp
def largest_real_generalized_eigenvalue(a, b):
    """The largest positive real eigenvalue ``mu`` of the pencil ``a r = mu b r`` (NaN if none),
    differentiable in ``a`` and ``b`` (module docstring)."""
    return _solve_real(a, b)[0]


@largest_real_generalized_eigenvalue.defjvp
def _largest_real_jvp(primals, tangents):
    a, b = primals
    da, db = tangents
    mu, left, right = _solve_real(a, b)
    dmu = left @ (da - mu * db) @ right / (left @ b @ right)
    return mu, dmu


def divergence_speed(model):
    """Static divergence speed (m/s) of a clamped ``model`` about its undeformed state at zero
    incidence (NaN when none), differentiable in every leaf of the model.

    The same eigenproblem as :func:`jaxsharp.coupled.static_divergence_speed`: ``K r = U^2 K_a r``
    with the structural tangent ``K`` and the aerodynamic stiffness per unit ``U^2`` ``K_a`` on
    the free DOFs (``jax.jacfwd`` of the static residual), ``U_D = 1 / sqrt(mu_max)`` for the
    largest real ``mu`` of ``K_a r = mu K r``; here ``mu`` is differentiated by its left and
    right eigenvectors (module docstring), so ``jax.grad`` / ``jax.jacfwd`` of ``U_D`` cost the
    reverse / forward derivative of the two Jacobians.
    """
    from ..coupled import divergence_matrices  # the matrices of static_divergence_speed

    if model.free_flying:
        raise ValueError("divergence_speed: the model is free-flying (clamped wings only).")
    k_s, k_a = divergence_matrices(model)
    return 1.0 / jnp.sqrt(largest_real_generalized_eigenvalue(k_a, k_s))


# ------------------------------------------------------------------------------------------------
# Least-damped eigenvalue of a descriptor system
# ------------------------------------------------------------------------------------------------


def _host_least_damped(a, e, dt, min_abs_s, max_abs_imag):
    """Continuous eigenvalue ``s = log(z) / dt`` of ``a v = z e v`` with the largest real part
    among finite ones with ``|s| >= min_abs_s`` and ``|Im s| <= max_abs_imag``; ``z`` and the
    left and right vectors."""
    a, e = np.asarray(a), np.asarray(e)
    z, vl, vr = scipy.linalg.eig(a, e, left=True, right=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.log(z) / float(dt)
    ok = np.isfinite(s) & (np.abs(s) >= float(min_abs_s)) & (np.abs(s.imag) <= float(
        max_abs_imag)) & (s.imag >= 0)
    n = a.shape[0]
    if not np.any(ok):
        nan = np.complex128(np.nan)
        return nan, np.full(n, nan), np.full(n, nan)
    i = np.nonzero(ok)[0][np.argmax(s.real[ok])]
    return (np.complex128(z[i]), np.asarray(vl[:, i], np.complex128),
            np.asarray(vr[:, i], np.complex128))


def least_damped_eigenvalue(a, e, dt, *, min_abs_s: float = 1e-3,
                            max_abs_imag: float = np.inf):
    """The continuous-time eigenvalue ``s`` (1/s, upper half plane) with the largest real part
    of the discrete pencil ``a x+ = z e x`` (``s = log(z) / dt``), among those with ``|s| >=
    min_abs_s`` (leaves out the neutral heading / position modes at ``s = 0``) and ``|Im s| <=
    max_abs_imag`` (e.g. the frequencies the time step resolves). Differentiable in ``a``, ``e``
    and ``dt`` (``dz = w^H (da - z de) v / (w^H e v)``, ``ds = dz / (z dt) - s ddt / dt``).
    ``min_abs_s``, ``max_abs_imag`` are Python floats (they select, they are not
    differentiated)."""
    lo, hi = float(min_abs_s), float(max_abs_imag)
    n = a.shape[0]
    shapes = (jax.ShapeDtypeStruct((), jnp.complex128), jax.ShapeDtypeStruct((n,), jnp.complex128),
              jax.ShapeDtypeStruct((n,), jnp.complex128))

    def solve(a_, e_, dt_):
        return jax.pure_callback(lambda x, y, t: _host_least_damped(x, y, t, lo, hi), shapes,
                                 a_, e_, dt_, vmap_method="sequential")

    @jax.custom_jvp
    def s_of(a_, e_, dt_):
        z, _, _ = solve(a_, e_, dt_)
        return jnp.log(z) / dt_

    @s_of.defjvp
    def _jvp(primals, tangents):
        a_, e_, dt_ = primals
        da, de, ddt = tangents
        z, w, v = solve(a_, e_, dt_)
        dz = jnp.vdot(w, (da - z * de) @ v) / jnp.vdot(w, e_ @ v)
        s = jnp.log(z) / dt_
        return s, dz / (z * dt_) - s * ddt / dt_

    return s_of(jnp.asarray(a, jnp.float64), jnp.asarray(e, jnp.float64),
                jnp.asarray(dt, jnp.float64))
