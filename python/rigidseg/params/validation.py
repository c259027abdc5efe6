"""The allowed values of every parameter, and the checks of :meth:`Params.validate`."""
from __future__ import annotations

import math
from typing import Any, Callable

from ..errors import InputError

MODES = ("time-varying", "global")
SEQUENCE_KINDS = ("auto", "dynamic", "unconstrained")
DISTANCES = ("log", "frobenius", "residual")
MOTIONS = ("cumulative", "incremental")
LENGTH_UNITS = ("auto", "bbox", "edge")
EIGENGAP_MODES = ("relative", "absolute")
BOUNDARY_MODES = ("motion", "none")
PREDICTIONS = ("velocity", "none")

#: Most rings in a per-vertex fit (the neighbourhoods, and their memory, grow with the square).
MAX_RINGS = 10

#: Largest value of an integer parameter (the C++ core takes 32-bit counts).
MAX_INT = 2**31 - 1


def validate_params(p) -> None:
    """Check every value of a :class:`~rigidseg.params.Params` (:meth:`Params.validate`).

    Parameters
    ----------
    p : Params
        Checked field by field; ``match_patch_radii`` is made a tuple.

    Raises
    ------
    InputError
        Naming the first bad parameter.
    """
    _choice("mode", p.mode, MODES)
    _choice("sequence", p.sequence, SEQUENCE_KINDS)
    _choice("distance", p.distance, DISTANCES)
    _choice("motion", p.motion, MOTIONS)
    _choice("length_unit", p.length_unit, LENGTH_UNITS)
    _choice("edge_unit", p.edge_unit, ("surface", "edge"))
    _choice("eigengap_mode", p.eigengap_mode, EIGENGAP_MODES)
    _choice("boundary", p.boundary, BOUNDARY_MODES)
    _int("window", p.window, 2)
    _int("max_clusters", p.max_clusters, 2)
    _int("kmeans_restarts", p.kmeans_restarts, 1, 1000)
    _choice("sequence_refine", p.sequence_refine, ("graphcut", "naive", "none"))
    _choice("sequence_assign", p.sequence_assign, ("auto", "skinning", "rigid"))
    _int("sequence_refine_frames", p.sequence_refine_frames, 2)
    _int("seed", p.seed, 0, 2**63 - 1)
    _int("split_passes", p.split_passes, 1)
    _int("fit_rings", p.fit_rings, 1, MAX_RINGS)
    _choice("time_varying_method", p.time_varying_method, ("global-merge", "stream"))
    _choice("unconstrained_method", p.unconstrained_method, ("track", "transfer"))
    _choice("unconstrained_boundaries", p.unconstrained_boundaries, ("surface", "tracked"))
    _choice("unconstrained_tracking", p.unconstrained_tracking, ("template", "chain"))
    _positive("window_merge_tolerance", p.window_merge_tolerance, allow_zero=True)
    _positive("switch_cost", p.switch_cost, allow_zero=True)
    if p.sequence_refine_converged is not None:
        _number("sequence_refine_converged", p.sequence_refine_converged, lambda v: 0 <= v < 1, "a fraction in [0, 1)")
    _positive("retry_eigengap_threshold", p.retry_eigengap_threshold, allow_zero=True)
    _number("window_merge_ratio", p.window_merge_ratio, lambda v: v >= 1, "a number >= 1")
    _number("boundary_factor", p.boundary_factor, lambda v: 0 < v <= 1, "a number in (0, 1]")
    _positive("eps", p.eps)
    if p.eigengap_threshold is not None:
        _positive("eigengap_threshold", p.eigengap_threshold, allow_zero=True)
    _positive("merge_threshold", p.merge_threshold, allow_zero=True)
    _positive("rigid_tolerance", p.rigid_tolerance, allow_zero=True)
    _positive("cut_contrast", p.cut_contrast, allow_zero=True)
    _positive("sequence_split_gain", p.sequence_split_gain, allow_zero=True)
    if 0 < p.sequence_split_gain <= 1:
        raise InputError(f"sequence_split_gain must be 0 (off) or above 1, got {p.sequence_split_gain!r}")
    _positive("recheck_growth", p.recheck_growth, allow_zero=True)
    if p.recheck_frames is not None:
        _int("recheck_frames", p.recheck_frames, 0)
    if p.sequence_merge_gain is not None:
        _positive("sequence_merge_gain", p.sequence_merge_gain, allow_zero=True)
        if 0 < p.sequence_merge_gain <= 1:
            raise InputError(f"sequence_merge_gain must be 0 (off) or above 1, got {p.sequence_merge_gain!r}")
    _number("min_cluster_size", p.min_cluster_size, lambda v: 0 <= v < 0.5, "a fraction in [0, 0.5)")
    if p.num_clusters is not None:
        _int("num_clusters", p.num_clusters, 1)
        if p.mode != "global":
            raise InputError("num_clusters is only available in global mode (--mode global)")
    if not isinstance(p.skip_rigid, bool):
        raise InputError(f"skip_rigid must be true or false, got {p.skip_rigid!r}")
    if p.window_merge_soft_ratio is not None:
        _number("window_merge_soft_ratio", p.window_merge_soft_ratio, lambda v: v == 0 or v >= 1,
                "0 (off) or a number >= 1")
    _number("window_merge_gate", p.window_merge_gate, lambda v: v == 0 or v > 1, "0 (off) or a number > 1")
    if not isinstance(p.window_merge_bridges, bool):
        raise InputError(f"window_merge_bridges must be true or false, got {p.window_merge_bridges!r}")
    if p.frames is not None:
        parse_frames(p.frames)
    _validate_match(p)

def _validate_match(p) -> None:
    """The registration's fields (``match_*``)."""
    radii = p.match_patch_radii
    if (not isinstance(radii, (list, tuple)) or not radii
            or not all(_finite(r) and r >= 0 for r in radii)):
        raise InputError(f"match_patch_radii must be a non-empty list of non-negative numbers, got {shown(radii)}")
    p.match_patch_radii = tuple(radii)  # a JSON list read back gives equal Params
    _int("match_iterations_per_level", p.match_iterations_per_level, 1, 1000)
    for name in ("match_rigidity_weight", "match_robust_rigidity", "match_point_to_point_weight",
                 "match_target_to_source_weight"):
        _positive(name, getattr(p, name), allow_zero=True)
    _number("match_max_normal_angle_deg", p.match_max_normal_angle_deg, lambda v: 0 < v <= 180,
            "a number in (0, 180]")
    _positive("match_max_distance_factor", p.match_max_distance_factor)
    _choice("match_prediction", p.match_prediction, PREDICTIONS)


def parse_frames(text: str) -> slice:
    """Parse ``START:STOP:STEP`` (any part may be empty) into a slice."""
    parts = str(text).split(":")
    if len(parts) > 3:
        raise InputError(f"frames must be START:STOP:STEP, got {text!r}")
    try:
        values = [int(p) if p.strip() else None for p in parts]
    except ValueError:
        raise InputError(f"frames must be START:STOP:STEP with integers, got {text!r}") from None
    if len(values) == 1:  # a single index selects one frame
        return slice(values[0], None if values[0] == -1 else values[0] + 1)
    if len(values) == 3 and values[2] is not None and values[2] <= 0:
        raise InputError(f"frames STEP must be positive, got {text!r}")
    return slice(*values)


def _choice(name: str, value: Any, allowed: tuple) -> None:
    """One of the strings ``allowed``."""
    if not isinstance(value, str) or value not in allowed:
        raise InputError(f"{name} must be one of {', '.join(allowed)}; got {shown(value)}")


def _int(name: str, value: Any, minimum: int, maximum: int = MAX_INT) -> None:
    """An integer (not a bool) from ``minimum`` to ``maximum``."""
    if isinstance(value, bool) or not isinstance(value, int) or not minimum <= value <= maximum:
        raise InputError(f"{name} must be an integer from {minimum} to {maximum}, got {shown(value)}")


def _number(name: str, value: Any, ok: Callable[[float], bool], what: str) -> None:
    """A finite number (not a bool) for which ``ok`` holds; ``what`` says which in the message."""
    if not _finite(value) or not ok(value):
        raise InputError(f"{name} must be {what}, got {shown(value)}")


def _finite(value: Any) -> bool:
    """A real number that float64 holds and that is finite (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int beyond float64
        return False


def shown(value: Any) -> str:
    """``value`` for a message, shortened (an int of 400 digits is not shown whole)."""
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:12]}... ({len(text)} characters)"


def _positive(name: str, value: Any, allow_zero: bool = False) -> None:
    """A finite number above 0 (or at least 0 with ``allow_zero``)."""
    ok = _finite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        raise InputError(f"{name} must be a {'non-negative' if allow_zero else 'positive'} number, got {shown(value)}")
