"""The command line: outputs, parameters, and one-line errors for bad input."""
import json
import subprocess
import sys

import numpy as np
import pytest

import rigidseg
from rigidseg.datasets.synthetic import two_boxes
from test_io import TET_F, TET_V, write_obj


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "rigidseg.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def frames_dir(tmp_path_factory):
    V, F, _ = two_boxes(num_frames=7)
    folder = tmp_path_factory.mktemp("boxes")
    for i, v in enumerate(V):
        write_obj(folder / f"frame{i}.obj", v, F)
    return folder


def test_segment_writes_exactly_the_documented_files(frames_dir, tmp_path):
    out = tmp_path / "result"
    r = run_cli("segment", frames_dir, "--out", out, "--mode", "global", "--export-meshes")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["labels.npz", "meshes", "motions.npz", "summary.json"]
    summary = json.loads((out / "summary.json").read_text())
    for key in ("input", "frames", "num_clusters", "events", "params", "timings", "version"):
        assert key in summary
    assert summary["frames"] == [f"frame{i}" for i in range(7)]
    assert summary["num_clusters"] == [2] * 7
    with np.load(out / "labels.npz") as z:  # global mode: one labelling, stored once, compressed
        assert list(z.files) == ["global/labels"] and z["global/labels"].dtype == np.int32
    assert summary["labels_storage"] == "global"
    assert "column vectors" in summary["conventions"]["vectors"] and "model units" in summary["units"]["residual"]
    seg = rigidseg.Segmentation.load(out)
    assert all(l is seg.labels[0] for l in seg.labels)  # per-frame access, one array in memory
    assert seg.num_clusters == [2] * 7 and seg.global_transforms.shape == (2, 7, 4, 4)
    assert len(list((out / "meshes").glob("*.ply"))) == 7
    V, _ = rigidseg.read_mesh(out / "meshes" / "frame0.ply")
    assert V.shape[0] == seg.labels[0].shape[0]


def test_existing_output_refused_then_overwritten_and_params_rerun(frames_dir, tmp_path):
    out = tmp_path / "r"
    assert run_cli("segment", frames_dir, "--out", out, "--window", "3").returncode == 0
    r = run_cli("segment", frames_dir, "--out", out)
    assert r.returncode == 2 and "already exists" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("segment", frames_dir, "--out", out, "--overwrite", "--params", out / "summary.json")
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "summary.json").read_text())["params"]["window"] == 3


def test_boolean_switches_reach_the_params(frames_dir, tmp_path):
    out = tmp_path / "r"
    r = run_cli("segment", frames_dir, "--out", out, "--set", "window_merge_bridges=false", "--set",
                "skip_rigid=false", "--set", "sequence_assign=rigid", "--quiet")
    assert r.returncode == 0, r.stderr
    params = json.loads((out / "summary.json").read_text())["params"]
    assert params["window_merge_bridges"] is False and params["skip_rigid"] is False
    assert params["sequence_assign"] == "rigid"
    r = run_cli("segment", frames_dir, "--out", tmp_path / "d", "--quiet")
    assert json.loads((tmp_path / "d" / "summary.json").read_text())["params"]["window_merge_bridges"] is True


def test_no_partial_result_left_on_failure(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    V, F, _ = two_boxes(num_frames=4)
    for i, v in enumerate(V):
        write_obj(folder / f"f{i}.obj", v, F)
    (folder / "f3.obj").write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    r = run_cli("segment", folder, "--out", tmp_path / "out")
    assert r.returncode == 2
    assert not (tmp_path / "out").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]


def one_line_error(r, *fragments):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for f in fragments:
        assert f in lines[0], lines[0]


def test_bad_inputs_give_one_line_errors(tmp_path):
    one_line_error(run_cli("segment", tmp_path / "nope", "--out", tmp_path / "o"), "nope", "no such file")
    empty = tmp_path / "empty"
    empty.mkdir()
    one_line_error(run_cli("segment", empty, "--out", tmp_path / "o"), "empty", "no mesh file")
    bad = tmp_path / "bad"
    bad.mkdir()
    for i in range(5):
        write_obj(bad / f"a{i}.obj", TET_V, TET_F)
    (bad / "b.obj").write_text("this is not an obj file\n")
    one_line_error(run_cli("segment", bad, "--out", tmp_path / "o"), "b.obj")
    nan = tmp_path / "nan"
    nan.mkdir()
    for i in range(5):
        write_obj(nan / f"a{i}.obj", TET_V, TET_F)
    V = TET_V.copy()
    V[1, 0] = np.inf
    write_obj(nan / "b.obj", V, TET_F)
    one_line_error(run_cli("segment", nan, "--out", tmp_path / "o"), "b.obj", "line 2")


def test_differing_connectivity_and_window(tmp_path):
    d = tmp_path / "mixed"
    d.mkdir()
    for i in range(6):
        write_obj(d / f"f{i}.obj", TET_V + i, TET_F)
    write_obj(d / "f2.obj", np.vstack([TET_V, [[2, 2, 2]]]), np.vstack([TET_F, [[1, 2, 4]]]))
    one_line_error(run_cli("segment", d, "--out", tmp_path / "o", "--sequence", "dynamic"), "f2.obj", "vertices")
    ok = tmp_path / "ok"
    ok.mkdir()
    for i in range(3):
        write_obj(ok / f"f{i}.obj", TET_V + i, TET_F)
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--window", "9"), "window 9", "3 frames")
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--set", "min_cluster_size=2"), "min_cluster_size")
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--num-clusters", "3"), "global mode")
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--set", "sequence_split_gain=0.5"),
                   "sequence_split_gain", "0.5")
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--set", "sequence_merge_gain=0.5"),
                   "sequence_merge_gain", "0.5")
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--set", "recheck_frames=-2"), "recheck_frames")
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--set", "window_merge_soft_ratio=0.5"),
                   "window_merge_soft_ratio", "0.5")
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--set", "window_merge_gate=1"), "window_merge_gate")
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--set", "fit_rings=0"), "fit_rings")
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--set", "unconstrained_fit_rings=2"),
                   "unconstrained_fit_rings", "removed", "'fit_rings'")
    # a retired twin's old flag sets the field that replaced it (0 rings is refused as fit_rings)
    r = run_cli("segment", ok, "--out", tmp_path / "o", "--unconstrained-fit-rings", "0")
    warning, error = r.stderr.strip().splitlines()
    assert r.returncode == 2 and "use --set fit_rings=VALUE" in warning and "fit_rings" in error, r.stderr
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--set", "unconstrained_method=chain"),
                   "unconstrained_method", "chain")
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--set", "unconstrained_boundaries=icp"),
                   "unconstrained_boundaries", "icp")
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--set", "sequence_refine=magic"),
                   "sequence_refine")
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--set", "sequence_assign=weights"),
                   "sequence_assign", "weights")
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--set", "match_prediction=linear"),
                   "match_prediction", "linear")
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--set", "windw=3"), "windw", "'window'")
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--set", "window=three"), "window", "integer")
    # argparse's own errors are one line too
    one_line_error(run_cli("segment", ok, "--out", tmp_path / "o", "--window"), "--window")
    one_line_error(run_cli("match", ok, "--out", tmp_path / "o", "--prediction", "linear"),
                   "rigidseg match", "--prediction", "linear")
    one_line_error(run_cli("segment", ok), "--out")


def test_segment_help_is_short_and_help_all_lists_every_parameter():
    import dataclasses

    r = run_cli("segment", "--help")
    assert r.returncode == 0
    options = {line.split()[0].rstrip(",") for line in r.stdout.splitlines() if line.startswith("  -")}
    assert len(options - {"-h"}) <= 15, sorted(options)
    assert {"--out", "--mode", "--window", "--preset", "--params", "--set", "--help-all"} <= options
    r = run_cli("segment", "--help-all")
    assert r.returncode == 0
    lines = r.stdout.splitlines()
    for f in dataclasses.fields(rigidseg.Params):  # each with its default
        shown = ("none" if f.default is None else str(f.default).lower() if isinstance(f.default, bool)
                 else ",".join(map(str, f.default)) if isinstance(f.default, tuple) else str(f.default))
        assert any(l.startswith(f"  {f.name} = {shown}") for l in lines), f.name
    for flag in ("--matches", "--displacements", "--export-meshes", "--progress", "--merge-threshold"):
        assert flag in r.stdout


def test_non_triangle_faces_that_cannot_be_triangulated(tmp_path):
    d = tmp_path / "lines"
    d.mkdir()
    for i in range(6):
        (d / f"f{i}.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2\nl 2 3\n")
    one_line_error(run_cli("segment", d, "--out", tmp_path / "o"), "f0.obj", "no faces")


def test_demo_finds_the_known_parts():
    r = run_cli("demo", "--vertices", "1500", "--frames", "16")
    assert r.returncode == 0, r.stderr
    line = next(l for l in r.stdout.splitlines() if l.startswith("global:"))
    fae = float(line.split("FAE mean ")[1].split("%")[0])
    assert fae < 5.0, r.stdout
