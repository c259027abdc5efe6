"""The frame loop: windows of frames -> motion distances -> merge/refine -> next frame.

Dynamic meshes (one vertex count and face list for every frame) carry labels to the
next frame by identity. Unconstrained sequences go through vertex matching
(``rigidseg.unconstrained``).
"""
from __future__ import annotations

import time
from collections import deque
from contextlib import contextmanager
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

from . import _core
from .canonical import CanonicalSequence, Similarity, moment_diagonal, vertex_masses
from .clustering import (ClusterState, FrameContext, apply_split, cluster_adjacency, dense_labels,
                         merge, reassign_boundary, refine, spectral_split)
from .errors import InputError
from .io import MeshSequence, load_sequence
from .params import Params
from .progress import note, report
from .segmentation import FrameMotion, LabelStore, Segmentation
from .spill import TempSpill

ProgressCallback = Callable[[int, int], None]


class ConnectivityChanged(Exception):
    """Raised inside the dynamic loop when a frame's connectivity differs from frame 0."""

    def __init__(self, frame: int, where: str, why: str):
        super().__init__(f"{where}: {why}")
        self.frame, self.where, self.why = frame, where, why


class Timer:
    """Accumulates seconds per named stage. Stages may nest (deferred motion distances
    run inside refine or merge); a nested stage's time counts for it alone, so the
    stages add up to the wall time."""

    def __init__(self):
        self.seconds: Dict[str, float] = {}
        self._stack: List[List] = []  # [stage, start] of the running stages

    @contextmanager
    def __call__(self, stage: str):
        now = time.perf_counter()
        if self._stack:  # pause the enclosing stage
            outer = self._stack[-1]
            self.seconds[outer[0]] = self.seconds.get(outer[0], 0.0) + now - outer[1]
        self._stack.append([stage, now])
        try:
            yield
        finally:
            end = time.perf_counter()
            name, start = self._stack.pop()
            self.seconds[name] = self.seconds.get(name, 0.0) + end - start
            if self._stack:
                self._stack[-1][1] = end  # resume the enclosing stage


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


def segment(
    source,
    mode: Optional[str] = None,
    params: Optional[Params] = None,
    progress: Optional[ProgressCallback] = None,
    faces: Optional[np.ndarray] = None,
    matches=None,
    displacements=None,
    executor=None,
    match_options=None,
    **overrides,
) -> Segmentation:
    """Segment a mesh sequence into rigidly moving parts.

    Parameters
    ----------
    source : MeshSequence, path, (frames, V, 3) array or list of (V, F)
        The input, as accepted by :func:`rigidseg.load_sequence` (named ``source`` so
        that ``sequence="unconstrained"`` can be passed like any other parameter).
    mode : {"time-varying", "global"}, optional
        Shortcut for ``params.mode``.
    params : Params, optional
        Parameters; defaults to ``Params()``.
    progress : callable(done, total[, stage]), optional
        Called after each frame, and with the stage named around the later stages when
        it takes a third argument (:mod:`rigidseg.progress`).
    faces : (F, 3) array, optional
        Faces, when ``source`` is a vertex array.
    matches : path or list of PairMatch, optional
        Unconstrained sequences: precomputed matches (``rigidseg match`` writes
        ``DIR/matches.npz``) instead of the registration; implies an unconstrained run.
    displacements : path or list of arrays, optional
        Unconstrained sequences: external displacements (``disp_k`` of frame k towards
        k+1) instead of the registration; implies an unconstrained run.
    executor : concurrent.futures.Executor, optional
        Runs the registrations of an unconstrained sequence (default: a local thread
        pool), e.g. a Dask ``client.get_executor()``.
    match_options : rigidseg.matching.MatchOptions, optional
        Options of the registration of an unconstrained sequence (default: the
        ``match_*`` fields of the parameters, ``MatchOptions.from_params``).
    **overrides
        Any :class:`Params` field, e.g. ``window=7``, and ``preset="paper"`` to start from
        a preset (:meth:`Params.preset`) instead of the defaults.

    Returns
    -------
    Segmentation

    Examples
    --------
    >>> import rigidseg
    >>> from rigidseg.synthetic import two_boxes
    >>> V, F, parts = two_boxes()
    >>> seg = rigidseg.segment(V, faces=F, mode="global")
    >>> seg.num_clusters[0]
    2
    """
    from threadpoolctl import threadpool_limits

    # the C++ kernels use the cores (OpenMP); NumPy's BLAS threads on top of them only wait
    with threadpool_limits(limits=1, user_api="blas"):
        return _segment(source, mode, params, progress, faces, matches, displacements, executor, match_options,
                        overrides)


def _segment(source, mode, params, progress, faces, matches, displacements, executor, match_options,
             overrides) -> Segmentation:
    params = _checked_params(params, mode, overrides)
    if match_options is None:  # the registration's options are Params' match_* fields
        from .matching import MatchOptions

        match_options = MatchOptions.from_params(params)
    seq = load_sequence(source, faces=faces, frames=params.frames)
    _check_input(seq, params, matches, displacements)
    # every stage runs in the canonical frame (centred, unit area): no threshold sees units or placement
    seq = CanonicalSequence(seq)
    similarity = seq.similarity
    matching = {"matches": matches, "displacements": displacements, "executor": executor,
                "match_options": match_options, "similarity": similarity}
    if matches is not None or displacements is not None:
        if params.sequence == "dynamic":
            raise InputError("matches and displacements are for unconstrained sequences "
                             "(use --sequence unconstrained or auto)")
        return _in_input_units(_unconstrained(seq, params, progress, reason=None, **matching), similarity)
    if params.sequence == "unconstrained":
        return _in_input_units(_unconstrained(seq, params, progress, reason=None, **matching), similarity)
    try:
        result = _segment_dynamic(seq, params.resolve("dynamic"), progress, retry=True)
        result.params = params
    except ConnectivityChanged as change:
        if params.sequence == "dynamic":
            raise InputError(
                f"{change.where}: {change.why}; a dynamic sequence needs the first frame's vertex count "
                "and faces in every frame (use --sequence unconstrained or auto)"
            ) from None
        _refuse_corrupt_frame(seq, change)
        note(f"treating the input as an unconstrained sequence: {change.where}: {change.why} "
             "(sequence='auto'; give --sequence unconstrained to say so, or dynamic to make it an error)")
        result = _unconstrained(seq, params, progress, reason=change, **matching)
    return _in_input_units(_check_cluster_count(result, params), similarity)


def _in_input_units(seg: Segmentation, similarity: Similarity) -> Segmentation:
    """The result's motions and residuals mapped from the canonical frame to the input's."""
    for m in seg.motions:
        m.to_next = similarity.transforms_to_input(m.to_next)
        m.residual = similarity.lengths_to_input(m.residual)
    seg.global_transforms = similarity.transforms_to_input(seg.global_transforms)
    return seg


def _checked_params(params, mode: Optional[str], overrides: dict) -> Params:
    """The run's parameters: ``params`` (a Params or any mapping) with ``mode`` and the
    keyword overrides; an unknown keyword is named with the nearest parameter name."""
    import dataclasses
    import difflib
    from collections.abc import Mapping

    names = [f.name for f in dataclasses.fields(Params)]
    preset = overrides.pop("preset", None)
    if preset is not None:  # a named set of values (Params.preset), under params and the keywords
        if params is not None:
            raise InputError("give either params= or preset=, not both")
        params = Params.preset(preset)
    for key in overrides:
        if key not in names:
            near = difflib.get_close_matches(key, names, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise InputError(f"segment() got an unknown parameter {key!r}{hint} "
                             "(the parameters are the fields of rigidseg.Params)")
    if params is None:
        params = Params()
    elif isinstance(params, Mapping):
        params = Params.from_dict(params)
    elif not isinstance(params, Params):
        raise InputError(f"params must be a rigidseg.Params or a mapping, got {type(params).__name__}")
    if mode is not None:
        overrides["mode"] = mode
    return params.replace(**overrides) if overrides else params.validate()


def _check_input(seq: MeshSequence, params: Params, matches, displacements) -> None:
    """What can be checked before the computation: the frame count against the window,
    the matches/displacements archives, and ``num_clusters`` against frame 0."""
    if len(seq) < 2:
        raise InputError(f"{seq.source}: a sequence needs at least 2 frames, it has {len(seq)}")
    if params.window > len(seq):
        for i in range(len(seq)):  # a broken frame is the better message
            seq.read(i)
        raise InputError(f"{seq.source}: window {params.window} is longer than the sequence's {len(seq)} frames; "
                         f"give --window {len(seq)} or less (Python: window={len(seq)})")
    from pathlib import Path

    from .matching import MATCHES_FILE, check_archive

    for value, prefixes in ((matches, ("registered_", "forward_", "backward_")), (displacements, ("disp_",))):
        if isinstance(value, (str, Path)):
            path = Path(value)
            path = path / MATCHES_FILE if value is matches and path.is_dir() else path
            if path.is_file():  # a missing file is named by its loader
                check_archive(path, prefixes)
    if params.num_clusters is not None:
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        _, f = seq.read(0)
        used = np.unique(f)
        K = params.num_clusters
        if K > len(used):
            raise InputError(f"num_clusters {K}: {seq.describe(0)} has {len(used)} vertices on faces, so at most "
                             f"{len(used)} clusters")
        e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]]])
        graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(int(f.max()) + 1,) * 2)
        pieces = connected_components(graph, directed=False)[1][used]
        if K < len(np.unique(pieces)):
            raise InputError(f"num_clusters {K}: {seq.describe(0)} has {len(np.unique(pieces))} separate pieces, "
                             "each at least one cluster")


def _check_cluster_count(seg: Segmentation, params: Params) -> Segmentation:
    """``num_clusters`` promises exactly K clusters: a dynamic result with another count
    (the mesh's clusters could not be split or merged further) is an error, not a result."""
    K = params.num_clusters
    if K is None or seg.sequence != "dynamic" or set(seg.num_clusters) == {K}:
        return seg
    got = max(seg.num_clusters)
    why = "no cluster could be split further" if got < K else "the remaining clusters cannot merge"
    raise InputError(f"num_clusters {K}: this mesh gave {got} clusters ({why}); ask for {got}")


def _refuse_corrupt_frame(seq: MeshSequence, change: ConnectivityChanged) -> None:
    """``sequence="auto"`` switches to unconstrained when frames differ, but not to hide a
    corrupt frame: when all frames share one connectivity but a few (at most a tenth,
    at least one) that each differ in their own way, the first of those is an error. A
    second connectivity shared by several frames (a topology change) still switches."""
    import hashlib
    from collections import Counter

    signatures = [(v.shape[0], f.shape[0], hashlib.sha1(f.tobytes()).hexdigest()) for v, f in seq.iter_frames()]
    counts = Counter(signatures)
    common, count = counts.most_common(1)[0]
    odd = [i for i, s in enumerate(signatures) if s != common]
    if count < 2 or not odd or len(odd) > max(1, len(signatures) // 10) or any(counts[signatures[i]] > 1 for i in odd):
        return
    odd = odd[0]
    n, m, _ = signatures[odd]
    what = f"{n} vertices" if n != common[0] else f"{m} faces" if m != common[1] else "other faces"
    raise InputError(f"{seq.describe(odd)}: has {what}, while {count} of the {len(seq)} frames have {common[0]} "
                     f"vertices and {common[1]} faces: a corrupt frame? (for frames that differ on purpose, "
                     "use --sequence unconstrained)")


def _unconstrained(seq: MeshSequence, params: Params, progress, reason, **matching) -> Segmentation:
    try:
        from .unconstrained import segment_unconstrained
    except ImportError:
        where = f" ({reason.where}: {reason.why})" if reason is not None else ""
        raise InputError(
            f"{seq.source}: unconstrained mesh sequences (each frame its own connectivity){where} "
            "are not supported by this version of rigidseg"
        ) from None
    return segment_unconstrained(seq, params, progress, **matching)


def _segment_dynamic(seq: MeshSequence, params: Params, progress: Optional[ProgressCallback],
                     surface_refine: Optional[Callable[[np.ndarray], np.ndarray]] = None,
                     retry: bool = False) -> Segmentation:
    """The dynamic pipeline. ``surface_refine`` (unconstrained ``track`` only) refines the
    sequence-wide labels after the whole-sequence stage, before the per-window merges.

    ``retry`` (dynamic meshes): a result of one cluster per connected component (nothing
    split) that a window found moving non-rigidly (a spectral split was tried on it at a
    residual over ``rigid_tolerance`` and left it whole: ``ClusterState.confirmed``) is
    segmented again at ``retry_eigengap_threshold``, and that result is kept if it has
    more clusters: a mesh whose windows never reach the eigengap threshold is split
    then; a rigid mesh is not retried."""
    timer = Timer()
    N, w = len(seq), params.window
    frames = seq.iter_frames(prefetch=w + 1)

    with timer("read"):
        V0, F0 = next(frames)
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
    state = ClusterState.from_components(edges, n)
    components = int(np.unique(state.labels[state.labels >= 0]).size)
    mass = vertex_masses(V0, F0)  # sizes are shares of the surface, not vertex counts
    min_mass = params.min_cluster_size * float(mass.sum())
    # time-varying by merging the global clusters per window: the frame loop runs as in
    # global mode, then each frame's labels are its window's merges (_merge_per_window)
    merge_tv = params.mode == "time-varying" and params.time_varying_method == "global-merge"
    is_global = params.mode == "global" or merge_tv
    loop = params.replace(mode="global") if merge_tv else params  # what the frame loop runs
    cache = FrameCache(n) if is_global and not _in_memory(seq) else None

    def take(i: int) -> np.ndarray:
        with timer("read"):
            V, F = (V0, F0) if i == 0 else next(frames)
        if V.shape[0] != n:
            raise ConnectivityChanged(i, seq.describe(i), f"has {V.shape[0]} vertices, the first frame has {n}")
        if F.shape != F0.shape or not np.array_equal(F, F0):
            raise ConnectivityChanged(i, seq.describe(i), "its faces differ from the first frame's")
        if cache is not None:
            cache.append(V)
        return V

    motion_field = WindowDistances(topology, edges, params, length_unit)
    window: deque = deque()
    read_next = 0
    labels_out = LabelStore()  # a long sequence's labels stay on disk, not in memory
    motions_out: List[FrameMotion] = []
    distance_sum = np.zeros(len(edges))
    try:
        for k in range(N):
            while read_next < min(k + w, N):
                window.append(take(read_next))
                read_next += 1
            if len(window) >= 2:
                ref = window[0]
                targets = np.concatenate(list(window)[1:], axis=0)
                snapshot = tuple(window)

                def distances(k=k, snapshot=snapshot):
                    with timer("motion"):
                        return motion_field.window_distances(k, snapshot)

                if params.num_clusters is not None:  # the sequence-wide sum needs every frame
                    d = distances()
                    distance_sum += d
                else:
                    d = distances  # deferred: computed only if a cluster is re-split
                ctx = frame_context(k, seq.keys[k], ref, targets, edges, d, loop, length_unit, mass)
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

        global_ids = global_T = None
        if is_global:
            read = (lambda i: seq.read(i)[0]) if cache is None else cache.read
            refine_on = (params.sequence_refine != "none" or params.sequence_split_gain > 0
                         or (params.sequence_merge_gain or 0) > 0
                         or params.sequence_assign != "rigid")
            if params.num_clusters is not None:
                # K first (merge/split), then the whole-sequence refinement of the new
                # boundaries, which may absorb a piece of a forced split: K once more.
                with timer("num_clusters"):
                    _force_cluster_count(state, edges, V0, distance_sum / max(N - 1, 1), params,
                                         length_unit, N - 1, seq.keys[-1])
            rigid_labels = None
            if refine_on:
                report(progress, 0, 1, "whole-sequence stage")
                with timer("sequence_refine"):
                    rigid_labels = _refine_over_sequence(state, read, N, F0, edges, loop, mass, min_mass)
                report(progress, 1, 1, "whole-sequence stage")
            # per-window merges are decided on the clusters the rigid fits gave (their
            # boundaries are the ones the motions fit; the skinning assignment's and the
            # surface refinement's clusters are less rigid, so union/parts ratios shrink
            # and parts merged early: the re-meshed figure's last window), then applied
            decide_on = rigid_labels
            if surface_refine is not None:
                decide_on = state.labels.copy() if decide_on is None else decide_on
                with timer("surface_refine"):
                    refined = surface_refine(state.labels)
                moved = int((refined != state.labels).sum())
                if moved:
                    state.events.append({"frame": N - 1, "key": "", "type": "refine", "moved": moved,
                                         "reason": "surface"})
                state.labels = refined
            if params.num_clusters is not None and (refine_on or surface_refine is not None):
                with timer("num_clusters"):
                    _force_cluster_count(state, edges, V0, distance_sum / max(N - 1, 1), params,
                                         length_unit, N - 1, seq.keys[-1])
            if merge_tv:
                report(progress, 0, 1, "window merges")
                with timer("window_merge"):
                    labels_out, motions_out = _merge_per_window(state, read, N, edges, params,
                                                                seq.keys, decide_on)
                report(progress, 1, 1, "window merges")
            else:
                report(progress, 0, 1, "cluster motions")
                with timer("global_motion"):
                    global_ids, global_T, motions_out = _global_motions(read, N, state.labels)
                report(progress, 1, 1, "cluster motions")
                labels_out = [state.labels.astype(np.int32)] * N
    finally:
        frames.close()  # stop the read-ahead thread (OpenMesh reads must not overlap the fallback's)
        if cache is not None:
            cache.close()

    from . import __version__

    result = Segmentation(
        keys=list(seq.keys), labels=labels_out, num_clusters=[int(len(np.unique(l[l >= 0]))) for l in labels_out],
        motions=motions_out, events=state.events, params=params, mode=params.mode, sequence="dynamic",
        source=seq.source, global_cluster_ids=global_ids, global_transforms=global_T,
        timings=timer.seconds, version=__version__,
    )
    moved_non_rigidly = any(r > params.rigid_tolerance for r in state.confirmed.values())
    # nothing was split: one cluster per connected component at most (a stray island of
    # the mesh must not count as a part found)
    unsplit = max(result.num_clusters) <= components
    if retry and params.retry_eigengap_threshold > 0 and unsplit and moved_non_rigidly:
        again = _segment_dynamic(seq, params.replace(eigengap_threshold=params.retry_eigengap_threshold), None)
        if max(again.num_clusters) > max(result.num_clusters):
            again.params = params
            again.events.insert(0, {"frame": 0, "key": seq.keys[0], "type": "retry", "reason": "nothing split, not rigid",
                                    "eigengap_threshold": params.retry_eigengap_threshold})
            return again
    return result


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

    def window_distances(self, k: int, window) -> np.ndarray:
        frames = list(window)
        if self.params.motion == "cumulative":
            targets = np.concatenate(frames[1:], axis=0)
            return _core.window_edge_distances(self.topology, frames[0], targets, self.edges,
                                               self.params.distance, self.unit, True)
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
                  mass: np.ndarray) -> FrameContext:
    """Build a FrameContext from one window's motion distances (an array, or a callable
    that computes them when a split first needs them); ``mass``: every vertex's share of
    the frame's surface area (canonical units, so residual tolerances are fractions of
    the square root of the area)."""
    return FrameContext(frame, key, reference, targets, edges, distances, None, length_unit, 1.0,
                        params.min_cluster_size * float(mass.sum()), params.eps, mass)


def _in_memory(seq: MeshSequence) -> bool:
    from .io import ArraySequence, _Subsequence

    while isinstance(seq, (_Subsequence, CanonicalSequence)):
        seq = seq.parent if isinstance(seq, _Subsequence) else seq.base
    return isinstance(seq, ArraySequence)


def frame_motion(ref: np.ndarray, nxt: np.ndarray, labels: np.ndarray) -> FrameMotion:
    """Each cluster's rigid transform from ``ref`` to ``nxt`` (the next frame's positions
    of the same vertices) and its residual error."""
    ids, dense = dense_labels(labels)
    T, _, mean = _core.fit_cluster_motions(ref, np.ascontiguousarray(nxt), dense, len(ids))
    return FrameMotion(cluster_ids=ids, to_next=T[:, 0], residual=mean[:, 0])


def _global_motions(read, N: int, labels: np.ndarray):
    """Second pass of global mode: each cluster's transform from frame 0 to every frame,
    and per frame its transform to the next frame with the residual."""
    ids, dense = dense_labels(labels)
    V0 = np.array(read(0))
    T0 = np.empty((len(ids), N, 4, 4))
    motions: List[FrameMotion] = []
    prev = V0
    T0[:, 0] = np.eye(4)
    for f in range(1, N):
        Vf = np.array(read(f))
        T, _, _ = _core.fit_cluster_motions(V0, Vf, dense, len(ids))
        T0[:, f] = T[:, 0]
        step, _, mean = _core.fit_cluster_motions(prev, Vf, dense, len(ids))
        motions.append(FrameMotion(cluster_ids=ids, to_next=step[:, 0], residual=mean[:, 0]))
        prev = Vf
    motions.append(FrameMotion(cluster_ids=ids))
    return ids, T0, motions


def _merge_per_window(state: ClusterState, read, N: int, edges: np.ndarray, params: Params,
                      keys, decide_on: Optional[np.ndarray] = None
                      ) -> Tuple[List[np.ndarray], List[FrameMotion]]:
    """Time-varying labels from the global clusters: in each frame's window (k .. k+w-1)
    the clusters that do not move against each other merge (``rigidseg.window_merge.
    merge_static``), the windows' groupings are made coherent in time
    (``rigidseg.temporal.smooth_groupings``, ``Params.switch_cost``), and the last frame
    keeps the previous frame's labels. Events record where the grouping changes: a merge
    when two clusters start moving together, a split when they stop.

    ``decide_on``: the labels whose motions decide the merges (default: the clusters
    themselves). Clusters after the skinning assignment, and surface-refined clusters of
    an unconstrained sequence, are merged as the rigid-fit clusters before them are:
    those are the boundaries the motions fit."""
    from .temporal import smooth_groupings
    from .window_merge import merge_static

    w = params.window
    soft_ratio = params.window_merge_soft_ratio
    base = state.labels.copy()
    decide = base if decide_on is None else np.asarray(decide_on, dtype=np.int64)
    global_ids = np.union1d(dense_labels(decide)[0], dense_labels(base)[0])
    owners: List[Dict[int, int]] = []
    window: deque = deque()
    nxt = 0
    for k in range(N - 1):  # the last frame has no later frame in its window
        while nxt < min(k + w, N):
            window.append(np.array(read(nxt)))
            nxt += 1
        targets = np.concatenate(list(window)[1:], axis=0)
        _, merges = merge_static(window[0], targets, decide, edges, params.window_merge_ratio,
                                 params.window_merge_tolerance, 1.0,
                                 bridges=params.window_merge_bridges,
                                 soft_ratio=soft_ratio, gate=params.window_merge_gate)
        owner = {int(c): int(c) for c in global_ids}  # global cluster -> this frame's cluster
        for keep, gone in merges:
            for c, o in owner.items():
                if o == gone:
                    owner[c] = keep
        owners.append(owner)
        window.popleft()
    sizes = {int(c): float((base == c).sum()) for c in global_ids}
    owners = smooth_groupings(owners, sizes, params.switch_cost)
    labels_out = LabelStore()
    motions_out: List[FrameMotion] = []
    previous: Dict[int, int] = {}
    current = np.array(read(0))
    for k in range(N):
        if k < N - 1:
            owner = owners[k]
            labels = base.copy()
            for c, o in owner.items():
                if o != c:
                    labels[base == c] = o
            for gone, keep in owner.items():
                if gone != keep and previous.get(gone, gone) != keep:
                    state.events.append({"frame": k, "key": keys[k], "type": "merge", "cluster": keep,
                                         "with": gone, "reason": "static"})
                if k > 0 and gone == keep and previous.get(gone, gone) != gone:
                    state.events.append({"frame": k, "key": keys[k], "type": "split",
                                         "cluster": previous[gone], "into": [previous[gone], gone],
                                         "reason": "moving"})
            previous = owner
            following = np.array(read(k + 1))
            motions_out.append(frame_motion(current, following, labels))
            current = following
        else:
            labels = labels_out[len(labels_out) - 1].astype(np.int64)
            motions_out.append(FrameMotion(cluster_ids=dense_labels(labels)[0]))
        labels_out.append(labels.astype(np.int32))
    return labels_out, motions_out


def _refine_over_sequence(state: ClusterState, read, N: int, faces: np.ndarray, edges: np.ndarray,
                          params: Params, mass: np.ndarray, min_mass: float) -> Optional[np.ndarray]:
    """Global mode's whole-sequence stage (``rigidseg.sequence``), on at most
    ``sequence_refine_frames`` evenly spaced frames: small clusters absorbed, clusters
    split where a cut divides their rigid cost by ``sequence_split_gain``, adjacent
    clusters merged while one motion explains each within ``sequence_merge_gain``, then
    the boundary refinement against the clusters' motions (``rigidseg.boundary``)."""
    from .boundary import refine_labels
    from .sequence import absorb_small, merge_by_fit, split_by_gain

    count = min(N, params.sequence_refine_frames)
    picks = np.unique(np.round(np.linspace(0, N - 1, count)).astype(int))
    frames = np.stack([np.array(read(int(i))) for i in picks])
    valid = state.labels >= 0
    # the stage works on the labelled vertices (those on a face) only
    sub = frames[:, valid]
    remap = np.full(valid.size, -1, dtype=np.int64)
    remap[valid] = np.arange(int(valid.sum()))
    inner = edges[valid[edges[:, 0]] & valid[edges[:, 1]]]
    sub_edges = remap[inner]
    labels = state.labels[valid].copy()
    sub_mass = mass[valid]

    def log(event: dict) -> None:
        state.events.append({"frame": N - 1, "key": "", **event})

    def new_id() -> int:
        state.next_id += 1
        return state.next_id - 1

    def refine(labels: np.ndarray, swaps: int) -> np.ndarray:
        if params.sequence_refine == "none":
            return labels
        refined = refine_labels(sub, faces, labels, method=params.sequence_refine, reference=0,
                                edges=sub_edges, swaps=swaps if params.sequence_refine == "graphcut" else 0,
                                converged=params.sequence_refine_converged)
        moved = int((refined != labels).sum())
        if moved:
            log({"type": "refine", "moved": moved})
        return refined

    # Refine first: the split test needs clean boundaries (a ragged boundary leaves
    # vertices of the neighbour inside, and no cut of the cluster is then near rigid).
    labels = absorb_small(sub, refine(labels, swaps=10), sub_edges, min_mass, log, sub_mass)
    changed = labels
    if params.sequence_split_gain > 0:
        changed = split_by_gain(sub, changed, sub_edges, min_mass, params.sequence_split_gain,
                                new_id, log, sub_mass)
    merge_gain = params.sequence_merge_gain
    if merge_gain > 0:
        changed = merge_by_fit(sub, changed, sub_edges, merge_gain, log)
    if not np.array_equal(changed, labels):
        labels = absorb_small(sub, refine(changed, swaps=0), sub_edges, min_mass, log, sub_mass)
    rigid_labels = None
    if params.sequence_assign == "skinning":
        from .skin_assignment import skinning_labels

        rigid_labels = state.labels.copy()
        rigid_labels[valid] = labels

        ids, dense = dense_labels(labels)
        assigned = ids[skinning_labels(sub, dense, sub_edges)]
        moved = int((assigned != labels).sum())
        if moved:
            log({"type": "refine", "moved": moved, "reason": "skinning"})
        labels = absorb_small(sub, assigned, sub_edges, min_mass, log, sub_mass)
    state.labels = state.labels.copy()
    state.labels[valid] = labels
    return rigid_labels


def _force_cluster_count(state: ClusterState, edges: np.ndarray, V0: np.ndarray, mean_distance: np.ndarray,
                         params: Params, length_unit: float, frame: int, key: str) -> bool:
    """Global mode with ``num_clusters``: merge or split until exactly K clusters.
    Returns whether anything changed.

    Uses the per-edge motion distances averaged over the whole sequence: merging joins
    the adjacent pair with the smallest mean distance across their shared edges;
    splitting cuts the cluster with the most internal motion disagreement in two.
    """
    K = params.num_clusters
    events_before = len(state.events)
    weights = 1.0 / (mean_distance + params.eps)
    ctx = FrameContext(frame, key, V0, V0, edges, mean_distance, weights, length_unit, 1.0, 3.0, params.eps)
    failed = set()
    forced = params.replace(cut_contrast=0.0)
    while True:
        ids, dense = dense_labels(state.labels)
        C = len(ids)
        if C == K:
            return len(state.events) > events_before
        if C > K:
            pairs, _, counts, (inv, idx) = cluster_adjacency(dense, edges, V0, C)
            if len(pairs) == 0:
                return len(state.events) > events_before  # disconnected components cannot merge
            mean_d = np.bincount(inv, weights=mean_distance[idx], minlength=len(pairs)) / counts
            p = int(np.argmin(mean_d))
            a, b = int(ids[pairs[p, 0]]), int(ids[pairs[p, 1]])
            sa, sb = int((state.labels == a).sum()), int((state.labels == b).sum())
            keep, gone = (a, b) if sa >= sb else (b, a)
            state.labels[state.labels == gone] = keep
            state.events.append({"frame": frame, "key": key, "type": "merge", "cluster": keep, "with": gone,
                                 "reason": "num_clusters"})
            continue
        inside = dense[edges[:, 0]] == dense[edges[:, 1]]
        disagreement = np.bincount(dense[edges[inside, 0]], weights=mean_distance[inside], minlength=C)
        order = [int(i) for i in np.argsort(-disagreement, kind="stable") if int(ids[i]) not in failed]
        if not order:
            return len(state.events) > events_before
        cid = int(ids[order[0]])
        # A requested count overrides the "is this a motion discontinuity" test.
        result, vertices = spectral_split(ctx, state.labels == cid, forced, num_clusters=2)
        if result["num_pieces"] < 2:
            failed.add(cid)
            continue
        apply_split(state, cid, vertices, result, frame, key)
