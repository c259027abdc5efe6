"""The :class:`Params` dataclass: every parameter, its default, its meaning, and the
conversions to and from dicts, summary.json, presets and resolved values."""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Optional, Tuple

from ..errors import InputError
from .presets import AUTO, KINDS, PRESETS, RETIRED, retired_message
from .validation import validate_params


@dataclass
class Params:
    """Parameters of a segmentation run (defaults: docs/parameters.md; why: docs/decisions.md).

    Attributes
    ----------
    mode : {"time-varying", "global"}
        Time-varying: one segmentation per frame, clusters merge and split (paper 5.2-5.3).
        Global: one segmentation for the whole sequence, no merging (paper 5.4).
    sequence : {"auto", "dynamic", "unconstrained"}
        Kind of input. ``auto`` is dynamic when every frame has the first frame's vertex
        count and faces.
    window : int
        Frames per time window (k .. k+window-1), truncated at the end (paper: 5).
    motion : {"cumulative", "incremental"}
        How the window's motions are compared. ``cumulative`` (the paper): one-ring fits
        from frame k to each frame k+j, d_ij summed over j. ``incremental``: one-ring
        fits between consecutive frames only, d_ij summed over the window's consecutive
        pairs; each pair is computed once and reused by the next w-1 windows (about
        w-1 times less work per frame).
    distance : {"log", "frobenius", "residual"}
        Distance between rigid motions (paper Section 6.3.2).
    length_unit : {"auto", "bbox", "edge"}
        Unit of translations in the distances: frame 0's bounding-box diagonal or mean
        edge length; ``auto``: the diagonal for ``log`` and ``frobenius`` (beside
        rotations in radians), the mean edge for ``residual`` (else lost under ``eps``).
    eps : float
        Edge weight ``w = 1 / (d s + eps)``, with ``s`` from ``edge_unit``.
    edge_unit : {"surface", "edge"}
        Unit of d in the weights: ``surface`` divides it by the mean edge length in 74ths
        of sqrt(surface area), so the weights follow the motion's gradient at any density
        (:mod:`rigidseg.dynamic.distance_scale`); ``edge``: ``s = 1`` (the paper).
    min_cluster_size : float
        Smallest cluster, as a fraction of the surface area (paper: 0.05, of the vertices).
    eigengap_mode : {"relative", "absolute"}
        ``relative``: split when lambda_K / lambda_{K-1} >= eigengap_threshold;
        ``absolute``: when lambda_K - lambda_{K-1} >= eigengap_threshold.
    eigengap_threshold : float or None
        Under it the cluster is left whole. None: 3 on dynamic meshes, 2 on unconstrained
        sequences, whose registration noise compresses the spectrum (``docs/decisions.md``).
    max_clusters : int
        Largest number of parts one spectral split may create.
    num_clusters : int or None
        Global mode only: end with exactly this many clusters.
    merge_threshold : float
        T_merge: neighbouring clusters whose motions are closer merge (time-varying).
    skip_rigid : bool
        Skip the spectral split of a cluster that still moves rigidly.
    rigid_tolerance : float
        A cluster is rigid when its rms residual (worst window frame) is at most this
        fraction of the square root of the surface area.
    recheck_growth : float
        A cluster confirmed whole is not re-split until its residual grows by this factor
        (0 disables the memory).
    recheck_frames : int or None
        A cluster confirmed whole is also tried again this many frames later, whether its
        residual grew or not (0: only when it grows). Windows in which other parts move
        bring new evidence at the same residual. None: 0 on dynamic meshes, 10 on the
        tracked points of unconstrained sequences (:meth:`Params.resolve`).
    cut_contrast : float
        A split is kept only where it cuts a motion discontinuity: adjacent pieces whose
        shared edges' mean motion distance is under this multiple of the mean distance
        inside them are joined again. 0 disables the test (the paper's behaviour).
    split_passes : int
        Refinement passes per frame: pieces created by a split are examined again in
        the same frame, up to this many passes (1: the paper's single pass).
    boundary : {"motion", "none"}
        After each refinement, move boundary vertices to the adjacent cluster whose
        rigid motion explains their window trajectory clearly better (``"none"``: the
        paper's behaviour).
    boundary_factor : float
        Boundary reassignment moves a vertex when the other cluster's squared prediction
        error is under this fraction of its own cluster's (in (0, 1]; no paper value:
        the paper has no reassignment).
    sequence_refine : {"graphcut", "naive", "none"}
        Global mode: after the frame loop, reassign vertices near cluster boundaries to
        the cluster whose rigid motion over the whole sequence (up to
        ``sequence_refine_frames`` frames, evenly spaced) explains them best:
        ``graphcut`` with a smoothness term and split-merge moves at a fixed count,
        ``naive`` without them, ``none`` (the paper) not at all.
    sequence_assign : {"auto", "skinning", "rigid"}
        Global mode, last step of the whole-sequence stage: ``skinning`` fits a skinning
        decomposition started from the clusters (each vertex a blend of its cluster's and
        the adjacent clusters' rigid motions) and gives every vertex to its largest-weight
        cluster (:mod:`rigidseg.dynamic.skin_assignment`), so bands of soft skin go to the part
        that dominates them; ``rigid`` keeps the rigid-fit boundaries; ``auto`` (default)
        is ``skinning`` for dynamic meshes and the tracked points of an unconstrained
        sequence, ``rigid`` for the frame-by-frame ``transfer`` loop.
    retry_eigengap_threshold : float
        A dynamic mesh in which nothing was split (one cluster per connected piece of
        mesh, sliver islands not counted) although a window found it moving
        non-rigidly (by more than ``rigid_tolerance``) is segmented again with this
        eigengap threshold, then with one, two and, where the data's vertex noise asks
        for them, more ``fit_rings`` if that splits nothing either and the data shows
        vertex noise; 0: never (the paper has none).
    sequence_refine_frames : int
        Most frames the whole-sequence stage reads (bounds its memory).
    sequence_refine_converged : float or None
        The whole-sequence refinement stops when a round moves at most this fraction of
        the vertices (0: only when none moves). None: 0.001 on dynamic meshes, 0.005 on
        unconstrained sequences, whose registration noise keeps more vertices moving.
    unconstrained_method : {"track", "transfer"}
        Unconstrained sequences: ``track`` follows frame 0's vertices through every
        registration and segments those trajectories as a dynamic mesh (every stage of
        the dynamic pipeline, both modes), then labels each frame from the tracked points
        (``rigidseg.unconstrained.tracked``); ``transfer`` is the paper's frame-by-frame loop, each
        frame refined on its own window and its labels carried to the next
        (``rigidseg.unconstrained``).
    unconstrained_boundaries : {"surface", "tracked"}
        ``track`` only: after the whole-sequence stage, ``surface`` aligns every cluster
        rigidly onto each frame's own surface (ICP from its fit to the tracked points)
        and reassigns boundary vertices by their distance to the surfaces
        (``rigidseg.unconstrained.surface``): the registration's smoothing across joints no longer
        decides where boundaries go. ``tracked`` keeps the boundaries found on the
        tracked trajectories.
    unconstrained_tracking : {"template", "chain"}
        ``track`` only: ``template`` lays frame 0's mesh onto every frame from its chained
        positions (the registration's finest level, rigid with respect to frame 0), so a
        tracked point's error stays at one registration's instead of adding up along the
        sequence; ``chain`` only chains the pairs' displacement fields (use it for exact
        external ``displacements``, which add up no error).
    time_varying_method : {"global-merge", "stream"}
        Time-varying mode: ``global-merge`` segments the whole sequence as in global mode,
        then gives each frame the unions of those clusters that do not move against each
        other over its window (``rigidseg.dynamic.window_merge.merge_static``); ``stream`` is the
        paper's frame-by-frame merge-then-refine (one pass over the frames, labels
        available as they come). Unconstrained sequences with ``unconstrained_method =
        "transfer"`` always stream.
    window_merge_ratio : float
        ``global-merge``: two adjacent clusters merge in a window when one rigid motion
        costs at most this factor times their two motions (squared residual over the
        window), ...
    window_merge_tolerance : float
        ... or at most this fraction of the square root of the surface area more (rms per
        vertex and frame over the window, and at most 1.5 times that in each frame:
        ``rigidseg.dynamic.window_merge.WORST_FRAME_FACTOR``).
    window_merge_bridges : bool
        ``global-merge``: when no adjacent pair merges, two clusters that do not touch but
        pass the same test merge together with a cluster between them that is smaller
        than both, if one motion explains the three at most
        ``rigidseg.dynamic.window_merge.BRIDGE_RATIO`` (10) times worse than their own (a band of
        soft skin between two parts that move together). ``false``: adjacent pairs only.
    window_merge_soft_ratio : float or None
        ``global-merge``: two adjacent clusters that both deform on their own (soft skin)
        merge up to this ratio if one motion adds at most ``rigidseg.dynamic.window_merge.
        SOFT_EXTRA`` (7e-3 square roots of the area) to their residual
        (``rigidseg.dynamic.window_merge.merge_static``); 0: off. None: 2.5 on dynamic meshes, 0
        on the tracked points of unconstrained sequences, whose registration noise makes
        rigid parts look soft (:meth:`Params.resolve`).
    window_merge_gate : float
        ``global-merge``: every merge that the tolerance does not cover must also explain
        each of the two clusters within this factor of its own motion's cost over the
        window, so a large deforming cluster does not take in a small part that moves
        against it; 0: off.
    switch_cost : float
        ``global-merge``: the cost of one change of a pair of clusters between moving
        together and apart, in frames of disagreement with the windows' own decisions
        (:mod:`rigidseg.dynamic.temporal`): a change the windows agree on for at most
        ``2 * switch_cost`` frames is a flicker and is removed. 0: every window decides
        on its own.
    fit_rings : int
        Rings of neighbours in each per-vertex rigid fit (1: the paper's one-ring). Wider
        fits average out vertex noise (the retry tries them, ``bench/bench_noise.py``)
        and an unconstrained sequence's registration noise (2 suits soft-bodied
        captures), but blur the motion across joints a few rings wide.
    sequence_split_gain : float
        Global mode: after the frame loop, a cluster is cut in two (2-motion k-means over
        the sequence) when the cut divides its rigid residual by at least this factor
        (``rigidseg.dynamic.sequence``); 0 disables it (the paper's behaviour).
    sequence_merge_gain : float or None
        Global mode: after that split, adjacent clusters merge while one rigid motion
        explains each of them within this factor of its own rigid residual over the
        sequence (``rigidseg.dynamic.sequence.merge_by_fit``), lowest factor first; 0 disables
        it. Undoes splits of soft parts that no joint justifies. None: 0 on dynamic
        meshes, 3 on the tracked points of unconstrained sequences
        (:meth:`Params.resolve`).
    kmeans_restarts : int
        Seeded k-means++ restarts per split.
    seed : int
        Seed of k-means++; the same input and seed give identical labels.
    frames : str or None
        ``START:STOP:STEP`` selection of input frames (Python slice semantics).
    match_patch_radii : tuple of float
        Registration of unconstrained sequences (the ``match_`` fields are
        :class:`rigidseg.unconstrained.matching.MatchOptions`): patch radii, coarse to fine, as fractions
        of sqrt(surface area); 0 is a rigid level. :func:`rigidseg.segment` registers
        with these fields unless it is given ``match_options``.
    match_iterations_per_level : int
        Registration: ICP iterations (correspondence updates) per level.
    match_rigidity_weight : float
        Registration: weight of the rigidity term relative to the data term.
    match_robust_rigidity : float
        Registration: Cauchy scale of a robust rigidity term, in medians of the patch
        pairs' disagreement, so patches either side of an articulation may move apart
        (0: quadratic).
    match_point_to_point_weight : float
        Registration: point-to-point share of the data term (the rest is point-to-plane).
    match_target_to_source_weight : float
        Registration: weight of the target-to-source pairs relative to the
        source-to-target pairs (0: none).
    match_max_normal_angle_deg : float
        Registration: a pair's weight falls to 0 at this angle between its normals (degrees).
    match_max_distance_factor : float
        Registration: a pair's weight falls to 0 at this distance, in the level's patch radius.
    match_prediction : {"velocity", "none"}
        Registration: pair k also starts from pair k-1's motion and keeps the start that
        fits better (``velocity``), or the pairs are registered independently, in parallel
        (``none``, the paper's).
    """

    mode: str = "time-varying"
    sequence: str = "auto"
    window: int = 5
    motion: str = "cumulative"
    distance: str = "log"
    length_unit: str = "auto"
    eps: float = 1e-3
    edge_unit: str = "surface"
    min_cluster_size: float = 0.008
    eigengap_mode: str = "relative"
    eigengap_threshold: Optional[float] = None
    max_clusters: int = 12
    num_clusters: Optional[int] = None
    merge_threshold: float = 1e-3
    skip_rigid: bool = True
    rigid_tolerance: float = 7e-4
    recheck_growth: float = 1.2
    recheck_frames: Optional[int] = None
    cut_contrast: float = 4.0
    split_passes: int = 1
    boundary_factor: float = 0.5
    boundary: str = "motion"
    sequence_refine: str = "graphcut"
    sequence_assign: str = "auto"
    retry_eigengap_threshold: float = 2.0
    sequence_refine_frames: int = 64
    sequence_refine_converged: Optional[float] = None
    sequence_split_gain: float = 5.0
    sequence_merge_gain: Optional[float] = None
    fit_rings: int = 1
    unconstrained_method: str = "track"
    unconstrained_boundaries: str = "surface"
    unconstrained_tracking: str = "template"
    time_varying_method: str = "global-merge"
    window_merge_ratio: float = 1.25
    window_merge_tolerance: float = 1.4e-3
    window_merge_bridges: bool = True
    window_merge_soft_ratio: Optional[float] = None
    window_merge_gate: float = 10.0
    switch_cost: float = 2.5
    kmeans_restarts: int = 4
    seed: int = 0
    frames: Optional[str] = None
    # the registration of unconstrained sequences: rigidseg.unconstrained.matching.MatchOptions without "match_"
    match_patch_radii: Tuple[float, ...] = (0.0, 0.2, 0.1, 0.05, 0.025)
    match_iterations_per_level: int = 4
    match_rigidity_weight: float = 0.3
    match_robust_rigidity: float = 0.0
    match_point_to_point_weight: float = 0.1
    match_target_to_source_weight: float = 0.5
    match_max_normal_angle_deg: float = 60.0
    match_max_distance_factor: float = 1.0
    match_prediction: str = "velocity"

    def validate(self) -> "Params":
        """Check every value; raise :class:`InputError` naming the first bad parameter."""
        validate_params(self)
        return self

    def to_dict(self) -> dict:
        """Plain dict, as stored in summary.json."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: Mapping) -> "Params":
        """Build from a dict (any mapping); unknown keys are an error."""
        if not isinstance(values, Mapping):
            raise InputError(f"parameters must be a mapping of names to values, got {type(values).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        retired = sorted(set(values) & set(RETIRED))
        if retired:
            raise InputError(retired_message(retired[0]))
        unknown = sorted(map(str, set(values) - names))
        if unknown:
            raise InputError(f"unknown parameter(s): {', '.join(unknown)}")
        return cls(**dict(values)).validate()

    @classmethod
    def from_summary(cls, path: "str | Path") -> "Params":
        """Parameters of an earlier run, read from its summary.json (or the folder)."""
        path = Path(path)
        if path.is_dir():
            path = path / "summary.json"
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise InputError(f"{path}: no such file") from None
        except (OSError, ValueError) as exc:
            raise InputError(f"{path}: not a readable JSON file ({exc})") from None
        if not isinstance(data, dict) or not isinstance(data.get("params", data), dict):
            raise InputError(f"{path}: no 'params' object")
        values = dict(data.get("params", data))
        resolved = data.get("resolved_params") if isinstance(data.get("resolved_params"), dict) else {}
        for old, new in RETIRED.items():  # an earlier release's run: the values it used
            if old in values:
                del values[old]
                if new is not None and new in resolved:
                    values[new] = resolved[new]
        return cls.from_dict(values)

    def replace(self, **changes: Any) -> "Params":
        """A copy with some values changed (validated)."""
        return dataclasses.replace(self, **changes).validate()

    def resolve(self, kind: str) -> "Params":
        """Every value that depends on what is segmented, decided here and nowhere else.

        Parameters
        ----------
        kind : {"dynamic", "tracked", "transfer"}
            A dynamic mesh; the tracked points of an unconstrained sequence
            (``unconstrained_method = "track"``); an unconstrained sequence segmented
            frame by frame (``"transfer"``).

        Returns
        -------
        Params
            With no ``None`` or ``"auto"`` left in the fields that depend on ``kind``.
            Resolving twice gives the same values.

        Notes
        -----
        Registration noise compresses the spectrum and keeps boundary vertices moving, so
        unconstrained input uses its own eigengap threshold and convergence fraction.
        Frame 0 of an unconstrained sequence is an arbitrary triangulation, so the
        tracked points recheck clusters left whole (``recheck_frames``) and merge by fit
        (``sequence_merge_gain``); their registration noise makes rigid parts look soft,
        so the window merges' soft test is off.

        Examples
        --------
        >>> p = Params().resolve("tracked")
        >>> p.recheck_frames, p.sequence_merge_gain, p.sequence_assign
        (10, 3.0, 'skinning')
        >>> Params().resolve("dynamic").window_merge_soft_ratio
        2.5
        """
        if kind not in KINDS:
            raise InputError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
        auto = AUTO[kind]
        changes = {name: auto[name] for name in auto if getattr(self, name) is None}
        if self.sequence_assign == "auto":
            changes["sequence_assign"] = "rigid" if kind == "transfer" else "skinning"
        if kind == "tracked":
            changes["sequence"] = "dynamic"
        return self.replace(**changes)

    @classmethod
    def preset(cls, name: str, **changes: Any) -> "Params":
        """The parameters of a named preset (:data:`PRESETS`), with ``changes`` on top.

        ``"paper"`` is the method of Arcila et al. as the report describes it: the
        frame-by-frame loop of merges (time-varying mode) and spectral splits on the
        Shi-Malik Laplacian, the labels carried frame to frame, none of rigidseg's
        additions (whole-sequence stage, boundary refinement, skinning assignment,
        window merges, temporal smoothing), and the paper's 5% minimum cluster size.

        Examples
        --------
        >>> Params.preset("paper").time_varying_method
        'stream'
        """
        if name not in PRESETS:
            raise InputError(f"preset must be one of {', '.join(sorted(PRESETS))}, got {name!r}")
        return cls(**{**PRESETS[name], **changes}).validate()
