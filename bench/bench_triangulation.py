"""Triangulation and density: the same animation on other triangulations of its surface.

Each skinned character (smooth and rigid weights), horse-gallop and the captured pdance
(every second frame of those two) is segmented on its own mesh and on re-triangulated
copies, in both modes, with one parameter set. Every
vertex of a copy is a point of the original surface (``rigidseg.datasets.remesh``), so it moves
exactly as the surface does and the optimal segmentation is carried through: whatever
changes between the rows is the triangulation's doing. Copies (``--copies``):

* ``x0.5``, ``x1``, ``x2``: regular re-triangulations at about 0.5, 1 and 2 times the
  original vertex count (Lloyd-relaxed seeds);
* ``x1-irregular``: the same count with unrelaxed random seeds (irregular triangles, as
  real meshers produce) and a few tiny sliver islands of three vertices each.

``--seeds N`` makes N re-triangulations of each kind (``x2``, ``x2#1``, ...): one copy's
result often turns on a single split decided either way, and several show the spread.

On a copy, only the vertices whose source triangle carries one optimal label are scored
(the others move as a blend of two parts: no label is right for them); the count left out
is reported. Horse-gallop and pdance have no truth: global mode is scored by ERMS on each
mesh.

Per dataset, weights and mode the summary gives the original mesh's FAE and cluster
count, the copies' mean and worst FAE (each copy's mean over frames) and cluster counts
(time-varying: mean per frame), against the targets: copies' mean FAE within 2 points
of the original's, the worst within 4, cluster counts within max(1, 10%), ERMS (horse,
pdance) within 10%. For ERMS, the original mesh's own labels carried onto each copy are
scored too (mean / worst over the copies): ERMS counts vertices, so the same cut of the
surface scores differently on another sampling of it, and that column is the copies'
reference for the labels alone. JSON with machine info in ``results/triangulation.json``.

    python bench/bench_triangulation.py
    python bench/bench_triangulation.py --only wolf --modes global
    python bench/bench_triangulation.py --seeds 3
    python bench/bench_triangulation.py --configs '{"default": {}, "paper": {"preset": "paper"}}'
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

from bench_common import events_per_frame, machine_info, write_json  # noqa: E402

CONFIGS = {"default": {}}
CHARACTERS = [("cylinder", "poses-1"), ("cheburashka", "poses-2"), ("wolf", "poses-1")]
#: name -> (vertex-count factor, Lloyd steps, sliver islands)
COPIES = {"x0.5": (0.5, 2, 0), "x1": (1.0, 2, 0), "x1-irregular": (1.0, 0, 4), "x2": (2.0, 2, 0)}
HORSE_FRAMES = "0:48:2"
#: the sequences without truth (scored by ERMS) -> the frames read
CAPTURES = {"horse-gallop": HORSE_FRAMES, "pdance": "0:201:2"}


def add_slivers(frame, count: int, rng: np.random.Generator):
    """``frame`` with ``count`` tiny triangles of three new vertices each, apart from the
    mesh (islands), every vertex a point of the original surface near an existing one."""
    from rigidseg.datasets.remesh import RemeshedFrame

    if count == 0:
        return frame
    picks = rng.choice(len(frame.vertices), size=count, replace=False)
    face, bary, tris = [frame.face], [frame.bary], []
    n = len(frame.vertices)
    for i, v in enumerate(picks):
        b = frame.bary[v]
        corners = []
        for j in range(3):
            step = np.zeros(3)
            step[j] = 0.02
            c = np.clip(b + step - step.sum() / 3, 0, None)
            corners.append(c / c.sum())
        face.append(np.full(3, frame.face[v]))
        bary.append(np.array(corners))
        tris.append([n + 3 * i, n + 3 * i + 1, n + 3 * i + 2])
    out = RemeshedFrame(np.zeros((n + 3 * count, 3)), np.concatenate([frame.faces, np.array(tris)]),
                        np.concatenate(face), np.concatenate(bary))
    out._original_faces = frame._original_faces  # type: ignore[attr-defined]
    return out


def copies_of(V: np.ndarray, faces: np.ndarray, names, seeds: int = 1):
    """[(name, RemeshedFrame)] of the first frame of ``V``: ``seeds`` re-triangulations
    of each kind, the first named as the kind, the others ``kind#s``."""
    from rigidseg.datasets import remesh

    out = []
    for s in range(seeds):
        seed = 100 + 10 * s
        for c, name in enumerate(names):
            factor, lloyd, slivers = COPIES[name]
            frame = remesh.retriangulate(V[0], faces, int(round(factor * len(V[0]))), seed=seed + c,
                                         lloyd_steps=lloyd, oversample=3 if factor <= 1 else 2)
            out.append((name if s == 0 else f"{name}#{s}",
                        add_slivers(frame, slivers, np.random.default_rng(seed + c))))
    return out


def datasets(data: pathlib.Path, only, names, seeds: int = 1):
    """Yield (dataset, weights, mesh name, frames, faces, global truth, tv truth, scored mask,
    carry): ``carry`` maps labels of the original mesh onto a copy's vertices (None on the
    original)."""
    from rigidseg.datasets import remesh
    from rigidseg.io import load_sequence
    from rigidseg.datasets.skinning import make_animation, read_character
    from rigidseg.evaluation.truth import ground_truth

    for character, poses in CHARACTERS:
        if only and not any(o in character for o in only):
            continue
        for rigid in (False, True):
            anim = make_animation(read_character(data / "skinned" / character), poses, rigid=rigid)
            gt = ground_truth(anim.vertices, anim.transforms, anim.faces, anim.smooth_weights, anim.bones,
                              oracle=False)
            V, F = np.asarray(anim.vertices), anim.faces
            truth, tv = np.asarray(gt.global_labels), np.asarray(gt.tv_labels)
            label = f"{character}/{poses}"
            weights = "rigid" if rigid else "smooth"
            yield label, weights, "original", V, F, truth, tv, np.ones(V.shape[1], bool), None
            for name, fr in copies_of(V, F, names, seeds):
                frames = np.stack([remesh.true_positions(fr, v) for v in V])
                corners = F[fr.face]
                single = (truth[corners[:, 0]] == truth[corners[:, 1]]) & (truth[corners[:, 1]] == truth[corners[:, 2]])
                tv_copy = np.stack([remesh.carry_labels(fr, t) for t in tv])
                yield (label, weights, name, frames, fr.faces, remesh.carry_labels(fr, truth), tv_copy, single,
                       lambda lab, fr=fr: remesh.carry_labels(fr, lab))
    for capture, frames in CAPTURES.items():
        if only and not any(o in capture for o in only):
            continue
        seq = load_sequence(str(data / capture), frames=frames)
        V = np.stack([seq.read(i)[0] for i in range(len(seq))])
        F = seq.read(0)[1]
        yield capture, "-", "original", V, F, None, None, None, None
        for name, fr in copies_of(V, F, names, seeds):
            yield capture, "-", name, np.stack([remesh.true_positions(fr, v) for v in V]), fr.faces, \
                None, None, None, lambda lab, fr=fr: remesh.carry_labels(fr, lab)


def segment_one(job):
    """Scores of one mesh, mode and parameter set."""
    frames, faces, truth, tv, mask, mode, overrides = job
    import rigidseg
    from rigidseg.evaluation import correct_vertices, rigid_reconstruction_error

    t0 = time.perf_counter()
    seg = rigidseg.segment(frames, faces=faces, mode=mode, **overrides)
    seconds = time.perf_counter() - t0
    labels = np.stack([np.asarray(l) for l in seg.labels])
    out = {"clusters": float(np.mean(seg.num_clusters)), "seconds": seconds,
           "events_per_frame": events_per_frame(seg) if mode == "time-varying" else None}
    if truth is not None:
        ref = truth[None].repeat(len(labels), 0) if mode == "global" else tv
        errs = [1.0 - correct_vertices(labels[k], ref[k])[mask].mean() for k in range(len(labels))]
        out.update(fae=float(np.mean(errs)), fae_worst=float(np.max(errs)), scored=int(mask.sum()),
                   left_out=int((~mask).sum()))
    elif mode == "global":
        out["erms"] = float(rigid_reconstruction_error(frames, labels[0]))
        out["labels"] = labels[0]
    return out


def collect(meshes, modes, configs_for, workers: int, captures_time_varying: bool = False):
    """Segment every mesh of ``datasets(...)`` in each mode with each parameter set of
    ``configs_for(mode)`` (name -> overrides), printing a line per mesh and mode; the rows.
    The sequences without truth are segmented in time-varying mode too if
    ``captures_time_varying`` (scored by cluster count and events only)."""
    from rigidseg.evaluation import rigid_reconstruction_error

    rows = []
    original_labels: dict = {}  # (dataset, mode, set) -> the original mesh's labels, for ERMS rows
    print(f"{'dataset':22s} {'weights':7s} {'mesh':13s} {'mode':13s} results", flush=True)
    with ProcessPoolExecutor(workers) as pool:
        for label, weights, name, frames, faces, truth, tv, mask, carry in meshes:
            for mode in modes:
                configs = configs_for(mode)
                if (truth is None and mode != "global" and not captures_time_varying) or not configs:
                    continue
                jobs = [(frames, faces, truth, tv, mask, mode, over) for over in configs.values()]
                results = list(pool.map(segment_one, jobs))
                for set_name, r in zip(configs, results):
                    if "labels" not in r:
                        continue
                    labels = r.pop("labels")
                    if carry is None:
                        original_labels[label, mode, set_name] = labels
                    elif (label, mode, set_name) in original_labels:
                        # the same surface cut as on the original mesh: how much of the ERMS
                        # change is the copy's sampling of the surface rather than its labels
                        r["erms_carried"] = float(rigid_reconstruction_error(
                            frames, carry(original_labels[label, mode, set_name])))
                row = {"dataset": label, "weights": weights, "mesh": name, "mode": mode,
                       "vertices": int(frames.shape[1]), "results": dict(zip(configs, results))}
                if truth is not None:
                    row["optimal_clusters"] = int(len(np.unique(truth)))
                rows.append(row)
                cells = []
                for r in results:
                    score = (f"{100 * r['fae']:5.1f}%" if "fae" in r else f"E{r['erms']:5.2f}" if "erms" in r
                             else f"v{r['events_per_frame']:5.2f}")
                    if "erms_carried" in r:
                        score += f" (carried {r['erms_carried']:.2f})"
                    cells.append(f"{score} K{r['clusters']:5.1f} {r['seconds']:5.1f}s")
                print(f"{label:22s} {weights:7s} {name:13s} {mode:13s} " + " ".join(f"{c:>24s}" for c in cells),
                      flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("RIGIDSEG_DATA", str(HERE.parent.parent / "shared" / "data")))
    ap.add_argument("--copies", default=",".join(COPIES), help=f"comma-separated copies of {list(COPIES)}")
    ap.add_argument("--only", action="append", help="datasets whose name contains this (repeatable)")
    ap.add_argument("--modes", default="global,time-varying")
    ap.add_argument("--configs", default=json.dumps(CONFIGS), help="JSON object: name -> Params overrides")
    ap.add_argument("--seeds", type=int, default=1,
                    help="re-triangulations of each kind of copy (a single copy's result is often one split "
                         "decided either way: several show the spread)")
    ap.add_argument("--workers", type=int, default=2, help="processes (one mesh each)")
    ap.add_argument("--json", default=str(HERE / "results" / "triangulation.json"))
    args = ap.parse_args(argv)
    data = pathlib.Path(args.data)
    if not data.is_dir():
        print(f"bench_triangulation: data folder {data} not found (set RIGIDSEG_DATA)", file=sys.stderr)
        return 2
    configs = json.loads(args.configs)
    names = [c for c in args.copies.split(",") if c]
    modes = [m for m in args.modes.split(",") if m]
    rows = collect(datasets(data, args.only, names, args.seeds), modes, lambda mode: configs, args.workers)
    print()
    print(summary_table(rows, list(configs)))
    if args.seeds > 1:
        print()
        print(kind_table(rows, list(configs), names))
    out = {"machine": machine_info(), "configs": configs, "copies": {n: COPIES[n] for n in names},
           "seeds": args.seeds, "rows": rows}
    print(f"\nmachine: {out['machine']}\nwritten {write_json(args.json, out)}")
    return 0


def row_groups(rows):
    """[((dataset, weights, mode), rows)] in the order the rows came."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["dataset"], r["weights"], r["mode"]), []).append(r)
    return list(groups.items())


def group_scores(group, name):
    """One parameter set's scores over a row group (one dataset, weights and mode), or None
    without both an original and copies: the original's, the copies' mean and worst (FAE in
    percent, or ERMS), cluster counts, the share left out and whether the targets are met."""
    orig = [r for r in group if r["mesh"] == "original"]
    copies = [r for r in group if r["mesh"] != "original"]
    if not orig or not copies:
        return None
    o = orig[0]["results"][name]
    cs = [c["results"][name] for c in copies]
    k0, ks = o["clusters"], [c["clusters"] for c in cs]
    k_ok = all(abs(k - k0) <= max(1.0, 0.1 * k0) for k in ks)
    out = {"k_original": k0, "k_copies": ks, "seconds": o["seconds"] + sum(c["seconds"] for c in cs),
           "events_original": o.get("events_per_frame"),
           "events_copies": (None if o.get("events_per_frame") is None
                             else float(np.mean([c["events_per_frame"] for c in cs])))}
    if "fae" in o:
        f0, fm, fw = 100 * o["fae"], 100 * np.mean([c["fae"] for c in cs]), 100 * max(c["fae"] for c in cs)
        out.update(erms=False, original=f0, mean=fm, worst=fw, met=bool(fm - f0 <= 2 and fw - f0 <= 4 and k_ok),
                   left_out=float(np.mean([c["left_out"] / (c["left_out"] + c["scored"]) for c in cs])))
    elif "erms" in o:
        e0, es = o["erms"], [c["erms"] for c in cs]
        out.update(erms=True, original=e0, mean=float(np.mean(es)), worst=max(es), met=bool(max(es) <= 1.1 * e0 and k_ok),
                   left_out=None)
        carried = [c["erms_carried"] for c in cs if "erms_carried" in c]
        if len(carried) == len(cs):
            out.update(carried_mean=float(np.mean(carried)), carried_worst=max(carried))
    else:  # a capture in time-varying mode: its cluster counts only
        out.update(erms=None, original=k0, mean=float(np.mean(ks)), worst=max(ks), met=bool(k_ok), left_out=None)
    return out


def summary_table(rows, names) -> str:
    """Per dataset, weights, mode and parameter set: the original against its copies."""
    lines = ["| dataset | weights | mode | set | original | copies mean | worst copy | K original | K copies | "
             "left out | original's labels on the copies | targets |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, group in row_groups(rows):
        for n in names:
            g = group_scores(group, n)
            if g is None:
                break
            if g["erms"]:
                cells = (f"ERMS {g['original']:.2f}", f"{g['mean']:.2f}", f"{g['worst']:.2f}")
                left = "-"
            else:
                cells = (f"{g['original']:.1f}", f"{g['mean']:.1f}", f"{g['worst']:.1f}")
                left = f"{100 * g['left_out']:.1f}%"
            ks = g["k_copies"]
            carried = f"{g['carried_mean']:.2f} / {g['carried_worst']:.2f}" if "carried_mean" in g else "-"
            lines.append(f"| {key[0]} | {key[1]} | {key[2]} | {n} | {cells[0]} | {cells[1]} | {cells[2]} | "
                         f"{g['k_original']:.1f} | {min(ks):.1f}-{max(ks):.1f} | {left} | {carried} | "
                         f"{'met' if g['met'] else 'not met'} |")
    return "\n".join(lines)


def kind_table(rows, names, kinds) -> str:
    """Per dataset, weights, mode and parameter set: each kind of copy's mean FAE (ERMS
    for the captures) over its re-triangulations, with their range."""
    lines = ["| dataset | weights | mode | set | original | " + " | ".join(kinds) + " |",
             "|---|---|---|---|---|" + "---|" * len(kinds)]
    def value(result):
        return 100 * result["fae"] if "fae" in result else result["erms"]

    def fmt(v, erms):
        return f"{v:.2f}" if erms else f"{v:.1f}"

    for key, group in row_groups(rows):
        orig = [r for r in group if r["mesh"] == "original"]
        if not orig:
            continue
        for n in names:
            erms = "fae" not in orig[0]["results"][n]
            cells = []
            for kind in kinds:
                vals = [value(r["results"][n]) for r in group if r["mesh"].split("#")[0] == kind]
                cells.append(f"{fmt(np.mean(vals), erms)} ({fmt(min(vals), erms)}-{fmt(max(vals), erms)})"
                             if vals else "-")
            lines.append(f"| {key[0]} | {key[1]} | {key[2]} | {n} | {fmt(value(orig[0]['results'][n]), erms)} | "
                         + " | ".join(cells) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
