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
