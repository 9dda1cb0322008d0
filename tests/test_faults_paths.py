"""Writes that cannot escape: every command × every hazard at one of its output paths.

The contract (README, "What is invalid input"): every output goes through
``ladrc.files.write_output`` (a temporary file in its folder, renamed into place); what sits at
an output path is checked before any work and refused with one line, exit status 2: a symbolic
link (dangling too), a file with more than one hard link, a FIFO, socket or device (never
opened), a folder; no command writes over one of its own input files, whatever its name
(compared by resolved path and by ``(st_dev, st_ino)``); ``--out ""`` is an error.

Every case asserts: the exit status, exactly one line on stderr naming the path and the
problem, no traceback, the file outside the output folder byte-for-byte unchanged, the hazard
still in place (a link still a link, nothing created through a dangling one), no temporary file
left, nothing written outside the output folder. Then the results database: a full disk while
recording (``RLIMIT_FSIZE``) is exit 1 with one line and the next run completes the study; a
results table holding a value its column cannot hold is exit 2, reported as damaged with
``--restart`` offered.
"""

from __future__ import annotations

import os
import shutil
import socket
import sqlite3
import stat
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from ladrc.cli.main import main
from ladrc.files import write_output
from ladrc.studies.runner import run_sweep
from ladrc.studies.store import RESULTS_FILE
from ladrc.studies.sweep import load_study

from conftest import SHORT

OUTSIDE = b"the user's own file, not an output of any command\n"
SWEEP = textwrap.dedent("""
    [sweep]
    samples = 2
    seed = 3
    engine = "pinocchio"
    tolerance = { rms_error = 0.05 }
    [sweep.vary]
    "robot.payload_mass" = { dist = "uniform", low = 0.0, high = 3.0 }
""")
STEP = 'kind = "step"\nvalue = [0.2, 0.3, 0.4, 0.2, 0.1, 0.1]'
GOOD_CSV = "t," + ",".join(f"q_{j}" for j in range(1, 7)) + "\n0,0,0,0,0,0,0\n1,1,1,1,1,1,1\n"


def _csv_scenario(file: str) -> str:
    """SHORT with its reference read from ``file``."""
    return SHORT.replace(STEP, f'kind = "csv"\nfile = "{file}"')


def _log_csv() -> str:
    """A 6-joint log that ``read_log`` accepts (t, q_j, tau_j at the scenario's 1 ms), long enough for
    the identification's window."""
    t = np.arange(1500) * 0.001
    cols = [t] + [0.1 * np.sin((j + 1) * 3 * t) for j in range(6)] + [np.cos((j + 1) * 3 * t) for j in range(6)]
    head = "t," + ",".join(f"q_{j}" for j in range(1, 7)) + "," + ",".join(f"tau_{j}" for j in range(1, 7))
    return head + "\n" + "\n".join(",".join(repr(float(x)) for x in row) for row in np.column_stack(cols)) + "\n"


LOG = _log_csv()


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """The output folder of a complete two-sample sweep (read-only: copy it)."""
    root = tmp_path_factory.mktemp("recorded")
    (root / "study.toml").write_text(SHORT + SWEEP)
    run_sweep(load_study(root / "study.toml"), root / "rec", workers=0)
    return root / "rec"


@pytest.fixture
def work(tmp_path, monkeypatch) -> Path:
    """A working folder (the current one) with a scenario, a study, a log and a file of the user's."""
    (tmp_path / "s.toml").write_text(SHORT)
    (tmp_path / "study.toml").write_text(SHORT + SWEEP)
    (tmp_path / "log.csv").write_text(LOG)
    (tmp_path / "outside.txt").write_bytes(OUTSIDE)
    (tmp_path / "out").mkdir()
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    return tmp_path


def _tree(root: Path, skip: Path) -> dict[str, bytes]:
    """Every regular file under ``root`` but not under ``skip``, with its bytes."""
    return {str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*")
            if p.is_file() and not p.is_symlink() and skip not in p.parents and p != skip}


def _entries(folder: Path) -> dict[str, tuple[int, int, int]]:
    """Everything under ``folder`` (links and special files too, not followed): name -> (mode, size, mtime_ns)."""
    return {str(p.relative_to(folder)): (st.st_mode, st.st_size, st.st_mtime_ns)
            for p in folder.rglob("*") for st in [os.lstat(p)]}


def _one_line(capsys, code: int, expected: int, *fragments: str) -> str:
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert code == expected, captured
    assert "Traceback" not in captured.err + captured.out
    assert len(lines) == 1, captured.err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


# ---------------------------------------------------------------------------------------------- commands

@dataclass(frozen=True)
class Command:
    """A command line that writes into ``out`` (relative to the working folder), and some of its outputs."""

    argv: tuple[str, ...]
    out: str
    targets: tuple[str, ...]
    needs_sweep: bool = False


COMMANDS = {
    "run": Command(("run", "s.toml", "--out", "out", "--no-plots"), "out",
                   ("out/metrics.json", "out/scenario.toml", "out/LADRC.csv")),
    "run-plots": Command(("run", "s.toml", "--out", "out"), "out", ("out/report.html",)),
    "paper": Command(("paper", "--out", "out"), "out", ("out/report.html", "out/paper-tracking/metrics.json")),
    "sweep": Command(("sweep", "study.toml", "--out", "out", "--workers", "0", "--format", "csv"), "out",
                     ("out/study.toml", "out/summary.md", "out/results.csv", "out/sweep_pass_share.png",
                      "out/results.sqlite", "out/results.sqlite-wal")),
    "sweep-report": Command(("sweep-report", "rec", "--format", "parquet"), "rec",
                            ("rec/summary.md", "rec/results.parquet", "rec/sweep_distributions.png"), True),
    "sweep-report-out": Command(("sweep-report", "rec", "--out", "out", "--no-plots"), "out", ("out/summary.md",),
                                True),
    "tune": Command(("tune", "s.toml", "--out", "out/tuned.toml"), "out", ("out/tuned.toml",)),
    "export-c": Command(("export-c", "s.toml", "--controller", "LADRC", "--out", "out"), "out",
                        ("out/ladrc.h", "out/ladrc.c")),
    "analyze": Command(("analyze", "s.toml", "--out", "out"), "out", ("out/analysis.json", "out/bode.png")),
    "identify": Command(("identify", "log.csv", "--scenario", "s.toml", "--out", "out"), "out",
                        ("out/identified.toml", "out/identified.json")),
    "identify-excite": Command(("identify", "--excite", "s.toml", "--out", "out"), "out",
                               ("out/excite.toml", "out/excite_reference.csv")),
}


def _symlink(work: Path, target: Path) -> None:
    os.symlink(work / "outside.txt", target)


def _dangling(work: Path, target: Path) -> None:
    os.symlink(work / "missing.txt", target)


def _hardlink(work: Path, target: Path) -> None:
    os.link(work / "outside.txt", target)


def _fifo(work: Path, target: Path) -> None:
    os.mkfifo(target)


def _socket(work: Path, target: Path) -> None:
    with socket.socket(socket.AF_UNIX) as s:  # bound by its relative name: AF_UNIX paths are short
        s.bind(str(target.relative_to(work)))


def _device(work: Path, target: Path) -> None:
    try:  # a character device like /dev/null (1, 3): writes to it would vanish
        os.mknod(target, stat.S_IFCHR | 0o600, os.makedev(1, 3))
    except (OSError, AttributeError) as exc:
        pytest.skip(f"cannot create a device node here ({exc})")


def _folder(work: Path, target: Path) -> None:
    target.mkdir()
    (target / "keep.txt").write_bytes(OUTSIDE)


HAZARDS = {
    "symlink-to-outside": (_symlink, "is a symbolic link (to"),
    "dangling-symlink": (_dangling, "which does not exist); refusing to write through it"),
    "hardlink-to-outside": (_hardlink, "has 2 hard links"),
    "fifo": (_fifo, "is a FIFO, not a regular file; refusing to open it"),
    "socket": (_socket, "is a socket, not a regular file"),
    "device": (_device, "is a device, not a regular file; refusing to open it"),
    "folder-in-the-way": (_folder, "is a folder, where a file is to be written"),
}


def _still_there(work: Path, hazard: str, target: Path) -> None:
    """The hazard is as it was placed: nothing replaced it, nothing was written through it."""
    st = os.lstat(target)
    assert (work / "outside.txt").read_bytes() == OUTSIDE
    if hazard in ("symlink-to-outside", "dangling-symlink"):
        assert stat.S_ISLNK(st.st_mode)
        assert not (work / "missing.txt").exists()          # not created through the dangling link
    elif hazard == "hardlink-to-outside":
        assert st.st_nlink == 2 and os.path.samefile(target, work / "outside.txt")
    elif hazard == "fifo":
        assert stat.S_ISFIFO(st.st_mode)
    elif hazard == "socket":
        assert stat.S_ISSOCK(st.st_mode)
    elif hazard == "device":
        assert stat.S_ISCHR(st.st_mode) and st.st_rdev == os.makedev(1, 3)
    else:
        assert stat.S_ISDIR(st.st_mode) and os.listdir(target) == ["keep.txt"]
        assert (target / "keep.txt").read_bytes() == OUTSIDE


def _no_temporary_files(root: Path) -> None:
    left = [p for p in root.rglob(".*") if ".tmp" in p.name or p.name.startswith(".ladrc-write-test-")]
    assert not left, left


CASES = [(c, t, h) for c, cmd in COMMANDS.items() for t in cmd.targets for h in HAZARDS]
#: Each command's first output × every hazard runs in the quick suite, its other outputs in the full one.
_QUICK = {(c, cmd.targets[0]) for c, cmd in COMMANDS.items()}


@pytest.mark.parametrize("command, target, hazard", [
    pytest.param(c, t, h, id=f"{c}:{t}:{h}", marks=() if (c, t) in _QUICK else pytest.mark.slow) for c, t, h in CASES])
def test_a_hazard_at_an_output_path_is_refused_with_one_line(work, capsys, request, command, target, hazard):
    cmd = COMMANDS[command]
    if cmd.needs_sweep:
        shutil.copytree(request.getfixturevalue("recorded"), work / "rec")
    path = work / target
    path.parent.mkdir(parents=True, exist_ok=True)
    make, fragment = HAZARDS[hazard]
    make(work, path)
    before, inside = _tree(work, work / cmd.out), _entries(work / cmd.out)
    line = _one_line(capsys, main(list(cmd.argv)), 2, fragment, Path(target).name)
    if Path(target).name.startswith(RESULTS_FILE):
        assert "--restart" in line                       # the results database: set aside to start over
    _still_there(work, hazard, path)
    _no_temporary_files(work)
    assert _tree(work, work / cmd.out) == before        # nothing written outside the output folder
    assert _entries(work / cmd.out) == inside            # nor in it: refused before any work


# ---------------------------------------------------------------------------------------------- inputs


def _place(text: str, name: str):
    """Setup: write ``text`` (an input) at ``name``."""
    def make(work: Path) -> Path:
        (work / name).parent.mkdir(parents=True, exist_ok=True)
        (work / name).write_text(text)
        return work / name
    return make


def _hardlinked(source: str, name: str):
    """Setup: a hard link of the input ``source`` at the output path ``name``."""
    def make(work: Path) -> Path:
        os.link(work / source, work / name)
        return work / source
    return make


def _symlinked(source: str, name: str):
    """Setup: a symbolic link to the input ``source`` at the output path ``name``."""
    def make(work: Path) -> Path:
        os.symlink(work / source, work / name)
        return work / source
    return make


def _both(*makes):
    def make(work: Path) -> Path:
        return [m(work) for m in makes][-1]
    return make


def _with_sweep(make):
    """The recorded sweep copied to ``rec`` first (``sweep-report``'s input)."""
    make.needs_sweep = True
    return make


INPUT_CASES = {
    "run:scenario-named-scenario.toml": (("run", "out/scenario.toml", "--out", "out", "--no-plots"),
                                         _place(SHORT, "out/scenario.toml")),
    "run:reference-csv-named-LADRC.csv": (("run", "csv.toml", "--out", "out", "--no-plots"),
                                          _both(_place(_csv_scenario("out/LADRC.csv"), "csv.toml"),
                                                _place(GOOD_CSV, "out/LADRC.csv"))),
    "run:scenario-hardlinked-as-metrics.json": (("run", "s.toml", "--out", "out", "--no-plots"),
                                                _hardlinked("s.toml", "out/metrics.json")),
    "run:scenario-symlinked-as-PID.csv": (("run", "s.toml", "--out", "out", "--no-plots"),
                                          _symlinked("s.toml", "out/PID.csv")),
    "sweep:base-scenario-named-study.toml": (("sweep", "base.toml", "--out", "out", "--workers", "0"),
                                             _both(_place('[sweep]\nscenario = "out/study.toml"\n' + SWEEP.replace(
                                                 "[sweep]\n", "", 1), "base.toml"),
                                                 _place(SHORT, "out/study.toml"))),
    "sweep:reference-csv-named-results.csv": (("sweep", "csvstudy.toml", "--out", "out", "--workers", "0",
                                               "--format", "csv"),
                                              _both(_place(_csv_scenario("out/results.csv") + SWEEP, "csvstudy.toml"),
                                                    _place(GOOD_CSV, "out/results.csv"))),
    "sweep:study-hardlinked-as-summary.md": (("sweep", "study.toml", "--out", "out", "--workers", "0"),
                                             _hardlinked("study.toml", "out/summary.md")),
    "sweep:reference-csv-hardlinked-as-results.sqlite": (
        ("sweep", "csvstudy.toml", "--out", "out", "--workers", "0"),
        _both(_place(_csv_scenario("ref.csv") + SWEEP, "csvstudy.toml"), _place(GOOD_CSV, "ref.csv"),
              _hardlinked("ref.csv", "out/results.sqlite"))),
    "sweep-report:results-hardlinked-as-summary.md": (("sweep-report", "rec", "--out", "out"),
                                                      _with_sweep(_hardlinked("rec/results.sqlite",
                                                                              "out/summary.md"))),
    "sweep-report:results-symlinked-as-results.csv": (("sweep-report", "rec", "--out", "out", "--format", "csv"),
                                                      _with_sweep(_symlinked("rec/results.sqlite",
                                                                             "out/results.csv"))),
    "tune:scenario-named-like-its-output": (("tune", "out/tuned.toml", "--out", "out/tuned.toml"),
                                            _place(SHORT, "out/tuned.toml")),
    "tune:scenario-hardlinked-as-output": (("tune", "s.toml", "--out", "out/tuned.toml"),
                                           _hardlinked("s.toml", "out/tuned.toml")),
    "tune:scenario-symlinked-as-output": (("tune", "s.toml", "--out", "out/tuned.toml"),
                                          _symlinked("s.toml", "out/tuned.toml")),
    "export-c:scenario-named-ladrc.h": (("export-c", "out/ladrc.h", "--controller", "LADRC", "--out", "out"),
                                        _place(SHORT, "out/ladrc.h")),
    "export-c:scenario-hardlinked-as-pid.c": (("export-c", "s.toml", "--controller", "PID", "--out", "out"),
                                              _hardlinked("s.toml", "out/pid.c")),
    "analyze:scenario-named-analysis.json": (("analyze", "out/analysis.json", "--out", "out"),
                                             _place(SHORT, "out/analysis.json")),
    "analyze:scenario-symlinked-as-stability_range.png": (("analyze", "s.toml", "--out", "out"),
                                                          _symlinked("s.toml", "out/stability_range.png")),
    "identify:log-named-identified.json": (("identify", "out/identified.json", "--scenario", "s.toml",
                                            "--out", "out"), _place(LOG, "out/identified.json")),
    "identify:scenario-named-identified.toml": (("identify", "log.csv", "--scenario", "out/identified.toml",
                                                 "--out", "out"), _place(SHORT, "out/identified.toml")),
    "identify:log-hardlinked-as-identified.toml": (("identify", "log.csv", "--scenario", "s.toml", "--out", "out"),
                                                   _hardlinked("log.csv", "out/identified.toml")),
    "identify:log-symlinked-as-identified.json": (("identify", "log.csv", "--scenario", "s.toml", "--out", "out"),
                                                  _symlinked("log.csv", "out/identified.json")),
    "excite:scenario-named-excite.toml": (("identify", "--excite", "out/excite.toml", "--out", "out"),
                                          _place(SHORT, "out/excite.toml")),
    "excite:reference-csv-named-excite_reference.csv": (("identify", "--excite", "csv.toml", "--out", "out"),
                                                        _both(_place(_csv_scenario("out/excite_reference.csv"),
                                                                     "csv.toml"),
                                                              _place(GOOD_CSV, "out/excite_reference.csv"))),
    "excite:scenario-hardlinked-as-excite_reference.csv": (("identify", "--excite", "s.toml", "--out", "out"),
                                                           _hardlinked("s.toml", "out/excite_reference.csv")),
}


@pytest.mark.parametrize("case", list(INPUT_CASES))
def test_no_command_overwrites_one_of_its_inputs_whatever_its_name(work, capsys, request, case):
    argv, make = INPUT_CASES[case]
    if getattr(make, "needs_sweep", False):
        shutil.copytree(request.getfixturevalue("recorded"), work / "rec")
    protected = make(work)
    before = _tree(work, work / "__none__")
    stats = {p: os.lstat(p) for p in [*(work / "out").rglob("*"), protected]}
    _one_line(capsys, main(list(argv)), 2, "would overwrite an input file of this run (",
              "); choose another output folder")
    assert _tree(work, work / "__none__") == before            # the input and everything else unchanged
    for p, st in stats.items():
        now = os.lstat(p)
        assert (now.st_ino, now.st_mode, now.st_nlink) == (st.st_ino, st.st_mode, st.st_nlink), p
    _no_temporary_files(work)


def test_a_sweep_run_from_its_own_copy_leaves_it_alone(work, capsys):
    """``ladrc sweep DIR/study.toml --out DIR`` (the copy it wrote) is a rerun, not an overwrite."""
    assert main(["sweep", "study.toml", "--out", "out", "--workers", "0", "--no-plots"]) == 0
    copy = work / "out" / "study.toml"
    st, text = copy.stat(), copy.read_bytes()
    assert main(["sweep", "out/study.toml", "--out", "out", "--workers", "0", "--no-plots"]) == 0
    assert "all 2 samples were already recorded" in capsys.readouterr().out
    assert copy.read_bytes() == text and copy.stat().st_ino == st.st_ino and copy.stat().st_mtime_ns == st.st_mtime_ns


def test_a_symlinked_folder_inside_the_output_folder_is_refused(work, capsys):
    (work / "elsewhere").mkdir()
    os.symlink(work / "elsewhere", work / "out" / "paper-tracking")
    _one_line(capsys, main(["paper", "--out", "out"]), 2, "'out/paper-tracking' is a symbolic link")
    assert os.listdir(work / "elsewhere") == []


# ---------------------------------------------------------------------------------------------- --out ""

EMPTY_OUT = {
    "run": ("run", "s.toml", "--out", ""),
    "paper": ("paper", "--out", ""),
    "sweep": ("sweep", "study.toml", "--out", ""),
    "sweep-report": ("sweep-report", "out", "--out", ""),
    "sweep-report-dir": ("sweep-report", ""),
    "tune": ("tune", "s.toml", "--out", ""),
    "export-c": ("export-c", "s.toml", "--controller", "LADRC", "--out", ""),
    "analyze": ("analyze", "s.toml", "--out", ""),
    "identify": ("identify", "log.csv", "--scenario", "s.toml", "--out", ""),
    "identify-excite": ("identify", "--excite", "s.toml", "--out", ""),
    "run-blank": ("run", "s.toml", "--out", "  "),
}


@pytest.mark.parametrize("case", list(EMPTY_OUT))
def test_an_empty_output_path_is_exit_2(work, capsys, case):
    before = _tree(work, work / "__none__")
    code = main(list(EMPTY_OUT[case]))  # a refused option is returned as the exit status, not raised
    _one_line(capsys, code, 2, "expected a path, got '")
    assert _tree(work, work / "__none__") == before and sorted(os.listdir(work / "out")) == []


OUT_ITSELF = {
    "dangling-symlink": (lambda work: os.symlink(work / "missing", work / "o"), "is a symbolic link to a folder that "
                         "does not exist"),
    "fifo": (lambda work: os.mkfifo(work / "o"), "'o' is a file, not a folder"),
    "file": (lambda work: (work / "o").write_bytes(OUTSIDE), "'o' is a file, not a folder"),
}
OUT_COMMANDS = {"run": ("run", "s.toml", "--out", "o"), "sweep": ("sweep", "study.toml", "--out", "o"),
                "export-c": ("export-c", "s.toml", "--controller", "PID", "--out", "o"),
                "identify-excite": ("identify", "--excite", "s.toml", "--out", "o")}


@pytest.mark.parametrize("command", list(OUT_COMMANDS))
@pytest.mark.parametrize("case", list(OUT_ITSELF))
def test_an_output_folder_that_is_not_a_folder_is_exit_2(work, capsys, command, case):
    make, fragment = OUT_ITSELF[case]
    make(work)
    before = _tree(work, work / "__none__")
    _one_line(capsys, main(list(OUT_COMMANDS[command])), 2, "--out: ", fragment)
    assert _tree(work, work / "__none__") == before and not (work / "missing").exists()


# ---------------------------------------------------------------------------------------------- write_output

def test_write_output_replaces_a_link_that_appears_after_the_check(work, monkeypatch):
    """The rename replaces what is at the path: a link planted between the check and the write is
    replaced, never written through."""
    import ladrc.files as files

    target = work / "out" / "metrics.json"
    os.symlink(work / "outside.txt", target)
    monkeypatch.setattr(files, "check_output_file", lambda path, field="--out": None)
    files.write_output(target, "{}\n")
    assert not target.is_symlink() and target.read_text() == "{}\n"
    assert (work / "outside.txt").read_bytes() == OUTSIDE


def test_write_output_keeps_the_old_file_when_writing_fails(work):
    target = work / "out" / "report.md"
    target.write_bytes(OUTSIDE)

    def fail(tmp: Path) -> None:
        tmp.write_text("half a rep")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError):
        write_output(target, fail)
    assert target.read_bytes() == OUTSIDE and os.listdir(work / "out") == ["report.md"]


def test_write_output_gives_the_permissions_of_a_plain_open(work):
    mask = os.umask(0o022)
    os.umask(mask)
    p = write_output(work / "out" / "a.csv", lambda tmp: Path(tmp).write_text("x\n"))
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask and p.read_text() == "x\n"
    plain = work / "out" / "b.txt"
    plain.write_text("y")
    assert stat.S_IMODE(plain.stat().st_mode) == stat.S_IMODE(p.stat().st_mode)


# ---------------------------------------------------------------------------------------------- results.sqlite

def _rows(out: Path) -> list[tuple]:
    with sqlite3.connect(out / RESULTS_FILE) as conn:
        return conn.execute("SELECT * FROM results ORDER BY sample, controller, joint").fetchall()


DISK_FULL = textwrap.dedent("""
    import resource, signal, sys
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)      # write() fails with EFBIG instead of killing
    resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
    from ladrc.cli.main import main
    sys.exit(main(["sweep", "study.toml", "--out", "out", "--workers", "0", "--no-plots"]))
""")


@pytest.mark.slow
def test_a_full_disk_mid_sweep_is_exit_1_and_the_next_run_completes(work, capsys):
    (work / "study.toml").write_text(SHORT + SWEEP.replace("samples = 2", "samples = 10"))
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    proc = subprocess.run([sys.executable, "-c", DISK_FULL.format(limit=48 * 1024)], cwd=work, env=env,
                          capture_output=True, text=True, timeout=300)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    assert len(lines) == 1 and lines[0].startswith("ladrc: sweep incomplete: "), proc.stderr
    assert "cannot record samples" in lines[0] and "run the same command again" in lines[0]
    recorded = len(_rows(work / "out"))
    assert 0 < recorded < 10 * 2 * 6                          # some chunks committed, the rest not
    assert main(["sweep", "study.toml", "--out", "out", "--workers", "0", "--no-plots"]) == 0
    assert f"{10 - recorded // 12} samples in" in capsys.readouterr().out
    rows = _rows(work / "out")
    assert len(rows) == 10 * 2 * 6 and len({(r[0], r[2]) for r in rows}) == 10 * 2   # every pair, once


def _set(column: str, value: str):
    return f'UPDATE results SET "{column}" = {value} WHERE sample = 1 AND controller = \'PID\' AND joint = 2'


DAMAGED_ROWS = {
    "text-in-rms_error": (_set("rms_error", "'abc'"), "column 'rms_error' holds 'abc'"),
    "text-in-settling_time": (_set("settling_time", "'1.5 s'"), "column 'settling_time' holds '1.5 s'"),
    "blob-in-iae": (_set("iae", "x'00ff'"), "column 'iae' holds X'00FF'"),
    "text-in-varied-value": (_set("robot.payload_mass", "'heavy'"), "column 'robot.payload_mass' holds 'heavy'"),
    "null-in-varied-value": (_set("robot.payload_mass", "NULL"), "column 'robot.payload_mass' holds NULL"),
    "unknown-status": (_set("status", "'fine'"), "column 'status' holds 'fine'"),
    "text-joint": (_set("joint", "'two'"), "column 'joint' holds 'two'"),
}


@pytest.mark.parametrize("command", ["sweep", pytest.param("sweep-report", marks=pytest.mark.slow)])
@pytest.mark.parametrize("case", list(DAMAGED_ROWS))
def test_a_results_table_with_a_value_its_column_cannot_hold_is_damaged(work, capsys, recorded, command, case):
    shutil.copytree(recorded, work / "out", dirs_exist_ok=True)
    statement, fragment = DAMAGED_ROWS[case]
    with sqlite3.connect(work / "out" / RESULTS_FILE) as conn:
        conn.execute(statement)
    conn.close()
    db = (work / "out" / RESULTS_FILE).read_bytes()
    argv = (["sweep", "study.toml", "--out", "out", "--workers", "0"] if command == "sweep"
            else ["sweep-report", "out"])
    _one_line(capsys, main(argv), 2, "the results table is damaged", fragment, "--restart")
    assert (work / "out" / RESULTS_FILE).read_bytes() == db


def test_restart_replaces_a_damaged_results_table(work, capsys, recorded):
    shutil.copytree(recorded, work / "out", dirs_exist_ok=True)
    good = _rows(work / "out")
    with sqlite3.connect(work / "out" / RESULTS_FILE) as conn:
        conn.execute(_set("rms_error", "'abc'"))
    conn.close()
    assert main(["sweep", "study.toml", "--out", "out", "--workers", "0", "--no-plots", "--restart"]) == 0
    assert _rows(work / "out") == good and (work / "out" / f"{RESULTS_FILE}.bak-1").is_file()


def test_restart_sets_a_linked_results_file_aside_without_writing_through_it(work, capsys):
    os.symlink(work / "outside.txt", work / "out" / RESULTS_FILE)
    argv = ["sweep", "study.toml", "--out", "out", "--workers", "0", "--no-plots"]
    _one_line(capsys, main(argv), 2, "results.sqlite: is a symbolic link", "--restart")
    assert main([*argv, "--restart"]) == 0
    assert os.readlink(work / "out" / f"{RESULTS_FILE}.bak-1") == str(work / "outside.txt")
    assert (work / "outside.txt").read_bytes() == OUTSIDE and len(_rows(work / "out")) == 2 * 2 * 6


def test_a_rerun_replaces_its_own_outputs(work, capsys):
    argv = ["run", "s.toml", "--out", "out", "--no-plots"]
    assert main(argv) == 0
    before = {p.name: p.stat().st_ino for p in (work / "out").iterdir()}
    assert main(argv) == 0
    after = {p.name: p.stat().st_ino for p in (work / "out").iterdir()}
    assert set(after) == set(before) and all(after[n] != before[n] for n in after)   # renamed into place
    assert all(p.stat().st_nlink == 1 for p in (work / "out").iterdir())


def test_the_corpus_is_large_enough():
    assert (len(CASES) + len(INPUT_CASES) + len(EMPTY_OUT) + len(OUT_ITSELF) * len(OUT_COMMANDS)
            + len(DAMAGED_ROWS) * 2) >= 80
