"""Frames and their pair matches, supplied on demand to the unconstrained loops.

A :class:`FrameStore` reads frames when first asked for and keeps them until dropped (with
their edges and, for the per-vertex fits, their ``_core.MeshTopology``); a
:class:`PairSource` gives the matches of pairs k -> k+1 in increasing k, checked against
the frames, from the patch registration (:func:`rigidseg.unconstrained.matching.iter_matches`,
run ahead in an executor), a ``matches.npz`` or a list of
:class:`~rigidseg.unconstrained.matching.PairMatch`, or external displacements.
"""
from __future__ import annotations

import dataclasses
from concurrent.futures import Executor
from pathlib import Path
from typing import Callable, Dict, Iterator, Optional, Sequence, Union

import numpy as np

from .. import _core
from ..canonical import Similarity
from ..errors import InputError
from ..io import MeshSequence, check_mesh
from .matching import MATCHES_FILE, MatchOptions, PairMatch, iter_matches, matches_from_displacements

__all__ = ["FrameStore", "PairSource", "fetch_pairs", "MatchesLike", "DisplacementsLike"]

MatchesLike = Union[str, Path, Sequence[PairMatch], None]
DisplacementsLike = Union[str, Path, Sequence[np.ndarray], None]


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
