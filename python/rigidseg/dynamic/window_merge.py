"""Time-varying labels from the global clusters: the per-window merge.

``time_varying_method = "global-merge"``: a frame's optimal time-varying segmentation is
made of joint sets over its window (parts whose relative motion stays constant there),
and the global segmentation is the finest of them. So each frame gets the unions of
the global clusters that do not move against each other over its window
(:func:`merge_static`), decided from the additive moments of the clusters' rigid fits.
"""

from __future__ import annotations

from typing import Dict, List, Optional, Set, Tuple

import numpy as np

from .clustering import cluster_adjacency, dense_labels
from .sequence import side_fit_factor

__all__ = ["merge_static"]


#: merge_static: the union's extra residual in any one frame of the window may exceed the
#: tolerance by this factor (rms): a merge must hold in every frame, not only on average.
WORST_FRAME_FACTOR = 1.5

#: merge_static, bridges: one rigid motion may explain two clusters that move together and
#: the smaller band between them at most this factor worse than their own three motions;
#: a rigid part moving between two still ones gives orders of magnitude more.
BRIDGE_RATIO = 10.0

#: merge_static, soft test (``soft_ratio`` > 0): a pair whose union adds at most this
#: length (square roots of the surface area, rms per vertex and frame of the window) may
#: merge up to ``soft_ratio``: on soft skin a part deforms as much as it moves.
SOFT_EXTRA = 7e-3

#: ... if both clusters deform by at least this much on their own (their own rigid fits'
#: residual, same unit) ...
SOFT_LEVEL = 2.1e-3

#: ... or the two together do (their summed own residual), then within the tighter gate
#: ``SOFT_COMBINED_GATE``: a rigid part moving against a soft one qualifies this way only.
SOFT_COMBINED = 2.8e-3

#: The gate of the pairs that qualify by ``SOFT_COMBINED`` only (see ``gate`` of merge_static).
SOFT_COMBINED_GATE = 5.0


def merge_static(reference: np.ndarray, targets: np.ndarray, labels: np.ndarray, edges: np.ndarray,
                 ratio: float, tolerance: float, mean_edge: float, *,
                 bridges: bool = True, soft_ratio: float = 0.0, gate: float = 0.0,
                 adjacency: Optional[np.ndarray] = None) -> Tuple[np.ndarray, List[Tuple[int, int]]]:
    """Merge adjacent clusters that do not move against each other over one window.

    The time-varying segmentation of ``method = "global-merge"``: the global clusters are
    the finest parts over the sequence, and a frame's optimal parts are the joint sets of
    its window, i.e. unions of parts whose relative motion stays constant there. Two
    adjacent clusters merge when one rigid motion explains their union almost as well as
    their own two motions: the union's cost (squared residual summed over the window's
    frames and vertices) is at most ``ratio`` times the sum of their costs, or exceeds
    it by at most ``tolerance`` length units rms per vertex and frame over the window
    and by at most ``WORST_FRAME_FACTOR`` times that in each of its frames (which also
    merges exactly rigid parts, whose costs are zero). The per-frame bound catches parts
    that start moving against each other in the window's last frame, which the window's
    average hides. The pair adding the least cost per
    vertex merges first, then costs are re-fitted, until no pair qualifies.

    ``bridges``: on smooth skin, the global segmentation has clusters of their own for
    bands between parts (the blend of two bones' motions fits them best over the whole
    sequence). In a window where a neighbouring part moves, such a band deforms, so
    neither side merges with it, and two parts that move together stay apart. When no
    adjacent pair qualifies, two clusters that do not touch but pass the same test
    merge together with a cluster between them that is smaller than both, if one motion
    explains the three at most ``BRIDGE_RATIO`` times worse than their own motions.

    ``soft_ratio`` (0: off): on soft skin a part deforms as much as it moves against a
    neighbour, and parts that move together pass the ratio test only at 1.3-3. A pair
    whose two clusters both deform (own residual at least ``SOFT_LEVEL`` square roots of
    the area, rms), or whose summed own residual reaches ``SOFT_COMBINED``, merges up to
    ``soft_ratio`` if the union adds at most ``SOFT_EXTRA`` (rms per vertex over the
    window's frames). The three constants are in square roots of the surface area: the
    pipeline works in the canonical frame (unit area) and passes ``mean_edge = 1``.

    ``gate`` (0: off): a merge that the tolerance does not cover must also explain each
    side within ``gate`` times its own cost (the union's motion applied to each side's
    vertices, both costs raised by the tolerance once over the window per vertex; the
    ``SOFT_COMBINED`` pairs within ``SOFT_COMBINED_GATE``). A large deforming cluster
    passes the ratio test with any small neighbour, its own cost hiding the neighbour's:
    the gate keeps a small part that moves against it apart (the neighbour's own motion
    explains it tens of times better). Pairs that fail the gate are passed over and the
    next pair is tried.

    Parameters
    ----------
    reference : numpy.ndarray ``(n, 3)`` the window's first frame.
    targets : numpy.ndarray ``(m * n, 3)`` its other frames, frame-major.
    labels : numpy.ndarray ``(n,)`` cluster ids (-1: no face).
    edges : numpy.ndarray ``(E, 2)``.
    ratio : float (>= 1)
    tolerance : float (in units of ``mean_edge``)
    mean_edge : float (the length unit; 1 in the canonical frame, where the soft test's
        constants apply)
    bridges : bool
    soft_ratio : float (0: off; otherwise >= 1, and only above ``ratio`` does it add merges)
    gate : float (0 or > 1)
    adjacency : numpy.ndarray ``(P, 2)``, optional
        The pairs of clusters of ``labels`` that share an edge, as dense indices into
        their ascending ids (``cluster_adjacency``'s pairs), when the caller has them:
        the windows of one sequence start from the same labels.

    Returns
    -------
    labels : numpy.ndarray ``(n,)``; a merge keeps the largest cluster's id.
    merges : list of (kept, gone) id pairs, in order.
    """
    window = _Window(reference, targets, np.asarray(labels, dtype=np.int64), edges, adjacency)
    merger = _Merger(window, ratio, (tolerance * mean_edge) ** 2, mean_edge, bridges, soft_ratio, gate)
    merges: List[Tuple[int, int]] = []
    while True:
        ids, pairs, size = window.current()
        group, size = merger.next_group(ids, pairs, size)
        if group is None:
            return window.clusters.labels(window.dense, window.ids), merges
        keep = max(group, key=lambda c: (size[c], -c))
        merger.forget({int(ids[g]) for g in group})
        slots = window.slots  # the group's dense indices stay those of ``ids`` while it merges
        for g in group:
            if g != keep:
                window.merge(int(slots[keep]), int(slots[g]))
                merges.append((int(ids[keep]), int(ids[g])))


class _Clusters:
    """The clusters of one window's merges, by slot (the clusters of the window's starting
    labels, in id order): which are left, their sizes, which touch, and where each
    slot went. Merges only join clusters, so the adjacency of a union is the union of
    the adjacencies, and nothing is read from the mesh again."""

    def __init__(self, dense: np.ndarray, k: int, edges: np.ndarray, adjacency: Optional[np.ndarray]):
        if adjacency is None:
            adjacency = cluster_adjacency(dense, edges, None, k)[0]
        self.touch = np.zeros((k, k), dtype=bool)
        self.touch[adjacency[:, 0], adjacency[:, 1]] = True
        self.touch |= self.touch.T
        self.size = np.bincount(dense[dense >= 0], minlength=k).astype(np.float64)
        self.root = np.arange(k, dtype=np.int64)  # the slot each slot's vertices are in now
        self._alive = np.ones(k, dtype=bool)

    def alive(self) -> np.ndarray:
        """The slots left, ascending: dense index i is slot ``alive()[i]``."""
        return np.flatnonzero(self._alive)

    def pairs(self, slots: np.ndarray) -> np.ndarray:
        """``(P, 2)`` touching pairs, as dense indices into ``slots`` (a < b, ascending),
        as ``cluster_adjacency`` lists them for the current labels."""
        return np.argwhere(np.triu(self.touch[np.ix_(slots, slots)], 1)).astype(np.int64).reshape(-1, 2)

    def merge(self, keep: int, gone: int) -> None:
        self.touch[keep] |= self.touch[gone]
        self.touch[:, keep] |= self.touch[:, gone]
        self.touch[keep, keep] = False
        self.touch[gone] = False
        self.touch[:, gone] = False
        self.size[keep] += self.size[gone]
        self.size[gone] = 0.0
        self.root[self.root == gone] = keep
        self._alive[gone] = False

    def labels(self, dense: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """The merged labels: each vertex the id of the cluster its slot went to (-1 stays)."""
        out = np.full(dense.shape, -1, dtype=np.int64)
        valid = dense >= 0
        out[valid] = ids[self.root[dense[valid]]]
        return out


class _Merger:
    """merge_static's tests over one window: the next group of clusters to merge. Keeps
    the gate factors of cluster pairs (by ids) until a merge touches them."""

    def __init__(self, window: "_Window", ratio: float, floor: float, mean_edge: float,
                 bridges: bool, soft_ratio: float, gate: float):
        self.window, self.ratio, self.floor = window, ratio, floor  # floor: per vertex and frame
        self.mean_edge, self.bridges, self.soft_ratio, self.gate = mean_edge, bridges, soft_ratio, gate
        self.factors: Dict[Tuple[int, int], float] = {}

    def forget(self, changed: Set[int]) -> None:
        """Drop the gate factors of the pairs holding a cluster id in ``changed``."""
        self.factors = {key: f for key, f in self.factors.items() if not changed & set(key)}

    def next_group(self, ids: np.ndarray, pairs: np.ndarray, size: np.ndarray
                   ) -> Tuple[Optional[List[int]], Optional[np.ndarray]]:
        """The dense indices of the clusters to merge next (a pair, or a bridged three),
        or None; and the clusters' sizes. ``ids``: the clusters' ids, ``pairs``: the
        touching pairs (dense indices), ``size``: vertex counts."""
        window = self.window
        k = len(ids)
        if k < 2 or len(pairs) == 0:
            return None, None
        own, union, parts, worst = window.pair_costs(k, pairs, size)
        n_union = size[pairs[:, 0]] + size[pairs[:, 1]]
        ok, within, per_vertex = _static(union, parts, worst, n_union, self.ratio, self.floor, window.frames)
        limit = np.full(len(pairs), self.gate if self.gate > 0 else np.inf)
        if self.soft_ratio > 0:
            soft, combined_only = _soft(own, union, parts, n_union, size, pairs, window.frames, self.soft_ratio,
                                        self.mean_edge)
            soft &= ~ok
            limit[soft & combined_only] = np.minimum(limit[soft & combined_only], SOFT_COMBINED_GATE)
            ok |= soft
        group = self._gated_pair(ids, pairs, own, size, ok, within, per_vertex, limit)
        if group is None and self.bridges:
            group = _bridge(window, k, pairs, size, own, self.ratio, self.floor)
        return group, size

    def _gated_pair(self, ids, pairs, own, size, ok, within, per_vertex, limit) -> Optional[List[int]]:
        """The passing pair adding the least cost per vertex that the tolerance covers or
        whose gate factor is within its ``limit``, or None."""
        for p in np.flatnonzero(ok)[np.argsort(per_vertex[ok], kind="stable")]:  # least extra cost first
            a, b = int(pairs[p, 0]), int(pairs[p, 1])
            if within[p] or np.isinf(limit[p]):
                return [a, b]
            key = (int(ids[a]), int(ids[b]))
            if key not in self.factors:
                self.factors[key] = self.window.side_factor(a, b, own, size, self.floor)
            if self.factors[key] <= limit[p]:
                return [a, b]
        return None


class _Window:
    """A window's frames and the per-frame rigid costs of clusters and of their unions."""

    def __init__(self, reference: np.ndarray, targets: np.ndarray, labels: np.ndarray, edges: np.ndarray,
                 adjacency: Optional[np.ndarray] = None):
        from .. import _core

        n = reference.shape[0]
        self.frames = max(1, targets.shape[0] // max(1, n))
        # The clusters' moments, kept across merges (a merge re-sums only the kept one);
        # slots are the clusters of ``labels`` (``ids``), ``self.slots`` the current ones.
        self.ids, self.dense = dense_labels(labels)
        k = len(self.ids)
        self._moments = _core.MergingClusterMoments(reference, np.ascontiguousarray(targets[:self.frames * n]),
                                                    self.dense, k)
        self.clusters = _Clusters(self.dense, k, edges, adjacency)
        self.slots = np.arange(k, dtype=np.int64)
        # per slot pair, the union's per-frame residual until a merge changes one of them
        self._fitted = np.zeros((k, k), dtype=bool)
        self._residual = np.zeros((k, k, self.frames))

    def current(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The clusters now, as dense indices (``self.slots`` maps them to slots): their
        ids, their touching pairs and their vertex counts."""
        self.slots = self.clusters.alive()
        return self.ids[self.slots], self.clusters.pairs(self.slots), self.clusters.size[self.slots]

    def merge(self, keep: int, gone: int) -> None:
        """Slot ``gone`` joins slot ``keep``."""
        self._moments.merge(keep, gone)
        self.clusters.merge(keep, gone)
        for s in (keep, gone):
            self._fitted[s] = False
            self._fitted[:, s] = False

    def _residuals(self, pairs):
        """Per frame, each pair's union residual (mean squared, rms per vertex): ``(frames, P)``."""
        slot_pairs = self.slots[pairs].reshape(-1, 2)
        a, b = slot_pairs[:, 0], slot_pairs[:, 1]
        todo = np.flatnonzero(~self._fitted[a, b])
        if len(todo):
            fits = np.asarray(self._moments.pair_residuals(slot_pairs[todo]))  # (frames, T)
            self._residual[a[todo], b[todo]] = fits.T
            self._fitted[a[todo], b[todo]] = True
        return self._residual[a, b].T

    def pair_costs(self, k, pairs, size, own=None):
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
            fits = self._residuals(np.concatenate([own_pairs, pairs]))
            own = np.stack([size * msq[:k] for msq in fits])
            unions = [msq[k:] for msq in fits]
        else:
            unions = self._residuals(pairs)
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

    def side_factor(self, a, b, own, size, floor) -> float:
        """The gate of merge_static: ``rigidseg.dynamic.sequence.union_fit_factor`` over the
        window's frames, from the clusters' moments (the union's motion in each frame,
        each side's cost under it), the sides' own costs from ``own`` (pair_costs'
        per-frame costs), both raised by ``floor`` per vertex (once over the window);
        ``size``: the clusters' vertex counts."""
        under = self._moments.side_costs(int(self.slots[a]), int(self.slots[b]))
        return side_fit_factor((under[0], under[1]), (float(own[:, a].sum()), float(own[:, b].sum())),
                               (int(size[a]), int(size[b])), floor)

    def group_ratio(self, group, size, own) -> float:
        """One motion for the union of ``group`` against their own motions (``own``, the
        clusters' per-frame costs from pair_costs), over the window."""
        together = float(np.sum(size[group]))
        union = sum(together * float(msq) for msq in self._moments.group_residual([int(self.slots[g]) for g in group]))
        return union / max(float(own[:, group].sum()), 1e-300)


def _static(union, parts, worst, n_union, ratio, floor, frames):
    """The merge test (see merge_static): passed, passed by the tolerance, and the extra
    cost per vertex."""
    extra = union - parts
    within = (extra <= n_union * frames * floor) & (worst <= n_union * floor * WORST_FRAME_FACTOR ** 2)
    return (union <= ratio * parts) | within, within, extra / n_union


def _soft(own, union, parts, n_union, size, pairs, frames, soft_ratio, mean_edge):
    """The soft test of merge_static: the pairs it passes, and those of them that
    qualify by their summed own residual only (``SOFT_COMBINED``)."""
    level = np.sqrt(own.sum(axis=0) / np.maximum(size * frames, 1.0)) / mean_edge
    both = np.minimum(level[pairs[:, 0]], level[pairs[:, 1]]) >= SOFT_LEVEL
    combined = np.sqrt(parts / np.maximum(n_union * frames, 1.0)) / mean_edge >= SOFT_COMBINED
    small = (union - parts) / n_union <= frames * (SOFT_EXTRA * mean_edge) ** 2
    passed = (both | combined) & (union <= soft_ratio * parts) & small
    return passed, passed & ~both


def _bridge(window: _Window, k, pairs, size, own, ratio, floor) -> Optional[List[int]]:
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
    _, union, parts, worst = window.pair_costs(k, bridged, size, own)
    ok, _, per_vertex = _static(union, parts, worst, size[bridged[:, 0]] + size[bridged[:, 1]], ratio, floor,
                                window.frames)
    for q in np.flatnonzero(ok)[np.argsort(per_vertex[ok], kind="stable")]:
        group = [int(bridged[q, 0]), int(bridged[q, 1]), int(via[q, 2])]
        if window.group_ratio(group, size, own) <= BRIDGE_RATIO:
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
