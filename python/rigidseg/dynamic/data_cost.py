"""The data cost of boundary refinement: how badly a rigid motion explains a vertex.

Every cluster's best rigid motion from the reference frame to every frame (Kabsch), and
each vertex's cost for cluster ``c``, ``D[v, c] = sum_f || R_fc x_v(ref) + t_fc - x_v(f) ||^2``
(the quantity ERMS sums); also the summed cost of one vertex set, or of a whole labelling,
under its clusters' own motions.
"""

from __future__ import annotations

from typing import Dict, Optional, Tuple

import numpy as np

from .. import _core
from .motions import best_rigid_motions, vertex_frames

__all__ = ["cluster_motions", "motion_costs", "VertexCosts", "cluster_cost", "cluster_own_costs", "labelling_cost"]


def cluster_motions(vertices: np.ndarray, labels: np.ndarray,
                    reference: int = 0) -> Tuple[np.ndarray, np.ndarray]:
    """Best rigid motion of every cluster from frame ``reference`` to every frame.

    Parameters
    ----------
    vertices : numpy.ndarray ``(F, n, 3)``.
    labels : numpy.ndarray ``(n,)`` int, clusters 0..K-1.
    reference : int

    Returns
    -------
    rotations ``(F, K, 3, 3)``, translations ``(F, K, 3)``.
    """
    v = np.asarray(vertices, dtype=np.float64)
    return best_rigid_motions(v[reference], v, labels)


def motion_costs(vertices: np.ndarray, rotations: np.ndarray, translations: np.ndarray,
                 reference: int = 0) -> np.ndarray:
    """Data cost ``D[v, c] = sum_f ||R_fc x_v(ref) + t_fc - x_v(f)||^2``, ``(n, K)``.

    Each entry is summed over the frames in order from its own residuals (C++,
    ``_core.motion_costs``), so it does not depend on which other motions are evaluated
    with it.
    """
    return VertexCosts(vertices, reference)(rotations, translations)


class VertexCosts:
    """:func:`motion_costs` of one set of frames under several sets of motions (the
    rounds of a boundary refinement). A round refits every cluster, but only the clusters
    whose members changed get a new motion: the columns of the motions the last call
    already evaluated are reused (an entry depends only on its vertex and its motion, so
    a reused column is the one a new evaluation would give, to the bit)."""

    def __init__(self, vertices: np.ndarray, reference: int = 0):
        q = np.ascontiguousarray(vertices, dtype=np.float64)
        self.n_frames, self.n = q.shape[0], q.shape[1]
        self.reference = int(reference)
        self._frames = q.reshape(-1, 3)
        self._columns: Dict[bytes, np.ndarray] = {}  # motion -> its costs, from the last call

    def _motions(self, rotations: np.ndarray, translations: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        r = np.asarray(rotations, dtype=np.float64)
        k = r.shape[1]
        return r.reshape(self.n_frames, k, 9), np.asarray(translations, dtype=np.float64).reshape(self.n_frames, k, 3)

    def __call__(self, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
        """``D (n, K)`` under ``rotations (F, K, 3, 3)`` and ``translations (F, K, 3)``."""
        r, t = self._motions(rotations, translations)
        k = r.shape[1]
        keys = [r[:, c].tobytes() + t[:, c].tobytes() for c in range(k)]
        new: Dict[bytes, int] = {}  # a motion the last call did not have -> its first column
        for c, key in enumerate(keys):
            if key not in self._columns:
                new.setdefault(key, c)
        columns = dict(self._columns)
        if new:
            todo = list(new.values())
            computed = _core.motion_costs(self._frames, self.n, self.reference,
                                          np.ascontiguousarray(r[:, todo]).reshape(-1, 9),
                                          np.ascontiguousarray(t[:, todo]).reshape(-1, 3))
            columns.update(zip(new, computed.T))
        # kept apart from the returned matrix, which callers may change
        self._columns = {key: columns[key] for key in keys}
        return np.stack([columns[key] for key in keys], axis=1)

    def own(self, rotations: np.ndarray, translations: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """``D[v, labels[v]]`` ``(n,)``: each vertex's cost under its own cluster's motion
        (the same bits as that entry of a call)."""
        r, t = self._motions(rotations, translations)
        return _core.own_motion_costs(self._frames, self.n, self.reference, np.ascontiguousarray(r).reshape(-1, 9),
                                      np.ascontiguousarray(t).reshape(-1, 3),
                                      np.ascontiguousarray(labels, dtype=np.int64))


def cluster_cost(v: np.ndarray, mask: np.ndarray, reference: int) -> float:
    """Summed data cost of the vertices ``mask`` moved by one common best rigid motion."""
    sub = vertex_frames(v, mask)
    r, t = best_rigid_motions(sub[reference], sub, np.zeros(sub.shape[1], dtype=np.int64))
    return float(motion_costs(sub, r, t, reference).sum())


def cluster_own_costs(v: np.ndarray, lab: np.ndarray, k: int, reference: int = 0,
                      costs: Optional[VertexCosts] = None) -> np.ndarray:
    """Each cluster's summed data cost under its own best rigid motion, ``(k,)`` (labels
    ``lab`` 0..k-1); ``costs``: a :class:`VertexCosts` of ``v`` and ``reference`` already
    made."""
    r, t = cluster_motions(v, lab, reference)
    costs = VertexCosts(v, reference) if costs is None else costs
    return np.bincount(lab, weights=costs.own(r, t, lab), minlength=k)


def labelling_cost(v: np.ndarray, lab: np.ndarray, reference: int, costs: Optional[VertexCosts] = None) -> float:
    """Summed data cost of every vertex in its own cluster (labels ``lab`` 0..K-1), each
    cluster moved by its best rigid motion; ``costs``: a :class:`VertexCosts` of ``v``
    and ``reference`` already made."""
    r, t = cluster_motions(v, lab, reference)
    costs = VertexCosts(v, reference) if costs is None else costs
    return float(costs.own(r, t, lab).sum())
