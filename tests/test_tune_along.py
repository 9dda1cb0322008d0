"""``ladrc tune`` over a set holds its tuned gains to ``ladrc certify``'s coupled-loop check along the whole
reference (:func:`ladrc.studies.tune.along_unstable`): a pose where certify finds them unstable joins the
search's poses and the search runs one more pass; and the seeds of sensor-capped gains are clipped to the caps.

The arm is the two-joint one of ``tests/test_certify.py`` (0.2 s runs). The pose identities use no
simulation; the cases that tune run on the batch kernel's lanes (compiled on first use), so they are slow.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import importlib
from ladrc.analysis.coupled import loop_at
from ladrc.scenario import build, load_scenario
from ladrc.simulation import SensorSpec
from ladrc.studies.certify import StabilityCheck, stability_check
from ladrc.studies.tune import (along_unstable, linear_growth, model_seed, reference_poses, search_members,
                                sensor_caps, start_parameters, torque_bound, tune, with_parameters)

from test_certify import DATA, TWO

tune_mod = importlib.import_module("ladrc.studies.tune")  # (``ladrc.studies.tune`` is also the function)


@pytest.fixture(scope="module")
def two(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("tune_along")
    (d / "two.toml").write_text(TWO.format(urdf=DATA / "prismatic.urdf"))
    return d / "two.toml"


def test_a_pose_added_to_the_search_is_judged_as_certify_judges_it(two):
    """tune's growth at a pose of the reference (reference_poses + linear_growth) is certify's Re(s) there
    (loop_at's slowest mode), on the nominal plant and on a corner with its own delay."""
    setup = build(load_scenario(two))
    mem, setups = search_members(setup)
    params = start_parameters(setup, "PID-HOT")
    for s in (setup, setups[[m.kind for m in mem].index("corner")]):
        for t in (0.037, 0.1, 0.163):
            ctrl = with_parameters(s, "PID-HOT", params).make_controller("PID-HOT")
            certify_re = loop_at(s, ctrl, *s.reference.evaluate(t)).worst_mode()[0]
            grown = linear_growth(s, "PID-HOT", params, reference_poses(s, [t]))
            assert grown == pytest.approx(certify_re, rel=1e-9, abs=1e-9)


def test_along_unstable_is_certifys_check_on_the_nominal_plant_and_the_corners(two):
    """along_unstable reports exactly the plants where certify's stability_check has Re(s) >= 0."""
    setup = build(load_scenario(two))
    mem, setups = search_members(setup)
    plants = [(m, s) for m, s in zip(mem, setups) if m.kind in ("nominal", "corner")]
    task = tune_mod.Task(setup, "PID-HOT", "pid", ("kp", "ki", "kd"), 0.2, torque_bound(setup),
                         0.05 * torque_bound(setup), 0.5, [], {},
                         tuple((s, []) for m, s in plants if m.kind == "corner"), plants=tuple(m for m, _ in plants))
    found = []
    for params in (start_parameters(setup, "PID-HOT"),  # kp 1e5, kd 1e3: unstable everywhere
                   {"kp": np.array([5.0, 5.0]), "ki": np.array([0.0, 0.0]), "kd": np.array([0.05, 0.05])}):
        expected = [m.index for m, s in plants
                    if stability_check(with_parameters(s, "PID-HOT", params), m, "PID-HOT").max_real_s >= 0]
        found.append([c.member.index for c in along_unstable(task, params)])
        assert found[-1] == expected
    assert found == [[m.index for m, _ in plants], []]  # both outcomes met


def test_capped_seeds_are_clipped_to_the_caps(two):
    """model_seed with caps: kp = min(D ω², cap), kd = min(2 D ω, cap), ki = D ω³/10 (no cap)."""
    setup = build(load_scenario(two))
    caps = sensor_caps("pid", SensorSpec(encoder_counts=2**16), 0.001, torque_bound(setup), 0.05)
    free = model_seed(setup, "PID-HOT", 160.0)
    clipped = model_seed(setup, "PID-HOT", 160.0, caps)
    np.testing.assert_array_equal(clipped["kp"], np.minimum(free["kp"], caps["kp"][0]))
    np.testing.assert_array_equal(clipped["kd"], np.minimum(free["kd"], caps["kd"][0]))
    np.testing.assert_array_equal(clipped["ki"], free["ki"])
    assert np.any(free["kd"] > caps["kd"][0])  # the case clips something


def _fake_check(setup, t: float) -> StabilityCheck:
    mem, _ = search_members(setup)
    return StabilityCheck(mem[0], 0.5, t, 1, 21, 0.01)


@pytest.mark.slow
def test_an_unstable_pose_along_the_reference_joins_the_search_and_one_more_pass_runs(two, monkeypatch):
    """When certify's check (here stubbed: unstable at t = 0.1 s once) fails on the tuned gains, that pose
    is added to the search's on every plant, one more pass runs, and the output says so."""
    setup = build(load_scenario(two))
    plain = tune(setup, "PID-HOT", workers=2)
    calls, added = [], []
    real_add = tune_mod.Candidates.add_poses

    def fake(task, params):
        calls.append(len(task.poses))
        return [_fake_check(setup, 0.1)] if len(calls) == 1 else []

    def spy(self, times):
        added.append(list(times))
        before = (len(self.task.poses), [len(p) for _, p in self.task.stability])
        real_add(self, times)
        assert len(self.task.poses) == before[0] + 1
        assert [len(p) for _, p in self.task.stability] == [k + 1 for k in before[1]]

    monkeypatch.setattr(tune_mod, "along_unstable", fake)
    monkeypatch.setattr(tune_mod.Candidates, "add_poses", spy)
    r = tune(setup, "PID-HOT", workers=2)
    assert added == [[0.1]] and calls == [tune_mod.LINEAR_POSES + 1, tune_mod.LINEAR_POSES + 2]
    assert any("unstable: Re(s) +0.5 1/s at t = 0.1 s (joint 1) on nominal 0" in n for n in r.notes)
    assert r.evaluations > plain.evaluations  # the extra pass ran more candidates
    assert r.best_full.key() <= r.start_full.key()


@pytest.mark.slow
def test_gains_that_stay_unstable_along_the_reference_are_said_so(two, monkeypatch):
    setup = build(load_scenario(two))
    monkeypatch.setattr(tune_mod, "along_unstable", lambda task, params: [_fake_check(setup, 0.05)])
    r = tune(setup, "PID-HOT", workers=2)
    assert any(f"stay unstable after {tune_mod.ALONG_ROUNDS} more pass(es)" in n for n in r.notes)


@pytest.mark.slow
def test_the_tuned_pid_holds_certifys_check_along_the_reference(two):
    """The end-to-end invariant: what tune writes over a set is stable where certify looks."""
    setup = build(load_scenario(two))
    r = tune(setup, "PID-HOT", workers=2)
    mem, setups = search_members(setup)
    for m, s in zip(mem, setups):
        if m.kind in ("nominal", "corner"):
            c = stability_check(with_parameters(s, "PID-HOT", r.best_full.params), m, "PID-HOT")
            assert c.max_real_s < 0 and math.isfinite(c.max_real_s)


def _stubbed_rounds(two, monkeypatch, unstable_rounds: int):
    """tune over the set with the search, the final comparison and the extra pass stubbed (no runs):
    certify's check (stubbed) unstable in the first ``unstable_rounds`` rounds; ``(result, rounds)``."""
    from types import SimpleNamespace

    setup = build(load_scenario(two))
    p = start_parameters(setup, "PID-HOT")
    e = SimpleNamespace(params=p)
    rounds = []

    def final_choice(cands, start, best, notes):
        rounds.append(len(rounds))
        notes.append(f"final comparison {len(rounds)}: kept the scenario's")
        return best, e, e

    checks = iter([[_fake_check(setup, 0.1)]] * unstable_rounds + [[]])
    monkeypatch.setattr(tune_mod, "_coordinate_search", lambda cands, start_p, passes, notes, progress: (e, e, p))
    monkeypatch.setattr(tune_mod, "_final_choice", final_choice)
    monkeypatch.setattr(tune_mod, "along_unstable", lambda task, params: next(checks))
    monkeypatch.setattr(tune_mod, "_extra_pass", lambda cands, best, *args, **kwargs: best)
    return tune(setup, "PID-HOT", workers=1), rounds


def test_only_the_last_final_comparison_is_noted(two, monkeypatch):
    """After a pass along the reference the final comparison is made again: its note replaces the earlier
    one (which said what was kept before that pass), so no note names gains the result does not hold."""
    r, rounds = _stubbed_rounds(two, monkeypatch, 1)
    assert rounds == [0, 1]
    said = [n for n in r.notes if n.startswith("final comparison")]
    assert said == ["final comparison 2: kept the scenario's"]
    unstable = [i for i, n in enumerate(r.notes) if n.startswith("along the whole reference") and "are unstable" in n]
    assert unstable and r.notes.index(said[0]) > unstable[-1]  # said after the pass it follows


def test_the_extra_pass_reports_progress_within_its_total(two):
    """progress(stage, done, total) of a pass along the reference: ``done`` counts its (joint, parameter)
    stages, so it ends at ``total`` and never passes it (the pass's own re-judging stages are not counted)."""
    from types import SimpleNamespace

    setup = build(load_scenario(two))
    p = start_parameters(setup, "PID-HOT")
    task = tune_mod.Task(setup, "PID-HOT", "pid", ("kp", "ki", "kd"), 0.2, torque_bound(setup),
                         0.05 * torque_bound(setup), 0.5, [], {})
    best = SimpleNamespace(params=p)

    class Searched:  # every candidate judged no better than the incumbent; the set widened after the pass
        milestones: list = []

        def __init__(self):
            self.task = task

        def evaluate(self, plist):
            return [task.params_key(x) for x in plist]

        def full(self, key):
            return best

        def better(self, incumbent, keys):
            return incumbent

        def widen_set(self, params):
            return True

    seen = []
    tune_mod._extra_pass(Searched(), best, p, p, 1.2, 1, [], lambda stage, done, total: seen.append((done, total)),
                         [1])
    assert seen and all(0 <= done <= total == 3 for done, total in seen), seen
    assert seen[-1] == (3, 3)


@pytest.mark.parametrize("unstable_rounds", [0, 2])
def test_gains_made_stable_along_the_reference_are_said_so(two, monkeypatch, unstable_rounds):
    """The notes on the check along the whole reference (which ``ladrc init`` copies into the file's head)
    end with the outcome: after the passes that made the gains stable, a note says so; gains stable at once
    get no such note."""
    r, _ = _stubbed_rounds(two, monkeypatch, unstable_rounds)
    along = [n for n in r.notes if n.startswith("along the whole reference")]
    if unstable_rounds == 0:
        assert along == []
    else:
        assert len(along) == unstable_rounds + 1 and all("are unstable" in n for n in along[:-1])
        assert along[-1] == (f"along the whole reference (ladrc certify's check) the tuned gains are stable "
                             f"after {unstable_rounds} more pass(es)")
