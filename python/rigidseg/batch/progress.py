"""A progress bar over the sequences of a batch, on stderr."""
from __future__ import annotations

import sys
import time
from typing import Callable, Optional, Union

ProgressLike = Union[None, bool, Callable[[int, int], None]]


class BatchProgress:
    """Sequences finished out of ``total``, with the failed and reused ones counted.

    Parameters
    ----------
    total : int
    progress : None, bool or callable(done, total)
        None: a bar when stderr is a terminal; True/False: always/never; a callable is
        called instead of drawing.
    """

    def __init__(self, total: int, progress: ProgressLike = None):
        self.total = total
        self.callback: Optional[Callable[[int, int], None]] = progress if callable(progress) else None
        self.enabled = self.callback is None and (sys.stderr.isatty() if progress is None else bool(progress))
        self.start = time.perf_counter()
        self.done = self.failed = self.skipped = 0

    def restart_clock(self) -> None:
        """Measure the rate from now (the engine has started)."""
        self.start = time.perf_counter()

    def add(self, status: str) -> None:
        """Count one finished sequence (``done``, ``failed`` or ``skipped``) and redraw."""
        self.done += 1
        self.failed += status == "failed"
        self.skipped += status == "skipped"
        self.draw()

    def draw(self) -> None:
        if self.callback is not None:
            self.callback(self.done, self.total)
            return
        if not self.enabled:
            return
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        elapsed = time.perf_counter() - self.start
        computed = self.done - self.skipped
        rate = f"{elapsed / computed:6.1f} s/sequence" if computed else ""
        sys.stderr.write(f"\r[{'#' * filled}{' ' * (width - filled)}] {self.done}/{self.total} sequences "
                         f"({self.failed} failed, {self.skipped} reused) {rate}")
        if self.done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()
