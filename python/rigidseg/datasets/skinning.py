"""Skinned characters in libigl's formats, and smooth animations made from them.

The shared characters (``data/skinned/NAME/``, see its README) come as

* ``NAME.obj``  rest mesh,
* ``NAME.tgf``  skeleton (joints, then bones as ``parent_joint child_joint``, 1-based),
* ``NAME.DMAT`` skinning weights (text DMAT: ``cols rows`` then column-major values),
* ``poses-K/*.obj`` + ``*.Tmat`` example poses (one 4x3 block ``[R^T; t^T]`` per bone).

:func:`make_animation` turns one ``poses-K`` folder into a smooth animation with
ground truth: the key poses are the identity (rest) then the folder's poses in
natural order; between consecutive keys A and B every bone moves as
``T(s) = T_A expm(s logm(T_A^-1 T_B))`` for ``s = 0, 0.1, ..., 0.9`` and the last pose
ends the sequence once (``10 n + 1`` frames for ``n`` poses). The rest mesh is skinned
with linear blend skinning, using either the character's smooth weights or rigid weights
(each vertex bound to its largest-weight bone).

Conventions: coordinates float64, indices int64, transforms as ``(..., 4, 4)`` arrays
acting on column vectors (``v' = R v + t``).
"""

from __future__ import annotations

import dataclasses
import pathlib
import re
from typing import List, Optional, Tuple, Union

import numpy as np

from ..errors import InputError
from ..evaluation.truth import bone_depths, bone_parents

PathLike = Union[str, "pathlib.Path"]

__all__ = [
    "Character",
    "Animation",
    "read_obj",
    "read_tgf",
    "read_dmat",
    "read_tmat",
    "read_character",
    "pose_files",
    "bone_parents",
    "bone_depths",
    "se3_log",
    "se3_exp",
    "interpolate_keys",
    "linear_blend_skinning",
    "rigid_weights",
    "make_animation",
]


# --------------------------------------------------------------------------- readers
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


@dataclasses.dataclass
class Character:
    """A skinned character read from ``data/skinned/NAME/``.

    Attributes
    ----------
    name : str
    rest : numpy.ndarray  ``(n, 3)`` rest vertices.
    faces : numpy.ndarray ``(m, 3)`` int64.
    joints : numpy.ndarray ``(J, 3)``.
    bones : numpy.ndarray ``(B, 2)`` 0-based ``(parent_joint, child_joint)``.
    weights : numpy.ndarray ``(n, B)`` smooth skinning weights.
    path : pathlib.Path   the character folder.
    """

    name: str
    rest: np.ndarray
    faces: np.ndarray
    joints: np.ndarray
    bones: np.ndarray
    weights: np.ndarray
    path: pathlib.Path

    def poses(self, poses: str) -> np.ndarray:
        """Bone transforms of every pose of folder ``poses`` (natural order), ``(P, B, 4, 4)``."""
        files = pose_files(self.path / poses)
        return np.stack([read_tmat(f, self.bones.shape[0]) for f in files])


def read_character(folder: PathLike) -> Character:
    """Read a skinned character folder ``NAME/`` holding ``NAME.obj``, ``.tgf``, ``.DMAT``.

    Parameters
    ----------
    folder : str or pathlib.Path
        The character folder; its name gives the file names.

    Returns
    -------
    Character
    """
    folder = pathlib.Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: character folder not found")
    name = folder.name

    def find(ext: str) -> pathlib.Path:
        for cand in (folder / f"{name}.{ext}", folder / f"{name}.{ext.lower()}"):
            if cand.is_file():
                return cand
        hits = sorted(p for p in folder.iterdir() if p.suffix.lower() == "." + ext.lower())
        if len(hits) == 1:
            return hits[0]
        raise InputError(f"{folder}: expected one {name}.{ext} file")

    rest, faces = read_obj(find("obj"))
    joints, bones = read_tgf(find("tgf"))
    weights = read_dmat(find("DMAT"))
    n, nb = rest.shape[0], bones.shape[0]
    if weights.shape != (n, nb):
        raise InputError(f"{find('DMAT')}: weights have shape {weights.shape}, "
                         f"expected (vertices, bones) = ({n}, {nb})")
    return Character(name, rest, faces, joints, bones, weights, folder)


# --------------------------------------------------------------------------- SE(3)
def _skew(w: np.ndarray) -> np.ndarray:
    k = np.zeros(w.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -w[..., 2], w[..., 1]
    k[..., 1, 0], k[..., 1, 2] = w[..., 2], -w[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -w[..., 1], w[..., 0]
    return k


def _project_so3(r: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(r)
    d = np.sign(np.linalg.det(u @ vt))
    u = u.copy()
    u[..., :, 2] *= d[..., None]
    return u @ vt


def _so3_log(r: np.ndarray) -> np.ndarray:
    """Rotation vectors ``w`` (``|w| <= pi``) of rotations ``r`` ``(..., 3, 3)``; robust near pi."""
    anti = np.stack([r[..., 2, 1] - r[..., 1, 2],
                     r[..., 0, 2] - r[..., 2, 0],
                     r[..., 1, 0] - r[..., 0, 1]], axis=-1)  # 2 sin(theta) k
    cos_t = (np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0
    sin_t = 0.5 * np.linalg.norm(anti, axis=-1)
    theta = np.arctan2(sin_t, cos_t)
    w = np.empty(anti.shape)
    small = theta < 1e-4
    # theta / (2 sin theta) ~ 1/2 (1 + theta^2 / 6)
    w[small] = 0.5 * (1.0 + theta[small, None] ** 2 / 6.0) * anti[small]
    mid = (~small) & (theta < 2.0)
    w[mid] = (theta[mid] / (2.0 * sin_t[mid]))[:, None] * anti[mid]
    big = theta >= 2.0
    if np.any(big):
        # symmetric part: (R + R^T)/2 - cos I = (1 - cos) k k^T  -> axis up to sign
        rb, cb = r[big], cos_t[big]
        kk = 0.5 * (rb + np.swapaxes(rb, -1, -2)) - cb[:, None, None] * np.eye(3)
        kk /= (1.0 - cb)[:, None, None]
        col = np.argmax(np.diagonal(kk, axis1=-2, axis2=-1), axis=-1)
        k = kk[np.arange(kk.shape[0]), :, col]
        k /= np.linalg.norm(k, axis=-1, keepdims=True)
        sign = np.where(np.einsum("ij,ij->i", k, anti[big]) < 0.0, -1.0, 1.0)
        w[big] = (sign * theta[big])[:, None] * k
    return w


def _left_jacobian_parts(theta: np.ndarray):
    """Coefficients a, b of V = I + a K + b K^2 (K = skew(w)), stable for small theta."""
    t2 = theta * theta
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    b = np.where(small, 1.0 / 6.0 - t2 / 120.0, (safe - np.sin(safe)) / (safe ** 3))
    return a, b


def se3_log(t: np.ndarray) -> np.ndarray:
    """Closed-form logarithm of rigid transforms.

    Parameters
    ----------
    t : numpy.ndarray
        ``(..., 4, 4)`` rigid transforms; the rotation part is projected on SO(3) first
        (the shared poses are stored to 6 digits).

    Returns
    -------
    numpy.ndarray
        ``(..., 6)`` twists ``(w, u)`` with ``|w| <= pi``: ``expm([[skew(w), u], [0, 0]]) = t``.
    """
    t = np.asarray(t, dtype=np.float64)
    r = _project_so3(t[..., :3, :3])
    w = _so3_log(r)
    theta = np.linalg.norm(w, axis=-1)
    k = _skew(w)
    # V^-1 = I - K/2 + c K^2, c = (1 - theta sin / (2 (1 - cos))) / theta^2
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    c = np.where(small, 1.0 / 12.0 + theta ** 2 / 720.0,
                 (1.0 - safe * np.sin(safe) / (2.0 * (1.0 - np.cos(safe)))) / (safe * safe))
    vinv = np.eye(3) - 0.5 * k + c[..., None, None] * (k @ k)
    u = np.einsum("...ij,...j->...i", vinv, t[..., :3, 3])
    return np.concatenate([w, u], axis=-1)


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Closed-form exponential of twists ``(..., 6)`` ``(w, u)`` -> ``(..., 4, 4)``."""
    xi = np.asarray(xi, dtype=np.float64)
    w, u = xi[..., :3], xi[..., 3:]
    theta = np.linalg.norm(w, axis=-1)
    k = _skew(w)
    k2 = k @ k
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    s1 = np.where(small, 1.0 - theta ** 2 / 6.0, np.sin(safe) / safe)
    a, b = _left_jacobian_parts(theta)
    r = np.eye(3) + s1[..., None, None] * k + a[..., None, None] * k2
    v = np.eye(3) + a[..., None, None] * k + b[..., None, None] * k2
    out = np.zeros(xi.shape[:-1] + (4, 4))
    out[..., :3, :3] = r
    out[..., :3, 3] = np.einsum("...ij,...j->...i", v, u)
    out[..., 3, 3] = 1.0
    return out


def interpolate_keys(keys: np.ndarray, steps: int = 10) -> np.ndarray:
    """Per-bone screw interpolation between consecutive key poses.

    Between keys A and B: ``T(s) = T_A expm(s logm(T_A^-1 T_B))`` for
    ``s = 0, 1/steps, ..., (steps-1)/steps``; the last key ends the sequence once.

    Parameters
    ----------
    keys : numpy.ndarray
        ``(K, B, 4, 4)`` key poses (``K >= 1``).
    steps : int
        Frames per key step.

    Returns
    -------
    numpy.ndarray
        ``(steps * (K - 1) + 1, B, 4, 4)`` bone transforms per frame.
    """
    keys = np.asarray(keys, dtype=np.float64)
    if keys.ndim != 4 or keys.shape[-2:] != (4, 4):
        raise ValueError(f"keys must have shape (K, B, 4, 4), shape is {keys.shape}")
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    frames = []
    for a, b in zip(keys[:-1], keys[1:]):
        xi = se3_log(np.linalg.inv(a) @ b)  # (B, 6)
        for i in range(steps):
            s = i / steps
            frames.append(a if i == 0 else a @ se3_exp(s * xi))
    frames.append(keys[-1])
    return np.stack(frames)


# --------------------------------------------------------------------------- skinning
def linear_blend_skinning(rest: np.ndarray, weights: np.ndarray,
                          transforms: np.ndarray) -> np.ndarray:
    """Linear blend skinning ``v' = sum_b W[v, b] (R_b v + t_b)``.

    Parameters
    ----------
    rest : numpy.ndarray  ``(n, 3)``.
    weights : numpy.ndarray  ``(n, B)``.
    transforms : numpy.ndarray  ``(B, 4, 4)`` or ``(F, B, 4, 4)``.

    Returns
    -------
    numpy.ndarray
        ``(n, 3)`` or ``(F, n, 3)``.
    """
    rest = np.asarray(rest, dtype=np.float64)
    transforms = np.asarray(transforms, dtype=np.float64)
    single = transforms.ndim == 3
    tr = transforms[None] if single else transforms
    weights = np.asarray(weights, dtype=np.float64)
    if rest.ndim != 2 or rest.shape[1] != 3:
        raise ValueError(f"rest must have shape (n, 3), shape is {rest.shape}")
    if weights.shape != (rest.shape[0], tr.shape[1]):
        raise ValueError(f"weights must have shape (n, B) = ({rest.shape[0]}, {tr.shape[1]}), "
                         f"shape is {weights.shape}")
    out = np.empty((tr.shape[0],) + rest.shape)
    for f in range(tr.shape[0]):
        # blend the 3x4 matrices per vertex, then apply them: O(n B) memory per frame
        blended = (weights @ tr[f, :, :3, :].reshape(tr.shape[1], 12)).reshape(-1, 3, 4)
        out[f] = np.einsum("nij,nj->ni", blended[:, :, :3], rest) + blended[:, :, 3]
    return out[0] if single else out


def rigid_weights(weights: np.ndarray) -> np.ndarray:
    """One-hot weights binding every vertex to its largest-weight bone, ``(n, B)``."""
    weights = np.asarray(weights)
    out = np.zeros(weights.shape, dtype=np.float64)
    out[np.arange(weights.shape[0]), np.argmax(weights, axis=1)] = 1.0
    return out


@dataclasses.dataclass
class Animation:
    """A skinned animation with its ground-truth motion.

    Attributes
    ----------
    vertices : numpy.ndarray   ``(F, n, 3)`` float64.
    faces : numpy.ndarray      ``(m, 3)`` int64.
    transforms : numpy.ndarray ``(F, B, 4, 4)`` bone transforms from the rest pose.
    weights : numpy.ndarray    ``(n, B)`` the weights used for skinning.
    smooth_weights : numpy.ndarray ``(n, B)`` the character's own weights.
    bones : numpy.ndarray      ``(B, 2)`` skeleton bones (0-based joints).
    rest : numpy.ndarray       ``(n, 3)`` rest mesh (frame 0 equals it).
    rigid : bool               True for the rigid-weight variant.
    """

    vertices: np.ndarray
    faces: np.ndarray
    transforms: np.ndarray
    weights: np.ndarray
    smooth_weights: np.ndarray
    bones: np.ndarray
    rest: np.ndarray
    rigid: bool


def make_animation(character: Union[Character, PathLike], poses: str, *,
                   rigid: bool = False, steps: int = 10) -> Animation:
    """Make the smooth animation of one ``poses-K`` folder.

    Parameters
    ----------
    character : Character or path
        A character, or its folder.
    poses : str
        Name of the pose folder inside the character folder, e.g. ``"poses-2"``.
    rigid : bool
        Skin with rigid weights (argmax of the smooth weights) instead of the smooth ones.
    steps : int
        Frames per key step (10: ``10 n + 1`` frames for ``n`` poses).

    Returns
    -------
    Animation

    Examples
    --------
    >>> from rigidseg.datasets.skinning import make_animation          # doctest: +SKIP
    >>> anim = make_animation("data/skinned/cylinder", "poses-1")  # doctest: +SKIP
    >>> anim.vertices.shape                                    # doctest: +SKIP
    (41, 420, 3)
    """
    if not isinstance(character, Character):
        character = read_character(character)
    posed = character.poses(poses)
    nb = character.bones.shape[0]
    ident = np.broadcast_to(np.eye(4), (1, nb, 4, 4))
    keys = np.concatenate([ident, posed], axis=0)
    transforms = interpolate_keys(keys, steps)
    weights = rigid_weights(character.weights) if rigid else character.weights
    verts = linear_blend_skinning(character.rest, weights, transforms)
    return Animation(verts, character.faces, transforms, weights, character.weights,
                     character.bones, character.rest, rigid)
