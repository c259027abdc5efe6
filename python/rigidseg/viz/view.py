"""A self-contained HTML viewer of a segmentation: one file, offline, no server.

The page draws with WebGL (``rigidseg/web/viewer.js``, package data): perspective,
orbit (drag), pan (shift- or right-drag), zoom (wheel), smooth shading with per-vertex
normals, as many pixels as the screen has (HiDPI), and picking (click a vertex: its
cluster's id, size and residual). It shows each frame coloured by cluster (the colours
of :func:`rigidseg.colors.cluster_colors`, the same for an id in every frame and in the
PNG/PLY outputs), play/pause, a frame slider, the cluster count, a legend (click a
cluster to highlight it), and the plots of :mod:`rigidseg.viz.plots` (click a plot to go to
a frame; a plot of more than 12 clusters shows the selected cluster's line, fewer get a
legend).

What the page holds (``#rigidseg-data``, JSON): positions quantised to 16 bits over the
sequence's bounding box; a frame on the same mesh as the frame before it stores the
zigzag-coded difference from it; all values' low bytes, then all high bytes; the lot
zlib-compressed and base64-encoded (the browser inflates it with
``DecompressionStream``). Faces (uint32) and each distinct labelling (uint16 palette
indices) are compressed alike. Played back, a frame costs the GPU its 16-bit positions
and 8-bit normals once (9 bytes per vertex); every frame shown once stays on the GPU.

Large sequences stay usable: meshes with more than ``max_faces`` faces are decimated for
display (vertex clustering on a grid, the same for every frame of a dynamic mesh) and
sequences longer than ``max_frames`` are strided; the page says so.

Examples
--------
>>> import os, tempfile, rigidseg
>>> from rigidseg.datasets.synthetic import two_boxes
>>> from rigidseg.viz.view import write_view
>>> V, F, _ = two_boxes(num_frames=6)
>>> seg = rigidseg.segment(V, faces=F)
>>> path = write_view(seg, rigidseg.load_sequence(V, faces=F), os.path.join(tempfile.mkdtemp(), "view.html"))
>>> open(path).read().count("<script>")
2
"""
from __future__ import annotations

import base64
import html
import json
import re
import zlib
from importlib import resources
from pathlib import Path
from typing import Dict, Optional, Tuple, Union

import numpy as np

from ..errors import InputError
from ..colors import cluster_colors

MAX_FACES = 100000
MAX_FRAMES = 150


def _packed(array: np.ndarray) -> str:
    """zlib-compressed, base64-encoded bytes of ``array`` (the page inflates them)."""
    return base64.b64encode(zlib.compress(np.ascontiguousarray(array).tobytes(), 9)).decode("ascii")


RAW, DELTA, RIGID = 0, 1, 2  # how a frame's positions are coded (see encode_positions)


def dequantised(q: np.ndarray, lo: np.ndarray, rng: np.ndarray) -> np.ndarray:
    """Positions of uint16 ``q`` as the page computes them (same operations, same order)."""
    return lo + np.asarray(q, dtype=np.float64) / 65535.0 * rng


def rigid_prediction(previous: np.ndarray, palette: np.ndarray, motions: np.ndarray, lo: np.ndarray,
                     rng: np.ndarray) -> np.ndarray:
    """Frame ``k``'s quantised positions predicted from frame ``k - 1``'s: each vertex
    moved by its cluster's rigid transform to the next frame (``motions``: one float32
    3x4 row-major matrix per palette entry), then quantised. The page repeats this
    arithmetic exactly (IEEE doubles, left to right), so only the residual is stored."""
    p = dequantised(previous, lo, rng)
    m = motions.astype(np.float64)[palette]
    out = np.empty(p.shape, dtype=np.int64)
    for i in range(3):
        c = m[:, 4 * i] * p[:, 0] + m[:, 4 * i + 1] * p[:, 1] + m[:, 4 * i + 2] * p[:, 2] + m[:, 4 * i + 3]
        c = np.floor((c - lo[i]) / rng[i] * 65535 + 0.5)
        out[:, i] = np.minimum(np.where(c >= 0, c, 0), 65535)  # NaN -> 0, as the page does
    return out


def encode_positions(quantised, codes, predictions=None) -> str:
    """The page's position blob: per frame its uint16 values (``RAW``), or the zigzag
    coded difference from frame ``k - 1``'s values (``DELTA``) or from the rigid
    prediction of them (``RIGID``, ``predictions[k]``); then every value's low byte
    followed by every value's high byte, compressed.

    Examples
    --------
    >>> import numpy as np
    >>> q = [np.array([10, 65535], np.uint16), np.array([12, 0], np.uint16)]
    >>> len(encode_positions(q, [RAW, DELTA])) > 0
    True
    """
    parts = []
    for k, (q, code) in enumerate(zip(quantised, codes)):
        q = np.asarray(q, dtype=np.int64).ravel()
        if code != RAW:
            base = quantised[k - 1] if code == DELTA else predictions[k]
            diff = (q - np.asarray(base, dtype=np.int64).ravel()).astype(np.int16).astype(np.int32)
            q = (diff << 1) ^ (diff >> 15)  # zigzag: small magnitudes become small codes
        parts.append(q.astype(np.uint16))
    values = np.concatenate(parts) if parts else np.zeros(0, np.uint16)
    planes = np.concatenate([(values & 0xFF).astype(np.uint8), (values >> 8).astype(np.uint8)])
    return _packed(planes)


def _step_motion(seg, a: int, b: int):
    """The clusters' rigid motions from frame ``a`` to frame ``b > a``: frame ``a``'s
    ``to_next`` when ``b = a + 1``, else, for global results, ``T(b) T(a)^-1`` of the
    transforms from frame 0; None otherwise."""
    from ..segmentation import FrameMotion

    if b == a + 1 and seg.motions[a].to_next is not None:
        return seg.motions[a]
    if seg.global_transforms is None:
        return None
    T = np.asarray(seg.global_transforms)
    return FrameMotion(cluster_ids=np.asarray(seg.global_cluster_ids), to_next=T[:, b] @ np.linalg.inv(T[:, a]))


def _palette_motions(motion, lut_ids: np.ndarray) -> np.ndarray:
    """One 3x4 float32 matrix per palette entry: its cluster's ``to_next`` (identity for
    a cluster without one)."""
    out = np.tile(np.array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0], dtype=np.float32), (len(lut_ids), 1))
    rows = {int(c): j for j, c in enumerate(motion.cluster_ids)}
    for j, c in enumerate(lut_ids):
        if int(c) in rows:
            out[j] = motion.to_next[rows[int(c)], :3, :].astype(np.float32).ravel()
    return out


def grid_decimation(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> Optional[Tuple[np.ndarray, int, np.ndarray]]:
    """Vertex clustering on a grid so that at most ``max_faces`` faces remain.

    Returns
    -------
    None when the mesh is small enough, else ``(cell, num_cells, faces)``: the cell of
    every vertex ``(V,)``, the number of cells, and the faces between cells ``(F', 3)``.
    """
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) <= max_faces:
        return None
    v = np.asarray(vertices, dtype=np.float64)
    lo = v.min(axis=0)
    diag = float(np.linalg.norm(v.max(axis=0) - lo)) or 1.0

    def attempt(resolution: float):
        q = np.floor((v - lo) / (diag / resolution)).astype(np.int64)
        _, cell = np.unique(q, axis=0, return_inverse=True)
        cell = cell.ravel()
        f = cell[faces]
        alive = np.flatnonzero((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2]))
        first = np.unique(np.sort(f[alive], axis=1), axis=0, return_index=True)[1]
        return cell, alive[first]

    lo_r, hi_r = 2.0, 4.0 * np.sqrt(len(faces)) + 8
    best = None
    for _ in range(14):
        mid = np.sqrt(lo_r * hi_r)
        cell, kept = attempt(mid)
        if len(kept) <= max_faces:
            best, lo_r = (mid, cell, kept), mid
        else:
            hi_r = mid
    if best is None:
        cell, kept = attempt(lo_r)
    else:
        _, cell, kept = best
    # the surviving faces keep their original orientation; unused cells are dropped
    f = cell[faces[np.sort(kept)]]
    used, f = np.unique(f, return_inverse=True)
    remap = np.full(int(cell.max()) + 1, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return remap[cell], len(used), f.reshape(-1, 3)


class DisplayReducer:
    """Maps full-resolution frames to the displayed (decimated) ones."""

    def __init__(self, vertices0: np.ndarray, faces: np.ndarray, max_faces: int):
        dec = grid_decimation(vertices0, faces, max_faces)
        self.full_faces = len(faces)
        if dec is None:
            self.cell = None
            self.faces = np.asarray(faces, dtype=np.int64)
            self.count = len(vertices0)
        else:
            cell, self.count, self.faces = dec
            self.members = np.flatnonzero(cell >= 0)       # vertices on a displayed face
            self.cell = cell[self.members]
            self.weight = np.bincount(self.cell, minlength=self.count).astype(np.float64)
            self.rep = np.full(self.count, len(vertices0), dtype=np.int64)
            np.minimum.at(self.rep, self.cell, self.members)

    def positions(self, v: np.ndarray) -> np.ndarray:
        if self.cell is None:
            return v
        v = v[self.members]
        return np.stack([np.bincount(self.cell, weights=v[:, d], minlength=self.count) for d in range(3)],
                        axis=1) / self.weight[:, None]

    def labels(self, labels: np.ndarray) -> np.ndarray:
        return labels if self.cell is None else labels[self.rep]


def view_data(seg, sequence, truth=None, max_faces: int = MAX_FACES, max_frames: int = MAX_FRAMES,
              up: str = "y", title: Optional[str] = None) -> Dict[str, object]:
    """The JSON-ready content of the page (see :func:`build_view`)."""
    from .plots import plot_data

    if len(sequence) != len(seg):
        raise InputError(f"the sequence has {len(sequence)} frames, the result {len(seg)}")
    if up not in ("x", "y", "z"):
        raise InputError(f"up must be one of x, y, z; got {up!r}")
    if max_faces < 100 or max_frames < 1:
        raise InputError(f"max_faces must be >= 100 and max_frames >= 1, got {max_faces} and {max_frames}")
    n = len(seg)
    stride = max(1, int(np.ceil(n / max_frames)))
    shown = list(range(0, n, stride))
    if shown[-1] != n - 1 and len(shown) < max_frames:
        shown.append(n - 1)
    ids = sorted({int(c) for lab in seg.labels for c in np.unique(lab)})
    if len(ids) > 65535:
        raise InputError(f"{len(ids)} cluster ids: the viewer shows at most 65535")
    lut_ids = np.array(ids, dtype=np.int64)
    colors = cluster_colors(lut_ids)
    meshes, frames, label_arrays, positions, palettes, decimated_faces = _shown_frames(seg, sequence, shown, ids,
                                                                                       max_faces)
    lo, rng, blob, motions = _coded_positions(seg, frames, positions, palettes, lut_ids)
    num_vertices = int(seg.labels[0].shape[0])
    return {
        "title": title or f"rigidseg: {Path(str(seg.source)).name or 'segmentation'}",
        "source": str(seg.source), "mode": seg.mode, "sequence": seg.sequence, "num_frames": n,
        "num_vertices": num_vertices, "stride": stride, "notes": _notes(decimated_faces, stride, len(shown), n),
        "up": up, "lo": lo.tolist(), "range": rng.tolist(), "meshes": meshes, "labels": label_arrays,
        "frames": frames, "positions": blob,
        "motions": _packed(np.concatenate(motions) if motions else np.zeros((0, 12), np.float32)),
        "palette": [{"id": c, "color": "#%02x%02x%02x" % tuple(int(x) for x in colors[i])} for i, c in enumerate(ids)],
        "plots": plot_data(seg, truth),
        "version": getattr(seg, "version", ""),
    }


def _shown_frames(seg, sequence, shown: list, ids: list, max_faces: int):
    """Read the frames ``shown``: per distinct mesh its (decimated) faces; per frame its
    entry of the page, its displayed positions and its palette indices; each distinct
    labelling packed once; and the (full, displayed) face counts of every mesh."""
    palette_index = {c: i for i, c in enumerate(ids)}
    lut_ids = np.array(ids, dtype=np.int64)
    meshes, frames, label_arrays, label_hash = [], [], [], {}
    reducer = None
    positions, palettes = [], []
    decimated_faces = []
    for k in shown:
        v, f = sequence.read(k)
        lab = np.asarray(seg.labels[k], dtype=np.int64)
        if lab.shape[0] != v.shape[0]:
            raise InputError(f"{sequence.describe(k)}: {v.shape[0]} vertices, the result labels "
                             f"{lab.shape[0]} (is it the result's input?)")
        same_mesh = reducer is not None and seg.sequence == "dynamic" and len(f) == reducer.full_faces
        if not same_mesh:
            reducer = DisplayReducer(v, f, max_faces)
            meshes.append({"faces": _packed(reducer.faces.astype("<u4")), "num_faces": int(len(reducer.faces)),
                           "num_vertices": int(reducer.count)})
            decimated_faces.append((len(f), len(reducer.faces)))
        p = reducer.positions(v)
        positions.append(p)
        pal = np.searchsorted(lut_ids, reducer.labels(lab)).astype("<u2")
        palettes.append(pal)
        h = hash(pal.tobytes())
        if h not in label_hash:
            label_hash[h] = len(label_arrays)
            label_arrays.append(_packed(pal))
        uniq, counts = np.unique(lab, return_counts=True)
        frames.append({"index": k, "key": seg.keys[k], "mesh": len(meshes) - 1, "labels": label_hash[h],
                       "counts": [[palette_index[int(c)], int(m)] for c, m in zip(uniq, counts)]})
    return meshes, frames, label_arrays, positions, palettes, decimated_faces


def _coded_positions(seg, frames: list, positions: list, palettes: list, lut_ids: np.ndarray):
    """Quantise the positions over their bounding box and code each frame (``RAW``,
    ``DELTA`` or ``RIGID``, recorded in ``frames``). Returns the box's corner and size,
    the position blob and the palette motions of the ``RIGID`` frames."""
    allp = np.concatenate(positions)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    scale = np.where(hi > lo, (hi - lo) / 65535.0, 1.0)
    rng = scale * 65535.0
    quantised = [np.round((p - lo) / scale).astype("<u2") for p in positions]
    # a frame right after the one before it on the same mesh is predicted by the clusters'
    # rigid motions (the residual of the horse gallop compresses to 2/3 of plain deltas)
    motions, predictions, codes = [], {}, []
    for k, fr in enumerate(frames):
        code = RAW if k == 0 or fr["mesh"] != frames[k - 1]["mesh"] else DELTA
        before = _step_motion(seg, frames[k - 1]["index"], fr["index"]) if code == DELTA else None
        if before is not None and len(lut_ids) <= 4096:
            fr["motion"] = len(motions)
            motions.append(_palette_motions(before, lut_ids))
            predictions[k] = rigid_prediction(quantised[k - 1], palettes[k - 1], motions[-1], lo, rng)
            code = RIGID
        fr["code"] = code
        codes.append(code)
    return lo, rng, encode_positions(quantised, codes, predictions), motions


def _notes(decimated_faces: list, stride: int, num_shown: int, n: int) -> list:
    """What the page says about decimated meshes and strided frames."""
    notes = []
    reduced = [(a, b) for a, b in decimated_faces if b < a]
    if reduced:
        a, b = reduced[0]
        notes.append(f"meshes decimated for display (vertex clustering): {a:,} faces shown as {b:,}"
                     + (" (first mesh)" if len(decimated_faces) > 1 else ""))
    if stride > 1:
        notes.append(f"every {stride}th frame shown: {num_shown} of {n} frames (plots show all frames)")
    return notes


def build_view(seg, sequence, truth=None, max_faces: int = MAX_FACES, max_frames: int = MAX_FRAMES,
               up: str = "y", title: Optional[str] = None) -> str:
    """The HTML page of a segmentation, as a string.

    Parameters
    ----------
    seg : Segmentation
    sequence : MeshSequence
        The result's frames, in its order (:func:`rigidseg.io.sequence_for_result`).
    truth : array or truth.npz path, optional
        Adds the FAE plot (:func:`rigidseg.viz.plots.truth_labels`).
    max_faces : int
        Meshes with more faces are decimated for display.
    max_frames : int
        Longer sequences are strided.
    up : {"x", "y", "z"}
        The up axis of the initial view.
    """
    data = view_data(seg, sequence, truth=truth, max_faces=max_faces, max_frames=max_frames, up=up, title=title)
    try:
        payload = json.dumps(data, separators=(",", ":"), allow_nan=False)
    except ValueError:
        raise InputError("the result holds NaN or infinite values, which the page cannot show") from None
    # no '<', '>' or '&' inside the <script> element: a name such as '<!--<script>' cannot
    # end or re-open it (JSON.parse reads the \u escapes back)
    payload = payload.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
    web = resources.files(__package__).joinpath("web")
    parts = {"TITLE": html.escape(str(data["title"])), "ERRORS_JS": web.joinpath("errors.js").read_text("utf-8"),
             "DATA": payload, "VIEWER_JS": web.joinpath("viewer.js").read_text("utf-8")}
    # one pass over the template: substituted text is never searched for another token
    return re.sub(r"__(TITLE|ERRORS_JS|DATA|VIEWER_JS)__", lambda m: parts[m.group(1)],
                  web.joinpath("viewer.html").read_text("utf-8"))


def write_view(seg, sequence, out: Union[str, Path], **options) -> Path:
    """Write :func:`build_view` to ``out`` atomically; returns the path."""
    from ..atomic import atomic_file

    page = build_view(seg, sequence, **options)
    out = Path(out)
    with atomic_file(out, "w") as fh:
        fh.write(page)
    return out


