"""The command line: stable JSON keys (DESIGN.md §10), tables, clear errors."""

import json

import numpy as np
import pytest

from jaxsharp.cli import main


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_cases_lists_builtins(capsys):
    out = _json(capsys, ["cases", "--json"])
    assert {"hale", "hale-rigid", "patil-wing", "goland-wing"} <= set(out)


def test_modes_json_patil(capsys):
    out = _json(capsys, ["modes", "patil-wing", "--n-modes", "5", "--json"])
    omega = out["omega_rad_s"]
    assert len(omega) == 5 and len(out["labels"]) == 5
    # first flap frequency of the Patil wing: 2.243 rad/s (REFERENCES.md), 1 %
    assert omega[0] == pytest.approx(2.243, rel=0.01)
    assert out["labels"][0].startswith("flap")


def test_aero_json_keys_and_lift(capsys):
    out = _json(capsys, ["aero", "patil-wing", "--alpha-deg", "2", "--json"])
    assert {"cl", "cdi", "lift_n", "surfaces"} <= set(out)
    # lift = cl q S (per-surface values sum to the total)
    q = 0.5 * out["rho_kg_m3"] * out["u_inf_m_s"] ** 2
    assert out["lift_n"] == pytest.approx(out["cl"] * q * out["reference_area_m2"], rel=1e-12)
    assert sum(s["lift_n"] for s in out["surfaces"].values()) == pytest.approx(out["lift_n"])
    assert 0.15 < out["cl"] < 0.25  # CL_alpha of an AR-32 wing ~ 5.7/rad at 2 deg


def test_unknown_case_is_a_clear_error():
    with pytest.raises(SystemExit, match="unknown case 'nope'"):
        main(["modes", "nope"])


def test_trim_json_keys_and_values(capsys):
    """`jaxsharp trim hale --json`: one JSON object with the keys of DESIGN.md §10 on stdout,
    progress on stderr; the values are those of tests/test_coupled_trim.py (AoA 4.70 deg)."""
    assert main(["trim", "hale", "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert {"alpha_deg", "elevator_deg", "thrust_n", "tip_deflection_m",
            "root_bending_moment_n_m", "inward_tip_displacement_m", "residual"} <= set(out)
    assert "trimming 'hale'" in captured.err
    assert out["alpha_deg"] == pytest.approx(4.70, abs=0.05)
    assert out["tip_deflection_m"] == pytest.approx(3.22, rel=0.10)  # seed, see trim tests
    assert out["residual"] < 1e-3


def test_trim_unknown_or_clamped_case_is_a_clear_error():
    with pytest.raises(SystemExit, match="unknown case 'nope'"):
        main(["trim", "nope"])
    with pytest.raises(SystemExit, match="needs a free-flying"):
        main(["trim", "patil-wing"])


def test_simulate_writes_histories_and_plot(tmp_path, capsys):
    # A short gust response of the Patil wing (4 elements, M = 4, 0.2 s): the tip rises under
    # a 1 m/s upward 1-cos gust; histories go to an .npz file and a figure to a .png.
    out, fig = tmp_path / "h.npz", tmp_path / "h.png"
    main(["simulate", "patil-wing", "--u-inf", "20", "--alpha-deg", "0", "--time", "0.2",
          "--m-chordwise", "4", "--n-elements", "4", "--gust-amplitude", "1.0",
          "--gust-length", "4", "--out", str(out), "--plot", str(fig), "--json"])
    res = json.loads(capsys.readouterr().out)
    assert res["n_steps"] >= 16 and res["tip_deflection_m"]["max"] > 1e-4
    hist = np.load(out)
    assert hist["q"].shape[0] == res["n_steps"] and fig.stat().st_size > 0


def test_simulate_options_must_fit_the_case():
    with pytest.raises(SystemExit, match="apply to clamped wings"):
        main(["simulate", "hale", "--twist-rate", "1"])
    with pytest.raises(SystemExit, match="has no elevator"):
        main(["simulate", "patil-wing", "--elevator-doublet-deg", "1"])
    with pytest.raises(SystemExit, match="dihedral kink"):
        main(["simulate", "hale", "--n-elements", "10"])


@pytest.mark.slow
def test_simulate_aircraft_elevator_doublet(tmp_path, capsys):
    # The coarse hale trimmed, then 1.5 s of strongly coupled flight with a 1-degree elevator
    # doublet from t = 0.5 s (trailing edge down first): the nose drops, the flight holds trim
    # before the input. ~3 min (trim and march compilations).
    out = tmp_path / "h.npz"
    main(["simulate", "hale", "--n-elements", "8", "--m-chordwise", "2", "--time", "1.5",
          "--out", str(out), "--json"])
    res = json.loads(capsys.readouterr().out)
    assert res["pitch_deg"]["min"] < res["pitch_deg"]["trim"] - 0.1
    hist = np.load(out)
    # the steps before the doublet's: the input at t_30 = 30 dt = 0.5 s is on, while the march's
    # time there, summed step by step, is 0.49999999999999994 s
    before = hist["time"] < 0.5 - 0.5 * res["dt_s"]
    assert np.abs(np.rad2deg(hist["euler"][before, 1]) - res["pitch_deg"]["trim"]).max() < 1e-6
