"""The study batch path (:mod:`ladrc.studies.batch`) gives what single runs give.

Every study variable (payload, viscous and Coulomb friction, stiffness, link masses, b0 scale, LADRC and
PID gains) is varied in one study, with a gain grid whose high value diverges; each sample's batch
results (built on the shared template, run on several threads) are compared with a single run of the
same sample built from scratch (:func:`ladrc.studies.sweep.build_sample` + :func:`ladrc.scenario.run_setup`),
to 1e-12 rad, and the diverged sample keeps the same rows up to the same divergence. The recorded
rows of the default run (threads) equal those of ``workers=0``.
"""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest

from ladrc.scenario import run_setup
from ladrc.studies.batch import iter_chunks, run_chunk, sample_results
from ladrc.studies.runner import run_sweep
from ladrc.studies.sweep import build_sample, run_samples, sample_table, study_from_text

STUDY = """
duration = 0.4
[robot.joints]
motor_inertia = 2e-4
gear_ratio = 160
[sweep]
scenario = "paper-tracking"
samples = 2
seed = 3
controllers = ["LADRC", "LADRC-FF", "PID"]
tolerance = { rms_error = 0.2 }
[sweep.vary]
"robot.payload_mass" = { dist = "uniform", low = 0.0, high = 3.0 }
"robot.viscous_friction" = { dist = "uniform", low = 0.5, high = 1.5, scale = true }
"robot.joints.coulomb_friction" = { dist = "uniform", low = 0.0, high = 2.0 }
"robot.joints.stiffness[2]" = { dist = "uniform", low = 2e4, high = 5e4 }
"robot.link_mass" = { dist = "normal", mean = 1.0, std = 0.05, low = 0.85, high = 1.15, scale = true }
"controllers.*.b0_scale" = { dist = "lognormal", median = 1.0, sigma = 0.35, low = 0.4, high = 2.5 }
"controllers.PID.kp" = { dist = "uniform", low = 0.8, high = 1.2, scale = true }
"controllers.LADRC.wo_ratio" = { dist = "uniform", low = 3.0, high = 6.0 }
"controllers.LADRC.wc[1]" = { grid = [70.0, 4000.0] }
"""

FIELDS = ("q", "v", "tau", "q_ref", "theta", "z", "f", "tau_sensor")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    folder = tmp_path_factory.mktemp("study")
    return study_from_text(STUDY, str(folder / "study.toml"), folder)


def _single(study, values):
    return run_setup(build_sample(study, values), controllers=list(study.controllers), on_divergence="return",
                     engine="compiled")


def test_batch_results_equal_single_runs_on_every_variable_and_divergence(study):
    values = sample_table(study)
    diverged = 0
    flexible = 0
    for v in values:
        single = _single(study, v)
        batch = sample_results(study, v)
        for name in study.controllers:
            a, b = single[name], batch[name]
            assert (a.diverged is None) == (b.diverged is None), name
            assert a.t.shape == b.t.shape and a.substeps == b.substeps
            if a.diverged is not None:
                diverged += 1
                assert a.diverged_time == b.diverged_time and a.diverged_joint == b.diverged_joint
            flexible += a.theta is not None
            for f in FIELDS:
                x, y = getattr(a, f), getattr(b, f)
                if x is None:
                    assert y is None, f
                    continue
                np.testing.assert_allclose(y, x, rtol=0, atol=1e-12, err_msg=f"{name}.{f}")
    assert diverged >= 1  # the grid's wc = 4000 rad/s at 1 kHz diverges
    assert flexible >= 1  # the stiffness makes joint 2 flexible (motor rows, more substeps)


def test_threads_give_the_same_outcomes_as_one_sample_after_another(study):
    samples = list(range(study.total))
    values = sample_table(study, samples)
    serial = run_samples(study, samples, values)
    threaded = run_chunk(study, samples, values, threads=2)
    chunked = [o for part, _ in iter_chunks(study, samples, values, threads=2, chunk_size=3) for o in part]
    assert any(o.status == "diverged" for o in serial)
    for a, b, c in zip(serial, threaded, chunked, strict=True):
        assert (a.sample, a.controller, a.status, a.values) == (b.sample, b.controller, b.status, b.values)
        assert (a.sample, a.controller, a.status, a.values) == (c.sample, c.controller, c.status, c.values)
        assert np.array_equal(a.metrics, b.metrics, equal_nan=True)
        assert np.array_equal(a.metrics, c.metrics, equal_nan=True)


def _rows(folder):
    with sqlite3.connect(folder / "results.sqlite") as conn:
        return conn.execute("SELECT * FROM results ORDER BY sample, controller, joint").fetchall()


def test_the_default_run_records_what_workers_0_records(study, tmp_path):
    default = run_sweep(study, tmp_path / "default")
    serial = run_sweep(study, tmp_path / "serial", workers=0)
    assert default.where == serial.where == "in-process" and serial.workers == 1
    assert default.ran == serial.ran == study.total and default.complete
    assert _rows(tmp_path / "default") == _rows(tmp_path / "serial")


def test_a_study_uses_the_lanes_whenever_they_apply_compiled_or_not(study, tmp_path, monkeypatch):
    """A fresh install's first study runs on the batch kernel (its compile included): whether the kernel
    is in the cache does not decide it; only the engine and whether half the lanes fill."""
    import dataclasses

    from ladrc.compiled import engine
    from ladrc.compiled.layout import LANES
    from ladrc.studies.batch import use_lanes

    monkeypatch.setattr(engine, "_JIT_DIR", tmp_path / "empty-cache")  # nothing compiled yet
    assert not engine.jit_is_cached("lanes_kernel", "closed_loop_lanes")
    assert use_lanes(study, LANES // 2) and use_lanes(study, 10 * LANES)
    assert not use_lanes(study, LANES // 2 - 1)
    assert not use_lanes(dataclasses.replace(study, engine="pinocchio"), 10 * LANES)
