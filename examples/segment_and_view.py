"""Segment an animated figure, then look at the result: HTML viewer, a picture, plots.

    python examples/segment_and_view.py [OUT_DIR]
"""
import sys
import tempfile
from pathlib import Path

import rigidseg
from rigidseg.viz.plots import save_plots
from rigidseg.viz.render import render_result
from rigidseg.datasets.synthetic import articulated_figure
from rigidseg.viz.view import write_view

out = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp())
figure = articulated_figure(num_vertices=1500, num_frames=16)
frames = rigidseg.load_sequence(figure.vertices, faces=figure.faces)
seg = rigidseg.segment(frames, mode="time-varying")
print(seg)

write_view(seg, frames, out / "view.html", truth=figure.parts)      # open it in a browser
render_result(seg, frames, [0, 8, 15], out / "pictures", size=(480, 360), gif=True)
save_plots(seg, out / "plots", truth=figure.parts)
print(f"view.html, pictures/ and plots/ written to {out}")
