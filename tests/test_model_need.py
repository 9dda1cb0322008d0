"""Beyond the paper (issue 10): the bare Table-1 links, how much of the model LADRC needs, and a wrong model.

The study's variants change exactly one stated key of the resolved scenario; the full study (20 s runs,
slow) reproduces issue 10's numbers on paper-tracking-bare, and its report section and figure say them.
"""

from __future__ import annotations

import numpy as np
import pytest

from ladrc.scenario import build, load_scenario, parse_scenario
from ladrc.scenario.load import LoadedScenario
from ladrc.studies.model_need import MASS_SCALES, MODEL_AWARE, PAYLOAD, _variants, run_model_study


def test_each_variant_changes_one_stated_key():
    nominal = build(load_scenario("paper-tracking-bare")).resolved()
    variants = dict(_variants(nominal))
    assert list(variants) == ["nominal", "b0 scheduled", "payload 2 kg", "model_mass_scale 0.7",
                              "model_mass_scale 1.3"]
    assert variants["nominal"] == nominal
    sched = variants["b0 scheduled"]
    assert set(sched["controllers"]) == {"LADRC", "LADRC-G"} and sched["robot"] == nominal["robot"]
    for name, spec in sched["controllers"].items():
        assert spec == {**nominal["controllers"][name], "b0": "scheduled"}
    pay = variants["payload 2 kg"]
    assert pay["robot"] == {**nominal["robot"], "payload_mass": PAYLOAD}
    assert pay["controllers"] == {k: nominal["controllers"][k] for k in MODEL_AWARE}
    setup = build(LoadedScenario(parse_scenario(pay, "t"), load_scenario("paper-tracking-bare").base_dir, "t"))
    assert setup.robot.payload_mass == PAYLOAD
    assert all(setup.make_controller(k).nominal.payload_mass == 0.0 for k in MODEL_AWARE)  # unknown to it
    for scale in MASS_SCALES:
        d = variants[f"model_mass_scale {scale:g}"]
        assert d["robot"] == nominal["robot"]
        for k in MODEL_AWARE:
            assert d["controllers"][k] == {**nominal["controllers"][k], "model_mass_scale": scale}


@pytest.mark.slow
def test_the_bare_arm_study_and_its_report_section():
    from ladrc.report.model_need import FIGURE_NAME, model_need_markdown, plot_model_need
    from ladrc.report.paper import paper_report_markdown

    study = run_model_study()
    assert study.duration == 20.0
    none, grav = study.case("LADRC"), study.case("LADRC-G")
    assert none.diverged_time < 1.0 and none.diverged_joint == 6  # measured 0.783 s, joint 6
    assert grav.diverged_time < 2.0  # measured 1.19 s, joint 6
    assert study.case("LADRC", "b0 scheduled").diverged_time is not None  # postponed only (7.67 s)
    ident, ff = study.case("LADRC-ID"), study.case("LADRC-ID-FF")
    assert ident.diverged_time is None and ident.total <= 0.45  # measured 0.406 rad
    assert ff.diverged_time is None and ff.total <= 0.2  # measured 0.128 rad
    assert study.ratio("LADRC-ID", "payload 2 kg") <= 1.25  # measured 1.11
    for scale in MASS_SCALES:
        assert study.ratio("LADRC-ID", f"model_mass_scale {scale:g}") <= 1.25  # measured 1.01, 1.00
    assert all(c.diverged_time is None for c in study.cases if c.controller in MODEL_AWARE)
    text = "\n".join(model_need_markdown(study))
    assert "## Beyond the paper: the bare Table-1 links" in text
    assert f"LADRC diverges at t = {none.diverged_time:.3g} s on joint 6" in text
    assert f"LADRC-ID Σ rms_error {ident.total:.3g} rad" in text
    paid = study.case("LADRC-ID", "payload 2 kg").total
    assert f"| payload 2 kg at the tool, unknown to the controller | {paid:.3g} |" in text
    assert "only postpones the divergence" in text and f"![{FIGURE_NAME}]({FIGURE_NAME})" in text
    fig = plot_model_need(study)
    assert len(fig.axes) == 2
    md = paper_report_markdown({}, [FIGURE_NAME], model_study=study)
    assert "Beyond the paper" in md and "## Other figures" not in md  # the figure is the section's
