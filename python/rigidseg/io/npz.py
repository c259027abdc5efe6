"""NumPy files: ``.npz`` with ``vertices`` ``(frames, V, 3)`` and ``faces`` ``(F, 3)``
(``frames``/``positions`` and ``triangles`` are accepted as names too), and ``.npy``, one
``(frames, V, 3)`` array, memory-mapped, with the faces from a mesh file or array
(``faces=``), or from a mesh file of the same stem beside it.

Examples
--------
>>> import numpy as np, os, tempfile
>>> from rigidseg.io.npz import read_npz
>>> path = os.path.join(tempfile.mkdtemp(), "frames.npz")
>>> V = np.random.default_rng(0).random((4, 3, 3))
>>> np.savez(path, vertices=V, faces=np.array([[0, 1, 2]]))
>>> seq = read_npz(path)
>>> len(seq), seq.read(2)[0].shape
(4, (3, 3))
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from .cached import CachedSequence, FacesLike, PathLike, check_file, check_frames_array, faces_for
from .sequences import NpzArchive, check_faces


def read_npz(path: PathLike, faces: FacesLike = None) -> CachedSequence:
    """Frames of a ``.npz`` holding ``vertices`` ``(frames, V, 3)`` and ``faces`` ``(F, 3)``.

    Parameters
    ----------
    path : str or Path
    faces : array or mesh file, optional
        Used when the file holds no ``faces`` array.
    """
    path = check_file(path)
    with NpzArchive(path) as z:
        names = set(z.files)
        vname = next((n for n in ("vertices", "frames", "positions") if n in names), None)
        if vname is None:
            raise InputError(f"{path}: no 'vertices' array (frames, V, 3); it holds {', '.join(sorted(names)) or 'nothing'}")
        vertices = z[vname]
        fname = next((n for n in ("faces", "triangles") if n in names), None)
        stored_faces = z[fname] if fname else None
    check_frames_array(vertices, str(path))
    if stored_faces is not None and faces is None:
        f = check_faces(stored_faces, vertices.shape[1], f"{path}: {fname}")
    else:
        f = faces_for(path, faces, vertices.shape[1])
    return CachedSequence(vertices, f, str(path.resolve()))


def read_npy(path: PathLike, faces: FacesLike = None) -> CachedSequence:
    """Frames of a ``.npy`` ``(frames, V, 3)`` array (memory-mapped: read on demand)."""
    path = check_file(path)
    try:
        vertices = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError, EOFError, OverflowError) as exc:
        raise InputError(f"{path}: not a readable .npy file ({exc})") from None
    check_frames_array(vertices, str(path))
    return CachedSequence(vertices, faces_for(path, faces, vertices.shape[1]), str(path.resolve()))
