"""Fault corpus (issue 21, "bounded everything"): counts, nesting, joint counts, numbers that overflow,
identification logs and long echoes, each refused before any work with one line naming the option or
key and the value.

The in-process cases run ``ladrc.cli.main.main(argv)`` from an empty working folder and check the
contract of an invalid input: exit status 2, exactly one line on stderr naming the culprit, no
traceback, a line of at most :data:`MAX_LINE` characters, and nothing written outside the output
folder. A few cases need a process of their own (a segfault, a hang, memory): they run under a
timeout and ``resource`` limits.
"""

from __future__ import annotations

import os
import resource
import shutil
import socket
import subprocess
import sys
import textwrap
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import ladrc
from ladrc.cli.main import main

from conftest import DATA, SHORT

#: The longest error line accepted (prefix, message, a quoted input cut to 80 characters).
MAX_LINE = 300
BIG = "1" + "0" * 30  # 10**30, as typed
LONG = "x" * 100_000  # an echo of this must be cut

ROTOR = textwrap.dedent(f"""
    name = "rotor"
    duration = 1.0
    sample_time = 0.001
    [robot]
    urdf = "{DATA / 'rotor.urdf'}"
    [reference]
    kind = "step"
    value = 0.0
    [controllers.LADRC]
    type = "ladrc"
    wc = 20
""")
SWEEP = textwrap.dedent("""
    [sweep]
    samples = 2
    seed = 3
    tolerance = { rms_error = 0.05 }
    [sweep.vary]
    "robot.payload_mass" = { dist = "uniform", low = 0.0, high = 3.0 }
""")
Z1_SCENARIO = (SHORT.replace('model = "paper-arm"', 'urdf = "arm.urdf"')
               .replace("q = [0.1, 0.2, 0.3, 0.1, 0.0, 0.0]", "q = 0.1")
               .replace("value = [0.2, 0.3, 0.4, 0.2, 0.1, 0.1]", "value = 0.2")
               .replace("gear_ratio = 160\nmotor_inertia = 2e-4", "gear_ratio = 1"))
CSV_SCENARIO = SHORT.replace('kind = "step"\nvalue = [0.2, 0.3, 0.4, 0.2, 0.1, 0.1]', 'kind = "csv"\nfile = "ref.csv"')


@dataclass(frozen=True)
class Case:
    """One bad input: files written in the input folder, the command line, the words expected."""

    argv: tuple[str, ...]
    fragment: str
    files: tuple[tuple[str, str], ...] = ()


def _s(text: str = SHORT) -> tuple[tuple[str, str], ...]:
    return (("s.toml", text),)


def _edit(old: str, new: str, base: str = SHORT) -> str:
    assert old in base, old
    return base.replace(old, new, 1)


# --------------------------------------------------------------------------- count options

#: (command line before the option, option, the limit's words, files)
OPTIONS = {
    "run-decimate": (("run", "{s}", "--out", "{out}"), "--decimate", "from 1 to 1000000000", _s()),
    "paper-decimate": (("paper", "--out", "{out}"), "--decimate", "from 1 to 1000000000", ()),
    "analyze-poses": (("analyze", "{s}", "--no-plots"), "--poses", "from 0 to 1000", _s()),
    "tune-passes": (("tune", "{s}", "--out", "{out}/t.toml"), "--passes", "from 1 to 20", _s()),
    "tune-workers": (("tune", "{s}", "--out", "{out}/t.toml"), "--workers", "from 1 to 1024", _s()),
    "sweep-samples": (("sweep", "{dir}/study.toml", "--out", "{out}"), "--samples", "from 1 to 1000000",
                      (("study.toml", SHORT + SWEEP),)),
    "sweep-chunk-size": (("sweep", "{dir}/study.toml", "--out", "{out}"), "--chunk-size", "from 1 to 1000000",
                         (("study.toml", SHORT + SWEEP),)),
    "sweep-workers": (("sweep", "{dir}/study.toml", "--out", "{out}"), "--workers", "from 0 to 1024",
                      (("study.toml", SHORT + SWEEP),)),
    "bench-repeat": (("bench", "{s}"), "--repeat", "from 1 to 1000", _s()),
    "identify-max-delay": (("identify", "{dir}/log.csv", "--scenario", "{s}", "--out", "{out}"), "--max-delay",
                           "from 0 to 1000", _s()),
    "identify-window": (("identify", "{dir}/log.csv", "--scenario", "{s}", "--out", "{out}"), "--window",
                        "from 5 to 100001", _s()),
}
#: Values every count option refuses (the option's lower limit - 1 is added per option).
COUNT_VALUES = {"big": BIG, "1e30": "1e30", "word": "ten", "float": "2.5", "empty": "", "long": "9" * 5000,
                "inf": "inf"}
#: (command line, option, the limit's words, files) of the real-valued options
REALS = {
    "tune-duration": (("tune", "{s}", "--out", "{out}/t.toml"), "--duration", "(0, 60]", _s()),
    "tune-noise-share": (("tune", "{s}", "--out", "{out}/t.toml"), "--noise-share", "(0, 1e+06]", _s()),
    "tune-max-wo-h": (("tune", "{s}", "--out", "{out}/t.toml"), "--max-wo-h", "(0, 1e+06]", _s()),
    "excite-duration": (("identify", "--excite", "{s}", "--out", "{out}"), "--excite-duration", "(0, 600]", _s()),
    "excite-amplitude": (("identify", "--excite", "{s}", "--out", "{out}"), "--amplitude", "(0, 6.28319]", _s()),
    "excite-f0": (("identify", "--excite", "{s}", "--out", "{out}"), "--f0", "(0, 1e+06]", _s()),
    "excite-f1": (("identify", "--excite", "{s}", "--out", "{out}"), "--f1", "(0, 1e+06]", _s()),
}
REAL_VALUES = {"1e30": "1e30", "1e300": "1e300", "inf": "inf", "nan": "nan", "zero": "0", "negative": "-1",
               "word": "fast"}

CORPUS: dict[str, Case] = {}
for key, (argv, option, words, files) in OPTIONS.items():
    low = int(words.split()[1])
    for vname, value in {**COUNT_VALUES, "below": str(low - 1)}.items():
        CORPUS[f"{key}-{vname}"] = Case((*argv, option, value), f"argument {option}: expected an integer {words}",
                                        files)
for key, (argv, option, words, files) in REALS.items():
    for vname, value in REAL_VALUES.items():
        CORPUS[f"{key}-{vname}"] = Case((*argv, option, value), f"argument {option}: expected a number in {words}",
                                        files)

# --------------------------------------------------------------------------- scenario keys

RUN = ("run", "{s}", "--out", "{out}", "--no-plots")
#: A subnormal number (2.5e-320: its reciprocal overflows) at every numeric key: refused naming the key.
SUBNORMAL_KEYS = {
    "duration": ("duration = 0.2", "duration = {x}"),
    "sample_time": ("sample_time = 0.001", "sample_time = {x}"),
    "b0": ("wc = 10", "wc = 10\nb0 = {x}"),
    "b0-list": ("wc = 10", "wc = 10\nb0 = [1.0, 1.0, {x}, 1.0, 1.0, 1.0]"),
    "wc": ("wc = 10", "wc = {x}"),
    "wo": ("wc = 10", "wc = 10\nwo = {x}"),
    "xi": ("wc = 10", "wc = 10\nxi = {x}"),
    "wo_ratio": ("wc = 10", "wc = 10\nwo_ratio = {x}"),
    "model_mass_scale": ("wc = 10", "wc = 10\nmodel_mass_scale = {x}"),
    "kp": ("kp = 200", "kp = {x}"),
    "ki": ("kd = 20", "kd = 20\nki = {x}"),
    "kd": ("kd = 20", "kd = {x}"),
    "integral_limit": ("kd = 20", "kd = 20\nintegral_limit = {x}"),
    "gear_ratio": ("gear_ratio = 160", "gear_ratio = {x}"),
    "motor_inertia": ("motor_inertia = 2e-4", "motor_inertia = {x}"),
    "stiffness": ("motor_inertia = 2e-4", "motor_inertia = 2e-4\nstiffness = {x}"),
    "damping": ("motor_inertia = 2e-4", "motor_inertia = 2e-4\ndamping = {x}"),
    "coulomb_friction": ("motor_inertia = 2e-4", "motor_inertia = 2e-4\ncoulomb_friction = {x}"),
    "stribeck_friction": ("motor_inertia = 2e-4", "motor_inertia = 2e-4\nstribeck_friction = {x}"),
    "stribeck_velocity": ("motor_inertia = 2e-4", "motor_inertia = 2e-4\nstribeck_velocity = {x}"),
    "friction_smoothing": ("motor_inertia = 2e-4", "motor_inertia = 2e-4\nfriction_smoothing = {x}"),
    "torque_limit": ("motor_inertia = 2e-4", "motor_inertia = 2e-4\ntorque_limit = {x}"),
    "torque_rate_limit": ("motor_inertia = 2e-4", "motor_inertia = 2e-4\ntorque_rate_limit = {x}"),
    "payload_mass": ('model = "paper-arm"', 'model = "paper-arm"\npayload_mass = {x}'),
    "viscous_friction": ('model = "paper-arm"', 'model = "paper-arm"\nviscous_friction = {x}'),
    "initial.q": ("q = [0.1, 0.2, 0.3, 0.1, 0.0, 0.0]", "q = {x}"),
    "initial.v": ("q = [0.1, 0.2, 0.3, 0.1, 0.0, 0.0]", "q = 0.1\nv = {x}"),
    "reference.value": ("value = [0.2, 0.3, 0.4, 0.2, 0.1, 0.1]", "value = {x}"),
    "ramp_time": ("value = [0.2, 0.3, 0.4, 0.2, 0.1, 0.1]", "value = 0.2\nramp_time = {x}"),
    "noise_std": ("kd = 20", "kd = 20\n[sensors]\nnoise_std = {x}"),
    "max_speed": ("kd = 20", "kd = 20\n[simulation]\nmax_speed = {x}"),
    "disturbance.value": ("kd = 20", "kd = 20\n[disturbance]\nkind = \"constant\"\nvalue = {x}"),
}
for key, (old, new) in SUBNORMAL_KEYS.items():
    leaf = key.split("-")[0].split(".")[-1]
    for x in ("2.5e-320", "-4e-310"):
        CORPUS[f"subnormal-{key}{x[:2]}"] = Case(RUN, f"{leaf}", _s(_edit(old, new.replace("{x}", x))))
SCHEMA = {
    "delay-equal-to-run": ("kd = 20", "kd = 20\n[sensors]\ndelay_samples = 200",
                           "sensors.delay_samples: 200 samples of delay is not shorter than the run (200 samples)"),
    "delay-above-run": ("kd = 20", "kd = 20\n[sensors]\ndelay_samples = 1000",
                        "sensors.delay_samples: 1000 samples of delay is not shorter than the run"),
    "delay-above-limit": ("kd = 20", "kd = 20\n[sensors]\ndelay_samples = 1001",
                          "sensors.delay_samples: input should be less than or equal to 1000"),
    "delay-2**63": ("kd = 20", "kd = 20\n[sensors]\ndelay_samples = 9223372036854775807", "sensors.delay_samples"),
    "ramp-1e300": ("value = [0.2, 0.3, 0.4, 0.2, 0.1, 0.1]", "value = 0.2\nramp_time = 1e300",
                   "reference.ramp_time: 1e+300 s must be 0 (a step) or from one sample_time"),
    "ramp-1e-300": ("value = [0.2, 0.3, 0.4, 0.2, 0.1, 0.1]", "value = 0.2\nramp_time = 1e-300",
                    "reference.ramp_time: 1e-300 s must be 0"),
    "ramp-below-sample": ("value = [0.2, 0.3, 0.4, 0.2, 0.1, 0.1]", "value = 0.2\nramp_time = 1e-4",
                          "reference.ramp_time: 0.0001 s"),
    "ramp-1e10": ("value = [0.2, 0.3, 0.4, 0.2, 0.1, 0.1]", "value = 0.2\nramp_time = 1e10", "to 1e+09 s"),
    "duration-1e-300": ("duration = 0.2", "duration = 1e-300", "sample_time 0.001 is longer than duration 1e-300"),
    "b0-1e-320": ("wc = 10", "wc = 10\nb0 = 1e-320", "controllers.LADRC.b0: 1e-320 is a subnormal number"),
    "substeps-2**63": ("kd = 20", "kd = 20\n[simulation]\nsubsteps = 9223372036854775807", "simulation.substeps"),
}
for key, (old, new, fragment) in SCHEMA.items():
    CORPUS[f"schema-{key}"] = Case(RUN, fragment, _s(_edit(old, new)))

# --------------------------------------------------------------------------- TOML nesting

for depth in (33, 100, 900, 5000):
    for kind, value in (("array", "[" * depth + "]" * depth), ("table", "{a=" * depth + "1" + "}" * depth)):
        CORPUS[f"toml-{kind}-{depth}"] = Case(RUN, "arrays or inline tables nested more than 32 deep",
                                              _s(SHORT + f"x = {value}\n"))
        CORPUS[f"study-toml-{kind}-{depth}"] = Case(
            ("sweep", "{dir}/study.toml", "--out", "{out}"), "arrays or inline tables nested more than 32 deep",
            (("study.toml", SHORT + SWEEP + f"x = {value}\n"),))
CORPUS["toml-deep-in-base-scenario"] = Case(
    ("sweep", "{dir}/study.toml", "--out", "{out}"), "base.toml: line",
    (("study.toml", SWEEP.replace("[sweep]", '[sweep]\nscenario = "base.toml"')),
     ("base.toml", SHORT + "x = " + "[" * 2000 + "]" * 2000 + "\n")))

# --------------------------------------------------------------------------- URDF budget


def _link(i: int) -> str:
    return (f'<link name="l{i}"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" '
            f'ixz="0" iyz="0"/></inertial></link>')


def _chain(moving: int, fixed: int = 0, extra: str = "") -> str:
    parts = ['<robot name="c">', _link(0)]
    for i in range(1, moving + fixed + 1):
        typ = "revolute" if i <= moving else "fixed"
        lim = '<limit lower="-3" upper="3" effort="10" velocity="10"/>' if typ == "revolute" else ""
        parts.append(_link(i) + f'<joint name="j{i}" type="{typ}"><parent link="l{i - 1}"/><child link="l{i}"/>'
                     f'<origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>{lim}</joint>')
    return "".join(parts) + extra + "</robot>"


URDFS = {
    "nested-65": (_chain(1, extra="<a>" * 65 + "</a>" * 65), "elements nested more than 64 deep"),
    "nested-3000": (_chain(1, extra="<a>" * 3000 + "</a>" * 3000), "elements nested more than 64 deep"),
    "nested-in-link": (_chain(1).replace("<inertial>", "<b>" * 70 + "</b>" * 70 + "<inertial>", 1),
                       "elements nested more than 64 deep"),
    "elements-200001": (_chain(1, extra="<c/>" * 200_001), "more than 200000 XML elements"),
    "fixed-1001": (_chain(1, 1000), "1001 <joint> elements, more than the limit 1000"),
    "fixed-6000": (_chain(1, 5999), "6000 <joint> elements, more than the limit 1000"),
    "moving-65": (_chain(65), "65 moving (revolute, continuous or prismatic) joints, more than the limit 64"),
    "moving-1000": (_chain(1000), "1000 moving (revolute, continuous or prismatic) joints, more than the limit 64"),
    "root-tag-long": ("<" + "r" * 5000 + "/>", "root element must be <robot>, got <'rrrr"),
}
for key, (text, fragment) in URDFS.items():
    CORPUS[f"urdf-{key}"] = Case(RUN, fragment, (("s.toml", Z1_SCENARIO), ("arm.urdf", text)))

# --------------------------------------------------------------------------- CSV references


def _ref_csv(value: str, dt: str = "0.1") -> str:
    head = "t," + ",".join(f"q_{j}" for j in range(1, 7))
    rows = [f"{k * float(dt)!r}," + ",".join([value if k == 3 else "0"] * 6) for k in range(11)]
    return "\n".join([head, *rows]) + "\n"


for key, (value, dt) in {"1e308": ("1e308", "0.1"), "-1e308": ("-1e308", "0.1"), "1.7e308": ("1.7e308", "0.1"),
                         "1e300-fast": ("1e300", "1e-5"), "1e200-tiny-dt": ("1e200", "1e-100")}.items():
    CORPUS[f"csv-{key}"] = Case(RUN, "reference.file:", (("s.toml", CSV_SCENARIO), ("ref.csv", _ref_csv(value, dt))))
CORPUS["csv-dt-subnormal"] = Case(RUN, "reference.file:", (("s.toml", CSV_SCENARIO),
                                                           ("ref.csv", _ref_csv("1", "1e-310"))))

# --------------------------------------------------------------------------- identification logs

H = 1e-3


def _log(n_rows: int = 4000, q=None, tau=None, t=None, q_ref=None) -> str:
    """A one-joint log ``t, q_1, tau_1, q_ref_1``: by default a 0.5 Hz sine of the rotor (J = 0.05 kg·m²)."""
    tt = np.arange(n_rows) * H if t is None else np.asarray(t)
    qq = list(0.5 * np.sin(np.pi * tt)) if q is None else list(q)
    ta = list(-0.0123 * np.sin(np.pi * tt)) if tau is None else list(tau)
    rr = qq if q_ref is None else list(q_ref)
    rows = ["t,q_1,tau_1,q_ref_1"] + [f"{float(tt[k])!r},{qq[k]},{ta[k]},{rr[k]}" for k in range(tt.size)]
    return "\n".join(rows) + "\n"


def _with(values, k: int, x: str) -> list:
    out = list(values)
    out[k] = x
    return out


_T = np.arange(4000) * H
_Q = list(0.5 * np.sin(np.pi * _T))
_TAU = list(-0.0123 * np.sin(np.pi * _T))
IDENTIFY = ("identify", "{dir}/log.csv", "--scenario", "{s}", "--out", "{out}")
LOGS = {
    "nan-q": (_log(q=_with(_Q, 100, "nan")), (), "holds non-finite q or tau values"),
    "nan-tau": (_log(tau=_with(_TAU, 100, "nan")), (), "holds non-finite q or tau values"),
    "inf-tau": (_log(tau=_with(_TAU, 7, "inf")), (), "holds non-finite q or tau values"),
    "nan-q-ref": (_log(q_ref=_with(_Q, 3999, "nan")), (), "q_ref_1 = nan on data row 4000"),
    "tau-1e308": (_log(tau=_with(_TAU, 100, "1e308")), (), "tau_1 = 1e+308 on data row 101 is not a number within"),
    "tau-1e10": (_log(tau=_with(_TAU, 5, "1e10")), (), "tau_1 = 10000000000.0 on data row 6"),
    "q-1e7": (_log(q=_with(_Q, 9, "-1e7")), (), "q_1 = -10000000.0 on data row 10"),
    "three-rows": (_log(n_rows=3), (), "has 3 rows, too few to identify a joint (at least 221)"),
    "two-rows": (_log(n_rows=2), (), "needs at least 3 rows"),
    "still": (_log(q=[0.1] * 4000), (), "no joint of"),
    "still-forced": (_log(q=[0.1] * 4000), ("--joints", "1"), "the regression gives no usable inertia"),
    "sample-time-1e-300": (_log(t=np.arange(4000) * 1e-300), (), "its sample time 1e-300 s is outside [1e-07, 10] s"),
    "sample-time-1e6": (_log(t=np.arange(4000) * 1e6), (), "its sample time 1e+06 s is outside"),
    "non-uniform": (_log(t=np.r_[0.0, np.cumsum(np.linspace(1e-3, 2e-3, 3999))]), (), "uniformly sampled"),
    "window-too-wide": (_log(), ("--window", "100001"), "samples are too few for a 100001-sample window"),
    "delay-too-long": (_log(n_rows=1500), ("--max-delay", "1000"), "1500 samples are too few for a 301-sample window "
                       "and 1000 samples of delay"),
}
for key, (text, extra, fragment) in LOGS.items():
    CORPUS[f"log-{key}"] = Case((*IDENTIFY, *extra), fragment, (("s.toml", ROTOR), ("log.csv", text)))

# --------------------------------------------------------------------------- long echoes

ECHO = {
    "name": (RUN, "name: name 'xxxx", _s(_edit('name = "short"', f'name = "{LONG}"'))),
    "controller-name": (RUN, "controllers: name", _s(_edit("[controllers.PID]", f"[controllers.{LONG}]"))),
    "unknown-key": (RUN, "unknown key", _s(_edit("duration = 0.2", f"duration = 0.2\n{LONG} = 1"))),
    "unknown-key-value": (RUN, "xyz: unknown key", _s(_edit("duration = 0.2", f'duration = 0.2\nxyz = "{LONG}"'))),
    "kind": (RUN, "reference.kind", _s(_edit('kind = "step"', f'kind = "{LONG}"'))),
    "measure": (RUN, "sensors.measure", _s(SHORT + f'[sensors]\nmeasure = "{LONG}"\n')),
    "b0-word": (RUN, "controllers.LADRC.b0", _s(_edit("wc = 10", f'wc = 10\nb0 = "{LONG}"'))),
    "wc-list": (RUN, "controllers.LADRC.wc: expected 6 values",
                _s(_edit("wc = 10", "wc = [" + ", ".join(["10"] * 20000) + "]"))),
    "builtin": (("run", LONG, "--out", "{out}"), "scenario: unknown built-in", ()),
    "scenario-path": (("run", f"{{dir}}/{'d' * 200}/{'e' * 200}.toml", "--out", "{out}"), "scenario: cannot read", ()),
    "urdf-path": (RUN, "robot.urdf: cannot read", _s(Z1_SCENARIO.replace("arm.urdf", "a" * 250 + ".urdf"))),
    "csv-header": (RUN, "must have the header", (("s.toml", CSV_SCENARIO), ("ref.csv", "t," + LONG + "\n0,0\n"))),
    "controller-option": (("export-c", "{s}", "--controller", LONG), "--controller: no controller named", _s()),
    "engine-choice": (("run", "{s}", "--engine", LONG), "argument --engine: invalid choice", _s()),
    "decimate-long": (("run", "{s}", "--decimate", LONG), "argument --decimate: expected an integer", _s()),
    "sweep-controllers": (("sweep", "{dir}/study.toml", "--out", "{out}", "--controllers", LONG),
                          "no controller", (("study.toml", SHORT + SWEEP),)),
    "sweep-scheduler": (("sweep", "{dir}/study.toml", "--out", "{out}", "--scheduler", LONG),
                        "--scheduler: expected a Dask scheduler address", (("study.toml", SHORT + SWEEP),)),
    "sweep-tolerance": (("sweep", "{dir}/study.toml", "--out", "{out}"), "sweep.tolerance",
                        (("study.toml", SHORT + SWEEP.replace("rms_error", LONG)),)),
    "sweep-grid": (("sweep", "{dir}/study.toml", "--out", "{out}"), "grid values must be distinct",
                   (("study.toml", SHORT + SWEEP.replace('{ dist = "uniform", low = 0.0, high = 3.0 }',
                                                         "{ grid = [" + ", ".join(["1.0"] * 20000) + "] }")),)),
    "identify-joints": (("identify", "--excite", "{s}", "--joints", LONG), "--joints: expected joint numbers", _s()),
}
for key, (argv, fragment, files) in ECHO.items():
    CORPUS[f"echo-{key}"] = Case(argv, fragment, files)

# --------------------------------------------------------------------------- study sizes

STUDIES = {
    "samples-1e6+1": (SWEEP.replace("samples = 2", "samples = 1000001"), "sweep.samples"),
    "samples-2**63": (SWEEP.replace("samples = 2", "samples = 9223372036854775807"), "sweep.samples"),
    "grid-total": (SWEEP.replace("samples = 2", "samples = 1000").replace(
        '{ dist = "uniform", low = 0.0, high = 3.0 }', "{ grid = [" + ", ".join(f"{k}.5" for k in range(1001)) + "] }"),
        "sweep.samples: 1000 draws × 1001 grid points = 1001000 samples, more than the limit 1000000"),
}
for key, (sweep, fragment) in STUDIES.items():
    CORPUS[f"study-{key}"] = Case(("sweep", "{dir}/study.toml", "--out", "{out}"), fragment,
                                  (("study.toml", SHORT + sweep),))
CORPUS["study-samples-option-total"] = Case(
    ("sweep", "{dir}/study.toml", "--out", "{out}", "--samples", "1000"),
    "--samples: 1000 draws × 1001 grid points = 1001000 samples",
    (("study.toml", SHORT + STUDIES["grid-total"][0].replace("samples = 1000", "samples = 1")),))


def _files_under(root: Path) -> set[Path]:
    return set(root.rglob("*"))


@pytest.mark.parametrize("case", list(CORPUS.values()), ids=list(CORPUS))
def test_bad_input_is_refused_with_one_short_line(case: Case, tmp_path, monkeypatch, capsys):
    folder = tmp_path / "in"
    folder.mkdir()
    for name, content in case.files:
        (folder / name).write_text(content)
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    out = tmp_path / "out"
    subs = {"{s}": "../in/s.toml", "{out}": "../out", "{dir}": "../in"}  # short paths: the lines' own length
    argv = list(case.argv)
    for key, value in subs.items():
        argv = [a.replace(key, value) for a in argv]
    before = _files_under(tmp_path)
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse
        status = exc.code
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert status == 2, captured.err[-2000:]
    assert len(lines) == 1, captured.err[-2000:]
    assert "Traceback" not in captured.err + captured.out
    assert case.fragment in lines[0], lines[0]
    assert len(lines[0]) <= MAX_LINE, (len(lines[0]), lines[0])
    new = _files_under(tmp_path) - before
    assert all(p == out or out in p.parents for p in new), sorted(map(str, new))


def test_the_corpus_is_large_enough():
    assert len(CORPUS) >= 150


# --------------------------------------------------------------------------- the limits hold at their edges


def test_the_largest_accepted_counts_parse(tmp_path):
    """The stated limits are accepted, one more is refused (the boundaries are the README's)."""
    from ladrc.cli.main import build_parser

    p = build_parser()
    s = str(tmp_path / "s.toml")
    assert p.parse_args(["run", s, "--decimate", "1000000000"]).decimate == 10**9
    assert p.parse_args(["analyze", s, "--poses", "1000"]).poses == 1000
    assert p.parse_args(["analyze", s, "--poses", "0"]).poses == 0
    assert p.parse_args(["tune", s, "--passes", "20"]).passes == 20
    assert p.parse_args(["bench", s, "--repeat", "1000"]).repeat == 1000
    assert p.parse_args(["sweep", s, "--out", "o", "--samples", "1000000"]).samples == 10**6
    assert p.parse_args(["identify", "--excite", s, "--excite-duration", "600"]).excite_duration == 600.0
    assert p.parse_args(["identify", "l.csv", "--max-delay", "1000"]).max_delay == 1000


def test_a_delay_just_shorter_than_the_run_is_accepted(tmp_path):
    from ladrc.scenario import load_scenario_text

    text = _edit("kd = 20", "kd = 20\n[sensors]\ndelay_samples = 199")
    assert load_scenario_text(text, "t", tmp_path).scenario.sensors.delay_samples == 199


def test_toml_nested_32_deep_is_parsed(tmp_path):
    """The nesting limit refuses 33 levels, not 32: the file is parsed (and refused for its unknown key)."""
    from ladrc.errors import ScenarioError
    from ladrc.scenario import load_scenario_text

    with pytest.raises(ScenarioError, match="x: unknown key"):
        load_scenario_text(SHORT + "x = " + "[" * 32 + "]" * 32 + "\n", "t", tmp_path)


def test_brackets_in_strings_comments_and_table_headers_are_not_nesting(tmp_path):
    from ladrc.scenario.load import _nesting_error

    text = ('a = "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[" # [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[\n'
            "b = '''" + "{" * 40 + "\n" + "[" * 40 + "'''\n[[t]]\n[u.v]\nc = [[1], [2]]\n")
    assert _nesting_error(text) is None
    assert _nesting_error("c = " + "[" * 33 + "]" * 33) == "line 1 (key 'c')"


def test_a_64_joint_chain_loads():
    from ladrc.robot import load_urdf_string

    assert load_urdf_string(_chain(64)).n == 64


def test_the_coupled_loop_state_limit_names_the_delay(tmp_path, capsys):
    """A 90-sample delay on six joints is 570 states (analysed); 100 samples are 630 (refused, before the
    matrix is built)."""
    from ladrc.analysis.coupled import MAX_LOOP_STATES, loop_at
    from ladrc.errors import InputError
    from ladrc.scenario import build, load_scenario_text

    def setup(d):
        text = _edit("kd = 20", f"kd = 20\n[sensors]\ndelay_samples = {d}").replace("duration = 0.2", "duration = 1.0")
        return build(load_scenario_text(text, "t", tmp_path))

    s = setup(90)
    assert loop_at(s, s.make_controller("PID"), s.q0).matrix.shape[0] <= MAX_LOOP_STATES
    s = setup(100)
    with pytest.raises(InputError, match="sensors.delay_samples: the linearized loop with 100 sample"):
        loop_at(s, s.make_controller("PID"), s.q0)
    from ladrc.analysis.coupled import start_pose_warnings

    notes = start_pose_warnings(s)  # ladrc run: a note, not a crash
    assert len(notes) == 2 and all("start-pose stability check skipped" in n for n in notes)


def test_clip_message_keeps_short_messages_and_cuts_long_quotes():
    from ladrc.errors import InputError, clip_message

    legit = "duration: " + "a b " * 70  # 290 characters, no long quote: kept whole
    assert clip_message(legit) == legit.strip()
    cut = str(InputError(f"name: name {LONG!r} must be short"))
    assert cut.startswith("name: name 'xxx") and cut.endswith("xxx' must be short") and len(cut) < 200
    assert "characters]" in cut


# --------------------------------------------------------------------------- in a process of their own

LIMITS_2GB = 2 << 30


def _limited(seconds: int, memory: int = LIMITS_2GB):
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
        resource.setrlimit(resource.RLIMIT_CPU, (seconds, seconds))
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))

    return apply


def _ladrc(args: list[str], cwd: Path, timeout: int = 120, env: dict | None = None,
           memory: int = LIMITS_2GB) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ladrc", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, preexec_fn=_limited(timeout, memory), env=env)


def _one_line(p: subprocess.CompletedProcess, fragment: str) -> None:
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    assert len(lines) == 1 and fragment in lines[0] and "Traceback" not in p.stderr, p.stderr[-2000:]


@pytest.mark.parametrize("moving, fixed, fragment", [
    (1, 5999, "6000 <joint> elements"),  # Pinocchio's recursion along the chain: a segfault
    (1000, 0, "1000 moving (revolute, continuous or prismatic) joints"),  # its per-joint data: more than 7 GB
])
def test_urdf_chains_that_crashed_pinocchio_are_refused_in_a_bounded_process(tmp_path, moving, fixed, fragment):
    (tmp_path / "arm.urdf").write_text(_chain(moving, fixed))
    (tmp_path / "s.toml").write_text(Z1_SCENARIO)
    _one_line(_ladrc(["run", "s.toml", "--out", "o", "--no-plots"], tmp_path, timeout=60), fragment)


@pytest.mark.slow  # over a second (its compile, or a bounded fresh process)
def test_analyze_with_a_1000_sample_delay_is_refused_in_a_bounded_process(tmp_path):
    """It assembled a 6000-odd-state matrix (> 600 s, 2.1 GB): now one line, under 1 GB and a minute."""
    (tmp_path / "s.toml").write_text(_edit("kd = 20", "kd = 20\n[sensors]\ndelay_samples = 1000")
                                     .replace("duration = 0.2", "duration = 2.0"))
    _one_line(_ladrc(["analyze", "s.toml", "--no-plots"], tmp_path, timeout=60, memory=1 << 30),
              "sensors.delay_samples: the linearized loop with 1000 sample(s) of delay has 6036 states "
              "(plant 12, delay line 6000, controller 24)")


def test_a_delay_longer_than_the_run_is_refused_in_a_bounded_process(tmp_path):
    (tmp_path / "s.toml").write_text(_edit("kd = 20", "kd = 20\n[sensors]\ndelay_samples = 1000"))
    _one_line(_ladrc(["run", "s.toml", "--out", "o", "--no-plots"], tmp_path, timeout=60, memory=1 << 30),
              "is not shorter than the run")


@pytest.fixture
def silent_server():
    """A TCP server on 127.0.0.1 that accepts connections and never sends a byte (closed after the test)."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    srv.settimeout(0.2)
    held, stop = [], threading.Event()

    def serve() -> None:
        while not stop.is_set():
            try:
                held.append(srv.accept()[0])
            except OSError:
                continue

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield srv.getsockname()[1]
    stop.set()
    thread.join(2)
    for c in held:
        c.close()
    srv.close()


@pytest.mark.slow  # it waits the 10 s out
def test_a_scheduler_that_accepts_and_never_answers_fails_with_one_line(silent_server, tmp_path):
    """Dask's own connect waited for it without a limit (> 90 s): the handshake probe gives up after 10 s."""
    (tmp_path / "study.toml").write_text(SHORT + SWEEP)
    p = _ladrc(["sweep", "study.toml", "--out", "o", "--no-plots", "--scheduler", f"tcp://127.0.0.1:{silent_server}"],
               tmp_path, timeout=60, memory=4 << 30)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr[-2000:]
    assert lines[-1].endswith("did not answer within 10 s (not a Dask scheduler, or a stuck one)"), p.stderr[-2000:]
    assert "Traceback" not in p.stderr


def _read_only_mount_works(path: Path) -> bool:
    if shutil.which("unshare") is None:
        return False
    cmd = f"mount --bind {path} {path} && mount -o remount,bind,ro {path} && ! touch {path}/probe 2>/dev/null"
    return subprocess.run(["unshare", "-m", "sh", "-c", cmd], capture_output=True).returncode == 0


@pytest.mark.slow  # a fresh process, and the warm cache it copies
def test_a_read_only_cache_folder_is_used_without_a_traceback(tmp_path, short_scenario):
    """LADRC_CACHE_DIR on a read-only mount holding this session's warm cache: the run loads it and writes
    nothing there (no traceback; the kernel is not compiled again)."""
    assert main(["run", str(short_scenario), "--out", str(tmp_path / "warm"), "--no-plots"]) == 0  # warm cache
    cache = tmp_path / "cache"
    shutil.copytree(os.environ["LADRC_CACHE_DIR"], cache)
    started = time.time()
    if not _read_only_mount_works(cache):
        pytest.skip("no read-only bind mount here (needs unshare -m)")
    cmd = (f"mount --bind {cache} {cache} && mount -o remount,bind,ro {cache} && "
           f"LADRC_CACHE_DIR={cache} {sys.executable} -m ladrc run {short_scenario} --out {tmp_path / 'o'} --no-plots")
    p = subprocess.run(["unshare", "-m", "sh", "-c", cmd], capture_output=True, text=True, timeout=300,
                       env={**os.environ})
    assert p.returncode == 0, p.stderr[-2000:]
    assert "Traceback" not in p.stderr
    assert "compiling" not in p.stderr  # the cache's kernels were loaded
    assert (tmp_path / "o" / "LADRC.csv").is_file()
    package = Path(ladrc.__file__).parent
    assert not [f for f in package.rglob("*.nbi") if f.stat().st_mtime >= started], "Numba cached beside the sources"
