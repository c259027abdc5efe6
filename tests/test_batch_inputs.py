"""What a batch runs, decided before any cluster starts: the sequences of a folder or a
manifest, their names, their parameters, and when an earlier result may be reused."""
import json
import logging
import os

import numpy as np
import pytest

import rigidseg
from rigidseg.batch.api import make_specs, plan
from rigidseg.batch.discover import discover_folder
from rigidseg.batch.entries import Entry, assign_names
from rigidseg.batch.fingerprint import file_fingerprints, input_files, params_hash, same_inputs
from rigidseg.batch.layout import Layout
from rigidseg.batch.locks import BatchLock
from rigidseg.batch.sample import write_obj
from rigidseg.cli import main
from rigidseg.errors import InputError
from rigidseg.datasets.synthetic import two_boxes


@pytest.fixture
def boxes():
    V, F, _ = two_boxes(num_frames=4)
    return V, F


def _frames_folder(folder, V, F):
    folder.mkdir(parents=True)
    for k, v in enumerate(V):
        write_obj(folder / f"f{k}.obj", v, F)
    return folder


def test_names_take_numeric_suffixes_that_no_other_sequence_owns():
    # "walk-2" is a real sequence, so the second "walk" must skip to "walk-3"
    entries = [Entry(input=f"/d/{i}", base_name=n) for i, n in enumerate(["walk", "walk-2", "Walk", "walk", "run"])]
    assert assign_names(entries) == [("walk", None), ("walk-2", None), ("Walk-3", "Walk"), ("walk-4", "walk"),
                                     ("run", None)]


def test_folder_layouts(tmp_path, boxes, caplog):
    V, F = boxes
    data = tmp_path / "data"
    _frames_folder(data / "take1", V, F)
    np.savez(data / "take1" / "truth.npz", global_labels=np.zeros(V.shape[1], np.int32),
             tv_labels=np.zeros((4, V.shape[1]), np.int32))
    (data / "dt4d").mkdir()
    (data / "dt4d" / "screenshots").mkdir()
    np.savez(data / "dt4d" / "dt4d.npz", vertices=V, faces=F)
    np.save(data / "cache.npy", V)
    write_obj(data / "cache.obj", V[0], F)  # the cache's faces, not a loose frame
    np.savez(data / "take1.npz", vertices=V, faces=F)
    np.savez(data / "take1.truth.npz", global_labels=np.zeros(V.shape[1], np.int32))
    write_obj(data / "stray.obj", V[0], F)
    (data / "two").mkdir()
    np.savez(data / "two" / "a.npz", vertices=V, faces=F)
    np.savez(data / "two" / "b.npz", vertices=V, faces=F)
    (data / ".hidden").mkdir()
    with caplog.at_level(logging.WARNING, logger="rigidseg.batch"):
        entries = plan(data)
    by = {e.base_name: e for e in entries}
    assert [e.base_name for e in entries] == ["cache", "dt4d", "take1", "take1", "two"]
    assert by["cache"].input == str(data / "cache.npy")
    assert by["dt4d"].input == str(data / "dt4d" / "dt4d.npz")
    frames, single = entries[2], entries[3]
    assert frames.input == str(data / "take1") and frames.truth == str(data / "take1" / "truth.npz") and frames.truth_auto
    assert single.input == str(data / "take1.npz") and single.truth == str(data / "take1.truth.npz")
    assert not single.truth_auto
    assert "holds 2 sequence files" in by["two"].error
    assert [r.message for r in caplog.records] == [
        f"{data}: 1 loose frame file(s) in the folder itself left out (a sequence's frames go in a sub-folder)"]


def test_loose_frames_alone_are_refused(tmp_path, boxes):
    V, F = boxes
    folder = _frames_folder(tmp_path / "frames", V, F)
    with pytest.raises(InputError, match="holds only loose frame files .4 mesh files.") as info:
        discover_folder(folder)
    assert "rigidseg segment" in str(info.value) and "\n" not in str(info.value)
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="holds no sequence"):
        discover_folder(tmp_path / "empty")


def _manifest(folder, text, name="m.csv"):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text(text)
    return folder / name


def test_csv_and_json_manifests_give_the_same_tasks(tmp_path, boxes):
    V, F = boxes
    data = tmp_path / "data"
    data.mkdir()
    np.savez(data / "a.npz", vertices=V, faces=F)
    _frames_folder(data / "b", V, F)
    csv_path = _manifest(data, "input,name,truth,mode,min-cluster-size,skip_rigid,num_clusters\n"
                               "a.npz,,,global,0,false,2\n"
                               f"{data / 'b'},bee,b/t.npz,,,,\n")
    json_path = _manifest(data, json.dumps([
        {"input": "a.npz", "params": {"mode": "global", "min_cluster_size": 0, "skip_rigid": False, "num_clusters": 2}},
        {"input": str(data / "b"), "name": "bee", "truth": "b/t.npz"}]), "m.json")
    layout = Layout(tmp_path / "out")
    specs = [make_specs(plan(p), rigidseg.Params(), layout, 1, False, False)[0] for p in (csv_path, json_path)]
    for a, b in zip(*specs):
        # an integer 0 given for a float parameter hashes as 0.0 does
        assert (a.name, a.input, a.truth, a.params, a.params_hash) == (b.name, b.input, b.truth, b.params, b.params_hash)
    a, bee = specs[0]
    assert a.name == "a" and a.params["mode"] == "global" and a.params["min_cluster_size"] == 0.0
    assert a.params["skip_rigid"] is False and a.params["num_clusters"] == 2
    assert bee.name == "bee" and bee.truth == str(data / "b" / "t.npz") and bee.params == rigidseg.Params().to_dict()
    assert a.params_hash != bee.params_hash


@pytest.mark.parametrize("text, match", [
    ("input\n../outside.npz\n", r"m.csv line 2: '../outside.npz' leaves the manifest's folder"),
    ("input\nsub/../../x.npz\n", "leaves the manifest's folder"),
    ("input,colour\na.npz,red\n", "unknown column or parameter 'colour'"),
    ("input,window\na.npz,five\n", "m.csv line 2: window must be an integer, got 'five'"),
    ("input,skip-rigid\na.npz,maybe\n", "skip_rigid must be true or false"),
    ("input,name\na.npz,a/b\n", "'a/b' cannot name a result folder"),
    ("input,name\na.npz,index.csv\n", "'index.csv' cannot name a result folder"),
    ("name\nx\n", "a header with an 'input' column"),
    ("input,mode\na.npz,sideways\n", "m.csv line 2: mode must be one of"),
    ("input\n", "lists no sequence"),
])
def test_bad_manifests_are_one_line_errors_before_anything_runs(tmp_path, text, match):
    path = _manifest(tmp_path / "data", text)
    with pytest.raises(InputError, match=match) as info:
        rigidseg.batch(path, tmp_path / "out", progress=False)
    assert "\n" not in str(info.value)
    assert not (tmp_path / "out").exists()


def test_bad_json_manifest_rows(tmp_path):
    path = _manifest(tmp_path, json.dumps([{"input": "a.npz", "colour": "red"}]), "m.json")
    with pytest.raises(InputError, match=r"m.json item 0: unknown key\(s\) colour"):
        plan(path)
    path.write_text(json.dumps({"input": "a.npz"}))
    with pytest.raises(InputError, match="a list of objects"):
        plan(path)


def test_absolute_manifest_paths_may_point_anywhere(tmp_path, boxes):
    V, F = boxes
    np.savez(tmp_path / "elsewhere.npz", vertices=V, faces=F)
    path = _manifest(tmp_path / "data", f"input\n{tmp_path / 'elsewhere.npz'}\n")
    assert [e.input for e in plan(path)] == [str(tmp_path / "elsewhere.npz")]


def test_fingerprints_see_modification_times_and_contents(tmp_path, boxes):
    V, F = boxes
    np.save(tmp_path / "c.npy", V)
    write_obj(tmp_path / "c.obj", V[0], F)
    files = input_files(str(tmp_path / "c.npy"))
    assert files == [tmp_path / "c.npy", tmp_path / "c.obj"]  # the cache's faces count too
    before = file_fingerprints(files, content=True)
    st = os.stat(tmp_path / "c.obj")
    os.utime(tmp_path / "c.obj", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    touched = file_fingerprints(files, content=True)
    assert not same_inputs(before, touched) and same_inputs(before, touched, content=True)
    # same size, same time, other bytes: only the content hash sees it
    data = bytearray((tmp_path / "c.npy").read_bytes())
    data[-1] ^= 1
    st = os.stat(tmp_path / "c.npy")
    (tmp_path / "c.npy").write_bytes(bytes(data))
    os.utime(tmp_path / "c.npy", ns=(st.st_atime_ns, st.st_mtime_ns))
    edited = file_fingerprints(files, content=True)
    assert same_inputs(touched, edited) and not same_inputs(touched, edited, content=True)
    assert params_hash({"window": 5}) != params_hash({"window": 5}, export_meshes=True)


def test_a_second_batch_on_the_same_folder_is_refused(tmp_path, boxes):
    V, F = boxes
    np.savez(tmp_path / "a.npz", vertices=V, faces=F)
    with BatchLock(Layout(tmp_path / "out").lock):
        with pytest.raises(InputError, match=f"{tmp_path / 'out'}: another rigidseg batch is running on this "
                                             f"folder \\(pid {os.getpid()} on "):
            rigidseg.batch(tmp_path / "a.npz", tmp_path / "out", progress=False)


@pytest.mark.parametrize("argv, match", [
    (["batch"], "give INPUTS"),
    (["batch", "data"], "--out DIR is required"),
    (["batch", "data", "--out", "o", "--report", "o"], "--report DIR takes no INPUTS"),
    (["batch", "data", "--out", "o", "--scheduler", "tcp://h:1", "--dask-config", "c.yaml"], "either --scheduler"),
    (["batch", "data", "--out", "o", "--workers", "2", "--scheduler", "tcp://h:1"], "--workers sizes the local pool"),
    (["batch", "missing", "--out", "o"], "missing: no such file or folder"),
    (["batch", "--report", "nowhere"], "nowhere: no index.csv"),
])
def test_cli_usage_errors(tmp_path, monkeypatch, capsys, argv, match):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err and "Traceback" not in err


def test_sample_dataset_example_holds():
    import doctest

    import rigidseg.batch.sample

    result = doctest.testmod(rigidseg.batch.sample)
    assert result.attempted > 0 and result.failed == 0
