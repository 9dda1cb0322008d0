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
    _set_cache_folder(config)
    _start_warm_up(config)


def _set_cache_folder(config) -> None:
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


#: The kernels the warm-up compiles (``tests/warm_up.py``): name -> (module, function) in Numba's cache.
WARM_UP = {"single": ("kernel", "closed_loop"), "lanes": ("lanes_kernel", "closed_loop_lanes")}
WARM_UP_ENV = "LADRC_TEST_WARM_UP"  # the folder of the warm-up's ``<name>.done`` files, for the workers
_WARMING: list = []


def _start_warm_up(config) -> None:
    """Under ``-n N`` (the README's ``-n 2``) the controller compiles both kernels into the session's cache
    once, each in its own process (``tests/warm_up.py``; one per core), while the workers start and
    collect; each worker waits for them before its first test (:func:`pytest_runtestloop`). Without it, on
    a cold cache each worker, and each test's fresh process that starts before the cache is written,
    compiles the same kernels again (about 20 s of CPU each). A warm cache: nothing to do. Without ``-n``:
    nothing (a few tests compile only what they use, when they use it)."""
    import subprocess
    import sys

    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    from ladrc.compiled.engine import jit_is_cached

    todo = [name for name, where in WARM_UP.items() if not jit_is_cached(*where)]
    if not todo:
        return
    folder = Path(tempfile.mkdtemp(prefix="ladrc-warm-up-"))
    os.environ[WARM_UP_ENV] = str(folder)  # (the workers inherit it)
    script = Path(__file__).with_name("warm_up.py")
    for name in WARM_UP:
        done = folder / f"{name}.done"
        if name not in todo:
            done.write_text("0")
            continue
        log = open(folder / f"{name}.log", "w")
        proc = subprocess.Popen([sys.executable, str(script), name, str(done)], stdout=log, stderr=subprocess.STDOUT)
        _WARMING.append((name, proc, log))


@pytest.hookimpl(tryfirst=True)
def pytest_runtestloop(session) -> None:
    """A worker waits for the controller's warm-up (if any) before its first test."""
    import time

    folder = os.environ.get(WARM_UP_ENV)
    if not folder or not hasattr(session.config, "workerinput"):
        return
    deadline = time.monotonic() + 900
    while time.monotonic() < deadline and not all((Path(folder) / f"{n}.done").exists() for n in WARM_UP):
        time.sleep(0.1)


def pytest_terminal_summary(terminalreporter) -> None:
    """Waits for the warm-up's processes; says so when one failed (the tests then compiled the kernel
    themselves)."""
    for name, proc, log in _WARMING:
        if proc.wait() != 0:
            terminalreporter.write_line(f"conftest: the warm-up of the {name} kernel failed (exit "
                                        f"{proc.returncode}); its output: {log.name}")


def pytest_unconfigure(config) -> None:
    """Ends the warm-up (its processes, its folder unless one of them failed)."""
    if not _WARMING:
        return
    failed = False
    for _, proc, log in _WARMING:
        failed |= proc.wait() != 0
        log.close()
    if not failed:
        shutil.rmtree(os.environ[WARM_UP_ENV], ignore_errors=True)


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
