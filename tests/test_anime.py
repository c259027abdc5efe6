"""DeformingThings4D .anime files: the layout read byte by byte, and bad files as one-line
errors raised before anything is allocated."""
import struct

import numpy as np
import pytest

import rigidseg
from rigidseg.io.anime import AnimeSequence, read_anime, write_anime
from rigidseg.cli import main
from rigidseg.errors import InputError
from rigidseg.datasets.synthetic import articulated_figure


def _anime_bytes(rest, faces, offsets, counts=None) -> bytes:
    """The format as the data set describes it, written without rigidseg's writer."""
    nf, nv, nt = counts or (len(offsets) + 1, len(rest), len(faces))
    return (struct.pack("<iii", nf, nv, nt) + np.asarray(rest, "<f4").tobytes()
            + np.asarray(faces, "<i4").tobytes() + np.asarray(offsets, "<f4").tobytes())


@pytest.fixture
def tetra():
    rest = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.int32)
    offsets = np.stack([np.full((4, 3), 0.5 * k, np.float32) for k in (1, 2)])
    return rest, faces, offsets


def test_frames_are_the_first_frame_plus_each_offset(tmp_path, tetra):
    rest, faces, offsets = tetra
    offsets[1, 2] = [0.25, -3.0, 7.5]  # one vertex moved differently: offsets are per vertex
    path = tmp_path / "tetra.anime"
    path.write_bytes(_anime_bytes(rest, faces, offsets))
    seq = rigidseg.load_sequence(str(path))
    assert isinstance(seq, AnimeSequence) and len(seq) == 3
    assert seq.keys == ["tetra-00000", "tetra-00001", "tetra-00002"]
    for k in range(3):
        vertices, f = seq.read(k)
        want = rest if k == 0 else rest + offsets[k - 1]
        assert vertices.dtype == np.float64 and np.array_equal(vertices, want.astype(np.float64))
        assert np.array_equal(f, faces)


def test_writer_round_trips_an_animation(tmp_path):
    fig = articulated_figure(num_vertices=300, num_frames=5, seed=3)
    seq = read_anime(write_anime(tmp_path / "fig.anime", fig.vertices, fig.faces))
    assert (tmp_path / "fig.anime").stat().st_size == 12 + 12 * fig.vertices.shape[1] * 5 + 12 * len(fig.faces)
    for k in range(5):
        assert np.abs(seq.read(k)[0] - fig.vertices[k]).max() < 1e-5


def test_segment_command_reads_anime_input(tmp_path, capsys):
    fig = articulated_figure(num_vertices=300, num_frames=8, seed=4)
    path = write_anime(tmp_path / "walk.anime", fig.vertices, fig.faces)
    assert main(["segment", str(path), "--out", str(tmp_path / "result"), "--mode", "global", "--quiet"]) == 0
    seg = rigidseg.Segmentation.load(tmp_path / "result")
    assert len(seg) == 8 and seg.keys[0] == "walk-00000" and seg.num_clusters[0] >= 5


def _one_line_error(path, match):
    with pytest.raises(InputError, match=match) as info:
        read_anime(path)
    text = str(info.value)
    assert "\n" not in text and str(path) in text
    return text


@pytest.mark.parametrize("counts, why", [
    ((0, 4, 4), "0 frames"), ((-1, 4, 4), "-1 frames"), ((3, 0, 4), "0 vertices"), ((3, 4, 0), "0 triangles"),
])
def test_impossible_counts_are_refused(tmp_path, tetra, counts, why):
    path = tmp_path / "bad.anime"
    path.write_bytes(_anime_bytes(*tetra, counts=counts))
    _one_line_error(path, why)


def test_header_larger_than_the_file_is_refused_before_allocating(tmp_path, tetra):
    # 2^31 - 1 vertices would need ~25 GB for frame 0 alone: the size check must come first
    path = tmp_path / "huge.anime"
    path.write_bytes(_anime_bytes(*tetra, counts=(3, 2**31 - 1, 4)))
    text = _one_line_error(path, "truncated")
    assert "2147483647 vertices" in text


def test_truncated_and_overlong_files_are_refused(tmp_path, tetra):
    data = _anime_bytes(*tetra)
    (tmp_path / "short.anime").write_bytes(data[:-4])
    _one_line_error(tmp_path / "short.anime", f"truncated: .* \\({len(data)} bytes\\), the file has {len(data) - 4}")
    (tmp_path / "long.anime").write_bytes(data + b"\0" * 12)
    _one_line_error(tmp_path / "long.anime", "longer than its header says")
    (tmp_path / "tiny.anime").write_bytes(data[:7])
    _one_line_error(tmp_path / "tiny.anime", "shorter than its 12-byte header")


def test_face_index_out_of_range_is_refused(tmp_path, tetra):
    rest, faces, offsets = tetra
    faces = faces.copy()
    faces[2, 1] = 4  # one past the last vertex
    path = tmp_path / "faces.anime"
    path.write_bytes(_anime_bytes(rest, faces, offsets))
    _one_line_error(path, r"face index out of range: the triangles use \[0, 4\], the mesh has 4 vertices")


def test_non_finite_coordinates_name_their_frame(tmp_path, tetra):
    rest, faces, offsets = tetra
    bad_rest = rest.copy()
    bad_rest[1, 0] = np.nan
    (tmp_path / "rest.anime").write_bytes(_anime_bytes(bad_rest, faces, offsets))
    _one_line_error(tmp_path / "rest.anime", "frame 0 vertex 1 has a NaN")
    bad_offsets = offsets.copy()
    bad_offsets[1, 3, 2] = np.inf
    (tmp_path / "later.anime").write_bytes(_anime_bytes(rest, faces, bad_offsets))
    seq = read_anime(tmp_path / "later.anime")
    with pytest.raises(InputError, match="frame 2: vertex 3 has a NaN or infinite coordinate"):
        seq.read(2)


def test_missing_file_and_cli_error_are_one_line(tmp_path, capsys):
    _one_line_error(tmp_path / "none.anime", "no such file")
    (tmp_path / "cut.anime").write_bytes(b"\x01\x00")
    assert main(["segment", str(tmp_path / "cut.anime"), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cut.anime" in err and "Traceback" not in err


def test_module_example_holds():
    import doctest

    import rigidseg.io.anime

    result = doctest.testmod(rigidseg.io.anime)
    assert result.attempted > 0 and result.failed == 0
