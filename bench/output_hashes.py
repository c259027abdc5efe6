"""Hashes of rigidseg's outputs on a fixed set of inputs: run before and after a change
that must not change results (a restructuring, a faster kernel) and compare.

Each line is one case: the hash of every frame's labels, of the motions (cluster ids,
transforms to the next frame, residuals), of the global labels and transforms, the event
count and the first cluster counts. Cases: the procedural figure (global, time-varying,
the paper's preset), a re-meshed figure (unconstrained: global, time-varying, the
paper's transfer), and with the shared data the wolf's smooth and rigid animations
(both modes, and the generated animation itself) and horse-gallop.

    python bench/output_hashes.py --json before.json
    ... change the code, rebuild ...
    python bench/output_hashes.py --json after.json && diff before.json after.json
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import pathlib
import sys

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent


def digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def result_hashes(seg) -> dict:
    motions = [np.asarray(a) for m in seg.motions for a in (m.cluster_ids, m.to_next, m.residual) if a is not None]
    extra = [a for a in (seg.global_cluster_ids, seg.global_transforms) if a is not None]
    return {"labels": digest(*[np.asarray(l) for l in seg.labels]),
            "motions": digest(*motions) if motions else "-", "global": digest(*extra) if extra else "-",
            "events": len(seg.events), "K": [int(k) for k in seg.num_clusters][:3]}


def cases(data):
    """Yield (name, thunk) pairs; a thunk returns a segmentation or a hash string."""
    import rigidseg
    from rigidseg.datasets import remesh, skinning
    from rigidseg.datasets.synthetic import articulated_figure

    fig = articulated_figure(num_vertices=1500, num_frames=12, seed=0)
    for mode in ("global", "time-varying"):
        yield f"figure {mode}", lambda mode=mode: rigidseg.segment(fig.vertices, faces=fig.faces, mode=mode)
    yield "figure paper preset", lambda: rigidseg.segment(fig.vertices, faces=fig.faces, mode="time-varying",
                                                          preset="paper")
    small = articulated_figure(num_vertices=600, num_frames=6, seed=1)
    frames = [remesh.retriangulate(v, small.faces, 580 + 20 * k, seed=k, oversample=3)
              for k, v in enumerate(small.vertices)]
    pairs = [(fr.vertices, fr.faces) for fr in frames]
    yield "re-meshed frames", lambda: digest(*[a for p in pairs for a in p])
    for mode in ("global", "time-varying"):
        yield f"unconstrained {mode}", lambda mode=mode: rigidseg.segment(pairs, mode=mode, sequence="unconstrained")
    yield "unconstrained transfer", lambda: rigidseg.segment(pairs, mode="global", sequence="unconstrained",
                                                             unconstrained_method="transfer")
    if data is None:
        return
    for rigid in (False, True):
        tag = "rigid" if rigid else "smooth"
        anim = skinning.make_animation(data / "skinned" / "wolf", "poses-1", rigid=rigid)
        yield f"wolf {tag} animation", lambda anim=anim: digest(anim.vertices)
        for mode in ("global", "time-varying"):
            yield f"wolf {tag} {mode}", lambda anim=anim, mode=mode: rigidseg.segment(
                anim.vertices[:21], faces=anim.faces, mode=mode)
    horse = rigidseg.load_sequence(str(data / "horse-gallop"), frames="0:16")
    yield "horse-gallop global", lambda: rigidseg.segment(horse, mode="global")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("RIGIDSEG_DATA", str(HERE.parent.parent / "shared" / "data")))
    ap.add_argument("--json", help="also write the hashes here")
    args = ap.parse_args(argv)
    data = pathlib.Path(args.data) if pathlib.Path(args.data).is_dir() else None
    out = {}
    for name, thunk in cases(data):
        value = thunk()
        out[name] = value if isinstance(value, str) else result_hashes(value)
        print(f"{name:28s} {json.dumps(out[name])}", flush=True)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
