"""Time-varying mode's per-window merge (rigidseg.dynamic.window_merge.merge_static)."""

import numpy as np
import pytest

import rigidseg
from rigidseg.dynamic import window_merge as wm
from rigidseg.canonical import vertex_masses
from rigidseg.dynamic.boundary import mesh_edges
from rigidseg.datasets.synthetic import articulated_figure


@pytest.fixture(scope="module")
def figure():
    return articulated_figure(num_vertices=2500, num_frames=16, seed=5)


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
    labels, merges = wm.merge_static(ref, np.concatenate(moved), figure.parts, edges, 1.25, 0.1, mean_edge)
    assert np.unique(labels).size == 1 and len(merges) == np.unique(figure.parts).size - 1
    # the figure's own articulated motion: no two parts move together
    ref, targets = _window(figure.vertices, 0)
    labels, merges = wm.merge_static(ref, targets, figure.parts, edges, 1.25, 0.1, mean_edge)
    np.testing.assert_array_equal(labels, figure.parts)
    assert merges == []


def test_merge_static_keeps_the_larger_id_and_only_touching_pairs(figure):
    edges = mesh_edges(figure.faces)
    ref = figure.vertices[0]
    targets = np.concatenate([ref + [0.1 * j, 0, 0] for j in range(1, 4)])   # a pure translation
    mean_edge = 0.05
    labels, merges = wm.merge_static(ref, targets, figure.parts, edges, 1.25, 0.1, mean_edge)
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
    from rigidseg.evaluation.truth import frame_windows, optimal_labels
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
    from rigidseg.dynamic.motions import best_rigid_motions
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
    k = wm.WORST_FRAME_FACTOR
    # the average over the window (rms / 2) is within tolerance; the last frame is not
    tol = rms / (k * 1.05)
    assert rms / 2 <= tol
    kept, merges = wm.merge_static(v, targets, parts, edges, 1.25, tol, mean_edge)
    assert merges == [] and np.array_equal(kept, parts)
    merged, merges = wm.merge_static(v, targets, parts, edges, 1.25, rms / (k * 0.95), mean_edge)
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
    out, merges = wm.merge_static(ref, targets, labels, edges, 1.25, 0.1, mean_edge, bridges=False)
    np.testing.assert_array_equal(out, labels)
    out, merges = wm.merge_static(ref, targets, labels, edges, 1.25, 0.1, mean_edge)
    assert np.unique(out).tolist() == [2] and sorted(merges) == [(2, 0), (2, 1)]
    # the band moves as a part of its own: one motion for the three costs far more
    ref, targets, labels, edges, mean_edge = _banded_strip(0.4, 0.6, lambda u, j: 0.02 * j + 0 * u)
    out, merges = wm.merge_static(ref, targets, labels, edges, 1.25, 0.1, mean_edge)
    np.testing.assert_array_equal(out, labels)
    # the band is wider than the left part: a part between two others, not a band
    ref, targets, labels, edges, mean_edge = _banded_strip(0.2, 0.6, deform)
    out, merges = wm.merge_static(ref, targets, labels, edges, 1.25, 0.1, mean_edge)
    np.testing.assert_array_equal(out, labels)


def test_window_merge_bridges_is_a_checked_parameter(figure):
    assert rigidseg.Params().window_merge_bridges is True
    with pytest.raises(rigidseg.InputError, match="window_merge_bridges"):
        rigidseg.Params().replace(window_merge_bridges="yes")
    # the rigid figure has no bands of soft skin: both settings give the same labels
    on = rigidseg.segment(figure.vertices, faces=figure.faces)
    off = rigidseg.segment(figure.vertices, faces=figure.faces, window_merge_bridges=False)
    np.testing.assert_array_equal(np.stack(on.labels), np.stack(off.labels))


def _pair_costs(v, targets, labels):
    """Two clusters' own costs per frame ``(frames, 2)``, their union's cost and the sum
    of their own over the window, from the clusters' rigid-fit moments."""
    from rigidseg import _core

    moments = _core.MergingClusterMoments(v, targets, labels, 2)
    msq = np.asarray(moments.pair_residuals(np.array([[0, 0], [1, 1], [0, 1]])))  # (frames, 3)
    size = np.bincount(labels).astype(np.float64)
    own = msq[:, :2] * size
    return own, float((msq[:, 2] * size.sum()).sum()), float(own.sum())


def _gate_factor(v, targets, labels, own, floor):
    """The gate's factor of the two clusters: each side's cost under the union's motion
    over its own, both raised by ``floor`` per vertex."""
    from rigidseg import _core
    from rigidseg.dynamic.sequence import side_fit_factor

    under = _core.MergingClusterMoments(v, targets, labels, 2).side_costs(0, 1)
    size = np.bincount(labels)
    return side_fit_factor((under[0], under[1]), tuple(own.sum(axis=0)), (int(size[0]), int(size[1])), floor)


def _two_halves(deform, cut=0.5):
    """A strip in two clusters (x < cut, x >= cut) over a 4-frame window whose vertices
    move by ``deform(x, j)`` in z in frame j; also the pair's costs (ratio of the union's
    cost to the two own ones, the union's extra cost in mean edge lengths rms per vertex
    and frame, each side's own residual) and the gate's factor."""
    from meshes import grid_strip
    from rigidseg.dynamic.clustering import cluster_adjacency

    v, f = grid_strip(nx=31, ny=6, height=0.2)
    edges = mesh_edges(f)
    mean_edge = float(np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1).mean())
    labels = (v[:, 0] >= cut).astype(np.int64)
    targets = []
    for j in range(1, 5):
        t = v.copy()
        t[:, 2] += deform(v[:, 0], j)
        targets.append(t)
    targets = np.concatenate(targets)
    size = np.bincount(labels).astype(np.float64)
    own, union, parts = _pair_costs(v, targets, labels)
    frames = targets.shape[0] // v.shape[0]
    # the soft test's constants are lengths in square roots of the surface area
    unit = float(np.sqrt(vertex_masses(v, f).sum()))
    costs = {"ratio": union / parts,
             "extra": np.sqrt(max(union - parts, 0.0) / (size.sum() * frames)) / mean_edge,
             "extra_area": np.sqrt(max(union - parts, 0.0) / (size.sum() * frames)) / unit,
             "level_area": np.sqrt(own.sum(axis=0) / (size * frames)) / unit,
             "factor": _gate_factor(v, targets, labels, own, (0.1 * mean_edge) ** 2),
             "factor_area": _gate_factor(v, targets, labels, own, (SOFT_TOLERANCE * unit) ** 2),
             "unit": unit, "tolerance": SOFT_TOLERANCE}
    return v, targets, labels, edges, mean_edge, costs


#: the soft tests' merge tolerance: the default, in square roots of the surface area
SOFT_TOLERANCE = rigidseg.Params().window_merge_tolerance


def _soft_halves(tilt):
    """Two halves of a soft blob: each bulges (its own residual 0.0043 square roots of
    the area) and they tilt apart by ``tilt`` per frame about the seam."""
    return _two_halves(lambda x, j: 0.002 * j * np.sin(2 * np.pi * x) ** 2 + tilt * j * np.abs(x - 0.5))


def test_soft_test_merges_two_deforming_halves_that_barely_move_apart():
    v, targets, labels, edges, mean_edge, c = _soft_halves(0.004)
    # the regime: over the ratio test and the tolerance, within the soft test and the gate
    assert 1.25 < c["ratio"] < 2.5 and c["tolerance"] < c["extra_area"] < wm.SOFT_EXTRA
    assert c["level_area"].min() >= wm.SOFT_LEVEL and c["factor_area"] < 10
    out, merges = wm.merge_static(v, targets, labels, edges, 1.25, c["tolerance"], c["unit"])
    assert merges == [] and np.array_equal(out, labels)
    out, merges = wm.merge_static(v, targets, labels, edges, 1.25, c["tolerance"], c["unit"], soft_ratio=2.5, gate=10)
    assert merges == [(1, 0)] and np.unique(out).tolist() == [1]
    # twice the tilt: one motion costs 3.5x their own, over the soft ratio
    v, targets, labels, edges, mean_edge, c = _soft_halves(0.008)
    assert c["ratio"] > 2.5
    out, merges = wm.merge_static(v, targets, labels, edges, 1.25, c["tolerance"], c["unit"], soft_ratio=2.5, gate=10)
    assert merges == []


def test_soft_test_needs_both_sides_to_deform_or_the_tighter_gate(monkeypatch):
    """A rigid half tilting against a bulging one qualifies by their summed residual
    only, so the tighter SOFT_COMBINED_GATE decides: the rigid side's cost under one
    motion is 25x its own."""
    deform = lambda x, j: np.where(x >= 0.5, 0.002 * j * np.sin(2 * np.pi * x) ** 2, 0.005 * j * (0.5 - x))
    v, targets, labels, edges, mean_edge, c = _two_halves(deform)
    assert 1.25 < c["ratio"] < 2.5 and c["extra_area"] < wm.SOFT_EXTRA and c["level_area"].min() < wm.SOFT_LEVEL
    assert wm.SOFT_COMBINED_GATE < c["factor_area"] < 100
    out, merges = wm.merge_static(v, targets, labels, edges, 1.25, c["tolerance"], c["unit"], soft_ratio=2.5, gate=100)
    assert merges == []
    monkeypatch.setattr(wm, "SOFT_COMBINED_GATE", 100.0)
    out, merges = wm.merge_static(v, targets, labels, edges, 1.25, c["tolerance"], c["unit"], soft_ratio=2.5, gate=100)
    assert len(merges) == 1


def test_gate_keeps_a_small_part_moving_against_a_large_deforming_one():
    """A large cluster bulges by 0.7 mean edge lengths; a small one beside it lifts
    rigidly. One motion for both costs only 1.15x their own (the large one's own cost
    hides the small one's), so the ratio test merges them; under that motion the small
    one costs 38x its own, and the gate keeps it apart."""
    deform = lambda x, j: np.where(x < 0.8, 0.03 * j * np.sin(np.pi * x / 0.8) ** 2, 0.005 * j)
    v, targets, labels, edges, mean_edge, c = _two_halves(deform, cut=0.8)
    assert c["ratio"] < 1.25 and c["extra"] > 0.1 and c["factor"] > 10
    out, merges = wm.merge_static(v, targets, labels, edges, 1.25, 0.1, mean_edge)
    assert len(merges) == 1
    out, merges = wm.merge_static(v, targets, labels, edges, 1.25, 0.1, mean_edge, gate=10)
    assert merges == [] and np.array_equal(out, labels)
    # exactly rigid neighbours are merged by the tolerance, which the gate does not touch
    v, targets, labels, edges, mean_edge, c = _two_halves(lambda x, j: 0.01 * j + 0 * x, cut=0.8)
    out, merges = wm.merge_static(v, targets, labels, edges, 1.25, 0.1, mean_edge, gate=10)
    assert len(merges) == 1


def test_gate_factor_from_moments_is_the_explicit_union_fit():
    """The gate's factor from the clusters' moments equals the explicit one: the union's
    Kabsch fit over the stacked window frames and each side's summed cost under it
    (``union_fit_factor``), for a soft pair, a pair moving apart and a rigid pair."""
    from rigidseg.dynamic.sequence import union_fit_factor

    cases = [(lambda x, j: 0.03 * j * np.sin(np.pi * x / 0.8) ** 2 * (x < 0.8) + 0.005 * j * (x >= 0.8), 0.8),
             (lambda x, j: 0.002 * j * np.sin(2 * np.pi * x) ** 2 + 0.004 * j * np.abs(x - 0.5), 0.5),
             (lambda x, j: 0.01 * j + 0 * x, 0.5)]
    factors = []
    for deform, cut in cases:
        v, targets, labels, edges, mean_edge, c = _two_halves(deform, cut=cut)
        own = _pair_costs(v, targets, labels)[0]
        floor = (0.1 * mean_edge) ** 2
        stacked = np.concatenate([v[None], targets.reshape(-1, v.shape[0], 3)])
        explicit = union_fit_factor(stacked, labels, 0, 1, float(own[:, 0].sum()), float(own[:, 1].sum()), floor)
        assert c["factor"] == pytest.approx(explicit, rel=1e-9, abs=1e-12)
        factors.append(explicit)
    assert factors[0] > 10 and factors[2] == pytest.approx(1.0)


def test_merges_are_unions_of_touching_clusters_applied_in_order(figure):
    """The returned labels are the input labels with the returned merges applied in
    order; each merge keeps the larger cluster's id, every merged cluster is connected
    (only touching clusters, or a bridged three, merge), unlabelled vertices stay -1."""
    from scipy.spatial.transform import Rotation
    from rigidseg._core import connected_pieces

    edges = mesh_edges(figure.faces)
    ref = figure.vertices[0]
    mean_edge = float(np.linalg.norm(ref[edges[:, 0]] - ref[edges[:, 1]], axis=1).mean())
    labels = np.asarray(figure.parts, dtype=np.int64) * 3 + 5  # sparse ids
    labels[:3] = -1
    # half the figure moves rigidly, the other half keeps its articulated motion
    moving = ref[:, 0] > np.median(ref[:, 0])
    targets = []
    for j in range(1, 5):
        t = np.array(figure.vertices[j])
        t[moving] = ref[moving] @ Rotation.from_rotvec([0, 0.1 * j, 0]).as_matrix().T + [0.1 * j, 0, 0]
        targets.append(t)
    out, merges = wm.merge_static(ref, np.concatenate(targets), labels, edges, 1.25, 0.1, mean_edge)
    assert merges, "parts moving together were not merged"
    replay = labels.copy()
    for keep, gone in merges:
        assert np.count_nonzero(replay == keep) >= np.count_nonzero(replay == gone) > 0
        replay[replay == gone] = keep
    np.testing.assert_array_equal(out, replay)
    assert (out[:3] == -1).all()
    for c in np.unique(out[out >= 0]):
        member = np.where(out == c, 0, -1).astype(np.int64)
        assert int(np.asarray(connected_pieces(member, edges)).max()) == 0


def test_soft_ratio_and_gate_are_checked_parameters(figure, monkeypatch):
    p = rigidseg.Params()
    assert (p.window_merge_soft_ratio, p.window_merge_gate) == (None, 10.0)   # None: decided by Params.resolve
    for name, bad in [("window_merge_soft_ratio", 0.5), ("window_merge_soft_ratio", -1),
                      ("window_merge_gate", 1.0), ("window_merge_gate", float("nan"))]:
        with pytest.raises(rigidseg.InputError, match=name):
            p.replace(**{name: bad})
    # what the pipeline passes to each window's merge: None is the dynamic meshes' own value
    from rigidseg.dynamic import stages

    seen = []
    original = wm.merge_static

    def recording(*args, **kwargs):
        seen.append((kwargs["soft_ratio"], kwargs["gate"]))
        return original(*args, **kwargs)
    monkeypatch.setattr(stages, "merge_static", recording)  # where the loop looks it up
    rigidseg.segment(figure.vertices[:6], faces=figure.faces)
    rigidseg.segment(figure.vertices[:6], faces=figure.faces, window_merge_soft_ratio=0, window_merge_gate=4)
    assert set(seen) == {(p.resolve("dynamic").window_merge_soft_ratio, 10.0), (0, 4)}
    monkeypatch.undo()
    # the rigid figure: its parts neither deform nor hide a neighbour, so both settings agree
    on = rigidseg.segment(figure.vertices, faces=figure.faces)
    off = rigidseg.segment(figure.vertices, faces=figure.faces, window_merge_soft_ratio=0, window_merge_gate=0)
    np.testing.assert_array_equal(np.stack(on.labels), np.stack(off.labels))
