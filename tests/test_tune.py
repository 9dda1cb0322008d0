"""``ladrc tune``: per-joint gains for the scenario's task, within the limits, never worse than the start,
on any scenario the runner accepts (a URDF without damping included); edges of the search said aloud."""

from __future__ import annotations

import math
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ladrc.analysis import compute_metrics
from ladrc.cli.main import main
from ladrc.scenario import build, load_scenario, run_setup
from ladrc.studies.tune import DEFAULT_ENCODER_COUNTS, Evaluation, tune

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DATA = Path(__file__).parent / "data"

#: The 7-joint test arm with its URDF damping removed (viscous_friction = 0), no sensor, no limits given.
UNDAMPED = textwrap.dedent(f"""
    name = "undamped"
    duration = 0.6
    sample_time = 0.001
    [robot]
    urdf = "{DATA / 'arm7.urdf'}"
    viscous_friction = 0.0
    [initial]
    q = 0.05
    [reference]
    kind = "sine"
    amplitude = 0.2
    omega = 3.0
    [controllers.LADRC]
    type = "ladrc"
    wc = 10
    [controllers.PID]
    type = "pid"
    kp = 200
    kd = 20
""")


@pytest.fixture(scope="module")
def undamped(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("tune") / "undamped.toml"
    p.write_text(UNDAMPED)
    return p


@pytest.mark.parametrize("controller", ["LADRC", "PID"])
@pytest.mark.slow
def test_tune_on_an_undamped_urdf_is_no_worse_than_the_start_and_within_the_bounds(undamped, controller):
    setup = build(load_scenario(undamped))
    assert np.all(setup.plant.drives.viscous == 0)
    r = tune(setup, controller, passes=1)
    assert r.controller == controller and r.kind == controller.lower()
    assert r.best_full.key() <= r.start_full.key()          # no worse on the whole scenario
    assert r.best.key() <= r.start.key()                    # nor on the search runs
    assert r.sensor.encoder_counts == DEFAULT_ENCODER_COUNTS  # stated default encoder: the scenario has none
    assert "encoder" in r.sensor_note
    if r.best_full.feasible:
        assert np.all(r.best_full.max_torque <= r.torque_limit)
        assert np.all(r.best_full.torque_noise <= r.max_torque_noise)
    if controller == "LADRC":
        wo_h = np.array(r.best.params["wc"]) * np.array(r.best.params["wo_ratio"]) * setup.scenario.sample_time
        assert np.all(wo_h <= 0.5 * (1 + 1e-9))
    # The tuned scenario loads and, re-run through the ordinary runner with the tuning's encoder,
    # reproduces the reported cost.
    d = dict(r.tuned)
    d["sensors"] = {**d.get("sensors", {}), "encoder_counts": DEFAULT_ENCODER_COUNTS}
    tuned = load_scenario_from_dict(d, undamped.parent)
    res = run_setup(tuned, controllers=[controller], engine="compiled")[controller]
    assert res.diverged is None
    assert compute_metrics(res).rms_error.sum() == pytest.approx(r.best_full.cost, rel=1e-9)


def load_scenario_from_dict(d: dict, folder: Path):
    import tomli_w

    p = folder / "tuned_from_dict.toml"
    p.write_text(tomli_w.dumps(d))
    return build(load_scenario(p))


@pytest.mark.slow
def test_an_optimum_on_a_hard_bound_is_reported(undamped):
    # A light arm without torque limits, tuned fast: the sampling bound wo·h stops wc, and says so.
    setup = build(load_scenario(undamped))
    r = tune(setup, "LADRC", passes=1, max_wo_h=0.05)
    at_bound = [n for n in r.notes if "stopped there" in n]
    assert at_bound and any("sampling bound wo·h <= 0.05" in n for n in at_bound)
    wo_h = np.array(r.best.params["wc"]) * np.array(r.best.params["wo_ratio"]) * 1e-3
    assert np.all(wo_h <= 0.05 * (1 + 1e-9))


@pytest.mark.slow
def test_a_start_outside_the_sampling_bound_is_a_violation_the_search_removes(tmp_path):
    p = tmp_path / "fast.toml"
    p.write_text(UNDAMPED.replace("wc = 10", "wc = 150"))   # wo·h = 0.75 at wo_ratio 5
    r = tune(build(load_scenario(p)), "LADRC", passes=1, duration=0.3)
    assert r.start.violation > 0 and any("above the sampling bound" in n for n in r.notes)
    assert r.best.violation < r.start.violation


def test_evaluation_order_is_violation_then_cost():
    z = np.zeros(1)
    a = Evaluation({}, 10.0, 0.0, z, z, z)
    b = Evaluation({}, 1.0, 0.1, z, z, z)
    assert min([b, a], key=Evaluation.key) is a and a.feasible and not b.feasible


@pytest.mark.slow
def test_tune_command_writes_the_scenario_shows_stages_and_checks(undamped, tmp_path, capsys):
    out = tmp_path / "tuned.toml"
    assert main(["tune", str(undamped), "--controller", "PID", "--passes", "1", "--out", str(out), "--check"]) == 0
    cap = capsys.readouterr()
    assert "stage 1/" in cap.err            # not a terminal: one line per stage
    assert "check: PID" in cap.out and "before:" in cap.out and "after :" in cap.out
    data = tomllib.loads(out.read_text())
    assert set(data["controllers"]) == {"LADRC", "PID"} and len(data["controllers"]["PID"]["kp"]) == 7
    assert out.read_text().startswith("# ladrc tune: PID (PID)")


@pytest.mark.parametrize("argv,message", [(["--passes", "0"], "--passes: expected an integer from 1 to 20"),
                                          (["--controller", "nope"], "no controller named 'nope'"),
                                          (["--max-wo-h", "-1"], "--max-wo-h: expected a number in (0"),
                                          (["--workers", "0"], "--workers: expected an integer from 1 to 1024")])
def test_tune_bad_options_are_one_line_errors(undamped, tmp_path, capsys, argv, message):
    assert main(["tune", str(undamped), "--out", str(tmp_path / "x.toml"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
    assert not (tmp_path / "x.toml").exists()


def test_noise_bound_is_active_with_the_default_encoder(undamped):
    # With a tight noise share the torque jitter bound binds: the tuned gains respect it (or say they cannot).
    r = tune(build(load_scenario(undamped)), "PID", passes=1, noise_share=1e-3)
    assert math.isfinite(r.best_full.cost)
    if r.best_full.feasible:
        assert np.all(r.best_full.torque_noise <= r.max_torque_noise * (1 + 1e-12))


ROTOR_SINE = textwrap.dedent(f"""
    name = "rotor-sine"
    duration = 12.0
    sample_time = 0.001
    [robot]
    urdf = "{DATA / 'rotor.urdf'}"
    viscous_friction = 0.01
    [reference]
    kind = "sine"
    amplitude = 0.1
    omega = 5.0
    [controllers.PID]
    type = "pid"
    kp = 2.0
    ki = 0.5
    kd = 0.1
""")


@pytest.mark.slow
def test_pid_explanation_error_gain_predicts_the_simulated_tracking_error(tmp_path):
    from ladrc.report.pid_baseline import pid_explanation

    p = tmp_path / "rotor.toml"
    p.write_text(ROTOR_SINE)
    setup = build(load_scenario(p))
    e = pid_explanation(setup, "PID")
    assert e.inertia[0] == pytest.approx(0.05) and e.omega_n[0] == pytest.approx(math.sqrt(2.0 / 0.05))
    assert e.zeta[0] == pytest.approx((0.1 + 0.01) / (2 * math.sqrt(2.0 * 0.05)))
    r = run_setup(setup, engine="pinocchio")["PID"]
    tail = r.t > 8.0
    err = (r.q_ref - r.q)[tail, 0]
    measured = 0.5 * (err.max() - err.min())        # steady-state amplitude of the error
    assert measured == pytest.approx(e.predicted_error[0], rel=0.02)
    assert e.gravity_max[0] < 1e-12                  # the rotor's axis is vertical


@pytest.mark.slow
def test_tuned_pid_baseline_beats_the_paper_gains_and_the_section_shows_four_controllers():
    from ladrc.cli.outputs import metrics_of
    from ladrc.report.pid_baseline import TUNED_LABEL, pid_baseline_markdown, tuned_pid_baseline

    setup = build(load_scenario("paper-tracking"))
    res = run_setup(setup, engine="compiled")
    met = metrics_of(res)
    base = tuned_pid_baseline(setup)
    assert base.metrics is not None
    assert base.metrics.rms_error.sum() <= met["PID"].rms_error.sum()
    assert np.all(base.metrics.max_torque <= base.tune.torque_limit * (1 + 1e-9)) or not base.tune.best_full.feasible
    text = "\n".join(pid_baseline_markdown(base, res, met))
    assert f"| joint | LADRC | LADRC-FF | PID | {TUNED_LABEL} |" in text
    assert "√(K_p/D_jj)" in text and "|G|/K_p" in text


@pytest.mark.slow
def test_tuned_pid_is_stable_in_the_coupled_analysis_of_the_written_scenario(undamped, tmp_path):
    from ladrc.analysis.coupled import analyze_coupled

    setup = build(load_scenario(undamped))
    r = tune(setup, "PID", passes=1)
    assert r.start_full.linear_growth > 0          # the scenario's PID (200, 0, 20): unstable on the wrist
    assert r.best_full.linear_growth < 0
    tuned = load_scenario_from_dict(r.tuned, tmp_path)
    a = analyze_coupled(tuned, "PID", poses=8)       # the command's own path agrees with the tuner's
    assert a.stable_along_reference
    assert max(p.max_real_s for p in a.poses) == pytest.approx(r.best_full.linear_growth, rel=1e-6, abs=1e-9)


@pytest.mark.slow
def test_a_wrong_b0_in_the_scenario_is_recovered_through_the_model_seed(tmp_path):
    # b0 a hundred times off on the wrist: the scenario's LADRC diverges; the model-based seed brings b0
    # back to [D(q0)^-1]_jj and the search reaches a finished run. (On this arm no decentralized LADRC of
    # the search is linearly stable at every pose, docs/sweeps.md; the growth rate still falls.)
    p = tmp_path / "wrong_b0.toml"
    p.write_text(UNDAMPED.replace('wc = 10\n', 'wc = 10\nb0 = [0.1, 0.1, 0.2, 0.5, 1.0, 1.0, 1.0]\n'))
    setup = build(load_scenario(p))
    r = tune(setup, "LADRC", passes=1)
    assert r.start_full.diverged is not None
    assert r.best_full.diverged is None and r.best_full.linear_growth < r.start_full.linear_growth
    assert any("model-based seed" in n for n in r.notes)


@pytest.mark.slow
def test_tune_models_runs_the_same_search_per_model_and_keeps_the_best(undamped):
    from ladrc.controllers.ladrc import MODELS
    from ladrc.studies.tune import tune_models

    setup = build(load_scenario(undamped))
    r = tune_models(setup, "LADRC", MODELS, passes=1)
    assert set(r.by_model) == set(MODELS)
    assert r.model == min(r.by_model, key=lambda m: r.by_model[m].best_full.key())
    # no worse than the scenario's own controller (model = "none", its gains) over the whole scenario
    assert r.start_full is r.by_model["none"].start_full
    assert r.best_full.key() <= r.start_full.key()
    assert "b0_scale" not in r.by_model["inverse-dynamics"].best.params  # no b0 with inverse dynamics
    assert "b0_scale" in r.by_model["gravity"].best.params
    assert any(n.startswith("picked model = ") for n in r.notes)
    assert sum(n.startswith("model ") for n in r.notes) == 3
    assert r.tuned["controllers"]["LADRC"].get("model", "none") == r.model
    d = dict(r.tuned)
    d["sensors"] = {**d.get("sensors", {}), "encoder_counts": DEFAULT_ENCODER_COUNTS}
    res = run_setup(load_scenario_from_dict(d, undamped.parent), controllers=["LADRC"], engine="compiled")["LADRC"]
    assert compute_metrics(res).rms_error.sum() == pytest.approx(r.best_full.cost, rel=1e-9)


@pytest.mark.slow
def test_tune_command_model_option(undamped, tmp_path, capsys):
    out = tmp_path / "tuned.toml"
    assert main(["tune", str(undamped), "--controller", "LADRC", "--model", "inverse-dynamics", "--passes", "1",
                 "--duration", "0.2", "--out", str(out)]) == 0
    assert out.read_text().startswith("# ladrc tune: LADRC (LADRC, model = 'inverse-dynamics')")
    assert tomllib.loads(out.read_text())["controllers"]["LADRC"]["model"] == "inverse-dynamics"
    capsys.readouterr()
    assert main(["tune", str(undamped), "--controller", "PID", "--model", "gravity", "--out",
                 str(tmp_path / "x.toml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--model: 'PID' is a PID controller" in err


def test_tune_checks_its_output_before_the_search(undamped, tmp_path, capsys, monkeypatch):
    # an unwritable --out, or one that is the scenario itself, is refused before any candidate runs
    import importlib

    tune_module = importlib.import_module("ladrc.studies.tune")  # (ladrc.studies.tune is also a function)

    def no_search(*args, **kwargs):
        raise AssertionError("the search ran before the output was checked")

    monkeypatch.setattr(tune_module, "tune", no_search)
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for out, message in ((a_file / "t.toml", "is a file, not a folder"),
                         (undamped, "would overwrite an input file")):
        assert main(["tune", str(undamped), "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and message in err


def _same_evaluation(a: Evaluation, b: Evaluation) -> bool:
    """Equal to the bit: parameters, cost, violation, the arrays, the divergence and the growth."""
    arrays = ("max_torque", "torque_noise", "rms_error")
    return (a.params == b.params and a.cost == b.cost and a.violation == b.violation and a.diverged == b.diverged
            and (a.linear_growth == b.linear_growth or (math.isnan(a.linear_growth) and math.isnan(b.linear_growth)))
            and all(np.array_equal(getattr(a, k), getattr(b, k)) for k in arrays))


@pytest.mark.parametrize("scenario,controller,options,skips", [  # 2-3 s each: one in the quick run
    pytest.param("undamped", "LADRC", {}, True, marks=pytest.mark.slow),
    pytest.param("undamped", "PID", {}, True, marks=pytest.mark.slow),
    ("undamped", "PID", {"workers": 1}, True),
    pytest.param("undamped", "LADRC", {"model": "gravity"}, True, marks=pytest.mark.slow),
    pytest.param("undamped", "LADRC", {"max_wo_h": 0.05}, False,  # on this arm no candidate is then linearly stable
                 marks=pytest.mark.slow),
    pytest.param("paper-disturbance", "LADRC", {}, True, marks=pytest.mark.slow),  # a tabulated (sine) disturbance
    pytest.param("paper-experiment", "LADRC", {}, True, marks=pytest.mark.slow)])  # flexible, noise, delay
def test_the_lazy_evaluation_finds_what_the_exhaustive_one_finds(undamped, scenario, controller, options, skips,
                                                                 monkeypatch):
    # The default search analyses a candidate's coupled loop only when it can decide a comparison, and
    # its runs share their tables; it must make every decision of the straightforward evaluation (every
    # candidate analysed as it is run, every run prepared on its own): the same gains, notes, costs and
    # runs, to the bit.
    import importlib

    tune_module = importlib.import_module("ladrc.studies.tune")
    analysed = []
    growth = tune_module.linear_growth
    monkeypatch.setattr(tune_module, "linear_growth", lambda *a: analysed.append(1) or growth(*a))
    setup = build(load_scenario(undamped if scenario == "undamped" else scenario))
    fast = tune(setup, controller, passes=1, duration=0.2, **options)
    lazy_analyses = len(analysed)
    slow = tune(setup, controller, passes=1, duration=0.2, exhaustive=True, **options)
    assert fast.notes == slow.notes and fast.tuned == slow.tuned and fast.evaluations == slow.evaluations
    for part in ("start", "best", "start_full", "best_full"):
        assert _same_evaluation(getattr(fast, part), getattr(slow, part)), part
    exhaustive_analyses = len(analysed) - lazy_analyses   # fewer where some candidate is linearly stable
    assert lazy_analyses < exhaustive_analyses if skips else lazy_analyses <= exhaustive_analyses
