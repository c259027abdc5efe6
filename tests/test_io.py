"""Reading sequences: natural order, formats through OpenMesh, laziness, validation."""
import numpy as np
import pytest

import rigidseg
from rigidseg.errors import InputError
from rigidseg.io import natural_key


def write_obj(path, V, F, quads=False):
    with open(path, "w") as fh:
        for v in V:
            fh.write(f"v {v[0]:.17g} {v[1]:.17g} {v[2]:.17g}\n")
        for f in F:
            fh.write("f " + " ".join(str(i + 1) for i in f) + "\n")


def write_ascii_ply(path, V, F):
    with open(path, "w") as fh:
        fh.write(f"ply\nformat ascii 1.0\nelement vertex {len(V)}\nproperty float x\nproperty float y\n"
                 f"property float z\nelement face {len(F)}\nproperty list uchar int vertex_indices\nend_header\n")
        for v in V:
            fh.write(f"{v[0]} {v[1]} {v[2]}\n")
        for f in F:
            fh.write(f"3 {f[0]} {f[1]} {f[2]}\n")


TET_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
TET_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def test_natural_order():
    names = ["f10.obj", "f2.obj", "f1.obj"]
    assert sorted(names, key=natural_key) == ["f1.obj", "f2.obj", "f10.obj"]


def test_folder_is_read_in_natural_order_with_stems_as_keys(tmp_path):
    for i in (10, 2, 1):
        write_obj(tmp_path / f"pose{i}.obj", TET_V + i, TET_F)
    seq = rigidseg.load_sequence(tmp_path)
    assert seq.keys == ["pose1", "pose2", "pose10"]
    V, F = seq.read(2)
    assert np.allclose(V, TET_V + 10) and np.array_equal(F, TET_F)
    frames = list(seq.iter_frames(prefetch=2))
    assert [float(v[0][0, 0]) for v in frames] == [1.0, 2.0, 10.0]


def test_ply_and_quads_are_read_and_triangulated(tmp_path):
    write_ascii_ply(tmp_path / "a.ply", TET_V, TET_F)
    V, F = rigidseg.read_mesh(tmp_path / "a.ply")
    assert V.shape == (4, 3) and F.shape == (4, 3)
    cube_v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    write_obj(tmp_path / "cube.obj", cube_v, quads)
    V, F = rigidseg.read_mesh(tmp_path / "cube.obj")
    assert F.shape == (12, 3)


def test_glob_input(tmp_path):
    for i in range(3):
        write_obj(tmp_path / f"m{i}.obj", TET_V, TET_F)
    (tmp_path / "notes.txt").write_text("not a mesh")
    assert len(rigidseg.load_sequence(str(tmp_path / "m*.obj"))) == 3


@pytest.mark.parametrize("bad, message", [
    (lambda p: p / "missing", "no such file or folder"),
    (lambda p: p, "holds no mesh file"),
])
def test_missing_or_empty_folder(tmp_path, bad, message):
    with pytest.raises(InputError, match=message):
        rigidseg.load_sequence(bad(tmp_path))


def test_malformed_file_is_named(tmp_path):
    (tmp_path / "broken.ply").write_text("ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2\n")
    with pytest.raises(InputError, match="broken.ply"):
        rigidseg.read_mesh(tmp_path / "broken.ply")


def test_nan_coordinates_are_named(tmp_path):
    V = TET_V.copy()
    V[2, 1] = np.nan
    with pytest.raises(InputError, match="vertex 2 has a NaN"):
        rigidseg.load_sequence(V[None].repeat(3, 0), faces=TET_F).read(0)


def test_array_validation_names_shapes():
    with pytest.raises(InputError, match=r"shape \(frames, V, 3\), shape is \(4, 3\)"):
        rigidseg.load_sequence(np.zeros((4, 3)), faces=TET_F)
    with pytest.raises(InputError, match="face index out of range"):
        rigidseg.load_sequence(TET_V[None].repeat(2, 0), faces=TET_F + 1).read(0)
