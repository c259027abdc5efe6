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
"""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix

from .. import _core
from ..canonical import vertex_masses
from .motions import best_rigid_motions

__all__ = ["METHODS", "cluster_motions", "motion_costs", "refine_labels", "refine_with_params",
           "enforce_connected", "mesh_edges", "compact_labels", "vertex_adjacency", "dilate", "cluster_cost", "split_two"]

METHODS = ("none", "naive", "graphcut")

#: refine_labels' boundary price, as a length in square roots of the surface area: 0.5%
SMOOTHNESS = 0.005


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
    q = np.asarray(vertices, dtype=np.float64)
    r = np.asarray(rotations, dtype=np.float64)
    t = np.asarray(translations, dtype=np.float64)
    n_frames, n = q.shape[0], q.shape[1]
    k = r.shape[1]
    p = q[reference]
    qm = np.transpose(q, (1, 0, 2)).reshape(n, n_frames * 3)          # [v, (f, a)]
    rm = np.transpose(r, (0, 2, 1, 3)).reshape(n_frames * 3, k * 3)  # [(f, a), (c, b)]
    tm = np.transpose(t, (0, 2, 1)).reshape(n_frames * 3, k)         # [(f, a), c]
    q_rp = np.einsum("vcb,vb->vc", (qm @ rm).reshape(n, k, 3), p)    # sum_f q . R p
    q_t = qm @ tm                                                    # sum_f q . t
    rt = np.einsum("fcab,fca->cb", r, t)                             # sum_f R^T t
    cost = (n_frames * (p * p).sum(axis=1)[:, None] + (t * t).sum(axis=(0, 2))[None, :]
            + (qm * qm).sum(axis=1)[:, None] + 2.0 * p @ rt.T - 2.0 * q_rp - 2.0 * q_t)
    return np.maximum(cost, 0.0)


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


def cluster_cost(v: np.ndarray, mask: np.ndarray, reference: int) -> float:
    """Summed data cost of the vertices ``mask`` moved by one common best rigid motion."""
    sub = v[:, mask]
    r, t = best_rigid_motions(sub[reference], sub, np.zeros(sub.shape[1], dtype=np.int64))
    return float(motion_costs(sub, r, t, reference).sum())


def split_two(v: np.ndarray, members: np.ndarray, edges: np.ndarray, reference: int,
               rounds: int = 6) -> Optional[np.ndarray]:
    """Split cluster ``members`` (vertex indices) in two by 2-motion k-means.

    Seeds: the sign of the first principal component of the vertices' residual
    trajectories under the cluster's own motion. Returns a boolean mask over ``members``
    (the second part, connected) or None when no useful split exists.
    """
    sub = v[:, members]
    m = members.size
    if m < 8:
        return None
    zero = np.zeros(m, dtype=np.int64)
    r, t = best_rigid_motions(sub[reference], sub, zero)
    pred = sub[reference] @ np.swapaxes(r[:, 0], -1, -2) + t[:, 0, None, :]
    res = np.transpose(sub - pred, (1, 0, 2)).reshape(m, -1)
    res = res - res.mean(axis=0)
    _, vecs = np.linalg.eigh(res.T @ res)       # first principal direction
    part = (res @ vecs[:, -1] > 0).astype(np.int64)
    local = np.full(v.shape[1], -1, dtype=np.int64)
    local[members] = np.arange(m)
    inner = edges[(local[edges[:, 0]] >= 0) & (local[edges[:, 1]] >= 0)]
    inner = local[inner]
    for _ in range(rounds):
        if part.min() == part.max():
            return None
        rr, tt = best_rigid_motions(sub[reference], sub, part)
        cost = motion_costs(sub, rr, tt, reference)
        new = np.argmin(cost, axis=1)
        if new.min() == new.max():
            return None
        new = enforce_connected(new, inner, cost)
        if np.array_equal(new, part):
            break
        part = new
    if part.min() == part.max():
        return None
    # the principal direction's sign is arbitrary (rounding can flip it): the second
    # part is always the one without the first member
    return part.astype(bool) if part[0] == 0 else part == 0


def _swap_candidates(v, lab, k, edges, reference, max_splits=4):
    """Best merge (adjacent pair, least added cost) and best split (most saved cost)."""
    r, t = cluster_motions(v, lab, reference)
    cost = motion_costs(v, r, t, reference)
    own = np.bincount(lab, weights=cost[np.arange(lab.size), lab], minlength=k)
    a, b = lab[edges[:, 0]], lab[edges[:, 1]]
    cross = a != b
    pairs = np.unique(np.sort(np.stack([a[cross], b[cross]], axis=1), axis=1), axis=0)
    merges = []
    for pa, pb in pairs:
        merged = cluster_cost(v, (lab == pa) | (lab == pb), reference)
        merges.append((merged - own[pa] - own[pb], int(pa), int(pb)))
    merges.sort()
    splits = []
    for c in np.argsort(-own)[:max_splits]:
        members = np.nonzero(lab == c)[0]
        part = split_two(v, members, edges, reference)
        if part is None:
            continue
        sub = np.zeros(lab.size, dtype=bool)
        sub[members[part]] = True
        rest = np.zeros(lab.size, dtype=bool)
        rest[members[~part]] = True
        gain = own[c] - cluster_cost(v, sub, reference) - cluster_cost(v, rest, reference)
        splits.append((gain, int(c), members[part]))
    splits.sort(key=lambda x: -x[0])
    return merges, splits, float(own.sum())


def _merge_rigid(v, lab, edges, reference, tol_sq):
    """Merge adjacent clusters while their union still moves rigidly.

    Repeatedly merges the adjacent pair whose union has the smallest mean squared
    residual per vertex and frame, as long as it is at most ``tol_sq``. Returns labels
    0..K'-1.
    """
    n_frames = v.shape[0]
    while True:
        k = int(lab.max()) + 1
        if k < 2:
            return lab
        a, b = lab[edges[:, 0]], lab[edges[:, 1]]
        cross = a != b
        pairs = np.unique(np.sort(np.stack([a[cross], b[cross]], axis=1), axis=1), axis=0)
        if len(pairs) == 0:
            return lab
        size = np.bincount(lab, minlength=k)
        best, best_pair = np.inf, None
        for pa, pb in pairs:
            mask = (lab == pa) | (lab == pb)
            msq = cluster_cost(v, mask, reference) / (n_frames * (size[pa] + size[pb]))
            if msq < best:
                best, best_pair = msq, (pa, pb)
        if best > tol_sq:
            return lab
        pa, pb = best_pair
        lab = np.where(lab == pb, pa, lab)
        lab = compact_labels(lab)[0]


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

def _total_cost(v, lab, reference) -> float:
    r, t = cluster_motions(v, lab, reference)
    return float(motion_costs(v, r, t, reference)[np.arange(lab.size), lab].sum())


def _refine_boundaries(v, lab, k, edges, adj, lam, method, iterations, band, reference, valid, min_moves=0,
                       weighting=None):
    """Rounds of motion fitting and reassignment; ``weighting``: (vertex masses, edge
    weights) of the graph cut's data and smoothness terms (None: 1 each)."""
    n = lab.shape[0]
    mass, edge_weights = weighting if weighting is not None else (None, None)
    for _ in range(iterations):
        r, t = cluster_motions(v, lab, reference)
        cost = motion_costs(v, r, t, reference)
        if mass is not None:
            cost = cost * mass[:, None]
        cost[~valid] = 0.0
        old = lab.copy()
        if method == "naive" or lam == 0:
            onehot = coo_matrix((np.ones(n), (np.arange(n), lab)), shape=cost.shape).tocsr()
            near = (adj @ onehot).toarray() > 0
            near[np.arange(n), lab] = True
            lab = np.argmin(np.where(near, cost, np.inf), axis=1)
            lab = enforce_connected(lab, edges, cost)
        else:
            lab = expansion_round(lab, cost, edges, lam, band, valid, edge_weights)
        if int((lab != old).sum()) <= min_moves:
            break
    return lab


def refine_labels(vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray, *,
                  method: str = "graphcut", smoothness: float = SMOOTHNESS, iterations: int = 30,
                  band: int = 2, swaps: int = 0, merge_tolerance: float = 0.0,
                  reference: int = 0, edges: Optional[np.ndarray] = None,
                  converged: float = 0.0) -> np.ndarray:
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
        none moves). On noisy motion (unconstrained sequences) the last rounds move a
        few boundary vertices back and forth.
    band : int
        Rings around a cluster that one expansion may take (``"graphcut"``).
    swaps : int
        At most this many split-merge moves at a fixed cluster count: merge the adjacent
        pair whose union costs least, split the cluster that saves most (2-motion
        k-means), refine the boundaries again, and keep the move only when the total
        data cost decreases. 0 disables them.
    merge_tolerance : float
        After refining, adjacent clusters whose union moves rigidly (root mean squared
        residual per vertex and frame at most this many edge lengths -- the root mean
        square edge length of the reference frame) are merged, and the boundaries
        refined again. 0 disables merging.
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
    >>> import numpy as np
    >>> from rigidseg.dynamic.boundary import refine_labels
    >>> from rigidseg.datasets.synthetic import two_boxes              # doctest: +SKIP
    >>> V, F, parts = two_boxes()                              # doctest: +SKIP
    >>> noisy = parts.copy(); noisy[:5] = 1 - noisy[:5]        # doctest: +SKIP
    >>> refined = refine_labels(V, F, noisy)                   # doctest: +SKIP
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    labels = np.asarray(labels)
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 3 or v.shape[2] != 3 or labels.shape != (v.shape[1],):
        raise ValueError(f"vertices (F, n, 3) and labels (n,) expected, shapes are {v.shape} "
                         f"and {labels.shape}")
    if method == "none" or iterations <= 0:
        return labels.astype(np.int64)
    if smoothness < 0 or band < 1 or swaps < 0:
        raise ValueError(f"smoothness and swaps must be >= 0 and band >= 1, got {smoothness}, "
                         f"{swaps}, {band}")
    valid = labels >= 0
    lab, values = compact_labels(np.where(valid, labels, labels[valid].min() if valid.any() else 0))
    k = values.size
    if k < 2:
        return labels.astype(np.int64)
    if edges is None:
        edges = mesh_edges(faces)
    edges = edges[valid[edges[:, 0]] & valid[edges[:, 1]]]
    n = lab.shape[0]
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
    weighting = (mass, lengths / scale)
    min_moves = int(converged * int(valid.sum()))
    args = (k, edges, adj, lam, method, iterations, band, reference, valid, min_moves, weighting)
    lab = _refine_boundaries(v, lab, *args)
    if merge_tolerance > 0:
        merged = _merge_rigid(v, lab, edges, reference, merge_tolerance ** 2 * edge_len_sq)
        if merged.max() + 1 < k:
            old_lab = lab
            k = int(merged.max()) + 1
            # keep the original label value of the largest old cluster inside each merged one
            keep = np.zeros(k, dtype=np.int64)
            for c in range(k):
                keep[c] = np.bincount(old_lab[merged == c]).argmax()
            values = values[keep]
            lab = merged
            args = (k, edges, adj, lam, method, iterations, band, reference, valid, min_moves, weighting)
            lab = _refine_boundaries(v, lab, *args)
    trial_args = (k, edges, adj, lam, method, min(iterations, 10), band, reference, valid, min_moves, weighting)
    for _ in range(swaps):
        if k < 3:
            break
        merges, splits, total = _swap_candidates(v, lab, k, edges, reference)
        accepted = False
        for gain, c, part in splits[:3]:
            for loss, pa, pb in merges[:4]:
                if c in (pa, pb) or gain - loss <= 0:
                    continue
                trial = lab.copy()
                trial[lab == pb] = pa
                trial[part] = pb
                trial = _refine_boundaries(v, trial, *trial_args)
                if np.bincount(trial, minlength=k).min() > 0 and \
                        _total_cost(v, trial, reference) < total * (1 - 1e-4):
                    lab, accepted = trial, True
                    break
            if accepted:
                break
        if not accepted:
            break
    out = values[lab].astype(np.int64)
    out[~valid] = labels[~valid]
    return out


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
