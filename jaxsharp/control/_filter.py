"""A small discrete linear filter for sensor signals: one second-order section per channel
(notch, lead-lag, low-pass), from a continuous prototype by the bilinear (Tustin) transform with
frequency prewarping.

Channel ``j``'s prototype ``H_j(s) = (n0 s^2 + n1 s + n2) / (d0 s^2 + d1 s + d2)`` (``num``,
``den`` rows ``(n0, n1, n2)``, ``(d0, d1, d2)``) becomes, at the time step ``dt``,

    s = k (1 - q) / (1 + q),   q = z^-1,   k = w_p / tan(w_p dt / 2)   (k = 2 / dt for w_p = 0),

so that the discrete filter's frequency response at ``z = exp(i w dt)`` is the prototype's at
``s = i k tan(w dt / 2)``: exact at the prewarp frequency ``w_p`` (rad/s), e.g. a notch's
centre. The section runs in the transposed direct form II, states ``x = (s1, s2)``:

    y_k = b0 u_k + s1,   s1 <- b1 u_k - a1 y_k + s2,   s2 <- b2 u_k - a2 y_k

(``a0 = 1``), i.e. the discrete LTI ``x+ = A x + B u, y = C x + D u`` with ``A = [[-a1, 1],
[-a2, 0]]``, ``B = (b1 - a1 b0, b2 - a2 b0)``, ``C = (1, 0)``, ``D = b0``:
:meth:`SensorFilter.matrices` gives these, block-diagonal over the channels, and
:meth:`SensorFilter.step` uses the same matrices. Every coefficient is an array leaf (the
discretisation is traced: a new notch frequency does not recompile, and it can be
differentiated).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Complex, Float

__all__ = ["SensorFilter"]


def _f64(x):
    return jnp.asarray(x, jnp.float64)


def _rows(x, n):
    """(n, 3) from a (3,) row or an (n, 3) array."""
    x = _f64(x)
    return jnp.broadcast_to(x, (n, 3)) if x.ndim == 1 else x


class SensorFilter(eqx.Module):
    """One second-order section per channel (module docstring), ``n`` channels.

    Array leaves: ``num`` (n, 3) and ``den`` (n, 3) the prototype's numerator and denominator
    coefficients in powers of ``s`` (highest first; ``d0 = 0`` and ``n0 = 0`` give a first-order
    section); ``prewarp_rad_s`` (n,) the frequency where the discrete response equals the
    prototype's (0: plain Tustin, ``k = 2 / dt``). The filter is a map of the measurement
    vector to itself, channel by channel; constructors :meth:`notch`, :meth:`lead_lag`,
    :meth:`low_pass`, :meth:`section`, :meth:`identity`.

    Pure functions: ``init(u0, dt) -> state`` (n, 2), ``step(u, state, dt) -> (y, state)``.
    """

    num: Float[Array, "n 3"]
    den: Float[Array, "n 3"]
    prewarp_rad_s: Float[Array, " n"]

    def __init__(self, num, den, prewarp_rad_s=0.0):
        num, den = _f64(num), _f64(den)
        n = next((x.shape[0] for x in (num, den) if x.ndim == 2), 1)
        self.num, self.den = _rows(num, n), _rows(den, n)
        w = _f64(prewarp_rad_s)
        self.prewarp_rad_s = jnp.full((n,), w) if w.ndim == 0 else w

    def __check_init__(self):
        n = self.num.shape[0] if self.num.ndim == 2 else -1
        for name in ("num", "den"):
            if getattr(self, name).shape != (n, 3):
                raise ValueError(f"SensorFilter.{name} must have shape (n_channels, 3) (or be "
                                 f"one row of 3), got {getattr(self, name).shape}.")
        if self.prewarp_rad_s.shape != (n,):
            raise ValueError(f"SensorFilter.prewarp_rad_s must have shape ({n},) rad/s (or be "
                             f"a scalar), got {self.prewarp_rad_s.shape}.")
        try:
            den, w = np.asarray(self.den), np.asarray(self.prewarp_rad_s)
        except Exception:  # noqa: BLE001  (tracers: checked on concrete values only)
            return
        if not (np.all(np.isfinite(np.asarray(self.num))) and np.all(np.isfinite(den))):
            raise ValueError("SensorFilter: num and den must be finite.")
        if np.any(den[:, 2] == 0):
            raise ValueError(f"SensorFilter.den[:, 2] (the constant term) must be nonzero (a "
                             f"filter with finite DC gain), got {den[:, 2].tolist()}.")
        if not np.all(np.isfinite(w) & (w >= 0)):
            raise ValueError(f"SensorFilter.prewarp_rad_s must be finite and >= 0, got "
                             f"{w.tolist()}.")

    # -------------------------------------------------------------------------- constructors

    @classmethod
    def notch(cls, freq_hz, zeta_zero, zeta_pole, n: int = 1) -> SensorFilter:
        """``(s^2 + 2 zeta_zero w s + w^2) / (s^2 + 2 zeta_pole w s + w^2)``, ``w = 2 pi
        freq_hz``, prewarped at ``w``: unit gain far from ``w``, ``zeta_zero / zeta_pole`` at it
        (the depth), width ~ ``2 zeta_pole w``. Scalars or (n,) arrays."""
        w = 2.0 * jnp.pi * jnp.broadcast_to(_f64(freq_hz), (n,))
        zz, zp = (jnp.broadcast_to(_f64(z), (n,)) for z in (zeta_zero, zeta_pole))
        one = jnp.ones(n)
        return cls(jnp.stack([one, 2 * zz * w, w * w], 1),
                   jnp.stack([one, 2 * zp * w, w * w], 1), w)

    @classmethod
    def lead_lag(cls, zero_hz, pole_hz, n: int = 1) -> SensorFilter:
        """``(s / w_z + 1) / (s / w_p + 1)`` (unit DC gain; a lead for ``w_z < w_p``, a lag
        otherwise), prewarped at ``sqrt(w_z w_p)``, the frequency of the largest phase."""
        wz = 2.0 * jnp.pi * jnp.broadcast_to(_f64(zero_hz), (n,))
        wp = 2.0 * jnp.pi * jnp.broadcast_to(_f64(pole_hz), (n,))
        zero, one = jnp.zeros(n), jnp.ones(n)
        return cls(jnp.stack([zero, 1.0 / wz, one], 1), jnp.stack([zero, 1.0 / wp, one], 1),
                   jnp.sqrt(wz * wp))

    @classmethod
    def low_pass(cls, freq_hz, zeta=0.5 ** 0.5, n: int = 1) -> SensorFilter:
        """``w^2 / (s^2 + 2 zeta w s + w^2)`` (default Butterworth), prewarped at ``w``."""
        w = 2.0 * jnp.pi * jnp.broadcast_to(_f64(freq_hz), (n,))
        z = jnp.broadcast_to(_f64(zeta), (n,))
        zero, one = jnp.zeros(n), jnp.ones(n)
        return cls(jnp.stack([zero, zero, w * w], 1), jnp.stack([one, 2 * z * w, w * w], 1), w)

    @classmethod
    def section(cls, zero_hz, zero_damping, pole_hz, pole_damping, *, dc_gain=1.0,
                prewarp_rad_s=0.0, n: int = 1) -> SensorFilter:
        """The second-order section with zero and pole pairs and DC gain ``g``,
        ``g (s^2 / w_z^2 + 2 zeta_z s / w_z + 1) / (s^2 / w_p^2 + 2 zeta_p s / w_p + 1)``,
        ``w = 2 pi freq_hz``, ``g`` the ``dc_gain``: a notch (``w_z = w_p``, ``zeta_z <
        zeta_p``), a lead (``w_z < w_p``), a lag, or the identity (equal pairs). Plain Tustin
        by default (``prewarp_rad_s`` 0). Scalars or (n,) arrays; traceable
        (:meth:`section_parameters` inverts it)."""
        b = lambda x: jnp.broadcast_to(_f64(x), (n,))  # noqa: E731
        wz, wp = 2.0 * jnp.pi * b(zero_hz), 2.0 * jnp.pi * b(pole_hz)
        zz, zp, gain = b(zero_damping), b(pole_damping), b(dc_gain)
        one = jnp.ones(n)
        return cls(gain[:, None] * jnp.stack([1.0 / (wz * wz), 2.0 * zz / wz, one], 1),
                   jnp.stack([1.0 / (wp * wp), 2.0 * zp / wp, one], 1), b(prewarp_rad_s))

    def section_parameters(self) -> dict[str, Float[Array, " n"]]:
        """The :meth:`section` parameters of this filter, (n,) each: ``zero_hz``,
        ``zero_damping``, ``pole_hz``, ``pole_damping``, ``dc_gain``, ``prewarp_rad_s``.
        Defined for a section with both polynomials of second order, positive coefficients
        (``n0, n1, n2, d0, d1, d2 > 0`` after the sign of ``d2``): a ``ValueError``
        otherwise (checked on concrete coefficients)."""
        num, den = self.num, self.den
        try:
            cn, cd = np.asarray(num), np.asarray(den)
        except Exception:  # noqa: BLE001  (tracers: not checked)
            cn = cd = None
        if cn is not None:
            sn, sd = cn * np.sign(cn[:, 2:]), cd * np.sign(cd[:, 2:])
            if not (np.all(sn > 0) and np.all(sd > 0)):
                raise ValueError(
                    "SensorFilter.section_parameters: every channel must be a second-order "
                    "section with coefficients of one sign in its numerator and in its "
                    "denominator (complex or real zero and pole pairs in the left half-plane; "
                    f"e.g. SensorFilter.section), got num {cn.tolist()}, den {cd.tolist()}.")
        num, den = num / num[:, 2:], den / den[:, 2:]  # (1/w^2, 2 zeta / w, 1)
        wz, wp = 1.0 / jnp.sqrt(num[:, 0]), 1.0 / jnp.sqrt(den[:, 0])
        two_pi = 2.0 * jnp.pi
        return {"zero_hz": wz / two_pi, "zero_damping": 0.5 * num[:, 1] * wz,
                "pole_hz": wp / two_pi, "pole_damping": 0.5 * den[:, 1] * wp,
                "dc_gain": self.dc_gain(), "prewarp_rad_s": self.prewarp_rad_s}

    @classmethod
    def identity(cls, n: int = 1) -> SensorFilter:
        """``H = 1`` on ``n`` channels."""
        zero, one = jnp.zeros(n), jnp.ones(n)
        row = jnp.stack([zero, zero, one], 1)
        return cls(row, row, zero)

    # -------------------------------------------------------------------------- discrete form

    @property
    def n_channels(self) -> int:
        return self.num.shape[0]

    def coefficients(self, dt) -> tuple[Float[Array, "n 3"], Float[Array, "n 3"]]:
        """The discrete section ``(b, a)`` (n, 3) each, ``a[:, 0] = 1``, in powers of
        ``z^-1``, at the time step ``dt`` (s)."""
        dt = _f64(dt)
        w = self.prewarp_rad_s
        warped = w > 0
        w_safe = jnp.where(warped, w, 1.0)  # NaN-free derivatives at w = 0
        k = jnp.where(warped, w_safe / jnp.tan(0.5 * w_safe * dt), 2.0 / dt)

        def bilinear(p):
            p0, p1, p2 = p[:, 0] * k * k, p[:, 1] * k, p[:, 2]
            return jnp.stack([p0 + p1 + p2, 2.0 * (p2 - p0), p0 - p1 + p2], 1)

        b, a = bilinear(self.num), bilinear(self.den)
        return b / a[:, :1], a / a[:, :1]

    def matrices(self, dt):
        """``(A (2n, 2n), B (2n, n), C (n, 2n), D (n, n))`` of the filter as a discrete LTI
        (module docstring), states ``(s1, s2)`` of channel 0, then channel 1, ..."""
        b, a = self.coefficients(dt)
        n = self.n_channels
        eye = jnp.eye(n)
        blocks = jnp.stack([jnp.stack([-a[:, 1], jnp.ones(n)], 1),
                            jnp.stack([-a[:, 2], jnp.zeros(n)], 1)], 1)  # (n, 2, 2)
        A = jnp.einsum("ij,iab->iajb", eye, blocks).reshape(2 * n, 2 * n)
        Bj = jnp.stack([b[:, 1] - a[:, 1] * b[:, 0], b[:, 2] - a[:, 2] * b[:, 0]], 1)
        B = jnp.einsum("ij,ia->iaj", eye, Bj).reshape(2 * n, n)
        C = jnp.einsum("ij,a->ija", eye, jnp.array([1.0, 0.0])).reshape(n, 2 * n)
        return A, B, C, jnp.diag(b[:, 0])

    def dc_gain(self) -> Float[Array, " n"]:
        """``H_j(0) = n2 / d2`` (also the discrete filter's gain at z = 1)."""
        return self.num[:, 2] / self.den[:, 2]

    def init(self, u0: Float[Array, " n"], dt) -> Float[Array, "n 2"]:
        """The steady state for the constant input ``u0`` (n,) at the time step ``dt`` (s): the
        output is ``dc_gain() * u0`` from the first step on (no start-up transient)."""
        u0 = _f64(u0)
        b, a = self.coefficients(dt)
        y0 = self.dc_gain() * u0
        s2 = b[:, 2] * u0 - a[:, 2] * y0
        s1 = b[:, 1] * u0 - a[:, 1] * y0 + s2
        return jnp.stack([s1, s2], 1)

    def step(self, u: Float[Array, " n"], state: Float[Array, "n 2"], dt
             ) -> tuple[Float[Array, " n"], Float[Array, "n 2"]]:
        """One sample: the filtered ``y_k`` (n,) of the input ``u_k`` (n,), and the next state
        (:meth:`matrices`' arithmetic)."""
        A, B, C, D = self.matrices(dt)
        x = state.reshape(-1)
        u = _f64(u)
        return C @ x + D @ u, (A @ x + B @ u).reshape(-1, 2)

    def frequency_response(self, freq_hz, dt) -> Complex[Array, "f n"]:
        """The discrete filter's response ``H_d(exp(i w dt))`` (F, n) at the frequencies
        ``freq_hz`` (F,), from its coefficients."""
        b, a = self.coefficients(dt)
        q = jnp.exp(-1j * 2.0 * jnp.pi * jnp.atleast_1d(_f64(freq_hz)) * _f64(dt))[:, None, None]
        powers = q ** jnp.arange(3)[None, None, :]
        return jnp.sum(b[None] * powers, -1) / jnp.sum(a[None] * powers, -1)
