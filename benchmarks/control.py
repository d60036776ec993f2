"""Gust-load-alleviation tuning benchmark (issue: PID control and optax tuning): one gradient of
the tuning loss against one evaluation of the same loss, both in this run, its memory, and a
whole tuning run.

Run: ``.venv/bin/python benchmarks/control.py [--mesh small|stability|full] [--steps 2000]
[--lengths 5] [--repeats 3] [--iterations 60]``.

The linear gust model of the trimmed ``hale`` is built once (trim, linearization with gust
inputs, balanced truncation; their times are reported but are not the subject). The loss is
:func:`jaxsharp.control.gla_loss` of a P law on the root bending moment -> symmetric ailerons,
over ``--lengths`` 1-cos gusts of 10-120 m, ``--steps`` steps each, on the full linear model
and on its balanced truncation (the model :func:`~jaxsharp.control.tune_gla` is meant to tune
on), and of the MIMO law of tests/test_control_gla.py (root bending moment and tip deflection
-> symmetric ailerons, a filtered RBM derivative, at half its simultaneous critical factor;
gradient with respect to Kp and Kd) on the same models, and of a P law through a sensor filter
tuned with it (``tune_gla(params=("Kp", "filter"))``: gradient with respect to Kp and the
section's four log design variables; the section started at the identity, 4 Hz / 0.2 both, and
0.35 of the P law's critical gain). Each row: compile (first call minus a
steady call), median steady wall time of
``--repeats`` calls, and the compiled program's temporary memory (XLA's memory analysis; the
march keeps every step's state for the reverse pass). ``grad / loss`` is the ratio of the
steady times, measured in the same run. Targets (issue 12): gradient <= 5x the loss; a whole
tuning run under 2 minutes after compilation on the 2-core machine. Then the tuning runs: the
P law on the ROM over the ``--lengths`` gusts, and the filter with the gain (the slow test
test_tuning_the_filter_reaches_80_percent's settings: clipped Adam 0.05, 60 iterations,
gain margin 2.1 on the ROM, the exact stability hinge) at the critical gust, 200 steps.
``--laws`` picks the rows (default all).

``--pitch-rate`` instead: the P law at half its critical gain (and at a tenth) on the M = 4,
U dt = c/4, 48-row mesh (benchmarks/gust_convergence.py's ``m4dt4``, 870 states): the peaks of
the RBM, tip deflection, vertical velocity and pitch rate at the critical gust, open and closed
(README's pitch-rate sentence; about 4 minutes, 3 GB).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# the gust benchmark's meshes and timer (benchmarks/ is on the path when run as a script)
from gusts import MESHES, _timed  # noqa: E402

S = ("root_bending_moment",)
A = ("controls[aileron_sym]",)


def _temp_mb(jitted, *args):
    try:
        stats = jitted.lower(*args).compile().memory_analysis()
        return stats.temp_size_in_bytes / 2**20
    except Exception:  # noqa: BLE001  (memory analysis is not available on every backend)
        return float("nan")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mesh", choices=list(MESHES), default="small")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--lengths", type=int, default=5)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--iterations", type=int, default=60)
    p.add_argument("--laws", default="P,MIMO,filter",
                   help="comma-separated rows among P, MIMO, filter")
    p.add_argument("--pitch-rate", action="store_true",
                   help="only the P law's pitch rate on the M = 4, U dt = c/4 mesh")
    args = p.parse_args(argv)
    if args.pitch_rate:
        return pitch_rate_m4()

    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import numpy as np
    import optax

    from jaxsharp.cases import HALE_SPEED, hale
    from jaxsharp.control import PID, SensorFilter, closed_loop_stability, gla_loss, tune_gla
    from jaxsharp.control._tuning import _filter_theta, _with
    from jaxsharp.coupled import trim
    from jaxsharp.encounter import balanced_truncation, linear_gust_model

    intensity = 0.01 * HALE_SPEED
    lengths = jnp.linspace(10.0, 120.0, args.lengths)
    print(f"jax {jax.__version__}, {os.cpu_count()} CPU cores, load average "
          f"{os.getloadavg()[0]:.1f}; hale mesh {args.mesh}, {args.lengths} gust lengths x "
          f"{args.steps} steps")
    t0 = time.perf_counter()
    model = hale(**MESHES[args.mesh])
    sol = trim(model, jnp.asarray(HALE_SPEED))
    g = linear_gust_model(model, HALE_SPEED, m_wake=12 * MESHES[args.mesh]["m_chordwise"],
                          trim_solution=sol)
    t_model = time.perf_counter() - t0
    t0 = time.perf_counter()
    rom = balanced_truncation(g).model
    t_rom = time.perf_counter() - t0
    print(f"gust model: {g.n_states} states, {t_model:.1f} s (trim + linearization, compile "
          f"included); balanced truncation: {rom.n_states} states, {t_rom:.1f} s")

    # the hand-tuned law's scale: the critical |Kp| of the P loop (bisection on the full model)
    def unstable(k):
        return closed_loop_stability(g, PID(-k), S, A).new_unstable > 0

    lo, hi = 1e-5, 1e-1
    while hi / lo > 1.01:
        mid = float(np.sqrt(lo * hi))
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    pid = PID(-0.25 * lo, Tf=0.1)

    # the MIMO law (tests/test_control_gla.py's mimo_law): gains per sensor in units of the P
    # law's critical gain times the RBM / sensor open-loop peak ratio at the critical gust
    from jaxsharp.encounter import linear_encounter, one_minus_cosine
    s2 = ("root_bending_moment", "tip_deflection")
    op = linear_encounter(g, one_minus_cosine(g, intensity, 46.06), 200, sensors=s2)
    pk = np.array([float(jnp.max(jnp.abs(op[name]))) for name in s2])
    unit = lo * pk[0] / pk
    base = PID((np.array([-1.0, -0.5]) * unit)[None], 0.0,
               (0.1 * np.array([1.0, 0.0]) * unit)[None], Tf=0.4)

    def scaled(c):
        return eqx.tree_at(lambda q: (q.Kp, q.Kd), base, (c * base.Kp, c * base.Kd))

    c_lo, c_hi = 0.2, 6.0
    while c_hi / c_lo > 1.001:
        mid = float(np.sqrt(c_lo * c_hi))
        c_lo, c_hi = ((c_lo, mid) if closed_loop_stability(g, scaled(mid), s2, A).new_unstable
                      else (mid, c_hi))
    mimo = scaled(0.5 * c_lo)
    filtered = PID(-0.35 * lo, sensor_filter=SensorFilter.section(4.0, 0.2, 4.0, 0.2))
    f_params = ("Kp", "filter")
    f_kw = {"gain_margin": 2.1, "stability_power": 1}
    chosen = set(args.laws.split(","))
    laws = [law for law in (("P", pid, S, ("Kp",), {}), ("MIMO", mimo, s2, ("Kp", "Kd"), {}),
                            ("filter", filtered, S, f_params, f_kw)) if law[0] in chosen]

    head = (f"{'row':<34}{'compile s':>10}{'steady s':>10}{'temp MB':>9}{'grad/loss':>10}")
    print(head)
    print("-" * len(head))
    for law, pid_, sens, params, kw in laws:
        for name, model_ in (("full", g), ("ROM", rom)):
            loss = gla_loss(model_, pid_, sens, A, lengths, intensity, args.steps,
                            params=params, **kw)

            def of(gains, lo_, pid_=pid_, params=params):
                # the design variables tune_gla descends: gains, and the section's logs
                return lo_(_with(pid_, params, gains))[0]

            gains = tuple(_filter_theta(pid_.sensor_filter) if k == "filter"
                          else getattr(pid_, k) for k in params)
            value = eqx.filter_jit(of)
            grad = eqx.filter_jit(jax.grad(of))
            c_v, t_v = _timed(lambda: value(gains, loss), args.repeats)  # noqa: B023
            c_g, t_g = _timed(lambda: grad(gains, loss), args.repeats)  # noqa: B023
            m_v = _temp_mb(jax.jit(of), gains, loss)
            m_g = _temp_mb(jax.jit(jax.grad(of)), gains, loss)
            row = f"{law} loss, {name} ({model_.n_states} states)"
            print(f"{row:<34}{c_v:>10.1f}{t_v:>10.3f}{m_v:>9.1f}{'':>10}")
            print(f"{law + ' gradient, ' + name:<34}{c_g:>10.1f}{t_g:>10.3f}{m_g:>9.1f}"
                  f"{t_g / t_v:>9.2f}x", flush=True)

    if "P" in chosen:
        t0 = time.perf_counter()
        res = tune_gla(rom, pid, S, A, lengths, intensity, args.steps, params=("Kp",),
                       optimizer=optax.adam(0.01), n_iterations=args.iterations, validate=g)
        wall = time.perf_counter() - t0
        print(f"tuning on the ROM: {args.iterations} iterations, {res.wall_s:.1f} s loop "
              f"({res.compile_s:.1f} s of it the first step, compile included; "
              f"{res.wall_s - res.compile_s:.1f} s after), {wall:.1f} s with the validation on "
              f"the full model; design-load reduction {res.design_reduction_percent:.1f} %, "
              f"max aileron {res.max_command_deg:.2f} deg, feasible {res.feasible}")
    if "filter" in chosen:
        from jaxsharp.encounter import critical_gust_length

        crit = float(critical_gust_length(g, intensity, 200,
                                          lengths=jnp.arange(10.0, 150.0, 5.0)).length)
        t0 = time.perf_counter()
        res = tune_gla(rom, filtered, S, A, [crit], intensity, 200, params=f_params,
                       optimizer=optax.chain(optax.clip_by_global_norm(1.0), optax.adam(0.05)),
                       n_iterations=60, validate=g, margin_tol=0.0, **f_kw)
        wall = time.perf_counter() - t0
        sp = {k: round(float(v[0]), 4) for k, v in
              res.pid.sensor_filter.section_parameters().items()}
        print(f"filter + Kp tuning on the ROM at the critical {crit:.1f} m gust: 60 iterations, "
              f"{res.wall_s:.1f} s loop ({res.compile_s:.1f} s first step; "
              f"{res.wall_s - res.compile_s:.1f} s after), {wall:.1f} s with the validation; "
              f"best iterate {res.best}, feasible {res.feasible}; full model reduction "
              f"{float(res.reduction_percent[0]):.2f} %, {res.max_command_deg:.2f} deg, "
              f"{res.max_rate_deg_s:.1f} deg/s; Kp {float(res.pid.Kp[0, 0]):.4e} "
              f"({abs(float(res.pid.Kp[0, 0])) / lo:.3f} of the critical P gain), section {sp}")
    print(f"targets: gradient <= 5x the loss; tuning < 120 s after compilation. Load average "
          f"at the end {os.getloadavg()[0]:.1f}")
    return 0


def pitch_rate_m4() -> int:
    import jax.numpy as jnp
    import numpy as np

    import jaxsharp.encounter as en
    import jaxsharp.linear as jl
    from jaxsharp.cases import HALE_SPEED, hale
    from jaxsharp.control import (
        PID,
        closed_loop_encounter,
        closed_loop_stability,
        critical_loop_gain,
    )
    from jaxsharp.coupled import trim
    from jaxsharp.gust import Uniform

    t0 = time.perf_counter()
    model = hale(**{**MESHES["small"], "m_chordwise": 4})
    sol = trim(model, jnp.asarray(HALE_SPEED))
    dt = 0.25 / HALE_SPEED  # a quarter chord (one panel) a step, 1 m chord
    lin = jl.linearize_trimmed_aircraft(model, HALE_SPEED, m_wake=48, dt=dt, trim_solution=sol,
                                        check_equilibrium=False, gust=True)
    g = en.gust_model_from_linearization(lin.system, model, lin.state, HALE_SPEED)
    intensity, n = 0.01 * HALE_SPEED, int(round(20.0 / 3.0 / dt))
    crit = en.critical_gust_length(g, intensity, n, lengths=jnp.arange(10.0, 201.0, 5.0))
    length = float(crit.length)
    n1 = int(round(1.7 / dt))
    step = jnp.zeros((n1, len(g.inputs))).at[:, g.input_index(A)].set(np.deg2rad(1.0))
    effect = float(en.linear_encounter(g, Uniform(jnp.zeros(3)), n1, inputs=step,
                                       sensors=S)["root_bending_moment"][-1])
    sign = float(np.sign(effect))
    k_c = critical_loop_gain(g, PID(sign), S, A, lo=1e-4, hi=5e-2, rtol=1e-3)
    print(f"M = 4, U dt = c/4: {g.n_states} states, critical gust {length:.2f} m (peak dRBM "
          f"{float(crit.peak):.3f} N m), +1 deg aileron_sym: dRBM {effect:+.2f} N m after "
          f"1.7 s, critical |Kp| {k_c:.4e} rad/(N m); {time.perf_counter() - t0:.0f} s")
    out = ("root_bending_moment", "tip_deflection", "vertical_velocity_g", "pitch_rate")
    field = en.one_minus_cosine(g, intensity, length)
    op = en.linear_encounter(g, field, n, sensors=out)
    for frac in (0.5, 0.1):
        pid = PID(sign * frac * k_c)
        cl = closed_loop_encounter(g, pid, S, A, field, n, outputs=out)
        for name in out:
            a, b = float(en.peak(op, name)), float(en.peak(cl, name))
            print(f"{frac} x critical: {name:20s} open {a:10.4g} closed {b:10.4g} "
                  f"({100 * (b / a - 1):+.1f} %)")
        q_o, q_c = np.asarray(op["pitch_rate"]), np.asarray(cl["pitch_rate"])
        i, j = int(np.argmax(np.abs(q_o))), int(np.argmax(np.abs(q_c)))
        print(f"  pitch-rate peak open {np.rad2deg(q_o[i]):+.4f} deg/s at {float(op.ts[i]):.2f} "
              f"s, closed {np.rad2deg(q_c[j]):+.4f} deg/s at {float(cl.ts[j]):.2f} s; aileron "
              f"{np.rad2deg(float(jnp.max(jnp.abs(cl.commands)))):.2f} deg; new unstable "
              f"{closed_loop_stability(g, pid, S, A).new_unstable}")
    print(f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
