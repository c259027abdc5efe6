"""The result of a segmentation, and its files (labels.npz, motions.npz, summary.json).

The files are written and read back by :mod:`rigidseg.result_files`; long sequences keep
their labels in a :class:`~rigidseg.label_store.LabelStore`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Dict, Iterable, List, NamedTuple, Optional, Tuple, Union

import numpy as np

if TYPE_CHECKING:  # optional extras: only for the annotations
    import open3d
    import trimesh

from .atomic import atomic_dir
from .errors import InputError
from .label_store import LabelStore
from .params import Params
from .result_files import (check_summary, read_labels, read_motions, read_summary, summary_events, summary_input_options,
                           summary_params, summary_timings, write_npz)

__all__ = ["FrameMotion", "LabelStore", "Segmentation", "SegmentationFrame", "write_npz"]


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

    def __repr__(self) -> str:
        ids = np.asarray(self.cluster_ids)
        shown = ", ".join(str(int(c)) for c in ids[:8]) + (", ..." if len(ids) > 8 else "")
        if self.to_next is None:
            return f"FrameMotion(clusters=[{shown}], last frame: no transform to a next one)"
        r = np.asarray(self.residual, dtype=np.float64)
        return (f"FrameMotion(clusters=[{shown}], to_next={len(ids)} x 4x4, "
                f"residual {float(r.min()):.3g}-{float(r.max()):.3g})")


class SegmentationFrame(NamedTuple):
    """One frame of a :class:`Segmentation` (``seg[k]``, ``seg.frame(key)``)."""

    index: int
    key: str
    labels: np.ndarray
    num_clusters: int
    motion: FrameMotion

    def __repr__(self) -> str:
        return (f"SegmentationFrame(index={self.index}, key={self.key!r}, vertices={len(self.labels)}, "
                f"num_clusters={self.num_clusters}, motion={self.motion!r})")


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
        cluster's id, and ids are never reused. Any sequence of arrays will do: a
        :class:`LabelStore` keeps a long sequence's labels on disk.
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
    input_options : dict
        How the input was opened (``mesh``: the faces' mesh file, ``fps``: the sampling
        rate), so that ``view``, ``render`` and ``export`` open it the same way.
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
    input_options: Dict[str, object] = field(default_factory=dict)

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
        >>> from rigidseg.datasets.synthetic import two_boxes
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

    def to_trimesh(self, frame: Union[int, str] = 0, sequence=None) -> trimesh.Trimesh:
        """One frame as a ``trimesh.Trimesh`` coloured by cluster.

        The colours are :func:`rigidseg.colors.cluster_colors` (as in the viewer, the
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
        >>> from rigidseg.datasets.synthetic import two_boxes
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
        from .colors import cluster_colors

        f, vertices, faces = self._frame_geometry(frame, sequence)
        colors = np.concatenate([cluster_colors(f.labels), np.full((len(f.labels), 1), 255, np.uint8)], axis=1)
        mesh = trimesh.Trimesh(vertices, faces, vertex_colors=colors, process=False)
        mesh.vertex_attributes["cluster"] = np.asarray(f.labels, dtype=np.int32)
        return mesh

    def _frame_geometry(self, frame, sequence):
        from .io import sequence_for_result

        f = self.frame(frame)
        seq = sequence_for_result(self, source=sequence, faces=self.input_options.get("mesh"),
                                  fps=self.input_options.get("fps"))
        vertices, faces = seq.read(f.index)
        if vertices.shape[0] != f.labels.shape[0]:
            raise InputError(f"{seq.describe(f.index)}: {vertices.shape[0]} vertices, the result labels "
                             f"{f.labels.shape[0]} (is it the result's input?)")
        return f, vertices, faces

    def to_open3d(self, frame: Union[int, str] = 0, sequence=None) -> open3d.geometry.TriangleMesh:
        """One frame as an ``open3d.geometry.TriangleMesh`` coloured by cluster, with
        vertex normals.

        The colours are :func:`rigidseg.colors.cluster_colors` as floats in [0, 1] (Open3D
        shows vertex colours as sRGB values, as the PNG and PLY outputs do).

        Parameters
        ----------
        frame : int or str
        sequence : MeshSequence or source, optional
            The frames; default: the input recorded in the result.

        Examples
        --------
        >>> import rigidseg                                                # doctest: +SKIP
        >>> seg = rigidseg.Segmentation.load("result/")                   # doctest: +SKIP
        >>> import open3d; open3d.visualization.draw_geometries([seg.to_open3d(10)])  # doctest: +SKIP
        """
        try:
            import open3d
        except ImportError:
            raise InputError("to_open3d needs Open3D: pip install open3d") from None
        from .colors import cluster_colors

        f, vertices, faces = self._frame_geometry(frame, sequence)
        mesh = open3d.geometry.TriangleMesh(open3d.utility.Vector3dVector(vertices),
                                            open3d.utility.Vector3iVector(np.asarray(faces, dtype=np.int32)))
        mesh.vertex_colors = open3d.utility.Vector3dVector(cluster_colors(f.labels) / 255.0)
        mesh.compute_vertex_normals()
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
            "resolved_params": self.resolved_params().to_dict(),
            "timings": {k: round(float(v), 6) for k, v in self.timings.items()},
            "version": self.version,
            "input_options": dict(self.input_options),
            "labels_storage": "global" if self._global_labels() is not None else "per-frame",
            "units": {
                "lengths": "model units: the input's coordinates as read, never rescaled",
                "residual": "mean distance, in model units, between each vertex's position in the next frame "
                            "and where its cluster's rigid transform puts it",
                "transforms": "4x4 rigid transforms (rotation and translation, no scale) in model units",
            },
            "conventions": {
                "vectors": "column vectors: x' = T @ [x, y, z, 1]",
                "to_next": "motions.npz to_next/KEY[c] maps cluster c's vertices from frame k to frame k+1",
                "from_first": "motions.npz global/transforms[c, k] maps cluster c from frame 0 to frame k "
                              "(global mode)",
                "labels": "labels.npz KEY: int32 cluster id per vertex, -1 on no face; global mode stores one "
                          "array, 'global/labels', for every frame",
            },
        }

    def resolved_params(self) -> Params:
        """The values the stages ran with: :attr:`params` with every value that depends on
        the kind of input decided (:meth:`Params.resolve`; recorded in summary.json as
        ``resolved_params``, beside the parameters as given, which re-runs read)."""
        if self.sequence == "dynamic":
            kind = "dynamic"
        else:
            kind = "tracked" if self.params.unconstrained_method == "track" else "transfer"
        return self.params.resolve(kind).replace(sequence=self.params.sequence)

    def _global_labels(self) -> Optional[np.ndarray]:
        """The one labelling of every frame, for a global result whose frames share it."""
        if self.mode != "global" or not len(self.labels):
            return None
        first = np.asarray(self.labels[0])
        for lab in self.labels[1:]:
            if lab is not self.labels[0] and not np.array_equal(lab, first):
                return None
        return first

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
            shared = self._global_labels()
            labels = ([("global/labels", shared.astype(np.int32))] if shared is not None else
                      ((k, np.asarray(l, dtype=np.int32)) for k, l in zip(self.keys, self.labels)))
            write_npz(tmp / "labels.npz", labels, compress=True)
            write_npz(tmp / "motions.npz", self._motion_arrays())
            (tmp / "summary.json").write_text(json.dumps(self.summary(), indent=1))
            if export_meshes:
                if sequence is None:
                    raise InputError("export_meshes needs the input sequence")
                from .colors import write_colored_ply

                (tmp / "meshes").mkdir()
                for i, (key, labels) in enumerate(zip(self.keys, self.labels)):
                    vertices, faces = sequence.read(i)
                    write_colored_ply(tmp / "meshes" / f"{key}.ply", vertices, faces, labels)
        return out_dir

    def _motion_arrays(self) -> Iterable[Tuple[str, np.ndarray]]:
        for key, m in zip(self.keys, self.motions):
            yield f"cluster_ids/{key}", np.asarray(m.cluster_ids, dtype=np.int64)
            if m.to_next is not None:
                yield f"to_next/{key}", m.to_next
                yield f"residual/{key}", m.residual
        if self.global_transforms is not None:
            yield "global/cluster_ids", np.asarray(self.global_cluster_ids, dtype=np.int64)
            yield "global/transforms", self.global_transforms

    @classmethod
    def load(cls, out_dir: Union[str, Path]) -> "Segmentation":
        """Read a result folder written by :meth:`save`.

        Every file is checked: a damaged or foreign result raises :class:`InputError`
        naming the file and what is wrong in it.
        """
        out_dir = Path(out_dir)
        summary, where = read_summary(out_dir)
        keys, num_clusters = check_summary(summary, where)
        labels = read_labels(out_dir / "labels.npz", keys)
        arrays, gids, gT = read_motions(out_dir / "motions.npz", keys)
        motions = [FrameMotion(cluster_ids=ids, to_next=to_next, residual=residual) for ids, to_next, residual in arrays]
        events = summary_events(summary, where, len(keys))
        timings = summary_timings(summary, where)
        params = summary_params(summary, where)
        return cls(
            keys=keys, labels=labels, num_clusters=num_clusters, motions=motions,
            events=events, params=params, mode=summary["mode"],
            sequence=summary["sequence"], source=summary["input"], global_cluster_ids=gids,
            global_transforms=gT, timings=timings, version=str(summary.get("version", "")),
            input_options=summary_input_options(summary, where),
        )
