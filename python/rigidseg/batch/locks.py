"""File locks: one batch per output folder, one task per sequence.

Both are ``flock`` locks, which the kernel releases when their process dies, so a killed
batch or worker never leaves a stale lock behind.
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import time
from pathlib import Path
from typing import Iterator

from ..errors import InputError


class BatchLock:
    """Exclusive lock of a batch output folder, held for the whole batch.

    Parameters
    ----------
    path : Path
        The lock file (``DIR/.batch/lock``); it records who holds it.

    Raises
    ------
    InputError
        On entry, when another batch holds the lock (its pid, host and start time named).
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        self._fd = None

    def __enter__(self) -> "BatchLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 4096).decode("utf-8", "replace").strip()
            os.close(fd)
            try:
                who = json.loads(holder)
                who = f"pid {who['pid']} on {who['host']}, since {who['started']}"
            except (ValueError, KeyError, TypeError):
                who = "holder unknown"
            raise InputError(f"{self.path.parent.parent}: another rigidseg batch is running on this "
                             f"folder ({who}); wait for it to end") from None
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                 "started": time.strftime("%Y-%m-%d %H:%M:%S")}).encode())
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


@contextlib.contextmanager
def sequence_lock(path: Path) -> Iterator[None]:
    """Hold the lock of one sequence, waiting for a task that still computes it (for
    instance one left running by a killed batch)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock
