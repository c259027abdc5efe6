"""``rigidseg evaluate``: compare a segmentation result with a ground truth (truth.npz)."""
from __future__ import annotations

import argparse

EXAMPLES = """examples:
  rigidseg animate data/skinned/wolf --poses poses-1 --out wolf-1/
  rigidseg segment wolf-1/ --out wolf-1-result/ --mode global
  rigidseg evaluate wolf-1-result/ --truth wolf-1/truth.npz --json wolf-1-eval.json

Measures (paper Section 6.2.2): FAE, the fraction of a frame's vertices outside the
one-to-one (Hungarian) correspondence of computed and optimal clusters maximizing overlap;
VAE, per vertex the fraction of frames in which it is wrong; the adjusted Rand index;
computed minus optimal cluster count; and, for global segmentations, ERMS =
1000 sqrt(sum ||v - v_rec||^2 / (3 frames vertices)) / (first frame's bbox diagonal),
v_rec moving each cluster by its best rigid motion from the first frame.
"""


def add_parser(sub) -> None:
    p = sub.add_parser("evaluate", help="measure a result against a ground truth",
                       description="Compare a rigidseg result folder with the optimal segmentations "
                                   "of a skinned animation (truth.npz from 'rigidseg animate').",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("result", help="result folder written by 'rigidseg segment'")
    p.add_argument("--truth", required=True, help="truth.npz written by 'rigidseg animate'")
    p.add_argument("--input", help="the frames (default: the input recorded in summary.json); "
                                   "needed for ERMS in global mode")
    p.add_argument("--json", dest="json_out", help="also write the measures to this JSON file")
    p.set_defaults(run=run)


def run(args) -> int:
    import json

    import numpy as np

    from ..atomic import atomic_file, check_output
    from ..errors import InputError
    from ..evaluation import score
    from ..evaluation.truth import load_truth, truth_frame_indices
    from ..segmentation import Segmentation

    if args.json_out:
        check_output(args.json_out, overwrite=True, folder=False)
    seg = Segmentation.load(args.result)
    truth = load_truth(args.truth)
    idx = truth_frame_indices(seg.keys, truth, args.truth)
    n = truth["global_labels"].shape[0]
    for key, lab in zip(seg.keys, seg.labels):
        if lab.shape != (n,):
            raise InputError(f"{args.result}: frame {key} has {lab.shape[0]} labels, the truth {n} vertices")
    labels = np.stack(seg.labels).astype(np.int64)
    mode = "global" if seg.mode == "global" else "time-varying"
    vertices = None
    if mode == "global":
        vertices = _read_geometry(args.input or seg.source, seg, idx, n)
    result = score(labels, mode, truth["global_labels"], truth["tv_labels"][idx], vertices=vertices,
                   oracle_global=truth.get("oracle_global"),
                   oracle_tv=truth["oracle_tv"][idx] if "oracle_tv" in truth else None)
    result = {"result": str(args.result), "truth": str(args.truth), "mode": mode,
              "frames": len(seg.keys), "vertices": int(n), **result}
    print(format_table([result]))
    if args.json_out:
        with atomic_file(args.json_out, "w") as fh:
            json.dump(result, fh, indent=1)
    return 0


def _read_geometry(source, seg, idx, n):
    """(F, n, 3) vertices of the evaluated frames, from the recorded or given input."""
    import numpy as np

    from ..errors import InputError
    from ..io import load_sequence

    if not source or source == "<array>":
        raise InputError("the result was computed from arrays: give the frames with --input for ERMS")
    sequence = load_sequence(source)
    names = {k: i for i, k in enumerate(sequence.keys)}
    picks = [names[k] for k in seg.keys] if all(k in names for k in seg.keys) else idx
    frames = []
    for i in picks:
        if i >= len(sequence):
            raise InputError(f"{source}: has {len(sequence)} frames, the result needs frame {i}")
        v, _ = sequence.read(i)
        if v.shape[0] != n:
            raise InputError(f"{sequence.describe(i)}: {v.shape[0]} vertices, the truth has {n}")
        frames.append(v)
    return np.stack(frames)


def _pct(x):
    return "-" if x is None else f"{100 * x:5.1f}"


def format_table(rows) -> str:
    """A readable table of :func:`rigidseg.evaluation.score` rows (FAE/VAE in %)."""
    head = (f"{'mode':<13} {'FAE worst':>9} {'FAE mean':>8} {'oracle w/m':>11} {'VAE':>5} "
            f"{'ARI':>5} {'clusters':>8} {'optimal':>7} {'ERMS':>6}")
    lines = [head, "-" * len(head)]
    for r in rows:
        oracle = ("-" if r.get("oracle_fae_worst") is None
                  else f"{_pct(r['oracle_fae_worst']).strip()}/{_pct(r['oracle_fae_mean']).strip()}")
        erms = "-" if r.get("erms") is None else f"{r['erms']:6.2f}"
        lines.append(f"{r['mode']:<13} {_pct(r['fae_worst']):>9} {_pct(r['fae_mean']):>8} {oracle:>11} "
                     f"{_pct(r['vae_mean']):>5} {r['ari_mean']:5.3f} {r['clusters']:8.1f} "
                     f"{r['optimal_clusters']:7.1f} {erms:>6}")
    return "\n".join(lines)
