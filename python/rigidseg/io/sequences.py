"""Mesh sequences (folders or globs of mesh files, arrays in memory, frame selections),
single mesh files, and the checks every reader applies.

Frames are read lazily: a sequence object holds file names, and
:meth:`MeshSequence.iter_frames` reads ahead in a background thread (the C++ reader
releases the GIL), so reading overlaps the computation and only the frames of the
current window are in memory.
"""
from __future__ import annotations

import os
import re
import zipfile
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np

from ..errors import InputError
from ..params import parse_frames

MESH_EXTENSIONS = (".obj", ".ply", ".off", ".stl", ".om")

#: What rigidseg reads, as the error for an unknown file type lists it.
READABLE = ("a folder or glob of .obj/.ply/.off/.stl/.om frames, .npz, .npy, .pc2, .mdd, .gltf/.glb, .anime, "
            ".usd/.usda/.usdc/.usdz (extra 'usd'), .abc and .fbx (Blender)")

Mesh = Tuple[np.ndarray, np.ndarray]

#: Largest coordinate magnitude accepted: the motion fits square coordinates and sum the
#: squares, which must stay far from float64's 1.8e308.
MAX_COORDINATE = 1e100


def natural_key(name: str) -> list:
    """Sort key that orders ``frame2`` before ``frame10``."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def check_mesh(vertices: np.ndarray, faces: np.ndarray, where: str) -> Mesh:
    """Validate one frame; return float64 (V, 3) vertices and int64 (F, 3) faces.

    Raises :class:`InputError` naming ``where`` (a file or frame) and what is wrong.
    """
    v = np.asarray(vertices)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"{where}: vertices should have shape (V, 3), shape is {v.shape}")
    if v.shape[0] == 0:
        raise InputError(f"{where}: the mesh has no vertices")
    check_real(v, f"{where}: vertices")
    v = np.ascontiguousarray(v, dtype=np.float64)
    largest = float(np.abs(v).max())  # NaN if any coordinate is NaN: one pass for the usual case
    if largest <= MAX_COORDINATE:
        return v, check_faces(faces, v.shape[0], where)
    if not np.isfinite(v).all():
        bad = int(np.flatnonzero(~np.isfinite(v).all(axis=1))[0])
        raise InputError(f"{where}: vertex {bad} has a NaN or infinite coordinate")
    big = np.abs(v).max(axis=1)
    if big.max() > MAX_COORDINATE:
        bad = int(np.argmax(big))
        raise InputError(f"{where}: vertex {bad} has a coordinate of {big[bad]:.3g}, beyond the "
                         f"{MAX_COORDINATE:.0e} rigidseg computes with (squared distances would overflow); "
                         "rescale the mesh")
    return v, check_faces(faces, v.shape[0], where)


def check_real(array: np.ndarray, what: str) -> None:
    """Refuse arrays that are not real numbers (bool, complex, strings, objects)."""
    if not (np.issubdtype(array.dtype, np.integer) or np.issubdtype(array.dtype, np.floating)):
        raise InputError(f"{what} must be real numbers, dtype is {array.dtype}")


def check_faces(faces: np.ndarray, num_vertices: int, where: str) -> np.ndarray:
    """Validate triangles ``(F, 3)`` of integer indices in ``[0, num_vertices)``; int64 copy."""
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3:
        raise InputError(
            f"{where}: faces should have shape (F, 3) (triangles), shape is {f.shape}; "
            "polygons must be triangulated"
        )
    if f.size and not np.issubdtype(f.dtype, np.integer):
        raise InputError(f"{where}: faces must be integer vertex indices, dtype is {f.dtype}")
    if f.size and (f.min() < 0 or f.max() >= num_vertices):
        raise InputError(
            f"{where}: face index out of range: faces use [{f.min()}, {f.max()}], "
            f"the mesh has {num_vertices} vertices"
        )
    return np.ascontiguousarray(f, dtype=np.int64)


def read_mesh(path: Union[str, Path]) -> Mesh:
    """Read one mesh file (OBJ, PLY, OFF natively; STL, OM with OpenMesh); polygons are
    triangulated.

    Every vertex of the file is kept, in the file's order (one per OBJ ``v`` line, OFF or
    PLY vertex record), with float64 coordinates. A malformed file (a face index out of
    range, a header count the file does not hold, ...) raises :class:`InputError` naming
    the file and line.

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    """
    from .. import _core

    path = str(path)
    if not os.path.exists(path):
        raise InputError(f"{path}: no such file")
    if not os.path.isfile(path):
        raise InputError(f"{path}: not a regular file")
    if not path.lower().endswith(MESH_EXTENSIONS):
        raise InputError(f"{path}: unsupported mesh format (use {', '.join(MESH_EXTENSIONS)})")
    try:
        vertices, faces = _core.read_mesh(os.fsencode(path))
    except _core.MeshReadError as exc:
        raise InputError(f"{path}: {exc}") from None
    if faces.shape[0] == 0:
        raise InputError(f"{path}: the file has no faces (a point cloud?)")
    return check_mesh(vertices, faces, path)


class NpzArchive:
    """An ``.npz`` file opened for checked reading: object (pickled) arrays are refused,
    a member whose header declares more data than the archive holds is refused before
    anything is allocated, and every problem is an :class:`InputError` naming the file.

    Examples
    --------
    >>> import numpy as np, os, tempfile
    >>> path = os.path.join(tempfile.mkdtemp(), "a.npz")
    >>> np.savez(path, x=np.arange(3))
    >>> with NpzArchive(path) as z:
    ...     z.files, z["x"].tolist()
    (['x'], [0, 1, 2])
    """

    def __init__(self, path: Union[str, Path], what: str = ".npz file"):
        self.path = Path(path)
        self.what = what
        if not self.path.is_file():
            raise InputError(f"{self.path}: no such file")
        try:
            self._zip = zipfile.ZipFile(self.path)
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
            raise InputError(f"{self.path}: not a readable {what} ({exc})") from None
        self._members = {(n[:-4] if n.endswith(".npy") else n): n for n in self._zip.namelist()}
        self.files = list(self._members)

    def __enter__(self) -> "NpzArchive":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._zip.close()

    def __contains__(self, key: str) -> bool:
        return key in self._members

    def header(self, key: str) -> Tuple[Tuple[int, ...], np.dtype]:
        """Shape and dtype of member ``key``, checked against the archive, without its data."""
        if key not in self._members:
            raise InputError(f"{self.path}: no array {key!r}")
        info = self._zip.getinfo(self._members[key])
        try:
            with self._zip.open(info) as fh:
                version = np.lib.format.read_magic(fh)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
                else:
                    shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
                offset = fh.tell()
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error, SyntaxError) as exc:
            raise InputError(f"{self.path}: {key!r} is not a readable array ({exc})") from None
        if dtype.hasobject:
            raise InputError(f"{self.path}: {key!r} is an object array, which rigidseg does not load "
                             "(unpickling can run code)")
        declared = int(np.prod(shape, dtype=object)) * dtype.itemsize
        if declared != info.file_size - offset:
            raise InputError(f"{self.path}: {key!r} is truncated or corrupt: its header declares "
                             f"{declared} bytes of data, the archive holds {info.file_size - offset}")
        return tuple(shape), dtype

    def __getitem__(self, key: str) -> np.ndarray:
        self.header(key)
        try:
            with self._zip.open(self._members[key]) as fh:
                return np.lib.format.read_array(fh, allow_pickle=False)
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
            raise InputError(f"{self.path}: {key!r} is not a readable array ({exc})") from None


class MeshSequence:
    """A sequence of triangle meshes, one per frame, read on demand.

    Attributes
    ----------
    keys : list of str
        One name per frame: the file stem for folder input, ``frame_00000`` otherwise.
    source : str
        Where the frames come from (a path, or ``"<array>"``).
    """

    keys: List[str]
    source: str

    def __len__(self) -> int:
        return len(self.keys)

    def read(self, index: int) -> Mesh:
        """Vertices (V, 3) float64 and faces (F, 3) int64 of frame ``index``."""
        raise NotImplementedError

    def describe(self, index: int) -> str:
        """How errors name frame ``index`` (its file, or its number)."""
        return f"frame {index} ({self.keys[index]})"

    def iter_frames(self, prefetch: int = 2) -> Iterator[Mesh]:
        """Yield the frames in order, reading up to ``prefetch`` frames ahead in a thread."""
        if prefetch <= 0:
            for i in range(len(self)):
                yield self.read(i)
            return
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="rigidseg-read") as pool:
            pending = [pool.submit(self.read, i) for i in range(min(prefetch, len(self)))]
            for i in range(len(self)):
                mesh = pending.pop(0).result()
                nxt = i + len(pending) + 1
                if nxt < len(self):
                    pending.append(pool.submit(self.read, nxt))
                yield mesh

    def select(self, frames: Optional[Union[str, slice]]) -> "MeshSequence":
        """The sub-sequence ``frames`` (``START:STOP:STEP`` or a slice)."""
        if frames is None:
            return self
        sl = parse_frames(frames) if isinstance(frames, str) else frames
        picked = list(range(len(self)))[sl]
        if not picked:
            raise InputError(f"frames {frames!r} selects no frame of the {len(self)} in {self.source}")
        return Subsequence(self, picked)


class FileSequence(MeshSequence):
    """Frames stored as mesh files, in natural order of their names."""

    def __init__(self, paths: Sequence[Union[str, Path]], source: str):
        self.paths = [Path(p) for p in paths]
        self.source = source
        self.keys = [p.stem for p in self.paths]
        seen = {}
        for p in self.paths:
            try:
                p.stem.encode("utf-8")
            except UnicodeEncodeError:
                raise InputError(f"{source}: the file name {p.name.encode('utf-8', 'surrogateescape')!r} is "
                                 "not valid UTF-8; frame names are stored in the result: rename it") from None
            if p.stem in seen:
                raise InputError(
                    f"{source}: two frames share the name '{p.stem}' ({seen[p.stem].name} and {p.name}); "
                    "frame names must be unique"
                )
            seen[p.stem] = p

    def read(self, index: int) -> Mesh:
        return read_mesh(self.paths[index])

    def describe(self, index: int) -> str:
        return str(self.paths[index])


class ArraySequence(MeshSequence):
    """Frames held in memory: a (frames, V, 3) array with shared faces, or (V, F) pairs."""

    def __init__(self, frames: List[Mesh], source: str = "<array>"):
        self.frames = frames
        self.source = source
        self.keys = [f"frame_{i:05d}" for i in range(len(frames))]

    def read(self, index: int) -> Mesh:
        v, f = self.frames[index]
        return check_mesh(v, f, self.describe(index))


class Subsequence(MeshSequence):
    """The frames ``indices`` of ``parent``, in that order."""

    def __init__(self, parent: MeshSequence, indices: List[int]):
        self.parent = parent
        self.indices = indices
        self.source = parent.source
        self.keys = [parent.keys[i] for i in indices]

    def read(self, index: int) -> Mesh:
        return self.parent.read(self.indices[index])

    def describe(self, index: int) -> str:
        return self.parent.describe(self.indices[index])
