"""Reading USD, with Pixar's ``usd-core`` (the ``usd`` extra); :mod:`rigidseg.export.usd` writes it.

:func:`read_usd`: every ``UsdGeomMesh`` of the stage, in traversal order,
concatenated into one mesh in world space, at every time code from the stage's start to
its end (or at ``fps`` frames per second). Skinned meshes are evaluated through UsdSkel
first (``UsdSkel.BakeSkinning`` into the session layer; the file is not changed).
Polygons are fanned into triangles; coordinates, axes and units are the file's. The
example of :mod:`rigidseg.export.usd` writes a file and reads it back.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional, Union

import numpy as np

from ..errors import InputError

USD_EXTENSIONS = (".usd", ".usda", ".usdc", ".usdz")
PathLike = Union[str, Path]


def pxr_modules():
    """Pixar's ``Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt`` modules, or an InputError naming the extra."""
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt
    except ImportError:
        raise InputError("USD files need the 'usd' extra: pip install 'rigidseg[usd]' (Pixar's usd-core)") from None
    return Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt


def _triangles(counts: np.ndarray, indices: np.ndarray, where: str) -> np.ndarray:
    """Fan triangulation of USD faces (``faceVertexCounts``, ``faceVertexIndices``)."""
    counts = np.asarray(counts, dtype=np.int64)
    indices = np.asarray(indices, dtype=np.int64)
    if counts.sum() != len(indices) or (counts < 3).any():
        raise InputError(f"{where}: faceVertexCounts do not match faceVertexIndices (or a face has < 3 vertices)")
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    tris = []
    for n in np.unique(counts):
        s = starts[counts == n]
        for j in range(1, n - 1):
            tris.append(np.stack([s, s + j, s + j + 1], axis=1))
    order = np.argsort(np.concatenate([np.repeat(starts[counts == n], n - 2) for n in np.unique(counts)]),
                       kind="stable")
    return indices[np.concatenate(tris)[order]]


def read_usd(path: PathLike, fps: Optional[float] = None):
    """Frames of the meshes of a USD stage (``.usd``, ``.usda``, ``.usdc``, ``.usdz``).

    Parameters
    ----------
    path : str or Path
    fps : float, optional
        Sample every ``timeCodesPerSecond / fps`` time codes instead of every time code.

    Returns
    -------
    MeshSequence
        A dynamic sequence when every frame has the same connectivity, else one frame
        per time code with its own faces.
    """
    from .cached import CachedSequence, check_file
    from .sequences import ArraySequence

    Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt = pxr_modules()
    path = check_file(path)
    if fps is not None and not (isinstance(fps, (int, float)) and fps > 0 and np.isfinite(fps)):
        raise InputError(f"fps must be a positive number, got {fps!r}")
    try:
        stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    except Exception as exc:  # pxr raises Tf.ErrorException, which has no public base
        raise InputError(f"{path}: not a readable USD stage ({str(exc).splitlines()[-1][:200]})") from None
    if stage is None:
        raise InputError(f"{path}: not a readable USD stage")
    meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    if not meshes:
        raise InputError(f"{path}: the stage has no UsdGeomMesh")
    if any(p.HasAPI(UsdSkel.BindingAPI) for p in meshes):
        stage.SetEditTarget(stage.GetSessionLayer())  # the baked points go there, not into the file
        UsdSkel.BakeSkinning(stage.Traverse())
    tcps = stage.GetTimeCodesPerSecond() or 24.0
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    if not (stage.HasAuthoredTimeCodeRange() and end > start):
        samples = sorted({t for p in meshes for t in UsdGeom.Mesh(p).GetPointsAttr().GetTimeSamples()})
        if len(samples) < 2:
            raise InputError(f"{path}: the stage has no animation (its meshes' points have no time samples)")
        start, end = samples[0], samples[-1]
    step = tcps / fps if fps else 1.0
    times = start + step * np.arange(int(np.floor((end - start) / step + 1e-9)) + 1)
    frames = []
    for t in times:
        code = Usd.TimeCode(float(t))
        cache = UsdGeom.XformCache(code)
        verts, faces, offset = [], [], 0
        for prim in meshes:
            mesh = UsdGeom.Mesh(prim)
            where = f"{path}: {prim.GetPath()}"
            points = np.asarray(mesh.GetPointsAttr().Get(code), dtype=np.float64).reshape(-1, 3)
            counts = mesh.GetFaceVertexCountsAttr().Get(code)
            indices = mesh.GetFaceVertexIndicesAttr().Get(code)
            if counts is None or indices is None or len(points) == 0:
                raise InputError(f"{where}: has no points or no faces at time {t:g}")
            tri = _triangles(counts, indices, where)
            if mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded:
                tri = tri[:, ::-1]
            m = np.array(cache.GetLocalToWorldTransform(prim), dtype=np.float64)  # row vectors
            verts.append(points @ m[:3, :3] + m[3, :3])
            faces.append(tri + offset)
            offset += len(points)
        frames.append((np.concatenate(verts), np.concatenate(faces)))
    source = str(path.resolve())
    seconds = (times - times[0]) / tcps
    f0 = frames[0][1]
    if all(v.shape == frames[0][0].shape and np.array_equal(f, f0) for v, f in frames):
        return CachedSequence(np.stack([v for v, _ in frames]), f0, source, times=seconds)
    seq = ArraySequence(frames, source=source)
    seq.keys = [f"{path.stem}-{i:05d}" for i in range(len(frames))]
    seq.times = seconds
    return seq
