"""Compiles one kernel into ``$LADRC_CACHE_DIR``, for ``conftest.py``'s warm-up under ``-n``:
``python tests/warm_up.py single|lanes DONE_FILE``. Writes its exit status to ``DONE_FILE`` when it ends,
whatever happened (the workers wait for that file).

* ``single``: the single-run kernel (:func:`ladrc.compiled.engine.jit_kernels`).
* ``lanes``: the batch kernel, by a study of 8 short samples (half the lanes: it runs on them; the
  single-run kernel is not loaded).
"""

from __future__ import annotations

import sys
import tempfile
import traceback
from pathlib import Path

STUDY = """
duration = 0.01
[sweep]
scenario = "paper-tracking"
samples = 8
seed = 1
controllers = ["LADRC", "PID"]
tolerance = { rms_error = 0.2 }
[sweep.vary]
"robot.payload_mass" = { dist = "uniform", low = 0.0, high = 1.0 }
"""


def single() -> None:
    from ladrc.compiled.engine import jit_kernels

    jit_kernels()


def lanes() -> None:
    from ladrc.compiled.engine import jit_is_cached
    from ladrc.studies.runner import run_sweep
    from ladrc.studies.sweep import study_from_text

    with tempfile.TemporaryDirectory() as d:
        run_sweep(study_from_text(STUDY, str(Path(d) / "study.toml"), Path(d)), Path(d) / "out", workers=0)
    if not jit_is_cached("lanes_kernel", "closed_loop_lanes"):
        raise RuntimeError("the warm-up study did not run on the batch kernel")


KERNELS = {"single": single, "lanes": lanes}

if __name__ == "__main__":
    status = 1
    try:
        KERNELS[sys.argv[1]]()
        status = 0
    except BaseException:
        traceback.print_exc()
    finally:
        Path(sys.argv[2]).write_text(str(status))
    sys.exit(status)
