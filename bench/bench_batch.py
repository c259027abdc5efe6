"""``rigidseg batch`` on the 12-sequence sample dataset: 1 worker against 2, and the
batch's overhead over the same sequences segmented one after the other in one process.

Rows, each the median of ``--repeats`` runs into a fresh output folder:

* ``segment() x 12, one process``: ``rigidseg.segment`` on every sequence (the two
  corrupt ones fail at once), one OpenMP and BLAS thread, as a batch task has;
* ``batch, 1 worker`` and ``batch, 2 workers``: :func:`rigidseg.batch` on a
  ``LocalCluster`` of that many single-threaded worker processes, started beforehand
  (its start-up is its own row); the time includes everything the batch does (plan,
  results written, measures, index) but the workers' warm-up imports.

The overhead is ``batch 1 worker / segment() x 12 - 1`` (target: at most 10%), in wall
time and in CPU time (this process, which holds the client and the scheduler, plus the
workers; with psutil): on a shared machine the CPU time is the steadier of the two. The
speed-up is ``batch 1 worker / batch 2 workers``, measured in the same run, the repeats
of the three rows interleaved.

    python bench/bench_batch.py                       # 3 repeats
    python bench/bench_batch.py --scale 4 --json bench/results/batch-x4.json   # 4x the vertices
"""
from __future__ import annotations

import argparse
import contextlib
import logging
import os
import pathlib
import shutil
import statistics
import sys
import tempfile
import time

# the single-process baseline gets the threads a batch worker has (Dask's worker environment)
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_common import machine_info, write_json  # noqa: E402


def cpu_seconds(pids) -> float:
    """User + system CPU seconds used so far by these processes (0 without psutil)."""
    try:
        import psutil
    except ImportError:
        return 0.0
    return sum(sum(psutil.Process(p).cpu_times()[:2]) for p in pids)


def serial_run(dataset: pathlib.Path) -> tuple:
    """Every sequence through ``rigidseg.segment`` in this process, with one OpenMP
    thread: (wall seconds, CPU seconds)."""
    import rigidseg
    from rigidseg.batch.api import plan
    from rigidseg.batch.resources import capped_threads

    start, cpu = time.perf_counter(), cpu_seconds([os.getpid()])
    with capped_threads(1):
        for entry in plan(dataset):
            try:
                rigidseg.segment(entry.input)
            except rigidseg.InputError:
                pass  # the corrupt ones, as in the batch
    return time.perf_counter() - start, cpu_seconds([os.getpid()]) - cpu


def batch_run(dataset: pathlib.Path, client, scratch: pathlib.Path) -> tuple:
    """One batch into a fresh folder: (wall seconds without the warm-up, CPU seconds of
    this process and the workers, index)."""
    import rigidseg

    pids = [os.getpid(), *client.run(os.getpid).values()]
    out = pathlib.Path(tempfile.mkdtemp(dir=scratch)) / "out"
    start, cpu = time.perf_counter(), cpu_seconds(pids)
    index = rigidseg.batch(dataset, out, client=client, progress=False)
    total = time.perf_counter() - start
    return total - index.attrs["engine"]["startup_seconds"], cpu_seconds(pids) - cpu, index


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scale", type=float, default=1.0,
                    help="multiply the sample sequences' vertex counts (longer tasks, same fixed costs)")
    ap.add_argument("--json", default=str(HERE / "results" / "batch.json"))
    args, _ = ap.parse_known_args()  # run_all.py passes every script the same options

    import dask
    import distributed

    from rigidseg.batch.engine import LOCAL_POOL_CONFIG
    from rigidseg.batch.sample import write_sample_dataset

    scratch = pathlib.Path(tempfile.mkdtemp(prefix="bench-batch-"))
    dataset = write_sample_dataset(scratch / "data", scale=args.scale)
    clients, startup = {}, {}
    with dask.config.set(LOCAL_POOL_CONFIG), contextlib.ExitStack() as stack:
        for workers in (1, 2):
            start = time.perf_counter()
            cluster = stack.enter_context(distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                silence_logs=logging.CRITICAL))
            clients[workers] = stack.enter_context(distributed.Client(cluster))
            startup[workers] = time.perf_counter() - start
        # warm-up of every path (imports, first calls), then the repeats interleaved, so
        # that a change of the machine's load falls on every row alike
        serial_run(dataset)
        for workers in (1, 2):
            batch_run(dataset, clients[workers], scratch)
        serial, batched = [], {1: [], 2: []}
        for _ in range(args.repeats):
            serial.append(serial_run(dataset))
            for workers in (1, 2):
                batched[workers].append(batch_run(dataset, clients[workers], scratch))
    rows = [{"case": "segment() x 12, one process", "workers": 0, "seconds": statistics.median(r[0] for r in serial),
             "cpu_seconds": statistics.median(r[1] for r in serial), "runs": [r[0] for r in serial]}]
    for workers in (1, 2):
        runs = batched[workers]
        rows.append({"case": f"cluster start-up, {workers} worker(s)", "workers": workers,
                     "seconds": startup[workers]})
        rows.append({"case": f"batch, {workers} worker(s)", "workers": workers,
                     "seconds": statistics.median(r[0] for r in runs), "runs": [r[0] for r in runs],
                     "cpu_seconds": statistics.median(r[1] for r in runs),
                     "statuses": runs[-1][2]["status"].value_counts().to_dict()})
    by = {r["case"]: r for r in rows}
    serial_row, one, two = by["segment() x 12, one process"], by["batch, 1 worker(s)"], by["batch, 2 worker(s)"]
    summary = {"overhead_1_worker": one["seconds"] / serial_row["seconds"] - 1,
               "cpu_overhead_1_worker": one["cpu_seconds"] / serial_row["cpu_seconds"] - 1
               if serial_row["cpu_seconds"] else None,
               "speedup_2_workers": one["seconds"] / two["seconds"]}
    print(f"{'case':<32} {'seconds':>8} {'CPU s':>7}  notes")
    for r in rows:
        note = ", ".join(f"{v} {k}" for k, v in sorted(r.get("statuses", {}).items()))
        cpu = f"{r['cpu_seconds']:7.2f}" if "cpu_seconds" in r else " " * 7
        print(f"{r['case']:<32} {r['seconds']:8.2f} {cpu}  {note}")
    print(f"\noverhead of the batch on 1 worker: {100 * summary['overhead_1_worker']:+.1f}% wall time, "
          + (f"{100 * summary['cpu_overhead_1_worker']:+.1f}% CPU time " if summary["cpu_overhead_1_worker"] is not None else "")
          + "(target <= 10%)")
    print(f"speed-up on 2 workers: {summary['speedup_2_workers']:.2f}x")
    machine = machine_info()
    print(f"\nmachine: {machine}")
    path = write_json(args.json, {"machine": machine, "repeats": args.repeats, "scale": args.scale, "rows": rows,
                                  "summary": summary})
    print(f"written {path}")
    shutil.rmtree(scratch, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
