"""jaxsharp: differentiable aeroelasticity and flight dynamics of very flexible aircraft.

Importing jaxsharp enables JAX's 64-bit mode (``jax_enable_x64``): every model and solver works
in float64, and JAX's persistent compilation cache in a per-user directory (:mod:`jaxsharp._cache`:
``JAXSHARP_CACHE_DIR`` moves it, ``JAXSHARP_COMPILATION_CACHE=0`` turns it off), and it adds
an XLA flag that cuts compile times by a quarter to a third (:mod:`jaxsharp._xla`;
``JAXSHARP_XLA_FLAGS=0`` leaves ``XLA_FLAGS`` alone). Frames, axes and units are documented once
in :mod:`jaxsharp.conventions`.
"""

import os as _os

# Small dense LU factorizations (a few hundred unknowns) are slower with OpenBLAS threads that spin
# on a shared CPU; takes effect only if numpy/scipy were not imported before jaxsharp.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from ._xla import configure_xla_flags as _configure_xla_flags  # noqa: E402

_configure_xla_flags()  # before JAX creates its CPU client (jaxsharp._xla)

import jax as _jax  # noqa: E402

_jax.config.update("jax_enable_x64", True)

from ._cache import configure_compilation_cache as _configure_compilation_cache  # noqa: E402

_configure_compilation_cache()

from . import beam as beam  # noqa: E402
from . import cases as cases  # noqa: E402
from . import control as control  # noqa: E402
from . import conventions as conventions  # noqa: E402
from . import coupled as coupled  # noqa: E402
from . import design as design  # noqa: E402
from . import encounter as encounter  # noqa: E402
from . import gust as gust  # noqa: E402
from . import linear as linear  # noqa: E402
from . import results as results  # noqa: E402
from . import rigid as rigid  # noqa: E402
from . import rotation as rotation  # noqa: E402
from . import uvlm as uvlm  # noqa: E402

__version__ = "0.1.0"
