"""scene.idol.retarget: the Retarget panel's inputs and the editable bone map (saved with the
.blend). Registered before IDOL_SceneSettings, which points at IDOL_RetargetSettings.

No `from __future__ import annotations` here (bpy property annotations must stay objects)."""
import bpy
from bpy.props import BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from .source import is_idol_rig


def _mark_user(self, context) -> None:
    self.how = "user"


class IDOL_RetargetBone(bpy.types.PropertyGroup):
    """One row of the bone map: SMPL-X joint (name) <- source bone."""

    # `name` (inherited) = the SMPL-X joint
    source: StringProperty(
        name="Source Bone",
        description="The source bone that drives this SMPL-X joint (empty: the joint stays at rest relative to its parent)",
        update=_mark_user,
    )
    how: StringProperty(name="Found By", description="preset:<name>, topology or user")


class IDOL_RetargetSourceBone(bpy.types.PropertyGroup):
    """A bone/joint name of the current source (the search list of the map's source field)."""


def _poll_source_armature(self, obj) -> bool:
    return obj.type == 'ARMATURE' and not is_idol_rig(obj)


def _poll_rig(self, obj) -> bool:
    return is_idol_rig(obj)


class IDOL_RetargetSettings(bpy.types.PropertyGroup):
    source_type: EnumProperty(
        name="Source",
        items=[('FILE', "File", "A motion file: BVH, AMASS / SMPL-X .npz, Motion-X .npy / .json, IDOL .json", 'FILE', 0),
               ('ARMATURE', "Armature", "An animated armature in the scene (e.g. from Blender's BVH or FBX importer)",
                'ARMATURE_DATA', 1),
               ('VIDEO', "Video", "A video of a person (static camera): the motion is extracted offline, then baked",
                'FILE_MOVIE', 2)],
        default='FILE',
    )
    filepath: StringProperty(name="Motion File", description="BVH, AMASS / SMPL-X .npz, Motion-X .npy / .json or IDOL .json",
                             subtype='FILE_PATH')
    armature: PointerProperty(name="Armature", description="The animated source armature (its action's frame range is sampled)",
                              type=bpy.types.Object, poll=_poll_source_armature)
    video_path: StringProperty(name="Video", description="A video of one person (mp4, mov, mkv, webm...; the camera "
                               "should not move)", subtype='FILE_PATH')
    video_person: IntProperty(name="Person", description="Whom to follow: 0 = the largest person at the start",
                              default=0, min=0, max=9)
    video_start: FloatProperty(name="Start (s)", description="Start time in the video", default=0.0, min=0.0, unit='TIME_ABSOLUTE')
    video_end: FloatProperty(name="End (s)", description="End time in the video (0: the end)", default=0.0, min=0.0,
                             unit='TIME_ABSOLUTE')
    target: PointerProperty(name="Avatar Rig", description="The avatar's <name>_rig (empty: the active object)",
                            type=bpy.types.Object, poll=_poll_rig)
    use_scene_fps: BoolProperty(name="Scene Frame Rate", description="Bake at the scene's frame rate", default=True)
    fps: FloatProperty(name="FPS", description="Bake rate (the motion is resampled with quaternion slerp; keys are spaced "
                       "so the motion keeps its speed at the scene's frame rate)", default=30.0, min=1.0, max=1000.0)
    foot_cleanup: BoolProperty(name="Foot Clean-up", description="Pin the feet during detected ground contacts (two-bone IK)",
                               default=False)
    root_scale_mode: EnumProperty(
        name="Root Motion",
        items=[('AUTO', "Auto", "Scale the root trajectory by the leg-length ratio (avatar / source)"),
               ('MANUAL', "Manual", "Scale the root trajectory by a fixed factor")],
        default='AUTO',
    )
    root_scale: FloatProperty(name="Root Scale", description="Root trajectory scale (source metres -> avatar metres)",
                              default=1.0, min=0.0, soft_max=5.0)
    frame_start: IntProperty(name="Start Frame", description="Frame of the clip's first key", default=1)
    set_scene_range: BoolProperty(name="Set Scene Range", description="Set the scene's frame range to the baked clip",
                                  default=True)
    bone_map: CollectionProperty(type=IDOL_RetargetBone)
    bone_map_index: IntProperty(default=0)
    source_bones: CollectionProperty(type=IDOL_RetargetSourceBone)
    map_source: StringProperty(description="The source the bone map was detected for")
    map_preset: StringProperty(description="The preset the detection picked")


classes = (IDOL_RetargetBone, IDOL_RetargetSourceBone, IDOL_RetargetSettings)
