"""Boundary refinement against the frames' own surfaces (rigidseg.unconstrained.surface), used by
``unconstrained_boundaries = "surface"``: known parts recovered from a blurred tracking,
invariants (connected clusters, ids kept, never more clusters), determinism."""
import numpy as np
import pytest

import rigidseg
from rigidseg import _core
from rigidseg.datasets import remesh
from rigidseg.evaluation import frame_assignment_error
from rigidseg.unconstrained.surface import refine_on_surfaces, surface_frame
from rigidseg.datasets.synthetic import articulated_figure

from meshes import assert_connected


@pytest.fixture(scope="module")
def blurred():
    """A 10-part figure (rigid parts) in frame 0's mesh; every later frame re-triangulated
    on its own. The 'tracked' positions blur the motion across every joint, as a
    registration's rigidity term does: each vertex moves with the average of its
    neighbourhood (3 rings) of true motions."""
    fig = articulated_figure(num_vertices=1200, num_frames=8, seed=2)
    V, F = fig.vertices, fig.faces
    edges = _core.mesh_edges(F, V.shape[1])
    n = V.shape[1]
    from scipy.sparse import coo_matrix, identity
    a = coo_matrix((np.ones(2 * len(edges)), (np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]])),
                   shape=(n, n)).tocsr() + identity(n, format="csr")
    smooth = a @ a @ a
    smooth = smooth.multiply(1.0 / smooth.sum(axis=1)).tocsr()
    frames = [surface_frame(*_retriangulated(V[k], F, k), smooth @ V[k]) for k in range(1, len(V))]
    return {"fig": fig, "V0": V[0], "F": F, "frames": frames}


def _retriangulated(v, f, seed):
    fr = remesh.retriangulate(v, f, int(len(v) * 1.1), seed=seed, oversample=3)
    return fr.vertices, fr.faces


def _blurred_labels(blurred):
    """The parts with every boundary moved two rings into one side (what segmenting the
    blurred trajectories gives): the larger-id part takes its neighbours' boundary rings."""
    parts = blurred["fig"].parts.astype(np.int64)
    edges = _core.mesh_edges(blurred["F"], len(parts))
    lab = parts.copy()
    for _ in range(2):
        a, b = lab[edges[:, 0]], lab[edges[:, 1]]
        grow = np.where(a > b, edges[:, 1], edges[:, 0])[a != b]
        take = np.where(a > b, a, b)[a != b]
        lab[grow] = take
    return parts, lab


def test_surface_refinement_recovers_blurred_boundaries(blurred):
    parts, start = _blurred_labels(blurred)
    before = frame_assignment_error(start, parts)
    assert before > 0.1  # the fixture is a real test
    out = refine_on_surfaces(blurred["V0"], blurred["F"], start, blurred["frames"])
    after = frame_assignment_error(out, parts)
    assert after < 0.03 and after < before / 4, (before, after)
    assert_connected(out, blurred["F"])


def test_surface_refinement_keeps_ids_and_never_adds_clusters(blurred):
    parts, start = _blurred_labels(blurred)
    ids = start * 7 + 3  # any ids come back as given
    ids[:5] = -1         # and -1 is left alone
    out = refine_on_surfaces(blurred["V0"], blurred["F"], ids, blurred["frames"])
    assert np.all(out[:5] == -1)
    assert set(np.unique(out[5:])) <= set(np.unique(ids[5:]))
    again = refine_on_surfaces(blurred["V0"], blurred["F"], ids, blurred["frames"])
    assert np.array_equal(out, again)


def test_surface_refinement_absorbs_a_spurious_cut_of_a_rigid_part(blurred):
    """A rigid part cut in two (what registration noise does to the figure's torso): the
    two halves fit the surfaces equally, and the boundary moves until one half is gone
    or nearly so."""
    parts = blurred["fig"].parts.astype(np.int64)
    torso = np.bincount(parts).argmax()
    x = blurred["V0"][:, 0]
    lab = parts.copy()
    members = parts == torso
    lab[members & (x > np.median(x[members]))] = parts.max() + 1
    assert_connected(lab, blurred["F"])
    out = refine_on_surfaces(blurred["V0"], blurred["F"], lab, blurred["frames"])
    assert frame_assignment_error(out, parts) < frame_assignment_error(lab, parts)
    assert_connected(out, blurred["F"])


def test_surface_refinement_checks_label_shape(blurred):
    with pytest.raises(ValueError, match=r"labels must have shape \(\d+,\)"):
        refine_on_surfaces(blurred["V0"], blurred["F"], np.zeros(3, dtype=np.int64), blurred["frames"])


def test_unconstrained_boundaries_is_validated():
    with pytest.raises(rigidseg.errors.InputError, match="unconstrained_boundaries"):
        rigidseg.Params(unconstrained_boundaries="icp").validate()
