"""The frame loop for unconstrained mesh sequences (paper Sections 4-5).

This is ``unconstrained_method = "transfer"``, the paper's loop; the default, ``"track"``
(:mod:`rigidseg.unconstrained.tracked`), reuses its pair source, frame store
(:mod:`rigidseg.unconstrained.frame_pairs`) and :func:`carry_labels`
(:mod:`rigidseg.unconstrained.label_carry`).
Every frame k has its own vertices and connectivity. Per frame:

1. its own :class:`_core.MeshTopology` (edges, one-rings);
2. the positions of frame k's vertices in frames k+1 .. k+w-1, by chaining the
   registrations of the pairs k -> k+1, ..., k+w-2 -> k+w-1
   (:func:`rigidseg.unconstrained.matching.window_positions`, whose displacement interpolation
   reproduces rigid motions exactly);
3. motion distances on frame k's edges, then the same segmentation step as dynamic meshes
   (:func:`rigidseg.dynamic.loop.segment_step`: merge in time-varying mode, refine, boundary);
4. each cluster's rigid motion towards frame k+1 (from the registered positions F'_k);
5. the labels carried to frame k+1 by :func:`carry_labels` (paper 5.3: forward map, then
   the backward map for the vertices still unlabelled; a cluster landing on two connected
   components of frame k+1 is split).

Cluster ids stay stable across frames: a cluster keeps its id on frame k+1; when the
transfer splits it across components, its largest piece keeps the id and the others get
new ids (``state.next_id``, never reused) with an event
``{"type": "split", "reason": "transfer", ...}``. Split pieces smaller than the minimum
cluster size that touch another cluster on their component are map noise (a few vertices
that bled across a contact) and join that cluster instead.

``ClusterState.confirmed`` (per id, the residual at which a spectral split last left the
cluster whole) is kept across the transfer, except for ids the transfer split: it
describes a cluster's motion, which the transfer does not change, and re-running every
spectral split on every frame would only add flicker from registration noise (the
dynamic loop keeps it too).

Units: translations in motion distances are divided by frame 0's bounding-box diagonal or
mean edge length (``Params.length_unit``), and residual tolerances use frame 0's mean edge
length, for every frame, as in the dynamic loop: thresholds then mean the same thing over
the whole sequence even when the resolution of the frames varies. On a dynamic mesh given
as an unconstrained sequence with exact displacements the result agrees with the dynamic
loop's (``tests/test_unconstrained.py``).

Global mode (paper 5.4): no merging; the refinement runs at every frame whose window has at
least 2 frames, and the labels go forward as in time-varying mode; the last frame's
segmentation (the finest) is then mapped back to every frame in reverse order with
:func:`carry_labels` (backward map first, then the forward map). Maps and registered
positions needed by that pass are spilled to a temporary file, so memory stays bounded by
the window (plus the registrations running ahead). No vertex exists in every frame, so
each cluster's transform from frame 0 to frame f (``Segmentation.global_transforms``) is
the product of its frame-to-frame motions (:func:`chain_global_transforms`); it drifts
with the registration error of every pair it chains.

Matching comes from one of:

* the patch registration of :mod:`rigidseg.unconstrained.matching`, run ahead of the loop in a
  :class:`concurrent.futures.Executor` (a local thread pool by default; a Dask
  ``client.get_executor()`` works);
* ``matches``: a ``matches.npz`` (or its folder) as written by ``rigidseg match``, or a
  list of :class:`rigidseg.unconstrained.matching.PairMatch`, read pair by pair;
* ``displacements``: an ``.npz`` with ``disp_k`` (or a list of arrays), external motion
  (scene flow): F'_k = F_k + disp_k, maps by nearest vertices.

Every cluster is connected in every frame: the refinement splits into connected pieces,
the transfer cuts labels into connected pieces, and the pieces this module re-assigns join
an adjacent cluster.

A transfer split piece that touches another cluster joins it when it is smaller than the
minimum cluster size or when its motion towards the following frame is explained better by
that neighbour's rigid motion than by its own cluster's: labels bleed across a contact
when parts fused in one frame are apart in the next, and those pieces are not new parts.
"""
from __future__ import annotations

import os
from concurrent.futures import Executor
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

from .. import _core
from .._core import __version__
from ..canonical import Similarity, moment_diagonal, vertex_masses
from ..dynamic.distance_scale import distance_scale
from ..dynamic.frame_state import ClusterState, dense_labels
from ..dynamic.loop import frame_context, resolve_length_unit, segment_step
from ..dynamic.motions import frame_motion
from ..errors import InputError
from ..io import MeshSequence
from ..params import Params
from ..progress import Timer
from ..segmentation import FrameMotion, Segmentation
from ..spill import TempSpill
# re-exported: the tracked method and callers import these names from here
from .frame_pairs import DisplacementsLike, FrameStore, MatchesLike, PairSource, fetch_pairs
from .label_carry import carry_labels, min_vertices
from .matching import MatchOptions, PairMatch, window_positions

__all__ = ["segment_transfer", "carry_labels", "chain_global_transforms", "FrameStore", "PairSource", "fetch_pairs",
           "min_vertices"]


class _Lookup:
    """``obj[i]`` through a function, with a fixed ``len`` (for window_positions)."""

    def __init__(self, n: int, get: Callable[[int], object]):
        self.n, self.get = n, get

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int):
        return self.get(i)


class _PairSpill(TempSpill):
    """Maps and registered positions of every pair, in a temporary file (global mode)."""

    def __init__(self):
        super().__init__("rigidseg-pairs-")
        self.index: Dict[int, Tuple[int, int, int]] = {}
        self.end = 0

    def append(self, k: int, m: PairMatch) -> None:
        n_k, n_next = len(m.forward), len(m.backward)
        self.fh.seek(self.end)
        self.fh.write(np.ascontiguousarray(m.registered, dtype=np.float64).tobytes())
        self.fh.write(np.ascontiguousarray(m.forward, dtype=np.int64).tobytes())
        self.fh.write(np.ascontiguousarray(m.backward, dtype=np.int64).tobytes())
        self.index[k] = (self.end, n_k, n_next)
        self.end += 8 * (3 * n_k + n_k + n_next)

    def read(self, k: int) -> PairMatch:
        off, n_k, n_next = self.index[k]
        self.fh.seek(off)
        buf = self.fh.read(8 * (4 * n_k + n_next))
        reg = np.frombuffer(buf, dtype=np.float64, count=3 * n_k).reshape(n_k, 3)
        fwd = np.frombuffer(buf, dtype=np.int64, count=n_k, offset=24 * n_k)
        bwd = np.frombuffer(buf, dtype=np.int64, count=n_next, offset=32 * n_k)
        return PairMatch(reg, fwd, bwd)


def segment_transfer(seq: MeshSequence, params: Params, progress=None, *, matches: MatchesLike = None,
                     displacements: DisplacementsLike = None, executor: Optional[Executor] = None,
                     match_options: Optional[MatchOptions] = None, ahead: Optional[int] = None,
                     similarity: Optional[Similarity] = None) -> Segmentation:
    """The paper's method (``unconstrained_method="transfer"``): each frame segmented with
    its own window, its labels carried to the next frame through the vertex maps.
    Parameters and result are those of :func:`rigidseg.unconstrained.segment.segment_unconstrained`."""
    timer = Timer()
    is_global = params.mode == "global"
    store = FrameStore(seq, timer, params.fit_rings)
    length_unit, state = _first_frame(seq, store, params)
    workers = os.cpu_count() or 1
    # iter_matches keeps `ahead` pairs submitted from the one the window waits for: the
    # window's last pair plus `workers` more run while this thread segments.
    pairs_ahead = (ahead if ahead is not None else workers) + 1
    source = PairSource(store, matches, displacements, executor, match_options, pairs_ahead, similarity)
    spill = _PairSpill() if is_global else None
    try:
        labels_out, motions_out = _forward_pass(seq, store, source, spill, state, params, length_unit, progress,
                                                timer)
        global_ids = global_T = None
        if is_global:
            with timer("map_back"):
                labels_out, motions_out = _map_back(seq, store, spill, state, params, len(seq), timer)
            global_ids, global_T = chain_global_transforms(motions_out)
    finally:
        source.close()
        if spill is not None:
            spill.close()

    return Segmentation(
        keys=list(seq.keys), labels=labels_out,
        num_clusters=[int(len(np.unique(l[l >= 0]))) for l in labels_out],
        motions=motions_out, events=state.events, params=params, mode=params.mode, sequence="unconstrained",
        source=seq.source, global_cluster_ids=global_ids, global_transforms=global_T,
        timings=timer.seconds, version=__version__,
    )


def _first_frame(seq: MeshSequence, store: FrameStore, params: Params) -> Tuple[float, ClusterState]:
    """The length unit of every frame's motion distances (frame 0's), and frame 0's
    clusters (one per connected component); raises :class:`InputError` on a degenerate
    mesh."""
    first = store.topology(0)
    V0 = first.vertices
    lengths = np.linalg.norm(V0[first.edges[:, 0]] - V0[first.edges[:, 1]], axis=1)
    mean_edge = float(lengths.mean())
    diag = moment_diagonal(V0, first.faces)
    if not (mean_edge > 0 and diag > 0):
        raise InputError(f"{seq.describe(0)}: the mesh is degenerate (all vertices coincide)")
    length_unit = resolve_length_unit(params, diag, mean_edge)
    return length_unit, ClusterState.from_components(first.edges, len(V0))


def _forward_pass(seq: MeshSequence, store: FrameStore, source: PairSource, spill: Optional[_PairSpill],
                  state: ClusterState, params: Params, length_unit: float, progress, timer: Timer):
    """Frames 0 .. N-1 in order: each frame's window segmented, its labels carried to the
    next frame (and the pair spilled, global mode). Returns every frame's labels and
    motions (none in global mode, where the map back gives them)."""
    N, w = len(seq), params.window
    is_global = params.mode == "global"
    # registration noise compresses the spectrum: the splits use their own threshold
    loop = params.resolve("transfer")
    pairs: Dict[int, PairMatch] = {}
    labels_out: List[np.ndarray] = []
    motions_out: List[FrameMotion] = []
    fetched = 0
    for k in range(N):
        last = min(k + w - 1, N - 1)  # the window is frames k .. last
        if fetched < last:
            fetch_pairs(source, pairs, fetched, last, timer)
            fetched = last
        fr = store.topology(k)
        if last > k:
            _segment_window(seq, store, pairs, fr, k, state, params, loop, length_unit, timer)
            if not is_global:
                with timer("cluster_motion"):
                    motions_out.append(frame_motion(fr.vertices, pairs[k].registered, state.labels))
        elif not is_global:
            motions_out.append(FrameMotion(cluster_ids=dense_labels(state.labels)[0]))
        if not is_global:
            labels_out.append(state.labels.astype(np.int32))
        if k < N - 1:
            _carry_to_next(seq, store, pairs, spill, k, state, params, timer)
        store.drop_below(k + 1)
        if progress:
            progress(k + 1, N)
    return labels_out, motions_out


def _segment_window(seq: MeshSequence, store: FrameStore, pairs: Dict[int, PairMatch], fr, k: int,
                    state: ClusterState, params: Params, loop: Params, length_unit: float, timer: Timer) -> None:
    """Frame k segmented over its window (frame k's vertices chained through the pairs,
    motion distances on its edges, then :func:`rigidseg.dynamic.loop.segment_step`); ``fr``:
    the frame with its topology."""
    N, w = len(seq), params.window
    with timer("chain"):
        targets = window_positions(_Lookup(N, lambda i: store.get(i).vertices),
                                   _Lookup(N - 1, pairs.__getitem__), k, w)
        targets = np.ascontiguousarray(targets.reshape(-1, 3))
    with timer("motion"):
        d = _core.window_edge_distances(fr.topology, fr.vertices, targets, fr.edges,
                                        params.distance, length_unit, True)
    mass = vertex_masses(fr.vertices, fr.faces)
    ctx = frame_context(k, seq.keys[k], fr.vertices, targets, fr.edges, d, loop, length_unit, mass,
                        distance_scale(fr.vertices, fr.edges, mass, params))
    segment_step(ctx, state, loop, timer)


def _carry_to_next(seq: MeshSequence, store: FrameStore, pairs: Dict[int, PairMatch], spill: Optional[_PairSpill],
                   k: int, state: ClusterState, params: Params, timer: Timer) -> None:
    """Frame k's labels carried to frame k+1 through pair k (which leaves ``pairs``, and is
    spilled in global mode for the map back)."""
    nxt = store.topology(k + 1)
    m = pairs.pop(k)
    after = pairs.get(k + 1)
    with timer("transfer"):
        carry_labels(state, m.forward, m.backward, nxt.edges, nxt.on_edge,
                     min_vertices(params, nxt.on_edge), k + 1, seq.keys[k + 1],
                     motion=None if after is None else (nxt.vertices, after.registered))
    if spill is not None:
        with timer("spill"):
            spill.append(k, m)


def chain_global_transforms(motions: List[FrameMotion]) -> Tuple[np.ndarray, np.ndarray]:
    """Each cluster's rigid transform from frame 0 to every frame, by chaining the
    frame-to-frame motions (global mode of an unconstrained sequence, where no vertex
    exists in every frame): ``T[c, f + 1] = to_next_f[c] @ T[c, f]``.

    Returns the cluster ids of frame 0 and ``(C, frames, 4, 4)`` transforms. A cluster
    that is missing from a later frame (the map back split it where it landed on two
    mesh components) has NaN transforms from that frame on.
    """
    ids = np.asarray(motions[0].cluster_ids, dtype=np.int64)
    out = np.full((len(ids), len(motions), 4, 4), np.nan)
    out[:, 0] = np.eye(4)
    for f in range(len(motions) - 1):
        m = motions[f]
        row = {int(c): i for i, c in enumerate(m.cluster_ids)}
        for ci, c in enumerate(ids):
            i = row.get(int(c))
            if i is None or m.to_next is None:
                continue  # stays NaN from here on
            out[ci, f + 1] = m.to_next[i] @ out[ci, f]
    return ids, out


def _map_back(seq: MeshSequence, store: FrameStore, spill: _PairSpill, state: ClusterState, params: Params,
              N: int, timer) -> Tuple[List[np.ndarray], List[FrameMotion]]:
    """Global mode: the last frame's labels mapped back to frames N-2 .. 0 (paper 5.4)."""
    labels: List[Optional[np.ndarray]] = [None] * N
    motions: List[Optional[FrameMotion]] = [None] * N
    labels[N - 1] = state.labels.astype(np.int32)
    motions[N - 1] = FrameMotion(cluster_ids=dense_labels(state.labels)[0])
    for k in range(N - 2, -1, -1):
        fr = store.topology(k)
        m = spill.read(k)
        carry_labels(state, m.backward, m.forward, fr.edges, fr.on_edge,
                     min_vertices(params, fr.on_edge), k, seq.keys[k],
                     motion=(fr.vertices, m.registered))
        labels[k] = state.labels.astype(np.int32)
        motions[k] = frame_motion(fr.vertices, m.registered, state.labels)
        for j in [j for j in store.frames if j != k]:
            del store.frames[j]  # only the frame in use stays in memory
    return labels, motions  # type: ignore[return-value]
