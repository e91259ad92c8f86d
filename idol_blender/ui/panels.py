"""The sidebar panel: 3D View > Sidebar (N) > IDOL."""
import bpy

from .dependencies import draw_dependencies


class IDOLSidebar:
    """Where every IDOL panel lives: 3D View > Sidebar > IDOL."""

    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "IDOL"


class IDOLSubPanel(IDOLSidebar):
    """A collapsed sub-panel of the main IDOL panel."""

    bl_parent_id = "IDOL_PT_main"
    bl_options = {'DEFAULT_CLOSED'}


class IDOL_PT_main(IDOLSidebar, bpy.types.Panel):
    bl_label = "IDOL Avatars"
    bl_idname = "IDOL_PT_main"

    def draw(self, context) -> None:
        draw_main(self.layout, context)


def draw_main(layout, context) -> None:
    """Dependency status; with every dependency present: photo, options, reconstruct."""
    report = draw_dependencies(layout.box(), context, detailed=False)
    if report.missing:
        return  # nothing below works without torch & co; the box says what to do

    settings = context.scene.idol
    draw_photo(layout, settings)
    draw_extra_photos(layout, settings)
    draw_options(layout, settings)
    draw_reconstruct_section(layout, context)
    draw_display(layout, context)
    draw_sources(layout, context)


def draw_display(layout, context) -> None:
    """The active avatar's splat display: three buttons, the current mode pressed."""
    from ..errors import AddonError
    from ..operators.display import MODE_ITEMS
    from ..scene.readback import active_avatar
    from ..scene import nodes

    try:
        _, splats = active_avatar(context)
    except AddonError:
        return
    if "IDOL Splats" not in splats.modifiers or splats.modifiers["IDOL Splats"].node_group is None:
        return
    current = nodes.get_display_mode(splats)
    col = layout.column(align=True)
    col.label(text=f"Display: {splats.name}", icon='SHADING_RENDERED')
    row = col.row(align=True)
    for key, label, _ in MODE_ITEMS:
        row.operator("idol.display_mode", text=label, depress=key == current).mode = key


def draw_photo(layout, settings) -> None:
    col = layout.column()
    col.label(text="Photo", icon='IMAGE_DATA')
    col.template_ID(settings, "image", open="image.open")
    image = settings.image
    if image is not None:
        col.template_icon(icon_value=layout.icon(image), scale=8.0)
        w, h = image.size[:]
        if w and h:
            col.label(text=f"{w} x {h} px")


def draw_extra_photos(layout, settings) -> None:
    """The optional extra photos of the same person: one slot each (picker, thumbnail, remove), Add."""
    col = layout.column(align=True)
    col.label(text="Extra Photos (optional: the back, a side)", icon='IMAGE_REFERENCE')
    for i, item in enumerate(settings.extra_photos):
        box = col.box()
        row = box.row(align=True)
        row.template_ID(item, "image", open="image.open")
        row.operator("idol.extra_photo_remove", text="", icon='X').index = i
        if item.image is not None:
            box.template_icon(icon_value=layout.icon(item.image), scale=4.0)
    col.operator("idol.extra_photo_add", icon='ADD')


def draw_sources(layout, context) -> None:
    """The active avatar's source photos (rig property written by Reconstruct), thumbnails where
    the image is in the file."""
    from ..operators.reconstruct import PROP_SOURCE_PHOTOS

    obj = context.active_object
    rig = obj if obj is not None and PROP_SOURCE_PHOTOS in obj else getattr(obj, "parent", None)
    if rig is None or PROP_SOURCE_PHOTOS not in rig:
        return
    names = [str(n) for n in rig[PROP_SOURCE_PHOTOS]]
    if not names:
        return
    col = layout.column(align=True)
    col.label(text=f"Made from {len(names)} photo{'s' if len(names) > 1 else ''}:", icon='FILE_IMAGE')
    by_file = {bpy.path.basename(im.filepath): im for im in bpy.data.images if im.filepath}
    grid = col.grid_flow(columns=min(len(names), 3), even_columns=True, align=True)
    for i, name in enumerate(names):
        cell = grid.column(align=True)
        image = by_file.get(name)
        if image is not None:
            cell.template_icon(icon_value=layout.icon(image), scale=3.0)
        cell.label(text=("main: " if i == 0 else "") + name)


def draw_options(layout, settings) -> None:
    col = layout.column()
    col.use_property_split = True
    col.use_property_decorate = False
    col.prop(settings, "avatar_name")
    col.prop(settings, "pose_to_photo")
    col.prop(settings, "clothing_layer")


def draw_reconstruct_section(layout, context) -> None:
    """The Reconstruct button, or the running job's progress bar, stage text and Cancel."""
    from ..operators.reconstruct import job_for

    job = job_for(context.scene)
    if job is None:
        row = layout.row()
        row.scale_y = 1.4
        row.operator("idol.reconstruct", icon='OUTLINER_OB_ARMATURE')
        return
    st = job.state()
    col = layout.column(align=True)
    if hasattr(col, "progress"):  # Blender 4.0+
        col.progress(factor=st.fraction, type='BAR', text=st.stage)
    else:
        col.label(text=f"{st.stage} ({100 * st.fraction:.0f} %)")
    col.operator("idol.cancel_reconstruct", icon='CANCEL')
