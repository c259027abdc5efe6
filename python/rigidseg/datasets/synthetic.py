"""Sequences the package makes itself, with known rigid parts (for tests and the demo).

- :func:`articulated_figure`: a closed, slab-shaped figure (torso, head, two-segment
  arms and legs: 10 parts) driven by forward kinematics with seeded joint motions.
- :func:`two_boxes`: two boxes glued along a face, each moving rigidly.
- :func:`soft_tube`: a tube that bends or bulges with no rigid part (what a
  segmentation into rigid parts should not invent parts in, and what it costs).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Tuple

import numpy as np

# name, parent, (x0, x1, y0, y1) rectangle in the figure plane, joint pivot (x, y)
_PARTS = [
    ("torso", -1, (-0.30, 0.30, -0.50, 0.50), (0.0, 0.0)),
    ("head", 0, (-0.20, 0.20, 0.50, 0.90), (0.0, 0.50)),
    ("upper_arm_l", 0, (-0.90, -0.30, 0.25, 0.45), (-0.30, 0.35)),
    ("lower_arm_l", 2, (-1.50, -0.90, 0.25, 0.45), (-0.90, 0.35)),
    ("upper_arm_r", 0, (0.30, 0.90, 0.25, 0.45), (0.30, 0.35)),
    ("lower_arm_r", 4, (0.90, 1.50, 0.25, 0.45), (0.90, 0.35)),
    ("upper_leg_l", 0, (-0.25, -0.05, -1.10, -0.50), (-0.15, -0.50)),
    ("lower_leg_l", 6, (-0.25, -0.05, -1.70, -1.10), (-0.15, -1.10)),
    ("upper_leg_r", 0, (0.05, 0.25, -1.10, -0.50), (0.15, -0.50)),
    ("lower_leg_r", 8, (0.05, 0.25, -1.70, -1.10), (0.15, -1.10)),
]
_HALF_THICKNESS = 0.08


@dataclass
class Figure:
    """A synthetic animation with known parts.

    Attributes
    ----------
    vertices : (frames, V, 3) float64
    faces : (F, 3) int64
    parts : (V,) int64
        Known part of every vertex (index into ``part_names``).
    part_names : list of str
    bone_transforms : (frames, parts, 4, 4) float64
        Each part's world transform per frame.
    """

    vertices: np.ndarray
    faces: np.ndarray
    parts: np.ndarray
    part_names: List[str]
    bone_transforms: np.ndarray


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _slab_mesh(h: float):
    """Closed slab over the union of the part rectangles, on a grid of spacing h."""
    xs = np.arange(-1.5, 1.5 + h / 2, h)
    ys = np.arange(-1.7, 0.9 + h / 2, h)
    nx, ny = len(xs) - 1, len(ys) - 1
    cx, cy = (xs[:-1] + xs[1:]) / 2, (ys[:-1] + ys[1:]) / 2
    cell_part = np.full((nx, ny), -1)
    for p, (_, _, (x0, x1, y0, y1), _) in enumerate(_PARTS):
        inside = (cx[:, None] > x0) & (cx[:, None] < x1) & (cy[None, :] > y0) & (cy[None, :] < y1)
        cell_part[inside & (cell_part < 0)] = p
    inside = cell_part >= 0
    # Grid points used by inside cells; the part of a point is the lowest-index part of
    # its cells (the parent side of a joint).
    used = np.zeros((nx + 1, ny + 1), dtype=bool)
    point_part = np.full((nx + 1, ny + 1), len(_PARTS))
    for di in (0, 1):
        for dj in (0, 1):
            used[di:nx + di, dj:ny + dj] |= inside
            sub = point_part[di:nx + di, dj:ny + dj]
            np.minimum(sub, np.where(inside, cell_part, len(_PARTS)), out=sub)
    index = np.full((nx + 1, ny + 1), -1)
    count = int(used.sum())
    index[used] = np.arange(count)
    gi, gj = np.nonzero(used)
    top = np.stack([xs[gi], ys[gj], np.full(count, _HALF_THICKNESS)], axis=1)
    bottom = top * np.array([1, 1, -1])
    vertices = np.concatenate([top, bottom])
    parts = np.concatenate([point_part[used], point_part[used]])
    faces = []
    ci, cj = np.nonzero(inside)
    a, b = index[ci, cj], index[ci + 1, cj]
    c, d = index[ci + 1, cj + 1], index[ci, cj + 1]
    faces += [np.stack([a, b, c], 1), np.stack([a, c, d], 1)]                          # top (+z)
    faces += [np.stack([a, c, b], 1) + count, np.stack([a, d, c], 1) + count]          # bottom
    # Side walls along cell edges with an inside cell on one side only.
    pad = np.zeros((nx + 2, ny + 2), dtype=bool)
    pad[1:-1, 1:-1] = inside
    walls = []
    # Each wall runs against the top face's boundary half-edge, so every edge has two
    # opposite half-edges (a consistently oriented, manifold surface).
    for (di, dj), (p0, p1) in {(-1, 0): ((0, 0), (0, 1)), (1, 0): ((1, 1), (1, 0)),
                               (0, -1): ((1, 0), (0, 0)), (0, 1): ((0, 1), (1, 1))}.items():
        out = inside & ~pad[1 + di:nx + 1 + di, 1 + dj:ny + 1 + dj]
        i, j = np.nonzero(out)
        u = index[i + p0[0], j + p0[1]]
        v = index[i + p1[0], j + p1[1]]
        walls += [np.stack([u, v, v + count], 1), np.stack([u, v + count, u + count], 1)]
    faces = np.concatenate(faces + walls).astype(np.int64)
    return vertices, faces, parts.astype(np.int64)


def _pose(t: float, params: np.ndarray) -> np.ndarray:
    """World transforms of all parts at time t (forward kinematics)."""
    world = np.zeros((len(_PARTS), 4, 4))
    for p, (_, parent, _, pivot) in enumerate(_PARTS):
        amp_z, amp_x, freq, phase = params[p]
        R = _rot("z", amp_z * np.sin(freq * t + phase)) @ _rot("x", amp_x * np.sin(0.7 * freq * t + 2 * phase))
        c = np.array([pivot[0], pivot[1], 0.0])
        local = np.eye(4)
        local[:3, :3] = R
        local[:3, 3] = c - R @ c
        if parent < 0:  # the root drifts and turns slowly
            local[:3, 3] += np.array([0.3 * np.sin(0.5 * t), 0.1 * t, 0.05 * np.cos(t)])
            world[p] = local
        else:
            world[p] = world[parent] @ local
    return world


def articulated_figure(num_vertices: int = 4000, num_frames: int = 40, seed: int = 0,
                       blend: float = 0.0) -> Figure:
    """A procedural articulated figure with 10 known rigid parts.

    Parameters
    ----------
    num_vertices : int
        Approximate vertex count (the grid spacing is chosen to reach it).
    num_frames : int
    seed : int
        Seeds the joint motions (amplitudes, speeds, phases).
    blend : float
        0 gives exactly rigid parts. A positive value blends each joint's two parts
        linearly over this distance around the joint (soft skin, like smooth skinning).

    Returns
    -------
    Figure
    """
    if num_vertices < 200:
        raise ValueError("num_vertices must be >= 200")
    area = sum((x1 - x0) * (y1 - y0) for _, _, (x0, x1, y0, y1), _ in _PARTS)
    h = float(np.sqrt(2 * area / num_vertices))
    rest, faces, parts = _slab_mesh(h)
    rng = np.random.default_rng(seed)
    params = np.stack([
        rng.uniform(0.35, 0.7, len(_PARTS)) * rng.choice([-1, 1], len(_PARTS)),
        rng.uniform(0.2, 0.5, len(_PARTS)),
        rng.uniform(0.25, 0.45, len(_PARTS)),
        rng.uniform(0, 2 * np.pi, len(_PARTS)),
    ], axis=1)
    params[0, :2] *= 0.3  # a calmer torso
    weights = _blend_weights(rest, parts, blend)
    frames = np.empty((num_frames, len(rest), 3))
    bones = np.empty((num_frames, len(_PARTS), 4, 4))
    homog = np.concatenate([rest, np.ones((len(rest), 1))], axis=1)
    for f in range(num_frames):
        world = _pose(float(f), params)
        bones[f] = world
        moved = np.einsum("pij,vj->pvi", world[:, :3, :], homog)  # (parts, V, 3)
        frames[f] = np.einsum("vp,pvi->vi", weights, moved)
    return Figure(frames, faces, parts, [p[0] for p in _PARTS], bones)


def _blend_weights(rest: np.ndarray, parts: np.ndarray, blend: float) -> np.ndarray:
    W = np.zeros((len(rest), len(_PARTS)))
    W[np.arange(len(rest)), parts] = 1.0
    if blend <= 0:
        return W
    for p, (_, parent, (x0, x1, y0, y1), pivot) in enumerate(_PARTS):
        if parent < 0:
            continue
        mine = parts == p
        # Distance from the joint along the limb (perpendicular to the joint line).
        horizontal = (x1 - x0) > (y1 - y0)
        axis_dist = np.abs(rest[:, 0] - pivot[0]) if horizontal else np.abs(rest[:, 1] - pivot[1])
        s = np.clip(0.5 + axis_dist / (2 * blend), 0.5, 1.0)  # 0.5 at the joint, 1 at blend
        near = mine & (axis_dist < blend)
        W[near, p] = s[near]
        W[near, parent] = 1 - s[near]
    return W


def two_boxes(num_frames: int = 6, resolution: int = 6, seed: int = 0) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two unit boxes glued along a face (a 2 x 1 x 1 box), each moving rigidly.

    Returns
    -------
    vertices : (frames, V, 3)
    faces : (F, 3)
    parts : (V,) 0 for x < 1, 1 for x > 1, -1 on the seam (x == 1), which moves with
        the left box
    """
    r = resolution
    grid = np.linspace(0, 1, r + 1)
    gx = np.linspace(0, 2, 2 * r + 1)
    points: dict = {}
    faces = []

    def vid(p):
        key = tuple(np.round(p, 9))
        if key not in points:
            points[key] = len(points)
        return points[key]

    # Six faces of the box [0,2]x[0,1]x[0,1], outward orientation.
    def quad_face(u_vals, v_vals, to3d, flip):
        for i in range(len(u_vals) - 1):
            for j in range(len(v_vals) - 1):
                a = vid(to3d(u_vals[i], v_vals[j]))
                b = vid(to3d(u_vals[i + 1], v_vals[j]))
                c = vid(to3d(u_vals[i + 1], v_vals[j + 1]))
                d = vid(to3d(u_vals[i], v_vals[j + 1]))
                faces.extend([(a, c, b), (a, d, c)] if flip else [(a, b, c), (a, c, d)])

    quad_face(gx, grid, lambda u, v: (u, v, 0.0), True)
    quad_face(gx, grid, lambda u, v: (u, v, 1.0), False)
    quad_face(gx, grid, lambda u, v: (u, 0.0, v), False)
    quad_face(gx, grid, lambda u, v: (u, 1.0, v), True)
    quad_face(grid, grid, lambda u, v: (0.0, u, v), True)
    quad_face(grid, grid, lambda u, v: (2.0, u, v), False)
    rest = np.array(sorted(points, key=points.get), dtype=np.float64)
    faces = np.array(faces, dtype=np.int64)
    parts = np.where(rest[:, 0] < 1 - 1e-9, 0, np.where(rest[:, 0] > 1 + 1e-9, 1, -1))
    rng = np.random.default_rng(seed)
    w = rng.normal(size=(2, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    frames = np.empty((num_frames, len(rest), 3))
    for f in range(num_frames):
        for side in (0, 1):
            angle = 0.15 * f * (1 if side == 0 else -1.5)
            K = np.array([[0, -w[side, 2], w[side, 1]], [w[side, 2], 0, -w[side, 0]], [-w[side, 1], w[side, 0], 0]])
            R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
            t = np.array([0.1 * f, 0.05 * f * side, 0.0])
            c = np.array([1.0, 0.5, 0.5])
            sel = parts == side if side == 1 else parts != 1
            frames[f, sel] = (rest[sel] - c) @ R.T + c + t
    return frames, faces, parts


def soft_tube(num_frames: int = 30, motion: str = "bend", rings: int = 60, around: int = 40,
              radius: float = 0.15) -> Tuple[np.ndarray, np.ndarray]:
    """An open tube of length 2 with no rigid part: ``bend`` bends its axis into an arc of
    growing curvature (up to 1.5), ``wave`` bulges it with a travelling wave.

    Returns
    -------
    vertices : (frames, rings * around, 3)
    faces : (F, 3)
    """
    if motion not in ("bend", "wave"):
        raise ValueError(f"motion must be 'bend' or 'wave', got {motion!r}")
    z = np.linspace(-1.0, 1.0, rings)
    theta = np.linspace(0.0, 2 * np.pi, around, endpoint=False)
    zz, tt = (a.ravel() for a in np.meshgrid(z, theta, indexing="ij"))
    ring, col = np.meshgrid(np.arange(rings - 1), np.arange(around), indexing="ij")
    a, b = ring * around + col, ring * around + (col + 1) % around
    faces = np.concatenate([np.stack([a, b, a + around], -1).reshape(-1, 3),
                            np.stack([b, b + around, a + around], -1).reshape(-1, 3)])
    x, y = radius * np.cos(tt), radius * np.sin(tt)
    frames = []
    for t in np.linspace(0.0, 1.0, num_frames):
        if motion == "bend":
            k = 1e-3 + 1.5 * t  # curvature of the arc the axis bends into
            phi = zz * k
            frames.append(np.stack([(1 - np.cos(phi)) / k + x * np.cos(phi), y, np.sin(phi) / k - x * np.sin(phi)], -1))
        else:
            s = 1.0 + 0.3 * np.sin(4.0 * zz - 2 * np.pi * t)
            frames.append(np.stack([x * s, y * s, zz], -1))
    return np.array(frames), faces.astype(np.int64)
