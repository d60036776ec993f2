"""Convergence of the critical gust (issue: gust encounters): the critical 1-cos gust length and
its peak root bending moment variation at 0.01 U, and the flexible short-period eigenvalue, of
the trimmed ``hale`` against the chordwise panels M, the spanwise wing elements, the time step
and the frozen wake's length, one parameter at a time from the small mesh of the tests, then
the finest combination.

Run: ``.venv/bin/python benchmarks/gust_convergence.py [--variants KEY,KEY,...] [--list]``.

Every variant: :func:`jaxsharp.coupled.trim` at 30 m/s, the linearization with gust inputs
(:func:`jaxsharp.linear.linearize_trimmed_aircraft`, strong coupling, frozen wake whose first
row follows the trailing edge), :func:`jaxsharp.encounter.critical_gust_length` over 10-200 m
(every 5 m, then golden section to 1e-3 m) of 6.67 s encounters, and the short period of
:func:`jaxsharp.linear.aircraft_stability`. Tail, fin and fuselage keep the small mesh's 2, 1
and 2 elements; the chord is 1 m, so ``U dt / c`` is the time step in chords and the wake's
length is ``rows U dt``. Each new mesh or wake row count is a new compile (minutes); a time
step alone is not (it is traced). The CPU and wall time of each variant are printed with it.

Columns: ``RBM trim`` and ``peak dRBM`` (N m) are those of the starboard root element, whose
constant moment is its mean over the element (the moment l/2 from the root: 2 m with 8 wing
elements, 1 m with 16); ``at root`` is the critical gust's peak extrapolated linearly to the
root from that element's and the next one's (l/2 and 3l/2) histories.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

U = 30.0  # m/s, HALE_SPEED
DURATION = 20.0 / 3.0  # s: 200 steps of c / U (the tests' encounters)
SMALL = dict(n_wing=8, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=1)

# key: (label, mesh changes, U dt / c, wake rows)
VARIANTS = {
    "small": ("small mesh (tests)", {}, 1.0, 12),
    "wake8": ("wake 8 rows (8 c)", {}, 1.0, 8),
    "wake24": ("wake 24 rows (24 c)", {}, 1.0, 24),
    "dt2": ("U dt = c/2, 24 rows (12 c)", {}, 0.5, 24),
    "dt2short": ("U dt = c/2, 12 rows (6 c)", {}, 0.5, 12),
    "span16": ("16 wing elements", {"n_wing": 16}, 1.0, 12),
    "m2": ("M = 2", {"m_chordwise": 2}, 1.0, 12),
    "m2dt2": ("M = 2, U dt = c/2, 24 rows", {"m_chordwise": 2}, 0.5, 24),
    "m4": ("M = 4", {"m_chordwise": 4}, 1.0, 12),
    "m4dt4": ("M = 4, U dt = c/4, 48 rows (12 c)", {"m_chordwise": 4}, 0.25, 48),
    "finest": ("16 wing el., M = 2, U dt = c/2, 24 rows", {"n_wing": 16, "m_chordwise": 2},
               0.5, 24),
}
# ordered so that variants sharing a compiled trim or linearization follow each other
DEFAULT = ("small", "dt2short", "wake8", "wake24", "dt2", "span16", "m2", "m2dt2", "m4", "m4dt4",
           "finest")


def _root_elements(model):
    """The starboard wing's root element and the next one outboard (beam element indices)."""
    import numpy as np

    import jaxsharp.encounter as en

    nodes = list(next(s for s in model.surfaces if s.name == "wing").nodes)
    i = nodes.index(model.reference_node)
    en_ = np.asarray(model.beam.element_nodes)
    nxt = [e for e in range(len(en_)) if set(en_[e].tolist()) == {nodes[i + 1], nodes[i + 2]}]
    return en.wing_monitors(model)["root_element"], nxt[0]


def run_variant(key, trims):
    import jax.numpy as jnp
    import numpy as np

    import jaxsharp.encounter as en
    import jaxsharp.linear as jl
    from jaxsharp.cases import hale
    from jaxsharp.coupled import trim

    label, change, dt_chords, rows = VARIANTS[key]
    mesh = {**SMALL, **change}
    c0, w0 = time.process_time(), time.perf_counter()
    mkey = tuple(sorted(mesh.items()))
    if mkey not in trims:
        model = hale(**mesh)
        trims[mkey] = (model, trim(model, jnp.asarray(U)))
    model, sol = trims[mkey]
    chord = 1.0
    dt = dt_chords * chord / U
    lin = jl.linearize_trimmed_aircraft(model, U, m_wake=rows, dt=dt, trim_solution=sol,
                                        check_equilibrium=False, gust=True)
    g = en.gust_model_from_linearization(lin.system, model, lin.state, U)
    n_steps = int(round(DURATION / dt))
    crit = en.critical_gust_length(g, 0.01 * U, n_steps, lengths=jnp.arange(10.0, 201.0, 5.0))
    length, peak = float(crit.length), float(crit.peak)
    # the root element's moment is its mean over the element (its midpoint, l/2 from the root):
    # extrapolated to the root from the next element's (3 l / 2), on the critical gust
    e0, e1 = _root_elements(model)
    resp = en.linear_encounter(g, en.one_minus_cosine(g, 0.01 * U, length), n_steps,
                               sensors=(f"internal_loads_b[{e0},4]", f"internal_loads_b[{e1},4]"))
    extrap = float(np.abs(1.5 * np.asarray(resp.y[:, 0]) - 0.5 * np.asarray(resp.y[:, 1])).max())
    eig = jl.aircraft_stability(lin)
    s = np.asarray(eig.s)
    sp = s[(np.array(eig.labels) == "short period") & (s.imag > 0)]
    sp = complex(sp[0]) if sp.size else complex("nan")
    y_op = dict(zip(g.sensors, np.asarray(g.y_op), strict=True))
    return dict(key=key, label=label, mesh=mesh, dt_chords=dt_chords, rows=rows,
                wake_chords=rows * dt_chords, states=g.n_states,
                gust_points=g.b_gust.shape[1] // 3, alpha_deg=float(np.rad2deg(sol.alpha)),
                rbm_trim=float(y_op["root_bending_moment"]),
                tip_trim=float(y_op["tip_deflection"]), length=length, peak=peak,
                slope=float(crit.dpeak_dlength), sp=sp, peak_root=extrap,
                cpu_s=time.process_time() - c0, wall_s=time.perf_counter() - w0)


HEADER = (f"{'variant':42s} {'states':>6} {'alpha deg':>9} {'RBM trim':>9} {'L_crit m':>8} "
          f"{'peak dRBM':>9} {'at root':>8} {'short period 1/s':>17} {'CPU s':>6} {'wall s':>6}")


def row(r) -> str:
    sp = r["sp"]
    return (f"{r['label']:42s} {r['states']:6d} {r['alpha_deg']:9.3f} {r['rbm_trim']:9.1f} "
            f"{r['length']:8.2f} {r['peak']:9.3f} {r['peak_root']:8.3f} "
            f"{sp.real:8.3f} +- {abs(sp.imag):5.3f}i "
            f"{r['cpu_s']:6.0f} {r['wall_s']:6.0f}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--variants", default=",".join(DEFAULT),
                   help=f"comma-separated keys of {', '.join(VARIANTS)} (default all but m4)")
    p.add_argument("--list", action="store_true", help="list the variants and exit")
    args = p.parse_args()
    if args.list:
        for k, v in VARIANTS.items():
            print(f"{k:9s} {v[0]}")
        return
    keys = [k.strip() for k in args.variants.split(",") if k.strip()]
    bad = [k for k in keys if k not in VARIANTS]
    if bad:
        raise SystemExit(f"gust_convergence: unknown variant '{bad[0]}'; known: "
                         f"{', '.join(VARIANTS)}")
    print("critical 1-cos gust of the trimmed hale at 30 m/s, 0.01 U (seed: 48 m); peak |dRBM| "
          "(N m) on the starboard root element; tail 2, fin 1, fuselage 2 elements")
    print(HEADER, flush=True)
    trims: dict = {}
    c0, w0 = time.process_time(), time.perf_counter()
    for k in keys:
        print(row(run_variant(k, trims)), flush=True)
    print(f"total: {time.process_time() - c0:.0f} s CPU, {time.perf_counter() - w0:.0f} s wall")


if __name__ == "__main__":
    main()
