"""The vertex noise a dynamic mesh shows, told apart from its soft deformation."""
from __future__ import annotations

from typing import Callable, Optional, Tuple

import numpy as np

from .. import _core
from ..io import MeshSequence

SAMPLES = 5

#: Vertex noise (in mean edges, :func:`vertex_noise`) under which the data shows none: the
#: retry tries no wider fits and the split test subtracts nothing. Wider fits were first
#: needed at 0.02 (read as 0.0196, ``bench/bench_noise.py``); soft tubes read 0.0014 at
#: most and the tracked points of a re-meshed wolf 0.003.
NOISELESS = 0.005

#: How well the estimate knows the noise's variance, as a fraction of it: in the model's
#: units, added noise reads back at 0.94-1.0 of its variance where the data has no other
#: (``bench/bench_noise.py``, ``var``). A cost above the noise by less than this share of
#: the noise's own is not told apart from it.
NOISE_PRECISION = 0.15


def vertex_noise(seq: MeshSequence, samples: int = SAMPLES,
                 read: Optional[Callable[[int], np.ndarray]] = None,
                 faces: Optional[np.ndarray] = None) -> float:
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

    ``read`` and ``faces``: frame ``i``'s vertices and the faces, if the caller holds
    them already (a frame cache); by default from ``seq.read``.
    """
    count = len(seq)
    if count < 3:
        return float("nan")
    if read is None or faces is None:
        read = lambda i: seq.read(i)[0]  # noqa: E731
        faces = seq.read(0)[1]
    V0, F0 = read(0), faces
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
        before, middle, after = (np.ascontiguousarray(read(int(i)), dtype=np.float64)
                                 for i in (k - 1, k, k + 1))
        gap_one = 0.5 * (squared_rms(middle, before) + squared_rms(middle, after))
        gap_two = squared_rms(before, after)
        estimates.append((4.0 * gap_one - gap_two) / 3.0 / share)
    variance = float(np.median(np.concatenate(estimates)))
    return float(np.sqrt(max(variance, 0.0))) / edge if edge > 0 else float("nan")


class NoiseEstimate:
    """:func:`vertex_noise` of one sequence, estimated at the first call and kept: the
    whole-sequence stage of every run of the sequence and the retry between them ask
    for the same number."""

    def __init__(self, seq: MeshSequence):
        self.seq = seq
        self._value: Optional[float] = None

    def __call__(self, read: Optional[Callable[[int], np.ndarray]] = None,
                 faces: Optional[np.ndarray] = None) -> float:
        """In mean edges of frame 0 (``read``, ``faces``: as for :func:`vertex_noise`)."""
        if self._value is None:
            self._value = vertex_noise(self.seq, read=read, faces=faces)
        return self._value


def noise_excess(cost: float, points: int, frames: int, sigma: float) -> Tuple[float, float]:
    """A set's rigid cost above what noise alone leaves, and the margin under which the
    two are not told apart.

    ``cost``: the summed squared residual of ``points`` points moved by one best rigid
    motion from frame 0 to each of ``frames`` frames; ``sigma``: the per-coordinate
    deviation of independent vertex noise in the same length unit (0: none). Noise on
    both ends of each of the ``frames - 1`` fits leaves ``2 sigma^2 (3 points - 6)`` of
    it per fit (six coordinates are fitted). Returns ``(cost - expected, NOISE_PRECISION
    * expected)``; with ``sigma = 0``, ``(cost, 0)``.
    """
    expected = 6.0 * sigma * sigma * max(frames - 1, 0) * max(points - 2, 0)
    return cost - expected, NOISE_PRECISION * expected
