"""Segmentation quality on every shared dataset, rigidseg against baselines.

Datasets: horse-gallop and pdance (dynamic meshes, no ground truth: ERMS only) and the smooth
animations made from each skinned character (``rigidseg.datasets.skinning``), with the
character's smooth weights and with rigid weights. rigidseg runs in both modes with one
parameter set (the defaults unless ``--params``); the baselines run with rigidseg's
global cluster count K:

* Dem Bones in rigid mode (PyPI ``py-dem-bones``,
  ``solve_skinning(V[0], V, K, faces=F, max_influences=1, iterations=30)``; labels =
  each vertex's bone), scored from its labels like every other row;
* k-means on vertex trajectories (the ``(frames x 3)`` position vectors, seeded k-means++,
  best of 4 restarts).

Time-varying rows of animations with ground truth come with a ``merge-ceiling`` row: the
global clusters merged per frame by the truth (``merge_ceiling``), the best the per-window
merges of ``time_varying_method = "global-merge"`` can reach with those clusters.

Columns: FAE worst and mean (%), the motion oracle's FAE worst/mean (%), VAE mean (%),
ARI (mean over frames), clusters against optimal, ERMS (global mode), seconds.

    python bench/bench_quality.py                       # every dataset, table + JSON
    python bench/bench_quality.py --only cylinder --no-baselines
    python bench/bench_quality.py --params '{"min_cluster_size": 0.01}'
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_common import events_per_frame, machine_info, write_json  # noqa: E402

# (character, pose folder): the default pose set of each character
SKINNED = [("cylinder", "poses-1"), ("cheburashka", "poses-2"), ("wolf", "poses-1")]

# rigidseg.dynamic.boundary options of the 'rigidseg+refine' rows
DEFAULT_REFINE = {"method": "graphcut", "smoothness": 0.05, "iterations": 30, "band": 2, "swaps": 10}


def read_horse(folder: pathlib.Path):
    from rigidseg.io import load_sequence

    seq = load_sequence(str(folder))
    frames = [seq.read(i) for i in range(len(seq))]
    return np.stack([v for v, _ in frames]), frames[0][1]


def kmeans_trajectories(vertices: np.ndarray, k: int, seed: int = 0, restarts: int = 4) -> np.ndarray:
    """k-means (k-means++ init, seeded) on the per-vertex trajectory vectors."""
    from scipy.cluster.vq import kmeans2

    feats = np.transpose(vertices, (1, 0, 2)).reshape(vertices.shape[1], -1)
    feats = feats - feats.mean(axis=0)
    best, best_cost = None, np.inf
    for r in range(restarts):
        centres, labels = kmeans2(feats, k, minit="++", seed=seed + r, iter=50)
        cost = ((feats - centres[labels]) ** 2).sum()
        if cost < best_cost:
            best, best_cost = labels, cost
    return best.astype(np.int64)


def dem_bones_labels(vertices: np.ndarray, faces: np.ndarray, k: int) -> np.ndarray:
    import py_dem_bones

    res = py_dem_bones.solve_skinning(vertices[0], vertices, int(k), faces=faces,
                                      max_influences=1, iterations=30)
    return np.argmax(np.asarray(res.weights), axis=0).astype(np.int64)


def _row(dataset, variant, mode, method, k, seconds, measures):
    return {"dataset": dataset, "variant": variant, "mode": mode, "method": method,
            "K": None if k is None else int(k), "seconds": round(float(seconds), 3), **measures}


def _erms_only(vertices, labels):
    from rigidseg.evaluation import rigid_reconstruction_error

    return {"fae_worst": None, "fae_mean": None, "oracle_fae_worst": None, "oracle_fae_mean": None,
            "vae_mean": None, "ari_mean": None, "clusters": float(np.unique(labels).size),
            "optimal_clusters": None, "count_difference": None,
            "erms": rigid_reconstruction_error(vertices, labels)}


def run_rigidseg(vertices, faces, mode, params):
    import rigidseg

    t0 = time.perf_counter()
    seg = rigidseg.segment(vertices, faces=faces, params=params.replace(mode=mode))
    seconds = time.perf_counter() - t0
    labels = np.stack(seg.labels).astype(np.int64)
    return labels, seconds, events_per_frame(seg)


def posthoc_refine(vertices, faces, labels, mode, window, options):
    """rigidseg.dynamic.boundary applied after the pipeline (global: whole sequence; time-varying:
    each frame over its window k .. k+window-1)."""
    from rigidseg.dynamic.boundary import refine_labels
    from rigidseg.dynamic.boundary import mesh_edges

    edges = mesh_edges(faces)
    if mode == "global":
        return refine_labels(vertices, faces, labels[0], edges=edges, **options)[None]
    out = np.empty_like(labels)
    n_frames = vertices.shape[0]
    tv_options = dict(options, swaps=0, iterations=min(int(options.get("iterations", 30)), 5))
    for k in range(n_frames):
        frames = np.arange(k, min(k + window, n_frames)) if k < n_frames - 1 else np.array([k - 1, k])
        ref = 0 if k < n_frames - 1 else 1
        out[k] = refine_labels(vertices[frames], faces, labels[k], edges=edges, reference=ref,
                               **tv_options)
    return out


def _measure(vertices, labels, mode, gt):
    from rigidseg.evaluation import score

    if gt is None:
        if mode == "global":
            return _erms_only(vertices, labels[0])
        return {"clusters": float(np.mean([np.unique(l).size for l in labels]))}
    return score(labels, mode, gt.global_labels, gt.tv_labels,
                 vertices=vertices if mode == "global" else None,
                 oracle_global=gt.oracle_global, oracle_tv=gt.oracle_tv)


def merge_ceiling(global_labels: np.ndarray, tv_truth) -> np.ndarray:
    """The best time-varying labels any per-window merging of the global clusters can give
    (time-varying mode's ``global-merge`` only merges them): in each frame every global
    cluster joins the optimal cluster holding most of its vertices. Its FAE against the
    optimal segmentation separates the merge decisions' error from the global clusters'."""
    from rigidseg.dynamic.clustering import dense_labels

    out = np.empty((len(tv_truth), global_labels.size), dtype=np.int64)
    ids, dense = dense_labels(global_labels)
    on = dense >= 0  # vertices on no face keep -1
    for k, truth in enumerate(tv_truth):
        truth = np.asarray(truth, dtype=np.int64)
        votes = np.zeros((ids.size, int(truth.max()) + 1), dtype=np.int64)
        np.add.at(votes, (dense[on], truth[on]), 1)
        out[k] = np.where(on, np.argmax(votes, axis=1)[np.maximum(dense, 0)], -1)
    return out


def bench_dataset(name, variant, vertices, faces, gt, params, baselines, log, refine=None):
    """All rows of one dataset (gt None: no ground truth)."""
    from rigidseg.evaluation import score

    rows = []
    k_global = None
    peer_ks = []  # the baselines run at every K a global rigidseg row has: ratios at equal K
    for mode in ("global", "time-varying"):
        labels, seconds, events = run_rigidseg(vertices, faces, mode, params)
        if mode == "global":
            k_global = int(np.unique(labels[0]).size)
            global_labels = labels[0]
            peer_ks.append(k_global)
        measures = _measure(vertices, labels, mode, gt)
        if mode == "time-varying":
            measures["events_per_frame"] = events
        rows.append(_row(name, variant, mode, "rigidseg", k_global if mode == "global" else None,
                         seconds, measures))
        log(rows[-1])
        if mode == "time-varying" and gt is not None and params.time_varying_method == "global-merge":
            rows.append(_row(name, variant, mode, "merge-ceiling", None, 0.0,
                             _measure(vertices, merge_ceiling(global_labels, gt.tv_labels), mode, gt)))
            log(rows[-1])
        if refine is not None:
            t0 = time.perf_counter()
            refined = posthoc_refine(vertices, faces, labels, mode, params.window, refine)
            extra = time.perf_counter() - t0
            k = int(np.unique(refined[0]).size) if mode == "global" else None
            rows.append(_row(name, variant, mode, "rigidseg+refine", k, seconds + extra,
                             _measure(vertices, refined, mode, gt)))
            log(rows[-1])
            if mode == "global" and k not in peer_ks:
                peer_ks.append(k)
    if baselines:
        for k_peer in peer_ks:
            for method, fn in (("dem-bones-rigid", dem_bones_labels), ("kmeans-traj", None)):
                t0 = time.perf_counter()
                try:
                    if fn is None:
                        labels = kmeans_trajectories(vertices, k_peer)
                    else:
                        labels = fn(vertices, faces, k_peer)
                except ImportError as exc:
                    print(f"  {method}: skipped ({exc})", file=sys.stderr)
                    continue
                seconds = time.perf_counter() - t0
                if gt is None:
                    meas = _erms_only(vertices, labels)
                else:
                    meas = score(labels, "global", gt.global_labels, gt.tv_labels, vertices=vertices,
                                 oracle_global=gt.oracle_global)
                rows.append(_row(name, variant, "global", method, k_peer, seconds, meas))
                log(rows[-1])
    return rows


def _fmt_pct(x):
    return "-" if x is None else f"{100 * x:.1f}"


def format_rows(rows) -> str:
    cols = [("dataset", 22), ("mode", 12), ("method", 15), ("K", 3), ("FAE w", 6), ("FAE m", 6),
            ("oracle w/m", 11), ("VAE", 5), ("ARI", 5), ("clus/opt", 9), ("ERMS", 6), ("ev/fr", 5), ("s", 6)]
    head = " ".join(f"{c:>{w}}" if i > 2 else f"{c:<{w}}" for i, (c, w) in enumerate(cols))
    lines = [head, "-" * len(head)]
    for r in rows:
        ds = r["dataset"] + ("" if r["variant"] == "-" else f" ({r['variant']})")
        oracle = "-" if r.get("oracle_fae_worst") is None else \
            f"{_fmt_pct(r['oracle_fae_worst'])}/{_fmt_pct(r['oracle_fae_mean'])}"
        clus = "-" if r.get("clusters") is None else f"{r['clusters']:.1f}"
        if r.get("optimal_clusters") is not None:
            clus += f"/{r['optimal_clusters']:.1f}"
        vals = [ds, r["mode"], r["method"], "-" if r["K"] is None else str(r["K"]),
                _fmt_pct(r.get("fae_worst")), _fmt_pct(r.get("fae_mean")), oracle,
                _fmt_pct(r.get("vae_mean")),
                "-" if r.get("ari_mean") is None else f"{r['ari_mean']:.3f}", clus,
                "-" if r.get("erms") is None else f"{r['erms']:.2f}",
                "-" if r.get("events_per_frame") is None else f"{r['events_per_frame']:.2f}", f"{r['seconds']:.1f}"]
        lines.append(" ".join(f"{v:>{w}}" if i > 2 else f"{v:<{w}}"
                              for i, (v, (_, w)) in enumerate(zip(vals, cols))))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("RIGIDSEG_DATA", str(HERE.parent.parent / "shared" / "data")),
                    help="shared data folder (default $RIGIDSEG_DATA or ../shared/data)")
    ap.add_argument("--json", default=str(HERE / "results" / "quality.json"), help="JSON output")
    ap.add_argument("--only", action="append", help="run only datasets whose name contains this (repeatable)")
    ap.add_argument("--no-baselines", action="store_true", help="skip Dem Bones and k-means")
    ap.add_argument("--no-rigid", action="store_true", help="skip the rigid-weight variants")
    ap.add_argument("--all-poses", action="store_true",
                    help="also every other poses-K folder of the characters (held out: not the "
                         "default pose set of each character)")
    ap.add_argument("--params", default="{}", help="JSON object of Params overrides")
    ap.add_argument("--refine", default=json.dumps(DEFAULT_REFINE),
                    help="JSON options of rigidseg.dynamic.boundary.refine_labels for the "
                         "'rigidseg+refine' rows (applied after the pipeline); 'off' to skip them")
    args = ap.parse_args(argv)

    import rigidseg
    from rigidseg.datasets.skinning import make_animation, read_character
    from rigidseg.evaluation.truth import ground_truth

    data = pathlib.Path(args.data)
    if not data.is_dir():
        print(f"bench_quality: data folder {data} not found (set RIGIDSEG_DATA)", file=sys.stderr)
        return 2
    params = rigidseg.Params().replace(**json.loads(args.params))
    refine = None if args.refine == "off" else json.loads(args.refine)
    wanted = lambda name: not args.only or any(o in name for o in args.only)  # noqa: E731

    def log(row):
        print(format_rows([row]).splitlines()[-1], flush=True)

    print(format_rows([]).splitlines()[0], flush=True)
    rows = []
    for capture in ("horse-gallop", "pdance"):  # no ground truth: ERMS against Dem Bones at equal K
        if wanted(capture):
            v, f = read_horse(data / capture)
            rows += bench_dataset(capture, "-", v, f, None, params, not args.no_baselines, log, refine)
    skinned = list(SKINNED)
    if args.all_poses:
        for character in sorted({c for c, _ in SKINNED}):
            for folder in sorted((data / "skinned" / character).glob("poses-*")):
                if (character, folder.name) not in skinned:
                    skinned.append((character, folder.name))
    for character, poses in skinned:
        name = f"{character}/{poses}"
        if not wanted(name):
            continue
        ch = read_character(data / "skinned" / character)
        for rigid in ((False,) if args.no_rigid else (False, True)):
            anim = make_animation(ch, poses, rigid=rigid)
            gt = ground_truth(anim.vertices, anim.transforms, anim.faces, anim.smooth_weights, anim.bones)
            rows += bench_dataset(name, "rigid" if rigid else "smooth", anim.vertices, anim.faces, gt,
                                  params, not args.no_baselines, log, refine)
    print()
    print(format_rows(rows))
    for capture in ("horse-gallop", "pdance"):
        mine = [r for r in rows if r["dataset"] == capture and r["method"] == "rigidseg" and r["mode"] == "global"]
        peer = [r for r in rows if r["dataset"] == capture and r["method"] == "dem-bones-rigid"
                and mine and r["K"] == mine[0]["K"]]
        if mine and peer:
            print(f"{capture}: ERMS {mine[0]['erms']:.2f} at K {mine[0]['K']} = "
                  f"{mine[0]['erms'] / peer[0]['erms']:.2f}x Dem Bones rigid ({peer[0]['erms']:.2f})")
    out = {"machine": machine_info(), "params": params.to_dict(), "refine": refine, "rows": rows}
    print(f"\nmachine: {out['machine']}\nwritten {write_json(args.json, out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
