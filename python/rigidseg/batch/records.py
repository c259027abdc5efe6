"""Per-sequence records of a batch (``DIR/.batch/records/NAME.json``), the markers of
running tasks, the log, and the test of whether a result can be reused."""
from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import time
from pathlib import Path
from typing import Optional

from ..atomic import atomic_file
from .fingerprint import file_fingerprints, input_files, same_inputs
from .layout import Layout

RESULT_FILES = ("summary.json", "labels.npz", "motions.npz")


def read_record(layout: Layout, name: str) -> Optional[dict]:
    """The record of ``name``, or None (none yet, or unreadable: the sequence is redone)."""
    try:
        data = json.loads(layout.record(name).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def write_record(layout: Layout, name: str, record: dict) -> None:
    with atomic_file(layout.record(name), "w") as fh:
        json.dump(record, fh, indent=1)


def append_log(layout: Layout, event: dict) -> None:
    """Append one JSON line (a single ``write`` on an ``O_APPEND`` file)."""
    layout.log.parent.mkdir(parents=True, exist_ok=True)
    line = json.dumps({"time": time.strftime("%Y-%m-%dT%H:%M:%S"), **event}) + "\n"
    fd = os.open(layout.log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
    try:
        os.write(fd, line.encode())
    finally:
        os.close(fd)


def read_log(layout: Layout) -> list:
    """Every event of the log, oldest first (a torn last line is left out)."""
    try:
        lines = layout.log.read_text().splitlines()
    except OSError:
        return []
    events = []
    for line in lines:
        with contextlib.suppress(ValueError):
            events.append(json.loads(line))
    return events


def result_complete(folder: Path, export_meshes: bool = False) -> bool:
    """True when ``folder`` holds every file ``rigidseg segment`` writes."""
    if not all((folder / f).is_file() for f in RESULT_FILES):
        return False
    return not export_meshes or (folder / "meshes").is_dir()


def is_current(record: Optional[dict], spec, layout: Layout, content: bool = False) -> bool:
    """True when ``spec``'s result can be reused: done from the same input, truth and
    parameters, complete on disk, and its input files unchanged (same size and
    modification time; with ``content``, the same SHA-256)."""
    if not record or record.get("status") != "done":
        return False
    if (record.get("input"), record.get("truth"), record.get("params_hash")) != (spec.input, spec.truth, spec.params_hash):
        return False
    if not result_complete(layout.result(spec.name), spec.export_meshes):
        return False
    current = file_fingerprints(input_files(spec.input, spec.truth), content=content)
    return same_inputs(record.get("inputs", []), current, content=content)


def write_running(layout: Layout, name: str, info: dict) -> None:
    with atomic_file(layout.running(name), "w") as fh:
        json.dump(info, fh)


def read_running(layout: Layout, name: str) -> Optional[dict]:
    try:
        return json.loads(layout.running(name).read_text())
    except (OSError, ValueError):
        return None


def clear_running(layout: Layout, name: str) -> None:
    with contextlib.suppress(FileNotFoundError):
        layout.running(name).unlink()


def running_names(layout: Layout) -> set:
    """Names whose task has a running marker (one directory listing)."""
    try:
        return {e.name[:-5] for e in os.scandir(layout.running_dir) if e.name.endswith(".json")}
    except FileNotFoundError:
        return set()


def remove_stale_temps(layout: Layout, name: str) -> None:
    """Remove the temporary folders an interrupted write of ``name`` left behind.

    :func:`rigidseg.atomic.recover` does it where the atomic writes provide it; otherwise
    the temporaries :func:`rigidseg.atomic.atomic_dir` names ``.NAME.XXXXXXXX.part`` /
    ``.old`` are removed here (the caller holds the sequence's lock, so no live write
    of ``name`` owns them).
    """
    from .. import atomic

    recover = getattr(atomic, "recover", None)
    if recover is not None:
        recover(layout.result(name))
        return
    pattern = re.compile(rf"^\.{re.escape(name)}\.[A-Za-z0-9_]{{8}}\.(part|old)$")
    with contextlib.suppress(FileNotFoundError):
        for entry in os.scandir(layout.out):
            if entry.is_dir(follow_symlinks=False) and pattern.match(entry.name):
                shutil.rmtree(entry.path, ignore_errors=True)
