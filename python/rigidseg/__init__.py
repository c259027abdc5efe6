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
import os as _os

# Idle OpenMP threads sleep unless the user chose a policy: spinning between the many
# short parallel regions takes a core from the Python thread on a loaded machine.
# libgomp reads the variable once, when _core loads it; the environment is then restored.
_user_policy = _os.environ.get("OMP_WAIT_POLICY")
if _user_policy is None:
    _os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
try:
    from ._core import __version__
finally:
    if _user_policy is None:
        _os.environ.pop("OMP_WAIT_POLICY", None)
    del _os, _user_policy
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
