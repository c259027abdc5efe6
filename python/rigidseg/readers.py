"""Readers for the animated-mesh formats users already have.

Every reader returns a :class:`rigidseg.io.MeshSequence`, so anything that reads a
folder of OBJ files reads these too:

* ``.npz``: arrays ``vertices`` ``(frames, V, 3)`` and ``faces`` ``(F, 3)``
  (``frames``/``positions`` and ``triangles`` are accepted as names too);
* ``.npy``: one ``(frames, V, 3)`` array, memory-mapped, with the faces from a mesh file
  or array (``faces=``), or from a mesh file of the same stem beside it;
* Blender point caches, ``.pc2`` (little-endian, ``POINTCACHE2`` header) and ``.mdd``
  (big-endian, LightWave/Blender), with the faces from one mesh file whose vertex order
  is the cache's (``faces=`` or a mesh file of the same stem beside it);
* glTF 2.0 (``.gltf``/``.glb``) whose animation drives morph targets and/or a skin: the
  vertices are evaluated at the animation's keyframe times, or at ``fps`` frames per
  second (all triangle primitives of the default scene, in world space);
* USD (``.usd/.usda/.usdc/.usdz``) with ``usd-core`` (:mod:`rigidseg.usd`), Alembic
  (``.abc``) and FBX (``.fbx``) through Blender (:mod:`rigidseg.blender`);
* trimesh ``Trimesh`` and Open3D ``TriangleMesh`` objects, as a list of frames
  (:func:`from_mesh_objects`).

:func:`dispatch` is what :func:`rigidseg.load_sequence` calls first: it turns the sources
above into a sequence and leaves every other source unchanged.

Examples
--------
>>> import numpy as np, os, tempfile
>>> from rigidseg.readers import read_npz
>>> path = os.path.join(tempfile.mkdtemp(), "frames.npz")
>>> V = np.random.default_rng(0).random((4, 3, 3))
>>> np.savez(path, vertices=V, faces=np.array([[0, 1, 2]]))
>>> seq = read_npz(path)
>>> len(seq), seq.read(2)[0].shape
(4, (3, 3))
"""
from __future__ import annotations

import base64
import contextlib
import json
import os
import re
import struct
from pathlib import Path
from typing import Dict, List, Optional, Union

import numpy as np

from .errors import InputError
from .io import (MESH_EXTENSIONS, ArraySequence, Mesh, MeshSequence, NpzArchive, check_faces, check_mesh,
                 check_real, read_mesh)

PathLike = Union[str, Path]
FacesLike = Union[None, PathLike, np.ndarray]

#: File extensions handled here (lower case); USD needs the ``usd`` extra, Alembic and FBX a Blender.
EXTENSIONS = (".npz", ".npy", ".pc2", ".mdd", ".gltf", ".glb", ".anime", ".usd", ".usda", ".usdc", ".usdz",
              ".abc", ".fbx")


# --------------------------------------------------------------------------- dispatch
def handles(source) -> bool:
    """True when :func:`dispatch` turns ``source`` into a sequence."""
    if isinstance(source, (str, Path)):
        return str(source).lower().endswith(EXTENSIONS) and not any(c in str(source) for c in "*?[")
    if _is_mesh_object(source):
        return True
    if isinstance(source, (list, tuple)) and source and all(_is_mesh_object(s) for s in source):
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
        from .blender import read_blender_file

        return read_blender_file(path, fps=fps)
    return read_gltf(path, fps=fps)


def open_input(source, faces: FacesLike = None, fps: Optional[float] = None,
               frames=None) -> MeshSequence:
    """:func:`rigidseg.load_sequence` with this module's options (mesh file for the
    faces, glTF sampling rate)."""
    from .io import load_sequence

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
    from .io import _Subsequence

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
    return _Subsequence(seq, picks)


# --------------------------------------------------------------------------- arrays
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


def _check_file(path: PathLike) -> Path:
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if not path.is_file():
        raise InputError(f"{path}: not a regular file")
    return path


def _faces_for(path: Path, faces: FacesLike, num_vertices: int) -> np.ndarray:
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


def _check_frames_array(v: np.ndarray, where: str) -> None:
    if v.ndim != 3 or v.shape[2] != 3:
        raise InputError(f"{where}: vertices should have shape (frames, V, 3), shape is {v.shape}")
    if v.shape[0] == 0 or v.shape[1] == 0:
        raise InputError(f"{where}: no frames or no vertices (shape {v.shape})")
    check_real(v, f"{where}: vertices")


def read_npz(path: PathLike, faces: FacesLike = None) -> CachedSequence:
    """Frames of a ``.npz`` holding ``vertices`` ``(frames, V, 3)`` and ``faces`` ``(F, 3)``.

    Parameters
    ----------
    path : str or Path
    faces : array or mesh file, optional
        Used when the file holds no ``faces`` array.
    """
    path = _check_file(path)
    with NpzArchive(path) as z:
        names = set(z.files)
        vname = next((n for n in ("vertices", "frames", "positions") if n in names), None)
        if vname is None:
            raise InputError(f"{path}: no 'vertices' array (frames, V, 3); it holds {', '.join(sorted(names)) or 'nothing'}")
        vertices = z[vname]
        fname = next((n for n in ("faces", "triangles") if n in names), None)
        stored_faces = z[fname] if fname else None
    _check_frames_array(vertices, str(path))
    if stored_faces is not None and faces is None:
        f = check_faces(stored_faces, vertices.shape[1], f"{path}: {fname}")
    else:
        f = _faces_for(path, faces, vertices.shape[1])
    return CachedSequence(vertices, f, str(path.resolve()))


def read_npy(path: PathLike, faces: FacesLike = None) -> CachedSequence:
    """Frames of a ``.npy`` ``(frames, V, 3)`` array (memory-mapped: read on demand)."""
    path = _check_file(path)
    try:
        vertices = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError, EOFError, OverflowError) as exc:
        raise InputError(f"{path}: not a readable .npy file ({exc})") from None
    _check_frames_array(vertices, str(path))
    return CachedSequence(vertices, _faces_for(path, faces, vertices.shape[1]), str(path.resolve()))


# --------------------------------------------------------------------------- point caches
PC2_SIGNATURE = b"POINTCACHE2\0"


def read_pc2(path: PathLike, faces: FacesLike = None) -> CachedSequence:
    """Frames of a Blender/3ds Max PC2 point cache, with the faces of a mesh file.

    The format: a 32-byte little-endian header (``char[12] "POINTCACHE2\\0"``,
    ``int32 version = 1``, ``int32 points``, ``float32 start frame``,
    ``float32 sample rate``, ``int32 samples``), then ``samples x points x 3``
    float32 coordinates. ``times`` holds ``start + i * rate`` (in frames).
    """
    path = _check_file(path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        header = fh.read(32)
    if len(header) < 32 or header[:12] != PC2_SIGNATURE:
        raise InputError(f"{path}: not a PC2 point cache (no 'POINTCACHE2' signature)")
    version, points, start, rate, samples = struct.unpack("<iiffi", header[12:32])
    if version != 1:
        raise InputError(f"{path}: PC2 version {version}, only version 1 is supported")
    if points <= 0 or samples <= 0:
        raise InputError(f"{path}: the header gives {points} points and {samples} samples")
    need = 32 + 12 * points * samples
    if size < need:
        raise InputError(f"{path}: truncated: the header gives {samples} samples of {points} points "
                         f"({need} bytes), the file has {size}")
    vertices = np.memmap(path, dtype="<f4", mode="r", offset=32, shape=(samples, points, 3))
    times = start + rate * np.arange(samples)
    return CachedSequence(vertices, _faces_for(path, faces, points), str(path.resolve()), times=times)


def read_mdd(path: PathLike, faces: FacesLike = None) -> CachedSequence:
    """Frames of an MDD point cache (LightWave, Blender), with the faces of a mesh file.

    The format, big-endian: ``int32 frames``, ``int32 points``, ``float32 times[frames]``
    (seconds), then ``frames x points x 3`` float32 coordinates.
    """
    path = _check_file(path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        header = fh.read(8)
    if len(header) < 8:
        raise InputError(f"{path}: not an MDD point cache (shorter than its 8-byte header)")
    frames, points = struct.unpack(">ii", header)
    need = 8 + 4 * frames + 12 * frames * points if frames > 0 and points > 0 else -1
    if frames <= 0 or points <= 0 or size != need:
        raise InputError(f"{path}: not an MDD point cache: the header gives {frames} frames of {points} "
                         f"points ({need} bytes), the file has {size} bytes")
    times = np.fromfile(path, dtype=">f4", count=frames, offset=8).astype(np.float64)
    vertices = np.memmap(path, dtype=">f4", mode="r", offset=8 + 4 * frames, shape=(frames, points, 3))
    return CachedSequence(vertices, _faces_for(path, faces, points), str(path.resolve()), times=times)


# --------------------------------------------------------------------------- mesh objects
def _is_mesh_object(obj) -> bool:
    if isinstance(obj, (np.ndarray, str, Path, list, tuple, dict)) or isinstance(obj, MeshSequence):
        return False
    return hasattr(obj, "vertices") and (hasattr(obj, "faces") or hasattr(obj, "triangles"))


def mesh_arrays(obj, where: str = "mesh") -> Mesh:
    """Vertices and faces of a trimesh ``Trimesh`` or an Open3D ``TriangleMesh``."""
    if not _is_mesh_object(obj):
        raise InputError(f"{where}: {type(obj).__name__} is not a trimesh or Open3D triangle mesh")
    faces = obj.triangles if hasattr(obj, "triangles") and not hasattr(obj, "faces") else obj.faces
    return check_mesh(np.asarray(obj.vertices), np.asarray(faces), where)


def from_mesh_objects(meshes) -> ArraySequence:
    """A sequence from a list of trimesh/Open3D meshes, one per frame.

    Examples
    --------
    >>> import trimesh
    >>> from rigidseg.readers import from_mesh_objects
    >>> box = trimesh.creation.box()
    >>> seq = from_mesh_objects([box, box.copy().apply_translation([1, 0, 0])])
    >>> len(seq), float(seq.read(1)[0][:, 0].min())
    (2, 0.5)
    """
    if _is_mesh_object(meshes):
        raise InputError("one mesh is not a sequence: give a list with one mesh per frame")
    if not meshes:
        raise InputError("the list of meshes is empty")
    pairs = [mesh_arrays(m, f"frame {i}") for i, m in enumerate(meshes)]
    kind = type(meshes[0])
    return ArraySequence(pairs, source=f"<{kind.__module__.split('.')[0]}.{kind.__name__} list>")


# --------------------------------------------------------------------------- glTF
_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_NORM = {np.int8: 127.0, np.uint8: 255.0, np.int16: 32767.0, np.uint16: 65535.0}
_TRS_SIZE = {"translation": 3, "rotation": 4, "scale": 3}
#: Most frames a glTF animation is sampled into (``fps=`` times its duration).
MAX_GLTF_FRAMES = 1_000_000


@contextlib.contextmanager
def _gltf_errors(path):
    """A glTF document is arbitrary JSON: whatever structural fault the explicit checks do
    not name becomes a one-line InputError naming the file, never a traceback."""
    try:
        yield
    except InputError:
        raise
    except (KeyError, IndexError, TypeError, ValueError, AttributeError, ZeroDivisionError, OverflowError) as exc:
        raise InputError(f"{path}: malformed glTF ({type(exc).__name__}: {exc})") from None


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


class GltfFile:
    """A parsed glTF 2.0 file (``.gltf`` with external or data-URI buffers, or ``.glb``)
    with accessor decoding and node/animation evaluation.

    Every index, count and length of the document is checked before it is used: a
    reference to an item that does not exist, a node hierarchy with a cycle, an accessor
    reaching past its data, or a buffer ``uri`` that is not a ``data:`` URI or a relative
    path inside the file's folder raises :class:`InputError` naming the file.
    """

    def __init__(self, path: PathLike):
        self.path = _check_file(path)
        data = self.path.read_bytes()
        self.size = len(data)
        self.bin: Optional[bytes] = None
        if data[:4] == b"glTF":
            self.doc = self._parse_glb(data)
        else:
            try:
                self.doc = json.loads(data.decode("utf-8"))
            except (UnicodeDecodeError, ValueError, RecursionError) as exc:
                raise InputError(f"{self.path}: neither a GLB file nor glTF JSON ({exc})") from None
        asset = self.doc.get("asset") if isinstance(self.doc, dict) else None
        if not isinstance(asset, dict) or not str(asset.get("version", "")).startswith("2"):
            raise InputError(f"{self.path}: not a glTF 2.0 file (asset.version is not 2.x)")
        self._buffers: Dict[int, bytes] = {}
        self._accessors: Dict[int, np.ndarray] = {}
        self._budget: Optional[int] = None
        self.parent = self._check_nodes()

    def _parse_glb(self, data: bytes) -> dict:
        if len(data) < 20:
            raise InputError(f"{self.path}: truncated GLB header")
        _, version, length = struct.unpack("<4sII", data[:12])
        if version != 2:
            raise InputError(f"{self.path}: GLB version {version}, only 2 is supported")
        if length > len(data):
            raise InputError(f"{self.path}: truncated GLB: the header gives {length} bytes, the file has {len(data)}")
        offset, doc = 12, None
        while offset + 8 <= length:
            clen, ctype = struct.unpack("<II", data[offset:offset + 8])
            if offset + 8 + clen > length:
                raise InputError(f"{self.path}: truncated GLB: a chunk of {clen} bytes reaches past the end")
            chunk = data[offset + 8:offset + 8 + clen]
            if ctype == 0x4E4F534A:  # JSON
                try:
                    doc = json.loads(chunk.decode("utf-8"))
                except (UnicodeDecodeError, ValueError, RecursionError) as exc:
                    raise InputError(f"{self.path}: the GLB JSON chunk is not valid JSON ({exc})") from None
            elif ctype == 0x004E4942 and self.bin is None:  # BIN
                self.bin = chunk
            offset += 8 + clen + (-clen % 4)
        if doc is None:
            raise InputError(f"{self.path}: the GLB file has no JSON chunk")
        return doc

    # -- document structure
    def items(self, kind: str) -> list:
        """The top-level array ``kind`` (``"nodes"``, ``"accessors"``, ...), checked to be a list."""
        value = self.doc.get(kind, [])
        if not isinstance(value, list):
            raise InputError(f"{self.path}: '{kind}' must be an array")
        return value

    def item(self, kind: str, index, what: str) -> dict:
        """``doc[kind][index]``: ``index`` must be an integer naming an existing object."""
        items = self.items(kind)
        if not _is_int(index) or not 0 <= index < len(items):
            raise InputError(f"{self.path}: {what} {index!r} does not exist (the file has {len(items)} {kind})")
        if not isinstance(items[index], dict):
            raise InputError(f"{self.path}: {kind} {index} is not an object")
        return items[index]

    def _count(self, obj: dict, key: str, what: str, default=None) -> int:
        value = obj.get(key, default)
        if not _is_int(value) or value < 0:
            raise InputError(f"{self.path}: {what} {key} must be a non-negative integer, it is {value!r:.40}")
        return value

    def numbers(self, value, size: int, what: str) -> np.ndarray:
        """``value`` as ``size`` finite float64 numbers."""
        ok = isinstance(value, list) and len(value) == size
        ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)
        out = np.array(value, dtype=np.float64) if ok else None
        if out is None or not np.isfinite(out).all():
            raise InputError(f"{self.path}: {what} must be {size} finite numbers, it is {value!r:.60}")
        return out

    def _check_nodes(self) -> List[int]:
        """Each node's parent (-1 for roots); a node listed by two parents, by itself or
        by its own descendant is an error."""
        nodes = self.items("nodes")
        parent = [-1] * len(nodes)
        for i in range(len(nodes)):
            node = self.item("nodes", i, "node")
            children = node.get("children", [])
            if not isinstance(children, list):
                raise InputError(f"{self.path}: node {i}'s children must be an array")
            for c in children:
                self.item("nodes", c, f"node {i}'s child")
                if c == i:
                    raise InputError(f"{self.path}: node {i} lists itself as a child")
                if parent[c] >= 0:
                    raise InputError(f"{self.path}: node {c} is a child of two nodes ({parent[c]} and {i})")
                parent[c] = i
        state = [0] * len(nodes)  # 0: not seen, 1: on the chain being followed, 2: done
        for i in range(len(nodes)):
            chain, j = [], i
            while j >= 0 and state[j] == 0:
                state[j] = 1
                chain.append(j)
                j = parent[j]
            if j >= 0 and state[j] == 1:
                raise InputError(f"{self.path}: the node hierarchy has a cycle (node {j} is its own ancestor)")
            for k in chain:
                state[k] = 2
        return parent

    # -- data
    def _external(self, index: int, uri: str) -> Path:
        """The file of a buffer uri: a relative path that resolves inside this file's folder."""
        from urllib.parse import unquote

        where = f"{self.path}: buffer {index}"
        if re.match(r"^[A-Za-z][A-Za-z0-9+.\-]*:", uri):
            raise InputError(f"{where}: uri {uri[:60]!r} is not allowed (only data: URIs and relative paths "
                             "inside the file's folder)")
        name = unquote(uri)
        if "\0" in name or name.startswith(("/", "\\")):
            raise InputError(f"{where}: uri {uri[:60]!r} is an absolute path (only relative paths inside the "
                             "file's folder are read)")
        base = self.path.parent.resolve()
        file = (base / name).resolve()
        if base not in file.parents:
            raise InputError(f"{where}: uri {uri[:60]!r} leads outside the file's folder (only relative paths "
                             "inside it are read)")
        if not file.is_file():
            raise InputError(f"{where}: refers to {file}, which does not exist")
        return file

    def buffer(self, index) -> bytes:
        if not _is_int(index) or index not in self._buffers:
            buf = self.item("buffers", index, "buffer")
            length = self._count(buf, "byteLength", f"buffer {index}", default=0)
            uri = buf.get("uri")
            if uri is None:
                if self.bin is None:
                    raise InputError(f"{self.path}: buffer {index} has no uri and there is no GLB binary chunk")
                raw = self.bin
            elif not isinstance(uri, str):
                raise InputError(f"{self.path}: buffer {index}'s uri must be a string")
            elif uri.startswith("data:"):
                try:
                    raw = base64.b64decode(uri.split(",", 1)[1])
                except (IndexError, ValueError):
                    raise InputError(f"{self.path}: buffer {index} has a malformed data URI") from None
            else:
                with open(self._external(index, uri), "rb") as fh:
                    raw = fh.read(length) if length else fh.read()
            if len(raw) < length:
                raise InputError(f"{self.path}: buffer {index} holds {len(raw)} bytes, shorter than its "
                                 f"byteLength {length}")
            self._buffers[index] = raw
        return self._buffers[index]

    def _data_budget(self) -> int:
        """Bytes of data the file can describe: its own size and its buffers'."""
        if self._budget is None:
            total = self.size
            for i, buf in enumerate(self.items("buffers")):
                length = buf.get("byteLength", 0) if isinstance(buf, dict) else 0
                total += length if _is_int(length) and length > 0 else 0
            self._budget = total
        return self._budget

    def _view(self, view_index, offset: int, nbytes: int, what: str):
        """(buffer bytes, start) of ``nbytes`` at ``offset`` in a bufferView, checked."""
        view = self.item("bufferViews", view_index, f"{what}'s bufferView")
        raw = self.buffer(view.get("buffer"))
        start = self._count(view, "byteOffset", f"bufferView {view_index}", default=0)
        length = self._count(view, "byteLength", f"bufferView {view_index}")
        if start + length > len(raw):
            raise InputError(f"{self.path}: bufferView {view_index} reaches past the end of its buffer")
        if offset + nbytes > length:
            raise InputError(f"{self.path}: {what} reaches past the end of its bufferView {view_index}")
        return raw, start + offset, view

    def accessor(self, index) -> np.ndarray:
        """Decoded accessor ``index``: float64 (or int64 for integer data), shape (count, n)."""
        if _is_int(index) and index in self._accessors:
            return self._accessors[index]
        acc = self.item("accessors", index, "accessor")
        where = f"accessor {index}"
        dtype = _COMPONENT.get(acc.get("componentType"))
        ncomp = _NCOMP.get(acc.get("type"))
        if dtype is None or ncomp is None:
            raise InputError(f"{self.path}: {where} has an unknown componentType/type")
        count = self._count(acc, "count", where)
        item = np.dtype(dtype).itemsize
        element = item * ncomp
        if "bufferView" in acc:
            offset = self._count(acc, "byteOffset", where, default=0)
            view = self.item("bufferViews", acc["bufferView"], f"{where}'s bufferView")
            stride = view.get("byteStride") or element
            if not _is_int(stride) or stride < element:
                raise InputError(f"{self.path}: bufferView {acc['bufferView']}'s byteStride {stride!r} is smaller "
                                 f"than the {element}-byte elements of {where}")
            nbytes = stride * (count - 1) + element if count else 0
            raw, start, _ = self._view(acc["bufferView"], offset, nbytes, where)
            if count == 0:
                out = np.zeros((0, ncomp), dtype=dtype)
            else:
                out = np.ndarray((count, ncomp), dtype=np.dtype(dtype).newbyteorder("<"),
                                 buffer=raw, offset=start, strides=(stride, item))
        else:
            if count * element > self._data_budget():
                raise InputError(f"{self.path}: {where} declares {count} elements and no data, more than the "
                                 f"{self._data_budget()} bytes of the file describe")
            out = np.zeros((count, ncomp), dtype=dtype)
        out = np.array(out)
        if "sparse" in acc:
            sp = acc["sparse"]
            if not isinstance(sp, dict) or not isinstance(sp.get("indices"), dict) or not isinstance(sp.get("values"), dict):
                raise InputError(f"{self.path}: {where}'s sparse must hold indices and values objects")
            n = self._count(sp, "count", f"{where}'s sparse")
            if n > count:
                raise InputError(f"{self.path}: {where}'s sparse count {n} exceeds its count {count}")
            ind, val = sp["indices"], sp["values"]
            idx_type = _COMPONENT.get(ind.get("componentType"))
            if idx_type not in (np.uint8, np.uint16, np.uint32):
                raise InputError(f"{self.path}: {where}'s sparse indices must be unsigned integers")
            idx_dtype = np.dtype(idx_type).newbyteorder("<")
            raw, start, _ = self._view(ind.get("bufferView"), self._count(ind, "byteOffset", where, 0),
                                       n * idx_dtype.itemsize, f"{where}'s sparse indices")
            idx = np.frombuffer(raw, dtype=idx_dtype, count=n, offset=start).astype(np.int64)
            raw, start, _ = self._view(val.get("bufferView"), self._count(val, "byteOffset", where, 0),
                                       n * element, f"{where}'s sparse values")
            vals = np.frombuffer(raw, dtype=np.dtype(dtype).newbyteorder("<"), count=n * ncomp, offset=start)
            if n and idx.max() >= count:
                raise InputError(f"{self.path}: {where}'s sparse index {int(idx.max())} is out of range ({count})")
            out[idx] = vals.reshape(n, ncomp)
        if np.issubdtype(out.dtype, np.integer):
            if acc.get("normalized"):
                if dtype not in _NORM:
                    raise InputError(f"{self.path}: {where} is normalized, which only 8- and 16-bit integers may be")
                out = np.maximum(out.astype(np.float64) / _NORM[dtype], -1.0)
            else:
                out = out.astype(np.int64)
        else:
            out = out.astype(np.float64)
        self._accessors[index] = out
        return out

    # -- animation
    def check_animation(self, animation: int) -> None:
        """Check an animation's samplers and channels once, before it is evaluated."""
        anim = self.item("animations", animation, "animation")
        samplers, channels = anim.get("samplers", []), anim.get("channels", [])
        if not isinstance(samplers, list) or not isinstance(channels, list):
            raise InputError(f"{self.path}: animation {animation}'s samplers and channels must be arrays")
        for k, sampler in enumerate(samplers):
            where = f"animation {animation} sampler {k}"
            if not isinstance(sampler, dict):
                raise InputError(f"{self.path}: {where} is not an object")
            times = self.accessor(sampler.get("input"))
            if times.ndim != 2 or times.shape[1] != 1 or len(times) == 0:
                raise InputError(f"{self.path}: {where}'s input must be one or more SCALAR times")
            if not np.isfinite(times).all() or (np.diff(times[:, 0]) < 0).any():
                raise InputError(f"{self.path}: {where}'s times must be finite and increasing")
            interp = sampler.get("interpolation", "LINEAR")
            if interp not in ("LINEAR", "STEP", "CUBICSPLINE"):
                raise InputError(f"{self.path}: {where} has an unknown interpolation {interp!r:.40}")
            values = self.accessor(sampler.get("output"))
            per_key = 3 * len(times) if interp == "CUBICSPLINE" else len(times)
            if values.size == 0 or values.size % per_key:
                raise InputError(f"{self.path}: {where}'s output holds {values.size} values, not a multiple of "
                                 f"its {per_key} keyframe entries")
        nodes = self.items("nodes")
        for k, ch in enumerate(channels):
            where = f"animation {animation} channel {k}"
            if not isinstance(ch, dict) or not isinstance(ch.get("target"), dict):
                raise InputError(f"{self.path}: {where} must be an object with a target")
            sampler = self.item_of(samplers, ch.get("sampler"), f"{where}'s sampler")
            node, path = ch["target"].get("node"), ch["target"].get("path")
            if node is None:
                continue
            self.item("nodes", node, f"{where}'s node")
            if path in _TRS_SIZE:
                values = self.accessor(sampler["output"])
                if values.shape[1] != _TRS_SIZE[path]:
                    raise InputError(f"{self.path}: {where} animates {path} with {values.shape[1]} components, "
                                     f"not {_TRS_SIZE[path]}")
                if "matrix" in nodes[node]:
                    raise InputError(f"{self.path}: {where} animates node {node}, which has a matrix")

    def item_of(self, items: list, index, what: str) -> dict:
        if not _is_int(index) or not 0 <= index < len(items) or not isinstance(items[index], dict):
            raise InputError(f"{self.path}: {what} {index!r} does not exist")
        return items[index]

    def _sample(self, sampler: dict, t: float, path: str) -> np.ndarray:
        times = self.accessor(sampler["input"])[:, 0]
        values = self.accessor(sampler["output"])
        interp = sampler.get("interpolation", "LINEAR")
        n = len(times)
        if interp == "CUBICSPLINE":
            values = values.reshape(n, 3, -1)  # in-tangent, value, out-tangent
        else:
            values = values.reshape(n, -1)
        if t <= times[0] or n == 1:
            out = values[0, 1] if interp == "CUBICSPLINE" else values[0]
            return out.copy()
        if t >= times[-1]:
            out = values[-1, 1] if interp == "CUBICSPLINE" else values[-1]
            return out.copy()
        k = int(np.searchsorted(times, t, side="right") - 1)
        t0, t1 = times[k], times[k + 1]
        s = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
        if interp == "STEP":
            return values[k].copy()
        if interp == "CUBICSPLINE":
            d = t1 - t0
            p0, m0 = values[k, 1], d * values[k, 2]
            p1, m1 = values[k + 1, 1], d * values[k + 1, 0]
            s2, s3 = s * s, s * s * s
            out = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * m1
            if path == "rotation":
                out = out / np.linalg.norm(out)
            return out
        a, b = values[k], values[k + 1]
        if path == "rotation":
            return _slerp(a, b, s)
        return (1 - s) * a + s * b

    def keyframe_times(self, animation: int) -> np.ndarray:
        anim = self.item("animations", animation, "animation")
        times = [self.accessor(s["input"])[:, 0] for s in anim.get("samplers", [])]
        return np.unique(np.concatenate(times)) if times else np.zeros(0)

    def pose(self, animation: Optional[int], t: float):
        """Per node: local TRS and morph weights at time ``t``."""
        nodes = self.items("nodes")
        trs = []
        weights: Dict[int, np.ndarray] = {}
        for i, node in enumerate(nodes):
            if "matrix" in node:
                trs.append(self.numbers(node["matrix"], 16, f"node {i}'s matrix").reshape(4, 4).T)
            else:
                trs.append([self.numbers(node.get("translation", [0, 0, 0]), 3, f"node {i}'s translation"),
                            self.numbers(node.get("rotation", [0, 0, 0, 1]), 4, f"node {i}'s rotation"),
                            self.numbers(node.get("scale", [1, 1, 1]), 3, f"node {i}'s scale")])
            if "weights" in node:
                w = node["weights"]
                weights[i] = self.numbers(w, len(w) if isinstance(w, list) else -1, f"node {i}'s weights")
        if animation is not None:
            anim = self.doc["animations"][animation]
            for ch in anim.get("channels", []):
                target = ch["target"]
                node, path = target.get("node"), target.get("path")
                if node is None:
                    continue
                value = self._sample(anim["samplers"][ch["sampler"]], t, path)
                if path == "weights":
                    weights[node] = value
                elif path in _TRS_SIZE and isinstance(trs[node], list):
                    trs[node][("translation", "rotation", "scale").index(path)] = value
        local = [m if isinstance(m, np.ndarray) else _trs_matrix(*m) for m in trs]
        return local, weights

    def world_matrices(self, local: List[np.ndarray]) -> List[np.ndarray]:
        world: List[Optional[np.ndarray]] = [None] * len(local)

        def get(i: int) -> np.ndarray:
            chain, j = [], i
            while j >= 0 and world[j] is None:  # the hierarchy has no cycle (_check_nodes)
                chain.append(j)
                j = self.parent[j]
            m = np.eye(4) if j < 0 else world[j]
            for k in reversed(chain):
                m = m @ local[k]
                world[k] = m
            return world[i]

        return [get(i) for i in range(len(local))]


def _trs_matrix(t: np.ndarray, q: np.ndarray, s: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = quat_to_matrix(q) * s[None, :]
    m[:3, 3] = t
    return m


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a glTF quaternion ``(x, y, z, w)`` (normalised first)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(q, dtype=np.float64)).as_matrix()


def _slerp(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    """Spherical interpolation from quaternion ``a`` to ``b`` (``x, y, z, w``), the short way."""
    from scipy.spatial.transform import Rotation, Slerp

    q = Slerp([0.0, 1.0], Rotation.from_quat(np.stack([a, b])))(s).as_quat()
    return q if np.dot(q, a) >= 0 else -q


class GltfSequence(MeshSequence):
    """The animated triangle meshes of a glTF file, evaluated at ``times`` (seconds).

    All triangle primitives of the default scene are concatenated (in node order) into
    one mesh in world space; morph targets are applied first, then the skin (linear
    blend skinning with ``JOINTS_0``/``WEIGHTS_0``, as the glTF specification defines).
    """

    def __init__(self, gltf: GltfFile, animation: Optional[int], times: np.ndarray):
        self.gltf = gltf
        self.animation = animation
        self.times = np.asarray(times, dtype=np.float64)
        self.source = str(gltf.path.resolve())
        stem = gltf.path.stem
        self.keys = [f"{stem}-{i:05d}" for i in range(len(self.times))]
        with _gltf_errors(gltf.path):
            self._prims = self._primitives()
        offsets = np.cumsum([0] + [len(p["position"]) for p in self._prims])
        self.faces = np.concatenate([p["indices"] + o for p, o in zip(self._prims, offsets[:-1])])

    def _roots(self) -> List[int]:
        gltf = self.gltf
        scenes = gltf.items("scenes")
        if not scenes:
            return [i for i, p in enumerate(gltf.parent) if p < 0]
        scene = gltf.item("scenes", gltf.doc.get("scene", 0), "scene")
        roots = scene.get("nodes", [])
        if not isinstance(roots, list):
            raise InputError(f"{gltf.path}: the scene's nodes must be an array")
        for r in roots:
            gltf.item("nodes", r, "scene node")
            if gltf.parent[r] >= 0:
                raise InputError(f"{gltf.path}: scene node {r} is not a root (it is node {gltf.parent[r]}'s child)")
        if len(set(roots)) != len(roots):
            raise InputError(f"{gltf.path}: the scene lists a node twice")
        return roots

    def _primitives(self) -> list:
        gltf, path = self.gltf, self.gltf.path
        order, stack = [], list(reversed(self._roots()))
        while stack:  # the hierarchy is a forest (_check_nodes): every node is met once
            i = stack.pop()
            order.append(i)
            stack.extend(reversed(gltf.doc["nodes"][i].get("children", [])))
        prims = []
        for node_index in order:
            node = gltf.doc["nodes"][node_index]
            if "mesh" not in node:
                continue
            mesh = gltf.item("meshes", node["mesh"], f"node {node_index}'s mesh")
            primitives = mesh.get("primitives", [])
            if not isinstance(primitives, list):
                raise InputError(f"{path}: mesh {node['mesh']}'s primitives must be an array")
            for p_index, prim in enumerate(primitives):
                where = f"{path}: mesh {str(mesh.get('name', node['mesh']))[:40]} primitive {p_index}"
                if not isinstance(prim, dict) or not isinstance(prim.get("attributes"), dict):
                    raise InputError(f"{where}: must be an object with attributes")
                mode = prim.get("mode", 4)
                if mode != 4:
                    raise InputError(f"{where}: mode {mode!r:.20} is not triangles (only mode 4 is supported)")
                attrs = prim["attributes"]
                if "POSITION" not in attrs:
                    raise InputError(f"{where}: has no POSITION attribute")
                position = gltf.accessor(attrs["POSITION"])
                if position.shape[1] != 3:
                    raise InputError(f"{where}: POSITION must be VEC3")
                if "indices" in prim:
                    indices = gltf.accessor(prim["indices"]).reshape(-1)
                    if not np.issubdtype(indices.dtype, np.integer):
                        raise InputError(f"{where}: indices must be integers")
                else:
                    indices = np.arange(len(position))
                if len(indices) % 3:
                    raise InputError(f"{where}: {len(indices)} indices is not a multiple of 3")
                if len(indices) and indices.max() >= len(position):
                    raise InputError(f"{where}: index {int(indices.max())} is out of range "
                                     f"({len(position)} positions)")
                targets_in = prim.get("targets", [])
                if not isinstance(targets_in, list) or not all(isinstance(t, dict) for t in targets_in):
                    raise InputError(f"{where}: targets must be an array of objects")
                targets = [gltf.accessor(t["POSITION"]) if "POSITION" in t else np.zeros_like(position)
                           for t in targets_in]
                if any(t.shape != position.shape for t in targets):
                    raise InputError(f"{where}: a morph target's POSITION does not match POSITION's shape")
                default = mesh.get("weights", [0.0] * len(targets))
                item = {"node": node_index, "mesh": node["mesh"], "position": position,
                        "indices": indices.reshape(-1, 3).astype(np.int64), "targets": targets,
                        "default_weights": gltf.numbers(default, len(default) if isinstance(default, list) else -1,
                                                        f"mesh {node['mesh']}'s weights")}
                if "skin" in node:
                    item.update(self._skin(node, attrs, len(position), where))
                prims.append(item)
        if not prims:
            raise InputError(f"{path}: the scene has no mesh")
        return prims

    def _skin(self, node: dict, attrs: dict, num_vertices: int, where: str) -> dict:
        gltf = self.gltf
        skin = gltf.item("skins", node["skin"], "skin")
        joints = skin.get("joints")
        if not isinstance(joints, list) or not joints:
            raise InputError(f"{where}: skin {node['skin']} must list its joints")
        for j in joints:
            gltf.item("nodes", j, f"skin {node['skin']}'s joint")
        if "JOINTS_0" not in attrs or "WEIGHTS_0" not in attrs:
            raise InputError(f"{where}: skinned, but has no JOINTS_0/WEIGHTS_0")
        ids = [gltf.accessor(attrs[f"JOINTS_{k}"]) for k in range(8) if f"JOINTS_{k}" in attrs]
        wts = [gltf.accessor(attrs[f"WEIGHTS_{k}"]) for k in range(8) if f"WEIGHTS_{k}" in attrs]
        if any(a.shape != (num_vertices, 4) for a in ids + wts) or len(ids) != len(wts):
            raise InputError(f"{where}: JOINTS_n and WEIGHTS_n must be VEC4 pairs, one per vertex")
        ids, wts = np.concatenate(ids, axis=1), np.concatenate(wts, axis=1)
        if ids.min() < 0 or ids.max() >= len(joints):
            raise InputError(f"{where}: JOINTS_0 refers to joint {int(ids.max())}, the skin has {len(joints)}")
        if "inverseBindMatrices" in skin:
            ibm = gltf.accessor(skin["inverseBindMatrices"])
            if ibm.shape != (len(joints), 16):
                raise InputError(f"{where}: skin {node['skin']}'s inverseBindMatrices must be one MAT4 per joint")
            ibm = ibm.reshape(-1, 4, 4).transpose(0, 2, 1)
        else:
            ibm = np.broadcast_to(np.eye(4), (len(joints), 4, 4))
        return {"joints": ids, "weights": wts, "skin": node["skin"], "joint_nodes": joints, "ibm": ibm}

    def read(self, index: int) -> Mesh:
        with _gltf_errors(self.gltf.path):
            return self._read(index)

    def _read(self, index: int) -> Mesh:
        t = float(self.times[index])
        local, node_weights = self.gltf.pose(self.animation, t)
        world = self.gltf.world_matrices(local)
        out = []
        for p in self._prims:
            v = p["position"].copy()
            if p["targets"]:
                w = node_weights.get(p["node"], p["default_weights"])
                for wk, target in zip(w, p["targets"]):
                    if wk:
                        v += wk * target
            if "skin" in p:
                jm = np.stack([world[j] for j in p["joint_nodes"]]) @ p["ibm"]        # (J, 4, 4)
                blend = np.einsum("vk,vkij->vij", p["weights"], jm[p["joints"]])  # (V, 4, 4)
                v = np.einsum("vij,vj->vi", blend[:, :3, :3], v) + blend[:, :3, 3]
            else:
                m = world[p["node"]]
                v = v @ m[:3, :3].T + m[:3, 3]
            out.append(v)
        return check_mesh(np.concatenate(out), self.faces, self.describe(index))

    def describe(self, index: int) -> str:
        return f"{self.source} at t={self.times[index]:.4g} s (frame {index})"


def read_gltf(path: PathLike, fps: Optional[float] = None, animation: Union[int, str, None] = 0) -> GltfSequence:
    """Frames of a glTF/GLB animation (morph targets and/or skinning).

    Parameters
    ----------
    path : str or Path
        ``.gltf`` (buffers external or as data URIs) or ``.glb``.
    fps : float, optional
        Sample the animation every ``1 / fps`` seconds from its first to its last
        keyframe; default: at the keyframe times of all its channels.
    animation : int or str
        The animation (index or name).
    """
    if fps is not None and not (isinstance(fps, (int, float)) and fps > 0 and np.isfinite(fps)):
        raise InputError(f"fps must be a positive number, got {fps!r}")
    gltf = GltfFile(path)
    with _gltf_errors(gltf.path):
        anims = gltf.items("animations")
        if not anims:
            raise InputError(f"{gltf.path}: has no animation (a static glTF is one frame, not a sequence)")
        if isinstance(animation, str):
            names = [a.get("name") if isinstance(a, dict) else None for a in anims]
            if animation not in names:
                raise InputError(f"{gltf.path}: no animation named {animation!r} (it has {names})")
            animation = names.index(animation)
        if not (_is_int(animation) and 0 <= animation < len(anims)):
            raise InputError(f"{gltf.path}: animation {animation} does not exist (it has {len(anims)})")
        gltf.check_animation(animation)
        keys = gltf.keyframe_times(animation)
        if len(keys) == 0:
            raise InputError(f"{gltf.path}: animation {animation} has no keyframes")
        if fps is None:
            times = keys
        else:
            span = (keys[-1] - keys[0]) * fps
            if span >= MAX_GLTF_FRAMES:
                raise InputError(f"{gltf.path}: the animation lasts {keys[-1] - keys[0]:.4g} s: at fps {fps:g} that "
                                 f"is more than {MAX_GLTF_FRAMES:,} frames")
            n = int(np.floor(span + 1e-9)) + 1
            times = keys[0] + np.arange(n) / fps
        return GltfSequence(gltf, animation, times)
