"""Results for other tools: motions as JSON/CSV, labels, PLY frames and glTF
(:mod:`~rigidseg.export.writers`), USD (:mod:`~.usd`); Alembic is written through
Blender (:func:`rigidseg.blender.write_alembic`). The colours and the coloured PLY
writer they share are :mod:`rigidseg.colors`."""
from ..colors import cluster_colors, linear_colors, srgb_to_linear, vertex_normals, write_colored_ply
from .usd import write_usd
from .writers import (gltf_document, matrix_to_quaternion, motions_dict, rigid_joint_motion, write_gltf, write_labels,
                      write_motions, write_motions_csv, write_motions_json, write_ply_frames)

__all__ = [
    "cluster_colors", "linear_colors", "srgb_to_linear", "vertex_normals", "write_colored_ply", "write_usd",
    "gltf_document", "matrix_to_quaternion", "motions_dict", "rigid_joint_motion", "write_gltf", "write_labels",
    "write_motions", "write_motions_csv", "write_motions_json", "write_ply_frames",
]
