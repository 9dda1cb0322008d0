"""The exported C controllers are the Python controllers: compiled, driven with the inputs a
Python run fed its controller (recorded by wrapping it, so sensor noise, quantization and delay
are in them), they give the same torques. The C is emitted from the Python source
(``ladrc.export.emit_c``); besides the LADRC and PID variants below, every registered controller
type is exported from its example table, with and without limits (a new type is covered without a
test of its own; ``double`` under limits, the quick case, is ``tests/test_conformance.py``'s), and the
modules must say what generated them.

Criterion, per sample k and joint j: ``|tau_C - tau_py| <= rtol·(|tau_py| + T_j)`` with
``T_j = max_k |tau_py|`` the joint's full-scale torque in that run, ``rtol = 1e-12`` for
``double`` and ``1e-4`` for ``float``. The full-scale term only matters where the torque
crosses zero: there a per-sample relative error means nothing, and single precision has an
absolute floor (the angle itself is held to 6e-8 relative, and the controller's high-frequency
gain turns that into torque). The ``float`` comparison replays the first ``FLOAT_SAMPLES``
samples: in an open-loop replay the LADRC's integrator (its controller has a pole at z = 1)
lets the float-vs-double rounding differences random-walk, about as the square root of the
number of samples, which the feedback of a real loop removes. Measured: ``double`` is
bit-for-bit equal on x86-64 (asserted there; compiled with ``-ffp-contract=off``) for ``model = "none"``; with a model (or ``b0 =
"scheduled"``) the C module evaluates the nominal model with its generated RNEA/CRBA where Python
calls Pinocchio, and ``double`` agrees to at most 1.6e-13 of full scale (1e-12 asserted); ``float``
stays below 1e-4 of full scale (measured up to 9.8e-5 with a model under limits).
"""

from __future__ import annotations

import importlib
import platform
import re
import shutil
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ladrc import build, simulate
from ladrc.controllers import controller_types, type_named
from ladrc.errors import InputError
from ladrc.export import c_module, c_module_for
from ladrc.export.verify import Recorder
from ladrc.scenario import load_scenario

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc, gcc or clang) on PATH")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-O2", "-ffp-contract=off"]
RTOL = {"double": 1e-12, "float": 1e-4}
FLOAT_SAMPLES = 300
BIT_EXACT = platform.machine().lower() in ("x86_64", "amd64")  # no FMA contraction without -mfma

_COMMON = """
    duration = 1.0
    sample_time = 0.001
    [robot]
    model = "paper-arm"
    [robot.joints]
    gear_ratio = 160
    motor_inertia = 2e-4
    {limits}
    [sensors]
    encoder_counts = 262144
    noise_std = 1e-5
    delay_samples = 1
    seed = 3
    [initial]
    q = [0.1, 0.2, 0.3, 0.1, 0.0, -0.1]
    v = [0.2, -0.1, 0.0, 0.3, 0.1, 0.0]
    [reference]
    kind = "sine"
    offset = [0.3, 0.5, 0.6, 0.2, 0.2, 0.1]
    amplitude = [0.2, 0.1, 0.2, 0.1, 0.3, 0.2]
    omega = 3.0
    phase = [0.0, 1.0, 2.0, 0.5, 0.0, 1.5]
"""

FREE = textwrap.dedent('name = "export-free"' + _COMMON.format(limits="") + """
    [controllers.LADRC]
    type = "ladrc"
    wc = [30, 15, 10, 10, 10, 10]
    [controllers.LADRC-FF]
    type = "ladrc"
    wc = [20, 15, 12, 10, 10, 8]
    wo_ratio = [8, 6, 5, 5, 4, 5]
    xi = [0.9, 1.0, 1.1, 1.0, 0.8, 1.0]
    b0 = [0.05, 0.08, 0.12, 0.15, 0.2, 0.2]
    feedforward = true
    [controllers.PID]
    type = "pid"
    kp = [200, 150, 120, 100, 80, 60]
    ki = [50, 30, 20, 10, 5, 0]
    kd = [20, 15, 10, 8, 6, 5]
    [controllers.PID-M]
    type = "pid"
    kp = 150
    ki = 20
    kd = 12
    derivative = "measurement"
""")

LIMITED = textwrap.dedent('name = "export-limited"' + _COMMON.format(limits="""
    torque_limit = [150, 400, 200, 60, 40, 30]
    torque_rate_limit = [2e4, 2e4, 2e4, 1e4, 1e4, 1e4]
""") + """
    [controllers.LADRC]
    type = "ladrc"
    wc = [30, 15, 10, 10, 10, 10]
    [controllers.LADRC-FF]
    type = "ladrc"
    wc = 20
    feedforward = true
    [controllers.LADRC-NAW]
    type = "ladrc"
    wc = 20
    feedforward = true
    anti_windup = false
    [controllers.PID]
    type = "pid"
    kp = [400, 300, 200, 150, 100, 80]
    ki = [400, 400, 300, 200, 100, 0]
    kd = [30, 25, 20, 15, 10, 8]
    integral_limit = [10, 10, 8, 4, 2, 1]
    [controllers.PID-M]
    type = "pid"
    kp = 300
    ki = 200
    kd = 20
    derivative = "measurement"
    integral_limit = 3
""")

# The model-aware laws (issue 10): a plant the controller's model does not fully know (a 2 kg payload
# at the tool, viscous friction it does know), every mode, with and without b0 = "scheduled", one
# with a 30 % mass error.
MODEL = textwrap.dedent('name = "export-model"' + _COMMON.format(limits="").replace('model = "paper-arm"', """model = "paper-arm"
    viscous_friction = [2.0, 1.5, 1.0, 0.5, 0.3, 0.2]
    payload_mass = 2.0""") + """
    [controllers.LADRC-S]
    type = "ladrc"
    wc = [30, 15, 10, 10, 10, 10]
    b0 = "scheduled"
    [controllers.LADRC-G]
    type = "ladrc"
    wc = 20
    model = "gravity"
    [controllers.LADRC-GS]
    type = "ladrc"
    wc = 20
    model = "gravity"
    b0 = "scheduled"
    feedforward = true
    [controllers.LADRC-ID]
    type = "ladrc"
    wc = [30, 15, 10, 10, 10, 10]
    model = "inverse-dynamics"
    [controllers.LADRC-IDFF]
    type = "ladrc"
    wc = 20
    wo = 100
    model = "inverse-dynamics"
    feedforward = true
    model_mass_scale = 0.7
""")

# The model-aware laws under limits: saturation and rate limit cut the computed torque.
LIMITED_MODEL = textwrap.dedent('name = "export-limited-model"' + _COMMON.format(limits="""
    torque_limit = [150, 400, 200, 60, 40, 30]
    torque_rate_limit = [2e4, 2e4, 2e4, 1e4, 1e4, 1e4]
""") + """
    [controllers.LADRC-G]
    type = "ladrc"
    wc = 20
    model = "gravity"
    feedforward = true
    [controllers.LADRC-S-NAW]
    type = "ladrc"
    wc = 20
    b0 = "scheduled"
    anti_windup = false
    [controllers.LADRC-ID]
    type = "ladrc"
    wc = 20
    model = "inverse-dynamics"
    feedforward = true
    [controllers.LADRC-ID-NAW]
    type = "ladrc"
    wc = 20
    model = "inverse-dynamics"
    anti_windup = false
""")

SCENARIOS = {"free": FREE, "limited": LIMITED, "model": MODEL, "limited-model": LIMITED_MODEL}
#: Controllers whose C module evaluates the nominal model (generated RNEA/CRBA) where Python calls
#: Pinocchio: equal to rounding, not bit for bit.
MODELED = {("model", name) for name in ("LADRC-S", "LADRC-G", "LADRC-GS", "LADRC-ID", "LADRC-IDFF")} | {
    ("limited-model", name) for name in ("LADRC-G", "LADRC-S-NAW", "LADRC-ID", "LADRC-ID-NAW")}
CASES = [("free", "LADRC"), ("free", "LADRC-FF"), ("free", "PID"), ("free", "PID-M"),
         ("limited", "LADRC"), ("limited", "LADRC-FF"), ("limited", "LADRC-NAW"), ("limited", "PID"),
         ("limited", "PID-M"), *sorted(MODELED)]

DRIVER = r"""
/* Test driver: replays logged controller inputs through the exported module and writes, per
 * sample, the applied torque and the state's command before the limits. */
#include <stdio.h>
#include "{p}.h"

#define NJ {P}_NJ

static int read_row(FILE *f, {real} *dst, int count)
{{
    double buf[4 * NJ];
    int i;
    if (fread(buf, sizeof(double), (size_t)count, f) != (size_t)count) {{
        return 0;
    }}
    for (i = 0; i < count; ++i) {{
        dst[i] = ({real})buf[i];
    }}
    return 1;
}}

int main(int argc, char **argv)
{{
    FILE *in, *out;
    double rows_d;
    long rows, k;
    {real} q0[NJ], v0[NJ], x[4 * NJ], tau[NJ];
    double tau_d[2 * NJ];
    {p}_state s;
    int j;
    if (argc != 3 || (in = fopen(argv[1], "rb")) == NULL || (out = fopen(argv[2], "wb")) == NULL) {{
        return 2;
    }}
    if (fread(&rows_d, sizeof(double), 1, in) != 1 || !read_row(in, q0, NJ) || !read_row(in, v0, NJ)) {{
        return 3;
    }}
    rows = (long)rows_d;
    {p}_reset(&s, q0, v0);
    for (k = 0; k < rows; ++k) {{
        if (!read_row(in, x, 4 * NJ)) {{
            return 4;
        }}
        {p}_step(&s, x, x + NJ, x + 2 * NJ, x + 3 * NJ, tau);
        for (j = 0; j < NJ; ++j) {{
            tau_d[j] = (double)tau[j];
            tau_d[NJ + j] = (double)s.tau_cmd[j];
        }}
        fwrite(tau_d, sizeof(double), 2 * NJ, out);
    }}
    fclose(in);
    fclose(out);
    return 0;
}}
"""


class _Recorder(Recorder):
    """:class:`ladrc.export.verify.Recorder` (what the simulator fed the controller, and its torque),
    plus the command before the limits and the PID's integral after each sample."""

    def __init__(self, inner) -> None:
        super().__init__(inner)
        self.log_tau = self.tau
        self.log_cmd: list[np.ndarray] = []
        self.log_integral: list[np.ndarray] = []

    def update(self, t, q, q_ref, v_ref, a_ref):
        tau = super().update(t, q, q_ref, v_ref, a_ref)
        self.log_cmd.append(self.inner.tau_cmd)
        if hasattr(self.inner, "integral"):
            self.log_integral.append(self.inner.integral)
        return tau


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("export_c")


_SETUPS: dict[str, object] = {}
_LOGS: dict[tuple[str, str], _Recorder] = {}


def _setup(key: str, workdir: Path):
    if key not in _SETUPS:
        path = workdir / f"{key}.toml"
        path.write_text(SCENARIOS[key])
        _SETUPS[key] = build(load_scenario(path))
    return _SETUPS[key]


def _log(key: str, name: str, workdir: Path) -> _Recorder:
    """Run the Python controller in closed loop and record its inputs and torques."""
    if (key, name) not in _LOGS:
        setup = _setup(key, workdir)
        sc = setup.scenario
        rec = _Recorder(setup.make_controller(name))
        res = simulate(setup.plant, rec, setup.reference, setup.disturbance, setup.q0, setup.v0, sc.duration,
                       sc.sample_time, name=name, sensor=setup.sensor, substeps=sc.simulation.substeps,
                       engine="pinocchio")
        assert res.diverged is None
        np.testing.assert_array_equal(np.array(rec.log_tau), res.tau)  # the recorder saw what the plant got
        _LOGS[key, name] = rec
    return _LOGS[key, name]


def _compile(module, workdir: Path, tag: str, main_text: str) -> Path:
    d = workdir / tag
    d.mkdir(exist_ok=True)
    for fname, text in module.files.items():
        (d / fname).write_text(text)
    (d / "main.c").write_text(main_text)
    exe = d / "run"
    proc = subprocess.run([CC, *CFLAGS, "-o", str(exe), str(d / module.source_name), str(d / "main.c"), "-lm"],
                          capture_output=True, text=True, cwd=d)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "", f"compiler warnings:\n{proc.stderr}"
    return exe


def _replay(exe: Path, rec: _Recorder, rows: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The C module's (tau, tau_cmd), each shape (rows, n), for the recorded inputs."""
    inputs = np.array(rec.inputs)[:rows]
    n = rec.q0.size
    blob = np.concatenate([[float(len(inputs))], rec.q0, rec.v0, inputs.ravel()])
    src, dst = exe.parent / "inputs.bin", exe.parent / "tau.bin"
    blob.astype("<f8").tofile(src)
    proc = subprocess.run([str(exe), str(src), str(dst)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = np.fromfile(dst, dtype="<f8").reshape(len(inputs), 2, n)
    return out[:, 0], out[:, 1]


def _errors(tau_c: np.ndarray, tau_py: np.ndarray, precision: str) -> tuple[float, float]:
    """(largest error relative to full scale, largest error over the allowance)."""
    err = np.abs(tau_c - tau_py)
    full = np.abs(tau_py).max(axis=0)
    full = np.where(full > 0, full, 1.0)
    return float((err / full).max()), float((err / (RTOL[precision] * (np.abs(tau_py) + full))).max())


@needs_cc
@pytest.mark.parametrize("precision", ["double", pytest.param("float", marks=pytest.mark.slow)])
@pytest.mark.parametrize("key,name", [c if c in (CASES[0], CASES[7], CASES[-1]) else pytest.param(*c, marks=pytest.mark.slow)
                                      for c in CASES])  # the quick run: a free LADRC, a limited PID, a modeled law
def test_exported_c_reproduces_the_python_torques(key, name, precision, workdir):
    setup = _setup(key, workdir)
    rec = _log(key, name, workdir)
    module = c_module_for(setup, name, precision=precision)
    p = module.kind
    exe = _compile(module, workdir, f"{key}-{name}-{precision}",
                   DRIVER.format(p=p, P=p.upper(), real=precision))
    rows = FLOAT_SAMPLES if precision == "float" else None
    tau_c, cmd_c = _replay(exe, rec, rows)
    tau_py, cmd_py = np.array(rec.log_tau)[:rows], np.array(rec.log_cmd)[:rows]
    for label, c_val, py_val in (("tau", tau_c, tau_py), ("tau_cmd", cmd_c, cmd_py)):
        rel, worst = _errors(c_val, py_val, precision)
        print(f"{key}/{name}/{precision}: {label} max error {rel:.3g} of full scale")
        assert worst <= 1.0, f"{label}: max error {rel:.3g} of full scale, {worst:.3g} times the allowance"
        if precision == "double" and BIT_EXACT and (key, name) not in MODELED:  # same operations, same order
            np.testing.assert_array_equal(c_val, py_val)


#: A minimal table of each built-in type (its required keys). A type whose declaration carries its own
#: ``example`` table needs nothing here: the tests below cover every registered type.
_EXAMPLES = {"ladrc": {"wc": [30, 15, 10, 10, 10, 10]},
             "pid": {"kp": [400, 300, 200, 150, 100, 80], "ki": [400, 400, 300, 200, 100, 0],
                     "kd": [30, 25, 20, 15, 10, 8]}}
def _toml(v) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)


def _type_setup(kind: str, limited: bool, workdir: Path):
    """A scenario with one controller ``C`` of type ``kind`` (its example table), without limits, or with
    limits at half the torque and the torque step the free run reached (so the limited run saturates and
    is rate-limited whatever the example's gains)."""
    key = f"type-{kind}-{'limited' if limited else 'free'}"
    if key not in SCENARIOS:
        table = getattr(type_named(kind), "example", None) or _EXAMPLES.get(kind)
        if table is None:
            pytest.fail(f"controller type {kind!r}: no example table (its declaration's `example`)")
        body = "\n".join(f"{k} = {_toml(v)}" for k, v in dict(table).items())
        limits = ""
        if limited:
            _type_setup(kind, False, workdir)
            tau = np.array(_log(f"type-{kind}-free", "C", workdir).log_tau)
            steps = np.abs(np.diff(np.vstack([np.zeros(tau.shape[1]), tau]), axis=0)).max(axis=0) / 1e-3
            limits = (f"\ntorque_limit = {_toml([float(x) for x in 0.5 * np.abs(tau).max(axis=0)])}"
                      f"\ntorque_rate_limit = {_toml([float(x) for x in 0.5 * steps])}\n")
        SCENARIOS[key] = textwrap.dedent(f'name = "export-{kind}"' + _COMMON.format(limits="")).replace(
            "motor_inertia = 2e-4\n", "motor_inertia = 2e-4\n" + limits, 1) + f'\n[controllers.C]\ntype = "{kind}"\n{body}\n'
    return _setup(key, workdir)


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("precision,limited", [("double", False), ("float", True), ("float", False)])
@pytest.mark.parametrize("kind", [t.name for t in controller_types()])
def test_every_registered_type_exports_to_the_same_controller(kind, limited, precision, workdir):
    """Every registered type, from its example table, with and without limits: double bit for bit (x86-64,
    -ffp-contract=off), float within its bound; the limited run does hit the limits. (Double under limits,
    the quick case, is ``tests/test_conformance.py``'s, through ``export.verify.verify_c``.)"""
    setup = _type_setup(kind, limited, workdir)
    key = f"type-{kind}-{'limited' if limited else 'free'}"
    rec = _log(key, "C", workdir)
    if limited:
        tau = np.array(rec.log_tau)
        assert (np.abs(tau) == setup.torque_limit).any(), f"{kind}: the limited run never saturates"
        steps = np.abs(np.diff(np.vstack([np.zeros(tau.shape[1]), tau]), axis=0))
        assert np.isclose(steps, setup.torque_rate_limit * 1e-3, rtol=1e-9).any(), f"{kind}: never rate-limited"
    module = c_module_for(setup, "C", precision=precision)
    p = module.header_name[:-2]
    exe = _compile(module, workdir, f"{key}-{precision}", DRIVER.format(p=p, P=p.upper(), real=precision))
    rows = FLOAT_SAMPLES if precision == "float" else None
    tau_c, cmd_c = _replay(exe, rec, rows)
    tau_py, cmd_py = np.array(rec.log_tau)[:rows], np.array(rec.log_cmd)[:rows]
    for label, c_val, py_val in (("tau", tau_c, tau_py), ("tau_cmd", cmd_c, cmd_py)):
        rel, worst = _errors(c_val, py_val, precision)
        print(f"{kind}/{key}/{precision}: {label} max error {rel:.3g} of full scale")
        assert worst <= 1.0, f"{label}: max error {rel:.3g} of full scale, {worst:.3g} times the allowance"
        if precision == "double" and BIT_EXACT:
            np.testing.assert_array_equal(c_val, py_val)


@pytest.mark.slow  # over a second (its compile, or a bounded fresh process)
def test_the_limited_runs_exercise_every_branch(workdir):
    """Saturation, rate limit, windup of the unprotected observer, integral clamp, frozen integral."""
    setup = _setup("limited", workdir)
    lim, rate, h = setup.torque_limit, setup.torque_rate_limit, setup.scenario.sample_time
    for name in ("LADRC", "LADRC-NAW", "PID", "PID-M"):
        rec = _log("limited", name, workdir)
        tau, cmd = np.array(rec.log_tau), np.array(rec.log_cmd)
        assert (np.abs(tau) == lim).any(), f"{name}: never saturates"
        steps = np.abs(np.diff(np.vstack([np.zeros(tau.shape[1]), tau]), axis=0))
        assert np.isclose(steps, rate * h, rtol=1e-9).any(), f"{name}: never rate-limited"
        assert (tau != cmd).any()
    setup_m = _setup("limited-model", workdir)
    for name in ("LADRC-G", "LADRC-S-NAW", "LADRC-ID", "LADRC-ID-NAW"):  # the model-aware laws, limited
        rec = _log("limited-model", name, workdir)
        tau, cmd = np.array(rec.log_tau), np.array(rec.log_cmd)
        assert (np.abs(tau) == setup_m.torque_limit).any(), f"{name}: never saturates"
        steps = np.abs(np.diff(np.vstack([np.zeros(tau.shape[1]), tau]), axis=0))
        assert np.isclose(steps, setup_m.torque_rate_limit * h, rtol=1e-9).any(), f"{name}: never rate-limited"
    rec = _log("limited", "PID", workdir)
    pid = setup.make_controller("PID")
    integral = np.array(rec.log_integral)
    clamp = np.where(pid.ki > 0, pid.integral_limit / np.where(pid.ki > 0, pid.ki, 1.0), np.inf)
    assert (np.abs(integral) == clamp).any(), "PID: the integral clamp is never reached"
    frozen = 0
    for k in range(1, len(integral)):
        e = rec.inputs[k][6:12] - rec.inputs[k][:6]
        moved = integral[k] - integral[k - 1]
        frozen += int(((moved == 0) & (e != 0) & (np.abs(integral[k]) < clamp)).sum())
    assert frozen > 0, "PID: conditional integration never freezes the integral"


def test_generated_code_is_readable_and_self_contained():
    setup = build(load_scenario("paper-experiment"))
    module = c_module_for(setup, "LADRC")
    h, c = module.header, module.source
    assert "#define LADRC_NJ 6" in h and "#define LADRC_SAMPLE_TIME 0.001" in h
    assert "typedef struct" in h and "} ladrc_state;" in h
    assert "double state[4][LADRC_NJ];" in h and "double tau_cmd[LADRC_NJ];" in h
    for row, value in (("Z1", 0), ("Z2", 1), ("Z3", 2), ("U_PREV", 3)):  # the state's rows, named as in Python
        assert f"LADRC_{row} = {value}" in h
    assert re.search(r"void ladrc_reset\(ladrc_state \*s, const double q0\[LADRC_NJ\], "
                     r"const double v0\[LADRC_NJ\]\);", h)
    assert re.search(r"void ladrc_step\(ladrc_state \*s, const double q\[LADRC_NJ\], const double "
                     r"q_ref\[LADRC_NJ\],\s+const double v_ref\[LADRC_NJ\], const double a_ref\[LADRC_NJ\], "
                     r"double tau\[LADRC_NJ\]\);", h)
    assert "static const double LADRC_PAR[12][LADRC_NJ]" in c and "static const double LADRC_LIMITS[2][LADRC_NJ]" in c
    for row in ("KP", "KD", "B0", "L1", "L2", "L3", "G1", "G2"):
        assert f"LADRC_{row} = " in h and f"par[LADRC_{row}][j]" in c
    assert "paper-experiment" in h and 'b0 = "model"' in h and "LADRC_KP" in h
    assert "malloc" not in c and "#include <stdio.h>" not in c
    assert re.findall(r"#include <(\w+)\.h>", c) == ["stddef"]  # finite limits: no <math.h> needed
    pid = c_module_for(build(load_scenario("paper-tracking")), "PID", precision="float")
    assert "void pid_step(pid_state *s, const float q[PID_NJ]," in pid.header
    assert "double" not in pid.header + pid.source
    assert pid.files.keys() == {"pid.h", "pid.c"}


@pytest.mark.parametrize("kind", [t.name for t in controller_types()])
def test_the_module_is_generated_from_the_python_source_and_says_so(kind, workdir):
    """Regenerated, the module is the same text; its header names the generator and the Python function it
    was emitted from; every C function says which Python function it is, and no C is written by hand
    for a type: the step's body is one call of the emitted sample function."""
    setup = _type_setup(kind, True, workdir)
    entry = type_named(kind)
    first = c_module_for(setup, "C", precision="double")
    again = c_module_for(setup, "C", precision="double")
    assert first.files == again.files
    h, c = first.header, first.source
    qual = f"{entry.sample.__module__}.{entry.sample.__qualname__}"
    assert "generated by ladrc.export.c" in h and f"from the Python source of {qual}" in h
    assert "through ladrc.export.emit_c" in h and "Regenerate, do not edit." in h
    emitted = re.findall(r"/\* ([\w.]+) \*/\nstatic ", c)
    assert emitted and emitted[-1] == qual
    for name in emitted:  # each names a function of the package's Python source
        module, _, fn = name.rpartition(".")
        assert callable(getattr(importlib.import_module(module), fn))
    p = re.sub(r"\W", "_", kind)
    step = re.search(r"void %s_step\(.*?\)\n\{(.*?)\n\}" % p, c, re.S).group(1)
    assert len(re.findall(r"\b%s_\w+_\(" % p, step)) == 1 and step.count(";") == 7


def test_a_model_aware_module_carries_its_nominal_model():
    """model = "inverse-dynamics" / "gravity" / b0 = "scheduled": the nominal model's RNEA/CRBA, emitted from
    the compiled engine's source (ladrc_model_*), is in the module, declared in the header, with no dynamic
    memory; a scheduled b0 makes the parameters part of the state."""
    setup = build(load_scenario("paper-tracking-bare"))
    for name, spec in setup.controller_specs.items():
        if spec.type != "ladrc" or (spec.model == "none" and spec.b0 != "scheduled"):
            continue
        module = c_module_for(setup, name)
        h, c = module.header, module.source
        assert "void ladrc_model_crba(const double q[LADRC_NJ], double M[LADRC_NJ * LADRC_NJ]);" in h
        assert "static const double LADRC_MODEL_CHAIN[LADRC_NJ + 1][LADRC_CHAIN_COLS]" in c and "Nominal model" in h
        assert f'model = "{spec.model}"' in h
        assert "/* ladrc.compiled.dynamics.rnea */" in c and "/* ladrc.export.steps.model_sample */" in c and "/* ladrc.compiled.model_step.model_step */" in c
        assert "double tau_model[LADRC_NJ];" in h
        assert "double par[12][LADRC_NJ];" in h  # the model step may schedule b0: its parameters are state
        assert "malloc" not in c and "#include <stdio.h>" not in c
        assert set(re.findall(r"#include <(\w+)\.h>", c)) == {"stddef", "math"}


@needs_cc
def test_infinite_limits_use_math_h(workdir):
    from ladrc import LADRC

    ctrl = LADRC(0.001, [10, 10], [1.0, 2.0], torque_limit=[5.0, np.inf], torque_rate_limit=None)
    for precision, huge in (("double", "HUGE_VAL"), ("float", "HUGE_VALF")):
        module = c_module(ctrl, precision=precision)
        assert "#include <math.h>" in module.source and f"{{5.0{'f' if precision == 'float' else ''}, {huge}}}" \
            in module.source
        exe = _compile(module, workdir, f"inf-{precision}", DRIVER.format(p="ladrc", P="LADRC", real=precision))
        assert exe.exists()


def test_unknown_controller_is_an_input_error():
    setup = build(load_scenario("paper-tracking"))
    with pytest.raises(InputError, match="no controller named 'nope'.*LADRC, LADRC-FF, PID"):
        c_module_for(setup, "nope")
    with pytest.raises(InputError, match="precision"):
        c_module_for(setup, "PID", precision="half")


def test_cli_export_c_writes_the_module(tmp_path, capsys):
    from ladrc.cli.embedded import main

    out = tmp_path / "c"
    assert main(["export-c", "paper-tracking", "--controller", "LADRC-FF", "--out", str(out), "--float"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["ladrc.c", "ladrc.h"]
    assert "const float q_ref[LADRC_NJ]" in (out / "ladrc.h").read_text()
    bare = tmp_path / "bare"
    assert main(["export-c", "paper-tracking-bare", "--controller", "LADRC-ID-FF", "--out", str(bare)]) == 0
    assert "void ladrc_model_nonlinear_effects(" in (bare / "ladrc.h").read_text()
    assert main(["export-c", "paper-tracking", "--controller", "nope", "--out", str(out)]) == 2
    assert "no controller named 'nope'" in capsys.readouterr().err


@needs_cc
def test_docs_example_main_compiles_and_tracks(tmp_path):
    """The minimal C main of docs/embedded.md, compiled against an exported module, runs and tracks."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "embedded.md").read_text()
    block = re.search(r"<!-- example-main -->\s*```c\n(.*?)```", doc, re.S)
    assert block, "docs/embedded.md: the example main (marked <!-- example-main -->) is missing"
    setup = build(load_scenario("paper-tracking"))
    module = c_module_for(setup, "LADRC-FF")
    exe = _compile(module, tmp_path, "doc", block.group(1))
    proc = subprocess.run([str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    last = proc.stdout.strip().splitlines()[-1]
    assert last.startswith("max |q - q_ref| over the last second:"), proc.stdout
    assert float(last.split(":")[1].split()[0]) < 1e-2
