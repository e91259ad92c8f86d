"""The avatar in the Blender scene: `<name>_rig` (55 SMPL-X bones) and `<name>_splats`
(Gaussians as vertices with attributes, vertex groups, Armature modifier, Geometry Nodes
display). See docs/BLENDER_SCENE.md.

- build.py   build_avatar_objects(avatar, name) -> (rig, splats) (rest pose: idol_core's shaped_rest)
- rig.py     the armature (bone layout from layout.py)
- pose.py    SMPL-X pose <-> pose bones (exact for any bone orientation)
- splats.py  the splat mesh, its attributes and vertex groups
- nodes.py   the "IDOL Splats" node group and "IDOL Splat" material
- readback.py the avatars in a scene and their posed Gaussians / the camera read back as idol_core data
- layout.py  bpy-free: vertex layout, attribute names, bone tails/rolls
"""
from .build import build_avatar_objects
from .pose import pose_bones_to_smplx, smplx_pose_to_pose_bones

__all__ = ["build_avatar_objects", "pose_bones_to_smplx", "smplx_pose_to_pose_bones"]
