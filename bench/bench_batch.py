"""``rigidseg batch`` on the 12-sequence sample dataset: 1 worker against 2, and the
batch's overhead over the same sequences segmented one after the other in one process.

Rows, each the median of ``--repeats`` runs into a fresh output folder:

* ``segment() x 12, one process``: ``rigidseg.segment`` on every sequence (the two
  corrupt ones fail at once), one OpenMP thread, as a batch task has;
* ``batch, 1 worker`` and ``batch, 2 workers``: :func:`rigidseg.batch` on a
  ``LocalCluster`` of that many single-threaded worker processes, started beforehand
  (its start-up is its own row); the time includes everything the batch does (plan,
  results written, measures, index) but the workers' warm-up imports.

The overhead is ``batch 1 worker / segment() x 12 - 1`` (target: at most 10%); the
speed-up ``batch 1 worker / batch 2 workers``, measured in the same run.

    python bench/bench_batch.py                       # 3 repeats
    python bench/bench_batch.py --repeats 1 --json /tmp/batch.json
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


def serial_seconds(dataset: pathlib.Path) -> float:
    """Every sequence through ``rigidseg.segment`` in this process, with one OpenMP thread."""
    import rigidseg
    from rigidseg.batch.api import plan
    from rigidseg.batch.resources import capped_threads

    start = time.perf_counter()
    with capped_threads(1):
        for entry in plan(dataset):
            try:
                rigidseg.segment(entry.input)
            except rigidseg.InputError:
                pass  # the corrupt ones, as in the batch
    return time.perf_counter() - start


def batch_seconds(dataset: pathlib.Path, client, scratch: pathlib.Path) -> tuple:
    """One batch into a fresh folder: (seconds without the warm-up, warm-up seconds, index)."""
    import rigidseg

    out = pathlib.Path(tempfile.mkdtemp(dir=scratch)) / "out"
    start = time.perf_counter()
    index = rigidseg.batch(dataset, out, client=client, progress=False)
    total = time.perf_counter() - start
    warm_up = index.attrs["engine"]["startup_seconds"]
    return total - warm_up, warm_up, index


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=str(HERE / "results" / "batch.json"))
    args, _ = ap.parse_known_args()  # run_all.py passes every script the same options

    import dask
    import distributed

    from rigidseg.batch.engine import LOCAL_POOL_CONFIG
    from rigidseg.batch.sample import write_sample_dataset

    scratch = pathlib.Path(tempfile.mkdtemp(prefix="bench-batch-"))
    dataset = write_sample_dataset(scratch / "data")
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
        serial_seconds(dataset)
        for workers in (1, 2):
            batch_seconds(dataset, clients[workers], scratch)
        serial, batched = [], {1: [], 2: []}
        for _ in range(args.repeats):
            serial.append(serial_seconds(dataset))
            for workers in (1, 2):
                batched[workers].append(batch_seconds(dataset, clients[workers], scratch))
    rows = [{"case": "segment() x 12, one process", "workers": 0, "seconds": statistics.median(serial),
             "runs": serial}]
    for workers in (1, 2):
        runs = batched[workers]
        rows.append({"case": f"cluster start-up, {workers} worker(s)", "workers": workers,
                     "seconds": startup[workers]})
        rows.append({"case": f"batch, {workers} worker(s)", "workers": workers,
                     "seconds": statistics.median(r[0] for r in runs), "runs": [r[0] for r in runs],
                     "statuses": runs[-1][2]["status"].value_counts().to_dict()})
    by = {r["case"]: r["seconds"] for r in rows}
    one, two = by["batch, 1 worker(s)"], by["batch, 2 worker(s)"]
    summary = {"overhead_1_worker": one / by["segment() x 12, one process"] - 1, "speedup_2_workers": one / two}
    print(f"{'case':<32} {'seconds':>8}  notes")
    for r in rows:
        note = ""
        if r["case"].startswith("batch"):
            note = ", ".join(f"{v} {k}" for k, v in sorted(r["statuses"].items()))
        print(f"{r['case']:<32} {r['seconds']:8.2f}  {note}")
    print(f"\noverhead of the batch on 1 worker: {100 * summary['overhead_1_worker']:+.1f}% (target <= 10%)")
    print(f"speed-up on 2 workers: {summary['speedup_2_workers']:.2f}x")
    machine = machine_info()
    print(f"\nmachine: {machine}")
    path = write_json(args.json, {"machine": machine, "repeats": args.repeats, "rows": rows, "summary": summary})
    print(f"written {path}")
    shutil.rmtree(scratch, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
