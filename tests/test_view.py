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
from rigidseg.datasets.synthetic import articulated_figure
from rigidseg.viz.view import build_view, grid_decimation, view_data, write_view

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
    from rigidseg.colors import cluster_colors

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


# ----------------------------------------------------------------------------- in a live page
def _browser():
    from chromium import Browser, find_chromium

    binary = find_chromium()
    if binary is None:
        pytest.skip("no Chromium found (Debian: apt-get install chromium): browser test skipped")
    return Browser(binary)


def _page_errors(browser):
    return browser.evaluate("(window.rigidsegErrors || []).join('; ')")


@pytest.mark.parametrize("mode, max_frames", [("global", 5), ("time-varying", 150), ("time-varying", 5)])
def test_page_decodes_every_frame_exactly(results, tmp_path, mode, max_frames):
    """The delta and rigid-prediction coding is lossless: the page's 16-bit positions are
    the quantised input (consecutive frames, strided global frames, strided deltas)."""
    segs, seq = results
    data = view_data(segs[mode], seq, max_frames=max_frames)
    page = write_view(segs[mode], seq, tmp_path / "view.html", max_frames=max_frames)
    lo, rng = np.array(data["lo"]), np.array(data["range"])
    codes = {fr["code"] for fr in data["frames"][1:]}
    assert codes == ({2} if mode == "global" or max_frames == 150 else {1})
    with _browser() as browser:
        browser.open(page.resolve().as_uri())
        browser.wait_ready()
        assert _page_errors(browser) == ""
        for i, fr in enumerate(data["frames"]):
            want = np.round((seq.read(fr["index"])[0] - lo) / (rng / 65535.0)).ravel()
            got = np.array(browser.evaluate(f"rigidsegViewer.quantised({i})"))
            np.testing.assert_array_equal(got, want)


def test_picking_names_the_cluster_under_the_cursor(results, tmp_path):
    segs, seq = results
    seg = segs["time-varying"]
    page = write_view(seg, seq, tmp_path / "view.html")
    with _browser() as browser:
        browser.open(page.resolve().as_uri())
        browser.wait_ready()
        browser.evaluate("rigidsegViewer.seek(3)")
        hit = browser.evaluate("rigidsegViewer.pick(400, 280)")  # the middle of the 800x560 canvas
        assert hit is not None and hit["frame"] == 3
        labels = np.asarray(seg.labels[3])
        assert hit["cluster"] == labels[hit["vertex"]]
        assert hit["size"] == int((labels == hit["cluster"]).sum())
        m = seg.motions[3]
        assert hit["residual"] == pytest.approx(float(m.residual[list(m.cluster_ids).index(hit["cluster"])]))
        assert browser.evaluate("rigidsegViewer.pick(2, 2)") is None  # the background
        # the picked vertex is the nearest to the camera along the ray: seen from the other side, another
        browser.evaluate("rigidsegViewer.camera().yaw += Math.PI")
        behind = browser.evaluate("rigidsegViewer.pick(400, 280)")
        assert behind is not None and behind["vertex"] != hit["vertex"]


def test_many_series_show_the_selected_cluster_only(figure, tmp_path):
    """More than 12 residual series: the plot says how to show one, and shows the chosen one."""
    from rigidseg.params import Params
    from rigidseg.dynamic.motions import frame_motion
    from rigidseg.segmentation import FrameMotion, Segmentation

    seq = rigidseg.load_sequence(figure.vertices, faces=figure.faces)
    labels = (np.arange(figure.vertices.shape[1]) * 20 // figure.vertices.shape[1]).astype(np.int32)
    N = len(figure.vertices)
    motions = [frame_motion(figure.vertices[k], figure.vertices[k + 1], labels) for k in range(N - 1)]
    motions.append(FrameMotion(cluster_ids=np.unique(labels)))
    seg = Segmentation(keys=list(seq.keys), labels=[labels] * N, num_clusters=[20] * N, motions=motions,
                       events=[], params=Params(), mode="time-varying", sequence="dynamic")
    page = write_view(seg, seq, tmp_path / "view.html")
    with _browser() as browser:
        browser.open(page.resolve().as_uri())
        browser.wait_ready()
        hints = "document.querySelectorAll('.hint')[1].textContent"
        assert browser.evaluate(hints).startswith("20 clusters: click a cluster")
        browser.evaluate("rigidsegViewer.select(7)")
        assert "showing cluster 7" in browser.evaluate(hints)


def test_webgl_frame_rate_at_15k_vertices_is_reported(tmp_path, record_property):
    """200 frames of 15k vertices shown without decimation, played by its slider once per
    requestAnimationFrame: the frame rate is reported, not asserted (bench/bench_view.py
    compares it with the canvas renderer's in one run)."""
    from chromium import PLAY_FPS

    from rigidseg.params import Params
    from rigidseg.dynamic.stages import global_motions
    from rigidseg.segmentation import Segmentation

    fig = articulated_figure(num_vertices=15000, num_frames=200)
    labels = fig.parts.astype(np.int32)
    ids, T, motions = global_motions(lambda k: fig.vertices[k], 200, labels)
    seg = Segmentation(keys=[f"f{k}" for k in range(200)], labels=[labels] * 200, num_clusters=[10] * 200,
                       motions=motions, events=[], params=Params(), mode="global", sequence="dynamic",
                       global_cluster_ids=ids, global_transforms=T)
    seq = rigidseg.load_sequence(fig.vertices, faces=fig.faces)
    page = write_view(seg, seq, tmp_path / "view.html", max_faces=10**6, max_frames=10**6)
    with _browser() as browser:
        browser.open(page.resolve().as_uri())
        browser.wait_ready()
        assert _page_errors(browser) == ""
        assert browser.evaluate("document.getElementById('slider').max") == "199"
        fps = float(browser.evaluate(PLAY_FPS.replace("SECONDS", "3")))
    record_property("webgl_fps_15k", fps)
    print(f"\nviewer: {fps:.1f} frames/s at {fig.vertices.shape[1]} vertices, {len(fig.faces)} faces, "
          f"page {page.stat().st_size / 1e6:.2f} MB")
    assert fps > 0
