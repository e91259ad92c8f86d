"""Sub-panels of the IDOL sidebar: Render & Export (Render Splats, .ply export) and Texture."""
import bpy

from .panels import IDOLSubPanel


def _ready(context) -> bool:
    from .. import deps

    return context.scene is not None and not deps.report().missing


def _avatar(context):
    from ..errors import AddonError
    from ..scene.readback import active_avatar

    try:
        return active_avatar(context)
    except AddonError:
        return None, None


class IDOL_PT_render(IDOLSubPanel, bpy.types.Panel):
    bl_label = "Render & Export"
    bl_idname = "IDOL_PT_render"

    @classmethod
    def poll(cls, context):
        return _ready(context)

    def draw(self, context) -> None:
        draw_render(self.layout, context)


def draw_render(layout, context) -> None:
    from ..operators.render import running_render

    scene = context.scene
    col = layout.column(align=True)
    if scene.camera is None:
        col.label(text="Add an active camera to render", icon='ERROR')
    loop = running_render(scene)
    if loop is not None:
        text = f"{loop.stage} ({min(loop.index + 1, len(loop.settings.frames))}/{len(loop.settings.frames)})"
        if hasattr(col, "progress"):  # Blender 4.0+
            col.progress(factor=loop.total_fraction, type='BAR', text=text)
        else:
            col.label(text=text)
        col.operator("idol.cancel_render_splats", icon='CANCEL')
        return
    row = col.row(align=True)
    op = row.operator("idol.render_splats", text="Render Frame", icon='RENDER_STILL')
    op.frames = 'CURRENT'
    op = row.operator("idol.render_splats", text="Render Range", icon='RENDER_ANIMATION')
    op.frames = 'RANGE'
    col.label(text=f"Frames {scene.frame_start} - {scene.frame_end}")
    col = layout.column(align=True)
    col.operator("idol.export_ply", text="Export .ply", icon='EXPORT')


class IDOL_PT_texture(IDOLSubPanel, bpy.types.Panel):
    bl_label = "Texture"
    bl_idname = "IDOL_PT_texture"

    @classmethod
    def poll(cls, context):
        return _ready(context)

    def draw(self, context) -> None:
        draw_texture(self.layout, context)


def draw_texture(layout, context) -> None:
    from ..operators.texture import PROP_TEXTURE

    _, splats = _avatar(context)
    if splats is None:
        layout.label(text="Select an avatar", icon='INFO')
        return
    col = layout.column(align=True)
    col.operator("idol.export_texture", icon='TEXTURE')
    image = splats.get(PROP_TEXTURE)
    if isinstance(image, bpy.types.Image):
        col.label(text=f"{image.name}: paint it in the Image Editor", icon='BRUSH_DATA')
        col.operator("idol.apply_texture", icon='IMPORT').image = image.name
    else:
        col.label(text="Export first, then paint and apply")


classes = (IDOL_PT_render, IDOL_PT_texture)  # sub-panels of IDOL_PT_main: register after it
