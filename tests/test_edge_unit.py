"""The motion graph's edge unit (rigidseg.dynamic.distance_scale, Params.edge_unit)."""
import numpy as np
import pytest

import rigidseg
from rigidseg import _core
from rigidseg.canonical import vertex_masses
from rigidseg.datasets import remesh
from rigidseg.datasets.synthetic import articulated_figure
from rigidseg.dynamic.distance_scale import REFERENCE_EDGE, distance_scale
from rigidseg.evaluation import correct_vertices

PARAMS = rigidseg.Params()


def _scale(V, F, params=PARAMS):
    edges = np.asarray(_core.MeshTopology(np.asarray(F, dtype=np.int32), len(V), 1).edges)
    return distance_scale(V, edges, vertex_masses(V, F), params)


@pytest.fixture(scope="module")
def mesh():
    fig = articulated_figure(num_vertices=1500, num_frames=2)
    return fig.vertices[0], fig.faces


def test_the_scale_is_the_reference_length_over_the_mean_edge(mesh):
    V, F = mesh
    area = vertex_masses(V, F).sum()
    assert _scale(V, F) == pytest.approx(REFERENCE_EDGE * np.sqrt(area) / remesh.mean_edge_length(V, F), rel=1e-9)


def test_halving_every_edge_doubles_the_scale(mesh):
    """Midpoint subdivision keeps the surface and halves the mean edge of a closed mesh."""
    V, F = mesh
    fine, fine_faces, _, _ = remesh.subdivide(V, F, 2 * len(V))
    assert _scale(fine, fine_faces) == pytest.approx(2.0 * _scale(V, F), rel=1e-9)


def test_the_scale_does_not_see_units_or_placement(mesh):
    V, F = mesh
    assert _scale(V * 1e-4 + 1e3, F) == pytest.approx(_scale(V, F), rel=1e-9)


def test_sliver_islands_do_not_count(mesh):
    V, F = mesh
    n = len(V)
    tiny = np.concatenate([V[F[i]] * 0.02 + 0.98 * V[F[i]].mean(0) for i in range(0, 160, 10)])  # 2% triangles
    islands = n + np.arange(len(tiny)).reshape(-1, 3)
    assert _scale(np.concatenate([V, tiny]), np.concatenate([F, islands])) == pytest.approx(_scale(V, F), rel=1e-5)


def test_the_paper_weighs_the_distances_as_they_are(mesh):
    V, F = mesh
    assert _scale(V, F, rigidseg.Params.preset("paper")) == 1.0
    assert _scale(V, F, PARAMS.replace(edge_unit="edge")) == 1.0


def test_a_denser_copy_of_the_smooth_wolf_keeps_its_parts(shared_data):
    """Twice the vertices on the same surface with the same motion: without the edge unit
    every joint of the copy weighs more, and the whole wolf is left one cluster at frame 0
    (23.7% FAE, 14 clusters for 22 on this copy)."""
    from rigidseg.datasets.skinning import make_animation, read_character
    from rigidseg.evaluation.truth import ground_truth

    anim = make_animation(read_character(shared_data / "skinned" / "wolf"), "poses-1")
    V, F = np.asarray(anim.vertices), anim.faces
    truth = np.asarray(ground_truth(V, anim.transforms, F, anim.smooth_weights, anim.bones, oracle=False).global_labels)
    copy = remesh.retriangulate(V[0], F, 2 * V.shape[1], seed=103, lloyd_steps=2, oversample=2)
    frames = np.stack([remesh.true_positions(copy, v) for v in V])
    corners = F[copy.face]
    single = (truth[corners[:, 0]] == truth[corners[:, 1]]) & (truth[corners[:, 1]] == truth[corners[:, 2]])
    copy_truth = remesh.carry_labels(copy, truth)

    def fae(seg, reference, scored):
        return 1.0 - correct_vertices(np.asarray(seg.labels[0]), reference)[scored].mean()

    original = fae(rigidseg.segment(V, faces=F, mode="global"), truth, np.ones(len(truth), bool))
    dense = fae(rigidseg.segment(frames, faces=copy.faces, mode="global"), copy_truth, single)
    assert dense <= original + 0.04
    raw = fae(rigidseg.segment(frames, faces=copy.faces, mode="global", edge_unit="edge"), copy_truth, single)
    assert raw > original + 0.04
