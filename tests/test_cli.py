"""The command line: outputs, exit statuses, error messages."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ladrc.cli.main import main

from conftest import SHORT

if sys.version_info >= (3, 11):
    from tomllib import loads as _toml_loads
else:  # pragma: no cover
    from tomli import loads as _toml_loads


def _ladrc(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ladrc", *args], cwd=cwd, capture_output=True, text=True,
                          env={**os.environ, "MPLBACKEND": "Agg"})


def _header(path: Path) -> list[str]:
    return path.read_text().split("\n", 1)[0].split(",")


def test_run_writes_the_contract_files(short_scenario, tmp_path):
    out = tmp_path / "out"
    assert main(["run", str(short_scenario), "--out", str(out), "--no-plots"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["LADRC.csv", "PID.csv", "metrics.json", "scenario.toml"]
    n = 6
    per = lambda label: [f"{label}_{j}" for j in range(1, n + 1)]  # noqa: E731
    base = ["t"] + per("q_ref") + per("q") + per("v") + per("tau")
    assert _header(out / "PID.csv") == base
    assert _header(out / "LADRC.csv") == base + per("z1") + per("z2") + per("z3") + per("f")
    table = np.loadtxt(out / "LADRC.csv", delimiter=",", skiprows=1)
    assert table.shape == (201, len(base) + 4 * n)
    np.testing.assert_allclose(table[:, 0], np.arange(201) * 1e-3, atol=1e-15)
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"LADRC", "PID"}
    assert set(metrics["LADRC"]) == {"rms_error", "max_error", "iae", "steady_state_error", "settling_time",
                                     "overshoot_pct", "max_torque", "rms_torque"}
    assert all(len(v) == n for v in metrics["PID"].values())


def test_run_metrics_match_the_csv(short_scenario, tmp_path):
    out = tmp_path / "out"
    main(["run", str(short_scenario), "--out", str(out), "--no-plots"])
    table = np.loadtxt(out / "PID.csv", delimiter=",", skiprows=1)
    e = table[:, 1:7] - table[:, 7:13]
    metrics = json.loads((out / "metrics.json").read_text())
    np.testing.assert_allclose(metrics["PID"]["rms_error"], np.sqrt((e**2).mean(axis=0)), rtol=1e-12)


def test_same_scenario_gives_identical_files(short_scenario, tmp_path):
    for d in ("a", "b"):
        main(["run", str(short_scenario), "--out", str(tmp_path / d), "--no-plots"])
    for name in ("LADRC.csv", "PID.csv", "metrics.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


@pytest.mark.slow
def test_run_with_plots_and_default_folder(short_scenario, tmp_path):
    r = _ladrc("run", str(short_scenario), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "results" / "short"
    assert (out / "tracking.png").stat().st_size > 1000
    assert (out / "LADRC_leso.png").exists()


@pytest.mark.parametrize("edit, fragment", [
    (("wc = 10", "wc = [1, 2]"), "controllers.LADRC.wc: expected 6 values, got 2"),
    (("kind = \"step\"", "kind = \"ramp\""), "reference.kind"),
    (("wc = 10", "wc = 10\nspeed = 3"), "controllers.LADRC.speed: unknown key"),
])
def test_bad_scenario_exits_2_with_one_line(tmp_path, edit, fragment):
    p = tmp_path / "bad.toml"
    p.write_text(SHORT.replace(*edit))
    r = _ladrc("run", str(p), "--no-plots", cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "results").exists()


def test_bad_urdf_exits_2(tmp_path):
    (tmp_path / "arm.urdf").write_text("<robot name='x'><link name='a'/><joint name='slide' type='prismatic'>"
                                       "<parent link='a'/><child link='b'/></joint><link name='b'/></robot>")
    p = tmp_path / "s.toml"
    p.write_text(SHORT.replace('model = "paper-arm"', 'urdf = "arm.urdf"'))
    r = _ladrc("run", str(p), cwd=tmp_path)
    assert r.returncode == 2
    assert "slide" in r.stderr and "prismatic" in r.stderr and "Traceback" not in r.stderr


def test_unknown_builtin_exits_2(tmp_path):
    assert main(["run", "no-such-scenario"]) == 2
    assert main(["show", "no-such-scenario"]) == 2


def test_divergence_exits_3_and_keeps_rows(tmp_path, capsys):
    p = tmp_path / "unstable.toml"
    # b0 a hundred times too small for the paper arm's joints: the loop blows up.
    p.write_text(SHORT.replace("wc = 10", "wc = 10\nb0 = 1e-3").replace("duration = 0.2", "duration = 2.0"))
    out = tmp_path / "out"
    code = main(["run", str(p), "--out", str(out), "--no-plots"])
    assert code == 3
    err = capsys.readouterr().err
    assert "diverged at t =" in err and "joint" in err
    rows = np.loadtxt(out / "LADRC.csv", delimiter=",", skiprows=1, ndmin=2)
    assert 1 <= rows.shape[0] < 2001 and np.all(np.isfinite(rows))
    metrics = json.loads((out / "metrics.json").read_text())
    assert all(v is None for v in metrics["LADRC"]["rms_error"])
    assert (out / "PID.csv").exists()  # the other controller still ran


def test_scenarios_show_version(tmp_path, capsys):
    assert main(["scenarios"]) == 0
    listing = capsys.readouterr().out
    assert "paper-tracking" in listing and "paper-experiment" in listing
    assert main(["show", "paper-tracking"]) == 0
    shown = capsys.readouterr().out
    assert "duration = 20.0" in shown
    (tmp_path / "copy.toml").write_text(shown.replace("duration = 20.0", "duration = 0.05"))
    assert main(["run", str(tmp_path / "copy.toml"), "--out", str(tmp_path / "o"), "--no-plots"]) in (0,)
    r = _ladrc("--version", cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("ladrc ")


def test_scenarios_lists_and_show_prints_the_builtin_studies(capsys):
    from ladrc.studies.sweep import builtin_study_names

    assert main(["scenarios"]) == 0
    listing = capsys.readouterr().out
    studies = builtin_study_names()
    assert "paper-tracking-robustness" in studies
    for name in studies:
        line = next(x for x in listing.splitlines() if x.split()[:1] == [name])
        assert "samples of paper-tracking" in line and "robot.payload_mass" in line
        assert main(["show", name]) == 0
        shown = capsys.readouterr().out
        assert _toml_loads(shown)["sweep"]["scenario"] == "paper-tracking"  # the study file, as shipped
    assert main(["show", "no-such-study"]) == 2
    err = capsys.readouterr().err
    assert "paper-tracking-robustness" in err and "paper-tracking-bare" in err and "Traceback" not in err


def test_help_of_every_subcommand_formats_its_percent_signs():
    # argparse %-formats help= strings but not description=: a "%%" in a description reached users
    from ladrc.cli.main import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    texts = {"ladrc": parser.format_help()} | {name: p.format_help() for name, p in sub.choices.items()}
    assert {"run", "paper", "scenarios", "show", "identify", "sweep", "tune"} <= set(texts)
    for name, text in texts.items():
        assert "%%" not in text, name
    assert "95 % intervals" in " ".join(texts["identify"].split())


def test_help_lists_commands(tmp_path):
    r = _ladrc("--help", cwd=tmp_path)
    assert r.returncode == 0
    for cmd in ("run", "paper", "scenarios", "show"):
        assert cmd in r.stdout


@pytest.mark.parametrize("engine", ["compiled", "pinocchio"])
def test_run_uses_the_engine_it_is_given(short_scenario, tmp_path, monkeypatch, engine):
    # --engine pinocchio once ran the compiled engine silently: the flag must reach run_setup
    import ladrc.scenario as scenario

    seen = []
    real = scenario.run_setup

    def spy(setup, **kwargs):
        seen.append(kwargs.get("engine", "compiled"))
        return real(setup, **kwargs)

    monkeypatch.setattr(scenario, "run_setup", spy)
    assert main(["run", str(short_scenario), "--out", str(tmp_path / "o"), "--no-plots", "--engine", engine]) == 0
    assert seen == [engine]
