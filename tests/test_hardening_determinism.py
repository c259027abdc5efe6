"""Determinism: the same input and parameters give bit-identical result files across
runs and across OpenMP thread counts (OMP_NUM_THREADS=1 and 2)."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from rigidseg.datasets.synthetic import articulated_figure

MODES = [("global",), ("time-varying",), ("time-varying", "--set", "time_varying_method=stream")]


@pytest.fixture(scope="module")
def figure_file(tmp_path_factory):
    fig = articulated_figure(num_vertices=1500, num_frames=12, blend=0.1)
    path = tmp_path_factory.mktemp("determinism") / "figure.npz"
    np.savez(path, vertices=fig.vertices, faces=fig.faces)
    return path


def run(figure_file, out, threads, mode):
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    r = subprocess.run([sys.executable, "-m", "rigidseg.cli", "segment", str(figure_file), "--out", str(out),
                        "--mode", *mode, "--quiet"], capture_output=True, text=True, env=env, timeout=900)
    assert r.returncode == 0, r.stderr
    arrays = {}
    for name in ("labels.npz", "motions.npz"):
        with np.load(out / name) as z:
            arrays.update({f"{name}:{k}": z[k] for k in z.files})
    return arrays


@pytest.mark.parametrize("mode", MODES, ids=lambda m: "-".join(m))
def test_results_are_bit_identical_across_runs_and_thread_counts(figure_file, tmp_path, mode):
    runs = [run(figure_file, tmp_path / f"r{i}", threads, mode) for i, threads in enumerate((2, 2, 1))]
    first = runs[0]
    assert any(k.startswith("motions.npz:to_next/") for k in first)
    for other in runs[1:]:
        assert other.keys() == first.keys()
        for k in first:
            assert first[k].dtype == other[k].dtype and first[k].tobytes() == other[k].tobytes(), k
