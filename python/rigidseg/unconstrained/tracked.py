"""Unconstrained sequences segmented on tracked trajectories (``unconstrained_method = "track"``).

The paper (Sections 4-5) segments an unconstrained sequence frame by frame: each frame's
clusters are refined with the motion of its own window, then carried to the next frame
through the nearest-vertex maps (:mod:`rigidseg.unconstrained`, ``"transfer"``). Every
decision then sees only w-1 registrations, and a registration smooths the motion at
articulations (its rigidity term), so the windows' motion distances are weak and noisy.

This method instead follows frame 0's vertices through the whole sequence, by chaining
every registration as the window chain of :func:`rigidseg.unconstrained.matching.window_positions`
does: frame 0's vertices go to frame 1 by the registration of pair 0, then each tracked
point moves with the registration of pair k interpolated at it
(:func:`rigidseg.unconstrained.matching.transport_affine`). Frames are tracked when the dynamic loop
reads them (in its read-ahead thread), so the registrations running ahead in the
executor overlap the segmentation. The tracked points form a dynamic mesh
(frame 0's connectivity in every frame), which the dynamic pipeline segments with all its
stages: the frame loop, the whole-sequence split and refinement (global mode), and the
per-window merges (time-varying mode). Each frame's labels then come from the tracked
points near its vertices, through the same transfer as the paper's
(:func:`rigidseg.unconstrained.transfer.carry_labels`: the map tracked points -> nearest vertex of
frame k first, then each unlabelled vertex of frame k from its nearest tracked point; a
cluster that lands on two components of frame k is split there).

With ``unconstrained_tracking = "template"`` (default), each frame's chained positions
are only a start: frame 0's mesh is laid onto the frame's surface from them
(:func:`lay_template`), so the tracking errors do not add up along the chain.

Trade-offs (``bench/bench_unconstrained.py``): chained alone (``"chain"``), tracking
errors add up, so labels near boundaries degrade in late frames of long sequences;
laying the template costs one registration level per frame; the tracked positions take
``frames x V_0 x 24`` bytes (72 MB for 200 frames of 15k vertices), in a memory-mapped
temporary file. Frame 0 defines the vertices that are tracked: a part missing from frame
0 gets labels only from the transfer (a ``new`` cluster where no tracked point lands).
"""
from __future__ import annotations

import dataclasses
import os
from concurrent.futures import Executor
from typing import Dict, List, Optional, Sequence

import numpy as np

from .. import _core
from .._core import __version__
from ..dynamic.clustering import ClusterState, dense_labels
from ..dynamic.loop import segment_dynamic
from ..dynamic.motions import frame_motion
from ..errors import InputError
from ..io import ArraySequence, MeshSequence
from ..params import Params
from ..progress import Timer
from ..segmentation import FrameMotion, Segmentation
from ..spill import TempSpill
from .matching import MatchOptions, transport_affine
from .transfer import FrameStore, PairSource, carry_labels, chain_global_transforms, fetch_pairs, min_vertices

__all__ = ["segment_tracked", "lay_template", "template_options"]


class _ArraySpill(TempSpill):
    """Named arrays per frame in a temporary file (np.save records)."""

    def __init__(self):
        super().__init__("rigidseg-track-")
        self.index: Dict[int, int] = {}
        self.names: Dict[int, List[str]] = {}

    def append(self, k: int, arrays: Dict[str, np.ndarray]) -> None:
        self.fh.seek(0, 2)
        self.index[k] = self.fh.tell()
        self.names[k] = list(arrays)
        for a in arrays.values():
            np.save(self.fh, np.ascontiguousarray(a), allow_pickle=False)

    def read(self, k: int) -> Dict[str, np.ndarray]:
        self.fh.seek(self.index[k])
        return {name: np.load(self.fh, allow_pickle=False) for name in self.names[k]}


class _TrackedFrames(ArraySequence):
    """Frame 0's vertices tracked through the sequence, computed as the dynamic loop reads
    them (in its read-ahead thread), so that the registrations running ahead in the
    executor overlap the segmentation. Each frame computed also spills the transfer's
    inputs (the maps tracked points <-> frame k, its edges, its registered positions).
    ``template``: the registration's options, for :func:`lay_template` (None: chained only)."""

    def __init__(self, seq: MeshSequence, store, source, spill: _ArraySpill, timer, progress,
                 surface_frames: Sequence[int] = (), template: Optional[MatchOptions] = None):
        import threading

        import tempfile

        from rigidseg.errors import InputError

        first = store.edges(0)
        self.faces = first.faces
        # the tracked positions live in a temporary file (memory-mapped): long captures
        # need frames x V_0 x 24 bytes, which the page cache holds only as far as it can
        fd, self._path = tempfile.mkstemp(prefix="rigidseg-tracked-", suffix=".f64")
        shape = (len(seq),) + first.vertices.shape
        nbytes = 8 * int(np.prod(shape))
        try:
            # the blocks are reserved now: a full disk is an error here, not a SIGBUS later
            if hasattr(os, "posix_fallocate"):
                os.posix_fallocate(fd, 0, nbytes)
        except OSError as exc:
            os.close(fd)
            os.unlink(self._path)
            raise InputError(f"{tempfile.gettempdir()}: no room for the tracked positions "
                             f"({nbytes / 2**20:.0f} MB): {exc.strerror}; set TMPDIR to a larger disk") from None
        os.close(fd)
        self.tracked = np.memmap(self._path, dtype=np.float64, mode="w+", shape=shape)
        self.tracked[0] = first.vertices
        self.done = 0  # frames whose tracked positions and records exist
        self.keys, self.source = list(seq.keys), seq.source
        self._seq, self._store, self._source, self._spill = seq, store, source, spill
        self._timer, self._progress, self._fetch = timer, progress, fetch_pairs
        self._lock = threading.Lock()
        # the surface refinement's targets (rigidseg.unconstrained.surface), built while the loop waits
        # for the registrations
        self._surface_frames = set(surface_frames)
        self.surfaces: Dict[int, object] = {}
        self._template = None if template is None else template_options(template)

    def describe(self, index: int) -> str:
        return self._seq.describe(index)

    def _advance(self) -> None:
        k, N, timer = self.done, len(self.keys), self._timer
        fr = self._store.edges(k)
        with timer("maps"):
            scatter, _, gather, _ = _core.vertex_maps(np.ascontiguousarray(self.tracked[k]), fr.vertices)
        record = {"scatter": scatter, "gather": gather, "edges": fr.edges, "on_edge": fr.on_edge,
                  "vertices": fr.vertices}
        if k < N - 1:
            pairs: Dict[int, object] = {}
            self._fetch(self._source, pairs, k, k + 1, timer)
            m = pairs[k]
            record["registered"] = m.registered
            with timer("chain"):
                chained = m.registered if k == 0 else transport_affine(
                    self.tracked[k], fr.vertices, m.registered - fr.vertices)
            if self._template is not None:
                with timer("template"):
                    nxt = self._store.get(k + 1)
                    chained = lay_template(self.tracked[0], self.faces, nxt.vertices, nxt.faces, chained,
                                           self._template)
            self.tracked[k + 1] = chained
        if k in self._surface_frames:
            from .surface import surface_frame

            with timer("surface_targets"):
                self.surfaces[k] = surface_frame(fr.vertices, fr.faces, np.asarray(self.tracked[k]))
        with timer("spill"):
            self._spill.append(k, record)
        self._store.drop_below(k + 1)
        self.done = k + 1
        if self._progress:
            self._progress(k + 1, N)

    def read(self, index: int):
        with self._lock:
            while self.done <= index:
                self._advance()
        return self.tracked[index], self.faces

    def finish(self) -> None:
        """Track (and spill) every frame the loop did not read."""
        self.read(len(self.keys) - 1)

    def close(self) -> None:
        """Delete the temporary file of the tracked positions (and drop the surfaces)."""
        self.tracked = None
        self.surfaces = {}
        try:
            os.unlink(self._path)
        except FileNotFoundError:
            pass


def template_options(options: MatchOptions):
    """The core options of :func:`lay_template`: the finest level of ``options`` only."""
    return dataclasses.replace(options, patch_radii=tuple(options.patch_radii[-1:])).to_core()


def lay_template(template_vertices: np.ndarray, template_faces: np.ndarray, target_vertices: np.ndarray,
                 target_faces: np.ndarray, start: np.ndarray, core_options) -> np.ndarray:
    """Frame 0's mesh laid onto a frame from its chained positions
    (``unconstrained_tracking = "template"``).

    The registration's finest level runs from ``start``, its rigidity term on frame 0's
    rest shape, so a tracked point's position comes from the frame's surface and not
    from the sum of every pair's error before it.

    Parameters
    ----------
    template_vertices, template_faces : ndarray, (V0, 3) float64 and (F0, 3) int
        Frame 0.
    target_vertices, target_faces : ndarray
        The frame the template is laid onto.
    start : ndarray, (V0, 3)
        The template's chained positions on that frame.
    core_options : _core.RegisterOptions
        From :func:`template_options`.

    Returns
    -------
    ndarray, (V0, 3)
        The template's positions on the frame.
    """
    return _core.register_meshes(np.ascontiguousarray(template_vertices), template_faces, target_vertices,
                                 target_faces, core_options, np.ascontiguousarray(start), None)["registered"]


#: Most frames the surface refinement aligns onto (evenly spaced after frame 0); each
#: costs one ICP and one cost evaluation per round, and more frames add nothing measurable.
SURFACE_FRAMES = 8


def surface_picks(num_frames: int, params: Params) -> List[int]:
    """The frames the surface refinement aligns onto (none unless it is on)."""
    if params.unconstrained_boundaries != "surface":
        return []
    count = min(num_frames - 1, params.sequence_refine_frames, SURFACE_FRAMES)
    if count <= 0:
        return []
    return [int(k) for k in np.unique(np.round(np.linspace(1, num_frames - 1, count)).astype(int))]


def _refine_on_surfaces(tracked: _TrackedFrames, labels: np.ndarray) -> np.ndarray:
    """``unconstrained_boundaries = "surface"``: the sequence-wide labels refined against
    the surfaces of the frames ``surface_picks`` chose (:mod:`rigidseg.unconstrained.surface`), built as
    the frames were tracked."""
    from .surface import refine_on_surfaces

    tracked.finish()  # every frame is tracked already: the loop has read them all
    frames = [tracked.surfaces[k] for k in sorted(tracked.surfaces)]
    return refine_on_surfaces(np.asarray(tracked.tracked[0]), tracked.faces, labels, frames)


def segment_tracked(seq: MeshSequence, params: Params, progress=None, *, matches=None, displacements=None,
                    executor: Optional[Executor] = None, match_options: Optional[MatchOptions] = None,
                    ahead: Optional[int] = None, similarity=None) -> Segmentation:
    """Segment an unconstrained sequence on frame 0's tracked vertices (see the module).

    Parameters are those of :func:`rigidseg.unconstrained.segment.segment_unconstrained`.

    Returns
    -------
    Segmentation
        ``sequence="unconstrained"``; ``labels[k]`` has frame k's vertex count. In global
        mode ``global_transforms`` chain each frame's cluster motions (fitted on the frame's
        own vertices and their registered positions), as with the ``transfer`` method
        (:func:`rigidseg.unconstrained.transfer.chain_global_transforms`). Fitting instead each
        cluster from frame 0 to its tracked points carries the tracking drift: on the
        re-meshed procedural figure with true displacements, parts land 0.02-0.9 mean
        edge lengths from their true place in the last frame, against 0.01-0.2 chained.
    """
    timer = Timer()
    N = len(seq)
    store = FrameStore(seq, timer, params.fit_rings)
    if not np.ptp(store.edges(0).vertices, axis=0).any():
        raise InputError(f"{seq.describe(0)}: the mesh is degenerate (all vertices coincide)")
    workers = os.cpu_count() or 1
    source = PairSource(store, matches, displacements, executor, match_options,
                         (ahead if ahead is not None else workers) + 1, similarity)
    spill = _ArraySpill()
    tracked = None
    try:
        template = None
        if params.unconstrained_tracking == "template":
            template = match_options or MatchOptions.from_params(params)
        tracked = _TrackedFrames(seq, store, source, spill, timer, progress, surface_picks(N, params), template)
        inner = params.resolve("tracked")
        surface = None
        if params.unconstrained_boundaries == "surface":
            surface = lambda labels: _refine_on_surfaces(tracked, labels)  # noqa: E731
        dyn = segment_dynamic(tracked, inner, None, surface_refine=surface)
        tracked.finish()
        source.close()
        for name, sec in dyn.timings.items():
            if name not in ("read",):  # the tracking itself is timed as maps/chain/match_wait
                timer.seconds["tracked_" + name] = sec

        next_id = 1 + max(int(np.max(l)) for l in dyn.labels)
        events = list(dyn.events)
        labels_out: List[np.ndarray] = []
        motions_out: List[FrameMotion] = []
        for k in range(N):
            r = spill.read(k)
            state = ClusterState(labels=np.asarray(dyn.labels[k], dtype=np.int64), next_id=next_id)
            with timer("transfer"):
                carry_labels(state, r["scatter"], r["gather"], r["edges"], r["on_edge"],
                             min_vertices(params, r["on_edge"]), k, seq.keys[k],
                             motion=(r["vertices"], r["registered"]) if "registered" in r else None)
            next_id = state.next_id
            events.extend(state.events)
            labels_out.append(state.labels.astype(np.int32))
            with timer("cluster_motion"):
                if "registered" in r:
                    motions_out.append(frame_motion(r["vertices"], r["registered"], state.labels))
                else:
                    motions_out.append(FrameMotion(cluster_ids=dense_labels(state.labels)[0]))
    finally:
        source.close()
        spill.close()
        if tracked is not None:
            tracked.close()

    global_ids = global_T = None
    if params.mode == "global":
        global_ids, global_T = chain_global_transforms(motions_out)
    return Segmentation(
        keys=list(seq.keys), labels=labels_out,
        num_clusters=[int(len(np.unique(l[l >= 0]))) for l in labels_out],
        motions=motions_out, events=events, params=params, mode=params.mode, sequence="unconstrained",
        source=seq.source, global_cluster_ids=global_ids, global_transforms=global_T,
        timings=timer.seconds, version=__version__,
    )
