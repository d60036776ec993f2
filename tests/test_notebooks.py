"""Every notebook in notebooks/ executes top to bottom (public API only, small settings).

The notebooks are plain Python (no magics, no shell escapes, no display calls), so their code
cells run here, in order, in the pytest worker itself: each notebook in a namespace of its own,
in a working directory of its own (its tmp_path), with matplotlib's non-interactive backend and
every figure closed after it. A kernel would add only isolation, and at a price: JAX's persistent
compilation cache keeps a program's XLA compilation, not its tracing, and a fresh kernel traces
again what the test files before it already traced (the small ``hale``'s trim, linearization and
gust march: notebook 05 took 206 s in a kernel of its own, 79 s after 04 in a shared one). In
the worker, notebooks 04-07 find those programs still in memory: they run after
test_linear_aircraft, test_encounter and test_design in the same xdist group, whose compiled
programs conftest keeps for them (``_KEEP_FOR_NEXT``). Notebook 03, whose programs come from the
other worker's files through the persistent cache, runs in a fresh interpreter instead
(``_FRESH_PROCESS``).
"""

import os
import pathlib
import subprocess
import sys

import nbformat
import pytest

NOTEBOOKS = sorted((pathlib.Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))

# Notebooks run in a fresh interpreter instead: those whose programs come from the other xdist
# group's files through the persistent cache, not from this worker's memory. The persistent-cache
# key hashes the lowered module, and the module depends on the worker's history: JAX lowers a
# jitted sub-function once per distinct ClosedJaxpr object, and those objects come from its
# bounded in-memory caches (a sub-jaxpr kept from an earlier file's trace next to a vmapped copy
# made again after its LRU entry went, batching._batch_jaxpr2: one private function more), so
# after test_linear_aircraft .. test_design notebook 03's trim got another key than
# test_coupled_aircraft's (c74f53f5.. / 3f8da902.. against 6e318374..) and compiled again.
# A fresh process traces as test_coupled_aircraft does (it runs first in heavy-2, after files
# whose caches conftest cleared); jax.clear_caches() in-process would do too, but would drop
# the programs that conftest keeps for notebooks 04-07.
_FRESH_PROCESS = {"03_aircraft.ipynb"}

_RUNNER = r"""
import sys
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import nbformat
nb = nbformat.read(sys.argv[1], as_version=4)
namespace = {"__name__": "__main__"}
try:
    for k, cell in enumerate(c for c in nb.cells if c.cell_type == "code"):
        exec(compile(cell.source, f"{sys.argv[2]}, code cell {k + 1}", "exec"), namespace)
finally:
    plt.close("all")
"""


def _code_cells(nb):
    cells = [c for c in nb.cells if c.cell_type == "code"]
    for c in cells:  # the in-process run assumes plain Python: say so if a notebook changes
        lines = [ln.lstrip() for ln in c.source.splitlines()]
        assert not any(ln.startswith(("%", "!")) for ln in lines), (
            "a notebook cell uses an IPython magic or shell escape; run it in a kernel "
            f"instead:\n{c.source}")
    return cells


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nb = nbformat.read(path, as_version=4)
    cells = _code_cells(nb)
    if path.name in _FRESH_PROCESS:
        out = subprocess.run([sys.executable, "-c", _RUNNER, str(path), path.name], cwd=tmp_path,
                             env=dict(os.environ), capture_output=True, text=True,
                             timeout=1200)
        print(out.stdout, out.stderr[-4000:])
        assert out.returncode == 0, f"{path.name} failed in its own process:\n{out.stderr[-4000:]}"
        return
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__main__"}
    try:
        for k, cell in enumerate(cells):
            exec(compile(cell.source, f"{path.name}, code cell {k + 1}", "exec"), namespace)
    finally:
        plt.close("all")
