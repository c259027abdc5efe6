"""The HTML viewer: its content, and the page opened for real in headless Chromium."""
from __future__ import annotations

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

import rigidseg
from rigidseg.errors import InputError
from rigidseg.synthetic import articulated_figure
from rigidseg.view import build_view, grid_decimation, view_data, write_view

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "chrome")


@pytest.fixture(scope="module")
def figure():
    return articulated_figure(num_vertices=1200, num_frames=12)


@pytest.fixture(scope="module")
def results(figure):
    seq = rigidseg.load_sequence(figure.vertices, faces=figure.faces)
    return {mode: rigidseg.segment(seq, mode=mode) for mode in ("global", "time-varying")}, seq


def _page_data(page: str) -> dict:
    m = re.search(r'<script id="rigidseg-data" type="application/json">(.*?)</script>', page, re.S)
    return json.loads(m.group(1).replace("<\\/", "</"))


def test_page_is_self_contained(results, figure):
    segs, seq = results
    page = build_view(segs["time-varying"], seq, truth=figure.parts)
    assert "http://" not in page and "https://" not in page  # nothing fetched: works offline
    assert "<script src" not in page
    data = _page_data(page)
    assert len(data["frames"]) == len(seq)
    assert data["plots"]["fae"] is not None and len(data["plots"]["fae"]) == len(seq)
    # colours are the ones of the PLY export, per cluster id
    from rigidseg.export import cluster_colors

    for item in data["palette"]:
        assert item["color"] == "#%02x%02x%02x" % tuple(cluster_colors(np.array([item["id"]]))[0])


def test_stride_and_decimation_are_stated(results):
    segs, seq = results
    data = view_data(segs["global"], seq, max_faces=300, max_frames=5)
    assert data["stride"] == 3
    assert [f["index"] for f in data["frames"]] == [0, 3, 6, 9, 11]
    assert data["meshes"][0]["num_faces"] <= 300
    notes = " ".join(data["notes"])
    assert "decimated" in notes and "every 3th frame" in notes


def test_grid_decimation_keeps_a_valid_mesh(figure):
    cell, count, faces = grid_decimation(figure.vertices[0], figure.faces, 400)
    assert 0 < len(faces) <= 400
    assert faces.min() >= 0 and faces.max() == count - 1
    assert cell.shape == (figure.vertices.shape[1],) and cell.max() == count - 1
    assert grid_decimation(figure.vertices[0], figure.faces, 10**6) is None


def test_wrong_geometry_is_refused(results, figure):
    segs, _ = results
    other = rigidseg.load_sequence(figure.vertices[:, :-5], faces=figure.faces[:10])
    with pytest.raises(InputError, match="vertices, the result labels"):
        build_view(segs["global"], other)
    with pytest.raises(InputError, match="frames, the result"):
        build_view(segs["global"], rigidseg.load_sequence(figure.vertices[:3], faces=figure.faces))


def _chromium():
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("no Chromium found (Debian: apt-get install chromium): browser test skipped")


def _run_chromium(binary, args, tmp_path):
    cmd = [binary, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
           "--no-first-run", "--disable-dev-shm-usage", f"--user-data-dir={tmp_path / 'profile'}",
           "--virtual-time-budget=5000"] + args
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("mode", ["global", "time-varying"])
def test_page_renders_in_headless_chromium(results, figure, tmp_path, mode):
    from PIL import Image

    binary = _chromium()
    segs, seq = results
    page = write_view(segs[mode], seq, tmp_path / "view.html", truth=figure.parts)
    url = page.resolve().as_uri()

    dom = _run_chromium(binary, ["--dump-dom", url], tmp_path)
    assert dom.returncode == 0, dom.stderr[-2000:]
    body = re.search(r"<body[^>]*>", dom.stdout).group(0)
    errors = re.search(r'<div id="rigidseg-errors"[^>]*>(.*?)</div>', dom.stdout, re.S)
    assert "data-rigidseg-error" not in body, errors.group(1) if errors else body
    assert 'data-rigidseg-status="ready"' in body  # the viewer script ran to its end
    assert f"{segs[mode].num_clusters[0]} cluster" in dom.stdout  # legend filled

    shot = tmp_path / "shot.png"
    run = _run_chromium(binary, ["--window-size=1200,900", f"--screenshot={shot}", url], tmp_path)
    assert run.returncode == 0 and shot.is_file(), run.stderr[-2000:]
    image = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert image.std() > 10  # not blank
    # the mesh canvas shows cluster colours (saturated pixels), not just the page chrome
    saturation = image.max(axis=2) - image.min(axis=2)
    assert (saturation > 60).sum() > 2000
