"""IDOL_OT_display_mode: switch an avatar's splat display (points / splats / Gaussian splats),
one click in the sidebar (scene/nodes.set_display_mode)."""
from dataclasses import dataclass

import bpy

from .base import IDOLOperator

MODE_ITEMS = (
    ('POINTS', "Points", "Each Gaussian a point (fastest; for editing and big counts)"),
    ('SPLATS', "Splats", "Each Gaussian an oriented ellipsoid (1 standard deviation)"),
    ('GAUSSIAN', "Gaussian", "Gaussian splats (EEVEE, Cycles): each Gaussian its projected ellipse, seen from any "
                             "view, with a Gaussian alpha falloff, alpha blended (Material Preview, Rendered, F12)"),
)


@dataclass(frozen=True)
class DisplaySettings:
    mode: str


class IDOL_OT_display_mode(IDOLOperator, bpy.types.Operator):
    """Switch how the avatar's Gaussians are drawn"""

    bl_idname = "idol.display_mode"
    bl_label = "Splat Display"
    bl_options = {'REGISTER', 'UNDO'}
    settings_type = DisplaySettings

    mode: bpy.props.EnumProperty(name="Display", items=MODE_ITEMS, default='SPLATS')

    @classmethod
    def description(cls, context, properties):
        return next(d for k, _, d in MODE_ITEMS if k == properties.mode)

    def run(self, context, settings: DisplaySettings) -> set:
        from ..errors import AddonError
        from ..scene import nodes
        from ..scene.readback import active_avatar

        _, splats = active_avatar(context)
        if "IDOL Splats" not in splats.modifiers:
            raise AddonError(f"{splats.name} has no 'IDOL Splats' display modifier")
        try:
            nodes.set_display_mode(splats, settings.mode)
        except ValueError as ex:
            raise AddonError(str(ex)) from None
        return {'FINISHED'}


classes = (IDOL_OT_display_mode,)
