"""The dynamic frame loop: windows of frames -> motion distances -> merge/refine -> next
frame, then global mode's whole-sequence stages (:mod:`rigidseg.dynamic.stages`).

A dynamic mesh (one vertex count and face list for every frame) carries its labels to
the next frame by identity; the unconstrained methods reuse :func:`segment_step` and run
this loop on tracked points (:mod:`rigidseg.unconstrained.tracked`).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional

import numpy as np

from .. import _core
from .._core import __version__
from ..canonical import CanonicalSequence, moment_diagonal, vertex_masses
from ..errors import InputError
from ..io import ArraySequence, MeshSequence, Subsequence
from ..params import Params
from ..progress import Timer, report
from ..segmentation import FrameMotion, LabelStore, Segmentation
from ..spill import TempSpill
from .clustering import merge, reassign_boundary, refine
from .distance_scale import distance_scale
from .frame_state import ClusterState, FrameContext, dense_labels
from .motions import frame_motion
from .noise import NOISELESS, NoiseEstimate
from .retry import retried
from .sequence import sliver_islands
from .stages import force_cluster_count, global_motions, merge_per_window, refine_over_sequence

ProgressCallback = Callable[[int, int], None]


class ConnectivityChanged(Exception):
    """Raised inside the dynamic loop when a frame's connectivity differs from frame 0."""

    def __init__(self, frame: int, where: str, why: str):
        super().__init__(f"{where}: {why}")
        self.frame, self.where, self.why = frame, where, why


class FrameCache(TempSpill):
    """Frames spilled to a temporary file so a second pass needs no re-reading/parsing.

    Memory stays bounded by one frame; the file is deleted on close.
    """

    def __init__(self, num_vertices: int):
        super().__init__("rigidseg-frames-")
        self.n = num_vertices
        self.count = 0

    def append(self, vertices: np.ndarray) -> None:
        self.fh.seek(self.count * self.n * 24)
        self.fh.write(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
        self.count += 1

    def read(self, index: int) -> np.ndarray:
        self.fh.seek(index * self.n * 24)
        return np.frombuffer(self.fh.read(self.n * 24), dtype=np.float64).reshape(self.n, 3)


def segment_dynamic(seq: MeshSequence, params: Params, progress: Optional[ProgressCallback],
                     surface_refine: Optional[Callable[[np.ndarray], np.ndarray]] = None,
                     retry: bool = False, noise: Optional[NoiseEstimate] = None) -> Segmentation:
    """The dynamic pipeline. ``surface_refine`` (unconstrained ``track`` only) refines the
    sequence-wide labels after the whole-sequence stage, before the per-window merges.

    ``retry`` (dynamic meshes): a result of one cluster per connected component, or a
    frame loop that left it so (nothing split by the eigengap; sliver islands, which are
    absorbed into parts, not counted), that a window
    found moving non-rigidly (a spectral split was tried on it at a residual over
    ``rigid_tolerance`` and left it whole: ``ClusterState.confirmed``) is segmented
    again at ``retry_eigengap_threshold``, then (if that splits nothing either and the
    data shows vertex noise) with one, two and, under heavier noise, more rings in the
    per-vertex fits at that threshold (``retry.rings_to_average``), and the first result with more
    clusters is kept: a mesh whose windows never reach the eigengap threshold, or whose
    vertex noise hides its parts from one-ring fits, is split then; a rigid mesh is not
    retried. ``noise``: the sequence's vertex noise estimate, if a run of it made one."""
    timer = Timer()
    frames = seq.iter_frames(prefetch=params.window + 1)
    with timer("read"):
        V0, F0 = next(frames)
    mesh = _first_frame(seq, V0, F0, params, timer)
    state = ClusterState.from_components(mesh.edges, mesh.n)
    # a sliver island is absorbed into a part, so it is not a piece of mesh that a result
    # which split nothing keeps as a cluster of its own
    islands = sliver_islands(state.labels, mesh.edges, mesh.mass, params.min_cluster_size * float(mesh.mass.sum()))
    components = max(1, int(np.unique(state.labels[(state.labels >= 0) & ~islands]).size))
    mesh.distance_scale = distance_scale(mesh.vertices, mesh.edges, mesh.mass, params, islands)
    # time-varying by merging the global clusters per window: the frame loop runs as in
    # global mode, then each frame's labels are its window's merges (merge_per_window)
    merge_tv = params.mode == "time-varying" and params.time_varying_method == "global-merge"
    is_global = params.mode == "global" or merge_tv
    loop = params.replace(mode="global") if merge_tv else params  # what the frame loop runs
    source = _Frames(seq, frames, mesh, timer, FrameCache(mesh.n) if is_global and not _in_memory(seq) else None)
    noise = NoiseEstimate(seq) if noise is None else noise
    try:
        labels_out, motions_out, distance_sum = _frame_loop(seq, source, mesh, state, params, loop, is_global,
                                                            progress, timer)
        # the retry asks whether the eigengap split anything, not the whole-sequence stage
        loop_clusters = (max(1, int(np.unique(state.labels[(state.labels >= 0) & ~islands]).size))
                         if is_global else None)
        global_ids = global_T = None
        if is_global:
            labels_out, motions_out, global_ids, global_T = _whole_sequence(
                seq, source.reread, mesh, state, params, loop, merge_tv, distance_sum, surface_refine, progress, timer,
                lambda: _shown_noise(noise, source.reread, mesh))
    finally:
        source.close()

    result = Segmentation(
        keys=list(seq.keys), labels=labels_out, num_clusters=[int(len(np.unique(l[l >= 0]))) for l in labels_out],
        motions=motions_out, events=state.events, params=params, mode=params.mode, sequence="dynamic",
        source=seq.source, global_cluster_ids=global_ids, global_transforms=global_T,
        timings=timer.seconds, version=__version__,
    )
    return (retried(lambda s, p: segment_dynamic(s, p, None, noise=noise), seq, params, result, state, components,
                    loop_clusters, noise) if retry else result)


@dataclass
class _FirstFrame:
    """Frame 0's mesh and what every frame's segmentation takes from it (the edges'
    motion-distance unit, the vertices' shares of the surface area)."""

    vertices: np.ndarray
    faces: np.ndarray
    topology: object
    edges: np.ndarray
    length_unit: float
    mass: np.ndarray
    mean_edge: float
    distance_scale: float = 1.0  # set once the sliver islands are known (segment_dynamic)

    @property
    def n(self) -> int:
        return self.vertices.shape[0]


def _first_frame(seq: MeshSequence, V0: np.ndarray, F0: np.ndarray, params: Params, timer: Timer) -> _FirstFrame:
    """Frame 0's topology, length unit and vertex masses; raises :class:`InputError` on a
    mesh with no edges or a degenerate one."""
    n = V0.shape[0]
    with timer("topology"):
        topology = _core.MeshTopology(F0, n, params.fit_rings)
        edges = np.asarray(topology.edges)
    if len(edges) == 0:
        raise InputError(f"{seq.describe(0)}: the mesh has no edges")
    lengths = np.linalg.norm(V0[edges[:, 0]] - V0[edges[:, 1]], axis=1)
    mean_edge = float(lengths.mean())
    diag = moment_diagonal(V0, F0)
    if not (mean_edge > 0 and diag > 0):
        raise InputError(f"{seq.describe(0)}: the mesh is degenerate (all vertices coincide)")
    length_unit = resolve_length_unit(params, diag, mean_edge)
    mass = vertex_masses(V0, F0)  # sizes are shares of the surface, not vertex counts
    return _FirstFrame(V0, F0, topology, edges, length_unit, mass, mean_edge)


class _Frames:
    """The sequence's frames in order, checked against frame 0's connectivity, and read
    again for the whole-sequence stages (from ``cache`` when the frames were spilled)."""

    def __init__(self, seq: MeshSequence, frames, first: _FirstFrame, timer: Timer, cache: Optional[FrameCache]):
        self.seq, self.frames, self.first, self.timer, self.cache = seq, frames, first, timer, cache

    def take(self, i: int) -> np.ndarray:
        """Frame ``i``'s vertices (frames are taken in order, frame 0 first)."""
        V0, F0, n = self.first.vertices, self.first.faces, self.first.n
        with self.timer("read"):
            V, F = (V0, F0) if i == 0 else next(self.frames)
        if V.shape[0] != n:
            raise ConnectivityChanged(i, self.seq.describe(i), f"has {V.shape[0]} vertices, the first frame has {n}")
        if F.shape != F0.shape or not np.array_equal(F, F0):
            raise ConnectivityChanged(i, self.seq.describe(i), "its faces differ from the first frame's")
        if self.cache is not None:
            self.cache.append(V)
        return V

    def reread(self, i: int) -> np.ndarray:
        """Frame ``i``'s vertices, a second time."""
        return self.seq.read(i)[0] if self.cache is None else self.cache.read(i)

    def close(self) -> None:
        self.frames.close()  # stop the read-ahead thread (OpenMesh reads must not overlap the fallback's)
        if self.cache is not None:
            self.cache.close()


def _frame_loop(seq: MeshSequence, source: _Frames, mesh: _FirstFrame, state: ClusterState, params: Params,
                loop: Params, is_global: bool, progress: Optional[ProgressCallback], timer: Timer):
    """Every frame's window segmented (``loop``'s options), in order. Returns the frames'
    labels and motions (none in global mode: the whole-sequence stages give them) and
    the edges' motion distances summed over the windows (only with ``num_clusters``)."""
    N, w = len(seq), params.window
    edges = mesh.edges
    motion_field = WindowDistances(mesh.topology, edges, params, mesh.length_unit)
    window: deque = deque()
    read_next = 0
    labels_out = LabelStore()  # a long sequence's labels stay on disk, not in memory
    motions_out: List[FrameMotion] = []
    distance_sum = np.zeros(len(edges))
    for k in range(N):
        while read_next < min(k + w, N):
            window.append(source.take(read_next))
            read_next += 1
        if len(window) >= 2:
            ref = window[0]
            targets = np.concatenate(list(window)[1:], axis=0)
            snapshot = tuple(window)

            def distances(edge_index=None, k=k, snapshot=snapshot):
                with timer("motion"):
                    return motion_field.window_distances(k, snapshot, edge_index)

            if params.num_clusters is not None:  # the sequence-wide sum needs every frame
                d = distances()
                distance_sum += d
            else:
                d = distances  # deferred: computed for the edges of the clusters a split needs
            ctx = frame_context(k, seq.keys[k], ref, targets, edges, d, loop, mesh.length_unit, mesh.mass,
                                mesh.distance_scale)
            segment_step(ctx, state, loop, timer)
            if not is_global:
                with timer("cluster_motion"):
                    motions_out.append(frame_motion(ref, window[1], state.labels))
        elif not is_global:
            motions_out.append(FrameMotion(cluster_ids=dense_labels(state.labels)[0]))
        if not is_global:
            labels_out.append(state.labels.astype(np.int32))
        window.popleft()
        report(progress, k + 1, N, "frames")
    return labels_out, motions_out, distance_sum


def _shown_noise(noise: NoiseEstimate, read: Callable[[int], np.ndarray], mesh: _FirstFrame) -> float:
    """The deviation of the vertex noise the data shows, in the frames' length unit; 0 under
    ``NOISELESS`` mean edges (and nan, too few frames), where the estimate does not tell
    noise from noise-free motion."""
    edges = noise(read, mesh.faces)  # in frame 0's mean edges
    return edges * mesh.mean_edge if edges >= NOISELESS else 0.0


def _whole_sequence(seq: MeshSequence, read: Callable[[int], np.ndarray], mesh: _FirstFrame, state: ClusterState,
                    params: Params, loop: Params, merge_tv: bool, distance_sum: np.ndarray,
                    surface_refine: Optional[Callable[[np.ndarray], np.ndarray]],
                    progress: Optional[ProgressCallback], timer: Timer, shown_noise: Callable[[], float]):
    """Global mode's stages after the frame loop (``num_clusters``, the whole-sequence
    refinement, ``surface_refine``, then the per-window merges or the clusters' motions).
    Returns the labels and motions of every frame, and the global ids and transforms
    (None with per-window merges)."""
    N, edges = len(seq), mesh.edges
    min_mass = params.min_cluster_size * float(mesh.mass.sum())
    refine_on = (params.sequence_refine != "none" or params.sequence_split_gain > 0
                 or (params.sequence_merge_gain or 0) > 0
                 or params.sequence_assign != "rigid")
    if params.num_clusters is not None:
        # K first (merge/split), then the whole-sequence refinement of the new
        # boundaries, which may absorb a piece of a forced split: K once more.
        with timer("num_clusters"):
            mean_distance = mesh.distance_scale * distance_sum / max(N - 1, 1)
            force_cluster_count(state, edges, mesh.vertices, mean_distance, params, mesh.length_unit, N - 1,
                                seq.keys[-1])
    rigid_labels = None
    if refine_on:
        report(progress, 0, 1, "whole-sequence stage")
        with timer("sequence_refine"):
            rigid_labels = refine_over_sequence(state, read, N, mesh.faces, edges, loop, mesh.mass, min_mass,
                                                shown_noise)
        report(progress, 1, 1, "whole-sequence stage")
    # per-window merges are decided on the clusters the rigid fits gave (their
    # boundaries are the ones the motions fit; the skinning assignment's and the
    # surface refinement's clusters are less rigid, so union/parts ratios shrink
    # and parts merged early: the re-meshed figure's last window), then applied
    decide_on = rigid_labels
    if surface_refine is not None:
        decide_on = state.labels.copy() if decide_on is None else decide_on
        _apply_surface_refine(state, surface_refine, N, timer)
    if params.num_clusters is not None and (refine_on or surface_refine is not None):
        with timer("num_clusters"):
            mean_distance = mesh.distance_scale * distance_sum / max(N - 1, 1)
            force_cluster_count(state, edges, mesh.vertices, mean_distance, params, mesh.length_unit, N - 1,
                                seq.keys[-1])
    if merge_tv:
        report(progress, 0, 1, "window merges")
        with timer("window_merge"):
            labels_out, motions_out = merge_per_window(state, read, N, edges, params, seq.keys, decide_on)
        report(progress, 1, 1, "window merges")
        return labels_out, motions_out, None, None
    report(progress, 0, 1, "cluster motions")
    with timer("global_motion"):
        global_ids, global_T, motions_out = global_motions(read, N, state.labels)
    report(progress, 1, 1, "cluster motions")
    return [state.labels.astype(np.int32)] * N, motions_out, global_ids, global_T


def _apply_surface_refine(state: ClusterState, surface_refine: Callable[[np.ndarray], np.ndarray], N: int,
                        timer: Timer) -> None:
    """``state.labels`` refined by ``surface_refine``, with a ``refine`` event when any
    vertex moved."""
    with timer("surface_refine"):
        refined = surface_refine(state.labels)
    moved = int((refined != state.labels).sum())
    if moved:
        state.events.append({"frame": N - 1, "key": "", "type": "refine", "moved": moved,
                             "reason": "surface"})
    state.labels = refined


def resolve_length_unit(params: Params, bbox_diagonal: float, mean_edge: float) -> float:
    """The length that divides translations in motion distances (see Params.length_unit)."""
    unit = params.length_unit
    if unit == "auto":
        unit = "edge" if params.distance == "residual" else "bbox"
    return bbox_diagonal if unit == "bbox" else mean_edge


class WindowDistances:
    """Per-edge motion distances of the window starting at frame k (Params.motion).

    ``cumulative`` fits every one-ring from frame k to each later window frame;
    ``incremental`` fits consecutive frames only and keeps each pair's distances until
    the window slides past it, so each frame costs one fit per vertex.
    """

    def __init__(self, topology, edges: np.ndarray, params: Params, length_unit: float):
        self.topology, self.edges, self.params, self.unit = topology, edges, params, length_unit
        self.pairs: Dict[int, np.ndarray] = {}  # m -> distances of the pair (m, m+1)

    def _pair(self, frames: List[np.ndarray], first: int, m: int) -> np.ndarray:
        if m not in self.pairs:
            a, b = frames[m - first], frames[m - first + 1]
            self.pairs[m] = _core.window_edge_distances(self.topology, a, b, self.edges,
                                                        self.params.distance, self.unit, True)
        return self.pairs[m]

    def window_distances(self, k: int, window, edge_index: Optional[np.ndarray] = None) -> np.ndarray:
        """The window's distances of the edges ``edge_index`` (None: every edge)."""
        frames = list(window)
        if self.params.motion == "cumulative":
            targets = np.concatenate(frames[1:], axis=0)
            edges = self.edges if edge_index is None else self.edges[edge_index]
            return _core.window_edge_distances(self.topology, frames[0], targets, edges,
                                               self.params.distance, self.unit, True)
        full = self._incremental(k, frames)  # its pairs serve the next windows too: every edge
        return full if edge_index is None else full[edge_index]

    def _incremental(self, k: int, frames: List[np.ndarray]) -> np.ndarray:
        for old in [m for m in self.pairs if m < k]:
            del self.pairs[old]
        total = np.zeros(len(self.edges))
        pairs = len(frames) - 1
        for m in range(k, k + pairs):
            total += self._pair(frames, k, m)
        # Same scale as the cumulative distance for a steady motion (relative motion
        # growing like j over the window: sum of j^2 against `pairs` equal steps), so
        # eps and the thresholds keep their meaning in both modes.
        return total * (sum(j * j for j in range(1, pairs + 1)) / pairs)


def segment_step(ctx: FrameContext, state: ClusterState, params: Params, timer: Optional[Timer] = None) -> None:
    """One frame's segmentation: merge (time-varying mode), refine, boundary reassignment.

    Shared by the dynamic loop here and the unconstrained loop; ``state.labels`` must
    hold frame k's labels (carried or transferred from frame k-1) on entry.
    """
    timer = timer or Timer()
    if params.mode == "time-varying":
        with timer("merge"):
            merge(ctx, state, params)
    with timer("refine"):
        refine(ctx, state, params)
    if params.boundary == "motion":
        with timer("boundary"):
            reassign_boundary(ctx, state, params)


def frame_context(frame: int, key: str, reference: np.ndarray, targets: np.ndarray, edges: np.ndarray,
                  distances: np.ndarray, params: Params, length_unit: float,
                  mass: np.ndarray, scale: float) -> FrameContext:
    """Build a FrameContext from one window's motion distances (an array, or a callable
    that computes them when a split first needs them); ``mass``: every vertex's share of
    the frame's surface area (canonical units, so residual tolerances are fractions of
    the square root of the area); ``scale``: the distances' factor in the weights."""
    return FrameContext(frame, key, reference, targets, edges, distances, None, length_unit, 1.0,
                        params.min_cluster_size * float(mass.sum()), params.eps, mass, scale)


def _in_memory(seq: MeshSequence) -> bool:
    while isinstance(seq, (Subsequence, CanonicalSequence)):
        seq = seq.parent if isinstance(seq, Subsequence) else seq.base
    return isinstance(seq, ArraySequence)
