"""Every notebook in notebooks/ executes top to bottom (public API only, small settings).

Notebooks 04-07 build the same small ``hale`` (8 wing elements, one chordwise panel) and trim
it; 04-06 linearize it (12 frozen wake rows) and 05-06 march it through a gust. They run one
after another in one kernel, each in a namespace cleared first (``%reset -f``), so that the
jitted programs they share are traced once: JAX's persistent compilation cache keeps the XLA
compilation, not the tracing, and in a fresh kernel the linearization alone is traced and
lowered in about a minute before the cache is even looked up (measured on the busy 2-core
machine with every program in the cache: notebook 05 took 206 s in a kernel of its own, 79 s
after 04 in the shared one). The others run in a kernel each.
"""

import pathlib

import jupyter_client
import nbclient
import nbformat
import pytest

NOTEBOOKS = sorted((pathlib.Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))
SHARED_KERNEL = {"04_stability.ipynb", "05_gusts.ipynb", "06_control.ipynb", "07_design.ipynb"}

# a notebook in the shared kernel starts with its user namespace empty, no figure open and its
# own working directory (its files in its tmp_path); nothing is imported here (numpy would fix
# OpenBLAS's thread count before the notebook's first cell sets it)
_RESET = """\
%reset -f
import os as _os, sys as _sys
if "matplotlib.pyplot" in _sys.modules:
    _sys.modules["matplotlib.pyplot"].close("all")
_os.chdir({path!r})
del _os, _sys
"""


@pytest.fixture(scope="module")
def shared_kernel():
    km = jupyter_client.KernelManager(kernel_name="python3")
    km.start_kernel(extra_arguments=["--HistoryManager.hist_file=:memory:"])
    yield km
    km.shutdown_kernel(now=True)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path, request):
    nb = nbformat.read(path, as_version=4)
    km = None
    if path.name in SHARED_KERNEL:
        km = request.getfixturevalue("shared_kernel")
        if not km.is_alive():  # a notebook before this one killed it
            km.restart_kernel(now=True)
        nb.cells.insert(0, nbformat.v4.new_code_cell(_RESET.format(path=str(tmp_path))))
    # per-cell limit: the aircraft notebooks compile a trim, a linearization and a coupled
    # march in one cell each (2-5 min apiece on a busy 2-core machine)
    client = nbclient.NotebookClient(nb, km=km, timeout=1500, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    try:
        client.execute()
    finally:
        if km is not None and client.kc is not None:
            client.kc.stop_channels()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors
