"""Similarity invariance: the same animation in other units, placements and orientations.

Every dataset is segmented as given and after each transform of ``TRANSFORMS`` (uniform
scales from 1e-6 to 1e6, translations up to 1e6 times the model's extent, a rotation,
and their combination), in both modes. A transform must not change the parts: the table
gives, per dataset, mode and transform, the cluster count, the FAE against the truth
(where there is one) and the share of vertex labels that differ from the untransformed
run after renumbering (per frame), which must be 0 up to exact ties.

    python bench/bench_invariance.py                    # every dataset, both modes
    python bench/bench_invariance.py --only figure --modes global
    python bench/bench_invariance.py --unconstrained    # also a re-meshed figure (slow)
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

from bench_common import machine_info, write_json  # noqa: E402

#: name -> (log10 scale, translation in extents, rotate)
TRANSFORMS = {
    "x1e-6": (-6, 0.0, False), "x1e-3": (-3, 0.0, False), "x1e3": (3, 0.0, False), "x1e6": (6, 0.0, False),
    "+10 ext": (0, 10.0, False), "+1e3 ext": (0, 1e3, False), "+1e6 ext": (0, 1e6, False),
    "rotated": (0, 0.0, True), "mm, rotated, +1e3 ext": (3, 1e3, True),
}
ROTATION = np.array([[0.36, 0.48, -0.8], [-0.8, 0.6, 0.0], [0.48, 0.64, 0.6]])


def transformed(frames, log_scale: float, shift: float, rotate: bool):
    """Each frame ``(n, 3)`` of ``frames`` (arrays, or lists of arrays) transformed alike."""
    extent = float(np.ptp(frames[0], axis=0).max())
    scale = 10.0 ** log_scale
    direction = np.array([1.0, -2.0, 3.0]) / np.sqrt(14.0)
    R = ROTATION if rotate else np.eye(3)
    return [(np.asarray(v) @ R.T) * scale + shift * extent * scale * direction for v in frames]


def datasets(data, only, unconstrained: bool):
    """Yield (name, frames list, faces or per-frame faces, global truth or None)."""
    from rigidseg.datasets.synthetic import articulated_figure

    fig = articulated_figure(num_vertices=1500, num_frames=12)
    soft = articulated_figure(num_vertices=1500, num_frames=16, seed=3, blend=0.12)
    cands = [("figure", list(fig.vertices), fig.faces, fig.parts),
             ("skinned figure", list(soft.vertices), soft.faces, soft.parts)]
    if data is not None:
        from rigidseg.io import load_sequence
        from rigidseg.datasets.skinning import make_animation, read_character
        from rigidseg.evaluation.truth import ground_truth

        for character, poses in [("cylinder", "poses-1"), ("wolf", "poses-1")]:
            anim = make_animation(read_character(data / "skinned" / character), poses)
            gt = ground_truth(anim.vertices, anim.transforms, anim.faces, anim.smooth_weights, anim.bones,
                              oracle=False)
            cands.append((f"{character} smooth", list(anim.vertices), anim.faces, np.asarray(gt.global_labels)))
        seq = load_sequence(str(data / "horse-gallop"), frames="0:48:2")
        cands.append(("horse-gallop", [seq.read(i)[0] for i in range(len(seq))], seq.read(0)[1], None))
        cands.append(rigid_wolf_copy(data))
    if unconstrained:
        from rigidseg.datasets import remesh

        small = articulated_figure(num_vertices=800, num_frames=8, seed=1)
        frames = [remesh.retriangulate(v, small.faces, 760 + 30 * k, seed=k, oversample=3)
                  for k, v in enumerate(small.vertices)]
        cands.append(("re-meshed figure", [fr.vertices for fr in frames], [fr.faces for fr in frames],
                      None))
    for c in cands:
        if not only or any(o in c[0] for o in only):
            yield c


def rigid_wolf_copy(data):
    """The rigid wolf re-triangulated at twice its vertex count (``bench_triangulation``'s
    x2#1 copy): a split of two rigid parts there sat on the split gain's threshold, where
    a transform's round-off decides it."""
    from rigidseg.datasets import remesh
    from rigidseg.datasets.skinning import make_animation, read_character
    from rigidseg.evaluation.truth import ground_truth

    anim = make_animation(read_character(data / "skinned" / "wolf"), "poses-1", rigid=True)
    gt = ground_truth(anim.vertices, anim.transforms, anim.faces, anim.smooth_weights, anim.bones, oracle=False)
    V = np.asarray(anim.vertices)
    copy = remesh.retriangulate(V[0], anim.faces, 2 * V.shape[1], seed=113, lloyd_steps=2, oversample=2)
    return ("wolf rigid, x2 copy", [remesh.true_positions(copy, v) for v in V], copy.faces,
            remesh.carry_labels(copy, np.asarray(gt.global_labels)))


def partition(labels):
    _, first, inverse = np.unique(np.asarray(labels), return_index=True, return_inverse=True)
    return np.argsort(np.argsort(first))[inverse]


def main(argv=None) -> int:
    import rigidseg
    from rigidseg.evaluation import frame_assignment_error

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("RIGIDSEG_DATA", str(HERE.parent.parent / "shared" / "data")))
    ap.add_argument("--only", action="append")
    ap.add_argument("--modes", default="global,time-varying")
    ap.add_argument("--unconstrained", action="store_true", help="also a re-meshed figure (registration)")
    ap.add_argument("--params", default="{}", help="JSON Params overrides")
    ap.add_argument("--json", default=str(HERE / "results" / "invariance.json"))
    args = ap.parse_args(argv)
    data = pathlib.Path(args.data) if pathlib.Path(args.data).is_dir() else None
    overrides = json.loads(args.params)
    rows = []
    print(f"{'dataset':18s} {'mode':13s} {'transform':24s} {'K':>9s} {'FAE':>7s} {'differ':>8s} {'s':>6s}")
    for name, frames, faces, truth in datasets(data, args.only, args.unconstrained):
        for mode in args.modes.split(","):
            reference = None
            for tname, spec in [("as given", (0, 0.0, False))] + list(TRANSFORMS.items()):
                moved = transformed(frames, *spec)
                source = list(zip(moved, faces)) if isinstance(faces, list) else np.stack(moved)
                t0 = time.perf_counter()
                seg = rigidseg.segment(source, faces=None if isinstance(faces, list) else faces, mode=mode,
                                       **overrides)
                seconds = time.perf_counter() - t0
                parts = [partition(l) for l in seg.labels]
                if reference is None:
                    reference = parts
                differ = sum(int((a != b).sum()) for a, b in zip(parts, reference)) / sum(p.size for p in parts)
                fae = (float(np.mean([frame_assignment_error(np.asarray(l), truth) for l in seg.labels]))
                       if truth is not None else float("nan"))
                k = f"{min(seg.num_clusters)}-{max(seg.num_clusters)}"
                rows.append({"dataset": name, "mode": mode, "transform": tname, "clusters": k, "fae": fae,
                             "differ": differ, "seconds": seconds})
                print(f"{name:18s} {mode:13s} {tname:24s} {k:>9s} {100 * fae:6.1f}% {100 * differ:7.3f}% "
                      f"{seconds:6.1f}", flush=True)
    worst = {}
    for r in rows:
        key = (r["dataset"], r["mode"])
        worst[key] = max(worst.get(key, 0.0), r["differ"])
    print("\n| dataset | mode | labels that differ, worst transform |\n|---|---|---|")
    for (d, m), v in worst.items():
        print(f"| {d} | {m} | {100 * v:.3f}% |")
    out = {"machine": machine_info(), "params": overrides, "rows": rows}
    print(f"\nwritten {write_json(args.json, out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
