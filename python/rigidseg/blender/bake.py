"""Run by Blender's Python (``bpy``), never imported by rigidseg itself: import an
Alembic/FBX/USD file into an empty scene and write every frame's evaluated mesh to an
``.npz``, or write an ``.npz`` of frames as an Alembic file.

It needs only ``bpy`` and ``numpy`` (Blender ships both), so the same script serves
``blender --background --python bake.py -- ARGS`` and ``python bake.py ARGS`` in an
environment with the ``bpy`` module::

    bake.py read  IN.abc|IN.fbx|IN.usd OUT.npz [--fps N]
    bake.py write-abc IN.npz OUT.abc

The ``.npz`` read back holds ``vertices`` (frames, V, 3) float64 and ``faces`` (F, 3)
when the connectivity is one for all frames, else ``vertices_K``/``faces_K`` per frame;
``times`` (seconds), ``fps`` and ``names`` (the mesh objects, concatenated in name
order). Coordinates are the file's: Blender's axis and unit conversions are undone.
"""
import json
import os
import sys

import numpy as np

import bpy

# Blender is Z-up, Alembic and USD's default Y-up: the importers turn (x, y, z) into
# (x, -z, y); this is the inverse.
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def fail(message):
    sys.stderr.write(f"rigidseg-bake: {message}\n")
    sys.exit(3)


def empty_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)


def fbx_unit_scale(path):
    """The file's UnitScaleFactor (centimetres per unit), as Blender's importer reads it."""
    from io_scene_fbx import parse_fbx
    from io_scene_fbx.import_fbx import elem_find_first, elem_props_get_number

    root, _ = parse_fbx.parse(path)
    settings = elem_find_first(root, b"GlobalSettings")
    props = elem_find_first(settings, b"Properties70") if settings is not None else None
    return elem_props_get_number(props, b"UnitScaleFactor", 1.0) if props is not None else 1.0


def usd_up_axis(path):
    """The stage's upAxis as a text layer states it (USD's fallback, Y, otherwise)."""
    import re

    with open(path, "rb") as fh:
        head = fh.read(65536)
    found = re.search(rb'upAxis\s*=\s*"([YZ])"', head)
    return found.group(1).decode() if found else "Y"


def import_file(path):
    """Import ``path``; returns the matrix that maps Blender's coordinates to the file's."""
    ext = os.path.splitext(path)[1].lower()
    scene = bpy.context.scene
    if ext == ".abc":
        bpy.ops.wm.alembic_import(filepath=path, set_frame_range=True, scale=1.0)
        return Z_UP_TO_Y_UP
    if ext == ".fbx":
        import addon_utils

        addon_utils.enable("io_scene_fbx", default_set=True)
        scene.unit_settings.system = "METRIC"
        scene.unit_settings.scale_length = 1.0
        # identity axis conversion; the unit factor the importer applies is undone by global_scale
        unit = fbx_unit_scale(path)
        bpy.ops.import_scene.fbx(filepath=path, use_manual_orientation=True, axis_forward="Y", axis_up="Z",
                                 global_scale=100.0 / unit, use_anim=True, use_custom_normals=False)
        return np.eye(3)
    if ext in (".usd", ".usda", ".usdc", ".usdz"):
        bpy.ops.wm.usd_import(filepath=path, set_frame_range=True, scale=1.0, apply_unit_conversion_scale=False)
        return Z_UP_TO_Y_UP if usd_up_axis(path) == "Y" else np.eye(3)
    if ext in (".gltf", ".glb"):
        bpy.ops.import_scene.gltf(filepath=path)
        return Z_UP_TO_Y_UP  # glTF is Y-up
    fail(f"{path}: Blender cannot import {ext} here")


def frame_range(scene):
    """First and last frame of the animation: the scene's range, widened to the actions'."""
    start, end = scene.frame_start, scene.frame_end
    ranges = [a.frame_range for a in bpy.data.actions]
    for ob in bpy.data.objects:
        cache = [m for m in ob.modifiers if m.type == "MESH_SEQUENCE_CACHE"]
        if cache and cache[0].cache_file is not None:
            cf = cache[0].cache_file
            ranges.append((cf.frame_start if hasattr(cf, "frame_start") else start,
                           cf.frame_end if hasattr(cf, "frame_end") else end))
    if ranges:
        start = int(round(min(r[0] for r in ranges)))
        end = int(round(max(r[1] for r in ranges)))
    return start, max(start, end)


def evaluated_meshes(depsgraph, objects, to_file):
    verts, faces, offset = [], [], 0
    for ob in objects:
        ev = ob.evaluated_get(depsgraph)
        me = ev.to_mesh()
        try:
            n = len(me.vertices)
            co = np.empty(n * 3, dtype=np.float32)
            me.vertices.foreach_get("co", co)
            co = co.reshape(n, 3).astype(np.float64)
            m = np.array(ev.matrix_world, dtype=np.float64)
            co = co @ m[:3, :3].T + m[:3, 3]
            me.calc_loop_triangles()
            tris = np.empty(len(me.loop_triangles) * 3, dtype=np.int64)
            me.loop_triangles.foreach_get("vertices", tris)
        finally:
            ev.to_mesh_clear()
        verts.append(co @ to_file.T)
        faces.append(tris.reshape(-1, 3) + offset)
        offset += n
    return np.concatenate(verts), np.concatenate(faces)


def read(path, out, fps=None):
    empty_scene()
    to_file = import_file(path)
    scene = bpy.context.scene
    shapes = {pb.custom_shape for ob in scene.objects if ob.type == "ARMATURE" for pb in ob.pose.bones}
    # bone display shapes (the glTF importer adds one) are not the file's geometry
    objects = sorted((ob for ob in scene.objects if ob.type == "MESH" and ob not in shapes), key=lambda o: o.name)
    if not objects:
        fail(f"{path}: holds no mesh")
    scene_fps = scene.render.fps / scene.render.fps_base
    start, end = frame_range(scene)
    if fps:
        count = int(np.floor((end - start) / scene_fps * fps + 1e-9)) + 1
        frames = start + np.arange(count) * scene_fps / fps
    else:
        frames = np.arange(start, end + 1, dtype=np.float64)
    arrays, faces_all = {}, []
    for k, f in enumerate(frames):
        whole = int(np.floor(f))
        scene.frame_set(whole, subframe=float(f - whole))
        v, faces = evaluated_meshes(bpy.context.evaluated_depsgraph_get(), objects, to_file)
        arrays[f"vertices_{k}"] = v
        faces_all.append(faces)
    same = all(f.shape == faces_all[0].shape and np.array_equal(f, faces_all[0]) for f in faces_all)
    if same and len({a.shape for a in arrays.values()}) == 1:
        data = {"vertices": np.stack([arrays[f"vertices_{k}"] for k in range(len(frames))]), "faces": faces_all[0]}
    else:
        data = dict(arrays)
        data.update({f"faces_{k}": f for k, f in enumerate(faces_all)})
    data["times"] = (frames - frames[0]) / scene_fps
    data["fps"] = np.array(scene_fps if not fps else fps)
    data["names"] = np.array(json.dumps([ob.name for ob in objects]))
    data["bones"] = np.array(sum(len(ob.data.bones) for ob in scene.objects if ob.type == "ARMATURE"))
    np.savez(out, **data)


def write_abc(npz, out):
    """An Alembic file of the frames of ``npz`` (``vertices``, ``faces``; optional
    ``labels`` (frames, V) stored as a per-frame ``cluster`` attribute and ``fps``)."""
    empty_scene()
    z = np.load(npz, allow_pickle=False)
    V, F = z["vertices"], z["faces"]
    scene = bpy.context.scene
    scene.render.fps = int(round(float(z["fps"]))) if "fps" in z else 24
    me = bpy.data.meshes.new("rigidseg")
    me.from_pydata((V[0] @ Z_UP_TO_Y_UP).tolist(), [], F.tolist())
    me.update()
    ob = bpy.data.objects.new("rigidseg", me)
    scene.collection.objects.link(ob)
    ob.shape_key_add(name="Basis")
    for k in range(1, len(V)):  # one shape key per frame, each fully on at its frame only
        key = ob.shape_key_add(name=f"frame_{k}")
        key.data.foreach_set("co", (V[k] @ Z_UP_TO_Y_UP).astype(np.float32).ravel())
        for f in sorted({k - 1, k, k + 1} & set(range(len(V)))):
            key.value = 1.0 if f == k else 0.0
            key.keyframe_insert("value", frame=f)
    if "colors" in z:  # linear RGBA per vertex, of the first frame
        attr = me.color_attributes.new("cluster_color", "FLOAT_COLOR", "POINT")
        attr.data.foreach_set("color", z["colors"].astype(np.float32).ravel())
    if "labels" in z:
        attr = me.attributes.new("cluster", "INT", "POINT")
        attr.data.foreach_set("value", z["labels"][0].astype(np.int32))
    scene.frame_start, scene.frame_end = 0, len(V) - 1
    bpy.ops.wm.alembic_export(filepath=out, start=0, end=len(V) - 1, export_custom_properties=True,
                              evaluation_mode="RENDER")


def main(argv):
    if "--" in argv:
        argv = argv[argv.index("--") + 1:]
    else:
        argv = argv[1:]
    if len(argv) >= 3 and argv[0] == "read":
        fps = float(argv[argv.index("--fps") + 1]) if "--fps" in argv else None
        read(argv[1], argv[2], fps)
    elif len(argv) == 3 and argv[0] == "write-abc":
        write_abc(argv[1], argv[2])
    else:
        fail("usage: bake.py read IN OUT.npz [--fps N] | write-abc IN.npz OUT.abc")


if __name__ == "__main__":
    main(sys.argv)
