"""Temporal coherence of a time-varying segmentation: a grouping changes only when the
motion does.

Each window decides on its own which global clusters move together. Decisions near a
threshold flip from one window to the next, and every flip is a split or merge event
although nothing changed in the motion. :func:`smooth_groupings` finds, for every pair
of clusters, the sequence of together / apart states that disagrees least with the
windows' decisions plus ``switch_cost`` per change of state (a Potts model in time,
solved exactly per pair by dynamic programming), then rebuilds each frame's groups from
the pairs kept together. A change that the windows agree on for more than
``2 * switch_cost`` frames is kept; shorter flickers are removed.
"""
from __future__ import annotations

from typing import Dict, List, Mapping, Sequence

import numpy as np

__all__ = ["smooth_pair_states", "smooth_groupings"]


def smooth_pair_states(raw: np.ndarray, switch_cost: float) -> np.ndarray:
    """The binary sequence minimizing mismatches with ``raw`` plus ``switch_cost`` per change.

    Parameters
    ----------
    raw : numpy.ndarray ``(T,)`` bool
    switch_cost : float
        Cost of one change of state, in frames of disagreement (0: ``raw`` itself).

    Returns
    -------
    numpy.ndarray ``(T,)`` bool. Ties keep the earlier state (fewer changes).

    Examples
    --------
    >>> smooth_pair_states(np.array([0, 0, 1, 0, 0, 1, 1, 1, 1], bool), 1.25).astype(int).tolist()
    [0, 0, 0, 0, 0, 1, 1, 1, 1]
    """
    raw = np.asarray(raw, dtype=bool)
    T = raw.size
    if T == 0 or switch_cost <= 0:
        return raw.copy()
    values = raw.tolist()
    cost0, cost1 = float(values[0]), float(not values[0])  # state 0 (apart), state 1 (together)
    back = [(0, 1)] * T  # the previous state of each state at t
    for t in range(1, T):
        stay0, move0 = cost0, cost1 + switch_cost
        stay1, move1 = cost1, cost0 + switch_cost
        back[t] = (0 if stay0 <= move0 else 1, 1 if stay1 <= move1 else 0)
        cost0, cost1 = min(stay0, move0) + float(values[t]), min(stay1, move1) + float(not values[t])
    out = np.empty(T, dtype=bool)
    state = 0 if cost0 <= cost1 else 1
    for t in range(T - 1, -1, -1):
        out[t] = bool(state)
        state = back[t][state] if t > 0 else state
    return out


def smooth_groupings(owners: Sequence[Mapping[int, int]], sizes: Mapping[int, float],
                     switch_cost: float) -> List[Dict[int, int]]:
    """Groupings of clusters per frame, made coherent in time.

    Parameters
    ----------
    owners : sequence of dict
        Per frame, every cluster id -> the id of its group (clusters of one group share it).
    sizes : dict
        Cluster id -> size; a group is named after its largest member (ties: lowest id),
        so a group keeps its name while members join and leave it.
    switch_cost : float
        See :func:`smooth_pair_states`.

    Returns
    -------
    list of dict, as ``owners``.
    """
    if not owners:
        return []
    clusters = sorted(owners[0])
    T = len(owners)
    index = {c: i for i, c in enumerate(clusters)}
    group = np.array([[index[o[c]] for c in clusters] for o in owners])  # (T, C) group index per cluster
    together = {}
    C = len(clusters)
    for i in range(C):
        same = group == group[:, [i]]  # (T, C)
        for j in np.flatnonzero(same[:, i + 1:].any(axis=0)) + i + 1:
            together[(i, int(j))] = smooth_pair_states(same[:, j], switch_cost)
    rank = sorted(range(C), key=lambda i: (-float(sizes.get(clusters[i], 0.0)), clusters[i]))
    out: List[Dict[int, int]] = []
    for t in range(T):
        parent = list(range(C))

        def find(x: int) -> int:
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x
        for (i, j), states in together.items():
            if states[t]:
                a, b = find(i), find(j)
                if a != b:
                    parent[max(a, b)] = min(a, b)
        name: Dict[int, int] = {}
        for i in rank:  # the largest member names its group
            name.setdefault(find(i), clusters[i])
        out.append({clusters[i]: name[find(i)] for i in range(C)})
    return out
