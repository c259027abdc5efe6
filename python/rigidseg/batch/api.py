"""``rigidseg.batch``: segment every sequence of a dataset, resumably, on a Dask cluster."""
from __future__ import annotations

import logging
import os
import time
import uuid
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple, Union

from ..errors import InputError
from ..params import Params
from . import task as _task
from .entries import Entry, assign_names
from .fingerprint import input_files, params_hash, total_bytes
from .index import to_frame, write_index
from .layout import Layout
from .locks import BatchLock
from .overrides import canonical
from .progress import BatchProgress, ProgressLike
from .records import is_current, read_record, write_record
from .task import TaskSpec, failed_record, reused_row

log = logging.getLogger("rigidseg.batch")

PathLike = Union[str, Path]
#: Seconds between two writes of the index while tasks finish (and once at the end): the
#: records are what a rerun trusts, the index only has to follow them closely.
INDEX_INTERVAL = 5.0


def batch(inputs: Union[PathLike, Sequence[PathLike]], out: PathLike, params: Union[None, Params, dict, PathLike] = None,
          *, client=None, scheduler: Optional[str] = None, dask_config: Optional[PathLike] = None,
          workers: Optional[int] = None, threads_per_task: int = 1, task_timeout: Optional[float] = None,
          verify: bool = False, export_meshes: bool = False, progress: ProgressLike = None, **overrides):
    """Segment every sequence of a folder or manifest into ``out/NAME/``.

    Each sequence is one task that writes ``out/NAME/`` exactly as
    ``rigidseg segment INPUT --out out/NAME`` would (atomically). A rerun reuses each
    result whose input files (size and modification time, or content with ``verify``),
    truth and resolved parameters are unchanged, and redoes failed and partial ones. A
    sequence that cannot be segmented is a ``failed`` row with its one-line error; the
    batch goes on.

    Parameters
    ----------
    inputs : path or list of paths
        Folders of sequences (each sub-folder, and each ``.npz``/``.npy``/``.pc2``/
        ``.mdd``/``.gltf``/``.glb``/``.anime`` file, is one sequence;
        :mod:`rigidseg.batch.discover`), CSV/JSON manifests
        (:mod:`rigidseg.batch.manifest`), or single sequence files.
    out : path
        The batch's folder: results, ``index.csv`` (and ``index.parquet`` with pyarrow).
    params : Params, dict or summary.json path, optional
        The parameters of every sequence (default ``Params()``); a manifest's columns
        override them per sequence.
    client : distributed.Client, optional
        Run on this client's cluster.
    scheduler : str, optional
        Address of a running ``dask.distributed`` scheduler (``tcp://HOST:PORT``). Its
        workers must read the inputs and write ``out`` at the same paths.
    dask_config : path, optional
        A Dask YAML configuration; its ``scheduler-address`` names the cluster.
    workers : int, optional
        Without a cluster: worker processes of the local pool (default: one per core).
    threads_per_task : int
        OpenMP (and registration) threads of each task; 1 keeps N single-threaded
        workers from oversubscribing N cores.
    task_timeout : float, optional
        Seconds one sequence may run; a longer one is recorded as failed and its
        worker's process ended (a nanny starts a new one).
    verify : bool
        Reuse a result only if its input files' contents (SHA-256) are unchanged,
        whatever their modification times.
    export_meshes : bool
        Also write ``meshes/KEY.ply`` in each result (``--export-meshes``).
    progress : None, bool or callable(done, total)
        The progress bar over sequences (default: when stderr is a terminal).
    **overrides
        Any :class:`Params` field, for every sequence (e.g. ``mode="global"``).

    Returns
    -------
    pandas.DataFrame
        The index, one row per sequence in input order (columns:
        :data:`rigidseg.batch.index.COLUMNS`). ``attrs["engine"]`` describes where it ran.

    Raises
    ------
    InputError
        A bad input, manifest or parameter (before anything runs), or another batch
        running on ``out``.

    Examples
    --------
    >>> import rigidseg, tempfile
    >>> from rigidseg.batch.sample import write_sample_dataset
    >>> data = write_sample_dataset(tempfile.mkdtemp(), count=3, corrupt=False)
    >>> index = rigidseg.batch(data, tempfile.mkdtemp(), workers=1, progress=False)  # doctest: +SKIP
    >>> list(index["status"])  # doctest: +SKIP
    ['done', 'done', 'done']
    """
    _check_options(threads_per_task, task_timeout)
    specs, preset, layout = _prepare(inputs, out, params, overrides, threads_per_task, verify, export_meshes)
    layout.out.mkdir(parents=True, exist_ok=True)
    with BatchLock(layout.lock):
        return _run(specs, preset, layout, client=client, scheduler=scheduler,
                    dask_config=None if dask_config is None else str(dask_config), workers=workers,
                    timeout=task_timeout, verify=verify, progress=progress)


def _check_options(threads_per_task, task_timeout) -> None:
    """pandas is installed, ``threads_per_task`` an integer >= 1, ``task_timeout`` None or positive."""
    _need_pandas()
    if not isinstance(threads_per_task, int) or isinstance(threads_per_task, bool) or threads_per_task < 1:
        raise InputError(f"threads_per_task must be an integer >= 1, got {threads_per_task!r}")
    if task_timeout is not None and not task_timeout > 0:
        raise InputError(f"task_timeout must be a positive number of seconds, got {task_timeout!r}")


def _prepare(inputs, out: PathLike, params, overrides: dict, threads: int, verify: bool,
             export_meshes: bool) -> Tuple[List[TaskSpec], Dict[str, str], Layout]:
    """Everything decided before anything runs: the entries, their parameters, the output
    folder (which must not be a file) and the tasks; a bad input or parameter raises here."""
    entries = plan(inputs)
    base = _base_params(params)
    base = base.replace(**overrides) if overrides else base
    layout = Layout(Path(os.path.abspath(out)))
    if layout.out.exists() and not layout.out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    specs, preset = make_specs(entries, base, layout, threads, verify, export_meshes)
    return specs, preset, layout


def _need_pandas() -> None:
    """Refuse to start without pandas (the index is a DataFrame)."""
    try:
        import pandas  # noqa: F401
    except ImportError:
        raise InputError("rigidseg batch needs pandas: pip install 'rigidseg[batch]'") from None


def plan(inputs: Union[PathLike, Sequence[PathLike]]) -> List[Entry]:
    """The entries of every input (folders, manifests, sequence files), in order; the
    notes about left-out files go to the ``rigidseg.batch`` logger."""
    from ..io import EXTENSIONS
    from .discover import discover_folder
    from .manifest import read_manifest

    if isinstance(inputs, (str, Path)):
        inputs = [inputs]
    if not inputs:
        raise InputError("no input: give a folder of sequences or a CSV/JSON manifest")
    entries: List[Entry] = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            found, notes = discover_folder(path)
            for note in notes:
                log.warning(note)
            entries += found
        elif path.suffix.lower() in (".csv", ".json"):
            entries += read_manifest(path)
        elif path.is_file() and path.name.lower().endswith(EXTENSIONS):
            entries.append(Entry(input=os.path.abspath(path), base_name=path.stem, where=str(path)))
        elif not path.exists():
            raise InputError(f"{item}: no such file or folder")
        else:
            raise InputError(f"{item}: neither a folder of sequences, a .csv/.json manifest nor a sequence file")
    return entries


def _base_params(params) -> Params:
    if params is None:
        return Params().validate()
    if isinstance(params, Params):
        return params.validate()
    if isinstance(params, dict):
        return Params.from_dict(params)
    return Params.from_summary(params)


def make_specs(entries: List[Entry], base: Params, layout: Layout, threads: int, verify: bool,
               export_meshes: bool) -> Tuple[List[TaskSpec], Dict[str, str]]:
    """One task per entry (resolved parameters, name), and the errors known before running."""
    specs, preset, run_id = [], {}, uuid.uuid4().hex
    for entry, (name, collision_of) in zip(entries, assign_names(entries)):
        try:
            params = base.replace(**entry.overrides) if entry.overrides else base
        except InputError as exc:
            raise InputError(f"{entry.where}: {exc}") from None
        values = canonical(params)
        specs.append(TaskSpec(name=name, input=entry.input, out=str(layout.out), params=values,
                              params_hash=params_hash(values, export_meshes), truth=entry.truth,
                              truth_auto=entry.truth_auto, export_meshes=export_meshes, threads=threads,
                              verify=verify, collision_of=collision_of, run_id=run_id))
        if entry.error:
            preset[name] = entry.error
    return specs, preset


class _Index:
    """The rows of this run, written to disk as they change (at most every INDEX_INTERVAL s)."""

    def __init__(self, layout: Layout, names: List[str]):
        self.layout = layout
        self.rows: Dict[str, dict] = {n: {} for n in names}
        self.last = 0.0

    def set(self, row: dict) -> None:
        self.rows[row["name"]] = row

    def write(self, force: bool = False) -> None:
        if force or time.monotonic() - self.last >= INDEX_INTERVAL:
            write_index(self.layout, self.frame())
            self.last = time.monotonic()

    def frame(self):
        return to_frame(self.rows.values())


def _run(specs: List[TaskSpec], preset: Dict[str, str], layout: Layout, *, client, scheduler, dask_config,
         workers, timeout, verify, progress):
    from .engine import open_client, run_specs

    index = _Index(layout, [s.name for s in specs])
    bar = BatchProgress(len(specs), progress)
    todo = []
    for spec in specs:
        if spec.name in preset:
            record = failed_record(spec, preset[spec.name])
            write_record(layout, spec.name, record)
            index.set(record["row"])
            bar.add("failed")
            continue
        record = read_record(layout, spec.name)
        if not verify and is_current(record, spec, layout):
            index.set(reused_row(record, spec))
            bar.add("skipped")
            continue
        index.set(_task.base_row(spec, "pending"))
        todo.append(spec)
    index.write(force=True)
    # the largest first: the last tasks to finish are then small ones
    todo.sort(key=lambda s: -total_bytes(input_files(s.input, s.truth)))
    info = {"engine": None, "workers": 0, "threads": 0, "startup_seconds": 0.0, "run_seconds": 0.0}

    def on_row(row: dict) -> None:
        index.set(row)
        bar.add(row["status"])
        index.write()

    start = time.perf_counter()
    try:
        if todo:
            with open_client(client, scheduler=scheduler, dask_config=dask_config, workers=workers) as (c, info):
                log.info("%d sequence(s) on %s (%d workers, %d threads; started in %.1f s)", len(todo),
                         info["engine"], info["workers"], info["threads"], info["startup_seconds"])
                began = time.perf_counter()
                bar.restart_clock()
                # looked up now, so that a replaced run_sequence is the one submitted
                run_specs(c, todo, _task.run_sequence, on_row, layout, timeout=timeout)
                info = {**info, "run_seconds": round(time.perf_counter() - began, 3)}
    finally:
        index.write(force=True)
    frame = index.frame()
    frame.attrs["engine"] = {**info, "seconds": round(time.perf_counter() - start, 3)}
    return frame
