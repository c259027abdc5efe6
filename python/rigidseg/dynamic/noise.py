"""The vertex noise a dynamic mesh shows, told apart from its soft deformation."""
from __future__ import annotations

import numpy as np

from .. import _core
from ..io import MeshSequence

SAMPLES = 5


def vertex_noise(seq: MeshSequence, samples: int = SAMPLES) -> float:
    """Estimated standard deviation of independent per-vertex noise, in mean edge lengths
    of the sequence's first frame (nan for fewer than three frames).

    One-ring rigid fits from frame ``k`` to ``k - 1`` and ``k + 1`` (gap one) and from
    ``k - 1`` to ``k + 1`` (gap two), at ``samples`` frames spread over the sequence. A
    smooth motion's non-rigid residual grows in proportion to the gap, independent noise
    does not: with squared rms residuals ``r1`` (the mean of the two gap-one fits) and
    ``r2``, ``(4 r1 - r2) / 3`` is the noise's part. A fit of ``n`` points with noise of
    deviation ``sigma`` on both ends leaves ``6 sigma^2 (1 - 2 / n)`` of it (six of the
    ``3 n`` coordinates are fitted). The median over vertices and samples is returned, so
    a soft or sparsely sampled motion reads as little noise, not as much.
    """
    count = len(seq)
    if count < 3:
        return float("nan")
    V0, F0 = seq.read(0)
    F = np.ascontiguousarray(F0, dtype=np.int32)
    n = len(V0)
    topology = _core.MeshTopology(F, n, 1)
    edges = np.asarray(topology.edges)
    edge = float(np.linalg.norm(V0[edges[:, 0]] - V0[edges[:, 1]], axis=1).mean())
    ring = np.bincount(edges.ravel(), minlength=n) + 1.0  # the vertex and its neighbours
    share = 6.0 * np.maximum(1.0 - 2.0 / ring, 1.0 / 3.0)  # noise left per unit variance

    def squared_rms(source: np.ndarray, target: np.ndarray) -> np.ndarray:
        _, rms = _core.fit_vertex_motions(topology, source, target)
        return rms[0] ** 2

    estimates = []
    for k in np.unique(np.linspace(1, count - 2, samples).round().astype(int)):
        before, middle, after = (np.ascontiguousarray(seq.read(int(i))[0], dtype=np.float64)
                                 for i in (k - 1, k, k + 1))
        gap_one = 0.5 * (squared_rms(middle, before) + squared_rms(middle, after))
        gap_two = squared_rms(before, after)
        estimates.append((4.0 * gap_one - gap_two) / 3.0 / share)
    variance = float(np.median(np.concatenate(estimates)))
    return float(np.sqrt(max(variance, 0.0))) / edge if edge > 0 else float("nan")
