"""Adjoint benchmark (issue 10): time and memory of the reverse-mode gradient of a long coupled
march against its forward run, with and without checkpointing, and proof that it is exact.

Run: ``.venv/bin/python benchmarks/adjoint.py [--quick] [--steps 1000] [--checkpoints 32 8]
[--repeats 3]``.

The march: the Patil wing (4 elements x 2 chordwise panels, as in tests/test_system.py) with a
trailing-edge flap (25 % chord) on the outer half span, clamped at 20 m/s (U dt = c / 2, a wake
of 16 rows), weakly coupled, in a 1-cos gust (2 m/s, 10 m), ``--steps`` steps (1000: 25 s of
flight, 500 chords). The flap is driven by a proportional law from the root bending moment
(:class:`jaxsharp.control.Proportional`, Kp = 1e-4 rad / N m). The loss is the smooth peak
(KS, rho = 20) of the squared root-bending-moment variation; its derivative with respect to Kp
is what tuning a gust-load-alleviation gain needs.

Rows: the forward run (the loss) and its reverse-mode gradient with every step's state kept
(``checkpoints=None``) and with ``checkpoints=k`` (:func:`jaxsharp.coupled.simulate`: ~ k + n/k
states kept). Each program is lowered and compiled ahead of time: ``compile`` is tracing,
lowering and XLA compilation, in CPU seconds (``time.process_time``, all threads; the machine
is shared) and wall seconds, with the persistent compilation cache off so nothing is read back.
``run CPU s`` and ``run wall s``: medians of ``--repeats`` calls (``block_until_ready``) after
one warm-up each, the programs timed in turn in each round, so that a change of the machine's
load falls on all rows alike; ``x fwd``: the gradient over the forward run, on CPU time (the goal
column: a contended core still reports it) and on wall time. ``temp MB``:
XLA's temporary buffers of the compiled program (``memory_analysis()``); ``states`` the number
of march states the adjoint keeps (its budget) and ``extra/state``: the gradient's temp memory
beyond the forward run's, in units of one state (the scan carry); a least-squares line through
the gradient rows splits it into a fixed backward working set and a cost per kept state. Goals
(issue 10), as columns: gradient <= 5x the forward run; memory bounded by the checkpoint budget
(``memory vs full``: temp MB over the full-memory adjoint's, which keeps n states). Then the
gradients are checked against each other and against a central difference of the forward loss
(Richardson-extrapolated from h = 1 % and 0.5 % of Kp). ``--quick``: 200 steps (compile costs
are the same: the march is a ``lax.scan``).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# compile times measured, not read back from disk (jaxsharp._cache)
os.environ.setdefault("JAXSHARP_COMPILATION_CACHE", "0")

U = 20.0  # m/s
M_CHORD = 2
KP = 1e-4  # rad of flap per N m of root bending moment


def _flap_wing():
    """The Patil wing of tests/test_system.py: a flap (hinge at 75 % chord) on the outer half."""
    import numpy as np

    from jaxsharp.cases import patil_wing
    from jaxsharp.coupled import AeroelasticModel, attach_surface
    from jaxsharp.uvlm import Surface

    base = patil_wing(n_elements=4, m_chordwise=M_CHORD)
    s = base.surfaces[0]
    vertices_a = base.beam.node_positions_a[np.asarray(s.nodes)][None] + s.offsets_a
    outer = np.arange(len(s.nodes)) >= len(s.nodes) // 2
    wing = attach_surface(base.beam, Surface(vertices_a, mirror=s.mirror, name=s.name),
                          s.nodes, controls=((0, 0.75, outer, 1.0),))
    return AeroelasticModel(base.beam, (wing,), base.rho, gravity=base.gravity,
                            control_names=("flap",), name="patil-flap")


def _budget(n, k):
    """States the adjoint keeps: n (every step), or k segment starts + one segment's s."""
    if k is None:
        return n
    s = -(-n // k)
    return -(-n // s) + s


def _compiled(fn, *args):
    """``jax.jit(fn)`` compiled ahead of time for ``args``: (compiled, CPU s, wall s)."""
    import jax

    c0, w0 = time.process_time(), time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.process_time() - c0, time.perf_counter() - w0


def _cpu_and_wall(fn):
    """(CPU s, wall s) of one call of ``fn``, blocked until its result is ready."""
    import jax

    c0, w0 = time.process_time(), time.perf_counter()
    jax.block_until_ready(fn())
    return time.process_time() - c0, time.perf_counter() - w0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--quick", action="store_true", help="200 steps (a smoke run)")
    p.add_argument("--checkpoints", type=int, nargs="+", default=None,
                   help="checkpoint budgets k (default: round(sqrt(steps)) and 8)")
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    n = 200 if args.quick else args.steps
    budgets = args.checkpoints or [round(math.sqrt(n)), 8]

    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from jaxsharp.beam import reference_state
    from jaxsharp.control import Proportional
    from jaxsharp.coupled import CoupledSystem, freestream_a, simulate
    from jaxsharp.gust import OneMinusCosine

    load0 = os.getloadavg()
    model = _flap_wing()
    system = CoupledSystem(model, 1.0 / M_CHORD / U, u_inf_a=freestream_a(U, 0.0),
                           m_wake=8 * M_CHORD)
    state0 = system.init(q=reference_state(model.beam))
    controller = Proportional(KP, "root_moment_b", model.control_index("flap"), index=(1,))
    gust = OneMinusCosine(2.0, 10.0, front_g=(-0.5, 0.0, 0.0), convection_speed=U)
    # arrays traced, the rest (mesh, strategies, names) closed over
    params, static = eqx.partition((system, state0, controller, gust), eqx.is_array)
    kp = jnp.asarray(KP, jnp.float64)
    state_mb = sum(x.nbytes for x in jax.tree_util.tree_leaves(params[1])) / 2**20

    def loss(kp_, params_, checkpoints=None):
        """(loss, failed steps): the KS peak of ((M_y - M_y0) / 100 N m)^2 over the march."""
        system_, state0_, controller_, gust_ = eqx.combine(params_, static)
        controller_ = eqx.tree_at(lambda c: c.Kp, controller_, kp_)
        sol = simulate(system_, state0_, n, controller=controller_, gust=gust_, throw=False,
                       checkpoints=checkpoints)
        dm = sol.outputs.root_moment_b[:, 1] - state0_.outputs.root_moment_b[1]
        x = (dm / 100.0) ** 2
        return (jax.scipy.special.logsumexp(20.0 * x) / 20.0,
                jnp.sum(sol.outputs.newton_result != 0))

    print(f"jax {jax.__version__}, {os.cpu_count()} CPU cores, load average "
          f"{load0[0]:.1f} {load0[1]:.1f} {load0[2]:.1f}; patil-flap {model.beam.n_nodes} "
          f"nodes, {M_CHORD} chordwise panels, {system.m_wake} wake rows; {n} steps of "
          f"{float(system.dt):.4g} s; one state (scan carry) {1024 * state_mb:.1f} kB; "
          f"d loss / d Kp at Kp = {KP:g}", flush=True)

    # compile every program first, then time them in interleaved rounds: on a shared machine
    # the load changes within minutes, and CPU time is what a contended core still measures
    programs = [("forward run (loss)", None, *_compiled(loss, kp, params))]
    print(f"  compiled the forward run: {programs[0][3]:.0f} CPU s", flush=True)
    for k in [None, *budgets]:
        grad = jax.grad(lambda kp_, p_, k_=k: loss(kp_, p_, k_), has_aux=True)
        programs.append((f"gradient, checkpoints={k}", k, *_compiled(grad, kp, params)))
        print(f"  compiled {programs[-1][0]}: {programs[-1][3]:.0f} CPU s", flush=True)
    results = [jax.block_until_ready(prog(kp, params)) for _, _, prog, _, _ in programs]
    times = [[] for _ in programs]
    for _ in range(args.repeats):
        for i, (_, _, prog, _, _) in enumerate(programs):
            times[i].append(_cpu_and_wall(lambda prog=prog: prog(kp, params)))
    rows = []
    for (name, k, prog, c_cpu, c_wall), t in zip(programs, times, strict=True):
        rows.append(dict(name=name, k=k, c_cpu=c_cpu, c_wall=c_wall,
                         cpu=statistics.median(x[0] for x in t),
                         wall=statistics.median(x[1] for x in t),
                         mb=prog.memory_analysis().temp_size_in_bytes / 2**20,
                         states=None if name.startswith("forward") else _budget(n, k)))
    fwd, grad_rows = rows[0], rows[1:]
    value = float(results[0][0])
    grads = {r["k"]: float(res[0]) for r, res in zip(grad_rows, results[1:], strict=True)}
    failed = max(int(res[1]) for res in results)

    # memory model of the adjoint: extra = W + b x kept states (least squares over the rows)
    xs = [r["states"] for r in grad_rows]
    ys = [r["mb"] - fwd["mb"] for r in grad_rows]
    x_bar, y_bar = sum(xs) / len(xs), sum(ys) / len(ys)
    b = (sum((x - x_bar) * (y - y_bar) for x, y in zip(xs, ys, strict=True))
         / sum((x - x_bar) ** 2 for x in xs))
    w = y_bar - b * x_bar
    m_full = grad_rows[0]["mb"]

    cols = ("row", "states", "compile CPU s", "compile wall s", "run CPU s", "run wall s",
            "x fwd (CPU)", "x fwd (wall)", "temp MB", "extra/state", "time <= 5x",
            "memory vs full")
    widths = (26, 6, 13, 14, 9, 10, 11, 12, 7, 11, 10, 14)
    print()
    print("| " + " | ".join(f"{c:<{wd}}" if i == 0 else f"{c:>{wd}}"
                            for i, (c, wd) in enumerate(zip(cols, widths, strict=True))) + " |")
    print("|" + "|".join("-" * (wd + 2) for wd in widths) + "|")
    for r in rows:
        cells = [r["name"], "", f"{r['c_cpu']:.1f}", f"{r['c_wall']:.1f}", f"{r['cpu']:.3f}",
                 f"{r['wall']:.3f}", "", "", f"{r['mb']:.2f}", "", "", ""]
        if r["states"] is not None:
            ratio = r["cpu"] / fwd["cpu"]
            cells[1] = str(r["states"])
            cells[6:8] = f"{ratio:.2f}x", f"{r['wall'] / fwd['wall']:.2f}x"
            cells[9] = f"{(r['mb'] - fwd['mb']) / state_mb:.0f}"
            cells[10] = "yes" if ratio <= 5.0 else "NO"
            cells[11] = f"{r['mb'] / m_full:.2f}x" + (
                "" if r["k"] is None or r["mb"] < m_full else " NO")
        print("| " + " | ".join(f"{c:<{wd}}" if i == 0 else f"{c:>{wd}}"
                                for i, (c, wd) in enumerate(zip(cells, widths, strict=True)))
              + " |")
    print(f"\nadjoint memory beyond the forward run ~ W + b x kept states (fit over the gradient "
          f"rows): W = {w:.2f} MB (the backward pass's working set), b = {1024 * b:.1f} kB per "
          f"kept state (one scan carry: {1024 * state_mb:.1f} kB)")

    # exactness: checkpointed vs full memory, and a central difference of the forward loss
    def central(h):
        return (float(fwd_prog(kp + h, params)[0]) - float(fwd_prog(kp - h, params)[0])) / (2 * h)

    fwd_prog = programs[0][2]
    d1, d2 = central(1e-2 * KP), central(5e-3 * KP)
    fd = (4.0 * d2 - d1) / 3.0
    full = grads[None]
    print(f"loss {float(value):.6e}; d loss / d Kp, full memory {full:.12e}; "
          f"central difference (Richardson, h = 1 % and 0.5 % of Kp) {fd:.12e}: relative "
          f"error {abs(full - fd) / abs(fd):.1e}")
    for k in budgets:
        print(f"checkpoints={k}: {grads[k]:.12e}, relative difference to full memory "
              f"{abs(grads[k] - full) / abs(full):.1e}")
    print(f"failed steps (beam Newton): {failed}. Goals: gradient <= 5x forward; memory "
          f"bounded by the checkpoint budget. Load average at the end "
          f"{os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
