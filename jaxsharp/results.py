"""The one enumeration of solver result codes, shared by every solver in jaxsharp.

Every ``result`` field (beam static and Newmark Newton loops, the coupled Newton solve, trim,
the coupled march's per-step Newton statistics) is an int32 array holding one of these codes, so
a vmapped sweep can carry it and :func:`message` explains it on the host. The older per-module
names (``STATIC_*``, ``RESULT_*``, ``NEWTON_*``, ``TRIM_IMPLAUSIBLE``) are aliases of these.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SUCCESS", "MAX_STEPS_REACHED", "NONFINITE", "IMPLAUSIBLE", "MESSAGES", "message"]

SUCCESS = 0
"""Converged."""
MAX_STEPS_REACHED = 1
"""A Newton (load or time) step did not converge within its ``max_steps`` iterations."""
NONFINITE = 2
"""The iterates became non-finite (diverged)."""
IMPLAUSIBLE = 3
"""Newton converged, to a solution outside the physical range (trim: ``|alpha| > 30 deg``)."""

MESSAGES = {
    SUCCESS: "converged",
    MAX_STEPS_REACHED: "Newton did not converge within max_steps iterations",
    NONFINITE: "the iterates became non-finite (the solve diverged)",
    IMPLAUSIBLE: "converged to a physically implausible solution (trim: |alpha| > 30 deg)",
}
"""A one-line explanation of each code."""


def message(code) -> str:
    """The explanation of a result ``code`` (an int or a 0-d array; host side, not jittable)."""
    c = int(np.asarray(code))
    if c not in MESSAGES:
        raise ValueError(f"results.message: unknown result code {c} (known: {sorted(MESSAGES)})")
    return MESSAGES[c]
