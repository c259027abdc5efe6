"""``rigidseg remesh``: make an unconstrained test sequence (with truth) from a dynamic mesh."""
from __future__ import annotations

import argparse

EXAMPLES = """examples:
  rigidseg remesh horse-gallop/ --out horse-remeshed/
  rigidseg remesh horse-gallop/ --out horse-voxel/ --method voxel   (needs scikit-image)
"""


def add_parser(sub) -> None:
    p = sub.add_parser("remesh", help="re-mesh every frame independently, keeping the truth",
                       description="Re-mesh each frame of a dynamic mesh on its own (randomized "
                                   "re-triangulation or voxel/marching cubes) and write "
                                   "frame_NNNN.ply plus truth.npz (source point of every vertex).",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", help="folder of mesh frames sharing one connectivity, or a glob")
    p.add_argument("--out", required=True, help="folder to write")
    p.add_argument("--method", default="retriangulate", choices=["retriangulate", "voxel"])
    p.add_argument("--resolution", default="0.8,1.25", help="LOW,HIGH vertex-count factor range per frame")
    p.add_argument("--voxel-edges", type=float, default=1.5, help="voxel size in mean edge lengths (voxel)")
    p.add_argument("--frames", default=None, help="START:STOP:STEP selection of frames")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(run=run)


def run(args) -> int:
    import numpy as np

    from ..atomic import check_output
    from ..errors import InputError
    from ..io import load_sequence
    from ..datasets.remesh import remesh_sequence, save_remeshed

    try:
        lo, hi = (float(x) for x in args.resolution.split(","))
    except ValueError:
        raise InputError(f"--resolution must be LOW,HIGH, got {args.resolution!r}") from None
    check_output(args.out, overwrite=True)  # before the re-meshing
    seq = load_sequence(args.input, frames=args.frames)
    frames = [seq.read(i) for i in range(len(seq))]
    faces = frames[0][1]
    for i, (v, f) in enumerate(frames):
        if v.shape != frames[0][0].shape or not np.array_equal(f, faces):
            raise InputError(f"{seq.describe(i)}: remesh needs a dynamic mesh (the first frame's connectivity in every frame)")
    verts = [v for v, _ in frames]
    out = remesh_sequence(verts, faces, method=args.method, resolution=(lo, hi), seed=args.seed,
                          voxel_edges=args.voxel_edges)
    save_remeshed(args.out, out, faces, original_frames=verts)
    if not args.quiet:
        sizes = [len(fr.vertices) for fr in out]
        print(f"{args.out}: {len(out)} frames, {min(sizes)}-{max(sizes)} vertices")
    return 0
