"""Writers for users' tools: cluster-coloured PLY meshes."""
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
