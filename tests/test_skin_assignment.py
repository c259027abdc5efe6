"""The skinning assignment of the whole-sequence stage (rigidseg.dynamic.skin_assignment) on a
hand-built two-bone tube: smooth linear-blend skinning, a band of blended vertices
around the joint, and the largest-weight bone known for every vertex."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import rigidseg
from rigidseg import _core
from rigidseg.dynamic.skin_assignment import skinning_labels, skinning_weights
from meshes import assert_connected


def _tube(nx=40, nt=12, radius=0.08):
    x, t = np.meshgrid(np.linspace(0, 1, nx), np.linspace(0, 2 * np.pi, nt, endpoint=False), indexing="ij")
    v = np.stack([x.ravel(), radius * np.cos(t.ravel()), radius * np.sin(t.ravel())], axis=1)
    idx = np.arange(nx * nt).reshape(nx, nt)
    f = []
    for i in range(nx - 1):
        for j in range(nt):
            a, b, c, d = idx[i, j], idx[i + 1, j], idx[i + 1, (j + 1) % nt], idx[i, (j + 1) % nt]
            f += [(a, b, c), (a, c, d)]
    return v, np.array(f, dtype=np.int64)


def _two_bone_tube(frames=12, band=(0.3, 0.7), rigid=False):
    """Bone A still, bone B turning about the joint at x = 0.5 (up to 70 degrees, about an
    axis that changes over time); weights of B ramp smoothly over ``band``."""
    v, f = _tube()
    s = np.clip((v[:, 0] - band[0]) / (band[1] - band[0]), 0, 1)
    w_b = s * s * (3 - 2 * s)
    if rigid:
        w_b = (w_b > 0.5).astype(float)
    joint = np.array([0.5, 0.0, 0.0])
    out = np.empty((frames, len(v), 3))
    for k in range(frames):
        a = k / (frames - 1)
        rot = Rotation.from_rotvec(np.radians(70) * a * np.array([0.2 * np.sin(3 * a), 0.3, 1.0]) /
                                   np.linalg.norm([0.2 * np.sin(3 * a), 0.3, 1.0]))
        moved = rot.apply(v - joint) + joint + np.array([0, 0.02 * a, 0])
        out[k] = (1 - w_b)[:, None] * v + w_b[:, None] * moved
    return out, f, w_b


def _edges(f, n):
    return np.asarray(_core.mesh_edges(f, n))


def _three_clusters(x):
    """A core, the band around the joint, B core: what a rigid segmentation can give."""
    return np.where(x < 0.4, 0, np.where(x < 0.6, 1, 2)).astype(np.int64)


@pytest.mark.parametrize("cut", [0.35, 0.42, 0.6, 0.66])
def test_boundary_moves_to_the_largest_weight(cut):
    """Two clusters cut anywhere in the band (a rigid fit has no reason to cut at the
    weights' crossing): every vertex ends on its largest-weight bone."""
    frames, f, w_b = _two_bone_tube()
    x = frames[0][:, 0]
    start = (x >= cut).astype(np.int64)
    labels = skinning_labels(frames, start, _edges(f, len(x)))
    assert np.unique(labels).size == 2
    agree = np.mean((labels == 1) == (w_b > 0.5))
    assert agree >= 0.97, f"{agree:.3f} of the vertices on their largest-weight bone"
    assert np.mean((start == 1) == (w_b > 0.5)) < 0.95  # the start was wrong
    assert_connected(labels, f)


def test_band_cluster_dissolves_into_the_two_bones():
    """A band with a cluster of its own is a bone of its own (its motion is the blend's).
    With candidates two clusters away the two bones that drive the band blend it, and
    the band's bone is left with nothing: every vertex on its largest-weight bone. With
    adjacent clusters only (rings=1) the two far bones are never candidates together,
    and the band's bone keeps the band's middle (the smooth cheburashka's body band)."""
    frames, f, w_b = _two_bone_tube()
    x = frames[0][:, 0]
    start = _three_clusters(x)
    labels = skinning_labels(frames, start, _edges(f, len(x)))
    assert np.unique(labels).size == 2
    assert np.mean((labels == labels[np.argmax(x)]) == (w_b > 0.5)) >= 0.97
    assert_connected(labels, f)
    near = skinning_labels(frames, start, _edges(f, len(x)), rings=1)
    band = near == 1
    assert band.any() and 0.4 < x[band].min() and x[band].max() < 0.6


def test_weights_are_a_partition_of_unity_close_to_the_truth():
    frames, f, w_b = _two_bone_tube()
    x = frames[0][:, 0]
    weights, rotations, translations = skinning_weights(frames, _three_clusters(x), _edges(f, len(x)))
    assert weights.shape == (len(x), 3) and rotations.shape == (len(frames), 3, 3, 3)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-9)
    assert (weights >= 0).all()
    # far from the joint one bone has all the weight
    assert np.all(weights[x < 0.2, 0] > 0.99) and np.all(weights[x > 0.8, 2] > 0.99)


def test_rigid_parts_keep_their_labels():
    frames, f, w_b = _two_bone_tube(rigid=True)
    x = frames[0][:, 0]
    start = (w_b > 0.5).astype(np.int64)
    labels = skinning_labels(frames, start, _edges(f, len(x)))
    np.testing.assert_array_equal(labels, start)


def test_pipeline_parameter():
    assert rigidseg.Params().sequence_assign == "auto"
    with pytest.raises(rigidseg.InputError, match="sequence_assign"):
        rigidseg.Params().replace(sequence_assign="weights")


def test_pipeline_gives_the_band_to_a_bone_only_with_skinning():
    frames, f, w_b = _two_bone_tube(frames=16)
    runs = {sa: rigidseg.segment(frames, faces=f, mode="global", sequence_assign=sa).labels[0]
            for sa in ("skinning", "rigid")}
    dominant_b = w_b > 0.5
    x = frames[0][:, 0]
    for sa, labels in runs.items():
        assert_connected(labels, f)
    skin = runs["skinning"]
    assert np.unique(skin).size == 2
    assert np.mean((skin == skin[np.argmax(x)]) == dominant_b) >= 0.95
    # the default ("auto") is skinning on a dynamic mesh; the same input twice: identical labels
    again = rigidseg.segment(frames, faces=f, mode="global").labels[0]
    np.testing.assert_array_equal(again, skin)


def test_true_bones_are_a_fixed_point_of_the_bone_step():
    """With the true weights and motions, every bone's fit to what the others leave of
    its vertices is its own motion (what ``_core.blend_bone_moments`` sums)."""
    from rigidseg.dynamic.skin_assignment import _fit_bones

    rng = np.random.default_rng(4)
    n, k, n_frames = 60, 3, 5
    rest = rng.normal(size=(n, 3))
    rot = Rotation.from_rotvec(rng.normal(scale=0.5, size=(n_frames * k, 3))).as_matrix().reshape(n_frames, k, 3, 3)
    tra = rng.normal(size=(n_frames, k, 3))
    w = rng.dirichlet(np.ones(k), size=n)
    w[w < 0.05] = 0
    w /= w.sum(axis=1, keepdims=True)
    frames = np.einsum("nk,fkna->fna", w, np.einsum("fkab,nb->fkna", rot, rest) + tra[:, :, None])
    start_r, start_t = np.broadcast_to(np.eye(3), rot.shape).copy(), np.zeros_like(tra)
    # from the true motions: unchanged; from the identity: a different answer
    r, t = _fit_bones(rest, frames.reshape(-1, 3), w, rot, tra)
    np.testing.assert_allclose(r, rot, atol=1e-9)
    np.testing.assert_allclose(t, tra, atol=1e-9)
    r0, _ = _fit_bones(rest, frames.reshape(-1, 3), w, start_r, start_t)
    assert np.abs(r0 - rot).max() > 1e-3


def test_parts_with_the_same_motion_keep_their_own_clusters():
    """Both ends of a tube stay still while its middle turns: the two ends' bones carry
    the same motion and are two clusters apart, so either could take the other's
    vertices; a vertex its new bone's cluster does not reach keeps its own."""
    v, f = _tube()
    x = v[:, 0]
    start = np.where(x < 1 / 3, 0, np.where(x < 2 / 3, 1, 2)).astype(np.int64)
    frames = np.empty((10,) + v.shape)
    for k in range(10):
        rot = Rotation.from_rotvec([0.0, 0.0, 0.06 * k])
        frames[k] = np.where((start == 1)[:, None], rot.apply(v - [0.5, 0, 0]) + [0.5, 0, 0], v)
    labels = skinning_labels(frames, start, _edges(f, len(x)))
    np.testing.assert_array_equal(labels, start)


def test_a_still_mesh_keeps_its_clusters():
    """Nothing moves: every bone explains every vertex exactly, and ties stay with the
    vertex's own bone."""
    v, f = _tube()
    frames = np.repeat(v[None], 6, axis=0)
    start = _three_clusters(v[:, 0])
    np.testing.assert_array_equal(skinning_labels(frames, start, _edges(f, len(v))), start)
