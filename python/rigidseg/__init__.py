"""rigidseg: split an animated mesh into the parts that move rigidly.

An implementation of Arcila, Cagniart, Hetroy, Boyer, Dupont, *Temporally coherent
mesh sequence segmentations*, INRIA RR-7856 (2012), with a C++ core.

Examples
--------
>>> import rigidseg
>>> from rigidseg.datasets.synthetic import articulated_figure
>>> figure = articulated_figure(num_vertices=1500, num_frames=12)
>>> seg = rigidseg.segment(figure.vertices, faces=figure.faces, mode="global")
>>> seg.num_clusters[0] >= 5
True
"""
from ._core import __version__
from .errors import InputError
from .io import MeshSequence, load_sequence, read_mesh
from .params import Params
from .pipeline import segment
from .segmentation import FrameMotion, Segmentation
from . import batch  # a callable package: rigidseg.batch(inputs, out, ...) runs a batch

__all__ = [
    "__version__", "InputError", "MeshSequence", "load_sequence", "read_mesh", "Params", "segment",
    "Segmentation", "FrameMotion", "batch",
]
