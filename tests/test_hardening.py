"""Hardening findings, one named regression test each: every bad input gets a one-line
error naming what is wrong, nothing hangs, nothing is silently wrong, nothing leaks.

The writers at the top build every input format by hand, to its specification; the fuzz
test (test_fuzz.py) mutates their output.
"""
from __future__ import annotations

import base64
import json
import os
import pickle
import signal
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import rigidseg
from rigidseg import cli
from rigidseg.errors import InputError
from rigidseg.datasets.synthetic import two_boxes


# ----------------------------------------------------------------------------- writers
def write_obj(path, V, F):
    with open(path, "w") as fh:
        fh.writelines(f"v {x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in V)
        fh.writelines("f " + " ".join(str(i + 1) for i in f) + "\n" for f in F)


def write_off(path, V, F):
    with open(path, "w") as fh:
        fh.write(f"OFF\n{len(V)} {len(F)} 0\n")
        fh.writelines(f"{x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in V)
        fh.writelines(f"{len(f)} " + " ".join(map(str, f)) + "\n" for f in F)


def write_ply(path, V, F, binary=False, big=False, coord="double"):
    fmt = "ascii" if not binary else ("binary_big_endian" if big else "binary_little_endian")
    head = (f"ply\nformat {fmt} 1.0\nelement vertex {len(V)}\nproperty {coord} x\nproperty {coord} y\n"
            f"property {coord} z\nelement face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n")
    with open(path, "wb") as fh:
        fh.write(head.encode("ascii"))
        if not binary:
            fh.write("".join(f"{x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in V).encode())
            fh.write("".join(f"3 {a} {b} {c}\n" for a, b, c in F).encode())
            return
        e = ">" if big else "<"
        fh.write(np.asarray(V, dtype=e + ("f8" if coord == "double" else "f4")).tobytes())
        rec = np.empty(len(F), dtype=[("n", "u1"), ("v", e + "i4", (3,))])
        rec["n"], rec["v"] = 3, F
        fh.write(rec.tobytes())


def write_stl(path, V, F):
    V, F = np.asarray(V, dtype=np.float64), np.asarray(F)
    with open(path, "wb") as fh:
        fh.write(b"rigidseg test".ljust(80, b" ") + struct.pack("<I", len(F)))
        for f in F:
            fh.write(struct.pack("<3f", 0, 0, 0) + V[f].astype("<f4").tobytes() + b"\0\0")


def write_pc2(path, frames):
    frames = np.asarray(frames, dtype="<f4")
    with open(path, "wb") as fh:
        fh.write(b"POINTCACHE2\0" + struct.pack("<iiffi", 1, frames.shape[1], 0.0, 1.0, frames.shape[0]))
        fh.write(frames.tobytes())


def write_mdd(path, frames):
    frames = np.asarray(frames, dtype=">f4")
    with open(path, "wb") as fh:
        fh.write(struct.pack(">ii", frames.shape[0], frames.shape[1]))
        fh.write(np.arange(frames.shape[0], dtype=">f4").tobytes() + frames.tobytes())


def gltf_document(frames, F):
    """A glTF 2.0 document and its buffer: frame 0 as the mesh, each later frame a morph
    target, and an animation whose keyframe k (time k) weights target k alone."""
    frames = np.asarray(frames, dtype=np.float32)
    n, nv = frames.shape[0], frames.shape[1]
    blobs, views, accessors = [], [], []

    def add(array, kind, component):
        data = np.ascontiguousarray(array).tobytes()
        offset = sum(len(b) for b in blobs)
        blobs.append(data + b"\0" * (-len(data) % 4))
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(data)})
        accessors.append({"bufferView": len(views) - 1, "componentType": component, "count": int(array.shape[0]),
                          "type": kind})
        return len(accessors) - 1

    position = add(frames[0], "VEC3", 5126)
    indices = add(np.asarray(F, dtype="<u4").reshape(-1, 1), "SCALAR", 5125)
    targets = [{"POSITION": add(frames[k] - frames[0], "VEC3", 5126)} for k in range(1, n)]
    times = add(np.arange(n, dtype="<f4").reshape(-1, 1), "SCALAR", 5126)
    weights = add(np.eye(n, dtype="<f4")[:, 1:].reshape(-1, 1), "SCALAR", 5126)
    blob = b"".join(blobs)
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
           "nodes": [{"mesh": 0}], "meshes": [{"primitives": [{"attributes": {"POSITION": position},
                                                               "indices": indices, "targets": targets}]}],
           "animations": [{"samplers": [{"input": times, "output": weights, "interpolation": "LINEAR"}],
                           "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}],
           "buffers": [{"byteLength": len(blob)}], "bufferViews": views, "accessors": accessors}
    return doc, blob


def write_gltf(path, frames, F, doc=None, blob=None, uri=None):
    """``.glb`` (binary chunk) or ``.gltf`` (a data URI, or the buffer in the file ``uri``)."""
    if doc is None:
        doc, blob = gltf_document(frames, F)
    path = Path(path)
    if path.suffix == ".glb":
        js = json.dumps(doc).encode()
        js += b" " * (-len(js) % 4)
        body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(blob), 0x004E4942) + blob
        path.write_bytes(b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body)
        return
    doc = json.loads(json.dumps(doc))
    if uri is None:
        doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    else:
        doc["buffers"][0]["uri"] = uri
    path.write_text(json.dumps(doc))


def boxes(num_frames=6, resolution=3):
    """Two boxes moving apart: a small dynamic mesh (92 vertices at resolution 3)."""
    V, F, _ = two_boxes(num_frames=num_frames, resolution=resolution)
    return V, F


def frames_folder(folder, V, F, writer=write_obj, ext=".obj", names=None):
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for i, v in enumerate(V):
        writer(folder / f"{names[i] if names else f'f{i}'}{ext}", v, F)
    return folder


def run(*args, capsys=None):
    """``rigidseg ARGS`` in this process: (exit status, stderr). A traceback fails the test."""
    code = cli.main([str(a) for a in args])
    err = capsys.readouterr().err if capsys is not None else ""
    return code, err


def one_line(capsys, *args, fragments=()):
    """Run the CLI and check it fails with one line naming every fragment."""
    code, err = run(*args, capsys=capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    for f in fragments:
        assert f in lines[0], lines[0]
    return lines[0]


def leftovers(folder, name):
    """Temporaries of ``name`` (parts, old folders) in ``folder``."""
    return [p.name for p in Path(folder).iterdir() if p.name.startswith(f".{name}.")]


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory):
    V, F = boxes()
    return frames_folder(tmp_path_factory.mktemp("boxes") / "seq", V, F)


@pytest.fixture(scope="module")
def result_dir(tmp_path_factory, seq_dir):
    """A time-varying result: its labels.npz holds one array per frame to damage."""
    out = tmp_path_factory.mktemp("result") / "r"
    assert cli.main(["segment", str(seq_dir), "--out", str(out), "--mode", "time-varying", "--quiet"]) == 0
    return out


class _Marker:
    """Unpickling this creates a file: proof that a pickle was (not) loaded."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def pickled_npz(path, marker, evil="evil", **arrays):
    """An .npz whose member ``evil`` is an object array that runs code when unpickled."""
    arrays[evil] = np.array([_Marker(marker)], dtype=object)
    with zipfile.ZipFile(path, "w") as zf:
        for key, value in arrays.items():
            with zf.open(f"{key}.npy", "w") as fh:
                np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=True)


# ============================================================================= security
@pytest.mark.parametrize("uri", ["../outside/data.bin", "..%2Foutside%2Fdata.bin", "ABSOLUTE",
                                 "file:///etc/passwd", "sub/../../outside/data.bin"])
def test_gltf_buffer_uri_outside_the_folder_is_refused(tmp_path, uri):
    V, F = boxes(4)
    doc, blob = gltf_document(V, F)
    (tmp_path / "outside").mkdir()
    (tmp_path / "outside" / "data.bin").write_bytes(blob)
    (tmp_path / "scene" / "sub").mkdir(parents=True)
    uri = str(tmp_path / "outside" / "data.bin") if uri == "ABSOLUTE" else uri
    write_gltf(tmp_path / "scene" / "a.gltf", V, F, doc=doc, blob=blob, uri=uri)
    with pytest.raises(InputError, match="buffer 0: uri .* (outside the file's folder|absolute path|not allowed)"):
        rigidseg.load_sequence(tmp_path / "scene" / "a.gltf")
    # a relative path inside the folder is read
    (tmp_path / "scene" / "sub" / "data.bin").write_bytes(blob)
    write_gltf(tmp_path / "scene" / "b.gltf", V, F, doc=doc, blob=blob, uri="sub/data%2Ebin")
    np.testing.assert_allclose(rigidseg.load_sequence(tmp_path / "scene" / "b.gltf").read(3)[0], V[3], atol=1e-5)


def test_pickled_arrays_are_never_loaded(tmp_path, result_dir, seq_dir, capsys):
    marker = tmp_path / "unpickled"
    # labels.npz of a result
    bad = tmp_path / "bad-result"
    bad.mkdir()
    for name in ("summary.json", "motions.npz"):
        (bad / name).write_bytes((result_dir / name).read_bytes())
    keys = json.loads((result_dir / "summary.json").read_text())["frames"]
    summary = json.loads((result_dir / "summary.json").read_text())
    summary["frames"] = keys[:-1] + ["evil"]
    (bad / "summary.json").write_text(json.dumps(summary))
    with np.load(result_dir / "labels.npz") as z:
        pickled_npz(bad / "labels.npz", marker, **{k: z[k] for k in keys})
    with pytest.raises(InputError, match="object array"):
        rigidseg.Segmentation.load(bad)
    # matches, displacements, a truth file, an .npz input
    pickled_npz(tmp_path / "matches.npz", marker, "forward_0", registered_0=np.zeros((3, 3)), backward_0=np.zeros(3, int))
    with pytest.raises(InputError, match="object array"):
        from rigidseg.unconstrained.matching import load_matches
        load_matches(tmp_path / "matches.npz")
    pickled_npz(tmp_path / "disp.npz", marker, "disp_1", disp_0=np.zeros((3, 3)))
    one_line(capsys, "segment", seq_dir, "--out", tmp_path / "o", "--displacements", tmp_path / "disp.npz",
             fragments=("disp.npz", "object array"))
    from rigidseg.unconstrained.matching import load_displacements
    with pytest.raises(InputError, match="object array"):
        load_displacements(tmp_path / "disp.npz")
    pickled_npz(tmp_path / "truth.npz", marker, global_labels=np.zeros(3, int), tv_labels=np.zeros((2, 3), int))
    one_line(capsys, "evaluate", result_dir, "--truth", tmp_path / "truth.npz", fragments=("object array",))
    V, F = boxes(3)
    pickled_npz(tmp_path / "in.npz", marker, "faces", vertices=V)
    with pytest.raises(InputError, match="object array"):
        rigidseg.load_sequence(tmp_path / "in.npz")
    assert not marker.exists()


# ============================================================================= hangs, memory
@pytest.mark.parametrize("children", [{0: [0]}, {0: [1], 1: [0]}, {0: [1], 1: [2], 2: [1]}])
def test_gltf_node_cycle_is_an_error_not_a_hang(tmp_path, children, capsys):
    V, F = boxes(4)
    doc, blob = gltf_document(V, F)
    doc["nodes"] = [{"mesh": 0}, {}, {}]
    for node, kids in children.items():
        doc["nodes"][node]["children"] = kids
    write_gltf(tmp_path / "cycle.glb", V, F, doc=doc, blob=blob)
    with pytest.raises(InputError, match="cycle|itself"):
        rigidseg.load_sequence(tmp_path / "cycle.glb")
    one_line(capsys, "segment", tmp_path / "cycle.glb", "--out", tmp_path / "o", fragments=("cycle.glb",))


def test_gltf_node_with_two_parents_is_an_error(tmp_path):
    V, F = boxes(4)
    doc, blob = gltf_document(V, F)
    doc["nodes"] = [{"mesh": 0}, {"children": [0]}, {"children": [0]}]
    doc["scenes"] = [{"nodes": [1, 2]}]
    write_gltf(tmp_path / "two.glb", V, F, doc=doc, blob=blob)
    with pytest.raises(InputError, match="child of two nodes"):
        rigidseg.load_sequence(tmp_path / "two.glb")


@pytest.mark.parametrize("kind", ["off", "ply-ascii", "ply-binary", "pc2", "mdd", "gltf-count", "npy"])
def test_declared_counts_are_checked_against_the_file_size(tmp_path, kind):
    """Each file declares about 10^9 records and holds a few: refused at once, by size."""
    V, F = boxes(3)
    if kind == "off":
        p = tmp_path / "a.off"
        p.write_text("OFF\n1000000000 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
        match = "declares 1000000000 vertices .* more than the"
    elif kind.startswith("ply"):
        p = tmp_path / "a.ply"
        write_ply(p, V[0], F, binary=kind == "ply-binary")
        data = p.read_bytes().replace(f"element vertex {V.shape[1]}".encode(), b"element vertex 1000000000")
        p.write_bytes(data)
        match = "1000000000 vertex records, more than the"
    elif kind in ("pc2", "mdd"):
        p = tmp_path / f"a.{kind}"
        (write_pc2 if kind == "pc2" else write_mdd)(p, V)
        data = bytearray(p.read_bytes())
        if kind == "pc2":
            data[16:20] = struct.pack("<i", 10 ** 9)
        else:
            data[4:8] = struct.pack(">i", 10 ** 9)
        p.write_bytes(bytes(data))
        write_obj(tmp_path / "a.obj", V[0], F)
        match = "truncated|not an MDD point cache"
    elif kind == "npy":
        p = tmp_path / "a.npy"
        np.save(p, V)
        data = p.read_bytes().replace(f"({V.shape[0]}, {V.shape[1]}, 3)".encode(), f"({10 ** 9}, {V.shape[1]}, 3)".encode())
        p.write_bytes(data)
        write_obj(tmp_path / "a.obj", V[0], F)
        match = "not a readable .npy"
    else:
        p = tmp_path / "a.glb"
        doc, blob = gltf_document(V, F)
        doc["accessors"][doc["meshes"][0]["primitives"][0]["targets"][0]["POSITION"]].pop("bufferView")
        doc["accessors"][doc["meshes"][0]["primitives"][0]["targets"][0]["POSITION"]]["count"] = 10 ** 9
        write_gltf(p, V, F, doc=doc, blob=blob)
        match = "declares 1000000000 elements and no data"
    with pytest.raises(InputError, match=match):
        if p.suffix in (".off", ".ply"):
            rigidseg.read_mesh(p)
        else:
            rigidseg.load_sequence(p).read(0)


# ============================================================================= tracebacks
def test_obj_with_bytes_that_are_not_utf8_is_a_one_line_error(tmp_path, capsys):
    V, F = boxes(6)
    folder = frames_folder(tmp_path / "s", V, F)
    text = (folder / "f2.obj").read_bytes().splitlines(keepends=True)
    text[3] = b"v 0.5 \xff\xfe\x80 0.25\n"
    (folder / "f2.obj").write_bytes(b"".join(text))
    line = one_line(capsys, "segment", folder, "--out", tmp_path / "o", fragments=("f2.obj", "line 4", "\\xff\\xfe\\x80"))
    assert line.isascii()
    with pytest.raises(InputError, match="line 4"):
        rigidseg.read_mesh(folder / "f2.obj")


@pytest.mark.parametrize("damage", ["not-a-zip", "truncated", "truncated-member"])
def test_npz_that_is_not_a_zip_or_is_truncated(tmp_path, damage, capsys):
    V, F = boxes(4)
    p = tmp_path / "in.npz"
    np.savez_compressed(p, vertices=V, faces=F)
    data = p.read_bytes()
    if damage == "not-a-zip":
        p.write_bytes(b"PK\x03\x04 certainly not a zip file" * 3)
    elif damage == "truncated":
        p.write_bytes(data[: len(data) // 2])
    else:  # the central directory is intact, one member's data is not
        i = data.index(b"vertices.npy") + 200
        p.write_bytes(data[:i] + bytes(len(data) - i - 200) + data[-200:])
    with pytest.raises(InputError, match="in.npz"):
        rigidseg.load_sequence(p).read(0)
    one_line(capsys, "segment", p, "--out", tmp_path / "o", fragments=("in.npz",))


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["accessors"][0].update(bufferView=99), "bufferView 99 does not exist"),
    (lambda d: d["accessors"][0].update(count=-4), "count must be a non-negative integer"),
    (lambda d: d["nodes"][0].update(children=[7]), "child 7 does not exist"),
    (lambda d: d["buffers"][0].update(byteLength="1000"), "byteLength must be a non-negative integer"),
    (lambda d: d["accessors"][0].update(byteOffset=1 << 40), "reaches past the end"),
    (lambda d: d["accessors"].__setitem__(1, "junk"), "accessors 1 is not an object"),
    (lambda d: d["animations"][0]["samplers"][0].update(interpolation="WIGGLE"), "unknown interpolation"),
    (lambda d: d["nodes"][0].update(matrix=[1, 2, 3]), "matrix must be 16 finite numbers"),
    (lambda d: d["meshes"][0]["primitives"][0]["attributes"].update(POSITION=[0]), "accessor \\[0\\] does not exist"),
])
def test_malformed_gltf_fields_are_one_line_errors(tmp_path, edit, message):
    V, F = boxes(4)
    doc, blob = gltf_document(V, F)
    edit(doc)
    write_gltf(tmp_path / "a.glb", V, F, doc=doc, blob=blob)
    with pytest.raises(InputError, match=message):
        seq = rigidseg.load_sequence(tmp_path / "a.glb")
        seq.read(1)


def test_huge_integers_are_refused_by_the_parameter_check(tmp_path, seq_dir, capsys):
    one_line(capsys, "segment", seq_dir, "--out", tmp_path / "o", "--seed", str(10 ** 24), fragments=("seed",))
    for params in ({"seed": 2 ** 70}, {"max_clusters": 1e20}, {"max_clusters": 2 ** 40}, {"window": 10 ** 30},
                   {"eps": 10 ** 400}, {"kmeans_restarts": 10 ** 9}, {"fit_rings": 10 ** 6}):
        (tmp_path / "p.json").write_text(json.dumps({"params": params}))
        name = next(iter(params))
        one_line(capsys, "segment", seq_dir, "--out", tmp_path / "o", "--params", tmp_path / "p.json",
                 fragments=(name,))
        with pytest.raises(InputError, match=name):
            rigidseg.Params(**params).validate()


def test_output_that_cannot_be_written_is_a_one_line_error(tmp_path, seq_dir, result_dir, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    one_line(capsys, "segment", seq_dir, "--out", blocker / "out", fragments=("a-file", "not a folder"))
    one_line(capsys, "view", result_dir, "--out", blocker / "v.html", fragments=("a-file",))
    one_line(capsys, "evaluate", result_dir, "--truth", tmp_path / "none.npz", "--json", blocker / "e.json",
             fragments=("a-file",))
    one_line(capsys, "export", result_dir, "--gltf", blocker / "a.glb", fragments=("a-file",))
    one_line(capsys, "export", result_dir, "--ply", blocker / "meshes", fragments=("a-file",))
    if os.path.isdir("/sys") and not os.access("/sys", os.W_OK) or os.geteuid() == 0:
        one_line(capsys, "segment", seq_dir, "--out", "/sys/rigidseg-out", fragments=("/sys/rigidseg-out",))
    assert not leftovers(tmp_path, "out")


def test_out_that_would_replace_the_input_is_refused(tmp_path, capsys):
    V, F = boxes(6)
    frames = frames_folder(tmp_path / "data" / "seq", V, F)
    for out in (frames, tmp_path / "data"):
        one_line(capsys, "segment", frames, "--out", out, "--overwrite", fragments=("would replace the input",))
    assert len(list(frames.glob("*.obj"))) == 6


def test_file_names_that_are_not_utf8_are_named(tmp_path):
    V, F = boxes(4)
    frames = frames_folder(tmp_path / "s", V, F)
    os.rename(frames / "f2.obj", frames / os.fsdecode(b"f\xff2.obj"))
    with pytest.raises(InputError, match="not valid UTF-8"):
        rigidseg.load_sequence(frames)


def test_a_full_disk_is_a_one_line_error_and_leaves_nothing(tmp_path, seq_dir, result_dir):
    """A file-size limit stands for a full disk: every write beyond it fails (EFBIG)."""
    def small_files():
        import resource

        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (2000, 2000))

    for args, out in ((["segment", seq_dir, "--out", tmp_path / "o"], tmp_path / "o"),
                      (["view", result_dir, "--out", tmp_path / "v.html"], tmp_path / "v.html")):
        r = subprocess.run([sys.executable, "-m", "rigidseg.cli", *map(str, args)], capture_output=True, text=True,
                           preexec_fn=small_files, timeout=300)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "cannot write" in r.stderr and out.name in r.stderr
        assert not out.exists() and not leftovers(tmp_path, out.name)


def test_a_write_failing_inside_the_result_leaves_nothing(tmp_path, monkeypatch):
    import errno

    from rigidseg import segmentation

    V, F = boxes(6)
    seg = rigidseg.segment(V, faces=F, mode="global")

    def full(path, arrays, compress=False):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(segmentation, "write_npz", full)
    with pytest.raises(InputError, match="r: cannot write here: No space left on device"):
        seg.save(tmp_path / "r")
    assert not (tmp_path / "r").exists() and not leftovers(tmp_path, "r")


@pytest.mark.parametrize("name", ["file", "allow_pickle", "fix_imports", "args", "kwds"])
def test_frame_names_that_are_savez_keywords_are_kept(tmp_path, name):
    V, F = boxes(6)
    folder = frames_folder(tmp_path / "s", V, F, names=["a", "b", name, "d", "e", "f"])
    seg = rigidseg.segment(rigidseg.load_sequence(folder), mode="time-varying")  # labels stored per frame
    seg.save(tmp_path / "r")
    back = rigidseg.Segmentation.load(tmp_path / "r")
    assert name in back.keys and len(back.labels) == 6
    with np.load(tmp_path / "r" / "labels.npz") as z:
        assert sorted(z.files) == sorted(seg.keys)


@pytest.mark.parametrize("damage, message", [
    ("no-frames", "no 'frames' entry"),
    ("summary-list", "must hold a JSON object, it holds a list"),
    ("frame-missing", "has no labels"),
    ("truncated-labels", "labels.npz"),
    ("object-array", "object array"),
    ("float-labels", "integer >= -1"),
    ("nan-motion", "NaN"),
    ("traversal-key", "not a plain file name"),
])
def test_view_of_a_damaged_result_is_a_one_line_error(tmp_path, result_dir, damage, message, capsys):
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("summary.json", "labels.npz", "motions.npz"):
        (bad / name).write_bytes((result_dir / name).read_bytes())
    summary = json.loads((bad / "summary.json").read_text())
    with np.load(bad / "labels.npz") as z:
        labels = {k: z[k] for k in z.files}
    if damage == "no-frames":
        del summary["frames"]
    elif damage == "summary-list":
        summary = [summary]
    elif damage == "frame-missing":
        labels.pop(summary["frames"][2])
    elif damage == "truncated-labels":
        data = (bad / "labels.npz").read_bytes()
        (bad / "labels.npz").write_bytes(data[: len(data) - 300])
    elif damage == "object-array":
        labels[summary["frames"][1]] = np.array([1, "x"], dtype=object)
    elif damage == "float-labels":
        labels[summary["frames"][1]] = labels[summary["frames"][1]] + 0.5
    elif damage == "nan-motion":
        with np.load(bad / "motions.npz") as z:
            motions = {k: z[k] for k in z.files}
        key = next(k for k in motions if k.startswith("residual/"))
        motions[key] = motions[key] * np.nan
        np.savez(bad / "motions.npz", **motions)
    elif damage == "traversal-key":
        old = summary["frames"][0]
        summary["frames"][0] = "../escaped"
        labels["../escaped"] = labels.pop(old)
    (bad / "summary.json").write_text(json.dumps(summary))
    if damage not in ("truncated-labels",):
        np.savez(bad / "labels.npz", **labels) if damage != "object-array" else _save_pickled(bad / "labels.npz", labels)
    for command in (["view", bad], ["export", bad, "--labels", tmp_path / "l.npy", "--ply", tmp_path / "ply"]):
        one_line(capsys, *command, fragments=(message,))
    assert not (tmp_path / "escaped.ply").exists()


def _save_pickled(path, arrays):
    with zipfile.ZipFile(path, "w") as zf:
        for key, value in arrays.items():
            with zf.open(f"{key}.npy", "w") as fh:
                np.lib.format.write_array(fh, np.asanyarray(value), allow_pickle=True)


def test_displacements_holding_an_object_array_is_a_one_line_error(tmp_path, seq_dir, capsys):
    _save_pickled(tmp_path / "d.npz", {"disp_0": np.array([None, 1], dtype=object)})
    one_line(capsys, "segment", seq_dir, "--out", tmp_path / "o", "--displacements", tmp_path / "d.npz",
             fragments=("d.npz", "disp_0", "object array"))
    assert not (tmp_path / "o").exists()


def test_python_api_unknown_keyword_and_params_mapping():
    V, F = boxes(6)
    with pytest.raises(InputError, match="unknown parameter 'windw'; did you mean 'window'"):
        rigidseg.segment(V, faces=F, windw=5)
    from types import MappingProxyType

    seg = rigidseg.segment(V, faces=F, params=MappingProxyType({"mode": "global", "window": 3}))
    assert seg.mode == "global" and seg.params.window == 3
    with pytest.raises(InputError, match="unknown parameter"):
        rigidseg.segment(V, faces=F, params={"windw": 3})
    with pytest.raises(InputError, match="params must be"):
        rigidseg.segment(V, faces=F, params=[("window", 3)])


# ============================================================================= silently wrong
@pytest.mark.parametrize("damage, fragments", [
    ("index-out-of-range", ("f3.obj", "line", "face index 99999 is out of range")),
    ("index-zero", ("f3.obj", "line", "face index 0")),
    ("index-negative", ("f3.obj", "line", "relative face index -500")),
    ("two-vertex-face", ("f3.obj", "line", "at least 3 vertices, this one has 2")),
    ("v-typed-as-w", ("f3.obj", "line 7", "unknown OBJ statement 'w'")),
])
def test_a_bad_face_in_one_frame_is_an_error_not_a_mode_switch(tmp_path, damage, fragments, capsys):
    V, F = boxes(6)
    folder = frames_folder(tmp_path / "s", V, F)
    lines = (folder / "f3.obj").read_text().splitlines()
    nv = V.shape[1]
    if damage == "index-out-of-range":
        lines[nv + 4] = "f 1 2 99999"
    elif damage == "index-zero":
        lines[nv + 4] = "f 0 1 2"
    elif damage == "index-negative":
        lines[nv + 4] = "f 1 2 -500"
    elif damage == "two-vertex-face":
        lines[nv + 4] = "f 1 2"
    else:
        lines[6] = "w" + lines[6][1:]
    (folder / "f3.obj").write_text("\n".join(lines) + "\n")
    one_line(capsys, "segment", folder, "--out", tmp_path / "o", fragments=fragments)
    assert not (tmp_path / "o").exists()


def test_binary_ply_declaring_fewer_faces_than_it_holds_is_an_error(tmp_path, capsys):
    V, F = boxes(6)
    folder = frames_folder(tmp_path / "s", V, F, writer=lambda p, v, f: write_ply(p, v, f, binary=True), ext=".ply")
    data = (folder / "f2.ply").read_bytes()
    (folder / "f2.ply").write_bytes(data.replace(f"element face {len(F)}".encode(), f"element face {len(F) - 5}".encode()))
    one_line(capsys, "segment", folder, "--out", tmp_path / "o", fragments=("f2.ply", "bytes after the last record"))


def test_a_frame_that_reads_but_differs_is_an_error_under_auto(tmp_path, capsys):
    """A valid mesh with one vertex fewer in one frame of a dynamic sequence: under auto an
    error naming it; --sequence unconstrained is the way to say the frames differ."""
    V, F = boxes(6)
    folder = frames_folder(tmp_path / "s", V, F)
    keep = np.ones(V.shape[1], bool)
    keep[F[0, 0]] = False
    faces = F[keep[F].all(axis=1)]
    remap = np.cumsum(keep) - 1
    write_obj(folder / "f4.obj", V[4][keep], remap[faces])
    one_line(capsys, "segment", folder, "--out", tmp_path / "o",
             fragments=("f4.obj", f"{V.shape[1] - 1} vertices", "5 of the 6 frames", "--sequence unconstrained"))


def test_a_topology_change_shared_by_several_frames_still_switches_to_unconstrained(tmp_path):
    """Half the frames on one triangulation, half on another: not a corrupt frame."""
    V2, F2 = boxes(6, resolution=2)
    V3, F3 = boxes(6, resolution=3)
    frames = [(V2[k], F2) for k in range(3)] + [(V3[k], F3) for k in range(3, 6)]
    seg = rigidseg.segment(frames, mode="global", window=3)
    assert seg.sequence == "unconstrained"
    assert [len(lab) for lab in seg.labels] == [V2.shape[1]] * 3 + [V3.shape[1]] * 3


@pytest.mark.parametrize("header", ["more-vertices", "fewer-vertices", "more-faces", "fewer-faces"])
def test_off_headers_that_lie_are_errors(tmp_path, header, capsys):
    V, F = boxes(6)
    folder = frames_folder(tmp_path / "s", V, F, writer=write_off, ext=".off")
    nv, nf = V.shape[1], len(F)
    counts = {"more-vertices": (nv + 20, nf), "fewer-vertices": (nv - 20, nf), "more-faces": (nv, nf + 20),
              "fewer-faces": (nv, nf - 20)}[header]
    text = (folder / "f1.off").read_text().replace(f"{nv} {nf} 0", "%d %d 0" % counts, 1)
    (folder / "f1.off").write_text(text)
    one_line(capsys, "segment", folder, "--out", tmp_path / "o", fragments=("f1.off",))


@pytest.mark.parametrize("shape", ["non-manifold", "duplicate-faces"])
def test_one_label_per_vertex_of_the_file_on_non_manifold_input(tmp_path, shape):
    V, F = boxes(6)
    if shape == "non-manifold":  # two triangles hanging from one vertex of the box
        apex, n = int(F[0, 0]), V.shape[1]
        extra = np.concatenate([V[:, [apex]] + [[[0, -0.5, -0.5]]], V[:, [apex]] + [[[0, 0.5, -0.5]]],
                                V[:, [apex]] + [[[0, -0.5, 0.5]]]], axis=1)
        V = np.concatenate([V, extra], axis=1)
        F = np.vstack([F, [[apex, n, n + 1], [apex, n + 2, n + 1]]])
    else:
        F = np.vstack([F, F[:7]])
    folder = frames_folder(tmp_path / "s", V, F)
    counts = [sum(1 for line in p.read_text().splitlines() if line.startswith("v ")) for p in sorted(folder.iterdir())]
    seg = rigidseg.segment(rigidseg.load_sequence(folder), mode="global")
    assert [len(lab) for lab in seg.labels] == counts == [V.shape[1]] * 6
    assert seg.sequence == "dynamic"


def test_obj_coordinates_are_read_as_float64(tmp_path):
    (tmp_path / "a.obj").write_text("v 1000000.123456789 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n")
    assert rigidseg.read_mesh(tmp_path / "a.obj")[0][0, 0] == 1000000.123456789
    write_ply(tmp_path / "a.ply", [[1000000.123456789, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 1, 2]], binary=True)
    assert rigidseg.read_mesh(tmp_path / "a.ply")[0][0, 0] == 1000000.123456789


def test_npz_faces_and_vertices_must_be_what_the_array_api_accepts(tmp_path):
    V, F = boxes(4)
    np.savez(tmp_path / "f.npz", vertices=V, faces=F + 0.5)
    with pytest.raises(InputError, match="faces must be integer vertex indices, dtype is float64"):
        rigidseg.load_sequence(tmp_path / "f.npz")
    np.savez(tmp_path / "c.npz", vertices=V + 1j, faces=F)
    with pytest.raises(InputError, match="must be real numbers, dtype is complex128"):
        rigidseg.load_sequence(tmp_path / "c.npz")
    with pytest.raises(InputError, match="must be real numbers"):
        rigidseg.segment(V.astype(complex), faces=F)


def test_num_clusters_above_what_the_mesh_allows_is_an_error(tmp_path, seq_dir, capsys):
    nv = 92
    one_line(capsys, "segment", seq_dir, "--out", tmp_path / "o", "--mode", "global", "--num-clusters", "100000",
             fragments=("num_clusters 100000", f"at most {nv}"))
    line = one_line(capsys, "segment", seq_dir, "--out", tmp_path / "o", "--mode", "global", "--num-clusters", "80",
                    fragments=("num_clusters 80", "clusters"))
    assert not (tmp_path / "o").exists(), line
    V, F = boxes(6)
    seg = rigidseg.segment(V, faces=F, mode="global", num_clusters=4)
    assert set(seg.num_clusters) == {4}


@pytest.mark.parametrize("name, title", [("02__VIEWER_JS__", None), ("02<!--<script>", None),
                                         ("02<script><b>", "__DATA__ and __VIEWER_JS__ </script>")])
def test_viewer_page_survives_any_frame_name_and_title(tmp_path, name, title):
    from rigidseg.viz.view import build_view

    V, F = boxes(6)
    folder = frames_folder(tmp_path / "s", V, F, names=["00", "01", name, "03", "04", "05"])
    seq = rigidseg.load_sequence(folder)
    page = build_view(rigidseg.segment(seq), seq, title=title)
    import re

    from rigidseg.viz import view

    assert page.count("<script") == 3 and page.count("</script>") == 3  # errors, data, viewer
    from importlib import resources

    web = resources.files(view.__package__).joinpath("web")
    viewer_js, errors_js = (web.joinpath(n).read_text("utf-8") for n in ("viewer.js", "errors.js"))
    assert page.count(viewer_js) == 1 and page.count(errors_js) == 1
    data = json.loads(re.search(r'<script id="rigidseg-data" type="application/json">(.*?)</script>', page, re.S).group(1))
    assert name in [f["key"] for f in data["frames"]]
    if title:
        assert data["title"] == title


def test_misleading_messages_are_gone(tmp_path, capsys):
    V, F = boxes(6)
    # one coordinate of 1e308 (finite, but its square overflows)
    folder = frames_folder(tmp_path / "a", V, F)
    lines = (folder / "f1.obj").read_text().splitlines()
    lines[5] = "v 1e308 0 0"
    (folder / "f1.obj").write_text("\n".join(lines) + "\n")
    one_line(capsys, "segment", folder, "--out", tmp_path / "o", fragments=("f1.obj", "vertex 5", "1e+308", "rescale"))
    # every coordinate near 1e300
    folder = frames_folder(tmp_path / "b", V * 1e300, F)
    one_line(capsys, "segment", folder, "--out", tmp_path / "o", fragments=("f0.obj", "e+300", "rescale"))
    # a 0-triangle STL among two frames, and a 2-frame input
    folder = frames_folder(tmp_path / "c", V[:2], F, writer=write_stl, ext=".stl")
    write_stl(folder / "f1.stl", V[1], F[:0])
    line = one_line(capsys, "segment", folder, "--out", tmp_path / "o", fragments=("f1.stl",))
    assert "window" not in line
    folder = frames_folder(tmp_path / "d", V[:2], F)
    one_line(capsys, "segment", folder, "--out", tmp_path / "o", fragments=("window 5", "2 frames", "--window 2"))
    assert cli.main(["segment", str(folder), "--out", str(tmp_path / "o"), "--window", "2", "--quiet"]) == 0


def test_label_store_holds_long_sequences_on_disk_and_saves_alike(tmp_path):
    from rigidseg.segmentation import LabelStore

    V, F = boxes(6)
    seg = rigidseg.segment(V, faces=F)
    store = LabelStore()
    for lab in list(seg.labels) * 50:
        store.append(lab)
    assert len(store) == 300 and store.stored <= 2 * len(set(l.tobytes() for l in seg.labels))
    assert all(np.array_equal(store[k], seg.labels[k % 6]) for k in (0, 5, 6, 299, -1))
    seg.save(tmp_path / "list")
    seg.labels = LabelStore()
    for lab in store[:6]:
        seg.labels.append(lab)
    seg.save(tmp_path / "store")
    with np.load(tmp_path / "list" / "labels.npz") as a, np.load(tmp_path / "store" / "labels.npz") as b:
        assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files)


# ============================================================================= interruption
def _dead_pid():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_stale_parts_are_removed_and_a_stranded_result_restored(tmp_path):
    from rigidseg.atomic import atomic_dir, recover

    out = tmp_path / "r"
    dead = _dead_pid()
    stale = tmp_path / f".r.{dead}.abc12345.part"
    stale.mkdir()
    (stale / "labels.npz").write_text("half")
    live_writer = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        live = tmp_path / f".r.{live_writer.pid}.def67890.part"
        live.mkdir()
        # the previous result, stranded between the two renames of an overwrite
        old = tmp_path / f".r.{dead}.ghi13579.old"
        (old / "previous").mkdir(parents=True)
        (old / "previous" / "summary.json").write_text("{}")
        recover(out)
        assert (out / "summary.json").exists()          # restored
        assert not stale.exists() and not old.exists()  # stale temporaries removed
        assert live.exists()                            # a live writer's part is left alone
        with atomic_dir(out, overwrite=True) as tmp:
            assert tmp.name.startswith(f".r.{os.getpid()}.")
            (tmp / "summary.json").write_text('{"new": 1}')
        assert json.loads((out / "summary.json").read_text()) == {"new": 1}
        assert leftovers(tmp_path, "r") == [live.name]
    finally:
        live_writer.kill()
        live_writer.wait()


def test_a_stranded_old_folder_is_removed_when_the_new_result_is_in_place(tmp_path):
    from rigidseg.atomic import recover

    out = tmp_path / "r"
    out.mkdir()
    (out / "summary.json").write_text('{"new": 1}')
    old = tmp_path / f".r.{_dead_pid()}.zzz00000.old"
    (old / "previous").mkdir(parents=True)
    recover(out)
    assert not old.exists() and json.loads((out / "summary.json").read_text()) == {"new": 1}
