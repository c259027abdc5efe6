"""The real dynamic mesh horse-gallop (48 frames, 8,431 vertices), both modes."""
import numpy as np
import pytest

import rigidseg
from rigidseg import _core


@pytest.fixture(scope="module")
def horse(shared_data):
    path = shared_data / "horse-gallop"
    if not path.is_dir():
        pytest.fail(f"{path} is missing from RIGIDSEG_DATA", pytrace=False)
    seq = rigidseg.load_sequence(path)
    V = np.stack([seq.read(i)[0] for i in range(len(seq))])
    F = seq.read(0)[1]
    return seq, V, F


@pytest.fixture(scope="module")
def results(horse):
    seq, V, F = horse
    return {mode: rigidseg.segment(seq, mode=mode) for mode in ("global", "time-varying")}


def test_sequence_is_read_in_natural_order(horse):
    seq, V, F = horse
    assert len(seq) == 48 and V.shape == (48, 8431, 3) and seq.keys[:3] == ["0001", "0002", "0003"]


@pytest.mark.parametrize("mode", ["global", "time-varying"])
def test_every_cluster_connected_in_every_frame(horse, results, mode):
    _, V, F = horse
    edges = _core.mesh_edges(F, V.shape[1])
    for labels in results[mode].labels:
        pieces = _core.connected_pieces(labels.astype(np.int64), edges)
        for c in np.unique(labels):
            assert len(np.unique(pieces[labels == c])) == 1


def test_global_mode_same_labels_every_frame(results):
    seg = results["global"]
    assert all(np.array_equal(seg.labels[0], l) for l in seg.labels)


@pytest.mark.parametrize("mode", ["global", "time-varying"])
def test_cluster_count_plausible_for_a_horse(results, mode):
    counts = results[mode].num_clusters
    # legs (2 segments each), head, neck, tail, body: between 8 and 30
    assert 8 <= max(counts) <= 30, counts
    if mode == "global":
        assert 8 <= counts[0] <= 30


def test_same_seed_same_labels(horse, results):
    seq, _, _ = horse
    again = rigidseg.segment(seq, mode="time-varying")
    for a, b in zip(results["time-varying"].labels, again.labels):
        assert np.array_equal(a, b)
