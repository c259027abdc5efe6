"""``rigidseg animate``: a skinned character's smooth animation, with its ground truth."""
from __future__ import annotations

import argparse

EXAMPLES = """examples:
  rigidseg animate data/skinned/cheburashka --poses poses-2 --out cheb-2/
  rigidseg animate data/skinned/wolf --poses poses-1 --out wolf-1-rigid/ --rigid
  rigidseg segment cheb-2/ --out cheb-2-result/ --mode global
  rigidseg evaluate cheb-2-result/ --truth cheb-2/truth.npz

The key poses are the rest pose then the folder's poses in natural order; each bone moves
along the screw motion T_A expm(s logm(T_A^-1 T_B)) between keys, 10 frames per step
(10 n + 1 frames for n poses), and the rest mesh is skinned by linear blend skinning.
truth.npz holds global_labels (vertices), tv_labels (frames x vertices), bones (each
vertex's bone), the motion oracle (oracle_global, oracle_tv), keys (frame names) and the
bone transforms.
"""


def add_parser(sub) -> None:
    p = sub.add_parser("animate", help="make a smooth skinned animation with ground truth",
                       description="Interpolate the example poses of a skinned character (libigl "
                                   "formats: NAME.obj, NAME.tgf, NAME.DMAT, poses-K/*.Tmat) into a "
                                   "smooth animation; write its frames as OBJ and its optimal "
                                   "segmentations (paper Section 6.2.1) as truth.npz.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("character", help="character folder NAME/ holding NAME.obj, NAME.tgf, NAME.DMAT")
    p.add_argument("--poses", required=True, help="pose folder inside it, e.g. poses-2")
    p.add_argument("--out", required=True, help="output folder (refused if it exists, unless --overwrite)")
    p.add_argument("--rigid", action="store_true",
                   help="bind each vertex to its largest-weight bone only (exactly recoverable truth)")
    p.add_argument("--steps", type=int, default=10, help="frames per key step (default 10)")
    p.add_argument("--rule", choices=("largest", "deepest"), default="largest",
                   help="vertex-to-bone rule of the truth: largest weight (default) or the paper's "
                        "deepest influencing bone")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output folder")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(run=run)


def write_obj(path, vertices, faces) -> None:
    """Write one OBJ frame (vertices with 9 significant digits, 1-based faces)."""
    import numpy as np

    lines = ["v %.9g %.9g %.9g" % tuple(v) for v in np.asarray(vertices)]
    lines += ["f %d %d %d" % tuple(f) for f in np.asarray(faces) + 1]
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")


def run(args) -> int:
    from pathlib import Path

    import numpy as np

    from ..atomic import atomic_dir, check_output
    from ..errors import InputError
    from ..datasets.skinning import make_animation, read_character
    from ..evaluation.truth import ground_truth

    if args.steps < 1:
        raise InputError(f"--steps must be >= 1, got {args.steps}")
    out = check_output(args.out, overwrite=args.overwrite)  # before the computation
    character = read_character(args.character)
    anim = make_animation(character, args.poses, rigid=args.rigid, steps=args.steps)
    gt = ground_truth(anim.vertices, anim.transforms, anim.faces, anim.smooth_weights,
                      anim.bones, rule=args.rule)
    n_frames = anim.vertices.shape[0]
    width = max(4, len(str(n_frames - 1)))
    keys = [f"{character.name}-{i:0{width}d}" for i in range(n_frames)]
    with atomic_dir(out, overwrite=args.overwrite) as tmp:
        for key, verts in zip(keys, anim.vertices):
            write_obj(tmp / f"{key}.obj", verts, anim.faces)
        with open(tmp / "truth.npz", "wb") as fh:
            np.savez_compressed(
                fh,
                global_labels=gt.global_labels.astype(np.int32),
                tv_labels=gt.tv_labels.astype(np.int32),
                bones=gt.bones.astype(np.int32),
                oracle_global=gt.oracle_global.astype(np.int32),
                oracle_tv=gt.oracle_tv.astype(np.int32),
                keys=np.array(keys),
                transforms=anim.transforms,
                character=np.array(character.name),
                poses=np.array(args.poses),
                rigid=np.array(bool(args.rigid)),
                rule=np.array(args.rule),
            )
    if not args.quiet:
        n_tv = [int(l.max()) + 1 for l in gt.tv_labels]
        print(f"{character.name} {args.poses}{' (rigid weights)' if args.rigid else ''}: "
              f"{n_frames} frames, {anim.vertices.shape[1]} vertices, {anim.bones.shape[0]} bones; "
              f"optimal clusters: global {int(gt.global_labels.max()) + 1}, "
              f"time-varying {min(n_tv)}-{max(n_tv)} -> {out}")
    return 0
