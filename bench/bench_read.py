"""Mesh file reading: the native OBJ/OFF/PLY reader against OpenMesh on the same files.

Every file of each folder is read by ``rigidseg._core.read_mesh`` (native) and by
``rigidseg._core.read_mesh_openmesh``, alternately, a few times over; the table gives the
median time per file and the throughput. Both readers see the same page-cached files.

    python bench/bench_read.py --data ../shared/data          # pdance and horse-gallop OBJ
    python bench/bench_read.py --data ../shared/data --repeats 5 --json bench/results/read.json
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import machine_info, write_json  # noqa: E402


def time_folder(files, reader, repeats):
    """Median over ``repeats`` of the seconds to read every file once."""
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        for f in files:
            reader(f)
        runs.append(time.perf_counter() - start)
    return statistics.median(runs)


def main() -> None:
    from rigidseg import _core

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("RIGIDSEG_DATA", "../shared/data"))
    ap.add_argument("--folders", default="pdance,horse-gallop")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()
    print(machine_info())
    rows = []
    print(f"{'folder':<14} {'files':>5} {'MB':>6} {'native ms/file':>14} {'OpenMesh ms/file':>16} {'speed-up':>8} "
          f"{'native MB/s':>11}")
    for name in args.folders.split(","):
        files = sorted(str(p) for p in (Path(args.data) / name).glob("*.obj"))
        if not files:
            raise SystemExit(f"{Path(args.data) / name}: no OBJ files")
        megabytes = sum(os.path.getsize(f) for f in files) / 2 ** 20
        for f in files:  # page cache warm for both
            _core.read_mesh(f)
        native_runs, om_runs = [], []
        for _ in range(args.repeats):  # alternated, so that machine load hits both alike
            native_runs.append(time_folder(files, _core.read_mesh, 1))
            om_runs.append(time_folder(files, _core.read_mesh_openmesh, 1))
        native, om = statistics.median(native_runs), statistics.median(om_runs)
        row = {"folder": name, "files": len(files), "megabytes": round(megabytes, 1),
               "native_ms_per_file": round(1000 * native / len(files), 2),
               "openmesh_ms_per_file": round(1000 * om / len(files), 2), "speedup": round(om / native, 2),
               "native_mb_per_s": round(megabytes / native, 1)}
        rows.append(row)
        print(f"{name:<14} {len(files):>5} {megabytes:>6.1f} {row['native_ms_per_file']:>14.2f} "
              f"{row['openmesh_ms_per_file']:>16.2f} {row['speedup']:>7.1f}x {row['native_mb_per_s']:>11.1f}")
    if args.json:
        write_json(args.json, {"machine": machine_info(), "rows": rows})


if __name__ == "__main__":
    main()
