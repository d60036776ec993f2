"""Write the API reference ``docs/api.md`` from the docstrings (standard library only).

    python docs/build_api.py            # writes docs/api.md
    python docs/build_api.py OUT.md     # writes OUT.md

Every public name of each subpackage in :data:`PACKAGES` (its ``__all__``, else its non-private
re-exports) gets its signature and docstring. Constants have no ``__doc__`` of their own: their
docstring is the string literal written right after their assignment in the defining module
(read with :mod:`ast`). :func:`missing_docstrings` lists the public names without one
(``tests/test_docs.py`` requires none, and that ``docs/api.md`` equals a fresh build).
"""

from __future__ import annotations

import ast
import importlib
import inspect
import re
import sys
import types
from pathlib import Path

PACKAGES = ("jaxsharp.beam", "jaxsharp.uvlm", "jaxsharp.rigid", "jaxsharp.gust", "jaxsharp.control",
            "jaxsharp.rotation", "jaxsharp.coupled", "jaxsharp.linear", "jaxsharp.encounter",
            "jaxsharp.design", "jaxsharp.io", "jaxsharp.cases", "jaxsharp.results",
            "jaxsharp.conventions")
"""The documented packages, in the order of the dependencies."""

DEFAULT_OUT = Path(__file__).resolve().parent / "api.md"


def public_names(module) -> list[str]:
    """The public names of ``module``: its ``__all__``, else every name not starting with ``_``
    that is not a module (sorted, case-insensitively)."""
    names = getattr(module, "__all__", None)
    if names is None:
        names = [n for n, v in vars(module).items()
                 if not n.startswith("_") and not isinstance(v, types.ModuleType)
                 and type(v).__name__ != "_Feature"]  # from __future__ import ...
    return sorted(names, key=lambda n: (n.lower(), n))


def _attribute_docstrings(module) -> dict[str, str]:
    """``{name: docstring}`` of the module-level assignments followed by a string literal, in
    ``module`` and, for a package, every module file in its folder."""
    files = []
    path = getattr(module, "__file__", None)
    if path:
        path = Path(path)
        files = sorted(path.parent.glob("*.py")) if path.name == "__init__.py" else [path]
    out: dict[str, str] = {}
    for file in files:
        body = ast.parse(file.read_text(encoding="utf-8")).body
        for stmt, nxt in zip(body, body[1:], strict=False):
            if not (isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                    and isinstance(nxt.value.value, str)):
                continue
            targets = (stmt.targets if isinstance(stmt, ast.Assign) else
                       [stmt.target] if isinstance(stmt, ast.AnnAssign) else [])
            for t in targets:
                if isinstance(t, ast.Name):
                    out.setdefault(t.id, inspect.cleandoc(nxt.value.value))
    return out


def _is_documentable(obj) -> bool:
    """Objects that carry their own ``__doc__`` (classes, functions, jitted wrappers)."""
    return inspect.isclass(obj) or inspect.isroutine(obj) or hasattr(obj, "__wrapped__")


def docstring(module, name: str, attribute_docs: dict | None = None) -> str:
    """The docstring of ``module.name`` ('' when it has none of its own: an inherited class
    docstring or a dataclass's generated ``Name(field, ...)`` line do not count)."""
    obj = getattr(module, name)
    if _is_documentable(obj):
        doc = obj.__dict__.get("__doc__") if inspect.isclass(obj) else obj.__doc__
        if not isinstance(doc, str):
            return ""
        doc = inspect.cleandoc(doc)
        if inspect.isclass(obj) and doc.startswith(f"{obj.__name__}(") and "\n" not in doc:
            return ""  # dataclasses.dataclass's placeholder
        return doc
    docs = _attribute_docstrings(module) if attribute_docs is None else attribute_docs
    return docs.get(name, "")


def _signature(obj, name: str) -> str:
    if not callable(obj):
        text = repr(obj)
        return f"{name} = {text if len(text) <= 200 else text[:200] + ' ...'}"
    try:
        sig = str(inspect.signature(obj))
    except (TypeError, ValueError):
        sig = "(...)"
    prefix = "class " if inspect.isclass(obj) else ""
    return f"{prefix}{name}{sig}"


def _clean(text: str) -> str:
    return re.sub(r" at 0x[0-9a-fA-F]+", "", text)  # object addresses change between runs


def missing_docstrings(packages=PACKAGES) -> list[str]:
    """Dotted names of the public names without a docstring of their own."""
    out = []
    for pkg in packages:
        module = importlib.import_module(pkg)
        docs = _attribute_docstrings(module)
        out += [f"{pkg}.{n}" for n in public_names(module) if not docstring(module, n, docs)]
    return out


def render(packages=PACKAGES) -> str:
    """The Markdown text of the API reference."""
    lines = ["# jaxsharp API reference", "",
             "Generated from the docstrings by `python docs/build_api.py`; do not edit (the "
             "tests check that this file equals a fresh build).", ""]
    lines += [f"- [`{pkg}`](#{pkg.replace('.', '')})" for pkg in packages] + [""]
    for pkg in packages:
        module = importlib.import_module(pkg)
        docs = _attribute_docstrings(module)
        lines += [f"## {pkg}", "", inspect.cleandoc(module.__doc__ or ""), ""]
        for name in public_names(module):
            obj = getattr(module, name)
            lines += [f"### `{pkg}.{name}`", "", "```python", _clean(_signature(obj, name)),
                      "```", "", docstring(module, name, docs) or "*(no docstring)*", ""]
    return "\n".join(lines).rstrip() + "\n"


def build(out=DEFAULT_OUT) -> Path:
    """Write the reference to ``out``; returns its path."""
    out = Path(out)
    out.write_text(render(), encoding="utf-8")
    return out


if __name__ == "__main__":
    print(build(sys.argv[1] if len(sys.argv) > 1 else DEFAULT_OUT))
