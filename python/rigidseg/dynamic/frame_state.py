"""What one frame's segmentation works on and what the frame loop carries along.

A :class:`FrameContext` holds one frame's window (positions, mesh edges and their motion
distances); a :class:`ClusterState` holds the cluster ids passed from frame to frame,
with the splits' confirmations and the events; :func:`dense_labels` turns ids into
indices 0..C-1. The policy that changes them is :mod:`rigidseg.dynamic.clustering`'s.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from .. import _core

__all__ = ["FrameContext", "ClusterState", "dense_labels"]


@dataclass
class FrameContext:
    """What one frame's segmentation step needs.

    Attributes
    ----------
    frame : int
    key : str
    reference : (V, 3) float64
        Positions in frame k.
    targets : (m * V, 3) float64
        Positions of the same vertices in frames k+1 .. k+m, frame-major.
    edges : (E, 2) int64
    distances : (E,) float64, or a callable of edge indices returning theirs
        Motion distance d_ij summed over the window. A callable is evaluated on use,
        for the edges a split needs (see :meth:`motion_graph`): frames whose clusters
        are all skipped as rigid never pay for the per-vertex fits, and the others pay
        only for the clusters they split.
    weights : (E,) float64 or None
        1 / (d_ij * distance_scale + eps); computed with the distances when None.
    length_unit : float
        Unit of translations in distances.
    mean_edge : float
        The unit of residual tolerances (a length of the canonical frame).
    min_mass : float
        Minimum cluster size, in the units of ``mass``.
    mass : (V,) float64 or None
        Every vertex's mass (its share of the surface area); None: 1 per vertex.
    distance_scale : float
        Factor of d_ij in the weights (:mod:`rigidseg.dynamic.distance_scale`).
    """

    frame: int
    key: str
    reference: np.ndarray
    targets: np.ndarray
    edges: np.ndarray
    distances: np.ndarray
    weights: np.ndarray
    length_unit: float
    mean_edge: float
    min_mass: float
    eps: float = 1e-3
    mass: Optional[np.ndarray] = None
    distance_scale: float = 1.0

    def masses(self, vertices: np.ndarray) -> np.ndarray:
        """The masses of ``vertices`` (indices)."""
        return np.ones(len(vertices)) if self.mass is None else self.mass[vertices]

    def motion_graph(self, inside: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
        """The edge distances and weights, ``(E,)`` each. Deferred distances are computed
        now for the edges in ``inside`` (a boolean mask over the edges; None: all), and
        only those entries are meant to be read: an edge's distance depends on the
        one-ring fits of its two endpoints alone."""
        if callable(self.distances):
            self.distances = _DeferredDistances(self.distances, len(self.edges))
        if isinstance(self.distances, _DeferredDistances):
            d = self.distances.get(np.ones(len(self.edges), bool) if inside is None else inside)
            return d, 1.0 / (d * self.distance_scale + self.eps)
        if self.weights is None:
            self.weights = 1.0 / (self.distances * self.distance_scale + self.eps)
        return self.distances, self.weights


class _DeferredDistances:
    """A window's edge distances, computed edge set by edge set as splits ask for them
    (``compute(edge_indices)`` gives theirs)."""

    def __init__(self, compute, num_edges: int):
        self.compute = compute
        self.values = np.zeros(num_edges)
        self.known = np.zeros(num_edges, dtype=bool)

    def get(self, inside: np.ndarray) -> np.ndarray:
        missing = np.flatnonzero(inside & ~self.known)
        if missing.size:
            self.values[missing] = self.compute(missing)
            self.known[missing] = True
        return self.values


@dataclass
class ClusterState:
    """Cluster ids carried along the sequence.

    ``labels`` holds a cluster id per vertex (-1: not on any face); ``next_id`` is the
    next unused id (ids are never reused); ``confirmed`` remembers, per cluster id, the
    residual at which a spectral split last left it whole, and ``confirmed_at`` the frame.
    """

    labels: np.ndarray
    next_id: int
    confirmed: Dict[int, float] = field(default_factory=dict)
    confirmed_at: Dict[int, int] = field(default_factory=dict)
    events: List[dict] = field(default_factory=list)

    @classmethod
    def from_components(cls, edges: np.ndarray, num_vertices: int) -> "ClusterState":
        """One cluster per connected component of the mesh (vertices on no edge: -1)."""
        on_edge = np.zeros(num_vertices, dtype=bool)
        on_edge[edges.ravel()] = True
        labels = _core.connected_pieces(np.where(on_edge, 0, -1).astype(np.int64), edges)
        return cls(labels=labels.astype(np.int64), next_id=int(labels.max()) + 1)


def dense_labels(labels: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Cluster ids present (ascending) and each vertex's index into them (-1 stays -1)."""
    valid = labels >= 0
    present = labels[valid]
    dense = np.full(labels.shape, -1, dtype=np.int64)
    top = int(present.max()) + 1 if present.size else 0
    if np.issubdtype(labels.dtype, np.integer) and top <= 4 * labels.size + 64:  # small ids: count, not sort
        counts = np.bincount(present, minlength=top)
        ids = np.flatnonzero(counts).astype(labels.dtype)
        dense[valid] = (np.cumsum(counts > 0) - 1)[present]
        return ids, dense
    ids, inv = np.unique(present, return_inverse=True)
    dense[valid] = inv
    return ids, dense
