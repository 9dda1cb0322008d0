"""Reading the user's input files safely, and writing outputs that cannot escape their folder.

Every file the package reads on the user's behalf (scenario, URDF, CSV reference or
disturbance, study) goes through :func:`read_input_text`: it must be a regular file
(not a FIFO, a device such as ``/dev/zero`` or a folder), at most a stated size, and
UTF-8 text.

Every file a command writes goes through :func:`write_output`: it is written to a
temporary file in its folder and renamed into place, so a reader never sees half a file
and nothing is ever written *through* what sits at the output path. What sits there is
checked first (:func:`check_output_file`), and refused with one line (:class:`InputError`):
a symbolic link (dangling too), a file with more than one hard link (another name shares
its contents), a FIFO, socket or device (never opened: opening a FIFO blocks), a folder.
Output folders go through :func:`prepare_output_dir` before any work: it creates the
folder, proves it writable and applies the same checks to every file the command will
write there, and refuses a run where one of those files is one of the run's own input
files, compared by resolved path and by ``(st_dev, st_ino)`` (a hard link or a symbolic
link to an input is caught whatever its name).
"""

from __future__ import annotations

import argparse
import os
import stat
import tempfile
from collections.abc import Callable, Iterable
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
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else _kind(st.st_mode)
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


def _shown(path: str | Path) -> str:
    text = str(path)
    return repr(text) if len(text) <= 200 else repr(text[:200] + "...")


def output_path(text: str) -> Path:
    """An argparse type for ``--out``: a non-empty path (``--out ""`` would write into the current folder).

    Raises
    ------
    argparse.ArgumentTypeError
        ``text`` is empty or blank, or holds a NUL character.
    """
    if not text.strip():
        raise argparse.ArgumentTypeError(f"expected a path, got {text!r}")
    if "\0" in text:
        raise argparse.ArgumentTypeError(f"a NUL character in {_shown(text)}")
    return Path(text)


def _kind(mode: int) -> str | None:
    """What a non-regular, non-folder, non-link file is (``None`` for a regular file or a folder)."""
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return None
    return "a special file"


def output_problem(path: str | Path) -> str | None:
    """Why writing a new file at ``path`` could reach anything but that file, or ``None``.

    ``None`` for a missing path or a regular file with one link (it is replaced). Nothing is
    opened. Otherwise a phrase such as ``"is a symbolic link (to '/etc/passwd'); refusing to write
    through it"``: a symbolic link (dangling too), a regular file with more than one hard link, a
    FIFO, socket or device, a folder.
    """
    p = Path(path)
    try:
        st = os.lstat(p)
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        return f"cannot be checked ({getattr(exc, 'strerror', None) or exc})"
    if stat.S_ISLNK(st.st_mode):
        try:
            target = os.readlink(p)
        except OSError:
            target = "?"
        dangling = "" if os.path.exists(p) else ", which does not exist"
        return f"is a symbolic link (to {_shown(target)}{dangling}); refusing to write through it"
    if stat.S_ISDIR(st.st_mode):
        return "is a folder, where a file is to be written"
    kind = _kind(st.st_mode)
    if kind is not None:
        return f"is {kind}, not a regular file; refusing to open it"
    if st.st_nlink > 1:
        return (f"has {st.st_nlink} hard links (another name shares its contents); refusing to write over it")
    return None


def check_output_file(path: str | Path, field: str = "--out") -> None:
    """Refuse an output path where writing could reach anything but a new file of its own
    (:func:`output_problem`).

    Raises
    ------
    InputError
        One line naming ``field``, the path and the problem, ending with what to do.
    """
    problem = output_problem(path)
    if problem is not None:
        raise InputError(f"{field}: {_shown(path)} {problem}: remove it or choose another output folder")


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: The process's umask, read once: outputs get the permissions a plain ``open`` would give them.
_UMASK = _umask()

#: What :func:`write_output` writes: text (UTF-8), bytes, or a function writing a file at the path it is given.
Content = str | bytes | Callable[[Path], object]


def write_output(path: str | Path, content: Content, field: str = "--out", exclusive: bool = False) -> Path:
    """Write one output file: to a temporary file in its folder, renamed into place.

    The only way this package writes a user's output. The folder must exist. What sits at
    ``path`` is checked first (:func:`check_output_file`); the rename replaces a file, it never
    writes through a link, and a failure (disk full, an exception in ``content``) leaves the old
    file, if any, as it was and no temporary file behind.

    Parameters
    ----------
    path : str or Path
        The output file.
    content : str, bytes or callable
        Text (written as UTF-8), bytes, or ``content(tmp)``, which writes the file ``tmp`` (a
        path in the same folder whose name ends with ``path``'s suffix, so that writers choosing
        the format by suffix, such as Matplotlib's ``savefig``, choose the same one).
    field : str
        The option naming the output, for messages.
    exclusive : bool
        Place the file only where nothing is (a hard link of the temporary file, then its name
        removed): :class:`FileExistsError` if something appeared at ``path`` meanwhile, which is
        then left as it is (a database two runs create at once is created once).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InputError
        ``path`` is refused by :func:`check_output_file`.
    OSError
        Writing failed (the folder is missing or read-only, the disk is full).
    """
    p = Path(path)
    check_output_file(p, field)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name[:80]}.", suffix=f".tmp{p.suffix[:16]}", dir=p.parent)
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)
        if callable(content):
            os.close(fd)
            fd = -1
            content(Path(tmp))
        else:
            data = content.encode("utf-8") if isinstance(content, str) else bytes(content)
            with os.fdopen(fd, "wb") as fh:
                fd = -1
                fh.write(data)
        if exclusive:
            os.link(tmp, p)
            os.unlink(tmp)
        else:
            os.replace(tmp, p)
    except BaseException:
        if fd >= 0:
            os.close(fd)
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return p


def _identity(path: Path) -> tuple[Path | None, tuple[int, int] | None]:
    """``path`` resolved and its ``(st_dev, st_ino)`` (following links); ``None`` where unknown."""
    try:
        resolved = path.resolve()
    except (OSError, RuntimeError, ValueError):
        resolved = None
    try:
        st = os.stat(path)
        ident = (st.st_dev, st.st_ino)
    except (OSError, ValueError):
        ident = None
    return resolved, ident


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether ``a`` and ``b`` are the same existing file: the same resolved path, or the same
    ``(st_dev, st_ino)`` (a hard link, a symbolic link)."""
    a_path, a_id = _identity(Path(a))
    b_path, b_id = _identity(Path(b))
    return (a_id is not None and a_id == b_id) or (a_path is not None and a_path == b_path and a_id is not None)


def check_not_input(target: str | Path, protect: Iterable[str | Path], field: str = "--out") -> None:
    """Refuse writing ``target`` where it is one of the files ``protect`` (the run's inputs).

    Compared by resolved path and by ``(st_dev, st_ino)``: a hard link or a symbolic link to an
    input is caught whatever its name.

    Raises
    ------
    InputError
        One line naming the output and the input.
    """
    t_path, t_id = _identity(Path(target))
    for p in protect:
        p_path, p_id = _identity(Path(p))
        if (t_path is not None and t_path == p_path) or (t_id is not None and t_id == p_id):
            raise InputError(f"{field}: writing {_shown(target)} would overwrite an input file of this run "
                             f"({_shown(p)}); choose another output folder")


def prepare_output_dir(path: Path, field: str = "--out", protect: Iterable[str | Path] = (),
                       writes: Iterable[str] = ()) -> Path:
    """Create the output folder ``path``, check that files can be written in it, and check the
    files the command will write there, before any work.

    Parameters
    ----------
    path : Path
        The output folder (created with its parents).
    field : str
        The option naming it, for messages.
    protect : iterable of paths
        The run's input files: refused if one of ``writes`` is one of them (:func:`check_not_input`).
    writes : iterable of str
        File names (relative to ``path``, possibly in sub-folders the command creates) the command
        will write; each is checked with :func:`check_output_file`, and a sub-folder on the way
        must be a real folder (not a symbolic link, not a file) or absent.

    Raises
    ------
    InputError
        One line: the path is a file, lies under a file, cannot be created or written; an output
        path is refused; writing would overwrite an input file.
    """
    shown = _shown(path)
    if "\0" in str(path):
        raise InputError(f"{field}: a NUL character in {shown}")
    if str(path) == "":
        raise InputError(f"{field}: expected a path, got ''")
    if path.exists() and not path.is_dir():
        raise InputError(f"{field}: {shown} is a file, not a folder")
    if path.is_symlink() and not path.exists():
        raise InputError(f"{field}: {shown} is a symbolic link to a folder that does not exist "
                         f"({_shown(os.readlink(path))})")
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
    protect = list(protect)
    for name in writes:
        target = path / name
        check_not_input(target, protect, field)
        for depth in range(1, len(Path(name).parts)):
            folder = path.joinpath(*Path(name).parts[:depth])
            if folder.is_symlink():
                raise InputError(f"{field}: {_shown(folder)} is a symbolic link; refusing to write through it: "
                                 f"remove it or choose another output folder")
            if folder.exists() and not folder.is_dir():
                raise InputError(f"{field}: {_shown(folder)} is a file, where a folder is to be created")
        check_output_file(target, field)
    return path
