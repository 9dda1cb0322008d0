"""Numba set-up shared by every compiled module: options, the marked functions, a keyed JIT cache.

* :data:`JIT`: the options of every compiled function (cached on disk, GIL released, IEEE arithmetic).
* :func:`kernel_options`: the LLVM settings the kernel is compiled with.
* :func:`register_marked`: registers the per-sample functions of the controllers and the simulator
  (:mod:`ladrc._subset`) with Numba, so the kernel calls the very definitions the reference engine runs.
* The JIT cache is keyed on every source the kernel depends on. Numba's own cache checks only the
  time stamp of the file that defines the compiled function, so an edit to a function it calls in
  another file (``dynamics.py``, ``controllers/ladrc.py``, ...) would reuse stale machine code. Here
  every ``ladrc`` function's cache lives in ``<cache root>/jit-<key>/``, where ``key`` is
  :func:`.engine.cache_key` (a hash of :func:`.engine.sources`, the Numba and Python versions and the
  CPU): an edit to any of those files starts a fresh cache.

Importing this module imports Numba.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from numba.core import config
from numba.core.caching import CacheImpl, UserProvidedCacheLocator
from numba.core.compiler_lock import global_compiler_lock
from numba.extending import register_jitable

from .._subset import marked
from .engine import jit_cache_dir

#: Options of every compiled function: cached on disk, GIL released, IEEE arithmetic.
JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")
#: Options of a function inlined where it is called (Numba's untyped-IR inlining; never compiled, so
#: never cached, on its own).
INLINE = dict(JIT, cache=False, inline="always")

_REGISTERED: set = set()


@contextmanager
def kernel_options() -> Iterator[None]:
    """Numba's settings while the kernel compiles (:func:`.engine.build_aot`, :func:`.engine.jit_kernels`):
    LLVM's loop vectorizer off. The kernel's loops run over the joints, a handful: vectorized, each
    gains only the run-time alias and length checks and a remainder loop (measured: 2-3 % slower and
    a longer compile). Vectorizing element-wise loops never changes a result (no reassociation
    without fastmath), so the cache need not know. Held under Numba's compiler lock, restored after."""
    with global_compiler_lock:
        saved = config.LOOP_VECTORIZE
        config.LOOP_VECTORIZE = False
        try:
            yield
        finally:
            config.LOOP_VECTORIZE = saved


def register_marked() -> None:
    """Make every function marked with :func:`ladrc._subset.numba_subset` callable from compiled code
    (each once)."""
    for fn in marked():
        if fn not in _REGISTERED:
            register_jitable(error_model=JIT["error_model"], fastmath=JIT["fastmath"])(fn)
            _REGISTERED.add(fn)


class _KeyedCacheLocator(UserProvidedCacheLocator):
    """Numba cache locator for this package's functions: ``<cache root>/jit-<key>/<module>``."""

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = str(jit_cache_dir() / Path(py_file).stem)

    @classmethod
    def from_function(cls, py_func, py_file):
        if not str(getattr(py_func, "__module__", "")).startswith("ladrc."):
            return None
        self = cls(py_func, py_file)
        try:
            self.ensure_cache_path()
        except OSError:  # an unwritable cache (a read-only mount): read it from a private copy
            self._cache_path = str(_private_copy(Path(self._cache_path)))
            self.ensure_cache_path()
        return self


_PRIVATE: list[Path] = []


def _private_copy(path: Path) -> Path:
    """A copy of the cache folder ``path`` in a temporary folder of this process (removed at exit), which
    the functions of an unwritable cache load from and save to: what the cache holds is loaded, not
    compiled again, and nothing is written there or, as Numba's own fallback would, beside the sources."""
    import atexit
    import shutil
    import tempfile

    if not _PRIVATE:
        _PRIVATE.append(Path(tempfile.mkdtemp(prefix="ladrc-jit-")))
        atexit.register(shutil.rmtree, _PRIVATE[0], True)
    copy = _PRIVATE[0] / path.parent.name / path.name
    if not copy.exists():
        if path.is_dir():
            shutil.copytree(path, copy)
        else:
            copy.mkdir(parents=True)
    return copy


if _KeyedCacheLocator not in CacheImpl._locator_classes:
    CacheImpl._locator_classes.insert(0, _KeyedCacheLocator)
