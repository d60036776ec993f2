"""Flutter and divergence of a clamped wing from a speed sweep, with every crossing verified.

:func:`wing_flutter` linearizes the coupled UVLM + beam step of a clamped wing about its
undeformed state at zero incidence, or about its static aeroelastic equilibrium at an incidence
``alpha`` (frozen wake, ``U dt`` = one chordwise panel), at every speed of a sweep, tracks
every eigenvalue branch over speed and finds the crossings of ``Re s = 0``.

A crossing is reported as flutter only if the discrete-time model resolves it. A mode that the
time step resolves has a continuous-time frequency ``Im s``, ``s = log(z) / dt``, that does not
depend on ``dt``; one near the Nyquist frequency does (the average-acceleration Newmark scheme
maps a frequency ``omega`` to ``(2 / dt) atan(omega dt / 2)``, an error of ``(omega dt)^2 / 12``,
and the UVLM's wake rows sample the shed vorticity once per step). So each candidate crossing is
checked by convergence: the wing is linearized again at ``dt / 2`` (by default with the same
wake rows, i.e. half the wake length: the same compiled program; ``check_wake_length=True``
doubles the rows instead) at the two speeds that bracket the crossing, and the branch's frequency
there must move by less than ``resolution_tol`` (relative). Crossings that fail are listed in
``left_out`` with the measured change; the first one that passes is the flutter point, refined
by secant iterations on ``Re s(V)``. No fixed fraction of the Nyquist frequency is used. The
damping converges more slowly in ``dt`` than the frequency (the UVLM's loads are second order
in the panel size, the wake's shed rows first order in ``dt`` at the trailing edge), so the
crossing at the finer ``dt`` is reported too: the time-step convergence of the flutter speed.

With ``alpha`` set, the wing is linearized at each speed about its own static aeroelastic
equilibrium at that incidence (:func:`jaxsharp.coupled.static_continuation`: the steady VLM
with horseshoe wakes on the deformed lattice and the geometrically exact beam, with the model's
gravity), i.e. the flutter of the deformed wing. Each speed's equilibrium starts from the one
at the nearest lower speed already solved (load factor ``(U_prev / U)^2``; the first from the
undeformed wing). The equilibrium has no time step and no wake length in it (steady loads), so
the ``dt`` check linearizes about the very equilibria of the sweep at the two bracketing speeds
(not solved again); each secant iteration solves one at its new speed. A speed without an
equilibrium (the continuation does not reach the full load, e.g. beyond static divergence)
raises a ``RuntimeError`` naming the speed.

The fluttering branch is described by its structural content: the structural part of its
eigenvector projected on the wing's natural modes in vacuo (unit modal mass, so the shares are
kinetic-energy fractions), summed per mode and per kind (``flap`` = bending out of plane,
``torsion``, ``edge`` = in-plane bending, ``axial``, ``shear``; see
:data:`jaxsharp.beam.MODE_KINDS`).
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ..coupled import panel_length
from ._coupled import _free_nodes, linearize_clamped_wing
from ._eigen import eigen, left_right_vectors
from ._flutter import _match, crossings

__all__ = ["WingFlutter", "wing_flutter"]


@dataclasses.dataclass(frozen=True)
class WingFlutter:
    """Result of :func:`wing_flutter` (host values).

    - ``flutter_speed_m_s``, ``flutter_frequency_rad_s``: the first resolved flutter crossing
      (None if none in the sweep); ``flutter_eigenvalue`` (1/s) there.
    - ``flutter_content``: ``{"modes": {label: share}, "kinds": {kind: share}, "other": share}``
      of the fluttering branch at the flutter point (kinetic-energy shares of the structural
      part of its eigenvector on the natural modes in vacuo; ``other`` = beyond those modes).
    - ``flutter_branch``: a short name from the content, e.g. ``"torsion 1 / flap 1"``.
    - ``flutter_frequency_change``: relative change of the fluttering branch's frequency when
      ``dt`` is multiplied by ``check_dt_factor``; ``flutter_speed_fine_dt_m_s``: its crossing
      at that finer ``dt`` (interpolated between the two sweep speeds that bracket the
      crossing; None if it left that bracket), a measure of the time-step convergence of the
      flutter speed.
    - ``divergence_speed_m_s``: first real-branch crossing (None if none).
    - ``left_out``: crossings not reported, each ``{"speed_m_s", "frequency_rad_s",
      "relative_change", "reason"}``.
    - ``speeds_m_s`` (k,), ``eigenvalues`` (k, m): the tracked sweep (NaN where a branch has no
      eigenvalue); ``dt_s`` (k,) the time step at each speed; ``check_dt_factor``,
      ``resolution_tol``: the convergence check.
    - ``alpha_rad``: the incidence of the deformed wing (None: undeformed, zero incidence);
      ``equilibria`` (k, n_nodes, 6): its static equilibrium at each sweep speed (None when
      undeformed); ``flutter_equilibrium`` (n_nodes, 6): the one at the flutter speed.
    """

    flutter_speed_m_s: float | None
    flutter_frequency_rad_s: float | None
    flutter_eigenvalue: complex | None
    flutter_content: dict | None
    flutter_branch: str | None
    flutter_frequency_change: float | None
    flutter_speed_fine_dt_m_s: float | None
    divergence_speed_m_s: float | None
    left_out: tuple
    speeds_m_s: np.ndarray
    eigenvalues: np.ndarray
    dt_s: np.ndarray
    n_states: int
    m_wake: int
    resolution_tol: float
    check_dt_factor: float
    alpha_rad: float | None = None
    equilibria: np.ndarray | None = None
    flutter_equilibrium: np.ndarray | None = None


def _linearize(model, speed, panel_chord, settings, q0):
    return linearize_clamped_wing(model, speed, settings, q=q0, panel_chord=panel_chord)


# one jitted entry for every _Linearizer (floats, the model's arrays and q0 traced): a second
# flutter analysis of a model of the same shape neither traces nor compiles again
_linearize_jit = eqx.filter_jit(_linearize)


def _linearize_deformed(model, speed, panel_chord, settings, q, alpha):
    return linearize_clamped_wing(model, speed, settings, alpha=alpha, q=q,
                                  panel_chord=panel_chord)


# the deformed wing's twin (its equilibrium and incidence traced too): a separate program, so
# the undeformed analysis is the same program as before
_linearize_deformed_jit = eqx.filter_jit(_linearize_deformed)


class _Equilibria:
    """Static aeroelastic equilibria of the clamped wing at incidence ``alpha`` by speed
    (cached), by :func:`~jaxsharp.coupled.static_continuation` (the model's gravity, as in the
    coupled step): a new speed starts from the equilibrium at the nearest lower speed solved so
    far (load factor ``(U_prev / U)^2``), or from the undeformed wing."""

    def __init__(self, model, alpha, options):
        self.model, self.alpha, self.options = model, float(alpha), dict(options)
        self._q = {}

    def __call__(self, speed):
        from ..coupled import static_continuation

        speed = float(speed)
        if speed in self._q:
            return self._q[speed]
        lower = [v for v in self._q if v < speed]
        f64 = lambda v: jnp.asarray(v, jnp.float64)  # noqa: E731
        start = {}
        if lower:
            v = max(lower)
            start = dict(q0=self._q[v], lam0=f64((v / speed) ** 2))
        sol = static_continuation(self.model, f64(speed), f64(self.alpha), throw=False,
                                  **start, **self.options)
        q = np.asarray(sol.q)
        if not bool(sol.converged) or not np.all(np.isfinite(q)):
            raise RuntimeError(
                f"wing_flutter: no static aeroelastic equilibrium at U = {speed:g} m/s, alpha = "
                f"{np.degrees(self.alpha):g} deg: static_continuation reached the load factor "
                f"{float(sol.load_factor):.4g} (residual max-norm at the full load "
                f"{float(sol.residual_norm):.3e}) after {int(sol.n_increments)} increments "
                f"({int(sol.n_rejected)} rejected). Beyond static divergence there is none: end "
                "the sweep below it, or loosen the continuation (continuation=dict(...)).")
        self._q[speed] = jnp.asarray(q)
        return self._q[speed]


class _Linearizer:
    """The jitted linearization of one wing (floats traced: every speed of a sweep and every
    time-step refinement runs the same program)."""

    def __init__(self, model, m_wake, panel_chord, equilibria=None):
        from ..beam import reference_state
        from ..coupled import CoupledSettings
        from ..uvlm import FrozenWake

        settings = CoupledSettings(free_flying=False, m_wake=m_wake, wake=FrozenWake())
        self.model = model
        self.panel_chord = jnp.asarray(panel_chord, jnp.float64)
        if equilibria is None:
            q0 = reference_state(model.beam)
            self._fn = lambda m, u, pc: _linearize_jit(m, u, pc, settings, q0)
        else:
            alpha = jnp.asarray(equilibria.alpha, jnp.float64)
            self._fn = lambda m, u, pc: _linearize_deformed_jit(
                m, u, pc, settings, equilibria(u), alpha)
        self._cache = {}

    def refined(self, panel_chord):
        """The same compiled program at another ``U dt`` (the wake keeps its rows; the same
        equilibria)."""
        other = object.__new__(_Linearizer)
        other.model, other._fn, other._cache = self.model, self._fn, {}
        other.panel_chord = jnp.asarray(panel_chord, jnp.float64)
        return other

    def system(self, speed):
        """The linear model at ``speed`` (cached: the checks revisit the sweep's speeds)."""
        key = ("system", float(speed))
        if key not in self._cache:
            self._cache[key] = self._fn(self.model, jnp.asarray(float(speed)), self.panel_chord)
        return self._cache[key]

    def __call__(self, speed):
        """``(s, dt, n_states)``: all eigenvalues (1/s) at ``speed`` (cached)."""
        key = float(speed)
        if key not in self._cache:
            ss = self.system(key)
            self._cache[key] = (np.asarray(eigen(ss, vectors=False).s), float(ss.dt),
                                int(ss.n_states))
        return self._cache[key]


def _structural_content(model, ss, vector, n_modes):
    """Kinetic-energy shares of the structural part ``q`` of an eigenvector on the natural
    modes in vacuo of the undeformed wing (``eta = Phi^T M q``, unit modal mass; on a deformed
    wing the perturbation about its equilibrium, on the undeformed wing's modes)."""
    from ..beam import mass_matrix, natural_modes, reference_state

    q0 = reference_state(model.beam)
    modes = natural_modes(model.beam, q0, n_modes=n_modes)
    free = _free_nodes(model)
    n_free = len(free)
    q = np.zeros((model.beam.n_nodes, 6), complex)
    q[free] = np.asarray(vector)[_q_index(ss)].reshape(n_free, 6)
    m = np.asarray(mass_matrix(model.beam, q0))
    x = q.reshape(-1)
    phi = np.asarray(modes.shapes).reshape(n_modes, -1)
    eta = phi @ (m @ x)
    total = float(np.real(np.vdot(x, m @ x)))
    shares = np.abs(eta) ** 2 / max(total, 1e-300)
    labels = list(modes.labels) if modes.labels is not None else [f"mode {i + 1}"
                                                                  for i in range(n_modes)]
    by_mode = {lab: float(sh) for lab, sh in zip(labels, shares, strict=True)}
    kinds: dict[str, float] = {}
    for lab, sh in by_mode.items():
        kind = lab.split(" ")[0]
        kinds[kind] = kinds.get(kind, 0.0) + sh
    top = sorted(by_mode.items(), key=lambda kv: -kv[1])
    name = " / ".join(lab for lab, sh in top[:2] if sh >= 0.1) or top[0][0]
    return ({"modes": dict(top), "kinds": kinds, "other": max(0.0, 1.0 - float(shares.sum()))},
            name)


def _q_index(ss):
    """Indices of the nodal displacements and rotations ``q[node,dof]`` in the state."""
    return np.array([i for i, n in enumerate(ss.states.names) if n.startswith("q[")], int)


def _structural_part(vec, idx):
    v = np.asarray(vec)[idx]
    return v / max(np.linalg.norm(v), 1e-300)


def _same_mode(base, fine, speed, s, n_near=8, mac_min=0.8):
    """The eigenvalue of the finer-``dt`` model with the same structural mode shape as ``s``
    of the base model (largest modal assurance criterion ``|v_b^H v_f|`` of the unit structural
    parts among the ``n_near`` eigenvalues nearest ``s``; shapes whose best MAC is below
    ``mac_min`` have no counterpart) and the relative change of its frequency (inf when none)."""
    ss_b = base.system(speed)
    _, v_b, _ = left_right_vectors(np.asarray(ss_b.A), np.asarray(ss_b.E),
                                   np.exp(s * float(ss_b.dt)))
    v_b = _structural_part(v_b, _q_index(ss_b))
    ss_f = fine.system(speed)
    e_f = eigen(ss_f, n_modes=min(n_near, ss_f.n_states - 2), target=s)
    idx_f = _q_index(ss_f)
    mac = [abs(np.vdot(v_b, _structural_part(np.asarray(e_f.vectors)[:, m], idx_f)))
           for m in range(len(e_f.s))]
    best = int(np.argmax(mac))
    s_f = complex(e_f.s[best])
    if mac[best] < mac_min:
        return s_f, float("inf")
    return s_f, abs(s_f.imag - s.imag) / abs(s.imag)


def _nearest(s_all, s):
    j = int(np.argmin(np.abs(s_all - s)))
    return j, complex(s_all[j])


def wing_flutter(model, speeds, *, wake_chords: float = 12.0, resolution_tol: float = 0.05,
                 check_dt_factor: float = 0.5, n_content_modes: int = 10,
                 re_tol: float = 1e-6, im_tol: float = 1e-6, refine: bool = True,
                 max_checks: int = 12, check_wake_length: bool = False,
                 neutral_tol: float = 1e-3, alpha: float | None = None,
                 continuation: dict | None = None,
                 log=None) -> WingFlutter:
    """Flutter and divergence of the clamped ``model`` over ``speeds`` (m/s, ascending).

    - ``wake_chords``: frozen wake length in root chords (closed by a semi-infinite row);
      ``U dt`` = one chordwise panel of the root chord.
    - ``resolution_tol``: a crossing counts only if the branch's continuous-time eigenvalue
      changes by less than ``resolution_tol |s|`` when ``dt`` is multiplied by
      ``check_dt_factor`` (module docstring); ``max_checks`` candidate crossings are checked at
      most, lowest speed first. The check keeps the number of wake rows (the wake, closed by its
      semi-infinite row, is shortened by the same factor: the compiled linearization is reused);
      ``check_wake_length=True`` keeps the wake length instead (more rows: a second compile).
    - ``re_tol`` (1/s): a branch must move by more than this across the axis (neutral states
      are no crossing); ``im_tol`` (rad/s): below it a branch is real (divergence).
    - ``neutral_tol``: a crossing whose damping moves by less than ``neutral_tol |s|`` between
      the two sweep speeds is a neutral mode on the axis to round-off (measured on the Goland
      wing: 1e-9 to 1e-5 for the undamped in-plane, axial and shear modes, 5e-2 for its
      flutter), left out without the time-step check.
    - ``refine``: secant iterations on ``Re s(V) = 0`` of the flutter branch.
    - ``alpha`` (rad): flutter of the wing deformed by its static aeroelastic equilibrium at
      this incidence, solved at every speed of the sweep and of the secant iterations by
      :func:`~jaxsharp.coupled.static_continuation` (``continuation``: its keyword options,
      e.g. ``max_attempts``) and reused by the ``dt`` check (module docstring); a speed
      without an equilibrium raises a ``RuntimeError``. Default None: the undeformed wing at
      zero incidence (no static solve).
    - ``log``: optional ``callable(str)`` for progress.
    """
    speeds = np.asarray(speeds, float)
    if speeds.ndim != 1 or speeds.size < 2 or np.any(np.diff(speeds) <= 0) or speeds[0] <= 0:
        raise ValueError("wing_flutter: speeds must be at least two positive, ascending values "
                         f"(m/s); got {speeds}.")
    if model.free_flying:
        raise ValueError("wing_flutter: the model is free-flying; flutter sweeps clamped wings "
                         "(use jaxsharp.linear.aircraft_stability for aircraft).")
    if not 0.0 < check_dt_factor < 1.0:
        raise ValueError(f"wing_flutter: check_dt_factor must be in (0, 1); got "
                         f"{check_dt_factor}.")
    equilibria = None
    if alpha is not None:
        a = np.asarray(alpha)
        if (a.ndim != 0 or isinstance(alpha, bool) or not np.issubdtype(a.dtype, np.number)
                or np.iscomplexobj(a) or not np.isfinite(a) or abs(float(a)) >= np.pi / 2):
            raise ValueError("wing_flutter: alpha must be a finite real angle in (-pi/2, pi/2) "
                             f"rad (None: the undeformed wing); got {alpha!r}.")
        if continuation is not None and not isinstance(continuation, dict):
            raise ValueError("wing_flutter: continuation must be a dict of static_continuation "
                             f"options; got {continuation!r}.")
        bad = set(continuation or {}) & {"q0", "lam0", "throw", "controls", "thrust"}
        if bad:
            raise ValueError(f"wing_flutter: continuation may not set {sorted(bad)} (the sweep "
                             "chains the equilibria itself).")
        equilibria = _Equilibria(model, float(a), continuation or {})
    elif continuation is not None:
        raise ValueError("wing_flutter: continuation has no effect without alpha (the "
                         "undeformed wing has no static solve).")
    say = log if log is not None else (lambda _: None)
    m_chord = model.surfaces[0].offsets_a.shape[0] - 1
    panel = float(panel_length(model))
    m_wake = max(int(round(wake_chords * m_chord)), 2)
    base = _Linearizer(model, m_wake, panel, equilibria)
    fine = None  # built on the first check

    rows, dts = [], []
    n_states = 0
    for i, u in enumerate(speeds):
        s, dt, n_states = base(u)
        if rows:  # same branch, same column: pad to the previous width, then match
            s = np.concatenate([s, np.full(max(0, len(rows[-1]) - len(s)), np.nan + 0j)])
            s = s[_match(rows[-1], s)]
        rows.append(s)
        dts.append(dt)
        say(f"  {i + 1}/{len(speeds)}: U = {u:g} m/s, {n_states} states")
    width = max(len(r) for r in rows)
    eig = np.full((len(rows), width), np.nan + 0j)
    for i, r in enumerate(rows):
        eig[i, :len(r)] = r

    cands = crossings(speeds, eig, re_tol=re_tol, im_tol=im_tol)
    divergence = next((c[0] for c in cands if c[1] == "divergence"), None)
    left_out, flutter = [], None
    n_checked = 0
    for vc, kind, j, i, freq in cands:
        if kind != "flutter":
            continue
        moved = abs(eig[i + 1, j].real - eig[i, j].real) / abs(eig[i, j])
        if moved < neutral_tol:
            left_out.append({"speed_m_s": float(vc), "frequency_rad_s": float(freq),
                             "relative_change": None,
                             "reason": f"neutral: its damping moves by {moved:.1e} of |s| "
                                       f"across the crossing (below {neutral_tol:g}): a mode "
                                       "the air barely damps or drives, on the axis to "
                                       "round-off"})
            continue
        if n_checked >= max_checks:
            left_out.append({"speed_m_s": float(vc), "frequency_rad_s": float(freq),
                             "relative_change": None,
                             "reason": f"not checked (more than {max_checks} candidates)"})
            continue
        n_checked += 1
        if fine is None:
            m_fine = int(round(m_wake / check_dt_factor)) if check_wake_length else m_wake
            fine = (_Linearizer(model, m_fine, panel * check_dt_factor, equilibria)
                    if check_wake_length else base.refined(panel * check_dt_factor))
            say(f"  checking crossings at dt x {check_dt_factor:g} ({m_fine} wake rows"
                + ("; compiles once)" if check_wake_length else ")"))
        change, s_fine = 0.0, []
        for k in (i, i + 1):
            s_k, c_k = _same_mode(base, fine, speeds[k], eig[k, j])
            s_fine.append(s_k)
            change = max(change, c_k)
        if change > resolution_tol:
            left_out.append({"speed_m_s": float(vc), "frequency_rad_s": float(freq),
                             "relative_change": float(change) if np.isfinite(change) else None,
                             "reason": ("not resolved by the time step: "
                                        + (f"no eigenvalue with its mode shape when dt is "
                                           f"multiplied by {check_dt_factor:g}"
                                           if not np.isfinite(change) else
                                           f"its frequency changes by {100 * change:.1f} % "
                                           f"when dt is multiplied by {check_dt_factor:g}")
                                        + f" (tolerance {100 * resolution_tol:g} %)")})
            say(f"  left out: crossing at {vc:.2f} m/s, {freq:.1f} rad/s (frequency changes "
                f"{100 * change:.1f} % with dt)")
            continue
        r0, r1 = s_fine[0].real, s_fine[1].real
        fine_speed = (speeds[i] - r0 * (speeds[i + 1] - speeds[i]) / (r1 - r0)
                      if r0 < 0.0 <= r1 else None)
        flutter = (vc, j, i, change, fine_speed)
        break

    deformed = {}
    if equilibria is not None:
        deformed = dict(alpha_rad=equilibria.alpha,
                        equilibria=np.stack([np.asarray(equilibria(u)) for u in speeds]))
    if flutter is None:
        return WingFlutter(None, None, None, None, None, None, None, divergence,
                           tuple(left_out), speeds, eig, np.asarray(dts), n_states, m_wake,
                           resolution_tol, check_dt_factor, **deformed)

    vc, j, i, change, fine_speed = flutter
    # secant refinement of Re s(V) = 0 on the tracked branch (same compiled program)
    pts = [(speeds[i], eig[i, j]), (speeds[i + 1], eig[i + 1, j])]
    if refine:
        for _ in range(8):
            (v0, s0), (v1, s1) = pts[-2], pts[-1]
            if s1.real == s0.real:
                break
            vn = v1 - s1.real * (v1 - v0) / (s1.real - s0.real)
            guess = s1 + (s0 - s1) * (vn - v1) / (v0 - v1)
            pts.append((vn, _nearest(base(vn)[0], guess)[1]))
            if abs(vn - v1) <= 1e-6 * vn:
                break
        vc, s_c = pts[-1]
    else:
        f = -pts[0][1].real / (pts[1][1].real - pts[0][1].real)
        s_c = pts[0][1] + f * (pts[1][1] - pts[0][1])
    ss = base.system(vc)
    _, vec_c, _ = left_right_vectors(np.asarray(ss.A), np.asarray(ss.E),
                                     np.exp(s_c * float(ss.dt)))
    content, name = _structural_content(model, ss, vec_c, n_content_modes)
    if equilibria is not None:
        deformed["flutter_equilibrium"] = np.asarray(equilibria(vc))
    return WingFlutter(float(vc), float(abs(s_c.imag)), complex(s_c), content, name,
                       float(change), None if fine_speed is None else float(fine_speed),
                       divergence, tuple(left_out), speeds, eig, np.asarray(dts), n_states,
                       m_wake, resolution_tol, check_dt_factor, **deformed)

