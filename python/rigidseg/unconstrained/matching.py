"""Matching consecutive frames of an unconstrained mesh sequence (paper Section 4).

For each pair of frames ``k -> k+1``:

* :func:`match_pair` deforms frame k onto frame k+1 with the patch registration of the
  C++ core (after Cagniart et al. 2010, see ``cpp/include/rigidseg/register.hpp``), giving
  the registered frame F'_k (``registered``), and builds the two nearest-vertex maps of
  Section 4.2: ``forward`` (each vertex of F'_k -> nearest vertex of F_k+1) and
  ``backward`` (each vertex of F_k+1 -> nearest vertex of F'_k). The displacement of
  vertex i is ``registered[i] - vertices_k[i]``.
* :func:`match_sequence` / :func:`iter_matches` run the pairs through any
  :class:`concurrent.futures.Executor` (a local thread pool by default: the C++ work
  releases the GIL; a Dask ``client.get_executor()`` or a process pool run them on other
  machines or processes; the job function and its arguments are picklable).

Motion prediction (``MatchOptions.prediction``, default ``"velocity"``). Between two
frames a fast limb can move further than nearest-neighbour correspondences reach, and
the registration then lays it onto a neighbouring limb: on horse-gallop re-meshed,
three of 23 pairs lose 4-12% of their vertices that way (errors of 10-30 edge
lengths), and every later frame of a tracked sequence inherits the loss. With
``"velocity"``, pair k also starts from frame k moved by pair k-1's displacements
(each vertex of frame k takes the displacement of its backward-map vertex: constant
velocity); before its first non-rigid level the C++ registration compares the positions
its rigid levels reached with the prediction, by how well each covers frame k+1, and
continues from the better one, so a wrong prediction (a motion that turns around) is not
kept. Only the registrations' coarse stages then form a chain; their
fine stages still run in parallel (:mod:`rigidseg.unconstrained.registration_chain`). ``"none"`` is
the paper's independent pairs.

Time window (chaining). The per-vertex rigid fits of frame k need the positions of
frame k's vertices in frames k+1 .. k+w-1. They come from chaining the registrations
(:func:`window_positions`): ``P_1 = registered_k`` and
``P_{j+1} = transport(P_j, F_{k+j}, registered_{k+j} - F_{k+j})``, where ``transport``
(:func:`transport_affine`) moves each point by the displacement field of registration
k+j, interpolated at the point by a local affine fit over its 8 nearest vertices of
F_{k+j}, which reproduces a rigid field exactly (inverse-distance interpolation, C++
``transport_points``, does not: the one-ring fits of a rigid part then see rotations of
a few hundredths of a radian that are not there, enough to hide the articulations). On
a dynamic mesh matched to itself the chain reproduces the true trajectories exactly; ``tests/test_unconstrained.py`` checks both this and a rigid
motion chained over several frames.

Matches on disk (:mod:`rigidseg.unconstrained.match_files`): ``DIR/matches.npz`` holds,
for each pair k, ``registered_k`` (float64 (V_k, 3)), ``forward_k`` (int64 (V_k,)) and
``backward_k`` (int64 (V_k+1,)), plus ``num_pairs``. Users may write the same file with their own correspondences.
External motion: ``FILE.npz`` with ``disp_k`` (float64 (V_k, 3)) gives the
displacements directly (:func:`load_displacements`); maps are then nearest-vertex maps of
``vertices_k + disp_k``.

Example
-------
>>> import numpy as np
>>> from rigidseg import matching, synthetic  # doctest: +SKIP
>>> v, f = synthetic.sphere()                   # doctest: +SKIP
>>> m = matching.match_pair(v, f, v + [0.01, 0, 0], f)  # doctest: +SKIP
>>> m.forward.shape == (len(v),)                # doctest: +SKIP
True
"""
from __future__ import annotations

import dataclasses
import os
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from typing import Dict, Iterator, List, Optional, Sequence

import numpy as np

from ..errors import InputError
# re-exported: callers import the types and the file functions from here
from .match_files import check_archive, load_displacements, load_matches, matches_from_displacements, save_matches
from .match_types import MATCHES_FILE, PREDICTIONS, MatchOptions, Mesh, PairMatch, frames_of
from .registration_chain import PredictedChain, constant_velocity, split_levels

__all__ = [
    "MatchOptions",
    "PairMatch",
    "match_pair",
    "predicted_positions",
    "match_sequence",
    "iter_matches",
    "window_positions",
    "transport_affine",
    "matches_from_displacements",
    "save_matches",
    "load_matches",
    "load_displacements",
    "MATCHES_FILE",
]


def _register_job(sv, sf, tv, tf, options: Dict, predicted: Optional[np.ndarray] = None,
                  initial: Optional[np.ndarray] = None, coarse_stage: bool = False) -> Dict[str, np.ndarray]:
    """One pair's work (module level, picklable, for any executor); ``initial``: continue
    a registration from its earlier levels' result (the fine stage of a chain);
    ``coarse_stage``: the first levels of a registration continued later (the last level
    samples as inside the whole run; only the backward map is built)."""
    import time

    from .. import _core

    opts = MatchOptions(**options).to_core()
    opts.last_level_uses_every_vertex = not coarse_stage
    t0 = time.perf_counter()
    res = _core.register_meshes(sv, sf, tv, tf, opts, initial, predicted)
    if coarse_stage:
        fwd, bwd = None, _core.KdTree(res["registered"]).nearest(tv)[0]
    else:
        fwd, _, bwd, _ = _core.vertex_maps(res["registered"], tv)
    return {"registered": res["registered"], "forward": fwd, "backward": bwd,
            "seconds": time.perf_counter() - t0, "used_prediction": bool(res["used_prediction"])}


def predicted_positions(source_vertices: np.ndarray, previous: "PairMatch") -> np.ndarray:
    """Frame k's vertices moved by pair k-1's displacements (constant velocity).

    Each vertex of frame k takes the displacement of its backward-map vertex of F'_{k-1}
    (the registered vertex nearest to it), ``previous.registered - previous.source``.
    """
    if previous.source is None:
        raise InputError("the previous match has no source vertices; the prediction needs frame k-1")
    return constant_velocity(source_vertices, previous.source, previous.registered, previous.backward)


def _as_mesh(v, f, where: str) -> Mesh:
    from ..io import check_mesh

    return check_mesh(v, f, where)


def match_pair(source_vertices, source_faces, target_vertices, target_faces,
               options: Optional[MatchOptions] = None, predicted: Optional[np.ndarray] = None) -> PairMatch:
    """Register frame k onto frame k+1 and build the forward and backward maps.

    ``predicted`` (V_k, 3), optional: a second start (e.g. :func:`predicted_positions`),
    kept when it covers frame k+1 better.
    """
    sv, sf = _as_mesh(source_vertices, source_faces, "source frame")
    tv, tf = _as_mesh(target_vertices, target_faces, "target frame")
    opts = (options or MatchOptions()).validate()
    if predicted is not None:
        predicted = np.ascontiguousarray(predicted, dtype=np.float64)
        if predicted.shape != sv.shape or not np.isfinite(predicted).all():
            raise InputError(f"predicted positions must be finite with shape {sv.shape}, got {predicted.shape}")
    return _pair_match(_register_job(sv, sf, tv, tf, dataclasses.asdict(opts), predicted), sv)


def _pair_match(out: Dict, source: np.ndarray) -> PairMatch:
    return PairMatch(out["registered"], np.asarray(out["forward"], dtype=np.int64),
                     np.asarray(out["backward"], dtype=np.int64), source, float(out["seconds"]),
                     bool(out.get("used_prediction", False)))


def iter_matches(frames, options: Optional[MatchOptions] = None, executor: Optional[Executor] = None,
                 ahead: int = 2) -> Iterator[PairMatch]:
    """Yield the matches of pairs 0->1, 1->2, ... in order, keeping ``ahead`` pairs submitted.

    ``frames`` is a :class:`rigidseg.io.MeshSequence` or a list of ``(vertices, faces)``.
    With no ``executor`` a local thread pool of ``os.cpu_count()`` workers runs the pairs
    (one OpenMP thread each). Any :class:`concurrent.futures.Executor` works, e.g. a Dask
    ``client.get_executor()``. With ``options.prediction = "velocity"`` (the default) pair
    k starts also from pair k-1's motion: the pairs' coarse stages run as a chain and
    their fine stages in parallel (:mod:`rigidseg.unconstrained.registration_chain`); frames are read up
    to ``ahead + 1`` pairs beyond the one yielded.
    """
    opts = (options or MatchOptions()).validate()
    d = dataclasses.asdict(opts)
    if executor is not None and d["threads"] == 0:
        d["threads"] = 1
    n, read = frames_of(frames)
    if n < 2:
        return
    own = executor is None
    if own:
        d["threads"] = d["threads"] or 1
        executor = ThreadPoolExecutor(max_workers=max(1, os.cpu_count() or 1))
    stages = split_levels(opts.patch_radii) if opts.prediction == "velocity" else None
    chain = None
    if stages is not None:
        coarse, fine = stages
        chain = PredictedChain(executor, _register_job, dict(d, patch_radii=coarse),
                               dict(d, patch_radii=fine) if fine else None)
    try:
        meshes: Dict[int, Mesh] = {}

        def mesh(i):
            if i not in meshes:
                meshes[i] = _as_mesh(*read(i), f"frame {i}")
            return meshes[i]

        pending: Dict[int, Future] = {}
        nxt = 0  # independent pairs: next pair to submit; chain: next frame to offer
        for k in range(n - 1):
            if chain is not None:
                while nxt < n and nxt <= k + max(1, ahead) + 1:
                    chain.offer(nxt, mesh(nxt))
                    nxt += 1
                out = chain.result(k)
            else:
                while nxt < n - 1 and nxt < k + max(1, ahead):
                    sv, sf = mesh(nxt)
                    tv, tf = mesh(nxt + 1)
                    pending[nxt] = executor.submit(_register_job, sv, sf, tv, tf, d)
                    nxt += 1
                out = pending.pop(k).result()
            yield _pair_match(out, mesh(k)[0])
            meshes.pop(k, None)
            if chain is not None:
                chain.drop(k)
    finally:
        if chain is not None:
            chain.close()
        if own:
            executor.shutdown(wait=True)


def match_sequence(frames, options: Optional[MatchOptions] = None,
                   executor: Optional[Executor] = None) -> List[PairMatch]:
    """All pair matches of a sequence, every pair submitted at once to the executor."""
    return list(iter_matches(frames, options, executor, ahead=1 << 30))


def transport_affine(points: np.ndarray, vertices: np.ndarray, displacements: np.ndarray,
                     k: int = 8, ridge: float = 1e-2) -> np.ndarray:
    """Move points by a displacement field sampled at vertices, with linear precision.

    Each point takes the displacement of a local affine fit (weighted least squares over
    its ``k`` nearest vertices, weights ``1 / (d^2 + h^2)`` with ``h`` the typical spacing
    of those neighbours, a small ridge ``ridge * trace / 3`` on the linear part for
    directions the neighbours do not span, e.g. the surface normal); a point sitting on a
    vertex takes exactly that vertex's displacement. A rigid or affine field is reproduced
    (up to the ridge, ~1e-3 of an edge) at points on the surface, which inverse-distance
    interpolation (``_core.transport_points``) is not: there the error grows with the
    rotation times the neighbour spacing and makes the one-ring fits of the window noisy.
    The kernel is ``_core.transport_affine`` (C++, OpenMP, the GIL released).
    """
    from .. import _core

    return np.asarray(_core.transport_affine(points, vertices, displacements, int(k), float(ridge)))


def window_positions(frames_vertices: Sequence[np.ndarray], matches: Sequence[PairMatch],
                     k: int, window: int) -> np.ndarray:
    """Positions of frame k's vertices in frames k+1 .. k+window-1, by chaining.

    Parameters
    ----------
    frames_vertices : sequence where item j is frame j's vertices (only k .. k+window-2
        are read)
    matches : sequence where item j is the match of pair j -> j+1
    k : first frame of the window
    window : number of frames in the window (>= 2); truncated at the sequence's end

    Returns
    -------
    (m, V_k, 3) float64 with m = min(window, len(matches) - k + 1) - 1
    """
    m = min(window - 1, len(matches) - k)
    if m < 1:
        raise InputError(f"window_positions: frame {k} has no next frame (pairs: {len(matches)})")
    p = np.asarray(matches[k].registered, dtype=np.float64)
    out = np.empty((m,) + p.shape)
    out[0] = p
    for j in range(1, m):
        v = np.asarray(frames_vertices[k + j], dtype=np.float64)
        p = transport_affine(p, v, matches[k + j].registered - v)
        out[j] = p
    return out
