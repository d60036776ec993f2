"""Reduced-order gust models by balanced truncation (square-root method, Laub et al. 1987).

The free aircraft has eigenvalues on or outside the unit circle (the heading and altitude
integrators at z = 1, a slow spiral or phugoid): those are kept exactly. An ordered real Schur
form splits ``a`` into its stable part (|z| < 1 - ``margin``, and not within
``nyquist_margin`` of z = -1) and the rest, a Sylvester solve
decouples them, and the stable part is balanced: Gramians from the discrete Lyapunov equations,
``P = A P A^T + B B^T`` and ``Q = A^T Q A + C^T C``, with the inputs (gust inputs, controls,
thrust) and sensors scaled to comparable size first (each input column by the RMS of its
response, each sensor row likewise), then truncated to the Hankel singular values above
``tol`` times the largest, or to ``order`` states. The error bound of balanced truncation
(twice the sum of the discarded Hankel singular values, in the scaled norms) is reported.

Offline numpy/scipy, dense O(n^3): one real Schur form (LAPACK ``gees``), then ``trsyl`` on its
quasi-triangular blocks for the Sylvester decoupling and for the four Gramians (a bilinear map
of the stable block, factored once, turns the discrete Lyapunov equations into continuous ones
on a matrix that is already quasi-triangular); the result is a :class:`LinearGustModel` like the
full one.
"""

from __future__ import annotations

import time

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import scipy.linalg as sl
from jaxtyping import Array, Float

from ._model import LinearGustModel, _replace

__all__ = ["ReducedGustModel", "balanced_truncation"]


class ReducedGustModel(eqx.Module):
    """:func:`balanced_truncation` result: ``model`` (the reduced :class:`LinearGustModel`,
    states ``rom[i]``), ``hankel`` (the stable part's Hankel singular values, scaled),
    ``n_unstable`` (states kept exactly), ``error_bound`` (2 sum of the discarded Hankel
    values, relative to the largest), ``timings`` (the construction's stages and their wall
    times in s: ``schur``, ``sylvester``, ``lyapunov`` (the four Gramians), ``svd`` (factors
    and Hankel values), ``project``)."""

    model: LinearGustModel
    hankel: Float[Array, " n"]
    n_unstable: int = eqx.field(static=True)
    error_bound: float = eqx.field(static=True)
    timings: tuple[tuple[str, float], ...] = eqx.field(static=True, default=())


def _structure(m, t):
    """``m`` cut to the quasi-triangular pattern of the real Schur form ``t`` (zero below the
    first subdiagonal, and on it wherever ``t`` has no 2 x 2 block)."""
    out = np.triu(m)
    i = np.nonzero(np.diag(t, -1))[0]
    out[i + 1, i] = m[i + 1, i]
    return out


def _split(t, k):
    """A split point near ``k`` of the quasi-triangular ``t`` that cuts no 2 x 2 block."""
    return k + 1 if t[k, k - 1] != 0.0 else k


def _sylvester_tri(a, b, c, nb=64):
    """X with ``a X + X b^T = c`` for upper quasi-triangular ``a`` (m, m) and ``b`` (n, n):
    recursive blocked Bartels-Stewart (Jonsson & Kagstrom 2002), the off-diagonal updates
    matrix products and LAPACK's ``trsyl`` on the blocks of at most ``nb``."""
    m, n = c.shape
    if m <= nb and n <= nb:
        x, scale, info = sl.lapack.dtrsyl(a, b, c, tranb="T")
        if info < 0:
            raise RuntimeError(f"balanced_truncation: trsyl argument {-info} is invalid.")
        return x / scale
    if m >= n:  # rows: a = [[a11, a12], [0, a22]]
        i = _split(a, m // 2)
        x2 = _sylvester_tri(a[i:, i:], b, c[i:], nb)
        x1 = _sylvester_tri(a[:i, :i], b, c[:i] - a[:i, i:] @ x2, nb)
        return np.concatenate([x1, x2])
    j = _split(b, n // 2)  # columns: b^T = [[b11^T, 0], [b12^T, b22^T]]
    x2 = _sylvester_tri(a, b[j:, j:], c[:, j:], nb)
    x1 = _sylvester_tri(a, b[:j, :j], c[:, :j] - x2 @ b[:j, j:].T, nb)
    return np.concatenate([x1, x2], 1)


class _SteinSchur:
    """Discrete Lyapunov (Stein) equations ``X = T X T^T + F F^T`` and ``X = T^T X T + G^T G``
    of a stable real Schur form ``T``: the bilinear map ``A = (T + I)^-1 (T - I)`` (once, one
    LU) turns them into continuous ones, ``A X + X A^T = -2 W F F^T W^T`` with
    ``W = (T + I)^-1``, solved on ``A``'s quasi-triangular form (:func:`_sylvester_tri`)
    without a new Schur decomposition (scipy's ``solve_discrete_lyapunov`` computes one per
    call). The observability equation is the controllability one of the flipped transpose
    ``J A^T J`` (J the exchange matrix), quasi-upper-triangular too."""

    def __init__(self, t):
        n = t.shape[0]
        if n and np.min(np.abs(_schur_eigs(t) + 1.0)) < 1e-6:
            raise ValueError("balanced_truncation: an eigenvalue at z = -1 (the bilinear map "
                             "of the Lyapunov solver is singular there).")
        self.lu = sl.lu_factor(t + np.eye(n))
        self.a = _structure(sl.lu_solve(self.lu, t - np.eye(n)), t)
        self.a_flip = np.ascontiguousarray(self.a.T[::-1, ::-1])

    def controllability(self, f):
        """X = T X T^T + f f^T."""
        wf = sl.lu_solve(self.lu, f)
        x = _sylvester_tri(self.a, self.a, -2.0 * wf @ wf.T)
        return 0.5 * (x + x.T)

    def observability(self, g):
        """X = T^T X T + g^T g."""
        wg = sl.lu_solve(self.lu, g.T, trans=1)[::-1]
        x = _sylvester_tri(self.a_flip, self.a_flip, -2.0 * wg @ wg.T)[::-1, ::-1]
        return 0.5 * (x + x.T)


def _schur_eigs(t):
    """Eigenvalues of a real Schur form from its 1 x 1 and 2 x 2 diagonal blocks."""
    d = np.diag(t).astype(complex)
    for i in np.nonzero(np.diag(t, -1))[0]:
        d[i:i + 2] = np.linalg.eigvals(t[i:i + 2, i:i + 2])
    return d


def _psd_factor(m):
    """A factor L with L L^T = m for a symmetric positive semidefinite ``m`` (eigenvalues
    below zero from round-off clipped; the small ones are kept: a direction of a small
    eigenvalue of one Gramian can carry a large Hankel value with the other)."""
    w, v = np.linalg.eigh(0.5 * (m + m.T))
    return v * np.sqrt(np.clip(w, 0.0, None))[None]


def balanced_truncation(g: LinearGustModel, *, order: int | None = None, tol: float = 1e-7,
                        margin: float = 1e-6, nyquist_margin: float = 1e-2,
                        drop_nyquist: bool = False, sensors=None) -> ReducedGustModel:
    """A reduced :class:`LinearGustModel` of ``g`` (module docstring).

    ``order``: states of the balanced stable part (default: the Hankel singular values above
    ``tol`` x the largest); ``margin``: eigenvalues with ``|z| >= 1 - margin`` are kept
    exactly, and so are those with ``|z + 1| < nyquist_margin`` (near-Nyquist modes, e.g. the
    under-resolved structural modes of the average-acceleration Newmark step, about
    ``|z| = 1`` near ``z = -1``: the bilinear map of the Lyapunov solver is singular at
    ``z = -1``); ``drop_nyquist``: leave those near-Nyquist modes out instead (a modal
    truncation after the Sylvester decoupling: right where the gust and the sensors barely
    see them, which the model's own response has to show); ``sensors``: balance on these
    sensors only (default all but the element loads: the reduced model keeps every sensor's
    row, but the element loads do not steer it).
    """
    a = np.asarray(g.a)
    b = np.concatenate([np.asarray(g.b_gust), np.asarray(g.b_u)], 1)
    c_all = np.asarray(g.c)
    if sensors is None:
        keep = [i for i, s in enumerate(g.sensors) if not s.startswith("internal_loads_b")]
    else:
        keep = list(g.sensor_index(sensors))
    c = c_all[keep]
    n = a.shape[0]
    clock = [("start", time.perf_counter())]

    def lap(name):
        clock.append((name, time.perf_counter()))

    if not 0.0 <= nyquist_margin < 1.0:
        raise ValueError(f"balanced_truncation: nyquist_margin must be in [0, 1), got "
                         f"{nyquist_margin}.")

    def stable(re, im):
        return (np.hypot(re, im) < 1.0 - margin) & (np.hypot(re + 1.0, im) >= nyquist_margin)

    t, z, n_s = sl.schur(a, output="real", sort=stable)
    t11, t12, t22 = t[:n_s, :n_s], t[:n_s, n_s:], t[n_s:, n_s:]
    # decouple: [I X; 0 I]^-1 T [I X; 0 I] = diag(T11, T22) with T11 X - X T22 = -T12
    if n - n_s:  # both blocks are quasi-triangular already: trsyl, no new Schur forms
        x, scale, _ = sl.lapack.dtrsyl(t11, t22, -t12, isgn=-1)
        x = x / scale
    else:
        x = np.zeros((n_s, 0))
    lap("schur")
    tr = z @ np.block([[np.eye(n_s), x], [np.zeros((n - n_s, n_s)), np.eye(n - n_s)]])
    tl = np.block([[np.eye(n_s), -x], [np.zeros((n - n_s, n_s)), np.eye(n - n_s)]]) @ z.T
    bs, bu = (tl @ b)[:n_s], (tl @ b)[n_s:]
    cs_all, cu_all = (c_all @ tr)[:, :n_s], (c_all @ tr)[:, n_s:]
    cs = (c @ tr)[:, :n_s]
    if drop_nyquist and n - n_s:  # order the exact part, near-Nyquist last, and decouple it
        t2, z2, n_a = sl.schur(t22, output="real",
                               sort=lambda re, im: np.hypot(re + 1.0, im) >= nyquist_margin)
        y2 = np.zeros((n_a, n - n_s - n_a))
        if n_a < n - n_s:
            y2, scale, _ = sl.lapack.dtrsyl(t2[:n_a, :n_a], t2[n_a:, n_a:], -t2[:n_a, n_a:],
                                            isgn=-1)
            y2 = y2 / scale
        left = z2[:, :n_a].T - y2 @ z2[:, n_a:].T
        t22, bu, cu_all = t2[:n_a, :n_a], left @ bu, cu_all @ z2[:, :n_a]
    n_x = t22.shape[0]
    lap("sylvester")
    # scale inputs and outputs by the RMS of their impulse responses (units out of the norm)
    stein = _SteinSchur(t11)
    p0 = stein.controllability(bs)
    q0 = stein.observability(cs)
    in_rms = np.sqrt(np.maximum(np.einsum("ij,ik,kj->j", bs, q0, bs), 1e-300))
    out_rms = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", cs, p0, cs), 1e-300))
    bw, cw = bs / in_rms[None], cs / out_rms[:, None]
    p = stein.controllability(bw)
    q = stein.observability(cw)
    lap("lyapunov")
    lp, lq = _psd_factor(p), _psd_factor(q)
    u, hsv, vt = np.linalg.svd(lq.T @ lp)
    lap("svd")
    r = int(np.sum(hsv > tol * hsv[0])) if order is None else int(order)
    if not 1 <= r <= n_s:
        raise ValueError(f"balanced_truncation: order must be in [1, {n_s}] (the stable "
                         f"states), got {r}.")
    s_half = 1.0 / np.sqrt(hsv[:r])
    tr_r = lp @ vt[:r].T * s_half[None]   # (n_s, r)
    tl_r = (lq @ u[:, :r] * s_half[None]).T  # (r, n_s)
    ar = np.block([[tl_r @ t11 @ tr_r, np.zeros((r, n_x))], [np.zeros((n_x, r)), t22]])
    br = np.concatenate([tl_r @ bs, bu])
    cr = np.concatenate([cs_all @ tr_r, cu_all], 1)
    k3 = g.b_gust.shape[1]
    names = tuple(f"rom[{i}]" for i in range(r + n_x))
    reduced = _replace(g, states=names, a=jnp.asarray(ar), b_gust=jnp.asarray(br[:, :k3]),
                       b_u=jnp.asarray(br[:, k3:]), c=jnp.asarray(cr))
    bound = float(2.0 * hsv[r:].sum() / hsv[0])
    lap("project")
    times = tuple((name, t1 - t0) for (_, t0), (name, t1) in zip(clock[:-1], clock[1:],
                                                                 strict=True))
    return ReducedGustModel(reduced, jnp.asarray(hsv), n_x, bound, times)
