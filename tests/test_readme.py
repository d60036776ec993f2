"""README's Python example ("The Python API in a few lines") runs as written and prints the
figures the README states (issue 14).

Default run: the block is extracted, compiles as Python, and every name it imports from
jaxsharp exists. ``slow``: the block executes exactly as written (``exec`` in a fresh
namespace, stdout captured); its printed short-period eigenvalue, peak root bending moment and
gradient equal the README's numbers to the digits the README prints, and the gradient agrees
with a central difference of the example's own ``peak_rbm`` to the README's 1e-6 (12 min on
the 2-core machine with an empty compilation cache, nearly all compiling).

Measured at c4f30dd (-n0, the persistent cache partly warm, load 8-10: 1172 s wall, 494 s CPU):
printed (-2.0282824-1.5283338j) 126.887927 -21739.623; central difference (h = 1e-6)
-21739.63, 1.6e-7 relative.
"""

import ast
import contextlib
import importlib
import io
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
SECTION = "## The Python API in a few lines"


def _section() -> str:
    text = README.read_text()
    assert SECTION in text, f"README has no section '{SECTION}'"
    start = text.index(SECTION) + len(SECTION)
    end = text.find("\n## ", start)
    return text[start:] if end < 0 else text[start:end]


def _block() -> str:
    blocks = re.findall(r"```python\n(.*?)```", _section(), re.S)
    assert len(blocks) == 1, f"the section has {len(blocks)} python blocks, expected one"
    return blocks[0]


def _stated() -> dict:
    """The numbers the section's prose states, as written: ``{"eigenvalue": (re, sign, im),
    "peak": ..., "gradient": ..., "fd_tolerance": ...}`` (strings)."""
    prose = _section().split("```python")[0]
    eig = re.search(r"short-period eigenvalue\s+(-?\d+\.\d+)\s*([+-])\s*(\d+\.\d+)j", prose)
    peak = re.search(r"a peak of\s+(\d+(?:\.\d+)?) N m", prose)
    grad = re.search(r"gradient\s+(-?\d+\.\d+e[+-]?\d+)", prose)
    tol = re.search(r"central\s+differences agree to (\d+e-\d+)", prose)
    assert eig and peak and grad and tol, "README's stated figures not found in the prose"
    return {"eigenvalue": eig.groups(), "peak": peak.group(1), "gradient": grad.group(1),
            "fd_tolerance": tol.group(1)}


def _decimals(number: str) -> int:
    mantissa = number.split("e")[0]
    return len(mantissa.split(".")[1]) if "." in mantissa else 0


def test_block_compiles_and_its_imports_exist():
    code = _block()
    tree = ast.parse(code)
    compile(code, "README.md", "exec")
    imported = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module.startswith("jaxsharp"):
            module = importlib.import_module(node.module)
            for alias in node.names:
                assert hasattr(module, alias.name), f"{node.module}.{alias.name} does not exist"
                imported.append(f"{node.module}.{alias.name}")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("jaxsharp"):
                    importlib.import_module(alias.name)
                    imported.append(alias.name)
    assert len(imported) >= 8, imported  # the example is jaxsharp's API, not only jax's
    # the figures the slow test checks are stated, and the example prints three values
    assert _stated()
    printed = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
               and getattr(n.func, "id", None) == "print"]
    assert len(printed) == 1 and len(printed[0].args) == 3


@pytest.mark.slow  # 12 min with an empty compilation cache, 4 min with a warm one
def test_block_runs_as_written_and_prints_the_stated_figures():
    code = _block()
    stated = _stated()
    namespace = {"__name__": "__readme__"}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md", "exec"), namespace)
    printed = out.getvalue().split()
    print("README example printed:", " ".join(printed))
    assert len(printed) == 3, printed
    s = complex(printed[0].strip("()"))
    peak, grad = float(printed[1]), float(printed[2])
    re_, sign, im_ = stated["eigenvalue"]
    assert f"{s.real:.{_decimals(re_)}f}" == re_, (s, re_)
    assert f"{abs(s.imag):.{_decimals(im_)}f}" == im_ and (s.imag < 0) == (sign == "-"), (s, im_)
    assert namespace["eig"].labels[6] == "short period"
    assert f"{peak:.{_decimals(stated['peak'])}f}" == stated["peak"], (peak, stated["peak"])
    digits = _decimals(stated["gradient"])
    assert f"{grad:.{digits}e}" == f"{float(stated['gradient']):.{digits}e}", (grad, stated)
    # the gradient against a central difference of the example's own function
    peak_rbm, h = namespace["peak_rbm"], 1e-6  # rad/(N m): the peak moves by ~2e-2 N m
    fd = (float(peak_rbm(h)) - float(peak_rbm(-h))) / (2 * h)
    rel = abs(grad - fd) / abs(fd)
    print(f"gradient {grad:.6e}, central difference (h = {h:g}) {fd:.6e}, relative {rel:.1e}")
    assert rel < float(stated["fd_tolerance"]), (grad, fd, rel)
