"""Hardening (issue 12): a corpus of bad inputs, and the free-motion accuracy of ``substeps = "auto"``.

Every corpus case runs the command line in-process (``main(argv)``, from an empty working
folder) and checks the contract of an invalid input: exit status 2, exactly one line on
stderr naming the culprit, no traceback, and nothing written outside the output folder
(here ``tmp_path/out``; refused runs usually write nothing at all).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ladrc.cli.main import main
from ladrc.controllers import PID
from ladrc.robot import Robot, forward_dynamics, load_urdf
from ladrc.signals import ConstantDisturbance, StepReference
from ladrc.engines import simulate

from conftest import DATA, SHORT

Z1 = (DATA / "z1.urdf").read_text()
# SHORT on the 7-joint Z1 arm (the URDF written next to the scenario as arm.urdf).
Z1_SCENARIO = (SHORT.replace('model = "paper-arm"', 'urdf = "arm.urdf"')
               .replace("q = [0.1, 0.2, 0.3, 0.1, 0.0, 0.0]", "q = 0.1")
               .replace("value = [0.2, 0.3, 0.4, 0.2, 0.1, 0.1]", "value = 0.2")
               .replace("gear_ratio = 160\nmotor_inertia = 2e-4", "gear_ratio = 1"))
CSV_SCENARIO = SHORT.replace('kind = "step"\nvalue = [0.2, 0.3, 0.4, 0.2, 0.1, 0.1]', 'kind = "csv"\nfile = "ref.csv"')
GOOD_CSV = "t," + ",".join(f"q_{j}" for j in range(1, 7)) + "\n0,0,0,0,0,0,0\n1,1,1,1,1,1,1\n"


@dataclass(frozen=True)
class Case:
    """One bad input: files to write in the scenario folder, the command line, the words expected."""

    argv: tuple[str, ...]
    fragment: str
    files: tuple[tuple[str, str | bytes], ...] = ()
    fifo: str | None = None


def scenario_case(old: str, new: str, fragment: str, argv: tuple[str, ...] = ("run", "{s}", "--out", "{out}"),
                  base: str = SHORT, extra: tuple = ()) -> Case:
    assert old in base, old
    return Case(argv, fragment, (("s.toml", base.replace(old, new, 1)),) + extra)


def urdf_case(pattern: str, new: str, fragment: str, count: int = 1) -> Case:
    # an edit to a link's numbers goes to link01, the first that moves (link00, the fixed base, plays no
    # part in the dynamics: a physical check there is a note, test_published_arms)
    head, tail = Z1.split('<link name="link01">', 1)
    tail, k = re.subn(pattern, new, '<link name="link01">' + tail, count=count)
    text = head + tail
    if k == 0:
        text, k = re.subn(pattern, new, Z1, count=count)
    assert k >= 1, pattern
    return Case(("run", "{s}", "--out", "{out}", "--no-plots"), fragment,
                (("s.toml", Z1_SCENARIO), ("arm.urdf", text)))


def csv_case(text: str | bytes, fragment: str) -> Case:
    return Case(("run", "{s}", "--out", "{out}"), fragment, (("s.toml", CSV_SCENARIO), ("ref.csv", text)))


RUN = ("run", "{s}", "--out", "{out}")
NAME_CASES = {
    "name-dotdot": ('name = "short"', 'name = ".."', "name: name '..'"),
    "name-dot": ('name = "short"', 'name = "."', "name: name '.'"),
    "name-parent-path": ('name = "short"', 'name = "../../../x"', "name: name '../../../x'"),
    "name-absolute": ('name = "short"', 'name = "/tmp/x"', "name: name '/tmp/x'"),
    "name-slash": ('name = "short"', 'name = "a/b"', "name: name 'a/b'"),
    "name-backslash": ('name = "short"', 'name = "a\\\\b"', "name: name"),
    "name-65-chars": ('name = "short"', f'name = "{"a" * 65}"', "name: name 'aaaa"),
    "name-500-chars": ('name = "short"', f'name = "{"a" * 500}"', "(502 characters)"),
    "name-nul": ('name = "short"', 'name = "a\\u0000b"', "name: name 'a\\x00b'"),
    "name-empty": ('name = "short"', 'name = ""', "name"),
    "name-option": ('name = "short"', 'name = "-rf"', "name: name '-rf'"),
    "name-space": ('name = "short"', 'name = "my run"', "name: name 'my run'"),
    "name-unicode": ('name = "short"', 'name = "bras-é"', "name: name 'bras-é'"),
    "name-not-string": ('name = "short"', "name = 3", "name"),
    "controller-dotdot": ("[controllers.PID]", "[controllers.'..']", "controllers: name '..'"),
    "controller-path": ("[controllers.PID]", "[controllers.'../../x']", "controllers: name '../../x'"),
    "controller-absolute": ("[controllers.PID]", "[controllers.'/tmp/x']", "controllers: name '/tmp/x'"),
    "controller-500-chars": ("[controllers.PID]", f"[controllers.{'p' * 500}]", "(502 characters)"),
    "controller-nul": ("[controllers.PID]", '[controllers."P\\u0000D"]', "controllers: name 'P\\x00D'"),
    "controller-dot": ("[controllers.PID]", "[controllers.'.']", "controllers: name '.'"),
}
SCHEMA_CASES = {
    "duration-inf": ("duration = 0.2", "duration = inf", "duration: input should be a finite number"),
    "duration-nan": ("duration = 0.2", "duration = nan", "duration: input should be a finite number"),
    "duration-1e308": ("duration = 0.2", "duration = 1e308", "duration: 1e+308 s"),
    "duration-1e7": ("duration = 0.2", "duration = 1e7", "more than the limit 1e+09"),
    "duration-negative": ("duration = 0.2", "duration = -1.0", "duration: input should be greater than 0"),
    "sample-time-zero": ("sample_time = 0.001", "sample_time = 0.0", "sample_time: input should be greater than 0"),
    "sample-time-inf": ("sample_time = 0.001", "sample_time = inf", "sample_time: input should be a finite"),
    "timing-0.5-over-0.4": ("duration = 0.2\nsample_time = 0.001", "duration = 0.5\nsample_time = 0.4",
                            "nearest valid durations are 0.4 s and 0.8 s"),
    "timing-0.5-over-0.3": ("duration = 0.2\nsample_time = 0.001", "duration = 0.5\nsample_time = 0.3",
                            "nearest valid durations are 0.3 s and 0.6 s"),
    "timing-half-sample": ("duration = 0.2", "duration = 0.2005", "nearest valid durations are 0.2 s and 0.201 s"),
    "seed-negative": ("kd = 20", "kd = 20\n[sensors]\nseed = -1", "sensors.seed: input should be greater than or equal to 0"),
    "noise-std-inf": ("kd = 20", "kd = 20\n[sensors]\nnoise_std = inf", "sensors.noise_std: input should be a finite"),
    "noise-std-nan": ("kd = 20", "kd = 20\n[sensors]\nnoise_std = nan", "sensors.noise_std: input should be a finite"),
    "noise-std-negative": ("kd = 20", "kd = 20\n[sensors]\nnoise_std = -0.1", "sensors.noise_std"),
    "delay-huge": ("kd = 20", "kd = 20\n[sensors]\ndelay_samples = 100000", "sensors.delay_samples"),
    "max-speed-inf": ("kd = 20", "kd = 20\n[simulation]\nmax_speed = inf", "simulation.max_speed"),
    "payload-inf": ('model = "paper-arm"', 'model = "paper-arm"\npayload_mass = inf', "robot.payload_mass"),
    "ramp-time-inf": ("kind = \"step\"", "kind = \"step\"\nramp_time = inf", "reference.ramp_time"),
    "smoothing-inf": ("motor_inertia = 2e-4", "motor_inertia = 2e-4\nfriction_smoothing = inf",
                      "robot.joints.friction_smoothing"),
    "misspelled-duration": ("duration = 0.2", "durration = 0.2",
                            "durration: unknown key (value 0.2); did you mean 'duration'? (duration: field required)"),
    "misspelled-sample-time": ("sample_time = 0.001", "sample_tme = 0.001", "did you mean 'sample_time'?"),
    "misspelled-wc": ("wc = 10", "wcc = 10", "controllers.LADRC.wcc: unknown key (value 10); did you mean 'wc'?"),
    "misspelled-gear-ratio": ("gear_ratio = 160", "gear_rato = 160", "did you mean 'gear_ratio'?"),
    "misspelled-section": ("[initial]", "[inital]", "inital: unknown key"),
    "wc-1e200": ("wc = 10", "wc = 1e200", "controllers.LADRC.wc: 1e+200 rad/s is too large"),
    "wo-1e200": ("wc = 10", "wc = 10\nwo = 1e200", "controllers.LADRC.wo: 1e+200 rad/s is too large"),
    "wo-ratio-1e160": ("wc = 10", "wc = 10\nwo_ratio = 1e160", "controllers.LADRC.wo_ratio"),
    "wc-inf": ("wc = 10", "wc = inf", "controllers.LADRC.wc: expected a finite number"),
    "kp-nan": ("kp = 200", "kp = nan", "controllers.PID.kp: expected a finite number"),
    "substeps-zero": ("kd = 20", "kd = 20\n[simulation]\nsubsteps = 0", "simulation.substeps"),
    "substeps-1001": ("kd = 20", "kd = 20\n[simulation]\nsubsteps = 1001", "simulation.substeps"),
    "substeps-word": ("kd = 20", "kd = 20\n[simulation]\nsubsteps = \"fast\"", "simulation.substeps"),
    "not-toml": ("duration = 0.2", "duration = = 0.2", "not valid TOML"),
}
BUDGET_CASES = {
    "stiffness-1e12": ("motor_inertia = 2e-4", "motor_inertia = 2e-4\nstiffness = 1e12",
                       "simulation.substeps: \"auto\" needs 2.93e+04 RK4 steps per sample"),
    "coulomb-1e6": ("motor_inertia = 2e-4", "motor_inertia = 2e-4\ncoulomb_friction = 1e6",
                    "more than the limit 1000"),
    "coulomb-overflow": ("motor_inertia = 2e-4", "motor_inertia = 2e-4\ncoulomb_friction = 1e300\n"
                         "friction_smoothing = 1e-300", "\"auto\" needs inf RK4 steps"),
    "stribeck-overflow": ("motor_inertia = 2e-4", "motor_inertia = 2e-4\nstribeck_friction = 1e308\n"
                          "friction_smoothing = 1e-308", "friction_smoothing: 1e-308 is a subnormal number"),
    "transmission-overflow": ("motor_inertia = 2e-4", "motor_inertia = 2e-4\nstiffness = 1e308\ndamping = 1e308",
                              "\"auto\" needs inf RK4 steps"),
    "rotor-inertia-overflow": ("gear_ratio = 160", "gear_ratio = 1e200",
                               "robot.joints: gear_ratio 1e+200 makes the rotor inertia"),
    "payload-1e300": ('model = "paper-arm"', 'model = "paper-arm"\npayload_mass = 1e300',
                      "robot: the mass matrix D(q = 0) of 'paper-arm' has condition number"),
    "sample-time-1e-9": ("sample_time = 0.001", "sample_time = 1e-9", "--decimate N"),
    "log-memory": ("duration = 0.2", "duration = 2e5", "GiB of memory"),
    "work-limit": ("duration = 0.2\nsample_time = 0.001", "duration = 300.0\nsample_time = 0.001\n[simulation]\n"
                   "substeps = 1000", "3e+08 RK4 steps per controller, more than the limit 2e+08"),
}
# export-c --float: constants outside float's range (b0 = 1e-300 would round to 0, 1e300 to inf).
FLOAT_CASES = {
    "float-b0-tiny": ("wc = 10", "wc = 10\nb0 = 1e-300", "outside float's range"),
    "float-b0-huge": ("wc = 10", "wc = 10\nb0 = 1e300", "outside float's range"),
    "float-kp-huge": ("kp = 200", "kp = 1e39", "outside float's range"),
    "float-kp-tiny": ("kp = 200", "kp = 1e-40", "outside float's range"),
    "float-limit-huge": ("motor_inertia = 2e-4", "motor_inertia = 2e-4\ntorque_limit = 1e300", "outside float's range"),
}
URDF_CASES = {
    "urdf-mass-zero": (r'mass value="[0-9.]+"', 'mass value="0"', "link 'link01': mass must be > 0 kg, got 0.0"),
    "urdf-mass-negative": (r'mass value="[0-9.]+"', 'mass value="-1"', "link 'link01': mass must be > 0 kg, got -1.0"),
    "urdf-mass-nan": (r'mass value="[0-9.]+"', 'mass value="nan"', "link 'link01': mass: value must be a finite"),
    "urdf-mass-abc": (r'mass value="[0-9.]+"', 'mass value="abc"', "link 'link01': mass: value must be a number"),
    "urdf-mass-inf": (r'mass value="[0-9.]+"', 'mass value="inf"', "mass: value must be a finite number"),
    "urdf-mass-missing": (r'<mass value="[0-9.]+"/>', "", "link 'link01': <inertial> needs <mass"),
    "urdf-inertia-nan": (r'ixx="[0-9.]+"', 'ixx="nan"', "link 'link01': inertia: ixx must be a finite number"),
    "urdf-inertia-abc": (r'iyy="[0-9.]+"', 'iyy="abc"', "link 'link01': inertia: iyy must be a number, got 'abc'"),
    "urdf-inertia-not-pd": (r'ixx="[0-9.]+"', 'ixx="0"', "link 'link01': inertia must be positive definite"),
    "urdf-inertia-negative": (r'izz="[0-9.]+"', 'izz="-0.001"', "inertia must be positive definite"),
    "urdf-inertia-triangle": (r'izz="[0-9.]+"', 'izz="1"', "violates the triangle inequality"),
    "urdf-inertia-missing": (r'<inertia ixx[^>]*/>', "", "link 'link01': <inertial> needs <inertia"),
    "urdf-inertial-origin-nan": (r'xyz="-0.00334984 -0.00013615 0.02495843"', 'xyz="nan 0 0"',
                                 "link 'link00' inertial origin: xyz must be three finite numbers"),
    "urdf-joint-type": (r'type="revolute"', 'type="banana"', "joint 'joint1': type 'banana' is not supported"),
    "urdf-planar": (r'type="revolute"', 'type="planar"', "type 'planar' is not supported"),
    "urdf-floating": (r'type="revolute"', 'type="floating"', "type 'floating' is not supported"),
    "urdf-origin-nan": (r'xyz="0 0 0.0585"', 'xyz="0 nan 0.0585"', "joint 'joint1' origin: xyz must be three finite"),
    "urdf-origin-short": (r'xyz="0 0 0.0585"', 'xyz="0 0"', "joint 'joint1' origin: xyz must be three finite"),
    "urdf-axis-abc": (r'<axis xyz="0 0 1"/>', '<axis xyz="a b c"/>', "joint 'joint1' axis: xyz must be three numbers"),
    "urdf-damping-negative": (r'damping="1.0"', 'damping="-1"', "joint 'joint1': damping must be >= 0"),
    "urdf-damping-nan": (r'damping="1.0"', 'damping="nan"', "joint 'joint1': damping must be a finite number"),
    "urdf-effort-abc": (r'effort="30.0"', 'effort="abc"', "joint 'joint1': effort must be a number"),
    "urdf-limits-reversed": (r'lower="-2.6179938779914944" upper="2.6179938779914944"', 'lower="1" upper="-1"',
                             "joint 'joint1': limit lower 1.0 is above upper -1.0"),
    "urdf-no-inertial": (r"(?s)<inertial>.*?</inertial>", "", "moves no inertia", 0),
    "urdf-two-roots": (r'<robot name="z1">', '<robot name="z1"><link name="extra"/>', "Two root links found"),
    "urdf-not-xml": (r"</robot>", "", "not valid XML"),
    "urdf-root": (r"(?s)<robot name=\"z1\">(.*)</robot>", r"<robt>\1</robt>", "root element must be <robot>"),
}
FILE_CASES = {
    "scenario-dev-zero": Case(("run", "/dev/zero", "--out", "{out}"), "scenario: '/dev/zero' is a device"),
    "scenario-fifo": Case(("run", "{dir}/f.toml", "--out", "{out}"), "is a FIFO, expected a regular file",
                          fifo="f.toml"),
    "scenario-folder": Case(("run", "{dir}/d.toml", "--out", "{out}"), "is a folder, expected a regular file",
                            (("d.toml/x", "x"),)),
    "scenario-missing": Case(("run", "{dir}/missing.toml", "--out", "{out}"), "No such file"),
    "scenario-not-utf8": Case(RUN, "is not UTF-8 text", (("s.toml", b'name = "\xff"\n'),)),
    "scenario-too-large": Case(RUN, "larger than the limit 1 MiB", (("s.toml", SHORT + "#" * (1 << 20)),)),
    "scenario-nul-path": Case(("run", "a\0b.toml", "--out", "{out}"), "scenario: a NUL character"),
    "scenario-unknown-builtin": Case(("run", "paper-trackin", "--out", "{out}"), "unknown built-in 'paper-trackin'"),
    "urdf-fifo": Case(("run", "{s}", "--out", "{out}"), "robot.urdf:", (("s.toml", Z1_SCENARIO),), fifo="arm.urdf"),
    "urdf-dev-zero": Case(RUN, "robot.urdf: '/dev/zero' is a device",
                          (("s.toml", Z1_SCENARIO.replace('"arm.urdf"', '"/dev/zero"')),)),
    "urdf-not-utf8": Case(RUN, "robot.urdf:", (("s.toml", Z1_SCENARIO), ("arm.urdf", b"<robot>\xfe</robot>"))),
    "urdf-missing": Case(RUN, "robot.urdf: cannot read", (("s.toml", Z1_SCENARIO),)),
    "urdf-folder": Case(RUN, "is a folder", (("s.toml", Z1_SCENARIO), ("arm.urdf/x", "x"))),
    "csv-fifo": Case(RUN, "reference.file:", (("s.toml", CSV_SCENARIO),), fifo="ref.csv"),
    "csv-dev-zero": Case(RUN, "reference.file: '/dev/zero' is a device",
                         (("s.toml", CSV_SCENARIO.replace('"ref.csv"', '"/dev/zero"')),)),
    "csv-not-utf8": csv_case(b"t,q_1\n\xff\n", "reference.file:"),
    "csv-header-60mb-truncated": csv_case("t," + "x" * (6 << 20) + "\n0,0\n", "characters)"),
    "csv-not-numeric": csv_case(GOOD_CSV + "2,a,b,c,d,e,f\n", "is not a numeric CSV"),
    "csv-nan": csv_case(GOOD_CSV + "2,nan,0,0,0,0,0\n", "contains non-finite values"),
    "csv-decreasing-t": csv_case(GOOD_CSV + "0.5,0,0,0,0,0,0\n", "column t must be strictly increasing"),
    "disturbance-fifo": Case(RUN, "disturbance.file:", (("s.toml", SHORT.replace(
        "[controllers.LADRC]", '[disturbance]\nkind = "csv"\nfile = "d.csv"\n[controllers.LADRC]')),), fifo="d.csv"),
}
OUT_CASES = {
    "run-out-is-file": Case(("run", "{s}", "--out", "{s}"), "--out: '{s}' is a file, not a folder",
                            (("s.toml", SHORT),)),
    "run-out-under-file": Case(("run", "{s}", "--out", "{s}/x"), "(a part of the path is a file)", (("s.toml", SHORT),)),
    "run-out-proc": Case(("run", "{s}", "--out", "/proc/x"), "--out: cannot create the folder '/proc/x'",
                         (("s.toml", SHORT),)),
    "run-out-nul": Case(("run", "{s}", "--out", "a\0b"), "--out: a NUL character", (("s.toml", SHORT),)),
    "run-out-overwrites-scenario": Case(("run", "{dir}/scenario.toml", "--out", "{dir}"),
                                        "would overwrite an input file", (("scenario.toml", SHORT),)),
    "run-out-overwrites-csv": Case(("run", "{dir}/s.toml", "--out", "{dir}"), "would overwrite an input file",
                                   (("s.toml", CSV_SCENARIO.replace("ref.csv", "LADRC.csv")),
                                    ("LADRC.csv", GOOD_CSV))),
    "paper-out-is-file": Case(("paper", "--out", "{s}"), "--out: '{s}' is a file", (("s.toml", SHORT),)),
    "paper-out-proc": Case(("paper", "--out", "/proc/x"), "--out: cannot create the folder '/proc/x'"),
    "export-out-is-file": Case(("export-c", "{s}", "--controller", "LADRC", "--out", "{s}"), "is a file",
                               (("s.toml", SHORT),)),
    "export-out-proc": Case(("export-c", "{s}", "--controller", "LADRC", "--out", "/proc/x/c"),
                            "--out: cannot create the folder", (("s.toml", SHORT),)),
    "export-controller-path": Case(("export-c", "{s}", "--controller", "../../x"),
                                   "--controller: no controller named '../../x'", (("s.toml", SHORT),)),
    "analyze-out-is-file": Case(("analyze", "{s}", "--out", "{s}"), "is a file, not a folder", (("s.toml", SHORT),)),
    "analyze-out-under-file": Case(("analyze", "{s}", "--out", "{s}/a"), "a part of the path is a file",
                                   (("s.toml", SHORT),)),
    "analyze-out-proc": Case(("analyze", "{s}", "--out", "/proc/x"), "cannot create the folder '/proc/x'",
                             (("s.toml", SHORT),)),
    "analyze-huge-gains": Case(("analyze", "{s}", "--out", "{out}"), "controllers.LADRC.wc: 1e+200 rad/s",
                               (("s.toml", SHORT.replace("wc = 10", "wc = 1e200")),)),
    "analyze-huge-xi": Case(("analyze", "{s}", "--no-plots"), "analyze: the linear analysis of 'LADRC' failed",
                            (("s.toml", SHORT.replace("wc = 10", "wc = 10\nxi = 1e300")),)),
    "analyze-wc-1e150": Case(("analyze", "{s}", "--no-plots"), "are out of a numerically usable range",
                             (("s.toml", SHORT.replace("wc = 10", "wc = 1e150")),)),
    # (PID is analyzed since the coupled analysis; an unknown controller is the bad input)
    "analyze-unknown-controller": Case(("analyze", "{s}", "--controller", "NOPE", "--no-plots"), "no controller named 'NOPE'",
                              (("s.toml", SHORT),)),
    "decimate-zero": Case(("run", "{s}", "--decimate", "0"), "--decimate: expected an integer from 1 to 1000000000, got '0'",
                          (("s.toml", SHORT),)),
    "decimate-word": Case(("run", "{s}", "--decimate", "ten"), "--decimate: expected an integer from 1",
                          (("s.toml", SHORT),)),
    "paper-decimate-negative": Case(("paper", "--decimate", "-3"), "--decimate"),
    "bench-log-memory": Case(("bench", "{s}", "--repeat", "1"), "GiB of memory",
                             (("s.toml", SHORT.replace("duration = 0.2", "duration = 2e5")),)),
    "bench-repeat-zero": Case(("bench", "{s}", "--repeat", "0"), "--repeat: expected an integer from 1 to 1000, got '0'", (("s.toml", SHORT),)),
    "unknown-engine": Case(("run", "{s}", "--engine", "fast"), "--engine: invalid choice", (("s.toml", SHORT),)),
}

CORPUS: dict[str, Case] = {}
CORPUS.update({k: scenario_case(*v, argv=RUN) for k, v in NAME_CASES.items()})
CORPUS.update({k: scenario_case(*v, argv=RUN) for k, v in SCHEMA_CASES.items()})
CORPUS.update({k: scenario_case(*v, argv=RUN) for k, v in BUDGET_CASES.items()})
CORPUS.update({k: scenario_case(*v, argv=("export-c", "{s}", "--controller", "LADRC" if "b0" in k else "PID",
                                          "--out", "{out}", "--float")) for k, v in FLOAT_CASES.items()})
CORPUS.update({k: urdf_case(*v) for k, v in URDF_CASES.items()})
CORPUS.update(FILE_CASES)
CORPUS.update(OUT_CASES)


def _files_under(root: Path) -> set[Path]:
    return {p for p in root.rglob("*")}


@pytest.mark.parametrize("case", list(CORPUS.values()), ids=list(CORPUS))
def test_bad_input_exits_2_with_one_line(case: Case, tmp_path, monkeypatch, capsys):
    folder = tmp_path / "in"
    folder.mkdir()
    for name, content in case.files:
        p = folder / name
        p.parent.mkdir(parents=True, exist_ok=True)
        (p.write_bytes if isinstance(content, bytes) else p.write_text)(content)
    if case.fifo is not None:
        os.mkfifo(folder / case.fifo)
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    out = tmp_path / "out"
    subs = {"{s}": str(folder / "s.toml"), "{out}": str(out), "{dir}": str(folder)}
    argv = [a for a in case.argv]
    for key, value in subs.items():
        argv = [a.replace(key, value) for a in argv]
    fragment = case.fragment
    for key, value in subs.items():
        fragment = fragment.replace(key, value)
    before = _files_under(tmp_path)
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse
        status = exc.code
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert status == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert fragment in lines[0], lines[0]
    new = _files_under(tmp_path) - before
    assert all(p == out or out in p.parents for p in new), sorted(map(str, new))


def test_the_corpus_is_large_enough():
    assert len(CORPUS) >= 100


@pytest.mark.parametrize("engine", ["compiled", "pinocchio"])
def test_decimate_logs_every_nth_sample(short_scenario, tmp_path, engine):
    """--decimate N reaches the engine: rows at samples 0, N, 2N, ... (200 samples, N = 2: 101 rows)."""
    out = tmp_path / "o"
    assert main(["run", str(short_scenario), "--out", str(out), "--no-plots", "--decimate", "2",
                 "--engine", engine]) == 0
    table = np.loadtxt(out / "PID.csv", delimiter=",", skiprows=1)
    assert table.shape[0] == 101
    np.testing.assert_allclose(table[:, 0], np.arange(101) * 2e-3, atol=1e-15)


def test_urdfdom_messages_are_captured(tmp_path, capfd):
    """urdfdom prints its own errors on file descriptor 2: they go into our one line, not beside it."""
    (tmp_path / "arm.urdf").write_text(Z1.replace('<robot name="z1">', '<robot name="z1"><link name="extra"/>'))
    (tmp_path / "s.toml").write_text(Z1_SCENARIO)
    assert main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capfd.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Two root links found" in err


def test_name_rule_accepts_the_documented_characters(tmp_path):
    from ladrc.scenario import load_scenario_text

    for name in ("a", "my-arm_2.v1", "_x", "9" * 64, "A.b-c_d"):
        assert load_scenario_text(SHORT.replace('name = "short"', f'name = "{name}"'), "t", tmp_path).scenario.name == name


def test_whole_sample_durations_are_accepted(tmp_path):
    from ladrc.scenario import load_scenario_text

    for duration, h in ((0.2, 0.001), (0.3, 0.1), (20.0, 0.001), (1.0, 1 / 3)):
        text = SHORT.replace("duration = 0.2", f"duration = {duration!r}").replace("sample_time = 0.001",
                                                                                   f"sample_time = {h!r}")
        assert load_scenario_text(text, "t", tmp_path).scenario.duration == duration


def test_float_export_of_ordinary_constants_still_works(short_scenario, tmp_path):
    assert main(["export-c", str(short_scenario), "--controller", "LADRC", "--out", str(tmp_path / "c"),
                 "--float"]) == 0
    assert "f," in (tmp_path / "c" / "ladrc.c").read_text()


# --------------------------------------------------------------------------- free-motion accuracy

H = 1e-3


def _reference(robot: Robot, q0: np.ndarray, v0: np.ndarray, t: np.ndarray) -> np.ndarray:
    """DOP853 (rtol = atol = 1e-12) of D q̈ + B v + G + F_v v = 0, rows = t, columns = q."""
    n = robot.n

    def rhs(_t, x):
        return np.concatenate([x[n:], forward_dynamics(robot, x[:n], x[n:], np.zeros(n))])

    sol = solve_ivp(rhs, (t[0], t[-1]), np.concatenate([q0, v0]), method="DOP853", rtol=1e-12, atol=1e-12, t_eval=t)
    assert sol.success
    return sol.y[:n].T


def _free_motion(robot: Robot, q0, v0, substeps, engine="pinocchio"):
    n = robot.n
    args = (robot, PID(H, np.zeros(n)), StepReference(np.zeros(n)), ConstantDisturbance(np.zeros(n)), q0, v0, 1.0, H)
    if engine == "compiled":
        from ladrc.compiled import simulate_compiled

        return simulate_compiled(*args, substeps=substeps, on_divergence="return")
    return simulate(*args, substeps=substeps, on_divergence="return")


Z1_Q0 = np.array([0.3, 1.2, -1.0, 0.5, 0.2, -0.4, -0.6])


@pytest.fixture(scope="module")
def z1_bare() -> Robot:
    """The Z1 (7 joints, 0.28-1.19 kg links) without its URDF damping: only gravity, Coriolis and inertia."""
    robot = load_urdf(DATA / "z1.urdf")
    return robot.replace(viscous_friction=np.zeros(robot.n))


@pytest.mark.slow
def test_auto_substeps_meets_1e6_on_the_light_z1_arm(z1_bare):
    # On the compiled engine: the count is the run's Timing, the same for both engines
    # (tests/test_timing.py), and the engines agree to 1e-12 rad at any count (tests/test_conformance.py).
    engine = "compiled"
    q0, v0 = Z1_Q0, np.zeros(7)
    auto = _free_motion(z1_bare, q0, v0, "auto", engine)
    one = _free_motion(z1_bare, q0, v0, 1, engine)
    assert auto.diverged is None and auto.t[-1] == pytest.approx(1.0)
    assert np.abs(auto.v).max() > 10.0  # the light wrist really swings
    ref = _reference(z1_bare, q0, v0, auto.t)
    # One RK4 step per sample (the old rule's choice) misses by 2.4e-6 rad; "auto" takes 2 (1.5e-7 rad).
    assert np.abs(one.q - ref).max() > 1e-6
    assert auto.substeps > 1
    assert np.abs(auto.q - ref).max() < 1e-6


@pytest.mark.slow
def test_auto_substeps_on_the_damped_z1_arm_is_stable_and_accurate():
    """With the URDF's joint damping (1-2 N·m·s/rad on 1e-4 kg·m² wrist inertias) one step per sample
    is unstable; "auto" takes enough for both stability and 1e-6 rad."""
    robot = load_urdf(DATA / "z1.urdf")
    q0, v0 = Z1_Q0, np.zeros(7)
    auto = _free_motion(robot, q0, v0, "auto")
    assert _free_motion(robot, q0, v0, 1).diverged is not None
    ref = _reference(robot, q0, v0, auto.t)
    assert auto.diverged is None and np.abs(auto.q - ref).max() < 1e-6
