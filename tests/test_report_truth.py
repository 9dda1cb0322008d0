"""Reports that hold up (issue 21, item 5): what the report, the figures and the CLI say agrees with the run.

Each test here failed on the output of the code before the fix it checks: one divergence time everywhere;
rounding noise shown as 0 with its resolution; no settling in the last 10 % of a run; the experiment
section's coupled analysis; the stiffness panel's labels on its log axis; no note over the overview's data.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from ladrc.report import PaperRun, paper_report_markdown, plot_overview
from ladrc.report.plots import divergence_note
from ladrc.scenario import build, load_scenario
from ladrc.simulation import SimulationResult

N = 6


def sine(name: str, kind: str, t: np.ndarray, amp: float = 1.0) -> SimulationResult:
    """A sine-tracking result over ``t`` whose curves sweep each panel's whole height many times."""
    q_ref = np.sin(np.pi * t)[:, None] * np.ones(N)
    q = q_ref + amp * (4.0 * ((37.0 * t) % 1.0) - 2.0)[:, None]  # a sawtooth: through every height of a panel
    tau = np.cos(t)[:, None] * np.ones(N)
    z = f = b0 = None
    if kind == "ladrc":
        z = np.stack([q, np.gradient(q, t, axis=0), 0.1 * tau], axis=1)
        f, b0 = 0.1 * tau, np.full(N, 0.2)
    return SimulationResult(name, kind, t, q_ref, q, np.gradient(q, t, axis=0), tau, z, f, b0, "sine")


def diverged_at(name: str, kind: str, k: int, h: float = 1e-3) -> SimulationResult:
    """A result that the simulator marked diverged at step ``k``: the state at ``(k + 1) h`` was out of
    bounds, so the log ends at ``k h`` (one sample earlier), as both engines do."""
    full = sine(name, kind, np.arange(2 * k) * h)
    return full.diverge(k + 1, name, (k + 1) * h, 6, 110.0, True, 100.0)


@pytest.fixture(scope="module")
def tracking_setup():
    return build(load_scenario("paper-tracking"))


# --------------------------------------------------------------------------- one divergence time


def test_one_divergence_time_in_the_message_figures_report_and_cli(tracking_setup):
    from ladrc.cli.main import _summary
    from ladrc.report.model_need import _outcome
    from ladrc.studies.model_need import ModelCase

    r = diverged_at("PID", "pid", 782)  # log ends at t = 0.782 s, diverged at 0.783 s
    assert r.t[-1] == pytest.approx(0.782) and r.diverged_time == pytest.approx(0.783)
    said = re.findall(r"t = ([0-9.]+) s", r.diverged)
    assert said == ["0.783"]
    shown = {"note": divergence_note(r)}
    fig = plot_overview({"PID": r, "LADRC": sine("LADRC", "ladrc", np.arange(1600) * 1e-3)})
    shown["overview legend"] = " ".join(t.get_text() for t in fig.legends[0].get_texts())
    run = PaperRun.from_setup(tracking_setup, {"PID": r})
    md = paper_report_markdown({"paper-tracking": run}, [])
    shown["report.md"] = "\n".join(line for line in md.splitlines() if "diverged at" in line)
    shown["cli"] = _summary({"PID": r}, {"PID": None})
    shown["model study"] = _outcome(ModelCase("PID", "nominal", np.zeros(N), r.diverged_time, r.diverged_joint, r))
    for where, text in shown.items():
        times = re.findall(r"t = ([0-9.]+) s", text)
        assert times and set(times) == {"0.783"}, (where, text)


# --------------------------------------------------------------------------- overview boxes


def test_no_divergence_note_covers_the_overviews_data():
    t = np.arange(1600) * 1e-3
    results = {"LADRC": diverged_at("LADRC", "ladrc", 782), "LADRC-G": diverged_at("LADRC-G", "ladrc", 1188),
               "PID": sine("PID", "pid", t)}
    fig = plot_overview(results)
    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        points = np.concatenate([ax.transData.transform(np.column_stack(line.get_data())) for line in ax.lines])
        for text in ax.texts:
            box = text.get_window_extent(renderer)
            if text.get_bbox_patch() is not None:
                box = text.get_bbox_patch().get_window_extent(renderer)
            inside = ((points[:, 0] >= box.x0) & (points[:, 0] <= box.x1)
                      & (points[:, 1] >= box.y0) & (points[:, 1] <= box.y1))
            assert not inside.any(), f"{ax.get_title()}: {text.get_text()!r} covers {inside.sum()} data points"
    legend = " ".join(t.get_text() for t in fig.legends[0].get_texts())
    assert "LADRC diverged at t = 0.783 s" in legend and "LADRC-G diverged at t = 1.189 s" in legend
    for ax in fig.axes:  # each diverged curve ends in a cross at its last logged sample
        ends = [(line.get_xdata()[0], line.get_ydata()[0]) for line in ax.lines if line.get_marker() == "x"]
        assert len(ends) == 2


# --------------------------------------------------------------------------- the stiffness panel


def test_rigid_labels_of_the_stiffness_panel_sit_on_their_lines_on_the_log_axis():
    from ladrc.report.html import robustness_figure
    from ladrc.studies.robustness import RobustnessPoint, RobustnessStudy

    points = [RobustnessPoint(p, v, {"LADRC": e1, "PID": e2}, {"LADRC": None, "PID": None})
              for p, v, e1, e2 in (("payload_mass", 0.0, 0.4, 5.0), ("payload_mass", 5.0, 0.5, 5.4),
                                   ("stiffness", 1e4, 0.45, 5.1), ("stiffness", 1e5, 0.41, 5.05),
                                   ("stiffness", float("inf"), 0.4, 5.0))]
    fig = robustness_figure(RobustnessStudy("paper-tracking", 10.0, ("LADRC", "PID"), True, points))
    lines = {round(s.y0, 9): s for s in fig.layout.shapes}
    labels = [a for a in fig.layout.annotations if "rigid" in (a.text or "")]
    assert len(labels) == 2
    for a in labels:
        axis = fig.layout["yaxis" + a.yref[1:]]
        assert axis.type == "log"
        value = 0.4 if a.text.startswith("LADRC") else 5.0
        assert value in lines  # the dotted line of the rigid plant, in data units (shapes take data units)
        # plotly places annotations on a log axis at log10 positions: the label at log10(value), next to its
        # line, not at 10**value (which stretched the axis to 1e5 and squashed the curves)
        assert a.y == pytest.approx(math.log10(value))


# --------------------------------------------------------------------------- numerical resolution


def test_rounding_noise_is_zero_with_its_resolution(tracking_setup):
    from ladrc.report.paper import RELATIVE_RESOLUTION, fmt_resolved
    from ladrc.robot.dynamics import gravity_scale, gravity_torque

    t = np.arange(2000) * 1e-3
    results = {c: sine(c, k, t, 0.01) for c, k in (("LADRC", "ladrc"), ("LADRC-FF", "ladrc"), ("PID", "pid"))}
    md = paper_report_markdown({"paper-tracking": PaperRun.from_setup(tracking_setup, results)}, [])
    line = next(s for s in md.splitlines() if s.startswith("PID and gravity"))
    g_text = re.search(r"\|G\| = \[([^\]]*)\] N·m", line).group(1).split(", ")
    q_bar = results["PID"].q_ref.mean(axis=0)
    g = np.abs(gravity_torque(tracking_setup.robot, q_bar))
    res = RELATIVE_RESOLUTION * gravity_scale(tracking_setup.robot, q_bar)
    assert 1e-11 < res < 1e-8  # the paper arm's gravity torques are of order 100 N·m
    noise = g < res
    assert noise[0]  # joint 1 turns about the vertical: |G_1| is rounding noise
    assert all(s.startswith("0 (< ") for s, z in zip(g_text, noise) if z)
    assert all(not s.startswith("0") and float(s) == pytest.approx(x, rel=1e-3) for s, x, z in zip(g_text, g, noise)
               if not z)
    assert not re.search(r"\de-1\d", re.sub(r"\(< [^)]*\)", "", line))  # no value of order 1e-10 or below
    assert fmt_resolved(3.3e-15, 1.7e-10) == "0 (< 1.7e-10)" and fmt_resolved(0.48, 1.7e-10) == "0.48"


def test_the_pid_explanation_table_writes_noise_as_zero(tracking_setup):
    from ladrc.report.pid_baseline import pid_explanation

    e = pid_explanation(tracking_setup, "PID", samples=21)
    assert e.gravity_max[0] < e.gravity_resolution  # the vertical joint
    assert e.gravity_max[1] > 1e3 * e.gravity_resolution
    np.testing.assert_allclose(e.static_resolution, e.gravity_resolution / e.kp)


# --------------------------------------------------------------------------- not settled late in the run


def test_a_step_that_enters_the_band_in_the_last_tenth_is_reported_not_settled():
    from ladrc.analysis import compute_metrics
    from ladrc.report.paper import metrics_table

    t = np.linspace(0.0, 20.0, 2001)
    tc = np.array([0.5, 19.42, 19.98, 1.0, 19.64, 2.0]) / np.log(50.0)  # enters the ±2 % band at these times
    q = 1.0 - np.exp(-t[:, None] / tc)
    r = SimulationResult("LADRC", "ladrc", t, np.ones_like(q), q, np.gradient(q, t, axis=0), np.ones_like(q),
                         reference_kind="step")
    m = compute_metrics(r)
    settled = np.isfinite(m.settling_time)
    assert list(settled) == [True, False, False, True, False, True]
    row = next(s for s in metrics_table(m) if s.startswith("| settling_time"))
    cells = [c.strip() for c in row.strip("|").split("|")][1:]
    assert [c == "not settled" for c in cells] == list(~settled)


# --------------------------------------------------------------------------- the experiment and the coupled analysis


def step(name: str, target, duration: float, final_error) -> SimulationResult:
    """A fast first-order step response from rest that ends ``final_error`` (rad, per joint) short of ``target``."""
    t = np.linspace(0.0, duration, 2001)
    target = np.asarray(target, float)
    q = target * (1 - np.exp(-t[:, None] / 0.3)) - np.asarray(final_error, float)
    q[0] = 0.0
    f = np.zeros_like(q)
    return SimulationResult(name, "ladrc", t, np.ones_like(q) * target, q, np.gradient(q, t, axis=0), np.ones_like(q),
                            np.stack([q, np.gradient(q, t, axis=0), f], axis=1), f, np.full(N, 0.2), "step")


@pytest.fixture(scope="module")
def experiment():
    setup = build(load_scenario("paper-experiment"))
    target = setup.scenario.reference.value
    sse = np.array([3.3, 2.0, 1.1, 3.3, 2.4, 1.2]) * 1e-6
    run = PaperRun.from_setup(setup, {"LADRC": step("LADRC", target, setup.scenario.duration, sse)})
    return setup, run, target, sse


def test_the_experiment_section_states_the_coupled_analysis_and_reconciles_the_static_error(experiment):
    from ladrc.analysis.coupled import coupled_stability, measurement_std
    from ladrc.report.paper import SETTLE_CHECK_TIME_CONSTANTS, fmt, settle_check_setup

    setup, run, target, sse = experiment
    poses = coupled_stability(setup, "LADRC")  # what `ladrc analyze paper-experiment` prints
    start, end = poses[0], poses[-1]
    assert not start.stable and end.stable  # the premise of the section
    tau = -1.0 / end.max_real_s
    duration = setup.scenario.duration
    assert tau > duration  # the slowest end-pose mode outlasts the run
    last_unstable = max(p.t for p in poses[1:] if not p.stable)

    check_setup = settle_check_setup(setup)
    assert check_setup is not None
    assert check_setup.scenario.duration == pytest.approx(duration + SETTLE_CHECK_TIME_CONSTANTS * tau)

    def section_of(check_sse):
        check = PaperRun.from_setup(check_setup, {"LADRC": step("LADRC", target, check_setup.scenario.duration,
                                                                 check_sse)})
        md = paper_report_markdown({"paper-experiment": run}, [], settle_check=check)
        assert "### What the coupled analysis finds" in md
        return md.split("### What the coupled analysis finds", 1)[1].split("\n### ", 1)[0]

    text = section_of(1.05 * sse)
    assert f"at the start pose the loop is unstable (slowest mode Re(s) = {start.max_real_s:+.3g} 1/s" in text
    assert f"unstable up to t = {fmt(last_unstable)} s" in text
    assert f"Re(s) = {end.max_real_s:+.3g} 1/s" in text
    assert f"a time constant of {fmt(tau)} s, longer than the {fmt(duration)} s run" in text
    assert "The run does not diverge" in text
    assert f"run for {fmt(check_setup.scenario.duration)} s" in text
    assert "does not decay with the slow mode" in text and "not settled" not in text
    sigma = measurement_std(setup.sensor.encoder_counts, setup.sensor.noise_std)
    assert sse.max() < sigma and f"σ_y = {fmt(sigma)} rad" in text  # below what the sensors resolve

    text = section_of(0.1 * sse)  # had the static error kept decaying, the report would say so
    assert "is not settled" in text and "does not decay" not in text


def test_no_coupled_section_without_a_slow_end_mode():
    from ladrc.report.paper import settle_check_setup

    assert settle_check_setup(build(load_scenario("paper-disturbance"))) is None


# --------------------------------------------------------------------------- ladrc paper: table size, progress


def test_paper_tables_hold_every_tenth_sample_unless_full_rate(tmp_path, tracking_setup):
    import csv
    import json

    from ladrc.cli.main import PAPER_TABLE_EVERY, build_parser
    from ladrc.cli.outputs import metrics_of, write_run

    assert build_parser().parse_args(["paper"]).full_rate is False
    assert build_parser().parse_args(["paper", "--full-rate"]).full_rate is True
    assert PAPER_TABLE_EVERY == 10
    t = np.arange(1001) * 1e-3
    results = {"PID": sine("PID", "pid", t)}
    metrics = metrics_of(results)
    for every, folder in ((1, tmp_path / "full"), (PAPER_TABLE_EVERY, tmp_path / "paper")):
        write_run(folder, tracking_setup, results, metrics, "csv", every)
    rows = {name: list(csv.reader((tmp_path / name / "PID.csv").open())) for name in ("full", "paper")}
    assert len(rows["full"]) == 1 + 1001 and len(rows["paper"]) == 1 + 101
    assert rows["paper"][0] == rows["full"][0]  # same columns
    assert rows["paper"][1:] == rows["full"][1::10]  # the rows at t = 0, 10 h, 20 h, ...
    assert float(rows["paper"][-1][0]) == pytest.approx(1.0)
    # metrics.json is computed from every sample either way
    assert json.loads((tmp_path / "paper" / "metrics.json").read_text()) == \
        json.loads((tmp_path / "full" / "metrics.json").read_text())


def test_paper_says_what_it_is_doing_stage_by_stage(capsys):
    from ladrc.cli.main import _Stages, _Steps

    stage = _Stages("paper", 2)
    stage("paper-tracking: simulating 3 controller(s), 20 s")
    steps = _Steps(2, "figures")  # a bar only on a terminal; here stderr is captured: no bar, no error
    steps("drawing a.png")
    steps("writing a.png")
    steps.close()
    stage("writing report.md and report.html")
    stage.close()
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "ladrc: paper [1/2] paper-tracking: simulating 3 controller(s), 20 s"
    assert re.fullmatch(r"ladrc: paper \[1/2\] done in \d+\.\d s", err[1])
    assert err[2] == "ladrc: paper [2/2] writing report.md and report.html"
    assert re.fullmatch(r"ladrc: paper \[2/2\] done in \d+\.\d s", err[3]) and len(err) == 4
