"""Write outputs so that an interrupted run never leaves a complete-looking result.

Files are written under a temporary name in the same folder and renamed into place
(an atomic operation on POSIX file systems); a result folder is assembled under a
temporary name and renamed as a whole. An existing result is replaced by swapping the
two folders in one step (Linux ``renameat2(RENAME_EXCHANGE)``), or, where the file
system cannot swap, by two renames with the previous result kept in a ``.old`` folder
in between.

Temporary names carry the writing process's id: ``.NAME.PID.XXXXXXXX.part`` and
``.NAME.PID.XXXXXXXX.old``. A process killed while writing leaves them behind;
:func:`recover`, which every writer of ``NAME`` calls first, removes the parts whose
writer is gone, restores a previous result stranded in an ``.old`` folder (if ``NAME``
is missing), and leaves the parts of a live writer alone.

Failures to write (a path under a regular file, a read-only file system, a full disk)
are :class:`~rigidseg.errors.InputError` naming the path; nothing is left behind.
"""
from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Iterator, Optional, Union

from .errors import InputError

PathLike = Union[str, Path]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _prefix(path: Path) -> str:
    return f".{path.name}.{os.getpid()}."


def _temporaries(path: Path) -> re.Pattern:
    return re.compile(r"\." + re.escape(path.name) + r"\.(\d+)\.[A-Za-z0-9_]{6,}\.(part|old)$")


def _boot_time() -> Optional[float]:
    try:
        with open("/proc/stat") as fh:
            for line in fh:
                if line.startswith("btime "):
                    return float(line.split()[1])
    except OSError:
        pass
    return None


def _writer_alive(pid: int, created: float) -> bool:
    """Whether process ``pid`` may still be writing a temporary created at ``created``."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # alive, another user's
    # a reused id: the live process started after the temporary was made
    boot = _boot_time()
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        started = boot + int(fields[19]) / os.sysconf("SC_CLK_TCK") if boot is not None else None
    except (OSError, ValueError, IndexError):
        started = None
    return started is None or started <= created + 1.0


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            path.unlink()


def recover(path: PathLike) -> None:
    """Clean up after writers of ``path`` that were killed: restore a previous result
    stranded in their ``.old`` folder when ``path`` is missing, and remove their parts.
    Temporaries of live writers are left alone."""
    path = Path(path)
    pattern = _temporaries(path)
    try:
        entries = [e for e in path.parent.iterdir() if pattern.match(e.name)]
    except OSError:
        return
    stale = []
    for entry in entries:
        m = pattern.match(entry.name)
        try:
            created = entry.lstat().st_mtime
        except OSError:
            continue
        if not _writer_alive(int(m.group(1)), created):
            stale.append((created, m.group(2), entry))
    for _, kind, entry in sorted(stale, key=lambda s: -s[0]):  # newest first
        previous = entry / "previous"
        if kind == "old" and previous.exists() and not os.path.lexists(path):
            with contextlib.suppress(OSError):
                os.replace(previous, path)
    for _, _, entry in stale:
        _remove(entry)


def _cannot_write(path: Path, exc: OSError) -> InputError:
    why = exc.strerror or str(exc)
    if isinstance(exc, (FileExistsError, NotADirectoryError)) or exc.errno == errno.ENOTDIR:
        why = f"{why} (a part of the path is a file, not a folder)"
    return InputError(f"{path}: cannot write here: {why}")


@contextlib.contextmanager
def disk_errors() -> Iterator[None]:
    """A full disk or a read-only file system met by temporary files (frame caches,
    spills) is the machine's problem, not a bug: an InputError, not a traceback."""
    try:
        yield
    except OSError as exc:
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS):
            raise
        where = f" {exc.filename}" if exc.filename else " a temporary file"
        raise InputError(f"cannot write{where}: {exc.strerror}; no result was written") from None


def _make_parent(path: Path) -> None:
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _cannot_write(path, exc) from None
    if not parent.is_dir():
        raise InputError(f"{path}: cannot write here: {parent} is not a folder")


def check_output(path: PathLike, overwrite: bool = False, folder: bool = True) -> Path:
    """Check, before a long computation, that ``path`` can be written: recovers after
    killed writers, refuses an existing output (unless ``overwrite``), a folder where a
    file is wanted (or the reverse), a path under a regular file, or a folder that is
    not writable."""
    path = Path(path)
    recover(path)
    if os.path.lexists(path):
        if not overwrite and folder:
            raise InputError(f"{path}: already exists (use --overwrite to replace it)")
        if folder and not path.is_dir():
            raise InputError(f"{path}: exists and is not a folder")
        if not folder and path.is_dir():
            raise InputError(f"{path}: is a folder, a file name is needed")
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(f"{path}: cannot write here: {ancestor} is a file, not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise InputError(f"{path}: cannot write here: {ancestor} is not writable")
    return path


@contextlib.contextmanager
def atomic_file(path: PathLike, mode: str = "wb") -> Iterator:
    """Open a temporary file beside ``path``; on success rename it to ``path``."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder, a file name is needed")
    _make_parent(path)
    recover(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=_prefix(path), suffix=".part", dir=path.parent)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files; outputs are ordinary files
    except OSError as exc:
        raise _cannot_write(path, exc) from None
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise _cannot_write(path, exc) from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one atomic step (Linux renameat2); False where unsupported."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(b))


@contextlib.contextmanager
def atomic_dir(path: PathLike, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary folder beside ``path``; on success it becomes ``path``.

    An existing ``path`` is refused unless ``overwrite``; it is then replaced only once
    the new result is complete.
    """
    path = check_output(path, overwrite=overwrite)
    _make_parent(path)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=_prefix(path), suffix=".part", dir=path.parent))
        os.chmod(tmp, 0o777 & ~_umask())
    except OSError as exc:
        raise _cannot_write(path, exc) from None
    try:
        yield tmp
        if path.exists():
            if _exchange(tmp, path):
                shutil.rmtree(tmp, ignore_errors=True)  # now the previous result
            else:
                old = Path(tempfile.mkdtemp(prefix=_prefix(path), suffix=".old", dir=path.parent))
                os.replace(path, old / "previous")
                os.replace(tmp, path)
                shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise _cannot_write(path, exc) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
