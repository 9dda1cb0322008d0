"""Where the compiled functions come from: an ahead-of-time module, or Numba's JIT.

The kernel (:func:`.kernel.closed_loop`) is a Numba function. It reaches a process in one of two ways:

* **JIT** (always available): ``@njit(cache=True)``. The first use in a process
  imports Numba (~0.4 s on a 2-core machine) and loads the machine code from
  Numba's on-disk cache (~0.3–0.6 s), or compiles it (~15–40 s) when the cache
  is cold. The JIT functions release the GIL, so :func:`~.batch.simulate_batch`
  runs them on several threads.
* **AOT**: the same functions compiled once by ``numba.pycc`` into an extension
  module kept in the user cache (``$LADRC_CACHE_DIR``, else
  ``$XDG_CACHE_HOME/ladrc``, else ``~/.cache/ladrc``). Importing it takes
  milliseconds and does not import Numba, which is what makes a warm
  ``ladrc run`` start fast. :func:`ensure_aot` builds it (the command line does
  on its first compiled run; it needs a C compiler). Its functions hold the GIL.

Both run the same LLVM-compiled code with IEEE arithmetic (``fastmath`` off), and
give bit-identical results (``tests/test_compiled.py`` checks). The cache key is a
hash of the compiled sources, the Numba and Python versions and the CPU, so an
edit or an upgrade builds a fresh module. ``LADRC_AOT=0`` disables the AOT module.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import platform
import shutil
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

#: Sources compiled into the module (their text is part of the cache key).
SOURCES = ("dynamics.py", "kernel.py", "_unmanaged.py", "layout.py", "model.py", "engine.py")
MODULE = "_ladrc_aot"


@dataclass(frozen=True)
class Kernels:
    """The compiled entry points and where they come from (``"aot"`` or ``"jit"``)."""

    closed_loop: Callable
    source: str


_KERNELS: Kernels | None = None
_JIT_KERNELS: Kernels | None = None


def cache_root() -> Path:
    """The folder that holds the ahead-of-time modules."""
    env = os.environ.get("LADRC_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "ladrc"


def _cpu_id() -> str:
    """What the machine code depends on: the architecture and, on Linux, the CPU model and flags."""
    ident = [platform.machine(), platform.system()]
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith(("model name", "flags")):
                    ident.append(line.strip())
                if len(ident) >= 4:
                    break
    except OSError:
        ident.append(platform.processor())
    return "|".join(ident)


def cache_key() -> str:
    """Hash of the compiled sources, the Numba and Python versions and the CPU (16 hex digits)."""
    from importlib.metadata import version

    h = hashlib.sha256()
    here = Path(__file__).parent
    for name in SOURCES:
        h.update(name.encode())
        h.update((here / name).read_bytes())
    h.update(version("numba").encode())
    h.update(sys.version.encode())
    h.update(_cpu_id().encode())
    return h.hexdigest()[:16]


def aot_dir() -> Path:
    """The folder of this version's ahead-of-time module."""
    return cache_root() / f"aot-{cache_key()}"


def _aot_file(folder: Path) -> Path | None:
    if not folder.is_dir():
        return None
    for p in folder.iterdir():
        if p.name.startswith(MODULE + ".") and p.suffix in (".so", ".pyd", ".dylib"):
            return p
    return None


def _load_module(path: Path):
    spec = importlib.util.spec_from_file_location(MODULE, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def load_aot() -> Kernels | None:
    """The ahead-of-time kernels if they are built for this version (``None`` otherwise)."""
    if os.environ.get("LADRC_AOT", "1") == "0":
        return None
    try:
        path = _aot_file(aot_dir())
        if path is None:
            return None
        mod = _load_module(path)
        return Kernels(mod.closed_loop, "aot")
    except Exception:  # a broken or foreign file: behave as if absent
        return None


def jit_kernels() -> Kernels:
    """The Numba JIT kernels (imports Numba; they release the GIL)."""
    global _JIT_KERNELS
    if _JIT_KERNELS is None:
        from . import kernel

        _JIT_KERNELS = Kernels(kernel.closed_loop, "jit")
    return _JIT_KERNELS


def kernels() -> Kernels:
    """The kernels this process uses: the ahead-of-time module if it is built, else the JIT ones."""
    global _KERNELS
    if _KERNELS is None:
        _KERNELS = load_aot() or jit_kernels()
    return _KERNELS


def jit_is_cached() -> bool:
    """True when Numba's on-disk cache holds the kernel (the next JIT use will not compile)."""
    here = Path(__file__).parent / "__pycache__"
    try:
        return any(p.name.startswith("kernel.closed_loop-") and p.suffix == ".nbi" for p in here.iterdir())
    except OSError:
        return False


def is_ready() -> bool:
    """True when no compilation is needed before the next compiled run (AOT module or JIT cache present)."""
    return load_aot() is not None or jit_is_cached()


def _signatures():
    from numba.core import types as T

    A1, A2, A3 = (T.Array(T.float64, d, "C") for d in (1, 2, 3))
    b, f, i = T.boolean, T.float64, T.int64
    loop = T.Tuple([i, i, i, f, b])(
        A2, A2, f, b, b, b,  # chain, drives, eps, viscous_only, motor_side, any_flex
        i, A2, b, b, b, b, A2,  # kind, ctrl, feedforward, anti_windup, deriv_error, limited, limits
        f, f, i, A2, b,  # q_step, noise_std, delay, noise, motor_measured
        A3, b, A2,  # ref, dist_const, dist
        A1, A1, f, i, i, f,  # q0, v0, h, steps, substeps, max_speed
        A2, A2, A2, A2, A3, A2, A2, A2, A2, A2)  # outputs, controller state
    return loop


def build_aot(target: Path | None = None, verbose: bool = False) -> Path:
    """Compile the kernels ahead of time into ``target`` (default :func:`aot_dir`); return the module's path.

    Takes about as long as a cold JIT compilation. The module is written to a temporary
    folder and moved into place, so a concurrent run never sees half a module.
    """
    import warnings

    from . import kernel

    target = aot_dir() if target is None else Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="build-", dir=target.parent))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from numba.pycc import CC

            cc = CC(MODULE)
            cc.output_dir = str(tmp)
            cc.target_cpu = "host"
            cc.verbose = verbose
            cc.export("closed_loop", _signatures())(kernel.closed_loop.py_func)
            cc.compile()
        built = _aot_file(tmp)
        if built is None:
            raise RuntimeError("numba.pycc produced no module")
        try:
            os.replace(tmp, target)
        except OSError:  # another process got there first
            if _aot_file(target) is None:
                raise
        return _aot_file(target)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def ensure_aot(notify: Callable[[str], None] | None = None) -> Kernels:
    """The ahead-of-time kernels, building them first if needed (telling ``notify``); falls back to
    the JIT kernels (and says why) when they cannot be built."""
    global _KERNELS
    k = load_aot()
    if k is None and os.environ.get("LADRC_AOT", "1") != "0":
        if notify is not None:
            notify(f"compiling the simulation kernel (first run only; cached in {cache_root()})...")
        try:
            build_aot()
            k = load_aot()
        except Exception as exc:  # no C compiler, read-only cache, ...
            if notify is not None:
                notify(f"could not build the ahead-of-time kernel ({type(exc).__name__}: {exc}); "
                       "using Numba's JIT instead")
    if k is None:
        if notify is not None and not jit_is_cached():
            notify("compiling the simulation kernel with Numba (first run only; cached afterwards)...")
        k = jit_kernels()
    _KERNELS = k
    return k
