"""Flutter and divergence from eigenvalues over a speed range, and a differentiable flutter speed.

``system_fn(speed)`` (or ``system_fn(speed, params)``) returns a :class:`DescriptorStateSpace`
(anything with ``A, E, dt``). :func:`eigen_sweep` vmaps it over the speeds and tracks every
eigenvalue branch; :func:`find_crossings` reports the first crossing of the imaginary axis by a
complex branch (flutter, interpolated speed and frequency) and by a real branch (divergence).

:func:`flutter_speed` refines the flutter point by Newton on ``Re s(V, p) = 0`` and is
differentiable in ``p`` by the implicit function theorem::

    dV_f/dp = -(d Re s / dp) / (d Re s / dV)

with eigenvalue derivatives from the left and right eigenvectors of the pencil,
``dz = w^H (dA - z dE) v / (w^H E v)``, ``ds = dz / (z dt) - s d(dt) / dt`` (the time step may
depend on the speed, as in the UVLM where ``V dt / c`` is fixed).
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Complex, Float

from ._eigen import eigen, left_right_vectors

__all__ = ["EigenSweep", "eigen_sweep", "FlutterResult", "find_crossings", "FlutterPoint",
           "flutter_speed"]


class EigenSweep(eqx.Module):
    """Eigenvalues over speeds: ``speeds`` (k,) m/s, ``s`` (k, m) continuous eigenvalues (1/s),
    column j one tracked branch (nearest-neighbour assignment between neighbouring speeds;
    NaN where a branch has no eigenvalue)."""

    speeds: Float[Array, " k"]
    s: Complex[Array, "k m"]


class FlutterResult(eqx.Module):
    """First crossings: ``flutter_speed_m_s``, ``flutter_frequency_rad_s`` (NaN when none),
    ``divergence_speed_m_s`` (NaN when none), and the branch indices in the sweep (-1 when
    none)."""

    flutter_speed_m_s: Float[Array, ""]
    flutter_frequency_rad_s: Float[Array, ""]
    divergence_speed_m_s: Float[Array, ""]
    flutter_branch: int = eqx.field(static=True, default=-1)
    divergence_branch: int = eqx.field(static=True, default=-1)


def _match(prev, cur):
    """Permutation of ``cur`` that matches ``prev`` (Hungarian assignment on |ds|)."""
    from scipy.optimize import linear_sum_assignment

    a = np.where(np.isfinite(prev), prev, 1e30)
    b = np.where(np.isfinite(cur), cur, -1e30)
    cost = np.abs(a[:, None] - b[None, :])
    cost = np.where(np.isfinite(cost), cost, 1e300)
    _, col = linear_sum_assignment(np.minimum(cost, 1e300))
    return col


def _track(prev, cur):
    """``cur`` reordered to match ``prev`` branch by branch."""
    return cur[_match(prev, cur)]


def crossings(speeds, s, *, re_tol: float = 1e-6, im_tol: float = 1e-6) -> list[tuple]:
    """Every first crossing of ``Re s = 0`` from below by a tracked branch, lowest speed first:
    ``(speed, kind, branch, i, frequency)`` with ``kind`` ``"flutter"`` (complex; a conjugate
    pair counted once, by its upper-half-plane branch) or ``"divergence"`` (real at either
    end), linearly
    interpolated between ``speeds[i]`` and ``speeds[i + 1]``. ``s`` (k, m) tracked branches;
    a branch must move by more than ``re_tol`` (1/s) across the axis (neutral states are none);
    below ``im_tol`` (rad/s) a branch is real."""
    v, s = np.asarray(speeds), np.asarray(s)
    out = []
    for j in range(s.shape[1]):
        re, im = s[:, j].real, s[:, j].imag
        for i in range(len(v) - 1):
            r0, r1 = re[i], re[i + 1]
            if not (np.isfinite(r0) and np.isfinite(r1)) or not (r0 < 0.0 <= r1):
                continue
            if max(abs(r0), abs(r1)) <= re_tol:
                continue
            real = min(abs(im[i]), abs(im[i + 1])) <= im_tol
            if not real and min(im[i], im[i + 1]) < 0.0:
                continue  # the lower conjugate of a flutter branch
            f = -r0 / (r1 - r0)
            out.append((v[i] + f * (v[i + 1] - v[i]), "divergence" if real else "flutter", j,
                        i, abs(im[i]) + f * (abs(im[i + 1]) - abs(im[i]))))
            break
    return sorted(out, key=lambda c: c[0])


def eigen_sweep(system_fn: Callable, speeds, *, vmap: bool = True, **eigen_kw) -> EigenSweep:
    """Eigenvalues of ``system_fn(V)`` for every speed in ``speeds`` (m/s), tracked by branch.

    ``vmap=True`` builds all systems in one ``jax.vmap`` (one compilation) before the host
    eigen-solves; ``vmap=False`` calls ``system_fn`` in a loop. ``eigen_kw`` go to
    :func:`eigen` (``n_modes``/``target`` for shift-invert on large systems).
    """
    speeds = jnp.asarray(speeds, jnp.float64)
    if vmap:
        batch = jax.vmap(system_fn)(speeds)
        get = lambda i: jax.tree_util.tree_map(lambda x: x[i], batch)  # noqa: E731
    else:
        get = lambda i: system_fn(speeds[i])  # noqa: E731
    rows = []
    for i in range(speeds.shape[0]):
        rows.append(np.asarray(eigen(get(i), **eigen_kw).s))
    m = max(len(r) for r in rows)
    s = np.full((len(rows), m), np.nan + 0j)
    for i, r in enumerate(rows):
        r = np.concatenate([r, np.full(m - len(r), np.nan + 0j)])
        s[i] = r if i == 0 else _track(s[i - 1], r)
    return EigenSweep(speeds, jnp.asarray(s))


def find_crossings(sweep: EigenSweep, *, re_tol: float = 1e-6,
                   im_tol: float = 1e-6) -> FlutterResult:
    """First crossing of ``Re s = 0`` from below by a complex branch (``|Im s| > im_tol``:
    flutter) and by a real branch (divergence), linearly interpolated in speed. Branches must
    move by more than ``re_tol`` (1/s) across the axis (neutral ``s = 0`` states are ignored)."""
    best = {"flutter": (np.inf, np.nan, -1), "divergence": (np.inf, np.nan, -1)}
    for vc, kind, j, _, freq in crossings(sweep.speeds, sweep.s, re_tol=re_tol, im_tol=im_tol):
        if vc < best[kind][0]:
            best[kind] = (vc, freq, j)
    fl, dv = best["flutter"], best["divergence"]
    nan = lambda x: jnp.asarray(x if np.isfinite(x) else np.nan)  # noqa: E731
    return FlutterResult(nan(fl[0]), nan(fl[1]) if fl[2] >= 0 else jnp.asarray(np.nan),
                         nan(dv[0]), int(fl[2]), int(dv[2]))


# ------------------------------------------------------------------------------------------------
# Differentiable flutter speed
# ------------------------------------------------------------------------------------------------


class FlutterPoint(eqx.Module):
    """``speed_m_s``, ``frequency_rad_s`` (``|Im s|``) and ``eigenvalue`` ``s`` (1/s, its real
    part ~0) of the critical mode at the flutter point; differentiable in the parameters."""

    speed_m_s: Float[Array, ""]
    frequency_rad_s: Float[Array, ""]
    eigenvalue: Complex[Array, ""]


def _eig_derivative(system_fn, speed, params, z, v, w, d_speed, d_params):
    """``ds`` along ``(d_speed, d_params)`` from the pencil's left/right eigenvectors."""
    def mats(sp, p):
        sys = system_fn(sp, p)
        return sys.A, sys.E, sys.dt

    (a, e, dt), (da, de, ddt) = jax.jvp(mats, (speed, params), (d_speed, d_params))
    num = jnp.vdot(w, (da - z * de) @ v)
    den = jnp.vdot(w, e @ v)
    dz = num / den
    s = jnp.log(z) / dt
    return dz / (z * dt) - s * ddt / dt


def _solve_host(system_fn, speed_guess, s_guess, tol, max_iter, params):
    """Newton on Re s(V) = 0 (host): returns speed, z, v, w of the critical eigenvalue."""
    speed = float(speed_guess)
    s_cur = complex(s_guess) if s_guess is not None else None
    for _ in range(int(max_iter)):
        sys = system_fn(jnp.asarray(speed, jnp.float64), params)
        A, E, dt = np.asarray(sys.A), np.asarray(sys.E), float(sys.dt)
        if s_cur is None:
            eg = eigen(sys)
            cand = np.asarray(eg.s)
            cand = cand[np.abs(cand.imag) > 1e-9]
            # branches whose damping does not move with speed (undamped structural modes: the
            # in-plane modes of a flat wing, average-acceleration Newmark's unresolved modes)
            # sit on the axis at every speed and are no flutter branch
            other = np.asarray(eigen(system_fn(jnp.asarray(speed * (1.0 + 1e-3)), params)).s)
            near = other[np.argmin(np.abs(cand[:, None] - other[None, :]), axis=1)]
            moving = np.abs(near.real - cand.real) > 1e-9 * np.maximum(np.abs(cand), 1.0)
            if not np.any(moving):
                raise ValueError("flutter_speed: no complex eigenvalue whose damping changes "
                                 f"with speed at {speed} m/s; pass s_guess.")
            cand = cand[moving]
            s_cur = complex(cand[np.argmin(np.abs(cand.real))])
            if s_cur.imag < 0:
                s_cur = s_cur.conjugate()
        z0 = np.exp(s_cur * dt)
        z, v, w = left_right_vectors(A, E, z0)
        s_val = np.log(z) / dt
        # strong float64 speed and tangent (as the jvp rule's): one compiled jvp, not two
        ds_dv = complex(_eig_derivative(system_fn, jnp.asarray(speed, jnp.float64), params,
                                        jnp.asarray(z), jnp.asarray(v), jnp.asarray(w),
                                        jnp.ones((), jnp.float64),
                                        jax.tree_util.tree_map(jnp.zeros_like, params)))
        step = -s_val.real / ds_dv.real
        speed += step
        s_cur = s_val + ds_dv * step
        if abs(step) <= tol * max(abs(speed), 1.0):
            break
    sys = system_fn(jnp.asarray(speed, jnp.float64), params)
    z, v, w = left_right_vectors(np.asarray(sys.A), np.asarray(sys.E),
                                 np.exp(s_cur * float(sys.dt)))
    return (np.asarray(speed, np.float64), np.asarray(z, np.complex128),
            np.asarray(np.log(z) / float(sys.dt), np.complex128), np.asarray(v, np.complex128),
            np.asarray(w, np.complex128))


def flutter_speed(system_fn: Callable, params, speed_guess: float, *,
                  s_guess: complex | None = None, tol: float = 1e-12,
                  max_iter: int = 30) -> FlutterPoint:
    """Flutter point of ``system_fn(speed, params)`` near ``speed_guess`` (m/s), for the
    eigenvalue branch nearest ``s_guess`` (1/s; default: the complex eigenvalue closest to the
    imaginary axis at the guess among those whose damping changes with speed), e.g.
    ``1j * flutter_frequency_rad_s`` of :func:`find_crossings` of a sweep.

    Differentiable in ``params`` (a pytree of arrays) with ``jax.jvp``/``jax.grad``/``jacfwd``
    by the implicit function theorem (module docstring); also under ``jit`` (the Newton
    iterations and eigen-solves run on the host through ``jax.pure_callback``).
    """
    n = jax.eval_shape(lambda p: system_fn(jnp.asarray(float(speed_guess)), p).A,
                       params).shape[0]
    shapes = (jax.ShapeDtypeStruct((), jnp.float64), jax.ShapeDtypeStruct((), jnp.complex128),
              jax.ShapeDtypeStruct((), jnp.complex128), jax.ShapeDtypeStruct((n,), jnp.complex128),
              jax.ShapeDtypeStruct((n,), jnp.complex128))

    def host(p):
        return _solve_host(system_fn, speed_guess, s_guess, tol, max_iter, p)

    def solve(p):
        return jax.pure_callback(host, shapes, p, vmap_method="sequential")

    def point(speed, s):
        return FlutterPoint(speed, jnp.abs(jnp.imag(s)), s)

    @jax.custom_jvp
    def fp(p):
        speed, _, s, _, _ = solve(p)
        return point(speed, s)

    @fp.defjvp
    def fp_jvp(primals, tangents):
        (p,), (dp,) = primals, tangents
        speed, z, s, v, w = solve(p)
        zero_p = jax.tree_util.tree_map(jnp.zeros_like, p)
        ds_dv = _eig_derivative(system_fn, speed, p, z, v, w, jnp.ones(()), zero_p)
        ds_dp = _eig_derivative(system_fn, speed, p, z, v, w, jnp.zeros(()), dp)
        d_speed = -jnp.real(ds_dp) / jnp.real(ds_dv)
        ds = ds_dv * d_speed + ds_dp
        out = point(speed, s)
        sign = jnp.sign(jnp.imag(out.eigenvalue))
        return out, FlutterPoint(d_speed, sign * jnp.imag(ds), ds)

    return fp(params)
