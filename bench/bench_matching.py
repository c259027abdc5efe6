"""Matching error on re-meshed horse-gallop: rigidseg's patch registration vs do-nothing,
rigid ICP (the same code with one rigid level) and Coherent Point Drift (pycpd, on a
3000-point subsample, if installed). Error = distance from each registered vertex to its
true point on frame k+1, in mean edge lengths of the re-meshed frame k+1; "lost" is the
share of vertices more than 3 edge lengths off (a part registered onto another one).

Rows ``rigidseg`` (each pair on its own, ``prediction="none"``) and ``rigidseg-predicted``
(the same pair with the velocity prediction of a sequence: the start predicted from the
registration of pair k-1, whose time is not counted, as in a sequence it is already paid).
Column ``equiv`` (rigidseg rows): the largest change of a registered vertex when the pair
is rotated, scaled by 1000 and moved first, in model sizes (bounding-box diagonals):
rounding level for a registration that is a continuous, similarity-equivariant function of
its input (untimed; ``--no-equivariance`` skips it).

    python bench/bench_matching.py --data ../shared/data --pairs 0,10,20,30,40 --out bench_matching.json
    python bench/bench_matching.py --data ../shared/data --pairs 1:47 --repeats 1   # every pair
"""
import argparse
import json
import os
import time
from types import SimpleNamespace

import numpy as np
from scipy.spatial.transform import Rotation

from bench_common import machine_info, write_json
from rigidseg import _core
from rigidseg.datasets import remesh
from rigidseg.unconstrained.matching import MatchOptions, match_pair, predicted_positions
from rigidseg.datasets.skinning import read_obj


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
    ap.add_argument("--pairs", default="0,10,20,30,40", help="comma-separated pairs, or START:STOP")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="bench_matching.json")
    ap.add_argument("--options", default="{}", help="JSON MatchOptions overrides for the rigidseg row")
    ap.add_argument("--no-equivariance", action="store_true", help="skip the equiv column")
    ap.add_argument("--vertices", type=int, default=0,
                    help="re-mesh every frame around this many vertices (frame k at 1.1x, k+1 at 0.9x); "
                         "0: the original count (~8.5k)")
    a = ap.parse_args()
    options = json.loads(a.options)
    files = sorted(os.listdir(os.path.join(a.data, "horse-gallop")))
    files = [os.path.join(a.data, "horse-gallop", f) for f in files if f.endswith(".obj")]
    methods = {"do-nothing": lambda A, B, pred: A.vertices.copy(),
               "rigid-icp": lambda A, B, pred: match_pair(A.vertices, A.faces, B.vertices, B.faces,
                                                    MatchOptions(patch_radii=(0.0,), iterations_per_level=20, threads=1)).registered,
               "rigidseg": lambda A, B, pred: match_pair(A.vertices, A.faces, B.vertices, B.faces,
                                                   MatchOptions(**{"threads": 1, "prediction": "none", **options})).registered,
               "rigidseg-predicted": lambda A, B, pred: match_pair(A.vertices, A.faces, B.vertices, B.faces,
                                                             MatchOptions(**{"threads": 1, **options}),
                                                             predicted=pred).registered}
    try:
        import pycpd  # noqa: F401
        methods["pycpd-3000"] = lambda A, B, pred: cpd(A.vertices, B.vertices)
    except ImportError:
        pass
    errs = {m: [] for m in methods}
    secs = {m: [] for m in methods}
    equiv = {m: [] for m in methods if m.startswith("rigidseg")}
    tilt = Rotation.from_euler("xyz", [0.3, -1.1, 2.0]).as_matrix()

    def similar(x):  # rotated, in millimetres, away from the origin
        return np.ascontiguousarray(x @ tilt.T * 1000.0 + [3e3, -1e3, 2e3])

    def similar_back(y):
        return (y - [3e3, -1e3, 2e3]) / 1000.0 @ tilt
    if ":" in a.pairs:
        start, stop = (int(x) for x in a.pairs.split(":"))
        pairs = list(range(start, min(stop, len(files) - 1)))
    else:
        pairs = [int(x) for x in a.pairs.split(",")]
    for k in pairs:
        v0, f = read_obj(files[k])
        v1, _ = read_obj(files[k + 1])
        n = a.vertices or len(v0)
        A = remesh.retriangulate(v0, f, int(1.1 * n), seed=k)
        B = remesh.retriangulate(v1, f, int(0.9 * n), seed=1000 + k)
        predicted = None
        if k > 0:  # the previous pair of a sequence, registered on its own, predicts this one
            vp, _ = read_obj(files[k - 1])
            P = remesh.retriangulate(vp, f, n, seed=2000 + k)
            predicted = predicted_positions(A.vertices, match_pair(P.vertices, P.faces, A.vertices, A.faces,
                                                                     MatchOptions(threads=1, prediction="none")))
        truth = remesh.true_positions(A, v1, f)
        e = remesh.mean_edge_length(B.vertices, B.faces)
        for name, fn in methods.items():
            ts = []
            for _ in range(a.repeats if name != "pycpd-3000" else 1):
                t0 = time.perf_counter()
                x = fn(A, B, predicted)
                ts.append(time.perf_counter() - t0)
            secs[name].append(float(np.median(ts)))
            errs[name].append(np.linalg.norm(x - truth, axis=1) / e)
            if name in equiv and not a.no_equivariance:
                moved = fn(SimpleNamespace(vertices=similar(A.vertices), faces=A.faces),
                           SimpleNamespace(vertices=similar(B.vertices), faces=B.faces),
                           None if predicted is None else similar(predicted))
                size = float(np.linalg.norm(np.ptp(A.vertices, axis=0)))
                equiv[name].append(float(np.abs(similar_back(moved) - x).max()) / size)
    rows = {}
    for name in methods:
        d = np.concatenate(errs[name])
        rows[name] = {"median": float(np.median(d)), "p90": float(np.percentile(d, 90)),
                      "lost": float(np.mean(d > 3.0)),
                      "worst_pair_lost": float(max(np.mean(x > 3.0) for x in errs[name])),
                      "seconds_per_pair": float(np.median(secs[name])),
                      "equivariance": max(equiv[name]) if equiv.get(name) else None}
    info = {"machine": machine_info(), "pairs": a.pairs, "repeats": a.repeats, "options": options,
            "vertices": a.vertices or "original",
            "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}
    write_json(a.out, {"info": info, "results": rows})
    print(json.dumps(info))
    print(f"{'method':<19} {'median':>8} {'p90':>8} {'lost %':>7} {'worst %':>8} {'s/pair':>8} {'equiv':>8}"
          "   (mean edge lengths of frame k+1; lost: > 3 of them, worst: the worst pair's; equiv: model sizes)")
    for name, r in rows.items():
        eq = f"{r['equivariance']:8.1e}" if r["equivariance"] is not None else f"{'':8}"
        print(f"{name:<19} {r['median']:8.3f} {r['p90']:8.3f} {100 * r['lost']:7.2f} "
              f"{100 * r['worst_pair_lost']:8.2f} {r['seconds_per_pair']:8.3f} {eq}")


if __name__ == "__main__":
    main()
