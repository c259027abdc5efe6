"""glTF 2.0 (``.gltf``/``.glb``) whose animation drives morph targets and/or a skin: the
vertices are evaluated at the animation's keyframe times, or at ``fps`` frames per
second (all triangle primitives of the default scene, in world space)."""
from __future__ import annotations

import base64
import contextlib
import json
import re
import struct
from pathlib import Path
from typing import Dict, List, Optional, Union

import numpy as np

from ..errors import InputError
from .cached import PathLike, check_file
from .sequences import Mesh, MeshSequence, check_mesh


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
