"""trimesh ``Trimesh`` and Open3D ``TriangleMesh`` objects, as a list of frames."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from .sequences import ArraySequence, Mesh, MeshSequence, check_mesh


def is_mesh_object(obj) -> bool:
    if isinstance(obj, (np.ndarray, str, Path, list, tuple, dict)) or isinstance(obj, MeshSequence):
        return False
    return hasattr(obj, "vertices") and (hasattr(obj, "faces") or hasattr(obj, "triangles"))


def mesh_arrays(obj, where: str = "mesh") -> Mesh:
    """Vertices and faces of a trimesh ``Trimesh`` or an Open3D ``TriangleMesh``."""
    if not is_mesh_object(obj):
        raise InputError(f"{where}: {type(obj).__name__} is not a trimesh or Open3D triangle mesh")
    faces = obj.triangles if hasattr(obj, "triangles") and not hasattr(obj, "faces") else obj.faces
    return check_mesh(np.asarray(obj.vertices), np.asarray(faces), where)


def from_mesh_objects(meshes) -> ArraySequence:
    """A sequence from a list of trimesh/Open3D meshes, one per frame.

    Examples
    --------
    >>> import trimesh
    >>> from rigidseg.io.objects import from_mesh_objects
    >>> box = trimesh.creation.box()
    >>> seq = from_mesh_objects([box, box.copy().apply_translation([1, 0, 0])])
    >>> len(seq), float(seq.read(1)[0][:, 0].min())
    (2, 0.5)
    """
    if is_mesh_object(meshes):
        raise InputError("one mesh is not a sequence: give a list with one mesh per frame")
    if not meshes:
        raise InputError("the list of meshes is empty")
    pairs = [mesh_arrays(m, f"frame {i}") for i, m in enumerate(meshes)]
    kind = type(meshes[0])
    return ArraySequence(pairs, source=f"<{kind.__module__.split('.')[0]}.{kind.__name__} list>")
