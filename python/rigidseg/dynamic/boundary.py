"""Boundary refinement: better vertex assignment around articulations.

The paper names its main limitation (vertices near articulations are wrongly assigned)
and its future work (improve their assignment). Given a segmentation, every cluster's
best rigid motion from the reference frame is fitted (Kabsch), and each vertex's *data
cost* for cluster ``c`` is how badly that motion explains its trajectory,
``D[v, c] = sum_f || R_fc x_v(0) + t_fc - x_v(f) ||^2`` (the quantity ERMS sums).

Two refinements are provided:

* ``method="naive"``: every vertex moves to its own or an adjacent cluster with the lowest
  data cost; clusters are re-split into connected pieces; repeat.
* ``method="graphcut"`` (default): the labels minimise the data cost, each vertex's
  weighted by its share of the surface area, plus a Potts term of ``F tau^3`` per unit
  length of boundary (each cut edge weighs its length; ``tau = smoothness * sqrt(area)``,
  ``F`` the frames), an energy of the surface rather than of its triangulation, with
  alpha-expansion moves (Boykov, Veksler, Zabih 2001), each solved exactly as a minimum
  cut (Dinic's max-flow; the rounds run in C++, ``_core.expansion_round``), restricted to a band of ``band``
  rings around the expanding cluster so that the boundaries move locally; motions are
  re-fitted between rounds. The smoothness term keeps boundaries short instead of
  ragged, and stops single vertices from flipping to a cluster that fits them by chance.

Both keep every cluster connected: a piece cut off from its cluster's largest piece joins
the adjacent cluster that explains it best. The cluster count never grows.

Boundary moves alone stop in a local optimum when a cluster straddles an articulation
while two others share one rigid part. ``swaps`` adds split-merge moves at a fixed
cluster count (merge the adjacent pair whose union costs least, split the cluster that
gains most by a 2-motion k-means, refine again, keep the move only if the total cost
drops); ``merge_tolerance`` merges adjacent clusters whose union still moves rigidly.

The data cost is :mod:`rigidseg.dynamic.data_cost`'s, the graph operations (edges,
connectivity, expansion rounds) :mod:`rigidseg.dynamic.label_graph`'s, and the split and
merge moves :mod:`rigidseg.dynamic.split_merge`'s; their names are importable from here too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix

from ..canonical import vertex_masses
from .data_cost import VertexCosts, cluster_cost, cluster_motions, labelling_cost, motion_costs
from .label_graph import compact_labels, dilate, enforce_connected, expansion_round, mesh_edges, vertex_adjacency
from .split_merge import merge_rigid, split_two, swap_candidates

__all__ = ["METHODS", "cluster_motions", "motion_costs", "refine_labels", "refine_with_params",
           "enforce_connected", "mesh_edges", "compact_labels", "vertex_adjacency", "dilate", "cluster_cost", "split_two"]

METHODS = ("none", "naive", "graphcut")

#: refine_labels' boundary price, as a length in square roots of the surface area: 0.5%
SMOOTHNESS = 0.005


@dataclass
class _BoundaryRounds:
    """What every round of motion fitting and reassignment of one refine_labels call
    shares; ``weighting``: (vertex masses, edge weights) of the graph cut's data and
    smoothness terms (None: 1 each)."""

    v: np.ndarray
    edges: np.ndarray
    adj: csr_matrix
    lam: float
    method: str
    band: int
    reference: int
    valid: np.ndarray
    min_moves: int = 0
    weighting: Optional[Tuple[np.ndarray, np.ndarray]] = None
    _costs: Optional[VertexCosts] = None

    @property
    def costs(self) -> VertexCosts:
        """The data costs of the frames ``v`` (made once: every round has the same frames)."""
        if self._costs is None:
            self._costs = VertexCosts(self.v, self.reference)
        return self._costs

    def refine(self, lab: np.ndarray, iterations: int) -> np.ndarray:
        """At most ``iterations`` rounds from the labels ``lab`` (0..K-1); the new labels."""
        v, edges, reference, valid = self.v, self.edges, self.reference, self.valid
        n = lab.shape[0]
        mass, edge_weights = self.weighting if self.weighting is not None else (None, None)
        costs = self.costs
        for _ in range(iterations):
            r, t = cluster_motions(v, lab, reference)
            cost = costs(r, t)
            if mass is not None:
                cost = cost * mass[:, None]
            cost[~valid] = 0.0
            old = lab.copy()
            if self.method == "naive" or self.lam == 0:
                onehot = coo_matrix((np.ones(n), (np.arange(n), lab)), shape=cost.shape).tocsr()
                near = (self.adj @ onehot).toarray() > 0
                near[np.arange(n), lab] = True
                lab = np.argmin(np.where(near, cost, np.inf), axis=1)
                lab = enforce_connected(lab, edges, cost)
            else:
                lab = expansion_round(lab, cost, edges, self.lam, self.band, valid, edge_weights)
            if int((lab != old).sum()) <= self.min_moves:
                break
        return lab


def _boundary_rounds(v: np.ndarray, faces: np.ndarray, valid: np.ndarray, edges: Optional[np.ndarray], *,
                     method: str, smoothness: float, band: int, reference: int,
                     converged: float) -> Tuple[_BoundaryRounds, float]:
    """refine_labels' rounds (the edges between ``valid`` vertices, the boundary price per
    edge of mean length, the vertices' area shares and the edges' relative lengths), and
    the reference frame's mean squared edge length."""
    if edges is None:
        edges = mesh_edges(faces)
    edges = edges[valid[edges[:, 0]] & valid[edges[:, 1]]]
    n = valid.shape[0]
    adj = vertex_adjacency(edges, n)
    ref = v[reference]
    edge_len_sq = float(np.mean(((ref[edges[:, 0]] - ref[edges[:, 1]]) ** 2).sum(axis=1)))
    mass = vertex_masses(ref, faces)
    area = float(mass.sum())
    if not area > 0:
        mass, area = np.full(n, edge_len_sq), edge_len_sq * n  # a point cloud: equal shares
    lengths = np.linalg.norm(ref[edges[:, 0]] - ref[edges[:, 1]], axis=1)
    scale = float(lengths.mean()) or 1.0
    lam = v.shape[0] * (smoothness * np.sqrt(area)) ** 3 * scale  # per edge of mean length
    min_moves = int(converged * int(valid.sum()))
    return _BoundaryRounds(v, edges, adj, lam, method, band, reference, valid, min_moves,
                           (mass, lengths / scale)), edge_len_sq


def _checked_inputs(vertices, labels, method: str) -> Tuple[np.ndarray, np.ndarray]:
    """refine_labels' ``labels`` and ``(F, n, 3)`` float64 ``vertices``, checked."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    labels = np.asarray(labels)
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 3 or v.shape[2] != 3 or labels.shape != (v.shape[1],):
        raise ValueError(f"vertices (F, n, 3) and labels (n,) expected, shapes are {v.shape} "
                         f"and {labels.shape}")
    return labels, v


def refine_labels(vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray, *,
                  method: str = "graphcut", smoothness: float = SMOOTHNESS, iterations: int = 30,
                  band: int = 2, swaps: int = 0, merge_tolerance: float = 0.0,
                  reference: int = 0, edges: Optional[np.ndarray] = None,
                  converged: float = 0.0, min_share: float = 0.0) -> np.ndarray:
    """Reassign vertices near cluster boundaries to the cluster whose motion fits them.

    Parameters
    ----------
    vertices : numpy.ndarray
        ``(F, n, 3)`` the frames the segmentation covers (the whole sequence for a
        global segmentation, the window for a time-varying one).
    faces : numpy.ndarray
        ``(m, 3)`` triangles (shared by every frame).
    labels : array_like of int
        ``(n,)`` the segmentation; any values, returned with the same values.
        Vertices labelled ``-1`` (on no face) are left alone.
    method : {"graphcut", "naive", "none"}
        See the module docstring; ``"none"`` returns the labels unchanged (the paper).
    smoothness : float
        The boundary's price (``"graphcut"`` only), as a length ``tau``, a fraction of the
        square root of the reference frame's surface area: the energy is the data cost
        weighted by each vertex's share of the area plus ``F tau^3`` per unit length of
        boundary, so a region of size ``d`` changes cluster when that improves its rms
        residual by about ``sqrt(tau^3 / d)``, whatever the triangulation.
    iterations : int
        Rounds of motion fitting + reassignment (stops early when nothing changes).
    converged : float
        Also stop when a round moves at most this fraction of the vertices (0: only when
        none moves): on noisy motion the last rounds move a few vertices to and fro.
    band : int
        Rings around a cluster that one expansion may take (``"graphcut"``).
    swaps : int
        At most this many split-merge moves at a fixed cluster count: merge the adjacent
        pair whose union costs least, split the cluster that saves most (2-motion
        k-means), refine the boundaries again, and keep the move only when the total
        data cost decreases and as many clusters keep ``min_share``. 0 disables them.
    min_share : float
        Minimum cluster size, a share of the area: a move leaving fewer clusters of it
        traded a part for a sliver (that the caller absorbs).
    merge_tolerance : float
        After refining, adjacent clusters whose union moves rigidly (rms residual per
        vertex and frame at most this many edge lengths -- the rms edge length of the
        reference frame) are merged, and the boundaries refined again. 0: no merging.
    reference : int
        Frame the motions start from.
    edges : numpy.ndarray, optional
        ``(E, 2)`` mesh edges, if already known.

    Returns
    -------
    numpy.ndarray
        ``(n,)`` refined labels (int64), every cluster connected, never more clusters.

    Examples
    --------
    >>> from rigidseg.dynamic.boundary import refine_labels
    >>> from rigidseg.datasets.synthetic import two_boxes              # doctest: +SKIP
    >>> V, F, parts = two_boxes()                              # doctest: +SKIP
    >>> noisy = parts.copy(); noisy[:5] = 1 - noisy[:5]        # doctest: +SKIP
    >>> refined = refine_labels(V, F, noisy)                   # doctest: +SKIP
    """
    labels, v = _checked_inputs(vertices, labels, method)
    if method == "none" or iterations <= 0:
        return labels.astype(np.int64)
    if smoothness < 0 or band < 1 or swaps < 0:
        raise ValueError(f"smoothness and swaps must be >= 0 and band >= 1, got {smoothness}, {swaps}, {band}")
    valid = labels >= 0
    lab, values = compact_labels(np.where(valid, labels, labels[valid].min() if valid.any() else 0))
    if values.size < 2:
        return labels.astype(np.int64)
    rounds, edge_len_sq = _boundary_rounds(v, faces, valid, edges, method=method, smoothness=smoothness,
                                           band=band, reference=reference, converged=converged)
    lab = rounds.refine(lab, iterations)
    if merge_tolerance > 0:
        lab, values = _merge_rigid_clusters(rounds, lab, values, merge_tolerance ** 2 * edge_len_sq, iterations)
    lab = _swap_moves(rounds, lab, values.size, swaps, min(iterations, 10), min_share)
    out = values[lab].astype(np.int64)
    out[~valid] = labels[~valid]
    return out


def _merge_rigid_clusters(rounds: _BoundaryRounds, lab: np.ndarray, values: np.ndarray, tol_sq: float,
                          iterations: int) -> Tuple[np.ndarray, np.ndarray]:
    """refine_labels' merging (``merge_tolerance``): adjacent clusters whose union moves
    rigidly merged (:func:`merge_rigid`), then the boundaries refined again. Returns the
    labels and each cluster's label value."""
    merged = merge_rigid(rounds.v, lab, rounds.edges, rounds.reference, tol_sq)
    if merged.max() + 1 < values.size:
        old_lab = lab
        k = int(merged.max()) + 1
        # keep the original label value of the largest old cluster inside each merged one
        keep = np.zeros(k, dtype=np.int64)
        for c in range(k):
            keep[c] = np.bincount(old_lab[merged == c]).argmax()
        values = values[keep]
        lab = rounds.refine(merged, iterations)
    return lab, values


def _swap_moves(rounds: _BoundaryRounds, lab: np.ndarray, k: int, swaps: int, iterations: int,
                min_share: float = 0.0) -> np.ndarray:
    """refine_labels' split-merge moves at ``k`` clusters: at most ``swaps``, each refined
    by ``iterations`` rounds and kept only when the total data cost drops."""
    for _ in range(swaps):
        if k < 3:
            break
        merges, splits, total = swap_candidates(rounds.v, lab, k, rounds.edges, rounds.reference,
                                                costs=rounds.costs)
        trial = _first_better_swap(rounds, lab, k, merges, splits, total, iterations, min_share)
        if trial is None:
            break
        lab = trial
    return lab


def _first_better_swap(rounds: _BoundaryRounds, lab: np.ndarray, k: int, merges, splits, total: float,
                       iterations: int, min_share: float = 0.0) -> Optional[np.ndarray]:
    """The first of the best 3 splits with the best 4 merges (of other clusters) whose
    refined labels keep ``k`` clusters, and as many of at least ``min_share`` of the area,
    at a lower total cost, or None."""
    mass = rounds.weighting[0] if rounds.weighting is not None else np.ones(lab.size)
    smallest = min_share * float(mass.sum())
    sized = int((np.bincount(lab, weights=mass, minlength=k) >= smallest).sum())
    for gain, c, part in splits[:3]:
        for loss, pa, pb in merges[:4]:
            if c in (pa, pb) or gain - loss <= 0:
                continue
            trial = lab.copy()
            trial[lab == pb] = pa
            trial[part] = pb
            trial = rounds.refine(trial, iterations)
            kept = int((np.bincount(trial, weights=mass, minlength=k) >= smallest).sum())
            if np.bincount(trial, minlength=k).min() > 0 and kept >= sized and \
                    labelling_cost(rounds.v, trial, rounds.reference, rounds.costs) < total * (1 - 1e-4):
                return trial
    return None


def refine_with_params(vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray, params, *,
                       time_varying: bool = False, reference: int = 0,
                       edges: Optional[np.ndarray] = None) -> np.ndarray:
    """The pipeline's hook: :func:`refine_labels` with the options of a ``Params``.

    Reads ``params.boundary`` (``"graphcut"``, ``"naive"``; anything else -- ``"none"``, or
    the pipeline's own per-window ``"motion"`` -- returns the labels unchanged) and
    ``boundary_smoothness`` (:data:`SMOOTHNESS`), ``boundary_iterations`` (30), ``boundary_band`` (2),
    ``boundary_swaps`` (10), ``boundary_merge_tolerance`` (0), with those defaults when a
    field is absent. In time-varying mode (``time_varying=True``: one frame's window,
    label ids that must persist) split-merge moves and merging are off and at most 5
    rounds are run.

    Parameters
    ----------
    vertices : numpy.ndarray ``(F, n, 3)`` the frames covered (sequence or window).
    faces : numpy.ndarray ``(m, 3)``.
    labels : numpy.ndarray ``(n,)``.
    params : rigidseg.Params
    time_varying : bool
    reference : int
        Frame of ``vertices`` the motions start from.
    edges : numpy.ndarray, optional

    Returns
    -------
    numpy.ndarray ``(n,)`` int64, the same label values.
    """
    method = getattr(params, "boundary", "graphcut")
    if method not in ("graphcut", "naive"):
        return np.asarray(labels).astype(np.int64)
    iterations = int(getattr(params, "boundary_iterations", 30))
    options = dict(method=method, smoothness=float(getattr(params, "boundary_smoothness", SMOOTHNESS)),
                   iterations=min(iterations, 5) if time_varying else iterations,
                   band=int(getattr(params, "boundary_band", 2)),
                   swaps=0 if time_varying else int(getattr(params, "boundary_swaps", 10)),
                   merge_tolerance=0.0 if time_varying else
                   float(getattr(params, "boundary_merge_tolerance", 0.0)))
    return refine_labels(vertices, faces, labels, reference=reference, edges=edges, **options)
