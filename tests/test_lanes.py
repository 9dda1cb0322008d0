"""The batch kernel (:mod:`ladrc.compiled.lanes_kernel`) gives, lane for lane, what the single-run kernel gives.

* The lane functions are generated from the single-run source (:mod:`ladrc.compiled.lanes`): the stored
  module is what the generator writes today, and each lane of a lane function equals the scalar
  function on that sample, bit for bit.
* Whole runs: every study variable (payload, viscous and Coulomb friction, a flexible joint's
  stiffness, link masses, b0 scale, LADRC and PID gains, with a gain grid whose high value diverges)
  under an encoder, noise, a delay and torque limits; every logged field of every lane equals the
  single run's bit for bit up to the divergence, and a diverged lane reports the single run's
  time, joint and speed.
* A study's outcomes (status, metrics) through the lanes equal those of one sample after another.
"""

from __future__ import annotations

import numpy as np
import pytest

from ladrc.compiled import lanes, lanes_pack
from ladrc.compiled.layout import LANES
from ladrc.studies import batch
from ladrc.studies.sweep import sample_table, study_from_text

STUDY = """
duration = 0.3
[robot.joints]
motor_inertia = 2e-4
gear_ratio = 160
torque_limit = 5000.0
[sensors]
encoder_counts = 65536
noise_std = 1e-5
delay_samples = 1
[simulation]
max_speed = 4.0
[sweep]
scenario = "paper-tracking"
samples = 16
seed = 5
controllers = ["LADRC", "LADRC-FF", "PID"]
tolerance = { rms_error = 0.2 }
[sweep.vary]
"robot.payload_mass" = { dist = "uniform", low = 0.0, high = 3.0 }
"robot.viscous_friction" = { dist = "uniform", low = 0.5, high = 1.5, scale = true }
"robot.joints.coulomb_friction" = { dist = "uniform", low = 0.0, high = 2.0 }
"robot.joints.stiffness[2]" = { dist = "uniform", low = 3e4, high = 5e4 }
"robot.link_mass" = { dist = "normal", mean = 1.0, std = 0.05, low = 0.85, high = 1.15, scale = true }
"controllers.*.b0_scale" = { dist = "lognormal", median = 1.0, sigma = 0.35, low = 0.4, high = 2.5 }
"controllers.PID.kp" = { dist = "uniform", low = 0.8, high = 1.2, scale = true }
"controllers.LADRC.wo_ratio" = { dist = "uniform", low = 3.0, high = 6.0 }
"controllers.LADRC.wc[1]" = { grid = [70.0, 4000.0] }
"""


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    folder = tmp_path_factory.mktemp("lanes")
    return study_from_text(STUDY, str(folder / "study.toml"), folder)


def test_the_stored_lane_module_is_what_the_generator_writes():
    assert lanes.GENERATED.read_text() == lanes.generate(), "run: python -m ladrc.compiled.lanes"


def _lane_call(fn, *arrays):
    """``fn`` on arrays whose last axis is the lanes (flattened as the lane functions take them)."""
    flat = [np.ascontiguousarray(a).reshape(-1) if isinstance(a, np.ndarray) else a for a in arrays]
    fn(*flat)
    return flat


@pytest.mark.parametrize("arm", ["paper-arm", *(pytest.param(a, marks=pytest.mark.slow) for a in
                                                ("ur10.urdf", "xarm7.urdf", "chain12.urdf", "z1.urdf", "slider.urdf"))])
def test_lane_dynamics_equal_the_scalar_functions_bit_for_bit(arm):
    """On the paper arm and on test arms of 6, 7 and 12 joints with other axes (published UR10, xArm7
    and Z1; a 12-joint chain) and one with two prismatic joints."""
    from pathlib import Path

    from ladrc.compiled import _lanes_generated as G
    from ladrc.compiled import dynamics as D
    from ladrc.compiled.kernel import _stage_angles
    from ladrc.compiled.model import PRISMATIC, WS_COLS, chain_array, chain_from_pinocchio
    from ladrc.robot import load_builtin, load_urdf

    rng = np.random.default_rng(7)
    robot = load_builtin(arm) if arm == "paper-arm" else load_urdf(Path(__file__).parent / "data" / arm)
    c0 = chain_array(chain_from_pinocchio(robot.model))
    n = c0.shape[0] - 1
    cols = np.arange(c0.shape[1])
    inertial = (cols >= 12) & (cols != PRISMATIC)  # mass, centre of mass, inertia, armature: varied per lane
    chains = np.stack([c0 * (1 + 0.1 * rng.standard_normal(c0.shape) * inertial) for _ in range(LANES)], axis=-1)
    q, v, tau = (rng.standard_normal((n, LANES)) for _ in range(3))
    v[0, 3] = 400.0  # an increment too large for the stage-angle series in one lane
    ws = np.zeros((n, WS_COLS, LANES))
    regs = np.zeros(G.ABA_AT_ANGLES_REGS * LANES)
    out = np.zeros((n, LANES))
    flat = _lane_call(G.set_angles_lanes, q, ws, regs)
    ws_l = flat[1]
    flat = _lane_call(G.aba_at_angles_lanes, chains, v, tau, ws_l.reshape(n, WS_COLS, LANES), out, regs)
    qdd = flat[4].reshape(n, LANES)
    cb, sb = np.cos(q), np.sin(q)
    flat = _lane_call(G._stage_angles_lanes, cb, sb, 1e-3, v, q + 1e-3 * v, np.zeros((n, WS_COLS, LANES)), regs)
    stage = flat[5].reshape(n, WS_COLS, LANES)
    for lane in range(LANES):
        ws1 = np.zeros((n, WS_COLS))
        D.set_angles(q[:, lane].copy(), ws1)
        o = np.zeros(n)
        D.aba_at_angles(np.ascontiguousarray(chains[:, :, lane]), v[:, lane].copy(), tau[:, lane].copy(), ws1, o)
        assert np.array_equal(o, qdd[:, lane])
        ws2 = np.zeros((n, WS_COLS))
        _stage_angles(cb[:, lane].copy(), sb[:, lane].copy(), 1e-3, v[:, lane].copy(), q[:, lane] + 1e-3 * v[:, lane],
                      ws2)
        assert np.array_equal(ws2, stage[:, :, lane])


@pytest.mark.slow  # over a second (its compile, or a bounded fresh process)
@pytest.mark.parametrize("motor_side", [False, True])
def test_lane_rhs_equals_the_scalar_rhs_bit_for_bit(motor_side):
    """The plant's right-hand side (``simulation/plant.py: plant_derivative``: friction, drives, ABA), as
    the batch kernel runs it on lane rows (the ABA's lane version as its ``forward``) and as the
    single-run kernel runs it, on a plant with rigid and flexible joints, every drive parameter varied
    per lane."""
    from numba import njit

    from ladrc.compiled import _lanes_generated as G
    from ladrc.compiled import dynamics as D
    from ladrc.compiled.kernel import _aba_forward, _rhs
    from ladrc.compiled.lanes_kernel import _aba_lanes_forward
    from ladrc.compiled.model import WS_COLS, chain_array, chain_from_pinocchio
    from ladrc.robot import load_builtin
    from ladrc.simulation.plant import DRIVE_ROWS, FLEXIBLE

    @njit
    def lane_rhs(options, chains, drives, tau, tau_d, q, v, th, w, ws, lin, kq, kv, kth, kw, regs):
        _rhs(_aba_lanes_forward, (chains, ws, regs), options, drives, tau, tau_d, q, v, th, w, lin, kq, kv, kth, kw)

    @njit
    def single_rhs(options, chain, drives, tau, tau_d, q, v, th, w, ws, lin, kq, kv, kth, kw):
        _rhs(_aba_forward, (chain, ws), options, drives, tau, tau_d, q, v, th, w, lin, kq, kv, kth, kw)

    rng = np.random.default_rng(3)
    chain = chain_array(chain_from_pinocchio(load_builtin("paper-arm").model))
    n = chain.shape[0] - 1
    drives = rng.uniform(0.5, 2.0, (DRIVE_ROWS, n, LANES))
    drives[FLEXIBLE] = np.arange(n)[:, None] % 2  # joints 2, 4, 6 flexible
    x = rng.standard_normal((4, n, LANES))  # q, v, theta, w
    tau, tau_d = rng.standard_normal((n, LANES)), rng.standard_normal((n, LANES))
    options = (0.01, False, motor_side, True)
    chains = np.ascontiguousarray(np.repeat(chain[..., None], LANES, axis=-1)).reshape(-1)
    ws = np.zeros(n * WS_COLS * LANES)
    G.set_angles_lanes(x[0].reshape(-1).copy(), ws, np.zeros(0))
    k = np.zeros((4, n * LANES))
    lane_rhs(options, chains, drives.reshape(DRIVE_ROWS, -1).copy(), tau.reshape(-1).copy(), tau_d.reshape(-1).copy(),
             *(r.reshape(-1).copy() for r in x), ws, np.zeros(n * LANES), *k, np.zeros(G.ABA_AT_ANGLES_REGS * LANES))
    assert np.all(k != 0)  # every row written
    for lane in range(LANES):
        xl = [np.ascontiguousarray(r[:, lane]) for r in x]
        ws1 = np.zeros((n, WS_COLS))
        D.set_angles(xl[0], ws1)
        kl = np.zeros((4, n))
        single_rhs(options, chain, np.ascontiguousarray(drives[:, :, lane]), tau[:, lane].copy(),
                   tau_d[:, lane].copy(), *xl, ws1, np.zeros(n), *kl)
        assert np.array_equal(kl, k.reshape(4, n, LANES)[:, :, lane])


def _prepared(study, samples):
    tmpl = batch.template(study)
    values = sample_table(study, samples)
    setups = [batch.sample_setup(study, v, tmpl) for v in values]
    out = {}
    for c in study.controllers:
        chains = [[] for _ in setups]
        out[c] = [batch._prepare_one(s, c, tmpl, ch) for s, ch in zip(setups, chains)]
    return out


FIELDS = ("q", "v", "tau", "q_ref", "theta", "z", "f", "tau_sensor", "tau_cmd")


@pytest.mark.slow  # compiles the batch kernel (~15 s)
def test_every_lane_equals_its_single_run_bit_for_bit_up_to_its_divergence(study):
    from ladrc.compiled.engine import jit_kernels

    closed_loop = jit_kernels().closed_loop
    calls = []

    def counted(*args):
        calls.append(1)
        return batch.lanes_kernel()(*args)

    samples = list(range(study.total))
    lanes_runs = _prepared(study, samples)
    single_runs = _prepared(study, samples)
    diverged = flexible = 0
    for c in study.controllers:
        got = batch.run_lanes(lanes_runs[c], closed_loop, counted, results=True)
        want = batch.run_lanes(single_runs[c], closed_loop, None, results=True)
        for a, b in zip(want, got, strict=True):
            assert (a.diverged, a.diverged_time, a.diverged_joint) == (b.diverged, b.diverged_time, b.diverged_joint)
            diverged += a.diverged is not None
            flexible += a.theta is not None
            assert a.t.shape == b.t.shape
            for f in FIELDS:
                x, y = getattr(a, f), getattr(b, f)
                assert (x is None) == (y is None), f
                if x is not None:
                    np.testing.assert_array_equal(y, x, err_msg=f"{c}.{f}")
    assert len(calls) >= len(study.controllers)  # the lanes did run
    assert diverged >= 1 and flexible >= 1


def test_study_outcomes_through_the_lanes_equal_one_sample_after_another(study):
    from ladrc.compiled.engine import jit_kernels

    closed_loop = jit_kernels().closed_loop
    samples = list(range(study.total))
    values = sample_table(study, samples)
    serial = [o for s, v in zip(samples, values) for o in batch.run_sample(study, s, v, closed_loop)]
    together = batch.run_block(study, samples, values, closed_loop, batch.lanes_kernel())
    assert any(o.status == "diverged" for o in serial) and any(o.status == "ok" for o in serial)
    for a, b in zip(serial, together, strict=True):
        assert (a.sample, a.controller, a.status, a.message, a.values) == \
            (b.sample, b.controller, b.status, b.message, b.values)
        assert np.array_equal(a.metrics, b.metrics, equal_nan=True)


def _rows(folder):
    import sqlite3

    with sqlite3.connect(folder / "results.sqlite") as conn:
        return conn.execute("SELECT * FROM results ORDER BY sample, controller, joint").fetchall()


@pytest.mark.parametrize("workers", [None, 0])
def test_a_sweep_on_the_lanes_records_what_the_single_runs_record(study, tmp_path, monkeypatch, workers):
    from ladrc.studies import runner

    monkeypatch.setattr(runner, "use_lanes", lambda study, samples: False)
    single = runner.run_sweep(study, tmp_path / "single", workers=workers)
    calls = []
    monkeypatch.setattr(runner, "use_lanes", lambda study, samples: calls.append(samples) or True)
    together = runner.run_sweep(study, tmp_path / "lanes", workers=workers)
    assert calls and single.complete and together.complete and together.ran == study.total
    assert _rows(tmp_path / "lanes") == _rows(tmp_path / "single")


def test_a_diverged_lane_neither_warns_nor_touches_the_metrics_of_the_others(study):
    import warnings

    from ladrc.analysis import METRIC_NAMES
    from ladrc.compiled.lanes_pack import METRIC_LOGS, pack

    prepared = _prepared(study, list(range(LANES)))["LADRC"]
    lanes = pack([p[0] for p in prepared], METRIC_LOGS)
    rng = np.random.default_rng(2)
    for a in (lanes[5].q, lanes[5].q_ref, lanes[5].tau):
        a[:] = rng.standard_normal(a.shape)
    want = batch._lane_metrics(prepared[0][1], lanes, np.zeros(LANES, dtype=bool))
    lanes[5].tau.reshape(lanes[5].tau.shape[0], -1, LANES)[:, :, 3] = 1e200  # what a diverging run may log
    diverged = np.zeros(LANES, dtype=bool)
    diverged[3] = True
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = batch._lane_metrics(prepared[0][1], lanes, diverged)
    assert got.shape == (len(METRIC_NAMES), study.n, LANES)
    keep = ~diverged
    assert np.array_equal(got[:, :, keep], want[:, :, keep], equal_nan=True)


@pytest.mark.slow  # over a second (its compile, or a bounded fresh process)
@pytest.mark.parametrize("arm", ["ur10", "xarm7"])
def test_a_published_arm_on_the_lanes_gives_its_single_runs(tmp_path, arm):
    """The UR10 (tests/data, Gepetto example-robot-data) and the 7-joint xArm7 (xarm_ros): LADRC-FF and
    PID on the lanes, the model-aware LADRC on the single-run kernel, every outcome as one sample after
    another."""
    from pathlib import Path

    from ladrc.compiled.engine import jit_kernels

    scenario = Path(__file__).parent / "data" / "scenarios" / f"{arm}_sine.toml"
    text = f"""
duration = 0.3
[simulation]
substeps = 8
[sweep]
scenario = "{scenario.as_posix()}"
samples = {LANES}
seed = 1
controllers = ["LADRC-FF", "LADRC-ID-FF", "PID"]
tolerance = {{ rms_error = 0.2 }}
[sweep.vary]
"robot.viscous_friction" = {{ dist = "uniform", low = 0.5, high = 1.5, scale = true }}
"robot.payload_mass" = {{ dist = "uniform", low = 0.0, high = 5.0 }}
"controllers.*.b0_scale" = {{ dist = "lognormal", median = 1.0, sigma = 0.3, low = 0.4, high = 2.5 }}
"""
    study = study_from_text(text, str(tmp_path / "ur10.toml"), tmp_path)
    samples = list(range(study.total))
    values = sample_table(study, samples)
    closed_loop = jit_kernels().closed_loop
    calls = []

    def counted(*args):
        calls.append(1)
        return batch.lanes_kernel()(*args)

    together = batch.run_block(study, samples, values, closed_loop, counted)
    serial = [o for s, v in zip(samples, values) for o in batch.run_sample(study, s, v, closed_loop)]
    assert len(calls) == 2  # LADRC-FF and PID; the inverse-dynamics LADRC has no lane version
    # (on the xArm7 the searched PID diverges on 5 of these 16 varied arms: those outcomes compared too)
    assert sum(o.status == "ok" for o in serial) >= 0.8 * len(serial)
    for a, b in zip(serial, together, strict=True):
        assert (a.sample, a.controller, a.status, a.message) == (b.sample, b.controller, b.status, b.message)
        assert np.array_equal(a.metrics, b.metrics, equal_nan=True)


ROTOR_SCENARIO = """
name = "rotor-{kind}"
duration = 0.4
sample_time = 0.001
[robot]
urdf = "{urdf}"
[robot.joints]
coulomb_friction = 0.05
[reference]
kind = "{kind}"
{reference}
[controllers.LADRC]
type = "ladrc"
wc = 20
wo_ratio = 5
b0 = 20.0
[controllers.PID]
type = "pid"
kp = 20.0
ki = 2.0
kd = 2.0
"""


@pytest.mark.parametrize("arm,kind", [("paper", "step"), ("rotor", "sine"), ("rotor", "step")])
def test_steps_take_the_logged_rows_and_one_joint_the_single_runs(tmp_path, arm, kind):
    """The metrics of a lane call are summed in the kernel except for a step reference (settling time
    and overshoot need the whole response: the logged rows); a one-joint arm does not go to the lanes
    at all (NumPy sums a one-column table pairwise, so its lanes' metrics would differ in the last
    bits). Every outcome equal to the single runs', bit for bit."""
    from pathlib import Path

    from ladrc.compiled.engine import jit_kernels

    reference = "amplitude = 0.3\nomega = 3.0" if kind == "sine" else "value = 0.4"
    if arm == "rotor":
        urdf = (Path(__file__).parent / "data" / "rotor.urdf").resolve().as_posix()
        base = tmp_path / "rotor.toml"
        base.write_text(ROTOR_SCENARIO.format(kind=kind, urdf=urdf, reference=reference))
        scenario, vary = base.as_posix(), '"robot.joints.coulomb_friction" = { dist = "uniform", low = 0.0, high = 0.2 }'
    else:
        scenario, vary = "paper-disturbance", '"robot.payload_mass" = { dist = "uniform", low = 0.0, high = 3.0 }'
    text = f"""
duration = 0.4
[sweep]
scenario = "{scenario}"
samples = {LANES}
seed = 4
tolerance = {{ rms_error = 0.2 }}
[sweep.vary]
{vary}
"controllers.*.b0_scale" = {{ dist = "lognormal", median = 1.0, sigma = 0.3, low = 0.4, high = 2.5 }}
"""
    study = study_from_text(text, str(tmp_path / "study.toml"), tmp_path)
    samples = list(range(study.total))
    values = sample_table(study, samples)
    closed_loop = jit_kernels().closed_loop
    calls = []

    def counted(*args):
        calls.append(args[7].shape[0])  # the sums' rows
        return batch.lanes_kernel()(*args)

    together = batch.run_block(study, samples, values, closed_loop, counted)
    serial = [o for s, v in zip(samples, values) for o in batch.run_sample(study, s, v, closed_loop)]
    if arm == "rotor":
        assert not calls
        prepared = _prepared(study, [0])["LADRC"][0]
        assert "one joint" in lanes_pack.unsupported_lane_reason(prepared[0])
    else:
        assert calls and not any(calls)  # lanes, no sums
    assert sum(o.status == "ok" for o in serial) >= 0.8 * len(serial)
    for a, b in zip(serial, together, strict=True):
        assert (a.sample, a.controller, a.status, a.message) == (b.sample, b.controller, b.status, b.message)
        assert np.array_equal(a.metrics, b.metrics, equal_nan=True)


def test_threads_give_each_chunk_in_sample_then_controller_order(study):
    """With the lanes, a block's controllers are separate tasks on the threads (its samples built once):
    each chunk still comes back whole, samples in order and the study's controllers within each."""
    from ladrc.compiled.engine import jit_kernels

    samples = list(range(study.total))
    values = sample_table(study, samples)
    want = batch.run_block(study, samples, values, jit_kernels().closed_loop, batch.lanes_kernel())
    parts = list(batch.iter_chunks(study, samples, values, threads=2, chunk_size=LANES // 2, lanes=True))
    assert [count for _, count in parts] == [LANES // 2] * (study.total // (LANES // 2))
    got = [o for part, _ in parts for o in part]
    assert [(o.sample, o.controller) for o in got] == [(s, c) for s in samples for c in study.controllers]
    for a, b in zip(want, got, strict=True):
        assert (a.sample, a.controller, a.status, a.message) == (b.sample, b.controller, b.status, b.message)
        assert np.array_equal(a.metrics, b.metrics, equal_nan=True)
