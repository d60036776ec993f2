"""Linear against nonlinear gust encounters of the trimmed ``hale`` (issue: gust encounters):
the critical 1-cos gust at growing intensity until the nonlinear march departs or fails, and a
fly-through of Allen's thermal with the flight path integrated.

Run: ``.venv/bin/python benchmarks/gust_nonlinear.py [--ratios 0.01,0.05,...] [--no-thermal]
[--no-gusts]``.

The small mesh of the tests (8 wing elements, M = 1, 12 frozen wake rows, U dt = c, 30 m/s):
one trim, one linearization with gust inputs (:class:`jaxsharp.encounter.LinearGustModel`),
the critical length at 0.01 U, then for every intensity ``w / U`` the nonlinear coupled march
(:func:`jaxsharp.coupled.simulate` from the trim, strong coupling, prescribed wake shed along
the flown path, trim thrust held; 5 s) through the upward and the downward gust, against the
linear response scaled by the intensity. Printed per intensity: peak |dRBM| and |d tip
deflection| (linear, nonlinear up, nonlinear down), and the measured causes of the departure:
the total tip deflection (% of the 16 m semispan), the largest pitch and flight-path-angle
changes (the frozen wake of the linear model assumes neither), the largest rotation of the
propellers' sections (the thrust follows them: the thrust's vertical component change in N
against the lift change), the beam's Newton iterations per step, and the wing's wake
against the tail (the smallest height of the wake shed from the wing root's trailing edge
along the flown path, convected by the gust, above the tail's mid-chord: when it first reaches
the tail / the smallest @ its time in s / the last, m; the frozen wake of the linear model
keeps the first). A march that fails (beam
Newton not converged, non-finite loads) is reported with its step, and the larger intensities
are not run.

The thermal: :class:`jaxsharp.gust.AllenThermal` (w* 1.5 m/s, mixing layer 1500 m deep, the
aircraft 600 m above the ground, the axis on the flight path 150 m ahead), 12 s. The nonlinear
march meets the field where the aircraft is (its lattice in G moves along the integrated
flight path); the linear model meets it along the reference path. Altitude, pitch and RBM
histories compared (``--plot FILE`` draws them).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

MESH = dict(n_wing=8, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=1)
M_WAKE = 12
U = 30.0
SEMISPAN = 16.0


def _setup():
    import jax.numpy as jnp

    import jaxsharp.encounter as en
    from jaxsharp.cases import hale
    from jaxsharp.coupled import trim

    model = hale(**MESH)
    sol = trim(model, jnp.asarray(U))
    return model, sol, en.linear_gust_model(model, U, m_wake=M_WAKE, trim_solution=sol)


NUMERICAL_DAMPING = 0.0  # Newmark alpha of the marches (--numerical-damping)


def _march(model, sol, g, field, n_steps):
    """The nonlinear march (that of :func:`jaxsharp.encounter.nonlinear_encounter`, the same
    compiled program) keeping the solution: (sensor response, outputs, first failed step or
    None)."""
    import numpy as np

    from jaxsharp.coupled import CoupledSystem, NewmarkBeta, simulate
    from jaxsharp.encounter._response import _nonlinear_response

    system = CoupledSystem(model, g.dt, m_wake=M_WAKE, integrator=NewmarkBeta(NUMERICAL_DAMPING))
    s0 = system.init_trimmed(sol, U)
    out = simulate(system, s0, n_steps, gust=field, throw=False)
    failed = np.asarray(out.outputs.newton_result) != 0
    first = int(np.argmax(failed)) + 1 if failed.any() else None
    resp = _nonlinear_response(model, s0.outputs, out.outputs, g.dt, None)
    return resp, s0.outputs, out.outputs, first


def _thrust_vertical(model, out0, outs):
    """The change of the propellers' total thrust z_a component (N) and the largest change of
    their thrust direction (deg) over the march: the thrust follows its section's rotation."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxsharp.rotation import crv_to_dcm

    idx = np.asarray(model.thrust_nodes, int)

    def thrust_a(q, t):
        rot = jax.vmap(crv_to_dcm)(q[idx, 3:])
        return t[:, None] * jnp.einsum("pij,pj->pi", rot, model.thrust_direction)

    f0 = thrust_a(out0.q, out0.thrust)
    f = jax.vmap(thrust_a)(outs.q, outs.thrust)
    d0 = f0 / jnp.linalg.norm(f0, axis=-1, keepdims=True)
    d = f / jnp.linalg.norm(f, axis=-1, keepdims=True)
    angle = jnp.degrees(jnp.arccos(jnp.clip(jnp.sum(d * d0[None], -1), -1.0, 1.0)))
    return (np.asarray(f[..., 2].sum(-1) - f0[:, 2].sum()), float(angle.max()))


def _wake_tail_gap(out0, outs, field, dt, g_velocity):
    """Height (m) of the wing's wake above the tail's mid-chord (< 0: below) when the wake first
    reaches the tail, its smallest magnitude over the march and its time (s), and the last
    (before a failure): the wake shed from the wing root's trailing edge (0.5 m aft of
    the origin of A) along the flown path, convected by the gust alone (the prescribed wake:
    the air at rest in G but for the gust), at the tail's (10, 0, 1) m of A, per step."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxsharp.rotation import euler_to_dcm

    pos = np.concatenate([np.asarray(out0.position_g)[None], np.asarray(outs.position_g)])
    eul = np.concatenate([np.asarray(out0.euler)[None], np.asarray(outs.euler)])
    ts = np.concatenate([[float(out0.time)], np.asarray(outs.time)])
    ok = np.all(np.isfinite(pos), 1) & np.all(np.isfinite(eul), 1)
    n = int(np.argmin(ok)) if not ok.all() else len(ts)  # the steps before a failure
    pos, eul, ts = pos[:n], eul[:n], ts[:n]
    c_ga = np.asarray(jax.vmap(euler_to_dcm)(jnp.asarray(eul)))
    te = pos + c_ga @ np.array([0.5, 0.0, 0.0])
    tail = pos + c_ga @ np.array([10.0, 0.0, 1.0])
    d = np.asarray(g_velocity) / np.linalg.norm(np.asarray(g_velocity))
    wake = te.copy()
    gaps = np.full(len(ts), np.nan)
    dt = float(dt)
    for k in range(1, len(ts)):
        w = np.asarray(field(jnp.asarray(wake), ts[k]))  # every point: one shape, one program
        wake[:k] += dt * w[:k]  # the points shed before t_k
        s_w, s_t = wake[:k + 1] @ d, tail[k] @ d
        if s_w.min() < s_t < s_w.max():  # the wake reaches the tail
            order = np.argsort(s_w)
            gaps[k] = np.interp(s_t, s_w[order], wake[:k + 1, 2][order]) - tail[k, 2]
    valid = np.flatnonzero(np.isfinite(gaps))
    i = valid[int(np.argmin(np.abs(gaps[valid])))]
    return float(gaps[valid[0]]), float(gaps[i]), float(ts[i] - ts[0]), float(gaps[valid[-1]])


def _gap(x):
    return f"{x[0]:+.2f}/{x[1]:+.2f}@{x[2]:.2f}/{x[3]:+.2f}"


def gust_table(model, sol, g, ratios, length):
    import numpy as np

    import jaxsharp.encounter as en

    n = int(round(5.0 / float(g.dt)))
    sens = ("root_bending_moment", "tip_deflection")
    unit = en.linear_encounter(g, en.one_minus_cosine(g, 1.0, length), n)
    lin_rbm = float(en.peak(unit, "root_bending_moment"))
    lin_tip = float(en.peak(unit, "tip_deflection"))
    y_op = dict(zip(g.sensors, np.asarray(g.y_op), strict=True))
    rows = []
    print(f"critical gust {length:.2f} m, 5 s marches ({n} steps); linear per m/s: "
          f"{lin_rbm:.3f} N m, {lin_tip:.4f} m; trim RBM {y_op['root_bending_moment']:.1f} N m, "
          f"tip {y_op['tip_deflection']:.3f} m")
    print(f"{'w/U':>5} {'RBM lin':>8} {'nl up':>8} {'nl down':>8} {'tip lin':>7} {'nl up':>7} "
          f"{'nl down':>7} {'tip tot %':>9} {'dpitch':>6} {'dgamma':>6} {'thr deg':>7} "
          f"{'dFz thr':>7} {'dlift':>7} {'newton':>6} {'s/march':>7} {'wake-tail up':>11} "
          f"{'down':>11}", flush=True)
    for ratio in ratios:
        w = ratio * U
        res = {}
        for sign, down in (("up", False), ("down", True)):
            t0 = time.perf_counter()
            field = en.one_minus_cosine(g, w, length, downward=down)
            resp, out0, outs, failed = _march(model, sol, g, field, n)
            res[sign] = (resp, out0, outs, failed, time.perf_counter() - t0)
        resp, out0, outs, failed, sec = res["up"]
        down = res["down"][0]
        tip = y_op["tip_deflection"] + np.asarray(resp["tip_deflection"])
        tip_total = float(np.max(np.abs(tip)))
        dpitch = float(np.degrees(np.max(np.abs(np.asarray(resp["pitch"])))))
        dgamma = float(np.degrees(np.max(np.abs(np.asarray(resp["vertical_velocity_g"]))) / U))
        dfz, thr_deg = _thrust_vertical(model, out0, outs)
        dlift = np.asarray(outs.lift) - float(out0.lift)
        newton = int(np.max(np.asarray(outs.newton_steps)))
        gaps = [_wake_tail_gap(res[k][1], res[k][2], en.one_minus_cosine(
            g, w, length, downward=k == "down"), g.dt, g.velocity_g) for k in ("up", "down")]
        r = dict(ratio=ratio, rbm_lin=w * lin_rbm, rbm_up=float(en.peak(resp, sens[0])),
                 rbm_down=float(en.peak(down, sens[0])), tip_lin=w * lin_tip,
                 tip_up=float(en.peak(resp, sens[1])), tip_down=float(en.peak(down, sens[1])),
                 tip_total_pct=100 * tip_total / SEMISPAN, dpitch=dpitch, dgamma=dgamma,
                 thrust_deg=thr_deg, dfz_thrust=float(np.abs(dfz).max()),
                 dlift=float(np.abs(dlift).max()), newton=newton,
                 failed=(failed, res["down"][3]), sec=sec, gaps=gaps)
        rows.append(r)
        flag = "" if failed is None and res["down"][3] is None else \
            f"  FAILED at step up {failed}, down {res['down'][3]}"
        print(f"{ratio:5.2f} {r['rbm_lin']:8.2f} {r['rbm_up']:8.2f} {r['rbm_down']:8.2f} "
              f"{r['tip_lin']:7.3f} {r['tip_up']:7.3f} {r['tip_down']:7.3f} "
              f"{r['tip_total_pct']:9.1f} {dpitch:6.2f} {dgamma:6.2f} {thr_deg:7.2f} "
              f"{r['dfz_thrust']:7.2f} {r['dlift']:7.1f} {newton:6d} {sec:7.1f} "
              f"{_gap(gaps[0])} {_gap(gaps[1])}{flag}",
              flush=True)
        if failed is not None or res["down"][3] is not None:
            break
    print("ratios nonlinear / linear (up, down): " + "; ".join(
        f"{r['ratio']:g}: RBM {r['rbm_up'] / r['rbm_lin']:.4f}, {r['rbm_down'] / r['rbm_lin']:.4f}"
        f" tip {r['tip_up'] / r['tip_lin']:.4f}, {r['tip_down'] / r['tip_lin']:.4f}"
        for r in rows))
    return rows


def thermal_fly_through(model, sol, g, plot=None):
    import numpy as np

    import jaxsharp.encounter as en
    from jaxsharp.gust import AllenThermal

    d = np.asarray(g.velocity_g) / np.linalg.norm(np.asarray(g.velocity_g))
    ahead = 150.0 * d
    th = AllenThermal(1.5, 1500.0, centre_g=ahead + np.array([0.0, 0.0, -600.0]))
    n = int(round(12.0 / float(g.dt)))
    sens = ("altitude", "pitch", "root_bending_moment", "tip_deflection", "vertical_velocity_g")
    t0 = time.perf_counter()
    li = en.linear_encounter(g, th, n, sensors=sens)
    t_lin = time.perf_counter() - t0
    t0 = time.perf_counter()
    nl, out0, outs, failed = _march(model, sol, g, th, n)
    t_nl = time.perf_counter() - t0
    print(f"Allen thermal (w* 1.5 m/s, zi 1500 m, 600 m up, 150 m ahead), 12 s ({n} steps): "
          f"linear {t_lin:.1f} s, nonlinear {t_nl:.1f} s (compile included)"
          + ("" if failed is None else f"; nonlinear FAILED at step {failed}"))
    print(f"{'sensor':22s} {'lin peak':>10} {'nl peak':>10} {'nl/lin-1':>9} {'hist diff':>9} "
          f"{'lin end':>10} {'nl end':>10}")
    out = {}
    for s in sens:
        a, b = np.asarray(li[s]), np.asarray(nl[s])
        pa, pb = np.abs(a).max(), np.abs(b).max()
        hist = np.abs(a - b).max() / pa
        scale = np.degrees(1.0) if s == "pitch" else 1.0
        out[s] = dict(lin=pa * scale, nl=pb * scale, rel=pb / pa - 1, hist=hist,
                      lin_end=a[-1] * scale, nl_end=b[-1] * scale)
        print(f"{s + (' (deg)' if s == 'pitch' else ''):22s} {pa * scale:10.4g} "
              f"{pb * scale:10.4g} {pb / pa - 1:+9.2%} {hist:9.2%} {a[-1] * scale:10.4g} "
              f"{b[-1] * scale:10.4g}")
    # where the aircraft is: the flown path against the reference one
    pos = np.asarray(outs.position_g)
    ref = np.asarray(out0.position_g)[None] + np.asarray(g.velocity_g)[None] * (
        np.asarray(outs.time) - float(out0.time))[:, None]
    off = pos - ref
    print(f"flown path - reference path at the end: along {off[-1] @ d:+.2f} m, up "
          f"{off[-1, 2]:+.2f} m (largest |offset| {np.linalg.norm(off, axis=1).max():.2f} m)")
    if plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
        for ax, s, lab, sc in zip(axes, ("altitude", "pitch", "root_bending_moment"),
                                  ("dh (m)", "d pitch (deg)", "dRBM (N m)"),
                                  (1.0, np.degrees(1.0), 1.0), strict=True):
            ax.plot(li.ts, sc * np.asarray(li[s]), label="linear")
            ax.plot(nl.ts, sc * np.asarray(nl[s]), "--", label="nonlinear")
            ax.set_ylabel(lab)
        axes[0].legend()
        axes[-1].set_xlabel("time (s)")
        fig.tight_layout()
        fig.savefig(plot, dpi=110)
        print(f"figure: {plot}")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ratios", default="0.01,0.05,0.1,0.2,0.3,0.4,0.5,0.6,0.8,1.0",
                   help="gust intensities w / U, increasing (stops at the first failure)")
    p.add_argument("--no-gusts", action="store_true")
    p.add_argument("--no-thermal", action="store_true")
    p.add_argument("--plot", default=None, help="PNG of the thermal's histories")
    p.add_argument("--numerical-damping", type=float, default=0.0,
                   help="Newmark alpha of the gust marches (default 0: average acceleration; "
                        "0.02 carries the 0.4 U downward gust through, README)")
    args = p.parse_args()
    global NUMERICAL_DAMPING
    NUMERICAL_DAMPING = args.numerical_damping
    import jax.numpy as jnp

    import jaxsharp.encounter as en

    c0, w0 = time.process_time(), time.perf_counter()
    model, sol, g = _setup()
    # the programs of tests/test_encounter.py (200 steps, lengths every 10 m)
    crit = en.critical_gust_length(g, 0.01 * U, 200, lengths=jnp.arange(10.0, 201.0, 10.0))
    print(f"setup (trim, linear model, critical length {float(crit.length):.2f} m): "
          f"{time.perf_counter() - w0:.0f} s", flush=True)
    if not args.no_gusts:
        c1, w1 = time.process_time(), time.perf_counter()
        gust_table(model, sol, g, [float(r) for r in args.ratios.split(",")],
                   float(crit.length))
        print(f"gust table: {time.process_time() - c1:.0f} s CPU, "
              f"{time.perf_counter() - w1:.0f} s wall", flush=True)
    if not args.no_thermal:
        c1, w1 = time.process_time(), time.perf_counter()
        thermal_fly_through(model, sol, g, args.plot)
        print(f"thermal: {time.process_time() - c1:.0f} s CPU, "
              f"{time.perf_counter() - w1:.0f} s wall")
    print(f"total: {time.process_time() - c0:.0f} s CPU, {time.perf_counter() - w0:.0f} s wall")


if __name__ == "__main__":
    main()
