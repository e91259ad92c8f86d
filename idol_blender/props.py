"""The add-on's one Scene property group: `scene.idol` (IDOL_SceneSettings).

Per-scene inputs of the sidebar panel live here (saved with the .blend); per-user
settings live in the preferences. Other features add their fields to this group rather
than new loose Scene properties.
"""
import bpy
from bpy.props import BoolProperty, CollectionProperty, IntProperty, PointerProperty, StringProperty

from .anim.settings import IDOL_RetargetSettings


def _poll_image(self, image) -> bool:
    return image.type not in {'RENDER_RESULT', 'COMPOSITING'}


class IDOL_ExtraPhoto(bpy.types.PropertyGroup):
    """One extra photo of the same person (the back, a side): `scene.idol.extra_photos`."""

    image: PointerProperty(
        name="Extra Photo",
        description="Another photo of the same person (e.g. from behind): fitted together with the main "
                    "photo, its colours used where it sees the person best. The main photo stays the reference",
        type=bpy.types.Image,
        poll=_poll_image,
    )


class IDOL_SceneSettings(bpy.types.PropertyGroup):
    image: PointerProperty(
        name="Photo",
        description="The photo of one person to reconstruct (full body, facing the camera)",
        type=bpy.types.Image,
        poll=_poll_image,
    )
    extra_photos: CollectionProperty(type=IDOL_ExtraPhoto, name="Extra Photos",
                                     description="More photos of the same person (optional; at most 8)")
    extra_photo_index: IntProperty(name="Active Extra Photo", default=0, min=0)
    avatar_name: StringProperty(
        name="Name",
        description="Base name of the new objects: <name>_rig and <name>_splats",
        default="avatar",
    )
    pose_to_photo: BoolProperty(
        name="Pose to Photo",
        description="Pose the new rig like the person in the photo (otherwise keep the rest T-pose)",
        default=True,
    )
    clothing_layer: BoolProperty(
        name="Clothing Layer",
        description="Put the Gaussians on the fit's clothing / hair layer (outward offsets fitted to the "
                    "person's outline) instead of the bare body",
        default=True,
    )
    retarget: PointerProperty(type=IDOL_RetargetSettings, name="Retarget",
                              description="Retarget panel: mocap source, options, bone map")
