"""Reading mesh sequences: folders or globs of mesh files, or arrays in memory.

Frames are read lazily: a sequence object holds file names, and
:meth:`MeshSequence.iter_frames` reads ahead in a background thread (the C++ reader
releases the GIL), so reading overlaps the computation and only the frames of the
current window are in memory.
"""
from __future__ import annotations

import glob as _glob
import os
import re
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np

from .errors import InputError
from .params import parse_frames

MESH_EXTENSIONS = (".obj", ".ply", ".off", ".stl", ".om")

Mesh = Tuple[np.ndarray, np.ndarray]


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
    if not np.issubdtype(v.dtype, np.number):
        raise InputError(f"{where}: vertices must be numbers, dtype is {v.dtype}")
    v = np.ascontiguousarray(v, dtype=np.float64)
    if not np.isfinite(v).all():
        bad = int(np.flatnonzero(~np.isfinite(v).all(axis=1))[0])
        raise InputError(f"{where}: vertex {bad} has a NaN or infinite coordinate")
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3:
        raise InputError(
            f"{where}: faces should have shape (F, 3) (triangles), shape is {f.shape}; "
            "polygons must be triangulated"
        )
    if f.size and not np.issubdtype(f.dtype, np.integer):
        raise InputError(f"{where}: faces must be integer vertex indices, dtype is {f.dtype}")
    f = np.ascontiguousarray(f, dtype=np.int64)
    if f.size and (f.min() < 0 or f.max() >= v.shape[0]):
        raise InputError(
            f"{where}: face index out of range: faces use [{f.min()}, {f.max()}], "
            f"the mesh has {v.shape[0]} vertices"
        )
    return v, f


def read_mesh(path: Union[str, Path]) -> Mesh:
    """Read one mesh file with OpenMesh (OBJ, PLY, OFF, STL, OM); polygons are triangulated.

    Returns
    -------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    """
    from . import _core

    path = str(path)
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such file")
    if not path.lower().endswith(MESH_EXTENSIONS):
        raise InputError(f"{path}: unsupported mesh format (use {', '.join(MESH_EXTENSIONS)})")
    try:
        vertices, faces = _core.read_mesh(path)
    except RuntimeError as exc:
        raise InputError(str(exc)) from None
    if faces.shape[0] == 0:
        raise InputError(f"{path}: the file has no faces (a point cloud, or faces OpenMesh could not add)")
    return check_mesh(vertices, faces, path)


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
        return _Subsequence(self, picked)


class FileSequence(MeshSequence):
    """Frames stored as mesh files, in natural order of their names."""

    def __init__(self, paths: Sequence[Union[str, Path]], source: str):
        self.paths = [Path(p) for p in paths]
        self.source = source
        self.keys = [p.stem for p in self.paths]
        seen = {}
        for p in self.paths:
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


class _Subsequence(MeshSequence):
    def __init__(self, parent: MeshSequence, indices: List[int]):
        self.parent = parent
        self.indices = indices
        self.source = parent.source
        self.keys = [parent.keys[i] for i in indices]

    def read(self, index: int) -> Mesh:
        return self.parent.read(self.indices[index])

    def describe(self, index: int) -> str:
        return self.parent.describe(self.indices[index])


def load_sequence(
    source: Union[str, Path, np.ndarray, Sequence[Mesh], MeshSequence],
    faces: Optional[np.ndarray] = None,
    frames: Optional[Union[str, slice]] = None,
) -> MeshSequence:
    """Open a mesh sequence without reading its frames.

    Parameters
    ----------
    source : str, Path, ndarray or list of (vertices, faces)
        A folder of mesh files (OBJ/PLY/OFF/STL/OM, natural order of names), a glob
        pattern such as ``"capture/*.ply"``, a ``(frames, V, 3)`` array (with ``faces``),
        or a list of ``(vertices, faces)`` pairs.
    faces : (F, 3) int array, optional
        Faces shared by every frame of an array ``source``.
    frames : str or slice, optional
        ``START:STOP:STEP`` selection.

    Returns
    -------
    MeshSequence

    Examples
    --------
    >>> import numpy as np, rigidseg
    >>> V = np.random.default_rng(0).random((3, 4, 3))
    >>> seq = rigidseg.load_sequence(V, faces=np.array([[0, 1, 2], [0, 2, 3]]))
    >>> len(seq), seq.keys[0]
    (3, 'frame_00000')
    """
    from .readers import dispatch  # .npz/.npy/.pc2/.mdd/.gltf/.glb files, trimesh/Open3D meshes

    source = dispatch(source, faces=faces)
    if isinstance(source, MeshSequence):
        return source.select(frames)
    if isinstance(source, (str, Path)):
        seq = _open_path(str(source))
    elif isinstance(source, np.ndarray):
        if source.ndim != 3 or source.shape[2] != 3:
            raise InputError(f"vertices should have shape (frames, V, 3), shape is {source.shape}")
        if faces is None:
            raise InputError("a (frames, V, 3) vertex array needs faces=(F, 3)")
        if source.shape[0] == 0:
            raise InputError("the vertex array has no frames")
        seq = ArraySequence([(source[i], faces) for i in range(source.shape[0])])
    elif isinstance(source, (list, tuple)):
        if not source:
            raise InputError("the list of frames is empty")
        pairs = []
        for i, item in enumerate(source):
            if not (isinstance(item, (list, tuple)) and len(item) == 2):
                raise InputError(f"frame {i}: expected a (vertices, faces) pair")
            pairs.append((item[0], item[1]))
        seq = ArraySequence(pairs)
    else:
        raise InputError(f"cannot read a mesh sequence from {type(source).__name__}")
    return seq.select(frames)


def _open_path(text: str) -> MeshSequence:
    if any(ch in text for ch in "*?["):
        paths = [Path(p) for p in _glob.glob(text) if p.lower().endswith(MESH_EXTENSIONS)]
        if not paths:
            raise InputError(f"{text}: the pattern matches no mesh file ({', '.join(MESH_EXTENSIONS)})")
    else:
        path = Path(text)
        if not path.exists():
            raise InputError(f"{text}: no such file or folder")
        if path.is_file():
            raise InputError(f"{text}: is a file; give the folder of frames (or a glob pattern)")
        paths = [p for p in path.iterdir() if p.is_file() and p.name.lower().endswith(MESH_EXTENSIONS)]
        if not paths:
            raise InputError(f"{text}: the folder holds no mesh file ({', '.join(MESH_EXTENSIONS)})")
    paths.sort(key=lambda p: natural_key(p.name))
    return FileSequence(paths, source=os.path.abspath(text) if not any(c in text for c in "*?[") else text)
