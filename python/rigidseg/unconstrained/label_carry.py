"""Carrying labels from one frame of an unconstrained sequence to another (paper 5.3).

:func:`carry_labels` maps cluster ids through the vertex maps of a frame pair (the C++
``transfer_labels``: scatter along one map, gather the unlabelled vertices along the
other, cut the labels into connected pieces), rejoins the pieces that are map noise, and
gives new pieces new ids with their events. Used by both unconstrained methods.
"""
from __future__ import annotations

from typing import Dict, List, Optional, Tuple

import numpy as np

from .. import _core
from ..dynamic.frame_state import ClusterState, dense_labels
from ..params import Params

__all__ = ["carry_labels", "min_vertices"]


def carry_labels(state: ClusterState, scatter: np.ndarray, gather: np.ndarray, edges: np.ndarray,
                 on_edge: np.ndarray, min_vertices: int, frame: int, key: str,
                 motion: Optional[Tuple[np.ndarray, np.ndarray]] = None) -> Dict[str, int]:
    """Carry ``state.labels`` (cluster ids of the source frame) to the destination frame.

    Runs :func:`_core.transfer_labels` on dense labels and maps its output back to cluster
    ids: a kept label keeps its cluster's id; a piece split onto another mesh component
    gets a new id (``state.next_id``) and a ``split`` event with ``reason="transfer"``,
    unless it touches another cluster and is either smaller than ``min_vertices`` or, with
    ``motion`` = (destination positions, their positions in the following frame), moves
    with that neighbour rather than with its own cluster (the piece's vertices are better
    predicted by the neighbour's rigid motion than by the kept piece's): then it joins the
    neighbour it shares the most edges with. Such pieces are labels that bled across a
    contact (parts fused in the source frame, apart in the destination), not a cluster
    that now spans two meshes. A component no label reached gets a new
    id (event ``new``). Ids that do not reach the destination get a ``lost`` event.
    Vertices on no edge are labelled -1. On return ``state.labels`` holds the destination's
    labels.

    Frame k -> k+1: ``scatter`` = forward map, ``gather`` = backward map; frame k+1 -> k
    (global mode): ``scatter`` = backward map, ``gather`` = forward map.

    Returns the counters of the C++ transfer (``scattered``, ``gathered``, ``split``,
    ``absorbed``) and ``rejoined`` (split pieces that joined a neighbour).
    """
    ids, dense = dense_labels(state.labels)
    C = len(ids)
    r = _core.transfer_labels(dense, np.asarray(scatter, dtype=np.int64), np.asarray(gather, dtype=np.int64),
                              edges)
    out = np.asarray(r["labels"], dtype=np.int64).copy()
    parent = np.asarray(r["parent"], dtype=np.int64)
    L = int(r["num_labels"])
    out[~on_edge] = -1
    sizes = np.bincount(out[out >= 0], minlength=L)
    rejoined = _rejoin_pieces(out, sizes, parent, C, L, edges, min_vertices, motion)
    labels, splits = _to_cluster_ids(state, ids, out, sizes, parent, L, frame, key)
    state.labels = labels.astype(np.int64)
    return {"scattered": int(r["scattered"]), "gathered": int(r["gathered"]), "split": len(
        [l for ls in splits.values() for l in ls]), "absorbed": int(r["absorbed"]), "rejoined": rejoined}


def _rejoin_pieces(out: np.ndarray, sizes: np.ndarray, parent: np.ndarray, C: int, L: int, edges: np.ndarray,
                   min_vertices: int, motion: Optional[Tuple[np.ndarray, np.ndarray]]) -> int:
    """carry_labels' split pieces (dense labels ``C..L-1`` with a parent) that touch another
    label join it when small or moving with it, smallest piece first; ``out`` and
    ``sizes`` are updated in place. Returns the number of pieces that joined."""
    rejoined = 0
    T = None
    if motion is not None and L > C:
        T, _, _ = _core.fit_cluster_motions(np.ascontiguousarray(motion[0]), np.ascontiguousarray(motion[1]),
                                            out, L)
        T = T[:, 0]
    pieces = [l for l in range(C, L) if parent[l] >= 0 and sizes[l] > 0]
    for l in sorted(pieces, key=lambda x: (sizes[x], x)):
        a, b = out[edges[:, 0]], out[edges[:, 1]]
        touching = np.concatenate([b[(a == l) & (b != l)], a[(b == l) & (a != l)]])
        touching = touching[touching >= 0]
        if len(touching) == 0:
            continue
        values, counts = np.unique(touching, return_counts=True)
        target = int(values[np.argmax(counts)])
        if sizes[l] >= min_vertices:
            if T is None or sizes[parent[l]] == 0:
                continue
            mine = out == l
            src, dst = motion[0][mine], motion[1][mine]

            def error(M):
                return float((((src @ M[:3, :3].T) + M[:3, 3] - dst) ** 2).sum())

            if not error(T[target]) < error(T[parent[l]]):
                continue
        out[out == l] = target
        sizes[target] += sizes[l]
        sizes[l] = 0
        rejoined += 1
    return rejoined


def _to_cluster_ids(state: ClusterState, ids: np.ndarray, out: np.ndarray, sizes: np.ndarray, parent: np.ndarray,
                    L: int, frame: int, key: str) -> Tuple[np.ndarray, Dict[int, List[int]]]:
    """carry_labels' dense output labels as cluster ids: kept labels keep their cluster's
    id, other pieces get new ids; with the ``new``, ``split`` and ``lost`` events. Returns
    the labels and each split parent's new pieces."""
    C = len(ids)
    new_id = np.full(L, -1, dtype=np.int64)
    new_id[:C] = ids
    splits: Dict[int, List[int]] = {}
    for l in range(C, L):
        if sizes[l] == 0:
            continue
        new_id[l] = state.next_id
        state.next_id += 1
        if parent[l] >= 0:
            splits.setdefault(int(parent[l]), []).append(l)
        else:
            state.events.append({"frame": frame, "key": key, "type": "new", "reason": "transfer",
                                 "cluster": int(new_id[l]), "size": int(sizes[l])})
    labels = np.where(out >= 0, new_id[np.maximum(out, 0)], -1)
    for p, pieces in sorted(splits.items()):
        cid = int(ids[p])
        state.confirmed.pop(cid, None)
        into = [cid] + [int(new_id[l]) for l in pieces]
        state.events.append({"frame": frame, "key": key, "type": "split", "reason": "transfer",
                             "cluster": cid, "into": into,
                             "sizes": [int(sizes[p])] + [int(sizes[l]) for l in pieces]})
    for p in range(C):
        if sizes[p] == 0:
            cid = int(ids[p])
            state.confirmed.pop(cid, None)
            state.events.append({"frame": frame, "key": key, "type": "lost", "reason": "transfer",
                                 "cluster": cid})
    return labels, splits


def min_vertices(params: Params, on_edge: np.ndarray) -> int:
    """The minimum cluster size in vertices of a frame whose usable vertices are ``on_edge``."""
    return max(1, int(np.ceil(params.min_cluster_size * int(np.count_nonzero(on_edge)))))
