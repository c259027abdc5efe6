"""A parsed glTF 2.0 document (``.gltf`` or ``.glb``): its node hierarchy checked, its
buffers read and its accessors decoded; the animation is evaluated by
:mod:`rigidseg.io.gltf_animation`."""
from __future__ import annotations

import base64
import contextlib
import json
import re
import struct
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np

from ..errors import InputError
from . import gltf_animation
from .cached import PathLike, check_file


_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_NORM = {np.int8: 127.0, np.uint8: 255.0, np.int16: 32767.0, np.uint16: 65535.0}


@contextlib.contextmanager
def gltf_errors(path):
    """A glTF document is arbitrary JSON: whatever structural fault the explicit checks do
    not name becomes a one-line InputError naming the file, never a traceback."""
    try:
        yield
    except InputError:
        raise
    except (KeyError, IndexError, TypeError, ValueError, AttributeError, ZeroDivisionError, OverflowError) as exc:
        raise InputError(f"{path}: malformed glTF ({type(exc).__name__}: {exc})") from None


def is_int(value) -> bool:
    """An int that is not a bool (JSON ``true`` is no index)."""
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
        self.path = check_file(path)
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
        if not is_int(index) or not 0 <= index < len(items):
            raise InputError(f"{self.path}: {what} {index!r} does not exist (the file has {len(items)} {kind})")
        if not isinstance(items[index], dict):
            raise InputError(f"{self.path}: {kind} {index} is not an object")
        return items[index]

    def _count(self, obj: dict, key: str, what: str, default=None) -> int:
        value = obj.get(key, default)
        if not is_int(value) or value < 0:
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
        if not is_int(index) or index not in self._buffers:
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
                total += length if is_int(length) and length > 0 else 0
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
        if is_int(index) and index in self._accessors:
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
            if not is_int(stride) or stride < element:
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

    def item_of(self, items: list, index, what: str) -> dict:
        """``items[index]``: ``index`` must be an integer naming an object of ``items``."""
        if not is_int(index) or not 0 <= index < len(items) or not isinstance(items[index], dict):
            raise InputError(f"{self.path}: {what} {index!r} does not exist")
        return items[index]

    # -- animation (rigidseg.io.gltf_animation)
    def check_animation(self, animation: int) -> None:
        """Check an animation's samplers and channels once, before it is evaluated."""
        gltf_animation.check_animation(self, animation)

    def keyframe_times(self, animation: int) -> np.ndarray:
        """The sorted distinct key times of an animation."""
        return gltf_animation.keyframe_times(self, animation)

    def pose(self, animation: Optional[int], t: float):
        """Per node: local matrix and morph weights at time ``t``."""
        return gltf_animation.pose(self, animation, t)

    def world_matrices(self, local: List[np.ndarray]) -> List[np.ndarray]:
        """Each node's world matrix from the local ones (:meth:`pose`)."""
        return gltf_animation.world_matrices(self.parent, local)
