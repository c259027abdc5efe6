"""What a result depends on: its input files (size, modification time, content hash)
and its resolved parameters (one hash)."""
from __future__ import annotations

import glob
import hashlib
import json
import os
from pathlib import Path
from typing import Dict, List, Optional

from ..io import MESH_EXTENSIONS

_CHUNK = 1 << 20


def params_hash(params: dict, export_meshes: bool = False) -> str:
    """Hash of the resolved parameters and of the options that change the result folder."""
    text = json.dumps({"params": params, "export_meshes": bool(export_meshes)}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def input_files(source: str, truth: Optional[str] = None) -> List[Path]:
    """The files a sequence is read from, sorted.

    A folder: its mesh files. A glob: the mesh files it matches. A file: itself and the
    files beside it with the same stem (the mesh of a ``.npy``/``.pc2``/``.mdd`` cache,
    the ``.bin`` of a ``.gltf``). Then the truth file. Missing files are left out (the
    task reports them).
    """
    files: List[Path] = []
    if any(c in source for c in "*?["):
        files = [Path(p) for p in glob.glob(source) if p.lower().endswith(MESH_EXTENSIONS)]
    else:
        path = Path(source)
        if path.is_dir():
            files = [p for p in path.iterdir() if p.is_file() and p.name.lower().endswith(MESH_EXTENSIONS)]
        elif path.is_file():
            files = [p for p in path.parent.iterdir() if p.is_file() and p.stem == path.stem]
    if truth and Path(truth).is_file():
        files.append(Path(truth))
    return sorted(set(files))


def file_fingerprints(paths: List[Path], content: bool = False) -> List[Dict[str, object]]:
    """``{"path", "size", "mtime_ns"}`` of each file, with ``"sha256"`` when ``content``."""
    out = []
    for p in paths:
        st = p.stat()
        entry: Dict[str, object] = {"path": str(p), "size": st.st_size, "mtime_ns": st.st_mtime_ns}
        if content:
            entry["sha256"] = sha256(p)
        out.append(entry)
    return out


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(_CHUNK), b""):
            digest.update(block)
    return digest.hexdigest()


def same_inputs(recorded: List[dict], current: List[dict], content: bool = False) -> bool:
    """True when both lists name the same files, unchanged: same size and modification
    time, or with ``content`` the same SHA-256 (whatever the times)."""
    if [r.get("path") for r in recorded] != [c["path"] for c in current]:
        return False
    keys = ("size", "sha256") if content else ("size", "mtime_ns")
    return all(r.get(k) is not None and r.get(k) == c.get(k) for r, c in zip(recorded, current) for k in keys)


def total_bytes(paths: List[Path]) -> int:
    """Summed size of ``paths`` (0 for files that vanished)."""
    total = 0
    for p in paths:
        try:
            total += os.stat(p).st_size
        except OSError:
            pass
    return total
