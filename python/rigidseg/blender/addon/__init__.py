"""rigidseg for Blender: split the active animated mesh into its rigid parts.

Object > Rigid parts (rigidseg) runs rigidseg in Blender's process on the active mesh
as it plays (mesh cache, shape keys, armature or Alembic driven: whatever the
depsgraph evaluates), frame by frame over the scene's range. It then:

* adds a colour attribute ``rigidseg_color`` (one colour per cluster, the colours of
  rigidseg's other outputs) and an integer attribute ``rigidseg_cluster``;
* for global results, adds an armature ``<mesh>_rigidseg_rig`` with one bone per rigid
  part and a copy of the mesh, ``<mesh>_rigid``, bound to it (weight-1 vertex groups),
  with keyframes from the parts' motions: the copy plays back the rigid model;
* reports progress in the status bar, stage by stage.

rigidseg must be importable by Blender's Python (see rigidseg's README, "Use it from
Blender / Houdini / Maya"). ``rigidseg blender-addon --out rigidseg_addon.zip`` packs
this folder for Edit > Preferences > Add-ons > Install from Disk.
"""
bl_info = {
    "name": "rigidseg: rigid parts of an animated mesh",
    "author": "rigidseg",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "View3D > Object > Rigid parts (rigidseg)",
    "description": "Segment the active animated mesh into rigidly moving parts; colour them and rig them",
    "category": "Animation",
}

import bpy  # noqa: E402
import numpy as np  # noqa: E402

INSTALL_HINT = ("rigidseg is not installed in Blender's Python: run "
                "\"<Blender's python> -m pip install rigidseg-*.whl\" (README: Use it from Blender)")


def evaluated_frames(context, ob, frames, progress=None):
    """World-space vertices (frames, V, 3) and triangles (F, 3) of ``ob`` as it plays."""
    scene = context.scene
    current = scene.frame_current
    verts, faces = [], None
    try:
        for k, f in enumerate(frames):
            scene.frame_set(f)
            ev = ob.evaluated_get(context.evaluated_depsgraph_get())
            me = ev.to_mesh()
            try:
                co = np.empty(3 * len(me.vertices), dtype=np.float32)
                me.vertices.foreach_get("co", co)
                m = np.array(ev.matrix_world, dtype=np.float64)
                verts.append(co.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3])
                if faces is None:
                    me.calc_loop_triangles()
                    tris = np.empty(3 * len(me.loop_triangles), dtype=np.int64)
                    me.loop_triangles.foreach_get("vertices", tris)
                    faces = tris.reshape(-1, 3)
            finally:
                ev.to_mesh_clear()
            if progress:
                progress(k + 1, len(frames), "reading frames")
    finally:
        scene.frame_set(current)
    if len({v.shape for v in verts}) != 1:
        raise ValueError("the mesh changes its vertex count while it plays; rigidseg's Blender add-on needs one "
                         "vertex count (a dynamic mesh)")
    return np.stack(verts), faces


def add_colors(me, labels):
    """``rigidseg_color`` (linear RGBA per vertex) and ``rigidseg_cluster`` on mesh ``me``."""
    from rigidseg.colors import linear_colors

    for name in ("rigidseg_color", "rigidseg_cluster"):
        if name in me.attributes:
            me.attributes.remove(me.attributes[name])
    color = me.color_attributes.new("rigidseg_color", "FLOAT_COLOR", "POINT")
    rgba = np.concatenate([linear_colors(labels), np.ones((len(labels), 1))], axis=1)
    color.data.foreach_set("color", rgba.astype(np.float32).ravel())
    me.color_attributes.active_color = color
    ids = me.attributes.new("rigidseg_cluster", "INT", "POINT")
    ids.data.foreach_set("value", np.asarray(labels, dtype=np.int32))


def add_rig(context, ob, seg, v0, faces, frames):
    """An armature with one bone per part and a copy of the mesh bound to it, keyed with
    the parts' motions from the first frame (``seg.global_transforms``)."""
    import mathutils
    from rigidseg.export.writers import rigid_joint_motion

    ids, centroid, joint, _, _ = rigid_joint_motion(seg, v0)
    T = np.asarray(seg.global_transforms)
    scene = context.scene
    arm_data = bpy.data.armatures.new(f"{ob.name}_rigidseg_rig")
    rig = bpy.data.objects.new(f"{ob.name}_rigidseg_rig", arm_data)
    scene.collection.objects.link(rig)
    me = bpy.data.meshes.new(f"{ob.name}_rigid")
    me.from_pydata(v0.tolist(), [], np.asarray(faces).tolist())
    me.update()
    copy = bpy.data.objects.new(f"{ob.name}_rigid", me)
    scene.collection.objects.link(copy)
    add_colors(me, np.asarray(seg.labels[0]))
    names = [f"cluster_{int(c)}" for c in ids]
    size = 0.05 * float(np.linalg.norm(np.ptp(v0, axis=0))) or 0.1
    previous = context.view_layer.objects.active
    context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    for name, c in zip(names, centroid):  # rest: head at the centroid, along +Z, no roll
        bone = arm_data.edit_bones.new(name)
        bone.head = tuple(c)
        bone.tail = (c[0], c[1], c[2] + size)
        bone.roll = 0.0
    bpy.ops.object.mode_set(mode="OBJECT")
    context.view_layer.objects.active = previous
    for i, name in enumerate(names):
        copy.vertex_groups.new(name=name).add([int(v) for v in np.flatnonzero(joint == i)], 1.0, "REPLACE")
    mod = copy.modifiers.new("rigidseg", "ARMATURE")
    mod.object = rig
    for i, name in enumerate(names):
        pb = rig.pose.bones[name]
        pb.rotation_mode = "QUATERNION"
        rest = np.array(arm_data.bones[name].matrix_local, dtype=np.float64)
        rest_inv = np.linalg.inv(rest)
        for k, f in enumerate(frames):
            # skinning moves a vertex by rest @ basis @ rest^-1, which must be T_c(k)
            pb.matrix_basis = mathutils.Matrix((rest_inv @ T[i, k] @ rest).tolist())
            pb.keyframe_insert("location", frame=f)
            pb.keyframe_insert("rotation_quaternion", frame=f)
    return rig, copy


class RIGIDSEG_OT_segment(bpy.types.Operator):
    """Split the active animated mesh into rigidly moving parts (rigidseg)"""

    bl_idname = "rigidseg.segment"
    bl_label = "Rigid parts (rigidseg)"
    bl_options = {"REGISTER", "UNDO"}

    mode: bpy.props.EnumProperty(
        name="Mode", items=[("global", "Global", "one segmentation for the whole animation, and a rig"),
                            ("time-varying", "Time-varying", "one segmentation per frame")], default="global")
    window: bpy.props.IntProperty(name="Window", default=5, min=2, description="frames per time window")
    min_cluster_size: bpy.props.FloatProperty(name="Smallest part", default=0.01, min=0.0, max=0.5,
                                              description="fraction of the surface")
    rig: bpy.props.BoolProperty(name="Add a rig", default=True,
                                description="global mode: an armature with one bone per part and a rigid copy")

    @classmethod
    def poll(cls, context):
        return context.active_object is not None and context.active_object.type == "MESH"

    def execute(self, context):
        try:
            import rigidseg
        except ImportError:
            self.report({"ERROR"}, INSTALL_HINT)
            return {"CANCELLED"}
        ob = context.active_object
        scene = context.scene
        frames = list(range(scene.frame_start, scene.frame_end + 1))
        wm = context.window_manager
        workspace = getattr(context, "workspace", None)

        def progress(done, total, stage="frames"):
            if workspace is not None:
                workspace.status_text_set(f"rigidseg: {stage} {done}/{total}" if total > 1 else f"rigidseg: {stage}")
            wm.progress_update(100.0 * done / max(total, 1))

        wm.progress_begin(0, 100)
        try:
            V, F = evaluated_frames(context, ob, frames, progress)
            seg = rigidseg.segment(V, faces=F, mode=self.mode, window=min(self.window, len(frames)),
                                   min_cluster_size=self.min_cluster_size, progress=progress)
            add_colors(ob.data, np.asarray(seg.labels[scene.frame_current - frames[0]]
                                           if frames[0] <= scene.frame_current <= frames[-1] else seg.labels[0]))
            if self.rig and seg.mode == "global" and seg.global_transforms is not None:
                progress(0, 1, "rig")
                add_rig(context, ob, seg, V[0], F, frames)
        except (rigidseg.InputError, ValueError) as exc:
            self.report({"ERROR"}, f"rigidseg: {exc}")
            return {"CANCELLED"}
        finally:
            wm.progress_end()
            if workspace is not None:
                workspace.status_text_set(None)
        ob["rigidseg_clusters"] = int(max(seg.num_clusters))
        self.report({"INFO"}, f"rigidseg: {max(seg.num_clusters)} parts over {len(frames)} frames ({seg.mode})")
        return {"FINISHED"}


def menu(self, context):
    self.layout.operator(RIGIDSEG_OT_segment.bl_idname)


def register():
    bpy.utils.register_class(RIGIDSEG_OT_segment)
    bpy.types.VIEW3D_MT_object.append(menu)


def unregister():
    bpy.types.VIEW3D_MT_object.remove(menu)
    bpy.utils.unregister_class(RIGIDSEG_OT_segment)
