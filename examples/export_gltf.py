"""A global segmentation exported as a rigidly skinned GLB (plays in Blender, three.js),
with the per-cluster motions as JSON and the labels as .npy.

    python examples/export_gltf.py [OUT_DIR]
"""
import sys
import tempfile
from pathlib import Path

import rigidseg
from rigidseg.evaluation import rigid_reconstruction_error
from rigidseg.export.writers import write_gltf, write_labels, write_motions
from rigidseg.datasets.synthetic import articulated_figure

out = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp())
figure = articulated_figure(num_vertices=1500, num_frames=16, blend=0.05)
frames = rigidseg.load_sequence(figure.vertices, faces=figure.faces)
seg = rigidseg.segment(frames, mode="global")

write_gltf(seg, frames, out / "figure.glb", fps=24)   # one bone per cluster, weight 1
write_motions(seg, out / "motions.json")             # 4x4 matrices and residuals per frame
write_labels(seg, out / "labels.npy")                # (frames, vertices) int32
erms = rigid_reconstruction_error(figure.vertices, seg.labels[0])
print(f"{seg.num_clusters[0]} bones, ERMS {erms:.3f} -> {out / 'figure.glb'}")
