"""Headless pictures: the rasterizer, the render command, PNG plots."""
from __future__ import annotations

import numpy as np
import pytest

import rigidseg
from rigidseg.errors import InputError
from rigidseg.colors import cluster_colors
from rigidseg.viz.render import Camera, parse_frame_list, rasterize, render_frame
from rigidseg.datasets.synthetic import articulated_figure, two_boxes

Image = pytest.importorskip("PIL.Image", reason="Pillow is in the test extra")


def test_nearest_triangle_wins_whatever_the_order():
    # two overlapping triangles facing the camera; the near one (z = 1) must cover the far one
    pixels = np.array([[10, 10], [90, 10], [50, 90], [10, 10], [90, 10], [50, 90]], dtype=float)
    depth = np.array([5, 5, 5, 1, 1, 1], dtype=float)
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    rgb = np.array([[255, 0, 0], [0, 0, 255]], dtype=np.uint8)
    for order in ([0, 1], [1, 0]):
        image = rasterize(pixels, depth, faces[order], rgb[order], 100, 100, max_candidates=500)
        assert tuple(image[40, 50]) == (0, 0, 255)
        assert tuple(image[2, 2]) == (255, 255, 255)


def test_render_frame_shows_every_cluster():
    V, F, parts = two_boxes(num_frames=2)
    labels = np.where(parts < 0, 0, parts)
    image = render_frame(V[1], F, labels, Camera.fit([V[1]]), size=(200, 150), caption="boxes")
    assert image.size == (200, 150)
    px = np.asarray(image).reshape(-1, 3).astype(float)
    assert px.std() > 10
    for c in cluster_colors(np.array([0, 1])).astype(float):
        # some pixel is the cluster colour, shaded (a positive multiple of it)
        scale = (px @ c) / (c @ c)
        close = np.linalg.norm(px - scale[:, None] * c, axis=1) < 12
        assert (close & (scale > 0.3)).sum() > 50
    with pytest.raises(InputError, match="labels has"):
        render_frame(V[1], F, labels[:-1], Camera.fit([V[1]]))


def test_parse_frame_list():
    assert parse_frame_list("0,10,-1", 20) == [0, 10, 19]
    assert parse_frame_list("0:6:2", 20) == [0, 2, 4]
    assert parse_frame_list(None, 3) == [0, 1, 2]
    with pytest.raises(InputError, match="frame 25 does not exist"):
        parse_frame_list("25", 20)
    with pytest.raises(InputError, match="indices like"):
        parse_frame_list("a,b", 20)


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    from rigidseg.cli import main

    tmp = tmp_path_factory.mktemp("render")
    fig = articulated_figure(num_vertices=800, num_frames=8)
    np.savez(tmp / "frames.npz", vertices=fig.vertices, faces=fig.faces)
    np.save(tmp / "parts.npy", fig.parts)
    assert main(["segment", str(tmp / "frames.npz"), "--out", str(tmp / "res"), "--quiet"]) == 0
    return tmp


def test_render_command(result):
    from rigidseg.cli import main

    out = result / "pictures"
    assert main(["render", str(result / "res"), "--frames", "0,3,7", "--gif", "--size", "160x120",
                 "--out", str(out), "--plots", "--truth", str(result / "parts.npy"), "--quiet"]) == 0
    pngs = sorted(p.name for p in out.glob("frames-*.png"))
    assert pngs == ["frames-00000.png", "frames-00003.png", "frames-00007.png"]
    with Image.open(out / "frames-00003.png") as im:
        assert im.size == (160, 120)
        assert np.asarray(im.convert("RGB")).std() > 10
    with Image.open(out / "animation.gif") as gif:
        assert gif.n_frames == 3
    for name in ("clusters.png", "residuals.png", "fae.png"):
        with Image.open(out / name) as im:
            assert im.size[0] > 300


def test_render_errors(result, tmp_path):
    from rigidseg.cli import main

    assert main(["render", str(result / "res"), "--frames", "99", "--out", str(tmp_path)]) == 2
    assert main(["render", str(result / "res"), "--frames", "0", "--gif", "--out", str(tmp_path)]) == 2
    V, F, _ = two_boxes(num_frames=6)
    rigidseg.segment(V, faces=F).save(tmp_path / "arrays")  # records no input path
    with pytest.raises(InputError, match="give the frames with --input"):
        from rigidseg.io import sequence_for_result

        sequence_for_result(rigidseg.Segmentation.load(tmp_path / "arrays"))
    np.savez(tmp_path / "boxes.npz", vertices=V, faces=F)
    assert main(["render", str(tmp_path / "arrays"), "--input", str(tmp_path / "boxes.npz"), "--frames", "1",
                 "--out", str(tmp_path / "pics"), "--quiet"]) == 0
    assert (tmp_path / "pics" / "frame_00001.png").is_file()
