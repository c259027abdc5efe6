"""Unconstrained test sequences with ground truth, made from dynamic meshes.

Every frame of a dynamic mesh (one connectivity for the whole sequence) is re-meshed on its
own, so that consecutive frames share no vertices, like a multi-view reconstruction:

* :func:`retriangulate` -- a randomized re-triangulation of chosen resolution: random seeds
  on a finely subdivided copy of the surface, relaxed by two Lloyd steps on the mesh graph
  (geodesic, so parts that only touch in space stay apart), and the dual triangles of their
  geodesic Voronoi regions. Every new vertex is a point of the original surface.
* :func:`voxel_reconstruct` -- a voxel / marching-cubes reconstruction (optional extra
  ``scikit-image``): the surface is rasterized, the outside flood-filled, the solid
  smoothed and contoured. Parts closer than about a voxel fuse, which is the topology
  change a multi-view reconstruction shows when an arm touches the body.

The truth is carried through: every new vertex records the original surface point it came
from as a face of the original mesh and barycentric coordinates (:class:`RemeshedFrame`),
which gives its true position in every frame of the original sequence
(:func:`true_positions`), hence true correspondences between frames, and true labels
(:func:`carry_labels`).

Example
-------
>>> import numpy as np
>>> from rigidseg import synthetic  # doctest: +SKIP
>>> v, f = np.eye(3), np.array([[0, 1, 2]])
>>> frame = retriangulate(v, f, 30, seed=0)
>>> np.allclose(true_positions(frame, v), frame.vertices)
True
"""
from __future__ import annotations

from typing import List, Sequence, Tuple

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components, dijkstra

from ..errors import InputError
# the frame type, its truth and files: importable here, where they were first defined
from .remesh_truth import (RemeshedFrame, as_read_back, carry_labels, load_truth,  # noqa: F401
                           save_remeshed, true_positions)

__all__ = [
    "RemeshedFrame",
    "subdivide",
    "retriangulate",
    "voxel_reconstruct",
    "remesh_sequence",
    "true_positions",
    "carry_labels",
    "mean_edge_length",
    "save_remeshed",
    "load_truth",
]


def _check(vertices, faces, where="mesh"):
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"{where}: vertices should have shape (V, 3), shape is {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
        raise InputError(f"{where}: faces should have shape (F, 3) with F >= 1, shape is {f.shape}")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise InputError(f"{where}: face indices must be in [0, {v.shape[0]}), found [{f.min()}, {f.max()}]")
    return v, f


def mean_edge_length(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Mean length of the unique edges of a triangle mesh."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    e = np.unique(e, axis=0)
    return float(np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1).mean())


def subdivide(vertices: np.ndarray, faces: np.ndarray, min_vertices: int):
    """Midpoint (1 -> 4) subdivision, repeated until at least ``min_vertices`` vertices.

    Returns ``(vertices, faces, face, bary)``: the fine mesh and, per fine vertex, its
    exact source point on the input mesh (face index and barycentric coordinates).
    """
    return _fine_mesh(vertices, faces, min_vertices)


def _fine_mesh(vertices, faces, min_vertices):
    """Subdivide until at least ``min_vertices``; returns fine (v, f, face, bary).

    The first subdivision is done directly from the original faces so every midpoint's
    source point is exact (an edge's midpoint lies in either of its faces).
    """
    v, f = _check(vertices, faces)
    nv = len(v)
    # level 0 truth: vertex -> (first face, unit weight)
    face = np.full(nv, -1, dtype=np.int64)
    for k in (2, 1, 0):
        face[f[:, k]] = np.arange(len(f))
    if (face < 0).any():
        used = np.unique(f)
        raise InputError(f"mesh: {nv - len(used)} vertices belong to no face")
    bary = (f[face] == np.arange(nv)[:, None]).astype(np.float64)
    bary /= bary.sum(1, keepdims=True)
    fv, ff, fface, fbary = v, f, face, bary
    # per fine face: the original face it lies in (exact truth for every new point)
    owner = np.arange(len(f))
    while len(fv) < min_vertices:
        fv, ff, fface, fbary, owner = _subdivide_owned(fv, ff, fface, fbary, owner, f)
    return fv, ff, fface, fbary


def _subdivide_owned(v, f, face, bary, owner, f_orig):
    """1 -> 4 split where every fine face knows its original face ``owner``."""
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = np.sort(e, axis=1)
    uniq, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    nf0 = len(f)
    # an edge's midpoint lies in the original face of any fine face holding the edge
    edge_owner = owner[first % nf0]
    bu = _bary_in(uniq[:, 0], edge_owner, v, face, bary, f_orig)
    bw = _bary_in(uniq[:, 1], edge_owner, v, face, bary, f_orig)
    mid = 0.5 * (v[uniq[:, 0]] + v[uniq[:, 1]])
    nv = len(v)
    inv = inv.reshape(3, -1).T
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    ab, bc, ca = inv[:, 0] + nv, inv[:, 1] + nv, inv[:, 2] + nv
    nf = np.concatenate([np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1),
                         np.stack([ca, bc, c], 1), np.stack([ab, bc, ca], 1)])
    return (np.vstack([v, mid]), nf, np.concatenate([face, edge_owner]),
            np.vstack([bary, 0.5 * (bu + bw)]), np.tile(owner, 4))


def _bary_in(vert, target_face, v, face, bary, f_orig):
    """Barycentric coordinates of fine vertices ``vert`` expressed in ``target_face``.

    Exact when the point lies in that original face (shared corner or edge): the point's
    weights on the corners of its own face are moved onto the same corners of the target.
    """
    own = f_orig[face[vert]]            # (n, 3) corners of the vertex's own face
    tgt = f_orig[target_face]           # (n, 3) corners of the target face
    out = np.zeros((len(vert), 3))
    w = bary[vert]
    for i in range(3):
        for j in range(3):
            out[:, j] += np.where(own[:, i] == tgt[:, j], w[:, i], 0.0)
    s = out.sum(1)
    bad = s < 1 - 1e-9
    out[~bad] /= s[~bad, None]
    out[bad] = np.nan  # not representable (cannot happen on a manifold mesh)
    return out


def _edge_graph(v, f):
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    w = np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1) + 1e-12
    n = len(v)
    return sparse.coo_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                             shape=(n, n)).tocsr()


def _finish(vert, faces, face, bary, rng, original_faces):
    used = np.unique(faces)
    remap = np.full(len(vert), -1, dtype=np.int64)
    perm = rng.permutation(len(used))
    remap[used[perm]] = np.arange(len(used))
    order = np.empty(len(used), dtype=np.int64)
    order[np.arange(len(used))] = used[perm]
    fr = RemeshedFrame(np.ascontiguousarray(vert[order]), np.ascontiguousarray(remap[faces]),
                       np.ascontiguousarray(face[order]), np.ascontiguousarray(bary[order]))
    fr._original_faces = original_faces  # type: ignore[attr-defined]
    return fr


def retriangulate(vertices: np.ndarray, faces: np.ndarray, n_vertices: int, seed: int = 0,
                  lloyd_steps: int = 2, oversample: float = 6.0) -> RemeshedFrame:
    """Randomized re-triangulation with about ``n_vertices`` vertices.

    Parameters
    ----------
    vertices, faces : the original frame, (V, 3) and (F, 3).
    n_vertices : int
        Number of seeds (the result may hold slightly fewer vertices: seeds that end in
        no triangle are dropped).
    seed : int
        Seeds the random generator (seed positions and the vertex order).
    lloyd_steps : int
        Geodesic Lloyd relaxations of the seeds (more: more regular triangles).
    oversample : float
        The surface is subdivided until it has this many times ``n_vertices`` vertices.
    """
    v, f = _check(vertices, faces)
    if n_vertices < 4:
        raise InputError(f"n_vertices must be >= 4, got {n_vertices}")
    rng = np.random.default_rng(seed)
    fv, ff, fface, fbary = _fine_mesh(v, f, int(oversample * n_vertices))
    graph = _edge_graph(fv, ff)
    n = min(int(n_vertices), len(fv))
    seeds = rng.choice(len(fv), size=n, replace=False)
    for _ in range(max(0, lloyd_steps) + 1):
        _, _, src = dijkstra(graph, directed=False, indices=seeds, min_only=True, return_predecessors=True)
        region = np.searchsorted(np.sort(seeds), src)
        sorted_seeds = np.sort(seeds)
        cnt = np.bincount(region, minlength=n).astype(float)
        cen = np.zeros((n, 3))
        np.add.at(cen, region, fv)
        cen /= np.maximum(cnt, 1)[:, None]
        d = np.linalg.norm(fv - cen[region], axis=1)
        order = np.lexsort((d, region))
        firsts = order[np.r_[True, region[order][1:] != region[order][:-1]]]
        seeds = fv_seeds = firsts if len(firsts) == n else sorted_seeds
    # final regions with the relaxed seeds
    seeds = np.sort(fv_seeds)
    _, _, src = dijkstra(graph, directed=False, indices=seeds, min_only=True, return_predecessors=True)
    region = np.searchsorted(seeds, src)
    r = region[ff]
    keep = (r[:, 0] != r[:, 1]) & (r[:, 1] != r[:, 2]) & (r[:, 0] != r[:, 2])
    tri = r[keep]
    _, first = np.unique(np.sort(tri, axis=1), axis=0, return_index=True)
    tri = tri[np.sort(first)]
    return _finish(fv[seeds], tri, fface[seeds], fbary[seeds], rng, f)


def voxel_reconstruct(vertices: np.ndarray, faces: np.ndarray, voxel_size: float, seed: int = 0,
                      smoothing: float = 1.0, min_component: float = 0.01) -> RemeshedFrame:
    """Voxel / marching-cubes reconstruction; needs scikit-image (``pip install rigidseg[remesh]``).

    Parameters
    ----------
    voxel_size : float
        Edge of a voxel in model units; parts closer than about one voxel fuse.
    seed : int
        Seeds the random offset of the grid and the vertex order.
    smoothing : float
        Gaussian smoothing of the solid, in voxels, before contouring.
    min_component : float
        Connected pieces of the result with fewer than this share of its vertices are
        dropped (specks of the contour).
    """
    try:
        from skimage.measure import marching_cubes
    except ImportError as exc:  # pragma: no cover - depends on the extra
        raise InputError("voxel remeshing needs scikit-image: pip install 'rigidseg[remesh]'") from exc
    from scipy import ndimage

    from .. import _core

    v, f = _check(vertices, faces)
    if not voxel_size > 0:
        raise InputError(f"voxel_size must be > 0, got {voxel_size}")
    rng = np.random.default_rng(seed)
    h = float(voxel_size)
    # dense surface samples (spacing well under a voxel) with their truth
    edge = mean_edge_length(v, f)
    need = len(v) * max(1.0, (edge / (0.35 * h)) ** 2)
    fv, ff, fface, fbary = _fine_mesh(v, f, int(min(need, 4e6)))
    origin = v.min(0) - 3 * h - rng.random(3) * h
    shape = np.ceil((v.max(0) + 3 * h - origin) / h).astype(int) + 1
    idx = np.floor((fv - origin) / h).astype(int)
    shell = np.zeros(shape, dtype=bool)
    shell[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    lab, _ = ndimage.label(~shell)
    border = np.unique(np.concatenate([lab[0].ravel(), lab[-1].ravel(), lab[:, 0].ravel(),
                                       lab[:, -1].ravel(), lab[:, :, 0].ravel(), lab[:, :, -1].ravel()]))
    outside = np.isin(lab, border[border > 0])
    solid = ndimage.gaussian_filter((~outside).astype(np.float64), sigma=smoothing)
    mv, mf, _, _ = marching_cubes(solid, level=0.5)
    mv = origin + mv * h
    mf = np.asarray(mf, dtype=np.int64)[:, ::-1]  # outward orientation
    # drop specks
    n = len(mv)
    g = sparse.coo_matrix((np.ones(3 * len(mf)), (mf.ravel(), np.roll(mf, 1, axis=1).ravel())), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    sizes = np.bincount(comp)
    keep_v = sizes[comp] >= min_component * n
    keep_f = keep_v[mf].all(1)
    mf = mf[keep_f]
    # truth: the nearest dense surface sample
    tree = _core.KdTree(fv)
    near, _ = tree.nearest(mv)
    return _finish(mv, mf, fface[near], fbary[near], rng, f)


def remesh_sequence(frames: Sequence[np.ndarray], faces: np.ndarray, method: str = "retriangulate",
                    resolution: Tuple[float, float] = (0.8, 1.25), seed: int = 0,
                    voxel_edges: float = 1.5) -> List[RemeshedFrame]:
    """Re-mesh every frame of a dynamic mesh independently.

    Parameters
    ----------
    frames : sequence of (V, 3) arrays sharing ``faces``
    method : ``"retriangulate"`` or ``"voxel"``
    resolution : (low, high)
        Each frame's vertex count (retriangulate) is the original count times a factor
        drawn uniformly in this range; for ``"voxel"`` the voxel size is ``voxel_edges``
        mean edge lengths divided by the square root of the factor.
    seed : int
        Frame ``k`` uses the generator seeded with ``(seed, k)``.
    """
    if method not in ("retriangulate", "voxel"):
        raise InputError(f"method must be 'retriangulate' or 'voxel', got {method!r}")
    lo, hi = resolution
    if not 0 < lo <= hi:
        raise InputError(f"resolution must satisfy 0 < low <= high, got {resolution}")
    out = []
    for k, v in enumerate(frames):
        rng = np.random.default_rng([seed, k])
        factor = rng.uniform(lo, hi)
        s = int(rng.integers(2**31))
        if method == "retriangulate":
            out.append(retriangulate(v, faces, max(4, int(round(factor * len(v)))), seed=s))
        else:
            h = voxel_edges * mean_edge_length(v, faces) / np.sqrt(factor)
            out.append(voxel_reconstruct(v, faces, h, seed=s))
    return out
