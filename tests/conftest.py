"""Shared fixtures."""

from __future__ import annotations

import os
import tempfile
import textwrap
from pathlib import Path

import pytest


def pytest_configure(config) -> None:
    """Compiled kernels (JIT cache, ahead-of-time module) go to a temporary folder, never to the
    user's ``~/.cache/ladrc``, unless ``LADRC_CACHE_DIR`` is set (CI may keep one between runs).
    Set here, before any test module imports the compiled engine (its cache folder is fixed then)."""
    if not os.environ.get("LADRC_CACHE_DIR"):
        os.environ["LADRC_CACHE_DIR"] = tempfile.mkdtemp(prefix="ladrc-test-cache-")

from ladrc.robot import Robot, load_builtin, load_urdf

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def paper_arm() -> Robot:
    """The built-in paper arm (read-only)."""
    return load_builtin("paper-arm")


@pytest.fixture(scope="session")
def arm7() -> Robot:
    """The 7-joint test arm of tests/data (read-only)."""
    return load_urdf(DATA / "arm7.urdf")

SHORT = textwrap.dedent("""
    name = "short"
    duration = 0.2
    sample_time = 0.001
    [robot]
    model = "paper-arm"
    [robot.joints]
    gear_ratio = 160
    motor_inertia = 2e-4
    [initial]
    q = [0.1, 0.2, 0.3, 0.1, 0.0, 0.0]
    [reference]
    kind = "step"
    value = [0.2, 0.3, 0.4, 0.2, 0.1, 0.1]
    [controllers.LADRC]
    type = "ladrc"
    wc = 10
    [controllers.PID]
    type = "pid"
    kp = 200
    kd = 20
""")


@pytest.fixture
def short_scenario(tmp_path: Path) -> Path:
    """A 0.2 s scenario with both controllers on the paper arm, as a file."""
    p = tmp_path / "short.toml"
    p.write_text(SHORT)
    return p
