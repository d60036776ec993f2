"""Convergence of the Pazy wing's deformed flutter at 5 deg in the time step and the wake length.

Run: ``.venv/bin/python benchmarks/pazy_flutter.py [--variants KEY,KEY,...] [--alpha-deg 5]
[--out FILE.json]`` (``--list`` names the variants).

The wing of the tests (``pazy_wing()``: 15 elements, M = 4, gravity off as in the tunnel) at
each speed is deformed by its static aeroelastic equilibrium
(:func:`jaxsharp.coupled.static_continuation`; the equilibrium has no time step and no wake
length in it, so every variant linearizes about the same equilibria), and the coupled UVLM +
beam step with a frozen wake of ``rows`` rows and ``U dt = h`` panel chords is linearized
about it (:func:`jaxsharp.linear.linearize_clamped_wing`). The flutter branch is the least
damped eigenvalue between 20 and 40 Hz (the flap 2 / torsion hump mode; the slow test's
choice), and its crossing of ``Re s = 0`` is found by secant iterations on ``Re s(U)`` from a
bracket (stopped when the speed moves by less than 2 mm/s, or after ``--max-secant``
iterations; the crossing reported is the secant through the last two points). Each row count
is one compile (the time step is traced: ``rows = 64`` serves both ``h = 1/2`` with 8 chords
and ``h = 1`` with 16).

The sequence ``h = 1, 1/2, 1/4`` at 8 chords gives the observed order
``p = log2((U_1 - U_1/2) / (U_1/2 - U_1/4))`` and the Richardson limit
``U_1/4 + (U_1/4 - U_1/2) / (2^p - 1)``; the 16-chord variants give the wake-length effect.
Results are written to ``--out`` (JSON) after every variant, with the wall time and the load.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# key: (label, U dt in panel chords, wake rows, bracket speeds m/s)
VARIANTS = {
    "h1": ("U dt = 1 panel, 8 chords", 1.0, 32, (41.0, 42.0)),
    "h2": ("U dt = 1/2 panel, 8 chords", 0.5, 64, (42.0, 43.0)),
    "h4": ("U dt = 1/4 panel, 8 chords", 0.25, 128, (42.0, 43.0)),
    "h3": ("U dt = 1/3 panel, 8 chords", 1.0 / 3.0, 96, (42.0, 43.0)),
    "h1w16": ("U dt = 1 panel, 16 chords", 1.0, 64, (41.0, 42.0)),
    "h2w16": ("U dt = 1/2 panel, 16 chords", 0.5, 128, (42.0, 43.0)),
}
DEFAULT = "h1,h2,h4,h1w16"
BAND_HZ = (20.0, 40.0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variants", default=DEFAULT)
    ap.add_argument("--alpha-deg", type=float, default=5.0)
    ap.add_argument("--out", default="pazy_flutter.json")
    ap.add_argument("--max-secant", type=int, default=6,
                    help="secant iterations per variant at most (0: linear interpolation)")
    ap.add_argument("--list", action="store_true")
    args = ap.parse_args(argv)
    if args.list:
        for k, (label, _h, rows, br) in VARIANTS.items():
            print(f"{k:7s} {label} ({rows} rows, bracket {br[0]:g}-{br[1]:g} m/s)")
        return 0

    import jax
    import jax.numpy as jnp
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from jaxsharp.cases import pazy_wing
    from jaxsharp.coupled import CoupledSettings, panel_length
    from jaxsharp.linear import eigen, linearize_clamped_wing
    from jaxsharp.linear._wing_flutter import _Equilibria
    from jaxsharp.uvlm import FrozenWake

    f64 = lambda v: jnp.asarray(v, jnp.float64)  # noqa: E731
    model = pazy_wing()
    alpha = f64(np.deg2rad(args.alpha_deg))
    panel = float(panel_length(model))
    m_chord = model.surfaces[0].offsets_a.shape[0] - 1
    # wing_flutter's own chain of equilibria: each speed from the nearest lower one solved
    equilibrium = _Equilibria(model, float(alpha), {})

    lin_fns = {}

    def branch(u, h, rows):
        if rows not in lin_fns:
            settings = CoupledSettings(free_flying=False, m_wake=rows, wake=FrozenWake())
            lin_fns[rows] = jax.jit(lambda u_, q_, a_, pc_, s=settings: linearize_clamped_wing(
                model, u_, s, alpha=a_, q=q_, panel_chord=pc_))
        q = equilibrium(u)
        t0 = time.perf_counter()
        ss = lin_fns[rows](f64(u), q, alpha, f64(panel * h))
        s = np.asarray(eigen(ss, vectors=False).s)
        band = s[(s.imag > 2 * np.pi * BAND_HZ[0]) & (s.imag < 2 * np.pi * BAND_HZ[1])]
        b = complex(band[np.argmax(band.real)])
        print(f"    U = {u:.4f} m/s: s = {b.real:+.4f} {b.imag:+.3f}j 1/s "
              f"({b.imag / 2 / np.pi:.3f} Hz), {int(ss.n_states)} states, "
              f"{time.perf_counter() - t0:.0f} s, load "
              f"{os.getloadavg()[0]:.1f}", flush=True)
        return b

    out = {"alpha_deg": args.alpha_deg, "variants": {}}
    if os.path.exists(args.out):
        out = json.loads(open(args.out).read())
    for key in args.variants.split(","):
        label, h, rows, (u0, u1) = VARIANTS[key]
        print(f"{key}: {label} ({rows} rows)", flush=True)
        t0 = time.perf_counter()
        pts = [(u0, branch(u0, h, rows)), (u1, branch(u1, h, rows))]
        for _ in range(args.max_secant):
            (va, sa), (vb, sb) = pts[-2], pts[-1]
            vn = vb - sb.real * (vb - va) / (sb.real - sa.real)
            vn = float(np.clip(vn, u0 - 3.0, u1 + 3.0))
            pts.append((vn, branch(vn, h, rows)))
            if abs(vn - vb) < 2e-3:
                break
        (va, sa), (vb, sb) = pts[-2], pts[-1]  # the last secant (or interpolation) through them
        w = -sa.real / (sb.real - sa.real)
        vc, sc = va + w * (vb - va), sa + w * (sb - sa)
        out["variants"][key] = {"label": label, "panel_chords_per_step": h, "wake_rows": rows,
                                "wake_chords": rows * h / m_chord, "speed_m_s": vc,
                                "secant_iterations": len(pts) - 2,
                                "frequency_hz": sc.imag / (2 * np.pi), "re_s_at_root": sc.real,
                                "points": [(v, s.real, s.imag) for v, s in pts],
                                "wall_s": time.perf_counter() - t0,
                                "load": os.getloadavg()[0]}
        print(f"  crossing {vc:.3f} m/s, {sc.imag / 2 / np.pi:.3f} Hz "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
        open(args.out, "w").write(json.dumps(out, indent=1))

    v = out["variants"]
    print("\nvariant   U dt (panels)  rows  wake (c)  flutter (m/s)  frequency (Hz)")
    for k, r in v.items():
        print(f"{k:8s}  {r['panel_chords_per_step']:12.3f}  {r['wake_rows']:4d}  "
              f"{r['wake_chords']:8.1f}  {r['speed_m_s']:13.3f}  {r['frequency_hz']:14.3f}")
    if all(k in v for k in ("h1", "h2", "h4")):
        a, b, c = (v[k]["speed_m_s"] for k in ("h1", "h2", "h4"))
        if (a - b) * (b - c) > 0:
            p = math.log2((a - b) / (b - c))
            lim = c + (c - b) / (2 ** p - 1)
            print(f"observed order p = {p:.2f}; Richardson limit {lim:.3f} m/s "
                  f"(first order: {2 * c - b:.3f} m/s)")
            out["observed_order"], out["richardson_m_s"] = p, lim
            out["richardson_first_order_m_s"] = 2 * c - b
            open(args.out, "w").write(json.dumps(out, indent=1))
        else:
            print("the sequence is not monotone: no observed order")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
