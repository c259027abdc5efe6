"""``rigidseg render``: PNG pictures (and an animated GIF) of chosen frames, headless."""
from __future__ import annotations

import argparse

from .view import add_input_options, load_truth_arg, open_frames

EXAMPLES = """examples:
  rigidseg render result/ --frames 0,10,20 --out pictures/
  rigidseg render result/ --frames 0:48:2 --gif --out pictures/ --size 640x480
  rigidseg render result/ --frames 0 --azimuth -40 --elevation 25 --up z --out pictures/
  rigidseg render result/ --out plots/ --plots --frames none --truth cheb-2/truth.npz

Every picture uses one fixed camera, fitted to all chosen frames, so they line up in a
paper or a GIF. Colours are the cluster colours of the viewer and the PLY meshes.
With --plots it also writes clusters.png, residuals.png (and fae.png with --truth).
"""


def _size(text):
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be WIDTHxHEIGHT, e.g. 800x600, got {text!r}") from None
    if w < 16 or h < 16 or w * h > 64_000_000:
        raise argparse.ArgumentTypeError(f"size must be at least 16x16 and at most 64 megapixels, got {text!r}")
    return w, h


def add_parser(sub) -> None:
    p = sub.add_parser("render", help="render PNG pictures / a GIF of a result's frames",
                       description="Render chosen frames of a result, coloured by cluster, from a "
                                   "fixed camera (software rasterizer: no display, no GPU).",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("result", help="result folder written by 'rigidseg segment'")
    p.add_argument("--out", required=True, help="folder for the pictures (created if needed)")
    p.add_argument("--frames", default=None,
                   help="frame indices 0,10,20 or START:STOP:STEP, 'all', or 'none' "
                        "(default: first, middle and last)")
    add_input_options(p)
    p.add_argument("--gif", action="store_true", help="also write animation.gif of the chosen frames")
    p.add_argument("--gif-fps", type=float, default=10.0, help="GIF frame rate (default 10)")
    p.add_argument("--size", type=_size, default=(800, 600), help="WIDTHxHEIGHT in pixels (default 800x600)")
    p.add_argument("--azimuth", type=float, default=30.0, help="camera turn around the up axis, degrees (default 30)")
    p.add_argument("--elevation", type=float, default=15.0, help="camera height, degrees (default 15)")
    p.add_argument("--up", choices=("x", "y", "z"), default="y", help="up axis of the model (default y)")
    p.add_argument("--no-caption", dest="caption", action="store_false", help="no frame name on the pictures")
    p.add_argument("--plots", action="store_true", help="also write the plots as PNG (needs matplotlib)")
    p.add_argument("--truth", help="truth.npz or labels .npy, for the FAE plot")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(run=run)


def run(args) -> int:
    from ..errors import InputError
    from ..viz.render import parse_frame_list, render_result
    from ..segmentation import Segmentation

    from ..atomic import check_output

    check_output(args.out, overwrite=True)  # an existing folder is added to
    seg = Segmentation.load(args.result)
    n = len(seg)
    written = []
    if args.frames is None:
        frames = sorted({0, n // 2, n - 1})
    elif str(args.frames).strip() == "none":
        frames = []
    else:
        frames = parse_frame_list(args.frames, n)
    if not frames and not args.plots:
        raise InputError("--frames none renders nothing; add --plots or choose frames")
    if args.gif and len(frames) < 2:
        raise InputError("--gif needs at least two frames (e.g. --frames 0:48)")
    if frames:
        sequence = open_frames(seg, args)
        written += render_result(seg, sequence, frames, args.out, size=args.size, azimuth=args.azimuth,
                                 elevation=args.elevation, up=args.up, gif=args.gif, fps=args.gif_fps,
                                 caption=args.caption)
    if args.plots:
        from ..viz.plots import save_plots

        written += save_plots(seg, args.out, truth=load_truth_arg(args.truth))
    if not args.quiet:
        print(f"{len(written)} file(s) -> {args.out}: " + ", ".join(p.name for p in written[:6])
              + (" ..." if len(written) > 6 else ""))
    return 0
