"""The result of one closed-loop simulation, and its CSV form."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


def time_text(time: float) -> str:
    """A time of a run for messages, reports and figures (s): 6 significant digits, e.g. ``"0.783"``.

    The one formatting of :attr:`SimulationResult.diverged_time` wherever it is shown (the
    divergence message, the CLI, report.md, the figures), so that they agree to the digit.
    """
    return f"{float(time):.6g}"


@dataclass
class SimulationResult:
    """Logged samples of one controller on one plant, one row per controller sample.

    Attributes
    ----------
    controller : str
        Controller name (the scenario table name, e.g. ``"LADRC"``).
    kind : str
        Controller type: a registered type's name (``"ladrc"``, ``"pid"``; :mod:`ladrc.controllers.registry`),
        or the class name of an unregistered controller.
    t : ndarray, shape (N,), s
        Sample times, from 0.
    q_ref : ndarray, shape (N, n), rad
    q : ndarray, shape (N, n), rad
        True joint angles at the samples.
    v : ndarray, shape (N, n), rad/s
    tau : ndarray, shape (N, n), N·m
        Torque applied (held) from each sample to the next.
    z : ndarray, shape (N, 3, n) or None
        LADRC observer state after each update (``z1`` rad, ``z2`` rad/s, ``z3`` rad/s²).
    f : ndarray, shape (N, n) or None, rad/s²
        LADRC only: the true total disturbance ``q̈ - b0·tau`` at each sample.
    b0 : ndarray, shape (n,) or None
        LADRC nominal input gains used.
    reference_kind : str
        ``"step"``, ``"sine"`` or ``"csv"`` (metrics use it for settling/overshoot).
    diverged : str or None
        ``None`` for a complete run, else the divergence message; the arrays then
        hold the rows simulated before it.
    tau_cmd : ndarray, shape (N, n) or None, N·m
        The controller's command before its torque limits (when it has limits).
    theta : ndarray, shape (N, n) or None, rad
        Motor angles, link side (plants with flexible joints).
    tau_sensor : ndarray, shape (N, n) or None, N·m
        Joint torque sensor reading (plants with flexible joints).
    substeps : int
        RK4 steps per controller sample used.
    diverged_time : float or None, s
        When the run diverged: the time of the first state found out of bounds.
    diverged_joint : int or None
        When the run diverged: the 1-based joint.
    decimate : int
        Every ``decimate``-th controller sample is logged (1: all).
    tau_model : ndarray, shape (N, n) or None, N·m
        LADRC with a model: the model torque of each sample (``k`` or ``n̂``, ``docs/controllers.md``).
    """

    controller: str
    kind: str
    t: np.ndarray
    q_ref: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    z: np.ndarray | None = None
    f: np.ndarray | None = None
    b0: np.ndarray | None = None
    reference_kind: str = "step"
    diverged: str | None = None
    tau_cmd: np.ndarray | None = None
    theta: np.ndarray | None = None
    tau_sensor: np.ndarray | None = None
    substeps: int = 1
    diverged_time: float | None = None
    diverged_joint: int | None = None
    decimate: int = 1
    tau_model: np.ndarray | None = None

    @classmethod
    def allocate(cls, controller: str, kind: str, t: np.ndarray, n: int, *, observer: bool, limited: bool,
                 flexible: bool, b0: np.ndarray | None, reference_kind: str, substeps: int,
                 decimate: int = 1, modeled: bool = False) -> "SimulationResult":
        """A result with uninitialized arrays for the samples at times ``t`` (shape (N,), s), the fields
        present as the run needs them: ``z, f, b0`` for an observer, ``tau_cmd`` under limits,
        ``theta, tau_sensor`` with flexible joints. Both engines fill it."""
        rows = t.size
        empty = lambda: np.empty((rows, n))  # noqa: E731
        return cls(controller=controller, kind=kind, t=t, q_ref=empty(), q=empty(), v=empty(), tau=empty(),
                   z=np.empty((rows, 3, n)) if observer else None, f=empty() if observer else None,
                   b0=None if b0 is None else np.array(b0, dtype=float), reference_kind=reference_kind,
                   tau_cmd=empty() if limited else None, theta=empty() if flexible else None,
                   tau_sensor=empty() if flexible else None, substeps=substeps, decimate=decimate,
                   tau_model=empty() if modeled else None)

    def log_row(self, i: int, q_ref: np.ndarray, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> None:
        """Copy one sample's ``q_ref, q, v, tau`` (shape (n,)) into row ``i``."""
        self.q_ref[i] = q_ref
        self.q[i] = q
        self.v[i] = v
        self.tau[i] = tau

    def diverge(self, rows: int, name: str, time: float, joint: int, speed: float, finite: bool,
                max_speed: float) -> "SimulationResult":
        """Mark this result diverged at ``time`` (s) on 1-based ``joint`` and return the first ``rows``
        rows as the partial result (its ``diverged`` message names the time and the joint)."""
        what = "non-finite state" if not finite else f"|v| = {speed:.3g} rad/s > max_speed {max_speed:g}"
        self.diverged = f"{name}: simulation diverged at t = {time_text(time)} s, joint {joint}: {what}"
        self.diverged_time = float(time)
        self.diverged_joint = int(joint)
        return self.truncated(rows)

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.q.shape[1]

    def truncated(self, rows: int) -> "SimulationResult":
        """A copy holding only the first ``rows`` samples."""
        cut = lambda a: None if a is None else a[:rows].copy()  # noqa: E731
        return SimulationResult(self.controller, self.kind, cut(self.t), cut(self.q_ref), cut(self.q),
                                cut(self.v), cut(self.tau), cut(self.z), cut(self.f),
                                None if self.b0 is None else self.b0.copy(), self.reference_kind, self.diverged,
                                cut(self.tau_cmd), cut(self.theta), cut(self.tau_sensor), self.substeps,
                                self.diverged_time, self.diverged_joint, self.decimate, cut(self.tau_model))

    def columns(self) -> tuple[list[str], np.ndarray]:
        """CSV column names and the matching (N, columns) table.

        Columns: ``t``, then ``q_ref_j, q_j, v_j, tau_j`` for j = 1..n; then, when
        present, ``tau_cmd_j`` (command before limits), ``theta_j`` and
        ``tau_sensor_j`` (flexible joints), ``tau_model_j`` (LADRC with a model); and for LADRC
        ``z1_j, z2_j, z3_j`` and ``f_j``.
        """
        n = self.n
        names = ["t"]
        blocks = [self.t[:, None]]
        for label, arr in (("q_ref", self.q_ref), ("q", self.q), ("v", self.v), ("tau", self.tau),
                           ("tau_cmd", self.tau_cmd), ("theta", self.theta), ("tau_sensor", self.tau_sensor),
                           ("tau_model", self.tau_model)):
            if arr is None:
                continue
            names += [f"{label}_{j}" for j in range(1, n + 1)]
            blocks.append(arr)
        if self.z is not None:
            for i in range(3):
                names += [f"z{i + 1}_{j}" for j in range(1, n + 1)]
                blocks.append(self.z[:, i, :])
        if self.f is not None:
            names += [f"f_{j}" for j in range(1, n + 1)]
            blocks.append(self.f)
        return names, np.hstack(blocks)

    def to_csv(self, path: str | Path) -> None:
        """Write the samples as CSV (header :meth:`columns`); every number in its shortest round-trip
        form, so it reads back as the same double (:func:`.csvio.write_table`; Parquet there too)."""
        from .csvio import write_table

        write_table(path, *self.columns(), "csv")
