"""Cluster colours (sRGB bytes and linear light), vertex normals, and cluster-coloured PLY meshes."""
from __future__ import annotations

from pathlib import Path
from typing import Union

import numpy as np

from .atomic import atomic_file


def cluster_colors(labels: np.ndarray) -> np.ndarray:
    """An RGB colour (uint8) per vertex that depends only on its cluster id.

    The same id has the same colour in every frame and every run (a hash of the id
    through the golden-ratio hue sequence); label -1 is grey.
    """
    labels = np.asarray(labels, dtype=np.int64)
    hue = (labels * 0.6180339887498949 + 0.13) % 1.0
    sat = 0.55 + 0.35 * ((labels * 7) % 3) / 2.0
    val = 0.95 - 0.25 * ((labels * 5) % 2)
    rgb = _hsv_to_rgb(hue, sat, val)
    rgb[labels < 0] = 0.6
    return np.round(rgb * 255).astype(np.uint8)


def srgb_to_linear(srgb: np.ndarray) -> np.ndarray:
    """sRGB components in [0, 1] to linear light (IEC 61966-2-1), as glTF's ``COLOR_0``
    and Blender's float colour attributes hold them."""
    c = np.asarray(srgb, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_colors(labels: np.ndarray) -> np.ndarray:
    """:func:`cluster_colors` in linear light, float64 ``(V, 3)`` in [0, 1]: the same
    colour on screen once a viewer applies the sRGB transfer (glTF, USD, Blender)."""
    return srgb_to_linear(cluster_colors(labels) / 255.0)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals ``(V, 3)`` (+z where a vertex has no face)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    idx = f.T.ravel()
    out = np.stack([np.bincount(idx, weights=np.tile(n[:, d], 3), minlength=len(v)) for d in range(3)], axis=1)
    length = np.linalg.norm(out, axis=1)
    out[length == 0] = (0.0, 0.0, 1.0)
    length[length == 0] = 1.0
    return out / length[:, None]


def _hsv_to_rgb(h, s, v):
    i = np.floor(h * 6).astype(int) % 6
    f = h * 6 - np.floor(h * 6)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    table = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)]
    out = np.empty(h.shape + (3,))
    for k, (r, g, b) in enumerate(table):
        m = i == k
        out[m, 0], out[m, 1], out[m, 2] = np.broadcast_to(r, h.shape)[m], np.broadcast_to(g, h.shape)[m], np.broadcast_to(b, h.shape)[m]
    return out


def write_colored_ply(path: Union[str, Path], vertices: np.ndarray, faces: np.ndarray,
                      labels: np.ndarray) -> None:
    """Binary little-endian PLY with per-vertex colour and a ``cluster`` property."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int32)
    colors = cluster_colors(labels)
    vdtype = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("red", "u1"), ("green", "u1"),
                       ("blue", "u1"), ("cluster", "<i4")])
    vrec = np.empty(len(vertices), dtype=vdtype)
    vrec["x"], vrec["y"], vrec["z"] = vertices.T
    vrec["red"], vrec["green"], vrec["blue"] = colors.T
    vrec["cluster"] = np.asarray(labels, dtype=np.int32)
    frec = np.empty(len(faces), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    frec["n"] = 3
    frec["v"] = faces
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(vertices)}\n"
        "property double x\nproperty double y\nproperty double z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty int cluster\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    with atomic_file(path) as fh:
        fh.write(header.encode("ascii"))
        fh.write(vrec.tobytes())
        fh.write(frec.tobytes())
