"""XLA compiler flags jaxsharp sets before JAX creates its CPU client (README, "Compile time").

``--xla_cpu_use_fusion_emitters=false``: XLA's CPU backend then emits its fused elementwise
kernels with the classic elemental emitter instead of the newer MLIR fusion emitters. jaxsharp's
programs are dominated by large fusions (the beam's Newton matrix is the third derivative of the
element kinetic energy), and the MLIR pipeline spends most of their compile time on them.
Measured with the cache off (CPU time): the coarse ``hale``'s beam Newton matrix compiles in
16-17 s instead of 27-31 s; the first calls of ``benchmarks/compile.py --quick``'s entry points
take 25-35 % less (README, "Compile time"; ``--xla`` measures it). Results were bitwise equal
where compared, and run times are within the noise (one entry 8 % slower, most faster).

Environment, read once when jaxsharp is imported:

- ``JAXSHARP_XLA_FLAGS=0`` (or ``false``, ``no``, ``off``): jaxsharp leaves ``XLA_FLAGS`` alone.
- A ``XLA_FLAGS`` that already names ``xla_cpu_use_fusion_emitters`` is the user's choice and is
  kept as it is.

The flag only takes effect if jaxsharp is imported before the first JAX computation of the
process (XLA reads ``XLA_FLAGS`` once, when the CPU client is created); otherwise it changes
nothing. It is part of JAX's persistent-cache key, so programs compiled with and without it never
mix.

``JAXSHARP_MARCH_XLA_OPT=N`` (an integer, 0-3; unset by default): the time marches, programs
that run one compiled step hundreds of times (:func:`jaxsharp.coupled.simulate`), compile at XLA
backend optimisation level ``N`` (with LLVM's expensive passes unless ``N`` is 0) whatever
``XLA_FLAGS`` says. The test suite compiles everything else at level 0 (cheaper compiles) and
sets ``N = 3``, XLA's default, for the marches: measured on the coarse free ``hale``'s 300-step
strongly coupled march (CPU s, side by side), level 0 compiles in 32 s and runs in 18.3 s, level
3 in 51 s and 8.5 s, so a march run twice or more is cheaper at level 3. JAX takes compiler
options on a top-level jit only: a march called inside another jit (or grad, vmap) runs a twin
program without them (``coupled._system._run_march``). Unset, these programs compile exactly as
every other one (same compile options, same persistent-cache keys).

``jaxsharp demo`` (and ``trim``, ``modes``, ``aero``: ``cli.CHEAP_COMPILE_COMMANDS``) runs each
of its programs once or a few times, so compilation is nearly all of its first run:
:func:`prefer_cheap_compile` gives its process the test suite's settings,
XLA's backend level 0 with LLVM's expensive passes off for every program (:data:`CHEAP_FLAGS`
added to ``XLA_FLAGS``) and level 3 for the time marches (``JAXSHARP_MARCH_XLA_OPT=3``).
Measured on the demo with an empty cache (the shared 2-core machine, load 4-7, README): 302
-> 182-191 CPU s; the linearization's matrices agree with level 3's to 2.2e-15. An
``XLA_FLAGS`` that already sets an optimisation level, ``JAXSHARP_XLA_FLAGS=0``, or a
``JAXSHARP_MARCH_XLA_OPT`` of the user's own are kept. Importing jaxsharp creates no JAX array,
so the CPU client does not exist yet when the command line is read.
"""

from __future__ import annotations

import os

FLAG = "--xla_cpu_use_fusion_emitters=false"
_OFF = {"0", "false", "no", "off"}


def march_jit_kwargs(environ=os.environ) -> dict:
    """Keyword arguments for the ``eqx.filter_jit`` of a time march: ``compiler_options``
    from ``JAXSHARP_MARCH_XLA_OPT`` (module docstring), or none when it is unset."""
    raw = environ.get("JAXSHARP_MARCH_XLA_OPT", "").strip()
    if not raw:
        return {}
    if raw not in {"0", "1", "2", "3"}:
        raise ValueError(f"JAXSHARP_MARCH_XLA_OPT={raw!r}: expected an XLA backend optimisation "
                         "level 0, 1, 2 or 3 (or unset)")
    level = int(raw)
    return {"compiler_options": {"xla_backend_optimization_level": level,
                                 "xla_llvm_disable_expensive_passes": level == 0}}


CHEAP_FLAGS = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"


def prefer_cheap_compile(environ=os.environ) -> bool:
    """For a process whose programs run once or a few times each (module docstring): add
    :data:`CHEAP_FLAGS` to ``XLA_FLAGS`` and default ``JAXSHARP_MARCH_XLA_OPT`` to 3; True if
    the flags were added. Effective only before JAX creates its CPU client (it reads
    ``XLA_FLAGS`` once): afterwards it changes nothing and returns False."""
    if environ.get("JAXSHARP_XLA_FLAGS", "1").strip().lower() in _OFF:
        return False
    flags = environ.get("XLA_FLAGS", "")
    if "xla_backend_optimization_level" in flags:
        return False
    if environ is os.environ:
        from jax._src import xla_bridge

        if xla_bridge.backends_are_initialized():
            return False
    environ["XLA_FLAGS"] = f"{flags} {CHEAP_FLAGS}".strip()
    environ.setdefault("JAXSHARP_MARCH_XLA_OPT", "3")
    return True


def configure_xla_flags(environ=os.environ) -> bool:
    """Add :data:`FLAG` to ``XLA_FLAGS`` (module docstring); True if it was added."""
    if environ.get("JAXSHARP_XLA_FLAGS", "1").strip().lower() in _OFF:
        return False
    flags = environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" in flags:
        return False
    environ["XLA_FLAGS"] = f"{flags} {FLAG}".strip()
    return True
