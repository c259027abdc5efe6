"""A re-meshed frame and its truth: where each new vertex came from on the original
surface, the positions and labels carried through it, and the files of a re-meshed
sequence (frames as PLY, ``truth.npz``) as ``rigidseg remesh`` writes them."""
from __future__ import annotations

import dataclasses
from typing import Optional, Sequence

import numpy as np

from ..errors import InputError

__all__ = ["RemeshedFrame", "true_positions", "carry_labels", "save_remeshed", "as_read_back", "load_truth"]


@dataclasses.dataclass
class RemeshedFrame:
    """One re-meshed frame and where its vertices came from.

    Attributes
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
    face : (n,) int64
        Face of the original mesh holding each new vertex's source point.
    bary : (n, 3) float64
        Barycentric coordinates of that point in ``face`` (rows sum to 1).
    """

    vertices: np.ndarray
    faces: np.ndarray
    face: np.ndarray
    bary: np.ndarray


def true_positions(frame: RemeshedFrame, original_vertices: np.ndarray,
                   original_faces: Optional[np.ndarray] = None) -> np.ndarray:
    """Positions of ``frame``'s source points on a frame of the original sequence.

    ``original_faces`` defaults to the faces the frame was made from, which are the same
    in every frame of a dynamic mesh; pass them when the frame only stores indices.
    """
    if original_faces is None:
        original_faces = getattr(frame, "_original_faces", None)
    if original_faces is None:
        raise InputError("true_positions needs the original faces")
    corners = np.asarray(original_vertices, dtype=np.float64)[np.asarray(original_faces)[frame.face]]
    return np.einsum("nk,nkd->nd", frame.bary, corners)


def carry_labels(frame: RemeshedFrame, original_labels: np.ndarray,
                 original_faces: Optional[np.ndarray] = None) -> np.ndarray:
    """Labels of the new vertices: the label of the corner with the largest barycentric weight."""
    if original_faces is None:
        original_faces = getattr(frame, "_original_faces")
    corners = np.asarray(original_faces)[frame.face]
    pick = corners[np.arange(len(frame.face)), np.argmax(frame.bary, axis=1)]
    return np.asarray(original_labels)[pick]


def save_remeshed(directory, frames: Sequence[RemeshedFrame], original_faces: np.ndarray,
                  original_frames: Optional[Sequence[np.ndarray]] = None,
                  original_labels: Optional[np.ndarray] = None) -> None:
    """Write ``frame_0000.ply`` ... and ``truth.npz`` into ``directory``.

    ``truth.npz`` holds ``original_faces`` and, per frame k, ``face_k`` and ``bary_k``;
    with ``original_frames`` also ``true_next_k`` (the true positions of frame k's
    vertices in frame k+1) and with ``original_labels`` the carried ``labels_k``
    (original labels may be (V,) or one row per frame).
    """
    import os

    from ..atomic import atomic_file
    from ..colors import write_colored_ply

    os.makedirs(directory, exist_ok=True)
    arrays = {"original_faces": np.asarray(original_faces, dtype=np.int64)}
    n = len(frames)
    for k, fr in enumerate(frames):
        path = os.path.join(directory, f"frame_{k:04d}.ply")
        write_colored_ply(path, fr.vertices, fr.faces, np.zeros(len(fr.vertices), dtype=np.int32))
        fr = as_read_back(fr, path)
        arrays[f"face_{k}"] = fr.face
        arrays[f"bary_{k}"] = fr.bary
        if original_frames is not None and k + 1 < n:
            arrays[f"true_next_{k}"] = true_positions(fr, original_frames[k + 1], original_faces)
        if original_labels is not None:
            lab = np.asarray(original_labels)
            lab = lab[k] if lab.ndim == 2 else lab
            arrays[f"labels_{k}"] = carry_labels(fr, lab, original_faces).astype(np.int32)
    with atomic_file(os.path.join(directory, "truth.npz")) as fh:
        np.savez_compressed(fh, **arrays)


def as_read_back(frame: RemeshedFrame, path) -> RemeshedFrame:
    """The frame as a reader will see the file ``path`` written from it.

    OpenMesh duplicates non-manifold vertices on reading (appended after the file's own
    vertices, at the same coordinates), which a random re-triangulation can produce. The
    truth must follow the vertices a segmentation of the file labels, so each appended
    duplicate takes the source point of the vertex it duplicates.
    """
    from ..io import read_mesh

    vertices, faces = read_mesh(path)
    n = len(frame.vertices)
    if len(vertices) == n:
        return frame
    from .. import _core

    not_duplicates = InputError(f"{path}: reads back with {len(vertices)} vertices that are not the "
                                f"{n} written plus duplicates")
    if len(vertices) < n:
        raise not_duplicates
    extra = np.ascontiguousarray(vertices[n:], dtype=np.float64)
    idx, d2 = _core.KdTree(np.ascontiguousarray(frame.vertices, dtype=np.float64)).k_nearest(extra, 1)
    origin = np.asarray(idx)[:, 0]
    if not np.all(np.asarray(d2)[:, 0] <= 1e-12 * (1.0 + np.abs(extra).max() ** 2)):
        raise not_duplicates
    keep = np.concatenate([np.arange(n), origin])
    return RemeshedFrame(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64),
                         frame.face[keep], frame.bary[keep])


def load_truth(directory) -> dict:
    """Read ``truth.npz`` written by :func:`save_remeshed` into a dict of arrays."""
    import os

    path = os.path.join(directory, "truth.npz")
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such file (write it with `rigidseg remesh`)")
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
