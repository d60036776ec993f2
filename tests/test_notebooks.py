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
programs conftest keeps for them (``_KEEP_FOR_NEXT``).
"""

import pathlib

import nbformat
import pytest

NOTEBOOKS = sorted((pathlib.Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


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
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__main__"}
    try:
        for k, cell in enumerate(_code_cells(nb)):
            exec(compile(cell.source, f"{path.name}, code cell {k + 1}", "exec"), namespace)
    finally:
        plt.close("all")
