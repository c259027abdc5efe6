"""Whole-sequence stage of global mode (rigidseg.dynamic.sequence): split by gain, absorb, merge by fit."""

import numpy as np
import pytest

import rigidseg
from rigidseg.dynamic import sequence as sq
from rigidseg.evaluation import frame_assignment_error
from rigidseg.datasets.synthetic import articulated_figure
from rigidseg.dynamic.boundary import mesh_edges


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


def test_rigid_clusters_are_not_split_on_round_off(figure):
    # Each part is rigid, its positions rounded to float32 as a file stores them: its
    # cost and its pieces' costs are round-off, whose ratio is noise over any gain.
    # Under the pipeline's rigid cost (rigid_tolerance mean edges) no cut passes, even
    # at a gain just over 1; a joint between two parts still does.
    edges = mesh_edges(figure.faces)
    frames = figure.vertices.astype(np.float32).astype(np.float64)
    v0 = frames[0]
    mean_edge = np.linalg.norm(v0[edges[:, 0]] - v0[edges[:, 1]], axis=1).mean()
    rigid_cost = (rigidseg.Params().rigid_tolerance * mean_edge) ** 2 * len(frames)
    noisy = sq.split_by_gain(frames, figure.parts, edges, _min_size(figure), 1.01, _ids())
    assert np.unique(noisy).size > np.unique(figure.parts).size  # round-off ratios pass
    events = []
    kept = sq.split_by_gain(frames, figure.parts, edges, _min_size(figure), 1.01, _ids(), events.append,
                            rigid_cost=rigid_cost)
    np.testing.assert_array_equal(kept, figure.parts)
    assert events == []
    _, (pa, pb) = _adjacent_parts(figure)
    merged = np.where(figure.parts == pb, pa, figure.parts)
    out = sq.split_by_gain(frames, merged, edges, _min_size(figure), 5.0, _ids(), rigid_cost=rigid_cost)
    assert frame_assignment_error(out, figure.parts) == 0.0


def test_blended_boundary_rings_do_not_lower_the_gain_of_two_rigid_parts(figure):
    # Two rigid parts in one cluster whose outer ring (the vertices next to other parts)
    # moves halfway to the neighbours, as a re-triangulation's seam vertices do: the
    # cut between the two parts is still a cut between rigid motions (gain of round-off),
    # not one compressed by the ring's blend cost, which is the same on both sides.
    edges = mesh_edges(figure.faces)
    parts = figure.parts
    a, b = parts[edges[:, 0]], parts[edges[:, 1]]
    for pa, pb in sorted({tuple(sorted((int(x), int(y)))) for x, y in zip(a[a != b], b[a != b])})[:4]:
        cluster = (parts == pa) | (parts == pb)
        frames = figure.vertices.copy()
        for i, j in edges[cluster[edges[:, 0]] != cluster[edges[:, 1]]]:
            inside, other = (i, j) if cluster[i] else (j, i)
            frames[:, inside] = 0.5 * (figure.vertices[:, inside] + figure.vertices[:, other])
        events = []
        out = sq.split_by_gain(frames, np.where(parts == pb, pa, parts), edges, _min_size(figure), 5.0, _ids(),
                               events.append)
        assert frame_assignment_error(out, parts) == 0.0
        gains = [e["gain"] for e in events if e["cluster"] == pa]
        assert len(gains) == 1 and gains[0] >= 1e9, (pa, pb, gains)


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


def test_gain_at_the_smaller_piece_scale_sees_a_joint_among_several_parts():
    # The whole soft figure as one cluster: cutting off one end part leaves the other
    # joints' soft cost in the larger piece, on both sides of the whole ratio (under 5),
    # but next to the cut the larger piece is one part and the joint shows.
    soft = articulated_figure(num_vertices=2500, num_frames=16, seed=5, blend=0.05)
    edges = mesh_edges(soft.faces)
    parts = soft.parts
    from rigidseg.dynamic.data_cost import cluster_cost

    a, b = parts[edges[:, 0]], parts[edges[:, 1]]
    pairs = np.unique(np.sort(np.stack([a[a != b], b[a != b]], axis=1), axis=1), axis=0)
    ends = np.flatnonzero(np.bincount(pairs.ravel(), minlength=parts.max() + 1) == 1)
    assert ends.size >= 4
    mass = np.ones(parts.size)
    for p in ends:
        first, second = parts == p, parts != p
        whole = cluster_cost(soft.vertices, first | second, 0) / (
            cluster_cost(soft.vertices, first, 0) + cluster_cost(soft.vertices, second, 0))
        assert whole < 5.0, (p, whole)
        assert sq.interior_gain(soft.vertices, first, second, edges, mass, _min_size(soft)) >= 5.0, p


def test_near_cut_weighs_as_much_as_the_smaller_piece():
    soft = articulated_figure(num_vertices=2500, num_frames=4, seed=5)
    edges = mesh_edges(soft.faces)
    small = soft.parts == 3
    large = ~small
    mass = np.random.default_rng(1).uniform(0.5, 1.5, small.size)
    near = sq.near_cut(small, large, edges, mass)
    assert not (near & small).any() and near.any()
    # ring by ring: the last ring crosses the target, the rings before it do not reach it
    assert mass[near].sum() >= mass[small].sum()
    a, b = edges[:, 0], edges[:, 1]
    touching = np.zeros_like(small)
    touching[b[small[a]]] = True
    touching[a[small[b]]] = True
    assert (touching & large & ~near).sum() == 0      # the first ring is all in
    everything = sq.near_cut(small, large & (soft.parts == 2), edges, np.ones(small.size))
    np.testing.assert_array_equal(everything, large & (soft.parts == 2))  # runs out: all of it


def test_spectral_cuts_fall_on_joints():
    # A cluster of seven soft parts: the two-way cut of the inverse-strain graph leaves
    # every part on one side, where 2-motion k-means' cut runs through one.
    from rigidseg.dynamic.sequence_cuts import SpectralCuts
    from rigidseg.dynamic.split_merge import split_two

    soft = articulated_figure(num_vertices=2500, num_frames=16, seed=5, blend=0.05)
    edges = mesh_edges(soft.faces)
    parts = soft.parts
    a, b = parts[edges[:, 0]], parts[edges[:, 1]]
    torso = int(np.argmax(np.bincount(parts)))
    limbs = sorted(set(b[(a == torso) & (b != torso)].tolist()))[:3]
    group = [torso] + limbs + [int(q) for q in set(b[np.isin(a, limbs)].tolist()) - {torso, *limbs}]
    members = np.flatnonzero(np.isin(parts, group))
    cuts = SpectralCuts(soft.vertices, edges, np.ones(parts.size), _min_size(soft))
    part = cuts(members)
    shares = np.array([part[parts[members] == g].mean() for g in group])
    assert ((shares <= 0.01) | (shares >= 0.99)).all(), shares
    assert 0 < (shares >= 0.99).sum() < len(group)
    kmeans = split_two(soft.vertices, members, edges, 0)
    assert any(0.05 < kmeans[parts[members] == g].mean() < 0.95 for g in group)


def test_edge_strain_is_zero_on_rigid_motion_and_invariant_to_similarity():
    from scipy.spatial.transform import Rotation

    from rigidseg.dynamic.sequence_cuts import edge_strain

    soft = articulated_figure(num_vertices=1500, num_frames=8, seed=2, blend=0.05)
    edges = mesh_edges(soft.faces)
    strain = edge_strain(soft.vertices, edges)
    inside = soft.parts[edges[:, 0]] == soft.parts[edges[:, 1]]
    rigid = articulated_figure(num_vertices=1500, num_frames=8, seed=2)
    rigid_edges = mesh_edges(rigid.faces)
    rigid_strain = edge_strain(rigid.vertices, rigid_edges)
    in_part = rigid.parts[rigid_edges[:, 0]] == rigid.parts[rigid_edges[:, 1]]
    assert rigid_strain[in_part].max() < 1e-20 < rigid_strain[~in_part].min()   # only seams stretch
    assert strain[~inside].mean() > 10 * np.median(strain[inside])       # joints stretch
    moved = 1e3 * Rotation.from_rotvec([0.3, -1.1, 0.4]).apply(soft.vertices.reshape(-1, 3)).reshape(
        soft.vertices.shape) + 1e6
    np.testing.assert_allclose(edge_strain(moved, edges), strain, rtol=1e-6, atol=1e-12)
