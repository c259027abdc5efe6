"""The same motion gives the same parts: labels do not change with units, placement or
orientation (similarity transforms of the whole animation), in both modes, for dynamic
and unconstrained input, from the API and the command line.

The transforms are drawn by hypothesis (seeded: the same examples every run) over the
ranges users meet: uniform scales from 1e-6 to 1e6, translations up to 1e6 times the
model's extent, any rotation; the extreme corners are always among the examples.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import rigidseg
from rigidseg.datasets import remesh
from rigidseg.datasets.synthetic import articulated_figure

FIGURE = articulated_figure(num_vertices=800, num_frames=8)
#: a skinned character: the figure with linear-blend skin around every joint
SOFT = articulated_figure(num_vertices=900, num_frames=10, seed=3, blend=0.12)


def transform(vertices: np.ndarray, log_scale: float, shift_extents: float, rotation: np.ndarray,
              extent: float = None) -> np.ndarray:
    """The animation rotated, scaled by 10**log_scale and moved by shift_extents extents
    (of frame 0, unless given) along (1, -2, 3)/|.|, as an exporter in other units and
    placement would write it."""
    if extent is None:
        extent = float(np.ptp(vertices[0], axis=0).max())
    direction = np.array([1.0, -2.0, 3.0]) / np.sqrt(14.0)
    scale = 10.0 ** log_scale
    return (vertices @ rotation.T) * scale + shift_extents * extent * scale * direction


def partitions(seg) -> list:
    """Each frame's labels as a partition (renumbered in order of first appearance)."""
    out = []
    for labels in seg.labels:
        _, first, inverse = np.unique(np.asarray(labels), return_index=True, return_inverse=True)
        rank = np.argsort(np.argsort(first))
        out.append(rank[inverse])
    return out


def assert_same_parts(a, b) -> None:
    pa, pb = partitions(a), partitions(b)
    assert len(pa) == len(pb)
    for k, (x, y) in enumerate(zip(pa, pb)):
        assert np.array_equal(x, y), f"frame {k}: {int((x != y).sum())} of {x.size} vertices in other parts"


def assert_same_parts_up_to_ties(a, b, share: float = 0.005) -> None:
    """The same parts but where a decision is a tie at the input's precision: at most
    ``share`` of each frame's vertices in other parts (issue #18's allowance)."""
    assert list(a.num_clusters) == list(b.num_clusters)
    for k, (x, y) in enumerate(zip(partitions(a), partitions(b))):
        assert (x != y).mean() <= share, f"frame {k}: {int((x != y).sum())} of {x.size} vertices in other parts"


rotations = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda q: np.linalg.norm(q) > 0.1).map(lambda q: Rotation.from_quat(q).as_matrix())
IDENTITY = np.eye(3)
TILTED = Rotation.from_euler("xyz", [0.3, -1.1, 2.0]).as_matrix()


@pytest.fixture(scope="module")
def reference():
    cache = {}

    def get(figure, mode):
        key = (id(figure), mode)
        if key not in cache:
            cache[key] = rigidseg.segment(figure.vertices, faces=figure.faces, mode=mode)
        return cache[key]
    return get


@pytest.mark.parametrize("figure", [FIGURE, SOFT], ids=["rigid-figure", "skinned-figure"])
@pytest.mark.parametrize("mode", ["global", "time-varying"])
@settings(max_examples=4, deadline=None, derandomize=True)
@given(log_scale=st.floats(-6.0, 6.0), shift=st.floats(-1e6, 1e6), rotation=rotations)
@example(log_scale=-6.0, shift=0.0, rotation=IDENTITY)
@example(log_scale=6.0, shift=1e6, rotation=TILTED)
@example(log_scale=3.0, shift=-1e6, rotation=TILTED)
def test_dynamic_labels_do_not_depend_on_units_placement_or_orientation(reference, figure, mode, log_scale,
                                                                        shift, rotation):
    moved = transform(figure.vertices, log_scale, shift, rotation)
    assert_same_parts(rigidseg.segment(moved, faces=figure.faces, mode=mode), reference(figure, mode))


def test_figure_parts_are_found_so_invariance_is_not_trivial(reference):
    # one cluster everywhere would be invariant too: the reference must find the parts
    from rigidseg.evaluation import frame_assignment_error

    seg = reference(FIGURE, "global")
    assert seg.num_clusters[0] == 10
    assert frame_assignment_error(np.asarray(seg.labels[0]), FIGURE.parts) == 0.0
    assert reference(SOFT, "global").num_clusters[0] >= 8


def test_motions_come_back_in_the_input_units(reference):
    """Global transforms map frame 0 onto every frame in the caller's own coordinates."""
    moved = transform(FIGURE.vertices, 3.0, 1000.0, TILTED)
    seg = rigidseg.segment(moved, faces=FIGURE.faces, mode="global")
    labels = np.asarray(seg.labels[0])
    for i, cid in enumerate(seg.global_cluster_ids):
        members = labels == cid
        x0 = np.c_[moved[0][members], np.ones(members.sum())]
        predicted = x0 @ seg.global_transforms[i, -1].T
        err = np.abs(predicted[:, :3] - moved[-1][members]).max()
        assert err < 1e-9 * np.ptp(moved[0], axis=0).max()
    ref = reference(FIGURE, "global")
    scale = 10.0 ** 3.0
    for a, b in zip(seg.motions[:-1], ref.motions[:-1]):
        assert np.allclose(a.residual, b.residual * scale, rtol=1e-6, atol=1e-9 * scale)


@pytest.mark.parametrize("mode", ["global", "time-varying"])
def test_labels_under_measurement_noise_do_not_depend_on_units_placement_or_orientation(mode, monkeypatch):
    """Noisy input takes the whole-sequence split test above the estimated noise, and the
    retry's wider fits: the estimate, in the frames' own unit, must follow the transform,
    and so the labels. At x1e4 and 1e6 extents away the input itself is rounded at 1e-10
    of its extent, and a 4-ring fit's decision within that is a tie."""
    from rigidseg.dynamic import sequence

    edge = remesh.mean_edge_length(SOFT.vertices[0], SOFT.faces)
    noisy = SOFT.vertices + 0.05 * edge * np.random.default_rng(1).standard_normal(SOFT.vertices.shape)
    sigmas = []
    excess = sequence.noise_excess

    def recorded(cost, n, frames, sigma):
        sigmas.append(sigma)
        return excess(cost, n, frames, sigma)

    monkeypatch.setattr(sequence, "noise_excess", recorded)
    ref = rigidseg.segment(noisy, faces=SOFT.faces, mode=mode)
    assert sigmas and min(sigmas) > 0  # the noise was estimated and subtracted: the case this is about
    ref_sigma = sigmas[0]
    for log_scale, shift, rotation in [(-3.0, 1e3, TILTED), (4.0, -1e6, IDENTITY)]:
        sigmas.clear()
        moved = transform(noisy, log_scale, shift, rotation)
        assert_same_parts_up_to_ties(rigidseg.segment(moved, faces=SOFT.faces, mode=mode), ref)
        assert sigmas[0] == pytest.approx(ref_sigma, rel=1e-6)  # in the pipeline's frame-relative unit


@pytest.fixture(scope="module")
def remeshed_figure():
    """An unconstrained sequence: every frame of a small figure re-triangulated on its own."""
    fig = articulated_figure(num_vertices=600, num_frames=6, seed=1)
    frames = [remesh.retriangulate(v, fig.faces, 560 + 25 * k, seed=k, oversample=3)
              for k, v in enumerate(fig.vertices)]
    return [(fr.vertices, fr.faces) for fr in frames]


@pytest.mark.parametrize("mode", ["global", "time-varying"])
def test_unconstrained_labels_do_not_depend_on_units_placement_or_orientation(remeshed_figure, mode):
    ref = rigidseg.segment(remeshed_figure, mode=mode)
    assert max(ref.num_clusters) > 1
    for log_scale, shift, rotation in [(-3.0, 1e6, TILTED), (6.0, -20.0, IDENTITY)]:
        extent = float(np.ptp(remeshed_figure[0][0], axis=0).max())  # one transform for every frame
        moved = [(transform(v[None], log_scale, shift, rotation, extent)[0], f) for v, f in remeshed_figure]
        assert_same_parts(rigidseg.segment(moved, mode=mode), ref)


def degenerate_normals(vertices, faces) -> int:
    """Vertices whose summed face normal is at rounding level against their faces' edges."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    cross = np.cross(b - a, c - a)
    size = np.linalg.norm(b - a, axis=1) * np.linalg.norm(c - a, axis=1)
    total, scale = np.zeros_like(vertices), np.zeros(len(vertices))
    for i in range(3):
        np.add.at(total, faces[:, i], cross)
        np.add.at(scale, faces[:, i], size)
    used = scale > 0
    return int((np.linalg.norm(total, axis=1)[used] <= 1e-8 * scale[used]).sum())


def test_sliver_islands_do_not_break_unconstrained_invariance():
    """Re-meshed frames with sliver islands (``oversample``): a sliver's cross product is
    rounding noise, so its normal would flip with the units and move the surface stage's
    boundaries; such vertices have no normal."""
    fig = articulated_figure(num_vertices=800, num_frames=8, seed=1)
    frames = [remesh.retriangulate(v, fig.faces, 760 + 30 * k, seed=k, oversample=3)
              for k, v in enumerate(fig.vertices)]
    assert sum(degenerate_normals(fr.vertices, fr.faces) for fr in frames) > 0  # the case this is about
    source = [(fr.vertices, fr.faces) for fr in frames]
    ref = rigidseg.segment(source, mode="global")
    extent = float(np.ptp(frames[0].vertices, axis=0).max())
    moved = [(transform(v[None], 3.0, 0.0, IDENTITY, extent)[0], f) for v, f in source]
    assert_same_parts(rigidseg.segment(moved, mode="global"), ref)


def write_obj(path, vertices, faces) -> None:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in vertices.tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces.tolist()]
    path.write_text("\n".join(lines) + "\n")


def test_command_line_in_millimetres_far_away_gives_the_same_parts(tmp_path):
    results = []
    for name, frames in [("m", FIGURE.vertices), ("mm", transform(FIGURE.vertices, 3.0, 1e5, TILTED))]:
        folder = tmp_path / name
        folder.mkdir()
        for k, v in enumerate(frames):
            write_obj(folder / f"{k:03d}.obj", v, FIGURE.faces)
        out = tmp_path / f"{name}-result"
        subprocess.run([sys.executable, "-m", "rigidseg.cli", "segment", str(folder), "--out", str(out),
                        "--mode", "global", "--quiet"], check=True)
        results.append(rigidseg.Segmentation.load(out))
    assert_same_parts(results[0], results[1])
