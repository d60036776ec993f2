"""Benchmark of jaxsharp.linear on a scalable aeroelastic-like test system.

System: a clamped Patil wing (``--elements`` beam elements, Newmark residual of
``jaxsharp.beam.newmark_residual``) coupled to a synthetic wake-like delay chain of
``--wake-rows`` rows per spanwise station: each step the wake sheds the local quasi-steady
"bound circulation" (section twist plus heave rate / V) and convects every row one step aft
(a shift with slight decay), and the beam's flap forces are the quasi-steady lift minus a
wake-induced lag term (a sum over the rows, at t + dt). The wake rows of E are the identity's,
the beam block is dense-ish: the structure of the UVLM's linearization (DESIGN.md Section 6).
Inputs: a vertical gust velocity per station.

Printed: number of states; compile and run time (median of ``--repeats``) of the jacfwd
linearization, of the eigen-analysis (dense QZ of the reduced pencil, once: it is the slow
baseline, versus shift-invert Arnoldi for 20 eigenvalues near the first flap frequency), and of
a 1000-step simulation dense (E LU-factored once, dense matvecs) versus matrix-free (tangent map
by ``jax.linearize``, E factored only on the beam states); and the machine's measured
matmul rate as a baseline.

Then (``--hale``, the default; ``--no-hale`` skips it) the full ``hale`` aircraft trimmed at
30 m/s (32 wing, 8 tail, 4 fin, 10 fuselage elements, M = 4 chordwise panels; 10-chord frozen
wake closed far downstream, strong coupling): states, compile and run time of the linearization
(``linearize_trimmed_aircraft``), eigen-analysis by shift-invert Arnoldi (the 30 eigenvalues
nearest s = 0: the flight modes) against the dense QZ of the reduced pencil (``--hale-dense``),
and a 1000-step elevator-doublet response dense against matrix-free (tangent map of the coupled
residual, E factored on the non-wake states only).

    .venv/bin/python benchmarks/linear.py [--elements 16] [--wake-rows 160] [--repeats 3]
                                          [--no-hale] [--hale-dense]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import equinox as eqx  # noqa: E402
import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxsharp.beam as jb  # noqa: E402
import jaxsharp.linear as jl  # noqa: E402

SPEED = 20.0  # m/s (synthetic aerodynamics)
LIFT_SLOPE = 2.0  # N/m per unit circulation-like state (synthetic)


class WakeState(eqx.Module):
    beam: jb.DynamicState
    wake: jax.Array  # (rows, stations)


def build(n_el: int, rows: int):
    model = jb.patil_wing_beam(n_el)
    settings = jb.Newmark()
    dt = jnp.asarray(0.01)
    x0 = WakeState(jb.initial_state(model, settings), jnp.zeros((rows, n_el)))
    decay = 0.995 ** jnp.arange(rows)
    weights = 0.5 * decay / jnp.sum(decay)
    span = model.node_positions_a[1:, 1] - model.node_positions_a[:-1, 1]

    def bound(beam, gust):
        """Quasi-steady circulation-like quantity per station (outer node of each element)."""
        twist = beam.q[1:, 3]  # psi_x ~ twist about the span (x_b = y_a)
        return twist + (beam.q_dot[1:, 2] + gust) / SPEED

    def residual(xn: WakeState, x: WakeState, u):
        lift = LIFT_SLOPE * (bound(xn.beam, u) - weights @ xn.wake) * span
        loads = eqx.tree_at(lambda l: l.dead_a, jb.zero_loads(model),
                            jb.zero_loads(model).dead_a.at[1:, 2].set(lift))
        r_beam = jb.newmark_residual(model, xn.beam, x.beam, loads, dt, settings)
        shed = jnp.concatenate([bound(x.beam, u)[None], 0.999 * x.wake[:-1]])
        return WakeState(r_beam, xn.wake - shed)

    def outputs(x, u):
        return {"tip_deflection_z": x.beam.q[-1, 2]}

    return model, x0, jnp.zeros(n_el), dt, residual, outputs


def timed(fn, repeats):
    t = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        t.append(time.perf_counter() - t0)
    return statistics.median(t), out


def _add(rows, row):
    """Append a table row and print it at once (a long run keeps what it measured)."""
    rows.append(row)
    name, c, r = row
    print(f"  {name}: compile {c:.2f} s, run {r:.3f} s", flush=True)


def hale_rows(repeats: int, steps: int, dense_eig: bool, mesh: dict | None = None):
    """Rows of the full-``hale`` linearization benchmark (module docstring); ``mesh``: keyword
    arguments of ``hale`` for a smaller aircraft (smoke runs)."""
    from jaxsharp.cases import HALE_SPEED, hale
    from jaxsharp.coupled import doublet, trim
    from jaxsharp.linear._coupled import coupled_residual, coupled_state_vector

    mesh = {} if mesh is None else mesh
    model = hale(**mesh)
    m_chord = mesh.get("m_chordwise", 4)
    rows = []
    t0 = time.perf_counter()
    sol = trim(model, jnp.asarray(HALE_SPEED))
    _add(rows, ("hale: trim (compile + run, once)", float("nan"), time.perf_counter() - t0))
    m_wake = 10 * m_chord

    def lin():
        return jl.linearize_trimmed_aircraft(model, HALE_SPEED, m_wake=m_wake, trim_solution=sol,
                                             check_equilibrium=False)

    t0 = time.perf_counter()
    al = jax.block_until_ready(lin())
    first = time.perf_counter() - t0
    t_run, al = timed(lin, repeats)
    ss = al.system
    _add(rows, (f"hale: linearize ({ss.n_states} states)", first - t_run, t_run))

    t_si, eg_si = timed(lambda: jl.aircraft_stability(al, n_modes=30), repeats)
    _add(rows, ("hale: eigen, shift-invert, 30 modes near 0", float("nan"), t_si))
    dt = float(al.dt)
    t = dt * (jnp.arange(steps) + 1)
    us = jnp.zeros((steps, ss.n_inputs)).at[:, ss.inputs.index("controls[elevator]")].set(
        doublet(t, np.deg2rad(0.1), 0.5, 1.0))
    sim_dense = eqx.filter_jit(lambda s, u: s.simulate(None, u))
    t0 = time.perf_counter()
    jax.block_until_ready(sim_dense(ss, us))
    first = time.perf_counter() - t0
    t_ds, r_dense = timed(lambda: sim_dense(ss, us), repeats)
    _add(rows, (f"hale: simulate {steps} steps, dense", first - t_ds, t_ds))

    from jaxsharp.beam import Newmark
    from jaxsharp.coupled import CoupledSettings
    from jaxsharp.uvlm import FrozenWake

    settings = CoupledSettings(Newmark(free_flying=True, reference_node=model.reference_node),
                               wake=FrozenWake(), m_wake=m_wake, n_subiterations=1)
    res = coupled_residual(model, al.state, al.dt, settings, jnp.zeros(3))
    x0 = coupled_state_vector(model, al.state)
    u0 = ss.inputs.unravel(ss.u_op)
    from jaxsharp.linear._coupled import _state_names

    tan = jl.tangent(res, None, x0, u0, dt=al.dt, outputs=jl.coupled_outputs(model, al.state),
                     state_names=_state_names(model, x0), input_names=ss.inputs.names)

    def sim_mf():
        return tan.simulate(None, us, identity_states="gamma_wake*")

    t0 = time.perf_counter()
    jax.block_until_ready(sim_mf())
    first = time.perf_counter() - t0
    t_mf, r_mf = timed(sim_mf, repeats)
    _add(rows, (f"hale: simulate {steps} steps, matrix-free", first - t_mf, t_mf))
    diff = float(jnp.max(jnp.abs(r_mf.x - r_dense.x)) / jnp.max(jnp.abs(r_dense.x)))
    print(f"  dense vs matrix-free response, max rel. difference {diff:.2e}", flush=True)
    agree = float("nan")
    if dense_eig:
        t_d, eg = timed(lambda: jl.aircraft_stability(al), 1)
        _add(rows, ("hale: eigen, dense QZ of reduced pencil (1 run)", float("nan"), t_d))
        s_all = np.asarray(eg.s)
        near = [s_all[np.argmin(np.abs(s_all - s))] for s in np.asarray(eg_si.s)]
        agree = float(np.max(np.abs(np.asarray(near) - np.asarray(eg_si.s))
                             / np.maximum(np.abs(eg_si.s), 1.0)))

    return rows, {"shift-invert vs dense (hale)": agree, "dense vs matrix-free (hale)": diff}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--elements", type=int, default=16)
    ap.add_argument("--wake-rows", type=int, default=160)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--skip-dense-eig", action="store_true")
    ap.add_argument("--hale", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--hale-dense", action="store_true",
                    help="also the dense QZ of the full hale (minutes)")
    ap.add_argument("--only-hale", action="store_true", help="skip the synthetic system")
    ap.add_argument("--hale-small", action="store_true",
                    help="a small hale (8 wing elements, M = 1) instead of the full one (smoke)")
    args = ap.parse_args()

    if args.only_hale:
        _print_hale(args)
        return
    model, x0, u0, dt, residual, outputs = build(args.elements, args.wake_rows)
    rows = []

    lin = eqx.filter_jit(lambda x, u: jl.linearize(residual, None, x, u, dt=dt,
                                                   outputs=outputs))
    t0 = time.perf_counter()
    ss = jax.block_until_ready(lin(x0, u0))
    t_first = time.perf_counter() - t0
    t_run, ss = timed(lambda: lin(x0, u0), args.repeats)
    n = ss.n_states
    rows.append(("linearize (jacfwd, dense E A B C D)", t_first - t_run, t_run))

    # eigen-analysis
    target = 2.2j  # near the first flap frequency (rad/s)
    si_first = time.perf_counter()
    eg_si = jl.eigen(ss, n_modes=20, target=target)
    si_first = time.perf_counter() - si_first
    t_si, eg_si = timed(lambda: jl.eigen(ss, n_modes=20, target=target), args.repeats)
    rows.append(("eigen: shift-invert, 20 modes", float("nan"), t_si))
    t_red, red = timed(lambda: jl.reduce_pencil(ss.A, ss.E), 1)
    rows.append((f"  reduce pencil {n} -> {red[0].shape[0]} (part of dense)", float("nan"),
                 t_red))
    if not args.skip_dense_eig:
        t_dense, eg = timed(lambda: jl.eigen(ss), 1)
        rows.append(("eigen: dense QZ of reduced pencil (1 run)", float("nan"), t_dense))
        s_all = np.asarray(eg.s)
        near = [s_all[np.argmin(np.abs(s_all - s))] for s in np.asarray(eg_si.s)]
        agree = np.max(np.abs(np.asarray(near) - np.asarray(eg_si.s)) /
                       np.maximum(np.abs(eg_si.s), 1.0))
    else:
        agree = float("nan")

    # simulation
    steps = args.steps
    t = dt * jnp.arange(steps)
    us = jnp.outer(jnp.where(t < 0.5, jnp.sin(2 * jnp.pi * t), 0.0), jnp.ones(args.elements))
    sim_dense = eqx.filter_jit(lambda s, u: s.simulate(None, u))
    t0 = time.perf_counter()
    jax.block_until_ready(sim_dense(ss, us))
    first = time.perf_counter() - t0
    t_dense_sim, r_dense = timed(lambda: sim_dense(ss, us), args.repeats)
    rows.append((f"simulate {steps} steps: dense", first - t_dense_sim, t_dense_sim))

    tan = jl.tangent(residual, None, x0, u0, dt=dt, outputs=outputs)
    t0 = time.perf_counter()
    jax.block_until_ready(tan.simulate(None, us, identity_states="wake[*]"))
    first = time.perf_counter() - t0
    t_mf, r_mf = timed(lambda: tan.simulate(None, us, identity_states="wake[*]"), args.repeats)
    rows.append((f"simulate {steps} steps: matrix-free", first - t_mf, t_mf))
    diff = float(jnp.max(jnp.abs(r_mf.x - r_dense.x)) / jnp.max(jnp.abs(r_dense.x)))

    # baseline: the machine's matmul rate
    a = np.random.default_rng(0).standard_normal((1000, 1000))
    t_mm, _ = timed(lambda: a @ a, 3)
    gflops = 2e9 / t_mm / 1e9

    print(f"\njaxsharp.linear benchmark: beam {args.elements} elements + wake "
          f"{args.wake_rows} x {args.elements}: {n} states, {ss.n_inputs} inputs, "
          f"{ss.n_outputs} outputs; median of {args.repeats}")
    print(f"{'step':<52} {'compile (s)':>12} {'run (s)':>10}")
    for name, c, r in rows:
        cs = "" if np.isnan(c) else f"{c:12.2f}"
        print(f"{name:<52} {cs:>12} {r:10.3f}")
    print(f"shift-invert first call (incl. nothing to compile): {si_first:.3f} s")
    print(f"shift-invert vs dense eigenvalues, max rel. difference: {agree:.2e}")
    print(f"dense vs matrix-free response, max rel. difference:     {diff:.2e}")
    print(f"baseline: numpy 1000x1000 matmul {gflops:.1f} GFLOP/s "
          f"(dense step = 2 n^2 = {2 * n * n / 1e6:.1f} MFLOP matvec+solve each)")

    if args.hale:
        _print_hale(args)


def _print_hale(args):
    """The full (or ``--hale-small``) hale rows, printed as a table."""
    small = {"n_wing": 8, "n_tail": 2, "n_fin": 1, "n_fuselage": 2, "m_chordwise": 1}
    h_rows, checks = hale_rows(max(1, min(args.repeats, 2)), args.steps, args.hale_dense,
                               small if args.hale_small else None)
    print(f"\n{'small' if args.hale_small else 'full'} hale aircraft (targets: "
          "linearization < 2 s, eigen-analysis < 10 s, compile < 60 s; an established "
          "hand-linearized code: 1-7 s assembly, 11-54 s eigen-analysis)")
    print(f"{'step':<52} {'compile (s)':>12} {'run (s)':>10}")
    for name, c, r in h_rows:
        cs = "" if np.isnan(c) else f"{c:12.2f}"
        print(f"{name:<52} {cs:>12} {r:10.3f}")
    for k, v in checks.items():
        print(f"{k}, max rel. difference: {v:.2e}")


if __name__ == "__main__":
    main()
