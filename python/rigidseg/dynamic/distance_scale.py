"""The unit of the motion graph's edge distances (``Params.edge_unit``).

An edge's motion distance d_ij compares the one-ring motions of its two ends, so across a
joint of soft skin it is the motion's gradient times the edge's length: on a mesh twice
as dense, every edge of the joint weighs more, and the cut between two parts is less
clear. Dividing d_ij by the mesh's mean edge length, measured in a length fixed on the
surface, makes the weights a function of the motion's gradient, the same at any density.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ..params import Params
from .frame_state import ClusterState
from .sequence import sliver_islands

#: The length, in square roots of the surface area, at which the distances keep the
#: values they have without the scale: the mean edge of a closed surface of about 7,000
#: vertices, where ``eps`` and the eigengap threshold were set.
REFERENCE_EDGE = 1.0 / 74.0


def distance_scale(vertices: np.ndarray, edges: np.ndarray, mass: np.ndarray, params: Params,
                   islands: Optional[np.ndarray] = None) -> float:
    """The factor of every edge distance in the motion graph's weights: 1 for
    ``params.edge_unit = "edge"`` (the paper), else ``REFERENCE_EDGE`` over the mean edge
    length in square roots of the surface area (``mass``: the vertices' shares of it).
    Sliver islands do not count: a mesher's stray triangles are no part of the surface's
    density. ``islands``: their vertices when the caller has them, else found here
    (:func:`rigidseg.dynamic.sequence.sliver_islands`)."""
    if params.edge_unit == "edge":
        return 1.0
    v = np.asarray(vertices, dtype=np.float64)
    area = float(np.sum(mass))
    if islands is None:
        labels = ClusterState.from_components(edges, len(v)).labels
        islands = sliver_islands(labels, edges, mass, params.min_cluster_size * area)
    kept = edges[~islands[edges[:, 0]] & ~islands[edges[:, 1]]]
    if len(kept) == 0:
        kept = edges
    mean_edge = float(np.linalg.norm(v[kept[:, 0]] - v[kept[:, 1]], axis=1).mean())
    if not (mean_edge > 0 and area > 0):
        return 1.0
    return REFERENCE_EDGE * np.sqrt(area) / mean_edge
