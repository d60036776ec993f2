"""The ``jaxsharp`` command line (DESIGN.md §10): a stable interface.

Results go to stdout (a table, or one JSON object with ``--json``, keys named with units);
progress and logs go to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _emit(result: dict, as_json: bool, table) -> None:
    if as_json:
        print(json.dumps(result))
    else:
        table(result)


def _case(name: str, **kwargs):
    if _is_case_file(name):
        return _read_case_file(name, **kwargs).model
    from .cases import get_case

    try:
        return get_case(name, **kwargs)
    except ValueError as err:
        raise SystemExit(f"jaxsharp: {err}") from None


def _is_case_file(name: str) -> bool:
    """A case argument naming a TOML case file that exists (jaxsharp.io.load_case)."""
    import os

    return name.lower().endswith(".toml") and os.path.isfile(name)


_CASE_FILES: dict = {}  # (path, mtime, options) -> jaxsharp.io.CaseFile, read once per run


def _read_case_file(path: str, **kwargs):
    """The :class:`jaxsharp.io.CaseFile` of ``path``. A file sets its own beam mesh: of the
    builders' options only ``m_chordwise`` (every surface) and ``stiffness_factor`` apply; the
    element counts (``n_elements``, ``n_wing``, ...) are the file's."""
    import os

    from .io import read_case

    opts = {k: v for k, v in kwargs.items() if k in ("m_chordwise", "stiffness_factor")}
    key = (os.path.abspath(path), os.stat(path).st_mtime_ns, tuple(sorted(opts.items())))
    if key not in _CASE_FILES:
        try:
            _CASE_FILES[key] = read_case(path, **opts)
        except ValueError as err:
            raise SystemExit(f"jaxsharp: {err}") from None
    return _CASE_FILES[key]


def _speed(name: str, u_inf: float | None, default: float) -> float:
    """The speed given on the command line, else a case file's [flight] u_inf, else
    ``default`` (the built-in cases')."""
    if u_inf is not None:
        return float(u_inf)
    if _is_case_file(name):
        from_file = _read_case_file(name).u_inf
        if from_file is not None:
            return from_file
    return default


# ----------------------------------------------------------------------------------------------
# argument checks: every bad command line is refused here, before any model is built or any
# program compiled, with one line naming the argument and the accepted range (exit code 2)
# ----------------------------------------------------------------------------------------------

# Limits of the models behind the commands, not of the implementation:
MAX_SPEED_M_S = 340.0  # the UVLM is incompressible: speeds below Mach 1 at sea level
# The aerodynamics are attached potential flow (no separation, no stall model, planar wakes):
# beyond about 15 deg real wings stall and the results mean nothing. Incidence, elevator
# doublet amplitude and the gust angle atan(|w| / U) are held to |angle| <= 20 deg.
MAX_ANGLE_DEG = 20.0
MAX_SWEEP_SPEEDS = 500  # flutter: one linearization and eigen-analysis per speed
# stability --vtk: the flight modes and this many lowest-frequency aeroelastic modes by default
VTK_ELASTIC_MODES = 4
# The built-in cases by kind; a case missing here is built to find its kind.
_AIRCRAFT_CASES = ("hale", "hale-rigid")
_WING_CASES = ("patil-wing", "goland-wing", "pazy-wing")
_AIRCRAFT_CONTROLS = ("aileron", "elevator", "rudder", "aileron_sym")  # jaxsharp.cases.hale's


class UsageError(SystemExit):
    """A refused command line: exit code 2 (as argparse's), ``str()`` the one-line message
    (already written to stderr)."""

    def __init__(self, message: str):
        super().__init__(2)
        self.message = message

    def __str__(self) -> str:
        return self.message


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``jaxsharp trim: argument --u-inf: must be ...``."""

    def error(self, message: str):
        line = f"{self.prog}: {message}"
        print(line, file=sys.stderr, flush=True)
        raise UsageError(line)


def _number(text: str, what: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}; got {text}") from None
    if not np.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be {what}; got {text}")
    return x


def finite_float(unit: str):
    """argparse ``type=``: any finite number (``unit`` for the message)."""
    what = f"a finite number ({unit})"

    def parse(text: str) -> float:
        return _number(text, what)

    parse.__name__ = "finite_float"
    return parse


def positive_float(unit: str, below: float | None = None, why: str = ""):
    """argparse ``type=``: a finite number ``> 0`` (and ``< below`` when given)."""
    what = (f"a finite number > 0 ({unit})" if below is None else
            f"a finite number in (0, {below:g}) {unit}" + (f" ({why})" if why else ""))

    def parse(text: str) -> float:
        x = _number(text, what)
        if not (x > 0 and (below is None or x < below)):
            raise argparse.ArgumentTypeError(f"must be {what}; got {text}")
        return x

    parse.__name__ = "positive_float"
    return parse


def angle_deg(max_abs: float = MAX_ANGLE_DEG):
    """argparse ``type=``: a finite angle in degrees with ``|angle| <= max_abs``."""
    what = (f"a finite angle in [-{max_abs:g}, {max_abs:g}] deg (attached-flow UVLM, no stall "
            "model)")

    def parse(text: str) -> float:
        x = _number(text, what)
        if abs(x) > max_abs:
            raise argparse.ArgumentTypeError(f"must be {what}; got {text}")
        return x

    parse.__name__ = "angle_deg"
    return parse


def _int_at_least(low: int, name: str, doc: str):
    """argparse ``type=``: an integer ``>= low``."""

    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}; got {text}") from None
        if n < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}; got {text}")
        return n

    parse.__name__, parse.__doc__ = name, doc
    return parse


non_negative_int = _int_at_least(0, "non_negative_int", "argparse ``type=``: an integer "
                                 "``>= 0`` (counts that may be zero).")
positive_int = _int_at_least(1, "positive_int", "argparse ``type=``: an integer ``>= 1`` "
                             "(counts: elements, panels, modes).")


def case_name(text: str) -> str:
    """argparse ``type=``: the name of a built-in case, or a TOML case file (read and checked
    here: a bad file is refused with the file, table and field)."""
    from .cases import CASES

    if text in CASES:
        return text
    if text.lower().endswith(".toml"):
        if not _is_case_file(text):
            raise argparse.ArgumentTypeError(f"unknown case '{text}': no such case file; "
                                             f"built-in cases: {', '.join(CASES)}.")
        try:
            _read_case_file(text)
        except SystemExit as err:
            raise argparse.ArgumentTypeError(str(err.code).removeprefix("jaxsharp: ")) from None
        return text
    raise argparse.ArgumentTypeError(f"unknown case '{text}'; built-in cases: "
                                     f"{', '.join(CASES)} (see 'jaxsharp cases'), or a .toml "
                                     "case file.")


def output_file(text: str) -> str:
    """argparse ``type=``: a file to write, in a directory that exists."""
    import os

    folder = os.path.dirname(os.path.abspath(text))
    if os.path.isdir(text) or not os.path.isdir(folder) or not os.access(folder, os.W_OK):
        raise argparse.ArgumentTypeError(f"must be a file name in a writable directory that "
                                         f"exists; got {text}")
    return text


def output_dir(text: str) -> str:
    """argparse ``type=``: a directory to write into (made if missing; its parent must exist)."""
    import os

    path = os.path.abspath(text)
    parent = os.path.dirname(path)
    ok = (os.path.isdir(path) and os.access(path, os.W_OK)) or (
        not os.path.exists(path) and os.path.isdir(parent) and os.access(parent, os.W_OK))
    if not ok:
        raise argparse.ArgumentTypeError(f"must be a writable directory, or a new one in a "
                                         f"directory that exists; got {text}")
    return text


SPEED = positive_float("m/s", below=MAX_SPEED_M_S, why="incompressible UVLM")


def _is_aircraft(name: str) -> bool:
    if name in _AIRCRAFT_CASES or name in _WING_CASES:
        return name in _AIRCRAFT_CASES
    return bool(_case(name).free_flying)


def _kinds() -> tuple[str, str]:
    return ", ".join(_AIRCRAFT_CASES), ", ".join(_WING_CASES)


def _need_aircraft(args, command: str, hint: str = "") -> str | None:
    if not _is_aircraft(args.case):
        return (f"argument case: '{args.case}' is a clamped wing; {command} needs a free-flying "
                f"aircraft ({_kinds()[0]}){hint}.")
    return None


def _hale_mesh(args, n_wing: str, n_tail: str | None = None) -> str | None:
    """The hale builder's mesh rules (jaxsharp.cases.hale): the wing root and the dihedral kink
    at 12 m of the 16 m semi-span must be nodes (wing elements a multiple of 8), and the tail
    root a node (tail elements even)."""
    if _is_case_file(args.case):  # a case file sets its own mesh
        return None
    n = getattr(args, n_wing.lstrip("-").replace("-", "_"))
    if n is not None and n % 8:
        return (f"argument {n_wing}: '{args.case}' needs a multiple of 8 wing elements (the "
                f"root and the dihedral kink at 12 m of the 16 m semi-span must be nodes); got "
                f"{n}.")
    if n_tail is not None and args.n_tail % 2:
        return (f"argument {n_tail}: '{args.case}' needs an even number of tail elements (the "
                f"tail root is a node); got {args.n_tail}.")
    return None


def _rigid_twice(args) -> str | None:
    if args.rigid and args.case == "hale-rigid":
        return ("argument --rigid: 'hale-rigid' is already the stiffened aircraft (x 1e3); use "
                "'hale --rigid' or 'hale-rigid'.")
    return None


def _check_trim(args) -> str | None:
    return _need_aircraft(args, "trim") or _rigid_twice(args)


def _check_stability(args) -> str | None:
    if args.vtk_elastic is not None and not args.vtk:
        return "argument --vtk-elastic: has no effect without --vtk."
    return (_need_aircraft(args, "stability", "; for wings use 'jaxsharp flutter'")
            or _rigid_twice(args) or _hale_mesh(args, "--n-wing", "--n-tail"))


def _check_flutter(args) -> str | None:
    if _is_aircraft(args.case):
        return (f"argument case: '{args.case}' is a free-flying aircraft; flutter sweeps "
                f"clamped wings ({_kinds()[1]}); for aircraft use 'jaxsharp stability'.")
    lo, hi, step = _FLUTTER_SPEEDS.get(args.case, (10.0, 60.0, 5.0))  # flutter_result's defaults
    lo = lo if args.u_min is None else args.u_min
    hi = hi if args.u_max is None else args.u_max
    step = step if args.u_step is None else args.u_step
    if lo >= hi:
        return (f"argument --u-min/--u-max: need --u-min < --u-max; got {lo:g} >= {hi:g} m/s"
                + (" (with the case's default sweep)" if None in (args.u_min, args.u_max)
                   else "") + ".")
    if step > hi - lo:
        return (f"argument --u-step: must be at most --u-max - --u-min = {hi - lo:g} m/s (a "
                f"sweep of at least two speeds); got {step:g}.")
    if (hi - lo) / step + 1 > MAX_SWEEP_SPEEDS:
        return (f"argument --u-step: at most {MAX_SWEEP_SPEEDS} speeds per sweep, i.e. --u-step "
                f">= {(hi - lo) / (MAX_SWEEP_SPEEDS - 1):.4g} m/s here; got {step:g}.")
    return None


def _check_simulate(args) -> str | None:
    from .cases import HALE_SPEED

    aircraft = _is_aircraft(args.case)
    if aircraft:
        for flag in ("--twist-rate", "--alpha-deg"):
            if getattr(args, flag[2:].replace("-", "_")) is not None:
                return (f"argument {flag}: --twist-rate and --alpha-deg apply to clamped wings; "
                        f"'{args.case}' starts trimmed (use --elevator-doublet-deg or "
                        "--gust-amplitude).")
        problem = _hale_mesh(args, "--n-elements")
        if problem:
            return problem
    elif args.elevator_doublet_deg is not None:
        return (f"argument --elevator-doublet-deg: '{args.case}' has no elevator (clamped "
                f"wing); use --twist-rate or --gust-amplitude.")
    if args.gust_length is not None and not args.gust_amplitude:
        return "argument --gust-length: has no effect without --gust-amplitude."
    speed = _speed(args.case, args.u_inf, HALE_SPEED if aircraft else 25.0)
    w_max = speed * np.tan(np.deg2rad(MAX_ANGLE_DEG))
    if abs(args.gust_amplitude) > w_max:
        return (f"argument --gust-amplitude: the gust angle atan(|w| / U) must be <= "
                f"{MAX_ANGLE_DEG:g} deg (attached-flow UVLM), i.e. |w| <= {w_max:.3g} m/s at U "
                f"= {speed:g} m/s; got {args.gust_amplitude:g}.")
    return None


# ----------------------------------------------------------------------------------------------
# commands
# ----------------------------------------------------------------------------------------------


def cmd_cases(args) -> int:
    from .cases import CASES

    if args.json:
        print(json.dumps({name: desc for name, (_, desc) in CASES.items()}))
    else:
        width = max(len(n) for n in CASES)
        for name, (_, desc) in CASES.items():
            print(f"{name:<{width}}  {desc}")
    return 0


def modes_result(name: str, n_modes: int = 8, n_elements: int | None = None,
                 vtk: str | None = None) -> dict:
    """Structural natural frequencies of a built-in case about its reference state; ``vtk``: a
    directory to write each mode shape to as an animated ParaView series (``mode_01.pvd``, ...:
    the beam, and the lattice of a model with surfaces, over one period)."""
    from .beam import natural_modes

    kwargs = {} if n_elements is None else {"n_elements": n_elements}
    model = _case(name, **kwargs)
    modes = natural_modes(model.beam, n_modes=n_modes)
    omega = np.asarray(modes.omega_rad_s)
    labels = list(modes.labels) if modes.labels is not None else [""] * len(omega)
    out = {"case": name, "omega_rad_s": [float(w) for w in omega],
           "frequency_hz": [float(w / (2 * np.pi)) for w in omega], "labels": labels,
           "n_elements": int(model.beam.n_elements)}
    if vtk:
        from .io import write_mode_series

        _log(f"writing the mode shapes to {vtk}")
        width = max(2, len(str(len(omega))))
        out["vtk_files"] = [str(write_mode_series(vtk, model, modes.shapes[k],
                                                  name=f"mode_{k + 1:0{width}d}"))
                            for k in range(len(omega))]
    return out


def cmd_modes(args) -> int:
    from .beam import free_dofs

    n_free = len(free_dofs(_case(args.case).beam))  # the model is built, nothing compiled yet
    if args.n_modes > n_free:
        args.parser.error(f"argument --n-modes: must be an integer in [1, {n_free}] (the free "
                          f"DOFs of '{args.case}'); got {args.n_modes}.")
    res = modes_result(args.case, args.n_modes, vtk=args.vtk)

    def table(r):
        print(f"natural modes of '{r['case']}' (reference state)")
        print(f"{'#':>3} {'omega [rad/s]':>14} {'f [Hz]':>10}  label")
        for i, (w, f, lab) in enumerate(zip(r["omega_rad_s"], r["frequency_hz"], r["labels"],
                                            strict=True)):
            print(f"{i + 1:>3} {w:>14.4f} {f:>10.4f}  {lab}")
        for file in r.get("vtk_files", []):
            print(f"  mode shape series: {file}")

    _emit(res, args.json, table)
    return 0


def aero_result(name: str, alpha_deg: float, u_inf: float | None = None) -> dict:
    """Steady rigid aerodynamics (VLM, horseshoe wakes) of a built-in case at ``alpha_deg``."""
    import jax.numpy as jnp

    from .beam import reference_state
    from .coupled import lattice
    from .uvlm import steady_aero

    model = _case(name)
    speed = _speed(name, u_inf, 30.0)
    surfaces, _ = lattice(model, reference_state(model.beam))
    res = steady_aero(surfaces, jnp.asarray(speed), jnp.deg2rad(jnp.asarray(alpha_deg)),
                      model.rho, core_radius=model.core_radius)
    names = [s.name for s in surfaces]
    mirror = any(s.mirror for s in surfaces)
    return {"case": name, "alpha_deg": float(alpha_deg), "u_inf_m_s": speed,
            "rho_kg_m3": float(model.rho), "reference_area_m2": float(res.reference_area),
            "mirror_image": bool(mirror), "cl": float(res.cl), "cdi": float(res.cdi),
            "lift_n": float(res.lift_n), "drag_n": float(res.drag_n),
            "surfaces": {n: {"lift_n": float(lf), "drag_n": float(dr)} for n, lf, dr in
                         zip(names, np.asarray(res.surface_lift_n),
                             np.asarray(res.surface_drag_n), strict=True)}}


def cmd_aero(args) -> int:
    res = aero_result(args.case, args.alpha_deg, args.u_inf)

    def table(r):
        note = " (with its mirror image: whole-wing coefficients)" if r["mirror_image"] else ""
        print(f"steady rigid aerodynamics of '{r['case']}' at alpha = {r['alpha_deg']} deg, "
              f"U = {r['u_inf_m_s']} m/s, rho = {r['rho_kg_m3']} kg/m^3{note}")
        print(f"  CL = {r['cl']:.5f}   CDi = {r['cdi']:.6f}   lift = {r['lift_n']:.3f} N   "
              f"induced drag = {r['drag_n']:.4f} N   S_ref = {r['reference_area_m2']:.3f} m^2")
        for n, v in r["surfaces"].items():
            print(f"  {n:<8} lift {v['lift_n']:10.3f} N   drag {v['drag_n']:9.4f} N")

    _emit(res, args.json, table)
    return 0


def trim_result(name: str, rigid: bool = False, u_inf: float | None = None, *,
                mesh: dict | None = None) -> dict:
    """Trimmed level flight of a built-in free-flying case (quasi-Newton trim, steady VLM);
    ``mesh``: the case builder's mesh options (e.g. ``n_wing``, ``m_chordwise``; default the
    case's own mesh)."""
    import jax.numpy as jnp

    from .coupled import trim, wing_summary

    model = _case(name)
    if not model.free_flying:
        raise SystemExit(f"jaxsharp: case '{name}' is a clamped wing; trim needs a free-flying "
                         "aircraft (e.g. hale).")
    if rigid or mesh:
        # rigid: the same aircraft with all stiffness x 1e3 (as the hale-rigid case)
        model = _case(name, **(mesh or {}), **({"stiffness_factor": 1e3} if rigid else {}))
    speed = _speed(name, u_inf, 30.0)
    _log(f"trimming '{name}'{' (rigid)' if rigid else ''} at {speed} m/s "
         "(the first call compiles, ~30-60 s)")
    t0 = time.perf_counter()
    sol = trim(model, jnp.asarray(speed), throw=False)
    converged = bool(sol.converged)
    _log(f"trim: {int(sol.n_steps)} Newton steps, residual {float(sol.residual_norm):.2e}, "
         f"{time.perf_counter() - t0:.1f} s")
    if not converged:
        raise SystemExit(f"jaxsharp: trim of '{name}' at {speed} m/s did not converge (result "
                         f"{int(sol.result)}, residual max-norm {float(sol.residual_norm):.3e}).")
    out = {"case": name, "rigid": bool(rigid), "u_inf_m_s": speed,
           "alpha_deg": float(np.rad2deg(float(sol.alpha))),
           "elevator_deg": float(np.rad2deg(float(sol.elevator))),
           "thrust_n": float(sol.thrust), "lift_n": float(sol.lift_n),
           "drag_n": float(sol.drag_n), "residual": float(sol.residual_norm),
           "newton_steps": int(sol.n_steps)}
    try:
        w = wing_summary(model, sol)
    except ValueError:
        return out
    out.update({"tip_deflection_m": float(w.tip_deflection),
                "tip_height_m": float(w.tip_height),
                "inward_tip_displacement_m": float(w.inward_tip_displacement),
                "root_bending_moment_n_m": float(w.root_bending_moment),
                "root_element_bending_moment_n_m": float(w.root_element_bending_moment)})
    return out


def cmd_trim(args) -> int:
    res = trim_result(args.case, args.rigid, args.u_inf)

    def table(r):
        print(f"trimmed level flight of '{r['case']}'{' (rigid)' if r['rigid'] else ''} at "
              f"U = {r['u_inf_m_s']} m/s")
        rows = [("angle of attack", "alpha_deg", "deg"), ("elevator", "elevator_deg", "deg"),
                ("thrust per propeller", "thrust_n", "N"), ("lift", "lift_n", "N"),
                ("induced drag", "drag_n", "N"),
                ("tip deflection", "tip_deflection_m", "m"),
                ("tip height above root", "tip_height_m", "m"),
                ("inward tip displacement", "inward_tip_displacement_m", "m"),
                ("root bending moment", "root_bending_moment_n_m", "N m"),
                ("  at root element mid", "root_element_bending_moment_n_m", "N m"),
                ("residual (max-norm)", "residual", "")]
        for label, key, unit in rows:
            if key in r:
                print(f"  {label:<24} {r[key]:>12.5g} {unit}")

    _emit(res, args.json, table)
    return 0


def simulate_result(name: str, *, u_inf: float = 25.0, alpha_deg: float = 1.0,
                    duration: float = 2.0, m_chordwise: int = 8, n_elements: int = 8,
                    gust_amplitude: float = 0.0, gust_length: float = 10.0,
                    twist_rate: float = 0.0, elevator_doublet_deg: float = 0.0,
                    out: str | None = None, plot: str | None = None,
                    chunk: int = 40, vtk: str | None = None) -> dict:
    """Nonlinear coupled time march of a clamped built-in wing (UVLM + Newmark beam, weak
    coupling, prescribed wake of 12 chords, U dt = c / m_chordwise) from its undeformed shape
    with the steady wake: an optional vertical 1-cos gust (amplitude m/s, length m, front at
    the leading edge at t = 0) and an optional tip twist-rate perturbation (rad/s). The march
    runs in chunks of ``chunk`` steps of one compiled program (progress on stderr). A
    free-flying case goes to :func:`simulate_aircraft_result` (``n_elements`` = wing
    elements)."""
    import jax.numpy as jnp

    from .coupled import CoupledSystem, Weak, freestream_a, panel_dt
    from .gust import OneMinusCosine

    model = _case(name)
    if u_inf <= 0 or duration <= 0:
        raise SystemExit("jaxsharp: --u-inf and --time must be > 0.")
    if model.free_flying:
        return simulate_aircraft_result(
            name, u_inf=u_inf, duration=duration, m_chordwise=m_chordwise,
            n_wing=n_elements, gust_amplitude=gust_amplitude, gust_length=gust_length,
            elevator_doublet_deg=elevator_doublet_deg, out=out, plot=plot, chunk=chunk,
            vtk=vtk)
    model = _case(name, n_elements=n_elements, m_chordwise=m_chordwise)
    dt = float(panel_dt(model, u_inf))
    n_steps = max(int(round(duration / dt)), 1)
    n_chunks = -(-n_steps // chunk)
    system = CoupledSystem(model, dt, u_inf_a=freestream_a(jnp.asarray(u_inf),
                                                           jnp.deg2rad(alpha_deg)),
                           coupling=Weak(), m_wake=12 * m_chordwise)
    field = None
    if gust_amplitude:
        x_le = float(np.min(np.asarray(model.surfaces[0].offsets_a)[..., 0]))
        field = OneMinusCosine(gust_amplitude, gust_length, front_g=(x_le, 0.0, 0.0),
                               convection_speed=u_inf)
    s_span = model.beam.node_positions_a[:, 1]
    q_dot = jnp.zeros((model.beam.n_nodes, 6)).at[:, 4].set(
        twist_rate * s_span / jnp.max(s_span))
    _log(f"simulate '{name}': U = {u_inf} m/s, alpha = {alpha_deg} deg, dt = {dt:.4g} s, "
         f"{n_chunks * chunk} steps (the first chunk compiles, ~1-3 min)")
    state = system.init(q_dot=q_dot, gust=field)
    hist = _march_in_chunks(system, state, n_chunks, chunk, gust=field)
    result = {"case": name, "u_inf_m_s": u_inf, "alpha_deg": alpha_deg, "dt_s": dt,
              "n_steps": int(len(hist["time"])),
              "tip_deflection_m": {"final": float(hist["tip_deflection"][-1]),
                                   "max": float(hist["tip_deflection"].max()),
                                   "min": float(hist["tip_deflection"].min())},
              "tip_twist_deg_final": float(np.rad2deg(hist["q"][-1, -1, 4])),
              "root_bending_moment_n_m_max": float(np.abs(hist["root_moment_b"][:, 1]).max()),
              "lift_n_final": float(hist["lift"][-1])}
    panels = [(hist["tip_deflection"], "tip deflection (m)"),
              (np.rad2deg(hist["q"][:, -1, 4]), "tip twist (deg)"),
              (hist["root_moment_b"][:, 1], "root bending (N m)")]
    _save_and_plot(result, hist, out, plot, panels, f"{name}: U = {u_inf} m/s")
    _write_vtk(result, model, hist, vtk)
    return result


def _save_and_plot(result: dict, hist: dict, out, plot, panels, title) -> None:
    """Write the histories to ``out`` (.npz) and ``panels`` [(values, label)] against time to
    ``plot`` (.png) when given, recording the file names in ``result``."""
    if out:
        np.savez(out, **hist)
        result["histories_file"] = out
    if plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(len(panels), 1, figsize=(7, 2.2 * len(panels) + 0.4),
                                 sharex=True)
        for ax, (values, label) in zip(axes, panels, strict=True):
            ax.plot(hist["time"], values)
            ax.set_ylabel(label)
        axes[-1].set_xlabel("time (s)")
        fig.suptitle(title)
        fig.savefig(plot, dpi=100)
        plt.close(fig)
        result["plot_file"] = plot


def _write_vtk(result: dict, model, hist: dict, directory) -> None:
    """ParaView series of a march's histories in ``directory`` (``march.pvd``: the deformed
    lattice and the beam with its internal loads at every step), recorded in ``result``."""
    if not directory:
        return
    import types

    from .io import history_frames, write_series

    _log(f"writing the ParaView series to {directory}")
    frames, times = history_frames(model, types.SimpleNamespace(**hist))
    result["vtk_file"] = str(write_series(directory, frames, times, name="march"))


def _march_in_chunks(system, state, n_chunks, chunk, *, controls=None, gust=None):
    """:func:`jaxsharp.coupled.simulate` of ``chunk`` steps ``n_chunks`` times, each from the
    last one's final state (one compiled program), with a progress bar on stderr; the outputs
    as numpy histories. ``controls`` (n_chunks chunk, c) rad: the open-loop control history
    (None: held). Stops with a clear message when a step fails."""
    from .coupled import Inputs, simulate

    outs, t0 = [], time.perf_counter()
    for k in range(n_chunks):
        inputs = None if controls is None else Inputs(controls=controls[k * chunk:
                                                                  (k + 1) * chunk])
        sol = simulate(system, state, chunk, inputs=inputs, gust=gust, throw=False)
        state = sol.final
        outs.append(jax_to_numpy(sol.outputs))
        failed = int(np.max(outs[-1]["newton_result"]))
        _log(f"  [{'#' * (20 * (k + 1) // n_chunks):<20}] {k + 1}/{n_chunks} chunks, "
             f"t = {float(outs[-1]['time'][-1]):.3f} s, {time.perf_counter() - t0:.1f} s")
        if failed:
            raise SystemExit(f"jaxsharp: the march failed at t <= {outs[-1]['time'][-1]:.3f} "
                             "s (beam Newton or non-finite loads); reduce --time or the input.")
    return {key: np.concatenate([o[key] for o in outs]) for key in outs[0]}


def simulate_aircraft_result(name: str, *, u_inf: float | None = None, duration: float = 4.0,
                             m_chordwise: int = 4, n_wing: int = 16,
                             gust_amplitude: float = 0.0, gust_length: float = 40.0,
                             elevator_doublet_deg: float = 1.0, doublet_start: float = 0.5,
                             doublet_duration: float = 1.0, n_subiterations: int = 2,
                             out: str | None = None, plot: str | None = None,
                             chunk: int = 40, vtk: str | None = None) -> dict:
    """Nonlinear time march of a free-flying built-in aircraft from trimmed level flight at
    ``u_inf`` (default the case's speed): trim, then the strongly coupled march (relaxed
    sub-iterations, closed prescribed wake of 10 chords, U dt = c / m_chordwise) with an
    elevator doublet (deg; + is trailing edge down, first half +) and/or a vertical 1-cos gust
    (amplitude m/s, length m) standing in the air ahead of the nose at t = 0. Histories
    (flight path, attitude, velocities, tip deflection, root moment) are in the outputs."""
    import jax.numpy as jnp

    from .cases import HALE_SPEED
    from .coupled import CoupledSystem, Strong, Weak, doublet, panel_dt, trim
    from .gust import OneMinusCosine

    u_inf = _speed(name, u_inf, HALE_SPEED)
    sizes = {"n_wing": n_wing, "n_tail": max(2, 2 * (n_wing // 8)),
             "n_fin": max(1, n_wing // 8), "n_fuselage": max(2, n_wing // 4),
             "m_chordwise": m_chordwise}
    try:
        model = _case(name, **sizes)
    except ValueError as err:
        raise SystemExit(f"jaxsharp: {err}") from None
    dt = float(panel_dt(model, u_inf))
    n_steps = max(int(round(duration / dt)), 1)
    n_chunks = -(-n_steps // chunk)
    _log(f"simulate '{name}': trim at U = {u_inf} m/s (compiles, ~1 min)")
    sol = trim(model, jnp.asarray(u_inf))
    if int(sol.result) != 0:
        raise SystemExit(f"jaxsharp: '{name}' does not trim at {u_inf} m/s (result "
                         f"{int(sol.result)}, residual {float(sol.residual_norm):.2e}).")
    system = CoupledSystem(model, dt, coupling=Strong(n_subiterations) if n_subiterations
                           else Weak(), m_wake=10 * m_chordwise)
    field = None
    if gust_amplitude:
        x_nose = float(np.min(np.asarray(model.surfaces[0].offsets_a)[..., 0]))
        field = OneMinusCosine(gust_amplitude, gust_length, front_g=(x_nose - 1.0, 0.0, 0.0),
                               convection_speed=0.0)
    k = model.control_names.index("elevator")
    t_next = dt * np.arange(1, n_chunks * chunk + 1)
    controls = jnp.broadcast_to(sol.controls, (len(t_next), model.n_controls)).at[:, k].add(
        doublet(t_next, np.deg2rad(elevator_doublet_deg), doublet_start, doublet_duration))
    _log(f"  alpha {np.rad2deg(float(sol.alpha)):.3f} deg, elevator "
         f"{np.rad2deg(float(sol.elevator)):.3f} deg; march dt = {dt:.4g} s, "
         f"{n_chunks * chunk} steps (the first chunk compiles, ~2-4 min)")
    state = system.init_trimmed(sol, u_inf)  # holds the trim thrust
    hist = _march_in_chunks(system, state, n_chunks, chunk, controls=controls, gust=field)
    pitch = np.rad2deg(hist["euler"][:, 1])
    result = {"case": name, "u_inf_m_s": u_inf, "dt_s": dt, "n_steps": int(len(hist["time"])),
              "alpha_deg": float(np.rad2deg(sol.alpha)),
              "elevator_doublet_deg": elevator_doublet_deg,
              "gust_amplitude_m_s": gust_amplitude,
              "pitch_deg": {"trim": float(np.rad2deg(sol.alpha)), "max": float(pitch.max()),
                            "min": float(pitch.min()), "final": float(pitch[-1])},
              "altitude_change_m_final": float(hist["position_g"][-1, 2]),
              "pitch_rate_deg_s_max": float(np.rad2deg(np.abs(hist["w_a"][:, 1]).max())),
              "tip_deflection_m": {"final": float(hist["tip_deflection"][-1]),
                                   "max": float(hist["tip_deflection"].max()),
                                   "min": float(hist["tip_deflection"].min())},
              "root_bending_moment_n_m_max": float(np.abs(hist["root_moment_b"][:, 1]).max()),
              "coupling_residual_m_max": float(hist["coupling_change"].max())}
    panels = [(np.rad2deg(hist["controls"][:, k]), "elevator (deg)"), (pitch, "pitch (deg)"),
              (hist["position_g"][:, 2], "altitude change (m)"),
              (hist["tip_deflection"], "tip deflection (m)")]
    _save_and_plot(result, hist, out, plot, panels, f"{name}: U = {u_inf} m/s")
    _write_vtk(result, model, hist, vtk)
    return result


def jax_to_numpy(tree) -> dict:
    """Outputs module -> dict of numpy arrays (field name -> array)."""
    import dataclasses

    return {f.name: np.asarray(getattr(tree, f.name)) for f in dataclasses.fields(tree)}


def cmd_simulate(args) -> int:
    aircraft = _is_aircraft(args.case)  # options that do not fit the case: _check_simulate

    def pick(value, wing, plane):
        return value if value is not None else (plane if aircraft else wing)

    if aircraft:
        res = simulate_aircraft_result(
            args.case, u_inf=args.u_inf, duration=pick(args.time, 2.0, 4.0),
            m_chordwise=pick(args.m_chordwise, 8, 4), n_wing=pick(args.n_elements, 8, 16),
            gust_amplitude=args.gust_amplitude, gust_length=pick(args.gust_length, 10.0, 40.0),
            elevator_doublet_deg=pick(args.elevator_doublet_deg, 0.0, 1.0),
            out=args.out, plot=args.plot, vtk=args.vtk)
    else:
        res = simulate_result(args.case, u_inf=_speed(args.case, args.u_inf, 25.0),
                              alpha_deg=pick(args.alpha_deg, 1.0, None),
                              duration=pick(args.time, 2.0, 4.0),
                              m_chordwise=pick(args.m_chordwise, 8, 4),
                              n_elements=pick(args.n_elements, 8, 16),
                              gust_amplitude=args.gust_amplitude,
                              gust_length=pick(args.gust_length, 10.0, 40.0),
                              twist_rate=pick(args.twist_rate, 0.0, None), out=args.out,
                              plot=args.plot, vtk=args.vtk)

    def table(r):
        d = r["tip_deflection_m"]
        if "pitch_deg" in r:
            p = r["pitch_deg"]
            print(f"time march of '{r['case']}' from trim at U = {r['u_inf_m_s']} m/s (alpha "
                  f"{r['alpha_deg']:.3f} deg): {r['n_steps']} steps of {r['dt_s']:.4g} s, "
                  f"elevator doublet {r['elevator_doublet_deg']} deg, gust "
                  f"{r['gust_amplitude_m_s']} m/s")
            print(f"  pitch trim / max / min / final    {p['trim']:.3f} / {p['max']:.3f} / "
                  f"{p['min']:.3f} / {p['final']:.3f} deg")
            print(f"  max |pitch rate|                  {r['pitch_rate_deg_s_max']:.3f} deg/s")
            print(f"  altitude change (final)           {r['altitude_change_m_final']:.3f} m")
        else:
            print(f"time march of '{r['case']}' at U = {r['u_inf_m_s']} m/s, alpha = "
                  f"{r['alpha_deg']} deg: {r['n_steps']} steps of {r['dt_s']:.4g} s")
        print(f"  tip deflection final / max / min  {d['final']:.4f} / {d['max']:.4f} / "
              f"{d['min']:.4f} m")
        if "tip_twist_deg_final" in r:
            print(f"  tip twist (final)                 {r['tip_twist_deg_final']:.4f} deg")
        print(f"  max |root bending moment|         {r['root_bending_moment_n_m_max']:.2f} N m")
        if "lift_n_final" in r:
            print(f"  lift (final)                      {r['lift_n_final']:.2f} N")
        for key in ("histories_file", "plot_file", "vtk_file"):
            if key in r:
                print(f"  {key.replace('_', ' ')}: {r[key]}")

    _emit(res, args.json, table)
    return 0


def stability_result(name: str, rigid: bool = False, *, u_inf: float | None = None,
                     n_wing: int = 16, n_tail: int = 4, n_fin: int = 2, n_fuselage: int = 5,
                     m_chordwise: int = 4, wake_chords: float = 15.0,
                     n_modes: int | None = None, max_rad_s: float = 60.0,
                     check_equilibrium: bool = True, vtk: str | None = None,
                     vtk_elastic: int = VTK_ELASTIC_MODES) -> dict:
    """Open-loop stability of a built-in free-flying aircraft, trimmed in level flight: the
    coupled UVLM + beam + rigid-body step linearized about trim (frozen wake of ``wake_chords``
    chords, U dt = one chordwise panel), eigenvalues with flight-mode labels. A reduced mesh by
    default (``n_wing`` etc. as in :func:`jaxsharp.cases.hale`); ``eigenvalues`` lists those
    with ``|s| <= max_rad_s`` (1/s), least stable first.

    ``vtk``: a directory to write mode shapes to as animated ParaView series
    (:func:`_write_stability_vtk`): each flight mode of ``flight_modes`` (``short_period.pvd``,
    ...) and the ``vtk_elastic`` lowest-frequency oscillatory aeroelastic modes with ``|s| <=
    max_rad_s`` (``elastic_01.pvd``, ...); ``vtk_files`` and ``vtk_modes`` list them."""
    import jax.numpy as jnp

    from .coupled import panel_dt, trim
    from .linear import aircraft_stability

    model = _case(name)
    if not model.free_flying:
        raise SystemExit(f"jaxsharp: case '{name}' is a clamped wing; stability needs a "
                         "free-flying aircraft (e.g. hale); for wings use 'jaxsharp flutter'.")
    mesh = {"n_wing": n_wing, "n_tail": n_tail, "n_fin": n_fin, "n_fuselage": n_fuselage,
            "m_chordwise": m_chordwise}
    try:
        # --rigid: the same aircraft with all stiffness x 1e3 (as the hale-rigid case)
        model = _case(name, **mesh, **({"stiffness_factor": 1e3} if rigid else {}))
    except (TypeError, ValueError) as err:
        raise SystemExit(f"jaxsharp: cannot build '{name}' with this mesh: {err}") from None
    speed = _speed(name, u_inf, 30.0)
    m_wake = max(int(round(wake_chords * m_chordwise)), 2)
    _log(f"stability of '{name}'{' (rigid)' if rigid else ''} at {speed} m/s: trim, then "
         f"linearize (frozen wake of {m_wake} rows; the first call compiles, ~1-4 min)")
    t0 = time.perf_counter()
    sol = trim(model, jnp.asarray(speed), throw=False)
    if not bool(sol.converged):
        raise SystemExit(f"jaxsharp: trim of '{name}' at {speed} m/s did not converge (result "
                         f"{int(sol.result)}, residual max-norm {float(sol.residual_norm):.3e}).")
    _log(f"trim: alpha {np.rad2deg(float(sol.alpha)):.3f} deg, {time.perf_counter() - t0:.1f} s")
    t0 = time.perf_counter()
    lin = _linearize_at_trim(model, sol, speed, m_wake, panel_dt(model, speed))
    n_states = int(lin.n_states)
    res = [float(r) for r in np.asarray(lin.equilibrium_residual())] if check_equilibrium \
        else None
    _log(f"linearization: {n_states} states, {time.perf_counter() - t0:.1f} s"
         + (f"; equilibrium residual {res[0]:.2e} (structure, rigid body), {res[1]:.2e} m^2/s "
            "(circulation)" if res else ""))
    t0 = time.perf_counter()
    eig = aircraft_stability(lin, n_modes=n_modes)
    _log(f"eigenvalues: {len(eig.s)} ({'dense' if n_modes is None else 'shift-invert'}), "
         f"{time.perf_counter() - t0:.1f} s")
    s = np.asarray(eig.s)
    keep = [i for i in range(len(s)) if abs(s[i]) <= max_rad_s]
    eigs = [{"re": float(s[i].real), "im": float(s[i].imag), "label": eig.labels[i]}
            for i in keep]
    modes, mode_index = {}, {}
    for i, e in zip(keep, eigs, strict=True):  # the least stable of each flight-mode label,
        # upper half plane
        if e["label"] not in ("aeroelastic", "neutral") and e["im"] >= 0.0:
            modes.setdefault(e["label"], {"re": e["re"], "im": e["im"]})
            mode_index.setdefault(e["label"], i)
    unstable = [e for e in eigs if e["re"] > 1e-6]
    out = {"case": name, "rigid": bool(rigid), "u_inf_m_s": speed, "n_states": n_states,
           "dt_s": float(lin.dt), "m_wake": m_wake, "mesh": mesh,
           "alpha_deg": float(np.rad2deg(float(sol.alpha))),
           "elevator_deg": float(np.rad2deg(float(sol.elevator))),
           "thrust_n": float(sol.thrust), "equilibrium_residual": res,
           "n_eigenvalues": int(len(s)), "max_rad_s": max_rad_s, "eigenvalues": eigs,
           "flight_modes": modes, "n_unstable": len(unstable)}
    if vtk:
        elastic = sorted((i for i in keep if eig.labels[i] == "aeroelastic" and s[i].imag > 0.0),
                         key=lambda i: s[i].imag)[:vtk_elastic]
        picks = [(lab.replace(" ", "_"), i) for lab, i in mode_index.items()
                 if lab != "unresolved"]
        width = max(2, len(str(len(elastic))))
        picks += [(f"elastic_{k + 1:0{width}d}", i) for k, i in enumerate(elastic)]
        _log(f"writing {len(picks)} mode shapes to {vtk}")
        out["vtk_modes"] = _write_stability_vtk(vtk, model, lin, eig, picks)
        out["vtk_files"] = [m["file"] for m in out["vtk_modes"]]
    return out


def _write_stability_vtk(directory, model, lin, eig, picks) -> list[dict]:
    """Write the eigenvectors ``picks`` (``(name, index into eig)``) of the trimmed aircraft's
    linear model ``lin`` as animated ParaView series ``directory/<name>.pvd``
    (:func:`jaxsharp.io.write_mode_series`: beam and lattice over one period about the trimmed
    shape and control deflections, the deformation of :func:`jaxsharp.io.eigenvector_shape`
    and the rigid-body motion of :func:`jaxsharp.io.eigenvector_rigid_motion`, coordinates in
    the trimmed body frame; the default amplitude: the largest nodal displacement 10 % of the
    beam's largest extent, the span, to first order). Returns ``[{"label", "re", "im",
    "file"}]``."""
    from .io import eigenvector_rigid_motion, eigenvector_shape, write_mode_series

    system, trimmed = lin.statespace, lin.state.coupled
    q, controls = np.asarray(trimmed.beam.q), np.asarray(trimmed.controls)
    s = np.asarray(eig.s)
    vectors = np.asarray(eig.vectors)
    out = []
    for file_name, i in picks:
        shape = eigenvector_shape(system, model, vectors[:, i])
        motion = eigenvector_rigid_motion(system, vectors[:, i], s[i])
        path = write_mode_series(directory, model, shape, name=file_name, q=q,
                                 controls=controls, rigid_motion=motion)
        out.append({"label": eig.labels[i], "re": float(s[i].real), "im": float(s[i].imag),
                    "file": str(path)})
    return out


def cmd_stability(args) -> int:
    res = stability_result(args.case, args.rigid, u_inf=args.u_inf, n_wing=args.n_wing,
                           n_tail=args.n_tail, n_fin=args.n_fin, n_fuselage=args.n_fuselage,
                           m_chordwise=args.m_chordwise, wake_chords=args.wake_chords,
                           n_modes=args.n_modes, max_rad_s=args.max_rad_s,
                           check_equilibrium=not args.no_equilibrium_check, vtk=args.vtk,
                           vtk_elastic=(VTK_ELASTIC_MODES if args.vtk_elastic is None
                                        else args.vtk_elastic))

    def table(r):
        print(f"open-loop stability of '{r['case']}'{' (rigid)' if r['rigid'] else ''} trimmed "
              f"at U = {r['u_inf_m_s']} m/s (alpha {r['alpha_deg']:.3f} deg): {r['n_states']} "
              f"states, dt = {r['dt_s']:.4g} s")
        print(f"{'re (1/s)':>12} {'im (rad/s)':>12}  label")
        for e in r["eigenvalues"]:
            if e["label"] != "aeroelastic" or abs(complex(e["re"], e["im"])) < 15.0:
                print(f"{e['re']:12.5f} {e['im']:12.5f}  {e['label']}")
        print(f"{r['n_unstable']} unstable eigenvalue(s) with |s| <= {r['max_rad_s']} 1/s")
        for m in r.get("vtk_modes", []):
            print(f"  {m['label']} ({m['re']:.5f} {m['im']:+.5f}i 1/s) mode shape series: "
                  f"{m['file']}")

    _emit(res, args.json, table)
    return 0


# each wing's default sweep brackets its reference flutter speed (Patil 32.2 m/s, Goland 137-166
# m/s, Pazy's undeformed wing 67.3 m/s by Nastran, tests/data/pazy_references.json)
_FLUTTER_SPEEDS = {"patil-wing": (20.0, 44.0, 4.0), "goland-wing": (100.0, 200.0, 10.0),
                   "pazy-wing": (40.0, 90.0, 5.0)}


def flutter_result(name: str, *, u_min: float | None = None, u_max: float | None = None,
                   u_step: float | None = None, n_elements: int = 8, m_chordwise: int = 8,
                   wake_chords: float = 12.0, alpha_deg: float | None = None) -> dict:
    """Flutter and divergence of a built-in clamped wing by :func:`jaxsharp.linear.wing_flutter`
    (coupled UVLM + beam step linearized about the undeformed wing at zero incidence at every
    speed of the sweep, or with ``alpha_deg`` about its static aeroelastic equilibrium at that
    incidence, solved at each speed; every crossing checked for convergence in the time step,
    the branch named by its structural content); divergence from the steady aeroelastic
    eigenproblem of the undeformed wing (:func:`jaxsharp.coupled.static_divergence_speed`:
    exact, whether or not the sweep reaches it). Coarse by default; refine with
    ``n_elements``, ``m_chordwise``, ``u_step``."""
    from .coupled import static_divergence_speed
    from .linear import wing_flutter

    model = _case(name)
    if model.free_flying:
        raise SystemExit(f"jaxsharp: case '{name}' is a free-flying aircraft; flutter sweeps "
                         "clamped wings (e.g. patil-wing); for aircraft use 'jaxsharp "
                         "stability'.")
    lo, hi, step = _FLUTTER_SPEEDS.get(name, (10.0, 60.0, 5.0))
    lo, hi, step = (lo if u_min is None else u_min), (hi if u_max is None else u_max), \
        (step if u_step is None else u_step)
    if not 0 < lo < hi or step <= 0:
        raise SystemExit("jaxsharp: need 0 < --u-min < --u-max and --u-step > 0.")
    speeds = np.arange(lo, hi + 0.5 * step, step)
    model = _case(name, n_elements=n_elements, m_chordwise=m_chordwise)
    _log(f"flutter of '{name}': {len(speeds)} speeds {lo:g}..{hi:g} m/s, {n_elements} "
         f"elements, M = {m_chordwise} (the first speed compiles, ~1-2 min)")
    t0 = time.perf_counter()
    alpha = None if alpha_deg is None else float(np.deg2rad(alpha_deg))
    try:
        res = wing_flutter(model, speeds, wake_chords=wake_chords, alpha=alpha, log=_log)
    except RuntimeError as e:  # no static equilibrium at a speed of the sweep
        raise SystemExit(f"jaxsharp: {e}") from None
    u_div = static_divergence_speed(model)
    deformed = {}
    if alpha is not None:  # the tip's static displacement (m) at each speed
        from .beam import reference_state

        tip0 = np.asarray(reference_state(model.beam))[-1, :3]
        deformed = {"static_tip_displacement_m": [
            [float(x) for x in np.asarray(q)[-1, :3] - tip0] for q in res.equilibria]}
    return {"case": name, "n_elements": n_elements, "m_chordwise": m_chordwise,
            "alpha_deg": alpha_deg, **deformed,
            "m_wake": res.m_wake, "n_states": res.n_states,
            "speeds_m_s": [float(v) for v in speeds],
            "flutter_speed_m_s": res.flutter_speed_m_s,
            "flutter_frequency_rad_s": res.flutter_frequency_rad_s,
            "flutter_branch": res.flutter_branch,
            "flutter_content": res.flutter_content,
            "flutter_frequency_change_with_dt": res.flutter_frequency_change,
            "flutter_speed_half_dt_m_s": res.flutter_speed_fine_dt_m_s,
            "divergence_speed_m_s": u_div if np.isfinite(u_div) else None,
            "divergence_speed_in_sweep_m_s": res.divergence_speed_m_s,
            "left_out": list(res.left_out),
            "resolution_check": {"dt_factor": res.check_dt_factor,
                                 "tolerance": res.resolution_tol},
            "max_real_part_1_s": [float(np.nanmax(r.real)) for r in res.eigenvalues],
            "wall_time_s": time.perf_counter() - t0}


def cmd_flutter(args) -> int:
    res = flutter_result(args.case, u_min=args.u_min, u_max=args.u_max, u_step=args.u_step,
                         n_elements=args.n_elements, m_chordwise=args.m_chordwise,
                         wake_chords=args.wake_chords, alpha_deg=args.alpha_deg)

    def table(r):
        def fmt(x, unit):
            return "none in the sweep" if x is None else f"{x:.3f} {unit}"

        shape = ("undeformed" if r["alpha_deg"] is None else
                 f"deformed at alpha = {r['alpha_deg']:g} deg")
        print(f"flutter of '{r['case']}' ({shape}; {r['n_elements']} elements, M = "
              f"{r['m_chordwise']}, speeds {r['speeds_m_s'][0]:g}..{r['speeds_m_s'][-1]:g} m/s)")
        print(f"  flutter speed      {fmt(r['flutter_speed_m_s'], 'm/s')}")
        print(f"  flutter frequency  {fmt(r['flutter_frequency_rad_s'], 'rad/s')}")
        if r["flutter_content"] is not None:
            kinds = ", ".join(f"{k} {100 * v:.0f} %" for k, v in
                              sorted(r["flutter_content"]["kinds"].items(), key=lambda kv: -kv[1])
                              if v >= 0.01)
            print(f"  fluttering branch  {r['flutter_branch']} ({kinds})")
        print(f"  divergence speed   {fmt(r['divergence_speed_m_s'], 'm/s')}")
        for lo in r["left_out"]:
            print(f"  left out: {lo['speed_m_s']:.2f} m/s, {lo['frequency_rad_s']:.1f} rad/s: "
                  f"{lo['reason']}")

    _emit(res, args.json, table)
    return 0


# gust encounters (jaxsharp.encounter): the linear model of the trimmed aircraft by default

MAX_LINEAR_GUST_RATIO = 0.1  # w / U: the linear model's range (beyond: --nonlinear)
_GUST_SENSORS = ("root_bending_moment", "root_bending_moment_port", "tip_deflection",
                 "pitch_rate", "vertical_velocity_g", "load_factor", "altitude", "pitch")


def _linearize_at_trim(model, sol, speed, m_wake, dt):
    """The :class:`jaxsharp.linear.SystemLinearization` of the trimmed aircraft (trim solution
    ``sol`` at ``speed`` m/s): the strongly coupled step, frozen wake of ``m_wake`` rows, time
    step ``dt`` s. The gust inputs and the element loads are always linearized, as
    :func:`jaxsharp.linear.linearize_trimmed_aircraft` and
    :func:`jaxsharp.encounter.linear_gust_model` do: one compiled program for the stability
    and gust commands and those recipes (and the persistent compilation cache)."""
    from .coupled import CoupledSystem, Strong
    from .linear import linearize_system
    from .uvlm import FrozenWake

    system = CoupledSystem(model, dt, wake=FrozenWake(), coupling=Strong(1), m_wake=m_wake)
    return linearize_system(system, system.init_trimmed(sol, speed), gust=True,
                            internal_loads=True)


def _gust_case(name, mesh, speed, wake_chords):
    """(model, trim solution, m_wake, dt) of a free-flying case for the gust commands."""
    import jax.numpy as jnp

    from .coupled import panel_dt, trim

    try:
        model = _case(name, **mesh)
    except (TypeError, ValueError) as err:
        raise SystemExit(f"jaxsharp: cannot build '{name}' with this mesh: {err}") from None
    t0 = time.perf_counter()
    sol = trim(model, jnp.asarray(speed), throw=False)
    if not bool(sol.converged):
        raise SystemExit(f"jaxsharp: trim of '{name}' at {speed} m/s did not converge (result "
                         f"{int(sol.result)}, residual max-norm {float(sol.residual_norm):.3e}).")
    _log(f"trim: alpha {np.rad2deg(float(sol.alpha)):.3f} deg, {time.perf_counter() - t0:.1f} s")
    m_wake = max(int(round(wake_chords * mesh["m_chordwise"])), 2)
    return model, sol, m_wake, float(panel_dt(model, speed))


def _sweep_setup(name, lengths, intensity, u_inf, duration, mesh, wake_chords, message):
    """(lengths grid, speed, intensity, model, linear gust model, n_steps, dt) of the gust
    commands over several lengths (start, stop, step m); ``message(grid, speed, w)`` is
    logged first. Intensity default 0.01 U, duration (longest L + 12 m) / U + 3 s."""
    lo, hi, step = lengths
    grid = np.arange(lo, hi + 0.5 * step, step)
    speed = _speed(name, u_inf, 30.0)
    w = 0.01 * speed if intensity is None else float(intensity)
    duration = (grid.max() + 12.0) / speed + 3.0 if duration is None else float(duration)
    _log(message(grid, speed, w))
    model, sol, m_wake, dt = _gust_case(name, mesh, speed, wake_chords)
    g = _gust_model(model, sol, speed, m_wake, dt)
    return grid, speed, w, model, g, max(int(round(duration / dt)), 1), dt


def _gust_model(model, sol, speed, m_wake, dt):
    """The :class:`jaxsharp.encounter.LinearGustModel` of the trimmed aircraft."""
    from .encounter import gust_model_from_linearization

    t0 = time.perf_counter()
    lin = _linearize_at_trim(model, sol, speed, m_wake, dt)
    g = gust_model_from_linearization(lin.statespace, model, lin.state.coupled, speed)
    _log(f"linear gust model: {g.n_states} states, {len(g.inputs)} control inputs, "
         f"{g.b_gust.shape[1] // 3} gust points, {time.perf_counter() - t0:.1f} s")
    return g


def gust_result(name: str, *, length: float = 48.0, intensity: float | None = None,
                u_inf: float | None = None, darpa: bool = False, nonlinear: bool = False,
                duration: float | None = None, n_wing: int = 16, n_tail: int = 4,
                n_fin: int = 2, n_fuselage: int = 5, m_chordwise: int = 4,
                wake_chords: float = 15.0, out: str | None = None,
                plot: str | None = None, kp: float | None = None, ki: float = 0.0,
                kd: float = 0.0, tf: float = 0.0, sensor: str = "root_bending_moment",
                actuator: str = "aileron_sym") -> dict:
    """A 1-cos (or DARPA) gust encounter of a trimmed free-flying case: the linear model
    (:func:`jaxsharp.encounter.linear_encounter`) or the nonlinear coupled march
    (:func:`jaxsharp.encounter.nonlinear_encounter`, strong coupling, prescribed wake), peaks of
    the sensors' variations about trim. ``intensity`` default 0.01 U (the seed's); the DARPA
    gust spans the wing (32 m for hale); ``duration`` default (L + 12 m) / U + 3 s.

    ``kp`` (and ``ki``, ``kd``, derivative filter ``tf`` s): the closed loop, a PID
    (:class:`jaxsharp.control.PID`, Eq. 17, e = -dy) from ``sensor``'s variation to the control
    ``actuator`` (rad per sensor unit; positive deflection = trailing edge down), with the open
    loop beside it (linear model: :func:`jaxsharp.control.closed_loop_encounter`; nonlinear:
    :class:`jaxsharp.control.PIDController` in the march)."""
    import jax.numpy as jnp

    from .encounter import linear_encounter, nonlinear_encounter, one_minus_cosine, peak

    mesh = {"n_wing": n_wing, "n_tail": n_tail, "n_fin": n_fin, "n_fuselage": n_fuselage,
            "m_chordwise": m_chordwise}
    speed = _speed(name, u_inf, 30.0)
    w = 0.01 * speed if intensity is None else float(intensity)
    duration = (length + 12.0) / speed + 3.0 if duration is None else float(duration)
    _log(f"gust encounter of '{name}' at {speed} m/s: {'DARPA' if darpa else '1-cos'} "
         f"{length:g} m, {w:g} m/s, {'nonlinear march' if nonlinear else 'linear model'} "
         "(the first call compiles, minutes)")
    model, sol, m_wake, dt = _gust_case(name, mesh, speed, wake_chords)
    n_steps = max(int(round(duration / dt)), 1)
    width = _wing_span(model) if darpa else None
    t0 = time.perf_counter()
    closed = None
    if nonlinear:
        # the field placed as for the linear model: its front 1 m ahead of the aircraft
        g_place = _placement(model, sol, speed, dt, m_wake)
        field = one_minus_cosine(g_place, w, length, darpa_width=width)
        resp = nonlinear_encounter(model, sol, speed, field, n_steps, dt=dt, m_wake=m_wake,
                                   sensors=_GUST_SENSORS)
        if kp is not None:
            closed = nonlinear_encounter(model, sol, speed, field, n_steps, dt=dt,
                                         m_wake=m_wake, sensors=_GUST_SENSORS,
                                         controller=_pid_controller(model, kp, ki, kd, tf,
                                                                    sensor, actuator, dt))
        n_states = None
    else:
        g = _gust_model(model, sol, speed, m_wake, dt)
        field = one_minus_cosine(g, w, length, darpa_width=width)
        resp = linear_encounter(g, field, n_steps, sensors=_GUST_SENSORS)
        if kp is not None:
            from .control import PID, closed_loop_encounter

            closed = closed_loop_encounter(g, PID(kp, ki, kd, Tf=tf), (sensor,),
                                           (f"controls[{actuator}]",), field, n_steps,
                                           outputs=_GUST_SENSORS)
        n_states = g.n_states
    resp = type(resp)(*(jnp.asarray(x) for x in (resp.ts, resp.y, resp.y_op)), resp.commands,
                      resp.sensors)
    _log(f"encounter: {n_steps} steps, {time.perf_counter() - t0:.1f} s")

    def pk(s, kind="abs"):
        return float(peak(resp, s, kind=kind))

    y_op = dict(zip(resp.sensors, np.asarray(resp.y_op).tolist(), strict=True))
    result = {"case": name, "u_inf_m_s": speed, "length_m": float(length),
              "intensity_m_s": w, "darpa": bool(darpa), "darpa_width_m": width,
              "nonlinear": bool(nonlinear), "n_states": n_states, "dt_s": float(dt),
              "n_steps": n_steps, "m_wake": m_wake, "mesh": mesh,
              "trim_rbm_n_m": y_op["root_bending_moment"],
              "peak_rbm_variation_n_m": pk("root_bending_moment"),
              "peak_rbm_up_n_m": pk("root_bending_moment", "max"),
              "peak_rbm_down_n_m": pk("root_bending_moment", "min"),
              "peak_rbm_port_variation_n_m": pk("root_bending_moment_port"),
              "peak_tip_deflection_variation_m": pk("tip_deflection"),
              "peak_pitch_rate_deg_s": float(np.rad2deg(pk("pitch_rate"))),
              "peak_vertical_velocity_m_s": pk("vertical_velocity_g"),
              "peak_load_factor_variation": pk("load_factor"),
              "altitude_change_final_m": float(resp["altitude"][-1])}
    hist = {"time": np.asarray(resp.ts), **{s: np.asarray(resp[s]) for s in resp.sensors}}
    if closed is not None:
        def pkc(s_):
            return float(peak(closed, s_))

        result.update({
            "closed_loop": {"kp": kp, "ki": ki, "kd": kd, "tf_s": tf, "sensor": sensor,
                            "actuator": actuator},
            "peak_rbm_variation_closed_n_m": pkc("root_bending_moment"),
            "reduction_percent": 100.0 * (1.0 - pkc("root_bending_moment")
                                          / result["peak_rbm_variation_n_m"]),
            "peak_tip_deflection_variation_closed_m": pkc("tip_deflection"),
            "peak_pitch_rate_closed_deg_s": float(np.rad2deg(pkc("pitch_rate"))),
            "max_actuator_deg": float(np.rad2deg(np.max(np.abs(np.asarray(closed.commands))))
                                      if closed.commands is not None else 0.0)})
        hist.update({f"{s_}_closed": np.asarray(closed[s_]) for s_ in closed.sensors})
        hist["actuator_closed"] = np.asarray(closed.commands)
    panels = [(hist["root_bending_moment"], "dRBM (N m)"),
              (hist["tip_deflection"], "d tip (m)"),
              (np.rad2deg(hist["pitch_rate"]), "q (deg/s)"),
              (hist["vertical_velocity_g"], "vz (m/s)")]
    _save_and_plot(result, hist, out, plot, panels,
                   f"{name}: {'DARPA' if darpa else '1-cos'} {length:g} m, {w:g} m/s")
    return result


def _pid_controller(model, kp, ki, kd, tf, sensor, actuator, dt):
    """The :class:`jaxsharp.control.PIDController` of the linear loop's law in the march."""
    from .control import PID, PIDController

    specs = {"root_bending_moment": ("root_moment_b", (1,)), "tip_deflection": "tip_deflection",
             "pitch_rate": ("w_a", (1,)), "pitch": ("euler", (1,))}
    if sensor not in specs:
        raise SystemExit(f"jaxsharp: the nonlinear closed loop feeds back {', '.join(specs)}; "
                         f"got '{sensor}'.")
    return PIDController(PID(kp, ki, kd, Tf=tf), (specs[sensor],),
                         (model.control_index(actuator),), dt)


def tune_result(name: str, *, lengths=(20.0, 100.0, 20.0), intensity=None, u_inf=None,
                limit_deg: float = 10.0, rate_limit_deg_s: float = 100.0,
                iterations: int = 60, sensor: str = "root_bending_moment",
                actuator: str = "aileron_sym", n_wing: int = 16, n_tail: int = 4,
                n_fin: int = 2, n_fuselage: int = 5, m_chordwise: int = 4,
                wake_chords: float = 15.0, duration: float | None = None,
                plot: str | None = None) -> dict:
    """Gust-load alleviation gains tuned by gradient descent through the closed-loop gust
    simulation (:func:`jaxsharp.control.tune_gla`, optax): a proportional law from ``sensor``
    to ``actuator`` on the balanced-truncation ROM of the trimmed aircraft's linear model over
    the 1-cos gusts ``lengths`` (start, stop, step m) of ``intensity`` (default 0.01 U), with
    the deflection and rate limits and a closed-loop stability margin; figures on the full
    linear model."""
    import jax.numpy as jnp

    from .control import PID, tune_gla
    from .encounter import balanced_truncation

    mesh = {"n_wing": n_wing, "n_tail": n_tail, "n_fin": n_fin, "n_fuselage": n_fuselage,
            "m_chordwise": m_chordwise}
    grid, speed, w, model, g, n_steps, dt = _sweep_setup(
        name, lengths, intensity, u_inf, duration, mesh, wake_chords,
        lambda grid, speed, w: f"gain tuning for '{name}' at {speed} m/s: {sensor} -> "
        f"{actuator}, {len(grid)} gusts {grid[0]:g}..{grid[-1]:g} m of {w:g} m/s, |u| <= "
        f"{limit_deg:g} deg")
    t0 = time.perf_counter()
    rom = balanced_truncation(g).model
    _log(f"ROM: {rom.n_states} states, {time.perf_counter() - t0:.1f} s")
    act = f"controls[{actuator}]"
    # start from a small gain of the alleviating sign: 5 % of the one that would use the whole
    # deflection limit against the open loop's peak (e = -dy, u = Kp e must oppose dy)
    from .encounter import gust_length_sweep

    peak0 = float(np.max(np.asarray(gust_length_sweep(g, jnp.asarray(grid), w, n_steps,
                                                      sensors=(sensor,))[sensor])))
    kp0 = 0.05 * np.deg2rad(limit_deg) / peak0 * np.sign(_control_effect(g, sensor, act))
    t0 = time.perf_counter()
    res = tune_gla(rom, PID(kp0), (sensor,), (act,), grid, w, n_steps,
                   limit_rad=np.deg2rad(limit_deg), rate_limit_rad_s=np.deg2rad(rate_limit_deg_s),
                   n_iterations=iterations, params=("Kp",), load="root_bending_moment",
                   validate=g)
    _log(f"tuning: {iterations} iterations, {time.perf_counter() - t0:.1f} s")
    st = res.stability
    result = {"case": name, "u_inf_m_s": speed, "intensity_m_s": w, "sensor": sensor,
              "actuator": actuator, "lengths_m": grid.tolist(), "n_states": g.n_states,
              "rom_states": rom.n_states, "dt_s": float(dt), "n_steps": n_steps,
              "gains": {"kp": float(np.asarray(res.pid.Kp).ravel()[0]),
                        "ki": float(np.asarray(res.pid.Ki).ravel()[0]),
                        "kd": float(np.asarray(res.pid.Kd).ravel()[0])},
              "feasible": bool(res.feasible),
              "margin_factors_checked": np.asarray(res.margin_factors).tolist(),
              "peak_rbm_variation_open_n_m": np.asarray(res.open_peak).tolist(),
              "peak_rbm_variation_closed_n_m": np.asarray(res.closed_peak).tolist(),
              "reduction_percent": np.asarray(res.reduction_percent).tolist(),
              "design_reduction_percent": float(res.design_reduction_percent),
              "max_aileron_deg": float(res.max_command_deg),
              "max_aileron_rate_deg_s": float(res.max_rate_deg_s),
              "closed_loop_max_real_eig_1_s": float(st.max_real),
              "open_loop_max_real_eig_1_s": float(st.open_max_real),
              "new_unstable_eigenvalues": int(st.new_unstable),
              "history": {"loss": np.asarray(res.history["loss"]).tolist()},
              "wall_time_s": float(res.wall_s)}
    if plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.plot(result["history"]["loss"])
        ax.set_xlabel("iteration")
        ax.set_ylabel("loss")
        fig.tight_layout()
        fig.savefig(plot, dpi=100)
        plt.close(fig)
        result["plot_file"] = plot
    return result


def _control_effect(g, sensor: str, actuator: str) -> float:
    """``sensor``'s variation 1 s after a unit step of the control ``actuator`` (rad) on the
    linear model ``g`` in still air: its sign is that of d(sensor)/d(control)."""
    import jax.numpy as jnp

    from .encounter import linear_encounter
    from .gust import Uniform

    n = max(int(round(1.0 / float(g.dt))), 1)
    u = jnp.zeros((n, len(g.inputs))).at[:, g.input_index(actuator)].set(1.0)
    r = linear_encounter(g, Uniform(jnp.zeros(3)), n, inputs=u, sensors=(sensor,))
    return float(r[sensor][-1])


def _wing_span(model) -> float:
    """Tip-to-tip width (m, along y_a) of the surface named 'wing' (or the first)."""
    from .beam import reference_state

    names = [s.name for s in model.surfaces]
    surf = model.surfaces[names.index("wing") if "wing" in names else 0]
    y = np.asarray(reference_state(model.beam))[list(surf.nodes), 1]
    return float(y.max() - y.min())


def _placement(model, sol, speed, dt, m_wake):
    """The collocation points and flight velocity of the trimmed aircraft (a stand-in with the
    fields :func:`jaxsharp.encounter.one_minus_cosine` reads), without linearizing."""
    import types

    import jax.numpy as jnp

    from .coupled import CoupledSystem
    from .linear import collocation_points_g
    from .rotation import quat_to_dcm

    # the system of jaxsharp.encounter.nonlinear_encounter (its init_trimmed program)
    state = CoupledSystem(model, dt, m_wake=m_wake).init_trimmed(sol, speed).coupled
    pts = collocation_points_g(model, state)
    points = jnp.concatenate([pts[k].reshape(-1, 3) for k in sorted(pts)])
    v_g = quat_to_dcm(state.beam.quat_ga) @ state.beam.v_a  # the trimmed flight velocity in G
    return types.SimpleNamespace(points_g=points, velocity_g=v_g)


def cmd_gust(args) -> int:
    res = gust_result(args.case, length=args.length, intensity=args.intensity,
                      u_inf=args.u_inf, darpa=args.darpa, nonlinear=args.nonlinear,
                      duration=args.duration, n_wing=args.n_wing, n_tail=args.n_tail,
                      n_fin=args.n_fin, n_fuselage=args.n_fuselage,
                      m_chordwise=args.m_chordwise, wake_chords=args.wake_chords,
                      out=args.out, plot=args.plot, kp=args.kp, ki=args.ki, kd=args.kd,
                      tf=args.tf, sensor=args.sensor, actuator=args.actuator)

    def table(r):
        kind = "DARPA" if r["darpa"] else "1-cos"
        print(f"'{r['case']}' trimmed at {r['u_inf_m_s']} m/s through a {kind} gust of "
              f"{r['length_m']:g} m, {r['intensity_m_s']:g} m/s "
              f"({'nonlinear march' if r['nonlinear'] else 'linear model'}, "
              f"{r['n_steps']} steps of {r['dt_s']:.4g} s)")
        print(f"  root bending moment  trim {r['trim_rbm_n_m']:.2f} N m, variation "
              f"{r['peak_rbm_down_n_m']:+.3f} .. {r['peak_rbm_up_n_m']:+.3f} N m")
        print(f"  tip deflection       peak variation {r['peak_tip_deflection_variation_m']:.4f} m")
        print(f"  pitch rate           peak {r['peak_pitch_rate_deg_s']:.4f} deg/s")
        print(f"  vertical velocity    peak {r['peak_vertical_velocity_m_s']:.4f} m/s")
        print(f"  load factor          peak variation {r['peak_load_factor_variation']:.4f}")
        print(f"  altitude change      {r['altitude_change_final_m']:+.3f} m at the end")
        if "closed_loop" in r:
            c = r["closed_loop"]
            print(f"closed loop {c['sensor']} -> {c['actuator']} (Kp {c['kp']:g}, Ki {c['ki']:g}, "
                  f"Kd {c['kd']:g}): peak dRBM {r['peak_rbm_variation_closed_n_m']:.3f} N m "
                  f"({r['reduction_percent']:.1f} % less), tip "
                  f"{r['peak_tip_deflection_variation_closed_m']:.4f} m, pitch rate "
                  f"{r['peak_pitch_rate_closed_deg_s']:.4f} deg/s, actuator up to "
                  f"{r['max_actuator_deg']:.2f} deg")

    _emit(res, args.json, table)
    return 0


def gust_sweep_result(name: str, *, lengths=(10.0, 200.0, 10.0), intensity=None,
                      u_inf=None, sensor: str = "root_bending_moment", darpa: bool = False,
                      duration: float | None = None, n_wing: int = 16, n_tail: int = 4,
                      n_fin: int = 2, n_fuselage: int = 5, m_chordwise: int = 4,
                      wake_chords: float = 15.0, plot: str | None = None) -> dict:
    """Critical gust length of a trimmed free-flying case on its linear model
    (:func:`jaxsharp.encounter.critical_gust_length`): one vmapped sweep over ``lengths``
    (start, stop, step m), refined by golden section; ``duration`` default
    (longest L + 12 m) / U + 3 s for every length."""
    from .encounter import critical_gust_length

    mesh = {"n_wing": n_wing, "n_tail": n_tail, "n_fin": n_fin, "n_fuselage": n_fuselage,
            "m_chordwise": m_chordwise}
    grid, speed, w, model, g, n_steps, dt = _sweep_setup(
        name, lengths, intensity, u_inf, duration, mesh, wake_chords,
        lambda grid, speed, w: f"gust-length sweep of '{name}' at {speed} m/s: {len(grid)} "
        f"lengths {grid[0]:g}..{grid[-1]:g} m, {w:g} m/s, on {sensor} (linear model)")
    t0 = time.perf_counter()
    crit = critical_gust_length(g, w, n_steps, lengths=grid, sensor=sensor,
                                darpa_width=_wing_span(model) if darpa else None)
    _log(f"sweep and refinement: {time.perf_counter() - t0:.1f} s")
    result = {"case": name, "u_inf_m_s": speed, "intensity_m_s": w, "sensor": sensor,
              "darpa": bool(darpa), "n_states": g.n_states, "dt_s": float(dt),
              "n_steps": n_steps, "mesh": mesh, "lengths_m": grid.tolist(),
              "peaks": np.asarray(crit.peaks).tolist(),
              "critical_length_m": float(crit.length), "critical_peak": float(crit.peak),
              "dpeak_dlength_at_critical": float(crit.dpeak_dlength),
              "golden_section_iterations": crit.iterations}
    if plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.plot(grid, np.asarray(crit.peaks), "o-")
        ax.axvline(float(crit.length), color="k", lw=0.8)
        ax.set_xlabel("gust length (m)")
        ax.set_ylabel(f"peak |d {sensor}|")
        fig.tight_layout()
        fig.savefig(plot, dpi=100)
        plt.close(fig)
        result["plot_file"] = plot
    return result


def cmd_gust_sweep(args) -> int:
    res = gust_sweep_result(args.case, lengths=args.lengths, intensity=args.intensity,
                            u_inf=args.u_inf, sensor=args.sensor, darpa=args.darpa,
                            duration=args.duration, n_wing=args.n_wing, n_tail=args.n_tail,
                            n_fin=args.n_fin, n_fuselage=args.n_fuselage,
                            m_chordwise=args.m_chordwise, wake_chords=args.wake_chords,
                            plot=args.plot)

    def table(r):
        print(f"gust-length sweep of '{r['case']}' at {r['u_inf_m_s']} m/s, "
              f"{'DARPA' if r['darpa'] else '1-cos'} {r['intensity_m_s']:g} m/s, peak "
              f"|d {r['sensor']}| ({r['n_states']} states)")
        for L, p in zip(r["lengths_m"], r["peaks"], strict=True):
            print(f"  {L:8.2f} m  {p:12.5g}")
        print(f"critical length {r['critical_length_m']:.2f} m: peak {r['critical_peak']:.5g}")

    _emit(res, args.json, table)
    return 0


def cmd_tune(args) -> int:
    res = tune_result(args.case, lengths=args.lengths, intensity=args.intensity,
                      u_inf=args.u_inf, limit_deg=args.limit_deg,
                      rate_limit_deg_s=args.rate_limit_deg_s, iterations=args.iterations,
                      sensor=args.sensor, actuator=args.actuator, n_wing=args.n_wing,
                      n_tail=args.n_tail, n_fin=args.n_fin, n_fuselage=args.n_fuselage,
                      m_chordwise=args.m_chordwise, wake_chords=args.wake_chords,
                      duration=args.duration, plot=args.plot)

    def table(r):
        print(f"gust-load alleviation of '{r['case']}' at {r['u_inf_m_s']} m/s: "
              f"{r['sensor']} -> {r['actuator']}, tuned on a {r['rom_states']}-state ROM, "
              f"checked on the {r['n_states']}-state linear model")
        print(f"  gains: Kp {r['gains']['kp']:.5g} rad per sensor unit"
              f"{'' if r['feasible'] else ' (no iterate met the limits and the margin)'}")
        print(f"  {'L (m)':>8} {'open (N m)':>11} {'closed (N m)':>13} {'reduction':>10}")
        for row in zip(r["lengths_m"], r["peak_rbm_variation_open_n_m"],
                       r["peak_rbm_variation_closed_n_m"], r["reduction_percent"],
                       strict=True):
            print(f"  {row[0]:8.1f} {row[1]:11.3f} {row[2]:13.3f} {row[3]:9.1f} %")
        print(f"  design load reduction {r['design_reduction_percent']:.1f} %, max aileron "
              f"{r['max_aileron_deg']:.2f} deg ({r['max_aileron_rate_deg_s']:.1f} deg/s), "
              f"closed-loop max Re s {r['closed_loop_max_real_eig_1_s']:+.4f} 1/s "
              f"(open {r['open_loop_max_real_eig_1_s']:+.4f}), "
              f"{r['new_unstable_eigenvalues']} new unstable")

    _emit(res, args.json, table)
    return 0


def design_gust_constraint(bound_n_m: float, intensity: float | None = None,
                           steps_per_panel: int = 2):
    """The :class:`jaxsharp.design.GustConstraint` of ``jaxsharp design --gust-bound``: the
    gust model at ``steps_per_panel`` time steps per chordwise panel (``dt = c / (M U
    steps_per_panel)``) with a frozen wake 8 panel chords long (``m_wake = 8 steps_per_panel``
    rows). Two steps resolve the small hale's antisymmetric in-plane wing bending mode, which
    one step puts at Re s = +0.11 1/s (README, structural design)."""
    from .design import GustConstraint

    n = int(steps_per_panel)
    return GustConstraint(bound_n_m, intensity=intensity, steps_per_panel=n, m_wake=8 * n)


def design_result(name: str, *, u_inf: float | None = None, n_wing: int = 8, n_tail: int = 2,
                  n_fin: int = 1, n_fuselage: int = 2, m_chordwise: int = 1,
                  wake_chords: float = 8.0, wing_elements: int = 4, wing_chordwise: int = 4,
                  n_coefficients: int = 2, flutter: bool = True, flutter_margin: float = 1.15,
                  tip_deflection_max: float = 4.0, min_gauge_mm: float = 0.3,
                  max_iterations: int = 30, check: bool = True,
                  gust_bound: float | None = None, gust_intensity: float | None = None,
                  joint: bool = False, aileron_limit_deg: float = 10.0,
                  sigma_max: float = -0.002, steps_per_panel: int = 2) -> dict:
    """Minimum box-spar mass of the aircraft's wing (:func:`jaxsharp.design.optimize`): the
    hale box spar (:func:`jaxsharp.design.hale_spar`) with log-polynomial skin and web laws of
    ``n_coefficients`` coefficients, flutter (unless not ``flutter``) and divergence of the
    clamped wing (``wing_elements`` x ``wing_chordwise`` panels) at least ``flutter_margin`` x
    the flight speed, trimmed tip deflection at most ``tip_deflection_max`` m, walls at least
    ``min_gauge_mm`` thick; the optimum re-trimmed on the default-size aircraft's finer mesh
    (``check``). ``gust_bound`` (N m): peak gust root bending moment deviation bound
    (:class:`jaxsharp.design.GustConstraint`: 1-cos gusts of 30, 46 and 70 m, peak
    ``gust_intensity`` m/s, default 0.01 U; ``steps_per_panel`` time steps per chordwise panel
    and the frozen wake 8 panel chords long, :func:`design_gust_constraint`); ``joint``: the
    root-bending-moment -> aileron_sym
    P gain a design variable too (:class:`jaxsharp.design.GLADesign`: |aileron| <=
    ``aileron_limit_deg``, closed-loop eigenvalues left of ``sigma_max`` 1/s)."""
    from .design import (
        GLADesign,
        clamped_hale_wing,
        hale_baseline_design,
        hale_spar,
        optimize,
    )

    speed = _speed(name, u_inf, 30.0)
    mesh = {"n_wing": n_wing, "n_tail": n_tail, "n_fin": n_fin, "n_fuselage": n_fuselage,
            "m_chordwise": m_chordwise}
    model = _case(name, **mesh)
    wing = clamped_hale_wing(n_elements=wing_elements, m_chordwise=wing_chordwise)
    _log(f"minimum wing mass of '{name}' at {speed} m/s: aircraft {n_wing} wing elements, "
         f"clamped wing {wing_elements} x {wing_chordwise} panels, "
         f"{'flutter and ' if flutter else ''}divergence >= {flutter_margin:g} U, tip <= "
         f"{tip_deflection_max:g} m (compiles take minutes on a small CPU)")
    check_mesh = {"n_wing": 16, "n_tail": 2, "n_fin": 1, "n_fuselage": 2, "m_chordwise": 2}
    res = optimize(model, wing, hale_spar(), hale_baseline_design(n_coefficients), u_inf=speed,
                   flutter=flutter, flutter_margin=flutter_margin,
                   tip_deflection_max=tip_deflection_max, min_gauge_m=1e-3 * min_gauge_mm,
                   max_iter=max_iterations, check_mesh=check_mesh if check else None,
                   sweep_speeds=np.linspace(0.8, 2.4, 9) * speed, wake_chords=wake_chords,
                   gust=None if gust_bound is None else design_gust_constraint(
                       gust_bound, gust_intensity, steps_per_panel),
                   gla=GLADesign(limit_deg=aileron_limit_deg, sigma_max=sigma_max)
                   if joint else None, log=_log)
    out = {"case": name, "u_inf_m_s": speed, "mesh": mesh, "joint": bool(joint),
           "clamped_wing": {"n_elements": wing_elements, "m_chordwise": wing_chordwise,
                            "wake_chords": wake_chords},
           "n_coefficients": n_coefficients, "flutter_margin": flutter_margin,
           "tip_deflection_max_m": tip_deflection_max, "min_gauge_mm": min_gauge_mm}
    out.update(res.as_dict())
    return out


def cmd_design(args) -> int:
    res = design_result(args.case, u_inf=args.u_inf, n_wing=args.n_wing, n_tail=args.n_tail,
                        n_fin=args.n_fin, n_fuselage=args.n_fuselage,
                        m_chordwise=args.m_chordwise, wake_chords=args.wake_chords,
                        wing_elements=args.wing_elements, wing_chordwise=args.wing_chordwise,
                        n_coefficients=args.n_coefficients, flutter=not args.no_flutter,
                        flutter_margin=args.flutter_margin,
                        tip_deflection_max=args.tip_deflection_max,
                        min_gauge_mm=args.min_gauge_mm, max_iterations=args.iterations,
                        check=not args.no_check, gust_bound=args.gust_bound,
                        gust_intensity=args.gust_intensity, joint=args.joint,
                        aileron_limit_deg=args.aileron_limit_deg, sigma_max=args.sigma_max,
                        steps_per_panel=args.steps_per_panel)

    def fmt(x, spec=".3f"):
        return "-" if x is None else format(x, spec)

    def table(r):
        b, o = r["baseline_responses"], r["responses"]
        print(f"minimum wing mass of '{r['case']}' at {r['u_inf_m_s']} m/s (box spar, "
              f"{r['n_coefficients']}-coefficient log-thickness laws; SLSQP "
              f"{r['n_iterations']} iterations, {r['n_evaluations']} evaluations, "
              f"{r['n_gradients']} gradients, {r['wall_s']:.0f} s; {r['message']})")
        print(f"  {'':22} {'baseline':>10} {'optimum':>10}")
        print(f"  {'box spar mass (kg)':22} {r['baseline_wing_mass_kg']:10.3f} "
              f"{r['wing_mass_kg']:10.3f}  ({r['mass_saving_percent']:.1f} % lighter)")
        for key, label in (("flutter_speed_m_s", "flutter (m/s)"),
                           ("divergence_speed_m_s", "divergence (m/s)"),
                           ("tip_deflection_m", "tip deflection (m)"),
                           ("alpha_deg", "trim alpha (deg)"),
                           ("gust_peak_n_m", "gust peak dRBM (N m)"),
                           ("aileron_peak_deg", "gust aileron (deg)"),
                           ("loop_max_real_1_s", "loop max Re s (1/s)")):
            if key in o:
                print(f"  {label:22} {fmt(b[key]):>10} {fmt(o[key]):>10}")
        if r["gust"] is not None:
            gs = r["gust"]
            print(f"  gust: bound {gs['bound_n_m']:g} N m, 1-cos {gs['intensity_m_s']:g} m/s of "
                  + ", ".join(f"{x:g}" for x in gs["lengths_m"]) + " m"
                  + ("" if "gains" not in o else "; joint: "
                     + ", ".join(f"{k} {v:.4g}" for k, v in o["gains"].items())
                     + f" ({gs['actuator']}, |u| <= {gs['limit_deg']:g} deg, Re s <= "
                     f"{gs['sigma_max_1_s']:g} 1/s)"))
        print("  thickness (mm, root..tip): skin "
              + " ".join(f"{t:.3f}" for t in r["thickness_skin_mm"]) + "; web "
              + " ".join(f"{t:.3f}" for t in r["thickness_web_mm"]))
        print("  constraints (>= 0): " + ", ".join(f"{k} {v:+.2e}"
                                                  for k, v in r["constraints"].items())
              + f"; active: {', '.join(r['active']) or 'none'}")
        c = r["check"]
        if c is not None:
            print(f"  check on the finer aircraft mesh (n_wing {c['mesh']['n_wing']}, M "
                  f"{c['mesh']['m_chordwise']}): tip deflection {c['tip_deflection_m']:.3f} m "
                  f"(baseline {c['baseline_tip_deflection_m']:.3f} m), alpha "
                  f"{c['alpha_deg']:.3f} deg")

    _emit(res, args.json, table)
    return 0


def _check_design(args) -> str | None:
    problem = _need_aircraft(args, "design") or _hale_mesh(args, "--n-wing", "--n-tail")
    if problem:
        return problem
    if args.case != "hale":
        return (f"argument case: the sizing law (jaxsharp.design.hale_spar) is calibrated to "
                f"the 'hale' wing; got '{args.case}'.")
    if args.wing_elements > 64:
        return f"argument --wing-elements: at most 64 (a design study); got {args.wing_elements}."
    if args.n_coefficients > 6:
        return ("argument --n-coefficients: at most 6 (a smooth law; 1 uniform, 2 log-linear, "
                f"3 log-quadratic); got {args.n_coefficients}.")
    if args.flutter_margin < 1.0:
        return f"argument --flutter-margin: must be >= 1; got {args.flutter_margin:g}."
    if args.min_gauge_mm >= 5.0:
        return (f"argument --min-gauge-mm: must be below the 5 mm maximum gauge; got "
                f"{args.min_gauge_mm:g}.")
    if args.joint and args.gust_bound is None:
        return ("argument --joint: the joint structure + gust-load-alleviation design needs "
                "--gust-bound (N m).")
    if args.gust_intensity is not None:
        speed = _speed(args.case, args.u_inf, 30.0)
        if args.gust_intensity / speed > MAX_LINEAR_GUST_RATIO:
            return (f"argument --gust-intensity: must be at most "
                    f"{MAX_LINEAR_GUST_RATIO * speed:.4g} m/s at {speed:g} m/s (w / U <= "
                    f"{MAX_LINEAR_GUST_RATIO:g}, the linear model's range); got "
                    f"{args.gust_intensity:g}.")
    if args.aileron_limit_deg > 30.0:
        return f"argument --aileron-limit-deg: at most 30; got {args.aileron_limit_deg:g}."
    if not args.sigma_max < 0:
        return (f"argument --sigma-max: the closed-loop eigenvalue line (1/s) must be < 0; got "
                f"{args.sigma_max:g}.")
    return None


def _check_gust(args) -> str | None:
    problem = (_need_aircraft(args, args.command) or _hale_mesh(args, "--n-wing", "--n-tail"))
    if problem:
        return problem
    speed = _speed(args.case, args.u_inf, 30.0)
    if args.intensity is not None:
        limit = (np.tan(np.deg2rad(MAX_ANGLE_DEG)) if getattr(args, "nonlinear", False)
                 else MAX_LINEAR_GUST_RATIO)
        if args.intensity / speed > limit:
            why = (f"atan(w / U) <= {MAX_ANGLE_DEG:g} deg" if getattr(args, "nonlinear", False)
                   else f"w / U <= {MAX_LINEAR_GUST_RATIO:g}, the linear model's range; use "
                   "--nonlinear beyond")
            return (f"argument --intensity: must be at most {limit * speed:.4g} m/s at "
                    f"{speed:g} m/s ({why}); got {args.intensity:g}.")
    known = ("root_bending_moment", "root_bending_moment_port", "root_torsion",
             "tip_deflection", "tip_deflection_port", "tip_twist", "pitch_rate", "pitch",
             "vertical_velocity_g", "load_factor", "altitude")
    if args.sensor not in known:
        return f"argument --sensor: unknown sensor '{args.sensor}'; known: {', '.join(known)}."
    if getattr(args, "actuator", None) is not None:
        controls = (_AIRCRAFT_CONTROLS if args.case in _AIRCRAFT_CASES
                    else _case(args.case).control_names)
        if args.actuator not in controls:
            return (f"argument --actuator: unknown control '{args.actuator}'; '{args.case}' has "
                    f"{', '.join(controls)}.")
    if args.command == "gust" and args.kp is None and (args.ki or args.kd or args.tf):
        return "argument --ki/--kd/--tf: give --kp too (the closed loop needs a law)."
    if args.command == "gust" and args.nonlinear and args.kp is not None and args.sensor not in (
            "root_bending_moment", "tip_deflection", "pitch_rate", "pitch"):
        return ("argument --sensor: the nonlinear closed loop feeds back root_bending_moment, "
                f"tip_deflection, pitch_rate or pitch; got '{args.sensor}'.")
    return None


def length_range(text: str):
    """argparse ``type=``: ``A:B:STEP`` gust lengths (m), 0 < A < B, STEP > 0, at most 1000."""
    what = "A:B:STEP with 0 < A < B and 0 < STEP <= B - A (m), at most 1000 lengths"
    try:
        lo, hi, step = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}; got {text}") from None
    if not (np.isfinite([lo, hi, step]).all() and 0 < lo < hi and 0 < step <= hi - lo
            and (hi - lo) / step + 1 <= 1000):
        raise argparse.ArgumentTypeError(f"must be {what}; got {text}")
    return lo, hi, step


def demo_result() -> dict:
    """The most complete analysis available, on built-in cases with fast settings."""
    from .beam import solve_static, zero_loads

    out = {}
    t0 = time.perf_counter()
    _log("[1/8] Patil wing: clamped natural frequencies (32 elements)")
    out["patil_modes"] = modes_result("patil-wing", n_modes=6, n_elements=32)
    _log("[2/8] Patil wing: large static deflection under a vertical dead tip load")
    model = _case("patil-wing", n_elements=32).beam
    loads = zero_loads(model)
    tip = model.n_nodes - 1
    loads = type(loads)(loads.dead_a.at[tip, 2].set(300.0), loads.follower,
                        loads.distributed_a, loads.gravity_a)
    sol = solve_static(model, loads, n_load_steps=4)
    r_tip = np.asarray(sol.q[tip, :3])
    out["patil_tip_load"] = {"tip_load_n": 300.0, "tip_position_m": r_tip.tolist(),
                             "tip_deflection_m": float(r_tip[2]),
                             "tip_shortening_m": float(16.0 - r_tip[1]),
                             "newton_steps": int(sol.n_steps),
                             "residual_norm": float(sol.residual_norm)}
    _log("[3/8] Patil wing: steady rigid aerodynamics at 2 deg, 25 m/s")
    out["patil_aero"] = aero_result("patil-wing", 2.0, 25.0)
    # one coarse mesh for every aircraft stage: its trim compiles once, and the stability,
    # gust sweep and tuning share one compiled linearization
    small = dict(n_wing=8, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=1)
    _log("[4/8] HALE test aircraft: trimmed level flight at 30 m/s, 20 km (coarse mesh)")
    out["hale_trim"] = trim_result("hale", mesh=small)
    out["hale_trim"]["mesh"] = small
    _log("[5/8] HALE aircraft: open-loop stability, flexible (linearized at trim)")
    out["hale_stability"] = stability_result("hale", **small, wake_chords=12.0,
                                             check_equilibrium=False)
    _log("[6/8] HALE aircraft: critical 1-cos gust length, linear model (one vmapped sweep)")
    out["hale_gust_sweep"] = gust_sweep_result("hale", lengths=(10.0, 200.0, 10.0), **small,
                                               wake_chords=12.0)
    _log("[7/8] HALE aircraft: nonlinear flight through a 1-cos gust from trim")
    out["hale_gust"] = simulate_aircraft_result(
        "hale", duration=3.0, m_chordwise=small["m_chordwise"], n_wing=small["n_wing"],
        gust_amplitude=0.01 * 30.0, gust_length=48.0, elevator_doublet_deg=0.0, chunk=90)
    _log("[8/8] HALE aircraft: gust-load alleviation, root bending moment -> symmetric "
         "ailerons, gain tuned by optax through the closed-loop gust simulation")
    out["hale_gla"] = tune_result("hale", lengths=(20.0, 100.0, 20.0), **small,
                                  wake_chords=12.0, iterations=40)
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def cmd_demo(args) -> int:
    res = demo_result()

    def table(r):
        m = r["patil_modes"]
        print("jaxsharp demo — Patil-Hodges-Cesnik HALE wing (16 m, clamped, 20 km)")
        print("\nNatural frequencies (rad/s), 32 elements:")
        for i, (w, lab) in enumerate(zip(m["omega_rad_s"], m["labels"], strict=True)):
            print(f"  {i + 1}. {w:9.4f}  {lab}")
        s = r["patil_tip_load"]
        print(f"\nLarge deflection under a {s['tip_load_n']:.0f} N vertical tip load: tip at "
              f"({s['tip_position_m'][0]:.3f}, {s['tip_position_m'][1]:.3f}, "
              f"{s['tip_position_m'][2]:.3f}) m — deflection {s['tip_deflection_m']:.3f} m, "
              f"shortening {s['tip_shortening_m']:.3f} m ({s['newton_steps']} Newton steps, "
              f"residual {s['residual_norm']:.1e})")
        a = r["patil_aero"]
        print(f"\nSteady VLM at alpha = 2 deg, 25 m/s (mirror image at the root): CL = "
              f"{a['cl']:.4f}, CDi = {a['cdi']:.5f}, lift = {a['lift_n']:.1f} N")
        t = r["hale_trim"]
        nan = float("nan")
        print(f"\nHALE aircraft trimmed at {t['u_inf_m_s']} m/s (coarse mesh: "
              f"{t['mesh']['n_wing']} wing panels, M = {t['mesh']['m_chordwise']}): alpha = "
              f"{t['alpha_deg']:.3f} deg, elevator = {t['elevator_deg']:.3f} deg, thrust = "
              f"{t['thrust_n']:.3f} N per propeller, tip deflection = "
              f"{t.get('tip_deflection_m', nan):.3f} m, root bending = "
              f"{t.get('root_element_bending_moment_n_m', nan):.1f} N m")
        st = r["hale_stability"]
        print(f"\nHALE open-loop stability at {st['u_inf_m_s']} m/s ({st['n_states']} states, "
              f"coarse mesh; seed: flexible short period -2.18 +- 1.57i, Dutch roll "
              f"-0.32 +- 1.23i):")
        for label, e in st["flight_modes"].items():
            print(f"  {label:<14} {e['re']:+8.3f} {e['im']:+8.3f}i 1/s")
        print(f"  unstable eigenvalues (|s| <= {st['max_rad_s']:.0f} 1/s): {st['n_unstable']}")
        gs = r["hale_gust_sweep"]
        print(f"\nHALE gust-length sweep ({len(gs['lengths_m'])} 1-cos gusts of "
              f"{gs['intensity_m_s']:.1f} m/s, {gs['lengths_m'][0]:g}-{gs['lengths_m'][-1]:g} m, "
              f"linear model of {gs['n_states']} states): critical length "
              f"{gs['critical_length_m']:.1f} m (seed 48 m), peak root bending moment variation "
              f"{gs['critical_peak']:.1f} N m")
        g = r["hale_gust"]
        d, p = g["tip_deflection_m"], g["pitch_deg"]
        print(f"\nHALE through a {g['gust_amplitude_m_s']:.1f} m/s, 48 m 1-cos gust from trim "
              f"({g['n_steps']} strongly coupled steps, coarse mesh): tip deflection "
              f"{d['min']:.3f}-{d['max']:.3f} m, pitch {p['min']:.3f}-{p['max']:.3f} deg, "
              f"peak root bending {g['root_bending_moment_n_m_max']:.1f} N m, altitude change "
              f"{g['altitude_change_m_final']:+.3f} m")
        t = r["hale_gla"]
        print(f"\nHALE gust-load alleviation ({t['sensor']} -> {t['actuator']}, Kp "
              f"{t['gains']['kp']:.3g} rad/(N m) tuned by gradient descent through the closed "
              f"loop): peak root bending moment variation down "
              f"{t['design_reduction_percent']:.1f} % over 1-cos gusts of "
              f"{t['lengths_m'][0]:g}-{t['lengths_m'][-1]:g} m (seed: 68 %), ailerons up to "
              f"{t['max_aileron_deg']:.2f} deg, {t['new_unstable_eigenvalues']} new unstable "
              "eigenvalues")
        print(f"\n(wall time {r['wall_time_s']:.1f} s including compilation)")

    _emit(res, args.json, table)
    return 0


def figures_result(out: str = "docs/figures", mesh: str = "standard") -> dict:
    """The published figures of the ``hale`` aircraft (:func:`jaxsharp.figures.make_figures`:
    trimmed shape, eigenvalue map, short-period mode, the seed's Figs. 7 and 8) as PNG files
    and an index ``README.md`` in the directory ``out``, on the mesh ``mesh`` (``small``: the
    tests' coarse hale; ``standard``: the committed figures')."""
    from .figures import make_figures

    return make_figures(out, mesh, log=_log)


def cmd_figures(args) -> int:
    res = figures_result(args.out, args.mesh)

    def table(r):
        t, g, c = r["trim"]["flexible"], r["gust"], r["closed_loop"]
        sp = r["flight_modes"]["flexible"].get("short_period")
        print(f"figures of 'hale' (mesh {r['mesh']}, {r['n_states']} states) in {r['out_dir']}, "
              f"{r['wall_time_s']:.0f} s:")
        for name in r["files"]:
            print(f"  {name}")
        print(f"  trim: tip deflection {t['tip_deflection_m']:.3f} m, alpha "
              f"{t['alpha_deg']:.3f} deg" + ("" if sp is None else
                                             f"; short period {sp['re_1_s']:.3f} +- "
                                             f"{abs(sp['im_rad_s']):.3f}i 1/s"))
        print(f"  gust: critical length {g['critical_length_m']:.2f} m, peak dRBM "
              f"{g['peak_rbm_variation_n_m']:.2f} N m; closed loop (Kp "
              f"{c['kp_rad_per_n_m']:.4g} rad/(N m)) {c['rbm_reduction_percent']:.1f} % less")

    _emit(res, args.json, table)
    return 0


# ----------------------------------------------------------------------------------------------
# parser
# ----------------------------------------------------------------------------------------------


def _aircraft_mesh_options(c) -> None:
    """The reduced-mesh options of the linearized-aircraft commands (stability, gust, ...)."""
    c.add_argument("--n-wing", type=positive_int, default=16,
                   help="wing elements/panels, a multiple of 8 (default 16)")
    c.add_argument("--n-tail", type=positive_int, default=4, help="even (default 4)")
    c.add_argument("--n-fin", type=positive_int, default=2)
    c.add_argument("--n-fuselage", type=positive_int, default=5)
    c.add_argument("--m-chordwise", type=positive_int, default=4)
    c.add_argument("--wake-chords", type=positive_float("chords"), default=15.0,
                   help="frozen wake length (chords, default 15)")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="jaxsharp", description="Differentiable aeroelasticity and flight dynamics "
                "of very flexible aircraft.")
    sub = p.add_subparsers(dest="command", required=True)
    speed_help = f"0 < U < {MAX_SPEED_M_S:g}"
    angle_help = f"|angle| <= {MAX_ANGLE_DEG:g} deg"

    def command(name, func, check=None, case=True, **kwargs):
        c = sub.add_parser(name, **kwargs)
        if case:
            c.add_argument("case", type=case_name,
                           help="a built-in case (see 'jaxsharp cases') or a .toml case file "
                           "(jaxsharp.io.load_case; its own beam mesh)")
        c.set_defaults(func=func, check=check, parser=c)
        return c

    d = command("demo", cmd_demo, case=False,
                help="the main job on built-in cases, fast settings")
    d.add_argument("--json", action="store_true")
    from .figures import MESHES

    fg = command("figures", cmd_figures, case=False,
                 help="the published figures of the hale aircraft as PNG files and an index "
                 "README.md: trimmed shape, eigenvalue map, short-period mode, gust lengths "
                 "(seed Fig. 7), gust-load alleviation (seed Fig. 8)")
    fg.add_argument("--out", type=output_dir, default="docs/figures",
                    help="the directory to write (made if missing; default docs/figures)")
    fg.add_argument("--mesh", choices=tuple(MESHES), default="standard",
                    help="small: the tests' coarse hale (minutes); standard (default): the "
                    "committed figures' finer mesh")
    fg.add_argument("--json", action="store_true")
    c = command("cases", cmd_cases, case=False, help="built-in cases with one line each")
    c.add_argument("--json", action="store_true")
    m = command("modes", cmd_modes, help="structural natural frequencies of a case")
    m.add_argument("--n-modes", type=positive_int, default=8, help="how many (default 8)")
    m.add_argument("--vtk", type=output_dir, default=None,
                   help="ParaView mode shapes (a directory: mode_01.pvd, ... animated over one "
                   "period)")
    m.add_argument("--json", action="store_true")
    a = command("aero", cmd_aero, help="steady rigid aerodynamics: cl, cdi, lift_n")
    a.add_argument("--alpha-deg", type=angle_deg(), required=True,
                   help=f"angle of attack (deg, {angle_help})")
    a.add_argument("--u-inf", type=SPEED, default=None,
                   help=f"free-stream speed (m/s, {speed_help}), default 30")
    a.add_argument("--json", action="store_true")
    t = command("trim", cmd_trim, _check_trim,
                help="trimmed level flight: alpha, elevator, thrust, deflection")
    t.add_argument("--rigid", action="store_true", help="all stiffness x 1e3")
    t.add_argument("--u-inf", type=SPEED, default=None,
                   help=f"flight speed (m/s, {speed_help}), default 30")
    t.add_argument("--json", action="store_true")
    st = command("stability", cmd_stability, _check_stability,
                 help="open-loop eigenvalues of a trimmed aircraft with flight-mode labels "
                 "(phugoid, short period, Dutch roll, ...)")
    st.add_argument("--rigid", action="store_true", help="all stiffness x 1e3")
    st.add_argument("--u-inf", type=SPEED, default=None,
                    help=f"flight speed (m/s, {speed_help}), default 30")
    _aircraft_mesh_options(st)
    st.add_argument("--n-modes", type=positive_int, default=None,
                    help="shift-invert for the k eigenvalues nearest 0 (default: all, dense)")
    st.add_argument("--max-rad-s", type=positive_float("1/s"), default=60.0,
                    help="list eigenvalues with |s| up to this (1/s)")
    st.add_argument("--no-equilibrium-check", action="store_true",
                    help="skip the nonlinear step from trim (faster to compile)")
    st.add_argument("--vtk", type=output_dir, default=None,
                    help="ParaView mode shapes (a directory): one animated series per flight "
                    "mode (short_period.pvd, phugoid.pvd, dutch_roll.pvd, ...; the Im s >= 0 "
                    "member) and per low elastic mode (elastic_01.pvd, ...): beam and lattice "
                    "over one period about the trimmed shape, deformation plus rigid-body "
                    "motion in the trimmed body frame, scaled so the largest nodal "
                    "displacement is 10 %% of the span (to first order)")
    st.add_argument("--vtk-elastic", type=non_negative_int, default=None,
                    help="with --vtk: how many oscillatory aeroelastic modes (lowest frequency "
                    f"first, |s| <= --max-rad-s; default {VTK_ELASTIC_MODES}, 0 for none)")
    st.add_argument("--json", action="store_true")
    f = command("flutter", cmd_flutter, _check_flutter,
                help="flutter and divergence speeds of a clamped wing (linearized coupled step "
                "over a speed sweep)")
    f.add_argument("--u-min", type=SPEED, default=None, help="sweep start (m/s)")
    f.add_argument("--u-max", type=SPEED, default=None, help="sweep end (m/s)")
    f.add_argument("--u-step", type=positive_float("m/s"), default=None,
                   help=f"sweep step (m/s; at most {MAX_SWEEP_SPEEDS} speeds)")
    f.add_argument("--n-elements", type=positive_int, default=8)
    f.add_argument("--m-chordwise", type=positive_int, default=8,
                   help="chordwise panels (default 8)")
    f.add_argument("--wake-chords", type=positive_float("chords"), default=12.0,
                   help="frozen wake length (chords, default 12)")
    f.add_argument("--alpha-deg", type=angle_deg(), default=None,
                   help="flutter of the wing deformed by its static aeroelastic equilibrium at "
                   f"this incidence (deg, {angle_help}), solved at each speed; default: the "
                   "undeformed wing at zero incidence")
    f.add_argument("--json", action="store_true")
    s = command("simulate", cmd_simulate, _check_simulate,
                help="nonlinear coupled time march: a clamped wing (gust or twist kick) or a "
                "trimmed aircraft (elevator doublet, gust); histories to a file and a plot")
    s.add_argument("--u-inf", type=SPEED, default=None,
                   help=f"speed (m/s, {speed_help}); default 25 for wings, the case's trim "
                   "speed for aircraft")
    s.add_argument("--alpha-deg", type=angle_deg(), default=None,
                   help=f"wing incidence (deg, {angle_help}; default 1)")
    s.add_argument("--time", type=positive_float("s"), default=None,
                   help="duration (s), default 2 / 4")
    s.add_argument("--m-chordwise", type=positive_int, default=None, help="default 8 / 4")
    s.add_argument("--n-elements", type=positive_int, default=None,
                   help="(wing) elements, default 8 / 16 (aircraft: a multiple of 8)")
    s.add_argument("--gust-amplitude", type=finite_float("m/s"), default=0.0,
                   help=f"1-cos gust (m/s, + up; atan(|w| / U) <= {MAX_ANGLE_DEG:g} deg)")
    s.add_argument("--gust-length", type=positive_float("m"), default=None,
                   help="gust length (m), default 10 / 40")
    s.add_argument("--twist-rate", type=finite_float("rad/s"), default=None,
                   help="(wing) tip twist-rate kick (rad/s, default 0)")
    s.add_argument("--elevator-doublet-deg", type=angle_deg(), default=None,
                   help=f"aircraft: elevator doublet amplitude (deg, {angle_help}; from t = 0.5 "
                        "s, 1 s long; default 1)")
    s.add_argument("--out", type=output_file, default=None, help="histories (.npz)")
    s.add_argument("--plot", type=output_file, default=None, help="figure (.png)")
    s.add_argument("--vtk", type=output_dir, default=None,
                   help="ParaView series (a directory: march.pvd, one VTU per step and part)")
    s.add_argument("--json", action="store_true")
    de = command("design", cmd_design, _check_design,
                 help="minimum wing mass (box spar wall thicknesses) under flutter, divergence "
                 "and tip-deflection constraints: SLSQP on jax gradients")
    de.add_argument("--u-inf", type=SPEED, default=None,
                    help=f"flight speed (m/s, {speed_help}), default 30")
    _aircraft_mesh_options(de)
    de.set_defaults(n_wing=8, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=1, wake_chords=8.0)
    for action in de._actions:  # the defaults of the small mesh in the help text
        if action.dest in ("n_wing", "n_tail", "n_fin", "n_fuselage", "m_chordwise"):
            action.help = f"aircraft mesh (default {de.get_default(action.dest)})"
        if action.dest == "wake_chords":
            action.help = "clamped wing's frozen wake length (chords, default 8)"
    de.add_argument("--wing-elements", type=positive_int, default=4,
                    help="clamped wing for flutter and divergence: elements (default 4)")
    de.add_argument("--wing-chordwise", type=positive_int, default=4,
                    help="clamped wing: chordwise panels (default 4)")
    de.add_argument("--n-coefficients", type=positive_int, default=2,
                    help="coefficients of each log-thickness law over the span (1 uniform, 2 "
                    "log-linear, default 2)")
    de.add_argument("--flutter-margin", type=positive_float("x U"), default=1.15,
                    help="flutter and divergence speed at least this times U (default 1.15)")
    de.add_argument("--tip-deflection-max", type=positive_float("m"), default=4.0,
                    help="trimmed tip deflection bound (m, default 4)")
    de.add_argument("--min-gauge-mm", type=positive_float("mm"), default=0.3,
                    help="minimum wall thickness (mm, default 0.3)")
    de.add_argument("--iterations", type=positive_int, default=30,
                    help="SLSQP iterations at most (default 30)")
    de.add_argument("--no-flutter", action="store_true",
                    help="divergence and deflection only (no flutter compile: fast)")
    de.add_argument("--no-check", action="store_true",
                    help="skip the re-trim of the optimum on a finer aircraft mesh")
    de.add_argument("--gust-bound", type=positive_float("N m"), default=None,
                    help="peak gust root bending moment deviation bound (N m; 1-cos gusts of "
                    "30, 46, 70 m on the linear model)")
    de.add_argument("--gust-intensity", type=positive_float("m/s"), default=None,
                    help="1-cos gust peak (m/s, default 0.01 U)")
    de.add_argument("--steps-per-panel", type=positive_int, default=2,
                    help="gust model time steps per chordwise panel (default 2; 1 leaves the "
                    "small hale's in-plane wing mode unresolved and unstable)")
    de.add_argument("--joint", action="store_true",
                    help="joint design: the RBM -> aileron_sym P gain a design variable too "
                    "(needs --gust-bound)")
    de.add_argument("--aileron-limit-deg", type=positive_float("deg"), default=10.0,
                    help="joint design: aileron deflection limit (deg, default 10)")
    de.add_argument("--sigma-max", type=finite_float("1/s"), default=-0.002,
                    help="joint design: closed-loop eigenvalues left of Re s = this (1/s, "
                    "default -0.002)")
    de.add_argument("--json", action="store_true")
    for name, func, text in (
            ("gust", cmd_gust, "a 1-cos or DARPA gust encounter of a trimmed aircraft (linear "
             "model, or --nonlinear march), open or closed loop (--kp): peak loads, deflection, "
             "pitch rate"),
            ("gust-sweep", cmd_gust_sweep, "critical gust length: a vmapped sweep of 1-cos "
             "gust lengths on the linear model, refined by golden section"),
            ("tune", cmd_tune, "gust-load alleviation: a feedback gain tuned by gradient descent "
             "(optax) through the closed-loop gust simulation, within deflection and rate "
             "limits and a stability margin")):
        gc = command(name, func, _check_gust, help=text)
        if name == "gust":
            gc.add_argument("--length", type=positive_float("m"), default=48.0,
                            help="gust length L_g (m, default 48)")
        else:
            gc.add_argument("--lengths", type=length_range,
                            default=(10.0, 200.0, 10.0) if name == "gust-sweep"
                            else (20.0, 100.0, 20.0),
                            help="A:B:STEP (m, default 10:200:10; tune: 20:100:20)")
        gc.add_argument("--sensor", default="root_bending_moment",
                        help="gust-sweep: the metric's sensor; gust --kp, tune: the fed-back "
                        "sensor (default root_bending_moment, N m)")
        if name in ("gust", "tune"):
            gc.add_argument("--actuator", default="aileron_sym",
                            help="the control the law drives (default aileron_sym: both "
                            "outboard ailerons, + = trailing edges down)")
        if name == "gust":
            gc.add_argument("--kp", type=finite_float("rad per sensor unit"), default=None,
                            help="closed loop: proportional gain (e = -d sensor; e.g. --kp=-2.4e-3 "
                            "rad/(N m) for hale's root bending moment)")
            gc.add_argument("--ki", type=finite_float("rad/s per sensor unit"), default=0.0)
            gc.add_argument("--kd", type=finite_float("rad s per sensor unit"), default=0.0)
            gc.add_argument("--tf", type=finite_float("s"), default=0.0,
                            help="derivative filter time constant (s, >= 0)")
        if name == "tune":
            gc.add_argument("--limit-deg", type=positive_float("deg", 45.0, "a trailing-edge "
                            "control"), default=10.0, help="deflection limit (deg, default 10)")
            gc.add_argument("--rate-limit-deg-s", type=positive_float("deg/s"), default=100.0,
                            help="deflection rate limit (deg/s, default 100)")
            gc.add_argument("--iterations", type=positive_int, default=60,
                            help="optimizer steps (default 60)")
        gc.add_argument("--intensity", type=positive_float("m/s"), default=None,
                        help=f"peak gust velocity (m/s, default 0.01 U; linear: w / U <= "
                        f"{MAX_LINEAR_GUST_RATIO:g})")
        gc.add_argument("--u-inf", type=SPEED, default=None,
                        help=f"flight speed (m/s, {speed_help}), default 30")
        if name != "tune":
            gc.add_argument("--darpa", action="store_true",
                            help="DARPA gust: the 1-cos profile x cos(pi y / span)")
        if name == "gust":
            gc.add_argument("--nonlinear", action="store_true",
                            help="the nonlinear coupled march instead of the linear model")
        gc.add_argument("--duration", type=positive_float("s"), default=None,
                        help="simulated time (s), default (L + 12 m) / U + 3 s")
        _aircraft_mesh_options(gc)
        if name == "gust":
            gc.add_argument("--out", type=output_file, default=None, help="histories (.npz)")
        gc.add_argument("--plot", type=output_file, default=None, help="figure (.png)")
        gc.add_argument("--json", action="store_true")
    return p


# commands whose programs run once each and briefly, so that compiling them is nearly all of
# their cost: XLA's backend level 0 (jaxsharp._xla.prefer_cheap_compile). Empty cache, CPU s
# (README): `trim hale` 44 -> 23, the demo 302 -> 182-191, the same printed results
CHEAP_COMPILE_COMMANDS = ("demo", "trim", "modes", "aero")


def main(argv=None) -> int:
    """Parse and check the command line (a bad one exits with code 2 and one line on stderr
    before anything is built or compiled), then run the command. The commands of
    :data:`CHEAP_COMPILE_COMMANDS` compile at XLA's cheapest level but for time marches
    (:func:`jaxsharp._xla.prefer_cheap_compile`; in a fresh process only: the CPU client does
    not exist yet)."""
    if (sys.argv[1:] if argv is None else list(argv))[:1] in [[c] for c in
                                                               CHEAP_COMPILE_COMMANDS]:
        from ._xla import prefer_cheap_compile

        prefer_cheap_compile()
    args, unknown = build_parser().parse_known_args(argv)
    if unknown:
        problem = (f"unrecognized arguments: {' '.join(unknown)} (see '{args.parser.prog} "
                   "--help')")
    else:
        problem = args.check(args) if args.check is not None else None
    if problem:
        args.parser.error(problem)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
