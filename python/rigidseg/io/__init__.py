"""Reading mesh sequences: :func:`load_sequence` opens folders, globs, arrays and every
file format of this package (one module each: :mod:`~rigidseg.io.load` lists them).

Frames are read lazily: a sequence object holds file names, and
:meth:`MeshSequence.iter_frames` reads ahead in a background thread (the C++ reader
releases the GIL), so reading overlaps the computation and only the frames of the
current window are in memory.
"""
from .load import EXTENSIONS, dispatch, handles, load_sequence, open_input, sequence_for_result
from .sequences import (MAX_COORDINATE, MESH_EXTENSIONS, READABLE, ArraySequence, FileSequence, Mesh, MeshSequence,
                        NpzArchive, Subsequence, check_faces, check_mesh, check_real, natural_key, read_mesh)

__all__ = [
    "EXTENSIONS", "dispatch", "handles", "load_sequence", "open_input", "sequence_for_result", "MAX_COORDINATE",
    "MESH_EXTENSIONS", "READABLE", "ArraySequence", "FileSequence", "Mesh", "MeshSequence", "NpzArchive",
    "Subsequence", "check_faces", "check_mesh", "check_real", "natural_key", "read_mesh",
]
