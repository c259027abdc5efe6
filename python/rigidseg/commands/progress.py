"""A small progress bar on stderr (only when stderr is a terminal, or when forced)."""
from __future__ import annotations

import sys
import time


class ProgressBar:
    def __init__(self, label: str = "frames", enabled: bool = None):
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.start = time.perf_counter()

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        width = 30
        filled = int(width * done / max(total, 1))
        rate = done / max(time.perf_counter() - self.start, 1e-9)
        sys.stderr.write(f"\r[{'#' * filled}{' ' * (width - filled)}] {done}/{total} {self.label} {rate:5.1f}/s")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()
