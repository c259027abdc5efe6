"""Speed and memory of the segmentation, with Dem Bones as the peer.

Cases, each in both modes with the default parameters, median of ``--repeats`` runs:

* horse-gallop (48 x 8,431), pdance (201 x 7,061, a captured dance), pdance
  re-triangulated at 15,500 vertices (its motion carried by barycentric coordinates: a
  soft capture at that size) and the procedural figure at 15k vertices (200 frames,
  seed 0; rigid parts), in memory: seconds per stage and frames per second;
* Dem Bones in rigid mode (``py-dem-bones``: ``solve_skinning(V[0], V, K, faces=F,
  max_influences=1, iterations=30)`` with rigidseg's global K) on the same sequences, in
  the same run (in a process of its own), as the frames-per-second ratio;
* from files: pdance's OBJ folder and the 15k figure written as OBJ files (50 and 200
  frames), the whole ``rigidseg segment`` command against the time OpenMesh takes just
  to read the files (``_core.read_mesh_openmesh``), and peak memory (RSS), which must not
  grow with the number of frames.

    python bench/bench_speed.py --data ../shared/data --json bench/results/speed.json
    python bench/bench_speed.py --quick        # fewer frames and repeats
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import resource
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_common import machine_info, write_json  # noqa: E402
from bench_quality import dem_bones_labels, read_horse  # noqa: E402


def timed(fn, repeats):
    """Median seconds of ``repeats`` calls, and the last result."""
    seconds, result = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        seconds.append(time.perf_counter() - t0)
    return statistics.median(seconds), result


def write_obj_folder(folder: pathlib.Path, V: np.ndarray, F: np.ndarray) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    face_lines = "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F)
    for i, v in enumerate(V):
        with open(folder / f"frame_{i:04d}.obj", "w") as fh:
            fh.write("".join(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in v))
            fh.write(face_lines)


def peak_rss_mb() -> float:
    """This process's peak resident memory: VmHWM belongs to the address space made at
    exec, unlike getrusage's ru_maxrss, which Linux carries over from the (forked)
    parent and so reports the bench's own size."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def child_segment(folder: str, mode: str, out: str) -> None:
    """Run the CLI in this process and print seconds and peak RSS as JSON."""
    from rigidseg.cli import main

    t0 = time.perf_counter()
    code = main(["segment", folder, "--out", out, "--mode", mode, "--overwrite", "--quiet"])
    seconds = time.perf_counter() - t0
    rss_mb = peak_rss_mb()
    print(json.dumps({"code": code, "seconds": seconds, "peak_rss_mb": rss_mb}))


def dem_bones_seconds(V, F, K, repeats):
    """Median seconds of Dem Bones in its own process: two OpenMP runtimes in one process
    (rigidseg's libgomp and the wheel's) leave spinning threads that slow each other
    down (measured: 15x), which would not be a fair comparison."""
    with tempfile.TemporaryDirectory() as tmp:
        path = pathlib.Path(tmp) / "seq.npz"
        np.savez(path, V=V, F=F)
        runs = []
        for _ in range(repeats):
            r = subprocess.run([sys.executable, __file__, "--child-dem-bones", str(path), str(K)],
                               capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(r.stderr)
            runs.append(float(r.stdout.strip().splitlines()[-1]))
    return statistics.median(runs)


def run_child(folder, mode, out):
    r = subprocess.run([sys.executable, __file__, "--child", str(folder), mode, str(out)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(r.stderr)
    return json.loads(r.stdout.strip().splitlines()[-1])


def denser(V: np.ndarray, F: np.ndarray, num_vertices: int):
    """``V``'s surface re-triangulated at ``num_vertices`` vertices, each new vertex moved
    by the barycentric coordinates of its source point (a soft capture at 15k vertices:
    the 15k figure's parts are rigid, and rigid clusters skip most of the work)."""
    from rigidseg.datasets import remesh
    from rigidseg.datasets.remesh_truth import true_positions

    frame = remesh.retriangulate(V[0], F, num_vertices, seed=7, lloyd_steps=2, oversample=2)
    return np.stack([true_positions(frame, v, F) for v in V]), frame.faces


def bench_in_memory(name, V, F, repeats, rows, dem_bones=True):
    import rigidseg

    frames = V.shape[0]
    for mode in ("time-varying", "global"):
        secs, seg = timed(lambda: rigidseg.segment(V, faces=F, mode=mode), repeats)
        rows.append({"case": name, "input": "memory", "method": f"rigidseg {mode}",
                     "frames": frames, "vertices": V.shape[1], "K": max(seg.num_clusters),
                     "seconds": secs, "fps": frames / secs,
                     "stages": {k: round(v, 3) for k, v in seg.timings.items()}})
        print(_fmt(rows[-1]), flush=True)
    if dem_bones:
        K = rows[-1]["K"]  # rigidseg's global K
        secs = dem_bones_seconds(V, F, K, max(1, repeats // 2))
        rows.append({"case": name, "input": "memory", "method": "Dem Bones rigid", "frames": frames,
                     "vertices": V.shape[1], "K": K, "seconds": secs, "fps": frames / secs})
        print(_fmt(rows[-1]), flush=True)


def bench_folder(case, folder: pathlib.Path, repeats, rows, scratch: pathlib.Path):
    """The whole ``rigidseg segment`` command on a folder of OBJ files, against OpenMesh
    reading the same files."""
    from rigidseg import _core
    from rigidseg.io import load_sequence

    seq = load_sequence(str(folder))
    frames, vertices = len(seq), seq.read(0)[0].shape[0]
    read_secs, _ = timed(lambda: [_core.read_mesh_openmesh(str(p)) for p in seq.paths], repeats)
    label = f"folder ({frames} OBJ)"
    rows.append({"case": case, "input": label, "method": "OpenMesh read only",
                 "frames": frames, "vertices": vertices, "seconds": read_secs, "fps": frames / read_secs})
    print(_fmt(rows[-1]), flush=True)
    for mode in ("time-varying", "global"):
        runs = [run_child(folder, mode, scratch / "out") for _ in range(repeats)]
        secs = statistics.median(r["seconds"] for r in runs)
        rows.append({"case": case, "input": label, "method": f"rigidseg segment {mode}",
                     "frames": frames, "vertices": vertices, "seconds": secs, "fps": frames / secs,
                     "vs_read": secs / read_secs, "peak_rss_mb": max(r["peak_rss_mb"] for r in runs)})
        print(_fmt(rows[-1]), flush=True)


def _fmt(r):
    extra = ""
    if "vs_read" in r:
        extra += f"  {r['vs_read']:.2f}x read time"
    if "peak_rss_mb" in r:
        extra += f"  peak {r['peak_rss_mb']:.0f} MB"
    k = f"K={r['K']:<3}" if r.get("K") is not None else "     "
    return (f"{r['case']:<12} {r['input']:<18} {r['method']:<36} {r['frames']:>4}x{r['vertices']:<6} {k} "
            f"{r['seconds']:8.2f} s {r['fps']:8.1f} fps{extra}")


def ratios(rows):
    out = {}
    for case in {r["case"] for r in rows}:
        db = [r for r in rows if r["case"] == case and r["method"] == "Dem Bones rigid"]
        if not db:
            continue
        for r in rows:
            if r["case"] == case and r["method"].startswith("rigidseg") and r["input"] == "memory":
                out[f"{case}: {r['method']} / Dem Bones fps"] = round(r["fps"] / db[0]["fps"], 2)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("RIGIDSEG_DATA", str(HERE.parent.parent / "shared" / "data")))
    ap.add_argument("--json", default=str(HERE / "results" / "speed.json"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="60 frames, 1 repeat")
    ap.add_argument("--no-dem-bones", action="store_true")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    ap.add_argument("--child-dem-bones", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child_dem_bones:
        data = np.load(args.child_dem_bones[0])
        t0 = time.perf_counter()
        dem_bones_labels(data["V"], data["F"], int(args.child_dem_bones[1]))
        print(time.perf_counter() - t0)
        return 0
    if args.child:
        child_segment(*args.child)
        return 0
    from rigidseg.datasets.synthetic import articulated_figure

    repeats = 1 if args.quick else args.repeats
    frames = 60 if args.quick else 200
    rows = []
    print("machine:", json.dumps(machine_info()))
    data = pathlib.Path(args.data)
    for name in ("horse-gallop", "pdance"):
        if (data / name).is_dir():
            V, F = read_horse(data / name)
            if args.quick:
                V = V[:frames]
            bench_in_memory(name, V, F, repeats, rows, not args.no_dem_bones)
            if name == "pdance" and not args.quick:
                bench_in_memory("pdance-15k", *denser(V, F, 15500), repeats, rows, not args.no_dem_bones)
    fig = articulated_figure(num_vertices=15000, num_frames=frames, seed=0)
    bench_in_memory("figure-15k", fig.vertices, fig.faces, repeats, rows, not args.no_dem_bones)
    with tempfile.TemporaryDirectory(prefix="rigidseg-bench-") as scratch:
        scratch = pathlib.Path(scratch)
        if (data / "pdance").is_dir() and not args.quick:
            bench_folder("pdance", data / "pdance", repeats, rows, scratch)
        for n in (50, fig.vertices.shape[0]):
            folder = scratch / f"objs_{n}"
            write_obj_folder(folder, fig.vertices[:n], fig.faces)
            bench_folder("figure-15k", folder, repeats, rows, scratch)
    result = {"machine": machine_info(), "repeats": repeats, "rows": rows, "ratios": ratios(rows)}
    print("\nratios:")
    for k, v in result["ratios"].items():
        print(f"  {k}: {v}")
    print(f"\nwritten {write_json(args.json, result)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
