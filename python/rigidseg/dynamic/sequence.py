"""Whole-sequence stage of global mode: absorb, split, refine.

The paper's global mode only ever splits, window by window, with the one-ring motion
distances of that window. Two failures follow on articulated data, both measured on the
skinned characters (``bench/bench_quality.py``):

* a part that moves against its neighbour in only a few windows, or only slightly, is
  never split off (the eigengap of that window is too small), so two bones end up in one
  cluster;
* boundary moves and connectivity repairs leave pieces smaller than the minimum cluster
  size.

This stage looks at the clusters over the whole sequence (on evenly spaced frames) with
the data cost of :mod:`rigidseg.dynamic.boundary`: the squared distance between each vertex's
trajectory and its cluster's best rigid motion from frame 0.

1. **Absorb**: a cluster smaller than the minimum size joins the adjacent
   cluster whose motion explains it best.
2. **Split**: each cluster is cut in two by 2-motion k-means (connected pieces), and the
   cut is kept when it divides the cluster's cost by at least ``gain``. The test is a
   ratio, so it needs no length scale. A cluster that straddles a joint has two nearly
   rigid halves, and the ratio is large: over 10^9 on rigid skinning and 14-15 on smooth
   skin. Cutting a part that is merely soft leaves two soft halves, and the ratio stays
   near 1.5-2.7 on every shared character. The default gain of 5 sits between the two.
   Both costs leave out the cluster's outer ring (:func:`interior_gain`): its vertices
   move partly with the neighbours on any mesh with seams between parts, and would add
   the same cost to both sides. The ratio is also taken at the smaller piece's scale
   (against as much of the larger piece, next to the cut), so that the other parts of
   a cluster that holds several do not hide a joint; and when k-means' cut does not
   pass, the spectral cut of the cluster's graph of inverse edge strain is tried
   (:class:`rigidseg.dynamic.sequence_cuts.SpectralCuts`).
3. **Merge** (off by default, ``sequence_merge_gain``): adjacent clusters join while one
   rigid motion explains each of them within ``gain`` times its own cost, the split's
   mirror for the soft parts that the frame loop cut without a joint.
4. The boundary refinement of :mod:`rigidseg.dynamic.boundary`, then absorption once more.
"""

from __future__ import annotations

from typing import Callable, Dict, Optional, Tuple, Union

import numpy as np

from .. import _core
from .boundary import cluster_cost, split_two, cluster_motions, motion_costs
from .data_cost import VertexCosts, cluster_own_costs
from .clustering import cluster_adjacency, dense_labels
from .motions import vertex_frames
from .noise import noise_excess
from .sequence_cuts import near_cut

__all__ = ["absorb_small", "sliver_islands", "split_by_gain", "interior_gain", "near_cut", "merge_by_fit",
           "union_fit_factor", "side_fit_factor", "ISLAND_FRACTION"]

#: absorb_small: a mesh component smaller than this share of the minimum cluster size is
#: a sliver, not a part
ISLAND_FRACTION = 0.1


def absorb_small(frames: np.ndarray, labels: np.ndarray, edges: np.ndarray, min_size: float,
                 log: Optional[Callable[[dict], None]] = None, mass: Optional[np.ndarray] = None) -> np.ndarray:
    """Join every cluster smaller than ``min_size`` to the adjacent cluster that explains it best.

    Parameters
    ----------
    frames : numpy.ndarray ``(F, n, 3)``; frame 0 is the reference.
    labels : numpy.ndarray ``(n,)`` cluster ids (any values; every vertex labelled).
    edges : numpy.ndarray ``(E, 2)`` mesh edges.
    min_size : float
        In units of ``mass`` (vertices without it).
    log : callable, optional
        Called with ``{"type": "merge", "cluster": kept, "with": gone, "reason": "small"}``.
    mass : numpy.ndarray ``(n,)``, optional
        Every vertex's mass (e.g. its share of the surface area); 1 each by default.

    Returns
    -------
    numpy.ndarray ``(n,)`` labels with the same id values (the absorbing cluster's id kept).
    A cluster with no neighbour is a mesh component of its own, a separate part of the
    model (an eye, a tooth) however small; only a sliver under ``ISLAND_FRACTION`` of the
    minimum size (a mesher's stray triangles) joins the cluster whose motion explains it
    best.
    """
    labels = np.asarray(labels, dtype=np.int64).copy()
    kept = set()
    while True:
        ids, dense = dense_labels(labels)
        size = np.bincount(dense, weights=mass, minlength=ids.size)
        small = [c for c in np.argsort(size, kind="stable") if size[c] < min_size and int(ids[c]) not in kept]
        if not small or ids.size < 2:
            return labels
        c = int(small[0])
        a, b = dense[edges[:, 0]], dense[edges[:, 1]]
        near = np.unique(np.concatenate([b[a == c], a[b == c]]))
        near = near[near != c]
        if near.size == 0:
            if size[c] >= ISLAND_FRACTION * min_size:
                kept.add(int(ids[c]))
                continue
            near = np.flatnonzero(np.arange(ids.size) != c)
        members = dense == c
        # only the small cluster's vertices under its neighbours' motions are needed
        r, t = cluster_motions(frames, dense)
        cost = motion_costs(vertex_frames(frames, members), r[:, near], t[:, near])
        best = int(near[np.argmin(cost.sum(axis=0))])
        labels[members] = ids[best]
        if log:
            log({"type": "merge", "cluster": int(ids[best]), "with": int(ids[c]), "reason": "small"})


def sliver_islands(labels: np.ndarray, edges: np.ndarray, mass: np.ndarray, min_mass: float) -> np.ndarray:
    """``(n,)`` bool: the labelled vertices on mesh components under ``ISLAND_FRACTION``
    of the minimum cluster mass (a mesher's stray triangles, not parts)."""
    on = labels >= 0
    pieces = np.asarray(_core.connected_pieces(np.where(on, 0, -1).astype(np.int64), edges), dtype=np.int64)
    size = np.bincount(pieces[on], weights=mass[on])
    return on & (size[np.maximum(pieces, 0)] < ISLAND_FRACTION * min_mass)


def split_by_gain(frames: np.ndarray, labels: np.ndarray, edges: np.ndarray, min_size: float,
                  gain: float, new_id: Callable[[], int],
                  log: Optional[Callable[[dict], None]] = None, mass: Optional[np.ndarray] = None,
                  propose: Optional[Callable[[np.ndarray], Optional[np.ndarray]]] = None,
                  rigid_cost: float = 0.0, noise: Union[float, Callable[[], float]] = 0.0) -> np.ndarray:
    """Split clusters in two while a cut divides a cluster's rigid cost by ``gain``.

    Parameters
    ----------
    frames : numpy.ndarray ``(F, n, 3)``; frame 0 is the reference.
    labels : numpy.ndarray ``(n,)`` cluster ids.
    edges : numpy.ndarray ``(E, 2)``.
    min_size : float
        Both pieces of a cut must have at least this mass (``mass``; vertices without it).
    gain : float
        Required ratio of the cluster's cost to the summed cost of its two pieces (> 1).
    new_id : callable
        Returns a fresh cluster id for the smaller piece (the larger keeps the id).
    log : callable, optional
        Called with ``{"type": "split", "cluster": id, "into": [id, new], "gain": ratio}``.
    mass : numpy.ndarray ``(n,)``, optional
        Every vertex's mass; 1 each by default.
    propose : callable, optional
        A second cut of a cluster (its vertex indices -> a boolean mask over them, both
        pieces connected, or None), tried when 2-motion k-means' cut does not pass:
        :class:`rigidseg.dynamic.sequence_cuts.SpectralCuts` in the pipeline.
    rigid_cost : float
        Rigid cost per vertex at or under which a union moves rigidly: no cut of it
        gains (:func:`interior_gain`).
    noise : float or callable
        Vertex noise's deviation in the frames' length unit (0: none), or a function that
        estimates it, called once if a cluster over ``rigid_cost`` needs it: costs are
        taken above the noise's share (:func:`rigidseg.dynamic.noise.noise_excess`),
        which would otherwise pull a joint's ratio under ``gain``.

    Returns
    -------
    numpy.ndarray ``(n,)`` labels; every piece connected (pieces come from
    :func:`rigidseg.dynamic.boundary.split_two`, which keeps them connected, or from
    ``propose``).
    """
    labels = np.asarray(labels, dtype=np.int64).copy()
    vertex_mass = np.ones(labels.size) if mass is None else np.asarray(mass, dtype=np.float64)
    rejected: Dict[int, int] = {}  # cluster id -> membership hash at which no cut passed
    costs = VertexCosts(frames)
    sigma = None if callable(noise) else float(noise)
    while True:
        ids, dense = dense_labels(labels)
        own = cluster_own_costs(frames, dense, ids.size, costs=costs)
        accepted = False
        for c in np.argsort(-own, kind="stable"):
            cid = int(ids[c])
            members = np.nonzero(dense == c)[0]
            key = hash(members.tobytes())
            # a cluster within the rigid cost moves rigidly, and so does every part of it:
            # no cut of it can pass (interior_gain)
            if (vertex_mass[members].sum() < 2 * min_size or own[c] <= rigid_cost * members.size
                    or rejected.get(cid) == key):
                continue
            sigma = float(noise()) if sigma is None else sigma  # rigid clusters never need it
            above, floor = noise_excess(own[c], members.size, frames.shape[0], sigma)
            if above <= rigid_cost * members.size + floor:
                continue
            passed = _passing_cut(frames, members, edges, vertex_mass, min_size, gain, propose, rigid_cost, sigma)
            if passed is not None:
                first, second, ratio = passed
                smaller = first if vertex_mass[first].sum() <= vertex_mass[second].sum() else second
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


def _passing_cut(frames: np.ndarray, members: np.ndarray, edges: np.ndarray, mass: np.ndarray,
                 min_size: float, gain: float, propose,
                 rigid_cost: float = 0.0, noise: float = 0.0) -> Optional[Tuple[np.ndarray, np.ndarray, float]]:
    """The first cut of cluster ``members`` (2-motion k-means', then ``propose``'s) with
    both pieces of ``min_size`` whose :func:`interior_gain` reaches ``gain``: the two
    pieces' vertex masks and the ratio; None when neither passes."""
    for attempt in range(2 if propose is not None else 1):
        part = split_two(frames, members, edges, 0) if attempt == 0 else propose(members)
        if part is None or min(mass[members[part]].sum(), mass[members[~part]].sum()) < min_size:
            continue
        first = np.zeros(mass.size, dtype=bool)
        first[members[part]] = True
        second = np.zeros(mass.size, dtype=bool)
        second[members[~part]] = True
        ratio = interior_gain(frames, first, second, edges, mass, min_size, rigid_cost, noise)
        if ratio >= gain:
            return first, second, ratio
    return None


def interior_gain(frames: np.ndarray, first: np.ndarray, second: np.ndarray, edges: np.ndarray,
                  mass: np.ndarray, min_size: float, rigid_cost: float = 0.0, noise: float = 0.0) -> float:
    """The split test's ratio for a cut of a cluster into ``first`` and ``second``
    (vertex masks): the union's rigid cost divided by the two pieces' summed cost, both
    without the cluster's outer ring (its vertices with a neighbour in another cluster);
    and the same ratio at the smaller piece's scale, against as much of the larger
    piece as the smaller one weighs, grown from the cut (:func:`near_cut`). The larger
    of the two is returned.

    Why without the ring: a vertex whose triangles span two parts moves as a blend of
    their motions on any mesh (a re-triangulation's seam vertices, a capture's), and the
    ring of them along the cluster's other boundaries adds the same cost to both sides
    of the ratio, pulling two rigid parts' 1e9 down to the 2-5 of a soft part. The
    cut's own ring stays: it is what the test judges. When either piece's rest is under
    ``min_size`` (a strip along the boundary), both are tested whole, by the whole
    ratio alone: a strip of blended seam vertices is as small as its neighbourhood,
    where rigid vertices beside it would pass it.

    Why at the smaller piece's scale: in a cluster of several parts, a cut between two
    of them leaves the others' non-rigidity in the larger piece, and that cost, the
    same on both sides of the whole ratio, pulls a joint's 15-25 under the gain (2-5
    in the smooth wolf's coarse clusters on a finer mesh). Next to the cut, the larger
    piece is one part, and the joint shows.

    A union whose rigid cost is at most ``rigid_cost`` per vertex moves rigidly, and
    its ratio is 1: the costs of a rigid part and of its pieces are round-off, and
    their ratio is noise that can reach any gain. ``noise``: the deviation, as for
    :func:`split_by_gain` (a number)."""
    union = first | second
    outside = ~union[edges[:, 0]] | ~union[edges[:, 1]]
    ring = np.zeros(union.size, dtype=bool)
    ring[edges[outside].ravel()] = True
    inner = [first & ~ring, second & ~ring]
    if min(mass[inner[0]].sum(), mass[inner[1]].sum()) < min_size:
        return _union_ratio(frames, first, second, None, rigid_cost, noise)  # a strip: no interior to judge apart
    small, large = sorted(inner, key=lambda m: mass[m].sum())
    own_small = cluster_cost(frames, small, 0)  # shared by both ratios
    whole = _union_ratio(frames, small, large, own_small, rigid_cost, noise)
    near = near_cut(small, large, edges, mass)
    if not near.any() or near.sum() == large.sum():
        return whole
    return max(whole, _union_ratio(frames, small, near, own_small, rigid_cost, noise))


def _union_ratio(frames: np.ndarray, a: np.ndarray, b: np.ndarray, own_a: Optional[float] = None,
                 rigid_cost: float = 0.0, noise: float = 0.0) -> float:
    """The union's rigid cost over the two pieces' summed cost (``own_a``: ``a``'s, if
    known), both above the noise's share (:func:`rigidseg.dynamic.noise.noise_excess`);
    1 if the union's is at most ``rigid_cost`` per vertex, or within the noise's margin."""
    n_frames, both = frames.shape[0], a | b
    union, floor = noise_excess(cluster_cost(frames, both, 0), int(both.sum()), n_frames, noise)
    if union <= rigid_cost * float(both.sum()) + floor:
        return 1.0
    own_a = cluster_cost(frames, a, 0) if own_a is None else own_a
    (ea, fa), (eb, fb) = (noise_excess(c, int(m.sum()), n_frames, noise)
                          for c, m in ((own_a, a), (cluster_cost(frames, b, 0), b)))
    after = max(ea + eb, fa + fb)  # pieces at the noise are known only to its margin
    return union / after if after > 0 else np.inf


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
    # a rigid union's costs are the fits' round-off, which grows with the squared
    # coordinates: under this floor per vertex over the frames, costs mean nothing
    floor = 1e-12 * float(np.max(np.sum(frames * frames, axis=2))) * frames.shape[0]
    factors: Dict[Tuple[int, int], float] = {}  # by cluster ids: a merge only changes the kept one's pairs
    costs = VertexCosts(frames)
    while True:
        ids, dense = dense_labels(labels)
        k = ids.size
        if k < 2:
            return labels
        own = None
        pairs = cluster_adjacency(dense, edges, None, k)[0]
        best = None
        for p, q in pairs:
            key = (int(ids[p]), int(ids[q]))
            if key not in factors:
                if own is None:
                    own = cluster_own_costs(frames, dense, k, costs=costs)
                factors[key] = union_fit_factor(frames, dense, int(p), int(q), own[p], own[q], floor)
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


def union_fit_factor(frames: np.ndarray, dense: np.ndarray, a: int, b: int, own_a: float, own_b: float,
                     floor: float) -> float:
    """The fit factor of an adjacent pair (a, b), shared by :func:`merge_by_fit` and the
    gate of ``rigidseg.dynamic.window_merge.merge_static``: the union's best rigid motion from
    frame 0 is fitted, each side's cost under it is divided by its own cost (``own_a``,
    ``own_b``: under its own motion), both raised by ``floor`` per vertex (so a side the
    union's motion explains within the floor gives about 1, not noise over noise), and
    the larger of the two is returned.

    Parameters
    ----------
    frames : numpy.ndarray ``(F, n, 3)``; frame 0 is the reference.
    dense : numpy.ndarray ``(n,)`` cluster indices (other values, e.g. -1, are ignored).
    a, b : int
    own_a, own_b : float
    floor : float

    Returns
    -------
    float
    """
    members = np.flatnonzero((dense == a) | (dense == b))
    sub = vertex_frames(frames, members)
    r, t = cluster_motions(sub, np.zeros(members.size, dtype=np.int64))
    under = motion_costs(sub, r, t)[:, 0]
    side = dense[members] == a
    return side_fit_factor((float(under[side].sum()), float(under[~side].sum())), (own_a, own_b),
                           (int(np.count_nonzero(side)), int(np.count_nonzero(~side))), floor)


def side_fit_factor(under: Tuple[float, float], own: Tuple[float, float], counts: Tuple[int, int],
                    floor: float) -> float:
    """The larger of the two sides' ``(under + floor * count) / (own + floor * count)``:
    :func:`union_fit_factor` from each side's cost under the union's motion (``under``)
    and under its own (``own``), and its vertex count."""
    factor = 0.0
    for u, o, c in zip(under, own, counts):
        extra = floor * float(c)
        factor = max(factor, (float(u) + extra) / (float(o) + extra))
    return factor
