"""Moved to :mod:`rigidseg.io` (one module per format); this old path goes in the next release."""
import warnings

from .io.cached import CachedSequence
from .io.gltf import GltfFile, GltfSequence, quat_to_matrix, read_gltf
from .io.load import EXTENSIONS, dispatch, handles, open_input, sequence_for_result
from .io.npz import read_npy, read_npz
from .io.objects import from_mesh_objects, mesh_arrays
from .io.pointcache import read_mdd, read_pc2

__all__ = ["CachedSequence", "GltfFile", "GltfSequence", "quat_to_matrix", "read_gltf", "EXTENSIONS", "dispatch",
           "handles", "open_input", "sequence_for_result", "read_npy", "read_npz", "from_mesh_objects", "mesh_arrays",
           "read_mdd", "read_pc2"]

warnings.warn("rigidseg.readers has moved to rigidseg.io (rigidseg.io.gltf, .npz, .pointcache, .objects, .load); "
              "the old path goes in the next release", DeprecationWarning, stacklevel=2)
