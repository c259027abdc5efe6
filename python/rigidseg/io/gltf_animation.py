"""Evaluation of a glTF animation: its samplers and channels checked, sampled at a time
(``LINEAR``, ``STEP``, ``CUBICSPLINE``), and the nodes' local and world matrices."""
from __future__ import annotations

from typing import Dict, List, Optional, Tuple

import numpy as np

from ..errors import InputError

#: Components of each animated node property.
TRS_SIZE = {"translation": 3, "rotation": 4, "scale": 3}


def check_animation(gltf, animation: int) -> None:
    """Check an animation's samplers and channels once, before it is evaluated.

    Parameters
    ----------
    gltf : GltfFile
    animation : int
        An existing animation's index.

    Raises
    ------
    InputError
        A sampler without increasing finite times, with an unknown interpolation or the
        wrong number of values; a channel naming no sampler or node, animating a TRS path
        with the wrong number of components, or a node given by a matrix.
    """
    anim = gltf.item("animations", animation, "animation")
    samplers, channels = anim.get("samplers", []), anim.get("channels", [])
    if not isinstance(samplers, list) or not isinstance(channels, list):
        raise InputError(f"{gltf.path}: animation {animation}'s samplers and channels must be arrays")
    for k, sampler in enumerate(samplers):
        where = f"animation {animation} sampler {k}"
        if not isinstance(sampler, dict):
            raise InputError(f"{gltf.path}: {where} is not an object")
        times = gltf.accessor(sampler.get("input"))
        if times.ndim != 2 or times.shape[1] != 1 or len(times) == 0:
            raise InputError(f"{gltf.path}: {where}'s input must be one or more SCALAR times")
        if not np.isfinite(times).all() or (np.diff(times[:, 0]) < 0).any():
            raise InputError(f"{gltf.path}: {where}'s times must be finite and increasing")
        interp = sampler.get("interpolation", "LINEAR")
        if interp not in ("LINEAR", "STEP", "CUBICSPLINE"):
            raise InputError(f"{gltf.path}: {where} has an unknown interpolation {interp!r:.40}")
        values = gltf.accessor(sampler.get("output"))
        per_key = 3 * len(times) if interp == "CUBICSPLINE" else len(times)
        if values.size == 0 or values.size % per_key:
            raise InputError(f"{gltf.path}: {where}'s output holds {values.size} values, not a multiple of "
                             f"its {per_key} keyframe entries")
    nodes = gltf.items("nodes")
    for k, ch in enumerate(channels):
        where = f"animation {animation} channel {k}"
        if not isinstance(ch, dict) or not isinstance(ch.get("target"), dict):
            raise InputError(f"{gltf.path}: {where} must be an object with a target")
        sampler = gltf.item_of(samplers, ch.get("sampler"), f"{where}'s sampler")
        node, path = ch["target"].get("node"), ch["target"].get("path")
        if node is None:
            continue
        gltf.item("nodes", node, f"{where}'s node")
        if path in TRS_SIZE:
            values = gltf.accessor(sampler["output"])
            if values.shape[1] != TRS_SIZE[path]:
                raise InputError(f"{gltf.path}: {where} animates {path} with {values.shape[1]} components, "
                                 f"not {TRS_SIZE[path]}")
            if "matrix" in nodes[node]:
                raise InputError(f"{gltf.path}: {where} animates node {node}, which has a matrix")


def keyframe_times(gltf, animation: int) -> np.ndarray:
    """The sorted distinct key times of all the samplers of ``animation``."""
    anim = gltf.item("animations", animation, "animation")
    times = [gltf.accessor(s["input"])[:, 0] for s in anim.get("samplers", [])]
    return np.unique(np.concatenate(times)) if times else np.zeros(0)


def sample(gltf, sampler: dict, t: float, path: str) -> np.ndarray:
    """The value of ``sampler`` at time ``t`` (held before its first and after its last key);
    on ``path`` ``"rotation"`` quaternions are interpolated on the sphere."""
    times = gltf.accessor(sampler["input"])[:, 0]
    values = gltf.accessor(sampler["output"])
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
        return slerp(a, b, s)
    return (1 - s) * a + s * b


def pose(gltf, animation: Optional[int], t: float) -> Tuple[List[np.ndarray], Dict[int, np.ndarray]]:
    """Per node: its local matrix and (for nodes that have them) morph weights at time ``t``
    (``animation`` None: the rest pose)."""
    nodes = gltf.items("nodes")
    trs = []
    weights: Dict[int, np.ndarray] = {}
    for i, node in enumerate(nodes):
        if "matrix" in node:
            trs.append(gltf.numbers(node["matrix"], 16, f"node {i}'s matrix").reshape(4, 4).T)
        else:
            trs.append([gltf.numbers(node.get("translation", [0, 0, 0]), 3, f"node {i}'s translation"),
                        gltf.numbers(node.get("rotation", [0, 0, 0, 1]), 4, f"node {i}'s rotation"),
                        gltf.numbers(node.get("scale", [1, 1, 1]), 3, f"node {i}'s scale")])
        if "weights" in node:
            w = node["weights"]
            weights[i] = gltf.numbers(w, len(w) if isinstance(w, list) else -1, f"node {i}'s weights")
    if animation is not None:
        anim = gltf.doc["animations"][animation]
        for ch in anim.get("channels", []):
            target = ch["target"]
            node, path = target.get("node"), target.get("path")
            if node is None:
                continue
            value = sample(gltf, anim["samplers"][ch["sampler"]], t, path)
            if path == "weights":
                weights[node] = value
            elif path in TRS_SIZE and isinstance(trs[node], list):
                trs[node][("translation", "rotation", "scale").index(path)] = value
    local = [m if isinstance(m, np.ndarray) else trs_matrix(*m) for m in trs]
    return local, weights


def world_matrices(parent: List[int], local: List[np.ndarray]) -> List[np.ndarray]:
    """Each node's world matrix: its ancestors' local matrices times its own (``parent``:
    each node's parent, -1 for roots)."""
    world: List[Optional[np.ndarray]] = [None] * len(local)

    def get(i: int) -> np.ndarray:
        chain, j = [], i
        while j >= 0 and world[j] is None:  # the hierarchy has no cycle (GltfFile checks it)
            chain.append(j)
            j = parent[j]
        m = np.eye(4) if j < 0 else world[j]
        for k in reversed(chain):
            m = m @ local[k]
            world[k] = m
        return world[i]

    return [get(i) for i in range(len(local))]


def trs_matrix(t: np.ndarray, q: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The 4x4 matrix of a translation, a glTF quaternion and a scale (``T R S``)."""
    m = np.eye(4)
    m[:3, :3] = quat_to_matrix(q) * s[None, :]
    m[:3, 3] = t
    return m


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a glTF quaternion ``(x, y, z, w)`` (normalised first)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(np.asarray(q, dtype=np.float64)).as_matrix()


def slerp(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    """Spherical interpolation from quaternion ``a`` to ``b`` (``x, y, z, w``), the short way."""
    from scipy.spatial.transform import Rotation, Slerp

    q = Slerp([0.0, 1.0], Rotation.from_quat(np.stack([a, b])))(s).as_quat()
    return q if np.dot(q, a) >= 0 else -q
