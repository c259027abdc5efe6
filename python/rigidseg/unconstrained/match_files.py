"""Matches from outside a registration run: ``matches.npz`` written and read, and
external displacements (scene flow) read and turned into matches.

``DIR/matches.npz`` holds, for each pair k, ``registered_k`` (float64 (V_k, 3)),
``forward_k`` (int64 (V_k,)) and ``backward_k`` (int64 (V_k+1,)), plus ``num_pairs``;
``FILE.npz`` with ``disp_k`` (float64 (V_k, 3)) gives displacements. Importable from
:mod:`rigidseg.unconstrained.matching` too.
"""
from __future__ import annotations

from pathlib import Path
from typing import List, Sequence, Union

import numpy as np

from ..errors import InputError
from .match_types import MATCHES_FILE, PairMatch, frames_of

__all__ = ["matches_from_displacements", "save_matches", "check_archive", "load_matches", "load_displacements"]


def matches_from_displacements(frames, displacements: Sequence[np.ndarray]) -> List[PairMatch]:
    """Matches from external per-vertex displacements (scene flow): F'_k = F_k + disp_k."""
    from .. import _core

    n, read = frames_of(frames)
    if len(displacements) < n - 1:
        raise InputError(f"displacements: {len(displacements)} arrays for {n - 1} frame pairs")
    out = []
    for k in range(n - 1):
        v, _ = read(k)
        t, _ = read(k + 1)
        d = np.asarray(displacements[k], dtype=np.float64)
        if d.shape != np.shape(v):
            raise InputError(f"disp_{k} should have shape {np.shape(v)} (frame {k}'s vertices), shape is {d.shape}")
        reg = np.ascontiguousarray(v + d)
        fwd, _, bwd, _ = _core.vertex_maps(reg, np.ascontiguousarray(t, dtype=np.float64))
        out.append(PairMatch(reg, fwd, bwd, np.asarray(v, dtype=np.float64)))
    return out


def save_matches(directory: Union[str, Path], matches: Sequence[PairMatch]) -> Path:
    """Write ``DIR/matches.npz`` (atomically); returns its path."""
    from ..atomic import atomic_file

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    arrays = {"num_pairs": np.int64(len(matches))}
    for k, m in enumerate(matches):
        arrays[f"registered_{k}"] = np.asarray(m.registered, dtype=np.float64)
        arrays[f"forward_{k}"] = np.asarray(m.forward, dtype=np.int64)
        arrays[f"backward_{k}"] = np.asarray(m.backward, dtype=np.int64)
    path = directory / MATCHES_FILE
    with atomic_file(path) as fh:
        np.savez(fh, **arrays)
    return path


def _open_archive(path: Path):
    """A checked .npz reader (no pickles, no member larger than the archive)."""
    from ..io import NpzArchive

    return NpzArchive(path)


def _num_pairs(z, path: Path) -> int:
    if "num_pairs" not in z:
        return sum(1 for x in z.files if x.startswith("registered_"))
    n = z["num_pairs"]
    if n.shape != () or not np.issubdtype(n.dtype, np.integer) or int(n) < 0:
        raise InputError(f"{path}: num_pairs must be one non-negative integer")
    return int(n)


def check_archive(path: Union[str, Path], prefixes) -> None:
    """Check the arrays of a matches or displacements file without loading their data:
    a readable archive whose members named ``PREFIX<k>`` are real-number arrays. Raises
    :class:`InputError` naming the file (what ``rigidseg segment`` checks before it
    starts)."""
    from ..io import check_real

    path = Path(path)
    with _open_archive(path) as z:
        for key in z.files:
            if any(key.startswith(p) for p in prefixes):
                shape, dtype = z.header(key)
                check_real(np.empty(0, dtype), f"{path}: {key!r}")


def load_matches(path: Union[str, Path], frames=None) -> List[PairMatch]:
    """Read ``matches.npz`` (a directory holding it, or the file itself).

    With ``frames`` (sequence or list of meshes) every array's shape and index range is
    checked against the frames, and the matches carry their source vertices.
    """
    path = Path(path)
    if path.is_dir():
        path = path / MATCHES_FILE
    if not path.is_file():
        raise InputError(f"{path}: no such file (write it with `rigidseg match INPUT --out DIR`)")
    with _open_archive(path) as z:
        keys = set(z.files)
        n = _num_pairs(z, path)
        out = []
        for k in range(n):
            for name in (f"registered_{k}", f"forward_{k}", f"backward_{k}"):
                if name not in keys:
                    raise InputError(f"{path}: missing array {name!r}")
            out.append(PairMatch(np.asarray(z[f"registered_{k}"], dtype=np.float64),
                                 np.asarray(z[f"forward_{k}"], dtype=np.int64),
                                 np.asarray(z[f"backward_{k}"], dtype=np.int64)))
    if frames is not None:
        nf, read = frames_of(frames)
        if n < nf - 1:
            raise InputError(f"{path}: {n} pairs for a sequence of {nf} frames (needs {nf - 1})")
        sizes = [len(read(i)[0]) for i in range(nf)]
        for k in range(nf - 1):
            m = out[k]
            if m.registered.shape != (sizes[k], 3):
                raise InputError(f"{path}: registered_{k} should have shape ({sizes[k]}, 3), shape is {m.registered.shape}")
            if m.forward.shape != (sizes[k],) or (m.forward.size and (m.forward.min() < 0 or m.forward.max() >= sizes[k + 1])):
                raise InputError(f"{path}: forward_{k} must hold {sizes[k]} indices in [0, {sizes[k + 1]})")
            if m.backward.shape != (sizes[k + 1],) or (m.backward.size and (m.backward.min() < 0 or m.backward.max() >= sizes[k])):
                raise InputError(f"{path}: backward_{k} must hold {sizes[k + 1]} indices in [0, {sizes[k]})")
            m.source = np.asarray(read(k)[0], dtype=np.float64)
    return out


def load_displacements(path: Union[str, Path]) -> List[np.ndarray]:
    """Read ``disp_0, disp_1, ...`` from an ``.npz`` file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    with _open_archive(path) as z:
        keys = sorted((int(x[5:]), x) for x in z.files if x.startswith("disp_") and x[5:].isdigit())
        if not keys or [i for i, _ in keys] != list(range(len(keys))):
            raise InputError(f"{path}: needs arrays disp_0, disp_1, ... (found {sorted(z.files)[:5]})")
        return [np.asarray(z[x], dtype=np.float64) for _, x in keys]
