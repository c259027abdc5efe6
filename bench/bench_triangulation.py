"""Triangulation: the same animation on other triangulations of the same surface.

Each skinned character (both weight variants) is segmented in global mode on its own
mesh and on ``--copies`` re-triangulations of it (``rigidseg.remesh.retriangulate`` at the
same vertex count, seeds 100, 101, ...; every new vertex is a point of the original
surface, so it moves exactly as the surface does, and the optimal segmentation is
carried through). The motion is exact: whatever changes between the rows is the
triangulation's doing. A user who exports the same animation twice should get the same
parts; this measures how far from that the method is.

Each parameter set of ``--configs`` (a JSON object of name -> Params overrides) runs on
every mesh in the same run, so they compare as ratios on the same machine. Prints FAE (%)
and cluster count per mesh, then per character and set: the original mesh's FAE and the
copies' mean and worst. JSON with the machine info in ``results/triangulation.json``.

    python bench/bench_triangulation.py
    python bench/bench_triangulation.py --only wolf --copies 2
    python bench/bench_triangulation.py --scales 0.6,1.6 --copies 2   # other resolutions
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_common import machine_info, write_json  # noqa: E402

#: default: rigidseg's defaults against the two options for irregular meshes
CONFIGS = {"default": {}, "recheck+merge": {"recheck_frames": 10, "sequence_merge_gain": 3.0}}
CHARACTERS = [("cylinder", "poses-1"), ("cheburashka", "poses-2"), ("wolf", "poses-1")]


def meshes(data: pathlib.Path, character: str, poses: str, rigid: bool, copies: int, scales=(1.0,)):
    """[(name, frames, faces, optimal labels)]: the original mesh, then its copies (for
    each vertex-count factor of ``scales``)."""
    from rigidseg import remesh
    from rigidseg.skinning import make_animation, read_character
    from rigidseg.truth import ground_truth

    anim = make_animation(read_character(data / "skinned" / character), poses, rigid=rigid)
    truth = np.asarray(ground_truth(anim.vertices, anim.transforms, anim.faces, anim.smooth_weights,
                                    anim.bones).global_labels)
    V = np.asarray(anim.vertices)
    out = [("original", V, anim.faces, truth)]
    for scale in scales:
        for c in range(copies):
            frame = remesh.retriangulate(V[0], anim.faces, int(round(scale * len(V[0]))), seed=100 + c,
                                         oversample=3)
            frames = np.stack([remesh.true_positions(frame, v) for v in V])
            name = f"copy {c}" if scale == 1.0 else f"x{scale:g} {c}"
            out.append((name, frames, frame.faces, remesh.carry_labels(frame, truth)))
    return out


def segment_one(job):
    """(FAE, clusters, seconds) of one mesh under one parameter set (global mode)."""
    frames, faces, truth, overrides = job
    import rigidseg
    from rigidseg.evaluation import frame_assignment_error

    t0 = time.perf_counter()
    seg = rigidseg.segment(frames, faces=faces, mode="global", **overrides)
    labels = np.asarray(seg.labels[0])
    return (float(frame_assignment_error(labels, truth)), int(len(np.unique(labels[labels >= 0]))),
            time.perf_counter() - t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("RIGIDSEG_DATA", str(HERE.parent.parent / "shared" / "data")))
    ap.add_argument("--copies", type=int, default=4, help="re-triangulations per character and scale")
    ap.add_argument("--scales", default="1", help="comma-separated vertex-count factors of the copies")
    ap.add_argument("--only", action="append", help="characters whose name contains this (repeatable)")
    ap.add_argument("--configs", default=json.dumps(CONFIGS), help="JSON object: name -> Params overrides")
    ap.add_argument("--workers", type=int, default=2, help="processes (one mesh each)")
    ap.add_argument("--json", default=str(HERE / "results" / "triangulation.json"))
    args = ap.parse_args(argv)
    data = pathlib.Path(args.data)
    if not data.is_dir():
        print(f"bench_triangulation: data folder {data} not found (set RIGIDSEG_DATA)", file=sys.stderr)
        return 2
    configs = json.loads(args.configs)
    scales = [float(x) for x in args.scales.split(",")]
    rows = []
    print(f"{'character':24s} {'weights':7s} {'mesh':9s} " + " ".join(f"{n:>18s}" for n in configs), flush=True)
    with ProcessPoolExecutor(args.workers) as pool:
        for character, poses in CHARACTERS:
            if args.only and not any(o in character for o in args.only):
                continue
            for rigid in (False, True):
                for name, frames, faces, truth in meshes(data, character, poses, rigid, args.copies, scales):
                    jobs = [(frames, faces, truth, over) for over in configs.values()]
                    results = list(pool.map(segment_one, jobs))
                    row = {"character": f"{character}/{poses}", "weights": "rigid" if rigid else "smooth",
                           "mesh": name, "vertices": int(frames.shape[1]),
                           "optimal_clusters": int(len(np.unique(truth))),
                           "results": {n: {"fae": r[0], "clusters": r[1], "seconds": r[2]}
                                       for n, r in zip(configs, results)}}
                    rows.append(row)
                    print(f"{row['character']:24s} {row['weights']:7s} {name:9s} "
                          + " ".join(f"{100 * r[0]:6.1f}% {r[1]:3d}/{row['optimal_clusters']:<3d}{r[2]:5.1f}s"
                                     for r in results), flush=True)
    print()
    print(summary_table(rows, list(configs)))
    out = {"machine": machine_info(), "configs": configs, "copies": args.copies, "scales": scales, "rows": rows}
    print(f"\nmachine: {out['machine']}\nwritten {write_json(args.json, out)}")
    return 0


def summary_table(rows, names) -> str:
    """Per character, weights and parameter set: the original mesh's FAE, the copies'
    mean and worst (%, the copies of every scale pooled)."""
    lines = ["| character | weights | set | original | copies mean | copies worst |", "|---|---|---|---|---|---|"]
    keys = []
    for r in rows:
        if (r["character"], r["weights"]) not in keys:
            keys.append((r["character"], r["weights"]))
    for character, weights in keys:
        group = [r for r in rows if r["character"] == character and r["weights"] == weights]
        for n in names:
            orig = [100 * r["results"][n]["fae"] for r in group if r["mesh"] == "original"]
            copies = [100 * r["results"][n]["fae"] for r in group if r["mesh"] != "original"]
            lines.append(f"| {character} | {weights} | {n} | {orig[0]:.1f} | "
                         f"{np.mean(copies) if copies else float('nan'):.1f} | "
                         f"{max(copies) if copies else float('nan'):.1f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
