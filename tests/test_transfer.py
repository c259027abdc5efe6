"""Label transfer between frames and re-meshed sequences with truth."""
import numpy as np
import pytest

from rigidseg import _core
from rigidseg.datasets import remesh


def path_edges(n):
    return np.stack([np.arange(n - 1), np.arange(1, n)], 1).astype(np.int64)


def test_transfer_fills_with_the_backward_map_and_splits_on_two_components():
    edges = np.array([[0, 1], [1, 2], [3, 4], [4, 5]], dtype=np.int64)
    labels = np.array([0, 0, 0, 1], dtype=np.int64)
    scatter = np.array([0, 4, 5, 2], dtype=np.int64)   # label 0 lands on both components
    gather = np.array([0, 0, 3, 1, 1, 2], dtype=np.int64)
    r = _core.transfer_labels(labels, scatter, gather, edges)
    out = r["labels"]
    assert r["split"] == 1 and r["num_labels"] == 3
    assert list(out) == [2, 2, 1, 0, 0, 0]
    assert r["parent"][2] == 0
    assert r["gathered"] == 2
    pieces = _core.connected_pieces(out, edges)
    assert pieces.max() + 1 == r["num_labels"]  # every label connected


def test_transfer_absorbs_islands():
    labels = np.array([0, 0, 0, 0, 0, 1, 1, 1, 1, 0], dtype=np.int64)
    ident = np.arange(10, dtype=np.int64)
    r = _core.transfer_labels(labels, ident, ident, path_edges(10))
    assert r["labels"][9] == 1 and r["absorbed"] == 1 and r["num_labels"] == 2


def test_transfer_rejects_out_of_range_maps():
    with pytest.raises(ValueError, match=r"\[0, 3\)"):
        _core.transfer_labels(np.zeros(2, np.int64), np.array([0, 5]), np.zeros(3, np.int64), path_edges(3))


def test_retriangulate_carries_the_truth():
    from test_register import ellipsoid

    v, f = ellipsoid(10, 20)
    fr = remesh.retriangulate(v, f, 150, seed=3)
    assert abs(len(fr.vertices) - 150) < 15
    np.testing.assert_allclose(remesh.true_positions(fr, v, f), fr.vertices, atol=1e-12)
    np.testing.assert_allclose(fr.bary.sum(1), 1.0)
    assert fr.faces.min() >= 0 and fr.faces.max() < len(fr.vertices)
    moved = v * 2.0
    np.testing.assert_allclose(remesh.true_positions(fr, moved, f), fr.vertices * 2.0, atol=1e-12)
    other = remesh.retriangulate(v, f, 150, seed=4)
    assert not np.array_equal(other.faces, fr.faces)


def test_voxel_reconstruction_fuses_close_parts():
    pytest.importorskip("skimage")
    from test_register import ellipsoid

    a, fa = ellipsoid(10, 20, axes=(0.5, 0.5, 0.5))
    b = a + [1.05, 0, 0]  # 0.05 apart
    v = np.vstack([a, b])
    f = np.vstack([fa, fa + len(a)])
    fr = remesh.voxel_reconstruct(v, f, voxel_size=0.1, seed=0)
    from scipy.sparse.csgraph import connected_components
    from scipy.sparse import coo_matrix

    n = len(fr.vertices)
    g = coo_matrix((np.ones(fr.faces.size), (fr.faces.ravel(), np.roll(fr.faces, 1, 1).ravel())), shape=(n, n))
    assert connected_components(g, directed=False)[0] == 1   # fused
    err = np.linalg.norm(remesh.true_positions(fr, v, f) - fr.vertices, axis=1)
    assert np.median(err) < 0.1
