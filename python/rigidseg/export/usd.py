"""Writing USD, with Pixar's ``usd-core`` (the ``usd`` extra).

:func:`write_usd`: one mesh with time-sampled ``points``, ``normals``,
``primvars:cluster`` (int per vertex) and ``primvars:displayColor`` (linear colours of
:func:`rigidseg.colors.cluster_colors`); for global results of a dynamic mesh the mesh
is instead bound to a UsdSkel skeleton with one joint per cluster (each vertex weight 1
on its cluster's joint), animated by the clusters' rigid transforms, so the file plays
back the rigid model. Time code ``k`` is frame ``k``; ``timeCodesPerSecond`` is ``fps``.

Examples
--------
>>> import os, tempfile, rigidseg
>>> from rigidseg.datasets.synthetic import two_boxes
>>> from rigidseg.export.usd import write_usd
>>> from rigidseg.io.usd import read_usd
>>> V, F, _ = two_boxes(num_frames=6)
>>> seq = rigidseg.load_sequence(V, faces=F)
>>> path = write_usd(rigidseg.segment(seq, mode="global"), seq, os.path.join(tempfile.mkdtemp(), "boxes.usda"))
>>> back = read_usd(path)
>>> len(back), back.read(5)[0].shape == V[5].shape
(6, True)
"""
from __future__ import annotations

from pathlib import Path
from typing import Union

import numpy as np

from ..errors import InputError
from ..io.usd import pxr_modules

PathLike = Union[str, Path]


def _vec3f(Vt, a: np.ndarray):
    """``a`` as a USD ``Vec3fArray`` (float32)."""
    return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(a, dtype=np.float32))


def write_usd(seg, sequence, path: PathLike, fps: float = 24.0, up: str = "y") -> Path:
    """Write a result as a USD stage (``.usda`` text, ``.usd``/``.usdc`` binary).

    Parameters
    ----------
    seg : Segmentation
        Any result; global results of dynamic meshes also get the skeleton.
    sequence : MeshSequence
        Its frames.
    path : str or Path
        Written under a temporary name in the same folder, then renamed.
    fps : float
        ``timeCodesPerSecond``: time code ``k`` is frame ``k``.
    up : {"y", "z"}
        The stage's ``upAxis`` metadata (``y`` or ``z``; the coordinates are not changed).

    Returns
    -------
    Path
    """
    from ..atomic import atomic_file
    from ..colors import vertex_normals

    Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt = pxr_modules()
    path = Path(path)
    _check_options(seg, sequence, path, fps, up)
    skinned = seg.mode == "global" and seg.sequence == "dynamic" and seg.global_transforms is not None
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory(prefix="rigidseg-usd-") as scratch:
        tmp = Path(scratch) / f"stage{path.suffix}"  # the suffix picks USD's text or binary format
        stage = _new_stage(tmp, seg, fps, up, Usd, UsdGeom, Vt)
        if skinned:
            UsdSkel.Root.Define(stage, "/Root/Rig")
        mesh, attrs = _mesh_prim(stage, "/Root/Rig/Mesh" if skinned else "/Root/Mesh", Sdf, UsdGeom)
        v0, f0, extent = _write_frames(seg, sequence, attrs, skinned, Usd, Vt)
        mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, extent[0])), Gf.Vec3f(*map(float, extent[1]))]))
        if skinned:
            attrs["points"].Set(_vec3f(Vt, v0))
            attrs["normals"].Set(_vec3f(Vt, vertex_normals(v0, f0)))
            _add_skeleton(stage, mesh, seg, v0, Gf, Usd, UsdSkel, Vt)
        stage.GetRootLayer().Save()
        del stage
        with atomic_file(path) as fh, open(tmp, "rb") as src:
            shutil.copyfileobj(src, fh)
    return path


def _check_options(seg, sequence, path: Path, fps: float, up: str) -> None:
    """Refuse a file name that is no USD, an unknown up axis, a bad ``fps``, or a sequence
    whose length is not the result's."""
    if path.suffix.lower() not in (".usd", ".usda", ".usdc"):
        raise InputError(f"{path}: USD is written as .usda, .usd or .usdc")
    if up not in ("y", "z"):
        raise InputError(f"up must be y or z for USD, got {up!r}")
    if not (fps > 0 and np.isfinite(fps)):
        raise InputError(f"fps must be a positive number, got {fps!r}")
    if len(sequence) != len(seg):
        raise InputError(f"the sequence has {len(sequence)} frames, the result {len(seg)}")


def _new_stage(tmp: Path, seg, fps: float, up: str, Usd, UsdGeom, Vt):
    """A new stage at ``tmp``: its up axis, units, time codes (one per frame), the ``/Root``
    default prim, and the result's description in the root layer's custom data."""
    stage = Usd.Stage.CreateNew(str(tmp))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if up == "y" else UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)  # rigidseg keeps the input's units: one unit is one unit
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(len(seg) - 1)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    root = UsdGeom.Xform.Define(stage, "/Root")
    stage.SetDefaultPrim(root.GetPrim())
    stage.GetRootLayer().customLayerData = {
        "rigidseg": {"version": str(getattr(seg, "version", "")), "mode": seg.mode, "sequence": seg.sequence,
                     "frames": Vt.StringArray(list(seg.keys)),
                     "convention": "time code k is frame k; skeleton joint cluster_C carries cluster C's "
                                   "rigid transform from frame 0 (from_first)"}}
    return stage


def _mesh_prim(stage, mesh_path: str, Sdf, UsdGeom):
    """The mesh at ``mesh_path`` and its time-sampled attributes, by name: ``cluster``,
    ``color``, ``points``, ``normals``, ``counts`` and ``indices``."""
    mesh = UsdGeom.Mesh.Define(stage, mesh_path)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    pv = UsdGeom.PrimvarsAPI(mesh)
    cluster = pv.CreatePrimvar("cluster", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex)
    color = mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
    points, normals = mesh.CreatePointsAttr(), mesh.CreateNormalsAttr()
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    counts_attr, index_attr = mesh.CreateFaceVertexCountsAttr(), mesh.CreateFaceVertexIndicesAttr()
    return mesh, {"cluster": cluster, "color": color, "points": points, "normals": normals, "counts": counts_attr,
                  "indices": index_attr}


def _write_frames(seg, sequence, attrs: dict, skinned: bool, Usd, Vt):
    """Every frame's time samples: faces and labels when they change, points and normals
    unless the skeleton moves the mesh. Returns frame 0's vertices and faces, and the
    extent ``(lo, hi)`` of all frames."""
    from ..colors import linear_colors, vertex_normals

    previous_faces = previous_labels = None
    v0 = f0 = None
    extent = None
    for k in range(len(seg)):
        v, f = sequence.read(k)
        labels = np.asarray(seg.labels[k], dtype=np.int32)
        if labels.shape[0] != v.shape[0]:
            raise InputError(f"{sequence.describe(k)}: {v.shape[0]} vertices, the result labels {labels.shape[0]}")
        code = Usd.TimeCode(k)
        if k == 0:
            v0, f0 = v, f
        if previous_faces is None or not np.array_equal(f, previous_faces):
            attrs["counts"].Set(Vt.IntArray.FromNumpy(np.full(len(f), 3, dtype=np.int32)), code)
            attrs["indices"].Set(Vt.IntArray.FromNumpy(np.ascontiguousarray(f.ravel(), dtype=np.int32)), code)
            previous_faces = f
        if previous_labels is None or not np.array_equal(labels, previous_labels):
            attrs["cluster"].Set(Vt.IntArray.FromNumpy(labels), code)
            attrs["color"].Set(_vec3f(Vt, linear_colors(labels)), code)
            previous_labels = labels
        lo, hi = v.min(axis=0), v.max(axis=0)
        extent = (lo, hi) if extent is None else (np.minimum(extent[0], lo), np.maximum(extent[1], hi))
        if not skinned:
            attrs["points"].Set(_vec3f(Vt, v), code)
            attrs["normals"].Set(_vec3f(Vt, vertex_normals(v, f)), code)
    return v0, f0, extent


def _add_skeleton(stage, mesh, seg, v0: np.ndarray, Gf, Usd, UsdSkel, Vt) -> None:
    """One root joint per cluster at its frame-0 centroid, every vertex weight 1 on its
    cluster's joint, and a SkelAnimation of each joint's rigid motion."""
    from .writers import rigid_joint_motion

    ids, centroid, joint, t, quat = rigid_joint_motion(seg, v0)
    C, N = t.shape[:2]
    names = [f"cluster_{int(c)}" for c in ids]
    skel = UsdSkel.Skeleton.Define(stage, "/Root/Rig/Skel")
    skel.CreateJointsAttr(Vt.TokenArray(names))
    bind = [Gf.Matrix4d().SetTranslate(Gf.Vec3d(*map(float, c))) for c in centroid]
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray(bind))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray(bind))
    anim = UsdSkel.Animation.Define(stage, "/Root/Rig/Skel/Motion")
    anim.CreateJointsAttr(Vt.TokenArray(names))
    tr_attr, rot_attr, sc_attr = anim.CreateTranslationsAttr(), anim.CreateRotationsAttr(), anim.CreateScalesAttr()
    sc_attr.Set(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)] * C))
    for k in range(N):
        code = Usd.TimeCode(k)
        tr_attr.Set(_vec3f(Vt, t[:, k]), code)
        rot_attr.Set(Vt.QuatfArray([Gf.Quatf(float(q[3]), float(q[0]), float(q[1]), float(q[2])) for q in quat[:, k]]),
                     code)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    binding.CreateJointIndicesPrimvar(False, 1).Set(Vt.IntArray.FromNumpy(joint.astype(np.int32)))
    binding.CreateJointWeightsPrimvar(False, 1).Set(Vt.FloatArray.FromNumpy(np.ones(len(joint), np.float32)))
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
