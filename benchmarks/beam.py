"""Beam benchmarks: assembly (element-wise vs jacfwd of the whole residual) and the static solve.

Run: ``.venv/bin/python benchmarks/beam.py [--sizes 16 32 64 128 256] [--repeats 20]``.
Prints one table: compile time (first call, s) and median run time (ms, ``block_until_ready``,
repeated) for the Patil wing meshed with N elements, under gravity plus a distributed lift
(a tip deflection of ~30 % of the span). Rows:

- ``assembly (element-wise)``: residual + tangent by vmapped per-element Hessians, scatter-added;
- ``assembly (jacfwd)``: the same residual with its tangent from ``jax.jacfwd`` of the whole
  residual (the dense alternative, same run);
- ``static solve``: ``solve_static`` (Newton, element-wise tangent, dense LU), new load values
  on every repetition;
- further rows appended to ``BENCHMARKS`` (the dynamics helper adds a Newmark step).

The machine's dense matmul rate is printed as a baseline.
"""

from __future__ import annotations

import os

# jaxlib's CPU LU calls the LAPACK of scipy's OpenBLAS, whose busy-waiting threads stall for up
# to seconds on a shared machine (a 32-element solve: 10 ms with one thread, 30-3500 ms without).
# Must be set before the library loads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

import jaxsharp  # noqa: F401  (x64)
from jaxsharp import beam
from jaxsharp.beam._energy import _residual_and_tangent

LIFT_N_M = 20.0  # distributed lift (N/m, +z_a) on the wing, with gravity (0.75 kg/m)


def wing_case(n_elements: int):
    """(model, loads) of the Patil wing with gravity and a uniform distributed lift."""
    model = beam.patil_wing_beam(n_elements)
    z = beam.zero_loads(model)
    loads = beam.BeamLoads(z.dead_a, z.follower, z.distributed_a.at[:, 2].set(LIFT_N_M),
                           jnp.array([0.0, 0.0, -9.81]))
    return model, loads


def _time(fn, args_list, repeats, budget_s=2.0):
    """(compile + first run time (s), median of the later runs (s)). args_list[i % len].
    At least 3 repetitions, at most ``repeats``, stopping once ``budget_s`` is spent."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args_list[0]))
    first = time.perf_counter() - t0
    runs = []
    for i in range(repeats):
        if i >= 3 and sum(runs) > budget_s:
            break
        args = args_list[(i + 1) % len(args_list)]
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - t0)
    return first, statistics.median(runs)


def bench_assembly(n, repeats):
    model, loads = wing_case(n)
    q = beam.reference_state(model) + 1e-3 * jax.random.normal(jax.random.PRNGKey(0),
                                                                (model.n_nodes, 6))
    qs = [(model, loads, q + 1e-4 * i) for i in range(3)]
    elementwise = jax.jit(_residual_and_tangent)

    def dense(m, l, qq):
        res = lambda x: beam.static_residual(m, l, x.reshape(qq.shape)).reshape(-1)  # noqa: E731
        return res(qq.reshape(-1)), jax.jacfwd(res)(qq.reshape(-1))

    dense = jax.jit(dense)
    rows = []
    for name, fn in (("assembly (element-wise)", elementwise), ("assembly (jacfwd)", dense)):
        c, r = _time(fn, qs, repeats)
        rows.append(dict(name=name, n=n, dofs=6 * model.n_nodes, compile_s=c, run_ms=1e3 * r,
                         note=""))
    k1, k2 = elementwise(*qs[0])[1], dense(*qs[0])[1]
    err = float(jnp.max(jnp.abs(k1 - k2)) / jnp.max(jnp.abs(k2)))
    rows[1]["note"] = (f"|K - K_jacfwd| / |K| = {err:.1e}, "
                       f"element-wise {rows[1]['run_ms'] / rows[0]['run_ms']:.0f}x faster")
    return rows


def bench_static(n, repeats):
    model, loads = wing_case(n)
    variants = [(model, beam.BeamLoads(loads.dead_a, loads.follower,
                                       loads.distributed_a * (1 + 0.01 * i), loads.gravity_a))
                for i in range(3)]
    solve = lambda m, l: beam.solve_static(m, l, n_load_steps=2)  # noqa: E731
    c, r = _time(solve, variants, repeats)
    sol = solve(*variants[0])
    tip = float(sol.q[-1, 2])
    return [dict(name="static solve", n=n, dofs=6 * model.n_nodes, compile_s=c, run_ms=1e3 * r,
                 note=f"tip z = {tip:.3f} m ({100 * tip / 16:.0f} % span), "
                      f"{int(sol.n_steps)} Newton its")]


BENCHMARKS: list[Callable[[int, int], list[dict]]] = [bench_assembly, bench_static]
# beam-dynamics: append a `bench_dynamic_step(n, repeats) -> list[dict]` here (same row keys).


def matmul_rate_gflops(size=1024, repeats=5):
    a = jnp.ones((size, size))
    f = jax.jit(lambda x: x @ x)
    f(a).block_until_ready()
    t = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f(a).block_until_ready()
        t.append(time.perf_counter() - t0)
    return 2 * size**3 / statistics.median(t) / 1e9


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[16, 32, 64, 128, 256])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args(argv)
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}; float64 matmul "
          f"{matmul_rate_gflops():.1f} GFLOP/s (1024^2)")
    head = f"{'benchmark':<26}{'N':>5}{'DOFs':>7}{'compile s':>11}{'run ms':>10}  note"
    print(head)
    print("-" * len(head))
    for bench in BENCHMARKS:
        for n in args.sizes:
            for row in bench(n, args.repeats):
                print(f"{row['name']:<26}{row['n']:>5}{row['dofs']:>7}{row['compile_s']:>11.2f}"
                      f"{row['run_ms']:>10.2f}  {row['note']}", flush=True)
    return 0


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    raise SystemExit(main())
