"""Outputs for other tools: rigid motions as JSON/CSV, labels as .npy/JSON, and a
rigidly skinned glTF/GLB animation.

Formats
-------
motions JSON (``rigidseg-motions/1``)
    ``{"format", "mode", "sequence", "frames": [{"frame", "key", "clusters": [{"id",
    "to_next", "residual", "from_first"}]}]}``. ``to_next`` is the cluster's 4x4 rigid
    transform (row-major nested lists) from this frame to the next (null on the last
    frame), ``residual`` its mean fitting distance (model units); ``from_first`` (global
    segmentations of dynamic meshes) the transform from frame 0 to this frame.
motions CSV
    One row per frame, cluster and kind (``to_next`` or ``from_first``): ``frame, key,
    cluster, kind, residual, m00, m01, ... m33`` (row-major).
labels ``.npy``
    ``(frames, V)`` int32 (every frame must have the same vertex count).
labels JSON (``rigidseg-labels/1``)
    ``{"format", "mode", "frames": [keys], "labels": [[...], ...]}`` one list per frame.
glTF/GLB
    The frame-0 mesh with vertex normals (``NORMAL``) and coloured by cluster
    (``COLOR_0``: the palette in linear light, as glTF defines it), one joint per cluster at the
    cluster's centroid, every vertex bound to its cluster with weight 1, and one
    animation whose keyframe ``f`` (time ``f / fps``) puts each joint at the cluster's
    rigid transform from frame 0 (:attr:`Segmentation.global_transforms`). Played back,
    it is the rigid reconstruction of the sequence.

Examples
--------
>>> import os, tempfile, rigidseg
>>> from rigidseg.datasets.synthetic import two_boxes
>>> from rigidseg.export.writers import write_gltf
>>> V, F, _ = two_boxes(num_frames=6)
>>> seg = rigidseg.segment(V, faces=F, mode="global")
>>> path = write_gltf(seg, rigidseg.load_sequence(V, faces=F), os.path.join(tempfile.mkdtemp(), "boxes.glb"))
>>> open(path, "rb").read(4)
b'glTF'
"""
from __future__ import annotations

import csv
import io
import json
import struct
from pathlib import Path
from typing import List, Optional, Union

import numpy as np

from ..atomic import atomic_file
from ..errors import InputError
from ..colors import linear_colors, vertex_normals, write_colored_ply

PathLike = Union[str, Path]


def _matrix_list(m: np.ndarray) -> list:
    return [[float(x) for x in row] for row in np.asarray(m)]


def _global_index(seg):
    if seg.global_transforms is None:
        return None
    return {int(c): i for i, c in enumerate(seg.global_cluster_ids)}


def motions_dict(seg) -> dict:
    """The content of the motions JSON (see the module notes)."""
    gidx = _global_index(seg)
    frames = []
    for k, (key, m) in enumerate(zip(seg.keys, seg.motions)):
        clusters = []
        for j, c in enumerate(m.cluster_ids):
            item = {"id": int(c),
                    "to_next": None if m.to_next is None else _matrix_list(m.to_next[j]),
                    "residual": None if m.residual is None else float(m.residual[j])}
            if gidx is not None and int(c) in gidx:
                item["from_first"] = _matrix_list(seg.global_transforms[gidx[int(c)], k])
            clusters.append(item)
        frames.append({"frame": k, "key": key, "clusters": clusters})
    return {"format": "rigidseg-motions/1", "mode": seg.mode, "sequence": seg.sequence, "frames": frames}


def write_motions_json(seg, path: PathLike) -> Path:
    """Per-frame, per-cluster rigid motions and residuals as JSON."""
    path = Path(path)
    with atomic_file(path, "w") as fh:
        json.dump(motions_dict(seg), fh, indent=1)
    return path


def write_motions_csv(seg, path: PathLike) -> Path:
    """Per-frame, per-cluster rigid motions and residuals as CSV (one matrix per row)."""
    path = Path(path)
    gidx = _global_index(seg)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["frame", "key", "cluster", "kind", "residual"] + [f"m{i}{j}" for i in range(4) for j in range(4)])
    for k, (key, m) in enumerate(zip(seg.keys, seg.motions)):
        for j, c in enumerate(m.cluster_ids):
            if m.to_next is not None:
                writer.writerow([k, key, int(c), "to_next", repr(float(m.residual[j]))]
                                + [repr(float(x)) for x in m.to_next[j].ravel()])
            if gidx is not None and int(c) in gidx:
                writer.writerow([k, key, int(c), "from_first", ""]
                                + [repr(float(x)) for x in seg.global_transforms[gidx[int(c)], k].ravel()])
    with atomic_file(path, "w") as fh:
        fh.write(out.getvalue())
    return path


def write_motions(seg, path: PathLike) -> Path:
    """Motions as JSON or CSV, chosen by the extension of ``path``."""
    suffix = Path(path).suffix.lower()
    if suffix == ".json":
        return write_motions_json(seg, path)
    if suffix == ".csv":
        return write_motions_csv(seg, path)
    raise InputError(f"{path}: motions are written as .json or .csv")


def write_labels(seg, path: PathLike) -> Path:
    """Labels as ``.npy`` ``(frames, V)`` int32 or as JSON, by the extension of ``path``."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        sizes = {l.shape[0] for l in seg.labels}
        if len(sizes) > 1:
            raise InputError(f"{path}: the frames have different vertex counts ({min(sizes)}-{max(sizes)}), "
                             "which a (frames, V) .npy cannot hold; write labels as .json")
        with atomic_file(path) as fh:
            np.save(fh, np.stack(seg.labels).astype(np.int32))
        return path
    if suffix == ".json":
        data = {"format": "rigidseg-labels/1", "mode": seg.mode, "frames": list(seg.keys),
                "labels": [[int(x) for x in l] for l in seg.labels]}
        with atomic_file(path, "w") as fh:
            json.dump(data, fh, separators=(",", ":"))
        return path
    raise InputError(f"{path}: labels are written as .npy or .json")


def write_ply_frames(seg, sequence, out_dir: PathLike) -> List[Path]:
    """``<out_dir>/<key>.ply`` per frame, coloured by cluster (with a ``cluster`` property)."""
    out_dir = Path(out_dir)
    written = []
    for k, key in enumerate(seg.keys):
        v, f = sequence.read(k)
        if v.shape[0] != seg.labels[k].shape[0]:
            raise InputError(f"{sequence.describe(k)}: {v.shape[0]} vertices, the result labels {seg.labels[k].shape[0]}")
        path = out_dir / f"{key}.ply"
        write_colored_ply(path, v, f, seg.labels[k])
        written.append(path)
    return written


# --------------------------------------------------------------------------- glTF
def matrix_to_quaternion(r: np.ndarray) -> np.ndarray:
    """glTF quaternion ``(x, y, z, w)`` of rotation matrices ``(..., 3, 3)``, w >= 0."""
    from scipy.spatial.transform import Rotation

    r = np.asarray(r, dtype=np.float64)
    q = Rotation.from_matrix(r.reshape(-1, 3, 3)).as_quat()  # scalar-last, as glTF
    q[q[:, 3] < 0] *= -1
    return q.reshape(r.shape[:-2] + (4,))


def rigid_joint_motion(seg, v0: np.ndarray):
    """One joint per cluster of a global result, at the cluster's frame-0 centroid, and
    each joint's motion: the cluster's rigid transform from frame 0 applied to it.

    Returns
    -------
    ids : (C,) int64
        The clusters (``seg.global_cluster_ids``).
    centroid : (C, 3)
        Each joint's position at frame 0 (its bind position).
    joint : (V,) int64
        Each vertex's joint (vertices on no face: joint 0).
    translation : (C, frames, 3)
    rotation : (C, frames, 4)
        Unit quaternions ``(x, y, z, w)``, consecutive keys in one hemisphere (the
        shortest interpolation between them).
    """
    if seg.mode != "global" or seg.sequence != "dynamic" or seg.global_transforms is None:
        raise InputError(f"a rigid skeleton needs a global segmentation of a dynamic mesh "
                         f"(rigidseg segment --mode global); this result is {seg.mode} on a "
                         f"{seg.sequence} sequence")
    v0 = np.asarray(v0, dtype=np.float64)
    labels = np.asarray(seg.labels[0], dtype=np.int64)
    if labels.shape[0] != v0.shape[0]:
        raise InputError(f"the first frame has {v0.shape[0]} vertices, the result labels {labels.shape[0]}")
    ids = np.asarray(seg.global_cluster_ids, dtype=np.int64)
    T = np.asarray(seg.global_transforms, dtype=np.float64)          # (C, N, 4, 4)
    C = T.shape[0]
    bound = labels >= 0
    if bound.any() and not np.isin(labels[bound], ids).all():
        raise InputError("the labels hold cluster ids that global_transforms does not have")
    joint = np.zeros(len(labels), dtype=np.int64)  # vertices on no face: joint 0, so files stay valid
    order = np.argsort(ids)
    joint[bound] = order[np.searchsorted(ids[order], labels[bound])]
    counts = np.bincount(joint[bound], minlength=C).astype(np.float64)
    centroid = np.stack([np.bincount(joint[bound], weights=v0[bound, d], minlength=C) for d in range(3)], axis=1)
    centroid /= np.maximum(counts, 1.0)[:, None]
    # joint world matrix at frame f: T_c(f) @ translate(centroid); its bind matrix is translate(centroid)
    R = T[:, :, :3, :3]
    t = T[:, :, :3, 3] + np.einsum("cfij,cj->cfi", R, centroid)
    quat = matrix_to_quaternion(R)                                   # (C, N, 4)
    for i in range(1, quat.shape[1]):
        flip = np.einsum("ck,ck->c", quat[:, i], quat[:, i - 1]) < 0
        quat[flip, i] *= -1
    return ids, centroid, joint, t, quat


class _GltfBuilder:
    """Accumulates binary data, buffer views and accessors of one glTF buffer."""

    def __init__(self):
        self.blob = bytearray()
        self.views: list = []
        self.accessors: list = []

    def add(self, array: np.ndarray, kind: str, component: int, target: Optional[int] = None,
            minmax: bool = False, normalized: bool = False) -> int:
        data = np.ascontiguousarray(array).tobytes()
        while len(self.blob) % 4:
            self.blob.append(0)
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.blob.extend(data)
        self.views.append(view)
        count = int(array.shape[0])
        acc = {"bufferView": len(self.views) - 1, "componentType": component, "count": count, "type": kind}
        if normalized:
            acc["normalized"] = True
        if minmax:
            flat = np.asarray(array, dtype=np.float64).reshape(count, -1)
            acc["min"] = [float(x) for x in flat.min(axis=0)]
            acc["max"] = [float(x) for x in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def gltf_document(seg, vertices0: np.ndarray, faces: np.ndarray, fps: float = 24.0, name: str = "rigidseg"):
    """The glTF JSON document and its binary buffer (see the module notes)."""
    if not (fps > 0 and np.isfinite(fps)):
        raise InputError(f"fps must be a positive number, got {fps!r}")
    ids, centroid, joint, t, quat = rigid_joint_motion(seg, vertices0)
    v0 = np.asarray(vertices0, dtype=np.float64)
    labels = np.asarray(seg.labels[0], dtype=np.int64)
    C, N = t.shape[:2]
    if C > 65535:
        raise InputError(f"{C} clusters: glTF JOINTS_0 holds at most 65535 joints")

    b = _GltfBuilder()
    # glTF's COLOR_0 is linear light; the palette is sRGB (as in the PNG and PLY outputs)
    colors = linear_colors(labels)
    pos = b.add(v0.astype("<f4"), "VEC3", 5126, target=34962, minmax=True)
    nrm = b.add(vertex_normals(v0, faces).astype("<f4"), "VEC3", 5126, target=34962)
    col = b.add(colors.astype("<f4"), "VEC3", 5126, target=34962)
    jnt = b.add(np.concatenate([joint[:, None], np.zeros((len(joint), 3), np.int64)], axis=1).astype("<u2"),
                "VEC4", 5123, target=34962)
    wts = b.add(np.tile(np.array([[1.0, 0.0, 0.0, 0.0]], dtype="<f4"), (len(joint), 1)), "VEC4", 5126, target=34962)
    idx = b.add(np.asarray(faces, dtype="<u4").reshape(-1, 1), "SCALAR", 5125, target=34963)
    ibm = np.tile(np.eye(4), (C, 1, 1))
    ibm[:, :3, 3] = -centroid
    ibm_acc = b.add(ibm.transpose(0, 2, 1).reshape(C, 16).astype("<f4"), "MAT4", 5126)
    times = b.add((np.arange(N) / fps).astype("<f4").reshape(-1, 1), "SCALAR", 5126, minmax=True)

    # nodes: 0 = skeleton root, 1..C = joints, C+1 = the skinned mesh
    nodes = [{"name": f"{name}_skeleton", "children": list(range(1, C + 1))}]
    samplers, channels = [], []
    for i in range(C):
        nodes.append({"name": f"cluster_{int(ids[i])}", "translation": [float(x) for x in t[i, 0]],
                      "rotation": [float(x) for x in quat[i, 0]]})
        tr = b.add(t[i].astype("<f4"), "VEC3", 5126)
        ro = b.add(quat[i].astype("<f4"), "VEC4", 5126)
        samplers += [{"input": times, "output": tr, "interpolation": "LINEAR"},
                     {"input": times, "output": ro, "interpolation": "LINEAR"}]
        channels += [{"sampler": 2 * i, "target": {"node": i + 1, "path": "translation"}},
                     {"sampler": 2 * i + 1, "target": {"node": i + 1, "path": "rotation"}}]
    nodes.append({"name": name, "mesh": 0, "skin": 0})
    doc = {
        "asset": {"version": "2.0", "generator": f"rigidseg {getattr(seg, 'version', '')}".strip()},
        "scene": 0,
        "scenes": [{"nodes": [0, C + 1]}],
        "nodes": nodes,
        "meshes": [{"name": name, "primitives": [{
            "attributes": {"POSITION": pos, "NORMAL": nrm, "COLOR_0": col, "JOINTS_0": jnt, "WEIGHTS_0": wts},
            "indices": idx, "mode": 4, "material": 0}]}],
        "materials": [{"name": "clusters", "pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1],
                                                                     "metallicFactor": 0.0, "roughnessFactor": 0.8},
                       "doubleSided": True}],
        "skins": [{"name": f"{name}_clusters", "joints": list(range(1, C + 1)), "skeleton": 0,
                   "inverseBindMatrices": ibm_acc}],
        "animations": [{"name": f"{name}_rigid", "samplers": samplers, "channels": channels}],
        "extras": {"rigidseg": {"cluster_ids": [int(c) for c in ids], "frames": list(seg.keys), "fps": fps}},
    }
    while len(b.blob) % 4:
        b.blob.append(0)
    doc["buffers"] = [{"byteLength": len(b.blob)}]
    doc["bufferViews"] = b.views
    doc["accessors"] = b.accessors
    return doc, bytes(b.blob)


def write_gltf(seg, sequence, path: PathLike, fps: float = 24.0) -> Path:
    """The rigidly skinned animation as ``.glb`` (binary) or ``.gltf`` (JSON with the
    buffer embedded as a data URI), chosen by the extension of ``path``.

    Parameters
    ----------
    seg : Segmentation
        A global segmentation of a dynamic mesh; other results are refused.
    sequence : MeshSequence
        Its frames (frame 0 gives the mesh).
    fps : float
        Keyframe ``f`` is at time ``f / fps`` seconds.
    """
    import base64

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".glb", ".gltf"):
        raise InputError(f"{path}: the skinned animation is written as .glb or .gltf")
    v0, faces = sequence.read(0)
    doc, blob = gltf_document(seg, v0, faces, fps=fps, name=path.stem)
    if suffix == ".gltf":
        doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode("ascii")
        with atomic_file(path, "w") as fh:
            json.dump(doc, fh, separators=(",", ":"))
        return path
    text = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 4)
    total = 12 + 8 + len(text) + 8 + len(blob)
    with atomic_file(path) as fh:
        fh.write(struct.pack("<4sII", b"glTF", 2, total))
        fh.write(struct.pack("<II", len(text), 0x4E4F534A))
        fh.write(text)
        fh.write(struct.pack("<II", len(blob), 0x004E4942))
        fh.write(blob)
    return path
