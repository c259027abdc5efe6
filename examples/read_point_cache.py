"""Segment a Blender point cache (PC2) whose faces come from one OBJ of the same name.

    python examples/read_point_cache.py [OUT_DIR]
"""
import struct
import sys
import tempfile
from pathlib import Path

import numpy as np

import rigidseg
from rigidseg.datasets.synthetic import two_boxes

out = Path(sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp())
V, F, _ = two_boxes(num_frames=8)

# what Blender's exporter would write: anim.pc2 (positions) + anim.obj (the mesh)
with open(out / "anim.pc2", "wb") as fh:
    fh.write(b"POINTCACHE2\0" + struct.pack("<iiffi", 1, V.shape[1], 1.0, 1.0, V.shape[0]))
    fh.write(V.astype("<f4").tobytes())
with open(out / "anim.obj", "w") as fh:
    fh.writelines(f"v {x} {y} {z}\n" for x, y, z in V[0])
    fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F)

seg = rigidseg.segment(str(out / "anim.pc2"), mode="global")   # anim.obj is found beside it
print(seg, "clusters:", seg.num_clusters[0])
print("frame 3 as a trimesh:", seg.to_trimesh(3))
