"""DeformingThings4D ``.anime`` files: one animated triangle mesh per file.

The format (little-endian, as the data set's own reader reads it with ``np.fromfile``)::

    int32   nf, nv, nt                 frames, vertices, triangles
    float32 vert_data[nv][3]           frame 0's vertices
    int32   face_data[nt][3]           triangles (0-based), shared by every frame
    float32 offset_data[nf - 1][nv][3] frame k > 0 is vert_data + offset_data[k - 1]

Every count is checked against the file size before anything is allocated, so a
truncated or foreign file is a one-line :class:`~rigidseg.errors.InputError`. The offsets
are memory-mapped: a frame is read when it is asked for.

Examples
--------
>>> import numpy as np, os, tempfile
>>> from rigidseg.io.anime import read_anime, write_anime
>>> rest = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
>>> path = write_anime(os.path.join(tempfile.mkdtemp(), "tri.anime"),
...                    np.stack([rest, rest + 1]), np.array([[0, 1, 2]]))
>>> seq = read_anime(path)
>>> len(seq), seq.keys[1], seq.read(1)[0][0].tolist()
(2, 'tri-00001', [1.0, 1.0, 1.0])
"""
from __future__ import annotations

from pathlib import Path
from typing import Tuple, Union

import numpy as np

from ..errors import InputError
from .sequences import Mesh, MeshSequence, check_mesh

PathLike = Union[str, Path]
HEADER_BYTES = 12


class AnimeSequence(MeshSequence):
    """The frames of one ``.anime`` file (frame 0 in memory, the offsets memory-mapped).

    Attributes
    ----------
    rest : (nv, 3) float32
        Frame 0's vertices.
    faces : (nt, 3) int64
    offsets : (nf - 1, nv, 3) float32 memmap
        Frame ``k > 0`` is ``rest + offsets[k - 1]``.
    """

    def __init__(self, rest: np.ndarray, faces: np.ndarray, offsets: np.ndarray, source: str):
        self.rest = rest
        self.faces = faces
        self.offsets = offsets
        self.source = source
        stem = Path(source).stem
        self.keys = [f"{stem}-{i:05d}" for i in range(offsets.shape[0] + 1)]

    def read(self, index: int) -> Mesh:
        vertices = self.rest if index == 0 else self.rest + self.offsets[index - 1]
        return check_mesh(vertices.astype(np.float64), self.faces, self.describe(index))

    def describe(self, index: int) -> str:
        return f"{self.source} frame {index}"


def anime_header(path: PathLike) -> Tuple[int, int, int]:
    """``(frames, vertices, triangles)`` of an ``.anime`` file, checked against its size.

    Raises
    ------
    InputError
        The file is missing, shorter than its header, gives a count below its minimum
        (1 frame, 3 vertices, 1 triangle) or does not have the size its counts imply.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    size = path.stat().st_size
    if size < HEADER_BYTES:
        raise InputError(f"{path}: not a DeformingThings4D .anime file ({size} bytes, shorter than its "
                         f"{HEADER_BYTES}-byte header)")
    with open(path, "rb") as fh:
        nf, nv, nt = (int(x) for x in np.frombuffer(fh.read(HEADER_BYTES), dtype="<i4"))
    if nf < 1 or nv < 3 or nt < 1:
        raise InputError(f"{path}: not a DeformingThings4D .anime file: the header gives {nf} frames, "
                         f"{nv} vertices and {nt} triangles")
    # Python integers: no overflow however large the header's counts are
    need = HEADER_BYTES + 12 * nv + 12 * nt + 12 * (nf - 1) * nv
    if size != need:
        what = "truncated" if size < need else "longer than its header says"
        raise InputError(f"{path}: {what}: the header gives {nf} frames of {nv} vertices and {nt} "
                         f"triangles ({need} bytes), the file has {size}")
    return nf, nv, nt


def read_anime(path: PathLike) -> AnimeSequence:
    """Open a DeformingThings4D ``.anime`` file as a mesh sequence.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    AnimeSequence
        Frame keys are ``STEM-00000``, ``STEM-00001``, ...

    Raises
    ------
    InputError
        One line naming the file: a bad header or size (:func:`anime_header`), a face
        index outside ``[0, nv)``, or a NaN/infinite coordinate in frame 0.
    """
    path = Path(path)
    nf, nv, nt = anime_header(path)
    rest = np.fromfile(path, dtype="<f4", count=3 * nv, offset=HEADER_BYTES).reshape(nv, 3)
    faces = np.fromfile(path, dtype="<i4", count=3 * nt, offset=HEADER_BYTES + 12 * nv).reshape(nt, 3)
    lo, hi = int(faces.min()), int(faces.max())
    if lo < 0 or hi >= nv:
        raise InputError(f"{path}: face index out of range: the triangles use [{lo}, {hi}], "
                         f"the mesh has {nv} vertices")
    if not np.isfinite(rest).all():
        bad = int(np.flatnonzero(~np.isfinite(rest).all(axis=1))[0])
        raise InputError(f"{path}: frame 0 vertex {bad} has a NaN or infinite coordinate")
    offsets = np.memmap(path, dtype="<f4", mode="r", offset=HEADER_BYTES + 12 * (nv + nt),
                        shape=(nf - 1, nv, 3)) if nf > 1 else np.zeros((0, nv, 3), np.float32)
    return AnimeSequence(rest, faces.astype(np.int64), offsets, str(path.resolve()))


def write_anime(path: PathLike, vertices: np.ndarray, faces: np.ndarray) -> Path:
    """Write ``(frames, V, 3)`` vertices and ``(F, 3)`` faces as an ``.anime`` file.

    Coordinates are stored as float32 (frame 0, then each frame's offset from it), so
    reading gives the float32 values back, up to the rounding of the offsets.
    Written under a temporary name and renamed (:func:`rigidseg.atomic.atomic_file`).
    """
    from ..atomic import atomic_file

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 3 or v.shape[2] != 3 or v.shape[0] < 1:
        raise InputError(f"vertices should have shape (frames, V, 3), shape is {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3:
        raise InputError(f"faces should have shape (F, 3), shape is {f.shape}")
    rest = v[0].astype("<f4")
    with atomic_file(path) as fh:
        fh.write(np.array([v.shape[0], v.shape[1], f.shape[0]], dtype="<i4").tobytes())
        fh.write(rest.tobytes())
        fh.write(f.astype("<i4").tobytes())
        fh.write((v[1:] - rest.astype(np.float64)).astype("<f4").tobytes())
    return Path(path)
