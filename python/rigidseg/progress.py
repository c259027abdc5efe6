"""Progress of a run, stage by stage.

:func:`rigidseg.segment` calls its ``progress`` callback as ``progress(done, total)``
after each frame, and, when the callback takes a third argument, as
``progress(done, total, stage)`` with the stage named (``"frames"``, ``"whole-sequence
stage"``, ``"window merges"``, ``"cluster motions"``); a stage that cannot count its
work reports ``0`` of ``1`` when it starts and ``1`` of ``1`` when it ends.

:class:`ProgressBar` is such a callback: one tqdm bar per stage on stderr, redrawn
every second (elapsed time) even while a stage reports nothing.

Examples
--------
>>> seen = []
>>> report(lambda done, total, stage: seen.append((done, total, stage)), 1, 4, "frames")
>>> report(lambda done, total: seen.append((done, total)), 2, 4, "frames")
>>> seen
[(1, 4, 'frames'), (2, 4)]
"""
from __future__ import annotations

import inspect
import sys
import threading
import time
from contextlib import contextmanager
from typing import Callable, Dict, List, Optional

FRAMES = "frames"


def _takes_stage(callback: Callable) -> bool:
    try:
        params = list(inspect.signature(callback).parameters.values())
    except (TypeError, ValueError):  # a builtin without a signature: the two-argument form
        return False
    if any(p.kind == p.VAR_POSITIONAL for p in params):
        return True
    return len([p for p in params if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]) >= 3


def report(progress: Optional[Callable], done: int, total: int, stage: str = FRAMES) -> None:
    """Call ``progress`` with the stage when it takes one, else with ``(done, total)``."""
    if progress is None:
        return
    if _takes_stage(progress):
        progress(done, total, stage)
    else:
        progress(done, total)


def note(message: str) -> None:
    """One line on stderr about how the input is treated (e.g. as unconstrained, and why)."""
    sys.stderr.write(f"rigidseg: {message}\n")
    sys.stderr.flush()


class ProgressBar:
    """A progress callback drawing one tqdm bar per stage on stderr.

    Parameters
    ----------
    enabled : bool, optional
        Default: when stderr is a terminal.
    unit : str
        The first stage's name when the caller names none (``"frames"``).
    refresh : float
        Seconds between redraws while a stage is silent.
    """

    def __init__(self, enabled: Optional[bool] = None, unit: str = FRAMES, refresh: float = 1.0):
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.unit = unit
        self._bar = None
        self._stage = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = None
        self._refresh = refresh

    def __call__(self, done: int, total: int, stage: Optional[str] = None) -> None:
        if not self.enabled:
            return
        from tqdm import tqdm

        stage = stage or self._stage or self.unit
        with self._lock:
            if stage != self._stage or self._bar is None or self._bar.total != total:
                self._close_bar()
                self._stage = stage
                self._bar = tqdm(total=total, desc=stage, unit="frame", file=sys.stderr,
                                 leave=True, dynamic_ncols=True, mininterval=0.2,
                                 bar_format=None if total > 1 else "{desc}: {elapsed}{postfix}")
                if self._thread is None:
                    self._thread = threading.Thread(target=self._tick, name="rigidseg-progress", daemon=True)
                    self._thread.start()
            self._bar.n = done
            self._bar.refresh()
            if done >= total:
                self._close_bar()

    def _close_bar(self) -> None:
        if self._bar is not None:
            if self._bar.total == 1 and self._bar.n >= 1:
                self._bar.set_postfix_str("done", refresh=False)
            self._bar.close()
            self._bar = None

    def _tick(self) -> None:  # the elapsed time moves while a stage reports nothing
        while not self._stop.wait(self._refresh):
            with self._lock:
                if self._bar is not None:
                    self._bar.refresh()

    def close(self) -> None:
        """End the refresher and the open bar."""
        self._stop.set()
        with self._lock:
            self._close_bar()

    def __enter__(self) -> "ProgressBar":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Timer:
    """Accumulates seconds per named stage. Stages may nest (deferred motion distances
    run inside refine or merge); a nested stage's time counts for it alone, so the
    stages add up to the wall time."""

    def __init__(self):
        self.seconds: Dict[str, float] = {}
        self._stack: List[List] = []  # [stage, start] of the running stages

    @contextmanager
    def __call__(self, stage: str):
        now = time.perf_counter()
        if self._stack:  # pause the enclosing stage
            outer = self._stack[-1]
            self.seconds[outer[0]] = self.seconds.get(outer[0], 0.0) + now - outer[1]
        self._stack.append([stage, now])
        try:
            yield
        finally:
            end = time.perf_counter()
            name, start = self._stack.pop()
            self.seconds[name] = self.seconds.get(name, 0.0) + end - start
            if self._stack:
                self._stack[-1][1] = end  # resume the enclosing stage
