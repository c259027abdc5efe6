"""Rigid motions of labelled clusters: least-squares (Kabsch) fits from one frame to
others, shared by the stages and the evaluation (ERMS)."""
from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from .. import _core
from ..segmentation import FrameMotion
from .clustering import dense_labels


def frame_motion(ref: np.ndarray, nxt: np.ndarray, labels: np.ndarray) -> FrameMotion:
    """Each cluster's rigid transform from ``ref`` to ``nxt`` (the next frame's positions
    of the same vertices) and its residual error."""
    ids, dense = dense_labels(labels)
    T, _, mean = _core.fit_cluster_motions(ref, np.ascontiguousarray(nxt), dense, len(ids))
    return FrameMotion(cluster_ids=ids, to_next=T[:, 0], residual=mean[:, 0])


def vertex_frames(frames: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """``frames[:, vertices]`` (``vertices``: indices or a boolean mask) as a C-contiguous
    ``(F, m, 3)`` array. Indexing the second axis directly lays the result out vertex by
    vertex, and every fit would then copy it again."""
    index = np.flatnonzero(vertices) if vertices.dtype == bool else vertices
    return np.take(frames, index, axis=1)


def best_rigid_motions(source: np.ndarray, target: np.ndarray, labels: np.ndarray,
                       weights: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Least-squares rigid motion of every cluster (Kabsch), vectorised over frames.

    Parameters
    ----------
    source : numpy.ndarray  ``(n, 3)`` points of the reference frame.
    target : numpy.ndarray  ``(n, 3)`` or ``(F, n, 3)`` the same points later.
    labels : numpy.ndarray  ``(n,)`` int cluster 0..K-1 of every point.
    weights : numpy.ndarray, optional ``(n,)`` non-negative point weights.

    Returns
    -------
    rotations : numpy.ndarray ``(F, K, 3, 3)`` (``F = 1`` for a single target).
    translations : numpy.ndarray ``(F, K, 3)``: ``target ~ R source + t``.
    """
    p = np.asarray(source, dtype=np.float64)
    q = np.asarray(target, dtype=np.float64)
    if q.ndim == 2:
        q = q[None]
    labels = np.asarray(labels, dtype=np.int64)
    n = p.shape[0]
    if q.shape[1:] != p.shape or p.shape != (n, 3) or labels.shape != (n,):
        raise ValueError(f"source (n, 3), target (F, n, 3), labels (n,) expected, shapes "
                         f"are {p.shape}, {q.shape}, {labels.shape}")
    k = int(labels.max()) + 1
    w = np.zeros(0) if weights is None else np.ascontiguousarray(weights, dtype=np.float64)
    n_frames = q.shape[0]
    # one pass in C++ over the points, reading the frames as they lie (F, n, 3)
    moments = _core.kabsch_moments(
        np.ascontiguousarray(p), np.ascontiguousarray(q).reshape(-1, 3), np.ascontiguousarray(labels), k, w)
    return motions_from_moments(*moments, n_frames)


def motions_from_moments(mass: np.ndarray, source_sum: np.ndarray, target_sum: np.ndarray, cross: np.ndarray,
                         n_frames: int) -> Tuple[np.ndarray, np.ndarray]:
    """Kabsch fits from additive moments (``_core.kabsch_moments`` and
    ``_core.blend_bone_moments`` give them): ``(F, K, 3, 3)`` rotations and ``(F, K, 3)``
    translations, one 3x3 SVD per cluster and frame in C++ (``_core.kabsch_motions``;
    a cluster of zero mass keeps the identity)."""
    k = mass.shape[0]
    r, t = _core.kabsch_motions(np.asarray(mass, dtype=np.float64), source_sum, target_sum, cross, int(n_frames))
    return r.reshape(n_frames, k, 3, 3), t.reshape(n_frames, k, 3)
