"""Run with a Python that has ``bpy`` (the tests' independent writer of Alembic and
FBX): ``python make_fixtures.py IN.npz OUT_DIR``.

IN.npz holds ``vertices`` (frames, V, 3), ``faces``, ``parts`` (V,) and
``bone_transforms`` (frames, parts, 4, 4). Writes ``shapes.abc`` and ``shapes.fbx``
(one shape key per frame, keyed fully on at its frame), ``skinned.fbx`` (an armature
with one bone per part, each vertex weight 1 on its part, keyed with the parts'
transforms) and ``topology.abc`` (the shape-keyed mesh under a Decimate modifier keyed
from ratio 1 to 0.5: its connectivity changes over time). Blender's exporters are given identity axis and unit conversions where
they have them, so the files hold the input's coordinates (Alembic is Y-up: the scene
holds them rotated to Blender's Z-up, and the exporter rotates them back).
"""
import sys

import numpy as np

import bpy

Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # file (Y-up) -> Blender (Z-up), row vectors


def reset():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps = 24
    return scene


def mesh_object(vertices, faces, name="figure"):
    me = bpy.data.meshes.new(name)
    me.from_pydata(vertices.tolist(), [], faces.tolist())
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def shape_keyed(V, F, to_scene):
    ob = mesh_object(V[0] @ to_scene, F)
    ob.shape_key_add(name="Basis")
    for k in range(1, len(V)):
        key = ob.shape_key_add(name=f"frame_{k}")
        key.data.foreach_set("co", (V[k] @ to_scene).astype(np.float32).ravel())
        for f in sorted({k - 1, k, k + 1} & set(range(len(V)))):
            key.value = 1.0 if f == k else 0.0
            key.keyframe_insert("value", frame=f)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 0, len(V) - 1
    return ob


def skinned(V, F, parts, T):
    """Bones at the origin with identity rest pose: pose matrix = the part's transform."""
    import mathutils

    ob = mesh_object(V[0], F)
    arm_data = bpy.data.armatures.new("rig")
    arm = bpy.data.objects.new("rig", arm_data)
    bpy.context.scene.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    names = [f"part_{p}" for p in range(T.shape[1])]
    for n in names:
        b = arm_data.edit_bones.new(n)
        b.head, b.tail = (0, 0, 0), (0, 0.1, 0)
    bpy.ops.object.mode_set(mode="OBJECT")
    ob.parent = arm
    mod = ob.modifiers.new("rig", "ARMATURE")
    mod.object = arm
    rest0 = np.linalg.inv(T[0])  # the mesh is frame 0: bind each part at its frame-0 transform
    for p, n in enumerate(names):
        group = ob.vertex_groups.new(name=n)
        group.add([int(i) for i in np.flatnonzero(parts == p)], 1.0, "REPLACE")
    for k in range(len(T)):
        for p, n in enumerate(names):
            pb = arm.pose.bones[n]
            # bone rest frame: head at origin, Y along the bone (X-Y-Z of the armature)
            pb.matrix_basis = mathutils.Matrix((T[k, p] @ rest0[p]).tolist())
            pb.keyframe_insert("location", frame=k)
            pb.keyframe_insert("rotation_quaternion", frame=k)
            pb.keyframe_insert("scale", frame=k)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 0, len(T) - 1


def export_fbx(path, **extra):
    bpy.ops.export_scene.fbx(filepath=path, bake_anim=True, bake_anim_use_all_actions=False,
                             bake_anim_use_nla_strips=False, bake_anim_simplify_factor=0.0,
                             axis_forward="Y", axis_up="Z", apply_unit_scale=False, add_leaf_bones=False,
                             **extra)


def main(npz, out):
    z = np.load(npz)
    V, F, parts, T = z["vertices"], z["faces"], z["parts"], z["bone_transforms"]
    reset()
    shape_keyed(V, F, Y_UP)
    bpy.ops.wm.alembic_export(filepath=f"{out}/shapes.abc", start=0, end=len(V) - 1)
    reset()
    shape_keyed(V, F, np.eye(3))
    export_fbx(f"{out}/shapes.fbx")
    reset()
    skinned(V, F, parts, T)
    export_fbx(f"{out}/skinned.fbx")
    reset()
    ob = shape_keyed(V, F, Y_UP)
    decimate = ob.modifiers.new("decimate", "DECIMATE")
    for f, ratio in ((0, 1.0), (len(V) // 2, 1.0), (len(V) - 1, 0.5)):
        decimate.ratio = ratio
        decimate.keyframe_insert("ratio", frame=f)
    bpy.ops.wm.alembic_export(filepath=f"{out}/topology.abc", start=0, end=len(V) - 1)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
