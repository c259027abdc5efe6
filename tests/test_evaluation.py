"""Measures of segmentation quality on hand-made cases with known answers."""

import numpy as np
import pytest

from rigidseg import evaluation as ev
from meshes import grid_strip


def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def test_permuted_labelling_has_zero_error():
    rng = np.random.default_rng(1)
    truth = rng.integers(0, 6, size=500)
    perm = np.array([3, 5, 0, 1, 4, 2]) * 10 + 7  # relabel with other values
    labels = perm[truth]
    assert ev.frame_assignment_error(labels, truth) == 0.0
    assert ev.adjusted_rand_index(labels, truth) == pytest.approx(1.0)
    assert ev.cluster_count_difference(labels, truth) == 0
    assert ev.match_clusters(labels, truth) == {int(perm[t]): t for t in range(6)}


def test_one_swapped_cluster_costs_exactly_its_vertices():
    # truth: 3 clusters of 40, 30, 30; the computed labelling gives cluster 2's vertices
    # to cluster 0's label: cluster 2 is missing, its 30 vertices are wrong
    truth = np.repeat([0, 1, 2], [40, 30, 30])
    labels = truth.copy()
    labels[labels == 2] = 0
    assert ev.frame_assignment_error(labels, truth) == pytest.approx(30 / 100)
    assert ev.cluster_count_difference(labels, truth) == -1
    # a spurious cluster costs its vertices too
    labels = truth.copy()
    labels[:10] = 9
    assert ev.frame_assignment_error(labels, truth) == pytest.approx(10 / 100)
    mask = ev.correct_vertices(labels, truth)
    assert mask.sum() == 90 and not mask[:10].any()


def test_hungarian_is_one_to_one():
    # a greedy "best overlap per computed cluster" would match both computed clusters to
    # truth 0; the one-to-one assignment cannot
    truth = np.array([0] * 6 + [1] * 2)
    labels = np.array([0] * 4 + [1] * 4)
    assert ev.match_clusters(labels, truth) == {0: 0, 1: 1}
    assert ev.frame_assignment_error(labels, truth) == pytest.approx(2 / 8)


def test_fae_matches_brute_force_over_permutations():
    import itertools

    rng = np.random.default_rng(5)
    for _ in range(20):
        truth = rng.integers(0, 4, size=30)
        labels = rng.integers(0, 4, size=30)
        best = 0
        for perm in itertools.permutations(range(4)):
            best = max(best, int(np.sum(np.array(perm)[labels] == truth)))
        assert ev.frame_assignment_error(labels, truth) == pytest.approx(1 - best / 30)


def test_vae_and_per_frame_errors():
    truth = np.tile(np.repeat([0, 1], 5), (4, 1))  # 4 frames
    labels = truth.copy()
    labels[1, 0] = 1  # vertex 0 wrong in frame 1
    labels[2, 0] = 1  # and in frame 2
    fae = ev.frame_assignment_errors(labels, truth)
    np.testing.assert_allclose(fae, [0, 0.1, 0.1, 0])
    vae = ev.vertex_assignment_errors(labels, truth)
    assert vae[0] == pytest.approx(0.5) and np.all(vae[1:] == 0)
    # a global labelling against a time-varying truth
    np.testing.assert_allclose(ev.frame_assignment_errors(truth[0], truth), 0)


def test_ari_known_value():
    # classic example: ARI of these partitions is 0.24242...
    a = np.array([0, 0, 0, 1, 1, 1])
    b = np.array([0, 0, 1, 1, 2, 2])
    assert ev.adjusted_rand_index(a, b) == pytest.approx(0.242424, abs=1e-6)


def test_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"shape \(n,\)"):
        ev.frame_assignment_error(np.zeros(3, int), np.zeros(4, int))
    with pytest.raises(ValueError, match="integers"):
        ev.frame_assignment_error(np.zeros(3), np.zeros(3))


def _two_part_animation(frames=6, n=40, seed=0):
    rng = np.random.default_rng(seed)
    rest = rng.normal(size=(n, 3))
    labels = (np.arange(n) >= n // 2).astype(int)
    out = []
    for f in range(frames):
        v = rest.copy()
        for c, axis in ((0, [0, 0, 1]), (1, [1, 1, 0])):
            r = _rotation(axis, 0.3 * f * (c + 1))
            v[labels == c] = rest[labels == c] @ r.T + [f * 0.1, -f * 0.2 * c, 0.5]
        out.append(v)
    return np.stack(out), labels


def test_erms_zero_for_rigid_motion():
    v, labels = _two_part_animation()
    assert ev.rigid_reconstruction_error(v, labels) == pytest.approx(0, abs=1e-9)
    # one cluster for two differently moving parts is not rigid
    assert ev.rigid_reconstruction_error(v, np.zeros_like(labels)) > 1.0


def test_erms_definition_by_hand():
    # two points, one cluster: frame 1 stretches them apart; the best rigid motion is
    # the identity (centroid fixed) and each point is off by 0.5
    v = np.array([[[0.0, 0, 0], [1.0, 0, 0]], [[-0.5, 0, 0], [1.5, 0, 0]]])
    diag = 1.0
    expected = 1000 * np.sqrt((0 + 0 + 0.25 + 0.25) / (3 * 2 * 2)) / diag
    assert ev.rigid_reconstruction_error(v, np.array([0, 0])) == pytest.approx(expected)


def test_best_rigid_motions_recover_transform():
    rng = np.random.default_rng(3)
    p = rng.normal(size=(50, 3))
    labels = rng.integers(0, 3, size=50)
    rs = [_rotation(rng.normal(size=3), a) for a in (0.2, 2.0, 3.1)]
    ts = rng.normal(size=(3, 3))
    q = np.stack([rs[c] @ x + ts[c] for x, c in zip(p, labels)])
    r, t = ev.best_rigid_motions(p, q, labels)
    for c in range(3):
        np.testing.assert_allclose(r[0, c], rs[c], atol=1e-9)
        np.testing.assert_allclose(t[0, c], ts[c], atol=1e-9)
        assert np.linalg.det(r[0, c]) == pytest.approx(1.0)


def _reference_best_rigid_motions(p, q, labels, w):
    """The sparse-matrix implementation the C++ moments replaced (the same sums in the
    same order, so unweighted motions, the pipeline's, must be equal to the bit)."""
    from scipy.sparse import coo_matrix
    n, k = p.shape[0], int(labels.max()) + 1
    s = coo_matrix((w, (labels, np.arange(n))), shape=(k, n)).tocsr()
    mass = np.asarray(s.sum(axis=1)).ravel()
    mass_safe = np.where(mass > 0, mass, 1.0)
    cp = (s @ p) / mass_safe[:, None]
    pc = p - cp[labels]
    n_frames = q.shape[0]
    qf = np.transpose(q, (1, 0, 2)).reshape(n, -1)
    cq = (s @ qf).reshape(k, n_frames, 3).transpose(1, 0, 2) / mass_safe[None, :, None]
    rows = (labels[:, None] * 3 + np.arange(3)[None, :]).ravel()
    pw = coo_matrix(((pc * w[:, None]).ravel(), (rows, np.repeat(np.arange(n), 3))), shape=(3 * k, n)).tocsr()
    h = (pw @ qf).reshape(k, 3, n_frames, 3).transpose(2, 0, 1, 3)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)))
    d = np.where(d == 0, 1.0, d)
    vt = vt.copy()
    vt[..., 2, :] *= d[..., None]
    r = np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)
    return r, cq - np.einsum("fkij,kj->fki", r, cp)


def test_best_rigid_motions_equal_the_sparse_reference():
    rng = np.random.default_rng(4)
    for trial in range(5):
        n, f, k = int(rng.integers(20, 400)), int(rng.integers(1, 9)), int(rng.integers(1, 7))
        p = rng.normal(size=(n, 3)) * 10 + 100  # far from the origin: round-off shows
        q = rng.normal(size=(f, n, 3)) * 10 + 100
        labels = rng.integers(0, k, n)
        labels[:k] = np.arange(k)
        w = rng.random(n) if trial % 2 else np.ones(n)
        r, t = ev.best_rigid_motions(p, q, labels, weights=w if trial % 2 else None)
        r0, t0 = _reference_best_rigid_motions(p, q, labels, w)
        if trial % 2:  # weighted (no caller uses it): scipy sums the weights in another order
            np.testing.assert_allclose(r, r0, rtol=0, atol=1e-10)
            np.testing.assert_allclose(t, t0, rtol=0, atol=1e-8)
        else:  # the same sums; the 3x3 SVDs are Eigen's, not LAPACK's
            np.testing.assert_allclose(r, r0, rtol=0, atol=1e-12)
            np.testing.assert_allclose(t, t0, rtol=0, atol=1e-10)


def test_evaluate_report():
    v, labels = _two_part_animation()
    rep = ev.evaluate(labels, labels, vertices=v)
    s = rep.summary()
    assert s["fae_worst"] == 0 and s["ari_mean"] == 1 and s["erms"] == pytest.approx(0, abs=1e-9)


# ----------------------------------------------------------------- command line
def _write_character(folder):
    """A two-bone strip character in libigl's formats (rigid weights), 2 poses."""
    folder.mkdir()
    v, faces = grid_strip(24, 4, height=0.2)
    name = folder.name
    with open(folder / f"{name}.obj", "w") as fh:
        fh.writelines(f"v {x} {y} {z}\n" for x, y, z in v)
        fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces)
    (folder / f"{name}.tgf").write_text("1 0 0 0\n2 0.5 0 0\n3 1 0 0\n#\n1 2\n2 3\n#\n")
    w = np.zeros((v.shape[0], 2))
    w[np.arange(v.shape[0]), (v[:, 0] > 0.5).astype(int)] = 1
    (folder / f"{name}.DMAT").write_text(f"2 {v.shape[0]}\n" + "\n".join(map(str, w.T.ravel())) + "\n")
    poses = folder / "poses-1"
    poses.mkdir()
    for k, angle in enumerate((0.6, 1.2), 1):
        c, s = np.cos(angle), np.sin(angle)
        r = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        t = np.array([0.5, 0, 0]) - r @ [0.5, 0, 0]
        block = np.vstack([np.eye(3), np.zeros(3), r.T, t])  # bone 1 fixed, bone 2 bends
        np.savetxt(poses / f"{name}-{k}.Tmat", block)
        posed = sk_lbs(v, w, r, t)
        with open(poses / f"{name}-{k}.obj", "w") as fh:
            fh.writelines(f"v {x} {y} {z}\n" for x, y, z in posed)
            fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces)


def sk_lbs(v, w, r, t):
    return w[:, :1] * v + w[:, 1:] * (v @ r.T + t)


def test_animate_and_evaluate_commands(tmp_path, capsys):
    import json

    from rigidseg.cli import main

    _write_character(tmp_path / "strip")
    out = tmp_path / "anim"
    assert main(["animate", str(tmp_path / "strip"), "--poses", "poses-1", "--out", str(out),
                 "--quiet"]) == 0
    frames = sorted(out.glob("*.obj"))
    assert len(frames) == 21                                  # 10 n + 1 for n = 2 poses
    with np.load(out / "truth.npz") as z:
        assert z["tv_labels"].shape == (21, 96) and z["global_labels"].max() == 1
        assert z["bones"].tolist() == (np.arange(96) // 4 >= 12).astype(int).tolist()
    # refuses to overwrite, with a one-line error and status 2
    assert main(["animate", str(tmp_path / "strip"), "--poses", "poses-1", "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err
    result = tmp_path / "result"
    assert main(["segment", str(out), "--out", str(result), "--mode", "global", "--quiet"]) == 0
    report = tmp_path / "eval.json"
    assert main(["evaluate", str(result), "--truth", str(out / "truth.npz"), "--json", str(report)]) == 0
    data = json.loads(report.read_text())
    assert data["mode"] == "global" and data["frames"] == 21
    assert 0 <= data["fae_mean"] <= 1 and data["erms"] is not None
    assert "FAE worst" in capsys.readouterr().out
    assert main(["evaluate", str(result), "--truth", str(tmp_path / "missing.npz")]) == 2
    assert "missing.npz" in capsys.readouterr().err
