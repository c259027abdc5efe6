"""Split and merge moves of boundary refinement, at a fixed cluster count or not.

Boundary moves alone stop in a local optimum when a cluster straddles an articulation
while two others share one rigid part. :func:`split_two` cuts a cluster in two by a
2-motion k-means, :func:`swap_candidates` ranks the merges of adjacent pairs and the
splits that :func:`rigidseg.dynamic.boundary.refine_labels` tries together (one merge,
one split: the count stays), and :func:`merge_rigid` merges adjacent clusters whose
union still moves rigidly.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from .data_cost import VertexCosts, cluster_cost, cluster_own_costs
from .label_graph import compact_labels, enforce_connected
from .motions import best_rigid_motions, vertex_frames

__all__ = ["split_two", "swap_candidates", "merge_rigid"]


def split_two(v: np.ndarray, members: np.ndarray, edges: np.ndarray, reference: int,
               rounds: int = 6) -> Optional[np.ndarray]:
    """Split cluster ``members`` (vertex indices) in two by 2-motion k-means.

    Seeds: the sign of the first principal component of the vertices' residual
    trajectories under the cluster's own motion. Returns a boolean mask over ``members``
    (the second part, connected) or None when no useful split exists.
    """
    sub = vertex_frames(v, members)
    m = members.size
    if m < 8:
        return None
    zero = np.zeros(m, dtype=np.int64)
    r, t = best_rigid_motions(sub[reference], sub, zero)
    pred = sub[reference] @ np.swapaxes(r[:, 0], -1, -2) + t[:, 0, None, :]
    res = np.transpose(sub - pred, (1, 0, 2)).reshape(m, -1)
    res = res - res.mean(axis=0)
    _, vecs = np.linalg.eigh(res.T @ res)       # first principal direction
    part = (res @ vecs[:, -1] > 0).astype(np.int64)
    local = np.full(v.shape[1], -1, dtype=np.int64)
    local[members] = np.arange(m)
    inner = edges[(local[edges[:, 0]] >= 0) & (local[edges[:, 1]] >= 0)]
    inner = local[inner]
    costs = VertexCosts(sub, reference)  # the same frames every round
    for _ in range(rounds):
        if part.min() == part.max():
            return None
        rr, tt = best_rigid_motions(sub[reference], sub, part)
        cost = costs(rr, tt)
        new = np.argmin(cost, axis=1)
        if new.min() == new.max():
            return None
        new = enforce_connected(new, inner, cost)
        if np.array_equal(new, part):
            break
        part = new
    if part.min() == part.max():
        return None
    # the principal direction's sign is arbitrary (rounding can flip it): the second
    # part is always the one without the first member
    return part.astype(bool) if part[0] == 0 else part == 0


def swap_candidates(v, lab, k, edges, reference, max_splits=4, costs=None):
    """The merges of adjacent pairs, least added cost first, and the splits of the
    ``max_splits`` costliest clusters, most saved cost first; ``costs``: a
    :class:`rigidseg.dynamic.data_cost.VertexCosts` of ``v`` and ``reference`` already made.

    Returns ``(merges, splits, total)``: ``(added cost, a, b)`` rows, ``(saved cost,
    cluster, vertices of its second part)`` rows and the labelling's summed data cost.
    """
    own = cluster_own_costs(v, lab, k, reference, costs)
    a, b = lab[edges[:, 0]], lab[edges[:, 1]]
    cross = a != b
    pairs = np.unique(np.sort(np.stack([a[cross], b[cross]], axis=1), axis=1), axis=0)
    merges = []
    for pa, pb in pairs:
        merged = cluster_cost(v, (lab == pa) | (lab == pb), reference)
        merges.append((merged - own[pa] - own[pb], int(pa), int(pb)))
    merges.sort()
    splits = []
    for c in np.argsort(-own)[:max_splits]:
        members = np.nonzero(lab == c)[0]
        part = split_two(v, members, edges, reference)
        if part is None:
            continue
        sub = np.zeros(lab.size, dtype=bool)
        sub[members[part]] = True
        rest = np.zeros(lab.size, dtype=bool)
        rest[members[~part]] = True
        gain = own[c] - cluster_cost(v, sub, reference) - cluster_cost(v, rest, reference)
        splits.append((gain, int(c), members[part]))
    splits.sort(key=lambda x: -x[0])
    return merges, splits, float(own.sum())


def merge_rigid(v, lab, edges, reference, tol_sq):
    """Merge adjacent clusters while their union still moves rigidly.

    Repeatedly merges the adjacent pair whose union has the smallest mean squared
    residual per vertex and frame, as long as it is at most ``tol_sq``. Returns labels
    0..K'-1.
    """
    n_frames = v.shape[0]
    while True:
        k = int(lab.max()) + 1
        if k < 2:
            return lab
        a, b = lab[edges[:, 0]], lab[edges[:, 1]]
        cross = a != b
        pairs = np.unique(np.sort(np.stack([a[cross], b[cross]], axis=1), axis=1), axis=0)
        if len(pairs) == 0:
            return lab
        size = np.bincount(lab, minlength=k)
        best, best_pair = np.inf, None
        for pa, pb in pairs:
            mask = (lab == pa) | (lab == pb)
            msq = cluster_cost(v, mask, reference) / (n_frames * (size[pa] + size[pb]))
            if msq < best:
                best, best_pair = msq, (pa, pb)
        if best > tol_sq:
            return lab
        pa, pb = best_pair
        lab = np.where(lab == pb, pa, lab)
        lab = compact_labels(lab)[0]
