"""Unconstrained sequences (each frame its own connectivity): one entry point for both
methods, ``"transfer"`` (the paper's, :mod:`rigidseg.unconstrained.transfer`) and
``"track"`` (:mod:`rigidseg.unconstrained.tracked`)."""
from __future__ import annotations

from concurrent.futures import Executor
from typing import Optional

from ..canonical import Similarity
from ..io import MeshSequence
from ..params import Params
from ..segmentation import Segmentation
from .matching import MatchOptions
from .tracked import segment_tracked
from .transfer import DisplacementsLike, MatchesLike, segment_transfer


def segment_unconstrained(seq: MeshSequence, params: Params, progress=None, *, matches: MatchesLike = None,
                          displacements: DisplacementsLike = None, executor: Optional[Executor] = None,
                          match_options: Optional[MatchOptions] = None, ahead: Optional[int] = None,
                          similarity: Optional[Similarity] = None) -> Segmentation:
    """Segment an unconstrained mesh sequence (each frame its own connectivity).

    Parameters
    ----------
    seq : MeshSequence
    params : Params
    progress : callable(done, total), optional
        Called after each frame of the forward pass.
    matches : path or list of PairMatch, optional
        Precomputed matches (``rigidseg match`` output or the user's own): no registration.
    displacements : path or list of (V_k, 3) arrays, optional
        External per-vertex displacements of frame k towards k+1: no registration.
    executor : concurrent.futures.Executor, optional
        Runs the registrations (default: a local thread pool of ``os.cpu_count()`` workers,
        one OpenMP thread each); e.g. a Dask ``client.get_executor()``.
    match_options : MatchOptions, optional
        Registration options.
    ahead : int, optional
        Registrations kept submitted beyond the ones the current window needs
        (default: the CPU count).
    similarity : Similarity, optional
        Maps input units to the frames' (canonical) units: ``matches`` and
        ``displacements`` are given in input units.

    Returns
    -------
    Segmentation
        ``sequence="unconstrained"``; ``labels[k]`` has frame k's vertex count.
    """
    method = segment_tracked if params.unconstrained_method == "track" else segment_transfer
    return method(seq, params, progress, matches=matches, displacements=displacements, executor=executor,
                  match_options=match_options, ahead=ahead, similarity=similarity)
