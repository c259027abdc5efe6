"""Small meshes the tests build by hand."""
import numpy as np


def grid_strip(nx=20, ny=4, height=0.2):
    """A flat grid strip along x in [0, 1], ``height`` wide: vertices (nx*ny, 3), triangles."""
    xs, ys = np.meshgrid(np.linspace(0, 1, nx), np.linspace(0, height, ny), indexing="ij")
    v = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    idx = np.arange(nx * ny).reshape(nx, ny)
    f = []
    for i in range(nx - 1):
        for j in range(ny - 1):
            a, b, c, d = idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]
            f += [(a, b, c), (a, c, d)]
    return v, np.array(f)


def assert_connected(labels, faces):
    """Every cluster of ``labels`` (ignoring -1) is one connected piece of the mesh."""
    from rigidseg import _core

    edges = _core.mesh_edges(np.asarray(faces, dtype=np.int64), len(labels))
    pieces = _core.connected_pieces(np.asarray(labels, dtype=np.int64), edges)
    for c in np.unique(labels[labels >= 0]):
        assert len(np.unique(pieces[labels == c])) == 1, f"cluster {c} is not connected"
