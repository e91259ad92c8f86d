"""Sub-panel of the IDOL sidebar: the avatar's body shape sliders and Apply Shape."""
import bpy

from .panels import IDOLSubPanel

from .render_panel import _avatar, _ready


class IDOL_PT_shape(IDOLSubPanel, bpy.types.Panel):
    bl_label = "Shape"
    bl_idname = "IDOL_PT_shape"

    @classmethod
    def poll(cls, context):
        return _ready(context)

    def draw(self, context) -> None:
        draw_shape(self.layout, context)


class IDOL_PT_shape_more(IDOLSubPanel, bpy.types.Panel):
    bl_label = "More"
    bl_idname = "IDOL_PT_shape_more"
    bl_parent_id = "IDOL_PT_shape"

    @classmethod
    def poll(cls, context):
        from ..operators.shape import PROP_BETAS, SLIDERS_SHOWN

        rig, _ = _avatar(context)
        return rig is not None and PROP_BETAS in rig and len(rig[PROP_BETAS]) > SLIDERS_SHOWN

    def draw(self, context) -> None:
        from ..operators.shape import SLIDERS_SHOWN

        rig, _ = _avatar(context)
        draw_sliders(self.layout, rig, SLIDERS_SHOWN, None)


def draw_sliders(layout, rig, start: int, stop) -> None:
    from ..operators.shape import PROP_BETAS

    n = len(rig[PROP_BETAS])
    col = layout.column(align=True)
    for i in range(start, min(n, stop) if stop is not None else n):
        col.prop(rig, f'["{PROP_BETAS}"]', index=i, text=f"Shape {i + 1}", slider=True)


def draw_shape(layout, context) -> None:
    from ..operators.shape import PROP_BETAS, SLIDERS_SHOWN, shape_dirty

    rig, _ = _avatar(context)
    if rig is None:
        layout.label(text="Select an avatar", icon='INFO')
        return
    if PROP_BETAS not in rig:
        layout.operator("idol.init_shape", icon='MOD_SMOOTH')
        return
    draw_sliders(layout, rig, 0, SLIDERS_SHOWN)
    row = layout.row()
    row.scale_y = 1.2
    dirty = shape_dirty(rig)
    row.operator("idol.apply_shape", icon='CHECKMARK' if not dirty else 'FILE_REFRESH',
                 text="Apply Shape" + (" (changed)" if dirty else ""))


classes = (IDOL_PT_shape, IDOL_PT_shape_more)  # after IDOL_PT_main; the child after its parent
