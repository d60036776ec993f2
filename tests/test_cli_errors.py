"""Bad command lines are refused before anything is built or compiled (issue 14): one line on
stderr naming the argument and the accepted range, exit code 2.

Every row of ``BAD`` runs ``jaxsharp.cli.main`` in-process with the analyses and the case
builders replaced by functions that fail the test when called, and with a JAX monitoring
listener that fails the test on any tracing or compilation.
"""

import time

import jax
import jax.numpy as jnp
import pytest

import jaxsharp.cases
from jaxsharp import cli
from jaxsharp.cli import main

# (command line, the argument the message must name, a fragment of the accepted range or rule)
BAD = [
    # the examples of issue 14
    ("simulate hale --time -1", "--time", "> 0 (s)"),
    ("simulate patil-wing --gust-length 0", "--gust-length", "> 0 (m)"),
    ("trim hale --u-inf -5", "--u-inf", "(0, 340) m/s"),
    # speeds: non-positive, supersonic, not finite, not a number
    ("trim hale --u-inf 0", "--u-inf", "(0, 340) m/s"),
    ("trim hale --u-inf 400", "--u-inf", "(0, 340) m/s"),
    ("aero patil-wing --alpha-deg 2 --u-inf inf", "--u-inf", "finite"),
    ("stability hale --u-inf nan", "--u-inf", "finite"),
    ("simulate patil-wing --u-inf fast", "--u-inf", "finite number"),
    ("flutter patil-wing --u-min -10", "--u-min", "(0, 340) m/s"),
    ("flutter goland-wing --u-max 1e6", "--u-max", "(0, 340) m/s"),
    # speed sweeps
    ("flutter patil-wing --u-min 40 --u-max 30", "--u-min/--u-max", "--u-min < --u-max"),
    ("flutter patil-wing --u-min 30 --u-max 30", "--u-min/--u-max", "--u-min < --u-max"),
    ("flutter patil-wing --u-max 10", "--u-min/--u-max", "default sweep"),
    ("flutter patil-wing --u-step 0", "--u-step", "> 0 (m/s)"),
    ("flutter patil-wing --u-step -4", "--u-step", "> 0 (m/s)"),
    ("flutter patil-wing --u-step 30", "--u-step", "at least two speeds"),
    ("flutter patil-wing --u-step 1e-4", "--u-step", "at most 500 speeds"),
    # times and lengths
    ("simulate patil-wing --time 0", "--time", "> 0 (s)"),
    ("simulate patil-wing --time inf", "--time", "finite"),
    ("simulate hale --gust-amplitude 1 --gust-length -40", "--gust-length", "> 0 (m)"),
    ("stability hale --wake-chords 0", "--wake-chords", "> 0 (chords)"),
    ("flutter patil-wing --wake-chords -1", "--wake-chords", "> 0 (chords)"),
    ("stability hale --max-rad-s -1", "--max-rad-s", "> 0 (1/s)"),
    # mesh sizes and counts
    ("simulate patil-wing --n-elements 0", "--n-elements", "integer >= 1"),
    ("simulate patil-wing --m-chordwise -2", "--m-chordwise", "integer >= 1"),
    ("flutter patil-wing --n-elements 2.5", "--n-elements", "integer >= 1"),
    ("flutter goland-wing --m-chordwise 0", "--m-chordwise", "integer >= 1"),
    ("stability hale --n-wing 0", "--n-wing", "integer >= 1"),
    ("stability hale --n-fin 0", "--n-fin", "integer >= 1"),
    ("stability hale --n-fuselage -1", "--n-fuselage", "integer >= 1"),
    ("stability hale --n-modes 0", "--n-modes", "integer >= 1"),
    ("modes patil-wing --n-modes 0", "--n-modes", "integer >= 1"),
    ("modes patil-wing --n-modes many", "--n-modes", "integer >= 1"),
    ("stability hale --n-wing 12", "--n-wing", "multiple of 8"),
    ("stability hale --n-tail 3", "--n-tail", "even number"),
    ("simulate hale --n-elements 10", "--n-elements", "dihedral kink"),
    # angles (attached-flow UVLM: |angle| <= 20 deg)
    ("aero patil-wing --alpha-deg 45", "--alpha-deg", "[-20, 20] deg"),
    ("aero patil-wing --alpha-deg -25", "--alpha-deg", "[-20, 20] deg"),
    ("aero patil-wing --alpha-deg nan", "--alpha-deg", "finite angle"),
    ("simulate patil-wing --alpha-deg 90", "--alpha-deg", "[-20, 20] deg"),
    ("simulate hale --elevator-doublet-deg 30", "--elevator-doublet-deg", "[-20, 20] deg"),
    ("simulate patil-wing --gust-amplitude 20", "--gust-amplitude", "atan(|w| / U)"),
    ("simulate hale --gust-amplitude -15", "--gust-amplitude", "atan(|w| / U)"),
    ("simulate patil-wing --gust-amplitude nan", "--gust-amplitude", "finite"),
    ("simulate patil-wing --twist-rate inf", "--twist-rate", "finite"),
    # unknown cases, commands and options; missing arguments
    ("modes nope", "case", "unknown case 'nope'"),
    ("trim nope", "case", "built-in cases: hale"),
    ("simulate hale.toml", "case", "unknown case"),
    ("frobnicate", "command", "invalid choice"),
    ("", "command", "required"),
    ("aero patil-wing", "--alpha-deg", "required"),
    ("trim", "case", "required"),
    ("trim hale --bogus", "--bogus", "unrecognized arguments"),
    ("modes patil-wing extra", "extra", "unrecognized arguments"),
    ("cases --verbose", "--verbose", "unrecognized arguments"),
    ("demo --fast", "--fast", "unrecognized arguments"),
    # options that do not fit the kind of case
    ("trim patil-wing", "case", "needs a free-flying aircraft"),
    ("stability goland-wing", "case", "needs a free-flying aircraft"),
    ("flutter hale", "case", "flutter sweeps clamped wings"),
    ("trim hale-rigid --rigid", "--rigid", "already the stiffened aircraft"),
    ("simulate hale --twist-rate 1", "--twist-rate", "apply to clamped wings"),
    ("simulate hale --alpha-deg 2", "--alpha-deg", "apply to clamped wings"),
    ("simulate patil-wing --elevator-doublet-deg 1", "--elevator-doublet-deg",
     "has no elevator"),
    ("simulate patil-wing --gust-length 5", "--gust-length", "without --gust-amplitude"),
    # gust encounters, sweeps and gain tuning
    ("gust hale --length 0", "--length", "> 0"),
    ("gust hale --intensity -1", "--intensity", "> 0"),
    ("gust hale --intensity 5", "--intensity", "the linear model's range"),
    ("gust hale --nonlinear --intensity 20", "--intensity", "atan(w / U)"),
    ("gust hale --u-inf 0", "--u-inf", "(0, 340)"),
    ("gust hale --duration 0", "--duration", "> 0"),
    ("gust patil-wing", "case", "needs a free-flying aircraft"),
    ("gust hale --n-wing 12", "--n-wing", "multiple of 8"),
    ("gust hale --kp nan", "--kp", "finite"),
    ("gust hale --kd 1", "--ki/--kd/--tf", "give --kp too"),
    ("gust hale --kp=-1e-3 --actuator flap", "--actuator", "unknown control 'flap'"),
    ("gust hale --kp=-1e-3 --sensor rbm", "--sensor", "unknown sensor 'rbm'"),
    ("gust hale --nonlinear --kp=-1e-3 --sensor altitude", "--sensor",
     "the nonlinear closed loop feeds back"),
    ("gust-sweep hale --lengths 50:10:5", "--lengths", "A:B:STEP"),
    ("gust-sweep hale --lengths abc", "--lengths", "A:B:STEP"),
    ("gust-sweep hale --lengths 1:100000:1", "--lengths", "at most 1000 lengths"),
    ("gust-sweep hale --sensor rbm", "--sensor", "unknown sensor"),
    ("gust-sweep hale --darpa --intensity 4", "--intensity", "the linear model's range"),
    ("tune hale --limit-deg 0", "--limit-deg", "(0, 45)"),
    ("tune hale --limit-deg 60", "--limit-deg", "(0, 45)"),
    ("tune hale --rate-limit-deg-s -1", "--rate-limit-deg-s", "> 0"),
    ("tune hale --iterations 0", "--iterations", "integer >= 1"),
    ("tune goland-wing", "case", "needs a free-flying aircraft"),
    ("tune hale --darpa", "--darpa", "unrecognized arguments"),
    # structural design
    ("design patil-wing", "case", "needs a free-flying aircraft"),
    ("design hale-rigid", "case", "calibrated to the 'hale' wing"),
    ("design hale --flutter-margin 0.9", "--flutter-margin", ">= 1"),
    ("design hale --flutter-margin -1", "--flutter-margin", "> 0 (x U)"),
    ("design hale --tip-deflection-max 0", "--tip-deflection-max", "> 0 (m)"),
    ("design hale --min-gauge-mm -0.1", "--min-gauge-mm", "> 0 (mm)"),
    ("design hale --min-gauge-mm 6", "--min-gauge-mm", "5 mm maximum gauge"),
    ("design hale --n-wing 12", "--n-wing", "multiple of 8"),
    ("design hale --iterations 0", "--iterations", "integer >= 1"),
    ("design hale --n-coefficients 9", "--n-coefficients", "at most 6"),
    ("design hale --wing-elements 0", "--wing-elements", "integer >= 1"),
    ("design hale --wing-elements 100", "--wing-elements", "at most 64"),
    ("design hale --u-inf 0", "--u-inf", "(0, 340)"),
    ("design hale --darpa", "--darpa", "unrecognized arguments"),
    # output files
    ("simulate patil-wing --out /nonexistent-dir/h.npz", "--out", "directory that exists"),
    ("simulate patil-wing --plot /", "--plot", "directory that exists"),
    ("stability hale --vtk /nonexistent-dir/modes", "--vtk", "writable directory"),
    ("stability hale --vtk-elastic 2", "--vtk-elastic", "without --vtk"),
    ("stability hale --vtk modes --vtk-elastic -1", "--vtk-elastic", "integer >= 0"),
    # the published figures
    ("figures --mesh huge", "--mesh", "choose from"),
    ("figures --mesh", "--mesh", "expected one argument"),
    ("figures --out /dev/null", "--out", "writable directory"),
    ("figures --out /nonexistent-dir/figures", "--out", "writable directory"),
    ("figures hale", "hale", "unrecognized arguments"),
]

_ANALYSES = ("modes_result", "aero_result", "trim_result", "stability_result", "flutter_result",
             "simulate_result", "simulate_aircraft_result", "demo_result", "gust_result",
             "gust_sweep_result", "tune_result", "design_result", "figures_result", "_case")


@pytest.fixture(scope="module")
def jax_events():
    """Names of the JAX tracing/compilation events while ``recording`` is set."""
    events = {"recording": False, "names": []}

    def listen(name, *_, **__):
        if events["recording"]:
            events["names"].append(name)

    jax.monitoring.register_event_duration_secs_listener(listen)
    yield events
    try:  # private in jax 0.4-0.10; leaving the listener registered is harmless
        from jax._src.monitoring import unregister_event_duration_listener

        unregister_event_duration_listener(listen)
    except (ImportError, AssertionError, ValueError):
        pass


@pytest.fixture
def nothing_runs(monkeypatch, jax_events):
    def refuse(*_, **__):
        raise AssertionError("a bad command line reached an analysis or a case builder")

    for name in _ANALYSES:
        monkeypatch.setattr(cli, name, refuse)
    monkeypatch.setattr(jaxsharp.cases, "get_case", refuse)
    jax_events["names"].clear()
    jax_events["recording"] = True
    yield jax_events
    jax_events["recording"] = False


def test_the_compile_listener_sees_a_compile(jax_events):
    """The positive control of the no-compile check."""
    jax_events["names"].clear()
    jax_events["recording"] = True
    jax.jit(lambda x: x * 1.2345 + 0.5)(jnp.ones(7)).block_until_ready()
    jax_events["recording"] = False
    assert any("compile" in n for n in jax_events["names"])


def test_the_table_is_distinct_and_large():
    argvs = [argv for argv, _, _ in BAD]
    assert len(set(argvs)) == len(argvs) >= 30


@pytest.mark.parametrize(("argv", "argument", "fragment"), BAD, ids=[a or "(none)" for a, _, _
                                                                     in BAD])
def test_bad_command_line_is_refused_before_compiling(argv, argument, fragment, nothing_runs,
                                                      capsys):
    t0 = time.perf_counter()
    with pytest.raises(SystemExit) as exc:
        main(argv.split())
    elapsed = time.perf_counter() - t0
    assert exc.value.code == 2
    err = capsys.readouterr().err
    line = err.strip()
    assert "\n" not in line, err  # one line
    assert line.startswith("jaxsharp"), line
    assert argument in line and fragment in line, line
    assert str(exc.value) == line  # pytest.raises(SystemExit, match=...) sees the message
    assert not nothing_runs["names"], nothing_runs["names"]  # nothing traced or compiled
    assert elapsed < 5.0, elapsed


def test_n_modes_above_the_free_dofs_is_refused_before_the_eigen_solve(monkeypatch, capsys):
    # the upper bound depends on the case's mesh: the model is built (no compiled program), the
    # count checked, and the eigen-analysis never called
    import jaxsharp.beam._modes

    def refuse(*_, **__):
        raise AssertionError("the eigen-analysis ran")

    monkeypatch.setattr(jaxsharp.beam._modes, "_modes_core", refuse)
    with pytest.raises(SystemExit) as exc:
        main(["modes", "patil-wing", "--n-modes", "500"])
    assert exc.value.code == 2
    assert "argument --n-modes: must be an integer in [1, 192]" in capsys.readouterr().err


def test_case_kinds_match_the_builtin_cases():
    """The kinds the checks use without building a model are those of the models."""
    assert set(cli._AIRCRAFT_CASES) | set(cli._WING_CASES) == set(jaxsharp.cases.CASES)
    for name in cli._WING_CASES:
        assert not jaxsharp.cases.get_case(name, n_elements=2, m_chordwise=1).free_flying
    for name in cli._AIRCRAFT_CASES:
        model = jaxsharp.cases.get_case(name, n_wing=8, n_tail=2, n_fin=1, n_fuselage=2,
                                        m_chordwise=1)
        assert model.free_flying


def test_the_hale_mesh_rule_matches_the_builder():
    # what the CLI refuses the builder refuses, what it accepts the builder builds (n_wing 8)
    for n_wing in (4, 10, 12):
        with pytest.raises(ValueError):
            jaxsharp.cases.hale(n_wing=n_wing, n_tail=2, n_fin=1, n_fuselage=2, m_chordwise=1)
    with pytest.raises(ValueError):
        jaxsharp.cases.hale(n_wing=8, n_tail=3, n_fin=1, n_fuselage=2, m_chordwise=1)


@pytest.mark.parametrize("argv", [[], ["demo"], ["cases"], ["modes"], ["aero"], ["trim"],
                                  ["stability"], ["flutter"], ["simulate"], ["gust"],
                                  ["gust-sweep"], ["tune"], ["design"], ["figures"]])
def test_help_works(argv, nothing_runs, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: jaxsharp{''.join(' ' + a for a in argv)}")
    assert not nothing_runs["names"]
