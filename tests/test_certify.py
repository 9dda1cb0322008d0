"""``[uncertainty]`` and ``ladrc certify``: the set's keys and members, the refinement along the reference,
the certificate's criteria, the JSON contract, the exit codes, the worst member confirmed by ``ladrc run``
(the same numbers), the exported C's flag, the report section.

The command-line cases run a two-joint arm (tests/data/prismatic.urdf) for 0.2 s on the Pinocchio engine
(no kernel to compile), with the C check where a compiler exists.
"""

from __future__ import annotations

import json
import math
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ladrc.analysis.along import PoseLimitError, refine
from ladrc.cli.main import main
from ladrc.errors import ScenarioError
from ladrc.scenario import build, builtin_text, load_scenario, parse_scenario
from ladrc.studies.uncertainty import member_setup, members, nominal_arm, scaled_urdf_text

DATA = Path(__file__).parent / "data"
CC = shutil.which("gcc") or shutil.which("cc")

TWO = """
name = "two"
duration = 0.2
sample_time = 0.001
[robot]
urdf = "{urdf}"
viscous_friction = [0.1, 0.5]
[robot.joints]
torque_limit = "urdf"
[simulation]
substeps = 1
[initial]
q = [0.0, 0.15]
[reference]
kind = "sine"
offset = [0.0, 0.15]
amplitude = [0.02, 0.01]
omega = 2.0
[controllers.LADRC]
type = "ladrc"
wc = 30
feedforward = true
[controllers.PID-HOT]
type = "pid"
kp = 1e5
kd = 1e3
[uncertainty]
payload_mass = [0.0, 0.5]
mass_scale = [0.77, 1.3]
delay_samples = [1, 1]
encoder_bits = 16
"""

CONTRACT = {"stable": bool, "worst_max_real_s": float, "nominal_rms_sum": float, "worst_rms_sum": float,
            "worst_torque_ratio": float, "saturated_share": float, "worst_speed_ratio": float, "c_exact": bool}


def _paper(uncertainty: dict) -> dict:
    d = tomllib.loads(builtin_text("paper-tracking"))
    d["uncertainty"] = uncertainty
    return d


@pytest.mark.parametrize("table,key,words", [
    ({"payload": [0, 1]}, "uncertainty.payload", "unknown key"),
    ({"mass_scale": [1.3, 0.77]}, "uncertainty.mass_scale", "must not exceed"),
    ({"mass_scale": [0.0, 1.0]}, "uncertainty.mass_scale", "must lie in"),
    ({"payload_mass": [-1.0, 1.0]}, "uncertainty.payload_mass", "must lie in"),
    ({"payload_mass": [0.0, math.inf]}, "uncertainty.payload_mass", "finite"),
    ({"delay_samples": [0, 1.5]}, "uncertainty.delay_samples", "integers"),
    ({"delay_samples": [0, 5000]}, "uncertainty.delay_samples", "must lie in"),
    ({"friction_scale": 2.0}, "uncertainty.friction_scale", "[lo, hi]"),
    ({"encoder_bits": 0}, "uncertainty.encoder_bits", "greater than"),
    ({"encoder_bits": [16, 18]}, "uncertainty.encoder_bits", ""),
])
def test_bad_uncertainty_keys_name_the_key(table, key, words):
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(_paper(table), "s.toml")
    msg = str(exc.value)
    assert "\n" not in msg and key in msg and words in msg


def test_bad_uncertainty_key_exits_2_in_one_line(tmp_path, capsys):
    text = builtin_text("paper-tracking") + "\n[uncertainty]\nmass_scale = [2.0, 1.0]\n"
    (tmp_path / "s.toml").write_text(text)
    assert main(["certify", str(tmp_path / "s.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "uncertainty.mass_scale" in err


def test_members_are_nominal_corners_then_a_seeded_interior():
    setup = build(parse_and_load(_paper({"payload_mass": [0.0, 1.0], "mass_scale": [0.77, 1.3],
                                         "delay_samples": [0, 2], "friction_scale": [1.0, 1.0],
                                         "encoder_bits": 16})))
    resolved = setup.resolved()
    ms = members(resolved, setup.scenario.uncertainty, interior=50, seed=3)
    assert ms[0].kind == "nominal" and ms[0].mass_scale == 1.0 and ms[0].encoder_counts is None
    corners = [m for m in ms if m.kind == "corner"]
    assert len(corners) == 8  # friction_scale [1, 1] is a point, not a dimension
    assert {(m.payload_mass, m.mass_scale, m.delay_samples) for m in corners} == {
        (p, s, d) for p in (0.0, 1.0) for s in (0.77, 1.3) for d in (0, 2)}
    inside = [m for m in ms if m.kind == "interior"]
    assert len(inside) == 50 and all(0 <= m.payload_mass <= 1 and 0.77 <= m.mass_scale <= 1.3 for m in inside)
    assert {m.delay_samples for m in inside} == {0, 1, 2}  # integers, every one drawn
    assert all(m.encoder_counts == 2 ** 16 and m.friction_scale == 1.0 for m in ms[1:])
    assert [m.index for m in ms] == list(range(len(ms)))
    again = members(resolved, setup.scenario.uncertainty, interior=50, seed=3)
    assert again == ms
    assert members(resolved, setup.scenario.uncertainty, interior=50, seed=4)[9:] != ms[9:]
    assert members(resolved, None) == ms[:1]


def parse_and_load(d: dict):
    from ladrc.scenario.load import LoadedScenario

    return LoadedScenario(parse_scenario(d, "s.toml"), Path("."), "s.toml")


def test_member_scales_the_plant_not_the_controllers_model():
    d = _paper({"mass_scale": [0.5, 2.0]})
    d["controllers"]["LADRC-ID"] = {"type": "ladrc", "wc": 10, "model": "inverse-dynamics", "model_mass_scale": 0.9}
    setup = build(parse_and_load(d))
    resolved = setup.resolved()
    heavy = [m for m in members(resolved, setup.scenario.uncertainty, interior=0) if m.mass_scale == 2.0][0]
    s = member_setup(resolved, heavy, nominal_arm(setup), setup.base_dir, "s")
    q = setup.q0
    np.testing.assert_allclose(s.plant.rigid_equivalent.urdf_model.inertias[3].mass,
                               2.0 * setup.plant.rigid_equivalent.urdf_model.inertias[3].mass, rtol=1e-15)
    from ladrc.robot.dynamics import mass_matrix

    m_nom = mass_matrix(setup.nominal_model("LADRC-ID"), q)
    np.testing.assert_allclose(mass_matrix(s.nominal_model("LADRC-ID"), q), m_nom, rtol=1e-13)
    assert not np.allclose(mass_matrix(s.robot, q), mass_matrix(setup.robot, q), rtol=0.1)  # the plant is heavier
    np.testing.assert_array_equal(s.b0["LADRC"], setup.b0["LADRC"])  # b0 stays the nominal design


def test_scaled_urdf_scales_masses_and_inertias_only():
    text = (DATA / "prismatic.urdf").read_text()
    out = scaled_urdf_text(text, 1.5)
    assert 'value="1.5"' in out and 'ixx="0.015"' in out and 'effort="20"' in out and 'xyz="0 0 0.1"' in out


def test_refinement_finds_a_narrow_unstable_stretch_between_coarse_poses():
    # The slowest mode crosses into the right half-plane for ~40 ms around t = 0.53 s, between the
    # coarse poses 0.5 and 0.6 (both stable there); the eigenvalue moves on the way, so the
    # refinement bisects down to 10 ms and finds it.
    def f(t: float) -> float:
        return -5.0 + 8.0 * math.exp(-((t - 0.53) / 0.03) ** 2)

    coarse = np.linspace(0.0, 1.0, 11)
    assert max(f(t) for t in coarse) < 0
    r = refine(f, 0.0, 1.0, coarse_step=0.1, min_step=0.01, threshold=1.0)
    assert r.value.max() > 0 and abs(r.t[r.worst] - 0.53) < 0.01
    positive = r.t[r.value > 0]
    assert positive.min() > 0.5 and positive.max() < 0.6
    near = r.t[(r.t >= 0.5) & (r.t <= 0.6)]
    assert np.diff(near).max() <= 0.0125 + 1e-12  # no stretch longer than ~10 ms unsampled there
    assert r.t.size < 40  # refined where it moves, not everywhere
    flat = refine(lambda t: -3.0, 0.0, 1.0)
    assert flat.t.size == 11


def test_refinement_refuses_too_many_poses():
    with pytest.raises(PoseLimitError, match="limit"):
        refine(lambda t: -1.0, 0.0, 1000.0, coarse_step=0.01, max_poses=1000)


def test_c_flag_and_failures_follow_the_check():
    from ladrc.export.verify import CCheck
    from ladrc.studies.certify import ControllerCertificate, Criteria, MemberRun, StabilityCheck
    from ladrc.studies.uncertainty import Member

    m = Member("nominal", 0, 0.0, 1.0, 0, 1.0, None)
    run = MemberRun(m, 1e-4, 0.5, 0.0, 0.5, 1, 1, 1)
    stab = [StabilityCheck(m, -3.0, 0.1, 1, 11, 0.0)]
    bad = CCheck(False, "bit for bit", 3e-9, 100, 10.0, 25.0, 2.5, "nominal (model name)")
    good = CCheck(True, "bit for bit", 0.0, 100, 10.0, 25.0, 2.5, "nominal (model name)")
    for check, holds in ((good, True), (bad, False)):
        c = ControllerCertificate("X", stab, [run], check, Criteria())
        c.judge()
        assert c.holds is holds and c.contract()["c_exact"] is holds
        assert all(isinstance(c.contract()[k], t) for k, t in CONTRACT.items())
    assert "exported C" in c.failures[0] and "3e-09" in c.failures[0]
    c = ControllerCertificate("X", stab, [run], bad, Criteria(c_exact=False))
    c.judge()
    assert c.holds


@pytest.mark.skipif(CC is None, reason="no C compiler")
def test_exported_c_is_exact_bit_for_bit(tmp_path):
    from ladrc.export.verify import verify_c

    (tmp_path / "two.toml").write_text(TWO.format(urdf=DATA / "prismatic.urdf"))
    setup = build(load_scenario(tmp_path / "two.toml"))
    c = verify_c(setup, "LADRC", passes=2)
    assert c.exact and c.criterion == "bit for bit" and c.max_error == 0.0 and c.samples == 201  # t = 0 .. 0.2 s
    assert c.ns_per_sample > 0


def test_report_section_reads_only_numbers_and_names(tmp_path):
    from ladrc.report.certificate import certificate_section

    assert certificate_section(tmp_path) == ""
    cert = {"scenario": "two", "holds": False, "criteria": {"nominal_rms_sum": 1e-3, "worst_rms_sum": 1e-2,
                                                            "saturated_share": 0.01, "speed_ratio": 1.0},
            "members": [{}] * 3,
            "controllers": {"<script>": {"holds": "<b>", "stable": True, "worst_max_real_s": "<i>x</i>",
                                         "nominal_rms_sum": 1e-4, "worst_rms_sum": 2e-3, "saturated_share": 0.0,
                                         "worst_speed_ratio": 0.4, "c_exact": True, "worst_torque_ratio": 0.3}}}
    (tmp_path / "certificate.json").write_text(json.dumps(cert))
    md = certificate_section(tmp_path)
    assert "does NOT hold" in md and "0.002" in md and "<" not in md


# --- the command line on a small arm (Pinocchio engine) -----------------------------------------------

@pytest.fixture(scope="module")
def certified(tmp_path_factory):
    """``ladrc certify`` of both controllers, with --out, --write-worst and --json."""
    d = tmp_path_factory.mktemp("certify")
    (d / "two.toml").write_text(TWO.format(urdf=DATA / "prismatic.urdf"))
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["certify", str(d / "two.toml"), "--engine", "pinocchio", "--samples", "1", "--json",
                   "--out", str(d / "out"), "--write-worst", str(d / "worst")] + ([] if CC else ["--no-c"]))
    return d, rc, buf.getvalue()


@pytest.mark.slow
def test_certify_json_contract_and_exit_1_when_a_controller_fails(certified):
    d, rc, out = certified
    assert rc == 1
    last = json.loads(out.strip().splitlines()[-1])
    assert set(last) == {"controllers"} and set(last["controllers"]) == {"LADRC", "PID-HOT"}
    for c in last["controllers"].values():
        assert set(c) == set(CONTRACT) and all(isinstance(c[k], t) for k, t in CONTRACT.items())
    good, hot = last["controllers"]["LADRC"], last["controllers"]["PID-HOT"]
    assert good["stable"] and good["nominal_rms_sum"] <= 1e-3 and good["worst_rms_sum"] <= 1e-2
    assert not hot["stable"] and hot["saturated_share"] > 0.5 and hot["worst_speed_ratio"] > 1
    fails = [line for line in out.split("fails:\n")[1].splitlines() if line.startswith("  ")]
    assert fails and all(line.strip().startswith("PID-HOT:") for line in fails)  # one line per failed criterion
    assert any("unstable" in x for x in fails) and any("torque is at its limit" in x for x in fails)
    assert (d / "out" / "certificate.json").is_file() and "Certificate" in (d / "out" / "certificate.md").read_text()


@pytest.mark.slow
def test_certify_exit_0_when_it_holds(certified, capsys):
    d, _, _ = certified
    assert main(["certify", str(d / "two.toml"), "--engine", "pinocchio", "--samples", "0", "--controller",
                 "LADRC", "--json"] + ([] if CC else ["--no-c"])) == 0
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert list(last["controllers"]) == ["LADRC"] and last["controllers"]["LADRC"]["stable"]


@pytest.mark.slow
def test_ladrc_run_of_the_worst_member_gives_the_certificates_numbers(certified):
    d, _, _ = certified
    cert = json.loads((d / "out" / "certificate.json").read_text())
    for name in ("LADRC", "PID-HOT"):
        worst = cert["controllers"][name]["worst"]["rms_sum"]
        assert worst["member"] == "corner" and worst["values"]["mass_scale"] in (0.77, 1.3)
        path = d / "worst" / f"worst_{name}.toml"
        assert main(["run", str(path), "--engine", "pinocchio", "--out", str(d / f"run-{name}"), "--no-plots"]) == 0
        m = json.loads((d / f"run-{name}" / "metrics.json").read_text())[name]
        assert float(np.sum(m["rms_error"])) == worst["value"] == cert["controllers"][name]["worst_rms_sum"]


@pytest.mark.slow
def test_run_report_includes_the_certificate(certified):
    d, _, _ = certified
    from ladrc.report.certificate import certificate_section

    md = certificate_section(d / "out")
    assert "| LADRC | yes |" in md and "| PID-HOT | NO |" in md


@pytest.mark.slow
def test_run_into_the_certificates_folder_shows_it_in_report_md_and_html(certified):
    d, _, _ = certified
    assert main(["run", str(d / "two.toml"), "--engine", "pinocchio", "--out", str(d / "out")]) == 0
    md = (d / "out" / "report.md").read_text()
    assert "Certificate: two does NOT hold" in md and "| PID-HOT | NO |" in md
    assert "Certificate: two does NOT hold" in (d / "out" / "report.html").read_text()


def test_the_documented_example_has_the_done_when_set():
    setup = build(load_scenario(DATA / "scenarios" / "panda_certify.toml"))
    u = setup.scenario.uncertainty
    assert (u.payload_mass, u.mass_scale, u.delay_samples, u.encoder_bits) == ([0.0, 1.0], [0.77, 1.3], [0, 1], 16)
    ms = members(setup.resolved(), u, interior=16)
    assert [m.kind for m in ms].count("corner") == 8 and len(ms) == 25


def test_member_substeps_resolve_once_per_plant_and_give_the_interior_the_largest():
    d = _paper({"payload_mass": [0.0, 1.0], "delay_samples": [0, 1]})
    d["simulation"] = {"substeps": "auto"}
    setup = build(parse_and_load(d))
    from ladrc.studies.uncertainty import member_substeps
    from ladrc.simulation.timing import Timing

    resolved = setup.resolved()
    mem = members(resolved, setup.scenario.uncertainty, interior=3, seed=0)
    arm = nominal_arm(setup)
    setups = [member_setup(resolved, m, arm, setup.base_dir, "t") for m in mem]
    got = [int(s.scenario.simulation.substeps) for s in member_substeps(mem, setups)]
    own = []
    for s in setups:  # each plant's own count, resolved afresh
        own.append(Timing.resolve(s.plant, s.q0, s.v0, s.scenario.duration, sample_time=s.scenario.sample_time).substeps)
    kinds = [m.kind for m in mem]
    assert [g for g, k in zip(got, kinds) if k != "interior"] == [o for o, k in zip(own, kinds) if k != "interior"]
    top = max(o for o, k in zip(own, kinds) if k != "interior")
    assert all(g == top for g, k in zip(got, kinds) if k == "interior")
