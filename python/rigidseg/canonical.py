"""The canonical frame: every sequence is segmented centred and at unit surface area.

A segmentation must depend on how the surface moves, not on the units it was exported
in or where it stands. :class:`Similarity` maps the input to a canonical frame where
frame 0's surface has its area-weighted centroid at the origin and unit area; every
stage of the method runs there, so no length threshold can see the model's units or
placement, and motions are mapped back to the input's units at the end.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .errors import InputError
from .io import Mesh, MeshSequence

__all__ = ["Similarity", "CanonicalSequence", "surface_moments", "moment_diagonal", "vertex_masses"]


def surface_moments(vertices: np.ndarray, faces: np.ndarray):
    """Area, area-weighted centroid and radius of gyration of a triangle surface.

    The centroid and the second moment are those of the surface itself (each triangle
    integrated exactly), so they do not depend on how the surface is triangulated.

    Returns
    -------
    area : float
    centroid : (3,) float64
    radius : float
        ``sqrt(mean |x - centroid|^2)`` over the surface.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if f.size == 0:
        return 0.0, np.zeros(3), 0.0
    origin = v[f[0, 0]]  # shifted first: coordinates far from the origin keep their digits
    a, b, c = v[f[:, 0]] - origin, v[f[:, 1]] - origin, v[f[:, 2]] - origin
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    area = float(areas.sum())
    if not area > 0:
        return 0.0, origin.copy(), 0.0
    mid = (a + b + c) / 3.0
    centroid = (areas[:, None] * mid).sum(axis=0) / area
    # exact second moment of a triangle about its own centroid: (|a|^2+|b|^2+|c|^2 - 3|m|^2) / 12 per area
    a0, b0, c0 = a - mid, b - mid, c - mid
    spread = ((a0 * a0).sum(1) + (b0 * b0).sum(1) + (c0 * c0).sum(1)) / 12.0
    second = (areas * (spread + ((mid - centroid) ** 2).sum(1))).sum() / area
    return area, origin + centroid, float(np.sqrt(max(second, 0.0)))


@dataclass(frozen=True)
class Similarity:
    """``x -> (x - center) / scale``: the input's frame 0 to the canonical frame.

    Attributes
    ----------
    center : (3,) float64
        Frame 0's area-weighted centroid, in input units.
    scale : float
        ``sqrt`` of frame 0's surface area, in input units.
    """

    center: np.ndarray
    scale: float

    @classmethod
    def of_mesh(cls, vertices: np.ndarray, faces: np.ndarray, where: str = "frame 0") -> "Similarity":
        """The similarity that centres frame 0 and gives it unit area."""
        area, centroid, _ = surface_moments(vertices, faces)
        if not (np.isfinite(area) and area > 0):
            raise InputError(f"{where}: the surface has zero area (every triangle is degenerate)")
        scale = float(np.sqrt(area))
        if not (np.isfinite(scale) and scale > 0 and np.all(np.isfinite(centroid))):
            raise InputError(f"{where}: the surface's size is out of floating-point range")
        return cls(center=np.asarray(centroid, dtype=np.float64), scale=scale)

    @classmethod
    def identity(cls) -> "Similarity":
        return cls(center=np.zeros(3), scale=1.0)

    def points(self, x: np.ndarray) -> np.ndarray:
        """Input points ``(..., 3)`` in the canonical frame."""
        return (np.asarray(x, dtype=np.float64) - self.center) / self.scale

    def vectors(self, d: np.ndarray) -> np.ndarray:
        """Input displacements ``(..., 3)`` in the canonical frame."""
        return np.asarray(d, dtype=np.float64) / self.scale

    def lengths_to_input(self, x):
        """Canonical lengths (residuals) in input units."""
        return None if x is None else np.asarray(x, dtype=np.float64) * self.scale

    def transforms_to_input(self, T: Optional[np.ndarray]) -> Optional[np.ndarray]:
        """Rigid transforms ``(..., 4, 4)`` of the canonical frame as transforms of the input.

        ``S^-1 T S`` with ``S x = (x - c) / s``: the rotation is unchanged, the translation
        becomes ``s t + c - R c``.
        """
        if T is None:
            return None
        T = np.array(T, dtype=np.float64, copy=True)
        R = T[..., :3, :3]
        T[..., :3, 3] = self.scale * T[..., :3, 3] + self.center - R @ self.center
        return T


class CanonicalSequence(MeshSequence):
    """A sequence read through a :class:`Similarity` (frame 0's similarity by default)."""

    def __init__(self, base: MeshSequence, similarity: Optional[Similarity] = None):
        self.base = base
        self.keys = list(base.keys)
        self.source = base.source
        self._first: Optional[Mesh] = None
        if similarity is None:
            v0, f0 = base.read(0)
            self._first = (v0, f0)
            similarity = Similarity.of_mesh(v0, f0, base.describe(0))
        self.similarity = similarity

    def read(self, index: int) -> Mesh:
        if index == 0 and self._first is not None:
            v, f = self._first
        else:
            v, f = self.base.read(index)
        return self.similarity.points(v), f

    def describe(self, index: int) -> str:
        return self.base.describe(index)

    def iter_frames(self, prefetch: int = 2):
        s = self.similarity
        for i, (v, f) in enumerate(self.base.iter_frames(prefetch)):
            yield s.points(v), f


def moment_diagonal(vertices: np.ndarray, faces: np.ndarray) -> float:
    """The diagonal of the box that has the surface's second moments, ``2 sqrt(3) r_g``.

    A stand-in for the bounding-box diagonal that does not change when the model is
    rotated or re-triangulated (a uniform box of sides a, b, c has
    ``r_g^2 = (a^2 + b^2 + c^2) / 12``, so for it the two are equal).
    """
    _, _, radius = surface_moments(vertices, faces)
    return float(2.0 * np.sqrt(3.0) * radius)


def vertex_masses(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Every vertex's share of the surface area: a third of each triangle around it
    (0 for a vertex on no face). Sizes measured with it do not depend on how densely or
    evenly the surface is triangulated."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    mass = np.zeros(len(v))
    if f.size:
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        third = np.linalg.norm(np.cross(b - a, c - a), axis=1) / 6.0
        for k in range(3):
            mass += np.bincount(f[:, k], weights=third, minlength=len(v))
    return mass
