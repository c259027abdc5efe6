"""The frame loop for unconstrained mesh sequences (paper Sections 4-5).

This is ``unconstrained_method = "transfer"``, the paper's loop; the default, ``"track"``
(:mod:`rigidseg.unconstrained.tracked`), reuses its pair source, frame store and :func:`carry_labels`.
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

import dataclasses
import os
from concurrent.futures import Executor
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np

from .. import _core
from .._core import __version__
from ..canonical import Similarity, moment_diagonal, vertex_masses
from ..dynamic.clustering import ClusterState, dense_labels
from ..dynamic.loop import frame_context, resolve_length_unit, segment_step
from ..dynamic.motions import frame_motion
from ..errors import InputError
from ..io import MeshSequence, check_mesh
from ..params import Params
from ..progress import Timer
from ..segmentation import FrameMotion, Segmentation
from ..spill import TempSpill
from .matching import (MATCHES_FILE, MatchOptions, PairMatch, iter_matches, matches_from_displacements,
                       window_positions)

__all__ = ["segment_transfer", "carry_labels", "chain_global_transforms", "FrameStore", "PairSource", "fetch_pairs",
           "min_vertices"]

MatchesLike = Union[str, Path, Sequence[PairMatch], None]
DisplacementsLike = Union[str, Path, Sequence[np.ndarray], None]


# --------------------------------------------------------------------------- frames
@dataclasses.dataclass
class _Frame:
    vertices: np.ndarray
    faces: np.ndarray
    topology: Optional[object] = None
    edges: Optional[np.ndarray] = None
    on_edge: Optional[np.ndarray] = None


class FrameStore:
    """Frames read on demand and kept until dropped (memory: the window plus the
    registrations running ahead). ``read``/``__len__`` let :func:`iter_matches` share it."""

    def __init__(self, seq: MeshSequence, timer, fit_rings: int = 1):
        self.seq = seq
        self.timer = timer
        self.fit_rings = fit_rings
        self.frames: Dict[int, _Frame] = {}

    def __len__(self) -> int:
        return len(self.seq)

    def get(self, i: int) -> _Frame:
        fr = self.frames.get(i)
        if fr is None:
            with self.timer("read"):
                v, f = self.seq.read(i)
                v, f = check_mesh(v, f, self.seq.describe(i))
            fr = self.frames[i] = _Frame(np.ascontiguousarray(v, dtype=np.float64),
                                         np.ascontiguousarray(f, dtype=np.int64))
        return fr

    def read(self, i: int):
        fr = self.get(i)
        return fr.vertices, fr.faces

    def topology(self, i: int) -> _Frame:
        """The frame with its edges and its ``_core.MeshTopology`` (rings for the fits)."""
        fr = self.edges(i)
        if fr.topology is None:
            with self.timer("topology"):
                fr.topology = _core.MeshTopology(fr.faces, len(fr.vertices), self.fit_rings)
        return fr

    def edges(self, i: int) -> _Frame:
        """The frame with its edges and ``on_edge`` only (no rings of neighbours: the
        ``track`` method fits no per-vertex motions on the frames themselves; the edges
        are those of ``MeshTopology``, ``_core.mesh_edges``)."""
        fr = self.get(i)
        if fr.edges is None:
            with self.timer("topology"):
                fr.edges = np.asarray(_core.mesh_edges(fr.faces, len(fr.vertices)))
                fr.on_edge = np.zeros(len(fr.vertices), dtype=bool)
                fr.on_edge[fr.edges.ravel()] = True
            if len(fr.edges) == 0:
                raise InputError(f"{self.seq.describe(i)}: the mesh has no edges")
        return fr

    def drop_below(self, i: int) -> None:
        for j in [j for j in self.frames if j < i]:
            del self.frames[j]


class _Lookup:
    """``obj[i]`` through a function, with a fixed ``len`` (for window_positions)."""

    def __init__(self, n: int, get: Callable[[int], object]):
        self.n, self.get = n, get

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int):
        return self.get(i)


# --------------------------------------------------------------------------- matches
def _check_pair(m: PairMatch, k: int, n_k: int, n_next: int, where: str) -> PairMatch:
    reg = np.ascontiguousarray(m.registered, dtype=np.float64)
    fwd = np.ascontiguousarray(m.forward, dtype=np.int64)
    bwd = np.ascontiguousarray(m.backward, dtype=np.int64)
    if reg.shape != (n_k, 3):
        raise InputError(f"{where}: registered_{k} should have shape ({n_k}, 3) (frame {k}'s vertices), "
                         f"shape is {reg.shape}")
    if fwd.shape != (n_k,) or (fwd.size and (fwd.min() < 0 or fwd.max() >= n_next)):
        raise InputError(f"{where}: forward_{k} must hold {n_k} indices in [0, {n_next})")
    if bwd.shape != (n_next,) or (bwd.size and (bwd.min() < 0 or bwd.max() >= n_k)):
        raise InputError(f"{where}: backward_{k} must hold {n_next} indices in [0, {n_k})")
    return PairMatch(reg, fwd, bwd, m.source, m.seconds, m.used_prediction)


class PairSource:
    """Pair matches k -> k+1, requested in increasing k, checked against the frames."""

    def __init__(self, store: FrameStore, matches: MatchesLike, displacements: DisplacementsLike,
                 executor: Optional[Executor], options: Optional[MatchOptions], ahead: int,
                 similarity: Optional[Similarity] = None):
        self.store = store
        # the user's matches and displacements are in input units, the frames canonical
        self.similarity = similarity or Similarity.identity()
        self.n_pairs = len(store) - 1
        self._close = []
        self._iter: Optional[Iterator[PairMatch]] = None
        self._get: Optional[Callable[[int], PairMatch]] = None
        self.where = "matches"
        if matches is not None and displacements is not None:
            raise InputError("give either matches or displacements, not both")
        if matches is not None:
            self._get = self._from_matches(matches)
        elif displacements is not None:
            self._get = self._from_displacements(displacements)
        else:
            self.where = "registration"
            self._iter = iter_matches(store, options, executor, ahead=max(1, ahead))
        self.next_k = 0

    def _from_matches(self, matches):
        if isinstance(matches, (str, Path)):
            path = Path(matches)
            if path.is_dir():
                path = path / MATCHES_FILE
            if not path.is_file():
                raise InputError(f"{path}: no such file (write it with `rigidseg match INPUT --out DIR`)")
            z = np.load(path, allow_pickle=False)
            self._close.append(z)
            self.where = str(path)
            keys = set(z.files)
            n = int(z["num_pairs"]) if "num_pairs" in keys else sum(1 for x in keys if x.startswith("registered_"))
            if n < self.n_pairs:
                raise InputError(f"{path}: {n} pairs for a sequence of {self.n_pairs + 1} frames "
                                 f"(needs {self.n_pairs})")

            def get(k):
                for name in (f"registered_{k}", f"forward_{k}", f"backward_{k}"):
                    if name not in keys:
                        raise InputError(f"{path}: missing array {name!r}")
                return PairMatch(self.similarity.points(z[f"registered_{k}"]), z[f"forward_{k}"],
                                 z[f"backward_{k}"])
            return get
        matches = list(matches)
        if len(matches) < self.n_pairs:
            raise InputError(f"matches: {len(matches)} pairs for a sequence of {self.n_pairs + 1} frames "
                             f"(needs {self.n_pairs})")
        sim = self.similarity
        return lambda k: PairMatch(sim.points(matches[k].registered), matches[k].forward, matches[k].backward,
                                   None if matches[k].source is None else sim.points(matches[k].source))

    def _from_displacements(self, displacements):
        if isinstance(displacements, (str, Path)):
            path = Path(displacements)
            if not path.is_file():
                raise InputError(f"{path}: no such file")
            z = np.load(path, allow_pickle=False)
            self._close.append(z)
            self.where = str(path)
            names = {x for x in z.files if x.startswith("disp_") and x[5:].isdigit()}
            n = 0
            while f"disp_{n}" in names:
                n += 1
            if n == 0:
                raise InputError(f"{path}: needs arrays disp_0, disp_1, ... (found {sorted(z.files)[:5]})")
            read = lambda k: z[f"disp_{k}"]  # noqa: E731
        else:
            disp = list(displacements)
            n, read, self.where = len(disp), (lambda k: disp[k]), "displacements"
        if n < self.n_pairs:
            raise InputError(f"{self.where}: {n} displacement arrays for {self.n_pairs} frame pairs")
        store = self.store

        def get(k):
            d = self.similarity.vectors(read(k))
            v = store.get(k).vertices
            if d.shape != v.shape:
                raise InputError(f"{self.where}: disp_{k} should have shape {v.shape} (frame {k}'s vertices), "
                                 f"shape is {d.shape}")
            # reuses the conversion of rigidseg.unconstrained.matching on this one pair
            return matches_from_displacements([store.read(k), store.read(k + 1)], [d])[0]
        return get

    def pair(self, k: int) -> PairMatch:
        if k != self.next_k:
            raise RuntimeError(f"pairs must be requested in order (asked {k}, next {self.next_k})")
        self.next_k += 1
        if self._iter is not None:
            m = next(self._iter)
        else:
            m = self._get(k)
        n_k = len(self.store.get(k).vertices)
        n_next = len(self.store.get(k + 1).vertices)
        m = _check_pair(m, k, n_k, n_next, self.where)
        if m.source is None:
            m.source = self.store.get(k).vertices
        return m

    def close(self) -> None:
        if self._iter is not None:
            self._iter.close()  # shuts the local pool down (GeneratorExit in iter_matches)
        for z in self._close:
            z.close()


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



# --------------------------------------------------------------------------- transfer
def carry_labels(state: ClusterState, scatter: np.ndarray, gather: np.ndarray, edges: np.ndarray,
                 on_edge: np.ndarray, min_vertices: int, frame: int, key: str,
                 motion: Optional[Tuple[np.ndarray, np.ndarray]] = None) -> Dict[str, int]:
    """Carry ``state.labels`` (cluster ids of the source frame) to the destination frame.

    Runs :func:`_core.transfer_labels` on dense labels and maps its output back to cluster
    ids: a kept label keeps its cluster's id; a piece split onto another mesh component
    gets a new id (``state.next_id``) and a ``split`` event with ``reason="transfer"``,
    unless it touches another cluster and is either smaller than ``min_vertices`` or, with
    ``motion`` = (destination positions, their positions in the following frame), moves
    with that neighbour rather than with its own cluster (the piece's vertices are better
    predicted by the neighbour's rigid motion than by the kept piece's): then it joins the
    neighbour it shares the most edges with. Such pieces are labels that bled across a
    contact (parts fused in the source frame, apart in the destination), not a cluster
    that now spans two meshes. A component no label reached gets a new
    id (event ``new``). Ids that do not reach the destination get a ``lost`` event.
    Vertices on no edge are labelled -1. On return ``state.labels`` holds the destination's
    labels.

    Frame k -> k+1: ``scatter`` = forward map, ``gather`` = backward map; frame k+1 -> k
    (global mode): ``scatter`` = backward map, ``gather`` = forward map.

    Returns the counters of the C++ transfer (``scattered``, ``gathered``, ``split``,
    ``absorbed``) and ``rejoined`` (split pieces that joined a neighbour).
    """
    ids, dense = dense_labels(state.labels)
    C = len(ids)
    r = _core.transfer_labels(dense, np.asarray(scatter, dtype=np.int64), np.asarray(gather, dtype=np.int64),
                              edges)
    out = np.asarray(r["labels"], dtype=np.int64).copy()
    parent = np.asarray(r["parent"], dtype=np.int64)
    L = int(r["num_labels"])
    out[~on_edge] = -1
    sizes = np.bincount(out[out >= 0], minlength=L)

    # Split pieces that touch another label rejoin it when small or moving with it.
    rejoined = 0
    T = None
    if motion is not None and L > C:
        T, _, _ = _core.fit_cluster_motions(np.ascontiguousarray(motion[0]), np.ascontiguousarray(motion[1]),
                                            out, L)
        T = T[:, 0]
    pieces = [l for l in range(C, L) if parent[l] >= 0 and sizes[l] > 0]
    for l in sorted(pieces, key=lambda x: (sizes[x], x)):
        a, b = out[edges[:, 0]], out[edges[:, 1]]
        touching = np.concatenate([b[(a == l) & (b != l)], a[(b == l) & (a != l)]])
        touching = touching[touching >= 0]
        if len(touching) == 0:
            continue
        values, counts = np.unique(touching, return_counts=True)
        target = int(values[np.argmax(counts)])
        if sizes[l] >= min_vertices:
            if T is None or sizes[parent[l]] == 0:
                continue
            mine = out == l
            src, dst = motion[0][mine], motion[1][mine]

            def error(M):
                return float((((src @ M[:3, :3].T) + M[:3, 3] - dst) ** 2).sum())

            if not error(T[target]) < error(T[parent[l]]):
                continue
        out[out == l] = target
        sizes[target] += sizes[l]
        sizes[l] = 0
        rejoined += 1

    # Dense output labels -> cluster ids.
    new_id = np.full(L, -1, dtype=np.int64)
    new_id[:C] = ids
    splits: Dict[int, List[int]] = {}
    for l in range(C, L):
        if sizes[l] == 0:
            continue
        new_id[l] = state.next_id
        state.next_id += 1
        if parent[l] >= 0:
            splits.setdefault(int(parent[l]), []).append(l)
        else:
            state.events.append({"frame": frame, "key": key, "type": "new", "reason": "transfer",
                                 "cluster": int(new_id[l]), "size": int(sizes[l])})
    labels = np.where(out >= 0, new_id[np.maximum(out, 0)], -1)
    for p, pieces in sorted(splits.items()):
        cid = int(ids[p])
        state.confirmed.pop(cid, None)
        into = [cid] + [int(new_id[l]) for l in pieces]
        state.events.append({"frame": frame, "key": key, "type": "split", "reason": "transfer",
                             "cluster": cid, "into": into,
                             "sizes": [int(sizes[p])] + [int(sizes[l]) for l in pieces]})
    for p in range(C):
        if sizes[p] == 0:
            cid = int(ids[p])
            state.confirmed.pop(cid, None)
            state.events.append({"frame": frame, "key": key, "type": "lost", "reason": "transfer",
                                 "cluster": cid})
    state.labels = labels.astype(np.int64)
    return {"scattered": int(r["scattered"]), "gathered": int(r["gathered"]), "split": len(
        [l for ls in splits.values() for l in ls]), "absorbed": int(r["absorbed"]), "rejoined": rejoined}


def min_vertices(params: Params, on_edge: np.ndarray) -> int:
    """The minimum cluster size in vertices of a frame whose usable vertices are ``on_edge``."""
    return max(1, int(np.ceil(params.min_cluster_size * int(np.count_nonzero(on_edge)))))


# --------------------------------------------------------------------------- the loop
def segment_transfer(seq: MeshSequence, params: Params, progress=None, *, matches: MatchesLike = None,
                     displacements: DisplacementsLike = None, executor: Optional[Executor] = None,
                     match_options: Optional[MatchOptions] = None, ahead: Optional[int] = None,
                     similarity: Optional[Similarity] = None) -> Segmentation:
    """The paper's method (``unconstrained_method="transfer"``): each frame segmented with
    its own window, its labels carried to the next frame through the vertex maps.
    Parameters and result are those of :func:`rigidseg.unconstrained.segment.segment_unconstrained`."""
    timer = Timer()
    N, w = len(seq), params.window
    is_global = params.mode == "global"
    # registration noise compresses the spectrum: the splits use their own threshold
    loop = params.resolve("transfer")
    store = FrameStore(seq, timer, params.fit_rings)

    first = store.topology(0)
    V0 = first.vertices
    lengths = np.linalg.norm(V0[first.edges[:, 0]] - V0[first.edges[:, 1]], axis=1)
    mean_edge = float(lengths.mean())
    diag = moment_diagonal(V0, first.faces)
    if not (mean_edge > 0 and diag > 0):
        raise InputError(f"{seq.describe(0)}: the mesh is degenerate (all vertices coincide)")
    length_unit = resolve_length_unit(params, diag, mean_edge)
    state = ClusterState.from_components(first.edges, len(V0))

    workers = os.cpu_count() or 1
    # iter_matches keeps `ahead` pairs submitted from the one the window waits for: the
    # window's last pair plus `workers` more run while this thread segments.
    pairs_ahead = (ahead if ahead is not None else workers) + 1
    source = PairSource(store, matches, displacements, executor, match_options, pairs_ahead, similarity)
    spill = _PairSpill() if is_global else None
    pairs: Dict[int, PairMatch] = {}
    labels_out: List[np.ndarray] = []
    motions_out: List[FrameMotion] = []
    fetched = 0
    try:
        for k in range(N):
            last = min(k + w - 1, N - 1)  # the window is frames k .. last
            if fetched < last:
                fetch_pairs(source, pairs, fetched, last, timer)
                fetched = last
            fr = store.topology(k)
            if last > k:
                with timer("chain"):
                    targets = window_positions(_Lookup(N, lambda i: store.get(i).vertices),
                                               _Lookup(N - 1, pairs.__getitem__), k, w)
                    targets = np.ascontiguousarray(targets.reshape(-1, 3))
                with timer("motion"):
                    d = _core.window_edge_distances(fr.topology, fr.vertices, targets, fr.edges,
                                                    params.distance, length_unit, True)
                ctx = frame_context(k, seq.keys[k], fr.vertices, targets, fr.edges, d, loop, length_unit,
                                    vertex_masses(fr.vertices, fr.faces))
                segment_step(ctx, state, loop, timer)
                if not is_global:
                    with timer("cluster_motion"):
                        motions_out.append(frame_motion(fr.vertices, pairs[k].registered, state.labels))
            elif not is_global:
                motions_out.append(FrameMotion(cluster_ids=dense_labels(state.labels)[0]))
            if not is_global:
                labels_out.append(state.labels.astype(np.int32))
            if k < N - 1:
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
            store.drop_below(k + 1)
            if progress:
                progress(k + 1, N)

        global_ids = global_T = None
        if is_global:
            with timer("map_back"):
                labels_out, motions_out = _map_back(seq, store, spill, state, params, N, timer)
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


def fetch_pairs(source: PairSource, pairs: Dict[int, PairMatch], start: int, stop: int, timer) -> None:
    """Pairs start .. stop-1 into ``pairs``; the wall time blocked on them is ``match_wait``
    (frames read meanwhile are counted under ``read``/``topology``, not twice)."""
    import time

    before = sum(timer.seconds.get(s, 0.0) for s in ("read", "topology"))
    t0 = time.perf_counter()
    for j in range(start, stop):
        pairs[j] = source.pair(j)
    inner = sum(timer.seconds.get(s, 0.0) for s in ("read", "topology")) - before
    timer.seconds["match_wait"] = timer.seconds.get("match_wait", 0.0) + time.perf_counter() - t0 - inner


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
