"""Run with a Python that has ``bpy`` and rigidseg: ``python addon_check.py ADDON.zip IN.npz OUT.npz``.

Installs and enables the add-on from its zip as a user would, builds the figure of
IN.npz as a shape-keyed mesh, runs Object > Rigid parts (global), and writes what it
made: the colour attribute, the cluster attribute, the rig's bone count, and the rigid
copy's evaluated vertices at every frame.
"""
import sys

import numpy as np

import bpy  # first: it puts Blender's own modules (addon_utils) on the path
import addon_utils  # noqa: E402


def main(addon_zip, npz, out):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.preferences.addon_install(filepath=addon_zip, overwrite=True)
    addon_utils.enable("rigidseg_addon", default_set=True, handle_error=None)
    assert hasattr(bpy.ops.rigidseg, "segment"), "the add-on did not register its operator"
    z = np.load(npz)
    V, F = z["vertices"], z["faces"]
    scene = bpy.context.scene
    me = bpy.data.meshes.new("figure")
    me.from_pydata(V[0].tolist(), [], F.tolist())
    me.update()
    ob = bpy.data.objects.new("figure", me)
    scene.collection.objects.link(ob)
    ob.shape_key_add(name="Basis")
    for k in range(1, len(V)):
        key = ob.shape_key_add(name=f"frame_{k}")
        key.data.foreach_set("co", V[k].astype(np.float32).ravel())
        for f in sorted({k - 1, k, k + 1} & set(range(len(V)))):
            key.value = 1.0 if f == k else 0.0
            key.keyframe_insert("value", frame=f)
    scene.frame_start, scene.frame_end = 0, len(V) - 1
    scene.frame_set(0)
    bpy.context.view_layer.objects.active = ob
    result = bpy.ops.rigidseg.segment(mode="global")
    assert result == {"FINISHED"}, result
    colors = np.empty(4 * len(me.vertices), dtype=np.float32)
    me.color_attributes["rigidseg_color"].data.foreach_get("color", colors)
    labels = np.empty(len(me.vertices), dtype=np.int32)
    me.attributes["rigidseg_cluster"].data.foreach_get("value", labels)
    rig = bpy.data.objects["figure_rigidseg_rig"]
    copy = bpy.data.objects["figure_rigid"]
    played = []
    for f in range(len(V)):
        scene.frame_set(f)
        ev = copy.evaluated_get(bpy.context.evaluated_depsgraph_get())
        m = ev.to_mesh()
        co = np.empty(3 * len(m.vertices), dtype=np.float32)
        m.vertices.foreach_get("co", co)
        ev.to_mesh_clear()
        played.append(co.reshape(-1, 3))
    np.savez(out, colors=colors.reshape(-1, 4), labels=labels, bones=len(rig.data.bones),
             clusters=int(ob["rigidseg_clusters"]), played=np.stack(played))


if __name__ == "__main__":
    main(*sys.argv[1:4])
