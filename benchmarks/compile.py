"""Compile-time benchmark: what the persistent compilation cache does to each public entry point.

Run: ``.venv/bin/python benchmarks/compile.py [--quick] [--only NAME ...] [--demo] [--baseline]
[--repeats 3]``.

Each entry point is measured in fresh interpreters sharing one new, empty cache directory
(``JAXSHARP_CACHE_DIR``, jaxsharp._cache):

- ``empty``: first call with an empty cache (a first process: tracing, XLA compilation, writing
  the entries, one run);
- ``warm``: first call in a second process on the same directory (tracing, reading the entries,
  compiling what JAX does not persist, one run);
- ``steady``: median of ``--repeats`` further calls in that second process (nothing compiles);
- ``off`` (``--baseline``): first call with the cache turned off (``JAXSHARP_COMPILATION_CACHE=0``),
  in the same run, so ``empty - off`` is the cost of writing the entries;
- ``no flag`` and ``steady`` after it (``--xla``): first call with an empty cache and steady run
  without the XLA flag jaxsharp sets (``JAXSHARP_XLA_FLAGS=0``, jaxsharp._xla), in the same run:
  the baseline of what the flag does to compile and run time.

"First call" includes building the model (the small eager programs of the set-up compile too)
and excludes starting Python and importing jaxsharp, which ``proc e`` and ``proc w`` include
(wall time of the empty- and warm-cache interpreters, import and repeats included). ``c/w``
(empty / warm) is the speed-up of a second run; ``files`` and ``MB`` are what the first process
wrote.

Programs that call back into Python are not persisted by JAX: an ``eqx.error_if`` inside the
compiled program is such a callback (``coupled_simulate``'s default ``throw=True``; ``trim`` and
``solve_static`` check after their compiled solve), so the rows ``coupled_simulate`` (with
``throw=False``, as the command line runs it) and ``coupled_simulate, throw=True`` show what it
costs. ``--quick`` uses small meshes (45 min in all on the shared 2-core machine, most of it
the coupled rows); ``--demo`` adds ``jaxsharp demo``'s computation (``demo_result``, several
minutes per process).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from importlib.metadata import version

# see benchmarks/beam.py: single-threaded OpenBLAS for the small dense LU solves
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

HALE_SMALL = dict(n_wing=16, n_tail=4, n_fin=2, n_fuselage=4, m_chordwise=2)


# ----------------------------------------------------------------------------------------------
# entry points: setup(quick) -> (size, run); run() returns arrays to block on
# ----------------------------------------------------------------------------------------------


def _patil_tip_load(n):
    from jaxsharp.beam import zero_loads
    from jaxsharp.cases import patil_wing

    model = patil_wing(n_elements=n).beam
    z = zero_loads(model)
    return model, type(z)(z.dead_a.at[-1, 2].set(300.0), z.follower, z.distributed_a,
                          z.gravity_a)


def modes(quick):
    from jaxsharp.beam import natural_modes
    from jaxsharp.cases import patil_wing

    n = 16 if quick else 32
    model = patil_wing(n_elements=n).beam
    return f"patil {n} el.", lambda: natural_modes(model, n_modes=6).omega_rad_s


def static(quick):
    from jaxsharp.beam import solve_static

    n = 16 if quick else 32
    model, loads = _patil_tip_load(n)
    return f"patil {n} el.", lambda: solve_static(model, loads, n_load_steps=4).q


def aero(quick):
    import jax.numpy as jnp

    from jaxsharp.beam import reference_state
    from jaxsharp.cases import patil_wing
    from jaxsharp.coupled import lattice
    from jaxsharp.uvlm import steady_aero

    n, m = (16, 4) if quick else (32, 8)
    model = patil_wing(n_elements=n, m_chordwise=m)
    surfaces, _ = lattice(model, reference_state(model.beam))
    return f"patil {m}x{n}", lambda: steady_aero(surfaces, jnp.asarray(25.0),
                                                 jnp.deg2rad(jnp.asarray(2.0)), model.rho,
                                                 core_radius=model.core_radius).cl


def _trim(mesh):
    import jax.numpy as jnp

    from jaxsharp.cases import hale
    from jaxsharp.coupled import trim

    model = hale(**mesh)
    return f"{model.beam.n_nodes} nodes", lambda: trim(model, jnp.asarray(30.0)).q


def trim_default(quick):
    return _trim({})


def trim_small(quick):
    return _trim(HALE_SMALL)


def linearize(quick):
    import equinox as eqx
    import jax.numpy as jnp

    from jaxsharp.beam import reference_state
    from jaxsharp.cases import patil_wing
    from jaxsharp.coupled import CoupledSettings
    from jaxsharp.linear import linearize_clamped_wing
    from jaxsharp.uvlm import FrozenWake

    n, m = (8, 4) if quick else (8, 8)  # jaxsharp flutter's default mesh (full)
    model = patil_wing(n_elements=n, m_chordwise=m)
    settings = CoupledSettings(free_flying=False, m_wake=12 * m, wake=FrozenWake())
    q0 = reference_state(model.beam)
    lin = eqx.filter_jit(lambda mo, u: linearize_clamped_wing(mo, u, settings, q=q0))
    return f"patil {m}x{n}", lambda: lin(model, jnp.asarray(30.0)).A


def _clamped_march(quick, n_steps, throw=False):
    import equinox as eqx
    import jax.numpy as jnp

    from jaxsharp.cases import patil_wing
    from jaxsharp.coupled import (
        CoupledSettings,
        coupled_initial_state,
        coupled_simulate,
        coupled_step,
        freestream_a,
    )

    n, m = (8, 4) if quick else (8, 8)  # jaxsharp simulate's default mesh (full)
    model = patil_wing(n_elements=n, m_chordwise=m)
    u = 25.0
    dt = 1.0 / m / u
    settings = CoupledSettings(free_flying=False, m_wake=12 * m)
    u_inf_a = freestream_a(jnp.asarray(u), jnp.deg2rad(1.0))
    state = coupled_initial_state(model, dt, settings, u_inf_a=u_inf_a)
    if n_steps == 1:
        step = eqx.filter_jit(lambda mo, st: coupled_step(mo, st, st.controls, jnp.zeros(0), dt,
                                                          settings, u_inf_a=u_inf_a)[0].beam.q)
        return f"patil {m}x{n}", lambda: step(model, state)
    march = eqx.filter_jit(lambda mo, st: coupled_simulate(mo, st, dt, n_steps, settings,
                                                           u_inf_a=u_inf_a, throw=throw))
    return f"patil {m}x{n}, {n_steps} st.", lambda: march(model, state).outputs.tip_deflection


def step(quick):
    return _clamped_march(quick, 1)


def simulate(quick):
    return _clamped_march(quick, 40)


def step_strong(quick):
    """One strongly coupled step of the free ``hale`` (2 Aitken sub-iterations, 3 passes)."""
    import equinox as eqx
    import jax.numpy as jnp

    from jaxsharp.beam import Newmark
    from jaxsharp.cases import HALE_SPEED, hale
    from jaxsharp.coupled import CoupledSettings, coupled_initial_state, coupled_step

    mesh = (dict(n_wing=8, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=2) if quick
            else HALE_SMALL)
    model = hale(**mesh)
    dt = 1.0 / mesh["m_chordwise"] / HALE_SPEED
    settings = CoupledSettings(Newmark(0.02, free_flying=True,
                                       reference_node=model.reference_node),
                               m_wake=10 * mesh["m_chordwise"], n_subiterations=2)
    state = coupled_initial_state(model, dt, settings, v_a=jnp.array([-HALE_SPEED, 0.0, 0.0]))
    step = eqx.filter_jit(lambda mo, st: coupled_step(
        mo, st, st.controls, jnp.ones(mo.n_thrust), dt, settings)[0].beam.q)
    return f"hale {mesh['n_wing']} wing el., 2 sub-it.", lambda: step(model, state)


def simulate_throw(quick):
    return _clamped_march(quick, 40, throw=True)


def demo(quick):
    from jaxsharp.cli import demo_result

    return "demo meshes", lambda: demo_result()["wall_time_s"]


# name: (entry point, function, target from issue 16 on this machine: empty, warm cache)
ENTRIES = {
    "modes": ("natural_modes", modes, ""),
    "static": ("static solve", static, ""),
    "aero": ("steady UVLM", aero, ""),
    "trim": ("trim, hale default mesh", trim_default, "< 20 s empty"),
    "trim-small": ("trim, hale small mesh", trim_small, ""),
    "linearize": ("linearize_clamped_wing", linearize, ""),
    "step": ("coupled_step (clamped)", step, ""),
    "simulate": ("coupled_simulate (clamped)", simulate, ""),
    "step-strong": ("coupled_step (free, strong)", step_strong, ""),
    "simulate-throw": ("coupled_simulate, throw=True", simulate_throw, ""),
    "demo": ("jaxsharp demo", demo, "< 120 s empty, < 30 s warm"),
}
QUICK = ["modes", "static", "aero", "trim-small", "linearize", "step", "simulate",
         "simulate-throw", "step-strong"]
FULL = QUICK[:3] + ["trim"] + QUICK[3:]


# ----------------------------------------------------------------------------------------------
# one process: python -m ... --worker NAME
# ----------------------------------------------------------------------------------------------


def worker(name: str, quick: bool, repeats: int) -> None:
    t0 = time.perf_counter()
    import jax

    import jaxsharp  # noqa: F401  (x64, compilation cache)

    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    size, run = ENTRIES[name][1](quick)
    jax.block_until_ready(run())
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run())
        runs.append(time.perf_counter() - t0)
    print(json.dumps({"size": size, "import_s": t_import, "first_s": first,
                      "steady_s": statistics.median(runs) if runs else None,
                      "cache_dir": jax.config.jax_compilation_cache_dir}))


def _process(name, quick, repeats, env):
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", name, "--repeats",
           str(repeats)] + (["--quick"] if quick else [])
    t0 = time.perf_counter()
    out = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"{name}: worker failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1]) | {"process_s": wall}


def _entries(path):
    files = [os.path.join(path, f) for f in os.listdir(path) if f.endswith("-cache")]
    return len(files), sum(os.path.getsize(f) for f in files) / 2**20


def measure(name, quick, repeats, baseline, xla=False):
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("JAXSHARP_", "JAX_COMPILATION_CACHE", "JAX_PERSISTENT_CACHE"))}
    with tempfile.TemporaryDirectory(prefix="jaxsharp-compile-bench-") as tmp:
        env["JAXSHARP_CACHE_DIR"] = tmp
        empty = _process(name, quick, 0, env)
        assert empty["cache_dir"] == tmp, empty
        n_entries, megabytes = _entries(tmp)
        warm = _process(name, quick, repeats, env)
    no_flag = None
    if xla:
        with tempfile.TemporaryDirectory(prefix="jaxsharp-compile-bench-") as tmp:
            no_flag = _process(name, quick, repeats, env | {"JAXSHARP_CACHE_DIR": tmp,
                                                            "JAXSHARP_XLA_FLAGS": "0"})
    off = None
    if baseline:
        off = _process(name, quick, 0, env | {"JAXSHARP_COMPILATION_CACHE": "0"})
        assert off["cache_dir"] is None, off
    return dict(name=name, empty=empty, warm=warm, off=off, no_flag=no_flag, entries=n_entries,
                mb=megabytes)


def _print_row(r, baseline, xla=False):
    label, _, target = ENTRIES[r["name"]]
    e, w = r["empty"], r["warm"]
    off = f"{r['off']['first_s']:>7.1f}" if baseline else ""
    if xla:
        off += f"{r['no_flag']['first_s']:>9.1f}{r['no_flag']['steady_s']:>9.3f}"
    print(f"{label:<28}{e['size']:>20}{off}{e['first_s']:>8.1f}{w['first_s']:>8.1f}"
          f"{w['steady_s']:>9.3f}{e['first_s'] / w['first_s']:>7.1f}x{r['entries']:>6d}"
          f"{r['mb']:>7.1f}{e['process_s']:>8.1f}{w['process_s']:>8.1f}  {target}", flush=True)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="small meshes (a few minutes)")
    p.add_argument("--only", nargs="+", choices=list(ENTRIES), help="these entry points only")
    p.add_argument("--demo", action="store_true", help="add jaxsharp demo (minutes)")
    p.add_argument("--baseline", action="store_true",
                   help="also the first call with the cache off (one more process per row)")
    p.add_argument("--xla", action="store_true",
                   help="also without jaxsharp's XLA flag (empty cache and steady; jaxsharp._xla)")
    p.add_argument("--repeats", type=int, default=3, help="steady-run repetitions")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        worker(args.worker, args.quick, args.repeats)
        return 0
    names = args.only or (QUICK if args.quick else FULL) + (["demo"] if args.demo else [])
    print(f"jax {version('jax')}, {os.cpu_count()} CPU cores, load average "
          f"{os.getloadavg()[0]:.1f}, {'quick' if args.quick else 'full'} meshes; times in s "
          "(first call: model set-up + tracing + compilation or cache read + one run)")
    off = f"{'off':>7}" if args.baseline else ""
    if args.xla:
        off += f"{'no flag':>9}{'steady':>9}"
    head = (f"{'entry point':<28}{'size':>20}{off}{'empty':>8}{'warm':>8}{'steady':>9}"
            f"{'c/w':>8}{'files':>6}{'MB':>7}{'proc e':>8}{'proc w':>8}  target")
    print(head)
    print("-" * len(head), flush=True)
    for name in names:
        try:
            _print_row(measure(name, args.quick, max(args.repeats, 1) if name != "demo" else 1,
                               args.baseline, args.xla), args.baseline, args.xla)
        except RuntimeError as err:
            print(f"{ENTRIES[name][0]:<28} failed: {str(err).splitlines()[-1]}", flush=True)
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
