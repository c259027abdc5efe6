"""``rigidseg view``: one self-contained HTML page to look at a result (offline)."""
from __future__ import annotations

import argparse

EXAMPLES = """examples:
  rigidseg view result/                      # writes result/view.html
  rigidseg view result/ --out horse.html --max-faces 8000
  rigidseg view cheb-result/ --truth cheb-2/truth.npz --out cheb.html
  rigidseg view demo-result/ --input demo-frames/

The page needs no network and no server: open it in any browser with WebGL. It shows
every frame coloured by cluster with smooth shading (drag to turn, shift- or right-drag
to pan, wheel to zoom, double-click to reset; click a vertex for its cluster's id, size
and residual, or a legend entry to highlight a cluster), play/pause, a frame slider, the
cluster count, a legend, and plots of the clusters over time (splits and merges marked),
each cluster's residual (with more than 12 clusters: the selected one's line) and, with
--truth, the FAE.
Meshes above --max-faces are decimated for display and sequences above --max-frames are
strided; the page says so.
"""


def add_input_options(p) -> None:
    """--input/--mesh/--fps: where commands that need the geometry read the frames."""
    p.add_argument("--input", help="the frames (default: the input recorded in summary.json)")
    p.add_argument("--mesh", help="mesh file with the faces of .npy/.pc2/.mdd frames "
                                  "(default: a mesh file of the same stem beside them)")
    p.add_argument("--fps", dest="input_fps", type=float,
                   help="glTF/USD/Alembic/FBX input: the rate the animation was sampled at when segmented "
                        "(default: summary.json's)")


def open_frames(seg, args):
    """The result's frames, from --input or summary.json's input."""
    from ..io import sequence_for_result

    fps = args.input_fps if args.input_fps is not None else seg.input_options.get("fps")
    faces = args.mesh if args.mesh is not None else seg.input_options.get("mesh")
    return sequence_for_result(seg, source=args.input, faces=faces, fps=fps)


def add_parser(sub) -> None:
    p = sub.add_parser("view", help="write a self-contained HTML viewer of a result",
                       description="Write one HTML file (works offline) showing the segmented "
                                   "frames, a legend and the plots of a result folder.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("result", help="result folder written by 'rigidseg segment'")
    p.add_argument("--out", help="HTML file to write (default: RESULT/view.html)")
    add_input_options(p)
    p.add_argument("--truth", help="truth.npz ('rigidseg animate') or labels .npy: adds the FAE plot")
    p.add_argument("--max-faces", type=int, default=100000, help="decimate larger meshes for display (default 100000)")
    p.add_argument("--max-frames", type=int, default=150, help="stride longer sequences (default 150)")
    p.add_argument("--up", choices=("x", "y", "z"), default="y", help="up axis of the initial view (default y)")
    p.add_argument("--title", help="page title")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(run=run)


def load_truth_arg(path):
    """--truth: a truth.npz path (kept as a path) or a .npy label array."""
    if path is None or not str(path).lower().endswith(".npy"):
        return path
    import numpy as np

    from ..errors import InputError

    try:
        labels = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise InputError(f"{path}: not a readable .npy label array ({exc})") from None
    if not np.issubdtype(labels.dtype, np.integer):
        raise InputError(f"{path}: labels must be integers, dtype is {labels.dtype}")
    return labels


def run(args) -> int:
    from pathlib import Path

    from ..atomic import check_output
    from ..segmentation import Segmentation
    from ..viz.view import write_view

    seg = Segmentation.load(args.result)
    out = check_output(Path(args.out) if args.out else Path(args.result) / "view.html", overwrite=True, folder=False)
    sequence = open_frames(seg, args)
    write_view(seg, sequence, out, truth=load_truth_arg(args.truth), max_faces=args.max_faces,
               max_frames=args.max_frames, up=args.up, title=args.title)
    if not args.quiet:
        size = out.stat().st_size / 1e6
        print(f"{len(seg)} frames -> {out} ({size:.1f} MB); open it in a browser")
    return 0
