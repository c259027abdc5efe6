"""Segmentation quality on the shared data, as regression guards.

These run the whole pipeline on real sequences; they use ``shared_data`` (skipped
without ``RIGIDSEG_DATA``). Each asserts a quality target with the default parameters
(the measured values are in ``bench/bench_quality.py``'s table).
"""

import numpy as np
import pytest

import rigidseg
from rigidseg.dynamic import boundary as bd
from rigidseg import evaluation as ev
from rigidseg.datasets import skinning as sk
from rigidseg.evaluation import truth as tr

# Dem Bones rigid (py-dem-bones 0.13.1, max_influences=1, iterations=30) on horse-gallop,
# measured with rigidseg.evaluation.rigid_reconstruction_error.
DEM_BONES_ERMS = {10: 6.29, 20: 3.30}


def _horse(shared_data):
    seq = rigidseg.load_sequence(str(shared_data / "horse-gallop"))
    frames = [seq.read(i) for i in range(len(seq))]
    return np.stack([v for v, _ in frames]), frames[0][1]


@pytest.mark.parametrize("k", [10, 20])
def test_horse_refined_erms_beats_dem_bones(shared_data, k):
    v, f = _horse(shared_data)
    # the rigid assignment: ERMS measures rigid reconstruction, which the default skinning
    # assignment trades for the largest-weight parts
    seg = rigidseg.segment(v, faces=f, mode="global", num_clusters=k, sequence_assign="rigid")
    labels = seg.labels[0].astype(np.int64)
    refined = bd.refine_labels(v, f, labels, method="graphcut", swaps=10)
    assert np.unique(refined).size == k
    erms_plain = ev.rigid_reconstruction_error(v, labels)
    erms = ev.rigid_reconstruction_error(v, refined)
    assert erms <= erms_plain
    # at most 0.85x Dem Bones rigid at the same K
    assert erms <= 0.85 * DEM_BONES_ERMS[k], f"ERMS {erms:.2f} at K={k}"


def _skinned(shared_data, name, poses, rigid):
    anim = sk.make_animation(shared_data / "skinned" / name, poses, rigid=rigid)
    gt = tr.ground_truth(anim.vertices, anim.transforms, anim.faces, anim.smooth_weights)
    return anim, gt


def test_cylinder_rigid_global_recovered(shared_data):
    anim, gt = _skinned(shared_data, "cylinder", "poses-1", rigid=True)
    seg = rigidseg.segment(anim.vertices, faces=anim.faces, mode="global")
    fae = ev.frame_assignment_error(seg.labels[0].astype(np.int64), gt.global_labels)
    assert fae <= 0.02                     # rigid weights: global FAE <= 2%


def test_cylinder_smooth_global_near_oracle(shared_data):
    anim, gt = _skinned(shared_data, "cylinder", "poses-1", rigid=False)
    seg = rigidseg.segment(anim.vertices, faces=anim.faces, mode="global")
    fae = ev.frame_assignment_error(seg.labels[0].astype(np.int64), gt.global_labels)
    oracle = ev.frame_assignment_error(gt.oracle_global, gt.global_labels)
    assert fae <= oracle + 0.05


def test_wolf_smooth_global_near_oracle(shared_data):
    # global FAE <= oracle + 5 points, and the skinning assignment is what reaches it
    anim, gt = _skinned(shared_data, "wolf", "poses-1", rigid=False)
    fae = {}
    for assign in ("skinning", "rigid"):
        seg = rigidseg.segment(anim.vertices, faces=anim.faces, mode="global", sequence_assign=assign)
        fae[assign] = ev.frame_assignment_error(seg.labels[0].astype(np.int64), gt.global_labels)
    oracle = ev.frame_assignment_error(gt.oracle_global, gt.global_labels)
    assert fae["skinning"] <= oracle + 0.05
    assert fae["skinning"] < fae["rigid"] - 0.02


def test_cheburashka_smooth_global_near_oracle(shared_data):
    # global FAE <= oracle + 5 points, one point of slack for the guard
    anim, gt = _skinned(shared_data, "cheburashka", "poses-2", rigid=False)
    seg = rigidseg.segment(anim.vertices, faces=anim.faces, mode="global")
    fae = ev.frame_assignment_error(seg.labels[0].astype(np.int64), gt.global_labels)
    assert fae <= ev.frame_assignment_error(gt.oracle_global, gt.global_labels) + 0.06


def test_cylinder_rigid_time_varying_recovered(shared_data):
    anim, gt = _skinned(shared_data, "cylinder", "poses-1", rigid=True)
    seg = rigidseg.segment(anim.vertices, faces=anim.faces, mode="time-varying")
    fae = ev.frame_assignment_errors(np.stack(seg.labels).astype(np.int64), gt.tv_labels)
    assert fae.mean() <= 0.02


@pytest.mark.parametrize("name, poses", [
    ("wolf", "poses-1"),
    pytest.param("cheburashka", "poses-2", marks=pytest.mark.xfail(
        strict=True, reason="2.1% with the area-weighted core: the 0.98%-area part joins the body "
                            "and the arm splits instead (K right, FAE 0.1 points over)"))])
def test_rigid_characters_global_recovered(shared_data, name, poses):
    # rigid weights: global FAE <= 2%
    anim, gt = _skinned(shared_data, name, poses, rigid=True)
    seg = rigidseg.segment(anim.vertices, faces=anim.faces, mode="global")
    labels = seg.labels[0].astype(np.int64)
    assert ev.frame_assignment_error(labels, gt.global_labels) <= 0.02
    # the cluster count within 20% of the optimal one
    k, k_opt = np.unique(labels).size, np.unique(gt.global_labels).size
    assert abs(k - k_opt) <= max(1, 0.2 * k_opt)


@pytest.mark.parametrize("name, poses", [
    ("cylinder", "poses-1"),
    pytest.param("wolf", "poses-1", marks=pytest.mark.xfail(
        strict=True, reason="worst frame 37.7% (frame 27, where the body halves start moving apart, "
                            "is split one frame late); the mean, 6.7%, meets its target"))])
def test_smooth_time_varying_near_oracle(shared_data, name, poses):
    # mean FAE <= oracle mean + 5 points, worst frame <= oracle worst + 10
    anim, gt = _skinned(shared_data, name, poses, rigid=False)
    seg = rigidseg.segment(anim.vertices, faces=anim.faces, mode="time-varying")
    fae = ev.frame_assignment_errors(np.stack(seg.labels).astype(np.int64), gt.tv_labels)
    oracle = ev.frame_assignment_errors(gt.oracle_tv, gt.tv_labels)
    assert fae.mean() <= oracle.mean() + 0.05
    assert fae.max() <= oracle.max() + 0.10


def test_cheburashka_smooth_time_varying_near_oracle(shared_data):
    # the same target on the softest character, which needs merge_static's soft test and gate
    anim, gt = _skinned(shared_data, "cheburashka", "poses-2", rigid=False)
    seg = rigidseg.segment(anim.vertices, faces=anim.faces, mode="time-varying")
    fae = ev.frame_assignment_errors(np.stack(seg.labels).astype(np.int64), gt.tv_labels)
    oracle = ev.frame_assignment_errors(gt.oracle_tv, gt.tv_labels)
    assert fae.mean() <= oracle.mean() + 0.05
    assert fae.max() <= oracle.max() + 0.10


@pytest.mark.parametrize("name, poses", [("wolf", "poses-1"), ("cheburashka", "poses-2")])
def test_rigid_characters_time_varying_mean_within_2_percent(shared_data, name, poses):
    # rigid weights: time-varying mean FAE <= 2%
    anim, gt = _skinned(shared_data, name, poses, rigid=True)
    seg = rigidseg.segment(anim.vertices, faces=anim.faces, mode="time-varying")
    fae = ev.frame_assignment_errors(np.stack(seg.labels).astype(np.int64), gt.tv_labels)
    assert fae.mean() <= 0.02


def test_one_cluster_left_is_retried_when_the_mesh_is_not_rigid(shared_data):
    # The cheburashka's poses-3 with rigid weights: no window's eigengap score reaches the
    # default threshold, and the whole-sequence split cannot start from one cluster (its
    # first cut of the whole mesh divides the rigid cost by 1.2); the retry at
    # retry_eigengap_threshold recovers most parts.
    anim, gt = _skinned(shared_data, "cheburashka", "poses-3", rigid=True)
    seg = rigidseg.segment(anim.vertices, faces=anim.faces, mode="global")
    assert seg.events and seg.events[0]["type"] == "retry"
    fae = ev.frame_assignment_error(seg.labels[0].astype(np.int64), gt.global_labels)
    off = rigidseg.segment(anim.vertices, faces=anim.faces, mode="global", retry_eigengap_threshold=0)
    assert off.num_clusters[0] == 1
    assert fae < 0.25 * ev.frame_assignment_error(off.labels[0].astype(np.int64), gt.global_labels)


def test_retried_cheburashka_meets_the_rigid_target(shared_data):
    # 6.2% (9 clusters for 12 parts) while the whole-sequence split-merge moves could
    # trade a small part for a sliver that absorption removes
    anim, gt = _skinned(shared_data, "cheburashka", "poses-3", rigid=True)
    seg = rigidseg.segment(anim.vertices, faces=anim.faces, mode="global")
    assert ev.frame_assignment_error(seg.labels[0].astype(np.int64), gt.global_labels) <= 0.02


def test_retry_when_nothing_was_split_besides_a_separate_piece(shared_data):
    # The same cheburashka with a copy of one part as a separate piece of mesh (as
    # re-triangulations and captures make): two clusters without any split, still a
    # case for the retry.
    anim, gt = _skinned(shared_data, "cheburashka", "poses-3", rigid=True)
    part = gt.global_labels == 1
    copied = np.flatnonzero(part)
    index = np.full(part.size, -1)
    index[copied] = anim.vertices.shape[1] + np.arange(copied.size)
    faces = anim.faces[part[anim.faces].all(axis=1)]
    vertices = np.concatenate([anim.vertices, anim.vertices[:, copied]], axis=1)
    seg = rigidseg.segment(vertices, faces=np.concatenate([anim.faces, index[faces]]), mode="global")
    assert seg.events and seg.events[0]["type"] == "retry"
    labels = seg.labels[0].astype(np.int64)[: part.size]
    off = rigidseg.segment(anim.vertices, faces=anim.faces, mode="global", retry_eigengap_threshold=0)
    assert ev.frame_assignment_error(labels, gt.global_labels) < \
        0.25 * ev.frame_assignment_error(off.labels[0].astype(np.int64), gt.global_labels)
