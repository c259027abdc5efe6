"""Optimal (ground-truth) rigid segmentations of skinned animations, paper Section 6.2.1.

Definitions:

* every vertex is attached to one bone: its largest-weight bone by default, or the
  paper's rule (``rule="deepest"``: among the bones influencing it, the one furthest
  from the root; ties broken by the larger weight);
* over a time window, bones whose relative transform ``T_a^-1 T_b`` stays constant
  (largest entry change at most ``tol = 1e-6``) form one *joint set*;
* an optimal cluster is the vertices of one joint set, split into its connected pieces
  on the mesh; pieces under 1% of the vertices are joined to the neighbouring piece
  they share the most edges with (:func:`clean_labels`);
* time-varying truth: frame ``k`` uses the window ``k .. k+4`` (truncated at the end;
  the last frame uses itself and the one before); global truth uses the whole sequence.

The *motion oracle* gives each vertex the bone whose true motion explains its trajectory
best over the same window (each bone's motion from the first frame), maps bones to
joint sets and cleans the result the same way: its error against the optimal
segmentation is what motion alone can reach on smooth skin.
"""

from __future__ import annotations

import dataclasses
from typing import List, Optional, Sequence

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..dynamic.boundary import mesh_edges
from ..errors import InputError
from .truth_files import load_truth, truth_frame_indices

__all__ = [
    "load_truth",
    "truth_frame_indices",
    "bone_parents",
    "bone_depths",
    "GroundTruth",
    "vertex_bones",
    "mesh_edges",
    "frame_windows",
    "joint_sets",
    "clean_labels",
    "optimal_labels",
    "oracle_bones",
    "oracle_labels",
    "ground_truth",
    "WINDOW",
    "TOL",
    "MIN_FRACTION",
]

WINDOW = 5          #: frames per time-varying window (k .. k+4)
TOL = 1e-6          #: largest entry change of T_a^-1 T_b for "constant"
MIN_FRACTION = 0.01  #: pieces under this fraction of the vertices are joined to a neighbour


def bone_parents(bones: np.ndarray) -> np.ndarray:
    """Parent bone of every bone (``-1`` for bones leaving a root joint), ``(B,)`` int64."""
    bones = np.asarray(bones, dtype=np.int64)
    by_child = {int(c): i for i, c in enumerate(bones[:, 1])}
    return np.array([by_child.get(int(p), -1) for p in bones[:, 0]], dtype=np.int64)


def bone_depths(bones: np.ndarray) -> np.ndarray:
    """Depth of every bone in the hierarchy (0 for bones leaving a root joint), ``(B,)``."""
    parents = bone_parents(bones)
    depth = np.full(parents.shape[0], -1, dtype=np.int64)
    for b in range(parents.shape[0]):
        chain, cur = [], b
        while cur != -1 and depth[cur] < 0:
            chain.append(cur)
            cur = parents[cur]
            if len(chain) > parents.shape[0]:
                raise InputError("skeleton has a cycle")
        base = -1 if cur == -1 else depth[cur]
        for k, c in enumerate(reversed(chain)):
            depth[c] = base + 1 + k
    return depth


def vertex_bones(weights: np.ndarray, bones: Optional[np.ndarray] = None,
                 rule: str = "largest", min_weight: float = 0.0) -> np.ndarray:
    """Attach every vertex to one bone.

    Parameters
    ----------
    weights : numpy.ndarray
        ``(n, B)`` skinning weights.
    bones : numpy.ndarray, optional
        ``(B, 2)`` skeleton bones ``(parent_joint, child_joint)``; needed for
        ``rule="deepest"``.
    rule : {"largest", "deepest"}
        ``"largest"``: the bone of largest weight (default). ``"deepest"``: the paper's
        rule, the influencing bone (weight > ``min_weight``) furthest from the root,
        ties broken by the larger weight.
    min_weight : float
        Weight above which a bone counts as influencing a vertex (``"deepest"`` only).

    Returns
    -------
    numpy.ndarray
        ``(n,)`` int64 bone index per vertex.
    """
    weights = np.asarray(weights, dtype=np.float64)
    if weights.ndim != 2:
        raise ValueError(f"weights must have shape (n, B), shape is {weights.shape}")
    if rule == "largest":
        return np.argmax(weights, axis=1).astype(np.int64)
    if rule != "deepest":
        raise ValueError(f"rule must be 'largest' or 'deepest', got {rule!r}")
    if bones is None:
        raise ValueError("rule='deepest' needs the skeleton bones")
    depth = bone_depths(bones).astype(np.float64)
    # lexicographic (depth, weight) among influencing bones; weights lie in [0, 1]
    score = np.where(weights > min_weight, depth[None, :] * 4.0 + weights, -np.inf)
    return np.argmax(score, axis=1).astype(np.int64)


def frame_windows(n_frames: int, size: int = WINDOW) -> List[np.ndarray]:
    """Frame indices of each frame's time-varying window.

    Frame ``k`` uses ``k .. k+size-1`` truncated at the end; the last frame uses itself
    and the one before (a window needs two frames to hold motion).
    """
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    out = []
    for k in range(n_frames):
        if k == n_frames - 1 and n_frames > 1:
            out.append(np.array([k - 1, k]))
        else:
            out.append(np.arange(k, min(k + size, n_frames)))
    return out


def _union_find_labels(n: int, pairs: np.ndarray) -> np.ndarray:
    if len(pairs) == 0:
        return np.arange(n, dtype=np.int64)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    return _first_seen(lab)


def _first_seen(labels: np.ndarray) -> np.ndarray:
    """Relabel to 0..K-1 in order of first appearance."""
    _, first, inv = np.unique(labels, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return rank[inv.ravel()].astype(np.int64)


def joint_sets(transforms: np.ndarray, frames: Optional[Sequence[int]] = None,
               tol: float = TOL) -> np.ndarray:
    """Group bones whose relative transform is constant over a window.

    Parameters
    ----------
    transforms : numpy.ndarray
        ``(F, B, 4, 4)`` bone transforms per frame.
    frames : sequence of int, optional
        The window (all frames by default).
    tol : float
        Bones ``a, b`` are linked when every entry of ``T_a^-1 T_b`` changes by at most
        ``tol`` over the window (against its first frame); joint sets are the connected
        groups of linked bones.

    Returns
    -------
    numpy.ndarray
        ``(B,)`` int64 joint-set label per bone (0-based, first-seen order).
    """
    t = np.asarray(transforms, dtype=np.float64)
    if frames is not None:
        t = t[np.asarray(frames)]
    inv = np.linalg.inv(t)                                   # (W, B, 4, 4)
    rel = np.einsum("waij,wbjk->wabik", inv, t)              # (W, B, B, 4, 4)
    change = np.abs(rel - rel[:1]).max(axis=(0, 3, 4))       # (B, B)
    a, b = np.nonzero(np.triu(change <= tol, 1))
    return _union_find_labels(t.shape[1], np.stack([a, b], axis=1))


def clean_labels(labels: np.ndarray, faces: Optional[np.ndarray] = None, *,
                 edges: Optional[np.ndarray] = None,
                 min_fraction: float = MIN_FRACTION) -> np.ndarray:
    """Split labels into connected pieces and join small pieces to a neighbour.

    Every label is split into its connected pieces on the mesh; then, smallest first,
    each piece holding fewer than ``min_fraction * n`` vertices is joined to the
    neighbouring piece it shares the most mesh edges with (ties: the lower piece index).
    Pieces with no neighbour (an isolated mesh component) stay.

    Parameters
    ----------
    labels : numpy.ndarray
        ``(n,)`` integer labels.
    faces : numpy.ndarray, optional
        ``(m, 3)`` triangles (or give ``edges``).
    edges : numpy.ndarray, optional
        ``(E, 2)`` unique undirected edges.
    min_fraction : float
        Size threshold as a fraction of the vertices (0 disables the joining).

    Returns
    -------
    numpy.ndarray
        ``(n,)`` int64 labels 0..K-1 (first-seen order), every cluster connected.
    """
    labels = np.asarray(labels)
    n = labels.shape[0]
    if edges is None:
        if faces is None:
            raise ValueError("clean_labels needs faces or edges")
        edges = mesh_edges(faces)
    edges = np.asarray(edges, dtype=np.int64)
    same = labels[edges[:, 0]] == labels[edges[:, 1]]
    se = edges[same]
    g = coo_matrix((np.ones(len(se)), (se[:, 0], se[:, 1])), shape=(n, n))
    n_pieces, piece = connected_components(g, directed=False)
    if min_fraction > 0 and n_pieces > 1:
        piece = _join_small(piece, n_pieces, edges[~same], min_fraction * n)
    return _first_seen(piece)


def _join_small(piece: np.ndarray, k: int, cross: np.ndarray, min_size: float) -> np.ndarray:
    pu, pv = piece[cross[:, 0]], piece[cross[:, 1]]
    adj = coo_matrix((np.ones(len(cross)), (pu, pv)), shape=(k, k)).toarray()
    adj = adj + adj.T
    np.fill_diagonal(adj, 0)
    size = np.bincount(piece, minlength=k).astype(np.float64)
    alive = np.ones(k, dtype=bool)
    target = np.arange(k)
    while True:
        cand = np.nonzero(alive & (size < min_size) & (adj.sum(axis=1) > 0))[0]
        if cand.size == 0:
            break
        p = cand[np.argmin(size[cand])]
        q = int(np.argmax(adj[p]))
        # merge p into q
        size[q] += size[p]
        size[p] = 0
        adj[q] += adj[p]
        adj[:, q] += adj[:, p]
        adj[q, q] = 0
        adj[p] = 0
        adj[:, p] = 0
        alive[p] = False
        target[target == p] = q
    return target[piece]


def optimal_labels(transforms: np.ndarray, vertex_bone: np.ndarray, faces: np.ndarray,
                   frames: Optional[Sequence[int]] = None, *, tol: float = TOL,
                   min_fraction: float = MIN_FRACTION,
                   edges: Optional[np.ndarray] = None) -> np.ndarray:
    """Optimal segmentation over one window (all frames by default), ``(n,)`` int64."""
    js = joint_sets(transforms, frames, tol)
    return clean_labels(js[np.asarray(vertex_bone)], faces, edges=edges,
                        min_fraction=min_fraction)


def oracle_bones(vertices: np.ndarray, transforms: np.ndarray,
                 frames: Optional[Sequence[int]] = None) -> np.ndarray:
    """Bone whose true motion explains each vertex's trajectory best over a window.

    The cost of bone ``b`` for vertex ``v`` is
    ``sum_f || T_b(f) T_b(0)^-1 x_v(0) - x_v(f) ||^2`` over the window's frames ``f``:
    the bone's motion from the first frame of the sequence (the rest pose of a skinned
    animation) applied to the vertex's first position.

    Parameters
    ----------
    vertices : numpy.ndarray  ``(F, n, 3)``.
    transforms : numpy.ndarray ``(F, B, 4, 4)``.
    frames : sequence of int, optional (all frames by default).

    Returns
    -------
    numpy.ndarray
        ``(n,)`` int64 bone per vertex.
    """
    x = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(transforms, dtype=np.float64)
    if x.ndim != 3 or t.ndim != 4 or x.shape[0] != t.shape[0]:
        raise ValueError(f"vertices (F, n, 3) and transforms (F, B, 4, 4) expected, shapes "
                         f"are {x.shape} and {t.shape}")
    ref = x[0]
    rel0 = np.linalg.inv(t[0])                                  # (B, 4, 4)
    if frames is not None:
        x, t = x[np.asarray(frames)], t[np.asarray(frames)]
    rel = t @ rel0                                               # (W, B, 4, 4)
    cost = np.zeros((x.shape[1], t.shape[1]))
    for b in range(t.shape[1]):
        pred = ref @ np.swapaxes(rel[:, b, :3, :3], -1, -2) + rel[:, b, None, :3, 3]
        cost[:, b] = ((pred - x) ** 2).sum(axis=(0, 2))
    return np.argmin(cost, axis=1).astype(np.int64)


def oracle_labels(vertices: np.ndarray, transforms: np.ndarray, faces: np.ndarray,
                  frames: Optional[Sequence[int]] = None, *, tol: float = TOL,
                  min_fraction: float = MIN_FRACTION,
                  edges: Optional[np.ndarray] = None) -> np.ndarray:
    """Motion-oracle segmentation over one window: best bone, joint sets, cleaned."""
    js = joint_sets(transforms, frames, tol)
    return clean_labels(js[oracle_bones(vertices, transforms, frames)], faces,
                        edges=edges, min_fraction=min_fraction)


@dataclasses.dataclass
class GroundTruth:
    """Optimal segmentations (and the motion oracle) of one animation.

    Attributes
    ----------
    bones : numpy.ndarray         ``(n,)`` each vertex's bone.
    global_labels : numpy.ndarray ``(n,)`` optimal global segmentation.
    tv_labels : numpy.ndarray     ``(F, n)`` optimal time-varying segmentation.
    oracle_global : numpy.ndarray or None ``(n,)`` motion oracle, whole sequence.
    oracle_tv : numpy.ndarray or None     ``(F, n)`` motion oracle per frame window.
    """

    bones: np.ndarray
    global_labels: np.ndarray
    tv_labels: np.ndarray
    oracle_global: Optional[np.ndarray] = None
    oracle_tv: Optional[np.ndarray] = None


def ground_truth(vertices: np.ndarray, transforms: np.ndarray, faces: np.ndarray,
                 weights: np.ndarray, bones: Optional[np.ndarray] = None, *,
                 rule: str = "largest", oracle: bool = True, window: int = WINDOW,
                 tol: float = TOL, min_fraction: float = MIN_FRACTION) -> GroundTruth:
    """Global and time-varying optimal segmentations (and the motion oracle).

    Parameters
    ----------
    vertices : numpy.ndarray   ``(F, n, 3)`` the animation (needed for the oracle).
    transforms : numpy.ndarray ``(F, B, 4, 4)`` bone transforms.
    faces : numpy.ndarray      ``(m, 3)``.
    weights : numpy.ndarray    ``(n, B)`` weights defining each vertex's bone.
    bones : numpy.ndarray, optional ``(B, 2)`` skeleton (for ``rule="deepest"``).
    rule : {"largest", "deepest"}
    oracle : bool
        Also compute the motion oracle.
    window, tol, min_fraction
        See the module docstring.

    Returns
    -------
    GroundTruth

    Examples
    --------
    >>> from rigidseg.datasets.skinning import make_animation            # doctest: +SKIP
    >>> a = make_animation("data/skinned/cylinder", "poses-1")   # doctest: +SKIP
    >>> gt = ground_truth(a.vertices, a.transforms, a.faces, a.smooth_weights)  # doctest: +SKIP
    """
    vb = vertex_bones(weights, bones, rule)
    edges = mesh_edges(faces)
    n_frames = np.asarray(transforms).shape[0]
    kw = dict(tol=tol, min_fraction=min_fraction, edges=edges)
    glob = optimal_labels(transforms, vb, faces, None, **kw)
    wins = frame_windows(n_frames, window)
    tv = np.stack([optimal_labels(transforms, vb, faces, w, **kw) for w in wins])
    og = otv = None
    if oracle:
        og = oracle_labels(vertices, transforms, faces, None, **kw)
        otv = np.stack([oracle_labels(vertices, transforms, faces, w, **kw) for w in wins])
    return GroundTruth(vb, glob, tv, og, otv)
