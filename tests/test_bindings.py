"""The C++ kernels through the bindings: known answers, dtypes, shapes, errors."""
import numpy as np
import pytest

import rigidseg
from rigidseg import _core


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def test_fit_rigid_recovers_known_transform_to_1e9():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(25, 3)) + 100.0  # far from the origin
    for _ in range(5):
        R, t = random_rotation(rng), rng.normal(size=3) * 10
        T, rms, rank = _core.fit_rigid(P, P @ R.T + t)
        assert np.abs(T[:3, :3] - R).max() < 1e-9
        assert np.abs(T[:3, 3] - t).max() < 1e-9
        assert rms < 1e-9 and rank == 3


def test_fit_rigid_accepts_float32_and_fortran_input():
    rng = np.random.default_rng(1)
    P = np.asfortranarray(rng.normal(size=(10, 3)).astype(np.float32))
    T, rms, _ = _core.fit_rigid(P, P)
    assert np.allclose(T, np.eye(4), atol=1e-6)


def test_se3_log_exp_round_trip():
    rng = np.random.default_rng(2)
    for angle in [0.0, 1e-8, 0.3, 2.0, np.pi - 1e-7]:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        xi = np.concatenate([angle * axis, rng.normal(size=3)])
        T = _core.se3_exp(xi)
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        back = _core.se3_log(T)
        assert np.allclose(back, xi, atol=1e-7)


def test_identical_motions_give_finite_weights():
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    topo = _core.MeshTopology(faces, 4)
    targets = np.concatenate([V + 1.0, V + 2.0])  # a pure translation: every ring agrees
    for kind in ("log", "frobenius", "residual"):
        d = _core.window_edge_distances(topo, V, targets, topo.edges, kind, 1.0, True)
        assert d.shape == (6,) and np.all(d < 1e-20)
        w = _core.motion_weights(d, 1e-6)
        assert np.all(np.isfinite(w)) and np.all(w > 0)


def test_local_frame_removes_the_distance_to_origin_effect():
    """The same articulation far from the origin must give the same
    distances when translations are taken about the edge midpoint."""
    from rigidseg.datasets.synthetic import two_boxes

    V, F, _ = two_boxes(num_frames=3)
    topo = _core.MeshTopology(F, V.shape[1])
    far = V + np.array([1000.0, -500.0, 200.0])
    d_near = _core.window_edge_distances(topo, V[0], V[1:].reshape(-1, 3), topo.edges, "log", 2.4, True)
    d_far = _core.window_edge_distances(topo, far[0], far[1:].reshape(-1, 3), topo.edges, "log", 2.4, True)
    assert np.allclose(d_near, d_far, rtol=1e-6, atol=1e-9)
    d_world = _core.window_edge_distances(topo, far[0], far[1:].reshape(-1, 3), topo.edges, "log", 2.4, False)
    assert np.median(d_world[d_world > 1e-9]) > 100 * np.median(d_near[d_near > 1e-9])


def test_bad_shapes_and_indices_raise():
    with pytest.raises(ValueError, match="out of range"):
        _core.MeshTopology(np.array([[0, 1, 5]]), 3)
    topo = _core.MeshTopology(np.array([[0, 1, 2]]), 3)
    V = np.zeros((3, 3))
    with pytest.raises(ValueError, match="m \\* #V"):
        _core.window_edge_distances(topo, V, np.zeros((4, 3)), topo.edges)
    with pytest.raises(ValueError, match="distance must be"):
        _core.window_edge_distances(topo, V, V, topo.edges, "euclid")
    with pytest.raises(ValueError, match="eps must be positive"):
        _core.motion_weights(np.zeros(3), 0.0)


def test_outputs_are_owned_numpy_arrays():
    topo = _core.MeshTopology(np.array([[0, 1, 2], [0, 2, 3]]), 4)
    edges = np.asarray(topo.edges)
    assert edges.dtype == np.int64 and edges.shape == (5, 2)
    del topo
    assert edges.sum() > 0  # still valid after the topology is gone


def test_fit_rings_widen_the_fits_and_average_out_noise():
    from rigidseg.datasets.synthetic import two_boxes

    V, F, _ = two_boxes(num_frames=3)
    one = _core.MeshTopology(F, V.shape[1])
    three = _core.MeshTopology(F, V.shape[1], 3)
    assert one.fit_rings == 1 and three.fit_rings == 3
    assert np.all(three.degrees > one.degrees)
    assert np.array_equal(one.edges, three.edges)          # the graph itself is unchanged
    # a rigid motion plus noise: the wider fits disagree less across edges
    rng = np.random.default_rng(0)
    scale = np.linalg.norm(V[0][one.edges[:, 0]] - V[0][one.edges[:, 1]], axis=1).mean()
    noisy = V[0] + 0.5 + rng.normal(scale=0.1 * scale, size=V[0].shape)
    d1 = _core.window_edge_distances(one, V[0], noisy, one.edges, "log", 1.0, True)
    d3 = _core.window_edge_distances(three, V[0], noisy, three.edges, "log", 1.0, True)
    assert np.median(d3) < 0.5 * np.median(d1)
    with pytest.raises(ValueError):
        _core.MeshTopology(F, V.shape[1], 0)


def test_fit_rings_is_a_validated_parameter():
    p = rigidseg.Params()
    assert p.fit_rings == 1                                  # the paper's one-ring
    with pytest.raises(rigidseg.InputError, match="fit_rings"):
        p.replace(fit_rings=0)


def test_merged_cluster_moments_match_a_fresh_pass_over_the_merged_labels():
    # The window merges keep the clusters' moments across merges: every residual must be
    # the one a fresh pass over the merged labels gives, to the last bit.
    rng = np.random.default_rng(3)
    ref = rng.normal(size=(300, 3)) + 50.0
    targets = np.concatenate([ref @ random_rotation(rng).T + rng.normal(scale=0.05, size=ref.shape)
                              for _ in range(3)])
    labels = rng.integers(-1, 6, size=300)
    table = _core.MergingClusterMoments(ref, targets, labels, 6)
    pairs = np.array([[0, 1], [2, 2], [1, 4], [3, 5]], dtype=np.int64)
    assert np.array_equal(table.pair_residuals(pairs), _core.cluster_pair_residuals(ref, targets, labels, 6, pairs))
    table.merge(1, 4)
    merged = np.where(labels == 4, 1, labels)
    fresh = _core.cluster_pair_residuals(ref, targets, merged, 6, pairs)
    assert np.array_equal(table.pair_residuals(pairs)[:, :2], fresh[:, :2])
    assert np.all(fresh[:, 1] > 1e-6)  # the noise leaves a residual to compare
    group = np.where(np.isin(merged, [3, 5]), 3, merged)
    assert np.array_equal(table.group_residual([3, 5]),
                          _core.cluster_pair_residuals(ref, targets, group, 6, np.array([[3, 3]]))[:, 0])
    with pytest.raises(ValueError, match="slot"):
        table.merge(1, 9)


def test_dense_labels_are_ranks_of_the_ids_present():
    from rigidseg.dynamic.frame_state import dense_labels

    rng = np.random.default_rng(1)
    for top in (5, 1000, 10**9):  # small ids are counted, huge ones sorted: the same answer
        labels = rng.integers(-1, top, size=400)
        ids, dense = dense_labels(labels)
        want_ids, inverse = np.unique(labels[labels >= 0], return_inverse=True)
        assert np.array_equal(ids, want_ids)
        assert np.array_equal(dense[labels >= 0], inverse)
        assert np.all(dense[labels < 0] == -1)
