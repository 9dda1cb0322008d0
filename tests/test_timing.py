"""One resolved run owns the timing (issue 19, item 5): :class:`ladrc.simulation.timing.Timing`.

The record checks its fields (one line naming the scenario field and the value); a scenario's record
(``Setup.timing``) is what both engines run, what the analysis' sampled loop and the C header carry;
and nothing outside ``simulation/timing.py`` resolves substeps or reconciles sample times (a grep, as
``tests/test_declarations.py`` greps for type branches)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from ladrc import load_scenario
from ladrc.errors import InputError
from ladrc.scenario import build
from ladrc.scenario.load import parse_scenario, LoadedScenario
from ladrc.simulation import SensorSpec, as_plant
from ladrc.simulation.timing import Timing, run_timing

PACKAGE = Path(__file__).parents[1] / "src" / "ladrc"
H = 1e-3


def _one_line(exc: pytest.ExceptionInfo, field: str, value: str) -> None:
    text = str(exc.value)
    assert "\n" not in text and text.startswith(f"{field}:"), text
    assert value in text, text


# --------------------------------------------------------------------------- the record's validation


@pytest.mark.parametrize("kw, field, value", [
    (dict(sample_time=0.0), "sample_time", "0.0"),
    (dict(sample_time=float("nan")), "sample_time", "nan"),
    (dict(sample_time="fast"), "sample_time", "'fast'"),
    (dict(steps=-1), "duration", "-1"),
    (dict(steps=2.5), "duration", "2.5"),
    (dict(substeps=0), "simulation.substeps", "0"),
    (dict(substeps=True), "simulation.substeps", "True"),
    (dict(substeps="auto"), "simulation.substeps", "'auto'"),
    (dict(decimate=0), "decimate", "0"),
    (dict(decimate=1.5), "decimate", "1.5"),
    (dict(delay_samples=-2), "sensors.delay_samples", "-2"),
])
def test_a_bad_field_is_one_line_naming_it(kw, field, value):
    args = dict(sample_time=H, steps=10, substeps=1, decimate=1, delay_samples=0) | kw
    with pytest.raises(InputError) as e:
        Timing(**args)
    _one_line(e, field, value)


def test_the_record_holds_plain_numbers():
    t = Timing(np.float64(H), np.int64(10), np.int32(2), np.int64(3), np.int8(1))
    assert (type(t.sample_time), type(t.steps), type(t.substeps), type(t.decimate), type(t.delay_samples)) == \
        (float, int, int, int, int)
    assert t.samples == 11 and t.substep == H / 2 and t.logged_rows() == 4 and t.logged_rows(2) == 1
    np.testing.assert_array_equal(t.logged_times(), np.array([0, 3, 6, 9]) * H)
    np.testing.assert_array_equal(t.sample_times(), np.arange(11) * H)
    with pytest.raises(InputError) as e:
        t.with_decimate(0)
    _one_line(e, "decimate", "0")


@pytest.fixture(scope="module")
def arm():
    return as_plant(build(load_scenario("paper-tracking")).plant)


class _Clocked:
    def __init__(self, h):
        self.sample_time = h


def test_resolve_reconciles_the_controller_and_checks_the_run(arm):
    q0 = np.zeros(arm.n)
    t = Timing.resolve(arm, q0, q0, 0.0105, controller=_Clocked(H), substeps=2, decimate=3,
                       sensor=SensorSpec(delay_samples=4))
    assert t == Timing(H, 10, 2, 3, 4)  # round(0.0105 / h) samples
    with pytest.raises(InputError) as e:  # the controller owns the sample time
        Timing.resolve(arm, q0, q0, 1.0, controller=_Clocked(H), sample_time=2e-3)
    _one_line(e, "sample_time", "0.002")
    with pytest.raises(InputError) as e:
        Timing.resolve(arm, q0, q0, -1.0, sample_time=H)
    _one_line(e, "duration", "-1.0")
    with pytest.raises(InputError) as e:
        Timing.resolve(arm, q0, q0, 1.0, sample_time=H, substeps="many")
    _one_line(e, "simulation.substeps", "'many'")
    with pytest.raises(InputError) as e:
        Timing.resolve(arm, q0, q0, 1.0, sample_time=H, substeps="auto", decimate=0)  # before the pilot
    _one_line(e, "decimate", "0")
    # beside a record, an engine's other arguments must agree with it
    for kw, field in ((dict(sample_time=2e-3), "sample_time"), (dict(substeps=3), "simulation.substeps"),
                      (dict(decimate=2), "decimate"), (dict(sensor=SensorSpec(delay_samples=1)), "sensors.delay_samples")):
        with pytest.raises(InputError) as e:
            run_timing(t, arm, _Clocked(H), q0, q0, 0.0105, **kw)
        assert str(e.value).startswith(f"{field}:") and "\n" not in str(e.value)
    with pytest.raises(InputError) as e:
        run_timing(t, arm, _Clocked(H), q0, q0, 0.5)
    _one_line(e, "duration", "0.5")
    with pytest.raises(InputError) as e:
        run_timing(t, arm, _Clocked(2e-3), q0, q0, 0.0105)
    _one_line(e, "controller.sample_time", "0.002")
    # a value that is no number is the same one line, whichever check meets it first
    for call, field, value in ((lambda: Timing.resolve(arm, q0, q0, "long", sample_time=H), "duration", "'long'"),
                               (lambda: run_timing(t, arm, _Clocked(H), q0, q0, "long"), "duration", "'long'"),
                               (lambda: run_timing(t, arm, _Clocked(H), q0, q0, 0.0105, sample_time="fast"),
                                "sample_time", "'fast'"),
                               (lambda: Timing.resolve(arm, q0, q0, 1.0, controller=_Clocked(H), sample_time="fast"),
                                "sample_time", "'fast'")):
        with pytest.raises(InputError) as e:
            call()
        _one_line(e, field, value)
    assert run_timing(t, arm, _Clocked(H), q0, q0, 0.0105, sample_time=H, substeps=2, decimate=3,
                      sensor=SensorSpec(delay_samples=4)) is t


# --------------------------------------------------------------------------- one record, every reader

SCENARIO = """
name = "timed"
duration = 0.06
sample_time = 0.002
[robot]
model = "paper-arm"
[reference]
kind = "step"
value = 0.1
[sensors]
delay_samples = 2
encoder_counts = 65536
[simulation]
substeps = 3
[controllers.LADRC]
type = "ladrc"
wc = 20.0
b0 = "model"
"""


@pytest.fixture(scope="module")
def timed():
    import tomllib

    return build(LoadedScenario(parse_scenario(tomllib.loads(SCENARIO), "timed.toml"), Path("."), "timed.toml"))


def test_the_setup_resolves_its_timing_once(timed, monkeypatch):
    import ladrc.simulation.plant as plant_module

    t = timed.timing
    assert t == Timing(0.002, 30, 3, 1, 2) and timed.timing is t
    assert timed.make_controller("LADRC").sample_time == t.sample_time
    calls = []
    monkeypatch.setattr(plant_module, "auto_substeps", lambda *a, **k: calls.append(a) or 1)
    sc = timed.scenario
    auto = build(LoadedScenario(sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"substeps": "auto"})}), Path("."), "timed.toml"))
    assert not calls  # building does not resolve it
    assert auto.timing.substeps == 1 and auto.timing.substeps == 1 and len(calls) == 1


@pytest.mark.parametrize("engine", ["pinocchio", "compiled"])
def test_every_engine_runs_the_setups_record(timed, engine):
    from ladrc.scenario import run_setup

    t = timed.timing.with_decimate(4)
    r = run_setup(timed, engine=engine, decimate=4)["LADRC"]
    assert r.substeps == t.substeps == 3 and r.decimate == 4 and r.t.size == t.logged_rows() == 8
    np.testing.assert_array_equal(r.t, t.logged_times())
    # the delay is the record's: the controller sees the step's first movement 2 samples late
    from ladrc.engines import simulate

    c = timed.make_controller("LADRC")
    nodelay = simulate(timed.plant, c, timed.reference, timed.disturbance, timed.q0, timed.v0, 0.06,
                       engine=engine, sensor=SensorSpec(encoder_counts=65536), substeps=3, decimate=4,
                       reference_kind="step")
    assert not np.array_equal(nodelay.q, r.q)
    same = simulate(timed.plant, timed.make_controller("LADRC"), timed.reference, timed.disturbance, timed.q0,
                    timed.v0, 0.06, engine=engine, sensor=timed.sensor, timing=t, reference_kind="step")
    np.testing.assert_array_equal(same.q, r.q)


def test_the_analysis_and_the_c_header_read_the_same_record(timed):
    from ladrc.analysis.coupled import loop_at
    from ladrc.export import c_module_for

    t = timed.timing
    loop = loop_at(timed, timed.make_controller("LADRC"), timed.q0)
    assert loop.sample_time == t.sample_time and loop.delay == t.delay_samples == 2
    module = c_module_for(timed, "LADRC")
    header = module.files[module.header_name]
    m = re.search(r"#define LADRC_SAMPLE_TIME (\S+)", header)
    assert m and float(m.group(1)) == t.sample_time
    assert "sensor delay in the scenario: 2 samples" in header


def test_the_analysis_and_the_export_need_no_substeps(timed, monkeypatch):
    """They read ``Setup.sampling`` (h and the delay): the ``"auto"`` pilot is not run for them."""
    from ladrc.analysis.coupled import loop_at
    from ladrc.export import c_module_for
    from ladrc.simulation import plant as plant_module

    sc = timed.scenario
    fresh = build(LoadedScenario(sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"substeps": "auto"})}), Path("."), "timed.toml"))  # substeps "auto", not worked out yet

    def no_pilot(*args, **kwargs):
        raise AssertionError("substeps resolved for the analysis or the export")

    monkeypatch.setattr(plant_module, "auto_substeps", no_pilot)
    loop = loop_at(fresh, fresh.make_controller("LADRC"), fresh.q0)
    module = c_module_for(fresh, "LADRC")
    assert loop.sample_time == fresh.sampling.sample_time and loop.delay == fresh.sampling.delay_samples == 2
    assert "LADRC_SAMPLE_TIME" in module.files[module.header_name]
    assert fresh.sampling == timed.timing.sampling
    monkeypatch.undo()
    assert fresh.timing.sampling == fresh.sampling  # the run's record agrees once it is worked out


# --------------------------------------------------------------------------- nobody else resolves it

#: What resolving the timing looks like: evaluating ``substeps = "auto"``, probing a controller's
#: sample time, comparing two sample times, and the old resolvers' names.
RESOLVING = re.compile(r"auto_substeps\(|getattr\([^)]*sample_time|sample_time\)? *[!=]=|[!=]= *[\w.]*sample_time"
                       r"|resolve_substeps|resolve_sample_time|check_decimate")
#: Sites outside ``simulation/timing.py`` allowed to match, each with its reason.
ALLOWED = {
    ("simulation/plant.py", "def auto_substeps(plant: Plant, q0: np.ndarray, sample_time: float, v0: np.ndarray | None = None,"):
        "the definition the record calls",
    ("cli/identify.py", "if h != log.sample_time and not math.isclose(h, log.sample_time, rel_tol=1e-6):"):
        "a note comparing a recorded log's sample time with the scenario's; no run is timed by it",
}


def test_nothing_outside_the_record_resolves_the_timing():
    sites = set()
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel == "simulation/timing.py" or rel.endswith("_generated.py"):
            continue
        for line in path.read_text().splitlines():
            if RESOLVING.search(line.split("#")[0]):
                sites.add((rel, line.strip()))
    new = sorted(f"{f}: {line}" for (f, line) in sites if (f, line) not in ALLOWED)
    assert not new, "timing resolved outside simulation/timing.py (read the Timing record):\n" + "\n".join(new)
    gone = sorted(f"{f}: {line}" for (f, line) in ALLOWED if (f, line) not in sites)
    assert not gone, "allowed sites that are gone (remove them from ALLOWED):\n" + "\n".join(gone)
