"""The ahead-of-time module (:mod:`ladrc.compiled.engine`): where it is looked for, when it is ignored, and
that its batch kernel is the JIT one bit for bit, used by the studies, with the GIL released.

* Lookup: the package's folder (``pip install .`` builds it there, ``setup.py``) before the user
  cache's, both named by the key; a module under another key, or ``LADRC_AOT=0``, is not looked at.
* The key follows the sources, the Numba and NumPy versions.
* The module :func:`~ladrc.compiled.engine.ensure_aot` finds (the installed package's) or builds exports
  both kernels; a study's blocks (:func:`ladrc.studies.batch.lanes_kernel`) then run on its batch
  kernel, whose every logged field of every lane equals the JIT batch kernel's, and a call lets other
  Python threads run. Put in the package's folder, it is found with an empty user cache.
"""

from __future__ import annotations

import shutil
import threading
import time

import numpy as np
import pytest
from test_lanes import FIELDS, STUDY, _prepared

from ladrc.compiled import engine
from ladrc.studies import batch
from ladrc.studies.sweep import study_from_text


@pytest.fixture
def fresh_engine(monkeypatch, tmp_path):
    """The engine's module state reset, the package's folder moved to ``tmp_path / "pkg"``."""
    monkeypatch.setattr(engine, "_KERNELS", None)
    monkeypatch.setattr(engine, "PACKAGE_AOT", tmp_path / "pkg")
    monkeypatch.setenv("LADRC_AOT", "1")
    return tmp_path / "pkg"


def _fake_module(folder, name="closed_loop"):
    """A stand-in extension module (a Python file under the module's file name's pattern is not one:
    an ``.so`` that is a Python source fails to load, which :func:`load_aot` must treat as absent)."""
    folder.mkdir(parents=True)
    (folder / f"{engine.MODULE}.cpython-311-x86_64-linux-gnu.so").write_text(f"def {name}(): pass\n")


def test_the_package_folder_comes_first_and_both_are_named_by_the_key(fresh_engine):
    pkg, user = engine.aot_dirs()
    key = engine.cache_key()
    assert pkg == fresh_engine / f"aot-{key}" and user == engine.cache_root() / f"aot-{key}"
    assert engine.load_aot() is None or engine.load_aot().source == "aot"  # (the session may have built one)


def test_a_module_under_another_key_or_broken_is_not_loaded(fresh_engine, monkeypatch, tmp_path):
    monkeypatch.setenv("LADRC_CACHE_DIR", str(tmp_path / "cache"))
    _fake_module(fresh_engine / "aot-0000000000000000")  # another version's
    assert engine.load_aot() is None
    _fake_module(fresh_engine / f"aot-{engine.cache_key()}")  # this key, but not a loadable module
    assert engine.load_aot() is None
    monkeypatch.setenv("LADRC_AOT", "0")
    assert engine.load_aot() is None


def test_the_key_follows_numba_numpy_and_the_sources(monkeypatch, tmp_path):
    import importlib.metadata as md

    base = engine.cache_key()
    real = md.version
    for dist in ("numba", "numpy"):
        monkeypatch.setattr(md, "version", lambda d, dist=dist: "0.0" if d == dist else real(d))
        assert engine.cache_key() != base, dist
    monkeypatch.setattr(md, "version", real)
    root = tmp_path / "ladrc"
    pkg = engine.Path(engine.__file__).resolve().parent.parent
    shutil.copytree(pkg, root, ignore=shutil.ignore_patterns("__pycache__", "_aot"))
    assert engine.cache_key(root) == base
    lanes_src = root / "compiled" / "lanes_kernel.py"
    lanes_src.write_text(lanes_src.read_text() + "\n# edited\n")
    assert engine.cache_key(root) != base


def test_a_study_loads_no_single_run_kernel_and_the_aot_batch_kernel_when_built(fresh_engine, monkeypatch):
    from ladrc.compiled import lanes_kernel

    sentinel = object()
    monkeypatch.setattr(engine, "load_aot", lambda: engine.Kernels(None, "aot", sentinel))
    assert batch.lanes_kernel() is sentinel
    monkeypatch.setattr(engine, "_KERNELS", None)
    monkeypatch.setattr(engine, "load_aot", lambda: None)
    monkeypatch.setattr(engine, "jit_kernels", lambda: pytest.fail("the single-run kernel was loaded"))
    assert batch.lanes_kernel() is lanes_kernel.closed_loop_lanes


@pytest.mark.slow  # builds the module unless the session's cache holds it (~40 s on 2 cores), runs 96 runs on both
def test_the_aot_batch_kernel_gives_the_jit_results_bit_for_bit_and_releases_the_gil(tmp_path, monkeypatch):
    pytest.importorskip("numba.pycc")
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    from ladrc.compiled.lanes_kernel import closed_loop_lanes as jit_lanes

    monkeypatch.setenv("LADRC_AOT", "1")
    monkeypatch.setattr(engine, "_KERNELS", None)
    notes: list[str] = []
    aot = engine.ensure_aot(notes.append)
    assert aot.source == "aot" and aot.closed_loop_lanes is not None, notes
    assert batch.lanes_kernel() is aot.closed_loop_lanes  # what a study's blocks run on
    # The same module in the package's folder (where pip install . puts it) is found with an empty user cache.
    built = next(folder for folder in engine.aot_dirs() if engine._aot_file(folder) is not None)
    monkeypatch.setattr(engine, "PACKAGE_AOT", tmp_path / "pkg")
    monkeypatch.setenv("LADRC_CACHE_DIR", str(tmp_path / "empty"))
    shutil.copytree(built, engine.aot_dirs()[0])
    assert engine._aot_file(engine.aot_dir()) is None and engine.load_aot() is not None
    study = study_from_text(STUDY, str(tmp_path / "study.toml"), tmp_path)
    samples = list(range(study.total))
    diverged = 0
    for c in study.controllers:
        runs = [_prepared(study, samples)[c] for _ in range(2)]
        got = batch.run_lanes(runs[0], aot.closed_loop, aot.closed_loop_lanes, results=True)
        want = batch.run_lanes(runs[1], aot.closed_loop, jit_lanes, results=True)
        for a, b in zip(want, got, strict=True):
            assert (a.diverged, a.diverged_time, a.diverged_joint) == (b.diverged, b.diverged_time, b.diverged_joint)
            diverged += a.diverged is not None
            for f in FIELDS:
                x, y = getattr(a, f), getattr(b, f)
                assert (x is None) == (y is None), f
                if x is not None:
                    np.testing.assert_array_equal(y, x, err_msg=f"{c}.{f}")
    assert diverged >= 1

    # The GIL: while one thread is inside a call, another thread's Python keeps running (a call that
    # held it would leave no tick strictly inside the call's middle).
    from ladrc.compiled import lanes_pack
    from ladrc.compiled.lanes_kernel import STATUS_COLS
    from ladrc.compiled.layout import LANES

    args = [p[0] for p in _prepared(study, samples[:LANES])["LADRC"]]
    lanes = lanes_pack.pack(args, None)
    window: list[float] = []

    def call():
        window.append(time.perf_counter())
        for _ in range(3):
            aot.closed_loop_lanes(*lanes, np.zeros((len(args), STATUS_COLS)), np.zeros((0, lanes[4].x0.shape[1])), 0)
        window.append(time.perf_counter())

    ticks: list[float] = []
    worker = threading.Thread(target=call)
    worker.start()
    while worker.is_alive():
        ticks.append(time.perf_counter())
    worker.join()
    start, end = window
    margin = 0.25 * (end - start)
    assert sum(start + margin < t < end - margin for t in ticks) > 100
