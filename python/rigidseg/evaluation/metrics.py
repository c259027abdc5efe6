"""Segmentation quality measures (paper Section 6.2.2).

* **FAE** (frame assignment error): per frame, the fraction of vertices not assigned to
  the correct cluster. The correspondence is a one-to-one assignment of computed to
  optimal clusters maximizing the total overlap (Hungarian method); vertices outside
  matched pairs count as wrong, so a missing or spurious cluster costs its vertices.
* **VAE** (vertex assignment error): per vertex, the fraction of frames in which it is
  not assigned to the correct cluster (with each frame's correspondence).
* **ARI**: the adjusted Rand index (Hubert & Arabie).
* cluster-count difference: computed minus optimal.
* **ERMS**: ``1000 * sqrt(sum ||v - v_rec||^2 / (3 F n)) / diag``, ``diag`` the bounding-box
  diagonal of the first frame and ``v_rec`` each cluster moved by its best rigid motion
  (Kabsch) from the first frame; needs no ground truth, defined for global segmentations
  of dynamic meshes.

Labels are integer arrays, ``(n,)`` for one frame or ``(F, n)`` for a sequence; any
values may be used (they are relabelled internally).
"""

from __future__ import annotations

import dataclasses
from typing import Dict, Optional, Tuple

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix

from ..dynamic.motions import best_rigid_motions, motions_from_moments

__all__ = [
    "match_clusters",
    "frame_assignment_error",
    "correct_vertices",
    "frame_assignment_errors",
    "vertex_assignment_errors",
    "adjusted_rand_index",
    "cluster_count_difference",
    "best_rigid_motions",
    "motions_from_moments",
    "rigid_reconstruction_error",
    "Report",
    "evaluate",
]


def _check_pair(labels, truth) -> Tuple[np.ndarray, np.ndarray]:
    labels = np.asarray(labels)
    truth = np.asarray(truth)
    if labels.ndim != 1 or labels.shape != truth.shape:
        raise ValueError(f"labels and truth must both have shape (n,), shapes are "
                         f"{labels.shape} and {truth.shape}")
    if labels.size == 0:
        raise ValueError("labels are empty")
    if not (np.issubdtype(labels.dtype, np.integer) and np.issubdtype(truth.dtype, np.integer)):
        raise ValueError(f"labels must be integers, dtypes are {labels.dtype} and {truth.dtype}")
    return labels, truth


def _contingency(labels: np.ndarray, truth: np.ndarray):
    lu, li = np.unique(labels, return_inverse=True)
    tu, ti = np.unique(truth, return_inverse=True)
    c = coo_matrix((np.ones(labels.size, dtype=np.int64), (li.ravel(), ti.ravel())),
                   shape=(lu.size, tu.size)).toarray()
    return c, lu, tu, li.ravel(), ti.ravel()


def match_clusters(labels, truth) -> Dict[int, int]:
    """One-to-one correspondence of computed to optimal clusters maximizing overlap.

    Solved exactly with the Hungarian method
    (:func:`scipy.optimize.linear_sum_assignment` on the contingency table). When the
    counts differ, the extra clusters of the larger side stay unmatched. Pairs with no
    common vertex are dropped.

    Parameters
    ----------
    labels : array_like of int, shape (n,)
        Computed cluster of every vertex.
    truth : array_like of int, shape (n,)
        Optimal cluster of every vertex.

    Returns
    -------
    dict
        ``{computed_label: optimal_label}`` for every matched pair.

    Examples
    --------
    >>> from rigidseg.evaluation import match_clusters
    >>> match_clusters([5, 5, 7, 7, 7], [0, 0, 1, 1, 0])
    {5: 0, 7: 1}
    """
    labels, truth = _check_pair(labels, truth)
    c, lu, tu, _, _ = _contingency(labels, truth)
    rows, cols = linear_sum_assignment(c, maximize=True)
    return {int(lu[r]): int(tu[k]) for r, k in zip(rows, cols) if c[r, k] > 0}


def correct_vertices(labels, truth) -> np.ndarray:
    """Boolean mask ``(n,)`` of the vertices inside a matched pair of clusters.

    Parameters
    ----------
    labels, truth : array_like of int, shape (n,)

    Returns
    -------
    numpy.ndarray of bool
    """
    labels, truth = _check_pair(labels, truth)
    c, lu, tu, li, ti = _contingency(labels, truth)
    rows, cols = linear_sum_assignment(c, maximize=True)
    partner = np.full(lu.size, -1, dtype=np.int64)
    partner[rows] = cols
    return partner[li] == ti


def frame_assignment_error(labels, truth) -> float:
    """Frame assignment error of one frame (paper Section 6.2.2).

    The fraction of vertices not assigned to the correct cluster, the correspondence
    being the one-to-one assignment of computed to optimal clusters that maximizes the
    overlap (:func:`match_clusters`). Vertices of unmatched clusters count as wrong, so
    a missing or spurious cluster costs its vertices. Invariant to relabelling.

    Parameters
    ----------
    labels : array_like of int, shape (n,)
        Computed cluster of every vertex.
    truth : array_like of int, shape (n,)
        Optimal cluster of every vertex.

    Returns
    -------
    float
        In ``[0, 1]``.

    Examples
    --------
    >>> from rigidseg.evaluation import frame_assignment_error
    >>> frame_assignment_error([1, 1, 0, 0], [0, 0, 1, 1])
    0.0
    >>> frame_assignment_error([0, 0, 0, 1], [0, 0, 1, 1])
    0.25
    """
    labels, truth = _check_pair(labels, truth)
    c, *_ = _contingency(labels, truth)
    rows, cols = linear_sum_assignment(c, maximize=True)
    return float(1.0 - c[rows, cols].sum() / labels.size)


def _as_frames(labels, truth) -> Tuple[np.ndarray, np.ndarray]:
    labels = np.asarray(labels)
    truth = np.asarray(truth)
    if labels.ndim == 1:
        labels = labels[None]
    if truth.ndim == 1:
        truth = np.broadcast_to(truth, (labels.shape[0], truth.shape[0]))
    if labels.ndim == 2 and labels.shape[0] == 1 and truth.shape[0] > 1:
        labels = np.broadcast_to(labels, truth.shape)
    if labels.shape != truth.shape or labels.ndim != 2:
        raise ValueError(f"labels and truth must have shape (F, n) or (n,), shapes are "
                         f"{np.shape(labels)} and {np.shape(truth)}")
    return labels, truth


def frame_assignment_errors(labels, truth) -> np.ndarray:
    """FAE of every frame, ``(F,)``; a ``(n,)`` side is used for every frame."""
    labels, truth = _as_frames(labels, truth)
    return np.array([frame_assignment_error(a, b) for a, b in zip(labels, truth)])


def vertex_assignment_errors(labels, truth) -> np.ndarray:
    """VAE of every vertex, ``(n,)``: fraction of frames in which it is wrong."""
    labels, truth = _as_frames(labels, truth)
    wrong = np.stack([~correct_vertices(a, b) for a, b in zip(labels, truth)])
    return wrong.mean(axis=0)


def adjusted_rand_index(labels, truth) -> float:
    """Adjusted Rand index of two labellings of the same vertices (1 = identical).

    Parameters
    ----------
    labels, truth : array_like of int, shape (n,)

    Returns
    -------
    float
        1.0 for identical partitions (also when both have one cluster), about 0 for
        independent ones.
    """
    labels, truth = _check_pair(labels, truth)
    c, *_ = _contingency(labels, truth)
    comb = lambda x: x * (x - 1) / 2.0  # noqa: E731
    n = labels.size
    sum_ij = comb(c.astype(np.float64)).sum()
    sum_a = comb(c.sum(axis=1).astype(np.float64)).sum()
    sum_b = comb(c.sum(axis=0).astype(np.float64)).sum()
    expected = sum_a * sum_b / comb(float(n)) if n > 1 else 0.0
    top = 0.5 * (sum_a + sum_b)
    if top == expected:
        return 1.0
    return float((sum_ij - expected) / (top - expected))


def cluster_count_difference(labels, truth) -> int:
    """Number of computed clusters minus number of optimal clusters."""
    labels, truth = _check_pair(labels, truth)
    return int(np.unique(labels).size - np.unique(truth).size)


def rigid_reconstruction_error(vertices: np.ndarray, labels) -> float:
    """ERMS of a global segmentation of a dynamic mesh.

    ``1000 * sqrt(sum_f sum_v ||v - v_rec||^2 / (3 F n)) / diag``, ``diag`` the
    bounding-box diagonal of frame 0 and ``v_rec`` the frame-0 vertex moved by the best
    rigid motion of its cluster from frame 0 to frame ``f``.

    Parameters
    ----------
    vertices : numpy.ndarray  ``(F, n, 3)``.
    labels : array_like of int ``(n,)``.

    Returns
    -------
    float

    Examples
    --------
    >>> import numpy as np
    >>> from rigidseg.evaluation import rigid_reconstruction_error
    >>> v = np.random.default_rng(0).normal(size=(1, 10, 3))
    >>> frames = np.concatenate([v, v + [1.0, 2.0, 3.0]])
    >>> round(rigid_reconstruction_error(frames, np.zeros(10, int)), 9)
    0.0
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 3 or v.shape[2] != 3:
        raise ValueError(f"vertices must have shape (F, n, 3), shape is {v.shape}")
    labels = np.asarray(labels)
    if labels.shape != (v.shape[1],):
        raise ValueError(f"labels must have shape ({v.shape[1]},), shape is {labels.shape}")
    _, lab = np.unique(labels, return_inverse=True)
    lab = lab.ravel()
    diag = float(np.linalg.norm(v[0].max(axis=0) - v[0].min(axis=0)))
    if diag == 0:
        raise ValueError("frame 0 has a zero bounding box")
    total = 0.0
    chunk = max(1, 2_000_000 // (v.shape[1] * 9))  # bound the (n, F, 3, 3) temporary
    for f0 in range(0, v.shape[0], chunk):
        q = v[f0:f0 + chunk]
        r, t = best_rigid_motions(v[0], q, lab)
        rec = np.einsum("fnij,nj->fni", r[:, lab], v[0], optimize=True) + t[:, lab]
        total += float(((rec - q) ** 2).sum())
    return float(1000.0 * np.sqrt(total / (3.0 * v.shape[0] * v.shape[1])) / diag)


@dataclasses.dataclass
class Report:
    """All measures of one segmentation against its ground truth.

    Attributes
    ----------
    fae : numpy.ndarray  ``(F,)`` per-frame FAE.
    vae : numpy.ndarray  ``(n,)`` per-vertex VAE.
    ari : numpy.ndarray  ``(F,)`` per-frame adjusted Rand index.
    count_difference : numpy.ndarray ``(F,)`` computed minus optimal cluster count.
    erms : float or None  for global segmentations when geometry is given.
    """

    fae: np.ndarray
    vae: np.ndarray
    ari: np.ndarray
    count_difference: np.ndarray
    erms: Optional[float] = None

    def summary(self) -> Dict[str, float]:
        """Scalar summary (worst/mean FAE, mean VAE, mean ARI, count difference, ERMS)."""
        return {
            "fae_worst": float(self.fae.max()),
            "fae_mean": float(self.fae.mean()),
            "vae_mean": float(self.vae.mean()),
            "ari_mean": float(self.ari.mean()),
            "count_difference_mean": float(self.count_difference.mean()),
            "count_difference_max_abs": int(np.abs(self.count_difference).max()),
            "erms": None if self.erms is None else float(self.erms),
        }


def evaluate(labels, truth, vertices: Optional[np.ndarray] = None) -> Report:
    """Every measure of a segmentation against its optimal segmentation.

    Parameters
    ----------
    labels : array_like of int
        ``(n,)`` global segmentation or ``(F, n)`` time-varying one.
    truth : array_like of int
        ``(n,)`` or ``(F, n)`` optimal segmentation (a ``(n,)`` side applies to every frame).
    vertices : numpy.ndarray, optional
        ``(F, n, 3)`` geometry; gives ERMS when ``labels`` is global.

    Returns
    -------
    Report
    """
    lab = np.asarray(labels)
    lf, tf = _as_frames(lab, truth)
    # identical frames need the matching only once
    fae, ari, cnt, wrong = [], [], [], []
    cache: Dict[Tuple[int, int], Tuple[float, float, int, np.ndarray]] = {}
    for a, b in zip(lf, tf):
        key = (hash(a.tobytes()), hash(b.tobytes()))
        if key not in cache:
            cache[key] = (frame_assignment_error(a, b), adjusted_rand_index(a, b),
                          cluster_count_difference(a, b), ~correct_vertices(a, b))
        x = cache[key]
        fae.append(x[0]), ari.append(x[1]), cnt.append(x[2]), wrong.append(x[3])
    erms = None
    if vertices is not None and lab.ndim == 1:
        erms = rigid_reconstruction_error(vertices, lab)
    return Report(np.array(fae), np.stack(wrong).mean(axis=0), np.array(ari),
                  np.array(cnt), erms)


def score(labels, mode: str, global_truth, tv_truth, *, vertices: Optional[np.ndarray] = None,
          oracle_global=None, oracle_tv=None) -> Dict[str, object]:
    """Scalar quality summary of one segmentation against a skinned animation's truth.

    Parameters
    ----------
    labels : array_like of int
        ``(F, n)`` labels of every frame (a ``(n,)`` array for a global segmentation).
    mode : {"global", "time-varying"}
        Which optimal segmentation to compare with (and whether ERMS is defined).
    global_truth : array_like of int, shape (n,)
    tv_truth : array_like of int, shape (F, n)
    vertices : numpy.ndarray, optional
        ``(F, n, 3)`` geometry, for ERMS (global mode).
    oracle_global, oracle_tv : array_like of int, optional
        The motion oracle, reported as ``oracle_fae_*``.

    Returns
    -------
    dict
        ``fae_worst``, ``fae_mean``, ``vae_mean``, ``ari_mean``, ``clusters`` (mean per
        frame), ``optimal_clusters`` (mean), ``count_difference`` (mean),
        ``erms`` (global mode with geometry, else None), ``oracle_fae_worst``,
        ``oracle_fae_mean`` (None without an oracle).
    """
    if mode not in ("global", "time-varying"):
        raise ValueError(f"mode must be 'global' or 'time-varying', got {mode!r}")
    lab = np.asarray(labels)
    truth = np.asarray(global_truth) if mode == "global" else np.asarray(tv_truth)
    oracle = oracle_global if mode == "global" else oracle_tv
    if lab.ndim == 2 and mode == "global" and np.all(lab == lab[:1]):
        lab = lab[0]
    rep = evaluate(lab, truth, vertices if (mode == "global" and lab.ndim == 1) else None)
    lf, tf = _as_frames(lab, truth)
    out: Dict[str, object] = {
        "fae_worst": float(rep.fae.max()),
        "fae_mean": float(rep.fae.mean()),
        "vae_mean": float(rep.vae.mean()),
        "ari_mean": float(rep.ari.mean()),
        "clusters": float(np.mean([np.unique(x).size for x in lf])),
        "optimal_clusters": float(np.mean([np.unique(x).size for x in tf])),
        "count_difference": float(rep.count_difference.mean()),
        "erms": rep.erms,
        "oracle_fae_worst": None,
        "oracle_fae_mean": None,
    }
    if oracle is not None:
        ofae = frame_assignment_errors(oracle, truth)
        out["oracle_fae_worst"] = float(ofae.max())
        out["oracle_fae_mean"] = float(ofae.mean())
    return out
