"""The Blender add-on, installed from the zip `rigidseg blender-addon` writes and run
headless with ``bpy`` (``tests/blender/addon_check.py``) on a shape-keyed mesh."""
from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import rigidseg
from rigidseg.colors import linear_colors
from rigidseg.datasets.synthetic import articulated_figure

HERE = Path(__file__).resolve().parent


def test_addon_zip_holds_the_addon(tmp_path):
    run = subprocess.run([sys.executable, "-m", "rigidseg.cli", "blender-addon", "--out", str(tmp_path / "a.zip")],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    with zipfile.ZipFile(tmp_path / "a.zip") as zf:
        assert zf.namelist() == ["rigidseg_addon/__init__.py"]
        source = zf.read("rigidseg_addon/__init__.py").decode()
    assert "bl_info" in source and "def register" in source
    bad = subprocess.run([sys.executable, "-m", "rigidseg.cli", "blender-addon", "--out", str(tmp_path / "a.tar")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "written as a .zip" in bad.stderr


def test_addon_segments_colours_and_rigs_the_active_mesh(blender_python, tmp_path):
    from rigidseg.cli.blender_addon import write_addon_zip

    fig = articulated_figure(num_vertices=1200, num_frames=12, blend=0.04)
    V = fig.vertices.astype(np.float32).astype(np.float64)  # what Blender's shape keys hold
    np.savez(tmp_path / "figure.npz", vertices=V, faces=fig.faces)
    addon = write_addon_zip(tmp_path / "rigidseg_addon.zip")
    env = {"BLENDER_USER_RESOURCES": str(tmp_path / "blender-user"), "PATH": "/usr/bin:/bin"}
    run = subprocess.run([blender_python, str(HERE / "blender" / "addon_check.py"), str(addon),
                          str(tmp_path / "figure.npz"), str(tmp_path / "out.npz")],
                         capture_output=True, text=True, timeout=600, env=env)
    assert run.returncode == 0, (run.stdout + run.stderr)[-3000:]
    assert (tmp_path / "blender-user").is_dir()  # installed there, not into the user's Blender
    got = np.load(tmp_path / "out.npz")
    ref = rigidseg.segment(V, faces=fig.faces, mode="global")
    np.testing.assert_array_equal(got["labels"], ref.labels[0])   # the same parts as outside Blender
    assert int(got["bones"]) == int(got["clusters"]) == ref.num_clusters[0]
    np.testing.assert_allclose(got["colors"][:, :3], linear_colors(got["labels"]), atol=1e-6)
    # the rigid copy plays the rigid model: each part moved by its transform from frame 0
    index = {int(c): i for i, c in enumerate(ref.global_cluster_ids)}
    M = ref.global_transforms[[index[int(l)] for l in ref.labels[0]]]            # (V, frames, 4, 4)
    model = np.einsum("vkij,vj->kvi", M[..., :3, :3], V[0]) + M[..., :3, 3].transpose(1, 0, 2)
    diag = float(np.linalg.norm(np.ptp(V[0], axis=0)))
    assert np.abs(got["played"] - model).max() < 1e-5 * diag
    assert np.abs(model - V).max() < 0.05 * diag  # the soft skin: the rigid model's own error
