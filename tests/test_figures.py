"""``jaxsharp figures`` (jaxsharp.figures, issue 14): the published figures and their index.

The command runs on the tests' small ``hale`` (8 wing elements, M = 1, 12 frozen wake rows), the
mesh of tests/test_linear_aircraft.py, test_encounter.py and test_control_gla.py: the same
trim, linearization and gust programs (through the persistent compilation cache, or in memory
after those files in one worker). Measured at 743f111 (the trim and eigenvalues those of
test_linear_aircraft): flexible short period -2.028 +- 1.528i, 1e3-stiff -5.226 +- 1.679i 1/s;
critical gust length 46.39 m at 0.3 m/s, peak dRBM 52.17 N m (the docstrings of test_encounter
and test_control_gla quote 46.06 m and 54.36 N m, of an earlier model: neither asserts them);
the RBM -> aileron_sym P loop critical at |Kp| = 4.72e-3 rad/(N m) (bisection to 1 %), 73.7 %
less peak dRBM at half of it, 1.86 deg of aileron.

The committed figures (docs/figures, ``--mesh standard``) are checked too: the index lists
files that exist, and every figure there is in the index.
"""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from jaxsharp import figures
from jaxsharp.cli import main

DOCS = Path(__file__).resolve().parents[1] / "docs" / "figures"
_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def _links(index: Path) -> list[str]:
    """The targets of the Markdown links and images of ``index``."""
    return _LINK.findall(index.read_text())


def _check_directory(directory: Path, files: list[str]) -> None:
    """Every file listed exists, nothing else was written, the index references exactly the
    figures, and the images open and have pixels."""
    assert files[-1] == "README.md"
    assert sorted(p.name for p in directory.iterdir()) == sorted(files)
    links = _links(directory / "README.md")
    assert len(links) == len(set(links))
    assert set(links) == set(files) - {"README.md"}
    for name in files[:-1]:
        with Image.open(directory / name) as im:
            im.verify()  # a truncated or corrupt file raises
        with Image.open(directory / name) as im:
            assert im.format == {"png": "PNG", "gif": "GIF"}[name.rsplit(".", 1)[1]], name
            assert im.size[0] >= 400 and im.size[1] >= 200, (name, im.size)
            pixels = np.asarray(im.convert("L"))
            assert pixels.std() > 5.0, name  # not a blank canvas
            if im.format == "GIF":
                assert im.n_frames == 24


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("figures") / "figs"  # a new directory: made by the command
    import io
    from contextlib import redirect_stdout

    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main(["figures", "--mesh", "small", "--out", str(out), "--json"]) == 0
    return out, json.loads(buf.getvalue())


def test_small_mesh_writes_the_files_it_lists(small):
    out, res = small
    assert Path(res["out_dir"]) == out
    expected = [figures.FILES[k] for k in ("deformed_shape", "eigenvalues", "short_period_mode",
                                           "short_period_animation", "gust_lengths",
                                           "gust_closed_loop", "index")]
    assert res["files"] == expected  # pillow is a dependency of matplotlib: the GIF is there
    _check_directory(out, res["files"])
    assert res["mesh"] == "small" and res["mesh_sizes"] == figures.MESHES["small"]
    assert res["m_wake"] == 12 and res["n_states"] == 407
    index = (out / "README.md").read_text()
    for fragment in ("jaxsharp figures --mesh small", f"commit `{res['git_commit']}`",
                     "hale(n_wing=8, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=1)",
                     "407 states", "seed Fig. 7", "seed Fig. 8"):
        assert fragment in index, fragment
    assert res["git_commit"] != "unknown"  # the tests run in the checkout


def test_small_mesh_numbers_are_those_of_the_analyses(small):
    # the same programs as the test files of the module docstring: their measured numbers
    _, res = small
    sp = {k: res["flight_modes"][k]["short_period"] for k in ("flexible", "rigid")}
    assert sp["flexible"]["re_1_s"] == pytest.approx(-2.028, abs=2e-3)
    assert sp["flexible"]["im_rad_s"] == pytest.approx(1.528, abs=2e-3)
    assert sp["rigid"]["re_1_s"] == pytest.approx(-5.226, abs=2e-3)
    assert sp["rigid"]["im_rad_s"] == pytest.approx(1.679, abs=2e-3)
    assert {"phugoid", "dutch_roll"} <= set(res["flight_modes"]["flexible"])
    assert res["short_period"]["re_1_s"] == sp["flexible"]["re_1_s"]
    assert res["short_period"]["period_s"] == pytest.approx(2 * np.pi / 1.528, rel=2e-3)
    t = res["trim"]
    assert t["flexible"]["tip_deflection_m"] > 100 * t["rigid"]["tip_deflection_m"] > 0
    g = res["gust"]
    assert g["n_steps"] == 200 and g["intensity_m_s"] == pytest.approx(0.3)
    assert g["critical_length_m"] == pytest.approx(46.39, abs=0.05)
    assert g["peak_rbm_variation_n_m"] == pytest.approx(52.17, abs=0.02)
    c = res["closed_loop"]
    assert c["critical_kp_rad_per_n_m"] == pytest.approx(-4.72e-3, rel=0.011)
    assert c["kp_rad_per_n_m"] == pytest.approx(0.5 * c["critical_kp_rad_per_n_m"])
    assert c["rbm_reduction_percent"] == pytest.approx(73.7, abs=1.0)
    assert c["tip_deflection_reduction_percent"] > 0 and c["new_unstable_eigenvalues"] == 0
    assert 1.0 < c["max_aileron_deg"] < 10.0


def test_an_out_path_that_is_a_file_is_refused_before_anything_runs(tmp_path, monkeypatch,
                                                                    capsys):
    # (the bad-argument table of tests/test_cli_errors.py checks that nothing compiles)
    def refuse(*_, **__):
        raise AssertionError("make_figures ran")

    path = tmp_path / "figures.png"
    path.write_bytes(b"")
    with monkeypatch.context() as patch:
        patch.setattr(figures, "make_figures", refuse)
        with pytest.raises(SystemExit) as exc:
            main(["figures", "--mesh", "small", "--out", str(path)])
    assert exc.value.code == 2
    assert "argument --out: must be a writable directory" in capsys.readouterr().err
    # the library function refuses them too, before building anything
    with pytest.raises(ValueError, match="out must be a directory"):
        figures.make_figures(path, "small")
    with pytest.raises(ValueError, match="mesh must be one of small, standard"):
        figures.make_figures(tmp_path / "new", "huge")
    assert not (tmp_path / "new").exists()


def test_committed_figures_are_indexed():
    index = DOCS / "README.md"
    assert index.is_file(), "docs/figures/README.md is missing: run 'jaxsharp figures'"
    links = _links(index)
    assert links, "the index references no figure"
    missing = [name for name in links if not (DOCS / name).is_file()]
    assert not missing, f"docs/figures/README.md lists missing files: {missing}"
    on_disk = {p.name for p in DOCS.iterdir()} - {"README.md"}
    assert on_disk == set(links), f"figures not in the index: {on_disk - set(links)}"
    text = index.read_text()
    assert "jaxsharp figures --mesh standard" in text
    assert re.search(r"commit `[0-9a-f]{7,}", text), "the index names no commit"
    total = sum((DOCS / name).stat().st_size for name in links)
    assert total < 3_000_000, f"docs/figures holds {total / 1e6:.2f} MB (limit 3 MB)"
