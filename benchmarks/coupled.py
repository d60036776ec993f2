"""Coupled benchmarks: trim of the free-flying HALE (and, below, the coupled time step).

Run: ``.venv/bin/python benchmarks/coupled.py [--repeats 5] [--no-baseline] [--mesh small]``.
Prints one table: compile time (first call, s: tracing + XLA compilation + one run) and median
run time (s, ``block_until_ready``, repeated at new speeds near 30 m/s so nothing is cached) of

- ``trim (quasi-Newton)``: :func:`jaxsharp.coupled.trim`, the default solver (structural tangent,
  trim columns by differences and frozen-aero balance rows; the UVLM is not differentiated);
- ``trim (Newton-Krylov, baseline)``: the previous solver, ``trim(..., krylov=True,
  n_load_steps=4)`` (its former defaults), measured in the same run;

for ``hale`` (flexible) and ``hale`` with all stiffness x 1e3 (rigid), full default mesh (55
nodes, 327 unknowns, 176 panels) unless ``--mesh small``. The Newton steps and the trimmed AoA
are printed so the rows can be checked to solve the same problem. Then one weakly coupled time
step of the trimmed aircraft (prescribed and free wake, 40 wake rows) and, measured alone in the
same run, its UVLM step and its beam Newmark step (their share of the coupled step). The
weakly coupled step is timed for reference only: on ``hale`` the weakly coupled march is
unstable (added mass of the light tail and fin), and the strongly coupled step with two relaxed
sub-iterations (three aero-structure passes) is the one used for flight.
"""

from __future__ import annotations

import os

# see benchmarks/beam.py: single-threaded OpenBLAS for the small dense LU solves
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxsharp  # noqa: F401  (x64)
from jaxsharp.cases import hale
from jaxsharp.coupled import trim

SMALL = dict(n_wing=16, n_tail=4, n_fin=2, n_fuselage=4, m_chordwise=2)


def _time_trim(model, repeats, **kwargs):
    speeds = [30.0 + 0.1 * i for i in range(repeats + 1)]
    t0 = time.perf_counter()
    sol = jax.block_until_ready(trim(model, jnp.asarray(speeds[0]), **kwargs))
    first = time.perf_counter() - t0
    runs = []
    for u in speeds[1:]:
        t0 = time.perf_counter()
        jax.block_until_ready(trim(model, jnp.asarray(u), **kwargs))
        runs.append(time.perf_counter() - t0)
    return first, statistics.median(runs), sol


def trim_rows(repeats: int, baseline: bool, mesh: dict):
    rows = []
    for label, factor in (("hale", 1.0), ("hale rigid (x1e3)", 1e3)):
        model = hale(stiffness_factor=factor, **mesh)
        size = f"{model.beam.n_nodes} nodes"
        solvers = [("trim (quasi-Newton)", {})]
        if baseline:
            solvers.append(("trim (Newton-Krylov, baseline)", {"krylov": True,
                                                                 "n_load_steps": 4}))
        for name, kwargs in solvers:
            first, run, sol = _time_trim(model, repeats, **kwargs)
            rows.append((f"{name}, {label}", size, first, run, int(sol.n_steps),
                         float(np.rad2deg(float(sol.alpha)))))
            _print_row(rows[-1])
    return rows


def _print_row(row):
    name, size, first, run, steps, alpha = row
    print(f"{name:<48} {size:>9} {first:>12.1f} {run:>9.3f} {steps:>7d} {alpha:>12.4f}",
          flush=True)


# ----------------------------------------------------------------------------------------------
# coupled time step
# ----------------------------------------------------------------------------------------------


def _time_fn(fn, args, repeats):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - t0)
    return first, statistics.median(runs)


def step_rows(repeats: int, mesh: dict, m_wake: int = 40):
    """One coupled step of the trimmed HALE (weak and strong coupling), prescribed and free wake,
    and its two parts measured alone: the UVLM step on the same lattice and the Newmark beam
    step."""
    import equinox as eqx

    from jaxsharp.beam import newmark_solve
    from jaxsharp.coupled import (
        CoupledSettings,
        coupled_step,
        flow_conditions,
        lattice,
        predict_state,
        structural_loads,
        trimmed_initial_state,
    )
    from jaxsharp.uvlm import FreeWake, uvlm_step

    model = hale(**mesh)
    u = 30.0
    sol = trim(model, jnp.asarray(u))
    dt = 1.0 / mesh.get("m_chordwise", 4) / u
    thrust = sol.thrust * jnp.ones(model.n_thrust)
    n_panels = sum(s.shape[0] * s.shape[1] for s in model.surfaces)
    n_wake = sum(m_wake * s.shape[1] for s in model.surfaces)
    size = f"{n_panels}+{n_wake}"
    rows = []
    for wake_name, wake in (("prescribed", None), ("free", FreeWake())):
        for n_sub in (0, 2):
            settings = CoupledSettings(free_flying=True, m_wake=m_wake, wake=wake,
                                       n_subiterations=n_sub)
            state = trimmed_initial_state(model, sol, dt, settings, u)
            step = eqx.filter_jit(lambda m, st, c=sol.controls, th=thrust, se=settings:
                                  coupled_step(m, st, c, th, dt, se))
            first, run = _time_fn(step, (model, state), repeats)
            kind = "weak" if n_sub == 0 else f"strong, {n_sub} sub-it."
            rows.append((f"coupled step, {wake_name} wake, {kind}", size, first, run, 0, 0.0))
            _print_row(rows[-1])

        def aero(m, st, se=settings):
            b = predict_state(st.beam, dt)
            lat, vel = lattice(m, b.q, b.q_dot, st.controls, None)
            flow = flow_conditions(m, b, jnp.zeros(3), None)
            return uvlm_step(lat, vel, flow, st.aero, dt, m.rho, wake=se.wake,
                             core_radius=m.core_radius)

        first, run = _time_fn(eqx.filter_jit(aero), (model, state), repeats)
        rows.append((f"  UVLM step alone, {wake_name} wake", size, first, run, 0, 0.0))
        _print_row(rows[-1])
    loads = structural_loads(model, jnp.zeros((model.beam.n_nodes, 6)), thrust, jnp.zeros(3))
    beam_step = eqx.filter_jit(lambda m, st, se=settings: newmark_solve(
        m.beam, st.beam, loads, dt, se.newmark, jnp.array([0.0, 0.0, -9.81])))
    first, run = _time_fn(beam_step, (model, state), repeats)
    rows.append(("  beam Newmark step alone", f"{model.beam.n_nodes} nodes", first, run, 0, 0.0))
    _print_row(rows[-1])
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--no-baseline", action="store_true", help="skip the Newton-Krylov rows")
    p.add_argument("--mesh", choices=("default", "small"), default="default")
    p.add_argument("--no-steps", action="store_true", help="skip the coupled time-step rows")
    args = p.parse_args(argv)
    mesh = SMALL if args.mesh == "small" else {}
    print(f"jax {jax.__version__}, {jax.devices()[0].platform}, {os.cpu_count()} CPU cores, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    print(f"{'benchmark':<48} {'size':>9} {'compile [s]':>12} {'run [s]':>9} "
          f"{'Newton':>7} {'alpha [deg]':>12}", flush=True)
    trim_rows(args.repeats, not args.no_baseline, mesh)  # rows printed as they finish
    if not args.no_steps:
        step_rows(args.repeats, mesh)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
