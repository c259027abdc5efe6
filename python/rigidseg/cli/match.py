"""``rigidseg match``: register consecutive frames and write DIR/matches.npz."""
from __future__ import annotations

import argparse

EXAMPLES = """examples:
  rigidseg match capture/ --out matches/
  rigidseg segment capture/ --matches matches/ --out result/
"""


def add_parser(sub) -> None:
    p = sub.add_parser("match", help="register consecutive frames (unconstrained sequences)",
                       description="Deform every frame onto the next (patch registration) and write "
                                   "DIR/matches.npz with registered_k, forward_k and backward_k.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", help="folder of mesh frames, or a glob pattern")
    p.add_argument("--out", required=True, help="folder to write matches.npz into")
    p.add_argument("--frames", default=None, help="START:STOP:STEP selection of frames")
    p.add_argument("--workers", type=int, default=0, help="pairs registered at once (default: CPU count)")
    p.add_argument("--rigidity-weight", type=float, default=None, help="rigidity term weight (default 0.3)")
    p.add_argument("--iterations", type=int, default=None, help="ICP iterations per level (default 4)")
    p.add_argument("--point-to-point-weight", type=float, default=None,
                   help="point-to-point share of the data term (default 0.1; 0.5 keeps more of the "
                        "motion at articulations for segmentation, at a larger matching error)")
    p.add_argument("--robust-rigidity", type=float, default=None,
                   help="Cauchy scale of a robust rigidity term, in medians of the patch pairs' "
                        "disagreement (default 0: quadratic; 1 follows articulations closer, see "
                        "bench/README.md)")
    p.add_argument("--prediction", choices=("velocity", "none"), default=None,
                   help="velocity (default): pair k also starts from pair k-1's motion and keeps the "
                        "start that fits better (pairs run one after another); none: independent "
                        "pairs, run in parallel (the paper's)")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(run=run)


def run(args) -> int:
    import os
    from concurrent.futures import ThreadPoolExecutor

    from ..atomic import check_output, disk_errors
    from ..io import load_sequence
    from ..unconstrained.matching import MatchOptions, iter_matches, save_matches

    check_output(args.out, overwrite=True)  # before the registrations, not after them
    seq = load_sequence(args.input, frames=args.frames)
    opts = MatchOptions(threads=1)
    if args.rigidity_weight is not None:
        opts.rigidity_weight = args.rigidity_weight
    if args.iterations is not None:
        opts.iterations_per_level = args.iterations
    if args.point_to_point_weight is not None:
        opts.point_to_point_weight = args.point_to_point_weight
    if args.robust_rigidity is not None:
        opts.robust_rigidity = args.robust_rigidity
    if args.prediction is not None:
        opts.prediction = args.prediction
    opts.validate()
    workers = args.workers or (os.cpu_count() or 1)
    with disk_errors(), ThreadPoolExecutor(workers) as ex:
        matches = list(iter_matches(seq, opts, executor=ex, ahead=workers))
        path = save_matches(args.out, matches)
    if not args.quiet:
        secs = sum(m.seconds for m in matches)
        print(f"{path}: {len(matches)} pairs, {secs:.1f} s of registration")
    return 0
