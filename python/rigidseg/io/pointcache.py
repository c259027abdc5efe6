"""Blender point caches: ``.pc2`` (little-endian, ``POINTCACHE2`` header) and ``.mdd``
(big-endian, LightWave/Blender), with the faces from one mesh file whose vertex order is
the cache's (``faces=`` or a mesh file of the same stem beside it)."""
from __future__ import annotations

import struct

import numpy as np

from ..errors import InputError
from .cached import CachedSequence, FacesLike, PathLike, check_file, faces_for

PC2_SIGNATURE = b"POINTCACHE2\0"


def read_pc2(path: PathLike, faces: FacesLike = None) -> CachedSequence:
    """Frames of a Blender/3ds Max PC2 point cache, with the faces of a mesh file.

    The format: a 32-byte little-endian header (``char[12] "POINTCACHE2\\0"``,
    ``int32 version = 1``, ``int32 points``, ``float32 start frame``,
    ``float32 sample rate``, ``int32 samples``), then ``samples x points x 3``
    float32 coordinates. ``times`` holds ``start + i * rate`` (in frames).
    """
    path = check_file(path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        header = fh.read(32)
    if len(header) < 32 or header[:12] != PC2_SIGNATURE:
        raise InputError(f"{path}: not a PC2 point cache (no 'POINTCACHE2' signature)")
    version, points, start, rate, samples = struct.unpack("<iiffi", header[12:32])
    if version != 1:
        raise InputError(f"{path}: PC2 version {version}, only version 1 is supported")
    if points <= 0 or samples <= 0:
        raise InputError(f"{path}: the header gives {points} points and {samples} samples")
    need = 32 + 12 * points * samples
    if size < need:
        raise InputError(f"{path}: truncated: the header gives {samples} samples of {points} points "
                         f"({need} bytes), the file has {size}")
    vertices = np.memmap(path, dtype="<f4", mode="r", offset=32, shape=(samples, points, 3))
    times = start + rate * np.arange(samples)
    return CachedSequence(vertices, faces_for(path, faces, points), str(path.resolve()), times=times)


def read_mdd(path: PathLike, faces: FacesLike = None) -> CachedSequence:
    """Frames of an MDD point cache (LightWave, Blender), with the faces of a mesh file.

    The format, big-endian: ``int32 frames``, ``int32 points``, ``float32 times[frames]``
    (seconds), then ``frames x points x 3`` float32 coordinates.
    """
    path = check_file(path)
    size = path.stat().st_size
    with open(path, "rb") as fh:
        header = fh.read(8)
    if len(header) < 8:
        raise InputError(f"{path}: not an MDD point cache (shorter than its 8-byte header)")
    frames, points = struct.unpack(">ii", header)
    need = 8 + 4 * frames + 12 * frames * points if frames > 0 and points > 0 else -1
    if frames <= 0 or points <= 0 or size != need:
        raise InputError(f"{path}: not an MDD point cache: the header gives {frames} frames of {points} "
                         f"points ({need} bytes), the file has {size} bytes")
    times = np.fromfile(path, dtype=">f4", count=frames, offset=8).astype(np.float64)
    vertices = np.memmap(path, dtype=">f4", mode="r", offset=8 + 4 * frames, shape=(frames, points, 3))
    return CachedSequence(vertices, faces_for(path, faces, points), str(path.resolve()), times=times)
