"""The published figures (``jaxsharp figures``): what a reader of the docs sees without running
anything, made by one command so that they never go stale.

:func:`make_figures` trims the ``hale`` aircraft (flexible, and with every stiffness x 1e3),
linearizes it there (frozen wake, :func:`~jaxsharp.linear.linearize_trimmed_aircraft`), and
writes into one directory:

- ``deformed_shape.png``: the trimmed beam and lattice, flexible against 1e3-stiff;
- ``eigenvalues.png``: the eigenvalue maps, flight modes labelled
  (:func:`~jaxsharp.linear.aircraft_stability`);
- ``short_period_mode.png`` (and ``short_period_mode.gif`` where pillow is installed): the
  flexible short-period eigenvector over one period (:func:`~jaxsharp.io.mode_frames`);
- ``gust_lengths.png``: the seed's Fig. 7, root bending moment and tip deflection for several
  1-cos gust lengths and the critical-length curve
  (:func:`~jaxsharp.encounter.critical_gust_length`);
- ``gust_closed_loop.png``: the seed's Fig. 8, open against closed loop, a proportional law
  from the root bending moment to ``aileron_sym`` at half its critical gain (6 dB gain margin;
  :func:`~jaxsharp.control.closed_loop_encounter`);
- ``README.md``: the index, every figure with a one-line caption and the numbers it shows, the
  jaxsharp version, the git commit and the mesh.

Public API only: the calls of notebooks 03-06 and of the ``stability``, ``gust-sweep`` and
``gust --kp`` commands. ``mesh="small"`` is the tests' coarse ``hale`` (its trim,
linearization and gust programs are those the test files compile); ``"standard"`` the finer
mesh of the committed figures (``docs/figures``).
"""

from __future__ import annotations

import datetime
import subprocess
import time
from pathlib import Path

import numpy as np

MESHES = {
    "small": {"n_wing": 8, "n_tail": 2, "n_fin": 1, "n_fuselage": 2, "m_chordwise": 1},
    "standard": {"n_wing": 16, "n_tail": 4, "n_fin": 2, "n_fuselage": 5, "m_chordwise": 2},
}
"""The ``hale`` meshes of :func:`make_figures` (:func:`jaxsharp.cases.hale` arguments)."""

WAKE_CHORDS = 12.0
"""Frozen wake length of the linear models (chords): ``12 m_chordwise`` rows."""

STIFF_FACTOR = 1e3
"""Stiffness multiplier of the "rigid" aircraft (as the ``hale-rigid`` case)."""

GUST_DURATION_S = 20.0 / 3.0
"""Simulated time of every gust encounter (s): 200 steps on the small mesh (U dt = 1 m), the
aircraft through a 200 m gust and the response peaks after it."""

GUST_LENGTHS_M = (10.0, 25.0, 50.0, 100.0, 200.0)
"""The 1-cos gust lengths (m) whose histories the seed's Fig. 7 draws (the critical one too)."""

SWEEP_LENGTHS_M = (10.0, 200.0, 10.0)
"""The critical-length sweep (start, stop, step m), refined by golden section."""

FLIGHT_MODES = ("phugoid", "short period", "dutch roll", "roll", "spiral")
"""The flight-mode labels marked on the eigenvalue maps."""

FILES = {"deformed_shape": "deformed_shape.png", "eigenvalues": "eigenvalues.png",
         "short_period_mode": "short_period_mode.png",
         "short_period_animation": "short_period_mode.gif", "gust_lengths": "gust_lengths.png",
         "gust_closed_loop": "gust_closed_loop.png", "index": "README.md"}
"""The files :func:`make_figures` writes (the GIF only where pillow is installed)."""

_SENSOR, _ACTUATOR = ("root_bending_moment",), ("controls[aileron_sym]",)
# the seed's Fig. 8 panels: (sensor, result key with its unit, axis label, plot scale)
_FIG8 = (("root_bending_moment", "rbm_{}_n_m", "dRBM (N m)", 1.0),
         ("tip_deflection", "tip_deflection_{}_m", "d tip (m)", 1.0),
         ("vertical_velocity_g", "vertical_velocity_{}_m_s", "d w_g (m/s)", 1.0),
         ("pitch_rate", "pitch_rate_{}_rad_s", "pitch rate (deg/s)", 180.0 / np.pi))
_DPI = 90


def make_figures(out, mesh: str = "standard", *, log=None) -> dict:
    """Write the published figures of the ``hale`` aircraft on ``mesh`` (a key of
    :data:`MESHES`) and their index ``README.md`` into the directory ``out`` (made if missing).

    Returns a JSON-serializable dict: ``files`` (the names written, the index last),
    ``out_dir``, ``mesh`` and ``mesh_sizes``, ``m_wake``, ``dt_s``, ``n_states``,
    ``jaxsharp_version``, ``git_commit``, ``wall_time_s`` and the figures' numbers (``trim``,
    ``flight_modes``, ``short_period``, ``gust``, ``closed_loop``; keys named with units).
    ``log``: a function of one string for progress (default silent).
    """
    import jax.numpy as jnp

    from . import __version__
    from .cases import HALE_SPEED, hale
    from .coupled import trim, wing_summary
    from .linear import aircraft_stability, linearize_trimmed_aircraft

    if mesh not in MESHES:
        raise ValueError(f"make_figures: mesh must be one of {', '.join(MESHES)}; got {mesh!r}.")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"make_figures: out must be a directory; {out} is a file.")
    out.mkdir(parents=True, exist_ok=True)
    log = log or (lambda _msg: None)
    t_start = time.perf_counter()
    sizes = MESHES[mesh]
    m_wake = int(round(WAKE_CHORDS * sizes["m_chordwise"]))
    speed = HALE_SPEED
    result = {"out_dir": str(out), "mesh": mesh, "mesh_sizes": dict(sizes), "m_wake": m_wake,
              "u_inf_m_s": speed, "jaxsharp_version": __version__, "git_commit": _git_commit()}

    aircraft = {}
    for key, factor in (("flexible", 1.0), ("rigid", STIFF_FACTOR)):
        t0 = time.perf_counter()
        log(f"[{len(aircraft) + 1}/7] {key} hale ({_mesh_text(sizes)}): trim, linearize "
            f"({m_wake} frozen wake rows), eigenvalues (the first call compiles, minutes)")
        model = hale(**sizes, stiffness_factor=factor)
        sol = trim(model, jnp.asarray(speed))
        lin = linearize_trimmed_aircraft(model, speed, m_wake=m_wake, trim_solution=sol,
                                         check_equilibrium=False, gust=key == "flexible")
        eig = aircraft_stability(lin)
        aircraft[key] = {"model": model, "sol": sol, "lin": lin, "eig": eig,
                         "wing": wing_summary(model, sol), "modes": _flight_modes(eig)}
        log(f"  {int(lin.system.n_states)} states, {time.perf_counter() - t0:.1f} s")
    flex = aircraft["flexible"]
    result.update(n_states=int(flex["lin"].system.n_states), dt_s=float(flex["lin"].dt))
    result["trim"] = {k: _trim_numbers(a) for k, a in aircraft.items()}
    result["flight_modes"] = {k: {lab.replace(" ", "_"): _eig_numbers(a["eig"].s[i])
                                  for lab, i in a["modes"].items()}
                              for k, a in aircraft.items()}
    files = []

    log("[3/7] the trimmed shapes")
    files.append(_deformed_shape_figure(aircraft, out / FILES["deformed_shape"]))
    log("[4/7] the eigenvalue maps")
    files.append(_eigenvalue_figure(aircraft, out / FILES["eigenvalues"]))
    log("[5/7] the flexible short-period mode")
    mode_files, result["short_period"] = _mode_figures(flex, out)
    files += mode_files
    log("[6/7] the seed's Fig. 7: 1-cos gusts of several lengths, the critical length")
    t0 = time.perf_counter()
    g, gust_files, result["gust"] = _gust_figure(flex, speed, out)
    files += gust_files
    log(f"  {time.perf_counter() - t0:.1f} s")
    log("[7/7] the seed's Fig. 8: open against closed loop (RBM -> aileron_sym)")
    t0 = time.perf_counter()
    loop_file, result["closed_loop"] = _closed_loop_figure(g, result["gust"], out)
    files.append(loop_file)
    log(f"  {time.perf_counter() - t0:.1f} s")
    result["wall_time_s"] = time.perf_counter() - t_start
    result["files"] = [p.name for p in files] + [FILES["index"]]
    _write_index(out / FILES["index"], result)
    return result


# ----------------------------------------------------------------------------------------------
# numbers
# ----------------------------------------------------------------------------------------------


def _figure(**kwargs):
    """A matplotlib ``Figure`` on its own Agg canvas (no pyplot: no global state, whatever
    backend the caller's session uses)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def _git_commit() -> str:
    """``git describe --always --dirty`` of the checkout jaxsharp runs from ('unknown'
    outside one): the commit the figures were made from, '-dirty' with uncommitted changes."""
    root = Path(__file__).resolve().parent.parent
    try:
        run = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty",
                              "--abbrev=12"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return run.stdout.strip() if run.returncode == 0 and run.stdout.strip() else "unknown"


def _mesh_text(sizes: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in sizes.items())


def _flight_modes(eig) -> dict:
    """``{label: index}`` of the least stable upper-half-plane eigenvalue of each flight mode
    (``eig`` is sorted least stable first)."""
    s = np.asarray(eig.s)
    found = {}
    for i, label in enumerate(eig.labels):
        if label in FLIGHT_MODES and s[i].imag >= 0.0:
            found.setdefault(label, i)
    return {label: found[label] for label in FLIGHT_MODES if label in found}


def _eig_numbers(s) -> dict:
    s = complex(s)
    return {"re_1_s": s.real, "im_rad_s": s.imag, "damping_ratio": -s.real / abs(s)}


def _trim_numbers(a: dict) -> dict:
    sol, wing = a["sol"], a["wing"]
    return {"alpha_deg": float(np.rad2deg(float(sol.alpha))),
            "elevator_deg": float(np.rad2deg(float(sol.elevator))),
            "thrust_n": float(sol.thrust), "tip_deflection_m": float(wing.tip_deflection),
            "root_bending_moment_n_m": float(wing.root_element_bending_moment)}


def _s_text(s: dict) -> str:
    """An eigenvalue of :func:`_eig_numbers` as text, a pair as ``re +- im i``."""
    if abs(s["im_rad_s"]) < 5e-4:
        return f"{s['re_1_s']:.3f}"
    return f"{s['re_1_s']:.3f} +- {abs(s['im_rad_s']):.3f}i"


# ----------------------------------------------------------------------------------------------
# drawing
# ----------------------------------------------------------------------------------------------

_VIEWS = {"front": (1, 2, "y_a (m, starboard)", "z_a (m, up)"),
          "side": (0, 2, "x_a (m, aft)", "z_a (m, up)")}
_STYLE = {"flexible": {"face": "C0", "edge": "C0", "beam": "k"},
          "rigid": {"face": "0.8", "edge": "0.55", "beam": "0.45"}}


def _draw(ax, meshes: dict, view: str, style: dict, alpha: float = 0.35) -> None:
    """A lattice and beam (:func:`jaxsharp.io.model_meshes` / :func:`~jaxsharp.io.mode_frames`
    meshes) projected on the ``view`` plane of :data:`_VIEWS`."""
    from matplotlib.collections import LineCollection, PolyCollection

    i, j, _, _ = _VIEWS[view]
    lat = meshes["lattice"]
    quads = lat.points[lat.cells_dict["quad"]][:, :, [i, j]]
    ax.add_collection(PolyCollection(quads, facecolors=style["face"], edgecolors=style["edge"],
                                     linewidths=0.4, alpha=alpha))
    beam = meshes["beam"]
    lines = beam.points[beam.cells_dict["line"]][:, :, [i, j]]
    ax.add_collection(LineCollection(lines, colors=style["beam"], linewidths=1.2))
    ax.plot(beam.points[:, i], beam.points[:, j], ".", color=style["beam"], ms=2.5)


def _limits(ax, meshes_list, view: str, pad: float = 0.6) -> None:
    i, j, xlabel, ylabel = _VIEWS[view]
    pts = np.concatenate([m[part].points for m in meshes_list for part in ("lattice", "beam")])
    ax.set_xlim(pts[:, i].min() - pad, pts[:, i].max() + pad)
    ax.set_ylim(pts[:, j].min() - pad, pts[:, j].max() + pad)
    ax.set_aspect("equal")  # true proportions
    ax.set_xlabel(xlabel, fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.tick_params(labelsize=7)


def _trimmed_meshes(a: dict) -> dict:
    from .io import model_meshes

    return model_meshes(a["model"], a["sol"].q, a["sol"].controls)


def _deformed_shape_figure(aircraft: dict, path: Path) -> Path:
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    meshes = {k: _trimmed_meshes(a) for k, a in aircraft.items()}
    fig = _figure(figsize=(11, 8.0))
    grid = fig.add_gridspec(2, 2, height_ratios=(1.5, 1.0), width_ratios=(2.2, 1.0))
    ax3 = fig.add_axes((-0.15, 0.36, 1.3, 0.62), projection="3d")
    for key in ("rigid", "flexible"):
        lat, beam, style = meshes[key]["lattice"], meshes[key]["beam"], _STYLE[key]
        for art in (Poly3DCollection(lat.points[lat.cells_dict["quad"]],
                                     facecolors=style["face"], edgecolors=style["edge"],
                                     linewidths=0.3, alpha=0.6),
                    Line3DCollection(beam.points[beam.cells_dict["line"]],
                                     colors=style["beam"], linewidths=1.5)):
            art.set_clip_on(False)  # the 3-D axes clip to a square; this one is wider
            ax3.add_collection3d(art)
    pts = np.concatenate([m[p].points for m in meshes.values() for p in ("lattice", "beam")])
    lo, hi = pts.min(0), pts.max(0)
    ax3.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2]))
    ax3.set_box_aspect(hi - lo, zoom=1.75)  # true proportions
    ax3.set_proj_type("ortho")
    ax3.view_init(elev=22, azim=-125)
    ax3.set_axis_off()
    for col, view in enumerate(_VIEWS):
        ax = fig.add_subplot(grid[1, col])
        for key in ("rigid", "flexible"):
            _draw(ax, meshes[key], view, _STYLE[key])
        _limits(ax, list(meshes.values()), view)
        ax.set_title(f"{view} view", fontsize=9)
    t = {k: _trim_numbers(a) for k, a in aircraft.items()}
    fig.suptitle(f"hale trimmed at 30 m/s: flexible (blue) tip deflection "
                 f"{t['flexible']['tip_deflection_m']:.2f} m, alpha "
                 f"{t['flexible']['alpha_deg']:.2f} deg; 1e3-stiff (grey) "
                 f"{t['rigid']['tip_deflection_m']:.3f} m, {t['rigid']['alpha_deg']:.2f} deg "
                 "(body frame A)", fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.08, top=0.95, wspace=0.12)
    fig.savefig(path, dpi=_DPI)
    return path


def _eigenvalue_figure(aircraft: dict, path: Path) -> Path:
    fig = _figure(figsize=(12, 4.8))
    axes = fig.subplots(1, 2)
    marks = {"flexible": ("o", "C0", dict(mfc="none")), "rigid": ("x", "C3", {})}
    windows = ((axes[0], 30.0, None), (axes[1], None, (-6.5, 0.6, -0.15, 3.2)))
    for ax, radius, box in windows:
        for key, a in aircraft.items():
            s = np.asarray(a["eig"].s)
            keep = np.abs(s) <= (radius if radius is not None else 10.0)
            marker, color, kw = marks[key]
            ax.plot(s[keep].real, s[keep].imag, marker, color=color, ms=4.5, lw=0,
                    label=f"{'flexible' if key == 'flexible' else '1e3-stiff'}", **kw)
            if box is None:
                continue
            for label, i in a["modes"].items():
                z = complex(s[i])
                ax.annotate(label, (z.real, z.imag), xytext=(4, 5 if key == "flexible" else -10),
                            textcoords="offset points", fontsize=7, color=color)
        ax.axvline(0.0, color="0.6", lw=0.8)
        ax.axhline(0.0, color="0.85", lw=0.6)
        ax.set_xlabel("Re s (1/s)")
        ax.set_ylabel("Im s (rad/s)")
        if box is not None:
            ax.set(xlim=box[:2], ylim=box[2:])
            ax.set_title("flight modes (upper half plane)", fontsize=9)
        else:
            ax.set_title(f"|s| <= {radius:g} 1/s", fontsize=9)
    axes[0].legend(fontsize=8)
    n = int(aircraft["flexible"]["lin"].system.n_states)
    fig.suptitle(f"eigenvalues of the trimmed hale's linear model ({n} states, frozen wake), "
                 "flexible against 1e3-stiff", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    return path


def _mode_figures(flex: dict, out: Path) -> tuple[list[Path], dict]:
    """The flexible short-period eigenvector as a strip of frames (and a GIF)."""
    from matplotlib import animation

    from .io import eigenvector_rigid_motion, eigenvector_shape, mode_frames

    model, lin, eig = flex["model"], flex["lin"], flex["eig"]
    i = flex["modes"]["short period"]
    s = complex(eig.s[i])
    vector = np.asarray(eig.vectors[:, i])
    shape = eigenvector_shape(lin.system, model, vector)
    motion = eigenvector_rigid_motion(lin.system, vector, s)
    q, controls = np.asarray(lin.state.beam.q), np.asarray(lin.state.controls)
    frames, phases = mode_frames(model, shape, q=q, controls=controls, rigid_motion=motion,
                                 n_frames=24)
    trimmed = _trimmed_meshes(flex)
    strip = list(range(0, 24, 6))  # every 90 deg of phase
    fig = _figure(figsize=(11, 2.3 * len(strip) + 0.8))
    axes = fig.subplots(len(strip), 2, width_ratios=(2.8, 1.0))
    for row, k in enumerate(strip):
        for col, view in enumerate(_VIEWS):
            ax = axes[row, col]
            _draw(ax, trimmed, view, _STYLE["rigid"], alpha=0.25)
            _draw(ax, frames[k], view, _STYLE["flexible"])
            _limits(ax, frames + [trimmed], view, pad=0.4)
            if row < len(strip) - 1:
                ax.set_xlabel("")
            ax.set_title(f"{view} view, phase {np.rad2deg(phases[k]):.0f} deg", fontsize=8)
    numbers = {**_eig_numbers(s), "period_s": 2.0 * np.pi / abs(s.imag),
               "frequency_hz": abs(s.imag) / (2.0 * np.pi), "n_frames": len(frames),
               "phase_step_deg": 360.0 * (strip[1] - strip[0]) / len(frames),
               "amplitude": "the largest nodal displacement 10 % of the span (first order)"}
    fig.suptitle(f"flexible short period s = {s.real:.3f} +- {abs(s.imag):.3f}i 1/s (period "
                 f"{numbers['period_s']:.2f} s, damping ratio {numbers['damping_ratio']:.2f})\n"
                 "one period of the eigenvector (body frame of the trimmed flight), trimmed "
                 "shape grey", fontsize=9)
    fig.tight_layout()
    path = out / FILES["short_period_mode"]
    fig.savefig(path, dpi=_DPI)
    files = [path]
    if animation.writers.is_available("pillow"):
        fig = _figure(figsize=(10, 3.2))
        axes = fig.subplots(1, 2, width_ratios=(2.9, 1.0))
        fig.subplots_adjust(left=0.06, right=0.99, bottom=0.16, top=0.9, wspace=0.15)

        def frame(k):
            for ax, view in zip(axes, _VIEWS, strict=True):
                ax.clear()
                _draw(ax, trimmed, view, _STYLE["rigid"], alpha=0.25)
                _draw(ax, frames[k], view, _STYLE["flexible"])
                _limits(ax, frames + [trimmed], view, pad=0.4)
            axes[0].set_title(f"flexible short period, phase {np.rad2deg(phases[k]):3.0f} deg",
                              fontsize=8)
            return ()

        anim = animation.FuncAnimation(fig, frame, frames=len(frames), interval=80)
        path = out / FILES["short_period_animation"]
        anim.save(path, writer=animation.PillowWriter(fps=12), dpi=72)
        files.append(path)
    return files, numbers


def _gust_figure(flex: dict, speed: float, out: Path):
    """The seed's Fig. 7 on the flexible aircraft's linear gust model."""
    import jax.numpy as jnp

    from .encounter import (
        critical_gust_length,
        gust_model_from_linearization,
        linear_encounter,
        one_minus_cosine,
        peak,
    )

    lin, model = flex["lin"], flex["model"]
    g = gust_model_from_linearization(lin.system, model, lin.state, speed)
    n_steps = int(round(GUST_DURATION_S / float(g.dt)))
    w = 0.01 * speed
    lo, hi, step = SWEEP_LENGTHS_M
    crit = critical_gust_length(g, w, n_steps, lengths=jnp.arange(lo, hi + 0.5 * step, step))
    l_crit = float(crit.length)
    sensors = ("root_bending_moment", "tip_deflection")
    fig = _figure(figsize=(11, 6.5))
    grid = fig.add_gridspec(2, 2, width_ratios=(1.7, 1.0))
    ax_rbm, ax_tip = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[1, 0])
    ax_crit = fig.add_subplot(grid[:, 1])
    for length in sorted({*GUST_LENGTHS_M, l_crit}):
        r = linear_encounter(g, one_minus_cosine(g, w, length), n_steps, sensors=sensors)
        critical = length == l_crit
        kw = {"color": "k", "lw": 1.8} if critical else {"lw": 1.0}
        label = f"{length:.1f} m (critical)" if critical else f"{length:g} m"
        ax_rbm.plot(r.ts, r["root_bending_moment"], label=label, **kw)
        ax_tip.plot(r.ts, r["tip_deflection"], **kw)
        if critical:
            tip_peak = float(peak(r, "tip_deflection"))
    ax_rbm.set_ylabel("dRBM (N m)")
    ax_tip.set_ylabel("d tip deflection (m)")
    ax_tip.set_xlabel("time (s)")
    ax_rbm.legend(fontsize=7, ncol=3)
    ax_crit.plot(np.asarray(crit.lengths), np.asarray(crit.peaks), "o-", ms=3)
    ax_crit.axvline(l_crit, color="k", lw=0.8)
    ax_crit.plot([l_crit], [float(crit.peak)], "k*", ms=10)
    ax_crit.set_xlabel("gust length L_g (m)")
    ax_crit.set_ylabel("peak |dRBM| (N m)")
    ax_crit.set_title(f"critical length {l_crit:.1f} m, {float(crit.peak):.2f} N m",
                      fontsize=9)
    fig.suptitle(f"1-cos gusts of {w:g} m/s (0.01 U) on the flexible hale's linear model "
                 f"({g.n_states} states): root bending moment and tip deflection (seed Fig. 7)",
                 fontsize=10)
    fig.tight_layout()
    path = out / FILES["gust_lengths"]
    fig.savefig(path, dpi=_DPI)
    numbers = {"intensity_m_s": w, "n_steps": n_steps, "lengths_m": list(GUST_LENGTHS_M),
               "critical_length_m": l_crit, "peak_rbm_variation_n_m": float(crit.peak),
               "peak_tip_deflection_variation_m": tip_peak,
               "dpeak_dlength_n_m_per_m": float(crit.dpeak_dlength),
               "trim_rbm_n_m": float(np.asarray(g.y_op)[g.sensors.index(sensors[0])])}
    return g, [path], numbers


def _closed_loop_figure(g, gust: dict, out: Path):
    """The seed's Fig. 8: open against closed loop at the critical gust."""
    from .cli import _control_effect
    from .control import PID, closed_loop_encounter, closed_loop_stability, critical_loop_gain
    from .encounter import linear_encounter, one_minus_cosine, peak

    # u = Kp e = -Kp dRBM must oppose dRBM: Kp has the sign of d RBM / d aileron
    sign = float(np.sign(_control_effect(g, _SENSOR[0], _ACTUATOR[0])))
    k_crit = critical_loop_gain(g, PID(sign), _SENSOR, _ACTUATOR)
    pid = PID(sign * 0.5 * k_crit)
    field = one_minus_cosine(g, gust["intensity_m_s"], gust["critical_length_m"])
    names = tuple(row[0] for row in _FIG8)
    n_steps = gust["n_steps"]
    opened = linear_encounter(g, field, n_steps, sensors=names)
    closed = closed_loop_encounter(g, pid, _SENSOR, _ACTUATOR, field, n_steps, outputs=names)
    fig = _figure(figsize=(8, 10))
    axes = fig.subplots(len(_FIG8) + 1, 1, sharex=True)
    numbers = {"sensor": _SENSOR[0], "actuator": _ACTUATOR[0], "critical_kp_rad_per_n_m":
               sign * k_crit, "kp_rad_per_n_m": sign * 0.5 * k_crit,
               "gust_length_m": gust["critical_length_m"]}
    for ax, (name, key, label, scale) in zip(axes, _FIG8, strict=False):
        ax.plot(opened.ts, scale * np.asarray(opened[name]), label="open loop")
        ax.plot(closed.ts, scale * np.asarray(closed[name]), label="closed loop")
        ax.set_ylabel(label, fontsize=8)
        a, b = float(peak(opened, name)), float(peak(closed, name))
        numbers[f"peak_{key.format('open')}"] = a
        numbers[f"peak_{key.format('closed')}"] = b
        numbers[key.split("_{}")[0] + "_reduction_percent"] = 100.0 * (1.0 - b / a)
    u_deg = np.rad2deg(np.asarray(closed.commands[:, 0]))
    axes[-1].plot(closed.ts[1:], u_deg, color="C1")
    axes[-1].set_ylabel("aileron_sym (deg)", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    axes[0].legend(fontsize=8)
    stability = closed_loop_stability(g, pid, _SENSOR, _ACTUATOR)
    numbers.update(max_aileron_deg=float(np.max(np.abs(u_deg))),
                   new_unstable_eigenvalues=int(stability.new_unstable),
                   closed_loop_max_real_eig_1_s=float(stability.max_real))
    fig.suptitle(f"critical 1-cos gust ({gust['critical_length_m']:.1f} m, "
                 f"{gust['intensity_m_s']:g} m/s), open loop against the P law RBM -> "
                 f"aileron_sym (seed Fig. 8)\nKp = {numbers['kp_rad_per_n_m']:.3g} rad/(N m), "
                 f"half the critical gain: peak dRBM {numbers['rbm_reduction_percent']:.1f} % "
                 "less", fontsize=9)
    fig.tight_layout()
    path = out / FILES["gust_closed_loop"]
    fig.savefig(path, dpi=_DPI)
    return path, numbers


# ----------------------------------------------------------------------------------------------
# the index
# ----------------------------------------------------------------------------------------------


def _less(percent: float) -> str:
    """A change of a peak as text: ``12.3 % less`` or ``4.5 % more``."""
    return f"{percent:.1f} % less" if percent >= 0 else f"{-percent:.1f} % more"


def _write_index(path: Path, r: dict) -> None:
    t, fm, sp, gu, cl = (r[k] for k in ("trim", "flight_modes", "short_period", "gust",
                                         "closed_loop"))
    f, s = t["flexible"], t["rigid"]
    flex_modes = "; ".join(f"{k.replace('_', ' ')} {_s_text(v)}"
                           for k, v in fm["flexible"].items())
    rigid_modes = "; ".join(f"{k.replace('_', ' ')} {_s_text(v)}" for k, v in fm["rigid"].items())
    made = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    names = set(r["files"])
    lines = [
        "# Figures",
        "",
        "The built-in `hale` aircraft (32 m flexible wing, 30 m/s, 20 km) trimmed, linearized and",
        "flown through gusts, made by one command from the repository root (it rewrites these",
        "files):",
        "",
        "```bash",
        f"jaxsharp figures --mesh {r['mesh']}" + ("" if r["out_dir"] == "docs/figures" else
                                                   f" --out {r['out_dir']}"),
        "```",
        "",
        f"jaxsharp {r['jaxsharp_version']}, commit `{r['git_commit']}`, made {made} in "
        f"{r['wall_time_s'] / 60:.1f} min. Mesh `{r['mesh']}`: "
        f"`hale({_mesh_text(r['mesh_sizes'])})`, {r['m_wake']} frozen wake rows, U dt = one "
        f"chordwise panel ({r['dt_s']:.4g} s), "
        f"{r['n_states']} states in the linear model. The 'rigid' aircraft is the same with "
        f"every stiffness x {STIFF_FACTOR:.0e}.".replace("e+0", "e"),
        "",
        "## (a) Trimmed shape",
        "",
        f"![trimmed shape, flexible and 1e3-stiff]({FILES['deformed_shape']})",
        "",
        "The trimmed beam (line and nodes) and lattice in the body frame A, flexible (blue) "
        "against 1e3-stiff (grey).",
        f"Flexible: tip deflection {f['tip_deflection_m']:.3f} m, alpha {f['alpha_deg']:.3f} deg,"
        f" elevator {f['elevator_deg']:.3f} deg, thrust {f['thrust_n']:.3f} N per propeller, "
        f"root bending moment {f['root_bending_moment_n_m']:.1f} N m; 1e3-stiff: "
        f"{s['tip_deflection_m']:.4f} m, {s['alpha_deg']:.3f} deg, {s['elevator_deg']:.3f} deg, "
        f"{s['thrust_n']:.3f} N, {s['root_bending_moment_n_m']:.1f} N m.",
        "",
        "## (b) Eigenvalue map",
        "",
        f"![eigenvalues, flexible and 1e3-stiff]({FILES['eigenvalues']})",
        "",
        "Continuous eigenvalues s = log(z) / dt of one coupled step linearized at trim, flexible "
        "(circles) against 1e3-stiff (crosses), the flight modes labelled from the kinetic "
        "energy of their eigenvectors.",
        f"Flexible: {flex_modes}. 1e3-stiff: {rigid_modes} (1/s).",
        "",
        "## (c) Flexible short-period mode",
        "",
        f"![flexible short-period mode over one period]({FILES['short_period_mode']})",
        "",
    ]
    if FILES["short_period_animation"] in names:
        lines += [f"![flexible short-period mode, animated]({FILES['short_period_animation']})",
                  ""]
    lines += [
        f"The flexible aircraft's short-period eigenvector over one period (every "
        f"{sp['phase_step_deg']:g} deg of phase; the GIF in 24 frames): the wing bends as the "
        "aircraft pitches and heaves (seed Fig. 6); the trimmed shape in grey, the motion "
        f"scaled: {sp['amplitude']}.",
        f"s = {_s_text(sp)} 1/s, period {sp['period_s']:.2f} s, damping ratio "
        f"{sp['damping_ratio']:.3f}.",
        "",
        "## (d) Gust length (seed Fig. 7)",
        "",
        f"![root bending moment and tip deflection for several gust lengths]"
        f"({FILES['gust_lengths']})",
        "",
        f"Root bending moment and tip deflection (variations about trim) through 1-cos gusts of "
        f"{gu['intensity_m_s']:g} m/s (0.01 U) of " +
        ", ".join(f"{x:g}" for x in gu["lengths_m"]) + " m and the critical length, on the "
        "flexible linear model; right, the peak against the length (one vmapped sweep, then "
        "golden section).",
        f"Critical length {gu['critical_length_m']:.2f} m (seed: 48 m), peak dRBM "
        f"{gu['peak_rbm_variation_n_m']:.2f} N m (trim {gu['trim_rbm_n_m']:.1f} N m), peak tip "
        f"deflection {gu['peak_tip_deflection_variation_m']:.4f} m.",
        "",
        "## (e) Gust-load alleviation (seed Fig. 8)",
        "",
        f"![open and closed loop through the critical gust]({FILES['gust_closed_loop']})",
        "",
        "Open loop against a proportional law from the root bending moment to both outboard "
        "ailerons (`aileron_sym`, trailing edges down +) at half its critical gain (a 6 dB "
        "gain margin), through the critical gust on the linear model.",
        f"Kp = {cl['kp_rad_per_n_m']:.4g} rad/(N m) (critical {cl['critical_kp_rad_per_n_m']:.4g});"
        f" peak dRBM {cl['peak_rbm_open_n_m']:.2f} -> {cl['peak_rbm_closed_n_m']:.2f} N m "
        f"({_less(cl['rbm_reduction_percent'])}; seed 68 % less), tip deflection "
        f"{_less(cl['tip_deflection_reduction_percent'])}, vertical velocity "
        f"{_less(cl['vertical_velocity_reduction_percent'])}, pitch rate "
        f"{_less(cl['pitch_rate_reduction_percent'])}; aileron up to "
        f"{cl['max_aileron_deg']:.2f} deg, {cl['new_unstable_eigenvalues']} new unstable "
        "eigenvalues.",
        "",
    ]
    path.write_text("\n".join(lines))
