"""Where the tasks run: a local pool, or an existing ``dask.distributed`` cluster.

The local pool is a :class:`distributed.LocalCluster` of one single-threaded worker
process per core. On any cluster, the client resubmits once a task whose worker died
while running it (a task that had not started yet is resubmitted without counting), and
records a task that runs longer than its timeout as failed and ends its worker's process
(a nanny, as in the local pool, starts a new one).
"""
from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import queue
import time
import uuid
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Optional, Tuple

from ..errors import InputError
from .layout import Layout
from .records import read_record, read_running, running_names, write_record
from .task import TaskSpec, failed_record, one_line

#: Dask settings of the local pool, while it runs: the client, not the scheduler, retries a
#: task whose worker died; a worker being replaced on a loaded machine is waited for, not
#: abandoned; glibc keeps its adaptive allocation thresholds (Dask's worker environment
#: sets MALLOC_TRIM_THRESHOLD_, which turns them off: every large array is then a fresh
#: mmap, 20% more CPU time in page faults on the sample dataset); and the diagnostics
#: nobody looks at here (the statistical profiler, the event-loop tick and system
#: monitors, at 10-500 ms) are slowed, which takes an idle process from about 3.5% to
#: 0.5% of a core.
LOCAL_POOL_CONFIG = {
    "distributed.scheduler.allowed-failures": 0,
    "distributed.deploy.lost-worker-timeout": "600s",
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}
#: Resubmissions of a task killed with its worker before it started.
_MAX_UNSTARTED_RESUBMITS = 3
_POLL_SECONDS = 0.25


def local_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _distributed():
    try:
        import distributed
    except ImportError:
        raise InputError("rigidseg batch needs dask.distributed: pip install 'rigidseg[batch]'") from None
    return distributed


def _flatten(tree: dict, prefix: str = "") -> dict:
    """Nested config as dotted keys (``dask.config.set`` replaces a whole sub-tree given as a dict)."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict) and value:
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _read_dask_config(path: str) -> dict:
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise InputError(f"{path}: not a readable YAML file ({' '.join(str(exc).split())})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: a Dask configuration is a YAML mapping")
    return _flatten(data)


@contextlib.contextmanager
def open_client(client=None, scheduler: Optional[str] = None, dask_config: Optional[str] = None,
                workers: Optional[int] = None) -> Iterator[Tuple[object, dict]]:
    """A Dask client and a description of the engine (``engine``, ``workers``,
    ``threads``, ``startup_seconds``).

    Parameters
    ----------
    client : distributed.Client, optional
        Use this client (its cluster is left running).
    scheduler : str, optional
        Address of an existing scheduler, e.g. ``tcp://HOST:8786``.
    dask_config : str, optional
        A Dask YAML configuration applied while the batch runs; its ``scheduler-address``
        names the cluster unless ``scheduler`` does.
    workers : int, optional
        Local pool only: worker processes (default: one per core).
    """
    distributed = _distributed()
    import dask

    settings = _read_dask_config(dask_config) if dask_config else {}
    start = time.perf_counter()
    with dask.config.set(settings), contextlib.ExitStack() as stack:
        address = scheduler or dask.config.get("scheduler-address", None)
        if dask_config and not address:
            raise InputError(f"{dask_config}: sets no scheduler-address (the address of a running "
                             "dask.distributed scheduler, e.g. tcp://HOST:8786)")
        if client is not None:
            engine = "client"
        elif address:
            try:
                timeout = dask.config.get("distributed.comm.timeouts.connect")
                client = stack.enter_context(distributed.Client(address, timeout=timeout))
            except (OSError, TimeoutError) as exc:
                where = "--scheduler" if scheduler else dask_config
                raise InputError(f"{where}: cannot connect to the Dask scheduler at {address} "
                                 f"({' '.join(str(exc).split())})") from None
            engine = f"cluster {address}"
        else:
            n = workers or local_cores()
            if n < 1:
                raise InputError(f"workers must be >= 1, got {n}")
            stack.enter_context(dask.config.set(LOCAL_POOL_CONFIG))
            cluster = stack.enter_context(distributed.LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                silence_logs=logging.CRITICAL))
            client = stack.enter_context(distributed.Client(cluster))
            engine = "local pool"
        client.run(_warm_up)  # imports on every worker, counted in the start-up, not in the first tasks
        info = _workers(client)
        yield client, {"engine": engine, "workers": len(info),
                       "threads": sum(w.get("nthreads", 1) for w in info.values()),
                       "startup_seconds": round(time.perf_counter() - start, 3)}


def _warm_up() -> None:
    import rigidseg.batch.task  # noqa: F401
    import rigidseg.pipeline  # noqa: F401


def _workers(client) -> dict:
    """Every worker's information (recent versions list only 5 unless asked for all)."""
    try:
        return client.scheduler_info(n_workers=-1)["workers"]
    except TypeError:
        return client.scheduler_info()["workers"]


@dataclasses.dataclass
class _Live:
    spec: TaskSpec
    future: object
    attempts: int        # started attempts whose worker died so far
    unstarted: int       # resubmissions of attempts killed before they started
    started: Optional[float] = None
    worker: Optional[str] = None


def run_specs(client, specs: List[TaskSpec], task: Callable[[TaskSpec], dict], on_row: Callable[[dict], None],
              layout: Layout, timeout: Optional[float] = None) -> None:
    """Run ``task(spec)`` for every spec on ``client``; call ``on_row`` with each row as it
    arrives, in the calling thread.

    A task whose worker died while it ran is resubmitted once, then recorded as failed
    (the running marker its attempt wrote tells a started attempt from a queued one).
    With ``timeout``, a task running longer is recorded as failed and its worker's process
    ended (a worker without a nanny is not replaced).
    """
    from distributed import KilledWorker

    done: "queue.Queue" = queue.Queue()
    live: Dict[str, _Live] = {}

    def submit(spec: TaskSpec, attempts: int, unstarted: int, priority: int) -> None:
        key = f"rigidseg-batch-{spec.name}-{uuid.uuid4().hex[:8]}"
        spec = dataclasses.replace(spec, key=key)
        future = client.submit(task, spec, key=key, pure=False, priority=priority, retries=0)
        live[key] = _Live(spec, future, attempts, unstarted)
        future.add_done_callback(lambda f: done.put(f.key))

    def fail(item: _Live, error: str) -> None:
        record = failed_record(item.spec, error, worker=item.worker or "")
        write_record(layout, item.spec.name, record)
        on_row(record["row"])

    for i, spec in enumerate(specs):
        submit(spec, 0, 0, priority=len(specs) - i)
    while live:
        try:
            key = done.get(timeout=_POLL_SECONDS)
        except queue.Empty:
            key = None
        if key in live:
            item = live.pop(key)
            _finish(item, KilledWorker, on_row, fail, submit, layout)
        if timeout is not None:
            _observe_starts(live, layout)
            _enforce_timeout(client, live, timeout, fail)


def _finish(item: _Live, killed_worker, on_row, fail, submit, layout: Layout) -> None:
    import asyncio
    import concurrent.futures

    future = item.future
    try:
        if future.status == "finished":
            on_row(future.result())
            return
        exc = future.exception() if future.status == "error" else None
    except Exception as lost_reply:  # noqa: BLE001 - e.g. the worker holding the result died
        exc = lost_reply
    if exc is not None and not isinstance(exc, (killed_worker, asyncio.CancelledError,
                                                concurrent.futures.CancelledError)):
        fail(item, one_line(exc))
        return
    record = read_record(layout, item.spec.name)
    if record and record.get("run_id") == item.spec.run_id and record.get("row"):
        on_row(record["row"])  # computed in this run: only the reply was lost with the worker
        return
    marker = read_running(layout, item.spec.name)
    if item.started is None and marker is not None and marker.get("key") == item.spec.key:
        item.started, item.worker = time.monotonic(), marker.get("worker")
    if item.started is not None and item.attempts >= 1:
        fail(item, f"its worker died twice while computing it (last worker {item.worker or 'unknown'})")
    elif item.started is not None:
        submit(item.spec, item.attempts + 1, item.unstarted, priority=1 << 30)
    elif item.unstarted < _MAX_UNSTARTED_RESUBMITS:
        submit(item.spec, item.attempts, item.unstarted + 1, priority=1 << 30)
    else:
        fail(item, "the workers it was given to died before it could start")


def _observe_starts(live: Dict[str, _Live], layout: Layout) -> None:
    """Note when (on this client's clock) and where each live task started."""
    names = running_names(layout)
    for item in live.values():
        if item.started is None and item.spec.name in names:
            marker = read_running(layout, item.spec.name)
            if marker is not None and marker.get("key") == item.spec.key:
                item.started, item.worker = time.monotonic(), marker.get("worker")


def _enforce_timeout(client, live: Dict[str, _Live], timeout: float, fail) -> None:
    now = time.monotonic()
    for key in [k for k, item in live.items() if item.started is not None and now - item.started > timeout]:
        item = live.pop(key)
        fail(item, f"timed out after {timeout:g} s (--task-timeout) on worker {item.worker}")
        item.future.cancel()
        if item.worker:
            # a running thread cannot be stopped: its process is killed (a nanny starts a new one)
            with contextlib.suppress(Exception):
                client.run(_exit_process, workers=[item.worker], wait=False)


async def _exit_process() -> None:
    """Run on a worker's event loop (its task threads may be stuck): end its process now.
    A coroutine, as ``client.run(..., wait=False)`` requires."""
    os._exit(70)
