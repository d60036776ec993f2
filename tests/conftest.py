"""Shared test configuration: float64 everywhere, deterministic CPU runs."""

import ctypes
import gc
import os
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# OpenBLAS threads spin while waiting and stall small LU factorizations on a busy 2-core machine
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# Every program of the test run (the library's too, and those of the notebooks and CLI processes
# it starts: they inherit XLA_FLAGS, so they share the persistent cache) compiles at XLA's
# cheapest level, tests/helpers.CHEAP_COMPILE as flags, the time marches excepted (below).
# Measured side by side on test_coupled_dynamics, test_encounter and test_control_gla (-n0,
# cache off, both at once): 650 -> 506 CPU s (-22 %); long marches run up to 2x slower,
# compilation, most of the suite, is cheaper. The same checks and tolerances.
# JAXSHARP_TEST_XLA_OPT=default keeps XLA's default.
_flags = os.environ.get("XLA_FLAGS", "")
if (os.environ.get("JAXSHARP_TEST_XLA_OPT", "cheap") != "default"
        and "xla_backend_optimization_level" not in _flags):
    os.environ["XLA_FLAGS"] = (_flags + " --xla_backend_optimization_level=0"
                               " --xla_llvm_disable_expensive_passes=true").strip()
    # ... but for the time marches, each run for hundreds of steps: they compile at XLA's
    # default level 3 (jaxsharp._xla.march_jit_kwargs; the coupled `hale`'s 300-step march:
    # 45 s compile and 6.1 s run instead of 32 s and 18.3 s, CPU, side by side). Inherited by
    # the notebook and CLI processes like XLA_FLAGS, so their keys match the workers'.
    os.environ.setdefault("JAXSHARP_MARCH_XLA_OPT", "3")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import pytest  # noqa: E402

import jaxsharp  # noqa: E402,F401

# The heaviest compilations (coupled marches and linearizations, the notebooks that repeat them)
# take several GB each: they run in two serial groups, one per xdist worker (``--dist
# loadgroup``; every other file is its own group, i.e. ``loadfile``), so at most two of them
# compile at once on the 24 GB machine (~5 GB each measured on the small meshes; in an earlier
# dry run with larger meshes two workers died when more ran together). The groups are balanced
# by their compile time, and files sharing a compiled program (through the persistent cache)
# sit in the same group so that the second one finds it: the small hale's linearization
# (test_linear_aircraft, test_encounter, test_figures' `jaxsharp figures --mesh small`: 88 s in a
# process of its own, 10 s with them in memory, notebooks 04-06), and test_design's trim gradients,
# divergence matrices and optimiser before notebook 07, which compiles the same programs.
# Across the groups, through the persistent cache, a file runs early in heavy-2 when a notebook
# repeats its programs: test_coupled_aircraft's march (notebook 03), test_linear_coupled's
# Patil linearization (notebook 04), test_control_gla's closed-loop programs (notebook 06; it
# shares the small hale's linearization too, which test_linear_aircraft, first in heavy-1,
# has cached by then).
_HEAVY = {
    "test_notebooks.py": "heavy-1", "test_linear_aircraft.py": "heavy-1",
    "test_encounter.py": "heavy-1", "test_figures.py": "heavy-1", "test_design.py": "heavy-1",
    "test_control_gla.py": "heavy-2",
    "test_linear_coupled.py": "heavy-2", "test_coupled_dynamics.py": "heavy-2",
    "test_coupled_aircraft.py": "heavy-2", "test_system.py": "heavy-2",
    # one compiled linearization of the 4-element Patil wing (gust inputs, element loads)
    "test_linear_gust.py": "patil-4x4", "test_linear_system.py": "patil-4x4",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        name = item.path.name
        item.add_marker(pytest.mark.xdist_group(_HEAVY.get(name, name)))
    # within a group the cache-sharing files first, the notebooks (which repeat them) last
    order = {"test_linear_aircraft.py": 0, "test_encounter.py": 1, "test_figures.py": 1.5,
             "test_design.py": 2, "test_notebooks.py": 4,
             "test_coupled_aircraft.py": 0, "test_linear_coupled.py": 1,
             "test_control_gla.py": 2, "test_coupled_dynamics.py": 3, "test_system.py": 3}
    # notebook 07 first among the notebooks, straight after test_design: its trim gradient (jacfwd
    # through the trim, 56-70 s to compile) is a program with a Python callback (lineax's error
    # check of the implicit-function solve), which the persistent cache does not keep; it is
    # reused only from memory, and after notebooks 01-06 JAX's in-memory caches had let it go
    # (compiled again in the dry run at f380944: 70 s)
    items.sort(key=lambda it: (order.get(it.path.name, -1), "07_design" not in it.name))


# files whose compiled programs the next file of their group uses (the small hale's trim,
# linearization and gust march, the design programs; the 4-element Patil wing's linearization):
# kept in memory for it, so it neither traces them again nor reads them back from the
# persistent cache; test_notebooks, which runs after the first three in heavy-1, and
# test_linear_system, after test_linear_gust, release them
_KEEP_FOR_NEXT = {"test_linear_aircraft.py", "test_encounter.py", "test_figures.py",
                  "test_design.py", "test_linear_gust.py"}


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs(request):
    """Drop this file's compiled XLA programs and traces when it ends (but in _KEEP_FOR_NEXT).

    A worker otherwise keeps every executable of every file it ran (GBs by the end of the run),
    on top of the next file's compiles. ``malloc_trim`` hands the freed heap back to the system:
    measured on a Patil-wing linearization, clearing the caches alone took the worker's
    resident memory from 2.77 to 2.65 GB, the trim to 0.53 GB.
    """
    yield
    if request.path.name in _KEEP_FOR_NEXT:
        return
    jax.clear_caches()
    gc.collect()
    if _LIBC is not None:
        _LIBC.malloc_trim(0)


def _libc():
    try:
        libc = ctypes.CDLL("libc.so.6")
        return libc if hasattr(libc, "malloc_trim") else None  # glibc only
    except OSError:
        return None


_LIBC = _libc()


_TIMES = os.environ.get("JAXSHARP_TEST_TIMES")
_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "main")


def pytest_configure(config):
    global _TIMES
    # under xdist the controller sees every report again: only the workers write
    if _WORKER == "main" and (config.getoption("numprocesses", None) or 0):
        _TIMES = None


def pytest_runtest_logreport(report):
    """With ``JAXSHARP_TEST_TIMES=FILE``, append each test phase's duration (s) to FILE as it
    ends, with the wall-clock end time and the xdist worker (a profile of the suite that
    survives a run cut short, unlike ``--durations``)."""
    if _TIMES and report.when in ("setup", "call", "teardown"):
        with open(_TIMES, "a") as f:
            f.write(f"{time.time():.1f}\t{_WORKER}\t{report.duration:.2f}\t{report.when}\t"
                    f"{report.outcome}\t{report.nodeid}\n")


_COMPILES = os.environ.get("JAXSHARP_COMPILE_LOG")
_CURRENT = {"test": "collection"}


def pytest_runtest_logstart(nodeid, location):
    _CURRENT["test"] = nodeid


class _CompileLog:
    """With ``JAXSHARP_COMPILE_LOG=FILE``, append one line per XLA compilation or persistent-cache
    hit (JAX's ``jax_log_compiles`` messages) with the worker and the running test: which
    programs the suite compiles, how long each takes, and which are compiled more than once."""

    def __init__(self, path):
        import logging

        self.path = path
        handler = logging.Handler()
        handler.emit = self.emit
        for name in ("jax._src.interpreters.pxla", "jax._src.dispatch",
                     "jax._src.compilation_cache", "jax._src.compiler"):
            logger = logging.getLogger(name)
            logger.addHandler(handler)
            logger.setLevel(logging.DEBUG)

    def emit(self, record):
        msg = record.getMessage()
        low = msg.lower()
        if "xla compilation" in low or "persistent compilation cache" in low or "tracing" in low:
            with open(self.path, "a") as f:
                f.write(f"{time.time():.1f}\t{_WORKER}\t{_CURRENT['test']}\t"
                        f"{msg.splitlines()[0][:300]}\n")


if _COMPILES:
    jax.config.update("jax_log_compiles", True)
    _CompileLog(_COMPILES)
