"""Alembic and FBX through Blender: a Blender (or a Python with the ``bpy`` module) runs
``bake.py`` in a child process and hands the evaluated frames back as an ``.npz``.

Blender is the one well-kept reader of Alembic on PyPI (``bpy``); it also evaluates
FBX skins and blend shapes. ``bpy`` pins its own Python (3.11) and ``numpy<2``, so it
lives in an environment of its own (``bash dev.sh blender`` makes ``.venv-blender``)
and rigidseg's environment keeps its numpy. Where to find it, in order:

1. ``$RIGIDSEG_BLENDER``: a Blender executable, or a Python with ``bpy``;
2. this process's Blender, when it is Blender's Python (the add-on) or has ``bpy``
   (always in a child process: the importers start from an empty scene);
3. ``.venv-blender/bin/python`` in the current folder or one above it;
4. ``blender`` on ``PATH``.

Examples
--------
>>> from rigidseg.blender import BLENDER_EXTENSIONS
>>> ".abc" in BLENDER_EXTENSIONS and ".fbx" in BLENDER_EXTENSIONS
True
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import List, Optional

import numpy as np

from ..errors import InputError

#: Formats read through Blender.
BLENDER_EXTENSIONS = (".abc", ".fbx")
ENV = "RIGIDSEG_BLENDER"
BAKE_SCRIPT = Path(__file__).with_name("bake.py")
#: Seconds a conversion may take (Blender starts in about 2 s; a long cache takes longer).
TIMEOUT = 1800

MISSING = ("reading {ext} needs Blender: install the 'blender' extra in an environment of its own "
           "(bash dev.sh blender makes .venv-blender; or python3.11 -m venv .venv-blender && "
           ".venv-blender/bin/pip install 'rigidseg[blender]'), or set RIGIDSEG_BLENDER to a Blender executable")


def _in_process() -> bool:
    """This Python is Blender's, or has the ``bpy`` module."""
    if "bpy" in sys.modules:
        return True
    import importlib.util

    return importlib.util.find_spec("bpy") is not None


def _this_blender() -> List[str]:
    """A child process of this Blender (its executable, when this is Blender itself, so
    the user's open scene is never touched), or of this Python with ``bpy``."""
    binary = getattr(getattr(sys.modules.get("bpy"), "app", None), "binary_path", "") or ""
    if binary and os.path.isfile(binary) and not Path(binary).name.startswith("python"):
        return [binary, "--background", "--factory-startup", "--python", str(BAKE_SCRIPT), "--"]
    return [sys.executable, str(BAKE_SCRIPT)]


def find_blender() -> Optional[List[str]]:
    """The command that runs ``bake.py`` (its arguments follow), or None when no Blender
    is found."""
    value = os.environ.get(ENV)
    candidates = [value] if value else []
    if not value and _in_process():
        return _this_blender()
    if not value:
        here = Path.cwd().resolve()
        for folder in [here, *here.parents]:
            candidates.append(str(folder / ".venv-blender" / "bin" / "python"))
        candidates.append(shutil.which("blender") or "")
    for exe in candidates:
        if exe and os.path.isfile(exe) and os.access(exe, os.X_OK):
            if Path(exe).name.startswith("python"):
                return [exe, str(BAKE_SCRIPT)]
            return [exe, "--background", "--factory-startup", "--python", str(BAKE_SCRIPT), "--"]
    if value:
        raise InputError(f"{ENV}={value}: no such executable (give a Blender executable or a Python with bpy)")
    return None


def run_bake(args: List[str], what: str) -> None:
    """Run ``bake.py ARGS`` in Blender; an import failure is an InputError naming ``what``."""
    ext = os.path.splitext(what)[1].lower()
    command = find_blender()
    if command is None:
        raise InputError(MISSING.format(ext=ext))
    try:
        run = subprocess.run(command + args, capture_output=True, text=True, timeout=TIMEOUT,
                             stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise InputError(f"{what}: Blender took more than {TIMEOUT} s to read it") from None
    if run.returncode != 0:
        lines = [l for l in (run.stderr + run.stdout).splitlines() if l.strip()]
        said = [l for l in lines if "rigidseg-bake:" in l or "Error" in l]
        reason = (said or lines or ["no output"])[-1].replace("rigidseg-bake: ", "")
        raise InputError(f"{what}: Blender could not read it ({reason.strip()[:300]})")


def read_blender_file(path, fps: Optional[float] = None):
    """Frames of an Alembic (``.abc``) or FBX (``.fbx``) file, evaluated by Blender at
    every frame of its animation (or at ``fps`` frames per second).

    Alembic PolyMeshes with time samples (with or without topology changes), FBX skins
    and blend shapes: every mesh object of the file, concatenated in name order, in
    world space, in the file's axes and units and vertex order.

    Parameters
    ----------
    path : str or Path
    fps : float, optional

    Returns
    -------
    MeshSequence
    """
    from ..io.sequences import ArraySequence
    from ..io.cached import CachedSequence, check_file

    path = check_file(path)
    if fps is not None and not (isinstance(fps, (int, float)) and fps > 0 and np.isfinite(fps)):
        raise InputError(f"fps must be a positive number, got {fps!r}")
    with tempfile.TemporaryDirectory(prefix="rigidseg-blender-") as tmp:
        out = os.path.join(tmp, "frames.npz")
        args = ["read", str(path.resolve()), out] + (["--fps", repr(float(fps))] if fps else [])
        run_bake(args, str(path))
        with np.load(out, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    source = str(path.resolve())
    times = data["times"]
    if "vertices" in data:
        seq = CachedSequence(data["vertices"], data["faces"], source, times=times)
    else:  # the connectivity changes: an unconstrained sequence
        frames = [(data[f"vertices_{k}"], data[f"faces_{k}"]) for k in range(len(times))]
        seq = ArraySequence(frames, source=source)
        seq.keys = [f"{path.stem}-{i:05d}" for i in range(len(frames))]
        seq.times = times
    seq.objects = json.loads(str(data["names"]))
    return seq


def write_alembic(seg, sequence, path, fps: float = 24.0):
    """The input's frames as an Alembic file, with frame 0's ``cluster`` ids as a vertex
    attribute and ``cluster_color`` (linear RGBA) as a colour attribute, written by Blender.

    Parameters
    ----------
    seg : Segmentation
        A result on a dynamic mesh (one vertex count for every frame).
    sequence : MeshSequence
        Its frames.
    path : str or Path
        The ``.abc`` file (written under a temporary name, then renamed).
    """
    from ..atomic import atomic_file
    from ..colors import linear_colors

    path = Path(path)
    if seg.sequence != "dynamic":
        raise InputError(f"{path}: Alembic export needs a result on a dynamic mesh; this one is {seg.sequence}")
    frames = [sequence.read(k) for k in range(len(sequence))]
    V = np.stack([v for v, _ in frames])
    labels = np.stack([np.asarray(l, dtype=np.int32) for l in seg.labels])
    colors = np.concatenate([linear_colors(labels[0]), np.ones((labels.shape[1], 1))], axis=1)
    with tempfile.TemporaryDirectory(prefix="rigidseg-blender-") as tmp:
        npz = os.path.join(tmp, "frames.npz")
        np.savez(npz, vertices=V, faces=frames[0][1], labels=labels, colors=colors, fps=np.array(fps))
        abc = os.path.join(tmp, "out.abc")
        run_bake(["write-abc", npz, abc], str(path))
        with atomic_file(path) as fh, open(abc, "rb") as src:
            shutil.copyfileobj(src, fh)
    return path
