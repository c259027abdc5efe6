"""Pictures of a segmentation: flat-shaded frames coloured by cluster, from a fixed camera.

A small software rasterizer (numpy z-buffer, Pillow for the image), so it runs headless
with no GPU and no display. Frames are drawn at twice the size and reduced, which
smooths the edges. The camera is fixed for the whole sequence: it looks at the centre
of the bounding box of all rendered frames from ``azimuth``/``elevation`` degrees
around the ``up`` axis, far enough for that box to fit.

Examples
--------
>>> import numpy as np
>>> from rigidseg.viz.render import Camera, render_frame
>>> from rigidseg.datasets.synthetic import two_boxes
>>> V, F, labels = two_boxes(num_frames=2)
>>> image = render_frame(V[0], F, labels, Camera.fit([V[0]]), size=(160, 120))
>>> image.size
(160, 120)
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, List, Optional, Sequence, Tuple, Union

import numpy as np

from ..errors import InputError
from ..colors import cluster_colors

BACKGROUND = (255, 255, 255)
UP_AXES = {"x": 0, "y": 1, "z": 2}


def _pil():
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError:  # pragma: no cover - the render extra installs it
        raise InputError("rendering needs Pillow: pip install 'rigidseg[render]'") from None
    return Image, ImageDraw, ImageFont


@dataclass
class Camera:
    """A fixed perspective camera.

    Attributes
    ----------
    eye, target : (3,) float64
        Camera position and the point it looks at.
    up : (3,) float64
        World direction that is up on the picture.
    fov : float
        Vertical field of view, degrees.
    """

    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fov: float = 30.0

    @classmethod
    def fit(cls, frames: Iterable[np.ndarray], azimuth: float = 30.0, elevation: float = 15.0,
            up: str = "y", fov: float = 30.0, margin: float = 1.08, aspect: float = 4 / 3) -> "Camera":
        """A camera that sees every vertex of ``frames`` (arrays (V, 3)), framed tightly
        for pictures of ``aspect`` = width / height.

        ``azimuth`` turns around the ``up`` axis from the front (+z for y-up, -y for z-up),
        ``elevation`` raises the camera above the horizontal plane (degrees).
        """
        if up not in UP_AXES:
            raise InputError(f"up must be one of x, y, z; got {up!r}")
        points = [np.asarray(v, dtype=np.float64)[:: max(1, len(v) // 5000)] for v in frames]
        if not points:
            raise InputError("nothing to render: no frame")
        points = np.concatenate(points)
        u = UP_AXES[up]
        up_vec = np.zeros(3)
        up_vec[u] = 1.0
        front = np.zeros(3)
        front[(u + 2) % 3 if up != "z" else 1] = 1.0 if up != "z" else -1.0   # y-up: +z; z-up: -y; x-up: +y
        side = np.cross(up_vec, front)
        a, e = np.radians(azimuth), np.radians(elevation)
        direction = np.cos(e) * (np.cos(a) * front + np.sin(a) * side) + np.sin(e) * up_vec
        # extents in the picture plane (orthographic), then back off until the nearest
        # points fit the field of view
        right = np.cross(-direction, up_vec)
        right = right / max(np.linalg.norm(right), 1e-12)
        true_up = np.cross(right, -direction)
        x, y, z = points @ right, points @ true_up, points @ direction
        centre = (0.5 * (x.max() + x.min())) * right + (0.5 * (y.max() + y.min())) * true_up \
            + (0.5 * (z.max() + z.min())) * direction
        half = max(0.5 * (x.max() - x.min()) / aspect, 0.5 * (y.max() - y.min()), 1e-12)
        distance = margin * half / np.tan(np.radians(fov) / 2) + 0.5 * (z.max() - z.min())
        return cls(eye=centre + distance * direction, target=centre, up=up_vec, fov=fov)

    def project(self, vertices: np.ndarray, width: int, height: int) -> Tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (V, 2) and camera-space depth (V,) of ``vertices``."""
        forward = self.target - self.eye
        forward = forward / np.linalg.norm(forward)
        right = np.cross(forward, self.up)
        if np.linalg.norm(right) < 1e-9:  # looking straight along up
            right = np.cross(forward, np.roll(self.up, 1))
        right /= np.linalg.norm(right)
        true_up = np.cross(right, forward)
        rel = np.asarray(vertices, dtype=np.float64) - self.eye
        x, y, z = rel @ right, rel @ true_up, rel @ forward
        z_safe = np.maximum(z, 1e-9)
        focal = 0.5 * height / np.tan(np.radians(self.fov) / 2)
        px = 0.5 * width + focal * x / z_safe
        py = 0.5 * height - focal * y / z_safe
        return np.stack([px, py], axis=1), z


def rasterize(pixels: np.ndarray, depth: np.ndarray, faces: np.ndarray, face_rgb: np.ndarray,
              width: int, height: int, background=BACKGROUND, max_candidates: int = 4_000_000) -> np.ndarray:
    """Z-buffered flat triangles: an (height, width, 3) uint8 image.

    Each triangle's pixels (centres inside it, edge-inclusive) are found in vectorised
    chunks of at most ``max_candidates`` bounding-box pixels; the nearest depth wins.
    """
    image = np.empty((height, width, 3), dtype=np.uint8)
    image[:] = np.asarray(background, dtype=np.uint8)
    zbuf = np.full(height * width, np.inf)
    cbuf = np.zeros(height * width, dtype=np.int64) - 1
    tri = pixels[faces]                       # (F, 3, 2)
    tz = depth[faces]                         # (F, 3)
    visible = np.all(tz > 1e-9, axis=1)
    x0 = np.clip(np.floor(tri[..., 0].min(axis=1) - 0.5), 0, width - 1).astype(np.int64)
    x1 = np.clip(np.ceil(tri[..., 0].max(axis=1) - 0.5), 0, width - 1).astype(np.int64)
    y0 = np.clip(np.floor(tri[..., 1].min(axis=1) - 0.5), 0, height - 1).astype(np.int64)
    y1 = np.clip(np.ceil(tri[..., 1].max(axis=1) - 0.5), 0, height - 1).astype(np.int64)
    inside_screen = (tri[..., 0].max(axis=1) >= 0) & (tri[..., 0].min(axis=1) <= width) & \
                    (tri[..., 1].max(axis=1) >= 0) & (tri[..., 1].min(axis=1) <= height)
    bw, bh = x1 - x0 + 1, y1 - y0 + 1
    area2 = ((tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1])
             - (tri[:, 2, 0] - tri[:, 0, 0]) * (tri[:, 1, 1] - tri[:, 0, 1]))
    keep = np.flatnonzero(visible & inside_screen & (np.abs(area2) > 1e-12))
    counts = (bw * bh)[keep]
    start = 0
    while start < len(keep):
        total = np.cumsum(counts[start:])
        stop = start + max(1, int(np.searchsorted(total, max_candidates, side="right")))
        ids = keep[start:stop]
        n = counts[start:stop]
        owner = np.repeat(ids, n)
        local = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
        px = x0[owner] + local % bw[owner]
        py = y0[owner] + local // bw[owner]
        cx, cy = px + 0.5, py + 0.5
        a, b, c = tri[owner, 0], tri[owner, 1], tri[owner, 2]
        w0 = (b[:, 0] - cx) * (c[:, 1] - cy) - (c[:, 0] - cx) * (b[:, 1] - cy)
        w1 = (c[:, 0] - cx) * (a[:, 1] - cy) - (a[:, 0] - cx) * (c[:, 1] - cy)
        w2 = (a[:, 0] - cx) * (b[:, 1] - cy) - (b[:, 0] - cx) * (a[:, 1] - cy)
        s = np.sign(area2[owner])
        inside = (w0 * s >= 0) & (w1 * s >= 0) & (w2 * s >= 0)
        owner, px, py = owner[inside], px[inside], py[inside]
        w = np.stack([w0[inside], w1[inside], w2[inside]], axis=1) / area2[owner][:, None]
        z = np.einsum("ij,ij->i", w, tz[owner])
        flat = py * width + px
        order = np.lexsort((z, flat))
        flat, z, owner = flat[order], z[order], owner[order]
        first = np.ones(len(flat), dtype=bool)
        first[1:] = flat[1:] != flat[:-1]
        flat, z, owner = flat[first], z[first], owner[first]
        nearer = z < zbuf[flat]
        zbuf[flat[nearer]] = z[nearer]
        cbuf[flat[nearer]] = owner[nearer]
        start = stop
    hit = cbuf >= 0
    image.reshape(-1, 3)[hit] = face_rgb[cbuf[hit]]
    return image


def shade(vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray, camera: Camera) -> np.ndarray:
    """Flat-shaded RGB (F, 3) uint8 of each face: its cluster colour times a headlight
    Lambert term (two-sided) with ambient light."""
    v = np.asarray(vertices, dtype=np.float64)
    tri = v[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normal, axis=1)
    normal /= np.where(length > 0, length, 1.0)[:, None]
    view = camera.eye - tri.mean(axis=1)
    view /= np.linalg.norm(view, axis=1)[:, None]
    light = np.abs(np.einsum("ij,ij->i", normal, view))
    intensity = 0.35 + 0.65 * light
    base = cluster_colors(np.asarray(labels)[faces[:, 0]]).astype(np.float64)
    return np.clip(np.round(base * intensity[:, None]), 0, 255).astype(np.uint8)


def render_frame(vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray, camera: Camera,
                 size: Tuple[int, int] = (800, 600), caption: Optional[str] = None,
                 background=BACKGROUND, supersample: int = 2):
    """One frame as a :class:`PIL.Image.Image` (RGB).

    Parameters
    ----------
    vertices : (V, 3) float array
    faces : (F, 3) int array
    labels : (V,) int array
        Cluster of every vertex; a face takes the colour of its first vertex's cluster
        (:func:`rigidseg.colors.cluster_colors`).
    camera : Camera
    size : (width, height)
    caption : str, optional
        Text drawn in the top-left corner.
    """
    Image, ImageDraw, ImageFont = _pil()
    width, height = int(size[0]), int(size[1])
    if width < 16 or height < 16:
        raise InputError(f"image size must be at least 16x16, got {width}x{height}")
    faces = np.asarray(faces, dtype=np.int64)
    labels = np.asarray(labels)
    if labels.shape[0] != len(vertices):
        raise InputError(f"labels has {labels.shape[0]} entries, the mesh {len(vertices)} vertices")
    ss = max(1, int(supersample))
    pix, depth = camera.project(vertices, width * ss, height * ss)
    rgb = shade(vertices, faces, labels, camera)
    image = Image.fromarray(rasterize(pix, depth, faces, rgb, width * ss, height * ss, background))
    if ss > 1:
        image = image.resize((width, height), Image.Resampling.BOX)
    if caption:
        draw = ImageDraw.Draw(image)
        try:
            font = ImageFont.load_default(size=max(10, height // 32))
        except TypeError:  # Pillow < 10.1
            font = ImageFont.load_default()
        draw.text((8, 6), caption, fill=(40, 40, 40), font=font)
    return image


def parse_frame_list(text: Optional[str], num_frames: int) -> List[int]:
    """Frame indices from ``"0,10,20"``, ``"START:STOP:STEP"`` ranges, or ``"all"``/None
    (negative indices count from the end)."""
    if text is None or str(text).strip() in ("", "all"):
        return list(range(num_frames))
    picks: List[int] = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        if ":" in part:
            from ..params import parse_frames

            picks.extend(range(num_frames)[parse_frames(part)])
            continue
        try:
            k = int(part)
        except ValueError:
            raise InputError(f"frames must be indices like 0,10,20 or START:STOP:STEP, got {part!r}") from None
        if not -num_frames <= k < num_frames:
            raise InputError(f"frame {k} does not exist: the result has {num_frames} frames (0..{num_frames - 1})")
        picks.append(k % num_frames)
    if not picks:
        raise InputError(f"frames {text!r} selects no frame of the {num_frames}")
    return picks


def render_result(seg, sequence, frames: Sequence[int], out_dir: Union[str, Path], size=(800, 600),
                  azimuth: float = 30.0, elevation: float = 15.0, up: str = "y", gif: bool = False,
                  fps: float = 10.0, caption: bool = True) -> List[Path]:
    """PNG files ``<out_dir>/<key>.png`` of the chosen frames (and ``animation.gif``).

    Parameters
    ----------
    seg : Segmentation
    sequence : MeshSequence
        Its frames, in the result's order (:func:`rigidseg.io.sequence_for_result`).
    frames : list of int
        Indices into the result's frames.

    Returns
    -------
    list of Path
        The files written (PNGs in frame order, then the GIF).
    """
    from ..atomic import atomic_file

    Image, _, _ = _pil()
    if len(sequence) != len(seg):
        raise InputError(f"the sequence has {len(sequence)} frames, the result {len(seg)}")
    meshes = [sequence.read(k) for k in frames]
    for k, (v, _) in zip(frames, meshes):
        if v.shape[0] != seg.labels[k].shape[0]:
            raise InputError(f"{sequence.describe(k)}: {v.shape[0]} vertices, the result labels "
                             f"{seg.labels[k].shape[0]} (is it the result's input?)")
    camera = Camera.fit([v for v, _ in meshes], azimuth=azimuth, elevation=elevation, up=up,
                        aspect=size[0] / size[1])
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written, images = [], []
    for k, (v, f) in zip(frames, meshes):
        text = f"{seg.keys[k]}  ({seg.num_clusters[k]} clusters)" if caption else None
        image = render_frame(v, f, seg.labels[k], camera, size=size, caption=text)
        path = out_dir / f"{seg.keys[k]}.png"
        with atomic_file(path) as fh:
            image.save(fh, format="PNG")
        written.append(path)
        images.append(image)
    if gif:
        path = out_dir / "animation.gif"
        frames_p = [im.convert("P", palette=Image.Palette.ADAPTIVE, colors=255) for im in images]
        with atomic_file(path) as fh:
            frames_p[0].save(fh, format="GIF", save_all=True, append_images=frames_p[1:],
                             duration=max(20, int(round(1000 / fps))), loop=0, disposal=1)
        written.append(path)
    return written
