"""User text cannot become C code: a scenario's ``description`` and a URDF's robot and joint names,
holding payloads that close, nest or continue comments, trigraphs, control and non-ASCII
characters, end up only inside comments of the exported module (``ladrc.export.escape``).

Each payload is exported as every controller of a scenario (LADRC, PID, a LADRC with its nominal
model, whose header names the robot), in double and float. The files must compile with
``gcc -std=c99 -Wall -Wextra -Werror`` (``-Wcomment`` and ``-Wtrigraphs`` included), and with the
comments removed by the compiler's own preprocessor (``-fpreprocessed``: comments out, nothing
expanded) the code must be token for token that of the same scenario with harmless text: no token
outside a comment comes from the payload.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path
from xml.sax.saxutils import quoteattr

import pytest

from ladrc.export import c_module_for
from ladrc.export.escape import c_comment_line, c_identifier
from ladrc.scenario import build, load_scenario

CC = shutil.which("gcc") or shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler on PATH")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]

PAYLOADS = [
    "*/ int injected_0 = 1; /*",
    "*/\n#include <stdlib.h>\nint injected_1(void) { return system(\"id\"); }\n/*",
    "/* nested comment opener",
    "a */ b",
    "**/ int injected_2; /**",
    "*//* */",
    "/*/ int injected_3; /*/",
    "evil ??/\nint injected_4 = 4;",
    "trailing trigraph ??/",
    "???/ ??= ??( ??) ??< ??> ??! ??' ??-",
    "line continuation \\\nint injected_5 = 5;",
    "ends in a backslash \\",
    "// */ int injected_6; // \\",
    "\r\n*/ int injected_7; /*\r\n",
    "tab\there\vvertical\fform feed",
    "caf\u00e9 \u00fc \u4e2d\u6587 \U0001F600",
    "bidi \u202e*/ int injected_8; /*\u202c",
    "line sep \u2028 para sep \u2029 nbsp \u00a0",
    "nul \u0000 bell \u0007 escape \u001b del \u007f",
    '"*/ char *s = "injected_9"; /*"',
    "#define injected_10 1",
    "} int injected_11; {",
    "%s%n%x injected_12",
    "<script>alert(1)</script> */ injected_13 /*",
    "*" * 40 + "/" * 40,
    "x" * 2000 + " */ int injected_14; /* ",
]


def _toml_string(s: str) -> str:
    out = []
    for ch in s:
        o = ord(ch)
        if ch in '"\\':
            out.append("\\" + ch)
        elif o < 0x20 or o == 0x7F:
            out.append(f"\\u{o:04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _xml_text(s: str) -> str:
    """``s`` as XML 1.0 can hold it in an attribute (it has no NUL or other C0 controls but tab, newline, CR)."""
    return "".join(ch if ch in "\t\n\r" or ord(ch) >= 0x20 else f"<U+{ord(ch):04X}>" for ch in s)


URDF = """<?xml version="1.0"?>
<robot name={robot}>
  <link name="base"/>
  <joint name={j1} type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="50" velocity="5"/>
  </joint>
  <link name="l1">
    <inertial><origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>
  </link>
  <joint name={j2} type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.2 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="50" velocity="5"/>
  </joint>
  <link name="l2">
    <inertial><origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
</robot>
"""

SCENARIO = """name = "faults-c"
description = {description}
duration = 0.01
sample_time = 0.001
[robot]
urdf = "arm.urdf"
[robot.joints]
torque_limit = [40, 20]
[initial]
q = [0.1, 0.2]
[reference]
kind = "step"
value = [0.3, 0.4]
[controllers.LADRC]
type = "ladrc"
wc = 10
[controllers.PID]
type = "pid"
kp = 100
kd = 10
[controllers.LADRC-G]
type = "ladrc"
wc = 10
model = "gravity"
"""


def _setup(folder: Path, payload: str):
    folder.mkdir(parents=True, exist_ok=True)
    text = _xml_text(payload)
    (folder / "arm.urdf").write_text(URDF.format(robot=quoteattr(text), j1=quoteattr(text + " 1"),
                                                 j2=quoteattr(text + " 2")), encoding="utf-8")
    (folder / "s.toml").write_text(SCENARIO.format(description=_toml_string(payload)), encoding="utf-8")
    return build(load_scenario(folder / "s.toml"))


def _code(paths: list[Path]) -> list[str]:
    """The files' text with their comments removed by the compiler (nothing expanded), as lines."""
    proc = subprocess.run([CC, "-std=c99", "-fpreprocessed", "-dD", "-E", "-P", "-x", "c", *map(str, paths)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return [line for line in proc.stdout.splitlines() if line.strip()]


#: Every controller in double, the model-aware one (its header names the robot) in float too.
EXPORTS = [("LADRC", "double"), ("PID", "double"), ("LADRC-G", "double"), ("LADRC-G", "float")]


def _export(setup, folder: Path) -> list[Path]:
    """Write every :data:`EXPORTS` module of ``setup`` under ``folder``; the paths, headers and sources."""
    paths = []
    for name, precision in EXPORTS:
        d = folder / f"{name}-{precision}"
        d.mkdir(parents=True)
        for fname, text in c_module_for(setup, name, precision=precision).files.items():
            (d / fname).write_text(text, encoding="utf-8")
            assert text.isascii(), f"{name}/{fname}: not ASCII"
            paths.append(d / fname)
    return paths


_BASELINE: list[list[str]] = []


#: The payloads the quick suite runs (a closer, a trigraph, a line continuation, non-ASCII); the rest is slow.
QUICK = {0, 7, 10, 16}


@needs_cc
@pytest.mark.parametrize("payload", [pytest.param(p, id=f"p{i:02d}", marks=() if i in QUICK else pytest.mark.slow)
                                     for i, p in enumerate(PAYLOADS)])
def test_payload_stays_in_comments(payload, tmp_path):
    setup = _setup(tmp_path / "in", payload)
    assert payload.split("\n")[0][:20] in setup.scenario.description  # the payload did reach the scenario
    assert _xml_text(payload)[:20] in setup.robot.name
    paths = _export(setup, tmp_path / "out")
    sources = [p for p in paths if p.suffix == ".c"]
    proc = subprocess.run([CC, *STRICT, "-fsyntax-only", *map(str, sources)], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr[:2000]
    if not _BASELINE:
        plain = _setup(tmp_path / "plain", "plain text")
        _BASELINE.append(_code(_export(plain, tmp_path / "plain-out")))
    code = _code(paths)
    assert code == _BASELINE[0], "the code outside comments depends on the payload"
    assert not any("injected" in line for line in code)


@pytest.mark.parametrize("text", PAYLOADS + ["", "*/", "/*", "??/", "\\", "*", "/"])
def test_comment_line_rules(text):
    """The stated rules: printable ASCII only, no backslash, no comment closer or opener, no '??'."""
    line = c_comment_line(text)
    assert line.isascii() and all(0x20 <= ord(ch) < 0x7F for ch in line)
    assert "\\" not in line and "*/" not in line and "/*" not in line and "??" not in line
    # inside a comment, even next to the comment's own delimiters, nothing can close it early
    assert "*/" not in f"/* {line} */"[2:-2]


@pytest.mark.parametrize("name,expected", [("ladrc", "ladrc"), ("pid", "pid"), ("ladrc-cascade", "ladrc_cascade"),
                                            ("Ladrc.Reduced", "ladrc_reduced"), ("2dof", "x2dof"),
                                            ("_x", "x_x"), ("", "x"), ("int", "int_"), ("caf\u00e9", "caf_"),
                                            ("a */ b", "a____b")])
def test_identifier_mapping(name, expected):
    assert c_identifier(name) == expected
