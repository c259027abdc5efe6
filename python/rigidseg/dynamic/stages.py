"""Global mode's stages after the frame loop (:mod:`rigidseg.dynamic.loop`): the
whole-sequence refinement, ``num_clusters`` forcing, the per-window merges of
time-varying ``global-merge`` and the clusters' motions over the sequence."""
from __future__ import annotations

from collections import deque
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

from .. import _core
from ..params import Params
from ..segmentation import FrameMotion, LabelStore
from .boundary import cluster_motions, motion_costs, refine_labels
from .clustering import ClusterState, FrameContext, apply_split, cluster_adjacency, dense_labels, spectral_split
from .motions import frame_motion, vertex_frames
from .sequence import absorb_small, merge_by_fit, sliver_islands, split_by_gain
from .sequence_cuts import SpectralCuts
from .skin_assignment import skinning_labels
from .temporal import smooth_groupings
from .window_merge import merge_static


def global_motions(read, N: int, labels: np.ndarray):
    """Second pass of global mode: each cluster's transform from frame 0 to every frame,
    and per frame its transform to the next frame with the residual."""
    ids, dense = dense_labels(labels)
    V0 = np.array(read(0))
    T0 = np.empty((len(ids), N, 4, 4))
    motions: List[FrameMotion] = []
    prev = V0
    T0[:, 0] = np.eye(4)
    for f in range(1, N):
        Vf = np.array(read(f))
        T, _, _ = _core.fit_cluster_motions(V0, Vf, dense, len(ids))
        T0[:, f] = T[:, 0]
        step, _, mean = _core.fit_cluster_motions(prev, Vf, dense, len(ids))
        motions.append(FrameMotion(cluster_ids=ids, to_next=step[:, 0], residual=mean[:, 0]))
        prev = Vf
    motions.append(FrameMotion(cluster_ids=ids))
    return ids, T0, motions


def merge_per_window(state: ClusterState, read, N: int, edges: np.ndarray, params: Params,
                      keys, decide_on: Optional[np.ndarray] = None
                      ) -> Tuple[List[np.ndarray], List[FrameMotion]]:
    """Time-varying labels from the global clusters: in each frame's window (k .. k+w-1)
    the clusters that do not move against each other merge (``rigidseg.dynamic.window_merge.
    merge_static``), the windows' groupings are made coherent in time
    (``rigidseg.dynamic.temporal.smooth_groupings``, ``Params.switch_cost``), and the last frame
    keeps the previous frame's labels. Events record where the grouping changes: a merge
    when two clusters start moving together, a split when they stop.

    ``decide_on``: the labels whose motions decide the merges (default: the clusters
    themselves). Clusters after the skinning assignment, and surface-refined clusters of
    an unconstrained sequence, are merged as the rigid-fit clusters before them are:
    those are the boundaries the motions fit."""
    w = params.window
    soft_ratio = params.window_merge_soft_ratio
    base = state.labels.copy()
    decide = base if decide_on is None else np.asarray(decide_on, dtype=np.int64)
    decide_ids, decide_dense = dense_labels(decide)
    global_ids = np.union1d(decide_ids, dense_labels(base)[0])
    adjacency = cluster_adjacency(decide_dense, edges, None, len(decide_ids))[0]  # every window starts from decide
    def window_merges(reference: np.ndarray, targets: np.ndarray) -> Dict[int, int]:
        _, merges = merge_static(reference, targets, decide, edges, params.window_merge_ratio,
                                 params.window_merge_tolerance, 1.0,
                                 bridges=params.window_merge_bridges,
                                 soft_ratio=soft_ratio, gate=params.window_merge_gate, adjacency=adjacency)
        owner = {int(c): int(c) for c in global_ids}  # global cluster -> this frame's cluster
        for keep, gone in merges:
            for c, o in owner.items():
                if o == gone:
                    owner[c] = keep
        return owner

    # Windows are independent: two merge at once (their C++ part releases the GIL) while
    # the next frames are read; a few windows in flight bound the memory.
    owners: List[Dict[int, int]] = []
    pending: deque = deque()
    window: deque = deque()
    nxt = 0
    with ThreadPoolExecutor(max_workers=2) as pool:
        for k in range(N - 1):  # the last frame has no later frame in its window
            while nxt < min(k + w, N):
                window.append(np.array(read(nxt)))
                nxt += 1
            pending.append(pool.submit(window_merges, window[0], np.concatenate(list(window)[1:], axis=0)))
            if len(pending) > 3:
                owners.append(pending.popleft().result())
            window.popleft()
        owners.extend(f.result() for f in pending)
    sizes = {int(c): float((base == c).sum()) for c in global_ids}
    owners = smooth_groupings(owners, sizes, params.switch_cost)
    labels_out = LabelStore()
    motions_out: List[FrameMotion] = []
    previous: Dict[int, int] = {}
    current = np.array(read(0))
    for k in range(N):
        if k < N - 1:
            owner = owners[k]
            labels = base.copy()
            for c, o in owner.items():
                if o != c:
                    labels[base == c] = o
            for gone, keep in owner.items():
                if gone != keep and previous.get(gone, gone) != keep:
                    state.events.append({"frame": k, "key": keys[k], "type": "merge", "cluster": keep,
                                         "with": gone, "reason": "static"})
                if k > 0 and gone == keep and previous.get(gone, gone) != gone:
                    state.events.append({"frame": k, "key": keys[k], "type": "split",
                                         "cluster": previous[gone], "into": [previous[gone], gone],
                                         "reason": "moving"})
            previous = owner
            following = np.array(read(k + 1))
            motions_out.append(frame_motion(current, following, labels))
            current = following
        else:
            labels = labels_out[len(labels_out) - 1].astype(np.int64)
            motions_out.append(FrameMotion(cluster_ids=dense_labels(labels)[0]))
        labels_out.append(labels.astype(np.int32))
    return labels_out, motions_out


def refine_over_sequence(state: ClusterState, read, N: int, faces: np.ndarray, edges: np.ndarray,
                          params: Params, mass: np.ndarray, min_mass: float,
                          noise: Callable[[], float] = lambda: 0.0) -> Optional[np.ndarray]:
    """Global mode's whole-sequence stage (``rigidseg.dynamic.sequence``), on at most
    ``sequence_refine_frames`` evenly spaced frames: small clusters absorbed, clusters
    split where a cut divides their rigid cost by ``sequence_split_gain``, adjacent
    clusters merged while one motion explains each within ``sequence_merge_gain``, then
    the boundary refinement against the clusters' motions (``rigidseg.dynamic.boundary``).
    ``noise``: estimates the deviation of the data's vertex noise in its length unit
    (``rigidseg.dynamic.noise``), called when the split test first needs it; the test's
    costs are taken above it."""
    count = min(N, params.sequence_refine_frames)
    picks = np.unique(np.round(np.linspace(0, N - 1, count)).astype(int))
    frames = np.stack([np.array(read(int(i))) for i in picks])
    # the stage works on the labelled vertices (those on a face) apart from sliver
    # islands: no fit or assignment sees those, and each joins a part at the end
    islands = sliver_islands(state.labels, edges, mass, min_mass)
    valid = (state.labels >= 0) & ~islands
    sub = vertex_frames(frames, valid)
    remap = np.full(valid.size, -1, dtype=np.int64)
    remap[valid] = np.arange(int(valid.sum()))
    inner = edges[valid[edges[:, 0]] & valid[edges[:, 1]]]
    sub_edges = remap[inner]
    faces = remap[faces[valid[faces].all(axis=1)]]
    labels = state.labels[valid].copy()
    sub_mass = mass[valid]

    def log(event: dict) -> None:
        state.events.append({"frame": N - 1, "key": "", **event})

    def new_id() -> int:
        state.next_id += 1
        return state.next_id - 1

    def refine(labels: np.ndarray, swaps: int) -> np.ndarray:
        if params.sequence_refine == "none":
            return labels
        refined = refine_labels(sub, faces, labels, method=params.sequence_refine, reference=0,
                                edges=sub_edges, swaps=swaps if params.sequence_refine == "graphcut" else 0,
                                converged=params.sequence_refine_converged,
                                min_share=min_mass / float(sub_mass.sum()))
        moved = int((refined != labels).sum())
        if moved:
            log({"type": "refine", "moved": moved})
        return refined

    # Refine first: the split test needs clean boundaries (a ragged boundary leaves
    # vertices of the neighbour inside, and no cut of the cluster is then near rigid).
    labels = absorb_small(sub, refine(labels, swaps=10), sub_edges, min_mass, log, sub_mass)
    changed = labels
    if params.sequence_split_gain > 0:
        cuts = SpectralCuts(sub, sub_edges, sub_mass, min_mass, params.seed)
        # a residual of rigid_tolerance mean edges in every frame: what the frame loop
        # counts as rigid
        mean_edge = float(np.linalg.norm(sub[0][sub_edges[:, 0]] - sub[0][sub_edges[:, 1]], axis=1).mean())
        rigid_cost = (params.rigid_tolerance * mean_edge) ** 2 * len(sub)
        changed = split_by_gain(sub, changed, sub_edges, min_mass, params.sequence_split_gain,
                                new_id, log, sub_mass, propose=cuts, rigid_cost=rigid_cost,
                                noise=noise)
    merge_gain = params.sequence_merge_gain
    if merge_gain > 0:
        changed = merge_by_fit(sub, changed, sub_edges, merge_gain, log)
    if not np.array_equal(changed, labels):
        labels = absorb_small(sub, refine(changed, swaps=0), sub_edges, min_mass, log, sub_mass)
    rigid_labels = None
    if params.sequence_assign == "skinning":
        rigid_labels = state.labels.copy()
        rigid_labels[valid] = labels
        place_islands(frames, rigid_labels, valid, islands, edges)

        ids, dense = dense_labels(labels)
        assigned = ids[skinning_labels(sub, dense, sub_edges)]
        moved = int((assigned != labels).sum())
        if moved:
            log({"type": "refine", "moved": moved, "reason": "skinning"})
        labels = absorb_small(sub, assigned, sub_edges, min_mass, log, sub_mass)
    state.labels = state.labels.copy()
    state.labels[valid] = labels
    place_islands(frames, state.labels, valid, islands, edges, log)
    return rigid_labels


def place_islands(frames: np.ndarray, labels: np.ndarray, valid: np.ndarray, islands: np.ndarray,
                  edges: np.ndarray, log=None) -> None:
    """Give each sliver island of ``islands`` (in place, in ``labels``) the cluster of the
    ``valid`` vertices whose rigid motion over ``frames`` explains it best."""
    if not islands.any() or not valid.any():
        return
    ids, dense = dense_labels(labels[valid])
    r, t = cluster_motions(vertex_frames(frames, valid), dense)
    members = np.flatnonzero(islands)
    pieces = np.asarray(_core.connected_pieces(np.where(islands, 0, -1).astype(np.int64), edges),
                        dtype=np.int64)[members]
    cost = motion_costs(vertex_frames(frames, members), r, t)  # (island vertices, clusters)
    for p in np.unique(pieces):
        on = pieces == p
        best = int(ids[int(np.argmin(cost[on].sum(axis=0)))])
        if log:
            log({"type": "merge", "cluster": best, "with": int(labels[members[on][0]]), "reason": "small"})
        labels[members[on]] = best


def force_cluster_count(state: ClusterState, edges: np.ndarray, V0: np.ndarray, mean_distance: np.ndarray,
                         params: Params, length_unit: float, frame: int, key: str) -> bool:
    """Global mode with ``num_clusters``: merge or split until exactly K clusters.
    Returns whether anything changed.

    Uses the per-edge motion distances averaged over the whole sequence: merging joins
    the adjacent pair with the smallest mean distance across their shared edges;
    splitting cuts the cluster with the most internal motion disagreement in two.
    """
    K = params.num_clusters
    events_before = len(state.events)
    weights = 1.0 / (mean_distance + params.eps)
    ctx = FrameContext(frame, key, V0, V0, edges, mean_distance, weights, length_unit, 1.0, 3.0, params.eps)
    failed = set()
    forced = params.replace(cut_contrast=0.0)
    while True:
        ids, dense = dense_labels(state.labels)
        C = len(ids)
        if C == K:
            return len(state.events) > events_before
        if C > K:
            pairs, _, counts, (inv, idx) = cluster_adjacency(dense, edges, None, C)
            if len(pairs) == 0:
                return len(state.events) > events_before  # disconnected components cannot merge
            mean_d = np.bincount(inv, weights=mean_distance[idx], minlength=len(pairs)) / counts
            p = int(np.argmin(mean_d))
            a, b = int(ids[pairs[p, 0]]), int(ids[pairs[p, 1]])
            sa, sb = int((state.labels == a).sum()), int((state.labels == b).sum())
            keep, gone = (a, b) if sa >= sb else (b, a)
            state.labels[state.labels == gone] = keep
            state.events.append({"frame": frame, "key": key, "type": "merge", "cluster": keep, "with": gone,
                                 "reason": "num_clusters"})
            continue
        inside = dense[edges[:, 0]] == dense[edges[:, 1]]
        disagreement = np.bincount(dense[edges[inside, 0]], weights=mean_distance[inside], minlength=C)
        order = [int(i) for i in np.argsort(-disagreement, kind="stable") if int(ids[i]) not in failed]
        if not order:
            return len(state.events) > events_before
        cid = int(ids[order[0]])
        # A requested count overrides the "is this a motion discontinuity" test.
        result, vertices = spectral_split(ctx, state.labels == cid, forced, num_clusters=2)
        if result["num_pieces"] < 2:
            failed.add(cid)
            continue
        apply_split(state, cid, vertices, result, frame, key)
