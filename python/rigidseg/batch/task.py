"""One task of a batch: segment one sequence into ``DIR/NAME/`` as ``rigidseg segment``
does, measure it, and record it. Runs on a worker; never raises for bad input (a
failure is a row with its one-line error)."""
from __future__ import annotations

import os
import socket
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional

from ..errors import InputError
from .fingerprint import file_fingerprints, input_files
from .layout import Layout
from .locks import sequence_lock
from .records import (append_log, clear_running, is_current, read_record, remove_stale_temps, write_record,
                      write_running)
from .resources import capped_threads, peak_memory_mb, reset_peak_memory


@dataclass(frozen=True)
class TaskSpec:
    """Everything a worker needs to compute one sequence (picklable, paths absolute).

    Attributes
    ----------
    name : str
        The result folder's name in ``out``.
    input : str
        The sequence (what ``rigidseg segment`` is given).
    out : str
        The batch's output folder.
    params : dict
        The resolved :class:`rigidseg.Params`, as a dict.
    params_hash : str
        Hash of ``params`` and ``export_meshes`` (:func:`rigidseg.batch.fingerprint.params_hash`).
    truth, truth_auto
        See :class:`rigidseg.batch.entries.Entry`.
    export_meshes : bool
    threads : int
        OpenMP threads (and registration threads) of this task.
    verify : bool
        Compare input contents, not modification times, to decide whether to reuse a result.
    collision_of : str, optional
        The name this sequence would have had without a collision.
    run_id : str
        The batch run's id: a result computed earlier in the same run is ``done``, not
        ``skipped``, when an attempt finds it (e.g. one recomputed after its worker died).
    key : str
        The Dask key of this attempt (written in the running marker).
    """

    name: str
    input: str
    out: str
    params: dict
    params_hash: str
    truth: Optional[str] = None
    truth_auto: bool = False
    export_meshes: bool = False
    threads: int = 1
    verify: bool = False
    collision_of: Optional[str] = None
    run_id: str = ""
    key: str = ""


def one_line(exc: BaseException) -> str:
    """An exception as one line: an InputError's message, otherwise ``Type: message``."""
    text = str(exc) if isinstance(exc, InputError) else f"{type(exc).__name__}: {exc}"
    text = " ".join(text.split())
    return text if len(text) <= 500 else text[:497] + "..."


def worker_name() -> str:
    """The Dask worker's address, or ``host:pid`` outside a worker."""
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


def base_row(spec: TaskSpec, status: str) -> dict:
    return {"name": spec.name, "status": status, "input": spec.input, "truth": spec.truth,
            "collision_of": spec.collision_of, "params_hash": spec.params_hash}


def reused_row(record: dict, spec: TaskSpec) -> dict:
    """The index row of a reused result: ``skipped``, or ``done`` when this run computed it."""
    status = "done" if spec.run_id and record.get("run_id") == spec.run_id else "skipped"
    return {**record.get("row", {}), **base_row(spec, status), "truth": record.get("row", {}).get("truth")}


def failed_record(spec: TaskSpec, error: str, inputs=None, worker: str = "") -> dict:
    """Record (with its row) of a sequence that failed, e.g. when its worker died."""
    row = {**base_row(spec, "failed"), "error": error, "worker": worker,
           "computed": time.strftime("%Y-%m-%dT%H:%M:%S")}
    return {"name": spec.name, "status": "failed", "input": spec.input, "truth": spec.truth,
            "params_hash": spec.params_hash, "params": spec.params, "inputs": inputs or [], "row": row,
            "run_id": spec.run_id}


def run_sequence(spec: TaskSpec) -> dict:
    """Compute one sequence unless its result can be reused; return its index row.

    Holds the sequence's lock throughout, so a task left running by a killed batch is
    waited for, and its result reused, instead of computed twice.
    """
    layout = Layout(Path(spec.out))
    with sequence_lock(layout.sequence_lock(spec.name)):
        record = read_record(layout, spec.name)
        if is_current(record, spec, layout, content=spec.verify):
            append_log(layout, {"name": spec.name, "event": "skipped"})
            return reused_row(record, spec)
        worker = worker_name()
        write_running(layout, spec.name, {"key": spec.key, "worker": worker, "pid": os.getpid(),
                                          "host": socket.gethostname(), "started": time.time()})
        try:
            return _compute(spec, layout, worker)
        finally:
            clear_running(layout, spec.name)


def _compute(spec: TaskSpec, layout: Layout, worker: str) -> dict:
    from ..io import load_sequence
    from ..params import Params
    from ..pipeline import segment
    from .quality import measures

    computed_id = uuid.uuid4().hex
    append_log(layout, {"name": spec.name, "event": "start", "computed_id": computed_id, "worker": worker})
    remove_stale_temps(layout, spec.name)
    row, inputs = base_row(spec, "done"), []
    reset_peak_memory()
    start = time.perf_counter()
    try:
        # fingerprinted before reading: a file changed during the run is redone next time
        inputs = file_fingerprints(input_files(spec.input, spec.truth), content=True)
        params = Params.from_dict(spec.params)
        with capped_threads(spec.threads), ThreadPoolExecutor(max_workers=spec.threads) as pool:
            # as `rigidseg segment` does; the pool runs an unconstrained sequence's registrations
            sequence = load_sequence(spec.input)
            seg = segment(sequence, params=params, executor=pool)
            frames = sequence.select(params.frames)
            seg.save(layout.result(spec.name), overwrite=True, export_meshes=spec.export_meshes, sequence=frames)
            row.update(measures(seg, frames, spec.truth, spec.truth_auto))
        row["error"] = None
    except Exception as exc:  # noqa: BLE001 - a failure is data: recorded, and the batch goes on
        row.update(status="failed", error=one_line(exc))
    row.update(seconds=round(time.perf_counter() - start, 3), peak_memory_mb=peak_memory_mb(), worker=worker,
               computed=time.strftime("%Y-%m-%dT%H:%M:%S"), computed_id=computed_id)
    record = {"name": spec.name, "status": row["status"], "input": spec.input, "truth": spec.truth,
              "params_hash": spec.params_hash, "params": spec.params, "inputs": inputs, "row": row,
              "run_id": spec.run_id, "spec": asdict(spec)}
    write_record(layout, spec.name, record)
    append_log(layout, {"name": spec.name, "event": row["status"], "computed_id": computed_id, "worker": worker})
    return row
