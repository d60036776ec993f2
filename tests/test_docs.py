"""The docs never go stale: docs/api.md is a fresh build of the docstrings, every public name has
a docstring, and every ``jaxsharp.<...>`` name in docs/guide.md exists."""

import importlib
import re
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
sys.path.insert(0, str(DOCS))
import build_api  # noqa: E402

sys.path.remove(str(DOCS))

CHECKED = ("jaxsharp.beam", "jaxsharp.uvlm", "jaxsharp.coupled", "jaxsharp.linear",
           "jaxsharp.encounter", "jaxsharp.gust", "jaxsharp.rigid", "jaxsharp.rotation",
           "jaxsharp.io", "jaxsharp.cases", "jaxsharp.control", "jaxsharp.results")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    return build_api.build(tmp_path_factory.mktemp("docs") / "api.md").read_text()


def test_every_public_name_is_in_the_reference_with_a_docstring(built):
    assert set(CHECKED) <= set(build_api.PACKAGES)
    missing = build_api.missing_docstrings(CHECKED)
    assert not missing, f"public names without a docstring: {', '.join(missing)}"
    for pkg in CHECKED:
        module = importlib.import_module(pkg)
        names = build_api.public_names(module)
        assert names, pkg
        for name in names:
            assert f"### `{pkg}.{name}`" in built, f"{pkg}.{name} is not in the reference"
    assert "*(no docstring)*" not in built


def test_committed_reference_is_up_to_date(built):
    committed = (DOCS / "api.md").read_text()
    assert committed == built, ("docs/api.md is stale: rebuild it with "
                                "'python docs/build_api.py' and commit it")


def _resolve(dotted: str):
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for attr in parts[k:]:
            obj = getattr(obj, attr)  # AttributeError: the guide names something missing
        return obj
    raise ImportError(dotted)


def _guide_names() -> set[str]:
    text = (DOCS / "guide.md").read_text()
    names = set(re.findall(r"\bjaxsharp(?:\.[A-Za-z_]\w*)+", text))
    for module, imported in re.findall(r"from (jaxsharp[\w.]*) import ([\w, ]+)", text):
        names |= {f"{module}.{n.strip()}" for n in imported.split(",") if n.strip()}
    return names


def test_guide_names_resolve():
    names = _guide_names()
    assert len(names) > 30  # the guide names the API it describes
    broken = []
    for name in sorted(names):
        try:
            _resolve(name)
        except (ImportError, AttributeError) as err:
            broken.append(f"{name} ({type(err).__name__}: {err})")
    assert not broken, "docs/guide.md names what does not exist: " + "; ".join(broken)
