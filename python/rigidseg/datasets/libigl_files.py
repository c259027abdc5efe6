"""Readers of the skinned characters' files, in libigl's formats.

* ``NAME.obj``  rest mesh (:func:`read_obj`),
* ``NAME.tgf``  skeleton (:func:`read_tgf`: joints, then bones as ``parent_joint child_joint``, 1-based),
* ``NAME.DMAT`` skinning weights (:func:`read_dmat`: text DMAT, ``cols rows`` then column-major values),
* ``poses-K/*.Tmat`` example poses (:func:`read_tmat`: one 4x3 block ``[R^T; t^T]`` per bone;
  :func:`pose_files` lists them in natural order).

Coordinates are float64, indices int64 and 0-based.
"""

from __future__ import annotations

import pathlib
import re
from typing import List, Optional, Tuple, Union

import numpy as np

from ..errors import InputError

PathLike = Union[str, "pathlib.Path"]

__all__ = ["read_obj", "read_tgf", "read_dmat", "read_tmat", "pose_files"]


def read_obj(path: PathLike) -> Tuple[np.ndarray, np.ndarray]:
    """Read the vertices and faces of a Wavefront OBJ file.

    Only ``v`` and ``f`` records are used; ``f`` entries may carry ``/vt/vn`` parts and
    negative (relative) indices; polygons are fan-triangulated. The vertex order is the
    file's (the skinning weights index it) and coordinates stay float64:
    :func:`rigidseg.io.read_mesh` (OpenMesh) stores single precision, which moves the
    shared characters' vertices by up to 2e-7 and would blur the 1e-6 joint-set test.

    Parameters
    ----------
    path : str or pathlib.Path
        The OBJ file.

    Returns
    -------
    vertices : numpy.ndarray
        ``float64``, shape ``(n, 3)``.
    faces : numpy.ndarray
        ``int64``, shape ``(m, 3)``, 0-based.

    Raises
    ------
    rigidseg.errors.InputError
        When the file is missing, unreadable, or has an out-of-range face index.

    Examples
    --------
    >>> import tempfile, os
    >>> from rigidseg.datasets.skinning import read_obj
    >>> p = os.path.join(tempfile.mkdtemp(), "t.obj")
    >>> _ = open(p, "w").write("v 0 0 0\\nv 1 0 0\\nv 0 1 0\\nf 1/1 2/2 3/3\\n")
    >>> v, f = read_obj(p)
    >>> v.shape, f.tolist()
    ((3, 3), [[0, 1, 2]])
    """
    path = pathlib.Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(f"{path}: cannot read OBJ file ({exc.strerror or exc})") from None
    verts: List[List[float]] = []
    faces: List[Tuple[int, int, int]] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        if line.startswith("v "):
            parts = line.split()
            if len(parts) < 4:
                raise InputError(f"{path}:{lineno}: vertex line needs 3 coordinates")
            try:
                verts.append([float(parts[1]), float(parts[2]), float(parts[3])])
            except ValueError:
                raise InputError(f"{path}:{lineno}: bad vertex coordinate") from None
        elif line.startswith("f "):
            try:
                idx = [int(tok.split("/")[0]) for tok in line.split()[1:]]
            except ValueError:
                raise InputError(f"{path}:{lineno}: bad face index") from None
            if len(idx) < 3:
                raise InputError(f"{path}:{lineno}: face needs at least 3 vertices")
            nv = len(verts)
            idx = [i - 1 if i > 0 else nv + i for i in idx]
            for j in range(1, len(idx) - 1):
                faces.append((idx[0], idx[j], idx[j + 1]))
    v = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if v.shape[0] == 0:
        raise InputError(f"{path}: OBJ file has no vertices")
    if f.size and (f.min() < 0 or f.max() >= v.shape[0]):
        raise InputError(f"{path}: face index out of range 1..{v.shape[0]}")
    return v, f


def read_tgf(path: PathLike) -> Tuple[np.ndarray, np.ndarray]:
    """Read a libigl TGF skeleton.

    Parameters
    ----------
    path : str or pathlib.Path
        File with joint lines ``index x y z``, a ``#`` line, bone lines
        ``parent_joint child_joint`` (1-based), and optionally a closing ``#``.

    Returns
    -------
    joints : numpy.ndarray
        ``float64``, shape ``(J, 3)``, in file order.
    bones : numpy.ndarray
        ``int64``, shape ``(B, 2)``: 0-based ``(parent_joint, child_joint)``;
        bone ``b`` is the ``b``-th bone line.
    """
    path = pathlib.Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise InputError(f"{path}: cannot read TGF file ({exc.strerror or exc})") from None
    joints: List[List[float]] = []
    bones: List[List[int]] = []
    section = 0
    for lineno, line in enumerate(lines, 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            section += 1
            continue
        parts = s.split()
        try:
            if section == 0:
                joints.append([float(x) for x in parts[1:4]])
                if len(joints[-1]) != 3:
                    raise ValueError
            elif section == 1:
                bones.append([int(parts[0]) - 1, int(parts[1]) - 1])
        except (ValueError, IndexError):
            raise InputError(f"{path}:{lineno}: malformed TGF line {s!r}") from None
    j = np.asarray(joints, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(bones, dtype=np.int64).reshape(-1, 2)
    if b.shape[0] == 0:
        raise InputError(f"{path}: TGF file has no bones")
    if b.min() < 0 or b.max() >= j.shape[0]:
        raise InputError(f"{path}: bone joint index out of range 1..{j.shape[0]}")
    return j, b


def read_dmat(path: PathLike) -> np.ndarray:
    """Read a text DMAT matrix (libigl): header ``cols rows``, values column-major.

    Parameters
    ----------
    path : str or pathlib.Path
        The DMAT file (the text variant; binary DMAT is rejected).

    Returns
    -------
    numpy.ndarray
        ``float64``, shape ``(rows, cols)`` -- for skinning weights ``(vertices, bones)``.
    """
    path = pathlib.Path(path)
    try:
        tokens = path.read_text().split()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read DMAT file ({exc})") from None
    try:
        cols, rows = int(tokens[0]), int(tokens[1])
        values = np.asarray(tokens[2:], dtype=np.float64)
    except (ValueError, IndexError):
        raise InputError(f"{path}: not a text DMAT file (header 'cols rows' then values)") from None
    if cols <= 0 or rows <= 0:
        raise InputError(f"{path}: DMAT header {cols} {rows} is empty or binary (unsupported)")
    if values.size != cols * rows:
        raise InputError(f"{path}: DMAT header says {cols}x{rows} = {cols * rows} values, "
                         f"file has {values.size}")
    return values.reshape(cols, rows).T.copy()


def read_tmat(path: PathLike, n_bones: Optional[int] = None) -> np.ndarray:
    """Read a ``.Tmat`` pose: one 4x3 block ``[R^T; t^T]`` per bone.

    Parameters
    ----------
    path : str or pathlib.Path
        The pose file (``4 B`` rows of 3 numbers).
    n_bones : int, optional
        Expected bone count; a mismatch raises :class:`~rigidseg.errors.InputError`.

    Returns
    -------
    numpy.ndarray
        ``float64``, shape ``(B, 4, 4)``: homogeneous ``[[R, t], [0, 1]]`` per bone.
    """
    path = pathlib.Path(path)
    try:
        a = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read Tmat file ({exc})") from None
    if a.shape[1] != 3 or a.shape[0] % 4 != 0:
        raise InputError(f"{path}: Tmat must hold 4x3 blocks, shape is {a.shape}")
    nb = a.shape[0] // 4
    if n_bones is not None and nb != n_bones:
        raise InputError(f"{path}: Tmat has {nb} bones, skeleton has {n_bones}")
    blocks = a.reshape(nb, 4, 3)
    out = np.zeros((nb, 4, 4))
    out[:, :3, :] = np.transpose(blocks, (0, 2, 1))  # [R | t]
    out[:, 3, 3] = 1.0
    return out


def _natural_key(name: str):
    """Sort key of a file name: its runs of digits compare as numbers."""
    return [int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", name)]


def pose_files(pose_dir: PathLike) -> List[pathlib.Path]:
    """The ``.Tmat`` files of a ``poses-K`` folder in natural order (``2`` before ``10``)."""
    pose_dir = pathlib.Path(pose_dir)
    if not pose_dir.is_dir():
        raise InputError(f"{pose_dir}: pose folder not found")
    files = sorted(pose_dir.glob("*.Tmat"), key=lambda p: _natural_key(p.name))
    if not files:
        raise InputError(f"{pose_dir}: no .Tmat pose in the folder")
    return files
