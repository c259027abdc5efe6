""":func:`segment`: load the input, check it, run the dynamic or the unconstrained method
in the canonical frame, and give the result in the input's units.

Dynamic meshes (one vertex count and face list for every frame) run the frame loop of
:mod:`rigidseg.dynamic.loop`; unconstrained sequences go through vertex matching
(:mod:`rigidseg.unconstrained`).
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .canonical import CanonicalSequence, Similarity
from .dynamic.loop import ConnectivityChanged, ProgressCallback, segment_dynamic
from .errors import InputError
from .io import MeshSequence, load_sequence
from .params import Params
from .progress import note
from .segmentation import Segmentation

#: names that lived here before the dynamic loop moved to rigidseg.dynamic: old name -> new module
_MOVED = {"Timer": "rigidseg.progress", "FrameCache": "rigidseg.dynamic.loop", "WindowDistances": "rigidseg.dynamic.loop",
          "resolve_length_unit": "rigidseg.dynamic.loop", "segment_step": "rigidseg.dynamic.loop",
          "frame_context": "rigidseg.dynamic.loop", "frame_motion": "rigidseg.dynamic.motions"}


def __getattr__(name: str):
    """The names in ``_MOVED``, with a DeprecationWarning (for one release)."""
    if name not in _MOVED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib
    import warnings

    warnings.warn(f"rigidseg.pipeline.{name} has moved to {_MOVED[name]}.{name}; the old path goes in the next "
                  "release", DeprecationWarning, stacklevel=2)
    return getattr(importlib.import_module(_MOVED[name]), name)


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
    match_options : rigidseg.unconstrained.matching.MatchOptions, optional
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
    >>> from rigidseg.datasets.synthetic import two_boxes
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
    if progress is not None and not callable(progress):
        raise InputError(f"progress must be a callable progress(done, total[, stage]) or None, "
                         f"got {type(progress).__name__} {progress!r}")
    if match_options is None:  # the registration's options are Params' match_* fields
        from .unconstrained.matching import MatchOptions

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
        result = segment_dynamic(seq, params.resolve("dynamic"), progress, retry=True)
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

    from .unconstrained.matching import MATCHES_FILE, check_archive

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
        from .unconstrained.segment import segment_unconstrained
    except ImportError:
        where = f" ({reason.where}: {reason.why})" if reason is not None else ""
        raise InputError(
            f"{seq.source}: unconstrained mesh sequences (each frame its own connectivity){where} "
            "are not supported by this version of rigidseg"
        ) from None
    return segment_unconstrained(seq, params, progress, **matching)


