"""The vertex noise estimate (rigidseg.dynamic.noise) and the retry steps it gates."""
import numpy as np
import pytest

import rigidseg
from rigidseg.datasets.remesh import mean_edge_length
from rigidseg.datasets.synthetic import articulated_figure, soft_tube
from rigidseg.dynamic import retry
from rigidseg.dynamic.noise import vertex_noise


def _noisy(fig, sigma, seed=0):
    edge = mean_edge_length(fig.vertices[0], fig.faces)
    return fig.vertices + sigma * edge * np.random.default_rng(seed).standard_normal(fig.vertices.shape)


def _bending_tube():
    """An open tube bending into an arc of growing curvature: soft, no rigid part."""
    return soft_tube(num_frames=12, motion="bend", rings=40, around=24)


@pytest.mark.parametrize("sigma", [0.01, 0.05])
def test_added_noise_is_read_back_in_mean_edges(sigma):
    fig = articulated_figure(num_vertices=1500, num_frames=12)
    estimate = vertex_noise(rigidseg.load_sequence(_noisy(fig, sigma), faces=fig.faces))
    assert estimate == pytest.approx(sigma, rel=0.1)


def test_the_estimate_is_invariant_to_units_and_placement():
    fig = articulated_figure(num_vertices=1500, num_frames=12)
    V = _noisy(fig, 0.02)
    base = vertex_noise(rigidseg.load_sequence(V, faces=fig.faces))
    moved = vertex_noise(rigidseg.load_sequence(V * 1e3 + 1e4, faces=fig.faces))
    assert moved == pytest.approx(base, rel=1e-6)


def test_soft_deformation_without_noise_reads_as_little_noise():
    """The tube's one-ring fits leave a residual of their own (it bends), which grows with the
    frame gap: it is not read as noise."""
    V, F = _bending_tube()
    assert vertex_noise(rigidseg.load_sequence(V, faces=F)) < 0.1 * retry.NOISELESS
    noisy = V + 0.02 * mean_edge_length(V[0], F) * np.random.default_rng(1).standard_normal(V.shape)
    assert vertex_noise(rigidseg.load_sequence(noisy, faces=F)) == pytest.approx(0.02, rel=0.15)


def test_too_few_frames_to_tell_is_nan():
    fig = articulated_figure(num_vertices=500, num_frames=2)
    assert np.isnan(vertex_noise(rigidseg.load_sequence(fig.vertices, faces=fig.faces)))


def _count_runs(monkeypatch):
    """The fit_rings of each segmentation the retry starts (the first run is not counted)."""
    from rigidseg.dynamic import loop

    runs = []
    original = loop.segment_dynamic

    def counted(seq, params, progress, surface_refine=None, retry=False, noise=None):
        runs.append(params.fit_rings)
        return original(seq, params, progress, surface_refine, retry, noise)

    monkeypatch.setattr(loop, "segment_dynamic", counted)
    return runs


def test_a_soft_mesh_without_noise_is_not_retried_with_wider_fits(monkeypatch):
    V, F = _bending_tube()
    runs = _count_runs(monkeypatch)
    seg = rigidseg.segment(V, faces=F, mode="global", eigengap_threshold=1e9, retry_eigengap_threshold=1e9)
    assert seg.num_clusters[0] >= 1
    assert runs == [1]  # the retry threshold's run; no wider fits


@pytest.mark.parametrize("sigma, rings", [(0.02, [1, 2, 3]), (0.05, [1, 2, 3, 4])])
def test_a_noisy_mesh_in_which_nothing_splits_tries_fits_as_wide_as_its_noise_asks(monkeypatch, sigma, rings):
    # two rings more at least; at 0.05 mean edges a 3-ring fit still sees more noise than a
    # one-ring fit does at NOISELESS, so a fourth ring is tried
    V, F = _bending_tube()
    V = V + sigma * mean_edge_length(V[0], F) * np.random.default_rng(2).standard_normal(V.shape)
    runs = _count_runs(monkeypatch)
    rigidseg.segment(V, faces=F, mode="global", eigengap_threshold=1e9, retry_eigengap_threshold=1e9)
    assert runs == rings


def test_rings_to_average_is_the_fewest_whose_fit_sees_the_noise_free_level():
    assert retry.rings_to_average(retry.NOISELESS, 1) == 1
    assert retry.rings_to_average(0.5 * retry.NOISELESS, 2) == 2
    assert retry.rings_to_average(float("nan"), 1) == 1
    for base in (1, 2, 3):
        for noise in (0.007, 0.02, 0.05, 0.1):
            r = retry.rings_to_average(noise, base)
            wanted = retry.fit_spread(base) * noise / retry.NOISELESS
            assert retry.fit_spread(r) >= wanted or r == retry.MAX_RINGS
            assert retry.fit_spread(r - 1) < wanted  # the fewest
    assert [retry.rings_to_average(n, 1) for n in (0.01, 0.02, 0.05, 0.1)] == sorted(
        retry.rings_to_average(n, 1) for n in (0.01, 0.02, 0.05, 0.1))  # more noise, no fewer rings
    assert retry.rings_to_average(10.0, 1) == retry.MAX_RINGS


def test_the_noise_is_estimated_once_however_many_runs_the_retry_makes(monkeypatch):
    from rigidseg.dynamic import noise

    V, F = _bending_tube()
    V = V + 0.05 * mean_edge_length(V[0], F) * np.random.default_rng(2).standard_normal(V.shape)
    runs = _count_runs(monkeypatch)
    calls = []
    estimate = noise.vertex_noise
    monkeypatch.setattr(noise, "vertex_noise", lambda *a, **k: calls.append(1) or estimate(*a, **k))
    rigidseg.segment(V, faces=F, mode="global", eigengap_threshold=1e9, retry_eigengap_threshold=1e9)
    assert len(runs) == 4 and calls == [1]
