"""``rigidseg segment INPUT --params OUT/summary.json`` reproduces a run's labels bit for
bit: every mode and sequence kind, parameters given by --set, --preset or old flags, the
registration's options, and runs given --matches or --displacements (recorded in
summary.json by path and sha256, their change an error)."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from rigidseg.unconstrained import matching
from rigidseg.datasets import remesh
from rigidseg.params import Params, parse_assignment
from rigidseg.datasets.synthetic import articulated_figure


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "rigidseg.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=600)


def write_obj(path, vertices, faces) -> None:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in vertices.tolist()]  # repr: the exact doubles
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces.tolist()]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """A small dynamic figure (.npz) and an unconstrained one: every frame re-triangulated."""
    root = tmp_path_factory.mktemp("reproduce")
    fig = articulated_figure(num_vertices=500, num_frames=6, seed=1)
    np.savez(root / "figure.npz", vertices=fig.vertices, faces=fig.faces)
    folder = root / "remeshed"
    folder.mkdir()
    for k, v in enumerate(fig.vertices):
        fr = remesh.retriangulate(v, fig.faces, 480 + 20 * k, seed=k, oversample=3)
        write_obj(folder / f"frame_{k:02d}.obj", fr.vertices, fr.faces)
    return {"dynamic": root / "figure.npz", "unconstrained": folder}


def labels_of(out):
    with np.load(out / "labels.npz") as z:
        return {k: z[k] for k in z.files}


def run_twice(data, kind, tmp_path, *options):
    """A run with ``options``, then one with only --params its summary.json: the same labels,
    bit for bit, and the same parameters."""
    first, again = tmp_path / "first", tmp_path / "again"
    r = run_cli("segment", data[kind], "--out", first, "--quiet", *options)
    assert r.returncode == 0, r.stderr
    r = run_cli("segment", data[kind], "--out", again, "--quiet", "--params", first / "summary.json")
    assert r.returncode == 0, r.stderr
    a, b = labels_of(first), labels_of(again)
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].dtype == b[key].dtype and a[key].tobytes() == b[key].tobytes(), key
    summaries = [json.loads((p / "summary.json").read_text()) for p in (first, again)]
    assert summaries[0]["params"] == summaries[1]["params"]
    assert summaries[0]["sequence"] == summaries[1]["sequence"] == kind
    return summaries[0]


CASES = [
    ("dynamic", ("--mode", "global")),
    ("dynamic", ("--mode", "time-varying", "--window", "4", "--set", "min_cluster_size=0.02")),
    ("dynamic", ("--set", "time_varying_method=stream", "--seed", "3")),
    ("dynamic", ("--preset", "paper", "--mode", "global", "--set", "fit_rings=2")),
    ("unconstrained", ("--mode", "global", "--set", "match_prediction=none", "--set", "match_rigidity_weight=0.5")),
    ("unconstrained", ("--mode", "time-varying", "--window", "3", "--frames", "0:5")),
    ("unconstrained", ("--set", "unconstrained_method=transfer", "--set", "match_patch_radii=0,0.2,0.05")),
]


@pytest.mark.parametrize("kind, options", CASES, ids=lambda c: c if isinstance(c, str) else "_".join(c)[:60])
def test_params_of_a_summary_reproduce_the_labels(data, kind, options, tmp_path):
    summary = run_twice(data, kind, tmp_path, *options)
    recorded = Params.from_dict(summary["params"])
    for name, value in (parse_assignment(o) for o in options if "=" in o):  # the registration's too
        assert getattr(recorded, name) == value, name
    assert "motion_input" not in summary


def test_old_flags_warn_and_are_recorded_as_their_fields(data, tmp_path):
    summary = run_twice(data, "dynamic", tmp_path, "--mode", "global", "--prediction", "none", "--no-skip-rigid")
    assert summary["params"]["match_prediction"] == "none" and summary["params"]["skip_rigid"] is False
    r = run_cli("segment", data["dynamic"], "--out", tmp_path / "w", "--quiet", "--merge-threshold", "0.002")
    assert r.returncode == 0, r.stderr
    assert "--merge-threshold is deprecated" in r.stderr and "--set merge_threshold=" in r.stderr
    assert json.loads((tmp_path / "w" / "summary.json").read_text())["params"]["merge_threshold"] == 0.002


@pytest.fixture(scope="module")
def motion_files(data, tmp_path_factory):
    """``rigidseg match``'s matches of the unconstrained figure, and their displacements."""
    root = tmp_path_factory.mktemp("motion")
    r = run_cli("match", data["unconstrained"], "--out", root / "matches", "--quiet")
    assert r.returncode == 0, r.stderr
    import rigidseg

    pairs = matching.load_matches(root / "matches", rigidseg.load_sequence(str(data["unconstrained"])))
    np.savez(root / "disp.npz", **{f"disp_{k}": p.displacements for k, p in enumerate(pairs)})
    return {"matches": root / "matches", "displacements": root / "disp.npz"}


@pytest.mark.parametrize("kind", ["matches", "displacements"])
def test_matches_and_displacements_are_recorded_and_checked(data, motion_files, kind, tmp_path):
    import hashlib
    import shutil

    local = tmp_path / "motion"  # a copy this test may change
    if kind == "matches":
        shutil.copytree(motion_files[kind], local)
        file = local / matching.MATCHES_FILE
    else:
        local.mkdir()
        file = local / "disp.npz"
        shutil.copy(motion_files[kind], file)
    given = local if kind == "matches" else file  # --matches takes the folder
    summary = run_twice(data, "unconstrained", tmp_path, "--mode", "global", "--window", "3", f"--{kind}", given)
    record = summary["motion_input"]
    assert record == {"kind": kind, "path": str(file.resolve()),
                      "sha256": hashlib.sha256(file.read_bytes()).hexdigest()}
    # the recorded file changed: a one-line error naming it, and no result
    with np.load(file) as z:
        arrays = {k: z[k] for k in z.files}
    key = next(k for k in arrays if k.startswith(("registered_", "disp_")))
    arrays[key] = arrays[key] + 1e-9
    np.savez(file, **arrays)
    r = run_cli("segment", data["unconstrained"], "--out", tmp_path / "changed", "--params",
                tmp_path / "first" / "summary.json")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert str(file.resolve()) in r.stderr and "sha256" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "changed").exists()
    # given again explicitly, the file is used as it is now
    r = run_cli("segment", data["unconstrained"], "--out", tmp_path / "explicit", "--quiet", "--params",
                tmp_path / "first" / "summary.json", f"--{kind}", given)
    assert r.returncode == 0, r.stderr
