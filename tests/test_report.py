"""Figures and the paper report: structure of the figures, and a report that says what the metrics say.

Most tests use short synthetic results built with numpy, whose errors are chosen so that the
outcome of each comparison is known; one fixture runs the three paper scenarios for 0.3 s to
check that real results go through the same code.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

import ladrc.report.paper as paper_module
import ladrc.report.plots as plots_module
from ladrc.analysis.metrics import METRIC_NAMES, compute_metrics, settling_time
from ladrc.report import (PAPER_TABLE2, PaperRun, paper_figure_names, paper_figures, paper_report_markdown,
                          plot_disturbance_estimate, plot_joint_comparison, plot_overview, plot_step_response,
                          plot_tracking, save_figures)
from ladrc.report.plots import plot_torque, plot_tracking_panels
from ladrc.report.paper import STEADY_STATE_TOLERANCE, fmt
from ladrc.scenario import build, builtin_text, load_scenario, load_scenario_text, run_setup
from ladrc.simulation import SimulationResult
from ladrc.simulation.result import time_text

N_JOINTS = 6


# --------------------------------------------------------------------------- synthetic results


def sine_result(name: str, kind: str, error_amp, duration: float = 2.0, diverged: str | None = None
                ) -> SimulationResult:
    """A sine-tracking result with ``e_j = error_amp_j · sin(2πt)`` (rms_error ≈ amp/√2)."""
    t = np.linspace(0.0, duration, 201)
    joint = np.arange(N_JOINTS)  # every joint's reference differs, so a wrong column shows
    q_ref = (1.0 + 0.1 * joint) * np.sin(np.pi * t[:, None] + 0.3 * joint)
    q = q_ref - np.sin(2 * np.pi * t)[:, None] * np.asarray(error_amp, float)
    tau = np.cos(t)[:, None] * np.arange(1, N_JOINTS + 1)
    z = f = b0 = None
    if kind == "ladrc":
        z = np.stack([q, np.gradient(q, t, axis=0), 0.1 * tau], axis=1)
        f, b0 = 0.1 * tau, np.full(N_JOINTS, 0.2)
    return SimulationResult(name, kind, t, q_ref, q, np.gradient(q, t, axis=0), tau, z, f, b0, "sine", diverged)


def step_result(name: str, kind: str, target, time_constant, final_error=0.0, duration: float = 10.0
                ) -> SimulationResult:
    """A first-order step response from rest: ``q = target·(1 − exp(−t/τ)) − final_error``."""
    t = np.linspace(0.0, duration, 1001)
    target = np.asarray(target, float)
    q_ref = np.ones((t.size, 1)) * target
    q = target * (1 - np.exp(-t[:, None] / np.asarray(time_constant, float))) - np.asarray(final_error, float)
    q[0] = 0.0
    tau = np.ones_like(q)
    z = f = b0 = None
    if kind == "ladrc":
        f = np.sin(t)[:, None] * np.ones(N_JOINTS)
        z = np.stack([q, np.gradient(q, t, axis=0), f + 0.01], axis=1)
        b0 = np.full(N_JOINTS, 0.2)
    return SimulationResult(name, kind, t, q_ref, q, np.gradient(q, t, axis=0), tau, z, f, b0, "step")


@pytest.fixture(scope="module")
def setups():
    """Built (not simulated) paper scenarios: the robot and controller specs, no run."""
    return {name: build(load_scenario(name)) for name in ("paper-tracking", "paper-disturbance",
                                                          "paper-experiment")}


def tracking_run(setup, ladrc_amp, pid_amp, ff_amp=0.01, pid_diverged=None) -> PaperRun:
    results = {"LADRC": sine_result("LADRC", "ladrc", np.broadcast_to(ladrc_amp, N_JOINTS)),
               "LADRC-FF": sine_result("LADRC-FF", "ladrc", np.broadcast_to(ff_amp, N_JOINTS)),
               "PID": sine_result("PID", "pid", np.broadcast_to(pid_amp, N_JOINTS), diverged=pid_diverged)}
    return PaperRun.from_setup(setup, results)


@pytest.fixture(scope="module")
def synthetic_runs(setups):
    target = [1.6, 0.9, -1.5, 1.0, 0.6, -1.2]
    return {
        "paper-tracking": tracking_run(setups["paper-tracking"], 0.1, [0.2, 0.05, 0.2, 0.2, 0.01, 0.2]),
        "paper-disturbance": PaperRun.from_setup(setups["paper-disturbance"], {
            "LADRC": step_result("LADRC", "ladrc", [1.2, 1.8, 0.9, 1.0, 1.5, 1.2], 0.5, 1e-5)}),
        "paper-experiment": PaperRun.from_setup(setups["paper-experiment"], {
            "LADRC": step_result("LADRC", "ladrc", target, [0.3, 0.5, 0.7, 0.9, 1.1, 1.3])}),
    }


def expected_names(groups: dict[str, int], include_overview=()) -> set[str]:
    out = set()
    for label, first in groups.items():
        out |= {f"fig{first + j - 1:02d}_{label}_joint{j}.png" for j in range(1, 7)}
    return out | {f"overview_{s}.png" for s in include_overview}


# --------------------------------------------------------------------------- markdown helpers


def section(md: str, *headings: str) -> str:
    """The text after each heading in turn (each searched after the previous one)."""
    pos = 0
    for h in headings:
        m = re.compile(rf"^{re.escape(h)}$", re.M).search(md, pos)
        assert m is not None, f"heading {h!r} not found"
        pos = m.end()
    return md[pos:]


def first_table(text: str) -> dict[str, list[str]]:
    """The first markdown table of ``text`` as ``{first cell: other cells}``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    rows = {}
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0]] = cells[1:]
    return rows


def parse(cell: str) -> float:
    return float("nan") if cell == "—" else float(cell)


def assert_cell(cell: str, value: float) -> None:
    if not np.isfinite(value):
        assert cell == "—"
    else:
        assert parse(cell) == pytest.approx(value, rel=1e-3, abs=1e-12)


# --------------------------------------------------------------------------- plots


def test_library_never_uses_pyplot():
    for module in (plots_module, paper_module):
        source = Path(module.__file__).read_text()
        assert not re.search(r"^\s*(import|from)\s.*pyplot", source, re.M)


def test_plot_tracking_one_axes_per_joint_with_reference_and_q():
    r = sine_result("LADRC", "ladrc", 0.1)
    fig = plot_tracking(r)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == N_JOINTS
    assert all(len(ax.lines) == 2 for ax in fig.axes)
    fig = plot_tracking(r, joints=[2, 5])
    assert len(fig.axes) == 2
    ref, q = fig.axes[1].lines
    np.testing.assert_array_equal(q.get_ydata(), r.q[:, 4])  # joint 5 is column 4
    np.testing.assert_array_equal(ref.get_ydata(), r.q_ref[:, 4])
    assert ref.get_linestyle() == "--"
    assert "rad" in fig.axes[0].get_ylabel() and "(s)" in fig.axes[-1].get_xlabel()


def test_plot_tracking_draws_into_given_axes():
    r = sine_result("PID", "pid", 0.1)
    fig = Figure()
    ax = fig.subplots()
    assert plot_tracking(r, joints=[3], axes=ax) is fig
    np.testing.assert_array_equal(ax.lines[1].get_ydata(), r.q[:, 2])


def test_plot_tracking_rejects_wrong_axes_count_and_joints():
    r = sine_result("PID", "pid", 0.1)
    ax = Figure().subplots()
    with pytest.raises(ValueError, match="expected 2 axes"):
        plot_tracking(r, joints=[1, 2], axes=ax)
    for bad in (0, 7):
        with pytest.raises(ValueError, match="joint"):
            plot_tracking(r, joints=[bad])


@pytest.mark.parametrize("bad", [0, 7, 1.0])
def test_single_joint_plots_reject_joints_outside_1_to_n(bad):
    r = step_result("LADRC", "ladrc", np.ones(N_JOINTS), 0.5)
    for draw in (plot_step_response, plot_disturbance_estimate):
        with pytest.raises(ValueError, match="joint"):
            draw(r, bad)
    with pytest.raises(ValueError, match="joint"):
        plot_joint_comparison({"LADRC": r}, bad)


def test_plot_joint_comparison_angles_and_errors():
    results = {"LADRC": sine_result("LADRC", "ladrc", 0.1), "LADRC-FF": sine_result("LADRC-FF", "ladrc", 0.02),
               "PID": sine_result("PID", "pid", 0.3)}
    fig = plot_joint_comparison(results, 4, title="Fig. 6")
    top, bottom = fig.axes
    assert len(top.lines) == 1 + len(results) and len(bottom.lines) == len(results)
    assert top.get_title() == "Fig. 6"
    assert [line.get_label() for line in top.get_legend().get_lines()] == list(results) + ["reference $q_{ref}$"]
    assert top.lines[-1].get_zorder() > max(line.get_zorder() for line in top.lines[:-1])  # the reference on top
    # |e| on a log scale, so that errors a hundred times apart are all readable
    assert bottom.get_yscale() == "log"
    np.testing.assert_allclose(bottom.lines[2].get_ydata(), np.abs(results["PID"].q_ref[:, 3] - results["PID"].q[:, 3]))
    lo, hi = bottom.get_ylim()
    for line in bottom.lines:  # each controller's error lies inside the axis, none squashed at the bottom
        assert lo < np.median(line.get_ydata()) < hi
    # the legend is outside the axes (anchored right of it)
    assert top.get_legend().get_bbox_to_anchor().x0 >= top.get_window_extent().x1 - 1
    fig2 = Figure()
    ax = fig2.subplots()
    assert plot_joint_comparison(results, 1, ax=ax) is fig2
    assert len(fig2.axes) == 1 and len(ax.lines) == 4


def test_plot_tracking_panels_one_column_per_controller_with_its_own_error_scale():
    results = {"LADRC": sine_result("LADRC", "ladrc", 0.1), "LADRC-FF": sine_result("LADRC-FF", "ladrc", 0.001),
               "PID": sine_result("PID", "pid", 2.0)}
    fig = plot_tracking_panels(results, 2, title="Fig. 4")
    overview, *panels = fig.axes
    assert len(panels) == 2 * len(results) and len(overview.lines) == 1 + len(results)
    angles, errors = panels[0::2], panels[1::2]
    for (name, r), angle, error in zip(results.items(), angles, errors):
        assert angle.get_title().endswith(name)
        np.testing.assert_allclose(error.lines[0].get_ydata(), r.q_ref[:, 1] - r.q[:, 1])
        lo, hi = error.get_ylim()
        amp = np.max(np.abs(r.q_ref[:, 1] - r.q[:, 1]))
        assert hi - lo < 4 * amp  # a scale of its own: LADRC-FF's 1e-3 error is not drawn on PID's ±2 rad axis
    assert fig.get_suptitle() == "Fig. 4"


def test_step_zoom_time_frames_the_response():
    fast = step_result("LADRC", "ladrc", np.ones(N_JOINTS), 0.05)  # settles in ≈ 0.2 s of a 10 s run
    t_zoom = plots_module.step_zoom_time([fast], 1)
    ts = settling_time(fast.t, fast.q[:, 0], fast.q_ref[:, 0])
    assert t_zoom == pytest.approx(1.6 * ts)
    slow = step_result("LADRC", "ladrc", np.ones(N_JOINTS), 50.0)  # never settles: no zoom
    assert plots_module.step_zoom_time([fast, slow], 1) is None
    ax = plot_step_response(fast, 1, t_max=t_zoom).axes[0]
    assert ax.get_xlim()[1] == pytest.approx(t_zoom)


def test_plot_disturbance_estimate_draws_tau_d_and_zooms_after_the_transient():
    r = step_result("LADRC", "ladrc", np.ones(N_JOINTS), 0.5)
    r.f[:20] += 1e3  # a start-up transient
    tau_d = 0.2 * np.sin(0.5 * r.t)
    fig = plot_disturbance_estimate(r, 2, tau_d=tau_d, t_from=4.0)
    ax, twin = fig.axes
    np.testing.assert_array_equal(twin.lines[0].get_ydata(), tau_d)
    assert "N·m" in twin.get_ylabel()
    assert ax.get_xlim() == pytest.approx((4.0, r.t[-1]))
    late = r.t >= 4.0
    lo, hi = ax.get_ylim()
    assert lo <= r.f[late, 1].min() and hi >= r.f[late, 1].max() and hi - lo < 3.0  # fitted to the window


def test_plot_torque_draws_applied_commanded_and_limits():
    r = step_result("LADRC", "ladrc", np.ones(N_JOINTS), 0.5)
    r = SimulationResult(r.controller, r.kind, r.t, r.q_ref, r.q, r.v, np.clip(5 * r.tau, -3, 3), r.z, r.f, r.b0,
                         "step", tau_cmd=5 * r.tau)
    limit = np.full(N_JOINTS, 3.0)
    (ax,) = plot_torque({"LADRC": r}, 4, torque_limit=limit).axes
    applied, commanded, upper, lower = ax.lines
    np.testing.assert_array_equal(applied.get_ydata(), r.tau[:, 3])
    np.testing.assert_array_equal(commanded.get_ydata(), r.tau_cmd[:, 3])
    assert commanded.get_linestyle() == ":"
    assert (upper.get_ydata()[0], lower.get_ydata()[0]) == (3.0, -3.0)


def test_plot_step_response_band_and_settling_time():
    r = step_result("LADRC", "ladrc", [1.6, 0.9, -1.5, 1.0, 0.6, -1.2], 0.5)
    fig = plot_step_response(r, 3)
    (ax,) = fig.axes
    assert len(ax.lines) == 3 and len(ax.patches) == 1
    ts = settling_time(r.t, r.q[:, 2], r.q_ref[:, 2])
    assert np.isfinite(ts)
    assert ax.lines[2].get_xdata()[0] == pytest.approx(ts)
    band = ax.patches[0].get_path().get_extents().transformed(ax.patches[0].get_transform())
    # the band is target ± 2 % of the step, in data coordinates
    y0, y1 = sorted(ax.transData.inverted().transform([[0, band.y0], [0, band.y1]])[:, 1])
    assert (y0, y1) == pytest.approx((-1.5 - 0.03, -1.5 + 0.03), abs=1e-6)
    # a response that never settles has no settling line and says so
    slow = step_result("LADRC", "ladrc", np.ones(N_JOINTS), 50.0)
    ax = plot_step_response(slow, 1).axes[0]
    assert len(ax.lines) == 2
    assert any("not settled" in t.get_text() for t in ax.texts)


def test_plot_disturbance_estimate_draws_f_and_z3_and_rejects_pid():
    r = step_result("LADRC", "ladrc", np.ones(N_JOINTS), 0.5)
    (ax,) = plot_disturbance_estimate(r, 2).axes
    f_line, z3_line = ax.lines
    np.testing.assert_array_equal(f_line.get_ydata(), r.f[:, 1])
    np.testing.assert_array_equal(z3_line.get_ydata(), r.z[:, 2, 1])
    assert "rad/s²" in ax.get_ylabel()
    with pytest.raises(ValueError, match="LESO"):
        plot_disturbance_estimate(sine_result("PID", "pid", 0.1), 1)


def test_diverged_result_is_marked_in_red():
    r = sine_result("PID", "pid", 0.1, diverged="joint 2 left |v| <= 100 rad/s at t = 2.0 s").truncated(150)
    for fig in (plot_tracking(r, joints=[1]), plot_step_response(r, 1), plot_joint_comparison({"PID": r}, 1)):
        notes = [t for ax in fig.axes for t in ax.texts if "diverged at t = " in t.get_text()]
        assert notes and notes[0].get_color() == plots_module.DIVERGED_COLOR
        assert f"t = {time_text(r.t[-1])} s" in notes[0].get_text()  # no diverged_time: the last logged sample
    overview = plot_overview({"PID": r})  # the overview says it in its legend, and ends the curve in a ×
    assert not any(ax.texts for ax in overview.axes)
    assert any(f"PID diverged at t = {time_text(r.t[-1])} s" in t.get_text() for t in overview.legends[0].get_texts())
    complete = sine_result("PID", "pid", 0.1)
    assert not any("diverged" in t.get_text() for ax in plot_tracking(complete).axes for t in ax.texts)


def test_plot_overview_one_axes_per_joint():
    results = {"LADRC": sine_result("LADRC", "ladrc", 0.1), "PID": sine_result("PID", "pid", 0.3)}
    fig = plot_overview(results)
    assert len(fig.axes) == N_JOINTS
    assert all(len(ax.lines) == 3 for ax in fig.axes)


# --------------------------------------------------------------------------- paper figures


@pytest.mark.slow
def test_paper_figures_key_set(synthetic_runs):
    figs = paper_figures(synthetic_runs)
    assert set(figs) == expected_names({"tracking": 3, "disturbance": 9, "leso_estimate": 15, "experiment": 22},
                                       synthetic_runs)
    assert list(figs) == paper_figure_names(synthetic_runs)
    assert all(isinstance(f, Figure) for f in figs.values())
    assert len(figs["fig05_tracking_joint3.png"].axes) == 1 + 2 * 3  # overview, then q and e per controller
    assert len(figs["fig05_tracking_joint3.png"].axes[0].lines) == 1 + 3


def test_paper_figures_skip_missing_scenarios(synthetic_runs):
    only = {"paper-experiment": synthetic_runs["paper-experiment"]}
    assert set(paper_figures(only)) == expected_names({"experiment": 22}, only)
    assert paper_figures({}) == {}


def test_paper_figures_skip_leso_group_without_ladrc(setups):
    run = PaperRun.from_setup(setups["paper-disturbance"],
                              {"PID": step_result("PID", "pid", np.ones(N_JOINTS), 0.5)})
    names = set(paper_figures({"paper-disturbance": run}))
    assert names == expected_names({"disturbance": 9}, ["paper-disturbance"])


def test_paper_figures_side_by_side_panels_for_several_controllers(setups):
    results = {c: step_result(c, "ladrc", np.ones(N_JOINTS), tc) for c, tc in (("A", 0.3), ("B", 0.6))}
    figs = paper_figures({"paper-experiment": PaperRun.from_setup(setups["paper-experiment"], results)})
    axes = figs["fig23_experiment_joint2.png"].axes  # a row per controller: the whole run, then the zoom
    assert [ax.get_title().split(":")[0] for ax in axes] == ["(a) A", "(a) A", "(b) B", "(b) B"]
    assert axes[1].get_xlim()[1] < axes[0].get_xlim()[1]


def test_save_figures_writes_png(tmp_path):
    fig = plot_tracking(sine_result("PID", "pid", 0.1), joints=[1])
    paths = save_figures({"a.png": fig}, tmp_path / "out", dpi=40)
    assert paths == [tmp_path / "out" / "a.png"]
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------- paper report


def test_fmt():
    assert fmt(None) == "—" and fmt(float("nan")) == "—" and fmt(0.0) == "0"
    for x in (0.0359184, 1.23456e-6, 78844.8, 3.0e5, -1.5):
        assert float(fmt(x)) == pytest.approx(x, rel=1e-3)


def test_report_metric_tables_match_metrics(synthetic_runs):
    md = paper_report_markdown(synthetic_runs, paper_figure_names(synthetic_runs))
    for scenario, run in synthetic_runs.items():
        for name, m in run.metrics.items():
            rows = first_table(section(md, f"## {scenario}", "### Metrics", f"#### {name}"))
            assert [r.split(" (")[0] for r in rows] == list(METRIC_NAMES)
            for metric, cells in zip(METRIC_NAMES, rows.values()):
                assert len(cells) == N_JOINTS
                for cell, value in zip(cells, getattr(m, metric)):
                    assert_cell(cell, value)


def test_report_table2_beside_ours(synthetic_runs):
    md = paper_report_markdown(synthetic_runs, [])
    rows = first_table(section(md, "## paper-experiment", "### Table 2 comparison", "#### LADRC"))
    m = synthetic_runs["paper-experiment"].metrics["LADRC"]
    assert list(rows) == [str(j) for j in range(1, 7)]
    for j, cells in enumerate(rows.values()):
        ours_st, paper_st, ours_ov, paper_ov, ours_se, paper_se = cells
        assert parse(paper_st) == PAPER_TABLE2["settling_time"][j]
        assert parse(paper_ov) == PAPER_TABLE2["overshoot_pct"][j]
        assert parse(paper_se) == PAPER_TABLE2["static_error"][j]
        assert_cell(ours_st, m.settling_time[j])
        assert_cell(ours_ov, m.overshoot_pct[j])
        assert_cell(ours_se, m.steady_state_error[j])
    table2 = section(md, "## paper-experiment", "### Table 2 comparison").split("### Metrics")[0]
    assert "What the settling times measure" in table2 and "What our model can and cannot speak to" in table2
    assert "settling time shorter than the paper's" not in md  # the move we assumed is not a result to rank


def test_report_table2_shows_the_raw_step_variant(setups, synthetic_runs):
    raw_setup = paper_module.raw_step_setup(setups["paper-experiment"])
    assert raw_setup.scenario.reference.ramp_time == 0.0 and setups["paper-experiment"].scenario.reference.ramp_time > 0
    assert paper_module.raw_step_setup(raw_setup) is None
    target = [1.6, 0.9, -1.5, 1.0, 0.6, -1.2]
    raw = PaperRun.from_setup(raw_setup, {"LADRC": step_result("LADRC", "ladrc", target, 0.05, 1e-3)})
    md = paper_report_markdown(synthetic_runs, [], raw_step=raw)
    text = section(md, "## paper-experiment", "### Table 2 comparison", "#### LADRC")
    rows = first_table(text)
    m, mr = synthetic_runs["paper-experiment"].metrics["LADRC"], raw.metrics["LADRC"]
    for j, cells in enumerate(rows.values()):
        st, st_raw, st_paper, ov, ov_raw, ov_paper, se, se_raw, se_paper = cells
        assert_cell(st, m.settling_time[j])
        assert_cell(st_raw, mr.settling_time[j])
        assert_cell(se_raw, mr.steady_state_error[j])
        assert parse(st_paper) == PAPER_TABLE2["settling_time"][j]
    assert "ours: raw step" in text.splitlines()[2]
    ramp = setups["paper-experiment"].scenario.reference.ramp_time
    assert f"{fmt(ramp)} s minimum-jerk reference" in md


def pid_beats_joints(md: str) -> set[int]:
    return {int(j) for j in re.findall(r"^- Joint (\d+): PID beats LADRC \(the paper's law\)", md, re.M)}


def test_report_says_pid_beats_paper_law_exactly_where_metrics_do(setups):
    # PID clearly better on joints 2 and 5, slightly better on 6, slightly worse on 3
    run = tracking_run(setups["paper-tracking"], 0.1, [0.2, 0.05, 0.105, 0.2, 0.01, 0.095], ff_amp=0.002)
    wins = {j + 1 for j in range(N_JOINTS) if run.metrics["PID"].rms_error[j] < run.metrics["LADRC"].rms_error[j]}
    assert wins == {2, 5, 6}  # the synthetic errors were chosen so
    md = paper_report_markdown({"paper-tracking": run}, [])
    assert pid_beats_joints(md) == wins
    assert "no reference feed-forward" in md and "lags a moving reference" in md
    line = re.search(r"^- Joint 5: .*$", md, re.M).group(0)
    pid, lad, ff = (run.metrics[c].rms_error[4] for c in ("PID", "LADRC", "LADRC-FF"))
    numbers = [float(x) for x in re.findall(r"(\d[\d.e+-]*) rad", line)]
    assert numbers == pytest.approx([pid, lad, ff], rel=1e-3)
    assert "LADRC-FF reaches" in line and "below PID's" in line and "not below" not in line
    sums = section(md, "### Comparison")
    for c in ("LADRC", "LADRC-FF", "PID"):
        value = float(re.search(rf"\b{re.escape(c)} ([\d.e+-]+) rad", sums).group(1))
        assert value == pytest.approx(float(np.sum(run.metrics[c].rms_error)), rel=1e-3)


def test_report_says_pid_never_beats_when_it_does_not(setups):
    run = tracking_run(setups["paper-tracking"], 0.1, 0.3)
    md = paper_report_markdown({"paper-tracking": run}, [])
    assert pid_beats_joints(md) == set()
    assert "PID does not beat LADRC (the paper's law) on any joint" in md
    rows = first_table(section(md, "### Comparison"))
    assert all(cells[-1] == "LADRC-FF" for cells in rows.values())


def test_report_excludes_diverged_controller_from_comparison(setups):
    msg = "joint 3 left |v| <= 100 rad/s at t = 1.2 s"
    run = tracking_run(setups["paper-tracking"], 0.1, 0.001, pid_diverged=msg)  # tiny, partial errors
    md = paper_report_markdown({"paper-tracking": run}, [])
    assert msg in md and "PID diverged at t = " in md
    assert pid_beats_joints(md) == set()
    assert "not compared, PID diverged" in md
    assert all(cells[-1] != "PID" for cells in first_table(section(md, "### Comparison")).values())


@pytest.mark.parametrize("final_error", [2e-5, 5e-3])
def test_report_disturbance_steady_state_statement(setups, final_error):
    errors = final_error * np.array([0.1, 0.2, 1.0, 0.5, 0.3, 0.4])
    run = PaperRun.from_setup(setups["paper-disturbance"],
                              {"LADRC": step_result("LADRC", "ladrc", np.ones(N_JOINTS), 0.5, errors)})
    md = paper_report_markdown({"paper-disturbance": run}, [])
    sse = run.metrics["LADRC"].steady_state_error
    m = re.search(r"largest steady-state error over the joints is ([\d.e+-]+) rad \(joint (\d)\), (below|not below)",
                  md)
    assert float(m.group(1)) == pytest.approx(sse.max(), rel=1e-3)
    assert int(m.group(2)) == int(np.argmax(sse)) + 1 == 3
    assert m.group(3) == ("below" if sse.max() < STEADY_STATE_TOLERANCE else "not below")


def test_report_links_every_figure_under_its_scenario(synthetic_runs):
    names = paper_figure_names(synthetic_runs)
    md = paper_report_markdown(synthetic_runs, names + ["extra.png"])
    for name in names:
        assert f"]({name})" in md
    assert "fig15_leso_estimate_joint1.png" in section(md, "## paper-disturbance").split("## paper-experiment")[0]
    assert "[extra.png](extra.png)" in section(md, "## Other figures")
    assert "](fig03" not in paper_report_markdown(synthetic_runs, [])


# --------------------------------------------------------------------------- real (short) runs


@pytest.fixture(scope="module")
def short_real_runs():
    runs = {}
    for name in ("paper-tracking", "paper-disturbance", "paper-experiment"):
        text = builtin_text(name).replace("duration = 20.0", "duration = 0.3")
        setup = build(load_scenario_text(text, name, Path.cwd()))
        runs[name] = PaperRun.from_setup(setup, run_setup(setup))
    return runs


@pytest.mark.slow
def test_real_short_runs_go_through(short_real_runs):
    figs = paper_figures(short_real_runs)
    assert list(figs) == paper_figure_names(short_real_runs)
    assert set(figs) == expected_names({"tracking": 3, "disturbance": 9, "leso_estimate": 15, "experiment": 22},
                                       short_real_runs)
    md = paper_report_markdown(short_real_runs, list(figs))
    for name, run in short_real_runs.items():
        assert f"## {name}" in md and run.setup.scenario.description in md
        assert set(run.metrics) == set(run.setup.scenario.controllers)
        for c, m in run.metrics.items():
            assert m.rms_error == pytest.approx(compute_metrics(run.results[c]).rms_error)


# --------------------------------------------------------------------------- robustness figure and text


def synthetic_study():
    from ladrc.studies.robustness import RobustnessPoint, RobustnessStudy

    errs = {"payload_mass": ([0.0, 1.0, 5.0], {"LADRC": [1.0, 1.1, 1.3], "PID": [5.0, 5.2, 5.45]}),
            "stiffness": ([1e4, 3e4, 1e5, float("inf")], {"LADRC": [1.2, 1.1, 1.05, 1.0],
                                                          "PID": [float("nan"), 5.1, 5.0, 5.0]})}
    points = []
    for param, (values, by_c) in errs.items():
        for k, v in enumerate(values):
            sums = {c: by_c[c][k] for c in by_c}
            points.append(RobustnessPoint(param, v, sums, {c: (None if np.isfinite(e) else "PID: joint 1 left")
                                                           for c, e in sums.items()}))
    return RobustnessStudy("paper-tracking", 10.0, ("LADRC", "PID"), True, points)


def test_robustness_figure_has_no_made_up_rigid_tick():
    from ladrc.report.robustness import plot_robustness

    fig = plot_robustness(synthetic_study())
    payload, stiffness = fig.axes
    assert payload.get_yscale() == "log" and stiffness.get_xscale() == "log"
    labels = [t.get_text() for t in stiffness.get_xticklabels()]
    assert "rigid" not in labels
    assert all(np.isfinite(x) for line in stiffness.lines for x in np.asarray(line.get_xdata(), float)
               if line.get_linestyle() != ":")
    rigid = [line for line in stiffness.lines if line.get_linestyle() == ":"]  # the rigid plant: one line each
    assert sorted(line.get_ydata()[0] for line in rigid) == [1.0, 5.0]
    assert any("rigid" in t.get_text() for t in stiffness.texts)
    ylabels = [t.get_text() for t in payload.get_yticklabels() if t.get_text()]
    assert ylabels and all(re.fullmatch(r"[\d.]+", s) for s in ylabels)  # plain numbers, no 10^x clutter


def test_relative_sensitivity_paragraph():
    from ladrc.report.robustness import relative_sensitivity, robustness_markdown

    study = synthetic_study()
    assert relative_sensitivity(study, "payload_mass", "LADRC") == pytest.approx(1.3)
    assert relative_sensitivity(study, "payload_mass", "PID") == pytest.approx(1.09)
    assert relative_sensitivity(study, "stiffness", "PID") is None  # its first run diverged
    md = "\n".join(robustness_markdown(study))
    text = section(md, "### Relative sensitivity to the payload")
    assert "LADRC's summed rms_error grows ×1.30" in text and "PID's summed rms_error grows ×1.09" in text
    assert "LADRC is the more sensitive" in text
    assert f"still {fmt(5.0 / 1.3)} times below PID without payload" in text
    assert "`b0`" in text  # the b/b0 mismatch the payload causes, computed on the model


def test_tracking_extra_lines_stand_inside_the_tracking_section(synthetic_runs):
    # the tuned-PID baseline belongs to the tracking comparison, not after the last section
    extra = ["### A tuned PID beside the paper's PID gains", "", "MARKER-LINE"]
    md = paper_report_markdown(synthetic_runs, [], tracking_extra=extra)
    sections = md.split("\n## ")
    tracking = [s for s in sections if s.startswith("paper-tracking")]
    assert len(tracking) == 1 and "MARKER-LINE" in tracking[0]
    assert md.count("MARKER-LINE") == 1
