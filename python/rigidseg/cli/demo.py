"""``rigidseg demo``: segment the built-in articulated figure and compare with its parts."""
from __future__ import annotations

import argparse
import time

import numpy as np

EXAMPLES = """examples:
  rigidseg demo
  rigidseg demo --vertices 15000 --frames 60 --out demo-result/
"""


def add_parser(sub) -> None:
    p = sub.add_parser("demo", help="segment a built-in articulated figure with known parts",
                       description="Make a procedural articulated figure (10 rigid parts, seeded motion), "
                                   "segment it in both modes and compare the clusters with the known parts.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--vertices", type=int, default=4000, help="approximate vertex count (default 4000)")
    p.add_argument("--frames", type=int, default=40, help="number of frames (default 40)")
    p.add_argument("--seed", type=int, default=0, help="seed of the figure's motion")
    p.add_argument("--blend", type=float, default=0.0, help="soft-skin width at joints (0: rigid parts)")
    p.add_argument("--out", help="also save the global-mode result here (with its frames as frames.npz)")
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(run=run)


def run(args) -> int:
    from ..errors import InputError
    from ..evaluation import frame_assignment_error, match_clusters
    from ..pipeline import segment
    from ..datasets.synthetic import articulated_figure

    if args.vertices < 200 or args.frames < 6:
        raise InputError("demo needs --vertices >= 200 and --frames >= 6")
    fig = articulated_figure(num_vertices=args.vertices, num_frames=args.frames, seed=args.seed, blend=args.blend)
    V, F = fig.vertices, fig.faces
    print(f"articulated figure: {V.shape[1]} vertices, {len(F)} faces, {V.shape[0]} frames, "
          f"{len(fig.part_names)} known parts")
    results = {}
    for mode in ("global", "time-varying"):
        t0 = time.perf_counter()
        seg = segment(V, faces=F, mode=mode)
        seconds = time.perf_counter() - t0
        fae = [frame_assignment_error(l, fig.parts) for l in seg.labels]
        results[mode] = seg
        print(f"\n{mode}: {min(seg.num_clusters)}-{max(seg.num_clusters)} clusters, "
              f"FAE mean {100 * np.mean(fae):.2f}% worst {100 * np.max(fae):.2f}%, "
              f"{seconds:.2f} s ({V.shape[0] / seconds:.0f} frames/s)")
    seg = results["global"]
    labels = seg.labels[0]
    matched = {t: c for c, t in match_clusters(labels, fig.parts).items()}
    print("\nknown part      vertices  cluster  overlap")
    for p, name in enumerate(fig.part_names):
        mine = fig.parts == p
        c = matched.get(p)
        overlap = 100.0 * np.mean(labels[mine] == c) if c is not None else 0.0
        print(f"{name:<15} {int(mine.sum()):>8}  {('-' if c is None else str(c)):>7}  {overlap:6.1f}%")
    if args.out:
        from pathlib import Path

        from ..atomic import atomic_file

        out = Path(args.out)
        # The frames go beside the result, and summary.json points at them, so that
        # view/render/export/evaluate find the geometry without --input.
        seg.source = str(out.resolve() / "frames.npz")
        seg.save(out, overwrite=args.overwrite)
        with atomic_file(out / "frames.npz") as fh:
            np.savez(fh, vertices=V, faces=F, parts=fig.parts)
        print(f"\nglobal result saved to {out} (frames in {out / 'frames.npz'})")
    return 0
