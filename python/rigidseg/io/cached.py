"""Frames held in one ``(frames, V, 3)`` array (possibly memory-mapped) with one face
list, and the checks the file readers share (:mod:`rigidseg.io.npz`,
:mod:`rigidseg.io.pointcache`, USD, Blender)."""
from __future__ import annotations

from pathlib import Path
from typing import Union

import numpy as np

from ..errors import InputError
from .sequences import MESH_EXTENSIONS, Mesh, MeshSequence, check_faces, check_mesh, check_real, read_mesh

PathLike = Union[str, Path]
FacesLike = Union[None, PathLike, np.ndarray]


class CachedSequence(MeshSequence):
    """Frames of a ``(frames, V, 3)`` array (possibly memory-mapped) sharing one face list."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, source: str, times=None):
        self.vertices = vertices
        self.faces = check_faces(faces, vertices.shape[1], source)
        self.source = source
        stem = Path(source).stem
        self.keys = [f"{stem}-{i:05d}" for i in range(vertices.shape[0])]
        self.times = None if times is None else np.asarray(times, dtype=np.float64)

    def read(self, index: int) -> Mesh:
        with np.errstate(invalid="ignore"):  # a signalling NaN in float32 data: check_mesh names it
            vertices = np.asarray(self.vertices[index], dtype=np.float64)
        return check_mesh(vertices, self.faces, self.describe(index))

    def describe(self, index: int) -> str:
        return f"{self.source} frame {index}"


def check_file(path: PathLike) -> Path:
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if not path.is_file():
        raise InputError(f"{path}: not a regular file")
    return path


def faces_for(path: Path, faces: FacesLike, num_vertices: int) -> np.ndarray:
    """Faces given as an array or a mesh file, or found in a mesh file of the same stem."""
    mesh_path = None
    if faces is None:
        found = [path.with_suffix(e) for e in MESH_EXTENSIONS if path.with_suffix(e).is_file()]
        found += [path.with_suffix(e.upper()) for e in MESH_EXTENSIONS if path.with_suffix(e.upper()).is_file()]
        if not found:
            raise InputError(f"{path}: holds no faces; give a mesh file with the same vertex order "
                             f"(faces=, --mesh) or put {path.stem}.obj beside it")
        mesh_path = found[0]
    elif isinstance(faces, (str, Path)):
        mesh_path = Path(faces)
    if mesh_path is not None:
        v, f = read_mesh(mesh_path)
        if v.shape[0] != num_vertices:
            raise InputError(f"{mesh_path}: has {v.shape[0]} vertices, {path} has {num_vertices} points "
                             "per frame; the mesh must be the cache's mesh, in the same vertex order")
        return f
    return check_faces(faces, num_vertices, str(path))


def check_frames_array(v: np.ndarray, where: str) -> None:
    if v.ndim != 3 or v.shape[2] != 3:
        raise InputError(f"{where}: vertices should have shape (frames, V, 3), shape is {v.shape}")
    if v.shape[0] == 0 or v.shape[1] == 0:
        raise InputError(f"{where}: no frames or no vertices (shape {v.shape})")
    check_real(v, f"{where}: vertices")
