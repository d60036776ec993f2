"""JAX's persistent compilation cache, on by default (README, "Compilation cache").

Importing jaxsharp points JAX's persistent cache at a per-user directory, so a program compiled
once (a trim, a linearization, a modal analysis) is read back from disk by every later process
that builds the same program: the CLI, the notebooks, the tests and each of their xdist workers.

Environment variables, read once when jaxsharp is imported:

- ``JAXSHARP_CACHE_DIR``: the cache directory; default ``$XDG_CACHE_HOME/jaxsharp/jax``, or
  ``~/.cache/jaxsharp/jax`` when ``XDG_CACHE_HOME`` is not set.
- ``JAXSHARP_COMPILATION_CACHE=0`` (or ``false``, ``no``, ``off``): jaxsharp does not configure
  the cache (it stays off unless JAX itself was configured).
- JAX's own settings win: with ``JAX_COMPILATION_CACHE_DIR`` set (or a directory already given to
  ``jax.config`` before jaxsharp is imported) jaxsharp changes nothing, and a
  ``JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS`` / ``..._MIN_ENTRY_SIZE_BYTES`` in the environment
  overrides the thresholds below (``JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES`` likewise
  overrides :data:`XLA_CACHES`).

JAX does not persist programs that call back into Python (``jax.pure_callback``, which is how
``eqx.error_if`` raises, and ``jax.debug.print``): those are compiled again in every process.

Processes may share the directory (pytest-xdist workers, a notebook beside the CLI). JAX 0.10
writes an entry with one unlocked ``Path.write_bytes`` after an ``exists()`` check, not a
temporary file and a rename (``jax._src.lru_cache``), so a reader can meet a half-written entry.
Entries are zlib streams (jaxsharp does not install ``zstandard``), whose checksum makes a
truncated or interleaved entry fail to decompress; JAX warns and compiles instead
(``jax._src.compiler._cache_read``: tested by truncating and splicing entries). Such an entry
is never rewritten: if the warning repeats, delete the directory.
"""

from __future__ import annotations

import os
import warnings

import jax

# Every program is written, however fast it compiled (JAX's default skips those under 1 s): an
# entry is read back in milliseconds, and a solve also compiles dozens of small programs of
# 20-100 ms each (array set-up outside the jitted solver). Measured on a warm cache, the Patil
# wing's static solve: 6.3 s with them cached, 8.2 s with a 0.2 s threshold (2 loaded cores).
MIN_COMPILE_TIME_S = 0.0
# Nor a size threshold (-1: none, and JAX does not replace it by a filesystem default).
MIN_ENTRY_SIZE_BYTES = -1
# JAX's default ("xla_gpu_per_fusion_autotune_cache_dir") puts a GPU autotuning directory
# under the cache directory into every program's compile options, even on CPU, so the same
# program got another key in every cache directory: a cache moved, copied or restored to
# another path missed every entry. "none" keeps the keys independent of the path.
XLA_CACHES = "none"

_OFF = {"0", "false", "no", "off"}


def default_cache_dir(environ=os.environ) -> str:
    """``$JAXSHARP_CACHE_DIR``, else ``$XDG_CACHE_HOME/jaxsharp/jax``, else
    ``~/.cache/jaxsharp/jax``."""
    if environ.get("JAXSHARP_CACHE_DIR"):
        return os.path.abspath(os.path.expanduser(environ["JAXSHARP_CACHE_DIR"]))
    base = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "jaxsharp", "jax")


def configure_compilation_cache(environ=os.environ) -> str | None:
    """Turn JAX's persistent compilation cache on (module docstring); returns the directory in
    use (jaxsharp's or the user's own), or None when the cache is off."""
    if environ.get("JAXSHARP_COMPILATION_CACHE", "1").strip().lower() in _OFF:
        return jax.config.jax_compilation_cache_dir
    if environ.get("JAX_COMPILATION_CACHE_DIR") or jax.config.jax_compilation_cache_dir:
        return jax.config.jax_compilation_cache_dir  # the user's own cache: leave it as set
    path = default_cache_dir(environ)
    try:
        os.makedirs(path, exist_ok=True)
        writable = os.access(path, os.W_OK | os.X_OK)
    except OSError:
        writable = False
    if not writable:
        warnings.warn(f"jaxsharp: the compilation cache directory {path!r} cannot be created or "
                      "written; the cache stays off (set JAXSHARP_CACHE_DIR to move it, or "
                      "JAXSHARP_COMPILATION_CACHE=0 to silence this).", RuntimeWarning,
                      stacklevel=3)
        return None
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_S)
    if "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES" not in environ:
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", MIN_ENTRY_SIZE_BYTES)
    if "JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES" not in environ:
        jax.config.update("jax_persistent_cache_enable_xla_caches", XLA_CACHES)
    jax.config.update("jax_compilation_cache_dir", path)
    return path
