"""``rigidseg batch`` on a 2-worker ``distributed.LocalCluster`` (worker processes): the
index, resumption after the batch is killed, failures as data, recomputation when the
parameters or inputs change, lost workers, time-outs and the report.

The dataset is :mod:`rigidseg.batch.sample`'s: 12 short animations of the built-in
figure (rigid and soft, 400 to 1400 vertices, 3 with a truth), 2 of them corrupt.
"""
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")
pd = pytest.importorskip("pandas")
cloudpickle = pytest.importorskip("cloudpickle")

import dask  # noqa: E402

import rigidseg  # noqa: E402
from rigidseg.batch import task as task_module  # noqa: E402
from rigidseg.batch.engine import LOCAL_POOL_CONFIG  # noqa: E402
from rigidseg.batch.index import read_index  # noqa: E402
from rigidseg.batch.layout import Layout  # noqa: E402
from rigidseg.batch.records import read_log, read_record  # noqa: E402
from rigidseg.batch.sample import SEQUENCES, write_sample_dataset  # noqa: E402
from rigidseg.cli import main  # noqa: E402
from rigidseg.evaluation import rigid_reconstruction_error, score  # noqa: E402
from rigidseg.datasets.synthetic import articulated_figure  # noqa: E402

# the task replacements below must reach the worker processes by value
cloudpickle.register_pickle_by_value(sys.modules[__name__])

GOOD = ["bow", "jump", "kick", "nod", "spin", "sway", "twist", "walk", "walk-2", "wave"]
FAILED = {"bad-frame": "bad-frame.npz frame 4: vertex 17 has a NaN or infinite coordinate",
          "broken": "broken.anime: truncated: the header gives 8 frames"}
WITH_TRUTH = {"walk", "wave", "spin"}
# name -> the sample sequence it is made from
SOURCES = {"walk": SEQUENCES[0], "walk-2": SEQUENCES[1], "wave": SEQUENCES[2], "jump": SEQUENCES[3],
           "kick": SEQUENCES[4], "bow": SEQUENCES[5], "spin": SEQUENCES[6], "sway": SEQUENCES[7],
           "nod": SEQUENCES[8], "twist": SEQUENCES[9]}


@pytest.fixture(scope="module")
def cluster():
    # worker processes (tests kill them), configured as the local pool is
    with dask.config.set(LOCAL_POOL_CONFIG):
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                      silence_logs=50) as cluster:
            yield cluster


@pytest.fixture(scope="module")
def client(cluster):
    with distributed.Client(cluster) as client:
        yield client


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_sample_dataset(tmp_path_factory.mktemp("dataset") / "data")


@pytest.fixture(scope="module")
def clean(dataset, client, tmp_path_factory):
    """A batch run from scratch: its folder and returned index."""
    out = tmp_path_factory.mktemp("clean") / "out"
    return out, rigidseg.batch(dataset, out, client=client, progress=False)


def _copy(out: Path, tmp_path: Path) -> Path:
    target = tmp_path / "out"
    shutil.copytree(out, target)
    return target


def _summary(folder: Path) -> dict:
    data = json.loads((folder / "summary.json").read_text())
    data.pop("timings")
    return data


def _same_result(a: Path, b: Path) -> bool:
    """Same labels, motions and summary (all but the timings)."""
    for name in ("labels.npz", "motions.npz"):
        with np.load(a / name) as x, np.load(b / name) as y:
            if sorted(x.files) != sorted(y.files) or not all(np.array_equal(x[k], y[k]) for k in x.files):
                return False
    return _summary(a) == _summary(b)


def _events(out: Path, kind: str):
    return [e["name"] for e in read_log(Layout(out)) if e["event"] == kind]


def _statuses(index) -> dict:
    return dict(zip(index["name"], index["status"]))


# ----------------------------------------------------------------------------- the index
def test_index_lists_every_sequence_with_its_measures(clean, dataset):
    out, index = clean
    assert list(index["name"]) == sorted(GOOD + list(FAILED), key=lambda n: (n.split("-")[0], n))
    assert _statuses(index) == {**{n: "done" for n in GOOD}, **{n: "failed" for n in FAILED}}
    assert index.set_index("name")["collision_of"].dropna().to_dict() == {"walk-2": "walk"}
    rows = index.set_index("name")
    for name in GOOD:
        row, source = rows.loc[name], SOURCES[name]
        fig = articulated_figure(num_vertices=source.vertices, num_frames=source.frames, seed=source.seed)
        summary = json.loads((out / name / "summary.json").read_text())
        counts = summary["num_clusters"]
        assert (row["frames"], row["vertices"]) == fig.vertices.shape[:2]
        assert (row["sequence"], row["mode"]) == ("dynamic", "time-varying")
        assert (row["clusters_min"], row["clusters_median"], row["clusters_max"]) == (
            min(counts), float(np.median(counts)), max(counts))
        assert row["seconds"] > 0 and row["peak_memory_mb"] > 0 and pd.isna(row["error"])
        assert pd.isna(row["erms"])  # time-varying results have no ERMS
        if name in WITH_TRUTH:
            seg = rigidseg.Segmentation.load(out / name)
            want = score(np.stack(seg.labels), "time-varying", fig.parts, np.tile(fig.parts, (len(seg), 1)))
            assert (row["fae_mean"], row["fae_worst"], row["vae"], row["ari"]) == pytest.approx(
                (want["fae_mean"], want["fae_worst"], want["vae_mean"], want["ari_mean"]))
            assert Path(row["truth"]).name.endswith("truth.npz")
        else:
            assert rows.loc[name, ["fae_mean", "vae", "ari", "truth"]].isna().all()
    # the files say what the DataFrame says
    on_disk = read_index(out)
    pd.testing.assert_frame_equal(on_disk, index, check_dtype=False)
    pd.testing.assert_frame_equal(pd.read_parquet(out / "index.parquet"), index, check_dtype=False)


def test_failures_are_rows_with_their_one_line_error(clean, dataset):
    out, index = clean
    rows = index.set_index("name")
    for name, message in FAILED.items():
        error = rows.loc[name, "error"]
        assert error.startswith(str(dataset)) and message in error and "\n" not in error
        assert not (out / name).exists()
        assert read_record(Layout(out), name)["status"] == "failed"


@pytest.mark.parametrize("name", ["walk", "kick", "walk-2"])
def test_results_are_what_rigidseg_segment_writes(clean, dataset, tmp_path, name):
    out, index = clean
    source = index.set_index("name").loc[name, "input"]
    assert main(["segment", source, "--out", str(tmp_path / name), "--quiet"]) == 0
    assert sorted(os.listdir(out / name)) == sorted(os.listdir(tmp_path / name))
    assert _same_result(out / name, tmp_path / name)


# ----------------------------------------------------------------------------- resuming
def test_killed_batch_resumes_computing_each_sequence_once(clean, dataset, cluster, client, tmp_path):
    out = tmp_path / "out"
    layout = Layout(out)
    command = [sys.executable, "-m", "rigidseg.cli", "batch", str(dataset), "--out", str(out),
               "--scheduler", cluster.scheduler_address, "--quiet"]
    with open(tmp_path / "stderr.txt", "wb") as err:  # a file: a full pipe would stall the batch
        proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=err)
    deadline = time.monotonic() + 180
    while len(_events(out, "done")) < 3:
        assert proc.poll() is None, (tmp_path / "stderr.txt").read_text()
        assert time.monotonic() < deadline, "the batch did not finish 3 sequences"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL
    assert len(_events(out, "done")) < len(GOOD)  # killed mid-way, not after the end
    # the index the killed batch left lists every sequence, finished or not
    left = _statuses(read_index(out))
    assert sorted(left) == sorted(GOOD + list(FAILED)) and set(left.values()) <= {"done", "failed", "pending"}
    index = rigidseg.batch(dataset, out, client=client, progress=False)
    statuses = _statuses(index)
    assert {n: statuses[n] for n in FAILED} == {n: "failed" for n in FAILED}
    assert {statuses[n] for n in GOOD} == {"done", "skipped"}
    # the tasks the killed client left running finish on the workers; none is computed again
    done = _events(out, "done")
    assert sorted(done) == sorted(GOOD)
    for name in GOOD:
        assert _same_result(out / name, clean[0] / name), name
    assert not [p for p in os.listdir(out) if p.startswith(".") and p != ".batch"]
    assert not os.listdir(layout.running_dir)


def test_partial_and_failed_results_are_redone(clean, dataset, client, tmp_path):
    out = _copy(clean[0], tmp_path)
    layout = Layout(out)
    layout.record("jump").unlink()          # killed between the result's rename and its record
    (out / "nod" / "labels.npz").unlink()   # a result folder someone emptied
    # a write of sway interrupted by the death of its process
    interrupted = ("import os, sys; from rigidseg.atomic import atomic_dir\n"
                   "with atomic_dir(sys.argv[1], overwrite=True) as tmp:\n"
                   "    (tmp / 'labels.npz').write_bytes(b'partial'); os._exit(1)\n")
    assert subprocess.run([sys.executable, "-c", interrupted, str(out / "sway")]).returncode == 1
    stale = [p for p in os.listdir(out) if p.startswith(".sway.")]
    assert stale
    stale_id = read_record(layout, "sway")["row"]["computed_id"]
    (dataset / "sway.npz").touch()          # and sway's input changed since
    index = rigidseg.batch(dataset, out, client=client, progress=False)
    statuses = _statuses(index)
    redone = {"jump", "nod", "sway"}
    assert {n: statuses[n] for n in redone} == {n: "done" for n in redone}
    assert all(statuses[n] == "skipped" for n in GOOD if n not in redone)
    assert sorted(_events(out, "done")) == sorted(GOOD + list(redone))  # the copied log has the clean run's
    assert sorted(_events(out, "failed")) == sorted(list(FAILED) * 2)   # failures are tried again
    assert not [p for p in os.listdir(out) if p.startswith(".sway.")]
    assert read_record(layout, "sway")["row"]["computed_id"] != stale_id
    for name in redone:
        assert _same_result(out / name, clean[0] / name)


def test_changed_parameters_and_inputs_cause_recomputation(clean, dataset, client, tmp_path):
    out = _copy(clean[0], tmp_path)
    before = clean[1].set_index("name")["params_hash"]
    index = rigidseg.batch(dataset, out, client=client, progress=False, mode="global")
    rows = index.set_index("name")
    assert all(rows.loc[n, "status"] == "done" and rows.loc[n, "params_hash"] != before[n] for n in GOOD)
    for name in GOOD:
        assert rigidseg.Segmentation.load(out / name).mode == "global"
    # global results of dynamic meshes carry an ERMS: the streamed one is the whole-sequence one
    seg = rigidseg.Segmentation.load(out / "jump")
    frames = rigidseg.load_sequence(rows.loc["jump", "input"])
    V = np.stack([frames.read(i)[0] for i in range(len(frames))])
    assert rows.loc["jump", "erms"] == pytest.approx(rigid_reconstruction_error(V, seg.labels[0]), rel=1e-9)
    assert rows.loc[GOOD, "erms"].notna().all()

    # an input touched (same bytes, later time): redone, unless --verify compares contents
    st = os.stat(dataset / "bow.npy")
    os.utime(dataset / "bow.npy", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    index = rigidseg.batch(dataset, out, client=client, progress=False, mode="global", verify=True)
    assert all(s == "skipped" for n, s in _statuses(index).items() if n in GOOD)
    index = rigidseg.batch(dataset, out, client=client, progress=False, mode="global")
    assert {n for n, s in _statuses(index).items() if s == "done"} == {"bow"}


def test_manifest_runs_with_overrides_and_the_exit_code_counts_failures(dataset, cluster, tmp_path, capsys):
    (dataset / "m.csv").write_text("input,name,truth,mode,window\n"
                                   "walk,walk-obj,walk/truth.npz,,\n"
                                   "jump.npz,,,global,4\n"
                                   "broken.anime,,,,\n")
    out = tmp_path / "out"
    argv = ["batch", str(dataset / "m.csv"), "--out", str(out), "--scheduler", cluster.scheduler_address]
    assert main(argv) == 1
    captured = capsys.readouterr()
    assert "3 sequences: 2 done, 0 skipped (unchanged), 1 failed" in captured.out
    assert "failed: broken: " in captured.err
    rows = read_index(out).set_index("name")
    assert list(rows.index) == ["walk-obj", "jump", "broken"]
    assert rows.loc["walk-obj", "fae_mean"] >= 0 and rows.loc["walk-obj", "mode"] == "time-varying"
    assert rows.loc["jump", "mode"] == "global" and rows.loc["jump", "erms"] >= 0
    assert json.loads((out / "jump" / "summary.json").read_text())["params"]["window"] == 4
    # the same rows as JSON are the same tasks: nothing to compute again
    (dataset / "m.json").write_text(json.dumps({"sequences": [
        {"input": "walk", "name": "walk-obj", "truth": "walk/truth.npz"},
        {"input": "jump.npz", "params": {"mode": "global", "window": 4}},
        {"input": "broken.anime"}]}))
    assert main([*argv[:1], str(dataset / "m.json"), *argv[2:], "--quiet"]) == 1
    assert _statuses(read_index(out)) == {"walk-obj": "skipped", "jump": "skipped", "broken": "failed"}


# ----------------------------------------------------------------------------- the engine
def _dies_or_hangs(spec):
    """Stand-in task: "once" kills its worker on the first attempt, "always" on every
    attempt, "slow" never ends; the others run normally."""
    import os
    import pathlib
    import time

    from rigidseg.batch.layout import Layout
    from rigidseg.batch.records import write_running
    from rigidseg.batch.task import run_sequence, worker_name

    seen = pathlib.Path(spec.out).parent / f"seen-{spec.name}"
    if spec.name in ("once", "always", "slow") and not (spec.name == "once" and seen.exists()):
        seen.touch()
        write_running(Layout(pathlib.Path(spec.out)), spec.name, {"key": spec.key, "worker": worker_name()})
        if spec.name == "slow":
            time.sleep(3600)
        os._exit(1)
    return run_sequence(spec)


def test_a_task_whose_worker_died_is_resubmitted_once(dataset, client, tmp_path, monkeypatch):
    (dataset / "deaths.csv").write_text("input,name\nnod.anime,once\nbow.npy,always\nwalk.npz,fine\n")
    monkeypatch.setattr(task_module, "run_sequence", _dies_or_hangs)
    index = rigidseg.batch(dataset / "deaths.csv", tmp_path / "out", client=client, progress=False)
    assert _statuses(index) == {"once": "done", "always": "failed", "fine": "done"}
    assert re.fullmatch(r"its worker died twice while computing it \(last worker tcp://[\d.:]+\)",
                        index.set_index("name").loc["always", "error"])
    assert sorted(_events(tmp_path / "out", "done")) == ["fine", "once"]
    client.wait_for_workers(2, timeout=120)  # the restarted workers are back for the next tests


def test_a_task_running_past_its_timeout_is_recorded_as_failed(client, tmp_path, monkeypatch):
    from rigidseg.datasets.synthetic import two_boxes

    V, F, _ = two_boxes(num_frames=6)
    (tmp_path / "data").mkdir()
    np.savez(tmp_path / "data" / "slow.npz", vertices=V, faces=F)
    np.savez(tmp_path / "data" / "fine.npz", vertices=V, faces=F)
    monkeypatch.setattr(task_module, "run_sequence", _dies_or_hangs)
    # far above the small sequence's run time, so that only the stand-in exceeds it
    index = rigidseg.batch(tmp_path / "data", tmp_path / "out", client=client, progress=False, task_timeout=5)
    assert _statuses(index) == {"fine": "done", "slow": "failed"}
    error = index.set_index("name").loc["slow", "error"]
    worker = re.fullmatch(r"timed out after 5 s \(--task-timeout\) on worker (tcp://[\d.:]+)", error).group(1)
    assert read_record(Layout(tmp_path / "out"), "slow")["status"] == "failed"
    # the hung worker's process was ended: its nanny started a new one, at a new address
    deadline = time.monotonic() + 120
    while worker in client.scheduler_info()["workers"] or len(client.scheduler_info()["workers"]) < 2:
        assert time.monotonic() < deadline, "the timed-out task's worker was not replaced"
        time.sleep(0.2)


def test_dask_config_names_the_scheduler(dataset, cluster, tmp_path, capsys):
    config = tmp_path / "dask.yaml"
    config.write_text(f"scheduler-address: {cluster.scheduler_address}\n")
    (dataset / "one.csv").write_text("input\nnod.anime\n")
    assert main(["batch", str(dataset / "one.csv"), "--out", str(tmp_path / "out"), "--dask-config", str(config),
                 "--quiet"]) == 0
    assert _statuses(read_index(tmp_path / "out")) == {"nod": "done"}
    config.write_text("distributed:\n  comm:\n    timeouts:\n      connect: 1s\n"
                      "scheduler-address: tcp://127.0.0.1:9\n")
    assert main(["batch", str(dataset / "one.csv"), "--out", str(tmp_path / "o2"), "--dask-config", str(config)]) == 2
    err = capsys.readouterr().err
    assert "cannot connect to the Dask scheduler at tcp://127.0.0.1:9" in err and err.count("\n") == 1


# ----------------------------------------------------------------------------- the report
def test_report_links_every_finished_sequence_to_its_viewer(clean, tmp_path, capsys):
    out = _copy(clean[0], tmp_path)
    assert main(["batch", "--report", str(out), "--quiet"]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].split()[:3] == ["name", "status", "frames"] and len(table) == 2 + 12 + 2
    assert table[-1] == "12 sequences: 10 done, 2 failed"
    page = (out / "report.html").read_text()
    body = page.split("<tbody>")[1].split("</tbody>")[0]
    assert body.count("<tr") == 12
    for name in GOOD:
        assert (out / name / "view.html").is_file() and f'href="{name}/view.html"' in body
    for name in FAILED:
        assert f'href="{name}/view.html"' not in body
    assert page.count("<svg") == 2  # clusters per frame, FAE (no ERMS in time-varying mode)
    assert "<script src" not in page and "http" not in page.split("<body>")[1].replace('xmlns="http', "")
