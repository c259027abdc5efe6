"""Exports: motions JSON/CSV, labels .npy/JSON, and the rigidly skinned glTF, whose
animation re-evaluated independently reproduces the rigid reconstruction (same ERMS)."""
from __future__ import annotations

import copy
import csv
import json

import numpy as np
import pytest

import rigidseg
from rigidseg.errors import InputError
from rigidseg.evaluation import rigid_reconstruction_error
from rigidseg.export.writers import matrix_to_quaternion, write_gltf, write_labels, write_motions
from rigidseg.io.gltf import read_gltf
from rigidseg.datasets.synthetic import articulated_figure

pygltflib = pytest.importorskip("pygltflib", reason="pygltflib is in the test extra")
from scipy.spatial.transform import Rotation  # noqa: E402


@pytest.fixture(scope="module")
def figure():
    # soft joints, so the rigid reconstruction is not exact and ERMS is informative
    return articulated_figure(num_vertices=1200, num_frames=10, blend=0.1)


@pytest.fixture(scope="module")
def seq(figure):
    return rigidseg.load_sequence(figure.vertices, faces=figure.faces)


@pytest.fixture(scope="module")
def global_seg(seq):
    return rigidseg.segment(seq, mode="global")


@pytest.fixture(scope="module")
def tv_seg(seq):
    return rigidseg.segment(seq, mode="time-varying")


def _accessor(gltf, blob, index):
    """Decode an accessor with pygltflib's document and numpy (independent of rigidseg)."""
    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    dtype = {5126: "<f4", 5125: "<u4", 5123: "<u2", 5121: "u1"}[acc.componentType]
    n = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc.type]
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    return np.frombuffer(blob, dtype=dtype, count=acc.count * n, offset=start).reshape(acc.count, n)


def evaluate_gltf(path):
    """Every keyframe of the exported animation, by the glTF skinning equations:
    v = sum_k w_k (world(joint_k) @ inverse_bind(joint_k)) v_bind."""
    gltf = pygltflib.GLTF2().load(str(path))
    gltf.convert_buffers(pygltflib.BufferFormat.BINARYBLOB)  # a .gltf holds a data URI
    blob = gltf.binary_blob()
    prim = gltf.meshes[0].primitives[0]
    v0 = _accessor(gltf, blob, prim.attributes.POSITION).astype(np.float64)
    joints = _accessor(gltf, blob, prim.attributes.JOINTS_0).astype(np.int64)
    weights = _accessor(gltf, blob, prim.attributes.WEIGHTS_0).astype(np.float64)
    skin = gltf.skins[0]
    ibm = _accessor(gltf, blob, skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    anim = gltf.animations[0]
    tracks = {}
    for ch in anim.channels:
        sampler = anim.samplers[ch.sampler]
        tracks[(ch.target.node, ch.target.path)] = _accessor(gltf, blob, sampler.output).astype(np.float64)
    times = _accessor(gltf, blob, anim.samplers[0].input)[:, 0]
    frames = []
    for f in range(len(times)):
        mats = []
        for node in skin.joints:
            m = np.eye(4)
            m[:3, :3] = Rotation.from_quat(tracks[(node, "rotation")][f]).as_matrix()
            m[:3, 3] = tracks[(node, "translation")][f]
            mats.append(m)  # the joints' parent (the skeleton root) has no transform
        mats = np.stack(mats) @ ibm
        h = np.c_[v0, np.ones(len(v0))]
        out = np.zeros_like(v0)
        for k in range(4):
            out += weights[:, k, None] * np.einsum("vij,vj->vi", mats[joints[:, k]], h)[:, :3]
        frames.append(out)
    return np.stack(frames), times, gltf


def _erms(rec, frames):
    diag = np.linalg.norm(frames[0].max(axis=0) - frames[0].min(axis=0))
    return 1000 * np.sqrt(((rec - frames) ** 2).sum() / (3 * frames.shape[0] * frames.shape[1])) / diag


@pytest.mark.parametrize("name", ["anim.glb", "anim.gltf"])
def test_gltf_reproduces_the_rigid_reconstruction(global_seg, seq, figure, tmp_path, name):
    path = write_gltf(global_seg, seq, tmp_path / name, fps=30)
    rec, times, gltf = evaluate_gltf(path)
    assert len(gltf.skins[0].joints) == len(global_seg.global_cluster_ids)
    np.testing.assert_allclose(times, np.arange(len(global_seg)) / 30, atol=1e-6)
    want = rigid_reconstruction_error(figure.vertices, global_seg.labels[0])
    assert want > 0.1  # soft joints: a real reconstruction error
    assert _erms(rec, figure.vertices) == pytest.approx(want, rel=2e-3)
    # rigidseg's own glTF reader plays the same animation
    again = read_gltf(path)
    np.testing.assert_allclose(np.stack([again.read(i)[0] for i in range(len(again))]), rec, atol=1e-4)


def test_gltf_is_refused_for_time_varying(tv_seg, seq, tmp_path):
    with pytest.raises(InputError, match="global segmentation of a dynamic mesh"):
        write_gltf(tv_seg, seq, tmp_path / "x.glb")
    with pytest.raises(InputError, match=r"\.glb or \.gltf"):
        write_gltf(tv_seg, seq, tmp_path / "x.fbx")


def test_quaternions():
    r = Rotation.random(50, random_state=0)
    q = matrix_to_quaternion(r.as_matrix())
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), r.as_matrix(), atol=1e-12)
    assert (q[:, 3] >= 0).all()


def test_motions_json_and_csv(tv_seg, global_seg, tmp_path):
    data = json.loads(write_motions(tv_seg, tmp_path / "m.json").read_text())
    assert data["format"] == "rigidseg-motions/1" and len(data["frames"]) == len(tv_seg)
    first = data["frames"][0]["clusters"][0]
    np.testing.assert_allclose(first["to_next"], tv_seg.motions[0].to_next[0])
    assert first["residual"] == pytest.approx(float(tv_seg.motions[0].residual[0]))
    assert all(c["to_next"] is None for c in data["frames"][-1]["clusters"])

    rows = list(csv.DictReader(open(write_motions(global_seg, tmp_path / "m.csv"))))
    kinds = {r["kind"] for r in rows}
    assert kinds == {"to_next", "from_first"}
    row = next(r for r in rows if r["kind"] == "from_first" and r["frame"] == "3")
    c = global_seg.global_cluster_ids.tolist().index(int(row["cluster"]))
    m = np.array([float(row[f"m{i}{j}"]) for i in range(4) for j in range(4)]).reshape(4, 4)
    np.testing.assert_allclose(m, global_seg.global_transforms[c, 3])
    with pytest.raises(InputError, match=r"\.json or \.csv"):
        write_motions(tv_seg, tmp_path / "m.txt")


def test_labels(tv_seg, tmp_path):
    arr = np.load(write_labels(tv_seg, tmp_path / "l.npy"))
    assert arr.dtype == np.int32
    np.testing.assert_array_equal(arr, np.stack(tv_seg.labels))
    data = json.loads(write_labels(tv_seg, tmp_path / "l.json").read_text())
    assert data["frames"] == tv_seg.keys
    np.testing.assert_array_equal(np.array(data["labels"]), arr)
    ragged = copy.copy(tv_seg)
    ragged.labels = [tv_seg.labels[0], tv_seg.labels[1][:-4]] + list(tv_seg.labels[2:])
    with pytest.raises(InputError, match="different vertex counts"):
        write_labels(ragged, tmp_path / "r.npy")


def test_export_command(global_seg, tv_seg, figure, tmp_path):
    from rigidseg.cli import main

    np.savez(tmp_path / "frames.npz", vertices=figure.vertices, faces=figure.faces)
    assert main(["segment", str(tmp_path / "frames.npz"), "--out", str(tmp_path / "res"), "--mode", "global",
                 "--quiet"]) == 0
    assert main(["export", str(tmp_path / "res"), "--gltf", str(tmp_path / "a.glb"), "--motions",
                 str(tmp_path / "m.json"), "--labels", str(tmp_path / "l.npy"), "--ply", str(tmp_path / "ply"),
                 "--quiet"]) == 0
    assert (tmp_path / "a.glb").stat().st_size > 0 and len(list((tmp_path / "ply").glob("*.ply"))) == len(figure.vertices)
    assert main(["segment", str(tmp_path / "frames.npz"), "--out", str(tmp_path / "tv"), "--quiet"]) == 0
    assert main(["export", str(tmp_path / "tv"), "--gltf", str(tmp_path / "b.glb")]) == 2
    assert main(["export", str(tmp_path / "tv")]) == 2


def test_gltf_colours_are_linear_and_normals_are_smooth(global_seg, seq, figure, tmp_path):
    """COLOR_0 is linear light (glTF 2.0, 3.7.2.1): the sRGB palette decoded by the
    standard transfer; NORMAL is one unit vector per vertex, facing as the triangles do."""
    from rigidseg.colors import cluster_colors

    path = write_gltf(global_seg, seq, tmp_path / "a.glb")
    gltf = pygltflib.GLTF2().load(str(path))
    blob = gltf.binary_blob()
    attrs = gltf.meshes[0].primitives[0].attributes
    color = _accessor(gltf, blob, attrs.COLOR_0)
    srgb = cluster_colors(global_seg.labels[0]) / 255.0
    want = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)  # IEC 61966-2-1
    np.testing.assert_allclose(color, want, atol=1e-6)
    assert gltf.accessors[attrs.COLOR_0].componentType == 5126
    normal = _accessor(gltf, blob, attrs.NORMAL)
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1)[np.unique(figure.faces)], 1.0, atol=1e-5)
    v, f = figure.vertices[0], figure.faces
    face_n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    agree = np.einsum("fi,fi->f", face_n, normal[f].mean(axis=1))
    assert (agree > 0).mean() > 0.99
