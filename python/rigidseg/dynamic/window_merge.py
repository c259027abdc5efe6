"""Time-varying labels from the global clusters: the per-window merge.

``time_varying_method = "global-merge"``: a frame's optimal time-varying segmentation is
made of joint sets over its window (parts whose relative motion stays constant there),
and the global segmentation is the finest of them. So each frame gets the unions of
the global clusters that do not move against each other over its window
(:func:`merge_static`), decided from the additive moments of the clusters' rigid fits
(the merges run in C++, ``_core.merge_static``; this module holds the tests' constants
and their documentation).
"""

from __future__ import annotations

from typing import List, Optional, Tuple

import numpy as np

from .clustering import cluster_adjacency, dense_labels

__all__ = ["merge_static"]


#: merge_static: the union's extra residual in any one frame of the window may exceed the
#: tolerance by this factor (rms): a merge must hold in every frame, not only on average.
WORST_FRAME_FACTOR = 1.5

#: merge_static, bridges: one rigid motion may explain two clusters that move together and
#: the smaller band between them at most this factor worse than their own three motions;
#: a rigid part moving between two still ones gives orders of magnitude more.
BRIDGE_RATIO = 10.0

#: merge_static, soft test (``soft_ratio`` > 0): a pair whose union adds at most this
#: length (square roots of the surface area, rms per vertex and frame of the window) may
#: merge up to ``soft_ratio``: on soft skin a part deforms as much as it moves.
SOFT_EXTRA = 7e-3

#: ... if both clusters deform by at least this much on their own (their own rigid fits'
#: residual, same unit) ...
SOFT_LEVEL = 2.1e-3

#: ... or the two together do (their summed own residual), then within the tighter gate
#: ``SOFT_COMBINED_GATE``: a rigid part moving against a soft one qualifies this way only.
SOFT_COMBINED = 2.8e-3

#: The gate of the pairs that qualify by ``SOFT_COMBINED`` only (see ``gate`` of merge_static).
SOFT_COMBINED_GATE = 5.0


def merge_static(reference: np.ndarray, targets: np.ndarray, labels: np.ndarray, edges: np.ndarray,
                 ratio: float, tolerance: float, mean_edge: float, *,
                 bridges: bool = True, soft_ratio: float = 0.0, gate: float = 0.0,
                 adjacency: Optional[np.ndarray] = None) -> Tuple[np.ndarray, List[Tuple[int, int]]]:
    """Merge adjacent clusters that do not move against each other over one window.

    The time-varying segmentation of ``method = "global-merge"``: the global clusters are
    the finest parts over the sequence, and a frame's optimal parts are the joint sets of
    its window, i.e. unions of parts whose relative motion stays constant there. Two
    adjacent clusters merge when one rigid motion explains their union almost as well as
    their own two motions: the union's cost (squared residual summed over the window's
    frames and vertices) is at most ``ratio`` times the sum of their costs, or exceeds
    it by at most ``tolerance`` length units rms per vertex and frame over the window
    and by at most ``WORST_FRAME_FACTOR`` times that in each of its frames (which also
    merges exactly rigid parts, whose costs are zero). The per-frame bound catches parts
    that start moving against each other in the window's last frame, which the window's
    average hides. The pair adding the least cost per
    vertex merges first, then costs are re-fitted, until no pair qualifies.

    ``bridges``: on smooth skin, the global segmentation has clusters of their own for
    bands between parts (the blend of two bones' motions fits them best over the whole
    sequence). In a window where a neighbouring part moves, such a band deforms, so
    neither side merges with it, and two parts that move together stay apart. When no
    adjacent pair qualifies, two clusters that do not touch but pass the same test
    merge together with a cluster between them that is smaller than both, if one motion
    explains the three at most ``BRIDGE_RATIO`` times worse than their own motions.

    ``soft_ratio`` (0: off): on soft skin a part deforms as much as it moves against a
    neighbour, and parts that move together pass the ratio test only at 1.3-3. A pair
    whose two clusters both deform (own residual at least ``SOFT_LEVEL`` square roots of
    the area, rms), or whose summed own residual reaches ``SOFT_COMBINED``, merges up to
    ``soft_ratio`` if the union adds at most ``SOFT_EXTRA`` (rms per vertex over the
    window's frames). The three constants are in square roots of the surface area: the
    pipeline works in the canonical frame (unit area) and passes ``mean_edge = 1``.

    ``gate`` (0: off): a merge that the tolerance does not cover must also explain each
    side within ``gate`` times its own cost (the union's motion applied to each side's
    vertices, both costs raised by the tolerance once over the window per vertex; the
    ``SOFT_COMBINED`` pairs within ``SOFT_COMBINED_GATE``). A large deforming cluster
    passes the ratio test with any small neighbour, its own cost hiding the neighbour's:
    the gate keeps a small part that moves against it apart (the neighbour's own motion
    explains it tens of times better). Pairs that fail the gate are passed over and the
    next pair is tried.

    Parameters
    ----------
    reference : numpy.ndarray ``(n, 3)`` the window's first frame.
    targets : numpy.ndarray ``(m * n, 3)`` its other frames, frame-major.
    labels : numpy.ndarray ``(n,)`` cluster ids (-1: no face).
    edges : numpy.ndarray ``(E, 2)``.
    ratio : float (>= 1)
    tolerance : float (in units of ``mean_edge``)
    mean_edge : float (the length unit; 1 in the canonical frame, where the soft test's
        constants apply)
    bridges : bool
    soft_ratio : float (0: off; otherwise >= 1, and only above ``ratio`` does it add merges)
    gate : float (0 or > 1)
    adjacency : numpy.ndarray ``(P, 2)``, optional
        The pairs of clusters of ``labels`` that share an edge, as dense indices into
        their ascending ids (``cluster_adjacency``'s pairs), when the caller has them:
        the windows of one sequence start from the same labels.

    Returns
    -------
    labels : numpy.ndarray ``(n,)``; a merge keeps the largest cluster's id.
    merges : list of (kept, gone) id pairs, in order.
    """
    from .. import _core

    ids, dense = dense_labels(np.asarray(labels, dtype=np.int64))
    if adjacency is None:
        adjacency = cluster_adjacency(dense, edges, None, len(ids))[0]
    n = reference.shape[0]
    frames = max(1, targets.shape[0] // max(1, n))
    root, merged = _core.merge_static(reference, np.ascontiguousarray(targets[:frames * n]), dense, len(ids),
                                      adjacency, **_tests(ratio, tolerance, mean_edge, bridges, soft_ratio, gate))
    out = np.full(dense.shape, -1, dtype=np.int64)
    out[dense >= 0] = ids[np.asarray(root)[dense[dense >= 0]]]
    return out, [(int(ids[keep]), int(ids[gone])) for keep, gone in np.asarray(merged)]


def _tests(ratio: float, tolerance: float, mean_edge: float, bridges: bool, soft_ratio: float,
           gate: float) -> dict:
    """merge_static's tests and this module's constants, as ``_core.merge_static`` takes them."""
    return dict(ratio=ratio, floor=(tolerance * mean_edge) ** 2, worst_frame_sq=WORST_FRAME_FACTOR ** 2,
                bridges=bridges, bridge_ratio=BRIDGE_RATIO, soft_ratio=soft_ratio, mean_edge=mean_edge,
                soft_level=SOFT_LEVEL, soft_combined=SOFT_COMBINED, soft_extra_sq=(SOFT_EXTRA * mean_edge) ** 2,
                soft_combined_gate=SOFT_COMBINED_GATE, gate=gate)
