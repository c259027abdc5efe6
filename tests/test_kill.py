"""Kill safety: ``rigidseg segment`` killed with SIGKILL at a random moment (20 seeds:
ten anywhere in the run, ten inside the writing of the result) leaves ``--out`` holding a
complete result or nothing, and the next run succeeds and leaves no temporary behind."""
from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import rigidseg
from test_hardening import boxes, frames_folder, leftovers

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs POSIX signals")


def segment_command(frames, out, overwrite):
    # --export-meshes: a long write phase, so that kills land inside it too
    return [sys.executable, "-m", "rigidseg.cli", "segment", str(frames), "--out", str(out), "--mode", "global",
            "--export-meshes", "--quiet"] + (["--overwrite"] if overwrite else [])


def labels_of(out):
    return [np.asarray(lab) for lab in rigidseg.Segmentation.load(out).labels]


def test_sigkill_at_random_moments_leaves_a_complete_result_or_nothing(tmp_path):
    from rigidseg import cli

    V, F = boxes(num_frames=8, resolution=5)
    frames = frames_folder(tmp_path / "frames", V, F)
    out = tmp_path / "r"
    started = time.monotonic()
    subprocess.run(segment_command(frames, out, False), check=True, timeout=600)
    duration = time.monotonic() - started  # of a whole run, interpreter start included
    reference = labels_of(out)
    outcomes = []
    for seed in range(20):
        rng = random.Random(seed)
        fresh = seed % 2 == 1  # odd seeds write a new result, even ones replace the previous
        if fresh and out.exists():
            shutil.rmtree(out)
        proc = subprocess.Popen(segment_command(frames, out, not fresh), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        if seed < 10:  # anywhere in the run
            time.sleep(rng.uniform(0.05, 1.1) * duration)
        else:  # inside the write: once the result's temporary folder exists
            part = f".r.{proc.pid}."
            while proc.poll() is None and not any(p.name.startswith(part) for p in tmp_path.iterdir()):
                time.sleep(0.001)
            time.sleep(rng.uniform(0.0, 0.02))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        if out.exists():  # the previous result, or the new one complete
            got = labels_of(out)
            assert len(got) == len(reference) and all(np.array_equal(a, b) for a, b in zip(got, reference)), seed
            assert len(list((out / "meshes").glob("*.ply"))) == len(reference), seed
        else:  # nothing; a replaced result may only be missing while it waits in an .old folder
            assert fresh or any(n.endswith(".old") for n in leftovers(tmp_path, "r")), seed
        outcomes.append(("kept" if out.exists() else "none", bool(leftovers(tmp_path, "r"))))
        assert cli.main(segment_command(frames, out, out.exists())[3:]) == 0, seed  # the next run, here
        assert not leftovers(tmp_path, "r"), (seed, leftovers(tmp_path, "r"))
        assert all(np.array_equal(a, b) for a, b in zip(labels_of(out), reference))
    print(f"\nkills: {outcomes}")
    assert os.path.isdir(out)
