"""A frame's deferred motion distances: computed for the edges a split asks for, equal to
the whole computation's."""
import numpy as np

from rigidseg import _core
from rigidseg.datasets.synthetic import articulated_figure
from rigidseg.dynamic.frame_state import FrameContext


def test_deferred_distances_are_computed_per_edge_set_and_equal_the_full_ones():
    fig = articulated_figure(num_vertices=800, num_frames=5, seed=2)
    V = np.asarray(fig.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(fig.faces, dtype=np.int64)
    n = V.shape[1]
    edges = _core.mesh_edges(faces, n)
    topology = _core.MeshTopology(faces, n, 1)
    targets = np.ascontiguousarray(V[1:].reshape(-1, 3))
    full = _core.window_edge_distances(topology, V[0], targets, edges, "log", 1.0, True)
    asked = []

    def compute(edge_index):
        asked.append(np.asarray(edge_index).copy())
        return _core.window_edge_distances(topology, V[0], targets, edges[edge_index], "log", 1.0, True)

    ctx = FrameContext(0, "0", V[0], targets, edges, compute, None, 1.0, 1.0, 0.0, 1e-3)
    part = np.asarray(fig.parts) == 3
    inside = part[edges[:, 0]] & part[edges[:, 1]]
    d, w = ctx.motion_graph(inside)
    assert len(asked) == 1 and np.array_equal(asked[0], np.flatnonzero(inside))
    assert np.array_equal(d[inside], full[inside])
    assert np.array_equal(w[inside], 1.0 / (full[inside] + 1e-3))
    # a piece of the same cluster needs nothing new; another cluster only its own edges
    piece = inside & (np.arange(len(edges)) % 2 == 0)
    ctx.motion_graph(piece)
    assert len(asked) == 1
    other = np.asarray(fig.parts) == 5
    inside_other = other[edges[:, 0]] & other[edges[:, 1]]
    d, _ = ctx.motion_graph(inside_other)
    assert len(asked) == 2 and np.array_equal(asked[1], np.flatnonzero(inside_other & ~inside))
    assert np.array_equal(d[inside | inside_other], full[inside | inside_other])
    d, _ = ctx.motion_graph()
    assert np.array_equal(d, full)
