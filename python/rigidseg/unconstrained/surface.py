"""Boundary refinement of a tracked segmentation against the frames' own surfaces.

An unconstrained sequence is segmented on frame 0's vertices tracked through the
registrations (:mod:`rigidseg.unconstrained.tracked`). A registration smooths the motion across
articulations (its rigidity term makes neighbouring patches agree), so the tracked
trajectories blur the boundaries between parts, and a cluster fitted to them moves
partly with its neighbour. Here, instead:

1. every cluster's rigid motion from the reference frame to each target frame starts at
   its best fit to the tracked positions, then is aligned onto the target frame's own
   surface by ICP (``rigidseg._core.fit_surface_motions``: point-to-plane, a small
   tangential part so that symmetric surfaces cannot slide, and a very small pull
   towards the tracked positions);
2. the cost of a vertex in a cluster is the distance of the vertex, moved by that
   cluster's motions, to the target surfaces, summed over the target frames
   (``rigidseg._core.surface_costs``; normals that disagree cost a fixed penalty);
3. vertices within ``band`` rings of a boundary are reassigned by graph cuts (the same
   alpha expansions and Potts smoothness as :func:`rigidseg.dynamic.boundary.refine_labels`),
   every cluster kept connected; rounds repeat until at most ``converged`` of the
   vertices move.

A cluster never appears; one may vanish when its neighbours explain its vertices better
(the spurious cluster that registration noise cuts out of a rigid part).

Its effect is measured by ``bench/bench_unconstrained.py`` (``unconstrained_boundaries``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .. import _core
from ..dynamic.data_cost import cluster_motions
from ..dynamic.label_graph import compact_labels, dilate, expansion_round, vertex_adjacency

__all__ = ["SurfaceFrame", "surface_frame", "refine_on_surfaces"]

#: ICP rounds per cluster and target frame in the first refinement round, and in each
#: later one (warm-started from the previous round's motions, which only moved a few
#: boundary vertices: the fit keeps improving across rounds).
ICP_ROUNDS = 4
ICP_ROUNDS_WARM = 2
#: Stop when a round moves at most this fraction of the vertices.
CONVERGED = 0.005
#: Points per cluster the ICP uses (every s-th member beyond this: a rigid motion is
#: determined long before, and the fit is the stage's main cost on 15k-vertex frames).
MAX_FIT_POINTS = 1000
#: Weight of the tangential residual against the nearest target vertex (point-to-plane
#: alone lets a cylinder's part slide along its axis; the re-meshed cylinder drifted).
TANGENTIAL_WEIGHT = 0.1
#: Weight of the distance to the tracked positions. Small: a larger pull brings back the
#: registration's smoothing.
TRACKED_WEIGHT = 1e-3
#: Pairs whose normals' cosine is below this are not matched (thin parts close together).
NORMAL_COS = 0.5
#: Cost of a vertex landing where the surface faces another way, in mean squared edge
#: lengths per frame; also the cap of any vertex's cost per frame.
MISMATCH_EDGES_SQ = 4.0


@dataclass
class SurfaceFrame:
    """A target frame: its surface (``_core.SurfaceTarget``) and the tracked positions of
    the reference vertices in it."""

    target: object
    tracked: np.ndarray


def surface_frame(vertices: np.ndarray, faces: np.ndarray, tracked: np.ndarray) -> SurfaceFrame:
    """Build a :class:`SurfaceFrame` from a frame's mesh and the tracked positions.

    Parameters
    ----------
    vertices : numpy.ndarray ``(m, 3)`` the frame's own vertices.
    faces : numpy.ndarray ``(f, 3)`` its triangles.
    tracked : numpy.ndarray ``(n, 3)`` the reference vertices' tracked positions in it.
    """
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    normals = _core.vertex_normals(v, np.ascontiguousarray(faces, dtype=np.int64))
    return SurfaceFrame(_core.SurfaceTarget(v, normals), np.ascontiguousarray(tracked, dtype=np.float64))


def _options(mean_edge_sq: float):
    o = _core.SurfaceFitOptions()
    o.iterations = ICP_ROUNDS
    o.tangential_weight = TANGENTIAL_WEIGHT
    o.tracked_weight = TRACKED_WEIGHT
    o.normal_cos = NORMAL_COS
    o.mismatch_cost = MISMATCH_EDGES_SQ * mean_edge_sq
    return o


def _fit_subset(lab: np.ndarray, k: int) -> np.ndarray:
    """``lab`` with all but every s-th member of each cluster over ``MAX_FIT_POINTS`` set to
    -1 (ignored by the fit); deterministic (members in index order)."""
    out = lab.copy()
    valid = np.nonzero(lab >= 0)[0]
    counts = np.bincount(lab[valid], minlength=k)
    stride = np.maximum(1, -(-counts // MAX_FIT_POINTS))
    order = valid[np.argsort(lab[valid], kind="stable")]
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.arange(order.size) - start[lab[order]]
    out[order[rank % stride[lab[order]] != 0]] = -1
    return out


def _candidates(lab: np.ndarray, k: int, adj, band: int, valid: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """(vertex, cluster) pairs whose cost the expansions can read: every vertex within
    ``band`` rings of another cluster, in its own cluster and in that one. Vertices deeper
    inside their cluster never move (their own cost is left at 0)."""
    vs, cs = [], []
    for c in range(k):
        inside = lab == c
        near = np.nonzero(dilate(inside, adj, band) & ~inside & valid)[0]
        vs.append(near)
        cs.append(np.full(near.size, c, dtype=np.int64))
    near_any = np.unique(np.concatenate(vs)) if vs else np.zeros(0, dtype=np.int64)
    vs.append(near_any)
    cs.append(lab[near_any])
    return np.concatenate(vs).astype(np.int64), np.concatenate(cs).astype(np.int64)


def refine_on_surfaces(reference: np.ndarray, faces: np.ndarray, labels: np.ndarray,
                       frames: Sequence[SurfaceFrame], *, edges: Optional[np.ndarray] = None,
                       smoothness: float = 0.05, band: int = 2, iterations: int = 10,
                       converged: float = CONVERGED) -> np.ndarray:
    """Reassign boundary vertices to the cluster whose surface-fitted motion fits them.

    Parameters
    ----------
    reference : numpy.ndarray
        ``(n, 3)`` the reference frame's vertices (the tracked mesh's first frame).
    faces : numpy.ndarray
        ``(m, 3)`` its triangles.
    labels : array_like of int
        ``(n,)`` the segmentation (any ids, returned with the same ids); ``-1`` (no face)
        is left alone.
    frames : sequence of SurfaceFrame
        The target frames (their surfaces and the tracked positions in them).
    edges : numpy.ndarray, optional
        ``(E, 2)`` mesh edges, if already known.
    smoothness : float
        Potts weight per cut edge, in units of ``F * l^2`` (``F`` target frames, ``l^2``
        the mean squared edge length of the reference), as in
        :func:`rigidseg.dynamic.boundary.refine_labels`.
    band : int
        Rings around a cluster that one expansion may take.
    iterations : int
        Most rounds of fitting and reassignment.
    converged : float
        Stop when a round moves at most this fraction of the vertices.

    Returns
    -------
    numpy.ndarray
        ``(n,)`` int64 labels, every cluster connected, never more clusters.
    """
    ref = np.ascontiguousarray(reference, dtype=np.float64)
    tri = np.ascontiguousarray(faces, dtype=np.int64)
    lab_in = np.asarray(labels, dtype=np.int64)
    n = ref.shape[0]
    if lab_in.shape != (n,):
        raise ValueError(f"labels must have shape ({n},), got {lab_in.shape}")
    valid = lab_in >= 0
    if not frames or not valid.any():
        return lab_in.copy()
    if edges is None:
        edges = np.asarray(_core.mesh_edges(tri, n), dtype=np.int64)
    edges = edges[valid[edges[:, 0]] & valid[edges[:, 1]]]
    dense, ids = compact_labels(lab_in[valid])
    lab = np.full(n, -1, dtype=np.int64)
    lab[valid] = dense
    adj = vertex_adjacency(edges, n)
    normals = _core.vertex_normals(ref, tri)
    mean_edge_sq = float(np.mean(np.sum((ref[edges[:, 0]] - ref[edges[:, 1]]) ** 2, axis=1)))
    options = _options(mean_edge_sq)
    F = len(frames)
    lam = smoothness * F * mean_edge_sq
    unreachable = F * options.mismatch_cost * 10.0  # a cost the expansions never choose
    motions: Optional[List[Tuple[np.ndarray, np.ndarray]]] = None
    for _ in range(iterations):
        k = int(lab.max()) + 1
        options.iterations = ICP_ROUNDS if motions is None else ICP_ROUNDS_WARM
        if motions is None:
            motions = _tracked_motions(ref, frames, lab, valid, k)
        motions = _fit_on_surfaces(ref, normals, lab, k, frames, motions, options)
        cost = _surface_cost(ref, normals, lab, k, frames, motions, adj, band, valid, options, unreachable)
        old = lab.copy()
        # vertices on no face (-1) have no edges: cluster 0 in the round, -1 again after it
        round_lab = expansion_round(np.where(valid, lab, 0), cost, edges, lam, band, valid)
        lab = np.where(valid, round_lab, -1)
        moved = int((lab != old).sum())
        present = np.unique(lab[valid])
        if present.size < k:  # a cluster vanished: renumber, keep the others' motions
            lab, ids, motions = _without_vanished(lab, valid, present, k, ids, motions)
        if moved <= converged * int(valid.sum()):
            break
    out = np.full(n, -1, dtype=np.int64)
    out[valid] = ids[lab[valid]]
    return out


def _tracked_motions(ref: np.ndarray, frames: Sequence[SurfaceFrame], lab: np.ndarray, valid: np.ndarray,
                     k: int) -> List[Tuple[np.ndarray, np.ndarray]]:
    """Each target frame's cluster motions ``((k, 9) rotations, (k, 3) translations)``
    best fitted to the tracked positions: the ICP's first start."""
    stacked = np.stack([ref] + [f.tracked for f in frames])
    r0, t0 = cluster_motions(stacked[:, valid], lab[valid])
    return [(r0[i + 1].reshape(k, 9).copy(), t0[i + 1].copy()) for i in range(len(frames))]


def _fit_on_surfaces(ref: np.ndarray, normals: np.ndarray, lab: np.ndarray, k: int, frames: Sequence[SurfaceFrame],
                     motions: List[Tuple[np.ndarray, np.ndarray]], options) -> List[Tuple[np.ndarray, np.ndarray]]:
    """The cluster motions aligned onto each target frame's surface by ICP, starting from
    ``motions``, on at most ``MAX_FIT_POINTS`` members per cluster."""
    fitted = []
    fit_labels = _fit_subset(lab, k)
    for f, (r, t) in zip(frames, motions):
        fitted.append(_core.fit_surface_motions(ref, normals, fit_labels, f.target, f.tracked, r, t, options))
    return [(np.ascontiguousarray(r), np.ascontiguousarray(t)) for r, t in fitted]


def _surface_cost(ref: np.ndarray, normals: np.ndarray, lab: np.ndarray, k: int, frames: Sequence[SurfaceFrame],
                  motions: List[Tuple[np.ndarray, np.ndarray]], adj, band: int, valid: np.ndarray, options,
                  unreachable: float) -> np.ndarray:
    """The ``(n, k)`` data cost of a round: the summed distance to the target surfaces of
    the vertices within ``band`` rings of a boundary, for their own and the nearby
    clusters; 0 for deeper vertices in their own cluster, ``unreachable`` elsewhere."""
    n = lab.shape[0]
    vs, cs = _candidates(lab, k, adj, band, valid)
    total = np.zeros(vs.size)
    for f, (r, t) in zip(frames, motions):
        total += _core.surface_costs(ref, normals, vs, cs, f.target, f.tracked, r, t, options)
    cost = np.full((n, k), unreachable)
    cost[np.arange(n), np.maximum(lab, 0)] = 0.0
    cost[vs, cs] = total
    cost[~valid] = 0.0
    return cost


def _without_vanished(lab: np.ndarray, valid: np.ndarray, present: np.ndarray, k: int, ids: np.ndarray,
                      motions: List[Tuple[np.ndarray, np.ndarray]]):
    """The labels renumbered over the ``present`` clusters of ``k``, with their ids and
    motions (``lab`` is changed in place)."""
    remap = np.full(k, -1, dtype=np.int64)
    remap[present] = np.arange(present.size)
    lab[valid] = remap[lab[valid]]
    return lab, ids[present], [(r[present], t[present]) for r, t in motions]
