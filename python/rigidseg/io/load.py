"""Opening any input as a :class:`~rigidseg.io.MeshSequence`: :func:`load_sequence`
(folders, globs, arrays, lists) and :func:`dispatch`, which it calls first for the file
formats of this package (one module each) and for trimesh/Open3D mesh objects.

Formats: ``.npz``/``.npy`` (:mod:`rigidseg.io.npz`), ``.pc2``/``.mdd``
(:mod:`rigidseg.io.pointcache`), glTF (:mod:`rigidseg.io.gltf`), DeformingThings4D
``.anime`` (:mod:`rigidseg.io.anime`), USD with ``usd-core`` (:mod:`rigidseg.io.usd`),
Alembic (``.abc``) and FBX (``.fbx``) through Blender (:mod:`rigidseg.blender`), and
trimesh/Open3D objects (:mod:`rigidseg.io.objects`).
"""
from __future__ import annotations

import glob as _glob
import os
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from ..errors import InputError
from .cached import FacesLike
from .gltf import read_gltf
from .npz import read_npy, read_npz
from .objects import from_mesh_objects, is_mesh_object
from .pointcache import read_mdd, read_pc2
from .sequences import MESH_EXTENSIONS, READABLE, ArraySequence, FileSequence, Mesh, MeshSequence, Subsequence, natural_key

#: File extensions handled by :func:`dispatch` (lower case); USD needs the ``usd`` extra, Alembic and FBX a Blender.
EXTENSIONS = (".npz", ".npy", ".pc2", ".mdd", ".gltf", ".glb", ".anime", ".usd", ".usda", ".usdc", ".usdz",
              ".abc", ".fbx")


def handles(source) -> bool:
    """True when :func:`dispatch` turns ``source`` into a sequence."""
    if isinstance(source, (str, Path)):
        return str(source).lower().endswith(EXTENSIONS) and not any(c in str(source) for c in "*?[")
    if is_mesh_object(source):
        return True
    if isinstance(source, (list, tuple)) and source and all(is_mesh_object(s) for s in source):
        return True
    return False


def dispatch(source, faces: FacesLike = None, fps: Optional[float] = None):
    """``source`` opened as a :class:`MeshSequence` when it is one of this module's
    formats (a file path, or a list of trimesh/Open3D meshes); otherwise ``source``
    unchanged.

    Parameters
    ----------
    source : str, Path, mesh object, list, ndarray or MeshSequence
    faces : (F, 3) int array or mesh file path, optional
        Faces for ``.npy``, ``.pc2`` and ``.mdd`` frames.
    fps : float, optional
        glTF, USD, Alembic, FBX: sample the animation at this rate instead of at its
        keyframes (glTF) or frames (the others).
    """
    if not handles(source):
        return source
    if not isinstance(source, (str, Path)):
        return from_mesh_objects(source)
    path = str(source)
    ext = os.path.splitext(path)[1].lower()
    if ext == ".npz":
        return read_npz(path, faces=faces)
    if ext == ".npy":
        return read_npy(path, faces=faces)
    if ext == ".pc2":
        return read_pc2(path, faces=faces)
    if ext == ".mdd":
        return read_mdd(path, faces=faces)
    if ext == ".anime":
        from .anime import read_anime  # DeformingThings4D

        return read_anime(path)
    if ext in (".usd", ".usda", ".usdc", ".usdz"):
        from .usd import read_usd

        return read_usd(path, fps=fps)
    if ext in (".abc", ".fbx"):
        from ..blender import read_blender_file

        return read_blender_file(path, fps=fps)
    return read_gltf(path, fps=fps)


def open_input(source, faces: FacesLike = None, fps: Optional[float] = None,
               frames=None) -> MeshSequence:
    """:func:`rigidseg.load_sequence` with this module's options (mesh file for the
    faces, glTF sampling rate)."""
    seq = dispatch(source, faces=faces, fps=fps)
    if isinstance(seq, MeshSequence):
        return seq.select(frames)
    if isinstance(faces, (str, Path)):
        raise InputError(f"{faces}: a mesh file for the faces is only used with .npy, .pc2 or .mdd input")
    return load_sequence(seq, faces=faces, frames=frames)


def sequence_for_result(seg, source=None, faces: FacesLike = None, fps: Optional[float] = None) -> MeshSequence:
    """The frames of a :class:`~rigidseg.Segmentation`, in its order.

    Opens ``source`` (default: the input recorded in the result) and picks the frames
    whose names are the result's (or all of them when the counts agree).
    """
    source = seg.source if source is None else source
    if isinstance(source, (str, Path)) and (not str(source) or str(source) == "<array>"):
        raise InputError("the result was computed from arrays and records no input: "
                         "give the frames with --input (Python: sequence=...)")
    seq = open_input(source, faces=faces, fps=fps)
    index = {k: i for i, k in enumerate(seq.keys)}
    if all(k in index for k in seg.keys):
        picks = [index[k] for k in seg.keys]
    elif len(seq) == len(seg.keys):
        picks = list(range(len(seq)))
    else:
        raise InputError(f"{seq.source}: has {len(seq)} frames whose names are not the result's "
                         f"{len(seg.keys)} frames ({seg.keys[0]} ...)")
    if picks == list(range(len(seq))):
        return seq
    return Subsequence(seq, picks)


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
            if path.name.lower().endswith(MESH_EXTENSIONS):
                raise InputError(f"{text}: one mesh file is one frame; give the folder of frames (or a glob pattern)")
            ext = path.suffix.lower() or "(no extension)"
            raise InputError(f"{text}: unsupported format {ext}; rigidseg reads: {READABLE}")
        paths = [p for p in path.iterdir() if p.is_file() and p.name.lower().endswith(MESH_EXTENSIONS)]
        if not paths:
            raise InputError(f"{text}: the folder holds no mesh file ({', '.join(MESH_EXTENSIONS)})")
    paths.sort(key=lambda p: natural_key(p.name))
    return FileSequence(paths, source=os.path.abspath(text) if not any(c in text for c in "*?[") else text)
