"""UVLM benchmark: Biot-Savart throughput (JAX vs NumPy, same kernel), unsteady step time of the
test aircraft's lattice (wing 4x32, tail 4x8, fin 4x4, wake 100 rows) with prescribed and free
wake, compile times of the steady solve (and its jvp / vjp) on the HALE test aircraft's coupled
lattice (2 chordwise panels) and peak memory. Run: .venv/bin/python benchmarks/uvlm.py"""

import resource
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxsharp  # noqa: F401  (x64)
from jaxsharp import uvlm
from jaxsharp.uvlm import _influence


def timed(fn, *args, repeat=5):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
    return first, statistics.median(ts)


def numpy_grid_velocity(points, grid, circulation, rc):
    """The same Vatistas segment kernel as jaxsharp, vectorised NumPy, chunked over targets."""
    g = circulation
    s_span = np.concatenate([g, np.zeros((1, g.shape[1]))]) - np.concatenate(
        [np.zeros((1, g.shape[1])), g])
    s_chord = np.concatenate([np.zeros((g.shape[0], 1)), g], 1) - np.concatenate(
        [g, np.zeros((g.shape[0], 1))], 1)
    out = np.zeros_like(points)
    for k in range(0, len(points), 256):
        p = points[k:k + 256]
        r = p[:, None, None, :] - grid[None]
        rn = np.linalg.norm(r, axis=-1, keepdims=True)
        e = np.divide(r, rn, out=np.zeros_like(r), where=rn > 1e-15)

        def seg(r1, r2, e1, e2, r0, s):
            c = np.cross(r1, r2)
            c2 = np.sum(c * c, -1)
            l2 = np.sum(r0 * r0, -1)
            den = np.sqrt(rc**4 * l2 * l2 + c2 * c2)
            den = np.where(den > 0, den, 1.0)
            dot = np.sum(r0 * (e1 - e2), -1)
            return np.einsum("tpqk,tpq->tk", c, dot / den / (4 * np.pi) * s)

        out[k:k + 256] = (seg(r[:, :, :-1], r[:, :, 1:], e[:, :, :-1], e[:, :, 1:],
                              (grid[:, 1:] - grid[:, :-1])[None], s_span[None])
                          + seg(r[:, :-1], r[:, 1:], e[:, :-1], e[:, 1:],
                                (grid[1:] - grid[:-1])[None], s_chord[None]))
    return out


def aircraft_lattice():
    wing = uvlm.build_surface(jnp.array([0.0, -16.0, 0.0]), 1.0, 32.0, 4, 32,
                              reference_chord_fraction=0.5, name="wing")
    tail = uvlm.build_surface(jnp.array([10.0, -2.5, 1.0]), 1.0, 5.0, 4, 8,
                              reference_chord_fraction=0.5, name="tail")
    fin = uvlm.build_surface(jnp.array([10.0, 0.0, 1.0]), 1.0, 2.5, 4, 4,
                             reference_chord_fraction=0.5, span_axis_a=(0.0, 0.0, 1.0),
                             name="fin")
    return (wing, tail, fin)


def main():
    rows = []
    # 1. kernel throughput: 2048 targets x a 100-row wake of 32 panels (segments ~ 6.5e3)
    rng = np.random.default_rng(0)
    grid = np.stack(np.meshgrid(np.linspace(0.0, 25.0, 101), np.linspace(-16, 16, 33),
                                indexing="ij"), -1)
    grid = np.concatenate([grid, 0.01 * rng.normal(size=grid.shape[:2] + (1,))], -1)
    gam = rng.normal(size=(100, 32))
    pts = rng.uniform([-1, -17, -1], [26, 17, 1], size=(2048, 3))
    n_seg = 101 * 32 + 100 * 33
    inter = pts.shape[0] * n_seg
    f = jax.jit(lambda p, g, c: _influence.grid_velocity(p, g, c, 1e-3))
    args = (jnp.asarray(pts), jnp.asarray(grid), jnp.asarray(gam))
    c_jax, t_jax = timed(f, *args)
    t0 = time.perf_counter()
    u_np = numpy_grid_velocity(pts, grid, gam, 1e-3)
    t_np = time.perf_counter() - t0
    err = float(np.max(np.abs(np.asarray(f(*args)) - u_np)))
    rows.append((f"Biot-Savart JAX (2048 targets x {n_seg} segments)", f"{t_jax*1e3:.1f} ms",
                 f"{inter / t_jax / 1e6:.0f} M interactions/s", f"compile {c_jax:.2f} s"))
    rows.append(("Biot-Savart NumPy, same kernel", f"{t_np*1e3:.1f} ms",
                 f"{inter / t_np / 1e6:.0f} M interactions/s",
                 f"JAX/NumPy speed-up {t_np / t_jax:.1f}x, max diff {err:.1e}"))

    # 2. steady solve on the HALE coupled lattice: compile and run, value, jvp and vjp
    from jaxsharp import beam, cases, coupled
    model = cases.hale(n_wing=16, n_tail=4, n_fin=2, n_fuselage=5, m_chordwise=2)
    hale, _ = coupled.lattice(model, beam.reference_state(model.beam))
    verts = tuple(s.vertices_a for s in hale)
    hflow = uvlm.FlowConditions(jnp.array([25.0 * np.cos(0.05), 0.0, 25.0 * np.sin(0.05)]))

    def loads(v):
        lat_v = tuple(s.with_vertices(x) for s, x in zip(hale, v, strict=True))
        ld = uvlm.steady_solve(lat_v, hflow, 1.225, wake_length=3e4)[3]
        return ld.force_a, ld.moment_a, ld.panel_force_a

    def jvp(v):
        return jax.jvp(loads, (v,), (jax.tree.map(jnp.ones_like, v),))

    def vjp(v):
        out, pull = jax.vjp(loads, v)
        return pull(jax.tree.map(jnp.ones_like, out))

    k = sum(s.m * s.n for s in hale)
    for name, fn in [("value", loads), ("jvp", jvp), ("vjp", vjp)]:
        t0 = time.perf_counter()
        compiled = jax.jit(fn).lower(verts).compile()
        c_time = time.perf_counter() - t0
        _, t_run = timed(compiled, verts, repeat=5)
        rows.append((f"steady_solve {name}, HALE lattice ({k} bound panels)",
                     f"{t_run*1e3:.1f} ms", "", f"compile {c_time:.1f} s"))

    # 3. unsteady step of the test aircraft: 176 bound panels, wake 100 rows (4400 panels)
    lat = aircraft_lattice()
    u = 30.0
    dt = 0.25 / u
    flow = uvlm.FlowConditions(jnp.array([u * np.cos(0.05), 0.0, u * np.sin(0.05)]))
    st = uvlm.init_state(lat, flow, dt, 100, steady=True)
    for name, wake, rc in [("prescribed", uvlm.PrescribedWake(), 1e-6),
                           ("free (Euler)", uvlm.FreeWake(1), 0.05),
                           ("free (AB2)", uvlm.FreeWake(2), 0.05)]:
        step = jax.jit(lambda s, wake=wake, rc=rc: uvlm.uvlm_step(
            lat, None, flow, s, dt, 0.0889, wake=wake, core_radius=rc))
        t0 = time.perf_counter()
        compiled = step.lower(st).compile()
        c_time = time.perf_counter() - t0
        _, t_step = timed(compiled, st, repeat=5)
        rows.append((f"UVLM step, {name} wake, 176 bound + 4400 wake panels",
                     f"{t_step*1e3:.1f} ms", "", f"compile {c_time:.1f} s"))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rows.append(("peak resident memory of this process", f"{rss:.0f} MiB", "", ""))
    print(f"device: {jax.devices()[0].device_kind}, jax {jax.__version__}, float64")
    w = max(len(r[0]) for r in rows)
    for r in rows:
        print(f"{r[0]:<{w}} | {r[1]:>10} | {r[2]:>24} | {r[3]}")


if __name__ == "__main__":
    main()
