"""Boundary refinement (rigidseg.dynamic.boundary): data costs, exact expansion moves, recovery."""

import itertools

import numpy as np
import pytest

from rigidseg import _core
from rigidseg.dynamic import boundary as bd
from rigidseg import evaluation as ev
from rigidseg.datasets import skinning as sk
from rigidseg.evaluation.truth import clean_labels
from rigidseg.dynamic.boundary import mesh_edges
from rigidseg.dynamic.split_merge import swap_candidates
from meshes import grid_strip


def _strip(nx=30, ny=5):
    return grid_strip(nx, ny, height=0.15)


def _bend(angle, at):
    c, s = np.cos(angle), np.sin(angle)
    t = np.eye(4)
    t[:2, :2] = [[c, -s], [s, c]]
    t[:3, 3] = np.array([at, 0, 0]) - t[:3, :3] @ [at, 0, 0]
    return t


def _three_part_animation(frames=10):
    """A strip cut at x = 1/3 and 2/3 into three rigid parts bending at the cuts."""
    rest, faces = _strip()
    part = np.digitize(rest[:, 0], [1 / 3, 2 / 3])
    weights = np.eye(3)[part]
    t = []
    for a in np.linspace(0, 0.8, frames):
        t0 = np.eye(4)
        t1 = _bend(a, 1 / 3)
        t2 = t1 @ _bend(-1.3 * a, 2 / 3)
        t.append(np.stack([t0, t1, t2]))
    verts = sk.linear_blend_skinning(rest, weights, np.stack(t))
    return verts, faces, part


def test_motion_costs_match_brute_force():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(4, 25, 3))
    lab = rng.integers(0, 3, 25)
    r, t = bd.cluster_motions(v, lab)
    cost = bd.motion_costs(v, r, t)
    brute = np.zeros((25, 3))
    for c in range(3):
        for f in range(4):
            brute[:, c] += ((v[0] @ r[f, c].T + t[f, c] - v[f]) ** 2).sum(axis=1)
    np.testing.assert_allclose(cost, brute, atol=1e-9)


def test_vertex_costs_reuse_a_motion_s_column_only_for_the_same_motion():
    """Rounds of a refinement evaluate the same frames again with some motions changed:
    the reused columns, the new ones and each vertex's own cost are exactly a fresh
    evaluation's, and a changed motion is never served from the last call."""
    from rigidseg.dynamic.data_cost import VertexCosts
    rng = np.random.default_rng(3)
    v = rng.normal(size=(6, 40, 3)) + 1e3  # far from the origin: the costs do not cancel
    lab = rng.integers(0, 4, 40)
    costs = VertexCosts(v)
    r, t = bd.cluster_motions(v, lab)
    first = costs(r, t)
    lab2 = lab.copy()
    lab2[:5] = (lab2[:5] + 1) % 4  # some clusters change
    r2, t2 = bd.cluster_motions(v, lab2)
    again = costs(r2, t2)
    fresh = VertexCosts(v)(r2, t2)
    assert np.array_equal(again, fresh)
    changed = [c for c in range(4) if not (np.array_equal(r[:, c], r2[:, c]) and np.array_equal(t[:, c], t2[:, c]))]
    assert changed and all(not np.array_equal(again[:, c], first[:, c]) for c in changed)
    assert np.array_equal(costs.own(r2, t2, lab2), fresh[np.arange(40), lab2])
    again[:] = -1.0  # a caller's change to a result does not reach the reused columns
    assert np.array_equal(costs(r2, t2), fresh)
    brute = np.zeros((40, 4))
    for c in range(4):
        for f in range(6):
            brute[:, c] += ((v[0] @ r2[f, c].T + t2[f, c] - v[f]) ** 2).sum(axis=1)
    np.testing.assert_allclose(fresh, brute, rtol=1e-9)


def test_expansion_move_is_exact():
    rng = np.random.default_rng(1)
    n = 9
    edges = np.array([(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < 0.35])
    lam = 0.7

    def energy(l, cost):
        return cost[np.arange(n), l].sum() + lam * (l[edges[:, 0]] != l[edges[:, 1]]).sum()

    for trial in range(60):
        lab = rng.integers(0, 3, n)
        cost = rng.random((n, 3)) * 3
        alpha = trial % 3
        free = (lab != alpha) & (rng.random(n) < 0.8)
        new = lab.copy()
        new[_core.alpha_expansion(lab, alpha, cost, edges, lam, free)] = alpha
        idx = np.nonzero(free)[0]
        best = np.inf
        for bits in itertools.product([0, 1], repeat=idx.size):
            l2 = lab.copy()
            l2[idx[np.array(bits, dtype=bool)]] = alpha
            best = min(best, energy(l2, cost))
        # integer scaling of the capacities: 1/1000 of lambda per term
        assert energy(new, cost) <= best + 0.01


@pytest.mark.parametrize("method", ["naive", "graphcut"])
def test_refinement_recovers_rigid_parts(method):
    verts, faces, part = _three_part_animation()
    rest = verts[0]
    noisy = part.copy()
    # push both boundaries by two columns, the wrong way
    noisy[(rest[:, 0] > 1 / 3 - 0.07) & (rest[:, 0] < 1 / 3)] = 1
    noisy[(rest[:, 0] > 2 / 3) & (rest[:, 0] < 2 / 3 + 0.07)] = 1
    noisy = noisy * 10 + 5   # arbitrary label values come back unchanged
    assert ev.frame_assignment_error(noisy, part) > 0.05
    assert ev.rigid_reconstruction_error(verts, noisy) > 1.0
    refined = bd.refine_labels(verts, faces, noisy, method=method)
    assert set(np.unique(refined)) <= {5, 15, 25}
    assert ev.frame_assignment_error(refined, part) == 0
    assert ev.rigid_reconstruction_error(verts, refined) == pytest.approx(0, abs=1e-6)


def test_converged_fraction_stops_the_rounds_early():
    """``converged``: a round that moves at most that fraction of the vertices is the
    last one, so near 1 the refinement is a single round; 0 runs until nothing moves."""
    verts, faces, part = _three_part_animation()
    rest = verts[0]
    noisy = part.copy()
    noisy[(rest[:, 0] > 1 / 3 - 0.2) & (rest[:, 0] < 1 / 3)] = 1  # too far for one round
    one = bd.refine_labels(verts, faces, noisy, iterations=1)
    assert ev.frame_assignment_error(one, part) > 0
    assert np.array_equal(bd.refine_labels(verts, faces, noisy, converged=0.99), one)
    full = bd.refine_labels(verts, faces, noisy, converged=0.0)
    assert ev.frame_assignment_error(full, part) < ev.frame_assignment_error(one, part)


def test_refinement_keeps_clusters_connected_and_count():
    verts, faces, part = _three_part_animation()
    rng = np.random.default_rng(3)
    noisy = part.copy()
    flip = rng.random(part.size) < 0.15
    noisy[flip] = rng.integers(0, 3, flip.sum())
    noisy = clean_labels(noisy, faces, min_fraction=0.02)
    k = np.unique(noisy).size
    refined = bd.refine_labels(verts, faces, noisy, swaps=2)
    assert np.unique(refined).size <= k
    # every cluster is one connected piece
    assert np.unique(clean_labels(refined, faces, min_fraction=0)).size == np.unique(refined).size
    assert ev.rigid_reconstruction_error(verts, refined) <= ev.rigid_reconstruction_error(verts, noisy)


def test_swaps_fix_a_wrong_split():
    # part 0 cut in two clusters, parts 1 and 2 in one: a split-merge move repairs it at
    # once, while boundary moves alone need many rounds of migration
    verts, faces, part = _three_part_animation()
    rest = verts[0]
    wrong = np.where(rest[:, 0] < 1 / 6, 0, np.where(rest[:, 0] < 1 / 3, 1, 2))
    assert ev.frame_assignment_error(wrong, part) > 0.15
    merges, splits, _ = swap_candidates(verts, wrong, 3, mesh_edges(faces), 0)
    assert merges[0][1:] == (0, 1)                  # the pair moving together
    assert splits[0][1] == 2                        # the cluster holding two motions
    plain = bd.refine_labels(verts, faces, wrong, iterations=1, swaps=0)
    swapped = bd.refine_labels(verts, faces, wrong, iterations=1, swaps=2)
    assert ev.frame_assignment_error(plain, part) > 0.05
    assert ev.frame_assignment_error(swapped, part) == 0


def test_swaps_do_not_trade_a_part_for_a_sliver():
    """A split-merge move that merges a part away and splits off a piece under
    ``min_share`` has not kept the count (the sliver is absorbed afterwards): it is
    refused, and without ``min_share`` it is made."""
    rest, faces = grid_strip(61, 5, height=0.15)
    part = np.digitize(rest[:, 0], [0.4, 0.55, 0.95])  # A, B moving nearly with A, C, D a 6.6% end of C
    t = []
    for a in np.linspace(0, 0.8, 10):
        bend_c = _bend(a, 0.55)
        t.append(np.stack([np.eye(4), _bend(0.02 * a, 0.4), bend_c, bend_c @ _bend(-2.0 * a, 0.95)]))
    verts = sk.linear_blend_skinning(rest, np.eye(4)[part], np.stack(t))
    start = np.minimum(part, 2)                      # C and D in one cluster
    traded = bd.refine_labels(verts, faces, start, iterations=3, swaps=2)
    assert np.unique(traded[part == 1]).tolist() == np.unique(traded[part == 0]).tolist()  # B merged into A
    assert np.unique(traded[part == 3]).size == 1 and traded[part == 3][0] != traded[part == 2][0]
    kept = bd.refine_labels(verts, faces, start, iterations=3, swaps=2, min_share=0.08)
    b = np.bincount(kept[part == 1]).argmax()
    assert (kept[part == 1] == b).all() and (kept[part == 0] != b).mean() > 0.95
    assert (kept[part == 3] == np.bincount(kept[part == 2]).argmax()).all()  # D stays with C


def test_merge_tolerance_merges_same_motion():
    verts, faces, part = _three_part_animation()
    rest = verts[0]
    split = part.copy()
    split[(part == 0) & (rest[:, 0] < 1 / 6)] = 3   # part 0 cut in two pieces
    # one round: the boundary moves too little to remove the cut (many rounds of the
    # Potts term eat the strip, as its motion fits either side exactly); the tolerance
    # merges the two pieces at once
    kept = bd.refine_labels(verts, faces, split, iterations=1)
    assert np.unique(kept).size == 4
    merged = bd.refine_labels(verts, faces, split, iterations=1, merge_tolerance=0.05)
    assert np.unique(merged).size == 3
    assert ev.frame_assignment_error(merged, part) == 0


def test_none_and_validation():
    verts, faces, part = _three_part_animation()
    np.testing.assert_array_equal(bd.refine_labels(verts, faces, part, method="none"), part)
    with pytest.raises(ValueError, match="method"):
        bd.refine_labels(verts, faces, part, method="magic")
    with pytest.raises(ValueError, match=r"labels \(n,\)"):
        bd.refine_labels(verts, faces, part[:-1])


def test_enforce_connected_joins_stray_piece():
    _, faces = _strip(nx=10, ny=3)
    edges = mesh_edges(faces)
    lab = np.zeros(30, dtype=np.int64)
    lab[15:] = 1
    lab[3] = 1                      # a stray vertex of cluster 1 inside cluster 0
    cost = np.zeros((30, 2))
    out = bd.enforce_connected(lab, edges, cost)
    assert out[3] == 0 and (out[15:] == 1).all()


def test_refine_with_params_hook():
    import types

    verts, faces, part = _three_part_animation()
    rest = verts[0]
    noisy = part.copy()
    noisy[(rest[:, 0] > 1 / 3 - 0.07) & (rest[:, 0] < 1 / 3)] = 1
    paper = types.SimpleNamespace(boundary="none")
    np.testing.assert_array_equal(bd.refine_with_params(verts, faces, noisy, paper), noisy)
    new = types.SimpleNamespace(boundary="graphcut", boundary_swaps=0)
    assert ev.frame_assignment_error(bd.refine_with_params(verts, faces, noisy, new), part) == 0
    window = bd.refine_with_params(verts[2:7], faces, noisy, new, time_varying=True)
    assert ev.frame_assignment_error(window, part) == 0
