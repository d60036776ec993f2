"""Benchmark: one implicit Newmark step of the clamped Patil wing (and a free-flying variant).

Prints, per mesh size, the compile time and the median run time of one jitted step (the Newton
solve with the coloured Jacobian and a dense LU), the Newton iterations, and as a baseline the
median time of one residual evaluation and of one dense LU of the same size, all measured in the
same run. Target: 32 elements, one step < 1 ms after compilation, compile < 20 s.

    .venv/bin/python benchmarks/beam_dynamics.py [--sizes 16 32 64 128 256] [--free]
"""

import argparse
import os
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import jax.scipy.linalg as jsl  # noqa: E402
import numpy as np  # noqa: E402

import jaxsharp  # noqa: E402,F401
from jaxsharp.beam import _dynamics as bd  # noqa: E402
from jaxsharp.beam import _model as bm  # noqa: E402


def median_ms(fn, *args, repeats=20):
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def run(n_elements, free_flying):
    model = bm.patil_wing_beam(n_elements)
    if free_flying:
        model = bm.BeamModel(model.node_positions_a, model.element_frames_ab, model.stiffness,
                             model.mass, np.asarray(model.element_nodes), ())
    settings = bd.Newmark(free_flying=free_flying, reference_node=0)
    loads = bm.zero_loads(model)
    loads = loads.__class__(loads.dead_a, loads.follower.at[-1, 2].set(10.0),
                            loads.distributed_a, loads.gravity_a)
    state = bd.initial_state(model, settings, loads)
    dt = jnp.asarray(0.01)
    step = jax.jit(lambda s, dt: bd.newmark_solve(model, s, loads, dt, settings))
    t = time.perf_counter()
    compiled = step.lower(state, dt).compile()
    t_compile = time.perf_counter() - t
    for _ in range(5):  # move away from the initial state (a representative step)
        state, stats = compiled(state, dt)
    t_step = median_ms(compiled, state, dt)
    _, stats = compiled(state, dt)
    layout = bd._layout(model, settings)
    x = bd._unknowns(layout, state)
    res = jax.jit(lambda x, s: bd._step_residual(x, model, s, loads, dt, settings, None))
    t_res = median_ms(res, x, state)
    mat = jnp.eye(layout.n) * 2.0 + 0.01 * jnp.ones((layout.n, layout.n))
    t_lu = median_ms(jax.jit(jsl.lu_factor), mat)
    return dict(n=n_elements, dofs=layout.n, compile_s=t_compile, step_ms=t_step,
                newton=int(stats.steps), residual_ms=t_res, lu_ms=t_lu)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", type=int, nargs="+", default=[16, 32, 64, 128, 256])
    parser.add_argument("--free", action="store_true", help="free-flying wing (rigid rows)")
    args = parser.parse_args()
    print(f"jax {jax.__version__}, devices {jax.devices()}, free_flying={args.free}")
    print(f"{'elements':>8} {'unknowns':>8} {'compile s':>10} {'step ms':>9} {'newton':>6} "
          f"{'residual ms':>11} {'dense LU ms':>11}")
    for n in args.sizes:
        r = run(n, args.free)
        print(f"{r['n']:>8} {r['dofs']:>8} {r['compile_s']:>10.1f} {r['step_ms']:>9.2f} "
              f"{r['newton']:>6} {r['residual_ms']:>11.3f} {r['lu_ms']:>11.3f}", flush=True)


if __name__ == "__main__":
    main()
