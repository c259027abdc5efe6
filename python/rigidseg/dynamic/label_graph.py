"""The mesh graph that boundary refinement relabels: edges, adjacency, connectivity.

The edges and adjacency of a triangle mesh, labels renumbered 0..K-1, rings of
neighbours around a vertex set, every cluster made connected again, and one round of
graph-cut (alpha-expansion) reassignment (``_core.enforce_connected``,
``_core.expansion_round``). Shared by :mod:`rigidseg.dynamic.boundary` and the surface
refinement of unconstrained sequences.
"""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix

from .. import _core

__all__ = ["mesh_edges", "compact_labels", "vertex_adjacency", "enforce_connected", "dilate", "expansion_round"]


def mesh_edges(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges ``(E, 2)`` (``i < j``) of a triangle mesh ``(m, 3)``."""
    faces = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e.sort(axis=1)
    e = e[e[:, 0] != e[:, 1]]
    return np.unique(e, axis=0)


def compact_labels(labels: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Labels renumbered 0..K-1 ``(n,)`` int64, and the original value of each."""
    values, inv = np.unique(labels, return_inverse=True)
    return inv.ravel().astype(np.int64), values


def vertex_adjacency(edges: np.ndarray, n: int) -> csr_matrix:
    """Symmetric ``(n, n)`` 0/1 adjacency of the mesh edges ``(E, 2)``."""
    data = np.ones(2 * len(edges))
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    return coo_matrix((data, (rows, cols)), shape=(n, n)).tocsr()


def enforce_connected(labels: np.ndarray, edges: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """Make every cluster connected without adding clusters (``_core.enforce_connected``).

    Each cluster keeps its largest connected piece (ties: the piece holding the lowest
    vertex); every other piece joins the adjacent cluster whose data cost summed over the
    piece is lowest (ties: the lowest id), repeated until stable.

    Parameters
    ----------
    labels : ``(n,)`` int 0..K-1.
    edges : ``(E, 2)`` mesh edges.
    cost : ``(n, K)`` data cost.

    Returns
    -------
    numpy.ndarray
        ``(n,)`` int64 labels.
    """
    return np.asarray(_core.enforce_connected(np.ascontiguousarray(labels, dtype=np.int64),
                                              np.ascontiguousarray(edges, dtype=np.int64),
                                              np.ascontiguousarray(cost, dtype=np.float64)))


def dilate(mask: np.ndarray, adj: csr_matrix, rings: int) -> np.ndarray:
    """``mask`` grown by ``rings`` rings of neighbours in ``adj``."""
    out = mask.copy()
    for _ in range(rings):
        out = out | (adj @ out.astype(np.float64) > 0)
    return out


def expansion_round(lab: np.ndarray, cost: np.ndarray, edges: np.ndarray, lam: float, band: int,
                    valid: np.ndarray, edge_weights: Optional[np.ndarray] = None) -> np.ndarray:
    """One round of graph-cut reassignment (``_core.expansion_round``): an alpha
    expansion of every cluster into the ``valid`` vertices within ``band`` rings of it
    (data ``cost`` ``(n, K)``, Potts weight ``lam`` per cut edge, each expansion one
    minimum cut), then every cluster made connected again. Returns the new labels;
    ``lab`` is not modified."""
    return np.asarray(_core.expansion_round(np.ascontiguousarray(lab, dtype=np.int64),
                                            np.ascontiguousarray(cost, dtype=np.float64),
                                            np.ascontiguousarray(edges, dtype=np.int64), float(lam), int(band),
                                            np.ascontiguousarray(valid, dtype=bool),
                                            np.zeros(0) if edge_weights is None else
                                            np.ascontiguousarray(edge_weights, dtype=np.float64)))
