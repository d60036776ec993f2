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
    from .cases import get_case

    try:
        return get_case(name, **kwargs)
    except ValueError as err:
        raise SystemExit(f"jaxsharp: {err}") from None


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


def modes_result(name: str, n_modes: int = 8, n_elements: int | None = None) -> dict:
    """Structural natural frequencies of a built-in case about its reference state."""
    from .beam import natural_modes

    kwargs = {} if n_elements is None else {"n_elements": n_elements}
    model = _case(name, **kwargs)
    modes = natural_modes(model.beam, n_modes=n_modes)
    omega = np.asarray(modes.omega_rad_s)
    labels = list(modes.labels) if modes.labels is not None else [""] * len(omega)
    return {"case": name, "omega_rad_s": [float(w) for w in omega],
            "frequency_hz": [float(w / (2 * np.pi)) for w in omega], "labels": labels,
            "n_elements": int(model.beam.n_elements)}


def cmd_modes(args) -> int:
    res = modes_result(args.case, args.n_modes)

    def table(r):
        print(f"natural modes of '{r['case']}' (reference state)")
        print(f"{'#':>3} {'omega [rad/s]':>14} {'f [Hz]':>10}  label")
        for i, (w, f, lab) in enumerate(zip(r["omega_rad_s"], r["frequency_hz"], r["labels"],
                                            strict=True)):
            print(f"{i + 1:>3} {w:>14.4f} {f:>10.4f}  {lab}")

    _emit(res, args.json, table)
    return 0


def aero_result(name: str, alpha_deg: float, u_inf: float | None = None) -> dict:
    """Steady rigid aerodynamics (VLM, horseshoe wakes) of a built-in case at ``alpha_deg``."""
    import jax.numpy as jnp

    from .beam import reference_state
    from .coupled import lattice
    from .uvlm import steady_aero

    model = _case(name)
    speed = 30.0 if u_inf is None else float(u_inf)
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


def trim_result(name: str, rigid: bool = False, u_inf: float | None = None) -> dict:
    """Trimmed level flight of a built-in free-flying case (quasi-Newton trim, steady VLM)."""
    import jax.numpy as jnp

    from .coupled import trim, wing_summary

    model = _case(name)
    if not model.free_flying:
        raise SystemExit(f"jaxsharp: case '{name}' is a clamped wing; trim needs a free-flying "
                         "aircraft (e.g. hale).")
    if rigid:
        # the same aircraft with all stiffness x 1e3 (as the hale-rigid case)
        model = _case(name, stiffness_factor=1e3)
    speed = 30.0 if u_inf is None else float(u_inf)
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
                    twist_rate: float = 0.0, out: str | None = None,
                    plot: str | None = None, chunk: int = 40) -> dict:
    """Nonlinear coupled time march of a clamped built-in wing (UVLM + Newmark beam, weak
    coupling, prescribed wake of 12 chords, U dt = c / m_chordwise) from its undeformed shape
    with the steady wake: an optional vertical 1-cos gust (amplitude m/s, length m, front at
    the leading edge at t = 0) and an optional tip twist-rate perturbation (rad/s). The march
    runs in chunks of ``chunk`` steps of one compiled program (progress on stderr)."""
    import equinox as eqx
    import jax.numpy as jnp

    from .coupled import (
        CoupledSettings,
        coupled_initial_state,
        coupled_simulate,
        freestream_a,
    )
    from .gust import OneMinusCosine

    model = _case(name)
    if model.free_flying:
        raise SystemExit(f"jaxsharp: simulate supports clamped wings for now; '{name}' is a "
                         "free-flying aircraft (its time march is available from Python: "
                         "jaxsharp.coupled.coupled_simulate after trim).")
    if u_inf <= 0 or duration <= 0:
        raise SystemExit("jaxsharp: --u-inf and --time must be > 0.")
    model = _case(name, n_elements=n_elements, m_chordwise=m_chordwise)
    chord = float(np.max(np.ptp(np.asarray(model.surfaces[0].offsets_a)[..., 0], axis=0)))
    dt = chord / m_chordwise / u_inf
    n_steps = max(int(round(duration / dt)), 1)
    n_chunks = -(-n_steps // chunk)
    settings = CoupledSettings(free_flying=False, m_wake=12 * m_chordwise)
    u_inf_a = freestream_a(jnp.asarray(u_inf), jnp.deg2rad(alpha_deg))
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
    state = coupled_initial_state(model, dt, settings, q_dot=q_dot, u_inf_a=u_inf_a,
                                  field=field)
    march = eqx.filter_jit(lambda m, s: coupled_simulate(m, s, dt, chunk, settings,
                                                         u_inf_a=u_inf_a, field=field,
                                                         throw=False))
    outs, t0 = [], time.perf_counter()
    for k in range(n_chunks):
        sol = march(model, state)
        state = sol.final
        outs.append(jax_to_numpy(sol.outputs))
        failed = int(np.max(outs[-1]["newton_result"]))
        _log(f"  [{'#' * (20 * (k + 1) // n_chunks):<20}] {k + 1}/{n_chunks} chunks, "
             f"t = {float(outs[-1]['time'][-1]):.3f} s, {time.perf_counter() - t0:.1f} s")
        if failed:
            raise SystemExit(f"jaxsharp: the march failed at t <= {outs[-1]['time'][-1]:.3f} "
                             "s (beam Newton or non-finite loads); reduce --time or the input.")
    hist = {key: np.concatenate([o[key] for o in outs]) for key in outs[0]}
    result = {"case": name, "u_inf_m_s": u_inf, "alpha_deg": alpha_deg, "dt_s": dt,
              "n_steps": int(len(hist["time"])),
              "tip_deflection_m": {"final": float(hist["tip_deflection"][-1]),
                                   "max": float(hist["tip_deflection"].max()),
                                   "min": float(hist["tip_deflection"].min())},
              "tip_twist_deg_final": float(np.rad2deg(hist["q"][-1, -1, 4])),
              "root_bending_moment_n_m_max": float(np.abs(hist["root_moment_b"][:, 1]).max()),
              "lift_n_final": float(hist["lift"][-1])}
    if out:
        np.savez(out, **hist)
        result["histories_file"] = out
    if plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
        axes[0].plot(hist["time"], hist["tip_deflection"])
        axes[0].set_ylabel("tip deflection (m)")
        axes[1].plot(hist["time"], np.rad2deg(hist["q"][:, -1, 4]))
        axes[1].set_ylabel("tip twist (deg)")
        axes[2].plot(hist["time"], hist["root_moment_b"][:, 1])
        axes[2].set_ylabel("root bending (N m)")
        axes[2].set_xlabel("time (s)")
        fig.suptitle(f"{name}: U = {u_inf} m/s")
        fig.savefig(plot, dpi=100)
        plt.close(fig)
        result["plot_file"] = plot
    return result


def jax_to_numpy(tree) -> dict:
    """Outputs module -> dict of numpy arrays (field name -> array)."""
    import dataclasses

    return {f.name: np.asarray(getattr(tree, f.name)) for f in dataclasses.fields(tree)}


def cmd_simulate(args) -> int:
    res = simulate_result(args.case, u_inf=args.u_inf, alpha_deg=args.alpha_deg,
                          duration=args.time, m_chordwise=args.m_chordwise,
                          n_elements=args.n_elements, gust_amplitude=args.gust_amplitude,
                          gust_length=args.gust_length, twist_rate=args.twist_rate,
                          out=args.out, plot=args.plot)

    def table(r):
        d = r["tip_deflection_m"]
        print(f"time march of '{r['case']}' at U = {r['u_inf_m_s']} m/s, alpha = "
              f"{r['alpha_deg']} deg: {r['n_steps']} steps of {r['dt_s']:.4g} s")
        print(f"  tip deflection final / max / min  {d['final']:.4f} / {d['max']:.4f} / "
              f"{d['min']:.4f} m")
        print(f"  tip twist (final)                 {r['tip_twist_deg_final']:.4f} deg")
        print(f"  max |root bending moment|         {r['root_bending_moment_n_m_max']:.2f} N m")
        print(f"  lift (final)                      {r['lift_n_final']:.2f} N")
        for key in ("histories_file", "plot_file"):
            if key in r:
                print(f"  {key.replace('_', ' ')}: {r[key]}")

    _emit(res, args.json, table)
    return 0


def demo_result() -> dict:
    """The most complete analysis available, on built-in cases with fast settings."""
    from .beam import solve_static, zero_loads

    out = {}
    t0 = time.perf_counter()
    _log("[1/5] Patil wing: clamped natural frequencies (32 elements)")
    out["patil_modes"] = modes_result("patil-wing", n_modes=6, n_elements=32)
    _log("[2/5] Patil wing: large static deflection under a vertical dead tip load")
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
    _log("[3/5] Patil wing: steady rigid aerodynamics at 2 deg, 25 m/s")
    out["patil_aero"] = aero_result("patil-wing", 2.0, 25.0)
    _log("[4/5] HALE test aircraft: trimmed level flight at 30 m/s, 20 km")
    out["hale_trim"] = trim_result("hale")
    _log("[5/5] Patil wing: nonlinear gust response (UVLM + beam time march, 1-cos gust)")
    out["patil_gust"] = simulate_result("patil-wing", u_inf=20.0, alpha_deg=0.0, duration=0.5,
                                        m_chordwise=4, n_elements=4, gust_amplitude=1.0,
                                        gust_length=4.0)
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
        print(f"\nHALE aircraft trimmed at {t['u_inf_m_s']} m/s: alpha = {t['alpha_deg']:.3f} deg,"
              f" elevator = {t['elevator_deg']:.3f} deg, thrust = {t['thrust_n']:.3f} N per "
              f"propeller, tip deflection = {t.get('tip_deflection_m', float('nan')):.3f} m, "
              f"root bending = {t.get('root_element_bending_moment_n_m', float('nan')):.1f} N m")
        g = r["patil_gust"]
        print(f"\nPatil wing in a 1 m/s, 4 m 1-cos gust at 20 m/s ({g['n_steps']} coupled steps):"
              f" peak tip deflection {g['tip_deflection_m']['max']:.4f} m, peak root bending "
              f"{g['root_bending_moment_n_m_max']:.2f} N m")
        print(f"\n(wall time {r['wall_time_s']:.1f} s including compilation)")

    _emit(res, args.json, table)
    return 0


# ----------------------------------------------------------------------------------------------
# parser
# ----------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jaxsharp", description="Differentiable aeroelasticity and "
                                "flight dynamics of very flexible aircraft.")
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="the main job on built-in cases, fast settings")
    d.add_argument("--json", action="store_true")
    d.set_defaults(func=cmd_demo)
    c = sub.add_parser("cases", help="built-in cases with one line each")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_cases)
    m = sub.add_parser("modes", help="structural natural frequencies of a case")
    m.add_argument("case")
    m.add_argument("--n-modes", type=int, default=8)
    m.add_argument("--json", action="store_true")
    m.set_defaults(func=cmd_modes)
    a = sub.add_parser("aero", help="steady rigid aerodynamics: cl, cdi, lift_n")
    a.add_argument("case")
    a.add_argument("--alpha-deg", type=float, required=True)
    a.add_argument("--u-inf", type=float, default=None, help="free-stream speed (m/s), default 30")
    a.add_argument("--json", action="store_true")
    a.set_defaults(func=cmd_aero)
    t = sub.add_parser("trim", help="trimmed level flight: alpha, elevator, thrust, deflection")
    t.add_argument("case")
    t.add_argument("--rigid", action="store_true", help="all stiffness x 1e3")
    t.add_argument("--u-inf", type=float, default=None, help="flight speed (m/s), default 30")
    t.add_argument("--json", action="store_true")
    t.set_defaults(func=cmd_trim)
    s = sub.add_parser("simulate", help="nonlinear coupled time march of a clamped wing "
                       "(gust or twist perturbation); histories to a file and a plot")
    s.add_argument("case")
    s.add_argument("--u-inf", type=float, default=25.0, help="free stream (m/s)")
    s.add_argument("--alpha-deg", type=float, default=1.0)
    s.add_argument("--time", type=float, default=2.0, help="duration (s)")
    s.add_argument("--m-chordwise", type=int, default=8)
    s.add_argument("--n-elements", type=int, default=8)
    s.add_argument("--gust-amplitude", type=float, default=0.0, help="1-cos gust (m/s)")
    s.add_argument("--gust-length", type=float, default=10.0, help="gust length (m)")
    s.add_argument("--twist-rate", type=float, default=0.0, help="tip twist-rate kick (rad/s)")
    s.add_argument("--out", default=None, help="histories (.npz)")
    s.add_argument("--plot", default=None, help="figure (.png)")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_simulate)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
