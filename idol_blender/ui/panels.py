"""The sidebar panel: 3D View > Sidebar (N) > IDOL."""
import bpy

from .dependencies import draw_dependencies


class IDOL_PT_main(bpy.types.Panel):
    bl_label = "IDOL Avatars"
    bl_idname = "IDOL_PT_main"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "IDOL"

    def draw(self, context) -> None:
        draw_main(self.layout, context)


def draw_main(layout, context) -> None:
    """Dependency status; with every dependency present: photo, options, reconstruct."""
    report = draw_dependencies(layout.box(), context, detailed=False)
    if report.missing:
        return  # nothing below works without torch & co; the box says what to do

    settings = context.scene.idol
    draw_photo(layout, settings)
    draw_options(layout, settings)
    draw_reconstruct_section(layout, context)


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


def draw_options(layout, settings) -> None:
    col = layout.column()
    col.use_property_split = True
    col.use_property_decorate = False
    col.prop(settings, "avatar_name")
    col.prop(settings, "pose_to_photo")


def draw_reconstruct_section(layout, context) -> None:
    """PLACE OF THE RECONSTRUCT BUTTON (issue 6, IDOL_OT_reconstruct: not written yet).

    The reconstruct operator draws here: its button (enabled once scene.idol.image is set),
    the progress bar + stage text + cancel while it runs, and its last error line.
    Deliberately empty until that operator exists (no placeholder operator).
    """
