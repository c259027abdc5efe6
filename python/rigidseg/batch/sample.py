"""A small dataset to try a batch on (and the one its tests and benchmark use).

Twelve short animations of :func:`rigidseg.datasets.synthetic.articulated_figure`, rigid and
soft, of different sizes, in every layout :mod:`rigidseg.batch.discover` knows: folders
of OBJ frames (with a ``truth.npz``), ``.npz``, ``.npy`` and ``.pc2`` with their mesh
beside them, ``.anime`` files (one in a DeformingThings4D-style sub-folder), a name
collision (``walk/`` and ``walk.npz``), and two corrupt takes: a truncated ``.anime`` and
an ``.npz`` with a NaN in a later frame.
"""
from __future__ import annotations

import struct
from pathlib import Path
from typing import List, NamedTuple, Optional, Union

import numpy as np

from ..io.anime import write_anime
from ..datasets.synthetic import articulated_figure


class SampleSequence(NamedTuple):
    """One sequence of the sample dataset: where it is written and how it is made."""

    path: str          # relative to the dataset folder
    layout: str        # frames | npz | npy | pc2 | anime
    vertices: int      # approximate count asked of articulated_figure
    frames: int
    blend: float       # 0: rigid parts; > 0: soft skin at the joints
    seed: int
    truth: bool


SEQUENCES: List[SampleSequence] = [
    SampleSequence("walk", "frames", 400, 10, 0.0, 1, True),
    SampleSequence("walk.npz", "npz", 600, 10, 0.15, 2, False),
    SampleSequence("wave.anime", "anime", 500, 12, 0.0, 3, True),
    SampleSequence("jump.npz", "npz", 900, 8, 0.0, 4, False),
    SampleSequence("kick/kick.anime", "anime", 700, 10, 0.15, 5, False),
    SampleSequence("bow.npy", "npy", 350, 10, 0.0, 6, False),
    SampleSequence("spin.pc2", "pc2", 800, 10, 0.15, 7, True),
    SampleSequence("sway.npz", "npz", 1000, 12, 0.15, 8, False),
    SampleSequence("nod.anime", "anime", 300, 12, 0.0, 9, False),
    SampleSequence("twist", "frames", 500, 8, 0.15, 10, False),
]
#: The corrupt ones: their one-line errors name these files.
CORRUPT = ["broken.anime", "bad-frame.npz"]


def write_sample_dataset(folder: Union[str, Path], count: int = 12, corrupt: bool = True,
                         scale: float = 1.0) -> Path:
    """Write the sample dataset into ``folder`` (created) and return it.

    Parameters
    ----------
    folder : path
    count : int
        Sequences in all (at most 12); with ``corrupt`` the last two are the corrupt ones.
    corrupt : bool
        Include the two corrupt takes.
    scale : float
        Multiplies every good sequence's vertex count (a benchmark's larger tasks).

    Examples
    --------
    >>> import tempfile
    >>> from rigidseg.batch.discover import discover_folder
    >>> entries, _ = discover_folder(write_sample_dataset(tempfile.mkdtemp()))
    >>> len(entries), sorted(e.base_name for e in entries)[:3]
    (12, ['bad-frame', 'bow', 'broken'])
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    good = count - (len(CORRUPT) if corrupt else 0)
    if not 0 <= good <= len(SEQUENCES):
        raise ValueError(f"count must leave 0 to {len(SEQUENCES)} good sequences, got {count}")
    for s in SEQUENCES[:good]:
        fig = articulated_figure(num_vertices=int(s.vertices * scale), num_frames=s.frames, seed=s.seed,
                                 blend=s.blend)
        _write(folder / s.path, s.layout, fig.vertices, fig.faces, fig.parts if s.truth else None)
    if corrupt:
        fig = articulated_figure(num_vertices=300, num_frames=8, seed=11)
        path = write_anime(folder / CORRUPT[0], fig.vertices, fig.faces)
        with open(path, "r+b") as fh:
            fh.truncate(path.stat().st_size - 1000)
        bad = fig.vertices.copy()
        bad[4, 17, 1] = np.nan
        np.savez(folder / CORRUPT[1], vertices=bad, faces=fig.faces)
    return folder


def truth_arrays(parts: np.ndarray, frames: int) -> dict:
    """A ``truth.npz``'s arrays for a figure whose parts are its optimal segmentation."""
    labels = parts.astype(np.int32)
    return {"global_labels": labels, "tv_labels": np.tile(labels, (frames, 1))}


def _write(path: Path, layout: str, vertices: np.ndarray, faces: np.ndarray, parts: Optional[np.ndarray]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if layout == "frames":
        path.mkdir(exist_ok=True)
        for k, frame in enumerate(vertices):
            write_obj(path / f"{path.name}-{k:03d}.obj", frame, faces)
        truth = path / "truth.npz"
    else:
        if layout == "npz":
            np.savez(path, vertices=vertices, faces=faces)
        elif layout == "npy":
            np.save(path, vertices)
            write_obj(path.with_suffix(".obj"), vertices[0], faces)
        elif layout == "pc2":
            write_pc2(path, vertices)
            write_obj(path.with_suffix(".obj"), vertices[0], faces)
        elif layout == "anime":
            write_anime(path, vertices, faces)
            if path.parent.name == path.stem:  # DeformingThings4D keeps screenshots beside the file
                (path.parent / "screenshots").mkdir(exist_ok=True)
        truth = path.with_name(f"{path.stem}.truth.npz")
    if parts is not None:
        np.savez(truth, **truth_arrays(parts, vertices.shape[0]))


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """One OBJ mesh (9 significant digits, 1-based faces)."""
    lines = ["v %.9g %.9g %.9g" % tuple(v) for v in vertices]
    lines += ["f %d %d %d" % tuple(f) for f in np.asarray(faces) + 1]
    path.write_text("\n".join(lines) + "\n")


def write_pc2(path: Path, vertices: np.ndarray) -> None:
    """A Blender PC2 point cache (start frame 0, one sample per frame)."""
    frames, points, _ = vertices.shape
    with open(path, "wb") as fh:
        fh.write(b"POINTCACHE2\0" + struct.pack("<iiffi", 1, points, 0.0, 1.0, frames))
        fh.write(np.asarray(vertices, dtype="<f4").tobytes())
