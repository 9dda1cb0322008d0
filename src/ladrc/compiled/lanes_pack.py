"""Single-run kernel arguments to and from the batch kernel's lane layout (:mod:`.lanes_kernel`).

:func:`pack` takes up to :data:`~.layout.LANES` argument tuples of :func:`.simulate.prepare` and
interleaves their per-joint arrays, joint ``j`` of lane ``l`` at ``j · LANES + l`` (the chain's entries
likewise, lane innermost); a chunk of fewer samples is padded with copies of its last one. Tables the
runs share (the very same array: reference, disturbance, noise) stay shared; the kernel spreads each
row over the lanes. :func:`unpack` copies the lanes' logs and final controller state back into the
runs' own arrays, so that :func:`.simulate.finish` and :func:`.simulate.restore_controller` treat a
lane like a single run. :func:`lane_key` says which runs can share a call. :func:`sums_metrics` turns the
sums a study's call accumulates in the kernel into the metrics.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .layout import LANES, ControllerArrays, Inputs, Logs, PlantArrays, RunSpec, SensorArrays


def _interleave(arrays: Sequence[np.ndarray]) -> np.ndarray:
    """Arrays of one shape ``s + (n,)`` as one of shape ``s + (n · LANES,)``, lane innermost (padded
    with the last array)."""
    arrs = list(arrays) + [arrays[-1]] * (LANES - len(arrays))
    a = np.stack(arrs, axis=-1)
    return np.ascontiguousarray(a.reshape(a.shape[:-2] + (a.shape[-2] * LANES,)))


def _shared_or_interleaved(arrays: Sequence[np.ndarray]) -> np.ndarray:
    first = arrays[0]
    if all(a is first for a in arrays) or first.shape[0] == 0:
        return first
    return _interleave(arrays)


def unsupported_lane_reason(args: tuple) -> str | None:
    """Why these single-run arguments cannot run in a lane (``None``: they can)."""
    ctrl = args[1]
    if args[4].x0.shape[1] == 1:
        return ("one joint (NumPy sums a one-column table pairwise and a wider one row by row, so the lanes' "
                "metrics would differ from the single run's in the last bits)")
    if ctrl.nominal.shape[0] > 1:  # it carries its nominal arm (a LADRC with a model or a scheduled b0)
        return "a controller that evaluates its nominal model (its model's dynamics have no lane version)"
    return None


def lane_key(args: tuple) -> tuple:
    """What the runs of one batch-kernel call must have in common: every scalar and every array shape
    of their arguments, and which tables they share."""
    plant, ctrl, sensor, inputs, run, logs = args
    return (plant.chain.shape, plant.drives.shape, plant.eps, plant.viscous_only, plant.motor_side, plant.any_flex,
            ctrl.code, ctrl.params.shape, ctrl.limited, ctrl.state0.shape,
            sensor.q_step, sensor.noise_std, sensor.delay, sensor.noise.shape, sensor.measure, sensor.second_step,
            sensor.second_noise_std, sensor.a, inputs.ref.shape, inputs.dist_const, inputs.dist.shape,
            run.h, run.steps, run.substeps, run.max_speed, run.decimate,
            tuple(a.shape for a in logs))


#: The logs a study's metrics need (:func:`ladrc.analysis.compute_metrics`); :func:`pack` with
#: ``logs=METRIC_LOGS`` leaves the others out (with ``logs=()``: no log has rows, the kernel sums).
METRIC_LOGS = ("q_ref", "q", "tau")


def sums_supported(reference_kind: str) -> bool:
    """Whether the kernel's sums (:data:`.lanes_kernel.SUMS_ROWS`) give a lane's metrics: not for a step
    reference (its settling time and overshoot need the whole response)."""
    return reference_kind != "step"


def sums_metrics(sums: np.ndarray, rows: int) -> np.ndarray:
    """The metrics (:data:`ladrc.analysis.METRIC_NAMES` order, shape (len(METRIC_NAMES), n · LANES)) of
    lanes whose kernel call accumulated ``sums`` (shape (SUMS_ROWS, n · LANES)) over ``rows`` logged
    rows: what :func:`~ladrc.analysis.compute_metrics` gives on their logs, bit for bit (it reduces
    over the rows of a table of two or more columns row after row, as the kernel sums: a lane has
    two joints or more, :func:`unsupported_lane_reason`; ``tests/test_lanes.py``)."""
    from ..analysis.metrics import METRIC_NAMES, steady_state_rows
    from .lanes_kernel import MAX_E, MAX_TAU, SUM_E2, SUM_IAE, SUM_TAIL, SUM_TAU2

    out = {"rms_error": np.sqrt(sums[SUM_E2] / rows), "max_error": sums[MAX_E],
           "iae": sums[SUM_IAE] if rows > 1 else np.zeros(sums.shape[1]),
           "steady_state_error": sums[SUM_TAIL] / steady_state_rows(rows),
           "settling_time": np.full(sums.shape[1], np.nan), "overshoot_pct": np.full(sums.shape[1], np.nan),
           "max_torque": sums[MAX_TAU], "rms_torque": np.sqrt(sums[SUM_TAU2] / rows)}
    return np.array([out[k] for k in METRIC_NAMES], dtype=float)


def pack(runs: Sequence[tuple], logs: Sequence[str] | None = None) -> tuple:
    """The batch kernel's arguments (:func:`.lanes_kernel.closed_loop_lanes`, without ``status``,
    ``sums`` and ``tail_from``) for 1 to LANES runs with one :func:`lane_key`; the kernel logs the fields
    named in ``logs`` (default: every field the runs log; ``q_ref``, ``q`` and ``tau`` all or none)."""
    if not 1 <= len(runs) <= LANES:
        raise ValueError(f"pack: 1 to {LANES} runs, got {len(runs)}")
    key = lane_key(runs[0])
    for r in runs[1:]:
        if lane_key(r) != key:
            raise ValueError("pack: the runs differ in a quantity the lanes share (lane_key)")
    for r in runs:
        reason = unsupported_lane_reason(r)
        if reason is not None:
            raise ValueError(f"pack: {reason}")
    plants, ctrls, sensors, inputs, specs, run_logs = zip(*runs)
    p0, c0, s0, i0, r0 = plants[0], ctrls[0], sensors[0], inputs[0], specs[0]
    chain = np.ascontiguousarray(np.stack(list(p.chain for p in plants) + [plants[-1].chain] * (LANES - len(runs)),
                                          axis=-1).reshape(-1))
    plant = PlantArrays(chain, _interleave([p.drives for p in plants]), p0.eps, p0.viscous_only, p0.motor_side,
                        p0.any_flex)
    state0 = _interleave([c.state0 for c in ctrls])
    ctrl = ControllerArrays(c0.code, _interleave([c.params for c in ctrls]), _interleave([c.limits for c in ctrls]),
                            c0.limited, state0, np.zeros_like(state0), np.zeros(state0.shape[1]),
                            np.zeros(state0.shape[1]), c0.nominal, c0.nominal_viscous, np.zeros(state0.shape[1]))
    sensor = s0._replace(noise=_shared_or_interleaved([s.noise for s in sensors]),
                         p0=_interleave([s.p0 for s in sensors]))
    inp = Inputs(_shared_or_interleaved([i.ref for i in inputs]), i0.dist_const,
                 _shared_or_interleaved([i.dist for i in inputs]))
    run = r0._replace(x0=_interleave([r.x0 for r in specs]))
    keep = set(Logs._fields if logs is None else logs)
    if keep and not keep >= set(METRIC_LOGS):
        raise ValueError(f"pack: the logs {sorted(METRIC_LOGS)} go together (or none), got {sorted(keep)}")
    lane_logs = Logs(*(np.empty(((a.shape[0] if f in keep else 0),) + a.shape[1:-1] + (a.shape[-1] * LANES,))
                       for f, a in zip(Logs._fields, run_logs[0])))
    return plant, ctrl, sensor, inp, run, lane_logs


def lane_outcome(status: np.ndarray, lane: int) -> tuple:
    """Lane ``lane``'s row of the kernel's ``status`` as the single-run kernel's outcome tuple
    (:class:`.layout.Outcome`: status, samples, joint, speed, finite)."""
    from .lanes_kernel import FINITE, JOINT, SAMPLES, SPEED, STATUS

    st = status[lane]
    return int(st[STATUS]), int(st[SAMPLES]), int(st[JOINT]), float(st[SPEED]), bool(st[FINITE])


def _lane(a: np.ndarray, lane: int) -> np.ndarray:
    """Lane ``lane`` of an interleaved array (shape ``s + (n · LANES,)`` → ``s + (n,)``)."""
    return a.reshape(a.shape[:-1] + (a.shape[-1] // LANES, LANES))[..., lane]


def unpack(lanes: tuple, runs: Sequence[tuple]) -> None:
    """Copy each lane's logs and its controller's final state into the arrays of ``runs[lane]`` (a
    lane that diverged: its rows after the divergence and its state are not the single run's; the
    caller keeps only the rows up to the divergence, :func:`.simulate.finish`)."""
    lane_logs, ctrl = lanes[5], lanes[1]
    for lane, run in enumerate(runs):
        for mine, theirs in zip(run[5], lane_logs):
            if mine.shape[0]:
                mine[:] = _lane(theirs, lane)
        c = run[1]
        c.state[:] = _lane(ctrl.state, lane)
        c.tau[:] = _lane(ctrl.tau, lane)
        c.tau_cmd[:] = _lane(ctrl.tau_cmd, lane)
