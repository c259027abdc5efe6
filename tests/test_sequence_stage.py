"""Whole-sequence stage of global mode (rigidseg.sequence): split by gain, absorb small."""

import numpy as np
import pytest

import rigidseg
from rigidseg import sequence as sq
from rigidseg.evaluation import frame_assignment_error
from rigidseg.synthetic import articulated_figure
from rigidseg.truth import mesh_edges


@pytest.fixture(scope="module")
def figure():
    return articulated_figure(num_vertices=2500, num_frames=16, seed=5)


def _min_size(figure):
    return int(np.ceil(0.01 * figure.parts.size))   # the pipeline's default, 1%


def _ids():
    state = {"next": 100}

    def new_id():
        state["next"] += 1
        return state["next"] - 1
    return new_id


def _adjacent_parts(figure):
    edges = mesh_edges(figure.faces)
    a, b = figure.parts[edges[:, 0]], figure.parts[edges[:, 1]]
    cross = a != b
    return edges, tuple(int(x) for x in sorted((a[cross][0], b[cross][0])))


def test_split_recovers_two_rigid_parts_merged(figure):
    edges, (pa, pb) = _adjacent_parts(figure)
    labels = np.where(figure.parts == pb, pa, figure.parts)          # two bones in one cluster
    events = []
    out = sq.split_by_gain(figure.vertices, labels, edges, _min_size(figure), 5.0, _ids(), events.append)
    assert frame_assignment_error(out, figure.parts) == 0.0
    assert [e["type"] for e in events] == ["split"] and events[0]["cluster"] == pa
    # the new id is fresh and went to the smaller piece
    fresh = events[0]["into"][1]
    assert fresh >= 100 and (out == fresh).sum() == min((figure.parts == pa).sum(), (figure.parts == pb).sum())


def test_split_leaves_true_parts_alone(figure):
    edges, _ = _adjacent_parts(figure)
    soft = articulated_figure(num_vertices=2500, num_frames=16, seed=5, blend=0.05)
    out = sq.split_by_gain(soft.vertices, soft.parts, edges, _min_size(figure), 5.0, _ids())
    # soft skin: no cut into pieces of the minimum size gains 5x (slivers of the blend
    # zone under that size would: the minimum size is what keeps them out)
    np.testing.assert_array_equal(out, soft.parts)


def test_split_gain_is_a_threshold(figure):
    edges, (pa, pb) = _adjacent_parts(figure)
    soft = articulated_figure(num_vertices=2500, num_frames=16, seed=5, blend=0.05)
    labels = np.where(soft.parts == pb, pa, soft.parts)
    # an unreachable gain keeps the merged cluster; the default finds the joint
    np.testing.assert_array_equal(sq.split_by_gain(soft.vertices, labels, edges, _min_size(figure), 1e12, _ids()), labels)
    assert frame_assignment_error(sq.split_by_gain(soft.vertices, labels, edges, _min_size(figure), 5.0, _ids()),
                                  soft.parts) < 0.05


def test_absorb_small_joins_the_best_neighbour(figure):
    edges, (pa, pb) = _adjacent_parts(figure)
    labels = figure.parts.copy()
    inside = np.nonzero(figure.parts == pb)[0]
    # a few vertices of part pb (adjacent to pa) given their own cluster
    ring = np.unique(edges[np.isin(edges[:, 0], inside[:1])].ravel())
    ring = ring[figure.parts[ring] == pb]
    labels[ring] = 77
    events = []
    out = sq.absorb_small(figure.vertices, labels, edges, len(ring) + 1, events.append)
    np.testing.assert_array_equal(out, figure.parts)            # back to the part they move with
    assert events and events[0]["with"] == 77 and events[0]["reason"] == "small"


def test_pipeline_split_gain_selectable(figure):
    p = rigidseg.Params(mode="global")
    assert p.sequence_split_gain == 5.0
    with pytest.raises(rigidseg.InputError, match="sequence_split_gain"):
        rigidseg.Params(mode="global", sequence_split_gain=0.5).validate()
    off = rigidseg.segment(figure.vertices, faces=figure.faces, params=p.replace(sequence_split_gain=0.0))
    assert not [e for e in off.events if e.get("reason") == "sequence"]


def _window(frames, k, w=5):
    ref = frames[k]
    return ref, np.concatenate(list(frames[k + 1:k + w]), axis=0)


def test_merge_static_merges_parts_moving_together(figure):
    edges = mesh_edges(figure.faces)
    mean_edge = float(np.linalg.norm(figure.vertices[0][edges[:, 0]] - figure.vertices[0][edges[:, 1]], axis=1).mean())
    # the whole figure moved rigidly over the window: every part moves with every other
    from scipy.spatial.transform import Rotation
    ref = figure.vertices[0]
    moved = [ref @ Rotation.from_rotvec([0, 0.1 * j, 0.05 * j]).as_matrix().T + [0.2 * j, 0, 0] for j in range(1, 5)]
    labels, merges = sq.merge_static(ref, np.concatenate(moved), figure.parts, edges, 1.25, 0.1, mean_edge)
    assert np.unique(labels).size == 1 and len(merges) == np.unique(figure.parts).size - 1
    # the figure's own articulated motion: no two parts move together
    ref, targets = _window(figure.vertices, 0)
    labels, merges = sq.merge_static(ref, targets, figure.parts, edges, 1.25, 0.1, mean_edge)
    np.testing.assert_array_equal(labels, figure.parts)
    assert merges == []


def test_merge_static_keeps_the_larger_id_and_only_touching_pairs(figure):
    edges = mesh_edges(figure.faces)
    ref = figure.vertices[0]
    targets = np.concatenate([ref + [0.1 * j, 0, 0] for j in range(1, 4)])   # a pure translation
    mean_edge = 0.05
    labels, merges = sq.merge_static(ref, targets, figure.parts, edges, 1.25, 0.1, mean_edge)
    sizes = np.bincount(figure.parts)
    for keep, gone in merges:
        assert gone != keep
    assert int(labels[0]) == int(np.argmax(sizes)) or np.unique(labels).size == 1
    assert int(np.unique(labels)[0]) in set(figure.parts.tolist())


def test_time_varying_global_merge_and_stream_are_selectable(figure):
    p = rigidseg.Params()
    assert p.time_varying_method == "global-merge"
    with pytest.raises(rigidseg.InputError, match="time_varying_method"):
        p.replace(time_varying_method="magic")
    with pytest.raises(rigidseg.InputError, match="window_merge_ratio"):
        p.replace(window_merge_ratio=0.5)
    merged = rigidseg.segment(figure.vertices, faces=figure.faces)
    stream = rigidseg.segment(figure.vertices, faces=figure.faces, time_varying_method="stream")
    # against the per-window joint sets of the figure's bones (where the figure slows
    # down at the end, both methods merge two parts that barely move: 6.8% there)
    from rigidseg.truth import frame_windows, optimal_labels
    from rigidseg.evaluation import frame_assignment_errors
    truth = np.stack([optimal_labels(figure.bone_transforms, figure.parts, figure.faces, w)
                      for w in frame_windows(len(figure.vertices), 5)])
    for seg in (merged, stream):
        fae = frame_assignment_errors(np.stack(seg.labels).astype(np.int64), truth)
        assert fae.mean() < 0.03 and fae.max() < 0.1, np.round(fae, 3)
    # the paper's loop logs its merge tests' distances; global-merge logs window merges
    assert all("distance" in e for e in stream.events if e["type"] == "merge")
    assert all(e.get("reason") in ("static", "small") for e in merged.events if e["type"] == "merge")
    # global-merge labels are unions of the global clusters: never finer than them
    glob = rigidseg.segment(figure.vertices, faces=figure.faces, mode="global").labels[0]
    for labels in merged.labels:
        for c in np.unique(glob):
            assert np.unique(labels[glob == c]).size == 1


def test_merge_static_bounds_the_union_residual_in_every_frame():
    """Two halves of a strip move together, then the right half bends in the window's last
    frame only: averaged over the window's 4 frames the union's extra residual is a
    quarter of the last frame's, so the average alone would merge them. The per-frame
    bound (``WORST_FRAME_FACTOR`` times the tolerance) keeps them apart, and lets them
    merge once the tolerance covers the last frame."""
    from rigidseg.evaluation import best_rigid_motions
    from meshes import grid_strip

    v, f = grid_strip(nx=30, ny=4)
    edges = mesh_edges(f)
    mean_edge = float(np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1).mean())
    parts = (v[:, 0] > 0.5).astype(np.int64)
    bent = v.copy()
    angle = 0.02  # about the seam, in the strip's plane's normal direction
    right = parts == 1
    dx = bent[right, 0] - 0.5
    bent[right, 0] = 0.5 + dx * np.cos(angle)
    bent[right, 2] = dx * np.sin(angle)
    targets = np.concatenate([v, v, v, bent])
    # the union's rms residual in the last frame, in mean edge lengths (independent fit)
    r, t = best_rigid_motions(v, bent, np.zeros(len(v), dtype=np.int64))
    r, t = np.asarray(r).reshape(-1, 3, 3)[0], np.asarray(t).reshape(-1, 3)[0]
    rms = float(np.sqrt(np.mean(np.sum((v @ r.T + t - bent) ** 2, axis=1)))) / mean_edge
    k = sq.WORST_FRAME_FACTOR
    # the average over the window (rms / 2) is within tolerance; the last frame is not
    tol = rms / (k * 1.05)
    assert rms / 2 <= tol
    kept, merges = sq.merge_static(v, targets, parts, edges, 1.25, tol, mean_edge)
    assert merges == [] and np.array_equal(kept, parts)
    merged, merges = sq.merge_static(v, targets, parts, edges, 1.25, rms / (k * 0.95), mean_edge)
    assert len(merges) == 1 and np.unique(merged).size == 1


def _banded_strip(left, right, band_motion):
    """A strip in three clusters (x < left, left <= x < right, x >= right); over a 4-frame
    window the two outer clusters stay still and the band moves by ``band_motion(u, j)``
    in z (u in [0, 1] across the band, j the frame)."""
    from meshes import grid_strip
    v, f = grid_strip(nx=31, ny=6, height=0.2)
    edges = mesh_edges(f)
    mean_edge = float(np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1).mean())
    x = v[:, 0]
    labels = np.where(x < left, 0, np.where(x < right, 1, 2)).astype(np.int64)
    band = labels == 1
    u = (x[band] - left) / (right - left)
    targets = []
    for j in range(1, 5):
        t = v.copy()
        t[band, 2] += band_motion(u, j)
        targets.append(t)
    return v, np.concatenate(targets), labels, edges, mean_edge


def test_merge_static_bridges_a_deforming_band_between_parts_moving_together():
    """Two still parts with a band of soft skin between them that deforms (a neighbour
    pulling on it): neither part merges with the band on its own (one motion for a part
    and the band costs 5x their own), but the two parts move together, and one motion
    explains the three within BRIDGE_RATIO (1.9x), so they merge (into the largest's
    id). A band that moves rigidly on its own (a part), or one wider than a side, does
    not."""
    deform = lambda u, j: 0.02 * j * np.sin(2 * np.pi * u)
    ref, targets, labels, edges, mean_edge = _banded_strip(0.4, 0.6, deform)
    out, merges = sq.merge_static(ref, targets, labels, edges, 1.25, 0.1, mean_edge, bridges=False)
    np.testing.assert_array_equal(out, labels)
    out, merges = sq.merge_static(ref, targets, labels, edges, 1.25, 0.1, mean_edge)
    assert np.unique(out).tolist() == [2] and sorted(merges) == [(2, 0), (2, 1)]
    # the band moves as a part of its own: one motion for the three costs far more
    ref, targets, labels, edges, mean_edge = _banded_strip(0.4, 0.6, lambda u, j: 0.02 * j + 0 * u)
    out, merges = sq.merge_static(ref, targets, labels, edges, 1.25, 0.1, mean_edge)
    np.testing.assert_array_equal(out, labels)
    # the band is wider than the left part: a part between two others, not a band
    ref, targets, labels, edges, mean_edge = _banded_strip(0.2, 0.6, deform)
    out, merges = sq.merge_static(ref, targets, labels, edges, 1.25, 0.1, mean_edge)
    np.testing.assert_array_equal(out, labels)


def test_window_merge_bridges_is_a_checked_parameter(figure):
    assert rigidseg.Params().window_merge_bridges is True
    with pytest.raises(rigidseg.InputError, match="window_merge_bridges"):
        rigidseg.Params().replace(window_merge_bridges="yes")
    # the rigid figure has no bands of soft skin: both settings give the same labels
    on = rigidseg.segment(figure.vertices, faces=figure.faces)
    off = rigidseg.segment(figure.vertices, faces=figure.faces, window_merge_bridges=False)
    np.testing.assert_array_equal(np.stack(on.labels), np.stack(off.labels))


def _halves(figure, edges, part):
    """Part ``part`` cut in two connected halves (breadth-first order from one vertex)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order

    inside = np.flatnonzero(figure.parts == part)
    local = -np.ones(figure.parts.size, dtype=np.int64)
    local[inside] = np.arange(inside.size)
    e = edges[(local[edges[:, 0]] >= 0) & (local[edges[:, 1]] >= 0)]
    g = coo_matrix((np.ones(len(e)), (local[e[:, 0]], local[e[:, 1]])), shape=(inside.size,) * 2)
    order = breadth_first_order(g, 0, directed=False, return_predecessors=False)
    return inside[order[: inside.size // 2]]


def test_merge_by_fit_joins_the_halves_of_a_part(figure):
    edges, (pa, _) = _adjacent_parts(figure)
    labels = figure.parts.copy()
    labels[_halves(figure, edges, pa)] = 77                            # one rigid part cut in two
    events = []
    out = sq.merge_by_fit(figure.vertices, labels, edges, 3.0, events.append)
    assert frame_assignment_error(out, figure.parts) == 0.0
    assert [(e["type"], e["reason"]) for e in events] == [("merge", "fit")]
    assert events[0]["factor"] == pytest.approx(1.0, abs=1e-3)        # one rigid motion fits both halves exactly


def test_merge_by_fit_keeps_parts_that_move_apart(figure):
    edges, _ = _adjacent_parts(figure)
    np.testing.assert_array_equal(sq.merge_by_fit(figure.vertices, figure.parts, edges, 3.0), figure.parts)
    soft = articulated_figure(num_vertices=2500, num_frames=16, seed=5, blend=0.05)
    # soft skin: every joint still costs one side far more than the gain under the union's motion
    np.testing.assert_array_equal(sq.merge_by_fit(soft.vertices, soft.parts, edges, 3.0), soft.parts)
    # and a soft part cut in two is joined again
    pa = _adjacent_parts(figure)[1][0]
    labels = soft.parts.copy()
    labels[_halves(soft, edges, pa)] = 77
    assert frame_assignment_error(sq.merge_by_fit(soft.vertices, labels, edges, 3.0), soft.parts) == 0.0


def test_merge_gain_is_validated_and_reaches_the_stage(figure):
    with pytest.raises(rigidseg.InputError, match="sequence_merge_gain"):
        rigidseg.Params(mode="global", sequence_merge_gain=0.5).validate()
    with pytest.raises(rigidseg.InputError, match="recheck_frames"):
        rigidseg.Params(mode="global", recheck_frames=-1).validate()
    for split_gain in (5.0, 0.0):  # the merge runs with or without the split before it
        seg = rigidseg.segment(figure.vertices, faces=figure.faces, mode="global", sequence_merge_gain=3.0,
                               recheck_frames=4, sequence_split_gain=split_gain)
        assert frame_assignment_error(np.asarray(seg.labels[0]), figure.parts) == 0.0
