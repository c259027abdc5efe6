"""libigl readers, SE(3) interpolation and linear blend skinning."""

import os
import subprocess
import sys

import numpy as np
import pytest

from rigidseg.datasets import se3
from rigidseg.datasets import skinning as sk
from rigidseg.errors import InputError


def _random_rigid(rng, angle):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    t = np.eye(4)
    k = se3.skew(axis)
    t[:3, :3] = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k
    t[:3, 3] = rng.normal(size=3)
    return t


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-5, 0.3, 1.5, 2.5, 3.0, np.pi - 1e-4,
                                   np.pi - 1e-8])
def test_se3_log_exp_roundtrip(angle):
    rng = np.random.default_rng(int(angle * 1000))
    t = _random_rigid(rng, angle)
    xi = sk.se3_log(t)
    assert np.linalg.norm(xi[:3]) == pytest.approx(angle, abs=1e-7)
    np.testing.assert_allclose(sk.se3_exp(xi), t, atol=1e-9)


def test_se3_matches_scipy_matrix_functions():
    scipy_linalg = pytest.importorskip("scipy.linalg")
    rng = np.random.default_rng(2)
    for angle in (0.4, 2.0, 2.9):
        t = _random_rigid(rng, angle)
        xi = sk.se3_log(t)
        x = np.zeros((4, 4))
        x[:3, :3] = se3.skew(xi[:3])
        x[:3, 3] = xi[3:]
        np.testing.assert_allclose(np.real(scipy_linalg.logm(t)), x, atol=1e-8)
        np.testing.assert_allclose(sk.se3_exp(0.3 * xi), scipy_linalg.expm(0.3 * x), atol=1e-10)


def test_interpolate_keys_frames_and_endpoints():
    rng = np.random.default_rng(0)
    keys = np.stack([np.stack([np.eye(4)] * 2)] +
                    [np.stack([_random_rigid(rng, 1.0), _random_rigid(rng, 2.0)]) for _ in range(3)])
    out = sk.interpolate_keys(keys, 10)
    assert out.shape == (31, 2, 4, 4)                     # 10 n + 1 frames for n = 3 poses
    for i in range(4):
        np.testing.assert_allclose(out[10 * i], keys[i], atol=1e-12)
    # screw motion: frame 5 composed with itself reaches the next key
    half = np.linalg.inv(keys[1]) @ out[15]
    np.testing.assert_allclose(keys[1] @ half @ half, keys[2], atol=1e-9)


def test_lbs_and_rigid_weights():
    rest = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    w = np.array([[1.0, 0], [0.5, 0.5], [0.2, 0.8]])
    t = np.stack([np.eye(4), np.eye(4)])
    t[1, :3, 3] = [0, 1, 0]
    out = sk.linear_blend_skinning(rest, w, t)
    np.testing.assert_allclose(out[:, 1], [0, 0.5, 0.8])
    np.testing.assert_array_equal(sk.rigid_weights(w), [[1, 0], [1, 0], [0, 1]])
    assert sk.linear_blend_skinning(rest, w, t[None]).shape == (1, 3, 3)


def test_readers_on_small_files(tmp_path):
    (tmp_path / "s.tgf").write_text("1 0 0 0\n2 1 0 0\n3 2 0 0\n#\n1 2\n2 3\n#\n")
    j, b = sk.read_tgf(tmp_path / "s.tgf")
    assert j.shape == (3, 3) and b.tolist() == [[0, 1], [1, 2]]
    assert sk.bone_parents(b).tolist() == [-1, 0] and sk.bone_depths(b).tolist() == [0, 1]
    (tmp_path / "w.dmat").write_text("2 3\n1 0.5 0\n0 0.5 1\n")
    np.testing.assert_allclose(sk.read_dmat(tmp_path / "w.dmat"), [[1, 0], [0.5, 0.5], [0, 1]])
    (tmp_path / "bad.dmat").write_text("2 3\n1 2 3\n")
    with pytest.raises(InputError, match="bad.dmat.*6 values"):
        sk.read_dmat(tmp_path / "bad.dmat")
    (tmp_path / "p.Tmat").write_text("0 1 0\n-1 0 0\n0 0 1\n5 6 7\n")
    t = sk.read_tmat(tmp_path / "p.Tmat")
    np.testing.assert_allclose(t[0, :3, :3] @ [1, 0, 0], [0, 1, 0])  # rows are R^T
    np.testing.assert_allclose(t[0, :3, 3], [5, 6, 7])
    with pytest.raises(InputError, match="skeleton has 2"):
        sk.read_tmat(tmp_path / "p.Tmat", n_bones=2)
    (tmp_path / "q.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1/1 2/2 3/3 4/4\n")
    v, f = sk.read_obj(tmp_path / "q.obj")
    assert v.shape == (4, 3) and f.tolist() == [[0, 1, 2], [0, 2, 3]]
    with pytest.raises(InputError, match="nope.obj"):
        sk.read_obj(tmp_path / "nope.obj")
    with pytest.raises(InputError, match="pose folder not found"):
        sk.pose_files(tmp_path / "poses-9")


def test_pose_files_natural_order(tmp_path):
    for i in (1, 2, 10, 11):
        (tmp_path / f"w-{i}.Tmat").write_text("")
    assert [p.name for p in sk.pose_files(tmp_path)] == ["w-1.Tmat", "w-2.Tmat",
                                                       "w-10.Tmat", "w-11.Tmat"]


# ----------------------------------------------------------------- shared data
@pytest.mark.parametrize("name", ["cylinder", "cheburashka", "wolf"])
def test_lbs_reproduces_posed_obj(shared_data, name):
    ch = sk.read_character(shared_data / "skinned" / name)
    assert ch.weights.shape == (ch.rest.shape[0], ch.bones.shape[0])
    np.testing.assert_allclose(ch.weights.sum(axis=1), 1, atol=1e-9)
    for folder in sorted((shared_data / "skinned" / name).glob("poses-*")):
        for tmat in sk.pose_files(folder):
            posed, faces = sk.read_obj(tmat.with_suffix(".obj"))
            np.testing.assert_array_equal(faces, ch.faces)
            t = sk.read_tmat(tmat, ch.bones.shape[0])
            err = np.abs(sk.linear_blend_skinning(ch.rest, ch.weights, t) - posed).max()
            assert err <= 2e-4, f"{tmat}: LBS off by {err}"


def test_make_animation_shared(shared_data):
    anim = sk.make_animation(shared_data / "skinned" / "cylinder", "poses-1")
    assert anim.vertices.shape == (41, 420, 3)
    np.testing.assert_allclose(anim.vertices[0], anim.rest, atol=1e-12)
    posed, _ = sk.read_obj(shared_data / "skinned" / "cylinder" / "poses-1" / "cylinder-4.obj")
    assert np.abs(anim.vertices[-1] - posed).max() <= 2e-4
    rigid = sk.make_animation(shared_data / "skinned" / "cylinder", "poses-1", rigid=True)
    assert set(np.unique(rigid.weights)) == {0.0, 1.0}


_SKIN_SCRIPT = """
import sys, numpy as np
from rigidseg.datasets import skinning as sk
for n in (5075, 6669, 7061):  # sizes at which OpenBLAS's threaded dgemm rounds differently
    rng = np.random.default_rng(n)
    w = rng.random((n, 23))
    w /= w.sum(1, keepdims=True)
    t = np.tile(np.eye(4), (23, 1, 1))
    t[:, :3, :] += 0.3 * rng.standard_normal((23, 3, 4))
    sys.stdout.write(sk.linear_blend_skinning(rng.standard_normal((n, 3)), w, t).tobytes().hex())
"""


def test_lbs_is_the_same_for_any_thread_count():
    # threaded BLAS sums round differently with the thread count; a generated animation
    # (and every bench number on it) must not depend on the machine's cores
    out = []
    for threads in ("1", "2"):
        env = {**os.environ, "OMP_NUM_THREADS": threads, "OPENBLAS_NUM_THREADS": threads}
        out.append(subprocess.run([sys.executable, "-c", _SKIN_SCRIPT], env=env, check=True,
                                  capture_output=True, text=True).stdout)
    assert len(out[0]) == 2 * 8 * 3 * (5075 + 6669 + 7061)
    assert out[0] == out[1]
