"""Where the compiled functions come from: an ahead-of-time module, or Numba's JIT.

The two kernels, the single-run kernel (:func:`.kernel.closed_loop`) and the studies' batch kernel
(:func:`.lanes_kernel.closed_loop_lanes`), are Numba functions. They reach a process in one of two ways:

* **AOT**: both compiled together by ``numba.pycc`` into one extension module, ``_ladrc_aot``, in a
  folder ``aot-<key>`` (:func:`cache_key`). ``pip install .`` builds it into the package
  (``ladrc/compiled/_aot/``, ``setup.py``'s build step, :func:`build_package_aot`) when a C compiler
  is there; otherwise the first compiled command line run builds it into the user cache
  (``$LADRC_CACHE_DIR``, else ``$XDG_CACHE_HOME/ladrc``, else ``~/.cache/ladrc``; :func:`ensure_aot`).
  Importing it takes milliseconds and does not import Numba, which is what makes a warm ``ladrc
  run`` start fast and a fresh install's first study need no compile. Both functions release the GIL
  (the module is built with Numba's ``release_gil`` flag), so studies run them on threads.
* **JIT** (always available): ``@njit(cache=True, nogil=True)``. The first use in a process imports
  Numba (~0.4 s on a 2-core machine) and loads the machine code from Numba's on-disk cache
  (~0.3–0.6 s), or compiles it (~15–40 s per kernel) when the cache is cold.

Both run the same LLVM-compiled code with IEEE arithmetic (``fastmath`` off) and give bit-identical
results (``tests/test_compiled.py``, ``tests/test_aot.py`` check). The key is a hash of the compiled
sources (:func:`sources`, which follow the registered controller types), the Numba, NumPy and Python
versions and the CPU, so an edit, an upgrade or another machine never loads a module built for
something else: a module whose key does not match is not looked at. ``LADRC_AOT=0`` disables the AOT
module.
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

#: The sources the compiled code depends on whatever the registered controller types, relative to the
#: ``ladrc`` package: the compiled engine's own modules, the registry and the declaration (the kernels'
#: controller step is generated from them, :mod:`.dispatch`) and the simulator's modules whose per-sample
#: functions the kernels compile (:mod:`ladrc._subset`). :func:`sources` adds the controller types'.
ENGINE_SOURCES = ("compiled/dynamics.py", "compiled/kernel.py", "compiled/lanes_kernel.py",
                  "compiled/_lanes_generated.py", "compiled/lanes.py", "compiled/_unmanaged.py", "compiled/_jit.py",
                  "compiled/layout.py", "compiled/model.py", "compiled/engine.py", "compiled/dispatch.py",
                  "compiled/model_step.py", "_subset.py", "controllers/registry.py", "controllers/declaration.py",
                  "simulation/plant.py", "simulation/sensors.py", "simulation/integrate.py")
MODULE = "_ladrc_aot"
#: Where ``pip install .`` puts the ahead-of-time module: ``<this folder>/_aot/aot-<key>/``.
PACKAGE_AOT = Path(__file__).resolve().parent / "_aot"


@dataclass(frozen=True)
class Kernels:
    """The compiled entry points and where they come from (``"aot"`` or ``"jit"``): the single-run
    kernel and, from the ahead-of-time module, the batch kernel (``None`` for the JIT ones: the
    batch kernel is loaded on its own, :func:`lanes_kernel`)."""

    closed_loop: Callable
    source: str
    closed_loop_lanes: Callable | None = None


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


def _declared_functions(entry) -> list:
    """The compiled functions a controller type declares: its ``sample``, ``total_disturbance`` and model
    stages."""
    fns = [entry.sample, entry.total_disturbance]
    if entry.model_stages is not None:
        fns += [entry.model_stages.observe, entry.model_stages.schedule, entry.model_stages.law]
    return [f for f in fns if f is not None]


def _called_files(fn, seen: set, out: list) -> None:
    """The source file of ``fn`` and of every Python function it calls by a global name, transitively."""
    import inspect

    py = getattr(fn, "py_func", fn)
    if not inspect.isfunction(py) or py in seen:
        return
    seen.add(py)
    path = inspect.getsourcefile(py)
    if path is not None and path not in out:
        out.append(path)
    for name in py.__code__.co_names:
        _called_files(py.__globals__.get(name), seen, out)


def sources(types=None) -> tuple[str, ...]:
    """Every source the compiled code depends on: :data:`ENGINE_SOURCES` and the files that define the
    registered controller types' compiled functions and what they call (relative to the package; a
    file outside it by its absolute path), for ``types`` (default
    :func:`.dispatch.kernel_types`, in code order). Their text is part of the key of both caches
    (ahead-of-time module and JIT); ``tests/test_compiled.py`` checks that the list is complete."""
    from .dispatch import kernel_types

    root = Path(__file__).resolve().parent.parent
    files: list[str] = []
    seen: set = set()
    for entry in kernel_types() if types is None else types:
        for fn in _declared_functions(entry):
            _called_files(fn, seen, files)
    out = list(ENGINE_SOURCES)
    for f in files:
        p = Path(f).resolve()
        name = p.relative_to(root).as_posix() if p.is_relative_to(root) else str(p)
        if name not in out:
            out.append(name)
    return tuple(out)


def cache_key(package_root: Path | None = None, types=None) -> str:
    """Hash of :func:`sources` (of ``types``, default the kernels' types; read under ``package_root``,
    default this package), the Numba, NumPy and Python versions and the CPU (16 hex digits)."""
    from importlib.metadata import version

    h = hashlib.sha256()
    root = Path(__file__).resolve().parent.parent if package_root is None else Path(package_root)
    for name in sources(types):
        h.update(name.encode())
        h.update((root / name).read_bytes())  # (an absolute name: that file)
    h.update(version("numba").encode())
    h.update(version("numpy").encode())  # (the module's C helpers are built against its headers)
    h.update(sys.version.encode())
    h.update(_cpu_id().encode())
    return h.hexdigest()[:16]


_JIT_DIR: Path | None = None


def jit_cache_dir() -> Path:
    """The folder of this version's Numba JIT cache: ``<cache root>/jit-<cache_key()>`` (fixed for
    the process at its first use)."""
    global _JIT_DIR
    if _JIT_DIR is None:
        _JIT_DIR = cache_root() / f"jit-{cache_key()}"
    return _JIT_DIR


def aot_dir() -> Path:
    """The folder of this version's ahead-of-time module in the user cache (:func:`ensure_aot` builds it)."""
    return cache_root() / f"aot-{cache_key()}"


def aot_dirs() -> tuple[Path, Path]:
    """Where this version's ahead-of-time module is looked for, in order: the package's (built by
    ``pip install .``), then the user cache's (:func:`aot_dir`)."""
    return PACKAGE_AOT / f"aot-{cache_key()}", aot_dir()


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
    """The ahead-of-time kernels if they are built for this version, in the package or the user cache
    (:func:`aot_dirs`; ``None`` otherwise)."""
    if os.environ.get("LADRC_AOT", "1") == "0":
        return None
    for folder in aot_dirs():
        try:
            path = _aot_file(folder)
            if path is None:
                continue
            mod = _load_module(path)
            return Kernels(mod.closed_loop, "aot", mod.closed_loop_lanes)
        except Exception:  # a broken or foreign file: behave as if absent
            continue
    return None


def jit_kernels() -> Kernels:
    """The Numba JIT kernels (imports Numba; they release the GIL)."""
    global _JIT_KERNELS
    if _JIT_KERNELS is None:
        from . import kernel
        from ._jit import kernel_options

        with kernel_options():  # compiled (or loaded from the cache) here, with the kernel's options
            kernel.closed_loop.compile(_signatures())
        _JIT_KERNELS = Kernels(kernel.closed_loop, "jit")
    return _JIT_KERNELS


def kernels() -> Kernels:
    """The kernels this process uses: the ahead-of-time module if it is built, else the JIT ones."""
    global _KERNELS
    if _KERNELS is None:
        _KERNELS = load_aot() or jit_kernels()
    return _KERNELS


def lanes_kernel() -> Callable:
    """The batch kernel this process uses (:func:`.lanes_kernel.closed_loop_lanes`'s arguments): the
    ahead-of-time module's if it is built (without loading the JIT single-run kernel), else the JIT one
    (compiled at its first call when Numba's cache does not hold it). Both release the GIL."""
    global _KERNELS
    if _KERNELS is None:
        _KERNELS = load_aot()
    if _KERNELS is not None and _KERNELS.closed_loop_lanes is not None:
        return _KERNELS.closed_loop_lanes
    from .lanes_kernel import closed_loop_lanes

    return closed_loop_lanes


def jit_is_cached(module: str = "kernel", function: str = "closed_loop") -> bool:
    """True when Numba's on-disk cache holds ``function`` of ``ladrc.compiled.<module>`` (by default the
    single-run kernel; ``("lanes_kernel", "closed_loop_lanes")``: the batch kernel), so that its next JIT
    use will not compile."""
    here = jit_cache_dir() / module
    try:
        return any(p.name.startswith(f"{module}.{function}-") and p.suffix == ".nbi" for p in here.iterdir())
    except OSError:
        return False


def is_ready() -> bool:
    """True when no compilation is needed before the next single run (AOT module or JIT cache present)."""
    return load_aot() is not None or jit_is_cached()


def _signatures(lanes: bool = False):
    """The Numba signature of the single-run kernel, or with ``lanes`` of the batch kernel (its plant's
    chain flat, then ``status``, ``sums`` and ``tail_from``; what :func:`.lanes_pack.pack` gives)."""
    from numba.core import types as T

    from . import layout

    A1, A2, A3 = (T.Array(T.float64, d, "C") for d in (1, 2, 3))
    b, f, i = T.boolean, T.float64, T.int64
    nt = lambda cls, *fields: T.NamedTuple(list(fields), cls)  # noqa: E731
    args = (nt(layout.PlantArrays, A1 if lanes else A2, A2, f, b, b, b),
            nt(layout.ControllerArrays, i, A2, A2, b, A2, A2, A1, A1, A2, A1, A1),
            nt(layout.SensorArrays, f, f, i, A3, i, f, f, f, A1),
            nt(layout.Inputs, A3, b, A2),
            nt(layout.RunSpec, A2, f, i, i, f, i),
            nt(layout.Logs, A2, A2, A2, A2, A3, A2, A2, A2, A2, A2))
    if lanes:
        return i(*args, A2, A2, i)
    return T.Tuple([i, i, i, f, b])(*args)


def _compile(cc) -> None:
    """``cc.compile()`` (numba.pycc), with Numba's C helpers compiled by the C compiler in its own process
    while Numba compiles the kernels, at -O1 without debug information (exceptions, the runtime's
    allocator, typed containers: none of it in the loop; 1.5 s instead of 3.9 s here), the exported
    functions' Python wrappers releasing the GIL around the call (Numba's ``release_gil`` flag, which
    ``numba.pycc`` leaves off: the kernels touch no Python object), and the module compiled under
    :func:`._jit.kernel_options`."""
    from concurrent.futures import ThreadPoolExecutor
    from unittest import mock

    from numba.pycc import compiler

    from ._jit import kernel_options

    class _ReleaseGil(compiler.Flags):
        __slots__ = ()

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.release_gil = True

    cc._extra_cflags = {os.name: ["-O1", "-g0"]}
    cc._toolchain.verbose = cc.verbose
    build = Path(tempfile.mkdtemp(prefix="pycc-build-"))
    try:
        with ThreadPoolExecutor(1) as pool:
            mixins = pool.submit(cc._compile_mixins, str(build / "mixins"))
            with kernel_options(), mock.patch.object(compiler, "Flags", _ReleaseGil):
                objects, exports = cc._compile_object_files(str(build))
            objects += mixins.result()
        tc = cc._toolchain
        tc.link_shared(os.path.join(cc.output_dir, cc._output_file), objects, tc.get_python_libraries(),
                       tc.get_python_library_dirs(), export_symbols=exports, extra_ldflags=cc._get_extra_ldflags())
    finally:
        shutil.rmtree(build, ignore_errors=True)


def _lanes_entry():
    """The batch kernel as the module exports it: a call of the JIT function
    :func:`.lanes_kernel.closed_loop_lanes`, compiled (or loaded from Numba's cache) here first with
    Numba's default settings (LLVM's loop vectorizer on: the lane loops are what it vectorizes), so that
    the module's own optimization, under :func:`._jit.kernel_options`, links the vectorized code in."""
    from .lanes_kernel import closed_loop_lanes as lanes

    lanes.compile(_signatures(lanes=True).args)

    def closed_loop_lanes(plant, ctrl, sensor, inputs, run, logs, status, sums, tail_from):
        return lanes(plant, ctrl, sensor, inputs, run, logs, status, sums, tail_from)

    return closed_loop_lanes


def build_aot(target: Path | None = None, verbose: bool = False) -> Path:
    """Compile both kernels ahead of time into one module in ``target`` (default :func:`aot_dir`); return
    the module's path.

    Takes about as long as the two kernels' cold JIT compilations (less when Numba's cache holds the
    batch kernel). The module is written to a temporary folder and moved into place, so a concurrent
    run never sees half a module.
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
            cc.export("closed_loop_lanes", _signatures(lanes=True))(_lanes_entry())
            _compile(cc)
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


def build_package_aot(verbose: bool = False) -> Path:
    """Build the module into this package (:data:`PACKAGE_AOT`); return the module's path. ``pip install .``
    runs it on the package copied into its build folder (``setup.py``), with a temporary
    ``LADRC_CACHE_DIR``."""
    return build_aot(aot_dirs()[0], verbose=verbose)


def ensure_aot(notify: Callable[[str], None] | None = None) -> Kernels:
    """The ahead-of-time kernels, building them first if needed (telling ``notify``); falls back to
    the JIT kernels (and says why) when they cannot be built."""
    global _KERNELS
    k = load_aot()
    if k is None and os.environ.get("LADRC_AOT", "1") != "0":
        if notify is not None:
            notify(f"compiling the simulation kernels (first run only; cached in {cache_root()})...")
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

