"""Sweeps: study files, samples, recording exactly once, Dask (local and a separate cluster), reports, tuning."""

from __future__ import annotations

import math
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from ladrc.analysis import METRIC_NAMES
from ladrc.errors import InputError
from ladrc.studies import sweep as sweep_mod
from ladrc.studies.runner import run_sweep
from ladrc.studies.store import RESULTS_FILE, ResultStore, load_results
from ladrc.studies.summary import controller_samples, influence, summarize
from ladrc.studies.sweep import (StudyError, build_sample, engine_runner, load_study, run_samples, sample_table,
                                 variant)

from conftest import SHORT

SWEEP = textwrap.dedent("""
    [sweep]
    samples = 6
    seed = 1
    tolerance = { rms_error = 0.05 }
    [sweep.vary]
    "robot.payload_mass" = { dist = "uniform", low = 0.0, high = 3.0 }
    "robot.viscous_friction" = { dist = "uniform", low = 0.5, high = 1.5, scale = true }
    "controllers.LADRC.wc" = { grid = [5, 10] }
""")


def _study_file(tmp_path: Path, sweep: str = SWEEP, scenario: str = SHORT, name: str = "study.toml") -> Path:
    p = tmp_path / name
    p.write_text(scenario + sweep)
    return p


def _study(tmp_path: Path, sweep: str = SWEEP, scenario: str = SHORT, **kw):
    return load_study(_study_file(tmp_path, sweep, scenario), **kw)


def _rows(out: Path) -> list[tuple]:
    with sqlite3.connect(out / RESULTS_FILE) as conn:
        return conn.execute("SELECT * FROM results ORDER BY sample, controller, joint").fetchall()


# ---------------------------------------------------------------------------------------------- study files

@pytest.mark.parametrize("sweep, message", [
    ("[sweep]\nsamples = 2\ntolerance = { rms_error = 0.1 }\nbogus = 1\n[sweep.vary]\n"
     "\"robot.payload_mass\" = { grid = [1] }\n", "sweep.bogus: unknown key (value 1)"),
    ("[sweep]\nsamples = 0\ntolerance = { rms_error = 0.1 }\n[sweep.vary]\n\"robot.payload_mass\" = { grid = [1] }\n",
     "sweep.samples: input should be greater than or equal to 1"),
    ("[sweep]\nsamples = 2\n[sweep.vary]\n\"robot.payload_mass\" = { grid = [1] }\n", "sweep.tolerance: field required"),
    ("[sweep]\nsamples = 2\ntolerance = { rms = 0.1 }\n[sweep.vary]\n\"robot.payload_mass\" = { grid = [1] }\n",
     "sweep.tolerance.rms: unknown metric"),
    ("[sweep]\nsamples = 2\ntolerance = { rms_error = [0.1, 0.2] }\n[sweep.vary]\n\"robot.payload_mass\" = { grid = [1] }\n",
     "sweep.tolerance.rms_error: expected 6 values, got 2"),
    ("[sweep]\nsamples = 2\ntolerance = { rms_error = 0.1 }\n", "sweep.vary: field required"),
    (SWEEP.replace('"robot.payload_mass"', '"robot.mass"'), 'sweep.vary."robot.mass": unknown key robot.\'mass\''),
    (SWEEP.replace('"uniform", low = 0.0, high = 3.0', '"beta", low = 0.0, high = 3.0'),
     'sweep.vary."robot.payload_mass".dist: expected one of'),
    (SWEEP.replace("low = 0.0, high = 3.0", "low = 3.0, high = 0.0"), 'sweep.vary."robot.payload_mass": low (3) must be below high (0)'),
    (SWEEP.replace("low = 0.0, high = 3.0", "low = 0.0, hgh = 3.0"),
     'sweep.vary."robot.payload_mass".hgh: unknown key (value 3.0); did you mean \'high\'? (high: field required)'),
    (SWEEP.replace('{ dist = "uniform", low = 0.0, high = 3.0 }', '{ dist = "normal", mean = 1.0, std = 0.5 }'),
     'sweep.vary."robot.payload_mass": the value can take values below 0'),
    (SWEEP.replace('"robot.payload_mass" = { dist = "uniform", low = 0.0, high = 3.0 }',
                   '"robot.payload_mass" = { dist = "uniform", low = 0.5, high = 1.5, scale = true }'),
     "scale = true on a nominal value of 0 has no effect"),
    (SWEEP.replace("controllers.LADRC.wc", "controllers.LQR.wc"), "no controller 'LQR' in the scenario"),
    (SWEEP.replace("controllers.LADRC.wc", "controllers.PID.wc"), "unknown key 'wc' for a pid controller"),
    (SWEEP.replace("controllers.LADRC.wc", "controllers.LADRC.wc[7]"), "joint index 7 out of range 1..6"),
    (SWEEP.replace("robot.payload_mass", "robot.payload_mass[1]"), "is one number, not per joint"),
    (SWEEP.replace("grid = [5, 10]", "grid = [5, 5]"), "grid values must be distinct"),
    (SWEEP.replace("grid = [5, 10]", "grid = [0, 10]"), "values must be > 0"),
    (SWEEP.replace("samples = 6", "samples = 6\ncontrollers = [\"LQR\"]"), "sweep.controllers: no controller 'LQR'"),
    (SWEEP.replace('"robot.viscous_friction"', '"robot.joints.stiffness"'),
     "scale = true needs a finite nominal value"),
])
def test_invalid_sweep_tables_are_one_line_errors_naming_the_field(tmp_path, sweep, message):
    with pytest.raises(StudyError) as err:
        _study(tmp_path, sweep)
    assert message in str(err.value)
    assert "\n" not in str(err.value)
    assert isinstance(err.value, InputError)


def test_cli_exits_2_with_one_line_on_a_bad_study(tmp_path, capsys):
    from ladrc.cli.sweep import main

    bad = _study_file(tmp_path, SWEEP.replace("samples = 6", "samples = 6\nsamplez = 1"))
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "sweep.samplez: unknown key" in err
    assert not (tmp_path / "o").exists()


def test_a_study_can_name_its_scenario_and_override_it(tmp_path):
    (tmp_path / "base.toml").write_text(SHORT)
    study = _study(tmp_path, 'duration = 0.1\n[controllers.LADRC]\nwc = 7\n'
                   + SWEEP.replace("samples = 6", 'samples = 6\nscenario = "base.toml"'), scenario="")
    assert study.nominal["duration"] == 0.1
    assert study.nominal["controllers"]["LADRC"]["wc"] == [7.0] * 6
    assert study.nominal["controllers"]["PID"]["kp"] == [200.0] * 6


def test_the_builtin_study_loads():
    study = load_study("paper-tracking-robustness")
    assert study.total == 1000 and study.controllers == ("LADRC", "LADRC-FF")
    assert "controllers.*.b0_scale" in study.parameter_keys
    assert study.tolerance["rms_error"] == (0.2,) * 6


# ---------------------------------------------------------------------------------------------- samples

def test_same_study_and_seed_same_samples_and_more_samples_extend_them(tmp_path):
    a = sample_table(_study(tmp_path))
    assert np.array_equal(a, sample_table(_study(tmp_path)))
    more = sample_table(_study(tmp_path, samples=20))
    assert np.array_equal(more[:a.shape[0]], a)
    other_seed = sample_table(_study(tmp_path, SWEEP.replace("seed = 1", "seed = 2")))
    assert not np.array_equal(other_seed, a)
    # another varied quantity does not change the draws of the others
    extra = _study(tmp_path, SWEEP + '"robot.joints.damping" = { dist = "uniform", low = 0.0, high = 1.0 }\n')
    assert np.array_equal(sample_table(extra)[:, :3], a)


def test_grids_cross_the_random_draws_with_common_random_numbers(tmp_path):
    study = _study(tmp_path)
    assert study.total == 12 and study.grid_points == 2
    t = sample_table(study)
    assert np.array_equal(t[0::2, :2], t[1::2, :2])      # each draw at every gain
    assert t[0::2, 2].tolist() == [5.0] * 6 and t[1::2, 2].tolist() == [10.0] * 6
    assert np.array_equal(sample_table(study, [5, 3]), t[[5, 3]])


def test_distributions_respect_their_bounds_and_laws(tmp_path):
    sweep = textwrap.dedent("""
        [sweep]
        samples = 20000
        tolerance = { rms_error = 0.05 }
        [sweep.vary]
        "robot.payload_mass" = { dist = "uniform", low = 1.0, high = 3.0 }
        "robot.viscous_friction" = { dist = "normal", mean = 1.0, std = 0.2, low = 0.8, high = 1.5, scale = true }
        "controllers.LADRC.b0_scale" = { dist = "lognormal", median = 1.5, sigma = 0.3 }
        "initial.q[1]" = { dist = "normal", mean = 2.0, std = 0.5 }
    """)
    t = sample_table(_study(tmp_path, sweep))
    assert t[:, 0].min() >= 1.0 and t[:, 0].max() <= 3.0 and abs(t[:, 0].mean() - 2.0) < 0.02
    assert t[:, 1].min() >= 0.8 and t[:, 1].max() <= 1.5 and (t[:, 1] < 0.85).any()
    from scipy.special import ndtr

    a, b = (0.8 - 1.0) / 0.2, (1.5 - 1.0) / 0.2
    pdf = lambda z: math.exp(-z * z / 2) / math.sqrt(2 * math.pi)  # noqa: E731
    expected = 1.0 + 0.2 * (pdf(a) - pdf(b)) / (ndtr(b) - ndtr(a))   # the truncated normal's mean
    assert abs(t[:, 1].mean() - expected) < 0.005
    assert abs(np.median(t[:, 2]) / 1.5 - 1) < 0.02 and abs(np.std(np.log(t[:, 2])) - 0.3) < 0.01
    assert abs(t[:, 3].mean() - 2.0) < 0.02 and abs(t[:, 3].std() - 0.5) < 0.02


def test_a_variant_changes_the_plant_and_keeps_the_nominal_b0(tmp_path):
    sweep = textwrap.dedent("""
        [sweep]
        samples = 1
        tolerance = { rms_error = 0.05 }
        [sweep.vary]
        "robot.payload_mass" = { grid = [2.0] }
        "robot.viscous_friction" = { grid = [2.0], scale = true }
        "controllers.LADRC.wo_ratio[2]" = { grid = [8.0] }
        "controllers.LADRC.wc" = { grid = [12.0] }
        "controllers.PID.kp[6]" = { grid = [0.5], scale = true }
        "robot.joints.coulomb_friction[3]" = { grid = [0.7] }
    """)
    study = _study(tmp_path, sweep)
    d, masses = variant(study, sample_table(study)[0])
    nom = study.nominal
    assert masses is None
    assert d["robot"]["payload_mass"] == 2.0
    assert d["robot"]["viscous_friction"] == [2 * x for x in nom["robot"]["viscous_friction"]]
    assert d["controllers"]["LADRC"]["b0"] == nom["controllers"]["LADRC"]["b0"]   # the design model
    assert d["controllers"]["LADRC"]["wc"] == [12.0] * 6
    assert d["controllers"]["LADRC"]["wo_ratio"] == [5.0, 8.0, 5.0, 5.0, 5.0, 5.0]
    assert d["controllers"]["PID"]["kp"] == [200.0] * 5 + [100.0]
    assert d["robot"]["joints"]["coulomb_friction"] == [0, 0, 0.7, 0, 0, 0]
    setup = build_sample(study, sample_table(study)[0])
    assert setup.plant.robot.payload_mass == 2.0
    np.testing.assert_array_equal(setup.b0["LADRC"], nom["controllers"]["LADRC"]["b0"])
    assert nom["robot"]["payload_mass"] == 0.0       # the nominal is never modified


def test_b0_scale_multiplies_the_nominal_b0_of_every_ladrc(tmp_path):
    scen = SHORT + '[controllers.LADRC2]\ntype = "ladrc"\nwc = 5\n'
    study = _study(tmp_path, SWEEP.replace('"controllers.LADRC.wc" = { grid = [5, 10] }',
                                           '"controllers.*.b0_scale" = { grid = [0.5, 2.0] }'), scenario=scen)
    assert study.parameters[-1].controllers == ("LADRC", "LADRC2")
    d, _ = variant(study, [0.0, 1.0, 2.0])
    for c in ("LADRC", "LADRC2"):
        np.testing.assert_allclose(d["controllers"][c]["b0"], 2.0 * np.array(study.nominal["controllers"][c]["b0"]))


def test_link_mass_scales_each_link_and_a_factor_of_one_is_the_nominal_arm(tmp_path):
    from ladrc.robot.dynamics import mass_matrix

    sweep = SWEEP.replace('"controllers.LADRC.wc" = { grid = [5, 10] }',
                          '"robot.link_mass" = { grid = [1.0, 1.2], scale = true }\n'
                          '"robot.link_mass[2]" = { grid = [5.0] }')
    study = _study(tmp_path, sweep)
    q = np.array([0.3, -0.4, 0.5, 0.2, -0.1, 0.6])
    nominal = build_sample(study, [0.0, 1.0, 1.0, study.link_mass[1]])
    plain = _nominal_setup(study)
    np.testing.assert_allclose(mass_matrix(nominal.plant.robot, q), mass_matrix(plain.plant.robot, q), atol=1e-12)
    scaled = build_sample(study, [0.0, 1.0, 1.2, 5.0])
    masses = [scaled.plant.robot.urdf_model.inertias[j + 1].mass for j in range(6)]
    expected = [1.2 * m for m in study.link_mass]
    expected[1] = 5.0
    np.testing.assert_allclose(masses, expected)
    # inertia about the centre of mass scales with the mass; the centre of mass stays
    i0, i1 = plain.plant.robot.urdf_model.inertias[3], scaled.plant.robot.urdf_model.inertias[3]
    np.testing.assert_allclose(np.array(i1.inertia), 1.2 * np.array(i0.inertia))
    np.testing.assert_allclose(np.array(i1.lever), np.array(i0.lever))
    np.testing.assert_array_equal(scaled.b0["LADRC"], study.nominal["controllers"]["LADRC"]["b0"])


def _nominal_setup(study):
    from ladrc.scenario import build as build_scenario, parse_scenario
    from ladrc.scenario.load import LoadedScenario

    return build_scenario(LoadedScenario(parse_scenario(study.nominal), study.base_dir, study.source))


def test_a_diverging_or_raising_sample_is_recorded_and_the_study_goes_on(tmp_path, monkeypatch):
    sweep = textwrap.dedent("""
        [sweep]
        samples = 1
        tolerance = { rms_error = 0.05 }
        [sweep.vary]
        "controllers.LADRC.b0_scale" = { grid = [0.01, 1.0, 2.0] }
    """)
    study = _study(tmp_path, sweep, engine="pinocchio")
    real = sweep_mod.run_setup

    def flaky(setup, **kw):
        if setup.b0["LADRC"][0] == 2.0 * study.nominal["controllers"]["LADRC"]["b0"][0] and kw["controllers"] == ["PID"]:
            raise RuntimeError("boom")
        return real(setup, **kw)

    monkeypatch.setattr(sweep_mod, "run_setup", flaky)
    run = run_sweep(study, tmp_path / "out", workers=0)
    assert run.ran == 3 and run.diverged == 1 and run.errors == 1 and not run.complete   # a failure is counted
    assert run.first_error == "sample 2, PID: RuntimeError: boom"
    res = load_results(tmp_path / "out")
    status = {(int(s), c): st for s, c, st in zip(res.sample, res.controller, res.status)}
    assert status == {(0, "LADRC"): "diverged", (0, "PID"): "ok", (1, "LADRC"): "ok", (1, "PID"): "ok",
                      (2, "LADRC"): "ok", (2, "PID"): "error"}
    msgs = {(int(s), c): m for s, c, m in zip(res.sample, res.controller, res.message)}
    assert "diverged at t = " in msgs[(0, "LADRC")] and "joint" in msgs[(0, "LADRC")]
    assert msgs[(2, "PID")] == "RuntimeError: boom"
    div = res.controller == "LADRC"
    assert np.isnan(res.metrics[div & (res.sample == 0)]).all()
    assert np.isfinite(res.metrics[div & (res.sample == 1)][:, METRIC_NAMES.index("rms_error")]).all()
    rows = _rows(tmp_path / "out")
    assert len(rows) == 3 * 2 * 6
    assert {r[-3] for r in rows if r[0] == 0 and r[2] == "LADRC"} == {1}     # diverged column
    # the next run retries the failed sample (and only it); the diverged one is a result, kept
    monkeypatch.setattr(sweep_mod, "run_setup", real)
    again = run_sweep(study, tmp_path / "out", workers=0)
    assert again.ran == 1 and again.reused == 2 and again.errors == 0 and again.complete
    res = load_results(tmp_path / "out")
    status = {(int(s), c): st for s, c, st in zip(res.sample, res.controller, res.status)}
    assert status[(2, "PID")] == "ok" and status[(0, "LADRC")] == "diverged" and len(_rows(tmp_path / "out")) == 36


# ---------------------------------------------------------------------------------------------- storage

def test_the_store_keeps_every_sample_once_and_refuses_another_study(tmp_path):
    study = _study(tmp_path)
    out = tmp_path / "out"
    outcomes = run_samples(study, [0, 1])
    store = ResultStore.open(out, study)
    assert store.write(outcomes) == 2 * 2 * 6
    assert store.write(outcomes) == 0                     # exactly once
    assert store.done() == {(0, "LADRC"), (0, "PID"), (1, "LADRC"), (1, "PID")}
    store.close()
    # a new tolerance or sample count is the same study; a new seed is not
    ResultStore.open(out, _study(tmp_path, SWEEP.replace("0.05", "0.5"), samples=50)).close()
    with pytest.raises(StudyError, match="holds the results of another study"):
        ResultStore.open(out, _study(tmp_path, SWEEP.replace("seed = 1", "seed = 9")))
    # pandas reads it directly
    pd = pytest.importorskip("pandas")
    df = pd.read_sql("SELECT * FROM results", sqlite3.connect(out / RESULTS_FILE))
    assert list(df.columns[:4]) == ["sample", "robot.payload_mass", "robot.viscous_friction", "controllers.LADRC.wc"]
    assert list(df.columns[4:6]) == ["controller", "joint"] and "diverged" in df.columns
    assert len(df) == 24 and df.groupby(["sample", "controller", "joint"]).size().max() == 1


# ---------------------------------------------------------------------------------------------- Dask

@pytest.mark.slow
def test_the_local_cluster_gives_the_in_process_results(tmp_path):
    study = _study(tmp_path, samples=3)
    serial = run_sweep(study, tmp_path / "serial", workers=0)
    local = run_sweep(study, tmp_path / "local", workers=2, chunk_size=2)
    assert serial.ran == local.ran == 6 and local.workers == 2 and local.where == "LocalCluster"
    assert _rows(tmp_path / "serial") == _rows(tmp_path / "local")
    again = run_sweep(study, tmp_path / "local", workers=2)
    assert again.ran == 0 and again.reused == 6


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port: int, timeout: float) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise TimeoutError(f"nothing listening on 127.0.0.1:{port} after {timeout} s")


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=10)
        except (subprocess.TimeoutExpired, ProcessLookupError):
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait(timeout=10)


@pytest.mark.slow
def test_the_same_study_runs_on_a_separately_started_dask_cluster(tmp_path, monkeypatch):
    dask = Path(sys.executable).with_name("dask")
    if not dask.exists():
        pytest.skip("the dask command is not installed next to this Python")
    study = _study(tmp_path, samples=3)
    run_sweep(study, tmp_path / "local", workers=0)  # (== a LocalCluster's rows: the test above)
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path / "logs"
    logs.mkdir()
    procs = []
    try:
        procs.append(subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                       "--no-dashboard"], stdout=open(logs / "scheduler.log", "w"),
                                      stderr=subprocess.STDOUT, start_new_session=True, cwd=tmp_path))
        _wait_port(port, 60)
        procs.append(subprocess.Popen([str(dask), "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                                       "--no-dashboard", "--local-directory", str(tmp_path / "worker")],
                                      stdout=open(logs / "worker.log", "w"), stderr=subprocess.STDOUT,
                                      start_new_session=True, cwd=tmp_path))
        remote = run_sweep(study, tmp_path / "remote", scheduler=address)
        assert remote.where == address and remote.workers == 1 and remote.ran == 6
        assert _rows(tmp_path / "remote") == _rows(tmp_path / "local")
        monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", address)     # the standard variable works too
        by_env = run_sweep(_study(tmp_path, samples=1), tmp_path / "env")
        assert by_env.where == address
        assert _rows(tmp_path / "env") == _rows(tmp_path / "local")[:2 * 2 * 6]
    finally:
        for p in reversed(procs):
            _stop(p)


#: Runs a study file's sweep and SIGKILLs itself at a point the sweep signals: ``after-commit`` from the
#: progress hook once the K-th chunk is committed (Dask, 2 workers); ``in-commit`` on the K-th chunk's
#: COMMIT, its rows inserted but not committed (in this process).
_KILLER = textwrap.dedent("""
    import os, signal, sys
    from ladrc.studies import store
    from ladrc.studies.runner import run_sweep
    from ladrc.studies.sweep import load_study

    path, out, mode, k = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])

    def die():
        os.kill(os.getpid(), signal.SIGKILL)

    class DyingConnection:
        def __init__(self, conn):
            self.conn = conn
        def execute(self, sql, *args):
            if sql == "COMMIT":
                die()
            return self.conn.execute(sql, *args)
        def __getattr__(self, name):
            return getattr(self.conn, name)

    writes = []
    real_write = store.ResultStore.write
    def write(self, outcomes):
        writes.append(1)
        if mode == "in-commit" and len(writes) == k:
            self._conn = DyingConnection(self._conn)
        return real_write(self, outcomes)
    store.ResultStore.write = write

    def progress(done, total, diverged, errors):
        if mode == "after-commit" and done == k:
            die()

    run_sweep(load_study(path), out, workers=2 if mode == "after-commit" else 0, chunk_size=1, progress=progress)
    sys.exit(7)  # not reached: the sweep was killed
""")


@pytest.mark.parametrize("mode, k, recorded", [("after-commit", 4, 4), ("in-commit", 3, 2)])
@pytest.mark.slow
def test_kill_and_rerun_records_every_sample_exactly_once(tmp_path, capsys, mode, k, recorded):
    from ladrc.cli.main import main

    sweep = textwrap.dedent("""
        [sweep]
        samples = 12
        seed = 4
        engine = "pinocchio"
        tolerance = { rms_error = 0.05 }
        [sweep.vary]
        "robot.payload_mass" = { dist = "uniform", low = 0.0, high = 3.0 }
        "controllers.LADRC.b0_scale" = { dist = "lognormal", median = 1.0, sigma = 0.3 }
    """)
    path = _study_file(tmp_path, sweep)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", _KILLER, str(path), str(out), mode, str(k)],
                            env={**os.environ, "MPLBACKEND": "Agg"}, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True)
    try:
        _, err = proc.communicate(timeout=240)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the local cluster's worker processes
        except ProcessLookupError:
            pass
    assert proc.returncode == -signal.SIGKILL, err.decode()[-2000:]   # killed at the signalled point
    with sqlite3.connect(out / RESULTS_FILE) as conn:
        assert conn.execute("SELECT COUNT(DISTINCT sample) FROM results").fetchone()[0] == recorded
        assert conn.execute("SELECT COUNT(*) FROM results").fetchone()[0] == recorded * 2 * 6   # whole samples
    assert main(["sweep", str(path), "--out", str(out), "--workers", "0", "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert f"{12 - recorded} samples in" in text and f"{recorded} already recorded" in text
    rows = _rows(out)
    keys = [(r[0], r[3], r[4]) for r in rows]
    assert len(keys) == len(set(keys)) == 12 * 2 * 6
    run_sweep(load_study(path), tmp_path / "uninterrupted", workers=0)
    assert rows == _rows(tmp_path / "uninterrupted")


def test_a_rerun_with_other_controllers_keeps_the_first(tmp_path):
    path = _study_file(tmp_path)
    out = tmp_path / "out"
    run_sweep(load_study(path, controllers=["LADRC"], samples=1, engine="pinocchio"), out, workers=0)
    second = run_sweep(load_study(path, controllers=["PID"], samples=1, engine="pinocchio"), out, workers=0)
    assert second.ran == 2 and second.reused == 0
    res = load_results(out)
    assert res.controllers == ("LADRC", "PID") and res.info["controllers"] == ["LADRC", "PID"]
    assert {r.controller for r in summarize(res)} == {"LADRC", "PID"}
    run_sweep(load_study(path, samples=1, engine="pinocchio"), tmp_path / "both", workers=0)
    assert _rows(out) == _rows(tmp_path / "both")
    again = run_sweep(load_study(path, samples=1, engine="pinocchio"), out, workers=0)
    assert again.ran == 0 and again.reused == 2


# ---------------------------------------------------------------------------------------------- summary and report

def _fake_results(margins_by_param: np.ndarray, status: list[str]):
    """Two joints, rms_error = value of parameter 0 on joint 1 and 0.01 on joint 2; tolerance 1."""
    from ladrc.studies.store import SweepResults

    S = margins_by_param.shape[0]
    rows = []
    for s in range(S):
        for j in (1, 2):
            m = np.full(len(METRIC_NAMES), np.nan)
            if status[s] == "ok":
                m[0] = margins_by_param[s, 0] if j == 1 else 0.01
            rows.append((s, margins_by_param[s], "C", j, m, status[s]))
    info = {"name": "fake", "parameters": [f"p{k}" for k in range(margins_by_param.shape[1])], "grid": [], "controllers": ["C"],
            "tolerance": {"rms_error": [1.0, 1.0]}, "samples": S, "grid_points": 1, "total": S, "seed": 0, "n": 2}
    return SweepResults(info, np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                        np.array([r[2] for r in rows], dtype=object), np.array([r[3] for r in rows]),
                        np.array([r[4] for r in rows]), np.array([r[5] for r in rows], dtype=object),
                        np.array([None] * len(rows), dtype=object))


def test_pass_share_margin_and_influence_follow_their_definitions():
    rng = np.random.default_rng(0)
    values = np.column_stack([np.linspace(0.1, 2.0, 20), rng.random(20)])
    status = ["ok"] * 19 + ["diverged"]
    res = _fake_results(values, status)
    cs = controller_samples(res, "C")
    np.testing.assert_allclose(cs.margin[:19], values[:19, 0])
    assert math.isinf(cs.margin[19])
    assert cs.passed.sum() == int((values[:19, 0] <= 1.0).sum())
    inf = influence(cs)
    assert inf[0] == pytest.approx(1.0)
    from ladrc.studies.summary import _rank

    np.testing.assert_array_equal(_rank(np.array([3.0, 1.0, np.inf, 1.0, 2.0])), [4.0, 1.5, 5.0, 1.5, 3.0])
    from ladrc.studies.summary import quantity_bins

    assert np.bincount(quantity_bins(rng.random(1000))).tolist() == [100] * 10
    assert quantity_bins(np.array([5.0, 10.0, 5.0, 20.0])).tolist() == [0, 1, 0, 2]   # a grid: its values
    # a non-monotonic effect (failing at both ends) is seen; no effect gives about 0
    u = rng.random(2000)
    fake = _fake_results(np.column_stack([np.where((u < 0.2) | (u > 0.8), 2.0, 0.5), u, rng.random(2000)]),
                         ["ok"] * 2000)
    inf3 = influence(controller_samples(fake, "C"))
    assert inf3[0] == pytest.approx(1.0) and inf3[1] > 0.9 and inf3[2] < 0.12
    rows = summarize(res)
    whole = [r for r in rows if r.joint is None][0]
    assert whole.pass_share == pytest.approx(cs.passed.mean()) and whole.diverged_share == pytest.approx(0.05)
    j1 = [r for r in rows if r.joint == 1][0]
    assert j1.percentiles["rms_error"][0] == pytest.approx(np.median(values[:19, 0]))
    assert [r for r in rows if r.joint == 2][0].pass_share == pytest.approx(0.95)


@pytest.mark.slow
def test_sweep_report_redraws_table_and_figures_from_saved_results(tmp_path, capsys):
    from ladrc.cli.sweep import main

    path = _study_file(tmp_path, SWEEP.replace("samples = 6", "samples = 3"))
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--workers", "0"]) == 0
    first = capsys.readouterr().out
    assert "6 samples in" in first and "samples/s" in first and "rms_error" in first
    names = {"results.sqlite", "study.toml", "summary.md", "sweep_distributions.png", "sweep_pass_fail_map.png",
             "sweep_pass_share.png"}
    assert names <= {p.name for p in out.iterdir()}
    for p in out.glob("*.png"):
        p.unlink()
    assert main(["sweep-report", str(out)]) == 0
    again = capsys.readouterr().out
    assert names <= {p.name for p in out.iterdir()}

    def table(text: str) -> str:  # the summary table: from its header line to the percentiles note
        text = "\n" + text
        return text[text.index("\ncontroller"):text.index("Percentiles")]

    assert table(again) == table(first)
    # and the command reruns nothing
    assert main(["sweep", str(path), "--out", str(out), "--workers", "0", "--no-plots"]) == 0
    assert "nothing to run" in capsys.readouterr().out
    assert main(["sweep-report", str(tmp_path)]) == 2


# ---------------------------------------------------------------------------------------------- engine, tuning

def test_engine_choice_is_passed_to_run_setup(monkeypatch):
    seen = []

    def fake(setup, *, controllers=None, on_divergence="return", progress=None, engine="pinocchio"):
        seen.append(engine)
        return {controllers[0]: "result"}

    monkeypatch.setattr(sweep_mod, "run_setup", fake)
    run, name = engine_runner("auto")
    assert name == "compiled" and run(None, "LADRC") == "result" and seen == ["compiled"]
    run, name = engine_runner("pinocchio")
    assert name == "pinocchio" and run(None, "PID") == "result" and seen[-1] == "pinocchio"
    run, name = engine_runner("compiled")
    assert name == "compiled" and run(None, "PID") == "result" and seen[-1] == "compiled"
    with pytest.raises(StudyError, match="engine: expected one of 'auto', 'compiled', 'pinocchio', got 'numba'"):
        engine_runner("numba")


def test_the_compiled_engine_gives_the_pinocchio_results_to_rounding(tmp_path):
    pytest.importorskip("numba")
    try:
        run, name = engine_runner("compiled")
    except StudyError:
        pytest.skip("no compiled engine in this installation")
    study = _study(tmp_path, samples=1, engine="pinocchio")
    pin_runs = run_samples(study, [0, 1])
    fast = run_samples(load_study(_study_file(tmp_path), samples=1, engine="compiled"), [0, 1])
    for a, b in zip(pin_runs, fast):
        assert (a.sample, a.controller, a.status) == (b.sample, b.controller, b.status)
        np.testing.assert_allclose(b.metrics, a.metrics, rtol=1e-6, atol=1e-9)
