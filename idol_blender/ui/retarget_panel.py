"""3D View > Sidebar > IDOL > Retarget: mocap (file or scene armature) onto the avatar rig."""
import bpy

from .panels import IDOLSubPanel

from .. import deps

_HOW_ICON = {"user": 'GREASEPENCIL', "topology": 'OUTLINER_DATA_ARMATURE'}


class IDOL_UL_bone_map(bpy.types.UIList):
    """SMPL-X joint -> source bone rows; the source field searches the source's bones.
    The list's own filter (the little triangle) filters by SMPL-X joint name."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        rs = data
        row = layout.row(align=True)
        split = row.split(factor=0.42, align=True)
        split.label(text=item.name, icon=_HOW_ICON.get(item.how, 'BONE_DATA' if item.source else 'BLANK1'))
        split.prop_search(item, "source", rs, "source_bones", text="", icon='NONE')


def draw_retarget(layout, context) -> None:
    from ..operators.retarget import job_for

    rs = context.scene.idol.retarget
    col = layout.column()
    col.use_property_split = True
    col.use_property_decorate = False
    col.prop(rs, "source_type", expand=True)
    if rs.source_type == 'FILE':
        col.prop(rs, "filepath")
    elif rs.source_type == 'VIDEO':
        col.prop(rs, "video_path")
        col.prop(rs, "video_person")
        row = col.row(align=True)
        row.prop(rs, "video_start")
        row.prop(rs, "video_end")
    else:
        col.prop(rs, "armature")
    col.prop(rs, "target")

    box = layout.box()
    head = box.row(align=True)
    head.label(text="Bone Map", icon='GROUP_BONE')
    head.operator("idol.retarget_detect", text="Detect", icon='VIEWZOOM')
    if len(rs.bone_map):
        mapped = sum(1 for item in rs.bone_map if item.source)
        box.label(text=f"{mapped} / {len(rs.bone_map)} mapped ({rs.map_preset or 'custom'})")
        if not _map_is_current(context, rs):
            box.label(text="Detected for another source: Bake detects again", icon='ERROR')
        box.template_list("IDOL_UL_bone_map", "", rs, "bone_map", rs, "bone_map_index", rows=8)
    else:
        box.label(text="Not detected yet (Bake detects it automatically)")

    opts = layout.column()
    opts.use_property_split = True
    opts.use_property_decorate = False
    opts.prop(rs, "use_scene_fps")
    sub = opts.row()
    sub.enabled = not rs.use_scene_fps
    sub.prop(rs, "fps")
    opts.prop(rs, "foot_cleanup")
    opts.prop(rs, "root_scale_mode")
    if rs.root_scale_mode == 'MANUAL':
        opts.prop(rs, "root_scale")
    opts.prop(rs, "frame_start")
    opts.prop(rs, "set_scene_range")

    st = job_for(context.scene)
    if st is None:
        row = layout.row()
        row.scale_y = 1.4
        row.operator("idol.retarget_bake", icon='ACTION')
        return
    c = layout.column(align=True)
    if hasattr(c, "progress"):  # Blender 4.0+
        c.progress(factor=st.fraction, type='BAR', text=st.stage)
    else:
        c.label(text=f"{st.stage} ({100 * st.fraction:.0f} %)")
    c.operator("idol.retarget_cancel", icon='CANCEL')


def _map_is_current(context, rs) -> bool:
    from ..operators.retarget import source_key_of

    return rs.map_source == source_key_of(rs)


class IDOL_PT_retarget(IDOLSubPanel, bpy.types.Panel):
    bl_label = "Retarget Mocap"
    bl_idname = "IDOL_PT_retarget"

    @classmethod
    def poll(cls, context):
        return getattr(context.scene, "idol", None) is not None and not deps.report().missing

    def draw(self, context) -> None:
        draw_retarget(self.layout, context)


classes = (IDOL_UL_bone_map, IDOL_PT_retarget)
