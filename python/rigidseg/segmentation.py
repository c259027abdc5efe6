"""The result of a segmentation, and its files (labels.npz, motions.npz, summary.json)."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, NamedTuple, Optional, Union

import numpy as np

from .atomic import atomic_dir
from .errors import InputError
from .params import Params


@dataclass
class FrameMotion:
    """Rigid motions of the clusters of one frame towards the next frame.

    Attributes
    ----------
    cluster_ids : (C,) int64
        The cluster ids present in the frame, ascending.
    to_next : (C, 4, 4) float64 or None
        Each cluster's best rigid transform from this frame to the next one (None for
        the last frame, which has no next frame).
    residual : (C,) float64 or None
        The paper's residual error: mean distance between each vertex's position in the
        next frame and where the cluster's transform puts it (model units).
    """

    cluster_ids: np.ndarray
    to_next: Optional[np.ndarray] = None
    residual: Optional[np.ndarray] = None


class SegmentationFrame(NamedTuple):
    """One frame of a :class:`Segmentation` (``seg[k]``, ``seg.frame(key)``)."""

    index: int
    key: str
    labels: np.ndarray
    num_clusters: int
    motion: FrameMotion


@dataclass
class Segmentation:
    """A segmentation of a mesh sequence into rigidly moving clusters.

    Attributes
    ----------
    keys : list of str
        Frame names, in order.
    labels : list of (V_k,) int32 arrays
        Cluster id of every vertex of every frame (-1: a vertex on no face). Ids are
        stable: a split keeps the id on its largest piece, a merge keeps the larger
        cluster's id, and ids are never reused.
    num_clusters : list of int
        Clusters per frame.
    motions : list of FrameMotion
        Per frame, each cluster's rigid transform to the next frame and residual.
    events : list of dict
        Splits and merges: ``{"frame", "key", "type", "cluster", "into"/"with"}``.
    params : Params
    mode, sequence : str
        The mode and the kind of sequence actually used.
    global_cluster_ids : (C,) int64 or None
        Global mode on a dynamic mesh: the clusters of ``global_transforms``.
    global_transforms : (C, frames, 4, 4) float64 or None
        Each cluster's best rigid transform from the first frame to every frame.
    timings : dict
        Seconds per stage.
    source : str
        The input (path or ``"<array>"``).
    """

    keys: List[str]
    labels: List[np.ndarray]
    num_clusters: List[int]
    motions: List[FrameMotion]
    events: List[dict]
    params: Params
    mode: str
    sequence: str
    source: str = "<array>"
    global_cluster_ids: Optional[np.ndarray] = None
    global_transforms: Optional[np.ndarray] = None
    timings: Dict[str, float] = field(default_factory=dict)
    version: str = ""

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return len(self.keys)

    def __repr__(self) -> str:
        counts = self.num_clusters
        span = f"{min(counts)}-{max(counts)}" if counts and min(counts) != max(counts) else str(counts[0] if counts else 0)
        return (
            f"Segmentation(mode={self.mode!r}, sequence={self.sequence!r}, frames={len(self)}, "
            f"clusters={span}, events={len(self.events)})"
        )

    def frame(self, index: Union[int, str]) -> SegmentationFrame:
        """Labels, cluster count and motions of one frame, by index (negative counts from
        the end) or by name; ``seg[index]`` is the same, and ``for f in seg`` visits all.

        Examples
        --------
        >>> import rigidseg
        >>> from rigidseg.synthetic import two_boxes
        >>> V, F, _ = two_boxes(num_frames=6)
        >>> seg = rigidseg.segment(V, faces=F, mode="global")
        >>> last = seg[-1]
        >>> last.index, last.key, last.num_clusters
        (5, 'frame_00005', 2)
        >>> seg.frame("frame_00002").labels.shape == (V.shape[1],)
        True
        >>> [f.num_clusters for f in seg][:3]
        [2, 2, 2]
        """
        if isinstance(index, str):
            if index not in self.keys:
                raise KeyError(f"no frame named {index!r} (frames {self.keys[0]} .. {self.keys[-1]})")
            k = self.keys.index(index)
        else:
            k = int(index)
            if not -len(self) <= k < len(self):
                raise IndexError(f"frame {index} does not exist: the segmentation has {len(self)} frames")
            k %= len(self)
        return SegmentationFrame(k, self.keys[k], self.labels[k], int(self.num_clusters[k]), self.motions[k])

    __getitem__ = frame

    def to_trimesh(self, frame: Union[int, str] = 0, sequence=None):
        """One frame as a ``trimesh.Trimesh`` coloured by cluster.

        The colours are :func:`rigidseg.export.cluster_colors` (as in the viewer, the
        pictures and the PLY files); ``mesh.vertex_attributes["cluster"]`` holds the labels.

        Parameters
        ----------
        frame : int or str
        sequence : MeshSequence or source, optional
            The frames (anything :func:`rigidseg.load_sequence` opens); default: the input
            recorded in the result.

        Examples
        --------
        >>> import rigidseg
        >>> from rigidseg.synthetic import two_boxes
        >>> V, F, _ = two_boxes(num_frames=6)
        >>> seg = rigidseg.segment(V, faces=F, mode="global")
        >>> mesh = seg.to_trimesh(3, sequence=rigidseg.load_sequence(V, faces=F))
        >>> len(mesh.vertices) == V.shape[1], len(set(mesh.vertex_attributes["cluster"]))
        (True, 2)
        """
        try:
            import trimesh
        except ImportError:
            raise InputError("to_trimesh needs trimesh: pip install 'rigidseg[gltf]'") from None
        from .export import cluster_colors
        from .readers import sequence_for_result

        f = self.frame(frame)
        seq = sequence_for_result(self, source=sequence)
        vertices, faces = seq.read(f.index)
        if vertices.shape[0] != f.labels.shape[0]:
            raise InputError(f"{seq.describe(f.index)}: {vertices.shape[0]} vertices, the result labels "
                             f"{f.labels.shape[0]} (is it the result's input?)")
        colors = np.concatenate([cluster_colors(f.labels), np.full((len(f.labels), 1), 255, np.uint8)], axis=1)
        mesh = trimesh.Trimesh(vertices, faces, vertex_colors=colors, process=False)
        mesh.vertex_attributes["cluster"] = np.asarray(f.labels, dtype=np.int32)
        return mesh

    @property
    def transforms(self) -> List[Optional[np.ndarray]]:
        """Per frame, the (C, 4, 4) transforms of its clusters to the next frame."""
        return [m.to_next for m in self.motions]

    # ------------------------------------------------------------------ files
    def summary(self) -> dict:
        """The content of summary.json."""
        return {
            "input": self.source,
            "mode": self.mode,
            "sequence": self.sequence,
            "frames": list(self.keys),
            "num_vertices": [int(l.shape[0]) for l in self.labels],
            "num_clusters": [int(c) for c in self.num_clusters],
            "events": self.events,
            "params": self.params.to_dict(),
            "timings": {k: round(float(v), 6) for k, v in self.timings.items()},
            "version": self.version,
        }

    def save(self, out_dir: Union[str, Path], overwrite: bool = False, export_meshes: bool = False,
             sequence=None) -> Path:
        """Write labels.npz, motions.npz and summary.json into ``out_dir`` atomically.

        Parameters
        ----------
        out_dir : path
            The result folder; refused if it exists, unless ``overwrite``.
        export_meshes : bool
            Also write ``meshes/<key>.ply`` coloured by cluster (needs ``sequence``).
        sequence : MeshSequence, optional
            The input, for ``export_meshes``.
        """
        out_dir = Path(out_dir)
        with atomic_dir(out_dir, overwrite=overwrite) as tmp:
            np.savez(tmp / "labels.npz", **{k: l.astype(np.int32) for k, l in zip(self.keys, self.labels)})
            np.savez(tmp / "motions.npz", **self._motion_arrays())
            (tmp / "summary.json").write_text(json.dumps(self.summary(), indent=1))
            if export_meshes:
                if sequence is None:
                    raise InputError("export_meshes needs the input sequence")
                from .export import write_colored_ply

                (tmp / "meshes").mkdir()
                for i, (key, labels) in enumerate(zip(self.keys, self.labels)):
                    vertices, faces = sequence.read(i)
                    write_colored_ply(tmp / "meshes" / f"{key}.ply", vertices, faces, labels)
        return out_dir

    def _motion_arrays(self) -> dict:
        arrays = {}
        for key, m in zip(self.keys, self.motions):
            arrays[f"cluster_ids/{key}"] = m.cluster_ids.astype(np.int64)
            if m.to_next is not None:
                arrays[f"to_next/{key}"] = m.to_next
                arrays[f"residual/{key}"] = m.residual
        if self.global_transforms is not None:
            arrays["global/cluster_ids"] = self.global_cluster_ids.astype(np.int64)
            arrays["global/transforms"] = self.global_transforms
        return arrays

    @classmethod
    def load(cls, out_dir: Union[str, Path]) -> "Segmentation":
        """Read a result folder written by :meth:`save`."""
        out_dir = Path(out_dir)
        for name in ("summary.json", "labels.npz", "motions.npz"):
            if not (out_dir / name).is_file():
                raise InputError(f"{out_dir}: not a rigidseg result (no {name})")
        try:
            summary = json.loads((out_dir / "summary.json").read_text())
        except ValueError as exc:
            raise InputError(f"{out_dir / 'summary.json'}: not valid JSON ({exc})") from None
        keys = summary["frames"]
        with np.load(out_dir / "labels.npz") as z:
            labels = [z[k] for k in keys]
        motions = []
        gids = gT = None
        with np.load(out_dir / "motions.npz") as z:
            names = set(z.files)
            for k in keys:
                has_next = f"to_next/{k}" in names
                motions.append(FrameMotion(
                    cluster_ids=z[f"cluster_ids/{k}"],
                    to_next=z[f"to_next/{k}"] if has_next else None,
                    residual=z[f"residual/{k}"] if has_next else None,
                ))
            if "global/transforms" in names:
                gids, gT = z["global/cluster_ids"], z["global/transforms"]
        return cls(
            keys=keys, labels=labels, num_clusters=summary["num_clusters"], motions=motions,
            events=summary["events"], params=Params.from_dict(summary["params"]), mode=summary["mode"],
            sequence=summary["sequence"], source=summary["input"], global_cluster_ids=gids,
            global_transforms=gT, timings=summary.get("timings", {}), version=summary.get("version", ""),
        )
