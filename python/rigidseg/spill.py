"""Temporary files that hold per-frame data out of memory (deleted on close)."""
from __future__ import annotations

import os
import tempfile


class TempSpill:
    """An anonymous read/write temporary file; subclasses define the record layout."""

    def __init__(self, prefix: str):
        fd, self.path = tempfile.mkstemp(prefix=prefix, suffix=".bin")
        self.fh = os.fdopen(fd, "w+b")

    def close(self) -> None:
        self.fh.close()
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass
