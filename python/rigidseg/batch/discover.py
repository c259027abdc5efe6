"""The sequences of a folder: each sub-folder, and each file of a whole-sequence format.

* A sub-folder is one sequence: its one whole-sequence file if it holds exactly one
  (DeformingThings4D keeps ``NAME/NAME.anime`` beside its screenshots), otherwise its
  mesh frames. A ``truth.npz`` inside is used as its truth when it is one of
  ``rigidseg animate``'s.
* A ``.npz``/``.npy``/``.pc2``/``.mdd``/``.gltf``/``.glb``/``.anime`` file is one
  sequence; ``STEM.truth.npz`` beside it is its truth, and a mesh file of the same stem
  beside a cache holds its faces.
* Loose mesh frames in the folder itself are not a sequence; a folder holding nothing
  else is refused.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import List, Tuple

from ..errors import InputError
from ..io import MESH_EXTENSIONS, natural_key
from ..io import EXTENSIONS as SEQUENCE_EXTENSIONS
from .entries import Entry

#: Caches whose faces come from a mesh file of the same stem.
_CACHES = (".npy", ".pc2", ".mdd")


def is_truth_file(path: Path) -> bool:
    name = path.name.lower()
    return name == "truth.npz" or name.endswith(".truth.npz")


def _is_sequence_file(path: Path) -> bool:
    return path.is_file() and path.name.lower().endswith(SEQUENCE_EXTENSIONS) and not is_truth_file(path)


def _is_mesh_file(path: Path) -> bool:
    return path.is_file() and path.name.lower().endswith(MESH_EXTENSIONS)


def _listing(folder: Path) -> List[Path]:
    return sorted((p for p in folder.iterdir() if not p.name.startswith(".")), key=lambda p: natural_key(p.name))


def _truth_beside(path: Path):
    truth = path.with_name(f"{path.stem}.truth.npz")
    return str(truth) if truth.is_file() else None


def _subfolder_entry(folder: Path) -> Entry:
    files = _listing(folder)
    sequences = [p for p in files if _is_sequence_file(p)]
    auto = folder / "truth.npz"
    entry = Entry(input=str(folder), base_name=folder.name, where=str(folder),
                  truth=str(auto) if auto.is_file() else None, truth_auto=auto.is_file())
    if len(sequences) == 1:
        entry.input = str(sequences[0])
        if entry.truth is None:
            entry.truth = _truth_beside(sequences[0])
            entry.truth_auto = False
    elif len(sequences) > 1 and not any(_is_mesh_file(p) for p in files):
        entry.error = (f"{folder}: holds {len(sequences)} sequence files ({', '.join(p.name for p in sequences[:3])}"
                       f"{', ...' if len(sequences) > 3 else ''}); keep one sequence per sub-folder or list "
                       "them in a manifest")
    return entry


def discover_folder(folder: Path) -> Tuple[List[Entry], List[str]]:
    """The sequences of ``folder``, in natural order of their names, and notes for the
    user (loose frame files left out).

    Raises
    ------
    InputError
        The folder holds no sequence (only loose frames, or nothing usable).
    """
    folder = Path(os.path.abspath(folder))
    children = _listing(folder)
    entries: List[Entry] = []
    faces_of_caches = set()
    for child in children:
        if child.is_dir():
            entries.append(_subfolder_entry(child))
        elif _is_sequence_file(child):
            entries.append(Entry(input=str(child), base_name=child.stem, truth=_truth_beside(child), where=str(child)))
            if child.suffix.lower() in _CACHES:
                faces_of_caches.update(p for p in children if p.stem == child.stem and _is_mesh_file(p))
    loose = [p for p in children if _is_mesh_file(p) and p not in faces_of_caches]
    if not entries:
        if loose:
            raise InputError(f"{folder}: holds only loose frame files ({len(loose)} mesh files), which are one "
                             f"sequence, not a dataset: segment it with 'rigidseg segment {folder}', or give the "
                             "folder that holds one sub-folder per sequence")
        raise InputError(f"{folder}: holds no sequence (sub-folders, or "
                         f"{'/'.join(SEQUENCE_EXTENSIONS)} files)")
    notes = [f"{folder}: {len(loose)} loose frame file(s) in the folder itself left out "
             "(a sequence's frames go in a sub-folder)"] if loose else []
    return entries, notes
