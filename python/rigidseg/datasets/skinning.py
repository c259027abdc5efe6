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
acting on column vectors (``v' = R v + t``). The file readers are
:mod:`rigidseg.datasets.libigl_files`, the SE(3) logarithm and exponential
:mod:`rigidseg.datasets.se3` (all re-exported here).
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Union

import numpy as np

from ..errors import InputError
from ..evaluation.truth import bone_depths, bone_parents
from .libigl_files import PathLike, pose_files, read_dmat, read_obj, read_tgf, read_tmat
from .se3 import se3_exp, se3_log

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
        # blend the 3x4 matrices per vertex, then apply them: O(n B) memory per frame;
        # einsum, not BLAS, whose threaded sums round differently with the thread count
        blended = np.einsum("nb,bk->nk", weights, tr[f, :, :3, :].reshape(tr.shape[1], 12)).reshape(-1, 3, 4)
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
