"""The exported C against the Python controller: exactness on a recorded trajectory, and its speed.

:func:`verify_c` runs the Python controller in closed loop (the Pinocchio engine) for the first
:data:`VERIFY_SECONDS` of a scenario, recording exactly what the simulator fed it (angles after the
sensor's noise, quantization and delay; the reference) and what it returned; compiles the generated
module (:func:`ladrc.export.c_module_for`, ``double``) with a replay driver (``gcc -std=c99 -O2
-ffp-contract=off``: no fused multiply-add, so the C performs the Python's operations in its order);
replays the inputs and compares the torques. The criterion (as ``tests/test_export_c.py``): bit for
bit, or, for a controller that evaluates a model (``model != "none"`` or ``b0 = "scheduled"``: the C
module evaluates it with its generated RNEA/CRBA where Python calls Pinocchio), within
:data:`MODEL_RTOL` of the joint's full-scale torque.

The driver then times :data:`TIMING_PASSES` passes over the recorded inputs (``clock_gettime
(CLOCK_MONOTONIC)`` around each pass, inputs in memory, the fastest pass kept): nanoseconds per
sample, and cycles at the CPU's nominal frequency (the ``@ x.xxGHz`` of ``/proc/cpuinfo``'s model
name), or where the model name has none at the ``cpu MHz`` it reports (the current clock: said so).
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Seconds of the scenario recorded for the comparison (or its whole duration, if shorter).
VERIFY_SECONDS = 0.5
#: Allowed error relative to full scale where the C evaluates the controller's model.
MODEL_RTOL = 1e-12
#: Timed passes over the recorded inputs.
TIMING_PASSES = 20
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off")

_DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "{p}.h"
#define NJ {P}_NJ

int main(int argc, char **argv)
{{
    FILE *in, *out;
    double head[1 + 2 * NJ], *x, best = -1.0;
    long rows, k;
    double tau[NJ];
    {p}_state s;
    int pass, passes;
    struct timespec a, b;
    if (argc != 4 || (in = fopen(argv[1], "rb")) == NULL || (out = fopen(argv[2], "wb")) == NULL) return 2;
    passes = atoi(argv[3]);
    if (fread(head, sizeof(double), 1 + 2 * NJ, in) != 1 + 2 * NJ) return 3;
    rows = (long)head[0];
    x = (double *)malloc(sizeof(double) * (size_t)(4 * NJ * rows));
    if (x == NULL || fread(x, sizeof(double), (size_t)(4 * NJ * rows), in) != (size_t)(4 * NJ * rows)) return 4;
    {p}_reset(&s, head + 1, head + 1 + NJ);
    for (k = 0; k < rows; ++k) {{
        double *r = x + 4 * NJ * k;
        {p}_step(&s, r, r + NJ, r + 2 * NJ, r + 3 * NJ, tau);
        fwrite(tau, sizeof(double), NJ, out);
    }}
    for (pass = 0; pass < passes; ++pass) {{
        double ns;
        {p}_reset(&s, head + 1, head + 1 + NJ);
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (k = 0; k < rows; ++k) {{
            double *r = x + 4 * NJ * k;
            {p}_step(&s, r, r + NJ, r + 2 * NJ, r + 3 * NJ, tau);
        }}
        clock_gettime(CLOCK_MONOTONIC, &b);
        ns = (double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec);
        if (best < 0 || ns < best) best = ns;
    }}
    fprintf(stdout, "%.17g %.17g\n", best, tau[0]);
    fclose(in);
    fclose(out);
    free(x);
    return 0;
}}
"""


@dataclass(frozen=True)
class CCheck:
    """The exported C of one controller, checked.

    Attributes
    ----------
    exact : bool
        The criterion held (:attr:`criterion`).
    criterion : str
        ``"bit for bit"`` or ``"within 1e-12 of full scale (model evaluated in C)"``.
    max_error : float
        Largest ``|tau_C - tau_py|`` over the joint's full-scale torque (0 when bit for bit).
    samples : int
        Samples compared.
    ns_per_sample : float
        Fastest pass's time per sample (ns), ``nan`` when not compiled.
    cycles_per_sample : float
        ``ns_per_sample × frequency``, ``nan`` without a frequency.
    frequency_ghz : float
        The frequency used (GHz), ``nan`` if none.
    frequency_source : str
        Where the frequency comes from (``"nominal (model name)"``, ``"cpu MHz (current clock)"``, ``"none"``).
    reason : str or None
        Why it could not be checked (no C compiler, the emitter refused the controller), else ``None``.
    """

    exact: bool
    criterion: str
    max_error: float
    samples: int
    ns_per_sample: float
    cycles_per_sample: float
    frequency_ghz: float
    frequency_source: str
    reason: str | None = None

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def cpu_frequency() -> tuple[float, str]:
    """The CPU's frequency (GHz) and where it came from: the nominal ``@ x.xxGHz`` of ``/proc/cpuinfo``'s
    model name, else its ``cpu MHz`` (the current clock), else ``(nan, "none")``."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return math.nan, "none"
    m = re.search(r"^model name\s*:.*@\s*([0-9.]+)\s*GHz", text, re.M)
    if m:
        return float(m.group(1)), "nominal (model name)"
    m = re.search(r"^cpu MHz\s*:\s*([0-9.]+)", text, re.M)
    if m:
        return float(m.group(1)) / 1e3, "cpu MHz (current clock)"
    return math.nan, "none"


class Recorder:
    """A controller wrapper recording what the simulator fed it and what it returned."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.inputs: list[np.ndarray] = []
        self.tau: list[np.ndarray] = []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def reset(self, q0, v0) -> None:
        self.q0, self.v0 = np.array(q0, dtype=float), np.array(v0, dtype=float)
        self.inner.reset(q0, v0)

    def update(self, t, q, q_ref, v_ref, a_ref):
        tau = self.inner.update(t, q, q_ref, v_ref, a_ref)
        self.inputs.append(np.concatenate([q, q_ref, v_ref, a_ref]).astype(float))
        self.tau.append(np.array(tau, dtype=float))
        return tau


def _knows_model(spec) -> bool:
    """Whether the controller evaluates its nominal arm (its declaration says so): then its C computes
    the model with generated code where Python calls Pinocchio."""
    from ..controllers import type_of_spec

    return bool(type_of_spec(spec).needs_nominal(spec))


def verify_c(setup, name: str, *, seconds: float = VERIFY_SECONDS, passes: int = TIMING_PASSES,
             workdir: Path | None = None) -> CCheck:
    """Check controller ``name``'s exported C (``double``) against its Python run on ``setup`` (module doc)."""
    from ..engines import simulate
    from . import c_module_for

    freq, source = cpu_frequency()
    modeled = _knows_model(setup.controller_specs[name])
    criterion = f"within {MODEL_RTOL:g} of full scale (model evaluated in C)" if modeled else "bit for bit"

    def failed(reason: str) -> CCheck:
        return CCheck(False, criterion, math.nan, 0, math.nan, math.nan, freq, source, reason)

    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        return failed("no C compiler (gcc or cc) on PATH")
    try:
        module = c_module_for(setup, name, precision="double")
    except Exception as exc:  # noqa: BLE001 - the emitter's refusal is the finding
        return failed(f"not exported: {' '.join(str(exc).split())}")
    sc = setup.scenario
    h = setup.timing.sample_time
    duration = min(sc.duration, max(h, round(seconds / h) * h))
    rec = Recorder(setup.make_controller(name))
    res = simulate(setup.plant, rec, setup.reference, setup.disturbance, setup.q0, setup.v0, duration, h,
                   name=name, sensor=setup.sensor, substeps=setup.timing.substeps, engine="pinocchio",
                   on_divergence="return", reference_kind=sc.reference.kind, max_speed=sc.simulation.max_speed)
    rows = len(rec.inputs)
    if rows == 0:
        return failed("the recorded run has no samples")
    del res
    with tempfile.TemporaryDirectory(prefix="ladrc-certify-c-", dir=workdir) as tmp:
        d = Path(tmp)
        for fname, text in module.files.items():
            (d / fname).write_text(text)
        p = module.header_name[:-2]  # the C prefix: c_identifier of the type name (ladrc-cascade: ladrc_cascade)
        (d / "main.c").write_text(_DRIVER.format(p=p, P=p.upper()))
        exe = d / "run"
        proc = subprocess.run([cc, *CFLAGS, "-o", str(exe), str(d / module.source_name), str(d / "main.c"), "-lm"],
                              capture_output=True, text=True, cwd=d)
        if proc.returncode != 0:
            return failed(f"the C does not compile: {' '.join(proc.stderr.split())[:200]}")
        blob = np.concatenate([[float(rows)], rec.q0, rec.v0, np.array(rec.inputs).ravel()])
        blob.astype("<f8").tofile(d / "in.bin")
        run = subprocess.run([str(exe), str(d / "in.bin"), str(d / "tau.bin"), str(int(passes))],
                             capture_output=True, text=True)
        if run.returncode != 0:
            return failed(f"the C driver failed (status {run.returncode})")
        tau_c = np.fromfile(d / "tau.bin", dtype="<f8").reshape(rows, -1)
        best_ns = float(run.stdout.split()[0])
    tau_py = np.array(rec.tau)
    full = np.abs(tau_py).max(axis=0)
    full = np.where(full > 0, full, 1.0)
    err = float((np.abs(tau_c - tau_py) / full).max())
    bitwise = bool(np.array_equal(tau_c, tau_py))
    exact = bitwise or (modeled and err <= MODEL_RTOL)
    ns = best_ns / rows if passes > 0 else math.nan
    return CCheck(exact, criterion, err, rows, ns, ns * freq, freq, source)
