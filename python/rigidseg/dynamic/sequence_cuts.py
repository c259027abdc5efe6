"""Cut proposals for the whole-sequence split test (:func:`rigidseg.dynamic.sequence.split_by_gain`):
the two-way spectral cut of a cluster on the graph of its edges' strain over the stage's frames.

The split test's first proposal, 2-motion k-means (:func:`rigidseg.dynamic.split_merge.split_two`),
seeds its cut from the cluster's principal residual. A cluster of several parts (a frame
loop that left a fine mesh under-split: the eigengap falls with the edge length) has no
principal residual that follows one joint, and its k-means cuts run through the parts.
Skin stretches and compresses at joints and not inside parts, so the graph weighted by
each edge's inverse strain has its weakest cut at a joint. Strain is a ratio of lengths
(no unit, no placement) that a finer triangulation of the same surface leaves as it is,
and costs no fit.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .. import _core

__all__ = ["SpectralCuts", "edge_strain", "near_cut", "STRAIN_FLOOR"]

#: squared relative stretch per frame under which an edge counts as rigid (0.1%): keeps
#: the weights of rigid parts' edges finite
STRAIN_FLOOR = 1e-6


def edge_strain(frames: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """``(E,)``: each edge's squared relative length change from frame 0, summed over the
    frames (0 for an edge of zero length in frame 0)."""
    a, b = edges[:, 0], edges[:, 1]
    rest = np.linalg.norm(frames[0, a] - frames[0, b], axis=1)
    scale = np.divide(1.0, rest, out=np.zeros_like(rest), where=rest > 0)
    strain = np.zeros(len(edges))
    for frame in frames[1:]:
        strain += (np.linalg.norm(frame[a] - frame[b], axis=1) * scale - (rest > 0)) ** 2
    return strain


class SpectralCuts:
    """Two-way spectral cuts of clusters on the graph of inverse edge strain.

    Parameters
    ----------
    frames : numpy.ndarray ``(F, n, 3)``; frame 0 is the reference.
    edges : numpy.ndarray ``(E, 2)`` mesh edges (those the split test uses).
    mass : numpy.ndarray ``(n,)`` vertex masses.
    min_size : float
        Smallest piece, in units of ``mass``.
    seed : int
        k-means++ seed of the spectral embedding's clustering.
    """

    def __init__(self, frames: np.ndarray, edges: np.ndarray, mass: np.ndarray, min_size: float, seed: int = 0):
        self.edges = np.asarray(edges, dtype=np.int64)
        self.strain = edge_strain(frames, self.edges)
        self.floor = STRAIN_FLOOR * max(frames.shape[0] - 1, 1)
        self.mass = np.asarray(mass, dtype=np.float64)
        self.min_size = float(min_size)
        self.seed = int(seed)

    def __call__(self, members: np.ndarray) -> Optional[np.ndarray]:
        """The cut of cluster ``members`` (vertex indices): a boolean mask over
        ``members`` (the piece without the first member; both connected), or None when
        the graph gives no two pieces of the minimum size."""
        if members.size < 8:
            return None
        local = np.full(self.mass.size, -1, dtype=np.int64)
        local[members] = np.arange(members.size)
        inside = (local[self.edges[:, 0]] >= 0) & (local[self.edges[:, 1]] >= 0)
        sub_edges = local[self.edges[inside]]
        if np.unique(sub_edges).size < members.size:  # a member with no edge inside
            return None
        strain = self.strain[inside]
        result = _core.spectral_split(sub_edges, 1.0 / (strain + self.floor), strain, members.size,
                                      num_clusters=2, min_cluster_size=self.min_size, seed=self.seed,
                                      vertex_mass=self.mass[members])
        if int(result["num_pieces"]) != 2:
            return None
        pieces = np.asarray(result["labels"])
        return pieces != pieces[0]


def near_cut(small: np.ndarray, large: np.ndarray, edges: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """The vertices of ``large`` (mask) nearest ``small`` (mask), ring by ring over
    ``edges`` from the cut, until they weigh as much as ``small`` (or ``large`` runs out)."""
    target = float(mass[small].sum())
    near = np.zeros_like(large)
    front = small.copy()
    while mass[near].sum() < target:
        step = np.zeros_like(large)
        step[edges[front[edges[:, 0]], 1]] = True
        step[edges[front[edges[:, 1]], 0]] = True
        step &= large & ~near
        if not step.any():
            break
        near |= step
        front = step
    return near
