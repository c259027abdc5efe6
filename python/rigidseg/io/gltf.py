"""glTF 2.0 (``.gltf``/``.glb``) whose animation drives morph targets and/or a skin: the
vertices are evaluated at the animation's keyframe times, or at ``fps`` frames per
second (all triangle primitives of the default scene, in world space).

The document itself is :mod:`rigidseg.io.gltf_file`, its animation
:mod:`rigidseg.io.gltf_animation`.
"""
from __future__ import annotations

from typing import List, Optional, Union

import numpy as np

from ..errors import InputError
from .cached import PathLike
from .gltf_animation import quat_to_matrix
from .gltf_file import GltfFile, gltf_errors, is_int
from .sequences import Mesh, MeshSequence, check_mesh

__all__ = ["GltfFile", "GltfSequence", "MAX_GLTF_FRAMES", "quat_to_matrix", "read_gltf"]

#: Most frames a glTF animation is sampled into (``fps=`` times its duration).
MAX_GLTF_FRAMES = 1_000_000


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
        with gltf_errors(gltf.path):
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
        while stack:  # the hierarchy is a forest (GltfFile checks it): every node is met once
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
        with gltf_errors(self.gltf.path):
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
    with gltf_errors(gltf.path):
        anims = gltf.items("animations")
        if not anims:
            raise InputError(f"{gltf.path}: has no animation (a static glTF is one frame, not a sequence)")
        if isinstance(animation, str):
            names = [a.get("name") if isinstance(a, dict) else None for a in anims]
            if animation not in names:
                raise InputError(f"{gltf.path}: no animation named {animation!r} (it has {names})")
            animation = names.index(animation)
        if not (is_int(animation) and 0 <= animation < len(anims)):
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
