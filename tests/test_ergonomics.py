"""Progress stage by stage, the command line's --mesh/--fps, and the Python surface in a
notebook: compact reprs, typed returns, clear errors and notes about the input."""
from __future__ import annotations

import json
import struct
import subprocess
import sys
import typing

import numpy as np
import pytest

import rigidseg
from rigidseg.errors import InputError
from rigidseg.progress import ProgressBar, report
from rigidseg.datasets.synthetic import articulated_figure, two_boxes


@pytest.fixture(scope="module")
def figure():
    return articulated_figure(num_vertices=800, num_frames=10)


@pytest.mark.parametrize("mode, later", [("global", ["whole-sequence stage", "cluster motions"]),
                                         ("time-varying", ["whole-sequence stage", "window merges"])])
def test_every_stage_reports_with_its_name(figure, mode, later):
    calls = []
    rigidseg.segment(figure.vertices, faces=figure.faces, mode=mode,
                     progress=lambda done, total, stage: calls.append((stage, done, total)))
    frames = [c for c in calls if c[0] == "frames"]
    assert [d for _, d, _ in frames] == list(range(1, 11)) and {t for _, _, t in frames} == {10}
    after = calls[len(frames):]
    assert after == [(s, d, 1) for s in later for d in (0, 1)]  # each later stage: started, then done
    two = []
    rigidseg.segment(figure.vertices, faces=figure.faces, mode=mode, progress=lambda d, t: two.append((d, t)))
    assert two[:10] == [(k, 10) for k in range(1, 11)]  # a two-argument callback still works


def test_progress_bar_names_the_stage_and_moves_while_it_is_silent(capsys):
    import time

    with ProgressBar(enabled=True, refresh=0.05) as bar:
        for k in range(1, 4):
            report(bar, k, 3, "frames")
        report(bar, 0, 1, "whole-sequence stage")
        time.sleep(0.3)
        report(bar, 1, 1, "whole-sequence stage")
    err = capsys.readouterr().err
    assert "frames: 100%" in err and "3/3" in err
    stage = [s for s in err.replace("\r", "\n").splitlines() if s.startswith("whole-sequence stage")]
    assert len(stage) >= 3 and stage[-1].endswith("done")  # redrawn while silent, then marked done


def test_cli_progress_covers_the_whole_run(tmp_path):
    V, F, _ = two_boxes(num_frames=8)
    np.savez(tmp_path / "boxes.npz", vertices=V, faces=F)
    run = subprocess.run([sys.executable, "-m", "rigidseg.cli", "segment", str(tmp_path / "boxes.npz"), "--out",
                          str(tmp_path / "r"), "--mode", "global", "--progress"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    for stage in ("frames", "whole-sequence stage", "cluster motions"):
        assert stage in run.stderr


def _write_pc2(path, frames):
    frames = np.asarray(frames, dtype="<f4")
    with open(path, "wb") as fh:
        fh.write(b"POINTCACHE2\0" + struct.pack("<iiffi", 1, frames.shape[1], 0.0, 1.0, frames.shape[0]))
        fh.write(frames.tobytes())


def test_segment_takes_mesh_and_fps_and_records_them(tmp_path):
    import trimesh

    V, F, _ = two_boxes(num_frames=6)
    _write_pc2(tmp_path / "cache.pc2", V)
    trimesh.Trimesh(V[0], F, process=False).export(tmp_path / "faces.obj")
    cli = [sys.executable, "-m", "rigidseg.cli"]
    run = subprocess.run(cli + ["segment", str(tmp_path / "cache.pc2"), "--out", str(tmp_path / "r")],
                         capture_output=True, text=True)
    assert run.returncode == 2 and "--mesh" in run.stderr  # the error names the option, which now exists
    run = subprocess.run(cli + ["segment", str(tmp_path / "cache.pc2"), "--mesh", str(tmp_path / "faces.obj"),
                                "--out", str(tmp_path / "r"), "--quiet"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["input_options"] == {"mesh": str((tmp_path / "faces.obj").resolve())}
    run = subprocess.run(cli + ["view", str(tmp_path / "r"), "--quiet"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr  # view finds the faces through summary.json

    from rigidseg.export.writers import write_gltf

    seq = rigidseg.load_sequence(V, faces=F)
    write_gltf(rigidseg.segment(seq, mode="global"), seq, tmp_path / "boxes.glb", fps=10)
    run = subprocess.run(cli + ["segment", str(tmp_path / "boxes.glb"), "--fps", "20", "--out", str(tmp_path / "g"),
                                "--quiet", "--window", "3"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    summary = json.loads((tmp_path / "g" / "summary.json").read_text())
    assert len(summary["frames"]) == 11 and summary["input_options"] == {"fps": 20.0}  # 0.5 s at 20 fps


def test_reprs_are_compact(figure):
    seg = rigidseg.segment(figure.vertices, faces=figure.faces, mode="global")
    text = repr(seg[0])
    assert len(text) < 300 and "\n" not in text and "array" not in text
    assert f"num_clusters={seg.num_clusters[0]}" in text and "to_next=" in text
    assert "no transform" in repr(seg[-1].motion)


def test_returns_are_typed():
    from rigidseg.segmentation import Segmentation

    trimesh = pytest.importorskip("trimesh")
    namespace = {"trimesh": trimesh, "Union": typing.Union}
    assert typing.get_type_hints(Segmentation.to_trimesh, globalns=namespace)["return"] is trimesh.Trimesh
    assert Segmentation.to_open3d.__annotations__["return"] == "open3d.geometry.TriangleMesh"


def test_to_open3d(figure):
    o3d = pytest.importorskip("open3d", reason="Open3D is optional")
    seq = rigidseg.load_sequence(figure.vertices, faces=figure.faces)
    seg = rigidseg.segment(seq, mode="global")
    mesh = seg.to_open3d(3, sequence=seq)
    assert isinstance(mesh, o3d.geometry.TriangleMesh) and mesh.has_vertex_normals()
    np.testing.assert_allclose(np.asarray(mesh.vertices), figure.vertices[3])


def test_to_open3d_without_open3d_names_it(figure, monkeypatch):
    seq = rigidseg.load_sequence(figure.vertices, faces=figure.faces)
    seg = rigidseg.segment(seq, mode="global")
    monkeypatch.setitem(sys.modules, "open3d", None)
    with pytest.raises(InputError, match="to_open3d needs Open3D: pip install open3d"):
        seg.to_open3d(0, sequence=seq)


def _mixed():
    """Frames 0-2 of one box pair, 3-5 with a vertex more: two connectivities."""
    V, F, _ = two_boxes(num_frames=6)
    frames = [(V[k], F) for k in range(3)]
    frames += [(np.vstack([V[k], V[k][:1] + 1e-3]), np.vstack([F, [[F[0, 0], F[0, 1], len(V[k])]]]))
               for k in range(3, 6)]
    return frames


def test_mixed_vertex_counts_with_dynamic_is_a_clear_error():
    with pytest.raises(InputError, match=r"frame 3 .*has 363 vertices, the first frame has 362.*dynamic sequence"):
        rigidseg.segment(_mixed(), sequence="dynamic")


def test_auto_says_why_it_treats_the_input_as_unconstrained(capsys):
    seg = rigidseg.segment(_mixed(), sequence="auto", window=3)
    assert seg.sequence == "unconstrained"
    lines = [l for l in capsys.readouterr().err.splitlines() if "unconstrained" in l]
    assert len(lines) == 1
    assert "treating the input as an unconstrained sequence" in lines[0] and "363 vertices" in lines[0]


def test_png_residual_plot_of_many_clusters_colours_the_largest(tmp_path):
    from rigidseg.viz.plots import HIGHLIGHTED, LEGEND_MAX, highlighted

    few = [np.array([1.0, 2.0])] * LEGEND_MAX
    assert highlighted(few) == list(range(LEGEND_MAX))
    many = [np.array([float(i % 7), np.nan]) for i in range(20)] + [np.array([np.nan, np.nan])]
    chosen = highlighted(many)
    peaks = sorted(float(i % 7) for i in range(20))
    assert sorted(many[i][0] for i in chosen) == peaks[-HIGHLIGHTED:]  # the largest peaks; all-NaN never


@pytest.mark.parametrize("progress", [True, 1, "bar"])
def test_a_progress_that_is_not_callable_is_named(figure, progress):
    with pytest.raises(InputError, match=r"progress must be a callable .* got " + type(progress).__name__):
        rigidseg.segment(figure.vertices, faces=figure.faces, mode="global", progress=progress)
