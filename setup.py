"""``pip install .``'s build step: the package, then its compiled kernels built ahead of time into it.

Everything else about the package is in ``pyproject.toml``. After copying the package into the build
folder, :class:`BuildPyWithKernels` runs :func:`ladrc.compiled.engine.build_package_aot` on that copy
in a child process (``numba.pycc``: both kernels in one extension module,
``ladrc/compiled/_aot/aot-<key>/``), with a temporary ``LADRC_CACHE_DIR`` so that nothing is written
outside the build folder. The module is keyed like the user cache's (the kernels' sources, the Numba,
NumPy and Python versions, the CPU): a wheel taken to another machine, or an environment whose Numba
differs from the build's, ignores it and compiles on first use as without it.

Without a C compiler (or with ``LADRC_AOT=0`` set) the build step says why and leaves the module out:
the install still succeeds, and the first compiled run builds the module into the user cache
(``ladrc.compiled.engine.ensure_aot``). An editable install (``pip install -e .``) never builds it
(its sources change under it).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

from setuptools import Distribution, setup
from setuptools.command.build_py import build_py

BUILD = "from ladrc.compiled.engine import build_package_aot; print(build_package_aot())"


class BuildPyWithKernels(build_py):
    """``build_py``, then the ahead-of-time kernels compiled into the copied package."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return
        if os.environ.get("LADRC_AOT", "1") == "0":
            self.announce("ladrc: LADRC_AOT=0: the kernels are not built ahead of time", level=2)
            return
        with tempfile.TemporaryDirectory(prefix="ladrc-build-cache-") as cache:
            path = os.pathsep.join([os.path.abspath(self.build_lib), *filter(None, [os.environ.get("PYTHONPATH")])])
            env = dict(os.environ, PYTHONPATH=path, LADRC_CACHE_DIR=cache)  # (pip's build environment is on it)
            self.announce("ladrc: compiling the simulation kernels ahead of time (numba.pycc)...", level=2)
            done = subprocess.run([sys.executable, "-c", BUILD], env=env, capture_output=True, text=True)
        if done.returncode != 0:
            last = (done.stderr.strip().splitlines() or ["no message"])[-1]
            print(f"ladrc: the kernels were not built ahead of time ({last}); the first compiled run builds "
                  "them into the user cache", file=sys.stderr)
        else:
            self.announce(f"ladrc: built {done.stdout.strip()}", level=2)


class KernelDistribution(Distribution):
    """The wheel holds machine code (the ahead-of-time module): tagged for this platform, not pure."""

    def has_ext_modules(self) -> bool:
        return True


setup(cmdclass={"build_py": BuildPyWithKernels}, distclass=KernelDistribution)
