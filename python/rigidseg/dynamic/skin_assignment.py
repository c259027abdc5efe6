"""Vertex assignment by a skinning decomposition (an addition; global mode's last stage).

On smooth skin a vertex near a joint follows a blend of two bones' motions. A rigid
segmentation then gives such a band a cluster of its own (over the whole sequence the
blend fits it better than either bone), and parts that are one bone end up split into a
core and bands: on the smooth cheburashka, the body's 3,200 vertices (weights about
0.5 body, 0.5 shoulder near the arms) became four clusters. Ground truth built from
skinning weights (the optimal segmentation: each vertex to its largest-weight
bone) counts those bands as the bone that dominates them.

This stage estimates that directly: starting from the segmentation's clusters as bones,
it alternates, as the skinning-decomposition literature does (Le and Deng, SSDR, 2012),

1. the weights of every vertex over its cluster's bone and the bones of the clusters
   within two steps of it (non-negative, summing to one, at most ``max_influences``;
   C++ ``_core.blend_weights``), and
2. every bone's rigid motion from frame 0, fitted to what the other bones leave of its
   vertices' positions (a weighted Kabsch fit, all bones at once),

then gives each vertex to its largest-weight bone. Clusters are made connected again
(pieces join the adjacent cluster whose bone explains them best) and clusters under the
minimum size are absorbed; no cluster is created.

The price is rigidity: a band given to the dominant bone is explained worse by that
bone's rigid motion than by a motion of its own, so the rigid reconstruction error
(ERMS) of the labels rises (measured in ``bench/bench_quality.py``).
"""
from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from .. import _core
from .motions import best_rigid_motions, motions_from_moments

__all__ = ["skinning_weights", "skinning_labels"]


def _cluster_neighbours(labels: np.ndarray, edges: np.ndarray, k: int, rings: int = 1) -> np.ndarray:
    """``(k, k)`` bool: clusters at most ``rings`` steps apart on the cluster adjacency
    graph (1: those that share a mesh edge), and each cluster with itself."""
    adj = np.eye(k, dtype=bool)
    a, b = labels[edges[:, 0]], labels[edges[:, 1]]
    adj[a, b] = True
    adj[b, a] = True
    step = adj.astype(np.int64)
    out = step.copy()
    for _ in range(rings - 1):
        out = ((out @ step) > 0).astype(np.int64)
    return out > 0


def _candidates(dominant: np.ndarray, adj: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """CSR candidate bones of every vertex: its dominant bone first, then the others of
    the dominant bone's row of ``adj`` in increasing order. First, because the weight
    solve breaks exact ties (bones with the same motion, e.g. still parts) towards the
    earlier candidate: a vertex then stays with its own bone."""
    k = adj.shape[0]
    table = np.full((k, k), -1, dtype=np.int64)  # row d: d, then its other candidates
    for d in range(k):
        others = np.flatnonzero(adj[d])
        row = np.concatenate([[d], others[others != d]])
        table[d, :row.size] = row
    chosen = table[dominant]
    counts = (chosen >= 0).sum(axis=1)
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return indptr, chosen[chosen >= 0]  # row-major: each vertex's candidates in order


def _fit_bones(rest: np.ndarray, targets: np.ndarray, weights: np.ndarray, rotations: np.ndarray,
               translations: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Every bone's motion fitted to its vertices' positions minus the other bones' share.

    For bone j and vertex v of weight w > 0: the target ``(y_v - sum_{i != j} w_i x_i) / w``
    with Kabsch weight ``w^2`` (the least-squares fit of ``w (R p + t)`` to the remainder).
    All bones at once, from the same current motions (Jacobi); the moments are summed in
    C++ (``_core.blend_bone_moments``). A bone with no vertex keeps its motion."""
    n_frames, k = rotations.shape[:2]
    moments = _core.blend_bone_moments(rest, targets, np.ascontiguousarray(rotations.reshape(-1, 9)),
                                       np.ascontiguousarray(translations.reshape(-1, 3)), weights)
    r, t = motions_from_moments(*moments, n_frames)
    used = moments[0] > 0
    rotations = rotations.copy()
    translations = translations.copy()
    rotations[:, used] = r[:, used]
    translations[:, used] = t[:, used]
    return rotations, translations


#: Candidate bones of a vertex: clusters within this many steps of its dominant one.
#: Two, because a band between a part and a joint's far side is often not adjacent to
#: the bone that moves it (``docs/decisions.md``).
CANDIDATE_RINGS = 2


def skinning_weights(frames: np.ndarray, labels: np.ndarray, edges: np.ndarray, *, iterations: int = 10,
                     max_influences: int = 4, rings: int = CANDIDATE_RINGS
                     ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Skinning decomposition started from a segmentation's clusters.

    Parameters
    ----------
    frames : numpy.ndarray ``(F, n, 3)``; frame 0 is the rest pose.
    labels : numpy.ndarray ``(n,)`` int clusters 0..K-1 (the initial bones).
    edges : numpy.ndarray ``(E, 2)`` mesh edges (which clusters are neighbours).
    iterations : int
        Weight and bone steps, alternated.
    max_influences : int
        Bones per vertex at most.
    rings : int
        A vertex's candidate bones: the clusters within this many steps of its dominant
        bone's cluster on the cluster adjacency graph (:data:`CANDIDATE_RINGS`).

    Returns
    -------
    weights ``(n, K)``, rotations ``(F, K, 3, 3)``, translations ``(F, K, 3)``.
    """
    frames = np.ascontiguousarray(frames, dtype=np.float64)
    labels = np.asarray(labels, dtype=np.int64)
    n_frames, n = frames.shape[:2]
    k = int(labels.max()) + 1
    rest = frames[0]
    rotations, translations = best_rigid_motions(rest, frames, labels)
    adj = _cluster_neighbours(labels, np.asarray(edges, dtype=np.int64), k, rings)
    weights = np.zeros((n, k))
    weights[np.arange(n), labels] = 1.0
    targets = frames.reshape(-1, 3)
    for _ in range(iterations):
        indptr, cand = _candidates(np.argmax(weights, axis=1), adj)
        weights = np.asarray(_core.blend_weights(
            rest, targets, np.ascontiguousarray(rotations.reshape(-1, 9)),
            np.ascontiguousarray(translations.reshape(-1, 3)), indptr, cand, int(max_influences)))
        rotations, translations = _fit_bones(rest, targets, weights, rotations, translations)
    return weights, rotations, translations


def skinning_labels(frames: np.ndarray, labels: np.ndarray, edges: np.ndarray, *, iterations: int = 10,
                    max_influences: int = 4, rings: int = CANDIDATE_RINGS) -> np.ndarray:
    """Each vertex to its largest-weight bone of :func:`skinning_weights`, clusters made
    connected again (:func:`rigidseg.dynamic.boundary.enforce_connected`, pieces to the adjacent
    bone that explains them best).

    A vertex whose new bone's cluster does not reach it (it would land in a piece apart
    from the one that holds most of that cluster's own vertices) keeps its cluster
    first: two bones can carry the same motion (the pieces of one joint set, or parts that never move against each
    other), and candidates two steps away would otherwise take over a whole part that
    touches neither.

    Parameters
    ----------
    frames, labels, edges, iterations, max_influences, rings : as :func:`skinning_weights`.

    Returns
    -------
    numpy.ndarray ``(n,)`` int64 labels in 0..K-1 (some may be empty).
    """
    from .boundary import enforce_connected, motion_costs

    weights, rotations, translations = skinning_weights(frames, labels, edges, iterations=iterations,
                                                        max_influences=max_influences, rings=rings)
    dominant = np.argmax(weights, axis=1).astype(np.int64)
    start = np.asarray(labels, dtype=np.int64)
    stray = ~_at_home(dominant, start, edges)
    dominant[stray] = start[stray]
    cost = motion_costs(frames, rotations, translations)
    return enforce_connected(dominant, edges, cost)


def _at_home(labels: np.ndarray, start: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """True for the vertices in their label's home piece: of the label's connected
    pieces, the one holding most of the vertices that had the label at the start
    (ties: the lowest piece id; a label with none of them: its largest piece)."""
    pieces = np.asarray(_core.connected_pieces(labels, edges), dtype=np.int64)
    n_pieces = int(pieces.max()) + 1
    piece_label = np.zeros(n_pieces, dtype=np.int64)
    piece_label[pieces] = labels
    size = np.bincount(pieces, minlength=n_pieces)
    kept = np.bincount(pieces[labels == start], minlength=n_pieces)
    home = np.full(int(labels.max()) + 1, -1, dtype=np.int64)
    # the first piece in this order wins its label
    for p in np.lexsort((np.arange(n_pieces), -size, -kept)):
        if home[piece_label[p]] < 0:
            home[piece_label[p]] = p
    return home[labels] == pieces
