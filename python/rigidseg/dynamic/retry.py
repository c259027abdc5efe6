"""The retry of a dynamic mesh in which nothing was split (``Params.retry_eigengap_threshold``)."""
from __future__ import annotations

import math
from typing import Callable, Iterator, Optional

from ..io import MeshSequence
from ..params import Params
from ..params.validation import MAX_RINGS
from ..segmentation import Segmentation
from .frame_state import ClusterState
from .noise import NOISELESS


def fit_spread(rings: int) -> float:
    """How a rigid fit over ``rings`` rings of neighbours averages vertex noise: its
    rotation's error falls as the patch's radius times the square root of its vertex
    count, ``r sqrt(1 + 3 r (r + 1))`` on a regular triangulation."""
    return rings * math.sqrt(1 + 3 * rings * (rings + 1))


def rings_to_average(noise: float, rings: int) -> int:
    """The fewest rings (up to ``MAX_RINGS``) whose fits see no more of vertex noise
    ``noise`` (mean edges) than fits of ``rings`` rings see of noise at ``NOISELESS``."""
    if not noise >= NOISELESS:  # nan too
        return rings
    wanted = fit_spread(rings) * noise / NOISELESS
    return next((r for r in range(rings, MAX_RINGS + 1) if fit_spread(r) >= wanted), MAX_RINGS)


def _steps(params: Params, noise: Callable[[], float]) -> Iterator[dict]:
    """The retry's parameter changes in order: the lower threshold; then, if the data shows
    vertex noise (estimated only when asked), wider fits at that threshold, which average
    the noise out of the per-vertex motions (noise compresses every window's eigengap
    alike, and wider fits restore only part of the gap): two rings more, or as many as
    average the data's noise down to the noise-free level."""
    lower = {"eigengap_threshold": params.retry_eigengap_threshold}
    yield lower
    shown = noise()
    if shown < NOISELESS:  # nan (too few frames to tell) tries them
        return  # without noise to average out, wider fits cannot find what one ring did not
    widest = min(max(params.fit_rings + 2, rings_to_average(shown, params.fit_rings)), MAX_RINGS)
    for rings in range(params.fit_rings + 1, widest + 1):
        yield {"fit_rings": rings, **lower}


def retried(run: Callable[[MeshSequence, Params], Segmentation], seq: MeshSequence, params: Params,
            result: Segmentation, state: ClusterState, components: int,
            loop_clusters: Optional[int], noise: Callable[[], float]) -> Segmentation:
    """``result`` segmented again (by ``run``) at the retry threshold, then with wider fits,
    when nothing was split though a window moved non-rigidly, if that finds more clusters.

    ``components``: the pieces of mesh (sliver islands not counted); ``loop_clusters``: the
    frame loop's cluster count before the whole-sequence stage (None without one), which
    may split what the eigengap left whole; ``noise``: the sequence's vertex noise in mean
    edges, estimated when first asked (:class:`rigidseg.dynamic.noise.NoiseEstimate`)."""
    moved_non_rigidly = any(r > params.rigid_tolerance for r in state.confirmed.values())
    # nothing was split: one cluster per connected component at most (a stray island of
    # the mesh must not count as a part found)
    found = max(result.num_clusters) if loop_clusters is None else min(max(result.num_clusters), loop_clusters)
    unsplit = found <= components
    if params.retry_eigengap_threshold <= 0 or not unsplit or not moved_non_rigidly:
        return result
    for change in _steps(params, noise):
        again = run(seq, params.replace(**change))
        if max(again.num_clusters) > max(result.num_clusters):
            again.params = params
            again.events.insert(0, {"frame": 0, "key": seq.keys[0], "type": "retry", "reason": "nothing split, not rigid",
                                    **change})
            return again
    return result
