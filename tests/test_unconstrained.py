"""Unconstrained mesh sequences end to end: chaining, label transfer with stable
ids, topology changes, executors (Dask), the command line (--sequence auto, --matches,
--displacements) and segmentation quality on re-meshed sequences with carried truth."""
import json
import subprocess
import sys

import numpy as np
import pytest

import rigidseg
from rigidseg import _core
from rigidseg.unconstrained import matching
from rigidseg.datasets import remesh
from rigidseg.dynamic.clustering import ClusterState
from rigidseg.errors import InputError
from rigidseg.evaluation import frame_assignment_error
from rigidseg.params import AUTO
from rigidseg.datasets.synthetic import articulated_figure
from rigidseg.unconstrained.transfer import carry_labels

from meshes import assert_connected


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "rigidseg.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=600)


def rotation(angle, axis):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def figure_sequence():
    """The procedural figure (10 rigid parts), every frame re-triangulated on its own at
    0.8-1.25x the vertex count, with the truth carried through: labels and the true
    displacements towards the next frame."""
    fig = articulated_figure(num_vertices=1500, num_frames=12, seed=3)
    frames = []
    for k, v in enumerate(fig.vertices):
        n = int(np.random.default_rng([1, k]).uniform(0.8, 1.25) * len(v))
        frames.append(remesh.retriangulate(v, fig.faces, n, seed=k, oversample=3))
    truth = [remesh.carry_labels(fr, fig.parts, fig.faces) for fr in frames]
    disp = [remesh.true_positions(frames[k], fig.vertices[k + 1], fig.faces) - frames[k].vertices
            for k in range(len(frames) - 1)]
    return {"fig": fig, "frames": frames, "seq": [(fr.vertices, fr.faces) for fr in frames],
            "truth": truth, "disp": disp}


@pytest.fixture(scope="module")
def small_folder(figure_sequence, tmp_path_factory):
    """Six re-meshed frames as PLY files (a folder with per-frame connectivity)."""
    folder = tmp_path_factory.mktemp("unconstrained")
    fig = figure_sequence["fig"]
    remesh.save_remeshed(folder, figure_sequence["frames"][:6], fig.faces)
    return folder


# --------------------------------------------------------------------------- chaining
def test_chain_on_a_dynamic_mesh_matched_to_itself_is_exact():
    from test_register import ellipsoid

    v, f = ellipsoid(8, 16)
    frames = [v * (1 + 0.1 * k) + [0.05 * k ** 2, 0, 0] for k in range(5)]  # non-rigid
    pairs = [matching.PairMatch(frames[k + 1], np.arange(len(v)), np.arange(len(v)), frames[k])
             for k in range(4)]
    out = matching.window_positions(frames, pairs, 0, 5)
    assert out.shape == (4, len(v), 3)
    for j in range(4):
        np.testing.assert_allclose(out[j], frames[j + 1], atol=1e-9)


def test_chain_reproduces_a_rigid_motion_across_retriangulated_frames():
    """Exact displacements of a rigid motion, frames re-triangulated independently: the
    chained positions stay on the true trajectory (linear precision of the transport)."""
    from test_register import ellipsoid

    v, f = ellipsoid(16, 32)
    moves = [(rotation(0.12 * k, [0.2, 0.5, 1.0]), np.array([0.04, -0.02, 0.03]) * k) for k in range(5)]
    frames = [remesh.retriangulate(v, f, 500 + 40 * k, seed=k, oversample=3) for k in range(5)]
    placed = [fr.vertices @ R.T + t for fr, (R, t) in zip(frames, moves)]
    pairs = []
    for k in range(4):
        true_next = remesh.true_positions(frames[k], v, f) @ moves[k + 1][0].T + moves[k + 1][1]
        pairs.append(matching.PairMatch(true_next, *_maps(true_next, placed[k + 1]), placed[k]))
    out = matching.window_positions(placed, pairs, 0, 5)
    edge = remesh.mean_edge_length(placed[0], frames[0].faces)
    for j in range(4):
        truth = remesh.true_positions(frames[0], v, f) @ moves[j + 1][0].T + moves[j + 1][1]
        err = np.linalg.norm(out[j] - truth, axis=1) / edge
        assert np.median(err) < 0.02 and err.max() < 0.3, (j, np.median(err), err.max())


def _maps(registered, nxt):
    fwd, _, bwd, _ = _core.vertex_maps(np.ascontiguousarray(registered), np.ascontiguousarray(nxt))
    return fwd, bwd


# --------------------------------------------------------------------------- transfer
def test_carry_labels_keeps_ids_and_splits_on_two_components():
    edges = np.array([[0, 1], [1, 2], [3, 4], [4, 5]], dtype=np.int64)
    state = ClusterState(labels=np.array([7, 7, 7, 3], dtype=np.int64), next_id=10, confirmed={7: 0.2, 3: 0.1})
    scatter = np.array([0, 4, 5, 2], dtype=np.int64)   # cluster 7 lands on both components
    gather = np.array([0, 0, 3, 1, 1, 2], dtype=np.int64)
    on_edge = np.ones(6, dtype=bool)
    carry_labels(state, scatter, gather, edges, on_edge, min_vertices=1, frame=1, key="f1")
    assert list(state.labels) == [10, 10, 3, 7, 7, 7]
    assert state.next_id == 11
    split = [e for e in state.events if e["type"] == "split"]
    assert split == [{"frame": 1, "key": "f1", "type": "split", "reason": "transfer", "cluster": 7,
                      "into": [7, 10], "sizes": [3, 2]}]
    assert 7 not in state.confirmed and state.confirmed[3] == 0.1


def test_carry_labels_small_split_piece_rejoins_its_neighbour():
    # destination: one path 0-1-2-3-4 (component A) and a path 5-6-7 (component B)
    edges = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [5, 6], [6, 7]], dtype=np.int64)
    state = ClusterState(labels=np.array([1, 1, 1, 1, 2, 2, 2, 2], dtype=np.int64), next_id=3)
    scatter = np.array([5, 6, 7, 0, 1, 2, 3, 4], dtype=np.int64)  # cluster 1 bleeds onto vertex 0
    gather = np.array([3, 4, 5, 6, 7, 0, 1, 2], dtype=np.int64)
    carry_labels(state, scatter, gather, edges, np.ones(8, bool), min_vertices=2, frame=1, key="f1")
    assert list(state.labels) == [2, 2, 2, 2, 2, 1, 1, 1]
    assert state.next_id == 3 and not [e for e in state.events if e["type"] == "split"]


# --------------------------------------------------------------------------- quality
def test_tracked_points_take_the_skinning_assignment_by_default(figure_sequence):
    """``sequence_assign="auto"`` is the skinning assignment on tracked points, as on
    dynamic meshes; "rigid" can still be asked for."""
    s = figure_sequence
    run = {a: rigidseg.segment(s["seq"], mode="global", displacements=s["disp"], sequence_assign=a).labels
           for a in ("auto", "rigid", "skinning")}
    for a, b in zip(run["auto"], run["skinning"]):
        np.testing.assert_array_equal(a, b)
    assert any((a != b).any() for a, b in zip(run["skinning"], run["rigid"]))


@pytest.mark.parametrize("mode", ["time-varying", "global"])
@pytest.mark.parametrize("method", ["track", "transfer"])
def test_figure_with_true_correspondences_reaches_fae_under_10_percent(figure_sequence, mode, method):
    """The unconstrained figure with the correspondences carried through the re-meshing
    (external motion, ``displacements=``): tracking (or the paper's chaining, transfer
    and global map-back). Global labels are scored against the parts. A time-varying
    segmentation merges parts that do not move against each other in a window (the
    figure as a dynamic mesh does so in frames 8-9: 6.6% against the parts), so it is
    scored against the dynamic mesh's time-varying labels carried through the re-meshing
    (as horse-gallop is in bench/bench_unconstrained.py)."""
    s = figure_sequence
    # exact motion adds up no error along the chain: nothing for the template to correct
    seg = rigidseg.segment(s["seq"], mode=mode, displacements=s["disp"], unconstrained_method=method,
                           unconstrained_tracking="chain")
    assert seg.sequence == "unconstrained" and len(seg) == len(s["seq"])
    if mode == "global":
        reference = s["truth"]
    else:
        fig = s["fig"]
        dyn = rigidseg.segment(fig.vertices, faces=fig.faces, mode=mode,
                               eigengap_threshold=AUTO["tracked"]["eigengap_threshold"])
        reference = [remesh.carry_labels(fr, dyn.labels[k], fig.faces) for k, fr in enumerate(s["frames"])]
    fae = [frame_assignment_error(l, t) for l, t in zip(seg.labels, reference)]
    assert max(fae) < 0.10, f"FAE per frame {np.round(fae, 3)}"
    for labels, (v, f) in zip(seg.labels, s["seq"]):
        assert labels.shape == (len(v),)
        assert_connected(labels, f)
    # motions towards the next frame: one per cluster present, last frame none
    for k, m in enumerate(seg.motions):
        assert np.array_equal(m.cluster_ids, np.unique(seg.labels[k][seg.labels[k] >= 0]))
        assert (m.to_next is None) == (k == len(seg) - 1)
    assert np.median(seg.motions[0].residual) < 0.05
    if mode == "global":
        # transforms from frame 0 move each part-sized cluster of frame 0 to where its
        # vertices truly are in the last frame (blend slivers at the joints, about 1.5%
        # of the vertices, follow no rigid motion and are left out)
        fig, last = s["fig"], len(s["seq"]) - 1
        assert seg.global_transforms.shape == (len(seg.global_cluster_ids), len(seg), 4, 4)
        v0 = s["frames"][0].vertices
        true_last = remesh.true_positions(s["frames"][0], fig.vertices[last], fig.faces)
        edge = np.linalg.norm(fig.vertices[0][fig.faces[:, 0]] - fig.vertices[0][fig.faces[:, 1]], axis=1).mean()
        for c, T in zip(seg.global_cluster_ids, seg.global_transforms):
            members = seg.labels[0] == c
            if not np.isfinite(T[last]).all() or members.sum() < 0.03 * len(v0):
                continue
            moved = v0[members] @ T[last, :3, :3].T + T[last, :3, 3]
            assert np.median(np.linalg.norm(moved - true_last[members], axis=1)) < 0.5 * edge


def test_laying_the_template_removes_most_of_a_drift(figure_sequence):
    """``unconstrained_tracking = "template"``: frame 0's mesh laid onto frame k from
    positions drifted by a smooth field of one mean edge (what chaining adds up) lands
    nearer the true positions, and from the true positions stays within half an edge.
    Measured: 0.52-0.69 edges from the drift, 0.17-0.35 from the truth."""
    from rigidseg.unconstrained.matching import MatchOptions
    from rigidseg.unconstrained.tracked import lay_template, template_options

    s, rng = figure_sequence, np.random.default_rng(0)
    f0, fig = s["frames"][0], s["fig"]
    x = f0.vertices
    edge = np.linalg.norm(x[f0.faces[:, 0]] - x[f0.faces[:, 1]], axis=1).mean()
    options = template_options(MatchOptions())
    assert list(options.patch_radii) == [MatchOptions().patch_radii[-1]]
    for k in (3, 6, 11):
        true = remesh.true_positions(f0, fig.vertices[k], fig.faces)
        field = sum(np.exp(-np.sum((x - x[rng.integers(len(x))]) ** 2, axis=1) / 0.5)[:, None] * rng.normal(size=3)
                    for _ in range(4))
        field *= edge / np.linalg.norm(field, axis=1).mean()
        target = s["frames"][k]
        laid = lay_template(x, f0.faces, target.vertices, target.faces, true + field, options)
        assert np.linalg.norm(laid - true, axis=1).mean() < 0.8 * edge
        laid = lay_template(x, f0.faces, target.vertices, target.faces, true, options)
        assert np.linalg.norm(laid - true, axis=1).mean() < 0.5 * edge


@pytest.fixture(scope="module")
def registered_global(figure_sequence):
    return rigidseg.segment(figure_sequence["seq"], mode="global")


def test_figure_registered_is_connected_and_finds_the_parts(figure_sequence, registered_global):
    """With the registration (default parameters). Measured on this fixture: 10 clusters
    and FAE 0.07 mean, 0.08 worst (``transfer``, the paper's loop: 13 clusters, 0.26 /
    0.28); the registration smooths the motion across the joints."""
    s, seg = figure_sequence, registered_global
    for labels, (v, f) in zip(seg.labels, s["seq"]):
        assert_connected(labels, f)
    fae = [frame_assignment_error(l, t) for l, t in zip(seg.labels, s["truth"])]
    assert max(fae) < 0.6 and min(seg.num_clusters) >= 4, (np.round(fae, 3), seg.num_clusters)


def test_figure_registered_reaches_fae_under_10_percent(figure_sequence, registered_global):
    """With the registration and the default parameters (the surface refinement,
    ``unconstrained_boundaries = "surface"``), the re-meshed figure's parts within 10% FAE
    in every frame."""
    fae = [frame_assignment_error(l, t) for l, t in zip(registered_global.labels, figure_sequence["truth"])]
    assert max(fae) < 0.10


def _tracked_against_dynamic(mode, rings):
    """A dynamic mesh given its own displacements, segmented as unconstrained (``track``,
    tracked boundaries) and as a dynamic mesh with the parameters the tracked points get
    (``rings``: ``fit_rings``, which the tracked fits must use); the two label sequences
    must be equal."""
    fig = articulated_figure(num_vertices=1200, num_frames=10, seed=5)
    V, F = fig.vertices, fig.faces
    p = rigidseg.Params(mode=mode, **({"fit_rings": rings} if rings else {}))
    dyn = rigidseg.segment(V, faces=F, params=p.resolve("tracked"))
    disp = list(V[1:] - V[:-1])
    unc = rigidseg.segment(V, faces=F, mode=mode, displacements=disp, unconstrained_boundaries="tracked",
                           fit_rings=p.fit_rings, unconstrained_tracking="chain")
    assert unc.sequence == "unconstrained" and unc.params.unconstrained_method == "track"
    for a, b in zip(dyn.labels, unc.labels):
        assert np.array_equal(a, b)
    return V, F, disp, dyn, unc, p


@pytest.mark.parametrize("mode", ["time-varying", "global"])
def test_tracked_dynamic_mesh_with_exact_displacements_is_the_dynamic_result(mode):
    """``track``: the tracked points of a dynamic mesh given its own displacements are its
    vertices (the transport reproduces a vertex's displacement exactly), so the labels are
    the dynamic pipeline's, to the vertex, on the tracked boundaries. The surface
    refinement (default) may move a few joint vertices that both motions fit equally (3 of
    1200 here)."""
    V, F, disp, dyn, _, _ = _tracked_against_dynamic(mode, None)
    surface = rigidseg.segment(V, faces=F, mode=mode, displacements=disp, unconstrained_tracking="chain")
    assert surface.params.unconstrained_boundaries == "surface"
    for a, b in zip(dyn.labels, surface.labels):
        assert (a != b).mean() <= 0.01


def test_fit_rings_reach_the_tracked_fits():
    """2-ring fits on the tracked points: the labels are the dynamic pipeline's at 2 rings,
    and they differ from the one-ring labels (so the override is not ignored)."""
    V, F, _, _, unc, p = _tracked_against_dynamic("global", 2)
    # the one-ring run differs from it in the rings only
    one = rigidseg.segment(V, faces=F, params=p.replace(fit_rings=1).resolve("tracked"))
    assert any(not np.array_equal(a, b) for a, b in zip(one.labels, unc.labels))


def test_tracked_points_recheck_and_merge_unless_told_not_to():
    """``recheck_frames`` and ``sequence_merge_gain`` at None are off on dynamic meshes and
    on for the tracked points; explicit values are kept, 0 included."""
    auto = rigidseg.Params().resolve("tracked")
    assert (auto.recheck_frames, auto.sequence_merge_gain) == (AUTO["tracked"]["recheck_frames"],
                                                                AUTO["tracked"]["sequence_merge_gain"])
    off = rigidseg.Params(recheck_frames=0, sequence_merge_gain=0.0).resolve("tracked")
    assert (off.recheck_frames, off.sequence_merge_gain) == (0, 0.0)
    assert rigidseg.Params(sequence_merge_gain=2.0).resolve("tracked").sequence_merge_gain == 2.0
    # the window merges' soft test: on for dynamic meshes, off on the tracked points
    assert auto.window_merge_soft_ratio == AUTO["tracked"]["window_merge_soft_ratio"] == 0.0
    assert rigidseg.Params(window_merge_soft_ratio=3.0).resolve("tracked").window_merge_soft_ratio == 3.0


def test_transfer_dynamic_mesh_with_exact_displacements_matches_dynamic():
    fig = articulated_figure(num_vertices=1200, num_frames=10, seed=5)
    V, F = fig.vertices, fig.faces
    # the transfer loop is the paper's streaming one (time_varying_method="stream")
    dyn = rigidseg.segment(V, faces=F, mode="time-varying", time_varying_method="stream")
    unc = rigidseg.segment(V, faces=F, mode="time-varying", displacements=list(V[1:] - V[:-1]),
                           unconstrained_method="transfer", eigengap_threshold=3.0)
    assert unc.sequence == "unconstrained"
    for a, b in zip(dyn.labels, unc.labels):
        assert frame_assignment_error(b, a) < 0.02


# --------------------------------------------------------------------------- topology changes
def box_mesh(lo, hi, h):
    """Closed box surface on a grid of spacing about h, outward triangles."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    n = np.maximum(1, np.ceil((hi - lo) / h).astype(int))
    axes = [np.linspace(lo[i], hi[i], n[i] + 1) for i in range(3)]
    pts, tris = [], []
    for a in range(3):
        b, c = [i for i in range(3) if i != a]
        for side in (lo[a], hi[a]):
            U, W = np.meshgrid(axes[b], axes[c], indexing="ij")
            P = np.zeros(U.shape + (3,))
            P[..., a], P[..., b], P[..., c] = side, U, W
            base = sum(len(p) for p in pts)
            pts.append(P.reshape(-1, 3))
            nu, nw = U.shape
            idx = base + np.arange(nu * nw).reshape(nu, nw)
            q = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
            tris += [q[:, [0, 1, 2]], q[:, [0, 2, 3]]]
    P = np.concatenate(pts)
    T = np.concatenate(tris)
    _, first, inv = np.unique(np.round(P, 9), axis=0, return_index=True, return_inverse=True)
    V, T = P[first], inv.reshape(-1)[T]
    normal = np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]])
    flip = (normal * (V[T].mean(1) - (lo + hi) / 2)).sum(1) < 0
    T[flip] = T[flip][:, ::-1]
    return V, T


def fusing_boxes(num_frames=9, fused=4):
    """Two boxes that turn in opposite directions about their common axis, approach, touch
    face to face in frame ``fused`` (one mesh: the union's surface) and move apart again."""
    lo_a, hi_a = (-2.0, -0.5, -0.35), (0.0, 0.5, 0.35)
    lo_b, hi_b = (0.0, -0.5, -0.35), (2.0, 0.5, 0.35)
    frames, parts = [], []
    for k in range(num_frames):
        h = 0.12 * (0.9 + 0.1 * (k % 3))
        s = k - fused
        Ra, Rb = rotation(0.15 * s, [1, 0, 0]), rotation(-0.15 * s, [1, 0, 0])
        gap = 0.12 * abs(s)
        if k == fused:
            v, f = box_mesh((-2.0, -0.5, -0.35), (2.0, 0.5, 0.35), h)
            part = np.where(v[:, 0] < -1e-9, 0, np.where(v[:, 0] > 1e-9, 1, -1))
        else:
            va, fa = box_mesh(lo_a, hi_a, h)
            vb, fb = box_mesh(lo_b, hi_b, h)
            va = va @ Ra.T - [gap, 0, 0]
            vb = vb @ Rb.T + [gap, 0, 0]
            v, f = np.vstack([va, vb]), np.vstack([fa, fb + len(va)])
            part = np.r_[np.zeros(len(va), int), np.ones(len(vb), int)]
        frames.append((v, f))
        parts.append(part)
    return frames, parts


@pytest.mark.parametrize("fused", [4, 0])  # 0: the tracked frame itself is the fused one
@pytest.mark.parametrize("method", ["track", "transfer"])
@pytest.mark.parametrize("mode", ["time-varying", "global"])
def test_parts_that_fuse_and_separate_keep_two_clusters(mode, method, fused):
    frames, parts = fusing_boxes(fused=fused)
    seg = rigidseg.segment(frames, params=rigidseg.Params(mode=mode, sequence="unconstrained",
                                                          unconstrained_method=method))
    owner = {}
    for k, (labels, part) in enumerate(zip(seg.labels, parts)):
        assert_connected(labels, frames[k][1])
        for p in (0, 1):
            values, counts = np.unique(labels[part == p], return_counts=True)
            assert counts.max() >= 0.95 * counts.sum(), (k, p, values, counts)
            owner.setdefault(p, set()).add(int(values[np.argmax(counts)]))
        if k != fused:
            assert seg.num_clusters[k] == 2, (k, seg.num_clusters)
    # the same two ids before and after the contact, one per part
    assert len(owner[0]) == 1 and len(owner[1]) == 1 and owner[0] != owner[1], owner


# --------------------------------------------------------------------------- executors
@pytest.mark.parametrize("prediction", ["velocity", "none"])
def test_dask_local_cluster_gives_the_local_labels(figure_sequence, prediction):
    """Both registration schedules on a Dask executor: independent pairs, and the chain of
    predicted coarse stages driven by the futures' completion callbacks."""
    distributed = pytest.importorskip("distributed")
    seq = figure_sequence["seq"][:6]
    params = rigidseg.Params(sequence="unconstrained")
    options = matching.MatchOptions(prediction=prediction)
    local = rigidseg.segment(seq, params=params, match_options=options)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        remote = rigidseg.segment(seq, params=params, executor=client.get_executor(), match_options=options)
    for a, b in zip(local.labels, remote.labels):
        assert np.array_equal(a, b)
    assert local.events == remote.events


def test_matches_in_memory_give_the_registration_labels(figure_sequence):
    seq = figure_sequence["seq"][:6]
    pairs = matching.match_sequence(seq, matching.MatchOptions(threads=1))
    a = rigidseg.segment(seq, params=rigidseg.Params(mode="global", sequence="unconstrained"))
    b = rigidseg.segment(seq, mode="global", matches=pairs)
    for x, y in zip(a.labels, b.labels):
        assert np.array_equal(x, y)


@pytest.mark.parametrize("mode", ["time-varying", "global"])
def test_tracked_run_leaves_no_temporary_files(figure_sequence, tmp_path, monkeypatch, mode):
    """The tracked positions and per-frame records live in temporary files: gone after a
    run, and after a run that fails half-way (a wrong-shaped displacement at pair 3)."""
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    s = figure_sequence
    seg = rigidseg.segment(s["seq"][:6], mode=mode, displacements=s["disp"][:5])
    assert seg.params.unconstrained_method == "track" and len(seg) == 6
    assert list(tmp_path.iterdir()) == []
    bad = list(s["disp"][:5])
    bad[3] = bad[3][:10]
    with pytest.raises(InputError, match="disp_3 should have shape"):
        rigidseg.segment(s["seq"][:6], mode=mode, displacements=bad)
    assert list(tmp_path.iterdir()) == []


def test_bad_matching_input_is_a_one_line_error(figure_sequence):
    seq = figure_sequence["seq"][:4]
    disp = [v * 0 for v, _ in seq[:3]]
    dynamic = rigidseg.Params(sequence="dynamic", window=3)
    with pytest.raises(InputError, match="not both"):
        rigidseg.segment(seq, window=3, matches=[], displacements=disp)
    with pytest.raises(InputError, match="2 displacement arrays for 3 frame pairs"):
        rigidseg.segment(seq, window=3, displacements=disp[:2])
    with pytest.raises(InputError, match=r"disp_1 should have shape"):
        rigidseg.segment(seq, window=3, displacements=[disp[0], disp[0][:5], disp[2]])
    with pytest.raises(InputError, match="for unconstrained sequences"):
        rigidseg.segment(seq, params=dynamic, displacements=disp)
    bad = matching.match_sequence(seq, matching.MatchOptions(threads=1, iterations_per_level=1))
    bad[1] = matching.PairMatch(bad[1].registered, bad[1].forward + 10 ** 6, bad[1].backward)
    with pytest.raises(InputError, match=r"forward_1 must hold"):
        rigidseg.segment(seq, window=3, matches=bad)


# --------------------------------------------------------------------------- command line
def test_cli_auto_matches_and_displacements_round_trip(small_folder, tmp_path):
    auto = tmp_path / "auto"
    r = run_cli("segment", small_folder, "--out", auto, "--mode", "global", "--window", "3")
    assert r.returncode == 0, r.stderr
    summary = json.loads((auto / "summary.json").read_text())
    assert summary["sequence"] == "unconstrained"
    seq = rigidseg.load_sequence(str(small_folder))
    assert summary["num_vertices"] == [len(seq.read(k)[0]) for k in range(6)]

    m = tmp_path / "m"
    r = run_cli("match", small_folder, "--out", m)
    assert r.returncode == 0, r.stderr
    via_matches = tmp_path / "via_matches"
    r = run_cli("segment", small_folder, "--out", via_matches, "--mode", "global", "--window", "3",
                "--matches", m)
    assert r.returncode == 0, r.stderr

    pairs = matching.load_matches(m, seq)
    disp_file = tmp_path / "disp.npz"
    np.savez(disp_file, **{f"disp_{k}": p.displacements for k, p in enumerate(pairs)})
    via_disp = tmp_path / "via_disp"
    r = run_cli("segment", small_folder, "--out", via_disp, "--mode", "global", "--window", "3",
                "--displacements", disp_file)
    assert r.returncode == 0, r.stderr

    results = [rigidseg.Segmentation.load(p) for p in (auto, via_matches, via_disp)]
    for seg in results[1:]:
        assert seg.sequence == "unconstrained"
        for a, b in zip(results[0].labels, seg.labels):
            assert np.array_equal(a, b)
    for k, labels in enumerate(results[0].labels):
        assert_connected(labels, seq.read(k)[1])

    r = run_cli("segment", small_folder, "--out", tmp_path / "x", "--matches", tmp_path / "nowhere")
    assert r.returncode != 0 and "no such file" in r.stderr and "Traceback" not in r.stderr


def test_saved_truth_follows_the_vertices_the_reader_sees(figure_sequence, tmp_path):
    """truth.npz gives one source point (and label) per vertex that `rigidseg segment`
    will label: the reader keeps exactly the file's vertices, non-manifold ones included."""
    s = figure_sequence
    fig = s["fig"]
    remesh.save_remeshed(tmp_path, s["frames"], fig.faces, original_labels=fig.parts)
    truth = remesh.load_truth(tmp_path)
    grown = 0
    for k, fr in enumerate(s["frames"]):
        v, _ = rigidseg.read_mesh(tmp_path / f"frame_{k:04d}.ply")
        grown += len(v) > len(fr.vertices)
        assert truth[f"face_{k}"].shape == (len(v),) and truth[f"labels_{k}"].shape == (len(v),)
        # every vertex, duplicates included, sits on its recorded source point
        src = np.einsum("vi,vij->vj", truth[f"bary_{k}"], fig.vertices[k][fig.faces[truth[f"face_{k}"]]])
        assert np.abs(src - v).max() < 1e-6
    assert grown == 0  # no vertex is added on reading (OpenMesh duplicated non-manifold ones)


def test_cli_match_options_change_the_registration(small_folder, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert run_cli("match", small_folder, "--out", a, "--frames", "0:3").returncode == 0
    r = run_cli("match", small_folder, "--out", b, "--frames", "0:3", "--point-to-point-weight", "0.5")
    assert r.returncode == 0, r.stderr
    seq = rigidseg.load_sequence(str(small_folder), frames="0:3")
    pa, pb = matching.load_matches(a, seq), matching.load_matches(b, seq)
    assert not np.allclose(pa[0].registered, pb[0].registered)      # the option reached the C++ solver
    bad = run_cli("match", small_folder, "--out", tmp_path / "c", "--point-to-point-weight", "-1")
    assert bad.returncode == 2 and "point_to_point_weight" in bad.stderr and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and not (tmp_path / "c").exists()
    c = tmp_path / "r"
    assert run_cli("match", small_folder, "--out", c, "--frames", "0:3", "--robust-rigidity", "1").returncode == 0
    assert not np.allclose(pa[0].registered, matching.load_matches(c, seq)[0].registered)
    bad = run_cli("match", small_folder, "--out", tmp_path / "d", "--robust-rigidity", "-2")
    assert bad.returncode == 2 and "robust_rigidity" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    for prediction in ("none", "velocity"):  # the CLI's registrations are the library's
        out = tmp_path / f"p-{prediction}"
        assert run_cli("match", small_folder, "--out", out, "--frames", "0:3", "--prediction", prediction).returncode == 0
        lib = matching.match_sequence(seq, matching.MatchOptions(threads=1, prediction=prediction))
        for x, y in zip(matching.load_matches(out, seq), lib):
            np.testing.assert_array_equal(x.registered, y.registered)


def test_eigengap_threshold_governs_the_unconstrained_splits(figure_sequence):
    """Left at None, unconstrained input gets a lower threshold than a dynamic mesh (its
    registration noise compresses the spectrum); a value given applies to it."""
    s = figure_sequence
    p = rigidseg.Params(mode="global")
    assert p.resolve("tracked").eigengap_threshold < p.resolve("dynamic").eigengap_threshold
    auto = rigidseg.segment(s["seq"], params=p.replace(sequence_split_gain=0.0), displacements=s["disp"])
    assert auto.summary()["resolved_params"]["eigengap_threshold"] == AUTO["tracked"]["eigengap_threshold"]
    assert max(auto.num_clusters) >= 8
    # the whole-sequence split test off: it takes a whole figure apart on its own
    never = rigidseg.segment(s["seq"], params=p.replace(eigengap_threshold=1e9, sequence_split_gain=0.0),
                             displacements=s["disp"])
    assert max(never.num_clusters) == 1                       # no split passes an impossible gap
    assert never.summary()["resolved_params"]["eigengap_threshold"] == 1e9
    with pytest.raises(rigidseg.InputError, match="eigengap_threshold"):
        p.replace(eigengap_threshold=-1.0)
