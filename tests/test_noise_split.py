"""The whole-sequence split test under vertex noise: costs taken above the noise's share
(rigidseg.dynamic.noise.noise_excess, rigidseg.dynamic.sequence.split_by_gain's ``noise``)."""

import itertools

import numpy as np
import pytest

from rigidseg.datasets.remesh import mean_edge_length
from rigidseg.datasets.synthetic import articulated_figure
from rigidseg.dynamic import sequence as sq
from rigidseg.dynamic.boundary import mesh_edges
from rigidseg.dynamic.data_cost import cluster_cost
from rigidseg.dynamic.noise import NOISE_PRECISION, noise_excess
from rigidseg.evaluation import frame_assignment_error

SIGMA = 0.3  # mean edges: enough noise that the plain ratio of a joint falls under the gain


@pytest.fixture(scope="module")
def figure():
    return articulated_figure(num_vertices=2500, num_frames=16, seed=5)


def _noisy(figure, sigma_edges, seed=0):
    edges = mesh_edges(figure.faces)
    mean_edge = mean_edge_length(figure.vertices[0], figure.faces)
    rng = np.random.default_rng(seed)
    return figure.vertices + sigma_edges * mean_edge * rng.standard_normal(figure.vertices.shape), edges, mean_edge


def _ids():
    return itertools.count(100).__next__  # fresh cluster ids


def test_noise_excess_of_a_rigid_set_under_noise_is_within_its_margin():
    rng = np.random.default_rng(3)
    n, n_frames, sigma = 400, 12, 0.02
    rest = rng.normal(size=(n, 3))
    frames = np.empty((n_frames, n, 3))
    for f in range(n_frames):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        rotation = q * np.sign(np.linalg.det(q))
        frames[f] = rest @ rotation.T + rng.normal(size=3) + sigma * rng.standard_normal((n, 3))
    cost = cluster_cost(frames, np.ones(n, dtype=bool), 0)
    above, margin = noise_excess(cost, n, n_frames, sigma)
    assert margin == pytest.approx(NOISE_PRECISION * (cost - above))
    assert abs(above) < margin
    # the expectation is what the noise leaves: half or twice the deviation is told apart
    assert noise_excess(cost, n, n_frames, 0.5 * sigma)[0] > margin
    assert noise_excess(cost, n, n_frames, 2.0 * sigma)[0] < -margin
    assert noise_excess(cost, n, n_frames, 0.0) == (cost, 0.0)


def test_a_joint_under_noise_is_split_when_its_costs_are_taken_above_the_noise(figure):
    frames, edges, mean_edge = _noisy(figure, SIGMA)
    mass = np.ones(figure.parts.size)
    a, b = figure.parts[edges[:, 0]], figure.parts[edges[:, 1]]
    pairs = sorted({tuple(sorted(p)) for p in zip(a[a != b].tolist(), b[a != b].tolist())})
    plain = [sq.interior_gain(frames, figure.parts == p, figure.parts == q, edges, mass, 25) for p, q in pairs]
    above = [sq.interior_gain(frames, figure.parts == p, figure.parts == q, edges, mass, 25, 0.0, SIGMA * mean_edge)
             for p, q in pairs]
    # noise adds the same cost to both sides of the plain ratio and pulls joints under 5
    assert sum(r < 5.0 for r in plain) > len(pairs) // 2
    assert min(above) > 5.0
    min_size = int(np.ceil(0.01 * figure.parts.size))
    for p, q in pairs[:3]:
        merged = np.where(figure.parts == q, p, figure.parts)
        out = sq.split_by_gain(frames, merged, edges, min_size, 5.0, _ids(), noise=SIGMA * mean_edge)
        assert np.unique(out).size == np.unique(figure.parts).size
        assert frame_assignment_error(out, figure.parts) < 0.01


@pytest.mark.parametrize("misread", [0.9, 1.0, 2.0])
def test_rigid_parts_under_noise_are_not_cut_if_the_noise_is_misread(figure, misread):
    # the estimate reads added noise within 6%: a tenth low or twice too high still cuts no part
    frames, edges, mean_edge = _noisy(figure, SIGMA, seed=1)
    min_size = int(np.ceil(0.01 * figure.parts.size))
    events = []
    out = sq.split_by_gain(frames, figure.parts, edges, min_size, 5.0, _ids(), events.append,
                           noise=misread * SIGMA * mean_edge)
    np.testing.assert_array_equal(out, figure.parts)
    assert events == []


def test_rigid_clusters_never_ask_for_the_noise_estimate(figure):
    # the estimate costs one-ring fits over several frames: a stage whose clusters all move
    # rigidly (within the frame loop's rigid_tolerance) does not need it
    import rigidseg

    edges = mesh_edges(figure.faces)
    mean_edge = mean_edge_length(figure.vertices[0], figure.faces)
    rigid_cost = (rigidseg.Params().rigid_tolerance * mean_edge) ** 2 * len(figure.vertices)
    asked = []
    out = sq.split_by_gain(figure.vertices, figure.parts, edges, 25, 5.0, _ids(), rigid_cost=rigid_cost,
                           noise=lambda: asked.append(1) or 0.0)
    np.testing.assert_array_equal(out, figure.parts)
    assert asked == []
    a, b = figure.parts[edges[:, 0]], figure.parts[edges[:, 1]]
    pa, pb = int(a[a != b][0]), int(b[a != b][0])
    merged = np.where(figure.parts == pb, pa, figure.parts)  # a joint inside one cluster: asked once
    sq.split_by_gain(figure.vertices, merged, edges, 25, 5.0, _ids(), rigid_cost=rigid_cost,
                     noise=lambda: asked.append(1) or 0.0)
    assert asked == [1]


def test_the_smooth_wolf_under_noise_keeps_its_parts(shared_data):
    # noise of 0.05 mean edges pulled the joints' ratios under the gain: 17-18 clusters
    # and 17-19% FAE against 22 and 8.2% without noise; above the noise, 19-21 and 8-12%
    import rigidseg
    from rigidseg.datasets.skinning import make_animation, read_character
    from rigidseg.evaluation.truth import ground_truth

    anim = make_animation(read_character(shared_data / "skinned" / "wolf"), "poses-1")
    V, F = np.asarray(anim.vertices), anim.faces
    truth = np.asarray(ground_truth(V, anim.transforms, F, anim.smooth_weights, anim.bones, oracle=False).global_labels)
    clean = frame_assignment_error(np.asarray(rigidseg.segment(V, faces=F, mode="global").labels[0]), truth)
    edge = mean_edge_length(V[0], F)
    noisy = [frame_assignment_error(np.asarray(rigidseg.segment(
        V + 0.05 * edge * np.random.default_rng(seed).standard_normal(V.shape), faces=F, mode="global").labels[0]), truth)
        for seed in range(3)]
    assert np.mean(noisy) <= clean + 0.03
