"""Whole-sequence stage of global mode: absorb, split, refine (issue 3).

The paper's global mode only ever splits, window by window, with the one-ring motion
distances of that window. Two failures follow on articulated data, both measured on the
skinned characters (``bench/bench_quality.py``):

* a part that moves against its neighbour in only a few windows, or only slightly, is
  never split off (the eigengap of that window is too small), so two bones end up in one
  cluster;
* boundary moves and connectivity repairs leave pieces smaller than the minimum cluster
  size.

This stage looks at the clusters over the whole sequence (on evenly spaced frames) with
the data cost of :mod:`rigidseg.boundary`: the squared distance between each vertex's
trajectory and its cluster's best rigid motion from frame 0.

1. **Absorb**: a cluster with fewer than ``min_vertices`` vertices joins the adjacent
   cluster whose motion explains it best.
2. **Split**: each cluster is cut in two by 2-motion k-means (connected pieces), and the
   cut is kept when it divides the cluster's cost by at least ``gain``. The test is a
   ratio, so it needs no length scale. A cluster that straddles a joint has two nearly
   rigid halves, and the ratio is large: over 10^9 on rigid skinning and 14-15 on smooth
   skin. Cutting a part that is merely soft leaves two soft halves, and the ratio stays
   near 1.5-2.7 on every shared character. The default gain of 5 sits between the two.
3. **Merge** (off by default, ``sequence_merge_gain``): adjacent clusters join while one
   rigid motion explains each of them within ``gain`` times its own cost, the split's
   mirror for the soft parts that the frame loop cut without a joint.
4. The boundary refinement of :mod:`rigidseg.boundary`, then absorption once more.
"""

from __future__ import annotations

from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

from .boundary import _cluster_cost, _split_two, cluster_motions, motion_costs
from .clustering import cluster_adjacency, dense_labels

__all__ = ["absorb_small", "split_by_gain", "merge_by_fit", "merge_static"]


def _own_costs(frames: np.ndarray, dense: np.ndarray, k: int) -> Tuple[np.ndarray, np.ndarray]:
    r, t = cluster_motions(frames, dense)
    cost = motion_costs(frames, r, t)
    own = np.bincount(dense, weights=cost[np.arange(dense.size), dense], minlength=k)
    return cost, own


def absorb_small(frames: np.ndarray, labels: np.ndarray, edges: np.ndarray, min_vertices: int,
                 log: Optional[Callable[[dict], None]] = None) -> np.ndarray:
    """Join every cluster under ``min_vertices`` vertices to its best adjacent cluster.

    Parameters
    ----------
    frames : numpy.ndarray ``(F, n, 3)``; frame 0 is the reference.
    labels : numpy.ndarray ``(n,)`` cluster ids (any values; every vertex labelled).
    edges : numpy.ndarray ``(E, 2)`` mesh edges.
    min_vertices : int
    log : callable, optional
        Called with ``{"type": "merge", "cluster": kept, "with": gone, "reason": "small"}``.

    Returns
    -------
    numpy.ndarray ``(n,)`` labels with the same id values (the absorbing cluster's id kept).
    A small cluster with no neighbour (its own mesh component) stays.
    """
    labels = np.asarray(labels, dtype=np.int64).copy()
    stuck = set()
    while True:
        ids, dense = dense_labels(labels)
        size = np.bincount(dense, minlength=ids.size)
        small = [c for c in np.argsort(size, kind="stable")
                 if size[c] < min_vertices and int(ids[c]) not in stuck]
        if not small or ids.size < 2:
            return labels
        c = int(small[0])
        a, b = dense[edges[:, 0]], dense[edges[:, 1]]
        near = np.unique(np.concatenate([b[a == c], a[b == c]]))
        near = near[near != c]
        if near.size == 0:
            stuck.add(int(ids[c]))
            continue
        members = dense == c
        # only the small cluster's vertices under its neighbours' motions are needed
        r, t = cluster_motions(frames, dense)
        cost = motion_costs(frames[:, members], r[:, near], t[:, near])
        best = int(near[np.argmin(cost.sum(axis=0))])
        labels[members] = ids[best]
        if log:
            log({"type": "merge", "cluster": int(ids[best]), "with": int(ids[c]), "reason": "small"})


def split_by_gain(frames: np.ndarray, labels: np.ndarray, edges: np.ndarray, min_vertices: int,
                  gain: float, new_id: Callable[[], int],
                  log: Optional[Callable[[dict], None]] = None) -> np.ndarray:
    """Split clusters in two while a cut divides a cluster's rigid cost by ``gain``.

    Parameters
    ----------
    frames : numpy.ndarray ``(F, n, 3)``; frame 0 is the reference.
    labels : numpy.ndarray ``(n,)`` cluster ids.
    edges : numpy.ndarray ``(E, 2)``.
    min_vertices : int
        Both pieces of a cut must have at least this many vertices.
    gain : float
        Required ratio of the cluster's cost to the summed cost of its two pieces (> 1).
    new_id : callable
        Returns a fresh cluster id for the smaller piece (the larger keeps the id).
    log : callable, optional
        Called with ``{"type": "split", "cluster": id, "into": [id, new], "gain": ratio}``.

    Returns
    -------
    numpy.ndarray ``(n,)`` labels; every piece connected (pieces come from
    :func:`rigidseg.boundary._split_two`, which keeps them connected).
    """
    labels = np.asarray(labels, dtype=np.int64).copy()
    rejected: Dict[int, int] = {}  # cluster id -> membership hash at which no cut passed
    while True:
        ids, dense = dense_labels(labels)
        _, own = _own_costs(frames, dense, ids.size)
        accepted = False
        for c in np.argsort(-own, kind="stable"):
            cid = int(ids[c])
            members = np.nonzero(dense == c)[0]
            key = hash(members.tobytes())
            if members.size < 2 * min_vertices or own[c] <= 0 or rejected.get(cid) == key:
                continue
            part = _split_two(frames, members, edges, 0)
            if part is not None and min(int(part.sum()), int((~part).sum())) >= min_vertices:
                first = np.zeros(dense.size, dtype=bool)
                first[members[part]] = True
                second = np.zeros(dense.size, dtype=bool)
                second[members[~part]] = True
                after = _cluster_cost(frames, first, 0) + _cluster_cost(frames, second, 0)
                ratio = own[c] / after if after > 0 else np.inf
                if ratio >= gain:
                    smaller = first if first.sum() <= second.sum() else second
                    fresh = int(new_id())
                    labels[smaller] = fresh
                    if log:
                        log({"type": "split", "cluster": cid, "into": [cid, fresh],
                             "gain": float(min(ratio, 1e12)), "reason": "sequence"})
                    accepted = True
                    break
            rejected[cid] = key
        if not accepted:
            return labels


def merge_by_fit(frames: np.ndarray, labels: np.ndarray, edges: np.ndarray, gain: float,
                 log: Optional[Callable[[dict], None]] = None) -> np.ndarray:
    """Merge adjacent clusters while one rigid motion explains each of them within ``gain``.

    For an adjacent pair (a, b), the union's best rigid motion from frame 0 is fitted,
    and each side's cost under it (the summed squared distance between its vertices'
    trajectories and that motion) is divided by the side's cost under its own motion.
    The pair's factor is the larger of the two, so a small part that moves against a
    large soft neighbour is not swallowed: the union's motion is the neighbour's, and
    the small part's factor is large. Two rigid parts that move apart give factors of
    order 1e10 and more (their own costs are round-off); two halves of one rigid part
    give 1. On smooth skin the factors overlap: merges of pieces of one optimal part
    gave 1.6-2.9 on the shared characters and their re-triangulations, but merges of
    parts the truth separates gave 1.8-2.8 too (``docs/method.md``, "Triangulation"),
    which is why it is off by default on dynamic meshes. The pair with the lowest
    factor under ``gain`` merges first (the larger cluster's id is kept), then factors
    are fitted again, until none is under.

    Parameters
    ----------
    frames : numpy.ndarray ``(F, n, 3)``; frame 0 is the reference.
    labels : numpy.ndarray ``(n,)`` cluster ids.
    edges : numpy.ndarray ``(E, 2)``.
    gain : float (> 1)
    log : callable, optional
        Called with ``{"type": "merge", "cluster": kept, "with": gone, "reason": "fit",
        "factor": f}``.

    Returns
    -------
    numpy.ndarray ``(n,)`` labels (merged clusters are connected: only adjacent pairs merge).
    """
    labels = np.asarray(labels, dtype=np.int64).copy()
    # the closed-form costs cancel terms of the size of the squared coordinates: their
    # round-off, per vertex over the frames, is the floor under which costs mean nothing
    floor = 1e-12 * float(np.max(np.sum(frames * frames, axis=2))) * frames.shape[0]
    factors: Dict[Tuple[int, int], float] = {}  # by cluster ids: a merge only changes the kept one's pairs
    while True:
        ids, dense = dense_labels(labels)
        k = ids.size
        if k < 2:
            return labels
        own_cost = None
        pairs = cluster_adjacency(dense, edges, frames[0], k)[0]
        best = None
        for p, q in pairs:
            key = (int(ids[p]), int(ids[q]))
            if key not in factors:
                if own_cost is None:
                    cost, _ = _own_costs(frames, dense, k)
                    own_cost = cost[np.arange(dense.size), dense]
                members = np.flatnonzero((dense == p) | (dense == q))
                sub = frames[:, members]
                r, t = cluster_motions(sub, np.zeros(members.size, dtype=np.int64))
                under = motion_costs(sub, r, t)[:, 0]
                side = dense[members] == p
                factors[key] = max(_factor(under[side], own_cost[members[side]], floor),
                                   _factor(under[~side], own_cost[members[~side]], floor))
            factor = factors[key]
            if factor < gain and (best is None or factor < best[0]):
                best = (factor, int(p), int(q))
        if best is None:
            return labels
        factor, p, q = best
        size = np.bincount(dense, minlength=k)
        keep, gone = (p, q) if (size[p], -p) >= (size[q], -q) else (q, p)
        labels[dense == gone] = ids[keep]
        factors = {key: f for key, f in factors.items() if not {int(ids[keep]), int(ids[gone])} & set(key)}
        if log:
            log({"type": "merge", "cluster": int(ids[keep]), "with": int(ids[gone]), "reason": "fit",
                 "factor": float(factor)})


def _factor(under: np.ndarray, own: np.ndarray, floor: float) -> float:
    """Cost under the union's motion over the side's own cost, both raised by the
    round-off floor per vertex (so an exactly rigid union gives 1, not round-off over
    round-off)."""
    extra = floor * under.size
    return (float(under.sum()) + extra) / (float(own.sum()) + extra)


#: merge_static: the union's extra residual in any one frame of the window may exceed the
#: tolerance by this factor (rms). Measured (time-varying FAE mean / worst frame): at 1.5
#: wolf smooth 7.2 / 21.4, wolf rigid 0.6 / 7.3, cheburashka smooth 26.5 / 68.7; without
#: the bound (as at 2.0) 7.9 / 36.7, 1.4 / 32.3, 26.5 / 68.7. The per-frame bound alone
#: (0.12-0.15, no average) either raised the smooth wolf's mean (10.2% at 0.12) or merged
#: slow parts of the rigid procedural figure (0.15).
WORST_FRAME_FACTOR = 1.5


#: merge_static, bridges: one rigid motion may explain two clusters that move together and
#: the smaller band between them at most this factor worse than their own three motions.
#: A safety net against a rigid part moving between two still ones, which gives orders of
#: magnitude more (1e10 on the rigid wolf; its own cost is zero); the bands of smooth skin
#: merged on the shared animations give 1.6-6. Measured (time-varying FAE worst / mean):
#: at 1.8 the smooth wolf keeps a band apart (21.4 / 6.8); 2.2-2.6 give 11.5 / 5.8 and
#: cheburashka smooth 68.7 / 25.0; 3.5-100 the same and cheburashka 68.7 / 24.1; the
#: rigid variants and the cylinder are unchanged over the whole range.
BRIDGE_RATIO = 10.0


def merge_static(reference: np.ndarray, targets: np.ndarray, labels: np.ndarray, edges: np.ndarray,
                 ratio: float, tolerance: float, mean_edge: float, *,
                 bridges: bool = True) -> Tuple[np.ndarray, List[Tuple[int, int]]]:
    """Merge adjacent clusters that do not move against each other over one window.

    The time-varying segmentation of ``method = "global-merge"``: the global clusters are
    the finest parts over the sequence, and a frame's optimal parts are the joint sets of
    its window, i.e. unions of parts whose relative motion stays constant there. Two
    adjacent clusters merge when one rigid motion explains their union almost as well as
    their own two motions: the union's cost (squared residual summed over the window's
    frames and vertices) is at most ``ratio`` times the sum of their costs, or exceeds
    it by at most ``tolerance`` mean edge lengths rms per vertex and frame over the window
    and by at most ``WORST_FRAME_FACTOR`` times that in each of its frames (which also
    merges exactly rigid parts, whose costs are zero). The per-frame bound catches parts
    that start moving against each other in the window's last frame, which the truth
    separates already and the window's average hid (the smooth wolf's worst frame 36.7%
    -> 21.4%, the rigid wolf's 32.3% -> 7.3%, means lower). The pair adding the least cost per
    vertex merges first, then costs are re-fitted, until no pair qualifies.

    ``bridges``: on smooth skin, the global segmentation has clusters of their own for
    bands between parts (the blend of two bones' motions fits them best over the whole
    sequence). In a window where a neighbouring part moves, such a band deforms, so
    neither side merges with it, and two parts that move together stay apart. When no
    adjacent pair qualifies, two clusters that do not touch but pass the same test
    merge together with a cluster between them that is smaller than both, if one motion
    explains the three at most ``BRIDGE_RATIO`` times worse than their own motions.

    Parameters
    ----------
    reference : numpy.ndarray ``(n, 3)`` the window's first frame.
    targets : numpy.ndarray ``(m * n, 3)`` its other frames, frame-major.
    labels : numpy.ndarray ``(n,)`` cluster ids (-1: no face).
    edges : numpy.ndarray ``(E, 2)``.
    ratio : float (>= 1)
    tolerance : float (mean edge lengths)
    mean_edge : float
    bridges : bool

    Returns
    -------
    labels : numpy.ndarray ``(n,)``; a merge keeps the largest cluster's id.
    merges : list of (kept, gone) id pairs, in order.
    """
    labels = np.asarray(labels, dtype=np.int64).copy()
    window = _Window(reference, targets)
    floor = (tolerance * mean_edge) ** 2  # per vertex and frame
    merges: List[Tuple[int, int]] = []
    while True:
        ids, dense = dense_labels(labels)
        k = len(ids)
        if k < 2:
            return labels, merges
        pairs, centers, _, _ = cluster_adjacency(dense, edges, reference, k)
        if len(pairs) == 0:
            return labels, merges
        size = np.bincount(dense[dense >= 0], minlength=k).astype(np.float64)
        own, union, parts, worst = window.pair_costs(dense, k, pairs, centers, size)
        ok, per_vertex = _static(union, parts, worst, size[pairs[:, 0]] + size[pairs[:, 1]], ratio, floor,
                                 window.frames)
        group = None
        if ok.any():
            cand = np.flatnonzero(ok)
            p = int(cand[np.argmin(per_vertex[cand])])  # first minimum: deterministic
            group = [int(pairs[p, 0]), int(pairs[p, 1])]
        elif bridges:
            group = _bridge(window, dense, k, pairs, centers, size, own, ratio, floor)
        if group is None:
            return labels, merges
        keep = max(group, key=lambda c: (size[c], -c))
        for g in group:
            if g != keep:
                labels[labels == ids[g]] = ids[keep]
                merges.append((int(ids[keep]), int(ids[g])))


class _Window:
    """A window's frames and the per-frame rigid costs of clusters and of their unions."""

    def __init__(self, reference: np.ndarray, targets: np.ndarray):
        self.reference = reference
        self.n = reference.shape[0]
        self.frames = max(1, targets.shape[0] // max(1, self.n))
        self.targets = [np.ascontiguousarray(targets[f * self.n:(f + 1) * self.n]) for f in range(self.frames)]

    def _residuals(self, dense, k, pairs, centers):
        from . import _core

        return [np.asarray(_core.cluster_pair_distances(self.reference, t, dense, k, pairs, centers,
                                                        distance="residual", length_unit=1.0, local_frame=True))
                for t in self.targets]

    def pair_costs(self, dense, k, pairs, centers, size, own=None):
        """Per pair: the union's cost over the window, the sum of the two clusters' own,
        and the worst frame's extra cost; also the clusters' own cost in each frame,
        ``(frames, k)``. One fit gives both costs: the residual of a cluster paired with
        itself is its own (moments are additive, so the "union" doubles them and fits the
        same motion). Frame by frame (each frame's motions are fitted on their own, so
        the window's costs are the sums). ``own`` from an earlier call on the same labels
        is reused: only the unions are fitted then.

        Returns ``(own, union, parts, worst)``.
        """
        n_union = size[pairs[:, 0]] + size[pairs[:, 1]]
        if own is None:
            own_pairs = np.repeat(np.arange(k, dtype=np.int64)[:, None], 2, axis=1)
            fits = self._residuals(dense, k, np.concatenate([own_pairs, pairs]),
                                   np.concatenate([np.zeros((k, 3)), centers]))
            own = np.stack([size * msq[:k] for msq in fits])
            unions = [msq[k:] for msq in fits]
        else:
            unions = self._residuals(dense, k, pairs, centers)
        union = np.zeros(len(pairs))
        parts = np.zeros(len(pairs))
        worst = np.zeros(len(pairs))
        for own_f, msq in zip(own, unions):
            union_f = n_union * msq
            parts_f = own_f[pairs[:, 0]] + own_f[pairs[:, 1]]
            union += union_f
            parts += parts_f
            worst = np.maximum(worst, union_f - parts_f)
        return own, union, parts, worst

    def group_ratio(self, dense, k, group, size, own) -> float:
        """One motion for the union of ``group`` against their own motions (``own``, the
        clusters' per-frame costs from pair_costs), over the window."""
        merged = np.where(np.isin(dense, group), group[0], dense)
        together = float(np.sum(size[group]))
        union = sum(together * float(msq[0]) for msq in self._residuals(
            merged, k, np.array([[group[0], group[0]]], dtype=np.int64), np.zeros((1, 3))))
        return union / max(float(own[:, group].sum()), 1e-300)


def _static(union, parts, worst, n_union, ratio, floor, frames):
    """The merge test (see merge_static) and the extra cost per vertex."""
    extra = union - parts
    ok = (union <= ratio * parts) | ((extra <= n_union * frames * floor)
                                     & (worst <= n_union * floor * WORST_FRAME_FACTOR ** 2))
    return ok, extra / n_union


def _bridge(window: _Window, dense, k, pairs, centers, size, own, ratio, floor) -> Optional[List[int]]:
    """The bridged merge of merge_static: clusters (a, c), not adjacent, with a common
    neighbour b smaller than both, that pass the merge test, the one adding the least
    cost per vertex, if one motion explains a, b and c within BRIDGE_RATIO. Returns
    [a, c, b] (dense indices) or None."""
    bridged, via = _bridged_pairs(pairs, k)
    if len(bridged):
        thin = size[via[:, 2]] < np.minimum(size[bridged[:, 0]], size[bridged[:, 1]])
        bridged, via = bridged[thin], via[thin]
    if not len(bridged):
        return None
    mid = 0.5 * (centers[via[:, 0]] + centers[via[:, 1]])
    _, union, parts, worst = window.pair_costs(dense, k, bridged, mid, size, own)
    ok, per_vertex = _static(union, parts, worst, size[bridged[:, 0]] + size[bridged[:, 1]], ratio, floor,
                             window.frames)
    for q in np.flatnonzero(ok)[np.argsort(per_vertex[ok], kind="stable")]:
        group = [int(bridged[q, 0]), int(bridged[q, 1]), int(via[q, 2])]
        if window.group_ratio(dense, k, group, size, own) <= BRIDGE_RATIO:
            return group
    return None


def _bridged_pairs(pairs: np.ndarray, k: int) -> Tuple[np.ndarray, np.ndarray]:
    """Clusters a < c that do not touch but share a neighbour b: ``(P, 2)`` pairs, and
    ``(P, 3)`` rows (index of the pair a-b, index of the pair b-c, b) for the lowest
    such b."""
    index = {(int(a), int(b)): i for i, (a, b) in enumerate(pairs)}
    neighbours: List[List[int]] = [[] for _ in range(k)]
    for a, b in pairs:
        neighbours[int(a)].append(int(b))
        neighbours[int(b)].append(int(a))
    found = {}
    for b in range(k):
        around = sorted(neighbours[b])
        for i, a in enumerate(around):
            for c in around[i + 1:]:
                if (a, c) not in index and (a, c) not in found:
                    found[(a, c)] = (index[(min(a, b), max(a, b))], index[(min(b, c), max(b, c))], b)
    keys = sorted(found)
    return (np.array(keys, dtype=np.int64).reshape(-1, 2),
            np.array([found[x] for x in keys], dtype=np.int64).reshape(-1, 3))
