"""What frame matching is given and gives: the registration's options
(:class:`MatchOptions`) and one frame pair's result (:class:`PairMatch`).

Also the name of the matches file and the frames every matching function accepts (a
:class:`rigidseg.io.MeshSequence` or a list of ``(vertices, faces)``, :func:`frames_of`).
Importable from :mod:`rigidseg.unconstrained.matching` too.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Optional, Tuple

import numpy as np

from ..errors import InputError
from ..params import Params

__all__ = ["MatchOptions", "PairMatch", "MATCHES_FILE", "PREDICTIONS", "frames_of"]

MATCHES_FILE = "matches.npz"
PREDICTIONS = ("velocity", "none")
Mesh = Tuple[np.ndarray, np.ndarray]


@dataclasses.dataclass
class MatchOptions:
    """Registration options (the C++ ``RegisterOptions``; defaults documented there).

    Attributes
    ----------
    patch_radii : tuple of float
        Coarse-to-fine patch radii as fractions of sqrt(surface area); 0 is a rigid level.
    iterations_per_level : int
    rigidity_weight : float
    robust_rigidity : float
        Cauchy scale of the robust rigidity term, in medians of the pairs' disagreement
        (0: quadratic); see ``RegisterOptions::robust_rigidity``.
    point_to_point_weight : float
    target_to_source_weight : float
    max_normal_angle_deg : float
    max_distance_factor : float
    threads : int
        OpenMP threads per registration (0: the OpenMP default). Jobs run through an
        executor use 1 unless set.
    prediction : {"velocity", "none"}
        Second start of pair k from pair k-1's displacements (see the module notes);
        ``"none"``: independent pairs (the paper's), run in parallel.
    """

    # the defaults are Params' match_* fields: one place decides them
    patch_radii: Tuple[float, ...] = Params.match_patch_radii
    iterations_per_level: int = Params.match_iterations_per_level
    rigidity_weight: float = Params.match_rigidity_weight
    robust_rigidity: float = Params.match_robust_rigidity
    point_to_point_weight: float = Params.match_point_to_point_weight
    target_to_source_weight: float = Params.match_target_to_source_weight
    max_normal_angle_deg: float = Params.match_max_normal_angle_deg
    max_distance_factor: float = Params.match_max_distance_factor
    threads: int = 0
    prediction: str = Params.match_prediction

    def validate(self) -> "MatchOptions":
        if self.prediction not in PREDICTIONS:
            raise InputError(f"prediction must be one of {', '.join(PREDICTIONS)}, got {self.prediction!r}")
        if not self.patch_radii:
            raise InputError("patch_radii must hold at least one radius")
        if any(r < 0 for r in self.patch_radii):
            raise InputError(f"patch_radii must be >= 0, got {tuple(self.patch_radii)}")
        if self.iterations_per_level < 1:
            raise InputError(f"iterations_per_level must be >= 1, got {self.iterations_per_level}")
        for name in ("rigidity_weight", "robust_rigidity", "point_to_point_weight", "target_to_source_weight"):
            if getattr(self, name) < 0:
                raise InputError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 < self.max_normal_angle_deg <= 180:
            raise InputError(f"max_normal_angle_deg must be in (0, 180], got {self.max_normal_angle_deg}")
        if not self.max_distance_factor > 0:
            raise InputError(f"max_distance_factor must be > 0, got {self.max_distance_factor}")
        return self

    @classmethod
    def from_params(cls, params, **changes) -> "MatchOptions":
        """The options recorded in a :class:`rigidseg.Params` (its ``match_*`` fields), with
        ``changes`` (e.g. ``threads``) on top; so summary.json holds the registration too."""
        values = {f.name: getattr(params, f"match_{f.name}") for f in dataclasses.fields(cls)
                  if hasattr(params, f"match_{f.name}")}
        return cls(**{**values, **changes}).validate()

    def to_core(self):
        from .. import _core

        o = _core.RegisterOptions()
        for f in dataclasses.fields(self):
            if f.name == "prediction":  # chosen by the sequence loop, not a registration option
                continue
            value = getattr(self, f.name)
            setattr(o, f.name, list(value) if f.name == "patch_radii" else value)
        return o


@dataclasses.dataclass
class PairMatch:
    """Matching of frame k onto frame k+1.

    Attributes
    ----------
    registered : (V_k, 3) float64 -- F'_k
    forward : (V_k,) int64 -- vertex of F'_k -> nearest vertex of F_k+1
    backward : (V_k+1,) int64 -- vertex of F_k+1 -> nearest vertex of F'_k
    source : (V_k, 3) float64 or None -- frame k's vertices (for displacements)
    seconds : float -- registration wall time (0 when loaded)
    used_prediction : bool -- the registration kept its predicted start (not saved)
    """

    registered: np.ndarray
    forward: np.ndarray
    backward: np.ndarray
    source: Optional[np.ndarray] = None
    seconds: float = 0.0
    used_prediction: bool = False

    @property
    def displacements(self) -> np.ndarray:
        """``registered - source``, (V_k, 3)."""
        if self.source is None:
            raise InputError("this match has no source vertices; displacements need frame k")
        return self.registered - self.source


def frames_of(frames) -> Tuple[int, Callable[[int], Mesh]]:
    """The number of frames and a reader of frame ``i``'s ``(vertices, faces)``, for a
    :class:`rigidseg.io.MeshSequence` or a list of meshes."""
    if hasattr(frames, "read") and hasattr(frames, "__len__"):
        return len(frames), frames.read
    frames = list(frames)
    return len(frames), lambda i: frames[i]
