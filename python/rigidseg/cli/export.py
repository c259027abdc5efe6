"""``rigidseg export``: a result in the formats of other tools."""
from __future__ import annotations

import argparse

from .view import add_input_options, open_frames

EXAMPLES = """examples:
  rigidseg export result/ --motions motions.json --labels labels.npy
  rigidseg export result/ --motions motions.csv --labels labels.json
  rigidseg export result/ --gltf horse.glb --gltf-fps 30
  rigidseg export result/ --ply meshes/
  rigidseg export result/ --usd horse.usdc --fps 30
  rigidseg export result/ --alembic horse.abc

--motions: per frame and cluster, the 4x4 rigid transform to the next frame and its
  residual (and, for global results, the transform from frame 0); .json or .csv.
--labels: cluster id of every vertex of every frame; .npy (frames x vertices, int32)
  or .json.
--gltf: the frame-0 mesh rigidly skinned, one joint per cluster (weight 1) animated by
  the clusters' transforms: plays in Blender, three.js and glTF viewers. Only for
  global segmentations of dynamic meshes (rigidseg segment --mode global).
--ply: one binary PLY per frame coloured by cluster, with a 'cluster' vertex property.
--usd: every result: the mesh with time-sampled points, normals, primvars:cluster and
  displayColor (linear); global results of dynamic meshes: the frame-0 mesh bound to a
  UsdSkel skeleton, one joint per cluster (weight 1), animated by the clusters'
  transforms. .usda (text) or .usd/.usdc (binary); needs the usd extra.
--alembic: the frames as an Alembic mesh with the cluster ids ('cluster' attribute) and
  their colours; written by Blender (see rigidseg.blender).
"""


def add_parser(sub) -> None:
    p = sub.add_parser("export", help="export motions, labels, a skinned glTF, USD, Alembic or coloured PLY",
                       description="Write a result folder's motions, labels, a rigidly skinned "
                                   "glTF/GLB animation or per-frame coloured PLY meshes.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("result", help="result folder written by 'rigidseg segment'")
    p.add_argument("--motions", help="write the rigid motions to this .json or .csv file")
    p.add_argument("--labels", help="write the labels to this .npy or .json file")
    p.add_argument("--gltf", help="write the rigidly skinned animation to this .glb or .gltf file")
    p.add_argument("--gltf-fps", type=float, default=24.0,
                   help="frames per second of the glTF, USD and Alembic animations (default 24)")
    p.add_argument("--ply", help="write <key>.ply per frame, coloured by cluster, into this folder")
    p.add_argument("--usd", help="write the result as a USD stage (.usda, .usd, .usdc)")
    p.add_argument("--alembic", help="write the frames and clusters as an Alembic file (.abc), with Blender")
    p.add_argument("--up", choices=("y", "z"), default="y", help="USD: the stage's up axis (default y)")
    add_input_options(p)
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(run=run)


def run(args) -> int:
    from ..atomic import check_output
    from ..errors import InputError
    from ..export.writers import write_gltf, write_labels, write_motions, write_ply_frames
    from ..segmentation import Segmentation

    if not (args.motions or args.labels or args.gltf or args.ply or args.usd or args.alembic):
        raise InputError("nothing to export: give --motions, --labels, --gltf, --ply, --usd and/or --alembic")
    for target in (args.motions, args.labels, args.gltf, args.usd, args.alembic):
        if target:
            check_output(target, overwrite=True, folder=False)
    if args.ply:
        check_output(args.ply, overwrite=True)
    seg = Segmentation.load(args.result)
    if args.gltf and not (seg.mode == "global" and seg.sequence == "dynamic"):
        raise InputError(f"--gltf needs a global segmentation of a dynamic mesh (rigidseg segment "
                         f"--mode global); {args.result} is {seg.mode} on a {seg.sequence} sequence")
    written = []
    if args.motions:
        written.append(write_motions(seg, args.motions))
    if args.labels:
        written.append(write_labels(seg, args.labels))
    if args.gltf or args.ply or args.usd or args.alembic:
        sequence = open_frames(seg, args)
        if args.gltf:
            written.append(write_gltf(seg, sequence, args.gltf, fps=args.gltf_fps))
        if args.ply:
            written += write_ply_frames(seg, sequence, args.ply)
        if args.usd:
            from ..export.usd import write_usd

            written.append(write_usd(seg, sequence, args.usd, fps=args.gltf_fps, up=args.up))
        if args.alembic:
            from ..blender import write_alembic

            if not str(args.alembic).lower().endswith(".abc"):
                raise InputError(f"{args.alembic}: Alembic is written as .abc")
            written.append(write_alembic(seg, sequence, args.alembic, fps=args.gltf_fps))
    if not args.quiet:
        for path in written[:4]:
            print(f"wrote {path}")
        if len(written) > 4:
            print(f"... and {len(written) - 4} more")
    return 0
