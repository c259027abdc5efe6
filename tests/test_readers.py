"""Readers of users' formats, each tested on a file written by an independent writer
(numpy, trimesh, pygltflib, or by hand to the format's specification)."""
from __future__ import annotations

import struct

import numpy as np
import pytest

import rigidseg
from rigidseg.errors import InputError
from rigidseg.io.objects import from_mesh_objects
from rigidseg.io.gltf import read_gltf
from rigidseg.io.pointcache import read_mdd, read_pc2
from rigidseg.datasets.synthetic import two_boxes

pygltflib = pytest.importorskip("pygltflib", reason="pygltflib is in the test extra")
trimesh = pytest.importorskip("trimesh", reason="trimesh is in the test extra")
from scipy.spatial.transform import Rotation, Slerp  # noqa: E402


@pytest.fixture(scope="module")
def boxes():
    V, F, parts = two_boxes(num_frames=5)
    return V.astype(np.float32).astype(np.float64), F, parts


def _frames(seq):
    return np.stack([seq.read(i)[0] for i in range(len(seq))])


def _write_mesh(path, vertices, faces):
    """The faces' mesh file, written by trimesh (vertex order kept)."""
    trimesh.Trimesh(vertices, faces, process=False).export(path)


# ----------------------------------------------------------------------------- arrays
def test_npz_and_npy(boxes, tmp_path):
    V, F, _ = boxes
    np.savez(tmp_path / "a.npz", vertices=V, faces=F)
    seq = rigidseg.load_sequence(str(tmp_path / "a.npz"))
    assert len(seq) == 5 and seq.keys[0] == "a-00000"
    np.testing.assert_array_equal(_frames(seq), V)
    np.testing.assert_array_equal(seq.read(0)[1], F)

    np.save(tmp_path / "b.npy", V)
    _write_mesh(tmp_path / "b.ply", V[0], F)  # found beside it by its stem
    seq = rigidseg.load_sequence(tmp_path / "b.npy", frames="1:4")
    assert len(seq) == 3
    np.testing.assert_allclose(seq.read(0)[0], V[1])
    seq = rigidseg.load_sequence(str(tmp_path / "b.npy"), faces=F)
    np.testing.assert_array_equal(seq.read(4)[1], F)


def test_bad_array_files(boxes, tmp_path):
    V, F, _ = boxes
    np.savez(tmp_path / "novert.npz", faces=F)
    with pytest.raises(InputError, match="no 'vertices' array"):
        rigidseg.load_sequence(str(tmp_path / "novert.npz"))
    (tmp_path / "junk.npz").write_bytes(b"not a zip file")
    with pytest.raises(InputError, match="not a readable .npz"):
        rigidseg.load_sequence(str(tmp_path / "junk.npz"))
    np.save(tmp_path / "flat.npy", V[0])
    with pytest.raises(InputError, match=r"shape \(frames, V, 3\)"):
        rigidseg.load_sequence(str(tmp_path / "flat.npy"), faces=F)
    np.save(tmp_path / "alone.npy", V)
    with pytest.raises(InputError, match="holds no faces"):
        rigidseg.load_sequence(str(tmp_path / "alone.npy"))


# ----------------------------------------------------------------------------- PC2 / MDD
def write_pc2(path, frames, start=1.0, rate=1.0):
    """PC2 by the specification: 'POINTCACHE2\\0', int version 1, int points,
    float start frame, float sample rate, int samples; then float32 xyz, little-endian."""
    frames = np.asarray(frames, dtype="<f4")
    with open(path, "wb") as fh:
        fh.write(b"POINTCACHE2\0")
        fh.write(struct.pack("<iiffi", 1, frames.shape[1], start, rate, frames.shape[0]))
        for frame in frames:
            for x, y, z in frame:
                fh.write(struct.pack("<fff", x, y, z))


def write_mdd(path, frames, fps=25.0):
    """MDD by the specification: big-endian int frames, int points, float times[frames],
    then float32 xyz per point per frame."""
    frames = np.asarray(frames, dtype=np.float32)
    with open(path, "wb") as fh:
        fh.write(struct.pack(">ii", frames.shape[0], frames.shape[1]))
        fh.write(struct.pack(f">{frames.shape[0]}f", *(np.arange(frames.shape[0]) / fps)))
        for frame in frames:
            fh.write(struct.pack(f">{frame.size}f", *frame.ravel()))


def test_pc2(boxes, tmp_path):
    V, F, _ = boxes
    write_pc2(tmp_path / "anim.pc2", V, start=10.0, rate=2.0)
    _write_mesh(tmp_path / "rest.obj", V[0], F)
    seq = read_pc2(tmp_path / "anim.pc2", faces=tmp_path / "rest.obj")
    np.testing.assert_allclose(_frames(seq), V, atol=1e-6)
    np.testing.assert_array_equal(seq.read(0)[1], F)
    np.testing.assert_allclose(seq.times, [10, 12, 14, 16, 18])
    # through load_sequence, faces given as a mesh file path
    seq = rigidseg.load_sequence(str(tmp_path / "anim.pc2"), faces=str(tmp_path / "rest.obj"))
    assert len(seq) == 5


def test_mdd(boxes, tmp_path):
    V, F, _ = boxes
    write_mdd(tmp_path / "anim.mdd", V)
    _write_mesh(tmp_path / "anim.ply", V[0], F)  # same stem: found automatically
    seq = rigidseg.load_sequence(str(tmp_path / "anim.mdd"))
    np.testing.assert_allclose(_frames(seq), V, atol=1e-6)
    np.testing.assert_allclose(read_mdd(tmp_path / "anim.mdd").times, np.arange(5) / 25.0, atol=1e-7)


def test_bad_point_caches(boxes, tmp_path):
    V, F, _ = boxes
    _write_mesh(tmp_path / "rest.ply", V[0], F)
    (tmp_path / "fake.pc2").write_bytes(b"POINTCACHE3\0" + bytes(40))
    with pytest.raises(InputError, match="not a PC2 point cache"):
        read_pc2(tmp_path / "fake.pc2", faces=tmp_path / "rest.ply")
    write_pc2(tmp_path / "cut.pc2", V)
    data = (tmp_path / "cut.pc2").read_bytes()
    (tmp_path / "cut.pc2").write_bytes(data[:-20])
    with pytest.raises(InputError, match="truncated"):
        read_pc2(tmp_path / "cut.pc2", faces=tmp_path / "rest.ply")
    write_pc2(tmp_path / "few.pc2", V[:, :-3])
    with pytest.raises(InputError, match="same vertex order"):
        read_pc2(tmp_path / "few.pc2", faces=tmp_path / "rest.ply")
    write_pc2(tmp_path / "nomesh.pc2", V)
    with pytest.raises(InputError, match="holds no faces"):
        read_pc2(tmp_path / "nomesh.pc2")
    (tmp_path / "bad.mdd").write_bytes(struct.pack(">ii", 5, 10**6) + bytes(100))
    with pytest.raises(InputError, match="not an MDD point cache"):
        read_mdd(tmp_path / "bad.mdd", faces=tmp_path / "rest.ply")


def test_segment_command_reads_a_point_cache(boxes, tmp_path):
    from rigidseg.cli import main

    V, F, _ = boxes
    write_pc2(tmp_path / "anim.pc2", V)
    _write_mesh(tmp_path / "anim.obj", V[0], F)
    assert main(["segment", str(tmp_path / "anim.pc2"), "--out", str(tmp_path / "res"), "--quiet",
                 "--mode", "global"]) == 0
    seg = rigidseg.Segmentation.load(tmp_path / "res")
    assert len(seg) == 5 and seg.num_clusters[0] == 2


# ----------------------------------------------------------------------------- glTF
def _gltf(vertices, faces, extra_attributes=None, targets=None, weights=None):
    """A pygltflib document holding one triangle mesh, plus helpers to add accessors."""
    g = pygltflib
    blob = bytearray()
    doc = g.GLTF2(asset=g.Asset(version="2.0"), scene=0, buffers=[], bufferViews=[], accessors=[])

    def add(array, kind, component):
        array = np.ascontiguousarray(array)
        while len(blob) % 4:
            blob.append(0)
        doc.bufferViews.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=array.nbytes))
        blob.extend(array.tobytes())
        kw = {}
        if kind == "VEC3" and component == g.FLOAT:
            kw = dict(min=array.min(axis=0).tolist(), max=array.max(axis=0).tolist())
        doc.accessors.append(g.Accessor(bufferView=len(doc.bufferViews) - 1, componentType=component,
                                        count=len(array), type=kind, **kw))
        return len(doc.accessors) - 1

    attrs = g.Attributes(POSITION=add(vertices.astype("<f4"), "VEC3", g.FLOAT))
    for name, (array, kind, comp) in (extra_attributes or {}).items():
        setattr(attrs, name, add(array, kind, comp))
    prim = g.Primitive(attributes=attrs, indices=add(faces.astype("<u4").ravel(), "SCALAR", g.UNSIGNED_INT))
    if targets is not None:
        prim.targets = [{"POSITION": add(t.astype("<f4"), "VEC3", g.FLOAT)} for t in targets]
    doc.meshes = [g.Mesh(primitives=[prim], weights=weights)]
    return doc, blob, add


def _save(doc, blob, path):
    g = pygltflib
    while len(blob) % 4:
        blob.append(0)
    doc.buffers = [g.Buffer(byteLength=len(blob))]
    doc.set_binary_blob(bytes(blob))
    if str(path).endswith(".gltf"):
        doc.convert_buffers(g.BufferFormat.DATAURI)
    doc.save(str(path))


def test_gltf_morph_targets(boxes, tmp_path):
    g = pygltflib
    V, F, _ = boxes
    rest = V[0]
    d1 = np.zeros_like(rest)
    d1[:, 0] = 0.5
    d2 = 0.3 * np.sin(rest)
    doc, blob, add = _gltf(rest, F, targets=[d1, d2], weights=[0.0, 0.0])
    doc.nodes = [g.Node(mesh=0, translation=[0.0, 1.0, 0.0])]
    doc.scenes = [g.Scene(nodes=[0])]
    times = np.array([0.0, 1.0, 2.0], dtype="<f4")
    w = np.array([[0, 0], [1, 0], [0.5, 1]], dtype="<f4")
    doc.animations = [g.Animation(
        samplers=[g.AnimationSampler(input=add(times, "SCALAR", g.FLOAT), output=add(w.ravel(), "SCALAR", g.FLOAT),
                                     interpolation="LINEAR")],
        channels=[g.AnimationChannel(sampler=0, target=g.AnimationChannelTarget(node=0, path="weights"))])]
    for name in ("morph.glb", "morph.gltf"):
        _save(doc, bytearray(blob), tmp_path / name)
        seq = rigidseg.load_sequence(str(tmp_path / name))
        assert len(seq) == 3
        for k in range(3):
            want = rest + w[k, 0] * d1 + w[k, 1] * d2 + [0, 1, 0]
            np.testing.assert_allclose(seq.read(k)[0], want, atol=1e-5)
        np.testing.assert_array_equal(seq.read(0)[1], F)
    seq = read_gltf(tmp_path / "morph.glb", fps=4)
    assert len(seq) == 9
    np.testing.assert_allclose(seq.read(2)[0], rest + 0.5 * d1 + [0, 1, 0], atol=1e-5)  # t = 0.5


def test_gltf_skinned(boxes, tmp_path):
    g = pygltflib
    V, F, _ = boxes
    rest = V[0]
    n = len(rest)
    joints = np.zeros((n, 4), dtype="<u2")
    weights = np.zeros((n, 4), dtype="<f4")
    right = rest[:, 0] > 1.0
    joints[right, 0], joints[right, 1] = 1, 0
    weights[:, 0] = 1.0
    weights[right, 0], weights[right, 1] = 0.75, 0.25
    doc, blob, add = _gltf(rest, F, extra_attributes={
        "JOINTS_0": (joints, "VEC4", g.UNSIGNED_SHORT), "WEIGHTS_0": (weights, "VEC4", g.FLOAT)})
    joint_rest = [np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.5, 0.5])]   # joint 1 at the seam, child of 0
    ibm = np.stack([np.eye(4), np.eye(4)])
    ibm[0, :3, 3] = -joint_rest[0]
    ibm[1, :3, 3] = -joint_rest[1]
    times = np.array([0.0, 0.5, 1.5], dtype="<f4")
    quats = Rotation.from_rotvec([[0, 0, 0], [0, 0, 0.6], [0.4, -0.3, 1.2]]).as_quat().astype("<f4")  # x, y, z, w
    trans = np.array([[0, 0, 0], [0.2, 0.1, 0], [0.5, -0.2, 0.3]], dtype="<f4")
    doc.nodes = [g.Node(children=[1], translation=joint_rest[0].tolist()),
                 g.Node(translation=(joint_rest[1] - joint_rest[0]).tolist()),
                 g.Node(mesh=0, skin=0)]
    doc.scenes = [g.Scene(nodes=[0, 2])]
    doc.skins = [g.Skin(joints=[0, 1], inverseBindMatrices=add(
        ibm.transpose(0, 2, 1).reshape(2, 16).astype("<f4"), "MAT4", g.FLOAT))]
    t_in = add(times, "SCALAR", g.FLOAT)
    doc.animations = [g.Animation(
        samplers=[g.AnimationSampler(input=t_in, output=add(quats, "VEC4", g.FLOAT)),
                  g.AnimationSampler(input=t_in, output=add(trans, "VEC3", g.FLOAT))],
        channels=[g.AnimationChannel(sampler=0, target=g.AnimationChannelTarget(node=1, path="rotation")),
                  g.AnimationChannel(sampler=1, target=g.AnimationChannelTarget(node=0, path="translation"))])]
    _save(doc, blob, tmp_path / "skin.glb")

    slerp = Slerp(times, Rotation.from_quat(quats))

    def expected(t):
        r1 = slerp([t]).as_matrix()[0]
        tr0 = np.array([np.interp(t, times, trans[:, d]) for d in range(3)])
        w0 = np.eye(4)
        w0[:3, 3] = tr0
        local1 = np.eye(4)
        local1[:3, :3] = r1
        local1[:3, 3] = joint_rest[1] - joint_rest[0]
        w1 = w0 @ local1
        mats = [w0 @ ibm[0], w1 @ ibm[1]]
        h = np.c_[rest, np.ones(n)]
        out = np.zeros((n, 3))
        for k in range(2):
            for j in range(2):
                sel = joints[:, k] == j
                out[sel] += weights[sel, k, None] * (h[sel] @ mats[j].T)[:, :3]
        return out

    seq = read_gltf(tmp_path / "skin.glb")
    assert len(seq) == 3
    for k, t in enumerate(times):
        np.testing.assert_allclose(seq.read(k)[0], expected(float(t)), atol=1e-5)
    seq = read_gltf(tmp_path / "skin.glb", fps=10)
    assert len(seq) == 16
    np.testing.assert_allclose(seq.read(7)[0], expected(0.7), atol=1e-5)


def test_bad_gltf(boxes, tmp_path):
    g = pygltflib
    V, F, _ = boxes
    doc, blob, _ = _gltf(V[0], F)
    doc.nodes = [g.Node(mesh=0)]
    doc.scenes = [g.Scene(nodes=[0])]
    _save(doc, blob, tmp_path / "static.glb")
    with pytest.raises(InputError, match="has no animation"):
        read_gltf(tmp_path / "static.glb")
    (tmp_path / "junk.glb").write_bytes(b"glTF" + struct.pack("<II", 2, 10**6) + bytes(20))
    with pytest.raises(InputError, match="truncated GLB"):
        read_gltf(tmp_path / "junk.glb")
    (tmp_path / "junk.gltf").write_text("{ this is not json")
    with pytest.raises(InputError, match="neither a GLB file nor glTF JSON"):
        read_gltf(tmp_path / "junk.gltf")
    (tmp_path / "v1.gltf").write_text('{"asset": {"version": "1.0"}}')
    with pytest.raises(InputError, match="not a glTF 2.0 file"):
        read_gltf(tmp_path / "v1.gltf")
    with pytest.raises(InputError, match="fps must be a positive number"):
        read_gltf(tmp_path / "static.glb", fps=0)


# ----------------------------------------------------------------------------- objects
class Open3DLikeMesh:
    """Open3D's TriangleMesh API as the reader uses it: ``vertices`` and ``triangles``
    convertible with ``numpy.asarray`` (Open3D itself is a large optional install)."""

    def __init__(self, vertices, triangles):
        self.vertices = [tuple(v) for v in vertices]
        self.triangles = [tuple(t) for t in triangles]


def test_mesh_objects(boxes):
    V, F, _ = boxes
    meshes = [trimesh.Trimesh(v, F, process=False) for v in V]
    seq = rigidseg.load_sequence(meshes)
    assert len(seq) == 5
    np.testing.assert_allclose(seq.read(3)[0], V[3])
    seg = rigidseg.segment(meshes, mode="global")
    assert seg.num_clusters[0] == 2
    seq = from_mesh_objects([Open3DLikeMesh(v, F) for v in V])
    np.testing.assert_allclose(seq.read(4)[0], V[4])
    np.testing.assert_array_equal(seq.read(4)[1], F)
    with pytest.raises(InputError, match="one mesh is not a sequence"):
        from_mesh_objects(meshes[0])
