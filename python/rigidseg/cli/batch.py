"""``rigidseg batch``: segment a whole dataset, resumably, on a local pool or a Dask cluster."""
from __future__ import annotations

import argparse
import logging
import sys

EXAMPLES = """examples:
  rigidseg batch DeformingThings4D/animals --out animals-result/
  rigidseg batch takes.csv --out takes-result/ --mode global --task-timeout 600
  rigidseg batch captures/ --out result/ --scheduler tcp://head-node:8786
  rigidseg batch captures/ --out result/ --dask-config cluster.yaml --threads-per-task 2
  rigidseg batch --report result/              # table, and result/report.html

INPUTS: a folder whose sub-folders and .npz/.npy/.pc2/.mdd/.gltf/.glb/.anime files are
one sequence each (STEM.truth.npz beside a file, or truth.npz in a sub-folder, is its
truth), or a CSV/JSON manifest (columns input, name, truth, then any parameter).
Each sequence is written to OUT/NAME/ as 'rigidseg segment' would write it; OUT/index.csv
(and index.parquet with pyarrow) lists them. Rerun the same command to resume: results
whose inputs and parameters are unchanged are kept, failed and unfinished ones redone.
The exit status is the number of failed sequences (at most 125); 2 with a one-line
message for a usage error.
"""


def add_parser(sub) -> None:
    from .segment import add_parameter_options

    p = sub.add_parser("batch", help="segment every sequence of a dataset (resumable, on Dask)",
                       description="Segment every sequence of a folder or manifest, one task each, on a "
                                   "local pool or an existing dask.distributed cluster.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("inputs", nargs="*", metavar="INPUTS", help="folder of sequences or CSV/JSON manifest")
    p.add_argument("--out", help="the batch's folder (results, index.csv)")
    p.add_argument("--report", metavar="DIR", help="print the index of the batch folder DIR and write DIR/report.html")
    p.add_argument("--no-views", dest="views", action="store_false",
                   help="--report: do not write the missing viewers (NAME/view.html) the report links to")
    engine = p.add_argument_group("engine")
    engine.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this dask.distributed scheduler")
    engine.add_argument("--dask-config", metavar="FILE.yaml",
                        help="Dask configuration to apply; its scheduler-address names the cluster")
    engine.add_argument("--workers", type=int, help="local pool: worker processes (default: one per core)")
    engine.add_argument("--threads-per-task", type=int, default=1,
                        help="OpenMP threads of each sequence (default 1: N workers use N cores)")
    engine.add_argument("--task-timeout", type=float, metavar="SECONDS",
                        help="record a sequence running longer as failed (its worker process is replaced)")
    engine.add_argument("--verify", action="store_true",
                        help="reuse a result only if its inputs' contents (SHA-256) are unchanged")
    add_parameter_options(p, p.add_argument_group("parameters (every sequence; a manifest's columns override them; "
                                                  "every parameter: rigidseg segment --help-all)"))
    p.add_argument("--export-meshes", action="store_true", help="also write meshes/<frame>.ply in each result")
    p.add_argument("--progress", action="store_true", default=None, help="show the progress bar even when not a terminal")
    p.add_argument("--quiet", action="store_true", help="print only errors")
    p.set_defaults(run=run)


def run(args) -> int:
    from ..errors import InputError

    if args.report:
        if args.inputs or args.out:
            raise InputError("--report DIR takes no INPUTS and no --out")
        return _report(args)
    if not args.inputs:
        raise InputError("give INPUTS (a folder of sequences or a manifest) and --out DIR, or --report DIR")
    if not args.out:
        raise InputError("--out DIR is required: the folder the results and index.csv go to")
    if args.scheduler and args.dask_config:
        raise InputError("give either --scheduler or --dask-config, not both")
    if args.workers is not None and (args.scheduler or args.dask_config):
        raise InputError("--workers sizes the local pool; an existing cluster has its own workers")
    return _batch(args)


def _batch(args) -> int:
    from ..batch import batch
    from .segment import params_from_args

    logger = logging.getLogger("rigidseg.batch")
    handler, level = _StderrHandler(), logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.WARNING if args.quiet else logging.INFO)
    try:
        index = batch(args.inputs, args.out, params=params_from_args(args), scheduler=args.scheduler,
                      dask_config=args.dask_config, workers=args.workers, threads_per_task=args.threads_per_task,
                      task_timeout=args.task_timeout, verify=args.verify, export_meshes=args.export_meshes,
                      progress=False if args.quiet else args.progress)
    except KeyboardInterrupt:
        print(f"rigidseg: interrupted; finished sequences are kept in {args.out} (rerun the same command "
              "to go on)", file=sys.stderr)
        return 130
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
    counts = index["status"].value_counts()
    failed = index[index["status"] == "failed"]
    for name, error in zip(failed["name"], failed["error"]):
        print(f"failed: {name}: {error}", file=sys.stderr)
    if not args.quiet:
        print(f"{len(index)} sequences: {counts.get('done', 0)} done, {counts.get('skipped', 0)} skipped (unchanged), "
              f"{counts.get('failed', 0)} failed -> {args.out}/index.csv")
    return min(len(failed), 125)


class _StderrHandler(logging.Handler):
    """The batch's notes as ``rigidseg batch: ...`` lines on the current stderr."""

    def emit(self, record) -> None:
        print(f"rigidseg batch: {record.getMessage()}", file=sys.stderr)


def _report(args) -> int:
    from ..batch.report import write_report

    table, path = write_report(args.report, views=args.views, progress=None if not args.quiet else False)
    print(table)
    if not args.quiet:
        print(f"-> {path}")
    return 0
