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
"""

from __future__ import annotations

import os

FLAG = "--xla_cpu_use_fusion_emitters=false"
_OFF = {"0", "false", "no", "off"}


def configure_xla_flags(environ=os.environ) -> bool:
    """Add :data:`FLAG` to ``XLA_FLAGS`` (module docstring); True if it was added."""
    if environ.get("JAXSHARP_XLA_FLAGS", "1").strip().lower() in _OFF:
        return False
    flags = environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" in flags:
        return False
    environ["XLA_FLAGS"] = f"{flags} {FLAG}".strip()
    return True
