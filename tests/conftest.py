"""Shared fixtures."""

from __future__ import annotations

import os
import shutil
import tempfile
import textwrap
from pathlib import Path

import pytest


def pytest_configure(config) -> None:
    """Compiled kernels (JIT cache, ahead-of-time module) go to pytest's cache folder of this checkout
    (``.pytest_cache/d/ladrc-kernels``), never to the user's ``~/.cache/ladrc``: the first run in a
    checkout compiles them (about a minute), later runs load them. The folders are keyed on every
    source the kernels depend on (``ladrc.compiled.engine.cache_key``), so an edit compiles afresh;
    the keys of other versions are removed. ``LADRC_CACHE_DIR`` overrides the folder; without
    pytest's cache (``-p no:cacheprovider``) it is a temporary one. Set here, before any test module
    imports the compiled engine (its cache folder is fixed then).

    The tests run the JIT kernels (``LADRC_AOT=0``, unless set): building the ahead-of-time module
    costs as much again as the JIT compile, and the one test of that module
    (``test_compiled.py: test_ahead_of_time_module_gives_the_jit_results_bit_for_bit``) builds it."""
    os.environ.setdefault("LADRC_AOT", "0")
    if os.environ.get("LADRC_CACHE_DIR"):
        return
    cache = getattr(config, "cache", None)
    if cache is None:
        os.environ["LADRC_CACHE_DIR"] = tempfile.mkdtemp(prefix="ladrc-test-cache-")
        return
    folder = Path(cache.mkdir("ladrc-kernels"))
    os.environ["LADRC_CACHE_DIR"] = str(folder)
    from ladrc.compiled.engine import cache_key

    key = cache_key()
    for old in folder.glob("*-*"):  # jit-<key>, aot-<key> of other versions of the sources
        if old.is_dir() and old.name.split("-", 1)[1] != key:
            shutil.rmtree(old, ignore_errors=True)

from ladrc.robot import Robot, load_builtin, load_urdf

DATA = Path(__file__).parent / "data"


def pytest_collection_modifyitems(config, items) -> None:
    """The slow tests first (in their order), then the others: on ``-n 2`` the longest ones (their own
    compiles, the browser) start early instead of leaving one worker busy alone at the end."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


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
