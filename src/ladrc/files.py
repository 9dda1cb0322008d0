"""Reading the user's input files safely, and checking output folders before any work.

Every file the package reads on the user's behalf (scenario, URDF, CSV reference or
disturbance, study) goes through :func:`read_input_text`: it must be a regular file
(not a FIFO, a device such as ``/dev/zero`` or a folder), at most a stated size, and
UTF-8 text. Output folders go through :func:`prepare_output_dir`, which creates the
folder and proves it writable before a simulation starts, and refuses a folder where
writing would overwrite one of the run's own input files.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Iterable
from pathlib import Path

from .errors import InputError

#: Size limits of input files, bytes, by kind.
MAX_SCENARIO_BYTES = 1 << 20  # 1 MiB
MAX_URDF_BYTES = 16 << 20  # 16 MiB
MAX_CSV_BYTES = 256 << 20  # 256 MiB


def _mib(nbytes: int) -> str:
    return f"{nbytes / (1 << 20):g} MiB"


def read_input_text(path: str | Path, field: str, max_bytes: int) -> str:
    """The text of a user's input file, checked.

    Parameters
    ----------
    path : str or Path
    field : str
        The scenario field or argument naming the file (for messages), e.g. ``"robot.urdf"``.
    max_bytes : int
        Files larger than this are refused.

    Raises
    ------
    InputError
        One line naming ``field`` and the file: missing, not a regular file, too large, not UTF-8.
    """
    p = Path(path)
    shown = repr(str(p)) if len(str(p)) <= 200 else repr(str(p)[:200] + "...")
    try:
        st = os.stat(p)
    except (OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise InputError(f"{field}: cannot read {shown} ({reason})") from None
    if not stat.S_ISREG(st.st_mode):
        kind = ("a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode)
                else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "not a plain file")
        raise InputError(f"{field}: {shown} is {kind}, expected a regular file")
    if st.st_size > max_bytes:
        raise InputError(f"{field}: {shown} is {_mib(st.st_size)}, larger than the limit {_mib(max_bytes)}")
    try:
        with open(p, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise InputError(f"{field}: cannot read {shown} ({exc.strerror})") from None
    if len(data) > max_bytes:  # grew since stat
        raise InputError(f"{field}: {shown} is larger than the limit {_mib(max_bytes)}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{field}: {shown} is not UTF-8 text (byte {exc.start}: {data[exc.start:exc.start + 1]!r})"
                         ) from None


def prepare_output_dir(path: Path, field: str = "--out", protect: Iterable[str | Path] = (),
                       writes: Iterable[str] = ()) -> Path:
    """Create the output folder ``path`` and check that files can be written in it.

    Parameters
    ----------
    path : Path
        The output folder (created with its parents).
    field : str
        The option naming it, for messages.
    protect : iterable of paths
        The run's input files: refused if one of ``writes`` inside ``path`` is one of them.
    writes : iterable of str
        File names (relative to ``path``) the command will write.

    Raises
    ------
    InputError
        One line: the path is a file, lies under a file, cannot be created or written, or
        writing would overwrite an input file.
    """
    shown = repr(str(path)) if len(str(path)) <= 200 else repr(str(path)[:200] + "...")
    if "\0" in str(path):
        raise InputError(f"{field}: a NUL character in {shown}")
    if path.exists() and not path.is_dir():
        raise InputError(f"{field}: {shown} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (OSError, ValueError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        if isinstance(exc, (FileExistsError, NotADirectoryError)):
            reason = "a part of the path is a file"
        raise InputError(f"{field}: cannot create the folder {shown} ({reason})") from None
    try:
        fd, probe = tempfile.mkstemp(prefix=".ladrc-write-test-", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"{field}: cannot write in {shown} ({exc.strerror})") from None
    protected = set()
    for p in protect:
        try:
            protected.add(Path(p).resolve())
        except (OSError, ValueError):
            continue
    for name in writes:
        target = (path / name).resolve()
        if target in protected:
            raise InputError(f"{field}: writing {str(path / name)!r} would overwrite an input file of this run; "
                             f"choose another output folder")
    return path
