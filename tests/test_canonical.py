"""The canonical frame (rigidseg.canonical): the similarity every sequence is segmented in,
the surface measures it is built from, and the mapping of motions back to the input."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rigidseg.datasets import remesh
from rigidseg.canonical import CanonicalSequence, Similarity, moment_diagonal, surface_moments, vertex_masses
from rigidseg.errors import InputError
from rigidseg.io import load_sequence
from rigidseg.datasets.synthetic import articulated_figure, two_boxes


def box_surface(a=2.0, b=3.0, c=5.0):
    """A closed box surface of sides a, b, c centred at (1, 2, 3): (vertices, faces)."""
    v = np.array([[x, y, z] for x in (0, a) for y in (0, b) for z in (0, c)], dtype=float) + [1.0 - a / 2,
                                                                                               2.0 - b / 2,
                                                                                               3.0 - c / 2]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = [t for q in quads for t in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))]
    return v, np.array(f)


def test_surface_moments_are_exact_on_a_box():
    a, b, c = 2.0, 3.0, 5.0
    v, f = box_surface(a, b, c)
    area, centroid, radius = surface_moments(v, f)
    assert area == pytest.approx(2 * (a * b + b * c + a * c))
    assert np.allclose(centroid, [1.0, 2.0, 3.0])
    # second moment of the box's faces: face pairs at +-c/2 (area ab) etc.
    faces = [(a * b, (a * a + b * b) / 12 + c * c / 4), (b * c, (b * b + c * c) / 12 + a * a / 4),
             (a * c, (a * a + c * c) / 12 + b * b / 4)]
    expected = sum(2 * w * m for w, m in faces) / area
    assert radius ** 2 == pytest.approx(expected)


def test_surface_measures_do_not_depend_on_the_triangulation():
    fig = articulated_figure(num_vertices=1500, num_frames=2)
    v, f = fig.vertices[0], fig.faces
    copy = remesh.retriangulate(v, f, 3000, seed=4, oversample=2)
    a0, c0, r0 = surface_moments(v, f)
    a1, c1, r1 = surface_moments(copy.vertices, copy.faces)
    assert a1 == pytest.approx(a0, rel=0.05)  # the copy's triangles are chords: they cut the slab's edges
    assert np.linalg.norm(c1 - c0) < 0.01 * r0
    assert r1 == pytest.approx(r0, rel=0.01)
    assert vertex_masses(v, f).sum() == pytest.approx(a0)


def test_moment_diagonal_is_rotation_invariant_where_the_bounding_box_is_not():
    v, f = box_surface()
    R = Rotation.from_euler("xyz", [0.4, -0.7, 1.2]).as_matrix()
    turned = v @ R.T
    assert moment_diagonal(turned, f) == pytest.approx(moment_diagonal(v, f))
    assert np.linalg.norm(np.ptp(turned, axis=0)) != pytest.approx(np.linalg.norm(np.ptp(v, axis=0)))


def test_similarity_maps_frame_zero_to_unit_area_at_the_origin():
    v, f = box_surface()
    sim = Similarity.of_mesh(v * 1e4 + 5e7, f)
    w = sim.points(v * 1e4 + 5e7)
    area, centroid, _ = surface_moments(w, f)
    assert area == pytest.approx(1.0)
    assert np.abs(centroid).max() < 1e-9


def test_transforms_map_back_to_the_input_frame():
    rng = np.random.default_rng(0)
    sim = Similarity(center=np.array([10.0, -3.0, 7.0]), scale=250.0)
    R = Rotation.from_euler("xyz", [0.3, 0.2, -0.5]).as_matrix()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.1, -0.2, 0.3]
    x = rng.normal(size=(20, 3)) * 300 + 40
    in_canonical = (sim.points(x) @ R.T) + T[:3, 3]
    back = sim.transforms_to_input(T)
    moved = x @ back[:3, :3].T + back[:3, 3]
    assert np.allclose(sim.points(moved), in_canonical)
    assert np.allclose(sim.lengths_to_input(np.array([2.0])), [500.0])


def test_degenerate_surface_is_a_one_line_error():
    v = np.zeros((3, 3))
    with pytest.raises(InputError, match="zero area"):
        Similarity.of_mesh(v, np.array([[0, 1, 2]]), "frame.obj")


def test_canonical_sequence_reads_every_frame_through_frame_zeros_similarity():
    V, F, _ = two_boxes(num_frames=4)
    seq = CanonicalSequence(load_sequence(V * 3.0 + 100.0, faces=F))
    expected = seq.similarity.points(V * 3.0 + 100.0)
    for i in range(len(seq)):
        assert np.allclose(seq.read(i)[0], expected[i])
    assert [np.allclose(v, expected[i]) for i, (v, _) in enumerate(seq.iter_frames(prefetch=2))] == [True] * 4
