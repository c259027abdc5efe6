"""The data cost of boundary refinement: how badly a rigid motion explains a vertex.

Every cluster's best rigid motion from the reference frame to every frame (Kabsch), and
each vertex's cost for cluster ``c``, ``D[v, c] = sum_f || R_fc x_v(ref) + t_fc - x_v(f) ||^2``
(the quantity ERMS sums); also the summed cost of one vertex set, or of a whole labelling,
under its clusters' own motions.
"""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from .motions import best_rigid_motions, vertex_frames

__all__ = ["cluster_motions", "motion_costs", "VertexCosts", "cluster_cost", "labelling_cost"]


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

    Computed in closed form with two matrix products (no ``(F, K, n, 3)`` temporary).
    """
    return VertexCosts(vertices, reference)(rotations, translations)


class VertexCosts:
    """:func:`motion_costs` of one set of frames under several sets of motions (the
    rounds of a boundary refinement): the frames' vertex-major layout and squared norms
    are made once."""

    def __init__(self, vertices: np.ndarray, reference: int = 0):
        q = np.asarray(vertices, dtype=np.float64)
        self.n_frames, self.n = q.shape[0], q.shape[1]
        self.p = q[reference]
        self.qm = np.transpose(q, (1, 0, 2)).reshape(self.n, self.n_frames * 3)  # [v, (f, a)]
        self.pp = (self.p * self.p).sum(axis=1)
        self.qq = (self.qm * self.qm).sum(axis=1)

    def __call__(self, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
        """``D (n, K)`` under ``rotations (F, K, 3, 3)`` and ``translations (F, K, 3)``."""
        r = np.asarray(rotations, dtype=np.float64)
        t = np.asarray(translations, dtype=np.float64)
        n_frames, n, k = self.n_frames, self.n, r.shape[1]
        rm = np.transpose(r, (0, 2, 1, 3)).reshape(n_frames * 3, k * 3)  # [(f, a), (c, b)]
        tm = np.transpose(t, (0, 2, 1)).reshape(n_frames * 3, k)         # [(f, a), c]
        q_rp = np.einsum("vcb,vb->vc", (self.qm @ rm).reshape(n, k, 3), self.p)  # sum_f q . R p
        q_t = self.qm @ tm                                                     # sum_f q . t
        rt = np.einsum("fcab,fca->cb", r, t)                                   # sum_f R^T t
        cost = (n_frames * self.pp[:, None] + (t * t).sum(axis=(0, 2))[None, :]
                + self.qq[:, None] + 2.0 * self.p @ rt.T - 2.0 * q_rp - 2.0 * q_t)
        return np.maximum(cost, 0.0)


def cluster_cost(v: np.ndarray, mask: np.ndarray, reference: int) -> float:
    """Summed data cost of the vertices ``mask`` moved by one common best rigid motion."""
    sub = vertex_frames(v, mask)
    r, t = best_rigid_motions(sub[reference], sub, np.zeros(sub.shape[1], dtype=np.int64))
    return float(motion_costs(sub, r, t, reference).sum())


def labelling_cost(v: np.ndarray, lab: np.ndarray, reference: int, costs: Optional[VertexCosts] = None) -> float:
    """Summed data cost of every vertex in its own cluster (labels ``lab`` 0..K-1), each
    cluster moved by its best rigid motion; ``costs``: a :class:`VertexCosts` of ``v``
    and ``reference`` already made."""
    r, t = cluster_motions(v, lab, reference)
    costs = VertexCosts(v, reference) if costs is None else costs
    return float(costs(r, t)[np.arange(lab.size), lab].sum())
