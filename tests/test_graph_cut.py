"""Graph-cut kernels in C++ (``_core.expansion_round``, ``_core.enforce_connected``)
against the NumPy implementation they replaced, kept here as the reference: the same
labels on random meshes, costs and labellings (the integer capacities, hence the cuts,
must be the same), plus the kernels' own invariants and input checks."""
import numpy as np
import pytest
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import connected_components

from rigidseg import _core
from rigidseg.dynamic.boundary import vertex_adjacency, enforce_connected, expansion_round
from rigidseg.datasets.synthetic import articulated_figure

from meshes import assert_connected


# ---------------------------------------------------------------- the NumPy reference
def reference_enforce_connected(labels: np.ndarray, edges: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """Make every cluster connected without adding clusters.

    Each cluster keeps its largest connected piece; every other piece joins the adjacent
    cluster whose data cost summed over the piece is lowest (repeated until stable).

    Parameters
    ----------
    labels : ``(n,)`` int 0..K-1.
    edges : ``(E, 2)`` mesh edges.
    cost : ``(n, K)`` data cost.
    """
    lab = np.asarray(labels, dtype=np.int64).copy()
    n = lab.shape[0]
    for _ in range(20):
        same = lab[edges[:, 0]] == lab[edges[:, 1]]
        se = edges[same]
        g = coo_matrix((np.ones(len(se)), (se[:, 0], se[:, 1])), shape=(n, n))
        n_pieces, piece = connected_components(g, directed=False)
        size = np.bincount(piece, minlength=n_pieces)
        piece_label = np.zeros(n_pieces, dtype=np.int64)
        piece_label[piece] = lab
        # main piece of each label: the largest
        order = np.lexsort((-size, piece_label))
        sorted_label = piece_label[order]
        first = np.ones(n_pieces, dtype=bool)          # by position in ``order``
        first[1:] = sorted_label[1:] != sorted_label[:-1]
        main = np.zeros(n_pieces, dtype=bool)
        main[order[first]] = True
        stray = np.nonzero(~main)[0]
        if stray.size == 0:
            return lab
        # labels adjacent to each stray piece, and the piece's summed cost per label
        ce = edges[~same]
        pu, pv = piece[ce[:, 0]], piece[ce[:, 1]]
        piece_cost = coo_matrix((np.ones(n), (piece, np.arange(n))), shape=(n_pieces, n)).tocsr() @ cost
        adj = coo_matrix((np.ones(2 * len(ce)), (np.concatenate([pu, pv]),
                                                 np.concatenate([lab[ce[:, 1]], lab[ce[:, 0]]]))),
                         shape=(n_pieces, cost.shape[1])).toarray() > 0
        changed = False
        for p in stray:
            cand = np.nonzero(adj[p])[0]
            if cand.size == 0:
                continue  # an isolated mesh component: nothing to join
            best = cand[np.argmin(piece_cost[p, cand])]
            lab[piece == p] = best
            changed = True
        if not changed:
            return lab
    return lab


def _dilate(mask: np.ndarray, adj: csr_matrix, rings: int) -> np.ndarray:
    out = mask.copy()
    for _ in range(rings):
        out = out | (adj @ out.astype(np.float64) > 0)
    return out


def _expand(lab: np.ndarray, alpha: int, cost: np.ndarray, edges: np.ndarray, free: np.ndarray,
            lam: float) -> np.ndarray:
    """One alpha-expansion restricted to the vertices ``free`` (boolean, none labelled alpha).

    Returns the boolean mask (over all vertices) of the vertices that switch to alpha.
    """
    idx = np.nonzero(free)[0]
    m = idx.size
    local = np.full(lab.shape[0], -1, dtype=np.int64)
    local[idx] = np.arange(m)
    c0 = cost[idx, lab[idx]].copy()     # cost of keeping the label
    c1 = cost[idx, alpha].copy()        # cost of switching to alpha
    u, v = edges[:, 0], edges[:, 1]
    fu, fv = free[u], free[v]
    # edges with one free end: unary terms on the free end
    for a_free, a, b in ((fu & ~fv, u, v), (fv & ~fu, v, u)):
        a_, b_ = a[a_free], b[a_free]
        np.add.at(c0, local[a_], lam * (lab[a_] != lab[b_]))
        np.add.at(c1, local[a_], lam * (lab[b_] != alpha))
    # edges with both ends free: A = lam [l_u != l_v], B = C = lam, D = 0
    both = fu & fv
    bu, bv = local[u[both]], local[v[both]]
    a_term = lam * (lab[u[both]] != lab[v[both]])
    np.add.at(c1, bu, lam - a_term)      # (C - A) x_u
    np.add.at(c0, bv, lam)               # (D - C) x_v = -lam x_v  ==  +lam on x_v = 0
    pair = 2.0 * lam - a_term            # (B + C - A - D) (1 - x_u) x_v  -> edge u -> v
    # normalise unaries, clip hopeless differences, scale to integers
    base = np.minimum(c0, c1)
    c0 -= base
    c1 -= base
    cap = 100.0 * lam
    c0 = np.minimum(c0, cap)
    c1 = np.minimum(c1, cap)
    scale = 1000.0 / lam
    # Every pairwise capacity is >= 0 and no vertex prefers alpha (its cost to the sink
    # rounds to 0 and to the source does not): no s-t path, nothing switches. Most
    # expansions of the late rounds are such, and building the flow graph is what costs.
    if not np.rint(c0 * scale).any() and (np.rint(c1 * scale) > 0).all():
        return np.zeros(lab.shape[0], dtype=bool)
    s, t = m, m + 1
    rows = np.concatenate([np.full(m, s), np.arange(m), bu])
    cols = np.concatenate([np.arange(m), np.full(m, t), bv])
    caps = np.rint(np.concatenate([c1, c0, pair]) * scale).astype(np.int64)
    keep = caps > 0
    source_side, _ = _core.min_cut_source_side(m + 2, s, t, rows[keep], cols[keep], caps[keep])
    switch = np.zeros(lab.shape[0], dtype=bool)
    switch[idx[~source_side[:m]]] = True
    return switch


def reference_expansion_round(lab: np.ndarray, k: int, cost: np.ndarray, edges: np.ndarray, adj: csr_matrix,
                    lam: float, band: int, valid: np.ndarray) -> np.ndarray:
    """One round of graph-cut reassignment: an alpha expansion of every cluster 0..k-1 into
    the ``valid`` vertices within ``band`` rings of it (data ``cost`` ``(n, k)``, Potts
    weight ``lam`` per cut edge), then every cluster made connected again. ``lab`` is
    modified in place; the result is returned."""
    for alpha in range(k):
        inside = lab == alpha
        if not inside.any():
            continue
        free = _dilate(inside, adj, band) & ~inside & valid
        if free.any():
            lab[_expand(lab, alpha, cost, edges, free, lam)] = alpha
    return reference_enforce_connected(lab, edges, cost)


# ---------------------------------------------------------------- cases
def _mesh(seed):
    fig = articulated_figure(num_vertices=600, num_frames=2, seed=seed)
    edges = np.asarray(_core.mesh_edges(fig.faces, fig.vertices.shape[1]), dtype=np.int64)
    return fig.vertices[0], fig.faces, edges


def _labels(points, k, rng, noise=0.1):
    """Spatially coherent labels (nearest of k random seeds) with a fraction of vertices
    relabelled at random: ragged boundaries and stray pieces."""
    seeds = points[rng.choice(len(points), k, replace=False)]
    lab = np.argmin(((points[:, None, :] - seeds[None]) ** 2).sum(axis=2), axis=1).astype(np.int64)
    flip = rng.random(len(points)) < noise
    lab[flip] = rng.integers(0, k, int(flip.sum()))
    return lab


def _costs(points, lab, k, rng):
    """Costs that favour each vertex's label, with random competition (and exact ties)."""
    cost = rng.random((len(points), k)) * 2.0
    cost[np.arange(len(points)), lab] *= 0.3
    cost[rng.random(cost.shape) < 0.05] = 0.0
    return np.round(cost, 3)  # many equal values: ties must break the same way


@pytest.mark.parametrize("seed", range(6))
def test_expansion_round_equals_reference(seed):
    rng = np.random.default_rng(seed)
    points, faces, edges = _mesh(seed % 3)
    n = len(points)
    k = int(rng.integers(3, 9))
    lab = _labels(points, k, rng)
    cost = _costs(points, lab, k, rng)
    valid = rng.random(n) < (1.0 if seed % 2 else 0.9)
    lam = float(rng.choice([0.05, 0.3, 1.0]))
    band = int(rng.integers(1, 4))
    expected = reference_expansion_round(lab.copy(), k, cost, edges, vertex_adjacency(edges, n), lam, band, valid)
    got = expansion_round(lab, cost, edges, lam, band, valid)
    assert (got != lab).any(), "the case must move vertices to test anything"
    _same_or_repaired(got, expected, faces)
    assert np.unique(got).size <= k


def _connected(labels, faces):
    try:
        assert_connected(labels, faces)
    except AssertionError:
        return False
    return True


def _same_or_repaired(got, expected, faces):
    """Equal to the reference wherever the reference ends connected; where its 20
    simultaneous passes still leave stray pieces (they can swap labels back and forth),
    the kernel goes on one piece at a time and must end connected."""
    if _connected(expected, faces):
        np.testing.assert_array_equal(got, expected)
    assert_connected(got, faces)


@pytest.mark.parametrize("seed", range(6))
def test_enforce_connected_equals_reference(seed):
    rng = np.random.default_rng(100 + seed)
    points, faces, edges = _mesh(seed % 3)
    k = int(rng.integers(2, 7))
    lab = _labels(points, k, rng, noise=0.25)
    cost = _costs(points, lab, k, rng)
    expected = reference_enforce_connected(lab, edges, cost)
    got = enforce_connected(lab, edges, cost)
    assert (expected != lab).any(), "the case must have stray pieces"
    _same_or_repaired(got, expected, faces)


def test_enforce_connected_repairs_what_simultaneous_passes_leave():
    """A case (found among the random ones above) where the reference's 20 simultaneous
    passes end with stray pieces: moved all at once, neighbouring pieces swap labels
    back and forth. The kernel goes on one piece at a time and ends connected."""
    rng = np.random.default_rng(2)
    points, faces, edges = _mesh(2)
    n = len(points)
    k = int(rng.integers(3, 9))
    lab = _labels(points, k, rng)
    cost = _costs(points, lab, k, rng)
    valid = rng.random(n) < 0.9
    lam = float(rng.choice([0.05, 0.3, 1.0]))
    band = int(rng.integers(1, 4))
    moved = lab.copy()
    for alpha in range(k):  # the round's expansions, then the repair on its own
        inside = moved == alpha
        free = _dilate(inside, vertex_adjacency(edges, n), band) & ~inside & valid
        if free.any():
            moved[_core.alpha_expansion(moved, alpha, cost, edges, lam, free)] = alpha
    assert not _connected(reference_enforce_connected(moved, edges, cost), faces)
    assert_connected(enforce_connected(moved, edges, cost), faces)

def test_alpha_expansion_switches_only_free_vertices():
    rng = np.random.default_rng(7)
    points, _, edges = _mesh(0)
    lab = _labels(points, 4, rng)
    cost = _costs(points, lab, 4, rng)
    free = (lab != 2) & (rng.random(len(points)) < 0.5)
    switch = _core.alpha_expansion(lab, 2, cost, edges, 0.2, free)
    assert switch.any()
    assert not (switch & ~free).any()


def test_graph_cut_input_errors():
    rng = np.random.default_rng(3)
    points, _, edges = _mesh(0)
    n = len(points)
    lab = _labels(points, 3, rng)
    cost = _costs(points, lab, 3, rng)
    valid = np.ones(n, dtype=bool)
    with pytest.raises(ValueError, match="one row per vertex"):
        _core.expansion_round(lab, cost[:-1], edges, 0.1, 2, valid)
    with pytest.raises(ValueError, match="labels must lie in"):
        _core.enforce_connected(np.where(lab == 0, 3, lab), edges, cost)
    with pytest.raises(ValueError, match="smoothness must be > 0"):
        _core.expansion_round(lab, cost, edges, 0.0, 2, valid)
    with pytest.raises(ValueError, match="edge vertex is out of range"):
        _core.enforce_connected(lab, np.array([[0, n]]), cost)
    with pytest.raises(ValueError, match="already labelled alpha"):
        _core.alpha_expansion(lab, 1, cost, edges, 0.1, lab == 1)
