"""The segmentation on sequences the package generates, with known parts."""
import numpy as np
import pytest

import rigidseg
from rigidseg import _core
from rigidseg.evaluation import frame_assignment_error
from rigidseg.datasets.synthetic import articulated_figure, two_boxes


def assert_clusters_connected(labels, faces):
    edges = _core.mesh_edges(faces, len(labels))
    pieces = _core.connected_pieces(labels.astype(np.int64), edges)
    for c in np.unique(labels[labels >= 0]):
        assert len(np.unique(pieces[labels == c])) == 1, f"cluster {c} is not connected"


@pytest.mark.parametrize("mode", ["global", "time-varying"])
def test_two_boxes_split_exactly_at_the_seam(mode):
    V, F, parts = two_boxes(num_frames=6)
    seg = rigidseg.segment(V, faces=F, mode=mode)
    for labels in seg.labels:
        assert len(np.unique(labels)) == 2
        left, right = labels[parts == 0], labels[parts == 1]
        assert len(np.unique(left)) == 1 and len(np.unique(right)) == 1
        assert left[0] != right[0]
        assert set(np.unique(labels[parts == -1])) <= {left[0], right[0]}


@pytest.fixture(scope="module")
def figure():
    return articulated_figure(num_vertices=3000, num_frames=24, seed=3)


@pytest.mark.parametrize("mode", ["global", "time-varying"])
def test_figure_parts_recovered(figure, mode):
    seg = rigidseg.segment(figure.vertices, faces=figure.faces, mode=mode)
    fae = [frame_assignment_error(l, figure.parts) for l in seg.labels]
    assert max(fae) < 0.05, f"FAE per frame {np.round(fae, 3)}"
    for labels in seg.labels:
        assert_clusters_connected(labels, figure.faces)


def test_figure_soft_skin_still_close(figure):
    soft = articulated_figure(num_vertices=3000, num_frames=24, seed=3, blend=0.05)
    seg = rigidseg.segment(soft.vertices, faces=soft.faces, mode="global")
    assert frame_assignment_error(seg.labels[0], soft.parts) < 0.10


def test_global_mode_motions_reproduce_the_rigid_parts(figure):
    seg = rigidseg.segment(figure.vertices, faces=figure.faces, mode="global")
    labels = seg.labels[0]
    T = seg.global_transforms
    assert T.shape == (len(seg.global_cluster_ids), len(seg), 4, 4)
    # Moving frame 0 by each cluster's transform reproduces every frame (rigid parts),
    # up to the joint vertices, which follow their parent part.
    V0 = figure.vertices[0]
    for f in (5, len(seg) - 1):
        rec = np.empty_like(V0)
        for c, cid in enumerate(seg.global_cluster_ids):
            m = labels == cid
            rec[m] = V0[m] @ T[c, f, :3, :3].T + T[c, f, :3, 3]
        err = np.linalg.norm(rec - figure.vertices[f], axis=1)
        assert np.median(err) < 1e-9
    # Transforms to the next frame agree with the cumulative ones.
    c = 0
    step = seg.motions[0].to_next[c]
    assert np.allclose(step, T[c, 1], atol=1e-9)


def test_same_seed_same_labels_and_ids_are_never_reused(figure):
    a = rigidseg.segment(figure.vertices, faces=figure.faces, mode="time-varying", seed=7)
    b = rigidseg.segment(figure.vertices, faces=figure.faces, mode="time-varying", seed=7)
    for la, lb in zip(a.labels, b.labels):
        assert np.array_equal(la, lb)
    created = [i for e in a.events if e["type"] == "split" for i in e["into"][1:]]
    assert len(created) == len(set(created))


def test_num_clusters_forces_exact_count(figure):
    for K in (6, 10, 13):
        seg = rigidseg.segment(figure.vertices, faces=figure.faces, mode="global", num_clusters=K)
        assert seg.num_clusters[0] == K
        assert_clusters_connected(seg.labels[0], figure.faces)


def test_paper_distances_are_selectable(figure):
    for distance in ("frobenius", "residual"):
        seg = rigidseg.segment(figure.vertices, faces=figure.faces, mode="global", distance=distance)
        assert frame_assignment_error(seg.labels[0], figure.parts) < 0.10


def test_skipping_rigid_clusters_changes_cost_not_result(figure):
    fast = rigidseg.segment(figure.vertices, faces=figure.faces, mode="global")
    paper = rigidseg.segment(figure.vertices, faces=figure.faces, mode="global", skip_rigid=False)
    assert frame_assignment_error(fast.labels[0], paper.labels[0]) < 0.02


def test_frames_selection_and_window_truncation(figure):
    seg = rigidseg.segment(figure.vertices, faces=figure.faces, mode="time-varying", frames="2:14:2")
    assert len(seg) == 6 and seg.keys[0] == "frame_00002" and seg.keys[1] == "frame_00004"
    assert seg.motions[-1].to_next is None and seg.motions[-2].to_next is not None


def test_synthetic_meshes_are_closed_and_consistently_oriented():
    for F, n in ((articulated_figure(num_vertices=1500, num_frames=2).faces, None), (two_boxes(2)[1], None)):
        half = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
        # every directed half-edge once, and its opposite present: closed and oriented
        assert len(np.unique(half, axis=0)) == len(half)
        fwd = {tuple(h) for h in half}
        assert all((b, a) in fwd for a, b in half)


def test_sequence_kind_is_an_ordinary_keyword():
    V, F, _ = two_boxes(num_frames=6)
    seg = rigidseg.segment(V, faces=F, mode="global", sequence="dynamic")
    assert seg.sequence == "dynamic" and seg.num_clusters[0] == 2
    with pytest.raises(rigidseg.InputError, match="sequence must be one of"):
        rigidseg.segment(V, faces=F, sequence="video")


def test_timer_stages_nest_without_double_counting():
    import time

    from rigidseg.progress import Timer

    t = Timer()
    t0 = time.perf_counter()
    with t("outer"):
        time.sleep(0.02)
        with t("inner"):
            time.sleep(0.03)
        time.sleep(0.01)
    wall = time.perf_counter() - t0
    assert abs(sum(t.seconds.values()) - wall) < 0.005
    assert 0.03 <= t.seconds["inner"] < 0.045          # its own sleep only
    assert 0.03 <= t.seconds["outer"] < 0.045          # 0.02 + 0.01, the inner stage excluded


def test_a_rigidly_moving_mesh_is_not_retried():
    """One rigid motion: one cluster, and no second segmentation at the retry threshold."""
    from scipy.spatial.transform import Rotation

    from rigidseg.datasets.synthetic import two_boxes

    V, F, _ = two_boxes()
    frames = np.stack([Rotation.from_rotvec([0.0, 0.1 * k, 0.05 * k]).apply(V[0]) + [0.02 * k, 0, 0]
                       for k in range(len(V))])
    seg = rigidseg.segment(frames, faces=F, mode="global")
    assert seg.num_clusters[0] == 1
    assert not [e for e in seg.events if e["type"] == "retry"]


def test_retry_follows_the_frame_loop_not_the_whole_sequence_stage(monkeypatch):
    """An eigengap threshold no window reaches: the frame loop splits nothing, and the
    whole-sequence stage's splits (a partial answer: here with 2-motion k-means' cuts
    alone) do not stop the retry."""
    from rigidseg.dynamic import stages

    monkeypatch.setattr(stages, "SpectralCuts", lambda *args, **kwargs: None)
    fig = articulated_figure(num_vertices=1500, num_frames=12)
    kw = dict(faces=fig.faces, mode="global", eigengap_threshold=1e6)
    stage_only = rigidseg.segment(fig.vertices, retry_eigengap_threshold=0.0, **kw)
    assert 1 < stage_only.num_clusters[0] < np.unique(fig.parts).size
    assert not [e for e in stage_only.events if e["type"] == "split" and e.get("reason") != "sequence"]
    seg = rigidseg.segment(fig.vertices, retry_eigengap_threshold=3.0, **kw)
    assert seg.events[0]["type"] == "retry"
    assert seg.num_clusters[0] == np.unique(fig.parts).size
    assert frame_assignment_error(seg.labels[0].astype(np.int64), fig.parts) == 0.0


def test_whole_sequence_stage_takes_one_cluster_apart():
    """A smooth figure left whole by the frame loop (an eigengap threshold no window
    reaches, no retry): the split test alone finds its ten parts."""
    fig = articulated_figure(num_vertices=1500, num_frames=12, blend=0.05)
    seg = rigidseg.segment(fig.vertices, faces=fig.faces, mode="global", eigengap_threshold=1e6,
                           retry_eigengap_threshold=0.0)
    assert seg.num_clusters[0] == np.unique(fig.parts).size
    assert frame_assignment_error(seg.labels[0].astype(np.int64), fig.parts) <= 0.01


def _with_islands(V, F, count, seed=0):
    """``count`` tiny triangles apart from the mesh (a mesher's sliver islands), each near
    one vertex and moving with its triangle; also returns those vertices."""
    rng = np.random.default_rng(seed)
    n = V.shape[1]
    sources = rng.choice(n, size=count, replace=False)
    extra, tris = [], []
    for i, v in enumerate(sources):
        corners = F[(F == v).any(axis=1)][0]
        extra.append(0.98 * V[:, v, None, :] + 0.02 * V[:, corners, :])
        tris.append(n + 3 * i + np.arange(3))
    return np.concatenate([V] + extra, axis=1), np.concatenate([F, np.array(tris)]), sources


def _same_partition(a, b):
    pairs = np.unique(np.stack([a, b]), axis=1)
    return pairs.shape[1] == np.unique(a).size == np.unique(b).size


@pytest.mark.parametrize("mode", ["global", "time-varying"])
def test_sliver_islands_change_nothing_and_join_their_part(mode):
    """A soft figure with more sliver islands than parts: the islands are under the
    minimum cluster size and apart from the mesh, so the figure's parts are the same
    as without them (the same retries, no fit disturbed), and
    each island joins the part of the vertex it lies at."""
    fig = articulated_figure(num_vertices=1200, num_frames=12, blend=0.3, seed=1)
    V, F = fig.vertices, fig.faces
    n = V.shape[1]
    plain = rigidseg.segment(V, faces=F, mode=mode)
    Vi, Fi, sources = _with_islands(V, F, 16)
    seg = rigidseg.segment(Vi, faces=Fi, mode=mode)
    def retries(s):
        return [e for e in s.events if e["type"] == "retry"]

    assert retries(seg) == retries(plain)
    assert np.unique(plain.labels[0]).size > 1
    for with_islands, without in zip(seg.labels, plain.labels):
        assert _same_partition(with_islands[:n], without)
    islands = seg.labels[0][n:].reshape(-1, 3)
    assert (islands == seg.labels[0][sources][:, None]).mean() >= 0.9


def test_recheck_frames_expires_a_confirmation(figure, monkeypatch):
    """A cluster left whole is tried again ``recheck_frames`` frames later even when its
    residual did not grow; without it, only when it grows."""
    from rigidseg.dynamic import clustering

    attempts = []

    def never_split(ctx, mask, params, *args, **kw):          # leaves every cluster whole
        attempts.append(ctx.frame)
        vertices = np.flatnonzero(mask)
        return {"num_pieces": 1, "labels": np.zeros(len(vertices), dtype=np.int64)}, vertices

    monkeypatch.setattr(clustering, "spectral_split", never_split)
    runs = {}
    for every in (0, 3):
        attempts.clear()
        rigidseg.segment(figure.vertices, faces=figure.faces, mode="global", recheck_frames=every,
                         recheck_growth=1e6, retry_eigengap_threshold=0.0)
        runs[every] = list(attempts)
    # growth 1e6: the residual never "grows", so the confirmation alone decides
    assert len(runs[0]) == 1
    frames = runs[3]
    assert frames[0] == runs[0][0] and len(frames) > 2
    assert all(b - a == 3 for a, b in zip(frames, frames[1:]))


@pytest.mark.parametrize("sigma", [0.05])
def test_vertex_noise_that_hides_the_parts_from_one_ring_fits_is_retried_with_wider_fits(sigma):
    """Independent noise of 5% of a mean edge on every vertex compresses every window's
    eigengap; the retry with wider per-vertex fits finds the figure's parts again."""
    from rigidseg.datasets.remesh import mean_edge_length

    fig = articulated_figure(num_vertices=1500, num_frames=12)
    edge = mean_edge_length(fig.vertices[0], fig.faces)
    V = fig.vertices + sigma * edge * np.random.default_rng(0).standard_normal(fig.vertices.shape)
    seg = rigidseg.segment(V, faces=fig.faces, mode="global")
    retries = [e for e in seg.events if e["type"] == "retry"]
    assert retries and retries[0]["fit_rings"] > 1
    assert seg.num_clusters[0] == len(np.unique(fig.parts))
    assert frame_assignment_error(np.asarray(seg.labels[0], dtype=np.int64), fig.parts) < 0.01
    assert_clusters_connected(np.asarray(seg.labels[0]), fig.faces)
    assert seg.params.fit_rings == 1  # the result reports the parameters it was asked for
    # without the retry the one-ring fits find a fraction of the parts
    off = rigidseg.segment(V, faces=fig.faces, mode="global", retry_eigengap_threshold=0)
    assert off.num_clusters[0] < len(np.unique(fig.parts)) // 2
