"""Matching error on re-meshed horse-gallop: rigidseg's patch registration vs do-nothing,
rigid ICP (the same code with one rigid level) and Coherent Point Drift (pycpd, on a
3000-point subsample, if installed). Error = distance from each registered vertex to its
true point on frame k+1, in mean edge lengths of the re-meshed frame k+1.

    python bench/bench_matching.py --data ../shared/data --pairs 0,10,20,30,40 --out bench_matching.json
"""
import argparse
import json
import os
import time

import numpy as np

from bench_common import machine_info, write_json
from rigidseg import _core, remesh
from rigidseg.matching import MatchOptions, match_pair
from rigidseg.skinning import read_obj


def cpd(src, tgt, n=3000, seed=0):
    from pycpd import DeformableRegistration

    rng = np.random.default_rng(seed)
    s = src[rng.choice(len(src), min(n, len(src)), replace=False)]
    t = tgt[rng.choice(len(tgt), min(n, len(tgt)), replace=False)]
    reg = DeformableRegistration(X=t, Y=s)
    moved, _ = reg.register()
    # carry the subsample's displacement to every vertex (nearest sample)
    idx, _ = _core.KdTree(s).nearest(src)
    return src + (moved - s)[idx]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=os.environ.get("RIGIDSEG_DATA", "../shared/data"))
    ap.add_argument("--pairs", default="0,10,20,30,40")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="bench_matching.json")
    ap.add_argument("--options", default="{}", help="JSON MatchOptions overrides for the rigidseg row")
    a = ap.parse_args()
    options = json.loads(a.options)
    files = sorted(os.listdir(os.path.join(a.data, "horse-gallop")))
    files = [os.path.join(a.data, "horse-gallop", f) for f in files if f.endswith(".obj")]
    methods = {"do-nothing": lambda A, B: A.vertices.copy(),
               "rigid-icp": lambda A, B: match_pair(A.vertices, A.faces, B.vertices, B.faces,
                                                    MatchOptions(patch_radii=(0.0,), iterations_per_level=20, threads=1)).registered,
               "rigidseg": lambda A, B: match_pair(A.vertices, A.faces, B.vertices, B.faces, MatchOptions(**{"threads": 1, **options})).registered}
    try:
        import pycpd  # noqa: F401
        methods["pycpd-3000"] = lambda A, B: cpd(A.vertices, B.vertices)
    except ImportError:
        pass
    errs = {m: [] for m in methods}
    secs = {m: [] for m in methods}
    for k in [int(x) for x in a.pairs.split(",")]:
        v0, f = read_obj(files[k])
        v1, _ = read_obj(files[k + 1])
        A = remesh.retriangulate(v0, f, int(1.1 * len(v0)), seed=k)
        B = remesh.retriangulate(v1, f, int(0.9 * len(v0)), seed=1000 + k)
        truth = remesh.true_positions(A, v1, f)
        e = remesh.mean_edge_length(B.vertices, B.faces)
        for name, fn in methods.items():
            ts = []
            for _ in range(a.repeats if name != "pycpd-3000" else 1):
                t0 = time.perf_counter()
                x = fn(A, B)
                ts.append(time.perf_counter() - t0)
            secs[name].append(float(np.median(ts)))
            errs[name].append(np.linalg.norm(x - truth, axis=1) / e)
    rows = {}
    for name in methods:
        d = np.concatenate(errs[name])
        rows[name] = {"median": float(np.median(d)), "p90": float(np.percentile(d, 90)),
                      "seconds_per_pair": float(np.median(secs[name]))}
    info = {"machine": machine_info(), "pairs": a.pairs, "repeats": a.repeats, "options": options,
            "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}
    write_json(a.out, {"info": info, "results": rows})
    print(json.dumps(info))
    print(f"{'method':<12} {'median':>8} {'p90':>8} {'s/pair':>8}   (mean edge lengths of frame k+1)")
    for name, r in rows.items():
        print(f"{name:<12} {r['median']:8.3f} {r['p90']:8.3f} {r['seconds_per_pair']:8.3f}")


if __name__ == "__main__":
    main()
