"""Where a batch keeps its files inside its output folder ``DIR``.

``DIR/NAME/`` are the result folders, exactly as ``rigidseg segment`` writes them;
``DIR/index.csv`` (and ``index.parquet``) the index, ``DIR/report.html`` the summary.
The batch's own state lives in ``DIR/.batch/``: the batch lock, one record per sequence
(``records/NAME.json``: what was computed, from which inputs and parameters), the
per-sequence locks, the markers of running tasks, and an append-only log.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

STATE = ".batch"
#: Names a sequence cannot take (they are the batch's own files).
RESERVED = frozenset({"index.csv", "index.parquet", "report.html", STATE})


@dataclass(frozen=True)
class Layout:
    """The paths of one batch output folder.

    Attributes
    ----------
    out : Path
        The batch's output folder ``DIR``.
    """

    out: Path

    @property
    def state(self) -> Path:
        return self.out / STATE

    @property
    def lock(self) -> Path:
        """Held by the batch running on ``DIR`` (a second one is refused)."""
        return self.state / "lock"

    @property
    def log(self) -> Path:
        """One JSON line per task event (start, done, failed, skipped)."""
        return self.state / "log.jsonl"

    @property
    def index_csv(self) -> Path:
        return self.out / "index.csv"

    @property
    def index_parquet(self) -> Path:
        return self.out / "index.parquet"

    @property
    def report_html(self) -> Path:
        return self.out / "report.html"

    def result(self, name: str) -> Path:
        """The result folder of sequence ``name``."""
        return self.out / name

    def record(self, name: str) -> Path:
        return self.state / "records" / f"{name}.json"

    def sequence_lock(self, name: str) -> Path:
        """Held by the task computing ``name``, so that it is computed once at a time."""
        return self.state / "locks" / f"{name}.lock"

    def running(self, name: str) -> Path:
        """Exists while a task computes ``name``: which attempt, on which worker."""
        return self.state / "running" / f"{name}.json"

    @property
    def running_dir(self) -> Path:
        return self.state / "running"
