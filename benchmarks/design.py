"""Structural-design benchmark (issue 13): the cost of one full gradient of the design study's
constraints against one evaluation of them, and the whole optimisation's wall time, in one run.

Run: ``.venv/bin/python benchmarks/design.py [--no-flutter] [--repeats 3] [--iterations 30]``.

The design study of :func:`jaxsharp.design.optimize` on the small hale mesh (8 wing elements,
M = 1) and the 4-element clamped wing (M = 4 for flutter, 8-chord frozen wake): 4 design
variables (log-linear skin and web laws). Each row: compile (first call minus a steady call),
the median steady wall time of ``--repeats`` calls (``block_until_ready``), and the steady cost
relative to one evaluation of the same response. The gradient rows are what SLSQP asks for:
the mass by ``jax.grad``; the trim by ``jax.jacfwd`` (implicit function theorem: 4 tangent
solves on one factorisation-free GMRES each); the divergence speed by ``jax.grad`` through the
eigenvalue perturbation; the flutter speed by one ``jax.jvp`` per variable (implicit function
theorem on Re s(V) = 0, a jvp of the jacfwd linearization each). The last row is the whole
``optimize`` call (its compiles are cached by then).

The gust rows (``--gust-bound``, N m; ``--no-gust`` leaves them out): the peak gust root bending
moment constraint of :class:`jaxsharp.design.GustConstraint` (1-cos gusts of 30, 46, 70 m at
0.01 U on the linear gust model, 8 frozen wake rows), open loop, and the joint design's three
constraints (:class:`jaxsharp.design.GLADesign`: RBM -> aileron_sym P law, the gain a design
variable; gust, aileron and closed-loop eigenvalue constraints) at a gain of -0.1 x 10 deg /
bound. An evaluation is the re-trim, the linearization and the marches (the model's cache
emptied before each call); the gradient is what SLSQP asks for after that evaluation: the
trim's tangent (``jax.jacfwd``, implicit function theorem), per structural variable four
linearizations (central differences of steps 1e-2 and 5e-3 along the design direction and the
trim's tangent, Richardson-extrapolated), the forward-mode measures, and the gain's
``jax.jacfwd``. ``--full`` adds the
two gust-constrained optimisations (structure only from the baseline, then the joint design
from the structure-only optimum with the loop open): 49 s and 185 s with their programs in the
compilation cache (2 cores, ``--no-flutter``), minutes more when they compile.
"""

from __future__ import annotations

import argparse
import os
import time

from gusts import _timed  # the same compile/steady timer (benchmarks/ is on sys.path)

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--no-flutter", action="store_true",
                   help="leave the flutter constraint out (its jvp compiles for minutes)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--iterations", type=int, default=30)
    p.add_argument("--gust-bound", type=float, default=45.0,
                   help="gust constraint bound (N m; the baseline's peak is 52.5)")
    p.add_argument("--no-gust", action="store_true", help="leave the gust rows out")
    p.add_argument("--full", action="store_true",
                   help="also time the gust-constrained optimisations, structure only and "
                   "joint (~10 min or more)")
    args = p.parse_args()
    if args.full and args.no_gust:
        p.error("--full times the gust-constrained optimisations: drop --no-gust")

    import jax
    import numpy as np

    from jaxsharp.cases import HALE_SPEED, hale
    from jaxsharp.design import (
        DesignProblem,
        GLADesign,
        GustConstraint,
        clamped_hale_wing,
        hale_baseline_design,
        hale_spar,
        optimize,
    )
    from jaxsharp.design._optimize import _GustTerms  # what optimize's SLSQP calls

    flutter = not args.no_flutter
    aircraft = hale(n_wing=8, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=1)
    wing = clamped_hale_wing(n_elements=4, m_chordwise=4)
    spar, d0 = hale_spar(), hale_baseline_design(2)
    t0 = time.perf_counter()
    prob = DesignProblem(aircraft, wing, spar, d0, u_inf=HALE_SPEED, flutter=flutter)
    setup = time.perf_counter() - t0
    x = d0.to_vector()

    rows = []

    def row(name, value, grad):
        c_v, s_v = _timed(value, args.repeats)
        c_g, s_g = _timed(grad, args.repeats)
        rows.append((name, c_v, s_v, c_g, s_g))

    row("wing mass", lambda: prob.mass(x), lambda: jax.grad(prob.mass)(x))
    row("trim", lambda: prob.trim(x).tip_deflection,
        lambda: jax.jacfwd(lambda y: prob.trim(y).tip_deflection)(x))
    row("divergence speed", lambda: prob.divergence(x), lambda: jax.grad(prob.divergence)(x))
    if flutter:
        row("flutter speed", lambda: prob.flutter_point(x).speed_m_s,
            lambda: prob.flutter_gradient(x))
    all_v = sum(r[2] for r in rows)
    all_g = sum(r[4] for r in rows)
    totals = [("all constraints", all_v, all_g)]
    if not args.no_gust:
        gust = GustConstraint(args.gust_bound)
        for name, gla, z in (("gust RBM (open)", None, x),
                             ("gust + GLA (joint)", GLADesign(), np.append(x, -0.1))):
            terms = _GustTerms(aircraft, spar, d0, HALE_SPEED, gust, gla)

            def value(terms=terms, z=z):
                terms.loads._cache.clear()
                return terms.values(z)["gust_constraints"]

            row(name, value, lambda terms=terms, z=z: terms.jacobian(z))
            totals.append((f"all + {name.split()[-1][1:-1]}", all_v + rows[-1][2],
                           all_g + rows[-1][4]))

    t0 = time.perf_counter()
    res = optimize(aircraft, wing, spar, d0, u_inf=HALE_SPEED, flutter=flutter,
                   max_iter=args.iterations)
    wall = time.perf_counter() - t0

    print(f"design study: {d0.n_variables} variables, aircraft {aircraft.beam.n_elements} "
          f"elements, clamped wing {wing.beam.n_elements} elements x "
          f"{wing.surfaces[0].shape[0]} panels; setup (flutter sweep) {setup:.1f} s; "
          f"{jax.devices()[0].platform}, medians of {args.repeats}")
    print(f"{'response':20} {'compile (s)':>11} {'eval (s)':>10} {'grad compile':>12} "
          f"{'grad (s)':>10} {'grad / eval':>11}")
    for name, c_v, s_v, c_g, s_g in rows:
        print(f"{name:20} {c_v:11.2f} {s_v:10.4f} {c_g:12.2f} {s_g:10.4f} {s_g / s_v:11.2f}")
    for name, t_v, t_g in totals:
        print(f"{name:20} {'':11} {t_v:10.4f} {'':12} {t_g:10.4f} {t_g / t_v:11.2f}")
    print(f"optimisation: {res.n_iterations} SLSQP iterations, {res.n_evaluations} evaluations, "
          f"{res.n_gradients} gradients, wall {wall:.1f} s; box mass "
          f"{res.baseline_wing_mass_kg:.3f} -> {res.wing_mass_kg:.3f} kg, active "
          f"{', '.join(res.active) or 'none'} ({res.message})")
    if args.full:
        kw = dict(u_inf=HALE_SPEED, flutter=flutter, max_iter=args.iterations,
                  gust=GustConstraint(args.gust_bound))
        t0 = time.perf_counter()
        s = optimize(aircraft, wing, spar, d0, **kw)
        wall_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        j = optimize(aircraft, wing, spar, s.design, gla=GLADesign(), **kw)
        wall_j = time.perf_counter() - t0
        for label, r, w in (("gust, structure only", s, wall_s),
                            ("gust, joint (from it)", j, wall_j)):
            gains = r.responses.get("gains")
            print(f"optimisation ({label}): {r.n_iterations} SLSQP iterations, "
                  f"{r.n_evaluations} evaluations, {r.n_gradients} gradients, wall {w:.1f} s; "
                  f"box mass {r.baseline_wing_mass_kg:.3f} -> {r.wing_mass_kg:.3f} kg, gust peak "
                  f"{r.responses['gust_peak_n_m']:.2f} N m (bound {args.gust_bound:g}), active "
                  f"{', '.join(r.active) or 'none'}"
                  + ("" if gains is None else
                     "; " + ", ".join(f"{k} {v:.3g}" for k, v in gains.items()))
                  + f" ({r.message})")


if __name__ == "__main__":
    main()
