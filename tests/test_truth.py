"""Optimal segmentations (paper Section 6.2.1) of hand-built and shared skinned animations."""

import numpy as np
import pytest

from rigidseg import evaluation as ev
from rigidseg.datasets import skinning as sk
from rigidseg.evaluation import truth as tr
from meshes import grid_strip


def _strip(nx=20, ny=4):
    return grid_strip(nx, ny, height=0.2)


def _bend(angle):
    """Rotation by ``angle`` about the z axis through the joint (0.5, 0, 0)."""
    c, s = np.cos(angle), np.sin(angle)
    t = np.eye(4)
    t[:2, :2] = [[c, -s], [s, c]]
    t[:3, 3] = np.array([0.5, 0, 0]) - t[:3, :3] @ [0.5, 0, 0]
    return t


def _two_bone(frames=12, still_until=6):
    """Bone 0 fixed; bone 1 still for the first frames, then bending."""
    rest, faces = _strip()
    x = rest[:, 0]
    w1 = np.clip((x - 0.4) / 0.2, 0, 1)          # smooth skin between x = 0.4 and 0.6
    weights = np.stack([1 - w1, w1], axis=1)
    angles = [0.0] * still_until + list(np.linspace(0.1, 1.0, frames - still_until))
    transforms = np.stack([np.stack([np.eye(4), _bend(a)]) for a in angles])
    verts = sk.linear_blend_skinning(rest, weights, transforms)
    bones = np.array([[0, 1], [1, 2]])  # joint 0 -> 1 -> 2: bone 1 is deeper
    return rest, faces, weights, transforms, verts, bones


def test_frame_windows():
    w = tr.frame_windows(7)
    assert [list(x) for x in w] == [[0, 1, 2, 3, 4], [1, 2, 3, 4, 5], [2, 3, 4, 5, 6],
                                    [3, 4, 5, 6], [4, 5, 6], [5, 6], [5, 6]]
    assert [list(x) for x in tr.frame_windows(1)] == [[0]]


def test_joint_sets_constant_relative_transform():
    t = np.stack([np.stack([_bend(a), _bend(a) @ _bend(0.3), _bend(-a)]) for a in (0, .2, .5)])
    # bones 0 and 1 differ by a constant transform: one joint set; bone 2 moves apart
    assert tr.joint_sets(t).tolist() == [0, 0, 1]
    # in a window where nothing moves, everything is one set
    still = np.repeat(t[:1], 3, axis=0)
    assert tr.joint_sets(still).tolist() == [0, 0, 0]
    # a change just above the tolerance separates them
    t2 = t.copy()
    t2[2, 1, 0, 3] += 2e-6
    assert tr.joint_sets(t2, [0, 2]).tolist() == [0, 1, 2]


def test_optimal_segmentation_two_bones():
    rest, faces, weights, transforms, verts, bones = _two_bone()
    gt = tr.ground_truth(verts, transforms, faces, weights, bones)
    expected = (rest[:, 0] >= 0.5 - 1e-12).astype(int)
    # largest weight: bone 1 from x >= 0.5 (the tie at 0.5 goes to the first bone)
    vb = tr.vertex_bones(weights)
    np.testing.assert_array_equal(vb, (weights[:, 1] > weights[:, 0]).astype(int))
    assert ev.frame_assignment_error(gt.global_labels, vb) == 0
    assert gt.global_labels.max() == 1
    # windows of still frames (0..5) have one optimal cluster, the others two
    counts = [int(l.max()) + 1 for l in gt.tv_labels]
    assert counts[:2] == [1, 1] and counts[2:] == [2] * (len(counts) - 2)
    # the paper's rule: the deepest influencing bone -> bone 1 wherever it has weight
    deep = tr.vertex_bones(weights, bones, rule="deepest")
    np.testing.assert_array_equal(deep, (weights[:, 1] > 0).astype(int))
    assert expected.sum() > 0


def test_oracle_exact_on_rigid_weights():
    rest, faces, weights, transforms, _, bones = _two_bone()
    rigid = sk.rigid_weights(weights)
    verts = sk.linear_blend_skinning(rest, rigid, transforms)
    gt = tr.ground_truth(verts, transforms, faces, rigid)
    assert ev.frame_assignment_error(gt.oracle_global, gt.global_labels) == 0
    np.testing.assert_allclose(ev.frame_assignment_errors(gt.oracle_tv, gt.tv_labels), 0)


def test_small_pieces_join_the_neighbour_sharing_most_edges():
    rest, faces = _strip(nx=40, ny=5)   # 200 vertices, 1% = 2 vertices
    labels = (rest[:, 0] > 0.5).astype(int)
    island = np.argmin(np.linalg.norm(rest - [0.25, 0.1, 0], axis=1))
    labels[island] = 1                   # a stray vertex of label 1 inside label 0
    raw = tr.clean_labels(labels, faces, min_fraction=0)
    assert raw.max() + 1 == 3            # split into connected pieces: the island is apart
    clean = tr.clean_labels(labels, faces)
    assert clean.max() + 1 == 2
    assert clean[island] == clean[0]     # joined to the surrounding piece


def test_isolated_component_stays():
    rest, faces = _strip(nx=10, ny=3)
    far = np.array([[5.0, 0, 0], [5.1, 0, 0], [5.0, 0.1, 0]])
    v = np.concatenate([rest, far])
    f = np.concatenate([faces, [[30, 31, 32]]])
    labels = tr.clean_labels(np.zeros(33, int), f, min_fraction=0.2)
    assert labels.max() + 1 == 2         # the triangle has no neighbour to join
    assert v.shape[0] == labels.shape[0]


# ----------------------------------------------------------------- shared data
def test_cheburashka_piece_counts(shared_data):
    ch = sk.read_character(shared_data / "skinned" / "cheburashka")
    anim = sk.make_animation(ch, "poses-2")
    vb = tr.vertex_bones(ch.weights)
    js = tr.joint_sets(anim.transforms)
    assert js.max() + 1 == 11
    raw = tr.clean_labels(js[vb], ch.faces, min_fraction=0)
    assert raw.max() + 1 == 42           # small pieces not absorbed (min_fraction=0)
    assert tr.clean_labels(js[vb], ch.faces).max() + 1 == 12


def test_cylinder_oracle_matches_issue(shared_data):
    anim = sk.make_animation(shared_data / "skinned" / "cylinder", "poses-1")
    gt = tr.ground_truth(anim.vertices, anim.transforms, anim.faces, anim.smooth_weights)
    assert ev.frame_assignment_error(gt.oracle_global, gt.global_labels) == 0
    tv = ev.frame_assignment_errors(gt.oracle_tv, gt.tv_labels)
    assert tv.mean() == pytest.approx(0.003, abs=0.0006)   # issue: 0.3%
    assert tv.max() == pytest.approx(0.031, abs=0.0006)    # issue: 3.1%
