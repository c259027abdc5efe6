"""The per-frame segmentation policy: merge (time-varying), then refine (paper 5.1-5.2).

Everything here works on one frame's *context* (the window's positions, the mesh
edges and their motion distances) and a :class:`ClusterState` that the frame loop
passes from frame to frame (both in :mod:`rigidseg.dynamic.frame_state`, importable from
here too). The heavy lifting is in the C++ kernels of ``_core``.
"""
from __future__ import annotations

from typing import List, Optional

import numpy as np

from .. import _core
from ..params import Params
from .frame_state import ClusterState, FrameContext, dense_labels


FIRST_FRAME_PASSES = 3


def cluster_motions(ctx: FrameContext, labels: np.ndarray):
    """Each cluster's rigid motion over the window.

    Returns
    -------
    ids : (C,) int64
    transforms : (C, m, 4, 4)
    rms : (C, m)
        RMS residual of the fit.
    mean_residual : (C, m)
        Mean residual distance (the paper's residual error).
    """
    ids, dense = dense_labels(labels)
    T, rms, mean = _core.fit_cluster_motions(ctx.reference, ctx.targets, dense, len(ids))
    return ids, T, rms, mean


def cluster_adjacency(dense: np.ndarray, edges: np.ndarray, points: Optional[np.ndarray], num_clusters: int):
    """Pairs of clusters that share mesh edges, with the centroid of their shared edges.

    Returns
    -------
    pairs : (P, 2) int64 dense cluster indices, a < b
    centers : (P, 3) float64, or None when ``points`` is None
    counts : (P,) int64 shared edges
    members : (E_cross,) int64 pair index of each crossing edge, and the edge indices
    """
    a, b = dense[edges[:, 0]], dense[edges[:, 1]]
    cross = (a != b) & (a >= 0) & (b >= 0)
    idx = np.flatnonzero(cross)
    lo, hi = np.minimum(a[idx], b[idx]), np.maximum(a[idx], b[idx])
    keys, inv = np.unique(lo * num_clusters + hi, return_inverse=True)
    pairs = np.stack([keys // num_clusters, keys % num_clusters], axis=1).astype(np.int64)
    counts = np.bincount(inv, minlength=len(keys))
    centers = None
    if points is not None:
        mid = 0.5 * (points[edges[idx, 0]] + points[edges[idx, 1]])
        centers = np.zeros((len(keys), 3))
        for j in range(3):  # bincount sums in input order, as np.add.at does, and is many times faster
            centers[:, j] = np.bincount(inv, weights=mid[:, j], minlength=len(keys))
        centers /= np.maximum(counts, 1)[:, None]
    return pairs, centers, counts, (inv, idx)


def spectral_split(ctx: FrameContext, mask: np.ndarray, params: Params, num_clusters: int = 0,
                   weights: Optional[np.ndarray] = None, distances: Optional[np.ndarray] = None):
    """Spectral clustering of the vertices in ``mask`` (one connected cluster).

    Returns the C++ result dict (``labels`` local to ``vertices``) and ``vertices``.
    """
    vertices = np.flatnonzero(mask)
    local = np.full(mask.shape[0], -1, dtype=np.int64)
    local[vertices] = np.arange(len(vertices))
    inside = mask[ctx.edges[:, 0]] & mask[ctx.edges[:, 1]]
    if weights is None or distances is None:
        distances, weights = ctx.motion_graph(inside)
    result = _core.spectral_split(
        local[ctx.edges[inside]], weights[inside], distances[inside], len(vertices),
        max_clusters=params.max_clusters, num_clusters=num_clusters,
        eigengap_mode=params.eigengap_mode, eigengap_threshold=params.eigengap_threshold,
        min_cluster_size=ctx.min_mass, seed=params.seed,
        kmeans_restarts=params.kmeans_restarts, min_cut_contrast=params.cut_contrast,
        vertex_mass=ctx.masses(vertices),
    )
    return result, vertices


def apply_split(state: ClusterState, cluster_id: int, vertices: np.ndarray, result: dict,
                ctx_frame: int, key: str) -> List[int]:
    """Relabel a split cluster: its largest piece keeps the id, the others get new ids."""
    pieces = np.asarray(result["labels"])
    count = int(result["num_pieces"])
    new_ids = np.array([cluster_id] + list(range(state.next_id, state.next_id + count - 1)), dtype=np.int64)
    state.next_id += count - 1
    state.labels[vertices] = new_ids[pieces]
    state.confirmed.pop(cluster_id, None)
    state.events.append({
        "frame": ctx_frame, "key": key, "type": "split", "cluster": int(cluster_id),
        "into": [int(i) for i in new_ids], "sizes": [int(s) for s in np.bincount(pieces, minlength=count)],
    })
    return [int(i) for i in new_ids]


def refine(ctx: FrameContext, state: ClusterState, params: Params) -> None:
    """Spectral clustering inside each cluster (paper 5.1), skipping rigid ones.

    With ``params.split_passes > 1`` the pieces a split creates are examined again in
    the same frame (up to that many passes), so a cluster holding several articulations
    is cut until every piece is rigid or left whole by the eigengap. The first frame of
    a time-varying segmentation always gets at least ``FIRST_FRAME_PASSES``.
    """
    passes = max(1, params.split_passes)
    if ctx.frame == 0 and params.mode == "time-varying":
        # Frame 0's labels are reported, and no earlier frame began its splits: pieces
        # are examined again until stable.
        passes = max(passes, FIRST_FRAME_PASSES)
    todo = None
    for _ in range(passes):
        todo = _refine_pass(ctx, state, params, todo)
        if not todo:
            break


def _refine_pass(ctx: FrameContext, state: ClusterState, params: Params, only=None) -> List[int]:
    ids, _, rms, _ = cluster_motions(ctx, state.labels)
    dense = dense_labels(state.labels)[1]
    valid = state.labels >= 0
    sizes = np.bincount(dense[valid], weights=ctx.masses(np.flatnonzero(valid)), minlength=len(ids))
    counts = np.bincount(dense[valid], minlength=len(ids))
    created: List[int] = []
    for ci, cid in enumerate(ids):
        cid = int(cid)
        if only is not None and cid not in only:
            continue
        if sizes[ci] < 2 * ctx.min_mass or counts[ci] < 3:
            continue
        residual = float(rms[ci].max()) / ctx.mean_edge
        if params.skip_rigid:
            if residual <= params.rigid_tolerance:
                continue
            before = state.confirmed.get(cid)
            # recheck_frames: a window where other parts move is new evidence at the same
            # residual, so an old confirmation expires
            every = params.recheck_frames or 0
            expired = every > 0 and ctx.frame - state.confirmed_at.get(cid, ctx.frame) >= every
            if (before is not None and params.recheck_growth > 0 and residual <= params.recheck_growth * before
                    and not expired):
                continue
        result, vertices = spectral_split(ctx, state.labels == cid, params)
        if result["num_pieces"] <= 1:
            state.confirmed[cid] = residual
            state.confirmed_at[cid] = ctx.frame
            continue
        created.extend(apply_split(state, cid, vertices, result, ctx.frame, ctx.key))
    return created


def merge(ctx: FrameContext, state: ClusterState, params: Params) -> None:
    """Merge neighbouring clusters with similar motions (paper 5.2, time-varying mode).

    Clusters are visited from the smallest residual error up; a cluster merges with its
    closest neighbour under T_merge, unless spectral clustering would split the union
    again (then the pair is not retried this frame). Repeats until no merge applies.
    """
    if params.merge_threshold <= 0:
        return
    rejected = set()
    while True:
        ids, dense = dense_labels(state.labels)
        if len(ids) < 2:
            return
        pairs, centers, _, _ = cluster_adjacency(dense, ctx.edges, ctx.reference, len(ids))
        if len(pairs) == 0:
            return
        D = _core.cluster_pair_distances(
            ctx.reference, ctx.targets, dense, len(ids), pairs, centers,
            distance=params.distance, length_unit=ctx.length_unit, local_frame=True,
        )
        close = D < params.merge_threshold
        if not close.any():
            return
        _, _, mean = _core.fit_cluster_motions(ctx.reference, ctx.targets, dense, len(ids))
        order = np.argsort(mean.mean(axis=1), kind="stable")
        merged = False
        for a in order:
            cand = np.flatnonzero(close & ((pairs[:, 0] == a) | (pairs[:, 1] == a)))
            for p in cand[np.argsort(D[cand], kind="stable")]:
                ia, ib = int(ids[pairs[p, 0]]), int(ids[pairs[p, 1]])
                pair_key = (min(ia, ib), max(ia, ib))
                if pair_key in rejected:
                    continue
                union = (state.labels == ia) | (state.labels == ib)
                if not _union_stays_whole(ctx, state, union, params):
                    rejected.add(pair_key)
                    continue
                size_a, size_b = int((state.labels == ia).sum()), int((state.labels == ib).sum())
                keep, gone = (ia, ib) if size_a >= size_b else (ib, ia)
                state.labels[state.labels == gone] = keep
                state.confirmed.pop(keep, None)
                state.confirmed.pop(gone, None)
                state.events.append({"frame": ctx.frame, "key": ctx.key, "type": "merge",
                                     "cluster": keep, "with": gone, "distance": float(D[p])})
                merged = True
                break
            if merged:
                break
        if not merged:
            return


def _union_stays_whole(ctx: FrameContext, state: ClusterState, union: np.ndarray, params: Params) -> bool:
    """Would the refinement leave the union of two clusters whole?"""
    if params.skip_rigid:
        labels = np.where(union, 0, -1).astype(np.int64)
        _, rms, _ = _core.fit_cluster_motions(ctx.reference, ctx.targets, labels, 1)
        if float(rms[0].max()) / ctx.mean_edge <= params.rigid_tolerance:
            return True
    result, _ = spectral_split(ctx, union, params)
    return result["num_pieces"] <= 1


def reassign_boundary(ctx: FrameContext, state: ClusterState, params: Params, sweeps: int = 3) -> int:
    """Move boundary vertices to the adjacent cluster whose motion explains them best.

    The paper's main limitation is vertex assignment near articulations: spectral
    clustering cuts somewhere inside the transition zone. Here a vertex on a cluster
    boundary joins a neighbouring cluster when that cluster's rigid motion over the
    window predicts the vertex's positions clearly better (``params.boundary_factor``
    times the squared error, 0.5 by default) than its own cluster's. Clusters stay connected (stray pieces rejoin a neighbour).
    Selectable with ``Params.boundary`` (``"none"`` is the paper's behaviour).

    Returns the number of vertices moved.
    """
    moved_total = 0
    edges = ctx.edges
    m = ctx.targets.shape[0] // ctx.reference.shape[0]
    min_gain = (1.4e-5 * ctx.mean_edge) ** 2 * m  # gains under round-off do not count
    for _ in range(sweeps):
        ids, dense = dense_labels(state.labels)
        if len(ids) < 2:
            break
        moves = _core.boundary_moves(ctx.reference, ctx.targets, dense, len(ids), edges,
                                     params.boundary_factor, min_gain)
        if len(moves) == 0:
            break
        state.labels[moves[:, 0]] = ids[moves[:, 1]]
        moved_total += len(moves)
        enforce_connectivity(state, edges)
    return moved_total


def enforce_connectivity(state: ClusterState, edges: np.ndarray) -> None:
    """Keep each cluster id on its largest connected piece; other pieces join the
    neighbouring cluster they share the most edges with, smallest first (a piece with no
    neighbour takes a new id); ``_core.join_stray_pieces``."""
    labels, state.next_id = _core.join_stray_pieces(state.labels.astype(np.int64), edges, state.next_id)
    state.labels[:] = labels