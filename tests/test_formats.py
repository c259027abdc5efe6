"""USD, Alembic and FBX in and out.

Every reader is checked against an OBJ folder of the same animation: the same
coordinates (in the file's units) and the same labels. The fixtures are written by
independent writers: the USD stages by ``usd-core`` directly, the Alembic and FBX files
by Blender's own exporters (``tests/blender/make_fixtures.py``, run with ``bpy``). The
writers are read back by Blender headless (the round trips).
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rigidseg
from rigidseg.errors import InputError
from rigidseg.datasets.synthetic import articulated_figure

trimesh = pytest.importorskip("trimesh", reason="trimesh is in the test extra")
HERE = Path(__file__).resolve().parent
BAKE = Path(rigidseg.__file__).parent / "blender" / "bake.py"


@pytest.fixture(scope="module")
def figure():
    return articulated_figure(num_vertices=1200, num_frames=12, blend=0.04)


@pytest.fixture(scope="module")
def obj_result(figure, tmp_path_factory):
    """The OBJ folder of the figure and its global segmentation."""
    folder = tmp_path_factory.mktemp("objs")
    for k, v in enumerate(figure.vertices):
        trimesh.Trimesh(v, figure.faces, process=False).export(folder / f"f{k:03d}.obj")
    return folder, rigidseg.segment(folder, mode="global")


def _frames(seq):
    return np.stack([seq.read(k)[0] for k in range(len(seq))])


def _same_labels(a, b):
    return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a.labels, b.labels))


# ----------------------------------------------------------------------------- messages
def test_unknown_file_type_names_the_formats(tmp_path):
    path = tmp_path / "take.xyz"
    path.write_text("1 2 3\n")
    with pytest.raises(InputError, match=r"unsupported format \.xyz; rigidseg reads: .*\.abc"):
        rigidseg.load_sequence(path)
    run = subprocess.run([sys.executable, "-m", "rigidseg.cli", "segment", str(path), "--out", str(tmp_path / "r")],
                         capture_output=True, text=True)
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert run.stderr.strip().count("\n") == 0 and "unsupported format .xyz" in run.stderr


def test_a_missing_extra_is_named(tmp_path, monkeypatch):
    from rigidseg import blender

    monkeypatch.setitem(sys.modules, "pxr", None)  # usd-core not installed
    (tmp_path / "a.usda").write_text("#usda 1.0\n")
    with pytest.raises(InputError, match=r"'usd' extra: pip install 'rigidseg\[usd\]'"):
        rigidseg.load_sequence(tmp_path / "a.usda")
    monkeypatch.delenv(blender.ENV, raising=False)
    monkeypatch.setattr(blender, "_in_process", lambda: False)
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a.abc").write_bytes(b"Ogawa")
    with pytest.raises(InputError, match=r"reading \.abc needs Blender: install the 'blender' extra"):
        rigidseg.load_sequence(tmp_path / "a.abc")
    monkeypatch.setenv(blender.ENV, str(tmp_path / "nothing"))
    with pytest.raises(InputError, match="RIGIDSEG_BLENDER=.*no such executable"):
        rigidseg.load_sequence(tmp_path / "a.abc")


# ----------------------------------------------------------------------------- USD
pxr = pytest.importorskip("pxr", reason="usd-core is in the test extra")
from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt  # noqa: E402


def _usd_stage(path, figure, offset):
    """A stage written with usd-core alone: the figure's mesh under a translated Xform,
    its points time-sampled, as quads where two triangles share a diagonal."""
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(len(figure.vertices) - 1)
    xf = UsdGeom.Xform.Define(stage, "/World")
    xf.AddTranslateOp().Set(Gf.Vec3d(*offset))
    mesh = UsdGeom.Mesh.Define(stage, "/World/Figure")
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(figure.faces)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([int(i) for i in figure.faces.ravel()]))
    points = mesh.CreatePointsAttr()
    for k, v in enumerate(figure.vertices):
        points.Set(Vt.Vec3fArray.FromNumpy(v.astype(np.float32)), Usd.TimeCode(k))
    stage.GetRootLayer().Save()


def test_usd_reader_matches_the_obj_folder(figure, obj_result, tmp_path):
    folder, ref = obj_result
    offset = np.array([1.0, -2.0, 0.5])
    _usd_stage(tmp_path / "figure.usda", figure, offset)
    seq = rigidseg.load_sequence(tmp_path / "figure.usda")
    assert len(seq) == len(figure.vertices)
    np.testing.assert_allclose(_frames(seq), figure.vertices + offset, atol=1e-6)  # float32 in the file
    np.testing.assert_array_equal(seq.read(0)[1], figure.faces)
    assert _same_labels(rigidseg.segment(tmp_path / "figure.usda", mode="global"), ref)
    from rigidseg.io import open_input

    assert len(open_input(tmp_path / "figure.usda", fps=12)) == 6  # every other time code at 24 tcps


def test_usd_polygons_and_topology_changes(tmp_path):
    stage = Usd.Stage.CreateNew(str(tmp_path / "quads.usda"))
    mesh = UsdGeom.Mesh.Define(stage, "/Q")
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0]], dtype=np.float32)
    for t in range(3):
        mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(square + t), Usd.TimeCode(t))
    mesh.CreateFaceVertexCountsAttr().Set(Vt.IntArray([4]), Usd.TimeCode(0))
    mesh.CreateFaceVertexIndicesAttr().Set(Vt.IntArray([0, 1, 2, 3]), Usd.TimeCode(0))
    mesh.GetFaceVertexCountsAttr().Set(Vt.IntArray([4, 3]), Usd.TimeCode(2))
    mesh.GetFaceVertexIndicesAttr().Set(Vt.IntArray([0, 1, 2, 3, 1, 4, 2]), Usd.TimeCode(2))
    stage.GetRootLayer().Save()
    seq = rigidseg.load_sequence(tmp_path / "quads.usda")
    assert len(seq) == 3
    np.testing.assert_array_equal(seq.read(0)[1], [[0, 1, 2], [0, 2, 3]])      # fan of the quad
    np.testing.assert_array_equal(seq.read(2)[1], [[0, 1, 2], [0, 2, 3], [1, 4, 2]])
    np.testing.assert_allclose(seq.read(1)[0], square + 1)


def test_usd_skinned_mesh_is_evaluated_through_usdskel(figure, tmp_path):
    """A UsdSkel rig written by hand: one joint per part, weight 1, the parts' transforms."""
    stage = Usd.Stage.CreateNew(str(tmp_path / "rig.usda"))
    N, P = figure.bone_transforms.shape[:2]
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(N - 1)
    UsdSkel.Root.Define(stage, "/Rig")
    skel = UsdSkel.Skeleton.Define(stage, "/Rig/Skel")
    names = Vt.TokenArray([f"p{p}" for p in range(P)])
    skel.CreateJointsAttr(names)
    bind = [Gf.Matrix4d(np.asarray(m).T.tolist()) for m in figure.bone_transforms[0]]  # USD: row vectors
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray(bind))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray(bind))
    anim = UsdSkel.Animation.Define(stage, "/Rig/Skel/Anim")
    anim.CreateJointsAttr(names)
    for k in range(N):
        anim.SetTransforms(Vt.Matrix4dArray([Gf.Matrix4d(np.asarray(m).T.tolist()) for m in figure.bone_transforms[k]]),
                           Usd.TimeCode(k))
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    mesh = UsdGeom.Mesh.Define(stage, "/Rig/Mesh")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(figure.vertices[0].astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(figure.faces)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([int(i) for i in figure.faces.ravel()]))
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    binding.CreateJointIndicesPrimvar(False, 1).Set(Vt.IntArray([int(p) for p in figure.parts]))
    binding.CreateJointWeightsPrimvar(False, 1).Set(Vt.FloatArray([1.0] * len(figure.parts)))
    stage.GetRootLayer().Save()
    seq = rigidseg.load_sequence(tmp_path / "rig.usda")
    # rigid skinning of frame 0's mesh by the parts' motions (the figure's soft skin aside)
    rest = np.linalg.inv(figure.bone_transforms[0])
    for k in (0, 5, 11):
        M = figure.bone_transforms[k][figure.parts] @ rest[figure.parts]
        want = np.einsum("vij,vj->vi", M[:, :3, :3], figure.vertices[0]) + M[:, :3, 3]
        np.testing.assert_allclose(seq.read(k)[0], want, atol=2e-5)
    assert "rigidseg" not in (tmp_path / "rig.usda").read_text()  # the baked points went to the session layer


def test_usd_writer(figure, tmp_path):
    from rigidseg.colors import linear_colors
    from rigidseg.export.usd import write_usd

    seq = rigidseg.load_sequence(figure.vertices, faces=figure.faces)
    tv = rigidseg.segment(seq, mode="time-varying")
    write_usd(tv, seq, tmp_path / "tv.usdc", fps=30)
    stage = Usd.Stage.Open(str(tmp_path / "tv.usdc"))
    assert stage.GetTimeCodesPerSecond() == 30 and stage.GetEndTimeCode() == len(seq) - 1
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Root/Mesh"))
    cluster = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("cluster")
    color = mesh.GetDisplayColorPrimvar()
    assert cluster.GetInterpolation() == "vertex" and color.GetInterpolation() == "vertex"
    assert len(mesh.GetPointsAttr().GetTimeSamples()) == len(seq)
    for k in range(len(seq)):
        labels = np.asarray(cluster.Get(k))
        np.testing.assert_array_equal(labels, tv.labels[k])
        np.testing.assert_allclose(np.asarray(color.Get(k)), linear_colors(labels), atol=1e-6)
        np.testing.assert_allclose(np.asarray(mesh.GetPointsAttr().Get(k)), figure.vertices[k], atol=1e-6)
    normals = np.asarray(mesh.GetNormalsAttr().Get(0))
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)

    glob = rigidseg.segment(seq, mode="global")
    write_usd(glob, seq, tmp_path / "global.usda")
    stage = Usd.Stage.Open(str(tmp_path / "global.usda"))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Root/Rig/Skel"))
    assert len(skel.GetJointsAttr().Get()) == glob.num_clusters[0]
    # played back (UsdSkel's own skinning): the rigid model of the result
    back = rigidseg.load_sequence(tmp_path / "global.usda")
    T, labels = glob.global_transforms, np.asarray(glob.labels[0])
    index = {int(c): i for i, c in enumerate(glob.global_cluster_ids)}
    rows = np.array([index[int(l)] for l in labels])
    for k in (0, 6, 11):
        M = T[rows, k]
        want = np.einsum("vij,vj->vi", M[:, :3, :3], figure.vertices[0]) + M[:, :3, 3]
        np.testing.assert_allclose(back.read(k)[0], want, atol=1e-5)


# ----------------------------------------------------------------------------- Blender
@pytest.fixture(scope="module")
def blender_files(figure, blender_python, tmp_path_factory):
    """shapes.abc, shapes.fbx (shape keys) and skinned.fbx (an armature), by Blender."""
    out = tmp_path_factory.mktemp("blender")
    np.savez(out / "figure.npz", vertices=figure.vertices, faces=figure.faces, parts=figure.parts,
             bone_transforms=figure.bone_transforms)
    run = subprocess.run([blender_python, str(HERE / "blender" / "make_fixtures.py"), str(out / "figure.npz"),
                          str(out)], capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    return out


@pytest.mark.parametrize("name, unit", [("shapes.abc", 1.0), ("shapes.fbx", 100.0), ("skinned.fbx", 100.0)])
def test_alembic_and_fbx_readers_match_the_obj_folder(blender_files, figure, obj_result, name, unit):
    """FBX files from Blender are in centimetres (UnitScaleFactor 1): the reader keeps the
    file's units, so its coordinates are the input's times 100."""
    _, ref = obj_result
    seq = rigidseg.load_sequence(blender_files / name)
    frames = _frames(seq)
    if name == "skinned.fbx":  # the rig is rigid: it plays the parts' motions, not the soft skin
        rest = np.linalg.inv(figure.bone_transforms[0])
        M = np.einsum("kvij,vjl->kvil", figure.bone_transforms[:, figure.parts], rest[figure.parts])
        want = np.einsum("kvij,vj->kvi", M[..., :3, :3], figure.vertices[0]) + M[..., :3, 3]
    else:
        want = figure.vertices
    np.testing.assert_allclose(frames / unit, want, atol=2e-5)
    np.testing.assert_array_equal(seq.read(0)[1], figure.faces)
    if name != "skinned.fbx":
        assert _same_labels(rigidseg.segment(blender_files / name, mode="global"), ref)


def test_alembic_with_topology_changes_is_an_unconstrained_sequence(blender_files, figure):
    seq = rigidseg.load_sequence(blender_files / "topology.abc")
    assert len(seq) == len(figure.vertices)
    counts = [seq.read(k)[0].shape[0] for k in range(len(seq))]
    assert counts[0] == figure.vertices.shape[1] and counts[-1] < 0.8 * counts[0]  # decimated at the end
    np.testing.assert_allclose(seq.read(0)[0], figure.vertices[0], atol=2e-5)     # before: the file's mesh
    np.testing.assert_array_equal(seq.read(0)[1], figure.faces)


def _blender_read(blender_python, path, tmp_path):
    """What Blender's own importer plays: every frame's evaluated mesh, in the file's axes."""
    out = tmp_path / f"{Path(path).name}.npz"
    run = subprocess.run([blender_python, str(BAKE), "read", str(path), str(out)], capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


def _rigid_model(seg, v0):
    index = {int(c): i for i, c in enumerate(seg.global_cluster_ids)}
    rows = np.array([index[int(l)] for l in seg.labels[0]])
    M = seg.global_transforms[rows]                                        # (V, frames, 4, 4)
    return np.einsum("vkij,vj->kvi", M[..., :3, :3], v0) + M[..., :3, 3].transpose(1, 0, 2)


@pytest.mark.parametrize("suffix", [".usda", ".glb"])
def test_global_exports_play_in_blender(blender_python, figure, suffix, tmp_path):
    """Imported by Blender: one bone per cluster, and the mesh at several frames is the
    result's rigid model (so within the rigid model's own error of the input)."""
    from rigidseg.export.writers import write_gltf
    from rigidseg.export.usd import write_usd

    seq = rigidseg.load_sequence(figure.vertices, faces=figure.faces)
    seg = rigidseg.segment(seq, mode="global")
    path = tmp_path / f"figure{suffix}"
    (write_usd if suffix == ".usda" else write_gltf)(seg, seq, path)
    got = _blender_read(blender_python, path, tmp_path)
    assert int(got["bones"]) == seg.num_clusters[0]
    model = _rigid_model(seg, figure.vertices[0])
    diag = float(np.linalg.norm(np.ptp(figure.vertices[0], axis=0)))
    assert np.abs(model - figure.vertices).max() < 0.05 * diag  # the soft skin: inexact, not wrong
    X = got["vertices"]
    assert len(X) == len(seq)
    if X.shape[1] != model.shape[1]:  # Blender's glTF importer splits vertices: match them at frame 0
        from scipy.spatial import cKDTree

        dist, match = cKDTree(model[0]).query(X[0])
        assert dist.max() < 1e-6
        model = model[:, match]
    for k in (0, 4, 8, 11):
        assert np.abs(X[k] - model[k]).max() < 1e-5 * diag


def test_time_varying_usd_and_alembic_play_in_blender(blender_python, figure, tmp_path):
    from rigidseg.blender import write_alembic
    from rigidseg.export.usd import write_usd

    seq = rigidseg.load_sequence(figure.vertices, faces=figure.faces)
    seg = rigidseg.segment(seq, mode="time-varying")
    write_usd(seg, seq, tmp_path / "tv.usda")
    write_alembic(seg, seq, tmp_path / "tv.abc")  # through $RIGIDSEG_BLENDER, which the fixture sets
    for name in ("tv.usda", "tv.abc"):
        got = _blender_read(blender_python, tmp_path / name, tmp_path)
        assert got["vertices"].shape == figure.vertices.shape, name
        np.testing.assert_allclose(got["vertices"], figure.vertices, atol=2e-5, err_msg=name)
