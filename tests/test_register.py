"""Registration, kd-tree and matching. Seeded randomness, brute-force oracles."""
import numpy as np
import pytest

from rigidseg import _core
from rigidseg.unconstrained import matching
from rigidseg.datasets import remesh
from rigidseg.errors import InputError


def ellipsoid(n_u=24, n_v=48, phase=0.0, axes=(1.0, 0.6, 0.35)):
    verts = [[0, 0, 1], [0, 0, -1]]
    for i in range(n_u):
        th = np.pi * (i + 1) / (n_u + 1)
        for j in range(n_v):
            ph = 2 * np.pi * j / n_v + (phase * 0.5 if i % 2 else 0.0)
            verts.append([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    idx = lambda i, j: 2 + i * n_v + (j % n_v)  # noqa: E731
    faces = []
    for j in range(n_v):
        faces += [[0, idx(0, j), idx(0, j + 1)], [1, idx(n_u - 1, j + 1), idx(n_u - 1, j)]]
    for i in range(n_u - 1):
        for j in range(n_v):
            faces += [[idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)], [idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]]
    return np.array(verts) * np.array(axes), np.array(faces, dtype=np.int64)


def rotation(angle, axis):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def test_kdtree_matches_brute_force_and_owns_points():
    rng = np.random.default_rng(0)
    pts = rng.random((400, 3))
    q = rng.random((60, 3))
    tree = _core.KdTree(pts)
    expect = ((q[:, None] - pts[None]) ** 2).sum(-1)
    pts[:] = 0.0  # the tree holds a copy
    idx, d_sq = tree.nearest(q)
    assert idx.dtype == np.int64 and d_sq.dtype == np.float64
    np.testing.assert_array_equal(idx, expect.argmin(1))
    np.testing.assert_allclose(d_sq, expect.min(1), atol=1e-14)
    kidx, kd_sq = tree.k_nearest(q, 3)
    np.testing.assert_allclose(kd_sq, np.sort(expect, 1)[:, :3], atol=1e-14)
    with pytest.raises(ValueError, match="1 <= k"):
        tree.k_nearest(q, 401)


def test_rigidly_moved_retriangulated_mesh_registers_within_a_fraction_of_an_edge():
    vs, fs = ellipsoid()
    vt, ft = ellipsoid(22, 44, phase=1.0)
    r, t = rotation(0.15, [0, 0.3, 1]), np.array([0.05, 0.02, -0.03])
    vt = vt @ r.T + t
    truth = vs @ r.T + t
    m = matching.match_pair(vs, fs, vt, ft)
    edge = remesh.mean_edge_length(vs, fs)
    err = np.linalg.norm(m.registered - truth, axis=1) / edge
    assert np.median(err) < 0.3
    assert np.percentile(err, 90) < 0.5


def test_robust_rigidity_follows_an_articulation_closer():
    """Two glued boxes turning against each other: the quadratic rigidity term smooths
    the motion over the seam, the robust (Cauchy) one lets the patches on either side
    part (measured median error 0.64 -> 0.35 mean edge lengths at frame 3)."""
    from rigidseg.datasets.synthetic import two_boxes

    V, F, _ = two_boxes()
    edge = remesh.mean_edge_length(V[0], F)
    err = {}
    for rr in (0.0, 1.0):
        m = matching.match_pair(V[0], F, V[3], F, matching.MatchOptions(robust_rigidity=rr))
        err[rr] = np.median(np.linalg.norm(m.registered - V[3], axis=1)) / edge
    assert err[1.0] < 0.8 * err[0.0], err
    with pytest.raises(InputError, match="robust_rigidity"):
        matching.MatchOptions(robust_rigidity=-1.0).validate()


def test_registration_starts_from_initial_positions():
    """``initial`` (template tracking): a 115-degree turn that ICP from the rest pose
    cannot find is registered from a start 0.3 edge lengths off the truth."""
    vs, fs = ellipsoid()
    vt, ft = ellipsoid(22, 44, phase=1.0)
    r, t = rotation(2.0, [0.2, 1, 0.1]), np.array([0.3, -0.1, 0.2])
    vt = vt @ r.T + t
    truth = vs @ r.T + t
    edge = remesh.mean_edge_length(vs, fs)
    options = matching.MatchOptions().to_core()
    cold = _core.register_meshes(vs, fs, vt, ft, options)["registered"]
    warm = _core.register_meshes(vs, fs, vt, ft, options, truth + 0.3 * edge)["registered"]
    assert np.median(np.linalg.norm(cold - truth, axis=1)) > 2 * edge  # the rest pose is too far
    err = np.linalg.norm(warm - truth, axis=1) / edge
    assert np.median(err) < 0.2 and np.percentile(err, 90) < 0.3
    with pytest.raises(ValueError, match="initial positions"):
        _core.register_meshes(vs, fs, vt, ft, options, truth[:10])


def two_ellipsoids(a, b):
    v, f = ellipsoid(12, 24)
    return np.concatenate([v + a, v + b]), np.concatenate([f, f + len(v)])


def test_velocity_prediction_keeps_a_fast_part_in_its_own_place():
    """An ellipsoid moving 2.2 units per frame, past a still one: in the second pair the
    moving one starts right above the still one and, registered alone, is pulled onto it;
    the prediction from the first pair's motion puts it where it goes."""
    decoy = np.array([2.2, -0.8, 0.0])
    frames = [two_ellipsoids(np.array([2.2 * i, 0.0, 0.0]), decoy) for i in range(3)]

    def errors(prediction):
        ms = list(matching.iter_matches(frames, matching.MatchOptions(prediction=prediction)))
        return [np.linalg.norm(m.registered - frames[k + 1][0], axis=1) for k, m in enumerate(ms)], ms

    alone, _ = errors("none")
    chained, ms = errors("velocity")
    assert np.median(alone[1]) > 0.2  # the failure the prediction is for
    assert max(e.max() for e in chained) < 1e-2
    assert [m.used_prediction for m in ms] == [False, True]  # pair 0 has no prediction


def test_a_wrong_prediction_is_not_kept():
    vs, fs = ellipsoid(12, 24)
    vt, ft = ellipsoid(10, 20, phase=1.0)
    vt = vt @ rotation(0.2, [0, 0, 1]).T
    plain = matching.match_pair(vs, fs, vt, ft)
    wrong = matching.match_pair(vs, fs, vt, ft, predicted=vs + [3.0, 0.0, 0.0])
    assert not plain.used_prediction and not wrong.used_prediction
    np.testing.assert_array_equal(wrong.registered, plain.registered)
    good = matching.match_pair(vs, fs, vt, ft, predicted=plain.registered)
    assert good.used_prediction
    with pytest.raises(InputError, match=r"predicted positions .* shape \(290, 3\), got \(10, 3\)"):
        matching.match_pair(vs, fs, vt, ft, predicted=vs[:10])
    with pytest.raises(InputError, match="prediction must be one of"):
        matching.match_pair(vs, fs, vt, ft, matching.MatchOptions(prediction="linear"))


def test_a_registration_in_two_stages_computes_what_one_call_computes():
    """The chain's coarse stage (up to the first non-rigid level) continued by its fine
    stage from the coarse result equals one registration, with or without a prediction
    (up to rounding: the coarse result goes through the input's units on the way)."""
    import dataclasses

    from rigidseg.unconstrained.registration_chain import split_levels

    decoy = np.array([2.2, -0.8, 0.0])
    (vs, fs), (vt, ft) = two_ellipsoids(np.array([2.2, 0, 0]), decoy), two_ellipsoids(np.array([4.4, 0, 0]), decoy)
    vt = vt @ rotation(0.1, [0, 0, 1]).T
    opts = dataclasses.asdict(matching.MatchOptions(threads=1))
    coarse, fine = split_levels(opts["patch_radii"])
    for predicted in (None, vt):
        whole = matching._register_job(vs, fs, vt, ft, opts, predicted)
        first = matching._register_job(vs, fs, vt, ft, dict(opts, patch_radii=coarse), predicted, None, True)
        second = matching._register_job(vs, fs, vt, ft, dict(opts, patch_radii=fine), None, first["registered"])
        np.testing.assert_allclose(second["registered"], whole["registered"], rtol=0, atol=1e-12)
        # the same nearest registered vertex, or one as near (registered onto the decoy, the
        # two ellipsoids' copies of a vertex meet: an exact tie)
        near = [np.linalg.norm(r["registered"][r["backward"]] - vt, axis=1) for r in (second, whole)]
        np.testing.assert_allclose(near[0], near[1], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(first["backward"], _core.vertex_maps(first["registered"], vt)[2])
        assert first["used_prediction"] == whole["used_prediction"] == (predicted is not None)


def test_predicted_chain_passes_coarse_results_on_and_reports_errors():
    """The chain's bookkeeping with a stand-in job: each coarse stage gets the previous
    coarse result's displacement as its prediction, each fine stage its own coarse result
    as its start, and a failing stage raises at its pair (no hang)."""
    from concurrent.futures import ThreadPoolExecutor

    from rigidseg.unconstrained.registration_chain import PredictedChain, split_levels

    assert split_levels((0.0, 0.2, 0.1)) == ((0.0, 0.2), (0.1,))
    assert split_levels((0.1,)) == ((0.1,), ())
    assert split_levels((0.0,)) is None
    calls = []

    def job(sv, sf, tv, tf, options, predicted, initial, coarse_stage=False):
        stage = options["stage"]
        calls.append((stage, predicted is not None, initial is not None))
        if stage == "coarse" and float(sv[0, 0]) == 2.0:
            raise ValueError("frame 2 cannot be registered")
        start = predicted if predicted is not None else sv
        out = (initial if initial is not None else start) + (0.5 if stage == "coarse" else 0.25)
        return {"registered": out, "forward": None, "backward": np.arange(len(tv)), "seconds": 1.0,
                "used_prediction": predicted is not None}

    meshes = [(np.full((4, 3), float(i)), np.zeros((1, 3), dtype=np.int64)) for i in range(4)]
    with ThreadPoolExecutor(2) as ex:
        chain = PredictedChain(ex, job, {"stage": "coarse"}, {"stage": "fine"})
        for i, m in enumerate(meshes):
            chain.offer(i, m)
        first = chain.result(0)
        np.testing.assert_allclose(first["registered"], 0.75)  # 0 + coarse 0.5 + fine 0.25
        assert first["seconds"] == 2.0 and not first["used_prediction"]
        second = chain.result(1)
        # prediction for frame 1: its vertices (1) moved by pair 0's coarse displacement (0.5)
        np.testing.assert_allclose(second["registered"], 1.0 + 0.5 + 0.5 + 0.25)
        assert second["used_prediction"]
        with pytest.raises(ValueError, match="frame 2"):
            chain.result(2)
        chain.close()
    assert ("fine", False, True) in calls and ("coarse", True, False) in calls


def test_closing_a_chained_iteration_early_stops_the_chain():
    """A consumer that stops after one pair (an error, Ctrl-C) closes the generator: the
    chain submits nothing more, the local pool shuts down, and a new run works."""
    import threading

    vs, fs = ellipsoid(10, 20)
    frames = [(vs @ rotation(0.1 * k, [0, 0, 1]).T, fs) for k in range(6)]
    before = threading.active_count()
    it = matching.iter_matches(frames, matching.MatchOptions(threads=1))
    first = next(it)
    it.close()
    assert threading.active_count() <= before  # the pool's threads are gone
    again = matching.match_sequence(frames, matching.MatchOptions(threads=1))
    np.testing.assert_array_equal(again[0].registered, first.registered)
    assert len(again) == 5


def test_maps_are_complete_valid_indices():
    vs, fs = ellipsoid(12, 24)
    vt, ft = ellipsoid(10, 20, phase=1.0)
    m = matching.match_pair(vs, fs, vt * 1.01, ft)
    assert m.forward.shape == (len(vs),) and m.backward.shape == (len(vt),)
    assert m.forward.dtype == np.int64 and m.backward.dtype == np.int64
    assert m.forward.min() >= 0 and m.forward.max() < len(vt)
    assert m.backward.min() >= 0 and m.backward.max() < len(vs)
    assert m.displacements.shape == vs.shape


@pytest.fixture(scope="module")
def remeshed_figure_pair():
    """Two frames of the built-in figure, each re-triangulated on its own (irregular
    triangles, a few zero-area slivers, exactly tied path lengths on the subdivision grid
    the re-mesher samples): the input on which the registration used to amplify rounding."""
    from rigidseg.datasets.synthetic import articulated_figure

    fig = articulated_figure(num_vertices=600, num_frames=2, seed=1)
    frames = [remesh.retriangulate(v, fig.faces, 560 + 25 * k, seed=k, oversample=3)
              for k, v in enumerate(fig.vertices)]
    return [(fr.vertices, fr.faces) for fr in frames]


@pytest.mark.parametrize("transform", ["axes-permuted", "x1000-moved", "rotated", "x1e-6"])
def test_match_pair_is_similarity_equivariant_up_to_rounding(remeshed_figure_pair, transform):
    """An exact transform (axes permuted: only summation orders change) or one exact up to
    rounding gives the same registration and maps, to 1e-9 of the model's size (measured
    1e-15; 2.5e-4 to 1.2e-2 while hard thresholds and unit-dependent damping amplified
    rounding)."""
    from scipy.spatial.transform import Rotation

    (vs, fs), (vt, ft) = remeshed_figure_pair
    linear, shift = {
        "axes-permuted": (np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]]), np.zeros(3)),
        "x1000-moved": (1000.0 * np.eye(3), np.array([3e4, -1e4, 2e4])),
        "rotated": (Rotation.from_euler("xyz", [0.3, -1.1, 2.0]).as_matrix(), np.zeros(3)),
        "x1e-6": (1e-6 * np.eye(3), np.array([1e-5, 2e-5, -3e-5])),
    }[transform]
    size = np.linalg.norm(np.ptp(vs, axis=0))
    opts = matching.MatchOptions(threads=1)
    ref = matching.match_pair(vs, fs, vt, ft, opts)
    moved = matching.match_pair(vs @ linear.T + shift, fs, vt @ linear.T + shift, ft, opts)
    back = (moved.registered - shift) @ np.linalg.inv(linear).T
    assert np.abs(back - ref.registered).max() < 1e-9 * size
    np.testing.assert_array_equal(moved.forward, ref.forward)
    np.testing.assert_array_equal(moved.backward, ref.backward)


def test_match_pair_does_not_depend_on_the_thread_count(remeshed_figure_pair):
    (vs, fs), (vt, ft) = remeshed_figure_pair
    one = matching.match_pair(vs, fs, vt, ft, matching.MatchOptions(threads=1))
    two = matching.match_pair(vs, fs, vt, ft, matching.MatchOptions(threads=2))
    np.testing.assert_array_equal(one.registered, two.registered)  # bit for bit


def test_register_rejects_bad_input():
    vs, fs = ellipsoid(6, 12)
    with pytest.raises(InputError, match=r"shape \(V, 3\)"):
        matching.match_pair(vs[:, :2], fs, vs, fs)
    with pytest.raises(InputError, match="iterations_per_level"):
        matching.match_pair(vs, fs, vs, fs, matching.MatchOptions(iterations_per_level=0))


def test_matches_roundtrip_and_validation(tmp_path):
    vs, fs = ellipsoid(8, 16)
    frames = [(vs, fs), (vs + 0.01, fs), (vs + 0.02, fs)]
    ms = matching.match_sequence(frames)
    path = matching.save_matches(tmp_path, ms)
    with np.load(path) as z:
        assert {"registered_0", "forward_0", "backward_0", "registered_1"} <= set(z.files)
    back = matching.load_matches(tmp_path, frames)
    for a, b in zip(ms, back):
        np.testing.assert_array_equal(a.forward, b.forward)
        np.testing.assert_allclose(a.registered, b.registered)
    with pytest.raises(InputError, match="pairs for a sequence"):
        matching.load_matches(tmp_path, frames + [(vs, fs)])


def test_executor_gives_the_same_result_as_local():
    from concurrent.futures import ThreadPoolExecutor

    vs, fs = ellipsoid(8, 16)
    frames = [(vs @ rotation(0.05 * k, [0, 0, 1]).T, fs) for k in range(4)]
    local = matching.match_sequence(frames, matching.MatchOptions(threads=1))
    with ThreadPoolExecutor(2) as ex:
        other = list(matching.iter_matches(frames, matching.MatchOptions(threads=1), executor=ex))
    for a, b in zip(local, other):
        np.testing.assert_array_equal(a.forward, b.forward)
        np.testing.assert_allclose(a.registered, b.registered)


def test_chained_window_follows_a_rigid_motion():
    vs, fs = ellipsoid(16, 32)
    rs = [rotation(0.04 * k, [0.2, 0, 1]) for k in range(4)]
    frames = [vs @ r.T for r in rs]
    ms = matching.matches_from_displacements([(v, fs) for v in frames],
                                             [frames[k + 1] - frames[k] for k in range(3)])
    pos = matching.window_positions(frames, ms, 0, 4)
    assert pos.shape == (3, len(vs), 3)
    for j in range(3):
        np.testing.assert_allclose(pos[j], frames[j + 1], atol=1e-9)


def test_horse_remeshed_matching_error(shared_data):
    from rigidseg.datasets.skinning import read_obj

    files = sorted((shared_data / "horse-gallop").glob("*.obj"))
    v0, f = read_obj(files[10])
    v1, _ = read_obj(files[11])
    a = remesh.retriangulate(v0, f, int(1.1 * len(v0)), seed=1)
    b = remesh.retriangulate(v1, f, int(0.9 * len(v0)), seed=2)
    m = matching.match_pair(a.vertices, a.faces, b.vertices, b.faces)
    err = np.linalg.norm(m.registered - remesh.true_positions(a, v1, f), axis=1)
    err /= remesh.mean_edge_length(b.vertices, b.faces)
    assert np.median(err) <= 0.3
    assert np.percentile(err, 90) <= 1.0
