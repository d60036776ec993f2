"""Gust-sweep benchmark (issue: gust encounters): throughput of the vmapped linear sweep against a
Python loop of the same jitted encounter, the balanced-truncation ROM against the full model, and
the sweep's FLOP rate against the machine's DGEMM rate, all measured in this run.

Run: ``.venv/bin/python benchmarks/gusts.py [--mesh small|stability|full] [--lengths 200]
[--steps 2000] [--repeats 3]``.

The full ``hale`` (3984 states; README): ``--mesh full --full-lengths 8 --loop-cases 2
--repeats 1 --rom-margin 1e-3 --drop-nyquist --rom-order 200``: the ROM's sweep on every length
(the row of the "< 10 s" target), the full model's on the 8 lengths nearest the ROM's critical
one (its time for all of them extrapolated), the ROM's construction stages, the critical
length by both, and the ROM's error against the full model on the critical, the shortest and
the longest 1-cos gust and the DARPA gust. ``--save-model`` / ``--load-model`` keep the
linearization (about 15 min there), ``--save-rom`` / ``--load-rom`` the ROM (about 3.5 min).

The linear gust model is built once (trim + linearization with gust inputs, compile included,
reported separately). Each row: compile (first call minus a steady call), the median steady
wall time of ``--repeats`` calls (``block_until_ready``), cases per second, and the achieved
GFLOP/s of the state update (2 n^2 + 2 n 3K per step and case, the dominant matvecs; the
sensor rows are not counted). The DGEMM row times ``a @ X`` for an ``(n, n)`` by
``(n, lengths)`` product, the sweep's per-step kernel, as the machine's attainable rate.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

MESHES = {
    "small": dict(n_wing=8, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=1),
    "stability": dict(n_wing=16, n_tail=4, n_fin=2, n_fuselage=5, m_chordwise=4),
    "full": dict(),
}


_STATIC = ("sensors", "inputs", "states")


def save_model(g, path, **extra) -> None:
    """Save a :class:`~jaxsharp.encounter.LinearGustModel`'s arrays and names with ``np.savez``
    (``extra``: scalars kept beside them, e.g. the build time)."""
    import numpy as np

    from jaxsharp.encounter import LinearGustModel

    arrays = {k: np.asarray(getattr(g, k)) for k in LinearGustModel.__dataclass_fields__
              if k not in _STATIC}
    names = {k: np.asarray(getattr(g, k), dtype=str) for k in _STATIC}
    np.savez(path, **arrays, **names, **{f"extra_{k}": np.asarray(v) for k, v in extra.items()})


def load_model(path):
    """The model and the extras saved by :func:`save_model`."""
    import jax.numpy as jnp
    import numpy as np

    from jaxsharp.encounter import LinearGustModel

    z = np.load(path)
    fields = {k: (tuple(str(s) for s in z[k]) if k in _STATIC else jnp.asarray(z[k]))
              for k in LinearGustModel.__dataclass_fields__}
    extra = {k[6:]: (z[k].item() if z[k].ndim == 0 else z[k]) for k in z.files
             if k.startswith("extra_")}
    return LinearGustModel(**fields), extra


def _timed(fn, repeats):
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    steady = statistics.median(times)
    return max(first - steady, 0.0), steady


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--mesh", choices=sorted(MESHES), default="small")
    p.add_argument("--lengths", type=int, default=200)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--loop-cases", type=int, default=8,
                   help="cases of the Python-loop baseline (its rate is per case)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--full-lengths", type=int, default=None,
                   help="run the full model's vmapped sweep on only this many of the lengths "
                        "(those nearest the ROM's critical one), extrapolate its time to all "
                        "of them, and check the ROM against it (the full hale's path)")
    p.add_argument("--load-model", default=None, help="np.savez file of save_model: skip the "
                   "trim and linearization (with --full-lengths)")
    p.add_argument("--save-model", default=None, help="save the linear gust model there")
    p.add_argument("--save-rom", default=None, help="save the ROM there (with --full-lengths)")
    p.add_argument("--load-rom", default=None, help="a ROM of --save-rom, cut to --rom-order "
                   "(its leading balanced states: the balanced truncation of that order)")
    p.add_argument("--rom-tol", type=float, default=1e-7, help="balanced truncation's tol")
    p.add_argument("--rom-order", type=int, default=None, help="balanced truncation's order")
    p.add_argument("--rom-margin", type=float, default=1e-6,
                   help="balanced truncation's margin (|z| >= 1 - margin kept exactly)")
    p.add_argument("--drop-nyquist", action="store_true",
                   help="balanced_truncation(drop_nyquist=True): leave the near-Nyquist "
                        "modes out of the ROM")
    p.add_argument("--darpa-width", type=float, default=32.0,
                   help="the DARPA gust's width (m) of the ROM check (0: none)")
    args = p.parse_args()
    if args.full_lengths is not None:
        return _main_subset(args)

    import jax
    import jax.numpy as jnp

    import jaxsharp.encounter as en
    from jaxsharp.cases import HALE_SPEED, hale
    from jaxsharp.coupled import trim

    mesh = MESHES[args.mesh]
    m = mesh.get("m_chordwise", 4)
    t0 = time.perf_counter()
    model = hale(**mesh)
    sol = trim(model, jnp.asarray(HALE_SPEED))
    g = en.linear_gust_model(model, HALE_SPEED, m_wake=15 * m, trim_solution=sol)
    jax.block_until_ready(g.a)
    build = time.perf_counter() - t0
    if args.save_model:
        save_model(g, args.save_model, build_s=build)
    sens = ("root_bending_moment",)
    gs = g.select(sens)
    n, k3 = g.n_states, g.b_gust.shape[1]
    t0 = time.perf_counter()
    rom = en.balanced_truncation(g)
    t_rom = time.perf_counter() - t0
    rs = rom.model.select(sens)
    lengths = jnp.linspace(10.0, 200.0, args.lengths)
    w = 0.01 * HALE_SPEED
    steps = args.steps

    rows = []

    def flops(model_n, cases):
        return (2 * model_n**2 + 2 * model_n * k3) * steps * cases

    for label, model_, nn in (("vmapped sweep, full", gs, n), ("vmapped sweep, ROM", rs,
                                                                rom.model.n_states)):
        c, s = _timed(lambda m_=model_: en.gust_length_sweep(m_, lengths, w, steps).max,
                      args.repeats)
        rows.append((label, nn, args.lengths, c, s, args.lengths / s,
                     flops(nn, args.lengths) / s / 1e9))
    loop_lengths = lengths[: args.loop_cases]

    def loop(m_=gs):
        return [en.linear_encounter(m_, en.one_minus_cosine(m_, w, L), steps).y
                for L in loop_lengths]

    c, s = _timed(loop, args.repeats)
    rows.append(("Python loop of one jitted encounter, full", n, args.loop_cases, c, s,
                 args.loop_cases / s, flops(n, args.loop_cases) / s / 1e9))
    a = jnp.asarray(g.a)
    x = jnp.ones((n, args.lengths))
    dgemm = jax.jit(lambda a_, x_: a_ @ x_)
    _, s = _timed(lambda: dgemm(a, x), max(args.repeats, 5))
    dgemm_rate = 2 * n * n * args.lengths / s / 1e9

    print(f"gust sweeps: hale mesh '{args.mesh}' ({n} states, {k3 // 3} gust points), "
          f"{steps} steps of {float(g.dt):.4g} s, {args.lengths} gust lengths")
    print(f"linear gust model built in {build:.1f} s (trim + linearization, compile included); "
          f"ROM {rom.model.n_states} states ({rom.n_unstable} kept exactly) in {t_rom:.1f} s, "
          f"error bound {rom.error_bound:.1e}")
    print(f"{'case':44s} {'states':>6} {'cases':>5} {'compile s':>9} {'run s':>8} "
          f"{'cases/s':>9} {'GFLOP/s':>8}")
    for r in rows:
        print(f"{r[0]:44s} {r[1]:6d} {r[2]:5d} {r[3]:9.2f} {r[4]:8.3f} {r[5]:9.1f} {r[6]:8.2f}")
    print(f"{'DGEMM a @ X (the per-step kernel)':44s} {n:6d} {args.lengths:5d} {'':9s} "
          f"{s:8.4f} {'':9s} {dgemm_rate:8.2f}")
    full, loop_row = rows[0], rows[2]
    print(f"vmapped / loop throughput: {full[5] / loop_row[5]:.1f}x; sweep at "
          f"{100 * full[6] / dgemm_rate:.0f} % of the DGEMM rate; ROM / full throughput "
          f"{rows[1][5] / full[5]:.1f}x")
    # ROM accuracy on the critical gust of this sweep
    peaks = en.gust_length_sweep(gs, lengths, w, steps)["root_bending_moment"]
    L = float(lengths[int(jnp.argmax(peaks))])
    f = en.one_minus_cosine(g, w, L)
    full_r = en.linear_encounter(gs, f, steps)
    red_r = en.linear_encounter(rs, f, steps)
    err = float(jnp.abs(full_r.y - red_r.y).max() / jnp.abs(full_r.y).max())
    print(f"ROM error on the worst gust ({L:.1f} m): {err:.1e} of the peak |dRBM| "
          f"{float(jnp.abs(full_r.y).max()):.3f} N m")


def _build(args):
    """The linear gust model of the mesh (or the saved one) and its build time (s)."""
    import jax
    import jax.numpy as jnp

    import jaxsharp.encounter as en
    from jaxsharp.cases import HALE_SPEED, hale
    from jaxsharp.coupled import trim

    if args.load_model:
        g, extra = load_model(args.load_model)
        return g, float(extra.get("build_s", float("nan"))), "saved"
    mesh = MESHES[args.mesh]
    t0 = time.perf_counter()
    model = hale(**mesh)
    sol = trim(model, jnp.asarray(HALE_SPEED))
    g = en.linear_gust_model(model, HALE_SPEED, m_wake=15 * mesh.get("m_chordwise", 4),
                             trim_solution=sol)
    jax.block_until_ready(g.a)
    build = time.perf_counter() - t0
    if args.save_model:
        save_model(g, args.save_model, build_s=build)
    return g, build, "this run"


def save_rom(rom, path) -> None:
    """Save a :class:`~jaxsharp.encounter.ReducedGustModel` (:func:`save_model` of its model
    with the Hankel values, the exact part's size, the bound and the stage timings)."""
    save_model(rom.model, path, hankel=rom.hankel, n_unstable=rom.n_unstable,
               error_bound=rom.error_bound, timing_names=[k for k, _ in rom.timings],
               timing_s=[v for _, v in rom.timings])


def load_rom(path, order=None):
    """The saved ROM, cut to its first ``order`` balanced states (and the exact part): the
    balanced truncation of that order, its states being the leading ones of the saved
    balanced realization; the error bound recomputed from the Hankel values."""
    import numpy as np

    import jaxsharp.encounter as en
    from jaxsharp.encounter._model import _replace

    m, extra = load_model(path)
    nu, hsv = int(extra["n_unstable"]), np.asarray(extra["hankel"])
    r_saved = m.n_states - nu
    r = r_saved if order is None else int(order)
    if not 1 <= r <= r_saved:
        raise ValueError(f"--rom-order must be in [1, {r_saved}] (the saved ROM's balanced "
                         f"states), got {r}.")
    idx = np.r_[np.arange(r), np.arange(r_saved, r_saved + nu)]
    m = _replace(m, states=tuple(m.states[i] for i in idx), a=m.a[np.ix_(idx, idx)],
                 b_gust=m.b_gust[idx], b_u=m.b_u[idx], c=m.c[:, idx])
    timings = tuple(zip((str(k) for k in extra["timing_names"]),
                        (float(v) for v in extra["timing_s"]), strict=True))
    return en.ReducedGustModel(m, hsv, nu, float(2.0 * hsv[r:].sum() / hsv[0]), timings)


def _parabola_max(x, y):
    """The vertex of the parabola through three points around a grid maximum."""
    (x0, x1, x2), (y0, y1, y2) = x, y
    den = (x0 - x1) * (x0 - x2) * (x1 - x2)
    a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
    b = (x2**2 * (y0 - y1) + x1**2 * (y2 - y0) + x0**2 * (y1 - y2)) / den
    return -b / (2 * a)


def _grid_critical(lengths, peaks):
    import numpy as np

    i = int(np.clip(np.argmax(peaks), 1, len(lengths) - 2))
    return _parabola_max(lengths[i - 1:i + 2], peaks[i - 1:i + 2])


def _main_subset(args) -> None:
    """The full model's sweep on ``--full-lengths`` of the lengths (its 200-length time
    extrapolated), the ROM's sweep on all of them, the ROM's error against the full model."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxsharp.encounter as en
    from jaxsharp.cases import HALE_SPEED

    g, build, how = _build(args)
    sens = ("root_bending_moment", "tip_deflection")
    gs = g.select(sens)
    n, k3, steps, nl = g.n_states, g.b_gust.shape[1], args.steps, args.lengths
    if args.load_rom:
        rom, rom_how = load_rom(args.load_rom, args.rom_order), "saved"
        t_rom = sum(v for _, v in rom.timings)
    else:
        t0 = time.perf_counter()
        rom = en.balanced_truncation(g, tol=args.rom_tol, order=args.rom_order,
                                     margin=args.rom_margin, drop_nyquist=args.drop_nyquist)
        t_rom, rom_how = time.perf_counter() - t0, "this run"
        if args.save_rom:
            save_rom(rom, args.save_rom)
    r = rom.model.n_states
    rs = rom.model.select(sens)
    hsv = np.asarray(rom.hankel)
    lengths = np.linspace(10.0, 200.0, nl)
    w = 0.01 * HALE_SPEED

    def flops(model_n, cases):
        return (2 * model_n**2 + 2 * model_n * k3) * steps * cases

    def dgemm_rate(nn, cols):
        a = jnp.asarray(np.random.default_rng(0).standard_normal((nn, nn)))
        x = jnp.ones((nn, cols))
        f = jax.jit(lambda a_, x_: a_ @ x_)
        _, s = _timed(lambda: f(a, x), max(args.repeats, 5))
        return 2 * nn * nn * cols / s / 1e9, s

    rows = []
    # the ROM's sweep on every length
    c, s = _timed(lambda: en.gust_length_sweep(rs, jnp.asarray(lengths), w, steps).max,
                  args.repeats)
    rom_peaks = np.asarray(en.gust_length_sweep(rs, jnp.asarray(lengths), w, steps).abs_max)
    rows.append(("vmapped sweep, ROM", r, nl, c, s, nl / s, flops(r, nl) / s / 1e9, ""))
    rom_dgemm, rom_dgemm_s = dgemm_rate(r, nl)
    crit_rom = en.critical_gust_length(rs, w, steps, lengths=jnp.asarray(lengths))
    l_rom = float(crit_rom.length)
    # the full model's sweep on the lengths nearest the ROM's critical one
    nf = min(args.full_lengths, nl)
    near = np.sort(np.argsort(np.abs(lengths - l_rom))[:nf])
    sub = lengths[near]
    c, s = _timed(lambda: en.gust_length_sweep(gs, jnp.asarray(sub), w, steps).max,
                  args.repeats)
    full_peaks = np.asarray(en.gust_length_sweep(gs, jnp.asarray(sub), w, steps).abs_max)
    rows.append(("vmapped sweep, full", n, nf, c, s, nf / s, flops(n, nf) / s / 1e9,
                 f"{nl} lengths: {nl * s / nf:.0f} s (extrapolated)"))
    full_dgemm, full_dgemm_s = dgemm_rate(n, nf)
    loop_lengths = sub[: args.loop_cases]

    def loop():
        return [en.linear_encounter(gs, en.one_minus_cosine(gs, w, L), steps).y
                for L in loop_lengths]

    c, s = _timed(loop, args.repeats)
    lc = len(loop_lengths)
    rows.append(("Python loop of one jitted encounter, full", n, lc, c, s, lc / s,
                 flops(n, lc) / s / 1e9, f"{nl} lengths: {nl * s / lc:.0f} s (extrapolated)"))

    print(f"gust sweeps: hale mesh '{args.mesh}' ({n} states, {k3 // 3} gust points), "
          f"{steps} steps of {float(g.dt):.4g} s, {nl} gust lengths 10-200 m at "
          f"{w:.3g} m/s; load average {os.getloadavg()[0]:.1f} at the end")
    print(f"linear gust model built in {build:.1f} s ({how}: trim + linearization, compile "
          "included)")
    stages = ", ".join(f"{k} {v:.1f}" for k, v in rom.timings)
    how = (f"order {args.rom_order} of the saved ROM" if args.load_rom and args.rom_order
           else f"tol {args.rom_tol:g}" if args.rom_order is None else f"order {args.rom_order}")
    how += ", near-Nyquist modes dropped" if args.drop_nyquist else ""
    print(f"ROM: {r} states ({rom.n_unstable} kept exactly) built in {t_rom:.1f} s ({rom_how}:"
          f" {stages} s), {how}, error bound {rom.error_bound:.1e}; Hankel values above "
          + ", ".join(f"{t:g}: {int(np.sum(hsv > t * hsv[0]))}" for t in
                      (1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)))
    print(f"{'case':44s} {'states':>6} {'cases':>5} {'compile s':>9} {'run s':>8} "
          f"{'cases/s':>9} {'GFLOP/s':>8}")
    for row in rows:
        print(f"{row[0]:44s} {row[1]:6d} {row[2]:5d} {row[3]:9.2f} {row[4]:8.3f} "
              f"{row[5]:9.2f} {row[6]:8.2f}  {row[7]}")
    for nn, cols, rate, sec in ((r, nl, rom_dgemm, rom_dgemm_s), (n, nf, full_dgemm,
                                                                   full_dgemm_s)):
        print(f"{f'DGEMM ({nn}, {nn}) @ ({nn}, {cols})':44s} {nn:6d} {cols:5d} {'':9s} "
              f"{sec:8.4f} {'':9s} {rate:8.2f}")
    print(f"sweep at {100 * rows[0][6] / rom_dgemm:.0f} % (ROM) and "
          f"{100 * rows[1][6] / full_dgemm:.0f} % (full) of the DGEMM rate of its kernel; "
          "ROM / full sweep throughput "
          f"{rows[0][5] / rows[1][5]:.0f}x; ROM sweep of {nl} x {steps} steps "
          f"{rows[0][4]:.2f} s after compilation (target < 10 s)")
    # the critical length, and the ROM's peaks against the full model's on the same lengths
    ri = np.searchsorted(lengths, sub)
    pk_err = np.abs(rom_peaks[ri] - full_peaks) / full_peaks
    print(f"critical length (RBM): ROM {l_rom:.2f} m (golden section, peak "
          f"{float(crit_rom.peak):.3f} N m); on the {nf} lengths {sub[0]:.1f}-{sub[-1]:.1f} m "
          f"(parabola through the grid maximum) ROM {_grid_critical(sub, rom_peaks[ri, 0]):.2f}"
          f" m, full {_grid_critical(sub, full_peaks[:, 0]):.2f} m; the ROM's sweep peaks "
          f"there within {pk_err[:, 0].max():.1e} (RBM), {pk_err[:, 1].max():.1e} (tip) of "
          "the full model's")
    # histories on several gusts
    cases = [("critical 1-cos", en.one_minus_cosine(g, w, l_rom), l_rom),
             ("shortest 1-cos", en.one_minus_cosine(g, w, float(lengths[0])), lengths[0]),
             ("longest 1-cos", en.one_minus_cosine(g, w, float(lengths[-1])), lengths[-1])]
    if args.darpa_width > 0:
        dp = np.asarray(en.gust_length_sweep(rs, jnp.asarray(lengths), w, steps,
                                             darpa_width=args.darpa_width).abs_max)
        ld = float(lengths[int(np.argmax(dp[:, 0]))])
        cases.append((f"DARPA {args.darpa_width:g} m (ROM's worst)",
                      en.one_minus_cosine(g, w, ld, darpa_width=args.darpa_width), ld))
    print(f"{'ROM error, max |dy_ROM - dy_full| / max |dy_full|':52s} {'L (m)':>7} "
          f"{'peak dRBM':>10} {'RBM err':>8} {'peak dtip':>10} {'tip err':>8}")
    for label, field, L in cases:
        yf = np.asarray(en.linear_encounter(gs, field, steps).y)
        yr = np.asarray(en.linear_encounter(rs, field, steps).y)
        pf = np.abs(yf).max(0)
        err = np.abs(yf - yr).max(0) / pf
        print(f"{label:52s} {float(L):7.2f} {pf[0]:10.4g} {err[0]:8.1e} {pf[1]:10.4g} "
              f"{err[1]:8.1e}")


if __name__ == "__main__":
    main()
