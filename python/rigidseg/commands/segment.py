"""``rigidseg segment``: segment a sequence and write the result folder."""
from __future__ import annotations

import argparse
import dataclasses

from ..params import Params

EXAMPLES = """examples:
  rigidseg segment capture/ --out result/
  rigidseg segment 'frames/*.ply' --out result/ --mode global --num-clusters 12
  rigidseg segment capture/ --out again/ --params result/summary.json --overwrite
  rigidseg segment take.abc --out result/ --mode global          # Alembic, FBX: through Blender
  rigidseg segment shot.usdc --out result/ --fps 12              # USD: with the usd extra
  rigidseg segment cache.pc2 --mesh body.obj --out result/
  rigidseg match capture/ --out matches/ && rigidseg segment capture/ --matches matches/ --out result/
"""

# CLI flag -> Params field, with the type argparse converts to.
FLAGS = [
    ("--mode", "mode", str, "time-varying | global"),
    ("--sequence", "sequence", str, "auto | dynamic | unconstrained"),
    ("--window", "window", int, "frames per time window (default 5)"),
    ("--min-cluster-size", "min_cluster_size", float, "smallest cluster, fraction of the vertices"),
    ("--merge-threshold", "merge_threshold", float, "T_merge (time-varying mode)"),
    ("--eigengap-threshold", "eigengap_threshold", float, "leave a cluster whole under this eigengap score"),
    ("--eigengap-mode", "eigengap_mode", str, "relative | absolute"),
    ("--unconstrained-eigengap-threshold", "unconstrained_eigengap_threshold", float,
     "eigengap threshold of unconstrained sequences (default 2.0: registration noise compresses the spectrum)"),
    ("--unconstrained-fit-rings", "unconstrained_fit_rings", int,
     "rings of each per-vertex rigid fit on tracked points (default: --fit-rings; 2 averages registration noise on soft bodies)"),
    ("--max-clusters", "max_clusters", int, "most parts one spectral split may create"),
    ("--num-clusters", "num_clusters", int, "global mode: end with exactly K clusters"),
    ("--distance", "distance", str, "log | frobenius | residual"),
    ("--motion", "motion", str, "cumulative (paper) | incremental (consecutive frames, faster)"),
    ("--length-unit", "length_unit", str, "auto | bbox | edge"),
    ("--eps", "eps", float, "edge weight 1/(d + eps)"),
    ("--rigid-tolerance", "rigid_tolerance", float, "skip splitting clusters this rigid (mean edge lengths)"),
    ("--cut-contrast", "cut_contrast", float, "keep a split only across a motion discontinuity this strong (0: paper)"),
    ("--sequence-refine", "sequence_refine", str, "global mode: graphcut | naive | none (paper) whole-sequence boundary refinement"),
    ("--sequence-assign", "sequence_assign", str,
     "global mode: auto (default: skinning for dynamic meshes, rigid for unconstrained ones) | skinning (each "
     "vertex to the cluster whose motion dominates its skinning blend) | rigid"),
    ("--sequence-split-gain", "sequence_split_gain", float, "global mode: cut a cluster whose rigid residual a cut divides by this (0: paper)"),
    ("--sequence-merge-gain", "sequence_merge_gain", float,
     "global mode: merge adjacent clusters while one rigid motion explains each within this factor of its own (0: off, default)"),
    ("--recheck-frames", "recheck_frames", int,
     "try a cluster left whole again after this many frames even if its residual did not grow (0: off, default)"),
    ("--window-merge-soft-ratio", "window_merge_soft_ratio", float,
     "time-varying global-merge: clusters that both deform merge up to this ratio of one motion's cost to their own (default 2.5; 0: off)"),
    ("--window-merge-gate", "window_merge_gate", float,
     "time-varying global-merge: a merge must explain each cluster within this factor of its own motion (default 10; 0: off)"),
    ("--retry-eigengap-threshold", "retry_eigengap_threshold", float,
     "a non-rigid dynamic mesh left in one cluster is segmented again at this eigengap threshold (0: never)"),
    ("--unconstrained-method", "unconstrained_method", str, "track (default: segment frame 0's tracked vertices) | transfer (the paper's frame-by-frame loop)"),
    ("--unconstrained-boundaries", "unconstrained_boundaries", str,
     "track: surface (default: clusters aligned onto each frame's surface decide the boundaries) | tracked"),
    ("--time-varying-method", "time_varying_method", str, "global-merge (default) | stream (the paper's frame-by-frame loop)"),
    ("--fit-rings", "fit_rings", int, "rings of neighbours per vertex rigid fit (default 1, the paper's one-ring)"),
    ("--boundary", "boundary", str, "motion | none (the paper: no boundary reassignment)"),
    ("--frames", "frames", str, "START:STOP:STEP selection of frames"),
    ("--seed", "seed", int, "k-means++ seed"),
]


def add_parser(sub) -> None:
    p = sub.add_parser("segment", help="segment a mesh sequence into rigid parts",
                       description="Segment a folder (or glob) of mesh frames into rigidly moving parts.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", help="folder of OBJ/PLY/OFF/STL frames, a glob pattern, or one file: .npz, .npy, "
                                 ".pc2, .mdd, .gltf/.glb, .anime, .usd/.usda/.usdc/.usdz, .abc, .fbx")
    p.add_argument("--mesh", help="mesh file with the faces of .npy/.pc2/.mdd frames "
                                  "(default: a mesh file of the same stem beside them)")
    p.add_argument("--fps", dest="input_fps", type=float,
                   help="glTF/USD/Alembic/FBX input: sample the animation at this rate "
                        "(default: its keyframes, or every frame)")
    p.add_argument("--out", required=True, help="result folder (refused if it exists, unless --overwrite)")
    for flag, field, kind, text in FLAGS:
        p.add_argument(flag, dest=field, type=kind, default=None, help=text)
    p.add_argument("--no-skip-rigid", dest="skip_rigid", action="store_false", default=None,
                   help="run the spectral split on every cluster, even rigid ones (the paper's behaviour)")
    p.add_argument("--no-window-merge-bridges", dest="window_merge_bridges", action="store_false", default=None,
                   help="time-varying global-merge: merge touching clusters only (no merges across a band "
                        "of soft skin between two parts moving together)")
    p.add_argument("--matches", metavar="DIR",
                   help="unconstrained sequences: read DIR/matches.npz (from `rigidseg match`) "
                        "instead of registering the frames")
    p.add_argument("--displacements", metavar="FILE.npz",
                   help="unconstrained sequences: per-vertex displacements disp_k of frame k "
                        "towards k+1 (external motion, e.g. scene flow) instead of the registration")
    p.add_argument("--prediction", choices=("velocity", "none"), default=None,
                   help="unconstrained sequences: also start each pair's registration from the "
                        "previous pair's motion, keeping the start that fits better (velocity, the "
                        "default), or register the pairs independently and in parallel (none, the paper's)")
    p.add_argument("--params", help="start from the parameters of an earlier run (its summary.json)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing result folder")
    p.add_argument("--export-meshes", action="store_true", help="also write meshes/<frame>.ply coloured by cluster")
    p.add_argument("--progress", action="store_true", default=None, help="show the progress bar even when not a terminal")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(run=run)


def params_from_args(args) -> Params:
    """Params of --params (or the defaults), overridden by every flag given explicitly."""
    params = Params.from_summary(args.params) if args.params else Params()
    changes = {f.name: getattr(args, f.name) for f in dataclasses.fields(Params)
               if getattr(args, f.name, None) is not None}
    return params.replace(**changes)


def run(args) -> int:
    from pathlib import Path

    from ..atomic import check_output, disk_errors
    from ..errors import InputError
    from ..pipeline import segment
    from ..progress import ProgressBar
    from ..readers import open_input

    params = params_from_args(args)
    out = check_output(args.out, overwrite=args.overwrite)  # before the computation, not after it
    sequence = open_input(args.input, faces=args.mesh, fps=args.input_fps)
    source = Path(sequence.source)
    if source.is_absolute() and (out.resolve() == source or out.resolve() in source.parents):
        raise InputError(f"{out}: is the input or holds it; the result would replace the input frames")
    if args.matches and args.displacements:
        raise InputError("give either --matches or --displacements, not both")
    match_options = None
    if args.prediction is not None:
        from ..matching import MatchOptions

        match_options = MatchOptions(prediction=args.prediction)
    with disk_errors(), ProgressBar(enabled=args.progress) as bar:
        seg = segment(sequence, params=params, progress=bar,
                      matches=args.matches, displacements=args.displacements, match_options=match_options)
        # view, render and export open the input the same way
        seg.input_options = {k: v for k, v in (("mesh", str(Path(args.mesh).resolve()) if args.mesh else None),
                                               ("fps", args.input_fps)) if v is not None}
        seg.save(out, overwrite=args.overwrite, export_meshes=args.export_meshes,
                 sequence=sequence.select(params.frames))
    if not args.quiet:
        counts = seg.num_clusters
        total = sum(seg.timings.values())
        print(f"{len(seg)} frames, {min(counts)}-{max(counts)} clusters ({seg.mode}), "
              f"{len(seg.events)} events, {total:.1f} s -> {out}")
    return 0
